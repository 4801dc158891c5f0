//! Procedural table backgrounds (plain, wood grain, cloth, printed clutter)
//! and the small hash-based random numbers the renderer uses per pixel.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// The table surface seen behind the parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// A plain dark-grey table with very faint low-frequency variation (every
    /// kit colour stands out from it in brightness).
    Plain,
    /// A light wooden table with strong grain.
    Wood,
    /// A woven, checked table cloth.
    Cloth,
    /// Printed paper covered with random shapes, bars and circles (many
    /// spurious edges, lines and ellipses).
    Clutter,
}

impl Background {
    /// All backgrounds.
    pub const ALL: [Background; 4] = [
        Background::Plain,
        Background::Wood,
        Background::Cloth,
        Background::Clutter,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Background::Plain => "plain",
            Background::Wood => "wood",
            Background::Cloth => "cloth",
            Background::Clutter => "clutter",
        }
    }
}

impl FromStr for Background {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self> {
        Background::ALL
            .into_iter()
            .find(|b| b.name() == s.to_ascii_lowercase())
            .ok_or_else(|| SimError::UnknownBackground(s.to_string()))
    }
}

/// SplitMix64 finaliser: a good 64-bit hash of `x`.
#[inline]
pub(crate) fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Hash of integer lattice coordinates to [0, 1).
#[inline]
fn hash2(seed: u64, i: i64, j: i64) -> f64 {
    let h = mix64(seed ^ mix64((i as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7) ^ (j as u64)));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1) with unit lattice spacing.
#[inline]
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let xf = x.floor();
    let yf = y.floor();
    let (i, j) = (xf as i64, yf as i64);
    let tx = x - xf;
    let ty = y - yf;
    let sx = tx * tx * (3.0 - 2.0 * tx);
    let sy = ty * ty * (3.0 - 2.0 * ty);
    let a = hash2(seed, i, j);
    let b = hash2(seed, i + 1, j);
    let c = hash2(seed, i, j + 1);
    let d = hash2(seed, i + 1, j + 1);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// A small, fast per-row random generator for sensor noise (xorshift*).
pub(crate) struct RowRng(u64);

impl RowRng {
    pub(crate) fn new(seed: u64, row: u64) -> Self {
        RowRng(mix64(seed ^ mix64(row.wrapping_add(0xA076_1D64_78BD_642F))) | 1)
    }
    #[inline]
    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Approximately standard normal: the sum of four 16-bit uniforms from
    /// one 64-bit draw, variance-matched.
    #[inline]
    pub(crate) fn normal(&mut self) -> f64 {
        let r = self.next_u64();
        let s = (r & 0xFFFF) + ((r >> 16) & 0xFFFF) + ((r >> 32) & 0xFFFF) + (r >> 48);
        (s as f64 / 65536.0 - 2.0) * 1.732_050_807_568_877_2
    }
}

#[inline]
fn ramp(d_mm: f64, width_mm: f64) -> f64 {
    (0.5 - d_mm / width_mm).clamp(0.0, 1.0)
}

const PLAIN: [f64; 3] = [0.15, 0.16, 0.18];

/// Albedo of the table at table point `p` (mm); `fp_mm` is the pixel
/// footprint there (used to anti-alias and to fade detail finer than a pixel).
pub(crate) fn background_albedo(kind: Background, seed: u64, p: [f64; 2], fp_mm: f64) -> [f64; 3] {
    match kind {
        Background::Plain => {
            let n = value_noise(seed, p[0] / 90.0, p[1] / 90.0) - 0.5;
            let g = 1.0 + 0.04 * n;
            [PLAIN[0] * g, PLAIN[1] * g, PLAIN[2] * g]
        }
        Background::Wood => {
            let warp = 9.0 * value_noise(seed, p[0] / 70.0, p[1] / 25.0)
                + 2.0 * value_noise(seed ^ 7, p[0] / 12.0, p[1] / 6.0);
            let ph = (p[1] + warp) * std::f64::consts::TAU / 6.5;
            // sharpen the grain into dark late-wood lines
            let line = (0.5 + 0.5 * ph.sin()).powi(4);
            let fade = (1.0 - fp_mm / 3.0).clamp(0.2, 1.0);
            let plank = 0.9 + 0.2 * hash2(seed ^ 3, 0, (p[1] / 60.0).floor() as i64);
            let k = plank * (1.0 - 0.45 * line * fade);
            [0.74 * k, 0.55 * k, 0.34 * k]
        }
        Background::Cloth => {
            let stripe = |v: f64, period: f64| -> f64 {
                let t = (v / period).rem_euclid(1.0);
                if t < 0.35 {
                    1.0
                } else {
                    0.0
                }
            };
            let sx = stripe(p[0], 16.0);
            let sy = stripe(p[1], 16.0);
            let fine_x = stripe(p[0] + 5.0, 5.0) * 0.5;
            let fine_y = stripe(p[1] + 5.0, 5.0) * 0.5;
            let base = [0.78, 0.76, 0.70];
            let red = [0.62, 0.14, 0.16];
            let navy = [0.12, 0.16, 0.38];
            let mut c = base;
            for i in 0..3 {
                c[i] = c[i] * (1.0 - 0.6 * sx) + red[i] * 0.6 * sx;
                c[i] = c[i] * (1.0 - 0.55 * sy) + navy[i] * 0.55 * sy;
                c[i] *= 1.0 - 0.12 * (fine_x + fine_y);
            }
            // the weave: a fine checker of threads, faded below pixel size
            let weave = ((p[0] / 1.6).floor() as i64 + (p[1] / 1.6).floor() as i64) & 1;
            let fade = (1.0 - fp_mm / 1.6).clamp(0.0, 1.0);
            let w = 1.0 - 0.1 * fade * weave as f64;
            [c[0] * w, c[1] * w, c[2] * w]
        }
        Background::Clutter => clutter(seed, p, fp_mm),
    }
}

