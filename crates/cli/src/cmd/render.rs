//! `render`, `render-hand`, `views`: images from the simulated world.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use fuzzyvision_sim::{
    render_scene, views_with, Background, Camera, Colour, ExecutionNoise, HandShot, Light, Scene,
    TablePose, ViewParams,
};

/// Arguments of `fuzzyvision render`.
#[derive(Args)]
pub struct RenderArgs {
    /// Scene preset: scene1, scene2, scene3 (fixed layouts mirroring the
    /// paper's figures; --seed drives the sensor noise) or random1, random2,
    /// random3 (a random layout of that kind from --seed).
    #[arg(long, default_value = "scene1")]
    pub preset: String,
    /// Random seed (deterministic output per seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "scene.png")]
    pub out: PathBuf,
    /// Ground-truth JSON output.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Image width, px (16..=8192; the field of view stays the same).
    #[arg(long, default_value_t = 768, allow_hyphen_values = true)]
    pub width: i64,
    /// Image height, px (16..=8192).
    #[arg(long, default_value_t = 576, allow_hyphen_values = true)]
    pub height: i64,
    /// Light level: optimal, worse, poor.
    #[arg(long, default_value = "optimal")]
    pub light: String,
    /// Viewing angle from the vertical, degrees (0..=75); default: the preset's (45 for scene3, else 0).
    #[arg(long, allow_hyphen_values = true)]
    pub tilt_deg: Option<f64>,
    /// Background: plain, wood, cloth, clutter; default: the preset's.
    #[arg(long)]
    pub background: Option<String>,
}

/// Arguments of `fuzzyvision render-hand`.
#[derive(Args)]
pub struct RenderHandArgs {
    /// Target part.
    #[arg(long, default_value = "cube")]
    pub part: String,
    /// Gripper offset from the optimal grasp pose, x, mm (in the part's frame).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub x_mm: f64,
    /// Gripper offset from the optimal grasp pose, y, mm (in the part's frame).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub y_mm: f64,
    /// Gripper rotation offset, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub angle_deg: f64,
    /// Light level: optimal, worse, poor.
    #[arg(long, default_value = "optimal")]
    pub light: String,
    /// Colour variant (yellow, red, blue, green, orange, white, wood); default: the part's.
    #[arg(long)]
    pub colour: Option<String>,
    /// Fraction of the target covered by another part lying on it, in [0, 1).
    #[arg(long, allow_hyphen_values = true)]
    pub cover: Option<f64>,
    /// Execution noise: standard deviation of the reached position, mm.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub noise_mm: f64,
    /// Execution noise: standard deviation of the reached angle, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub noise_deg: f64,
    /// Seed of sensor and execution noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "hand.png")]
    pub out: PathBuf,
}

/// Arguments of `fuzzyvision views`.
#[derive(Args)]
pub struct ViewsArgs {
    /// Part to render.
    #[arg(long)]
    pub part: String,
    /// Number of views (1..=100000).
    #[arg(long, default_value_t = 30, allow_hyphen_values = true)]
    pub count: i64,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Largest camera tilt from the vertical, degrees (0..=75).
    #[arg(long, default_value_t = 45.0, allow_hyphen_values = true)]
    pub max_tilt_deg: f64,
}

/// The directory a file will be written into.
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Fails early (before any work) when `path` cannot be an output file.
pub fn check_output_file(path: &Path) -> anyhow::Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        anyhow::bail!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            dir.display()
        );
    }
    if path.is_dir() {
        anyhow::bail!("cannot write {}: it is a directory", path.display());
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (temp file in the same directory, then rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    check_output_file(path)?;
    let dir = parent_dir(path);
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {}", path.display(), e.kind()))?;
    tmp.write_all(bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    // temp files are created owner-only; outputs are ordinary files
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(fs::Permissions::from_mode(0o644))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    tmp.persist(path)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {}", path.display(), e.error))?;
    Ok(())
}

/// Encodes an RGB image as PNG and writes it atomically.
pub fn write_png(path: &Path, image: &image::RgbImage) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .context("cannot encode PNG")?;
    write_atomic(path, &bytes)
}

/// Writes a value as pretty JSON atomically.
fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value).context("cannot encode JSON")?;
    write_atomic(path, text.as_bytes())
}

