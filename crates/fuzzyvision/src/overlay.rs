//! Drawing of overlays (edges, fitted features, detections, labels) onto RGB images.
//!
//! Plain functions over [`RgbImage`] buffers. The paper's figure panels are
//! [`edges_panel`] (b: the extracted edges) and [`features_panel`] (c: the
//! fitted lines and ellipses), and [`figure_panels`] puts the image, (b) and
//! (c) side by side. Colours are constants below so every overlay agrees.
//! Labels use the embedded DejaVu Sans font (assets/DejaVuSans.ttf, free
//! licence in assets/DejaVuSans.LICENSE).

use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_line_segment_mut, draw_text_mut, text_size};

use crate::edges::Edges;
use crate::features::{EllipseFeature, Features, LineFeature};
use crate::geometry::Ellipse;

/// Colour of edge points.
pub const EDGE_COLOUR: Rgb<u8> = Rgb([255, 255, 255]);
/// Colour of fitted lines.
pub const LINE_COLOUR: Rgb<u8> = Rgb([40, 220, 40]);
/// Colour of fitted ellipses.
pub const ELLIPSE_COLOUR: Rgb<u8> = Rgb([255, 60, 200]);
/// Colour of labels.
pub const LABEL_COLOUR: Rgb<u8> = Rgb([255, 255, 0]);

static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn font() -> Option<FontRef<'static>> {
    FontRef::try_from_slice(FONT_BYTES).ok()
}

/// Sets one pixel if `(x, y)` (rounded) is inside the image.
pub fn put_pixel(img: &mut RgbImage, x: f64, y: f64, colour: Rgb<u8>) {
    if !(x.is_finite() && y.is_finite()) {
        return;
    }
    let (xi, yi) = (x.round(), y.round());
    if xi >= 0.0 && yi >= 0.0 && xi < f64::from(img.width()) && yi < f64::from(img.height()) {
        img.put_pixel(xi as u32, yi as u32, colour);
    }
}

/// Draws a line segment between two points (pixels); parts outside the image are clipped.
pub fn draw_segment(img: &mut RgbImage, p0: [f64; 2], p1: [f64; 2], colour: Rgb<u8>) {
    if !(p0.iter().chain(&p1).all(|v| v.is_finite() && v.abs() < 1e6)) {
        return;
    }
    draw_line_segment_mut(
        img,
        (p0[0] as f32, p0[1] as f32),
        (p1[0] as f32, p1[1] as f32),
        colour,
    );
}

/// Draws a segment `thickness` pixels wide (parallel copies of the segment).
pub fn draw_thick_segment(
    img: &mut RgbImage,
    p0: [f64; 2],
    p1: [f64; 2],
    thickness: u32,
    colour: Rgb<u8>,
) {
    let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
    let len = dx.hypot(dy);
    let (nx, ny) = if len > 0.0 {
        (-dy / len, dx / len)
    } else {
        (0.0, 0.0)
    };
    let t = thickness.max(1) as i64;
    for k in 0..t {
        let o = k as f64 - (t - 1) as f64 / 2.0;
        draw_segment(
            img,
            [p0[0] + o * nx, p0[1] + o * ny],
            [p1[0] + o * nx, p1[1] + o * ny],
            colour,
        );
    }
}

/// Draws a closed polyline through the points.
pub fn draw_polygon(img: &mut RgbImage, pts: &[[f64; 2]], colour: Rgb<u8>) {
    for k in 0..pts.len() {
        draw_segment(img, pts[k], pts[(k + 1) % pts.len()], colour);
    }
}

/// Draws an ellipse (any orientation) as a polygon of about one vertex per 2 px.
pub fn draw_ellipse(img: &mut RgbImage, e: &Ellipse, colour: Rgb<u8>) {
    let circumference = std::f64::consts::TAU * e.semi_axes[0];
    if !circumference.is_finite() || circumference > 1e6 {
        return;
    }
    let n = ((circumference / 2.0).ceil() as usize).clamp(12, 4000);
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|k| e.point_at(std::f64::consts::TAU * k as f64 / n as f64))
        .collect();
    draw_polygon(img, &pts, colour);
}

/// Draws a small cross (arm length `r` pixels) centred on a point.
pub fn draw_cross(img: &mut RgbImage, p: [f64; 2], r: f64, colour: Rgb<u8>) {
    draw_segment(img, [p[0] - r, p[1]], [p[0] + r, p[1]], colour);
    draw_segment(img, [p[0], p[1] - r], [p[0], p[1] + r], colour);
}

/// Draws text with its top-left corner at `(x, y)`, `height_px` tall.
pub fn draw_label(img: &mut RgbImage, text: &str, x: i32, y: i32, height_px: f32, colour: Rgb<u8>) {
    if let Some(f) = font() {
        draw_text_mut(img, colour, x, y, PxScale::from(height_px), &f, text);
    }
}

