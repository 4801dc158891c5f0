//! Image vectors for the eigenspaces: channels, clipping to the part, energy normalisation, ROI shift.
//!
//! For one image [`Preprocess::vectors`] produces two vectors:
//!
//! * the **translation vector**: the selected channels ([`Channel`]: intensity,
//!   HSI saturation, Sobel magnitude — stackable, the paper's "boosting image
//!   vectors"), optionally box-downsampled, clipped to a disk around the part
//!   of interest, each channel energy-normalised (`x'_j = x_j / √Σ x_j²`,
//!   optionally after removing the channel's mean inside the disk) and the
//!   channels concatenated;
//! * the **rotation vector**: the same, but with the image first shifted
//!   (bilinear, sub-pixel) so that the part's position lands on the image
//!   centre, which removes the translation from the vector (paper §3.3).
//!
//! **The part's position.** Callers that know it (the recogniser's position
//! projected into the hand image) pass it in pixels. Otherwise the
//! documented fallback [`Preprocess::locate`] is used: the background colour
//! is the per-channel median of the image border; each pixel's foreground
//! weight rises from 0 to 1 as its colour difference from the background
//! (max over R, G, B, relative to the background's brightness) goes from
//! `fg_low` to `fg_high`; the position is the weighted centroid of the
//! weights, restricted to the connected region around the strongest blob
//! nearest to the image centre if `clip_radius_px` is set (else the whole
//! image), falling back to the image centre when no pixel stands out.

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::{PositioningError, Result};

/// One image channel that can go into an image vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// HSI intensity `(R + G + B) / 3`.
    Intensity,
    /// HSI saturation `1 − 3·min(R, G, B)/(R + G + B)` (0 for black).
    Saturation,
    /// Sobel gradient magnitude of the intensity.
    Sobel,
    /// Sobel gradient magnitude of the saturation.
    SaturationSobel,
    /// The foreground weight map ([`Preprocess::foreground`]): with the
    /// saturation foreground, a light- and hue-independent silhouette.
    Foreground,
    /// Sobel gradient magnitude of the foreground weight map (its outline).
    ForegroundSobel,
}

/// How the foreground (part-of-interest) weight of a pixel is computed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Foreground {
    /// Colour difference from the background colour (per-channel median of
    /// the image border), max over R, G, B relative to the background's
    /// brightness; weight 0 at `low`, 1 at `high`. For any background.
    ColourDistance {
        /// Weight 0 at or below this relative difference.
        low: f32,
        /// Weight 1 at or above this relative difference.
        high: f32,
    },
    /// HSI saturation, regularised for dark pixels
    /// (`(R+G+B − 3·min)/(R+G+B+ε)` with `ε` = 24 grey levels, so sensor noise
    /// in deep shadow does not look saturated), box-smoothed over
    /// `smooth` × `smooth` pixels; weight 0 at `low`, 1 at `high`. Independent of brightness,
    /// shadows and hue; needs a low-saturation (grey) table and a coloured part.
    Saturation {
        /// Weight 0 at or below this saturation.
        low: f32,
        /// Weight 1 at or above this saturation.
        high: f32,
        /// Box-filter size (odd, ≥ 1) applied to R, G, B before.
        smooth: u32,
    },
}

impl Foreground {
    /// The saturation foreground with thresholds suited to the simulator's
    /// grey table (low 0.4, high 0.55, 5 × 5 smoothing): wood (≈ 0.3) is out,
    /// yellow (≈ 0.85) and blue (≈ 0.7) parts are in, also in poor light.
    pub fn saturation() -> Self {
        Foreground::Saturation {
            low: 0.4,
            high: 0.55,
            smooth: 5,
        }
    }
}

impl std::str::FromStr for Channel {
    type Err = PositioningError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "intensity" => Ok(Self::Intensity),
            "saturation" => Ok(Self::Saturation),
            "sobel" => Ok(Self::Sobel),
            "saturation_sobel" | "saturation-sobel" => Ok(Self::SaturationSobel),
            "foreground" => Ok(Self::Foreground),
            "foreground_sobel" | "foreground-sobel" => Ok(Self::ForegroundSobel),
            _ => Err(PositioningError::InvalidParameter(format!(
                "unknown channel {s:?} (intensity, saturation, sobel, saturation_sobel, foreground, foreground_sobel)"
            ))),
        }
    }
}

/// The preprocessing parameters (serialised with each model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preprocess {
    /// Channels stacked into each vector, in order.
    pub channels: Vec<Channel>,
    /// Box-downsampling factor (1 = full resolution).
    pub downsample: u32,
    /// Radius of the clip disk around the part, full-resolution pixels
    /// (`None`: no clipping, the whole image).
    pub clip_radius_px: Option<f64>,
    /// Remove each channel's mean (inside the clip disk) before the energy
    /// normalisation (robust to additive light changes).
    pub subtract_mean: bool,
    /// Divide each channel by its norm (the paper's energy normalisation).
    /// The foreground channels are already independent of the light and may
    /// go without it.
    pub energy_normalise: bool,
    /// How the part's pixels are told from the table (for the fallback
    /// location and the foreground channels).
    pub foreground: Foreground,
}

