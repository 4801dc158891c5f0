//! Canny edge detection producing linked, sub-pixel edge chains.
//!
//! Pipeline ([`canny`]): Gaussian smoothing (separable, border replicated) →
//! gradient by central differences of the smoothed image (a sampled
//! derivative-of-Gaussian) → non-maximum suppression along the dominant
//! gradient axis → hysteresis (8-connected, explicit stack) → topology-preserving
//! thinning → linking into ordered 8-connected chains split at junctions →
//! sub-pixel positions by Devernay's quadratic interpolation of the gradient
//! magnitude (von Gioi & Randall, "A Sub-Pixel Edge Detector: an Implementation
//! of the Canny/Devernay Algorithm", IPOL 2017).
//!
//! Units: gradients are in grey levels (0–255 scale) per pixel of the smoothed
//! image, so a step edge of contrast `C` smoothed with `sigma` has a peak
//! gradient magnitude of `C / (sigma·√(2π))` ≈ `0.4·C` at `sigma = 1`.
//! Pixel coordinates: x right, y down, origin at the top-left pixel's centre.

use image::{GrayImage, RgbImage};

mod detect;
mod link;
mod map;
#[cfg(target_arch = "x86_64")]
mod simd;
mod smooth;
#[cfg(test)]
mod tests;

pub use map::{EdgeMap, GradientField};

use detect::Planes;

/// Largest accepted image side, pixels.
pub const MAX_SIDE: u32 = 32_768;
/// Largest accepted pixel count (2²⁶ ≈ 67 Mpx).
pub const MAX_PIXELS: u64 = 1 << 26;
/// Largest accepted smoothing `sigma`, pixels.
pub const MAX_SIGMA: f32 = 20.0;

/// Errors of the edge stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EdgeError {
    /// The image exceeds [`MAX_SIDE`] or [`MAX_PIXELS`].
    #[error(
        "image {width}x{height} is too large for edge detection \
         (limits: side <= {MAX_SIDE}, pixels <= {MAX_PIXELS})"
    )]
    ImageTooLarge {
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
    },
    /// A parameter is out of range or not finite.
    #[error("invalid Canny parameters: {0}")]
    InvalidParams(String),
}

/// Result type of the edge stage.
pub type Result<T> = std::result::Result<T, EdgeError>;

/// One edge point of a chain: sub-pixel position and image gradient there.
///
/// Pixel coordinates: x right, y down, origin at the top-left pixel's centre.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)] // four f32 in this order: the AVX2 candidate stage stores them so
pub struct EdgePoint {
    /// Sub-pixel x position, pixels.
    pub x: f32,
    /// Sub-pixel y position, pixels.
    pub y: f32,
    /// Gradient x component (intensity units per pixel, after smoothing).
    pub gx: f32,
    /// Gradient y component (intensity units per pixel, after smoothing).
    pub gy: f32,
}

impl EdgePoint {
    /// Gradient magnitude, grey levels per pixel.
    pub fn magnitude(&self) -> f32 {
        self.gx.hypot(self.gy)
    }

    /// Gradient direction (towards brighter), radians in (−π, π], measured
    /// from +x towards +y (clockwise on screen, as y points down).
    pub fn direction_rad(&self) -> f32 {
        self.gy.atan2(self.gx)
    }
}

/// An ordered run of edge points along a contour, split at junctions.
///
/// Chains are oriented so that, walking from the first point to the last,
/// the brighter side is on the walker's right as seen on screen (x right,
/// y down): the gradient is rotated +90° (clockwise on screen) from the
/// walking direction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EdgeChain {
    /// Points in walking order; neighbours are 8-connected in the pixel grid.
    pub points: Vec<EdgePoint>,
    /// True when the last point is adjacent to the first.
    pub closed: bool,
}

impl EdgeChain {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the chain has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Polyline length through the sub-pixel points, pixels (including the
    /// closing segment for closed chains).
    pub fn length_px(&self) -> f32 {
        let mut total: f32 = self
            .points
            .windows(2)
            .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
            .sum();
        if self.closed && self.points.len() > 2 {
            let (a, b) = (self.points[0], self.points[self.points.len() - 1]);
            total += (a.x - b.x).hypot(a.y - b.y);
        }
        total
    }
}

/// How [`CannyParams::low`] and [`CannyParams::high`] are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ThresholdMode {
    /// `low` and `high` are gradient magnitudes of the smoothed image, grey
    /// levels (0–255 scale) per pixel.
    #[default]
    Absolute,
    /// `high` is a quantile in (0, 1) of the gradient magnitude over all
    /// pixels (e.g. 0.9: the strongest 10 % of pixels may seed edges) and
    /// `low` is a fraction in (0, 1] of the resulting high threshold. The
    /// resulting high threshold is never below [`RELATIVE_MIN_HIGH`], so a
    /// blank or near-blank image stays empty.
    Relative,
}

/// Floor of the high threshold in [`ThresholdMode::Relative`], grey levels per pixel.
pub const RELATIVE_MIN_HIGH: f32 = 1.0;

