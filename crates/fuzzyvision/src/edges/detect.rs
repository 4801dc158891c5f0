//! Gradient, non-maximum suppression and hysteresis over smoothed planes.
//!
//! Each pixel has one state byte: the pixel state in the low [`STATE_BITS`]
//! bits ([`NONE`], [`WEAK`], [`EDGE`], and the linking stage's own values)
//! and, for NMS maxima, the gradient direction sector ([`dir_code`]) in the
//! high bits, so that linking reads one byte per neighbour.

/// Pixel state: not an edge (or suppressed).
pub(super) const NONE: u8 = 0;
/// Pixel state: local maximum with magnitude in [low, high).
pub(super) const WEAK: u8 = 1;
/// Pixel state: accepted edge pixel.
pub(super) const EDGE: u8 = 2;
/// Low bits of a state byte holding the pixel state; the rest hold the
/// direction sector.
pub(super) const STATE_BITS: u32 = 3;
/// Mask of the pixel state in a state byte.
pub(super) const STATE_MASK: u8 = (1 << STATE_BITS) - 1;

use super::smooth::RowSmoother;
use super::EdgePoint;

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
    grad_of_rows(up, row, dn, out);
}

/// Central-difference gradient of the middle row of three (rows already
/// clamped at the image border), columns clamped.
#[inline(always)]
fn grad_of_rows(up: &[f32], row: &[f32], dn: &[f32], out: &mut GradRow) {
    let w = row.len();
    let (up, dn) = (&up[..w], &dn[..w]);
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

/// Keeps, per pixel, the gradient of larger magnitude (max channel response).
#[inline(always)]
fn take_max(out: &mut GradRow, tmp: &GradRow) {
    let w = out.m2.len();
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

impl Planes {
    /// Gradient rows for row `y`; `tmp` is scratch for colour input.
    #[inline(always)]
    pub fn grad_row(&self, y: usize, out: &mut GradRow, tmp: &mut GradRow) {
        let (w, h) = (self.w, self.h);
        plane_grad_row(&self.planes[0], w, h, y, out);
        for p in &self.planes[1..] {
            plane_grad_row(p, w, h, y, tmp);
            take_max(out, tmp);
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

/// Sub-pixel edge point candidates (every NMS maximum ≥ low), by row.
pub(super) struct Candidates {
    /// Width of the image, pixels.
    pub w: usize,
    /// One bit per pixel (row-major, bit `i % 64` of word `i / 64`): set
    /// where there is a candidate.
    pub bits: Vec<u64>,
    /// Per word of `bits`: the number of candidates before it (so the
    /// candidate at pixel `i` is number `rank[i / 64]` + the set bits below
    /// it in its word).
    pub rank: Vec<u32>,
    /// Sub-pixel point and gradient of each candidate, in raster order.
    pub points: Vec<EdgePoint>,
}

/// Number of gradient direction sectors of [`dir_code`] (11.25° each).
pub(super) const DIR_SECTORS: u8 = 32;
const _: () = assert!((DIR_SECTORS as u32) << STATE_BITS == 256);

/// Sectors per radian.
pub(super) const SECTOR_SCALE: f32 = DIR_SECTORS as f32 / std::f32::consts::TAU;

/// Sector of the gradient direction `atan2(gy, gx)` in `0..DIR_SECTORS`
/// (rational arctangent approximation, error < 0.25°; no `atan2`).
#[inline(always)]
pub(super) fn dir_code(gx: f32, gy: f32) -> u8 {
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};
    let (ax, ay) = (gx.abs(), gy.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    let r = if hi > 0.0 { lo / hi } else { 0.0 };
    let mut a = FRAC_PI_4 * r + 0.273 * r * (1.0 - r);
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if gx < 0.0 {
        a = PI - a;
    }
    if gy < 0.0 {
        a = TAU - a;
    }
    // a is in [0, 2π], so the sector index is in 0..=32; via i32, which
    // vectorises better than a direct (saturating) conversion to u8.
    ((a * SECTOR_SCALE) as u8) % DIR_SECTORS
}

impl Candidates {
    /// Empty candidates of a `w`×`h` image.
    pub fn new(w: usize, h: usize) -> Self {
        let words = (w * h).div_ceil(64);
        Self {
            w,
            bits: vec![0; words],
            rank: vec![0; words],
            points: Vec::new(),
        }
    }

    /// Appends the candidate at pixel index `i`; candidates must come in
    /// raster order.
    #[inline(always)]
    pub fn push(&mut self, i: usize, p: EdgePoint) {
        self.bits[i / 64] |= 1 << (i % 64);
        self.points.push(p);
    }

    /// Eight writable slots after the last candidate, for [`Candidates::commit8`].
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub fn slots8(&mut self) -> &mut [EdgePoint; 8] {
        let at = self.points.len();
        let zero = EdgePoint {
            x: 0.0,
            y: 0.0,
            gx: 0.0,
            gy: 0.0,
        };
        self.points.resize(at + 8, zero);
        (&mut self.points[at..at + 8]).try_into().expect("8 slots")
    }

    /// Keeps the first `lanes.count_ones()` of the slots of the last
    /// [`Candidates::slots8`]: the candidates among pixels `i0..i0 + 8`
    /// (bit `l` of `lanes` set: pixel `i0 + l`), in raster order after the
    /// earlier ones.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub fn commit8(&mut self, i0: usize, lanes: u8) {
        let len = self.points.len() - 8 + lanes.count_ones() as usize;
        self.points.truncate(len);
        let m = u128::from(lanes) << (i0 % 64);
        let word = i0 / 64;
        self.bits[word] |= m as u64;
        if m >> 64 != 0 {
            self.bits[word + 1] |= (m >> 64) as u64;
        }
    }

    /// Fills `rank` once all candidates are pushed.
    pub fn finish(&mut self) {
        let mut acc = 0u32;
        for (r, &b) in self.rank.iter_mut().zip(&self.bits) {
            *r = acc;
            acc += b.count_ones();
        }
    }

    /// The candidate at pixel index `i` (must be an NMS maximum).
    #[inline(always)]
    pub fn at(&self, i: usize) -> EdgePoint {
        let (word, bit) = (i / 64, i % 64);
        debug_assert!(self.bits[word] >> bit & 1 == 1);
        let below = self.bits[word] & ((1u64 << bit) - 1);
        self.points[self.rank[word] as usize + below.count_ones() as usize]
    }
}

/// Smoothing, gradient, NMS with sub-pixel candidates, and hysteresis, in
/// one streaming pass over the rows of one (grey) or three (colour) 8-bit
/// planes: only three smoothed rows and three gradient rows are kept.
///
/// Returns the pixel state image (`EDGE` = accepted edge pixel; other values
/// are not edges), the edge pixels in raster order, and the candidates. Only
/// pixels with `1 <= x <= w-2`, `1 <= y <= h-2` can be edges. Needs
/// `w, h >= 3`.
///
/// A pixel is a maximum when its magnitude is greater than the neighbour
/// before it and not less than the one after it along x (if `|gx| >= |gy|`)
/// or along y (Devernay / von Gioi & Randall), and at least `low`; maxima of
/// at least `high` seed edges, which grow through 8-connected maxima.
/// Devernay's sub-pixel offset: with magnitudes `a, b, c` at the previous,
/// current and next pixel along that axis, the parabola's vertex lies at
/// `0.5 (a − c) / (a − 2b + c)` pixels from the current one.
pub(super) fn nms_hysteresis(
    srcs: &[&[u8]],
    w: usize,
    h: usize,
    sigma: f32,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>, Candidates) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { nms_hysteresis_avx2(srcs, w, h, sigma, low, high) };
        }
    }
    nms_hysteresis_impl::<false>(srcs, w, h, sigma, low, high)
}

/// [`nms_hysteresis_impl`] compiled for AVX2 (same results: no reassociation
/// or contraction, only wider vectors).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn nms_hysteresis_avx2(
    srcs: &[&[u8]],
    w: usize,
    h: usize,
    sigma: f32,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>, Candidates) {
    nms_hysteresis_impl::<true>(srcs, w, h, sigma, low, high)
}

