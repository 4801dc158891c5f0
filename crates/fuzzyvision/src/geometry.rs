//! Homogeneous points, lines, conics and homographies (`x' = Hx`, `l' = H⁻ᵀl`, `C' = H⁻ᵀCH⁻¹`).
//!
//! Conventions:
//!
//! * A point is a homogeneous 3-vector `(x, y, w)`; `(x/w, y/w)` in pixels (or
//!   model millimetres). `w = 0` is a point at infinity (a direction).
//! * A line is a homogeneous 3-vector `l = (a, b, c)` with `ax + by + cw = 0`
//!   for the points on it.
//! * A conic is a symmetric 3×3 matrix `C` with `xᵀCx = 0` for the points on it.
//! * A [`Homography`] maps points as `x' = Hx`, lines as `l' = H⁻ᵀl` and conics
//!   as `C' = H⁻ᵀCH⁻¹`. It is named for what it maps, e.g. `image_from_model`.
//!
//! Estimation: [`Homography::from_points`] (normalised DLT from ≥ 4 point
//! pairs), [`Homography::from_points_and_lines`] (the same DLT, mixing point
//! and line correspondences, points at infinity allowed), and the two
//! configuration helpers the recogniser uses,
//! [`Homography::from_conic_and_lines`] and [`Homography::from_conic_pair`].
//! See their docs for what they derive and why it is robust.

use nalgebra::{Matrix3, SMatrix, Vector3};
use serde::{Deserialize, Serialize};

