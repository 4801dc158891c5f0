//! Least-squares fitting: lines by total least squares, ellipses by the
//! Halír–Flusser form of Fitzgibbon's direct fit with Hartley normalisation.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::Ellipse;

/// A line fitted by total least squares.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// Homogeneous line `(a, b, c)`, `a² + b² = 1`.
    pub line: Vector3<f64>,
    /// Centroid of the points, pixels.
    pub centroid: [f64; 2],
    /// Unit direction along the line.
    pub direction: [f64; 2],
    /// RMS orthogonal distance of the points from the line, pixels.
    pub rms_px: f64,
    /// Largest orthogonal distance, pixels.
    pub max_px: f64,
    /// Extent of the points along the direction, relative to the centroid: (min, max), pixels.
    pub extent: [f64; 2],
}

impl LineFit {
    /// Endpoints: the centroid moved to both ends of the extent.
    pub fn endpoints(&self) -> [[f64; 2]; 2] {
        let p = |t: f64| {
            [
                self.centroid[0] + t * self.direction[0],
                self.centroid[1] + t * self.direction[1],
            ]
        };
        [p(self.extent[0]), p(self.extent[1])]
    }

    /// Length between the endpoints, pixels.
    pub fn length_px(&self) -> f64 {
        self.extent[1] - self.extent[0]
    }

    /// The same fit with its direction turned, if need be, to point like
    /// `dir` (the homogeneous line and the extent follow).
    pub fn oriented_like(self, dir: [f64; 2]) -> LineFit {
        if self.direction[0] * dir[0] + self.direction[1] * dir[1] >= 0.0 {
            return self;
        }
        LineFit {
            line: -self.line,
            direction: [-self.direction[0], -self.direction[1]],
            extent: [-self.extent[1], -self.extent[0]],
            ..self
        }
    }
}

/// Total-least-squares line through ≥ 2 distinct points; `None` when the
/// points coincide or a value is not finite. The direction is oriented from
/// the first point towards the last.
pub fn fit_line(pts: &[[f64; 2]]) -> Option<LineFit> {
    let n = pts.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let (mut mx, mut my) = (0.0, 0.0);
    for p in pts {
        mx += p[0];
        my += p[1];
    }
    mx /= nf;
    my /= nf;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    if (sxx + syy).is_nan() || sxx + syy <= 1e-18 || !(sxx + syy).is_finite() {
        return None;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (s, c) = theta.sin_cos();
    let mut dir = [c, s];
    let (first, last) = (pts[0], pts[n - 1]);
    if (last[0] - first[0]) * dir[0] + (last[1] - first[1]) * dir[1] < 0.0 {
        dir = [-dir[0], -dir[1]];
    }
    let normal = [-dir[1], dir[0]];
    let cc = -(normal[0] * mx + normal[1] * my);
    let (mut ss, mut mxd, mut tmin, mut tmax) = (0.0, 0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        let d = normal[0] * p[0] + normal[1] * p[1] + cc;
        ss += d * d;
        mxd = mxd.max(d.abs());
        let t = (p[0] - mx) * dir[0] + (p[1] - my) * dir[1];
        tmin = tmin.min(t);
        tmax = tmax.max(t);
    }
    Some(LineFit {
        line: Vector3::new(normal[0], normal[1], cc),
        centroid: [mx, my],
        direction: dir,
        rms_px: (ss / nf).sqrt(),
        max_px: mxd,
        extent: [tmin, tmax],
    })
}

/// An ellipse fitted to points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EllipseFit {
    /// The ellipse.
    pub ellipse: Ellipse,
    /// Conic matrix, unit Frobenius norm, positive trace of the 2×2 block.
    pub conic: Matrix3<f64>,
    /// RMS Sampson (approximate orthogonal) distance of the points, pixels.
    pub rms_px: f64,
    /// Largest Sampson distance, pixels.
    pub max_px: f64,
}

