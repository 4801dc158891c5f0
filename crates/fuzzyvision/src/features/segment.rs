//! Chain segmentation into straight segments and elliptic arcs, and merging of
//! features cut by occlusion.
//!
//! Per chain: a closed chain that is one ellipse is taken whole. Otherwise
//! the chain is split recursively at the point of largest deviation from the
//! chord (Douglas–Peucker) into a polyline; runs of consecutive polyline
//! segments that turn consistently (a convex run) are grown into elliptic
//! arcs while one ellipse fits them; the remaining segments that are long
//! enough become lines (total least squares, ends trimmed of points that bend
//! away). Then arcs of one ellipse and collinear segments are merged and refit.

use super::fit::{
    conic_from_moments, coverage_deg, finish_ellipse, fit_ellipse, fit_line, sampson_stats,
    EllipseFit, Frame, LineFit, Moments,
};
use super::FeatureParams;

/// A line candidate with its support.
pub(super) struct LineCand {
    pub fit: LineFit,
    pub pts: Vec<[f64; 2]>,
}

/// An arc candidate with its support.
pub(super) struct ArcCand {
    pub fit: EllipseFit,
    pub coverage: f64,
    pub pts: Vec<[f64; 2]>,
}

/// Largest gap (eccentric anomaly) counted as covered, degrees.
pub(super) fn max_gap_deg(fit: &EllipseFit) -> f64 {
    // About 4 px of contour on the minor axis, at least 12°.
    (4.0 / fit.ellipse.semi_axes[1])
        .to_degrees()
        .clamp(12.0, 45.0)
}

fn ellipse_ok(fit: &EllipseFit, p: &FeatureParams) -> bool {
    let [a, b] = fit.ellipse.semi_axes;
    fit.rms_px <= p.ellipse_max_rms_px
        && fit.max_px <= p.ellipse_max_dev_px
        && b >= p.min_semi_axis_px
        && a <= p.max_semi_axis_px
        && b >= p.min_axis_ratio * a
}

fn try_arc(pts: &[[f64; 2]], p: &FeatureParams, min_cov: f64) -> Option<ArcCand> {
    if pts.len() < 8 {
        return None;
    }
    accept_arc(fit_ellipse(pts)?, pts, p, min_cov)
}

fn accept_arc(
    fit: EllipseFit,
    pts: &[[f64; 2]],
    p: &FeatureParams,
    min_cov: f64,
) -> Option<ArcCand> {
    if pts.len() < 8 || !ellipse_ok(&fit, p) {
        return None;
    }
    let coverage = coverage_deg(&fit.ellipse, pts, max_gap_deg(&fit));
    (coverage >= min_cov).then(|| ArcCand {
        fit,
        coverage,
        pts: pts.to_vec(),
    })
}

/// Ellipse fits of spans of one chain in O(1) moments (prefix sums in one
/// conditioning frame per chain) plus one residual pass over the span.
struct SpanFitter<'a> {
    pts: &'a [[f64; 2]],
    frame: Frame,
    prefix: Vec<Moments>,
}

