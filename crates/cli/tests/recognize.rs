//! Integration tests of `learn`, `rules` and `recognize`: the real binary on
//! small simulated scenes, and its handling of bad input.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use fuzzyvision_sim::{render_scene, Camera, Instance, Scene, TablePose};
use predicates::prelude::*;
use tempfile::TempDir;

fn bin() -> Command {
    Command::cargo_bin("fuzzyvision").expect("binary")
}

/// Renders `count` single-part views into `dir` with the `views` command.
fn views(dir: &Path, part: &str, count: u32, max_tilt_deg: f64) -> Vec<PathBuf> {
    let out = dir.join(format!("views_{part}"));
    bin()
        .args([
            "views",
            "--part",
            part,
            "--count",
            &count.to_string(),
            "--seed",
            "3",
        ])
        .args(["--max-tilt-deg", &max_tilt_deg.to_string(), "--out"])
        .arg(&out)
        .assert()
        .success();
    (0..count)
        .map(|i| out.join(format!("view_{i:03}.png")))
        .collect()
}

fn learn(model: &Path, name: &str, views: &[PathBuf]) {
    bin()
        .arg("learn")
        .arg("--model")
        .arg(model)
        .args(["--name", name])
        .args(views)
        .assert()
        .success();
}

fn recognize(model: &Path, image: &Path) -> serde_json::Value {
    recognize_with(model, image, &[])
}

fn recognize_with(model: &Path, image: &Path, flags: &[&str]) -> serde_json::Value {
    let out = bin()
        .arg("recognize")
        .arg("--model")
        .arg(model)
        .args(flags)
        .arg(image)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let text = String::from_utf8(out).expect("utf-8");
    let line = text.lines().next().expect("one line per image");
    serde_json::from_str(line).expect("JSON")
}

fn found(result: &serde_json::Value, part: &str, centre: [f64; 2], tol_px: f64) -> bool {
    result["detections"]
        .as_array()
        .expect("detections")
        .iter()
        .any(|d| {
            let c = &d["center"];
            let (x, y) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
            d["part"] == part && ((x - centre[0]).powi(2) + (y - centre[1]).powi(2)).sqrt() < tol_px
        })
}

/// Learns the nut and the cube from top views into `dir/m.json`.
fn two_part_model(dir: &Path) -> PathBuf {
    let model = dir.join("m.json");
    learn(&model, "nut", &views(dir, "nut", 6, 20.0));
    learn(&model, "cube", &views(dir, "cube", 6, 20.0));
    model
}

#[test]
fn a_rim_with_its_hub_covered_is_found_by_its_colour() {
    // a screw head lies on the rim's hub: the hub is hidden, the rim's
    // outer contour a lone conic, without an invariant to index — its
    // colour finds it, and without colour nothing does
    let dir = TempDir::new().unwrap();
    let model = dir.path().join("m.json");
    learn(&model, "rim", &views(dir.path(), "rim", 8, 20.0));
    let mut scene = Scene::empty(7);
    scene
        .instances
        .push(Instance::new("rim", TablePose::new(0.0, 0.0, 0.0)).unwrap());
    scene
        .instances
        .push(Instance::new("screw_head", TablePose::new(1.5, -1.0, 10.0)).unwrap());
    scene.stack();
    let r = render_scene(&scene).unwrap();
    let rim = &r.truth.instances[0];
    assert!(
        rim.visible_fraction > 0.5 && rim.visible_fraction < 0.9,
        "the rim must be partly covered: {}",
        rim.visible_fraction
    );
    let img = dir.path().join("hub_covered.png");
    r.image.save(&img).unwrap();
    let res = recognize(&model, &img);
    assert!(found(&res, "rim", rim.centre_px, 10.0), "{res}");
    assert_eq!(res["detections"].as_array().unwrap().len(), 1, "{res}");
    let res = recognize_with(&model, &img, &["--no-colour"]);
    assert!(!found(&res, "rim", rim.centre_px, 10.0), "{res}");
}

