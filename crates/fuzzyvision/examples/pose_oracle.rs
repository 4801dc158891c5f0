//! Is a miss the pose's fault or the evidence's? For every instance (≥ 50 %
//! visible) the recogniser misses: the verification score at its true pose
//! (the ground truth composed with the learned model's frame, found once
//! per part from a clean view of it alone), the score after refinement from
//! there and how far that moved the outline, and the verified hypotheses of
//! the part near it, closest pose first (outline error, score — a score
//! printed as 0.45 is the early-exit bound of a rejected one), and the
//! candidates there (score before → after conflict resolution, `A` accepted).
//! A true-pose score above the acceptance threshold with no hypothesis close
//! to it means the pose estimation lost the instance, not the evidence.
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example pose_oracle -- M.json 20 [first seed] [random1|random2|random3]
//! ```
//! `ALL=1` lists found instances too, `ONLY=SEED` one scene.
use fuzzyvision::recognition::{ModelBase, RecognitionParams, Recognizer};
use fuzzyvision_sim::{render_scene, Instance, Scene, TablePose};
use nalgebra::Matrix3;

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
fn m3(h: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::from_row_slice(h)
}
fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let v = h * nalgebra::Vector3::new(p[0], p[1], 1.0);
    [v[0] / v[2], v[1] / v[2]]
}
fn row(h: &Matrix3<f64>) -> [f64; 9] {
    let mut o = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            o[3 * r + c] = h[(r, c)] / h[(2, 2)];
        }
    }
    o
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = a.first() else {
        eprintln!("usage: pose_oracle M.json [N] [FIRST_SEED] [KIND]");
        std::process::exit(2);
    };
    let mb = match ModelBase::load(std::path::Path::new(path)) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("pose_oracle: {e}");
            std::process::exit(2);
        }
    };
    let n: u64 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let seed0: u64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let kind = a.get(3).map(|s| s.as_str()).unwrap_or("random2");
    let rec = Recognizer::new(mb.clone());
    let params = RecognitionParams::default();
    // mm_from_learned per part, from a clean top view
    let mut frames = std::collections::HashMap::new();
    for p in &mb.parts {
        let mut s = Scene::empty(1);
        let Ok(inst) = Instance::new(&p.name, TablePose::new(5.0, -3.0, 20.0)) else {
            eprintln!("{}: not a catalogue part, skipped", p.name);
            continue;
        };
        s.instances.push(inst);
        let r = render_scene(&s).expect("render");
        let out = rec.recognize(&r.image, &params).expect("recognize");
        let Some(d) = out.detections.iter().find(|d| d.part == p.name) else {
            eprintln!("{}: not found alone", p.name);
            continue;
        };
        let t = m3(&r.truth.instances[0].image_from_model);
        let m = t.try_inverse().expect("a view of the part") * m3(&d.homography);
        frames.insert(p.name.clone(), (m, p.outline.clone()));
    }
    let tp = RecognitionParams {
        trace: true,
        ..Default::default()
    };
    for s in 0..=n {
        let (name, seed) = if s == 0 {
            (kind.replace("random", "scene"), 1)
        } else {
            (kind.to_string(), seed0 + s - 1)
        };
        if let Ok(only) = std::env::var("ONLY") {
            if only.parse::<u64>().ok() != Some(seed) || s == 0 {
                continue;
            }
        }
        let scene = match Scene::preset(&name, seed) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("pose_oracle: {e}");
                std::process::exit(2);
            }
        };
        let r = render_scene(&scene).expect("render");
        let out = rec.recognize(&r.image, &tp).expect("recognize");
        let tr = out.trace.as_ref().expect("traced");
        for inst in &r.truth.instances {
            if inst.visible_fraction < 0.5 || !frames.contains_key(&inst.part) {
                continue;
            }
            if std::env::var_os("ALL").is_none()
                && out
                    .detections
                    .iter()
                    .any(|d| d.part == inst.part && dist(d.center, inst.centre_px) <= 15.0)
            {
                continue;
            }
            let (m, outline) = &frames[&inst.part];
            let ht = m3(&inst.image_from_model) * m;
            let err = |h: &Matrix3<f64>| {
                outline
                    .iter()
                    .map(|&p| dist(apply(h, p), apply(&ht, p)))
                    .fold(0.0, f64::max)
            };
            let (st, sr, hr) = rec
                .score_pose(&r.image, &params, &inst.part, row(&ht))
                .expect("score")
                .expect("a known part and a regular pose");
            let mut near: Vec<(f64, f64)> = tr
                .hypotheses
                .iter()
                .filter(|h| {
                    h.part == inst.part
                        && h.homography.is_some()
                        && dist(h.center, inst.centre_px) < 60.0
                })
                .filter_map(|h| Some((err(&m3(&h.homography?)), h.score)))
                .collect();
            near.sort_by(|x, y| x.0.total_cmp(&y.0));
            let nh = near.len();
            near.truncate(4);
            let cands: Vec<String> = tr
                .candidates
                .iter()
                .filter(|c| c.part == inst.part && dist(c.center, inst.centre_px) < 30.0)
                .map(|c| {
                    format!(
                        "{:.2}->{:.2}{}",
                        c.score,
                        c.rescored,
                        if c.accepted { "A" } else { "" }
                    )
                })
                .collect();
            println!(
                "{name} {seed} {} at [{:.0},{:.0}] vis {:.2}: truth {:.2} refined-from-truth {:.2} (err {:.1}px); {nh} hyps, closest (err, score) {}; cands {:?}",
                inst.part,
                inst.centre_px[0],
                inst.centre_px[1],
                inst.visible_fraction,
                st,
                sr,
                err(&m3(&hr)),
                near.iter()
                    .map(|(e, s)| format!("({e:.1}, {s:.2})"))
                    .collect::<Vec<_>>()
                    .join(" "),
                cands
            );
        }
    }
}
