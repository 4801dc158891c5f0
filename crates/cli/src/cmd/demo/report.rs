//! The report folder: an offline HTML page with the scene, the recognition panels,
//! the hand-camera image sequence, the servo trajectory plot (SVG), the learned
//! rules of the target part and the outcome; plus `run.json` for scripts.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use fuzzyvision::overlay::{
    dimmed, draw_cross, draw_label, draw_polygon, draw_thick_segment, edges_panel, features_panel,
};
use image::{Rgb, RgbImage};
use serde_json::json;

use super::cache::write_atomically;
use super::run::{Learned, Outcome, Partial, Settings};
use super::DemoArgs;
use fuzzyvision::robot::{SeenPart, Touch};

/// The scene-camera section: each `(file, caption)` as a linked figure.
fn push_figures(html: &mut String, figures: &[(String, String)]) {
    html.push_str("<h2>Scene camera and recognition</h2>");
    for (file, caption) in figures {
        let _ = write!(
            html,
            r#"<figure><a href="{f}"><img src="{f}" alt="{c}"></a><figcaption>{c}</figcaption></figure>"#,
            f = esc(file),
            c = esc(caption)
        );
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn write_png(path: &Path, image: &RgbImage) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .context("cannot encode PNG")?;
    write_atomically(path, &bytes)
}

/// The result panel: recognised outlines (green: graspable, orange: something
/// lies on it), the target in red, the detections declined as ambiguous
/// dashed grey, and the touched reference points.
fn result_panel(image: &RgbImage, o: &Outcome) -> RgbImage {
    let mut img = parts_panel(
        image,
        o.view.targets(),
        Some(&o.graspable),
        Some(o.target),
        &o.touches,
    );
    fuzzyvision::overlay::draw_ambiguous(&mut img, &o.view.ambiguous);
    img
}

/// Recognised outlines (green: graspable or not known, orange: something
/// lies on it, red: the target) and the touched reference points.
fn parts_panel(
    image: &RgbImage,
    parts: &[SeenPart],
    graspable: Option<&[bool]>,
    target: Option<usize>,
    touches: &[Touch],
) -> RgbImage {
    let mut img = dimmed(image, 0.6);
    for (i, p) in parts.iter().enumerate() {
        let colour = if Some(i) == target {
            Rgb([255, 40, 40])
        } else if graspable.is_none_or(|g| g.get(i).copied().unwrap_or(true)) {
            Rgb([60, 230, 60])
        } else {
            Rgb([255, 170, 30])
        };
        if Some(i) == target {
            let n = p.outline_px.len();
            for k in 0..n {
                draw_thick_segment(
                    &mut img,
                    p.outline_px[k],
                    p.outline_px[(k + 1) % n],
                    3,
                    colour,
                );
            }
        } else {
            draw_polygon(&mut img, &p.outline_px, colour);
        }
        draw_cross(&mut img, p.center_px, 4.0, colour);
        draw_label(
            &mut img,
            &p.part,
            p.center_px[0] as i32 + 6,
            p.center_px[1] as i32 - 16,
            14.0,
            colour,
        );
    }
    for t in touches {
        draw_cross(&mut img, t.image_px, 6.0, Rgb([80, 160, 255]));
    }
    img
}

fn hand_strip(o: &Outcome) -> Vec<&RgbImage> {
    o.steps.iter().filter_map(|s| s.image.as_ref()).collect()
}

/// The servo trajectory: the gripper's true offset from the grasp pose
/// before every step (and after the last), top view and angle.
pub fn trajectory_svg(o: &Outcome, tol_mm: f64, tol_deg: f64) -> String {
    let mut pts: Vec<[f64; 3]> = o
        .steps
        .iter()
        .map(|s| s.error_before)
        .filter(|e| e.iter().all(|v| v.is_finite()))
        .collect();
    if let Some(f) = o.final_error {
        pts.push(f);
    }
    let (w, h) = (760.0, 320.0);
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    svg.push_str(r#"<rect width="100%" height="100%" fill="white"/>"#);
    // left: x–y top view
    let r = pts
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .fold(tol_mm * 2.0, f64::max)
        * 1.15;
    let (cx, cy, half) = (170.0, 165.0, 130.0);
    let sx = |x: f64| cx + x / r * half;
    let sy = |y: f64| cy - y / r * half;
    let _ = write!(
        svg,
        r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#999"/>"##,
        cx - half,
        cy - half,
        2.0 * half,
        2.0 * half
    );
    let _ = write!(
        svg,
        r##"<line x1="{}" y1="{cy}" x2="{}" y2="{cy}" stroke="#ddd"/><line x1="{cx}" y1="{}" x2="{cx}" y2="{}" stroke="#ddd"/>"##,
        cx - half,
        cx + half,
        cy - half,
        cy + half
    );
    let _ = write!(
        svg,
        r##"<circle cx="{cx}" cy="{cy}" r="{}" fill="#e6f7e6" stroke="#3a3"/>"##,
        tol_mm / r * half
    );
    let _ = write!(
        svg,
        r#"<text x="{}" y="20">offset of the gripper from the grasp pose (part frame), mm</text>"#,
        cx - half
    );
    let _ = write!(
        svg,
        r#"<text x="{}" y="{}">±{:.1} mm</text><text x="{}" y="{}">x</text><text x="{}" y="{}">y</text>"#,
        cx - half + 2.0,
        cy + half - 4.0,
        r,
        cx + half - 10.0,
        cy - 4.0,
        cx + 4.0,
        cy - half + 12.0
    );
    let path: Vec<String> = pts
        .iter()
        .map(|p| format!("{:.1},{:.1}", sx(p[0]), sy(p[1])))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#c22" stroke-width="1.5"/>"##,
        path.join(" ")
    );
    for (k, p) in pts.iter().enumerate() {
        let _ = write!(
            svg,
            r##"<circle cx="{:.1}" cy="{:.1}" r="3" fill="#c22"/><text x="{:.1}" y="{:.1}" fill="#700">{}</text>"##,
            sx(p[0]),
            sy(p[1]),
            sx(p[0]) + 5.0,
            sy(p[1]) - 4.0,
            if k + 1 == pts.len() && o.final_error.is_some() {
                "end".to_string()
            } else {
                k.to_string()
            }
        );
    }
    // right: angle per step
    let (x0, x1, y0, y1) = (400.0, 740.0, 35.0, 295.0);
    let amax = pts.iter().map(|p| p[2].abs()).fold(tol_deg * 2.0, f64::max) * 1.15;
    let n = pts.len().max(2) as f64 - 1.0;
    let px = |k: f64| x0 + k / n * (x1 - x0);
    let py = |a: f64| (y0 + y1) / 2.0 - a / amax * (y1 - y0) / 2.0;
    let _ = write!(
        svg,
        r##"<rect x="{x0}" y="{y0}" width="{}" height="{}" fill="none" stroke="#999"/>"##,
        x1 - x0,
        y1 - y0
    );
    let _ = write!(
        svg,
        r##"<rect x="{x0}" y="{:.1}" width="{}" height="{:.1}" fill="#e6f7e6"/>"##,
        py(tol_deg),
        x1 - x0,
        py(-tol_deg) - py(tol_deg)
    );
    let _ = write!(
        svg,
        r#"<text x="{x0}" y="20">angle offset, degrees (±{amax:.1}°), per step</text>"#
    );
    let apath: Vec<String> = pts
        .iter()
        .enumerate()
        .map(|(k, p)| format!("{:.1},{:.1}", px(k as f64), py(p[2])))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#22c" stroke-width="1.5"/>"##,
        apath.join(" ")
    );
    for (k, p) in pts.iter().enumerate() {
        let _ = write!(
            svg,
            r##"<circle cx="{:.1}" cy="{:.1}" r="3" fill="#22c"/><text x="{:.1}" y="{}" fill="#444">{}</text>"##,
            px(k as f64),
            py(p[2]),
            px(k as f64) - 3.0,
            y1 + 15.0,
            k
        );
    }
    svg.push_str("</svg>");
    svg
}