impl Default for Preprocess {
    /// The paper's preprocessing: intensity only, full resolution, no
    /// clipping, plain energy normalisation.
    fn default() -> Self {
        Self {
            channels: vec![Channel::Intensity],
            downsample: 1,
            clip_radius_px: None,
            subtract_mean: false,
            energy_normalise: true,
            foreground: Foreground::ColourDistance {
                low: 0.08,
                high: 0.25,
            },
        }
    }
}

/// The vectors of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageVectors {
    /// The translation vector.
    pub translation: Vec<f32>,
    /// The rotation vector (part shifted to the centre).
    pub rotation: Vec<f32>,
    /// The part position used (given or located), full-resolution pixels.
    pub part_px: (f64, f64),
}

/// A grid of pixels of the (downsampled) plane frame: columns
/// `x0 + i·step` (`i < width`) and rows `y0 + j·step` (`j < height`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Columns sampled.
    pub width: usize,
    /// Rows sampled.
    pub height: usize,
    /// Grid spacing, pixels (≥ 1).
    pub step: usize,
}

/// The channel planes of one image and the part position found in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    /// One plane per channel, in [`Preprocess::channels`] order (downsampled).
    pub planes: Vec<Plane>,
    /// The part position (given or located), full-resolution pixels.
    pub part_px: (f64, f64),
}

impl Planes {
    /// (width, height) of the planes, pixels.
    pub fn size(&self) -> (usize, usize) {
        self.planes
            .first()
            .map(|p| (p.width, p.height))
            .unwrap_or((0, 0))
    }
}

