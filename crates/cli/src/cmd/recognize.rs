//! `learn`, `learn-catalogue`, `rules`, `recognize`: Fuzzy Invariant Indexing.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context};
use clap::Args;
use fuzzyvision::recognition::{
    learn_part, Ambiguity, Detection, LearnParams, ModelBase, RecognitionError, RecognitionParams,
    Recognizer, StageTimings,
};
use fuzzyvision_sim::{
    render_scene, Background, Camera, Colour, Instance, Light, Scene, TablePose,
};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// Arguments of `fuzzyvision learn`.
#[derive(Args)]
pub struct LearnArgs {
    /// Model base file (created if missing; written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// Name of the part being learned.
    #[arg(long)]
    pub name: String,
    /// Views of the part alone.
    pub views: Vec<PathBuf>,
}

/// Arguments of `fuzzyvision learn-catalogue`.
#[derive(Args)]
pub struct LearnCatalogueArgs {
    /// Model base file (written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// Simulated views per part.
    #[arg(long, default_value_t = 30)]
    pub views: usize,
    /// Seed of the simulated views.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Learn only these parts (comma-separated); default: every known catalogue part.
    #[arg(long, value_delimiter = ',')]
    pub parts: Vec<String>,
    /// Relative error of a conic's size in a scene that every invariant's β
    /// must cover (`LearnParams::size_error`); 0 switches that floor off.
    #[arg(long, default_value_t = fuzzyvision::recognition::acquisition::DEFAULT_SIZE_ERROR)]
    pub size_error: f64,
}

/// Arguments of `fuzzyvision rules`.
#[derive(Args)]
pub struct RulesArgs {
    /// Model base file.
    #[arg(long)]
    pub model: PathBuf,
}

/// Arguments of `fuzzyvision recognize`.
#[derive(Args)]
pub struct RecognizeArgs {
    /// Model base file.
    #[arg(long)]
    pub model: PathBuf,
    /// Crisp-interval indexing instead of fuzzy membership (baseline).
    #[arg(long)]
    pub crisp: bool,
    /// Do not use colour attributes.
    #[arg(long)]
    pub no_colour: bool,
    /// Write the figure panels (edges, features, result) per image here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Decline a detection as ambiguous (listed under "ambiguous", not
    /// "detections") when a rival interpretation of the same evidence
    /// explains within this fraction as much; 0 always reports the better one.
    #[arg(long, default_value_t = fuzzyvision::recognition::DEFAULT_AMBIGUITY_MARGIN, value_parser = parse_margin)]
    pub ambiguity_margin: f64,
    /// Images to recognise.
    pub images: Vec<PathBuf>,
}

/// A margin in [0, 1).
pub(crate) fn parse_margin(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("not a number: {s}"))?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must lie in [0, 1), got {v}"))
    }
}

fn read_rgb(path: &Path) -> anyhow::Result<RgbImage> {
    let img = image::open(path)
        .with_context(|| format!("cannot read image {}", path.display()))?
        .to_rgb8();
    if img.width() == 0 || img.height() == 0 {
        bail!("image {} is empty", path.display());
    }
    Ok(img)
}

/// Runs `learn`.
pub fn learn(args: LearnArgs) -> anyhow::Result<()> {
    if args.views.is_empty() {
        bail!("no views given: `learn --model M.json --name NAME VIEW...` needs at least one image of the part");
    }
    // Read the model base first: a corrupt or other-version file is refused
    // before any work, and is never overwritten.
    let mut mb = ModelBase::load_or_new(&args.model)?;
    let views: Vec<RgbImage> = args
        .views
        .iter()
        .map(|p| read_rgb(p))
        .collect::<anyhow::Result<_>>()?;
    let part = learn_part(&args.name, &views, &LearnParams::default())?;
    let n_rules = part.configurations.len();
    mb.upsert(part);
    mb.save(&args.model)?;
    eprintln!(
        "learned `{}` from {} views: {} rules; {} now holds {} parts",
        args.name,
        views.len(),
        n_rules,
        args.model.display(),
        mb.parts.len()
    );
    Ok(())
}

/// The kit's slat colours (slats appear in any of them in the scenes).
const SLAT_COLOURS: [Colour; 4] = [Colour::Yellow, Colour::Red, Colour::Blue, Colour::Green];

/// Simulated learning views of one catalogue part: like
/// `fuzzyvision_sim::views` (part alone, tilt 0–45°, random pose, light and
/// background), except that parts made in several colours (the slats) are
/// shown in each of their colours in turn — what a user would do when
/// teaching a part that comes in several colours.
pub fn learning_views(part: &str, count: usize, seed: u64) -> anyhow::Result<Vec<RgbImage>> {
    let multi = part.starts_with("slat");
    if !multi {
        return Ok(fuzzyvision_sim::views(part, count, seed)?
            .into_iter()
            .map(|v| v.image)
            .collect());
    }
    (0..count)
        .into_par_iter()
        .map(|i| {
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(i as u64));
            let pose = TablePose::new(
                rng.random_range(-40.0..40.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-180.0..180.0),
            );
            let tilt = rng.random_range(0.0..=45.0);
            let azimuth = rng.random_range(-180.0..180.0);
            let target = [
                pose.x_mm + rng.random_range(-15.0..15.0),
                pose.y_mm + rng.random_range(-15.0..15.0),
            ];
            let mut scene = Scene::empty(seed ^ ((i as u64) << 20));
            // far enough that even the 175 mm slat7 fits in the view (1.8 px/mm, as the scene camera)
            scene.camera = Camera::orbit(640, 480, 1800.0, 1000.0, tilt, azimuth, target)?;
            let r: f64 = rng.random_range(0.0..1.0);
            scene.light = if r < 0.6 {
                Light::Optimal
            } else if r < 0.9 {
                Light::Worse
            } else {
                Light::Poor
            };
            if rng.random_bool(0.3) {
                scene.background = [Background::Wood, Background::Cloth, Background::Clutter]
                    [rng.random_range(0..3)];
            }
            scene.texture_seed = rng.random();
            scene.noise_seed = rng.random();
            scene
                .instances
                .push(Instance::new(part, pose)?.with_colour(SLAT_COLOURS[i % SLAT_COLOURS.len()]));
            Ok(render_scene(&scene)?.image)
        })
        .collect()
}

