//! The renderer: ray-cast, anti-aliased compositing of the parts' top faces
//! over the table, with soft shadows, light gradient, defocus blur and noise.
//!
//! Every pixel is computed independently (parallel over rows, deterministic
//! for a seed): the pixel's ray hits the table (background) and the top-face
//! planes of the parts; parts are composited lowest top face first, which is
//! exact for horizontal faces seen by a camera looking down. Edge coverage
//! comes from the shape's signed distance divided by its image-space gradient
//! (analytic anti-aliasing: a 1-px linear ramp across every boundary).

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::camera::{to_rows, Camera};
use crate::error::{Result, SimError};
use crate::pose::TablePose;
use crate::scene::{Light, Scene};
use crate::shape::Shape;
use crate::texture::{background_albedo, RowRng};
use crate::truth::{ground_truth, GroundTruth};

/// A rendered image and its exact ground truth.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// The RGB image.
    pub image: RgbImage,
    /// What is where in it.
    pub truth: GroundTruth,
}

/// One part prepared for rendering.
pub(crate) struct Layer<'a> {
    /// Index into `scene.instances`.
    pub(crate) index: usize,
    pub(crate) shape: &'a Shape,
    pub(crate) model_from_image: [f64; 9],
    pub(crate) image_from_model: Matrix3<f64>,
    /// Pixel bounding box (x0, y0, x1, y1), inclusive, clipped to the image.
    bbox: [i64; 4],
    shadow_bbox: [i64; 4],
    albedo: [f64; 3],
    pub(crate) top_z: f64,
    pose: TablePose,
}

/// Prepares the layers of a scene for its camera, in painter's order
/// (lowest top face first; ties keep the scene order).
pub(crate) fn layers<'a>(scene: &'a Scene, light_dir: Vector3<f64>) -> Result<Vec<Layer<'a>>> {
    let cam = &scene.camera;
    let mut order: Vec<usize> = (0..scene.instances.len()).collect();
    order.sort_by(|&a, &b| {
        scene.instances[a]
            .top_z_mm()
            .total_cmp(&scene.instances[b].top_z_mm())
            .then(a.cmp(&b))
    });
    let (w, h) = (cam.width as i64, cam.height as i64);
    let mut out = Vec::with_capacity(order.len());
    for idx in order {
        let inst = &scene.instances[idx];
        let top = inst.top_z_mm();
        let (s, c) = inst.pose.angle_deg.to_radians().sin_cos();
        let table_from_model =
            Matrix3::new(c, -s, inst.pose.x_mm, s, c, inst.pose.y_mm, 0.0, 0.0, 1.0);
        let image_from_model = cam.image_from_plane(top) * table_from_model;
        let model_from_image = image_from_model
            .try_inverse()
            .ok_or_else(|| SimError::Geometry(format!("the camera sees instance {idx} edge-on")))?;
        let b = inst.part.bbox_mm();
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]];
        let mut bb = [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY];
        let mut sb = bb;
        let mut visible_side = true;
        for m in corners {
            let t = inst.pose.apply(m);
            let grow = |bb: &mut [f64; 4], p: Option<[f64; 2]>, vis: &mut bool| match p {
                Some(p) => {
                    bb[0] = bb[0].min(p[0]);
                    bb[1] = bb[1].min(p[1]);
                    bb[2] = bb[2].max(p[0]);
                    bb[3] = bb[3].max(p[1]);
                }
                None => *vis = false,
            };
            grow(&mut bb, cam.project([t[0], t[1], top]), &mut visible_side);
            grow(&mut sb, cam.project([t[0], t[1], top]), &mut visible_side);
            let k = top / light_dir.z;
            grow(
                &mut sb,
                cam.project([t[0] - light_dir.x * k, t[1] - light_dir.y * k, 0.0]),
                &mut visible_side,
            );
        }
        if !visible_side {
            return Err(SimError::Geometry(format!(
                "instance {idx} ({}) is behind the camera",
                inst.part.name
            )));
        }
        let clip = |b: [f64; 4], pad: f64| -> [i64; 4] {
            [
                ((b[0] - pad).floor() as i64).max(0),
                ((b[1] - pad).floor() as i64).max(0),
                ((b[2] + pad).ceil() as i64).min(w - 1),
                ((b[3] + pad).ceil() as i64).min(h - 1),
            ]
        };
        let a = inst.colour.albedo();
        out.push(Layer {
            index: idx,
            shape: &inst.part.shape,
            model_from_image: to_rows(&model_from_image),
            image_from_model,
            bbox: clip(bb, 2.0),
            shadow_bbox: clip(sb, 6.0),
            albedo: a,
            top_z: top,
            pose: inst.pose,
        });
    }
    Ok(out)
}

