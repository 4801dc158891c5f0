//! Hole refinement: a hole whose wall or shadow shows is fitted by the
//! feature stage as its lit opening (the table seen through it), smaller
//! than the hole and eccentric; the hole's top-face rim lies around it, cut
//! only where the wall's shadow side narrows the opening.
//!
//! Around a conic `C` (centre `c`, semi-axes `a ≥ b`), the edge points at a
//! distance from `c` in `[`[`RHO_MIN`]`·b, `[`RHO_MAX`]`·a]` (a disk, not a
//! scaled copy of `C`: the rim may be rounder than the opening) whose
//! gradient is within 45° of the direction from `c` ([`MIN_COS`]) are
//! binned by their angle around `c` (about one bin per pixel of contour);
//! in each bin the outermost points (within [`OUTER_PX`]) are kept: on the
//! lit side of the opening that is the opening's own contour, which is the
//! rim there, and on the shadow side the rim beyond the wall. Nothing else
//! lies there on a part: just outside a hole is its top face. The kept
//! points are fitted (direct fit, then twice on all the points within
//! [`INLIER_PX`] — the rim may show behind an edge farther out — and a
//! geometric refinement), and the fit replaces `C` when it is tight (RMS ≤
//! [`MAX_RMS_PX`]), covered over ≥ [`MIN_COVERAGE_DEG`] by points whose
//! gradient is along its normal ([`RIM_COS`]: a straight edge crossing the
//! search region is not), larger than `C` by a factor in
//! `[`[`MIN_GROWTH`]`, `[`RHO_MAX`]`]`, centred near `C` ([`MAX_SHIFT`]), no
//! less round than `C` less [`ROUNDNESS_SLACK`], touching `C` over ≥ 90°
//! and leaving it in one gap only (the wall's side; a conic inside another
//! that touches it at both ends of its major axis is another contour), and
//! not a conic already there. A conic correctly fitted has nothing outside
//! it but its own contour, so it stays as it is.
//!
//! Measured on the recognition bench's scenes (`examples/hole_fit.rs`):
//! holes fitted under 93 % of their size, scene2 kind (textured tables),
//! 132 of 576 before, 97 after; most of the rest are walls too thin for a
//! second edge (one edge, between the wall and the lit opening).

use crate::edges::Edges;
use crate::features::sampson_fn;
use crate::features::{coverage_deg, fit_ellipse, refine_ellipse};
use crate::geometry::Ellipse;

use super::concentric::{angle, same, PointGrid};
use super::configurations::{Conic, GroupingParams, Primitives};

/// Smallest distance searched, in the conic's semi-minor axes: the
/// opening's fit, an ellipse through a lens-shaped contour, lies outside
/// the rim on the lit side.
const RHO_MIN: f64 = 0.75;
/// Largest distance searched, in the conic's semi-major axes, and the
/// largest growth: a rim is at most about a third larger than its opening
/// (the narrowest measured, a rim's hole, 0.77 of its size); a tyre's outer
/// edge, 1.45 times its hole, lies beyond.
const RHO_MAX: f64 = 1.35;
/// Points within this of the bin's outermost radius are kept, pixels.
const OUTER_PX: f64 = 0.8;
/// Inlier distance of the refits, pixels.
const INLIER_PX: f64 = 0.8;
/// Largest RMS Sampson distance of an accepted rim, pixels.
const MAX_RMS_PX: f64 = 0.3;
/// Smallest angular coverage of an accepted rim, degrees.
const MIN_COVERAGE_DEG: f64 = 270.0;
/// A rim less than this factor larger than the conic is the conic itself.
const MIN_GROWTH: f64 = 1.04;
/// The rim's axis ratio `b/a` at least the conic's less this.
const ROUNDNESS_SLACK: f64 = 0.08;
/// Largest distance between the centres of the opening's fit and the rim,
/// in the rim's semi-minor axes.
const MAX_SHIFT: f64 = 0.6;
/// Gradients of the rim's points within this angle of its normal (cos).
const RIM_COS: f64 = 0.9;
/// An outermost point at least this normalised radius of the conic lies
/// beyond it (in the gap the rim leaves).
const BEYOND: f64 = 1.06;
/// The growth, roundness and centre tests on the direct fit, before its
/// geometric refinement, are wider by this factor.
const PRE_SLACK: f64 = 1.1;
/// Samples of the opening's contour tested against the rim.
const TOUCH_SAMPLES: usize = 72;
/// A sample within this Sampson distance of the rim touches it, pixels.
const TOUCH_PX: f64 = 1.0;
/// At least this many samples (90°) touch the rim: its lit side.
const MIN_TOUCH_SAMPLES: usize = 18;
/// A run of this many samples (20°) or more off the rim is a gap; at most
/// one is allowed (the wall's side).
const MIN_GAP_SAMPLES: usize = 4;
/// Gradients within this angle of the direction from the centre (cos):
/// the rim is neither concentric with the opening nor of its shape.
const MIN_COS: f64 = 0.7;
/// Largest refined semi-major axis, pixels (a tyre's hole in the scene
/// images is about 40 px).
const MAX_SEMI_AXIS_PX: f64 = 60.0;
/// Smallest refined semi-minor axis, pixels.
const MIN_SEMI_AXIS_PX: f64 = 2.5;

