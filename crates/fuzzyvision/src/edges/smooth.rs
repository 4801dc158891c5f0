//! Separable Gaussian smoothing of 8-bit planes into f32, borders replicated.

/// Half of a normalised Gaussian kernel: `k[0]` is the centre tap, `k[j]` the
/// weight at distance `j`, radius `ceil(3 sigma)` (at least 1).
pub(super) fn half_kernel(sigma: f32) -> Vec<f32> {
    let r = ((3.0 * sigma).ceil() as usize).max(1);
    let k: Vec<f32> = (0..=r)
        .map(|j| {
            let d = j as f32;
            (-d * d / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = k[0] + 2.0 * k[1..].iter().sum::<f32>();
    k.iter().map(|v| v / sum).collect()
}

/// Gaussian-smoothed copy of an 8-bit plane (`w`×`h`, row-major), as f32.
/// `sigma <= 0` converts without smoothing.
pub(super) fn blur_u8(src: &[u8], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    debug_assert_eq!(src.len(), w * h);
    let mut out = vec![0.0f32; w * h];
    if sigma <= 0.0 {
        for (o, &v) in out.iter_mut().zip(src) {
            *o = f32::from(v);
        }
        return out;
    }
    let k = half_kernel(sigma);
    let r = k.len() - 1;
    let k0 = k[0];
    // One vertically smoothed row, padded by `r` replicated pixels each side.
    let mut vrow = vec![0.0f32; w + 2 * r];
    let clamp_row = |y: isize| -> &[u8] {
        let yy = y.clamp(0, h as isize - 1) as usize;
        &src[yy * w..yy * w + w]
    };
    for y in 0..h {
        {
            let v = &mut vrow[r..r + w];
            let c = clamp_row(y as isize);
            for (o, &a) in v.iter_mut().zip(c) {
                *o = k0 * f32::from(a);
            }
            for (j, &kj) in k.iter().enumerate().skip(1) {
                let a = clamp_row(y as isize - j as isize);
                let b = clamp_row(y as isize + j as isize);
                for ((o, &p), &q) in v.iter_mut().zip(a).zip(b) {
                    *o += kj * f32::from(u16::from(p) + u16::from(q));
                }
            }
        }
        let (first, last) = (vrow[r], vrow[r + w - 1]);
        vrow[..r].iter_mut().for_each(|v| *v = first);
        vrow[r + w..].iter_mut().for_each(|v| *v = last);
        let o = &mut out[y * w..y * w + w];
        for (o, &c) in o.iter_mut().zip(&vrow[r..r + w]) {
            *o = k0 * c;
        }
        for (j, &kj) in k.iter().enumerate().skip(1) {
            let left = &vrow[r - j..r - j + w];
            let right = &vrow[r + j..r + j + w];
            for ((o, &a), &b) in o.iter_mut().zip(left).zip(right) {
                *o += kj * (a + b);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_is_normalised_and_blur_keeps_constants() {
        for sigma in [0.5, 1.0, 1.7, 3.0] {
            let k = half_kernel(sigma);
            let s = k[0] + 2.0 * k[1..].iter().sum::<f32>();
            assert!((s - 1.0).abs() < 1e-6);
        }
        let src = vec![77u8; 9 * 5];
        for v in blur_u8(&src, 9, 5, 2.0) {
            assert!((v - 77.0).abs() < 1e-3);
        }
    }

    #[test]
    fn blur_matches_direct_convolution() {
        let (w, h) = (13usize, 7usize);
        let src: Vec<u8> = (0..w * h).map(|i| ((i * 37) % 251) as u8).collect();
        let sigma = 1.3;
        let k = half_kernel(sigma);
        let r = k.len() as isize - 1;
        let out = blur_u8(&src, w, h, sigma);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut s = 0.0f64;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let xx = (x + dx).clamp(0, w as isize - 1) as usize;
                        let yy = (y + dy).clamp(0, h as isize - 1) as usize;
                        let wgt = f64::from(k[dx.unsigned_abs()]) * f64::from(k[dy.unsigned_abs()]);
                        s += wgt * f64::from(src[yy * w + xx]);
                    }
                }
                let got = f64::from(out[y as usize * w + x as usize]);
                assert!((got - s).abs() < 1e-3, "({x}, {y}): {got} vs {s}");
            }
        }
    }
}
