//! `grasp plan|train|predict|simulate|rules`: calibration-free fine-positioning.

mod sim;

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use fuzzyvision::bspline::ControllerParams;
use fuzzyvision::positioning::model::{FineStage, TranslationSource};
use fuzzyvision::positioning::plan::FinePlan;
use fuzzyvision::positioning::preprocess::Foreground;
use fuzzyvision::positioning::rules::{render_rules, rules, RuleOutput};
use fuzzyvision::positioning::{
    plan, Channel, Offset, PlanParams, PositioningModel, Preprocess, RefineParams, TrainingSample,
};
use serde::{Deserialize, Serialize};

/// Arguments of `fuzzyvision grasp`.
#[derive(Args)]
pub struct GraspArgs {
    #[command(subcommand)]
    command: GraspCommand,
}

#[derive(Subcommand)]
enum GraspCommand {
    /// Print the training poses for a part's symmetry as one JSON list.
    Plan(PlanArgs),
    /// Train a positioning controller from a manifest of images and offsets.
    Train(Box<TrainArgs>),
    /// Estimate the gripper offset from hand-camera images (one JSON line each).
    Predict(PredictArgs),
    /// Train in the simulator and run closed-loop positioning trials.
    Simulate(Box<sim::SimulateArgs>),
    /// Draw a controller's rules as back-projected images (and print them).
    Rules(RulesArgs),
}

/// Arguments of `grasp plan`.
#[derive(Args)]
struct PlanArgs {
    /// The part's rotational symmetry, degrees (cube 90, slat 180, screw head 60).
    #[arg(long)]
    symmetry: f64,
    /// Long part (e.g. the slat): add 0/90/180/270° images at (±25 mm, ±25 mm).
    #[arg(long)]
    long: bool,
    /// Half-width of the translation grid at 0°, mm.
    #[arg(long, default_value_t = 10.0)]
    range_mm: f64,
    /// Step of the translation grid, mm.
    #[arg(long, default_value_t = 2.5)]
    step_mm: f64,
    /// Add a dense near-optimum grid (±3 mm in 1 mm, ±6° in 3°) for a fine stage.
    #[arg(long)]
    fine: bool,
    /// Add this many quasi-random poses mixing translation and rotation.
    #[arg(long, default_value_t = 0)]
    mixed: usize,
    /// Extend the translation grid at 0° to the disk of radius √2·range
    /// (the gripper-frame translations of the range's rotated poses).
    #[arg(long)]
    translation_disk: bool,
}

