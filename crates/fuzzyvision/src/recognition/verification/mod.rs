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
//!    shear along the axis free. The pose of an elongated part that scores
//!    at least the acceptance threshold but under 0.95 (and better than any
//!    candidate in that pose so far) is then *polished* on the edges
//!    themselves: every contour
//!    sample is matched to the nearest compatible edge pixel along its
//!    normal (within 2 px) and the homography re-estimated point-to-line,
//!    three rounds; the better-scoring pose is kept. A long part's far end,
//!    extrapolated from the features seen at the other, lands a few pixels
//!    off otherwise and finds no support within a pixel.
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
//!    against the part — nor is an end under a part of another colour
//!    laid end to end with it: when the face beyond the end and along the
//!    middle of the sides' extension is one material not the part's own,
//!    and neither that material nor the part's shows just outside or
//!    inside the extension's lines (a part as wide lying along it), the
//!    sides running on are that part's.
//! 4. **Completion**: a candidate of a part that a longer part holds as a
//!    sub-shape (a 5-hole slat in a 7-hole one, at three places; a 3-hole
//!    slat in both) proposes the longer part in the pose each placement
//!    gives — the candidate's refined pose composed with the placement,
//!    found from the models alone (`completion::embeddings`) — and that
//!    pose is verified like a hypothesis' (steps 2–3). A longer part with
//!    its rest hidden under other parts keeps few of its configurations in
//!    view, and their poses are often too poor for refinement to mend (a
//!    conic pair fixes the scale across a slat only by the holes'
//!    conjugate diameters): without it the shorter part, well posed on the
//!    same holes, won by default. Over 22 seed sets of the benchmark this
//!    took the false detections of the scene2 / scene3 kinds from 36 / 46
//!    to 34 / 39, with 8 more instances found, for 3.5 % more instructions
//!    (on five sets measured once afterwards: 7 / 8 to 10 / 6).
//! 5. **Conflict resolution**: candidates above threshold are taken in order
//!    of their description gain — edge pixels explained minus half the
//!    model contour predicted but not seen (contour unseen under another
//!    candidate seen whole, score ≥ 0.9, is occluded, not missing) — so that a part whose middle is
//!    covered (explaining both visible ends) wins over a shorter part laid
//!    over one end, and a longer part laid over a shorter one loses to it
//!    (a candidate seen whole goes before one whose face is its material
//!    where they overlap and another elsewhere: that one would lie under
//!    it, its contour there the other's); each is re-scored without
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
//!    reported twice (a tyre's foot seen at 45° taken for a second tyre) —
//!    for a round part (a rim) by more than a fifth: two rims lying flat do
//!    not overlap, and a rim's foot seen at a slant lies half a radius off —
//!    or that lies within it (80 % of the smaller outline inside the
//!    larger): two copies of one rigid part cannot lie one inside the other
//!    (a tyre's bore and inner wall on a low-contrast table taken for a
//!    tyre half its size).
//!    More contradictions reject a passing candidate, with what lies
//!    under detections accepted already or seen whole left out: its top face
//!    full of edges (more than 40 % of the interior probes: texture — wood,
//!    clutter, a textured unknown object — not a plain part); the face near
//!    one of its ends full of edges and mostly not of the face's colour, on
//!    a table textured itself (edges on more than 30 % of the probes 14 px
//!    outside the long sides): the candidate runs on past the part's real
//!    end over cloth or wood whose lines fall on its sides (on a plain
//!    table such edges are an occluder's own structure); the face near one
//!    of its ends (the last 12 % of the long side) showing the table — a
//!    plain table, measured 14 px outside the long sides near that end
//!    (other parts may lie beside its middle) and of another material than
//!    the face — on half its probes and the face on fewer
//!    than 35 % (`table_at_end`: nothing lies over the part there, so it
//!    does not reach there; a slat placed a hole off along another); and a long
//!    side of an elongated part whose end stretch (≥ 15 % of it) is unseen
//!    without an occluder (what another detection hides includes its wall,
//!    see `footprint`): the side emerges from under another detection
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
//!    A candidate whose face does not show through the bore of a part it
//!    would lie under (a tyre seen whole or accepted), where the bore shows
//!    neither the face's material nor the tyre's, runs on where nothing is.
//!    So does one under a smaller hole of a part over it (a slat's hole,
//!    its contour seen, lying 1.5 hole radii or more inside the
//!    candidate's outline and over none of its own holes) whose middle
//!    shows neither material: a 7-hole slat running on under a slat whose
//!    hole shows the table or a third part's colour (`missing_through_hole`).
//!    Last, a candidate whose face's material runs on just past an unseen
//!    end, into another candidate of a longer part that holds it (80 % of
//!    its outline) and scores at most 0.15 less, is that longer part seen
//!    with its rest hidden (a 5-hole slat at the seen end of a 7-hole one
//!    whose far end lies under an occluder) and gives way to it — unless
//!    the image shows a shorter part's end inside that longer one (see
//!    above): then it ends earlier, where this one does. And every
//!    part lies on the one table, so the views of all parts are
//!    foreshortened alike: a candidate not seen whole whose pose's
//!    anisotropy at its centre (larger over smaller singular value of the
//!    homography's Jacobian) differs by more than a factor 1.3 from the
//!    median of at least three parts seen whole is a wrong fit to a few
//!    edges (`foreshortening`: a cube or a 3-hole slat squeezed onto a slat's
//!    end and a tyre, seen from straight above).
//! 6. **Ambiguity**: a detection is declined — reported apart, in
//!    [`Recognition::ambiguous`], with its rival — when a candidate that
//!    lost its evidence to it (outlines overlapping by IoU ≥ 0.3, and not a
//!    duplicate of it: another part, or the same part overlapping by at
//!    most half and not lying within it, or shifted along it by about a
//!    hole) passes every contradiction test and has a description gain
//!    within [`RecognitionParams::ambiguity_margin`] (3 %) of the
//!    detection's. The image then holds about as much for both: a 5-hole
//!    slat at the seen end of a 7-hole one whose rest lies under a part
//!    (the shorter part ending exactly at the occluder, or the longer one
//!    running on under it), a slat placed one hole off along another whose
//!    ends are hidden. Measured over eleven seed sets of the benchmark, the
//!    better-gain choice among such near-ties is right four times in five;
//!    declining them all takes the false detections from 2 / 24 / 33 to 1 /
//!    21 / 23 on the scene1 / scene2 / scene3 kinds for 9 / 20 / 30 correct
//!    detections declined — a robot that grasps what it is told is better
//!    told "one of these two" than the wrong one. Taking the same part a
//!    hole off along the detection for a rival too took them from 1 / 18 /
//!    21 to 1 / 16 / 18 for 3 more correct ones declined (scene3). 0
//!    switches it off.
//!
//! Hypotheses are verified best first; one is skipped as a duplicate when
//! its initial pose puts the part's outline within a fifth of the part's
//! size of a hypothesis verified already or of a candidate's refined pose,
//! when it lies near a candidate seen whole (score ≥ 0.9), or after three
//! rejections around the same place in roughly its pose — a nearby
//! hypothesis in another pose (shifted by one hole, or turned or mirrored by
//! a bad conic-pair correspondence) is still verified, so a poor first pose
//! cannot shadow the correct one.
//!
//! A rim whose hub is covered leaves one conic, which has no invariant;
//! after all indexed hypotheses, `lone_conic` makes hypotheses of such
//! conics from the round part's colour antecedent alone, when the inside
//! shows the part's face with something else lying over its middle.

