//! Hypothesis generation and verification: homography from the configuration correspondence, refinement on matched features, edge support of the projected model, conflict resolution.
//!
//! For one hypothesis (a measured configuration, the order it was queried
//! in, and the subrule it fired):
//!
//! 1. **Initial homography** `image_from_model`: for a conic with three lines,
//!    [`Homography::from_conic_and_lines`] (lines, their intersections and
//!    their poles); for a conic pair, an affine map fixed by the two centres
//!    (translation, rotation, scale along the line of centres) and by the
//!    conics' conjugate diameters (scale across it) — or, for nested conics,
//!    by the larger conic's axes; for a conic between two lines (the
//!    fallback kind), the affine map taking one conic onto the other with
//!    the direction across the lines kept.
//! 2. **Refinement** (three rounds, tolerances 6 px/10°, 4 px/6°, 3 px/4°): every
//!    model ellipse and line is projected and matched to a nearby image
//!    feature of similar size or direction (a line: the longest, but of
//!    parallel candidates the innermost — a side wall's foot or a shadow
//!    runs just outside the top face the model describes); the homography
//!    is re-estimated from all matches by the mixed point/line DLT. When
//!    every matched line is nearly parallel (a slat without its end lines)
//!    the poles of the lines with respect to the matched conics are added
//!    as points: centres on the axis and sides parallel to it leave a
//!    shear along the axis free.
//! 3. **Score**: the model's contours are sampled every 2 reference pixels
//!    and projected; a sample is supported when an edge pixel within one
//!    pixel has a gradient direction within ±22.5° of the projected normal.
//!    score = supported length / model length − w · (supported length of
//!    the *extensions* of the model's long lines beyond their ends) / model
//!    length. Edges continuing straight past where the model says a part
//!    ends contradict the hypothesis (this is what separates a 5-hole slat
//!    from the 7-hole slat it is a sub-shape of). Each end of a long line is
//!    also checked on its own: when at least half of its extension is
//!    supported while less than 30 % of the model's crosswise end contour
//!    there (the short end of a slat) is, the part visibly continues past
//!    that end and the hypothesis is rejected (score 0) — a 3-hole slat laid
//!    inside a 7-hole one. An occluded end shows neither and is not held
//!    against the part.
//! 4. **Conflict resolution**: candidates above threshold are taken in order
//!    of their description gain — edge pixels explained minus half the
//!    model contour predicted but not seen (contour unseen under another
//!    candidate seen whole, score ≥ 0.9, is occluded, not missing) — so that a part whose middle is
//!    covered (explaining both visible ends) wins over a shorter part laid
//!    over one end, and a longer part laid over a shorter one loses to it; each is re-scored without
//!    the pixels already claimed by accepted detections and accepted if it
//!    still passes. Duplicates of one instance and sub-shapes of a larger
//!    accepted part thus fall away. A candidate that passes is also checked
//!    for a *shorter part's end inside it*: at an end of an elongated part
//!    whose predicted end contour is not seen, the same end contour shifted
//!    inward (10–70 % of the line's length) is seen, no edge there continues
//!    beyond the part's sides (an occluder's edge crossing the part would),
//!    the model's holes beyond it are unseen and that rest is not under a
//!    candidate seen whole (score ≥ 0.9) — then the image shows a shorter
//!    part (a 5-hole slat taken for a 7-hole one running on into plain
//!    background, texture or off the image) and the candidate is rejected.
//!    A candidate whose outline overlaps an accepted detection of the same
//!    part by more than half (intersection over union) is that instance
//!    reported twice (a tyre's foot seen at 45° taken for a second tyre).
//!    Two more contradictions reject a passing candidate, with what lies
//!    under detections accepted already or seen whole left out: its top face
//!    full of edges (more than 40 % of the interior probes: texture — wood,
//!    clutter, a textured unknown object — not a plain part), and a long
//!    side of an elongated part whose end stretch (≥ 15 % of it) is unseen
//!    without an occluder: the side emerges from under another detection
//!    into plain view, or it stops where an edge crosses it from inside
//!    without running on outside (another part's end, not an occluder's
//!    boundary). And an elongated part with a row of holes whose end
//!    contour is unseen while the image shows its *next hole* beyond that
//!    end (the nearest hole moved on by the spacing of the last two, not
//!    under another detection) is longer than the model there: a 3-hole
//!    slat inside a longer one, or a slat placed one hole off along itself —
//!    unless it is seen whole (score ≥ 0.9): then the hole is a neighbour's
//!    laid end to end with it. That next hole is also looked for in the
//!    image's colours, where no conic was fitted to it (texture or a weak
//!    wall breaks its contour up): a ring around its place shows the
//!    material of the part's face (the hue of the interior probes' majority
//!    colour; a shadow across the face keeps it) while its middle does not
//!    (what lies under the part shows through) — a real end under an
//!    occluder shows the occluder's surface there, not a hole in the part.
//!    For both, an end contour supported only by edges a detection accepted
//!    already explains (its boundary, lying over the end) counts as unseen.
//!    Last, a candidate whose face's material runs on just past an unseen
//!    end, into another candidate of a longer part that holds it (80 % of
//!    its outline) and scores at most 0.15 less, is that longer part seen
//!    with its rest hidden (a 5-hole slat at the seen end of a 7-hole one
//!    whose far end lies under an occluder) and gives way to it.
//!
//! Hypotheses are verified best first; one is skipped as a duplicate when
//! its initial pose puts the part's outline within a fifth of the part's
//! size of a hypothesis verified already or of a candidate's refined pose,
//! when it lies near a candidate seen whole (score ≥ 0.9), or after three
//! rejections around the same place — a nearby hypothesis in another pose
//! (shifted by one hole, or mirrored by a bad conic-pair correspondence) is
//! still verified, so a poor first pose cannot shadow the correct one.

use std::collections::HashMap;
use std::time::Instant;

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

use super::colour;
use super::configurations::{
    dist, group, group_two_lines, reorder_invariants, Configuration, Conic, Measured, Primitives,
    Segment,
};
use super::index::RuleIndex;
use super::model_base::{ModelBase, PartModel};
use super::{
    check_image, ms_since, Detection, HypothesisOutcome, Recognition, RecognitionError,
    RecognitionParams, Result, Trace, TracedCandidate, TracedHypothesis,
};
use crate::edges::Edges;
use crate::features::Features;
use crate::geometry::Homography;

/// Orientation bins over 180° in the edge orientation map.
const BINS: i32 = 16;
/// Sample spacing along model contours, reference pixels.
const SAMPLE_STEP: f64 = 2.0;

/// Per-pixel edge presence and gradient orientation (one of 16 bins mod 180°).
#[derive(Debug, Clone)]
pub struct OrientationMap {
    width: usize,
    height: usize,
    bins: Vec<u8>,
}

/// `atan2(y, x)` to within 2e-5 rad (a degree-9 odd minimax polynomial on
/// [0, 1] and the octant symmetries): orientation bins are 11.25° wide.
fn fast_atan2(y: f64, x: f64) -> f64 {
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

fn orientation_bin(angle_rad: f64) -> u8 {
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
/// the libm call `f64::round` is on baseline x86-64: `x − trunc(x)` is exact.
#[inline]
fn round_i64(x: f64) -> i64 {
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

impl OrientationMap {
    /// From edge points `(x, y, gx, gy)`.
    pub fn from_points(
        width: u32,
        height: u32,
        points: impl IntoIterator<Item = (f32, f32, f32, f32)>,
    ) -> OrientationMap {
        let (w, h) = (width as usize, height as usize);
        let mut bins = vec![0u8; w * h];
        for (x, y, gx, gy) in points {
            let (xi, yi) = (round_i64(x as f64), round_i64(y as f64));
            if xi < 0 || yi < 0 || xi >= w as i64 || yi >= h as i64 {
                continue;
            }
            if gx == 0.0 && gy == 0.0 {
                continue;
            }
            bins[yi as usize * w + xi as usize] = orientation_bin(fast_atan2(gy as f64, gx as f64));
        }
        OrientationMap {
            width: w,
            height: h,
            bins,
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
        let (xi, yi) = (round_i64(x), round_i64(y));
        if xi < 1 || yi < 1 || xi >= self.width as i64 - 1 || yi >= self.height as i64 - 1 {
            return;
        }
        let b = bin as i32;
        for dy in [-1i64, 0, 1] {
            for dx in [-1i64, 0, 1] {
                let i = (yi + dy) as usize * self.width + (xi + dx) as usize;
                let e = self.bins[i] as i32;
                if e == 0 {
                    continue;
                }
                let d = (e - b).rem_euclid(BINS);
                if (d <= 1 || d >= BINS - 1) && !seen[i] {
                    seen[i] = true;
                    out.push(i as u32);
                }
            }
        }
    }

    /// Whether an edge pixel within one pixel of `(x, y)` has an orientation
    /// more than one bin away from `bin` (an edge crossing a line whose
    /// normal is `bin`, not running along it).
    fn crossing(&self, x: f64, y: f64, bin: u8) -> bool {
        self.any_edge_near(x, y, bin, |d| d > 1 && d < BINS - 1)
    }

    /// Whether an edge pixel within one pixel of `(x, y)` crosses a line
    /// whose normal is `bin` at 45° or more (its orientation at least a
    /// quarter of the bins away): an occluder's boundary running on across
    /// a part's side, not wood grain or texture running roughly along it.
    fn crossing_steep(&self, x: f64, y: f64, bin: u8) -> bool {
        self.any_edge_near(x, y, bin, |d| (BINS / 4..=3 * BINS / 4).contains(&d))
    }

    /// Whether an edge pixel within one pixel of `(x, y)` (image border
    /// excluded) has an orientation whose bin distance from `bin`, in
    /// `0..BINS`, satisfies `turned`.
    #[inline]
    fn any_edge_near(&self, x: f64, y: f64, bin: u8, turned: impl Fn(i32) -> bool) -> bool {
        let (xi, yi) = (round_i64(x), round_i64(y));
        if xi < 1 || yi < 1 || xi >= self.width as i64 - 1 || yi >= self.height as i64 - 1 {
            return false;
        }
        let b = bin as i32;
        (-1i64..=1).any(|dy| {
            (-1i64..=1).any(|dx| {
                let e = self.bins[(yi + dy) as usize * self.width + (xi + dx) as usize] as i32;
                e != 0 && turned((e - b).rem_euclid(BINS))
            })
        })
    }

    /// Whether any edge pixel lies within one pixel of `(x, y)`.
    fn any_edge(&self, x: f64, y: f64) -> bool {
        let (xi, yi) = (round_i64(x), round_i64(y));
        if xi < 1 || yi < 1 || xi >= self.width as i64 - 1 || yi >= self.height as i64 - 1 {
            return false;
        }
        (-1i64..=1).any(|dy| {
            (-1i64..=1)
                .any(|dx| self.bins[(yi + dy) as usize * self.width + (xi + dx) as usize] != 0)
        })
    }

    /// Number of edge pixels.
    pub fn count(&self) -> usize {
        self.bins.iter().filter(|&&b| b != 0).count()
    }

    /// An unclaimed edge pixel within one pixel of `(x, y)` whose orientation
    /// is within one bin of `bin`; its index.
    fn support(&self, x: f64, y: f64, bin: u8, claimed: Option<&[bool]>) -> Option<u32> {
        let (xi, yi) = (round_i64(x), round_i64(y));
        if xi < 1 || yi < 1 || xi >= self.width as i64 - 1 || yi >= self.height as i64 - 1 {
            return None;
        }
        let b = bin as i32;
        for dy in [0i64, -1, 1] {
            for dx in [0i64, -1, 1] {
                let i = (yi + dy) as usize * self.width + (xi + dx) as usize;
                let e = self.bins[i] as i32;
                if e == 0 {
                    continue;
                }
                let d = (e - b).rem_euclid(BINS);
                if d <= 1 || d >= BINS - 1 {
                    if claimed.is_some_and(|c| c[i]) {
                        continue;
                    }
                    return Some(i as u32);
                }
            }
        }
        None
    }
}

/// A sample of a model contour: position and unit tangent, reference frame.
#[derive(Debug, Clone, Copy)]
struct Sample {
    p: [f64; 2],
    t: [f64; 2],
}

/// A part prepared for verification.
#[derive(Debug, Clone)]
struct Prepared {
    prims: Primitives,
    samples: Vec<Sample>,
    extensions: Vec<Sample>,
    /// One per end of every long line: its extension samples and the model's
    /// end contour there.
    ends: Vec<EndCheck>,
    /// Points of the part's top face away from every model contour, where a
    /// visible part shows no edge (see [`interior_probes`]).
    interior: Vec<[f64; 2]>,
    /// The long sides of an elongated part (see [`unexplained_side_end`]).
    sides: Vec<SideCheck>,
    /// `samples[..line_samples]` are the lines', the rest the conics'.
    line_samples: usize,
    /// The holes through the part's face, with a ring of probes on the face
    /// around each (see [`two_materials`]).
    holes: Vec<HoleRing>,
    outline_area: f64,
    /// The part's centre, reference frame (which side of a line is inside).
    center: [f64; 2],
}

/// A hole through a part's face: its contour samples
/// `samples[range.0..range.1]` and probes on the face around it
/// ([`HOLE_RING`] hole sizes from its centre), reference frame.
#[derive(Debug, Clone)]
struct HoleRing {
    range: (usize, usize),
    ring: Vec<[f64; 2]>,
}

/// An end of a long model line: the extension samples beyond it
/// (`extensions[ext.0..ext.1]`) and the indices into `samples` of the
/// crosswise model line samples closing the part there (the short end of a
/// slat).
#[derive(Debug, Clone)]
struct EndCheck {
    ext: (usize, usize),
    end: Vec<usize>,
    /// Where the line ends and the outward direction there, reference frame.
    at: [f64; 2],
    out: [f64; 2],
    /// The long line's length, reference pixels.
    length: f64,
    /// Where the model's row of holes would put its next hole beyond this
    /// end (centre and size, reference frame): the hole nearest the end
    /// moved on by the spacing of the last two (see [`hole_beyond_end`]).
    next_hole: Option<([f64; 2], f64)>,
    /// Probes just beyond the end, across the middle half of its width
    /// (reference frame): where a part ending here shows what lies beyond
    /// it, and a part continuing shows its own face (see
    /// [`face_beyond_end`]).
    beyond: Vec<[f64; 2]>,
}

/// A long side of an elongated part: its samples `samples[range.0..range.1]`
/// from `p0` on, its unit direction and the outward unit normal.
#[derive(Debug, Clone)]
struct SideCheck {
    range: (usize, usize),
    /// Spacing of its samples, reference pixels.
    step: f64,
    p0: [f64; 2],
    t: [f64; 2],
    out: [f64; 2],
}

/// A part at least this many times longer than its end is wide can be a
/// longer version of a shorter part (a 7-hole slat of a 5-hole one): its
/// ends are checked for a shorter part's end inside it ([`shorter_end_inside`]).
const ELONGATED: f64 = 3.0;
/// An end contour counts as seen at a shifted place when at least this
/// fraction of its samples is supported there…
const SHIFTED_END_SUPPORTED: f64 = 0.6;
/// The rest of a part beyond a shorter part's end is explained as occluded
/// when more than this fraction of it lies under parts found whole.
const OCCLUDED_FACE: f64 = 0.25;
/// A candidate scoring at least this is seen whole: it may occlude others.
const WHOLE_SCORE: f64 = 0.9;
/// See [`Recognizer::promote_better_seen`]: score margin…
const PAIR_MARGIN: f64 = 0.2;
/// …outline overlap (intersection over union)…
const PAIR_OVERLAP: f64 = 0.3;
/// …and the least fraction of the supported samples outside the better
/// one's outline that is evidence of the part's own.
const PAIR_OWN: f64 = 0.2;
/// A sample within this of the better one's outline lies on it, pixels.
const PAIR_EDGE_PX: f64 = 3.0;
/// A candidate scoring at least this is well seen: a hole of it beyond
/// another part's end is a neighbour's, laid end to end with that part…
const NEIGHBOUR_SCORE: f64 = 0.85;
/// …when their outlines overlap by less than this (intersection over union).
const NEIGHBOUR_OVERLAP: f64 = 0.4;
/// The face's material seen on at least this fraction of the face beyond a
/// shorter part's end shows the part running on (see [`shorter_end_inside`]).
const FACE_RUNS_ON: f64 = 0.3;
/// Farthest inward shift of an end contour, fraction of the line's length.
const MAX_END_SHIFT: f64 = 0.7;

/// An end is contradicted when at least this fraction of its extension is supported…
const END_EXTENSION_SUPPORTED: f64 = 0.5;
/// …while less than this fraction of its end contour is.
const END_CONTOUR_UNSUPPORTED: f64 = 0.3;

fn polygon_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    let mut a = 0.0;
    for i in 0..n {
        let (u, v) = (p[i], p[(i + 1) % n]);
        a += u[0] * v[1] - v[0] * u[1];
    }
    0.5 * a
}

fn prepare(part: &PartModel) -> Prepared {
    let prims = part.primitives();
    let mut samples = Vec::new();
    let mut extensions = Vec::new();
    let mut ends = Vec::new();
    let longest = prims.lines.iter().map(|l| l.length).fold(0.0, f64::max);
    // elongation: the longest line against the outline's extent across it
    let elongated = prims
        .lines
        .iter()
        .max_by(|a, b| a.length.total_cmp(&b.length))
        .is_some_and(|l| {
            let t = [
                (l.p1[0] - l.p0[0]) / l.length,
                (l.p1[1] - l.p0[1]) / l.length,
            ];
            let across = |p: &[f64; 2]| (p[0] - l.p0[0]) * t[1] - (p[1] - l.p0[1]) * t[0];
            let lo = part
                .outline
                .iter()
                .map(across)
                .fold(f64::INFINITY, f64::min);
            let hi = part
                .outline
                .iter()
                .map(across)
                .fold(f64::NEG_INFINITY, f64::max);
            hi > lo && l.length >= ELONGATED * (hi - lo)
        });
    let mut sides = Vec::new();
    for l in &prims.lines {
        let n = (l.length / SAMPLE_STEP).ceil().max(1.0) as usize;
        let t = [
            (l.p1[0] - l.p0[0]) / l.length,
            (l.p1[1] - l.p0[1]) / l.length,
        ];
        if elongated && l.length >= 0.6 * longest {
            let mid = [0.5 * (l.p0[0] + l.p1[0]), 0.5 * (l.p0[1] + l.p1[1])];
            let mut out = [t[1], -t[0]];
            if (part.center[0] - mid[0]) * out[0] + (part.center[1] - mid[1]) * out[1] > 0.0 {
                out = [-out[0], -out[1]];
            }
            sides.push(SideCheck {
                range: (samples.len(), samples.len() + n),
                step: l.length / n as f64,
                p0: l.p0,
                t,
                out,
            });
        }
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64 * l.length;
            samples.push(Sample {
                p: [l.p0[0] + s * t[0], l.p0[1] + s * t[1]],
                t,
            });
        }
        if l.length >= 0.4 * longest {
            let gap = (0.06 * l.length).max(3.0);
            let len = 0.3 * l.length;
            let m = (len / SAMPLE_STEP).ceil().max(1.0) as usize;
            for (e, out) in [(l.p1, t), (l.p0, [-t[0], -t[1]])] {
                let start = extensions.len();
                for i in 0..m {
                    let s = gap + (i as f64 + 0.5) / m as f64 * len;
                    extensions.push(Sample {
                        p: [e[0] + s * out[0], e[1] + s * out[1]],
                        t,
                    });
                }
                ends.push((start, extensions.len(), e, out, l.length, gap));
            }
        }
    }
    // the end contour at each long-line end: crosswise line samples within
    // a tenth of the line's length of where it stops (along it) and within
    // half the longest line across it
    let line_samples = samples.len();
    let ends = ends
        .into_iter()
        .map(|(a, b, e, out, len, gap)| {
            let end: Vec<usize> = (0..line_samples)
                .filter(|&k| {
                    let s = &samples[k];
                    let d = [s.p[0] - e[0], s.p[1] - e[1]];
                    let along = d[0] * out[0] + d[1] * out[1];
                    let across = (d[0] * out[1] - d[1] * out[0]).abs();
                    let cross = (s.t[0] * out[0] + s.t[1] * out[1]).abs() < 0.5;
                    cross
                        && along >= -0.1 * len
                        && along <= gap + 0.1 * len
                        && across <= 0.5 * longest
                })
                .collect();
            let beyond = beyond_end(&samples, &end, e, out, len);
            EndCheck {
                ext: (a, b),
                end,
                at: e,
                out,
                length: len,
                next_hole: next_hole(&prims, e, out),
                beyond,
            }
        })
        .collect();
    let mut holes = Vec::new();
    for c in &prims.conics {
        // a hole: its ring lies on the face, inside the outline and no other conic
        let ring: Vec<[f64; 2]> = (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 8.0;
                let r = HOLE_RING * c.size();
                [
                    c.ellipse.center[0] + r * a.cos(),
                    c.ellipse.center[1] + r * a.sin(),
                ]
            })
            .collect();
        let on_face = ring.iter().all(|&q| {
            inside_polygon(&part.outline, q)
                && prims.conics.iter().all(|o| {
                    let d = [q[0] - o.ellipse.center[0], q[1] - o.ellipse.center[1]];
                    (d[0] * d[0] + d[1] * d[1]).sqrt()
                        > o.ellipse.semi_axes[0].max(o.ellipse.semi_axes[1])
                })
        });
        let start = samples.len();
        let e = &c.ellipse;
        let (a, b) = (e.semi_axes[0], e.semi_axes[1]);
        let h = ((a - b) / (a + b)).powi(2);
        let perim =
            std::f64::consts::PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
        let n = ((perim / SAMPLE_STEP).ceil() as usize).max(12);
        let (s, co) = e.angle_rad.sin_cos();
        for i in 0..n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            let p = e.point_at(t);
            // derivative of point_at
            let (du, dv) = (-a * t.sin(), b * t.cos());
            let (tx, ty) = (co * du - s * dv, s * du + co * dv);
            let tn = (tx * tx + ty * ty).sqrt().max(1e-12);
            samples.push(Sample {
                p,
                t: [tx / tn, ty / tn],
            });
        }
        if on_face {
            holes.push(HoleRing {
                range: (start, samples.len()),
                ring,
            });
        }
    }
    let interior = interior_probes(part, &prims);
    Prepared {
        sides,
        line_samples,
        holes,
        prims,
        samples,
        extensions,
        ends,
        interior,
        outline_area: polygon_area(&part.outline).abs().max(1e-9),
        center: part.center,
    }
}