/// Runs `learn-catalogue`.
pub fn learn_catalogue(args: LearnCatalogueArgs) -> anyhow::Result<()> {
    if args.views == 0 {
        bail!("--views must be at least 1");
    }
    if !(args.size_error.is_finite() && (0.0..0.5).contains(&args.size_error)) {
        bail!("--size-error must be in [0, 0.5)");
    }
    let params = LearnParams {
        size_error: args.size_error,
        ..LearnParams::default()
    };
    let mut mb = ModelBase::load_or_new(&args.model)?;
    let names: Vec<String> = if args.parts.is_empty() {
        fuzzyvision_sim::known_parts()
            .map(|p| p.name.to_string())
            .collect()
    } else {
        args.parts.clone()
    };
    let mut learned = 0;
    for name in &names {
        let t = std::time::Instant::now();
        let views = learning_views(name, args.views, args.seed)?;
        match learn_part(name, &views, &params) {
            Ok(part) => {
                eprintln!(
                    "learned {name}: {} rules from {} views ({:.1} s)",
                    part.configurations.len(),
                    views.len(),
                    t.elapsed().as_secs_f64()
                );
                mb.upsert(part);
                learned += 1;
            }
            Err(RecognitionError::NoConfigurations(_)) => {
                eprintln!(
                    "skipped {name}: it has no conic with three lines and no pair of conics, the configurations this method indexes"
                );
            }
            Err(e) => return Err(e.into()),
        }
    }
    if learned == 0 {
        bail!("no part could be learned");
    }
    mb.save(&args.model)?;
    eprintln!("wrote {} ({} parts)", args.model.display(), mb.parts.len());
    Ok(())
}

/// Runs `rules`.
pub fn rules(args: RulesArgs) -> anyhow::Result<()> {
    let mb = ModelBase::load(&args.model)?;
    let mut out = std::io::stdout().lock();
    out.write_all(mb.rules_text().as_bytes())?;
    Ok(())
}

#[derive(Serialize)]
struct ImageReport<'a> {
    image: String,
    detections: &'a [Detection],
    /// Detections declined as ambiguous, each with its rival.
    ambiguous: &'a [Ambiguity],
    hypotheses: usize,
    timings_ms: StageTimings,
}

/// Runs `recognize`.
pub fn recognize(args: RecognizeArgs) -> anyhow::Result<()> {
    if args.images.is_empty() {
        bail!("no images given: `recognize --model M.json IMAGE...`");
    }
    let mb = ModelBase::load(&args.model)?;
    if mb.parts.is_empty() {
        bail!(
            "model base {} holds no parts; learn some first",
            args.model.display()
        );
    }
    let images: Vec<RgbImage> = args
        .images
        .iter()
        .map(|p| read_rgb(p))
        .collect::<anyhow::Result<_>>()?;
    if let Some(dir) = &args.overlay {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create overlay directory {}", dir.display()))?;
    }
    let rec = Recognizer::new(mb);
    let params = RecognitionParams {
        inference: if args.crisp {
            fuzzyvision::fuzzy::Inference::crisp()
        } else {
            fuzzyvision::fuzzy::Inference::Fuzzy
        },
        use_colour: !args.no_colour,
        keep_intermediate: args.overlay.is_some(),
        ambiguity_margin: args.ambiguity_margin,
        ..RecognitionParams::default()
    };
    let bar = if std::io::stderr().is_terminal() && images.len() > 1 {
        let b = indicatif::ProgressBar::new(images.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} images {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let done = AtomicUsize::new(0);
    let results: Vec<anyhow::Result<String>> = images
        .par_iter()
        .zip(args.images.par_iter())
        .map(|(img, path)| {
            let r = rec.recognize(img, &params)?;
            if let Some(dir) = &args.overlay {
                write_overlays(dir, path, img, &r)?;
            }
            let line = serde_json::to_string(&ImageReport {
                image: path.display().to_string(),
                detections: &r.detections,
                ambiguous: &r.ambiguous,
                hypotheses: r.hypotheses,
                timings_ms: r.timings,
            })?;
            done.fetch_add(1, Ordering::Relaxed);
            if let Some(b) = &bar {
                b.inc(1);
            }
            Ok(line)
        })
        .collect();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut out = std::io::stdout().lock();
    for r in results {
        writeln!(out, "{}", r?)?;
    }
    Ok(())
}

fn write_overlays(
    dir: &Path,
    path: &Path,
    img: &RgbImage,
    r: &fuzzyvision::recognition::Recognition,
) -> anyhow::Result<()> {
    use fuzzyvision::overlay;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    let save = |name: &str, im: &RgbImage| -> anyhow::Result<()> {
        let p = dir.join(format!("{stem}_{name}.png"));
        im.save(&p)
            .with_context(|| format!("cannot write overlay {}", p.display()))
    };
    if let Some(e) = &r.edges {
        save("edges", &overlay::edges_panel(img, e))?;
    }
    if let Some(f) = &r.features {
        save("features", &overlay::features_panel(img, f))?;
    }
    let mut res = img.clone();
    overlay::draw_ambiguous(&mut res, &r.ambiguous);
    overlay::draw_detections(&mut res, &r.detections);
    save("result", &res)
}
