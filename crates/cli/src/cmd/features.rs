//! `features`: edges, lines and ellipses of one image.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use fuzzyvision::edges::{CannyParams, ThresholdMode};
use fuzzyvision::features::{extract, FeatureParams, Features};
use fuzzyvision::overlay::figure_panels;
use serde_json::{json, Value};

/// Arguments of `fuzzyvision features`.
#[derive(Args)]
pub struct FeaturesArgs {
    /// Input image (PNG or JPEG).
    pub image: PathBuf,
    /// Write one PNG with three panels side by side: (a) the image, (b) the
    /// extracted edges, (c) the fitted lines (green) and ellipses (magenta).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Print the features as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Canny: standard deviation of the Gaussian smoothing, pixels (0 = none, at most 20).
    #[arg(long, value_name = "PX", default_value_t = CannyParams::default().sigma)]
    pub sigma: f32,
    /// Canny: hysteresis low threshold — gradient magnitude of the smoothed
    /// image in grey levels per pixel (with --relative: a fraction in (0, 1]
    /// of the high threshold).
    #[arg(long, default_value_t = CannyParams::default().low)]
    pub low: f32,
    /// Canny: hysteresis high threshold (seeds) — grey levels per pixel (with
    /// --relative: a quantile in (0, 1) of the image's gradient magnitudes).
    #[arg(long, default_value_t = CannyParams::default().high)]
    pub high: f32,
    /// Read --low and --high as relative thresholds (e.g. --relative --high 0.9 --low 0.4).
    #[arg(long)]
    pub relative: bool,
    /// Shortest reported line segment, pixels.
    #[arg(long, value_name = "PX", default_value_t = FeatureParams::default().min_line_length_px)]
    pub min_line_px: f64,
}

impl FeaturesArgs {
    /// The feature parameters these flags select (defaults otherwise).
    pub fn params(&self) -> FeatureParams {
        let mode = if self.relative {
            ThresholdMode::Relative
        } else {
            ThresholdMode::Absolute
        };
        FeatureParams {
            canny: CannyParams {
                sigma: self.sigma,
                low: self.low,
                high: self.high,
                mode,
                ..CannyParams::default()
            },
            min_line_length_px: self.min_line_px,
            ..FeatureParams::default()
        }
    }
}

/// Runs `features`.
pub fn run(args: FeaturesArgs) -> anyhow::Result<()> {
    let img = image::open(&args.image)
        .with_context(|| format!("cannot read image {}", args.image.display()))?
        .to_rgb8();
    let params = args.params();
    let t0 = Instant::now();
    let (edges, features) = extract(&img, &params)
        .with_context(|| format!("feature extraction failed on {}", args.image.display()))?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    if let Some(out) = &args.overlay {
        let fig = figure_panels(&img, &edges, &features);
        write_png_atomically(&fig, out)
            .with_context(|| format!("cannot write overlay {}", out.display()))?;
    }
    if args.json {
        let doc = json!({
            "image": args.image.display().to_string(),
            "width": img.width(),
            "height": img.height(),
            "edges": {
                "chains": edges.chains.len(),
                "points": edges.num_points(),
                "sigma": params.canny.sigma,
                "thresholds_used": [edges.thresholds_used.0, edges.thresholds_used.1],
            },
            "lines": lines_json(&features),
            "ellipses": ellipses_json(&features),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{}: {}x{}, {} edge chains ({} points), {} lines, {} ellipses, {:.1} ms",
            args.image.display(),
            img.width(),
            img.height(),
            edges.chains.len(),
            edges.num_points(),
            features.lines.len(),
            features.ellipses.len(),
            ms
        );
    }
    Ok(())
}

fn r(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

fn lines_json(f: &Features) -> Vec<Value> {
    f.lines
        .iter()
        .map(|l| {
            json!({
                "p0": [r(l.p0[0], 3), r(l.p0[1], 3)],
                "p1": [r(l.p1[0], 3), r(l.p1[1], 3)],
                "line": [r(l.line.x, 9), r(l.line.y, 9), r(l.line.z, 6)],
                "length_px": r(l.length_px(), 3),
                "residual_px": r(l.residual_px, 4),
                "support_points": l.support.len(),
            })
        })
        .collect()
}

fn ellipses_json(f: &Features) -> Vec<Value> {
    f.ellipses
        .iter()
        .map(|e| {
            let c = &e.conic;
            let rows: Vec<Vec<f64>> = (0..3)
                .map(|i| (0..3).map(|j| c[(i, j)]).collect())
                .collect();
            json!({
                "center": [r(e.center[0], 4), r(e.center[1], 4)],
                "semi_axes": [r(e.semi_axes[0], 4), r(e.semi_axes[1], 4)],
                "angle_deg": r(e.angle_rad.to_degrees(), 4),
                "conic": rows,
                "residual_px": r(e.residual_px, 4),
                "coverage_deg": r(e.coverage_deg, 2),
                "support_points": e.support.len(),
            })
        })
        .collect()
}

/// Encodes a PNG into a temporary file beside `out`, then renames it into place.
fn write_png_atomically(img: &image::RgbImage, out: &Path) -> anyhow::Result<()> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    {
        let mut buf = std::io::BufWriter::new(tmp.as_file_mut());
        img.write_to(&mut buf, image::ImageFormat::Png)?;
        buf.flush()?;
    }
    tmp.persist(out)?;
    Ok(())
}
