//! Gradient, non-maximum suppression and hysteresis over smoothed planes.

/// Pixel state: not an edge (or suppressed).
pub(super) const NONE: u8 = 0;
/// Pixel state: local maximum with magnitude in [low, high).
pub(super) const WEAK: u8 = 1;
/// Pixel state: accepted edge pixel.
pub(super) const EDGE: u8 = 2;

use super::smooth::RowSmoother;

/// One or three (colour) smoothed planes of the same size. The gradient at a
/// pixel is the central difference of the plane with the largest magnitude
/// there (max channel response).
pub(super) struct Planes {
    pub planes: Vec<Vec<f32>>,
    pub w: usize,
    pub h: usize,
}

/// Gradient rows of one image row.
#[derive(Clone)]
pub(super) struct GradRow {
    pub gx: Vec<f32>,
    pub gy: Vec<f32>,
    /// Squared magnitude.
    pub m2: Vec<f32>,
}

impl GradRow {
    fn new(w: usize) -> Self {
        Self {
            gx: vec![0.0; w],
            gy: vec![0.0; w],
            m2: vec![0.0; w],
        }
    }
}

/// Central-difference gradient of one plane for row `y` (borders replicated).
#[inline(always)]
fn plane_grad_row(s: &[f32], w: usize, h: usize, y: usize, out: &mut GradRow) {
    let row = &s[y * w..y * w + w];
    let up = &s[y.saturating_sub(1) * w..][..w];
    let dn = &s[(y + 1).min(h - 1) * w..][..w];
    let (gx, gy, m2) = (&mut out.gx[..w], &mut out.gy[..w], &mut out.m2[..w]);
    for ((g, &a), &b) in gy.iter_mut().zip(up).zip(dn) {
        *g = 0.5 * (b - a);
    }
    gx[0] = 0.5 * (row[1] - row[0]);
    gx[w - 1] = 0.5 * (row[w - 1] - row[w - 2]);
    for ((g, &a), &b) in gx[1..w - 1].iter_mut().zip(&row[..w - 2]).zip(&row[2..]) {
        *g = 0.5 * (b - a);
    }
    for ((m, &a), &b) in m2.iter_mut().zip(&*gx).zip(&*gy) {
        *m = a * a + b * b;
    }
}

impl Planes {
    /// Gradient rows for row `y`; `tmp` is scratch for colour input.
    #[inline(always)]
    pub fn grad_row(&self, y: usize, out: &mut GradRow, tmp: &mut GradRow) {
        let (w, h) = (self.w, self.h);
        plane_grad_row(&self.planes[0], w, h, y, out);
        for p in &self.planes[1..] {
            plane_grad_row(p, w, h, y, tmp);
            let (ogx, ogy, om2) = (&mut out.gx[..w], &mut out.gy[..w], &mut out.m2[..w]);
            let (tgx, tgy, tm2) = (&tmp.gx[..w], &tmp.gy[..w], &tmp.m2[..w]);
            for x in 0..w {
                // Branch-free select so that it vectorises.
                let better = tm2[x] > om2[x];
                ogx[x] = if better { tgx[x] } else { ogx[x] };
                ogy[x] = if better { tgy[x] } else { ogy[x] };
                om2[x] = if better { tm2[x] } else { om2[x] };
            }
        }
    }

    /// Gradient `(gx, gy, magnitude)` at pixel `(x, y)` (inside the image),
    /// identical to what [`Planes::grad_row`] computes there.
    #[inline(always)]
    pub fn grad_at(&self, x: usize, y: usize) -> (f32, f32, f32) {
        let (w, h) = (self.w, self.h);
        let (xl, xr) = if x == 0 {
            (0, 1)
        } else if x == w - 1 {
            (w - 2, w - 1)
        } else {
            (x - 1, x + 1)
        };
        let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (il, ir, iu, id) = (y * w + xl, y * w + xr, yu * w + x, yd * w + x);
        if let [s] = self.planes.as_slice() {
            let gx = 0.5 * (s[ir] - s[il]);
            let gy = 0.5 * (s[id] - s[iu]);
            return (gx, gy, (gx * gx + gy * gy).sqrt());
        }
        let mut best = (0.0f32, 0.0f32, -1.0f32);
        for s in &self.planes {
            let gx = 0.5 * (s[ir] - s[il]);
            let gy = 0.5 * (s[id] - s[iu]);
            let m2 = gx * gx + gy * gy;
            if m2 > best.2 {
                best = (gx, gy, m2);
            }
        }
        (best.0, best.1, best.2.sqrt())
    }

    /// Gradient magnitude over the whole image (row-major).
    pub fn magnitudes(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.w * self.h);
        let (mut row, mut tmp) = (GradRow::new(self.w), GradRow::new(self.w));
        for y in 0..self.h {
            self.grad_row(y, &mut row, &mut tmp);
            out.extend(row.m2.iter().map(|m| m.sqrt()));
        }
        out
    }
}

/// Where the smoothed planes come from in [`nms_hysteresis`].
pub(super) enum Source<'a> {
    /// The planes are already complete.
    Smoothed,
    /// The planes start empty; rows are smoothed from these 8-bit planes on
    /// demand (fused with the gradient and NMS, so each row is used while it
    /// is in cache).
    Raw(&'a [&'a [u8]], f32),
}

