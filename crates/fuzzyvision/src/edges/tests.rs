//! Tests of the edge stage: rendered shapes with exact ground truth.

use super::*;
use image::{Luma, Rgb};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Anti-aliased rendering: each pixel is the area fraction (8×8
/// supersamples) inside `inside`, mixed between `bg` and `fg`.
fn render(w: u32, h: u32, bg: f32, fg: f32, inside: impl Fn(f32, f32) -> bool) -> GrayImage {
    const S: usize = 8;
    GrayImage::from_fn(w, h, |px, py| {
        let mut n = 0;
        for sy in 0..S {
            for sx in 0..S {
                let x = px as f32 - 0.5 + (sx as f32 + 0.5) / S as f32;
                let y = py as f32 - 0.5 + (sy as f32 + 0.5) / S as f32;
                n += usize::from(inside(x, y));
            }
        }
        let a = n as f32 / (S * S) as f32;
        Luma([(bg + a * (fg - bg)).round().clamp(0.0, 255.0) as u8])
    })
}

fn all_points(e: &Edges) -> impl Iterator<Item = &EdgePoint> {
    e.chains.iter().flat_map(|c| c.points.iter())
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

#[test]
fn rectangle_gives_one_closed_chain_on_border() {
    let (x0, y0, x1, y1) = (10.3f32, 12.7f32, 50.6f32, 40.2f32);
    let img = render(64, 56, 40.0, 200.0, |x, y| {
        x >= x0 && x <= x1 && y >= y0 && y <= y1
    });
    let e = canny(&img, &CannyParams::default()).unwrap();
    assert_eq!(
        e.chains.len(),
        1,
        "chains: {:?}",
        e.chains.iter().map(|c| c.len()).collect::<Vec<_>>()
    );
    let c = &e.chains[0];
    assert!(c.closed);
    // Perimeter ≈ 2·(40.3 + 27.5) = 135.6 px; corners are rounded by smoothing.
    assert!(c.len() > 110, "only {} points", c.len());
    let mut errs = Vec::new();
    let mut n_corner = 0;
    for p in &c.points {
        let d = [
            (p.x - x0).abs(),
            (p.x - x1).abs(),
            (p.y - y0).abs(),
            (p.y - y1).abs(),
        ];
        let inside_x = p.x >= x0 - 0.5 && p.x <= x1 + 0.5;
        let inside_y = p.y >= y0 - 0.5 && p.y <= y1 + 0.5;
        let dist = match (inside_x, inside_y) {
            (true, true) => d.iter().copied().fold(f32::INFINITY, f32::min),
            _ => f32::INFINITY,
        };
        // Gaussian smoothing rounds the corners: within 1.5 px (1.5 sigma)
        // of a corner vertex the edge cuts the corner, by up to ~0.7 px.
        let near_corner = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
            .iter()
            .any(|&(cx, cy)| (p.x - cx).hypot(p.y - cy) < 1.5);
        let tol = if near_corner { 0.8 } else { 0.5 };
        assert!(
            dist <= tol,
            "point ({}, {}) is {dist} px from the border",
            p.x,
            p.y
        );
        if near_corner {
            n_corner += 1;
        }
        errs.push(dist);
    }
    assert!(n_corner <= 8, "{n_corner} points near corners");
    assert!(median(errs) < 0.05);
}

fn disk_errors(cx: f32, cy: f32, r: f32, noise: f32, seed: u64) -> (Edges, Vec<f32>) {
    let mut img = render(80, 72, 60.0, 190.0, |x, y| (x - cx).hypot(y - cy) <= r);
    if noise > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for p in img.pixels_mut() {
            let n: f32 = (0..4).map(|_| rng.random::<f32>() - 0.5).sum::<f32>() * noise * 1.73;
            p.0[0] = (f32::from(p.0[0]) + n).round().clamp(0.0, 255.0) as u8;
        }
    }
    let e = canny(&img, &CannyParams::default()).unwrap();
    let errs = all_points(&e)
        .map(|p| ((p.x - cx).hypot(p.y - cy) - r).abs())
        .collect();
    (e, errs)
}

#[test]
fn disk_gives_closed_chain_on_circle() {
    let (cx, cy, r) = (38.4, 35.7, 20.3);
    let (e, errs) = disk_errors(cx, cy, r, 0.0, 0);
    assert_eq!(e.chains.len(), 1);
    assert!(e.chains[0].closed);
    assert!(e.chains[0].len() as f32 > 0.9 * 2.0 * std::f32::consts::PI * r);
    let max = errs.iter().copied().fold(0.0, f32::max);
    assert!(max <= 0.3, "max radial error {max}");
    assert!(median(errs) < 0.1);
}

#[test]
fn gradient_points_across_edge_towards_bright() {
    let (cx, cy, r) = (38.4f32, 35.7f32, 20.3f32);
    let (e, _) = disk_errors(cx, cy, r, 0.0, 0);
    for p in all_points(&e) {
        // Disk is bright: gradient points to the centre, along the radius.
        let (rx, ry) = ((cx - p.x) / r, (cy - p.y) / r);
        let cos = (p.gx * rx + p.gy * ry) / (p.magnitude() * rx.hypot(ry));
        assert!(
            cos > 0.97,
            "gradient not radial at ({}, {}): cos {cos}",
            p.x,
            p.y
        );
    }
    // Orientation: bright on the right of the walking direction.
    let c = &e.chains[0];
    for k in 1..c.len() {
        let (a, b) = (c.points[k - 1], c.points[k]);
        let (tx, ty) = (b.x - a.x, b.y - a.y);
        assert!(tx * b.gy - ty * b.gx > 0.0);
    }
}

#[test]
fn noisy_disks_stay_accurate() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for seed in 0..5 {
        let cx = rng.random_range(30.0..50.0);
        let cy = rng.random_range(30.0..42.0);
        let r = rng.random_range(8.0..25.0);
        let (e, errs) = disk_errors(cx, cy, r, 3.0, seed);
        assert!(!errs.is_empty());
        let m = median(errs);
        assert!(m < 0.15, "seed {seed}: median radial error {m}");
        for p in all_points(&e) {
            assert!(p.x.is_finite() && p.y.is_finite() && p.gx.is_finite() && p.gy.is_finite());
        }
    }
}