/// Width and height of a label drawn by [`draw_label`], pixels.
pub fn label_size(text: &str, height_px: f32) -> (u32, u32) {
    font().map_or((0, 0), |f| text_size(PxScale::from(height_px), &f, text))
}

/// Draws every edge point of every chain.
pub fn draw_edges(img: &mut RgbImage, edges: &Edges, colour: Rgb<u8>) {
    for c in &edges.chains {
        for p in &c.points {
            put_pixel(img, f64::from(p.x), f64::from(p.y), colour);
        }
    }
}

/// Draws one fitted line segment, 2 px wide.
pub fn draw_line_feature(img: &mut RgbImage, l: &LineFeature, colour: Rgb<u8>) {
    draw_thick_segment(img, l.p0, l.p1, 2, colour);
}

/// Draws one fitted ellipse with a cross at its centre.
pub fn draw_ellipse_feature(img: &mut RgbImage, e: &EllipseFeature, colour: Rgb<u8>) {
    draw_ellipse(img, &e.ellipse(), colour);
    draw_cross(img, e.center, 2.0, colour);
}

/// Draws all lines ([`LINE_COLOUR`]) and ellipses ([`ELLIPSE_COLOUR`]).
pub fn draw_features(img: &mut RgbImage, f: &Features) {
    for l in &f.lines {
        draw_line_feature(img, l, LINE_COLOUR);
    }
    for e in &f.ellipses {
        draw_ellipse_feature(img, e, ELLIPSE_COLOUR);
    }
}

/// The image darkened to `factor` (0–1) of its brightness, as a background for overlays.
pub fn dimmed(img: &RgbImage, factor: f32) -> RgbImage {
    let f = factor.clamp(0.0, 1.0);
    let mut out = img.clone();
    for p in out.pixels_mut() {
        for c in p.0.iter_mut() {
            *c = (f32::from(*c) * f).round() as u8;
        }
    }
    out
}

/// Figure panel (b): the edges in white over the image dimmed to 35 %.
pub fn edges_panel(img: &RgbImage, edges: &Edges) -> RgbImage {
    let mut out = dimmed(img, 0.35);
    draw_edges(&mut out, edges, EDGE_COLOUR);
    out
}

/// Figure panel (c): fitted lines and ellipses over the image dimmed to 60 %.
pub fn features_panel(img: &RgbImage, f: &Features) -> RgbImage {
    let mut out = dimmed(img, 0.6);
    draw_features(&mut out, f);
    out
}

/// Images placed left to right (top-aligned, black filler, `gap` px apart).
pub fn side_by_side(panels: &[&RgbImage], gap: u32) -> RgbImage {
    let w: u32 =
        panels.iter().map(|p| p.width()).sum::<u32>() + gap * panels.len().saturating_sub(1) as u32;
    let h = panels.iter().map(|p| p.height()).max().unwrap_or(0);
    let mut out = RgbImage::new(w, h);
    let mut x0 = 0;
    for p in panels {
        image::imageops::replace(&mut out, *p, i64::from(x0), 0);
        x0 += p.width() + gap;
    }
    out
}

/// The paper's figure layout: (a) the image, (b) its edges, (c) the fitted
/// features, side by side with a small letter in each panel's corner.
pub fn figure_panels(img: &RgbImage, edges: &Edges, f: &Features) -> RgbImage {
    let mut a = img.clone();
    let mut b = edges_panel(img, edges);
    let mut c = features_panel(img, f);
    let h = (img.height() as f32 / 24.0).clamp(10.0, 28.0);
    if img.width() >= 32 && img.height() >= 32 {
        for (p, t) in [(&mut a, "(a)"), (&mut b, "(b)"), (&mut c, "(c)")] {
            draw_label(p, t, 4, 2, h, LABEL_COLOUR);
        }
    }
    side_by_side(&[&a, &b, &c], 4)
}

/// Outline colours of detections, cycled by part name (stable across images).
const DETECTION_COLOURS: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 190, 190],
    [240, 50, 230],
    [255, 225, 25],
];

/// Outline colour of a part's detections.
pub fn detection_colour(part: &str) -> Rgb<u8> {
    let h = part
        .bytes()
        .fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(u32::from(b)));
    Rgb(DETECTION_COLOURS[h as usize % DETECTION_COLOURS.len()])
}

/// The result panel (paper Fig. 4d): each detection's projected outline,
/// 2 px wide, and its part name at its centre, drawn onto `img`.
pub fn draw_detections(img: &mut RgbImage, detections: &[crate::recognition::Detection]) {
    let h = (img.height() as f32 / 36.0).clamp(10.0, 20.0);
    for d in detections {
        let c = detection_colour(&d.part);
        let n = d.outline.len();
        for k in 0..n {
            draw_thick_segment(img, d.outline[k], d.outline[(k + 1) % n], 2, c);
        }
        let (w, th) = label_size(&d.part, h);
        let x = (d.center[0] - f64::from(w) / 2.0).round() as i32;
        let y = (d.center[1] - f64::from(th) / 2.0).round() as i32;
        draw_label(img, &d.part, x, y, h, c);
    }
}

