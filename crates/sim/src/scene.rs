//! Scenes: parts posed on the table (with stacking), background, light,
//! camera, noise and blur; the paper's presets and random scenes.

use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, SCENE_HEIGHT, SCENE_WIDTH};
use crate::catalogue::{find_part, Colour, Part};
use crate::error::{check_range, Result, SimError};
use crate::pose::TablePose;
use crate::texture::Background;

/// Illumination level (the paper's positioning experiments: optimal, worse, poor).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Light {
    /// Bright, even, soft light from high above; little noise.
    Optimal,
    /// Dimmer, lower and harder directional light: longer shadows, an uneven
    /// brightness gradient, more noise.
    Worse,
    /// Dark: weak low light, long hard shadows, strong gradient, low contrast,
    /// much noise.
    Poor,
}

/// The numbers behind a [`Light`] level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LightParams {
    /// Ambient (shadow-side) intensity, 0..1.
    pub ambient: f64,
    /// Directional intensity, 0..1 (times sin(elevation) on horizontal faces).
    pub direct: f64,
    /// Azimuth of the direction towards the light, degrees (table frame, ccw from +x).
    pub azimuth_deg: f64,
    /// Elevation of the light above the table plane, degrees.
    pub elevation_deg: f64,
    /// Angular radius of the light source, degrees (penumbra softness).
    pub softness_deg: f64,
    /// Sensor noise standard deviation, grey levels (of 255).
    pub noise_std: f64,
    /// Relative change of brightness per 100 mm along `gradient_azimuth_deg`.
    pub gradient_per_100mm: f64,
    /// Direction of increasing brightness, degrees.
    pub gradient_azimuth_deg: f64,
}

impl Light {
    /// All levels, best first.
    pub const ALL: [Light; 3] = [Light::Optimal, Light::Worse, Light::Poor];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Light::Optimal => "optimal",
            Light::Worse => "worse",
            Light::Poor => "poor",
        }
    }

    /// The level's parameters.
    pub fn params(self) -> LightParams {
        match self {
            Light::Optimal => LightParams {
                ambient: 0.45,
                direct: 0.60,
                azimuth_deg: 120.0,
                elevation_deg: 70.0,
                softness_deg: 10.0,
                noise_std: 1.5,
                gradient_per_100mm: 0.02,
                gradient_azimuth_deg: 120.0,
            },
            Light::Worse => LightParams {
                ambient: 0.20,
                direct: 0.60,
                azimuth_deg: 150.0,
                elevation_deg: 40.0,
                softness_deg: 3.0,
                noise_std: 4.0,
                gradient_per_100mm: 0.18,
                gradient_azimuth_deg: 150.0,
            },
            Light::Poor => LightParams {
                ambient: 0.12,
                direct: 0.45,
                azimuth_deg: 200.0,
                elevation_deg: 25.0,
                softness_deg: 1.5,
                noise_std: 6.5,
                gradient_per_100mm: 0.30,
                gradient_azimuth_deg: 200.0,
            },
        }
    }
}

impl FromStr for Light {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self> {
        Light::ALL
            .into_iter()
            .find(|l| l.name() == s.to_ascii_lowercase())
            .ok_or_else(|| SimError::UnknownLight(s.to_string()))
    }
}

/// One part placed in a scene.
#[derive(Debug, Clone)]
pub struct Instance {
    /// The catalogue part.
    pub part: &'static Part,
    /// Pose of its model frame on the table.
    pub pose: TablePose,
    /// Its colour (defaults to the part's colour).
    pub colour: Colour,
    /// Height of the surface it lies on, mm (0 = the table); its top face is
    /// at `base_z_mm + part.height_mm`.
    pub base_z_mm: f64,
}

impl Instance {
    /// A part by name lying on the table at `pose`, in its default colour.
    pub fn new(name: &str, pose: TablePose) -> Result<Instance> {
        let part = find_part(name)?;
        Ok(Instance {
            part,
            pose,
            colour: part.colour,
            base_z_mm: 0.0,
        })
    }

    /// The same instance in another colour.
    pub fn with_colour(mut self, colour: Colour) -> Instance {
        self.colour = colour;
        self
    }

    /// Height of the top face above the table, mm.
    pub fn top_z_mm(&self) -> f64 {
        self.base_z_mm + self.part.height_mm
    }

    /// Whether the table point `p` (mm) lies inside this instance's top face
    /// outline (vertical projection; holes excluded).
    pub fn covers_table_point(&self, p: [f64; 2]) -> bool {
        self.part.signed_distance_mm(self.pose.apply_inverse(p)) < 0.0
    }
}

