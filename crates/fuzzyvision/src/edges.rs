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
    let field = GradientField::from_gray_unchecked(image, params.sigma);
    Ok(detect(&field, params))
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
    let field = GradientField::from_rgb_unchecked(image, params.sigma);
    Ok(detect(&field, params))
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

/// Image gradient of the Gaussian-smoothed image, per pixel.
///
/// Useful for verification: score a projected model contour by the gradient
/// component along its normal, without running the whole edge detector.
#[derive(Debug, Clone, PartialEq)]
pub struct GradientField {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major x gradient, grey levels per pixel.
    pub gx: Vec<f32>,
    /// Row-major y gradient, grey levels per pixel.
    pub gy: Vec<f32>,
    /// Row-major gradient magnitude, grey levels per pixel.
    pub mag: Vec<f32>,
}

impl GradientField {
    /// Gradient of a greyscale image smoothed with `sigma` (pixels, 0 = none).
    pub fn from_gray(image: &GrayImage, sigma: f32) -> Result<Self> {
        check_sigma(sigma)?;
        check_size(image.width(), image.height())?;
        Ok(Self::from_gray_unchecked(image, sigma))
    }

    /// Max-channel colour gradient of an RGB image smoothed with `sigma`.
    pub fn from_rgb(image: &RgbImage, sigma: f32) -> Result<Self> {
        check_sigma(sigma)?;
        check_size(image.width(), image.height())?;
        Ok(Self::from_rgb_unchecked(image, sigma))
    }

    fn from_gray_unchecked(image: &GrayImage, sigma: f32) -> Self {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let src: Vec<f32> = image.as_raw().iter().map(|&v| f32::from(v)).collect();
        let smooth = gaussian_blur(&src, w, h, sigma);
        let (gx, gy, mag) = central_gradient(&smooth, w, h);
        Self {
            width: w as u32,
            height: h as u32,
            gx,
            gy,
            mag,
        }
    }

    fn from_rgb_unchecked(image: &RgbImage, sigma: f32) -> Self {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let raw = image.as_raw();
        let mut best: Option<(Vec<f32>, Vec<f32>, Vec<f32>)> = None;
        for c in 0..3 {
            let src: Vec<f32> = raw
                .iter()
                .skip(c)
                .step_by(3)
                .map(|&v| f32::from(v))
                .collect();
            let smooth = gaussian_blur(&src, w, h, sigma);
            let (gx, gy, mag) = central_gradient(&smooth, w, h);
            match best.as_mut() {
                None => best = Some((gx, gy, mag)),
                Some((bx, by, bm)) => {
                    for i in 0..w * h {
                        if mag[i] > bm[i] {
                            bx[i] = gx[i];
                            by[i] = gy[i];
                            bm[i] = mag[i];
                        }
                    }
                }
            }
        }
        let (gx, gy, mag) = best.unwrap_or_default();
        Self {
            width: w as u32,
            height: h as u32,
            gx,
            gy,
            mag,
        }
    }

    /// Bilinearly interpolated gradient `[gx, gy]` at a sub-pixel position,
    /// or `None` outside the image.
    pub fn at(&self, x: f32, y: f32) -> Option<[f32; 2]> {
        let (w, h) = (self.width as usize, self.height as usize);
        if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32) || w == 0 {
            return None;
        }
        let x0 = (x.floor() as usize).min(w.saturating_sub(2));
        let y0 = (y.floor() as usize).min(h.saturating_sub(2));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let x1 = (x0 + 1).min(w - 1);
        let y1 = (y0 + 1).min(h - 1);
        let lerp = |v: &[f32]| {
            let a = v[y0 * w + x0] * (1.0 - fx) + v[y0 * w + x1] * fx;
            let b = v[y1 * w + x0] * (1.0 - fx) + v[y1 * w + x1] * fx;
            a * (1.0 - fy) + b * fy
        };
        Some([lerp(&self.gx), lerp(&self.gy)])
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

/// Normalised 1-D Gaussian kernel of radius `ceil(3 sigma)` (at least 1).
fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = ((3.0 * sigma).ceil() as usize).max(1);
    let mut k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let d = i as f32 - r as f32;
            (-d * d / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Separable Gaussian blur with replicated borders.
fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 {
        return src.to_vec();
    }
    let k = gaussian_kernel(sigma);
    let r = k.len() / 2;
    // Horizontal pass.
    let mut tmp = vec![0.0f32; w * h];
    let mut padded = vec![0.0f32; w + 2 * r];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for (i, p) in padded.iter_mut().enumerate() {
            let x = i as isize - r as isize;
            *p = row[x.clamp(0, w as isize - 1) as usize];
        }
        let out = &mut tmp[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            let win = &padded[x..x + 2 * r + 1];
            *o = win.iter().zip(&k).map(|(a, b)| a * b).sum();
        }
    }
    // Vertical pass: accumulate whole rows.
    let mut dst = vec![0.0f32; w * h];
    for y in 0..h {
        let out = &mut dst[y * w..(y + 1) * w];
        for (j, &kj) in k.iter().enumerate() {
            let yy = (y as isize + j as isize - r as isize).clamp(0, h as isize - 1) as usize;
            let row = &tmp[yy * w..(yy + 1) * w];
            for (o, &v) in out.iter_mut().zip(row) {
                *o += kj * v;
            }
        }
    }
    dst
}

