//! The robot side of the complete run: an uncalibrated scene-camera-to-table mapping, stacking order from occlusion evidence, target choice.
//!
//! Nothing here needs a calibrated camera:
//!
//! * [`TableMapping`] — the robot touches a few reference points with its
//!   tool tip (known positions in its own table frame) while the scene camera
//!   observes them. A plane homography `table_from_image` is estimated by
//!   DLT ([`Homography::from_points`]) for every height at which at least four
//!   points were touched. With two heights the mapping is exact for any
//!   height (the classic *two-plane* method: the pixel's viewing ray meets
//!   both planes, and a straight line through the two points reaches every
//!   height), which corrects the parallax of detections on the parts' top
//!   faces; with one height it maps every pixel to that plane and the
//!   parallax error remains (reported by [`TableMapping::residuals_mm`] on
//!   held-out points).
//! * [`above_relations`] — which recognised part lies on which: where two
//!   recognised outlines overlap, the part on top shows its own outline
//!   inside the other's area as image edges; the part below does not.
//! * [`choose_target`] — the stated target rule: a *graspable* instance (no
//!   other recognised part lies on it) of the requested part, best
//!   verification score first.
//! * [`HandEye`], [`clip_image`], [`isolate_target`], [`register_outline`]
//!   — the hand camera's side: where the gripper frame appears in the hand
//!   image (learned from the training images), where the target's outline
//!   really sits there, and the target alone (everything else painted as
//!   table) for the fine-positioning controller, trained on the part alone.
//!
//! Units: pixels (x right, y down, origin at the top-left pixel's centre);
//! table millimetres (the robot's frame, z up, the table at z = 0); angles in
//! degrees.

use serde::{Deserialize, Serialize};

use crate::edges::Edges;
use crate::geometry::Homography;

/// Errors of the robot-side computations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// Fewer than four reference points at any single height.
    #[error("too few reference points: a plane mapping needs at least 4 touched points at one height, the most at any height is {found}")]
    TooFewPoints {
        /// The largest number of points found at one height.
        found: usize,
    },
    /// The reference points do not determine a homography (e.g. collinear).
    #[error(
        "the reference points do not determine a mapping (collinear or repeated points?): {0}"
    )]
    Degenerate(String),
    /// NaN or infinity in the input.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// A pixel whose viewing ray does not meet the table planes (at the horizon).
    #[error("pixel ({0:.1}, {1:.1}) does not map to the table")]
    OffTable(f64, f64),
}

/// Result of the robot-side computations.
pub type Result<T> = std::result::Result<T, RobotError>;

/// One touched reference point: where the robot put its tool tip (table
/// frame, mm) and where the scene camera saw it (pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Touch {
    /// Observed image position of the tool tip, pixels.
    pub image_px: [f64; 2],
    /// Commanded tool-tip position in the robot's table frame, mm.
    pub table_mm: [f64; 3],
}

/// The mapping of one horizontal plane `z = z_mm`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlaneMapping {
    /// Height of the plane above the table, mm.
    pub z_mm: f64,
    /// Homography table plane (x_mm, y_mm, 1) ← pixel.
    pub table_from_image: Homography,
    /// Reference points it was fitted on.
    pub points: usize,
    /// RMS fitting residual on those points, mm.
    pub fit_rms_mm: f64,
}

/// Scene-camera-to-table mapping without camera calibration: one plane
/// homography per touched height (one or two planes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableMapping {
    planes: Vec<PlaneMapping>,
}

/// Two touched heights closer than this are the same plane, mm.
const SAME_HEIGHT_MM: f64 = 0.01;

/// Summary of distances (errors), mm.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Number of points.
    pub n: usize,
    /// Root mean square, mm.
    pub rms_mm: f64,
    /// Largest, mm.
    pub max_mm: f64,
}

impl ErrorStats {
    /// The statistics of a list of distances (all zero for an empty list).
    pub fn of(distances_mm: &[f64]) -> ErrorStats {
        if distances_mm.is_empty() {
            return ErrorStats::default();
        }
        let n = distances_mm.len();
        ErrorStats {
            n,
            rms_mm: (distances_mm.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt(),
            max_mm: distances_mm.iter().cloned().fold(0.0, f64::max),
        }
    }
}

impl TableMapping {
    /// Fits the mapping: points are grouped by height; every height with at
    /// least four points gets a homography (DLT). The lowest and the highest
    /// such planes are kept.
    pub fn fit(touches: &[Touch]) -> Result<TableMapping> {
        for t in touches {
            if !(t.image_px.iter().all(|v| v.is_finite())
                && t.table_mm.iter().all(|v| v.is_finite()))
            {
                return Err(RobotError::NonFinite("reference point"));
            }
        }
        let mut groups: Vec<(f64, Vec<Touch>)> = Vec::new();
        for t in touches {
            match groups
                .iter_mut()
                .find(|(z, _)| (z - t.table_mm[2]).abs() < SAME_HEIGHT_MM)
            {
                Some((_, g)) => g.push(*t),
                None => groups.push((t.table_mm[2], vec![*t])),
            }
        }
        let found = groups.iter().map(|(_, g)| g.len()).max().unwrap_or(0);
        let mut usable: Vec<(f64, Vec<Touch>)> =
            groups.into_iter().filter(|(_, g)| g.len() >= 4).collect();
        if usable.is_empty() {
            return Err(RobotError::TooFewPoints { found });
        }
        usable.sort_by(|a, b| a.0.total_cmp(&b.0));
        if usable.len() > 2 {
            let last = usable.pop().expect("non-empty");
            usable.truncate(1);
            usable.push(last);
        }
        let mut planes = Vec::with_capacity(usable.len());
        for (z, g) in usable {
            let src: Vec<[f64; 2]> = g.iter().map(|t| t.image_px).collect();
            let dst: Vec<[f64; 2]> = g.iter().map(|t| [t.table_mm[0], t.table_mm[1]]).collect();
            let h = Homography::from_points(&src, &dst)
                .map_err(|e| RobotError::Degenerate(e.to_string()))?;
            let res: Vec<f64> = src
                .iter()
                .zip(&dst)
                .map(|(s, d)| {
                    h.apply_xy(*s)
                        .map(|p| (p[0] - d[0]).hypot(p[1] - d[1]))
                        .unwrap_or(f64::INFINITY)
                })
                .collect();
            if res.iter().any(|r| !r.is_finite()) {
                return Err(RobotError::Degenerate(
                    "a reference point maps to infinity".into(),
                ));
            }
            planes.push(PlaneMapping {
                z_mm: z,
                table_from_image: h,
                points: g.len(),
                fit_rms_mm: ErrorStats::of(&res).rms_mm,
            });
        }
        Ok(TableMapping { planes })
    }

    /// The fitted planes, lowest first (one or two).
    pub fn planes(&self) -> &[PlaneMapping] {
        &self.planes
    }

    /// Whether the mapping corrects for height (two planes were touched).
    pub fn corrects_height(&self) -> bool {
        self.planes.len() >= 2
    }

