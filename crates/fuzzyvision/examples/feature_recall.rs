//! Recall and accuracy of the feature stage against the simulator's ground truth.
//!
//! `cargo run --release -p fuzzyvision --example feature_recall -- [N_PER_KIND] [--list] [--why] [--no-trim]`
//!
//! `--no-trim` turns off `FeatureParams::trim_bent_line_ends` (on by default).
//!
//! `--list` prints every missed primitive (and every recovered line with
//! its angle error and coverage, to compare two runs line by line);
//! `--why` sorts the missed lines by cause: merge (the unmerged line
//! pieces — extraction with merging off — cover half the visible length, no
//! merged line does; "polluted" when a merged line lies on it but fails the
//! match test); otherwise edges missing
//! (edge points within 1 px with a gradient within 20° of the normal cover
//! less than half), broken chains (they do, but no single chain does), or
//! segmentation (one chain does, its line pieces do not).
//!
//! Scenes: the three presets (scene1, scene2, scene3; noise seed 1) plus
//! `N_PER_KIND` (default 20) random scenes of each kind (seeds 1..=N), so
//! 3 + 3N scenes (63 by default, 60 random). Groups: "plain" = scene1 and
//! scene3 kinds (plain table), "textured" = scene2 kind (wood, cloth or
//! clutter table).
//!
//! Ground truth counted: straight top-face boundary segments with
//! `visible_length_px ≥ 15`, and circles (holes and outer circles) with
//! `visible_arc_deg ≥ 120`, of instances whose visible fraction is > 0.
//!
//! A line is recovered when some fitted line has an angle within 2° of it,
//! both of its endpoints within 1.5 px of the true line, and overlaps the
//! true segment by at least half its visible length. The line angle error is that of the
//! best (smallest angle error) matching fitted line; the coverage of a
//! recovered line is the largest overlap of a matching fitted line with it,
//! as a fraction of its visible length (at most 1) — line end points matter
//! to recognition, and a change that recovers more lines but shortens them
//! shows here.
//!
//! A circle is recovered when some fitted ellipse has its centre within
//! `max(1.5 px, 0.15 · minor axis)` of the true ellipse centre and both
//! semi-axes within 15 % (+ 1 px). The centre error is the distance of the
//! nearest matching centre.
//!
//! Time: edges (`canny_rgb`) and features (`extract_from_edges`) per image,
//! one thread, best of 3 runs each of the calling thread's CPU time (on
//! unix; wall time elsewhere), so that time the process is descheduled on a
//! loaded machine does not count; the median over the scenes is reported.
//! Each group also prints an FNV-1a digest of every fitted feature (end
//! points, lines, conics, residuals, coverage and support, bit exact), to
//! show that a speed change leaves the output unchanged.

use fuzzyvision::edges::{canny_rgb, Edges};
use fuzzyvision::features::{extract_from_edges, FeatureParams, Features};
use fuzzyvision::timing::thread_time_seconds;
use fuzzyvision_sim::{render_scene, GroundTruth, Scene, SceneKind};

#[path = "common/feature_digest.rs"]
mod feature_digest;
use feature_digest::digest;

struct Tally {
    lines: usize,
    lines_found: usize,
    circles: usize,
    circles_found: usize,
    holes: usize,
    holes_found: usize,
    angle_err_deg: Vec<f64>,
    /// Of each recovered line: the largest overlap of a matching fitted line
    /// with the true segment, as a fraction of its visible length (at most 1).
    coverage: Vec<f64>,
    centre_err_px: Vec<f64>,
    edges_ms: Vec<f64>,
    features_ms: Vec<f64>,
    /// Fitted lines and ellipses per image.
    n_lines: Vec<f64>,
    n_ellipses: Vec<f64>,
    scenes: usize,
    /// FNV-1a digest of the features of every scene (see [`digest`]).
    digest: u64,
}

