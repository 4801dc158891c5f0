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
    // Too few views near the grasp angle for the default angle refinement:
    // the message says how to train without it.
    train_fails(
        d,
        r#"[{"image": "img000.png", "x_mm": 0, "y_mm": 0, "angle_deg": 0},
            {"image": "img001.png", "x_mm": 1, "y_mm": 0, "angle_deg": 0},
            {"image": "img002.png", "x_mm": 0, "y_mm": 1, "angle_deg": 5}]"#,
        &["--components", "1"],
        "--refine off",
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

/// Runs `grasp simulate --peer-loop` on the cube with `extra` arguments,
/// answering each image request with `reply` (None: close the connection).
/// Returns the messages received, whether the run succeeded, and its stderr.
fn peer_loop(
    extra: &[&str],
    mut reply: impl FnMut(&Value) -> Option<String>,
) -> (Vec<Value>, bool, String) {
    use std::io::{BufRead, BufReader, Write};
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("fuzzyvision"))
        .args(["grasp", "simulate", "--part", "cube", "--peer-loop"])
        .arg(dir.path())
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = Some(child.stdin.take().unwrap());
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let mut messages = Vec::new();
    for line in stdout.lines() {
        let msg: Value = serde_json::from_str(&line.unwrap()).unwrap();
        if msg["type"] == "image" {
            let path = msg["image"].as_str().unwrap();
            let img = image::open(path).unwrap();
            assert_eq!((img.width(), img.height()), (192, 156));
            match reply(&msg) {
                Some(text) => {
                    let s = stdin.as_mut().unwrap();
                    writeln!(s, "{text}").unwrap();
                    s.flush().unwrap();
                }
                None => drop(stdin.take()),
            }
        } else if msg["type"] == "scenario" {
            assert!(Path::new(msg["reference"].as_str().unwrap()).exists());
        }
        messages.push(msg);
    }
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    (messages, out.status.success(), stderr_of(&out))
}

#[test]
fn peer_loop_speaks_json_lines_and_runs_the_same_loop() {
    let args = ["--trials", "2", "--max-steps", "3", "--light", "optimal"];
    // A peer that always says "at the grasp pose": every sequence stops
    // after one image, where it started (±10 mm, ±36°).
    let (msgs, ok, err) = peer_loop(&args, |_| {
        Some(r#"{"x_mm": 0.0, "y_mm": 0.0, "angle_deg": 0.0, "ms": 2.5}"#.into())
    });
    assert!(ok, "{err}");
    let kinds: Vec<&str> = msgs.iter().map(|m| m["type"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["scenario", "image", "image", "result", "done"]);
    assert_eq!(msgs[0]["symmetry_deg"], 90.0);
    assert!(msgs[0]["px_per_mm"].as_f64().unwrap() > 1.0);
    assert_eq!(
        (msgs[1]["trial"].as_u64(), msgs[1]["step"].as_u64()),
        (Some(0), Some(0))
    );
    let r = &msgs[3]["result"];
    assert_eq!(r["converged"], 2, "{r}");
    assert_eq!(r["failed"], 0, "{r}");
    assert_eq!(r["mean_steps"], 1.0, "{r}");
    assert!(
        (r["predict_ms_per_step"].as_f64().unwrap() - 2.5).abs() < 1e-9,
        "{r}"
    );
    for k in ["rms_x_mm", "rms_y_mm"] {
        let v = r[k].as_f64().unwrap();
        assert!((v - 10.0).abs() < 0.5, "{k} {v}");
    }
    assert!(
        (r["rms_angle_deg"].as_f64().unwrap() - 36.0).abs() < 1.0,
        "{r}"
    );
    // A peer that fails ends every sequence at its first image.
    let (msgs, ok, err) = peer_loop(&args, |_| Some(r#"{"failed": "no"}"#.into()));
    assert!(ok, "{err}");
    let r = &msgs.iter().find(|m| m["type"] == "result").unwrap()["result"];
    assert_eq!(
        (r["converged"].as_u64(), r["failed"].as_u64()),
        (Some(0), Some(2)),
        "{r}"
    );
    // A peer that keeps saying "10 mm off in x" is obeyed: the loop runs to
    // its step limit, unconverged.
    let (msgs, ok, err) = peer_loop(&args, |_| {
        Some(r#"{"x_mm": 10.0, "y_mm": 0.0, "angle_deg": 0.0}"#.into())
    });
    assert!(ok, "{err}");
    let r = &msgs.iter().find(|m| m["type"] == "result").unwrap()["result"];
    assert_eq!(
        (r["converged"].as_u64(), r["mean_steps"].as_f64()),
        (Some(0), Some(3.0)),
        "{r}"
    );
}

#[test]
fn peer_loop_bad_replies_are_clear_errors() {
    let args = ["--trials", "1", "--max-steps", "2"];
    for (reply, expect) in [
        (Some("not json"), "bad peer reply"),
        (Some(r#"{"x_mm": 1.0, "y_mm": 2.0}"#), "angle_deg"),
        (
            Some(r#"{"x_mm": 1.0, "y_mm": 2.0, "angle_deg": 0, "z": 1}"#),
            "bad peer reply",
        ),
        (
            Some(r#"{"x_mm": 1.0, "y_mm": 2.0, "angle_deg": 0, "ms": -1}"#),
            "ms",
        ),
        (None, "closed"),
    ] {
        let (msgs, ok, err) = peer_loop(&args, |_| reply.map(String::from));
        assert!(!ok, "{reply:?} accepted");
        assert!(err.contains(expect), "{reply:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(msgs.iter().all(|m| m["type"] != "done"));
    }
    // The peer loop trains nothing and owns stdout.
    let out = bin()
        .args(["grasp", "simulate", "--peer-loop", "/tmp/x", "--json"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stderr_of(&out).contains("--peer-loop"),
        "{}",
        stderr_of(&out)
    );
}
