//! Projective invariants: a conic with two or three lines, and a pair of coplanar conics.
//!
//! * Conic and two lines (paper Eq. 3):
//!   `I(C, l1, l2) = (l1ᵀC⁻¹l2)² / ((l1ᵀC⁻¹l1)(l2ᵀC⁻¹l2))`.
//!   Unchanged by rescaling C or either line, and by any homography. It is
//!   symmetric in `l1, l2`; it can be negative (one line cuts the conic, the
//!   other misses it).
//! * Conic and three lines (Eqs. 4–6): `[I(C,l1,l2), I(C,l1,l3), I(C,l2,l3)]`
//!   — the order of the lines matters; the caller puts a configuration in a
//!   canonical order (or indexes all orders).
//! * Pair of conics: with `Ĉ = C / cbrt(det C)`, `I1 = tr(Ĉ1⁻¹Ĉ2)`,
//!   `I2 = tr(Ĉ2⁻¹Ĉ1)`. Swapping the conics swaps I1 and I2.
//!
//! Every computation first moves to conditioned coordinates (a similarity
//! that centres and scales the conic, which leaves the invariants unchanged),
//! then checks for degeneracy with scale-free tolerances. Degenerate inputs
//! return a [`GeometryError`]; no NaN or infinity is ever returned.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::{
    conic_inverse, det_normalize, normalize_conic, unit, GeometryError, Result, DEGENERACY_EPS,
};

/// Smallest accepted normalised tangency `|lᵀC⁻¹l| / ‖C⁻¹‖` (unit line, unit
/// conic, conditioned coordinates) — below it the line counts as tangent.
pub const TANGENCY_EPS: f64 = 1e-9;

/// Conditioning similarity for a conic: for a central conic, moves its centre
/// to the origin and scales its size to about 1; identity otherwise.
/// Returns `T⁻¹` (so that `C̃ = T⁻ᵀ C T⁻¹` and `l̃ = T⁻ᵀ l`: we return `T⁻¹` whose
/// transpose maps lines and which conjugates conics).
fn conic_frame_inv(c: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let c = normalize_conic(c)?;
    let (a, b, cc) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
    let (d, e) = (c[(0, 2)], c[(1, 2)]);
    let det2 = a * cc - b * b;
    let s2 = a * a + cc * cc + 2.0 * b * b;
    if det2.abs() <= 1e-12 * s2 {
        return Ok(Matrix3::identity());
    }
    let x0 = (b * e - cc * d) / det2;
    let y0 = (b * d - a * e) / det2;
    let fc = d * x0 + e * y0 + c[(2, 2)];
    let lam = s2.sqrt();
    let mut size = (fc.abs() / lam).sqrt();
    if !(size.is_finite() && size > 1e-12) {
        size = 1.0;
    }
    if !(x0.is_finite() && y0.is_finite()) {
        return Ok(Matrix3::identity());
    }
    // T: x̃ = (x - x0)/size. T⁻¹: x = size x̃ + x0.
    Ok(Matrix3::new(size, 0.0, x0, 0.0, size, y0, 0.0, 0.0, 1.0))
}

#[derive(Debug, Clone)]
struct Conditioned {
    c_inv: Matrix3<f64>,
    t_inv: Matrix3<f64>,
}

impl Conditioned {
    fn new(c: &Matrix3<f64>) -> Result<Conditioned> {
        let t_inv = conic_frame_inv(c)?;
        // C̃ = T⁻ᵀ C T⁻¹ in the new coordinates x̃ = T x: x = T⁻¹ x̃.
        let ct = t_inv.transpose() * normalize_conic(c)? * t_inv;
        let c_inv = conic_inverse(&ct)?;
        Ok(Conditioned {
            c_inv: c_inv / c_inv.norm(),
            t_inv,
        })
    }

    fn line(&self, l: &Vector3<f64>) -> Result<Vector3<f64>> {
        // Lines: l̃ = T⁻ᵀ l.
        unit(&(self.t_inv.transpose() * unit(l, "line")?), "line")
    }

    fn q(&self, l: &Vector3<f64>, m: &Vector3<f64>) -> f64 {
        l.dot(&(self.c_inv * m))
    }
}

fn checked_two(cond: &Conditioned, l1: &Vector3<f64>, l2: &Vector3<f64>) -> Result<f64> {
    if l1.cross(l2).norm() <= DEGENERACY_EPS {
        return Err(GeometryError::CoincidentLines);
    }
    let q11 = cond.q(l1, l1);
    let q22 = cond.q(l2, l2);
    if q11.abs() <= TANGENCY_EPS || q22.abs() <= TANGENCY_EPS {
        return Err(GeometryError::TangentLine);
    }
    let q12 = cond.q(l1, l2);
    let i = q12 * q12 / (q11 * q22);
    if i.is_finite() {
        Ok(i)
    } else {
        Err(GeometryError::NonFinite("invariant"))
    }
}

