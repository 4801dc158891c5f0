//! Colour attributes of configurations (paper Eq. 10): HSV measured on the part's material along the configuration's structures.
//!
//! Where the samples are taken: on the material the configuration's
//! structures enclose — for a conic with three (or two) lines, between the conic and
//! each line (at 35 %, 50 % and 65 % of the way from the conic's boundary
//! to the line's nearest point); for two separate conics, between their
//! boundaries on the line of centres; for nested conics (a rim, a tyre), on
//! the ring half-way between the two boundaries. Edges themselves are avoided
//! since their colour mixes both sides.
//!
//! What is measured, robustly — an occluder or a shadow over part of the
//! structures must not pull the colour away from the material's (a slat
//! over a third of a red rim's ring moved a mean hue by 25°, past the rule's
//! ±6°): the hue is the saturation-weighted circular mean of the samples
//! within [`HUE_INLIER_DEG`] of their weighted circular median, saturation
//! and value (intensity) are medians. A subrule uses the hue
//! when the learned mean saturation is at least [`SATURATED`], the intensity
//! (0–255) otherwise. A measurement clearly of the other kind — chromatic
//! for an intensity subrule, achromatic for a hue subrule — contradicts the
//! subrule ([`same_kind`]).

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::configurations::{dist, Configuration, Primitives};
use crate::fuzzy::circular_mean_std_deg;
use crate::geometry::rem_euclid_near;

/// Mean saturation above which the hue is used rather than the intensity.
pub const SATURATED: f64 = 0.25;

/// Colour measured along a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ColourSample {
    /// Saturation-weighted circular mean hue, degrees in [0, 360).
    pub hue_deg: f64,
    /// Mean saturation, [0, 1].
    pub saturation: f64,
    /// Mean value (max of R, G, B), 0–255.
    pub intensity: f64,
}

/// HSV of an RGB pixel: hue in degrees [0, 360), saturation and value in [0, 1].
pub fn rgb_to_hsv(rgb: [u8; 3]) -> (f64, f64, f64) {
    let r = rgb[0] as f64 / 255.0;
    let g = rgb[1] as f64 / 255.0;
    let b = rgb[2] as f64 / 255.0;
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * rem_euclid_near((g - b) / d, 6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max <= 0.0 { 0.0 } else { d / max };
    (rem_euclid_near(h, 360.0), s, max)
}

/// Samples whose hue lies within this of the median hue make the hue estimate, degrees.
pub const HUE_INLIER_DEG: f64 = 30.0;

/// Measures the colour at the given points (nearest pixel; points outside
/// the image are skipped): the majority's colour (see the module docs).
/// `None` when no point is inside.
pub fn measure(image: &RgbImage, points: &[[f64; 2]]) -> Option<ColourSample> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let mut hues = Vec::with_capacity(points.len());
    let mut sats = Vec::with_capacity(points.len());
    let mut vals = Vec::with_capacity(points.len());
    for p in points {
        let (x, y) = (p[0].round() as i64, p[1].round() as i64);
        if !(p[0].is_finite() && p[1].is_finite()) || x < 0 || y < 0 || x >= w || y >= h {
            continue;
        }
        let px = image.get_pixel(x as u32, y as u32).0;
        let (hu, s, v) = rgb_to_hsv(px);
        hues.push(hu);
        sats.push(s);
        vals.push(v);
    }
    if hues.is_empty() {
        return None;
    }
    let hue_deg = robust_hue_deg(&hues, &sats);
    Some(ColourSample {
        hue_deg,
        saturation: median(&mut sats),
        intensity: 255.0 * median(&mut vals),
    })
}

/// Median (the mean of the two middle values for an even count),
/// reordering `v` in place; `v` is non-empty. Also the robust statistics of
/// learning use it. A selection, not a sort: linear time, the same values
/// (face colours are measured on hundreds of probes).
pub(super) fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (below, mid, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let mid = *mid;
    if n % 2 == 1 {
        mid
    } else {
        // the largest of the lower half is the other middle value
        let lower = below.iter().copied().max_by(f64::total_cmp).unwrap_or(mid);
        0.5 * (lower + mid)
    }
}

