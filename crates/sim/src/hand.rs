//! The eye-in-hand shot: one target part at the table origin seen by the
//! hand camera from a gripper offset, optionally partly covered, with robot
//! execution noise.

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::catalogue::{find_part, Colour, Part};
use crate::error::{check_range, Result, SimError};
use crate::pose::{offset_between, TablePose};
use crate::render::render_hand_view;
use crate::scene::{outline_samples, Instance, Light, Scene};
use crate::texture::Background;

/// Robot execution noise: the reached gripper pose differs from the
/// commanded one by independent Gaussian errors with these standard
/// deviations (table frame). Zero (the default) means exact execution.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExecutionNoise {
    /// Standard deviation of x and y, mm.
    pub xy_mm: f64,
    /// Standard deviation of the rotation, degrees.
    pub angle_deg: f64,
}

/// A hand-camera shot of one target part.
///
/// The target lies on the table with its model frame at the origin
/// (pose (0, 0, 0)). `offset` is the commanded gripper pose relative to the
/// optimal grasp pose, expressed in the target part's frame:
/// `gripper_position = part_position + R(part_angle)·(dx, dy)`,
/// `gripper_angle = part_angle + dα` (see [`TablePose::compose`]).
#[derive(Debug, Clone)]
pub struct HandShot {
    /// The target part.
    pub part: &'static Part,
    /// Colour variant (defaults to the part's colour; e.g. blue for the blue cube).
    pub colour: Colour,
    /// Commanded gripper offset from the optimal grasp pose.
    pub offset: TablePose,
    /// Light level.
    pub light: Light,
    /// If set, another part (a wooden 7-hole slat lying on the target) covers
    /// about this fraction of the target's top face, in [0, 1).
    pub cover: Option<f64>,
    /// Direction (in the target's frame, degrees) from which the cover comes.
    pub cover_from_deg: f64,
    /// Robot execution noise (off by default).
    pub execution_noise: ExecutionNoise,
    /// Table background.
    pub background: Background,
    /// Seed of sensor noise and execution noise.
    pub seed: u64,
}

/// The result of a [`HandShot`].
#[derive(Debug, Clone)]
pub struct HandImage {
    /// The hand-camera image (192 × 156).
    pub image: RgbImage,
    /// Pose of the target part on the table (the origin).
    pub target: TablePose,
    /// Commanded gripper pose on the table.
    pub commanded: TablePose,
    /// Reached gripper pose on the table (commanded + execution noise).
    pub reached: TablePose,
    /// The reached pose as an offset from the optimal grasp pose (exact truth
    /// for the image).
    pub reached_offset: TablePose,
    /// Fraction of the target's top face covered by the cover part (0 without cover).
    pub covered_fraction: f64,
}

impl HandShot {
    /// A shot of the named part at the optimal grasp pose, optimal light, no
    /// cover, no execution noise, seed 0.
    pub fn new(part_name: &str) -> Result<HandShot> {
        let part = find_part(part_name)?;
        Ok(HandShot {
            part,
            colour: part.colour,
            offset: TablePose::identity(),
            light: Light::Optimal,
            cover: None,
            cover_from_deg: 45.0,
            execution_noise: ExecutionNoise::default(),
            background: Background::Plain,
            seed: 0,
        })
    }

