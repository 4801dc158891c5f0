//! Pinhole cameras over the table: the scene camera (top or tilted view) and
//! the eye-in-hand camera rigidly attached to the gripper.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_range, Result, SimError};
use crate::pose::TablePose;

/// Default scene image width, px.
pub const SCENE_WIDTH: u32 = 768;
/// Default scene image height, px.
pub const SCENE_HEIGHT: u32 = 576;
/// Distance of the scene camera from its target point on the table, mm.
pub const SCENE_DISTANCE_MM: f64 = 1000.0;
/// Focal length of the scene camera for a 768 px wide image, px
/// (the top view then sees about 427 mm × 320 mm of the table).
pub const SCENE_FOCAL_PX: f64 = 1800.0;
/// Largest allowed viewing (tilt) angle from the vertical, degrees.
pub const MAX_TILT_DEG: f64 = 75.0;

/// Default hand-camera image width, px.
pub const HAND_WIDTH: u32 = 192;
/// Default hand-camera image height, px.
pub const HAND_HEIGHT: u32 = 156;
/// Height of the hand camera's centre above the table, mm (the gripper moves
/// in the plane at this fixed height).
pub const HAND_HEIGHT_MM: f64 = 250.0;
/// Width of the table strip the hand camera sees at the table plane, mm
/// (the height is `HAND_VIEW_MM * 156 / 192` ≈ 89 mm).
pub const HAND_VIEW_MM: f64 = 110.0;

/// A pinhole camera: intrinsics plus its pose over the table.
///
/// Camera frame: x right, y down (image axes), z along the viewing direction.
/// Pixel coordinates: x right, y down, origin at the top-left pixel's centre,
/// so the principal point of a centred camera is `((w-1)/2, (h-1)/2)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length along x, px.
    pub fx_px: f64,
    /// Focal length along y, px.
    pub fy_px: f64,
    /// Principal point x, px.
    pub cx_px: f64,
    /// Principal point y, px.
    pub cy_px: f64,
    /// Camera centre in the table frame, mm.
    pub centre_mm: [f64; 3],
    /// Rotation camera ← table, 3×3 row-major (rows are the camera axes in table coordinates).
    pub camera_from_table: [f64; 9],
}

pub(crate) fn to_rows(m: &Matrix3<f64>) -> [f64; 9] {
    [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ]
}

pub(crate) fn from_rows(a: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8])
}

fn check_size(width: u32, height: u32) -> Result<()> {
    if !(16..=8192).contains(&width) {
        return Err(SimError::OutOfRange {
            name: "width",
            value: width as f64,
            allowed: "16..=8192 px",
        });
    }
    if !(16..=8192).contains(&height) {
        return Err(SimError::OutOfRange {
            name: "height",
            value: height as f64,
            allowed: "16..=8192 px",
        });
    }
    Ok(())
}

impl Camera {
    /// A camera at `centre_mm` looking at `target_mm` with image x axis
    /// along `right` (projected to be perpendicular to the viewing direction).
    fn look_at(
        width: u32,
        height: u32,
        f_px: f64,
        centre_mm: [f64; 3],
        forward: Vector3<f64>,
        right: Vector3<f64>,
    ) -> Camera {
        let z = forward.normalize();
        let x = (right - z * right.dot(&z)).normalize();
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        Camera {
            width,
            height,
            fx_px: f_px,
            fy_px: f_px,
            cx_px: (width as f64 - 1.0) / 2.0,
            cy_px: (height as f64 - 1.0) / 2.0,
            centre_mm,
            camera_from_table: to_rows(&r),
        }
    }

    /// The scene camera looking at `target_mm` on the table from
    /// `SCENE_DISTANCE_MM` away, tilted `tilt_deg` from the vertical, the
    /// viewer standing at azimuth `azimuth_deg` (0 = in front, on the −y side;
    /// counter-clockwise seen from above). The focal length scales with the
    /// width so the field of view does not depend on the image size.
    pub fn scene(
        width: u32,
        height: u32,
        tilt_deg: f64,
        azimuth_deg: f64,
        target_mm: [f64; 2],
    ) -> Result<Camera> {
        let f = SCENE_FOCAL_PX * width as f64 / SCENE_WIDTH as f64;
        Camera::orbit(
            width,
            height,
            f,
            SCENE_DISTANCE_MM,
            tilt_deg,
            azimuth_deg,
            target_mm,
        )
    }

