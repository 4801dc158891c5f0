//! Integration tests of `fuzzyvision grasp plan|train|predict|simulate|rules`.

use std::path::Path;

use assert_cmd::Command;
use fuzzyvision_sim::{render_hand_view, HandShot, Light, TablePose};
use serde_json::Value;

fn bin() -> Command {
    Command::cargo_bin("fuzzyvision").unwrap()
}

/// Renders cube hand images at `poses` into `dir` and writes `dir/train.json`.
fn write_training_set(dir: &Path, poses: &[(f64, f64, f64)]) {
    let (scene, _) = HandShot::new("cube").unwrap().world().unwrap();
    let mut entries = Vec::new();
    for (i, &(x, y, a)) in poses.iter().enumerate() {
        let img =
            render_hand_view(&scene, TablePose::new(x, y, a), Light::Optimal, i as u64).unwrap();
        let name = format!("img{i:03}.png");
        img.save(dir.join(&name)).unwrap();
        entries.push(serde_json::json!({"image": name, "x_mm": x, "y_mm": y, "angle_deg": a}));
    }
    std::fs::write(
        dir.join("train.json"),
        serde_json::to_string(&entries).unwrap(),
    )
    .unwrap();
}

fn small_plan() -> Vec<(f64, f64, f64)> {
    let mut poses = Vec::new();
    for x in [-6.0, -3.0, 0.0, 3.0, 6.0] {
        for y in [-6.0, -3.0, 0.0, 3.0, 6.0] {
            poses.push((x, y, 0.0));
        }
    }
    for a in [
        -40.0, -30.0, -20.0, -12.0, -6.0, -3.0, 3.0, 6.0, 12.0, 20.0, 30.0, 40.0, 45.0,
    ] {
        poses.push((0.0, 0.0, a));
    }
    poses
}

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn plan_prints_the_paper_cube_angles_as_json() {
    let out = bin()
        .args(["grasp", "plan", "--symmetry", "90"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let poses: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(poses.len(), 48 * 5 + 81 - 1);
    let first: Vec<f64> = poses
        .iter()
        .step_by(5)
        .take(12)
        .map(|p| p["angle_deg"].as_f64().unwrap())
        .collect();
    assert_eq!(
        first,
        [45.0, 23.0, 67.0, 11.0, 79.0, 6.0, 84.0, 3.0, 87.0, 1.0, 89.0, 0.0]
    );
    assert!(poses
        .iter()
        .all(|p| p["x_mm"].is_f64() && p["y_mm"].is_f64()));
    let bad = bin()
        .args(["grasp", "plan", "--symmetry", "70"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(stderr_of(&bad).contains("symmetry"));
}

#[test]
fn train_predict_and_rules_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    write_training_set(dir.path(), &small_plan());
    let ctrl = dir.path().join("c.json");
    let out = bin()
        .args(["grasp", "train", "--symmetry", "90", "--manifest"])
        .arg(dir.path().join("train.json"))
        .arg("--out")
        .arg(&ctrl)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    assert!(ctrl.exists());
    // A fresh image at a known offset.
    let (scene, _) = HandShot::new("cube").unwrap().world().unwrap();
    let img = render_hand_view(&scene, TablePose::new(2.0, -1.5, 0.0), Light::Optimal, 77).unwrap();
    let probe = dir.path().join("probe.png");
    img.save(&probe).unwrap();
    let out = bin()
        .args(["grasp", "predict", "--controller"])
        .arg(&ctrl)
        .arg(&probe)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let line: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(line["image"].as_str().unwrap().ends_with("probe.png"));
    let (x, y, a) = (
        line["x_mm"].as_f64().unwrap(),
        line["y_mm"].as_f64().unwrap(),
        line["angle_deg"].as_f64().unwrap(),
    );
    assert!(
        (x - 2.0).abs() < 1.0 && (y + 1.5).abs() < 1.0 && a.abs() < 5.0,
        "{line}"
    );

    // Two inputs × 4 terms: the paper's 16-rule picture.
    let ctrl2 = dir.path().join("c2.json");
    let out = bin()
        .args([
            "grasp",
            "train",
            "--symmetry",
            "90",
            "--components",
            "2",
            "--paper",
            "--manifest",
        ])
        .arg(dir.path().join("train.json"))
        .arg("--out")
        .arg(&ctrl2)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let png = dir.path().join("rules.png");
    let out = bin()
        .args(["grasp", "rules", "--controller"])
        .arg(&ctrl2)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        text.lines().filter(|l| l.starts_with("IF ")).count(),
        16,
        "{text}"
    );
    assert!(text.contains("|da|="));
    let pic = image::open(&png).unwrap();
    assert!(pic.width() > 100 && pic.height() > 100);
}

fn train_fails(dir: &Path, manifest: &str, extra: &[&str], expect: &str) {
    std::fs::write(dir.join("m.json"), manifest).unwrap();
    let out_file = dir.join("out.json");
    let out = bin()
        .args(["grasp", "train", "--symmetry", "90", "--manifest"])
        .arg(dir.join("m.json"))
        .arg("--out")
        .arg(&out_file)
        .args(extra)
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(!out.status.success(), "should fail: {manifest}");
    assert!(err.contains(expect), "{err:?} should mention {expect:?}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err:?}");
    assert!(!err.contains("panicked"));
    assert!(!out_file.exists(), "nothing is written on error");
}

#[test]
fn bad_training_input_is_a_clear_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_training_set(d, &[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 5.0)]);
    // Missing image file.
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0},
            {"image": "nope.png", "x_mm": 1, "y_mm": 0, "angle_deg": 0}]"#,
        &[],
        "nope.png",
    );
    // Mismatched image sizes.
    image::RgbImage::new(40, 30)
        .save(d.join("small.png"))
        .unwrap();
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0},
            {"image": "small.png", "x_mm": 1, "y_mm": 0, "angle_deg": 0}]"#,
        &[],
        "40×30",
    );
    // Fewer images than components + 1.
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0},
            {"image": "img001.png", "x_mm": 1, "y_mm": 0, "angle_deg": 0},
            {"image": "img002.png", "x_mm": 0, "y_mm": 1, "angle_deg": 5}]"#,
        &["--components", "3"],
        "too few training samples",
    );
    // NaN and non-numeric offsets.
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": NaN, "y_mm": 0, "angle_deg": 0}]"#,
        &[],
        "numeric offsets",
    );
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": "left", "y_mm": 0, "angle_deg": 0}]"#,
        &[],
        "numeric offsets",
    );
    train_fails(d, "not json", &[], "manifest");
    // Unknown channel, bad robust switch or parameters.
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0}]"#,
        &["--channels", "hue"],
        "unknown channel",
    );
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0}]"#,
        &["--robust", "maybe"],
        "--robust",
    );
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0},
            {"image": "img001.png", "x_mm": 1, "y_mm": 0, "angle_deg": 0},
            {"image": "img002.png", "x_mm": 0, "y_mm": 1, "angle_deg": 5}]"#,
        &["--components", "1", "--robust-stride", "0"],
        "stride",
    );
}