/// The three kinds of scenes of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Slats, nuts, rims, tyres and a spanner, overlapping, plain background.
    Scene1,
    /// Slats, rims, a tyre, a nut and three unknown objects on a highly textured background.
    Scene2,
    /// Like scene1, seen at a 45° viewing angle.
    Scene3,
}

/// A complete simulated world as seen by one camera.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Parts in stacking order (later instances may lie on earlier ones).
    pub instances: Vec<Instance>,
    /// The table surface.
    pub background: Background,
    /// Seed of the background texture.
    pub texture_seed: u64,
    /// Illumination.
    pub light: Light,
    /// The camera.
    pub camera: Camera,
    /// Multiplier of the light level's sensor noise (1 = as the level says, 0 = none).
    pub noise_scale: f64,
    /// Defocus blur: Gaussian standard deviation, px (0 = sharp).
    pub blur_px: f64,
    /// Seed of the sensor noise.
    pub noise_seed: u64,
    /// Draw the parts' side walls (seen in tilted and off-centre views, and
    /// inside holes). The top face's contour stays the strong edge; turn
    /// this off for images of flat top faces only.
    pub sides: bool,
}

/// Default defocus blur of the scene camera, px.
pub const SCENE_BLUR_PX: f64 = 0.6;

impl Scene {
    /// An empty scene with a top-view 768 × 576 camera, plain background,
    /// optimal light.
    pub fn empty(seed: u64) -> Scene {
        Scene {
            instances: Vec::new(),
            background: Background::Plain,
            texture_seed: seed,
            light: Light::Optimal,
            camera: Camera::scene_top(SCENE_WIDTH, SCENE_HEIGHT).expect("default camera is valid"),
            noise_scale: 1.0,
            blur_px: SCENE_BLUR_PX,
            noise_seed: seed,
            sides: true,
        }
    }

    /// A preset mirroring the paper's example scenes: `scene1`, `scene2`,
    /// `scene3` (a fixed layout; `seed` drives the sensor noise), or
    /// `random1`, `random2`, `random3` (a random layout of that kind from `seed`).
    pub fn preset(name: &str, seed: u64) -> Result<Scene> {
        let (kind, layout_seed) = match name.to_ascii_lowercase().as_str() {
            "scene1" => (SceneKind::Scene1, PRESET_LAYOUTS[0]),
            "scene2" => (SceneKind::Scene2, PRESET_LAYOUTS[1]),
            "scene3" => (SceneKind::Scene3, PRESET_LAYOUTS[2]),
            "random1" => (SceneKind::Scene1, seed),
            "random2" => (SceneKind::Scene2, seed),
            "random3" => (SceneKind::Scene3, seed),
            _ => return Err(SimError::UnknownPreset(name.to_string())),
        };
        let mut s = Scene::random(kind, layout_seed)?;
        s.noise_seed = seed;
        Ok(s)
    }

