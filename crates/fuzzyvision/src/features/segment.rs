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
use super::trim::trim_to_core;
use super::FeatureParams;

/// A line candidate with its support: the points `store[pts[0]..pts[1]]`
/// of one point store shared by all candidates of an image (no allocation
/// per candidate, of which a textured scene has about 4000).
#[derive(Clone, Copy)]
pub(super) struct LineCand {
    pub fit: LineFit,
    pub pts: [usize; 2],
}

impl LineCand {
    /// The candidate of `fit` with support `span`, appended to `store`.
    fn stored(fit: LineFit, span: &[[f64; 2]], store: &mut Vec<[f64; 2]>) -> LineCand {
        let start = store.len();
        store.extend_from_slice(span);
        LineCand {
            fit,
            pts: [start, store.len()],
        }
    }

    /// The support in `store`.
    pub fn support<'a>(&self, store: &'a [[f64; 2]]) -> &'a [[f64; 2]] {
        &store[self.pts[0]..self.pts[1]]
    }
}

/// An arc candidate with its support.
pub(super) struct ArcCand {
    pub fit: EllipseFit,
    pub coverage: f64,
    pub pts: Vec<[f64; 2]>,
}

/// Chains with fewer points give no arc and no line of their own (but may
/// give a short piece, see [`MIN_PIECE_POINTS`]).
pub(super) const MIN_CHAIN_POINTS: usize = 8;

/// Fewest points of a short piece: a straight run shorter than a line, which
/// takes part in the collinear merge only.
pub(super) const MIN_PIECE_POINTS: usize = 4;

/// Shortest short piece (distance between its end points), pixels.
const MIN_PIECE_PX: f64 = 3.0;

/// Largest distance of a short piece's end points from the line that absorbs it, pixels.
const PIECE_OFFSET_PX: f64 = 1.0;

/// Largest angle between a short piece and the line that absorbs it (the
/// direction of a few points is poorly determined; the offset test decides), degrees.
const PIECE_ANGLE_DEG: f64 = 20.0;

/// Short pieces of chains too short to be split: a line piece when straight.
pub(super) fn short_chain_piece(
    pts: &[[f64; 2]],
    p: &FeatureParams,
    store: &mut Vec<[f64; 2]>,
) -> Option<LineCand> {
    line_from(pts, p, MIN_PIECE_PX, store)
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
    let a = accept_arc(fit_ellipse(pts)?, pts, p, min_cov)?;
    Some(ArcCand {
        fit: a.fit,
        coverage: a.coverage,
        pts: pts.to_vec(),
    })
}

/// An accepted ellipse fit with its coverage; its points are copied only
/// once it is kept (the segmentation tries many spans).
#[derive(Clone, Copy)]
struct ArcFit {
    fit: EllipseFit,
    coverage: f64,
}

fn accept_arc(
    fit: EllipseFit,
    pts: &[[f64; 2]],
    p: &FeatureParams,
    min_cov: f64,
) -> Option<ArcFit> {
    if pts.len() < 8 || !ellipse_ok(&fit, p) {
        return None;
    }
    let coverage = coverage_deg(&fit.ellipse, pts, max_gap_deg(&fit));
    (coverage >= min_cov).then_some(ArcFit { fit, coverage })
}

/// Buffers of [`split_chain`], kept across chains (no allocation per chain).
#[derive(Default)]
pub(super) struct Scratch {
    seq: Vec<[f64; 2]>,
    keep: Vec<bool>,
    stack: Vec<(usize, usize)>,
    bp: Vec<usize>,
    turns: Vec<f64>,
    used: Vec<bool>,
    seg_lines: Vec<Option<SpanLine>>,
    prefix: Vec<Moments>,
}

/// A line fitted to `seq[lo..hi]` of the current chain.
#[derive(Clone, Copy)]
struct SpanLine {
    fit: LineFit,
    lo: usize,
    hi: usize,
}

/// Ellipse fits of spans of one chain in O(1) moments (prefix sums in one
/// conditioning frame per chain) plus one residual pass over the span.
/// The prefix sums are extended only as far as a fit needs them (about
/// half of a textured scene's chain points are never in a fitted span:
/// straight chains try no arc at all); they are the same sums either way.
struct SpanFitter<'a> {
    pts: &'a [[f64; 2]],
    frame: Frame,
    prefix: &'a mut Vec<Moments>,
}