/// Errors of the geometry and invariant computations: every degenerate or
/// ill-conditioned input is reported here rather than as NaN or infinity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A matrix that must be invertible is singular or too ill-conditioned.
    #[error("singular or ill-conditioned matrix: {0}")]
    Singular(&'static str),
    /// A conic is degenerate (`det C ≈ 0`: a line pair or a double line).
    #[error("degenerate conic (det C ≈ 0)")]
    DegenerateConic,
    /// A line is (numerically) tangent to the conic: `lᵀC⁻¹l ≈ 0`.
    #[error("line tangent to the conic")]
    TangentLine,
    /// Two lines are the same line: their invariant is trivially 1.
    #[error("two lines coincide")]
    CoincidentLines,
    /// Three lines pass through one point: their three invariants are not independent.
    #[error("three lines are concurrent")]
    ConcurrentLines,
    /// Two conics coincide: their pair invariants are trivially (3, 3).
    #[error("the two conics coincide")]
    CoincidentConics,
    /// A vector is zero (or a line is the line at infinity where a finite line is needed).
    #[error("zero or invalid homogeneous vector: {0}")]
    InvalidVector(&'static str),
    /// Input contains NaN or infinity.
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
    /// Too few or degenerate correspondences to determine a homography.
    #[error("cannot estimate a homography: {0}")]
    Underdetermined(&'static str),
    /// A conic is not an ellipse (hyperbola, parabola, or imaginary).
    #[error("conic is not a real ellipse")]
    NotAnEllipse,
    /// A configuration has no real solution (e.g. a conic pair whose common
    /// self-polar triangle is complex).
    #[error("no real solution: {0}")]
    NoRealSolution(&'static str),
}

/// Result of geometry and invariant computations.
pub type Result<T> = std::result::Result<T, GeometryError>;

/// Relative tolerance below which a quantity is treated as zero (degenerate).
///
/// Quantities are compared after scale normalisation (unit vectors, unit
/// Frobenius norm, conditioned coordinates), so the tolerance is scale-free.
pub const DEGENERACY_EPS: f64 = 1e-9;

/// Smallest ratio `σ_min / σ_max` accepted for a matrix that must be inverted.
pub const CONDITION_EPS: f64 = 1e-12;

/// `x.rem_euclid(m)` for `m > 0`, bit for bit, without its `fmod` call
/// when `x` lies less than one period from `[0, m)` — the usual case for an
/// angle just computed (`x % m` is then `x` itself, exactly). `rem_euclid`
/// is a software `fmod`, ~100 instructions, in loops run per edge point and
/// per pixel sample.
#[inline]
pub fn rem_euclid_near(x: f64, m: f64) -> f64 {
    if x >= 0.0 && x < m {
        x
    } else if x < 0.0 && x > -m {
        x + m
    } else {
        x.rem_euclid(m)
    }
}

/// `x.floor() as i32` (saturating, NaN → 0) without `floor`, which is a
/// software routine (~20 instructions and a call) on baseline x86-64: the
/// truncation, one less below a negative non-integer. Grid cells are
/// looked up this way millions of times per image.
#[inline]
pub fn floor_i32(x: f64) -> i32 {
    let t = x as i32;
    if f64::from(t) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Homogeneous point `(x, y, 1)` from pixel (or model) coordinates.
pub fn point(x: f64, y: f64) -> Vector3<f64> {
    Vector3::new(x, y, 1.0)
}

/// Euclidean coordinates of a homogeneous point; `None` at (or numerically at) infinity.
pub fn to_euclidean(p: &Vector3<f64>) -> Option<[f64; 2]> {
    let n = p.norm();
    if !n.is_finite() || n == 0.0 || p.z.abs() <= DEGENERACY_EPS * n {
        return None;
    }
    let e = [p.x / p.z, p.y / p.z];
    (e[0].is_finite() && e[1].is_finite()).then_some(e)
}

/// The line through two points (`p × q`), scaled to `a² + b² = 1` when finite.
pub fn line_through(p: &Vector3<f64>, q: &Vector3<f64>) -> Result<Vector3<f64>> {
    let l = p.cross(q);
    normalize_line(&l)
}

/// The intersection point of two lines (`l × m`), unit norm; a point at
/// infinity for parallel lines. Errors when the lines coincide.
pub fn intersect(l: &Vector3<f64>, m: &Vector3<f64>) -> Result<Vector3<f64>> {
    let (ln, mn) = (unit(l, "line")?, unit(m, "line")?);
    let p = ln.cross(&mn);
    let n = p.norm();
    if n <= DEGENERACY_EPS {
        return Err(GeometryError::CoincidentLines);
    }
    Ok(p / n)
}

/// Scales a line to `a² + b² = 1` (so `ax + by + c` is a signed distance).
/// Errors for the zero vector and the line at infinity.
pub fn normalize_line(l: &Vector3<f64>) -> Result<Vector3<f64>> {
    check_finite_v(l, "line")?;
    let n = l.norm();
    let ab = l.x.hypot(l.y);
    if n == 0.0 || ab <= DEGENERACY_EPS * n {
        return Err(GeometryError::InvalidVector("line is zero or at infinity"));
    }
    Ok(l / ab)
}

/// Signed distance of a Euclidean point from a line (positive on the side `l` points to).
pub fn signed_distance(l: &Vector3<f64>, p: [f64; 2]) -> Result<f64> {
    let l = normalize_line(l)?;
    Ok(l.x * p[0] + l.y * p[1] + l.z)
}

/// Pole of a line with respect to a non-degenerate conic: `p = C⁻¹ l` (unit norm).
/// The pole of a line maps like a point under homographies.
pub fn pole(c: &Matrix3<f64>, l: &Vector3<f64>) -> Result<Vector3<f64>> {
    pole_by_inverse(&conic_inverse(c)?, l)
}

/// [`pole`] given the conic's [`conic_inverse`] (to invert a conic once for several lines).
fn pole_by_inverse(ci: &Matrix3<f64>, l: &Vector3<f64>) -> Result<Vector3<f64>> {
    unit(&(ci * unit(l, "line")?), "pole")
}

/// Polar line of a point with respect to a conic: `l = C p` (unit norm).
pub fn polar(c: &Matrix3<f64>, p: &Vector3<f64>) -> Result<Vector3<f64>> {
    let cn = normalize_conic(c)?;
    unit(&(cn * unit(p, "point")?), "polar")
}

/// Scales a conic to unit Frobenius norm (sign kept). Errors on zero or non-finite input.
pub fn normalize_conic(c: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    check_finite_m(c, "conic")?;
    let n = c.norm();
    if n == 0.0 {
        return Err(GeometryError::InvalidVector("zero conic"));
    }
    let s = c / n;
    Ok((s + s.transpose()) * 0.5)
}

/// Inverse of a conic matrix after normalisation, or
/// [`GeometryError::DegenerateConic`] when it is (numerically) singular.
pub fn conic_inverse(c: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let cn = normalize_conic(c)?;
    if !well_conditioned(&cn) {
        return Err(GeometryError::DegenerateConic);
    }
    let ci = cn.try_inverse().ok_or(GeometryError::DegenerateConic)?;
    check_finite_m(&ci, "conic inverse")?;
    Ok((ci + ci.transpose()) * 0.5)
}

/// Algebraic value `xᵀCx` for a Euclidean point, with `C` normalised to unit Frobenius norm.
pub fn conic_value(c: &Matrix3<f64>, p: [f64; 2]) -> Result<f64> {
    let cn = normalize_conic(c)?;
    let x = point(p[0], p[1]);
    Ok((x.transpose() * cn * x)[0])
}

/// Approximate orthogonal (Sampson) distance of a Euclidean point from a conic, in
/// the units of the point: `|xᵀCx| / (2 ‖(Cx)₁,₂‖)`.
pub fn conic_sampson_distance(c: &Matrix3<f64>, p: [f64; 2]) -> Result<f64> {
    let cn = normalize_conic(c)?;
    let x = point(p[0], p[1]);
    let cx = cn * x;
    let v = x.dot(&cx);
    let g = 2.0 * cx.x.hypot(cx.y);
    if g <= f64::MIN_POSITIVE {
        return Err(GeometryError::Singular(
            "conic gradient vanishes at the point",
        ));
    }
    Ok(v.abs() / g)
}

/// Real intersection points of a line with a conic (0, 1 or 2 homogeneous unit points).
pub fn conic_line_intersections(c: &Matrix3<f64>, l: &Vector3<f64>) -> Result<Vec<Vector3<f64>>> {
    let cn = normalize_conic(c)?;
    let l = unit(l, "line")?;
    // Parametrise the line by two points p, q on it: x = p + t q (plus the point q at t = ∞).
    let (p, q) = two_points_on_line(&l);
    let a = q.dot(&(cn * q));
    let b = 2.0 * p.dot(&(cn * q));
    let cc = p.dot(&(cn * p));
    let mut out = Vec::new();
    if a.abs() <= DEGENERACY_EPS {
        if b.abs() > DEGENERACY_EPS {
            out.push(unit(&(p - q * (cc / b)), "intersection")?);
        }
        out.push(q);
        return Ok(out);
    }
    let disc = b * b - 4.0 * a * cc;
    if disc < -DEGENERACY_EPS {
        return Ok(out);
    }
    let s = disc.max(0.0).sqrt();
    // Numerically stable roots.
    let qq = -0.5 * (b + b.signum() * s);
    let t1 = qq / a;
    let pts = if qq.abs() > f64::MIN_POSITIVE {
        vec![t1, cc / qq]
    } else {
        vec![t1]
    };
    for t in pts {
        let x = p + q * t;
        out.push(unit(&x, "intersection")?);
    }
    if s == 0.0 {
        out.truncate(1);
    }
    Ok(out)
}

fn two_points_on_line(l: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    // Direction point at infinity and the foot point closest to the origin (or any point).
    let dir = Vector3::new(-l.y, l.x, 0.0);
    let ab2 = l.x * l.x + l.y * l.y;
    let foot = if ab2 > DEGENERACY_EPS {
        Vector3::new(-l.x * l.z, -l.y * l.z, ab2)
    } else {
        // Line at infinity: pick two directions on it.
        Vector3::new(1.0, 0.0, 0.0)
    };
    let dir = if dir.norm() > DEGENERACY_EPS {
        dir
    } else {
        Vector3::new(0.0, 1.0, 0.0)
    };
    (foot / foot.norm(), dir / dir.norm())
}

/// An ellipse in centre–axes–angle form.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ellipse {
    /// Centre `(x, y)`.
    pub center: [f64; 2],
    /// Semi-axes `(major, minor)`, major ≥ minor > 0.
    pub semi_axes: [f64; 2],
    /// Angle of the major axis from the x axis, radians, in (−π/2, π/2].
    pub angle_rad: f64,
}

impl Ellipse {
    /// Builds an ellipse; swaps the axes (and turns the angle by 90°) if `a < b`.
    /// Errors when an axis is not positive or a value is not finite.
    pub fn new(center: [f64; 2], a: f64, b: f64, angle_rad: f64) -> Result<Ellipse> {
        if ![center[0], center[1], a, b, angle_rad]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(GeometryError::NonFinite("ellipse"));
        }
        if a <= 0.0 || b <= 0.0 {
            return Err(GeometryError::NotAnEllipse);
        }
        let (a, b, ang) = if a >= b {
            (a, b, angle_rad)
        } else {
            (b, a, angle_rad + std::f64::consts::FRAC_PI_2)
        };
        Ok(Ellipse {
            center,
            semi_axes: [a, b],
            angle_rad: wrap_half_pi(ang),
        })
    }

    /// The conic matrix of the ellipse, scaled to unit Frobenius norm.
    pub fn to_conic(&self) -> Matrix3<f64> {
        let (a, b) = (self.semi_axes[0], self.semi_axes[1]);
        let (s, c) = self.angle_rad.sin_cos();
        // Conic in the ellipse frame: diag(1/a², 1/b², -1); frame_from_world = R⁻¹ T⁻¹.
        let d = Matrix3::new(
            1.0 / (a * a),
            0.0,
            0.0,
            0.0,
            1.0 / (b * b),
            0.0,
            0.0,
            0.0,
            -1.0,
        );
        // ellipse-frame coordinates u = M x, with M = [Rᵀ, -Rᵀ t].
        let (cx, cy) = (self.center[0], self.center[1]);
        let m = Matrix3::new(
            c,
            s,
            -(c * cx + s * cy),
            -s,
            c,
            -(-s * cx + c * cy),
            0.0,
            0.0,
            1.0,
        );
        let k = m.transpose() * d * m;
        let k = (k + k.transpose()) * 0.5;
        k / k.norm()
    }

    /// Recovers the ellipse from a conic matrix (any scale or sign).
    /// Errors with [`GeometryError::NotAnEllipse`] for hyperbolas, parabolas,
    /// degenerate and imaginary conics.
    pub fn from_conic(c: &Matrix3<f64>) -> Result<Ellipse> {
        let c = normalize_conic(c)?;
        let (a, b, cc) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
        let (d, e, f) = (c[(0, 2)], c[(1, 2)], c[(2, 2)]);
        let det2 = a * cc - b * b;
        if det2 <= DEGENERACY_EPS * (a * a + cc * cc + 2.0 * b * b) {
            return Err(GeometryError::NotAnEllipse);
        }
        // Centre: solve [a b; b c] x = -[d e].
        let x0 = (b * e - cc * d) / det2;
        let y0 = (b * d - a * e) / det2;
        // Value at the centre: f' = xᵀCx at centre.
        let fc = d * x0 + e * y0 + f;
        // Eigen of the 2×2 part.
        let tr = a + cc;
        let disc = ((a - cc) * (a - cc) + 4.0 * b * b).sqrt();
        let l1 = 0.5 * (tr + disc);
        let l2 = 0.5 * (tr - disc);
        // For a real ellipse: l1, l2 same sign, and -fc / l > 0.
        let (l1, l2, fc, sign_ok) = if l2 > 0.0 {
            (l1, l2, fc, true)
        } else if l1 < 0.0 {
            (-l2, -l1, -fc, true)
        } else {
            (l1, l2, fc, false)
        };
        if !sign_ok || fc >= 0.0 {
            return Err(GeometryError::NotAnEllipse);
        }
        // Smaller eigenvalue ↔ major axis.
        let major = (-fc / l2).sqrt();
        let minor = (-fc / l1).sqrt();
        // Eigenvector for the smaller eigenvalue of the (possibly negated) matrix.
        let (aa, bb, c2) = if a + cc > 0.0 {
            (a, b, cc)
        } else {
            (-a, -b, -cc)
        };
        let angle = 0.5 * (2.0 * bb).atan2(aa - c2) + std::f64::consts::FRAC_PI_2;
        Ellipse::new([x0, y0], major, minor, angle)
    }

    /// Point on the ellipse at parameter `t` (radians, from the major axis).
    pub fn point_at(&self, t: f64) -> [f64; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        let (u, v) = (self.semi_axes[0] * t.cos(), self.semi_axes[1] * t.sin());
        [
            self.center[0] + c * u - s * v,
            self.center[1] + s * u + c * v,
        ]
    }
}

fn wrap_half_pi(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut a = a.rem_euclid(pi); // [0, π)
    if a > std::f64::consts::FRAC_PI_2 {
        a -= pi;
    }
    a
}

/// A plane projective transformation, `x' = Hx` on homogeneous points.
///
/// Stored scaled to unit Frobenius norm; `H` and `sH` are the same homography.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Homography {
    m: Matrix3<f64>,
}

impl Homography {
    /// The identity.
    pub fn identity() -> Homography {
        Homography {
            m: Matrix3::identity() / 3f64.sqrt(),
        }
    }

    /// Wraps a matrix; errors when it is non-finite, singular or ill-conditioned.
    pub fn new(m: Matrix3<f64>) -> Result<Homography> {
        check_finite_m(&m, "homography")?;
        let n = m.norm();
        if n == 0.0 {
            return Err(GeometryError::Singular("zero homography"));
        }
        let m = m / n;
        if !well_conditioned(&m) {
            return Err(GeometryError::Singular("homography"));
        }
        Ok(Homography { m })
    }

    /// The matrix `H` (unit Frobenius norm).
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.m
    }

    /// The inverse homography.
    pub fn inverse(&self) -> Homography {
        // `new` guarantees invertibility.
        let inv = self.m.try_inverse().unwrap_or_else(Matrix3::identity);
        Homography {
            m: inv / inv.norm(),
        }
    }

    /// Composition `self ∘ other` (apply `other` first): `H = H_self H_other`.
    pub fn compose(&self, other: &Homography) -> Homography {
        let m = self.m * other.m;
        Homography { m: m / m.norm() }
    }

    /// Maps a homogeneous point: `x' = Hx`.
    pub fn apply_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.m * x
    }

    /// Maps a Euclidean point; `None` when it goes to infinity.
    pub fn apply_xy(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        to_euclidean(&self.apply_point(&point(p[0], p[1])))
    }

    /// Maps a line: `l' = H⁻ᵀ l`.
    pub fn apply_line(&self, l: &Vector3<f64>) -> Vector3<f64> {
        self.inverse().m.transpose() * l
    }

    /// Maps a conic: `C' = H⁻ᵀ C H⁻¹` (symmetrised).
    pub fn apply_conic(&self, c: &Matrix3<f64>) -> Matrix3<f64> {
        let hi = self.inverse().m;
        let k = hi.transpose() * c * hi;
        (k + k.transpose()) * 0.5
    }

    /// Normalised DLT from ≥ 4 Euclidean point pairs `dst ≈ H src`.
    pub fn from_points(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Result<Homography> {
        if src.len() != dst.len() {
            return Err(GeometryError::Underdetermined(
                "point lists differ in length",
            ));
        }
        let s: Vec<_> = src.iter().map(|p| point(p[0], p[1])).collect();
        let d: Vec<_> = dst.iter().map(|p| point(p[0], p[1])).collect();
        let pairs: Vec<_> = s.into_iter().zip(d).collect();
        Homography::from_points_and_lines(&pairs, &[])
    }

    /// Normalised DLT from homogeneous point pairs `(x, x')` with `x' ≈ Hx` and
    /// line pairs `(l, l')` with `l' ≈ H⁻ᵀ l`. Points at infinity are allowed.
    ///
    /// Each correspondence contributes two independent equations; at least 4
    /// in total (in general position) are needed. Both sides are first
    /// conditioned by a similarity (Hartley: centroid of the finite points and
    /// of the lines' feet at the origin, mean distance √2), which makes the
    /// estimate independent of the coordinate scale.
    pub fn from_points_and_lines(
        points: &[(Vector3<f64>, Vector3<f64>)],
        lines: &[(Vector3<f64>, Vector3<f64>)],
    ) -> Result<Homography> {
        if 2 * (points.len() + lines.len()) < 8 {
            return Err(GeometryError::Underdetermined(
                "need at least 4 correspondences",
            ));
        }
        for (a, b) in points.iter().chain(lines) {
            check_finite_v(a, "correspondence")?;
            check_finite_v(b, "correspondence")?;
        }
        let ts = conditioning(points.iter().map(|p| &p.0), lines.iter().map(|l| &l.0));
        let td = conditioning(points.iter().map(|p| &p.1), lines.iter().map(|l| &l.1));
        let ts_inv_t = ts
            .try_inverse()
            .ok_or(GeometryError::Singular("conditioning"))?
            .transpose();
        let td_inv_t = td
            .try_inverse()
            .ok_or(GeometryError::Singular("conditioning"))?
            .transpose();
        // The design matrix A (three cross-product rows per correspondence)
        // is folded row by row into its 9 × 9 Gram matrix AᵀA, whose
        // smallest eigenvector is A's smallest right singular vector
        // (measured: the SVD of the tall dynamic A took ~7 % of recognition
        // time; the fold and `null_vector` take a fraction). Conditioning
        // keeps AᵀA's squared condition number harmless here.
        let mut gram = Gram9::default();
        for (x, xp) in points {
            let x = unit(&(ts * x), "point")?;
            let xp = unit(&(td * xp), "point")?;
            // xp × (H x) = 0. (Hx)_i = Σ_j h[3i+j] x_j.
            // Row k of cross: xp_{k+1} (Hx)_{k+2} − xp_{k+2} (Hx)_{k+1}.
            for k in 0..3 {
                let (i1, i2) = ((k + 1) % 3, (k + 2) % 3);
                let mut row = [0.0; 9];
                for j in 0..3 {
                    row[3 * i2 + j] += xp[i1] * x[j];
                    row[3 * i1 + j] -= xp[i2] * x[j];
                }
                gram.fold(row);
            }
        }
        for (l, lp) in lines {
            let l = unit(&(ts_inv_t * l), "line")?;
            let lp = unit(&(td_inv_t * lp), "line")?;
            // l × (Hᵀ lp) = 0. (Hᵀ lp)_i = Σ_j h[3j+i] lp_j.
            for k in 0..3 {
                let (i1, i2) = ((k + 1) % 3, (k + 2) % 3);
                let mut row = [0.0; 9];
                for j in 0..3 {
                    row[3 * j + i2] += l[i1] * lp[j];
                    row[3 * j + i1] -= l[i2] * lp[j];
                }
                gram.fold(row);
            }
        }
        let gram = gram.symmetric();
        let h = match null_vector(&gram) {
            Some(h) => h,
            None => {
                // near the degeneracy test's threshold, or slow to converge:
                // the full decomposition decides
                let eig = gram.symmetric_eigen();
                let ev = &eig.eigenvalues;
                let mut idx: Vec<usize> = (0..9).collect();
                idx.sort_by(|&i, &j| ev[i].total_cmp(&ev[j]));
                let (l2, lmax) = (ev[idx[1]], ev[idx[8]]);
                if lmax.is_nan() || lmax <= 0.0 || l2 <= 1e-14 * lmax {
                    return Err(GeometryError::Underdetermined(
                        "correspondences are degenerate (not in general position)",
                    ));
                }
                eig.eigenvectors.column(idx[0]).into_owned()
            }
        };
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let td_inv = td
            .try_inverse()
            .ok_or(GeometryError::Singular("conditioning"))?;
        Homography::new(td_inv * hn * ts)
    }

    /// Estimates `dst_from_src` from a conic and three lines on each side
    /// (`src_conic`, `src_lines[i]` correspond to `dst_conic`, `dst_lines[i]`).
    ///
    /// What is used (all projectively covariant, so exact in the noise-free
    /// case): the three lines themselves, the three pairwise intersection
    /// points of the lines (points at infinity allowed), and the three poles
    /// `C⁻¹lᵢ` of the lines with respect to the conic. That is 9
    /// correspondences (18 equations for 8 unknowns) in one normalised DLT:
    /// no correspondence depends on complex intersections or on tangency, and
    /// the conic enters only through poles, which vary smoothly with noise.
    /// Returns the homography and the RMS transfer residual of the conic,
    /// see [`conic_transfer_residual`].
    pub fn from_conic_and_lines(
        src_conic: &Matrix3<f64>,
        src_lines: &[Vector3<f64>; 3],
        dst_conic: &Matrix3<f64>,
        dst_lines: &[Vector3<f64>; 3],
    ) -> Result<Homography> {
        let mut points = Vec::with_capacity(6);
        let mut lines = Vec::with_capacity(3);
        // each conic inverted once, not once per pole (the same values and
        // errors, in the same order, as `pole` line by line)
        let (mut src_inv, mut dst_inv) = (None, None);
        for i in 0..3 {
            lines.push((unit(&src_lines[i], "line")?, unit(&dst_lines[i], "line")?));
            let si = match src_inv {
                Some(m) => m,
                None => *src_inv.insert(conic_inverse(src_conic)?),
            };
            let ps = pole_by_inverse(&si, &src_lines[i])?;
            let di = match dst_inv {
                Some(m) => m,
                None => *dst_inv.insert(conic_inverse(dst_conic)?),
            };
            points.push((ps, pole_by_inverse(&di, &dst_lines[i])?));
        }
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            if let (Ok(a), Ok(b)) = (
                intersect(&src_lines[i], &src_lines[j]),
                intersect(&dst_lines[i], &dst_lines[j]),
            ) {
                points.push((a, b));
            }
        }
        Homography::from_points_and_lines(&points, &lines)
    }

    /// Candidate homographies `dst_from_src` mapping a pair of conics onto
    /// another (`src.0 ↦ dst.0`, `src.1 ↦ dst.1`).
    ///
    /// Two conics do not determine a homography uniquely: a generic pair is
    /// preserved by four projective maps (two circles by identity, the
    /// reflection in the line of centres and two non-affine involutions). This
    /// returns all real candidates, found from the common self-polar triangle:
    /// the eigenvectors of `C₁⁻¹C₂` (which map like points) paired by their
    /// eigenvalues (invariant after scaling each conic to det 1), with the
    /// remaining diagonal scale fixed by `C₁`. Use
    /// [`Homography::keeps_front`] with the model's points, and further
    /// features (verification), to choose among them.
    ///
    /// Errors: degenerate conics, coincident conics, complex or repeated
    /// eigenvalues (e.g. concentric circles, whose pair leaves a rotation
    /// free), and sign patterns with no real solution.
    pub fn from_conic_pair(
        src: (&Matrix3<f64>, &Matrix3<f64>),
        dst: (&Matrix3<f64>, &Matrix3<f64>),
    ) -> Result<Vec<Homography>> {
        // Condition both sides (centre and scale the pair), solve, undo.
        let ts = pair_conditioning(src.0, src.1);
        let td = pair_conditioning(dst.0, dst.1);
        let conj = |t: &Matrix3<f64>, c: &Matrix3<f64>| -> Result<Matrix3<f64>> {
            let ti = t
                .try_inverse()
                .ok_or(GeometryError::Singular("conditioning"))?;
            normalize_conic(&(ti.transpose() * c * ti))
        };
        let (s0, s1) = (conj(&ts, src.0)?, conj(&ts, src.1)?);
        let (d0, d1) = (conj(&td, dst.0)?, conj(&td, dst.1)?);
        let td_inv = td
            .try_inverse()
            .ok_or(GeometryError::Singular("conditioning"))?;
        let (sv, se, sd) = self_polar_triangle(&s0, &s1)?;
        let (dv, de, dd) = self_polar_triangle(&d0, &d1)?;
        // Pair eigenvectors by eigenvalue: both sets are sorted ascending.
        let rel = (0..3)
            .map(|i| (se[i] - de[i]).abs() / (1.0 + se[i].abs()))
            .fold(0.0, f64::max);
        if rel > 0.5 {
            return Err(GeometryError::NoRealSolution(
                "conic pairs have different invariants",
            ));
        }
        // d_i² ∝ sd_i / dd_i with one common sign s.
        let mut out = Vec::new();
        for s in [1.0, -1.0] {
            let r: Vec<f64> = (0..3).map(|i| s * sd[i] / dd[i]).collect();
            if r.iter().any(|&v| v <= 0.0) {
                continue;
            }
            let d: Vec<f64> = r.iter().map(|v| v.sqrt()).collect();
            let sv_inv = sv
                .try_inverse()
                .ok_or(GeometryError::Singular("self-polar triangle"))?;
            for (s1, s2) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                let dm = Matrix3::from_diagonal(&Vector3::new(d[0] * s1, d[1] * s2, d[2]));
                if let Ok(h) = Homography::new(td_inv * dv * dm * sv_inv * ts) {
                    out.push(h);
                }
            }
        }
        if out.is_empty() {
            return Err(GeometryError::NoRealSolution("conic pair sign pattern"));
        }
        Ok(out)
    }

    /// True when all the given Euclidean points stay on one side of the line
    /// the homography sends to infinity (the mapped `w` has one sign), i.e. the
    /// mapped figure is not torn apart — a necessary condition for a camera view.
    pub fn keeps_front(&self, pts: &[[f64; 2]]) -> bool {
        let mut sign = 0.0;
        for p in pts {
            let w = self.apply_point(&point(p[0], p[1])).z;
            if w == 0.0 || !w.is_finite() {
                return false;
            }
            if sign == 0.0 {
                sign = w.signum();
            } else if w.signum() != sign {
                return false;
            }
        }
        true
    }
}

