//! Integration tests of `fuzzyvision features`: the real binary on files in a temp dir.

use assert_cmd::Command;
use predicates::prelude::*;
use tempfile::TempDir;

fn bin() -> Command {
    Command::cargo_bin("fuzzyvision").unwrap()
}

/// A dark disc (radius 18 px, centre (40.0, 35.0)) and a bright bar on grey.
fn write_test_image(dir: &TempDir) -> std::path::PathBuf {
    let img = image::RgbImage::from_fn(120, 90, |x, y| {
        let (xf, yf) = (x as f64, y as f64);
        let d = ((xf - 40.0).powi(2) + (yf - 35.0).powi(2)).sqrt();
        if d < 18.0 {
            image::Rgb([30, 30, 30])
        } else if (70..110).contains(&x) && (50..80).contains(&y) {
            image::Rgb([230, 230, 230])
        } else {
            image::Rgb([128, 128, 128])
        }
    });
    let p = dir.path().join("in.png");
    img.save(&p).unwrap();
    p
}

fn json_of(args: &[&str]) -> serde_json::Value {
    let out = bin()
        .args(args)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    serde_json::from_slice(&out).unwrap()
}

#[test]
fn json_lists_the_disc_and_the_bar() {
    let dir = TempDir::new().unwrap();
    let img = write_test_image(&dir);
    let v = json_of(&["features", img.to_str().unwrap(), "--json"]);
    let ellipses = v["ellipses"].as_array().unwrap();
    assert_eq!(ellipses.len(), 1, "{v}");
    let c = &ellipses[0]["center"];
    assert!((c[0].as_f64().unwrap() - 40.0).abs() < 0.5, "{c}");
    assert!((c[1].as_f64().unwrap() - 35.0).abs() < 0.5, "{c}");
    assert_eq!(ellipses[0]["conic"].as_array().unwrap().len(), 3);
    let lines = v["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 4, "{v}");
    for l in lines {
        assert_eq!(l["line"].as_array().unwrap().len(), 3);
        assert!(l["length_px"].as_f64().unwrap() > 20.0);
    }
    assert_eq!(v["width"], 120);
}

#[test]
fn overlay_has_three_panels() {
    let dir = TempDir::new().unwrap();
    let img = write_test_image(&dir);
    let out = dir.path().join("overlay.png");
    bin()
        .args([
            "features",
            img.to_str().unwrap(),
            "--overlay",
            out.to_str().unwrap(),
        ])
        .assert()
        .success()
        .stdout(predicate::str::contains("1 ellipses"));
    let fig = image::open(&out).unwrap();
    assert_eq!((fig.width(), fig.height()), (3 * 120 + 8, 90));
}

#[test]
fn bad_input_is_one_line_error() {
    let dir = TempDir::new().unwrap();
    let missing = dir.path().join("nope.png");
    let assert = bin()
        .args(["features", missing.to_str().unwrap()])
        .assert()
        .failure()
        .stderr(predicate::str::contains("cannot read image"));
    let err = String::from_utf8_lossy(&assert.get_output().stderr).to_string();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");

    let corrupt = dir.path().join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nthis is not a png").unwrap();
    bin()
        .args(["features", corrupt.to_str().unwrap()])
        .assert()
        .failure()
        .stderr(predicate::str::contains("cannot read image"));

    let img = write_test_image(&dir);
    let bad_out = dir.path().join("no/such/dir/o.png");
    bin()
        .args([
            "features",
            img.to_str().unwrap(),
            "--overlay",
            bad_out.to_str().unwrap(),
        ])
        .assert()
        .failure()
        .stderr(predicate::str::contains("cannot write overlay"));
}

#[test]
fn blank_and_tiny_images_give_empty_results() {
    let dir = TempDir::new().unwrap();
    for (w, h) in [(1u32, 1u32), (64, 48)] {
        let p = dir.path().join(format!("blank{w}.png"));
        image::RgbImage::from_pixel(w, h, image::Rgb([77, 77, 77]))
            .save(&p)
            .unwrap();
        let out = dir.path().join(format!("o{w}.png"));
        let v = json_of(&[
            "features",
            p.to_str().unwrap(),
            "--json",
            "--overlay",
            out.to_str().unwrap(),
        ]);
        assert!(v["lines"].as_array().unwrap().is_empty());
        assert!(v["ellipses"].as_array().unwrap().is_empty());
        assert!(out.exists());
    }
}

#[test]
fn rendered_scene_has_lines_and_ellipses() {
    let dir = TempDir::new().unwrap();
    let png = dir.path().join("scene.png");
    bin()
        .args([
            "render",
            "--preset",
            "scene1",
            "--out",
            png.to_str().unwrap(),
        ])
        .assert()
        .success();
    let v = json_of(&["features", png.to_str().unwrap(), "--json"]);
    assert!(v["lines"].as_array().unwrap().len() >= 10, "{}", v["lines"]);
    assert!(
        v["ellipses"].as_array().unwrap().len() >= 5,
        "{}",
        v["ellipses"]
    );
}

#[test]
fn canny_and_line_flags_change_the_result() {
    let dir = TempDir::new().unwrap();
    let img = write_test_image(&dir);
    let path = img.to_str().unwrap();
    // Defaults are reported.
    let v = json_of(&["features", path, "--json"]);
    assert_eq!(v["edges"]["sigma"], 1.0);
    assert_eq!(v["edges"]["thresholds_used"], serde_json::json!([2.0, 5.0]));
    // A high threshold above every gradient (contrast ≤ 100 grey levels
    // gives ≤ 40 grey levels/px at sigma 1): no edges, no features.
    let v = json_of(&["features", path, "--json", "--high", "60", "--low", "30"]);
    assert_eq!(v["edges"]["chains"], 0, "{v}");
    assert!(v["lines"].as_array().unwrap().is_empty());
    assert!(v["ellipses"].as_array().unwrap().is_empty());
    // Wider smoothing still finds the disc and the bar.
    let v = json_of(&["features", path, "--json", "--sigma", "2"]);
    assert_eq!(v["edges"]["sigma"], 2.0);
    assert_eq!(v["ellipses"].as_array().unwrap().len(), 1, "{v}");
    assert_eq!(v["lines"].as_array().unwrap().len(), 4, "{v}");
    // Relative thresholds: the absolute ones used come from the image.
    let v = json_of(&[
        "features",
        path,
        "--json",
        "--relative",
        "--high",
        "0.95",
        "--low",
        "0.5",
    ]);
    let th = v["edges"]["thresholds_used"].as_array().unwrap();
    let (lo, hi) = (th[0].as_f64().unwrap(), th[1].as_f64().unwrap());
    assert!(hi > 1.0 && (lo - 0.5 * hi).abs() < 1e-3 * hi, "{th:?}");
    // The bar's sides are 40 and 30 px long: none reaches 50 px.
    let v = json_of(&["features", path, "--json", "--min-line-px", "50"]);
    assert!(v["lines"].as_array().unwrap().is_empty(), "{v}");
    assert_eq!(v["ellipses"].as_array().unwrap().len(), 1);
}

#[test]
fn bad_canny_flags_are_one_line_errors() {
    let dir = TempDir::new().unwrap();
    let img = write_test_image(&dir);
    let path = img.to_str().unwrap();
    for (args, msg) in [
        (
            vec!["--low", "9", "--high", "5"],
            "invalid Canny parameters",
        ),
        (vec!["--sigma", "25"], "invalid Canny parameters"),
        (
            vec!["--relative", "--high", "1.5"],
            "invalid Canny parameters",
        ),
        (vec!["--min-line-px", "0"], "invalid feature parameters"),
    ] {
        let assert = bin()
            .arg("features")
            .arg(path)
            .args(&args)
            .assert()
            .failure()
            .stderr(predicate::str::contains(msg));
        let err = String::from_utf8_lossy(&assert.get_output().stderr).to_string();
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
    bin()
        .args(["features", path, "--sigma", "abc"])
        .assert()
        .failure();
}
