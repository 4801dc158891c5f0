//! Pose: initial homography from a configuration correspondence, its
//! plausibility, and refinement on matched features.

use nalgebra::{Matrix3, Vector3};

use super::evidence::{
    fast_atan2, orientation_bin, projector, ImageEvidence, OrientationMap, Scratch,
};
use super::prepare::{polygon_area, Prepared};
use crate::geometry::{Gram9, Homography};
use crate::recognition::configurations::{dist, Configuration, Conic, Primitives, Segment};
use crate::recognition::model_base::PartModel;
use crate::recognition::RecognitionParams;

/// Largest ratio of the two principal scales of a plausible
/// `image_from_model` at any outline vertex: a plane seen up to ~80° from its
/// normal (1/cos 80° ≈ 5.8). Beyond it the map is (nearly) degenerate —
/// squeezing the part onto a line, where one straight edge would "support"
/// every projected contour sample.
pub const MAX_ANISOTROPY: f64 = 6.0;

/// Whether `h` can be a view of the part: it keeps the part in front
/// ([`Homography::keeps_front`]) and keeps its orientation (the top face is
/// seen from above, never mirrored), its area scale lies in
/// [`RecognitionParams::scale_range`] and it is nowhere on the outline more
/// anisotropic than [`MAX_ANISOTROPY`]. Returns the area scale.
pub(super) fn plausible(
    h: &Homography,
    part: &PartModel,
    prep: &Prepared,
    params: &RecognitionParams,
) -> Option<f64> {
    if !h.keeps_front(&part.outline) {
        return None;
    }
    let scale = projected_scale(h, part, prep);
    if !(scale.is_finite() && scale >= params.scale_range.0 && scale <= params.scale_range.1) {
        return None;
    }
    for &p in &part.outline {
        // the top face is seen from above: the map keeps the orientation
        let (s_max2, s_min2) = squared_singular_values(h, p)?;
        if !(s_min2 > 0.0 && s_max2 <= MAX_ANISOTROPY * MAX_ANISOTROPY * s_min2) {
            return None;
        }
    }
    Some(scale)
}

/// The squared singular values (larger first) of the Jacobian of `h` at
/// model point `p`, up to their common factor 1/w²; None when the map
/// mirrors there (or is degenerate).
fn squared_singular_values(h: &Homography, p: [f64; 2]) -> Option<(f64, f64)> {
    let m = h.matrix();
    let w = m[(2, 0)] * p[0] + m[(2, 1)] * p[1] + m[(2, 2)];
    let x = (m[(0, 0)] * p[0] + m[(0, 1)] * p[1] + m[(0, 2)]) / w;
    let y = (m[(1, 0)] * p[0] + m[(1, 1)] * p[1] + m[(1, 2)]) / w;
    // Jacobian of the projective map at p (up to the common factor 1/w)
    let (a, b) = (m[(0, 0)] - x * m[(2, 0)], m[(0, 1)] - x * m[(2, 1)]);
    let (c, d) = (m[(1, 0)] - y * m[(2, 0)], m[(1, 1)] - y * m[(2, 1)]);
    // singular values of [[a, b], [c, d]]: σ² = (t ± √(t² − 4δ²)) / 2
    let t = a * a + b * b + c * c + d * d;
    let det = a * d - b * c;
    if det <= 0.0 {
        return None;
    }
    let disc = (t * t - 4.0 * det * det).max(0.0).sqrt();
    Some((0.5 * (t + disc), 0.5 * (t - disc)))
}

/// How far `h` is from a similarity at model point `p`: the ratio of the
/// larger to the smaller singular value of its Jacobian there (1 seen along
/// the plane's normal, 1/cos θ at a slant θ); None when it mirrors there.
pub(super) fn anisotropy_at(h: &Homography, p: [f64; 2]) -> Option<f64> {
    let (s_max2, s_min2) = squared_singular_values(h, p)?;
    (s_min2 > 0.0).then(|| (s_max2 / s_min2).sqrt())
}