/// Direct least-squares ellipse fit (Fitzgibbon, Pilu & Fisher 1999, in the
/// numerically stable form of Halír & Flusser 1998), on points first moved to
/// zero mean and RMS distance √2 (Hartley). Needs ≥ 5 points not on one line;
/// `None` when no real ellipse results or a value is not finite.
///
/// The fit minimises the algebraic distance subject to `4ac − b² = 1`, so it
/// always returns an ellipse (never a hyperbola) for non-degenerate input,
/// and recovers an exact ellipse from noise-free points on any arc.
pub fn fit_ellipse(pts: &[[f64; 2]]) -> Option<EllipseFit> {
    let n = pts.len();
    if n < 5 {
        return None;
    }
    let nf = n as f64;
    let (mut mx, mut my) = (0.0, 0.0);
    for p in pts {
        mx += p[0];
        my += p[1];
    }
    mx /= nf;
    my /= nf;
    let mut r2 = 0.0;
    for p in pts {
        r2 += (p[0] - mx).powi(2) + (p[1] - my).powi(2);
    }
    let rms = (r2 / nf).sqrt();
    if rms.is_nan() || rms <= 1e-12 || !rms.is_finite() {
        return None;
    }
    let frame = Frame {
        mx,
        my,
        s: std::f64::consts::SQRT_2 / rms,
    };
    let mut m = Moments::default();
    for p in pts {
        m.add(&frame, *p);
    }
    let conic = conic_from_moments(&m, &frame)?;
    finish_ellipse(conic, pts)
}

/// A conditioning frame `u = (x − mx)·s`, `v = (y − my)·s`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame {
    pub mx: f64,
    pub my: f64,
    pub s: f64,
}

/// The 15 distinct moments of `[u², uv, v², u, v, 1]` products needed by the
/// direct ellipse fit; additive, so span moments are prefix-sum differences.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments(pub [f64; 15]);

impl Moments {
    /// Adds one point (in image coordinates, moved into `frame`).
    #[inline]
    pub fn add(&mut self, frame: &Frame, p: [f64; 2]) {
        let u = (p[0] - frame.mx) * frame.s;
        let v = (p[1] - frame.my) * frame.s;
        let (uu, uv, vv) = (u * u, u * v, v * v);
        let m = &mut self.0;
        m[0] += uu * uu;
        m[1] += uu * uv;
        m[2] += uu * vv;
        m[3] += uv * vv;
        m[4] += vv * vv;
        m[5] += uu * u;
        m[6] += uu * v;
        m[7] += u * vv;
        m[8] += v * vv;
        m[9] += uu;
        m[10] += uv;
        m[11] += vv;
        m[12] += u;
        m[13] += v;
        m[14] += 1.0;
    }

    /// `self − other` (moments of a span from two prefix sums).
    pub fn sub(&self, other: &Moments) -> Moments {
        let mut out = [0.0; 15];
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.0[k] - other.0[k];
        }
        Moments(out)
    }
}

