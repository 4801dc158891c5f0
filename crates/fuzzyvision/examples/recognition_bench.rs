//! Recognition benchmark: recall / precision per scene kind against the
//! simulator's ground truth, fuzzy vs crisp, with and without colour, the
//! slat5/slat7 confusion, unknown parts reported as known, and time per stage.
//!
//! ```sh
//! cargo run --release -p fuzzyvision-cli -- learn-catalogue --model /tmp/m.json
//! cargo run --release -p fuzzyvision --example recognition_bench -- /tmp/m.json 20
//! ```
//!
//! Arguments: model base path, random scenes per kind (default 20), first
//! seed (default 1000; use another range, e.g. 5000, as a held-out check),
//! `--quick` (only the default configuration, no batch run). Each kind
//! is its preset (scene1/2/3, seed 1) plus `random{k}` scenes with seeds
//! from the first seed on. Misses are broken down by cause (no hypothesis,
//! rejected in verification, lost in conflict resolution, …) and false
//! detections by what they lay on. An instance counts for recall when at least 50 % of it is
//! visible; a detection is correct when a truth instance of the same part
//! has its centre within 15 px. Per configuration: hypotheses per image and
//! how many of them were verified (the rest were duplicates of an instance
//! verified already or had no plausible pose), the median time per image —
//! wall clock, and the thread's CPU time, which a loaded machine does not
//! inflate — and the mean wall time per stage.
//!
//! `VERBOSE=1` in the environment lists every miss (with its cause) and
//! every false detection (score, credibility, the pose's anisotropy and
//! squeeze axis at its centre, what it lay on) and every detection declined
//! as ambiguous (with its rival, each right or wrong) per scene on stderr;
//! `VERBOSE_TP=1` also lists each correct detection's score, credibility,
//! anisotropy and axis, to see whether the two overlap there. Detections declined
//! as ambiguous (`RecognitionParams::ambiguity_margin`) are counted apart,
//! with how many of them would have been correct; `AMBIGUITY=F` sets the
//! margin (0: none declined).

use std::time::Instant;

use fuzzyvision::fuzzy::Inference;
use fuzzyvision::recognition::{
    HypothesisOutcome, ModelBase, Recognition, RecognitionParams, Recognizer,
};
use fuzzyvision::timing::thread_cpu_seconds;
use fuzzyvision_sim::{render_scene, GroundTruth, Scene};
use rayon::prelude::*;

const CENTRE_TOL_PX: f64 = 15.0;
const MIN_VISIBLE: f64 = 0.5;

#[derive(Default, Clone)]
struct Tally {
    relevant: usize,
    found: usize,
    detections: usize,
    correct: usize,
    unknown_as_known: usize,
    slat5_as_slat7: usize,
    slat7_as_slat5: usize,
    hypotheses: usize,
    verified: usize,
    images: usize,
    ms: Vec<f64>,
    cpu_ms: Vec<f64>,
    edges: f64,
    features: f64,
    indexing: f64,
    verification: f64,
    per_part: std::collections::BTreeMap<String, (usize, usize)>,
    false_by_part: std::collections::BTreeMap<String, usize>,
    /// Detections declined as ambiguous: in all, and those that would have
    /// been correct.
    declined: usize,
    declined_correct: usize,
}