#[test]
fn t_junction_is_split() {
    // Top: dark; bottom-left: mid; bottom-right: bright. Edges: the
    // horizontal line y = 30.5 and the vertical stem x = 30.5 below it.
    let img = GrayImage::from_fn(61, 61, |x, y| {
        Luma([if y <= 30 {
            30
        } else if x <= 30 {
            120
        } else {
            220
        }])
    });
    let e = canny(&img, &CannyParams::default()).unwrap();
    assert!(e.chains.len() >= 3, "{} chains", e.chains.len());
    // No chain crosses the junction: none has points both left and right
    // of it on the horizontal line.
    for c in &e.chains {
        let left = c.points.iter().any(|p| p.x < 25.0 && p.y < 33.0);
        let right = c.points.iter().any(|p| p.x > 36.0 && p.y < 33.0);
        let stem = c.points.iter().any(|p| p.y > 36.0);
        assert!(
            u8::from(left) + u8::from(right) + u8::from(stem) == 1,
            "chain spans arms"
        );
        assert!(!c.closed);
    }
    // Each arm has a chain ending near the junction.
    let ends: Vec<EdgePoint> = e
        .chains
        .iter()
        .flat_map(|c| [c.points[0], c.points[c.len() - 1]])
        .collect();
    let near = |p: &EdgePoint| (p.x - 30.5).hypot(p.y - 30.5) < 6.0;
    let n_near = ends.iter().filter(|p| near(p)).count();
    assert!(n_near >= 3, "{n_near} chain ends near the junction");
    // The straight arms are accurate away from the junction.
    for p in all_points(&e) {
        if (p.x - 30.5).hypot(p.y - 30.5) > 5.0 && p.x > 3.0 && p.x < 57.0 && p.y < 57.0 {
            let d = if p.y < 33.0 {
                (p.y - 30.5).abs()
            } else {
                (p.x - 30.5).abs()
            };
            assert!(d < 0.05, "point ({}, {}) off by {d}", p.x, p.y);
        }
    }
}

