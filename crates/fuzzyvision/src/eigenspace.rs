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

/// `(Σ |x|, Σ x²)`: f32 in eight lanes per block of 1024 entries (vectorises),
/// f64 across blocks.
fn abs_and_square_sums(x: &[f32]) -> (f64, f64) {
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for block in x.chunks(1024) {
        let (mut a, mut b) = ([0.0f32; 8], [0.0f32; 8]);
        let mut lanes = block.chunks_exact(8);
        for c in &mut lanes {
            for l in 0..8 {
                a[l] += c[l].abs();
                b[l] += c[l] * c[l];
            }
        }
        for &v in lanes.remainder() {
            a[0] += v.abs();
            b[0] += v * v;
        }
        s1 += a.iter().map(|&v| v as f64).sum::<f64>();
        s2 += b.iter().map(|&v| v as f64).sum::<f64>();
    }
    (s1, s2)
}

/// Entries per block of [`weighted_gram`]: sums within a block are f32 (8
/// lanes, 64 terms each), across blocks f64.
const GRAM_BLOCK: usize = 512;

/// The upper triangle, row by row (`(p, q)` for `p ≤ q`), of the weighted
/// Gram matrix `Σⱼ wⱼ·rows[p][j]·rows[q][j]` — the normal equations of a
/// weighted least-squares fit in one blocked pass over the entries, the
/// weighted rows of a block staying in the L1 cache. Every row has `w`'s
/// length. Compiled for AVX2 with FMA when the CPU has them (the same sums
/// up to rounding).
fn weighted_gram(rows: &[&[f32]], w: &[f32]) -> Vec<f64> {
    assert!(rows.iter().all(|r| r.len() == w.len()), "row lengths");
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above;
            // every row has `w.len()` entries, asserted above.
            return unsafe { weighted_gram_avx2(rows, w) };
        }
    }
    weighted_gram_portable(rows, w)
}

/// Index of `(p, q)`, `p ≤ q`, in a `k × k` upper triangle stored row by row.
fn triangle_index(k: usize, p: usize, q: usize) -> usize {
    p * k - p * (p + 1) / 2 + q
}

/// The rows of one block multiplied by the weights, into `wb` (`k` slots of
/// [`GRAM_BLOCK`]).
#[inline(always)]
fn weigh_block(rows: &[&[f32]], w: &[f32], start: usize, len: usize, wb: &mut [f32]) {
    let ws = &w[start..start + len];
    for (p, row) in rows.iter().enumerate() {
        let dst = &mut wb[p * GRAM_BLOCK..p * GRAM_BLOCK + len];
        for ((d, &r), &wj) in dst.iter_mut().zip(&row[start..start + len]).zip(ws) {
            *d = r * wj;
        }
    }
}

fn weighted_gram_portable(rows: &[&[f32]], w: &[f32]) -> Vec<f64> {
    let (k, n) = (rows.len(), w.len());
    let mut out = vec![0.0f64; k * (k + 1) / 2];
    let mut wb = vec![0.0f32; k * GRAM_BLOCK];
    let mut start = 0;
    while start < n {
        let len = GRAM_BLOCK.min(n - start);
        weigh_block(rows, w, start, len, &mut wb);
        for p in 0..k {
            let a = &wb[p * GRAM_BLOCK..p * GRAM_BLOCK + len];
            for (q, row) in rows.iter().enumerate().skip(p) {
                out[triangle_index(k, p, q)] += dot(a, &row[start..start + len]);
            }
        }
        start += len;
    }
    out
}

