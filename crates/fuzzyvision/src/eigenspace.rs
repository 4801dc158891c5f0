//! PCA eigenspace over energy-normalised image vectors (Murase & Nayar).
//!
//! With `n` training vectors of dimension `d ≫ n` (100 images of ~30 000
//! pixels), the `d × d` covariance matrix is never formed: the eigenvectors
//! come from the small `n × n` Gram matrix `G = X Xᵀ` of the centred vectors
//! (rows of `X`). If `G v = λ v` then `u = Xᵀ v / √λ` is a unit eigenvector of
//! `Xᵀ X` with the same eigenvalue — the "snapshot" method, exact up to
//! rounding, and `O(n² d)` instead of `O(d³)`.
//!
//! ```
//! # fn main() -> fuzzyvision::positioning::Result<()> {
//! use fuzzyvision::eigenspace::Eigenspace;
//! let vectors: Vec<Vec<f32>> = (0..10)
//!     .map(|i| (0..50).map(|j| ((i * j) as f32 * 0.1).sin()).collect())
//!     .collect();
//! let space = Eigenspace::params(3).fit(&vectors)?;
//! let coords = space.project(&vectors[4])?;
//! assert_eq!(coords.len(), 3);
//! assert!(space.explained_variance_ratio().iter().sum::<f64>() <= 1.0 + 1e-9);
//! # Ok(()) }
//! ```

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::positioning::{PositioningError, Result};

/// How an [`Eigenspace`] is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EigenspaceParams {
    /// Number of principal components kept (the paper: 3 or 4).
    pub components: usize,
}

impl EigenspaceParams {
    /// Fits the eigenspace to `vectors` (all of one length, at least
    /// `components + 1` of them, all finite).
    pub fn fit(&self, vectors: &[Vec<f32>]) -> Result<Eigenspace> {
        let n = vectors.len();
        let k = self.components;
        if k == 0 {
            return Err(PositioningError::InvalidParameter(
                "an eigenspace needs at least one component".into(),
            ));
        }
        if n < k + 1 {
            return Err(PositioningError::TooFewSamples {
                samples: n,
                needed: k + 1,
            });
        }
        let d = vectors[0].len();
        if d == 0 {
            return Err(PositioningError::InvalidParameter(
                "image vectors are empty".into(),
            ));
        }
        for v in vectors {
            if v.len() != d {
                return Err(PositioningError::DimensionMismatch {
                    expected: d,
                    found: v.len(),
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(PositioningError::NonFinite("image vector".into()));
            }
        }
        // Mean (f64 accumulation).
        let mut mean64 = vec![0.0f64; d];
        for v in vectors {
            for (m, &x) in mean64.iter_mut().zip(v) {
                *m += x as f64;
            }
        }
        let mean: Vec<f32> = mean64.iter().map(|m| (m / n as f64) as f32).collect();
        let centred: Vec<Vec<f32>> = vectors
            .iter()
            .map(|v| v.iter().zip(&mean).map(|(x, m)| x - m).collect())
            .collect();
        // Gram matrix, upper triangle in parallel.
        let rows: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|i| (i..n).map(|j| dot(&centred[i], &centred[j])).collect())
            .collect();
        let mut gram = DMatrix::<f64>::zeros(n, n);
        for (i, row) in rows.iter().enumerate() {
            for (o, &g) in row.iter().enumerate() {
                gram[(i, i + o)] = g;
                gram[(i + o, i)] = g;
            }
        }
        let total: f64 = (0..n).map(|i| gram[(i, i)]).sum::<f64>() / (n - 1) as f64;
        let eig = SymmetricEigen::new(gram);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut components = Vec::with_capacity(k);
        let mut eigenvalues = Vec::with_capacity(k);
        for &c in order.iter().take(k) {
            let lambda = eig.eigenvalues[c];
            if lambda <= 1e-12 * (total * (n - 1) as f64).max(1e-300) {
                return Err(PositioningError::Degenerate(format!(
                    "the training vectors span fewer than {k} dimensions"
                )));
            }
            let v = eig.eigenvectors.column(c);
            let mut u = vec![0.0f64; d];
            for (i, row) in centred.iter().enumerate() {
                let vi = v[i];
                for (uj, &x) in u.iter_mut().zip(row) {
                    *uj += vi * x as f64;
                }
            }
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
            // Fix the sign: the largest-magnitude entry is positive.
            let big = u
                .iter()
                .copied()
                .max_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap_or(1.0);
            let s = if big < 0.0 { -1.0 } else { 1.0 } / norm;
            components.push(u.iter().map(|x| (x * s) as f32).collect::<Vec<f32>>());
            eigenvalues.push(lambda / (n - 1) as f64);
        }
        Ok(Eigenspace {
            mean,
            components,
            eigenvalues,
            total_variance: total,
        })
    }
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    // Eight f32 lanes, flushed to f64 every block to keep the sum accurate.
    let mut total = 0.0f64;
    for (ca, cb) in a.chunks(1024).zip(b.chunks(1024)) {
        let mut acc = [0.0f32; 8];
        let mut ia = ca.chunks_exact(8);
        let mut ib = cb.chunks_exact(8);
        for (x, y) in (&mut ia).zip(&mut ib) {
            for l in 0..8 {
                acc[l] += x[l] * y[l];
            }
        }
        let mut s: f64 = acc.iter().map(|&v| v as f64).sum();
        for (x, y) in ia.remainder().iter().zip(ib.remainder()) {
            s += (*x * *y) as f64;
        }
        total += s;
    }
    total
}

/// A fitted eigenspace: mean vector, principal directions (unit, orthogonal)
/// and their variances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Eigenspace {
    mean: Vec<f32>,
    components: Vec<Vec<f32>>,
    eigenvalues: Vec<f64>,
    total_variance: f64,
}