/// Absolute difference of two angles on the circle, degrees in [0, 180].
pub(super) fn angle_diff_deg(a: f64, b: f64) -> f64 {
    let d = rem_euclid_near(a - b, 360.0);
    d.min(360.0 - d)
}

/// The weighted circular median of the hues (the sample hue with the least
/// saturation-weighted sum of angular distances to all), then the weighted
/// circular mean of the samples within [`HUE_INLIER_DEG`] of it; 0 when no
/// sample has any saturation.
fn robust_hue_deg(hues: &[f64], sats: &[f64]) -> f64 {
    let Some(med) = weighted_circular_median_deg(hues, sats) else {
        return 0.0;
    };
    let (mut ih, mut iw) = (
        Vec::with_capacity(hues.len()),
        Vec::with_capacity(hues.len()),
    );
    for (&x, &s) in hues.iter().zip(sats) {
        if angle_diff_deg(x, med) <= HUE_INLIER_DEG {
            ih.push(x);
            iw.push(s);
        }
    }
    circular_mean_std_deg(&ih, Some(&iw)).map_or(med, |(m, _)| m)
}

/// The sample hue (degrees in [0, 360)) with the least weighted sum of
/// angular distances to all, the smaller hue on a tie; `None` when no
/// weight is positive.
///
/// Every sample's sum comes from prefix sums over the hues sorted round
/// the circle (O(n log n); the direct sums are O(n²), and a configuration
/// has a few hundred samples, measured thousands of times per scene). The
/// samples whose prefix-sum cost lies within rounding of the least are
/// then summed directly, in the original order, so the choice is exactly
/// the direct one's.
fn weighted_circular_median_deg(hues: &[f64], weights: &[f64]) -> Option<f64> {
    let direct = |h: f64| -> f64 {
        hues.iter()
            .zip(weights)
            .map(|(&x, &s)| s * angle_diff_deg(x, h))
            .sum()
    };
    let n = hues.len();
    let mut order: Vec<usize> = Vec::with_capacity(n);
    order.extend((0..n).filter(|&i| weights[i] > 0.0));
    if order.is_empty() {
        return None;
    }
    // as a stable sort orders them (the prefix sums' rounding depends on it)
    order.sort_unstable_by(|&a, &b| hues[a].total_cmp(&hues[b]).then(a.cmp(&b)));
    // the positive-weight samples sorted, then again a turn later
    let m = order.len();
    let at = |k: usize| -> (f64, f64) {
        let i = order[k % m];
        (hues[i] + if k >= m { 360.0 } else { 0.0 }, weights[i])
    };
    let (mut pw, mut pwx) = (vec![0.0; 2 * m + 1], vec![0.0; 2 * m + 1]);
    for k in 0..2 * m {
        let (x, w) = at(k);
        pw[k + 1] = pw[k] + w;
        pwx[k + 1] = pwx[k] + w * x;
    }
    // cost of the k-th sorted hue: samples up to half a turn ahead are at
    // x − h, the rest (up to a turn ahead) at h + 360 − x
    let mut costs = vec![0.0; m];
    let mut j = 0;
    for (k, cost) in costs.iter_mut().enumerate() {
        let h = at(k).0;
        j = j.max(k);
        while j < k + m && at(j).0 - h <= 180.0 {
            j += 1;
        }
        *cost = (pwx[j] - pwx[k]) - h * (pw[j] - pw[k]) + (h + 360.0) * (pw[k + m] - pw[j])
            - (pwx[k + m] - pwx[j]);
    }
    let least = costs.iter().copied().fold(f64::INFINITY, f64::min);
    // rounding of the prefix sums (magnitudes up to 720 × the total weight)
    let slack = 1e-9 * pw[m] * 720.0;
    // once per distinct hue: a face of one material gives many equal hues
    // (8-bit pixels), and each direct sum is O(n)
    let mut near: Vec<f64> = (0..m)
        .filter(|&k| costs[k] <= least + slack)
        .map(|k| hues[order[k]])
        .collect();
    near.sort_unstable_by(f64::total_cmp);
    near.dedup_by(|a, b| a.total_cmp(b).is_eq());
    near.into_iter()
        .map(|h| (direct(h), h))
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)))
        .map(|(_, h)| h)
}

