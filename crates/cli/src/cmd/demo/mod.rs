//! `demo`: the complete run — scene camera, recognition, coarse move, fine-positioning, grasp.
//!
//! The paper's section 4 in the simulated world:
//!
//! 1. *learning* (once; cached in `--cache`): the model base of the parts from
//!    simulated views, and each target's grasp controller from simulated
//!    hand-camera images at known offsets;
//! 2. *scene camera*: a top view of a scene like the paper's Fig. 13;
//! 3. *reference points*: the robot touches a few known points, the scene
//!    camera sees them, and a homography `table_from_image` is fitted (no
//!    camera calibration); its error on held-out points is reported;
//! 4. *recognition* (Fuzzy Invariant Indexing) of every known part;
//! 5. *target choice*: a graspable instance of `--target` (default slat3):
//!    no other recognised part lies on it (occlusion evidence in the edges);
//! 6. *coarse move* above the target through the mapping;
//! 7. *fine positioning* from hand-camera images (PCA + B-spline fuzzy controllers);
//! 8. *grasp*: success when the final pose is within the gripper's tolerance
//!    and nothing lies on the target (checked against the simulator's truth).
//!
//! Every stage prints what it did and its time; the report folder gets an
//! HTML page with the pictures. `--trials N` runs random scenes instead.
//!
//! Module map: [`engines`] (the two plug-in points: recogniser and
//! controller), [`cache`], [`world`] (the simulated robot cell and truth
//! checks), [`run`] (one run), [`report`] (HTML, SVG), [`trials`].

pub mod cache;
pub mod engines;
pub mod report;
pub mod run;
pub mod trials;
pub mod world;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use fuzzyvision_sim::{known_parts, Colour, Instance, Light, Part, Scene, TablePose};

use cache::Cache;
use engines::{learn_model_base, SceneRecogniser};
use run::{check_target_name, progress, Learned, Settings, TargetSpec};
use world::Imperfections;

/// Arguments of `fuzzyvision demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// The scene: scene1 (the paper's Fig. 13 kind: slats overlapping among
    /// other parts), scene2 (textured background, unknown objects), scene3
    /// (45° view), random1/random2/random3 (a random layout of that kind from
    /// --seed), or small (a 3-hole slat on a 7-hole slat and a nut).
    #[arg(long, default_value = "scene1")]
    pub scene: String,
    /// Seed of the scene's noise (and layout for random scenes) and of the robot's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The part to grasp (a graspable instance of it is chosen).
    #[arg(long)]
    pub target: Option<String>,
    /// Report folder.
    #[arg(long, default_value = "fuzzyvision-report")]
    pub out: PathBuf,
    /// Cache folder for the learned model base and grasp controllers.
    #[arg(long, default_value = ".fuzzyvision-cache")]
    pub cache: PathBuf,
    /// Parts to learn, comma-separated (default: every known catalogue part).
    #[arg(long, value_delimiter = ',')]
    pub parts: Vec<String>,
    /// Simulated views per part for learning.
    #[arg(long, default_value_t = 30)]
    pub learn_views: usize,
    /// Light of the hand camera: optimal, worse, poor.
    #[arg(long, default_value = "optimal")]
    pub light: String,
    /// Step limit of the fine-positioning loop.
    #[arg(long, default_value_t = 10)]
    pub max_steps: usize,
    /// Gripper tolerance in position, mm: the grasp succeeds when the final
    /// gripper position is within this distance of the part's grasp point
    /// (jaws opening 6 mm wider than the part, fingers centred along it).
    #[arg(long, default_value_t = 3.0)]
    pub tolerance_mm: f64,
    /// Gripper tolerance in angle, degrees (modulo the part's symmetry).
    #[arg(long, default_value_t = 5.0)]
    pub tolerance_deg: f64,
    /// Detection noise of the touched reference points in the scene image, px (standard deviation).
    #[arg(long, default_value_t = 0.3)]
    pub touch_noise_px: f64,
    /// Touch the reference points on the table only (no second plane, no
    /// correction for the parts' heights).
    #[arg(long)]
    pub no_height_correction: bool,
    /// Decline a detection as ambiguous (an obstacle, never a target) when
    /// a rival reading of the same evidence explains within this fraction
    /// as much; 0 always takes the better one (see `recognize`).
    #[arg(long, default_value_t = fuzzyvision::recognition::DEFAULT_AMBIGUITY_MARGIN, value_parser = crate::cmd::recognize::parse_margin)]
    pub ambiguity_margin: f64,
    /// Clipping of the hand-camera images with the recogniser's outlines:
    /// isolate (the target's outline, and in it only the target's connected
    /// region of its own colour), target (keep only the target's
    /// surroundings), others (paint over the other recognised parts), none.
    #[arg(long, value_enum, default_value = "isolate")]
    pub clip: run::ClipMode,
    /// Run the fine-positioning loop unguarded (every step accepted, no bound
    /// on the corrections), as the paper's loop.
    #[arg(long)]
    pub no_guard: bool,
    /// Run N random scenes with random targets instead of one scene, and report statistics.
    #[arg(long)]
    pub trials: Option<usize>,
    /// Scene kinds of the trials: scene1, scene2, scene3 or all.
    #[arg(long, default_value = "all")]
    pub kind: String,
    /// Parts a trial's random target is drawn from (its graspable recognised instances), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "slat3,nut")]
    pub trial_parts: Vec<String>,
    /// Write the trials' statistics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Prints and times the stages of a run.
