//! Positioning speed on one thread: the eigenspace fit of 100 image vectors
//! of 192 × 156 pixels; one servo step (preprocess → eigenspaces →
//! controllers) on a 192 × 156 hand image and training on 100 images, for
//! the paper's configuration, the recommended one (occlusion-robust) and the
//! recommended one with plain projections; and one servo step of the
//! Table-2 cube controller (`grasp simulate`'s plan and configuration: 680
//! images, fine level) on the yellow cube and the 20 % covered cube, at the
//! remote start and near the optimum (there also without the angle
//! refinement, `…/no_refine`).
//!
//! The servo steps are measured twice: wall time (`positioning/…`) and the
//! CPU time of the bench thread (`positioning_cpu/…`; `predict` runs on the
//! calling thread), which a loaded machine inflates far less — the 2-core
//! development machine is shared.
//!
//! `cargo bench -p fuzzyvision --bench positioning`

use std::sync::OnceLock;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fuzzyvision::eigenspace::Eigenspace;
use fuzzyvision::positioning::model::FineStage;
use fuzzyvision::positioning::{
    Offset, PositioningModel, PositioningParams, RefineParams, TrainingSample,
};
use fuzzyvision_sim::{render_hand_view, HandShot, Light, TablePose};

#[path = "common/table2_cube.rs"]
mod table2_cube;
use table2_cube::table2_cube;

/// 100 cube images: a 7 × 7 translation grid at 0°, 25 angles at the
/// optimum and 26 mixed poses (deterministic).
fn samples() -> Vec<TrainingSample> {
    let (scene, _) = HandShot::new("cube").unwrap().world().unwrap();
    let mut poses = Vec::new();
    for i in -3..=3 {
        for j in -3..=3 {
            poses.push(Offset::new(i as f64 * 3.0, j as f64 * 3.0, 0.0));
        }
    }
    for a in -12..=12 {
        poses.push(Offset::new(0.0, 0.0, a as f64 * 3.6));
    }
    for k in 0..26 {
        let t = k as f64;
        poses.push(Offset::new(
            (t * 2.3).sin() * 9.0,
            (t * 1.7).cos() * 9.0,
            (t * 0.9).sin() * 40.0,
        ));
    }
    assert_eq!(poses.len(), 100);
    poses
        .iter()
        .enumerate()
        .map(|(i, o)| TrainingSample {
            image: render_hand_view(
                &scene,
                TablePose::new(o.x_mm, o.y_mm, o.angle_deg),
                Light::Optimal,
                i as u64,
            )
            .unwrap(),
            offset: *o,
            part_px: None,
        })
        .collect()
}

fn configs() -> Vec<(&'static str, PositioningParams)> {
    vec![
        ("paper", PositioningModel::params(90.0)),
        ("recommended", PositioningModel::recommended(90.0)),
        (
            "recommended-plain",
            PositioningModel::recommended(90.0).robust(None),
        ),
        (
            "recommended+fine",
            PositioningModel::recommended(90.0).fine(Some(FineStage {
                range_mm: 3.0,
                angle_range_deg: 6.0,
                components: None,
            })),
        ),
        (
            // The samples' angles near the optimum are 0 and ±3.6°.
            "recommended+fine+refine",
            PositioningModel::recommended(90.0)
                .fine(Some(FineStage {
                    range_mm: 3.0,
                    angle_range_deg: 6.0,
                    components: None,
                }))
                .refine(Some(RefineParams {
                    fit_range_deg: 4.0,
                    ..RefineParams::default()
                })),
        ),
    ]
}

/// CPU time of the calling thread, in nanoseconds.
struct ThreadCpu;

/// Thread CPU time in nanoseconds (wall time where the platform has no
/// thread clock: the `positioning_cpu` figures then equal the wall-time ones).
fn thread_cpu_ns() -> f64 {
    fuzzyvision::timing::thread_time_seconds() * 1e9
}

