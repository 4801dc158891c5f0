//! One complete run on one scene: scene camera → reference points → recognition →
//! target choice → coarse move → fine-positioning → grasp.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{bail, Context};
use fuzzyvision::positioning::Offset;
use fuzzyvision::robot::{
    above_relations, choose_target, clip_image, graspable, isolate_target, top_height_mm, Above,
    EdgeMask, ErrorStats, IsolateParams, TableMapping, TargetChoice, Touch,
};
use fuzzyvision_sim::{find_part, render_scene, Light, Part, Scene, TablePose};
use image::RgbImage;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::cache::{Cache, CacheKey};
use super::engines::{
    plan_params, positioning_params, train_positioner, FinePositioner, SceneRecogniser, SceneView,
};
use super::world::{self, Arm, Imperfections, Rng};
use super::Stages;

/// How the target is picked.
#[derive(Debug, Clone)]
pub enum TargetSpec {
    /// A graspable instance of this part.
    Part(String),
    /// A random graspable recognised instance of any of these parts.
    Random(Vec<String>),
}

/// How the hand-camera images are clipped to the target with the recogniser's outlines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClipMode {
    /// Keep only the target: its recognised outline, widened, and in it only
    /// the connected coloured region of the target's own hue (neighbouring and
    /// underlying parts painted as table, like the training images).
    Isolate,
    /// Keep only the target's surroundings (its recognised outline, widened).
    Target,
    /// Paint over the other recognised parts.
    Others,
    /// No clipping.
    None,
}

/// Settings of a run.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The target rule.
    pub target: TargetSpec,
    /// Light of the hand camera.
    pub light: Light,
    /// Step limit of the fine-positioning loop.
    pub max_steps: usize,
    /// Servo loop stops when the estimate is below this, mm.
    pub servo_tolerance_mm: f64,
    /// Servo loop stops when the estimate is below this, degrees.
    pub servo_tolerance_deg: f64,
    /// Gripper tolerance: the grasp succeeds within this distance, mm.
    pub grip_tolerance_mm: f64,
    /// Gripper tolerance: the grasp succeeds within this angle, degrees.
    pub grip_tolerance_deg: f64,
    /// Touch a second plane of reference points (height correction).
    pub height_correction: bool,
    /// Robot and sensor noise.
    pub imperfections: Imperfections,
    /// Keep images for the report.
    pub keep_images: bool,
    /// How hand images are clipped with the recogniser's outlines.
    pub clip: ClipMode,
    /// Seed of the run's noise (touch, motion, hand-camera sensor).
    pub seed: u64,
}

/// What the demo has learned: the recogniser and the grasp controllers.
pub struct Learned {
    /// The recogniser.
    pub recogniser: SceneRecogniser,
    controllers: BTreeMap<String, FinePositioner>,
    cache: Cache,
    train_seed: u64,
    verbose: bool,
}

impl Learned {
    /// Wraps a recogniser; controllers are trained (or loaded) on first use.
    pub fn new(
        recogniser: SceneRecogniser,
        cache: Cache,
        train_seed: u64,
        verbose: bool,
    ) -> Learned {
        Learned {
            recogniser,
            controllers: BTreeMap::new(),
            cache,
            train_seed,
            verbose,
        }
    }

    /// The cache key of a part's controller.
    fn controller_key(&self, part: &Part) -> anyhow::Result<CacheKey> {
        Ok(CacheKey::new(format!(
            "grasp controller of {}: plan {}; params {}; seed {}",
            part.name,
            serde_json::to_string(&plan_params(part))?,
            serde_json::to_string(&positioning_params(part))?,
            self.train_seed
        )))
    }

    /// Loads or trains the controller of `part`.
    pub fn prepare_controller(&mut self, part: &'static Part) -> anyhow::Result<()> {
        if self.controllers.contains_key(part.name) {
            return Ok(());
        }
        let key = self.controller_key(part)?;
        let t = Instant::now();
        let pos = match self.cache.controller(part.name, &key) {
            Ok((model, hand_eye)) => {
                if self.verbose {
                    println!(
                        "      grasp controller of {}: loaded from {}",
                        part.name,
                        self.cache.controller_path(part.name).display()
                    );
                }
                FinePositioner::new(model, hand_eye)
            }
            Err(miss) => {
                let bar = progress(
                    self.verbose,
                    0,
                    &format!("training the {} controller", part.name),
                );
                let pos = train_positioner(part, self.train_seed, &bar)?;
                bar.finish_and_clear();
                self.cache
                    .store_controller(part.name, pos.model(), pos.hand_eye(), &key)?;
                if self.verbose {
                    println!(
                        "      grasp controller of {}: {miss} → trained from simulated hand images in {:.1} s, saved to {}",
                        part.name,
                        t.elapsed().as_secs_f64(),
                        self.cache.controller_path(part.name).display()
                    );
                }
                pos
            }
        };
        self.controllers.insert(part.name.to_string(), pos);
        Ok(())
    }

