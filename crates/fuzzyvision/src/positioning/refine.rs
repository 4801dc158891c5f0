//! Sub-step angle refinement: the final estimate's angle from a direct
//! alignment of the hand image with the appearance learned at the grasp angle.
//!
//! The controllers read the angle off a few eigenspace coordinates, a
//! smooth, learned map whose error near the optimum (~0.1–0.2°) sits on top
//! of the robot's execution noise. Once the level's estimate is near the
//! optimum, the angle is refined by aligning the channel planes of the image
//! — rotation and translation (a Euclidean warp about the located part
//! position) — with a **template**: the mean of the centred training planes
//! taken at the grasp angle (α = 0, every training translation of the
//! level), on the band of pixels where the template has gradient (the
//! part's outline), each channel zero-mean and unit-norm there (so a
//! brightness or contrast change does not matter). Inverse-compositional
//! Gauss–Newton with Huber weights (an occluded piece of the outline is
//! down-weighted, not followed).
//!
//! **Calibration-free.** The image rotation `θ` of the warp is turned into
//! the gripper angle by a line `α = gain·θ + bias` fitted on the training
//! images within `fit_range_deg` of the grasp angle (aligned the same way):
//! neither the image axes' orientation nor the sense of rotation is assumed;
//! only learned image data is used. The refined angle replaces the level's
//! estimate only when the alignment converged and moved it by at most
//! `max_change_deg`.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use image::RgbImage;

use super::preprocess::{Channel, Foreground, Planes, Preprocess};
use super::{PositioningError, Result};

/// How the angle refinement is trained and applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineParams {
    /// Gauss–Newton iterations at most.
    pub iterations: usize,
    /// The gain is fitted on the training images with `|α| ≤` this, and
    /// the refinement is applied to estimates with `|α̂| ≤` this, degrees.
    pub fit_range_deg: f64,
    /// The refined angle is used only if it differs from the level's
    /// estimate by at most this, degrees.
    pub max_change_deg: f64,
    /// Huber threshold of the residuals, relative to their robust scale
    /// (1.4826 × median |residual|); 0: plain least squares.
    pub huber: f64,
    /// Template pixels whose gradient is below this fraction of the
    /// template's largest gradient are left out (flat interior and table).
    pub band: f64,
    /// Channels of the planes aligned (empty: the model's own channels).
    /// Default: the Sobel magnitude of the intensity — the outline where
    /// it is, whatever the light: the saturation silhouette's outline
    /// moves with the light (a mixed pixel of part and shadow is more
    /// saturated than one of part and lit table), which left the yellow
    /// cube in poor light at 0.217° RMS with the model's foreground
    /// channel, 0.114° with Sobel (`grasp simulate`, 50 sequences).
    #[serde(default)]
    pub channels: Vec<Channel>,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            iterations: 20,
            fit_range_deg: 3.0,
            max_change_deg: 1.5,
            huber: 1.5,
            band: 0.02,
            channels: vec![Channel::Sobel],
        }
    }
}

impl RefineParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let ok = (1..=100).contains(&self.iterations)
            && self.fit_range_deg.is_finite()
            && self.fit_range_deg > 0.0
            && self.max_change_deg.is_finite()
            && self.max_change_deg > 0.0
            && self.huber.is_finite()
            && self.huber >= 0.0
            && self.band.is_finite()
            && (0.0..1.0).contains(&self.band);
        if !ok {
            return Err(PositioningError::InvalidParameter(format!(
                "angle refinement needs 1..=100 iterations, a positive fit range and maximum change, huber >= 0 and 0 <= band < 1, got {self:?}"
            )));
        }
        Ok(())
    }
}

/// One training view for [`AngleRefinement::fit`].
pub(crate) struct View<'a> {
    /// The view's planes (the refinement's channels).
    pub planes: &'a Planes,
    /// The part position, plane pixels.
    pub part: (f64, f64),
    /// The canonical angle offset, degrees.
    pub angle_deg: f64,
}

