//! Thread CPU time of recognition after the feature stage — hypothesis
//! generation and verification, `Recognizer::recognize_features` — per
//! scene kind, with a bit-exact digest of its output, for checking that a
//! speed-up keeps the results (the default parameters: fuzzy + colour).
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example recognition_timing -- M.json random2 1000
//! ```
//!
//! Arguments: model base, scene kind (`random1`, `random2` or `random3`;
//! the matching preset is included), the first seed of 20 random scenes
//! (default 1000) and the repetitions per image (default 3). Per image the
//! fastest repetition counts (the least disturbed by other processes); the
//! figures are the median and mean over images, and the edges + features
//! time (measured once per image) is given alongside, as are the
//! hypotheses and the verified ones (those not skipped as duplicates) per
//! image. The digest covers the
//! hypotheses, verified and rule-evaluation counts and every detection's
//! part, credibility, score and homography, bit for bit.

use fuzzyvision::features::FeatureParams;
use fuzzyvision::recognition::{ModelBase, RecognitionParams, Recognizer};
use fuzzyvision::timing::thread_cpu_seconds;
use fuzzyvision_sim::{render_scene, Scene};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let fail = |msg: &str| -> ! {
        eprintln!("recognition_timing: {msg}");
        std::process::exit(2);
    };
    let Some(model) = args.first() else {
        fail("usage: recognition_timing MODEL [random1|random2|random3] [FIRST_SEED] [REPS]");
    };
    let kind = args.get(1).map_or("random2", |s| s.as_str());
    let Some(k) = ["random1", "random2", "random3"]
        .iter()
        .position(|n| *n == kind)
    else {
        fail("the kind must be random1, random2 or random3");
    };
    let number = |i: usize, default: u64, what: &str| -> u64 {
        match args.get(i).map(|s| s.parse()) {
            None => default,
            Some(Ok(v)) => v,
            Some(Err(_)) => fail(&format!("the {what} must be a whole number")),
        }
    };
    let seed0 = number(2, 1000, "first seed");
    let reps = number(3, 3, "repetition count").max(1);
    let mb = ModelBase::load(std::path::Path::new(model)).unwrap_or_else(|e| fail(&e.to_string()));
    let rec = Recognizer::new(mb);
    let params = RecognitionParams::default();
    let mut names = vec![(format!("scene{}", k + 1), 1u64)];
    names.extend((0..20).map(|s| (kind.to_string(), seed0 + s)));
    let mut digest = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |v: u64| {
        for b in v.to_le_bytes() {
            digest ^= u64::from(b);
            digest = digest.wrapping_mul(0x100_0000_01b3);
        }
    };
    let (mut rec_ms, mut feat_ms) = (Vec::new(), Vec::new());
    let (mut hypotheses, mut verified) = (0usize, 0usize);
    for (name, seed) in &names {
        let scene = Scene::preset(name, *seed).unwrap_or_else(|e| fail(&e.to_string()));
        let rendered = render_scene(&scene).unwrap_or_else(|e| fail(&e.to_string()));
        let t0 = thread_cpu_ms();
        let (edges, features) =
            fuzzyvision::features::extract(&rendered.image, &FeatureParams::default())
                .unwrap_or_else(|e| fail(&e.to_string()));
        feat_ms.push(thread_cpu_ms() - t0);
        let mut best = f64::INFINITY;
        for rep in 0..reps {
            let t = thread_cpu_ms();
            let r = rec.recognize_features(Some(&rendered.image), &edges, &features, &params);
            best = best.min(thread_cpu_ms() - t);
            if rep == 0 {
                hypotheses += r.hypotheses;
                verified += r.verified;
                eat(r.hypotheses as u64);
                eat(r.verified as u64);
                eat(r.rule_evaluations as u64);
                eat(r.configurations as u64);
                for d in &r.detections {
                    d.part.bytes().for_each(|b| eat(b.into()));
                    eat(d.credibility.to_bits());
                    eat(d.score.to_bits());
                    d.homography.iter().for_each(|v| eat(v.to_bits()));
                }
            }
        }
        rec_ms.push(best);
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v.iter().sum::<f64>() / v.len() as f64)
    };
    let (rec_med, rec_mean) = stats(&mut rec_ms);
    let (feat_med, feat_mean) = stats(&mut feat_ms);
    let per_image = |n: usize| n as f64 / names.len() as f64;
    println!(
        "{kind} (seeds {seed0}.., preset included): indexing + verification median {rec_med:.2} ms/img (mean {rec_mean:.2}); edges + features median {feat_med:.2} (mean {feat_mean:.2}); thread CPU, best of {reps}; per image {:.0} hypotheses, {:.0} verified; digest {digest:016x}",
        per_image(hypotheses),
        per_image(verified),
    );
}

/// CPU time of the calling thread, milliseconds (NaN where not available):
/// unlike wall time, not inflated by other processes on a loaded machine.
fn thread_cpu_ms() -> f64 {
    thread_cpu_seconds().map_or(f64::NAN, |s| s * 1e3)
}
