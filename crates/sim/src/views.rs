//! Single-part views for learning: one part alone seen from varied
//! viewpoints (top to oblique), rotations, positions, light and backgrounds.

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::Camera;
use crate::catalogue::find_part;
use crate::error::{check_range, Result, SimError};
use crate::pose::TablePose;
use crate::render::render_scene;
use crate::scene::{Instance, Light, Scene};
use crate::texture::Background;
use crate::truth::GroundTruth;

/// One single-part view and its ground truth.
#[derive(Debug, Clone)]
pub struct View {
    /// The image.
    pub image: RgbImage,
    /// Its ground truth (one instance).
    pub truth: GroundTruth,
}

/// How [`views_with`] varies the views.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewParams {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Largest tilt of the camera from the vertical, degrees (tilts are uniform in [0, max]).
    pub max_tilt_deg: f64,
    /// Camera distance from the part, mm.
    pub distance_mm: f64,
    /// Focal length, px.
    pub focal_px: f64,
    /// Probabilities of optimal, worse and poor light (they need not sum to 1).
    pub light_weights: [f64; 3],
    /// Probability of a textured (wood, cloth or clutter) background instead of plain.
    pub textured_probability: f64,
}

impl Default for ViewParams {
    fn default() -> Self {
        ViewParams {
            width: 512,
            height: 384,
            max_tilt_deg: 45.0,
            distance_mm: 600.0,
            focal_px: 1800.0,
            light_weights: [0.6, 0.3, 0.1],
            textured_probability: 0.3,
        }
    }
}

/// `count` views of the named part with the default [`ViewParams`].
pub fn views(part: &str, count: usize, seed: u64) -> Result<Vec<View>> {
    views_with(part, count, seed, &ViewParams::default())
}

/// `count` views of the named part; view `i` depends only on `(seed, i)`.
pub fn views_with(part: &str, count: usize, seed: u64, params: &ViewParams) -> Result<Vec<View>> {
    let part = find_part(part)?;
    if count == 0 || count > 100_000 {
        return Err(SimError::OutOfRange {
            name: "count",
            value: count as f64,
            allowed: "1..=100000",
        });
    }
    check_range(
        "max_tilt_deg",
        params.max_tilt_deg,
        0.0,
        75.0,
        "0..=75 degrees",
    )?;
    check_range(
        "textured_probability",
        params.textured_probability,
        0.0,
        1.0,
        "0..=1",
    )?;
    let wsum: f64 = params.light_weights.iter().sum();
    if !(wsum > 0.0
        && params
            .light_weights
            .iter()
            .all(|w| *w >= 0.0 && w.is_finite()))
    {
        return Err(SimError::OutOfRange {
            name: "light_weights",
            value: wsum,
            allowed: "non-negative with a positive sum",
        });
    }
    (0..count)
        .map(|i| {
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(i as u64));
            let pose = TablePose::new(
                rng.random_range(-40.0..40.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-180.0..180.0),
            );
            let tilt = rng.random_range(0.0..=params.max_tilt_deg);
            let azimuth = rng.random_range(-180.0..180.0);
            // aim near the part, not exactly at it
            let target = [
                pose.x_mm + rng.random_range(-15.0..15.0),
                pose.y_mm + rng.random_range(-15.0..15.0),
            ];
            let mut scene = Scene::empty(seed ^ (i as u64) << 20);
            scene.camera = Camera::orbit(
                params.width,
                params.height,
                params.focal_px,
                params.distance_mm,
                tilt,
                azimuth,
                target,
            )?;
            let r = rng.random_range(0.0..wsum);
            scene.light = if r < params.light_weights[0] {
                Light::Optimal
            } else if r < params.light_weights[0] + params.light_weights[1] {
                Light::Worse
            } else {
                Light::Poor
            };
            if rng.random_bool(params.textured_probability) {
                scene.background = [Background::Wood, Background::Cloth, Background::Clutter]
                    [rng.random_range(0..3)];
            }
            scene.texture_seed = rng.random();
            scene.noise_seed = rng.random();
            scene.instances.push(Instance {
                part,
                pose,
                colour: part.colour,
                base_z_mm: 0.0,
            });
            let out = render_scene(&scene)?;
            Ok(View {
                image: out.image,
                truth: out.truth,
            })
        })
        .collect()
}
