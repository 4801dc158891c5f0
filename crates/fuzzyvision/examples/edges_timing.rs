//! Per-image cost of the edge stage on the simulator's scenes, and a digest of
//! its output (to show that a speed change leaves the chains unchanged).
//!
//! `cargo run --release -p fuzzyvision --example edges_timing -- [N_PER_KIND] [REPS]`
//!
//! Scenes: the `scene1` preset in grey (what `bench/opencv_canny.py` times),
//! the three presets in colour (noise seed 1), and `N_PER_KIND` (default 10)
//! random scenes of the plain (scene1) and textured (scene2) kinds. Each
//! image is run `REPS` (default 15) times; the per-image time is the minimum
//! and the median over the runs of the calling thread's CPU time (on unix;
//! wall time elsewhere), so that time the process is descheduled on a loaded
//! machine does not count. Reported: per group, the median over images of
//! those per-image figures, the edge points and chains, and an FNV-1a digest
//! of every chain (point coordinates, gradients and the closed flag, bit
//! exact). `EDGES_TIMING_ONLY=text` runs only the groups whose name contains
//! `text` (e.g. `grey`, for profiling).

use fuzzyvision::edges::{canny, canny_rgb, CannyParams, Edges};
use fuzzyvision::timing::thread_time_seconds;
use fuzzyvision_sim::{render_image, Scene, SceneKind};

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

fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x100_0000_01b3);
    }
}

fn digest(e: &Edges, h: &mut u64) {
    for c in &e.chains {
        fnv(h, &(c.points.len() as u64).to_le_bytes());
        fnv(h, &[u8::from(c.closed)]);
        for p in &c.points {
            for v in [p.x, p.y, p.gx, p.gy] {
                fnv(h, &v.to_bits().to_le_bytes());
            }
        }
    }
}

#[derive(Default)]
struct Group {
    min_ms: Vec<f64>,
    med_ms: Vec<f64>,
    points: Vec<f64>,
    chains: Vec<f64>,
    digest: u64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: u64 = args.first().map(|a| a.parse()).transpose()?.unwrap_or(10);
    let reps: usize = args.get(1).map(|a| a.parse()).transpose()?.unwrap_or(15);
    let params = CannyParams::default();
    type Run = Box<dyn Fn() -> Edges>;
    let mut groups: Vec<(String, Vec<Run>)> = Vec::new();
    let s1 = render_image(&Scene::preset("scene1", 7)?)?;
    let g1 = image::DynamicImage::ImageRgb8(s1).to_luma8();
    groups.push((
        "scene1 preset grey (seed 7)".into(),
        vec![Box::new(move || canny(&g1, &params).expect("canny"))],
    ));
    let mut presets: Vec<Run> = Vec::new();
    for p in ["scene1", "scene2", "scene3"] {
        let img = render_image(&Scene::preset(p, 1)?)?;
        presets.push(Box::new(move || canny_rgb(&img, &params).expect("canny")));
    }
    groups.push(("presets rgb".into(), presets));
    for (kind, name) in [
        (SceneKind::Scene1, "random plain rgb"),
        (SceneKind::Scene2, "random textured rgb"),
    ] {
        let mut runs: Vec<Run> = Vec::new();
        for seed in 1..=n {
            let img = render_image(&Scene::random(kind, seed)?)?;
            runs.push(Box::new(move || canny_rgb(&img, &params).expect("canny")));
        }
        groups.push((name.into(), runs));
    }
    let only = std::env::var("EDGES_TIMING_ONLY").ok();
    let mut all = 0xcbf2_9ce4_8422_2325u64;
    for (name, runs) in &groups {
        if only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        let mut g = Group {
            digest: 0xcbf2_9ce4_8422_2325,
            ..Group::default()
        };
        for run in runs {
            let e = run();
            digest(&e, &mut g.digest);
            g.points.push(e.num_points() as f64);
            g.chains.push(e.chains.len() as f64);
            let mut t: Vec<f64> = (0..reps)
                .map(|_| {
                    let t0 = thread_time_seconds();
                    std::hint::black_box(run());
                    (thread_time_seconds() - t0) * 1e3
                })
                .collect();
            g.min_ms
                .push(t.iter().copied().fold(f64::INFINITY, f64::min));
            g.med_ms.push(median(&mut t));
        }
        fnv(&mut all, &g.digest.to_le_bytes());
        println!(
            "{name:28} {:3} images: min {:6.3} ms, median {:6.3} ms per image; {:6.0} points, {:4.0} chains; digest {:016x}",
            runs.len(),
            median(&mut g.min_ms),
            median(&mut g.med_ms),
            median(&mut g.points),
            median(&mut g.chains),
            g.digest
        );
    }
    println!("all digest {all:016x}");
    Ok(())
}
