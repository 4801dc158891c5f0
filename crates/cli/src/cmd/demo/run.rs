//! One complete run on one scene: scene camera → reference points → recognition →
//! target choice → coarse move → fine-positioning → grasp.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{bail, Context};
use fuzzyvision::positioning::Offset;
use fuzzyvision::robot::{
    above_relations, choose_target, clip_image, covering_relations, dominant_hue, graspable,
    isolate_target, register_outline, silhouette_px, top_height_mm, Above, EdgeMask, ErrorStats,
    HueMask, IsolateParams, SeenPart, TableMapping, TargetChoice, Touch,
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
    /// Guard the fine-positioning loop: undo steps the model sees make
    /// things worse, stop when the estimate is within the tolerance, bound
    /// the corrections by the coarse move's uncertainty.
    pub guard: bool,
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
    /// The model's estimate here was worse than at the best pose before:
    /// the step that led here was undone.
    pub rejected: bool,
}

/// The hand camera's first look after the coarse move.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Approach {
    /// The target's top-face height used from here on, mm.
    pub height_mm: f64,
    /// The height whose placement along the scene camera's ray fitted the
    /// hand image best, mm (`None`: no look, e.g. an uncoloured target).
    pub ray_height_mm: Option<f64>,
    /// Score of that placement (inside minus ring fraction of the target's colour).
    pub score: f64,
    /// Score of the best placement at the estimated height.
    pub expected_score: f64,
    /// The corrected gripper pose, if the look moved the gripper.
    pub moved: Option<TablePose>,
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
    /// Stacking evidence (top-face outlines: which part lies on which).
    pub relations: Vec<Above>,
    /// Covering evidence (silhouettes: which part's side wall hides which).
    pub covering: Vec<Above>,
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
    /// The hand camera's first look (height along the viewing ray).
    pub approach: Approach,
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
/// The first look searches the target this much above the estimated top face, mm.
const RAY_SEARCH_MM: f64 = 30.0;
/// Half-width of the window searched around each expected placement, px.
const WINDOW_PX: i32 = 3;
/// Ring just outside a registered outline that is kept when isolating, px.
const RING_PX: f64 = 3.0;
/// A placement along the ray must beat the expected one by this much.
const CLEARLY_BETTER: f64 = 0.1;
/// A placement with a lower score is not trusted.
const MIN_REGISTRATION_SCORE: f64 = 0.4;
/// The loop stops when undone steps have halved the gain below this.
const MIN_GAIN: f64 = 0.2;
/// Largest angle correction away from the approach pose, degrees.
const MAX_CORRECTION_DEG: f64 = 5.0;

/// The sanity bound of the loop's corrections, mm: three times the coarse
/// move's position uncertainty at the target — the mapping's largest
/// held-out error plus two scene-camera pixels of recognition error at the
/// target's height — and at least 2.5 mm.
fn correction_limit_mm(
    mapping: &TableMapping,
    check: &ErrorStats,
    center_px: [f64; 2],
    z_mm: f64,
) -> f64 {
    let px_mm = match (
        mapping.table_point(center_px, z_mm),
        mapping.table_point([center_px[0] + 1.0, center_px[1] + 1.0], z_mm),
    ) {
        (Ok(a), Ok(b)) => (a[0] - b[0]).hypot(a[1] - b[1]) / std::f64::consts::SQRT_2,
        _ => 1.0,
    };
    (3.0 * (check.max_mm + 2.0 * px_mm)).max(2.5)
}

/// `motion` (in the gripper frame, from `at`) limited so that the pose it
/// reaches stays within `limit_mm` and `limit_deg` of `start`.
fn bounded(
    start: TablePose,
    at: TablePose,
    motion: TablePose,
    limit_mm: f64,
    limit_deg: f64,
) -> TablePose {
    let to = at.compose(&motion);
    let rel = start.inverse().compose(&to);
    let d = rel.x_mm.hypot(rel.y_mm);
    let (mut x, mut y, mut a) = (rel.x_mm, rel.y_mm, rel.angle_deg);
    if d > limit_mm {
        x *= limit_mm / d;
        y *= limit_mm / d;
    }
    a = a.clamp(-limit_deg, limit_deg);
    let clamped = start.compose(&TablePose::new(x, y, a));
    at.inverse().compose(&clamped)
}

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

