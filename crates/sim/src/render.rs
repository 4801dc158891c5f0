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
use crate::texture::{background_albedo, Background, RowRng};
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
    pub(crate) base_z: f64,
    pub(crate) pose: TablePose,
    /// cos and sin of the pose angle.
    cs: [f64; 2],
}

impl Layer<'_> {
    /// Table point (mm) → model frame.
    #[inline]
    pub(crate) fn to_model(&self, q: [f64; 2]) -> [f64; 2] {
        let [c, s] = self.cs;
        let dx = q[0] - self.pose.x_mm;
        let dy = q[1] - self.pose.y_mm;
        [c * dx + s * dy, -s * dx + c * dy]
    }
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
            let base = inst.base_z_mm;
            grow(&mut bb, cam.project([t[0], t[1], base]), &mut visible_side);
            grow(&mut sb, cam.project([t[0], t[1], base]), &mut visible_side);
            for z in [top, base] {
                let k = z / light_dir.z;
                grow(
                    &mut sb,
                    cam.project([t[0] - light_dir.x * k, t[1] - light_dir.y * k, 0.0]),
                    &mut visible_side,
                );
            }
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
            base_z: inst.base_z_mm,
            pose: inst.pose,
            cs: [c, s],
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

/// Anti-aliased coverage of `shape` at model point `m` with Jacobian columns
/// `ju`, `jv`; also the shape's distance gradient there (mm per px) and the
/// signed distance at `m` (or a lower bound of it when far outside).
#[inline]
fn coverage(shape: &Shape, m: [f64; 2], ju: [f64; 2], jv: [f64; 2]) -> (f64, f64, f64) {
    let fp = (ju[0] * ju[0] + ju[1] * ju[1])
        .max(jv[0] * jv[0] + jv[1] * jv[1])
        .sqrt();
    let reach = 1.5 * fp + 1e-9;
    let bd = shape.bbox_distance(m);
    if bd > reach {
        return (0.0, fp, bd);
    }
    let d = shape.sdf(m);
    if d > reach {
        return (0.0, fp, d);
    }
    if d < -reach {
        return (1.0, fp, d);
    }
    let at =
        |a: f64, b: f64| shape.sdf([m[0] + a * ju[0] + b * jv[0], m[1] + a * ju[1] + b * jv[1]]);
    let gu = at(0.5, 0.0) - at(-0.5, 0.0);
    let gv = at(0.0, 0.5) - at(0.0, -0.5);
    let g = (gu * gu + gv * gv).sqrt();
    if g < 1e-12 {
        return (if d < 0.0 { 1.0 } else { 0.0 }, fp, d);
    }
    ((0.5 - d / g).clamp(0.0, 1.0), g, d)
}

/// Smallest signed distance of `shape` over the model-plane segment `a`→`b`
/// and where it is reached. Marches with the distance bound; stops early
/// once the distance drops below `stop_below`. When the whole segment is
/// provably farther than `ignore_above`, returns a lower bound above it.
#[inline]
pub(crate) fn min_sdf_on_segment(
    shape: &Shape,
    a: [f64; 2],
    b: [f64; 2],
    stop_below: f64,
    ignore_above: f64,
) -> (f64, [f64; 2]) {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len = (ex * ex + ey * ey).sqrt();
    let bd = shape.bbox_distance(a);
    if bd - len > ignore_above {
        return (bd - len, a);
    }
    let mut best = (shape.sdf(a), a);
    if len < 1e-9 || best.0 < stop_below {
        return best;
    }
    if best.0 - len > ignore_above {
        return (best.0 - len, a);
    }
    // quick reject: the whole segment is farther from the bbox than it is long
    if shape.bbox_distance(a) > len + 1.0 && shape.bbox_distance(b) > len + 1.0 {
        let db = shape.sdf(b);
        return if db < best.0 { (db, b) } else { best };
    }
    let mut t = 0.0;
    let mut d = best.0;
    loop {
        t += d.abs().max(0.15);
        if t >= len {
            let db = shape.sdf(b);
            if db < best.0 {
                best = (db, b);
            }
            return best;
        }
        let p = [a[0] + ex * t / len, a[1] + ey * t / len];
        d = shape.sdf(p);
        if d < best.0 {
            best = (d, p);
            if d < stop_below {
                return best;
            }
        }
    }
}

