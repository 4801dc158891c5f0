//! Noisy partial-arc point sets for comparing ellipse fits with OpenCV.
//!
//! `cargo run --release -p fuzzyvision --example ellipse_sets -- OUT.json [SETS_PER_CASE]`
//!
//! Generator (seeded ChaCha8, seed 2026): for each arc span in
//! {60, 90, 120, 180, 360}° and Gaussian noise σ in {0.1, 0.3, 0.5} px,
//! `SETS_PER_CASE` (default 200) ellipses with centre uniform in
//! [100, 668] × [100, 476] px, semi-major uniform in [8, 60] px, axis ratio
//! uniform in [0.4, 1], angle uniform in [−90°, 90°), arc start uniform; the
//! points are spaced about 1 px along the arc (at least 8), each moved by
//! independent N(0, σ²) noise in x and y.
//!
//! Writes, per set: the true ellipse, the points, and this library's fits
//! with their times: `fit_ellipse` (Halír–Flusser direct fit with Hartley
//! normalisation) and `fit_ellipse_refined` (the same, then Levenberg–Marquardt
//! on Sampson distances); `bench/opencv_ellipse.py` fits the same points with
//! OpenCV's `fitEllipse` and `fitEllipseDirect` and prints the comparison.

use std::time::Instant;

use fuzzyvision::features::{fit_ellipse, fit_ellipse_refined, EllipseFit};
use fuzzyvision::geometry::Ellipse;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args
        .first()
        .ok_or("usage: ellipse_sets OUT.json [SETS_PER_CASE]")?;
    let per_case: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(200);
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut sets = Vec::new();
    for span_deg in [60.0f64, 90.0, 120.0, 180.0, 360.0] {
        for sigma in [0.1f64, 0.3, 0.5] {
            for _ in 0..per_case {
                let a = rng.random_range(8.0..60.0);
                let b = a * rng.random_range(0.4..1.0);
                let e = Ellipse::new(
                    [
                        rng.random_range(100.0..668.0),
                        rng.random_range(100.0..476.0),
                    ],
                    a,
                    b,
                    rng.random_range(-90.0f64..90.0).to_radians(),
                )?;
                let t0 = rng.random_range(0.0..std::f64::consts::TAU);
                // About 1 px spacing: arc length ≈ span · mean radius.
                let n = ((span_deg.to_radians() * 0.5 * (a + b)).round() as usize).max(8);
                let last = if span_deg >= 360.0 { n } else { n - 1 };
                let pts: Vec<[f64; 2]> = (0..n)
                    .map(|k| {
                        let t = t0 + span_deg.to_radians() * k as f64 / last as f64;
                        let p = e.point_at(t);
                        [
                            p[0] + sigma * gauss(&mut rng),
                            p[1] + sigma * gauss(&mut rng),
                        ]
                    })
                    .collect();
                // Time: best of 5 runs of each fit.
                let time = |f: fn(&[[f64; 2]]) -> Option<EllipseFit>| {
                    let mut best = f64::INFINITY;
                    let mut fit = None;
                    for _ in 0..5 {
                        let t = Instant::now();
                        fit = std::hint::black_box(f(std::hint::black_box(&pts)));
                        best = best.min(t.elapsed().as_secs_f64() * 1e6);
                    }
                    let j = fit.map(|f| {
                        json!({
                            "center": f.ellipse.center,
                            "semi_axes": f.ellipse.semi_axes,
                            "angle_deg": f.ellipse.angle_rad.to_degrees(),
                        })
                    });
                    (j, best)
                };
                let (ours, best) = time(fit_ellipse);
                let (refined, best_refined) = time(fit_ellipse_refined);
                sets.push(json!({
                    "span_deg": span_deg,
                    "sigma_px": sigma,
                    "truth": {
                        "center": e.center,
                        "semi_axes": e.semi_axes,
                        "angle_deg": e.angle_rad.to_degrees(),
                    },
                    "points": pts,
                    "ours": ours,
                    "ours_us": best,
                    "refined": refined,
                    "refined_us": best_refined,
                }));
            }
        }
    }
    let n = sets.len();
    std::fs::write(
        out,
        serde_json::to_string(&json!({ "generator": "ellipse_sets seed 2026", "sets": sets }))?,
    )?;
    println!("wrote {n} point sets to {out}");
    Ok(())
}
