//! Fuzzy sets, if-then rules and their inference (min over antecedents, max over subrules), with a crisp-interval baseline.
//!
//! This is the rule machinery of Fuzzy Invariant Indexing (paper section 2.2):
//!
//! * a fuzzy invariant value is a bell-shaped set
//!   `μ(u) = exp(−(u − α)² / (2β²))` (Eq. 2), `α` the mean and `β` the
//!   standard deviation of the invariant over the learning views;
//! * a subrule is `IF (i₁ is I₁) AND … AND (i_N is I_N) THEN (part is O)`
//!   (Eq. 1); AND is the minimum (Eq. 8);
//! * the subrules of one part are joined by OR, the maximum (Eq. 9).
//!
//! The crisp baseline replaces each bell by the interval `α ± kβ`
//! (membership 1 inside, 0 outside).
//!
//! ```
//! # fn main() -> fuzzyvision::fuzzy::Result<()> {
//! use fuzzyvision::fuzzy::{Antecedent, FuzzySet, Inference, Rule};
//! let rule = Rule::new(
//!     vec![
//!         Antecedent::linear("inv1", FuzzySet::bell(1.4, 0.086)?),
//!         Antecedent::linear("inv2", FuzzySet::bell(3.2, 0.145)?),
//!         Antecedent::linear("inv3", FuzzySet::bell(2.5, 0.14)?),
//!     ],
//!     "nut",
//! );
//! assert_eq!(
//!     rule.to_string(),
//!     "IF (inv1 ≈ 1.40±0.09) AND (inv2 ≈ 3.20±0.14) AND (inv3 ≈ 2.50±0.14) THEN (part is nut)"
//! );
//! let mu = rule.evaluate(&[1.4, 3.2, 2.5], Inference::Fuzzy)?;
//! assert!((mu - 1.0).abs() < 1e-12);
//! # Ok(())
//! # }
//! ```

use std::fmt;

use serde::{Deserialize, Serialize};

/// Errors of the fuzzy-rule machinery.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FuzzyError {
    /// A parameter was not finite or out of its range.
    #[error("invalid fuzzy set parameter: {0}")]
    InvalidParameter(String),
    /// No samples were given to learn a fuzzy set from.
    #[error("cannot learn a fuzzy set from zero samples")]
    NoSamples,
    /// A rule was evaluated with the wrong number of inputs.
    #[error("rule has {expected} antecedents but {got} inputs were given")]
    InputCount {
        /// Antecedents of the rule.
        expected: usize,
        /// Inputs given.
        got: usize,
    },
}

/// Result type of this module.
pub type Result<T> = std::result::Result<T, FuzzyError>;

/// Default floor for `β` relative to `|α|` when learning from samples
/// (see [`BetaFloor`]): 5 % of the mean — the relative spread the paper reports for the nut (β/α = 4–6 %).
pub const DEFAULT_BETA_FLOOR_REL: f64 = 0.05;
/// Default absolute floor for `β` when learning from samples: 0.01.
pub const DEFAULT_BETA_FLOOR_ABS: f64 = 0.01;

/// Floor applied to the learned standard deviation.
///
/// A few views of a part can agree by chance far better than the
/// measurement noise warrants (and a single view has no spread at all), so
/// the learned `β` is raised to at least `max(abs, rel·|α|)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BetaFloor {
    /// Absolute floor, in the units of the variable.
    pub abs: f64,
    /// Floor relative to `|α|`.
    pub rel: f64,
}

impl Default for BetaFloor {
    fn default() -> Self {
        BetaFloor {
            abs: DEFAULT_BETA_FLOOR_ABS,
            rel: DEFAULT_BETA_FLOOR_REL,
        }
    }
}

/// A bell-shaped fuzzy set `μ(u) = exp(−(u − α)² / (2β²))` (paper Eq. 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FuzzySet {
    /// Position of the maximum (the mean of the learned samples).
    pub alpha: f64,
    /// Half-distance between the inflexions (the standard deviation), > 0.
    pub beta: f64,
}