/// [`weighted_gram`] with AVX2/FMA: tiles of two weighted rows by four
/// rows (eight independent 8-lane accumulators, enough to hide the FMA
/// latency), the two rows weighted on the fly (no weighted copy: the
/// block's rows and weights, 22 KB for ten rows, stay in L1). Every entry
/// is summed in the same order as by one row pair alone — lane by lane,
/// then the lanes in order — so the tiling does not change a bit of the
/// result.
///
/// # Safety
/// The CPU must support AVX2 and FMA; every row must have `w.len()` entries.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn weighted_gram_avx2(rows: &[&[f32]], w: &[f32]) -> Vec<f64> {
    use std::arch::x86_64::*;
    let (k, n) = (rows.len(), w.len());
    let mut out = vec![0.0f64; k * (k + 1) / 2];
    let hsum = |v: __m256| -> f32 {
        let mut lanes = [0.0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), v);
        lanes.iter().sum()
    };
    let mut start = 0;
    while start < n {
        let len = GRAM_BLOCK.min(n - start);
        let full = len / 8 * 8;
        let ws = &w[start..start + len];
        let mut p = 0;
        while p < k {
            let pr = (k - p).min(2);
            // A last single weighted row is paired with itself (discarded).
            let a: [&[f32]; 2] =
                std::array::from_fn(|s| &rows[(p + s).min(k - 1)][start..start + len]);
            // Columns from p: the first tile's (p + 1, p) is below the
            // diagonal and discarded.
            let mut q = p;
            while q < k {
                let g = (k - q).min(4);
                // Groups of fewer than four repeat the last row (discarded).
                let b: [&[f32]; 4] =
                    std::array::from_fn(|t| &rows[(q + t).min(k - 1)][start..start + len]);
                let mut acc = [[_mm256_setzero_ps(); 4]; 2];
                let mut i = 0;
                while i < full {
                    // SAFETY: i + 8 <= full <= len, the length of `ws` and
                    // of every `a[s]` and `b[t]`.
                    let wv = _mm256_loadu_ps(ws.as_ptr().add(i));
                    let a0 = _mm256_mul_ps(_mm256_loadu_ps(a[0].as_ptr().add(i)), wv);
                    let a1 = _mm256_mul_ps(_mm256_loadu_ps(a[1].as_ptr().add(i)), wv);
                    for t in 0..4 {
                        let bv = _mm256_loadu_ps(b[t].as_ptr().add(i));
                        acc[0][t] = _mm256_fmadd_ps(a0, bv, acc[0][t]);
                        acc[1][t] = _mm256_fmadd_ps(a1, bv, acc[1][t]);
                    }
                    i += 8;
                }
                for (s, (acc, a)) in acc.iter().zip(&a).enumerate().take(pr) {
                    for t in (p + s).saturating_sub(q)..g {
                        let mut sum = hsum(acc[t]) as f64;
                        for i in full..len {
                            sum += (a[i] * ws[i] * b[t][i]) as f64;
                        }
                        out[triangle_index(k, p + s, q + t)] += sum;
                    }
                }
                q += g;
            }
            p += pr;
        }
        start += len;
    }
    out
}

/// An eigenspace's mean and components restricted to some entries
/// ([`Eigenspace::restricted`]): the robust fit on those entries only.
#[derive(Debug, Clone, PartialEq)]
pub struct Restricted {
    /// The mean, then the components, each restricted.
    basis: Vec<Vec<f32>>,
}

impl Restricted {
    /// The number of entries.
    pub fn len(&self) -> usize {
        self.basis[0].len()
    }

