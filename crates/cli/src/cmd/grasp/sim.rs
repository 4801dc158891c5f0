//! `grasp simulate`: training and closed-loop positioning trials in the simulated world,
//! and the paper's Table 2 (all five parts × three lights) with a trajectory plot and
//! an export of the start images for the OpenCV ECC peer (`bench/opencv_ecc.py`).
//!
//! **Peer loop** (`--peer-loop DIR`): the same closed loop — same scenarios,
//! start offsets, sensor noise, execution noise, convergence test and step
//! limit, the same code — with an external estimator in place of our
//! controller (nothing is trained). JSON lines, one object per line:
//!
//! - stdout → peer: `{"type": "scenario", "index": I, "scenario": NAME,
//!   "light": L, "background": B, "symmetry_deg": S, "px_per_mm": F,
//!   "reference": PNG, "trials": N}` (the reference image: the part in its
//!   own colour at the grasp pose, optimal light, on the scenario's table);
//!   then per step `{"type": "image", "index": I, "trial": T, "step": K,
//!   "image": PNG}`, which the peer must answer; after the scenario's trials
//!   `{"type": "result", "index": I, "result": {…}}` (as `--json`'s
//!   results), and at the end `{"type": "done"}`.
//! - peer → stdin, one line per image: `{"x_mm": F, "y_mm": F, "angle_deg":
//!   F}` — the estimated offset, as `grasp predict` prints it (the loop
//!   commands its correction) — or `{"failed": "why"}`: no estimate, the
//!   sequence ends there unconverged. Either may carry `"ms": F`, the
//!   peer's own time for the estimate, which the time per step reports
//!   (otherwise the round trip is timed).
//!
//! Paths are absolute; the image file of a step is overwritten by the next.