impl Default for Tally {
    fn default() -> Self {
        Tally {
            lines: 0,
            lines_found: 0,
            circles: 0,
            circles_found: 0,
            holes: 0,
            holes_found: 0,
            angle_err_deg: Vec::new(),
            coverage: Vec::new(),
            centre_err_px: Vec::new(),
            edges_ms: Vec::new(),
            features_ms: Vec::new(),
            n_lines: Vec::new(),
            n_ellipses: Vec::new(),
            scenes: 0,
            digest: 0xcbf2_9ce4_8422_2325,
        }
    }
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn score(truth: &GroundTruth, f: &Features, t: &mut Tally, list: bool, name: &str) {
    for inst in &truth.instances {
        if inst.visible_fraction <= 0.0 {
            continue;
        }
        for l in &inst.lines {
            if l.visible_length_px < 15.0 {
                continue;
            }
            t.lines += 1;
            let (dx, dy) = (l.p1_px[0] - l.p0_px[0], l.p1_px[1] - l.p0_px[1]);
            let len = dx.hypot(dy);
            if len <= 0.0 {
                continue;
            }
            let (ux, uy) = (dx / len, dy / len);
            let dist = |p: [f64; 2]| ((p[0] - l.p0_px[0]) * uy - (p[1] - l.p0_px[1]) * ux).abs();
            let along = |p: [f64; 2]| (p[0] - l.p0_px[0]) * ux + (p[1] - l.p0_px[1]) * uy;
            let need = 0.5 * l.visible_length_px;
            let mut best: Option<f64> = None;
            let mut cover: f64 = 0.0;
            for g in &f.lines {
                let (gx, gy) = (g.p1[0] - g.p0[0], g.p1[1] - g.p0[1]);
                let gl = gx.hypot(gy);
                if gl <= 0.0 {
                    continue;
                }
                let cosang = ((gx * ux + gy * uy) / gl).abs().min(1.0);
                let ang = cosang.acos().to_degrees();
                if ang > 2.0 || dist(g.p0) > 1.5 || dist(g.p1) > 1.5 {
                    continue;
                }
                let (a, b) = (along(g.p0), along(g.p1));
                let overlap = (a.max(b).min(len) - a.min(b).max(0.0)).max(0.0);
                if overlap < need {
                    continue;
                }
                cover = cover.max((overlap / l.visible_length_px).min(1.0));
                if best.is_none_or(|e| ang < e) {
                    best = Some(ang);
                }
            }
            match best {
                Some(e) => {
                    t.lines_found += 1;
                    t.angle_err_deg.push(e);
                    t.coverage.push(cover);
                    if list {
                        println!(
                            "  hit line {name} {} #{} {:?}->{:?} angle err {e:.3} coverage {cover:.3}",
                            inst.part, l.index, l.p0_px, l.p1_px
                        );
                    }
                }
                None => {
                    if list {
                        println!(
                            "  miss line {name} {} #{} {:?}->{:?} vis {:.0}/{:.0}",
                            inst.part, l.index, l.p0_px, l.p1_px, l.visible_length_px, l.length_px
                        );
                    }
                }
            }
        }
        for c in &inst.circles {
            if c.visible_arc_deg < 120.0 {
                continue;
            }
            t.circles += 1;
            if c.hole {
                t.holes += 1;
            }
            let tol_c = 1.5f64.max(0.15 * c.semi_axes_px[1]);
            let mut best: Option<f64> = None;
            for g in &f.ellipses {
                let d = (g.center[0] - c.centre_px[0]).hypot(g.center[1] - c.centre_px[1]);
                let ok_axes = (0..2).all(|k| {
                    (g.semi_axes[k] - c.semi_axes_px[k]).abs() <= 0.15 * c.semi_axes_px[k] + 1.0
                });
                if d <= tol_c && ok_axes && best.is_none_or(|b| d < b) {
                    best = Some(d);
                }
            }
            match best {
                Some(d) => {
                    t.circles_found += 1;
                    if c.hole {
                        t.holes_found += 1;
                    }
                    t.centre_err_px.push(d);
                }
                None => {
                    if list {
                        println!(
                            "  miss circle {name} {} #{} hole={} c={:?} axes={:?} arc {:.0}",
                            inst.part,
                            c.index,
                            c.hole,
                            c.centre_px,
                            c.semi_axes_px,
                            c.visible_arc_deg
                        );
                    }
                }
            }
        }
    }
}

/// Why missed lines were missed, in pipeline order (`--why`).
#[derive(Default)]
struct Why {
    /// Fewer than half the visible length has edge points on the line.
    edges: usize,
    /// Edges are there, but split over chains too short to give lines.
    chains: usize,
    /// One chain covers the line, but the segmentation gives no line pieces covering it.
    segmentation: usize,
    /// Unmerged line pieces cover it, but no single merged line does.
    merge: usize,
    /// Of `merge`: a merged line lies on it but fails the angle/offset test (polluted merge).
    merge_polluted: usize,
}

/// 1-px bins along a truth segment covered by `pts` (within 1 px, gradient ~normal when given).
struct Probe {
    p0: [f64; 2],
    u: [f64; 2],
    len: f64,
}

impl Probe {
    fn bins(&self) -> Vec<bool> {
        vec![false; self.len.ceil() as usize + 1]
    }
    fn mark(&self, bins: &mut [bool], x: f64, y: f64, g: Option<(f64, f64)>) {
        let (dx, dy) = (x - self.p0[0], y - self.p0[1]);
        let d = (dx * self.u[1] - dy * self.u[0]).abs();
        let t = dx * self.u[0] + dy * self.u[1];
        if d > 1.0 || t < 0.0 || t > self.len {
            return;
        }
        if let Some((gx, gy)) = g {
            let m = gx.hypot(gy);
            // |cos(gradient, normal)| ≥ cos 20°.
            if m <= 0.0 || ((gx * self.u[1] - gy * self.u[0]) / m).abs() < 0.94 {
                return;
            }
        }
        bins[t as usize] = true;
    }
    fn mark_segment(&self, bins: &mut [bool], a: [f64; 2], b: [f64; 2]) {
        let ta = (a[0] - self.p0[0]) * self.u[0] + (a[1] - self.p0[1]) * self.u[1];
        let tb = (b[0] - self.p0[0]) * self.u[0] + (b[1] - self.p0[1]) * self.u[1];
        let (lo, hi) = (ta.min(tb).max(0.0), ta.max(tb).min(self.len));
        let mut t = lo;
        while t <= hi {
            bins[t as usize] = true;
            t += 1.0;
        }
    }
    /// Line `g` passes the angle and offset test of a match.
    fn agrees(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let (gx, gy) = (b[0] - a[0], b[1] - a[1]);
        let gl = gx.hypot(gy);
        if gl <= 0.0 {
            return false;
        }
        let ang = ((gx * self.u[0] + gy * self.u[1]) / gl)
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        let dist =
            |p: [f64; 2]| ((p[0] - self.p0[0]) * self.u[1] - (p[1] - self.p0[1]) * self.u[0]).abs();
        ang <= 2.0 && dist(a) <= 1.5 && dist(b) <= 1.5
    }
    /// Line `g` lies roughly on the segment (for the polluted-merge case).
    fn near(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let mut bins = self.bins();
        self.mark_segment(&mut bins, a, b);
        let dist =
            |p: [f64; 2]| ((p[0] - self.p0[0]) * self.u[1] - (p[1] - self.p0[1]) * self.u[0]).abs();
        let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        bins.iter().filter(|&&b| b).count() as f64 >= 0.5 * self.len.min(10.0) && dist(mid) <= 3.0
    }
}

fn count(b: &[bool]) -> f64 {
    b.iter().filter(|&&v| v).count() as f64
}

/// Classifies each missed line of `missed` (indices as in `score`'s walk).
fn why(
    truth: &GroundTruth,
    edges: &Edges,
    raw: &Features,
    f: &Features,
    w: &mut Why,
    list: bool,
    name: &str,
) {
    for inst in &truth.instances {
        if inst.visible_fraction <= 0.0 {
            continue;
        }
        for l in &inst.lines {
            if l.visible_length_px < 15.0 || line_found(l, f) {
                continue;
            }
            let (dx, dy) = (l.p1_px[0] - l.p0_px[0], l.p1_px[1] - l.p0_px[1]);
            let len = dx.hypot(dy);
            if len <= 0.0 {
                continue;
            }
            let pr = Probe {
                p0: l.p0_px,
                u: [dx / len, dy / len],
                len,
            };
            let need = 0.5 * l.visible_length_px;
            let mut all = pr.bins();
            let mut best_chain: f64 = 0.0;
            for c in &edges.chains {
                let mut b = pr.bins();
                for p in &c.points {
                    pr.mark(
                        &mut b,
                        p.x.into(),
                        p.y.into(),
                        Some((p.gx.into(), p.gy.into())),
                    );
                }
                best_chain = best_chain.max(count(&b));
                for (a, v) in all.iter_mut().zip(&b) {
                    *a |= *v;
                }
            }
            let mut pieces = pr.bins();
            for g in raw.lines.iter().filter(|g| pr.agrees(g.p0, g.p1)) {
                pr.mark_segment(&mut pieces, g.p0, g.p1);
            }
            let cause = if count(&pieces) >= need {
                w.merge += 1;
                if f.lines
                    .iter()
                    .any(|g| pr.near(g.p0, g.p1) && !pr.agrees(g.p0, g.p1))
                {
                    w.merge_polluted += 1;
                    "merge(polluted)"
                } else {
                    "merge"
                }
            } else if count(&all) < need {
                w.edges += 1;
                "edges"
            } else if best_chain < need {
                w.chains += 1;
                "chains"
            } else {
                w.segmentation += 1;
                "segmentation"
            };
            if list {
                println!(
                    "  why {name} {} #{} {cause}: edges {:.0} best chain {:.0} pieces {:.0} of vis {:.0}",
                    inst.part, l.index, count(&all), best_chain, count(&pieces), l.visible_length_px
                );
            }
        }
    }
}

fn line_found(l: &fuzzyvision_sim::LineTruth, f: &Features) -> bool {
    let (dx, dy) = (l.p1_px[0] - l.p0_px[0], l.p1_px[1] - l.p0_px[1]);
    let len = dx.hypot(dy);
    if len <= 0.0 {
        return false;
    }
    let pr = Probe {
        p0: l.p0_px,
        u: [dx / len, dy / len],
        len,
    };
    f.lines.iter().any(|g| {
        if !pr.agrees(g.p0, g.p1) {
            return false;
        }
        let ta = (g.p0[0] - pr.p0[0]) * pr.u[0] + (g.p0[1] - pr.p0[1]) * pr.u[1];
        let tb = (g.p1[0] - pr.p0[0]) * pr.u[0] + (g.p1[1] - pr.p0[1]) * pr.u[1];
        (ta.max(tb).min(len) - ta.min(tb).max(0.0)).max(0.0) >= 0.5 * l.visible_length_px
    })
}

fn report(name: &str, t: &Tally) {
    println!(
        "{name:9} scenes {:3} | lines {:4}/{:4} recall {:.3} | circles {:3}/{:3} recall {:.3} (holes {}/{}) | \
         median angle err {:.3} deg (p90 {:.3}), coverage mean {:.3} (p10 {:.3}) | median centre err {:.3} px (p90 {:.3}) | \
         median edges {:.2} ms, features {:.2} ms, total {:.2} ms | \
         per image: {:.0} lines, {:.0} ellipses (mean) | digest {:016x}",
        t.scenes,
        t.lines_found,
        t.lines,
        t.lines_found as f64 / t.lines.max(1) as f64,
        t.circles_found,
        t.circles,
        t.circles_found as f64 / t.circles.max(1) as f64,
        t.holes_found,
        t.holes,
        median(&t.angle_err_deg),
        percentile(&t.angle_err_deg, 0.9),
        mean(&t.coverage),
        percentile(&t.coverage, 0.1),
        median(&t.centre_err_px),
        percentile(&t.centre_err_px, 0.9),
        median(&t.edges_ms),
        median(&t.features_ms),
        median(
            &t.edges_ms
                .iter()
                .zip(&t.features_ms)
                .map(|(a, b)| a + b)
                .collect::<Vec<_>>()
        ),
        mean(&t.n_lines),
        mean(&t.n_ellipses),
        t.digest,
    );
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let list = args.iter().any(|a| a == "--list");
    let explain = args.iter().any(|a| a == "--why");
    let n: u64 = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(20);
    // One thread for everything timed.
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()?;
    let params = FeatureParams {
        trim_bent_line_ends: !args.iter().any(|a| a == "--no-trim"),
        ..FeatureParams::default()
    };
    let mut scenes: Vec<(String, Scene, bool)> = Vec::new();
    for (p, textured) in [("scene1", false), ("scene2", true), ("scene3", false)] {
        scenes.push((p.to_string(), Scene::preset(p, 1)?, textured));
    }
    for seed in 1..=n {
        for (kind, name, textured) in [
            (SceneKind::Scene1, "random1", false),
            (SceneKind::Scene2, "random2", true),
            (SceneKind::Scene3, "random3", false),
        ] {
            scenes.push((
                format!("{name}/{seed}"),
                Scene::random(kind, seed)?,
                textured,
            ));
        }
    }
    let mut plain = Tally::default();
    let mut textured = Tally::default();
    let mut presets = Tally::default();
    let mut why_plain = Why::default();
    let mut why_tex = Why::default();
    for (name, scene, tex) in &scenes {
        let r = render_scene(scene)?;
        let mut edges_ms = f64::INFINITY;
        let mut feat_ms = f64::INFINITY;
        let mut out = None;
        for _ in 0..3 {
            let t0 = thread_time_seconds();
            let edges = canny_rgb(&r.image, &params.canny)?;
            let t1 = thread_time_seconds();
            let f = extract_from_edges(&edges, &params)?;
            let t2 = thread_time_seconds();
            edges_ms = edges_ms.min((t1 - t0) * 1e3);
            feat_ms = feat_ms.min((t2 - t1) * 1e3);
            out = Some(f);
        }
        let f = out.expect("ran at least once");
        if explain {
            let edges = canny_rgb(&r.image, &params.canny)?;
            let unmerged = FeatureParams {
                merge_angle_deg: 0.0,
                merge_piece_gap_px: 0.0,

                ..params
            };
            let raw = extract_from_edges(&edges, &unmerged)?;
            let w = if *tex { &mut why_tex } else { &mut why_plain };
            why(&r.truth, &edges, &raw, &f, w, list, name);
        }
        let t = if *tex { &mut textured } else { &mut plain };
        t.scenes += 1;
        t.edges_ms.push(edges_ms);
        t.features_ms.push(feat_ms);
        t.n_lines.push(f.lines.len() as f64);
        t.n_ellipses.push(f.ellipses.len() as f64);
        digest(&mut t.digest, &f);
        score(&r.truth, &f, t, list, name);
        if !name.contains('/') {
            presets.scenes += 1;
            presets.edges_ms.push(edges_ms);
            presets.features_ms.push(feat_ms);
            presets.n_lines.push(f.lines.len() as f64);
            presets.n_ellipses.push(f.ellipses.len() as f64);
            digest(&mut presets.digest, &f);
            score(&r.truth, &f, &mut presets, false, name);
            let mut one = Tally {
                scenes: 1,
                edges_ms: vec![edges_ms],
                features_ms: vec![feat_ms],
                n_lines: vec![f.lines.len() as f64],
                n_ellipses: vec![f.ellipses.len() as f64],
                ..Tally::default()
            };
            digest(&mut one.digest, &f);
            score(&r.truth, &f, &mut one, false, name);
            report(name, &one);
        }
    }
    report("presets", &presets);
    report("plain", &plain);
    report("textured", &textured);
    if explain {
        for (name, w) in [("plain", &why_plain), ("textured", &why_tex)] {
            println!(
                "missed lines, {name}: edges missing {}, broken chains {}, segmentation {}, merge {} (of which polluted {})",
                w.edges, w.chains, w.segmentation, w.merge, w.merge_polluted
            );
        }
    }
    Ok(())
}