    /// The table position (mm) of the point at height `z_mm` seen at pixel
    /// `image_px`. With two planes this follows the pixel's viewing ray; with
    /// one plane it is that plane's mapping (ignoring `z_mm`).
    pub fn table_point(&self, image_px: [f64; 2], z_mm: f64) -> Result<[f64; 2]> {
        if !(image_px.iter().all(|v| v.is_finite()) && z_mm.is_finite()) {
            return Err(RobotError::NonFinite("pixel or height"));
        }
        let off = || RobotError::OffTable(image_px[0], image_px[1]);
        let lo = &self.planes[0];
        let a = lo.table_from_image.apply_xy(image_px).ok_or_else(off)?;
        let Some(hi) = self.planes.get(1) else {
            return Ok(a);
        };
        let b = hi.table_from_image.apply_xy(image_px).ok_or_else(off)?;
        let t = (z_mm - lo.z_mm) / (hi.z_mm - lo.z_mm);
        let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
        if p.iter().all(|v| v.is_finite()) {
            Ok(p)
        } else {
            Err(off())
        }
    }

    /// The table pose (x mm, y mm, angle degrees counter-clockwise from
    /// above) of a part seen at `center_px` with its axis at `angle_deg` in
    /// the image (from x towards y, i.e. clockwise on screen), whose top face
    /// is at `z_mm`.
    pub fn table_pose(&self, center_px: [f64; 2], angle_deg: f64, z_mm: f64) -> Result<[f64; 3]> {
        if !angle_deg.is_finite() {
            return Err(RobotError::NonFinite("angle"));
        }
        const STEP_PX: f64 = 10.0;
        let (s, c) = angle_deg.to_radians().sin_cos();
        let p0 = self.table_point(center_px, z_mm)?;
        let fwd = self.table_point(
            [center_px[0] + STEP_PX * c, center_px[1] + STEP_PX * s],
            z_mm,
        )?;
        let back = self.table_point(
            [center_px[0] - STEP_PX * c, center_px[1] - STEP_PX * s],
            z_mm,
        )?;
        let angle = (fwd[1] - back[1]).atan2(fwd[0] - back[0]).to_degrees();
        Ok([p0[0], p0[1], angle])
    }

    /// Distances (mm, in the table plane) between where the mapping puts
    /// each point's pixel at the point's height and where it really is.
    pub fn residuals_mm(&self, touches: &[Touch]) -> Result<Vec<f64>> {
        touches
            .iter()
            .map(|t| {
                let p = self.table_point(t.image_px, t.table_mm[2])?;
                Ok((p[0] - t.table_mm[0]).hypot(p[1] - t.table_mm[1]))
            })
            .collect()
    }
}

/// A recognised part instance as the robot needs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeenPart {
    /// Part name.
    pub part: String,
    /// Centre (grasp point) in the image, pixels.
    pub center_px: [f64; 2],
    /// Axis angle in the image, degrees from x towards y.
    pub angle_deg: f64,
    /// Outline polygon in the image, pixels.
    pub outline_px: Vec<[f64; 2]>,
    /// Verification score (higher is better).
    pub score: f64,
}

/// A binary edge mask, slightly dilated, for edge-support tests.
#[derive(Debug, Clone)]
pub struct EdgeMask {
    width: usize,
    height: usize,
    bits: Vec<bool>,
}

impl EdgeMask {
    /// The mask of all edge points of `edges`, dilated by one pixel (3 × 3).
    pub fn from_edges(edges: &Edges) -> EdgeMask {
        let (w, h) = (edges.width as usize, edges.height as usize);
        let mut bits = vec![false; w * h];
        for c in &edges.chains {
            for p in &c.points {
                let (x, y) = (p.x.round() as i64, p.y.round() as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                            bits[yy as usize * w + xx as usize] = true;
                        }
                    }
                }
            }
        }
        EdgeMask {
            width: w,
            height: h,
            bits,
        }
    }

    /// Whether there is an edge at (or next to) the pixel nearest to `p`.
    pub fn at(&self, p: [f64; 2]) -> bool {
        let (x, y) = (p[0].round(), p[1].round());
        if !(x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height) {
            return false;
        }
        self.bits[y as usize * self.width + x as usize]
    }
}

/// "`upper` lies on `lower`", with the evidence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Above {
    /// Index of the part on top.
    pub upper: usize,
    /// Index of the part below.
    pub lower: usize,
    /// Fraction of the upper part's outline inside the lower part's area that
    /// is supported by edges.
    pub upper_support: f64,
    /// The same for the lower part's outline inside the upper part's area
    /// (`NaN`-free: 0 when none of it lies there).
    pub lower_support: f64,
}

fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn distance_to_boundary(poly: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = poly.len();
    let mut best = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy);
        best = best.min(d);
    }
    best
}