impl<'a> SpanFitter<'a> {
    /// The fitter of `pts`, its prefix sums kept in `prefix`.
    fn new(pts: &'a [[f64; 2]], prefix: &'a mut Vec<Moments>) -> Option<SpanFitter<'a>> {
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
        prefix.clear();
        prefix.reserve(pts.len() + 1);
        prefix.push(Moments::default());
        Some(SpanFitter { pts, frame, prefix })
    }

    /// Fit of `pts[a..=b]`.
    fn fit(&mut self, a: usize, b: usize) -> Option<EllipseFit> {
        // Prefix sums up to point `b` (the running sum continued).
        if self.prefix.len() < b + 2 {
            let mut acc = self.prefix[self.prefix.len() - 1];
            for q in &self.pts[self.prefix.len() - 1..=b] {
                acc.add(&self.frame, *q);
                self.prefix.push(acc);
            }
        }
        let m = self.prefix[b + 1].sub(&self.prefix[a]);
        let conic = conic_from_moments(&m, &self.frame)?;
        finish_ellipse(conic, &self.pts[a..=b])
    }

    fn arc(&mut self, a: usize, b: usize, p: &FeatureParams, min_cov: f64) -> Option<ArcFit> {
        if b + 1 < a + 8 {
            return None;
        }
        accept_arc(self.fit(a, b)?, &self.pts[a..=b], p, min_cov)
    }
}