mod completion;
mod contradictions;
mod evidence;
mod lone_conic;
mod pose;
mod prepare;

#[cfg(test)]
mod end_to_end;
mod footprint;
#[cfg(test)]
mod shorter_part;
#[cfg(test)]
pub(crate) mod synthetic;
#[cfg(test)]
mod tests;

use std::time::Instant;

use image::RgbImage;
use nalgebra::Matrix3;

use super::colour;
use super::configurations::{dist, reorder_invariants};
use super::index::RuleIndex;
use super::model_base::{ModelBase, PartModel};
use super::{
    check_image, ms_since, Ambiguity, Detection, HypothesisOutcome, Recognition, RecognitionError,
    RecognitionParams, Result, Trace, TracedCandidate, TracedHypothesis,
};
use crate::edges::Edges;
use crate::features::Features;
use crate::geometry::Homography;

use contradictions::{
    beside, borrowed_support, face_beyond_end, face_evidence, face_is_other_part_inside,
    hole_beyond_end, hole_windows_of, missing_through_hole, missing_through_opening,
    next_hole_seen, openings_of, other_face_beyond_ends, outline_overlap, outlines_within,
    pose_distance, shorter_part, table_at_end, textured_end, two_materials, unexplained_side_end,
    unseen_samples, HoleWindow, Opening,
};
pub(crate) use evidence::ImageEvidence;
pub use evidence::OrientationMap;
use evidence::{hole_support, sample_support_unclaimed, score_samples, ScoreOn, Scratch};
use footprint::Hider;
use lone_conic::{lone_conic_homography, round_parts, RoundPart};
pub use pose::MAX_ANISOTROPY;
use pose::{anisotropy_at, plausible, polish, refine};
pub(crate) use pose::{initial_homography, match_model_exclusive};
use prepare::{
    in_box, inside_polygon, outline_box, polygon_area, prepare, segment_distance, Prepared,
};

/// A candidate not seen whole whose view's anisotropy at its centre (see
/// [`anisotropy_at`]) differs from the parts' seen whole
/// ([`Recognizer::foreshortening`]) by more than this factor is contradicted:
/// every part lies on the one table, so their views are foreshortened alike
/// (across a 45° view about ±14 % between the image's edges); a pose
/// squeezed or stretched more is a wrong fit to a few edges.
const FORESHORTENING_RATIO: f64 = 1.3;
/// Distinct parts seen whole needed for [`Recognizer::foreshortening`]…
const FORESHORTENING_PARTS: usize = 3;
/// …centres nearer than this (pixels) being one part found twice.
const DISTINCT_CENTRES_PX: f64 = 5.0;
/// A candidate scoring at least this is seen whole: it may occlude others.
const WHOLE_SCORE: f64 = 0.9;
/// A candidate scoring at least this is not polished (see [`pose::polish`]):
/// its pose lies on its edges already.
const POLISHED_SCORE: f64 = 0.95;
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
/// A candidate lies inside a longer one ([`Recognizer::contradicted`]'s
/// face-beyond-end test) when the other's outline is larger by this factor
/// at least…
const LONGER_AREA: f64 = 1.15;
/// …holds this fraction of its outline's vertices at least (within twice
/// [`PAIR_EDGE_PX`] of it)…
const LONGER_INSIDE: f64 = 0.8;
/// …and scores at most this much less.
const LONGER_MARGIN: f64 = 0.15;

/// A hypothesis: measured configuration `measured` queried in `order`
/// fired subrule `config` of part `part` with `credibility`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hypothesis {
    pub(crate) part: usize,
    pub(crate) config: usize,
    pub(crate) measured: usize,
    pub(crate) order: usize,
    pub(crate) credibility: f64,
    /// For a lone-conic hypothesis (see [`lone_conic`]), the image conic;
    /// `measured` and `order` are then unused.
    pub(crate) lone: Option<usize>,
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
    /// Description gain ([`Candidate::gain_with_occlusion`]), set in conflict resolution.
    pub(crate) gain: f64,
}

/// What may lie over a candidate in conflict resolution: the candidates
/// seen whole (index, outline) and the detections accepted so far
/// (outlines), with what each hides (its wall too, see [`footprint`]), and
/// the openings of those parts through which what lies under them shows
/// (owner's index, opening).
#[derive(Clone, Copy)]
struct Overlying<'a> {
    whole: &'a [(usize, Vec<[f64; 2]>)],
    whole_hiders: &'a [(usize, Hider)],
    openings: &'a [(usize, Opening)],
    hole_windows: &'a [(usize, HoleWindow)],
    accepted: &'a [Vec<[f64; 2]>],
    accepted_hiders: &'a [Hider],
}