    /// A camera with focal length `f_px` at `distance_mm` from `target_mm`
    /// on the table, tilted `tilt_deg` from the vertical (0..=75), seen from
    /// azimuth `azimuth_deg` (0 = from the −y side). Image x stays horizontal.
    pub fn orbit(
        width: u32,
        height: u32,
        f_px: f64,
        distance_mm: f64,
        tilt_deg: f64,
        azimuth_deg: f64,
        target_mm: [f64; 2],
    ) -> Result<Camera> {
        check_size(width, height)?;
        check_range("tilt_deg", tilt_deg, 0.0, MAX_TILT_DEG, "0..=75 degrees")?;
        check_range("focal length f_px", f_px, 1.0, 1e6, "1..=1e6 px")?;
        check_range("distance_mm", distance_mm, 50.0, 1e5, "50..=100000 mm")?;
        check_range(
            "azimuth_deg",
            azimuth_deg,
            -3600.0,
            3600.0,
            "a finite angle in degrees",
        )?;
        for v in target_mm {
            check_range("target_mm", v, -1e4, 1e4, "|v| <= 10000 mm")?;
        }
        let t = tilt_deg.to_radians();
        let (sp, cp) = azimuth_deg.to_radians().sin_cos();
        let dir = Vector3::new(-t.sin() * sp, -t.sin() * cp, t.cos());
        let c = Vector3::new(target_mm[0], target_mm[1], 0.0) + dir * distance_mm;
        Ok(Camera::look_at(
            width,
            height,
            f_px,
            [c.x, c.y, c.z],
            -dir,
            Vector3::new(cp, -sp, 0.0),
        ))
    }

    /// The scene camera looking straight down at the table origin.
    pub fn scene_top(width: u32, height: u32) -> Result<Camera> {
        Camera::scene(width, height, 0.0, 0.0, [0.0, 0.0])
    }

    /// The eye-in-hand camera for a gripper at `gripper` (default image size
    /// 192 × 156). The camera looks straight down from `HAND_HEIGHT_MM`; the
    /// image centre is the gripper's grasp point; image x runs along the
    /// gripper's x axis (the jaws close along its y axis, which points up in
    /// the image). At the optimal grasp pose the part's long axis is horizontal
    /// in the image and its centre at the image centre.
    pub fn hand(gripper: TablePose) -> Camera {
        Camera::hand_sized(gripper, HAND_WIDTH, HAND_HEIGHT)
            .expect("the default hand image size is valid")
    }

    /// [`Camera::hand`] with another image size (the field of view stays
    /// `HAND_VIEW_MM` wide).
    pub fn hand_sized(gripper: TablePose, width: u32, height: u32) -> Result<Camera> {
        check_size(width, height)?;
        for (n, v) in [
            ("gripper x_mm", gripper.x_mm),
            ("gripper y_mm", gripper.y_mm),
        ] {
            check_range(n, v, -1e4, 1e4, "|v| <= 10000 mm")?;
        }
        check_range(
            "gripper angle_deg",
            gripper.angle_deg,
            -3600.0,
            3600.0,
            "a finite angle",
        )?;
        let (s, c) = gripper.angle_deg.to_radians().sin_cos();
        let f = width as f64 * HAND_HEIGHT_MM / HAND_VIEW_MM;
        Ok(Camera::look_at(
            width,
            height,
            f,
            [gripper.x_mm, gripper.y_mm, HAND_HEIGHT_MM],
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(c, s, 0.0),
        ))
    }

    /// Intrinsic matrix K, 3×3 row-major.
    pub fn k(&self) -> [f64; 9] {
        [
            self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0,
        ]
    }

    pub(crate) fn k_matrix(&self) -> Matrix3<f64> {
        from_rows(&self.k())
    }

    pub(crate) fn rotation(&self) -> Matrix3<f64> {
        from_rows(&self.camera_from_table)
    }

    pub(crate) fn centre(&self) -> Vector3<f64> {
        Vector3::new(self.centre_mm[0], self.centre_mm[1], self.centre_mm[2])
    }

