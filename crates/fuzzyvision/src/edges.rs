//! Canny edge detection producing linked, sub-pixel edge chains.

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

/// An ordered run of edge points along a contour, split at junctions.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EdgeChain {
    /// Points in walking order; neighbours are 8-connected in the pixel grid.
    pub points: Vec<EdgePoint>,
    /// True when the last point is adjacent to the first.
    pub closed: bool,
}