/// RMS Sampson distance of sample points of `src` ellipse, mapped by `h`, from
/// the `dst` conic, in dst units. A quality measure for a homography estimated
/// from conic configurations.
pub fn conic_transfer_residual(
    h: &Homography,
    src: &Ellipse,
    dst_conic: &Matrix3<f64>,
) -> Result<f64> {
    let mut s = 0.0;
    let n = 36;
    for k in 0..n {
        let t = k as f64 * std::f64::consts::TAU / n as f64;
        let p = h
            .apply_xy(src.point_at(t))
            .ok_or(GeometryError::NonFinite("mapped point at infinity"))?;
        let d = conic_sampson_distance(dst_conic, p)?;
        s += d * d;
    }
    Ok((s / n as f64).sqrt())
}

/// Similarity `T` (new = T · old) centring a pair of conics (their centres'
/// midpoint at the origin) and scaling their extent to about 1; identity when
/// either is not an ellipse.
fn pair_conditioning(c1: &Matrix3<f64>, c2: &Matrix3<f64>) -> Matrix3<f64> {
    match (Ellipse::from_conic(c1), Ellipse::from_conic(c2)) {
        (Ok(a), Ok(b)) => {
            let cx = 0.5 * (a.center[0] + b.center[0]);
            let cy = 0.5 * (a.center[1] + b.center[1]);
            let half = 0.5 * (a.center[0] - b.center[0]).hypot(a.center[1] - b.center[1]);
            let extent = half + 0.5 * (a.semi_axes[0] + b.semi_axes[0]);
            let s = if extent > 1e-12 && extent.is_finite() {
                1.0 / extent
            } else {
                1.0
            };
            Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0)
        }
        _ => Matrix3::identity(),
    }
}

