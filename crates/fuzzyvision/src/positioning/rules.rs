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

/// The first channel of an image vector as a grey picture (min–max scaled).
fn vector_picture(v: &[f32], w: usize, h: usize) -> RgbImage {
    let plane = &v[..w * h];
    let (lo, hi) = plane
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let span = (hi - lo).max(1e-12);
    RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let g = ((plane[y as usize * w + x as usize] - lo) / span * 255.0) as u8;
        Rgb([g, g, g])
    })
}

/// The picture of the rules: a first row with the mean image and the
/// eigen-images, then one cell per rule (back-projected antecedent above its
/// consequent's text), row-major over the terms.
pub fn render_rules(model: &PositioningModel, output: RuleOutput) -> Result<RgbImage> {
    let (stage, _) = stage_of(model, output)?;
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
    let terms_last = stage.controllers[0]
        .bases()
        .last()
        .map(|b| b.terms())
        .unwrap_or(1);
    let cols = if list.len() == 16 {
        4
    } else {
        (list.len() as f64).sqrt().ceil().max(terms_last as f64) as usize
    };
    let label_h = 16usize;
    let pad = 4usize;
    let cell_w = w + pad;
    let cell_h = h + label_h + pad;
    let header = 1 + space.components();
    let cols = cols.max(header);
    let rows = list.len().div_ceil(cols) + 1;
    let mut out = RgbImage::from_pixel(
        (cols * cell_w + pad) as u32,
        (rows * cell_h + pad) as u32,
        Rgb([255, 255, 255]),
    );
    let mut blit = |pic: &RgbImage, cx: usize, cy: usize, text: &str| {
        let (x0, y0) = (pad + cx * cell_w, pad + cy * cell_h);
        for (x, y, p) in pic.enumerate_pixels() {
            out.put_pixel(x0 as u32 + x, y0 as u32 + y, *p);
        }
        draw_text(&mut out, x0 + 1, y0 + h + 3, text);
    };
    blit(&vector_picture(space.mean(), w, h), 0, 0, "mean");
    for i in 0..space.components() {
        blit(
            &vector_picture(space.component(i), w, h),
            i + 1,
            0,
            &format!("e{}", i + 1),
        );
    }
    for (r, rule) in list.iter().enumerate() {
        let v = space.reconstruct(&rule.coords);
        blit(
            &vector_picture(&v, w, h),
            r % cols,
            1 + r / cols,
            &rule.label,
        );
    }
    Ok(out)
}

/// A 3×5 pixel font, drawn at scale 2.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b010, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        '=' => [0b000, 0b111, 0b000, 0b111, 0b000],
        '|' => [0b010, 0b010, 0b010, 0b010, 0b010],
        '°' => [0b111, 0b101, 0b111, 0b000, 0b000],
        'a' => [0b000, 0b011, 0b101, 0b101, 0b011],
        'b' => [0b100, 0b100, 0b111, 0b101, 0b111],
        'd' => [0b001, 0b001, 0b111, 0b101, 0b111],
        'e' => [0b111, 0b101, 0b111, 0b100, 0b111],
        'l' => [0b110, 0b010, 0b010, 0b010, 0b111],
        'm' => [0b000, 0b111, 0b111, 0b101, 0b101],
        'n' => [0b000, 0b110, 0b101, 0b101, 0b101],
        'x' => [0b000, 0b101, 0b010, 0b101, 0b101],
        'y' => [0b101, 0b101, 0b111, 0b001, 0b111],
        _ => [0; 5],
    }
}

fn draw_text(img: &mut RgbImage, x0: usize, y0: usize, text: &str) {
    let mut x = x0;
    for c in text.chars() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) != 0 {
                    for dy in 0..2 {
                        for dx in 0..2 {
                            let (px, py) = (x + col * 2 + dx, y0 + row * 2 + dy);
                            if (px as u32) < img.width() && (py as u32) < img.height() {
                                img.put_pixel(px as u32, py as u32, Rgb([0, 0, 0]));
                            }
                        }
                    }
                }
            }
        }
        x += 8;
    }
}