/// A single-channel float image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl Plane {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    #[inline]
    fn at_clamped(&self, x: isize, y: isize) -> f32 {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x]
    }

    fn sobel(&self) -> Plane {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.sobel_avx2() };
            }
        }
        self.sobel_impl()
    }

    /// [`Plane::sobel_impl`] compiled for AVX2 (same operations, same values).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sobel_avx2(&self) -> Plane {
        self.sobel_impl()
    }

    #[inline(always)]
    fn sobel_impl(&self) -> Plane {
        let (w, h) = (self.width, self.height);
        let mut out = Plane::new(w, h);
        let clamped = |x: isize, y: isize| {
            let p = |dx: isize, dy: isize| self.at_clamped(x + dx, y + dy);
            let gx = (p(1, -1) + 2.0 * p(1, 0) + p(1, 1)) - (p(-1, -1) + 2.0 * p(-1, 0) + p(-1, 1));
            let gy = (p(-1, 1) + 2.0 * p(0, 1) + p(1, 1)) - (p(-1, -1) + 2.0 * p(0, -1) + p(1, -1));
            (gx * gx + gy * gy).sqrt() * 0.125
        };
        for y in 0..h {
            let o = y * w;
            if y == 0 || y + 1 >= h || w < 3 {
                for x in 0..w {
                    out.data[o + x] = clamped(x as isize, y as isize);
                }
                continue;
            }
            out.data[o] = clamped(0, y as isize);
            out.data[o + w - 1] = clamped(w as isize - 1, y as isize);
            // Interior: no clamping, the same sums as `clamped` in the same
            // order, on slices (vectorises).
            let n = w - 2;
            let (up, mid, down) = (
                &self.data[o - w..o],
                &self.data[o..o + w],
                &self.data[o + w..o + 2 * w],
            );
            let (u0, u1, u2) = (&up[..n], &up[1..n + 1], &up[2..n + 2]);
            let (m0, m2) = (&mid[..n], &mid[2..n + 2]);
            let (d0, d1, d2) = (&down[..n], &down[1..n + 1], &down[2..n + 2]);
            let dst = &mut out.data[o + 1..o + 1 + n];
            for i in 0..n {
                let gx = (u2[i] + 2.0 * m2[i] + d2[i]) - (u0[i] + 2.0 * m0[i] + d0[i]);
                let gy = (d0[i] + 2.0 * d1[i] + d2[i]) - (u0[i] + 2.0 * u1[i] + u2[i]);
                dst[i] = (gx * gx + gy * gy).sqrt() * 0.125;
            }
        }
        out
    }

    fn downsample(&self, f: usize) -> Plane {
        if f <= 1 {
            return self.clone();
        }
        let (w, h) = (self.width / f, self.height / f);
        let mut out = Plane::new(w, h);
        let norm = 1.0 / (f * f) as f32;
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for yy in 0..f {
                    let row = &self.data[(y * f + yy) * self.width + x * f..][..f];
                    s += row.iter().sum::<f32>();
                }
                out.data[y * w + x] = s * norm;
            }
        }
        out
    }

    /// `out(x, y) = in(x + dx, y + dy)` (bilinear, clamped) for the pixels
    /// of `window`, row-major, into `out` (cleared first).
    fn sample_window(&self, dx: f64, dy: f64, window: &Window, out: &mut Vec<f32>) {
        out.clear();
        let ix = dx.floor();
        let iy = dy.floor();
        let fx = (dx - ix) as f32;
        let fy = (dy - iy) as f32;
        let (ix, iy) = (ix as isize, iy as isize);
        let (w, h) = (self.width as isize, self.height as isize);
        let step = window.step as isize;
        let width = window.width as isize;
        let blend = |a: f32, b: f32, c: f32, d: f32| {
            let top = a + (b - a) * fx;
            let bottom = c + (d - c) * fx;
            top + (bottom - top) * fy
        };
        let clamped = |sx: isize, sy: isize| {
            blend(
                self.at_clamped(sx, sy),
                self.at_clamped(sx + 1, sy),
                self.at_clamped(sx, sy + 1),
                self.at_clamped(sx + 1, sy + 1),
            )
        };
        let x_base = window.x0 as isize + ix;
        // The window columns whose 2 × 2 neighbourhood lies inside the plane
        // (sx in 0..=w-2): no clamping there.
        let lo = if x_base >= 0 {
            0
        } else {
            (-x_base + step - 1) / step
        }
        .min(width);
        let hi = if w - 2 - x_base < 0 {
            0
        } else {
            ((w - 2 - x_base) / step + 1).min(width)
        }
        .max(lo);
        for j in 0..window.height as isize {
            let sy = window.y0 as isize + j * step + iy;
            if !(sy >= 0 && sy + 1 < h) {
                out.extend((0..width).map(|i| clamped(x_base + i * step, sy)));
                continue;
            }
            out.extend((0..lo).map(|i| clamped(x_base + i * step, sy)));
            let r0 = &self.data[(sy * w) as usize..((sy + 2) * w) as usize];
            let (r0, r1) = r0.split_at(w as usize);
            if step == 1 && hi > lo {
                // Contiguous: four shifted slices, which vectorises.
                let (s0, n) = ((x_base + lo) as usize, (hi - lo) as usize);
                let (a, b) = (&r0[s0..s0 + n], &r0[s0 + 1..s0 + 1 + n]);
                let (c, d) = (&r1[s0..s0 + n], &r1[s0 + 1..s0 + 1 + n]);
                let at = out.len();
                out.resize(at + n, 0.0);
                let dst = &mut out[at..at + n];
                for i in 0..n {
                    dst[i] = blend(a[i], b[i], c[i], d[i]);
                }
            } else {
                out.extend((lo..hi).map(|i| {
                    let sx = (x_base + i * step) as usize;
                    blend(r0[sx], r0[sx + 1], r1[sx], r1[sx + 1])
                }));
            }
            out.extend((hi..width).map(|i| clamped(x_base + i * step, sy)));
        }
    }

    /// The bilinear value at `(x, y)` (plane pixels, clamped at the border).
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> f32 {
        let (ix, iy) = (x.floor(), y.floor());
        let (fx, fy) = ((x - ix) as f32, (y - iy) as f32);
        self.bilinear_at(ix as isize, iy as isize, fx, fy)
    }

    /// [`Plane::sample`] at single-precision coordinates: the same value
    /// (the floor of an `f32` is an `f32`, and the fraction rounded once to
    /// `f32` is the `f64` fraction rounded to `f32`; where the two could
    /// differ — a tiny negative coordinate — both neighbours are the same
    /// clamped pixel), without the widening and the `f64` floor.
    #[inline(always)]
    pub(crate) fn sample_f32(&self, x: f32, y: f32) -> f32 {
        let (ix, iy) = (x.floor(), y.floor());
        let (fx, fy) = (x - ix, y - iy);
        self.bilinear_at(ix as isize, iy as isize, fx, fy)
    }

    /// The bilinear value between pixel `(ix, iy)` and its right, lower and
    /// lower-right neighbours at fractions `(fx, fy)` (clamped at the border):
    /// the one interpolation both samplers share.
    #[inline(always)]
    fn bilinear_at(&self, ix: isize, iy: isize, fx: f32, fy: f32) -> f32 {
        let (w, h) = (self.width as isize, self.height as isize);
        if ix >= 0 && iy >= 0 && ix + 1 < w && iy + 1 < h {
            let k = (iy * w + ix) as usize;
            let (a, b) = (self.data[k], self.data[k + 1]);
            let (c, d) = (self.data[k + self.width], self.data[k + self.width + 1]);
            let top = a + (b - a) * fx;
            let bottom = c + (d - c) * fx;
            return top + (bottom - top) * fy;
        }
        let (a, b) = (self.at_clamped(ix, iy), self.at_clamped(ix + 1, iy));
        let (c, d) = (self.at_clamped(ix, iy + 1), self.at_clamped(ix + 1, iy + 1));
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }

    /// Samples the plane shifted by `(dx, dy)`: `out(x, y) = in(x + dx, y + dy)`,
    /// bilinear, clamped at the border.
    fn shifted(&self, dx: f64, dy: f64) -> Plane {
        let whole = Window {
            x0: 0,
            y0: 0,
            width: self.width,
            height: self.height,
            step: 1,
        };
        let mut data = Vec::with_capacity(self.width * self.height);
        self.sample_window(dx, dy, &whole, &mut data);
        Plane {
            width: self.width,
            height: self.height,
            data,
        }
    }
}

/// The intensity plane of an image (values in [0, 1]), as in
/// [`intensity_saturation`].
fn intensity(image: &RgbImage) -> Plane {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut i_plane = Plane::new(w, h);
    for (o, p) in i_plane.data.iter_mut().zip(image.as_raw().chunks_exact(3)) {
        let [r, g, b] = [p[0], p[1], p[2]].map(|v| v as f32 / 255.0);
        *o = (r + g + b) / 3.0;
    }
    i_plane
}

