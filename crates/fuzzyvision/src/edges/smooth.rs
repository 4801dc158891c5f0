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

/// Pixels per block in the fixed-radius smoothing loops.
const L: usize = 16;

/// Row-by-row separable Gaussian smoothing of 8-bit planes (borders
/// replicated): each call produces one output row, so the gradient and NMS
/// can consume it while it is still in cache.
pub(super) struct RowSmoother {
    /// Half kernel (`k[0]` centre); empty when smoothing is off.
    k: Vec<f32>,
    /// One vertically smoothed row, padded by `r` replicated pixels each side.
    vrow: Vec<f32>,
}

impl RowSmoother {
    /// A smoother for rows of width `w` (`sigma <= 0`: plain conversion).
    pub fn new(sigma: f32, w: usize) -> Self {
        let k = if sigma > 0.0 {
            half_kernel(sigma)
        } else {
            Vec::new()
        };
        let r = k.len().saturating_sub(1);
        Self {
            k,
            vrow: vec![0.0; w + 2 * r],
        }
    }

    /// Writes smoothed row `y` of the `w`×`h` plane `src` to `out` (length `w`).
    #[inline(always)]
    pub fn row(&mut self, src: &[u8], w: usize, h: usize, y: usize, out: &mut [f32]) {
        let clamp_row = |y: isize| -> &[u8] {
            let yy = y.clamp(0, h as isize - 1) as usize;
            &src[yy * w..yy * w + w]
        };
        if self.k.is_empty() {
            for (o, &v) in out[..w].iter_mut().zip(clamp_row(y as isize)) {
                *o = f32::from(v);
            }
            return;
        }
        let r = self.k.len() - 1;
        match r {
            1 => self.row_r::<1>(src, w, h, y, out),
            2 => self.row_r::<2>(src, w, h, y, out),
            3 => self.row_r::<3>(src, w, h, y, out),
            4 => self.row_r::<4>(src, w, h, y, out),
            5 => self.row_r::<5>(src, w, h, y, out),
            6 => self.row_r::<6>(src, w, h, y, out),
            _ => self.row_any(src, w, h, y, out),
        }
    }