    /// Whether no entry is kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// [`Eigenspace::project_robust`] of a vector given on the restricted
    /// entries (in their order); `ε` relative as there.
    pub fn fit_robust(
        &self,
        x: &[f32],
        weights: Option<&[f32]>,
        iterations: usize,
        epsilon: f64,
    ) -> Result<RobustFit> {
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(PositioningError::InvalidParameter(format!(
                "robust epsilon must be positive, got {epsilon}"
            )));
        }
        let (s1, s2) = abs_and_square_sums(x);
        let eps = (epsilon * s2 / s1.max(1e-300)).max(1e-12) as f32;
        self.fit_robust_with_eps(x, weights, iterations, eps)
    }

    fn fit_robust_with_eps(
        &self,
        x: &[f32],
        weights: Option<&[f32]>,
        iterations: usize,
        eps: f32,
    ) -> Result<RobustFit> {
        let n = self.len();
        if x.len() != n || weights.is_some_and(|w| w.len() != n) {
            return Err(PositioningError::DimensionMismatch {
                expected: n,
                found: x.len(),
            });
        }
        let basis = &self.basis;
        let m = basis.len();
        let mut w: Vec<f32> = match weights {
            Some(w) => w.to_vec(),
            None => vec![1.0; n],
        };
        let mut beta = vec![0.0f64; m];
        let mut res = x.to_vec();
        // The basis and the vector: one weighted Gram matrix gives the
        // normal equations and their right-hand side.
        let rows: Vec<&[f32]> = basis
            .iter()
            .map(Vec::as_slice)
            .chain(std::iter::once(x))
            .collect();
        let k = m + 1;
        let at = |p: usize, q: usize| triangle_index(k, p, q);
        for _ in 0..iterations.max(1) {
            let g = weighted_gram(&rows, &w);
            let mut a = DMatrix::<f64>::zeros(m, m);
            let mut rhs = nalgebra::DVector::<f64>::zeros(m);
            for p in 0..m {
                rhs[p] = g[at(p, m)];
                for q in p..m {
                    let v = g[at(p, q)];
                    a[(p, q)] = v;
                    a[(q, p)] = v;
                }
            }
            let solved = match a.clone().cholesky() {
                Some(c) => c.solve(&rhs),
                None => match a.lu().solve(&rhs) {
                    Some(x) => x,
                    None => break,
                },
            };
            if solved.iter().any(|v| !v.is_finite()) {
                break;
            }
            beta.iter_mut()
                .zip(solved.iter())
                .for_each(|(b, s)| *b = *s);
            let b32: Vec<f32> = beta.iter().map(|&b| b as f32).collect();
            residual_and_weights(x, basis, &b32, eps, &mut res, &mut w);
        }
        let scale = beta[0];
        let coords: Vec<f64> = beta[1..].iter().map(|b| b / scale).collect();
        Ok(RobustFit {
            coords,
            scale,
            residual: res,
            weights: w,
            epsilon: eps,
        })
    }
}

/// `res = x − Σₚ b[p]·basis[p]` (subtracted in the order of `p`) and the
/// IRLS weights `w = 1 / max(|res|, ε)`, in blocks that stay in L1 (one
/// pass instead of one per basis vector; compiled for AVX2 when the CPU has
/// it — the same operations per entry, so the same values).
fn residual_and_weights(
    x: &[f32],
    basis: &[Vec<f32>],
    b: &[f32],
    eps: f32,
    res: &mut [f32],
    w: &mut [f32],
) {
    assert!(
        res.len() == x.len()
            && w.len() == x.len()
            && basis.len() == b.len()
            && basis.iter().all(|u| u.len() == x.len()),
        "residual lengths"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { residual_and_weights_avx2(x, basis, b, eps, res, w) };
            return;
        }
    }
    residual_and_weights_impl(x, basis, b, eps, res, w)
}

/// [`residual_and_weights_impl`] in AVX2 intrinsics: eight entries at a
/// time kept in a register through all the basis vectors (no stores in
/// between); the same operations per entry in the same order (`maxps`
/// returns its second operand, ε, for a NaN, as `f32::max` does), so the
/// same values.
///
/// # Safety
/// The CPU must support AVX2; the slices' lengths as asserted by
/// [`residual_and_weights`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn residual_and_weights_avx2(
    x: &[f32],
    basis: &[Vec<f32>],
    b: &[f32],
    eps: f32,
    res: &mut [f32],
    w: &mut [f32],
) {
    use std::arch::x86_64::*;
    let n = x.len();
    let full = n / 8 * 8;
    let (one, epsv) = (_mm256_set1_ps(1.0), _mm256_set1_ps(eps));
    let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let mut i = 0;
    while i < full {
        // SAFETY: i + 8 <= full <= n, the length of every slice.
        let mut r = _mm256_loadu_ps(x.as_ptr().add(i));
        for (u, &bp) in basis.iter().zip(b) {
            let prod = _mm256_mul_ps(_mm256_set1_ps(bp), _mm256_loadu_ps(u.as_ptr().add(i)));
            r = _mm256_sub_ps(r, prod);
        }
        _mm256_storeu_ps(res.as_mut_ptr().add(i), r);
        let m = _mm256_max_ps(_mm256_and_ps(r, abs_mask), epsv);
        _mm256_storeu_ps(w.as_mut_ptr().add(i), _mm256_div_ps(one, m));
        i += 8;
    }
    for j in full..n {
        let mut r = x[j];
        for (u, &bp) in basis.iter().zip(b) {
            r -= bp * u[j];
        }
        res[j] = r;
        w[j] = 1.0 / r.abs().max(eps);
    }
}