/// Area scale of `h` over the part's outline (projected area / model area), square-rooted.
fn projected_scale(h: &Homography, part: &PartModel, prep: &Prepared) -> f64 {
    let pts: Vec<[f64; 2]> = part.outline.iter().filter_map(|&p| h.apply_xy(p)).collect();
    if pts.len() != part.outline.len() {
        return f64::NAN;
    }
    (polygon_area(&pts).abs() / prep.outline_area).sqrt()
}

/// `image_from_model` from a configuration correspondence.
pub(crate) fn initial_homography(
    model: &Primitives,
    model_cfg: &Configuration,
    image: &Primitives,
    image_cfg: &Configuration,
) -> Option<Homography> {
    match (model_cfg, image_cfg) {
        (
            Configuration::ConicThreeLines {
                conic: mc,
                lines: ml,
            },
            Configuration::ConicThreeLines {
                conic: ic,
                lines: il,
            },
        ) => {
            let ms = [
                model.lines[ml[0]].line,
                model.lines[ml[1]].line,
                model.lines[ml[2]].line,
            ];
            let is = [
                image.lines[il[0]].line,
                image.lines[il[1]].line,
                image.lines[il[2]].line,
            ];
            Homography::from_conic_and_lines(
                &model.conics[*mc].conic,
                &ms,
                &image.conics[*ic].conic,
                &is,
            )
            .ok()
        }
        (Configuration::ConicPair { conics: mcs }, Configuration::ConicPair { conics: ics }) => {
            affine_from_conic_pair(
                (&model.conics[mcs[0]], &model.conics[mcs[1]]),
                (&image.conics[ics[0]], &image.conics[ics[1]]),
            )
        }
        (
            Configuration::ConicTwoLines {
                conic: mc,
                lines: ml,
            },
            Configuration::ConicTwoLines {
                conic: ic,
                lines: il,
            },
        ) => affine_from_conic_two_lines(
            (
                &model.conics[*mc],
                [&model.lines[ml[0]], &model.lines[ml[1]]],
            ),
            (
                &image.conics[*ic],
                [&image.lines[il[0]], &image.lines[il[1]]],
            ),
        ),
        _ => None,
    }
}

/// Shape matrix `S` of an ellipse: `(x − c)ᵀ S (x − c) = 1`.
fn shape(c: &Conic) -> nalgebra::Matrix2<f64> {
    let e = &c.ellipse;
    let (s, co) = e.angle_rad.sin_cos();
    let r = nalgebra::Matrix2::new(co, -s, s, co);
    let d = nalgebra::Matrix2::new(
        1.0 / (e.semi_axes[0] * e.semi_axes[0]),
        0.0,
        0.0,
        1.0 / (e.semi_axes[1] * e.semi_axes[1]),
    );
    r * d * r.transpose()
}

fn conjugate(s: &nalgebra::Matrix2<f64>, u: nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
    let su = s * u;
    let v = nalgebra::Vector2::new(-su[1], su[0]);
    v / v.norm()
}

fn rho(s: &nalgebra::Matrix2<f64>, u: nalgebra::Vector2<f64>) -> f64 {
    1.0 / u.dot(&(s * u)).sqrt()
}

/// The homography `x ↦ a·x + t`, or `None` when `a` is singular.
fn affine_homography(a: &nalgebra::Matrix2<f64>, t: &nalgebra::Vector2<f64>) -> Option<Homography> {
    let h = Matrix3::new(
        a[(0, 0)],
        a[(0, 1)],
        t[0],
        a[(1, 0)],
        a[(1, 1)],
        t[1],
        0.0,
        0.0,
        1.0,
    );
    Homography::new(h).ok()
}

