//! The simulated robot cell: the scene, the robot touching reference points, robot
//! motion with execution noise, the hand camera, and the ground-truth checks.
//! This is the only place that looks at the simulator's ground truth.

use fuzzyvision::robot::Touch;
use fuzzyvision_sim::{
    offset_between, render_hand_view, wrap_deg, Camera, GroundTruth, Instance, InstanceTruth,
    Light, Scene, TablePose,
};
use image::RgbImage;

/// A small deterministic PRNG (SplitMix64) with uniform and Gaussian samples.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x6a09_e667_f3bc_c908)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal.
    pub fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Uniform index below `n` (n > 0).
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// How the simulated robot and its sensors err.
#[derive(Debug, Clone, Copy)]
pub struct Imperfections {
    /// Standard deviation of the scene camera's detection of the tool tip, px.
    pub touch_noise_px: f64,
    /// Standard deviation of every robot move, mm (x and y).
    pub move_noise_mm: f64,
    /// Standard deviation of every robot move, degrees.
    pub move_noise_deg: f64,
}

/// The reference points the robot touches: a 3 × 3 grid over its workspace
/// (the table area the scene camera looks at) per height.
pub fn reference_points(heights_mm: &[f64]) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for &z in heights_mm {
        for y in [-110.0, 0.0, 110.0] {
            for x in [-160.0, 0.0, 160.0] {
                out.push([x, y, z]);
            }
        }
    }
    out
}

/// Held-out check points: random positions in the workspace, at random
/// heights between the table and `max_z_mm` (where part top faces lie).
pub fn check_points(n: usize, max_z_mm: f64, rng: &mut Rng) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| {
            [
                rng.range(-170.0, 170.0),
                rng.range(-125.0, 125.0),
                rng.range(0.0, max_z_mm),
            ]
        })
        .collect()
}

/// The robot touches each point with its tool tip; the scene camera observes
/// the tip with Gaussian detection noise.
pub fn touch(camera: &Camera, points: &[[f64; 3]], noise_px: f64, rng: &mut Rng) -> Vec<Touch> {
    points
        .iter()
        .filter_map(|p| {
            let px = camera.project(*p)?;
            Some(Touch {
                image_px: [
                    px[0] + noise_px * rng.gaussian(),
                    px[1] + noise_px * rng.gaussian(),
                ],
                table_mm: *p,
            })
        })
        .collect()
}

/// The robot arm carrying the gripper and its hand camera.
pub struct Arm {
    /// The reached gripper pose (the truth; the controller never reads it).
    pub reached: TablePose,
    imperfections: Imperfections,
    rng: Rng,
}

impl Arm {
    /// An arm with its noise generator.
    pub fn new(imperfections: Imperfections, seed: u64) -> Arm {
        Arm {
            reached: TablePose::identity(),
            imperfections,
            rng: Rng::new(seed ^ 0xa4a4),
        }
    }

    fn jitter(&mut self, p: TablePose) -> TablePose {
        let i = self.imperfections;
        TablePose::new(
            p.x_mm + i.move_noise_mm * self.rng.gaussian(),
            p.y_mm + i.move_noise_mm * self.rng.gaussian(),
            wrap_deg(p.angle_deg + i.move_noise_deg * self.rng.gaussian()),
        )
    }

    /// Moves to an absolute pose in the table frame.
    pub fn move_to(&mut self, pose: TablePose) {
        self.reached = self.jitter(pose);
    }

    /// Moves relative to the current pose, in the gripper's own frame.
    pub fn move_by(&mut self, motion: TablePose) {
        let commanded = self.reached.compose(&motion);
        self.reached = self.jitter(commanded);
    }

    /// The hand camera's image at the current pose.
    pub fn look(&self, scene: &Scene, light: Light, seed: u64) -> anyhow::Result<RgbImage> {
        Ok(render_hand_view(scene, self.reached, light, seed)?)
    }
}

/// The truth instance a detection refers to: same part, nearest centre
/// within `max_px`.
pub fn match_truth<'a>(
    truth: &'a GroundTruth,
    part: &str,
    center_px: [f64; 2],
    max_px: f64,
) -> Option<&'a InstanceTruth> {
    truth
        .instances
        .iter()
        .filter(|t| t.part == part)
        .map(|t| {
            let d = (t.centre_px[0] - center_px[0]).hypot(t.centre_px[1] - center_px[1]);
            (d, t)
        })
        .filter(|(d, _)| *d <= max_px)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, t)| t)
}

/// Names of the scene instances lying on instance `index` (their base is at
/// or above its top face and their outlines overlap).
pub fn lying_on(scene: &Scene, index: usize) -> Vec<&'static str> {
    let target = &scene.instances[index];
    let b = target.part.bbox_mm();
    let mut samples = Vec::new();
    let step = 2.0;
    let mut y = b[1] + step / 2.0;
    while y < b[3] {
        let mut x = b[0] + step / 2.0;
        while x < b[2] {
            if target.part.signed_distance_mm([x, y]) < 0.0 {
                samples.push(target.pose.apply([x, y]));
            }
            x += step;
        }
        y += step;
    }
    scene
        .instances
        .iter()
        .enumerate()
        .filter(|(j, other)| {
            *j != index
                && other.base_z_mm >= target.top_z_mm() - 1e-6
                && samples.iter().any(|p| other.covers_table_point(*p))
        })
        .map(|(_, o): (usize, &Instance)| o.part.name)
        .collect()
}

/// The final gripper pose's error from the target's optimal grasp pose, in
/// the part's frame: (x mm, y mm, angle degrees reduced modulo the part's symmetry).
pub fn grasp_error(part_pose: &TablePose, gripper: &TablePose, symmetry_deg: f64) -> [f64; 3] {
    let o = offset_between(part_pose, gripper);
    let s = symmetry_deg.clamp(1.0, 360.0);
    let mut a = o.angle_deg.rem_euclid(s);
    if a > s / 2.0 {
        a -= s;
    }
    [o.x_mm, o.y_mm, a]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grasp_error_respects_symmetry() {
        let part = TablePose::new(10.0, 20.0, 30.0);
        let g = part.compose(&TablePose::new(1.0, -0.5, 178.0));
        let e = grasp_error(&part, &g, 180.0);
        assert!((e[0] - 1.0).abs() < 1e-9 && (e[1] + 0.5).abs() < 1e-9);
        assert!((e[2] + 2.0).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn the_part_on_top_is_found() {
        let mut s = Scene::empty(1);
        s.instances
            .push(Instance::new("slat7", TablePose::new(0.0, 0.0, 0.0)).unwrap());
        s.instances
            .push(Instance::new("slat3", TablePose::new(10.0, 5.0, 90.0)).unwrap());
        s.stack();
        assert_eq!(lying_on(&s, 0), vec!["slat3"]);
        assert!(lying_on(&s, 1).is_empty());
    }
}
