//! `fuzzyvision demo` end to end: learn (restricted), recognise, move, fine-position,
//! grasp on the small built-in scene; the report's HTML references only files that
//! exist; a target that is not in the scene is a clear error, and the stopped run's
//! report says where it failed.

use std::path::Path;

use assert_cmd::Command;
use predicates::prelude::*;

fn demo() -> Command {
    let mut c = Command::cargo_bin("fuzzyvision").unwrap();
    c.arg("demo");
    c
}

/// Every `src="…"` and `href="…"` of the page that is a local file.
fn local_references(html: &str) -> Vec<String> {
    let mut out = Vec::new();
    for attr in ["src=\"", "href=\""] {
        let mut rest = html;
        while let Some(i) = rest.find(attr) {
            rest = &rest[i + attr.len()..];
            let end = rest.find('"').unwrap();
            let r = &rest[..end];
            if !r.starts_with("http") && !r.starts_with('#') && !r.is_empty() {
                out.push(r.to_string());
            }
            rest = &rest[end..];
        }
    }
    out
}

#[test]
fn small_scene_is_grasped_and_a_missing_target_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let report = tmp.path().join("report");
    // few views and parts keep the learning short; `rim` is learned but not in the scene
    let common = |c: &mut Command| {
        c.args([
            "--scene",
            "small",
            "--parts",
            "slat3,slat7,nut,rim",
            "--learn-views",
            "12",
        ])
        .arg("--cache")
        .arg(&cache);
    };
    let mut c = demo();
    common(&mut c);
    let out = c.arg("--out").arg(&report).assert().success();
    let stdout = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    assert!(stdout.contains("GRASPED"), "{stdout}");
    for stage in [
        "scene camera",
        "reference points",
        "recognition",
        "target choice",
        "coarse move",
        "fine positioning",
        "grasp",
    ] {
        assert!(
            stdout.contains(stage),
            "stage {stage} not reported:\n{stdout}"
        );
    }
    assert!(stdout.contains("report:"), "{stdout}");

    let page = report.join("index.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("GRASPED"));
    let refs = local_references(&html);
    for must in ["scene.png", "result.png", "trajectory.svg", "hand-01.png"] {
        assert!(refs.iter().any(|r| r == must), "{must} not referenced");
    }
    for r in &refs {
        assert!(
            Path::new(&report).join(r).is_file(),
            "the page references {r}, which does not exist"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("run.json")).unwrap()).unwrap();
    assert_eq!(summary["success"], true);

    // second run: everything comes from the cache; a part that is not in the scene
    let report2 = tmp.path().join("report2");
    let mut c = demo();
    common(&mut c);
    c.arg("--out")
        .arg(&report2)
        .args(["--target", "rim"])
        .assert()
        .failure()
        .stdout(predicate::str::contains("loaded from"))
        .stdout(predicate::str::contains("report:"))
        .stderr(predicate::str::contains("target `rim` is not in the scene"));
    // the stopped run still writes a report saying where it failed
    let html = std::fs::read_to_string(report2.join("index.html")).unwrap();
    assert!(html.contains("FAILED"), "{html}");
    assert!(html.contains("target choice"), "{html}");
    assert!(html.contains("target `rim` is not in the scene"), "{html}");
    for r in &local_references(&html) {
        assert!(
            report2.join(r).is_file(),
            "the page references {r}, which does not exist"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report2.join("run.json")).unwrap()).unwrap();
    assert_eq!(summary["success"], false);
    assert_eq!(summary["failed_stage"], "target choice");
}

#[test]
fn unknown_target_or_bad_options_fail_before_learning() {
    let tmp = tempfile::tempdir().unwrap();
    demo()
        .args(["--target", "banana", "--cache"])
        .arg(tmp.path())
        .assert()
        .failure()
        .stderr(predicate::str::contains("unknown target part `banana`"));
    demo()
        .args(["--scene", "scene9", "--cache"])
        .arg(tmp.path())
        .assert()
        .failure()
        .stderr(predicate::str::contains("unknown scene"));
    demo()
        .args(["--trials", "0", "--cache"])
        .arg(tmp.path())
        .assert()
        .failure()
        .stderr(predicate::str::contains("--trials must be at least 1"));
    assert!(
        std::fs::read_dir(tmp.path()).unwrap().next().is_none(),
        "nothing is learned or written"
    );
}