/// The intensity and saturation planes of an image (values in [0, 1]).
pub fn intensity_saturation(image: &RgbImage) -> (Plane, Plane) {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut i_plane = Plane::new(w, h);
    let mut s_plane = Plane::new(w, h);
    for (k, p) in image.pixels().enumerate() {
        let [r, g, b] = p.0.map(|v| v as f32 / 255.0);
        let sum = r + g + b;
        i_plane.data[k] = sum / 3.0;
        s_plane.data[k] = if sum > 1e-6 {
            1.0 - 3.0 * r.min(g).min(b) / sum
        } else {
            0.0
        };
    }
    (i_plane, s_plane)
}

impl Preprocess {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.channels.is_empty() {
            return Err(PositioningError::InvalidParameter(
                "at least one channel is needed".into(),
            ));
        }
        if self.downsample == 0 || self.downsample > 16 {
            return Err(PositioningError::InvalidParameter(format!(
                "downsample factor must be 1..=16, got {}",
                self.downsample
            )));
        }
        if let Some(r) = self.clip_radius_px {
            if !(r.is_finite() && r > 1.0) {
                return Err(PositioningError::InvalidParameter(format!(
                    "clip radius must be finite and > 1 px, got {r}"
                )));
            }
        }
        let (low, high, smooth) = match self.foreground {
            Foreground::ColourDistance { low, high } => (low, high, 1),
            Foreground::Saturation { low, high, smooth } => (low, high, smooth),
        };
        if !(low.is_finite() && high.is_finite() && low < high && smooth % 2 == 1 && smooth <= 15) {
            return Err(PositioningError::InvalidParameter(
                "foreground thresholds need low < high and an odd smoothing size up to 15".into(),
            ));
        }
        Ok(())
    }

    /// The per-pixel foreground weight in [0, 1] (see [`Foreground`]).
    pub fn foreground(&self, image: &RgbImage) -> Plane {
        match self.foreground {
            Foreground::ColourDistance { low, high } => colour_distance(image, low, high),
            Foreground::Saturation { low, high, smooth } => {
                saturation_weight(image, low, high, smooth as usize)
            }
        }
    }

    /// The fallback estimate of the part's position, pixels (see the module docs).
    pub fn locate(&self, image: &RgbImage) -> (f64, f64) {
        self.locate_in(&self.foreground(image))
    }

    fn locate_in(&self, fg: &Plane) -> (f64, f64) {
        let (w, h) = (fg.width, fg.height);
        let centre = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        // Weighted centroid over the pixels within `r` of `c` (all if None).
        let centroid = |disk: Option<((f64, f64), f64)>| {
            let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
            for y in 0..h {
                let row = &fg.data[y * w..(y + 1) * w];
                let (x0, x1) = match disk {
                    None => (0, w),
                    Some(((cx, cy), r)) => {
                        let dy = y as f64 - cy;
                        if dy.abs() > r {
                            continue;
                        }
                        let half = (r * r - dy * dy).sqrt();
                        let x0 = (cx - half).ceil().max(0.0) as usize;
                        let x1 = ((cx + half).floor() + 1.0).clamp(0.0, w as f64) as usize;
                        (x0.min(w), x1)
                    }
                };
                let (mut rw, mut rx) = (0.0f32, 0.0f32);
                // Only the span from the first to the last non-zero weight:
                // adding a zero leaves both sums' bits as they are, and most
                // of the table is zero.
                let span = &row[x0.min(x1)..x1];
                let Some(first) = span.iter().position(|&v| v != 0.0) else {
                    continue;
                };
                let last = span.iter().rposition(|&v| v != 0.0).unwrap_or(first);
                for (x, &v) in span.iter().enumerate().take(last + 1).skip(first) {
                    rw += v;
                    rx += v * (x + x0) as f32;
                }
                sw += rw as f64;
                sx += rx as f64;
                sy += rw as f64 * y as f64;
            }
            (sw, sx, sy)
        };
        let (sw, sx, sy) = centroid(None);
        if sw < 4.0 {
            return centre;
        }
        let mut c = (sx / sw, sy / sw);
        if let Some(r) = self.clip_radius_px {
            // Re-centre twice on the disk around the current estimate, so
            // clutter far from the part does not pull the centroid.
            for _ in 0..3 {
                let (cx, cy) = c;
                let (sw, sx, sy) = centroid(Some(((cx, cy), r)));
                if sw < 4.0 {
                    break;
                }
                c = (sx / sw, sy / sw);
            }
        }
        c
    }

    fn channel_planes(&self, image: &RgbImage, fg: Option<Plane>) -> Vec<Plane> {
        let needs_s = self
            .channels
            .iter()
            .any(|c| matches!(c, Channel::Saturation | Channel::SaturationSobel));
        let needs_i = self
            .channels
            .iter()
            .any(|c| matches!(c, Channel::Intensity | Channel::Sobel));
        let (i_plane, s_plane) = if needs_s {
            intensity_saturation(image)
        } else if needs_i {
            (intensity(image), Plane::new(0, 0))
        } else {
            (Plane::new(0, 0), Plane::new(0, 0))
        };
        let f = self.downsample as usize;
        // A plane computed for this channel only: no copy at full resolution.
        let own = |p: Plane| if f <= 1 { p } else { p.downsample(f) };
        // The full-resolution foreground: the given one (moved at its last
        // use), else computed.
        let mut fg = fg;
        let mut fg_uses = self
            .channels
            .iter()
            .filter(|c| matches!(c, Channel::Foreground | Channel::ForegroundSobel))
            .count();
        let mut full_fg = || {
            fg_uses = fg_uses.saturating_sub(1);
            match (&fg, fg_uses) {
                (Some(_), 0) => fg.take().unwrap_or_else(|| self.foreground(image)),
                (Some(p), _) => p.clone(),
                (None, _) => self.foreground(image),
            }
        };
        self.channels
            .iter()
            .map(|c| match c {
                Channel::Intensity => i_plane.downsample(f),
                Channel::Saturation => s_plane.downsample(f),
                Channel::Sobel => own(i_plane.sobel()),
                Channel::SaturationSobel => own(s_plane.sobel()),
                Channel::Foreground => own(full_fg()),
                Channel::ForegroundSobel => own(full_fg().sobel()),
            })
            .collect()
    }

    /// The translation and rotation vectors of `image`; `part_px` is the
    /// part's position in pixels if known (else [`Preprocess::locate`]).
    pub fn vectors(
        &self,
        image: &RgbImage,
        part_px: Option<(f64, f64)>,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let v = self.image_vectors(image, part_px)?;
        Ok((v.translation, v.rotation))
    }

    /// The translation and rotation vectors plus the part position used.
    pub fn image_vectors(
        &self,
        image: &RgbImage,
        part_px: Option<(f64, f64)>,
    ) -> Result<ImageVectors> {
        let planes = self.planes(image, part_px)?;
        let (translation, rotation) = (
            self.translation_vector(&planes, planes.part_px),
            self.rotation_vector(&planes, planes.part_px),
        );
        if translation.iter().chain(&rotation).any(|v| !v.is_finite()) {
            return Err(PositioningError::NonFinite("image vector".into()));
        }
        Ok(ImageVectors {
            translation,
            rotation,
            part_px: planes.part_px,
        })
    }

    /// The (downsampled) channel planes of `image` and the part position
    /// (`part_px` if given, else [`Preprocess::locate`]), from which the
    /// vectors for any part position can be built
    /// ([`Preprocess::translation_vector`], [`Preprocess::rotation_vector`]).
    pub fn planes(&self, image: &RgbImage, part_px: Option<(f64, f64)>) -> Result<Planes> {
        if image.width() < 8 || image.height() < 8 {
            return Err(PositioningError::InvalidParameter(format!(
                "image too small: {}×{}",
                image.width(),
                image.height()
            )));
        }
        let needs_fg = part_px.is_none()
            || self
                .channels
                .iter()
                .any(|c| matches!(c, Channel::Foreground | Channel::ForegroundSobel));
        let fg = needs_fg.then(|| self.foreground(image));
        let part = match (part_px, &fg) {
            (Some(p), _) if p.0.is_finite() && p.1.is_finite() => p,
            (Some(_), _) => return Err(PositioningError::NonFinite("part position".into())),
            (None, Some(fg)) => self.locate_in(fg),
            (None, None) => unreachable!("the foreground is computed when no position is given"),
        };
        Ok(Planes {
            planes: self.channel_planes(image, fg),
            part_px: part,
        })
    }

    /// The part position in the planes' (downsampled) pixel coordinates.
    pub fn to_plane_px(&self, part_px: (f64, f64)) -> (f64, f64) {
        // Pixel centres: full-res (x, y) ↦ downsampled ((x + 0.5)/f − 0.5).
        let f = self.downsample as f64;
        ((part_px.0 + 0.5) / f - 0.5, (part_px.1 + 0.5) / f - 0.5)
    }

    /// The translation vector of `planes` with the clip disk around `part_px`
    /// (full-resolution pixels).
    pub fn translation_vector(&self, planes: &Planes, part_px: (f64, f64)) -> Vec<f32> {
        let (w, h) = planes.size();
        let mask = self
            .clip_radius_px
            .map(|r| disk_mask(w, h, self.to_plane_px(part_px), r / self.downsample as f64));
        let scale = 1.0 / (planes.planes.len() as f32).sqrt();
        let mut v = Vec::with_capacity(w * h * planes.planes.len());
        for plane in &planes.planes {
            self.append(&mut v, &plane.data, mask.as_deref(), scale);
        }
        v
    }

    /// The rotation vector of `planes`: shifted so that `part_px`
    /// (full-resolution pixels, sub-pixel) lands on the image centre.
    pub fn rotation_vector(&self, planes: &Planes, part_px: (f64, f64)) -> Vec<f32> {
        let (w, h) = planes.size();
        let centre = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let part = self.to_plane_px(part_px);
        let mask = self
            .clip_radius_px
            .map(|r| disk_mask(w, h, centre, r / self.downsample as f64));
        let scale = 1.0 / (planes.planes.len() as f32).sqrt();
        let mut v = Vec::with_capacity(w * h * planes.planes.len());
        for plane in &planes.planes {
            let shifted = plane.shifted(part.0 - centre.0, part.1 - centre.1);
            self.append(&mut v, &shifted.data, mask.as_deref(), scale);
        }
        v
    }

    /// The rotation vector sampled only inside `window` of the plane frame
    /// (per channel, row-major within the window): the same shift and clip
    /// disk as [`Preprocess::rotation_vector`], with mean removal and energy
    /// normalisation computed over the window — identical to it when the
    /// window is the whole plane.
    pub fn rotation_window_vector(
        &self,
        planes: &Planes,
        part_px: (f64, f64),
        window: &Window,
    ) -> Vec<f32> {
        let (w, h) = planes.size();
        let centre = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let part = self.to_plane_px(part_px);
        let mask = self.clip_radius_px.map(|r| {
            let full = disk_mask(w, h, centre, r / self.downsample as f64);
            let mut m = Vec::with_capacity(window.width * window.height);
            for j in 0..window.height {
                let y = window.y0 + j * window.step;
                m.extend((0..window.width).map(|i| full[y * w + window.x0 + i * window.step]));
            }
            m
        });
        let scale = 1.0 / (planes.planes.len() as f32).sqrt();
        let mut v = Vec::with_capacity(window.width * window.height * planes.planes.len());
        let mut buf = Vec::with_capacity(window.width * window.height);
        for plane in &planes.planes {
            plane.sample_window(part.0 - centre.0, part.1 - centre.1, window, &mut buf);
            self.append(&mut v, &buf, mask.as_deref(), scale);
        }
        v
    }

    fn append(&self, out: &mut Vec<f32>, data: &[f32], mask: Option<&[f32]>, scale: f32) {
        let start = out.len();
        match mask {
            Some(m) => {
                let mean = if self.subtract_mean {
                    let sw: f32 = m.iter().sum();
                    let s: f32 = data.iter().zip(m).map(|(v, w)| v * w).sum();
                    s / sw.max(1e-6)
                } else {
                    0.0
                };
                out.extend(data.iter().zip(m).map(|(v, w)| (v - mean) * w));
            }
            None => {
                let mean = if self.subtract_mean {
                    data.iter().sum::<f32>() / data.len() as f32
                } else {
                    0.0
                };
                out.extend(data.iter().map(|v| v - mean));
            }
        }
        let part = &mut out[start..];
        if !self.energy_normalise {
            part.iter_mut().for_each(|v| *v *= scale);
            return;
        }
        let norm = sum_sq(part).sqrt();
        if norm > 1e-12 {
            let k = scale / norm;
            part.iter_mut().for_each(|v| *v *= k);
        }
    }
}