impl Primitives {
    /// Replaces each conic that is the lit opening of a hole narrowed by its
    /// wall's shadow with the hole's top-face rim found around it in the
    /// edge points (see the `holes` module docs); indices are kept. Returns
    /// how many were replaced.
    pub fn refine_holes(&mut self, edges: &Edges) -> usize {
        if self.conics.is_empty() {
            return 0;
        }
        self.refine_holes_in(&PointGrid::new(edges))
    }

    /// What recognition and learning do before grouping: hole refinement
    /// (if `grouping.refine_holes`), then concentric completion, on one
    /// bucketing of the edge points. Returns (refined, added).
    pub(crate) fn complete(&mut self, edges: &Edges, grouping: &GroupingParams) -> (usize, usize) {
        let concentric = grouping.concentric_max_ratio.is_finite()
            && grouping.concentric_max_ratio > super::concentric::MIN_RATIO;
        if self.conics.is_empty() || !(grouping.refine_holes || concentric) {
            return (0, 0);
        }
        let grid = PointGrid::new(edges);
        let refined = if grouping.refine_holes {
            self.refine_holes_in(&grid)
        } else {
            0
        };
        (
            refined,
            self.complete_concentric_in(&grid, grouping.concentric_max_ratio),
        )
    }

    /// [`Primitives::refine_holes`] on edge points already bucketed.
    fn refine_holes_in(&mut self, grid: &PointGrid) -> usize {
        let mut refined = 0;
        let mut scratch = Scratch::default();
        for i in 0..self.conics.len() {
            let seed = self.conics[i].ellipse;
            if seed.semi_axes[1] < MIN_SEMI_AXIS_PX || seed.semi_axes[0] > MAX_SEMI_AXIS_PX {
                continue;
            }
            let Some(rim) = rim_around(grid, &seed, &mut scratch) else {
                continue;
            };
            if self
                .conics
                .iter()
                .enumerate()
                .any(|(j, c)| j != i && same(&c.ellipse, &rim))
            {
                continue;
            }
            self.conics[i] = Conic::new(rim);
            refined += 1;
        }
        refined
    }
}

/// A candidate rim point: angle bin, distance from the centre, normalised
/// radius of the seed through it, position, gradient.
type Candidate = (usize, f64, f64, [f64; 2], [f64; 2]);

/// Buffers reused from one conic to the next.
#[derive(Default)]
struct Scratch {
    best: Vec<f64>,
    cand: Vec<Candidate>,
}

