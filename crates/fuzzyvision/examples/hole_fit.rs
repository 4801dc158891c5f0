//! How well the recogniser's conics fit the holes: fitted against true hole
//! size and centre on the recognition bench's scenes.
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example hole_fit -- [N_PER_KIND] [FIRST_SEED] [--list]
//! ```
//!
//! Scenes as in `recognition_bench`: per kind the preset (seed 1) and
//! `N_PER_KIND` (default 20) random scenes from `FIRST_SEED` (default 1000).
//! Holes counted: top-face holes of instances ≥ 50 % visible whose circle
//! shows over ≥ 270° (so a hole cut by an occluder is not taken for a
//! narrowed one). For each, the conic of the recogniser's primitives
//! (features; features and concentric completion, the pipeline of session
//! 5; features and hole refinement; refinement then concentric completion,
//! the recogniser's pipeline) with its centre within `0.5·b + 1` px of the true centre (b the
//! true semi-minor axis) and its size `√(ab)` nearest the true one (within a
//! factor 1.5) is the hole's fit. A fit is *narrowed* when its size is below
//! 93 % of the true size, *eccentric* when its axis ratio `b/a` differs from
//! the true one by more than 0.1. `--list` prints every narrowed or
//! eccentric hole of the last stage; `--crops DIR` writes each of them as
//! a PNG (×8: the image, edge points blue, the true ellipse green, the
//! features-stage fit red, the last stage's fit yellow).

use fuzzyvision::edges::canny_rgb;
use fuzzyvision::features::{extract_from_edges, FeatureParams};
use fuzzyvision::recognition::{GroupingParams, Primitives};
use fuzzyvision_sim::{render_scene, Scene};

const MIN_VISIBLE: f64 = 0.5;
const MIN_ARC_DEG: f64 = 270.0;
const NARROW: f64 = 0.93;
const ECCENTRIC: f64 = 0.1;

#[derive(Default)]
struct Stage {
    holes: usize,
    found: usize,
    narrowed: usize,
    eccentric: usize,
    ratio: Vec<f64>,
    centre_err: Vec<f64>,
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// The fit of one true hole among `prims`: (size ratio, centre error, axis-ratio difference).
fn fit_of(prims: &Primitives, c: [f64; 2], axes: [f64; 2]) -> Option<(f64, f64, f64)> {
    let size = (axes[0] * axes[1]).sqrt();
    prims
        .conics
        .iter()
        .filter_map(|k| {
            let e = &k.ellipse;
            let d = (e.center[0] - c[0]).hypot(e.center[1] - c[1]);
            let r = (e.semi_axes[0] * e.semi_axes[1]).sqrt() / size;
            (d <= 0.5 * axes[1] + 1.0 && r.ln().abs() <= 1.5f64.ln()).then_some((
                r,
                d,
                (e.semi_axes[1] / e.semi_axes[0] - axes[1] / axes[0]).abs(),
            ))
        })
        .min_by(|x, y| x.0.ln().abs().total_cmp(&y.0.ln().abs()))
}

/// The conic of `prims` nearest (centre, then size) to the true hole, if any.
fn nearest<'a>(
    prims: &'a Primitives,
    c: &fuzzyvision_sim::CircleTruth,
) -> Option<&'a fuzzyvision::geometry::Ellipse> {
    let size = (c.semi_axes_px[0] * c.semi_axes_px[1]).sqrt();
    prims
        .conics
        .iter()
        .map(|k| &k.ellipse)
        .filter(|e| {
            let d = (e.center[0] - c.centre_px[0]).hypot(e.center[1] - c.centre_px[1]);
            let r = (e.semi_axes[0] * e.semi_axes[1]).sqrt() / size;
            d <= 0.5 * c.semi_axes_px[1] + 1.0 && r.ln().abs() <= 1.5f64.ln()
        })
        .min_by(|x, y| {
            let r = |e: &fuzzyvision::geometry::Ellipse| {
                ((e.semi_axes[0] * e.semi_axes[1]).sqrt() / size).ln().abs()
            };
            r(x).total_cmp(&r(y))
        })
}