fn colour_distance(image: &RgbImage, low: f32, high: f32) -> Plane {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut border: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for (x, y, p) in image.enumerate_pixels() {
        let (x, y) = (x as usize, y as usize);
        if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
            for (b, &v) in border.iter_mut().zip(&p.0) {
                b.push(v);
            }
        }
    }
    let bg: Vec<f32> = border
        .iter_mut()
        .map(|v| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(0) as f32
        })
        .collect();
    let bg_level = (bg.iter().sum::<f32>() / 3.0).max(8.0);
    let mut out = Plane::new(w, h);
    let span = high - low;
    for (k, p) in image.pixels().enumerate() {
        let d = (0..3)
            .map(|c| (p.0[c] as f32 - bg[c]).abs())
            .fold(0.0f32, f32::max)
            / bg_level;
        out.data[k] = ((d - low) / span).clamp(0.0, 1.0);
    }
    out
}

/// Box filter of odd size `k` (clamped borders), separable, with running sums.
fn box_filter(p: &Plane, k: usize) -> Plane {
    if k <= 1 || p.width == 0 || p.height == 0 {
        return p.clone();
    }
    let r = k / 2;
    let norm = 1.0 / k as f32;
    let (w, h) = (p.width, p.height);
    // Horizontal: sliding sum over a border-replicated copy of each row.
    let mut tmp = Plane::new(w, h);
    let mut padded = vec![0.0f32; w + 2 * r];
    for y in 0..h {
        let row = &p.data[y * w..(y + 1) * w];
        padded[..r].fill(row[0]);
        padded[r..r + w].copy_from_slice(row);
        padded[r + w..].fill(row[w - 1]);
        let out = &mut tmp.data[y * w..(y + 1) * w];
        let mut sum: f32 = padded[..k].iter().sum();
        for x in 0..w {
            out[x] = sum * norm;
            if x + k < padded.len() {
                sum += padded[x + k] - padded[x];
            }
        }
    }
    // Vertical: running sum of whole rows (sequential, vectorisable).
    let mut out = Plane::new(w, h);
    let row = |y: isize| {
        let y = y.clamp(0, h as isize - 1) as usize;
        &tmp.data[y * w..(y + 1) * w]
    };
    let mut acc = vec![0.0f32; w];
    for d in -(r as isize)..=r as isize {
        for (a, v) in acc.iter_mut().zip(row(d)) {
            *a += v;
        }
    }
    for y in 0..h {
        let o = &mut out.data[y * w..(y + 1) * w];
        for (o, a) in o.iter_mut().zip(&acc) {
            *o = a * norm;
        }
        let (add, sub) = (
            row(y as isize + r as isize + 1),
            row(y as isize - r as isize),
        );
        for ((a, ad), sb) in acc.iter_mut().zip(add).zip(sub) {
            *a += ad - sb;
        }
    }
    out
}