impl FuzzySet {
    /// A bell with maximum at `alpha` and inflexions at `alpha ± beta`.
    ///
    /// Errors when either is not finite or `beta ≤ 0`.
    pub fn bell(alpha: f64, beta: f64) -> Result<Self> {
        if !alpha.is_finite() || !beta.is_finite() || beta <= 0.0 {
            return Err(FuzzyError::InvalidParameter(format!(
                "alpha = {alpha}, beta = {beta} (need finite values and beta > 0)"
            )));
        }
        Ok(FuzzySet { alpha, beta })
    }

    /// Learns a bell from samples: `α` = mean, `β` = (population) standard
    /// deviation, raised to the floor.
    pub fn from_samples(samples: &[f64], floor: BetaFloor) -> Result<Self> {
        if samples.is_empty() {
            return Err(FuzzyError::NoSamples);
        }
        if samples.iter().any(|s| !s.is_finite()) {
            return Err(FuzzyError::InvalidParameter(
                "a sample is not finite".into(),
            ));
        }
        let n = samples.len() as f64;
        let alpha = samples.iter().sum::<f64>() / n;
        let var = samples.iter().map(|s| (s - alpha).powi(2)).sum::<f64>() / n;
        let beta = var.sqrt().max(floor.abs).max(floor.rel * alpha.abs());
        FuzzySet::bell(alpha, beta)
    }

    /// Membership of `u` (in `[0, 1]`; 0 for a non-finite `u`).
    pub fn membership(&self, u: f64) -> f64 {
        self.membership_of_distance(u - self.alpha)
    }

    /// Membership of a value at signed distance `d = u − α` from the mean.
    pub fn membership_of_distance(&self, d: f64) -> f64 {
        if !d.is_finite() {
            return 0.0;
        }
        (-(d * d) / (2.0 * self.beta * self.beta)).exp()
    }

    /// Distance from `α` within which the membership is at least
    /// `threshold` (in `(0, 1]`): `β·√(−2 ln threshold)`.
    pub fn radius_at(&self, threshold: f64) -> f64 {
        let t = threshold.clamp(1e-300, 1.0);
        self.beta * (-2.0 * t.ln()).sqrt()
    }
}

/// How the distance between a measured value and `α` is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    /// Ordinary real line: `d = u − α`.
    #[default]
    Linear,
    /// Angle in degrees on a circle (hue): `d` is the shortest signed arc.
    CircularDeg,
}

impl Domain {
    /// Signed distance from `alpha` to `u` in this domain.
    pub fn distance(self, u: f64, alpha: f64) -> f64 {
        match self {
            Domain::Linear => u - alpha,
            Domain::CircularDeg => {
                let d = (u - alpha).rem_euclid(360.0);
                if d > 180.0 {
                    d - 360.0
                } else {
                    d
                }
            }
        }
    }
}

/// One antecedent `(variable is I)` of a subrule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Antecedent {
    /// Name of the input variable (e.g. `inv1`, `hue`, `intensity`).
    pub variable: String,
    /// The fuzzy value.
    pub set: FuzzySet,
    /// Distance domain of the variable.
    #[serde(default)]
    pub domain: Domain,
}

impl Antecedent {
    /// An antecedent over an ordinary real variable.
    pub fn linear(variable: impl Into<String>, set: FuzzySet) -> Self {
        Antecedent {
            variable: variable.into(),
            set,
            domain: Domain::Linear,
        }
    }

    /// An antecedent over an angle in degrees (hue).
    pub fn circular_deg(variable: impl Into<String>, set: FuzzySet) -> Self {
        Antecedent {
            variable: variable.into(),
            set,
            domain: Domain::CircularDeg,
        }
    }