pub struct Stages {
    verbose: bool,
    n: usize,
    times: Vec<(String, f64)>,
    /// The stage that failed, if one did.
    pub failed: Option<String>,
}

impl Stages {
    /// A new stage list; `verbose` prints each stage.
    pub fn new(verbose: bool) -> Stages {
        Stages {
            verbose,
            n: 0,
            times: Vec::new(),
            failed: None,
        }
    }

    /// Runs one stage: `f` returns its value and a one-line summary. A
    /// failing stage is printed as such and remembered ([`Stages::failed`]).
    pub fn run<T>(
        &mut self,
        name: &str,
        f: impl FnOnce() -> anyhow::Result<(T, String)>,
    ) -> anyhow::Result<T> {
        self.n += 1;
        let t = Instant::now();
        let (v, msg) = match f() {
            Ok(r) => r,
            Err(e) => {
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if self.verbose {
                    println!(
                        "[{}] {name:<17} {:>9}  FAILED: {e:#}",
                        self.n,
                        format_ms(ms)
                    );
                }
                self.times.push((name.to_string(), ms));
                self.failed = Some(name.to_string());
                return Err(e);
            }
        };
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if self.verbose {
            println!("[{}] {name:<17} {:>9}  {msg}", self.n, format_ms(ms));
        }
        self.times.push((name.to_string(), ms));
        Ok(v)
    }

    /// The recorded times (and clears them).
    pub fn take(&mut self) -> Vec<(String, f64)> {
        std::mem::take(&mut self.times)
    }
}

/// "12.3 ms" or "4.56 s".
pub fn format_ms(ms: f64) -> String {
    if ms >= 1000.0 {
        format!("{:.2} s", ms / 1000.0)
    } else {
        format!("{ms:.1} ms")
    }
}

/// The built-in small scene (the paper's situation of Fig. 14 in miniature):
/// a blue 3-hole slat lying across a 7-hole slat, and a nut.
pub fn small_scene(seed: u64) -> anyhow::Result<Scene> {
    let mut s = Scene::empty(seed);
    s.instances
        .push(Instance::new("slat7", TablePose::new(-30.0, 10.0, 15.0))?);
    s.instances
        .push(Instance::new("slat3", TablePose::new(-20.0, 5.0, 100.0))?.with_colour(Colour::Blue));
    s.instances
        .push(Instance::new("nut", TablePose::new(90.0, -60.0, 20.0))?);
    s.stack();
    Ok(s)
}

/// The scene named on the command line.
pub fn scene_by_name(name: &str, seed: u64) -> anyhow::Result<Scene> {
    if name == "small" {
        return small_scene(seed);
    }
    Scene::preset(name, seed).with_context(|| {
        format!("unknown scene `{name}` (scene1, scene2, scene3, random1, random2, random3, small)")
    })
}

/// The parts to learn.
fn parts_to_learn(args: &DemoArgs) -> anyhow::Result<Vec<&'static Part>> {
    if args.parts.is_empty() {
        return Ok(known_parts().collect());
    }
    args.parts
        .iter()
        .map(|n| check_target_name(n.trim()))
        .collect()
}

/// Loads the model base from the cache or learns it.
fn learn(args: &DemoArgs, cache: &Cache, verbose: bool) -> anyhow::Result<SceneRecogniser> {
    let parts = parts_to_learn(args)?;
    let names: Vec<&str> = parts.iter().map(|p| p.name).collect();
    const LEARN_SEED: u64 = 1;
    let key = Cache::model_base_key(&names, args.learn_views, LEARN_SEED);
    let t = Instant::now();
    let mb = match cache.model_base(&key) {
        Ok(mb) => {
            if verbose {
                println!(
                    "[0] learning        {:>9}  model base loaded from {} ({} parts, {} rules)",
                    format_ms(t.elapsed().as_secs_f64() * 1e3),
                    cache.dir().join("models.json").display(),
                    mb.parts.len(),
                    mb.rule_count()
                );
            }
            mb
        }
        Err(miss) => {
            if verbose {
                println!(
                    "[0] learning                   model base {miss}: learning {} parts from {} simulated views each…",
                    parts.len(),
                    args.learn_views
                );
            }
            let bar = progress(verbose, parts.len() as u64, "learning parts");
            let (mb, skipped) = learn_model_base(&parts, args.learn_views, LEARN_SEED, &bar)?;
            bar.finish_and_clear();
            cache.store_model_base(&mb, &key)?;
            if verbose {
                println!(
                    "    learning        {:>9}  {} parts, {} rules, saved to {}{}",
                    format_ms(t.elapsed().as_secs_f64() * 1e3),
                    mb.parts.len(),
                    mb.rule_count(),
                    cache.dir().join("models.json").display(),
                    if skipped.is_empty() {
                        String::new()
                    } else {
                        format!("; not learnable: {}", skipped.join("; "))
                    }
                );
            }
            mb
        }
    };
    Ok(SceneRecogniser::new(mb).with_ambiguity_margin(args.ambiguity_margin))
}

