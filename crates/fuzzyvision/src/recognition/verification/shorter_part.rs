use super::super::configurations::tests::slat_prims;
use super::contradictions::*;
use super::evidence::*;
use super::pose::*;
use super::prepare::*;
use super::synthetic::*;
use super::*;
use crate::edges::Edges;
use crate::recognition::configurations::{Primitives, Segment};
use nalgebra::Vector3;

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
    let h =
        Homography::new(h5.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap())
            .unwrap();
    let (score, _) = rec.score(&h, 0, &ev, ScoreOn::Every, &params, &mut Scratch::default());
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
    let h =
        Homography::new(h5.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap())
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

/// The slat7 recogniser, the pose (image from model) of a slat7 turned by
/// `angle_deg` about the image centre and the edges of its view.
fn slat7_in_view(angle_deg: f64) -> (Recognizer, Homography, Edges) {
    let (rec, reference) = slat7_recognizer();
    let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let h7 = similarity(angle_deg, 1.0, 320.0, 240.0);
    let h = model_pose(&h7, &reference);
    let (edges, _) = view_of(&map_prims(&slat7, &h7), 640, 480);
    (rec, h, edges)
}

/// The pose (image from model) of a part placed by `h7` (image from its
/// own frame) when its model's reference view is `reference`.
fn model_pose(h7: &Homography, reference: &Homography) -> Homography {
    Homography::new(h7.matrix() * reference.matrix().try_inverse().unwrap()).unwrap()
}

/// The edge points of `edges` as [`OrientationMap::from_points`] takes them.
fn edge_points(edges: &Edges) -> Vec<(f32, f32, f32, f32)> {
    edges
        .chains
        .iter()
        .flat_map(|c| c.points.iter().map(|p| (p.x, p.y, p.gx, p.gy)))
        .collect()
}