/// Smoothed row `r` of every plane into ring slot `r % 3`.
#[inline(always)]
fn smooth_into_ring(
    srcs: &[&[u8]],
    w: usize,
    h: usize,
    r: usize,
    sm: &mut RowSmoother,
    ring: &mut [Vec<f32>],
) {
    for (src, slots) in srcs.iter().zip(ring.iter_mut()) {
        sm.row(src, w, h, r, &mut slots[(r % 3) * w..(r % 3) * w + w]);
    }
}

/// Gradient row `k` from the ring (needs smoothed rows k-1..=k+1, clamped).
#[inline(always)]
fn grad_from_ring(
    ring: &[Vec<f32>],
    w: usize,
    h: usize,
    k: usize,
    out: &mut GradRow,
    tmp: &mut GradRow,
) {
    let slot = |r: usize| (r % 3) * w;
    let (ru, rc, rd) = (slot(k.saturating_sub(1)), slot(k), slot((k + 1).min(h - 1)));
    let s = &ring[0];
    grad_of_rows(&s[ru..ru + w], &s[rc..rc + w], &s[rd..rd + w], out);
    for s in &ring[1..] {
        grad_of_rows(&s[ru..ru + w], &s[rc..rc + w], &s[rd..rd + w], tmp);
        take_max(out, tmp);
    }
}

