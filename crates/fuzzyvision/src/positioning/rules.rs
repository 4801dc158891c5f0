//! Linguistic interpretation of a trained controller: rules as back-projected images (paper §3.5).
//!
//! Each rule of a tensor-product controller reads
//! `IF (c₁ is T₁,i₁) AND … AND (cₙ is Tₙ,iₙ) THEN output = Y_{i₁…iₙ}`. Its
//! antecedent is turned into an image by back-projecting the eigenspace point
//! whose coordinates are the terms' centres (Greville abscissae) into image
//! space; its consequent is the de Boor point, shown in the output's units
//! (for the rotation stage's `L_a` controller as the angle magnitude
//! `|Δα| = (S/360°)·2·arcsin(L_a)`).

use image::{Rgb, RgbImage};
use serde::Serialize;

use super::model::{PositioningModel, Stage};
use super::{PositioningError, Result};
use crate::overlay::draw_label;

/// Which controller of a model to interpret.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RuleOutput {
    /// Translation stage, x (gripper frame), mm.
    X,
    /// Translation stage, y (gripper frame), mm.
    Y,
    /// Rotation stage, `L_a`, shown as `|Δα|` in degrees.
    AngleMagnitude,
    /// Rotation stage, `L_b`.
    Lb,
}

impl std::str::FromStr for RuleOutput {
    type Err = PositioningError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "x" => Ok(Self::X),
            "y" => Ok(Self::Y),
            "angle" | "la" => Ok(Self::AngleMagnitude),
            "lb" => Ok(Self::Lb),
            _ => Err(PositioningError::InvalidParameter(format!(
                "unknown controller output {s:?} (x, y, angle, lb)"
            ))),
        }
    }
}

/// One rule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rule {
    /// The term index of each input (0-based).
    pub terms: Vec<usize>,
    /// The antecedent's eigenspace coordinates (term centres).
    pub coords: Vec<f64>,
    /// The consequent in the output's units (mm, degrees, or plain for `L_b`).
    pub value: f64,
    /// The consequent as text, e.g. `|da|=7.8°`.
    pub label: String,
}

fn stage_of(model: &PositioningModel, output: RuleOutput) -> Result<(&Stage, usize)> {
    let level = match model.fine() {
        Some((_, fine)) if level_has_translation(model, output) => fine,
        _ => model.coarse(),
    };
    let translation = level.translation.stage();
    Ok(match (output, translation) {
        (RuleOutput::X, Some(t)) => (t, 0),
        (RuleOutput::Y, Some(t)) => (t, 1),
        (RuleOutput::X | RuleOutput::Y, None) => {
            return Err(PositioningError::InvalidParameter(
                "this model's translation has no eigenspace stage".into(),
            ))
        }
        (RuleOutput::AngleMagnitude, _) => (&level.rotation, 0),
        (RuleOutput::Lb, _) => (&level.rotation, 1),
    })
}

/// Translation rules come from the fine level when the coarse one has no
/// translation eigenspace.
fn level_has_translation(model: &PositioningModel, output: RuleOutput) -> bool {
    matches!(output, RuleOutput::X | RuleOutput::Y) && model.coarse().translation.stage().is_none()
}

/// The rules of the coarse level's controller for `output`.
pub fn rules(model: &PositioningModel, output: RuleOutput) -> Result<Vec<Rule>> {
    let (stage, k) = stage_of(model, output)?;
    let c = &stage.controllers[k];
    let s = model.symmetry_deg();
    Ok(c.de_boor()
        .iter()
        .enumerate()
        .map(|(r, &y)| {
            let terms = c.rule_terms(r);
            let coords = terms
                .iter()
                .zip(c.bases())
                .map(|(&t, b)| b.term_centre(t))
                .collect();
            let (value, label) = match output {
                RuleOutput::X => (y, format!("x={y:.1}mm")),
                RuleOutput::Y => (y, format!("y={y:.1}mm")),
                RuleOutput::AngleMagnitude => {
                    let a = s / 360.0 * 2.0 * y.clamp(0.0, 1.0).asin().to_degrees();
                    (a, format!("|da|={a:.1}°"))
                }
                RuleOutput::Lb => (y, format!("lb={y:.2}")),
            };
            Rule {
                terms,
                coords,
                value,
                label,
            }
        })
        .collect())
}

