//! Hypotheses from a lone conic: a round part (a rim) whose hub lies under
//! another part leaves only its outer contour, one conic, and a lone conic
//! has no projective invariant to index.
//!
//! What it still has is the part's colour (paper Eq. 10). For every round
//! part of the model base (no lines; a pair of nested conics) the subrule
//! of the pair holding its largest conic gives the colour antecedent; an
//! image conic whose inside just within its contour shows that colour, with
//! something else lying over its middle (see [`covered_round_face`]),
//! becomes a hypothesis with the antecedent's membership as its
//! credibility — any conic, even one a pair made a hypothesis of already:
//! that pair may be the rim's outer contour with a hole of the part lying
//! over it, a wrong pose. Its pose is the affine map
//! taking the model's outer conic onto the image conic (the part is round:
//! the turn about its centre does not matter). These hypotheses come after
//! all others, so that an instance indexed by its pair is verified first
//! and the lone conic's hypothesis falls away as its duplicate. Without
//! colour (`use_colour` off, or no image) none are made. A ring-shaped part
//! (a tyre: its bore more than [`MAX_HUB`] of its size) is left out, its
//! face too thin to tell from a printed circle's line.

use super::contradictions::{count_same_material, in_image};
use super::evidence::ImageEvidence;
use super::pose::affine_from_conic_pair;
use super::prepare::Prepared;
use super::{Hypothesis, Recognizer};
use crate::geometry::Homography;
use crate::recognition::colour;
use crate::recognition::configurations::{dist, Configuration, Conic};
use crate::recognition::{ModelBase, RecognitionParams};

/// A round part's subrule for lone conics: the part, its configuration
/// (a nested conic pair) and the model conic of the pair that is outermost.
#[derive(Debug, Clone, Copy)]
pub(super) struct RoundPart {
    pub(super) part: usize,
    pub(super) config: usize,
    pub(super) outer: usize,
}

/// The round parts of `model`, prepared as `parts` (see the module docs).
pub(super) fn round_parts(model: &ModelBase, parts: &[Prepared]) -> Vec<RoundPart> {
    let mut out = Vec::new();
    for (pi, (part, prep)) in model.parts.iter().zip(parts).enumerate() {
        if !prep.prims.lines.is_empty() {
            continue;
        }
        let conics = &prep.prims.conics;
        let Some(largest) =
            (0..conics.len()).max_by(|&a, &b| conics[a].size().total_cmp(&conics[b].size()))
        else {
            continue;
        };
        let nested = |a: &Conic, b: &Conic| {
            dist(a.ellipse.center, b.ellipse.center)
                < 0.5 * a.ellipse.semi_axes[1].min(b.ellipse.semi_axes[1])
        };
        // a disc with a small hub: a ring's face (a tyre's) is too thin to
        // tell from a printed circle's line
        let disc =
            |a: &Conic, b: &Conic| a.size().min(b.size()) <= MAX_HUB * a.size().max(b.size());
        let found = part.configurations.iter().enumerate().find(|(_, mc)| {
            matches!(mc.configuration, Configuration::ConicPair { conics: [a, b] }
                if (a == largest || b == largest)
                    && nested(&conics[a], &conics[b])
                    && disc(&conics[a], &conics[b]))
                && mc.has_colour()
        });
        if let Some((ci, _)) = found {
            out.push(RoundPart {
                part: pi,
                config: ci,
                outer: largest,
            });
        }
    }
    out
}

/// Largest hub of a round part, fraction of its outer conic's size.
const MAX_HUB: f64 = 0.4;

/// Points inside image conic `c` on [`RAYS`] rays from its centre, at
/// `fraction` of the way out to its contour.
fn ring_points(c: &Conic, fraction: f64) -> Vec<[f64; 2]> {
    let o = c.ellipse.center;
    (0..RAYS)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / RAYS as f64;
            let u = [a.cos(), a.sin()];
            let r = fraction * c.radius_along(u);
            [o[0] + r * u[0], o[1] + r * u[1]]
        })
        .collect()
}

