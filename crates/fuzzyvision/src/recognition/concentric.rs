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
use crate::features::sampson_fn;
use crate::features::{coverage_deg, fit_ellipse, refine_ellipse};
use crate::geometry::Ellipse;

use super::configurations::{Conic, Primitives};

/// Width of a radius bin, in `ln ρ`.
const BIN: f64 = 0.02;
/// Smallest ratio of sizes searched (either way): closer conics are the two
/// sides of one thick contour, not two circles.
pub(super) const MIN_RATIO: f64 = 1.25;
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
/// Half-width of a radius window: this fraction of the radius plus [`WINDOW_PX`].
const WINDOW_REL: f64 = 0.03;
/// See [`WINDOW_REL`], pixels.
const WINDOW_PX: f64 = 0.8;
/// At most this many of the added conics are searched around in turn.
const MAX_SECOND_GENERATION: usize = 64;
/// Cell of the edge-point grid, pixels (a power of two: `PointGrid::new`
/// divides by it in single precision).
const CELL: f64 = 8.0;

/// Edge points (x, y, gx, gy) bucketed by cell (counting sort: one allocation).
pub(super) struct PointGrid {
    pts: Vec<[f32; 4]>,
    start: Vec<u32>,
    nx: usize,
    ny: usize,
}

impl PointGrid {
    pub(super) fn new(edges: &Edges) -> PointGrid {
        let nx = (edges.width as f64 / CELL).ceil().max(1.0) as usize;
        let ny = (edges.height as f64 / CELL).ceil().max(1.0) as usize;
        // the cell of a point: for 0 ≤ x < nx · CELL truncation is the
        // floor and lands in the grid (a division by a power of two is
        // exact in single precision too), so the range is tested on the
        // coordinates and the conversion needs no saturation (each costs
        // several instructions on x86-64)
        let inv_cell = (1.0 / CELL) as f32;
        let (x_end, y_end) = ((nx as f64 * CELL) as f32, (ny as f64 * CELL) as f32);
        let cell_of = |x: f32, y: f32| -> Option<u32> {
            if !(x >= 0.0 && x < x_end && y >= 0.0 && y < y_end) {
                return None;
            }
            // SAFETY: 0 ≤ x / CELL < nx and 0 ≤ y / CELL < ny, finite and
            // within u32 (the sides are u32)
            let (cx, cy) = unsafe {
                (
                    (x * inv_cell).to_int_unchecked::<u32>() as usize,
                    (y * inv_cell).to_int_unchecked::<u32>() as usize,
                )
            };
            Some((cy * nx + cx) as u32)
        };
        // two passes over the chains (count per cell, then place), in chain
        // order within each cell, with no intermediate list (plain loops: an
        // iterator chain here compiled to half again the instructions in
        // some builds, as inlining went)
        let mut start = vec![0u32; nx * ny + 1];
        for c in &edges.chains {
            for p in &c.points {
                if p.gx.is_finite() && p.gy.is_finite() {
                    if let Some(k) = cell_of(p.x, p.y) {
                        start[k as usize + 1] += 1;
                    }
                }
            }
        }
        for k in 0..nx * ny {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut pts = vec![[0f32; 4]; start[nx * ny] as usize];
        for c in &edges.chains {
            for p in &c.points {
                if p.gx.is_finite() && p.gy.is_finite() {
                    if let Some(k) = cell_of(p.x, p.y) {
                        let f = &mut fill[k as usize];
                        pts[*f as usize] = [p.x, p.y, p.gx, p.gy];
                        *f += 1;
                    }
                }
            }
        }
        PointGrid { pts, start, nx, ny }
    }

    /// Calls `f` with every point in the cells that meet the disk of radius
    /// `r` around `c` (a superset of the points within `r`, in the order of
    /// [`PointGrid::for_box`] less the cells that cannot hold one).
    pub(super) fn for_disk(&self, c: [f64; 2], r: f64, mut f: impl FnMut(&[f32; 4])) {
        self.for_disk_runs(c, r, |run| run.iter().for_each(&mut f));
    }

    /// [`PointGrid::for_disk`], a row of cells (a contiguous run of points) at a time.
    pub(super) fn for_disk_runs(&self, c: [f64; 2], r: f64, mut f: impl FnMut(&[[f32; 4]])) {
        let lo = |v: f64| ((v - r) / CELL).floor().max(0.0) as usize;
        let y0 = lo(c[1]);
        let y1 = (((c[1] + r) / CELL).floor() as isize).min(self.ny as isize - 1);
        if y1 < y0 as isize {
            return;
        }
        for cy in y0..=y1 as usize {
            let (ya, yb) = (cy as f64 * CELL, (cy + 1) as f64 * CELL);
            let dy = if c[1] < ya {
                ya - c[1]
            } else if c[1] > yb {
                c[1] - yb
            } else {
                0.0
            };
            let w2 = r * r - dy * dy;
            if w2.is_nan() || w2 < 0.0 {
                continue;
            }
            // the half chord, a pixel wider for rounding
            let w = w2.sqrt() + 1.0;
            let x0 = ((c[0] - w) / CELL).floor().max(0.0) as usize;
            let x1 = (((c[0] + w) / CELL).floor() as isize).min(self.nx as isize - 1);
            if x1 < x0 as isize {
                continue;
            }
            let row = cy * self.nx;
            let (a, b) = (self.start[row + x0], self.start[row + x1 as usize + 1]);
            f(&self.pts[a as usize..b as usize]);
        }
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
    /// show but the features lack (see the `concentric` module docs); conics are
    /// appended, existing indices are kept. `max_ratio` bounds the ratio of
    /// sizes searched (either way); ≤ 1.25 does nothing. Returns how many
    /// were added.
    pub fn complete_concentric(&mut self, edges: &Edges, max_ratio: f64) -> usize {
        if !(max_ratio.is_finite() && max_ratio > MIN_RATIO) || self.conics.is_empty() {
            return 0;
        }
        self.complete_concentric_in(&PointGrid::new(edges), max_ratio)
    }

    /// [`Primitives::complete_concentric`] on edge points already bucketed.
    pub(super) fn complete_concentric_in(&mut self, grid: &PointGrid, max_ratio: f64) -> usize {
        if !(max_ratio.is_finite() && max_ratio > MIN_RATIO) || self.conics.is_empty() {
            return 0;
        }
        // The original conics, then once the ones they gave (a hole narrowed
        // by its wall gives the outer edge, which gives the hole's top edge).
        let first = self.conics.len();
        let mut added = 0;
        let mut end = first;
        let mut si = 0;
        while si < end {
            let seed = self.conics[si].ellipse;
            si += 1;
            if seed.semi_axes[1] >= MIN_SEMI_AXIS_PX
                && seed.semi_axes[0] <= MAX_SEMI_AXIS_PX
                && self_sectors(grid, &seed) >= MIN_SECTORS
            {
                for e in around(grid, &seed, max_ratio) {
                    if !self.has_conic_like(&e) {
                        self.conics.push(Conic::new(e));
                        added += 1;
                    }
                }
            }
            if si == first {
                end = self.conics.len().min(first + MAX_SECOND_GENERATION);
            }
        }
        added
    }

    /// A conic with about this centre and size is already there.
    fn has_conic_like(&self, e: &Ellipse) -> bool {
        self.conics.iter().any(|c| same(&c.ellipse, e))
    }
}

/// The 10° sector (0–35) of the direction `(u, v)`.
fn sector(u: f64, v: f64) -> u32 {
    ((angle(u, v).to_degrees() / 10.0) as u32).min(35)
}

/// The angle of the direction `(u, v)` in [0, 2π] (0 for the zero vector);
/// a polynomial atan2 (error about 1e-5 rad), as this runs for every edge
/// point searched.
pub(super) fn angle(u: f64, v: f64) -> f64 {
    let (ax, ay) = (u.abs(), v.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi <= 0.0 {
        return 0.0;
    }
    let t = lo / hi;
    let t2 = t * t;
    let mut r = ((-0.046_496_474_9 * t2 + 0.159_314_22) * t2 - 0.327_622_764) * t2 * t + t;
    if ay > ax {
        r = std::f64::consts::FRAC_PI_2 - r;
    }
    if u < 0.0 {
        r = std::f64::consts::PI - r;
    }
    if v < 0.0 {
        r = std::f64::consts::TAU - r;
    }
    r
}

/// Of 36 sectors around `seed`, how many hold an edge point on it (within
/// the radius window, gradient along its normal): a seed that is only a
/// short arc has a shape too uncertain to search with.
fn self_sectors(grid: &PointGrid, seed: &Ellipse) -> usize {
    let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
    let (s, c) = seed.angle_rad.sin_cos();
    let size = (a * b).sqrt();
    let tol = (WINDOW_REL * size + WINDOW_PX) / size;
    let (lo2, hi2) = ((1.0 - tol).max(0.0).powi(2), (1.0 + tol).powi(2));
    let mut mask = 0u64;
    grid.for_box(seed.center, a * (1.0 + tol) + 1.0, |p| {
        let (dx, dy) = (p[0] as f64 - seed.center[0], p[1] as f64 - seed.center[1]);
        let u = (c * dx + s * dy) / a;
        let v = (-s * dx + c * dy) / b;
        let r2 = u * u + v * v;
        if !(r2 >= lo2 && r2 <= hi2) {
            return;
        }
        let (nu, nv) = (u / a, v / b);
        let (nx, ny) = (c * nu - s * nv, s * nu + c * nv);
        let (gx, gy) = (p[2] as f64, p[3] as f64);
        let dot = nx * gx + ny * gy;
        if dot * dot >= MIN_COS * MIN_COS * (nx * nx + ny * ny) * (gx * gx + gy * gy) {
            mask |= 1 << sector(u, v);
        }
    });
    mask.count_ones() as usize
}

/// The concentric conics of the same shape as `seed` in the edge points.
fn around(grid: &PointGrid, seed: &Ellipse, max_ratio: f64) -> Vec<Ellipse> {
    let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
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
    let ranges = ((rho2_min, rho2_max), (inner2, outer2));
    let sin_cos = seed.angle_rad.sin_cos();
    let pre = Pretest::new(seed, ranges.0, ranges.1);
    let mut keep = Vec::new();
    // a point farther than `reach` from the centre has a normalised radius
    // above ρ_max (as b ≤ a): the disk holds every point kept
    grid.for_disk_runs(seed.center, reach + 1.0, |run| {
        pre.mark(run, &mut keep);
        for (p, _) in run.iter().zip(&keep).filter(|(_, &k)| k) {
            let Some((r2, u, v)) = concentric_point(seed, sin_cos, ranges, p) else {
                continue;
            };
            let k = ((0.5 * r2.ln() - ln_min) / BIN) as usize;
            if k >= nbins {
                continue;
            }
            counts[k] += 1;
            masks[k] |= 1 << sector(u, v);
            members.push((k, [p[0] as f64, p[1] as f64]));
        }
    });
    // Windows of ±(3 % + 0.8 px) of the radius (edge noise, and the seed's
    // shape measured a little off), best first; non-maximum suppression
    // over the window.
    let size = (a * b).sqrt();
    let half = |k: usize| -> usize {
        let r = ((k as f64 + 0.5) * BIN + ln_min).exp() * size;
        (((WINDOW_REL * r + WINDOW_PX) / r).ln_1p() / BIN)
            .round()
            .max(1.0) as usize
    };
    let mut prefix = vec![0usize; nbins + 1];
    for k in 0..nbins {
        prefix[k + 1] = prefix[k] + counts[k];
    }
    // the window is widest at the smallest radius; a window with fewer
    // points than MIN_SECTORS cannot cover MIN_SECTORS sectors
    let widest = half(0);
    let mut wins: Vec<(usize, usize, usize)> = (0..nbins)
        .filter_map(|k| {
            let (lo, hi) = (k.saturating_sub(widest), (k + widest).min(nbins - 1));
            if prefix[hi + 1] - prefix[lo] < MIN_SECTORS {
                return None;
            }
            let h = half(k);
            let (lo, hi) = (k.saturating_sub(h), (k + h).min(nbins - 1));
            let n = prefix[hi + 1] - prefix[lo];
            let sectors = masks[lo..=hi].iter().fold(0u64, |m, x| m | x).count_ones() as usize;
            let rho = ((k as f64 + 0.5) * BIN + ln_min).exp();
            let perimeter = std::f64::consts::TAU * rho * size;
            (sectors >= MIN_SECTORS && n as f64 >= MIN_DENSITY * perimeter).then_some((k, n, h))
        })
        .collect();
    wins.sort_by(|x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
    let mut out: Vec<Ellipse> = Vec::new();
    let mut taken: Vec<(usize, usize)> = Vec::new();
    for (k, _, h) in wins {
        if taken.iter().any(|&(t, th)| t.abs_diff(k) <= h.max(th)) {
            continue;
        }
        taken.push((k, h));
        let pts: Vec<[f64; 2]> = members
            .iter()
            .filter(|(m, _)| m.abs_diff(k) <= h)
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

/// The tests [`around`] puts an edge point `p` (x, y, gx, gy) to: its
/// normalised radius squared `r²` in the kept range `[lo, hi]` outside the
/// gap `(gap_lo, gap_hi)` (the seed's own contour), its gradient along the
/// normal of the scaled seed through it (`(s, c)`: the sine and cosine of
/// the seed's angle). Returns `(r², u, v)`, `(u, v)` the
/// normalised coordinates, when it passes.
fn concentric_point(
    seed: &Ellipse,
    (s, c): (f64, f64),
    ((lo, hi), (gap_lo, gap_hi)): ((f64, f64), (f64, f64)),
    p: &[f32; 4],
) -> Option<(f64, f64, f64)> {
    let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
    let (dx, dy) = (p[0] as f64 - seed.center[0], p[1] as f64 - seed.center[1]);
    let u = (c * dx + s * dy) / a;
    let v = (-s * dx + c * dy) / b;
    let r2 = u * u + v * v;
    if !(r2 >= lo && r2 <= hi) || (r2 > gap_lo && r2 < gap_hi) {
        return None;
    }
    // normal of the scaled seed through the point, in image coordinates
    let (nu, nv) = (u / a, v / b);
    let (nx, ny) = (c * nu - s * nv, s * nu + c * nv);
    let (gx, gy) = (p[2] as f64, p[3] as f64);
    let dot = nx * gx + ny * gy;
    (dot * dot >= MIN_COS * MIN_COS * (nx * nx + ny * ny) * (gx * gx + gy * gy))
        .then_some((r2, u, v))
}

/// A conservative single-precision version of [`concentric_point`]: it
/// passes every point the exact (double-precision) tests pass, and few
/// others, and runs branch-free over a run of points so the compiler
/// vectorises it. Measured: without it, mispredicted branches on cluttered
/// backgrounds made `around` ~6 % of recognition time (~3 % with it).
struct Pretest {
    centre: [f32; 2],
    /// u = ux·dx + uy·dy, v = vx·dx + vy·dy (normalised coordinates).
    ux: f32,
    uy: f32,
    vx: f32,
    vy: f32,
    /// 1/a, 1/b: the normal's coordinates are (u/a, v/b) rotated back.
    inv_a: f32,
    inv_b: f32,
    cos: f32,
    sin: f32,
    /// Kept ranges of r² = u² + v², widened: [lo, hi] less (gap_lo, gap_hi).
    lo: f32,
    hi: f32,
    gap_lo: f32,
    gap_hi: f32,
    /// MIN_COS², lowered.
    cos2: f32,
}

impl Pretest {
    /// Relative slack on each bound: f32 rounding of the centre (≤ 1e-4 px
    /// against axes ≥ 3 px) and of the products is orders of magnitude less.
    const SLACK: f64 = 1e-3;

    fn new(seed: &Ellipse, (lo, hi): (f64, f64), (gap_lo, gap_hi): (f64, f64)) -> Pretest {
        let (a, b) = (seed.semi_axes[0], seed.semi_axes[1]);
        let (s, c) = seed.angle_rad.sin_cos();
        let widen = |x: f64, up: bool| {
            let d = Self::SLACK * (x.abs() + 1e-2);
            (if up { x + d } else { x - d }) as f32
        };
        Pretest {
            centre: [seed.center[0] as f32, seed.center[1] as f32],
            ux: (c / a) as f32,
            uy: (s / a) as f32,
            vx: (-s / b) as f32,
            vy: (c / b) as f32,
            inv_a: (1.0 / a) as f32,
            inv_b: (1.0 / b) as f32,
            cos: c as f32,
            sin: s as f32,
            lo: widen(lo, false),
            hi: widen(hi, true),
            gap_lo: widen(gap_lo, true),
            gap_hi: widen(gap_hi, false),
            cos2: (MIN_COS * MIN_COS * (1.0 - Self::SLACK)) as f32,
        }
    }

    /// `keep[i]`: point `run[i]` may pass the exact tests.
    fn mark(&self, run: &[[f32; 4]], keep: &mut Vec<bool>) {
        keep.clear();
        keep.resize(run.len(), false);
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.mark_avx2(run, keep) };
            }
        }
        self.mark_impl(run, keep)
    }

    /// [`Pretest::mark_impl`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn mark_avx2(&self, run: &[[f32; 4]], keep: &mut [bool]) {
        self.mark_impl(run, keep)
    }

    #[inline(always)]
    fn mark_impl(&self, run: &[[f32; 4]], keep: &mut [bool]) {
        for (p, k) in run.iter().zip(keep.iter_mut()) {
            let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
            let u = self.ux * dx + self.uy * dy;
            let v = self.vx * dx + self.vy * dy;
            let r2 = u * u + v * v;
            let (nu, nv) = (u * self.inv_a, v * self.inv_b);
            let nx = self.cos * nu - self.sin * nv;
            let ny = self.sin * nu + self.cos * nv;
            let dot = nx * p[2] + ny * p[3];
            let n2g2 = (nx * nx + ny * ny) * (p[2] * p[2] + p[3] * p[3]);
            let in_range =
                (r2 >= self.lo) & (r2 <= self.hi) & !((r2 > self.gap_lo) & (r2 < self.gap_hi));
            *k = in_range & (dot * dot >= self.cos2 * n2g2);
        }
    }
}

/// About the same conic: centres within 10 % + 2 px, both axes within 3 % + 0.4 px
/// (a hole's opening narrowed by its wall is *not* the same as its top edge).
pub(super) fn same(o: &Ellipse, e: &Ellipse) -> bool {
    let near = |x: f64, y: f64| (x - y).abs() <= 0.03 * y + 0.4;
    (o.center[0] - e.center[0]).hypot(o.center[1] - e.center[1]) <= 0.1 * e.semi_axes[0] + 2.0
        && near(o.semi_axes[0], e.semi_axes[0])
        && near(o.semi_axes[1], e.semi_axes[1])
}

/// Fits the window's points; `None` unless a tight, well-covered conic
/// concentric with `seed` and of its shape.
fn fit_concentric(pts: &[[f64; 2]], seed: &Ellipse) -> Option<Ellipse> {
    if pts.len() < 12 {
        return None;
    }
    // concentric with the seed, of its shape, of another size
    let plausible = |e: &Ellipse| {
        let ratio = (e.semi_axes[0] / seed.semi_axes[0]).max(seed.semi_axes[0] / e.semi_axes[0]);
        (e.center[0] - seed.center[0]).hypot(e.center[1] - seed.center[1])
            <= 0.1 * e.semi_axes[0] + 2.0
            && (e.semi_axes[1] / e.semi_axes[0] - seed.semi_axes[1] / seed.semi_axes[0]).abs()
                <= 0.12
            && ratio >= MIN_RATIO
            && e.semi_axes[1] >= MIN_SEMI_AXIS_PX
    };
    let mut fit = fit_ellipse(pts)?;
    let mut inliers: Vec<[f64; 2]> = Vec::with_capacity(pts.len());
    for _ in 0..2 {
        let dist = sampson_fn(&fit.conic)?;
        inliers.clear();
        inliers.extend(pts.iter().copied().filter(|q| dist(*q) <= INLIER_PX));
        if inliers.len() < 12 {
            return None;
        }
        fit = fit_ellipse(&inliers)?;
    }
    // cheap tests first: the refinement only polishes a conic that passes them
    let max_gap = |e: &Ellipse| (4.0 / e.semi_axes[1]).to_degrees().clamp(12.0, 45.0);
    if !plausible(&fit.ellipse)
        || fit.rms_px > 2.0 * MAX_RMS_PX
        || coverage_deg(&fit.ellipse, &inliers, max_gap(&fit.ellipse)) < 150.0
    {
        return None;
    }
    if let Some(r) = refine_ellipse(&fit.ellipse, &inliers, 10) {
        if r.rms_px <= fit.rms_px {
            fit = r;
        }
    }
    let e = fit.ellipse;
    (fit.rms_px <= MAX_RMS_PX && plausible(&e) && coverage_deg(&e, &inliers, max_gap(&e)) >= 150.0)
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
    fn sectors_and_sampson_distances_agree_with_the_exact_ones() {
        for k in 0..3600 {
            let t = (k as f64 * 0.1 + 0.05).to_radians();
            let (v, u) = (2.5 * t.sin(), 2.5 * t.cos());
            let exact = ((v.atan2(u).to_degrees().rem_euclid(360.0) / 10.0) as u32).min(35);
            assert_eq!(sector(u, v), exact, "at {:.2}°", t.to_degrees());
        }
        let e = Ellipse::new([10.0, -4.0], 7.0, 3.0, 0.4).unwrap();
        let d = sampson_fn(&e.to_conic()).unwrap();
        for q in [[0.0, 0.0], [17.5, -4.0], [12.0, 1.0]] {
            let (_, exact) = crate::features::sampson_stats(&e.to_conic(), &[q]).unwrap();
            assert!((d(q) - exact).abs() < 1e-9);
        }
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

    #[test]
    fn the_pretest_passes_every_point_the_exact_test_passes() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut exact, mut pre) = (0usize, 0usize);
        for _ in 0..200 {
            let a = rng.random_range(3.0..60.0);
            let seed = Ellipse::new(
                [rng.random_range(0.0..768.0), rng.random_range(0.0..576.0)],
                a,
                a * rng.random_range(0.2..1.0f64).max(3.0 / a),
                rng.random_range(-1.6..1.6),
            )
            .unwrap();
            let ratio: f64 = rng.random_range(1.3..7.0);
            let ranges = (
                (ratio.powi(-2), ratio.powi(2)),
                (MIN_RATIO.powi(-2), MIN_RATIO.powi(2)),
            );
            let test = Pretest::new(&seed, ranges.0, ranges.1);
            let run: Vec<[f32; 4]> = (0..500)
                .map(|_| {
                    let (t, r) = (
                        rng.random_range(0.0..std::f64::consts::TAU),
                        rng.random_range(0.0..ratio * a * 1.1),
                    );
                    // gradients mostly near the radial direction, some along the borders of the cone
                    let g = t + rng.random_range(-0.6..0.6);
                    let m = rng.random_range(1.0..2000.0);
                    [
                        (seed.center[0] + r * t.cos()) as f32,
                        (seed.center[1] + r * t.sin()) as f32,
                        (m * g.cos()) as f32,
                        (m * g.sin()) as f32,
                    ]
                })
                .collect();
            let mut keep = Vec::new();
            test.mark(&run, &mut keep);
            for (p, &k) in run.iter().zip(&keep) {
                let passes = concentric_point(&seed, seed.angle_rad.sin_cos(), ranges, p).is_some();
                assert!(k || !passes, "{p:?} around {seed:?}");
                exact += passes as usize;
                pre += k as usize;
            }
        }
        // and it lets few others through
        assert!(exact > 10_000 && pre < exact + exact / 50, "{exact} {pre}");
    }
}