/// The top-face rim around the opening `seed`, if the edge points show one.
fn rim_around(grid: &PointGrid, seed: &Ellipse, scratch: &mut Scratch) -> Option<Ellipse> {
    let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
    let (s, c) = seed.angle_rad.sin_cos();
    let size = (a * b).sqrt();
    // about one bin per pixel of contour, at least 10°
    let nb = ((std::f64::consts::TAU * size).round() as usize).clamp(36, 180);
    let Scratch { best, cand } = scratch;
    best.clear();
    best.resize(nb, 0.0);
    cand.clear();
    // A disk, not a scaled copy of the seed: the seed is narrowed along
    // one direction, the rim may be rounder.
    let (lo, hi) = (RHO_MIN * b, RHO_MAX * a);
    grid.for_disk(seed.center, hi + 1.0, |p| {
        let (dx, dy) = (p[0] as f64 - seed.center[0], p[1] as f64 - seed.center[1]);
        let d2 = dx * dx + dy * dy;
        if !(d2 >= lo * lo && d2 <= hi * hi) {
            return;
        }
        let (gx, gy) = (p[2] as f64, p[3] as f64);
        let dot = dx * gx + dy * gy;
        if dot * dot < MIN_COS * MIN_COS * d2 * (gx * gx + gy * gy) {
            return;
        }
        let u = (c * dx + s * dy) / a;
        let v = (-s * dx + c * dy) / b;
        let k = ((angle(dx, dy) / std::f64::consts::TAU * nb as f64) as usize).min(nb - 1);
        let d = d2.sqrt();
        best[k] = best[k].max(d);
        cand.push((
            k,
            d,
            (u * u + v * v).sqrt(),
            [p[0] as f64, p[1] as f64],
            [gx, gy],
        ));
    });
    let occupied = best.iter().filter(|&&r| r > 0.0).count();
    if (occupied as f64) < MIN_COVERAGE_DEG / 360.0 * nb as f64 {
        return None;
    }
    let outer = |q: &&Candidate| q.1 >= best[q.0] - OUTER_PX;
    // Nothing reaches beyond the conic's own contour over the 20° of a
    // gap: no rim to find (most conics; the fit is the costly part).
    let mut beyond = 0usize;
    let mut last = usize::MAX;
    for q in cand.iter().filter(outer) {
        if q.2 >= BEYOND && q.0 != last {
            beyond += 1;
            last = q.0;
        }
    }
    if beyond * 360 < MIN_GAP_SAMPLES * 360 / TOUCH_SAMPLES * nb {
        return None;
    }
    let pts: Vec<[f64; 2]> = cand.iter().filter(outer).map(|q| q.3).collect();
    let all: Vec<[f64; 2]> = cand.iter().map(|q| q.3).collect();
    // growth, roundness and centre (`slack` ≥ 1 widens them)
    let shaped = |e: &Ellipse, slack: f64| {
        let (ra, rb) = (e.semi_axes[0], e.semi_axes[1]);
        let growth = (ra * rb).sqrt() / size;
        let off = (e.center[0] - seed.center[0]).hypot(e.center[1] - seed.center[1]);
        growth >= MIN_GROWTH / slack
            && growth <= RHO_MAX * slack
            && rb / ra >= b / a - ROUNDNESS_SLACK * slack
            && off <= MAX_SHIFT * rb * slack
    };
    let rim = fit_rim(&pts, &all, |e| shaped(e, PRE_SLACK))?;
    if !shaped(&rim, 1.0) {
        return None;
    }
    // The rim's points have their gradient along its normal (a straight
    // edge crossing the search region does not, over most of the arc it
    // would lend the fit) and cover it.
    let dist = sampson_fn(&rim.to_conic())?;
    let (ra, rb) = (rim.semi_axes[0], rim.semi_axes[1]);
    let (rs, rc) = rim.angle_rad.sin_cos();
    let along: Vec<[f64; 2]> = cand
        .iter()
        .filter(|q| {
            let (dx, dy) = (q.3[0] - rim.center[0], q.3[1] - rim.center[1]);
            let (nu, nv) = (
                (rc * dx + rs * dy) / (ra * ra),
                (-rs * dx + rc * dy) / (rb * rb),
            );
            let (nx, ny) = (rc * nu - rs * nv, rs * nu + rc * nv);
            let dot = nx * q.4[0] + ny * q.4[1];
            dist(q.3) <= INLIER_PX
                && dot * dot
                    >= RIM_COS * RIM_COS * (nx * nx + ny * ny) * (q.4[0] * q.4[0] + q.4[1] * q.4[1])
        })
        .map(|q| q.3)
        .collect();
    let cov = coverage_deg(&rim, &along, max_gap(&rim));
    if cov < MIN_COVERAGE_DEG {
        return None;
    }
    // The opening is the rim cut on one side (the wall's): on the other
    // it is the rim. A conic inside a larger one touching it at both ends
    // of its major axis is another contour, not a narrowed hole.
    let touching: Vec<bool> = (0..TOUCH_SAMPLES)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / TOUCH_SAMPLES as f64;
            let (eu, ev) = (a * t.cos(), b * t.sin());
            dist([
                seed.center[0] + c * eu - s * ev,
                seed.center[1] + s * eu + c * ev,
            ]) <= TOUCH_PX
        })
        .collect();
    let gaps = gap_runs(&touching, MIN_GAP_SAMPLES);
    let touched = touching.iter().filter(|&&t| t).count();
    if gaps > 1 || touched < MIN_TOUCH_SAMPLES {
        return None;
    }
    Some(rim)
}

