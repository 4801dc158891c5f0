//! Grouping of features into the configurations the paper indexes: a conic with three lines, and a pair of conics.
//!
//! **Locality.** Features of one part lie near each other, so a conic is
//! grouped only with lines whose segment comes within
//! `line_radius × semi-major axis` of its centre (at most the
//! `max_lines_per_conic` nearest, each at least `min_line_length` semi-major
//! axes long and not cutting the conic), and with conics whose centre lies
//! within `pair_radius × (a₁ + a₂)` (at most the `max_pairs_per_conic`
//! nearest, concentric ones included). A scene with `E` ellipses thus yields
//! at most `E·(C(6,3) + 4)` configurations: thousands, not millions.
//!
//! **Canonical order.** The three lines of a conic–three-line configuration
//! are sorted counter-clockwise on screen (by the angle, around the conic's
//! centre, of the point of each segment nearest to it; y down, so ascending
//! `atan2(dy, dx)`). A homography that keeps the orientation of the plane
//! (every camera looking at the part's top face) keeps this cyclic order but
//! not its starting line, so the recogniser queries the index with the three
//! cyclic rotations of the measured order (the invariants are computed once
//! and only permuted). A conic pair is unordered: swapping the conics swaps
//! its two invariants, so both orders are queried.
//!
//! **The fallback: a conic between two lines.** A slat whose ends and
//! neighbouring holes are hidden may show nothing but one hole between its
//! two sides: no three lines near it, no second conic. For such conics
//! ([`group_two_lines`]) the conic is grouped with every two of its lines
//! (chosen as for three lines) that run nearly parallel with the conic's
//! centre between them — one invariant, `I(C, l1, l2)` (Eq. 3), symmetric
//! in the lines; the lines are ordered by the angle of their nearest point
//! around the conic and both orders are queried (a half turn swaps them).
//! Learning measures it for every conic of the model; recognition only for
//! the conics that no configuration of the paper's two kinds made a
//! hypothesis of, since one invariant fires the rules of every hole of
//! every slat (each such hypothesis costs a verification).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::features::Features;
use crate::geometry::Ellipse;
use crate::invariants;

/// A line segment with its homogeneous line (unit normal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// First endpoint, pixels.
    pub p0: [f64; 2],
    /// Second endpoint, pixels.
    pub p1: [f64; 2],
    /// `(a, b, c)`, `a² + b² = 1`, `ax + by + c = 0`.
    pub line: Vector3<f64>,
    /// Length, pixels.
    pub length: f64,
}

impl Segment {
    /// From two distinct endpoints; `None` when they coincide or are not finite.
    pub fn new(p0: [f64; 2], p1: [f64; 2]) -> Option<Segment> {
        let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
        let length = (dx * dx + dy * dy).sqrt();
        if !(length.is_finite() && length > 1e-9) {
            return None;
        }
        let (a, b) = (-dy / length, dx / length);
        let c = -(a * p0[0] + b * p0[1]);
        Some(Segment {
            p0,
            p1,
            line: Vector3::new(a, b, c),
            length,
        })
    }

    /// Point of the segment nearest to `p`.
    pub fn nearest_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (self.p1[0] - self.p0[0], self.p1[1] - self.p0[1]);
        let t = (((p[0] - self.p0[0]) * dx + (p[1] - self.p0[1]) * dy)
            / (self.length * self.length))
            .clamp(0.0, 1.0);
        [self.p0[0] + t * dx, self.p0[1] + t * dy]
    }

    /// Distance from `p` to the segment.
    pub fn distance_to(&self, p: [f64; 2]) -> f64 {
        let q = self.nearest_point(p);
        ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt()
    }

    /// Direction angle in [0, π).
    pub fn angle_rad(&self) -> f64 {
        (self.p1[1] - self.p0[1])
            .atan2(self.p1[0] - self.p0[0])
            .rem_euclid(std::f64::consts::PI)
    }

    /// Midpoint.
    pub fn midpoint(&self) -> [f64; 2] {
        [
            0.5 * (self.p0[0] + self.p1[0]),
            0.5 * (self.p0[1] + self.p1[1]),
        ]
    }
}

/// An ellipse with its conic matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conic {
    /// Centre–axes–angle form.
    pub ellipse: Ellipse,
    /// Conic matrix (unit Frobenius norm).
    pub conic: Matrix3<f64>,
}

impl Conic {
    /// From an ellipse.
    pub fn new(ellipse: Ellipse) -> Conic {
        Conic {
            conic: ellipse.to_conic(),
            ellipse,
        }
    }

    /// Distance from the centre to the ellipse along the unit direction `u`.
    pub fn radius_along(&self, u: [f64; 2]) -> f64 {
        let (s, c) = self.ellipse.angle_rad.sin_cos();
        let (a, b) = (self.ellipse.semi_axes[0], self.ellipse.semi_axes[1]);
        let x = c * u[0] + s * u[1];
        let y = -s * u[0] + c * u[1];
        1.0 / ((x * x) / (a * a) + (y * y) / (b * b)).sqrt()
    }

