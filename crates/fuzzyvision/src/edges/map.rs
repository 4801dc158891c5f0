//! Verification helpers: per-pixel edge-point lookup and dense gradient field.

use image::{GrayImage, RgbImage};

use super::detect::Planes;
use super::{check_sigma, check_size, gray_planes, rgb_planes, EdgePoint, Edges, Result};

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
        Ok(Self::from_planes(&gray_planes(image, sigma)))
    }

    /// Max-channel colour gradient of an RGB image smoothed with `sigma`.
    pub fn from_rgb(image: &RgbImage, sigma: f32) -> Result<Self> {
        check_sigma(sigma)?;
        check_size(image.width(), image.height())?;
        Ok(Self::from_planes(&rgb_planes(image, sigma)))
    }

    fn from_planes(planes: &Planes) -> Self {
        let (w, h) = (planes.w, planes.h);
        let n = w * h;
        let (mut gx, mut gy, mut mag) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        if w >= 2 && h >= 2 {
            for y in 0..h {
                for x in 0..w {
                    let (a, b, m) = planes.grad_at(x, y);
                    let i = y * w + x;
                    (gx[i], gy[i], mag[i]) = (a, b, m);
                }
            }
        }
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
        if w == 0 || h == 0 || !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32)
        {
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
    pub(super) fn new(edges: &'a Edges) -> Self {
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
        let (w, h) = (i64::from(self.edges.width), i64::from(self.edges.height));
        let r = (max_dist_px.min(1e6).ceil() as i64) + 1;
        let (cx, cy) = (
            x.round().clamp(-1e9, 1e9) as i64,
            y.round().clamp(-1e9, 1e9) as i64,
        );
        let (x_lo, x_hi) = ((cx - r).max(0), (cx + r).min(w - 1));
        let (y_lo, y_hi) = ((cy - r).max(0), (cy + r).min(h - 1));
        let mut best: Option<(&'a EdgePoint, f32)> = None;
        for yy in y_lo..=y_hi {
            for xx in x_lo..=x_hi {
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