/// How far a line is from tangency to a conic: `|lᵀC⁻¹l| / ‖C⁻¹‖` for a unit
/// line and a unit conic in the conic's conditioned frame (0 = tangent; about
/// 1 for a line through the centre of an ellipse, small for lines far away).
/// Callers may demand a margin larger than [`TANGENCY_EPS`] for noisy data.
pub fn tangency(c: &Matrix3<f64>, l: &Vector3<f64>) -> Result<f64> {
    let cond = ConditionedConic::new(c)?;
    Ok(cond.tangency(&cond.line(l)?))
}

/// A conic moved to its conditioned frame once (a normalisation, a
/// conditioning similarity and an inverse), so that many lines can be
/// measured against it: [`conic_three_lines`] and [`tangency`] give exactly
/// the values of [`ConditionedConic::three_lines`] and
/// [`ConditionedConic::tangency`] on the lines of [`ConditionedConic::line`].
#[derive(Debug, Clone)]
pub struct ConditionedConic(Conditioned);

impl ConditionedConic {
    /// Conditions `c`; errors as [`conic_two_lines`] for a degenerate conic.
    pub fn new(c: &Matrix3<f64>) -> Result<ConditionedConic> {
        Conditioned::new(c).map(ConditionedConic)
    }

    /// A line in the conic's conditioned frame (unit vector); errors for a
    /// zero or non-finite line.
    pub fn line(&self, l: &Vector3<f64>) -> Result<Vector3<f64>> {
        self.0.line(l)
    }

    /// Normalised tangency (see [`tangency`]) of a conditioned line.
    pub fn tangency(&self, l: &Vector3<f64>) -> f64 {
        self.0.q(l, l).abs()
    }

    /// The three invariants (see [`conic_three_lines`]) of three conditioned lines.
    pub fn three_lines(&self, l: &[Vector3<f64>; 3]) -> Result<[f64; 3]> {
        let cond = &self.0;
        let i1 = checked_two(cond, &l[0], &l[1])?;
        let i2 = checked_two(cond, &l[0], &l[2])?;
        let i3 = checked_two(cond, &l[1], &l[2])?;
        let det = Matrix3::from_columns(l).determinant();
        if det.abs() <= DEGENERACY_EPS {
            return Err(GeometryError::ConcurrentLines);
        }
        Ok([i1, i2, i3])
    }
}

/// The conic–two-line invariant `I(C, l1, l2)` (paper Eq. 3).
///
/// Errors: [`GeometryError::DegenerateConic`] (det C ≈ 0),
/// [`GeometryError::TangentLine`] (`lᵀC⁻¹l ≈ 0`),
/// [`GeometryError::CoincidentLines`] (the invariant would be trivially 1),
/// and non-finite or zero inputs.
///
/// ```
/// # fn main() -> Result<(), fuzzyvision::geometry::GeometryError> {
/// use fuzzyvision::geometry::Ellipse;
/// use fuzzyvision::invariants::conic_two_lines;
/// use nalgebra::Vector3;
/// let c = Ellipse::new([0.0, 0.0], 1.0, 1.0, 0.0)?.to_conic(); // unit circle
/// let x0 = Vector3::new(1.0, 0.0, 0.0); // x = 0
/// let y0 = Vector3::new(0.0, 1.0, 0.0); // y = 0
/// assert!(conic_two_lines(&c, &x0, &y0)?.abs() < 1e-12); // conjugate diameters
/// # Ok(()) }
/// ```
pub fn conic_two_lines(c: &Matrix3<f64>, l1: &Vector3<f64>, l2: &Vector3<f64>) -> Result<f64> {
    let cond = Conditioned::new(c)?;
    checked_two(&cond, &cond.line(l1)?, &cond.line(l2)?)
}

/// The three invariants of a conic and three lines (paper Eqs. 4–6):
/// `[I(C,l1,l2), I(C,l1,l3), I(C,l2,l3)]`.
///
/// Errors as [`conic_two_lines`], plus [`GeometryError::ConcurrentLines`]
/// when the three lines pass through one point (the three values are then
/// functionally dependent and the configuration carries only two).
pub fn conic_three_lines(c: &Matrix3<f64>, lines: &[Vector3<f64>; 3]) -> Result<[f64; 3]> {
    let cond = ConditionedConic::new(c)?;
    cond.three_lines(&[
        cond.line(&lines[0])?,
        cond.line(&lines[1])?,
        cond.line(&lines[2])?,
    ])
}