/// Affine `image_from_model` from a conic pair correspondence (see module docs).
pub(super) fn affine_from_conic_pair(
    model: (&Conic, &Conic),
    image: (&Conic, &Conic),
) -> Option<Homography> {
    use nalgebra::{Matrix2, Vector2};
    let v2 = |p: [f64; 2]| Vector2::new(p[0], p[1]);
    let (m1, m2) = (v2(model.0.ellipse.center), v2(model.1.ellipse.center));
    let (i1, i2) = (v2(image.0.ellipse.center), v2(image.1.ellipse.center));
    let (dm, di) = (m2 - m1, i2 - i1);
    let nested_m = dm.norm() < 0.5 * model.0.ellipse.semi_axes[1].min(model.1.ellipse.semi_axes[1]);
    let nested_i = di.norm() < 0.5 * image.0.ellipse.semi_axes[1].min(image.1.ellipse.semi_axes[1]);
    // the larger conic of the pair gives the shape
    let big = usize::from(model.1.size() > model.0.size());
    let (mb, ib) = if big == 0 {
        (model.0, image.0)
    } else {
        (model.1, image.1)
    };
    let (sm, si) = (shape(mb), shape(ib));
    let (um, ui, su) = if nested_m || nested_i {
        if nested_m != nested_i {
            return None;
        }
        let am = mb.ellipse.angle_rad;
        let ai = ib.ellipse.angle_rad;
        let um = Vector2::new(am.cos(), am.sin());
        let ui = Vector2::new(ai.cos(), ai.sin());
        (um, ui, rho(&si, ui) / rho(&sm, um))
    } else {
        (dm / dm.norm(), di / di.norm(), di.norm() / dm.norm())
    };
    let vm = conjugate(&sm, um);
    let mut vi = conjugate(&si, ui);
    let cross = |a: Vector2<f64>, b: Vector2<f64>| a[0] * b[1] - a[1] * b[0];
    if cross(um, vm).signum() != cross(ui, vi).signum() {
        vi = -vi;
    }
    let sv = rho(&si, vi) / rho(&sm, vm);
    let src = Matrix2::from_columns(&[um, vm]);
    let dst = Matrix2::from_columns(&[ui * su, vi * sv]);
    let a = dst * src.try_inverse()?;
    let t = 0.5 * (i1 + i2) - a * (0.5 * (m1 + m2));
    affine_homography(&a, &t)
}

/// Affine `image_from_model` from a conic between two lines: in the frames
/// where each conic is the unit circle (`y = D^½ Rᵀ (x − c)`), the model's
/// frame is turned so that the direction from its first line's side to its
/// second's (the difference of the unit vectors from the centre towards
/// each line) meets the image's. Orientation is kept; `None` when the lines
/// do not lie on opposite sides of the conic.
fn affine_from_conic_two_lines(
    model: (&Conic, [&Segment; 2]),
    image: (&Conic, [&Segment; 2]),
) -> Option<Homography> {
    use nalgebra::{Matrix2, Vector2};
    // y = U (x − c) with U = D^½ Rᵀ; returns U, U⁻¹ and the unit direction across the lines in y
    type Frame = (Matrix2<f64>, Matrix2<f64>, Vector2<f64>);
    let frame = |c: &Conic, ls: [&Segment; 2]| -> Option<Frame> {
        let e = &c.ellipse;
        let (s, co) = e.angle_rad.sin_cos();
        let r = Matrix2::new(co, -s, s, co);
        let (a, b) = (e.semi_axes[0], e.semi_axes[1]);
        let u = Matrix2::new(1.0 / a, 0.0, 0.0, 1.0 / b) * r.transpose();
        let u_inv = r * Matrix2::new(a, 0.0, 0.0, b);
        let centre = Vector2::new(e.center[0], e.center[1]);
        // a line n·x + d = 0 is n'·y + d' = 0 with n' = U⁻ᵀn, d' = n·c + d
        let toward = |l: &Segment| -> Option<Vector2<f64>> {
            let n = Vector2::new(l.line[0], l.line[1]);
            let d = n.dot(&centre) + l.line[2];
            let n2 = u_inv.transpose() * n;
            let len = n2.norm();
            (len > 1e-12 && d.abs() > 1e-12).then(|| -d.signum() * n2 / len)
        };
        let (f1, f2) = (toward(ls[0])?, toward(ls[1])?);
        // opposite sides: the two directions point (roughly) away from each other
        if f1.dot(&f2) >= 0.0 {
            return None;
        }
        let across = f2 - f1;
        Some((u, u_inv, across / across.norm()))
    };
    let (um, _, am) = frame(model.0, model.1)?;
    let (_, ui_inv, ai) = frame(image.0, image.1)?;
    let angle = ai[1].atan2(ai[0]) - am[1].atan2(am[0]);
    let (s, c) = angle.sin_cos();
    let a = ui_inv * Matrix2::new(c, -s, s, c) * um;
    let (cm, ci) = (model.0.ellipse.center, image.0.ellipse.center);
    let t = Vector2::new(ci[0], ci[1]) - a * Vector2::new(cm[0], cm[1]);
    affine_homography(&a, &t)
}