/// Central-difference gradient with replicated borders.
fn central_gradient(s: &[f32], w: usize, h: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let n = w * h;
    let mut gx = vec![0.0f32; n];
    let mut gy = vec![0.0f32; n];
    let mut mag = vec![0.0f32; n];
    for y in 0..h {
        let yu = y.saturating_sub(1);
        let yd = (y + 1).min(h - 1);
        for x in 0..w {
            let xl = x.saturating_sub(1);
            let xr = (x + 1).min(w - 1);
            let dx = 0.5 * (s[y * w + xr] - s[y * w + xl]);
            let dy = 0.5 * (s[yd * w + x] - s[yu * w + x]);
            let i = y * w + x;
            gx[i] = dx;
            gy[i] = dy;
            mag[i] = dx.hypot(dy);
        }
    }
    (gx, gy, mag)
}

/// Absolute `(low, high)` thresholds for a gradient field.
fn resolve_thresholds(mag: &[f32], params: &CannyParams) -> (f32, f32) {
    match params.mode {
        ThresholdMode::Absolute => (params.low, params.high),
        ThresholdMode::Relative => {
            let max = mag.iter().copied().fold(0.0f32, f32::max);
            let high = if max <= 0.0 {
                RELATIVE_MIN_HIGH
            } else {
                const BINS: usize = 4096;
                let scale = (BINS - 1) as f32 / max;
                let mut hist = vec![0u32; BINS];
                for &m in mag {
                    hist[((m * scale) as usize).min(BINS - 1)] += 1;
                }
                let target = (params.high as f64 * mag.len() as f64) as u64;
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

const NONE: u8 = 0;
const WEAK: u8 = 1;
const EDGE: u8 = 2;

/// 8-neighbour offsets in ring order N, NE, E, SE, S, SW, W, NW.
const RING: [(isize, isize); 8] = [
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
];

/// Lookup table over the 8-neighbour mask (bit i = RING[i] set): whether the
/// centre pixel is a *simple point* (its removal keeps 8-connectivity of the
/// edge and 4-connectivity of the background).
const SIMPLE: [bool; 256] = simple_table();

const fn simple_table() -> [bool; 256] {
    let mut t = [false; 256];
    let mut m = 0usize;
    while m < 256 {
        t[m] = is_simple(m as u8);
        m += 1;
    }
    t
}

const fn bit(m: u8, i: usize) -> bool {
    (m >> (i % 8)) & 1 == 1
}

const fn is_simple(m: u8) -> bool {
    // Foreground 8-components among the neighbours: ring-consecutive set
    // pixels are adjacent, and so are two edge-neighbours (even indices)
    // two steps apart.
    let mut parent = [0usize; 8];
    let mut i = 0;
    while i < 8 {
        parent[i] = i;
        i += 1;
    }
    // Tiny union-find by relabelling.
    let mut changed = true;
    while changed {
        changed = false;
        let mut a = 0;
        while a < 8 {
            if bit(m, a) {
                let mut b = 0;
                while b < 8 {
                    if bit(m, b) && a != b {
                        let d = a.abs_diff(b);
                        let adj =
                            d == 1 || d == 7 || (a % 2 == 0 && b % 2 == 0 && (d == 2 || d == 6));
                        if adj && parent[b] < parent[a] {
                            parent[a] = parent[b];
                            changed = true;
                        }
                    }
                    b += 1;
                }
            }
            a += 1;
        }
    }
    let mut fg = 0;
    let mut i = 0;
    while i < 8 {
        if bit(m, i) && parent[i] == i {
            fg += 1;
        }
        i += 1;
    }
    // Background 4-components touching the centre: edge-neighbours (even
    // indices) that are background, joined through a background corner.
    let mut bg = 0;
    let mut e = 0;
    while e < 8 {
        if !bit(m, e) {
            // Count a component when the previous edge-neighbour is not
            // connected to this one through the corner between them.
            let prev = (e + 6) % 8;
            let corner = (e + 7) % 8;
            let joined = !bit(m, prev) && !bit(m, corner);
            if !joined {
                bg += 1;
            }
        }
        e += 2;
    }
    // All four edge-neighbours background and all corners background: one
    // ring component that never "starts"; count it.
    if bg == 0 && !bit(m, 0) && !bit(m, 2) && !bit(m, 4) && !bit(m, 6) {
        bg = 1;
    }
    fg == 1 && bg == 1
}

fn detect(field: &GradientField, params: &CannyParams) -> Edges {
    let (w, h) = (field.width as usize, field.height as usize);
    let (low, high) = resolve_thresholds(&field.mag, params);
    let mag = &field.mag;
    let mut state = vec![NONE; w * h];
    let mut stack: Vec<usize> = Vec::new();

    // Non-maximum suppression along the dominant gradient axis (Devernay /
    // von Gioi): a pixel is kept when it is a maximum of the magnitude among
    // its two neighbours along x (if |gx| ≥ |gy|) or along y.
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let m = mag[i];
            if m < low || m <= 0.0 {
                continue;
            }
            let ax = field.gx[i].abs();
            let ay = field.gy[i].abs();
            let is_max = if ax >= ay {
                m > mag[i - 1] && m >= mag[i + 1]
            } else {
                m > mag[i - w] && m >= mag[i + w]
            };
            if is_max {
                if m >= high {
                    state[i] = EDGE;
                    stack.push(i);
                } else {
                    state[i] = WEAK;
                }
            }
        }
    }

    // Hysteresis: grow strong pixels through 8-connected weak ones.
    let offs: [isize; 8] = RING.map(|(dx, dy)| dy * w as isize + dx);
    while let Some(i) = stack.pop() {
        for &o in &offs {
            let j = (i as isize + o) as usize;
            if state[j] == WEAK {
                state[j] = EDGE;
                stack.push(j);
            }
        }
    }

    // Edge mask (1 = edge); the 1-pixel border is always 0.
    let mut mask: Vec<u8> = state.iter().map(|&s| u8::from(s == EDGE)).collect();
    drop(state);

    let ring_mask = |mask: &[u8], i: usize| -> u8 {
        let mut m = 0u8;
        for (b, &o) in offs.iter().enumerate() {
            if mask[(i as isize + o) as usize] != 0 {
                m |= 1 << b;
            }
        }
        m
    };

    // Thinning: remove simple points that are not chain ends, so that the
    // edge is one pixel wide (8-connected) and staircase corners do not look
    // like junctions.
    for _pass in 0..2 {
        let mut changed = false;
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let i = y * w + x;
                if mask[i] == 0 {
                    continue;
                }
                let m = ring_mask(&mask, i);
                if m.count_ones() >= 2 && SIMPLE[m as usize] {
                    mask[i] = 0;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }

    // Junctions: pixels with 3 or more neighbours. They are left out of the
    // chains, which then are simple paths or cycles.
    let mut junction = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            if mask[i] != 0 && ring_mask(&mask, i).count_ones() >= 3 {
                junction.push(i);
            }
        }
    }
    for &i in &junction {
        mask[i] = 0;
    }

    // Linking. mask: 1 = unvisited edge pixel, 0 = none or visited.
    let mut chains = Vec::new();
    let mut pix: Vec<usize> = Vec::new();
    let neighbours = |mask: &[u8], i: usize| -> u32 { ring_mask(mask, i).count_ones() };
    // First pass: open chains from their end points (≤ 1 neighbour).
    for pass in 0..2 {
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let start = y * w + x;
                if mask[start] == 0 || (pass == 0 && neighbours(&mask, start) > 1) {
                    continue;
                }
                pix.clear();
                let mut cur = start;
                loop {
                    mask[cur] = 0;
                    pix.push(cur);
                    // Prefer edge-neighbours (4-connected) over corners so a
                    // walk never skips a pixel.
                    let mut next = None;
                    for k in [0usize, 2, 4, 6, 1, 3, 5, 7] {
                        let j = (cur as isize + offs[k]) as usize;
                        if mask[j] != 0 {
                            next = Some(j);
                            break;
                        }
                    }
                    match next {
                        Some(j) => cur = j,
                        None => break,
                    }
                }
                if pix.len() < params.min_chain_points.max(1) {
                    continue;
                }
                let closed = pass == 1 && pix.len() >= 3 && {
                    let (a, b) = (pix[0], pix[pix.len() - 1]);
                    let (ax, ay) = ((a % w) as isize, (a / w) as isize);
                    let (bx, by) = ((b % w) as isize, (b / w) as isize);
                    (ax - bx).abs() <= 1 && (ay - by).abs() <= 1
                };
                chains.push(build_chain(field, &pix, closed));
            }
        }
    }
    // Raster order of first pixel for determinism across passes.
    chains.sort_by(|a: &EdgeChain, b: &EdgeChain| {
        let ka = (a.points[0].y.round(), a.points[0].x.round());
        let kb = (b.points[0].y.round(), b.points[0].x.round());
        ka.partial_cmp(&kb).unwrap_or(std::cmp::Ordering::Equal)
    });

    Edges {
        width: field.width,
        height: field.height,
        chains,
        thresholds_used: (low, high),
    }
}