    /// Geometric-mean radius `√(ab)`.
    pub fn size(&self) -> f64 {
        (self.ellipse.semi_axes[0] * self.ellipse.semi_axes[1]).sqrt()
    }
}

/// The lines and conics of one image (or one part model), as used by grouping.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Primitives {
    /// Line segments.
    pub lines: Vec<Segment>,
    /// Ellipses.
    pub conics: Vec<Conic>,
}

impl Primitives {
    /// From fitted features (degenerate ones are skipped, indices are kept
    /// dense — `lines[i]` here need not be `features.lines[i]`).
    pub fn from_features(features: &Features) -> Primitives {
        let lines = features
            .lines
            .iter()
            .filter_map(|l| Segment::new(l.p0, l.p1))
            .collect();
        let conics = features
            .ellipses
            .iter()
            .filter_map(|e| {
                Ellipse::new(e.center, e.semi_axes[0], e.semi_axes[1], e.angle_rad).ok()
            })
            .map(Conic::new)
            .collect();
        Primitives { lines, conics }
    }
}

/// A configuration: indices into a [`Primitives`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Configuration {
    /// A conic and three lines (three invariants, Eqs. 4–6), lines in canonical order.
    ConicThreeLines {
        /// The conic.
        conic: usize,
        /// The lines, counter-clockwise around the conic.
        lines: [usize; 3],
    },
    /// A pair of conics (two invariants).
    ConicPair {
        /// The conics.
        conics: [usize; 2],
    },
    /// A conic between two nearly parallel lines, one on either side (one
    /// invariant, Eq. 3): a slat's hole between its two sides, a nut's hole
    /// between opposite sides of its hexagon. Not one of the paper's kinds:
    /// the fallback for a conic that no richer configuration made a
    /// hypothesis of (see the module docs).
    ConicTwoLines {
        /// The conic.
        conic: usize,
        /// The lines, in the order of the angle of their nearest points around the conic.
        lines: [usize; 2],
    },
}

/// Kinds of configuration (one index per kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConfigKind {
    /// Conic with three lines.
    ConicThreeLines,
    /// Pair of conics.
    ConicPair,
    /// Conic between two lines.
    ConicTwoLines,
}

impl ConfigKind {
    /// Number of independent invariants.
    pub fn invariant_count(self) -> usize {
        match self {
            ConfigKind::ConicThreeLines => 3,
            ConfigKind::ConicPair => 2,
            ConfigKind::ConicTwoLines => 1,
        }
    }

    /// Number of orders in which a measured configuration is queried.
    pub fn orders(self) -> usize {
        match self {
            ConfigKind::ConicThreeLines => 3,
            ConfigKind::ConicPair | ConfigKind::ConicTwoLines => 2,
        }
    }
}

impl Configuration {
    /// Its kind.
    pub fn kind(&self) -> ConfigKind {
        match self {
            Configuration::ConicThreeLines { .. } => ConfigKind::ConicThreeLines,
            Configuration::ConicPair { .. } => ConfigKind::ConicPair,
            Configuration::ConicTwoLines { .. } => ConfigKind::ConicTwoLines,
        }
    }

    /// The configuration with its parts permuted into query order `order`
    /// (cyclic rotation of the lines, or swap of the conics or of the two lines).
    pub fn reordered(&self, order: usize) -> Configuration {
        match *self {
            Configuration::ConicThreeLines { conic, lines } => Configuration::ConicThreeLines {
                conic,
                lines: [
                    lines[order % 3],
                    lines[(order + 1) % 3],
                    lines[(order + 2) % 3],
                ],
            },
            Configuration::ConicPair { conics } => Configuration::ConicPair {
                conics: if order % 2 == 0 {
                    conics
                } else {
                    [conics[1], conics[0]]
                },
            },
            Configuration::ConicTwoLines { conic, lines } => Configuration::ConicTwoLines {
                conic,
                lines: if order % 2 == 0 {
                    lines
                } else {
                    [lines[1], lines[0]]
                },
            },
        }
    }

    /// The conics of the configuration.
    pub fn conics(&self) -> &[usize] {
        match self {
            Configuration::ConicThreeLines { conic, .. }
            | Configuration::ConicTwoLines { conic, .. } => std::slice::from_ref(conic),
            Configuration::ConicPair { conics } => conics,
        }
    }

