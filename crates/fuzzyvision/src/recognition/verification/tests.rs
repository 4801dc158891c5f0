use super::super::configurations::tests::slat_prims;
use super::contradictions::*;
use super::evidence::*;
use super::pose::*;
use super::prepare::*;
use super::*;
use crate::geometry::Ellipse;
use crate::recognition::configurations::{Conic, Primitives, Segment};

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
        gain: 0.0,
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
fn one_part_within_another_copy_of_it_is_one_instance() {
    let disc = |r: f64, cx: f64| -> Vec<[f64; 2]> {
        (0..32)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 32.0;
                [cx + r * a.cos(), r * a.sin()]
            })
            .collect()
    };
    // a tyre and its bore taken for a tyre half its size: a fourth of the
    // union, but wholly inside
    let (big, small) = (disc(60.0, 0.0), disc(30.0, 4.0));
    let (iou, nesting) = outline_overlap_nesting(&big, &small);
    assert!((iou - 0.25).abs() < 0.05, "{iou}");
    assert!(nesting > 0.95, "{nesting}");
    assert!(iou < DUPLICATE_OVERLAP);
    assert!(one_instance(false, &small, &big));
    assert!(one_instance(false, &big, &small));
    // two slats crossing at their middles, or lying side by side, are two
    let long = vec![[-50.0, -5.0], [50.0, -5.0], [50.0, 5.0], [-50.0, 5.0]];
    let across: Vec<[f64; 2]> = long.iter().map(|p| [p[1], p[0]]).collect();
    assert!(!one_instance(false, &long, &across));
    let beside: Vec<[f64; 2]> = long.iter().map(|p| [p[0], p[1] + 10.0]).collect();
    assert!(!one_instance(false, &long, &beside));
    // …and the same slat shifted by a fifth of its length is one
    let shifted: Vec<[f64; 2]> = long.iter().map(|p| [p[0] + 20.0, p[1]]).collect();
    assert!(one_instance(false, &long, &shifted));
}

#[test]
fn outline_overlap_counts_the_grid_points_inside_polygon_finds() {
    use rand::{Rng, SeedableRng};
    // the point-by-point definition
    let reference = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        let lo = |p: &[[f64; 2]], k: usize| p.iter().map(|q| q[k]).fold(f64::INFINITY, f64::min);
        let hi =
            |p: &[[f64; 2]], k: usize| p.iter().map(|q| q[k]).fold(f64::NEG_INFINITY, f64::max);
        let (x0, y0) = (lo(a, 0).min(lo(b, 0)), lo(a, 1).min(lo(b, 1)));
        let (x1, y1) = (hi(a, 0).max(hi(b, 0)), hi(a, 1).max(hi(b, 1)));
        let (mut both, mut either) = (0, 0);
        for i in 0..24 {
            for j in 0..24 {
                let q = [
                    x0 + (i as f64 + 0.5) / 24.0 * (x1 - x0),
                    y0 + (j as f64 + 0.5) / 24.0 * (y1 - y0),
                ];
                let (ia, ib) = (inside_polygon(a, q), inside_polygon(b, q));
                both += usize::from(ia && ib);
                either += usize::from(ia || ib);
            }
        }
        (both, either)
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut polygon = |cx: f64| -> Vec<[f64; 2]> {
        // star-shaped, possibly concave, vertices on grid rows now and then
        let n = rng.random_range(3..40);
        (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * std::f64::consts::TAU;
                let r = rng.random_range(5.0..30.0);
                let y = (r * t.sin()).round_ties_even();
                [cx + r * t.cos(), if k % 5 == 0 { y } else { r * t.sin() }]
            })
            .collect()
    };
    let mut overlapping = 0;
    for _ in 0..300 {
        let a = polygon(0.0);
        let b = polygon(20.0);
        let (both, either) = reference(&a, &b);
        let meet = outline_overlap(&a, &b);
        overlapping += usize::from(both > 0);
        let want = if either == 0 {
            0.0
        } else {
            both as f64 / either as f64
        };
        // 0 also when the boxes do not meet, where `reference` may count a few
        assert!(meet == want || (meet == 0.0 && both == 0), "{meet} {want}");
    }
    assert!(overlapping > 100, "{overlapping}");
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
fn the_interior_pixel_is_the_rounded_interior_pixel() {
    use rand::{Rng, SeedableRng};
    // what `round_i64` and a border test give, on the rounding boundaries
    // (each half-integer and its neighbours one ulp either side, where
    // `x + 0.5` could carry), the image's edges, and random points
    let (w, h) = (640usize, 480usize);
    let omap = OrientationMap::from_points(w as u32, h as u32, []);
    let reference = |x: f64, y: f64| {
        let (xi, yi) = (round_i64(x), round_i64(y));
        (xi >= 1 && yi >= 1 && xi < w as i64 - 1 && yi < h as i64 - 1)
            .then(|| yi as usize * w + xi as usize)
    };
    let mut coords: Vec<f64> = vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 1e300];
    for k in -4..(2 * w as i64 + 4) {
        let b = k as f64 * 0.5;
        let up = f64::from_bits(b.to_bits().wrapping_add(1));
        let down = if b == 0.0 {
            -f64::MIN_POSITIVE
        } else {
            f64::from_bits(b.to_bits() - 1)
        };
        coords.extend([b, up, down]);
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    coords.extend((0..20_000).map(|_| rng.random_range(-3.0..w as f64 + 3.0)));
    for (k, &x) in coords.iter().enumerate() {
        let y = coords[(k * 7919) % coords.len()];
        for (x, y) in [(x, y), (x, 240.25), (320.75, x)] {
            assert_eq!(omap.interior(x, y), reference(x, y), "({x}, {y})");
        }
    }
}

