//! Fitted geometric features: straight line segments and ellipses, from edge chains.

use nalgebra::{Matrix3, Vector3};

/// A straight segment fitted by total least squares to a run of edge points.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFeature {
    /// First endpoint (projection of the first supporting point), pixels.
    pub p0: [f64; 2],
    /// Second endpoint (projection of the last supporting point), pixels.
    pub p1: [f64; 2],
    /// Homogeneous line `(a, b, c)` with `a² + b² = 1`, `ax + by + c = 0`.
    pub line: Vector3<f64>,
    /// RMS orthogonal distance of the support from the line, pixels.
    pub residual_px: f64,
    /// Supporting edge points `(chain index, point index)` ranges are not kept;
    /// the points themselves are, for verification.
    pub support: Vec<[f32; 2]>,
}

/// An ellipse fitted to one or more elliptic arcs.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipseFeature {
    /// Centre, pixels.
    pub center: [f64; 2],
    /// Semi-axes `(major, minor)`, pixels, major ≥ minor.
    pub semi_axes: [f64; 2],
    /// Angle of the major axis from the x axis, radians, in (−π/2, π/2].
    pub angle_rad: f64,
    /// Symmetric conic matrix `C` with `xᵀCx = 0` on the ellipse, scaled to unit Frobenius norm.
    pub conic: Matrix3<f64>,
    /// RMS approximate orthogonal distance of the support from the ellipse, pixels.
    pub residual_px: f64,
    /// Angular coverage of the support as seen from the centre, degrees (0–360].
    pub coverage_deg: f64,
    /// Supporting edge points, for verification.
    pub support: Vec<[f32; 2]>,
}

/// All features found in one image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    /// Straight segments.
    pub lines: Vec<LineFeature>,
    /// Ellipses (holes, rims, nut faces seen in perspective).
    pub ellipses: Vec<EllipseFeature>,
}