    /// Its invariants in its own order; `None` for a degenerate configuration.
    pub fn invariants(&self, prims: &Primitives) -> Option<Vec<f64>> {
        let v = match *self {
            Configuration::ConicThreeLines { conic, lines } => {
                let c = &prims.conics.get(conic)?.conic;
                let ls = [
                    prims.lines.get(lines[0])?.line,
                    prims.lines.get(lines[1])?.line,
                    prims.lines.get(lines[2])?.line,
                ];
                invariants::conic_three_lines(c, &ls).ok()?.to_vec()
            }
            Configuration::ConicPair { conics } => {
                let c1 = &prims.conics.get(conics[0])?.conic;
                let c2 = &prims.conics.get(conics[1])?.conic;
                invariants::conic_pair(c1, c2).ok()?.to_vec()
            }
            Configuration::ConicTwoLines { conic, lines } => {
                let c = &prims.conics.get(conic)?.conic;
                let (l1, l2) = (
                    &prims.lines.get(lines[0])?.line,
                    &prims.lines.get(lines[1])?.line,
                );
                vec![invariants::conic_two_lines(c, l1, l2).ok()?]
            }
        };
        v.iter().all(|x| x.is_finite()).then_some(v)
    }
}

/// Permutes the invariants of a configuration measured in canonical order
/// into those of query order `order` (see [`Configuration::reordered`]).
pub fn reorder_invariants(kind: ConfigKind, inv: &[f64], order: usize) -> [f64; 3] {
    match kind {
        // (I01, I02, I12) → rotation 1: (I12, I01, I02); rotation 2: (I02, I12, I01).
        ConfigKind::ConicThreeLines => match order % 3 {
            0 => [inv[0], inv[1], inv[2]],
            1 => [inv[2], inv[0], inv[1]],
            _ => [inv[1], inv[2], inv[0]],
        },
        ConfigKind::ConicPair => {
            if order % 2 == 0 {
                [inv[0], inv[1], 0.0]
            } else {
                [inv[1], inv[0], 0.0]
            }
        }
        // I(C, l1, l2) is symmetric in the lines
        ConfigKind::ConicTwoLines => [inv[0], 0.0, 0.0],
    }
}

/// A configuration measured in an image: its invariants in canonical order.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// The configuration (canonical order).
    pub configuration: Configuration,
    /// Its invariants (3 or 2 values).
    pub invariants: Vec<f64>,
}

/// Parameters of grouping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupingParams {
    /// Lines are grouped with a conic when their segment comes within this
    /// many semi-major axes of its centre.
    pub line_radius: f64,
    /// At most this many nearest lines per conic.
    pub max_lines_per_conic: usize,
    /// Lines shorter than this many semi-major axes are not grouped.
    pub min_line_length: f64,
    /// Lines shorter than this are not grouped, pixels.
    pub min_line_length_px: f64,
    /// Conics are paired when their centres are within this many `(a₁ + a₂)`.
    pub pair_radius: f64,
    /// At most this many nearest partner conics per conic.
    pub max_pairs_per_conic: usize,
    /// Conics with a semi-minor axis below this are not used, pixels.
    pub min_semi_minor_px: f64,
    /// Minimum normalised tangency of a grouped line (see [`invariants::tangency`]).
    pub min_tangency: f64,
    /// Concentric completion ([`Primitives::complete_concentric`]): around
    /// each conic, concentric conics up to this ratio of sizes (either way)
    /// are searched for in the edge points; ≤ 1 switches it off.
    #[serde(default = "default_concentric_max_ratio")]
    pub concentric_max_ratio: f64,
    /// Hole refinement ([`Primitives::refine_holes`], before concentric
    /// completion): a conic that is the lit opening of a hole narrowed by
    /// its wall's shadow is replaced by the hole's top-face rim.
    #[serde(default = "default_refine_holes")]
    pub refine_holes: bool,
    /// The two lines of a conic–two-line configuration ([`group_two_lines`])
    /// differ in direction by at most this, degrees.
    #[serde(default = "default_two_lines_max_angle_deg")]
    pub two_lines_max_angle_deg: f64,
    /// … and are each at least this many semi-major axes long: with one
    /// invariant, the pose rests on the lines' directions.
    #[serde(default = "default_two_lines_min_length")]
    pub two_lines_min_length: f64,
}

fn default_two_lines_min_length() -> f64 {
    // a slat's side runs a hole's pitch, 6.7 semi-major axes, past each hole
    3.0
}

fn default_two_lines_max_angle_deg() -> f64 {
    // a slat's sides, or a hexagon's opposite sides, seen in perspective
    // from up to 75° off the normal converge by a few degrees only
    20.0
}

fn default_refine_holes() -> bool {
    true
}

fn default_concentric_max_ratio() -> f64 {
    // the catalogue's largest is a rim's 5.5 (outer edge / hole), up to
    // about 6.9 measured when the hole's wall narrows its opening
    7.0
}