/// Parameters of [`canny`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CannyParams {
    /// Standard deviation of the Gaussian smoothing, pixels; 0 disables
    /// smoothing. Range [0, [`MAX_SIGMA`]].
    pub sigma: f32,
    /// Hysteresis low threshold (see [`ThresholdMode`]): edge pixels connected
    /// to a strong pixel are kept while their magnitude is ≥ `low`.
    pub low: f32,
    /// Hysteresis high threshold (see [`ThresholdMode`]): pixels with
    /// magnitude ≥ `high` seed edges.
    pub high: f32,
    /// How `low` and `high` are read.
    pub mode: ThresholdMode,
    /// Chains with fewer points are dropped.
    pub min_chain_points: usize,
}

impl Default for CannyParams {
    /// `sigma = 1`, absolute thresholds `low = 2`, `high = 5` grey levels per
    /// pixel, chains of at least 3 points. `high = 5` accepts step edges of
    /// contrast ≳ 13 grey levels, and sits above the gradient noise of sensor
    /// noise up to σ ≈ 5 grey levels (gradient noise std ≈ 0.2·σ at
    /// `sigma = 1`), so it works on bright, dim and low-contrast scenes
    /// alike; `low = 2` lets edges continue through faint stretches.
    fn default() -> Self {
        Self {
            sigma: 1.0,
            low: 2.0,
            high: 5.0,
            mode: ThresholdMode::Absolute,
            min_chain_points: 3,
        }
    }
}

impl CannyParams {
    /// Relative thresholds: seeds are the strongest `1 − high_quantile` of
    /// pixels, continuation down to `low_fraction · high` (see
    /// [`ThresholdMode::Relative`]).
    pub fn relative(sigma: f32, high_quantile: f32, low_fraction: f32) -> Self {
        Self {
            sigma,
            low: low_fraction,
            high: high_quantile,
            mode: ThresholdMode::Relative,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(EdgeError::InvalidParams(m));
        if !(self.sigma.is_finite() && (0.0..=MAX_SIGMA).contains(&self.sigma)) {
            return bad(format!("sigma {} not in [0, {MAX_SIGMA}]", self.sigma));
        }
        if !(self.low.is_finite() && self.high.is_finite()) {
            return bad("thresholds must be finite".into());
        }
        match self.mode {
            ThresholdMode::Absolute => {
                if !(self.low >= 0.0 && self.low <= self.high) {
                    return bad(format!(
                        "need 0 <= low <= high (low {}, high {})",
                        self.low, self.high
                    ));
                }
            }
            ThresholdMode::Relative => {
                if !(self.high > 0.0 && self.high < 1.0) {
                    return bad(format!("high quantile {} not in (0, 1)", self.high));
                }
                if !(self.low > 0.0 && self.low <= 1.0) {
                    return bad(format!("low fraction {} not in (0, 1]", self.low));
                }
            }
        }
        Ok(())
    }
}

/// Result of [`canny`]: linked edge chains of one image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Edges {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Edge chains, in raster order of their first pixel.
    pub chains: Vec<EdgeChain>,
    /// Absolute thresholds actually used `(low, high)`, grey levels per pixel
    /// (differs from the parameters in [`ThresholdMode::Relative`]).
    pub thresholds_used: (f32, f32),
}

impl Edges {
    /// Total number of edge points over all chains.
    pub fn num_points(&self) -> usize {
        self.chains.iter().map(|c| c.points.len()).sum()
    }

    /// Per-pixel lookup of edge points, for verification (edge support of
    /// projected contours).
    pub fn edge_map(&self) -> EdgeMap<'_> {
        EdgeMap::new(self)
    }
}

/// Validates the image size against [`MAX_SIDE`] and [`MAX_PIXELS`].
pub fn check_size(width: u32, height: u32) -> Result<()> {
    if width > MAX_SIDE || height > MAX_SIDE || u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(EdgeError::ImageTooLarge { width, height });
    }
    Ok(())
}

/// Canny edge chains of a greyscale image.
///
/// Images smaller than 3×3 give no edges; images beyond [`MAX_SIDE`] /
/// [`MAX_PIXELS`] and invalid parameters give an error.
///
/// ```
/// # fn main() -> fuzzyvision::edges::Result<()> {
/// use fuzzyvision::edges::{canny, CannyParams};
/// let img = image::GrayImage::from_fn(40, 40, |x, _| image::Luma([if x < 20 { 30 } else { 200 }]));
/// let edges = canny(&img, &CannyParams::default())?;
/// assert_eq!(edges.chains.len(), 1);
/// assert!((edges.chains[0].points[5].x - 19.5).abs() < 0.1);
/// # Ok(())
/// # }
/// ```
pub fn canny(image: &GrayImage, params: &CannyParams) -> Result<Edges> {
    params.validate()?;
    let (w, h) = image.dimensions();
    check_size(w, h)?;
    if w < 3 || h < 3 {
        return Ok(empty(w, h, params));
    }
    Ok(detect(&[image.as_raw()], w as usize, h as usize, params))
}