/// The two invariants of a pair of coplanar conics:
/// `[tr(Ĉ1⁻¹Ĉ2), tr(Ĉ2⁻¹Ĉ1)]` with `Ĉ = C / cbrt(det C)`.
///
/// Errors: a degenerate conic, and [`GeometryError::CoincidentConics`] (the
/// invariants would be trivially `(3, 3)`).
pub fn conic_pair(c1: &Matrix3<f64>, c2: &Matrix3<f64>) -> Result<[f64; 2]> {
    // One common conditioning frame (from the first conic) for both.
    let t_inv = conic_frame_inv(c1)?;
    let k1 = t_inv.transpose() * normalize_conic(c1)? * t_inv;
    let k2 = t_inv.transpose() * normalize_conic(c2)? * t_inv;
    let h1 = det_normalize(&k1)?;
    let h2 = det_normalize(&k2)?;
    if (h1 - h2).norm() <= 1e-9 * h1.norm() {
        return Err(GeometryError::CoincidentConics);
    }
    let h1i = h1.try_inverse().ok_or(GeometryError::DegenerateConic)?;
    let h2i = h2.try_inverse().ok_or(GeometryError::DegenerateConic)?;
    let i1 = (h1i * h2).trace();
    let i2 = (h2i * h1).trace();
    if i1.is_finite() && i2.is_finite() {
        Ok([i1, i2])
    } else {
        Err(GeometryError::NonFinite("conic pair invariant"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::strategies::homography;
    use crate::geometry::Ellipse;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, RngSeed};

    fn cfg() -> Config {
        Config {
            cases: 256,
            rng_algorithm: RngAlgorithm::ChaCha,
            rng_seed: RngSeed::Fixed(0x5eed_f00d),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn ellipse() -> impl Strategy<Value = Ellipse> {
        (
            -50.0f64..50.0,
            -50.0f64..50.0,
            8.0f64..40.0,
            0.4f64..1.0,
            -1.6f64..1.6,
        )
            .prop_map(|(x, y, a, r, t)| Ellipse::new([x, y], a, a * r, t).unwrap())
    }

    fn line() -> impl Strategy<Value = Vector3<f64>> {
        (-3.2f64..3.2, -80.0f64..80.0).prop_map(|(t, d)| Vector3::new(t.cos(), t.sin(), d))
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(1e-3)
    }

    proptest! {
        #![proptest_config(cfg())]

        #[test]
        fn conic_lines_invariant_under_homography(
            e in ellipse(), l1 in line(), l2 in line(), l3 in line(), h in homography()
        ) {
            let c = e.to_conic();
            let lines = [l1, l2, l3];
            // Non-degenerate configurations only: lines clearly away from tangency,
            // pairwise distinct and not concurrent.
            for l in &lines {
                prop_assume!(tangency(&c, l).unwrap() > 1e-3);
            }
            let before = conic_three_lines(&c, &lines);
            prop_assume!(before.is_ok());
            let before = before.unwrap();
            let c2 = h.apply_conic(&c);
            let lines2 = [h.apply_line(&l1), h.apply_line(&l2), h.apply_line(&l3)];
            let after = conic_three_lines(&c2, &lines2).unwrap();
            for k in 0..3 {
                prop_assert!(rel(before[k], after[k]) <= 1e-6,
                    "k={k} before={before:?} after={after:?}");
            }
            // Scale invariance.
            let scaled = conic_three_lines(&(c * -7.5), &[l1 * 3.0, l2 * -0.01, l3]).unwrap();
            for k in 0..3 {
                prop_assert!(rel(before[k], scaled[k]) <= 1e-9);
            }
        }

        #[test]
        fn conic_pair_invariant_under_homography(
            e1 in ellipse(), e2 in ellipse(), h in homography(), s in -5.0f64..5.0
        ) {
            let (c1, c2) = (e1.to_conic(), e2.to_conic());
            let before = conic_pair(&c1, &c2);
            prop_assume!(before.is_ok());
            let before = before.unwrap();
            let after = conic_pair(&h.apply_conic(&c1), &h.apply_conic(&c2)).unwrap();
            prop_assert!(rel(before[0], after[0]) <= 1e-6, "{before:?} {after:?}");
            prop_assert!(rel(before[1], after[1]) <= 1e-6, "{before:?} {after:?}");
            // Swapping swaps; scaling (any sign) does nothing.
            prop_assume!(s.abs() > 0.1);
            let sw = conic_pair(&(c2 * s), &c1).unwrap();
            prop_assert!(rel(before[0], sw[1]) <= 1e-9 && rel(before[1], sw[0]) <= 1e-9);
        }

        #[test]
        fn homography_keeps_incidence(
            e in ellipse(), l in line(), h in homography(), t in 0.0f64..6.3, u in -100.0f64..100.0
        ) {
            // A point on a conic stays on the mapped conic.
            let p = e.point_at(t);
            let c2 = h.apply_conic(&e.to_conic());
            let p2 = h.apply_xy(p).unwrap();
            let d = crate::geometry::conic_sampson_distance(&c2, p2).unwrap();
            prop_assert!(d <= 1e-6 * (1.0 + p2[0].abs() + p2[1].abs()), "conic distance {d}");
            // A point on a line stays on the mapped line.
            let ln = crate::geometry::normalize_line(&l).unwrap();
            let q = [-ln.x * ln.z - ln.y * u, -ln.y * ln.z + ln.x * u];
            let l2 = crate::geometry::normalize_line(&h.apply_line(&l)).unwrap();
            let q2 = h.apply_xy(q).unwrap();
            let dist = l2.x * q2[0] + l2.y * q2[1] + l2.z;
            prop_assert!(dist.abs() <= 1e-9 * (1.0 + q2[0].abs() + q2[1].abs()), "line distance {dist}");
        }
    }

    #[test]
    fn tangent_line_is_reported() {
        let c = Ellipse::new([10.0, 5.0], 4.0, 2.0, 0.0).unwrap().to_conic();
        let tangent = Vector3::new(1.0, 0.0, -14.0); // x = 14
        let other = Vector3::new(0.0, 1.0, -5.0);
        assert_eq!(
            conic_two_lines(&c, &tangent, &other),
            Err(GeometryError::TangentLine)
        );
    }

    #[test]
    fn degenerate_cases_are_errors_not_nan() {
        let circle = Ellipse::new([0.0, 0.0], 1.0, 1.0, 0.0).unwrap().to_conic();
        let l = Vector3::new(1.0, 2.0, 0.5);
        // Line pair (degenerate conic): xy = 0.
        let pair = Matrix3::new(0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(
            conic_two_lines(&pair, &l, &Vector3::new(0.0, 1.0, 3.0)),
            Err(GeometryError::DegenerateConic)
        );
        assert_eq!(
            conic_two_lines(&circle, &l, &(l * -4.0)),
            Err(GeometryError::CoincidentLines)
        );
        // Three lines through the origin.
        let conc = [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        let c2 = Ellipse::new([3.0, 1.0], 2.0, 1.0, 0.3).unwrap().to_conic();
        assert_eq!(
            conic_three_lines(&c2, &conc),
            Err(GeometryError::ConcurrentLines)
        );
        assert_eq!(
            conic_pair(&circle, &(circle * -2.0)),
            Err(GeometryError::CoincidentConics)
        );
        assert_eq!(
            conic_pair(&circle, &pair),
            Err(GeometryError::DegenerateConic)
        );
        let nan = Vector3::new(f64::NAN, 0.0, 1.0);
        assert!(conic_two_lines(&circle, &nan, &l).is_err());
        assert!(conic_two_lines(&circle, &Vector3::zeros(), &l).is_err());
    }

    #[test]
    fn known_value_for_a_circle() {
        // Unit circle C = diag(1,1,-1), C⁻¹ = C. Lines x = 0.5 (1,0,-0.5) and y = 0.5.
        let c = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let l1 = Vector3::new(1.0, 0.0, -0.5);
        let l2 = Vector3::new(0.0, 1.0, -0.5);
        // q11 = 1 - 0.25 = 0.75, q22 = 0.75, q12 = -0.25: I = 0.0625 / 0.5625 = 1/9.
        let i = conic_two_lines(&c, &l1, &l2).unwrap();
        assert!((i - 1.0 / 9.0).abs() < 1e-12, "{i}");
        // Pair: concentric circles of radius 1 and 2: Ĉ1 = diag(1,1,-1)/(-1) , ...
        let c2 = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -4.0));
        let [a, b] = conic_pair(&c, &c2).unwrap();
        // Ĉ1 = -diag(1,1,-1), Ĉ2 = diag(1,1,-4)/cbrt(-4). tr(Ĉ1⁻¹Ĉ2) = -(1+1+4)/cbrt(-4).
        let k = (-4f64).cbrt();
        assert!((a - (-(6.0) / k)).abs() < 1e-9, "{a}");
        assert!((b - (-k * (1.0 + 1.0 + 0.25))).abs() < 1e-9, "{b}");
    }
}