/// Two colours are of one material: both chromatic with hues within
/// [`SAME_HUE_DEG`] — and, when `lit` (the same light too), intensities
/// within [`SAME_INTENSITY`] — or both achromatic with intensities within
/// [`SAME_INTENSITY`]. A shadow falling across a coloured face keeps its
/// hue; what shows through a hole is another material or far darker.
fn same_material(face: &colour::ColourSample, hsv: (f64, f64, f64), lit: bool) -> bool {
    let (h, s, v) = hsv;
    let bright = (255.0 * v - face.intensity).abs() <= SAME_INTENSITY;
    if face.saturation >= colour::SATURATED {
        s >= 0.5 * face.saturation
            && colour::angle_diff_deg(h, face.hue_deg) <= SAME_HUE_DEG
            && (bright || !lit)
    } else {
        s < colour::SATURATED && bright
    }
}

/// Whether image point `q` lies inside `image` by a pixel's margin (where
/// its colour can be read with the pixel's neighbours).
fn in_image(image: &RgbImage, q: [f64; 2]) -> bool {
    q[0] >= 1.0
        && q[1] >= 1.0
        && q[0] <= image.width() as f64 - 2.0
        && q[1] <= image.height() as f64 - 2.0
}

/// How many of the image points `pts` (in view) show `face`'s material, in
/// any light ([`same_material`] with `lit` false).
fn count_same_material(image: &RgbImage, face: &colour::ColourSample, pts: &[[f64; 2]]) -> usize {
    pts.iter()
        .filter(|q| {
            let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
            same_material(face, colour::rgb_to_hsv(px), false)
        })
        .count()
}

/// Hue difference within which two chromatic colours are one material, degrees.
const SAME_HUE_DEG: f64 = 12.0;
/// Intensity difference (0–255) within which two achromatic colours are one material.
const SAME_INTENSITY: f64 = 20.0;

/// Whether the image shows the part's next hole beyond one of its ends whose
/// contour is unseen — as the material does, not as a fitted conic (which
/// [`hole_beyond_end`] looks for; texture or a weak wall often breaks the
/// hole's contour up): at the next hole's place ([`EndCheck::next_hole`],
/// not `hidden`), a ring around it shows the face's own material (the
/// interior probes' majority colour) while the hole's middle does not —
/// what lies under the part shows through. A part continuing there has a
/// hole there; a real end under an occluder shows the occluder's surface,
/// not a hole in the part's material.
fn next_hole_seen(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let in_view = |q: [f64; 2]| in_image(image, q);
    let material = |q: [f64; 2]| {
        let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
        colour::rgb_to_hsv(px)
    };
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().any(|e| {
        let Some((c, r)) = e.next_hole else {
            return false;
        };
        if e.end.len() < 3 {
            return false;
        }
        let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
        if seen as f64 >= END_CONTOUR_UNSUPPORTED * e.end.len() as f64 {
            return false;
        }
        // the face's material, measured once (lazily: most ends are seen)
        let face = *fc.get_or_insert_with(|| face_material(h, prep, image, hidden));
        let Some(face) = face else {
            return false;
        };
        // `r` is the hole's size (geometric mean of its semi-axes)
        let ring_at = |k: usize, f: f64| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            [c[0] + f * r * a.cos(), c[1] + f * r * a.sin()]
        };
        let (mut ring, mut ring_same) = (0usize, 0usize);
        for k in 0..8 {
            let Some(q) = proj(ring_at(k, HOLE_RING)) else {
                continue;
            };
            if !in_view(q) || hidden(q) {
                continue;
            }
            ring += 1;
            ring_same += usize::from(same_material(&face, material(q), false));
        }
        let (mut mid, mut mid_other) = (0usize, 0usize);
        for k in 0..5 {
            let p = if k == 0 {
                c
            } else {
                ring_at(2 * (k - 1), HOLE_MIDDLE)
            };
            let Some(q) = proj(p) else { continue };
            if !in_view(q) || hidden(q) {
                continue;
            }
            mid += 1;
            mid_other += usize::from(!same_material(&face, material(q), true));
        }
        ring >= 5
            && ring_same as f64 >= HOLE_RING_SAME * ring as f64
            && mid >= 3
            && mid_other as f64 >= HOLE_RING_SAME * mid as f64
    })
}

/// The majority colour of the part's face under `h`: its interior probes in
/// view and not `hidden` (at least [`MIN_FACE_PROBES`] of them).
fn face_material(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> Option<colour::ColourSample> {
    let proj = projector(h.matrix());
    let pts: Vec<[f64; 2]> = prep
        .interior
        .iter()
        .filter_map(|&p| proj(p))
        .filter(|&q| in_image(image, q) && !hidden(q))
        .collect();
    (pts.len() >= MIN_FACE_PROBES)
        .then(|| colour::measure(image, &pts))
        .flatten()
}

/// Where the face's own material runs on just beyond one of the part's
/// ends whose contour is unseen: the probes there in view and not `hidden`
/// ([`EndCheck::beyond`], image frame), when there are at least
/// [`BEYOND_SEEN`] of them and [`HOLE_RING_SAME`] of them show the face's
/// material. The part continues there — a shorter part taken at
/// the seen end of a longer one whose rest is hidden, or one placed a hole
/// off. An end under an occluder shows the occluder beyond it.
fn face_beyond_end(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> Option<Vec<[f64; 2]>> {
    let proj = projector(h.matrix());
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().find_map(|e| {
        if e.end.len() < 3 || e.beyond.is_empty() {
            return None;
        }
        let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
        if seen as f64 >= END_CONTOUR_UNSUPPORTED * e.end.len() as f64 {
            return None;
        }
        let pts: Vec<[f64; 2]> = e
            .beyond
            .iter()
            .filter_map(|&p| proj(p))
            .filter(|&q| in_image(image, q) && !hidden(q))
            .collect();
        if pts.len() < BEYOND_SEEN {
            return None;
        }
        // the face's material, measured once (lazily: most ends are seen)
        let face = (*fc.get_or_insert_with(|| face_material(h, prep, image, hidden)))?;
        let same = count_same_material(image, &face, &pts);
        (same as f64 >= HOLE_RING_SAME * pts.len() as f64).then_some(pts)
    })
}

/// A candidate lies inside a longer one ([`Recognizer::contradicted`]'s
/// face-beyond-end test) when the other's outline is larger by this factor
/// at least…
const LONGER_AREA: f64 = 1.15;
/// …holds this fraction of its outline's vertices at least (within twice
/// [`PAIR_EDGE_PX`] of it)…
const LONGER_INSIDE: f64 = 0.8;
/// …and scores at most this much less.
const LONGER_MARGIN: f64 = 0.15;

/// Probes beyond an end in view needed for [`face_beyond_end`].
const BEYOND_SEEN: usize = 4;

/// The probes of [`EndCheck::beyond`] for the end contour samples `end` of
/// the long line ending at `e` (outward `out`): a quarter and a half of the
/// end's width beyond its outermost sample, at the middle of the end and a
/// quarter of the width to either side.
fn beyond_end(
    samples: &[Sample],
    end: &[usize],
    e: [f64; 2],
    out: [f64; 2],
    length: f64,
) -> Vec<[f64; 2]> {
    if end.len() < 3 {
        return Vec::new();
    }
    let n = [out[1], -out[0]];
    let (mut tip, mut lo, mut hi) = (f64::MIN, f64::MAX, f64::MIN);
    for &k in end {
        let d = [samples[k].p[0] - e[0], samples[k].p[1] - e[1]];
        tip = tip.max(d[0] * out[0] + d[1] * out[1]);
        let across = d[0] * n[0] + d[1] * n[1];
        lo = lo.min(across);
        hi = hi.max(across);
    }
    let (w, mid) = (hi - lo, 0.5 * (hi + lo));
    if w <= 0.0 || length < ELONGATED * w {
        return Vec::new();
    }
    let mut probes = Vec::new();
    for along in [0.25, 0.5] {
        for across in [-0.3, -0.15, 0.0, 0.15, 0.3] {
            let a = tip + along * w;
            let c = mid + across * w;
            probes.push([e[0] + a * out[0] + c * n[0], e[1] + a * out[1] + c * n[1]]);
        }
    }
    probes
}

/// Ring probes around a predicted hole, in hole sizes from its centre.
const HOLE_RING: f64 = 1.7;
/// Probes of a predicted hole's middle, in hole sizes from its centre.
const HOLE_MIDDLE: f64 = 0.35;
/// Fraction of the ring showing the face's material, and of the middle not
/// showing it, for a hole to be seen.
const HOLE_RING_SAME: f64 = 0.75;

/// Whether the holes of `prep` seen under `h` (at least [`HOLE_SEEN`] of
/// their contour supported, `sample_hit`) are ringed by two materials: a
/// part is of one material, so a candidate whose seen holes lie in faces of
/// different colours — two holes of each at least — spans two parts (a
/// slat laid over the ends of two slats lying end to end). A ring counts
/// only when it is of one colour itself ([`HOLE_RING_SAME`] of its probes):
/// a ring crossed by an edge of an occluder or a shadow proves nothing.
fn two_materials(h: &Homography, prep: &Prepared, image: &RgbImage, sample_hit: &[bool]) -> bool {
    if prep.holes.len() < 4 {
        return false;
    }
    let proj = projector(h.matrix());
    let mut rings: Vec<colour::ColourSample> = Vec::new();
    for hole in &prep.holes {
        let (a, b) = hole.range;
        let seen = sample_hit[a..b].iter().filter(|&&x| x).count();
        if (seen as f64) < HOLE_SEEN * (b - a) as f64 {
            continue;
        }
        let pts: Vec<[f64; 2]> = hole
            .ring
            .iter()
            .filter_map(|&p| proj(p))
            .filter(|&q| in_image(image, q))
            .collect();
        if pts.len() < 6 {
            continue;
        }
        let Some(ring) = colour::measure(image, &pts) else {
            continue;
        };
        let alike = count_same_material(image, &ring, &pts);
        // chromatic rings only: a grey or white face half in shadow keeps
        // no hue to tell it by, only an intensity that the shadow changes
        if ring.saturation >= colour::SATURATED
            && (alike as f64) >= HOLE_RING_SAME * pts.len() as f64
        {
            rings.push(ring);
        }
    }
    let hsv = |c: &colour::ColourSample| (c.hue_deg, c.saturation, c.intensity / 255.0);
    let alike = |a: &colour::ColourSample, b: &colour::ColourSample| {
        same_material(a, hsv(b), false) || same_material(b, hsv(a), false)
    };
    // each material around two holes at least: one hole ringed otherwise
    // may be a hole of a part over this one, bolted through it
    let around = |a: &colour::ColourSample| rings.iter().filter(|b| alike(a, b)).count();
    rings.iter().enumerate().any(|(i, a)| {
        rings[i + 1..]
            .iter()
            .any(|b| !alike(a, b) && around(a) >= 2 && around(b) >= 2)
    })
}

/// A hole counts as seen when at least this fraction of its contour is supported.
const HOLE_SEEN: f64 = 0.7;

/// The next hole of the model's row of holes beyond the end at `e` with
/// outward direction `out`: the two holes nearest the end, if they are of
/// one size and lie along `out`, give the spacing; the next hole is the
/// nearest moved on by it. `None` for fewer than two holes.
fn next_hole(prims: &Primitives, e: [f64; 2], out: [f64; 2]) -> Option<([f64; 2], f64)> {
    let along =
        |c: &Conic| (c.ellipse.center[0] - e[0]) * out[0] + (c.ellipse.center[1] - e[1]) * out[1];
    let mut by: Vec<&Conic> = prims.conics.iter().collect();
    by.sort_by(|a, b| along(b).total_cmp(&along(a)));
    let (c1, c2) = (by.first()?, by.get(1)?);
    let v = [
        c1.ellipse.center[0] - c2.ellipse.center[0],
        c1.ellipse.center[1] - c2.ellipse.center[1],
    ];
    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
    let ratio = c1.size() / c2.size().max(1e-9);
    let in_line = v[0] * out[0] + v[1] * out[1] > 0.95 * n;
    (n > 0.0 && in_line && (0.9..=1.1).contains(&ratio)).then(|| {
        (
            [c1.ellipse.center[0] + v[0], c1.ellipse.center[1] + v[1]],
            c1.size(),
        )
    })
}

/// Clearance of an interior probe from the model's contours and outline,
/// reference pixels.
const INTERIOR_MARGIN: f64 = 4.0;
/// Spacing of the interior probes, reference pixels.
const INTERIOR_STEP: f64 = 3.0;

fn inside_polygon(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * d[0], a[1] + t * d[1]])
}

