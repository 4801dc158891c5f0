//! `demo --trials N`: random scenes of each kind with random targets; grasp success
//! rate, mean steps, recognition recall and time per stage, printed and as JSON.

use std::collections::BTreeMap;

use anyhow::bail;
use fuzzyvision_sim::{Scene, SceneKind};
use serde::Serialize;

use super::cache::write_atomically;
use super::run::{progress, run_scene, Learned, NoTarget, Settings};
use super::{format_ms, DemoArgs, Stages};

/// Statistics of one scene kind.
#[derive(Debug, Clone, Serialize, Default)]
pub struct KindSummary {
    /// Scene kind.
    pub kind: String,
    /// Trials run.
    pub trials: usize,
    /// Grasps that succeeded.
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Trials in which no graspable target was recognised.
    pub no_target: usize,
    /// Mean fine-positioning steps (over trials that reached the loop).
    pub mean_steps: f64,
    /// Recognition recall over all trials (known parts ≥ 50% visible).
    pub recall: f64,
    /// Recognition precision over all trials.
    pub precision: f64,
    /// Mean time per stage, ms.
    pub stage_ms: BTreeMap<String, f64>,
    /// Mean whole trial (all stages), ms.
    pub trial_ms: f64,
    /// Mean whole trial without the simulator's rendering (scene and hand images), ms.
    pub trial_ms_without_rendering: f64,
    /// Failure reasons and how often.
    pub failures: BTreeMap<String, usize>,
    /// Mean |final offset|, mm, over trials with a real target.
    pub mean_final_error_mm: f64,
    /// Mean |final angle offset|, degrees.
    pub mean_final_error_deg: f64,
    /// Mean |offset| after the coarse move (before fine-positioning), mm.
    pub mean_coarse_error_mm: f64,
    /// Mean |angle offset| after the coarse move, degrees.
    pub mean_coarse_error_deg: f64,
    /// Trials whose coarse move alone was already within the gripper's tolerance.
    pub coarse_within_tolerance: usize,
    /// Failed trials by the stage that failed: `recognition` (no graspable
    /// target recognised, or the target was a false detection), `stacking`
    /// (the target was not free), `coarse move` (outside the tolerance after
    /// the coarse move and not corrected), `fine positioning` (within the
    /// tolerance after the coarse move, outside after the loop).
    pub failed_stage: BTreeMap<String, usize>,
    /// One record per trial.
    pub runs: Vec<TrialRecord>,
}

/// One trial, for the failure analysis.
#[derive(Debug, Clone, Serialize, Default)]
pub struct TrialRecord {
    /// Seed of the trial's scene and noise.
    pub seed: u64,
    /// The target part (empty when none was chosen).
    pub target: String,
    /// The grasp succeeded.
    pub success: bool,
    /// The stage that failed (see [`KindSummary::failed_stage`]), if any.
    pub failed_stage: Option<String>,
    /// The failure message, if any.
    pub failure: Option<String>,
    /// Estimated top-face height of the target, mm.
    pub height_mm: Option<f64>,
    /// True top-face height of the target, mm (scoring only).
    pub true_height_mm: Option<f64>,
    /// True offset after the coarse move (x mm, y mm, angle degrees).
    pub coarse_error: Option<[f64; 3]>,
    /// True final offset.
    pub final_error: Option<[f64; 3]>,
    /// Fine-positioning steps.
    pub steps: usize,
    /// The loop ended on its own stopping rule.
    pub converged: bool,
    /// The hand camera's first look.
    pub approach: Option<super::run::Approach>,
}

fn kinds(s: &str) -> anyhow::Result<Vec<SceneKind>> {
    Ok(match s {
        "all" => vec![SceneKind::Scene1, SceneKind::Scene2, SceneKind::Scene3],
        "scene1" => vec![SceneKind::Scene1],
        "scene2" => vec![SceneKind::Scene2],
        "scene3" => vec![SceneKind::Scene3],
        other => bail!("unknown --kind `{other}` (scene1, scene2, scene3, all)"),
    })
}

fn kind_name(k: SceneKind) -> &'static str {
    match k {
        SceneKind::Scene1 => "scene1",
        SceneKind::Scene2 => "scene2",
        SceneKind::Scene3 => "scene3",
    }
}

