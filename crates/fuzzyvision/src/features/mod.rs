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

mod fit;
mod segment;
mod trim;

pub(crate) use fit::sampson_fn;
pub use fit::{
    coverage_deg, fit_ellipse, fit_ellipse_refined, fit_line, refine_ellipse, sampson_stats,
    EllipseFit, LineFit,
};

use image::RgbImage;

use crate::edges::{canny_rgb, CannyParams, EdgeError, Edges};
use crate::geometry::Ellipse;
use fit::finish_ellipse;

/// Errors of the feature stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// The edge stage failed (image too large, bad Canny parameters).
    #[error(transparent)]
    Edges(#[from] EdgeError),
    /// A feature parameter is out of range or not finite.
    #[error("invalid feature parameters: {0}")]
    InvalidParams(String),
}

/// Result type of the feature stage.
pub type Result<T> = std::result::Result<T, FeatureError>;

/// Parameters of [`extract`] / [`extract_from_edges`]. Lengths in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureParams {
    /// Edge detection parameters (used by [`extract`] only).
    pub canny: CannyParams,
    /// Tolerance of the recursive split of chains into a polyline (max
    /// deviation of a chain from its chord), pixels.
    pub split_tolerance_px: f64,
    /// Shortest reported line segment, pixels.
    pub min_line_length_px: f64,
    /// Largest accepted RMS distance of a line's support, pixels.
    pub line_max_rms_px: f64,
    /// Largest accepted RMS Sampson distance of an ellipse's support, pixels.
    pub ellipse_max_rms_px: f64,
    /// Largest accepted Sampson distance of any support point of an ellipse, pixels.
    pub ellipse_max_dev_px: f64,
    /// Smallest accepted semi-minor axis, pixels.
    pub min_semi_axis_px: f64,
    /// Largest accepted semi-major axis, pixels.
    pub max_semi_axis_px: f64,
    /// Smallest accepted ratio minor / major.
    pub min_axis_ratio: f64,
    /// Smallest arc (coverage around its own ellipse) accepted as an elliptic arc, degrees.
    pub min_arc_deg: f64,
    /// Smallest coverage of a reported ellipse (after merging arcs), degrees.
    pub min_ellipse_coverage_deg: f64,
    /// Collinear merge: largest angle between the two lines, degrees.
    pub merge_angle_deg: f64,
    /// Collinear merge: largest distance of either segment's endpoints from the other line, pixels.
    pub merge_offset_px: f64,
    /// Collinear merge: largest gap between the segments along the line, pixels.
    pub merge_gap_px: f64,
    /// Collinear merge of short pieces (straight runs shorter than
    /// `min_line_length_px`, e.g. a contour cut by texture junctions): largest
    /// gap along the line, pixels; 0 disables it. A piece joins a line or
    /// another piece only with both end points within 1 px of its line;
    /// pieces that merge into nothing of at least `min_line_length_px` are
    /// dropped.
    pub merge_piece_gap_px: f64,
    /// Cut line ends bent into a rounded corner against a robust line of
    /// the run (see `features/trim.rs`). On by default (session 8): it
    /// raises textured line recall (0.847 → 0.861 in
    /// `examples/feature_recall -- 50`; plain 0.963 → 0.966) at about
    /// 0.35 ms more per textured image. In `recognition_bench` the random
    /// scenes of 8 seed sets gain (scene1 +1, scene2 +2, scene3 +1
    /// instances, no false detection more); what it loses is scene3's
    /// preset slat3 under the slat5, which without the trim was accepted
    /// only in a wrong pose (stretched along the slat past its end, its
    /// centre still within the bench's 15 px, score 0.457 just over the
    /// acceptance score; with the trim 0.452, lost in conflict resolution):
    /// `examples/trim_ab` separates the model's effect from the scene's.
    pub trim_bent_line_ends: bool,
}

