//! The servo loop: image → estimate → correction, repeated until the correction is small.

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::model::PositioningModel;
use super::{Offset, PositioningError};

/// When the loop stops.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoParams {
    /// Converged when `|x|` and `|y|` of the estimate are below this, mm (paper: 0.5).
    pub tolerance_mm: f64,
    /// Converged when `|α|` of the estimate is below this, degrees (paper: 1).
    pub tolerance_deg: f64,
    /// Give up after this many steps.
    pub max_steps: usize,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            tolerance_mm: 0.5,
            tolerance_deg: 1.0,
            max_steps: 10,
        }
    }
}

/// One step of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoStep {
    /// The estimated offset from this step's image.
    pub estimate: Offset,
    /// The motion commanded (gripper frame), `estimate.correction()`.
    pub correction: Offset,
}

/// The outcome of [`servo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoOutcome {
    /// Every step, in order (each step takes one image and makes one move).
    pub steps: Vec<ServoStep>,
    /// Whether the last estimate was within tolerance.
    pub converged: bool,
}

/// Runs the loop: take an image with `look`, estimate the offset, command
/// its correction with `act` (a motion in the gripper's frame), until the
/// estimate is within tolerance — the final small correction is still
/// applied — or `max_steps` moves were made.
pub fn servo<E: From<PositioningError>>(
    model: &PositioningModel,
    params: &ServoParams,
    mut look: impl FnMut() -> Result<RgbImage, E>,
    mut act: impl FnMut(&Offset) -> Result<(), E>,
) -> Result<ServoOutcome, E> {
    let mut steps = Vec::new();
    let mut converged = false;
    for _ in 0..params.max_steps {
        let image = look()?;
        let estimate = model.predict(&image)?;
        let correction = estimate.correction();
        act(&correction)?;
        steps.push(ServoStep {
            estimate,
            correction,
        });
        if estimate.x_mm.abs() < params.tolerance_mm
            && estimate.y_mm.abs() < params.tolerance_mm
            && estimate.angle_deg.abs() < params.tolerance_deg
        {
            converged = true;
            break;
        }
    }
    Ok(ServoOutcome { steps, converged })
}