    /// [`RowSmoother::row`] for kernel radius `R` known at compile time: each
    /// pass is one loop over the row, summing the taps in registers.
    #[inline(always)]
    fn row_r<const R: usize>(&mut self, src: &[u8], w: usize, h: usize, y: usize, out: &mut [f32]) {
        let row = |y: isize| -> &[u8] {
            let yy = y.clamp(0, h as isize - 1) as usize;
            &src[yy * w..yy * w + w]
        };
        let k0 = self.k[0];
        let k: [f32; R] = std::array::from_fn(|j| self.k[j + 1]);
        let c = row(y as isize);
        let up: [&[u8]; R] = std::array::from_fn(|j| row(y as isize - 1 - j as isize));
        let dn: [&[u8]; R] = std::array::from_fn(|j| row(y as isize + 1 + j as isize));
        {
            // Blocks of L pixels: fixed-size inner loops vectorise, the taps
            // stay in registers.
            let v = &mut self.vrow[R..R + w];
            let vert = |x0: usize, n: usize, v: &mut [f32]| {
                let mut acc = [0.0f32; L];
                for l in 0..n {
                    acc[l] = k0 * f32::from(c[x0 + l]);
                }
                for j in 0..R {
                    let (a, b) = (&up[j][x0..x0 + n], &dn[j][x0..x0 + n]);
                    for l in 0..n {
                        acc[l] += k[j] * f32::from(u16::from(a[l]) + u16::from(b[l]));
                    }
                }
                v[x0..x0 + n].copy_from_slice(&acc[..n]);
            };
            let full = w / L * L;
            for x0 in (0..full).step_by(L) {
                let mut acc = [0.0f32; L];
                let cb: &[u8; L] = c[x0..x0 + L].try_into().expect("block");
                for l in 0..L {
                    acc[l] = k0 * f32::from(cb[l]);
                }
                for j in 0..R {
                    let a: &[u8; L] = up[j][x0..x0 + L].try_into().expect("block");
                    let b: &[u8; L] = dn[j][x0..x0 + L].try_into().expect("block");
                    for l in 0..L {
                        acc[l] += k[j] * f32::from(u16::from(a[l]) + u16::from(b[l]));
                    }
                }
                v[x0..x0 + L].copy_from_slice(&acc);
            }
            vert(full, w - full, v);
        }
        let vrow = &mut self.vrow;
        let (first, last) = (vrow[R], vrow[R + w - 1]);
        vrow[..R].iter_mut().for_each(|v| *v = first);
        vrow[R + w..].iter_mut().for_each(|v| *v = last);
        let centre = &vrow[R..R + w];
        let left: [&[f32]; R] = std::array::from_fn(|j| &vrow[R - 1 - j..R - 1 - j + w]);
        let right: [&[f32]; R] = std::array::from_fn(|j| &vrow[R + 1 + j..R + 1 + j + w]);
        let o = &mut out[..w];
        let full = w / L * L;
        for x0 in (0..full).step_by(L) {
            let cb: &[f32; L] = centre[x0..x0 + L].try_into().expect("block");
            let mut acc = [0.0f32; L];
            for l in 0..L {
                acc[l] = k0 * cb[l];
            }
            for j in 0..R {
                let a: &[f32; L] = left[j][x0..x0 + L].try_into().expect("block");
                let b: &[f32; L] = right[j][x0..x0 + L].try_into().expect("block");
                for l in 0..L {
                    acc[l] += k[j] * (a[l] + b[l]);
                }
            }
            o[x0..x0 + L].copy_from_slice(&acc);
        }
        for x in full..w {
            let mut s = k0 * centre[x];
            for j in 0..R {
                s += k[j] * (left[j][x] + right[j][x]);
            }
            o[x] = s;
        }
    }

    /// [`RowSmoother::row`] for any radius, tap by tap.
    fn row_any(&mut self, src: &[u8], w: usize, h: usize, y: usize, out: &mut [f32]) {
        let clamp_row = |y: isize| -> &[u8] {
            let yy = y.clamp(0, h as isize - 1) as usize;
            &src[yy * w..yy * w + w]
        };
        let k = &self.k;
        let r = k.len() - 1;
        let k0 = k[0];
        {
            let v = &mut self.vrow[r..r + w];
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
        let vrow = &mut self.vrow;
        let (first, last) = (vrow[r], vrow[r + w - 1]);
        vrow[..r].iter_mut().for_each(|v| *v = first);
        vrow[r + w..].iter_mut().for_each(|v| *v = last);
        let o = &mut out[..w];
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
}

/// Gaussian-smoothed copy of an 8-bit plane (`w`×`h`, row-major), as f32.
/// `sigma <= 0` converts without smoothing.
pub(super) fn blur_u8(src: &[u8], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    debug_assert_eq!(src.len(), w * h);
    let mut out = vec![0.0; w * h];
    let mut sm = RowSmoother::new(sigma, w);
    for (y, row) in out.chunks_exact_mut(w.max(1)).enumerate() {
        sm.row(src, w, h, y, row);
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
        for sigma in [0.3f32, 0.7, 1.0, 1.3, 1.7, 2.2, 3.0] {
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
                            let wgt =
                                f64::from(k[dx.unsigned_abs()]) * f64::from(k[dy.unsigned_abs()]);
                            s += wgt * f64::from(src[yy * w + xx]);
                        }
                    }
                    let got = f64::from(out[y as usize * w + x as usize]);
                    assert!(
                        (got - s).abs() < 1e-3,
                        "sigma {sigma} ({x}, {y}): {got} vs {s}"
                    );
                }
            }
        }
    }
}