#[test]
fn a_part_learned_twice_under_two_names_is_reported_as_ambiguous() {
    // the same views learned as "nut" and as "twin": the image cannot tell
    // the two apart, so neither is a detection; both stand in "ambiguous"
    let dir = TempDir::new().unwrap();
    let model = dir.path().join("m.json");
    let nut_views = views(dir.path(), "nut", 6, 20.0);
    learn(&model, "nut", &nut_views);
    learn(&model, "twin", &nut_views);
    let mut scene = Scene::empty(8);
    scene
        .instances
        .push(Instance::new("nut", TablePose::new(5.0, -5.0, 15.0)).unwrap());
    let r = render_scene(&scene).unwrap();
    let img = dir.path().join("nut.png");
    r.image.save(&img).unwrap();
    let res = recognize(&model, &img);
    assert_eq!(res["detections"].as_array().unwrap().len(), 0, "{res}");
    let ambiguous = res["ambiguous"].as_array().expect("ambiguous");
    assert_eq!(ambiguous.len(), 1, "{res}");
    let mut parts = [
        ambiguous[0]["detection"]["part"].as_str().unwrap(),
        ambiguous[0]["rival"]["part"].as_str().unwrap(),
    ];
    parts.sort_unstable();
    assert_eq!(parts, ["nut", "twin"], "{res}");
    // with no margin the better of the two is reported
    let res = recognize_with(&model, &img, &["--ambiguity-margin", "0"]);
    assert_eq!(res["detections"].as_array().unwrap().len(), 1, "{res}");
    assert_eq!(res["ambiguous"].as_array().unwrap().len(), 0, "{res}");
    // a margin outside [0, 1) is refused
    bin()
        .arg("recognize")
        .arg("--model")
        .arg(&model)
        .args(["--ambiguity-margin", "1.5"])
        .arg(&img)
        .assert()
        .failure()
        .stderr(predicates::str::contains("[0, 1)"));
}

#[test]
fn learns_two_parts_and_recognises_them_under_occlusion_and_at_45_degrees() {
    let dir = TempDir::new().unwrap();
    let model = two_part_model(dir.path());

    // the model base round-trips through the file and prints in the paper's form
    let rules = bin()
        .arg("rules")
        .arg("--model")
        .arg(&model)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let rules = String::from_utf8(rules).unwrap();
    assert!(
        rules
            .lines()
            .any(|l| l.starts_with("IF (inv1 ≈ ") && l.ends_with("THEN (part is nut)")),
        "{rules}"
    );
    assert!(
        rules.lines().any(|l| l.ends_with("THEN (part is cube)")),
        "{rules}"
    );
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(json["format"], "fuzzyvision-model-base");
    assert_eq!(json["version"], 1);
    assert_eq!(json["parts"].as_array().unwrap().len(), 2);

    // scene: the cube lies partly on the nut (occlusion), top camera
    let mut scene = Scene::empty(5);
    scene
        .instances
        .push(Instance::new("nut", TablePose::new(-15.0, 0.0, 20.0)).unwrap());
    scene
        .instances
        .push(Instance::new("cube", TablePose::new(12.0, 6.0, -10.0)).unwrap());
    scene.stack();
    let r = render_scene(&scene).unwrap();
    let vis: Vec<f64> = r
        .truth
        .instances
        .iter()
        .map(|i| i.visible_fraction)
        .collect();
    assert!(
        vis[0] < 0.95 && vis[0] > 0.5,
        "the nut must be partly covered: {vis:?}"
    );
    let img = dir.path().join("occluded.png");
    r.image.save(&img).unwrap();
    let res = recognize(&model, &img);
    assert!(
        found(&res, "nut", r.truth.instances[0].centre_px, 15.0),
        "{res}"
    );
    assert!(
        found(&res, "cube", r.truth.instances[1].centre_px, 15.0),
        "{res}"
    );
    assert_eq!(res["detections"].as_array().unwrap().len(), 2, "{res}");
    for key in ["edges", "features", "indexing", "verification"] {
        assert!(res["timings_ms"][key].as_f64().unwrap() >= 0.0);
    }
    assert!(res["hypotheses"].as_u64().unwrap() > 0);
    let d = &res["detections"][0];
    assert_eq!(d["homography"].as_array().unwrap().len(), 9);
    assert!(d["outline"].as_array().unwrap().len() >= 3);

    // the same parts, learned from (nearly) top views, seen at 45°
    let mut tilted = Scene::empty(6);
    tilted.camera = Camera::scene(768, 576, 45.0, 0.0, [0.0, 0.0]).unwrap();
    tilted
        .instances
        .push(Instance::new("nut", TablePose::new(-40.0, 10.0, 5.0)).unwrap());
    tilted
        .instances
        .push(Instance::new("cube", TablePose::new(45.0, -10.0, 30.0)).unwrap());
    let r = render_scene(&tilted).unwrap();
    let img = dir.path().join("tilted.png");
    r.image.save(&img).unwrap();
    let res = recognize(&model, &img);
    assert!(
        found(&res, "nut", r.truth.instances[0].centre_px, 15.0),
        "{res}"
    );
    assert!(
        found(&res, "cube", r.truth.instances[1].centre_px, 15.0),
        "{res}"
    );

    // a blank image gives zero detections
    let blank = dir.path().join("blank.png");
    image::RgbImage::from_pixel(320, 240, image::Rgb([90, 90, 90]))
        .save(&blank)
        .unwrap();
    let res = recognize(&model, &blank);
    assert_eq!(res["detections"].as_array().unwrap().len(), 0, "{res}");
}