    /// A random scene of the given kind (layout, colours, texture and noise from `seed`).
    pub fn random(kind: SceneKind, seed: u64) -> Result<Scene> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5cee);
        let mut scene = Scene::empty(seed);
        let slat_colours = [Colour::Yellow, Colour::Red, Colour::Blue, Colour::Green];
        let mut list: Vec<(&str, Colour)> = Vec::new();
        let slats =
            |list: &mut Vec<(&str, Colour)>, name: &'static str, n: usize, rng: &mut ChaCha8Rng| {
                for _ in 0..n {
                    list.push((name, slat_colours[rng.random_range(0..4)]));
                }
            };
        match kind {
            SceneKind::Scene1 | SceneKind::Scene3 => {
                slats(&mut list, "slat7", 2, &mut rng);
                slats(&mut list, "slat3", 4, &mut rng);
                if kind == SceneKind::Scene3 {
                    slats(&mut list, "slat5", 1, &mut rng);
                }
                list.extend([
                    ("tyre", Colour::White),
                    ("tyre", Colour::White),
                    ("rim", Colour::Red),
                    ("rim", Colour::Red),
                    ("nut", Colour::Orange),
                    ("nut", Colour::Orange),
                    ("spanner", Colour::Green),
                ]);
            }
            SceneKind::Scene2 => {
                slats(&mut list, "slat7", 1, &mut rng);
                slats(&mut list, "slat5", 2, &mut rng);
                slats(&mut list, "slat3", 3, &mut rng);
                list.extend([
                    ("tyre", Colour::White),
                    ("rim", Colour::Red),
                    ("rim", Colour::Red),
                    ("rim", Colour::Red),
                    ("nut", Colour::Orange),
                    ("spanner", Colour::Green),
                    ("angle_block", Colour::Wood),
                    ("triangle_plate", Colour::Blue),
                ]);
            }
        }
        // shuffle the stacking order a little, but keep big flat parts mostly below
        for i in (1..list.len()).rev() {
            if rng.random_bool(0.35) {
                let j = rng.random_range(0..=i);
                list.swap(i, j);
            }
        }
        match kind {
            SceneKind::Scene1 => {}
            SceneKind::Scene2 => {
                scene.background = if rng.random_bool(0.5) {
                    Background::Clutter
                } else if rng.random_bool(0.5) {
                    Background::Wood
                } else {
                    Background::Cloth
                };
            }
            SceneKind::Scene3 => {
                scene.camera = Camera::scene(SCENE_WIDTH, SCENE_HEIGHT, 45.0, 0.0, [0.0, 0.0])?;
            }
        }
        if kind == SceneKind::Scene2 && seed == PRESET_LAYOUTS[1] {
            scene.background = Background::Clutter;
        }
        layout(&mut scene, &list, &mut rng)?;
        Ok(scene)
    }

    /// Recomputes every instance's `base_z_mm` from the stacking order: each
    /// part lies on the highest top face among the earlier instances its
    /// outline overlaps (or on the table).
    pub fn stack(&mut self) {
        for i in 0..self.instances.len() {
            let samples = outline_samples(&self.instances[i], 2.0);
            let mut base: f64 = 0.0;
            for j in 0..i {
                let e = &self.instances[j];
                if samples.iter().any(|p| e.covers_table_point(*p)) {
                    base = base.max(e.top_z_mm());
                }
            }
            self.instances[i].base_z_mm = base;
        }
    }

    /// Checks the scene's numbers (noise, blur, poses) before rendering.
    pub fn validate(&self) -> Result<()> {
        check_range("noise_scale", self.noise_scale, 0.0, 10.0, "0..=10")?;
        check_range("blur_px", self.blur_px, 0.0, 10.0, "0..=10 px")?;
        for inst in &self.instances {
            check_range("pose x_mm", inst.pose.x_mm, -1e4, 1e4, "|x| <= 10000 mm")?;
            check_range("pose y_mm", inst.pose.y_mm, -1e4, 1e4, "|y| <= 10000 mm")?;
            check_range("pose angle_deg", inst.pose.angle_deg, -1e4, 1e4, "finite")?;
            check_range("base_z_mm", inst.base_z_mm, 0.0, 200.0, "0..=200 mm")?;
        }
        Ok(())
    }
}

/// Layout seeds of the fixed presets scene1, scene2, scene3.
const PRESET_LAYOUTS: [u64; 3] = [11, 24, 31];

/// Table points on a grid of `step_mm` inside an instance's outline.
pub(crate) fn outline_samples(inst: &Instance, step_mm: f64) -> Vec<[f64; 2]> {
    let b = inst.part.bbox_mm();
    let mut out = Vec::new();
    let mut y = b[1] + step_mm / 2.0;
    while y < b[3] {
        let mut x = b[0] + step_mm / 2.0;
        while x < b[2] {
            if inst.part.signed_distance_mm([x, y]) < 0.0 {
                out.push(inst.pose.apply([x, y]));
            }
            x += step_mm;
        }
        y += step_mm;
    }
    out
}

/// Whether the instance's outline (at its top height) projects inside the
/// image with a margin.
fn in_image(cam: &Camera, inst: &Instance, margin_px: f64) -> bool {
    let b = inst.part.bbox_mm();
    let z = inst.top_z_mm();
    [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]]
        .iter()
        .all(|c| {
            let t = inst.pose.apply(*c);
            [z, 0.0]
                .iter()
                .all(|zz| match cam.project([t[0], t[1], *zz]) {
                    Some(p) => {
                        p[0] >= margin_px
                            && p[1] >= margin_px
                            && p[0] <= cam.width as f64 - 1.0 - margin_px
                            && p[1] <= cam.height as f64 - 1.0 - margin_px
                    }
                    None => false,
                })
        })
}