/// Canny edge chains of a colour image.
///
/// Uses the colour gradient of maximum channel response: at each pixel the
/// gradient of the R, G or B channel with the largest magnitude (so edges
/// between equally bright colours are found, unlike on luminance).
/// Thresholds are read as for [`canny`] on one channel.
pub fn canny_rgb(image: &RgbImage, params: &CannyParams) -> Result<Edges> {
    params.validate()?;
    let (w, h) = image.dimensions();
    check_size(w, h)?;
    if w < 3 || h < 3 {
        return Ok(empty(w, h, params));
    }
    let [r, g, b] = rgb_channels(image);
    Ok(detect(&[&r, &g, &b], w as usize, h as usize, params))
}

fn empty(w: u32, h: u32, params: &CannyParams) -> Edges {
    let th = match params.mode {
        ThresholdMode::Absolute => (params.low, params.high),
        ThresholdMode::Relative => (RELATIVE_MIN_HIGH * params.low, RELATIVE_MIN_HIGH),
    };
    Edges {
        width: w,
        height: h,
        chains: Vec::new(),
        thresholds_used: th,
    }
}

fn check_sigma(sigma: f32) -> Result<()> {
    if !(sigma.is_finite() && (0.0..=MAX_SIGMA).contains(&sigma)) {
        return Err(EdgeError::InvalidParams(format!(
            "sigma {sigma} not in [0, {MAX_SIGMA}]"
        )));
    }
    Ok(())
}

/// The smoothed plane of a greyscale image.
fn gray_planes(image: &GrayImage, sigma: f32) -> Planes {
    let (w, h) = (image.width() as usize, image.height() as usize);
    Planes {
        planes: vec![smooth::blur_u8(image.as_raw(), w, h, sigma)],
        w,
        h,
    }
}

/// The three 8-bit channel planes of a colour image.
fn rgb_channels(image: &RgbImage) -> [Vec<u8>; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { rgb_channels_avx2(image.as_raw()) };
        }
    }
    rgb_channels_impl(image.as_raw())
}

/// [`rgb_channels_impl`] compiled for AVX2 (byte shuffles for the stride-3
/// de-interleave).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rgb_channels_avx2(raw: &[u8]) -> [Vec<u8>; 3] {
    rgb_channels_impl(raw)
}

#[inline(always)]
fn rgb_channels_impl(raw: &[u8]) -> [Vec<u8>; 3] {
    let n = raw.len() / 3;
    let (mut r, mut g, mut b) = (vec![0u8; n], vec![0u8; n], vec![0u8; n]);
    let (rs, gs, bs) = (&mut r[..n], &mut g[..n], &mut b[..n]);
    let raw = &raw[..3 * n];
    for i in 0..n {
        rs[i] = raw[3 * i];
        gs[i] = raw[3 * i + 1];
        bs[i] = raw[3 * i + 2];
    }
    [r, g, b]
}

/// The three smoothed channel planes of a colour image.
fn rgb_planes(image: &RgbImage, sigma: f32) -> Planes {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let planes = rgb_channels(image)
        .iter()
        .map(|plane| smooth::blur_u8(plane, w, h, sigma))
        .collect();
    Planes { planes, w, h }
}

/// Absolute `(low, high)` thresholds for an image.
fn resolve_thresholds(planes: &Planes, params: &CannyParams) -> (f32, f32) {
    match params.mode {
        ThresholdMode::Absolute => (params.low, params.high),
        ThresholdMode::Relative => {
            let mag = planes.magnitudes();
            let max = mag.iter().copied().fold(0.0f32, f32::max);
            let high = if max <= 0.0 {
                RELATIVE_MIN_HIGH
            } else {
                const BINS: usize = 4096;
                let scale = (BINS - 1) as f32 / max;
                let mut hist = vec![0u32; BINS];
                for &m in &mag {
                    hist[((m * scale) as usize).min(BINS - 1)] += 1;
                }
                let target = (f64::from(params.high) * mag.len() as f64) as u64;
                let mut acc = 0u64;
                let mut bin = BINS - 1;
                for (i, &c) in hist.iter().enumerate() {
                    acc += u64::from(c);
                    if acc > target {
                        bin = i;
                        break;
                    }
                }
                ((bin as f32 + 1.0) / scale).max(RELATIVE_MIN_HIGH)
            };
            (params.low * high, high)
        }
    }
}

/// The whole pipeline on 8-bit planes (one for grey, three for colour).
fn detect(srcs: &[&[u8]], w: usize, h: usize, params: &CannyParams) -> Edges {
    let (low, high) = match params.mode {
        ThresholdMode::Absolute => (params.low, params.high),
        ThresholdMode::Relative => {
            let planes = Planes {
                planes: srcs
                    .iter()
                    .map(|s| smooth::blur_u8(s, w, h, params.sigma))
                    .collect(),
                w,
                h,
            };
            resolve_thresholds(&planes, params)
        }
    };
    let (mut state, pixels, cands) = detect::nms_hysteresis(srcs, w, h, params.sigma, low, high);
    let chains = link::link(&cands, &mut state, &pixels, params.min_chain_points);
    Edges {
        width: w as u32,
        height: h as u32,
        chains,
        thresholds_used: (low, high),
    }
}
