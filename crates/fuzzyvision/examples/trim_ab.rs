//! Is a recognition change of `FeatureParams::trim_bent_line_ends` at one
//! instance the model's doing or the scene's? Recognises one simulated scene
//! with two model bases (learned with the trim off and on) × the scene's
//! features extracted with the trim off and on, and says for each of the
//! four whether the instance of PART near X,Y was detected (score,
//! credibility); `HYP=1` lists the traced hypotheses of that part within
//! 80 px (credibility, centre, score, outcome, in verification order), where
//! a reordering of near-equal credibilities shows, and its candidates
//! (index in the trace, for `fp_view`; score before → after conflict
//! resolution). Last, the line features
//! within RADIUS (default 60) px of X,Y that the trim changes in the scene.
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example trim_ab -- OFF.json ON.json KIND SEED PART X Y [RADIUS]
//! ```
//! `KIND SEED` as `Scene::preset` takes them (`scene3 1`, `random1 5018`).
use fuzzyvision::features::{extract, FeatureParams, LineFeature};
use fuzzyvision::recognition::{ModelBase, RecognitionParams, Recognizer};
use fuzzyvision_sim::{render_scene, Scene};

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// A line as printed; equal strings are taken as the same line.
fn describe(l: &LineFeature) -> String {
    format!(
        "({:.1},{:.1})-({:.1},{:.1}) {} points, rms {:.3} px, direction {:.2}°",
        l.p0[0],
        l.p0[1],
        l.p1[0],
        l.p1[1],
        l.support.len(),
        l.residual_px,
        (l.p1[1] - l.p0[1]).atan2(l.p1[0] - l.p0[0]).to_degrees()
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 7 {
        eprintln!("usage: trim_ab OFF.json ON.json KIND SEED PART X Y [RADIUS]");
        std::process::exit(2);
    }
    let models = [
        (
            "model trim off",
            ModelBase::load(std::path::Path::new(&a[0]))?,
        ),
        (
            "model trim on ",
            ModelBase::load(std::path::Path::new(&a[1]))?,
        ),
    ];
    let seed: u64 = a[3].parse()?;
    let part = &a[4];
    let at = [a[5].parse::<f64>()?, a[6].parse::<f64>()?];
    let radius: f64 = a.get(7).map(|s| s.parse()).transpose()?.unwrap_or(60.0);
    let r = render_scene(&Scene::preset(&a[2], seed)?)?;
    let hyp = std::env::var_os("HYP").is_some();
    for (name, model) in &models {
        let rec = Recognizer::new(model.clone());
        for trim in [false, true] {
            let mut params = RecognitionParams {
                trace: hyp,
                ..Default::default()
            };
            params.features.trim_bent_line_ends = trim;
            let out = rec.recognize(&r.image, &params)?;
            let found = out
                .detections
                .iter()
                .find(|d| &d.part == part && dist(d.center, at) <= 15.0);
            println!(
                "{name}, scene trim {}: {}",
                if trim { "on " } else { "off" },
                found.map_or("missed".to_string(), |d| format!(
                    "found, score {:.3}, credibility {:.3}, at [{:.1}, {:.1}]",
                    d.score, d.credibility, d.center[0], d.center[1]
                ))
            );
            for h in out.trace.iter().flat_map(|t| &t.hypotheses) {
                if &h.part == part && dist(h.center, at) < 80.0 {
                    println!(
                        "    credibility {:.3} at [{:.0}, {:.0}] score {:.3} {:?}",
                        h.credibility, h.center[0], h.center[1], h.score, h.outcome
                    );
                }
            }
            let cands = out.trace.iter().flat_map(|t| &t.candidates).enumerate();
            for (i, c) in cands {
                if &c.part == part && dist(c.center, at) < 80.0 {
                    println!(
                        "    candidate {i} at [{:.0}, {:.0}] score {:.3} -> {:.3}{}",
                        c.center[0],
                        c.center[1],
                        c.score,
                        c.rescored,
                        if c.accepted { " accepted" } else { "" }
                    );
                }
            }
        }
    }
    let lines: Vec<Vec<LineFeature>> = [false, true]
        .into_iter()
        .map(|trim| {
            let p = FeatureParams {
                trim_bent_line_ends: trim,
                ..Default::default()
            };
            extract(&r.image, &p).map(|(_, f)| f.lines)
        })
        .collect::<Result<_, _>>()?;
    for (i, name) in ["trim off only", "trim on only"].into_iter().enumerate() {
        let other: Vec<String> = lines[1 - i].iter().map(describe).collect();
        for l in &lines[i] {
            let d = describe(l);
            if (dist(l.p0, at) < radius || dist(l.p1, at) < radius) && !other.contains(&d) {
                println!("{name}: {d}");
            }
        }
    }
    Ok(())
}