impl<'a> SpanFitter<'a> {
    fn new(pts: &'a [[f64; 2]]) -> Option<SpanFitter<'a>> {
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
        let my = pts.iter().map(|p| p[1]).sum::<f64>() / n;
        let r2 = pts
            .iter()
            .map(|p| (p[0] - mx).powi(2) + (p[1] - my).powi(2))
            .sum::<f64>()
            / n;
        if !(r2.is_finite() && r2 > 1e-12) {
            return None;
        }
        let frame = Frame {
            mx,
            my,
            s: std::f64::consts::SQRT_2 / r2.sqrt(),
        };
        let mut prefix = Vec::with_capacity(pts.len() + 1);
        let mut acc = Moments::default();
        prefix.push(acc);
        for q in pts {
            acc.add(&frame, *q);
            prefix.push(acc);
        }
        Some(SpanFitter { pts, frame, prefix })
    }

    /// Fit of `pts[a..=b]`.
    fn fit(&self, a: usize, b: usize) -> Option<EllipseFit> {
        let m = self.prefix[b + 1].sub(&self.prefix[a]);
        let conic = conic_from_moments(&m, &self.frame)?;
        finish_ellipse(conic, &self.pts[a..=b])
    }

    fn arc(&self, a: usize, b: usize, p: &FeatureParams, min_cov: f64) -> Option<ArcCand> {
        if b + 1 < a + 8 {
            return None;
        }
        accept_arc(self.fit(a, b)?, &self.pts[a..=b], p, min_cov)
    }
}

/// Douglas–Peucker breakpoints of `pts[a..=b]` (returns sorted indices, including a and b).
fn dp(pts: &[[f64; 2]], tol: f64) -> Vec<usize> {
    let n = pts.len();
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    let mut stack = vec![(0usize, n - 1)];
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (pts[a], pts[b]);
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let len = dx.hypot(dy);
        let mut best = (0.0, a);
        for (k, q) in pts.iter().enumerate().take(b).skip(a + 1) {
            let d = if len > 1e-9 {
                ((q[0] - pa[0]) * dy - (q[1] - pa[1]) * dx).abs() / len
            } else {
                (q[0] - pa[0]).hypot(q[1] - pa[1])
            };
            if d > best.0 {
                best = (d, k);
            }
        }
        if best.0 > tol {
            keep[best.1] = true;
            stack.push((a, best.1));
            stack.push((best.1, b));
        }
    }
    (0..n).filter(|&i| keep[i]).collect()
}

fn turn(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
    let (vx, vy) = (c[0] - b[0], c[1] - b[1]);
    (ux * vy - uy * vx).atan2(ux * vx + uy * vy)
}