/// `AVX2`: the CPU has AVX2 (see [`row_candidates`]).
#[inline(always)]
fn nms_hysteresis_impl<const AVX2: bool>(
    srcs: &[&[u8]],
    w: usize,
    h: usize,
    sigma: f32,
    low: f32,
    high: f32,
) -> (Vec<u8>, Vec<u32>, Candidates) {
    let (low2, high2) = (low * low, high * high);
    let mut sm = RowSmoother::new(sigma, w);
    // Per plane: smoothed rows in a ring of 3 (row r in slot r % 3).
    let mut ring: Vec<Vec<f32>> = srcs.iter().map(|_| vec![0.0; 3 * w]).collect();
    let mut state = vec![NONE; w * h];
    // WEAK pixels in raster order (few: most maxima are strong).
    let mut weak: Vec<u32> = Vec::new();
    let mut cands = Candidates::new(w, h);
    let mut rows = [GradRow::new(w), GradRow::new(w), GradRow::new(w)];
    let mut tmp = GradRow::new(w);
    smooth_into_ring(srcs, w, h, 0, &mut sm, &mut ring);
    smooth_into_ring(srcs, w, h, 1, &mut sm, &mut ring);
    grad_from_ring(&ring, w, h, 0, &mut rows[0], &mut tmp);
    smooth_into_ring(srcs, w, h, 2, &mut sm, &mut ring);
    grad_from_ring(&ring, w, h, 1, &mut rows[1], &mut tmp);
    for y in 1..h - 1 {
        // rows[(y-1)%3], rows[y%3], rows[(y+1)%3] are gradient rows y-1, y, y+1.
        let k = y + 1;
        if k + 1 < h {
            smooth_into_ring(srcs, w, h, k + 1, &mut sm, &mut ring);
        }
        grad_from_ring(&ring, w, h, k, &mut rows[k % 3], &mut tmp);
        let (u, c, d) = (&rows[(y - 1) % 3], &rows[y % 3], &rows[(y + 1) % 3]);
        let st = &mut state[y * w + 1..y * w + w - 1];
        nms_row(c, u, d, st, low2, high2);
        push_state(st, y * w + 1, WEAK, &mut weak);
        row_candidates::<AVX2>(st, y, u, c, d, &mut cands);
    }
    cands.finish();

    // Hysteresis. A weak pixel is accepted when its 8-connected component
    // of weak pixels touches a strong one. So growth starts at the weak
    // pixels next to a strong one and runs through weak pixels only: the
    // strong pixels (most of them on textured scenes) are never visited.
    let w_i = w as isize;
    let offs: [isize; 8] = [-w_i - 1, -w_i, -w_i + 1, -1, 1, w_i - 1, w_i, w_i + 1];
    let mut stack: Vec<u32> = Vec::new();
    for &i in &weak {
        let i = i as usize;
        if state[i] & STATE_MASK != WEAK
            || !offs
                .iter()
                .any(|&o| state[(i as isize + o) as usize] & STATE_MASK == EDGE)
        {
            continue;
        }
        state[i] += EDGE - WEAK;
        stack.push(i as u32);
        while let Some(k) = stack.pop() {
            for &o in &offs {
                let j = (k as isize + o) as usize;
                if state[j] & STATE_MASK == WEAK {
                    state[j] += EDGE - WEAK;
                    stack.push(j as u32);
                }
            }
        }
    }
    // The accepted pixels in raster order: the candidates (set bits of the
    // candidate plane) that are edges now.
    let mut pixels = Vec::with_capacity(cands.points.len());
    for (k, &word) in cands.bits.iter().enumerate() {
        let mut bits = word;
        while bits != 0 {
            let i = k * 64 + bits.trailing_zeros() as usize;
            if state[i] & STATE_MASK == EDGE {
                pixels.push(i as u32);
            }
            bits &= bits - 1;
        }
    }
    (state, pixels, cands)
}