/// Maps pixel `(u, v)` through the homography `h` (row-major) and returns the
/// point and the Jacobian columns d/du, d/dv.
#[inline]
pub(crate) fn map_with_jacobian(h: &[f64; 9], u: f64, v: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let w = h[6] * u + h[7] * v + h[8];
    let x = (h[0] * u + h[1] * v + h[2]) / w;
    let y = (h[3] * u + h[4] * v + h[5]) / w;
    let ju = [(h[0] - x * h[6]) / w, (h[3] - y * h[6]) / w];
    let jv = [(h[1] - x * h[7]) / w, (h[4] - y * h[7]) / w];
    ([x, y], ju, jv)
}

/// Anti-aliased coverage of `shape` at model point `m` with Jacobian columns `ju`, `jv`.
#[inline]
fn coverage(shape: &Shape, m: [f64; 2], ju: [f64; 2], jv: [f64; 2]) -> f64 {
    let fp = (ju[0] * ju[0] + ju[1] * ju[1])
        .max(jv[0] * jv[0] + jv[1] * jv[1])
        .sqrt();
    let reach = 1.5 * fp + 1e-9;
    if shape.bbox_distance(m) > reach {
        return 0.0;
    }
    let d = shape.sdf(m);
    if d > reach {
        return 0.0;
    }
    if d < -reach {
        return 1.0;
    }
    let at =
        |a: f64, b: f64| shape.sdf([m[0] + a * ju[0] + b * jv[0], m[1] + a * ju[1] + b * jv[1]]);
    let gu = at(0.5, 0.0) - at(-0.5, 0.0);
    let gv = at(0.0, 0.5) - at(0.0, -0.5);
    let g = (gu * gu + gv * gv).sqrt();
    if g < 1e-12 {
        return if d < 0.0 { 1.0 } else { 0.0 };
    }
    (0.5 - d / g).clamp(0.0, 1.0)
}

/// Unit vector towards the light.
pub(crate) fn light_direction(light: Light) -> Vector3<f64> {
    let p = light.params();
    let (sa, ca) = p.azimuth_deg.to_radians().sin_cos();
    let (se, ce) = p.elevation_deg.to_radians().sin_cos();
    Vector3::new(ce * ca, ce * sa, se)
}

/// Renders the linear (0..1) RGB radiance of every pixel, before blur and noise.
fn radiance(scene: &Scene, layers: &[Layer<'_>], light_dir: Vector3<f64>) -> Vec<f32> {
    let cam: &Camera = &scene.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let lp = scene.light.params();
    let tan_soft = lp.softness_deg.to_radians().tan();
    let direct = lp.direct * light_dir.z;
    let (gs, gc) = lp.gradient_azimuth_deg.to_radians().sin_cos();
    let ray = cam.table_ray_from_pixel();
    let c = cam.centre();
    let table_from_image = to_rows(
        &cam.image_from_plane(0.0)
            .try_inverse()
            .unwrap_or_else(Matrix3::identity),
    );
    let mut out = vec![0f32; w * h * 3];
    out.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        let v = y as f64;
        let yi = y as i64;
        let active: Vec<&Layer> = layers
            .iter()
            .filter(|l| {
                yi >= l.shadow_bbox[1].min(l.bbox[1]) && yi <= l.shadow_bbox[3].max(l.bbox[3])
            })
            .collect();
        for x in 0..w {
            let u = x as f64;
            let xi = x as i64;
            let d = cam.ray_dir(&ray, u, v);
            let px = &mut row[x * 3..x * 3 + 3];
            if d.z >= -1e-9 {
                px.copy_from_slice(&[0.02, 0.02, 0.03]);
                continue;
            }
            let (p0, ju, jv) = map_with_jacobian(&table_from_image, u, v);
            let fp0 = (ju[0] * ju[0] + ju[1] * ju[1])
                .max(jv[0] * jv[0] + jv[1] * jv[1])
                .sqrt();
            let mut albedo = background_albedo(scene.background, scene.texture_seed, p0, fp0);
            let mut lit = 1.0f64;
            let mut surf_z = 0.0f64;
            for l in &active {
                // shadow of this layer on what lies below it
                let dz = l.top_z - surf_z;
                if dz > 1e-6
                    && xi >= l.shadow_bbox[0]
                    && xi <= l.shadow_bbox[2]
                    && yi >= l.shadow_bbox[1]
                    && yi <= l.shadow_bbox[3]
                {
                    let t = (surf_z - c.z) / d.z;
                    let k = dz / light_dir.z;
                    let q = [
                        c.x + t * d.x + light_dir.x * k,
                        c.y + t * d.y + light_dir.y * k,
                    ];
                    let m = l.pose.apply_inverse(q);
                    let pen = 2.0 * dz * tan_soft + fp0;
                    if l.shape.bbox_distance(m) < pen {
                        let sd = l.shape.sdf(m);
                        let s = (0.5 - sd / pen).clamp(0.0, 1.0);
                        lit *= 1.0 - s;
                    }
                }
                if xi >= l.bbox[0] && xi <= l.bbox[2] && yi >= l.bbox[1] && yi <= l.bbox[3] {
                    let (m, ju, jv) = map_with_jacobian(&l.model_from_image, u, v);
                    let a = coverage(l.shape, m, ju, jv);
                    if a > 0.0 {
                        for (c, t) in albedo.iter_mut().zip(l.albedo) {
                            *c += (t - *c) * a;
                        }
                        lit += (1.0 - lit) * a;
                        if a >= 0.5 {
                            surf_z = l.top_z;
                        }
                    }
                }
            }
            let along = (p0[0] * gc + p0[1] * gs) / 100.0;
            let gain = (1.0 + lp.gradient_per_100mm * along).clamp(0.3, 1.6);
            let e = (lp.ambient + direct * lit) * gain;
            for i in 0..3 {
                px[i] = (albedo[i] * e) as f32;
            }
        }
    });
    out
}