/// The crop of the plane frame that shows the eigenspace (the bounding box
/// of its support in the first channel, 4 px margin), `(x0, y0, w, h)`.
fn crop_of(
    space: &crate::eigenspace::Eigenspace,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize) {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0usize, 0usize);
    for j in space.support().into_iter().filter(|&j| j < w * h) {
        let (x, y) = (j % w, j / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if x0 > x1 || (x1 - x0 + 1) * (y1 - y0 + 1) >= w * h * 9 / 10 {
        return (0, 0, w, h);
    }
    let (x0, y0) = (x0.saturating_sub(4), y0.saturating_sub(4));
    let (x1, y1) = ((x1 + 4).min(w - 1), (y1 + 4).min(h - 1));
    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

/// The first channel of an image vector, cropped and scaled up by `zoom`,
/// as a grey picture: values `lo..hi` map to black..white (clamped), so
/// pictures drawn with one range compare directly.
fn cell_picture(
    v: &[f32],
    w: usize,
    crop: (usize, usize, usize, usize),
    zoom: usize,
    lo: f32,
    hi: f32,
) -> RgbImage {
    let (cx, cy, cw, ch) = crop;
    let span = (hi - lo).max(1e-12);
    RgbImage::from_fn((cw * zoom) as u32, (ch * zoom) as u32, |x, y| {
        let (sx, sy) = (cx + x as usize / zoom, cy + y as usize / zoom);
        let g = ((v[sy * w + sx] - lo) / span * 255.0).clamp(0.0, 255.0) as u8;
        Rgb([g, g, g])
    })
}

/// The picture of the rules of one controller (paper §3.5): a title; a
/// header row with the mean image and the eigen-images the controller's
/// inputs are coordinates along; then the rules. With two inputs the rules
/// form a grid — row *i* is `c1 is Tᵢ`, column *j* is `c2 is Tⱼ` — each
/// cell the antecedent back-projected into an image (the eigenspace point
/// at the two terms' centres), labelled with its consequent. With more
/// inputs the rules are listed row-major, each labelled with its terms.
/// All back-projections share one grey scale (that of the mean image).
pub fn render_rules(model: &PositioningModel, output: RuleOutput) -> Result<RgbImage> {
    let (stage, k) = stage_of(model, output)?;
    let f = model.preprocess().downsample;
    let (iw, ih) = model.image_size();
    let (w, h) = ((iw / f) as usize, (ih / f) as usize);
    let space = &stage.eigenspace;
    if space.dim() < w * h {
        return Err(PositioningError::Format(
            "eigenspace smaller than its image".into(),
        ));
    }
    let list = rules(model, output)?;
    let controller = &stage.controllers[k];
    let inputs = controller.inputs();
    let crop = crop_of(space, w, h);
    let zoom = if crop.2.max(crop.3) <= 100 { 2 } else { 1 };
    let (pw, ph) = (crop.2 * zoom, crop.3 * zoom);
    let (lo, hi) = space.mean()[..w * h]
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let black = Rgb([0, 0, 0]);
    let text_h = 15.0f32;
    let label_h = 22usize;
    let pad = 8usize;
    let row_head = 86usize; // width of the "c1 is T1" column
    let grid = inputs == 2;
    let (t1, t2) = (
        controller.bases()[0].terms(),
        controller.bases().get(1).map_or(1, |b| b.terms()),
    );
    let cols = if grid {
        t2
    } else {
        (list.len() as f64).sqrt().ceil() as usize
    };
    let rule_rows = if grid { t1 } else { list.len().div_ceil(cols) };
    let cell_w = pw + pad;
    let cell_h = ph + label_h + pad;
    let header_cols = 1 + inputs;
    let title_h = 50usize;
    let grid_top = title_h + cell_h + if grid { label_h } else { 0 };
    let width = (row_head + cols.max(header_cols) * cell_w + pad).max(560);
    let height = grid_top + rule_rows * cell_h + pad;
    let mut out = RgbImage::from_pixel(width as u32, height as u32, Rgb([255, 255, 255]));
    let what = match output {
        RuleOutput::AngleMagnitude => "|Δα| (rotation stage, L_a)",
        RuleOutput::Lb => "L_b (rotation stage)",
        RuleOutput::X => "x (translation stage)",
        RuleOutput::Y => "y (translation stage)",
    };
    let title = format!(
        "Rules of the {what} controller, symmetry {}°: IF c1 is Ti AND c2 is Tj … THEN value",
        model.symmetry_deg()
    );
    draw_label(&mut out, &title, pad as i32, 6, 17.0, black);
    let sub = format!(
        "{} inputs × {} terms = {} rules; antecedent = image back-projected from the eigenspace point at the terms' centres",
        inputs,
        t1,
        list.len()
    );
    draw_label(&mut out, &sub, pad as i32, 28, 13.0, Rgb([60, 60, 60]));
    let blit = |out: &mut RgbImage, pic: &RgbImage, x0: usize, y0: usize, text: &str| {
        for (x, y, p) in pic.enumerate_pixels() {
            out.put_pixel(x0 as u32 + x, y0 as u32 + y, *p);
        }
        draw_label(out, text, x0 as i32, (y0 + ph + 3) as i32, text_h, black);
    };
    // Header: mean and the inputs' eigen-images (each min–max scaled).
    blit(
        &mut out,
        &cell_picture(space.mean(), w, crop, zoom, lo, hi),
        row_head,
        title_h,
        "mean",
    );
    for i in 0..inputs.min(space.components()) {
        let e = &space.component(i)[..w * h];
        let m = e.iter().fold(0.0f32, |a, &x| a.max(x.abs())).max(1e-12);
        blit(
            &mut out,
            &cell_picture(e, w, crop, zoom, -m, m),
            row_head + (i + 1) * cell_w,
            title_h,
            &format!("e{} (c{})", i + 1, i + 1),
        );
    }
    if grid {
        for j in 0..t2 {
            let x = row_head + j * cell_w;
            draw_label(
                &mut out,
                &format!("c2 is T{}", j + 1),
                x as i32,
                (grid_top - label_h) as i32,
                text_h,
                black,
            );
        }
        for i in 0..t1 {
            let y = grid_top + i * cell_h + ph / 2;
            draw_label(
                &mut out,
                &format!("c1 is T{}", i + 1),
                pad as i32,
                y as i32 - 8,
                text_h,
                black,
            );
        }
    }
    for (r, rule) in list.iter().enumerate() {
        let v = space.reconstruct(&rule.coords);
        let (row, col) = if grid {
            (rule.terms[0], rule.terms[1])
        } else {
            (r / cols, r % cols)
        };
        let label = if grid {
            rule.label.replace("da", "Δα")
        } else {
            let t: Vec<String> = rule.terms.iter().map(|t| format!("T{}", t + 1)).collect();
            format!("{}: {}", t.join(","), rule.label.replace("da", "Δα"))
        };
        blit(
            &mut out,
            &cell_picture(&v, w, crop, zoom, lo, hi),
            row_head + col * cell_w,
            grid_top + row * cell_h,
            &label,
        );
    }
    Ok(out)
}