/// `AMBIGUITY` from the environment, or the default margin.
fn ambiguity_margin() -> f64 {
    std::env::var("AMBIGUITY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(fuzzyvision::recognition::DEFAULT_AMBIGUITY_MARGIN)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn score(
    t: &mut Tally,
    truth: &GroundTruth,
    r: &Recognition,
    (ms, cpu_ms): (f64, f64),
    known: &[String],
) {
    t.images += 1;
    t.hypotheses += r.hypotheses;
    t.verified += r.verified;
    t.ms.push(ms);
    t.cpu_ms.push(cpu_ms);
    t.edges += r.timings.edges_ms;
    t.features += r.timings.features_ms;
    t.indexing += r.timings.indexing_ms;
    t.verification += r.timings.verification_ms;
    let mut used = vec![false; truth.instances.len()];
    for d in &r.detections {
        t.detections += 1;
        let m = truth.instances.iter().enumerate().find(|(i, inst)| {
            !used[*i] && inst.part == d.part && dist(inst.centre_px, d.center) <= CENTRE_TOL_PX
        });
        if let Some((i, _)) = m {
            used[i] = true;
            t.correct += 1;
            continue;
        }
        *t.false_by_part.entry(d.part.clone()).or_default() += 1;
        // a false positive: on what?
        if let Some(inst) = truth
            .instances
            .iter()
            .filter(|inst| dist(inst.centre_px, d.center) <= 2.0 * CENTRE_TOL_PX)
            .min_by(|a, b| dist(a.centre_px, d.center).total_cmp(&dist(b.centre_px, d.center)))
        {
            if !inst.known || !known.contains(&inst.part) {
                t.unknown_as_known += 1;
            }
            if inst.part == "slat5" && d.part == "slat7" {
                t.slat5_as_slat7 += 1;
            }
            if inst.part == "slat7" && d.part == "slat5" {
                t.slat7_as_slat5 += 1;
            }
        }
    }
    for a in &r.ambiguous {
        let d = &a.detection;
        t.declined += 1;
        let m = truth.instances.iter().enumerate().find(|(i, inst)| {
            !used[*i] && inst.part == d.part && dist(inst.centre_px, d.center) <= CENTRE_TOL_PX
        });
        t.declined_correct += usize::from(m.is_some());
    }
    for (i, inst) in truth.instances.iter().enumerate() {
        if inst.known && known.contains(&inst.part) && inst.visible_fraction >= MIN_VISIBLE {
            t.relevant += 1;
            let e = t.per_part.entry(inst.part.clone()).or_default();
            e.0 += 1;
            if used[i] {
                t.found += 1;
                e.1 += 1;
            }
        }
    }
}

/// Why each relevant instance was missed and what each false detection lay on.
#[derive(Default)]
struct Causes {
    /// (part, cause) → count
    misses: std::collections::BTreeMap<(String, &'static str), usize>,
    /// (part, on what) → count
    false_pos: std::collections::BTreeMap<(String, String), usize>,
}

/// The local affine map (Jacobian) of `image_from_model` (row-major) at the
/// model point that maps to image point `at`.
fn local_affine(m: &[f64; 9], at: [f64; 2]) -> Option<nalgebra::Matrix2<f64>> {
    let h = nalgebra::Matrix3::from_row_slice(m);
    let p = h.try_inverse()? * nalgebra::Vector3::new(at[0], at[1], 1.0);
    let w = h[(2, 0)] * p[0] / p[2] + h[(2, 1)] * p[1] / p[2] + h[(2, 2)];
    Some(nalgebra::Matrix2::new(
        (h[(0, 0)] - h[(2, 0)] * at[0]) / w,
        (h[(0, 1)] - h[(2, 1)] * at[0]) / w,
        (h[(1, 0)] - h[(2, 0)] * at[1]) / w,
        (h[(1, 1)] - h[(2, 1)] * at[1]) / w,
    ))
}

/// Ratio of the larger to the smaller singular value of [`local_affine`]:
/// how far a part's pose is from a similarity there.
fn anisotropy(m: &[f64; 9], at: [f64; 2]) -> f64 {
    local_affine(m, at).map_or(f64::NAN, |j| {
        let sv = j.singular_values();
        sv.max() / sv.min().max(1e-12)
    })
}

/// The image direction (degrees, mod 180) [`local_affine`] squeezes most:
/// its left singular vector of the smaller singular value.
fn squeeze_axis_deg(m: &[f64; 9], at: [f64; 2]) -> f64 {
    local_affine(m, at).map_or(f64::NAN, |j| {
        let svd = j.svd(true, false);
        let Some(u) = svd.u else {
            return f64::NAN;
        };
        let k = usize::from(svd.singular_values[0] >= svd.singular_values[1]);
        u[(1, k)].atan2(u[(0, k)]).to_degrees().rem_euclid(180.0)
    })
}

/// Classifies the misses and false detections of one traced recognition.
fn diagnose(c: &mut Causes, truth: &GroundTruth, r: &Recognition, known: &[String]) {
    let trace = r.trace.as_ref().expect("traced");
    let near = |a: [f64; 2], b: [f64; 2], tol: f64| dist(a, b) <= tol;
    if std::env::var_os("VERBOSE").is_some() {
        for a in &r.ambiguous {
            let (d, rv) = (&a.detection, &a.rival);
            let right = |p: &str, at: [f64; 2]| {
                truth
                    .instances
                    .iter()
                    .any(|inst| inst.part == p && near(inst.centre_px, at, CENTRE_TOL_PX))
            };
            eprintln!(
                "  DECLINED {} at [{:.0}, {:.0}] score {:.2} ({}) rival {} at [{:.0}, {:.0}] score {:.2} ({})",
                d.part,
                d.center[0],
                d.center[1],
                d.score,
                if right(&d.part, d.center) { "right" } else { "wrong" },
                rv.part,
                rv.center[0],
                rv.center[1],
                rv.score,
                if right(&rv.part, rv.center) { "right" } else { "wrong" },
            );
        }
    }
    let mut used = vec![false; truth.instances.len()];
    let mut matched = vec![false; r.detections.len()];
    for (k, d) in r.detections.iter().enumerate() {
        if let Some((i, _)) = truth.instances.iter().enumerate().find(|(i, inst)| {
            !used[*i] && inst.part == d.part && near(inst.centre_px, d.center, CENTRE_TOL_PX)
        }) {
            used[i] = true;
            matched[k] = true;
            if std::env::var_os("VERBOSE_TP").is_some() {
                eprintln!(
                    "  TP {} score {:.2} cred {:.2} aniso {:.3} axis {:.0}",
                    d.part,
                    d.score,
                    d.credibility,
                    anisotropy(&d.homography, d.center),
                    squeeze_axis_deg(&d.homography, d.center)
                );
            }
        }
    }
    for (i, inst) in truth.instances.iter().enumerate() {
        if used[i]
            || !(inst.known && known.contains(&inst.part) && inst.visible_fraction >= MIN_VISIBLE)
        {
            continue;
        }
        let of_part = |h: &&fuzzyvision::recognition::TracedHypothesis| {
            h.part == inst.part && near(h.center, inst.centre_px, 2.0 * CENTRE_TOL_PX)
        };
        let hyps: Vec<_> = trace.hypotheses.iter().filter(of_part).collect();
        let cause = if hyps.is_empty() {
            if trace
                .hypotheses
                .iter()
                .any(|h| h.part == inst.part && h.center[0].is_nan())
            {
                "no hypothesis (or no homography)"
            } else {
                "no hypothesis"
            }
        } else if let Some(cand) = trace
            .candidates
            .iter()
            .find(|cd| cd.part == inst.part && near(cd.center, inst.centre_px, CENTRE_TOL_PX))
        {
            if cand.accepted {
                "accepted but off-centre"
            } else if cand.rejected_by.as_deref() == Some("ambiguous") {
                "declined as ambiguous"
            } else {
                "lost in conflict resolution"
            }
        } else if hyps
            .iter()
            .any(|h| h.outcome == HypothesisOutcome::Candidate)
        {
            "candidate off-centre"
        } else if hyps
            .iter()
            .any(|h| h.outcome == HypothesisOutcome::Rejected)
        {
            "rejected in verification (score)"
        } else if hyps
            .iter()
            .any(|h| h.outcome == HypothesisOutcome::Duplicate)
        {
            "skipped as duplicate"
        } else {
            "implausible homography"
        };
        if std::env::var_os("VERBOSE").is_some() {
            eprintln!(
                "  MISS {} at [{:.0}, {:.0}] visible {:.2}: {cause}",
                inst.part, inst.centre_px[0], inst.centre_px[1], inst.visible_fraction
            );
        }
        *c.misses.entry((inst.part.clone(), cause)).or_default() += 1;
    }
    for (k, d) in r.detections.iter().enumerate() {
        if matched[k] {
            continue;
        }
        let on = truth
            .instances
            .iter()
            .filter(|inst| near(inst.centre_px, d.center, 2.0 * CENTRE_TOL_PX))
            .min_by(|a, b| dist(a.centre_px, d.center).total_cmp(&dist(b.centre_px, d.center)));
        let what = match on {
            None => "background".to_string(),
            Some(inst) if inst.part == d.part => "duplicate / off-centre".to_string(),
            Some(inst) if !inst.known || !known.contains(&inst.part) => {
                format!("unknown {}", inst.part)
            }
            Some(inst) => format!("on {}", inst.part),
        };
        if std::env::var_os("VERBOSE").is_some() {
            eprintln!(
                "  FP {} at [{:.0}, {:.0}] score {:.2} cred {:.2} aniso {:.3} axis {:.0}: {what}",
                d.part,
                d.center[0],
                d.center[1],
                d.score,
                d.credibility,
                anisotropy(&d.homography, d.center),
                squeeze_axis_deg(&d.homography, d.center)
            );
        }
        *c.false_pos.entry((d.part.clone(), what)).or_default() += 1;
    }
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn main() {
    let all: Vec<String> = std::env::args().skip(1).collect();
    // `--quick`: only the default configuration (fuzzy + colour)
    let quick = all.iter().any(|a| a == "--quick");
    let args: Vec<&String> = all.iter().filter(|a| !a.starts_with("--")).collect();
    let model_path = args.first().map(|s| s.as_str()).unwrap_or("/tmp/m.json");
    let per_kind: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    // first seed of the random scenes (default 1000; another range is held out)
    let seed0: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let mb = match ModelBase::load(std::path::Path::new(model_path)) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("recognition_bench: {e}");
            std::process::exit(2);
        }
    };
    let known: Vec<String> = mb.parts.iter().map(|p| p.name.clone()).collect();
    let rec = Recognizer::new(mb);
    let configs: [(&str, Inference, bool); 4] = [
        ("fuzzy+colour", Inference::Fuzzy, true),
        ("fuzzy", Inference::Fuzzy, false),
        ("crisp+colour", Inference::crisp(), true),
        ("crisp", Inference::crisp(), false),
    ];
    println!(
        "model {model_path}: {} parts, {} rules; {} random scenes per kind + preset",
        known.len(),
        rec.model().rule_count(),
        per_kind
    );
    for (k, kind) in ["scene1", "scene2", "scene3"].iter().enumerate() {
        let mut names: Vec<(String, u64)> = vec![(kind.to_string(), 1)];
        for s in 0..per_kind {
            names.push((format!("random{}", k + 1), seed0 + s));
        }
        let rendered: Vec<_> = names
            .par_iter()
            .map(|(n, s)| render_scene(&Scene::preset(n, *s).expect("preset")).expect("render"))
            .collect();
        for (label, inference, colour) in configs.into_iter().take(if quick { 1 } else { 4 }) {
            let params = RecognitionParams {
                inference,
                use_colour: colour,
                ambiguity_margin: ambiguity_margin(),
                ..RecognitionParams::default()
            };
            let mut t = Tally::default();
            // one thread, sequentially, for the timings
            for r in &rendered {
                let (t0, c0) = (Instant::now(), thread_cpu_ms());
                let out = rec.recognize(&r.image, &params).expect("recognize");
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let cpu = thread_cpu_ms() - c0;
                score(&mut t, &r.truth, &out, (ms, cpu), &known);
            }
            let n = t.images as f64;
            println!(
                "{kind:7} {label:13} recall {:.3} ({}/{})  precision {:.3} ({}/{})  unknown-as-known {}  slat5→slat7 {}  slat7→slat5 {}  declined as ambiguous {} ({} would be correct)  hypotheses/img {:.0} (verified {:.0})  ms/img median {:.1} (thread CPU {:.1}) [edges {:.1} features {:.1} indexing {:.1} verification {:.1}]",
                t.found as f64 / t.relevant.max(1) as f64,
                t.found,
                t.relevant,
                t.correct as f64 / t.detections.max(1) as f64,
                t.correct,
                t.detections,
                t.unknown_as_known,
                t.slat5_as_slat7,
                t.slat7_as_slat5,
                t.declined,
                t.declined_correct,
                t.hypotheses as f64 / n,
                t.verified as f64 / n,
                median(&t.ms),
                median(&t.cpu_ms),
                t.edges / n,
                t.features / n,
                t.indexing / n,
                t.verification / n,
            );
            let pp: Vec<String> = t
                .per_part
                .iter()
                .map(|(k, v)| format!("{k} {}/{}", v.1, v.0))
                .collect();
            let fp: Vec<String> = t
                .false_by_part
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            println!(
                "        found per part: {}; false detections: {}",
                pp.join(", "),
                fp.join(", ")
            );
        }
        // causes of misses and false detections (default configuration, traced, untimed)
        let mut causes = Causes::default();
        let params = RecognitionParams {
            trace: true,
            ambiguity_margin: ambiguity_margin(),
            ..RecognitionParams::default()
        };
        for (r, (n, seed)) in rendered.iter().zip(&names) {
            let out = rec.recognize(&r.image, &params).expect("recognize");
            if std::env::var_os("VERBOSE").is_some() {
                eprintln!("{n} {seed}:");
            }
            diagnose(&mut causes, &r.truth, &out, &known);
        }
        let ms: Vec<String> = causes
            .misses
            .iter()
            .map(|((p, c), n)| format!("{p}: {c} {n}"))
            .collect();
        let fs: Vec<String> = causes
            .false_pos
            .iter()
            .map(|((p, c), n)| format!("{p} {c} {n}"))
            .collect();
        println!("{kind:7} misses by cause: {}", ms.join("; "));
        println!("{kind:7} false detections: {}", fs.join("; "));
        if quick {
            continue;
        }
        // batch scaling: the whole kind's images, 1 thread vs all cores
        let params = RecognitionParams::default();
        let mut times = Vec::new();
        for threads in [1usize, rayon::current_num_threads()] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let t0 = Instant::now();
            pool.install(|| {
                rendered.par_iter().for_each(|r| {
                    let _ = rec.recognize(&r.image, &params);
                })
            });
            times.push((threads, t0.elapsed().as_secs_f64()));
        }
        println!(
            "{kind:7} batch of {}: {} thread {:.2} s, {} threads {:.2} s (speed-up {:.2})",
            rendered.len(),
            times[0].0,
            times[0].1,
            times[1].0,
            times[1].1,
            times[0].1 / times[1].1
        );
    }
}

/// CPU time of the calling thread, milliseconds (NaN where not available):
/// unlike wall time, not inflated by other processes on a loaded machine.
fn thread_cpu_ms() -> f64 {
    thread_cpu_seconds().map_or(f64::NAN, |s| s * 1e3)
}
