//! Image evidence for verification: the edge orientation map, the feature
//! grid, and the edge support of projected model samples.

use std::collections::HashMap;

use image::RgbImage;
use nalgebra::Matrix3;

use super::prepare::{Prepared, Sample};
use crate::edges::Edges;
use crate::features::Features;
use crate::geometry::{floor_i32, Homography};
use crate::recognition::configurations::{dist, group, group_two_lines, Measured, Primitives};

/// Orientation bins over 180° in the edge orientation map.
pub(super) const BINS: i32 = 16;

/// Per-pixel edge presence and gradient orientation (one of 16 bins mod 180°).
#[derive(Debug, Clone)]
pub struct OrientationMap {
    pub(super) width: usize,
    pub(super) height: usize,
    bins: Vec<u8>,
    /// Per pixel, bit `k` set when an edge pixel of bin `k + 1` lies within
    /// its 3 × 3 neighbourhood: the support and crossing tests, asked
    /// hundreds of thousands of times per image, become one load and a mask
    /// instead of nine (measured: scene2 verification about 8 % faster).
    near: Vec<u16>,
    /// [`interior_limits`] of the image.
    limits: [f64; 2],
}

/// The bits of [`OrientationMap::near`] for the bins `bin + lo ..= bin + hi`
/// (mod `BINS`), `lo ≤ hi < lo + BINS`: a rotation, not a loop, since these
/// masks are taken once per support test.
#[inline]
fn bin_mask(bin: u8, lo: u32, hi: u32) -> u16 {
    let run = (((1u32 << (hi - lo + 1)) - 1) as u16).rotate_left(lo);
    run.rotate_left(u32::from(bin.max(1)) - 1)
}

/// Bins within one of `bin`: the orientations that support a contour whose
/// normal is `bin`.
#[inline]
fn compatible_mask(bin: u8) -> u16 {
    bin_mask(bin, BINS as u32 - 1, BINS as u32 + 1)
}