/// Weight of a predicted but unsupported model contour sample against a
/// supported one in a candidate's description gain (`Candidate::gain_with_occlusion`).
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
    /// The round parts, for hypotheses from a lone conic.
    round: Vec<RoundPart>,
    /// Per part, its placements in longer parts (see [`completion`]).
    embeddings: Vec<Vec<completion::Embedding>>,
}

impl Recognizer {
    /// Prepares a model base (validated on load) for recognition.
    pub fn new(model: ModelBase) -> Recognizer {
        let index = RuleIndex::new(&model);
        let parts: Vec<Prepared> = model.parts.iter().map(prepare).collect();
        let round = round_parts(&model, &parts);
        let embeddings = completion::embeddings(&model);
        Recognizer {
            model,
            index,
            parts,
            round,
            embeddings,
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
        let (accepted, declined) = self.resolve_traced(&ev, cands, params, trace.as_mut());
        let detections = accepted.iter().map(|c| self.detection(c)).collect();
        let ambiguous = declined
            .iter()
            .map(|(c, rival)| Ambiguity {
                detection: self.detection(c),
                rival: self.detection(rival),
            })
            .collect();
        let verification_ms = ms_since(t1);
        Recognition {
            detections,
            ambiguous,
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
        let (s0, _) = self.score(&h, pi, &ev, ScoreOn::Every, params, &mut scratch);
        let part = &self.model.parts[pi];
        let prep = &self.parts[pi];
        let r = refine(h, prep, &ev, &mut scratch, |h| {
            plausible(h, part, prep, params).is_some()
        });
        let (s1, _) = self.score(&r, pi, &ev, ScoreOn::Every, params, &mut scratch);
        Ok(Some((s0, s1, detection_of(part, &r, 0.0, 0.0).homography)))
    }

    /// Evaluates the rule base on every measured configuration in every
    /// query order (Eqs. 8–9 through the index). Returns the hypotheses
    /// (best first; those of the fallback kind, conic between two lines,
    /// after all others and only for conics no other configuration made a
    /// hypothesis of; last those of lone conics, see [`lone_conic`]) and the
    /// number of subrule and colour antecedent evaluations.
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
        let (lone, e) = self.lone_conic_hypotheses(ev, params);
        hyps.extend(lone);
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
                            lone: None,
                        });
                    }
                }
            }
        }
        (hyps, evals)
    }

    /// Verifies hypotheses (skipping duplicates of an instance already
    /// verified), then the poses the candidates' completions propose (see
    /// [`completion`]); returns the candidates at or above the acceptance
    /// score and how many poses were verified.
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
        let mut st = Verification::default();
        for hy in hyps {
            let prep = &self.parts[hy.part];
            let mc = &self.model.parts[hy.part].configurations[hy.config];
            let h0 = match hy.lone {
                Some(ic) => self
                    .round_of(hy)
                    .and_then(|r| lone_conic_homography(prep, r, &ev.prims.conics[ic])),
                None => {
                    let measured = ev
                        .measured_at(hy.measured)
                        .configuration
                        .reordered(hy.order);
                    initial_homography(&prep.prims, &mc.configuration, &ev.prims, &measured)
                }
            };
            let pose = Proposed {
                part: hy.part,
                credibility: hy.credibility,
                completion: false,
            };
            self.verify_pose(ev, params, &mut st, pose, h0, &mut trace);
        }
        // the longer parts holding a candidate's part, in the poses its
        // placements in them give (see `completion`)
        let found = st.cands.len();
        for i in 0..found {
            for e in &self.embeddings[st.cands[i].part] {
                let c = &st.cands[i];
                let h0 = c.h.compose(&e.longer_from_sub.inverse());
                let pose = Proposed {
                    part: e.longer,
                    credibility: c.credibility,
                    completion: true,
                };
                self.verify_pose(ev, params, &mut st, pose, Some(h0), &mut trace);
            }
        }
        (st.cands, st.verified)
    }

    /// Verifies part `pose.part` in initial pose `h0` unless a duplicate
    /// (see [`Recognizer::verify`]): refinement, score, polish; a pose
    /// scoring at least the acceptance threshold becomes a candidate (or
    /// betters one in its pose).
    fn verify_pose(
        &self,
        ev: &ImageEvidence<'_>,
        params: &RecognitionParams,
        st: &mut Verification,
        pose: Proposed,
        h0: Option<Homography>,
        trace: &mut Option<&mut Trace>,
    ) {
        let part = &self.model.parts[pose.part];
        let prep = &self.parts[pose.part];
        let mut note = |center: Option<[f64; 2]>, score: f64, outcome, hm: Option<[f64; 9]>| {
            if let Some(t) = trace.as_deref_mut() {
                t.hypotheses.push(TracedHypothesis {
                    homography: hm,
                    part: part.name.clone(),
                    credibility: pose.credibility,
                    center: center.unwrap_or([f64::NAN; 2]),
                    score,
                    outcome,
                });
            }
        };
        let Some(h0) = h0 else {
            note(None, f64::NAN, HypothesisOutcome::NoHomography, None);
            return;
        };
        let Some(c0) = h0.apply_xy(part.center) else {
            note(None, f64::NAN, HypothesisOutcome::Implausible, None);
            return;
        };
        let Some(scale0) = plausible(&h0, part, prep, params) else {
            note(Some(c0), f64::NAN, HypothesisOutcome::Implausible, None);
            return;
        };
        let size0 = scale0 * prep.outline_area.sqrt();
        // a duplicate only when it would put the part where a candidate
        // already lies — not merely near it: a hypothesis shifted by one
        // hole must not shadow the correct one (a candidate seen whole
        // cannot be bettered: anything roughly in its pose is a duplicate);
        // a completion's pose comes from a candidate's refined one, better
        // founded than a hypothesis': only a candidate seen whole there, or
        // a completion verified already, makes it a duplicate
        let near_accepted = st.cands.iter().any(|c| {
            c.part == pose.part
                && dist(c.center, c0) < 0.2 * size0
                && (c.score >= WHOLE_SCORE || !pose.completion)
                && pose_distance(&c.h, &h0, &part.outline)
                    < if c.score >= WHOLE_SCORE {
                        DUPLICATE_POSE_WHOLE
                    } else {
                        DUPLICATE_POSE
                    } * size0
        });
        let after_rejections = !pose.completion
            && rejected_around(&st.rejected, pose.part, &h0, c0, size0, &part.outline);
        // a hypothesis in the pose of one verified already refines the same
        let poses = if pose.completion {
            &st.completion_poses
        } else {
            &st.verified_poses
        };
        // (completions of two candidates of a symmetric part turned onto
        // itself lie in one place: the same region is the same pose)
        let seen_pose = poses.iter().any(|(p, c, h)| {
            *p == pose.part
                && dist(*c, c0) < 0.2 * size0
                && if pose.completion {
                    outlines_within(h, &h0, &part.outline, DUPLICATE_POSE * size0)
                } else {
                    pose_distance(h, &h0, &part.outline) < DUPLICATE_POSE * size0
                }
        });
        if near_accepted || seen_pose || after_rejections {
            note(Some(c0), f64::NAN, HypothesisOutcome::Duplicate, None);
            return;
        }
        st.verified += 1;
        if pose.completion {
            st.completion_poses.push((pose.part, c0, h0));
        } else {
            st.verified_poses.push((pose.part, c0, h0));
        }
        let scratch = &mut st.scratch;
        let h = refine(h0, prep, ev, scratch, |h| {
            plausible(h, part, prep, params).is_some()
        });
        let (mut score, mut pixels) =
            self.score(&h, pose.part, ev, ScoreOn::Screened, params, scratch);
        // a candidate's pose is polished on the edges themselves; the
        // better-supported pose is kept (not when a candidate in this
        // pose, polished already, scores as well)
        let mut h = h;
        let same_pose = |c: &Candidate, h: &Homography, center: [f64; 2]| {
            c.part == pose.part
                && dist(c.center, center) < 0.2 * size0
                && pose_distance(&c.h, h, &part.outline) < DUPLICATE_POSE * size0
        };
        let cands = &mut st.cands;
        let known = |h: &Homography, score: f64| {
            let center = h.apply_xy(part.center).unwrap_or(c0);
            cands
                .iter()
                .any(|c| same_pose(c, h, center) && c.score >= score)
        };
        if (params.accept_score..POLISHED_SCORE).contains(&score)
            && !prep.sides.is_empty()
            && !known(&h, score)
        {
            if let Some(hp) =
                polish(&h, prep, &ev.omap).filter(|hp| plausible(hp, part, prep, params).is_some())
            {
                let (sp, pp) = self.score(&hp, pose.part, ev, ScoreOn::Every, params, scratch);
                if sp > score {
                    (h, score, pixels) = (hp, sp, pp);
                }
            }
        }
        let center = h.apply_xy(part.center).unwrap_or(c0);
        note(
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
            if let Some(c) = cands.iter_mut().find(|c| same_pose(c, &h, center)) {
                if score > c.score {
                    c.h = h;
                    c.score = score;
                    c.pixels = pixels;
                    c.center = center;
                }
                c.credibility = c.credibility.max(pose.credibility);
                return;
            }
            cands.push(Candidate {
                part: pose.part,
                h,
                score,
                credibility: pose.credibility,
                pixels,
                center,
                gain: 0.0,
            });
        } else if !pose.completion {
            st.rejected.push(Rejected {
                part: pose.part,
                center: c0,
                size: size0,
                h: h0,
            });
        }
    }

    /// Greedy conflict resolution over shared edge evidence: the accepted
    /// candidates, and those declined as ambiguous with their rivals (see
    /// [`RecognitionParams::ambiguity_margin`]).
    fn resolve_traced(
        &self,
        ev: &ImageEvidence<'_>,
        cands: Vec<Candidate>,
        params: &RecognitionParams,
        mut trace: Option<&mut Trace>,
    ) -> (Vec<Candidate>, Vec<(Candidate, Candidate)>) {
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
        let own_outlines: Vec<Vec<[f64; 2]>> = cands
            .iter()
            .map(|c| detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline)
            .collect();
        let boxes: Vec<Option<[f64; 4]>> = outlines
            .iter()
            .map(|o| o.as_deref().map(outline_box))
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
                        outlines.iter().zip(&boxes).enumerate().any(|(j, (o, b))| {
                            j != i
                                && b.is_some_and(|b| in_box(&b, q))
                                && o.as_ref().is_some_and(|poly| inside_polygon(poly, q))
                        })
                    })
                    .count();
                let occ = occluded as f64 / prep.samples.len().max(1) as f64;
                // support found on the outline of another part seen whole
                // (one not competing for this one's place) is that part's
                // boundary: a shorter part ending exactly where an occluder
                // begins borrows its edge for an end
                // (whether another competes, an IoU, is found only for those
                // whose outline some support lies on)
                let others: Vec<&[[f64; 2]]> = outlines
                    .iter()
                    .enumerate()
                    .filter_map(|(j, o)| o.as_deref().filter(|_| j != i))
                    .filter(|o| boxes_meet(&own_outlines[i], o))
                    .collect();
                let borrowed = if others.is_empty() {
                    0.0
                } else {
                    let mut apart: Vec<Option<bool>> = vec![None; others.len()];
                    borrowed_support(&c.h, prep, &ev.omap, &others, |k| {
                        *apart[k].get_or_insert_with(|| {
                            outline_overlap(&own_outlines[i], others[k]) < PAIR_OVERLAP
                        })
                    })
                };
                let g = c.gain_with_occlusion(occ) * (1.0 - borrowed);
                (g, Candidate { gain: g, ..c })
            })
            .collect();
        keyed.sort_by(|(ga, a), (gb, b)| {
            gb.total_cmp(ga)
                .then(b.score.total_cmp(&a.score))
                .then(b.credibility.total_cmp(&a.credibility))
        });
        let mut cands: Vec<Candidate> = keyed.into_iter().map(|(_, c)| c).collect();
        self.promote_better_seen(ev, &mut cands);
        // every candidate's outline, in resolution order
        let outlines: Vec<Vec<[f64; 2]>> = cands
            .iter()
            .map(|c| detection_of(&self.model.parts[c.part], &c.h, 0.0, 0.0).outline)
            .collect();
        // the candidates scoring at least `min`, with their outlines
        let outlined = |min: f64| -> Vec<(usize, Vec<[f64; 2]>)> {
            cands
                .iter()
                .enumerate()
                .filter(|(_, c)| c.score >= min)
                .map(|(i, _)| (i, outlines[i].clone()))
                .collect()
        };
        // parts seen whole may lie over others and explain their missing rest
        let whole = outlined(WHOLE_SCORE);
        // …and hide what lies under their top face and wall
        let wall_angle = footprint::wall_direction(
            &whole.iter().map(|(_, o)| o.as_slice()).collect::<Vec<_>>(),
            &ev.omap,
        );
        let whole_hiders: Vec<(usize, Hider)> = whole
            .iter()
            .map(|(i, o)| (*i, Hider::new(o.clone(), wall_angle)))
            .collect();
        // what lies under the parts seen whole shows through their openings
        // and through their holes whose contour is seen
        let mut openings: Vec<(usize, Opening)> = Vec::new();
        let mut hole_windows: Vec<(usize, HoleWindow)> = Vec::new();
        for &(i, _) in &whole {
            self.look_through(&cands[i], i, ev, &mut openings, &mut hole_windows);
        }
        // every part lies on the one table: its view's foreshortening is the
        // parts' seen whole
        let foreshortening = self.foreshortening(&cands);
        // parts well seen may lie end to end with another and show their
        // holes beyond its end
        let neighbours = outlined(NEIGHBOUR_SCORE);
        // every candidate with its score, for a longer one a candidate may
        // lie inside
        let all: Vec<Longer> = outlined(f64::NEG_INFINITY)
            .into_iter()
            .map(|(i, o)| Longer {
                index: i,
                part: cands[i].part,
                h: cands[i].h,
                score: cands[i].score,
                outline: o,
                shorter: std::cell::OnceCell::new(),
            })
            .collect();
        let mut claimed = vec![false; ev.omap.width * ev.omap.height];
        let mut out: Vec<Candidate> = Vec::new();
        let mut accepted_outlines: Vec<Vec<[f64; 2]>> = Vec::new();
        let mut accepted_hiders: Vec<Hider> = Vec::new();
        let mut accepted_parts: Vec<usize> = Vec::new();
        let mut scratch = Scratch::default();
        // per accepted candidate: the rival that makes it ambiguous, and
        // where the trace holds it
        let mut rivals: Vec<Option<Candidate>> = Vec::new();
        let mut traced_at: Vec<usize> = Vec::new();
        for (ci, mut c) in cands.into_iter().enumerate() {
            let (mut score, _) = self.score(
                &c.h,
                c.part,
                ev,
                ScoreOn::Unclaimed(&claimed),
                params,
                &mut scratch,
            );
            let mut rejected_by = None;
            let outline = &outlines[ci];
            if score >= params.accept_score {
                // one instance reported twice: the outlines of two detections
                // of one part cannot mostly overlap, nor one lie within the other
                let round = self.round.iter().any(|r| r.part == c.part);
                let duplicate = accepted_parts
                    .iter()
                    .zip(&accepted_outlines)
                    .any(|(&p, o)| p == c.part && one_instance(round, outline, o));
                if duplicate {
                    rejected_by = Some("duplicate");
                }
            }
            // what in the image speaks against the candidate, with what lies
            // under the detections accepted so far left out
            let contradiction = |scratch: &mut Scratch| {
                if params.contradiction_weight > 0.0
                    && c.score < WHOLE_SCORE
                    && foreshortening.is_some_and(|f| {
                        anisotropy_at(&c.h, self.model.parts[c.part].center).is_none_or(|a| {
                            !(1.0 / FORESHORTENING_RATIO..=FORESHORTENING_RATIO).contains(&(a / f))
                        })
                    })
                {
                    return Some("foreshortening");
                }
                let over = Overlying {
                    whole: &whole,
                    whole_hiders: &whole_hiders,
                    openings: &openings,
                    hole_windows: &hole_windows,
                    accepted: &accepted_outlines,
                    accepted_hiders: &accepted_hiders,
                };
                self.contradicted(
                    &c,
                    ci,
                    outline,
                    ev,
                    &over,
                    &neighbours,
                    &all,
                    &claimed,
                    params,
                    scratch,
                )
            };
            // a candidate that passed on its own but lost its evidence to an
            // accepted one: a rival interpretation when it explains nearly as
            // much and nothing in the image speaks against it
            let lost = c.score >= params.accept_score && score < params.accept_score;
            if lost && params.ambiguity_margin > 0.0 {
                let mut passes: Option<bool> = None;
                for k in 0..out.len() {
                    let (d, o) = (&out[k], &accepted_outlines[k]);
                    if rivals[k].is_some()
                        || c.gain < (1.0 - params.ambiguity_margin) * d.gain
                        || !boxes_meet(outline, o)
                    {
                        continue;
                    }
                    let (overlap, nesting) = contradictions::outline_overlap_nesting(outline, o);
                    // one part in two poses a hole apart is a rival, not
                    // one instance reported twice
                    let shifted =
                        dist(c.center, d.center) > SHIFTED_RIVAL * polygon_area(o).abs().sqrt();
                    let twice = overlap > DUPLICATE_OVERLAP || nesting > NESTED_DUPLICATE;
                    if overlap < PAIR_OVERLAP || (d.part == c.part && twice && !shifted) {
                        continue;
                    }
                    let uncontradicted =
                        *passes.get_or_insert_with(|| contradiction(&mut scratch).is_none());
                    if uncontradicted {
                        rivals[k] = Some(c.clone());
                    }
                }
            }
            if score >= params.accept_score && rejected_by.is_none() {
                rejected_by = contradiction(&mut scratch);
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
                    gain: c.gain,
                });
            }
            if score >= params.accept_score {
                for &p in &scratch.hits {
                    claimed[p as usize] = true;
                }
                // a part accepted but not seen whole has openings too
                if c.score < WHOLE_SCORE {
                    self.look_through(&c, ci, ev, &mut openings, &mut hole_windows);
                }
                c.score = score;
                accepted_outlines.push(outline.clone());
                accepted_hiders.push(Hider::new(outline.clone(), wall_angle));
                accepted_parts.push(c.part);
                out.push(c);
                rivals.push(None);
                traced_at.push(trace.as_deref().map_or(0, |t| t.candidates.len() - 1));
            }
        }
        let (mut kept, mut declined) = (Vec::new(), Vec::new());
        for ((c, rival), at) in out.into_iter().zip(rivals).zip(traced_at) {
            match rival {
                Some(r) => {
                    if let Some(tc) = trace.as_deref_mut().and_then(|t| t.candidates.get_mut(at)) {
                        tc.accepted = false;
                        tc.rejected_by = Some("ambiguous".to_string());
                    }
                    declined.push((c, r))
                }
                None => kept.push(c),
            }
        }
        kept.sort_by(|a, b| b.score.total_cmp(&a.score));
        (kept, declined)
    }

    /// The anisotropy of the view (see [`anisotropy_at`]) at the centres of
    /// the candidates seen whole, median over at least
    /// [`FORESHORTENING_PARTS`] distinct ones; None with fewer.
    fn foreshortening(&self, cands: &[Candidate]) -> Option<f64> {
        let mut seen: Vec<([f64; 2], f64)> = Vec::new();
        for c in cands.iter().filter(|c| c.score >= WHOLE_SCORE) {
            if seen
                .iter()
                .any(|(p, _)| dist(*p, c.center) < DISTINCT_CENTRES_PX)
            {
                continue;
            }
            if let Some(a) = anisotropy_at(&c.h, self.model.parts[c.part].center) {
                seen.push((c.center, a));
            }
        }
        if seen.len() < FORESHORTENING_PARTS {
            return None;
        }
        let mut a: Vec<f64> = seen.iter().map(|(_, a)| *a).collect();
        a.sort_by(f64::total_cmp);
        Some(a[a.len() / 2])
    }

    /// Reorders candidates in resolution order: a candidate goes before an
    /// earlier one (not seen whole) that it shares most of its face with
    /// (outlines IoU ≥ [`PAIR_OVERLAP`]) when it scores at least
    /// [`PAIR_MARGIN`] more and the earlier one has hardly any evidence of
    /// its own beyond it (less than [`PAIR_OWN`] of its supported contour
    /// samples outside its outline): a longer part laid over a shorter one,
    /// its extra length only "explained" by what it would lie under, loses
    /// to the shorter one; a longer part whose rest shows beyond the
    /// occluder keeps its place. A candidate seen whole goes before an
    /// earlier one too (scoring that margin more) when the earlier one's
    /// face is its material where their outlines overlap and another
    /// elsewhere: the earlier one lies under it if anywhere, and the edges
    /// there are its (a slat7 taken over a slat5 and a slat3 of other
    /// colours laid end to end).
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
        // a part seen whole where the earlier one's face is that part's
        // and not elsewhere: the earlier one lies under it
        let lies_over = |a: usize, b: usize| {
            cands[b].score >= WHOLE_SCORE
                && boxes_meet(&outl[a], &outl[b])
                && ev.image.is_some_and(|img| {
                    let c = &cands[a];
                    face_is_other_part_inside(&c.h, &self.parts[c.part], img, &outl[b])
                })
        };
        let mut order: Vec<usize> = (0..cands.len()).collect();
        let mut i = 0;
        while i < order.len() {
            let a = order[i];
            let better = (i + 1..order.len()).find(|&k| {
                let b = order[k];
                cands[a].score < WHOLE_SCORE
                    && cands[b].score >= cands[a].score + PAIR_MARGIN
                    && ((outline_overlap(&outl[a], &outl[b]) >= PAIR_OVERLAP && !own_beyond(a, b))
                        || lies_over(a, b))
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

    /// Appends the openings of candidate `c` (index `ci` in resolution
    /// order) and the windows of its seen holes, through which what lies
    /// under it shows (nothing without the image).
    fn look_through(
        &self,
        c: &Candidate,
        ci: usize,
        ev: &ImageEvidence<'_>,
        openings: &mut Vec<(usize, Opening)>,
        hole_windows: &mut Vec<(usize, HoleWindow)>,
    ) {
        let Some(img) = ev.image else {
            return;
        };
        let prep = &self.parts[c.part];
        openings.extend(openings_of(&c.h, prep, img).into_iter().map(|o| (ci, o)));
        hole_windows.extend(
            hole_windows_of(&c.h, prep, &ev.omap, img)
                .into_iter()
                .map(|w| (ci, w)),
        );
    }

    /// Whether candidate `c` (index `ci` in resolution order, image outline
    /// `outline`) is contradicted by the image: a shorter part's end inside
    /// it, two materials around its holes, a textured face, an end
    /// running on over a textured table, a long side
    /// ending in an unexplained unseen stretch, its face missing through the
    /// opening of a part it would lie under (a tyre's bore, among the
    /// openings in `over`), its next hole seen beyond an
    /// unseen end (as a conic, or in the image's colours), or its face
    /// running on past an unseen end into a longer candidate (`all`) — with
    /// what lies under the detections accepted so far or under other
    /// candidates seen whole (`over`) left out. Returns the test that
    /// contradicts it (for the trace).
    #[allow(clippy::too_many_arguments)]
    fn contradicted(
        &self,
        c: &Candidate,
        ci: usize,
        outline: &[[f64; 2]],
        ev: &ImageEvidence<'_>,
        over: &Overlying<'_>,
        neighbours: &[(usize, Vec<[f64; 2]>)],
        all: &[Longer],
        claimed: &[bool],
        params: &RecognitionParams,
        scratch: &mut Scratch,
    ) -> Option<&'static str> {
        if params.contradiction_weight <= 0.0 {
            return None;
        }
        let prep = &self.parts[c.part];
        let Overlying {
            whole,
            whole_hiders,
            openings,
            hole_windows,
            accepted,
            accepted_hiders,
        } = *over;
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
        // a side running under a part lying over this one is hidden by
        // its wall too (an unseen stretch of a side next to an occluder's
        // outline)
        let hidden_by_walls = |q: [f64; 2]| {
            accepted_hiders.iter().any(|o| o.hides(q, &ev.omap))
                || whole_hiders
                    .iter()
                    .any(|(i, o)| *i != ci && o.hides(q, &ev.omap))
        };
        if face_evidence(&c.h, prep, &ev.omap, &hidden_by_walls).textured() {
            return Some("textured face");
        }
        if ev
            .image
            .is_some_and(|img| textured_end(&c.h, prep, &ev.omap, img, &hidden_by_walls))
        {
            return Some("textured end");
        }
        if ev
            .image
            .is_some_and(|img| table_at_end(&c.h, prep, img, &hidden_by_walls))
        {
            return Some("table at end");
        }
        if unexplained_side_end(&c.h, prep, &ev.omap, &hidden_by_walls) {
            return Some("side end");
        }
        if let Some(img) = ev.image {
            let others: Vec<&Opening> = openings
                .iter()
                .filter(|(i, _)| *i != ci)
                .map(|(_, o)| o)
                .collect();
            if missing_through_opening(&c.h, prep, img, &others, &hidden) {
                return Some("missing through opening");
            }
            let windows: Vec<&HoleWindow> = hole_windows
                .iter()
                .filter(|(i, _)| *i != ci)
                .map(|(_, w)| w)
                .collect();
            if missing_through_hole(&c.h, prep, img, outline, &windows, &hidden) {
                return Some("missing through hole");
            }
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
            if self.longer_holding(c.score, ci, outline, &pts, all, whole, ev) {
                return Some("face beyond end");
            }
        }
        let reason = hole_seen(&hidden)?;
        // the hole may be a neighbour's laid end to end with this part: a
        // part well seen whose outline does not overlap this one's (a longer
        // part this one lies inside, or one a hole off, overlaps it)
        let beside = beside(outline, ci, neighbours);
        if beside.is_empty() {
            return Some(reason);
        }
        let hidden_or_beside =
            |q: [f64; 2]| hidden(q) || beside.iter().any(|poly| inside_polygon(poly, q));
        hole_seen(&hidden_or_beside)
    }

    /// Whether another candidate of `all` (not `ci`) of a longer part holds
    /// candidate `ci` (score `score`, image outline `outline`) and the
    /// points `pts` where its face runs on past an unseen end: an outline
    /// larger by [`LONGER_AREA`] holding [`LONGER_INSIDE`] of this one's
    /// vertices and every point, scoring at most [`LONGER_MARGIN`] less, and
    /// showing no shorter part's end inside it ([`shorter_part`]; under
    /// candidates seen whole, `whole`, the test excuses its rest). That
    /// longer part is what the image shows, its rest hidden — unless the
    /// image shows it ending earlier, which is this one's end.
    #[allow(clippy::too_many_arguments)]
    fn longer_holding(
        &self,
        score: f64,
        ci: usize,
        outline: &[[f64; 2]],
        pts: &[[f64; 2]],
        all: &[Longer],
        whole: &[(usize, Vec<[f64; 2]>)],
        ev: &ImageEvidence<'_>,
    ) -> bool {
        let area = polygon_area(outline).abs();
        all.iter().any(|l| {
            let poly = &l.outline;
            l.index != ci
                && l.score >= score - LONGER_MARGIN
                && polygon_area(poly).abs() > LONGER_AREA * area
                && pts.iter().all(|&q| inside_polygon(poly, q))
                && outline.iter().filter(|&&q| within(poly, q)).count() as f64
                    >= LONGER_INSIDE * outline.len() as f64
                && !*l.shorter.get_or_init(|| {
                    let occluded = |q: [f64; 2]| {
                        whole
                            .iter()
                            .any(|(i, poly)| *i != l.index && inside_polygon(poly, q))
                    };
                    shorter_part(&l.h, &self.parts[l.part], &ev.omap, ev.image, &occluded)
                })
        })
    }

    /// Verification score of part `pi` under `h`; also the number of
    /// distinct supporting edge pixels (left in `scratch.hits`). An end
    /// contradicted by the sides running on past it is not held against
    /// the part when another part's face lies along them there
    /// ([`other_face_beyond_ends`]): a part of another colour lies over
    /// this one's end, end to end with it.
    fn score(
        &self,
        h: &Homography,
        pi: usize,
        ev: &ImageEvidence<'_>,
        on: ScoreOn<'_>,
        params: &RecognitionParams,
        scratch: &mut Scratch,
    ) -> (f64, usize) {
        let prep = &self.parts[pi];
        let (score, pixels) = score_samples(
            h,
            prep,
            &ev.omap,
            on,
            params.contradiction_weight,
            params.accept_score,
            scratch,
        );
        // sides running on past an unseen end are another part's when
        // another face lies beyond it (looked at only when it matters)
        if let Some(img) = ev.image.filter(|_| {
            !scratch.contradicted_ends.is_empty() && scratch.uncontradicted >= params.accept_score
        }) {
            if other_face_beyond_ends(h, prep, img, &scratch.contradicted_ends) {
                return (scratch.uncontradicted, pixels);
            }
        }
        (score, pixels)
    }

    fn detection(&self, c: &Candidate) -> Detection {
        let part = &self.model.parts[c.part];
        detection_of(part, &c.h, c.credibility, c.score)
    }
}

/// Whether the bounding boxes of outlines `a` and `b` meet.
fn boxes_meet(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let (p, q) = (outline_box(a), outline_box(b));
    p[0] <= q[2] && q[0] <= p[2] && p[1] <= q[3] && q[1] <= p[3]
}

/// Whether image point `q` lies inside outline `poly` or within twice
/// [`PAIR_EDGE_PX`] of it (an outline vertex of a part lying inside another).
fn within(poly: &[[f64; 2]], q: [f64; 2]) -> bool {
    inside_polygon(poly, q)
        || (0..poly.len())
            .any(|j| segment_distance(poly[j], poly[(j + 1) % poly.len()], q) <= 2.0 * PAIR_EDGE_PX)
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

/// Two detections of one part whose outlines overlap by more than this
/// (intersection over union) are one instance reported twice.
const DUPLICATE_OVERLAP: f64 = 0.5;
/// …unless their centres lie more than this times the square root of the
/// outline's area apart: then they are one part in two poses (a slat placed
/// a hole off along another — a hole spacing is 0.37 of that for a 7-hole
/// slat, 0.57 for a 3-hole one), rivals for [`RecognitionParams::ambiguity_margin`].
/// Measured over eleven seed sets: 0.12, 0.2 and 0.3 decline the same.
const SHIFTED_RIVAL: f64 = 0.2;
/// The same for a round part (see [`lone_conic`]): two rims lying flat
/// cannot overlap at all, and the foot of one seen at a slant (its wall's
/// bottom contour, a lone conic) lies about half a radius off it.
const ROUND_DUPLICATE_OVERLAP: f64 = 0.2;

/// Two detections of one part whose smaller outline lies inside the larger
/// one by more than this fraction of its area are one instance reported
/// twice, however their sizes differ: two copies of one rigid part cannot
/// lie one within the other. (A tyre on a low-contrast table, its bore and
/// the inner wall's foot taken for a smaller tyre's outer and inner rims,
/// overlaps the real one by a fourth of the union.) Measured over eleven
/// seed sets and six more: 0.7 and 0.85 give the same results.
const NESTED_DUPLICATE: f64 = 0.8;

/// Whether two detections of one part (`round`: a round part, see
/// [`ROUND_DUPLICATE_OVERLAP`]) with outlines `a` and `b` are one instance
/// reported twice: they overlap by more than [`DUPLICATE_OVERLAP`]
/// (intersection over union), or one lies within the other
/// ([`NESTED_DUPLICATE`]).
fn one_instance(round: bool, a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let (iou, nesting) = contradictions::outline_overlap_nesting(a, b);
    let overlap = if round {
        ROUND_DUPLICATE_OVERLAP
    } else {
        DUPLICATE_OVERLAP
    };
    iou > overlap || nesting > NESTED_DUPLICATE
}

/// A candidate another may lie inside, for [`Recognizer::contradicted`]'s
/// face-beyond-end test: its index, part, pose, score and outline, and
/// whether the image shows a shorter part's end inside it (found once, when
/// asked).
struct Longer {
    index: usize,
    part: usize,
    h: Homography,
    score: f64,
    outline: Vec<[f64; 2]>,
    shorter: std::cell::OnceCell<bool>,
}

/// A pose to verify: a hypothesis', or a completion's (see [`completion`]).
#[derive(Debug, Clone, Copy)]
struct Proposed {
    part: usize,
    credibility: f64,
    completion: bool,
}

/// The state of verification: the candidates so far, the rejected
/// hypotheses, the initial poses verified (hypotheses', completions'), and
/// how many were.
#[derive(Default)]
struct Verification {
    cands: Vec<Candidate>,
    rejected: Vec<Rejected>,
    verified_poses: Vec<(usize, [f64; 2], Homography)>,
    completion_poses: Vec<(usize, [f64; 2], Homography)>,
    verified: usize,
    scratch: Scratch,
}

/// A rejected hypothesis: its part, and its initial pose's centre, size and
/// homography.
struct Rejected {
    part: usize,
    center: [f64; 2],
    size: f64,
    h: Homography,
}

/// Whether a hypothesis of `part` in initial pose `h0` (centre `c0`, size
/// `size0`, the part's outline `outline`) comes after
/// [`MAX_REJECTED_AROUND`] rejected ones of the part around its place
/// (centres within 0.1 of the size) in roughly its pose (the outline lying
/// within [`REJECTED_POSE`] of the size of where it lies,
/// [`outlines_within`]), and is skipped.
fn rejected_around(
    rejected: &[Rejected],
    part: usize,
    h0: &Homography,
    c0: [f64; 2],
    size0: f64,
    outline: &[[f64; 2]],
) -> bool {
    rejected
        .iter()
        .filter(|r| {
            r.part == part
                && dist(r.center, c0) < 0.1 * r.size.max(size0)
                && outlines_within(&r.h, h0, outline, REJECTED_POSE * size0)
        })
        .count()
        >= MAX_REJECTED_AROUND
}

/// After this many rejected hypotheses of a part around one place, in
/// roughly one pose (outline within [`REJECTED_POSE`] of the part's size
/// of where it lies), further ones there are skipped.
const MAX_REJECTED_AROUND: usize = 3;
/// See [`MAX_REJECTED_AROUND`]: a hypothesis turned or mirrored about the
/// same centre as rejected ones may be the right one, unless the part's
/// outline lies where it lay (a symmetric part turned onto itself).
const REJECTED_POSE: f64 = 0.2;

/// A hypothesis whose initial pose puts every outline vertex within this
/// fraction of the part's size of an accepted candidate's is its duplicate.
const DUPLICATE_POSE: f64 = 0.2;
/// …or within this of a candidate seen whole's (it cannot be bettered, so
/// anything roughly in its pose is a duplicate — but not a part crossing it
/// at its middle).
const DUPLICATE_POSE_WHOLE: f64 = 1.0;