/// Sub-pixel position and direction sector of a candidate at `x` of row `y`
/// (`c` its gradient row, `u`, `d` the rows above and below): Devernay's
/// parabola vertex along the NMS axis.
#[inline(always)]
fn candidate_at(x: usize, y: usize, u: &GradRow, c: &GradRow, d: &GradRow) -> (EdgePoint, u8) {
    let (gx, gy) = (c.gx[x], c.gy[x]);
    let horiz = gx.abs() >= gy.abs();
    let (a2, c2) = if horiz {
        (c.m2[x - 1], c.m2[x + 1])
    } else {
        (u.m2[x], d.m2[x])
    };
    let off = devernay_offset(a2, c.m2[x], c2);
    let (ox, oy) = if horiz { (off, 0.0) } else { (0.0, off) };
    let p = EdgePoint {
        x: x as f32 + ox,
        y: y as f32 + oy,
        gx,
        gy,
    };
    (p, dir_code(gx, gy))
}

/// Devernay's offset from squared magnitudes `a2, b2, c2` at the previous,
/// current and next pixel along the NMS axis, in [−0.5, 0.5].
#[inline(always)]
fn devernay_offset(a2: f32, b2: f32, c2: f32) -> f32 {
    let (a, b, cc) = (a2.sqrt(), b2.sqrt(), c2.sqrt());
    let den = a - 2.0 * b + cc;
    let off = (0.5 * (a - cc) / den).clamp(-0.5, 0.5);
    // Branch-free select (the division of a lane with den >= 0 is unused).
    if den < 0.0 {
        off
    } else {
        0.0
    }
}