    /// The world the shot sees: the target at the origin, plus the cover part
    /// if any. It does not depend on the offset or the seed, so a servo loop
    /// can render it repeatedly with [`render_hand_view`].
    pub fn world(&self) -> Result<(Scene, f64)> {
        let mut scene = Scene::empty(0);
        scene.background = self.background;
        scene.light = self.light;
        let target = Instance {
            part: self.part,
            pose: TablePose::identity(),
            colour: self.colour,
            base_z_mm: 0.0,
        };
        let samples = outline_samples(&target, 0.5);
        scene.instances.push(target);
        let mut covered = 0.0;
        if let Some(cover) = self.cover {
            check_range("cover", cover, 0.0, 0.999, "0 <= cover < 1")?;
            if cover > 0.0 {
                let (s, c) = self.cover_from_deg.to_radians().sin_cos();
                let cover_at = |dist: f64| -> Instance {
                    Instance {
                        part: crate::catalogue::part("slat7").expect("slat7 is in the catalogue"),
                        pose: TablePose::new(dist * c, dist * s, self.cover_from_deg + 90.0),
                        colour: Colour::Wood,
                        base_z_mm: self.part.height_mm,
                    }
                };
                let frac = |inst: &Instance| {
                    samples
                        .iter()
                        .filter(|p| inst.covers_table_point(**p))
                        .count() as f64
                        / samples.len() as f64
                };
                let b = self.part.bbox_mm();
                let far = (b[2] - b[0]).hypot(b[3] - b[1]) / 2.0 + 12.0;
                let max = frac(&cover_at(0.0));
                if cover > max {
                    return Err(SimError::OutOfRange {
                        name: "cover",
                        value: cover,
                        allowed: "at most what one 20 mm slat across the part can cover",
                    });
                }
                let (mut lo, mut hi) = (0.0, far); // frac(lo) >= cover >= frac(hi)
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if frac(&cover_at(mid)) >= cover {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let inst = cover_at(lo);
                covered = frac(&inst);
                scene.instances.push(inst);
            }
        }
        Ok((scene, covered))
    }

    /// Renders the shot.
    pub fn render(&self) -> Result<HandImage> {
        for (n, v, lim) in [
            ("offset x_mm", self.offset.x_mm, 200.0),
            ("offset y_mm", self.offset.y_mm, 200.0),
            ("offset angle_deg", self.offset.angle_deg, 360.0),
        ] {
            check_range(n, v, -lim, lim, "|x|,|y| <= 200 mm, |angle| <= 360°")?;
        }
        check_range(
            "noise xy_mm",
            self.execution_noise.xy_mm,
            0.0,
            50.0,
            "0..=50 mm",
        )?;
        check_range(
            "noise angle_deg",
            self.execution_noise.angle_deg,
            0.0,
            90.0,
            "0..=90 degrees",
        )?;
        let (scene, covered) = self.world()?;
        let target = TablePose::identity();
        let commanded = target.compose(&self.offset);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xe0ec_0de5);
        let mut normal = || {
            // Box–Muller
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let n = self.execution_noise;
        let reached = TablePose::new(
            commanded.x_mm + n.xy_mm * normal(),
            commanded.y_mm + n.xy_mm * normal(),
            crate::pose::wrap_deg(commanded.angle_deg + n.angle_deg * normal()),
        );
        let image = render_hand_view(&scene, reached, self.light, self.seed)?;
        Ok(HandImage {
            image,
            target,
            commanded,
            reached,
            reached_offset: offset_between(&target, &reached),
            covered_fraction: covered,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cover_reaches_the_requested_fraction() {
        let mut shot = HandShot::new("cube").unwrap();
        shot.cover = Some(0.2);
        let (scene, covered) = shot.world().unwrap();
        assert_eq!(scene.instances.len(), 2);
        assert!((covered - 0.2).abs() < 0.01, "{covered}");
        shot.cover = Some(0.95);
        assert!(shot.world().is_err());
        shot.cover = Some(1.0);
        assert!(shot.world().is_err());
    }

    #[test]
    fn execution_noise_moves_the_reached_pose_only_when_on() {
        let mut shot = HandShot::new("slat3").unwrap();
        shot.offset = TablePose::new(3.0, -2.0, 10.0);
        let a = shot.render().unwrap();
        assert_eq!(a.reached, a.commanded);
        assert!((a.reached_offset.x_mm - 3.0).abs() < 1e-9);
        shot.execution_noise = ExecutionNoise {
            xy_mm: 1.0,
            angle_deg: 1.0,
        };
        let b = shot.render().unwrap();
        assert_ne!(b.reached, b.commanded);
        assert_eq!(b.image.dimensions(), (192, 156));
    }
}