impl Default for GroupingParams {
    fn default() -> Self {
        GroupingParams {
            line_radius: 4.5,
            max_lines_per_conic: 6,
            min_line_length: 1.0,
            min_line_length_px: 6.0,
            pair_radius: 4.0,
            max_pairs_per_conic: 4,
            min_semi_minor_px: 2.0,
            min_tangency: 1e-4,
            concentric_max_ratio: default_concentric_max_ratio(),
            refine_holes: default_refine_holes(),
            two_lines_max_angle_deg: default_two_lines_max_angle_deg(),
            two_lines_min_length: default_two_lines_min_length(),
        }
    }
}

/// The lines grouped with conic `ci`: segments within `line_radius`
/// semi-major axes of its centre, long enough, not cutting it; the
/// `max_lines_per_conic` nearest, as (distance, line, angle of the segment's
/// nearest point around the centre).
fn near_lines(prims: &Primitives, ci: usize, params: &GroupingParams) -> Vec<(f64, usize, f64)> {
    let c = &prims.conics[ci];
    let centre = c.ellipse.center;
    let a = c.ellipse.semi_axes[0];
    let b = c.ellipse.semi_axes[1];
    let reach = params.line_radius * a;
    let min_len = (params.min_line_length * a).max(params.min_line_length_px);
    let mut near: Vec<(f64, usize, f64)> = prims
        .lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.length >= min_len)
        .filter(|(_, l)| {
            // the segment's nearest point lies in its bounding box: a box
            // clearly beyond `reach` (a margin far above rounding) cannot
            // pass the test below, so the division is spared
            let gap = |v: f64, e0: f64, e1: f64| (e0.min(e1) - v).max(v - e0.max(e1)).max(0.0);
            let (gx, gy) = (
                gap(centre[0], l.p0[0], l.p1[0]),
                gap(centre[1], l.p0[1], l.p1[1]),
            );
            gx * gx + gy * gy <= (reach * (1.0 + 1e-6)).powi(2)
        })
        .filter_map(|(li, l)| {
            let d = l.distance_to(centre);
            let d_line = (l.line[0] * centre[0] + l.line[1] * centre[1] + l.line[2]).abs();
            (d <= reach && d_line > b).then(|| {
                let q = l.nearest_point(centre);
                (d, li, (q[1] - centre[1]).atan2(q[0] - centre[0]))
            })
        })
        .collect();
    near.sort_by(|x, y| x.0.total_cmp(&y.0));
    near.truncate(params.max_lines_per_conic);
    near
}

/// Conic–two-line configurations ([`Configuration::ConicTwoLines`]) of the
/// given conics: each conic with every two of its grouped lines (as for
/// three lines) that run within `two_lines_max_angle_deg` of each other
/// with the conic's centre between them, each at least
/// `two_lines_min_length` semi-major axes long. One invariant only, so it tells
/// a slat's hole from another slat's, or from a nut's, hardly at all; it is
/// measured for the conics that would otherwise go without a hypothesis —
/// a slat's middle hole whose neighbours and ends are hidden — and the
/// verification tells the parts apart.
pub fn group_two_lines(
    prims: &Primitives,
    conics: &[usize],
    params: &GroupingParams,
) -> Vec<Measured> {
    let mut out = Vec::new();
    let max_angle = params.two_lines_max_angle_deg.to_radians();
    for &ci in conics {
        let Some(c) = prims.conics.get(ci) else {
            continue;
        };
        if c.ellipse.semi_axes[1] < params.min_semi_minor_px {
            continue;
        }
        let centre = c.ellipse.center;
        let min_len = params.two_lines_min_length * c.ellipse.semi_axes[0];
        let mut near = near_lines(prims, ci, params);
        near.retain(|&(_, li, _)| prims.lines[li].length >= min_len);
        // canonical order: by the angle of the nearest point, as for three lines
        near.sort_by(|x, y| x.2.total_cmp(&y.2));
        for i in 0..near.len() {
            for j in i + 1..near.len() {
                let (a, b) = (&prims.lines[near[i].1], &prims.lines[near[j].1]);
                let cos = a.line[0] * b.line[0] + a.line[1] * b.line[1];
                if cos.abs() < max_angle.cos() {
                    continue;
                }
                // the centre between them: on opposite sides once the
                // normals point the same way
                let side = |l: &Segment| l.line[0] * centre[0] + l.line[1] * centre[1] + l.line[2];
                if side(a) * side(b) * cos.signum() >= 0.0 {
                    continue;
                }
                let cfg = Configuration::ConicTwoLines {
                    conic: ci,
                    lines: [near[i].1, near[j].1],
                };
                if let Some(inv) = cfg.invariants(prims) {
                    let tangent = [a, b].iter().any(|l| {
                        invariants::tangency(&c.conic, &l.line)
                            .map_or(true, |t| t < params.min_tangency)
                    });
                    if !tangent {
                        out.push(Measured {
                            configuration: cfg,
                            invariants: inv,
                        });
                    }
                }
            }
        }
    }
    out
}