/// Appends the sub-pixel candidates of state row `y` (`st` covers x = 1..w-1)
/// and stores their direction sectors in the high bits of `st`. `AVX2`: the
/// CPU has AVX2 (blocks of 8 pixels in [`super::simd`], same results).
#[inline(always)]
fn row_candidates<const AVX2: bool>(
    st: &mut [u8],
    y: usize,
    u: &GradRow,
    c: &GradRow,
    d: &GradRow,
    cands: &mut Candidates,
) {
    let n = st.len();
    let full = n / 8 * 8;
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: AVX2 is requested only by `nms_hysteresis_avx2`, called
        // once the CPU is known to support it; the rows have w = n + 2 values.
        unsafe { super::simd::row_candidates_avx2(&mut st[..full], y, u, c, d, cands) };
        done = full;
    }
    let base = y * cands.w;
    let mut one = |st: &mut u8, x: usize| {
        let (p, dir) = candidate_at(x, y, u, c, d);
        cands.push(base + x, p);
        *st |= dir << STATE_BITS;
    };
    for x0 in (done..full).step_by(8) {
        let block = &mut st[x0..x0 + 8];
        if block.iter().all(|&v| v == NONE) {
            continue;
        }
        for (k, v) in block.iter_mut().enumerate() {
            if *v != NONE {
                one(v, x0 + k + 1);
            }
        }
    }
    for (k, v) in st.iter_mut().enumerate().skip(full) {
        if *v != NONE {
            one(v, k + 1);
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

/// Pushes the indices of the pixels of state `v` (`WEAK` or `EDGE`) of state
/// bytes `st` (starting at pixel index `base`; states NONE, WEAK or EDGE
/// only, no direction bits yet).
#[inline]
fn push_state(st: &[u8], base: usize, v: u8, out: &mut Vec<u32>) {
    // Among NONE/WEAK/EDGE (0, 1, 2) bit 0 is set exactly for WEAK and bit 1
    // exactly for EDGE.
    const _: () = assert!(EDGE == 2 && WEAK == 1 && NONE == 0);
    debug_assert!(v == WEAK || v == EDGE);
    let bits_of = 0x0101_0101_0101_0101u64 * u64::from(v);
    let word = |x: usize| u64::from_le_bytes(st[x..x + 8].try_into().expect("8 bytes"));
    let mut emit = |x: usize, w: u64| {
        let mut bits = w & bits_of;
        while bits != 0 {
            let k = bits.trailing_zeros() as usize / 8;
            out.push((base + x + k) as u32);
            bits &= bits - 1;
        }
    };
    let n = st.len();
    // Blocks of 32 bytes: most hold no such pixel and cost one test.
    let blocks = n / 32 * 32;
    for x0 in (0..blocks).step_by(32) {
        let ws = [word(x0), word(x0 + 8), word(x0 + 16), word(x0 + 24)];
        if (ws[0] | ws[1] | ws[2] | ws[3]) & bits_of == 0 {
            continue;
        }
        for (j, &w) in ws.iter().enumerate() {
            emit(x0 + 8 * j, w);
        }
    }
    let full = n / 8 * 8;
    for x0 in (blocks..full).step_by(8) {
        emit(x0, word(x0));
    }
    for (k, &s) in st[full..].iter().enumerate() {
        if s == v {
            out.push((base + full + k) as u32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A busy 8-bit plane: steps, ramps and hash noise, so that there are
    /// candidates of every direction, weak and strong, densely packed.
    fn busy_plane(w: usize, h: usize, seed: u32) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as u32, (i / w) as u32);
                let mut v = x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503) ^ seed;
                v ^= v >> 13;
                v = v.wrapping_mul(0x5bd1_e995);
                v ^= v >> 15;
                let noise = (v % 23) as i32 - 11;
                let step = if (x / 7 + y / 5) % 3 == 0 { 120 } else { 40 };
                let ring = if ((x as i32 - 40).pow(2) + (y as i32 - 30).pow(2)) < 400 {
                    70
                } else {
                    0
                };
                (step + ring + noise + (x as i32 % 17)).clamp(0, 255) as u8
            })
            .collect()
    }

    /// The dispatched stage (AVX2 blocks on a CPU that has AVX2) and the
    /// portable one agree bit for bit: states, pixels and candidates.
    #[test]
    fn vector_and_portable_candidates_agree() {
        for (w, h, sigma) in [
            (93usize, 61usize, 1.0f32),
            (64, 40, 0.0),
            (37, 29, 1.7),
            (8, 5, 1.0),
        ] {
            let planes: Vec<Vec<u8>> = (0..3).map(|s| busy_plane(w, h, s)).collect();
            for srcs in [
                vec![&planes[0][..]],
                planes.iter().map(|p| &p[..]).collect(),
            ] {
                let (s1, p1, c1) = nms_hysteresis(&srcs, w, h, sigma, 2.0, 5.0);
                let (s2, p2, c2) = nms_hysteresis_impl::<false>(&srcs, w, h, sigma, 2.0, 5.0);
                assert!(
                    c1.points.len() > w * h / 20,
                    "too few candidates to compare"
                );
                assert_eq!(s1, s2);
                assert_eq!(p1, p2);
                assert_eq!(c1.bits, c2.bits);
                assert_eq!(c1.rank, c2.rank);
                let bits = |c: &Candidates| -> Vec<[u32; 4]> {
                    c.points
                        .iter()
                        .map(|p| [p.x.to_bits(), p.y.to_bits(), p.gx.to_bits(), p.gy.to_bits()])
                        .collect()
                };
                assert_eq!(bits(&c1), bits(&c2));
            }
        }
    }
}