/// Re-estimates `h` from model features matched to nearby image features.
/// Each round's estimate must stay `plausible`, or refinement stops at the
/// previous one.
pub(super) fn refine(
    h0: Homography,
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    scratch: &mut Scratch,
    plausible: impl Fn(&Homography) -> bool,
) -> Homography {
    let mut h = h0;
    // the matches `h` was estimated from: a round matching the same
    // features would estimate `h` again (the estimate depends on the
    // matches alone), so it is not solved twice
    let mut last: Option<Matches> = None;
    for (tol_px, tol_deg) in [(6.0, 10.0), (4.0, 6.0), (3.0, 4.0)] {
        let inside = h.apply_xy(prep.center);
        let matches = match_model_with(&h, &prep.prims, inside, ev, tol_px, tol_deg, scratch);
        if last.as_ref() == Some(&matches) {
            continue;
        }
        let Some(next) = estimate_from_matches(prep, ev, &matches) else {
            break;
        };
        if !plausible(&next) {
            break;
        }
        h = next;
        last = Some(matches);
    }
    h
}

/// Model conics and lines matched to image features (indices into the
/// image's), as [`match_model_with`] gives them.
type Matches = (Vec<Option<usize>>, Vec<Option<usize>>);

/// A matched line gives a pole of a matched conic for refinement when its
/// distance from the conic's centre is between these many semi-major axes
/// (nearer, the pole runs off towards infinity and is ill-conditioned;
/// farther, it falls onto the centre and adds nothing).
const POLE_NEAR: f64 = 1.2;
const POLE_FAR: f64 = 4.0;
/// Matched lines all within this angle of each other leave the pose
/// degenerate (see [`estimate_from_matches`]).
const PARALLEL_DEG: f64 = 20.0;

/// One round of refinement: `h` estimated from the model's features
/// matched under the previous pose (conic centres and lines) by the mixed
/// point/line DLT. When every matched line is nearly parallel — a slat
/// seen without its end lines — the hole centres, collinear on the axis,
/// and the sides, parallel to it, leave a shear along the axis free (an
/// elation with the axis as its axis: the DLT's solution is then noise,
/// often implausible, and refinement stopped at the initial pose); the
/// poles of the matched lines with respect to the matched conics
/// (covariant, as in the initial pose) lie off the axis and fix it.
fn estimate_from_matches(
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    (cm, lm): &Matches,
) -> Option<Homography> {
    let mut points: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
    let mut lines: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
    for (k, m) in cm.iter().enumerate() {
        if let Some(i) = m {
            let p = prep.prims.conics[k].ellipse.center;
            let q = ev.prims.conics[*i].ellipse.center;
            points.push((Vector3::new(p[0], p[1], 1.0), Vector3::new(q[0], q[1], 1.0)));
        }
    }
    for (k, m) in lm.iter().enumerate() {
        if let Some(i) = m {
            lines.push((prep.prims.lines[k].line, ev.prims.lines[*i].line));
        }
    }
    if points.len() + lines.len() < 5 {
        return None;
    }
    let matched: Vec<usize> = (0..lm.len()).filter(|&k| lm[k].is_some()).collect();
    let turn = |k: usize| {
        let d = (prep.prims.lines[k].angle_rad() - prep.prims.lines[matched[0]].angle_rad())
            .rem_euclid(std::f64::consts::PI);
        d.min(std::f64::consts::PI - d)
    };
    if matched.iter().all(|&k| turn(k) < PARALLEL_DEG.to_radians()) {
        for (k, m) in cm.iter().enumerate() {
            let Some(i) = *m else { continue };
            let (mc, ic) = (&prep.prims.conics[k], &ev.prims.conics[i]);
            let a = mc.ellipse.semi_axes[0].max(mc.ellipse.semi_axes[1]);
            let c = mc.ellipse.center;
            for &j in &matched {
                let l = &prep.prims.lines[j].line;
                let d = (l[0] * c[0] + l[1] * c[1] + l[2]).abs();
                if !(POLE_NEAR * a..=POLE_FAR * a).contains(&d) {
                    continue;
                }
                let il = &ev.prims.lines[lm[j].expect("matched")].line;
                if let (Ok(p), Ok(q)) = (
                    crate::geometry::pole(&mc.conic, l),
                    crate::geometry::pole(&ic.conic, il),
                ) {
                    points.push((p, q));
                }
            }
        }
    }
    Homography::from_points_and_lines(&points, &lines).ok()
}

