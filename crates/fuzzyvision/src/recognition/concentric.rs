//! Concentric completion: conics the feature stage missed because their
//! contour is cut into short pieces (texture edges touching it, shadows,
//! occluders), found again around a conic that *was* found.
//!
//! Two coplanar concentric circles (a rim's hole and its outer edge, a
//! tyre's two edges) are, in any view of a small part, two nearly concentric
//! ellipses of the same shape. So around a found conic `C` (centre `c`,
//! shape `S`), the edge points `p` whose gradient is along the normal
//! `S·(p − c)` of the scaled copy of `C` through them are binned by their
//! normalised radius `ρ = √((p − c)ᵀ S (p − c))` (log scale, 2 % bins).
//! A window of three bins whose points spread over at least
//! [`MIN_SECTORS`] of 36 sectors around `c` and hold at least
//! [`MIN_DENSITY`] of the contour's length is a candidate; its points are
//! fitted with an ellipse (direct fit, then twice on the points within
//! [`INLIER_PX`], then geometric refinement), which is kept when it is
//! tight (RMS ≤ [`MAX_RMS_PX`]), covers ≥ 150° of itself, shares the seed's
//! centre and shape, and is not a conic already there. Edge pieces of any
//! length count — the arcs that were too short for the feature stage are
//! exactly what is recovered.

use crate::edges::Edges;
use crate::features::{coverage_deg, fit_ellipse, refine_ellipse, sampson_stats};
use crate::geometry::Ellipse;

use super::configurations::{Conic, Primitives};

/// Width of a radius bin, in `ln ρ`.
const BIN: f64 = 0.02;
/// Smallest ratio of sizes searched (either way): closer conics are the two
/// sides of one thick contour, not two circles.
const MIN_RATIO: f64 = 1.25;
/// Of 36 sectors (10° each) around the centre, at least this many must hold points.
pub(crate) const MIN_SECTORS: usize = 15;
/// Points in the window at least this fraction of the contour length in pixels.
pub(crate) const MIN_DENSITY: f64 = 0.35;
/// Inlier distance of the refits, pixels.
pub(crate) const INLIER_PX: f64 = 0.8;
/// Largest RMS Sampson distance of an accepted conic, pixels.
pub(crate) const MAX_RMS_PX: f64 = 0.3;
/// Gradients within this angle of the expected normal (cos).
const MIN_COS: f64 = 0.9;
/// Largest searched semi-major axis, pixels (a part's outline in the
/// 768 × 576 scene images is at most about 60 px).
const MAX_SEMI_AXIS_PX: f64 = 100.0;
/// Smallest searched semi-minor axis, pixels.
const MIN_SEMI_AXIS_PX: f64 = 3.0;
/// Cell of the edge-point grid, pixels.
const CELL: f64 = 8.0;

/// Edge points (x, y, gx, gy) bucketed by cell (counting sort: one allocation).
struct PointGrid {
    pts: Vec<[f32; 4]>,
    start: Vec<u32>,
    nx: usize,
    ny: usize,
}