#[test]
fn bad_input_is_refused_and_leaves_the_model_base_untouched() {
    let dir = TempDir::new().unwrap();
    let d = dir.path();
    let model = d.join("m.json");
    let nut_views = views(d, "nut", 3, 10.0);
    learn(&model, "nut", &nut_views);
    let before = std::fs::read(&model).unwrap();
    let untouched = || assert_eq!(std::fs::read(&model).unwrap(), before, "model base changed");

    // learn: an unreadable image, a corrupt image, no views, views without any configuration
    let text = d.join("not_an_image.png");
    std::fs::write(&text, b"hello").unwrap();
    let missing = d.join("missing.png");
    let blank = d.join("blank.png");
    image::RgbImage::from_pixel(200, 150, image::Rgb([120, 120, 120]))
        .save(&blank)
        .unwrap();
    for (views, needle) in [
        (vec![missing.clone()], "cannot read image"),
        (
            vec![nut_views[0].clone(), text.clone()],
            "cannot read image",
        ),
        (vec![], "no views"),
        (vec![blank.clone(), blank.clone()], "no configuration"),
    ] {
        bin()
            .arg("learn")
            .arg("--model")
            .arg(&model)
            .args(["--name", "other"])
            .args(&views)
            .assert()
            .failure()
            .stderr(predicate::str::contains(needle));
        untouched();
    }

    // learn-catalogue: a size error outside [0, 0.5) is refused before learning
    for bad in ["-0.1", "0.5", "NaN"] {
        bin()
            .arg("learn-catalogue")
            .arg("--model")
            .arg(&model)
            .args(["--parts", "nut", "--views", "2"])
            .arg(format!("--size-error={bad}"))
            .assert()
            .failure()
            .stderr(predicate::str::contains("--size-error must be in [0, 0.5)"));
        untouched();
    }

    // recognize: unreadable image
    bin()
        .arg("recognize")
        .arg("--model")
        .arg(&model)
        .arg(&text)
        .assert()
        .failure()
        .stderr(predicate::str::contains("cannot read image"));

    // model bases: missing, empty, corrupt, other version — for recognize, rules and learn
    let empty = d.join("empty.json");
    std::fs::write(&empty, b"").unwrap();
    let corrupt = d.join("corrupt.json");
    std::fs::write(&corrupt, &before[..before.len() / 2]).unwrap();
    let other = d.join("other.json");
    std::fs::write(
        &other,
        String::from_utf8(before.clone())
            .unwrap()
            .replacen("\"version\": 1", "\"version\": 7", 1),
    )
    .unwrap();
    for (mb, needle) in [
        (d.join("nope.json"), "nope.json"),
        (empty.clone(), "empty"),
        (corrupt.clone(), "not a valid fuzzyvision model base"),
        (other.clone(), "version 7"),
    ] {
        bin()
            .arg("recognize")
            .arg("--model")
            .arg(&mb)
            .arg(&blank)
            .assert()
            .failure()
            .stderr(predicate::str::contains(needle));
        bin()
            .arg("rules")
            .arg("--model")
            .arg(&mb)
            .assert()
            .failure()
            .stderr(predicate::str::contains(needle));
        if mb.exists() {
            let bytes = std::fs::read(&mb).unwrap();
            bin()
                .arg("learn")
                .arg("--model")
                .arg(&mb)
                .args(["--name", "nut"])
                .args(&nut_views)
                .assert()
                .failure()
                .stderr(predicate::str::contains(needle));
            assert_eq!(
                std::fs::read(&mb).unwrap(),
                bytes,
                "{} changed",
                mb.display()
            );
        }
    }
    untouched();
}
