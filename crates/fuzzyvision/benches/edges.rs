//! Criterion benchmark of the edge stage (Canny → linked sub-pixel chains).
//!
//! Main image: the simulator's `scene1` preset (768×576, optimal light, noise
//! seed 7), converted to grey (`edges/canny_gray/scene1_768x576`) and in colour
//! (`edges/canny_rgb/scene1_768x576`). For scaling, a synthetic scene
//! (anti-aliased disks, rings, rectangles, noise, seeded) at three sizes. Set
//! `EDGES_BENCH_PNG=path` to also write the grey scene1 image, so
//! `bench/opencv_canny.py` times OpenCV on the very same pixels.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use fuzzyvision::edges::{canny, canny_rgb, CannyParams};
use fuzzyvision_sim::{render_image, Scene};
use image::{GrayImage, Luma, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A scene of parts-like shapes, `w`×`h`, seeded.
fn synthetic_scene(w: u32, h: u32, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Shapes: (kind, cx, cy, r, value); kind 0 disk, 1 ring, 2 square.
    let shapes: Vec<(u8, f32, f32, f32, f32)> = (0..14)
        .map(|_| {
            (
                rng.random_range(0..3u8),
                rng.random_range(0.1..0.9) * w as f32,
                rng.random_range(0.1..0.9) * h as f32,
                rng.random_range(15.0..70.0),
                rng.random_range(90.0..230.0),
            )
        })
        .collect();
    let value = |x: f32, y: f32| -> f32 {
        let mut v = 40.0 + 30.0 * x / w as f32 + 15.0 * y / h as f32;
        for &(kind, cx, cy, r, val) in &shapes {
            let d = (x - cx).hypot(y - cy);
            let inside = match kind {
                0 => d <= r,
                1 => d <= r && d >= 0.45 * r,
                _ => {
                    let (dx, dy) = (x - cx, y - cy);
                    let (u, v) = (0.8 * dx + 0.6 * dy, -0.6 * dx + 0.8 * dy);
                    u.abs() <= r && v.abs() <= 0.6 * r
                }
            };
            if inside {
                v = val;
            }
        }
        v
    };
    let mut img = GrayImage::new(w, h);
    for (px, py, p) in img.enumerate_pixels_mut() {
        // 3×3 supersampling for anti-aliasing.
        let mut s = 0.0;
        for sy in 0..3 {
            for sx in 0..3 {
                s += value(
                    px as f32 - 1.0 / 3.0 + sx as f32 / 3.0,
                    py as f32 - 1.0 / 3.0 + sy as f32 / 3.0,
                );
            }
        }
        let noise: f32 = (0..3).map(|_| rng.random::<f32>() - 0.5).sum::<f32>() * 4.0;
        *p = Luma([(s / 9.0 + noise).round().clamp(0.0, 255.0) as u8]);
    }
    img
}

fn bench_edges(c: &mut Criterion) {
    let params = CannyParams::default();
    let scene = Scene::preset("scene1", 7).expect("scene1 preset");
    let rgb: RgbImage = render_image(&scene).expect("render scene1");
    let gray: GrayImage = image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
    if let Ok(path) = std::env::var("EDGES_BENCH_PNG") {
        gray.save(&path).expect("write EDGES_BENCH_PNG");
        let e = canny(&gray, &params).expect("canny");
        eprintln!(
            "wrote {path}: {} chains, {} points, thresholds {:?}, sigma {}",
            e.chains.len(),
            e.num_points(),
            e.thresholds_used,
            params.sigma
        );
        // Per-call times measured like the OpenCV script does (median and
        // minimum of single calls), written beside the PNG as JSON.
        let per_call = |f: &dyn Fn()| {
            f();
            let mut t: Vec<f64> = (0..300)
                .map(|_| {
                    let s = std::time::Instant::now();
                    f();
                    s.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            t.sort_by(|a, b| a.total_cmp(b));
            (t[t.len() / 2], t[0])
        };
        let g = per_call(&|| {
            black_box(canny(black_box(&gray), &params).expect("canny"));
        });
        let c = per_call(&|| {
            black_box(canny_rgb(black_box(&rgb), &params).expect("canny"));
        });
        let json = format!(
            "{{\"gray_median_ms\": {}, \"gray_min_ms\": {}, \"rgb_median_ms\": {}, \"rgb_min_ms\": {}}}",
            g.0, g.1, c.0, c.1
        );
        std::fs::write(format!("{path}.json"), json).expect("write per-call times");
    }
    let mut group = c.benchmark_group("edges");
    group.throughput(Throughput::Elements(768 * 576));
    group.bench_function("canny_gray/scene1_768x576", |b| {
        b.iter(|| canny(black_box(&gray), black_box(&params)).expect("canny"))
    });
    group.bench_function("canny_rgb/scene1_768x576", |b| {
        b.iter(|| canny_rgb(black_box(&rgb), black_box(&params)).expect("canny"))
    });
    for (w, h) in [(384u32, 288u32), (768, 576), (1536, 1152)] {
        let img = synthetic_scene(w, h, 1);
        group.throughput(Throughput::Elements(u64::from(w) * u64::from(h)));
        group.bench_function(format!("canny_gray/synthetic_{w}x{h}"), |b| {
            b.iter(|| canny(black_box(&img), black_box(&params)).expect("canny"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_edges);
criterion_main!(benches);