/// Sub-pixel edge points of a pixel path, oriented bright-on-the-right.
fn build_chain(field: &GradientField, pix: &[usize], closed: bool) -> EdgeChain {
    let w = field.width as usize;
    let mag = &field.mag;
    let mut points: Vec<EdgePoint> = pix
        .iter()
        .map(|&i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let gx = field.gx[i];
            let gy = field.gy[i];
            let step = if gx.abs() >= gy.abs() { 1 } else { w };
            let (a, b, c) = (mag[i - step], mag[i], mag[i + step]);
            let den = a - 2.0 * b + c;
            let off = if den < 0.0 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let (ox, oy) = if step == 1 { (off, 0.0) } else { (0.0, off) };
            EdgePoint {
                x: x + ox,
                y: y + oy,
                gx,
                gy,
            }
        })
        .collect();
    // Orientation: gradient should be the walking direction turned +90°
    // (clockwise on screen): cross(t, g) = tx·gy − ty·gx > 0.
    let mut cross = 0.0f32;
    let n = points.len();
    for k in 0..n {
        let p = points[k];
        let (prev, next) = (points[k.saturating_sub(1)], points[(k + 1).min(n - 1)]);
        let (tx, ty) = (next.x - prev.x, next.y - prev.y);
        let g = p.magnitude().max(1e-12);
        cross += (tx * p.gy - ty * p.gx) / g;
    }
    if cross < 0.0 {
        points.reverse();
    }
    EdgeChain { points, closed }
}

