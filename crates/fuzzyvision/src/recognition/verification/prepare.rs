//! Parts prepared for verification: contour samples, hole rings, end and
//! side checks, interior probes, and the polygon helpers they use.

use crate::recognition::configurations::{Conic, Primitives};
use crate::recognition::model_base::PartModel;

/// Sample spacing along model contours, reference pixels.
pub(super) const SAMPLE_STEP: f64 = 2.0;

/// A sample of a model contour: position and unit tangent, reference frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    pub(super) p: [f64; 2],
    pub(super) t: [f64; 2],
}

/// A part prepared for verification.
#[derive(Debug, Clone)]
pub(super) struct Prepared {
    pub(super) prims: Primitives,
    pub(super) samples: Vec<Sample>,
    pub(super) extensions: Vec<Sample>,
    /// One per end of every long line: its extension samples and the model's
    /// end contour there.
    pub(super) ends: Vec<EndCheck>,
    /// Points of the part's top face away from every model contour, where a
    /// visible part shows no edge (see [`interior_probes`]).
    pub(super) interior: Vec<[f64; 2]>,
    /// The long sides of an elongated part (see [`unexplained_side_end`](super::contradictions::unexplained_side_end)).
    pub(super) sides: Vec<SideCheck>,
    /// `samples[..line_samples]` are the lines', the rest the conics'.
    pub(super) line_samples: usize,
    /// Per model line, its samples `samples[a..b]` (together
    /// `samples[..line_samples]`, in order): points of one line with one
    /// tangent, whose projections share one normal.
    pub(super) line_runs: Vec<(usize, usize)>,
    /// The holes through the part's face, with a ring of probes on the face
    /// around each (see [`two_materials`](super::contradictions::two_materials)).
    pub(super) holes: Vec<HoleRing>,
    pub(super) outline_area: f64,
    /// The part's centre, reference frame (which side of a line is inside).
    pub(super) center: [f64; 2],
    /// Openings through the part (a tyre's bore), through which what lies
    /// under it shows: every model conic lying inside the outline and at
    /// least [`OPENING_MIN_SIZE`] of the part's size, shrunk by
    /// [`OPENING_SHRINK`] about its centre (from an oblique view the bore's
    /// wall hides its rim), reference frame. A narrow hole (a rim's hub, a
    /// nut's thread) is too deep for its width to show what lies under it.
    pub(super) openings: Vec<Vec<[f64; 2]>>,
}

/// Openings' polygons keep this fraction of their conic's size.
const OPENING_SHRINK: f64 = 0.6;
/// An opening's conic is at least this fraction of the part's size (the
/// radius of a disc of its outline's area).
const OPENING_MIN_SIZE: f64 = 0.4;

/// A hole through a part's face: its contour samples
/// `samples[range.0..range.1]` and probes on the face around it
/// ([`HOLE_RING`] hole sizes from its centre), reference frame.
#[derive(Debug, Clone)]
pub(super) struct HoleRing {
    pub(super) range: (usize, usize),
    pub(super) ring: Vec<[f64; 2]>,
    /// Probes inside the hole (its centre and a ring at
    /// [`HOLE_WINDOW`] of its size), where what lies under the part shows.
    pub(super) window: Vec<[f64; 2]>,
}

/// Radius of the probe ring inside a hole, fraction of the hole's size:
/// well clear of its rim and of the wall an oblique view shows.
pub(super) const HOLE_WINDOW: f64 = 0.35;