/// Whether a measured colour is of the kind the antecedent on `variable`
/// was learned on: a subrule on `hue` was learned on a chromatic part
/// (mean saturation at least [`SATURATED`]), one on `intensity` on an
/// achromatic one. A measurement clearly of the other kind — saturation
/// below half of [`SATURATED`] for a hue rule (its hue is noise), or at
/// least twice it for an intensity rule (a green spanner's ring is as
/// bright as a white tyre) — contradicts the subrule whatever its hue or
/// intensity; in between either is accepted.
pub fn same_kind(variable: &str, c: &ColourSample) -> bool {
    if variable == "hue" {
        c.saturation >= 0.5 * SATURATED
    } else {
        c.saturation < 2.0 * SATURATED
    }
}

/// The sample points of a configuration (see the module docs), pixels.
pub fn sample_points(cfg: &Configuration, prims: &Primitives) -> Vec<[f64; 2]> {
    let mut pts = Vec::new();
    let with_lines = |conic: usize, lines: &[usize], pts: &mut Vec<[f64; 2]>| {
        let Some(c) = prims.conics.get(conic) else {
            return;
        };
        let o = c.ellipse.center;
        for &li in lines {
            let Some(l) = prims.lines.get(li) else {
                continue;
            };
            let q = l.nearest_point(o);
            let d = dist(o, q);
            if d <= 1e-9 {
                continue;
            }
            let u = [(q[0] - o[0]) / d, (q[1] - o[1]) / d];
            let rb = c.radius_along(u).min(d);
            for t in [0.35, 0.5, 0.65] {
                let r = rb + t * (d - rb);
                pts.push([o[0] + r * u[0], o[1] + r * u[1]]);
            }
        }
    };
    match *cfg {
        Configuration::ConicThreeLines { conic, lines } => with_lines(conic, &lines, &mut pts),
        Configuration::ConicTwoLines { conic, lines } => with_lines(conic, &lines, &mut pts),
        Configuration::ConicPair { conics } => {
            let (Some(c1), Some(c2)) = (prims.conics.get(conics[0]), prims.conics.get(conics[1]))
            else {
                return pts;
            };
            let (o1, o2) = (c1.ellipse.center, c2.ellipse.center);
            let d = dist(o1, o2);
            let (small, large) = if c1.size() <= c2.size() {
                (c1, c2)
            } else {
                (c2, c1)
            };
            let nested = d < large.radius_along(unit_or_x(o1, o2)) - small.ellipse.semi_axes[0]
                || d < 0.5 * small.ellipse.semi_axes[1];
            if nested {
                let o = small.ellipse.center;
                for k in 0..12 {
                    let a = k as f64 * std::f64::consts::TAU / 12.0;
                    let u = [a.cos(), a.sin()];
                    let r1 = small.radius_along(u);
                    let r2 = ray_exit(large, o, u).unwrap_or(r1);
                    let r = 0.5 * (r1 + r2);
                    pts.push([o[0] + r * u[0], o[1] + r * u[1]]);
                }
            } else {
                let u = unit_or_x(o1, o2);
                let r1 = c1.radius_along(u);
                let r2 = c2.radius_along(u);
                let (s, e) = (r1, d - r2);
                if e > s {
                    for t in [0.3, 0.5, 0.7] {
                        let r = s + t * (e - s);
                        pts.push([o1[0] + r * u[0], o1[1] + r * u[1]]);
                    }
                }
            }
        }
    }
    pts
}

fn unit_or_x(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let d = dist(a, b);
    if d <= 1e-9 {
        [1.0, 0.0]
    } else {
        [(b[0] - a[0]) / d, (b[1] - a[1]) / d]
    }
}