/// The direct-fit conic (image coordinates, unit Frobenius norm, positive
/// trace of the 2×2 block) from moments taken in `frame`.
pub(crate) fn conic_from_moments(mo: &Moments, frame: &Frame) -> Option<Matrix3<f64>> {
    let m = &mo.0;
    if m[14] < 5.0 {
        return None;
    }
    let (mx, my, s) = (frame.mx, frame.my, frame.s);
    // S1 = D1ᵀD1, S2 = D1ᵀD2, S3 = D2ᵀD2 with D1 = [u², uv, v²], D2 = [u, v, 1].
    let s1 = Matrix3::new(m[0], m[1], m[2], m[1], m[2], m[3], m[2], m[3], m[4]);
    let s2 = Matrix3::new(m[5], m[6], m[9], m[6], m[7], m[10], m[7], m[8], m[11]);
    let s3 = Matrix3::new(m[9], m[10], m[12], m[10], m[11], m[13], m[12], m[13], m[14]);
    let s3i = s3.try_inverse()?;
    let t = -(s3i * s2.transpose());
    let m = s1 + s2 * t;
    // M ← C1⁻¹ M with C1 = [[0,0,2],[0,-1,0],[2,0,0]].
    let m = Matrix3::new(
        m[(2, 0)] / 2.0,
        m[(2, 1)] / 2.0,
        m[(2, 2)] / 2.0,
        -m[(1, 0)],
        -m[(1, 1)],
        -m[(1, 2)],
        m[(0, 0)] / 2.0,
        m[(0, 1)] / 2.0,
        m[(0, 2)] / 2.0,
    );
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let (lams, nlam) = real_eigenvalues(&m);
    for &lam in &lams[..nlam] {
        let Some(a1) = null_vector(&(m - Matrix3::identity() * lam)) else {
            continue;
        };
        let cond = 4.0 * a1[0] * a1[2] - a1[1] * a1[1];
        if cond > 0.0 {
            // Among admissible eigenvectors prefer the smallest eigenvalue
            // (smallest algebraic error); theory gives exactly one.
            let key = lam.abs();
            if best.as_ref().is_none_or(|(k, _)| key < *k) {
                best = Some((key, a1));
            }
        }
    }
    let (_, a1) = best?;
    let a2 = t * a1;
    let (a, b, c) = (a1[0], a1[1], a1[2]);
    let (d, e, f) = (a2[0], a2[1], a2[2]);
    let cn = Matrix3::new(
        a,
        b / 2.0,
        d / 2.0,
        b / 2.0,
        c,
        e / 2.0,
        d / 2.0,
        e / 2.0,
        f,
    );
    // De-normalise: u = N x, C = Nᵀ Cn N.
    let nmat = Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0);
    let mut conic = nmat.transpose() * cn * nmat;
    conic = (conic + conic.transpose()) * 0.5;
    let norm = conic.norm();
    if norm.is_nan() || norm <= 0.0 || !norm.is_finite() {
        return None;
    }
    conic /= norm;
    if conic[(0, 0)] + conic[(1, 1)] < 0.0 {
        conic = -conic;
    }
    Some(conic)
}

/// Wraps a fitted conic with its ellipse and residuals over `pts`.
pub(crate) fn finish_ellipse(conic: Matrix3<f64>, pts: &[[f64; 2]]) -> Option<EllipseFit> {
    let ellipse = Ellipse::from_conic(&conic).ok()?;
    let (rms_px, max_px) = sampson_stats(&conic, pts)?;
    Some(EllipseFit {
        ellipse,
        conic,
        rms_px,
        max_px,
    })
}

/// Signed Sampson residuals of points w.r.t. an ellipse given as
/// `[cx, cy, a, b, θ]`: `Q / ‖∇Q‖` with `Q = u²/a² + v²/b² − 1` in the
/// ellipse frame (first-order orthogonal distance, pixels).
fn sampson_residuals(q: &[f64; 5], pts: &[[f64; 2]], out: &mut Vec<f64>) -> f64 {
    out.clear();
    let (s, c) = q[4].sin_cos();
    let (ia2, ib2) = (1.0 / (q[2] * q[2]), 1.0 / (q[3] * q[3]));
    let mut ss = 0.0;
    for p in pts {
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        let u = c * dx + s * dy;
        let v = -s * dx + c * dy;
        let val = u * u * ia2 + v * v * ib2 - 1.0;
        let g = 2.0 * ((u * ia2).powi(2) + (v * ib2).powi(2)).sqrt();
        let r = if g > 1e-300 { val / g } else { 0.0 };
        ss += r * r;
        out.push(r);
    }
    ss
}