impl Default for FeatureParams {
    fn default() -> Self {
        FeatureParams {
            canny: CannyParams::default(),
            split_tolerance_px: 1.0,
            min_line_length_px: 10.0,
            line_max_rms_px: 0.5,
            ellipse_max_rms_px: 0.2,
            ellipse_max_dev_px: 1.0,
            min_semi_axis_px: 2.0,
            max_semi_axis_px: 1000.0,
            min_axis_ratio: 0.1,
            min_arc_deg: 50.0,
            min_ellipse_coverage_deg: 90.0,
            merge_angle_deg: 1.5,
            merge_offset_px: 1.5,
            merge_gap_px: 80.0,
            merge_piece_gap_px: 6.0,
            trim_bent_line_ends: true,
        }
    }
}

impl FeatureParams {
    /// Checks that every value is finite and in range.
    pub fn validate(&self) -> Result<()> {
        let pos = [
            ("split_tolerance_px", self.split_tolerance_px),
            ("min_line_length_px", self.min_line_length_px),
            ("line_max_rms_px", self.line_max_rms_px),
            ("ellipse_max_rms_px", self.ellipse_max_rms_px),
            ("ellipse_max_dev_px", self.ellipse_max_dev_px),
            ("min_semi_axis_px", self.min_semi_axis_px),
            ("max_semi_axis_px", self.max_semi_axis_px),
            ("merge_offset_px", self.merge_offset_px),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(FeatureError::InvalidParams(format!(
                    "{name} = {v} must be finite and > 0"
                )));
            }
        }
        let ranges = [
            ("min_axis_ratio", self.min_axis_ratio, 0.0, 1.0),
            ("min_arc_deg", self.min_arc_deg, 0.0, 360.0),
            (
                "min_ellipse_coverage_deg",
                self.min_ellipse_coverage_deg,
                0.0,
                360.0,
            ),
            ("merge_angle_deg", self.merge_angle_deg, 0.0, 90.0),
            ("merge_gap_px", self.merge_gap_px, 0.0, f64::MAX),
            ("merge_piece_gap_px", self.merge_piece_gap_px, 0.0, f64::MAX),
        ];
        for (name, v, lo, hi) in ranges {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(FeatureError::InvalidParams(format!(
                    "{name} = {v} must be in [{lo}, {hi}]"
                )));
            }
        }
        if self.max_semi_axis_px < self.min_semi_axis_px {
            return Err(FeatureError::InvalidParams(
                "max_semi_axis_px < min_semi_axis_px".into(),
            ));
        }
        Ok(())
    }
}

impl LineFeature {
    /// Length between the endpoints, pixels.
    pub fn length_px(&self) -> f64 {
        (self.p1[0] - self.p0[0]).hypot(self.p1[1] - self.p0[1])
    }

    /// Angle of the direction p0 → p1 from the x axis (towards y, down), radians in (−π, π].
    pub fn angle_rad(&self) -> f64 {
        (self.p1[1] - self.p0[1]).atan2(self.p1[0] - self.p0[0])
    }

    fn from_fit(fit: &LineFit, support: Vec<[f32; 2]>) -> LineFeature {
        let [p0, p1] = fit.endpoints();
        LineFeature {
            p0,
            p1,
            line: fit.line,
            residual_px: fit.rms_px,
            support,
        }
    }
}

impl EllipseFeature {
    /// The ellipse in centre–axes–angle form.
    pub fn ellipse(&self) -> Ellipse {
        Ellipse {
            center: self.center,
            semi_axes: self.semi_axes,
            angle_rad: self.angle_rad,
        }
    }

    fn from_fit(fit: &EllipseFit, coverage: f64, support: Vec<[f32; 2]>) -> EllipseFeature {
        EllipseFeature {
            center: fit.ellipse.center,
            semi_axes: fit.ellipse.semi_axes,
            angle_rad: fit.ellipse.angle_rad,
            conic: fit.conic,
            residual_px: fit.rms_px,
            coverage_deg: coverage,
            support,
        }
    }
}