#[test]
fn simulate_rejects_an_unknown_table() {
    let out = bin()
        .args([
            "grasp",
            "simulate",
            "--part",
            "cube",
            "--background",
            "marble",
            "--trials",
            "1",
        ])
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(!out.status.success());
    assert!(err.contains("marble"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn corrupt_controller_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let ctrl = dir.path().join("c.json");
    let img = dir.path().join("i.png");
    image::RgbImage::new(192, 156).save(&img).unwrap();
    for text in [
        "{ not json",
        r#"{"format": "fuzzyvision-positioning/1"}"#,
        "[]",
    ] {
        std::fs::write(&ctrl, text).unwrap();
        for sub in [&["predict"][..], &["rules", "--out"][..]] {
            let mut cmd = bin();
            cmd.arg("grasp").arg(sub[0]).arg("--controller").arg(&ctrl);
            let png = dir.path().join("rules.png");
            if sub.len() > 1 {
                cmd.arg("--out").arg(&png);
            } else {
                cmd.arg(&img);
            }
            let out = cmd.output().unwrap();
            let err = stderr_of(&out);
            assert!(!out.status.success());
            assert!(err.contains("controller"), "{err}");
            assert_eq!(err.trim().lines().count(), 1, "{err}");
            assert!(!png.exists());
        }
    }
}

#[test]
fn closed_loop_converges_in_the_simulator_under_optimal_light() {
    let out = bin()
        .args([
            "grasp",
            "simulate",
            "--part",
            "cube",
            "--light",
            "optimal",
            "--trials",
            "4",
            "--range-mm",
            "6",
            "--step-mm",
            "3",
            "--mixed",
            "30",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v["results"][0];
    assert_eq!(r["converged"].as_u64().unwrap(), 4, "{r}");
    for k in ["rms_x_mm", "rms_y_mm"] {
        assert!(r[k].as_f64().unwrap() < 0.5, "{r}");
    }
    assert!(r["rms_angle_deg"].as_f64().unwrap() < 1.0, "{r}");
}
