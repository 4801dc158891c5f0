//! B-spline basis functions and the tensor-product B-spline fuzzy controller (Zhang & Knoll).
//!
//! Each input variable is covered by `terms` B-spline basis functions — its
//! linguistic terms — on equidistant, clamped knots over the input's range.
//! The controller's output is
//! `y(x) = Σ_{i1..in} Y_{i1..in} · Π_j N_{j,ij}(x_j)`: one rule per
//! combination of terms, whose consequent is the singleton (de Boor point)
//! `Y_{i1..in}`. The de Boor points start at zero and are learned by
//! per-sample gradient descent on the squared error.
//!
//! **Order.** We use de Boor's convention: a B-spline of *order* `k` is a
//! piecewise polynomial of *degree* `k − 1`. The paper's "third order splines"
//! are therefore quadratic (degree 2), which is also Zhang & Knoll's usage
//! (their order-2 splines are the triangular membership functions). Quadratic
//! terms give a C¹-smooth controller output with only 3 non-zero terms per
//! input at any point, so a rule base of 3 inputs touches 27 rules per sample.
//! The order is a parameter ([`ControllerParams::order`]); the default is 3.
//!
//! **Knots.** For `terms` basis functions of order `k` on `[min, max]` the
//! knot vector is clamped (`k` copies of `min` and of `max`) with
//! `terms − k` equidistant interior knots, i.e. `terms − k + 2` distinct knot
//! points: 4 terms of order 3 have the 3 knot points `min, mid, max`, 6 terms
//! have 5 — the paper's "between 3 and 5 knot points".

use serde::{Deserialize, Serialize};

use crate::positioning::{PositioningError, Result};

/// The B-spline basis on one input variable: `terms` basis functions of
/// order `order` on clamped, equidistant knots over `[min, max]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    order: usize,
    terms: usize,
    min: f64,
    max: f64,
    knots: Vec<f64>,
}

impl Basis {
    /// A basis of `terms` functions of order `order` (degree `order − 1`) on
    /// `[min, max]`. Needs `order ≥ 1`, `terms ≥ order`, finite `min < max`.
    pub fn new(order: usize, terms: usize, min: f64, max: f64) -> Result<Self> {
        if order == 0 || terms < order {
            return Err(PositioningError::InvalidParameter(format!(
                "a B-spline basis needs order >= 1 and terms >= order (got order {order}, {terms} terms)"
            )));
        }
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(PositioningError::InvalidParameter(format!(
                "a B-spline basis needs a finite range min < max (got [{min}, {max}])"
            )));
        }
        let interior = terms - order;
        let mut knots = Vec::with_capacity(terms + order);
        knots.extend(std::iter::repeat_n(min, order));
        for i in 1..=interior {
            knots.push(min + (max - min) * i as f64 / (interior + 1) as f64);
        }
        knots.extend(std::iter::repeat_n(max, order));
        Ok(Self {
            order,
            terms,
            min,
            max,
            knots,
        })
    }

    /// The order `k` (degree `k − 1`).
    pub fn order(&self) -> usize {
        self.order
    }

    /// The number of basis functions (linguistic terms).
    pub fn terms(&self) -> usize {
        self.terms
    }

    /// The range `[min, max]`; inputs outside it are clamped to it.
    pub fn range(&self) -> (f64, f64) {
        (self.min, self.max)
    }

    /// The full (clamped) knot vector, `terms + order` values.
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// The distinct knot points (`terms − order + 2` values from min to max).
    pub fn knot_points(&self) -> Vec<f64> {
        self.knots[self.order - 1..=self.terms].to_vec()
    }

    /// The centre of term `i`'s support's peak, approximated by its Greville
    /// abscissa (mean of its interior knots); used to label rules.
    pub fn term_centre(&self, i: usize) -> f64 {
        if self.order == 1 {
            return 0.5 * (self.knots[i] + self.knots[i + 1]);
        }
        let s: f64 = self.knots[i + 1..i + self.order].iter().sum();
        s / (self.order - 1) as f64
    }

    /// Evaluates the `order` basis functions that can be non-zero at `x`
    /// (clamped to the range). Writes them to `out[..order]` and returns the
    /// index of the first one: `N_{first + r}(x) = out[r]`.
    ///
    /// Cox–de Boor recursion in the triangular form of Piegl & Tiller (A2.2).
    pub fn eval_nonzero(&self, x: f64, out: &mut [f64]) -> usize {
        let k = self.order;
        let x = if x.is_nan() {
            self.min
        } else {
            x.clamp(self.min, self.max)
        };
        // Span s with knots[s] <= x < knots[s+1], s in [k-1, terms-1].
        let mut span = k - 1;
        while span < self.terms - 1 && x >= self.knots[span + 1] {
            span += 1;
        }
        let mut left = [0.0f64; 8];
        let mut right = [0.0f64; 8];
        assert!(k <= 8, "B-spline order above 8 is not supported");
        out[0] = 1.0;
        for j in 1..k {
            left[j] = x - self.knots[span + 1 - j];
            right[j] = self.knots[span + j] - x;
            let mut saved = 0.0;
            for r in 0..j {
                let denom = right[r + 1] + left[j - r];
                let temp = if denom > 0.0 { out[r] / denom } else { 0.0 };
                out[r] = saved + right[r + 1] * temp;
                saved = left[j - r] * temp;
            }
            out[j] = saved;
        }
        span + 1 - k
    }

    /// All `terms` basis function values at `x`.
    pub fn eval_all(&self, x: f64) -> Vec<f64> {
        let mut local = vec![0.0; self.order];
        let first = self.eval_nonzero(x, &mut local);
        let mut all = vec![0.0; self.terms];
        all[first..first + self.order].copy_from_slice(&local);
        all
    }
}

