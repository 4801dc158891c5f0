//! Thread CPU time of the costly parts of hypothesis generation before
//! rule evaluation — hole refinement, concentric completion and grouping
//! into configurations — per scene kind, with a digest of their output (to check that a speed-up
//! keeps the results).
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example indexing_timing -- random2 1000
//! ```
//!
//! Arguments: scene kind (`random1`, `random2` or `random3`; the matching
//! preset is included) and the first seed of 20 random scenes (default 1000).
//! Each image is measured 5 times; the figures are means per image.

use fuzzyvision::features::FeatureParams;
use fuzzyvision::recognition::configurations::{group, GroupingParams, Primitives};
use fuzzyvision::timing::thread_cpu_seconds;
use fuzzyvision_sim::{render_scene, Scene};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let kind = args.first().map_or("random2", |s| s.as_str());
    let Some(k) = ["random1", "random2", "random3"]
        .iter()
        .position(|n| *n == kind)
    else {
        eprintln!("indexing_timing: the kind must be random1, random2 or random3");
        std::process::exit(2);
    };
    let seed0: u64 = match args.get(1).map(|s| s.parse()) {
        None => 1000,
        Some(Ok(s)) => s,
        Some(Err(_)) => {
            eprintln!("indexing_timing: the first seed must be a whole number");
            std::process::exit(2);
        }
    };
    const REPS: usize = 5;
    let params = GroupingParams::default();
    let mut names = vec![(format!("scene{}", k + 1), 1u64)];
    names.extend((0..20).map(|s| (kind.to_string(), seed0 + s)));
    let (mut refine_ms, mut concentric_ms, mut group_ms) = (0.0, 0.0, 0.0);
    let (mut refined, mut added, mut configurations, mut digest) = (0usize, 0usize, 0usize, 0.0f64);
    for (name, seed) in &names {
        let scene = Scene::preset(name, *seed).expect("preset");
        let rendered = render_scene(&scene).expect("render");
        let (edges, features) =
            fuzzyvision::features::extract(&rendered.image, &FeatureParams::default())
                .expect("features");
        for rep in 0..REPS {
            let mut prims = Primitives::from_features(&features);
            let tr = thread_cpu_ms();
            let r = if params.refine_holes {
                prims.refine_holes(&edges)
            } else {
                0
            };
            let t0 = thread_cpu_ms();
            let n = prims.complete_concentric(&edges, params.concentric_max_ratio);
            let t1 = thread_cpu_ms();
            let measured = group(&prims, &params);
            let t2 = thread_cpu_ms();
            refine_ms += t0 - tr;
            concentric_ms += t1 - t0;
            group_ms += t2 - t1;
            if rep == 0 {
                refined += r;
                added += n;
                configurations += measured.len();
                for c in &prims.conics {
                    let e = &c.ellipse;
                    digest += e.center[0] + 2.0 * e.center[1] + 3.0 * e.semi_axes[0];
                }
                for m in &measured {
                    digest += m.invariants.iter().sum::<f64>();
                }
            }
        }
    }
    let n = (names.len() * REPS) as f64;
    println!(
        "{kind} (seeds {seed0}..): hole refinement {:.2} ms/img, concentric completion {:.2} ms/img, grouping {:.2} ms/img (thread CPU); conics refined {}, added {}, configurations {}, digest {:.6}",
        refine_ms / n,
        concentric_ms / n,
        group_ms / n,
        refined,
        added,
        configurations,
        digest
    );
}

/// CPU time of the calling thread, milliseconds (NaN where not available):
/// unlike wall time, not inflated by other processes on a loaded machine.
fn thread_cpu_ms() -> f64 {
    thread_cpu_seconds().map_or(f64::NAN, |s| s * 1e3)
}