/// A trained angle refinement (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AngleRefinement {
    /// The parameters it was trained with.
    pub params: RefineParams,
    /// Channels per point.
    channels: usize,
    /// Band points, plane pixels relative to the part position.
    points: Vec<[f32; 2]>,
    /// Normalised template values, channel-major (`channels × points`).
    template: Vec<f32>,
    /// Steepest-descent rows `∂T/∂(θ, tx, ty)`, channel-major.
    descent: Vec<[f32; 3]>,
    /// `α = gain·θ + bias`: degrees per radian of image rotation.
    gain: f64,
    /// Degrees.
    bias_deg: f64,
    /// RMS residual of the gain fit on the training images, degrees.
    fit_rms_deg: f64,
    /// Training images the gain was fitted on.
    fit_samples: usize,
}

/// The result of one alignment.
#[derive(Debug, Clone, Copy)]
struct Aligned {
    theta: f64,
    converged: bool,
}

impl AngleRefinement {
    /// Fits the template on the views at α = 0 and the gain on those within
    /// the fit range.
    pub(crate) fn fit(params: RefineParams, views: &[View<'_>]) -> Result<Self> {
        params.validate()?;
        let zero: Vec<&View<'_>> = views.iter().filter(|v| v.angle_deg.abs() < 1e-6).collect();
        let Some(first) = zero.first() else {
            return Err(PositioningError::Degenerate(
                "angle refinement needs training images at the grasp angle (α = 0)".into(),
            ));
        };
        let (w, h) = first.planes.size();
        let channels = first.planes.planes.len();
        if w < 4 || h < 4 || channels == 0 {
            return Err(PositioningError::Degenerate(
                "angle refinement: planes too small".into(),
            ));
        }
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        // The mean centred planes over the whole frame.
        let block = w * h;
        let mut mean = vec![0.0f64; channels * block];
        for v in &zero {
            if v.planes.size() != (w, h) || v.planes.planes.len() != channels {
                return Err(PositioningError::DimensionMismatch {
                    expected: channels * block,
                    found: v.planes.planes.len() * v.planes.size().0 * v.planes.size().1,
                });
            }
            for (c, plane) in v.planes.planes.iter().enumerate() {
                for j in 0..h {
                    for i in 0..w {
                        let (x, y) = (v.part.0 + i as f64 - cx, v.part.1 + j as f64 - cy);
                        mean[c * block + j * w + i] += plane.sample(x, y) as f64;
                    }
                }
            }
        }
        let n = zero.len() as f64;
        mean.iter_mut().for_each(|m| *m /= n);
        // Gradients (central differences, one-sided at the border) per channel.
        let grad = |c: usize, i: usize, j: usize| -> (f64, f64) {
            let at = |i: usize, j: usize| mean[c * block + j * w + i];
            let gx = if i == 0 {
                at(1, j) - at(0, j)
            } else if i + 1 == w {
                at(i, j) - at(i - 1, j)
            } else {
                0.5 * (at(i + 1, j) - at(i - 1, j))
            };
            let gy = if j == 0 {
                at(i, 1) - at(i, 0)
            } else if j + 1 == h {
                at(i, j) - at(i, j - 1)
            } else {
                0.5 * (at(i, j + 1) - at(i, j - 1))
            };
            (gx, gy)
        };
        // The band: pixels where any channel's gradient is notable,
        // relative to that channel's largest.
        let mut magnitude = vec![0.0f64; channels * block];
        let mut largest = vec![0.0f64; channels];
        for c in 0..channels {
            for j in 0..h {
                for i in 0..w {
                    let (gx, gy) = grad(c, i, j);
                    let m = gx.hypot(gy);
                    magnitude[c * block + j * w + i] = m;
                    largest[c] = largest[c].max(m);
                }
            }
        }
        let band: Vec<(usize, usize)> = (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .filter(|&(i, j)| {
                (0..channels).any(|c| {
                    largest[c] > 0.0 && magnitude[c * block + j * w + i] > params.band * largest[c]
                })
            })
            .collect();
        if band.len() < 16 {
            return Err(PositioningError::Degenerate(
                "angle refinement: the template has no outline".into(),
            ));
        }
        let points: Vec<[f32; 2]> = band
            .iter()
            .map(|&(i, j)| [(i as f64 - cx) as f32, (j as f64 - cy) as f32])
            .collect();
        let mut template = Vec::with_capacity(channels * band.len());
        let mut descent = Vec::with_capacity(channels * band.len());
        for c in 0..channels {
            let vals: Vec<f64> = band
                .iter()
                .map(|&(i, j)| mean[c * block + j * w + i])
                .collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let norm = vals.iter().map(|v| (v - m).powi(2)).sum::<f64>().sqrt();
            let k = if norm > 1e-12 { 1.0 / norm } else { 0.0 };
            template.extend(vals.iter().map(|v| ((v - m) * k) as f32));
            for &(i, j) in &band {
                let (gx, gy) = grad(c, i, j);
                let (gx, gy) = (gx * k, gy * k);
                let (x, y) = (i as f64 - cx, j as f64 - cy);
                descent.push([(gy * x - gx * y) as f32, gx as f32, gy as f32]);
            }
        }
        let mut refinement = AngleRefinement {
            params,
            channels,
            points,
            template,
            descent,
            gain: 1.0,
            bias_deg: 0.0,
            fit_rms_deg: 0.0,
            fit_samples: 0,
        };
        // The gain: image rotation → gripper angle, on the views in range.
        let pairs: Vec<(f64, f64)> = views
            .par_iter()
            .filter(|v| v.angle_deg.abs() <= refinement.params.fit_range_deg + 1e-9)
            .filter_map(|v| {
                let a = refinement.align(v.planes, v.part, 0.0)?;
                a.converged.then_some((a.theta, v.angle_deg))
            })
            .collect();
        let m = pairs.len() as f64;
        let (mt, ma) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / m.max(1.0),
            pairs.iter().map(|p| p.1).sum::<f64>() / m.max(1.0),
        );
        let stt: f64 = pairs.iter().map(|p| (p.0 - mt).powi(2)).sum();
        let sta: f64 = pairs.iter().map(|p| (p.0 - mt) * (p.1 - ma)).sum();
        let saa: f64 = pairs.iter().map(|p| (p.1 - ma).powi(2)).sum();
        if pairs.len() < 5 || saa < 0.25 * m || stt <= 0.0 {
            return Err(PositioningError::Degenerate(format!(
                "angle refinement: {} aligned training images at distinct angles within ±{}° (at least 5 needed)",
                pairs.len(),
                refinement.params.fit_range_deg
            )));
        }
        let gain = sta / stt;
        let deg = 180.0 / std::f64::consts::PI;
        if !(gain.abs() > deg / 3.0 && gain.abs() < deg * 3.0) {
            return Err(PositioningError::Degenerate(format!(
                "angle refinement: the image rotation does not follow the training angles (gain {gain:.1}°/rad)"
            )));
        }
        let bias = ma - gain * mt;
        let rms = (pairs
            .iter()
            .map(|p| (p.1 - (gain * p.0 + bias)).powi(2))
            .sum::<f64>()
            / m)
            .sqrt();
        refinement.gain = gain;
        refinement.bias_deg = bias;
        refinement.fit_rms_deg = rms;
        refinement.fit_samples = pairs.len();
        Ok(refinement)
    }

    /// The channels aligned (empty: the model's).
    pub fn channels(&self) -> &[Channel] {
        &self.params.channels
    }

    /// RMS residual of the gain fit on its training images, degrees, and their number.
    pub fn fit_rms_deg(&self) -> (f64, usize) {
        (self.fit_rms_deg, self.fit_samples)
    }

    /// The planes of `image` (channels of `pre`) that the alignment of a
    /// part at `at` (full-resolution pixels) can sample — the disk of the
    /// band points plus a few pixels, with a margin for the filters — and
    /// the part position in their pixels. Only that region is computed
    /// when every channel is a local filter (not the colour-distance
    /// foreground, which depends on the image border).
    pub(crate) fn local_planes(
        &self,
        pre: &Preprocess,
        image: &RgbImage,
        at: (f64, f64),
    ) -> Result<(Planes, (f64, f64))> {
        let local = matches!(pre.foreground, Foreground::Saturation { .. })
            || !pre
                .channels
                .iter()
                .any(|c| matches!(c, Channel::Foreground | Channel::ForegroundSobel));
        let f = pre.downsample.max(1);
        let radius = self
            .points
            .iter()
            .map(|p| p[0].hypot(p[1]) as f64)
            .fold(0.0, f64::max);
        let r = (radius + 4.0) * f as f64 + 8.0;
        let (w, h) = image.dimensions();
        let lo = |c: f64| ((c - r).floor().max(0.0) as u32) / f * f;
        let hi = |c: f64, n: u32| ((c + r).ceil().max(0.0) as u32).min(n);
        let (x0, y0) = (lo(at.0), lo(at.1));
        let (x1, y1) = (hi(at.0, w), hi(at.1, h));
        if !local || !at.0.is_finite() || !at.1.is_finite() || x1 < x0 + 16 || y1 < y0 + 16 {
            return Ok((pre.planes(image, Some(at))?, pre.to_plane_px(at)));
        }
        // The crop, row by row (a pixel-wise copy costs as much as the Sobel).
        let (cw, ch) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let stride = w as usize * 3;
        let mut raw = Vec::with_capacity(cw * ch * 3);
        for y in y0 as usize..y1 as usize {
            let s = y * stride + x0 as usize * 3;
            raw.extend_from_slice(&image.as_raw()[s..s + cw * 3]);
        }
        let crop = RgbImage::from_raw(x1 - x0, y1 - y0, raw).ok_or_else(|| {
            PositioningError::InvalidParameter("image buffer smaller than its size".into())
        })?;
        let inner = (at.0 - x0 as f64, at.1 - y0 as f64);
        Ok((pre.planes(&crop, Some(inner))?, pre.to_plane_px(inner)))
    }

    /// The refined angle for a level's estimate `estimate_deg` with the part
    /// at `part` (plane pixels), or `None` (out of range, not converged, or
    /// moved by more than `max_change_deg`).
    pub(crate) fn refine(
        &self,
        planes: &Planes,
        part: (f64, f64),
        estimate_deg: f64,
    ) -> Option<f64> {
        if estimate_deg.is_nan() || estimate_deg.abs() > self.params.fit_range_deg {
            return None;
        }
        let theta0 = (estimate_deg - self.bias_deg) / self.gain;
        let a = self.align(planes, part, theta0)?;
        let angle = self.gain * a.theta + self.bias_deg;
        (a.converged
            && angle.is_finite()
            && (angle - estimate_deg).abs() <= self.params.max_change_deg)
            .then_some(angle)
    }

    /// Inverse-compositional Gauss–Newton of the warp
    /// `x ↦ part + t + R(θ)·x` from `θ0`, `t = 0`.
    fn align(&self, planes: &Planes, part: (f64, f64), theta0: f64) -> Option<Aligned> {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.align_avx2(planes, part, theta0) };
            }
        }
        self.align_impl(planes, part, theta0)
    }

    /// [`AngleRefinement::align_impl`] compiled for AVX2 (the sampling's
    /// floor becomes one instruction; the same operations, so the same
    /// values).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn align_avx2(&self, planes: &Planes, part: (f64, f64), theta0: f64) -> Option<Aligned> {
        self.align_impl(planes, part, theta0)
    }

    #[inline(always)]
    fn align_impl(&self, planes: &Planes, part: (f64, f64), theta0: f64) -> Option<Aligned> {
        if planes.planes.len() != self.channels {
            return None;
        }
        let np = self.points.len();
        let mut theta = theta0;
        let mut t = (0.0f64, 0.0f64);
        let mut vals = vec![0.0f32; np];
        let mut err = vec![0.0f32; self.channels * np];
        let mut abs = Vec::with_capacity(err.len());
        for _ in 0..self.params.iterations {
            let (s, c) = theta.sin_cos();
            let (s, c) = (s as f32, c as f32);
            let (ox, oy) = ((part.0 + t.0) as f32, (part.1 + t.1) as f32);
            for (ch, plane) in planes.planes.iter().enumerate() {
                for (v, p) in vals.iter_mut().zip(&self.points) {
                    let x = ox + c * p[0] - s * p[1];
                    let y = oy + s * p[0] + c * p[1];
                    *v = plane.sample_f32(x, y);
                }
                let m = vals.iter().map(|&v| v as f64).sum::<f64>() / np as f64;
                let norm = vals
                    .iter()
                    .map(|&v| (v as f64 - m).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if norm.is_nan() || norm <= 1e-9 {
                    return None;
                }
                let k = (1.0 / norm) as f32;
                let m = m as f32;
                let tpl = &self.template[ch * np..(ch + 1) * np];
                for ((e, &v), &tv) in err[ch * np..(ch + 1) * np].iter_mut().zip(&vals).zip(tpl) {
                    *e = (v - m) * k - tv;
                }
            }
            let threshold = if self.params.huber > 0.0 {
                abs.clear();
                abs.extend(err.iter().map(|e| e.abs()));
                let mid = abs.len() / 2;
                let (_, median, _) = abs.select_nth_unstable_by(mid, f32::total_cmp);
                (self.params.huber * 1.4826 * *median as f64).max(1e-12) as f32
            } else {
                f32::INFINITY
            };
            let mut hm = [0.0f64; 6];
            let mut g = [0.0f64; 3];
            for (&e, d) in err.iter().zip(&self.descent) {
                let wgt = if e.abs() <= threshold {
                    1.0
                } else {
                    threshold / e.abs()
                };
                let (a, b, cc) = (d[0] as f64, d[1] as f64, d[2] as f64);
                let we = (wgt * e) as f64;
                let w = wgt as f64;
                hm[0] += w * a * a;
                hm[1] += w * a * b;
                hm[2] += w * a * cc;
                hm[3] += w * b * b;
                hm[4] += w * b * cc;
                hm[5] += w * cc * cc;
                g[0] += we * a;
                g[1] += we * b;
                g[2] += we * cc;
            }
            let delta = solve3(&hm, &g)?;
            theta -= delta[0];
            let (s, c) = theta.sin_cos();
            t.0 -= c * delta[1] - s * delta[2];
            t.1 -= s * delta[1] + c * delta[2];
            if !(theta.is_finite() && t.0.is_finite() && t.1.is_finite()) {
                return None;
            }
            if delta[0].abs() < 1e-4 && delta[1].hypot(delta[2]) < 1e-2 {
                return Some(Aligned {
                    theta,
                    converged: true,
                });
            }
        }
        Some(Aligned {
            theta,
            converged: false,
        })
    }

    /// Checks internal consistency (after reading a file).
    pub fn validate(&self) -> Result<()> {
        self.params.validate()?;
        let np = self.points.len();
        let ok = self.channels > 0
            && np > 0
            && self.template.len() == self.channels * np
            && self.descent.len() == self.channels * np
            && self.gain.is_finite()
            && self.gain != 0.0
            && self.bias_deg.is_finite()
            && self
                .points
                .iter()
                .flatten()
                .chain(&self.template)
                .chain(self.descent.iter().flatten())
                .all(|v| v.is_finite());
        if !ok {
            return Err(PositioningError::Format(
                "corrupt angle refinement in the model".into(),
            ));
        }
        Ok(())
    }
}