/// Per-pixel lookup of the edge points of an [`Edges`], for verification.
///
/// Each edge point is registered at the pixel nearest to its sub-pixel
/// position.
#[derive(Debug, Clone)]
pub struct EdgeMap<'a> {
    edges: &'a Edges,
    /// Row-major `(chain, point)` index + 1 per pixel; 0 = no edge point.
    cell: Vec<u32>,
    index: Vec<(u32, u32)>,
}

impl<'a> EdgeMap<'a> {
    fn new(edges: &'a Edges) -> Self {
        let (w, h) = (edges.width as usize, edges.height as usize);
        let mut cell = vec![0u32; w * h];
        let mut index = Vec::with_capacity(edges.num_points());
        for (ci, c) in edges.chains.iter().enumerate() {
            for (pi, p) in c.points.iter().enumerate() {
                let x = (p.x.round() as isize).clamp(0, w as isize - 1) as usize;
                let y = (p.y.round() as isize).clamp(0, h as isize - 1) as usize;
                index.push((ci as u32, pi as u32));
                cell[y * w + x] = index.len() as u32;
            }
        }
        Self { edges, cell, index }
    }

    /// The edge point registered at pixel `(x, y)`, with its `(chain, point)`
    /// indices, if any.
    pub fn at(&self, x: i64, y: i64) -> Option<(usize, usize, &'a EdgePoint)> {
        let (w, h) = (self.edges.width as i64, self.edges.height as i64);
        if x < 0 || y < 0 || x >= w || y >= h {
            return None;
        }
        let c = self.cell[(y * w + x) as usize];
        if c == 0 {
            return None;
        }
        let (ci, pi) = self.index[c as usize - 1];
        let p = &self.edges.chains[ci as usize].points[pi as usize];
        Some((ci as usize, pi as usize, p))
    }

