//! Render-time benchmarks: scene1 at 768 × 576 (target ≤ 50 ms median in
//! release), scene2 (textured), scene3 (45° tilt), the hand camera, and the
//! ground truth alone.

use criterion::{criterion_group, criterion_main, Criterion};
use fuzzyvision_sim::{
    ground_truth, render_hand_view, render_image, render_scene, Light, Scene, TablePose,
};

fn bench(c: &mut Criterion) {
    let s1 = Scene::preset("scene1", 7).expect("preset");
    let s2 = Scene::preset("scene2", 7).expect("preset");
    let s3 = Scene::preset("scene3", 7).expect("preset");
    let mut g = c.benchmark_group("render");
    g.sample_size(20);
    g.bench_function("scene1_image_768x576", |b| {
        b.iter(|| render_image(&s1).expect("render"))
    });
    g.bench_function("scene1_image_and_truth_768x576", |b| {
        b.iter(|| render_scene(&s1).expect("render"))
    });
    g.bench_function("scene1_truth_only", |b| {
        b.iter(|| ground_truth(&s1).expect("truth"))
    });
    g.bench_function("scene2_image_768x576", |b| {
        b.iter(|| render_image(&s2).expect("render"))
    });
    g.bench_function("scene3_image_768x576", |b| {
        b.iter(|| render_image(&s3).expect("render"))
    });
    let target = s1.instances[0].pose;
    g.bench_function("hand_view_192x156", |b| {
        b.iter(|| {
            render_hand_view(
                &s1,
                target.compose(&TablePose::new(3.0, -2.0, 10.0)),
                Light::Worse,
                1,
            )
            .expect("render")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
