//! Criterion benchmark of whole recognition (edges → features →
//! configurations → indexing → verification) of the simulator's `scene1`
//! preset (768×576, noise seed 1) on one thread, and of the recognition
//! stages after feature extraction alone.
//!
//! The model base: the file named by `FUZZYVISION_MODEL` (e.g. one written by
//! `fuzzyvision learn-catalogue --model M.json`, which learns the slats in
//! every kit colour), else the catalogue parts learned here from 20
//! simulated views each in their default colour (slats of other colours then
//! fail their colour antecedent, so this gives fewer hypotheses than the
//! catalogue model).
//!
//! ```sh
//! FUZZYVISION_MODEL=/tmp/m.json cargo bench -p fuzzyvision --bench recognition
//! ```

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fuzzyvision::recognition::{learn_part, LearnParams, ModelBase, RecognitionParams, Recognizer};
use fuzzyvision_sim::{render_image, Scene};

fn model() -> ModelBase {
    if let Some(path) = std::env::var_os("FUZZYVISION_MODEL") {
        return ModelBase::load(std::path::Path::new(&path)).expect("FUZZYVISION_MODEL");
    }
    let mut mb = ModelBase::new();
    for part in ["slat3", "slat5", "slat7", "nut", "rim", "tyre", "cube"] {
        let views: Vec<_> = fuzzyvision_sim::views(part, 20, 7)
            .expect("views")
            .into_iter()
            .map(|v| v.image)
            .collect();
        mb.upsert(learn_part(part, &views, &LearnParams::default()).expect("learn"));
    }
    mb
}

fn bench(c: &mut Criterion) {
    let rec = Recognizer::new(model());
    let params = RecognitionParams::default();
    let img = render_image(&Scene::preset("scene1", 1).expect("preset")).expect("render");
    let (edges, features) =
        fuzzyvision::features::extract(&img, &params.features).expect("features");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let mut g = c.benchmark_group("recognition");
    g.bench_function("whole/scene1_768x576", |b| {
        b.iter(|| pool.install(|| rec.recognize(black_box(&img), &params).expect("recognize")))
    });
    g.bench_function("after_features/scene1_768x576", |b| {
        b.iter(|| {
            pool.install(|| {
                rec.recognize_features(Some(&img), black_box(&edges), &features, &params)
            })
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