/// Non-maximum suppression and hysteresis. Returns the pixel state image
/// (`EDGE` = accepted edge pixel; other values are not edges) and the edge
/// pixels in raster order. Only pixels with `1 <= x <= w-2`, `1 <= y <= h-2`
/// can be edges. Needs `w, h >= 3`.
///
/// A pixel is a maximum when its magnitude is greater than the neighbour
/// before it and not less than the one after it along x (if `|gx| >= |gy|`)
/// or along y (Devernay / von Gioi & Randall), and at least `low`; maxima of
/// at least `high` seed edges, which grow through 8-connected maxima.
pub(super) fn nms_hysteresis(
    planes: &mut Planes,
    source: Source<'_>,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { nms_hysteresis_avx2(planes, source, low, high) };
        }
    }
    nms_hysteresis_impl(planes, source, low, high)
}

/// [`nms_hysteresis_impl`] compiled for AVX2 (same results: no reassociation
/// or contraction, only wider vectors).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn nms_hysteresis_avx2(
    planes: &mut Planes,
    source: Source<'_>,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>) {
    nms_hysteresis_impl(planes, source, low, high)
}

#[inline(always)]
fn nms_hysteresis_impl(
    planes: &mut Planes,
    source: Source<'_>,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>) {
    let (w, h) = (planes.w, planes.h);
    let (low2, high2) = (low * low, high * high);
    let mut smoother = match source {
        Source::Raw(srcs, sigma) => {
            planes.planes = srcs.iter().map(|_| Vec::with_capacity(w * h)).collect();
            Some((srcs, RowSmoother::new(sigma, w)))
        }
        Source::Smoothed => None,
    };
    let mut state = vec![NONE; w * h];
    let mut stack: Vec<u32> = Vec::new();
    let mut rows = [GradRow::new(w), GradRow::new(w), GradRow::new(w)];
    let mut tmp = GradRow::new(w);
    ensure(planes, &mut smoother, 2);
    planes.grad_row(0, &mut rows[0], &mut tmp);
    planes.grad_row(1, &mut rows[1], &mut tmp);
    for y in 1..h - 1 {
        // rows[(y-1)%3], rows[y%3], rows[(y+1)%3] are rows y-1, y, y+1.
        ensure(planes, &mut smoother, y + 2);
        planes.grad_row(y + 1, &mut rows[(y + 1) % 3], &mut tmp);
        let (u, c, d) = (&rows[(y - 1) % 3], &rows[y % 3], &rows[(y + 1) % 3]);
        let st = &mut state[y * w + 1..y * w + w - 1];
        nms_row(c, u, d, st, low2, high2);
        push_seeds(st, y * w + 1, &mut stack);
    }
    ensure(planes, &mut smoother, h - 1);

    // Hysteresis; every accepted pixel is recorded once.
    let mut pixels = stack.clone();
    let w_i = w as isize;
    let offs: [isize; 8] = [-w_i - 1, -w_i, -w_i + 1, -1, 1, w_i - 1, w_i, w_i + 1];
    while let Some(i) = stack.pop() {
        for &o in &offs {
            let j = (i as isize + o) as usize;
            if state[j] == WEAK {
                state[j] = EDGE;
                stack.push(j as u32);
                pixels.push(j as u32);
            }
        }
    }
    pixels.sort_unstable();
    (state, pixels)
}

/// Makes smoothed rows `0..=y` available (when smoothing on demand).
#[inline(always)]
fn ensure(planes: &mut Planes, smoother: &mut Option<(&[&[u8]], RowSmoother)>, y: usize) {
    if let Some((srcs, sm)) = smoother.as_mut() {
        let (w, h) = (planes.w, planes.h);
        let y = y.min(h - 1);
        for (src, plane) in srcs.iter().zip(planes.planes.iter_mut()) {
            while plane.len() < (y + 1) * w {
                let yy = plane.len() / w;
                sm.row(src, w, h, yy, plane);
            }
        }
    }
}

/// NMS of the interior of one row (`st` covers x = 1..w-1).
#[inline(always)]
fn nms_row(c: &GradRow, u: &GradRow, d: &GradRow, st: &mut [u8], low2: f32, high2: f32) {
    let n = st.len();
    let m = &c.m2[1..n + 1];
    let left = &c.m2[..n];
    let right = &c.m2[2..n + 2];
    let up = &u.m2[1..n + 1];
    let dn = &d.m2[1..n + 1];
    let gx = &c.gx[1..n + 1];
    let gy = &c.gy[1..n + 1];
    for i in 0..n {
        // Branch-free so that it vectorises: both axis tests, then select.
        let mi = m[i];
        let horiz = gx[i].abs() >= gy[i].abs();
        let max_h = (mi > left[i]) & (mi >= right[i]);
        let max_v = (mi > up[i]) & (mi >= dn[i]);
        let keep = ((horiz & max_h) | (!horiz & max_v)) & (mi >= low2);
        st[i] = u8::from(keep) + u8::from(keep & (mi >= high2));
    }
}

/// Pushes the indices of `EDGE` pixels of a state row (starting at pixel
/// index `base`).
#[inline]
fn push_seeds(st: &[u8], base: usize, stack: &mut Vec<u32>) {
    // Bit 1 of each byte is set exactly for EDGE (2) among NONE/WEAK/EDGE.
    const EDGE_BITS: u64 = 0x0202_0202_0202_0202;
    const _: () = assert!(EDGE == 2 && WEAK == 1 && NONE == 0);
    let mut chunks = st.chunks_exact(8);
    let mut x = 0;
    for ch in &mut chunks {
        let word = u64::from_le_bytes(ch.try_into().expect("8 bytes"));
        let mut bits = word & EDGE_BITS;
        while bits != 0 {
            let k = bits.trailing_zeros() as usize / 8;
            stack.push((base + x + k) as u32);
            bits &= bits - 1;
        }
        x += 8;
    }
    for (k, &v) in chunks.remainder().iter().enumerate() {
        if v == EDGE {
            stack.push((base + x + k) as u32);
        }
    }
}