/// Colour of detections declined as ambiguous.
pub const AMBIGUOUS_COLOUR: Rgb<u8> = Rgb([200, 200, 200]);

/// Draws detections declined as ambiguous: the preferred interpretation's
/// outline dashed in [`AMBIGUOUS_COLOUR`], labelled with both parts (`slat5
/// or slat7?`, or `slat5?` when the rival is the same part placed elsewhere).
pub fn draw_ambiguous(img: &mut RgbImage, ambiguous: &[crate::recognition::Ambiguity]) {
    let h = (img.height() as f32 / 36.0).clamp(10.0, 20.0);
    for a in ambiguous {
        let d = &a.detection;
        let n = d.outline.len();
        for k in 0..n {
            let (p, q) = (d.outline[k], d.outline[(k + 1) % n]);
            // dashes of 6 px with gaps of 4 px
            let len = (q[0] - p[0]).hypot(q[1] - p[1]);
            let mut t = 0.0;
            while t < len {
                let t1 = (t + 6.0).min(len);
                let at = |s: f64| {
                    [
                        p[0] + (q[0] - p[0]) * s / len,
                        p[1] + (q[1] - p[1]) * s / len,
                    ]
                };
                draw_thick_segment(img, at(t), at(t1), 2, AMBIGUOUS_COLOUR);
                t += 10.0;
            }
        }
        let text = if a.rival.part == d.part {
            format!("{}?", d.part)
        } else {
            format!("{} or {}?", d.part, a.rival.part)
        };
        let (w, th) = label_size(&text, h);
        let x = (d.center[0] - f64::from(w) / 2.0).round() as i32;
        let y = (d.center[1] - f64::from(th) / 2.0).round() as i32;
        draw_label(img, &text, x, y, h, AMBIGUOUS_COLOUR);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{extract, FeatureParams};

    #[test]
    fn panels_draw_features_where_they_are() {
        let img = RgbImage::from_fn(100, 80, |x, y| {
            let d = ((x as f64 - 50.0).powi(2) + (y as f64 - 40.0).powi(2)).sqrt();
            if d < 20.0 {
                Rgb([30, 30, 30])
            } else {
                Rgb([200, 200, 200])
            }
        });
        let (edges, f) = extract(&img, &FeatureParams::default()).unwrap();
        let fig = figure_panels(&img, &edges, &f);
        assert_eq!(fig.dimensions(), (3 * 100 + 8, 80));
        // Panel (b): edge pixels white at the circle's rim (x = 50 + 20 → 70 in panel 2).
        let b_x: i32 = 104 + 70;
        assert!((-1..=1).any(|dx: i32| fig.get_pixel((b_x + dx) as u32, 40) == &EDGE_COLOUR));
        // Panel (c): ellipse colour near the rim.
        let c_x: i32 = 208 + 70;
        assert!((-1..=1).any(|dx: i32| fig.get_pixel((c_x + dx) as u32, 40) == &ELLIPSE_COLOUR));
        // Label drawn in panel (a)'s corner (some yellow-ish pixel).
        assert!(fig
            .enumerate_pixels()
            .take_while(|(_, y, _)| *y < 20)
            .any(|(x, _, p)| x < 30 && p.0[0] > 200 && p.0[2] < 100));
    }

    #[test]
    fn drawing_never_panics_off_image() {
        let mut img = RgbImage::new(10, 10);
        draw_segment(&mut img, [-100.0, -5.0], [300.0, 400.0], LINE_COLOUR);
        draw_segment(&mut img, [f64::NAN, 0.0], [1.0, 1.0], LINE_COLOUR);
        draw_ellipse(
            &mut img,
            &Ellipse::new([5.0, 5.0], 100.0, 50.0, 0.3).unwrap(),
            ELLIPSE_COLOUR,
        );
        draw_cross(&mut img, [-3.0, 12.0], 5.0, LINE_COLOUR);
        put_pixel(&mut img, 1e30, -1e30, LINE_COLOUR);
        draw_label(&mut img, "hello", 8, 8, 20.0, LABEL_COLOUR);
        let mut tiny = RgbImage::new(1, 1);
        let _ = figure_panels(&tiny.clone(), &Edges::default(), &Features::default());
        draw_label(&mut tiny, "x", 0, 0, 12.0, LABEL_COLOUR);
        assert!(label_size("abc", 12.0).0 > 0);
        let e = side_by_side(&[], 3);
        assert_eq!(e.dimensions(), (0, 0));
    }
}