/// Common self-polar triangle of two conics: (vertices as columns, eigenvalues
/// ascending, `vᵢᵀ C₁ vᵢ`), with each conic scaled to det 1.
#[allow(clippy::type_complexity)]
fn self_polar_triangle(
    c1: &Matrix3<f64>,
    c2: &Matrix3<f64>,
) -> Result<(Matrix3<f64>, [f64; 3], [f64; 3])> {
    let c1 = det_normalize(c1)?;
    let c2 = det_normalize(c2)?;
    if (c1 - c2).norm() <= 1e-9 * c1.norm() {
        return Err(GeometryError::CoincidentConics);
    }
    let m = c1.try_inverse().ok_or(GeometryError::DegenerateConic)? * c2;
    let ev = m.complex_eigenvalues();
    let scale = ev.iter().map(|e| e.norm()).fold(0.0, f64::max);
    if ev.iter().any(|e| e.im.abs() > 1e-9 * scale) {
        return Err(GeometryError::NoRealSolution(
            "complex common self-polar triangle",
        ));
    }
    let mut lam = [ev[0].re, ev[1].re, ev[2].re];
    lam.sort_by(f64::total_cmp);
    for i in 0..2 {
        if (lam[i + 1] - lam[i]).abs() <= 1e-6 * scale {
            return Err(GeometryError::NoRealSolution(
                "repeated eigenvalue (e.g. concentric circles)",
            ));
        }
    }
    let mut v = Matrix3::zeros();
    let mut q = [0.0; 3];
    for i in 0..3 {
        // Null vector of (C2 − λ C1), symmetric: smallest |eigenvalue| eigenvector.
        let k = c2 - c1 * lam[i];
        let k = (k + k.transpose()) * 0.5;
        let se = k.symmetric_eigen();
        let j = (0..3)
            .min_by(|&a, &b| se.eigenvalues[a].abs().total_cmp(&se.eigenvalues[b].abs()))
            .unwrap_or(0);
        let vi = se.eigenvectors.column(j).into_owned();
        q[i] = vi.dot(&(c1 * vi));
        if q[i].abs() <= 1e-12 {
            return Err(GeometryError::NoRealSolution("vertex on conic"));
        }
        v.set_column(i, &vi);
    }
    Ok((v, lam, q))
}