use std::fmt::Write as _;
use std::io::{BufRead, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use fuzzyvision::positioning::model::canonical;
use fuzzyvision::positioning::plan::FinePlan;
use fuzzyvision::positioning::{
    plan, Offset, PlanParams, PositioningModel, ServoParams, TrainingSample,
};
use fuzzyvision_sim::{
    find_part, offset_between, render_hand_view, Background, Colour, HandShot, Light, Part, Scene,
    TablePose,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{write_atomically, ModelOptions};

/// Arguments of `fuzzyvision grasp simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// Target part (catalogue name: cube, screw_head, slat3, …), or `all` for
    /// the paper's Table 2 (yellow cube, covered yellow cube, blue cube,
    /// screw head, 3-hole slat).
    #[arg(long, default_value = "cube")]
    part: String,
    /// Colour variant of the target during the trials (training always uses
    /// the part's own colour), e.g. blue.
    #[arg(long)]
    colour: Option<String>,
    /// Light during the trials: optimal, worse, poor, or all. Training is
    /// always under optimal light.
    #[arg(long, default_value = "optimal")]
    light: String,
    /// Fraction of the target's top face covered by another part during the trials.
    #[arg(long)]
    cover: Option<f64>,
    /// The table surface in the hand view: plain, wood, cloth, clutter, or
    /// all (each in turn). The robot trains on the table it works on, so
    /// training and trials use the same one.
    #[arg(long, default_value = "plain")]
    background: String,
    /// Positioning sequences per scenario.
    #[arg(long, default_value_t = 50)]
    trials: usize,
    /// Half-width of the training translation grid, mm (trials start at its corner).
    #[arg(long, default_value_t = 10.0)]
    range_mm: f64,
    /// Step of the training translation grid, mm.
    #[arg(long, default_value_t = 2.5)]
    step_mm: f64,
    /// Start angle as a fraction of the part's symmetry period (0.4 → 36° for the cube).
    #[arg(long, default_value_t = 0.4)]
    start_angle_fraction: f64,
    /// No hierarchy: neither the dense near-optimum training grid nor the
    /// fine stage (both on by default — ±3 mm, ±6°, 4 components unless
    /// --fine-range-mm / --fine-angle-deg / --fine-components say otherwise —
    /// and off with --paper).
    #[arg(long)]
    no_fine: bool,
    /// Angle step of the dense near-optimum training grid (±6°), degrees.
    /// 1° by default (the fine stage gives the final estimate; 3° — the
    /// `FinePlan` default — left the screw head's α at 0.19° RMS, 1° gives
    /// 0.14°, see docs/positioning/README.md).
    #[arg(long, default_value_t = 1.0)]
    fine_angle_step_deg: f64,
    /// Add this many quasi-random mixed translation/rotation poses to the
    /// plan (beyond the paper; none with --paper).
    #[arg(long, default_value_t = 100)]
    mixed: usize,
    /// Translation grid at 0° only over the square ±range (the paper's),
    /// not over the disk of radius √2·range that the gripper-frame
    /// translations of the range's rotated poses reach (see
    /// `PlanParams::translation_disk`; the square with --paper).
    #[arg(long)]
    square_grid: bool,
    /// Robot execution noise per move (standard deviation), mm.
    #[arg(long, default_value_t = 0.05)]
    noise_mm: f64,
    /// Robot execution noise per move (standard deviation), degrees.
    #[arg(long, default_value_t = 0.1)]
    noise_deg: f64,
    /// Step limit of the servo loop.
    #[arg(long, default_value_t = 10)]
    max_steps: usize,
    /// Seed of sensor and execution noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Use this controller instead of training one (single part only).
    #[arg(long)]
    controller: Option<PathBuf>,
    /// Save the trained controller here (single part only).
    #[arg(long)]
    save_controller: Option<PathBuf>,
    /// Write the table as Markdown (beside the paper's values) here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write an SVG plot of a few trajectories here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write the start images, true offsets and our estimates here for
    /// `bench/opencv_ecc.py`.
    #[arg(long)]
    export_ecc: Option<PathBuf>,
    /// Print the results as one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Peer loop: an external estimator on stdin/stdout (JSON lines, see
    /// the module docs of `grasp/sim.rs` and `bench/opencv_ecc.py`) drives
    /// the same closed loop instead of our controller; its images are
    /// written into this folder. Nothing is trained.
    #[arg(long)]
    peer_loop: Option<PathBuf>,
    #[command(flatten)]
    model: ModelOptions,
}

/// A target appearance: name, colour, cover fraction.
type Look = (String, Colour, Option<f64>);

/// One scenario: a target appearance under one light.
#[derive(Debug, Clone)]
struct Scenario {
    name: String,
    part: &'static Part,
    colour: Colour,
    cover: Option<f64>,
    light: Light,
    /// The table surface.
    background: Background,
    /// The paper's Table 2 values (x mm, y mm, α deg), if any.
    paper: Option<[f64; 3]>,
}

/// The outcome of one scenario.
#[derive(Debug, Clone, Serialize)]
struct ScenarioResult {
    scenario: String,
    light: &'static str,
    trials: usize,
    rms_x_mm: f64,
    rms_y_mm: f64,
    rms_angle_deg: f64,
    /// RMS x, y (mm), α (°) over the converged sequences only.
    rms_converged: [f64; 3],
    mean_steps: f64,
    median_steps: f64,
    converged: usize,
    /// Sequences whose final *true* offset is within the loop's tolerance
    /// (|x|, |y| < 0.5 mm, |α| < 1°): "converged" only says the estimator
    /// stopped, which a wrong estimator can do far from the target.
    reached: usize,
    /// Sequences that ended because the estimator gave no estimate (a peer's `failed`).
    failed: usize,
    predict_ms_per_step: f64,
    first_step_rms: [f64; 3],
    paper: Option<[f64; 3]>,
    #[serde(skip)]
    trajectories: Vec<Vec<Offset>>,
    #[serde(skip)]
    starts: Vec<(image::RgbImage, Offset, Offset)>,
}

fn paper_value(name: &str, light: Light) -> Option<[f64; 3]> {
    let rows: [(&str, [[f64; 3]; 3]); 5] = [
        (
            "yellow cube",
            [
                [0.399, 0.665, 0.608],
                [0.595, 1.525, 2.606],
                [3.126, 1.038, 6.059],
            ],
        ),
        (
            "yellow cube 20% covered",
            [
                [0.832, 1.093, 0.997],
                [0.524, 2.373, 1.141],
                [6.395, 4.728, 19.786],
            ],
        ),
        (
            "blue cube",
            [
                [1.658, 0.946, 1.481],
                [0.494, 2.020, 1.979],
                [1.006, 0.928, 10.803],
            ],
        ),
        (
            "yellow screw head",
            [
                [0.630, 0.535, 1.850],
                [0.323, 0.851, 1.897],
                [0.610, 0.751, 1.281],
            ],
        ),
        (
            "3-hole slat",
            [
                [0.272, 0.728, 0.452],
                [0.940, 0.704, 0.386],
                [1.198, 0.612, 0.404],
            ],
        ),
    ];
    let l = match light {
        Light::Optimal => 0,
        Light::Worse => 1,
        Light::Poor => 2,
    };
    rows.iter().find(|(n, _)| *n == name).map(|(_, v)| v[l])
}

/// A small deterministic PRNG (SplitMix64) with Gaussian samples, for the
/// execution noise.
struct Noise(u64);

impl Noise {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

fn to_pose(o: &Offset) -> TablePose {
    TablePose::new(o.x_mm, o.y_mm, o.angle_deg)
}

fn to_offset(p: &TablePose) -> Offset {
    Offset::new(p.x_mm, p.y_mm, p.angle_deg)
}

/// The training plan used for a part in the simulator.
pub fn plan_for(
    part: &Part,
    range_mm: f64,
    step_mm: f64,
    fine: bool,
    mixed: usize,
    disk: bool,
    fine_angle_step_deg: f64,
) -> PlanParams {
    let mut p = PlanParams::new(part.symmetry_deg);
    p.translation_disk = disk;
    let b = part.bbox_mm();
    p.long_part = (b[2] - b[0]).max(b[3] - b[1]) > 60.0;
    p.translation_range_mm = range_mm;
    p.translation_step_mm = step_mm;
    p.fine = fine.then(|| FinePlan {
        angle_step_deg: fine_angle_step_deg,
        ..FinePlan::default()
    });
    p.mixed = mixed;
    p
}

/// Renders the training images of `poses` for `part` under optimal light
/// on the table `background`.
pub fn training_samples(
    part: &Part,
    poses: &[Offset],
    background: Background,
    seed: u64,
) -> anyhow::Result<Vec<TrainingSample>> {
    let mut shot = HandShot::new(part.name)?;
    shot.light = Light::Optimal;
    shot.background = background;
    let (scene, _) = shot.world()?;
    poses
        .par_iter()
        .enumerate()
        .map(|(i, o)| {
            let image = render_hand_view(
                &scene,
                TablePose::identity().compose(&to_pose(o)),
                Light::Optimal,
                seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
            )?;
            Ok(TrainingSample {
                image,
                offset: *o,
                part_px: None,
            })
        })
        .collect()
}

/// What estimates the offset from a hand image in the loop.
enum Estimator<'a> {
    /// Our controller.
    Model(&'a PositioningModel),
    /// An external process (peer loop), one request at a time.
    Peer(&'a Mutex<Peer>),
}

/// The peer-loop connection: requests on `output`, replies on `input`.
pub struct Peer {
    dir: PathBuf,
    index: usize,
    input: Box<dyn BufRead + Send>,
    output: Box<dyn std::io::Write + Send>,
}

/// A peer's reply to an image.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PeerReply {
    x_mm: Option<f64>,
    y_mm: Option<f64>,
    angle_deg: Option<f64>,
    failed: Option<String>,
    ms: Option<f64>,
}

impl Peer {
    fn send(&mut self, message: &serde_json::Value) -> anyhow::Result<()> {
        writeln!(self.output, "{message}")
            .and_then(|_| self.output.flush())
            .context("cannot write to the peer")
    }

    fn scenario_dir(&self) -> PathBuf {
        self.dir.join(format!("s{:02}", self.index))
    }

    /// Sends the image of step `k` of trial `t`; the peer's estimate (or
    /// `None` if it failed) and the seconds it took.
    fn ask(
        &mut self,
        image: &image::RgbImage,
        t: usize,
        k: usize,
    ) -> anyhow::Result<(Option<Offset>, f64)> {
        let path = self.scenario_dir().join("step.png");
        save_png(&path, image)?;
        let started = Instant::now();
        self.send(&serde_json::json!({
            "type": "image", "index": self.index, "trial": t, "step": k, "image": path,
        }))?;
        let mut line = String::new();
        let n = self
            .input
            .read_line(&mut line)
            .context("cannot read the peer's reply")?;
        let round_trip = started.elapsed().as_secs_f64();
        if n == 0 {
            bail!("the peer closed its output before answering trial {t} step {k}");
        }
        let reply: PeerReply = serde_json::from_str(line.trim()).with_context(|| {
            format!(
                "bad peer reply {:?}: expected {{\"x_mm\": F, \"y_mm\": F, \"angle_deg\": F}} or {{\"failed\": \"why\"}}",
                line.trim()
            )
        })?;
        let seconds = match reply.ms {
            Some(ms) if ms.is_finite() && ms >= 0.0 => ms / 1e3,
            Some(ms) => bail!("bad peer reply: \"ms\" must be a non-negative number, got {ms}"),
            None => round_trip,
        };
        if reply.failed.is_some() {
            return Ok((None, seconds));
        }
        match (reply.x_mm, reply.y_mm, reply.angle_deg) {
            (Some(x), Some(y), Some(a)) if x.is_finite() && y.is_finite() && a.is_finite() => {
                Ok((Some(Offset::new(x, y, a)), seconds))
            }
            _ => bail!(
                "bad peer reply {:?}: needs finite x_mm, y_mm and angle_deg, or \"failed\"",
                line.trim()
            ),
        }
    }
}

impl Estimator<'_> {
    fn estimate(
        &self,
        image: &image::RgbImage,
        t: usize,
        k: usize,
    ) -> anyhow::Result<(Option<Offset>, f64)> {
        match self {
            Estimator::Model(model) => {
                // One thread: `predict` does not fan out.
                let (started, cpu) = (Instant::now(), fuzzyvision::timing::thread_cpu_seconds());
                let estimate = model.predict(image)?;
                let seconds = match (cpu, fuzzyvision::timing::thread_cpu_seconds()) {
                    (Some(a), Some(b)) => b - a,
                    _ => started.elapsed().as_secs_f64(),
                };
                Ok((Some(estimate), seconds))
            }
            Estimator::Peer(peer) => peer
                .lock()
                .map_err(|_| anyhow::anyhow!("peer connection poisoned"))?
                .ask(image, t, k),
        }
    }
}

struct TrialSetup {
    start: Offset,
    noise_mm: f64,
    noise_deg: f64,
    servo: ServoParams,
    seed: u64,
}

fn scene_of(s: &Scenario) -> anyhow::Result<Scene> {
    let mut shot = HandShot::new(s.part.name)?;
    shot.colour = s.colour;
    shot.cover = s.cover;
    shot.light = s.light;
    shot.background = s.background;
    Ok(shot.world()?.0)
}

/// Runs `trials` closed-loop sequences; start signs cycle over the 8
/// combinations of (±x, ±y, ±α) — all equally remote.
fn run_scenario(
    estimator: &Estimator,
    s: &Scenario,
    trials: usize,
    setup: &TrialSetup,
    keep_starts: bool,
) -> anyhow::Result<ScenarioResult> {
    let scene = scene_of(s)?;
    let symmetry = s.part.symmetry_deg;
    struct Trial {
        final_offset: Offset,
        steps: usize,
        converged: bool,
        predict_s: f64,
        path: Vec<Offset>,
        first_error: Option<Offset>,
        failed: bool,
        start: Option<(image::RgbImage, Offset, Offset)>,
    }
    let trial = |t: usize| -> anyhow::Result<Trial> {
        let signs = [
            if t & 1 == 0 { 1.0 } else { -1.0 },
            if t & 2 == 0 { 1.0 } else { -1.0 },
            if t & 4 == 0 { 1.0 } else { -1.0 },
        ];
        let commanded = Offset::new(
            setup.start.x_mm * signs[0],
            setup.start.y_mm * signs[1],
            setup.start.angle_deg * signs[2],
        );
        let mut noise = Noise(setup.seed ^ (t as u64).wrapping_mul(0x5851_f42d_4c95_7f2d));
        let jitter = |o: Offset, noise: &mut Noise| {
            Offset::new(
                o.x_mm + setup.noise_mm * noise.gaussian(),
                o.y_mm + setup.noise_mm * noise.gaussian(),
                o.angle_deg + setup.noise_deg * noise.gaussian(),
            )
        };
        // `truth`: the reached gripper pose as an offset from the grasp pose.
        let mut truth = jitter(commanded, &mut noise);
        let mut path = vec![canonical(&truth, symmetry)];
        let mut steps = 0;
        let mut converged = false;
        let mut predict_s = 0.0;
        let mut first_error = None;
        let mut failed = false;
        let mut start = None;
        for k in 0..setup.servo.max_steps {
            let gripper = TablePose::identity().compose(&to_pose(&truth));
            let image = render_hand_view(
                &scene,
                gripper,
                s.light,
                setup.seed ^ ((t as u64) << 20) ^ (k as u64 + 1).wrapping_mul(0x9e37),
            )?;
            let (estimate, seconds) = estimator.estimate(&image, t, k)?;
            predict_s += seconds;
            let Some(estimate) = estimate else {
                // No estimate: no move, the sequence ends unconverged.
                steps += 1;
                failed = true;
                break;
            };
            let reached = to_offset(&offset_between(&TablePose::identity(), &gripper));
            if k == 0 {
                let c = canonical(&reached, symmetry);
                first_error = Some(Offset::new(
                    estimate.x_mm - c.x_mm,
                    estimate.y_mm - c.y_mm,
                    fuzzyvision::positioning::wrap_angle(
                        estimate.angle_deg - c.angle_deg,
                        symmetry,
                    ),
                ));
                if keep_starts {
                    start = Some((image.clone(), c, estimate));
                }
            }
            // The robot moves by the correction from where it actually is.
            let commanded = truth.compose(&estimate.correction());
            truth = jitter(commanded, &mut noise);
            steps += 1;
            path.push(canonical(&truth, symmetry));
            if estimate.x_mm.abs() < setup.servo.tolerance_mm
                && estimate.y_mm.abs() < setup.servo.tolerance_mm
                && estimate.angle_deg.abs() < setup.servo.tolerance_deg
            {
                converged = true;
                break;
            }
        }
        Ok(Trial {
            final_offset: canonical(&truth, symmetry),
            steps,
            converged,
            predict_s,
            path,
            first_error,
            failed,
            start,
        })
    };
    // A peer answers one request at a time: its trials run in order.
    let results: Vec<Trial> = match estimator {
        Estimator::Model(_) => (0..trials)
            .into_par_iter()
            .map(trial)
            .collect::<anyhow::Result<_>>()?,
        Estimator::Peer(_) => (0..trials).map(trial).collect::<anyhow::Result<_>>()?,
    };
    let n = results.len().max(1) as f64;
    let rms =
        |f: &dyn Fn(&Trial) -> f64| (results.iter().map(|r| f(r).powi(2)).sum::<f64>() / n).sqrt();
    // The first step's error over the sequences that had a first estimate.
    let first: Vec<Offset> = results.iter().filter_map(|r| r.first_error).collect();
    let first_rms = |f: &dyn Fn(&Offset) -> f64| {
        (first.iter().map(|o| f(o).powi(2)).sum::<f64>() / first.len() as f64).sqrt()
    };
    let mut steps: Vec<usize> = results.iter().map(|r| r.steps).collect();
    steps.sort_unstable();
    let median = if steps.is_empty() {
        0.0
    } else if steps.len() % 2 == 1 {
        steps[steps.len() / 2] as f64
    } else {
        (steps[steps.len() / 2 - 1] + steps[steps.len() / 2]) as f64 / 2.0
    };
    let total_steps: usize = steps.iter().sum();
    Ok(ScenarioResult {
        scenario: s.name.clone(),
        light: s.light.name(),
        trials: results.len(),
        rms_x_mm: rms(&|r| r.final_offset.x_mm),
        rms_y_mm: rms(&|r| r.final_offset.y_mm),
        rms_angle_deg: rms(&|r| r.final_offset.angle_deg),
        rms_converged: {
            let ok: Vec<&Offset> = results
                .iter()
                .filter(|r| r.converged)
                .map(|r| &r.final_offset)
                .collect();
            let m = ok.len() as f64;
            let f = |g: &dyn Fn(&Offset) -> f64| {
                (ok.iter().map(|o| g(o).powi(2)).sum::<f64>() / m).sqrt()
            };
            [f(&|o| o.x_mm), f(&|o| o.y_mm), f(&|o| o.angle_deg)]
        },
        mean_steps: total_steps as f64 / n,
        median_steps: median,
        converged: results.iter().filter(|r| r.converged).count(),
        failed: results.iter().filter(|r| r.failed).count(),
        reached: results
            .iter()
            .filter(|r| {
                r.final_offset.x_mm.abs() < setup.servo.tolerance_mm
                    && r.final_offset.y_mm.abs() < setup.servo.tolerance_mm
                    && r.final_offset.angle_deg.abs() < setup.servo.tolerance_deg
            })
            .count(),
        predict_ms_per_step: 1e3 * results.iter().map(|r| r.predict_s).sum::<f64>()
            / total_steps.max(1) as f64,
        first_step_rms: [
            first_rms(&|o| o.x_mm),
            first_rms(&|o| o.y_mm),
            first_rms(&|o| o.angle_deg),
        ],
        paper: s.paper,
        trajectories: results.iter().take(8).map(|r| r.path.clone()).collect(),
        starts: results.into_iter().filter_map(|r| r.start).collect(),
    })
}

fn parse_lights(s: &str) -> anyhow::Result<Vec<Light>> {
    if s == "all" {
        Ok(Light::ALL.to_vec())
    } else {
        Ok(vec![s.parse::<Light>()?])
    }
}

/// Runs `grasp simulate`.
pub fn run(a: SimulateArgs) -> anyhow::Result<()> {
    if a.trials == 0 {
        bail!("--trials must be at least 1");
    }
    if !(a.start_angle_fraction.is_finite() && (0.0..=0.5).contains(&a.start_angle_fraction)) {
        bail!("--start-angle-fraction must lie in [0, 0.5]");
    }
    for (n, v) in [("--noise-mm", a.noise_mm), ("--noise-deg", a.noise_deg)] {
        if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
            bail!("{n} must lie in [0, 10]");
        }
    }
    if !(a.range_mm.is_finite() && a.range_mm >= 0.0 && a.range_mm <= 40.0) {
        bail!("--range-mm must lie in [0, 40]");
    }
    let lights = parse_lights(&a.light)?;
    // Groups: one trained controller per part, several appearances.
    let groups: Vec<(&'static Part, Vec<Look>)> = if a.part == "all" {
        if a.controller.is_some() || a.save_controller.is_some() {
            bail!("--controller and --save-controller need a single --part");
        }
        let cube = find_part("cube")?;
        vec![
            (
                cube,
                vec![
                    ("yellow cube".into(), Colour::Yellow, None),
                    ("yellow cube 20% covered".into(), Colour::Yellow, Some(0.2)),
                    ("blue cube".into(), Colour::Blue, None),
                ],
            ),
            (
                find_part("screw_head")?,
                vec![("yellow screw head".into(), Colour::Yellow, None)],
            ),
            (
                find_part("slat3")?,
                vec![("3-hole slat".into(), Colour::Yellow, None)],
            ),
        ]
    } else {
        let part = find_part(&a.part)?;
        let colour = match &a.colour {
            Some(c) => c.parse::<Colour>()?,
            None => part.colour,
        };
        let mut name = format!("{} {}", colour.name(), part.name);
        if let Some(c) = a.cover {
            name.push_str(&format!(" {:.0}% covered", c * 100.0));
        }
        vec![(part, vec![(name, colour, a.cover)])]
    };
    let servo = ServoParams {
        max_steps: a.max_steps.max(1),
        ..ServoParams::default()
    };
    let hierarchy = !a.no_fine && !a.model.paper;
    let mut model_options = a.model.clone();
    if hierarchy && model_options.fine_range_mm.is_none() {
        model_options.fine_range_mm = Some(3.0);
    }
    if hierarchy && model_options.fine_components.is_none() {
        model_options.fine_components = Some(4);
    }
    if !hierarchy {
        model_options.fine_range_mm = None;
    }
    let mixed = if a.model.paper { 0 } else { a.mixed };
    let backgrounds: Vec<Background> = if a.background == "all" {
        Background::ALL.to_vec()
    } else {
        vec![a.background.parse::<Background>()?]
    };
    if a.controller.is_some() && backgrounds.len() > 1 {
        bail!("--controller needs a single --background");
    }
    let peer = match &a.peer_loop {
        None => None,
        Some(dir) => {
            if a.controller.is_some()
                || a.save_controller.is_some()
                || a.export_ecc.is_some()
                || a.json
            {
                bail!("--peer-loop trains nothing and speaks JSON lines on stdout: it cannot be combined with --controller, --save-controller, --export-ecc or --json");
            }
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let dir = dir
                .canonicalize()
                .with_context(|| format!("cannot resolve {}", dir.display()))?;
            Some(Mutex::new(Peer {
                dir,
                index: 0,
                input: Box::new(std::io::BufReader::new(std::io::stdin())),
                output: Box::new(std::io::stdout()),
            }))
        }
    };
    let mut all_results = Vec::new();
    let mut training = Vec::new();
    for &background in &backgrounds {
        for (part, looks) in &groups {
            let (model, n_images, seconds) = match &a.controller {
                _ if peer.is_some() => (None, 0, 0.0),
                Some(path) => (Some(super::read_model(path)?), 0, 0.0),
                None => {
                    let params = model_options.params(part.symmetry_deg)?;
                    let poses = plan(&plan_for(
                        part,
                        a.range_mm,
                        a.step_mm,
                        hierarchy,
                        mixed,
                        !a.model.paper && !a.square_grid,
                        a.fine_angle_step_deg,
                    ))?;
                    let samples = training_samples(part, &poses, background, a.seed)?;
                    let started = Instant::now();
                    // The dense near-optimum angles finer than the
                    // `FinePlan` default's step train the fine level only:
                    // the coarse level keeps the default plan's samples.
                    let coarse_step = FinePlan::default().angle_step_deg;
                    let fine_only: Vec<bool> = poses
                        .iter()
                        .map(|o| {
                            let k = o.angle_deg / coarse_step;
                            o.angle_deg.abs() < FinePlan::default().angle_range_deg + 1e-9
                                && o.x_mm.abs() <= FinePlan::default().range_mm + 1e-9
                                && o.y_mm.abs() <= FinePlan::default().range_mm + 1e-9
                                && (k - k.round()).abs() > 1e-6
                        })
                        .collect();
                    let model = params.fit_with_fine_only(&samples, &fine_only)?;
                    (Some(model), samples.len(), started.elapsed().as_secs_f64())
                }
            };
            if let (Some(path), Some(model)) = (&a.save_controller, &model) {
                write_atomically(path, model.to_json().as_bytes())?;
            }
            if model.is_some() {
                let refine = model
                    .as_ref()
                    .and_then(|m| m.angle_refinement())
                    .map(|r| r.fit_rms_deg());
                training.push(serde_json::json!({
                    "part": part.name, "background": background.name(), "images": n_images, "train_seconds": seconds,
                    "refine_fit": refine.map(|(rms, n)| serde_json::json!({"rms_deg": rms, "images": n})),
                }));
                if let (Some((rms, n)), false) = (refine, a.json) {
                    eprintln!(
                        "{}: angle refinement fitted on {n} images, RMS {rms:.3}°",
                        part.name
                    );
                }
            }
            let setup = TrialSetup {
                start: Offset::new(
                    a.range_mm,
                    a.range_mm,
                    a.start_angle_fraction * part.symmetry_deg,
                ),
                noise_mm: a.noise_mm,
                noise_deg: a.noise_deg,
                servo,
                seed: a.seed,
            };
            for (name, colour, cover) in looks {
                for &light in &lights {
                    let s = Scenario {
                        name: if background == Background::Plain {
                            name.clone()
                        } else {
                            format!("{name} on {}", background.name())
                        },
                        part,
                        colour: *colour,
                        cover: *cover,
                        light,
                        background,
                        paper: (background == Background::Plain)
                            .then(|| paper_value(name, light))
                            .flatten(),
                    };
                    let estimator = match (&model, &peer) {
                        (Some(m), _) => Estimator::Model(m),
                        (None, Some(p)) => {
                            start_peer_scenario(p, all_results.len(), &s, a.trials)?;
                            Estimator::Peer(p)
                        }
                        (None, None) => unreachable!("a model or a peer"),
                    };
                    let r = run_scenario(&estimator, &s, a.trials, &setup, a.export_ecc.is_some())
                        .with_context(|| format!("scenario {}, {} light", s.name, light.name()))?;
                    if let Some(p) = &peer {
                        lock(p)?.send(&serde_json::json!({
                            "type": "result", "index": all_results.len(), "result": &r,
                        }))?;
                    }
                    if !a.json {
                        eprintln!(
                        "{:<24} {:<8} rms x {:.3} mm  y {:.3} mm  α {:.3}°  steps mean {:.2} median {:.1}  converged {}/{}",
                        r.scenario, r.light, r.rms_x_mm, r.rms_y_mm, r.rms_angle_deg,
                        r.mean_steps, r.median_steps, r.converged, r.trials
                    );
                    }
                    all_results.push((s, r));
                }
            }
        }
    }
    let table = markdown_table(&all_results, &a);
    if let Some(p) = &peer {
        lock(p)?.send(&serde_json::json!({ "type": "done" }))?;
        // stdout is the protocol's: the table goes to stderr.
        eprintln!("{table}");
    } else if a.json {
        let results: Vec<&ScenarioResult> = all_results.iter().map(|(_, r)| r).collect();
        println!(
            "{}",
            serde_json::to_string(
                &serde_json::json!({ "training": training, "results": results })
            )?
        );
    } else {
        println!("{table}");
    }
    if let Some(path) = &a.report {
        let args: Vec<String> = std::env::args().skip(1).collect();
        let mut text = format!(
            "Command: `fuzzyvision {}` ({} threads)\n\n",
            args.join(" "),
            rayon::current_num_threads()
        );
        text.push_str(&table);
        let _ = writeln!(text, "\nTraining: {}", serde_json::to_string(&training)?);
        write_atomically(path, text.as_bytes())?;
    }
    if let Some(path) = &a.plot {
        write_atomically(path, trajectory_svg(&all_results).as_bytes())?;
    }
    if let Some(dir) = &a.export_ecc {
        export_ecc(dir, &all_results, &loop_args(&a))?;
    }
    Ok(())
}