/// How a [`Controller`] is built and trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerParams {
    /// B-spline order (degree + 1); 3 = quadratic, the paper's "third order".
    pub order: usize,
    /// Linguistic terms (basis functions) per input; the paper used 4.
    pub terms: usize,
    /// Gradient-descent rate in (0, 2) of the normalised per-sample update.
    pub learning_rate: f64,
    /// Upper bound on training passes over the samples.
    pub max_epochs: usize,
    /// Stop when an epoch lowers the training RMS by less than this fraction.
    pub relative_tolerance: f64,
    /// Each input's range is the training range widened by this fraction on
    /// both sides (inputs beyond are clamped).
    pub range_margin: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self {
            order: 3,
            terms: 4,
            learning_rate: 1.0,
            max_epochs: 4000,
            relative_tolerance: 1e-7,
            range_margin: 0.05,
        }
    }
}

impl ControllerParams {
    /// Sets the B-spline order.
    pub fn order(mut self, order: usize) -> Self {
        self.order = order;
        self
    }

    /// Sets the number of terms per input.
    pub fn terms(mut self, terms: usize) -> Self {
        self.terms = terms;
        self
    }

    /// Sets the maximum number of epochs.
    pub fn max_epochs(mut self, epochs: usize) -> Self {
        self.max_epochs = epochs;
        self
    }

    /// Trains a controller on `inputs[s]` (all of the same length) → `targets[s]`.
    /// The input ranges come from the samples (widened by `range_margin`).
    pub fn train(&self, inputs: &[Vec<f64>], targets: &[f64]) -> Result<Controller> {
        let n_in = check_samples(inputs, targets)?;
        let mut ranges = vec![(f64::INFINITY, f64::NEG_INFINITY); n_in];
        for x in inputs {
            for (r, &v) in ranges.iter_mut().zip(x) {
                r.0 = r.0.min(v);
                r.1 = r.1.max(v);
            }
        }
        let ranges: Vec<(f64, f64)> = ranges
            .into_iter()
            .map(|(lo, hi)| {
                let span = (hi - lo).max(1e-9);
                (lo - self.range_margin * span, hi + self.range_margin * span)
            })
            .collect();
        self.train_on_ranges(&ranges, inputs, targets)
    }