/// `C / cbrt(det C)` (real cube root, so det becomes +1 and the sign of C drops out).
pub fn det_normalize(c: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let cn = normalize_conic(c)?;
    if !well_conditioned(&cn) {
        return Err(GeometryError::DegenerateConic);
    }
    let d = cn.determinant();
    if d == 0.0 || !d.is_finite() {
        return Err(GeometryError::DegenerateConic);
    }
    Ok(cn / d.cbrt())
}

/// True when the matrix is finite and `σ_min / σ_max > CONDITION_EPS`.
pub fn well_conditioned(m: &Matrix3<f64>) -> bool {
    if !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    // the SVD (most of the cost of a conic inverse or a new homography) only
    // where the cheap bound cannot decide
    clearly_well_conditioned(m) || well_conditioned_by_svd(m)
}

/// The SVD test behind [`well_conditioned`] (finite `m`).
fn well_conditioned_by_svd(m: &Matrix3<f64>) -> bool {
    let sv = m.singular_values();
    let smax = sv.max();
    smax > 0.0 && sv.min() > CONDITION_EPS * smax
}

/// Whether `σ_min / σ_max` is, by a cheap lower bound, at least 16 times
/// [`CONDITION_EPS`]: `σ_min = |det M| / σ₁σ₂ ≥ |det M| / ‖adj M‖_F` (the
/// singular values of `adj M` are `σ₂σ₃, σ₁σ₃, σ₁σ₂`) and `σ_max ≤ ‖M‖_F`.
/// The margin is far beyond the rounding of this bound and of the SVD (whose
/// singular values are within `O(ε)·σ_max` of the exact ones), so where this
/// holds the SVD test holds too: [`well_conditioned`] decides the same.
fn clearly_well_conditioned(m: &Matrix3<f64>) -> bool {
    let f2 = m.norm_squared();
    // away from over- and underflow of the products below
    if !(f2 > 1e-100 && f2 < 1e100) {
        return false;
    }
    let a = |r: usize, c: usize| m[(r, c)];
    let cof = [
        a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1),
        a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2),
        a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0),
        a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2),
        a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0),
        a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1),
        a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1),
        a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2),
        a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0),
    ];
    let det = a(0, 0) * cof[0] + a(0, 1) * cof[1] + a(0, 2) * cof[2];
    let adj2: f64 = cof.iter().map(|c| c * c).sum();
    det.abs() > 16.0 * CONDITION_EPS * (adj2 * f2).sqrt()
}

/// Hartley conditioning similarity `T` (new = T · old) for a set of points
/// and lines: finite points and the feet of the lines from the origin are
/// moved to zero mean and mean distance √2.
fn conditioning<'a>(
    points: impl Iterator<Item = &'a Vector3<f64>>,
    lines: impl Iterator<Item = &'a Vector3<f64>>,
) -> Matrix3<f64> {
    let mut pts: Vec<[f64; 2]> = points.filter_map(to_euclidean).collect();
    for l in lines {
        let ab2 = l.x * l.x + l.y * l.y;
        if ab2 > DEGENERACY_EPS * l.norm_squared() {
            pts.push([-l.x * l.z / ab2, -l.y * l.z / ab2]);
        }
    }
    if pts.is_empty() {
        return Matrix3::identity();
    }
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    // (a plain square root: a conditioning scale needs no `hypot`, whose
    // care against overflow costs a libm call per point)
    let md = pts
        .iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let s = if md > 1e-12 && md.is_finite() {
        std::f64::consts::SQRT_2 / md
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0)
}