/// The first boundary crossing on the segment `a`→`b` when `a` is outside
/// and `b` inside (bisection); else `b`. This is where a ray meets a wall.
#[inline]
fn wall_point(shape: &Shape, a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    if shape.sdf(a) <= 0.0 || shape.sdf(b) > 0.0 {
        return b;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        let p = [a[0] + (b[0] - a[0]) * mid, a[1] + (b[1] - a[1]) * mid];
        if shape.sdf(p) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    [a[0] + (b[0] - a[0]) * hi, a[1] + (b[1] - a[1]) * hi]
}

/// Outward normal (model frame) of the shape at `p`, from the distance gradient.
#[inline]
fn normal_at(shape: &Shape, p: [f64; 2]) -> [f64; 2] {
    let e = 0.05;
    let gx = shape.sdf([p[0] + e, p[1]]) - shape.sdf([p[0] - e, p[1]]);
    let gy = shape.sdf([p[0], p[1] + e]) - shape.sdf([p[0], p[1] - e]);
    let n = (gx * gx + gy * gy).sqrt();
    if n < 1e-12 {
        [0.0, 0.0]
    } else {
        [gx / n, gy / n]
    }
}

/// Shading factor of the side walls relative to the top face.
const SIDE_ALBEDO: f64 = 0.8;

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
    const TILE: usize = 8;
    let plain = scene.background == Background::Plain;
    let tile_r_px = TILE as f64 * std::f64::consts::FRAC_1_SQRT_2 * 1.25;
    let fp_at = |ju: [f64; 2], jv: [f64; 2]| {
        (ju[0] * ju[0] + ju[1] * ju[1])
            .max(jv[0] * jv[0] + jv[1] * jv[1])
            .sqrt()
    };
    out.par_chunks_mut(w * 3 * TILE)
        .enumerate()
        .for_each(|(band, chunk)| {
            let y0 = band * TILE;
            let rows = chunk.len() / (w * 3);
            let (by0, by1) = (y0 as i64, (y0 + rows) as i64 - 1);
            let band_layers: Vec<&Layer> = layers
                .iter()
                .filter(|l| {
                    by1 >= l.shadow_bbox[1].min(l.bbox[1]) && by0 <= l.shadow_bbox[3].max(l.bbox[3])
                })
                .collect();
            let mut tops: Vec<bool> = vec![false; band_layers.len()];
            let mut shadows: Vec<bool> = vec![false; band_layers.len()];
            for tx0 in (0..w).step_by(TILE) {
                let tx1 = (tx0 + TILE).min(w);
                // which layers can touch this tile (conservative, 1-Lipschitz distance)
                let uc = (tx0 + tx1 - 1) as f64 / 2.0;
                let vc = (y0 + y0 + rows - 1) as f64 / 2.0;
                let dc = cam.ray_dir(&ray, uc, vc);
                let (_, ju0, jv0) = map_with_jacobian(&table_from_image, uc, vc);
                let fpc0 = fp_at(ju0, jv0);
                // the plain table varies slowly: interpolate it over the tile
                let corners = if plain {
                    let mut cs = [[0.0; 3]; 4];
                    for (i, (cu, cv)) in [
                        (tx0, y0),
                        (tx0 + TILE, y0),
                        (tx0, y0 + TILE),
                        (tx0 + TILE, y0 + TILE),
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        let (p, _, _) = map_with_jacobian(&table_from_image, cu as f64, cv as f64);
                        cs[i] = background_albedo(Background::Plain, scene.texture_seed, p, fpc0);
                    }
                    cs
                } else {
                    [[0.0; 3]; 4]
                };
                for (k, l) in band_layers.iter().enumerate() {
                    let (bx0, bx1) = (tx0 as i64, tx1 as i64 - 1);
                    let in_top =
                        !(bx1 < l.bbox[0] || bx0 > l.bbox[2] || by1 < l.bbox[1] || by0 > l.bbox[3]);
                    let in_sh = !(bx1 < l.shadow_bbox[0]
                        || bx0 > l.shadow_bbox[2]
                        || by1 < l.shadow_bbox[1]
                        || by0 > l.shadow_bbox[3]);
                    tops[k] = false;
                    shadows[k] = false;
                    if dc.z >= -1e-9 {
                        tops[k] = in_top;
                        shadows[k] = in_sh;
                        continue;
                    }
                    let at = |z: f64| {
                        let t = (z - c.z) / dc.z;
                        [c.x + t * dc.x, c.y + t * dc.y]
                    };
                    if in_top {
                        let (m, ju, jv) = map_with_jacobian(&l.model_from_image, uc, vc);
                        let r_mm = (tile_r_px + 2.0) * fp_at(ju, jv);
                        let lo = l.to_model(at(l.base_z));
                        let g = [(m[0] + lo[0]) / 2.0, (m[1] + lo[1]) / 2.0];
                        let half = 0.5 * ((m[0] - lo[0]).hypot(m[1] - lo[1])) * 1.25 + 0.5;
                        tops[k] = l.shape.sdf(g) <= half + r_mm;
                    }
                    if in_sh {
                        let corner = |zs: f64, z: f64| {
                            let x = at(zs);
                            let kk = (z - zs) / light_dir.z;
                            l.to_model([x[0] + light_dir.x * kk, x[1] + light_dir.y * kk])
                        };
                        let pts = [
                            corner(0.0, l.base_z),
                            corner(0.0, l.top_z),
                            corner(l.top_z, l.top_z),
                            corner(l.base_z, l.base_z),
                        ];
                        let g = [
                            pts.iter().map(|p| p[0]).sum::<f64>() / 4.0,
                            pts.iter().map(|p| p[1]).sum::<f64>() / 4.0,
                        ];
                        let rad = pts
                            .iter()
                            .map(|p| (p[0] - g[0]).hypot(p[1] - g[1]))
                            .fold(0.0, f64::max);
                        let reach = rad + (tile_r_px + 2.0) * fpc0 + 2.0 * l.top_z * tan_soft + 1.0;
                        shadows[k] = l.shape.sdf(g) <= reach;
                    }
                }
                for (ry, row) in chunk.chunks_mut(w * 3).enumerate() {
                    let y = y0 + ry;
                    let v = y as f64;
                    let yi = y as i64;
                    for x in tx0..tx1 {
                        let u = x as f64;
                        let xi = x as i64;
                        let d = cam.ray_dir(&ray, u, v);
                        let px = &mut row[x * 3..x * 3 + 3];
                        if d.z >= -1e-9 {
                            px.copy_from_slice(&[0.02, 0.02, 0.03]);
                            continue;
                        }
                        let (p0, ju, jv) = map_with_jacobian(&table_from_image, u, v);
                        let fp0 = fp_at(ju, jv);
                        let mut albedo = if plain {
                            let fx = (x - tx0) as f64 / TILE as f64;
                            let fy = ry as f64 / TILE as f64;
                            let mut a = [0.0; 3];
                            for (i, v) in a.iter_mut().enumerate() {
                                let top = corners[0][i] + (corners[1][i] - corners[0][i]) * fx;
                                let bot = corners[2][i] + (corners[3][i] - corners[2][i]) * fx;
                                *v = top + (bot - top) * fy;
                            }
                            a
                        } else {
                            background_albedo(scene.background, scene.texture_seed, p0, fp0)
                        };
                        let mut lit = 1.0f64;
                        let mut surf_z = 0.0f64;
                        for (k, l) in band_layers.iter().enumerate() {
                            if !(tops[k] || shadows[k]) {
                                continue;
                            }
                            // shadow of this prism on what lies below it
                            let dz = l.top_z - surf_z;
                            if shadows[k]
                                && dz > 1e-6
                                && xi >= l.shadow_bbox[0]
                                && xi <= l.shadow_bbox[2]
                                && yi >= l.shadow_bbox[1]
                                && yi <= l.shadow_bbox[3]
                            {
                                let t = (surf_z - c.z) / d.z;
                                let xs = [c.x + t * d.x, c.y + t * d.y];
                                let at_z = |z: f64| {
                                    let k = (z - surf_z) / light_dir.z;
                                    l.to_model([xs[0] + light_dir.x * k, xs[1] + light_dir.y * k])
                                };
                                let pen = 2.0 * dz * tan_soft + fp0;
                                let lo = if scene.sides {
                                    l.base_z.max(surf_z)
                                } else {
                                    l.top_z
                                };
                                let (sd, _) =
                                    min_sdf_on_segment(l.shape, at_z(lo), at_z(l.top_z), -pen, pen);
                                let s = (0.5 - sd / pen).clamp(0.0, 1.0);
                                lit *= 1.0 - s;
                            }
                            if tops[k]
                                && xi >= l.bbox[0]
                                && xi <= l.bbox[2]
                                && yi >= l.bbox[1]
                                && yi <= l.bbox[3]
                            {
                                let (m, ju, jv) = map_with_jacobian(&l.model_from_image, u, v);
                                let (a_top, g, d_top) = coverage(l.shape, m, ju, jv);
                                let mut a_side = 0.0;
                                let mut side_lit = 0.0;
                                let zlo = l.base_z.max(surf_z);
                                if scene.sides && a_top < 1.0 && l.top_z - zlo > 0.05 {
                                    let t = (zlo - c.z) / d.z;
                                    let m_lo = l.to_model([c.x + t * d.x, c.y + t * d.y]);
                                    let len = (m_lo[0] - m[0]).hypot(m_lo[1] - m[1]);
                                    let (dmin, at) = if d_top - len > g {
                                        (d_top - len, m)
                                    } else {
                                        min_sdf_on_segment(l.shape, m, m_lo, -2.0 * g, g)
                                    };
                                    let a_union = (0.5 - dmin / g).clamp(0.0, 1.0).max(a_top);
                                    a_side = a_union - a_top;
                                    if a_side > 0.0 {
                                        let n = normal_at(l.shape, wall_point(l.shape, m, at));
                                        let [c, s] = l.cs;
                                        let nt = [c * n[0] - s * n[1], s * n[0] + c * n[1]];
                                        let ndotl =
                                            (nt[0] * light_dir.x + nt[1] * light_dir.y).max(0.0);
                                        side_lit = (ndotl / light_dir.z).min(3.0);
                                    }
                                }
                                let a = a_top + a_side;
                                if a > 0.0 {
                                    for (cc, t) in albedo.iter_mut().zip(l.albedo) {
                                        *cc =
                                            *cc * (1.0 - a) + t * a_top + t * SIDE_ALBEDO * a_side;
                                    }
                                    lit = lit * (1.0 - a) + a_top + side_lit * a_side;
                                    if a_top >= 0.5 {
                                        surf_z = l.top_z;
                                    } else if a >= 0.5 {
                                        surf_z = 0.5 * (zlo + l.top_z);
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
                }
            }
        });
    out
}

/// Separable Gaussian blur of an interleaved RGB f32 buffer (edges clamped).
fn blur(buf: &mut [f32], w: usize, h: usize, sigma: f64) {
    if sigma < 0.05 {
        return;
    }
    let r = (3.0 * sigma).ceil() as usize;
    let mut k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            (-(d * d) / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let k = &k;
    // horizontal: pad each row, then a straight convolution
    let mut tmp = vec![0f32; buf.len()];
    tmp.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        let src = &buf[y * w * 3..(y + 1) * w * 3];
        let mut padded = Vec::with_capacity((w + 2 * r) * 3);
        for _ in 0..r {
            padded.extend_from_slice(&src[..3]);
        }
        padded.extend_from_slice(src);
        for _ in 0..r {
            padded.extend_from_slice(&src[(w - 1) * 3..]);
        }
        for x in 0..w {
            let mut acc = [0f32; 3];
            for (j, kv) in k.iter().enumerate() {
                let o = (x + j) * 3;
                acc[0] += kv * padded[o];
                acc[1] += kv * padded[o + 1];
                acc[2] += kv * padded[o + 2];
            }
            row[x * 3..x * 3 + 3].copy_from_slice(&acc);
        }
    });
    // vertical: weighted sum of whole rows
    let tmp = &tmp;
    buf.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        row.iter_mut().for_each(|v| *v = 0.0);
        for (j, kv) in k.iter().enumerate() {
            let yy = (y as i64 + j as i64 - r as i64).clamp(0, h as i64 - 1) as usize;
            let src = &tmp[yy * w * 3..(yy + 1) * w * 3];
            for (o, v) in row.iter_mut().zip(src) {
                *o += kv * v;
            }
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
            *o = (*v as f64 * 255.0 + n + 0.5).clamp(0.0, 255.0) as u8;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalogue::Circle;
    use crate::scene::Instance;
    use crate::shape::Prim;
    use crate::truth::project_circle;

    /// The coverage-weighted centroid of an anti-aliased disc must be the
    /// centre of the projected ellipse, to a small fraction of a pixel.
    #[test]
    fn anti_aliased_disc_centroid_is_the_ellipse_centre() {
        let disc = Shape::new(
            vec![Prim::Circle {
                c: [0.0, 0.0],
                r: 4.0,
            }],
            vec![],
        );
        for (tilt, x, y, ang) in [
            (0.0, 0.13, -0.37, 0.0),
            (45.0, 31.7, 12.2, 20.0),
            (60.0, -20.3, 5.9, 0.0),
        ] {
            let cam = Camera::scene(768, 576, tilt, 10.0, [0.0, 0.0]).unwrap();
            let pose = TablePose::new(x, y, ang);
            let (s, c) = pose.angle_deg.to_radians().sin_cos();
            let t = Matrix3::new(c, -s, x, s, c, y, 0.0, 0.0, 1.0);
            let h = cam.image_from_plane(6.0) * t;
            let hinv = to_rows(&h.try_inverse().unwrap());
            let pc = project_circle(
                &h,
                &Circle {
                    centre_mm: [0.0, 0.0],
                    radius_mm: 4.0,
                },
            )
            .unwrap();
            let (cx, cy) = (pc.centre[0].round() as i64, pc.centre[1].round() as i64);
            let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for v in cy - 20..=cy + 20 {
                for u in cx - 20..=cx + 20 {
                    let (m, ju, jv) = map_with_jacobian(&hinv, u as f64, v as f64);
                    let (a, _, _) = coverage(&disc, m, ju, jv);
                    sw += a;
                    sx += a * u as f64;
                    sy += a * v as f64;
                }
            }
            let (ex, ey) = (sx / sw - pc.centre[0], sy / sw - pc.centre[1]);
            assert!(
                ex.hypot(ey) < 0.02,
                "tilt {tilt}: centroid off by ({ex:.4}, {ey:.4}) px"
            );
            // and the area matches the ellipse's
            let area = std::f64::consts::PI * pc.axes[0] * pc.axes[1];
            assert!(
                (sw - area).abs() / area < 0.01,
                "tilt {tilt}: area {sw} vs {area}"
            );
        }
    }

    #[test]
    fn rendering_is_deterministic_per_seed() {
        let a = render_scene(&Scene::preset("scene2", 3).unwrap()).unwrap();
        let b = render_scene(&Scene::preset("scene2", 3).unwrap()).unwrap();
        let c = render_scene(&Scene::preset("scene2", 4).unwrap()).unwrap();
        assert_eq!(a.image.as_raw(), b.image.as_raw());
        assert_eq!(a.truth, b.truth);
        assert_ne!(a.image.as_raw(), c.image.as_raw());
        let r1 = render_image(&Scene::preset("random3", 9).unwrap()).unwrap();
        let r2 = render_image(&Scene::preset("random3", 9).unwrap()).unwrap();
        assert_eq!(r1.as_raw(), r2.as_raw());
    }

    fn centroid_of_bright(img: &RgbImage) -> [f64; 2] {
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (x, y, p) in img.enumerate_pixels() {
            if p[0] > 120 && p[1] > 90 && p[2] < 80 {
                n += 1.0;
                sx += x as f64;
                sy += y as f64;
            }
        }
        [sx / n, sy / n]
    }

    #[test]
    fn hand_view_follows_the_offset_convention() {
        let mut scene = Scene::empty(0);
        let part = TablePose::new(40.0, -30.0, 90.0);
        scene
            .instances
            .push(Instance::new("screw_head", part).unwrap());
        let at = |off: TablePose| {
            centroid_of_bright(
                &render_hand_view(&scene, part.compose(&off), Light::Optimal, 1).unwrap(),
            )
        };
        let c0 = at(TablePose::identity());
        assert!(
            (c0[0] - 95.5).abs() < 0.3 && (c0[1] - 77.5).abs() < 0.3,
            "{c0:?}"
        );
        // gripper moved +10 mm along the part's x axis: the part appears 10 mm to the left
        let px_per_mm = crate::camera::HAND_WIDTH as f64 * HAND_HEIGHT_MM_F
            / crate::camera::HAND_VIEW_MM
            / (HAND_HEIGHT_MM_F - 10.0);
        let c1 = at(TablePose::new(10.0, 0.0, 0.0));
        assert!(
            (c0[0] - c1[0] - 10.0 * px_per_mm).abs() < 0.3,
            "{c0:?} {c1:?}"
        );
        assert!((c0[1] - c1[1]).abs() < 0.3);
        // +10 mm along the part's y axis: the part appears 10 mm lower (image y down)
        let c2 = at(TablePose::new(0.0, 10.0, 0.0));
        assert!(
            (c2[1] - c0[1] - 10.0 * px_per_mm).abs() < 0.3,
            "{c0:?} {c2:?}"
        );
    }

    const HAND_HEIGHT_MM_F: f64 = crate::camera::HAND_HEIGHT_MM;

    #[test]
    fn light_levels_really_differ() {
        let mut shot = crate::hand::HandShot::new("cube").unwrap();
        let mut means = Vec::new();
        for l in Light::ALL {
            shot.light = l;
            let img = shot.render().unwrap().image;
            let m = img.as_raw().iter().map(|v| *v as f64).sum::<f64>() / img.as_raw().len() as f64;
            means.push(m);
        }
        assert!(
            means[0] > 1.4 * means[1] && means[1] > 1.4 * means[2],
            "{means:?}"
        );
    }
}