/// What a run had produced when it stopped (for the report of a failed run).
#[derive(Default)]
pub struct Partial {
    /// The scene image (kept with `keep_images`).
    pub scene_image: Option<RgbImage>,
    /// The recognised parts.
    pub parts: Vec<SeenPart>,
    /// The recogniser's edges and features (kept with `keep_images`).
    pub edges: Option<fuzzyvision::edges::Edges>,
    /// Fitted features.
    pub features: Option<fuzzyvision::features::Features>,
    /// The touched reference points.
    pub touches: Vec<Touch>,
    /// Time per stage so far, ms.
    pub stage_ms: Vec<(String, f64)>,
}

/// Runs the complete task on `scene`; if it stops early, `partial` holds
/// what it had produced (and the stage times).
pub fn run_scene(
    scene: Scene,
    learned: &mut Learned,
    s: &Settings,
    stages: &mut Stages,
    partial: &mut Partial,
) -> anyhow::Result<Outcome> {
    let r = run_scene_inner(scene, learned, s, stages, partial);
    if r.is_err() {
        partial.stage_ms = stages.take();
    }
    r
}

fn run_scene_inner(
    scene: Scene,
    learned: &mut Learned,
    s: &Settings,
    stages: &mut Stages,
    partial: &mut Partial,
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
    if s.keep_images {
        partial.scene_image = Some(rendered.image.clone());
    }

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
        for p in v.targets() {
            *counts.entry(p.part.as_str()).or_default() += 1;
        }
        let list: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
        let declined = v.parts.len() - v.targets().len();
        let msg = format!(
            "{} parts recognised ({}){} from {} hypotheses",
            v.targets().len(),
            if list.is_empty() {
                "none".into()
            } else {
                list.join(", ")
            },
            if declined > 0 {
                format!(", {declined} more declined as ambiguous (obstacles, not targets)")
            } else {
                String::new()
            },
            v.hypotheses
        );
        Ok((v, msg))
    })?;
    partial.touches = touches.clone();
    partial.parts = view.parts.clone();
    if s.keep_images {
        partial.edges = view.edges.clone();
        partial.features = view.features.clone();
    }
    let known = learned.recogniser.parts();
    let relevant: Vec<_> = truth
        .instances
        .iter()
        .filter(|t| t.known && t.visible_fraction >= 0.5 && known.contains(&t.part))
        .collect();
    let found = relevant
        .iter()
        .filter(|t| {
            view.targets().iter().any(|p| {
                p.part == t.part
                    && (p.center_px[0] - t.centre_px[0]).hypot(p.center_px[1] - t.centre_px[1])
                        <= MATCH_PX
            })
        })
        .count();
    let correct = view
        .targets()
        .iter()
        .filter(|p| world::match_truth(truth, &p.part, p.center_px, MATCH_PX).is_some())
        .count();

    // 4. target choice
    let (relations, covering, free, target) = stages.run("target choice", || {
        let mask = view
            .edges
            .as_ref()
            .map(EdgeMask::from_edges)
            .context("the recogniser kept no edges")?;
        let relations = above_relations(&view.parts, &mask);
        // Graspable also means not hidden behind another part's side wall
        // (oblique views): silhouettes of the parts as if lying on the table.
        // Heights still follow the top-face relations alone.
        let silhouettes: Vec<Vec<[f64; 2]>> = view
            .parts
            .iter()
            .map(|p| silhouette_px(&p.outline_px, &mapping, part_height(&p.part).unwrap_or(0.0), 0.0))
            .collect();
        let covering = covering_relations(&view.parts, &silhouettes, &mask);
        let mut blocking = relations.clone();
        blocking.extend(covering.iter().copied());
        let free = graspable(view.parts.len(), &blocking);
        // the declined ones are obstacles above, never targets
        let targets = view.targets();
        let seen: Vec<&str> = targets.iter().map(|p| p.part.as_str()).collect();
        let index = match &s.target {
            TargetSpec::Part(name) => match choose_target(targets, &free[..targets.len()], name) {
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
                let cands: Vec<usize> = (0..targets.len())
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
        Ok(((relations, covering, free, index), msg))
    })?;
    let target_name = view.parts[target].part.clone();
    let target_part = find_part(&target_name)?;
    let symmetry = target_part.symmetry_deg;
    let truth_target =
        world::match_truth(truth, &target_name, view.parts[target].center_px, MATCH_PX);

    // the controller (cached, or trained now: not part of the per-trial time)
    learned.prepare_controller(target_part)?;

    // 5. coarse move (and the hand camera's first look along the viewing ray)
    let controller = learned
        .controller(&target_name)
        .context("no controller for the target")?;
    let iso = IsolateParams {
        // the target's colour as the recogniser saw it in the scene image
        hue_deg: if s.clip == ClipMode::Isolate {
            dominant_hue(
                &rendered.image,
                &view.parts[target].outline_px,
                &IsolateParams::default(),
            )
        } else {
            None
        },
        ..IsolateParams::default()
    };
    let mut arm = Arm::new(s.imperfections, s.seed ^ 0x5151);
    let mut hand_render_ms = 0.0;
    let (coarse_pose, target_height_mm, approach) = stages.run("coarse move", || {
        let h = top_height_mm(target, &view.parts, &relations, &part_height);
        let p = &view.parts[target];
        let [x, y, a] = mapping.table_pose(p.center_px, p.angle_deg, h)?;
        let pose = TablePose::new(x, y, a);
        arm.move_to(pose);
        let truth_note = |arm: &Arm| {
            truth_target
                .map(|t| {
                    let e = world::grasp_error(&t.pose, &arm.reached, symmetry);
                    format!("; true offset ({:.1}, {:.1}) mm, {:.1}°", e[0], e[1], e[2])
                })
                .unwrap_or_default()
        };
        let mut msg = format!(
            "gripper to ({x:.1}, {y:.1}) mm, {a:.1}° (top face at {h:.0} mm){}",
            truth_note(&arm)
        );
        // The top-face height comes from the recognised stacking; a part
        // below that was not recognised makes it too low, which a tilted
        // scene camera turns into a position error along its viewing ray.
        // The hand camera's first image settles it: the target's outline is
        // searched along that ray (heights from lying on the table to 30 mm
        // higher) and a few pixels around; the best placement gives the
        // height and the corrected position.
        let mut approach = Approach {
            height_mm: h,
            ..Approach::default()
        };
        if let (Some(hue), true) = (iso.hue_deg, s.clip == ClipMode::Isolate) {
            let t = Instant::now();
            let image = arm.look(&scene, s.light, s.seed.wrapping_mul(31))?;
            hand_render_ms += t.elapsed().as_secs_f64() * 1e3;
            let he = controller.hand_eye();
            let g = [pose.x_mm, pose.y_mm, pose.angle_deg];
            let own_at = |z: f64| -> Vec<[f64; 2]> {
                p.outline_px
                    .iter()
                    .filter_map(|q| mapping.table_point(*q, z).ok())
                    .filter_map(|q| he.project(g, q))
                    .collect()
            };
            let centre_at = |z: f64| -> Option<[f64; 2]> {
                he.project(g, mapping.table_point(p.center_px, z).ok()?)
            };
            let base = own_at(h);
            let c0 = centre_at(h);
            let lowest = part_height(&target_name).unwrap_or(0.0);
            // (height, shift along the ray, total shift), px
            let mut cands: Vec<(f64, f64, [f64; 2])> = Vec::new();
            let mut z = lowest;
            while z <= h + RAY_SEARCH_MM + 1e-9 {
                if let (Some(c), Some(c0)) = (centre_at(z), c0) {
                    let ray = [c[0] - c0[0], c[1] - c0[1]];
                    for dy in -WINDOW_PX..=WINDOW_PX {
                        for dx in -WINDOW_PX..=WINDOW_PX {
                            cands.push((z, ray[0].hypot(ray[1]), [ray[0] + dx as f64, ray[1] + dy as f64]));
                        }
                    }
                }
                z += 1.0;
            }
            let shifts: Vec<[f64; 2]> = cands.iter().map(|c| c.2).collect();
            let mask = HueMask::new(&image, hue, &iso);
            // first the expectation: the outline at the estimated height
            let at_h: Vec<[f64; 2]> = cands
                .iter()
                .filter(|c| (c.0 - h).abs() < 0.5 || c.1 == 0.0)
                .map(|c| c.2)
                .collect();
            approach.expected_score = register_outline(&mask, &base, &at_h, RING_PX)
                .map(|r| r.1)
                .unwrap_or(0.0);
            if let Some((k, score)) = register_outline(&mask, &base, &shifts, RING_PX) {
                let (z, along_ray, shift) = cands[k];
                approach.score = score;
                approach.ray_height_mm = Some(z);
                // the gripper moves only when the image clearly says another
                // height: a placement along the ray that fits clearly better
                // than the expected one, beyond twice the search window (in a
                // top view the ray hardly moves with height, and the fine
                // loop corrects the remaining pixels)
                if score >= MIN_REGISTRATION_SCORE
                    && score >= approach.expected_score + CLEARLY_BETTER
                    && along_ray > 2.0 * WINDOW_PX as f64
                {
                    // the shift, as a motion in the gripper frame
                    let inv = he.image_from_gripper.inverse();
                    let c0 = c0.unwrap_or([0.0, 0.0]);
                    if let (Some(a), Some(b)) = (
                        inv.apply_xy(c0),
                        inv.apply_xy([c0[0] + shift[0], c0[1] + shift[1]]),
                    ) {
                        let motion = TablePose::new(b[0] - a[0], b[1] - a[1], 0.0);
                        arm.move_by(motion);
                        approach.moved = Some(pose.compose(&motion));
                        approach.height_mm = z;
                        msg.push_str(&format!(
                            "; the hand camera found the target {:.1} mm off along the scene camera's ray (top face at {z:.0} mm): moved there{}",
                            motion.x_mm.hypot(motion.y_mm),
                            truth_note(&arm)
                        ));
                    }
                }
            }
        }
        Ok(((pose, h, approach), msg))
    })?;
    let coarse_error = truth_target.map(|t| world::grasp_error(&t.pose, &arm.reached, symmetry));

    // 6. fine positioning
    let (steps, converged) = stages.run("fine positioning", || {
        let mut steps = Vec::new();
        let mut converged = false;
        let z_target = approach.height_mm;
        // the other parts' and the target's outlines on the table (the
        // recogniser's image outlines through the mapping, at their heights)
        let on_table = |i: usize| -> Vec<[f64; 2]> {
            let h = if i == target {
                z_target
            } else {
                top_height_mm(i, &view.parts, &relations, &part_height)
            };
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
        let start = approach.moved.unwrap_or(coarse_pose);
        let mut believed = start;
        // the sanity bound: the loop corrects the coarse move, it never
        // wanders farther from it than the coarse move's uncertainty
        let limit_mm = correction_limit_mm(&mapping, &check_error, view.parts[target].center_px, z_target);
        let norm = |e: &Offset| {
            (e.x_mm.hypot(e.y_mm) / s.servo_tolerance_mm).max(e.angle_deg.abs() / s.servo_tolerance_deg)
        };
        // the best pose so far by the model's own estimate
        let mut best: Option<(TablePose, f64, Offset)> = None;
        let mut gain = 1.0;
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
            let he = controller.hand_eye();
            let g = [believed.x_mm, believed.y_mm, believed.angle_deg];
            let to_hand = |poly: &Vec<[f64; 2]>| -> Vec<[f64; 2]> {
                poly.iter().filter_map(|p| he.project(g, *p)).collect()
            };
            let (clipped, clipped_px) = match s.clip {
                ClipMode::None => (None, 0),
                ClipMode::Isolate => {
                    let mut outline = to_hand(&own);
                    let mut margin = KEEP_MARGIN_PX;
                    if let Some(hue) = iso.hue_deg {
                        // where the outline really sits, a few pixels around the expectation
                        let mask = HueMask::new(&image, hue, &iso);
                        let shifts: Vec<[f64; 2]> = (-WINDOW_PX..=WINDOW_PX)
                            .flat_map(|dy| (-WINDOW_PX..=WINDOW_PX).map(move |dx| [dx as f64, dy as f64]))
                            .collect();
                        if let Some((i, score)) = register_outline(&mask, &outline, &shifts, RING_PX) {
                            if score >= MIN_REGISTRATION_SCORE {
                                for q in &mut outline {
                                    q[0] += shifts[i][0];
                                    q[1] += shifts[i][1];
                                }
                                margin = RING_PX;
                            }
                        }
                    }
                    let mut c = image.clone();
                    let r = isolate_target(&mut c, &outline, &IsolateParams { margin_px: margin, ..iso });
                    (Some(c), r.painted_px)
                }
                mode => {
                    let keep = vec![to_hand(&own)];
                    let (w, h) = (image.width() as f64, image.height() as f64);
                    let erase: Vec<Vec<[f64; 2]>> = match mode {
                        ClipMode::Others => others.iter().map(to_hand).collect(),
                        _ => vec![vec![[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]],
                    };
                    let margin = if mode == ClipMode::Others { CLIP_MARGIN_PX } else { KEEP_MARGIN_PX };
                    let mut c = image.clone();
                    let n = clip_image(&mut c, &erase, &keep, margin, [128, 128, 128]);
                    (Some(c), n)
                }
            };
            let estimate = controller.estimate(clipped.as_ref().unwrap_or(&image), None)?;
            let m = norm(&estimate);
            let mut step = Step {
                error_before,
                estimate,
                image: s.keep_images.then_some(image),
                clipped: clipped.filter(|_| s.keep_images),
                clipped_px,
                rejected: false,
            };
            // never keep a step that the model itself says made things worse:
            // go back to the best pose and try half the step from there
            let use_estimate = match best {
                Some((pose, bm, be)) if s.guard && m >= bm => {
                    step.rejected = true;
                    steps.push(step);
                    let back = believed.inverse().compose(&pose);
                    arm.move_by(back);
                    believed = pose;
                    gain *= 0.5;
                    if gain < MIN_GAIN {
                        break;
                    }
                    be
                }
                _ => {
                    best = Some((believed, m, estimate));
                    steps.push(step);
                    if m < 1.0 {
                        converged = true;
                        if s.guard {
                            break; // within the tolerance: no further move
                        }
                    }
                    estimate
                }
            };
            let c = use_estimate.correction();
            let mut motion = TablePose::new(gain * c.x_mm, gain * c.y_mm, gain * c.angle_deg);
            if s.guard {
                motion = bounded(start, believed, motion, limit_mm, MAX_CORRECTION_DEG);
            }
            arm.move_by(motion);
            believed = believed.compose(&motion);
            if converged {
                break;
            }
        }
        let last = steps
            .iter()
            .rev()
            .find(|st: &&Step| !st.rejected)
            .map(|st| st.estimate)
            .unwrap_or_default();
        let rejected = steps.iter().filter(|st| st.rejected).count();
        let msg = format!(
            "{} images, {}{}; last estimate ({:.2}, {:.2}) mm, {:.2}° (corrections bounded to {:.1} mm, {}° from the approach)",
            steps.len(),
            if converged {
                "converged"
            } else if gain < MIN_GAIN {
                "stopped at the best pose (no step improved)"
            } else {
                "step limit reached"
            },
            if rejected > 0 { format!(", {rejected} steps undone (the model saw them make things worse)") } else { String::new() },
            last.x_mm,
            last.y_mm,
            last.angle_deg,
            limit_mm,
            MAX_CORRECTION_DEG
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

    let n_detections = view.targets().len();
    Ok(Outcome {
        scene_image: s.keep_images.then(|| rendered.image.clone()),
        view,
        mapping,
        touches,
        check_error,
        table_plane_error,
        relations,
        covering,
        graspable: free,
        target,
        target_height_mm,
        true_height_mm: truth_target.map(|t| t.top_z_mm),
        coarse_pose,
        approach,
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
