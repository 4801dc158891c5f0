//! Ground truth of a rendered image: camera, table homography and, per part
//! instance, its pose, top-face homography, visible fraction and projected
//! primitives with their un-occluded extent.

use nalgebra::{Matrix2, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{to_rows, Camera};
use crate::catalogue::{Circle, Colour};
use crate::error::Result;
use crate::pose::TablePose;
use crate::render::{layers, light_direction, Layer};
use crate::scene::{Light, Scene};
use crate::texture::Background;

/// Ground truth of one image (serialisable to JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// The camera (intrinsics and pose).
    pub camera: Camera,
    /// Intrinsic matrix K, 3×3 row-major.
    pub k: [f64; 9],
    /// Homography pixel ← table plane z = 0 (x_mm, y_mm, 1), 3×3 row-major.
    pub image_from_table: [f64; 9],
    /// Light level.
    pub light: Light,
    /// Background kind.
    pub background: Background,
    /// Every part instance, in scene (stacking) order.
    pub instances: Vec<InstanceTruth>,
}

/// Ground truth of one part instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceTruth {
    /// Index in the scene's instance list.
    pub index: usize,
    /// Catalogue name.
    pub part: String,
    /// Whether the part is modelled (false for the "unknown" objects).
    pub known: bool,
    /// Colour.
    pub colour: Colour,
    /// Pose on the table.
    pub pose: TablePose,
    /// Height of the surface it lies on, mm.
    pub base_z_mm: f64,
    /// Height of its top face, mm.
    pub top_z_mm: f64,
    /// Homography pixel ← top-face model plane (x_mm, y_mm, 1), 3×3 row-major.
    pub image_from_model: [f64; 9],
    /// Projection of the model origin (the grasp point), px.
    pub centre_px: [f64; 2],
    /// Fraction of the top face's area that is inside the image and not
    /// covered by parts above it.
    pub visible_fraction: f64,
    /// Projected straight boundary segments.
    pub lines: Vec<LineTruth>,
    /// Projected circles (outer circles and holes).
    pub circles: Vec<CircleTruth>,
}

/// A projected line segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineTruth {
    /// Index in the part's `lines`.
    pub index: usize,
    /// Start point, px.
    pub p0_px: [f64; 2],
    /// End point, px.
    pub p1_px: [f64; 2],
    /// Length in the image, px.
    pub length_px: f64,
    /// Length of the part that is inside the image and not occluded, px.
    pub visible_length_px: f64,
}

/// A projected circle (an ellipse in the image).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CircleTruth {
    /// Index in the part's `circles`.
    pub index: usize,
    /// `true` for a hole, `false` for an outer circle.
    pub hole: bool,
    /// The circle in the model plane.
    pub model: Circle,
    /// The image conic C (xᵀ C x = 0 for pixels x = (u, v, 1)), 3×3 row-major,
    /// scaled to unit Frobenius norm with a positive trace of its 2×2 block.
    pub conic: [f64; 9],
    /// Centre of the projected ellipse, px (not the projection of the circle's centre).
    pub centre_px: [f64; 2],
    /// Semi-axes (major, minor), px.
    pub semi_axes_px: [f64; 2],
    /// Angle of the major axis from the image x axis towards the image y axis (down), degrees in (-90, 90].
    pub angle_deg: f64,
    /// How much of the circle's boundary is inside the image and not occluded, degrees (0..360).
    pub visible_arc_deg: f64,
}

impl GroundTruth {
    /// The instances with a given part name.
    pub fn of_part<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a InstanceTruth> + 'a {
        self.instances.iter().filter(move |i| i.part == name)
    }
}

fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let w = h * Vector3::new(p[0], p[1], 1.0);
    [w.x / w.z, w.y / w.z]
}

/// A circle's image conic and ellipse parameters.
pub(crate) struct ProjectedCircle {
    pub(crate) conic: [f64; 9],
    pub(crate) centre: [f64; 2],
    pub(crate) axes: [f64; 2],
    pub(crate) angle_deg: f64,
}

/// Image conic of a model-plane circle and its ellipse parameters.
pub(crate) fn project_circle(h: &Matrix3<f64>, c: &Circle) -> Option<ProjectedCircle> {
    let (cx, cy, r) = (c.centre_mm[0], c.centre_mm[1], c.radius_mm);
    let cm = Matrix3::new(
        1.0,
        0.0,
        -cx,
        0.0,
        1.0,
        -cy,
        -cx,
        -cy,
        cx * cx + cy * cy - r * r,
    );
    let hinv = h.try_inverse()?;
    let mut ci = hinv.transpose() * cm * hinv;
    ci = (ci + ci.transpose()) * 0.5;
    let n = ci.norm();
    if n <= 0.0 || !n.is_finite() {
        return None;
    }
    ci /= n;
    if ci[(0, 0)] + ci[(1, 1)] < 0.0 {
        ci = -ci;
    }
    let a = Matrix2::new(ci[(0, 0)], ci[(0, 1)], ci[(1, 0)], ci[(1, 1)]);
    let b = nalgebra::Vector2::new(ci[(0, 2)], ci[(1, 2)]);
    let x0 = -(a.try_inverse()? * b);
    let f = ci[(2, 2)] + b.dot(&x0);
    let eig = a.symmetric_eigen();
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    if l0 <= 0.0 || l1 <= 0.0 || f >= 0.0 {
        return None; // not a real ellipse
    }
    // major axis: smaller eigenvalue
    let (lmaj, lmin, vmaj) = if l0 <= l1 {
        (l0, l1, eig.eigenvectors.column(0).into_owned())
    } else {
        (l1, l0, eig.eigenvectors.column(1).into_owned())
    };
    let mut ang = vmaj.y.atan2(vmaj.x).to_degrees();
    if ang <= -90.0 {
        ang += 180.0;
    } else if ang > 90.0 {
        ang -= 180.0;
    }
    Some(ProjectedCircle {
        conic: to_rows(&ci),
        centre: [x0.x, x0.y],
        axes: [(-f / lmaj).sqrt(), (-f / lmin).sqrt()],
        angle_deg: ang,
    })
}

