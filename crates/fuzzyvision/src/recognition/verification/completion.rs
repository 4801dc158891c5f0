//! Completion: the poses of a longer part that holds a candidate's part as a
//! sub-shape (a 7-hole slat holding a 5-hole one at three places along it).
//!
//! A longer part with its rest hidden under other parts leaves few of its own
//! configurations in view, and the pose from those — a conic pair fixes
//! scale across the axis only by the conics' conjugate diameters — is often
//! too poor for refinement to mend (a side 10 px off lies beyond its reach):
//! the longer part then scores low and the shorter one, well posed on the
//! same holes, wins. Each candidate of a part that some longer part holds
//! therefore also proposes that longer part's poses, one per placement of
//! the sub-shape in it, and these are verified like any hypothesis;
//! conflict resolution (description gain) then chooses between the two.
//!
//! The placements come from the models alone ([`embeddings`]): a similarity
//! taking every conic of the shorter part onto a conic of the longer one of
//! the same size, with the shorter part's outline inside the longer's.

use super::contradictions::outlines_within;
use super::prepare::{inside_polygon, polygon_area, segment_distance};
use crate::geometry::{Ellipse, Homography};
use crate::recognition::configurations::dist;
use crate::recognition::model_base::{ModelBase, PartModel};
use nalgebra::Matrix3;

/// A placement of a part in a longer part of the model base.
#[derive(Debug, Clone)]
pub(super) struct Embedding {
    /// The longer part's index.
    pub(super) longer: usize,
    /// `longer_model_from_sub_model`: a similarity.
    pub(super) longer_from_sub: Homography,
}

/// A mapped conic centre lies on the longer part's conic within this
/// fraction of the conic's size…
const CENTRE_TOLERANCE: f64 = 0.25;
/// …the two sizes within this ratio of each other.
const SIZE_RATIO: f64 = 1.25;
/// The sub-shape's mapped outline lies within this fraction of the longer
/// outline's size (square root of its area) outside it, at most.
const OUTLINE_SLACK: f64 = 0.05;
/// Two placements putting the longer part's outline within this fraction
/// of the shorter part's size of each other are one.
const SAME_PLACEMENT: f64 = 0.1;

fn size(e: &Ellipse) -> f64 {
    (e.semi_axes[0] * e.semi_axes[1]).sqrt()
}