/// `atan2(y, x)` to within 2e-5 rad (a degree-9 odd minimax polynomial on
/// [0, 1] and the octant symmetries): orientation bins are 11.25° wide.
pub(super) fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (mn, mx) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if mx == 0.0 {
        return 0.0;
    }
    let t = mn / mx;
    let t2 = t * t;
    let mut r = t
        * (0.999_866_0
            + t2 * (-0.330_299_5 + t2 * (0.180_141_0 + t2 * (-0.085_133_0 + t2 * 0.020_835_1))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

pub(super) fn orientation_bin(angle_rad: f64) -> u8 {
    use std::f64::consts::PI;
    // `rem_euclid(PI)` is an fmod call; the angles here (atan2 ± π/2) lie in
    // [−π, 2π), where it is x, x − π (exact, Sterbenz) or x + π (rounded as
    // `rem_euclid` rounds it): the same value without the call
    let a = if (0.0..PI).contains(&angle_rad) {
        angle_rad
    } else if (PI..2.0 * PI).contains(&angle_rad) {
        angle_rad - PI
    } else if angle_rad < 0.0 && angle_rad > -PI {
        angle_rad + PI
    } else {
        angle_rad.rem_euclid(PI)
    };
    // a ≥ 0 or NaN: truncation is the floor (and NaN → 0, as before)
    let b = (a / PI * BINS as f64) as i32;
    (b.clamp(0, BINS - 1) + 1) as u8
}

/// `x.round() as i64` (half away from zero, saturating, NaN → 0) without
/// the libm call `f64::round` is on baseline x86-64: `x − trunc(x)` is exact
/// (the reference the pixel lookups are tested against).
#[cfg(test)]
pub(super) fn round_i64(x: f64) -> i64 {
    let t = x as i64;
    let f = x - t as f64;
    if f >= 0.5 {
        t.saturating_add(1)
    } else if f <= -0.5 {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// `[width − 1.5, height − 1.5]`: an interior pixel's coordinates lie
/// below these (an unsigned-to-float conversion is several instructions
/// on x86-64, so the orientation map keeps them).
fn interior_limits(width: usize, height: usize) -> [f64; 2] {
    [width as f64 - 1.5, height as f64 - 1.5]
}

/// The index of the pixel nearest `(x, y)` (`x.round()`, `y.round()`: half
/// away from zero) in an image `width` wide with [`interior_limits`]
/// `limits` (of its u32 sides: the conversion below relies on it) when it
/// is an interior pixel (not on the border); None otherwise, and for NaN.
///
/// The same pixel as rounding each coordinate gives, decided on the
/// coordinates themselves: `round(x) ∈ [1, width − 2]` exactly when
/// `x ∈ [0.5, width − 1.5)`, and there `x + 0.5` is computed exactly (for
/// `0.5 ≤ x < 2⁵¹` its ulp divides 0.5, and a carry into the next binade
/// never crosses an integer), so truncating it is the rounding. Measured:
/// the saturating float-to-integer conversions of rounding first here were
/// ~4 % of the instructions of indexing + verification.
#[inline]
fn interior_index(x: f64, y: f64, width: usize, limits: [f64; 2]) -> Option<usize> {
    if !(x >= 0.5 && x < limits[0] && y >= 0.5 && y < limits[1]) {
        return None;
    }
    // SAFETY: both are finite with 1 ≤ v + 0.5 < n − 1 ≤ u32::MAX (the
    // limits are an image's, whose sides are u32), so the truncation fits
    // a u32
    let (xi, yi) = unsafe {
        (
            (x + 0.5).to_int_unchecked::<u32>() as usize,
            (y + 0.5).to_int_unchecked::<u32>() as usize,
        )
    };
    Some(yi * width + xi)
}

/// The pixel `(column, row)` nearest the single-precision point `(x, y)`
/// (`round`, half away from zero) when it lies in a `width` × `height`
/// image; None otherwise, and for NaN. Decided on the coordinates, as
/// [`interior_index`]: `round(v) ∈ [0, n − 1]` exactly when
/// `v ∈ (−0.5, n − 0.5)`, and a single-precision `v` plus 0.5 is exact in
/// double precision (or, for |v| < 2⁻²⁹, rounds to no integer), so
/// truncating it is the rounding.
#[inline]
pub(super) fn pixel_of(x: f32, y: f32, width: u32, height: u32) -> Option<(usize, usize)> {
    let (x, y) = (f64::from(x), f64::from(y));
    let inside = |v: f64, n: u32| v > -0.5 && v < f64::from(n) - 0.5;
    if !(inside(x, width) && inside(y, height)) {
        return None;
    }
    // SAFETY: both are finite with 0 < v + 0.5 < n ≤ u32::MAX, so the
    // truncation fits a u32
    let (xi, yi) = unsafe {
        (
            (x + 0.5).to_int_unchecked::<u32>(),
            (y + 0.5).to_int_unchecked::<u32>(),
        )
    };
    Some((xi as usize, yi as usize))
}

impl OrientationMap {
    /// From edge points `(x, y, gx, gy)`.
    pub fn from_points(
        width: u32,
        height: u32,
        points: impl IntoIterator<Item = (f32, f32, f32, f32)>,
    ) -> OrientationMap {
        let (w, h) = (width as usize, height as usize);
        let mut bins = vec![0u8; w * h];
        let mut set = Vec::new();
        for (x, y, gx, gy) in points {
            let Some((xi, yi)) = pixel_of(x, y, width, height) else {
                continue;
            };
            if gx == 0.0 && gy == 0.0 {
                continue;
            }
            let i = yi * w + xi;
            bins[i] = orientation_bin(fast_atan2(gy as f64, gx as f64));
            set.push((i, xi, yi));
        }
        // from the final bins (a pixel written twice keeps its last bin)
        let mut near = vec![0u16; w * h];
        for (i, x, y) in set {
            let bit = 1u16 << (bins[i] - 1);
            if x >= 1 && y >= 1 && x + 1 < w && y + 1 < h {
                // away from the border, the nine pixels by fixed offsets
                for row in [i - w, i, i + w] {
                    near[row - 1] |= bit;
                    near[row] |= bit;
                    near[row + 1] |= bit;
                }
                continue;
            }
            for ny in y.saturating_sub(1)..(y + 2).min(h) {
                for nx in x.saturating_sub(1)..(x + 2).min(w) {
                    near[ny * w + nx] |= bit;
                }
            }
        }
        OrientationMap {
            width: w,
            height: h,
            bins,
            near,
            limits: interior_limits(w, h),
        }
    }

    /// From Canny chains.
    pub fn from_edges(edges: &Edges) -> OrientationMap {
        OrientationMap::from_points(
            edges.width,
            edges.height,
            edges
                .chains
                .iter()
                .flat_map(|c| c.points.iter().map(|p| (p.x, p.y, p.gx, p.gy))),
        )
    }

    /// Every compatible edge pixel within one pixel of `(x, y)` (for
    /// claiming) not marked in `seen` yet: appended to `out` and marked.
    fn support_all(&self, x: f64, y: f64, bin: u8, out: &mut Vec<u32>, seen: &mut [bool]) {
        let Some(c) = self.interior(x, y) else {
            return;
        };
        let mask = compatible_mask(bin);
        for row in [c - self.width, c, c + self.width] {
            let cells = self.bins[row - 1..=row + 1].iter();
            for ((e, s), i) in cells.zip(&mut seen[row - 1..=row + 1]).zip(row - 1..) {
                if *e != 0 && mask & 1 << (e - 1) != 0 && !*s {
                    *s = true;
                    out.push(i as u32);
                }
            }
        }
    }

    /// Whether an edge pixel within one pixel of `(x, y)` has an orientation
    /// more than one bin away from `bin` (an edge crossing a line whose
    /// normal is `bin`, not running along it).
    pub(super) fn crossing(&self, x: f64, y: f64, bin: u8) -> bool {
        self.any_edge_near(x, y, bin_mask(bin, 2, BINS as u32 - 2))
    }

    /// Whether an edge pixel within one pixel of `(x, y)` crosses a line
    /// whose normal is `bin` at 45° or more (its orientation at least a
    /// quarter of the bins away): an occluder's boundary running on across
    /// a part's side, not wood grain or texture running roughly along it.
    pub(super) fn crossing_steep(&self, x: f64, y: f64, bin: u8) -> bool {
        self.any_edge_near(x, y, bin_mask(bin, BINS as u32 / 4, 3 * BINS as u32 / 4))
    }

    /// Whether an edge pixel within one pixel of `(x, y)` (image border
    /// excluded) has one of the orientation bins in `mask`.
    #[inline]
    fn any_edge_near(&self, x: f64, y: f64, mask: u16) -> bool {
        self.near_at(x, y) & mask != 0
    }

    /// The [`near`](Self::near) bits at the pixel nearest `(x, y)`; none at
    /// the image border or outside.
    #[inline]
    fn near_at(&self, x: f64, y: f64) -> u16 {
        self.interior(x, y).map_or(0, |i| self.near[i])
    }

    /// Whether any edge pixel lies within one pixel of `(x, y)`.
    pub(super) fn any_edge(&self, x: f64, y: f64) -> bool {
        self.near_at(x, y) != 0
    }

    /// Whether the pixel nearest `(x, y)` is an edge pixel whose orientation
    /// is within one bin of `bin` (image border excluded).
    pub(super) fn compatible_at(&self, x: f64, y: f64, bin: u8) -> bool {
        self.interior(x, y).is_some_and(|i| {
            let e = self.bins[i];
            e != 0 && compatible_mask(bin) & 1 << (e - 1) != 0
        })
    }

    /// The index of the interior pixel nearest `(x, y)`, see [`interior_index`].
    #[inline]
    pub(super) fn interior(&self, x: f64, y: f64) -> Option<usize> {
        interior_index(x, y, self.width, self.limits)
    }

    /// Number of edge pixels.
    pub fn count(&self) -> usize {
        self.bins.iter().filter(|&&b| b != 0).count()
    }

    /// Whether an unclaimed edge pixel within one pixel of `(x, y)` has an
    /// orientation within one bin of `bin`.
    pub(super) fn support(&self, x: f64, y: f64, bin: u8, claimed: Option<&[bool]>) -> bool {
        let mask = compatible_mask(bin);
        let Some(c) = self.interior(x, y) else {
            return false;
        };
        if self.near[c] & mask == 0 {
            return false;
        }
        let Some(claimed) = claimed else {
            return true;
        };
        let w = self.width;
        [c - w, c, c + w].into_iter().any(|row| {
            (row - 1..=row + 1).any(|i| {
                let e = self.bins[i];
                e != 0 && mask & 1 << (e - 1) != 0 && !claimed[i]
            })
        })
    }
}

/// An end is contradicted when at least this fraction of its extension is supported…
const END_EXTENSION_SUPPORTED: f64 = 0.5;
/// …while less than this fraction of its end contour is.
pub(super) const END_CONTOUR_UNSUPPORTED: f64 = 0.3;

/// Indices bucketed by grid cell: a dense table over a window of cells
/// (one counting sort, no hashing), a map for the few cells outside it.
/// Each cell lists its indices in insertion order.
struct Buckets {
    /// First cell column and row of the window, and its size in cells.
    x0: i32,
    y0: i32,
    nx: i32,
    ny: i32,
    /// `ids[start[k]..start[k + 1]]`: the indices in window cell `k`.
    start: Vec<u32>,
    ids: Vec<u32>,
    far: HashMap<(i32, i32), Vec<u32>>,
}

impl Buckets {
    /// `keys`: (cell, index) pairs; `window`: first and last cell, both ways.
    fn new(keys: &[((i32, i32), u32)], window: ((i32, i32), (i32, i32))) -> Buckets {
        let ((x0, y0), (x1, y1)) = window;
        let (nx, ny) = if x1 >= x0 && y1 >= y0 {
            (x1 - x0 + 1, y1 - y0 + 1)
        } else {
            (0, 0)
        };
        let mut b = Buckets {
            x0,
            y0,
            nx,
            ny,
            start: vec![0u32; nx as usize * ny as usize + 1],
            ids: Vec::new(),
            far: HashMap::new(),
        };
        let cells = b.start.len() - 1;
        for e in keys {
            match b.index(e.0) {
                Some(k) => b.start[k + 1] += 1,
                None => b.far.entry(e.0).or_default().push(e.1),
            }
        }
        for k in 0..cells {
            b.start[k + 1] += b.start[k];
        }
        let mut fill = b.start.clone();
        b.ids = vec![0u32; b.start[cells] as usize];
        for e in keys {
            if let Some(k) = b.index(e.0) {
                b.ids[fill[k] as usize] = e.1;
                fill[k] += 1;
            }
        }
        b
    }

    /// The window index of a cell.
    fn index(&self, (kx, ky): (i32, i32)) -> Option<usize> {
        let (cx, cy) = (kx as i64 - self.x0 as i64, ky as i64 - self.y0 as i64);
        (cx >= 0 && cy >= 0 && cx < self.nx as i64 && cy < self.ny as i64)
            .then(|| cy as usize * self.nx as usize + cx as usize)
    }

    /// The indices in a cell.
    fn get(&self, k: (i32, i32)) -> &[u32] {
        match self.index(k) {
            Some(i) => &self.ids[self.start[i] as usize..self.start[i + 1] as usize],
            None => self.far.get(&k).map_or(&[], |v| v.as_slice()),
        }
    }
}

/// Spatial buckets of an image's features, for matching projected model features.
pub(super) struct FeatureGrid {
    cell: f64,
    lines: Buckets,
    conics: Buckets,
    /// [`Segment::angle_rad`](crate::recognition::configurations::Segment::angle_rad) of every image line (asked for every pair of
    /// a projected model line and an image line near it).
    pub(super) line_angles: Vec<f64>,
}

impl FeatureGrid {
    fn new(prims: &Primitives) -> FeatureGrid {
        let cell = 32.0;
        let key = |p: [f64; 2]| (floor_i32(p[0] / cell), floor_i32(p[1] / cell));
        // a line once in every cell it passes
        let mut line_keys: Vec<((i32, i32), u32)> = Vec::new();
        for (i, l) in prims.lines.iter().enumerate() {
            let n = (l.length / (cell * 0.5)).ceil().max(1.0) as usize;
            let first = line_keys.len();
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let p = [
                    l.p0[0] + t * (l.p1[0] - l.p0[0]),
                    l.p0[1] + t * (l.p1[1] - l.p0[1]),
                ];
                let kk = key(p);
                if !line_keys[first..].iter().any(|e| e.0 == kk) {
                    line_keys.push((kk, i as u32));
                }
            }
        }
        let conic_keys: Vec<((i32, i32), u32)> = prims
            .conics
            .iter()
            .enumerate()
            .map(|(i, c)| (key(c.ellipse.center), i as u32))
            .collect();
        // the window: the cells of the lines (within the image, as their
        // edge points are); a conic's centre may lie far outside
        let window = line_keys.iter().fold(
            ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN)),
            |((x0, y0), (x1, y1)), e| {
                (
                    (x0.min(e.0 .0), y0.min(e.0 .1)),
                    (x1.max(e.0 .0), y1.max(e.0 .1)),
                )
            },
        );
        FeatureGrid {
            cell,
            lines: Buckets::new(&line_keys, window),
            conics: Buckets::new(&conic_keys, window),
            line_angles: prims.lines.iter().map(|l| l.angle_rad()).collect(),
        }
    }

    fn key(&self, p: [f64; 2]) -> (i32, i32) {
        (floor_i32(p[0] / self.cell), floor_i32(p[1] / self.cell))
    }

    pub(super) fn conics_near(&self, p: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let (kx, ky) = self.key(p);
        for dy in -1..=1 {
            for dx in -1..=1 {
                out.extend_from_slice(self.conics.get((kx.wrapping_add(dx), ky.wrapping_add(dy))));
            }
        }
    }

    pub(super) fn lines_along(&self, p0: [f64; 2], p1: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let len = dist(p0, p1);
        let n = (len / (self.cell * 0.5)).ceil().clamp(1.0, 512.0) as usize;
        let mut last = None;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let p = [p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1])];
            let kk = self.key(p);
            if last == Some(kk) {
                continue;
            }
            last = Some(kk);
            out.extend_from_slice(self.lines.get(kk));
        }
        out.sort_unstable();
        out.dedup();
    }
}