#[test]
fn blank_tiny_and_oversized_inputs() {
    let p = CannyParams::default();
    assert!(canny(&GrayImage::from_pixel(50, 40, Luma([128])), &p)
        .unwrap()
        .chains
        .is_empty());
    assert!(canny(&GrayImage::from_pixel(50, 40, Luma([0])), &p)
        .unwrap()
        .chains
        .is_empty());
    let rel = CannyParams::relative(1.0, 0.9, 0.4);
    assert!(canny(&GrayImage::from_pixel(50, 40, Luma([77])), &rel)
        .unwrap()
        .chains
        .is_empty());
    for (w, h) in [(0, 0), (1, 1), (2, 2), (1, 50), (50, 2)] {
        let img = GrayImage::from_fn(w, h, |x, y| Luma([((x * 97 + y * 31) % 256) as u8]));
        let e = canny(&img, &p).unwrap();
        assert!(e.chains.is_empty());
        assert_eq!((e.width, e.height), (w, h));
    }
    let wide = GrayImage::new(MAX_SIDE + 1, 1);
    assert!(matches!(
        canny(&wide, &p),
        Err(EdgeError::ImageTooLarge { .. })
    ));
    let wide_rgb = RgbImage::new(1, MAX_SIDE + 1);
    assert!(matches!(
        canny_rgb(&wide_rgb, &p),
        Err(EdgeError::ImageTooLarge { .. })
    ));
    assert!(check_size(16_384, 4_097).is_err());
    assert!(check_size(16_384, 4_096).is_ok());
    assert!(check_size(MAX_SIDE, 2).is_ok());
}

#[test]
fn invalid_params_are_errors() {
    let img = GrayImage::new(10, 10);
    for p in [
        CannyParams {
            sigma: f32::NAN,
            ..Default::default()
        },
        CannyParams {
            sigma: -1.0,
            ..Default::default()
        },
        CannyParams {
            low: 6.0,
            high: 5.0,
            ..Default::default()
        },
        CannyParams {
            high: f32::INFINITY,
            ..Default::default()
        },
        CannyParams::relative(1.0, 1.5, 0.4),
        CannyParams::relative(1.0, 0.9, 0.0),
    ] {
        assert!(
            matches!(canny(&img, &p), Err(EdgeError::InvalidParams(_))),
            "{p:?}"
        );
    }
}

#[test]
fn random_noise_never_gives_nan_and_chains_are_connected() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let img = GrayImage::from_fn(97, 61, |_, _| Luma([rng.random::<u8>()]));
    for p in [
        CannyParams::default(),
        CannyParams {
            sigma: 0.0,
            ..Default::default()
        },
    ] {
        let e = canny(&img, &p).unwrap();
        assert!(!e.chains.is_empty());
        for c in &e.chains {
            assert!(c.len() >= p.min_chain_points);
            for w in c.points.windows(2) {
                // 8-connected pixels, sub-pixel offsets ≤ 0.5 each.
                assert!((w[0].x - w[1].x).abs() <= 2.0 && (w[0].y - w[1].y).abs() <= 2.0);
            }
            for q in &c.points {
                assert!(q.x.is_finite() && q.y.is_finite() && q.gx.is_finite() && q.gy.is_finite());
            }
        }
    }
}

#[test]
fn dim_and_low_contrast_edges_are_found() {
    // A dim scene (contrast 25) and a low-contrast one (contrast 15) with noise.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (bg, fg) in [(10.0, 35.0), (120.0, 135.0)] {
        let mut img = render(80, 72, bg, fg, |x, y| (x - 40.2).hypot(y - 35.6) <= 18.0);
        for p in img.pixels_mut() {
            let n = (rng.random::<f32>() - 0.5) * 4.0;
            p.0[0] = (f32::from(p.0[0]) + n).round().clamp(0.0, 255.0) as u8;
        }
        let e = canny(&img, &CannyParams::default()).unwrap();
        let big: Vec<_> = e.chains.iter().filter(|c| c.len() > 20).collect();
        assert_eq!(big.len(), 1, "bg {bg} fg {fg}: {} long chains", big.len());
        assert!(big[0].len() > 100);
    }
}

#[test]
fn relative_thresholds_find_the_disk() {
    let img = render(80, 72, 60.0, 80.0, |x, y| {
        (x - 40.2).hypot(y - 35.6) <= 18.0
    });
    let e = canny(&img, &CannyParams::relative(1.0, 0.95, 0.4)).unwrap();
    assert_eq!(e.chains.len(), 1);
    assert!(e.thresholds_used.1 > RELATIVE_MIN_HIGH);
}

#[test]
fn colour_edges_use_max_channel() {
    // Red vs green of similar luminance-ish: a luminance edge would be weak.
    let img = RgbImage::from_fn(40, 30, |x, _| {
        if x < 20 {
            Rgb([150, 60, 90])
        } else {
            Rgb([60, 120, 90])
        }
    });
    let e = canny_rgb(&img, &CannyParams::default()).unwrap();
    assert_eq!(e.chains.len(), 1);
    for p in all_points(&e) {
        assert!((p.x - 19.5).abs() < 0.05);
    }
}