/// The similarity `z ↦ m z + t` (points as complex numbers) taking `a` to
/// `c` and `b` to `d`; `None` when `a` and `b` coincide.
fn similarity_through(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> Option<Matrix3<f64>> {
    let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
    let (vx, vy) = (d[0] - c[0], d[1] - c[1]);
    let n = ux * ux + uy * uy;
    if n < 1e-9 {
        return None;
    }
    // m = v / u
    let (mr, mi) = ((vx * ux + vy * uy) / n, (vy * ux - vx * uy) / n);
    let tx = c[0] - (mr * a[0] - mi * a[1]);
    let ty = c[1] - (mi * a[0] + mr * a[1]);
    Some(Matrix3::new(mr, -mi, tx, mi, mr, ty, 0.0, 0.0, 1.0))
}

/// Whether `s` takes every conic of `sub` onto a distinct conic of `longer`
/// of the same size, and `sub`'s outline inside `longer`'s.
fn holds(s: &Homography, sub: &PartModel, longer: &PartModel) -> bool {
    let scale = s.matrix()[(0, 0)].hypot(s.matrix()[(1, 0)]) / s.matrix()[(2, 2)].abs();
    let mut used = vec![false; longer.ellipses.len()];
    for e in &sub.ellipses {
        let Some(c) = s.apply_xy(e.center) else {
            return false;
        };
        let r = scale * size(e);
        let found = longer.ellipses.iter().enumerate().position(|(j, f)| {
            !used[j]
                && dist(f.center, c) <= CENTRE_TOLERANCE * r
                && (1.0 / SIZE_RATIO..=SIZE_RATIO).contains(&(size(f) / r))
        });
        match found {
            Some(j) => used[j] = true,
            None => return false,
        }
    }
    let slack = OUTLINE_SLACK * polygon_area(&longer.outline).abs().sqrt();
    let n = longer.outline.len();
    sub.outline.iter().all(|&p| {
        s.apply_xy(p).is_some_and(|q| {
            inside_polygon(&longer.outline, q)
                || (0..n).any(|j| {
                    segment_distance(longer.outline[j], longer.outline[(j + 1) % n], q) <= slack
                })
        })
    })
}

/// Per part of `model`, its placements in every longer part: similarities
/// fixed by the shorter part's two conics farthest apart mapped onto an
/// ordered pair of the longer part's, kept when every conic and the
/// outline fit ([`holds`]); placements putting the longer part in one
/// place (a symmetric part turned onto itself) counted once. A part with
/// fewer than two conics, or whose conics all share a centre (a rim), has
/// none: two centres fix nothing then.
pub(super) fn embeddings(model: &ModelBase) -> Vec<Vec<Embedding>> {
    model
        .parts
        .iter()
        .map(|sub| {
            let mut out: Vec<Embedding> = Vec::new();
            let Some((a, b)) = farthest_pair(sub) else {
                return out;
            };
            let sub_size = polygon_area(&sub.outline).abs().sqrt();
            for (li, longer) in model.parts.iter().enumerate() {
                if longer.ellipses.len() <= sub.ellipses.len() {
                    continue;
                }
                for (ci, c) in longer.ellipses.iter().enumerate() {
                    for (di, d) in longer.ellipses.iter().enumerate() {
                        if ci == di {
                            continue;
                        }
                        let Some(s) = similarity_through(a.center, b.center, c.center, d.center)
                            .and_then(|m| Homography::new(m).ok())
                        else {
                            continue;
                        };
                        if !holds(&s, sub, longer) {
                            continue;
                        }
                        let inv = s.inverse();
                        let known = out.iter().any(|e| {
                            e.longer == li
                                && outlines_within(
                                    &e.longer_from_sub.inverse(),
                                    &inv,
                                    &longer.outline,
                                    SAME_PLACEMENT * sub_size,
                                )
                        });
                        if !known {
                            out.push(Embedding {
                                longer: li,
                                longer_from_sub: s,
                            });
                        }
                    }
                }
            }
            out
        })
        .collect()
}

/// The two conics of `part` farthest apart, when apart by more than the
/// larger's size.
fn farthest_pair(part: &PartModel) -> Option<(&Ellipse, &Ellipse)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for i in 0..part.ellipses.len() {
        for j in i + 1..part.ellipses.len() {
            let d = dist(part.ellipses[i].center, part.ellipses[j].center);
            if best.is_none_or(|b| d > b.0) {
                best = Some((d, i, j));
            }
        }
    }
    let (d, i, j) = best?;
    let (a, b) = (&part.ellipses[i], &part.ellipses[j]);
    (d > size(a).max(size(b))).then_some((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognition::configurations::tests::slat_prims;
    use crate::recognition::configurations::{Primitives, Segment};
    use crate::recognition::verification::synthetic::{map_prims, similarity, slat_model, view_of};
    use crate::recognition::verification::{ImageEvidence, Recognizer};
    use crate::recognition::RecognitionParams;

    #[test]
    fn a_slat5_lies_in_a_slat7_at_three_places_and_a_slat3_in_both() {
        let mut mb = ModelBase::new();
        for (name, holes) in [("slat5", 5), ("slat7", 7), ("slat3", 3)] {
            mb.upsert(slat_model(name, holes).0);
        }
        let at = |name: &str| mb.parts.iter().position(|p| p.name == name).unwrap();
        let (s3, s5, s7) = (at("slat3"), at("slat5"), at("slat7"));
        let e = embeddings(&mb);
        let places =
            |sub: usize, longer: usize| e[sub].iter().filter(|x| x.longer == longer).count();
        assert_eq!(places(s5, s7), 3, "{:?}", e[s5]);
        assert_eq!(e[s5].len(), 3);
        assert!(e[s7].is_empty());
        assert_eq!(places(s3, s5), 3);
        assert_eq!(places(s3, s7), 5);
    }

    /// A slat7 (holes 50 px apart along x, centred on the origin) whose
    /// ends beyond |x| = `cut` lie under two squares, the squares' edges
    /// at the cut.
    fn slat7_between_two_squares(cut: f64) -> Primitives {
        let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
        let mut p = Primitives::default();
        for l in &slat7.lines {
            let clip = |q: [f64; 2]| [q[0].clamp(-cut, cut), q[1]];
            if let Some(s) = Segment::new(clip(l.p0), clip(l.p1)).filter(|s| s.length > 1.0) {
                p.lines.push(s);
            }
        }
        p.conics.extend(
            slat7
                .conics
                .iter()
                .filter(|c| c.ellipse.center[0].abs() < cut)
                .cloned(),
        );
        for x in [cut, -cut - 160.0] {
            let sq = [[x, -80.0], [x + 160.0, -80.0], [x + 160.0, 80.0], [x, 80.0]];
            p.lines
                .extend((0..4).map(|i| Segment::new(sq[i], sq[(i + 1) % 4]).unwrap()));
        }
        p
    }

    #[test]
    fn a_slat5_candidate_proposes_the_slat7_poses_that_hold_it() {
        // only the slat5's hypotheses are verified: the slat7 candidate
        // can come from the slat5 candidate's placements in it alone
        let mut mb = ModelBase::new();
        for (name, holes) in [("slat5", 5), ("slat7", 7)] {
            mb.upsert(slat_model(name, holes).0);
        }
        let rec = Recognizer::new(mb);
        let at = |name: &str| rec.model.parts.iter().position(|p| p.name == name).unwrap();
        let (s5, s7) = (at("slat5"), at("slat7"));
        let params = RecognitionParams::default();
        let h = similarity(10.0, 1.0, 320.0, 240.0);
        let (edges, features) =
            view_of(&map_prims(&slat7_between_two_squares(115.0), &h), 640, 480);
        let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
        let (hyps, _) = rec.hypotheses(&ev, &params);
        let slat5_hyps: Vec<_> = hyps.into_iter().filter(|hy| hy.part == s5).collect();
        assert!(!slat5_hyps.is_empty());
        let (cands, _) = rec.verify(&ev, &slat5_hyps, &params);
        assert!(cands.iter().any(|c| c.part == s5), "no slat5 candidate");
        let want = h.apply_xy([0.0, 0.0]).unwrap();
        let slat7 = cands
            .iter()
            .filter(|c| c.part == s7)
            .min_by(|a, b| dist(a.center, want).total_cmp(&dist(b.center, want)))
            .expect("a slat7 candidate");
        assert!(
            dist(slat7.center, want) < 2.0,
            "{:?} vs {want:?}",
            slat7.center
        );
        assert!(slat7.score >= params.accept_score, "{}", slat7.score);
    }
}