impl PointGrid {
    fn new(edges: &Edges) -> PointGrid {
        let nx = (edges.width as f64 / CELL).ceil().max(1.0) as usize;
        let ny = (edges.height as f64 / CELL).ceil().max(1.0) as usize;
        let cell_of = |x: f32, y: f32| -> Option<usize> {
            let (cx, cy) = ((x as f64 / CELL).floor(), (y as f64 / CELL).floor());
            (cx >= 0.0 && cy >= 0.0 && cx < nx as f64 && cy < ny as f64)
                .then(|| cy as usize * nx + cx as usize)
        };
        let valid = |p: &crate::edges::EdgePoint| {
            p.x.is_finite() && p.y.is_finite() && p.gx.is_finite() && p.gy.is_finite()
        };
        let mut start = vec![0u32; nx * ny + 1];
        for p in edges
            .chains
            .iter()
            .flat_map(|c| &c.points)
            .filter(|p| valid(p))
        {
            if let Some(k) = cell_of(p.x, p.y) {
                start[k + 1] += 1;
            }
        }
        for k in 0..nx * ny {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut pts = vec![[0f32; 4]; start[nx * ny] as usize];
        for p in edges
            .chains
            .iter()
            .flat_map(|c| &c.points)
            .filter(|p| valid(p))
        {
            if let Some(k) = cell_of(p.x, p.y) {
                pts[fill[k] as usize] = [p.x, p.y, p.gx, p.gy];
                fill[k] += 1;
            }
        }
        PointGrid { pts, start, nx, ny }
    }

    /// Calls `f` with every point in the box `centre ± r`.
    fn for_box(&self, c: [f64; 2], r: f64, mut f: impl FnMut(&[f32; 4])) {
        let lo = |v: f64| ((v - r) / CELL).floor().max(0.0) as usize;
        let (x0, y0) = (lo(c[0]), lo(c[1]));
        let x1 = (((c[0] + r) / CELL).floor() as isize).min(self.nx as isize - 1);
        let y1 = (((c[1] + r) / CELL).floor() as isize).min(self.ny as isize - 1);
        if x1 < x0 as isize || y1 < y0 as isize {
            return;
        }
        for cy in y0..=y1 as usize {
            let row = cy * self.nx;
            let (a, b) = (self.start[row + x0], self.start[row + x1 as usize + 1]);
            for p in &self.pts[a as usize..b as usize] {
                f(p);
            }
        }
    }
}

impl Primitives {
    /// Adds the concentric conics around each conic that the edge points
    /// show but the features lack (see the [module docs](self)); conics are
    /// appended, existing indices are kept. `max_ratio` bounds the ratio of
    /// sizes searched (either way); ≤ 1.25 does nothing. Returns how many
    /// were added.
    pub fn complete_concentric(&mut self, edges: &Edges, max_ratio: f64) -> usize {
        if !(max_ratio.is_finite() && max_ratio > MIN_RATIO) || self.conics.is_empty() {
            return 0;
        }
        let grid = PointGrid::new(edges);
        let seeds = self.conics.len();
        let mut added = 0;
        for si in 0..seeds {
            let seed = self.conics[si].ellipse;
            if seed.semi_axes[1] < MIN_SEMI_AXIS_PX || seed.semi_axes[0] > MAX_SEMI_AXIS_PX {
                continue;
            }
            for e in around(&grid, &seed, max_ratio) {
                if !self.has_conic_like(&e) {
                    self.conics.push(Conic::new(e));
                    added += 1;
                }
            }
        }
        added
    }