    /// Degree to which `u` satisfies this antecedent under `inference`.
    pub fn membership(&self, u: f64, inference: Inference) -> f64 {
        let d = self.domain.distance(u, self.set.alpha);
        match inference {
            Inference::Fuzzy => self.set.membership_of_distance(d),
            Inference::Crisp { k } => {
                if d.is_finite() && d.abs() <= k * self.set.beta {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// How antecedents are evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inference {
    /// Bell membership (Eq. 2).
    Fuzzy,
    /// Crisp baseline: membership 1 inside `α ± kβ`, 0 outside.
    Crisp {
        /// Interval half-width in units of `β`.
        k: f64,
    },
}

/// Default half-width of the crisp intervals, in units of `β` (`α ± 2β`).
pub const DEFAULT_CRISP_K: f64 = 2.0;

impl Inference {
    /// The crisp baseline with the default interval `α ± 2β`.
    pub fn crisp() -> Self {
        Inference::Crisp { k: DEFAULT_CRISP_K }
    }
}

/// A subrule `IF (i₁ is I₁) AND … THEN (part is O)` (Eq. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    /// The antecedents, joined by AND (minimum).
    pub antecedents: Vec<Antecedent>,
    /// The consequent class (the part's name).
    pub consequent: String,
}

impl Rule {
    /// A subrule from its antecedents and consequent.
    pub fn new(antecedents: Vec<Antecedent>, consequent: impl Into<String>) -> Self {
        Rule {
            antecedents,
            consequent: consequent.into(),
        }
    }

    /// Output of the subrule: the minimum membership over its antecedents
    /// (Eq. 8). `inputs[n]` feeds antecedent `n`.
    pub fn evaluate(&self, inputs: &[f64], inference: Inference) -> Result<f64> {
        if inputs.len() != self.antecedents.len() {
            return Err(FuzzyError::InputCount {
                expected: self.antecedents.len(),
                got: inputs.len(),
            });
        }
        Ok(self.evaluate_prefix(inputs, inference))
    }

    /// Minimum membership over the first `inputs.len()` antecedents
    /// (the rest are ignored). Used when an attribute (colour) is switched off.
    pub fn evaluate_prefix(&self, inputs: &[f64], inference: Inference) -> f64 {
        let mut mu = 1.0f64;
        for (a, &u) in self.antecedents.iter().zip(inputs) {
            mu = mu.min(a.membership(u, inference));
            if mu == 0.0 {
                break;
            }
        }
        mu
    }
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "IF ")?;
        for (i, a) in self.antecedents.iter().enumerate() {
            if i > 0 {
                write!(f, " AND ")?;
            }
            match a.domain {
                Domain::Linear => {
                    write!(f, "({} ≈ {:.2}±{:.2})", a.variable, a.set.alpha, a.set.beta)?
                }
                Domain::CircularDeg => {
                    write!(f, "({} ≈ {:.0}±{:.0})", a.variable, a.set.alpha, a.set.beta)?
                }
            }
        }
        write!(f, " THEN (part is {})", self.consequent)
    }
}

/// Disjunction of subrule outputs (Eq. 9): the maximum, 0 for none.
pub fn or_max(outputs: impl IntoIterator<Item = f64>) -> f64 {
    outputs.into_iter().fold(0.0, f64::max)
}

/// Circular mean and circular standard deviation of angles in degrees,
/// optionally weighted. Returns `(mean_deg in [0, 360), std_deg)`; the
/// standard deviation is `√(−2 ln R)` (R the mean resultant length), in degrees.
/// `None` when there are no samples or the weights cancel.
pub fn circular_mean_std_deg(angles_deg: &[f64], weights: Option<&[f64]>) -> Option<(f64, f64)> {
    let (mut s, mut c, mut w_sum) = (0.0, 0.0, 0.0);
    for (i, &a) in angles_deg.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        if !a.is_finite() || !w.is_finite() || w <= 0.0 {
            continue;
        }
        let r = a.to_radians();
        s += w * r.sin();
        c += w * r.cos();
        w_sum += w;
    }
    if w_sum <= 0.0 {
        return None;
    }
    let r_len = (s * s + c * c).sqrt() / w_sum;
    if r_len < 1e-12 {
        return None;
    }
    let mean = s.atan2(c).to_degrees().rem_euclid(360.0);
    let std = (-2.0 * r_len.min(1.0).ln()).max(0.0).sqrt().to_degrees();
    Some((mean, std))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bell_has_max_one_and_inflexions_at_alpha_pm_beta() {
        let s = FuzzySet::bell(2.0, 0.5).unwrap();
        assert_eq!(s.membership(2.0), 1.0);
        let at = |u: f64| s.membership(u);
        // second derivative changes sign at alpha ± beta
        let h = 1e-3;
        let d2 = |u: f64| (at(u + h) - 2.0 * at(u) + at(u - h)) / (h * h);
        assert!(d2(2.5 - 0.01) < 0.0 && d2(2.5 + 0.01) > 0.0);
        assert!(d2(1.5 + 0.01) < 0.0 && d2(1.5 - 0.01) > 0.0);
        assert!((at(2.5) - (-0.5f64).exp()).abs() < 1e-12);
        assert_eq!(s.membership(f64::NAN), 0.0);
    }