#[test]
fn pixel_of_is_the_rounded_pixel_of_a_single_precision_point() {
    use rand::{Rng, SeedableRng};
    let (w, h) = (64usize, 48usize);
    // (NaN, which rounding takes to 0, lies nowhere)
    let reference = |x: f32, y: f32| {
        if x.is_nan() || y.is_nan() {
            return None;
        }
        let (xi, yi) = (round_i64(f64::from(x)), round_i64(f64::from(y)));
        (xi >= 0 && yi >= 0 && xi < w as i64 && yi < h as i64).then_some((xi as usize, yi as usize))
    };
    let mut coords: Vec<f32> = vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 1e30];
    for k in -4..(2 * w as i32 + 4) {
        // each half-integer and its single-precision neighbours
        let b = k as f32 * 0.5;
        coords.extend([b, b.next_up(), b.next_down()]);
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(12);
    coords.extend((0..20_000).map(|_| rng.random_range(-3.0..w as f32 + 3.0)));
    for (k, &x) in coords.iter().enumerate() {
        let y = coords[(k * 7919) % coords.len()];
        for (x, y) in [(x, y), (x, 20.25), (30.75, x)] {
            assert_eq!(
                pixel_of(x, y, w as u32, h as u32),
                reference(x, y),
                "({x}, {y})"
            );
        }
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

#[test]
fn rejections_around_a_place_in_other_poses_do_not_shadow_a_hypothesis() {
    // a 100 × 20 part centred on (200, 100); three hypotheses rejected
    // there, turned by 90°
    let outline = [[-50.0, -10.0], [50.0, -10.0], [50.0, 10.0], [-50.0, 10.0]];
    let along = synthetic::similarity(0.0, 1.0, 200.0, 100.0);
    let across = synthetic::similarity(90.0, 1.0, 200.0, 100.0);
    let size = 45.0;
    let rejected_as = |h: &Homography| -> Vec<Rejected> {
        (0..MAX_REJECTED_AROUND)
            .map(|_| Rejected {
                part: 0,
                center: [200.0, 100.0],
                size,
                h: *h,
            })
            .collect()
    };
    let turned = rejected_as(&across);
    // a hypothesis along the part is still verified…
    assert!(!rejected_around(
        &turned,
        0,
        &along,
        [200.0, 100.0],
        size,
        &outline
    ));
    // …one in the rejected pose is skipped, of that part only
    assert!(rejected_around(
        &turned,
        0,
        &across,
        [201.0, 100.0],
        size,
        &outline
    ));
    assert!(!rejected_around(
        &turned,
        1,
        &across,
        [201.0, 100.0],
        size,
        &outline
    ));
    // and so is one along the part after as many rejected along it
    let same = rejected_as(&along);
    assert!(rejected_around(
        &same,
        0,
        &along,
        [200.0, 100.0],
        size,
        &outline
    ));
    // a symmetric part turned onto itself lies where it lay
    let flipped = synthetic::similarity(180.0, 1.0, 200.0, 100.0);
    assert!(rejected_around(
        &same,
        0,
        &flipped,
        [200.0, 100.0],
        size,
        &outline
    ));
    // fewer rejections, or farther away, do not count
    assert!(!rejected_around(
        &same[1..],
        0,
        &along,
        [200.0, 100.0],
        size,
        &outline
    ));
    assert!(!rejected_around(
        &same,
        0,
        &along,
        [220.0, 100.0],
        size,
        &outline
    ));
}

/// A 7-hole slat drawn exactly in a 640 × 480 view, turned by 10° about
/// (320, 240): its recognizer, the view's edges and features, the drawing's
/// pose (slat to image) and the model's frame to the slat's.
fn a_slat7_drawn_exactly() -> (Recognizer, Edges, Features, Matrix3<f64>, Matrix3<f64>) {
    let (rec, reference) = synthetic::slat7_recognizer();
    let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let h7 = synthetic::similarity(10.0, 1.0, 320.0, 240.0);
    let (edges, features) = synthetic::view_of(&synthetic::map_prims(&slat7, &h7), 640, 480);
    let from_reference = reference.matrix().try_inverse().unwrap();
    (rec, edges, features, *h7.matrix(), from_reference)
}

#[test]
fn polishing_moves_a_pose_a_little_off_onto_the_edges() {
    // a slat7 drawn exactly, and its pose turned by 1°, scaled by 1 % and
    // shifted 2.5 px along the slat: the far end's contour falls off its
    // edges; polishing on the edges brings the pose back onto the slat
    let (rec, edges, features, h7, from_reference) = a_slat7_drawn_exactly();
    let params = RecognitionParams::default();
    let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
    let truth = Homography::new(h7 * from_reference).unwrap();
    let nudge = synthetic::similarity(1.0, 1.01, 2.5, 0.0);
    let off = Homography::new(h7 * nudge.matrix() * from_reference).unwrap();
    let outline = &rec.model.parts[0].outline;
    let score = |h: &Homography| {
        rec.score(h, 0, &ev, ScoreOn::Every, &params, &mut Scratch::default())
            .0
    };
    let polished = polish(&off, &rec.parts[0], &ev.omap).expect("enough matches");
    assert!(pose_distance(&off, &truth, outline) > 4.0);
    assert!(
        pose_distance(&polished, &truth, outline) < 0.75,
        "{}",
        pose_distance(&polished, &truth, outline)
    );
    assert!(
        score(&polished) > score(&off) + 0.2,
        "{} {}",
        score(&off),
        score(&polished)
    );
}

#[test]
fn screening_settles_only_poses_far_from_acceptance() {
    // a slat7 drawn exactly, scored in its pose, shifted a little (part of
    // its contour still on edges) and moved off the slat: the score counts
    // every sample once whatever the order they are looked at in, and a
    // screened score differs only for a pose its first samples show far
    // from acceptance
    let (rec, edges, features, h7, from_reference) = a_slat7_drawn_exactly();
    let params = RecognitionParams::default();
    let ev = ImageEvidence::new(None, &edges, &features, &params.grouping);
    let posed = |dx: f64, dy: f64| {
        let shift = synthetic::similarity(0.0, 1.0, dx, dy);
        Homography::new(shift.matrix() * h7 * from_reference).unwrap()
    };
    let score = |h: &Homography, on: ScoreOn<'_>| {
        rec.score(h, 0, &ev, on, &params, &mut Scratch::default()).0
    };
    let supported_fraction = |h: &Homography| {
        let hit = sample_support(h, &rec.parts[0], &ev.omap);
        hit.iter().filter(|&&x| x).count() as f64 / hit.len() as f64
    };
    let on_it = posed(0.0, 0.0);
    assert!(score(&on_it, ScoreOn::Every) > 0.95);
    assert_eq!(score(&on_it, ScoreOn::Every), supported_fraction(&on_it));
    assert_eq!(
        score(&on_it, ScoreOn::Screened),
        score(&on_it, ScoreOn::Every)
    );
    // half a hole's pitch across the slat: only the sides' ends still fit
    let across = posed(0.0, 4.0);
    let every = score(&across, ScoreOn::Every);
    assert!(every < params.accept_score, "{every}");
    assert!(score(&across, ScoreOn::Screened) < params.accept_score);
    // far off: nothing supports it, and the screen says so
    let off = posed(200.0, 150.0);
    assert_eq!(supported_fraction(&off), 0.0);
    assert_eq!(score(&off, ScoreOn::Screened), 0.0);
}

/// A 7-hole slat seen alone, turned and a little enlarged.
fn a_slat7_view() -> (Edges, Features) {
    let slat7 = slat_prims(7, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let h = synthetic::similarity(-20.0, 1.1, 330.0, 250.0);
    synthetic::view_of(&synthetic::map_prims(&slat7, &h), 640, 480)
}

#[test]
fn two_parts_the_image_cannot_tell_apart_are_declined_as_ambiguous() {
    // "twin" is the slat7 learned again under another name: a view of the
    // one supports the other exactly as well
    let (m7, _) = synthetic::slat7_model("slat7");
    let (twin, _) = synthetic::slat7_model("twin");
    let mut mb = ModelBase::new();
    mb.upsert(m7);
    mb.upsert(twin);
    let rec = Recognizer::new(mb);
    let (edges, features) = a_slat7_view();
    let r = rec.recognize_features(None, &edges, &features, &RecognitionParams::default());
    assert!(r.detections.is_empty(), "{:?}", r.detections);
    assert_eq!(r.ambiguous.len(), 1, "{:?}", r.ambiguous);
    let a = &r.ambiguous[0];
    let mut parts = [a.detection.part.as_str(), a.rival.part.as_str()];
    parts.sort_unstable();
    assert_eq!(parts, ["slat7", "twin"]);
    assert!(dist(a.detection.center, a.rival.center) < 1.0);
    // the trace says so too
    let traced = RecognitionParams {
        trace: true,
        ..RecognitionParams::default()
    };
    let r = rec.recognize_features(None, &edges, &features, &traced);
    let t = r.trace.expect("traced");
    assert!(
        t.candidates.iter().all(|c| !c.accepted),
        "{:?}",
        t.candidates
    );
    assert!(
        t.candidates
            .iter()
            .any(|c| c.rejected_by.as_deref() == Some("ambiguous")),
        "{:?}",
        t.candidates
    );
    // with no margin the better (here: the first) of the two is reported
    let always = RecognitionParams {
        ambiguity_margin: 0.0,
        ..RecognitionParams::default()
    };
    let r = rec.recognize_features(None, &edges, &features, &always);
    assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
    assert!(r.ambiguous.is_empty());
}

#[test]
fn one_part_in_two_poses_a_hole_apart_is_declined_as_ambiguous() {
    // four holes of a 5-hole slat between its sides, both ends hidden (no
    // end contour, the sides stop): the slat with its hidden hole on the
    // left or on the right explains the view equally — two poses a hole
    // apart, overlapping by two thirds, are rivals, not one instance twice
    let (rec, _) = synthetic::slat_recognizer("slat5", 5);
    let (pitch, w) = (50.0, 40.0);
    let strip = Primitives {
        lines: vec![
            Segment::new([-2.0 * pitch, -w / 2.0], [2.0 * pitch, -w / 2.0]).unwrap(),
            Segment::new([2.0 * pitch, w / 2.0], [-2.0 * pitch, w / 2.0]).unwrap(),
        ],
        conics: (0..4)
            .map(|i| {
                let x = (i as f64 - 1.5) * pitch;
                Conic::new(Ellipse::new([x, 0.0], 7.5, 7.5, 0.0).unwrap())
            })
            .collect(),
    };
    let h = synthetic::similarity(15.0, 1.0, 320.0, 240.0);
    let (edges, features) = synthetic::view_of(&synthetic::map_prims(&strip, &h), 640, 480);
    let r = rec.recognize_features(None, &edges, &features, &RecognitionParams::default());
    assert!(r.detections.is_empty(), "{:?}", r.detections);
    assert_eq!(r.ambiguous.len(), 1, "{:?}", r.ambiguous);
    let a = &r.ambiguous[0];
    let apart = dist(a.detection.center, a.rival.center);
    assert!((apart - pitch).abs() < 5.0, "{apart}");
    // with no margin one of the two is reported
    let always = RecognitionParams {
        ambiguity_margin: 0.0,
        ..RecognitionParams::default()
    };
    let r = rec.recognize_features(None, &edges, &features, &always);
    assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
}

#[test]
fn anisotropy_is_one_for_a_similarity_and_the_stretch_otherwise() {
    let p = [10.0, -5.0];
    let sim = synthetic::similarity(35.0, 1.7, 300.0, 200.0);
    assert!((anisotropy_at(&sim, p).unwrap() - 1.0).abs() < 1e-9);
    let stretch =
        Homography::new(Matrix3::new(2.0, 0.0, 5.0, 0.0, 1.0, 3.0, 0.0, 0.0, 1.0)).unwrap();
    assert!((anisotropy_at(&stretch, p).unwrap() - 2.0).abs() < 1e-9);
    let mirror =
        Homography::new(Matrix3::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)).unwrap();
    assert!(anisotropy_at(&mirror, p).is_none());
}

#[test]
fn a_pose_foreshortened_unlike_the_parts_seen_whole_is_rejected() {
    // three 3-hole slats seen whole from straight above, and a fourth one
    // drawn stretched 1.6 times across its axis with one long side missing:
    // no view of the one table squeezes one part that much more
    let (rec, _) = synthetic::slat_recognizer("slat3", 3);
    let slat = slat_prims(3, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let mut view = Primitives {
        lines: Vec::new(),
        conics: Vec::new(),
    };
    for (angle, x, y) in [
        (10.0, 150.0, 100.0),
        (-40.0, 450.0, 120.0),
        (80.0, 150.0, 350.0),
    ] {
        let p = synthetic::map_prims(&slat, &synthetic::similarity(angle, 1.0, x, y));
        view.lines.extend(p.lines);
        view.conics.extend(p.conics);
    }
    let stretched = Homography::new(
        synthetic::similarity(20.0, 1.0, 440.0, 350.0).matrix()
            * Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.6, 0.0, 0.0, 0.0, 1.0),
    )
    .unwrap();
    let mut part = synthetic::map_prims(&slat, &stretched);
    part.lines.remove(2);
    view.lines.extend(part.lines);
    view.conics.extend(part.conics);
    let (edges, features) = synthetic::view_of(&view, 640, 480);
    let traced = RecognitionParams {
        trace: true,
        ..RecognitionParams::default()
    };
    let r = rec.recognize_features(None, &edges, &features, &traced);
    let near = |c: [f64; 2]| dist(c, [440.0, 350.0]) < 10.0;
    assert_eq!(r.detections.len(), 3, "{:?}", r.detections);
    assert!(r.detections.iter().all(|d| !near(d.center)));
    let t = r.trace.expect("traced");
    let squeezed: Vec<_> = t.candidates.iter().filter(|c| near(c.center)).collect();
    assert!(!squeezed.is_empty(), "{:?}", t.candidates);
    assert!(
        squeezed
            .iter()
            .any(|c| c.rejected_by.as_deref() == Some("foreshortening")),
        "{squeezed:?}"
    );
}

#[test]
fn a_part_the_image_singles_out_is_not_declined() {
    // a 5-hole slat inside the 7-hole one is contradicted by the slat7's
    // sides running on past its ends: no rival
    let (m7, _) = synthetic::slat7_model("slat7");
    let (m5, _) = synthetic::slat_model("slat5", 5);
    let mut mb = ModelBase::new();
    mb.upsert(m7);
    mb.upsert(m5);
    let rec = Recognizer::new(mb);
    let (edges, features) = a_slat7_view();
    let r = rec.recognize_features(None, &edges, &features, &RecognitionParams::default());
    assert!(r.ambiguous.is_empty(), "{:?}", r.ambiguous);
    assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
    assert_eq!(r.detections[0].part, "slat7");
}

#[test]
fn line_runs_and_end_extensions_each_lie_on_one_line() {
    // scoring takes one normal per run: each run must be one line's samples,
    // the runs together the line samples, and likewise the ends' extensions
    let (part, _) = synthetic::slat_model("slat5", 5);
    let prep = prepare(&part);
    let collinear = |run: &[Sample]| {
        run.iter().all(|s| {
            let d = [s.p[0] - run[0].p[0], s.p[1] - run[0].p[1]];
            s.t == run[0].t && (d[0] * s.t[1] - d[1] * s.t[0]).abs() < 1e-9
        })
    };
    assert!(prep.line_runs.len() >= 4, "{:?}", prep.line_runs);
    let mut next = 0;
    for &(a, b) in &prep.line_runs {
        assert!(a == next && b > a);
        assert!(collinear(&prep.samples[a..b]));
        next = b;
    }
    assert_eq!(next, prep.line_samples);
    let mut next = 0;
    for e in &prep.ends {
        assert_eq!(e.ext.0, next);
        assert!(collinear(&prep.extensions[e.ext.0..e.ext.1]));
        next = e.ext.1;
    }
    assert_eq!(next, prep.extensions.len());
    assert!(!prep.ends.is_empty());
}

#[test]
fn outlines_within_answers_as_the_outline_distance_does() {
    let part = super::super::model_base::tests::toy_part("toy");
    let outline = &part.outline;
    // a small deterministic generator: poses near one another and far apart,
    // some with perspective, and the part turned onto itself
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut checked = (0, 0);
    for _ in 0..300 {
        let a = synthetic::similarity(360.0 * next(), 0.5 + 2.0 * next(), 300.0, 200.0);
        let spread = [0.5, 3.0, 20.0, 100.0][(4.0 * next()) as usize % 4];
        let m = a.matrix()
            * Matrix3::new(
                1.0 + 0.01 * spread * (next() - 0.5),
                0.01 * spread * (next() - 0.5),
                spread * (next() - 0.5),
                0.01 * spread * (next() - 0.5),
                1.0 + 0.01 * spread * (next() - 0.5),
                spread * (next() - 0.5),
                1e-4 * spread * (next() - 0.5),
                1e-4 * spread * (next() - 0.5),
                1.0,
            );
        let b = if next() < 0.1 {
            // turned by 180° about the model origin
            Homography::new(
                a.matrix() * Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),
            )
            .unwrap()
        } else {
            Homography::new(m).unwrap()
        };
        let d = outline_distance(&a, &b, outline);
        // (limits off the distance by more than rounding: see the docs)
        for limit in [
            0.0,
            0.5 * d,
            d * (1.0 - 1e-9),
            d * (1.0 + 1e-9),
            2.0 * d + 1.0,
            f64::INFINITY,
        ] {
            assert_eq!(
                outlines_within(&a, &b, outline, limit),
                d < limit,
                "distance {d}, limit {limit}"
            );
            checked.0 += usize::from(d < limit);
            checked.1 += 1;
        }
    }
    // both answers were put to the test
    assert!(
        checked.0 > 300 && checked.0 < checked.1 - 300,
        "{checked:?}"
    );
    // no outline: nothing lies apart
    let id = Homography::new(Matrix3::identity()).unwrap();
    assert!(outlines_within(&id, &id, &[], 1.0) && !outlines_within(&id, &id, &[], 0.0));
}