impl Measurement for ThreadCpu {
    type Intermediate = f64;
    type Value = f64;
    fn start(&self) -> f64 {
        thread_cpu_ns()
    }
    fn end(&self, start: f64) -> f64 {
        thread_cpu_ns() - start
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

/// Nanoseconds of CPU time shown as ns / µs / ms.
struct CpuFormatter;

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (div, unit) = if typical < 1e3 {
            (1.0, "ns (cpu)")
        } else if typical < 1e6 {
            (1e3, "µs (cpu)")
        } else {
            (1e6, "ms (cpu)")
        };
        values.iter_mut().for_each(|v| *v /= div);
        unit
    }
    fn scale_throughputs(&self, _: f64, t: &Throughput, values: &mut [f64]) -> &'static str {
        let n = match t {
            Throughput::Elements(n) | Throughput::Bytes(n) | Throughput::BytesDecimal(n) => {
                *n as f64
            }
        };
        values.iter_mut().for_each(|v| *v = n * 1e9 / *v);
        "elem/s (cpu)"
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

/// The models and probe images of the servo-step benches (trained once).
struct Steps {
    /// (name, model, probe)
    cases: Vec<(String, PositioningModel, image::RgbImage)>,
}

fn steps() -> &'static Steps {
    static STEPS: OnceLock<Steps> = OnceLock::new();
    STEPS.get_or_init(|| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let samples = samples();
        let (scene, _) = HandShot::new("cube").unwrap().world().unwrap();
        let probe =
            render_hand_view(&scene, TablePose::new(1.0, -0.5, 2.0), Light::Poor, 5).unwrap();
        let mut cases = Vec::new();
        for (name, params) in configs() {
            let model = pool.install(|| params.fit(&samples)).unwrap();
            cases.push((name.to_string(), model, probe.clone()));
        }
        // The Table-2 cube controller on the trials' images: yellow cube and
        // 20 % covered cube, optimal light, at the remote start (coarse
        // level only) and near the optimum (coarse + fine level).
        let model = table2_cube();
        for (look, cover) in [("cube", None), ("covered_cube", Some(0.2))] {
            let mut shot = HandShot::new("cube").unwrap();
            shot.cover = cover;
            let (scene, _) = shot.world().unwrap();
            for (at, pose) in [
                ("start", TablePose::new(10.0, -10.0, 36.0)),
                ("near", TablePose::new(0.3, -0.2, 0.5)),
            ] {
                let image = render_hand_view(&scene, pose, Light::Optimal, 7).unwrap();
                cases.push((format!("table2/{look}/{at}"), model.clone(), image.clone()));
                if at == "near" {
                    // A/B: the same step without the angle refinement.
                    let off = model.clone().with_angle_refinement(None);
                    cases.push((format!("table2/{look}/{at}/no_refine"), off, image));
                }
            }
        }
        Steps { cases }
    })
}

/// One servo step per case, called on the bench thread (`predict` does
/// not fan out).
fn bench_steps<M: Measurement>(c: &mut Criterion<M>, group: &str) {
    let mut g = c.benchmark_group(group);
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    for (name, model, probe) in &steps().cases {
        g.bench_function(format!("step_192x156/{name}"), |b| {
            b.iter(|| model.predict(probe).unwrap())
        });
    }
    g.finish();
}

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let samples = samples();
    let mut group = c.benchmark_group("positioning");
    group.sample_size(10);
    // The eigenspace alone: 100 image vectors of 192 × 156 = 29 952 pixels
    // (the paper's intensity channel), 3 components, Gram-matrix PCA.
    let pre = PositioningModel::params(90.0).preprocess;
    let vectors: Vec<Vec<f32>> = samples
        .iter()
        .map(|s| pre.vectors(&s.image, None).unwrap().0)
        .collect();
    assert_eq!(vectors[0].len(), 192 * 156);
    group.throughput(Throughput::Elements(vectors.len() as u64));
    group.bench_function("eigenspace_fit_100x29952", |b| {
        b.iter(|| pool.install(|| Eigenspace::params(3).fit(&vectors).unwrap()))
    });
    for (name, params) in configs() {
        group.bench_function(format!("train_100_images/{name}"), |b| {
            b.iter(|| pool.install(|| params.fit(&samples).unwrap()))
        });
    }
    group.finish();
    bench_steps(c, "positioning");
}

fn bench_cpu(c: &mut Criterion<ThreadCpu>) {
    bench_steps(c, "positioning_cpu");
}

criterion_group!(benches, bench);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(ThreadCpu);
    targets = bench_cpu
}
criterion_main!(benches, cpu);