/// Whether pixel point `p` shows the layer at `pos` (painter order): inside
/// the image and not covered by any later (higher) layer.
pub(crate) fn point_visible(cam: &Camera, layers: &[Layer<'_>], pos: usize, p: [f64; 2]) -> bool {
    if !(p[0] >= -0.5
        && p[1] >= -0.5
        && p[0] <= cam.width as f64 - 0.5
        && p[1] <= cam.height as f64 - 0.5)
    {
        return false;
    }
    for l in &layers[pos + 1..] {
        let h = &l.model_from_image;
        let w = h[6] * p[0] + h[7] * p[1] + h[8];
        let m = [
            (h[0] * p[0] + h[1] * p[1] + h[2]) / w,
            (h[3] * p[0] + h[4] * p[1] + h[5]) / w,
        ];
        if l.shape.sdf(m) < 0.0 {
            return false;
        }
    }
    true
}

/// Computes the ground truth of a scene.
pub fn ground_truth(scene: &Scene) -> Result<GroundTruth> {
    scene.validate()?;
    let cam = &scene.camera;
    let layers = layers(scene, light_direction(scene.light))?;
    let mut instances: Vec<InstanceTruth> = Vec::with_capacity(layers.len());
    for (pos, l) in layers.iter().enumerate() {
        let inst = &scene.instances[l.index];
        let part = inst.part;
        let h = &l.image_from_model;
        // visible fraction on a model-plane grid
        let b = part.bbox_mm();
        let step = ((b[2] - b[0]).max(b[3] - b[1]) / 60.0).clamp(0.25, 1.0);
        let (mut total, mut seen) = (0usize, 0usize);
        let mut y = b[1] + step / 2.0;
        while y < b[3] {
            let mut x = b[0] + step / 2.0;
            while x < b[2] {
                if part.signed_distance_mm([x, y]) < 0.0 {
                    total += 1;
                    if point_visible(cam, &layers, pos, apply(h, [x, y])) {
                        seen += 1;
                    }
                }
                x += step;
            }
            y += step;
        }
        let lines = part
            .lines
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let p0 = apply(h, s.p0_mm);
                let p1 = apply(h, s.p1_mm);
                let len = ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2)).sqrt();
                let n = ((len / 0.5).ceil() as usize).max(8);
                let vis = (0..n)
                    .filter(|k| {
                        let t = (*k as f64 + 0.5) / n as f64;
                        let m = [
                            s.p0_mm[0] + t * (s.p1_mm[0] - s.p0_mm[0]),
                            s.p0_mm[1] + t * (s.p1_mm[1] - s.p0_mm[1]),
                        ];
                        point_visible(cam, &layers, pos, apply(h, m))
                    })
                    .count();
                LineTruth {
                    index: i,
                    p0_px: p0,
                    p1_px: p1,
                    length_px: len,
                    visible_length_px: len * vis as f64 / n as f64,
                }
            })
            .collect();
        let n_holes_start = part.circles.len() - part.holes.len();
        let circles = part
            .circles
            .iter()
            .enumerate()
            .filter_map(|(i, c)| {
                let pc = project_circle(h, c)?;
                let n = 720;
                let vis = (0..n)
                    .filter(|k| {
                        let a = (*k as f64 + 0.5) / n as f64 * std::f64::consts::TAU;
                        let m = [
                            c.centre_mm[0] + c.radius_mm * a.cos(),
                            c.centre_mm[1] + c.radius_mm * a.sin(),
                        ];
                        point_visible(cam, &layers, pos, apply(h, m))
                    })
                    .count();
                Some(CircleTruth {
                    index: i,
                    hole: i >= n_holes_start,
                    model: *c,
                    conic: pc.conic,
                    centre_px: pc.centre,
                    semi_axes_px: pc.axes,
                    angle_deg: pc.angle_deg,
                    visible_arc_deg: 360.0 * vis as f64 / n as f64,
                })
            })
            .collect();
        instances.push(InstanceTruth {
            index: l.index,
            part: part.name.to_string(),
            known: part.known,
            colour: inst.colour,
            pose: inst.pose,
            base_z_mm: inst.base_z_mm,
            top_z_mm: l.top_z,
            image_from_model: to_rows(h),
            centre_px: apply(h, [0.0, 0.0]),
            visible_fraction: if total == 0 {
                0.0
            } else {
                seen as f64 / total as f64
            },
            lines,
            circles,
        });
    }
    instances.sort_by_key(|i| i.index);
    Ok(GroundTruth {
        width: cam.width,
        height: cam.height,
        camera: *cam,
        k: cam.k(),
        image_from_table: cam.image_from_table(),
        light: scene.light,
        background: scene.background,
        instances,
    })
}