/// Like [`match_model_with`], but one-to-one and stricter, for putting
/// learning views into correspondence: every model feature is matched to at
/// most one image feature and every image feature to at most one model
/// feature, the closest pairs first. An ellipse matches when its centre is
/// within `max(tol_px, 0.15·size)` of the projected one and its size within
/// 0.8–1.25 of it; a segment as in [`match_model_with`], ranked by its mean
/// distance from the projected line and how much of it the projection
/// overlaps. Features off the part's plane (the bottom edge of a side wall,
/// the far rim of a hole wall) thus cannot borrow the match of the top-face
/// feature next to them.
pub(crate) fn match_model_exclusive(
    h: &Homography,
    model: &Primitives,
    ev: &ImageEvidence<'_>,
    tol_px: f64,
    tol_deg: f64,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let img = &ev.prims;
    let mut ids = Vec::new();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (ci, c) in model.conics.iter().enumerate() {
        let e = &c.ellipse;
        let (Some(pc), Some(pa), Some(pb)) = (
            h.apply_xy(e.center),
            h.apply_xy(e.point_at(0.0)),
            h.apply_xy(e.point_at(std::f64::consts::FRAC_PI_2)),
        ) else {
            continue;
        };
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        let reach = tol_px.max(0.15 * size);
        ev.grid.conics_near(pc, &mut ids);
        for &k in &ids {
            let ic = &img.conics[k as usize];
            let d = dist(ic.ellipse.center, pc);
            let ratio = ic.size() / size.max(1e-9);
            if d <= reach && (0.8..=1.25).contains(&ratio) {
                pairs.push((
                    d / reach + ratio.ln().abs() / 0.25f64.ln_1p(),
                    ci,
                    k as usize,
                ));
            }
        }
    }
    let cm = assign(pairs, model.conics.len(), img.conics.len());
    let tol_rad = tol_deg.to_radians();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (li, l) in model.lines.iter().enumerate() {
        let (Some(a), Some(b)) = (h.apply_xy(l.p0), h.apply_xy(l.p1)) else {
            continue;
        };
        let Some(pl) = Segment::new(a, b) else {
            continue;
        };
        ev.grid.lines_along(a, b, &mut ids);
        let pl_angle = pl.angle_rad();
        for &k in &ids {
            let il = &img.lines[k as usize];
            let il_angle = ev.grid.line_angles[k as usize];
            let Some((d0, d1)) = lies_along((il, il_angle), (&pl, pl_angle), tol_rad, tol_px)
            else {
                continue;
            };
            // overlap of the image segment with the projected one, along it
            let along = |p: [f64; 2]| {
                ((p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1])) / pl.length
            };
            let (t0, t1) = (along(il.p0), along(il.p1));
            let overlap = (t0.max(t1).min(pl.length) - t0.min(t1).max(0.0)).max(0.0);
            if overlap <= 0.0 {
                continue;
            }
            let cost = 0.5 * (d0 + d1) / tol_px + (1.0 - overlap / pl.length);
            pairs.push((cost, li, k as usize));
        }
    }
    let lm = assign(pairs, model.lines.len(), img.lines.len());
    (cm, lm)
}