/// Separable Gaussian blur of an interleaved RGB f32 buffer.
fn blur(buf: &mut [f32], w: usize, h: usize, sigma: f64) {
    if sigma < 0.05 {
        return;
    }
    let r = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let mut tmp = vec![0f32; buf.len()];
    tmp.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        let src = &buf[y * w * 3..(y + 1) * w * 3];
        for x in 0..w as i64 {
            let mut acc = [0f32; 3];
            for (j, kv) in k.iter().enumerate() {
                let xx = (x + j as i64 - r).clamp(0, w as i64 - 1) as usize;
                for c in 0..3 {
                    acc[c] += kv * src[xx * 3 + c];
                }
            }
            row[x as usize * 3..x as usize * 3 + 3].copy_from_slice(&acc);
        }
    });
    let tmp = &tmp;
    buf.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let mut acc = [0f32; 3];
            for (j, kv) in k.iter().enumerate() {
                let yy = (y as i64 + j as i64 - r).clamp(0, h as i64 - 1) as usize;
                for c in 0..3 {
                    acc[c] += kv * tmp[(yy * w + x) * 3 + c];
                }
            }
            row[x * 3..x * 3 + 3].copy_from_slice(&acc);
        }
    });
}

/// Adds sensor noise and quantises to 8 bits.
fn quantise(buf: &[f32], w: usize, h: usize, noise_std: f64, seed: u64) -> RgbImage {
    let mut data = vec![0u8; w * h * 3];
    data.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        let mut rng = RowRng::new(seed, y as u64);
        let src = &buf[y * w * 3..(y + 1) * w * 3];
        for (o, v) in row.iter_mut().zip(src) {
            let n = if noise_std > 0.0 {
                noise_std * rng.normal()
            } else {
                0.0
            };
            *o = (*v as f64 * 255.0 + n).round().clamp(0.0, 255.0) as u8;
        }
    });
    RgbImage::from_raw(w as u32, h as u32, data).expect("buffer has the image's size")
}

/// Renders the scene's image only (no ground truth).
pub fn render_image(scene: &Scene) -> Result<RgbImage> {
    scene.validate()?;
    let light_dir = light_direction(scene.light);
    let layers = layers(scene, light_dir)?;
    let (w, h) = (scene.camera.width as usize, scene.camera.height as usize);
    let mut buf = radiance(scene, &layers, light_dir);
    blur(&mut buf, w, h, scene.blur_px);
    Ok(quantise(
        &buf,
        w,
        h,
        scene.light.params().noise_std * scene.noise_scale,
        scene.noise_seed,
    ))
}

/// Renders the scene's image and computes its ground truth.
pub fn render_scene(scene: &Scene) -> Result<Rendered> {
    let image = render_image(scene)?;
    let truth = ground_truth(scene)?;
    Ok(Rendered { image, truth })
}

/// Defocus blur of the hand camera, px.
pub const HAND_BLUR_PX: f64 = 0.5;

/// Renders the eye-in-hand camera's image for a gripper at `gripper` over
/// `scene` (the scene's own camera is ignored; its parts and background are
/// used), under `light`, with sensor noise from `seed`.
pub fn render_hand_view(
    scene: &Scene,
    gripper: TablePose,
    light: Light,
    seed: u64,
) -> Result<RgbImage> {
    render_image(&hand_scene(scene, gripper, light, seed)?)
}

/// [`render_hand_view`] plus the ground truth of the hand image.
pub fn render_hand_view_with_truth(
    scene: &Scene,
    gripper: TablePose,
    light: Light,
    seed: u64,
) -> Result<Rendered> {
    render_scene(&hand_scene(scene, gripper, light, seed)?)
}

fn hand_scene(scene: &Scene, gripper: TablePose, light: Light, seed: u64) -> Result<Scene> {
    let mut s = scene.clone();
    s.camera = Camera::hand_sized(
        gripper,
        crate::camera::HAND_WIDTH,
        crate::camera::HAND_HEIGHT,
    )?;
    s.light = light;
    s.noise_seed = seed;
    s.blur_px = HAND_BLUR_PX;
    Ok(s)
}
