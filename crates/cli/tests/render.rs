//! Integration tests of `render`, `render-hand` and `views`, running the
//! real binary in a temporary directory.

use assert_cmd::Command;
use predicates::prelude::*;
use tempfile::TempDir;

fn fv(dir: &TempDir) -> Command {
    let mut c = Command::cargo_bin("fuzzyvision").unwrap();
    c.current_dir(dir.path());
    c
}

/// Runs with `args`, expects failure with a single stderr line containing `needle`.
fn fails_with(args: &[&str], needle: &str) {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("file.txt"), "x").unwrap();
    let out = fv(&dir).args(args).assert().failure();
    let err = String::from_utf8(out.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains(needle),
        "{args:?}: stderr {err:?} lacks {needle:?}"
    );
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err:?}"
    );
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

#[test]
fn render_writes_png_and_truth() {
    let dir = TempDir::new().unwrap();
    fv(&dir)
        .args([
            "render",
            "--preset",
            "scene1",
            "--seed",
            "7",
            "--out",
            "scene.png",
            "--truth",
            "scene.json",
        ])
        .assert()
        .success()
        .stdout(predicate::str::contains("scene.png"));
    let img = image::open(dir.path().join("scene.png")).unwrap();
    assert_eq!((img.width(), img.height()), (768, 576));
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("scene.json")).unwrap()).unwrap();
    let inst = truth["instances"].as_array().unwrap();
    assert_eq!(inst.len(), 13);
    assert_eq!(truth["image_from_table"].as_array().unwrap().len(), 9);
    let slat = inst.iter().find(|i| i["part"] == "slat3").unwrap();
    assert_eq!(slat["image_from_model"].as_array().unwrap().len(), 9);
    assert_eq!(slat["circles"].as_array().unwrap().len(), 3);
    assert!(slat["lines"][0]["visible_length_px"].as_f64().is_some());
    // same seed → same bytes
    fv(&dir)
        .args([
            "render",
            "--preset",
            "scene1",
            "--seed",
            "7",
            "--out",
            "again.png",
        ])
        .assert()
        .success();
    assert_eq!(
        std::fs::read(dir.path().join("scene.png")).unwrap(),
        std::fs::read(dir.path().join("again.png")).unwrap()
    );
}

#[test]
fn render_options_and_random_kinds() {
    let dir = TempDir::new().unwrap();
    fv(&dir)
        .args([
            "render",
            "--preset",
            "random2",
            "--seed",
            "3",
            "--width",
            "320",
            "--height",
            "240",
            "--light",
            "poor",
            "--tilt-deg",
            "60",
            "--background",
            "cloth",
            "--out",
            "r.png",
        ])
        .assert()
        .success();
    let img = image::open(dir.path().join("r.png")).unwrap();
    assert_eq!((img.width(), img.height()), (320, 240));
}

#[test]
fn render_errors_are_one_line() {
    fails_with(&["render", "--preset", "scene9"], "scene9");
    fails_with(&["render", "--tilt-deg", "80"], "tilt");
    fails_with(&["render", "--tilt-deg", "-5"], "tilt");
    fails_with(&["render", "--width", "100000"], "--width");
    fails_with(&["render", "--height", "-3"], "--height");
    fails_with(&["render", "--light", "dim"], "dim");
    fails_with(&["render", "--background", "marble"], "marble");
    fails_with(&["render", "--out", "missing/dir/x.png"], "missing/dir");
    fails_with(&["render", "--out", "file.txt/x.png"], "file.txt");
    fails_with(
        &["render", "--out", "ok.png", "--truth", "nowhere/t.json"],
        "nowhere",
    );
    fails_with(&["render", "--out", "."], "directory");
}

#[test]
fn render_hand_writes_the_hand_image() {
    let dir = TempDir::new().unwrap();
    fv(&dir)
        .args([
            "render-hand",
            "--part",
            "cube",
            "--x-mm",
            "3",
            "--y-mm",
            "-2",
            "--angle-deg",
            "10",
            "--light",
            "poor",
            "--out",
            "hand.png",
        ])
        .assert()
        .success()
        .stdout(predicate::str::contains("x 3.000 mm"));
    let img = image::open(dir.path().join("hand.png")).unwrap();
    assert_eq!((img.width(), img.height()), (192, 156));
    fv(&dir)
        .args([
            "render-hand",
            "--part",
            "cube",
            "--colour",
            "blue",
            "--cover",
            "0.2",
            "--noise-mm",
            "0.5",
            "--noise-deg",
            "1",
            "--seed",
            "4",
            "--out",
            "hand2.png",
        ])
        .assert()
        .success()
        .stdout(predicate::str::contains("covered 20%"));
}

#[test]
fn render_hand_errors_are_one_line() {
    fails_with(&["render-hand", "--part", "bolt"], "bolt");
    fails_with(&["render-hand", "--cover", "1.0"], "cover");
    fails_with(&["render-hand", "--cover", "-0.1"], "cover");
    fails_with(&["render-hand", "--cover", "0.95"], "cover");
    fails_with(&["render-hand", "--x-mm", "nan"], "x_mm");
    fails_with(&["render-hand", "--y-mm", "1e9"], "y_mm");
    fails_with(&["render-hand", "--angle-deg", "inf"], "angle");
    fails_with(&["render-hand", "--noise-mm", "-1"], "noise");
    fails_with(&["render-hand", "--noise-deg", "200"], "noise");
    fails_with(&["render-hand", "--colour", "purple"], "purple");
    fails_with(&["render-hand", "--light", "dark"], "dark");
    fails_with(&["render-hand", "--out", "missing/h.png"], "missing");
}

#[test]
fn views_write_images_and_truths() {
    let dir = TempDir::new().unwrap();
    fv(&dir)
        .args(["views", "--part", "nut", "--count", "3", "--out", "views"])
        .assert()
        .success();
    for i in 0..3 {
        let p = dir.path().join(format!("views/view_{i:03}.png"));
        assert!(p.exists(), "{}", p.display());
        let t: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.path().join(format!("views/view_{i:03}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(t["instances"][0]["part"], "nut");
    }
    assert!(!dir.path().join("views/view_003.png").exists());
}

#[test]
fn views_errors_are_one_line() {
    fails_with(
        &["views", "--part", "nut", "--count", "-3", "--out", "v"],
        "count",
    );
    fails_with(
        &["views", "--part", "nut", "--count", "0", "--out", "v"],
        "count",
    );
    fails_with(&["views", "--part", "bolt", "--out", "v"], "bolt");
    fails_with(
        &[
            "views",
            "--part",
            "nut",
            "--max-tilt-deg",
            "90",
            "--out",
            "v",
        ],
        "tilt",
    );
    fails_with(
        &[
            "views",
            "--part",
            "nut",
            "--count",
            "1",
            "--out",
            "file.txt/v",
        ],
        "file.txt",
    );
}