/// Points along a closed polygon, about `step_px` apart.
fn boundary_samples(poly: &[[f64; 2]], step_px: f64) -> Vec<[f64; 2]> {
    let n = poly.len();
    let mut out = Vec::new();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let k = (len / step_px).ceil().max(1.0) as usize;
        for s in 0..k {
            let t = s as f64 / k as f64;
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// Samples of `a`'s outline that lie well inside `b`'s outline (more than
/// `margin_px` from its boundary), and how many of them have edge support.
fn support_inside(
    a: &[[f64; 2]],
    b: &[[f64; 2]],
    mask: &EdgeMask,
    margin_px: f64,
) -> (usize, usize) {
    let (mut n, mut s) = (0, 0);
    for p in boundary_samples(a, 1.0) {
        if inside(b, p) && distance_to_boundary(b, p) > margin_px {
            n += 1;
            if mask.at(p) {
                s += 1;
            }
        }
    }
    (n, s)
}

/// Minimum number of outline samples inside the other part needed to decide.
const MIN_SAMPLES: usize = 8;
/// Margin from the other part's boundary, pixels.
const MARGIN_PX: f64 = 3.0;
/// Required support difference between the two outlines.
const MIN_SUPPORT_GAP: f64 = 0.2;

/// Which recognised parts lie on which, from the occlusion evidence in the
/// edges: for every pair whose outlines overlap, the fractions of each
/// outline running through the other's area that are supported by edges;
/// the part whose outline is clearly better supported there lies on top.
/// Pairs without enough evidence are left out.
pub fn above_relations(parts: &[SeenPart], mask: &EdgeMask) -> Vec<Above> {
    let mut out = Vec::new();
    for i in 0..parts.len() {
        for j in (i + 1)..parts.len() {
            let (a, b) = (&parts[i].outline_px, &parts[j].outline_px);
            if a.len() < 3 || b.len() < 3 {
                continue;
            }
            let (na, sa) = support_inside(a, b, mask, MARGIN_PX);
            let (nb, sb) = support_inside(b, a, mask, MARGIN_PX);
            if na < MIN_SAMPLES && nb < MIN_SAMPLES {
                continue;
            }
            let fa = if na >= MIN_SAMPLES {
                sa as f64 / na as f64
            } else {
                0.0
            };
            let fb = if nb >= MIN_SAMPLES {
                sb as f64 / nb as f64
            } else {
                0.0
            };
            // One outline inside the other only: compare against one half.
            let (ra, rb) = match (na >= MIN_SAMPLES, nb >= MIN_SAMPLES) {
                (true, true) => (fa, fb),
                (true, false) => (fa, 0.5),
                _ => (0.5, fb),
            };
            if ra - rb > MIN_SUPPORT_GAP {
                out.push(Above {
                    upper: i,
                    lower: j,
                    upper_support: fa,
                    lower_support: fb,
                });
            } else if rb - ra > MIN_SUPPORT_GAP {
                out.push(Above {
                    upper: j,
                    lower: i,
                    upper_support: fb,
                    lower_support: fa,
                });
            }
        }
    }
    out
}

/// The image area a prism-like part covers: its top-face outline (seen at
/// height `top_z_mm`) together with the same outline lowered to
/// `bottom_z_mm`, as one convex polygon. In an oblique view a part's side
/// wall covers what lies under it beyond its top face (a rim lying on a nut
/// hides the nut behind its wall, not its top face), so comparing top-face
/// outlines alone misses such stacking. Each outline point is followed down
/// its vertical: the table point under it ([`TableMapping::table_point`] at
/// the top height) is seen at the bottom height through a local homography
/// fitted on the outline itself. With a one-plane mapping (no height
/// information) the outline is returned unchanged, as it is when the local
/// fit fails.
pub fn silhouette_px(
    outline_px: &[[f64; 2]],
    mapping: &TableMapping,
    top_z_mm: f64,
    bottom_z_mm: f64,
) -> Vec<[f64; 2]> {
    if !mapping.corrects_height() || outline_px.len() < 4 {
        return outline_px.to_vec();
    }
    let lowered = || -> Option<Vec<[f64; 2]>> {
        let mut under = Vec::with_capacity(outline_px.len());
        let mut at_bottom = Vec::with_capacity(outline_px.len());
        for &p in outline_px {
            under.push(mapping.table_point(p, top_z_mm).ok()?);
            at_bottom.push(mapping.table_point(p, bottom_z_mm).ok()?);
        }
        // image -> table at the bottom height, near this part
        let table_from_image = Homography::from_points(outline_px, &at_bottom).ok()?;
        let image_from_table = table_from_image.inverse();
        under
            .iter()
            .map(|t| image_from_table.apply_xy(*t))
            .collect()
    };
    match lowered() {
        Some(low) => {
            let mut all = outline_px.to_vec();
            all.extend(low);
            let hull = crate::recognition::acquisition::convex_hull(&all);
            if hull.len() >= 3 {
                hull
            } else {
                outline_px.to_vec()
            }
        }
        None => outline_px.to_vec(),
    }
}

/// Which recognised parts cover which in the image, from the same edge
/// evidence as [`above_relations`] but comparing the parts' silhouettes
/// (`silhouettes[i]` for `parts[i]`, e.g. from [`silhouette_px`]) instead of
/// their top-face outlines: a part whose side wall hides another is found
/// too. A covered part is not graspable, whether the other lies on it or
/// stands in front of it; heights should still follow [`above_relations`].
pub fn covering_relations(
    parts: &[SeenPart],
    silhouettes: &[Vec<[f64; 2]>],
    mask: &EdgeMask,
) -> Vec<Above> {
    let widened: Vec<SeenPart> = parts
        .iter()
        .zip(silhouettes)
        .map(|(p, s)| SeenPart {
            outline_px: s.clone(),
            ..p.clone()
        })
        .collect();
    above_relations(&widened, mask)
}

/// Per part: whether no other recognised part lies on it.
pub fn graspable(count: usize, relations: &[Above]) -> Vec<bool> {
    let mut free = vec![true; count];
    for r in relations {
        if r.lower < count {
            free[r.lower] = false;
        }
    }
    free
}

/// Height of a part's top face above the table, mm: its own height plus
/// the top of the highest part it lies on (following [`Above`] relations;
/// `height_of` gives a part's thickness by name, unknown names count 0).
pub fn top_height_mm(
    index: usize,
    parts: &[SeenPart],
    relations: &[Above],
    height_of: &dyn Fn(&str) -> Option<f64>,
) -> f64 {
    fn go(
        i: usize,
        parts: &[SeenPart],
        rel: &[Above],
        h: &dyn Fn(&str) -> Option<f64>,
        depth: usize,
    ) -> f64 {
        let own = h(&parts[i].part).unwrap_or(0.0);
        if depth > parts.len() {
            return own; // a cycle in contradictory evidence: stop
        }
        let base = rel
            .iter()
            .filter(|r| r.upper == i)
            .map(|r| go(r.lower, parts, rel, h, depth + 1))
            .fold(0.0, f64::max);
        base + own
    }
    if index >= parts.len() {
        return 0.0;
    }
    go(index, parts, relations, height_of, 0)
}

/// The outcome of the target rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TargetChoice {
    /// This part instance (index into the recognised parts).
    Chosen {
        /// Index of the chosen part.
        index: usize,
    },
    /// The requested part was not recognised in the scene.
    NotSeen,
    /// The requested part was recognised, but every instance has another
    /// part lying on it.
    NoneGraspable {
        /// How many instances were recognised.
        seen: usize,
    },
}

/// The target rule: among the recognised instances of `part` that are
/// graspable (no other recognised part lies on them), the one with the best
/// verification score.
pub fn choose_target(parts: &[SeenPart], graspable: &[bool], part: &str) -> TargetChoice {
    let candidates: Vec<usize> = (0..parts.len())
        .filter(|&i| parts[i].part == part)
        .collect();
    if candidates.is_empty() {
        return TargetChoice::NotSeen;
    }
    candidates
        .iter()
        .copied()
        .filter(|&i| graspable.get(i).copied().unwrap_or(false))
        .max_by(|&a, &b| parts[a].score.total_cmp(&parts[b].score))
        .map(|index| TargetChoice::Chosen { index })
        .unwrap_or(TargetChoice::NoneGraspable {
            seen: candidates.len(),
        })
}

/// The hand camera's view of the gripper frame, learned without calibration:
/// an affine map `image_from_gripper` (hand-image pixels ← table-plane mm in
/// the gripper's frame) fitted on the training images themselves — each was
/// taken at a known gripper offset from a part alone, and the part's located
/// centre in the image pairs with the part's position in the gripper frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandEye {
    /// Hand-image pixels ← gripper-frame mm (at the table plane).
    pub image_from_gripper: Homography,
    /// RMS fitting residual, pixels.
    pub fit_rms_px: f64,
}

