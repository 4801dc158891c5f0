//! Criterion benchmark of the feature stage (chains → lines and ellipses),
//! alone and together with the edge stage, on the simulator's presets
//! (768×576): `scene1` (plain table) and `scene2` (textured clutter table),
//! noise seed 1; plus the two fits on small point sets. One thread.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fuzzyvision::edges::canny_rgb;
use fuzzyvision::features::{extract, extract_from_edges, fit_ellipse, fit_line, FeatureParams};
use fuzzyvision::geometry::Ellipse;
use fuzzyvision_sim::{render_image, Scene};

fn bench(c: &mut Criterion) {
    let params = FeatureParams::default();
    let mut g = c.benchmark_group("features");
    for preset in ["scene1", "scene2"] {
        let img = render_image(&Scene::preset(preset, 1).expect("preset")).expect("render");
        let edges = canny_rgb(&img, &params.canny).expect("edges");
        g.bench_function(format!("extract_from_edges/{preset}_768x576"), |b| {
            b.iter(|| extract_from_edges(black_box(&edges), &params).expect("features"))
        });
        g.bench_function(format!("edges_plus_features/{preset}_768x576"), |b| {
            b.iter(|| extract(black_box(&img), &params).expect("features"))
        });
    }
    let e = Ellipse::new([300.0, 200.0], 30.0, 18.0, 0.4).expect("ellipse");
    let arc: Vec<[f64; 2]> = (0..50)
        .map(|k| e.point_at(2.0 * k as f64 / 49.0 * std::f64::consts::FRAC_PI_3 * 1.0))
        .collect();
    g.bench_function("fit_ellipse/120deg_50pts", |b| {
        b.iter(|| fit_ellipse(black_box(&arc)))
    });
    let line: Vec<[f64; 2]> = (0..100).map(|k| [k as f64, 0.3 * k as f64 + 2.0]).collect();
    g.bench_function("fit_line/100pts", |b| b.iter(|| fit_line(black_box(&line))));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
