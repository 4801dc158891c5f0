//! End trimming of a fitted line against its robust fit.
//!
//! A straight run cut from a chain by the polyline split often reaches a
//! few pixels into the rounded corner beyond it. The total-least-squares
//! fit over the whole run is tilted towards those points, and its RMS grows
//! with them, so a trim that judges the ends by that fit and that RMS keeps
//! them: on a short side (18 px between two 9 px corners) the line ends up
//! 2–3° off. Judged against a robust line of the run — refitted on the
//! points near the better of the whole run's line and its middle half's,
//! which the bent ends are not — they stand out. A bump in the middle of
//! the run (a crossing edge) is left out of the robust line too, so it does
//! not tilt it and cut good ends.

use super::fit::{fit_line, LineFit};
use super::segment::LineSums;

/// Fewest points of a run for the robust test.
const MIN_RUN_POINTS: usize = 12;

/// Inliers of the robust line: within this distance, pixels (sub-pixel edge
/// noise is ~0.05–0.1 px).
const INLIER_PX: f64 = 0.2;

/// Refits of the robust line on its inliers.
const REFITS: usize = 2;

/// An end point is trimmed beyond `max(TRIM_SIGMAS · σ, TRIM_FLOOR_PX)` from
/// the robust line, σ the RMS distance of its inliers.
const TRIM_SIGMAS: f64 = 3.0;
const TRIM_FLOOR_PX: f64 = 0.25;

/// Smallest change of direction for which a trimmed fit replaces the input, degrees.
const MIN_TURN_DEG: f64 = 1.0;

/// `pts[lo..hi]` trimmed at both ends of the points farther from its robust
/// line than its noise allows, with the line refitted (by total least
/// squares, on every point kept); the input range and `fit` when no end
/// point is off, or when the trim turns the line by less than
/// `MIN_TURN_DEG`.
pub(super) fn trim_to_core(
    pts: &[[f64; 2]],
    fit: LineFit,
    lo: usize,
    hi: usize,
) -> (LineFit, usize, usize) {
    let run = &pts[lo..hi];
    let n = run.len();
    // A run on its line within the inlier distance is left as it is (most are).
    if n < MIN_RUN_POINTS || fit.max_px <= INLIER_PX {
        return (fit, lo, hi);
    }
    // Coordinates about the first point (conditioning of the sums).
    let o = run[0];
    let d = |l: &[f64; 3], q: &[f64; 2]| (l[0] * (q[0] - o[0]) + l[1] * (q[1] - o[1]) + l[2]).abs();
    let n_ = fit.line;
    let whole = [n_.x, n_.y, n_.z + n_.x * o[0] + n_.y * o[1]];
    let q = n / 4;
    let mut s = LineSums::default();
    for p in &run[q..n - q] {
        s.push(p[0] - o[0], p[1] - o[1]);
    }
    let Some((mid, _)) = s.tls_line() else {
        return (fit, lo, hi);
    };
    // One pass: the inliers of both candidates, counted and summed.
    let (mut sw, mut sm) = (LineSums::default(), LineSums::default());
    for p in run {
        let (x, y) = (p[0] - o[0], p[1] - o[1]);
        if d(&whole, p) <= INLIER_PX {
            sw.push(x, y);
        }
        if d(&mid, p) <= INLIER_PX {
            sm.push(x, y);
        }
    }
    // The candidate more points lie on (ties: the whole run's line),
    // refitted on its inliers, then once more on the refit's.
    let mut inl = if sm.n > sw.n { sm } else { sw };
    let mut robust = None;
    for refit in 0..REFITS {
        if 2.0 * inl.n < n as f64 {
            break;
        }
        let Some((l, rms)) = inl.tls_line() else {
            break;
        };
        robust = Some((l, rms));
        if refit + 1 < REFITS {
            inl = LineSums::default();
            for p in run.iter().filter(|p| d(&l, p) <= INLIER_PX) {
                inl.push(p[0] - o[0], p[1] - o[1]);
            }
        }
    }
    let Some((robust, sigma)) = robust else {
        return (fit, lo, hi);
    };
    let lim = (TRIM_SIGMAS * sigma).max(TRIM_FLOOR_PX);
    let off = |q: &[f64; 2]| d(&robust, q) > lim;
    let (mut a, mut b) = (lo, hi);
    // At most a quarter of the run from either end.
    while a < lo + n / 4 && off(&pts[a]) {
        a += 1;
    }
    while b > hi - n / 4 && off(&pts[b - 1]) {
        b -= 1;
    }
    if (a, b) == (lo, hi) {
        return (fit, lo, hi);
    }
    match fit_line(&pts[a..b]) {
        // Kept only when it turns the line: a trim that leaves the
        // direction within `MIN_TURN_DEG` only shortens a line that was
        // right, and the features recognition learned from stay as they were.
        Some(f) if turn_deg(&f, &fit) >= MIN_TURN_DEG => (f.oriented_like(fit.direction), a, b),
        _ => (fit, lo, hi),
    }
}