/// A failure message reduced to its category.
fn category(msg: &str) -> String {
    if msg.contains("not free") {
        "target not free".into()
    } else if msg.contains("false detection") {
        "target was a false detection".into()
    } else if msg.contains("off by") {
        "final pose outside the tolerance".into()
    } else {
        msg.chars().take(60).collect()
    }
}

/// Runs the trials and prints (and optionally writes) the statistics.
pub fn run_trials(
    args: &DemoArgs,
    n: usize,
    learned: &mut Learned,
    base: &Settings,
) -> anyhow::Result<()> {
    let kinds = kinds(&args.kind)?;
    // controllers first, so training is not inside any trial's time
    for p in &base_parts(base) {
        learned.prepare_controller(fuzzyvision_sim::find_part(p)?)?;
    }
    let mut out = Vec::new();
    for kind in kinds {
        let bar = progress(true, n as u64, &format!("{} trials", kind_name(kind)));
        let mut sum = KindSummary {
            kind: kind_name(kind).into(),
            ..KindSummary::default()
        };
        let (mut steps, mut looped) = (0usize, 0usize);
        let (mut found, mut relevant, mut correct, mut detections) = (0, 0, 0, 0);
        let (mut total_ms, mut total_wo) = (0.0, 0.0);
        let (mut err_mm, mut err_deg, mut with_err) = (0.0, 0.0, 0usize);
        let (mut c_mm, mut c_deg, mut with_c) = (0.0, 0.0, 0usize);
        for i in 0..n {
            let seed = args.seed.wrapping_add(i as u64);
            let scene = Scene::random(kind, seed)?;
            let settings = Settings {
                seed,
                ..base.clone()
            };
            let mut stages = Stages::new(false);
            sum.trials += 1;
            let mut partial = super::run::Partial::default();
            match run_scene(scene, learned, &settings, &mut stages, &mut partial) {
                Ok(o) => {
                    let within = |e: &[f64; 3]| {
                        e[0].hypot(e[1]) <= base.grip_tolerance_mm
                            && e[2].abs() <= base.grip_tolerance_deg
                    };
                    let stage = if o.success {
                        None
                    } else if o.final_error.is_none() {
                        Some("recognition")
                    } else if !o.lying_on_target.is_empty() {
                        Some("stacking")
                    } else if o.coarse_error.as_ref().is_some_and(within) {
                        Some("fine positioning")
                    } else {
                        Some("coarse move")
                    };
                    if o.success {
                        sum.successes += 1;
                    } else if let Some(f) = &o.failure {
                        *sum.failures.entry(category(f)).or_default() += 1;
                    }
                    if let Some(st) = stage {
                        *sum.failed_stage.entry(st.into()).or_default() += 1;
                    }
                    sum.runs.push(TrialRecord {
                        seed,
                        target: o.view.parts[o.target].part.clone(),
                        success: o.success,
                        failed_stage: stage.map(String::from),
                        failure: o.failure.clone(),
                        height_mm: Some(o.target_height_mm),
                        true_height_mm: o.true_height_mm,
                        coarse_error: o.coarse_error,
                        final_error: o.final_error,
                        steps: o.steps.len(),
                        converged: o.converged,
                        approach: Some(o.approach),
                    });
                    steps += o.steps.len();
                    looped += 1;
                    found += o.recall.0;
                    relevant += o.recall.1;
                    correct += o.precision.0;
                    detections += o.precision.1;
                    let t: f64 = o.stage_ms.iter().map(|(_, m)| m).sum();
                    let scene_ms = o
                        .stage_ms
                        .iter()
                        .find(|(n, _)| n == "scene camera")
                        .map(|(_, m)| *m)
                        .unwrap_or(0.0);
                    total_ms += t;
                    total_wo += t - scene_ms - o.hand_render_ms;
                    for (name, ms) in &o.stage_ms {
                        *sum.stage_ms.entry(name.clone()).or_default() += ms;
                    }
                    if let Some(e) = o.coarse_error {
                        c_mm += e[0].hypot(e[1]);
                        c_deg += e[2].abs();
                        with_c += 1;
                        if e[0].hypot(e[1]) <= base.grip_tolerance_mm
                            && e[2].abs() <= base.grip_tolerance_deg
                        {
                            sum.coarse_within_tolerance += 1;
                        }
                    }
                    if let Some(e) = o.final_error {
                        err_mm += e[0].hypot(e[1]);
                        err_deg += e[2].abs();
                        with_err += 1;
                    }
                }
                Err(e) => match e.downcast_ref::<NoTarget>() {
                    Some(_) => {
                        sum.no_target += 1;
                        *sum.failed_stage.entry("recognition".into()).or_default() += 1;
                        sum.runs.push(TrialRecord {
                            seed,
                            failed_stage: Some("recognition".into()),
                            failure: Some(e.to_string()),
                            ..TrialRecord::default()
                        });
                        *sum.failures
                            .entry("no graspable target recognised".into())
                            .or_default() += 1;
                        // the stages that ran still count for the timing
                        for (name, ms) in std::mem::take(&mut partial.stage_ms) {
                            *sum.stage_ms.entry(name).or_default() += ms;
                        }
                    }
                    None => {
                        return Err(
                            e.context(format!("trial {i} ({} seed {seed})", kind_name(kind)))
                        )
                    }
                },
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        let nt = sum.trials.max(1) as f64;
        sum.success_rate = sum.successes as f64 / nt;
        sum.mean_steps = steps as f64 / looped.max(1) as f64;
        sum.recall = found as f64 / relevant.max(1) as f64;
        sum.precision = correct as f64 / detections.max(1) as f64;
        for v in sum.stage_ms.values_mut() {
            *v /= nt;
        }
        sum.trial_ms = total_ms / looped.max(1) as f64;
        sum.trial_ms_without_rendering = total_wo / looped.max(1) as f64;
        sum.mean_final_error_mm = err_mm / with_err.max(1) as f64;
        sum.mean_final_error_deg = err_deg / with_err.max(1) as f64;
        sum.mean_coarse_error_mm = c_mm / with_c.max(1) as f64;
        sum.mean_coarse_error_deg = c_deg / with_c.max(1) as f64;
        print_summary(&sum);
        out.push(sum);
    }
    if let Some(path) = &args.json {
        let doc = serde_json::json!({
            "command": format!(
                "fuzzyvision demo --trials {n} --seed {} --kind {} --trial-parts {}",
                args.seed,
                args.kind,
                args.trial_parts.join(",")
            ),
            "grip_tolerance_mm": base.grip_tolerance_mm,
            "grip_tolerance_deg": base.grip_tolerance_deg,
            "kinds": out,
        });
        write_atomically(path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        println!("statistics written to {}", path.display());
    }
    Ok(())
}

fn base_parts(s: &Settings) -> Vec<String> {
    match &s.target {
        super::run::TargetSpec::Part(p) => vec![p.clone()],
        super::run::TargetSpec::Random(ps) => ps.clone(),
    }
}

fn print_summary(s: &KindSummary) {
    println!(
        "{}: grasp success {}/{} = {:.1}%, mean steps {:.2}, recognition recall {:.3}, precision {:.3}, final offset {:.2} mm / {:.2}° (mean)",
        s.kind,
        s.successes,
        s.trials,
        100.0 * s.success_rate,
        s.mean_steps,
        s.recall,
        s.precision,
        s.mean_final_error_mm,
        s.mean_final_error_deg
    );
    println!(
        "    after the coarse move: offset {:.2} mm / {:.2}° (mean), within the tolerance in {}/{} trials",
        s.mean_coarse_error_mm, s.mean_coarse_error_deg, s.coarse_within_tolerance, s.trials
    );
    let stages: Vec<String> = s
        .stage_ms
        .iter()
        .map(|(n, ms)| format!("{n} {}", format_ms(*ms)))
        .collect();
    println!(
        "    per trial: {} (without the simulator's rendering: {}); per stage (mean): {}",
        format_ms(s.trial_ms),
        format_ms(s.trial_ms_without_rendering),
        stages.join(", ")
    );
    if !s.failed_stage.is_empty() {
        let f: Vec<String> = s
            .failed_stage
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        println!("    failed at: {}", f.join("; "));
    }
    if !s.failures.is_empty() {
        let f: Vec<String> = s
            .failures
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        println!("    failures: {}", f.join("; "));
    }
}
