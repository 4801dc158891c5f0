//! Per-image cost of the feature stage (`extract_from_edges`) on the
//! simulator's random scenes, and a digest of its output (to show that a
//! speed change leaves the features unchanged) — quicker than
//! `feature_recall`, which also scores and renders ground truth.
//!
//! `cargo run --release -p fuzzyvision --example features_timing -- [N] [REPS] [KIND]`
//!
//! Scenes: `N` (default 10) random scenes of `KIND` (`textured`, the default:
//! the scene2 kind; or `plain`: scene1), seeds 1..=N. Edges are detected once
//! per scene (`canny_rgb`, timed too); the features are extracted `REPS`
//! (default 9) times. Per image: the minimum and the median over the runs of
//! the calling thread's CPU time (on unix; wall time elsewhere). Reported:
//! the median over images of those figures, and an FNV-1a digest of every
//! feature (the same bits as `feature_recall`'s digest; the value differs
//! since the scene set differs).

use fuzzyvision::edges::canny_rgb;
use fuzzyvision::features::{extract_from_edges, FeatureParams};
use fuzzyvision::timing::thread_time_seconds;
use fuzzyvision_sim::{render_image, Scene, SceneKind};

#[path = "common/feature_digest.rs"]
mod feature_digest;
use feature_digest::digest;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: u64 = args.first().map(|a| a.parse()).transpose()?.unwrap_or(10);
    let reps: usize = args.get(1).map(|a| a.parse()).transpose()?.unwrap_or(9);
    let kind = match args.get(2).map(String::as_str) {
        None | Some("textured") => SceneKind::Scene2,
        Some("plain") => SceneKind::Scene1,
        Some(k) => return Err(format!("unknown kind {k:?} (textured or plain)").into()),
    };
    if reps == 0 {
        return Err("REPS must be at least 1".into());
    }
    let params = FeatureParams::default();
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let (mut e_ms, mut min_ms, mut med_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut lines, mut ellipses) = (0usize, 0usize);
    for seed in 1..=n {
        let img = render_image(&Scene::random(kind, seed)?)?;
        let t0 = thread_time_seconds();
        let edges = canny_rgb(&img, &params.canny)?;
        e_ms.push((thread_time_seconds() - t0) * 1e3);
        let f = extract_from_edges(&edges, &params)?;
        digest(&mut h, &f);
        lines += f.lines.len();
        ellipses += f.ellipses.len();
        let mut t: Vec<f64> = (0..reps)
            .map(|_| {
                let t0 = thread_time_seconds();
                std::hint::black_box(extract_from_edges(&edges, &params).map(|f| f.lines.len()))
                    .ok();
                (thread_time_seconds() - t0) * 1e3
            })
            .collect();
        min_ms.push(t.iter().copied().fold(f64::INFINITY, f64::min));
        med_ms.push(median(&mut t));
    }
    println!(
        "{n} images: features min {:6.3} ms, median {:6.3} ms per image (edges, one run: {:6.3} ms); \
         {:.0} lines, {:.0} ellipses per image; digest {h:016x}",
        median(&mut min_ms),
        median(&mut med_ms),
        median(&mut e_ms),
        lines as f64 / n.max(1) as f64,
        ellipses as f64 / n.max(1) as f64,
    );
    Ok(())
}
