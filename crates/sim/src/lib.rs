//! The simulated world of fuzzyvision: a catalogue of wooden construction-kit
//! parts, a table, a scene camera and an eye-in-hand camera, light and noise.
//!
//! It produces images with exact ground truth for tests and benchmarks. The
//! method library (`fuzzyvision`) never depends on this crate.
//!
//! # Conventions
//!
//! * Table frame: x right, y away from the viewer, z up; the table surface is
//!   z = 0; lengths in mm, angles in degrees (counter-clockwise seen from above).
//! * A part's model frame: origin at the part's centre = its optimal grasp
//!   point, x along its long axis (the gripper jaws close along y); the model
//!   plane is the part's top face, at `base_z_mm + height_mm` above the table.
//! * Pixels: x right, y down, origin at the centre of the top-left pixel.
//! * Homographies are named for what they map (`image_from_model`) and are
//!   3×3 row-major arrays acting on homogeneous column vectors.
//! * Grasp offsets: `gripper = part_pose.compose(&offset)`, i.e.
//!   `gripper_position = part_position + R(part_angle)·(dx, dy)`,
//!   `gripper_angle = part_angle + dα`; `offset_between(part, gripper)` inverts it.
//!
//! # Main entry points
//!
//! * [`catalogue`]: [`Part`], [`part`], [`all_parts`], [`Colour`].
//! * [`Scene::preset`] (`scene1`, `scene2`, `scene3`, `random1..3`),
//!   [`Scene::random`], [`render_scene`] → [`Rendered`] { image, [`GroundTruth`] }.
//! * [`render_hand_view`]: the eye-in-hand camera for any gripper pose over
//!   any scene; [`HandShot`]: one target part at the origin seen from a grasp offset.
//! * [`views`](fn@views): one part alone from varied viewpoints, light and backgrounds, for learning.
//!
//! ```
//! # fn main() -> fuzzyvision_sim::Result<()> {
//! use fuzzyvision_sim::{render_scene, Scene};
//! let scene = Scene::preset("scene1", 7)?;
//! let out = render_scene(&scene)?;
//! assert_eq!(out.image.dimensions(), (768, 576));
//! let slat = out.truth.of_part("slat3").next().unwrap();
//! assert_eq!(slat.circles.len(), 3);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

pub mod camera;
pub mod catalogue;
pub mod error;
pub mod hand;
pub mod pose;
pub mod render;
pub mod scene;
mod shape;
pub mod texture;
pub mod truth;
pub mod views;

pub use camera::Camera;
pub use catalogue::{
    all_parts, find_part, known_parts, part, Circle, Colour, Outline, Part, Segment,
};
pub use error::{Result, SimError};
pub use hand::{ExecutionNoise, HandImage, HandShot};
pub use pose::{offset_between, wrap_deg, TablePose};
pub use render::{
    render_hand_view, render_hand_view_with_truth, render_image, render_scene, Rendered,
};
pub use scene::{Instance, Light, LightParams, Scene, SceneKind};
pub use texture::Background;
pub use truth::{ground_truth, CircleTruth, GroundTruth, InstanceTruth, LineTruth};
pub use views::{views, views_with, View, ViewParams};