/// Places the parts of `list` one after another: random poses, often next
/// to or on an earlier part, keeping every known part mostly visible.
fn layout(scene: &mut Scene, list: &[(&str, Colour)], rng: &mut ChaCha8Rng) -> Result<()> {
    let step = 2.5;
    let mut placed: Vec<(Instance, Vec<[f64; 2]>)> = Vec::new();
    // fraction of each placed part's samples still uncovered
    for (name, colour) in list {
        let proto = Instance::new(name, TablePose::identity())?.with_colour(*colour);
        let radius = {
            let b = proto.part.bbox_mm();
            (b[2] - b[0]).max(b[3] - b[1]) / 2.0
        };
        let mut best: Option<(f64, Instance, Vec<[f64; 2]>)> = None;
        for attempt in 0..300 {
            let pose = if !placed.is_empty() && rng.random_bool(0.35) {
                let (anchor, _) = &placed[rng.random_range(0..placed.len())];
                let ab = anchor.part.bbox_mm();
                let ar = (ab[2] - ab[0]).max(ab[3] - ab[1]) / 2.0;
                let d = rng.random_range(0.5..1.0) * (ar + radius);
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                TablePose::new(
                    anchor.pose.x_mm + d * a.cos(),
                    anchor.pose.y_mm + d * a.sin(),
                    rng.random_range(-180.0..180.0),
                )
            } else {
                TablePose::new(
                    rng.random_range(-190.0..190.0),
                    rng.random_range(-140.0..140.0),
                    rng.random_range(-180.0..180.0),
                )
            };
            let mut cand = proto.clone();
            cand.pose = pose;
            let samples = outline_samples(&cand, step);
            // base height: on the highest overlapped part
            let mut base: f64 = 0.0;
            let mut worst_visible: f64 = 1.0;
            let mut too_high = false;
            for (k, (e, es)) in placed.iter().enumerate() {
                let overlaps = samples.iter().any(|p| e.covers_table_point(*p));
                if overlaps {
                    base = base.max(e.top_z_mm());
                    // at most two layers: parts lie on the table or on a part that does
                    too_high |= e.base_z_mm > 0.0;
                }
                if e.part.known {
                    // visible fraction of e after the candidate and every later part
                    let vis = es
                        .iter()
                        .filter(|p| {
                            !cand.covers_table_point(**p)
                                && !placed[k + 1..]
                                    .iter()
                                    .any(|(l, _)| l.covers_table_point(**p))
                        })
                        .count() as f64
                        / es.len() as f64;
                    worst_visible = worst_visible.min(vis);
                }
            }
            cand.base_z_mm = base;
            if too_high || !in_image(&scene.camera, &cand, 6.0) {
                continue;
            }
            // Prefer overlapping placements that leave known parts visible.
            let overlap = base > 0.0;
            let min_vis = if attempt < 200 { 0.72 } else { 0.6 };
            let score = worst_visible + if overlap { 0.2 } else { 0.0 };
            if worst_visible >= min_vis && (overlap || attempt > 40) {
                best = Some((score, cand, samples));
                break;
            }
            if best.as_ref().is_none_or(|(s, _, _)| score > *s) {
                best = Some((score, cand, samples));
            }
        }
        let (_, inst, samples) = best.ok_or_else(|| {
            SimError::Geometry(format!("could not place {name} inside the camera view"))
        })?;
        placed.push((inst, samples));
    }
    scene.instances = placed.into_iter().map(|(i, _)| i).collect();
    scene.stack();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_have_the_paper_contents() {
        let s = Scene::preset("scene1", 7).unwrap();
        let count = |n: &str| s.instances.iter().filter(|i| i.part.name == n).count();
        assert_eq!(count("slat3"), 4);
        assert_eq!(count("slat7"), 2);
        assert_eq!(count("nut"), 2);
        assert_eq!(count("rim"), 2);
        assert_eq!(count("tyre"), 2);
        assert_eq!(count("spanner"), 1);
        assert_eq!(s.background, Background::Plain);
        assert!(
            s.instances.iter().any(|i| i.base_z_mm > 0.0),
            "parts overlap"
        );
        let s2 = Scene::preset("scene2", 7).unwrap();
        assert_eq!(s2.instances.iter().filter(|i| !i.part.known).count(), 3);
        assert_ne!(s2.background, Background::Plain);
        assert!(Scene::preset("scene9", 1).is_err());
    }

    #[test]
    fn random_scenes_are_deterministic() {
        let a = Scene::random(SceneKind::Scene2, 42).unwrap();
        let b = Scene::random(SceneKind::Scene2, 42).unwrap();
        let c = Scene::random(SceneKind::Scene2, 43).unwrap();
        let poses = |s: &Scene| s.instances.iter().map(|i| i.pose).collect::<Vec<_>>();
        assert_eq!(poses(&a), poses(&b));
        assert_ne!(poses(&a), poses(&c));
    }

    #[test]
    fn stacking_puts_overlapping_parts_on_top() {
        let mut s = Scene::empty(1);
        s.instances
            .push(Instance::new("slat7", TablePose::new(0.0, 0.0, 0.0)).unwrap());
        s.instances
            .push(Instance::new("slat3", TablePose::new(10.0, 5.0, 90.0)).unwrap());
        s.instances
            .push(Instance::new("nut", TablePose::new(150.0, 0.0, 0.0)).unwrap());
        s.stack();
        assert_eq!(s.instances[1].base_z_mm, 6.0);
        assert_eq!(s.instances[2].base_z_mm, 0.0);
    }
}