const CELL_MM: f64 = 22.0;

fn clutter(seed: u64, p: [f64; 2], fp: f64) -> [f64; 3] {
    let paper = [0.88, 0.87, 0.82];
    let ci = (p[0] / CELL_MM).floor() as i64;
    let cj = (p[1] / CELL_MM).floor() as i64;
    let lx = p[0] - (ci as f64 + 0.5) * CELL_MM;
    let ly = p[1] - (cj as f64 + 0.5) * CELL_MM;
    let h = |k: u64| hash2(seed ^ k.wrapping_mul(0x5851_F42D_4C95_7F2D), ci, cj);
    let palette = [
        [0.85, 0.15, 0.12],
        [0.10, 0.25, 0.70],
        [0.10, 0.10, 0.10],
        [0.95, 0.75, 0.10],
        [0.15, 0.55, 0.25],
        [0.60, 0.20, 0.60],
        [0.95, 0.50, 0.15],
    ];
    let col = palette[(h(1) * palette.len() as f64) as usize % palette.len()];
    let kind = (h(2) * 6.0) as u32;
    let w = fp.max(1e-3);
    let a = match kind {
        0 => {
            // filled disc
            let r = 4.0 + 6.0 * h(3);
            let c = [(h(4) - 0.5) * 6.0, (h(5) - 0.5) * 6.0];
            ramp(((lx - c[0]).powi(2) + (ly - c[1]).powi(2)).sqrt() - r, w)
        }
        1 => {
            // ring
            let r = 5.0 + 5.0 * h(3);
            let d = (((lx).powi(2) + (ly).powi(2)).sqrt() - r).abs() - 1.2;
            ramp(d, w)
        }
        2 => {
            // rotated rectangle
            let (s, c) = (h(3) * std::f64::consts::PI).sin_cos();
            let x = c * lx + s * ly;
            let y = -s * lx + c * ly;
            let hx = 4.0 + 6.0 * h(4);
            let hy = 2.0 + 5.0 * h(5);
            let qx = x.abs() - hx;
            let qy = y.abs() - hy;
            let d = (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt() + qx.max(qy).min(0.0);
            ramp(d, w)
        }
        3 => {
            // bars of "text"
            let row = ((ly + 10.0) / 3.5).floor();
            let in_row = ((ly + 10.0) / 3.5 - row) < 0.55 && ly.abs() < 9.0;
            let word = hash2(
                seed ^ 99,
                ci * 31 + row as i64,
                ((lx + 11.0) / 4.0).floor() as i64,
            );
            if in_row && word > 0.3 && lx.abs() < 9.5 {
                0.9 * (1.0 - (fp / 2.0).clamp(0.0, 0.6))
            } else {
                0.0
            }
        }
        4 => {
            // straight thick line across the cell
            let (s, c) = (h(3) * std::f64::consts::PI).sin_cos();
            let d = (-s * lx + c * ly).abs() - 1.0 - 1.5 * h(4);
            ramp(d, w)
        }
        _ => 0.0,
    };
    [
        paper[0] * (1.0 - a) + col[0] * a,
        paper[1] * (1.0 - a) + col[1] * a,
        paper[2] * (1.0 - a) + col[2] * a,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_deterministic_and_bounded() {
        for b in Background::ALL {
            for k in 0..200 {
                let p = [k as f64 * 1.37 - 120.0, k as f64 * 0.71 - 60.0];
                let c = background_albedo(b, 5, p, 0.5);
                assert_eq!(c, background_albedo(b, 5, p, 0.5));
                assert!(c.iter().all(|v| (0.0..=1.0).contains(v)), "{b:?} {c:?}");
            }
        }
        assert_eq!("Cloth".parse::<Background>().unwrap(), Background::Cloth);
        assert!("marble".parse::<Background>().is_err());
    }

    #[test]
    fn row_noise_has_unit_variance() {
        let mut r = RowRng::new(3, 4);
        let n = 20000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.05 && (v - 1.0).abs() < 0.05, "{m} {v}");
    }
}