/// Angle between two fits' directions, degrees (mod 180°).
fn turn_deg(a: &LineFit, b: &LineFit) -> f64 {
    (a.direction[0] * b.direction[0] + a.direction[1] * b.direction[1])
        .abs()
        .min(1.0)
        .acos()
        .to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Angle between the fit's direction and `dir`, degrees (mod 180°).
    fn angle_err_deg(f: &LineFit, dir: [f64; 2]) -> f64 {
        (f.direction[0] * dir[0] + f.direction[1] * dir[1])
            .abs()
            .min(1.0)
            .acos()
            .to_degrees()
    }

    /// A short side of `len` px along `dir`, its points 1 px apart with a
    /// deterministic ±`noise` px zig-zag across it, and `bend[0]` px of the
    /// 9 px corner arc before it, `bend[1]` px after it (both turning the
    /// same way).
    fn short_side(dir: [f64; 2], len: f64, bend: [f64; 2], noise: f64) -> Vec<[f64; 2]> {
        let nrm = [-dir[1], dir[0]];
        let at = |t: f64, off: f64| {
            [
                100.0 + t * dir[0] + off * nrm[0],
                50.0 + t * dir[1] + off * nrm[1],
            ]
        };
        let r = 9.0;
        let mut pts = Vec::new();
        let mut s = -bend[0];
        let mut k = 0;
        while s <= len + bend[1] + 1e-9 {
            // Past an end, the corner circle: offset r − √(r² − u²), u the distance beyond it.
            let u = if s < 0.0 { -s } else { (s - len).max(0.0) };
            let off = r - (r * r - u * u).sqrt();
            let z = if k % 2 == 0 { noise } else { -noise };
            pts.push(at(s, off + z));
            s += 1.0;
            k += 1;
        }
        pts
    }

    #[test]
    fn bent_ends_are_trimmed_and_the_side_keeps_its_direction() {
        for (i, a) in [0.1f64, 0.7, 1.3, 2.9].into_iter().enumerate() {
            let dir = [a.cos(), a.sin()];
            // 5 px into one corner arc and 2 px into the other, 0.05 or
            // 0.1 px noise: the TLS fit of the whole run is tilted by the
            // corners' pull.
            let pts = short_side(dir, 18.0, [5.0, 2.0], 0.05 * (1 + i % 2) as f64);
            let whole = fit_line(&pts).unwrap();
            assert!(
                angle_err_deg(&whole, dir) > 1.0,
                "{}",
                angle_err_deg(&whole, dir)
            );
            let (f, lo, hi) = trim_to_core(&pts, whole, 0, pts.len());
            assert!(lo > 0, "{a}: not trimmed ({lo}..{hi} of {})", pts.len());
            assert!(
                angle_err_deg(&f, dir) < 0.3,
                "{a}: {:.3}° after the trim (whole run {:.3}°)",
                angle_err_deg(&f, dir),
                angle_err_deg(&whole, dir)
            );
            // The side itself (18 px) is kept.
            assert!(f.length_px() > 17.0, "{a}: {}", f.length_px());
        }
    }

    #[test]
    fn straight_run_and_run_with_a_bump_keep_their_ends() {
        let dir = [0.8f64, 0.6];
        // A straight run: nothing to trim.
        let pts = short_side(dir, 30.0, [0.0, 0.0], 0.05);
        let fit = fit_line(&pts).unwrap();
        let (_, lo, hi) = trim_to_core(&pts, fit, 0, pts.len());
        assert_eq!((lo, hi), (0, pts.len()));
        // A bump of 0.6 px over 7 points in the middle (a crossing edge):
        // the ends are on the line and stay.
        let mut bumped = pts.clone();
        let nrm = [-dir[1], dir[0]];
        for q in &mut bumped[12..19] {
            q[0] += 0.6 * nrm[0];
            q[1] += 0.6 * nrm[1];
        }
        let fit = fit_line(&bumped).unwrap();
        let (_, lo, hi) = trim_to_core(&bumped, fit, 0, bumped.len());
        assert_eq!((lo, hi), (0, bumped.len()));
    }

    #[test]
    fn short_runs_are_left_alone() {
        let pts = short_side([1.0, 0.0], 6.0, [2.0, 2.0], 0.0);
        assert!(pts.len() < MIN_RUN_POINTS);
        let fit = fit_line(&pts).unwrap();
        let (f, lo, hi) = trim_to_core(&pts, fit, 0, pts.len());
        assert_eq!((f, lo, hi), (fit, 0, pts.len()));
    }
}