#[inline(always)]
fn residual_and_weights_impl(
    x: &[f32],
    basis: &[Vec<f32>],
    b: &[f32],
    eps: f32,
    res: &mut [f32],
    w: &mut [f32],
) {
    const BLOCK: usize = 256;
    let n = x.len();
    let mut start = 0;
    while start < n {
        let end = (start + BLOCK).min(n);
        let r = &mut res[start..end];
        r.copy_from_slice(&x[start..end]);
        for (u, &bp) in basis.iter().zip(b) {
            for (r, &u) in r.iter_mut().zip(&u[start..end]) {
                *r -= bp * u;
            }
        }
        for (wj, r) in w[start..end].iter_mut().zip(r.iter()) {
            *wj = 1.0 / r.abs().max(eps);
        }
        start = end;
    }
}

/// The result of [`Eigenspace::project_robust`].
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// Eigenspace coordinates (comparable with [`Eigenspace::project`]).
    pub coords: Vec<f64>,
    /// The fitted scale `s` of the mean (≈ 1 for an unoccluded vector).
    pub scale: f64,
    /// `vector − (s·mean + Σ bᵢ uᵢ)`, per entry.
    pub residual: Vec<f32>,
    /// The final IRLS weights `1 / max(|residual|, ε)`.
    pub weights: Vec<f32>,
    /// The absolute `ε` used.
    pub epsilon: f32,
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

    /// Occlusion-robust coordinates of `vector` (Black & Jepson's robust
    /// eigenspace matching, an L1 fit by iteratively reweighted least squares).
    ///
    /// The vector is modelled as `s·mean + Σ bᵢ uᵢ` on the pixels that fit;
    /// pixels that do not (an occluder, a neighbour, a highlight) lose weight
    /// as `1 / max(|residual|, ε)`, so the fit minimises the sum of absolute
    /// residuals rather than of squares: a region that is wrong in the image
    /// pulls the coordinates by its *boundary*, not by its area. The free
    /// scale `s` absorbs what energy normalisation does to a vector with
    /// missing pixels (the remaining ones are scaled up); the coordinates
    /// returned are `b / s`, comparable with [`Eigenspace::project`]. `ε` is
    /// `epsilon` times the typical magnitude of the vector's entries
    /// (`Σ x² / Σ |x|`; for a binary silhouette, its foreground level).
    /// `weights` warm-starts the iteration (e.g. from the previous servo
    /// step or alignment iteration); `None` starts from the plain projection.
    pub fn project_robust(
        &self,
        vector: &[f32],
        weights: Option<&[f32]>,
        iterations: usize,
        epsilon: f64,
    ) -> Result<RobustFit> {
        let d = self.dim();
        if vector.len() != d {
            return Err(PositioningError::DimensionMismatch {
                expected: d,
                found: vector.len(),
            });
        }
        if let Some(w) = weights {
            if w.len() != d {
                return Err(PositioningError::DimensionMismatch {
                    expected: d,
                    found: w.len(),
                });
            }
        }
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(PositioningError::InvalidParameter(format!(
                "robust epsilon must be positive, got {epsilon}"
            )));
        }
        let (s1, s2) = abs_and_square_sums(vector);
        let eps = (epsilon * s2 / s1.max(1e-300)).max(1e-12) as f32;
        // The fit only involves the entries where some basis vector is
        // non-zero (the part's neighbourhood, for a silhouette channel);
        // elsewhere the reconstruction is zero and the residual is the entry.
        let support = self.support();
        let restricted = self.restricted(&support)?;
        let x: Vec<f32> = support.iter().map(|&j| vector[j]).collect();
        let w0: Option<Vec<f32>> = weights.map(|w| support.iter().map(|&j| w[j]).collect());
        let fit = restricted.fit_robust_with_eps(&x, w0.as_deref(), iterations, eps)?;
        let mut residual = vector.to_vec();
        let mut w: Vec<f32> = vector.iter().map(|r| 1.0 / r.abs().max(eps)).collect();
        for (k, &j) in support.iter().enumerate() {
            residual[j] = fit.residual[k];
            w[j] = fit.weights[k];
        }
        // A vector that is not like the training vectors at all (no part in
        // view): fall back to the plain projection.
        if !(fit.scale.is_finite() && fit.scale > 0.2) {
            return Ok(RobustFit {
                coords: self.project(vector)?,
                scale: 1.0,
                residual,
                weights: w,
                epsilon: eps,
            });
        }
        Ok(RobustFit {
            residual,
            weights: w,
            ..fit
        })
    }

    /// The entries where the mean or some component is non-zero.
    pub fn support(&self) -> Vec<usize> {
        let peak = std::iter::once(&self.mean)
            .chain(&self.components)
            .flat_map(|b| b.iter())
            .fold(0.0f32, |a, &v| a.max(v.abs()));
        let tiny = 1e-6 * peak;
        let mut inside = vec![false; self.dim()];
        for b in std::iter::once(&self.mean).chain(&self.components) {
            for (i, &v) in inside.iter_mut().zip(b) {
                *i |= v.abs() > tiny;
            }
        }
        (0..self.dim()).filter(|&j| inside[j]).collect()
    }

    /// The mean and components restricted to `entries` (indices into the
    /// vector), for robust fits of vectors sampled only there.
    pub fn restricted(&self, entries: &[usize]) -> Result<Restricted> {
        if let Some(&bad) = entries.iter().find(|&&j| j >= self.dim()) {
            return Err(PositioningError::DimensionMismatch {
                expected: self.dim(),
                found: bad + 1,
            });
        }
        Ok(Restricted {
            basis: std::iter::once(&self.mean)
                .chain(&self.components)
                .map(|b| entries.iter().map(|&j| b[j]).collect())
                .collect(),
        })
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
    fn robust_projection_ignores_a_corrupted_block() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let d = 400;
        // Non-negative, sparse-ish vectors like silhouettes: a mean shape
        // plus two modes, each supported on part of the entries.
        let base: Vec<f32> = (0..d).map(|j| if j % 3 == 0 { 0.0 } else { 1.0 }).collect();
        let modes: Vec<Vec<f32>> = (0..2)
            .map(|_| {
                (0..d)
                    .map(|j| base[j] * rng.random_range(-0.3..0.3f32))
                    .collect()
            })
            .collect();
        let make = |a: [f32; 2]| -> Vec<f32> {
            (0..d)
                .map(|j| base[j] + a[0] * modes[0][j] + a[1] * modes[1][j])
                .collect()
        };
        let vectors: Vec<Vec<f32>> = (0..20)
            .map(|_| make([rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]))
            .collect();
        let space = Eigenspace::params(2).fit(&vectors).unwrap();
        let clean = make([0.4, -0.6]);
        let want = space.project(&clean).unwrap();
        // Clean: the robust coordinates are the plain ones.
        let fit = space.project_robust(&clean, None, 10, 0.05).unwrap();
        for (a, b) in fit.coords.iter().zip(&want) {
            assert!(
                (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                "{:?} vs {want:?}",
                fit.coords
            );
        }
        assert!((fit.scale - 1.0).abs() < 1e-3, "{}", fit.scale);
        // 15 % of the entries zeroed (occluded) and the rest scaled up
        // (energy normalisation): plain projection is off, robust is not.
        let mut occluded = clean.clone();
        occluded[..60].iter_mut().for_each(|v| *v = 0.0);
        occluded.iter_mut().for_each(|v| *v *= 1.1);
        let plain = space.project(&occluded).unwrap();
        let fit = space.project_robust(&occluded, None, 30, 0.01).unwrap();
        let dist = |c: &[f64]| {
            c.iter()
                .zip(&want)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        assert!(dist(&plain) > 0.3, "plain {plain:?} vs {want:?}");
        assert!(
            dist(&fit.coords) < 0.05 * dist(&plain),
            "robust {:?} vs {want:?}",
            fit.coords
        );
        assert!((fit.scale - 1.1).abs() < 0.01, "{}", fit.scale);
        // The occluded entries are the ones with large residuals.
        assert!(fit.residual[..60].iter().filter(|r| r.abs() > 0.5).count() > 30);
        assert!(space
            .project_robust(&occluded[..10], None, 3, 0.05)
            .is_err());
        assert!(space.project_robust(&occluded, None, 3, 0.0).is_err());
    }

    #[test]
    fn weighted_gram_matches_the_direct_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // Lengths across block and lane boundaries; 1 to 10 rows.
        for (k, n) in [(1, 5), (3, 8), (6, 513), (10, 1300), (9, 4900)] {
            let rows: Vec<Vec<f32>> = (0..k)
                .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0f32)).collect())
                .collect();
            let w: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..5.0f32)).collect();
            let refs: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
            let fast = weighted_gram(&refs, &w);
            let portable = weighted_gram_portable(&refs, &w);
            assert_eq!(fast.len(), k * (k + 1) / 2);
            for p in 0..k {
                for q in p..k {
                    let direct: f64 = (0..n)
                        .map(|j| w[j] as f64 * rows[p][j] as f64 * rows[q][j] as f64)
                        .sum();
                    let tol = 1e-5 * (1.0 + direct.abs()) + 1e-6 * n as f64;
                    for got in [
                        fast[triangle_index(k, p, q)],
                        portable[triangle_index(k, p, q)],
                    ] {
                        assert!(
                            (got - direct).abs() < tol,
                            "k {k} n {n} ({p},{q}): {got} vs {direct}"
                        );
                    }
                }
            }
        }
    }

    /// The summation order `weighted_gram_avx2` promises, in scalars: per
    /// block and entry, eight lanes of fused multiply-adds over the block's
    /// whole chunks of eight, the lanes summed in order, the tail in f64.
    fn gram_in_lane_order(rows: &[&[f32]], w: &[f32]) -> Vec<f64> {
        let (k, n) = (rows.len(), w.len());
        let mut out = vec![0.0f64; k * (k + 1) / 2];
        for start in (0..n).step_by(GRAM_BLOCK) {
            let len = GRAM_BLOCK.min(n - start);
            let full = len / 8 * 8;
            for p in 0..k {
                let a: Vec<f32> = (start..start + len).map(|j| rows[p][j] * w[j]).collect();
                for q in p..k {
                    let b = &rows[q][start..start + len];
                    let mut lanes = [0.0f32; 8];
                    for i in (0..full).step_by(8) {
                        for (l, lane) in lanes.iter_mut().enumerate() {
                            *lane = a[i + l].mul_add(b[i + l], *lane);
                        }
                    }
                    let mut s = lanes.iter().sum::<f32>() as f64;
                    for i in full..len {
                        s += (a[i] * b[i]) as f64;
                    }
                    out[triangle_index(k, p, q)] += s;
                }
            }
        }
        out
    }

    #[test]
    fn tiled_weighted_gram_keeps_the_lane_order_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
                return;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            // Odd and even row counts (a last untiled row), tails, blocks.
            for (k, n) in [(1, 9), (2, 7), (5, 100), (10, 4900), (9, 1937), (11, 1030)] {
                let rows: Vec<Vec<f32>> = (0..k)
                    .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0f32)).collect())
                    .collect();
                let w: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..5.0f32)).collect();
                let refs: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
                let fast = weighted_gram(&refs, &w);
                let reference = gram_in_lane_order(&refs, &w);
                for (i, (a, b)) in fast.iter().zip(&reference).enumerate() {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "k {k} n {n} entry {i}: {a} vs {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn residual_and_weights_match_the_plain_loops_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for (m, n) in [(1, 3), (9, 4900), (4, 1001)] {
            let basis: Vec<Vec<f32>> = (0..m)
                .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0f32)).collect())
                .collect();
            let mut x: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0f32)).collect();
            x[n / 2] = f32::NAN;
            let b: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0..1.0f32)).collect();
            let eps = 0.05;
            let (mut res, mut w) = (vec![0.0; n], vec![0.0; n]);
            residual_and_weights(&x, &basis, &b, eps, &mut res, &mut w);
            let (mut res2, mut w2) = (vec![0.0; n], vec![0.0; n]);
            residual_and_weights_impl(&x, &basis, &b, eps, &mut res2, &mut w2);
            for j in 0..n {
                let mut r = x[j];
                for p in 0..m {
                    r -= b[p] * basis[p][j];
                }
                let wj = 1.0 / r.abs().max(eps);
                assert_eq!(res[j].to_bits(), r.to_bits(), "m {m} n {n} residual {j}");
                assert_eq!(w[j].to_bits(), wj.to_bits(), "m {m} n {n} weight {j}");
                assert_eq!(res2[j].to_bits(), r.to_bits(), "portable residual {j}");
                assert_eq!(w2[j].to_bits(), wj.to_bits(), "portable weight {j}");
            }
        }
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
