//! Drawing of overlays (edges, fitted features, detections, labels) onto RGB images.

// ---- Recognition panels (added by the recognition area) ----

use image::{Rgb, RgbImage};

use crate::edges::Edges;
use crate::features::Features;
use crate::recognition::Detection;

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Draws a straight segment (1 px, or `thick` px wide), clipped to the image.
pub fn draw_segment(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: Rgb<u8>, thick: u32) {
    if !(a.iter().chain(&b).all(|v| v.is_finite() && v.abs() < 1e6)) {
        return;
    }
    let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).max(1);
    let r =
        i64::from(thick.saturating_sub(1)).div_euclid(2) + i64::from(thick > 1 && thick % 2 == 0);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let x = (a[0] + t * (b[0] - a[0])).round() as i64;
        let y = (a[1] + t * (b[1] - a[1])).round() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

/// The "extracted edges" panel (paper Fig. 4b): edge pixels black on white.
pub fn panel_edges(width: u32, height: u32, edges: &Edges) -> RgbImage {
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    for ch in &edges.chains {
        for p in &ch.points {
            put(
                &mut img,
                p.x.round() as i64,
                p.y.round() as i64,
                Rgb([0, 0, 0]),
            );
        }
    }
    img
}

/// The "fitted features" panel (paper Fig. 4c): lines in blue, ellipses in
/// red, over a faded copy of the image.
pub fn panel_features(image: &RgbImage, features: &Features) -> RgbImage {
    let mut img = RgbImage::from_fn(image.width(), image.height(), |x, y| {
        let p = image.get_pixel(x, y).0;
        Rgb([
            (191 + p[0] as u16 / 4) as u8,
            (191 + p[1] as u16 / 4) as u8,
            (191 + p[2] as u16 / 4) as u8,
        ])
    });
    for l in &features.lines {
        draw_segment(&mut img, l.p0, l.p1, Rgb([0, 60, 220]), 1);
    }
    for e in &features.ellipses {
        let (a, b) = (e.semi_axes[0], e.semi_axes[1]);
        let (s, c) = e.angle_rad.sin_cos();
        let n = ((a + b) * 3.0).ceil().clamp(12.0, 2000.0) as usize;
        let at = |t: f64| {
            let (u, v) = (a * t.cos(), b * t.sin());
            [e.center[0] + c * u - s * v, e.center[1] + s * u + c * v]
        };
        for k in 0..n {
            let t0 = k as f64 / n as f64 * std::f64::consts::TAU;
            let t1 = (k + 1) as f64 / n as f64 * std::f64::consts::TAU;
            draw_segment(&mut img, at(t0), at(t1), Rgb([220, 30, 30]), 1);
        }
    }
    img
}

/// 3×5 bitmap glyphs (rows top to bottom, 3 bits each, MSB left) for labels.
fn glyph(ch: char) -> [u8; 5] {
    match ch.to_ascii_lowercase() {
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [6, 1, 2, 4, 7],
        '3' => [6, 1, 2, 1, 6],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 6, 1, 6],
        '6' => [3, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 6],
        '_' => [0, 0, 0, 0, 7],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        _ => [0, 0, 0, 0, 0],
    }
}

/// Draws `text` with the 3×5 bitmap font at `scale` px per dot, top-left at `(x, y)`,
/// on a white box.
pub fn draw_label(img: &mut RgbImage, x: i64, y: i64, text: &str, c: Rgb<u8>, scale: i64) {
    let w = text.chars().count() as i64 * 4 * scale + scale;
    for dy in 0..7 * scale {
        for dx in 0..w {
            put(img, x + dx, y + dy, Rgb([255, 255, 255]));
        }
    }
    for (i, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for sy in 0..scale {
                        for sx in 0..scale {
                            put(
                                img,
                                x + scale + (i as i64 * 4 + col) * scale + sx,
                                y + scale + row as i64 * scale + sy,
                                c,
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Distinct colour per part name (stable across images).
fn part_colour(name: &str) -> Rgb<u8> {
    const PALETTE: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 190, 190],
        [240, 50, 230],
        [128, 128, 0],
    ];
    let h = name
        .bytes()
        .fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(b as u32));
    Rgb(PALETTE[h as usize % PALETTE.len()])
}

/// The "result" panel (paper Fig. 4d): each detection's projected outline
/// and a label with its part name, drawn onto `img`.
pub fn draw_detections(img: &mut RgbImage, detections: &[Detection]) {
    for d in detections {
        let c = part_colour(&d.part);
        let n = d.outline.len();
        for i in 0..n {
            draw_segment(img, d.outline[i], d.outline[(i + 1) % n], c, 2);
        }
        let (x, y) = (d.center[0].round() as i64, d.center[1].round() as i64);
        draw_label(
            img,
            x - 2 * 4 * d.part.len() as i64 / 2,
            y - 7,
            &d.part,
            c,
            2,
        );
    }
}
