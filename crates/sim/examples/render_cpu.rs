//! Renders a preset N times (for CPU-time profiling under `perf stat`):
//! `cargo run --release -p fuzzyvision-sim --example render_cpu -- scene1 20`.

fn main() -> fuzzyvision_sim::Result<()> {
    let mut args = std::env::args().skip(1);
    let preset = args.next().unwrap_or_else(|| "scene1".into());
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let truth = args.next().is_some();
    let scene = fuzzyvision_sim::Scene::preset(&preset, 7)?;
    let t = std::time::Instant::now();
    for _ in 0..n {
        if truth {
            fuzzyvision_sim::render_scene(&scene)?;
        } else {
            fuzzyvision_sim::render_image(&scene)?;
        }
    }
    println!(
        "{preset}: {:.1} ms wall per render",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    Ok(())
}