/// The arguments that fix this run's closed loop (what `--peer-loop`
/// needs to repeat it with another estimator).
fn loop_args(a: &SimulateArgs) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--part".into(),
        a.part.clone(),
        "--light".into(),
        a.light.clone(),
        "--background".into(),
        a.background.clone(),
        "--trials".into(),
        a.trials.to_string(),
        "--range-mm".into(),
        a.range_mm.to_string(),
        "--start-angle-fraction".into(),
        a.start_angle_fraction.to_string(),
        "--noise-mm".into(),
        a.noise_mm.to_string(),
        "--noise-deg".into(),
        a.noise_deg.to_string(),
        "--max-steps".into(),
        a.max_steps.to_string(),
        "--seed".into(),
        a.seed.to_string(),
    ];
    if let Some(c) = &a.colour {
        v.extend(["--colour".into(), c.clone()]);
    }
    if let Some(c) = a.cover {
        v.extend(["--cover".into(), c.to_string()]);
    }
    v
}

fn lock(peer: &Mutex<Peer>) -> anyhow::Result<std::sync::MutexGuard<'_, Peer>> {
    peer.lock()
        .map_err(|_| anyhow::anyhow!("peer connection poisoned"))
}

/// Writes the scenario's reference image and tells the peer about the scenario.
fn start_peer_scenario(
    peer: &Mutex<Peer>,
    index: usize,
    s: &Scenario,
    trials: usize,
) -> anyhow::Result<()> {
    let mut p = lock(peer)?;
    p.index = index;
    let dir = p.scenario_dir();
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let reference = dir.join("reference.png");
    save_png(&reference, &reference_image(s)?)?;
    p.send(&serde_json::json!({
        "type": "scenario",
        "index": index,
        "scenario": s.name,
        "light": s.light.name(),
        "background": s.background.name(),
        "symmetry_deg": s.part.symmetry_deg,
        "px_per_mm": px_per_mm(s.part),
        "reference": reference,
        "trials": trials,
    }))
}