/// Rays [`ring_points`] samples on.
const RAYS: usize = 12;
/// The face's colour is measured just within the contour (a hub or bore,
/// and what covers it, lie nearer the centre)…
const RIM_FRACTION: f64 = 0.85;
/// …and must show on at least [`FACE_SHOWN`] of the probes at these
/// fractions of the way out (a round part's face is a disc, not a printed
/// circle's line)…
const FACE_FRACTIONS: [f64; 2] = [0.5, 0.65];
const FACE_SHOWN: f64 = 0.5;
/// …while its middle (the centre, and probes this far out) shows another
/// material on more than half of the probes: what lies over the hub, which
/// would otherwise have been seen. A printed disc shows its own colour
/// there; so does a rim under a part of its own colour, which is lost.
const CENTRE_FRACTIONS: [f64; 2] = [0.15, 0.3];
/// The boundary of what covers the middle crosses it: at least
/// [`COVER_EDGES`] of the probes at these fractions of the way out lie on
/// an edge (a printed ring's inside is plain).
const COVER_FRACTIONS: [f64; 3] = [0.15, 0.3, 0.45];
const COVER_EDGES: usize = 2;

/// Whether the inside of image conic `c` looks like a round part's face
/// (`face`: its colour just within the contour) with its middle covered
/// by something else (see [`FACE_SHOWN`], [`CENTRE_FRACTIONS`], [`COVER_EDGES`]).
fn covered_round_face(
    c: &Conic,
    face: &colour::ColourSample,
    ev: &ImageEvidence<'_>,
    img: &image::RgbImage,
) -> bool {
    let in_view = |q: &[f64; 2]| in_image(img, *q);
    let outer: Vec<[f64; 2]> = FACE_FRACTIONS
        .iter()
        .flat_map(|&f| ring_points(c, f))
        .filter(in_view)
        .collect();
    if (count_same_material(img, face, &outer) as f64) < FACE_SHOWN * outer.len().max(1) as f64 {
        return false;
    }
    let mut middle: Vec<[f64; 2]> = CENTRE_FRACTIONS
        .iter()
        .flat_map(|&f| ring_points(c, f))
        .collect();
    middle.push(c.ellipse.center);
    middle.retain(in_view);
    if middle.len() < 3 || 2 * count_same_material(img, face, &middle) >= middle.len() {
        return false;
    }
    let edges = COVER_FRACTIONS
        .iter()
        .flat_map(|&f| ring_points(c, f))
        .filter(|q| in_view(q) && ev.omap.any_edge(q[0], q[1]))
        .count();
    edges >= COVER_EDGES
}

impl Recognizer {
    /// The lone-conic hypotheses of the image (see the module docs), with
    /// the number of colour antecedents evaluated.
    pub(super) fn lone_conic_hypotheses(
        &self,
        ev: &ImageEvidence<'_>,
        params: &RecognitionParams,
    ) -> (Vec<Hypothesis>, usize) {
        let (Some(img), true) = (ev.image, params.use_colour) else {
            return (Vec::new(), 0);
        };
        if self.round.is_empty() {
            return (Vec::new(), 0);
        }
        let mut hyps = Vec::new();
        let mut evals = 0usize;
        for (ci, c) in ev.prims.conics.iter().enumerate() {
            let Some(sample) = colour::measure(img, &ring_points(c, RIM_FRACTION)) else {
                continue;
            };
            let mut face_ok: Option<bool> = None;
            for round in &self.round {
                evals += 1;
                let mc = &self.model.parts[round.part].configurations[round.config];
                let a = &mc.rule.antecedents[mc.configuration.kind().invariant_count()];
                if !colour::same_kind(&a.variable, &sample) {
                    continue;
                }
                let v = if a.variable == "hue" {
                    sample.hue_deg
                } else {
                    sample.intensity
                };
                let mu = a.membership(v, params.inference);
                if mu >= params.credibility_threshold
                    && *face_ok.get_or_insert_with(|| covered_round_face(c, &sample, ev, img))
                {
                    hyps.push(Hypothesis {
                        part: round.part,
                        config: round.config,
                        measured: usize::MAX,
                        order: 0,
                        credibility: mu,
                        lone: Some(ci),
                    });
                }
            }
        }
        hyps.sort_by(|a, b| b.credibility.total_cmp(&a.credibility));
        (hyps, evals)
    }