impl HandEye {
    /// Fits the map from `(part position in the gripper frame mm, its image
    /// position px)` pairs (at least four, not collinear). The hand camera
    /// looks straight down, so the map is affine: a least-squares affine fit,
    /// refitted once without the pairs whose residual exceeds three times the
    /// median (parts partly out of view locate badly).
    pub fn fit(pairs: &[([f64; 2], [f64; 2])]) -> Result<HandEye> {
        if pairs.len() < 4 {
            return Err(RobotError::TooFewPoints { found: pairs.len() });
        }
        if pairs
            .iter()
            .any(|(a, b)| !(a.iter().chain(b).all(|v| v.is_finite())))
        {
            return Err(RobotError::NonFinite("hand-eye pair"));
        }
        let fit = |use_: &[bool]| -> Result<nalgebra::Matrix3<f64>> {
            // normal equations of [u v] = [gx gy 1] · A (3 × 2)
            let mut ata = nalgebra::Matrix3::<f64>::zeros();
            let mut atb = nalgebra::Matrix3x2::<f64>::zeros();
            for ((g, p), u) in pairs.iter().zip(use_) {
                if !u {
                    continue;
                }
                let r = nalgebra::Vector3::new(g[0], g[1], 1.0);
                ata += r * r.transpose();
                atb += r * nalgebra::RowVector2::new(p[0], p[1]);
            }
            let a = ata
                .try_inverse()
                .ok_or_else(|| RobotError::Degenerate("collinear hand-eye pairs".into()))?
                * atb;
            Ok(nalgebra::Matrix3::new(
                a[(0, 0)],
                a[(1, 0)],
                a[(2, 0)],
                a[(0, 1)],
                a[(1, 1)],
                a[(2, 1)],
                0.0,
                0.0,
                1.0,
            ))
        };
        let residuals = |m: &nalgebra::Matrix3<f64>| -> Vec<f64> {
            pairs
                .iter()
                .map(|(g, p)| {
                    let u = m[(0, 0)] * g[0] + m[(0, 1)] * g[1] + m[(0, 2)];
                    let v = m[(1, 0)] * g[0] + m[(1, 1)] * g[1] + m[(1, 2)];
                    (u - p[0]).hypot(v - p[1])
                })
                .collect()
        };
        let all = vec![true; pairs.len()];
        let m0 = fit(&all)?;
        let r0 = residuals(&m0);
        let mut sorted = r0.clone();
        sorted.sort_by(f64::total_cmp);
        let cut = (3.0 * sorted[sorted.len() / 2]).max(0.5);
        let inliers: Vec<bool> = r0.iter().map(|r| *r <= cut).collect();
        let m = if inliers.iter().filter(|b| **b).count() >= 4 {
            fit(&inliers).unwrap_or(m0)
        } else {
            m0
        };
        let res: Vec<f64> = residuals(&m)
            .into_iter()
            .zip(&inliers)
            .filter(|(_, i)| **i)
            .map(|(r, _)| r)
            .collect();
        let image_from_gripper =
            Homography::new(m).map_err(|e| RobotError::Degenerate(e.to_string()))?;
        Ok(HandEye {
            image_from_gripper,
            fit_rms_px: ErrorStats::of(&res).rms_mm,
        })
    }

    /// The hand-image position of a table point (mm) when the gripper is at
    /// `gripper` = (x mm, y mm, angle degrees) in the table frame.
    pub fn project(&self, gripper: [f64; 3], table_mm: [f64; 2]) -> Option<[f64; 2]> {
        let (s, c) = gripper[2].to_radians().sin_cos();
        let (dx, dy) = (table_mm[0] - gripper[0], table_mm[1] - gripper[1]);
        let g = [c * dx + s * dy, -s * dx + c * dy];
        self.image_from_gripper.apply_xy(g)
    }
}

/// Clips an image to the part of interest using other parts' known outlines
/// (the paper's Fig. 14, right): every pixel inside (or within `margin_px`
/// of) an `erase` polygon and not inside (or within `margin_px` of) a `keep`
/// polygon is painted with the median colour of the pixels outside all
/// polygons (the table) — or, when hardly any are left (e.g. `erase` is the
/// whole frame: keep only the part of interest), of the erased pixels —
/// or `fallback` when there are none. Returns the number of pixels painted.
pub fn clip_image(
    image: &mut image::RgbImage,
    erase: &[Vec<[f64; 2]>],
    keep: &[Vec<[f64; 2]>],
    margin_px: f64,
    fallback: [u8; 3],
) -> usize {
    let (w, h) = (image.width() as usize, image.height() as usize);
    // label per pixel: 0 table, 1 erase, 2 keep
    let mut label = vec![0u8; w * h];
    let mark = |poly: &[[f64; 2]], value: u8, label: &mut Vec<u8>| {
        let Some((xs, ys)) = pixel_box(poly, margin_px, w, h) else {
            return;
        };
        for y in ys {
            for x in xs.clone() {
                let i = y as usize * w + x as usize;
                if label[i] == 2 || label[i] == value {
                    continue;
                }
                let p = [x as f64, y as f64];
                if inside(poly, p) || distance_to_boundary(poly, p) <= margin_px {
                    label[i] = value;
                }
            }
        }
    };
    for k in keep {
        mark(k, 2, &mut label);
    }
    for e in erase {
        mark(e, 1, &mut label);
    }
    let sample = |want: u8| {
        let mut out: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for (i, l) in label.iter().enumerate() {
            if *l == want && i % 3 == 0 {
                let px = image.get_pixel((i % w) as u32, (i / w) as u32).0;
                for c in 0..3 {
                    out[c].push(px[c]);
                }
            }
        }
        out
    };
    let mut outside = sample(0);
    if outside[0].len() < 100 {
        // nothing (or little) left of the table: the erased area is mostly table
        outside = sample(1);
    }
    let colour = if outside[0].is_empty() {
        fallback
    } else {
        let mut col = [0u8; 3];
        for c in 0..3 {
            let v = &mut outside[c];
            v.sort_unstable();
            col[c] = v[v.len() / 2];
        }
        col
    };
    let mut n = 0;
    for (i, l) in label.iter().enumerate() {
        if *l == 1 {
            image.put_pixel((i % w) as u32, (i / w) as u32, image::Rgb(colour));
            n += 1;
        }
    }
    n
}

/// Parameters of [`isolate_target`] and [`register_outline`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IsolateParams {
    /// A pixel is *coloured* (some part's surface, not the grey table) when
    /// its regularised HSI saturation `(R+G+B − 3·min)/(R+G+B + 24)` is at
    /// least this. Below it the saturation silhouette of the positioning
    /// model gives no weight, so such pixels are left as they are.
    pub min_saturation: f32,
    /// A coloured pixel has the target's colour when its hue is within this
    /// many degrees of the target's hue.
    pub hue_tolerance_deg: f64,
    /// Width of the band around the outline that is kept, px (covers the
    /// uncertainty of the outline's position).
    pub margin_px: f64,
    /// Below this fraction of coloured pixels inside the outline the
    /// target counts as uncoloured (e.g. white) and only the outline clip applies.
    pub min_coloured_fraction: f64,
    /// The target's hue, degrees, if known (e.g. measured in the scene image
    /// with [`dominant_hue`]); `None`: measured inside the outline.
    pub hue_deg: Option<f64>,
}

