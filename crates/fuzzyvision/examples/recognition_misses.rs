//! Why an instance got no hypothesis: for every relevant instance
//! (≥ 50 % visible) that no hypothesis of its part came near, the image
//! features lying on its visible contours, the configurations measured on
//! them and the best credibility any of the part's subrules gave each.
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example recognition_misses -- M.json 20 [first seed]
//! ```

use fuzzyvision::fuzzy::Inference;
use fuzzyvision::recognition::configurations::{
    group, group_two_lines, reorder_invariants, Configuration,
};
use fuzzyvision::recognition::{ModelBase, Primitives, RecognitionParams, Recognizer};
use fuzzyvision_sim::{render_scene, InstanceTruth, Scene};

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Distance from `p` to the segment `a`–`b`.
fn seg_dist(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * dx, a[1] + t * dy])
}

/// Which truth line / circle of `inst` each image line / conic lies on.
fn label(inst: &InstanceTruth, prims: &Primitives) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let lines = prims
        .lines
        .iter()
        .map(|l| {
            inst.lines.iter().position(|t| {
                seg_dist(t.p0_px, t.p1_px, l.p0) < 2.5 && seg_dist(t.p0_px, t.p1_px, l.p1) < 2.5
            })
        })
        .collect();
    let conics = prims
        .conics
        .iter()
        .map(|c| {
            inst.circles.iter().position(|t| {
                dist(t.centre_px, c.ellipse.center) < 2.0
                    && (c.size() / (t.semi_axes_px[0] * t.semi_axes_px[1]).sqrt() - 1.0).abs()
                        < 0.35
            })
        })
        .collect();
    (lines, conics)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model_path = args.first().map(|s| s.as_str()).unwrap_or("/tmp/m.json");
    let per_kind: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let seed0: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let mb = match ModelBase::load(std::path::Path::new(model_path)) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("recognition_misses: {e}");
            std::process::exit(2);
        }
    };
    let known: Vec<String> = mb.parts.iter().map(|p| p.name.clone()).collect();
    let rec = Recognizer::new(mb.clone());
    let params = RecognitionParams {
        trace: true,
        keep_intermediate: true,
        ..RecognitionParams::default()
    };
    for (k, kind) in ["scene1", "scene2", "scene3"].iter().enumerate() {
        let mut names: Vec<(String, u64)> = vec![(kind.to_string(), 1)];
        for s in 0..per_kind {
            names.push((format!("random{}", k + 1), seed0 + s));
        }
        for (n, seed) in &names {
            let r = render_scene(&Scene::preset(n, *seed).expect("preset")).expect("render");
            let out = rec.recognize(&r.image, &params).expect("recognize");
            let trace = out.trace.as_ref().expect("traced");
            let edges = out.edges.as_ref().expect("kept");
            let mut prims = Primitives::from_features(out.features.as_ref().expect("kept"));
            prims.complete_concentric(edges, params.grouping.concentric_max_ratio);
            let mut measured = group(&prims, &params.grouping);
            let all: Vec<usize> = (0..prims.conics.len()).collect();
            measured.extend(group_two_lines(&prims, &all, &params.grouping));
            for inst in &r.truth.instances {
                if !(inst.known && known.contains(&inst.part) && inst.visible_fraction >= 0.5) {
                    continue;
                }
                let hyp = trace.hypotheses.iter().any(|h| {
                    h.part == inst.part
                        && !h.center[0].is_nan()
                        && dist(h.center, inst.centre_px) <= 30.0
                });
                let found = out
                    .detections
                    .iter()
                    .any(|d| d.part == inst.part && dist(d.center, inst.centre_px) <= 15.0);
                if hyp || found {
                    continue;
                }
                println!(
                    "{kind} {n} {seed}: {} at [{:.0}, {:.0}] visible {:.2}",
                    inst.part, inst.centre_px[0], inst.centre_px[1], inst.visible_fraction
                );
                let vis_l: Vec<String> = inst
                    .lines
                    .iter()
                    .map(|l| format!("{:.0}/{:.0}", l.visible_length_px, l.length_px))
                    .collect();
                let vis_c: Vec<String> = inst
                    .circles
                    .iter()
                    .map(|c| {
                        format!(
                            "{}{:.1}:{:.0}°",
                            if c.hole { "h" } else { "o" },
                            (c.semi_axes_px[0] * c.semi_axes_px[1]).sqrt(),
                            c.visible_arc_deg
                        )
                    })
                    .collect();
                println!("   truth lines {}", vis_l.join(" "));
                println!("   truth circles {}", vis_c.join(" "));
                let (ll, cl) = label(inst, &prims);
                let fl: Vec<String> = ll
                    .iter()
                    .enumerate()
                    .filter_map(|(i, t)| {
                        t.map(|t| format!("L{i}=t{t}({:.0})", prims.lines[i].length))
                    })
                    .collect();
                let fc: Vec<String> = cl
                    .iter()
                    .enumerate()
                    .filter_map(|(i, t)| {
                        t.map(|t| {
                            let tc = &inst.circles[t];
                            format!(
                                "C{i}=t{t}(size {:.2} of truth)",
                                prims.conics[i].size()
                                    / (tc.semi_axes_px[0] * tc.semi_axes_px[1]).sqrt()
                            )
                        })
                    })
                    .collect();
                println!("   image lines {}", fl.join(" "));
                println!("   image conics {}", fc.join(" "));
                let part = mb.part(&inst.part).expect("known");
                for m in &measured {
                    let on = match m.configuration {
                        Configuration::ConicThreeLines { conic, lines } => {
                            cl[conic].is_some() && lines.iter().all(|&l| ll[l].is_some())
                        }
                        Configuration::ConicTwoLines { conic, lines } => {
                            cl[conic].is_some() && lines.iter().all(|&l| ll[l].is_some())
                        }
                        Configuration::ConicPair { conics } => {
                            conics.iter().all(|&c| cl[c].is_some())
                        }
                    };
                    if !on {
                        continue;
                    }
                    let kind = m.configuration.kind();
                    let nn = kind.invariant_count();
                    let mut best = (0.0f64, usize::MAX);
                    for (ci, mc) in part.configurations.iter().enumerate() {
                        if mc.configuration.kind() != kind {
                            continue;
                        }
                        for o in 0..kind.orders() {
                            let inv = reorder_invariants(kind, &m.invariants, o);
                            let mu = mc.rule.evaluate_prefix(&inv[..nn], Inference::Fuzzy);
                            if mu > best.0 {
                                best = (mu, ci);
                            }
                        }
                    }
                    println!(
                        "   {:?} inv {:.3?} best mu {:.3} (rule {})",
                        m.configuration,
                        m.invariants,
                        best.0,
                        if best.1 == usize::MAX {
                            -1
                        } else {
                            best.1 as i64
                        }
                    );
                }
            }
        }
    }
}
