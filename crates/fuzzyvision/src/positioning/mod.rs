//! Calibration-free fine-positioning: training pose planner, preprocessing, angle encoding, servo loop.
//!
//! The map from raw eye-in-hand images to motion corrections is learned from
//! images taken at known offsets around the optimal grasp pose (paper §3):
//!
//! ```text
//! image ─► preprocess (clip, channels, energy-normalise; ROI shifted to the
//!          centre for rotation) ─► two eigenspaces (translation, rotation)
//!       ─► B-spline fuzzy controllers x, y, L_a, L_b ─► Offset (dx, dy, dα)
//! ```
//!
//! * [`plan`](mod@plan) — the training poses for a part's rotational symmetry;
//! * [`angle`] — the continuous, symmetry-aware encoding `L_a`, `L_b`;
//! * [`preprocess`] — image vectors: channels, clipping, normalisation, shift;
//! * [`model`] — [`PositioningModel`]: params → fit → `predict(&image)`;
//! * [`refine`] — the sub-step angle refinement of the final estimate;
//! * [`servo`](mod@servo) — the closed loop until the correction is below tolerance.
//!
//! **Offset convention.** An [`Offset`] is the gripper pose relative to the
//! optimal grasp pose, expressed in the target part's frame:
//! `gripper_position = part_position + R(part_angle)·(x, y)`,
//! `gripper_angle = part_angle + angle`. A model predicts the offset; the
//! motion to command (in the gripper's own frame) is [`Offset::correction`],
//! its inverse as a rigid motion (≈ its negative for small angles).

pub mod angle;
pub mod model;
pub mod plan;
pub mod preprocess;
pub mod refine;
pub mod rules;
pub mod servo;

use serde::{Deserialize, Serialize};

pub use angle::{decode_angle, encode_angle, AngleCode};
pub use model::{PositioningModel, PositioningParams, TrainingSample};
pub use plan::{effective_symmetry, plan, training_angles, PlanParams};
pub use preprocess::{Channel, Preprocess};
pub use refine::{AngleRefinement, RefineParams};
pub use servo::{servo, ServoOutcome, ServoParams, ServoStep};

/// Errors of the positioning area (eigenspace, B-spline controllers, positioning).
#[derive(Debug, thiserror::Error)]
pub enum PositioningError {
    /// A parameter is out of its valid range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// Not enough training samples for what was asked.
    #[error("too few training samples: {samples} given, at least {needed} needed")]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// Vectors or lists of different lengths.
    #[error("dimension mismatch: expected {expected}, found {found}")]
    DimensionMismatch {
        /// The expected length.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// Images of different sizes.
    #[error("image size mismatch: expected {expected:?}, found {found:?}")]
    ImageSize {
        /// Expected (width, height) in pixels.
        expected: (u32, u32),
        /// Found (width, height) in pixels.
        found: (u32, u32),
    },
    /// A NaN or infinite value where a finite one is needed.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// A model file that is not a valid positioning model.
    #[error("{0}")]
    Format(String),
    /// The data cannot support the requested model.
    #[error("degenerate training data: {0}")]
    Degenerate(String),
}

/// Result of the positioning area.
pub type Result<T> = std::result::Result<T, PositioningError>;

/// A planar rigid offset: the gripper pose relative to the optimal grasp
/// pose, in the part's frame (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Offset {
    /// Offset along the part's x axis, mm.
    pub x_mm: f64,
    /// Offset along the part's y axis, mm.
    pub y_mm: f64,
    /// Gripper angle minus part angle, degrees (counter-clockwise positive).
    pub angle_deg: f64,
}

impl Offset {
    /// The offset `(x_mm, y_mm, angle_deg)`.
    pub fn new(x_mm: f64, y_mm: f64, angle_deg: f64) -> Self {
        Self {
            x_mm,
            y_mm,
            angle_deg,
        }
    }

    /// Whether all three values are finite.
    pub fn is_finite(&self) -> bool {
        self.x_mm.is_finite() && self.y_mm.is_finite() && self.angle_deg.is_finite()
    }

    /// Rigid composition `self ∘ then`: first `self`, then `then` expressed in
    /// the frame `self` leads to. `(t₁, α₁)∘(t₂, α₂) = (t₁ + R(α₁) t₂, α₁ + α₂)`.
    pub fn compose(&self, then: &Offset) -> Offset {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        Offset {
            x_mm: self.x_mm + c * then.x_mm - s * then.y_mm,
            y_mm: self.y_mm + s * then.x_mm + c * then.y_mm,
            angle_deg: self.angle_deg + then.angle_deg,
        }
    }

    /// The inverse rigid motion: `self.compose(&self.inverse())` is zero.
    pub fn inverse(&self) -> Offset {
        let (s, c) = (-self.angle_deg).to_radians().sin_cos();
        Offset {
            x_mm: -(c * self.x_mm - s * self.y_mm),
            y_mm: -(s * self.x_mm + c * self.y_mm),
            angle_deg: -self.angle_deg,
        }
    }

    /// The motion to command in the gripper's frame to cancel this offset:
    /// if the gripper is at `part ∘ self`, moving by `self.correction()`
    /// (in its own frame) brings it to the part's grasp pose.
    pub fn correction(&self) -> Offset {
        self.inverse()
    }

    /// The angle reduced to the symmetric interval `(−S/2, S/2]` of symmetry `S` degrees.
    pub fn wrapped(&self, symmetry_deg: f64) -> Offset {
        Offset {
            angle_deg: wrap_angle(self.angle_deg, symmetry_deg),
            ..*self
        }
    }
}

/// `angle_deg` reduced to `(−S/2, S/2]`.
pub fn wrap_angle(angle_deg: f64, symmetry_deg: f64) -> f64 {
    let mut a = angle_deg.rem_euclid(symmetry_deg);
    if a > symmetry_deg / 2.0 {
        a -= symmetry_deg;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correction_cancels_the_offset() {
        let o = Offset::new(3.0, -2.0, 30.0);
        let z = o.compose(&o.correction());
        assert!(z.x_mm.abs() < 1e-12 && z.y_mm.abs() < 1e-12 && z.angle_deg.abs() < 1e-12);
        let z = o.inverse().compose(&o);
        assert!(z.x_mm.abs() < 1e-12 && z.y_mm.abs() < 1e-12);
        // Small angles: correction ≈ negative.
        let c = Offset::new(1.0, 2.0, 0.0).correction();
        assert_eq!((c.x_mm, c.y_mm), (-1.0, -2.0));
    }

    #[test]
    fn wrap_is_symmetric() {
        assert_eq!(wrap_angle(50.0, 90.0), -40.0);
        assert_eq!(wrap_angle(-45.0, 90.0), 45.0);
        assert_eq!(wrap_angle(370.0, 360.0), 10.0);
    }
}