/// Splits one chain and appends its line and arc candidates.
pub(super) fn split_chain(
    pts: &[[f64; 2]],
    closed: bool,
    p: &FeatureParams,
    lines: &mut Vec<LineCand>,
    arcs: &mut Vec<ArcCand>,
) {
    if pts.len() < 8 {
        return;
    }
    // A closed chain may be one whole ellipse (an unoccluded hole or rim).
    if closed && pts.len() >= 8 {
        if let Some(arc) = try_arc(pts, p, 300.0) {
            arcs.push(arc);
            return;
        }
    }
    let seq: Vec<[f64; 2]> = if closed {
        // Start at the sharpest corner of a first polyline, so that no
        // segment straddles the artificial start point.
        let mut s = pts.to_vec();
        s.push(pts[0]);
        let bp = dp(&s, p.split_tolerance_px);
        let mut start = 0;
        let mut sharp = -1.0;
        let m = bp.len() - 1; // bp[m] is the copy of point 0
        for k in 0..m {
            let prev = if k == 0 { bp[m - 1] } else { bp[k - 1] };
            let t = turn(s[prev], s[bp[k]], s[bp[k + 1]]).abs();
            if t > sharp {
                sharp = t;
                start = bp[k];
            }
        }
        let n = pts.len();
        let mut r: Vec<[f64; 2]> = (0..n).map(|i| pts[(start + i) % n]).collect();
        r.push(pts[start]);
        r
    } else {
        pts.to_vec()
    };
    let bp = dp(&seq, p.split_tolerance_px);
    let nseg = bp.len() - 1;
    // Signed turn at each interior breakpoint (between segment k-1 and k).
    let turns: Vec<f64> = (1..nseg)
        .map(|k| turn(seq[bp[k - 1]], seq[bp[k]], seq[bp[k + 1]]))
        .collect();
    let max_turn = 75f64.to_radians();
    let in_arc = |i: usize, j: usize| -> bool {
        // Segments i..=j form a convex run.
        if j == i {
            return true;
        }
        let s0 = turns[i].signum();
        (i..j).all(|k| turns[k].signum() == s0 && turns[k].abs() <= max_turn)
    };
    let npts = seq.len();
    let Some(fitter) = SpanFitter::new(&seq) else {
        return;
    };
    // Model choice between a line and an arc, per polyline segment: a
    // segment long enough to be a line is straight for an ellipse fitted
    // over it when its own line explains its points clearly better (RMS at
    // most half the ellipse's); no arc may take a straight segment (a rounded
    // corner and the straight side after it otherwise fit one elongated
    // ellipse within tolerance, and the side is lost). The factor 2 leaves
    // short pieces of large circles, where line and ellipse agree within
    // noise, to the arc.
    let seg_lines: Vec<Option<LineCand>> = (0..nseg)
        .map(|k| {
            let (a, b) = (seq[bp[k]], seq[bp[k + 1]]);
            if (b[0] - a[0]).hypot(b[1] - a[1]) < p.min_line_length_px {
                return None;
            }
            line_from(&seq[bp[k]..=bp[k + 1]], p)
        })
        .collect();
    let straight = |k: usize, fit: &EllipseFit| -> bool {
        seg_lines[k].as_ref().is_some_and(|l| {
            sampson_stats(&fit.conic, &l.pts).is_none_or(|(rms, _)| 2.0 * l.fit.rms_px <= rms)
        })
    };
    let mut used = vec![false; npts];
    let mut free_from = 0usize; // first point not consumed by an arc
    let mut i = 0;
    while i < nseg {
        // Seed: the shortest run i..=j that is an acceptable arc.
        let s0 = bp[i].max(free_from);
        let mut found = None;
        let mut j = i + 1;
        while j < nseg && in_arc(i, j) {
            let span = &seq[s0..=bp[j]];
            match fitter.fit(s0, bp[j]) {
                Some(f) if f.rms_px <= p.ellipse_max_rms_px && f.max_px <= p.ellipse_max_dev_px => {
                    if let Some(a) = accept_arc(f, span, p, p.min_arc_deg) {
                        // The span holds segments i..j; a straight one stays
                        // straight in any longer run.
                        if !(i..j).any(|k| straight(k, &a.fit)) {
                            found = Some((j, a));
                        }
                        break;
                    }
                }
                // Adding more segments will not make the fit better.
                Some(_) => break,
                None => {}
            }
            j += 1;
        }
        let Some((mut j, mut arc)) = found else {
            i += 1;
            continue;
        };
        // Grow by whole segments while the run stays convex and one ellipse fits.
        while j + 1 < nseg && in_arc(i, j + 1) {
            match fitter.arc(s0, bp[j + 1], p, p.min_arc_deg) {
                // The new segment is j (the span now ends at its end).
                Some(a) if !straight(j, &a.fit) => {
                    arc = a;
                    j += 1;
                }
                _ => break,
            }
        }
        // Then point by point at both ends, while points stay on the ellipse.
        let (mut s, mut e) = (s0, bp[j]);
        let tol = (3.0 * arc.fit.rms_px).max(0.25);
        let on = |q: [f64; 2]| sampson_stats(&arc.fit.conic, &[q]).is_some_and(|(_, d)| d <= tol);
        // Into a straight segment (forwards j, backwards i − 1; judged by
        // the ellipse fitted over it too) only while the ellipse explains a
        // point better than the segment's line.
        let line_of = |k: usize, fit: Option<EllipseFit>| {
            let l = seg_lines[k].as_ref()?;
            fit.is_none_or(|f| straight(k, &f)).then_some(l.fit.line)
        };
        let better = |q: [f64; 2], l: Option<nalgebra::Vector3<f64>>| match l {
            None => true,
            Some(l) => sampson_stats(&arc.fit.conic, &[q])
                .is_some_and(|(_, d)| d < (l.x * q[0] + l.y * q[1] + l.z).abs()),
        };
        let fwd = (j < nseg)
            .then(|| line_of(j, fitter.fit(s0, bp[j + 1])))
            .flatten();
        while e + 1 < npts && on(seq[e + 1]) && better(seq[e + 1], fwd) {
            e += 1;
        }
        let bwd = (i > 0 && s0 == bp[i])
            .then(|| line_of(i - 1, fitter.fit(bp[i - 1], bp[j])))
            .flatten();
        while s > free_from && on(seq[s - 1]) && better(seq[s - 1], bwd) {
            s -= 1;
        }
        if (s, e) != (s0, bp[j]) {
            if let Some(a) = fitter.arc(s, e, p, p.min_arc_deg) {
                arc = a;
            } else {
                (s, e) = (s0, bp[j]);
            }
        }
        // Final fit of the accepted span in its own conditioning frame.
        if let Some(a) = try_arc(&seq[s..=e], p, p.min_arc_deg) {
            arc = a;
        }
        for u in used.iter_mut().take(e + 1).skip(s) {
            *u = true;
        }
        arcs.push(arc);
        free_from = e + 1;
        // Continue with the segment holding the first free point.
        i = (0..nseg).find(|&k| bp[k + 1] > free_from).unwrap_or(nseg);
        if i < nseg && bp[i + 1] <= free_from + 1 {
            i += 1;
        }
    }
    for k in 0..nseg {
        // Longest run of free points in the segment.
        let (mut best, mut run_start) = ((0, 0), None);
        for (q, &u) in used.iter().enumerate().take(bp[k + 1] + 1).skip(bp[k]) {
            if !u {
                let st = *run_start.get_or_insert(q);
                if q + 1 - st > best.1 - best.0 {
                    best = (st, q + 1);
                }
            } else {
                run_start = None;
            }
        }
        if best.1 > best.0 {
            if let Some(l) = line_from(&seq[best.0..best.1], p) {
                lines.push(l);
            }
        }
    }
}

