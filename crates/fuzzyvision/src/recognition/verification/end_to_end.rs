use super::super::acquisition::{learn_part_from_features, LearnParams, ViewFeatures};
use super::super::configurations::tests::slat_prims;
use super::evidence::*;
use super::synthetic::*;
use super::*;
use crate::recognition::configurations::Primitives;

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
    let (score, _) = rec.score(&h, 0, &ev, ScoreOn::Every, &params, &mut Scratch::default());
    assert!(score < params.accept_score, "{score} ({})", m.name);
    // a real slat3 in the same place is still found
    let (e3, f3) = view_of(&map_prims(&slat3, &h7), 640, 480);
    let r3 = rec.recognize_features(None, &e3, &f3, &params);
    assert_eq!(r3.detections.len(), 1, "{:?}", r3.detections);
    assert!(dist(r3.detections[0].center, [320.0, 240.0]) < 3.0);
}