/// An end of a long model line: the extension samples beyond it
/// (`extensions[ext.0..ext.1]`) and the indices into `samples` of the
/// crosswise model line samples closing the part there (the short end of a
/// slat).
#[derive(Debug, Clone)]
pub(super) struct EndCheck {
    pub(super) ext: (usize, usize),
    pub(super) end: Vec<usize>,
    /// Where the line ends and the outward direction there, reference frame.
    pub(super) at: [f64; 2],
    pub(super) out: [f64; 2],
    /// The long line's length, reference pixels.
    pub(super) length: f64,
    /// Where the model's row of holes would put its next hole beyond this
    /// end (centre and size, reference frame): the hole nearest the end
    /// moved on by the spacing of the last two (see [`hole_beyond_end`](super::contradictions::hole_beyond_end)).
    pub(super) next_hole: Option<([f64; 2], f64)>,
    /// The end contour's extent across the line (its extreme samples'
    /// offsets along `[out[1], −out[0]]` from `at`; empty when it has none).
    pub(super) across: (f64, f64),
    /// Probes just beyond the end, across the middle 60 % of its width
    /// (reference frame): where a part ending here shows what lies beyond
    /// it, and a part continuing shows its own face (see
    /// [`face_beyond_end`](super::contradictions::face_beyond_end)).
    pub(super) beyond: Vec<[f64; 2]>,
}

impl EndCheck {
    /// The end contour's width across the line (≤ 0 when it has none).
    pub(super) fn width(&self) -> f64 {
        self.across.1 - self.across.0
    }

    /// Whether the line is at least [`ELONGATED`] times as long as the end
    /// is wide: the end of a part that can be a longer version of a shorter one.
    pub(super) fn of_elongated_part(&self) -> bool {
        let w = self.width();
        w > 0.0 && self.length >= ELONGATED * w
    }
}

/// A long side of an elongated part: its samples `samples[range.0..range.1]`
/// from `p0` on, its unit direction and the outward unit normal.
#[derive(Debug, Clone)]
pub(super) struct SideCheck {
    pub(super) range: (usize, usize),
    /// Spacing of its samples, reference pixels.
    pub(super) step: f64,
    pub(super) p0: [f64; 2],
    pub(super) t: [f64; 2],
    pub(super) out: [f64; 2],
}

/// A part at least this many times longer than its end is wide can be a
/// longer version of a shorter part (a 7-hole slat of a 5-hole one): its
/// ends are checked for a shorter part's end inside it ([`shorter_end_inside`](super::contradictions::shorter_end_inside)).
pub(super) const ELONGATED: f64 = 3.0;
pub(super) fn polygon_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    let mut a = 0.0;
    for i in 0..n {
        let (u, v) = (p[i], p[(i + 1) % n]);
        a += u[0] * v[1] - v[0] * u[1];
    }
    0.5 * a
}

pub(super) fn prepare(part: &PartModel) -> Prepared {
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
    let mut line_runs = Vec::new();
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
        let first = samples.len();
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64 * l.length;
            samples.push(Sample {
                p: [l.p0[0] + s * t[0], l.p0[1] + s * t[1]],
                t,
            });
        }
        line_runs.push((first, samples.len()));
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
            let mut check = EndCheck {
                ext: (a, b),
                across: end_extent(&samples, &end, e, out),
                end,
                at: e,
                out,
                length: len,
                next_hole: next_hole(&prims, e, out),
                beyond: Vec::new(),
            };
            check.beyond = beyond_end(&samples, &check);
            check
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
            let r = HOLE_WINDOW * c.size();
            let window = std::iter::once(c.ellipse.center)
                .chain((0..6).map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 6.0;
                    [
                        c.ellipse.center[0] + r * a.cos(),
                        c.ellipse.center[1] + r * a.sin(),
                    ]
                }))
                .collect();
            holes.push(HoleRing {
                range: (start, samples.len()),
                ring,
                window,
            });
        }
    }
    let interior = interior_probes(part, &prims);
    let part_size = (polygon_area(&part.outline).abs() / std::f64::consts::PI).sqrt();
    let openings = prims
        .conics
        .iter()
        .filter(|c| c.size() >= OPENING_MIN_SIZE * part_size)
        .filter_map(|c| {
            let e = &c.ellipse;
            let ring = |scale: f64| -> Vec<[f64; 2]> {
                (0..24)
                    .map(|k| {
                        let p = e.point_at(k as f64 * std::f64::consts::TAU / 24.0);
                        [
                            e.center[0] + scale * (p[0] - e.center[0]),
                            e.center[1] + scale * (p[1] - e.center[1]),
                        ]
                    })
                    .collect()
            };
            // the conic bounding the part (a tyre's rim) is no opening
            let inside = ring(1.1).iter().all(|&q| inside_polygon(&part.outline, q));
            inside.then(|| ring(OPENING_SHRINK))
        })
        .collect();
    Prepared {
        openings,
        sides,
        line_samples,
        line_runs,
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

/// The extent across the line ending at `e` (outward `out`) of the end
/// contour samples `end`: the least and greatest offset along
/// `[out[1], −out[0]]` (an empty range, `(∞, −∞)`, for none).
fn end_extent(samples: &[Sample], end: &[usize], e: [f64; 2], out: [f64; 2]) -> (f64, f64) {
    end.iter()
        .map(|&k| (samples[k].p[0] - e[0]) * out[1] - (samples[k].p[1] - e[1]) * out[0])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| {
            (lo.min(a), hi.max(a))
        })
}