/// A ×8 crop around a hole (see the module docs).
fn write_crop(
    path: &std::path::Path,
    img: &image::RgbImage,
    edges: &fuzzyvision::edges::Edges,
    c: &fuzzyvision_sim::CircleTruth,
    first: &Primitives,
    last: &Primitives,
) {
    const Z: f64 = 8.0;
    let half = (c.semi_axes_px[0] * 2.2).ceil();
    let (x0, y0) = (c.centre_px[0] - half, c.centre_px[1] - half);
    let n = (2.0 * half * Z) as u32;
    let mut out = image::RgbImage::from_fn(n, n, |x, y| {
        let (u, v) = (x0 + x as f64 / Z, y0 + y as f64 / Z);
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 || u >= img.width() as f64 || v >= img.height() as f64 {
            image::Rgb([0, 0, 0])
        } else {
            *img.get_pixel(u as u32, v as u32)
        }
    });
    let mut put = |x: f64, y: f64, col: [u8; 3]| {
        let (px, py) = ((x - x0 + 0.5) * Z, (y - y0 + 0.5) * Z);
        if px >= 0.0 && py >= 0.0 && (px as u32) < n && (py as u32) < n {
            out.put_pixel(px as u32, py as u32, image::Rgb(col));
        }
    };
    for p in edges.chains.iter().flat_map(|ch| &ch.points) {
        let (x, y) = (p.x as f64, p.y as f64);
        if (x - c.centre_px[0]).abs() < half && (y - c.centre_px[1]).abs() < half {
            for d in [-1.0, 0.0, 1.0] {
                put(x + d / Z, y, [0, 0, 255]);
                put(x, y + d / Z, [0, 0, 255]);
            }
        }
    }
    let mut draw = |e: &fuzzyvision::geometry::Ellipse, col: [u8; 3]| {
        let (s, co) = e.angle_rad.sin_cos();
        for k in 0..720 {
            let t = (k as f64 * 0.5).to_radians();
            let (u, v) = (e.semi_axes[0] * t.cos(), e.semi_axes[1] * t.sin());
            put(
                e.center[0] + co * u - s * v,
                e.center[1] + s * u + co * v,
                col,
            );
        }
    };
    let truth = fuzzyvision::geometry::Ellipse::new(
        c.centre_px,
        c.semi_axes_px[0],
        c.semi_axes_px[1],
        c.angle_deg.to_radians(),
    )
    .expect("true ellipse");
    draw(&truth, [0, 255, 0]);
    if let Some(e) = nearest(first, c) {
        draw(e, [255, 0, 0]);
    }
    if let Some(e) = nearest(last, c) {
        draw(e, [255, 255, 0]);
    }
    out.save(path).expect("write crop");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let list = args.iter().any(|a| a == "--list");
    let crops: Option<std::path::PathBuf> = args
        .iter()
        .position(|a| a == "--crops")
        .and_then(|i| args.get(i + 1))
        .map(Into::into);
    let nums: Vec<u64> = args
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || args[i - 1] != "--crops")
        .filter_map(|(_, a)| a.parse().ok())
        .collect();
    let per_kind = nums.first().copied().unwrap_or(20);
    let seed0 = nums.get(1).copied().unwrap_or(1000);
    let fp = FeatureParams::default();
    let grouping = GroupingParams::default();
    let stage_names = ["features", "+concentric", "+refined", "+refined+conc"];
    let last = stage_names.len() - 1;
    println!(
        "holes ≥ {:.0} % visible instances, ≥ {MIN_ARC_DEG:.0}° of the circle shown; preset + {per_kind} random scenes per kind from seed {seed0}",
        100.0 * MIN_VISIBLE
    );
    for (k, kind) in ["scene1", "scene2", "scene3"].iter().enumerate() {
        let mut names: Vec<(String, u64)> = vec![(kind.to_string(), 1)];
        for s in 0..per_kind {
            names.push((format!("random{}", k + 1), seed0 + s));
        }
        let mut stages: Vec<Stage> = (0..stage_names.len()).map(|_| Stage::default()).collect();
        let mut per_part: std::collections::BTreeMap<String, [usize; 3]> = Default::default();
        // refined conics: [now fit a hole, broke a fit, neither]
        let mut replaced = [0usize; 3];
        for (name, seed) in &names {
            let scene = Scene::preset(name, *seed).expect("preset");
            let r = render_scene(&scene).expect("render");
            let edges = canny_rgb(&r.image, &fp.canny).expect("edges");
            let features = extract_from_edges(&edges, &fp).expect("features");
            let mut prims = vec![Primitives::from_features(&features)];
            let mut p = prims[0].clone();
            p.complete_concentric(&edges, grouping.concentric_max_ratio);
            prims.push(p);
            let mut p = prims[0].clone();
            p.refine_holes(&edges);
            prims.push(p.clone());
            p.complete_concentric(&edges, grouping.concentric_max_ratio);
            prims.push(p);
            let circles: Vec<&fuzzyvision_sim::CircleTruth> =
                r.truth.instances.iter().flat_map(|i| &i.circles).collect();
            // a conic within 7 % of a true circle (holes only if `holes`)
            let fits = |e: &fuzzyvision::geometry::Ellipse, holes: bool| {
                circles.iter().any(|c| {
                    (c.hole || !holes)
                        && (e.center[0] - c.centre_px[0]).hypot(e.center[1] - c.centre_px[1])
                            <= 0.15 * c.semi_axes_px[1] + 0.5
                        && ((e.semi_axes[0] * e.semi_axes[1]).sqrt()
                            / (c.semi_axes_px[0] * c.semi_axes_px[1]).sqrt())
                        .ln()
                        .abs()
                            <= 1.07f64.ln()
                })
            };
            for (old, new) in prims[0].conics.iter().zip(&prims[2].conics) {
                if old.ellipse != new.ellipse {
                    if fits(&new.ellipse, true) {
                        replaced[0] += 1;
                    } else if fits(&old.ellipse, false) {
                        replaced[1] += 1;
                        if list {
                            println!(
                                "  {name} seed {seed}: a conic fitting a true circle, {:.1?} {:.2?}, replaced with {:.1?} {:.2?}",
                                old.ellipse.center, old.ellipse.semi_axes,
                                new.ellipse.center, new.ellipse.semi_axes
                            );
                        }
                    } else {
                        replaced[2] += 1;
                    }
                }
            }
            for inst in &r.truth.instances {
                if inst.visible_fraction < MIN_VISIBLE {
                    continue;
                }
                for c in inst
                    .circles
                    .iter()
                    .filter(|c| c.hole && c.visible_arc_deg >= MIN_ARC_DEG)
                {
                    for (si, st) in stages.iter_mut().enumerate() {
                        st.holes += 1;
                        let Some((ratio, d, ecc)) = fit_of(&prims[si], c.centre_px, c.semi_axes_px)
                        else {
                            continue;
                        };
                        st.found += 1;
                        st.ratio.push(ratio);
                        st.centre_err.push(d);
                        let narrowed = ratio < NARROW;
                        st.narrowed += usize::from(narrowed);
                        st.eccentric += usize::from(ecc > ECCENTRIC);
                        if si == last {
                            let e = per_part.entry(inst.part.clone()).or_default();
                            e[0] += 1;
                            e[1] += usize::from(narrowed);
                            e[2] += usize::from(ecc > ECCENTRIC);
                            if let (Some(dir), true) = (&crops, narrowed || ecc > ECCENTRIC) {
                                let path = dir.join(format!(
                                    "{name}_{seed}_{}_{}_{:.0}_{:.0}.png",
                                    inst.part, inst.index, c.centre_px[0], c.centre_px[1]
                                ));
                                write_crop(&path, &r.image, &edges, c, &prims[0], &prims[si]);
                            }
                            if list && (narrowed || ecc > ECCENTRIC) {
                                println!(
                                    "  {name} seed {seed}: {} #{} hole at ({:.1}, {:.1}) true {:.2}×{:.2} px: size ×{ratio:.3}, centre off {d:.2} px, b/a off {ecc:.3}",
                                    inst.part, inst.index, c.centre_px[0], c.centre_px[1],
                                    c.semi_axes_px[0], c.semi_axes_px[1]
                                );
                            }
                        }
                    }
                }
            }
        }
        println!(
            "{kind:7} refinement replaced {} conics: {} now fit a true hole (7 %), {} fitted a true circle before and no longer, {} fit none before or after",
            replaced[0] + replaced[1] + replaced[2],
            replaced[0],
            replaced[1],
            replaced[2]
        );
        for (st, sn) in stages.iter().zip(stage_names) {
            println!(
                "{kind:7} {sn:12} holes {}  fitted {}  narrowed {} ({:.1} %)  eccentric {}  size ratio median {:.3}  centre error median {:.2} px",
                st.holes,
                st.found,
                st.narrowed,
                100.0 * st.narrowed as f64 / st.found.max(1) as f64,
                st.eccentric,
                median(&st.ratio),
                median(&st.centre_err)
            );
        }
        let parts: Vec<String> = per_part
            .iter()
            .map(|(p, n)| format!("{p} {}/{}/{}", n[0], n[1], n[2]))
            .collect();
        println!(
            "{kind:7} per part (fitted/narrowed/eccentric, last stage): {}",
            parts.join(", ")
        );
    }
}