    #[test]
    fn invalid_parameters_are_errors() {
        assert!(FuzzySet::bell(1.0, 0.0).is_err());
        assert!(FuzzySet::bell(f64::NAN, 1.0).is_err());
        assert!(FuzzySet::bell(1.0, f64::INFINITY).is_err());
        assert_eq!(
            FuzzySet::from_samples(&[], BetaFloor::default()),
            Err(FuzzyError::NoSamples)
        );
        assert!(FuzzySet::from_samples(&[1.0, f64::NAN], BetaFloor::default()).is_err());
    }

    #[test]
    fn learning_takes_mean_and_std_with_floor() {
        let s = FuzzySet::from_samples(&[1.0, 2.0, 3.0], BetaFloor::default()).unwrap();
        assert!((s.alpha - 2.0).abs() < 1e-12);
        assert!((s.beta - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let one = FuzzySet::from_samples(&[5.0], BetaFloor::default()).unwrap();
        assert!((one.beta - 0.25).abs() < 1e-12, "rel floor 5% of 5");
        let small = FuzzySet::from_samples(&[0.1, 0.1], BetaFloor::default()).unwrap();
        assert!((small.beta - 0.01).abs() < 1e-12, "abs floor");
    }

    #[test]
    fn radius_at_threshold_inverts_membership() {
        let s = FuzzySet::bell(0.0, 0.3).unwrap();
        let r = s.radius_at(0.1);
        assert!((s.membership(r) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn rule_is_min_of_antecedents_and_parts_are_max_of_rules() {
        let r = Rule::new(
            vec![
                Antecedent::linear("inv1", FuzzySet::bell(0.0, 1.0).unwrap()),
                Antecedent::linear("inv2", FuzzySet::bell(10.0, 1.0).unwrap()),
            ],
            "x",
        );
        let mu = r.evaluate(&[1.0, 12.0], Inference::Fuzzy).unwrap();
        assert!((mu - (-2.0f64).exp()).abs() < 1e-12);
        assert!(r.evaluate(&[1.0], Inference::Fuzzy).is_err());
        assert_eq!(or_max([0.2, 0.7, 0.1]), 0.7);
        assert_eq!(or_max([]), 0.0);
    }

    #[test]
    fn crisp_is_an_interval() {
        let a = Antecedent::linear("inv1", FuzzySet::bell(1.0, 0.1).unwrap());
        let c = Inference::Crisp { k: 2.0 };
        assert_eq!(a.membership(1.19, c), 1.0);
        assert_eq!(a.membership(0.81, c), 1.0);
        assert_eq!(a.membership(1.21, c), 0.0);
        assert_eq!(a.membership(f64::NAN, c), 0.0);
    }

    #[test]
    fn hue_distance_wraps_around() {
        let a = Antecedent::circular_deg("hue", FuzzySet::bell(355.0, 10.0).unwrap());
        assert!((a.membership(5.0, Inference::Fuzzy) - (-0.5f64).exp()).abs() < 1e-12);
        assert_eq!(Domain::CircularDeg.distance(10.0, 350.0), 20.0);
        assert_eq!(Domain::CircularDeg.distance(350.0, 10.0), -20.0);
        let (m, s) = circular_mean_std_deg(&[350.0, 10.0], None).unwrap();
        assert!(m.min(360.0 - m) < 1e-9, "mean {m}");
        assert!(s > 9.0 && s < 11.0, "std {s}");
        assert!(circular_mean_std_deg(&[0.0, 180.0], None).is_none());
    }

    #[test]
    fn display_in_the_papers_form() {
        let r = Rule::new(
            vec![
                Antecedent::linear("inv1", FuzzySet::bell(1.4, 0.09).unwrap()),
                Antecedent::circular_deg("hue", FuzzySet::bell(283.0, 6.0).unwrap()),
            ],
            "nut",
        );
        assert_eq!(
            r.to_string(),
            "IF (inv1 ≈ 1.40±0.09) AND (hue ≈ 283±6) THEN (part is nut)"
        );
    }
}
