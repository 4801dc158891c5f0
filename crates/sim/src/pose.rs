//! Planar poses on the table (parts and the gripper) and their composition.

use serde::{Deserialize, Serialize};

/// A planar pose on the table plane: position in mm (table frame: x right,
/// y away from the viewer, z up, table surface at z = 0) and rotation about
/// the vertical axis in degrees (counter-clockwise seen from above).
///
/// As a rigid transform it maps a point `p` of the posed frame to the table:
/// `table = (x_mm, y_mm) + R(angle_deg) · p`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TablePose {
    /// Position x, mm.
    pub x_mm: f64,
    /// Position y, mm.
    pub y_mm: f64,
    /// Rotation about the vertical axis, degrees (counter-clockwise from above).
    pub angle_deg: f64,
}

/// Wraps an angle in degrees into (-180, 180].
pub fn wrap_deg(angle_deg: f64) -> f64 {
    let mut a = angle_deg % 360.0;
    if a <= -180.0 {
        a += 360.0;
    } else if a > 180.0 {
        a -= 360.0;
    }
    a
}

impl TablePose {
    /// A pose from its three numbers.
    pub fn new(x_mm: f64, y_mm: f64, angle_deg: f64) -> Self {
        Self {
            x_mm,
            y_mm,
            angle_deg,
        }
    }

    /// The identity pose (origin, angle 0).
    pub fn identity() -> Self {
        Self::default()
    }

    /// Maps a point given in this pose's frame (mm) to the table frame.
    pub fn apply(&self, p_mm: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        [
            self.x_mm + c * p_mm[0] - s * p_mm[1],
            self.y_mm + s * p_mm[0] + c * p_mm[1],
        ]
    }

    /// Maps a table point (mm) into this pose's frame.
    pub fn apply_inverse(&self, p_mm: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let dx = p_mm[0] - self.x_mm;
        let dy = p_mm[1] - self.y_mm;
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// `self ∘ offset`: the pose reached by applying `offset`, expressed in
    /// this pose's frame. This is exactly the grasp-offset convention:
    /// `gripper = part.compose(&offset)` means
    /// `gripper_position = part_position + R(part_angle)·(dx, dy)` and
    /// `gripper_angle = part_angle + dα` (wrapped into (-180, 180]).
    pub fn compose(&self, offset: &TablePose) -> TablePose {
        let [x, y] = self.apply([offset.x_mm, offset.y_mm]);
        TablePose::new(x, y, wrap_deg(self.angle_deg + offset.angle_deg))
    }

    /// The inverse transform: `p.compose(&p.inverse())` is the identity.
    pub fn inverse(&self) -> TablePose {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        TablePose::new(
            -(c * self.x_mm + s * self.y_mm),
            s * self.x_mm - c * self.y_mm,
            wrap_deg(-self.angle_deg),
        )
    }
}

/// The offset of `gripper` relative to `part` (the grasp-offset convention):
/// the unique `offset` with `part.compose(&offset) == gripper`, i.e.
/// `(dx, dy) = R(-part_angle)·(gripper_position − part_position)`,
/// `dα = gripper_angle − part_angle` wrapped into (-180, 180].
///
/// The correction a servo loop must apply to reach the optimal grasp pose is
/// `offset_between(part, gripper).inverse()` expressed in the gripper frame:
/// `gripper.compose(&offset_between(part, gripper).inverse()) == part`.
pub fn offset_between(part: &TablePose, gripper: &TablePose) -> TablePose {
    part.inverse().compose(gripper)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &TablePose, b: &TablePose) -> bool {
        (a.x_mm - b.x_mm).abs() < 1e-9
            && (a.y_mm - b.y_mm).abs() < 1e-9
            && wrap_deg(a.angle_deg - b.angle_deg).abs() < 1e-9
    }

    #[test]
    fn compose_matches_the_documented_offset_convention() {
        let part = TablePose::new(10.0, -5.0, 90.0);
        let off = TablePose::new(3.0, 1.0, 10.0);
        let g = part.compose(&off);
        // R(90°)·(3, 1) = (-1, 3)
        assert!(close(&g, &TablePose::new(9.0, -2.0, 100.0)));
        assert!(close(&offset_between(&part, &g), &off));
    }

    #[test]
    fn inverse_and_correction_round_trip() {
        let part = TablePose::new(-40.0, 12.5, -150.0);
        let gripper = TablePose::new(-37.0, 10.0, 170.0);
        let off = offset_between(&part, &gripper);
        assert!(close(&part.compose(&off), &gripper));
        assert!(close(&gripper.compose(&off.inverse()), &part));
        assert!(close(
            &part.compose(&part.inverse()),
            &TablePose::identity()
        ));
    }

    #[test]
    fn wrap_keeps_half_open_interval() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert!((wrap_deg(350.0) + 10.0).abs() < 1e-12);
        assert!((wrap_deg(-725.0) + 5.0).abs() < 1e-12);
    }
}