/// TLS line over a span, ends trimmed of points that bend away; `None` when
/// too short or too rough.
fn line_from(span: &[[f64; 2]], p: &FeatureParams) -> Option<LineCand> {
    let (a, b) = (span[0], span[span.len() - 1]);
    if (b[0] - a[0]).hypot(b[1] - a[1]) < p.min_line_length_px || span.len() < 4 {
        return None;
    }
    let mut lo = 0;
    let mut hi = span.len();
    let mut fit = fit_line(span)?;
    for _ in 0..3 {
        let lim = (2.5 * fit.rms_px).max(0.25);
        let d = |q: &[f64; 2]| (fit.line.x * q[0] + fit.line.y * q[1] + fit.line.z).abs();
        let (lo0, hi0) = (lo, hi);
        while hi - lo > 4 && d(&span[lo]) > lim {
            lo += 1;
        }
        while hi - lo > 4 && d(&span[hi - 1]) > lim {
            hi -= 1;
        }
        if (lo, hi) == (lo0, hi0) {
            break;
        }
        fit = fit_line(&span[lo..hi])?;
    }
    (fit.rms_px <= p.line_max_rms_px && fit.length_px() >= p.min_line_length_px).then(|| LineCand {
        fit,
        pts: span[lo..hi].to_vec(),
    })
}