/// Edges (Canny on the colour image) and the features extracted from them.
///
/// ```
/// # fn main() -> fuzzyvision::features::Result<()> {
/// use fuzzyvision::features::{extract, FeatureParams};
/// // A dark disc (radius 20 px) on a bright background.
/// let img = image::RgbImage::from_fn(80, 80, |x, y| {
///     let d = ((x as f64 - 40.0).powi(2) + (y as f64 - 38.0).powi(2)).sqrt();
///     if d < 20.0 { image::Rgb([40, 40, 40]) } else { image::Rgb([220, 220, 220]) }
/// });
/// let (_edges, features) = extract(&img, &FeatureParams::default())?;
/// assert_eq!(features.ellipses.len(), 1);
/// assert!((features.ellipses[0].center[0] - 40.0).abs() < 0.3);
/// # Ok(()) }
/// ```
pub fn extract(image: &RgbImage, params: &FeatureParams) -> Result<(Edges, Features)> {
    params.validate()?;
    let edges = canny_rgb(image, &params.canny)?;
    let features = extract_from_edges(&edges, params)?;
    Ok((edges, features))
}

/// Features of already detected edge chains: splits every chain into straight
/// segments and elliptic arcs, merges arcs of one ellipse and collinear
/// segments (both cut by occlusion), and refits the merged features.
pub fn extract_from_edges(edges: &Edges, params: &FeatureParams) -> Result<Features> {
    params.validate()?;
    // Room for the usual count up front (textured scenes give about three
    // line candidates per chain): no copies of a growing candidate list.
    let mut lines = Vec::with_capacity(3 * edges.chains.len());
    let mut arcs = Vec::new();
    // The line candidates' supports, in one buffer (room for every chain
    // point and half as many again for merged lines' unions).
    let mut store: Vec<[f64; 2]> =
        Vec::with_capacity(edges.chains.iter().map(|c| c.points.len()).sum::<usize>() * 3 / 2);
    let mut pts: Vec<[f64; 2]> = Vec::new();
    let mut scratch = segment::Scratch::default();
    for chain in &edges.chains {
        if chain.points.len() < segment::MIN_PIECE_POINTS {
            continue; // too short for any feature
        }
        pts.clear();
        pts.extend(
            chain
                .points
                .iter()
                .filter(|p| p.x.is_finite() && p.y.is_finite())
                .map(|p| [f64::from(p.x), f64::from(p.y)]),
        );
        if pts.len() < segment::MIN_CHAIN_POINTS {
            // At most a short piece, for the collinear merge.
            if params.merge_piece_gap_px > 0.0 {
                lines.extend(segment::short_chain_piece(&pts, params, &mut store));
            }
            continue;
        }
        segment::split_chain(
            &pts,
            chain.closed,
            params,
            &mut scratch,
            &mut lines,
            &mut store,
            &mut arcs,
        );
    }
    let arcs = segment::merge_arcs(arcs, params);
    let mut lines = segment::merge_lines(lines, &mut store, params);
    // Pieces that merged into no line are dropped. Lines that pieces made
    // (cut at texture junctions, ≥ `min_line_length_px` only once merged)
    // had no collinear partner across a larger gap during the first pass:
    // a second pass lets them merge as lines.
    lines.retain(|l| l.fit.length_px() >= params.min_line_length_px);
    if params.merge_piece_gap_px > 0.0 {
        lines = segment::merge_lines(lines, &mut store, params);
    }
    let mut features = Features {
        lines: lines
            .into_iter()
            .map(|l| LineFeature::from_fit(&l.fit, to_f32(l.support(&store))))
            .collect(),
        ellipses: arcs
            .into_iter()
            .filter(|a| a.coverage >= params.min_ellipse_coverage_deg)
            .map(|a| {
                // Partial arcs: remove the direct fit's bias by geometric refinement.
                let fit = if a.coverage < 300.0 {
                    // On at most 96 evenly spaced support points (bounded cost).
                    let step = a.pts.len().div_ceil(96);
                    let sub: Vec<[f64; 2]> = a.pts.iter().step_by(step).copied().collect();
                    match refine_ellipse(&a.fit.ellipse, &sub, 8) {
                        Some(r) => match finish_ellipse(r.conic, &a.pts) {
                            Some(full) if full.rms_px <= a.fit.rms_px => full,
                            _ => a.fit,
                        },
                        None => a.fit,
                    }
                } else {
                    a.fit
                };
                let coverage = coverage_deg(&fit.ellipse, &a.pts, segment::max_gap_deg(&fit));
                EllipseFeature::from_fit(&fit, coverage, to_f32(&a.pts))
            })
            .collect(),
    };
    features
        .lines
        .sort_by(|a, b| b.length_px().total_cmp(&a.length_px()));
    features
        .ellipses
        .sort_by_key(|e| std::cmp::Reverse(e.support.len()));
    Ok(features)
}