/// Everything measured once per image.
pub(crate) struct ImageEvidence<'a> {
    pub(crate) prims: Primitives,
    pub(crate) measured: Vec<Measured>,
    /// Conic–two-line configurations (the fallback), numbered after `measured`.
    pub(crate) two_lines: Vec<Measured>,
    pub(super) omap: OrientationMap,
    pub(super) grid: FeatureGrid,
    pub(super) image: Option<&'a RgbImage>,
}

impl<'a> ImageEvidence<'a> {
    pub(crate) fn new(
        image: Option<&'a RgbImage>,
        edges: &Edges,
        features: &Features,
        grouping: &crate::recognition::GroupingParams,
    ) -> ImageEvidence<'a> {
        let mut prims = Primitives::from_features(features);
        prims.complete(edges, grouping);
        let measured = group(&prims, grouping);
        let all: Vec<usize> = (0..prims.conics.len()).collect();
        let two_lines = group_two_lines(&prims, &all, grouping);
        let grid = FeatureGrid::new(&prims);
        ImageEvidence {
            omap: OrientationMap::from_edges(edges),
            prims,
            measured,
            two_lines,
            grid,
            image,
        }
    }

    /// Measured configuration `i` (the fallback ones numbered after the others).
    pub(crate) fn measured_at(&self, i: usize) -> &Measured {
        self.measured
            .get(i)
            .unwrap_or_else(|| &self.two_lines[i - self.measured.len()])
    }
}