#[test]
fn edge_map_finds_nearest_with_direction() {
    let (cx, cy, r) = (38.4f32, 35.7f32, 20.3f32);
    let (e, _) = disk_errors(cx, cy, r, 0.0, 0);
    let map = e.edge_map();
    // A point on the circle, normal along +x.
    let (p, d) = map.nearest(cx + r, cy, 1.0).unwrap();
    assert!(d < 0.6 && (p.x - (cx + r)).abs() < 0.3);
    assert!(map
        .nearest_along_normal(cx + r, cy, 1.0, 0.0, 1.0, 0.2)
        .is_some());
    assert!(map
        .nearest_along_normal(cx + r, cy, 0.0, 1.0, 1.0, 0.2)
        .is_none());
    assert!(map.nearest(cx, cy, 3.0).is_none());
    assert!(map.nearest(f32::NAN, cy, 3.0).is_none());
    let field = GradientField::from_gray(&render(20, 20, 0.0, 100.0, |x, _| x > 9.5), 1.0).unwrap();
    let g = field.at(9.5, 10.0).unwrap();
    assert!(g[0] > 30.0 && g[1].abs() < 1e-3);
    assert!(field.at(-1.0, 3.0).is_none());
}

/// Edge accuracy on the simulator's scenes against exact ground truth.
///
/// For every fully visible projected circle (hole or rim): the median
/// distance of the edge points near it (Sampson distance < 1.5 px) to the
/// true ellipse, and the fraction of its perimeter with an edge point within
/// 1 px. For every fully visible line ≥ 15 px: the median perpendicular
/// distance of the edge points near its middle 80 %. Figures are printed
/// (`-- --nocapture`); the asserts guard against regressions.
#[test]
fn sim_scene_accuracy() {
    use fuzzyvision_sim::{render_scene, scene::Light, Scene};
    for light in Light::ALL {
        let mut scene = Scene::preset("scene1", 7).unwrap();
        scene.light = light;
        let out = render_scene(&scene).unwrap();
        let e = canny_rgb(&out.image, &CannyParams::default()).unwrap();
        let map = e.edge_map();
        let (mut circle_d, mut coverage, mut line_d) = (Vec::new(), Vec::new(), Vec::new());
        for inst in &out.truth.instances {
            for c in inst.circles.iter().filter(|c| c.visible_arc_deg >= 359.9) {
                let k = c.conic;
                let sampson = |x: f64, y: f64| {
                    let v = [x, y, 1.0];
                    let cv: Vec<f64> = (0..3)
                        .map(|r| (0..3).map(|j| k[3 * r + j] * v[j]).sum())
                        .collect();
                    let q: f64 = (0..3).map(|r| v[r] * cv[r]).sum();
                    q.abs() / (2.0 * cv[0].hypot(cv[1])).max(1e-12)
                };
                let [a, b] = c.semi_axes_px;
                let (sa, ca) = c.angle_deg.to_radians().sin_cos();
                let mut covered = 0;
                for s in 0..360 {
                    let t = f64::from(s).to_radians();
                    let (u, v) = (a * t.cos(), b * t.sin());
                    let x = c.centre_px[0] + ca * u - sa * v;
                    let y = c.centre_px[1] + sa * u + ca * v;
                    if let Some((p, _)) = map.nearest(x as f32, y as f32, 2.0) {
                        if sampson(f64::from(p.x), f64::from(p.y)) < 1.0 {
                            covered += 1;
                        }
                    }
                }
                coverage.push(f64::from(covered) / 360.0);
                for p in e.chains.iter().flat_map(|ch| ch.points.iter()) {
                    let d = sampson(f64::from(p.x), f64::from(p.y));
                    if d < 1.5 {
                        circle_d.push(d as f32);
                    }
                }
            }
            for l in inst
                .lines
                .iter()
                .filter(|l| l.length_px >= 15.0 && l.visible_length_px >= 0.999 * l.length_px)
            {
                let (p0, p1) = (l.p0_px, l.p1_px);
                let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
                let len = dx.hypot(dy);
                let (tx, ty) = (dx / len, dy / len);
                for p in e.chains.iter().flat_map(|ch| ch.points.iter()) {
                    let (rx, ry) = (f64::from(p.x) - p0[0], f64::from(p.y) - p0[1]);
                    let along = rx * tx + ry * ty;
                    let across = (rx * ty - ry * tx).abs();
                    if along > 0.1 * len && along < 0.9 * len && across < 1.5 {
                        line_d.push(across as f32);
                    }
                }
            }
        }
        assert!(!circle_d.is_empty() && !line_d.is_empty() && !coverage.is_empty());
        let pct = |mut v: Vec<f32>, q: f32| {
            v.sort_by(|a, b| a.partial_cmp(b).unwrap());
            v[((v.len() - 1) as f32 * q) as usize]
        };
        let cov_mean = coverage.iter().sum::<f64>() / coverage.len() as f64;
        let (cm, c90) = (pct(circle_d.clone(), 0.5), pct(circle_d.clone(), 0.9));
        let (lm, l90) = (pct(line_d.clone(), 0.5), pct(line_d.clone(), 0.9));
        eprintln!(
            "scene1 {:8} canny_rgb: circles {} (coverage {:.3}), edge->ellipse median {cm:.3} px, p90 {c90:.3}; \
             lines: edge->line median {lm:.3} px, p90 {l90:.3} ({} points)",
            light.name(),
            coverage.len(),
            cov_mean,
            line_d.len()
        );
        // Guards against regressions. In dim light, part of a hole's rim is
        // in hard shadow or next to the visible inner wall (a second edge
        // ~1 px away), so coverage within 1 px of the true top-face circle
        // drops for physical reasons; the bounds say so.
        let (max_median, min_cov) = match light {
            Light::Optimal => (0.15, 0.95),
            _ => (0.25, 0.75),
        };
        assert!(cm < max_median, "circle median {cm}");
        assert!(lm < max_median, "line median {lm}");
        assert!(cov_mean > min_cov, "circle coverage {cov_mean}");
    }
}