/// Solves the symmetric 3 × 3 system `H x = g` (`H` as its upper triangle
/// `[h00, h01, h02, h11, h12, h22]`), or `None` if it is singular.
fn solve3(h: &[f64; 6], g: &[f64; 3]) -> Option<[f64; 3]> {
    let m = [[h[0], h[1], h[2]], [h[1], h[3], h[4]], [h[2], h[4], h[5]]];
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    let scale = h[0].abs().max(h[3].abs()).max(h[5].abs());
    if !(d.is_finite() && d.abs() > 1e-12 * scale.powi(3)) {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut mk = m;
        for r in 0..3 {
            mk[r][k] = g[r];
        }
        *xk = det(&mk) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::positioning::preprocess::Plane;

    /// A soft-edged (logistic, scale 1.2 px) rectangle 30 × 14 px turned by
    /// `deg` about `(cx, cy)`.
    fn planes(w: usize, h: usize, cx: f64, cy: f64, deg: f64) -> Planes {
        let (s, c) = deg.to_radians().sin_cos();
        let mut data = vec![0.0f32; w * h];
        for j in 0..h {
            for i in 0..w {
                let (dx, dy) = (i as f64 - cx, j as f64 - cy);
                let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
                let edge = |d: f64, half: f64| 1.0 / (1.0 + (-(half - d.abs()) / 1.2).exp());
                data[j * w + i] = (edge(u, 15.0) * edge(v, 7.0)) as f32;
            }
        }
        Planes {
            planes: vec![Plane {
                width: w,
                height: h,
                data,
            }],
            part_px: (cx, cy),
        }
    }

    #[test]
    fn learns_the_sense_of_rotation_and_recovers_small_angles() {
        let (w, h) = (64, 48);
        // Training: the part at a few positions, angles −3..3° (α = −θ: the
        // image turns against the gripper).
        let mut store = Vec::new();
        for (k, a) in [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0].iter().enumerate() {
            for (dx, dy) in [(0.0, 0.0), (1.3, -0.7), (-0.6, 0.9)] {
                let (cx, cy) = (31.5 + dx + 0.1 * k as f64, 23.5 + dy);
                store.push((planes(w, h, cx, cy, -a), (cx, cy), *a));
            }
        }
        let views: Vec<View<'_>> = store
            .iter()
            .map(|(p, c, a)| View {
                planes: p,
                part: *c,
                angle_deg: *a,
            })
            .collect();
        let r = AngleRefinement::fit(RefineParams::default(), &views).unwrap();
        assert!(
            (r.gain + 180.0 / std::f64::consts::PI).abs() < 3.0,
            "{}",
            r.gain
        );
        // A new view at 0.7° with the position slightly off; the level's
        // estimate 0.2° is refined to the truth.
        let p = planes(w, h, 30.2, 24.1, -0.7);
        let a = r.refine(&p, (30.0, 24.0), 0.2).unwrap();
        assert!((a - 0.7).abs() < 0.05, "{a}");
        // Out of range or nothing to align: no refinement.
        assert!(r.refine(&p, (30.0, 24.0), 10.0).is_none());
        let empty = Planes {
            planes: vec![Plane {
                width: w,
                height: h,
                data: vec![0.0; w * h],
            }],
            part_px: (30.0, 24.0),
        };
        assert!(r.refine(&empty, (30.0, 24.0), 0.2).is_none());
        // Training without α = 0 images is an error, not a guess.
        let no_zero: Vec<View<'_>> = store
            .iter()
            .filter(|(_, _, a)| *a != 0.0)
            .map(|(p, c, a)| View {
                planes: p,
                part: *c,
                angle_deg: *a,
            })
            .collect();
        assert!(matches!(
            AngleRefinement::fit(RefineParams::default(), &no_zero),
            Err(PositioningError::Degenerate(_))
        ));
    }

    #[test]
    fn solve3_solves_and_rejects_singular_systems() {
        let h = [4.0, 1.0, 0.5, 3.0, 0.2, 2.0];
        let x = solve3(&h, &[1.0, 2.0, 3.0]).unwrap();
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        for r in 0..3 {
            let v: f64 = (0..3).map(|c| m[r][c] * x[c]).sum();
            assert!((v - [1.0, 2.0, 3.0][r]).abs() < 1e-12);
        }
        assert!(solve3(&[1.0, 1.0, 1.0, 1.0, 1.0, 1.0], &[1.0, 0.0, 0.0]).is_none());
    }
}