#[derive(Default)]
pub(super) struct Scratch {
    /// Distinct edge pixels supporting the last scored pose (listed only
    /// when its score before end contradictions reaches the acceptance
    /// threshold: no caller reads them otherwise).
    pub(super) hits: Vec<u32>,
    /// Per pixel: in `hits` (all false between scorings), so `hits` stays
    /// distinct without a sort.
    seen: Vec<bool>,
    pub(super) ids: Vec<u32>,
    sample_hit: Vec<bool>,
    /// Per line sample, its line's normal bin under the last scored pose
    /// (0: none).
    line_bins: Vec<u8>,
    /// Where the supported samples of the last scored pose project, and
    /// their normals' bins: their pixels are claimed only once the pose may
    /// be accepted (its score before end contradictions reaches the
    /// threshold).
    supported_at: Vec<([f64; 2], u8)>,
    ext_hit: Vec<bool>,
    /// The ends (indices into `Prepared::ends`) that contradicted the last
    /// scored pose, and its score without that contradiction.
    pub(super) contradicted_ends: Vec<usize>,
    pub(super) uncontradicted: f64,
}

impl Scratch {
    /// Clears the `seen` marks of `hits` (they stay listed).
    fn unmark_hits(&mut self) {
        for &p in &self.hits {
            self.seen[p as usize] = false;
        }
    }
}