    /// A conic with about this centre and size is already there.
    fn has_conic_like(&self, e: &Ellipse) -> bool {
        self.conics.iter().any(|c| {
            let o = &c.ellipse;
            let tol = 0.1 * e.semi_axes[0] + 2.0;
            (o.center[0] - e.center[0]).hypot(o.center[1] - e.center[1]) <= tol
                && (o.semi_axes[0] - e.semi_axes[0]).abs() <= 0.06 * e.semi_axes[0] + 1.0
                && (o.semi_axes[1] - e.semi_axes[1]).abs() <= 0.06 * e.semi_axes[1] + 1.0
        })
    }
}

/// The concentric conics of the same shape as `seed` in the edge points.
fn around(grid: &PointGrid, seed: &Ellipse, max_ratio: f64) -> Vec<Ellipse> {
    let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
    let (s, c) = seed.angle_rad.sin_cos();
    let reach = (a * max_ratio).min(MAX_SEMI_AXIS_PX);
    let ln_max = (reach / a).ln().min(max_ratio.ln());
    let ln_min = -(max_ratio.ln()).min((b / MIN_SEMI_AXIS_PX).ln().max(0.0));
    let nbins = ((ln_max - ln_min) / BIN).ceil() as usize + 1;
    if nbins < 3 {
        return Vec::new();
    }
    // Per bin: the points (normalised coordinates kept for the sectors) and a sector mask.
    let mut counts = vec![0usize; nbins];
    let mut masks = vec![0u64; nbins];
    let mut members: Vec<(usize, [f64; 2])> = Vec::new();
    let (rho2_min, rho2_max) = ((2.0 * ln_min).exp(), (2.0 * ln_max).exp());
    let (inner2, outer2) = (MIN_RATIO.powi(-2), MIN_RATIO.powi(2));
    grid.for_box(seed.center, reach, |p| {
        let (dx, dy) = (p[0] as f64 - seed.center[0], p[1] as f64 - seed.center[1]);
        let u = (c * dx + s * dy) / a;
        let v = (-s * dx + c * dy) / b;
        let r2 = u * u + v * v;
        if !(r2 >= rho2_min && r2 <= rho2_max) || (r2 > inner2 && r2 < outer2) {
            return;
        }
        // normal of the scaled seed through the point, in image coordinates
        let (nu, nv) = (u / a, v / b);
        let (nx, ny) = (c * nu - s * nv, s * nu + c * nv);
        let (gx, gy) = (p[2] as f64, p[3] as f64);
        let dot = nx * gx + ny * gy;
        if dot * dot < MIN_COS * MIN_COS * (nx * nx + ny * ny) * (gx * gx + gy * gy) {
            return;
        }
        let k = ((0.5 * r2.ln() - ln_min) / BIN) as usize;
        if k >= nbins {
            return;
        }
        let sector = ((v.atan2(u).to_degrees().rem_euclid(360.0) / 10.0) as usize).min(35);
        counts[k] += 1;
        masks[k] |= 1 << sector;
        members.push((k, [p[0] as f64, p[1] as f64]));
    });
    // Windows of three bins, best first; non-maximum suppression over ±3 bins.
    let mut wins: Vec<(usize, usize)> = (1..nbins - 1)
        .filter_map(|k| {
            let n = counts[k - 1] + counts[k] + counts[k + 1];
            let sectors = (masks[k - 1] | masks[k] | masks[k + 1]).count_ones() as usize;
            let rho = ((k as f64 + 0.5) * BIN + ln_min).exp();
            let perimeter = std::f64::consts::TAU * rho * (a * b).sqrt();
            (sectors >= MIN_SECTORS && n as f64 >= MIN_DENSITY * perimeter).then_some((k, n))
        })
        .collect();
    wins.sort_by(|x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
    let mut out: Vec<Ellipse> = Vec::new();
    let mut taken: Vec<usize> = Vec::new();
    for (k, _) in wins {
        if taken.iter().any(|&t| t.abs_diff(k) <= 3) {
            continue;
        }
        taken.push(k);
        let pts: Vec<[f64; 2]> = members
            .iter()
            .filter(|(m, _)| m.abs_diff(k) <= 1)
            .map(|(_, q)| *q)
            .collect();
        if let Some(e) = fit_concentric(&pts, seed) {
            if !out.iter().any(|o| same(o, &e)) {
                out.push(e);
            }
        }
    }
    out
}

fn same(o: &Ellipse, e: &Ellipse) -> bool {
    (o.center[0] - e.center[0]).hypot(o.center[1] - e.center[1]) <= 0.1 * e.semi_axes[0] + 2.0
        && (o.semi_axes[0] - e.semi_axes[0]).abs() <= 0.06 * e.semi_axes[0] + 1.0
}

/// Fits the window's points; `None` unless a tight, well-covered conic
/// concentric with `seed` and of its shape.
fn fit_concentric(pts: &[[f64; 2]], seed: &Ellipse) -> Option<Ellipse> {
    if pts.len() < 12 {
        return None;
    }
    let mut fit = fit_ellipse(pts)?;
    let mut inliers: Vec<[f64; 2]> = pts.to_vec();
    for _ in 0..2 {
        let next: Vec<[f64; 2]> = pts
            .iter()
            .copied()
            .filter(|q| sampson_stats(&fit.conic, &[*q]).is_some_and(|(_, d)| d <= INLIER_PX))
            .collect();
        if next.len() < 12 {
            return None;
        }
        fit = fit_ellipse(&next)?;
        inliers = next;
    }
    if let Some(r) = refine_ellipse(&fit.ellipse, &inliers, 10) {
        if r.rms_px <= fit.rms_px {
            fit = r;
        }
    }
    let e = fit.ellipse;
    let max_gap = (4.0 / e.semi_axes[1]).to_degrees().clamp(12.0, 45.0);
    let cov = coverage_deg(&e, &inliers, max_gap);
    let concentric = (e.center[0] - seed.center[0]).hypot(e.center[1] - seed.center[1])
        <= 0.1 * e.semi_axes[0] + 2.0;
    let shape = (e.semi_axes[1] / e.semi_axes[0] - seed.semi_axes[1] / seed.semi_axes[0]).abs();
    let ratio = (e.semi_axes[0] / seed.semi_axes[0]).max(seed.semi_axes[0] / e.semi_axes[0]);
    (fit.rms_px <= MAX_RMS_PX
        && cov >= 150.0
        && concentric
        && shape <= 0.12
        && ratio >= MIN_RATIO
        && e.semi_axes[1] >= MIN_SEMI_AXIS_PX)
        .then_some(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edges::{EdgeChain, EdgePoint};

    /// Points of the circle (centre `c`, radius `r`) between the angles
    /// (degrees), about 1 px apart, with the outward gradient scaled by `g`.
    fn arc(c: [f64; 2], r: f64, from: f64, to: f64, g: f32) -> EdgeChain {
        let n = ((to - from).to_radians() * r).ceil().max(2.0) as usize;
        let points = (0..n)
            .map(|i| {
                let t = (from + (to - from) * i as f64 / n as f64).to_radians();
                let (s, co) = t.sin_cos();
                EdgePoint {
                    x: (c[0] + r * co) as f32,
                    y: (c[1] + r * s) as f32,
                    gx: g * co as f32,
                    gy: g * s as f32,
                }
            })
            .collect();
        EdgeChain {
            points,
            closed: false,
        }
    }

    fn segment(p0: [f64; 2], p1: [f64; 2]) -> EdgeChain {
        let n = (p1[0] - p0[0]).hypot(p1[1] - p0[1]).ceil() as usize;
        let (nx, ny) = (-(p1[1] - p0[1]) as f32, (p1[0] - p0[0]) as f32);
        let points = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                EdgePoint {
                    x: (p0[0] + t * (p1[0] - p0[0])) as f32,
                    y: (p0[1] + t * (p1[1] - p0[1])) as f32,
                    gx: nx,
                    gy: ny,
                }
            })
            .collect();
        EdgeChain {
            points,
            closed: false,
        }
    }

    fn circle(c: [f64; 2], r: f64) -> Conic {
        Conic::new(Ellipse::new(c, r, r, 0.0).unwrap())
    }

    /// A rim: hole (radius 7) found, outer edge (radius 40) cut into 14
    /// pieces of 18° (too short for the feature stage's 50° arcs) with
    /// texture edges crossing it.
    fn rim_edges(c: [f64; 2]) -> Edges {
        let mut chains = vec![arc(c, 7.0, 0.0, 360.0, -50.0)];
        for k in 0..14 {
            let a0 = k as f64 * 360.0 / 14.0;
            chains.push(arc(c, 40.0, a0, a0 + 18.0, 50.0));
        }
        chains.push(segment(
            [c[0] - 60.0, c[1] - 45.0],
            [c[0] + 60.0, c[1] - 20.0],
        ));
        chains.push(segment(
            [c[0] + 20.0, c[1] + 70.0],
            [c[0] + 50.0, c[1] - 70.0],
        ));
        Edges {
            width: 320,
            height: 240,
            chains,
            thresholds_used: (2.0, 5.0),
        }
    }

    #[test]
    fn the_fragmented_outer_edge_of_a_rim_is_recovered_around_its_hole() {
        let c = [150.0, 120.0];
        let mut prims = Primitives {
            lines: Vec::new(),
            conics: vec![circle(c, 7.0)],
        };
        assert_eq!(prims.complete_concentric(&rim_edges(c), 6.5), 1);
        let e = prims.conics[1].ellipse;
        assert!(
            (e.center[0] - c[0]).hypot(e.center[1] - c[1]) < 0.3,
            "{e:?}"
        );
        assert!((e.semi_axes[0] - 40.0).abs() < 0.3 && (e.semi_axes[1] - 40.0).abs() < 0.3);
        // The hole is not found again around the new conic, nor the outer one twice.
        assert_eq!(prims.complete_concentric(&rim_edges(c), 6.5), 0);
    }

    #[test]
    fn nothing_is_added_without_a_concentric_contour() {
        let c = [150.0, 120.0];
        let mut edges = rim_edges(c);
        // The outer circle's pieces moved off-centre by 15 px: not concentric.
        for ch in edges.chains.iter_mut().skip(1).take(14) {
            for p in &mut ch.points {
                p.x += 15.0;
            }
        }
        let mut prims = Primitives {
            lines: Vec::new(),
            conics: vec![circle(c, 7.0)],
        };
        assert_eq!(prims.complete_concentric(&edges, 6.5), 0);
        // Too little of the contour (4 pieces of 18°, 72° in all).
        let mut edges = rim_edges(c);
        edges.chains.truncate(5);
        assert_eq!(prims.complete_concentric(&edges, 6.5), 0);
        // Beyond the ratio searched, or switched off.
        assert_eq!(prims.complete_concentric(&rim_edges(c), 5.0), 0);
        assert_eq!(prims.complete_concentric(&rim_edges(c), 1.0), 0);
        assert_eq!(prims.conics.len(), 1);
    }

    #[test]
    fn a_conic_already_found_is_not_added_again() {
        let c = [150.0, 120.0];
        let mut prims = Primitives {
            lines: Vec::new(),
            conics: vec![circle(c, 7.0), circle([c[0] + 0.4, c[1]], 40.2)],
        };
        assert_eq!(prims.complete_concentric(&rim_edges(c), 6.5), 0);
        assert_eq!(prims.conics.len(), 2);
    }
}