impl Eigenspace {
    /// Parameters keeping `components` principal components.
    pub fn params(components: usize) -> EigenspaceParams {
        EigenspaceParams { components }
    }

    /// The vector dimension.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The number of components kept.
    pub fn components(&self) -> usize {
        self.components.len()
    }

    /// The mean training vector.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Principal direction `i` (unit length), an "eigen-image".
    pub fn component(&self, i: usize) -> &[f32] {
        &self.components[i]
    }

    /// The variances along the kept components, largest first.
    pub fn eigenvalues(&self) -> &[f64] {
        &self.eigenvalues
    }

    /// The fraction of the training set's total variance each kept
    /// component explains.
    pub fn explained_variance_ratio(&self) -> Vec<f64> {
        self.eigenvalues
            .iter()
            .map(|l| l / self.total_variance)
            .collect()
    }

    /// Coordinates of `vector` in the eigenspace.
    pub fn project(&self, vector: &[f32]) -> Result<Vec<f64>> {
        if vector.len() != self.dim() {
            return Err(PositioningError::DimensionMismatch {
                expected: self.dim(),
                found: vector.len(),
            });
        }
        let centred: Vec<f32> = vector.iter().zip(&self.mean).map(|(x, m)| x - m).collect();
        let coords: Vec<f64> = self.components.iter().map(|u| dot(u, &centred)).collect();
        if coords.iter().any(|c| !c.is_finite()) {
            return Err(PositioningError::NonFinite("eigenspace projection".into()));
        }
        Ok(coords)
    }

    /// The vector with eigenspace coordinates `coords` (back-projection).
    pub fn reconstruct(&self, coords: &[f64]) -> Vec<f32> {
        let mut v = self.mean.clone();
        for (u, &c) in self.components.iter().zip(coords) {
            for (x, &ui) in v.iter_mut().zip(u) {
                *x += (c as f32) * ui;
            }
        }
        v
    }