fn saturation_weight(image: &RgbImage, low: f32, high: f32, smooth: usize) -> Plane {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut sat = Plane::new(w, h);
    saturation_into(image.as_raw(), &mut sat.data);
    let mut out = box_filter(&sat, smooth);
    let inv = 1.0 / (high - low);
    for v in out.data.iter_mut() {
        *v = ((*v - low) * inv).clamp(0.0, 1.0);
    }
    out
}

/// The regularised HSI saturation `(Σ − 3·min) / (Σ + 24)` of each RGB
/// pixel of `raw` into `out` (compiled for AVX2 when the CPU has it: the
/// stride-3 de-interleave and the division vectorise; same values).
fn saturation_into(raw: &[u8], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { saturation_avx2(raw, out) };
            return;
        }
    }
    saturation_impl(raw, out)
}

/// [`saturation_impl`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn saturation_avx2(raw: &[u8], out: &mut [f32]) {
    saturation_impl(raw, out)
}

#[inline(always)]
fn saturation_impl(raw: &[u8], out: &mut [f32]) {
    for (o, p) in out.iter_mut().zip(raw.chunks_exact(3)) {
        let (r, g, b) = (p[0] as f32, p[1] as f32, p[2] as f32);
        let sum = r + g + b;
        *o = (sum - 3.0 * r.min(g).min(b)) / (sum + 24.0);
    }
}