    /// Trains a controller whose input `j` is covered on `ranges[j]`.
    pub fn train_on_ranges(
        &self,
        ranges: &[(f64, f64)],
        inputs: &[Vec<f64>],
        targets: &[f64],
    ) -> Result<Controller> {
        let n_in = check_samples(inputs, targets)?;
        if ranges.len() != n_in {
            return Err(PositioningError::DimensionMismatch {
                expected: n_in,
                found: ranges.len(),
            });
        }
        if !(self.learning_rate > 0.0 && self.learning_rate < 2.0) {
            return Err(PositioningError::InvalidParameter(format!(
                "the learning rate must lie in (0, 2), got {}",
                self.learning_rate
            )));
        }
        let bases = ranges
            .iter()
            .map(|&(lo, hi)| Basis::new(self.order, self.terms, lo, hi))
            .collect::<Result<Vec<_>>>()?;
        let mut controller = Controller::zero(bases)?;
        // Precompute each sample's active rules and firing strengths.
        let activations: Vec<(Vec<usize>, Vec<f64>)> =
            inputs.iter().map(|x| controller.activation(x)).collect();
        let mut previous = f64::INFINITY;
        let mut epochs = 0;
        for _ in 0..self.max_epochs {
            epochs += 1;
            let mut sq = 0.0;
            for ((idx, w), &t) in activations.iter().zip(targets) {
                let y: f64 = idx
                    .iter()
                    .zip(w)
                    .map(|(&i, &wi)| controller.de_boor[i] * wi)
                    .sum();
                let e = t - y;
                sq += e * e;
                let norm: f64 = w.iter().map(|wi| wi * wi).sum();
                if norm > 0.0 {
                    let step = self.learning_rate * e / norm;
                    for (&i, &wi) in idx.iter().zip(w) {
                        controller.de_boor[i] += step * wi;
                    }
                }
            }
            let rms = (sq / targets.len() as f64).sqrt();
            if rms <= 1e-12 || previous - rms < self.relative_tolerance * previous {
                break;
            }
            previous = rms;
        }
        let sq: f64 = inputs
            .iter()
            .zip(targets)
            .map(|(x, &t)| (controller.eval(x) - t).powi(2))
            .sum();
        controller.training_rms = (sq / targets.len() as f64).sqrt();
        controller.epochs = epochs;
        if controller.de_boor.iter().any(|v| !v.is_finite()) {
            return Err(PositioningError::NonFinite(
                "controller training diverged".into(),
            ));
        }
        Ok(controller)
    }
}