    /// The edge point nearest to `(x, y)` within `max_dist_px` that satisfies
    /// `accept`, with its distance in pixels.
    pub fn nearest_where(
        &self,
        x: f32,
        y: f32,
        max_dist_px: f32,
        accept: impl Fn(&EdgePoint) -> bool,
    ) -> Option<(&'a EdgePoint, f32)> {
        if !(x.is_finite() && y.is_finite() && max_dist_px.is_finite()) || max_dist_px < 0.0 {
            return None;
        }
        let r = max_dist_px.ceil() as i64 + 1;
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        let mut best: Option<(&'a EdgePoint, f32)> = None;
        for yy in cy - r..=cy + r {
            for xx in cx - r..=cx + r {
                if let Some((_, _, p)) = self.at(xx, yy) {
                    let d = (p.x - x).hypot(p.y - y);
                    if d <= max_dist_px && best.is_none_or(|(_, bd)| d < bd) && accept(p) {
                        best = Some((p, d));
                    }
                }
            }
        }
        best
    }

    /// The edge point nearest to `(x, y)` within `max_dist_px`.
    pub fn nearest(&self, x: f32, y: f32, max_dist_px: f32) -> Option<(&'a EdgePoint, f32)> {
        self.nearest_where(x, y, max_dist_px, |_| true)
    }

    /// The nearest edge point within `max_dist_px` whose gradient direction
    /// is within `max_angle_rad` of the direction `(nx, ny)` or of its
    /// opposite (an edge of either polarity along a contour with normal
    /// `(nx, ny)`).
    pub fn nearest_along_normal(
        &self,
        x: f32,
        y: f32,
        nx: f32,
        ny: f32,
        max_dist_px: f32,
        max_angle_rad: f32,
    ) -> Option<(&'a EdgePoint, f32)> {
        let nn = nx.hypot(ny);
        if !(nn.is_finite() && nn > 0.0) {
            return None;
        }
        let cos_min = max_angle_rad.clamp(0.0, std::f32::consts::FRAC_PI_2).cos();
        self.nearest_where(x, y, max_dist_px, |p| {
            let g = p.magnitude();
            g > 0.0 && ((p.gx * nx + p.gy * ny) / (g * nn)).abs() >= cos_min
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Anti-aliased rendering: each pixel is the area fraction (8×8
    /// supersamples) inside `inside`, mixed between `bg` and `fg`.
    fn render(w: u32, h: u32, bg: f32, fg: f32, inside: impl Fn(f32, f32) -> bool) -> GrayImage {
        const S: usize = 8;
        GrayImage::from_fn(w, h, |px, py| {
            let mut n = 0;
            for sy in 0..S {
                for sx in 0..S {
                    let x = px as f32 - 0.5 + (sx as f32 + 0.5) / S as f32;
                    let y = py as f32 - 0.5 + (sy as f32 + 0.5) / S as f32;
                    n += usize::from(inside(x, y));
                }
            }
            let a = n as f32 / (S * S) as f32;
            Luma([(bg + a * (fg - bg)).round().clamp(0.0, 255.0) as u8])
        })
    }

    fn all_points(e: &Edges) -> impl Iterator<Item = &EdgePoint> {
        e.chains.iter().flat_map(|c| c.points.iter())
    }

    fn median(mut v: Vec<f32>) -> f32 {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    }

    #[test]
    fn rectangle_gives_one_closed_chain_on_border() {
        let (x0, y0, x1, y1) = (10.3f32, 12.7f32, 50.6f32, 40.2f32);
        let img = render(64, 56, 40.0, 200.0, |x, y| {
            x >= x0 && x <= x1 && y >= y0 && y <= y1
        });
        let e = canny(&img, &CannyParams::default()).unwrap();
        assert_eq!(
            e.chains.len(),
            1,
            "chains: {:?}",
            e.chains.iter().map(|c| c.len()).collect::<Vec<_>>()
        );
        let c = &e.chains[0];
        assert!(c.closed);
        // Perimeter ≈ 2·(40.3 + 27.5) = 135.6 px; corners are rounded by smoothing.
        assert!(c.len() > 110, "only {} points", c.len());
        let mut errs = Vec::new();
        let mut n_corner = 0;
        for p in &c.points {
            let d = [
                (p.x - x0).abs(),
                (p.x - x1).abs(),
                (p.y - y0).abs(),
                (p.y - y1).abs(),
            ];
            let inside_x = p.x >= x0 - 0.5 && p.x <= x1 + 0.5;
            let inside_y = p.y >= y0 - 0.5 && p.y <= y1 + 0.5;
            let dist = match (inside_x, inside_y) {
                (true, true) => d.iter().copied().fold(f32::INFINITY, f32::min),
                _ => f32::INFINITY,
            };
            // Gaussian smoothing rounds the corners: within 1.5 px (1.5 sigma)
            // of a corner vertex the edge cuts the corner, by up to ~0.7 px.
            let near_corner = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
                .iter()
                .any(|&(cx, cy)| (p.x - cx).hypot(p.y - cy) < 1.5);
            let tol = if near_corner { 0.8 } else { 0.5 };
            assert!(
                dist <= tol,
                "point ({}, {}) is {dist} px from the border",
                p.x,
                p.y
            );
            if near_corner {
                n_corner += 1;
            }
            errs.push(dist);
        }
        assert!(n_corner <= 8, "{n_corner} points near corners");
        assert!(median(errs) < 0.05);
    }

    fn disk_errors(cx: f32, cy: f32, r: f32, noise: f32, seed: u64) -> (Edges, Vec<f32>) {
        let mut img = render(80, 72, 60.0, 190.0, |x, y| (x - cx).hypot(y - cy) <= r);
        if noise > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for p in img.pixels_mut() {
                let n: f32 = (0..4).map(|_| rng.random::<f32>() - 0.5).sum::<f32>() * noise * 1.73;
                p.0[0] = (f32::from(p.0[0]) + n).round().clamp(0.0, 255.0) as u8;
            }
        }
        let e = canny(&img, &CannyParams::default()).unwrap();
        let errs = all_points(&e)
            .map(|p| ((p.x - cx).hypot(p.y - cy) - r).abs())
            .collect();
        (e, errs)
    }

    #[test]
    fn disk_gives_closed_chain_on_circle() {
        let (cx, cy, r) = (38.4, 35.7, 20.3);
        let (e, errs) = disk_errors(cx, cy, r, 0.0, 0);
        assert_eq!(e.chains.len(), 1);
        assert!(e.chains[0].closed);
        assert!(e.chains[0].len() as f32 > 0.9 * 2.0 * std::f32::consts::PI * r);
        let max = errs.iter().copied().fold(0.0, f32::max);
        assert!(max <= 0.3, "max radial error {max}");
        assert!(median(errs) < 0.1);
    }

    #[test]
    fn gradient_points_across_edge_towards_bright() {
        let (cx, cy, r) = (38.4f32, 35.7f32, 20.3f32);
        let (e, _) = disk_errors(cx, cy, r, 0.0, 0);
        for p in all_points(&e) {
            // Disk is bright: gradient points to the centre, along the radius.
            let (rx, ry) = ((cx - p.x) / r, (cy - p.y) / r);
            let cos = (p.gx * rx + p.gy * ry) / (p.magnitude() * rx.hypot(ry));
            assert!(
                cos > 0.97,
                "gradient not radial at ({}, {}): cos {cos}",
                p.x,
                p.y
            );
        }
        // Orientation: bright on the right of the walking direction.
        let c = &e.chains[0];
        for k in 1..c.len() {
            let (a, b) = (c.points[k - 1], c.points[k]);
            let (tx, ty) = (b.x - a.x, b.y - a.y);
            assert!(tx * b.gy - ty * b.gx > 0.0);
        }
    }

    #[test]
    fn noisy_disks_stay_accurate() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for seed in 0..5 {
            let cx = rng.random_range(30.0..50.0);
            let cy = rng.random_range(30.0..42.0);
            let r = rng.random_range(8.0..25.0);
            let (e, errs) = disk_errors(cx, cy, r, 3.0, seed);
            assert!(!errs.is_empty());
            let m = median(errs);
            assert!(m < 0.15, "seed {seed}: median radial error {m}");
            for p in all_points(&e) {
                assert!(p.x.is_finite() && p.y.is_finite() && p.gx.is_finite() && p.gy.is_finite());
            }
        }
    }

    #[test]
    fn t_junction_is_split() {
        // Top: dark; bottom-left: mid; bottom-right: bright. Edges: the
        // horizontal line y = 30.5 and the vertical stem x = 30.5 below it.
        let img = GrayImage::from_fn(61, 61, |x, y| {
            Luma([if y <= 30 {
                30
            } else if x <= 30 {
                120
            } else {
                220
            }])
        });
        let e = canny(&img, &CannyParams::default()).unwrap();
        assert!(e.chains.len() >= 3, "{} chains", e.chains.len());
        // No chain crosses the junction: none has points both left and right
        // of it on the horizontal line.
        for c in &e.chains {
            let left = c.points.iter().any(|p| p.x < 25.0 && p.y < 33.0);
            let right = c.points.iter().any(|p| p.x > 36.0 && p.y < 33.0);
            let stem = c.points.iter().any(|p| p.y > 36.0);
            assert!(
                u8::from(left) + u8::from(right) + u8::from(stem) == 1,
                "chain spans arms"
            );
            assert!(!c.closed);
        }
        // Each arm has a chain ending near the junction.
        let ends: Vec<EdgePoint> = e
            .chains
            .iter()
            .flat_map(|c| [c.points[0], c.points[c.len() - 1]])
            .collect();
        let near = |p: &EdgePoint| (p.x - 30.5).hypot(p.y - 30.5) < 6.0;
        let n_near = ends.iter().filter(|p| near(p)).count();
        assert!(n_near >= 3, "{n_near} chain ends near the junction");
        // The straight arms are accurate away from the junction.
        for p in all_points(&e) {
            if (p.x - 30.5).hypot(p.y - 30.5) > 5.0 && p.x > 3.0 && p.x < 57.0 && p.y < 57.0 {
                let d = if p.y < 33.0 {
                    (p.y - 30.5).abs()
                } else {
                    (p.x - 30.5).abs()
                };
                assert!(d < 0.05, "point ({}, {}) off by {d}", p.x, p.y);
            }
        }
    }

    #[test]
    fn blank_tiny_and_oversized_inputs() {
        let p = CannyParams::default();
        assert!(canny(&GrayImage::from_pixel(50, 40, Luma([128])), &p)
            .unwrap()
            .chains
            .is_empty());
        assert!(canny(&GrayImage::from_pixel(50, 40, Luma([0])), &p)
            .unwrap()
            .chains
            .is_empty());
        let rel = CannyParams::relative(1.0, 0.9, 0.4);
        assert!(canny(&GrayImage::from_pixel(50, 40, Luma([77])), &rel)
            .unwrap()
            .chains
            .is_empty());
        for (w, h) in [(0, 0), (1, 1), (2, 2), (1, 50), (50, 2)] {
            let img = GrayImage::from_fn(w, h, |x, y| Luma([((x * 97 + y * 31) % 256) as u8]));
            let e = canny(&img, &p).unwrap();
            assert!(e.chains.is_empty());
            assert_eq!((e.width, e.height), (w, h));
        }
        let wide = GrayImage::new(MAX_SIDE + 1, 1);
        assert!(matches!(
            canny(&wide, &p),
            Err(EdgeError::ImageTooLarge { .. })
        ));
        let wide_rgb = RgbImage::new(1, MAX_SIDE + 1);
        assert!(matches!(
            canny_rgb(&wide_rgb, &p),
            Err(EdgeError::ImageTooLarge { .. })
        ));
        assert!(check_size(16_384, 4_097).is_err());
        assert!(check_size(16_384, 4_096).is_ok());
        assert!(check_size(MAX_SIDE, 2).is_ok());
    }

    #[test]
    fn invalid_params_are_errors() {
        let img = GrayImage::new(10, 10);
        for p in [
            CannyParams {
                sigma: f32::NAN,
                ..Default::default()
            },
            CannyParams {
                sigma: -1.0,
                ..Default::default()
            },
            CannyParams {
                low: 6.0,
                high: 5.0,
                ..Default::default()
            },
            CannyParams {
                high: f32::INFINITY,
                ..Default::default()
            },
            CannyParams::relative(1.0, 1.5, 0.4),
            CannyParams::relative(1.0, 0.9, 0.0),
        ] {
            assert!(
                matches!(canny(&img, &p), Err(EdgeError::InvalidParams(_))),
                "{p:?}"
            );
        }
    }

    #[test]
    fn random_noise_never_gives_nan_and_chains_are_connected() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let img = GrayImage::from_fn(97, 61, |_, _| Luma([rng.random::<u8>()]));
        for p in [
            CannyParams::default(),
            CannyParams {
                sigma: 0.0,
                ..Default::default()
            },
        ] {
            let e = canny(&img, &p).unwrap();
            assert!(!e.chains.is_empty());
            for c in &e.chains {
                assert!(c.len() >= p.min_chain_points);
                for w in c.points.windows(2) {
                    // 8-connected pixels, sub-pixel offsets ≤ 0.5 each.
                    assert!((w[0].x - w[1].x).abs() <= 2.0 && (w[0].y - w[1].y).abs() <= 2.0);
                }
                for q in &c.points {
                    assert!(
                        q.x.is_finite() && q.y.is_finite() && q.gx.is_finite() && q.gy.is_finite()
                    );
                }
            }
        }
    }

    #[test]
    fn dim_and_low_contrast_edges_are_found() {
        // A dim scene (contrast 25) and a low-contrast one (contrast 15) with noise.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (bg, fg) in [(10.0, 35.0), (120.0, 135.0)] {
            let mut img = render(80, 72, bg, fg, |x, y| (x - 40.2).hypot(y - 35.6) <= 18.0);
            for p in img.pixels_mut() {
                let n = (rng.random::<f32>() - 0.5) * 4.0;
                p.0[0] = (f32::from(p.0[0]) + n).round().clamp(0.0, 255.0) as u8;
            }
            let e = canny(&img, &CannyParams::default()).unwrap();
            let big: Vec<_> = e.chains.iter().filter(|c| c.len() > 20).collect();
            assert_eq!(big.len(), 1, "bg {bg} fg {fg}: {} long chains", big.len());
            assert!(big[0].len() > 100);
        }
    }

    #[test]
    fn relative_thresholds_find_the_disk() {
        let img = render(80, 72, 60.0, 80.0, |x, y| {
            (x - 40.2).hypot(y - 35.6) <= 18.0
        });
        let e = canny(&img, &CannyParams::relative(1.0, 0.95, 0.4)).unwrap();
        assert_eq!(e.chains.len(), 1);
        assert!(e.thresholds_used.1 > RELATIVE_MIN_HIGH);
    }

    #[test]
    fn colour_edges_use_max_channel() {
        // Red vs green of similar luminance-ish: a luminance edge would be weak.
        let img = RgbImage::from_fn(40, 30, |x, _| {
            if x < 20 {
                Rgb([150, 60, 90])
            } else {
                Rgb([60, 120, 90])
            }
        });
        let e = canny_rgb(&img, &CannyParams::default()).unwrap();
        assert_eq!(e.chains.len(), 1);
        for p in all_points(&e) {
            assert!((p.x - 19.5).abs() < 0.05);
        }
    }

    #[test]
    fn edge_map_finds_nearest_with_direction() {
        let (cx, cy, r) = (38.4f32, 35.7f32, 20.3f32);
        let (e, _) = disk_errors(cx, cy, r, 0.0, 0);
        let map = e.edge_map();
        // A point on the circle, normal along +x.
        let (p, d) = map.nearest(cx + r, cy, 1.0).unwrap();
        assert!(d < 0.6 && (p.x - (cx + r)).abs() < 0.3);
        assert!(map
            .nearest_along_normal(cx + r, cy, 1.0, 0.0, 1.0, 0.2)
            .is_some());
        assert!(map
            .nearest_along_normal(cx + r, cy, 0.0, 1.0, 1.0, 0.2)
            .is_none());
        assert!(map.nearest(cx, cy, 3.0).is_none());
        assert!(map.nearest(f32::NAN, cy, 3.0).is_none());
        let field =
            GradientField::from_gray(&render(20, 20, 0.0, 100.0, |x, _| x > 9.5), 1.0).unwrap();
        let g = field.at(9.5, 10.0).unwrap();
        assert!(g[0] > 30.0 && g[1].abs() < 1e-3);
        assert!(field.at(-1.0, 3.0).is_none());
    }

    #[test]
    fn simple_point_table_basics() {
        // Isolated pixel and pure end point: simple only as a formality (we
        // never remove pixels with < 2 neighbours).
        assert!(!SIMPLE[0b0000_0000]);
        // Horizontal line middle (W and E): not simple.
        assert!(!SIMPLE[(1 << 2) | (1 << 6)]);
        // Staircase corner (N and E): simple.
        assert!(SIMPLE[(1 << 0) | (1 << 2)]);
        // Interior pixel: not simple (would make a hole).
        assert!(!SIMPLE[0xff]);
        // Diagonal line (NE and SW): not simple.
        assert!(!SIMPLE[(1 << 1) | (1 << 5)]);
    }
}