/// Σ v², eight lanes (vectorises; a plain iterator sum is latency-bound).
fn sum_sq(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] += c[l] * c[l];
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().map(|x| x * x).sum::<f32>()
}

/// A soft disk: 1 inside `0.8·r`, cosine taper to 0 at `r`.
fn disk_mask(w: usize, h: usize, c: (f64, f64), r: f64) -> Vec<f32> {
    let inner = 0.8 * r;
    let mut m = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let d = ((x as f64 - c.0).powi(2) + (y as f64 - c.1).powi(2)).sqrt();
            m[y * w + x] = if d <= inner {
                1.0
            } else if d >= r {
                0.0
            } else {
                (0.5 + 0.5 * (std::f64::consts::PI * (d - inner) / (r - inner)).cos()) as f32
            };
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn square(cx: f64, cy: f64, colour: [u8; 3]) -> RgbImage {
        RgbImage::from_fn(64, 48, |x, y| {
            if (x as f64 - cx).abs() <= 6.0 && (y as f64 - cy).abs() <= 6.0 {
                Rgb(colour)
            } else {
                Rgb([90, 90, 90])
            }
        })
    }

    #[test]
    fn sobel_and_f32_sampling_match_their_clamped_definitions_bit_for_bit() {
        for (w, h) in [(1usize, 1usize), (2, 5), (3, 3), (29, 13)] {
            let mut plane = Plane::new(w, h);
            for (i, v) in plane.data.iter_mut().enumerate() {
                *v = ((i * 7919) % 101) as f32 / 10.0;
            }
            let sobel = plane.sobel();
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let p = |dx: isize, dy: isize| plane.at_clamped(x + dx, y + dy);
                    let gx = (p(1, -1) + 2.0 * p(1, 0) + p(1, 1))
                        - (p(-1, -1) + 2.0 * p(-1, 0) + p(-1, 1));
                    let gy = (p(-1, 1) + 2.0 * p(0, 1) + p(1, 1))
                        - (p(-1, -1) + 2.0 * p(0, -1) + p(1, -1));
                    let want = (gx * gx + gy * gy).sqrt() * 0.125;
                    let got = sobel.data[y as usize * w + x as usize];
                    assert_eq!(got.to_bits(), want.to_bits(), "{w}×{h} ({x}, {y})");
                }
            }
            // Coordinates inside, on and beyond the border, tiny negatives.
            let mut state = 12345u32;
            let mut coords: Vec<f32> = vec![-1e-30, -1e-7, 0.0, 1e-30, 0.5, -0.5];
            coords.extend((0..200).map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 8) as f32 / (1u32 << 24) as f32 * (w as f32 + 6.0) - 3.0
            }));
            for &x in &coords {
                for &y in coords.iter().step_by(7) {
                    let (a, b) = (plane.sample_f32(x, y), plane.sample(x as f64, y as f64));
                    assert_eq!(a.to_bits(), b.to_bits(), "{w}×{h} ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn window_sampling_matches_clamped_bilinear_everywhere() {
        let (w, h) = (23usize, 17usize);
        let mut plane = Plane::new(w, h);
        for (i, v) in plane.data.iter_mut().enumerate() {
            *v = ((i * 7919) % 101) as f32 / 10.0;
        }
        let reference = |x: f64, y: f64| {
            let (ix, iy) = (x.floor(), y.floor());
            let (fx, fy) = ((x - ix) as f32, (y - iy) as f32);
            let (ix, iy) = (ix as isize, iy as isize);
            let p = |x, y| plane.at_clamped(x, y);
            let top = p(ix, iy) + (p(ix + 1, iy) - p(ix, iy)) * fx;
            let bottom = p(ix, iy + 1) + (p(ix + 1, iy + 1) - p(ix, iy + 1)) * fx;
            top + (bottom - top) * fy
        };
        let mut out = Vec::new();
        for step in 1..=3 {
            for (x0, y0) in [(0, 0), (3, 2), (10, 9)] {
                let window = Window {
                    x0,
                    y0,
                    width: (w - x0 - 1) / step + 1,
                    height: (h - y0 - 1) / step + 1,
                    step,
                };
                // Shifts inside, across and far outside the plane's border.
                for (dx, dy) in [
                    (0.0, 0.0),
                    (0.3, -0.7),
                    (-4.6, 2.2),
                    (7.9, 5.5),
                    (-30.0, 40.0),
                ] {
                    plane.sample_window(dx, dy, &window, &mut out);
                    assert_eq!(out.len(), window.width * window.height);
                    for j in 0..window.height {
                        for i in 0..window.width {
                            let x = (x0 + i * step) as f64 + dx;
                            let y = (y0 + j * step) as f64 + dy;
                            assert_eq!(
                                out[j * window.width + i],
                                reference(x, y),
                                "{step} {x0} {dx} {dy}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn vectors_are_energy_normalised_and_stack_channels() {
        let p = Preprocess {
            channels: vec![Channel::Intensity, Channel::Saturation, Channel::Sobel],
            ..Preprocess::default()
        };
        let img = square(30.0, 20.0, [230, 200, 20]);
        let (t, r) = p.vectors(&img, None).unwrap();
        assert_eq!(t.len(), 3 * 64 * 48);
        assert_eq!(r.len(), t.len());
        for v in [&t, &r] {
            let n: f32 = v.iter().map(|x| x * x).sum();
            assert!((n - 1.0).abs() < 1e-4, "norm² {n}");
        }
    }

    #[test]
    fn energy_normalisation_removes_global_brightness() {
        let p = Preprocess {
            channels: vec![Channel::Intensity, Channel::Saturation],
            ..Preprocess::default()
        };
        let bright = square(30.0, 20.0, [200, 160, 40]);
        let dark = RgbImage::from_fn(64, 48, |x, y| {
            let q = bright.get_pixel(x, y).0;
            Rgb(q.map(|v| v / 2))
        });
        let (a, _) = p.vectors(&bright, None).unwrap();
        let (b, _) = p.vectors(&dark, None).unwrap();
        let diff: f32 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(diff < 0.01, "{diff}");
    }

    #[test]
    fn locate_and_shift_remove_translation_from_the_rotation_vector() {
        let p = Preprocess {
            clip_radius_px: Some(15.0),
            ..Preprocess::default()
        };
        let a = square(25.0, 20.0, [220, 220, 30]);
        let b = square(35.0, 26.0, [220, 220, 30]);
        let (la, lb) = (p.locate(&a), p.locate(&b));
        assert!(
            (la.0 - 25.0).abs() < 0.5 && (la.1 - 20.0).abs() < 0.5,
            "{la:?}"
        );
        assert!(
            (lb.0 - 35.0).abs() < 0.5 && (lb.1 - 26.0).abs() < 0.5,
            "{lb:?}"
        );
        let (ta, ra) = p.vectors(&a, None).unwrap();
        let (tb, rb) = p.vectors(&b, None).unwrap();
        let d = |u: &[f32], v: &[f32]| u.iter().zip(v).map(|(x, y)| (x - y).powi(2)).sum::<f32>();
        assert!(
            d(&ra, &rb) < 0.05 * d(&ta, &tb),
            "{} vs {}",
            d(&ra, &rb),
            d(&ta, &tb)
        );
        // A given position is used as is.
        let (_, r_given) = p.vectors(&a, Some((25.0, 20.0))).unwrap();
        assert!(d(&r_given, &ra) < 0.05);
        assert!(p.vectors(&a, Some((f64::NAN, 1.0))).is_err());
    }

    #[test]
    fn box_filter_matches_direct_sum() {
        let p = Plane {
            width: 7,
            height: 5,
            data: (0..35).map(|i| ((i * 37) % 11) as f32).collect(),
        };
        let b = box_filter(&p, 3);
        for y in 0..5isize {
            for x in 0..7isize {
                let mut s = 0.0;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        s += p.at_clamped(x + dx, y + dy);
                    }
                }
                assert!((b.data[(y * 7 + x) as usize] - s / 9.0).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn downsampling_and_parameters() {
        let p = Preprocess {
            downsample: 2,
            subtract_mean: true,
            clip_radius_px: Some(20.0),
            ..Preprocess::default()
        };
        let (t, _) = p
            .vectors(&square(30.0, 20.0, [250, 250, 250]), None)
            .unwrap();
        assert_eq!(t.len(), 32 * 24);
        assert!(Preprocess {
            channels: vec![],
            ..Preprocess::default()
        }
        .validate()
        .is_err());
        assert!("saturation".parse::<Channel>().is_ok());
        assert!("hue".parse::<Channel>().is_err());
    }
}