/// `x' = Hx` on a Euclidean point, written out for the scoring loops
/// (`None` where the point goes to infinity).
pub(super) fn projector(m: &Matrix3<f64>) -> impl Fn([f64; 2]) -> Option<[f64; 2]> + '_ {
    move |p| {
        let w = m[(2, 0)] * p[0] + m[(2, 1)] * p[1] + m[(2, 2)];
        if w.abs() < 1e-12 {
            return None;
        }
        Some([
            (m[(0, 0)] * p[0] + m[(0, 1)] * p[1] + m[(0, 2)]) / w,
            (m[(1, 0)] * p[0] + m[(1, 1)] * p[1] + m[(1, 2)]) / w,
        ])
    }
}

/// The edge pixels a pose is scored on ([`score_samples`]).
#[derive(Clone, Copy)]
pub(super) enum ScoreOn<'a> {
    /// Every edge pixel, and a pose far from acceptance is settled on a
    /// sample of its contour (see [`SCREEN_SUPPORT`]): verification, where
    /// most poses are.
    Screened,
    /// Every edge pixel, every pose scored in full.
    Every,
    /// The edge pixels not claimed (by the detections accepted so far).
    Unclaimed(&'a [bool]),
}

impl<'a> ScoreOn<'a> {
    fn claimed(self) -> Option<&'a [bool]> {
        match self {
            ScoreOn::Unclaimed(c) => Some(c),
            ScoreOn::Screened | ScoreOn::Every => None,
        }
    }
}