/// The distances of image segment `il`'s endpoints from the projected model
/// segment `pl`'s line when `il` lies along it — direction within `tol_rad`
/// (lines are undirected) and both endpoints within `tol_px` (plus 2 % of its
/// length for slight bends) — otherwise `None`.
///
/// `il_angle`, `pl_angle`: their [`Segment::angle_rad`], computed once per line.
fn lies_along(
    (il, il_angle): (&Segment, f64),
    (pl, pl_angle): (&Segment, f64),
    tol_rad: f64,
    tol_px: f64,
) -> Option<(f64, f64)> {
    let mut da = (il_angle - pl_angle).abs();
    if da > std::f64::consts::FRAC_PI_2 {
        da = std::f64::consts::PI - da;
    }
    let d0 = (pl.line[0] * il.p0[0] + pl.line[1] * il.p0[1] + pl.line[2]).abs();
    let d1 = (pl.line[0] * il.p1[0] + pl.line[1] * il.p1[1] + pl.line[2]).abs();
    (da <= tol_rad && d0.max(d1) <= tol_px + 0.02 * il.length).then_some((d0, d1))
}

/// Greedy one-to-one assignment of `(cost, model, image)` pairs, cheapest first.
fn assign(
    mut pairs: Vec<(f64, usize, usize)>,
    n_model: usize,
    n_image: usize,
) -> Vec<Option<usize>> {
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut out = vec![None; n_model];
    let mut taken = vec![false; n_image];
    for (_, m, i) in pairs {
        if out[m].is_none() && !taken[i] {
            out[m] = Some(i);
            taken[i] = true;
        }
    }
    out
}

/// Matches every model feature projected by `h` to a nearby image feature:
/// an ellipse whose centre is within `max(tol_px, 0.4·size)` and whose size
/// is within 0.7–1.45 of the projected one (the nearest), a segment within
/// `tol_deg` of the projected direction, within `tol_px` of the projected
/// line and overlapping the projected segment (the longest; but the
/// innermost of parallel candidates, see below). Returns the image index
/// per model conic and per model line.
///
/// The model's lines are top-face contours; a side wall's foot or a shadow
/// runs parallel a few pixels *outside* it (away from the part's centre,
/// `inside`, projected) and is often the longer, cleaner line. So among
/// the candidates at least a quarter of the projected length long, the
/// longest of those within 1 px of the innermost is taken.
pub(super) fn match_model_with(
    h: &Homography,
    model: &Primitives,
    inside: Option<[f64; 2]>,
    ev: &ImageEvidence<'_>,
    tol_px: f64,
    tol_deg: f64,
    scratch: &mut Scratch,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let img = &ev.prims;
    let mut cm = vec![None; model.conics.len()];
    let mut lm = vec![None; model.lines.len()];
    for (ci, c) in model.conics.iter().enumerate() {
        let e = &c.ellipse;
        let Some(pc) = h.apply_xy(e.center) else {
            continue;
        };
        let Some(pa) = h.apply_xy(e.point_at(0.0)) else {
            continue;
        };
        let Some(pb) = h.apply_xy(e.point_at(std::f64::consts::FRAC_PI_2)) else {
            continue;
        };
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        let reach = tol_px.max(0.4 * size);
        ev.grid.conics_near(pc, &mut scratch.ids);
        let mut best: Option<(f64, usize)> = None;
        for &k in &scratch.ids {
            let ic = &img.conics[k as usize];
            let d = dist(ic.ellipse.center, pc);
            let ratio = ic.size() / size.max(1e-9);
            if d <= reach && (0.7..=1.45).contains(&ratio) && best.is_none_or(|b| d < b.0) {
                best = Some((d, k as usize));
            }
        }
        cm[ci] = best.map(|b| b.1);
    }
    let tol_rad = tol_deg.to_radians();
    for (li, l) in model.lines.iter().enumerate() {
        let (Some(a), Some(b)) = (h.apply_xy(l.p0), h.apply_xy(l.p1)) else {
            continue;
        };
        let Some(pl) = Segment::new(a, b) else {
            continue;
        };
        ev.grid.lines_along(a, b, &mut scratch.ids);
        // Signed offset from the projected line, positive towards the inside.
        let side = inside.map_or(0.0, |c| {
            (pl.line[0] * c[0] + pl.line[1] * c[1] + pl.line[2]).signum()
        });
        let mut best: Option<(f64, usize)> = None;
        let mut inner: Vec<(f64, f64, usize)> = Vec::new();
        let pl_angle = pl.angle_rad();
        for &k in &scratch.ids {
            let il = &img.lines[k as usize];
            let il_angle = ev.grid.line_angles[k as usize];
            if lies_along((il, il_angle), (&pl, pl_angle), tol_rad, tol_px).is_none() {
                continue;
            }
            let mid = il.midpoint();
            let t = ((mid[0] - a[0]) * (b[0] - a[0]) + (mid[1] - a[1]) * (b[1] - a[1]))
                / (pl.length * pl.length);
            if !(-0.1..=1.1).contains(&t) {
                continue;
            }
            if best.is_none_or(|bb| il.length > bb.0) {
                best = Some((il.length, k as usize));
            }
            if side != 0.0 && il.length >= 0.25 * pl.length {
                let off = side * (pl.line[0] * mid[0] + pl.line[1] * mid[1] + pl.line[2]);
                inner.push((off, il.length, k as usize));
            }
        }
        if let Some(inmost) = inner.iter().map(|c| c.0).reduce(f64::max) {
            best = inner
                .iter()
                .filter(|c| c.0 >= inmost - 1.0)
                .map(|c| (c.1, c.2))
                .reduce(|x, y| if y.0 > x.0 { y } else { x });
        }
        lm[li] = best.map(|b| b.1);
    }
    (cm, lm)
}

