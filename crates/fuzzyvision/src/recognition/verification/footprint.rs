//! What a detected part hides: its top face and, from an oblique view, the
//! wall below it. The models are planar (the top face's features), so the
//! wall is found in the image: the shift of the outline to the part's foot,
//! where the silhouette's far contour shows.

use std::cell::OnceCell;

use super::evidence::{fast_atan2, orientation_bin, OrientationMap};
use super::prepare::{in_box, inside_polygon, outline_box, polygon_area};
use crate::recognition::acquisition::convex_hull;

/// Directions tried for the wall's shift.
const WALL_DIRECTIONS: usize = 16;
/// Shortest and longest wall shift tried, and the step, image pixels.
const WALL_MIN_PX: f64 = 3.0;
const WALL_MAX_PX: f64 = 30.0;
const WALL_STEP_PX: f64 = 1.5;
/// Outline samples every this many pixels.
const OUTLINE_STEP_PX: f64 = 3.0;
/// A shifted sample counts only this far outside the outline (nearer, the
/// top face's own contour would support it).
const OUTSIDE_PX: f64 = 2.5;
/// Shifted samples outside the outline needed to judge a shift…
const MIN_SHIFTED: usize = 10;
/// …and the fraction of them an edge must support for the shift to be the
/// wall's.
const WALL_SUPPORTED: f64 = 0.6;
/// Parts seen whole (the most compact) the wall direction is looked for on.
const DIRECTION_PARTS: usize = 2;

/// A convex image outline sampled for the wall search: samples every
/// [`OUTLINE_STEP_PX`] with their edge's normal bin, and the edges' lines
/// (unit outward normal, offset) for the outside test.
struct Sampled {
    samples: Vec<([f64; 2], u8)>,
    lines: Vec<([f64; 2], f64)>,
    /// Per sample, per line (row-major): the sample's signed distance
    /// outside the line, so a shift `v` moves it by the line's `normal · v`
    /// — one addition per line and shifted sample, not a dot product
    /// (the search tries hundreds of shifts of each sample).
    outside_by: Vec<f64>,
    /// Entries per sample in `outside_by`: the lines, padded with −∞ to a
    /// multiple of four.
    stride: usize,
}