/// Runs `demo`.
pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let light: Light = args.light.parse()?;
    for (name, v, max) in [
        ("--tolerance-mm", args.tolerance_mm, 50.0),
        ("--tolerance-deg", args.tolerance_deg, 90.0),
        ("--touch-noise-px", args.touch_noise_px, 20.0),
    ] {
        if !(v.is_finite() && (0.0..=max).contains(&v)) {
            bail!("{name} must lie in [0, {max}]");
        }
    }
    if args.max_steps == 0 || args.max_steps > 100 {
        bail!("--max-steps must lie in 1..=100");
    }
    if args.learn_views < 2 {
        bail!("--learn-views must be at least 2");
    }
    if let Some(t) = &args.target {
        check_target_name(t)?;
    }
    for p in &args.trial_parts {
        check_target_name(p)?;
    }
    let trials = args.trials;
    let verbose = true;
    let scene = match trials {
        None => Some(scene_by_name(&args.scene, args.seed)?),
        Some(0) => bail!("--trials must be at least 1"),
        Some(_) => None,
    };
    println!(
        "fuzzyvision demo — recognise, move, fine-position, grasp (the paper's section 4, simulated){}",
        match trials {
            Some(n) => format!(": {n} random trials per scene kind"),
            None => format!(": scene `{}`, seed {}", args.scene, args.seed),
        }
    );
    let cache = Cache::new(&args.cache);
    let recogniser = learn(&args, &cache, verbose)?;
    if let Some(t) = &args.target {
        if !recogniser.knows(t) {
            bail!(
                "target `{t}` is not in the model base (learned parts: {})",
                recogniser.parts().join(", ")
            );
        }
    }
    let settings = Settings {
        target: match (&args.target, trials) {
            (Some(t), _) => TargetSpec::Part(t.clone()),
            (None, Some(_)) => TargetSpec::Random(args.trial_parts.clone()),
            (None, None) => TargetSpec::Part("slat3".into()),
        },
        light,
        max_steps: args.max_steps,
        servo_tolerance_mm: 0.5,
        servo_tolerance_deg: 1.0,
        grip_tolerance_mm: args.tolerance_mm,
        grip_tolerance_deg: args.tolerance_deg,
        height_correction: !args.no_height_correction,
        imperfections: Imperfections {
            touch_noise_px: args.touch_noise_px,
            move_noise_mm: 0.05,
            move_noise_deg: 0.1,
        },
        keep_images: trials.is_none(),
        guard: !args.no_guard,
        clip: args.clip,
        seed: args.seed,
    };
    let mut learned = Learned::new(recogniser, Cache::new(&args.cache), 1, verbose);
    if let Some(n) = trials {
        return trials::run_trials(&args, n, &mut learned, &settings);
    }
    let scene = scene.expect("a scene for a single run");
    let mut stages = Stages::new(verbose);
    let mut partial = run::Partial::default();
    let outcome = match run::run_scene(scene, &mut learned, &settings, &mut stages, &mut partial) {
        Ok(o) => o,
        Err(e) => {
            // the run stopped early: the report says where and why
            let stage = stages.failed.clone().unwrap_or_else(|| "learning".into());
            let page =
                report::write_stopped(&args.out, &partial, &stage, &format!("{e:#}"), &args)?;
            println!("report: {}", page.display());
            return Err(e);
        }
    };
    let total: f64 = outcome.stage_ms.iter().map(|(_, ms)| ms).sum();
    println!(
        "    whole run       {:>9}  (of which the simulator rendered the hand images for {})",
        format_ms(total),
        format_ms(outcome.hand_render_ms)
    );
    let page = report::write(&args.out, &outcome, &learned, &settings, &args)?;
    println!("report: {}", page.display());
    if !outcome.success {
        bail!(
            "the grasp failed: {}",
            outcome.failure.as_deref().unwrap_or("unknown reason")
        );
    }
    Ok(())
}