fn to_f32(pts: &[[f64; 2]]) -> Vec<[f32; 2]> {
    pts.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Renders a grey image by 4×4 supersampling of `shade(x, y)` (pixel centres at integers).
    fn render(w: u32, h: u32, shade: impl Fn(f64, f64) -> f64) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let mut s = 0.0;
            for i in 0..4 {
                for j in 0..4 {
                    let (dx, dy) = ((i as f64 + 0.5) / 4.0 - 0.5, (j as f64 + 0.5) / 4.0 - 0.5);
                    s += shade(x as f64 + dx, y as f64 + dy);
                }
            }
            let v = (s / 16.0).round().clamp(0.0, 255.0) as u8;
            image::Rgb([v, v, v])
        })
    }

    fn in_ellipse(e: &Ellipse, x: f64, y: f64) -> bool {
        let (s, c) = e.angle_rad.sin_cos();
        let (dx, dy) = (x - e.center[0], y - e.center[1]);
        let u = (c * dx + s * dy) / e.semi_axes[0];
        let v = (-s * dx + c * dy) / e.semi_axes[1];
        u * u + v * v <= 1.0
    }

    #[test]
    fn whole_ellipse_is_found_accurately() {
        let e = Ellipse::new([60.3, 47.8], 25.0, 14.0, 0.5).unwrap();
        let img = render(
            120,
            100,
            |x, y| if in_ellipse(&e, x, y) { 60.0 } else { 200.0 },
        );
        let (_, f) = extract(&img, &FeatureParams::default()).unwrap();
        assert_eq!(f.ellipses.len(), 1, "{:?}", f.ellipses);
        let g = &f.ellipses[0];
        assert!(
            (g.center[0] - 60.3).abs() < 0.1 && (g.center[1] - 47.8).abs() < 0.1,
            "{g:?}"
        );
        assert!((g.semi_axes[0] - 25.0).abs() < 0.3 && (g.semi_axes[1] - 14.0).abs() < 0.3);
        assert!(g.coverage_deg > 300.0);
        assert!(f.lines.is_empty(), "{:?}", f.lines);
        assert!(!g.support.is_empty());
    }

    #[test]
    fn rectangle_gives_four_accurate_lines() {
        let th = 0.2f64;
        let (s, c) = th.sin_cos();
        let inside = |x: f64, y: f64| {
            let (dx, dy) = (x - 80.0, y - 60.0);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            u.abs() < 45.0 && v.abs() < 25.0
        };
        let img = render(160, 120, |x, y| if inside(x, y) { 190.0 } else { 50.0 });
        let (_, f) = extract(&img, &FeatureParams::default()).unwrap();
        assert_eq!(
            f.lines.len(),
            4,
            "{:?}",
            f.lines.iter().map(|l| (l.p0, l.p1)).collect::<Vec<_>>()
        );
        for l in &f.lines {
            // Directions are θ or θ + 90° (mod 180°).
            let a = l.angle_rad().rem_euclid(std::f64::consts::FRAC_PI_2);
            let err = (a - th)
                .abs()
                .min(std::f64::consts::FRAC_PI_2 - (a - th).abs());
            assert!(err.to_degrees() < 0.2, "angle error {}", err.to_degrees());
            assert!(l.residual_px < 0.2);
        }
        assert!(f.ellipses.is_empty());
    }

    #[test]
    fn short_sides_between_rounded_corners_stay_lines() {
        // Slat-like rounded rectangles: corner radius 9 px, so the short
        // sides are 18 px straight between two quarter circles (a corner and
        // the side fit one elongated ellipse within tolerance), at several
        // rotations and sub-pixel positions.
        let (hx, hy, r) = (60.0, 18.0, 9.0);
        let mut missed = Vec::new();
        for k in 0..12 {
            let th = 0.13 * k as f64;
            let (s, c) = th.sin_cos();
            let (cx, cy) = (100.0 + 0.37 * k as f64, 70.0 + 0.21 * k as f64);
            let inside = |x: f64, y: f64| {
                let (dx, dy) = (x - cx, y - cy);
                let (u, v) = ((c * dx + s * dy).abs(), (-s * dx + c * dy).abs());
                let (qx, qy) = ((u - (hx - r)).max(0.0), (v - (hy - r)).max(0.0));
                u <= hx && v <= hy && qx.hypot(qy) <= r
            };
            let img = render(200, 150, |x, y| if inside(x, y) { 200.0 } else { 60.0 });
            let (_, f) = extract(&img, &FeatureParams::default()).unwrap();
            // Short sides: direction θ + 90°, within 0.5°, at least 12 px.
            let want = (th + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI);
            let n = f
                .lines
                .iter()
                .filter(|l| {
                    let a = l.angle_rad().rem_euclid(std::f64::consts::PI);
                    let err = (a - want)
                        .abs()
                        .min(std::f64::consts::PI - (a - want).abs());
                    l.length_px() > 12.0 && l.length_px() < 30.0 && err.to_degrees() < 0.5
                })
                .count();
            if n != 2 {
                missed.push((k, n));
            }
        }
        assert!(
            missed.is_empty(),
            "(rotation, short sides found): {missed:?}"
        );
    }

    #[test]
    fn occluded_circle_arcs_merge_and_cut_line_merges() {
        // A bright disc on a mid background, crossed by a dark vertical bar in
        // front of it; a long horizontal edge (step below y = 95) is also cut by the bar.
        let e = Ellipse::new([70.0, 50.0], 22.0, 22.0, 0.0).unwrap();
        let img = render(150, 130, |x, y| {
            if (x - 72.0).abs() < 6.0 {
                20.0
            } else if in_ellipse(&e, x, y) {
                230.0
            } else if y > 95.0 {
                170.0
            } else {
                110.0
            }
        });
        let (_, f) = extract(&img, &FeatureParams::default()).unwrap();
        let big: Vec<_> = f
            .ellipses
            .iter()
            .filter(|g| g.semi_axes[0] > 15.0)
            .collect();
        assert_eq!(big.len(), 1, "{:?}", f.ellipses);
        let g = big[0];
        assert!(
            (g.center[0] - 70.0).abs() < 0.3 && (g.center[1] - 50.0).abs() < 0.3,
            "{g:?}"
        );
        assert!(
            g.coverage_deg > 250.0,
            "{} {:?}",
            g.coverage_deg,
            f.ellipses
                .iter()
                .map(|g| (g.center, g.semi_axes, g.coverage_deg, g.support.len()))
                .collect::<Vec<_>>()
        );
        // The horizontal step at y = 95 is one merged line spanning the bar.
        let horiz: Vec<_> = f
            .lines
            .iter()
            .filter(|l| ((l.p0[1] + l.p1[1]) / 2.0 - 95.0).abs() < 1.0)
            .collect();
        assert_eq!(
            horiz.len(),
            1,
            "{:?}",
            horiz.iter().map(|l| (l.p0, l.p1)).collect::<Vec<_>>()
        );
        assert!(horiz[0].length_px() > 130.0, "{}", horiz[0].length_px());
    }

    /// Renders a colour image by 4×4 supersampling of `colour(x, y)`.
    fn render_rgb(w: u32, h: u32, colour: impl Fn(f64, f64) -> [f64; 3]) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let mut s = [0.0; 3];
            for i in 0..4 {
                for j in 0..4 {
                    let (dx, dy) = ((i as f64 + 0.5) / 4.0 - 0.5, (j as f64 + 0.5) / 4.0 - 0.5);
                    let c = colour(x as f64 + dx, y as f64 + dy);
                    for k in 0..3 {
                        s[k] += c[k];
                    }
                }
            }
            image::Rgb(s.map(|v| (v / 16.0).round().clamp(0.0, 255.0) as u8))
        })
    }

    #[test]
    fn contour_cut_by_texture_into_short_pieces_is_one_line() {
        // A green part below a slightly tilted edge; above it a light table
        // with dark green bars (2 px wide, every 9 px) that abut the edge, as
        // in the clutter background: the bars' edges meet the contour every
        // 9 px and cut it into pieces shorter than a line.
        let (y0, slope) = (50.3, 0.04);
        let img = render_rgb(240, 100, |x, y| {
            let e = y0 + slope * x;
            if y > e {
                [70.0, 150.0, 80.0]
            } else if y > 20.0 && x > 10.0 && x < 230.0 && (x - 10.0).rem_euclid(9.0) < 2.0 {
                [85.0, 135.0, 95.0]
            } else {
                [200.0, 200.0, 190.0]
            }
        });
        let p = FeatureParams::default();
        let (edges, f) = extract(&img, &p).unwrap();
        // The contour really is in short pieces.
        let on = |x: f32, y: f32| (f64::from(y) - (y0 + slope * f64::from(x))).abs() < 1.0;
        let longest = edges
            .chains
            .iter()
            .map(|c| c.points.iter().filter(|q| on(q.x, q.y)).count())
            .max()
            .unwrap_or(0);
        assert!(
            longest < 40,
            "longest chain on the contour: {longest} points"
        );
        let want = slope.atan();
        let hits: Vec<_> = f
            .lines
            .iter()
            .filter(|l| {
                let d = |q: [f64; 2]| (q[1] - (y0 + slope * q[0])).abs();
                let a = l.angle_rad().rem_euclid(std::f64::consts::PI);
                let err = (a - want)
                    .abs()
                    .min(std::f64::consts::PI - (a - want).abs());
                d(l.p0) < 1.0 && d(l.p1) < 1.0 && err.to_degrees() < 0.5
            })
            .map(|l| l.length_px())
            .collect();
        assert!(
            hits.iter().any(|&len| len > 180.0),
            "lines on the contour: {hits:?}"
        );
    }

    #[test]
    fn short_junk_pieces_give_no_lines() {
        // Dense short dashes (3–6 px, 2.4 px thick) at random angles and
        // places: their sides are short pieces, none is a line, and no merge
        // of pieces of different dashes makes one.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut centres: Vec<[f64; 2]> = Vec::new();
        let mut dashes: Vec<([f64; 2], [f64; 2])> = Vec::new();
        for _ in 0..400 {
            let c = [rng.random_range(8.0..192.0), rng.random_range(8.0..152.0)];
            // Apart, so that no two dashes touch.
            if centres
                .iter()
                .any(|d| (d[0] - c[0]).hypot(d[1] - c[1]) < 11.0)
            {
                continue;
            }
            centres.push(c);
            let a: f64 = rng.random_range(0.0..std::f64::consts::PI);
            let half = rng.random_range(1.5..3.0);
            let (dx, dy) = (half * a.cos(), half * a.sin());
            dashes.push(([c[0] - dx, c[1] - dy], [c[0] + dx, c[1] + dy]));
        }
        assert!(dashes.len() > 100);
        let img = render_rgb(200, 160, |x, y| {
            let near = dashes.iter().any(|(a, b)| {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let t = (((x - a[0]) * dx + (y - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
                (x - a[0] - t * dx).hypot(y - a[1] - t * dy) < 1.2
            });
            if near {
                [60.0, 60.0, 150.0]
            } else {
                [210.0, 205.0, 195.0]
            }
        });
        let (_, f) = extract(&img, &FeatureParams::default()).unwrap();
        assert!(
            f.lines.is_empty(),
            "{:?}",
            f.lines.iter().map(|l| (l.p0, l.p1)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn blank_and_tiny_images_are_empty() {
        let p = FeatureParams::default();
        for (w, h) in [(1, 1), (2, 5), (64, 48)] {
            let img = RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
            let (_, f) = extract(&img, &p).unwrap();
            assert!(f.lines.is_empty() && f.ellipses.is_empty());
        }
        let img = RgbImage::new(0, 0);
        assert!(extract(&img, &p).is_ok());
    }

    #[test]
    fn bad_params_are_errors() {
        let img = RgbImage::new(8, 8);
        let p = FeatureParams {
            split_tolerance_px: f64::NAN,
            ..FeatureParams::default()
        };
        assert!(matches!(
            extract(&img, &p),
            Err(FeatureError::InvalidParams(_))
        ));
        let p = FeatureParams {
            min_arc_deg: 400.0,
            ..FeatureParams::default()
        };
        assert!(extract(&img, &p).is_err());
    }
}