/// Builds the scene `render` draws.
pub fn scene_from_args(args: &RenderArgs) -> anyhow::Result<Scene> {
    let mut scene = Scene::preset(&args.preset, args.seed)?;
    scene.light = args.light.parse::<Light>()?;
    if let Some(b) = &args.background {
        scene.background = b.parse::<Background>()?;
    }
    let default_tilt = if args.preset.ends_with('3') {
        45.0
    } else {
        0.0
    };
    let tilt = args.tilt_deg.unwrap_or(default_tilt);
    for (name, v) in [("--width", args.width), ("--height", args.height)] {
        if !(16..=8192).contains(&v) {
            anyhow::bail!("{name} {v} is out of range (16..=8192 px)");
        }
    }
    if args.tilt_deg.is_some() || args.width != 768 || args.height != 576 {
        scene.camera = Camera::scene(args.width as u32, args.height as u32, tilt, 0.0, [0.0, 0.0])?;
    }
    Ok(scene)
}

/// Runs `render`.
pub fn render(args: RenderArgs) -> anyhow::Result<()> {
    check_output_file(&args.out)?;
    if let Some(t) = &args.truth {
        check_output_file(t)?;
    }
    let scene = scene_from_args(&args)?;
    let out = render_scene(&scene)?;
    write_png(&args.out, &out.image)?;
    println!(
        "wrote {} ({}×{}, {} parts)",
        args.out.display(),
        out.image.width(),
        out.image.height(),
        out.truth.instances.len()
    );
    if let Some(t) = &args.truth {
        write_json(t, &out.truth)?;
        println!("wrote {}", t.display());
    }
    Ok(())
}

/// Runs `render-hand`.
pub fn render_hand(args: RenderHandArgs) -> anyhow::Result<()> {
    check_output_file(&args.out)?;
    let mut shot = HandShot::new(&args.part)?;
    shot.offset = TablePose::new(args.x_mm, args.y_mm, args.angle_deg);
    shot.light = args.light.parse::<Light>()?;
    if let Some(c) = &args.colour {
        shot.colour = c.parse::<Colour>()?;
    }
    shot.cover = args.cover;
    shot.execution_noise = ExecutionNoise {
        xy_mm: args.noise_mm,
        angle_deg: args.noise_deg,
    };
    shot.seed = args.seed;
    let out = shot.render()?;
    write_png(&args.out, &out.image)?;
    let r = out.reached_offset;
    println!(
        "wrote {} (reached offset x {:.3} mm, y {:.3} mm, angle {:.3}°, covered {:.0}%)",
        args.out.display(),
        r.x_mm,
        r.y_mm,
        r.angle_deg,
        100.0 * out.covered_fraction
    );
    Ok(())
}

/// Runs `views`.
pub fn views(args: ViewsArgs) -> anyhow::Result<()> {
    if args.count < 1 || args.count > 100_000 {
        anyhow::bail!("--count {} is out of range (1..=100000)", args.count);
    }
    // fail fast on a bad part name or parameter before creating anything
    fuzzyvision_sim::find_part(&args.part)?;
    let params = ViewParams {
        max_tilt_deg: args.max_tilt_deg,
        ..ViewParams::default()
    };
    if !(args.max_tilt_deg.is_finite() && (0.0..=75.0).contains(&args.max_tilt_deg)) {
        anyhow::bail!(
            "--max-tilt-deg {} is out of range (0..=75 degrees)",
            args.max_tilt_deg
        );
    }
    fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create directory {}", args.out.display()))?;
    let views = views_with(&args.part, args.count as usize, args.seed, &params)?;
    for (i, v) in views.iter().enumerate() {
        write_png(&args.out.join(format!("view_{i:03}.png")), &v.image)?;
        write_json(&args.out.join(format!("view_{i:03}.json")), &v.truth)?;
    }
    println!(
        "wrote {} views of {} to {}",
        views.len(),
        args.part,
        args.out.display()
    );
    Ok(())
}