/// Geometric refinement of an ellipse fit: Levenberg–Marquardt on the
/// Sampson (first-order orthogonal) distances of the points over the five
/// ellipse parameters, started from `init`. Removes most of the direct
/// fit's bias towards small ellipses on short noisy arcs. Returns `None`
/// when the refinement fails or leaves a worse ellipse than `init`.
pub fn refine_ellipse(init: &Ellipse, pts: &[[f64; 2]], max_iter: usize) -> Option<EllipseFit> {
    if pts.len() < 6 {
        return None;
    }
    let mut q = [
        init.center[0],
        init.center[1],
        init.semi_axes[0],
        init.semi_axes[1],
        init.angle_rad,
    ];
    let n = pts.len();
    let mut r = Vec::with_capacity(n);
    let mut rp = Vec::with_capacity(n);
    let mut cost = sampson_residuals(&q, pts, &mut r);
    let cost0 = cost;
    let mut lambda = 1e-3;
    let mut jac = vec![[0.0f64; 5]; n];
    for _ in 0..max_iter {
        // Analytic Jacobian of r = Q / (2h), h = sqrt(u²A² + v²B²).
        let (sn, cs) = q[4].sin_cos();
        let (aa, bb) = (1.0 / (q[2] * q[2]), 1.0 / (q[3] * q[3]));
        let (da, db) = (-2.0 / (q[2] * q[2] * q[2]), -2.0 / (q[3] * q[3] * q[3]));
        for (i, p) in pts.iter().enumerate() {
            let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
            let u = cs * dx + sn * dy;
            let v = -sn * dx + cs * dy;
            let qv = u * u * aa + v * v * bb - 1.0;
            let h = ((u * aa).powi(2) + (v * bb).powi(2)).sqrt().max(1e-300);
            let k = qv / (2.0 * h * h * h);
            let r_u = u * aa / h - k * u * aa * aa;
            let r_v = v * bb / h - k * v * bb * bb;
            let r_a = u * u / (2.0 * h) - k * u * u * aa;
            let r_b = v * v / (2.0 * h) - k * v * v * bb;
            jac[i] = [
                -cs * r_u + sn * r_v,
                -sn * r_u - cs * r_v,
                r_a * da,
                r_b * db,
                v * r_u - u * r_v,
            ];
        }
        let mut jtj = nalgebra::Matrix5::<f64>::zeros();
        let mut jtr = nalgebra::Vector5::<f64>::zeros();
        for i in 0..n {
            for a in 0..5 {
                jtr[a] += jac[i][a] * r[i];
                for b in a..5 {
                    jtj[(a, b)] += jac[i][a] * jac[i][b];
                }
            }
        }
        for a in 0..5 {
            for b in 0..a {
                jtj[(a, b)] = jtj[(b, a)];
            }
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut m = jtj;
            for a in 0..5 {
                m[(a, a)] += lambda * jtj[(a, a)].max(1e-12);
            }
            let Some(delta) = m.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let mut qn = q;
            for k in 0..5 {
                qn[k] += delta[k];
            }
            qn[2] = qn[2].abs();
            qn[3] = qn[3].abs();
            if !qn.iter().all(|v| v.is_finite()) || qn[3] <= 1e-6 {
                lambda *= 10.0;
                continue;
            }
            let cn = sampson_residuals(&qn, pts, &mut rp);
            if cn < cost {
                let rel = (cost - cn) / cost.max(1e-300);
                q = qn;
                cost = cn;
                std::mem::swap(&mut r, &mut rp);
                lambda = (lambda * 0.1).max(1e-12);
                improved = rel > 1e-6;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    if cost > cost0 {
        return None;
    }
    let e = Ellipse::new([q[0], q[1]], q[2], q[3], q[4]).ok()?;
    let mut conic = e.to_conic();
    if conic[(0, 0)] + conic[(1, 1)] < 0.0 {
        conic = -conic;
    }
    finish_ellipse(conic, pts)
}

/// Direct fit ([`fit_ellipse`]) followed by geometric refinement
/// ([`refine_ellipse`], up to 20 iterations); falls back to the direct fit
/// when the refinement does not improve it.
pub fn fit_ellipse_refined(pts: &[[f64; 2]]) -> Option<EllipseFit> {
    let direct = fit_ellipse(pts)?;
    match refine_ellipse(&direct.ellipse, pts, 20) {
        Some(r) if r.rms_px <= direct.rms_px => Some(r),
        _ => Some(direct),
    }
}

/// RMS and max Sampson distance of points from a conic.
pub fn sampson_stats(conic: &Matrix3<f64>, pts: &[[f64; 2]]) -> Option<(f64, f64)> {
    let dist = sampson_fn(conic)?;
    let (mut ss, mut mx) = (0.0, 0.0f64);
    for &p in pts {
        let d = dist(p);
        ss += d * d;
        mx = mx.max(d);
    }
    let rms = (ss / pts.len().max(1) as f64).sqrt();
    (rms.is_finite() && mx.is_finite()).then_some((rms, mx))
}

/// Sampson distance of `q` from a conic, with the conic's normalisation
/// done once.
pub(crate) fn sampson_fn(conic: &Matrix3<f64>) -> Option<impl Fn([f64; 2]) -> f64> {
    let n = conic.norm();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    let k = conic / n;
    let (a, b, c) = (k[(0, 0)], 0.5 * (k[(0, 1)] + k[(1, 0)]), k[(1, 1)]);
    let (d, e, f) = (
        0.5 * (k[(0, 2)] + k[(2, 0)]),
        0.5 * (k[(1, 2)] + k[(2, 1)]),
        k[(2, 2)],
    );
    Some(move |q: [f64; 2]| {
        let (x, y) = (q[0], q[1]);
        let gx = a * x + b * y + d;
        let gy = b * x + c * y + e;
        let v = gx * x + gy * y + d * x + e * y + f;
        let g2 = gx * gx + gy * gy;
        if g2 <= 1e-300 {
            f64::INFINITY
        } else {
            v.abs() / (2.0 * g2.sqrt())
        }
    })
}

/// Real eigenvalues of a 3×3 matrix, from its characteristic cubic: the
/// first `n` of the array (no allocation: called for every span fit).
fn real_eigenvalues(m: &Matrix3<f64>) -> ([f64; 3], usize) {
    // λ³ + a λ² + b λ + c = 0.
    let a = -m.trace();
    let b = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)]
        - m[(0, 2)] * m[(2, 0)]
        + m[(1, 1)] * m[(2, 2)]
        - m[(1, 2)] * m[(2, 1)];
    let c = -m.determinant();
    let q = (a * a - 3.0 * b) / 9.0;
    let r = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0;
    let mut out = ([0.0; 3], 0);
    if !(q.is_finite() && r.is_finite()) {
        return out;
    }
    let q3 = q * q * q;
    if r * r < q3 {
        let theta = (r / q3.sqrt()).clamp(-1.0, 1.0).acos();
        let sq = -2.0 * q.sqrt();
        for k in 0..3 {
            out.0[k] = sq * ((theta + std::f64::consts::TAU * k as f64) / 3.0).cos() - a / 3.0;
        }
        out.1 = 3;
    } else {
        let big_a = -r.signum() * (r.abs() + (r * r - q3).sqrt()).cbrt();
        let big_b = if big_a != 0.0 { q / big_a } else { 0.0 };
        out = ([big_a + big_b - a / 3.0, 0.0, 0.0], 1);
    }
    out
}

/// Angular coverage of points around an ellipse, degrees (0–360]: the
/// circle of eccentric anomalies (in 2° bins) minus the gaps wider than
/// `max_gap_deg`.
pub fn coverage_deg(e: &Ellipse, pts: &[[f64; 2]], max_gap_deg: f64) -> f64 {
    const BINS: usize = 180;
    const BIN_DEG: f64 = 360.0 / BINS as f64;
    if pts.is_empty() {
        return 0.0;
    }
    let (s, c) = e.angle_rad.sin_cos();
    // Occupied bins as a bit set.
    let mut occ = [0u64; BINS.div_ceil(64)];
    for p in pts {
        let (dx, dy) = (p[0] - e.center[0], p[1] - e.center[1]);
        let u = (c * dx + s * dy) / e.semi_axes[0];
        let v = (-s * dx + c * dy) / e.semi_axes[1];
        if let Some(k) = angle_bin(v, u, BIN_DEG, BINS) {
            occ[k / 64] |= 1 << (k % 64);
        }
    }
    // Around the circle, the empty runs between occupied bins (cyclically)
    // up to max_gap count as covered: the covered bins are all bins minus
    // the longer runs.
    let max_gap = (max_gap_deg.max(0.0) / BIN_DEG).floor() as usize;
    let (mut first, mut prev) = (None, 0usize);
    let mut uncovered = 0usize;
    for (w, &word) in occ.iter().enumerate() {
        let mut bits = word;
        while bits != 0 {
            let k = 64 * w + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            if first.is_none() {
                first = Some(k);
            } else if k - prev - 1 > max_gap {
                uncovered += k - prev - 1;
            }
            prev = k;
        }
    }
    let Some(first) = first else {
        return 0.0;
    };
    let wrap = first + BINS - prev - 1;
    if wrap > max_gap {
        uncovered += wrap;
    }
    let covered = BINS - uncovered;
    // A set confined to one bin covers about one bin; never more than the circle.
    (covered as f64 * BIN_DEG).clamp(BIN_DEG, 360.0)
}

/// The bin `⌊atan2(y, x)° mod 360 / bin_deg⌋` (at most `bins − 1`), `None`
/// when not finite: exactly what the libm `atan2` gives, faster. A
/// polynomial `atan` (error < 1e-6 rad) decides the bin unless the angle is
/// within 2e-4 bins of a bin edge, where the libm `atan2` decides.
fn angle_bin(y: f64, x: f64, bin_deg: f64, bins: usize) -> Option<usize> {
    let exact = || {
        let a = y.atan2(x).to_degrees().rem_euclid(360.0) / bin_deg;
        a.is_finite().then(|| (a as usize).min(bins - 1))
    };
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if !(hi > 0.0 && hi.is_finite() && lo.is_finite()) {
        return exact();
    }
    // atan(t), t ∈ [0, 1]: above tan 15° by atan t = 30° + atan((√3 t − 1)/(t + √3)),
    // then the odd series to z⁹ on |z| ≤ tan 15° (truncation ≤ 0.27¹¹/11 < 2e-7).
    const SQRT3: f64 = 1.732_050_807_568_877_2;
    const TAN15: f64 = 0.267_949_192_431_122_7;
    let t = lo / hi;
    let (z, base) = if t > TAN15 {
        ((SQRT3 * t - 1.0) / (t + SQRT3), std::f64::consts::FRAC_PI_6)
    } else {
        (t, 0.0)
    };
    let z2 = z * z;
    let series = z * (1.0 + z2 * (-1.0 / 3.0 + z2 * (0.2 + z2 * (-1.0 / 7.0 + z2 / 9.0))));
    let mut r = base + series;
    if ay > ax {
        r = std::f64::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = std::f64::consts::PI - r;
    }
    if y < 0.0 {
        r = -r;
    }
    // r ∈ [−π, π]: rem_euclid(360°) without fmod.
    let deg = r.to_degrees();
    let a = if deg < 0.0 { deg + 360.0 } else { deg } / bin_deg;
    let k = a as usize;
    let frac = a - k as f64;
    if !(2e-4..=1.0 - 2e-4).contains(&frac) {
        return exact();
    }
    Some(k.min(bins - 1))
}

/// Unit null vector of a (numerically) rank-2 3×3 matrix: the largest cross
/// product of two of its rows.
fn null_vector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let r0 = m.row(0).transpose();
    let r1 = m.row(1).transpose();
    let r2 = m.row(2).transpose();
    let cands = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = cands.iter().max_by(|a, b| a.norm().total_cmp(&b.norm()))?;
    let n = best.norm();
    if n > 1e-300 && n.is_finite() {
        Some(best / n)
    } else {
        // Rank ≤ 1: fall back to SVD.
        let svd = m.svd(false, true);
        let vt = svd.v_t?;
        let i = svd.singular_values.imin();
        Some(vt.row(i).transpose())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(e: &Ellipse, t0: f64, span_deg: f64, n: usize) -> Vec<[f64; 2]> {
        (0..n)
            .map(|k| e.point_at(t0 + span_deg.to_radians() * k as f64 / (n - 1) as f64))
            .collect()
    }

    #[test]
    fn exact_ellipse_recovered_from_arcs_down_to_60_degrees() {
        let cases = [
            Ellipse::new([384.0, 288.0], 40.0, 25.0, 0.4).unwrap(),
            Ellipse::new([10.0, 500.0], 6.0, 4.5, -1.2).unwrap(),
            Ellipse::new([700.0, 30.0], 120.0, 30.0, 1.5).unwrap(),
        ];
        for e in &cases {
            for (t0, span) in [(0.0, 360.0), (1.0, 180.0), (2.5, 120.0), (-0.7, 60.0)] {
                let pts = arc(e, t0, span, 40);
                let f = fit_ellipse(&pts).expect("fit");
                let g = f.ellipse;
                let tol = 1e-6 * e.semi_axes[0];
                assert!(
                    (g.center[0] - e.center[0]).abs() < tol
                        && (g.center[1] - e.center[1]).abs() < tol,
                    "{e:?} span {span}: {g:?}"
                );
                assert!((g.semi_axes[0] - e.semi_axes[0]).abs() < tol, "{g:?}");
                assert!((g.semi_axes[1] - e.semi_axes[1]).abs() < tol, "{g:?}");
                let da = (g.angle_rad - e.angle_rad).rem_euclid(std::f64::consts::PI);
                assert!(da.min(std::f64::consts::PI - da) < 1e-6, "{g:?}");
                assert!(f.rms_px < 1e-6, "{}", f.rms_px);
                let cov = coverage_deg(&g, &pts, 20.0);
                assert!(
                    (cov - span).abs() <= 2.5 || span == 360.0,
                    "{cov} vs {span}"
                );
            }
        }
    }

    #[test]
    fn refinement_keeps_exact_fits_and_reduces_short_arc_bias() {
        use rand::{Rng, SeedableRng};
        let e = Ellipse::new([300.0, 200.0], 30.0, 20.0, 0.7).unwrap();
        let exact = arc(&e, 0.4, 90.0, 40);
        let f = fit_ellipse_refined(&exact).unwrap();
        assert!((f.ellipse.center[0] - 300.0).abs() < 1e-6 && f.rms_px < 1e-6);
        // Noisy 90° arcs: the refined centre error is smaller on average.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut d_direct, mut d_refined) = (0.0, 0.0);
        for k in 0..20 {
            let pts: Vec<[f64; 2]> = arc(&e, k as f64 * 0.3, 90.0, 40)
                .into_iter()
                .map(|p| {
                    [
                        p[0] + rng.random_range(-0.4..0.4),
                        p[1] + rng.random_range(-0.4..0.4),
                    ]
                })
                .collect();
            let c =
                |f: &EllipseFit| (f.ellipse.center[0] - 300.0).hypot(f.ellipse.center[1] - 200.0);
            d_direct += c(&fit_ellipse(&pts).unwrap());
            d_refined += c(&fit_ellipse_refined(&pts).unwrap());
        }
        assert!(
            d_refined < 0.7 * d_direct,
            "refined {d_refined} direct {d_direct}"
        );
    }

    #[test]
    fn coverage_is_that_of_the_walk_around_the_circle() {
        use rand::{Rng, SeedableRng};
        // The reference: walk the 180 bins from the first occupied one.
        fn walk(e: &Ellipse, pts: &[[f64; 2]], max_gap_deg: f64) -> f64 {
            let (s, c) = e.angle_rad.sin_cos();
            let mut occ = [false; 180];
            for p in pts {
                let (dx, dy) = (p[0] - e.center[0], p[1] - e.center[1]);
                let u = (c * dx + s * dy) / e.semi_axes[0];
                let v = (-s * dx + c * dy) / e.semi_axes[1];
                let a = v.atan2(u).to_degrees().rem_euclid(360.0) / 2.0;
                if a.is_finite() {
                    occ[(a as usize).min(179)] = true;
                }
            }
            let Some(first) = occ.iter().position(|&o| o) else {
                return 0.0;
            };
            let max_gap = (max_gap_deg.max(0.0) / 2.0).floor() as usize;
            let (mut covered, mut gap) = (0, 0);
            for k in 1..=180 {
                if occ[(first + k) % 180] {
                    covered += 1 + if gap <= max_gap { gap } else { 0 };
                    gap = 0;
                } else {
                    gap += 1;
                }
            }
            (covered as f64 * 2.0).clamp(2.0, 360.0)
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let e = Ellipse::new([40.0, 30.0], 20.0, 12.0, 0.3).unwrap();
        for n in [0usize, 1, 2, 5, 20, 100, 400] {
            for _ in 0..200 {
                // Clustered anomalies, so that gaps of all lengths occur.
                let (t0, span) = (rng.random_range(-4.0..4.0), rng.random_range(0.05..7.0));
                let pts: Vec<[f64; 2]> = (0..n)
                    .map(|_| e.point_at(t0 + span * rng.random::<f64>().powi(2)))
                    .collect();
                for gap in [0.0, 5.0, 12.0, 45.0, 400.0] {
                    assert_eq!(coverage_deg(&e, &pts, gap), walk(&e, &pts, gap));
                }
            }
        }
    }

    #[test]
    fn angle_bins_are_those_of_libm_atan2() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let exact = |y: f64, x: f64, w: f64, n: usize| {
            let a = y.atan2(x).to_degrees().rem_euclid(360.0) / w;
            a.is_finite().then(|| (a as usize).min(n - 1))
        };
        let mut cases: Vec<(f64, f64)> = (0..200_000)
            .map(|_| (rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)))
            .collect();
        // Bin edges, axes, diagonals, zeros (both signs), tiny and non-finite values.
        for k in 0..=720 {
            let t = (k as f64 * 0.5).to_radians();
            cases.push((t.sin(), t.cos()));
            cases.push((3.0 * t.sin(), 3.0 * t.cos()));
        }
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            f64::INFINITY,
            f64::NAN,
        ] {
            for w in [0.0, -0.0, 1.0, -1.0, 1e-300, f64::NEG_INFINITY, f64::NAN] {
                cases.push((v, w));
            }
        }
        for (y, x) in cases {
            for (w, n) in [(2.0, 180), (5.0, 72)] {
                assert_eq!(angle_bin(y, x, w, n), exact(y, x, w, n), "atan2({y}, {x})");
            }
        }
    }

    #[test]
    fn exact_circle_recovered() {
        let e = Ellipse::new([50.0, 60.0], 10.0, 10.0, 0.0).unwrap();
        let f = fit_ellipse(&arc(&e, 0.3, 90.0, 30)).unwrap();
        assert!((f.ellipse.center[0] - 50.0).abs() < 1e-7);
        assert!((f.ellipse.semi_axes[1] - 10.0).abs() < 1e-7);
    }

    #[test]
    fn degenerate_point_sets_give_none() {
        let line: Vec<[f64; 2]> = (0..20).map(|i| [i as f64, 2.0 * i as f64 + 1.0]).collect();
        assert!(fit_ellipse(&line).is_none());
        assert!(fit_ellipse(&line[..4]).is_none());
        assert!(fit_ellipse(&[[1.0, 1.0]; 10]).is_none());
        assert!(fit_ellipse(&[[f64::NAN, 1.0]; 10]).is_none());
        assert!(fit_line(&[[1.0, 1.0]; 3]).is_none());
        assert!(fit_line(&[[1.0, 1.0]]).is_none());
    }

    #[test]
    fn exact_line_recovered() {
        // 3x - 4y + 12 = 0 → normalised (0.6, -0.8, 2.4).
        let pts: Vec<[f64; 2]> = (0..30)
            .map(|i| {
                let x = -5.0 + i as f64 * 1.7;
                [x, (3.0 * x + 12.0) / 4.0]
            })
            .collect();
        let f = fit_line(&pts).unwrap();
        let l = f.line * f.line.z.signum() / 2.4 * 2.4;
        let expect = Vector3::new(0.6, -0.8, 2.4);
        assert!(
            (l - expect).norm() < 1e-9 || (l + expect).norm() < 1e-9,
            "{l}"
        );
        assert!(f.rms_px < 1e-9);
        let [p0, p1] = f.endpoints();
        assert!((p0[0] - pts[0][0]).abs() < 1e-9 && (p1[0] - pts[29][0]).abs() < 1e-9);
        assert!((f.length_px() - 29.0 * 1.7 * 1.25).abs() < 1e-9);
    }

    #[test]
    fn noisy_fit_residual_tracks_noise() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let e = Ellipse::new([100.0, 80.0], 30.0, 20.0, 0.3).unwrap();
        let pts: Vec<[f64; 2]> = arc(&e, 0.0, 360.0, 200)
            .into_iter()
            .map(|p| {
                [
                    p[0] + rng.random_range(-0.2..0.2),
                    p[1] + rng.random_range(-0.2..0.2),
                ]
            })
            .collect();
        let f = fit_ellipse(&pts).unwrap();
        assert!(f.rms_px > 0.03 && f.rms_px < 0.2, "{}", f.rms_px);
        assert!((f.ellipse.center[0] - 100.0).abs() < 0.1);
    }
}