/// Groups primitives into configurations and measures their invariants.
/// Degenerate configurations (tangent, concurrent, coincident) are skipped.
pub fn group(prims: &Primitives, params: &GroupingParams) -> Vec<Measured> {
    let mut out = Vec::new();
    let usable: Vec<usize> = (0..prims.conics.len())
        .filter(|&i| prims.conics[i].ellipse.semi_axes[1] >= params.min_semi_minor_px)
        .collect();
    // Conic + three lines.
    for &ci in &usable {
        let c = &prims.conics[ci];
        let near = near_lines(prims, ci, params);
        if near.len() < 3 {
            continue;
        }
        // The conic is conditioned once and each line moved to its frame
        // once (not once per triple): the values are exactly those of
        // `Configuration::invariants` and `tangency_ok`.
        let Ok(cond) = invariants::ConditionedConic::new(&c.conic) else {
            continue;
        };
        let cl: Vec<Option<(Vector3<f64>, bool)>> = near
            .iter()
            .map(|&(_, li, _)| {
                let l = cond.line(&prims.lines[li].line).ok()?;
                Some((l, cond.tangency(&l) >= params.min_tangency))
            })
            .collect();
        let n = near.len();
        for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    let mut tri = [(near[i], i), (near[j], j), (near[k], k)];
                    tri.sort_by(|x, y| x.0 .2.total_cmp(&y.0 .2));
                    let (Some(l0), Some(l1), Some(l2)) = (cl[tri[0].1], cl[tri[1].1], cl[tri[2].1])
                    else {
                        continue;
                    };
                    let Ok(inv) = cond.three_lines(&[l0.0, l1.0, l2.0]) else {
                        continue;
                    };
                    if !(l0.1 && l1.1 && l2.1 && inv.iter().all(|x| x.is_finite())) {
                        continue;
                    }
                    out.push(Measured {
                        configuration: Configuration::ConicThreeLines {
                            conic: ci,
                            lines: [tri[0].0 .1, tri[1].0 .1, tri[2].0 .1],
                        },
                        invariants: inv.to_vec(),
                    });
                }
            }
        }
    }
    // Conic pairs (each unordered pair once).
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for &ci in &usable {
        let c = &prims.conics[ci];
        let mut near: Vec<(f64, usize)> = usable
            .iter()
            .filter(|&&cj| cj != ci)
            .filter_map(|&cj| {
                let o = &prims.conics[cj];
                let d = dist(c.ellipse.center, o.ellipse.center);
                let reach = params.pair_radius * (c.ellipse.semi_axes[0] + o.ellipse.semi_axes[0]);
                (d <= reach).then_some((d, cj))
            })
            .collect();
        near.sort_by(|x, y| x.0.total_cmp(&y.0));
        near.truncate(params.max_pairs_per_conic);
        for (_, cj) in near {
            pairs.push((ci.min(cj), ci.max(cj)));
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    for (ci, cj) in pairs {
        let cfg = Configuration::ConicPair { conics: [ci, cj] };
        if let Some(inv) = cfg.invariants(prims) {
            out.push(Measured {
                configuration: cfg,
                invariants: inv,
            });
        }
    }
    out
}

#[cfg(test)]
fn tangency_ok(prims: &Primitives, cfg: &Configuration, min: f64) -> bool {
    if let Configuration::ConicThreeLines { conic, lines } = cfg {
        let c = &prims.conics[*conic].conic;
        lines
            .iter()
            .all(|&l| invariants::tangency(c, &prims.lines[l].line).is_ok_and(|t| t >= min))
    } else {
        true
    }
}

/// Euclidean distance.
pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A slat-like figure: `n` holes of radius `r` at pitch `p` along x, width `w`.
    pub(crate) fn slat_prims(n: usize, r: f64, p: f64, w: f64, origin: [f64; 2]) -> Primitives {
        let len = p * n as f64;
        let (x0, y0) = (origin[0] - len / 2.0, origin[1] - w / 2.0);
        let (x1, y1) = (origin[0] + len / 2.0, origin[1] + w / 2.0);
        let lines = vec![
            Segment::new([x0 + 5.0, y0], [x1 - 5.0, y0]).unwrap(),
            Segment::new([x1, y0 + 5.0], [x1, y1 - 5.0]).unwrap(),
            Segment::new([x1 - 5.0, y1], [x0 + 5.0, y1]).unwrap(),
            Segment::new([x0, y1 - 5.0], [x0, y0 + 5.0]).unwrap(),
        ];
        let conics = (0..n)
            .map(|i| {
                let x = origin[0] + (i as f64 - (n as f64 - 1.0) / 2.0) * p;
                Conic::new(Ellipse::new([x, origin[1]], r, r, 0.0).unwrap())
            })
            .collect();
        Primitives { lines, conics }
    }

    #[test]
    fn slat_groups_end_holes_with_three_lines_and_neighbours_in_pairs() {
        let prims = slat_prims(5, 7.5, 50.0, 40.0, [300.0, 200.0]);
        let m = group(&prims, &GroupingParams::default());
        let three: Vec<_> = m
            .iter()
            .filter(|c| c.configuration.kind() == ConfigKind::ConicThreeLines)
            .collect();
        let pairs: Vec<_> = m
            .iter()
            .filter(|c| c.configuration.kind() == ConfigKind::ConicPair)
            .collect();
        // only the two end holes see three lines (two sides + the end)
        assert_eq!(three.len(), 2, "{three:?}");
        // adjacent holes only: 4 pairs
        assert_eq!(pairs.len(), 4);
        // the two end-hole configurations are mirror images: same invariants up to rotation
        let a = &three[0].invariants;
        let b = &three[1].invariants;
        let same = (0..3).any(|o| {
            let r = reorder_invariants(ConfigKind::ConicThreeLines, b, o);
            (0..3).all(|i| (r[i] - a[i]).abs() < 1e-9 * (1.0 + a[i].abs()))
        });
        assert!(same, "{a:?} vs {b:?}");
    }

    #[test]
    fn invariants_survive_a_homography_with_the_same_cyclic_order() {
        use crate::geometry::Homography;
        let prims = slat_prims(3, 7.5, 50.0, 40.0, [300.0, 200.0]);
        let h = Homography::new(Matrix3::new(
            0.9, 0.2, 30.0, -0.15, 0.8, 60.0, 0.0004, 0.0007, 1.0,
        ))
        .unwrap();
        let mapped = Primitives {
            lines: prims
                .lines
                .iter()
                .map(|l| {
                    Segment::new(h.apply_xy(l.p0).unwrap(), h.apply_xy(l.p1).unwrap()).unwrap()
                })
                .collect(),
            conics: prims
                .conics
                .iter()
                .map(|c| {
                    let e = Ellipse::from_conic(&h.apply_conic(&c.conic)).unwrap();
                    Conic::new(e)
                })
                .collect(),
        };
        let p = GroupingParams::default();
        let a = group(&prims, &p);
        let b = group(&mapped, &p);
        let three = |m: &[Measured]| {
            m.iter()
                .filter(|c| c.configuration.kind() == ConfigKind::ConicThreeLines)
                .cloned()
                .collect::<Vec<_>>()
        };
        let (ta, tb) = (three(&a), three(&b));
        assert_eq!(ta.len(), tb.len());
        for x in &ta {
            let found = tb.iter().any(|y| {
                (0..3).any(|o| {
                    let r = reorder_invariants(ConfigKind::ConicThreeLines, &y.invariants, o);
                    (0..3).all(|i| {
                        (r[i] - x.invariants[i]).abs() < 1e-6 * (1.0 + x.invariants[i].abs())
                    })
                })
            });
            assert!(found, "{x:?} not among {tb:?}");
        }
    }

    /// The grouping of conic–three-line configurations as first written:
    /// every triple measured on its own by [`Configuration::invariants`] and
    /// [`tangency_ok`] (the conic conditioned anew each time).
    fn three_lines_reference(prims: &Primitives, params: &GroupingParams) -> Vec<Measured> {
        let mut out = Vec::new();
        for (ci, c) in prims.conics.iter().enumerate() {
            if c.ellipse.semi_axes[1] < params.min_semi_minor_px {
                continue;
            }
            let centre = c.ellipse.center;
            let (a, b) = (c.ellipse.semi_axes[0], c.ellipse.semi_axes[1]);
            let min_len = (params.min_line_length * a).max(params.min_line_length_px);
            let mut near: Vec<(f64, usize, f64)> = prims
                .lines
                .iter()
                .enumerate()
                .filter(|(_, l)| l.length >= min_len)
                .filter_map(|(li, l)| {
                    let d = l.distance_to(centre);
                    let d_line = (l.line[0] * centre[0] + l.line[1] * centre[1] + l.line[2]).abs();
                    (d <= params.line_radius * a && d_line > b).then(|| {
                        let q = l.nearest_point(centre);
                        (d, li, (q[1] - centre[1]).atan2(q[0] - centre[0]))
                    })
                })
                .collect();
            near.sort_by(|x, y| x.0.total_cmp(&y.0));
            near.truncate(params.max_lines_per_conic);
            let n = near.len();
            for i in 0..n {
                for j in i + 1..n {
                    for k in j + 1..n {
                        let mut tri = [near[i], near[j], near[k]];
                        tri.sort_by(|x, y| x.2.total_cmp(&y.2));
                        let cfg = Configuration::ConicThreeLines {
                            conic: ci,
                            lines: [tri[0].1, tri[1].1, tri[2].1],
                        };
                        if let Some(inv) = cfg.invariants(prims) {
                            if tangency_ok(prims, &cfg, params.min_tangency) {
                                out.push(Measured {
                                    configuration: cfg,
                                    invariants: inv,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn grouping_measures_exactly_what_each_configuration_measures_alone() {
        // slats under a perspective map, with stray lines through, near and
        // tangent to the holes, and a degenerate (tiny) conic
        use crate::geometry::Homography;
        let h = Homography::new(Matrix3::new(
            0.9, 0.25, 30.0, -0.15, 0.8, 60.0, 0.0006, 0.0009, 1.0,
        ))
        .unwrap();
        let mut prims = Primitives::default();
        for (k, n) in [3usize, 5, 7].into_iter().enumerate() {
            let s = slat_prims(
                n,
                7.5,
                50.0,
                40.0,
                [200.0 + 40.0 * k as f64, 80.0 + 110.0 * k as f64],
            );
            prims.lines.extend(s.lines);
            prims.conics.extend(s.conics);
        }
        for i in 0..12 {
            let t = i as f64 * 0.37;
            let p = [150.0 + 30.0 * i as f64, 60.0 + 25.0 * (i % 5) as f64];
            prims.lines.extend(Segment::new(
                p,
                [p[0] + 60.0 * t.cos(), p[1] + 60.0 * t.sin()],
            ));
        }
        // a line tangent to the first hole, one through its centre
        let c0 = prims.conics[0].ellipse.center;
        prims.lines.extend(Segment::new(
            [c0[0] - 30.0, c0[1] + 7.5],
            [c0[0] + 30.0, c0[1] + 7.5],
        ));
        prims.lines.extend(Segment::new(
            [c0[0] - 30.0, c0[1]],
            [c0[0] + 30.0, c0[1] + 1.0],
        ));
        prims.conics.push(Conic::new(
            Ellipse::new([420.0, 300.0], 3.0, 2.5, 0.3).unwrap(),
        ));
        let mapped = tests_map(&prims, &h);
        for p in [&prims, &mapped] {
            let params = GroupingParams::default();
            let fast: Vec<Measured> = group(p, &params)
                .into_iter()
                .filter(|m| m.configuration.kind() == ConfigKind::ConicThreeLines)
                .collect();
            let slow = three_lines_reference(p, &params);
            assert!(slow.len() > 20, "{}", slow.len());
            assert_eq!(fast, slow);
        }
    }

    fn tests_map(p: &Primitives, h: &crate::geometry::Homography) -> Primitives {
        Primitives {
            lines: p
                .lines
                .iter()
                .map(|l| {
                    Segment::new(h.apply_xy(l.p0).unwrap(), h.apply_xy(l.p1).unwrap()).unwrap()
                })
                .collect(),
            conics: p
                .conics
                .iter()
                .map(|c| Conic::new(Ellipse::from_conic(&h.apply_conic(&c.conic)).unwrap()))
                .collect(),
        }
    }

    #[test]
    fn grouping_stays_local_in_clutter() {
        // 40 slats in a 20-wide grid: configurations grow linearly, not combinatorially.
        let mut prims = Primitives::default();
        for k in 0..40 {
            let s = slat_prims(
                5,
                7.5,
                50.0,
                40.0,
                [
                    150.0 + 300.0 * (k % 20) as f64,
                    100.0 + 100.0 * (k / 20) as f64,
                ],
            );
            let (nl, nc) = (prims.lines.len(), prims.conics.len());
            let _ = (nl, nc);
            prims.lines.extend(s.lines);
            prims.conics.extend(s.conics);
        }
        let m = group(&prims, &GroupingParams::default());
        assert_eq!(m.len(), 40 * 6);
    }

    #[test]
    fn a_conic_between_two_lines_is_grouped_once_per_hole_and_survives_a_homography() {
        use crate::geometry::Homography;
        // slat_prims' lines: 0 top side, 1 right end, 2 bottom side, 3 left end
        let prims = slat_prims(5, 7.5, 50.0, 40.0, [300.0, 200.0]);
        let p = GroupingParams::default();
        let all: Vec<usize> = (0..prims.conics.len()).collect();
        let m = group_two_lines(&prims, &all, &p);
        // every hole between the two sides; an end and a side are not parallel
        assert_eq!(m.len(), 5, "{m:?}");
        for x in &m {
            let Configuration::ConicTwoLines { lines, .. } = x.configuration else {
                panic!("{x:?}");
            };
            let mut l = lines;
            l.sort_unstable();
            assert_eq!(l, [0, 2]);
            assert!((x.invariants[0] - m[0].invariants[0]).abs() < 1e-9);
        }
        // a conic beside both lines, not between them, has none
        let mut beside = prims.clone();
        beside.conics.push(Conic::new(
            Ellipse::new([300.0, 240.0], 7.5, 7.5, 0.0).unwrap(),
        ));
        assert!(group_two_lines(&beside, &[5], &p).is_empty());
        // lines shorter than `two_lines_min_length` semi-major axes are not used
        let short = GroupingParams {
            two_lines_min_length: 300.0 / 7.5,
            ..p.clone()
        };
        assert!(group_two_lines(&prims, &all, &short).is_empty());
        // the invariant is projective
        let h = Homography::new(Matrix3::new(
            0.9, 0.2, 30.0, -0.15, 0.8, 60.0, 0.0004, 0.0007, 1.0,
        ))
        .unwrap();
        let mapped = tests_map(&prims, &h);
        let mm = group_two_lines(&mapped, &all, &p);
        assert_eq!(mm.len(), 5);
        for (a, b) in m.iter().zip(&mm) {
            assert!((a.invariants[0] - b.invariants[0]).abs() < 1e-6 * a.invariants[0].abs());
        }
    }

    #[test]
    fn the_pose_of_a_conic_between_two_lines_is_the_similarity_that_made_it() {
        use super::super::verification::initial_homography;
        use super::super::verification::synthetic::{map_prims, similarity};
        let m = slat_prims(3, 7.5, 50.0, 40.0, [100.0, 100.0]);
        let h = similarity(35.0, 1.3, 40.0, -20.0);
        let i = map_prims(&m, &h);
        // the middle hole between the sides (lines 0 and 2)
        let cfg = Configuration::ConicTwoLines {
            conic: 1,
            lines: [0, 2],
        };
        let est = initial_homography(&m, &cfg, &i, &cfg).unwrap();
        for p in [[100.0, 100.0], [130.0, 80.0], [60.0, 120.0]] {
            let (a, b) = (h.apply_xy(p).unwrap(), est.apply_xy(p).unwrap());
            assert!(dist(a, b) < 1e-6, "{a:?} vs {b:?}");
        }
        // the lines swapped: the half turn about the hole
        let turned = initial_homography(&m, &cfg, &i, &cfg.reordered(1)).unwrap();
        let c = h.apply_xy([100.0, 100.0]).unwrap();
        for p in [[130.0, 80.0], [60.0, 120.0]] {
            let (a, b) = (h.apply_xy(p).unwrap(), turned.apply_xy(p).unwrap());
            let mirrored = [2.0 * c[0] - a[0], 2.0 * c[1] - a[1]];
            assert!(dist(mirrored, b) < 1e-6, "{mirrored:?} vs {b:?}");
        }
        // two lines on the same side of the conic give no pose
        let mut same = i.clone();
        same.lines[2] = map_prims(
            &Primitives {
                lines: vec![Segment::new([0.0, 75.0], [200.0, 75.0]).unwrap()],
                conics: vec![],
            },
            &h,
        )
        .lines[0];
        assert!(initial_homography(&m, &cfg, &same, &cfg).is_none());
    }

    #[test]
    fn a_slat3_showing_only_its_middle_hole_between_its_sides_is_found() {
        use super::super::acquisition::{learn_part_from_features, LearnParams, ViewFeatures};
        use super::super::verification::synthetic::{map_prims, similarity, view_of};
        use super::super::{ModelBase, RecognitionParams, Recognizer};
        use crate::geometry::Homography;
        // its ends and end holes hidden: no conic pair, no conic with three
        // lines — only the fallback, the hole between the two sides
        let slat3 = slat_prims(3, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let views: Vec<ViewFeatures> = (0..4)
            .map(|k| {
                let h = similarity(25.0 * k as f64, 1.0 + 0.05 * k as f64, 320.0, 240.0);
                let (edges, features) = view_of(&map_prims(&slat3, &h), 640, 480);
                ViewFeatures {
                    image: None,
                    edges,
                    features,
                }
            })
            .collect();
        let m3 = learn_part_from_features("slat3", &views, &LearnParams::default()).unwrap();
        // the middle hole alone has a conic–two-line rule (the end holes
        // have conic–three-line rules)
        let two = m3
            .configurations
            .iter()
            .filter(|c| c.configuration.kind() == ConfigKind::ConicTwoLines)
            .count();
        assert_eq!(two, 1, "{:?}", m3.configurations);
        let mut mb = ModelBase::new();
        mb.upsert(m3);
        let rec = Recognizer::new(mb);
        let visible = Primitives {
            lines: vec![
                Segment::new([-60.0, -20.0], [60.0, -20.0]).unwrap(),
                Segment::new([60.0, 20.0], [-60.0, 20.0]).unwrap(),
            ],
            conics: vec![slat3.conics[1]],
        };
        let h: Homography = similarity(-20.0, 1.1, 300.0, 250.0);
        let (edges, features) = view_of(&map_prims(&visible, &h), 640, 480);
        let r = rec.recognize_features(None, &edges, &features, &RecognitionParams::default());
        assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
        let want = h.apply_xy([0.0, 0.0]).unwrap();
        assert!(
            dist(r.detections[0].center, want) < 3.0,
            "{:?} vs {want:?}",
            r.detections[0].center
        );
    }
}