/// Search ranges along each projected sample's normal, pixels, one per
/// round of [`polish`].
const POLISH_REACH: [f64; 3] = [2.0, 2.0, 1.5];
/// Least matched samples for a round of [`polish`].
const POLISH_MIN: usize = 12;
/// [`polish`] matches every this many contour samples (spaced
/// [`SAMPLE_STEP`](super::prepare::SAMPLE_STEP) apart): plenty for eight
/// unknowns.
const POLISH_STRIDE: usize = 2;

/// Moves `h` onto the image's edges: each model contour sample is matched
/// to the nearest compatible edge pixel along its projected normal (within
/// [`POLISH_REACH`]) and `h` re-estimated so that every sample falls on the
/// line through its match along the contour (point-to-line: a sample only
/// says where the contour lies across itself). Refinement on fitted
/// features can leave a long part's far end a few pixels off (its pose
/// extrapolated from holes and sides seen at the other end); its end
/// contour then finds no support within a pixel. `None` when too few
/// samples find an edge, or when the pose does not move.
pub(super) fn polish(
    h0: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
) -> Option<Homography> {
    let mut h = *h0;
    let corners = sample_box(prep);
    for reach in POLISH_REACH {
        let m = *h.matrix();
        let proj = projector(&m);
        // (model point, image line through its match)
        let mut pairs: Vec<([f64; 2], [f64; 3])> = Vec::new();
        for s in prep.samples.iter().step_by(POLISH_STRIDE) {
            let (Some(a), Some(b)) = (proj(s.p), proj([s.p[0] + s.t[0], s.p[1] + s.t[1]])) else {
                continue;
            };
            let (tx, ty) = (b[0] - a[0], b[1] - a[1]);
            let len = (tx * tx + ty * ty).sqrt();
            if len < 1e-9 {
                continue;
            }
            let n = [-ty / len, tx / len];
            let bin = orientation_bin(fast_atan2(n[1], n[0]));
            let steps = (2.0 * reach) as i32;
            let found = (0..=2 * steps).find_map(|k| {
                // 0, +½, −½, +1, −1, …
                let d = if k % 2 == 1 {
                    0.5 * f64::from(k / 2 + 1)
                } else {
                    -0.5 * f64::from(k / 2)
                };
                let q = [a[0] + d * n[0], a[1] + d * n[1]];
                omap.compatible_at(q[0], q[1], bin).then_some(q)
            });
            if let Some(q) = found {
                pairs.push((s.p, [n[0], n[1], -(n[0] * q[0] + n[1] * q[1])]));
            }
        }
        if pairs.len() < POLISH_MIN {
            return None;
        }
        let next = point_line_dlt(&pairs)?;
        let moved = moved_px(&h, &next, &corners);
        h = next;
        if moved < POLISH_SETTLED_PX {
            break;
        }
    }
    (moved_px(h0, &h, &corners) >= POLISH_SETTLED_PX).then_some(h)
}