/// The probes of [`EndCheck::beyond`] for end `e` of an elongated part
/// (none otherwise, or with fewer than three end contour samples): a
/// quarter and a half of the end's width beyond its outermost sample, at
/// the middle of the end and 0.15 and 0.3 of the width to either side.
fn beyond_end(samples: &[Sample], e: &EndCheck) -> Vec<[f64; 2]> {
    if e.end.len() < 3 || !e.of_elongated_part() {
        return Vec::new();
    }
    let (out, n) = (e.out, [e.out[1], -e.out[0]]);
    let tip = e
        .end
        .iter()
        .map(|&k| (samples[k].p[0] - e.at[0]) * out[0] + (samples[k].p[1] - e.at[1]) * out[1])
        .fold(f64::MIN, f64::max);
    let (w, mid) = (e.width(), 0.5 * (e.across.0 + e.across.1));
    let mut probes = Vec::new();
    for along in [0.25, 0.5] {
        for across in [-0.3, -0.15, 0.0, 0.15, 0.3] {
            let a = tip + along * w;
            let c = mid + across * w;
            probes.push([
                e.at[0] + a * out[0] + c * n[0],
                e.at[1] + a * out[1] + c * n[1],
            ]);
        }
    }
    probes
}

/// Ring probes around a predicted hole, in hole sizes from its centre.
pub(super) const HOLE_RING: f64 = 1.7;
/// The next hole of the model's row of holes beyond the end at `e` with
/// outward direction `out`: the two holes nearest the end, if they are of
/// one size and lie along `out`, give the spacing; the next hole is the
/// nearest moved on by it. `None` for fewer than two holes.
pub(super) fn next_hole(prims: &Primitives, e: [f64; 2], out: [f64; 2]) -> Option<([f64; 2], f64)> {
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

/// The bounding box `[x0, y0, x1, y1]` of `poly` (empty, x0 > x1, for no points).
pub(super) fn outline_box(poly: &[[f64; 2]]) -> [f64; 4] {
    poly.iter().fold(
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
}

/// `p` lies in the box `b` (see [`outline_box`]): a point outside an
/// outline's box is never [`inside_polygon`] it, so the box is a quick test first.
pub(super) fn in_box(b: &[f64; 4], p: [f64; 2]) -> bool {
    p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3]
}

pub(super) fn inside_polygon(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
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

/// Distance of `p` from the segment `a`–`b`.
pub(super) fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    // the same bits as `dist` to the nearest point
    segment_distance_squared(a, b, p).sqrt()
}

/// [`segment_distance`] squared (for comparisons against a limit, no root).
pub(super) fn segment_distance_squared(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * d[0], a[1] + t * d[1]];
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
}

/// A grid of points on the part's top face: inside the outline, at least
/// [`INTERIOR_MARGIN`] from the outline, from every model line and outside
/// every model ellipse grown by the margin (a hole shows what lies beneath).
pub(super) fn interior_probes(part: &PartModel, prims: &Primitives) -> Vec<[f64; 2]> {
    let o = &part.outline;
    if o.len() < 3 {
        return Vec::new();
    }
    let [x0, y0, x1, y1] = outline_box(o);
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