impl Default for IsolateParams {
    /// 0.4 (the saturation silhouette's lower threshold), ±15° (the kit's
    /// colours are ≥ 22° apart in hue), a 10 px band, 25 %, hue measured.
    fn default() -> Self {
        IsolateParams {
            min_saturation: 0.4,
            hue_tolerance_deg: 15.0,
            margin_px: 10.0,
            min_coloured_fraction: 0.25,
            hue_deg: None,
        }
    }
}

/// What [`isolate_target`] did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Isolation {
    /// The target's hue used, degrees (`None`: the target is not coloured;
    /// only the outline clip was applied).
    pub hue_deg: Option<f64>,
    /// Pixels kept as the target's surface (its connected coloured region).
    pub kept_px: usize,
    /// Pixels painted with the table colour.
    pub painted_px: usize,
}

/// HSV hue in degrees [0, 360) of an RGB pixel (0 for grey).
fn hue_deg(p: [u8; 3]) -> f64 {
    let [r, g, b] = p.map(|v| v as f64);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    if d <= 0.0 {
        return 0.0;
    }
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    };
    60.0 * h
}

fn hue_distance_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

fn is_coloured(p: [u8; 3], min_saturation: f32) -> bool {
    let [r, g, b] = p.map(|v| v as f32);
    let sum = r + g + b;
    (sum - 3.0 * r.min(g).min(b)) / (sum + 24.0) >= min_saturation
}