/// A grid of points on the part's top face: inside the outline, at least
/// [`INTERIOR_MARGIN`] from the outline, from every model line and outside
/// every model ellipse grown by the margin (a hole shows what lies beneath).
fn interior_probes(part: &PartModel, prims: &Primitives) -> Vec<[f64; 2]> {
    let o = &part.outline;
    if o.len() < 3 {
        return Vec::new();
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in o {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let mut out = Vec::new();
    let m = INTERIOR_MARGIN;
    let mut y = y0 + 0.5 * INTERIOR_STEP;
    while y < y1 {
        let mut x = x0 + 0.5 * INTERIOR_STEP;
        while x < x1 {
            let p = [x, y];
            x += INTERIOR_STEP;
            if !inside_polygon(o, p) {
                continue;
            }
            if (0..o.len()).any(|i| segment_distance(o[i], o[(i + 1) % o.len()], p) < m) {
                continue;
            }
            if prims
                .lines
                .iter()
                .any(|l| segment_distance(l.p0, l.p1, p) < m)
            {
                continue;
            }
            let near_conic = prims.conics.iter().any(|c| {
                let e = &c.ellipse;
                let (s, co) = e.angle_rad.sin_cos();
                let d = [p[0] - e.center[0], p[1] - e.center[1]];
                let u = (co * d[0] + s * d[1]) / (e.semi_axes[0] + m);
                let v = (-s * d[0] + co * d[1]) / (e.semi_axes[1] + m);
                u * u + v * v <= 1.0
            });
            if !near_conic {
                out.push(p);
            }
        }
        y += INTERIOR_STEP;
    }
    out
}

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
struct FeatureGrid {
    cell: f64,
    lines: Buckets,
    conics: Buckets,
    /// [`Segment::angle_rad`] of every image line (asked for every pair of
    /// a projected model line and an image line near it).
    line_angles: Vec<f64>,
}

impl FeatureGrid {
    fn new(prims: &Primitives) -> FeatureGrid {
        let cell = 32.0;
        let key = |p: [f64; 2]| ((p[0] / cell).floor() as i32, (p[1] / cell).floor() as i32);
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
        (
            (p[0] / self.cell).floor() as i32,
            (p[1] / self.cell).floor() as i32,
        )
    }

    fn conics_near(&self, p: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let (kx, ky) = self.key(p);
        for dy in -1..=1 {
            for dx in -1..=1 {
                out.extend_from_slice(self.conics.get((kx.wrapping_add(dx), ky.wrapping_add(dy))));
            }
        }
    }

    fn lines_along(&self, p0: [f64; 2], p1: [f64; 2], out: &mut Vec<u32>) {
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
    omap: OrientationMap,
    grid: FeatureGrid,
    image: Option<&'a RgbImage>,
}

impl<'a> ImageEvidence<'a> {
    pub(crate) fn new(
        image: Option<&'a RgbImage>,
        edges: &Edges,
        features: &Features,
        grouping: &super::GroupingParams,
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

/// A hypothesis: measured configuration `measured` queried in `order`
/// fired subrule `config` of part `part` with `credibility`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hypothesis {
    pub(crate) part: usize,
    pub(crate) config: usize,
    pub(crate) measured: usize,
    pub(crate) order: usize,
    pub(crate) credibility: f64,
}

/// A verified candidate.
#[derive(Debug, Clone)]
pub(crate) struct Candidate {
    pub(crate) part: usize,
    pub(crate) h: Homography,
    pub(crate) score: f64,
    pub(crate) credibility: f64,
    pub(crate) pixels: usize,
    pub(crate) center: [f64; 2],
}

/// Weight of a predicted but unsupported model contour sample against a
/// supported one in [`Candidate::gain_with_occlusion`].
pub const MISSING_WEIGHT: f64 = 0.5;

impl Candidate {
    /// Description gain: edge pixels explained, minus [`MISSING_WEIGHT`]
    /// times the (pixel-equivalent) model contour predicted but not seen —
    /// `pixels · (1 − w · (1/score − 1 − occluded/score))`, since `score` is
    /// the supported fraction of the model's contour — where the fraction
    /// `occluded` of the model's contour is unseen because another candidate
    /// seen whole (score ≥ 0.9) lies over it: that is explained by
    /// occlusion, not counted as missing.
    fn gain_with_occlusion(&self, occluded: f64) -> f64 {
        let s = self.score.max(1e-6);
        let missing = (1.0 / s - 1.0 - occluded / s).max(0.0);
        self.pixels as f64 * (1.0 - MISSING_WEIGHT * missing)
    }
}

/// A model base prepared for recognition: the invariant index and the
/// sampled contours of every part.
#[derive(Debug, Clone)]
pub struct Recognizer {
    model: ModelBase,
    index: RuleIndex,
    parts: Vec<Prepared>,
}

impl Recognizer {
    /// Prepares a model base (validated on load) for recognition.
    pub fn new(model: ModelBase) -> Recognizer {
        let index = RuleIndex::new(&model);
        let parts = model.parts.iter().map(prepare).collect();
        Recognizer {
            model,
            index,
            parts,
        }
    }

    /// The model base.
    pub fn model(&self) -> &ModelBase {
        &self.model
    }

    /// Recognises the known parts in an RGB image: edges, features,
    /// configurations, hypotheses, verification.
    pub fn recognize(&self, image: &RgbImage, params: &RecognitionParams) -> Result<Recognition> {
        check_image(image)?;
        let t0 = Instant::now();
        let edges = crate::edges::canny_rgb(image, &params.features.canny)
            .map_err(|e| RecognitionError::Stage(format!("edge detection: {e}")))?;
        let edges_ms = ms_since(t0);
        let t1 = Instant::now();
        let features = crate::features::extract_from_edges(&edges, &params.features)
            .map_err(|e| RecognitionError::Stage(format!("feature extraction: {e}")))?;
        let features_ms = ms_since(t1);
        let mut r = self.recognize_features(Some(image), &edges, &features, params);
        r.timings.edges_ms = edges_ms;
        r.timings.features_ms = features_ms;
        if params.keep_intermediate {
            r.edges = Some(edges);
            r.features = Some(features);
        }
        Ok(r)
    }

    /// Recognition from already extracted edges and features (the image, if
    /// given, is used for colour attributes).
    pub fn recognize_features(
        &self,
        image: Option<&RgbImage>,
        edges: &Edges,
        features: &Features,
        params: &RecognitionParams,
    ) -> Recognition {
        let t0 = Instant::now();
        let ev = ImageEvidence::new(image, edges, features, &params.grouping);
        let (hyps, evals) = self.hypotheses(&ev, params);
        let indexing_ms = ms_since(t0);
        let t1 = Instant::now();
        let mut trace = params.trace.then(Trace::default);
        let (cands, verified) = self.verify_traced(&ev, &hyps, params, trace.as_mut());
        let accepted = self.resolve_traced(&ev, cands, params, trace.as_mut());
        let detections = accepted.iter().map(|c| self.detection(c)).collect();
        let verification_ms = ms_since(t1);
        Recognition {
            detections,
            hypotheses: hyps.len(),
            rule_evaluations: evals,
            configurations: ev.measured.len(),
            verified,
            timings: super::StageTimings {
                edges_ms: 0.0,
                features_ms: 0.0,
                indexing_ms,
                verification_ms,
            },
            edges: None,
            features: None,
            trace,
        }
    }

    /// Diagnostics: the verification score of part `name` under
    /// `image_from_model` `h` (row-major) in `image`, and after refinement
    /// from it: `(score, refined score, refined homography)`; `None` for an
    /// unknown part or a singular `h`.
    pub fn score_pose(
        &self,
        image: &RgbImage,
        params: &RecognitionParams,
        name: &str,
        h: [f64; 9],
    ) -> Result<Option<(f64, f64, [f64; 9])>> {
        check_image(image)?;
        let Some(pi) = self.model.parts.iter().position(|p| p.name == name) else {
            return Ok(None);
        };
        let Ok(h) = Homography::new(Matrix3::from_row_slice(&h)) else {
            return Ok(None);
        };
        let edges = crate::edges::canny_rgb(image, &params.features.canny)
            .map_err(|e| RecognitionError::Stage(format!("edge detection: {e}")))?;
        let features = crate::features::extract_from_edges(&edges, &params.features)
            .map_err(|e| RecognitionError::Stage(format!("feature extraction: {e}")))?;
        let ev = ImageEvidence::new(Some(image), &edges, &features, &params.grouping);
        let mut scratch = Scratch::default();
        let (s0, _) = self.score(&h, pi, &ev, None, params, &mut scratch);
        let part = &self.model.parts[pi];
        let prep = &self.parts[pi];
        let r = refine(h, prep, &ev, &mut scratch, |h| {
            plausible(h, part, prep, params).is_some()
        });
        let (s1, _) = self.score(&r, pi, &ev, None, params, &mut scratch);
        Ok(Some((s0, s1, detection_of(part, &r, 0.0, 0.0).homography)))
    }

    /// Evaluates the rule base on every measured configuration in every
    /// query order (Eqs. 8–9 through the index). Returns the hypotheses
    /// (best first; those of the fallback kind, conic between two lines,
    /// after all others and only for conics no other configuration made a
    /// hypothesis of) and the number of subrule evaluations.
    pub(crate) fn hypotheses(
        &self,
        ev: &ImageEvidence<'_>,
        params: &RecognitionParams,
    ) -> (Vec<Hypothesis>, usize) {
        let all: Vec<usize> = (0..ev.measured.len()).collect();
        let (mut hyps, mut evals) = self.hypotheses_of(ev, params, &all);
        hyps.sort_by(|a, b| b.credibility.total_cmp(&a.credibility));
        let mut explained = vec![false; ev.prims.conics.len()];
        for h in &hyps {
            for &c in ev.measured[h.measured].configuration.conics() {
                explained[c] = true;
            }
        }
        let fallback: Vec<usize> = (0..ev.two_lines.len())
            .filter(|&i| {
                let conics = ev.two_lines[i].configuration.conics();
                !conics.iter().any(|&c| explained[c])
            })
            .map(|i| ev.measured.len() + i)
            .collect();
        let (mut more, e) = self.hypotheses_of(ev, params, &fallback);
        more.sort_by(|a, b| b.credibility.total_cmp(&a.credibility));
        hyps.extend(more);
        evals += e;
        (hyps, evals)
    }

    /// The hypotheses of the measured configurations numbered `which`
    /// (see [`ImageEvidence::measured_at`]).
    fn hypotheses_of(
        &self,
        ev: &ImageEvidence<'_>,
        params: &RecognitionParams,
        which: &[usize],
    ) -> (Vec<Hypothesis>, usize) {
        let mut hyps = Vec::new();
        let mut evals = 0usize;
        for &mi in which {
            let m = ev.measured_at(mi);
            let kind = m.configuration.kind();
            let n = kind.invariant_count();
            let mut colour_cache: Option<Option<colour::ColourSample>> = None;
            for o in 0..kind.orders() {
                let inv = reorder_invariants(kind, &m.invariants, o);
                for e in self.index.query(kind, &inv) {
                    evals += 1;
                    let mc = &self.model.parts[e.part].configurations[e.config];
                    let mut mu = mc.rule.evaluate_prefix(&inv[..n], params.inference);
                    if mu < params.credibility_threshold {
                        continue;
                    }
                    if params.use_colour && mc.has_colour() {
                        if let Some(img) = ev.image {
                            let c = colour_cache.get_or_insert_with(|| {
                                colour::measure(
                                    img,
                                    &colour::sample_points(&m.configuration, &ev.prims),
                                )
                            });
                            if let Some(c) = c {
                                let a = &mc.rule.antecedents[n];
                                let v = if a.variable == "hue" {
                                    c.hue_deg
                                } else {
                                    c.intensity
                                };
                                mu = if colour::same_kind(&a.variable, c) {
                                    mu.min(a.membership(v, params.inference))
                                } else {
                                    0.0
                                };
                            }
                        }
                    }
                    if mu >= params.credibility_threshold {
                        hyps.push(Hypothesis {
                            part: e.part,
                            config: e.config,
                            measured: mi,
                            order: o,
                            credibility: mu,
                        });
                    }
                }
            }
        }
        (hyps, evals)
    }

    /// Verifies hypotheses (skipping duplicates of an instance already
    /// verified); returns the candidates at or above the acceptance score
    /// and how many hypotheses were verified.
    pub(crate) fn verify(
        &self,
        ev: &ImageEvidence<'_>,
        hyps: &[Hypothesis],
        params: &RecognitionParams,
    ) -> (Vec<Candidate>, usize) {
        self.verify_traced(ev, hyps, params, None)
    }

    fn verify_traced(
        &self,
        ev: &ImageEvidence<'_>,
        hyps: &[Hypothesis],
        params: &RecognitionParams,
        mut trace: Option<&mut Trace>,
    ) -> (Vec<Candidate>, usize) {
        let mut note = |hy: &Hypothesis,
                        center: Option<[f64; 2]>,
                        score: f64,
                        outcome,
                        hm: Option<[f64; 9]>| {
            if let Some(t) = trace.as_deref_mut() {
                t.hypotheses.push(TracedHypothesis {
                    homography: hm,
                    part: self.model.parts[hy.part].name.clone(),
                    credibility: hy.credibility,
                    center: center.unwrap_or([f64::NAN; 2]),
                    score,
                    outcome,
                });
            }
        };
        let mut cands: Vec<Candidate> = Vec::new();
        let mut rejected: Vec<(usize, [f64; 2], f64)> = Vec::new();
        let mut verified = 0usize;
        let mut verified_poses: Vec<(usize, [f64; 2], Homography)> = Vec::new();
        let mut scratch = Scratch::default();
        for hy in hyps {
            let part = &self.model.parts[hy.part];
            let prep = &self.parts[hy.part];
            let mc = &part.configurations[hy.config];
            let measured = ev
                .measured_at(hy.measured)
                .configuration
                .reordered(hy.order);
            let Some(h0) = initial_homography(&prep.prims, &mc.configuration, &ev.prims, &measured)
            else {
                note(hy, None, f64::NAN, HypothesisOutcome::NoHomography, None);
                continue;
            };
            let Some(c0) = h0.apply_xy(part.center) else {
                note(hy, None, f64::NAN, HypothesisOutcome::Implausible, None);
                continue;
            };
            let Some(scale0) = plausible(&h0, part, prep, params) else {
                note(hy, Some(c0), f64::NAN, HypothesisOutcome::Implausible, None);
                continue;
            };
            let size0 = scale0 * prep.outline_area.sqrt();
            // a duplicate only when it would put the part where a candidate
            // already lies — not merely near it: a hypothesis shifted by one
            // hole must not shadow the correct one
            // (a candidate seen whole cannot be bettered: anything roughly in
            // its pose is a duplicate)
            let near_accepted = cands.iter().any(|c| {
                c.part == hy.part
                    && dist(c.center, c0) < 0.2 * size0
                    && pose_distance(&c.h, &h0, &part.outline)
                        < if c.score >= WHOLE_SCORE {
                            DUPLICATE_POSE_WHOLE
                        } else {
                            DUPLICATE_POSE
                        } * size0
            });
            let any_pose = rejected
                .iter()
                .filter(|r| r.0 == hy.part && dist(r.1, c0) < 0.1 * r.2.max(size0))
                .count();
            // a hypothesis in the pose of one verified already refines the same
            let seen_pose = verified_poses.iter().any(|(p, c, h)| {
                *p == hy.part
                    && dist(*c, c0) < 0.2 * size0
                    && pose_distance(h, &h0, &part.outline) < DUPLICATE_POSE * size0
            });
            if near_accepted || seen_pose || any_pose >= MAX_REJECTED_AROUND {
                note(hy, Some(c0), f64::NAN, HypothesisOutcome::Duplicate, None);
                continue;
            }
            verified += 1;
            verified_poses.push((hy.part, c0, h0));
            let h = refine(h0, prep, ev, &mut scratch, |h| {
                plausible(h, part, prep, params).is_some()
            });
            let (score, pixels) = self.score(&h, hy.part, ev, None, params, &mut scratch);
            let center = h.apply_xy(part.center).unwrap_or(c0);
            note(
                hy,
                Some(center),
                score,
                if score >= params.accept_score {
                    HypothesisOutcome::Candidate
                } else {
                    HypothesisOutcome::Rejected
                },
                params
                    .trace
                    .then(|| detection_of(part, &h, 0.0, 0.0).homography),
            );
            if score >= params.accept_score {
                // another hypothesis may land on an instance already found after refinement
                // (same centre is not enough: two slats crossing at their
                // middles share it)
                if let Some(c) = cands.iter_mut().find(|c| {
                    c.part == hy.part
                        && dist(c.center, center) < 0.2 * size0
                        && pose_distance(&c.h, &h, &part.outline) < DUPLICATE_POSE * size0
                }) {
                    if score > c.score {
                        c.h = h;
                        c.score = score;
                        c.pixels = pixels;
                        c.center = center;
                    }
                    c.credibility = c.credibility.max(hy.credibility);
                    continue;
                }
                cands.push(Candidate {
                    part: hy.part,
                    h,
                    score,
                    credibility: hy.credibility,
                    pixels,
                    center,
                });
            } else {
                rejected.push((hy.part, c0, size0));
            }
        }
        (cands, verified)
    }

    /// Greedy conflict resolution over shared edge evidence.
    fn resolve_traced(
        &self,
        ev: &ImageEvidence<'_>,
        cands: Vec<Candidate>,
        params: &RecognitionParams,
        mut trace: Option<&mut Trace>,
    ) -> Vec<Candidate> {
        // the candidate with the largest description gain first (see
        // `Candidate::gain_with_occlusion`): a part whose middle is covered explains both
        // its visible ends and wins over a shorter part laid over one of
        // them, while a longer part laid over a shorter one gains nothing
        // for the contour it predicts in vain
        // model contour predicted but unseen under another candidate seen
        // whole is explained by occlusion and not held against the gain
        let outlines: Vec<Option<Vec<[f64; 2]>>> = cands
            .iter()
            .map(|c| {
                (c.score >= WHOLE_SCORE)
                    .then(|| detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline)
            })
            .collect();
        let mut keyed: Vec<(f64, Candidate)> = cands
            .into_iter()
            .enumerate()
            .map(|(i, c)| {
                let prep = &self.parts[c.part];
                let unseen = unseen_samples(&c.h, prep, &ev.omap);
                let occluded = unseen
                    .iter()
                    .filter(|&&q| {
                        outlines.iter().enumerate().any(|(j, o)| {
                            j != i && o.as_ref().is_some_and(|poly| inside_polygon(poly, q))
                        })
                    })
                    .count();
                let occ = occluded as f64 / prep.samples.len().max(1) as f64;
                (c.gain_with_occlusion(occ), c)
            })
            .collect();
        keyed.sort_by(|(ga, a), (gb, b)| {
            gb.total_cmp(ga)
                .then(b.score.total_cmp(&a.score))
                .then(b.credibility.total_cmp(&a.credibility))
        });
        let mut cands: Vec<Candidate> = keyed.into_iter().map(|(_, c)| c).collect();
        self.promote_better_seen(ev, &mut cands);
        // the candidates scoring at least `min`, with their outlines
        let outlined = |min: f64| -> Vec<(usize, Vec<[f64; 2]>)> {
            cands
                .iter()
                .enumerate()
                .filter(|(_, c)| c.score >= min)
                .map(|(i, c)| {
                    (
                        i,
                        detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline,
                    )
                })
                .collect()
        };
        // parts seen whole may lie over others and explain their missing rest
        let whole = outlined(WHOLE_SCORE);
        // parts well seen may lie end to end with another and show their
        // holes beyond its end
        let neighbours = outlined(NEIGHBOUR_SCORE);
        // every candidate, for a longer one a candidate may lie inside
        let all: Vec<(usize, f64, Vec<[f64; 2]>)> = outlined(0.0)
            .into_iter()
            .map(|(i, o)| (i, cands[i].score, o))
            .collect();
        let mut claimed = vec![false; ev.omap.width * ev.omap.height];
        let mut out = Vec::new();
        let mut accepted_outlines: Vec<Vec<[f64; 2]>> = Vec::new();
        let mut accepted_parts: Vec<usize> = Vec::new();
        let mut scratch = Scratch::default();
        for (ci, mut c) in cands.into_iter().enumerate() {
            let (mut score, _) = self.score(&c.h, c.part, ev, Some(&claimed), params, &mut scratch);
            let mut rejected_by = None;
            if score >= params.accept_score {
                // one instance reported twice: the outlines of two detections
                // of one part cannot mostly overlap
                let outline = detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline;
                let duplicate = accepted_parts
                    .iter()
                    .zip(&accepted_outlines)
                    .any(|(&p, o)| p == c.part && outline_overlap(&outline, o) > DUPLICATE_OVERLAP);
                if duplicate {
                    rejected_by = Some("duplicate");
                }
            }
            if score >= params.accept_score && rejected_by.is_none() {
                rejected_by = self.contradicted(
                    &c,
                    ci,
                    ev,
                    &whole,
                    &neighbours,
                    &all,
                    &accepted_outlines,
                    &claimed,
                    params,
                    &mut scratch,
                );
            }
            if rejected_by.is_some() {
                score = 0.0;
            }
            if let Some(t) = trace.as_deref_mut() {
                t.candidates.push(TracedCandidate {
                    part: self.model.parts[c.part].name.clone(),
                    center: c.center,
                    score: c.score,
                    rescored: score,
                    accepted: score >= params.accept_score,
                    rejected_by: rejected_by.map(str::to_string),
                    homography: detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).homography,
                });
            }
            if score >= params.accept_score {
                for &p in &scratch.hits {
                    claimed[p as usize] = true;
                }
                c.score = score;
                accepted_outlines
                    .push(detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline);
                accepted_parts.push(c.part);
                out.push(c);
            }
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        out
    }

    /// Reorders candidates in resolution order: a candidate goes before an
    /// earlier one (not seen whole) that it shares most of its face with
    /// (outlines IoU ≥ [`PAIR_OVERLAP`]) when it scores at least
    /// [`PAIR_MARGIN`] more and the earlier one has hardly any evidence of
    /// its own beyond it (less than [`PAIR_OWN`] of its supported contour
    /// samples outside its outline): a longer part laid over a shorter one,
    /// its extra length only "explained" by what it would lie under, loses
    /// to the shorter one; a longer part whose rest shows beyond the
    /// occluder keeps its place.
    fn promote_better_seen(&self, ev: &ImageEvidence<'_>, cands: &mut Vec<Candidate>) {
        let outl: Vec<Vec<[f64; 2]>> = cands
            .iter()
            .map(|c| detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline)
            .collect();
        let own_beyond = |a: usize, b: usize| {
            let c = &cands[a];
            let prep = &self.parts[c.part];
            let hit = sample_support_unclaimed(&c.h, prep, &ev.omap, None);
            let (mut n, mut out) = (0usize, 0usize);
            for (s, _) in prep.samples.iter().zip(&hit).filter(|(_, &h)| h) {
                if let Some(q) = c.h.apply_xy(s.p) {
                    // contour on the other's outline (a shared side) is not beyond it
                    let poly = &outl[b];
                    let on_edge = (0..poly.len()).any(|j| {
                        segment_distance(poly[j], poly[(j + 1) % poly.len()], q) <= PAIR_EDGE_PX
                    });
                    n += 1;
                    out += usize::from(!on_edge && !inside_polygon(poly, q));
                }
            }
            out as f64 >= PAIR_OWN * n.max(1) as f64
        };
        let mut order: Vec<usize> = (0..cands.len()).collect();
        let mut i = 0;
        while i < order.len() {
            let a = order[i];
            let better = (i + 1..order.len()).find(|&k| {
                let b = order[k];
                cands[a].score < WHOLE_SCORE
                    && cands[b].score >= cands[a].score + PAIR_MARGIN
                    && outline_overlap(&outl[a], &outl[b]) >= PAIR_OVERLAP
                    && !own_beyond(a, b)
            });
            match better {
                Some(k) => {
                    let b = order.remove(k);
                    order.insert(i, b);
                }
                None => i += 1,
            }
        }
        let mut taken: Vec<Option<Candidate>> =
            std::mem::take(cands).into_iter().map(Some).collect();
        *cands = order
            .iter()
            .map(|&k| taken[k].take().expect("each candidate once"))
            .collect();
    }

    /// Whether candidate `c` (index `ci` in resolution order) is contradicted
    /// by the image: a shorter part's end inside it, a textured face, a long
    /// side ending in an unexplained unseen stretch, or its next hole seen
    /// beyond an unseen end (as a conic, or in the image's colours) — with what lies under the detections accepted
    /// so far (`accepted`) or under other candidates seen whole (`whole`)
    /// left out. Returns the test that contradicts it (for the trace).
    #[allow(clippy::too_many_arguments)]
    fn contradicted(
        &self,
        c: &Candidate,
        ci: usize,
        ev: &ImageEvidence<'_>,
        whole: &[(usize, Vec<[f64; 2]>)],
        neighbours: &[(usize, Vec<[f64; 2]>)],
        all: &[(usize, f64, Vec<[f64; 2]>)],
        accepted: &[Vec<[f64; 2]>],
        claimed: &[bool],
        params: &RecognitionParams,
        scratch: &mut Scratch,
    ) -> Option<&'static str> {
        if params.contradiction_weight <= 0.0 {
            return None;
        }
        let prep = &self.parts[c.part];
        let occluded = |q: [f64; 2]| {
            whole
                .iter()
                .any(|(i, poly)| *i != ci && inside_polygon(poly, q))
        };
        if shorter_part(&c.h, prep, &ev.omap, ev.image, &occluded) {
            return Some("shorter part");
        }
        // (two holes of each material: parts with fewer holes are spared
        // the support pass, and only the holes' samples are looked at)
        if let Some(img) = ev.image.filter(|_| prep.holes.len() >= 4) {
            let seen = hole_support(&c.h, prep, &ev.omap);
            if two_materials(&c.h, prep, img, &seen) {
                return Some("two materials");
            }
        }
        // contradicting evidence on the face and at the ends of the long
        // sides, with what lies over the part left out
        let hidden =
            |q: [f64; 2]| accepted.iter().any(|poly| inside_polygon(poly, q)) || occluded(q);
        if face_evidence(&c.h, prep, &ev.omap, &hidden).textured() {
            return Some("textured face");
        }
        if unexplained_side_end(&c.h, prep, &ev.omap, &hidden) {
            return Some("side end");
        }
        // the part's next hole seen beyond an unseen end — unless the part
        // is seen whole: then its contour is explained almost entirely, and a
        // hole there belongs to a neighbour laid end to end with it, not to
        // its own continuation (a shorter part inside a longer one, or one
        // placed a hole off, leaves an end and a hole unseen)
        if c.score >= WHOLE_SCORE {
            return None;
        }
        // an end contour seen only on edges a detection accepted already
        // explains (its own boundary, where it lies over the end) is no
        // end of this part's
        let hit = sample_support_unclaimed(&c.h, prep, &ev.omap, Some(claimed));
        let mut hole_seen = |hidden: &dyn Fn([f64; 2]) -> bool| {
            if hole_beyond_end(&c.h, prep, ev, &hit, hidden, &mut scratch.ids) {
                return Some("hole beyond end");
            }
            ev.image
                .is_some_and(|img| next_hole_seen(&c.h, prep, img, &hit, hidden))
                .then_some("hole seen in colour")
        };
        // the face running on past an unseen end, into a longer candidate
        // that explains this one nearly as well: the longer part is what is
        // seen, its rest hidden (this one would leave the face beyond its
        // end unexplained)
        if let Some(pts) = ev
            .image
            .and_then(|img| face_beyond_end(&c.h, prep, img, &hit, &hidden))
        {
            let outline = detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline;
            let area = polygon_area(&outline).abs();
            let within = |poly: &[[f64; 2]], q: [f64; 2]| {
                inside_polygon(poly, q)
                    || (0..poly.len()).any(|j| {
                        segment_distance(poly[j], poly[(j + 1) % poly.len()], q)
                            <= 2.0 * PAIR_EDGE_PX
                    })
            };
            let longer = all.iter().any(|(j, score, poly)| {
                *j != ci
                    && *score >= c.score - LONGER_MARGIN
                    && polygon_area(poly).abs() > LONGER_AREA * area
                    && pts.iter().all(|&q| inside_polygon(poly, q))
                    && outline.iter().filter(|&&q| within(poly, q)).count() as f64
                        >= LONGER_INSIDE * outline.len() as f64
            });
            if longer {
                return Some("face beyond end");
            }
        }
        let reason = hole_seen(&hidden)?;
        // the hole may be a neighbour's laid end to end with this part: a
        // part well seen whose outline does not overlap this one's (a longer
        // part this one lies inside, or one a hole off, overlaps it)
        let outline = detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline;
        let beside = beside(&outline, ci, neighbours);
        if beside.is_empty() {
            return Some(reason);
        }
        let hidden_or_beside =
            |q: [f64; 2]| hidden(q) || beside.iter().any(|poly| inside_polygon(poly, q));
        hole_seen(&hidden_or_beside)
    }

    /// Verification score of part `pi` under `h`; also the number of
    /// distinct supporting edge pixels (left in `scratch.hits`).
    fn score(
        &self,
        h: &Homography,
        pi: usize,
        ev: &ImageEvidence<'_>,
        claimed: Option<&[bool]>,
        params: &RecognitionParams,
        scratch: &mut Scratch,
    ) -> (f64, usize) {
        score_samples(
            h,
            &self.parts[pi],
            &ev.omap,
            claimed,
            params.contradiction_weight,
            params.accept_score,
            scratch,
        )
    }

    fn detection(&self, c: &Candidate) -> Detection {
        let part = &self.model.parts[c.part];
        detection_of(part, &c.h, c.credibility, c.score)
    }
}

/// Builds the detection record of `part` under `h`.
pub(crate) fn detection_of(
    part: &PartModel,
    h: &Homography,
    credibility: f64,
    score: f64,
) -> Detection {
    let center = h.apply_xy(part.center).unwrap_or(part.center);
    let a = part.axis_deg.to_radians();
    let tip = [
        part.center[0] + 10.0 * a.cos(),
        part.center[1] + 10.0 * a.sin(),
    ];
    let angle_deg = h
        .apply_xy(tip)
        .map(|t| (t[1] - center[1]).atan2(t[0] - center[0]).to_degrees())
        .unwrap_or(0.0);
    let m = h.matrix();
    let s = if m[(2, 2)].abs() > 1e-12 {
        m[(2, 2)]
    } else {
        1.0
    };
    let mut hm = [0.0; 9];
    for r in 0..3 {
        for k in 0..3 {
            hm[3 * r + k] = m[(r, k)] / s;
        }
    }
    let outline = part.outline.iter().filter_map(|&p| h.apply_xy(p)).collect();
    Detection {
        part: part.name.clone(),
        credibility,
        score,
        center,
        // the principal axis is a line, not a direction: its angle mod 180°
        angle_deg: {
            let a = (angle_deg + 90.0).rem_euclid(180.0) - 90.0;
            if a <= -90.0 {
                a + 180.0
            } else {
                a
            }
        },
        homography: hm,
        outline,
    }
}

#[derive(Default)]
struct Scratch {
    /// Distinct edge pixels supporting the last scored pose.
    hits: Vec<u32>,
    /// Per pixel: in `hits` (all false between scorings), so `hits` stays
    /// distinct without a sort.
    seen: Vec<bool>,
    ids: Vec<u32>,
    sample_hit: Vec<bool>,
    ext_hit: Vec<bool>,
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
fn projector(m: &Matrix3<f64>) -> impl Fn([f64; 2]) -> Option<[f64; 2]> + '_ {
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

fn score_samples(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    claimed: Option<&[bool]>,
    contradiction_weight: f64,
    accept_score: f64,
    scratch: &mut Scratch,
) -> (f64, usize) {
    let proj = projector(h.matrix());
    let at = |s: &Sample| -> Option<([f64; 2], u8)> {
        let a = proj(s.p)?;
        let b = proj([s.p[0] + s.t[0], s.p[1] + s.t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let check = |s: &Sample| -> Option<u32> {
        let (a, bin) = at(s)?;
        omap.support(a[0], a[1], bin, claimed)
    };
    scratch.hits.clear();
    scratch.seen.resize(omap.bins.len(), false);
    let mut supported = 0usize;
    scratch.sample_hit.clear();
    let n = prep.samples.len().max(1) as f64;
    // the score only falls from here (extensions subtract), so once even
    // every remaining sample supported could not reach `accept_score`, stop:
    // the hypothesis is rejected either way (the value returned is then an
    // upper bound below the threshold)
    let total = prep.samples.len();
    for (k, s) in prep.samples.iter().enumerate() {
        if ((supported + total - k) as f64) < accept_score * n {
            scratch.unmark_hits();
            return ((supported + total - k) as f64 / n, scratch.hits.len());
        }
        let projected = at(s);
        let hit =
            projected.is_some_and(|(a, bin)| omap.support(a[0], a[1], bin, claimed).is_some());
        scratch.sample_hit.push(hit);
        if let (true, Some((a, bin))) = (hit, projected) {
            supported += 1;
            // claim every compatible pixel around the sample
            omap.support_all(a[0], a[1], bin, &mut scratch.hits, &mut scratch.seen);
        }
    }
    let mut contradicted = 0usize;
    let mut end_contradicted = false;
    if contradiction_weight > 0.0 {
        scratch.ext_hit.clear();
        for s in &prep.extensions {
            let hit = check(s).is_some();
            scratch.ext_hit.push(hit);
            if hit {
                contradicted += 1;
            }
        }
        // an end whose contour is missing while the long sides run on past
        // it: the part continues there (a short slat inside a longer one).
        // An occluded end shows neither and is not held against the part.
        end_contradicted = prep.ends.iter().any(|e| {
            if e.end.is_empty() || e.ext.1 <= e.ext.0 {
                return false;
            }
            let ext = scratch.ext_hit[e.ext.0..e.ext.1]
                .iter()
                .filter(|&&h| h)
                .count() as f64
                / (e.ext.1 - e.ext.0) as f64;
            let end = e.end.iter().filter(|&&k| scratch.sample_hit[k]).count() as f64
                / e.end.len() as f64;
            ext >= END_EXTENSION_SUPPORTED && end < END_CONTOUR_UNSUPPORTED
        });
    }
    scratch.unmark_hits();
    let mut score = (supported as f64 - contradiction_weight * contradicted as f64) / n;
    if end_contradicted {
        score = score.min(0.0);
    }
    (score, scratch.hits.len())
}

/// The edges on the part's top face under a candidate's pose.
#[derive(Debug, Clone, Copy, Default)]
struct FaceEvidence {
    /// Interior probes in the image and not under another detection…
    probes: usize,
    /// …of which this many have an edge within one pixel.
    textured: usize,
}

/// A part's top face is plain: when more than this fraction of its interior
/// probes (not under another detection) has an edge within a pixel, the
/// "face" is texture (wood, cloth, clutter, a textured unknown object), not a
/// part. An occluder's boundary crossing the face touches far fewer.
const MAX_TEXTURED: f64 = 0.4;
/// The texture test needs at least this many probes.
const MIN_FACE_PROBES: usize = 20;

/// The edges on the top face of `prep` under `h`: its interior probes
/// ([`interior_probes`]) in the image, leaving out those for which
/// `hidden(q)` (under another detection), and how many of them have an
/// edge pixel within one pixel.
fn face_evidence(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> FaceEvidence {
    let proj = projector(h.matrix());
    let mut f = FaceEvidence::default();
    for &p in &prep.interior {
        let Some(q) = proj(p) else { continue };
        if q[0] < 1.0
            || q[1] < 1.0
            || q[0] > omap.width as f64 - 2.0
            || q[1] > omap.height as f64 - 2.0
            || hidden(q)
        {
            continue;
        }
        f.probes += 1;
        f.textured += usize::from(omap.any_edge(q[0], q[1]));
    }
    f
}

impl FaceEvidence {
    /// Whether the face is texture rather than a part's plain top face.
    fn textured(&self) -> bool {
        self.probes >= MIN_FACE_PROBES && self.textured as f64 > MAX_TEXTURED * self.probes as f64
    }
}

/// Whether an end of `prep` under `h` is unseen while the image shows the
/// part's next hole beyond it ([`EndCheck::next_hole`]: an image ellipse of
/// the projected size, within a third of it of the projected centre, not
/// `hidden` under another detection): the part is longer than the model
/// there (a 3-hole slat taken inside a longer one, or a slat placed one
/// hole off along itself). `sample_hit`: the model samples supported.
fn hole_beyond_end(
    h: &Homography,
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
    ids: &mut Vec<u32>,
) -> bool {
    prep.ends.iter().any(|e| {
        let Some((c, r)) = e.next_hole else {
            return false;
        };
        if e.end.len() < 3 {
            return false;
        }
        let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
        if seen as f64 >= END_CONTOUR_UNSUPPORTED * e.end.len() as f64 {
            return false;
        }
        let (Some(pc), Some(pa), Some(pb)) = (
            h.apply_xy(c),
            h.apply_xy([c[0] + r, c[1]]),
            h.apply_xy([c[0], c[1] + r]),
        ) else {
            return false;
        };
        if hidden(pc) {
            return false;
        }
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        ev.grid.conics_near(pc, ids);
        ids.iter().any(|&k| {
            let ic = &ev.prims.conics[k as usize];
            let ratio = ic.size() / size.max(1e-9);
            dist(ic.ellipse.center, pc) <= (0.35 * size).max(1.5) && (0.75..=1.33).contains(&ratio)
        })
    })
}

/// The model samples of `prep` under `h` that an edge supports (no claims).
#[cfg(test)]
fn sample_support(h: &Homography, prep: &Prepared, omap: &OrientationMap) -> Vec<bool> {
    sample_support_unclaimed(h, prep, omap, None)
}

/// The model samples of `prep` under `h` that an edge not in `claimed`
/// supports.
fn sample_support_unclaimed(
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
fn hole_support(h: &Homography, prep: &Prepared, omap: &OrientationMap) -> Vec<bool> {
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
        .is_some()
}

/// A stretch of a long side left unexplained counts when it holds at least
/// this fraction of the side's samples (and at least three).
const UNEXPLAINED_RUN: f64 = 0.15;

/// Whether an end of a long side of `prep` under `h` is missing without an
/// occluder to hide it. Walking from each end of the side inward to its
/// first supported sample, the samples there are hidden (`hidden(q)`: under
/// another detection, or off the image) or unseen. When at least
/// [`UNEXPLAINED_RUN`] of the side is unseen, something must explain it:
/// - the side goes from supported to hidden under another detection and then
///   on to unseen: the part would come out from under that detection into
///   plain view, and nothing covers it there — contradicted;
/// - the side goes from supported straight to unseen where an edge crosses
///   the part just inside its side but none shows just outside it: that is
///   a shorter part's end contour (an occluder's edge would run on across
///   the side, as in [`shorter_end_inside`]) — contradicted;
/// - otherwise (an occluder's edge crossing, or no edge at all: a weak
///   contour next to a stronger one) the end is not held against the part.
///
/// This is a short slat's sides with a detection or another slat next to
/// its end taken for a longer slat.
fn unexplained_side_end(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    #[derive(Clone, Copy, PartialEq)]
    enum Seen {
        Supported,
        Hidden,
        Unseen,
    }
    let proj = projector(h.matrix());
    let at = |p: [f64; 2], t: [f64; 2]| -> Option<([f64; 2], u8)> {
        let a = proj(p)?;
        let b = proj([p[0] + t[0], p[1] + t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let (w, hgt) = (omap.width as f64, omap.height as f64);
    let mut seen = Vec::new();
    for side in &prep.sides {
        seen.clear();
        for s in &prep.samples[side.range.0..side.range.1] {
            seen.push(match at(s.p, s.t) {
                None => Seen::Hidden,
                Some((q, _)) if q[0] < 2.0 || q[1] < 2.0 || q[0] > w - 3.0 || q[1] > hgt - 3.0 => {
                    Seen::Hidden
                }
                Some((q, _)) if hidden(q) => Seen::Hidden,
                Some((q, bin)) if omap.support(q[0], q[1], bin, None).is_some() => Seen::Supported,
                Some(_) => Seen::Unseen,
            });
        }
        let m = seen.len();
        let Some(first) = seen.iter().position(|&x| x == Seen::Supported) else {
            continue;
        };
        let last = seen
            .iter()
            .rposition(|&x| x == Seen::Supported)
            .unwrap_or(first);
        let need = (UNEXPLAINED_RUN * m as f64).max(3.0);
        // (run from the end, index of the supported sample, index next to it)
        for (run, inner, next) in [
            (&seen[..first], first, first.wrapping_sub(1)),
            (&seen[last + 1..], last, last + 1),
        ] {
            let unseen = run.iter().filter(|&&x| x == Seen::Unseen).count();
            if (unseen as f64) < need || next >= m {
                continue;
            }
            if seen[next] == Seen::Hidden {
                return true;
            }
            // the occluder's edge: just outside the side, near the transition
            let pos = (0.5 * (inner + next) as f64 + 0.5) * side.step;
            let tp = [side.p0[0] + pos * side.t[0], side.p0[1] + pos * side.t[1]];
            let crossing = |sign: f64| {
                [3.0, 6.0, 9.0]
                    .iter()
                    .filter(|&&r| {
                        [-6.0, -3.0, 0.0, 3.0, 6.0].iter().any(|&a: &f64| {
                            let p = [
                                tp[0] + sign * r * side.out[0] + a * side.t[0],
                                tp[1] + sign * r * side.out[1] + a * side.t[1],
                            ];
                            at(p, side.t).is_some_and(|(q, bin)| omap.crossing(q[0], q[1], bin))
                        })
                    })
                    .count()
                    >= 2
            };
            if crossing(-1.0) && !crossing(1.0) {
                return true;
            }
        }
    }
    false
}

/// The outlines of the well-seen candidates `neighbours` (index, outline)
/// other than candidate `ci` that lie beside `outline`, overlapping it by
/// less than [`NEIGHBOUR_OVERLAP`]: laid end to end with it, or over its end
/// (bolted through its last hole), but not a longer part it lies inside or
/// the same part placed a hole off, which share most of its face.
fn beside<'a>(
    outline: &[[f64; 2]],
    ci: usize,
    neighbours: &'a [(usize, Vec<[f64; 2]>)],
) -> Vec<&'a [[f64; 2]]> {
    neighbours
        .iter()
        .filter(|(i, poly)| *i != ci && outline_overlap(outline, poly) < NEIGHBOUR_OVERLAP)
        .map(|(_, poly)| poly.as_slice())
        .collect()
}

/// Two detections of one part whose outlines overlap by more than this
/// (intersection over union) are one instance reported twice.
const DUPLICATE_OVERLAP: f64 = 0.5;

/// Intersection over union of two image polygons, estimated on a grid of
/// 24 × 24 points over their common bounding box (0 when they do not meet).
fn outline_overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.len() < 3 || b.len() < 3 {
        return 0.0;
    }
    let bbox = |p: &[[f64; 2]]| {
        p.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |m, q| {
                [
                    m[0].min(q[0]),
                    m[1].min(q[1]),
                    m[2].max(q[0]),
                    m[3].max(q[1]),
                ]
            },
        )
    };
    let (ba, bb) = (bbox(a), bbox(b));
    if ba[2] < bb[0] || bb[2] < ba[0] || ba[3] < bb[1] || bb[3] < ba[1] {
        return 0.0;
    }
    let (x0, y0) = (ba[0].min(bb[0]), ba[1].min(bb[1]));
    let (x1, y1) = (ba[2].max(bb[2]), ba[3].max(bb[3]));
    const N: usize = 24;
    let (mut both, mut either) = (0usize, 0usize);
    for i in 0..N {
        for j in 0..N {
            let q = [
                x0 + (i as f64 + 0.5) / N as f64 * (x1 - x0),
                y0 + (j as f64 + 0.5) / N as f64 * (y1 - y0),
            ];
            let (ia, ib) = (inside_polygon(a, q), inside_polygon(b, q));
            both += usize::from(ia && ib);
            either += usize::from(ia || ib);
        }
    }
    if either == 0 {
        0.0
    } else {
        both as f64 / either as f64
    }
}

/// After this many rejected hypotheses of a part around one place, in any
/// poses, further ones there are skipped.
const MAX_REJECTED_AROUND: usize = 3;

/// A hypothesis whose initial pose puts every outline vertex within this
/// fraction of the part's size of an accepted candidate's is its duplicate.
const DUPLICATE_POSE: f64 = 0.2;
/// …or within this of a candidate seen whole's (it cannot be bettered, so
/// anything roughly in its pose is a duplicate — but not a part crossing it
/// at its middle).
const DUPLICATE_POSE_WHOLE: f64 = 1.0;

/// Largest distance between the images of the outline vertices under `a` and
/// under `b`, pixels (infinite when a vertex cannot be mapped).
fn pose_distance(a: &Homography, b: &Homography, outline: &[[f64; 2]]) -> f64 {
    outline
        .iter()
        .map(|&p| match (a.apply_xy(p), b.apply_xy(p)) {
            (Some(u), Some(v)) => dist(u, v),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Image positions of the model contour samples of `prep` under `h` that no
/// edge supports.
fn unseen_samples(h: &Homography, prep: &Prepared, omap: &OrientationMap) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for s in &prep.samples {
        let (Some(a), Some(b)) = (
            h.apply_xy(s.p),
            h.apply_xy([s.p[0] + s.t[0], s.p[1] + s.t[1]]),
        ) else {
            continue;
        };
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        if omap
            .support(a[0], a[1], orientation_bin(normal), None)
            .is_none()
        {
            out.push(a);
        }
    }
    out
}

/// Whether the image shows part `prep` under `h` ending earlier than the
/// model at one of its ends ([`shorter_end_inside`]); `occluded(q)`: image
/// point `q` lies under another part found whole.
fn shorter_part(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    image: Option<&RgbImage>,
    occluded: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let at = |p: [f64; 2], t: [f64; 2]| -> Option<([f64; 2], u8)> {
        let a = proj(p)?;
        let b = proj([p[0] + t[0], p[1] + t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let supported_at = |p: [f64; 2], t: [f64; 2]| {
        at(p, t).is_some_and(|(a, bin)| omap.support(a[0], a[1], bin, None).is_some())
    };
    // the shifted end contour crosses the part nearly square, so an
    // occluder's boundary supporting it crosses the sides steeply too
    let crossing_at = |p: [f64; 2], t: [f64; 2]| {
        at(p, t).is_some_and(|(a, bin)| omap.crossing_steep(a[0], a[1], bin))
    };
    let hit: Vec<bool> = prep
        .samples
        .iter()
        .map(|s| supported_at(s.p, s.t))
        .collect();
    prep.ends.iter().any(|e| {
        shorter_end_inside(
            e,
            prep,
            &hit,
            &supported_at,
            &crossing_at,
            &proj,
            image,
            occluded,
        )
    })
}

/// Whether, at end `e`, the image shows the part ending *earlier*: the
/// predicted end contour is not seen, but the same contour shifted inward
/// along the line is (at least [`SHIFTED_END_SUPPORTED`] of it), it is no
/// occluder's edge — one crossing the part continues beyond both its sides,
/// or beyond one side when just past the shifted end lies another part found
/// whole (`occluded`) — and the model's holes between there and the
/// predicted end are mostly unsupported, and the face's material (measured
/// on the face kept, `image`) shows on less than [`FACE_RUNS_ON`] of the
/// face beyond. That is a shorter part's end
/// (a 5-hole slat taken for a 7-hole one whose rest lies off the image or
/// in a plain region), not an occlusion. `supported_at(p, t)`: an edge at
/// model point `p` agreeing with tangent `t`; `crossing_at(p, t)`: an edge
/// there crossing `t` at 45° or more (texture running roughly along the
/// part — wood grain — is no occluder's boundary).
#[allow(clippy::too_many_arguments)]
fn shorter_end_inside(
    e: &EndCheck,
    prep: &Prepared,
    sample_hit: &[bool],
    supported_at: &dyn Fn([f64; 2], [f64; 2]) -> bool,
    crossing_at: &dyn Fn([f64; 2], [f64; 2]) -> bool,
    at_image: &dyn Fn([f64; 2]) -> Option<[f64; 2]>,
    image: Option<&RgbImage>,
    occluded: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    if e.end.len() < 3 {
        return false;
    }
    let frac = |k: usize, n: usize| k as f64 / n.max(1) as f64;
    // the end is seen where predicted: nothing to explain
    let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
    if frac(seen, e.end.len()) >= END_CONTOUR_UNSUPPORTED {
        return false;
    }
    // the end contour's extent across the line (its two extreme samples)
    let across = |p: [f64; 2]| (p[0] - e.at[0]) * e.out[1] - (p[1] - e.at[1]) * e.out[0];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &k in &e.end {
        let a = across(prep.samples[k].p);
        lo = lo.min(a);
        hi = hi.max(a);
    }
    let width = hi - lo;
    if width <= 0.0 || e.length < ELONGATED * width {
        return false;
    }
    // the crosswise direction (unit, from `lo` to `hi`)
    let cross = [e.out[1], -e.out[0]];
    let along_in = |p: [f64; 2]| -((p[0] - e.at[0]) * e.out[0] + (p[1] - e.at[1]) * e.out[1]);
    let mut d = 2.0 * SAMPLE_STEP + 0.1 * e.length;
    while d <= MAX_END_SHIFT * e.length {
        let shift = [-d * e.out[0], -d * e.out[1]];
        let at = |p: [f64; 2]| [p[0] + shift[0], p[1] + shift[1]];
        let hits = e
            .end
            .iter()
            .filter(|&&k| {
                let s = &prep.samples[k];
                supported_at(at(s.p), s.t)
            })
            .count();
        if frac(hits, e.end.len()) >= SHIFTED_END_SUPPORTED {
            // does the edge continue outside the part? an occluder's edge
            // crossing it shows just beyond either side, near where the
            // shifted end lies (any edge not parallel to the part's sides)
            let mid = at([
                e.at[0] + 0.5 * (lo + hi) * cross[0],
                e.at[1] + 0.5 * (lo + hi) * cross[1],
            ]);
            let outside = |sign: f64| {
                let radii = [3.0, 6.0, 9.0];
                radii
                    .iter()
                    .filter(|&&r| {
                        let r = 0.5 * width + r;
                        [-6.0, -3.0, 0.0, 3.0, 6.0].iter().any(|&a: &f64| {
                            crossing_at(
                                [
                                    mid[0] + sign * r * cross[0] + a * e.out[0],
                                    mid[1] + sign * r * cross[1] + a * e.out[1],
                                ],
                                e.out,
                            )
                        })
                    })
                    .count()
                    >= 2
            };
            // an occluder lying over the part crosses it: its edge shows
            // beyond both sides, or beyond one (its corner over the part)
            // when the shifted end is the boundary of a part found whole; an
            // edge beyond one side only with nothing found whole past the
            // end is more likely a part's boundary running under this one
            // near its real end
            let (plus, minus) = (outside(1.0), outside(-1.0));
            let under_whole = || {
                [3.0, 6.0].iter().any(|&a: &f64| {
                    at_image([mid[0] + a * e.out[0], mid[1] + a * e.out[1]]).is_some_and(occluded)
                })
            };
            let occluder_edge = (plus && minus) || ((plus || minus) && under_whole());
            if !occluder_edge {
                // the model's conic samples (holes) between the shifted and
                // the predicted end: a longer part visible there shows them
                let (mut n, mut k) = (0usize, 0usize);
                let conics = prep.samples.iter().zip(sample_hit).skip(prep.line_samples);
                for (s, &hit) in conics {
                    let a = along_in(s.p);
                    if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                        n += 1;
                        k += usize::from(hit);
                    }
                }
                // and the face there is not under another part found whole
                // (a fully seen part lying over it explains the missing rest)
                let (mut probes, mut covered) = (0usize, 0usize);
                for &p in &prep.interior {
                    let a = along_in(p);
                    if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                        if let Some(q) = at_image(p) {
                            probes += 1;
                            covered += usize::from(occluded(q));
                        }
                    }
                }
                let explained = covered as f64 > OCCLUDED_FACE * probes as f64;
                // nor does the face's material show on past the shifted end
                // (the part running on under an occluder crossing it; a
                // side's edge would not do: wood grain runs along parts)
                let face_runs_on = || {
                    image.is_some_and(|img| {
                        let in_view = |q: &[f64; 2]| in_image(img, *q);
                        let (mut kept, mut beyond) = (Vec::new(), Vec::new());
                        for &p in &prep.interior {
                            let a = along_in(p);
                            let Some(q) = at_image(p).filter(in_view) else {
                                continue;
                            };
                            if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                                beyond.push(q);
                            } else if a > d + 2.0 * SAMPLE_STEP {
                                kept.push(q);
                            }
                        }
                        let Some(face) = (kept.len() >= MIN_FACE_PROBES)
                            .then(|| colour::measure(img, &kept))
                            .flatten()
                        else {
                            return false;
                        };
                        let same = count_same_material(img, &face, &beyond);
                        beyond.len() >= MIN_FACE_PROBES
                            && same as f64 >= FACE_RUNS_ON * beyond.len() as f64
                    })
                };
                if frac(k, n) < END_CONTOUR_UNSUPPORTED && !explained && !face_runs_on() {
                    return true;
                }
            }
        }
        d += SAMPLE_STEP;
    }
    false
}

/// Largest ratio of the two principal scales of a plausible
/// `image_from_model` at any outline vertex: a plane seen up to ~80° from its
/// normal (1/cos 80° ≈ 5.8). Beyond it the map is (nearly) degenerate —
/// squeezing the part onto a line, where one straight edge would "support"
/// every projected contour sample.
pub const MAX_ANISOTROPY: f64 = 6.0;

/// Whether `h` can be a view of the part: it keeps the part in front
/// ([`Homography::keeps_front`]) and keeps its orientation (the top face is
/// seen from above, never mirrored), its area scale lies in
/// [`RecognitionParams::scale_range`] and it is nowhere on the outline more
/// anisotropic than [`MAX_ANISOTROPY`]. Returns the area scale.
fn plausible(
    h: &Homography,
    part: &PartModel,
    prep: &Prepared,
    params: &RecognitionParams,
) -> Option<f64> {
    if !h.keeps_front(&part.outline) {
        return None;
    }
    let scale = projected_scale(h, part, prep);
    if !(scale.is_finite() && scale >= params.scale_range.0 && scale <= params.scale_range.1) {
        return None;
    }
    let m = h.matrix();
    for p in &part.outline {
        let w = m[(2, 0)] * p[0] + m[(2, 1)] * p[1] + m[(2, 2)];
        let x = (m[(0, 0)] * p[0] + m[(0, 1)] * p[1] + m[(0, 2)]) / w;
        let y = (m[(1, 0)] * p[0] + m[(1, 1)] * p[1] + m[(1, 2)]) / w;
        // Jacobian of the projective map at p (up to the common factor 1/w)
        let (a, b) = (m[(0, 0)] - x * m[(2, 0)], m[(0, 1)] - x * m[(2, 1)]);
        let (c, d) = (m[(1, 0)] - y * m[(2, 0)], m[(1, 1)] - y * m[(2, 1)]);
        // singular values of [[a, b], [c, d]]: σ² = (t ± √(t² − 4δ²)) / 2
        let t = a * a + b * b + c * c + d * d;
        let det = a * d - b * c;
        // the top face is seen from above: the map keeps the orientation
        if det <= 0.0 {
            return None;
        }
        let disc = (t * t - 4.0 * det * det).max(0.0).sqrt();
        let (s_max2, s_min2) = (0.5 * (t + disc), 0.5 * (t - disc));
        if !(s_min2 > 0.0 && s_max2 <= MAX_ANISOTROPY * MAX_ANISOTROPY * s_min2) {
            return None;
        }
    }
    Some(scale)
}

/// Area scale of `h` over the part's outline (projected area / model area), square-rooted.
fn projected_scale(h: &Homography, part: &PartModel, prep: &Prepared) -> f64 {
    let pts: Vec<[f64; 2]> = part.outline.iter().filter_map(|&p| h.apply_xy(p)).collect();
    if pts.len() != part.outline.len() {
        return f64::NAN;
    }
    (polygon_area(&pts).abs() / prep.outline_area).sqrt()
}

/// `image_from_model` from a configuration correspondence.
pub(crate) fn initial_homography(
    model: &Primitives,
    model_cfg: &Configuration,
    image: &Primitives,
    image_cfg: &Configuration,
) -> Option<Homography> {
    match (model_cfg, image_cfg) {
        (
            Configuration::ConicThreeLines {
                conic: mc,
                lines: ml,
            },
            Configuration::ConicThreeLines {
                conic: ic,
                lines: il,
            },
        ) => {
            let ms = [
                model.lines[ml[0]].line,
                model.lines[ml[1]].line,
                model.lines[ml[2]].line,
            ];
            let is = [
                image.lines[il[0]].line,
                image.lines[il[1]].line,
                image.lines[il[2]].line,
            ];
            Homography::from_conic_and_lines(
                &model.conics[*mc].conic,
                &ms,
                &image.conics[*ic].conic,
                &is,
            )
            .ok()
        }
        (Configuration::ConicPair { conics: mcs }, Configuration::ConicPair { conics: ics }) => {
            affine_from_conic_pair(
                (&model.conics[mcs[0]], &model.conics[mcs[1]]),
                (&image.conics[ics[0]], &image.conics[ics[1]]),
            )
        }
        (
            Configuration::ConicTwoLines {
                conic: mc,
                lines: ml,
            },
            Configuration::ConicTwoLines {
                conic: ic,
                lines: il,
            },
        ) => affine_from_conic_two_lines(
            (
                &model.conics[*mc],
                [&model.lines[ml[0]], &model.lines[ml[1]]],
            ),
            (
                &image.conics[*ic],
                [&image.lines[il[0]], &image.lines[il[1]]],
            ),
        ),
        _ => None,
    }
}

/// Shape matrix `S` of an ellipse: `(x − c)ᵀ S (x − c) = 1`.
fn shape(c: &Conic) -> nalgebra::Matrix2<f64> {
    let e = &c.ellipse;
    let (s, co) = e.angle_rad.sin_cos();
    let r = nalgebra::Matrix2::new(co, -s, s, co);
    let d = nalgebra::Matrix2::new(
        1.0 / (e.semi_axes[0] * e.semi_axes[0]),
        0.0,
        0.0,
        1.0 / (e.semi_axes[1] * e.semi_axes[1]),
    );
    r * d * r.transpose()
}

fn conjugate(s: &nalgebra::Matrix2<f64>, u: nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
    let su = s * u;
    let v = nalgebra::Vector2::new(-su[1], su[0]);
    v / v.norm()
}

fn rho(s: &nalgebra::Matrix2<f64>, u: nalgebra::Vector2<f64>) -> f64 {
    1.0 / u.dot(&(s * u)).sqrt()
}

/// The homography `x ↦ a·x + t`, or `None` when `a` is singular.
fn affine_homography(a: &nalgebra::Matrix2<f64>, t: &nalgebra::Vector2<f64>) -> Option<Homography> {
    let h = Matrix3::new(
        a[(0, 0)],
        a[(0, 1)],
        t[0],
        a[(1, 0)],
        a[(1, 1)],
        t[1],
        0.0,
        0.0,
        1.0,
    );
    Homography::new(h).ok()
}

/// Affine `image_from_model` from a conic pair correspondence (see module docs).
fn affine_from_conic_pair(model: (&Conic, &Conic), image: (&Conic, &Conic)) -> Option<Homography> {
    use nalgebra::{Matrix2, Vector2};
    let v2 = |p: [f64; 2]| Vector2::new(p[0], p[1]);
    let (m1, m2) = (v2(model.0.ellipse.center), v2(model.1.ellipse.center));
    let (i1, i2) = (v2(image.0.ellipse.center), v2(image.1.ellipse.center));
    let (dm, di) = (m2 - m1, i2 - i1);
    let nested_m = dm.norm() < 0.5 * model.0.ellipse.semi_axes[1].min(model.1.ellipse.semi_axes[1]);
    let nested_i = di.norm() < 0.5 * image.0.ellipse.semi_axes[1].min(image.1.ellipse.semi_axes[1]);
    // the larger conic of the pair gives the shape
    let big = usize::from(model.1.size() > model.0.size());
    let (mb, ib) = if big == 0 {
        (model.0, image.0)
    } else {
        (model.1, image.1)
    };
    let (sm, si) = (shape(mb), shape(ib));
    let (um, ui, su) = if nested_m || nested_i {
        if nested_m != nested_i {
            return None;
        }
        let am = mb.ellipse.angle_rad;
        let ai = ib.ellipse.angle_rad;
        let um = Vector2::new(am.cos(), am.sin());
        let ui = Vector2::new(ai.cos(), ai.sin());
        (um, ui, rho(&si, ui) / rho(&sm, um))
    } else {
        (dm / dm.norm(), di / di.norm(), di.norm() / dm.norm())
    };
    let vm = conjugate(&sm, um);
    let mut vi = conjugate(&si, ui);
    let cross = |a: Vector2<f64>, b: Vector2<f64>| a[0] * b[1] - a[1] * b[0];
    if cross(um, vm).signum() != cross(ui, vi).signum() {
        vi = -vi;
    }
    let sv = rho(&si, vi) / rho(&sm, vm);
    let src = Matrix2::from_columns(&[um, vm]);
    let dst = Matrix2::from_columns(&[ui * su, vi * sv]);
    let a = dst * src.try_inverse()?;
    let t = 0.5 * (i1 + i2) - a * (0.5 * (m1 + m2));
    affine_homography(&a, &t)
}

/// Affine `image_from_model` from a conic between two lines: in the frames
/// where each conic is the unit circle (`y = D^½ Rᵀ (x − c)`), the model's
/// frame is turned so that the direction from its first line's side to its
/// second's (the difference of the unit vectors from the centre towards
/// each line) meets the image's. Orientation is kept; `None` when the lines
/// do not lie on opposite sides of the conic.
fn affine_from_conic_two_lines(
    model: (&Conic, [&Segment; 2]),
    image: (&Conic, [&Segment; 2]),
) -> Option<Homography> {
    use nalgebra::{Matrix2, Vector2};
    // y = U (x − c) with U = D^½ Rᵀ; returns U, U⁻¹ and the unit direction across the lines in y
    type Frame = (Matrix2<f64>, Matrix2<f64>, Vector2<f64>);
    let frame = |c: &Conic, ls: [&Segment; 2]| -> Option<Frame> {
        let e = &c.ellipse;
        let (s, co) = e.angle_rad.sin_cos();
        let r = Matrix2::new(co, -s, s, co);
        let (a, b) = (e.semi_axes[0], e.semi_axes[1]);
        let u = Matrix2::new(1.0 / a, 0.0, 0.0, 1.0 / b) * r.transpose();
        let u_inv = r * Matrix2::new(a, 0.0, 0.0, b);
        let centre = Vector2::new(e.center[0], e.center[1]);
        // a line n·x + d = 0 is n'·y + d' = 0 with n' = U⁻ᵀn, d' = n·c + d
        let toward = |l: &Segment| -> Option<Vector2<f64>> {
            let n = Vector2::new(l.line[0], l.line[1]);
            let d = n.dot(&centre) + l.line[2];
            let n2 = u_inv.transpose() * n;
            let len = n2.norm();
            (len > 1e-12 && d.abs() > 1e-12).then(|| -d.signum() * n2 / len)
        };
        let (f1, f2) = (toward(ls[0])?, toward(ls[1])?);
        // opposite sides: the two directions point (roughly) away from each other
        if f1.dot(&f2) >= 0.0 {
            return None;
        }
        let across = f2 - f1;
        Some((u, u_inv, across / across.norm()))
    };
    let (um, _, am) = frame(model.0, model.1)?;
    let (_, ui_inv, ai) = frame(image.0, image.1)?;
    let angle = ai[1].atan2(ai[0]) - am[1].atan2(am[0]);
    let (s, c) = angle.sin_cos();
    let a = ui_inv * Matrix2::new(c, -s, s, c) * um;
    let (cm, ci) = (model.0.ellipse.center, image.0.ellipse.center);
    let t = Vector2::new(ci[0], ci[1]) - a * Vector2::new(cm[0], cm[1]);
    affine_homography(&a, &t)
}

/// Re-estimates `h` from model features matched to nearby image features.
/// Each round's estimate must stay `plausible`, or refinement stops at the
/// previous one.
fn refine(
    h0: Homography,
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    scratch: &mut Scratch,
    plausible: impl Fn(&Homography) -> bool,
) -> Homography {
    let mut h = h0;
    for (tol_px, tol_deg) in [(6.0, 10.0), (4.0, 6.0), (3.0, 4.0)] {
        let Some(next) = refine_once(&h, prep, ev, tol_px, tol_deg, scratch) else {
            break;
        };
        if !plausible(&next) {
            break;
        }
        h = next;
    }
    h
}

/// A matched line gives a pole of a matched conic for refinement when its
/// distance from the conic's centre is between these many semi-major axes
/// (nearer, the pole runs off towards infinity and is ill-conditioned;
/// farther, it falls onto the centre and adds nothing).
const POLE_NEAR: f64 = 1.2;
const POLE_FAR: f64 = 4.0;
/// Matched lines all within this angle of each other leave the pose
/// degenerate (see [`refine_once`]).
const PARALLEL_DEG: f64 = 20.0;

/// One round of refinement: the model matched under `h`, and `h`
/// re-estimated from the matches (conic centres and lines) by the mixed
/// point/line DLT. When every matched line is nearly parallel — a slat
/// seen without its end lines — the hole centres, collinear on the axis,
/// and the sides, parallel to it, leave a shear along the axis free (an
/// elation with the axis as its axis: the DLT's solution is then noise,
/// often implausible, and refinement stopped at the initial pose); the
/// poles of the matched lines with respect to the matched conics
/// (covariant, as in the initial pose) lie off the axis and fix it.
fn refine_once(
    h: &Homography,
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    tol_px: f64,
    tol_deg: f64,
    scratch: &mut Scratch,
) -> Option<Homography> {
    let inside = h.apply_xy(prep.center);
    let (cm, lm) = match_model_with(h, &prep.prims, inside, ev, tol_px, tol_deg, scratch);
    let mut points: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
    let mut lines: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
    for (k, m) in cm.iter().enumerate() {
        if let Some(i) = m {
            let p = prep.prims.conics[k].ellipse.center;
            let q = ev.prims.conics[*i].ellipse.center;
            points.push((Vector3::new(p[0], p[1], 1.0), Vector3::new(q[0], q[1], 1.0)));
        }
    }
    for (k, m) in lm.iter().enumerate() {
        if let Some(i) = m {
            lines.push((prep.prims.lines[k].line, ev.prims.lines[*i].line));
        }
    }
    if points.len() + lines.len() < 5 {
        return None;
    }
    let matched: Vec<usize> = (0..lm.len()).filter(|&k| lm[k].is_some()).collect();
    let turn = |k: usize| {
        let d = (prep.prims.lines[k].angle_rad() - prep.prims.lines[matched[0]].angle_rad())
            .rem_euclid(std::f64::consts::PI);
        d.min(std::f64::consts::PI - d)
    };
    if matched.iter().all(|&k| turn(k) < PARALLEL_DEG.to_radians()) {
        for (k, m) in cm.iter().enumerate() {
            let Some(i) = *m else { continue };
            let (mc, ic) = (&prep.prims.conics[k], &ev.prims.conics[i]);
            let a = mc.ellipse.semi_axes[0].max(mc.ellipse.semi_axes[1]);
            let c = mc.ellipse.center;
            for &j in &matched {
                let l = &prep.prims.lines[j].line;
                let d = (l[0] * c[0] + l[1] * c[1] + l[2]).abs();
                if !(POLE_NEAR * a..=POLE_FAR * a).contains(&d) {
                    continue;
                }
                let il = &ev.prims.lines[lm[j].expect("matched")].line;
                if let (Ok(p), Ok(q)) = (
                    crate::geometry::pole(&mc.conic, l),
                    crate::geometry::pole(&ic.conic, il),
                ) {
                    points.push((p, q));
                }
            }
        }
    }
    Homography::from_points_and_lines(&points, &lines).ok()
}

/// Like [`match_model_with`], but one-to-one and stricter, for putting
/// learning views into correspondence: every model feature is matched to at
/// most one image feature and every image feature to at most one model
/// feature, the closest pairs first. An ellipse matches when its centre is
/// within `max(tol_px, 0.15·size)` of the projected one and its size within
/// 0.8–1.25 of it; a segment as in [`match_model_with`], ranked by its mean
/// distance from the projected line and how much of it the projection
/// overlaps. Features off the part's plane (the bottom edge of a side wall,
/// the far rim of a hole wall) thus cannot borrow the match of the top-face
/// feature next to them.
pub(crate) fn match_model_exclusive(
    h: &Homography,
    model: &Primitives,
    ev: &ImageEvidence<'_>,
    tol_px: f64,
    tol_deg: f64,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let img = &ev.prims;
    let mut ids = Vec::new();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (ci, c) in model.conics.iter().enumerate() {
        let e = &c.ellipse;
        let (Some(pc), Some(pa), Some(pb)) = (
            h.apply_xy(e.center),
            h.apply_xy(e.point_at(0.0)),
            h.apply_xy(e.point_at(std::f64::consts::FRAC_PI_2)),
        ) else {
            continue;
        };
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        let reach = tol_px.max(0.15 * size);
        ev.grid.conics_near(pc, &mut ids);
        for &k in &ids {
            let ic = &img.conics[k as usize];
            let d = dist(ic.ellipse.center, pc);
            let ratio = ic.size() / size.max(1e-9);
            if d <= reach && (0.8..=1.25).contains(&ratio) {
                pairs.push((
                    d / reach + ratio.ln().abs() / 0.25f64.ln_1p(),
                    ci,
                    k as usize,
                ));
            }
        }
    }
    let cm = assign(pairs, model.conics.len(), img.conics.len());
    let tol_rad = tol_deg.to_radians();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (li, l) in model.lines.iter().enumerate() {
        let (Some(a), Some(b)) = (h.apply_xy(l.p0), h.apply_xy(l.p1)) else {
            continue;
        };
        let Some(pl) = Segment::new(a, b) else {
            continue;
        };
        ev.grid.lines_along(a, b, &mut ids);
        let pl_angle = pl.angle_rad();
        for &k in &ids {
            let il = &img.lines[k as usize];
            let il_angle = ev.grid.line_angles[k as usize];
            let Some((d0, d1)) = lies_along((il, il_angle), (&pl, pl_angle), tol_rad, tol_px)
            else {
                continue;
            };
            // overlap of the image segment with the projected one, along it
            let along = |p: [f64; 2]| {
                ((p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1])) / pl.length
            };
            let (t0, t1) = (along(il.p0), along(il.p1));
            let overlap = (t0.max(t1).min(pl.length) - t0.min(t1).max(0.0)).max(0.0);
            if overlap <= 0.0 {
                continue;
            }
            let cost = 0.5 * (d0 + d1) / tol_px + (1.0 - overlap / pl.length);
            pairs.push((cost, li, k as usize));
        }
    }
    let lm = assign(pairs, model.lines.len(), img.lines.len());
    (cm, lm)
}

/// The distances of image segment `il`'s endpoints from the projected model
/// segment `pl`'s line when `il` lies along it — direction within `tol_rad`
/// (lines are undirected) and both endpoints within `tol_px` (plus 2 % of its
/// length for slight bends) — otherwise `None`.
///
/// `il_angle`, `pl_angle`: their [`Segment::angle_rad`], computed once per line.
fn lies_along(
    (il, il_angle): (&Segment, f64),
    (pl, pl_angle): (&Segment, f64),
    tol_rad: f64,
    tol_px: f64,
) -> Option<(f64, f64)> {
    let mut da = (il_angle - pl_angle).abs();
    if da > std::f64::consts::FRAC_PI_2 {
        da = std::f64::consts::PI - da;
    }
    let d0 = (pl.line[0] * il.p0[0] + pl.line[1] * il.p0[1] + pl.line[2]).abs();
    let d1 = (pl.line[0] * il.p1[0] + pl.line[1] * il.p1[1] + pl.line[2]).abs();
    (da <= tol_rad && d0.max(d1) <= tol_px + 0.02 * il.length).then_some((d0, d1))
}

/// Greedy one-to-one assignment of `(cost, model, image)` pairs, cheapest first.
fn assign(
    mut pairs: Vec<(f64, usize, usize)>,
    n_model: usize,
    n_image: usize,
) -> Vec<Option<usize>> {
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut out = vec![None; n_model];
    let mut taken = vec![false; n_image];
    for (_, m, i) in pairs {
        if out[m].is_none() && !taken[i] {
            out[m] = Some(i);
            taken[i] = true;
        }
    }
    out
}

/// Matches every model feature projected by `h` to a nearby image feature:
/// an ellipse whose centre is within `max(tol_px, 0.4·size)` and whose size
/// is within 0.7–1.45 of the projected one (the nearest), a segment within
/// `tol_deg` of the projected direction, within `tol_px` of the projected
/// line and overlapping the projected segment (the longest; but the
/// innermost of parallel candidates, see below). Returns the image index
/// per model conic and per model line.
///
/// The model's lines are top-face contours; a side wall's foot or a shadow
/// runs parallel a few pixels *outside* it (away from the part's centre,
/// `inside`, projected) and is often the longer, cleaner line. So among
/// the candidates at least a quarter of the projected length long, the
/// longest of those within 1 px of the innermost is taken.
fn match_model_with(
    h: &Homography,
    model: &Primitives,
    inside: Option<[f64; 2]>,
    ev: &ImageEvidence<'_>,
    tol_px: f64,
    tol_deg: f64,
    scratch: &mut Scratch,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let img = &ev.prims;
    let mut cm = vec![None; model.conics.len()];
    let mut lm = vec![None; model.lines.len()];
    for (ci, c) in model.conics.iter().enumerate() {
        let e = &c.ellipse;
        let Some(pc) = h.apply_xy(e.center) else {
            continue;
        };
        let Some(pa) = h.apply_xy(e.point_at(0.0)) else {
            continue;
        };
        let Some(pb) = h.apply_xy(e.point_at(std::f64::consts::FRAC_PI_2)) else {
            continue;
        };
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        let reach = tol_px.max(0.4 * size);
        ev.grid.conics_near(pc, &mut scratch.ids);
        let mut best: Option<(f64, usize)> = None;
        for &k in &scratch.ids {
            let ic = &img.conics[k as usize];
            let d = dist(ic.ellipse.center, pc);
            let ratio = ic.size() / size.max(1e-9);
            if d <= reach && (0.7..=1.45).contains(&ratio) && best.is_none_or(|b| d < b.0) {
                best = Some((d, k as usize));
            }
        }
        cm[ci] = best.map(|b| b.1);
    }
    let tol_rad = tol_deg.to_radians();
    for (li, l) in model.lines.iter().enumerate() {
        let (Some(a), Some(b)) = (h.apply_xy(l.p0), h.apply_xy(l.p1)) else {
            continue;
        };
        let Some(pl) = Segment::new(a, b) else {
            continue;
        };
        ev.grid.lines_along(a, b, &mut scratch.ids);
        // Signed offset from the projected line, positive towards the inside.
        let side = inside.map_or(0.0, |c| {
            (pl.line[0] * c[0] + pl.line[1] * c[1] + pl.line[2]).signum()
        });
        let mut best: Option<(f64, usize)> = None;
        let mut inner: Vec<(f64, f64, usize)> = Vec::new();
        let pl_angle = pl.angle_rad();
        for &k in &scratch.ids {
            let il = &img.lines[k as usize];
            let il_angle = ev.grid.line_angles[k as usize];
            if lies_along((il, il_angle), (&pl, pl_angle), tol_rad, tol_px).is_none() {
                continue;
            }
            let mid = il.midpoint();
            let t = ((mid[0] - a[0]) * (b[0] - a[0]) + (mid[1] - a[1]) * (b[1] - a[1]))
                / (pl.length * pl.length);
            if !(-0.1..=1.1).contains(&t) {
                continue;
            }
            if best.is_none_or(|bb| il.length > bb.0) {
                best = Some((il.length, k as usize));
            }
            if side != 0.0 && il.length >= 0.25 * pl.length {
                let off = side * (pl.line[0] * mid[0] + pl.line[1] * mid[1] + pl.line[2]);
                inner.push((off, il.length, k as usize));
            }
        }
        if let Some(inmost) = inner.iter().map(|c| c.0).reduce(f64::max) {
            best = inner
                .iter()
                .filter(|c| c.0 >= inmost - 1.0)
                .map(|c| (c.1, c.2))
                .reduce(|x, y| if y.0 > x.0 { y } else { x });
        }
        lm[li] = best.map(|b| b.1);
    }
    (cm, lm)
}

#[cfg(test)]
mod tests {
    use super::super::configurations::tests::slat_prims;
    use super::*;
    use crate::geometry::Ellipse;

    #[test]
    fn a_degenerate_homography_is_not_a_plausible_view() {
        let part = super::super::model_base::tests::toy_part("toy");
        let prep = prepare(&part);
        let params = RecognitionParams::default();
        let similar = synthetic::similarity(30.0, 1.5, 100.0, 50.0);
        assert!(plausible(&similar, &part, &prep, &params).is_some());
        // a strong but real perspective (a plane seen at ~60°) is plausible
        let tilted =
            Homography::new(Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0)).unwrap();
        assert!(plausible(&tilted, &part, &prep, &params).is_some());
        // squeezing the part onto (nearly) a line is not
        let squeezed =
            Homography::new(Matrix3::new(2.0, 2.0, 0.0, 1.0, 1.02, 0.0, 0.0, 0.0, 1.0)).unwrap();
        assert!(plausible(&squeezed, &part, &prep, &params).is_none());
        // nor is mirroring it (the top face seen from below)
        let mirrored =
            Homography::new(Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)).unwrap();
        assert!(plausible(&mirrored, &part, &prep, &params).is_none());
    }

    #[test]
    fn contour_unseen_under_a_part_seen_whole_is_not_missing() {
        let c = Candidate {
            part: 0,
            h: synthetic::similarity(0.0, 1.0, 0.0, 0.0),
            score: 0.6,
            credibility: 1.0,
            pixels: 600,
            center: [0.0; 2],
        };
        // 40 % of the contour unseen: half of it held against the candidate
        let open = c.gain_with_occlusion(0.0);
        assert!((open - 600.0 * (1.0 - MISSING_WEIGHT * (1.0 / 0.6 - 1.0))).abs() < 1e-9);
        // all of the unseen 40 % (of the model, = 0.4 / 0.6 of the seen) under
        // another part: nothing is missing
        assert!((c.gain_with_occlusion(0.4) - 600.0).abs() < 1e-9);
        // part of it: in between
        let half = c.gain_with_occlusion(0.2);
        assert!(open < half && half < 600.0, "{open} {half}");
    }

    #[test]
    fn a_steep_crossing_is_at_least_45_degrees() {
        // edges at 30° and 60° to the x axis; the line tested runs along x
        let at = |deg: f64| {
            let (s, c) = deg.to_radians().sin_cos();
            // gradient along the edge's normal
            OrientationMap::from_points(8, 8, [(4.0, 4.0, -s as f32, c as f32)])
        };
        let along_x = orientation_bin(std::f64::consts::FRAC_PI_2);
        assert!(at(30.0).crossing(4.0, 4.0, along_x));
        assert!(!at(30.0).crossing_steep(4.0, 4.0, along_x));
        assert!(at(60.0).crossing_steep(4.0, 4.0, along_x));
        assert!(at(90.0).crossing_steep(4.0, 4.0, along_x));
        assert!(!at(0.0).crossing_steep(4.0, 4.0, along_x));
    }

    #[test]
    fn outline_overlap_is_intersection_over_union() {
        let sq = |x: f64, y: f64, s: f64| vec![[x, y], [x + s, y], [x + s, y + s], [x, y + s]];
        let a = sq(0.0, 0.0, 10.0);
        assert!((outline_overlap(&a, &a) - 1.0).abs() < 1e-9);
        // shifted by half its width: 50 / 150
        let half = outline_overlap(&a, &sq(5.0, 0.0, 10.0));
        assert!((half - 1.0 / 3.0).abs() < 0.05, "{half}");
        assert_eq!(outline_overlap(&a, &sq(20.0, 0.0, 10.0)), 0.0);
        // two slats crossing at their middles overlap little
        let long = vec![[-50.0, -5.0], [50.0, -5.0], [50.0, 5.0], [-50.0, 5.0]];
        let across: Vec<[f64; 2]> = long.iter().map(|p| [p[1], p[0]]).collect();
        assert!(outline_overlap(&long, &across) < DUPLICATE_OVERLAP);
    }

    #[test]
    fn orientation_bin_and_round_match_the_library_functions() {
        use rand::{Rng, SeedableRng};
        use std::f64::consts::PI;
        let bin_ref = |a: f64| {
            let a = a.rem_euclid(PI);
            let b = (a / PI * BINS as f64).floor() as i32;
            (b.clamp(0, BINS - 1) + 1) as u8
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut special = vec![
            0.0,
            -0.0,
            PI,
            -PI,
            2.0 * PI,
            -2.0 * PI,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            9.3e18,
            -9.3e18,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
        ];
        for k in (-64..=64).filter(|&k| k != 0) {
            // a bin boundary and its neighbours one ulp either side
            let b = k as f64 * PI / BINS as f64;
            let (up, down) = (
                f64::from_bits(b.to_bits() + 1),
                f64::from_bits(b.to_bits() - 1),
            );
            special.extend([b, up, down]);
        }
        for x in special.into_iter().chain((0..220_000).map(|k| {
            let r = if k < 200_000 { 7.0 } else { 1e6 };
            rng.random_range(-r..r)
        })) {
            assert_eq!(orientation_bin(x), bin_ref(x), "{x}");
            assert_eq!(round_i64(x), x.round() as i64, "{x}");
        }
    }

    #[test]
    fn fast_atan2_is_within_its_bound() {
        for k in 0..3600 {
            let a = (k as f64 / 10.0 - 180.0).to_radians();
            for r in [1e-3, 1.0, 250.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let d = (fast_atan2(y, x) - y.atan2(x)).abs();
                let d = d.min((d - std::f64::consts::TAU).abs());
                assert!(d < 2e-5, "{a} {r}: {d}");
            }
        }
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn the_axis_angle_is_reported_mod_180() {
        let part = super::super::model_base::tests::toy_part("toy");
        for (rot, want) in [
            (0.0, 0.0),
            (100.0, -80.0),
            (-100.0, 80.0),
            (180.0, 0.0),
            (90.0, 90.0),
        ] {
            let h = synthetic::similarity(rot, 1.0, 0.0, 0.0);
            let d = detection_of(&part, &h, 1.0, 1.0);
            assert!((d.angle_deg - want).abs() < 1e-6, "{rot}: {}", d.angle_deg);
        }
    }

    #[test]
    fn affine_from_a_conic_pair_recovers_a_similarity() {
        let m = slat_prims(2, 7.5, 50.0, 40.0, [100.0, 100.0]);
        let ang: f64 = 0.6;
        let (s, c) = ang.sin_cos();
        let k = 1.3;
        let h = Homography::new(Matrix3::new(
            k * c,
            -k * s,
            40.0,
            k * s,
            k * c,
            -20.0,
            0.0,
            0.0,
            1.0,
        ))
        .unwrap();
        let map = |cn: &Conic| Conic::new(Ellipse::from_conic(&h.apply_conic(&cn.conic)).unwrap());
        let i = (map(&m.conics[0]), map(&m.conics[1]));
        let est = affine_from_conic_pair((&m.conics[0], &m.conics[1]), (&i.0, &i.1)).unwrap();
        for p in [[100.0, 100.0], [130.0, 80.0], [60.0, 120.0]] {
            let a = h.apply_xy(p).unwrap();
            let b = est.apply_xy(p).unwrap();
            assert!(dist(a, b) < 1e-6, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn refinement_takes_the_top_face_line_not_the_longer_side_wall_foot() {
        // A slat's top side (model line y = 180, centre at y = 200) seen as
        // two pieces on the top-face edge, and a side wall's foot running
        // whole 3 px outside it (y = 177): the foot is the longest
        // candidate, the top-face piece the innermost.
        let model = slat_prims(3, 7.5, 50.0, 40.0, [300.0, 200.0]);
        let top = &model.lines[0];
        let mut img = model.clone();
        img.lines = vec![
            Segment::new([top.p0[0], 180.2], [top.p0[0] + 60.0, 180.2]).unwrap(),
            Segment::new([top.p1[0] - 50.0, 180.2], [top.p1[0], 180.2]).unwrap(),
            Segment::new([top.p0[0] - 3.0, 177.0], [top.p1[0] + 3.0, 177.0]).unwrap(),
        ];
        let (edges, features) = synthetic::view_of(&img, 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &Default::default());
        let foot = ev.prims.lines.iter().position(|l| l.p0[1] < 178.0).unwrap();
        let id = Homography::new(Matrix3::identity()).unwrap();
        let mut scratch = Scratch::default();
        let (_, lm) = match_model_with(
            &id,
            &model,
            Some([300.0, 200.0]),
            &ev,
            6.0,
            10.0,
            &mut scratch,
        );
        let m = lm[0].expect("top side matched");
        assert!(
            (ev.prims.lines[m].p0[1] - 180.2).abs() < 1e-6,
            "{:?}",
            ev.prims.lines[m]
        );
        assert_eq!(ev.prims.lines[m].length, 60.0);
        // without knowing the inside, the longest (the foot) is taken
        let (_, lm) = match_model_with(&id, &model, None, &ev, 6.0, 10.0, &mut scratch);
        assert_eq!(lm[0], Some(foot));
    }
}

#[cfg(test)]
pub(crate) mod synthetic {
    //! Synthetic views: features and edges drawn exactly from primitives.
    use super::*;
    use crate::edges::{EdgeChain, EdgePoint};
    use crate::features::{EllipseFeature, LineFeature};
    use crate::geometry::Ellipse;

    /// Maps primitives by a homography.
    pub(crate) fn map_prims(p: &Primitives, h: &Homography) -> Primitives {
        Primitives {
            lines: p
                .lines
                .iter()
                .filter_map(|l| super::Segment::new(h.apply_xy(l.p0)?, h.apply_xy(l.p1)?))
                .collect(),
            conics: p
                .conics
                .iter()
                .filter_map(|c| {
                    Ellipse::from_conic(&h.apply_conic(&c.conic))
                        .ok()
                        .map(Conic::new)
                })
                .collect(),
        }
    }

    /// Features and edges of primitives in a `w × h` image.
    pub(crate) fn view_of(p: &Primitives, w: u32, h: u32) -> (Edges, Features) {
        let mut chains = Vec::new();
        let mut features = Features::default();
        for l in &p.lines {
            let n = (l.length.ceil() as usize).max(2);
            let pts = (0..=n)
                .map(|i| {
                    let t = i as f64 / n as f64;
                    EdgePoint {
                        x: (l.p0[0] + t * (l.p1[0] - l.p0[0])) as f32,
                        y: (l.p0[1] + t * (l.p1[1] - l.p0[1])) as f32,
                        gx: l.line[0] as f32,
                        gy: l.line[1] as f32,
                    }
                })
                .collect();
            chains.push(EdgeChain {
                points: pts,
                closed: false,
            });
            features.lines.push(LineFeature {
                p0: l.p0,
                p1: l.p1,
                line: l.line,
                residual_px: 0.1,
                support: vec![],
            });
        }
        for c in &p.conics {
            let e = &c.ellipse;
            let n = 200;
            let pts = (0..n)
                .map(|i| {
                    let t = i as f64 / n as f64 * std::f64::consts::TAU;
                    let q = e.point_at(t);
                    let g = c.conic * Vector3::new(q[0], q[1], 1.0);
                    EdgePoint {
                        x: q[0] as f32,
                        y: q[1] as f32,
                        gx: g[0] as f32,
                        gy: g[1] as f32,
                    }
                })
                .collect();
            chains.push(EdgeChain {
                points: pts,
                closed: true,
            });
            features.ellipses.push(EllipseFeature {
                center: e.center,
                semi_axes: e.semi_axes,
                angle_rad: e.angle_rad,
                conic: c.conic,
                residual_px: 0.1,
                coverage_deg: 360.0,
                support: vec![],
            });
        }
        let edges = Edges {
            width: w,
            height: h,
            chains,
            ..Edges::default()
        };
        (edges, features)
    }

    pub(crate) fn similarity(angle_deg: f64, scale: f64, tx: f64, ty: f64) -> Homography {
        let (s, c) = angle_deg.to_radians().sin_cos();
        Homography::new(Matrix3::new(
            scale * c,
            -scale * s,
            tx,
            scale * s,
            scale * c,
            ty,
            0.0,
            0.0,
            1.0,
        ))
        .unwrap()
    }
}

#[cfg(test)]
mod end_to_end {
    use super::super::acquisition::{learn_part_from_features, LearnParams, ViewFeatures};
    use super::super::configurations::tests::slat_prims;
    use super::synthetic::*;
    use super::*;

    fn views_of(p: &Primitives, hs: &[Homography]) -> Vec<ViewFeatures> {
        hs.iter()
            .map(|h| {
                let (edges, features) = view_of(&map_prims(p, h), 640, 480);
                ViewFeatures {
                    image: None,
                    edges,
                    features,
                }
            })
            .collect()
    }

    #[test]
    fn learns_from_unlabelled_views_and_finds_two_parts_apart() {
        let slat3 = slat_prims(3, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let slat5 = slat_prims(5, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let persp = Homography::new(Matrix3::new(
            1.0, 0.1, 320.0, 0.05, 0.9, 240.0, 0.0003, 0.0005, 1.0,
        ))
        .unwrap();
        let hs: Vec<Homography> = (0..4)
            .map(|k| {
                similarity(
                    20.0 * k as f64,
                    1.0 + 0.05 * k as f64,
                    320.0 + 10.0 * k as f64,
                    240.0,
                )
            })
            .chain([persp])
            .collect();
        let lp = LearnParams::default();
        let m3 = learn_part_from_features("slat3", &views_of(&slat3, &hs), &lp).unwrap();
        let m5 = learn_part_from_features("slat5", &views_of(&slat5, &hs), &lp).unwrap();
        assert_eq!(m3.ellipses.len(), 3);
        assert_eq!(m5.ellipses.len(), 5);
        assert!(m5.configurations.len() >= 6, "{}", m5.configurations.len());
        let mut mb = ModelBase::new();
        mb.upsert(m3);
        mb.upsert(m5);
        let rec = Recognizer::new(mb);
        // scene: a slat5 and a slat3, in new poses
        let h5 = similarity(-35.0, 1.1, 300.0, 150.0);
        let h3 = similarity(80.0, 0.9, 180.0, 330.0);
        let mut scene = map_prims(&slat5, &h5);
        let s3 = map_prims(&slat3, &h3);
        scene.lines.extend(s3.lines);
        scene.conics.extend(s3.conics);
        let (edges, features) = view_of(&scene, 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &RecognitionParams::default());
        let names: Vec<&str> = r.detections.iter().map(|d| d.part.as_str()).collect();
        assert_eq!(r.detections.len(), 2, "{names:?} {:?}", r.detections);
        let d5 = r
            .detections
            .iter()
            .find(|d| d.part == "slat5")
            .expect("slat5");
        let d3 = r
            .detections
            .iter()
            .find(|d| d.part == "slat3")
            .expect("slat3");
        assert!(dist(d5.center, [300.0, 150.0]) < 3.0, "{:?}", d5.center);
        assert!(dist(d3.center, [180.0, 330.0]) < 3.0, "{:?}", d3.center);
        assert!(r.hypotheses > 0 && r.rule_evaluations >= r.hypotheses);
        // an empty scene gives nothing
        let (e0, f0) = view_of(&Primitives::default(), 640, 480);
        let r0 = rec.recognize_features(None, &e0, &f0, &RecognitionParams::default());
        assert!(r0.detections.is_empty());
    }

    #[test]
    fn a_short_slat_is_not_found_inside_a_longer_one() {
        // only the 3-hole slat is known; the scene holds a 7-hole slat, whose
        // long sides and holes support a slat3 anywhere along it — but its
        // sides run on past where a slat3 would end, and no edge crosses it there
        let slat3 = slat_prims(3, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let hs: Vec<Homography> = (0..4)
            .map(|k| similarity(25.0 * k as f64, 1.0 + 0.05 * k as f64, 320.0, 240.0))
            .collect();
        let lp = LearnParams::default();
        let m3 = learn_part_from_features("slat3", &views_of(&slat3, &hs), &lp).unwrap();
        let mut mb = ModelBase::new();
        mb.upsert(m3);
        let rec = Recognizer::new(mb);
        let params = RecognitionParams::default();
        let h7 = similarity(15.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat7, &h7), 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert!(
            r.hypotheses > 0,
            "slat3 hypotheses expected along the slat7"
        );
        assert!(r.detections.is_empty(), "{:?}", r.detections);
        // the score of a slat3 laid over the middle of the slat7 is held down
        // by its unsupported ends, though its sides and holes are all there
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let m = &rec.model().parts[0];
        // the model frame is its reference view's; map it onto the slat7's middle
        let reference = hs[m.reference_view];
        let h = Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap();
        let (score, _) = rec.score(&h, 0, &ev, None, &params, &mut Scratch::default());
        assert!(score < params.accept_score, "{score} ({})", m.name);
        // a real slat3 in the same place is still found
        let (e3, f3) = view_of(&map_prims(&slat3, &h7), 640, 480);
        let r3 = rec.recognize_features(None, &e3, &f3, &params);
        assert_eq!(r3.detections.len(), 1, "{:?}", r3.detections);
        assert!(dist(r3.detections[0].center, [320.0, 240.0]) < 3.0);
    }
}

#[cfg(test)]
mod shorter_part {
    use super::super::acquisition::{learn_part_from_features, LearnParams, ViewFeatures};
    use super::super::configurations::tests::slat_prims;
    use super::synthetic::*;
    use super::*;

    fn slat7_recognizer() -> (Recognizer, Homography) {
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let hs: Vec<Homography> = (0..4)
            .map(|k| similarity(25.0 * k as f64, 1.0 + 0.05 * k as f64, 320.0, 240.0))
            .collect();
        let views: Vec<ViewFeatures> = hs
            .iter()
            .map(|h| {
                let (edges, features) = view_of(&map_prims(&slat7, h), 640, 480);
                ViewFeatures {
                    image: None,
                    edges,
                    features,
                }
            })
            .collect();
        let m7 = learn_part_from_features("slat7", &views, &LearnParams::default()).unwrap();
        let reference = hs[m7.reference_view];
        let mut mb = ModelBase::new();
        mb.upsert(m7);
        (Recognizer::new(mb), reference)
    }

    #[test]
    fn a_slat5_is_not_taken_for_a_slat7_running_on_into_nothing() {
        // only the 7-hole slat is known; the scene holds a 5-hole slat: a
        // slat7 laid over it from either end is supported by all of it, but
        // the slat5's own end shows inside the slat7 and no edge there
        // continues past the slat's sides, nor does anything lie beyond
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let slat5 = slat_prims(5, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h5 = similarity(10.0, 1.0, 300.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat5, &h5), 640, 480);
        // the slat7 aligned with the slat5's left end scores well on edge support alone
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let shift = similarity(0.0, 1.0, 50.0, 0.0);
        let h = Homography::new(
            h5.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap(),
        )
        .unwrap();
        let (score, _) = rec.score(&h, 0, &ev, None, &params, &mut Scratch::default());
        assert!(score >= params.accept_score, "{score}");
        assert!(shorter_part(&h, &rec.parts[0], &ev.omap, None, &|_| false));
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert!(r.hypotheses > 0);
        assert!(r.detections.is_empty(), "{:?}", r.detections);
    }

    /// The slat5 scene of the tests above plus an edge beyond one of its
    /// sides at its right end (x = 125), continuing the end contour
    /// outward, and the slat7 laid over it from its left end.
    fn slat5_with_an_edge_beyond_one_side() -> (Recognizer, Homography, Scene5) {
        let (rec, reference) = slat7_recognizer();
        let mut scene = slat_prims(5, 7.5, 50.0, 40.0, [0.0, 0.0]);
        scene
            .lines
            .push(Segment::new([125.0, 21.0], [125.0, 90.0]).unwrap());
        let h5 = similarity(10.0, 1.0, 300.0, 240.0);
        let (edges, features) = view_of(&map_prims(&scene, &h5), 640, 480);
        let shift = similarity(0.0, 1.0, 50.0, 0.0);
        let h = Homography::new(
            h5.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap(),
        )
        .unwrap();
        (
            rec,
            h,
            Scene5 {
                edges,
                features,
                h5,
            },
        )
    }

    /// The scene's evidence and the slat5's pose.
    struct Scene5 {
        edges: Edges,
        features: Features,
        h5: Homography,
    }

    #[test]
    fn an_edge_beyond_one_side_only_is_no_occluder() {
        // a part's boundary running under the slat5 near its end shows
        // beyond one side only: with nothing found whole there the slat5's
        // end still shows the slat7 shorter
        let (rec, h, o) = slat5_with_an_edge_beyond_one_side();
        let params = RecognitionParams::default();
        let ev = ImageEvidence::new(None, &o.edges, &o.features, &params.grouping);
        assert!(shorter_part(&h, &rec.parts[0], &ev.omap, None, &|_| false));
    }

    #[test]
    fn an_edge_beyond_one_side_of_a_part_found_whole_is_an_occluder() {
        // the same edge, but a part found whole lies just past the shifted
        // end (model x in 125…140, under a sixth of the face up to the
        // predicted end): its corner over the slat explains the end
        let (rec, h, o) = slat5_with_an_edge_beyond_one_side();
        let params = RecognitionParams::default();
        let ev = ImageEvidence::new(None, &o.edges, &o.features, &params.grouping);
        let inv = Homography::new(o.h5.matrix().try_inverse().unwrap()).unwrap();
        let whole = |q: [f64; 2]| {
            inv.apply_xy(q)
                .is_some_and(|p| (125.0..140.0).contains(&p[0]) && p[1].abs() < 30.0)
        };
        assert!(!shorter_part(&h, &rec.parts[0], &ev.omap, None, &whole));
    }

    #[test]
    fn a_long_side_stopping_at_a_shorter_parts_end_is_unexplained() {
        // the slat7 laid over a slat5 from its left end: its sides run on
        // unseen past the slat5's right end, where the slat5's end contour
        // crosses them from inside and nothing crosses outside
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let slat5 = slat_prims(5, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h5 = similarity(10.0, 1.0, 300.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat5, &h5), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let to_image = |dx: f64| shifted_pose(&h5, &reference, dx);
        let prep = &rec.parts[0];
        assert!(unexplained_side_end(
            &to_image(50.0),
            prep,
            &ev.omap,
            &|_| false
        ));
        // the same stretch under another detection is hidden, not unexplained
        assert!(!unexplained_side_end(
            &to_image(50.0),
            prep,
            &ev.omap,
            &|q: [f64; 2]| h5.apply_xy([130.0, 0.0]).is_some_and(|c| q[0] > c[0] - 5.0)
        ));
    }

    #[test]
    fn a_textured_face_is_not_a_part() {
        let (rec, reference) = slat7_recognizer();
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let h = Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap();
        let prep = &rec.parts[0];
        let (edges, _) = view_of(&map_prims(&slat7, &h7), 640, 480);
        let plain = OrientationMap::from_edges(&edges);
        let f = face_evidence(&h, prep, &plain, &|_| false);
        assert!(f.probes >= MIN_FACE_PROBES && !f.textured(), "{f:?}");
        // an occluder's straight boundary across the face: still plain
        let mut pts: Vec<(f32, f32, f32, f32)> = edges
            .chains
            .iter()
            .flat_map(|c| c.points.iter().map(|p| (p.x, p.y, p.gx, p.gy)))
            .collect();
        let crossing = pts.clone();
        let mut crossed = crossing.clone();
        crossed.extend((0..480).map(|y| (330.0, y as f32, 1.0, 0.0)));
        let f = face_evidence(
            &h,
            prep,
            &OrientationMap::from_points(640, 480, crossed),
            &|_| false,
        );
        assert!(!f.textured(), "{f:?}");
        // wood grain: short edges everywhere
        for y in (0..480).step_by(3) {
            for x in (0..640).step_by(7) {
                pts.push((x as f32 + (y % 5) as f32, y as f32, 0.3, 1.0));
            }
        }
        let f = face_evidence(
            &h,
            prep,
            &OrientationMap::from_points(640, 480, pts),
            &|_| false,
        );
        assert!(f.textured(), "{f:?}");
    }

    #[test]
    fn refinement_of_a_slat_without_its_end_lines_is_not_sheared() {
        // a slat7 seen in perspective with both end lines unseen: the hole
        // centres lie on the axis and the sides run parallel to it, so the
        // lines and centres alone leave a shear along the axis free; the
        // poles of the sides with respect to the holes fix it
        let (rec, reference) = slat7_recognizer();
        let prep = &rec.parts[0];
        let part = &rec.model.parts[0];
        let persp =
            Homography::new(Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 3e-4, 1e-4, 1.0)).unwrap();
        let truth = persp
            .compose(&similarity(15.0, 0.9, 300.0, 230.0))
            .compose(&reference.inverse());
        let mut seen = map_prims(&prep.prims, &truth);
        let longest = seen.lines.iter().map(|l| l.length).fold(0.0, f64::max);
        seen.lines.retain(|l| l.length > 0.5 * longest);
        assert_eq!(seen.lines.len(), 2, "the two sides");
        let (edges, features) = view_of(&seen, 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &Default::default());
        // start a little off: shifted along the slat and turned by 1°
        let (s, c) = 1f64.to_radians().sin_cos();
        let m = part.center;
        let off = Homography::new(Matrix3::new(
            c,
            -s,
            m[0] - c * m[0] + s * m[1] + 2.0,
            s,
            c,
            m[1] - s * m[0] - c * m[1] + 1.0,
            0.0,
            0.0,
            1.0,
        ))
        .unwrap();
        let h0 = truth.compose(&off);
        let params = RecognitionParams::default();
        let mut scratch = Scratch::default();
        let h = refine(h0, prep, &ev, &mut scratch, |h| {
            plausible(h, part, prep, &params).is_some()
        });
        let err = part
            .outline
            .iter()
            .map(|&p| dist(h.apply_xy(p).unwrap(), truth.apply_xy(p).unwrap()))
            .fold(0.0, f64::max);
        assert!(err < 0.5, "outline off by {err:.2} px");
    }

    #[test]
    fn a_slat7_with_its_end_covered_is_still_found() {
        // the same visible five holes, but the slat ends under an occluder
        // whose edge crosses it and runs on beyond its sides
        let (rec, _) = slat7_recognizer();
        let params = RecognitionParams::default();
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        // keep what lies left of x = 80 (five holes at −150…50)
        let cut = 80.0;
        let mut visible = Primitives::default();
        for l in &slat7.lines {
            let (a, b) = (l.p0, l.p1);
            if a[0] >= cut && b[0] >= cut {
                continue;
            }
            let clip = |p: [f64; 2]| [p[0].min(cut), p[1]];
            if let Some(s) = Segment::new(clip(a), clip(b)) {
                visible.lines.push(s);
            }
        }
        visible.conics.extend(
            slat7
                .conics
                .iter()
                .filter(|c| c.ellipse.center[0] < cut)
                .cloned(),
        );
        // the occluder: a square whose left edge is at the cut
        visible.lines.extend(occluder_square(cut));
        let h = similarity(10.0, 1.0, 300.0, 240.0);
        let (edges, features) = view_of(&map_prims(&visible, &h), 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
        let want = h.apply_xy([0.0, 0.0]).unwrap();
        assert!(
            dist(r.detections[0].center, want) < 3.0,
            "{:?} vs {want:?}",
            r.detections[0].center
        );
    }

    #[test]
    fn a_slat_seen_whole_with_a_neighbour_end_to_end_is_still_found() {
        // a slat7 with a slat3 laid on against its end, nearly in line (3°
        // off): where the two ends touch neither end contour shows, and the
        // slat3's first hole lies where the slat7's row of holes would put
        // its next hole — but the slat7 is otherwise seen whole, so the
        // hole is its neighbour's, not its own continuation
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let mut slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        slat7.lines.remove(1); // the end at x = 175
        let mut slat3 = slat_prims(3, 7.5, 50.0, 40.0, [75.0, 0.0]);
        slat3.lines.remove(3); // its end at x = 175 (before turning it)
        let turn = similarity(3.0, 1.0, 0.0, 0.0);
        let about_end = Homography::new(
            similarity(0.0, 1.0, 175.0, 0.0).matrix()
                * turn.matrix()
                * similarity(0.0, 1.0, -175.0, 0.0).matrix()
                * similarity(0.0, 1.0, 175.0, 0.0).matrix(),
        )
        .unwrap();
        let slat3 = map_prims(&slat3, &about_end);
        let mut scene = slat7.clone();
        scene.lines.extend(slat3.lines);
        scene.conics.extend(slat3.conics);
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&scene, &h7), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let prep = &rec.parts[0];
        let h = Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap();
        let (score, _) = rec.score(&h, 0, &ev, None, &params, &mut Scratch::default());
        assert!(score >= WHOLE_SCORE, "{score}");
        // the next hole does show beyond the unseen end
        let hit = sample_support(&h, prep, &ev.omap);
        assert!(hole_beyond_end(
            &h,
            prep,
            &ev,
            &hit,
            &|_| false,
            &mut Vec::new()
        ));
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert!(
            r.detections
                .iter()
                .any(|d| dist(d.center, [320.0, 240.0]) < 3.0),
            "{:?}",
            r.detections
        );
    }

    #[test]
    fn a_slat_one_hole_off_along_itself_sees_its_next_hole() {
        // a slat7 laid one hole along the real one: its sides and six of its
        // holes are supported, but at the end it stops short the end contour
        // is unseen and the real slat's next hole shows where the model's
        // row of holes would put it
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat7, &h7), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let prep = &rec.parts[0];
        let pose = |dx: f64| shifted_pose(&h7, &reference, dx);
        let mut ids = Vec::new();
        for dx in [-50.0, 50.0] {
            let h = pose(dx);
            let (score, _) = rec.score(&h, 0, &ev, None, &params, &mut Scratch::default());
            assert!(score >= params.accept_score, "{dx}: {score}");
            let hit = sample_support(&h, prep, &ev.omap);
            assert!(
                hole_beyond_end(&h, prep, &ev, &hit, &|_| false, &mut ids),
                "{dx}"
            );
            // unless a detection lies over where that hole shows
            assert!(
                !hole_beyond_end(&h, prep, &ev, &hit, &|_| true, &mut ids),
                "{dx}"
            );
        }
        let h = pose(0.0);
        let hit = sample_support(&h, prep, &ev.omap);
        assert!(!hole_beyond_end(&h, prep, &ev, &hit, &|_| false, &mut ids));
        // and recognition finds the slat in its own place
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
        assert!(
            dist(r.detections[0].center, [320.0, 240.0]) < 3.0,
            "{:?}",
            r.detections[0].center
        );
    }
    #[test]
    fn a_hole_of_a_part_beside_the_end_is_no_continuation() {
        // the slat7 scene of `a_slat_one_hole_off_along_itself_sees_its_next_hole`:
        // the model laid one hole off stops short of the real end, and the
        // real slat's next hole shows beyond. The real slat (a well-seen
        // candidate) shares most of the shifted one's face, so that hole still
        // counts; a part beside the end — a slat3 over it, bolted through
        // the hole — would own it.
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let part = &rec.model.parts[0];
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat7, &h7), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let prep = &rec.parts[0];
        let pose = |dx: f64| shifted_pose(&h7, &reference, dx);
        let outline_at = |dx: f64| detection_of(part, &pose(dx), 0.0, 0.0).outline;
        let shifted = pose(-50.0);
        let hit = sample_support(&shifted, prep, &ev.omap);
        let mut ids = Vec::new();
        // the real slat: it overlaps the shifted one mostly, so it is not beside it
        let real = vec![(0usize, outline_at(0.0)), (1usize, outline_at(-50.0))];
        let b = beside(&outline_at(-50.0), 1, &real);
        assert!(b.is_empty(), "{}", b.len());
        let under = |q: [f64; 2]| b.iter().any(|poly| inside_polygon(poly, q));
        assert!(hole_beyond_end(&shifted, prep, &ev, &hit, &under, &mut ids));
        // a slat3 over the real end, bolted through its last two holes (at
        // x = 100 and 150 of the slat's frame): it overlaps the shifted slat
        // by one hole's length
        let slat3: Vec<[f64; 2]> = [[75.0, -20.0], [225.0, -20.0], [225.0, 20.0], [75.0, 20.0]]
            .iter()
            .map(|&p| h7.apply_xy(p).unwrap())
            .collect();
        let nb = vec![(1usize, outline_at(-50.0)), (2usize, slat3)];
        let b = beside(&outline_at(-50.0), 1, &nb);
        assert_eq!(b.len(), 1);
        let under = |q: [f64; 2]| b.iter().any(|poly| inside_polygon(poly, q));
        assert!(!hole_beyond_end(
            &shifted, prep, &ev, &hit, &under, &mut ids
        ));
    }

    #[test]
    fn a_better_seen_candidate_goes_before_one_with_no_evidence_beyond_it() {
        // a slat7 in plain view; candidates in the model laid along it
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&slat7, &h7), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let pose = |dx: f64| shifted_pose(&h7, &reference, dx);
        let cand = |dx: f64, score: f64| Candidate {
            part: 0,
            h: pose(dx),
            score,
            credibility: 1.0,
            pixels: 100,
            center: pose(dx).apply_xy(rec.model.parts[0].center).unwrap(),
        };
        // laid one hole off, it runs on past the real end into nothing: all
        // its support lies inside the real slat's outline, which, scoring
        // far better, goes first
        let mut cands = vec![cand(-50.0, 0.5), cand(0.0, 0.8)];
        rec.promote_better_seen(&ev, &mut cands);
        assert!(cands[0].score == 0.8 && cands[1].score == 0.5);
        // the real slat, scored low, against one two holes off scored high:
        // the real one's own end shows beyond the other's outline, so it
        // keeps its place
        let mut cands = vec![cand(0.0, 0.5), cand(100.0, 0.8)];
        rec.promote_better_seen(&ev, &mut cands);
        assert!(cands[0].score == 0.5 && cands[1].score == 0.8);
        // nor does a small margin reorder them
        let mut cands = vec![cand(-50.0, 0.7), cand(0.0, 0.8)];
        rec.promote_better_seen(&ev, &mut cands);
        assert!(cands[0].score == 0.7);
    }

    #[test]
    fn a_slat_one_hole_off_along_itself_shows_its_next_hole_in_colour() {
        // a blue slat7 with holes showing the table through them: the model
        // laid one hole along it stops short of the real end, where the
        // real slat's next hole shows blue around and table inside
        let (rec, reference) = slat7_recognizer();
        let prep = &rec.parts[0];
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let inv = h7.matrix().try_inverse().unwrap();
        let paint = |occluded_below: Option<f64>| {
            RgbImage::from_fn(640, 480, |x, y| {
                let v = inv * Vector3::new(x as f64, y as f64, 1.0);
                let u = [v[0] / v[2], v[1] / v[2]];
                let blue = image::Rgb([40, 60, 200]);
                // a blue unknown part over the slat's end, without holes
                if occluded_below.is_some_and(|x0| u[0] < x0 && u[1].abs() <= 30.0) {
                    return blue;
                }
                let on_slat = u[0].abs() <= 175.0 && u[1].abs() <= 20.0;
                let in_hole = (0..7).any(|i| {
                    let cx = (i as f64 - 3.0) * 50.0;
                    (u[0] - cx).powi(2) + u[1].powi(2) <= 7.5 * 7.5
                });
                if on_slat && !in_hole {
                    blue
                } else {
                    image::Rgb([200, 190, 170])
                }
            })
        };
        let pose = |dx: f64| shifted_pose(&h7, &reference, dx);
        // no end contour seen: only the colours decide
        let unseen = vec![false; prep.samples.len()];
        let img = paint(None);
        for dx in [-50.0, 50.0] {
            assert!(
                next_hole_seen(&pose(dx), prep, &img, &unseen, &|_| false),
                "{dx}"
            );
            // unless a detection lies over where that hole shows
            assert!(
                !next_hole_seen(&pose(dx), prep, &img, &unseen, &|_| true),
                "{dx}"
            );
        }
        // in its own place the slat's next holes would lie on the table
        assert!(!next_hole_seen(&pose(0.0), prep, &img, &unseen, &|_| false));
        // a real end under an occluder of the same colour shows no hole: the
        // model one hole along stops short where the occluder begins
        let covered = paint(Some(-110.0));
        assert!(!next_hole_seen(
            &pose(50.0),
            prep,
            &covered,
            &unseen,
            &|_| false
        ));
    }
    #[test]
    fn an_end_seen_only_on_a_detections_edge_is_unseen() {
        // the slat7 model laid one hole along the real slat, its short end
        // on another part's straight boundary crossing the slat there: that
        // edge supports the end contour, so the next hole beyond is not
        // looked for — unless a detection accepted already explains it
        let (rec, reference) = slat7_recognizer();
        let params = RecognitionParams::default();
        let mut prims = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        prims
            .lines
            .push(Segment::new([-125.0, -15.0], [-125.0, 15.0]).unwrap());
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) = view_of(&map_prims(&prims, &h7), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let prep = &rec.parts[0];
        let shift = similarity(0.0, 1.0, 50.0, 0.0);
        let h = Homography::new(
            h7.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap(),
        )
        .unwrap();
        let mut ids = Vec::new();
        let hit = sample_support(&h, prep, &ev.omap);
        assert!(!hole_beyond_end(&h, prep, &ev, &hit, &|_| false, &mut ids));
        // the crossing boundary's pixels claimed by a detection
        let (a, b) = (
            h7.apply_xy([-125.0, -15.0]).unwrap(),
            h7.apply_xy([-125.0, 15.0]).unwrap(),
        );
        let (w, hgt) = (ev.omap.width, ev.omap.height);
        let mut claimed = vec![false; w * hgt];
        for y in 0..hgt {
            for x in 0..w {
                let p = [x as f64, y as f64];
                claimed[y * w + x] = segment_distance(a, b, p) <= 3.0;
            }
        }
        let hit = sample_support_unclaimed(&h, prep, &ev.omap, Some(&claimed));
        assert!(hole_beyond_end(&h, prep, &ev, &hit, &|_| false, &mut ids));
    }

    const BLUE: image::Rgb<u8> = image::Rgb([40, 60, 200]);
    const RED: image::Rgb<u8> = image::Rgb([200, 40, 40]);
    const GREY: image::Rgb<u8> = image::Rgb([110, 110, 110]);
    const TABLE: image::Rgb<u8> = image::Rgb([200, 190, 170]);

    /// A 640 × 480 image painted in the frame of `pose` (slat frame point →
    /// colour), through its inverse.
    fn paint_in(pose: &Homography, colour_at: impl Fn([f64; 2]) -> image::Rgb<u8>) -> RgbImage {
        let inv = pose.matrix().try_inverse().unwrap();
        RgbImage::from_fn(640, 480, |x, y| {
            let v = inv * Vector3::new(x as f64, y as f64, 1.0);
            colour_at([v[0] / v[2], v[1] / v[2]])
        })
    }

    /// Whether slat frame point `u` lies in a hole of a slat of `n` holes
    /// (radius 7.5, every 50 px, centred on the origin).
    fn in_hole_of(n: usize, u: [f64; 2]) -> bool {
        (0..n).any(|i| {
            let cx = (i as f64 - (n as f64 - 1.0) / 2.0) * 50.0;
            (u[0] - cx).powi(2) + u[1].powi(2) <= 7.5 * 7.5
        })
    }

    #[test]
    fn a_face_running_on_past_an_unseen_end_is_found() {
        // a slat7 candidate over x = −175…175 of a blue face painted on as
        // far as `to`, then `beyond` (the table, or an occluder) up to 300
        let (rec, reference) = slat7_recognizer();
        let prep = &rec.parts[0];
        let h7 = similarity(10.0, 1.0, 300.0, 240.0);
        let h = Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap();
        let paint = |to: f64, beyond: image::Rgb<u8>| {
            paint_in(&h7, |u| {
                if u[1].abs() > 20.0 || u[0] < -175.0 || u[0] > 300.0 {
                    TABLE
                } else if u[0] > to {
                    beyond
                } else if in_hole_of(7, u) {
                    TABLE
                } else {
                    BLUE
                }
            })
        };
        let unseen = vec![false; prep.samples.len()];
        let seen = vec![true; prep.samples.len()];
        let nothing = |_: [f64; 2]| false;
        // the face runs on past the unseen right end: found there
        let runs_on = paint(300.0, BLUE);
        let pts = face_beyond_end(&h, prep, &runs_on, &unseen, &nothing)
            .expect("the face beyond the end");
        let x = |q: [f64; 2]| h7.inverse().apply_xy(q).unwrap()[0];
        assert!(pts.iter().all(|&q| x(q) > 175.0), "{pts:?}");
        // an end whose contour is seen is an end
        assert!(face_beyond_end(&h, prep, &runs_on, &seen, &nothing).is_none());
        // what lies beyond hidden under another detection proves nothing
        let right = |q: [f64; 2]| x(q) > 175.0;
        assert!(face_beyond_end(&h, prep, &runs_on, &unseen, &right).is_none());
        // the table, or a grey occluder, beyond the end: no face there
        for beyond in [TABLE, GREY] {
            let ends = paint(178.0, beyond);
            assert!(face_beyond_end(&h, prep, &ends, &unseen, &nothing).is_none());
        }
    }

    #[test]
    fn holes_ringed_by_two_materials_span_two_parts() {
        // a slat7 whose holes 0–2 (x = −150…−50) lie in a red face and 3–6
        // in a blue one: two slats end to end under the candidate
        let (rec, reference) = slat7_recognizer();
        let prep = &rec.parts[0];
        let h7 = similarity(10.0, 1.0, 320.0, 240.0);
        let h = Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap();
        let slat = |face: &dyn Fn([f64; 2]) -> image::Rgb<u8>| {
            paint_in(&h7, |u| {
                if u[0].abs() <= 175.0 && u[1].abs() <= 20.0 && !in_hole_of(7, u) {
                    face(u)
                } else {
                    TABLE
                }
            })
        };
        // each ringed hole's place along the slat (slat frame x)
        let inv7 = h7.inverse();
        let hole_x: Vec<f64> = prep
            .holes
            .iter()
            .map(|hr| {
                let (a, b) = hr.range;
                let x: f64 = prep.samples[a..b]
                    .iter()
                    .map(|s| inv7.apply_xy(h.apply_xy(s.p).unwrap()).unwrap()[0])
                    .sum();
                x / (b - a) as f64
            })
            .collect();
        assert_eq!(hole_x.len(), 7, "{hole_x:?}");
        // the contour samples supported: a hole's fraction `seen(x)` of them
        let hit_with = |seen: &dyn Fn(f64) -> f64| {
            let mut hit = vec![true; prep.samples.len()];
            for (hr, &x) in prep.holes.iter().zip(&hole_x) {
                let (a, b) = hr.range;
                let k = (seen(x) * (b - a) as f64).ceil() as usize;
                for v in &mut hit[a + k..b] {
                    *v = false;
                }
            }
            hit
        };
        let all = hit_with(&|_| 1.0);
        let two = slat(&|u| if u[0] < -25.0 { RED } else { BLUE });
        assert!(two_materials(&h, prep, &two, &all));
        // one material: one part
        let blue = slat(&|_| BLUE);
        assert!(!two_materials(&h, prep, &blue, &all));
        // one hole ringed red (a red part bolted over hole 0) is let be
        let bolted = slat(&|u| {
            if (u[0] + 150.0).powi(2) + u[1].powi(2) <= 19.0 * 19.0 {
                RED
            } else {
                BLUE
            }
        });
        assert!(!two_materials(&h, prep, &bolted, &all));
        // holes not seen do not count: with holes 0 and 1 unseen one red
        // hole is left…
        let from = |x0: f64| move |x: f64| if x > x0 { 1.0 } else { 0.0 };
        assert!(!two_materials(&h, prep, &two, &hit_with(&from(-75.0))));
        // …with hole 0 unseen two are
        assert!(two_materials(&h, prep, &two, &hit_with(&from(-125.0))));
        // a hole counts as seen from HOLE_SEEN of its contour on
        let hole1 = |f: f64| {
            move |x: f64| {
                if x > -75.0 {
                    1.0
                } else if x > -125.0 {
                    f
                } else {
                    0.0
                }
            }
        };
        assert!(two_materials(&h, prep, &two, &hit_with(&hole1(0.8))));
        assert!(!two_materials(&h, prep, &two, &hit_with(&hole1(0.5))));
    }

    #[test]
    fn a_face_running_on_past_a_crossing_edge_is_no_shorter_part() {
        // the scene of `an_edge_beyond_one_side_only_is_no_occluder` (the
        // slat7 laid over a slat5 from its left end, an edge beyond one of
        // its sides at the slat5's right end, x = 125), now in colour: when
        // the blue face shows on past that edge the part runs on under
        // something crossing it; when the table shows there it ends
        let (rec, h, o) = slat5_with_an_edge_beyond_one_side();
        let params = RecognitionParams::default();
        let ev = ImageEvidence::new(None, &o.edges, &o.features, &params.grouping);
        let prep = &rec.parts[0];
        // the face blue for x in −125…`to`, `between` over x in 125…`x1`
        let paint = |to: f64, between: Option<(image::Rgb<u8>, f64)>| {
            paint_in(&o.h5, |u| {
                if u[1].abs() > 20.0 || u[0] < -125.0 || u[0] > to {
                    return TABLE;
                }
                if let Some((c, x1)) = between {
                    if (125.0..x1).contains(&u[0]) {
                        return c;
                    }
                }
                if in_hole_of(5, u) {
                    TABLE
                } else {
                    BLUE
                }
            })
        };
        // the table beyond the slat5's end: a shorter part
        let ends = paint(125.0, None);
        assert!(shorter_part(&h, prep, &ev.omap, Some(&ends), &|_| false));
        // the face on as far as the slat7's end
        let on = paint(225.0, None);
        assert!(!shorter_part(&h, prep, &ev.omap, Some(&on), &|_| false));
        // on past a grey occluder crossing it over x = 125…175
        let under = paint(225.0, Some((GREY, 175.0)));
        assert!(!shorter_part(&h, prep, &ev.omap, Some(&under), &|_| false));
        // a sliver of blue at the far end (under FACE_RUNS_ON of the face
        // beyond) is no part running on
        let sliver = paint(225.0, Some((TABLE, 210.0)));
        assert!(shorter_part(&h, prep, &ev.omap, Some(&sliver), &|_| false));
    }

    /// `s`'s pieces outside the strip `|n·p| <= half` (`n` a unit normal).
    fn outside_strip(s: &Segment, n: [f64; 2], half: f64) -> Vec<Segment> {
        let f = |p: [f64; 2]| n[0] * p[0] + n[1] * p[1];
        let (f0, f1) = (f(s.p0), f(s.p1));
        if (f1 - f0).abs() < 1e-9 {
            return if f0.abs() > half { vec![*s] } else { vec![] };
        }
        let (ta, tb) = ((-half - f0) / (f1 - f0), (half - f0) / (f1 - f0));
        let (lo, hi) = (ta.min(tb), ta.max(tb));
        let at = |t: f64| {
            [
                s.p0[0] + t * (s.p1[0] - s.p0[0]),
                s.p0[1] + t * (s.p1[1] - s.p0[1]),
            ]
        };
        [(0.0, lo.min(1.0)), (hi.max(0.0), 1.0)]
            .iter()
            .filter(|(a, b)| b - a > 1e-3)
            .filter_map(|&(a, b)| Segment::new(at(a), at(b)))
            .collect()
    }

    /// Two slat7s crossing at their middles (image point (320, 240)), at
    /// 10° and at 70°, the latter on top: the one beneath shows its contour
    /// outside the top one only (its middle hole is the top one's). With
    /// `cover_top_end` the top one's end beyond x = 125 (its last hole)
    /// lies under an occluder whose edge crosses it there.
    /// The four sides of a 160 × 160 square occluder whose left side is at
    /// x = `cut`, centred on the x axis, reference frame.
    /// `image_from_model` of the part laid `dx` reference pixels along its
    /// axis from where `h` puts it (`h`: image from the part's own frame,
    /// `reference`: the learned model's frame from the part's own).
    fn shifted_pose(h: &Homography, reference: &Homography, dx: f64) -> Homography {
        let shift = similarity(0.0, 1.0, dx, 0.0);
        Homography::new(h.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap())
            .unwrap()
    }

    fn occluder_square(cut: f64) -> Vec<Segment> {
        let sq = [
            [cut, -80.0],
            [cut + 160.0, -80.0],
            [cut + 160.0, 80.0],
            [cut, 80.0],
        ];
        (0..4)
            .map(|i| Segment::new(sq[i], sq[(i + 1) % 4]).unwrap())
            .collect()
    }

    fn crossing_slats(cover_top_end: bool) -> Primitives {
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let hb = similarity(70.0, 1.0, 320.0, 240.0);
        let mut top = Primitives::default();
        // the top slat's own frame: its end x > 125 under a square
        let cut = if cover_top_end { 125.0 } else { f64::INFINITY };
        for l in &slat7.lines {
            let (a, b) = (l.p0, l.p1);
            if a[0] >= cut && b[0] >= cut {
                continue;
            }
            let clip = |p: [f64; 2]| [p[0].min(cut), p[1]];
            top.lines.extend(Segment::new(clip(a), clip(b)));
        }
        top.conics.extend(
            slat7
                .conics
                .iter()
                .filter(|c| c.ellipse.center[0] < cut)
                .cloned(),
        );
        if cover_top_end {
            top.lines.extend(occluder_square(cut));
        }
        let mut scene = map_prims(&top, &hb);
        // the top slat's axis normal, image frame
        let (s, c) = 70f64.to_radians().sin_cos();
        let n = [-s, c];
        let off = |p: [f64; 2]| [p[0] - 320.0, p[1] - 240.0];
        let back = |p: [f64; 2]| [p[0] + 320.0, p[1] + 240.0];
        let beneath = map_prims(&slat7, &similarity(10.0, 1.0, 320.0, 240.0));
        for l in &beneath.lines {
            let local = Segment::new(off(l.p0), off(l.p1)).unwrap();
            for piece in outside_strip(&local, n, 20.0) {
                scene
                    .lines
                    .push(Segment::new(back(piece.p0), back(piece.p1)).unwrap());
            }
        }
        scene.conics.extend(beneath.conics.iter().filter(|cn| {
            let q = off(cn.ellipse.center);
            (n[0] * q[0] + n[1] * q[1]).abs() > 20.0 + 7.5
        }));
        scene
    }

    /// Whether `r` holds a slat7 centred at (320, 240) with its axis at
    /// `want` degrees (mod 180).
    fn found_at(r: &Recognition, want: f64) -> bool {
        r.detections.iter().any(|d| {
            let da = (d.angle_deg - want).rem_euclid(180.0);
            d.part == "slat7" && dist(d.center, [320.0, 240.0]) < 3.0 && da.min(180.0 - da) < 2.0
        })
    }

    #[test]
    fn two_slats_crossing_at_their_middles_are_both_found() {
        // neither seen whole (the top one's end covered, the one beneath
        // crossed by it): they share the centre, but a pose of one is no
        // duplicate of the other, and refined they must not merge
        let (rec, _) = slat7_recognizer();
        let params = RecognitionParams::default();
        let scene = crossing_slats(true);
        assert_eq!(scene.conics.len(), 6 + 6);
        assert_eq!(scene.lines.len(), 3 + 4 + 6);
        let (edges, features) = view_of(&scene, 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert_eq!(r.detections.len(), 2, "{:?}", r.detections);
        assert!(found_at(&r, 10.0), "{:?}", r.detections);
        assert!(found_at(&r, 70.0), "{:?}", r.detections);
    }

    #[test]
    fn a_slat_crossing_one_seen_whole_at_its_middle_is_found() {
        // the top slat seen whole: the one beneath, centred on the same
        // point, is still another instance
        let (rec, _) = slat7_recognizer();
        let params = RecognitionParams::default();
        let (edges, features) = view_of(&crossing_slats(false), 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &params);
        assert_eq!(r.detections.len(), 2, "{:?}", r.detections);
        assert!(found_at(&r, 10.0), "{:?}", r.detections);
        assert!(found_at(&r, 70.0), "{:?}", r.detections);
    }
}