/// The preprocessing and controller options shared by `train` and `simulate`.
#[derive(Args, Clone)]
pub struct ModelOptions {
    /// Principal components per eigenspace (controller inputs).
    #[arg(long, default_value_t = 3)]
    pub components: usize,
    /// Linguistic terms (B-spline basis functions) per input.
    #[arg(long, default_value_t = 4)]
    pub terms: usize,
    /// B-spline order (degree + 1); 3 = quadratic, the paper's "third order".
    #[arg(long, default_value_t = 3)]
    pub order: usize,
    /// The paper's configuration: intensity channel, colour-distance
    /// foreground, eigenspace translation (default: the recommended one,
    /// see `PositioningModel::recommended`).
    #[arg(long)]
    pub paper: bool,
    /// Channels stacked into the image vector, comma-separated: intensity,
    /// saturation, sobel, saturation_sobel, foreground, foreground_sobel
    /// [default: foreground; with --paper: intensity].
    #[arg(long)]
    pub channels: Option<String>,
    /// Box-downsampling factor of the image vectors.
    #[arg(long, default_value_t = 1)]
    pub downsample: u32,
    /// Clip to a disk of this radius (pixels) around the part.
    #[arg(long)]
    pub clip_radius_px: Option<f64>,
    /// Remove each channel's mean before energy normalisation.
    #[arg(long)]
    pub subtract_mean: bool,
    /// Foreground (part vs table) for the part location and the foreground
    /// channels: colour (distance from the border colour) or saturation
    /// [default: saturation; with --paper: colour].
    #[arg(long)]
    pub foreground: Option<String>,
    /// Coarse translation from: eigenspace (the paper's) or position (the
    /// located part position, learned map) [default: position; with --paper: eigenspace].
    #[arg(long)]
    pub coarse_translation: Option<String>,
    /// Do not energy-normalise the image vectors.
    #[arg(long)]
    pub no_energy_normalise: bool,
    /// Train a fine stage (hierarchy) on samples within this many mm of the optimum.
    #[arg(long)]
    pub fine_range_mm: Option<f64>,
    /// Principal components of the fine stage [default: as --components].
    #[arg(long)]
    pub fine_components: Option<usize>,
    /// Angle half-width of the fine stage, degrees.
    #[arg(long, default_value_t = 6.0)]
    pub fine_angle_deg: f64,
    /// The fine stage's translation from: eigenspace or position
    /// [default: as `PositioningModel::recommended`; with --paper: eigenspace].
    #[arg(long)]
    pub fine_translation: Option<String>,
    /// Occlusion-robust projections and alignment (L1, see
    /// `positioning::model::Robust`): on or off [default: on; with --paper: off].
    #[arg(long)]
    pub robust: Option<String>,
    /// Eigenspace components of the robust fit.
    #[arg(long)]
    pub robust_components: Option<usize>,
    /// Alignment iterations of the robust fit.
    #[arg(long)]
    pub robust_align: Option<usize>,
    /// IRLS iterations per robust projection.
    #[arg(long)]
    pub robust_iterations: Option<usize>,
    /// ε of the robust fit, relative to the foreground level.
    #[arg(long)]
    pub robust_epsilon: Option<f64>,
    /// Pixel grid spacing of the robust fit.
    #[arg(long)]
    pub robust_stride: Option<usize>,
    /// Inlier threshold of the robust fit's final coordinates, relative to the foreground level.
    #[arg(long)]
    pub robust_trim: Option<f64>,
    /// At most this many grid points per channel in the coarse level's
    /// robust window (its spacing widens beyond the stride; 0: no limit).
    #[arg(long)]
    pub robust_max_window: Option<usize>,
    /// Sub-step angle refinement of the final estimate (direct alignment
    /// with the learned grasp-angle appearance, see
    /// `positioning::refine`): on or off [default: on; with --paper: off].
    #[arg(long)]
    pub refine: Option<String>,
    /// Channels the angle refinement aligns, comma-separated (as
    /// --channels) [default: the model's].
    #[arg(long)]
    pub refine_channels: Option<String>,
    /// Angle range of the refinement's gain fit and of its use, degrees.
    #[arg(long)]
    pub refine_range_deg: Option<f64>,
    /// Largest change of the angle the refinement may make, degrees.
    #[arg(long)]
    pub refine_max_change_deg: Option<f64>,
    /// Huber threshold of the refinement's residuals (0: least squares).
    #[arg(long)]
    pub refine_huber: Option<f64>,
}

impl ModelOptions {
    /// The model parameters for symmetry `symmetry_deg`.
    pub fn params(
        &self,
        symmetry_deg: f64,
    ) -> anyhow::Result<fuzzyvision::positioning::PositioningParams> {
        let base = if self.paper {
            PositioningModel::params(symmetry_deg)
        } else {
            PositioningModel::recommended(symmetry_deg)
        };
        let channels = match &self.channels {
            Some(c) => c.clone(),
            None if self.paper => "intensity".into(),
            None => "foreground".into(),
        };
        let channels = channels
            .split(',')
            .map(|c| c.trim().parse::<Channel>())
            .collect::<Result<Vec<_>, _>>()?;
        let foreground = match self.foreground.as_deref() {
            None => base.preprocess.foreground,
            Some("colour" | "color") => Preprocess::default().foreground,
            Some("saturation") => Foreground::saturation(),
            Some(other) => bail!("unknown --foreground {other:?} (colour, saturation)"),
        };
        let coarse_translation = match self.coarse_translation.as_deref() {
            None => base.coarse_translation,
            Some("eigenspace") => TranslationSource::Eigenspace,
            Some("position") => TranslationSource::Position,
            Some(other) => {
                bail!("unknown --coarse-translation {other:?} (eigenspace, position)")
            }
        };
        let preprocess = Preprocess {
            channels,
            downsample: self.downsample,
            clip_radius_px: self.clip_radius_px,
            subtract_mean: self.subtract_mean,
            energy_normalise: !self.no_energy_normalise,
            foreground,
        };
        preprocess.validate()?;
        let fine_translation = match self.fine_translation.as_deref() {
            None => base.fine_translation,
            Some("eigenspace") => TranslationSource::Eigenspace,
            Some("position") => TranslationSource::Position,
            Some(other) => {
                bail!("unknown --fine-translation {other:?} (eigenspace, position)")
            }
        };
        let robust = match self.robust.as_deref() {
            None => base.robust,
            Some("on") => Some(base.robust.unwrap_or_default()),
            Some("off") => None,
            Some(other) => bail!("unknown --robust {other:?} (on, off)"),
        };
        let robust = robust.map(|mut r| {
            if let Some(k) = self.robust_components {
                r.components = k;
            }
            if let Some(k) = self.robust_align {
                r.align_iterations = k;
            }
            if let Some(k) = self.robust_iterations {
                r.iterations = k;
            }
            if let Some(e) = self.robust_epsilon {
                r.epsilon = e;
            }
            if let Some(k) = self.robust_stride {
                r.stride = k;
            }
            if let Some(t) = self.robust_trim {
                r.trim = t;
            }
            if let Some(m) = self.robust_max_window {
                r.max_window = m;
            }
            r
        });
        let refine = match self.refine.as_deref() {
            None if self.paper => None,
            None | Some("on") => Some(RefineParams::default()),
            Some("off") => None,
            Some(other) => bail!("unknown --refine {other:?} (on, off)"),
        };
        let refine = match refine {
            None => None,
            Some(mut r) => {
                if let Some(c) = &self.refine_channels {
                    r.channels = c
                        .split(',')
                        .map(|c| c.trim().parse::<Channel>())
                        .collect::<Result<Vec<_>, _>>()?;
                }
                if let Some(v) = self.refine_range_deg {
                    r.fit_range_deg = v;
                }
                if let Some(v) = self.refine_max_change_deg {
                    r.max_change_deg = v;
                }
                if let Some(v) = self.refine_huber {
                    r.huber = v;
                }
                r.validate()?;
                Some(r)
            }
        };
        let controller = ControllerParams::default()
            .order(self.order)
            .terms(self.terms);
        Ok(base
            .preprocess(preprocess)
            .components(self.components)
            .coarse_translation(coarse_translation)
            .controller(controller)
            .robust(robust)
            .fine_translation(fine_translation)
            .refine(refine)
            .fine(self.fine_range_mm.map(|r| FineStage {
                range_mm: r,
                angle_range_deg: self.fine_angle_deg,
                components: self.fine_components,
            })))
    }
}