    fn controller(&self, name: &str) -> Option<&FinePositioner> {
        self.controllers.get(name)
    }
}

/// A progress bar on stderr (hidden when not verbose or not a terminal).
pub fn progress(verbose: bool, len: u64, msg: &str) -> ProgressBar {
    if !verbose {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("      {msg} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(msg.to_string());
    bar
}

/// One step of the fine-positioning loop.
#[derive(Debug, Clone, Serialize)]
pub struct Step {
    /// True gripper error before the step (part frame: x mm, y mm, angle deg).
    pub error_before: [f64; 3],
    /// The controller's estimate of that offset.
    pub estimate: Offset,
    /// The hand-camera image of the step.
    #[serde(skip)]
    pub image: Option<RgbImage>,
    /// The same, clipped to the target with the recogniser's outlines of the other parts.
    #[serde(skip)]
    pub clipped: Option<RgbImage>,
    /// Pixels painted over by the clipping.
    pub clipped_px: usize,
}

/// Everything a run produced.
pub struct Outcome {
    /// The scene image.
    pub scene_image: Option<RgbImage>,
    /// The recogniser's view of it.
    pub view: SceneView,
    /// The table mapping.
    pub mapping: TableMapping,
    /// The touched reference points it was fitted on.
    pub touches: Vec<Touch>,
    /// Error on held-out points, mm.
    pub check_error: ErrorStats,
    /// Error on the same held-out points of a table-plane-only mapping, mm.
    pub table_plane_error: ErrorStats,
    /// Stacking evidence.
    pub relations: Vec<Above>,
    /// Per recognised part: nothing recognised lies on it.
    pub graspable: Vec<bool>,
    /// The chosen target (index into `view.parts`).
    pub target: usize,
    /// Its estimated top-face height, mm.
    pub target_height_mm: f64,
    /// Its true top-face height, mm (scoring only), if the target is a real part.
    pub true_height_mm: Option<f64>,
    /// The coarse gripper pose commanded.
    pub coarse_pose: TablePose,
    /// True error after the coarse move (part frame).
    pub coarse_error: Option<[f64; 3]>,
    /// The loop's steps.
    pub steps: Vec<Step>,
    /// Whether the loop's last estimate was within the servo tolerance.
    pub converged: bool,
    /// The final true error (part frame), if the target is a real part.
    pub final_error: Option<[f64; 3]>,
    /// Parts truly lying on the target.
    pub lying_on_target: Vec<&'static str>,
    /// The grasp succeeded.
    pub success: bool,
    /// Why not, if not.
    pub failure: Option<String>,
    /// Recognition recall: (found, relevant) truth instances.
    pub recall: (usize, usize),
    /// Recognition precision: (correct, all) detections.
    pub precision: (usize, usize),
    /// Time per stage, ms.
    pub stage_ms: Vec<(String, f64)>,
    /// Of the fine-positioning time: the simulator's hand-image rendering, ms.
    pub hand_render_ms: f64,
}

/// Centre tolerance for matching a detection to a truth instance, px.
const MATCH_PX: f64 = 12.0;
/// Margin around the other parts' outlines when clipping hand images, px.
const CLIP_MARGIN_PX: f64 = 4.0;
/// Margin around the target's outline kept when clipping to the target, px.
const KEEP_MARGIN_PX: f64 = 10.0;
/// Height of the second plane of reference points, mm.
const UPPER_PLANE_MM: f64 = 40.0;

/// Why a scene offered no target (the run stops with this message).
pub struct NoTarget(pub String);

impl std::fmt::Display for NoTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::fmt::Debug for NoTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for NoTarget {}

fn part_height(name: &str) -> Option<f64> {
    fuzzyvision_sim::part(name).map(|p| p.height_mm)
}

/// Runs the complete task on `scene`.
pub fn run_scene(
    scene: Scene,
    learned: &mut Learned,
    s: &Settings,
    stages: &mut Stages,
) -> anyhow::Result<Outcome> {
    let mut rng = Rng::new(s.seed);

    // 1. scene camera
    let rendered = stages.run("scene camera", || {
        let r = render_scene(&scene)?;
        let msg = format!(
            "took a {}×{} top view of the table ({} parts, {} background)",
            r.image.width(),
            r.image.height(),
            r.truth.instances.len(),
            format!("{:?}", scene.background).to_lowercase()
        );
        Ok((r, msg))
    })?;
    let truth = &rendered.truth;

    // 2. reference points → table mapping
    let (mapping, touches, check_error, table_plane_error) = stages.run("reference points", || {
        let heights: &[f64] = if s.height_correction { &[0.0, UPPER_PLANE_MM] } else { &[0.0] };
        let touches = world::touch(
            &scene.camera,
            &world::reference_points(heights),
            s.imperfections.touch_noise_px,
            &mut rng,
        );
        let mapping = TableMapping::fit(&touches).context("fitting the scene-camera-to-table mapping")?;
        let checks = world::touch(
            &scene.camera,
            &world::check_points(20, 25.0, &mut rng),
            s.imperfections.touch_noise_px,
            &mut rng,
        );
        let err = ErrorStats::of(&mapping.residuals_mm(&checks)?);
        let lower: Vec<Touch> = touches.iter().filter(|t| t.table_mm[2] == 0.0).copied().collect();
        let flat = TableMapping::fit(&lower)?;
        let flat_err = ErrorStats::of(&flat.residuals_mm(&checks)?);
        let msg = format!(
            "touched {} points ({}), homography table_from_image by DLT; held-out error {:.2} mm rms, {:.2} mm max{}",
            touches.len(),
            if mapping.corrects_height() { "on the table and 40 mm above: height-corrected" } else { "on the table only" },
            err.rms_mm,
            err.max_mm,
            if mapping.corrects_height() {
                format!(" (table plane only: {:.2} mm rms)", flat_err.rms_mm)
            } else {
                String::new()
            }
        );
        Ok(((mapping, touches, err, flat_err), msg))
    })?;

    // 3. recognition
    let view = stages.run("recognition", || {
        let v = learned.recogniser.recognise(&rendered.image)?;
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for p in &v.parts {
            *counts.entry(p.part.as_str()).or_default() += 1;
        }
        let list: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
        let msg = format!(
            "{} parts recognised ({}) from {} hypotheses",
            v.parts.len(),
            if list.is_empty() {
                "none".into()
            } else {
                list.join(", ")
            },
            v.hypotheses
        );
        Ok((v, msg))
    })?;
    let known = learned.recogniser.parts();
    let relevant: Vec<_> = truth
        .instances
        .iter()
        .filter(|t| t.known && t.visible_fraction >= 0.5 && known.contains(&t.part))
        .collect();
    let found = relevant
        .iter()
        .filter(|t| {
            view.parts.iter().any(|p| {
                p.part == t.part
                    && (p.center_px[0] - t.centre_px[0]).hypot(p.center_px[1] - t.centre_px[1])
                        <= MATCH_PX
            })
        })
        .count();
    let correct = view
        .parts
        .iter()
        .filter(|p| world::match_truth(truth, &p.part, p.center_px, MATCH_PX).is_some())
        .count();

    // 4. target choice
    let (relations, free, target) = stages.run("target choice", || {
        let mask = view
            .edges
            .as_ref()
            .map(EdgeMask::from_edges)
            .context("the recogniser kept no edges")?;
        let relations = above_relations(&view.parts, &mask);
        let free = graspable(view.parts.len(), &relations);
        let seen: Vec<&str> = view.parts.iter().map(|p| p.part.as_str()).collect();
        let index = match &s.target {
            TargetSpec::Part(name) => match choose_target(&view.parts, &free, name) {
                TargetChoice::Chosen { index } => index,
                TargetChoice::NotSeen => {
                    return Err(NoTarget(format!(
                        "target `{name}` is not in the scene: no {name} was recognised (recognised: {})",
                        if seen.is_empty() { "nothing".into() } else { seen.join(", ") }
                    ))
                    .into())
                }
                TargetChoice::NoneGraspable { seen } => {
                    return Err(NoTarget(format!(
                        "target `{name}`: {seen} recognised, but every one has another part lying on it"
                    ))
                    .into())
                }
            },
            TargetSpec::Random(parts) => {
                let cands: Vec<usize> = (0..view.parts.len())
                    .filter(|&i| free[i] && parts.contains(&view.parts[i].part))
                    .collect();
                if cands.is_empty() {
                    return Err(NoTarget(format!(
                        "no graspable {} was recognised",
                        parts.join(" or ")
                    ))
                    .into());
                }
                cands[rng.index(cands.len())]
            }
        };
        let p = &view.parts[index];
        let below: Vec<&str> = relations
            .iter()
            .filter(|r| r.upper == index)
            .map(|r| view.parts[r.lower].part.as_str())
            .collect();
        let msg = format!(
            "{} graspable of {} recognised; target: the {} at ({:.0}, {:.0}) px, score {:.2}{}",
            free.iter().filter(|f| **f).count(),
            view.parts.len(),
            p.part,
            p.center_px[0],
            p.center_px[1],
            p.score,
            if below.is_empty() { String::new() } else { format!(", lying on a {}", below.join(" and a ")) }
        );
        Ok(((relations, free, index), msg))
    })?;
    let target_name = view.parts[target].part.clone();
    let target_part = find_part(&target_name)?;
    let symmetry = target_part.symmetry_deg;
    let truth_target =
        world::match_truth(truth, &target_name, view.parts[target].center_px, MATCH_PX);

    // the controller (cached, or trained now: not part of the per-trial time)
    learned.prepare_controller(target_part)?;

    // 5. coarse move
    let mut arm = Arm::new(s.imperfections, s.seed ^ 0x5151);
    let (coarse_pose, target_height_mm) = stages.run("coarse move", || {
        let h = top_height_mm(target, &view.parts, &relations, &part_height);
        let p = &view.parts[target];
        let [x, y, a] = mapping.table_pose(p.center_px, p.angle_deg, h)?;
        let pose = TablePose::new(x, y, a);
        arm.move_to(pose);
        let msg = format!(
            "gripper to ({x:.1}, {y:.1}) mm, {a:.1}° (top face at {h:.0} mm){}",
            truth_target
                .map(|t| {
                    let e = world::grasp_error(&t.pose, &arm.reached, symmetry);
                    format!("; true offset ({:.1}, {:.1}) mm, {:.1}°", e[0], e[1], e[2])
                })
                .unwrap_or_default()
        );
        Ok(((pose, h), msg))
    })?;
    let coarse_error = truth_target.map(|t| world::grasp_error(&t.pose, &arm.reached, symmetry));

    // 6. fine positioning
    let controller = learned
        .controller(&target_name)
        .context("no controller for the target")?;
    let mut hand_render_ms = 0.0;
    let (steps, converged) = stages.run("fine positioning", || {
        let mut steps = Vec::new();
        let mut converged = false;
        // the other parts' and the target's outlines on the table (the
        // recogniser's image outlines through the mapping, at their heights)
        let on_table = |i: usize| -> Vec<[f64; 2]> {
            let h = top_height_mm(i, &view.parts, &relations, &part_height);
            view.parts[i]
                .outline_px
                .iter()
                .filter_map(|p| mapping.table_point(*p, h).ok())
                .collect()
        };
        let others: Vec<Vec<[f64; 2]>> = (0..view.parts.len())
            .filter(|&i| i != target)
            .map(on_table)
            .collect();
        let own = on_table(target);
        // where the robot believes the gripper is (it never sees the truth)
        let mut believed = coarse_pose;
        for k in 0..s.max_steps {
            let t = Instant::now();
            let image = arm.look(
                &scene,
                s.light,
                s.seed.wrapping_mul(31).wrapping_add(k as u64 + 1),
            )?;
            hand_render_ms += t.elapsed().as_secs_f64() * 1e3;
            let error_before = truth_target
                .map(|t| world::grasp_error(&t.pose, &arm.reached, symmetry))
                .unwrap_or([f64::NAN; 3]);
            let (clipped, clipped_px) = if s.clip != ClipMode::None {
                let he = controller.hand_eye();
                let g = [believed.x_mm, believed.y_mm, believed.angle_deg];
                let to_hand = |poly: &Vec<[f64; 2]>| -> Vec<[f64; 2]> {
                    poly.iter().filter_map(|p| he.project(g, *p)).collect()
                };
                let keep = vec![to_hand(&own)];
                let (w, h) = (image.width() as f64, image.height() as f64);
                let erase: Vec<Vec<[f64; 2]>> = match s.clip {
                    ClipMode::Others => others.iter().map(to_hand).collect(),
                    _ => vec![vec![[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]],
                };
                let margin = match s.clip {
                    ClipMode::Others => CLIP_MARGIN_PX,
                    _ => KEEP_MARGIN_PX,
                };
                let mut c = image.clone();
                let n = if s.clip == ClipMode::Isolate {
                    let iso = isolate_target(
                        &mut c,
                        &keep[0],
                        &IsolateParams {
                            margin_px: KEEP_MARGIN_PX,
                            ..IsolateParams::default()
                        },
                    );
                    iso.painted_px
                } else {
                    clip_image(&mut c, &erase, &keep, margin, [128, 128, 128])
                };
                (Some(c), n)
            } else {
                (None, 0)
            };
            let estimate = controller.estimate(clipped.as_ref().unwrap_or(&image), None)?;
            let c = estimate.correction();
            let motion = TablePose::new(c.x_mm, c.y_mm, c.angle_deg);
            arm.move_by(motion);
            believed = believed.compose(&motion);
            steps.push(Step {
                error_before,
                estimate,
                image: s.keep_images.then_some(image),
                clipped: clipped.filter(|_| s.keep_images),
                clipped_px,
            });
            if estimate.x_mm.abs() < s.servo_tolerance_mm
                && estimate.y_mm.abs() < s.servo_tolerance_mm
                && estimate.angle_deg.abs() < s.servo_tolerance_deg
            {
                converged = true;
                break;
            }
        }
        let last = steps
            .last()
            .map(|st: &Step| st.estimate)
            .unwrap_or_default();
        let msg = format!(
            "{} steps, {}; last estimate ({:.2}, {:.2}) mm, {:.2}°",
            steps.len(),
            if converged {
                "converged"
            } else {
                "step limit reached"
            },
            last.x_mm,
            last.y_mm,
            last.angle_deg
        );
        Ok(((steps, converged), msg))
    })?;

    // 7. grasp
    let (final_error, lying, success, failure) = stages.run("grasp", || {
        let Some(t) = truth_target else {
            let msg = "FAILED: the target was not a real part (a false detection)".to_string();
            return Ok(((None, Vec::new(), false, Some(msg.clone())), msg));
        };
        let e = world::grasp_error(&t.pose, &arm.reached, symmetry);
        let lying = world::lying_on(&scene, t.index);
        let dist = e[0].hypot(e[1]);
        let within = dist <= s.grip_tolerance_mm && e[2].abs() <= s.grip_tolerance_deg;
        let failure = if !lying.is_empty() {
            Some(format!("the target is not free: a {} lies on it", lying.join(" and a ")))
        } else if !within {
            Some(format!(
                "final pose off by {dist:.2} mm and {:.2}° (tolerance {} mm, {}°)",
                e[2].abs(),
                s.grip_tolerance_mm,
                s.grip_tolerance_deg
            ))
        } else {
            None
        };
        let msg = match &failure {
            None => format!(
                "GRASPED: final offset ({:.2}, {:.2}) mm, {:.2}° — within the gripper's tolerance ({} mm, {}°); the target was free",
                e[0], e[1], e[2], s.grip_tolerance_mm, s.grip_tolerance_deg
            ),
            Some(f) => format!("FAILED: {f}"),
        };
        Ok(((Some(e), lying, failure.is_none(), failure), msg))
    })?;

    let n_detections = view.parts.len();
    Ok(Outcome {
        scene_image: s.keep_images.then(|| rendered.image.clone()),
        view,
        mapping,
        touches,
        check_error,
        table_plane_error,
        relations,
        graspable: free,
        target,
        target_height_mm,
        true_height_mm: truth_target.map(|t| t.top_z_mm),
        coarse_pose,
        coarse_error,
        steps,
        converged,
        final_error,
        lying_on_target: lying,
        success,
        failure,
        recall: (found, relevant.len()),
        precision: (correct, n_detections),
        stage_ms: stages.take(),
        hand_render_ms,
    })
}

/// Checks a requested target part before anything is learned.
pub fn check_target_name(name: &str) -> anyhow::Result<&'static Part> {
    match fuzzyvision_sim::part(name) {
        Some(p) if p.known => Ok(p),
        Some(_) => bail!(
            "target `{name}` is one of the unknown (never modelled) objects; choose a known part"
        ),
        None => {
            let names: Vec<&str> = fuzzyvision_sim::known_parts().map(|p| p.name).collect();
            bail!(
                "unknown target part `{name}` (known parts: {})",
                names.join(", ")
            )
        }
    }
}
