//! Ground truth of a rendered image: camera, table homography and, per part
//! instance, its pose, top-face homography, visible fraction and projected
//! primitives with their un-occluded extent.

use nalgebra::{Matrix2, Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{to_rows, Camera};
use crate::catalogue::{Circle, Colour};
use crate::error::Result;
use crate::pose::TablePose;
use crate::render::{layers, light_direction, min_sdf_on_segment, Layer};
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
/// the image and not covered by any later (higher) layer's top face or, if
/// `sides`, its side walls.
#[cfg(test)]
pub(crate) fn point_visible(
    cam: &Camera,
    layers: &[Layer<'_>],
    pos: usize,
    p: [f64; 2],
    sides: bool,
) -> bool {
    point_visible_with(cam, &cam.table_ray_from_pixel(), layers, pos, p, sides)
}

/// [`point_visible`] with the camera's pixel → ray matrix precomputed.
fn point_visible_with(
    cam: &Camera,
    ray: &Matrix3<f64>,
    layers: &[Layer<'_>],
    pos: usize,
    p: [f64; 2],
    sides: bool,
) -> bool {
    if !(p[0] >= -0.5
        && p[1] >= -0.5
        && p[0] <= cam.width as f64 - 0.5
        && p[1] <= cam.height as f64 - 0.5)
    {
        return false;
    }
    let z = layers[pos].top_z;
    let c = cam.centre();
    let d = ray * Vector3::new(p[0], p[1], 1.0);
    for l in &layers[pos + 1..] {
        let h = &l.model_from_image;
        let w = h[6] * p[0] + h[7] * p[1] + h[8];
        let m = [
            (h[0] * p[0] + h[1] * p[1] + h[2]) / w,
            (h[3] * p[0] + h[4] * p[1] + h[5]) / w,
        ];
        let zlo = l.base_z.max(z);
        let dist = if sides && l.top_z - zlo > 1e-9 && d.z < 0.0 {
            let t = (zlo - c.z) / d.z;
            let m_lo = l.to_model([c.x + t * d.x, c.y + t * d.y]);
            min_sdf_on_segment(l.shape, m, m_lo, 0.0, 0.0).0
        } else {
            l.shape.sdf(m)
        };
        if dist < 0.0 {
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
    let ray = cam.table_ray_from_pixel();
    let mut instances: Vec<InstanceTruth> = layers
        .par_iter()
        .enumerate()
        .map(|(pos, l)| {
            let inst = &scene.instances[l.index];
            let part = inst.part;
            let h = &l.image_from_model;
            // visible fraction on a model-plane grid
            let b = part.bbox_mm();
            // a fine grid, offset by an irrational fraction so it never lines up with edges
            let step = ((b[2] - b[0]).max(b[3] - b[1]) / 150.0).clamp(0.25, 0.5);
            let (mut total, mut seen) = (0usize, 0usize);
            let mut y = b[1] + step * 0.381_966;
            while y < b[3] {
                let mut x = b[0] + step * 0.618_034;
                while x < b[2] {
                    if part.signed_distance_mm([x, y]) < 0.0 {
                        total += 1;
                        if point_visible_with(
                            cam,
                            &ray,
                            &layers,
                            pos,
                            apply(h, [x, y]),
                            scene.sides,
                        ) {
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
                            point_visible_with(cam, &ray, &layers, pos, apply(h, m), scene.sides)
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
                            point_visible_with(cam, &ray, &layers, pos, apply(h, m), scene.sides)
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
            InstanceTruth {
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
            }
        })
        .collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render_scene;
    use crate::scene::Instance;
    use image::RgbImage;

    /// Grey-level gradient magnitude (Sobel / 8, grey levels per px), the
    /// largest within a 3×3 neighbourhood of the pixel nearest to `p`.
    fn gradient_near(img: &RgbImage, p: [f64; 2]) -> f64 {
        let (w, h) = (img.width() as i64, img.height() as i64);
        let grey = |x: i64, y: i64| {
            let q = img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32);
            0.299 * q[0] as f64 + 0.587 * q[1] as f64 + 0.114 * q[2] as f64
        };
        let (cx, cy) = (p[0].round() as i64, p[1].round() as i64);
        let mut best: f64 = 0.0;
        for y in cy - 1..=cy + 1 {
            for x in cx - 1..=cx + 1 {
                let gx = (grey(x + 1, y - 1) + 2.0 * grey(x + 1, y) + grey(x + 1, y + 1)
                    - grey(x - 1, y - 1)
                    - 2.0 * grey(x - 1, y)
                    - grey(x - 1, y + 1))
                    / 8.0;
                let gy = (grey(x - 1, y + 1) + 2.0 * grey(x, y + 1) + grey(x + 1, y + 1)
                    - grey(x - 1, y - 1)
                    - 2.0 * grey(x, y - 1)
                    - grey(x + 1, y - 1))
                    / 8.0;
                best = best.max(gx.hypot(gy));
            }
        }
        best
    }

    /// Visible outline points (px) of every line (≥ 15 px visible) and circle
    /// (≥ 120° visible) of the scene's instances, from the ground truth and
    /// the occlusion test.
    fn visible_outline_points(scene: &Scene, truth: &GroundTruth, shift_px: f64) -> Vec<[f64; 2]> {
        let lay = layers(scene, light_direction(scene.light)).unwrap();
        let mut pts = Vec::new();
        for (pos, l) in lay.iter().enumerate() {
            let it = &truth.instances[l.index];
            let part = scene.instances[l.index].part;
            let h = &l.image_from_model;
            for lt in it.lines.iter().filter(|l| l.visible_length_px >= 15.0) {
                let s = part.lines[lt.index];
                let (dx, dy) = (lt.p1_px[0] - lt.p0_px[0], lt.p1_px[1] - lt.p0_px[1]);
                let n = [-dy / lt.length_px, dx / lt.length_px];
                for k in 0..40 {
                    let t = (k as f64 + 0.5) / 40.0;
                    let m = [
                        s.p0_mm[0] + t * (s.p1_mm[0] - s.p0_mm[0]),
                        s.p0_mm[1] + t * (s.p1_mm[1] - s.p0_mm[1]),
                    ];
                    let p = apply(h, m);
                    if point_visible(&scene.camera, &lay, pos, p, scene.sides) {
                        pts.push([p[0] + shift_px * n[0], p[1] + shift_px * n[1]]);
                    }
                }
            }
            for ct in it.circles.iter().filter(|c| c.visible_arc_deg >= 120.0) {
                let c = ct.model;
                for k in 0..60 {
                    let a = k as f64 / 60.0 * std::f64::consts::TAU;
                    let m = [
                        c.centre_mm[0] + c.radius_mm * a.cos(),
                        c.centre_mm[1] + c.radius_mm * a.sin(),
                    ];
                    let p = apply(h, m);
                    if point_visible(&scene.camera, &lay, pos, p, scene.sides) {
                        let e = [p[0] - ct.centre_px[0], p[1] - ct.centre_px[1]];
                        let en = e[0].hypot(e[1]).max(1e-9);
                        pts.push([p[0] + shift_px * e[0] / en, p[1] + shift_px * e[1] / en]);
                    }
                }
            }
        }
        pts
    }

    fn strong_fraction(img: &RgbImage, pts: &[[f64; 2]], threshold: f64) -> f64 {
        let inside: Vec<_> = pts
            .iter()
            .filter(|p| {
                p[0] >= 2.0
                    && p[1] >= 2.0
                    && p[0] <= img.width() as f64 - 3.0
                    && p[1] <= img.height() as f64 - 3.0
            })
            .collect();
        inside
            .iter()
            .filter(|p| gradient_near(img, ***p) > threshold)
            .count() as f64
            / inside.len() as f64
    }

    #[test]
    fn projected_primitives_lie_on_strong_gradients() {
        // On the plain table every kit colour differs in brightness from the
        // table, so nearly all visible outline points lie on a strong edge. On
        // scene2's printed clutter some outline stretches meet background
        // print of the same brightness, so less is demanded there.
        for (name, need) in [("scene1", 0.9), ("scene2", 0.75), ("scene3", 0.9)] {
            let mut scene = Scene::preset(name, 3).unwrap();
            scene.noise_scale = 0.0;
            let out = render_scene(&scene).unwrap();
            let on = visible_outline_points(&scene, &out.truth, 0.0);
            assert!(on.len() > 1000, "{name}: {} points", on.len());
            // the same outlines moved 4 px off the boundary must be much weaker
            let off = visible_outline_points(&scene, &out.truth, 4.0);
            let f_on = strong_fraction(&out.image, &on, 12.0);
            let f_off = strong_fraction(&out.image, &off, 12.0);
            assert!(
                f_on > need,
                "{name}: only {f_on:.3} of outline points on strong gradients"
            );
            assert!(
                f_off < f_on - 0.25,
                "{name}: off-outline {f_off:.3} vs on {f_on:.3}"
            );
        }
    }

    #[test]
    fn visible_fraction_of_a_constructed_overlap() {
        let mut scene = Scene::empty(1);
        scene
            .instances
            .push(Instance::new("slat7", TablePose::new(0.0, 0.0, 0.0)).unwrap());
        scene
            .instances
            .push(Instance::new("slat3", TablePose::new(0.0, 0.0, 90.0)).unwrap());
        // a cube centred on the image's left border: half of it is outside
        let cam = scene.camera;
        let x_edge = (-0.5 - cam.cx_px) / cam.fx_px * (cam.centre_mm[2] - 30.0);
        scene
            .instances
            .push(Instance::new("cube", TablePose::new(x_edge, 60.0, 0.0)).unwrap());
        scene.stack();
        scene.sides = false;
        let t = ground_truth(&scene).unwrap();
        // slat3 (width 20) crosses slat7 at their common centre hole:
        // covered = 20×20 square minus the shared hole.
        let hole = std::f64::consts::PI * 3.75 * 3.75;
        let slat7_area = 175.0 * 20.0 - (4.0 - std::f64::consts::PI) * 25.0 - 7.0 * hole;
        let expect = 1.0 - (400.0 - hole) / slat7_area;
        let got = t.instances[0].visible_fraction;
        assert!(
            (got - expect).abs() < 0.006,
            "slat7 visible {got:.4}, expected {expect:.4}"
        );
        assert!((t.instances[1].visible_fraction - 1.0).abs() < 1e-12);
        let cube = t.instances[2].visible_fraction;
        assert!((cube - 0.5).abs() < 0.01, "cube half outside: {cube:.4}");
        // the slat7's long sides are cut by the 20 mm crossing: 65 mm straight − 20 mm hidden
        let px_per_mm = cam.fx_px / (cam.centre_mm[2] - 6.0);
        for l in t.instances[0].lines.iter().filter(|l| l.length_px > 50.0) {
            let hidden = l.length_px - l.visible_length_px;
            let expect_hidden = 20.0 * px_per_mm;
            assert!(
                (hidden - expect_hidden).abs() < 1.5,
                "{hidden} vs {expect_hidden}"
            );
        }
        // a rim lying on the slat7 at x = -65 mm covers its first two holes
        // (x = -75 and -50 mm) completely and leaves the other five free
        let mut scene = Scene::empty(1);
        scene
            .instances
            .push(Instance::new("slat7", TablePose::new(0.0, 0.0, 0.0)).unwrap());
        scene
            .instances
            .push(Instance::new("rim", TablePose::new(-65.0, 0.0, 0.0)).unwrap());
        scene.stack();
        let t = ground_truth(&scene).unwrap();
        let arcs: Vec<f64> = t.instances[0]
            .circles
            .iter()
            .map(|c| c.visible_arc_deg)
            .collect();
        assert_eq!(&arcs[..2], &[0.0, 0.0], "{arcs:?}");
        assert!(arcs[2..].iter().all(|a| *a == 360.0), "{arcs:?}");
        assert!(t.instances[1]
            .circles
            .iter()
            .all(|c| c.visible_arc_deg == 360.0));
    }

    #[test]
    fn projected_circle_centre_and_axes() {
        // top view: a circle stays a circle of radius r·f/depth, centred at its projection
        let scene = Scene::empty(1);
        let h = scene.camera.image_from_plane(0.0);
        let pc = project_circle(
            &h,
            &Circle {
                centre_mm: [10.0, 20.0],
                radius_mm: 5.0,
            },
        )
        .unwrap();
        let c = scene.camera.project([10.0, 20.0, 0.0]).unwrap();
        assert!((pc.centre[0] - c[0]).abs() < 1e-9 && (pc.centre[1] - c[1]).abs() < 1e-9);
        assert!((pc.axes[0] - 9.0).abs() < 1e-9 && (pc.axes[1] - 9.0).abs() < 1e-9);
        // every sampled circle point satisfies the conic
        let cam = Camera::scene(768, 576, 50.0, 30.0, [0.0, 0.0]).unwrap();
        let h = cam.image_from_plane(12.0);
        let circle = Circle {
            centre_mm: [-30.0, 15.0],
            radius_mm: 7.0,
        };
        let pc = project_circle(&h, &circle).unwrap();
        let cm = crate::camera::from_rows(&pc.conic);
        for k in 0..12 {
            let a = k as f64 * 0.5;
            let p = apply(&h, [-30.0 + 7.0 * a.cos(), 15.0 + 7.0 * a.sin()]);
            let v = Vector3::new(p[0], p[1], 1.0);
            assert!((v.transpose() * cm * v)[0].abs() < 1e-9);
        }
        assert!(
            pc.axes[0] > pc.axes[1] * 1.3,
            "tilted view squeezes the circle"
        );
    }
}