#[test]
fn a_textured_face_is_not_a_part() {
    let (rec, h, edges) = slat7_in_view(10.0);
    let prep = &rec.parts[0];
    let plain = OrientationMap::from_edges(&edges);
    let f = face_evidence(&h, prep, &plain, &|_| false);
    assert!(f.probes >= MIN_FACE_PROBES && !f.textured(), "{f:?}");
    // an occluder's straight boundary across the face: still plain
    let mut pts = edge_points(&edges);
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
fn an_occluders_boundary_beside_a_small_visible_face_is_no_texture() {
    // a slat7 lying along x over 145…495 under an occluder covering all
    // but its last 20 px (image x > 475): the occluder's boundary, walls
    // and shadow — edges on every column over 475…478 — lie along the
    // face in view; they are no texture of the face's
    let (rec, h, edges) = slat7_in_view(0.0);
    let prep = &rec.parts[0];
    let band =
        |x0: u32| (x0..x0 + 4).flat_map(|x| (0..480).map(move |y| (x as f32, y as f32, 1.0, 0.0)));
    let own: Vec<(f32, f32, f32, f32)> = edge_points(&edges)
        .into_iter()
        .filter(|p| p.0 > 475.0)
        .collect();
    let at_boundary = OrientationMap::from_points(640, 480, own.iter().copied().chain(band(475)));
    let under = |q: [f64; 2]| q[0] < 475.0;
    let f = face_evidence(&h, prep, &at_boundary, &under);
    assert!(f.probes > 0 && f.textured == 0, "{f:?}");
    // the same band crossing the face in view, away from the occluder,
    // is looked at
    let inside = OrientationMap::from_points(640, 480, own.iter().copied().chain(band(484)));
    let f = face_evidence(&h, prep, &inside, &under);
    assert!(f.textured > 0, "{f:?}");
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
    let h = model_pose(&h7, &reference);
    let (score, _) = rec.score(&h, 0, &ev, ScoreOn::Every, &params, &mut Scratch::default());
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
        let (score, _) = rec.score(&h, 0, &ev, ScoreOn::Every, &params, &mut Scratch::default());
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
        gain: 0.0,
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
    let h =
        Homography::new(h7.matrix() * shift.matrix() * reference.matrix().try_inverse().unwrap())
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

/// A slat7 placed by `h7` on the table, its face coloured `face(u)` (slat
/// frame point) and its holes showing the table.
fn painted_slat7(h7: &Homography, face: &dyn Fn([f64; 2]) -> image::Rgb<u8>) -> RgbImage {
    paint_in(h7, |u| {
        if u[0].abs() <= 175.0 && u[1].abs() <= 20.0 && !in_hole_of(7, u) {
            face(u)
        } else {
            TABLE
        }
    })
}

/// A blue slat7's face with its holes, placed by `h7` over x = −175…`to` of
/// its frame, then `beyond` up to x = `end`, on the table.
fn blue_slat7(h7: &Homography, to: f64, beyond: image::Rgb<u8>, end: f64) -> RgbImage {
    paint_in(h7, |u| {
        if u[1].abs() > 20.0 || u[0] < -175.0 || u[0] > end {
            TABLE
        } else if u[0] > to {
            beyond
        } else if in_hole_of(7, u) {
            TABLE
        } else {
            BLUE
        }
    })
}

#[test]
fn a_face_running_on_past_an_unseen_end_is_found() {
    // a slat7 candidate over x = −175…175 of a blue face painted on as
    // far as `to`, then `beyond` (the table, or an occluder) up to 300
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(10.0, 1.0, 300.0, 240.0);
    let h = model_pose(&h7, &reference);
    let paint = |to: f64, beyond: image::Rgb<u8>| blue_slat7(&h7, to, beyond, 300.0);
    let unseen = vec![false; prep.samples.len()];
    let seen = vec![true; prep.samples.len()];
    let nothing = |_: [f64; 2]| false;
    // the face runs on past the unseen right end: found there
    let runs_on = paint(300.0, BLUE);
    let pts =
        face_beyond_end(&h, prep, &runs_on, &unseen, &nothing).expect("the face beyond the end");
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
    let h = model_pose(&h7, &reference);
    let slat = |face: &dyn Fn([f64; 2]) -> image::Rgb<u8>| painted_slat7(&h7, face);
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

#[test]
fn a_candidate_running_on_over_a_textured_table_has_a_textured_end() {
    // a slat7 candidate over x = −175…175 where the blue face ends at
    // `to`; around it the table is a grid of lines every 6 px (cloth) or
    // plain, and over x > `to` lies the table or an occluder
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(0.0, 1.0, 320.0, 240.0);
    let h = model_pose(&h7, &reference);
    let on_slat = |u: [f64; 2]| u[1].abs() <= 20.0 && u[0].abs() <= 175.0;
    let paint = |to: f64, beyond: image::Rgb<u8>| blue_slat7(&h7, to, beyond, 175.0);
    // edges every 6 px over the slat frame places where `lined(u)`
    let lines = |lined: &dyn Fn([f64; 2]) -> bool| {
        let mut pts = Vec::new();
        for y in 0..480u32 {
            for x in 0..640u32 {
                let u = h7.inverse().apply_xy([x as f64, y as f64]).unwrap();
                if lined(u) && (x % 6 == 0 || y % 6 == 0) {
                    let g = if x % 6 == 0 { (1.0, 0.0) } else { (0.0, 1.0) };
                    pts.push((x as f32, y as f32, g.0, g.1));
                }
            }
        }
        OrientationMap::from_points(640, 480, pts)
    };
    let nothing = |_: [f64; 2]| false;
    // a slat5's worth of blue face, the candidate running on over cloth
    let short = paint(75.0, TABLE);
    let cloth = lines(&|u| !on_slat(u) || u[0] > 75.0);
    assert!(textured_end(&h, prep, &cloth, &short, &nothing));
    // a slat7 taken over a slat5 lying on the cloth: the face ends a hole
    // before the candidate does (50 of 350 px), the cloth's stripes running
    // on along the sides — a region reaching 0.3 of the length in holds as
    // much face as cloth
    let slat5 = paint(125.0, TABLE);
    let cloth5 = lines(&|u| !on_slat(u) || u[0] > 125.0);
    assert!(textured_end(&h, prep, &cloth5, &slat5, &nothing));
    // the face all along: the cloth's lines stop at its sides
    let whole = paint(175.0, BLUE);
    let around = lines(&|u| !on_slat(u));
    assert!(!textured_end(&h, prep, &around, &whole, &nothing));
    // what lies there hidden under another detection proves nothing
    let right = |q: [f64; 2]| h7.inverse().apply_xy(q).unwrap()[0] > 75.0;
    assert!(!textured_end(&h, prep, &cloth, &short, &right));
    // a plain table with a structured grey occluder over the end: its
    // edges are the occluder's own, not the table's
    let covered = paint(75.0, GREY);
    let occluder = lines(&|u| on_slat(u) && u[0] > 75.0);
    assert!(!textured_end(&h, prep, &occluder, &covered, &nothing));
}

#[test]
fn a_part_under_a_tyre_shows_through_its_bore() {
    // a blue slat7 candidate whose right end (x > 100 of its frame) lies
    // under a grey tyre found whole, the tyre's bore over x = 120…170;
    // where the slat would lie in the bore, `through` shows
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(10.0, 1.0, 300.0, 240.0);
    let h = model_pose(&h7, &reference);
    let in_bore = |u: [f64; 2]| (120.0..170.0).contains(&u[0]) && u[1].abs() < 30.0;
    let paint = |through: image::Rgb<u8>| {
        paint_in(&h7, |u| {
            if in_bore(u) {
                if u[1].abs() <= 20.0 {
                    through
                } else {
                    TABLE
                }
            } else if u[0] > 100.0 && u[1].abs() < 40.0 {
                GREY
            } else if u[1].abs() > 20.0 || u[0] < -175.0 || in_hole_of(7, u) {
                TABLE
            } else {
                BLUE
            }
        })
    };
    let bore = Opening {
        polygon: [[120.0, -30.0], [170.0, -30.0], [170.0, 30.0], [120.0, 30.0]]
            .iter()
            .map(|&p| h7.apply_xy(p).unwrap())
            .collect(),
        material: Some(colour::ColourSample {
            hue_deg: 0.0,
            saturation: 0.0,
            intensity: 110.0,
        }),
    };
    let x = |q: [f64; 2]| h7.inverse().apply_xy(q).unwrap()[0];
    let under_tyre = |q: [f64; 2]| x(q) > 100.0;
    // the table shows in the bore where the slat would run on: no slat there
    let through_table = paint(TABLE);
    assert!(missing_through_opening(
        &h,
        prep,
        &through_table,
        &[&bore],
        &under_tyre
    ));
    // with no opening, or the slat's face seen through it, or the tyre's
    // own wall hiding it, nothing contradicts the candidate
    assert!(!missing_through_opening(
        &h,
        prep,
        &through_table,
        &[],
        &under_tyre
    ));
    for through in [BLUE, GREY] {
        let img = paint(through);
        assert!(!missing_through_opening(
            &h,
            prep,
            &img,
            &[&bore],
            &under_tyre
        ));
    }
}

#[test]
fn a_slat_of_another_colour_along_an_end_is_another_part() {
    // a blue slat7 over x = −175…175 whose right end lies under a part
    // painted over x = 175…300: its sides run on there, but whose?
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(10.0, 1.0, 300.0, 240.0);
    let h = model_pose(&h7, &reference);
    let inv7 = h7.inverse();
    let right: Vec<usize> = (0..prep.ends.len())
        .filter(|&i| inv7.apply_xy(h.apply_xy(prep.ends[i].at).unwrap()).unwrap()[0] > 0.0)
        .collect();
    assert_eq!(right.len(), 2, "both long sides end on the right");
    // beyond the end, `beyond(u)` where not `None`; the blue face or the
    // table elsewhere
    let paint = |beyond: &dyn Fn([f64; 2]) -> Option<image::Rgb<u8>>| {
        paint_in(&h7, |u| {
            if u[0] > 175.0 && u[0] <= 300.0 {
                if let Some(c) = beyond(u) {
                    return c;
                }
            }
            if u[1].abs() > 20.0 || u[0].abs() > 175.0 || in_hole_of(7, u) {
                TABLE
            } else {
                BLUE
            }
        })
    };
    let other = |img: &RgbImage| other_face_beyond_ends(&h, prep, img, &right);
    // a red slat as wide, end to end with it over its end: another part
    let red_slat = paint(&|u| (u[1].abs() <= 20.0).then_some(RED));
    assert!(other(&red_slat));
    // the blue face running on: the part's own continuation
    let runs_on = paint(&|u| (u[1].abs() <= 20.0).then_some(BLUE));
    assert!(!other(&runs_on));
    // a wider red part over it: its sides are not that part's
    let wide = paint(&|u| (u[1].abs() <= 45.0).then_some(RED));
    assert!(!other(&wide));
    // the blue face showing on beside a narrower red part
    let beside = paint(&|u| (u[1].abs() <= 20.0).then_some(if u[1] > 12.0 { BLUE } else { RED }));
    assert!(!other(&beside));
    // no end contradicted, nothing to explain
    assert!(!other_face_beyond_ends(&h, prep, &red_slat, &[]));
}

#[test]
fn a_face_of_a_part_seen_whole_inside_and_another_outside_lies_under_it() {
    // a slat7 candidate over x = −175…175 whose left three holes' stretch
    // (x < −25) is a red slat3's face and the rest blue
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(10.0, 1.0, 320.0, 240.0);
    let h = model_pose(&h7, &reference);
    let slat = |face: &dyn Fn([f64; 2]) -> image::Rgb<u8>| painted_slat7(&h7, face);
    let slat3: Vec<[f64; 2]> = [
        [-175.0, -20.0],
        [-25.0, -20.0],
        [-25.0, 20.0],
        [-175.0, 20.0],
    ]
    .iter()
    .map(|&p| h7.apply_xy(p).unwrap())
    .collect();
    let two = slat(&|u| if u[0] < -25.0 { RED } else { BLUE });
    assert!(face_is_other_part_inside(&h, prep, &two, &slat3));
    // one material throughout: the slat3 may lie inside it, not over it
    let blue = slat(&|_| BLUE);
    assert!(!face_is_other_part_inside(&h, prep, &blue, &slat3));
    // a part seen whole outside the candidate's face proves nothing
    let away: Vec<[f64; 2]> = [
        [-175.0, 60.0],
        [-25.0, 60.0],
        [-25.0, 100.0],
        [-175.0, 100.0],
    ]
    .iter()
    .map(|&p| h7.apply_xy(p).unwrap())
    .collect();
    assert!(!face_is_other_part_inside(&h, prep, &two, &away));
}

/// A window like `hole_windows_of` gives, of a hole of radius 7.5 about
/// slat frame point `u` under `h7`, through a part of material `material`.
fn window_at(h7: &Homography, u: [f64; 2], material: image::Rgb<u8>) -> HoleWindow {
    let r = HOLE_WINDOW * 7.5;
    let probes = std::iter::once(u)
        .chain((0..6).map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 6.0;
            [u[0] + r * a.cos(), u[1] + r * a.sin()]
        }))
        .map(|p| h7.apply_xy(p).unwrap())
        .collect();
    HoleWindow {
        probes,
        radius_px: 7.5,
        material: Some(crate::recognition::colour::measure(
            &RgbImage::from_pixel(3, 3, material),
            &[[1.0, 1.0]],
        ))
        .flatten(),
    }
}

#[test]
fn a_hole_over_the_face_showing_another_material_contradicts_it() {
    // a blue slat7 under a red part whose hole lies over its face midway
    // between two of its holes: the hole shows what lies under the red part
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(15.0, 1.0, 320.0, 240.0);
    let h = model_pose(&h7, &reference);
    let outline = detection_of(&rec.model.parts[0], &h, 0.0, 0.0).outline;
    let through = |u: [f64; 2], shows: image::Rgb<u8>| {
        let img = painted_slat7(&h7, &|p| {
            if (p[0] - u[0]).powi(2) + (p[1] - u[1]).powi(2) <= 7.5 * 7.5 {
                shows
            } else {
                BLUE
            }
        });
        let w = window_at(&h7, u, RED);
        missing_through_hole(&h, prep, &img, &outline, &[&w], &|_| false)
    };
    // the table through it: the slat does not run on under the red part
    assert!(through([25.0, 0.0], TABLE));
    // its own face through it: it does
    assert!(!through([25.0, 0.0], BLUE));
    // the red part's wall in it says nothing
    assert!(!through([25.0, 0.0], RED));
    // over one of the slat's own holes the table shows through both
    assert!(!through([50.0, 0.0], TABLE));
    // nor is a hole near the slat's side looked through (its rim, shadow
    // and wall mix there)
    assert!(!through([25.0, 14.0], TABLE));
}

#[test]
fn support_on_the_outline_of_a_part_seen_whole_is_borrowed() {
    let (rec, h, edges) = slat7_in_view(0.0);
    let prep = &rec.parts[0];
    let omap = OrientationMap::from_edges(&edges);
    let h7 = similarity(0.0, 1.0, 320.0, 240.0);
    let frame = |pts: [[f64; 2]; 4]| -> Vec<[f64; 2]> {
        pts.iter().map(|&p| h7.apply_xy(p).unwrap()).collect()
    };
    // a part lying along the slat's upper side (its outline on that side)
    let along = frame([[-100.0, 20.0], [100.0, 20.0], [100.0, 80.0], [-100.0, 80.0]]);
    let b = borrowed_support(&h, prep, &omap, &[&along], |_| true);
    assert!(b > 0.1 && b < 0.4, "{b}");
    // one apart from it borrows nothing
    let apart = frame([[-100.0, 40.0], [100.0, 40.0], [100.0, 80.0], [-100.0, 80.0]]);
    assert_eq!(borrowed_support(&h, prep, &omap, &[&apart], |_| true), 0.0);
    // nor one that competes for its place
    assert_eq!(borrowed_support(&h, prep, &omap, &[&along], |_| false), 0.0);
}

#[test]
fn an_end_over_bare_table_is_no_part_of_it() {
    // a blue slat7 candidate whose last hole spacing shows the plain table:
    // the slat ends a hole before its model does
    let (rec, reference) = slat7_recognizer();
    let prep = &rec.parts[0];
    let h7 = similarity(-30.0, 1.0, 320.0, 240.0);
    let h = model_pose(&h7, &reference);
    let at_end = |img: &RgbImage| table_at_end(&h, prep, img, &|_| false);
    assert!(at_end(&blue_slat7(&h7, 125.0, TABLE, 175.0)));
    // the face all the way: it reaches there
    assert!(!at_end(&blue_slat7(&h7, 175.0, BLUE, 175.0)));
    // a red part over the end: what lies under it is not seen
    assert!(!at_end(&blue_slat7(&h7, 125.0, RED, 175.0)));
    // other parts lying beside the slat's middle, on both sides: the table
    // is measured beside the end, where it is bare
    let beside_middle = paint_in(&h7, |u| {
        if u[1].abs() > 20.0 && u[0].abs() < 60.0 {
            RED
        } else if u[1].abs() > 20.0 || u[0] < -175.0 || u[0] > 125.0 || in_hole_of(7, u) {
            TABLE
        } else {
            BLUE
        }
    });
    assert!(at_end(&beside_middle));
    // and where that end is hidden, nothing is looked at
    let bare = blue_slat7(&h7, 125.0, TABLE, 175.0);
    let inv = h7.inverse();
    let hidden = |q: [f64; 2]| inv.apply_xy(q).is_some_and(|u| u[0] > 100.0);
    assert!(!table_at_end(&h, prep, &bare, &hidden));
}

/// The image of the rectangle `x0…x1 × −20…20` of a slat's own frame under `h`.
fn slat_box(h: &Homography, x0: f64, x1: f64) -> Vec<[f64; 2]> {
    [[x0, -20.0], [x1, -20.0], [x1, 20.0], [x0, 20.0]]
        .iter()
        .map(|&p| h.apply_xy(p).unwrap())
        .collect()
}

/// A longer candidate (index 1) in pose `h` for [`Recognizer::longer_holding`].
fn longer_at(rec: &Recognizer, h: Homography, score: f64) -> Longer {
    Longer {
        index: 1,
        part: 0,
        h,
        score,
        outline: detection_of(&rec.model.parts[0], &h, 0.0, 0.0).outline,
        shorter: std::cell::OnceCell::new(),
    }
}

#[test]
fn a_longer_candidate_showing_a_shorter_parts_end_inside_is_not_what_is_seen() {
    // a candidate slat5 (index 0) whose face runs on past its right end
    // into a slat7 candidate holding it: the slat7 is what is seen, its
    // rest hidden — unless the slat7's pose shows the slat5's end inside it
    let (rec, reference) = slat7_recognizer();
    let params = RecognitionParams::default();
    let h5 = similarity(10.0, 1.0, 300.0, 240.0);
    let past_end: Vec<[f64; 2]> = [-10.0, 0.0, 10.0]
        .iter()
        .map(|&y| h5.apply_xy([140.0, y]).unwrap())
        .collect();
    // a slat5 alone, the slat7 laid over it from its left end
    let slat5 = slat_prims(5, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let (edges, features) = view_of(&map_prims(&slat5, &h5), 640, 480);
    let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
    let over = shifted_pose(&h5, &reference, 50.0);
    let outline5 = slat_box(&h5, -125.0, 125.0);
    let all = [longer_at(&rec, over, 0.7)];
    assert!(!rec.longer_holding(0.7, 0, &outline5, &past_end, &all, &[], &ev));
    // a slat7 seen whole, the candidate its left 250 px
    let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let (edges, features) = view_of(&map_prims(&slat7, &h5), 640, 480);
    let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
    let inner = slat_box(&h5, -175.0, 75.0);
    let past_inner: Vec<[f64; 2]> = [-10.0, 0.0, 10.0]
        .iter()
        .map(|&y| h5.apply_xy([100.0, y]).unwrap())
        .collect();
    let all = [longer_at(&rec, model_pose(&h5, &reference), 0.7)];
    assert!(rec.longer_holding(0.7, 0, &inner, &past_inner, &all, &[], &ev));
}