/// Arguments of `grasp train`.
#[derive(Args)]
struct TrainArgs {
    /// JSON list of {"image": PATH, "x_mm": F, "y_mm": F, "angle_deg": F}
    /// (paths relative to the manifest).
    #[arg(long)]
    manifest: PathBuf,
    /// The part's rotational symmetry, degrees.
    #[arg(long)]
    symmetry: f64,
    /// The controller file to write (atomically).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelOptions,
}

/// Arguments of `grasp predict`.
#[derive(Args)]
struct PredictArgs {
    /// A controller file written by `grasp train`.
    #[arg(long)]
    controller: PathBuf,
    /// Hand-camera images.
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

/// Arguments of `grasp rules`.
#[derive(Args)]
struct RulesArgs {
    /// A controller file written by `grasp train`.
    #[arg(long)]
    controller: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Which controller: angle (|Δα| from L_a), lb, x, y.
    #[arg(long, default_value = "angle")]
    output: String,
}

/// One manifest entry.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestEntry {
    /// Image path (relative to the manifest's folder).
    pub image: PathBuf,
    /// Gripper offset x, mm.
    pub x_mm: f64,
    /// Gripper offset y, mm.
    pub y_mm: f64,
    /// Gripper offset angle, degrees.
    pub angle_deg: f64,
    /// The part's position in the image, pixels, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part_x_px: Option<f64>,
    /// The part's position in the image, pixels, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part_y_px: Option<f64>,
}

/// Runs `grasp`.
pub fn run(args: GraspArgs) -> anyhow::Result<()> {
    match args.command {
        GraspCommand::Plan(a) => run_plan(a),
        GraspCommand::Train(a) => run_train(*a),
        GraspCommand::Predict(a) => run_predict(a),
        GraspCommand::Simulate(a) => sim::run(*a),
        GraspCommand::Rules(a) => run_rules(a),
    }
}

fn run_plan(a: PlanArgs) -> anyhow::Result<()> {
    let mut p = PlanParams::new(a.symmetry);
    p.long_part = a.long;
    p.translation_range_mm = a.range_mm;
    p.translation_step_mm = a.step_mm;
    p.fine = a.fine.then(FinePlan::default);
    p.mixed = a.mixed;
    p.translation_disk = a.translation_disk;
    let poses = plan(&p)?;
    println!("{}", serde_json::to_string(&poses)?);
    Ok(())
}