/// Runs of `false` at least `min_len` long in a cyclic sequence.
fn gap_runs(touching: &[bool], min_len: usize) -> usize {
    let n = touching.len();
    let Some(start) = touching.iter().position(|&t| t) else {
        return usize::from(n >= min_len);
    };
    let (mut runs, mut len) = (0, 0);
    for k in 1..=n {
        if touching[(start + k) % n] {
            runs += usize::from(len >= min_len);
            len = 0;
        } else {
            len += 1;
        }
    }
    runs
}

/// Largest gap between points still counted as covered, degrees.
fn max_gap(e: &Ellipse) -> f64 {
    (4.0 / e.semi_axes[1]).to_degrees().clamp(12.0, 45.0)
}

/// Fits the rim's points `pts`, refitted on the inliers among `all` (the
/// rim may show behind an edge farther out); `None` unless tight and well
/// covered, or when the direct fit is not `plausible`.
fn fit_rim(
    pts: &[[f64; 2]],
    all: &[[f64; 2]],
    plausible: impl Fn(&Ellipse) -> bool,
) -> Option<Ellipse> {
    if pts.len() < 12 {
        return None;
    }
    let mut fit = fit_ellipse(pts)?;
    let mut inliers: Vec<[f64; 2]> = Vec::with_capacity(pts.len());
    for _ in 0..2 {
        let dist = sampson_fn(&fit.conic)?;
        inliers.clear();
        inliers.extend(all.iter().copied().filter(|q| dist(*q) <= INLIER_PX));
        if inliers.len() < 12 {
            return None;
        }
        fit = fit_ellipse(&inliers)?;
    }
    // cheap tests first: the refinement only polishes a plausible fit
    if fit.rms_px > 2.0 * MAX_RMS_PX
        || !plausible(&fit.ellipse)
        || coverage_deg(&fit.ellipse, &inliers, max_gap(&fit.ellipse)) < MIN_COVERAGE_DEG
    {
        return None;
    }
    if let Some(r) = refine_ellipse(&fit.ellipse, &inliers, 10) {
        if r.rms_px <= fit.rms_px {
            fit = r;
        }
    }
    let e = fit.ellipse;
    (fit.rms_px <= MAX_RMS_PX
        && e.semi_axes[1] >= MIN_SEMI_AXIS_PX
        && coverage_deg(&e, &inliers, max_gap(&e)) >= MIN_COVERAGE_DEG)
        .then_some(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edges::{EdgeChain, EdgePoint};

    /// Points of the ellipse (centre `c`, semi-axes `ab`, axis angle 0)
    /// between the eccentric anomalies (degrees), about 1 px apart, with
    /// the outward normal scaled by `g` as gradient.
    fn arc(c: [f64; 2], ab: [f64; 2], from: f64, to: f64, g: f32) -> EdgeChain {
        let n = ((to - from).to_radians() * ab[0]).ceil().max(2.0) as usize;
        let points = (0..n)
            .map(|i| {
                let t = (from + (to - from) * i as f64 / n as f64).to_radians();
                let (s, co) = t.sin_cos();
                let (nx, ny) = (co / ab[0], s / ab[1]);
                let nn = nx.hypot(ny);
                EdgePoint {
                    x: (c[0] + ab[0] * co) as f32,
                    y: (c[1] + ab[1] * s) as f32,
                    gx: g * (nx / nn) as f32,
                    gy: g * (ny / nn) as f32,
                }
            })
            .collect();
        EdgeChain {
            points,
            closed: false,
        }
    }

    fn edges(chains: Vec<EdgeChain>) -> Edges {
        Edges {
            width: 200,
            height: 200,
            chains,
            thresholds_used: (2.0, 5.0),
        }
    }

    fn prims(e: Ellipse) -> Primitives {
        Primitives {
            lines: Vec::new(),
            conics: vec![Conic::new(e)],
        }
    }

    /// A hole of radius 7 at (100, 100) whose shadow side (x > 100) shows
    /// the wall: its rim there, and the lit opening's contour inside it,
    /// which with the rim on the lit side was fitted as a smaller,
    /// eccentric ellipse shifted towards the lit side.
    fn narrowed() -> (Edges, Ellipse) {
        let c = [100.0, 100.0];
        let chains = vec![
            // the rim all round (lit side: the opening's contour is the rim)
            arc(c, [7.0, 7.0], 0.0, 360.0, 40.0),
            // the opening's contour on the shadow side, 2 px inside the rim
            arc([98.6, 100.0], [3.4, 5.6], -80.0, 80.0, -30.0),
        ];
        let seed = Ellipse::new([98.8, 100.0], 6.9, 5.6, std::f64::consts::FRAC_PI_2).unwrap();
        (edges(chains), seed)
    }

    #[test]
    fn a_narrowed_hole_is_refitted_to_its_rim() {
        let (edges, seed) = narrowed();
        let mut p = prims(seed);
        assert_eq!(p.refine_holes(&edges), 1);
        let e = p.conics[0].ellipse;
        assert!(
            (e.center[0] - 100.0).hypot(e.center[1] - 100.0) < 0.2,
            "{e:?}"
        );
        assert!(
            (e.semi_axes[0] - 7.0).abs() < 0.2 && (e.semi_axes[1] - 7.0).abs() < 0.2,
            "{e:?}"
        );
        // the conic matrix follows the ellipse
        assert_eq!(p.conics[0].conic, e.to_conic());
        // refined once, it stays
        assert_eq!(p.refine_holes(&edges), 0);
    }

    #[test]
    fn a_hole_fitted_right_is_left_alone() {
        let c = [100.0, 100.0];
        // the rim, and the slat's sides 2.7 radii away
        let mut chains = vec![arc(c, [7.0, 7.0], 0.0, 360.0, 40.0)];
        chains.push(arc(c, [19.0, 19.0], -30.0, 30.0, 40.0));
        let seed = Ellipse::new(c, 7.0, 7.0, 0.0).unwrap();
        let mut p = prims(seed);
        assert_eq!(p.refine_holes(&edges(chains)), 0);
        assert_eq!(p.conics[0].ellipse, seed);
    }

    #[test]
    fn a_contour_touching_only_the_ends_of_the_major_axis_is_no_rim() {
        // A round contour around an elliptic one (a hole seen at 45°) that
        // it touches at both ends of the major axis: two gaps, not one.
        let c = [100.0, 100.0];
        let chains = vec![
            arc(c, [7.0, 7.0], 0.0, 360.0, 40.0),
            arc(c, [7.0, 4.9], 0.0, 360.0, -40.0),
        ];
        let seed = Ellipse::new(c, 7.0, 4.9, 0.0).unwrap();
        let mut p = prims(seed);
        assert_eq!(p.refine_holes(&edges(chains)), 0);
        assert_eq!(p.conics[0].ellipse, seed);
    }

    #[test]
    fn no_rim_without_the_shadow_sides_contour() {
        let (mut e, seed) = narrowed();
        // the rim only where the opening already is (x < 100): nothing beyond it
        e.chains[0] = arc([100.0, 100.0], [7.0, 7.0], 100.0, 260.0, 40.0);
        let mut p = prims(seed);
        assert_eq!(p.refine_holes(&e), 0);
        // a larger conic beyond the searched ratio (a tyre's outer edge
        // around its hole) is not taken for the rim either
        let c = [100.0, 100.0];
        let chains = vec![
            arc(c, [7.0, 7.0], 0.0, 360.0, 40.0),
            arc(c, [10.2, 10.2], 0.0, 360.0, 40.0),
        ];
        let mut p = prims(Ellipse::new(c, 7.0, 7.0, 0.0).unwrap());
        assert_eq!(p.refine_holes(&edges(chains)), 0);
        assert!(gap_runs(&[true, false, false, true, false], 2) == 1);
        assert!(gap_runs(&[false, false, false], 2) == 1);
    }
}