/// Writes the report folder; returns the HTML page's path.
pub fn write(
    dir: &Path,
    o: &Outcome,
    learned: &Learned,
    s: &Settings,
    args: &DemoArgs,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut figures: Vec<(String, String)> = Vec::new(); // (file, caption)
    let scene = o
        .scene_image
        .as_ref()
        .context("the run kept no scene image")?;
    write_png(&dir.join("scene.png"), scene)?;
    figures.push(("scene.png".into(), "(a) the scene camera's image".into()));
    if let Some(e) = &o.view.edges {
        write_png(&dir.join("edges.png"), &edges_panel(scene, e))?;
        figures.push(("edges.png".into(), "(b) extracted edges".into()));
    }
    if let Some(f) = &o.view.features {
        write_png(&dir.join("features.png"), &features_panel(scene, f))?;
        figures.push((
            "features.png".into(),
            "(c) fitted lines and ellipses".into(),
        ));
    }
    write_png(&dir.join("result.png"), &result_panel(scene, o))?;
    figures.push((
        "result.png".into(),
        "(d) recognised parts: green = graspable, orange = another part lies on it, red = the target, dashed grey = declined as ambiguous (an obstacle, never a target); blue crosses: touched reference points".into(),
    ));
    let mut hand_files = Vec::new();
    for (k, img) in hand_strip(o).into_iter().enumerate() {
        let name = format!("hand-{:02}.png", k + 1);
        write_png(&dir.join(&name), img)?;
        let clipped = match &o.steps[k].clipped {
            Some(c) => {
                let cname = format!("hand-{:02}-clipped.png", k + 1);
                write_png(&dir.join(&cname), c)?;
                Some(cname)
            }
            None => None,
        };
        hand_files.push((name, clipped));
    }
    write_atomically(
        &dir.join("trajectory.svg"),
        trajectory_svg(o, s.grip_tolerance_mm, s.grip_tolerance_deg).as_bytes(),
    )?;

    let target = &o.view.parts[o.target];
    let rules = learned.recogniser.rules_of(&target.part);
    let mut html = String::new();
    let verdict = if o.success { "GRASPED" } else { "FAILED" };
    let _ = write!(
        html,
        r#"<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>fuzzyvision demo — {verdict}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}}
figure{{display:inline-block;margin:.5em;vertical-align:top}} figure img{{max-width:520px;border:1px solid #ccc}}
figcaption{{font-size:.9em;max-width:520px}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:.2em .6em;text-align:left}}
.ok{{color:#070;font-weight:bold}} .bad{{color:#a00;font-weight:bold}} pre{{background:#f6f6f6;padding:.6em;overflow-x:auto}}
.hand img{{width:192px;border:1px solid #ccc}}</style></head><body>
<h1>fuzzyvision demo: <span class="{}">{verdict}</span></h1>
<p>The complete run of the paper's section 4 in the simulated world: a top-view image of the table is taken, the parts are recognised
by Fuzzy Invariant Indexing, a target is chosen, the robot moves approximately above it using a scene-camera-to-table mapping
obtained without camera calibration, hand-camera images guide the gripper to the grasp pose (PCA eigenspace + B-spline fuzzy controllers), and the part is grasped.</p>
<p>Scene <b>{}</b>, seed {}; target rule: <b>{}</b>; hand-camera light: {}.
Command: <code>fuzzyvision demo --scene {} --seed {}{}</code></p>
"#,
        if o.success { "ok" } else { "bad" },
        esc(&args.scene),
        args.seed,
        esc(&match &s.target {
            super::run::TargetSpec::Part(p) => format!(
                "a graspable {p} (no other recognised part lies on it), best verification score"
            ),
            super::run::TargetSpec::Random(ps) =>
                format!("a random graspable one of {}", ps.join(", ")),
        }),
        s.light.name(),
        esc(&args.scene),
        args.seed,
        args.target
            .as_ref()
            .map(|t| format!(" --target {}", esc(t)))
            .unwrap_or_default()
    );

    // outcome
    html.push_str("<h2>Outcome</h2><table>");
    let row = |html: &mut String, k: &str, v: String| {
        let _ = write!(html, "<tr><th>{}</th><td>{}</td></tr>", esc(k), v);
    };
    row(
        &mut html,
        "grasp",
        format!(
            "<span class=\"{}\">{}</span>{}",
            if o.success { "ok" } else { "bad" },
            verdict,
            o.failure
                .as_ref()
                .map(|f| format!(": {}", esc(f)))
                .unwrap_or_default()
        ),
    );
    if let Some(e) = o.final_error {
        row(
            &mut html,
            "final offset from the grasp pose (truth)",
            format!(
                "x {:.2} mm, y {:.2} mm, angle {:.2}° (gripper tolerance {} mm, {}°)",
                e[0], e[1], e[2], s.grip_tolerance_mm, s.grip_tolerance_deg
            ),
        );
    }
    row(
        &mut html,
        "target free",
        if o.lying_on_target.is_empty() {
            "yes: no part lies on it".into()
        } else {
            esc(&format!("no: {} lies on it", o.lying_on_target.join(", ")))
        },
    );
    row(
        &mut html,
        "fine-positioning steps",
        format!(
            "{} ({})",
            o.steps.len(),
            if o.converged {
                "converged: estimate below 0.5 mm and 1°"
            } else {
                "step limit reached"
            }
        ),
    );
    if let Some(e) = o.coarse_error {
        row(
            &mut html,
            "offset after the coarse move (truth)",
            format!("x {:.2} mm, y {:.2} mm, angle {:.2}°", e[0], e[1], e[2]),
        );
    }
    row(
        &mut html,
        "target",
        esc(&format!(
            "{} at ({:.1}, {:.1}) px, axis {:.1}°, verification score {:.2}; top face estimated at {:.0} mm",
            target.part, target.center_px[0], target.center_px[1], target.angle_deg, target.score, o.target_height_mm
        )),
    );
    row(
        &mut html,
        "coarse gripper pose",
        format!(
            "({:.1}, {:.1}) mm, {:.1}° in the robot's table frame",
            o.coarse_pose.x_mm, o.coarse_pose.y_mm, o.coarse_pose.angle_deg
        ),
    );
    row(
        &mut html,
        "scene-camera-to-table mapping",
        esc(&format!(
            "{} touched reference points on {}; error on 20 held-out points at 0–25 mm height: {:.2} mm rms, {:.2} mm max{}",
            o.touches.len(),
            if o.mapping.corrects_height() { "two planes (table and 40 mm above): height-corrected" } else { "the table plane only" },
            o.check_error.rms_mm,
            o.check_error.max_mm,
            if o.mapping.corrects_height() {
                format!(" (table plane only, ignoring the parts' heights: {:.2} mm rms)", o.table_plane_error.rms_mm)
            } else {
                String::new()
            }
        )),
    );
    row(
        &mut html,
        "recognition",
        esc(&format!(
            "{} parts recognised from {} hypotheses; recall {}/{} (known parts ≥ 50% visible), precision {}/{}",
            o.view.targets().len(),
            o.view.hypotheses,
            o.recall.0,
            o.recall.1,
            o.precision.0,
            o.precision.1
        )),
    );
    html.push_str("</table>");

    // stages
    html.push_str("<h2>Stages</h2><table><tr><th>stage</th><th>time</th></tr>");
    for (name, ms) in &o.stage_ms {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{}</td></tr>",
            esc(name),
            super::format_ms(*ms)
        );
    }
    let total: f64 = o.stage_ms.iter().map(|(_, m)| m).sum();
    let _ = write!(
        html,
        "<tr><th>whole run</th><th>{}</th></tr></table><p>Recognition stages: {}. The fine-positioning time includes the simulator rendering the hand images ({}).</p>",
        super::format_ms(total),
        o.view
            .timings_ms
            .iter()
            .map(|(n, ms)| format!("{n} {}", super::format_ms(*ms)))
            .collect::<Vec<_>>()
            .join(", "),
        super::format_ms(o.hand_render_ms)
    );

    // pictures
    push_figures(&mut html, &figures);
    html.push_str("<h2>Hand-camera images</h2><p>One column per fine-positioning step (like the paper's Fig. 14), taken before the step's correction. Top: the raw hand-camera image; bottom: the image the controller saw, clipped to the target — the target's recognised outline, mapped from the scene image through the table mapping into the hand camera, and (with <code>--clip isolate</code>, the default) inside it only the connected region of the target's own colour; everything else (neighbouring and underlying parts, the background) painted with the table's colour, so the image looks like the controller's training images of the part alone.</p><div class=\"hand\"><table><tr>");
    for (k, (file, _)) in hand_files.iter().enumerate() {
        let e = o.steps[k].error_before;
        let est = o.steps[k].estimate;
        let _ = write!(
            html,
            r#"<td><img src="{f}" alt="step {n}"><br><small>step {n}: true offset ({:.1}, {:.1}) mm, {:.1}°<br>estimated ({:.1}, {:.1}) mm, {:.1}°</small></td>"#,
            e[0],
            e[1],
            e[2],
            est.x_mm,
            est.y_mm,
            est.angle_deg,
            f = esc(file),
            n = k + 1
        );
    }
    html.push_str("</tr><tr>");
    for (file, clipped) in &hand_files {
        match clipped {
            Some(c) => {
                let _ = write!(html, r#"<td><img src="{}" alt="clipped"></td>"#, esc(c));
            }
            None => {
                let _ = write!(
                    html,
                    r#"<td><small>(not clipped: {})</small></td>"#,
                    esc(file)
                );
            }
        }
    }
    html.push_str("</tr></table>");
    html.push_str("</div><h2>Servo trajectory</h2><p><img src=\"trajectory.svg\" alt=\"servo trajectory\"></p>");
    let _ = write!(
        html,
        "<h2>Learned rules of the {} ({} subrules)</h2><pre>{}</pre>",
        esc(&target.part),
        rules.len(),
        esc(&rules.join("\n"))
    );
    html.push_str(
        "<p>Machine-readable summary: <a href=\"run.json\">run.json</a>.</p></body></html>\n",
    );
    write_atomically(&dir.join("index.html"), html.as_bytes())?;

    let summary = json!({
        "scene": args.scene,
        "seed": args.seed,
        "success": o.success,
        "failure": o.failure,
        "target": {"part": target.part, "center_px": target.center_px, "angle_deg": target.angle_deg, "top_height_mm": o.target_height_mm},
        "coarse_pose": {"x_mm": o.coarse_pose.x_mm, "y_mm": o.coarse_pose.y_mm, "angle_deg": o.coarse_pose.angle_deg},
        "coarse_error": o.coarse_error,
        "final_error": o.final_error,
        "steps": o.steps,
        "converged": o.converged,
        "mapping_error_mm": o.check_error,
        "table_plane_error_mm": o.table_plane_error,
        "detections": o.view.detections,
        "ambiguous": o.view.ambiguous,
        "stacking": o.relations.iter().map(|r| json!({"upper": r.upper, "lower": r.lower, "upper_support": r.upper_support, "lower_support": r.lower_support})).collect::<Vec<_>>(),
        "covering": o.covering.iter().map(|r| json!({"upper": r.upper, "lower": r.lower, "upper_support": r.upper_support, "lower_support": r.lower_support})).collect::<Vec<_>>(),
        "recall": [o.recall.0, o.recall.1],
        "precision": [o.precision.0, o.precision.1],
        "stage_ms": o.stage_ms,
    });
    write_atomically(
        &dir.join("run.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(dir.join("index.html"))
}

/// Writes the report of a run that stopped before the grasp: where and why,
/// the stage times, and the pictures it had (scene, edges, features,
/// recognised parts); returns the HTML page's path.
pub fn write_stopped(
    dir: &Path,
    p: &Partial,
    stage: &str,
    message: &str,
    args: &DemoArgs,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut figures: Vec<(String, String)> = Vec::new();
    if let Some(scene) = &p.scene_image {
        write_png(&dir.join("scene.png"), scene)?;
        figures.push(("scene.png".into(), "(a) the scene camera's image".into()));
        if let Some(e) = &p.edges {
            write_png(&dir.join("edges.png"), &edges_panel(scene, e))?;
            figures.push(("edges.png".into(), "(b) extracted edges".into()));
        }
        if let Some(f) = &p.features {
            write_png(&dir.join("features.png"), &features_panel(scene, f))?;
            figures.push((
                "features.png".into(),
                "(c) fitted lines and ellipses".into(),
            ));
        }
        if !p.parts.is_empty() || !p.touches.is_empty() {
            write_png(
                &dir.join("result.png"),
                &parts_panel(scene, &p.parts, None, None, &p.touches),
            )?;
            figures.push((
                "result.png".into(),
                "(d) recognised parts; blue crosses: touched reference points".into(),
            ));
        }
    }
    let mut html = String::new();
    let _ = write!(
        html,
        r#"<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>fuzzyvision demo — FAILED</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}}
figure{{display:inline-block;margin:.5em;vertical-align:top}} figure img{{max-width:520px;border:1px solid #ccc}}
figcaption{{font-size:.9em;max-width:520px}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:.2em .6em;text-align:left}}
.bad{{color:#a00;font-weight:bold}}</style></head><body>
<h1>fuzzyvision demo: <span class="bad">FAILED</span> at the stage “{}”</h1>
<p>The run stopped before the grasp: <b>{}</b></p>
<p>Scene <b>{}</b>, seed {}. Command: <code>fuzzyvision demo --scene {} --seed {}{}</code></p>
"#,
        esc(stage),
        esc(message),
        esc(&args.scene),
        args.seed,
        esc(&args.scene),
        args.seed,
        args.target
            .as_ref()
            .map(|t| format!(" --target {}", esc(t)))
            .unwrap_or_default()
    );
    let seen: Vec<&str> = p.parts.iter().map(|q| q.part.as_str()).collect();
    let _ = write!(
        html,
        "<p>Recognised: {}.</p>",
        if seen.is_empty() {
            "nothing (or recognition did not run)".to_string()
        } else {
            esc(&seen.join(", "))
        }
    );
    html.push_str("<h2>Stages that ran</h2><table><tr><th>stage</th><th>time</th></tr>");
    for (name, ms) in &p.stage_ms {
        let _ = write!(
            html,
            "<tr><td>{}{}</td><td>{}</td></tr>",
            esc(name),
            if name == stage {
                " — <span class=\"bad\">failed</span>"
            } else {
                ""
            },
            super::format_ms(*ms)
        );
    }
    html.push_str("</table>");
    if !figures.is_empty() {
        push_figures(&mut html, &figures);
    }
    html.push_str(
        "<p>Machine-readable summary: <a href=\"run.json\">run.json</a>.</p></body></html>\n",
    );
    write_atomically(&dir.join("index.html"), html.as_bytes())?;
    let summary = json!({
        "scene": args.scene,
        "seed": args.seed,
        "success": false,
        "failed_stage": stage,
        "failure": message,
        "recognised": seen,
        "stage_ms": p.stage_ms,
    });
    write_atomically(
        &dir.join("run.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(dir.join("index.html"))
}