pub(crate) fn unit(v: &Vector3<f64>, what: &'static str) -> Result<Vector3<f64>> {
    check_finite_v(v, what)?;
    let n = v.norm();
    if n == 0.0 || !n.is_finite() {
        return Err(GeometryError::InvalidVector(what));
    }
    Ok(v / n)
}

fn check_finite_v(v: &Vector3<f64>, what: &'static str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(GeometryError::NonFinite(what))
    }
}

fn check_finite_m(m: &Matrix3<f64>, what: &'static str) -> Result<()> {
    if m.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(GeometryError::NonFinite(what))
    }
}

/// The unit eigenvector of the smallest eigenvalue of the symmetric
/// positive semi-definite `g`: a pivoted LDLᵀ factorisation, then inverse
/// iteration on the two-dimensional subspace its two smallest pivots point
/// to, with the smallest Ritz vector taken in it (so a second small
/// eigenvalue, a poorly determined homography, does not slow it down).
/// It stops when the Ritz pair's residual is at rounding level (1e-14 of
/// the largest diagonal entry), the test a symmetric eigensolver meets.
/// `None` when `g` may be degenerate (the second Ritz value under 1e-12 of
/// the largest diagonal entry: the caller's test needs the full spectrum)
/// or the iteration does not settle — then a full eigendecomposition must
/// decide. Measured: nalgebra's `symmetric_eigen` of the 9 × 9 Gram matrix
/// took ~7 % of recognition's instructions; this takes a fraction.
fn null_vector(g: &SMatrix<f64, 9, 9>) -> Option<nalgebra::SVector<f64, 9>> {
    type V9 = nalgebra::SVector<f64, 9>;
    let mut a = *g;
    let mut perm: [usize; 9] = std::array::from_fn(|i| i);
    let mut d = [0.0f64; 9];
    for k in 0..9 {
        let p = (k..9).max_by(|&i, &j| a[(i, i)].total_cmp(&a[(j, j)]))?;
        if p != k {
            a.swap_rows(p, k);
            a.swap_columns(p, k);
            perm.swap(p, k);
        }
        d[k] = a[(k, k)];
        if k == 8 {
            break;
        }
        if d[k].is_nan() || d[k] <= 0.0 {
            return None;
        }
        for i in k + 1..9 {
            a[(i, k)] /= d[k];
        }
        for j in k + 1..9 {
            let f = a[(j, k)] * d[k];
            for i in j..9 {
                a[(i, j)] -= a[(i, k)] * f;
                // the trailing block is kept whole: pivoting swaps across it
                a[(j, i)] = a[(i, j)];
            }
        }
    }
    // the last pivot is the near-null one (rounding may make it ≤ 0)
    if !d[8].is_finite() {
        return None;
    }
    if d[8].abs() <= f64::MIN_POSITIVE {
        d[8] = f64::MIN_POSITIVE;
    }
    // G⁻¹b through the factors (permuted coordinates throughout)
    let solve = |b: &V9| -> V9 {
        let mut y = *b;
        for i in 0..9 {
            for k in 0..i {
                y[i] -= a[(i, k)] * y[k];
            }
        }
        for (yi, di) in y.iter_mut().zip(&d) {
            *yi /= di;
        }
        for i in (0..9).rev() {
            for k in i + 1..9 {
                y[i] -= a[(k, i)] * y[k];
            }
        }
        y
    };
    // the permuted G, for the Ritz values
    let gp = SMatrix::<f64, 9, 9>::from_fn(|i, j| g[(perm[i], perm[j])]);
    // start: the null vectors of the factorisation with either of the two
    // last pivots zero (Lᵀx = e₈, e₉)
    let back = |k: usize| -> V9 {
        let mut x = V9::zeros();
        x[k] = 1.0;
        for i in (0..k).rev() {
            for m in i + 1..=k {
                x[i] -= a[(m, i)] * x[m];
            }
        }
        x
    };
    let (mut u, mut w) = (back(8), back(7));
    for _ in 0..12 {
        // orthonormal basis of span{u, w}
        let u1 = u.normalize();
        let w1 = w - u1 * u1.dot(&w);
        let wn = w1.norm();
        if !(u1.iter().all(|v| v.is_finite()) && wn.is_finite() && wn > 0.0) {
            return None;
        }
        let w1 = w1 / wn;
        // the 2 × 2 Rayleigh–Ritz problem
        let (gu, gw) = (gp * u1, gp * w1);
        let (t11, t12, t22) = (u1.dot(&gu), u1.dot(&gw), w1.dot(&gw));
        let (mean, half) = (0.5 * (t11 + t22), 0.5 * (t11 - t22));
        let r = half.hypot(t12);
        if (mean + r).is_nan() || mean + r <= 1e-12 * d[0] {
            return None;
        }
        // the eigenvector of the smaller Ritz value, mean − r (of the two
        // forms, the one without cancellation)
        let (c, s) = if half >= 0.0 {
            (t12, -(half + r))
        } else {
            (half - r, t12)
        };
        let n = c.hypot(s);
        let (c, s) = if n > 0.0 { (c / n, s / n) } else { (1.0, 0.0) };
        let x = u1 * c + w1 * s;
        // settled when (mean − r, x) is an eigenpair of a matrix within
        // rounding of G (the residual test of any symmetric eigensolver)
        let residual = (gu * c + gw * s - x * (mean - r)).amax();
        if residual <= 1e-14 * d[0] {
            let mut out = V9::zeros();
            for (k, &pk) in perm.iter().enumerate() {
                out[pk] = x[k];
            }
            return Some(out);
        }
        (u, w) = (solve(&x), solve(&(u1 * -s + w1 * c)));
    }
    None
}

/// The Gram matrix AᵀA of the rows of A folded in so far (only its upper
/// triangle is accumulated), for a least-squares null vector of A — the
/// DLTs here and pose polishing's.
///
/// Row-major, each row padded to 12 so that the fold runs in blocks of four
/// columns (those holding the upper triangle; the entries left of the
/// diagonal in a block are never read): compiled for AVX2 where the CPU has
/// it, one vector operation a block. Each entry sums the same products in
/// the same order either way (measured: the scalar fold was 2.3 % of the
/// instructions of indexing + verification).
pub(crate) struct Gram9([[f64; 12]; 9]);

impl Default for Gram9 {
    fn default() -> Self {
        Gram9([[0.0; 12]; 9])
    }
}