/// A round of [`polish`] moving no contour sample farther than this has
/// settled, pixels; a polished pose no farther than this from where it
/// started is no change.
const POLISH_SETTLED_PX: f64 = 0.25;

/// The corners of the box around `prep`'s contour samples, reference frame.
fn sample_box(prep: &Prepared) -> [[f64; 2]; 4] {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for s in &prep.samples {
        for k in 0..2 {
            lo[k] = lo[k].min(s.p[k]);
            hi[k] = hi[k].max(s.p[k]);
        }
    }
    [
        [lo[0], lo[1]],
        [hi[0], lo[1]],
        [hi[0], hi[1]],
        [lo[0], hi[1]],
    ]
}

/// How far the `corners` (see [`sample_box`]) move from `a` to `b`, pixels
/// (the largest of the four; infinite when one cannot be mapped).
fn moved_px(a: &Homography, b: &Homography, corners: &[[f64; 2]; 4]) -> f64 {
    corners
        .iter()
        .map(|&p| match (a.apply_xy(p), b.apply_xy(p)) {
            (Some(u), Some(v)) => (u[0] - v[0]).hypot(u[1] - v[1]),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// The homography `H` minimising Σ (lᵀ H p)² over (model point p, image
/// line l) pairs, each line a unit normal and offset — so each term is the
/// image distance of the projected point from its line, to first order —
/// after Hartley conditioning of the points and the lines' feet.
fn point_line_dlt(pairs: &[([f64; 2], [f64; 3])]) -> Option<Homography> {
    let cond = |pts: &mut dyn Iterator<Item = [f64; 2]>| -> Matrix3<f64> {
        let v: Vec<[f64; 2]> = pts.collect();
        let n = v.len() as f64;
        let (cx, cy) = (
            v.iter().map(|p| p[0]).sum::<f64>() / n,
            v.iter().map(|p| p[1]).sum::<f64>() / n,
        );
        // (a plain square root: see `geometry`'s conditioning)
        let md = v
            .iter()
            .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let k = if md > 1e-12 {
            std::f64::consts::SQRT_2 / md
        } else {
            1.0
        };
        Matrix3::new(k, 0.0, -k * cx, 0.0, k, -k * cy, 0.0, 0.0, 1.0)
    };
    let tm = cond(&mut pairs.iter().map(|(p, _)| *p));
    // the feet of the lines (nearest points to the origin)
    let ti = cond(&mut pairs.iter().map(|(_, l)| [-l[2] * l[0], -l[2] * l[1]]));
    let ti_inv_t = ti.try_inverse()?.transpose();
    // (the least eigenvector by inverse iteration where it converges:
    // nalgebra's full eigendecomposition was 1.3 % of recognition here)
    let mut ata = Gram9::default();
    for (p, l) in pairs {
        let pt = tm * Vector3::new(p[0], p[1], 1.0);
        let lt = ti_inv_t * Vector3::new(l[0], l[1], l[2]);
        ata.fold(std::array::from_fn(|k| lt[k / 3] * pt[k % 3]));
    }
    let v = ata.least_eigenvector();
    let hn = Matrix3::from_fn(|r, c| v[3 * r + c]);
    Homography::new(ti.try_inverse()? * hn * tm).ok()
}