/// Merges arcs that lie on one ellipse (greedy, largest support first).
pub(super) fn merge_arcs(mut arcs: Vec<ArcCand>, p: &FeatureParams) -> Vec<ArcCand> {
    arcs.sort_by_key(|a| std::cmp::Reverse(a.pts.len()));
    let mut out: Vec<ArcCand> = Vec::with_capacity(arcs.len());
    let mut taken = vec![false; arcs.len()];
    for i in 0..arcs.len() {
        if taken[i] {
            continue;
        }
        taken[i] = true;
        let mut cur = ArcCand {
            fit: arcs[i].fit,
            coverage: arcs[i].coverage,
            pts: std::mem::take(&mut arcs[i].pts),
        };
        loop {
            let mut merged_any = false;
            for j in 0..arcs.len() {
                if taken[j] {
                    continue;
                }
                let (e, f) = (&cur.fit.ellipse, &arcs[j].fit.ellipse);
                let dc = (e.center[0] - f.center[0]).hypot(e.center[1] - f.center[1]);
                // Cheap gate: centres and sizes roughly agree (arcs' own fits may be poor).
                if dc > e.semi_axes[0].max(f.semi_axes[0]) + 3.0
                    || f.semi_axes[0] > 2.0 * e.semi_axes[0] + 3.0
                    || e.semi_axes[0] > 2.0 * f.semi_axes[0] + 3.0
                {
                    continue;
                }
                let mut union = cur.pts.clone();
                union.extend_from_slice(&arcs[j].pts);
                if let Some(a) = try_arc(&union, p, 0.0) {
                    if a.coverage > cur.coverage {
                        cur = a;
                        taken[j] = true;
                        merged_any = true;
                    }
                }
            }
            if !merged_any {
                break;
            }
        }
        out.push(cur);
    }
    out
}

/// Merges collinear segments (greedy, longest first).
pub(super) fn merge_lines(mut lines: Vec<LineCand>, p: &FeatureParams) -> Vec<LineCand> {
    lines.sort_by(|a, b| b.fit.length_px().total_cmp(&a.fit.length_px()));
    let cos_max = p.merge_angle_deg.to_radians().cos();
    let mut taken = vec![false; lines.len()];
    let mut out: Vec<LineCand> = Vec::with_capacity(lines.len());
    for i in 0..lines.len() {
        if taken[i] {
            continue;
        }
        taken[i] = true;
        let mut cur = LineCand {
            fit: lines[i].fit,
            pts: std::mem::take(&mut lines[i].pts),
        };
        loop {
            let mut merged_any = false;
            for j in 0..lines.len() {
                if taken[j] {
                    continue;
                }
                let (f, g) = (&cur.fit, &lines[j].fit);
                let cosang =
                    (f.direction[0] * g.direction[0] + f.direction[1] * g.direction[1]).abs();
                if cosang < cos_max {
                    continue;
                }
                let dist =
                    |l: &LineFit, q: [f64; 2]| (l.line.x * q[0] + l.line.y * q[1] + l.line.z).abs();
                let [g0, g1] = g.endpoints();
                let [f0, f1] = f.endpoints();
                if dist(f, g0) > p.merge_offset_px
                    || dist(f, g1) > p.merge_offset_px
                    || dist(g, f0) > p.merge_offset_px
                    || dist(g, f1) > p.merge_offset_px
                {
                    continue;
                }
                // Gap along the current line's direction.
                let t = |q: [f64; 2]| {
                    (q[0] - f.centroid[0]) * f.direction[0]
                        + (q[1] - f.centroid[1]) * f.direction[1]
                };
                let (ga, gb) = {
                    let (a, b) = (t(g0), t(g1));
                    (a.min(b), a.max(b))
                };
                let gap = (ga - f.extent[1]).max(f.extent[0] - gb);
                if gap > p.merge_gap_px {
                    continue;
                }
                let mut union = cur.pts.clone();
                union.extend_from_slice(&lines[j].pts);
                // Keep the support ordered along the line.
                let dir = f.direction;
                union.sort_by(|a, b| {
                    (a[0] * dir[0] + a[1] * dir[1]).total_cmp(&(b[0] * dir[0] + b[1] * dir[1]))
                });
                if let Some(nf) = fit_line(&union) {
                    if nf.rms_px <= p.line_max_rms_px {
                        cur = LineCand {
                            fit: nf,
                            pts: union,
                        };
                        taken[j] = true;
                        merged_any = true;
                    }
                }
            }
            if !merged_any {
                break;
            }
        }
        out.push(cur);
    }
    out
}