impl Gram9 {
    /// Adds row `row` of A.
    #[inline]
    pub(crate) fn fold(&mut self, row: [f64; 9]) {
        let mut padded = [0.0; 12];
        padded[..9].copy_from_slice(&row);
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.fold_avx2(&padded) };
            }
        }
        self.fold_impl(&padded)
    }

    /// [`Gram9::fold_impl`] in AVX2: a block of four columns per vector
    /// multiply and add (not fused: the same roundings as the scalar fold).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fold_avx2(&mut self, row: &[f64; 12]) {
        use std::arch::x86_64::{
            _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_storeu_pd,
        };
        for i in 0..9 {
            let r = row[i];
            if r == 0.0 {
                continue;
            }
            let rv = _mm256_set1_pd(r);
            let g = &mut self.0[i];
            for b in (i / 4 * 4..12).step_by(4) {
                // SAFETY: b + 4 ≤ 12, within both rows of 12
                let (gp, rp) = (g.as_mut_ptr().add(b), row.as_ptr().add(b));
                _mm256_storeu_pd(
                    gp,
                    _mm256_add_pd(_mm256_loadu_pd(gp), _mm256_mul_pd(rv, _mm256_loadu_pd(rp))),
                );
            }
        }
    }

    /// The scalar fold: the upper triangle, entry by entry.
    fn fold_impl(&mut self, row: &[f64; 12]) {
        for i in 0..9 {
            if row[i] != 0.0 {
                for j in i..9 {
                    self.0[i][j] += row[i] * row[j];
                }
            }
        }
    }

    /// The whole symmetric AᵀA.
    fn symmetric(&self) -> SMatrix<f64, 9, 9> {
        let g = &self.0;
        SMatrix::<f64, 9, 9>::from_fn(|i, j| g[i.min(j)][i.max(j)])
    }

    /// The unit eigenvector of AᵀA's least eigenvalue (A's least right
    /// singular vector): [`null_vector`], or a full symmetric
    /// eigendecomposition where that declines.
    pub(crate) fn least_eigenvector(&self) -> nalgebra::SVector<f64, 9> {
        let g = self.symmetric();
        if let Some(v) = null_vector(&g) {
            return v;
        }
        let eig = g.symmetric_eigen();
        // nine eigenvalues: the least exists (total order, NaNs included)
        let k = (0..9)
            .min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))
            .unwrap_or(0);
        eig.eigenvectors.column(k).into_owned()
    }
}

/// Proptest strategies shared by the geometry and invariants tests.
#[cfg(test)]
pub(crate) mod strategies {
    use super::Homography;
    use nalgebra::Matrix3;
    use proptest::prelude::*;

    /// A random homography that maps the model region (|x|,|y| ≤ 100) into an
    /// image-like region without sending any of it to infinity.
    pub fn homography() -> impl Strategy<Value = Homography> {
        (
            -3.1f64..3.1,
            1.0f64..5.0,
            0.5f64..1.0,
            -0.4f64..0.4,
            -300.0f64..300.0,
            -300.0f64..300.0,
            -3e-3f64..3e-3,
            -3e-3f64..3e-3,
        )
            .prop_map(|(rot, s, aspect, shear, tx, ty, p1, p2)| {
                let (sn, cs) = rot.sin_cos();
                Homography::new(Matrix3::new(
                    s * cs,
                    s * (-sn + shear),
                    tx + 384.0,
                    s * aspect * sn,
                    s * aspect * cs,
                    ty + 288.0,
                    p1,
                    p2,
                    1.0,
                ))
                .unwrap()
            })
    }
}