    /// The round part of hypothesis `hy` (a lone-conic one).
    pub(super) fn round_of(&self, hy: &Hypothesis) -> Option<&RoundPart> {
        self.round
            .iter()
            .find(|r| r.part == hy.part && r.config == hy.config)
    }
}

/// `image_from_model` taking the outer model conic of `round` onto image
/// conic `image`: the affine map of the conic pair's pose with both conics
/// of each pair the same.
pub(super) fn lone_conic_homography(
    prep: &Prepared,
    round: &RoundPart,
    image: &Conic,
) -> Option<Homography> {
    let m = prep.prims.conics.get(round.outer)?;
    affine_from_conic_pair((m, m), (image, image))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Ellipse;
    use crate::recognition::configurations::{Primitives, Segment};
    use crate::recognition::verification::synthetic::view_of;
    use image::{Rgb, RgbImage};

    const RED: Rgb<u8> = Rgb([200, 40, 40]);
    const BLUE: Rgb<u8> = Rgb([40, 60, 200]);
    const TABLE: Rgb<u8> = Rgb([200, 190, 170]);
    /// The round part's contour: radius 40 about (100, 100).
    const R: f64 = 40.0;
    /// Half the width of the band lying across the middle.
    const BAND: f64 = 12.5;

    fn circle(r: f64) -> Conic {
        Conic::new(Ellipse::new([100.0, 100.0], r, r, 0.0).unwrap())
    }

    /// Whether the 200 × 200 image painted by `paint` (offset from the
    /// centre → colour), with the edges of `prims`, shows a round face
    /// with its middle covered inside the circle of radius [`R`].
    fn covered(paint: impl Fn(f64, f64) -> Rgb<u8>, prims: &Primitives) -> bool {
        let img = RgbImage::from_fn(200, 200, |x, y| paint(x as f64 - 100.0, y as f64 - 100.0));
        let (edges, features) = view_of(prims, 200, 200);
        let params = RecognitionParams::default();
        let ev = ImageEvidence::new(Some(&img), &edges, &features, &params.grouping);
        let c = circle(R);
        let face = colour::measure(&img, &ring_points(&c, RIM_FRACTION)).unwrap();
        covered_round_face(&c, &face, &ev, &img)
    }

    fn band_lines() -> Vec<Segment> {
        [-BAND, BAND]
            .iter()
            .map(|&y| Segment::new([50.0, 100.0 + y], [150.0, 100.0 + y]).unwrap())
            .collect()
    }

    #[test]
    fn a_disc_under_a_band_across_its_middle_is_a_covered_round_face() {
        let disc = |x: f64, y: f64| {
            let r = x.hypot(y);
            if r > R {
                TABLE
            } else if y.abs() < BAND {
                BLUE
            } else {
                RED
            }
        };
        let with_band = Primitives {
            lines: band_lines(),
            conics: vec![circle(R)],
        };
        assert!(covered(disc, &with_band));
        // the band's boundary must cross the middle: without its edges
        // nothing is seen lying over the hub
        let circle_only = Primitives {
            lines: vec![],
            conics: vec![circle(R)],
        };
        assert!(!covered(disc, &circle_only));
    }

    #[test]
    fn printed_discs_and_rings_are_no_covered_round_faces() {
        // (edges cross their middle: only the colours tell)
        let crossed = Primitives {
            lines: band_lines(),
            conics: vec![circle(R)],
        };
        // a disc of the face's colour throughout: nothing over its middle
        let disc = |x: f64, y: f64| if x.hypot(y) > R { TABLE } else { RED };
        assert!(!covered(disc, &crossed));
        // a ring: the face's colour only near the contour
        let ring = Primitives {
            lines: band_lines(),
            conics: vec![circle(R), circle(0.8 * R)],
        };
        let painted = |x: f64, y: f64| {
            let r = x.hypot(y);
            if !(0.8 * R..=R).contains(&r) {
                TABLE
            } else {
                RED
            }
        };
        assert!(!covered(painted, &ring));
    }
}