/// Reads a manifest and its images; every problem is an error naming the entry.
pub fn read_manifest(path: &Path) -> anyhow::Result<Vec<TrainingSample>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read manifest {}", path.display()))?;
    let entries: Vec<ManifestEntry> = serde_json::from_str(&text).with_context(|| {
        format!(
            "manifest {} is not a JSON list of {{\"image\", \"x_mm\", \"y_mm\", \"angle_deg\"}} entries with numeric offsets",
            path.display()
        )
    })?;
    if entries.is_empty() {
        bail!("manifest {} lists no images", path.display());
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut samples = Vec::with_capacity(entries.len());
    let mut size = None;
    for (i, e) in entries.iter().enumerate() {
        let values = [e.x_mm, e.y_mm, e.angle_deg];
        if values.iter().any(|v| !v.is_finite()) {
            bail!(
                "manifest entry {i} ({}): offsets must be finite numbers",
                e.image.display()
            );
        }
        let part_px = match (e.part_x_px, e.part_y_px) {
            (Some(x), Some(y)) if x.is_finite() && y.is_finite() => Some((x, y)),
            (None, None) => None,
            _ => bail!(
                "manifest entry {i} ({}): part_x_px and part_y_px must both be given and finite",
                e.image.display()
            ),
        };
        let file = dir.join(&e.image);
        let image = image::open(&file)
            .with_context(|| format!("manifest entry {i}: cannot read image {}", file.display()))?
            .to_rgb8();
        let dims = image.dimensions();
        match size {
            None => size = Some(dims),
            Some(s) if s != dims => bail!(
                "manifest entry {i}: image {} is {}×{}, but the first image is {}×{}",
                file.display(),
                dims.0,
                dims.1,
                s.0,
                s.1
            ),
            _ => {}
        }
        samples.push(TrainingSample {
            image,
            offset: Offset::new(e.x_mm, e.y_mm, e.angle_deg),
            part_px,
        });
    }
    Ok(samples)
}

/// Writes `text` to `path` atomically (temp file in the same folder, then rename).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot create a file in {}", dir.display()))?;
    tmp.write_all(bytes)?;
    tmp.flush()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // Temp files are private (0600); the result is an ordinary file.
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.persist(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Reads a controller file written by `grasp train`.
pub fn read_model(path: &Path) -> anyhow::Result<PositioningModel> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read controller {}", path.display()))?;
    PositioningModel::from_json(&text)
        .with_context(|| format!("controller {} is not usable", path.display()))
}

fn run_train(a: TrainArgs) -> anyhow::Result<()> {
    let params = a.model.params(a.symmetry)?;
    let samples = read_manifest(&a.manifest)?;
    let started = std::time::Instant::now();
    let model = params.fit(&samples).map_err(|e| {
        // The refinement is on by default; say how to train without it.
        let message = e.to_string();
        if message.contains("angle refinement") {
            anyhow::anyhow!("{message} (train with --refine off to skip the angle refinement)")
        } else {
            anyhow::Error::new(e)
        }
    })?;
    let seconds = started.elapsed().as_secs_f64();
    write_atomically(&a.out, model.to_json().as_bytes())?;
    let level = model.coarse();
    let report = serde_json::json!({
        "controller": a.out,
        "images": samples.len(),
        "train_seconds": seconds,
        "translation_explained_variance": level.translation.stage().map(|s| s.eigenspace.explained_variance_ratio()),
        "rotation_explained_variance": level.rotation.eigenspace.explained_variance_ratio(),
        "training_rms": {
            "x_mm": level.translation.controllers()[0].training_rms(),
            "y_mm": level.translation.controllers()[1].training_rms(),
            "la": level.rotation.controllers[0].training_rms(),
            "lb": level.rotation.controllers[1].training_rms(),
        },
        "fine_stage": model.fine().is_some(),
    });
    eprintln!("{}", serde_json::to_string(&report)?);
    Ok(())
}

#[derive(Serialize)]
struct PredictLine<'a> {
    image: &'a Path,
    x_mm: f64,
    y_mm: f64,
    angle_deg: f64,
}

fn run_predict(a: PredictArgs) -> anyhow::Result<()> {
    let model = read_model(&a.controller)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for path in &a.images {
        let image = image::open(path)
            .with_context(|| format!("cannot read image {}", path.display()))?
            .to_rgb8();
        let o = model
            .predict(&image)
            .with_context(|| format!("image {}", path.display()))?;
        let line = PredictLine {
            image: path,
            x_mm: o.x_mm,
            y_mm: o.y_mm,
            angle_deg: o.angle_deg,
        };
        writeln!(out, "{}", serde_json::to_string(&line)?)?;
    }
    Ok(())
}

fn run_rules(a: RulesArgs) -> anyhow::Result<()> {
    let output: RuleOutput = a.output.parse()?;
    let model = read_model(&a.controller)?;
    let picture = render_rules(&model, output)?;
    let mut png = Vec::new();
    picture.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    write_atomically(&a.out, &png)?;
    for r in rules(&model, output)? {
        let cond: Vec<String> = r
            .terms
            .iter()
            .enumerate()
            .map(|(j, t)| format!("c{} is T{}", j + 1, t + 1))
            .collect();
        println!("IF {} THEN {}", cond.join(" AND "), r.label);
    }
    Ok(())
}