#[test]
fn random_small_and_odd_images_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for _ in 0..300 {
        let w = rng.random_range(0..12u32);
        let h = rng.random_range(0..12u32);
        let kind = rng.random_range(0..3);
        let img = GrayImage::from_fn(w, h, |_, _| {
            Luma([match kind {
                0 => rng.random::<u8>(),
                1 => [0u8, 255][rng.random_range(0..2)],
                _ => 100,
            }])
        });
        let sigma = [0.0f32, 0.5, 1.0, 2.5][rng.random_range(0..4)];
        let params = if rng.random::<bool>() {
            CannyParams {
                sigma,
                ..Default::default()
            }
        } else {
            CannyParams::relative(sigma, 0.8, 0.5)
        };
        let e = canny(&img, &params).unwrap();
        let rgb = image::DynamicImage::ImageLuma8(img.clone()).to_rgb8();
        let e_rgb = canny_rgb(&rgb, &params).unwrap();
        // Grey input as RGB: max channel response = the grey gradient.
        assert_eq!(e.chains, e_rgb.chains);
        for p in all_points(&e) {
            assert!(p.x >= 0.0 && p.y >= 0.0 && p.x <= w as f32 && p.y <= h as f32);
            assert!(p.gx.is_finite() && p.gy.is_finite());
        }
        let f = GradientField::from_gray(&img, sigma).unwrap();
        let _ = f.at(0.0, 0.0);
        let _ = f.at(w as f32 - 1.0, h as f32 - 1.0);
        if w > 0 && h > 0 {
            assert!(f.mag.iter().all(|m| m.is_finite()));
            let _ = e.edge_map().nearest(w as f32 / 2.0, h as f32 / 2.0, 3.0);
        }
    }
}

/// Points of `e` within `tol` of the line `y = y0 + slope·x`, per chain.
fn chain_points_on_line(e: &Edges, y0: f32, slope: f32, tol: f32) -> Vec<usize> {
    e.chains
        .iter()
        .map(|c| {
            c.points
                .iter()
                .filter(|p| (p.y - (y0 + slope * p.x)).abs() < tol)
                .count()
        })
        .collect()
}

#[test]
fn contour_continues_across_a_polarity_flip() {
    // Colour edge at y = 30.5: the red contrast across it goes from +100
    // (left) to −100 (right), the green contrast is +60 throughout, so the
    // max-channel gradient points up on the left and down on the right.
    let img = RgbImage::from_fn(120, 60, |x, y| {
        if y <= 30 {
            let r = 200.0 - 200.0 * x as f32 / 119.0;
            Rgb([r.round() as u8, 160, 100])
        } else {
            Rgb([100, 100, 100])
        }
    });
    let e = canny_rgb(&img, &CannyParams::default()).unwrap();
    let flips = e
        .chains
        .iter()
        .flat_map(|c| c.points.windows(2))
        .filter(|w| w[0].gy * w[1].gy < 0.0)
        .count();
    assert!(flips >= 1, "the test image should flip polarity");
    let best = chain_points_on_line(&e, 30.5, 0.0, 0.6)
        .into_iter()
        .max()
        .unwrap_or(0);
    assert!(best >= 110, "longest chain on the edge has {best} points");
}