/// The direct-alignment peer's reference: the part in its own colour at the
/// grasp pose under optimal light, on the scenario's table.
fn reference_image(s: &Scenario) -> anyhow::Result<image::RgbImage> {
    let mut shot = HandShot::new(s.part.name)?;
    shot.background = s.background;
    Ok(shot.render()?.image)
}

/// The hand image's scale at the part's top face, pixels per mm.
fn px_per_mm(part: &Part) -> f64 {
    let f_px =
        192.0 * fuzzyvision_sim::camera::HAND_HEIGHT_MM / fuzzyvision_sim::camera::HAND_VIEW_MM;
    f_px / (fuzzyvision_sim::camera::HAND_HEIGHT_MM - part.height_mm)
}

fn markdown_table(results: &[(Scenario, ScenarioResult)], a: &SimulateArgs) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "| object | light | x [mm] | y [mm] | α [°] | paper x | paper y | paper α | steps mean | steps median | converged | reached | 1st-step x/y/α | predict ms/step |"
    );
    let _ = writeln!(
        t,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (_, r) in results {
        let p = r
            .paper
            .map(|p| {
                [
                    format!("{:.3}", p[0]),
                    format!("{:.3}", p[1]),
                    format!("{:.3}", p[2]),
                ]
            })
            .unwrap_or_else(|| ["–".into(), "–".into(), "–".into()]);
        let _ = writeln!(
            t,
            "| {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {:.2} | {:.1} | {}/{} | {}/{} | {:.2}/{:.2}/{:.2} | {:.3} |",
            r.scenario,
            r.light,
            r.rms_x_mm,
            r.rms_y_mm,
            r.rms_angle_deg,
            p[0],
            p[1],
            p[2],
            r.mean_steps,
            r.median_steps,
            r.converged,
            r.trials,
            r.reached,
            r.trials,
            r.first_step_rms[0],
            r.first_step_rms[1],
            r.first_step_rms[2],
            r.predict_ms_per_step
        );
    }
    let _ = writeln!(
        t,
        "\nRMS over {} sequences per scenario of the final offset (x, y in the part's frame, α modulo the symmetry); start at (±{r}, ±{r}) mm and ±{f}·S, execution noise σ = {} mm / {}° per move; stop when the estimate is below 0.5 mm / 1° (that last correction is applied) — \"converged\" — or after {} steps; \"reached\": the final true offset is below 0.5 mm / 1°. Training under optimal light only. predict ms/step: the CPU time of the thread running `predict` (one thread per trial; not the waiting for a core on a loaded machine).",
        a.trials,
        a.noise_mm,
        a.noise_deg,
        a.max_steps,
        r = a.range_mm,
        f = a.start_angle_fraction,
    );
    t
}