/// Douglas–Peucker breakpoints of `pts` into `out` (sorted indices,
/// including the first and the last); `keep` and `stack` are work buffers.
fn dp(
    pts: &[[f64; 2]],
    tol: f64,
    keep: &mut Vec<bool>,
    stack: &mut Vec<(usize, usize)>,
    out: &mut Vec<usize>,
) {
    let n = pts.len();
    out.clear();
    if n == 0 {
        return;
    }
    keep.clear();
    keep.resize(n, false);
    keep[0] = true;
    keep[n - 1] = true;
    stack.clear();
    stack.push((0usize, n - 1));
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (pts[a], pts[b]);
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let mut best = (0.0, a);
        if len > 1e-9 {
            // The farthest point from the chord: largest |cross product|,
            // divided by the chord's length once.
            for (k, q) in pts.iter().enumerate().take(b).skip(a + 1) {
                let c = ((q[0] - pa[0]) * dy - (q[1] - pa[1]) * dx).abs();
                if c > best.0 {
                    best = (c, k);
                }
            }
            best.0 /= len;
        } else {
            for (k, q) in pts.iter().enumerate().take(b).skip(a + 1) {
                let d = (q[0] - pa[0]).hypot(q[1] - pa[1]);
                if d > best.0 {
                    best = (d, k);
                }
            }
        }
        if best.0 > tol {
            keep[best.1] = true;
            stack.push((a, best.1));
            stack.push((best.1, b));
        }
    }
    out.extend((0..n).filter(|&i| keep[i]));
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
    scratch: &mut Scratch,
    lines: &mut Vec<LineCand>,
    store: &mut Vec<[f64; 2]>,
    arcs: &mut Vec<ArcCand>,
) {
    if pts.len() < MIN_CHAIN_POINTS {
        return;
    }
    let Scratch {
        seq: seq_buf,
        keep,
        stack,
        bp,
        turns,
        used,
        seg_lines,
        prefix,
    } = scratch;
    // A closed chain may be one whole ellipse (an unoccluded hole or rim).
    if closed {
        if let Some(arc) = try_arc(pts, p, 300.0) {
            arcs.push(arc);
            return;
        }
    }
    let seq: &[[f64; 2]] = if closed {
        // Start at the sharpest corner of a first polyline, so that no
        // segment straddles the artificial start point.
        let s = seq_buf;
        s.clear();
        s.extend_from_slice(pts);
        s.push(pts[0]);
        dp(s, p.split_tolerance_px, keep, stack, bp);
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
        s.clear();
        s.extend((0..n).map(|i| pts[(start + i) % n]));
        s.push(pts[start]);
        s
    } else {
        pts
    };
    dp(seq, p.split_tolerance_px, keep, stack, bp);
    let bp = &bp[..];
    let nseg = bp.len() - 1;
    // Signed turn at each interior breakpoint (between segment k-1 and k).
    turns.clear();
    turns.extend((1..nseg).map(|k| turn(seq[bp[k - 1]], seq[bp[k]], seq[bp[k + 1]])));
    let turns = &turns[..];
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
    let Some(mut fitter) = SpanFitter::new(seq, prefix) else {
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
    seg_lines.clear();
    seg_lines.extend((0..nseg).map(|k| {
        let (a, b) = (seq[bp[k]], seq[bp[k + 1]]);
        if (b[0] - a[0]).hypot(b[1] - a[1]) < p.min_line_length_px {
            return None;
        }
        let (fit, lo, hi) = line_fit(&seq[bp[k]..=bp[k + 1]], p, p.min_line_length_px)?;
        Some(SpanLine {
            fit,
            lo: bp[k] + lo,
            hi: bp[k] + hi,
        })
    }));
    let seg_lines = &mut seg_lines[..];
    let straight = |seg_lines: &[Option<SpanLine>], k: usize, fit: &EllipseFit| -> bool {
        seg_lines[k].as_ref().is_some_and(|l| {
            sampson_stats(&fit.conic, &seq[l.lo..l.hi])
                .is_none_or(|(rms, _)| 2.0 * l.fit.rms_px <= rms)
        })
    };
    used.clear();
    used.resize(npts, false);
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
                        if !(i..j).any(|k| straight(seg_lines, k, &a.fit)) {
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
                Some(a) if !straight(seg_lines, j, &a.fit) => {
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
            fit.is_none_or(|f| straight(seg_lines, k, &f))
                .then_some(l.fit.line)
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
        let span = &seq[s..=e];
        if let Some(a) = fit_ellipse(span).and_then(|f| accept_arc(f, span, p, p.min_arc_deg)) {
            arc = a;
        }
        for u in used.iter_mut().take(e + 1).skip(s) {
            *u = true;
        }
        arcs.push(ArcCand {
            fit: arc.fit,
            coverage: arc.coverage,
            pts: span.to_vec(),
        });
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
            // Pieces shorter than a line are kept too: they only take part in
            // the collinear merge (texture junctions cut part contours into
            // short pieces), and are dropped unless merged into a line.
            // The whole segment free: its line is already fitted (a line
            // at least `min_line_length_px` long is one of at least `MIN_PIECE_PX`).
            let whole = (best.0, best.1) == (bp[k], bp[k + 1] + 1);
            if let Some(l) = seg_lines[k].take().filter(|_| whole) {
                let (fit, lo, hi) = trim(p, seq, l.fit, l.lo, l.hi);
                lines.push(LineCand::stored(fit, &seq[lo..hi], store));
            } else if let Some(l) = line_from(&seq[best.0..best.1], p, MIN_PIECE_PX, store) {
                lines.push(l);
            }
        }
    }
}

/// TLS line over a span, ends trimmed of points that bend away; `None` when
/// shorter than `min_len` or too rough.
fn line_from(
    span: &[[f64; 2]],
    p: &FeatureParams,
    min_len: f64,
    store: &mut Vec<[f64; 2]>,
) -> Option<LineCand> {
    let (fit, lo, hi) = line_fit(span, p, min_len)?;
    let (fit, lo, hi) = trim(p, span, fit, lo, hi);
    Some(LineCand::stored(fit, &span[lo..hi], store))
}

/// [`trim_to_core`] when `trim_bent_line_ends` is on.
fn trim(
    p: &FeatureParams,
    span: &[[f64; 2]],
    fit: LineFit,
    lo: usize,
    hi: usize,
) -> (LineFit, usize, usize) {
    if p.trim_bent_line_ends {
        trim_to_core(span, fit, lo, hi)
    } else {
        (fit, lo, hi)
    }
}

/// The fit of [`line_from`] and the trimmed range `lo..hi` of `span` it is fitted to.
fn line_fit(span: &[[f64; 2]], p: &FeatureParams, min_len: f64) -> Option<(LineFit, usize, usize)> {
    if span.len() < MIN_PIECE_POINTS {
        return None;
    }
    let (a, b) = (span[0], span[span.len() - 1]);
    if (b[0] - a[0]).hypot(b[1] - a[1]) < min_len {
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
    (fit.rms_px <= p.line_max_rms_px && fit.length_px() >= min_len).then_some((fit, lo, hi))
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
                let near = e.semi_axes[0].max(f.semi_axes[0]) + 3.0;
                let (dx, dy) = (e.center[0] - f.center[0], e.center[1] - f.center[1]);
                // (hypot ≥ max(|dx|, |dy|): this skips only pairs the gate below rejects.)
                if dx.abs().max(dy.abs()) > near {
                    continue;
                }
                let dc = dx.hypot(dy);
                // Cheap gate: centres and sizes roughly agree (arcs' own fits may be poor).
                if dc > near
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

/// `v` as an unsigned integer in the order of [`f64::total_cmp`].
fn total_order_key(v: f64) -> u64 {
    // `total_cmp` compares the bits as signed integers after flipping all
    // but the sign bit of negative values; the sign bit flipped makes that
    // an unsigned order.
    let b = v.to_bits() as i64;
    ((b ^ (((b >> 63) as u64) >> 1) as i64) as u64) ^ (1 << 63)
}

/// Sums of a point set about a fixed origin: TLS fits of unions in O(1)
/// (and, in `trim.rs`, of growing point sets without a second pass).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct LineSums {
    /// Number of points.
    pub(super) n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl LineSums {
    /// Adds one point, in coordinates about the origin.
    pub(super) fn push(&mut self, x: f64, y: f64) {
        self.n += 1.0;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.sxy += x * y;
        self.syy += y * y;
    }

    /// The mean and the central second moments `[mx, my, cxx, cxy, cyy]`.
    fn moments(&self) -> [f64; 5] {
        let (mx, my) = (self.sx / self.n, self.sy / self.n);
        let cxx = self.sxx / self.n - mx * mx;
        let cxy = self.sxy / self.n - mx * my;
        let cyy = self.syy / self.n - my * my;
        [mx, my, cxx, cxy, cyy]
    }

    /// The moments when there are two points or more and they are not all
    /// one point (a spread the TLS direction is defined for).
    fn spread_moments(&self) -> Option<[f64; 5]> {
        if self.n < 2.0 {
            return None;
        }
        let m = self.moments();
        let spread = m[2] + m[4];
        (spread > 1e-18 && spread.is_finite()).then_some(m)
    }

    /// The TLS line `(nx, ny, c)` (unit normal, coordinates about the
    /// origin) and the RMS distance of the points from it.
    pub(super) fn tls_line(&self) -> Option<([f64; 3], f64)> {
        let m = self.spread_moments()?;
        let [mx, my, cxx, cxy, cyy] = m;
        let (s, c) = (0.5 * (2.0 * cxy).atan2(cxx - cyy)).sin_cos();
        let (nx, ny) = (-s, c);
        Some(([nx, ny, -(nx * mx + ny * my)], min_eigen_root(m)))
    }

    fn of(pts: &[[f64; 2]], o: [f64; 2]) -> LineSums {
        let mut s = LineSums::default();
        for q in pts {
            let (x, y) = (q[0] - o[0], q[1] - o[1]);
            s.sx += x;
            s.sy += y;
            s.sxx += x * x;
            s.sxy += x * y;
            s.syy += y * y;
        }
        // (Exact: the same value as adding 1 per point.)
        s.n = pts.len() as f64;
        s
    }

    fn add(&self, o: &LineSums) -> LineSums {
        LineSums {
            n: self.n + o.n,
            sx: self.sx + o.sx,
            sy: self.sy + o.sy,
            sxx: self.sxx + o.sxx,
            sxy: self.sxy + o.sxy,
            syy: self.syy + o.syy,
        }
    }

    /// The TLS line of the points (as [`fit_line`] computes it) with the
    /// direction oriented like `orient` and the extent of the projections of
    /// `ends` (the endpoints of the merged segments); `max_px` is the RMS.
    fn fit(&self, o: [f64; 2], ends: [[f64; 2]; 4], orient: [f64; 2]) -> Option<LineFit> {
        let [mx, my, cxx, cxy, cyy] = self.spread_moments()?;
        let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        let (sn, cs) = theta.sin_cos();
        let mut dir = [cs, sn];
        if dir[0] * orient[0] + dir[1] * orient[1] < 0.0 {
            dir = [-dir[0], -dir[1]];
        }
        let centroid = [mx + o[0], my + o[1]];
        let normal = [-dir[1], dir[0]];
        let cc = -(normal[0] * centroid[0] + normal[1] * centroid[1]);
        let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for q in ends {
            let t = (q[0] - centroid[0]) * dir[0] + (q[1] - centroid[1]) * dir[1];
            tmin = tmin.min(t);
            tmax = tmax.max(t);
        }
        let rms = self.tls_rms();
        Some(LineFit {
            line: nalgebra::Vector3::new(normal[0], normal[1], cc),
            centroid,
            direction: dir,
            rms_px: rms,
            max_px: rms,
            extent: [tmin, tmax],
        })
    }

    /// RMS orthogonal distance from the TLS line (the smaller eigenvalue of
    /// the covariance), pixels; what [`fit_line`] reports as `rms_px`.
    fn tls_rms(&self) -> f64 {
        min_eigen_root(self.moments())
    }
}

/// The root of the smaller eigenvalue of the covariance in `[mx, my, cxx,
/// cxy, cyy]`: the RMS orthogonal distance from the TLS line.
fn min_eigen_root([_, _, cxx, cxy, cyy]: [f64; 5]) -> f64 {
    let lam = 0.5 * (cxx + cyy) - (0.25 * (cxx - cyy).powi(2) + cxy * cxy).sqrt();
    lam.max(0.0).sqrt()
}

/// Merges collinear segments (greedy, longest first).
///
/// For each line (longest first), passes over the shorter ones absorb every
/// segment that passes the angle, offset and gap gates and keeps the union's
/// TLS RMS within `line_max_rms_px`, until a pass absorbs none. Candidates
/// come from two indices, each a superset of what can pass the gates, so the
/// lookup loses nothing: lines (≥ `min_line_length_px`) from an index by
/// direction and offset from a reference point ([`LineIndex`]: a line whose
/// end points are within the offset of the current line and whose direction
/// is within the merge angle has its own offset within a bound of the
/// current one), short pieces from a grid of their endpoints, searched in
/// the strip `±offset` around the current line extended by the piece gap at
/// both ends (a piece passing the gates has an endpoint in it: it is not
/// longer than the current line). The union's RMS is tested from point sums
/// before a union is built.
///
/// A merged line's support is appended to `store`.
pub(super) fn merge_lines(
    lines: Vec<LineCand>,
    store: &mut Vec<[f64; 2]>,
    p: &FeatureParams,
) -> Vec<LineCand> {
    // Longest first, ties in input order (the order of a stable sort),
    // sorting keys rather than moving the candidates: one integer per line
    // whose order is (length descending by `total_cmp`, index ascending).
    let mut order: Vec<u128> = lines
        .iter()
        .enumerate()
        .map(|(j, l)| (u128::from(!total_order_key(l.fit.length_px())) << 32) | j as u128)
        .collect();
    order.sort_unstable();
    let lines: Vec<LineCand> = order.iter().map(|&k| lines[k as u32 as usize]).collect();
    let cos_max = p.merge_angle_deg.to_radians().cos();
    let cos_piece = PIECE_ANGLE_DEG.to_radians().cos();
    let is_piece = |l: &LineFit| l.length_px() < p.min_line_length_px;
    let origin = lines.first().map_or([0.0, 0.0], |l| l.fit.centroid);
    // Point sums, computed when a union's RMS is first tested (most
    // segments never get that far; the same sums as computed up front).
    let mut sums: Vec<Option<LineSums>> = vec![None; lines.len()];
    // Lines by direction and offset; pieces (present in the first pass
    // only) by endpoint position.
    let line_index = LineIndex::new(&lines, |l| !is_piece(l));
    let grid = EndpointGrid::new(&lines, is_piece, EndpointGrid::PIECE_CELL_PX);
    let piece_off = PIECE_OFFSET_PX.min(p.merge_offset_px);
    let angle_max = p.merge_angle_deg.to_radians();
    // Lines come before pieces (sorted by length).
    let first_piece = lines.partition_point(|l| !is_piece(&l.fit));
    let mut taken = vec![false; lines.len()];
    // Candidates of a pass as a bit set over the (length-sorted) indices:
    // deduplicated and read in index order without a sort.
    let mut marks = vec![0u64; lines.len().div_ceil(64)];
    let mut out: Vec<LineCand> = Vec::with_capacity(lines.len());
    let mut cands: Vec<usize> = Vec::new();
    let mut absorbed_ids: Vec<usize> = Vec::new();
    for i in 0..lines.len() {
        if taken[i] {
            continue;
        }
        taken[i] = true;
        let mut cur = lines[i];
        // The current line's sums: those of `lines[i]` until it absorbs.
        let mut cur_sums: Option<LineSums> = None;
        absorbed_ids.clear();
        loop {
            // Untaken segments with an endpoint near the strip, in length order.
            let (mut wlo, mut whi) = (usize::MAX, 0usize);
            let mut push = |j: usize| {
                if !taken[j] {
                    marks[j / 64] |= 1 << (j % 64);
                    wlo = wlo.min(j / 64);
                    whi = whi.max(j / 64);
                }
            };
            // Lines: within the merge angle of the current one, or within
            // the piece angle when the current one is a piece (then only
            // the piece gates apply).
            let (angle, off) = if is_piece(&cur.fit) {
                (PIECE_ANGLE_DEG.to_radians().max(angle_max), piece_off)
            } else {
                (angle_max, p.merge_offset_px)
            };
            // (Past the first piece every line was a seed before: taken.)
            if i < first_piece {
                line_index.near(&cur.fit, angle, off, &mut push);
            }
            if p.merge_piece_gap_px > 0.0 {
                grid.near_strip(&cur.fit, piece_off, p.merge_piece_gap_px, &mut push);
            }
            cands.clear();
            for (w, word) in marks.iter_mut().enumerate().take(whi + 1).skip(wlo) {
                let mut bits = std::mem::take(word);
                while bits != 0 {
                    cands.push(64 * w + bits.trailing_zeros() as usize);
                    bits &= bits - 1;
                }
            }
            let mut merged_any = false;
            for &j in &cands {
                if taken[j] {
                    continue;
                }
                let (f, g) = (&cur.fit, &lines[j].fit);
                let dot = f.direction[0] * g.direction[0] + f.direction[1] * g.direction[1];
                let dist =
                    |l: &LineFit, q: [f64; 2]| (l.line.x * q[0] + l.line.y * q[1] + l.line.z).abs();
                let [g0, g1] = g.endpoints();
                let [f0, f1] = f.endpoints();
                // A short piece (either side) joins only with its end points
                // close to the other line, across a small gap. (Not by
                // polarity: the max-channel colour gradient flips along a
                // contour where the background's colour changes.)
                let pieces = is_piece(f) || is_piece(g);
                let (max_gap, off) = if pieces {
                    if dot.abs() < cos_piece || p.merge_piece_gap_px <= 0.0 {
                        continue;
                    }
                    (p.merge_piece_gap_px, PIECE_OFFSET_PX.min(p.merge_offset_px))
                } else {
                    if dot.abs() < cos_max {
                        continue;
                    }
                    (p.merge_gap_px, p.merge_offset_px)
                };
                if dist(f, g0) > off || dist(f, g1) > off {
                    continue;
                }
                // The reverse test only for a line whose direction is well determined.
                if !is_piece(g) && (dist(g, f0) > off || dist(g, f1) > off) {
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
                if gap > max_gap {
                    continue;
                }
                // The union's RMS from the sums first (with a hair of slack
                // for rounding; the exact fit below decides).
                // (Until it absorbs, the current line's sums are those of
                // `lines[i]`, which an earlier seed may have computed.)
                let cs = *cur_sums.get_or_insert_with(|| {
                    sums[i].unwrap_or_else(|| LineSums::of(cur.support(store), origin))
                });
                let sj =
                    *sums[j].get_or_insert_with(|| LineSums::of(lines[j].support(store), origin));
                let union_sums = cs.add(&sj);
                if union_sums.tls_rms() > p.line_max_rms_px {
                    continue;
                }
                // Absorb: the fit from the sums (extent from the four
                // endpoints); points are appended once at the end.
                let [f0, f1] = f.endpoints();
                let Some(nf) = union_sums.fit(origin, [f0, f1, g0, g1], f.direction) else {
                    continue;
                };
                cur.fit = nf;
                absorbed_ids.push(j);
                cur_sums = Some(union_sums);
                taken[j] = true;
                merged_any = true;
            }
            if !merged_any {
                break;
            }
        }
        if !absorbed_ids.is_empty() {
            // The union's support in merge order (not along the line),
            // appended to the store.
            let start = store.len();
            store.extend_from_within(cur.pts[0]..cur.pts[1]);
            for &j in &absorbed_ids {
                store.extend_from_within(lines[j].pts[0]..lines[j].pts[1]);
            }
            cur.pts = [start, store.len()];
            // Its exact fit, oriented like the fit from the sums.
            if let Some(nf) = fit_line(cur.support(store)) {
                cur.fit = nf.oriented_like(cur.fit.direction);
            }
        }
        out.push(cur);
    }
    out
}

/// Cells of segment endpoints, for the candidate lookup of [`merge_lines`].
struct EndpointGrid {
    cell: f64,
    x0: f64,
    y0: f64,
    gw: usize,
    gh: usize,
    /// CSR: `start[c]..start[c + 1]` indexes `items` of cell `c`.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl EndpointGrid {
    /// Cell size of the short-piece grid (the strip searched is the
    /// current line's extent plus the piece gap, ±1 px), pixels.
    const PIECE_CELL_PX: f64 = 16.0;

    /// The grid of the endpoints of the lines for which `keep` holds.
    fn new(lines: &[LineCand], keep: impl Fn(&LineFit) -> bool, cell: f64) -> EndpointGrid {
        let ends: Vec<Option<[[f64; 2]; 2]>> = lines
            .iter()
            .map(|l| keep(&l.fit).then(|| l.fit.endpoints()))
            .collect();
        let [x0, y0, x1, y1] = bounding_box(ends.iter().flatten().flatten().copied());
        if !ends.iter().any(Option::is_some) || !(x1 - x0).is_finite() || !(y1 - y0).is_finite() {
            return EndpointGrid {
                cell,
                x0: 0.0,
                y0: 0.0,
                gw: 1,
                gh: 1,
                start: vec![0, 0],
                items: vec![],
            };
        }
        // At most 4096 cells a side (larger spans get larger cells).
        let cell = cell.max((x1 - x0).max(y1 - y0) / 4096.0);
        let gw = ((x1 - x0) / cell) as usize + 1;
        let gh = ((y1 - y0) / cell) as usize + 1;
        let cell_of = |q: [f64; 2]| {
            let cx = (((q[0] - x0) / cell) as usize).min(gw - 1);
            let cy = (((q[1] - y0) / cell) as usize).min(gh - 1);
            cy * gw + cx
        };
        let mut count = vec![0u32; gw * gh + 1];
        for e in ends.iter().flatten() {
            let (a, b) = (cell_of(e[0]), cell_of(e[1]));
            count[a] += 1;
            if b != a {
                count[b] += 1;
            }
        }
        let mut start = vec![0u32; gw * gh + 1];
        for c in 0..gw * gh {
            start[c + 1] = start[c] + count[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; start[gw * gh] as usize];
        for (j, e) in ends.iter().enumerate() {
            let Some(e) = e else { continue };
            let (a, b) = (cell_of(e[0]), cell_of(e[1]));
            items[fill[a] as usize] = j as u32;
            fill[a] += 1;
            if b != a {
                items[fill[b] as usize] = j as u32;
                fill[b] += 1;
            }
        }
        EndpointGrid {
            cell,
            x0,
            y0,
            gw,
            gh,
            start,
            items,
        }
    }

    /// Calls `f` for every segment with an endpoint in a cell that may touch
    /// the strip `|distance from line| ≤ off`, along the line within its
    /// extent widened by `gap` at both ends (segments may repeat).
    fn near_strip(&self, line: &LineFit, off: f64, gap: f64, mut f: impl FnMut(usize)) {
        let (d, c) = (line.direction, line.centroid);
        // A cell touches the strip only if its centre is within half its
        // diagonal of it.
        let r = self.cell * std::f64::consts::FRAC_1_SQRT_2;
        let (lo, hi) = (line.extent[0] - gap - r, line.extent[1] + gap + r);
        let pad = off + r;
        let ext = |t: f64| [c[0] + t * d[0], c[1] + t * d[1]];
        let (pa, pb) = (ext(lo), ext(hi));
        let bx0 = pa[0].min(pb[0]) - pad;
        let bx1 = pa[0].max(pb[0]) + pad;
        let by0 = pa[1].min(pb[1]) - pad;
        let by1 = pa[1].max(pb[1]) + pad;
        let to_cell = |v: f64, o: f64, n: usize| -> Option<usize> {
            let k = ((v - o) / self.cell).floor();
            (k < n as f64).then(|| k.max(0.0) as usize)
        };
        let (Some(cx0), Some(cy0)) = (
            to_cell(bx0.max(self.x0), self.x0, self.gw),
            to_cell(by0.max(self.y0), self.y0, self.gh),
        ) else {
            return;
        };
        if bx1 < self.x0 || by1 < self.y0 {
            return;
        }
        let cx1 = to_cell(bx1, self.x0, self.gw).unwrap_or(self.gw - 1);
        let cy1 = to_cell(by1, self.y0, self.gh).unwrap_or(self.gh - 1);
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                let q = [
                    self.x0 + (cx as f64 + 0.5) * self.cell,
                    self.y0 + (cy as f64 + 0.5) * self.cell,
                ];
                let dist = (line.line.x * q[0] + line.line.y * q[1] + line.line.z).abs();
                let t = (q[0] - c[0]) * d[0] + (q[1] - c[1]) * d[1];
                if dist > pad || t < lo || t > hi {
                    continue;
                }
                let k = cy * self.gw + cx;
                for &j in &self.items[self.start[k] as usize..self.start[k + 1] as usize] {
                    f(j as usize);
                }
            }
        }
    }
}

/// Lines by direction and offset, for the candidate lookup of
/// [`merge_lines`]: bins of the direction angle θ ∈ [0, π), within a bin
/// sorted by the signed distance ρ = n·(m − o) of the line's endpoint
/// midpoint `m` from a reference point `o` (the centre of the midpoints'
/// bounding box), `n` the normal (−sin θ, cos θ).
///
/// A line `g` whose two endpoints lie within `off` of line `f`, at an angle
/// of at most `δ` from it, has its midpoint within `off` of `f`, so
/// `|n_f·(m_g − o) − ρ_f| ≤ off`, and `|n_g − n_f| ≤ δ` (through θ = 0 ≡ π
/// the normal flips: then `−n_g`), so `|±ρ_g − ρ_f| ≤ off + δ·R` with `R`
/// the largest `|m − o|`. [`LineIndex::near`] returns every line in that
/// window of the bins within `δ` of `θ_f`.
struct LineIndex {
    nbins: usize,
    bin_w: f64,
    o: [f64; 2],
    r: f64,
    /// CSR: `start[b]..start[b + 1]` indexes `items` of bin `b`, sorted by ρ.
    start: Vec<u32>,
    items: Vec<(f64, u32)>,
}

impl LineIndex {
    /// Narrowest bin, radians (the merge angle may be 0).
    const MIN_BIN_RAD: f64 = 0.25 * std::f64::consts::PI / 180.0;
    /// Bin width: the merge angle, so that a query looks at ≤ 3 bins.
    const BIN_RAD: f64 = 1.5 * std::f64::consts::PI / 180.0;

    fn theta_normal(l: &LineFit) -> (f64, [f64; 2]) {
        let th = l.direction[1]
            .atan2(l.direction[0])
            .rem_euclid(std::f64::consts::PI);
        let th = if th >= std::f64::consts::PI { 0.0 } else { th };
        let (s, c) = th.sin_cos();
        (th, [-s, c])
    }

    fn midpoint(l: &LineFit) -> [f64; 2] {
        let [a, b] = l.endpoints();
        [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])]
    }

    /// The index of the lines for which `keep` holds (and whose values are finite).
    fn new(lines: &[LineCand], keep: impl Fn(&LineFit) -> bool) -> LineIndex {
        let pi = std::f64::consts::PI;
        let nbins = ((pi / Self::BIN_RAD.max(Self::MIN_BIN_RAD)) as usize).clamp(1, 4096);
        let bin_w = pi / nbins as f64;
        let mut kept: Vec<(usize, f64, [f64; 2], [f64; 2])> = Vec::with_capacity(lines.len());
        kept.extend(
            lines
                .iter()
                .enumerate()
                .filter(|(_, l)| keep(&l.fit))
                .filter_map(|(j, l)| {
                    let (th, n) = Self::theta_normal(&l.fit);
                    let m = Self::midpoint(&l.fit);
                    (th.is_finite() && m[0].is_finite() && m[1].is_finite())
                        .then_some((j, th, n, m))
                }),
        );
        let [x0, y0, x1, y1] = bounding_box(kept.iter().map(|k| k.3));
        let o = if kept.is_empty() {
            [0.0, 0.0]
        } else {
            [0.5 * (x0 + x1), 0.5 * (y0 + y1)]
        };
        let mut r: f64 = 0.0;
        let mut count = vec![0u32; nbins + 1];
        let mut keyed: Vec<(usize, f64, u32)> = Vec::with_capacity(kept.len());
        for &(j, th, n, m) in &kept {
            let (dx, dy) = (m[0] - o[0], m[1] - o[1]);
            r = r.max(dx.hypot(dy));
            let b = ((th / bin_w) as usize).min(nbins - 1);
            count[b] += 1;
            keyed.push((b, n[0] * dx + n[1] * dy, j as u32));
        }
        let mut start = vec![0u32; nbins + 1];
        for b in 0..nbins {
            start[b + 1] = start[b] + count[b];
        }
        let mut fill = start.clone();
        let mut items = vec![(0.0, 0u32); keyed.len()];
        for &(b, rho, j) in &keyed {
            items[fill[b] as usize] = (rho, j);
            fill[b] += 1;
        }
        for b in 0..nbins {
            items[start[b] as usize..start[b + 1] as usize]
                .sort_unstable_by(|a, c| a.0.total_cmp(&c.0));
        }
        LineIndex {
            nbins,
            bin_w,
            o,
            r,
            start,
            items,
        }
    }

    /// Calls `f` for every indexed line that may have both endpoints within
    /// `off` of `line` at an angle of at most `angle` radians from it (a
    /// superset; lines may repeat).
    fn near(&self, line: &LineFit, angle: f64, off: f64, mut f: impl FnMut(usize)) {
        if self.items.is_empty() {
            return;
        }
        let (th, n) = Self::theta_normal(line);
        let c = line.centroid;
        let rho = n[0] * (c[0] - self.o[0]) + n[1] * (c[1] - self.o[1]);
        if !(th.is_finite() && rho.is_finite()) {
            return;
        }
        // Slack for rounding in the bounds.
        let delta = angle.min(std::f64::consts::FRAC_PI_2) + 1e-9;
        let tol = off + 2.0 * (0.5 * delta).sin() * self.r + 1e-6;
        let nb = self.nbins as i64;
        let lo = ((th - delta) / self.bin_w).floor() as i64;
        let hi = ((th + delta) / self.bin_w).floor() as i64;
        // At most every bin once per sign.
        let hi = hi.min(lo + 2 * nb);
        for k in lo..=hi {
            let b = k.rem_euclid(nb) as usize;
            // Through θ = 0 ≡ π the normal flips, and so does ρ.
            let sign = if (k - b as i64).rem_euclid(2 * nb) == 0 {
                1.0
            } else {
                -1.0
            };
            let (want_lo, want_hi) = if sign > 0.0 {
                (rho - tol, rho + tol)
            } else {
                (-rho - tol, -rho + tol)
            };
            let bin = &self.items[self.start[b] as usize..self.start[b + 1] as usize];
            let first = bin.partition_point(|e| e.0 < want_lo);
            for e in &bin[first..] {
                if e.0 > want_hi {
                    break;
                }
                f(e.1 as usize);
            }
        }
    }
}

/// `[x_min, y_min, x_max, y_max]` of `points` (infinite, min > max, when empty).
fn bounding_box(points: impl Iterator<Item = [f64; 2]>) -> [f64; 4] {
    points.fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |[x0, y0, x1, y1], p| [x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1])],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn total_order_key_orders_like_total_cmp() {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            12.5,
            12.500000000000002,
        ];
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..200 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            v.push(f64::from_bits(x));
        }
        for a in &v {
            for b in &v {
                assert_eq!(
                    total_order_key(*a).cmp(&total_order_key(*b)),
                    a.total_cmp(b),
                    "{a:e} {b:e}"
                );
            }
        }
    }
}