#[cfg(test)]
mod tests {
    use super::strategies::homography;
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, RngSeed};

    fn cfg() -> Config {
        Config {
            cases: 128,
            rng_algorithm: RngAlgorithm::ChaCha,
            rng_seed: RngSeed::Fixed(0x0006_e0e7),
            failure_persistence: None,
            ..Config::default()
        }
    }

    #[test]
    fn the_vector_fold_of_a_gram_matrix_is_the_scalar_one_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (mut fast, mut plain) = (Gram9::default(), Gram9::default());
        for k in 0..500 {
            let mut row: [f64; 9] = std::array::from_fn(|_| rng.random_range(-1e3..1e3));
            // DLT rows have zero blocks
            for j in 0..3 {
                row[3 * (k % 3) + j] = 0.0;
            }
            fast.fold(row);
            let mut padded = [0.0; 12];
            padded[..9].copy_from_slice(&row);
            plain.fold_impl(&padded);
        }
        for i in 0..9 {
            for j in i..9 {
                assert_eq!(
                    fast.0[i][j].to_bits(),
                    plain.0[i][j].to_bits(),
                    "({i}, {j})"
                );
            }
        }
    }

    #[test]
    fn floor_i32_is_the_saturated_floor() {
        let mut xs = vec![
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            2_147_483_647.0,
            2_147_483_647.5,
            2_147_483_648.0,
            -2_147_483_648.0,
            -2_147_483_648.5,
            -2_147_483_649.0,
            1e300,
            -1e300,
        ];
        for k in -100..100 {
            // integers, halves and their neighbours one ulp either side
            let b = k as f64 * 0.5;
            xs.extend([b, b.next_up(), b.next_down()]);
        }
        for (k, x) in xs.into_iter().enumerate() {
            let y = x * 1.0001_f64.powi(k as i32 % 7);
            for v in [x, y] {
                assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
            }
        }
    }

    fn same_h(a: &Homography, b: &Homography) -> f64 {
        // Distance between unit-norm matrices up to sign.
        let (x, y) = (a.matrix(), b.matrix());
        (x - y).norm().min((x + y).norm())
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

    proptest! {
        #![proptest_config(cfg())]

        #[test]
        fn dlt_recovers_homography(h in homography(), pts in proptest::collection::vec((-100.0f64..100.0, -100.0f64..100.0), 4..12)) {
            let src: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            // General position: the 4 first points span a real quadrilateral.
            let area = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| ((b[0]-a[0])*(c[1]-a[1]) - (b[1]-a[1])*(c[0]-a[0])).abs();
            for i in 0..src.len() { for j in i+1..src.len() { for k in j+1..src.len() {
                prop_assume!(area(src[i], src[j], src[k]) > 50.0);
            }}}
            let dst: Vec<[f64; 2]> = src.iter().map(|&p| h.apply_xy(p).unwrap()).collect();
            let est = Homography::from_points(&src, &dst).unwrap();
            prop_assert!(same_h(&est, &h) < 1e-7, "{}", same_h(&est, &h));
            // Inverse round trip.
            let back = est.inverse().apply_xy(dst[0]).unwrap();
            prop_assert!((back[0]-src[0][0]).abs() < 1e-6 && (back[1]-src[0][1]).abs() < 1e-6);
        }

        #[test]
        fn conic_and_lines_recover_homography(e in ellipse(), h in homography(),
            t in proptest::collection::vec((-3.2f64..3.2, -80.0f64..80.0), 3)) {
            let c = e.to_conic();
            let lines = [
                Vector3::new(t[0].0.cos(), t[0].0.sin(), t[0].1),
                Vector3::new(t[1].0.cos(), t[1].0.sin(), t[1].1),
                Vector3::new(t[2].0.cos(), t[2].0.sin(), t[2].1),
            ];
            for l in &lines {
                prop_assume!(crate::invariants::tangency(&c, l).unwrap() > 1e-3);
            }
            prop_assume!(crate::invariants::conic_three_lines(&c, &lines).is_ok());
            let img_lines = [h.apply_line(&lines[0]), h.apply_line(&lines[1]), h.apply_line(&lines[2])];
            let est = Homography::from_conic_and_lines(&c, &lines, &h.apply_conic(&c), &img_lines);
            prop_assume!(est.is_ok());
            let est = est.unwrap();
            prop_assert!(same_h(&est, &h) < 1e-6, "{}", same_h(&est, &h));
        }

        #[test]
        fn conic_pair_candidates_contain_truth(e1 in ellipse(), e2 in ellipse(), h in homography()) {
            let (c1, c2) = (e1.to_conic(), e2.to_conic());
            let cands = Homography::from_conic_pair((&c1, &c2), (&h.apply_conic(&c1), &h.apply_conic(&c2)));
            prop_assume!(cands.is_ok());
            let cands = cands.unwrap();
            let best = cands.iter().map(|c| same_h(c, &h)).fold(f64::INFINITY, f64::min);
            prop_assert!(best < 1e-5, "best {best} of {}", cands.len());
            // Every candidate maps both conics onto their images.
            for k in &cands {
                let m1 = normalize_conic(&k.apply_conic(&c1)).unwrap();
                let t1 = normalize_conic(&h.apply_conic(&c1)).unwrap();
                prop_assert!((m1 - t1).norm().min((m1 + t1).norm()) < 1e-5);
            }
        }

        #[test]
        fn ellipse_conic_round_trip(e in ellipse()) {
            let back = Ellipse::from_conic(&(e.to_conic() * -3.0)).unwrap();
            prop_assert!((back.center[0]-e.center[0]).abs() < 1e-8);
            prop_assert!((back.center[1]-e.center[1]).abs() < 1e-8);
            prop_assert!((back.semi_axes[0]-e.semi_axes[0]).abs() < 1e-8);
            prop_assert!((back.semi_axes[1]-e.semi_axes[1]).abs() < 1e-8);
            if e.semi_axes[0] - e.semi_axes[1] > 1e-3 {
                let d = (back.angle_rad - e.angle_rad).rem_euclid(std::f64::consts::PI);
                prop_assert!(d.min(std::f64::consts::PI - d) < 1e-6);
            }
            // Points of the ellipse lie on the conic.
            for k in 0..8 {
                let p = e.point_at(k as f64);
                prop_assert!(conic_sampson_distance(&e.to_conic(), p).unwrap() < 1e-9);
            }
        }
    }

    #[test]
    fn the_null_vector_is_the_smallest_eigenvector() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (mut fast, mut slow) = (0, 0);
        for case in 0..400 {
            // a design matrix of 27 rows with a null direction, plus noise
            // of a size that varies from none to a poorly determined one
            let h: [f64; 9] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let noise = [0.0, 1e-9, 1e-4, 1e-2, 0.3][case % 5];
            let mut g = SMatrix::<f64, 9, 9>::zeros();
            for _ in 0..27 {
                let mut row: [f64; 9] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                let along = row.iter().zip(&h).map(|(r, x)| r * x).sum::<f64>()
                    / h.iter().map(|x| x * x).sum::<f64>();
                for (r, x) in row.iter_mut().zip(&h) {
                    *r -= along * x - noise * rng.random_range(-1.0..1.0);
                }
                for i in 0..9 {
                    for j in 0..9 {
                        g[(i, j)] += row[i] * row[j];
                    }
                }
            }
            let eig = g.symmetric_eigen();
            let i0 = (0..9)
                .min_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]))
                .unwrap();
            let want = eig.eigenvectors.column(i0);
            match null_vector(&g) {
                Some(v) => {
                    fast += 1;
                    let cos = v.dot(&want).abs();
                    assert!((1.0 - cos) < 1e-12, "case {case}: {cos}");
                }
                None => slow += 1,
            }
        }
        assert!(fast > 300, "{fast} {slow}");
        // a second null direction is left to the full decomposition
        let mut g = SMatrix::<f64, 9, 9>::zeros();
        for _ in 0..27 {
            let mut row: [f64; 9] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            row[0] = 0.0;
            row[1] = 0.0;
            for i in 0..9 {
                for j in 0..9 {
                    g[(i, j)] += row[i] * row[j];
                }
            }
        }
        assert!(null_vector(&g).is_none());
    }

    #[test]
    fn points_and_lines_helpers() {
        let p = point(1.0, 2.0);
        let q = point(3.0, 2.0);
        let l = line_through(&p, &q).unwrap();
        assert!(signed_distance(&l, [0.0, 5.0]).unwrap().abs() - 3.0 < 1e-12);
        let m = line_through(&point(2.0, 0.0), &point(2.0, 9.0)).unwrap();
        let x = to_euclidean(&intersect(&l, &m).unwrap()).unwrap();
        assert!((x[0] - 2.0).abs() < 1e-12 && (x[1] - 2.0).abs() < 1e-12);
        // Parallel lines meet at infinity.
        let par = line_through(&point(0.0, 7.0), &point(1.0, 7.0)).unwrap();
        assert!(to_euclidean(&intersect(&l, &par).unwrap()).is_none());
        assert_eq!(
            intersect(&l, &(l * 2.0)),
            Err(GeometryError::CoincidentLines)
        );
        // Circle x² + y² = 4 cut by y = 0 at ±2; missed by y = 3.
        let c = Ellipse::new([0.0, 0.0], 2.0, 2.0, 0.0).unwrap().to_conic();
        let pts = conic_line_intersections(&c, &Vector3::new(0.0, 1.0, 0.0)).unwrap();
        let mut xs: Vec<f64> = pts.iter().map(|p| to_euclidean(p).unwrap()[0]).collect();
        xs.sort_by(f64::total_cmp);
        assert!(
            (xs[0] + 2.0).abs() < 1e-9 && (xs[1] - 2.0).abs() < 1e-9,
            "{xs:?}"
        );
        assert!(conic_line_intersections(&c, &Vector3::new(0.0, 1.0, -3.0))
            .unwrap()
            .is_empty());
        // Pole of the line x = 4 w.r.t. the circle of radius 2 is (1, 0).
        let pl = to_euclidean(&pole(&c, &Vector3::new(1.0, 0.0, -4.0)).unwrap()).unwrap();
        assert!((pl[0] - 1.0).abs() < 1e-9 && pl[1].abs() < 1e-9);
        // Degenerate inputs are errors.
        assert!(Homography::new(Matrix3::zeros()).is_err());
        assert!(Homography::new(Matrix3::from_element(f64::NAN)).is_err());
        assert!(
            Ellipse::from_conic(&Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))).is_err()
        );
        assert!(
            Ellipse::from_conic(&Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0))).is_err()
        );
        let collinear = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        assert!(Homography::from_points(&collinear, &collinear).is_err());
        assert!(Homography::from_points(&collinear[..3], &collinear[..3]).is_err());
    }

    #[test]
    fn the_cheap_condition_bound_never_contradicts_the_svd() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
        let rotation = |rng: &mut rand_chacha::ChaCha8Rng| {
            let m = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            m.qr().q()
        };
        let (mut cheap, mut cases) = (0, 0);
        // σ_min/σ_max from 1 down to 1e-16, across the threshold, at scales
        // from 1e-30 to 1e30; then conics of small ellipses far from the
        // origin (pixel coordinates), the ill-conditioned kind the test meets
        for k in 0..20_000 {
            let m = if k % 4 == 3 {
                let e = Ellipse::new(
                    [
                        rng.random_range(-800.0..800.0),
                        rng.random_range(-800.0..800.0),
                    ],
                    rng.random_range(2.0..100.0),
                    rng.random_range(0.5..2.0),
                    rng.random_range(-1.6..1.6),
                )
                .unwrap();
                normalize_conic(&e.to_conic()).unwrap()
            } else {
                let r = 10f64.powf(rng.random_range(-16.0..0.0));
                let mid = rng.random_range(r..=1.0);
                let scale = 10f64.powf(rng.random_range(-30.0..30.0));
                rotation(&mut rng)
                    * Matrix3::from_diagonal(&Vector3::new(1.0, mid, r))
                    * rotation(&mut rng).transpose()
                    * scale
            };
            let by_svd = well_conditioned_by_svd(&m);
            if clearly_well_conditioned(&m) {
                assert!(by_svd, "{m}");
                cheap += 1;
            }
            cases += usize::from(by_svd);
            assert_eq!(well_conditioned(&m), by_svd, "{m}");
        }
        // and the bound decides most well-conditioned matrices by itself
        assert!(cheap * 10 > cases * 7, "{cheap} of {cases}");
    }
}