/// [`score_samples`] looks at every this many model contour samples
/// first…
const SCREEN_STRIDE: usize = 8;
/// …and, under [`ScoreOn::Screened`], stops when less than this fraction of
/// them is supported: the pose is rejected, its score estimated from them.
/// The samples run along the contour, so those taken first are spread
/// evenly over it. Measured on the random2 and random3 kinds, 20 scenes
/// each (22 000 poses verified): of the poses accepted, the least supported
/// eighth was 0.41 and 0.36; half the poses rejected fall below 0.3. Every
/// detection is the same over the 27 seed sets of the benchmark, and
/// indexing + verification takes 2.2 % fewer instructions (random2).
const SCREEN_SUPPORT: f64 = 0.3;

/// Verification score of `prep` under `h`: the fraction of its contour
/// samples with edge support (on `on`'s pixels) less `contradiction_weight`
/// times the fraction of end extensions supported (at most 0 when an end is
/// contradicted; see [`Scratch::contradicted_ends`]), and the number of
/// distinct supporting edge pixels (see [`Scratch::hits`]). A pose
/// that cannot reach `accept_score` may be settled early: its score is then
/// an upper bound below it (or, screened, an estimate).
pub(super) fn score_samples(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    on: ScoreOn<'_>,
    contradiction_weight: f64,
    accept_score: f64,
    scratch: &mut Scratch,
) -> (f64, usize) {
    let claimed = on.claimed();
    let proj = projector(h.matrix());
    let at = |s: &Sample| -> Option<([f64; 2], u8)> {
        let a = proj(s.p)?;
        let b = proj([s.p[0] + s.t[0], s.p[1] + s.t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let check = |s: &Sample| -> bool {
        at(s).is_some_and(|(a, bin)| omap.support(a[0], a[1], bin, claimed))
    };
    scratch.hits.clear();
    scratch.supported_at.clear();
    scratch.contradicted_ends.clear();
    let total = prep.samples.len();
    let n = total.max(1) as f64;
    // a model line's samples project onto one image line: its normal's bin
    // is taken once, at its first sample that projects (the others differ
    // only by rounding), which saves a projection and an atan2 per line
    // sample; 0 (no bin) before it
    scratch.line_bins.clear();
    scratch.line_bins.resize(prep.line_samples, 0);
    for &(a, b) in &prep.line_runs {
        if let Some((j, bin)) = (a..b).find_map(|j| at(&prep.samples[j]).map(|(_, bin)| (j, bin))) {
            scratch.line_bins[j..b].fill(bin);
        }
    }
    scratch.sample_hit.clear();
    scratch.sample_hit.resize(total, false);
    let (line_bins, sample_hit, supported_at) = (
        &scratch.line_bins,
        &mut scratch.sample_hit,
        &mut scratch.supported_at,
    );
    let mut visit = |k: usize| -> usize {
        let s = &prep.samples[k];
        let projected = if k < prep.line_samples {
            match line_bins[k] {
                0 => None,
                bin => proj(s.p).map(|a| (a, bin)),
            }
        } else {
            at(s)
        };
        match projected.filter(|&(a, bin)| omap.support(a[0], a[1], bin, claimed)) {
            Some(at) => {
                sample_hit[k] = true;
                supported_at.push(at);
                1
            }
            None => 0,
        }
    };
    // every SCREEN_STRIDE-th sample first…
    let (mut supported, mut looked) = (0usize, 0usize);
    for k in (0..total).step_by(SCREEN_STRIDE) {
        supported += visit(k);
        looked += 1;
    }
    if matches!(on, ScoreOn::Screened) && (supported as f64) < SCREEN_SUPPORT * looked as f64 {
        return (supported as f64 / looked.max(1) as f64, 0);
    }
    // …then the others, a stride at a time. The score only falls from
    // here (extensions subtract), so once even every remaining sample
    // supported could not reach `accept_score`, stop: the hypothesis is
    // rejected either way (the value returned is then an upper bound below
    // the threshold)
    for base in (0..total).step_by(SCREEN_STRIDE) {
        if ((supported + total - looked) as f64) < accept_score * n {
            return ((supported + total - looked) as f64 / n, 0);
        }
        for k in base + 1..(base + SCREEN_STRIDE).min(total) {
            supported += visit(k);
            looked += 1;
        }
    }
    let mut contradicted = 0usize;
    let mut end_contradicted = false;
    if contradiction_weight > 0.0 {
        scratch.ext_hit.clear();
        // each end's extension samples lie on one line too
        for e in &prep.ends {
            let run = &prep.extensions[e.ext.0..e.ext.1];
            let bin = run.first().and_then(&at).map(|(_, bin)| bin);
            for s in run {
                let hit = match bin {
                    Some(bin) => proj(s.p).is_some_and(|a| omap.support(a[0], a[1], bin, claimed)),
                    None => check(s),
                };
                scratch.ext_hit.push(hit);
                if hit {
                    contradicted += 1;
                }
            }
        }
        // an end whose contour is missing while the long sides run on past
        // it: the part continues there (a short slat inside a longer one).
        // An occluded end shows neither and is not held against the part.
        for (i, e) in prep.ends.iter().enumerate() {
            if e.end.is_empty() || e.ext.1 <= e.ext.0 {
                continue;
            }
            let ext = scratch.ext_hit[e.ext.0..e.ext.1]
                .iter()
                .filter(|&&h| h)
                .count() as f64
                / (e.ext.1 - e.ext.0) as f64;
            let end = e.end.iter().filter(|&&k| scratch.sample_hit[k]).count() as f64
                / e.end.len() as f64;
            if ext >= END_EXTENSION_SUPPORTED && end < END_CONTOUR_UNSUPPORTED {
                scratch.contradicted_ends.push(i);
            }
        }
        end_contradicted = !scratch.contradicted_ends.is_empty();
    }
    let mut score = (supported as f64 - contradiction_weight * contradicted as f64) / n;
    scratch.uncontradicted = score;
    // the supporting pixels matter only for a pose that may be accepted
    // (most verified poses are not; claiming theirs was 2 % of the
    // instructions of indexing + verification)
    if score >= accept_score {
        scratch.seen.resize(omap.bins.len(), false);
        for &(a, bin) in &scratch.supported_at {
            // claim every compatible pixel around the sample
            omap.support_all(a[0], a[1], bin, &mut scratch.hits, &mut scratch.seen);
        }
        scratch.unmark_hits();
    }
    if end_contradicted {
        score = score.min(0.0);
    }
    (score, scratch.hits.len())
}

/// The model samples of `prep` under `h` that an edge supports (no claims).
#[cfg(test)]
pub(super) fn sample_support(h: &Homography, prep: &Prepared, omap: &OrientationMap) -> Vec<bool> {
    sample_support_unclaimed(h, prep, omap, None)
}

/// The model samples of `prep` under `h` that an edge not in `claimed`
/// supports.
pub(super) fn sample_support_unclaimed(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    claimed: Option<&[bool]>,
) -> Vec<bool> {
    let proj = projector(h.matrix());
    prep.samples
        .iter()
        .map(|s| sample_supported(&proj, s, omap, claimed))
        .collect()
}

/// [`sample_support_unclaimed`] (nothing claimed) for the samples of the
/// holes (`prep.holes`) only; every other sample is left unsupported.
pub(super) fn hole_support(h: &Homography, prep: &Prepared, omap: &OrientationMap) -> Vec<bool> {
    let proj = projector(h.matrix());
    let mut hit = vec![false; prep.samples.len()];
    for hole in &prep.holes {
        let (a, b) = hole.range;
        for (hit, s) in hit[a..b].iter_mut().zip(&prep.samples[a..b]) {
            *hit = sample_supported(&proj, s, omap, None);
        }
    }
    hit
}

/// Whether model contour sample `s`, projected by `proj`, has an edge with
/// agreeing gradient direction under it (not `claimed`).
fn sample_supported(
    proj: &dyn Fn([f64; 2]) -> Option<[f64; 2]>,
    s: &Sample,
    omap: &OrientationMap,
    claimed: Option<&[bool]>,
) -> bool {
    let (Some(a), Some(b)) = (proj(s.p), proj([s.p[0] + s.t[0], s.p[1] + s.t[1]])) else {
        return false;
    };
    let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
    omap.support(a[0], a[1], orientation_bin(normal), claimed)
}