    /// Checks internal consistency (for files read from disk).
    pub fn validate(&self) -> Result<()> {
        let d = self.mean.len();
        if d == 0 || self.components.is_empty() || self.components.len() != self.eigenvalues.len() {
            return Err(PositioningError::InvalidParameter(
                "eigenspace has no components or inconsistent sizes".into(),
            ));
        }
        if self.components.iter().any(|c| c.len() != d) {
            return Err(PositioningError::InvalidParameter(
                "eigenspace components differ in length".into(),
            ));
        }
        let finite = self.mean.iter().all(|x| x.is_finite())
            && self.components.iter().flatten().all(|x| x.is_finite())
            && self.eigenvalues.iter().all(|x| x.is_finite())
            && self.total_variance.is_finite();
        if !finite {
            return Err(PositioningError::NonFinite("eigenspace".into()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gram_pca_agrees_with_direct_covariance_eigendecomposition() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (n, d) = (12, 30);
        // Data with a clear spectrum: a few strong directions plus noise.
        let dirs: Vec<Vec<f32>> = (0..3)
            .map(|_| (0..d).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let vectors: Vec<Vec<f32>> = (0..n)
            .map(|_| {
                let a = [
                    rng.random_range(-4.0..4.0f32),
                    rng.random_range(-2.0..2.0f32),
                    rng.random_range(-1.0..1.0f32),
                ];
                (0..d)
                    .map(|j| {
                        a[0] * dirs[0][j]
                            + a[1] * dirs[1][j]
                            + a[2] * dirs[2][j]
                            + rng.random_range(-0.05..0.05f32)
                            + 2.0
                    })
                    .collect()
            })
            .collect();
        let space = Eigenspace::params(3).fit(&vectors).unwrap();
        // Direct: covariance d × d.
        let mut x = DMatrix::<f64>::zeros(n, d);
        for (i, v) in vectors.iter().enumerate() {
            for (j, &e) in v.iter().enumerate() {
                x[(i, j)] = e as f64 - space.mean()[j] as f64;
            }
        }
        let cov = x.transpose() * &x / (n - 1) as f64;
        let eig = SymmetricEigen::new(cov.clone());
        let mut idx: Vec<usize> = (0..d).collect();
        idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let total: f64 = (0..d).map(|i| cov[(i, i)]).sum();
        for (c, &ic) in idx.iter().enumerate().take(3) {
            let lam = eig.eigenvalues[ic];
            assert!(
                (space.eigenvalues()[c] - lam).abs() < 1e-4 * lam,
                "eigenvalue {c}"
            );
            assert!((space.explained_variance_ratio()[c] - lam / total).abs() < 1e-5);
            let u = eig.eigenvectors.column(ic);
            let cosine: f64 = space
                .component(c)
                .iter()
                .zip(u.iter())
                .map(|(&a, &b)| a as f64 * b)
                .sum();
            assert!(cosine.abs() > 1.0 - 1e-5, "direction {c}: {cosine}");
        }
        // Projection then reconstruction recovers in-span vectors closely.
        let coords = space.project(&vectors[5]).unwrap();
        let back = space.reconstruct(&coords);
        let err: f32 = back
            .iter()
            .zip(&vectors[5])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.2, "reconstruction error {err}");
    }

    #[test]
    fn bad_training_sets_are_errors() {
        let v = vec![vec![1.0f32, 2.0, 3.0]; 3];
        assert!(matches!(
            Eigenspace::params(3).fit(&v),
            Err(PositioningError::TooFewSamples { .. })
        ));
        assert!(matches!(
            Eigenspace::params(1).fit(&v),
            Err(PositioningError::Degenerate(_))
        ));
        let mismatched = vec![vec![1.0f32, 2.0], vec![1.0], vec![0.0, 3.0]];
        assert!(Eigenspace::params(1).fit(&mismatched).is_err());
        let nan = vec![vec![1.0f32, f32::NAN], vec![1.0, 0.0], vec![0.0, 3.0]];
        assert!(Eigenspace::params(1).fit(&nan).is_err());
        let ok = vec![vec![1.0f32, 2.0], vec![1.0, 0.0], vec![0.0, 3.0]];
        let s = Eigenspace::params(1).fit(&ok).unwrap();
        assert!(s.project(&[1.0]).is_err());
    }
}