fn check_samples(inputs: &[Vec<f64>], targets: &[f64]) -> Result<usize> {
    if inputs.is_empty() {
        return Err(PositioningError::TooFewSamples {
            samples: 0,
            needed: 1,
        });
    }
    if inputs.len() != targets.len() {
        return Err(PositioningError::DimensionMismatch {
            expected: inputs.len(),
            found: targets.len(),
        });
    }
    let n_in = inputs[0].len();
    if n_in == 0 || n_in > 6 {
        return Err(PositioningError::InvalidParameter(format!(
            "a controller takes 1 to 6 inputs, got {n_in}"
        )));
    }
    for x in inputs {
        if x.len() != n_in {
            return Err(PositioningError::DimensionMismatch {
                expected: n_in,
                found: x.len(),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(PositioningError::NonFinite("controller input".into()));
        }
    }
    if targets.iter().any(|v| !v.is_finite()) {
        return Err(PositioningError::NonFinite("controller target".into()));
    }
    Ok(n_in)
}

/// A tensor-product B-spline fuzzy controller with one output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    bases: Vec<Basis>,
    /// Rule consequents, row-major over the inputs' terms (last input fastest).
    de_boor: Vec<f64>,
    training_rms: f64,
    epochs: usize,
}

impl Controller {
    /// The default training parameters (order 3, 4 terms per input).
    pub fn params() -> ControllerParams {
        ControllerParams::default()
    }

    /// Trains with the default parameters; see [`ControllerParams::train`].
    pub fn train(inputs: &[Vec<f64>], targets: &[f64]) -> Result<Self> {
        ControllerParams::default().train(inputs, targets)
    }

    /// A controller over `bases` with all de Boor points at zero.
    pub fn zero(bases: Vec<Basis>) -> Result<Self> {
        if bases.is_empty() || bases.len() > 6 {
            return Err(PositioningError::InvalidParameter(format!(
                "a controller takes 1 to 6 inputs, got {}",
                bases.len()
            )));
        }
        let rules = bases.iter().map(Basis::terms).product();
        Ok(Self {
            bases,
            de_boor: vec![0.0; rules],
            training_rms: 0.0,
            epochs: 0,
        })
    }

    /// Sets the de Boor points (row-major, last input fastest).
    pub fn with_de_boor(mut self, de_boor: Vec<f64>) -> Result<Self> {
        if de_boor.len() != self.de_boor.len() {
            return Err(PositioningError::DimensionMismatch {
                expected: self.de_boor.len(),
                found: de_boor.len(),
            });
        }
        if de_boor.iter().any(|v| !v.is_finite()) {
            return Err(PositioningError::NonFinite("de Boor point".into()));
        }
        self.de_boor = de_boor;
        Ok(self)
    }

    /// The input bases (one per input variable).
    pub fn bases(&self) -> &[Basis] {
        &self.bases
    }

    /// The number of inputs.
    pub fn inputs(&self) -> usize {
        self.bases.len()
    }

    /// The de Boor points (rule consequents), row-major, last input fastest.
    pub fn de_boor(&self) -> &[f64] {
        &self.de_boor
    }

    /// RMS error over the training samples after training.
    pub fn training_rms(&self) -> f64 {
        self.training_rms
    }

    /// Gradient-descent epochs used in training.
    pub fn epochs(&self) -> usize {
        self.epochs
    }

    /// The term index of each input for rule `rule` (row-major, last fastest).
    pub fn rule_terms(&self, rule: usize) -> Vec<usize> {
        let mut terms = vec![0; self.bases.len()];
        let mut r = rule;
        for (j, b) in self.bases.iter().enumerate().rev() {
            terms[j] = r % b.terms();
            r /= b.terms();
        }
        terms
    }

    /// The active rules at `x` and their firing strengths (products of memberships).
    fn activation(&self, x: &[f64]) -> (Vec<usize>, Vec<f64>) {
        let mut idx = vec![0usize];
        let mut w = vec![1.0f64];
        let mut local = [0.0f64; 8];
        for (b, &xj) in self.bases.iter().zip(x) {
            let first = b.eval_nonzero(xj, &mut local);
            let k = b.order();
            let mut idx2 = Vec::with_capacity(idx.len() * k);
            let mut w2 = Vec::with_capacity(idx.len() * k);
            for (&i, &wi) in idx.iter().zip(&w) {
                for (r, &lr) in local.iter().enumerate().take(k) {
                    idx2.push(i * b.terms() + first + r);
                    w2.push(wi * lr);
                }
            }
            idx = idx2;
            w = w2;
        }
        (idx, w)
    }

    /// The controller output at `x` (each input clamped to its range).
    /// A wrong number of inputs is a programmer error and panics.
    pub fn eval(&self, x: &[f64]) -> f64 {
        assert_eq!(x.len(), self.bases.len(), "controller input length");
        let (idx, w) = self.activation(x);
        idx.iter()
            .zip(&w)
            .map(|(&i, &wi)| self.de_boor[i] * wi)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn basis_is_a_non_negative_partition_of_unity() {
        for order in 1..=4 {
            for terms in order..=7 {
                let b = Basis::new(order, terms, -2.0, 3.0).unwrap();
                for i in 0..=500 {
                    let x = -2.5 + 6.0 * i as f64 / 500.0;
                    let all = b.eval_all(x);
                    assert!(all.iter().all(|&v| v >= -1e-12), "negative at {x}");
                    let s: f64 = all.iter().sum();
                    assert!(
                        (s - 1.0).abs() < 1e-12,
                        "order {order} terms {terms} x {x}: {s}"
                    );
                }
            }
        }
    }

    #[test]
    fn quadratic_basis_matches_closed_form() {
        // 3 terms of order 3 on [0, 1] are the Bernstein polynomials.
        let b = Basis::new(3, 3, 0.0, 1.0).unwrap();
        for i in 0..=10 {
            let t = i as f64 / 10.0;
            let all = b.eval_all(t);
            let want = [(1.0 - t).powi(2), 2.0 * t * (1.0 - t), t * t];
            for (a, w) in all.iter().zip(want) {
                assert!((a - w).abs() < 1e-12);
            }
        }
        assert_eq!(
            Basis::new(3, 4, 0.0, 1.0).unwrap().knot_points(),
            vec![0.0, 0.5, 1.0]
        );
        assert_eq!(Basis::new(3, 6, 0.0, 1.0).unwrap().knot_points().len(), 5);
    }

    #[test]
    fn bad_basis_parameters_are_errors() {
        assert!(Basis::new(0, 3, 0.0, 1.0).is_err());
        assert!(Basis::new(4, 3, 0.0, 1.0).is_err());
        assert!(Basis::new(3, 4, 1.0, 1.0).is_err());
        assert!(Basis::new(3, 4, 0.0, f64::NAN).is_err());
    }

    #[test]
    fn controller_learns_an_exactly_representable_function() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let bases: Vec<Basis> = (0..3)
            .map(|_| Basis::new(3, 4, -1.0, 1.0).unwrap())
            .collect();
        let truth: Vec<f64> = (0..64).map(|_| rng.random_range(-5.0..5.0)).collect();
        let target = Controller::zero(bases.clone())
            .unwrap()
            .with_de_boor(truth)
            .unwrap();
        let inputs: Vec<Vec<f64>> = (0..400)
            .map(|_| (0..3).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let targets: Vec<f64> = inputs.iter().map(|x| target.eval(x)).collect();
        let learned = Controller::params()
            .max_epochs(20000)
            .train_on_ranges(&[(-1.0, 1.0); 3], &inputs, &targets)
            .unwrap();
        assert!(
            learned.training_rms() < 1e-3,
            "rms {}",
            learned.training_rms()
        );
        // And it generalises between the samples.
        for _ in 0..200 {
            let x: Vec<f64> = (0..3).map(|_| rng.random_range(-0.95..0.95)).collect();
            assert!((learned.eval(&x) - target.eval(&x)).abs() < 2e-2);
        }
    }

    #[test]
    fn untrained_controller_outputs_zero_and_training_rejects_bad_samples() {
        let c = Controller::zero(vec![Basis::new(3, 4, 0.0, 1.0).unwrap()]).unwrap();
        assert_eq!(c.eval(&[0.3]), 0.0);
        let p = Controller::params();
        assert!(p.train(&[], &[]).is_err());
        assert!(p.train(&[vec![0.0]], &[f64::NAN]).is_err());
        assert!(p.train(&[vec![0.0], vec![1.0, 2.0]], &[0.0, 1.0]).is_err());
        assert!(p.train(&[vec![0.0]], &[0.0, 1.0]).is_err());
    }

    #[test]
    fn rule_terms_are_row_major() {
        let bases: Vec<Basis> = (0..2)
            .map(|_| Basis::new(3, 4, 0.0, 1.0).unwrap())
            .collect();
        let c = Controller::zero(bases).unwrap();
        assert_eq!(c.rule_terms(0), vec![0, 0]);
        assert_eq!(c.rule_terms(1), vec![0, 1]);
        assert_eq!(c.rule_terms(6), vec![1, 2]);
    }
}