/// Distance from `o` (inside the conic) along unit `u` to where the ray leaves it.
fn ray_exit(c: &super::configurations::Conic, o: [f64; 2], u: [f64; 2]) -> Option<f64> {
    let m = &c.conic;
    let p = nalgebra::Vector3::new(o[0], o[1], 1.0);
    let d = nalgebra::Vector3::new(u[0], u[1], 0.0);
    let qa = d.dot(&(m * d));
    let qb = 2.0 * p.dot(&(m * d));
    let qc = p.dot(&(m * p));
    let disc = qb * qb - 4.0 * qa * qc;
    if qa.abs() < 1e-300 || disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t = ((-qb + s) / (2.0 * qa)).max((-qb - s) / (2.0 * qa));
    (t.is_finite() && t > 0.0).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::super::configurations::{tests::slat_prims, Conic};
    use super::*;
    use crate::geometry::Ellipse;

    #[test]
    fn the_median_is_the_sorted_middle() {
        // the sorting definition, kept here as the reference
        let sorted_median = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            let n = s.len();
            if n % 2 == 1 {
                s[n / 2]
            } else {
                0.5 * (s[n / 2 - 1] + s[n / 2])
            }
        };
        let mut x = 0.3f64;
        for n in 1..40 {
            // repeated values too, as 8-bit pixels give
            let v: Vec<f64> = (0..n)
                .map(|_| {
                    x = (x * 3.7 + 0.11).fract();
                    (x * 7.0).round() / 7.0
                })
                .collect();
            assert_eq!(median(&mut v.clone()), sorted_median(&v), "{v:?}");
        }
    }

    #[test]
    fn hsv_of_primaries() {
        assert_eq!(rgb_to_hsv([255, 0, 0]), (0.0, 1.0, 1.0));
        let (h, s, v) = rgb_to_hsv([0, 255, 0]);
        assert!((h - 120.0).abs() < 1e-9 && s == 1.0 && v == 1.0);
        let (h, _, _) = rgb_to_hsv([0, 0, 255]);
        assert!((h - 240.0).abs() < 1e-9);
        let (_, s, v) = rgb_to_hsv([128, 128, 128]);
        assert!(s == 0.0 && (v - 128.0 / 255.0).abs() < 1e-9);
    }

    #[test]
    fn samples_lie_on_the_material() {
        // slat occupying y in [180, 220], holes of radius 7.5
        let prims = slat_prims(3, 7.5, 50.0, 40.0, [300.0, 200.0]);
        let cfg = Configuration::ConicThreeLines {
            conic: 0,
            lines: [0, 2, 3],
        };
        let pts = sample_points(&cfg, &prims);
        assert_eq!(pts.len(), 9);
        for p in &pts {
            assert!(p[1] >= 180.0 && p[1] <= 220.0 && p[0] >= 225.0, "{p:?}");
            assert!(dist(*p, prims.conics[0].ellipse.center) > 7.5);
        }
        let pair = Configuration::ConicPair { conics: [0, 1] };
        let pts = sample_points(&pair, &prims);
        assert_eq!(pts.len(), 3);
        assert!(pts
            .iter()
            .all(|p| (p[1] - 200.0).abs() < 1e-9 && p[0] > 257.5 && p[0] < 292.5));
        // nested (a rim): ring between radius 8 and 44 around (100, 100)
        let rim = Primitives {
            lines: vec![],
            conics: vec![
                Conic::new(Ellipse::new([100.0, 100.0], 44.0, 44.0, 0.0).unwrap()),
                Conic::new(Ellipse::new([100.5, 100.0], 8.0, 8.0, 0.0).unwrap()),
            ],
        };
        let pts = sample_points(&Configuration::ConicPair { conics: [0, 1] }, &rim);
        assert_eq!(pts.len(), 12);
        for p in pts {
            let r = dist(p, [100.0, 100.0]);
            assert!(r > 20.0 && r < 32.0, "{r}");
        }
    }

    #[test]
    fn a_colour_of_the_other_kind_contradicts_the_subrule() {
        let c = |saturation| ColourSample {
            hue_deg: 120.0,
            saturation,
            intensity: 200.0,
        };
        // a white part's intensity rule: a green ring as bright is not it
        assert!(same_kind("intensity", &c(0.05)));
        assert!(same_kind("intensity", &c(0.4)));
        assert!(!same_kind("intensity", &c(0.7)));
        // a coloured part's hue rule: a grey patch has no meaningful hue
        assert!(same_kind("hue", &c(0.8)));
        assert!(same_kind("hue", &c(0.15)));
        assert!(!same_kind("hue", &c(0.05)));
    }

    #[test]
    fn measure_uses_saturation_weighted_hue() {
        let mut img = RgbImage::new(4, 1);
        img.put_pixel(0, 0, image::Rgb([255, 0, 10]));
        img.put_pixel(1, 0, image::Rgb([255, 10, 0]));
        img.put_pixel(2, 0, image::Rgb([100, 100, 100]));
        let m = measure(&img, &[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [9.0, 0.0]]).unwrap();
        assert!(m.hue_deg < 2.0 || m.hue_deg > 358.0, "{m:?}");
        // medians of the three pixels inside
        assert!((m.saturation - 1.0).abs() < 1e-9, "{m:?}");
        assert!((m.intensity - 255.0).abs() < 1e-9, "{m:?}");
        assert!(measure(&img, &[[-5.0, 0.0]]).is_none());
    }

    #[test]
    fn an_occluder_over_a_third_of_the_samples_does_not_move_the_colour() {
        // a red ring (hue about 2°) with a third of its samples on a green slat
        let mut img = RgbImage::new(12, 1);
        for x in 0..12 {
            let px = if x % 3 == 0 {
                [40, 200, 60]
            } else if x % 2 == 0 {
                [220, 10, 0]
            } else {
                [200, 0, 14]
            };
            img.put_pixel(x, 0, image::Rgb(px));
        }
        let pts: Vec<[f64; 2]> = (0..12).map(|x| [x as f64, 0.0]).collect();
        let m = measure(&img, &pts).unwrap();
        assert!(angle_diff_deg(m.hue_deg, 0.0) < 4.0, "{m:?}");
        assert!(
            m.saturation > 0.95 && (m.intensity - 210.0).abs() < 11.0,
            "{m:?}"
        );
        // the plain mean hue would be far off: the occluder is in the samples
        let (hs, ws): (Vec<f64>, Vec<f64>) = (0..12)
            .map(|x| {
                let (h, s, _) = rgb_to_hsv(img.get_pixel(x, 0).0);
                (h, s)
            })
            .unzip();
        let (mean, _) = circular_mean_std_deg(&hs, Some(&ws)).unwrap();
        assert!(angle_diff_deg(mean, 0.0) > 20.0, "{mean}");
        // an achromatic set of samples has hue 0 and no saturation
        let grey = RgbImage::from_pixel(3, 1, image::Rgb([90, 90, 90]));
        let g = measure(&grey, &[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]).unwrap();
        assert_eq!((g.hue_deg, g.saturation), (0.0, 0.0));
    }

    #[test]
    fn the_weighted_circular_median_is_the_direct_minimiser() {
        // the O(n²) definition, kept here as the reference
        let direct = |hues: &[f64], w: &[f64]| -> Option<f64> {
            let cost = |h: f64| -> f64 {
                hues.iter()
                    .zip(w)
                    .map(|(&x, &s)| s * angle_diff_deg(x, h))
                    .sum()
            };
            (0..hues.len())
                .filter(|&i| w[i] > 0.0)
                .map(|i| (cost(hues[i]), hues[i]))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)))
                .map(|(_, h)| h)
        };
        // a small deterministic generator: clusters across 0°, ties, zero weights
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for trial in 0..400 {
            let n = 1 + trial % 60;
            let centre = 360.0 * next();
            let hues: Vec<f64> = (0..n)
                .map(|_| {
                    let h = if next() < 0.7 {
                        centre + 40.0 * (next() - 0.5)
                    } else {
                        360.0 * next()
                    };
                    // coarse hues repeat, as pixels of one material do
                    (h.rem_euclid(360.0) * 4.0).round().rem_euclid(1440.0) / 4.0
                })
                .collect();
            let w: Vec<f64> = (0..n)
                .map(|_| if next() < 0.1 { 0.0 } else { next() })
                .collect();
            assert_eq!(
                weighted_circular_median_deg(&hues, &w),
                direct(&hues, &w),
                "{hues:?} {w:?}"
            );
        }
        assert_eq!(
            weighted_circular_median_deg(&[10.0, 20.0], &[0.0, 0.0]),
            None
        );
        // two opposite hues of equal weight tie: the smaller is chosen
        assert_eq!(
            weighted_circular_median_deg(&[270.0, 90.0], &[1.0, 1.0]),
            Some(90.0)
        );
    }
}