/// The pixel columns and rows of a `w × h` image within `margin_px` of the
/// polygon's bounding box, or `None` for a polygon too small or too far out to
/// rasterise (fewer than 3 vertices, or a vertex beyond ±1e5 px).
fn pixel_box(
    poly: &[[f64; 2]],
    margin_px: f64,
    w: usize,
    h: usize,
) -> Option<(std::ops::RangeInclusive<i64>, std::ops::RangeInclusive<i64>)> {
    if poly.len() < 3 || poly.iter().any(|p| !(p[0].abs() < 1e5 && p[1].abs() < 1e5)) {
        return None;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in poly {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let xa = (x0 - margin_px).floor().max(0.0) as i64;
    let ya = (y0 - margin_px).floor().max(0.0) as i64;
    let xb = ((x1 + margin_px).ceil() as i64).min(w as i64 - 1);
    let yb = ((y1 + margin_px).ceil() as i64).min(h as i64 - 1);
    Some((xa..=xb, ya..=yb))
}

/// Pixels inside a polygon (label 2) and within `margin_px` of it (label 1).
fn polygon_labels(w: usize, h: usize, outline: &[[f64; 2]], margin_px: f64) -> Vec<u8> {
    let mut region = vec![0u8; w * h];
    let m = margin_px.max(0.0);
    let Some((xs, ys)) = pixel_box(outline, m, w, h) else {
        return region;
    };
    for y in ys {
        for x in xs.clone() {
            let p = [x as f64, y as f64];
            let i = y as usize * w + x as usize;
            if inside(outline, p) {
                region[i] = 2;
            } else if m > 0.0 && distance_to_boundary(outline, p) <= m {
                region[i] = 1;
            }
        }
    }
    region
}

/// The dominant hue of the coloured pixels inside `polygon`, degrees: the
/// mode of a 10° histogram refined by the circular mean within the hue
/// tolerance; `None` when fewer than `min_coloured_fraction` of the pixels
/// inside are coloured. Works on the scene image (the recogniser's outline)
/// as well as on a hand image.
pub fn dominant_hue(
    image: &image::RgbImage,
    polygon: &[[f64; 2]],
    params: &IsolateParams,
) -> Option<f64> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let region = polygon_labels(w, h, polygon, 0.0);
    hue_in(image, &region, params)
}

fn hue_in(image: &image::RgbImage, region: &[u8], params: &IsolateParams) -> Option<f64> {
    let raw = image.as_raw();
    let px = |i: usize| [raw[3 * i], raw[3 * i + 1], raw[3 * i + 2]];
    let mut inner = 0usize;
    let mut hues = Vec::new();
    for (i, r) in region.iter().enumerate() {
        if *r == 2 {
            inner += 1;
            if is_coloured(px(i), params.min_saturation) {
                hues.push(hue_deg(px(i)));
            }
        }
    }
    if inner == 0 || (hues.len() as f64) < params.min_coloured_fraction * inner as f64 {
        return None;
    }
    let mut hist = [0usize; 36];
    for hh in &hues {
        hist[((hh / 10.0) as usize).min(35)] += 1;
    }
    let best = (0..36).max_by_key(|&b| hist[b]).unwrap_or(0);
    let centre = best as f64 * 10.0 + 5.0;
    let (mut sx, mut sy) = (0.0, 0.0);
    for hh in &hues {
        if hue_distance_deg(*hh, centre) <= params.hue_tolerance_deg {
            let (s, c) = hh.to_radians().sin_cos();
            sx += c;
            sy += s;
        }
    }
    Some(sy.atan2(sx).to_degrees().rem_euclid(360.0))
}

/// The pixels of one hue: coloured (see [`IsolateParams::min_saturation`])
/// and within the hue tolerance of `hue_deg`.
#[derive(Debug, Clone)]
pub struct HueMask {
    width: usize,
    height: usize,
    bits: Vec<bool>,
}

impl HueMask {
    /// The mask of `image`'s pixels of hue `hue_deg`.
    pub fn new(image: &image::RgbImage, hue_deg_: f64, params: &IsolateParams) -> HueMask {
        let bits = image
            .pixels()
            .map(|p| {
                is_coloured(p.0, params.min_saturation)
                    && hue_distance_deg(hue_deg(p.0), hue_deg_) <= params.hue_tolerance_deg
            })
            .collect();
        HueMask {
            width: image.width() as usize,
            height: image.height() as usize,
            bits,
        }
    }

    fn at(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.bits[y as usize * self.width + x as usize]
    }
}

/// Where an outline of known shape sits in an image: each candidate
/// placement (`outline` shifted by `shifts[k]`, px) is scored by the
/// fraction of the pixels inside it that have the target's hue minus the
/// fraction of the pixels of a `ring_px` ring just outside it that have it
/// (a part of that colour ends at its outline); returns the best
/// placement's index and score (`None` for an empty outline or no shifts).
pub fn register_outline(
    mask: &HueMask,
    outline: &[[f64; 2]],
    shifts: &[[f64; 2]],
    ring_px: f64,
) -> Option<(usize, f64)> {
    if outline.len() < 3 || shifts.is_empty() {
        return None;
    }
    // rasterise the outline once, in a frame around its bounding box
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in outline {
        if !(p[0].is_finite() && p[1].is_finite() && p[0].abs() < 1e5 && p[1].abs() < 1e5) {
            return None;
        }
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let ox = (x0 - ring_px).floor() as i64 - 1;
    let oy = (y0 - ring_px).floor() as i64 - 1;
    let w = ((x1 + ring_px).ceil() as i64 + 2 - ox).max(1) as usize;
    let h = ((y1 + ring_px).ceil() as i64 + 2 - oy).max(1) as usize;
    if w * h > 4_000_000 {
        return None;
    }
    let local: Vec<[f64; 2]> = outline
        .iter()
        .map(|p| [p[0] - ox as f64, p[1] - oy as f64])
        .collect();
    let labels = polygon_labels(w, h, &local, ring_px);
    let (mut inner, mut ring) = (Vec::new(), Vec::new());
    for (i, l) in labels.iter().enumerate() {
        let q = ((i % w) as i64 + ox, (i / w) as i64 + oy);
        match l {
            2 => inner.push(q),
            1 => ring.push(q),
            _ => {}
        }
    }
    if inner.is_empty() {
        return None;
    }
    let frac = |pts: &[(i64, i64)], dx: i64, dy: i64| {
        if pts.is_empty() {
            return 0.0;
        }
        let n = pts.iter().filter(|(x, y)| mask.at(x + dx, y + dy)).count();
        n as f64 / pts.len() as f64
    };
    shifts
        .iter()
        .enumerate()
        .filter(|(_, s)| s[0].is_finite() && s[1].is_finite())
        .map(|(k, s)| {
            let (dx, dy) = (s[0].round() as i64, s[1].round() as i64);
            (k, frac(&inner, dx, dy) - frac(&ring, dx, dy))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// Isolates the target in a hand-camera image so that the image looks like
/// the positioning model's training images (the part alone on the table):
/// with the target's hue (given, or measured inside `outline`, its
/// recognised outline projected into the hand image), the coloured pixels
/// of that hue that are connected (8-neighbourhood) to such pixels inside
/// the outline and lie within `margin_px` of it are the target's surface;
/// every other coloured pixel (neighbouring and underlying parts, also where
/// they show through the target's holes, and a printed background) and
/// everything farther than `margin_px` from the outline is painted with the
/// table's colour (the median of the uncoloured pixels). Uncoloured pixels
/// near the target (table, shadow) are kept as they are. For an uncoloured
/// target only the outline clip is applied.
pub fn isolate_target(
    image: &mut image::RgbImage,
    outline: &[[f64; 2]],
    params: &IsolateParams,
) -> Isolation {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let n = w * h;
    let region = polygon_labels(w, h, outline, params.margin_px);
    let hue = params.hue_deg.or_else(|| hue_in(image, &region, params));
    let raw = image.as_raw();
    let px = |i: usize| [raw[3 * i], raw[3 * i + 1], raw[3 * i + 2]];
    let coloured: Vec<bool> = (0..n)
        .map(|i| is_coloured(px(i), params.min_saturation))
        .collect();
    // the target's surface: coloured pixels of its hue in the region,
    // connected to such pixels inside the outline
    let mut kept = vec![false; n];
    if let Some(t) = hue {
        let candidate = |i: usize| {
            region[i] != 0
                && coloured[i]
                && hue_distance_deg(hue_deg(px(i)), t) <= params.hue_tolerance_deg
        };
        let mut stack: Vec<usize> = (0..n).filter(|&i| region[i] == 2 && candidate(i)).collect();
        for &i in &stack {
            kept[i] = true;
        }
        while let Some(i) = stack.pop() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if !kept[j] && candidate(j) {
                        kept[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
    }
    let paint: Vec<bool> = (0..n)
        .map(|i| region[i] == 0 || (hue.is_some() && coloured[i] && !kept[i]))
        .collect();
    // the table's colour: median of the uncoloured pixels (or of all)
    let mut table: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for pass in 0..2 {
        for i in (0..n).step_by(3) {
            if pass == 1 || !coloured[i] {
                let p = px(i);
                for c in 0..3 {
                    table[c].push(p[c]);
                }
            }
        }
        if !table[0].is_empty() {
            break;
        }
    }
    let mut fill = [128u8; 3];
    for c in 0..3 {
        let v = &mut table[c];
        if !v.is_empty() {
            v.sort_unstable();
            fill[c] = v[v.len() / 2];
        }
    }
    let mut painted = 0;
    for (i, p) in paint.iter().enumerate() {
        if *p {
            image.put_pixel((i % w) as u32, (i / w) as u32, image::Rgb(fill));
            painted += 1;
        }
    }
    Isolation {
        hue_deg: hue,
        kept_px: kept.iter().filter(|k| **k).count(),
        painted_px: painted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edges::{EdgeChain, EdgePoint};

    /// A pinhole camera 1000 mm above the table, tilted by 6° about x: pixel of a 3-D table point.
    fn project(p: [f64; 3]) -> [f64; 2] {
        let (f, cx, cy) = (1800.0, 383.5, 287.5);
        let c = [20.0, -50.0, 1000.0];
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        // looking down: camera x = table x, camera y = −table y, camera z = −table z
        let v = [d[0], -d[1], -d[2]];
        let (s, co) = 6f64.to_radians().sin_cos();
        let w = [v[0], co * v[1] - s * v[2], s * v[1] + co * v[2]];
        [cx + f * w[0] / w[2], cy + f * w[1] / w[2]]
    }

    fn grid(z: f64) -> Vec<Touch> {
        [
            [-150.0, -100.0],
            [150.0, -100.0],
            [150.0, 100.0],
            [-150.0, 100.0],
            [0.0, 0.0],
        ]
        .iter()
        .map(|q| {
            let t = [q[0], q[1], z];
            Touch {
                image_px: project(t),
                table_mm: t,
            }
        })
        .collect()
    }

    #[test]
    fn one_plane_maps_its_own_plane_exactly_and_reports_parallax() {
        let m = TableMapping::fit(&grid(0.0)).unwrap();
        assert!(!m.corrects_height());
        let p = [37.0, -52.0, 0.0];
        let q = m.table_point(project(p), 0.0).unwrap();
        assert!(
            (q[0] - p[0]).abs() < 1e-6 && (q[1] - p[1]).abs() < 1e-6,
            "{q:?}"
        );
        // a point 12 mm above the table is off by the parallax
        let hi = [140.0, 90.0, 12.0];
        let err = m
            .residuals_mm(&[Touch {
                image_px: project(hi),
                table_mm: hi,
            }])
            .unwrap()[0];
        assert!(err > 1.0, "{err}");
    }

    #[test]
    fn two_planes_correct_the_height() {
        let mut t = grid(0.0);
        t.extend(grid(40.0));
        let m = TableMapping::fit(&t).unwrap();
        assert!(m.corrects_height());
        for p in [
            [140.0, 90.0, 12.0],
            [-100.0, 20.0, 6.0],
            [10.0, -80.0, 25.0],
        ] {
            let q = m.table_point(project(p), p[2]).unwrap();
            assert!((q[0] - p[0]).hypot(q[1] - p[1]) < 1e-6, "{p:?} -> {q:?}");
        }
    }

    #[test]
    fn too_few_or_bad_points_are_refused() {
        let g = grid(0.0);
        assert_eq!(
            TableMapping::fit(&g[..3]),
            Err(RobotError::TooFewPoints { found: 3 })
        );
        let mut bad = g.clone();
        bad[0].image_px[0] = f64::NAN;
        assert!(matches!(
            TableMapping::fit(&bad),
            Err(RobotError::NonFinite(_))
        ));
        let collinear: Vec<Touch> = (0..5)
            .map(|k| Touch {
                image_px: [k as f64 * 10.0, k as f64 * 10.0],
                table_mm: [k as f64, k as f64, 0.0],
            })
            .collect();
        assert!(TableMapping::fit(&collinear).is_err());
    }

    #[test]
    fn table_pose_angle_follows_the_image_axis() {
        let m = TableMapping::fit(&grid(0.0)).unwrap();
        // image y points down, table y up: +30° in the image is −30° on the table
        let pose = m.table_pose(project([0.0, 0.0, 0.0]), 30.0, 0.0).unwrap();
        assert!((pose[2] + 30.0).abs() < 0.5, "{pose:?}");
    }

    fn rect(cx: f64, cy: f64, hw: f64, hh: f64) -> Vec<[f64; 2]> {
        vec![
            [cx - hw, cy - hh],
            [cx + hw, cy - hh],
            [cx + hw, cy + hh],
            [cx - hw, cy + hh],
        ]
    }

    /// The boundary samples of `poly` that `occluder` does not hide.
    fn visible_outside(poly: &[[f64; 2]], occluder: &[[f64; 2]]) -> Vec<[f64; 2]> {
        boundary_samples(poly, 0.5)
            .into_iter()
            .filter(|p| !inside(occluder, *p))
            .collect()
    }

    /// An open edge chain through `points` (gradient along x).
    fn open_chain(points: &[[f64; 2]]) -> EdgeChain {
        EdgeChain {
            points: points
                .iter()
                .map(|q| EdgePoint {
                    x: q[0] as f32,
                    y: q[1] as f32,
                    gx: 1.0,
                    gy: 0.0,
                })
                .collect(),
            closed: false,
        }
    }

    /// A recognised part with the given outline (centre and score do not matter here).
    fn seen(name: &str, outline_px: Vec<[f64; 2]>) -> SeenPart {
        SeenPart {
            part: name.into(),
            center_px: [100.0, 100.0],
            angle_deg: 0.0,
            outline_px,
            score: 0.9,
        }
    }

    fn edges_of(polys: &[Vec<[f64; 2]>], w: u32, h: u32) -> Edges {
        let chains = polys
            .iter()
            .map(|p| EdgeChain {
                closed: true,
                ..open_chain(&boundary_samples(p, 0.5))
            })
            .collect();
        Edges {
            width: w,
            height: h,
            chains,
            thresholds_used: (0.0, 0.0),
        }
    }

    #[test]
    fn the_part_whose_outline_is_visible_lies_on_top() {
        // a long horizontal slat below, a short vertical one crossing it on top
        let below = rect(100.0, 100.0, 80.0, 12.0);
        let above = rect(100.0, 100.0, 12.0, 40.0);
        // visible edges: the upper part complete, the lower part only outside the upper
        let lower_visible = visible_outside(&below, &above);
        let mut e = edges_of(std::slice::from_ref(&above), 200, 200);
        e.chains.push(open_chain(&lower_visible));
        let mask = EdgeMask::from_edges(&e);
        let parts = vec![
            seen("slat7", below),
            seen("slat3", above),
            seen("nut", rect(170.0, 170.0, 10.0, 10.0)),
        ];
        let rel = above_relations(&parts, &mask);
        assert_eq!(rel.len(), 1, "{rel:?}");
        assert_eq!((rel[0].upper, rel[0].lower), (1, 0));
        let free = graspable(parts.len(), &rel);
        assert_eq!(free, vec![false, true, true]);
        assert_eq!(
            choose_target(&parts, &free, "slat3"),
            TargetChoice::Chosen { index: 1 }
        );
        assert_eq!(
            choose_target(&parts, &free, "slat7"),
            TargetChoice::NoneGraspable { seen: 1 }
        );
        assert_eq!(choose_target(&parts, &free, "rim"), TargetChoice::NotSeen);
        let h = |n: &str| match n {
            "slat7" | "slat3" => Some(6.0),
            _ => None,
        };
        assert_eq!(top_height_mm(1, &parts, &rel, &h), 12.0);
        assert_eq!(top_height_mm(0, &parts, &rel, &h), 6.0);
    }

    fn polygon_area_px(p: &[[f64; 2]]) -> f64 {
        let n = p.len();
        (0..n)
            .map(|i| {
                let (a, b) = (p[i], p[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            .abs()
            / 2.0
    }

    #[test]
    fn the_silhouette_adds_the_outline_lowered_to_the_table() {
        // an oblique camera, so a 20 mm tall part's wall shows
        let (f, cx, cy) = (900.0, 383.5, 287.5);
        let cam = [0.0, -700.0, 700.0];
        let oblique = |p: [f64; 3]| {
            // camera axes: x = table x; forward (0, c, −s); image down (0, −s, −c)
            let (s, c) = 45f64.to_radians().sin_cos();
            let d = [p[0] - cam[0], p[1] - cam[1], p[2] - cam[2]];
            let (y, z) = (-s * d[1] - c * d[2], c * d[1] - s * d[2]);
            [cx + f * d[0] / z, cy + f * y / z]
        };
        let touches: Vec<Touch> = [0.0, 40.0]
            .iter()
            .flat_map(|&z| {
                [
                    [-150.0, -100.0],
                    [150.0, -100.0],
                    [150.0, 100.0],
                    [-150.0, 100.0],
                    [0.0, 0.0],
                ]
                .into_iter()
                .map(move |q: [f64; 2]| {
                    let t = [q[0], q[1], z];
                    Touch {
                        image_px: oblique(t),
                        table_mm: t,
                    }
                })
            })
            .collect();
        let mapping = TableMapping::fit(&touches).unwrap();
        let square = [[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]];
        let top: Vec<[f64; 2]> = square.iter().map(|q| oblique([q[0], q[1], 20.0])).collect();
        let sil = silhouette_px(&top, &mapping, 20.0, 0.0);
        for q in &square {
            let b = oblique([q[0], q[1], 0.0]);
            assert!(
                inside(&sil, b) || sil.iter().any(|v| (v[0] - b[0]).hypot(v[1] - b[1]) < 1e-6),
                "bottom corner {b:?} outside the silhouette {sil:?}"
            );
        }
        // the wall makes the silhouette larger than the top face
        assert!(polygon_area_px(&sil) > 1.2 * polygon_area_px(&top));
        // one plane carries no height: the outline is kept
        let flat = TableMapping::fit(&touches[..5]).unwrap();
        assert_eq!(silhouette_px(&top, &flat, 20.0, 0.0), top);
    }

    #[test]
    fn a_part_whose_wall_hides_another_covers_it() {
        // the upper part's top face ends above the lower part; its wall
        // (the silhouette reaching down to y = 130) hides the lower's top
        let upper_top = rect(100.0, 90.0, 30.0, 20.0);
        let upper_sil = rect(100.0, 100.0, 30.0, 30.0);
        let lower = rect(100.0, 140.0, 15.0, 15.0);
        let lower_visible = visible_outside(&lower, &upper_sil);
        let mut e = edges_of(std::slice::from_ref(&upper_sil), 200, 200);
        e.chains.push(open_chain(&lower_visible));
        let mask = EdgeMask::from_edges(&e);
        let parts = vec![seen("rim", upper_top.clone()), seen("nut", lower.clone())];
        // the top-face outlines do not overlap: no evidence
        assert!(above_relations(&parts, &mask).is_empty());
        let cover = covering_relations(&parts, &[upper_sil, lower], &mask);
        assert_eq!(cover.len(), 1, "{cover:?}");
        assert_eq!((cover[0].upper, cover[0].lower), (0, 1));
        assert_eq!(graspable(2, &cover), vec![true, false]);
    }

    #[test]
    fn isolation_keeps_only_the_targets_connected_colour() {
        let grey = image::Rgb([60, 60, 62]);
        let blue = image::Rgb([25, 70, 180]);
        let green = image::Rgb([33, 140, 56]);
        let mut img = image::RgbImage::from_pixel(120, 80, grey);
        let mut fill = |x0: u32, x1: u32, y0: u32, y1: u32, c: image::Rgb<u8>| {
            for y in y0..y1 {
                for x in x0..x1 {
                    img.put_pixel(x, y, c);
                }
            }
        };
        fill(10, 110, 45, 60, green); // a green part below, crossing
        fill(30, 70, 30, 50, blue); // the target on top
        fill(44, 48, 38, 42, green); // a hole of the target showing the part below
        fill(76, 80, 30, 50, blue); // another blue part just beside it
        let outline = rect(50.0, 40.0, 20.0, 10.0);
        let iso = isolate_target(
            &mut img,
            &outline,
            &IsolateParams {
                margin_px: 8.0,
                ..IsolateParams::default()
            },
        );
        let h = iso.hue_deg.unwrap();
        assert!((h - 222.0).abs() < 3.0, "{h}");
        assert_eq!(iso.kept_px, 40 * 20 - 16);
        // the target stays, the part below (also in the hole) and the neighbour become table
        assert_eq!(*img.get_pixel(50, 35), blue);
        assert_eq!(*img.get_pixel(45, 40), grey);
        assert_eq!(*img.get_pixel(50, 55), grey);
        assert_eq!(*img.get_pixel(77, 40), grey);
        assert_eq!(*img.get_pixel(105, 50), grey);
        // an uncoloured target: only the outline clip
        let mut white = image::RgbImage::from_pixel(60, 60, grey);
        white.put_pixel(30, 30, image::Rgb([230, 230, 225]));
        white.put_pixel(2, 2, blue);
        let iso = isolate_target(
            &mut white,
            &rect(30.0, 30.0, 5.0, 5.0),
            &IsolateParams::default(),
        );
        assert_eq!(iso.hue_deg, None);
        assert_eq!(white.get_pixel(30, 30).0, [230, 230, 225]);
        assert_eq!(*white.get_pixel(2, 2), grey);
    }

    #[test]
    fn the_outline_is_found_where_the_part_of_its_colour_ends() {
        let grey = image::Rgb([60, 60, 62]);
        let orange = image::Rgb([240, 120, 25]);
        let red = image::Rgb([200, 30, 25]);
        let mut img = image::RgbImage::from_pixel(120, 80, grey);
        for y in 20..40 {
            for x in 40..80 {
                img.put_pixel(x, y, orange);
            }
        }
        // a red part beside it: another colour, never taken for the target
        for y in 20..40 {
            for x in 85..115 {
                img.put_pixel(x, y, red);
            }
        }
        let p = IsolateParams::default();
        let hue = dominant_hue(&img, &rect(60.0, 30.0, 8.0, 6.0), &p).unwrap();
        assert!((hue - 25.0).abs() < 3.0, "{hue}");
        assert!(dominant_hue(&img, &rect(20.0, 60.0, 8.0, 6.0), &p).is_none());
        let mask = HueMask::new(&img, hue, &p);
        // the expected outline sits 7 px left and 3 px below the part
        let outline = rect(52.5, 32.5, 20.0, 10.0);
        let shifts: Vec<[f64; 2]> = (-10..=10)
            .flat_map(|dy| (-10..=10).map(move |dx| [dx as f64, dy as f64]))
            .collect();
        let (k, score) = register_outline(&mask, &outline, &shifts, 3.0).unwrap();
        assert_eq!(shifts[k], [7.0, -3.0]);
        assert!(score > 0.9, "{score}");
        assert!(register_outline(&mask, &outline, &[], 3.0).is_none());
    }

    #[test]
    fn hand_eye_maps_gripper_frame_points_and_clipping_keeps_the_target() {
        // a hand camera seeing the gripper frame at 1.75 px/mm, rotated, centred at (95.5, 77.5)
        let truth = |g: [f64; 2]| [95.5 - 1.75 * g[1], 77.5 - 1.75 * g[0]];
        let pairs: Vec<([f64; 2], [f64; 2])> = [
            [-10.0, -10.0],
            [10.0, -10.0],
            [10.0, 10.0],
            [-10.0, 10.0],
            [0.0, 5.0],
        ]
        .iter()
        .map(|g| (*g, truth(*g)))
        .collect();
        let he = HandEye::fit(&pairs).unwrap();
        assert!(he.fit_rms_px < 1e-6);
        // gripper at (100, 50) rotated 90°: the table point (100, 60) is 10 mm along the gripper's x
        let p = he.project([100.0, 50.0, 90.0], [100.0, 60.0]).unwrap();
        let q = truth([10.0, 0.0]);
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-6, "{p:?} vs {q:?}");
        assert!(HandEye::fit(&pairs[..3]).is_err());

        let mut img = image::RgbImage::from_pixel(40, 40, image::Rgb([50, 50, 50]));
        for y in 5..35 {
            for x in 5..35 {
                img.put_pixel(x, y, image::Rgb([200, 0, 0]));
            }
        }
        let erase = vec![rect(20.0, 20.0, 15.0, 15.0)];
        let keep = vec![rect(20.0, 20.0, 4.0, 4.0)];
        let n = clip_image(&mut img, &erase, &keep, 1.0, [0, 0, 0]);
        assert!(n > 0);
        assert_eq!(img.get_pixel(8, 8).0, [50, 50, 50]);
        assert_eq!(img.get_pixel(20, 20).0, [200, 0, 0]);
    }
}