fn trajectory_svg(results: &[(Scenario, ScenarioResult)]) -> String {
    let (w, h) = (900.0, 420.0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    // Left: x–y paths (mm); right: |α| per step.
    let (lx, ly, lw, lh) = (50.0, 30.0, 340.0, 340.0);
    let (rx, ry, rw, rh) = (480.0, 30.0, 380.0, 340.0);
    let _ = writeln!(
        s,
        r#"<text x="{lx}" y="20">gripper offset x–y (mm), start → grasp pose</text>"#
    );
    let _ = writeln!(s, r#"<text x="{rx}" y="20">|α| (°) per step</text>"#);
    for (x, y, ww, hh) in [(lx, ly, lw, lh), (rx, ry, rw, rh)] {
        let _ = writeln!(
            s,
            r#"<rect x="{x}" y="{y}" width="{ww}" height="{hh}" fill="none" stroke="black"/>"#
        );
    }
    let colours = [
        "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
    ];
    let picked: Vec<&(Scenario, ScenarioResult)> = results
        .iter()
        .filter(|(s, _)| s.light == Light::Optimal || s.light == Light::Poor)
        .take(6)
        .collect();
    let max_mm = 12.0;
    let max_deg = picked
        .iter()
        .flat_map(|(_, r)| r.trajectories.iter().flatten())
        .map(|o| o.angle_deg.abs())
        .fold(1.0, f64::max);
    let max_steps = picked
        .iter()
        .flat_map(|(_, r)| r.trajectories.iter().map(|p| p.len()))
        .max()
        .unwrap_or(2)
        .max(2) as f64
        - 1.0;
    let px = |x: f64| lx + lw / 2.0 + x / max_mm * lw / 2.0;
    let py = |y: f64| ly + lh / 2.0 - y / max_mm * lh / 2.0;
    let _ = writeln!(
        s,
        r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="grey"/>"#,
        px(-max_mm),
        py(0.0),
        px(max_mm),
        py(0.0)
    );
    let _ = writeln!(
        s,
        r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="grey"/>"#,
        px(0.0),
        py(-max_mm),
        px(0.0),
        py(max_mm)
    );
    for (i, (sc, r)) in picked.iter().enumerate() {
        let c = colours[i % colours.len()];
        for path in r.trajectories.iter().take(4) {
            let pts: Vec<String> = path
                .iter()
                .map(|o| format!("{:.1},{:.1}", px(o.x_mm), py(o.y_mm)))
                .collect();
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.2"/>"#,
                pts.join(" ")
            );
            let pts: Vec<String> = path
                .iter()
                .enumerate()
                .map(|(k, o)| {
                    format!(
                        "{:.1},{:.1}",
                        rx + k as f64 / max_steps * rw,
                        ry + rh - o.angle_deg.abs() / max_deg * rh
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.2"/>"#,
                pts.join(" ")
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" fill="{c}">{} ({})</text>"#,
            rx + rw - 200.0,
            ry + 20.0 + 16.0 * i as f64,
            sc.name,
            sc.light.name()
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}">±{max_mm} mm</text>"#,
        lx,
        ly + lh + 18.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}">step 0 … {max_steps}; top = {max_deg:.0}°</text>"#,
        rx,
        ry + rh + 18.0
    );
    let _ = writeln!(s, "</svg>");
    s
}

#[derive(Serialize)]
struct EccImage {
    file: String,
    truth: Offset,
    ours_single_shot: Offset,
}

#[derive(Serialize)]
struct EccScenario {
    scenario: String,
    light: &'static str,
    symmetry_deg: f64,
    reference: String,
    px_per_mm: f64,
    ours: ScenarioSummary,
    /// The `grasp simulate` arguments of this run's closed loop (scenarios,
    /// starts, noise, step limit, seed): `--peer-loop` with these runs a
    /// peer through the same loop.
    loop_args: Vec<String>,
    images: Vec<EccImage>,
}

#[derive(Serialize)]
struct ScenarioSummary {
    rms_x_mm: f64,
    rms_y_mm: f64,
    rms_angle_deg: f64,
    first_step_rms: [f64; 3],
    predict_ms_per_step: f64,
    mean_steps: f64,
    median_steps: f64,
    converged: usize,
    reached: usize,
    trials: usize,
}

fn save_png(path: &Path, image: &image::RgbImage) -> anyhow::Result<()> {
    image
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Writes, per scenario, the start images with their true offsets and our
/// single-shot estimates, plus the reference image (the part's own colour at
/// the grasp pose, optimal light) and the image scale at the part's top face.
fn export_ecc(
    dir: &Path,
    results: &[(Scenario, ScenarioResult)],
    loop_args: &[String],
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut index = Vec::new();
    for (k, (s, r)) in results.iter().enumerate() {
        let sub = format!("s{k:02}");
        std::fs::create_dir_all(dir.join(&sub))?;
        save_png(&dir.join(&sub).join("reference.png"), &reference_image(s)?)?;
        let mut images = Vec::new();
        for (i, (img, truth, est)) in r.starts.iter().enumerate() {
            let file = format!("{sub}/start{i:03}.png");
            save_png(&dir.join(&file), img)?;
            images.push(EccImage {
                file,
                truth: *truth,
                ours_single_shot: *est,
            });
        }
        index.push(EccScenario {
            scenario: s.name.clone(),
            light: s.light.name(),
            symmetry_deg: s.part.symmetry_deg,
            reference: format!("{sub}/reference.png"),
            px_per_mm: px_per_mm(s.part),
            ours: ScenarioSummary {
                rms_x_mm: r.rms_x_mm,
                rms_y_mm: r.rms_y_mm,
                rms_angle_deg: r.rms_angle_deg,
                first_step_rms: r.first_step_rms,
                predict_ms_per_step: r.predict_ms_per_step,
                mean_steps: r.mean_steps,
                median_steps: r.median_steps,
                converged: r.converged,
                reached: r.reached,
                trials: r.trials,
            },
            loop_args: loop_args.to_vec(),
            images,
        });
    }
    write_atomically(
        &dir.join("index.json"),
        serde_json::to_string_pretty(&index)?.as_bytes(),
    )?;
    Ok(())
}