impl Sampled {
    fn new(outline: &[[f64; 2]]) -> Sampled {
        let n = outline.len();
        let mut samples = Vec::new();
        let mut lines = Vec::new();
        // orientation of the polygon (outward normals point away from it)
        let area2: f64 = (0..n)
            .map(|i| {
                let (a, b) = (outline[i], outline[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        let sign = if area2 >= 0.0 { 1.0 } else { -1.0 };
        for i in 0..n {
            let (a, b) = (outline[i], outline[(i + 1) % n]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = (dx * dx + dy * dy).sqrt();
            if len < 1e-9 {
                continue;
            }
            let normal = [sign * dy / len, -sign * dx / len];
            lines.push((normal, normal[0] * a[0] + normal[1] * a[1]));
            let bin = orientation_bin(fast_atan2(dy, dx) + std::f64::consts::FRAC_PI_2);
            let k = (len / OUTLINE_STEP_PX).ceil() as usize;
            samples.extend((0..k).map(|j| {
                let t = j as f64 / k as f64;
                ([a[0] + t * dx, a[1] + t * dy], bin)
            }));
        }
        // padded to whole blocks of four lines with −∞ (never outside)
        let stride = lines.len().div_ceil(4) * 4;
        let outside_by = samples
            .iter()
            .flat_map(|(p, _)| {
                let by = lines
                    .iter()
                    .map(move |&(nrm, c)| nrm[0] * p[0] + nrm[1] * p[1] - c);
                by.chain(std::iter::repeat(f64::NEG_INFINITY)).take(stride)
            })
            .collect();
        Sampled {
            samples,
            lines,
            outside_by,
            stride,
        }
    }

    /// Fraction of the samples shifted by `v` falling [`OUTSIDE_PX`] outside
    /// the outline (as far from one of its edges' lines) that an edge of the
    /// sample's orientation supports; None when fewer than [`MIN_SHIFTED`],
    /// or than a quarter of the samples, fall there (an elongated outline
    /// shifted along itself hardly leaves itself).
    fn support(&self, v: [f64; 2], omap: &OrientationMap, need: &mut Vec<f64>) -> Option<f64> {
        if self.lines.is_empty() {
            return None;
        }
        // outside line l when its distance there, moved by nrm · v, reaches
        // OUTSIDE_PX (the padding's −∞ never does)
        need.clear();
        need.extend(
            self.lines
                .iter()
                .map(|&(nrm, _)| OUTSIDE_PX - (nrm[0] * v[0] + nrm[1] * v[1])),
        );
        need.resize(self.stride, 0.0);
        #[cfg(target_arch = "x86_64")]
        let (kept, hit) = if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { self.count_avx2(v, omap, need) }
        } else {
            self.count(v, omap, need)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (kept, hit) = self.count(v, omap, need);
        (kept >= MIN_SHIFTED.max(self.samples.len() / 4)).then(|| hit as f64 / kept as f64)
    }

    /// The samples shifted by `v` outside the outline (some line's
    /// `outside_by ≥ need`), and of them those an edge supports.
    fn count(&self, v: [f64; 2], omap: &OrientationMap, need: &[f64]) -> (usize, usize) {
        self.count_by(v, omap, need, |by| by.iter().zip(need).any(|(d, n)| d >= n))
    }

    /// [`Sampled::count`] with the outside test four lines per AVX2
    /// comparison (the same `≥`, ordered: NaN is never outside). Measured:
    /// the scalar test was ~2 % of the instructions of indexing +
    /// verification.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn count_avx2(
        &self,
        v: [f64; 2],
        omap: &OrientationMap,
        need: &[f64],
    ) -> (usize, usize) {
        use std::arch::x86_64::{_mm256_cmp_pd, _mm256_loadu_pd, _mm256_movemask_pd, _CMP_GE_OQ};
        self.count_by(v, omap, need, |by| {
            by.chunks_exact(4).zip(need.chunks_exact(4)).any(|(d, n)| {
                // SAFETY: both blocks hold four values
                let (d, n) = (_mm256_loadu_pd(d.as_ptr()), _mm256_loadu_pd(n.as_ptr()));
                _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(d, n)) != 0
            })
        })
    }

    /// The count of [`Sampled::count`], the outside test of a sample's
    /// `outside_by` given.
    #[inline(always)]
    fn count_by(
        &self,
        v: [f64; 2],
        omap: &OrientationMap,
        need: &[f64],
        outside: impl Fn(&[f64]) -> bool,
    ) -> (usize, usize) {
        debug_assert_eq!(need.len(), self.stride);
        let (mut kept, mut hit) = (0usize, 0usize);
        let rows = self.outside_by.chunks_exact(self.stride);
        for (&(p, bin), by) in self.samples.iter().zip(rows) {
            if outside(by) {
                kept += 1;
                hit += usize::from(omap.support(p[0] + v[0], p[1] + v[1], bin, None));
            }
        }
        (kept, hit)
    }

    /// The best supported shift (at least [`WALL_SUPPORTED`]) among those in
    /// direction `angles` at lengths from [`WALL_MIN_PX`] to [`WALL_MAX_PX`];
    /// the longer of equally supported ones (the foot, not a line on the
    /// wall). With its support.
    fn best_shift(&self, angles: &[f64], omap: &OrientationMap) -> Option<(f64, [f64; 2])> {
        let mut best: Option<(f64, [f64; 2])> = None;
        let mut need = Vec::with_capacity(self.stride);
        for &a in angles {
            let (s, c) = a.sin_cos();
            let mut r = WALL_MIN_PX;
            while r <= WALL_MAX_PX {
                let v = [r * c, r * s];
                if let Some(f) = self.support(v, omap, &mut need) {
                    let key = f + 0.002 * r;
                    if f >= WALL_SUPPORTED && best.is_none_or(|(bk, _)| key > bk) {
                        best = Some((key, v));
                    }
                }
                r += WALL_STEP_PX;
            }
        }
        best
    }
}

/// The image direction (angle) from parts' top faces to their feet: the
/// direction of the best supported wall shift ([`Sampled::best_shift`], all
/// [`WALL_DIRECTIONS`]) of up to [`DIRECTION_PARTS`] of `outlines` (parts
/// seen whole), the most compact first — an elongated part's outline
/// shifted along its length hardly leaves itself, and round parts are the
/// tall ones here. One camera sees all walls in about one direction. The
/// longest wall found decides (the tallest part shows it best); None when
/// none is found.
pub(super) fn wall_direction(outlines: &[&[[f64; 2]]], omap: &OrientationMap) -> Option<f64> {
    let compactness = |o: &[[f64; 2]]| {
        let n = o.len();
        let perimeter: f64 = (0..n)
            .map(|i| {
                let (a, b) = (o[i], o[(i + 1) % n]);
                (b[0] - a[0]).hypot(b[1] - a[1])
            })
            .sum();
        4.0 * std::f64::consts::PI * polygon_area(o).abs() / (perimeter * perimeter).max(1e-9)
    };
    // (compactness, centroid, outline)
    type Part<'a> = (f64, [f64; 2], &'a [[f64; 2]]);
    let mut parts: Vec<Part> = outlines
        .iter()
        .filter(|o| o.len() >= 3)
        .map(|&o| {
            let n = o.len() as f64;
            let c = o
                .iter()
                .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
            (compactness(o), c, o)
        })
        .collect();
    parts.sort_by(|a, b| b.0.total_cmp(&a.0));
    // one part found twice is one part
    let mut distinct: Vec<Part> = Vec::new();
    for p in parts {
        if distinct.len() < DIRECTION_PARTS
            && distinct
                .iter()
                .all(|d| (d.1[0] - p.1[0]).hypot(d.1[1] - p.1[1]) > DISTINCT_PX)
        {
            distinct.push(p);
        }
    }
    let angles: Vec<f64> = (0..WALL_DIRECTIONS)
        .map(|d| d as f64 * std::f64::consts::TAU / WALL_DIRECTIONS as f64)
        .collect();
    distinct
        .iter()
        .filter_map(|(_, _, o)| Sampled::new(o).best_shift(&angles, omap))
        .max_by(|a, b| {
            let len = |v: [f64; 2]| v[0].hypot(v[1]);
            len(a.1).total_cmp(&len(b.1))
        })
        .map(|(_, v)| v[1].atan2(v[0]))
}

/// Two parts whose outlines' centroids lie nearer than this (image pixels)
/// are one, for [`wall_direction`].
const DISTINCT_PX: f64 = 5.0;

/// The image shift from the top face of a part with image outline `outline`
/// (convex) to its foot, along the image's wall direction `angle`: the
/// shift whose outline samples falling outside the outline are best
/// supported by edges of the outline's orientation (the silhouette's far
/// contour), at least [`WALL_SUPPORTED`] of them. None when no shift is (a
/// flat part, or a wall not in view).
pub(super) fn wall_shift(
    outline: &[[f64; 2]],
    angle: f64,
    omap: &OrientationMap,
) -> Option<[f64; 2]> {
    if outline.len() < 3 {
        return None;
    }
    Sampled::new(outline)
        .best_shift(&[angle], omap)
        .map(|(_, v)| v)
}

/// The image region a part with image outline `outline` hides: the convex
/// hull of its top face and its foot (`wall`, see [`wall_shift`]).
pub(super) fn footprint(outline: &[[f64; 2]], wall: Option<[f64; 2]>) -> Vec<[f64; 2]> {
    match wall {
        None => outline.to_vec(),
        Some(v) => {
            let mut pts = outline.to_vec();
            pts.extend(outline.iter().map(|p| [p[0] + v[0], p[1] + v[1]]));
            convex_hull(&pts)
        }
    }
}

/// A part lying over others, with what it hides found only when asked
/// about a place near it (most parts never are).
pub(super) struct Hider {
    outline: Vec<[f64; 2]>,
    /// The image's wall direction (see [`wall_direction`]).
    wall_angle: Option<f64>,
    /// The outline's bounding box grown by [`WALL_MAX_PX`]: x0, y0, x1, y1.
    reach: [f64; 4],
    /// What it hides ([`footprint`]) and that polygon's bounding box grown
    /// by [`BOX_SLACK_PX`].
    footprint: OnceCell<(Vec<[f64; 2]>, [f64; 4])>,
}

/// Slack of a footprint's bounding box: a point farther outside it than
/// this is outside the polygon whatever the rounding of the crossing test
/// (which is only worth running inside the box: the reach is 30 px wide).
const BOX_SLACK_PX: f64 = 1e-6;

/// The bounding box of `poly` ([`outline_box`]) grown by `margin` on every
/// side: x0, y0, x1, y1.
fn grown_box(poly: &[[f64; 2]], margin: f64) -> [f64; 4] {
    let b = outline_box(poly);
    [b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin]
}

impl Hider {
    /// A part with image outline `outline` (convex) in an image whose walls
    /// run in direction `wall_angle` (see [`wall_direction`]).
    pub(super) fn new(outline: Vec<[f64; 2]>, wall_angle: Option<f64>) -> Hider {
        let reach = grown_box(&outline, WALL_MAX_PX);
        Hider {
            outline,
            wall_angle,
            reach,
            footprint: OnceCell::new(),
        }
    }

    /// Whether image point `q` lies in what the part hides: its top face or
    /// its wall ([`footprint`], the wall found in `omap`).
    pub(super) fn hides(&self, q: [f64; 2], omap: &OrientationMap) -> bool {
        if !in_box(&self.reach, q) {
            return false;
        }
        let (f, b) = self.footprint.get_or_init(|| {
            let wall = self
                .wall_angle
                .and_then(|a| wall_shift(&self.outline, a, omap));
            let f = footprint(&self.outline, wall);
            let b = grown_box(&f, BOX_SLACK_PX);
            (f, b)
        });
        in_box(b, q) && inside_polygon(f, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 24-gon of radius `r` about `c`.
    fn disc(c: [f64; 2], r: f64) -> Vec<[f64; 2]> {
        (0..24)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 24.0;
                [c[0] + r * a.cos(), c[1] + r * a.sin()]
            })
            .collect()
    }

    /// Edge points along a circle of radius `r` about `c`, on the arcs
    /// where `keep(angle)` holds (gradient along the radius).
    fn circle_edges(c: [f64; 2], r: f64, keep: impl Fn(f64) -> bool) -> Vec<(f32, f32, f32, f32)> {
        (0..720)
            .map(|k| k as f64 * std::f64::consts::TAU / 720.0)
            .filter(|&a| keep(a))
            .map(|a| {
                let (s, co) = a.sin_cos();
                (
                    (c[0] + r * co) as f32,
                    (c[1] + r * s) as f32,
                    co as f32,
                    s as f32,
                )
            })
            .collect()
    }

    /// A round part of radius 40 at (200, 150) whose wall shows 15 px below
    /// its top face: the top face's contour and the lower half of the
    /// foot's.
    fn tall_disc() -> (Vec<[f64; 2]>, OrientationMap) {
        let (c, foot) = ([200.0, 150.0], [200.0, 165.0]);
        let mut pts = circle_edges(c, 40.0, |_| true);
        pts.extend(circle_edges(foot, 40.0, |a| a.sin() > 0.0));
        (disc(c, 40.0), OrientationMap::from_points(400, 300, pts))
    }

    #[test]
    fn a_tall_parts_wall_is_found_below_it() {
        let (outline, omap) = tall_disc();
        let down = std::f64::consts::FRAC_PI_2;
        assert_eq!(wall_direction(&[&outline], &omap), Some(down));
        let v = wall_shift(&outline, down, &omap).expect("a wall");
        assert!(
            v[0].abs() < 1e-6 && (v[1] - 15.0).abs() <= WALL_STEP_PX,
            "{v:?}"
        );
        // a flat part: its top face's contour alone
        let flat =
            OrientationMap::from_points(400, 300, circle_edges([200.0, 150.0], 40.0, |_| true));
        assert_eq!(wall_direction(&[&outline], &flat), None);
        assert_eq!(wall_shift(&outline, down, &flat), None);
    }

    #[test]
    fn the_vector_outside_test_counts_as_the_scalar_one() {
        // a 24-gon (24 lines: six blocks) and a pentagon (one padded block)
        let (disc_outline, omap) = tall_disc();
        let pentagon: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 5.0;
                [200.0 + 40.0 * a.cos(), 150.0 + 40.0 * a.sin()]
            })
            .collect();
        for outline in [disc_outline, pentagon] {
            let sampled = Sampled::new(&outline);
            let (mut need, mut leaving) = (Vec::new(), 0);
            for k in 0..64 {
                let (s, c) = (k as f64 * 0.7).sin_cos();
                let r = 3.0 + (k % 13) as f64 * 2.5;
                let v = [r * c, r * s];
                need.clear();
                need.extend(
                    sampled
                        .lines
                        .iter()
                        .map(|&(nrm, _)| OUTSIDE_PX - (nrm[0] * v[0] + nrm[1] * v[1])),
                );
                need.resize(sampled.stride, 0.0);
                let plain = sampled.count(v, &omap, &need);
                leaving += usize::from(plain.0 > 0);
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    let fast = unsafe { sampled.count_avx2(v, &omap, &need) };
                    assert_eq!(fast, plain, "{v:?}");
                }
            }
            // (most shifts take samples outside: the test is not empty)
            assert!(leaving > 48, "{leaving}");
        }
    }

    #[test]
    fn a_part_hides_its_wall_not_what_lies_beyond() {
        let (outline, omap) = tall_disc();
        let down = Some(std::f64::consts::FRAC_PI_2);
        let hider = Hider::new(outline, down);
        // on the top face, on the wall below it, beyond the foot, beside it
        assert!(hider.hides([200.0, 150.0], &omap));
        assert!(hider.hides([200.0, 200.0], &omap));
        assert!(!hider.hides([200.0, 210.0], &omap));
        assert!(!hider.hides([200.0, 100.0], &omap));
        assert!(!hider.hides([150.0, 120.0], &omap));
        // with no wall direction known, the top face alone
        let hider = Hider::new(disc([200.0, 150.0], 40.0), None);
        assert!(!hider.hides([200.0, 200.0], &omap));
    }
}