    /// Projects a table-frame point (mm) to pixels; `None` if it is behind the camera.
    pub fn project(&self, p_mm: [f64; 3]) -> Option<[f64; 2]> {
        let pc = self.rotation() * (Vector3::new(p_mm[0], p_mm[1], p_mm[2]) - self.centre());
        if pc.z <= 1e-9 {
            return None;
        }
        Some([
            self.fx_px * pc.x / pc.z + self.cx_px,
            self.fy_px * pc.y / pc.z + self.cy_px,
        ])
    }

    /// Homography pixel ← (x, y, 1) of the horizontal plane at height `z_mm`.
    pub fn image_from_plane(&self, z_mm: f64) -> Matrix3<f64> {
        let r = self.rotation();
        let t = r * (Vector3::new(0.0, 0.0, z_mm) - self.centre());
        let m = Matrix3::from_columns(&[r.column(0).into(), r.column(1).into(), t]);
        self.k_matrix() * m
    }

    /// Homography pixel ← table plane (z = 0), 3×3 row-major.
    pub fn image_from_table(&self) -> [f64; 9] {
        to_rows(&self.image_from_plane(0.0))
    }

    /// Ray through pixel `(u, v)`: direction in the table frame (not normalised).
    #[inline]
    pub(crate) fn ray_dir(&self, kinv_rt: &Matrix3<f64>, u: f64, v: f64) -> Vector3<f64> {
        kinv_rt * Vector3::new(u, v, 1.0)
    }

    /// `Rᵀ K⁻¹`: maps homogeneous pixels to ray directions in the table frame.
    pub(crate) fn table_ray_from_pixel(&self) -> Matrix3<f64> {
        let kinv = Matrix3::new(
            1.0 / self.fx_px,
            0.0,
            -self.cx_px / self.fx_px,
            0.0,
            1.0 / self.fy_px,
            -self.cy_px / self.fy_px,
            0.0,
            0.0,
            1.0,
        );
        self.rotation().transpose() * kinv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_view_maps_axes() {
        let cam = Camera::scene_top(768, 576).unwrap();
        let o = cam.project([0.0, 0.0, 0.0]).unwrap();
        assert!((o[0] - 383.5).abs() < 1e-9 && (o[1] - 287.5).abs() < 1e-9);
        let px = cam.project([10.0, 0.0, 0.0]).unwrap();
        let py = cam.project([0.0, 10.0, 0.0]).unwrap();
        assert!((px[0] - o[0] - 18.0).abs() < 1e-9); // table x → image right
        assert!((py[1] - o[1] + 18.0).abs() < 1e-9); // table y → image up
    }

    #[test]
    fn homography_agrees_with_projection() {
        for tilt in [0.0, 45.0, 60.0] {
            let cam = Camera::scene(640, 480, tilt, 20.0, [5.0, -3.0]).unwrap();
            let h = cam.image_from_plane(12.0);
            let p = [37.0, -21.0, 12.0];
            let q = cam.project(p).unwrap();
            let w = h * Vector3::new(p[0], p[1], 1.0);
            assert!((w.x / w.z - q[0]).abs() < 1e-9 && (w.y / w.z - q[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn hand_camera_sees_about_110_by_90() {
        let g = TablePose::new(20.0, 30.0, 90.0);
        let cam = Camera::hand(g);
        let c = cam.project([20.0, 30.0, 0.0]).unwrap();
        assert!((c[0] - 95.5).abs() < 1e-9 && (c[1] - 77.5).abs() < 1e-9);
        // 55 mm along the gripper x axis (= table +y at 90°) reaches the right edge
        let r = cam.project([20.0, 85.0, 0.0]).unwrap();
        assert!((r[0] - c[0] - 96.0).abs() < 1e-9);
        assert!((HAND_HEIGHT as f64 * HAND_VIEW_MM / HAND_WIDTH as f64 - 89.4).abs() < 0.1);
    }

    #[test]
    fn bad_camera_inputs_are_errors() {
        assert!(Camera::scene(768, 576, 80.0, 0.0, [0.0, 0.0]).is_err());
        assert!(Camera::scene(768, 576, f64::NAN, 0.0, [0.0, 0.0]).is_err());
        assert!(Camera::scene(2, 576, 0.0, 0.0, [0.0, 0.0]).is_err());
    }
}
