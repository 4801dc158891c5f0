//! Thinning, junction splitting, linking into ordered chains, sub-pixel positions.

use super::detect::{Candidates, DIR_SECTORS, EDGE, NONE, STATE_BITS, STATE_MASK};
use super::{EdgeChain, EdgePoint};

/// Pixel state: junction pixel (3 or more edge neighbours), left out of chains.
const JUNCTION: u8 = 3;
/// Pixel state: already linked into a chain.
const LINKED: u8 = 4;

/// 8-neighbour offsets in ring order N, NE, E, SE, S, SW, W, NW.
const RING: [(isize, isize); 8] = [
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
];

/// Lookup table over the 8-neighbour mask (bit i = RING[i] set): whether the
/// centre pixel is a *simple point* (its removal keeps 8-connectivity of the
/// edge and 4-connectivity of the background).
const SIMPLE: [bool; 256] = simple_table();

const fn simple_table() -> [bool; 256] {
    let mut t = [false; 256];
    let mut m = 0usize;
    while m < 256 {
        t[m] = is_simple(m as u8);
        m += 1;
    }
    t
}

const fn bit(m: u8, i: usize) -> bool {
    (m >> (i % 8)) & 1 == 1
}

const fn is_simple(m: u8) -> bool {
    // Foreground 8-components among the neighbours: ring-consecutive set
    // pixels are adjacent, and so are two edge-neighbours (even indices)
    // two steps apart.
    let mut parent = [0usize; 8];
    let mut i = 0;
    while i < 8 {
        parent[i] = i;
        i += 1;
    }
    // Tiny union-find by relabelling.
    let mut changed = true;
    while changed {
        changed = false;
        let mut a = 0;
        while a < 8 {
            if bit(m, a) {
                let mut b = 0;
                while b < 8 {
                    if bit(m, b) && a != b {
                        let d = a.abs_diff(b);
                        let adj =
                            d == 1 || d == 7 || (a % 2 == 0 && b % 2 == 0 && (d == 2 || d == 6));
                        if adj && parent[b] < parent[a] {
                            parent[a] = parent[b];
                            changed = true;
                        }
                    }
                    b += 1;
                }
            }
            a += 1;
        }
    }
    let mut fg = 0;
    let mut i = 0;
    while i < 8 {
        if bit(m, i) && parent[i] == i {
            fg += 1;
        }
        i += 1;
    }
    // Background 4-components touching the centre: edge-neighbours (even
    // indices) that are background, joined through a background corner.
    let mut bg = 0;
    let mut e = 0;
    while e < 8 {
        if !bit(m, e) {
            // Count a component when the previous edge-neighbour is not
            // connected to this one through the corner between them.
            let prev = (e + 6) % 8;
            let corner = (e + 7) % 8;
            let joined = !bit(m, prev) && !bit(m, corner);
            if !joined {
                bg += 1;
            }
        }
        e += 2;
    }
    // All four edge-neighbours background and all corners background: one
    // ring component that never "starts"; count it.
    if bg == 0 && !bit(m, 0) && !bit(m, 2) && !bit(m, 4) && !bit(m, 6) {
        bg = 1;
    }
    fg == 1 && bg == 1
}

/// Ring offsets as linear index deltas for row stride `w`.
fn ring_offsets(w: usize) -> [isize; 8] {
    RING.map(|(dx, dy)| dy * w as isize + dx)
}

/// Largest difference of gradient direction between two linked neighbours,
/// in sectors of [`DIR_SECTORS`] (5 × 11.25° ≈ 56°, ± one sector of
/// quantisation). Edge pixels whose gradients differ more do not connect:
/// where a texture edge meets a part contour (a T junction, gradients ~90°
/// apart) or two parallel edges of opposite polarity run a pixel apart, the
/// contour is not cut into pieces at every contact but passes through, and
/// the other edge ends there. A contour turning a corner still links, its
/// gradient turns gradually over the smoothed corner.
pub(super) const MAX_DIR_STEP: u8 = 5;

/// Gradient directions (sector codes) close enough to link.
#[inline(always)]
fn compatible(a: u8, b: u8) -> bool {
    let d = a.wrapping_sub(b) % DIR_SECTORS;
    d.min(DIR_SECTORS - d) <= MAX_DIR_STEP
}

/// Gradient orientations (directions modulo 180°) close enough to link: a
/// contour whose polarity flips (the max-channel colour gradient where the
/// background's colour changes) continues across the flip when it has no
/// other continuation.
#[inline(always)]
fn compatible_flipped(a: u8, b: u8) -> bool {
    compatible(a, b.wrapping_add(DIR_SECTORS / 2) % DIR_SECTORS)
}

/// `COMPAT[a]` bit `b`: [`compatible`]`(a, b)`.
const COMPAT: [u32; DIR_SECTORS as usize] = compat_table(false);
/// `COMPAT_FLIPPED[a]` bit `b`: [`compatible_flipped`]`(a, b)`.
const COMPAT_FLIPPED: [u32; DIR_SECTORS as usize] = compat_table(true);

const fn compat_table(flipped: bool) -> [u32; DIR_SECTORS as usize] {
    let mut t = [0u32; DIR_SECTORS as usize];
    let mut a = 0u8;
    while a < DIR_SECTORS {
        let mut b = 0u8;
        while b < DIR_SECTORS {
            let bb = if flipped {
                (b + DIR_SECTORS / 2) % DIR_SECTORS
            } else {
                b
            };
            let d = a.wrapping_sub(bb) % DIR_SECTORS;
            let d = if d < DIR_SECTORS - d {
                d
            } else {
                DIR_SECTORS - d
            };
            if d <= MAX_DIR_STEP {
                t[a as usize] |= 1 << b;
            }
            b += 1;
        }
        a += 1;
    }
    t
}

/// Direction sector of a state byte.
#[inline(always)]
fn dir_of(s: u8) -> u8 {
    s >> STATE_BITS
}

/// Whether state byte `s` is an `EDGE` pixel whose direction is in the
/// sector set `compat` (a row of [`COMPAT`] or [`COMPAT_FLIPPED`]).
#[inline(always)]
fn edge_in(s: u8, compat: u32) -> bool {
    (s & STATE_MASK == EDGE) & ((compat >> dir_of(s)) & 1 == 1)
}

/// Sets the pixel state of state byte `s`, keeping its direction sector.
#[inline(always)]
fn set_state(s: &mut u8, v: u8) {
    *s = (*s & !STATE_MASK) | v;
}

/// Neighbour mask of pixel `i`: bit `k` set when `RING[k]` is an `EDGE`
/// pixel whose gradient direction is [`compatible`] with that of `i`.
#[inline(always)]
fn ring_mask(state: &[u8], i: usize, offs: &[isize; 8]) -> u8 {
    let mut m = 0u8;
    let compat = COMPAT[usize::from(dir_of(state[i]))];
    for (b, &o) in offs.iter().enumerate() {
        let j = (i as isize + o) as usize;
        m |= u8::from(edge_in(state[j], compat)) << b;
    }
    m
}

/// At least two bits set.
#[inline(always)]
fn two_or_more(m: u8) -> bool {
    m & m.wrapping_sub(1) != 0
}

/// Neighbour masks ([`ring_mask`]) of up to 32 consecutive pixels of one
/// row, computed at once with AVX2 and read in raster order; valid while the
/// state of the three rows around them is unchanged, except for the pixels
/// the caller reports through [`MaskBlock::removed`].
struct MaskBlock {
    /// First pixel index of the block.
    start: usize,
    /// One past the last pixel index of the block (`start` when empty).
    end: usize,
    masks: [u8; 32],
}

impl MaskBlock {
    fn new() -> Self {
        Self {
            start: 0,
            end: 0,
            masks: [0; 32],
        }
    }

    /// Forgets the block (the state changed).
    #[inline(always)]
    fn invalidate(&mut self) {
        self.end = self.start;
    }

    /// The neighbour mask of pixel `i` (an interior pixel), from the block
    /// when `AVX2`. When `i` is not in it, the block is computed at `i` if
    /// `later` (a pixel index further on in raster order, if any) falls in
    /// it too, else the mask of `i` alone: a block pays from 3 pixels on.
    #[inline(always)]
    fn get<const AVX2: bool>(
        &mut self,
        state: &[u8],
        i: usize,
        later: Option<&u32>,
        offs: &[isize; 8],
        w: usize,
    ) -> u8 {
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            if !(self.start..self.end).contains(&i) {
                let dense = later.is_some_and(|&q| (q as usize) < i + 32);
                if !dense || i + 32 + w + 1 > state.len() {
                    return ring_mask(state, i, offs);
                }
                // SAFETY: AVX2 is requested only by `link_avx2`, called once the
                // CPU is known to support it; the bounds are checked above
                // (and `i >= w + 1` for an interior pixel).
                unsafe { super::simd::ring_masks32(state, i, offs, &mut self.masks) };
                self.start = i;
                self.end = (i + 32).min((i / w + 1) * w);
            }
            return self.masks[i - self.start];
        }
        let _ = (later, w);
        ring_mask(state, i, offs)
    }

    /// Pixel `i` was removed: its east neighbour no longer sees it to its west.
    #[inline(always)]
    fn removed(&mut self, i: usize) {
        if (self.start..self.end).contains(&(i + 1)) {
            self.masks[i + 1 - self.start] &= !(1 << 6);
        }
    }
}
const _: () = assert!(RING[6].0 == -1 && RING[6].1 == 0);

/// Links the `EDGE` pixels of `state` (listed in raster order in `pixels`)
/// into chains with sub-pixel points. Consumes the state. State bytes carry
/// the direction sector of the pixel in their high bits (see `detect`).
pub(super) fn link(
    cands: &Candidates,
    state: &mut [u8],
    pixels: &[u32],
    min_chain_points: usize,
) -> Vec<EdgeChain> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && std::arch::is_x86_feature_detected!("popcnt")
        {
            // SAFETY: the CPU supports these features, checked just above.
            return unsafe { link_avx2(cands, state, pixels, min_chain_points) };
        }
    }
    link_impl::<false>(cands, state, pixels, min_chain_points)
}

/// [`link_impl`] compiled for AVX2/BMI (same results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,popcnt")]
unsafe fn link_avx2(
    cands: &Candidates,
    state: &mut [u8],
    pixels: &[u32],
    min_chain_points: usize,
) -> Vec<EdgeChain> {
    link_impl::<true>(cands, state, pixels, min_chain_points)
}

/// `AVX2`: the CPU has AVX2 ([`MaskBlock`]).
#[inline(always)]
fn link_impl<const AVX2: bool>(
    cands: &Candidates,
    state: &mut [u8],
    pixels: &[u32],
    min_chain_points: usize,
) -> Vec<EdgeChain> {
    let w = cands.w;
    let offs = ring_offsets(w);

    // Thinning: remove simple points that are not chain ends, so that the
    // edge is one pixel wide (8-connected) and staircase corners do not look
    // like junctions. Sequential, in raster order, at most two sweeps. A
    // pixel's decision depends only on its neighbours' states, so the second
    // sweep looks only at pixels with a neighbour removed since they were
    // last examined (`dirty`, one bit per pixel); the others keep the
    // first sweep's decision, as a full second sweep would. `masks[k]` is
    // the neighbour mask of `pixels[k]` when last examined.
    // In the first sweep the masks come in blocks along a row: the rows
    // above are final, the rows below untouched, and in the row itself only
    // a removal just west of a pixel changes its mask.
    let mut dirty = vec![0u64; state.len().div_ceil(64)];
    let mut masks = vec![0u8; pixels.len()];
    let mut block = MaskBlock::new();
    for sweep in 0..2 {
        let mut changed = false;
        for (k, (&p, mask)) in pixels.iter().zip(masks.iter_mut()).enumerate() {
            let i = p as usize;
            let (word, bit) = (i / 64, 1u64 << (i % 64));
            if sweep == 1 && dirty[word] & bit == 0 {
                continue;
            }
            dirty[word] &= !bit;
            if state[i] & STATE_MASK != EDGE {
                continue;
            }
            let m = if sweep == 0 {
                block.get::<AVX2>(state, i, pixels.get(k + 2), &offs, w)
            } else {
                ring_mask(state, i, &offs)
            };
            *mask = m;
            if two_or_more(m) && SIMPLE[m as usize] {
                set_state(&mut state[i], NONE);
                block.removed(i);
                for &o in &offs {
                    let j = (i as isize + o) as usize;
                    dirty[j / 64] |= 1 << (j % 64);
                }
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }

    // Junctions: 3 or more neighbours. Marked all at once (decided on the
    // thinned mask), then left out, so the rest are simple paths and cycles.
    // The neighbour mask of a pixel is still `masks[k]` unless a neighbour
    // was removed after it was last examined.
    let mut junctions: Vec<u32> = Vec::new();
    for (&p, &mask) in pixels.iter().zip(&masks) {
        let i = p as usize;
        if state[i] & STATE_MASK != EDGE {
            continue;
        }
        let m = if dirty[i / 64] >> (i % 64) & 1 == 1 {
            ring_mask(state, i, &offs)
        } else {
            mask
        };
        if m.count_ones() >= 3 {
            junctions.push(p);
        }
    }
    for &p in &junctions {
        set_state(&mut state[p as usize], JUNCTION);
    }

    // Walk order: edge-neighbours (4-connected) first, so a walk never skips
    // a pixel of the path.
    let walk: [isize; 8] = [0, 2, 4, 6, 1, 3, 5, 7].map(|k| offs[k]);
    let mut chains = Vec::new();
    let mut path: Vec<usize> = Vec::new();
    // Pass 0: open chains from their end points (≤ 1 neighbour). Pass 1: the
    // remaining pixels lie on cycles.
    // Masks in blocks again, recomputed after every walk (which changes the
    // state anywhere).
    let mut block = MaskBlock::new();
    for pass in 0..2 {
        for (k, &p) in pixels.iter().enumerate() {
            let start = p as usize;
            if state[start] & STATE_MASK != EDGE
                || (pass == 0
                    && two_or_more(block.get::<AVX2>(state, start, pixels.get(k + 2), &offs, w)))
            {
                continue;
            }
            block.invalidate();
            path.clear();
            let mut cur = start;
            loop {
                set_state(&mut state[cur], LINKED);
                path.push(cur);
                let dc = usize::from(dir_of(state[cur]));
                let (same, flipped) = (COMPAT[dc], COMPAT_FLIPPED[dc]);
                // The first compatible neighbour in walk order, else the
                // first one of flipped polarity.
                let mut next = None;
                let mut next_flipped = None;
                for &o in &walk {
                    let j = (cur as isize + o) as usize;
                    let s = state[j];
                    if edge_in(s, same) {
                        next = Some(j);
                        break;
                    }
                    if next_flipped.is_none() && edge_in(s, flipped) {
                        next_flipped = Some(j);
                    }
                }
                match next.or(next_flipped) {
                    Some(j) => cur = j,
                    None => break,
                }
            }
            if path.len() < min_chain_points.max(1) {
                continue;
            }
            let closed = pass == 1 && path.len() >= 3 && {
                let (a, b) = (path[0], path[path.len() - 1]);
                (a % w).abs_diff(b % w) <= 1
                    && (a / w).abs_diff(b / w) <= 1
                    && (compatible(dir_of(state[a]), dir_of(state[b]))
                        || compatible_flipped(dir_of(state[a]), dir_of(state[b])))
            };
            chains.push(build_chain(cands, &path, closed));
        }
    }
    // Raster order of the first pixel of each chain, deterministic.
    chains.sort_by_cached_key(|c: &EdgeChain| {
        let p = c.points[0];
        ((p.y.round() as i64), (p.x.round() as i64))
    });
    chains
}

/// Sub-pixel edge points of a pixel path, oriented bright-on-the-right.
#[inline(always)]
fn build_chain(cands: &Candidates, path: &[usize], closed: bool) -> EdgeChain {
    // A plain loop, so that it is compiled with the caller's target features.
    let mut points: Vec<EdgePoint> = Vec::with_capacity(path.len());
    for &i in path {
        points.push(cands.at(i));
    }
    // Orientation: the gradient should be the walking direction turned +90°
    // (clockwise on screen): cross(t, g) = tx·gy − ty·gx > 0.
    let n = points.len();
    let mut cross = 0.0f32;
    for k in 0..n {
        let p = points[k];
        let (prev, next) = (points[k.saturating_sub(1)], points[(k + 1).min(n - 1)]);
        let (tx, ty) = (next.x - prev.x, next.y - prev.y);
        // |g| as glibc's hypotf computes it (the square root of the exact
        // f64 sum of squares, rounded to f32; checked equal on 4·10⁸ random
        // pairs), inline instead of a libm call per point.
        let (gx, gy) = (f64::from(p.gx), f64::from(p.gy));
        let mag = (gx * gx + gy * gy).sqrt() as f32;
        cross += (tx * p.gy - ty * p.gx) / mag.max(1e-12);
    }
    if cross < 0.0 {
        points.reverse();
    }
    EdgeChain { points, closed }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edges::detect::dir_code;

    /// Candidates and an all-`EDGE` state for the given pixels with their gradients.
    fn setup(
        w: usize,
        h: usize,
        px: &[(usize, usize, f32, f32)],
    ) -> (Candidates, Vec<u8>, Vec<u32>) {
        let mut sorted = px.to_vec();
        sorted.sort_by_key(|&(x, y, _, _)| (y, x));
        let mut c = Candidates::new(w, h);
        let mut state = vec![NONE; w * h];
        for &(x, y, gx, gy) in &sorted {
            c.push(
                y * w + x,
                EdgePoint {
                    x: x as f32,
                    y: y as f32,
                    gx,
                    gy,
                },
            );
            state[y * w + x] = EDGE | (dir_code(gx, gy) << STATE_BITS);
        }
        c.finish();
        let pixels = sorted
            .iter()
            .map(|&(x, y, _, _)| (y * w + x) as u32)
            .collect();
        (c, state, pixels)
    }

    #[test]
    fn perpendicular_spur_does_not_cut_a_contour() {
        // A horizontal contour (gradient down) at y = 10 and a texture edge
        // (gradient right) coming down from above, ending on the contour at
        // x = 15: one chain along the contour, the spur a chain of its own.
        let mut px: Vec<_> = (3..28).map(|x| (x, 10, 0.0, 20.0)).collect();
        px.extend((3..10).map(|y| (15, y, 20.0, 0.0)));
        let (c, mut state, pixels) = setup(32, 16, &px);
        let chains = link(&c, &mut state, &pixels, 3);
        let along: Vec<usize> = chains
            .iter()
            .map(|ch| ch.points.iter().filter(|p| p.y == 10.0).count())
            .collect();
        assert!(along.contains(&25), "contour pieces {along:?}");
        assert_eq!(chains.len(), 2, "{chains:?}");
    }

    #[test]
    fn spur_of_the_same_direction_still_makes_a_junction() {
        // Gradients of the spur parallel to the contour's: a real junction.
        let mut px: Vec<_> = (3..28).map(|x| (x, 10, 0.0, 20.0)).collect();
        px.extend((3..10).map(|y| (15, y, 0.0, 20.0)));
        let (c, mut state, pixels) = setup(32, 16, &px);
        let chains = link(&c, &mut state, &pixels, 3);
        assert!(chains.iter().all(|ch| ch.len() < 25), "{chains:?}");
    }

    #[test]
    fn direction_compatibility() {
        let c = |deg: f32| {
            let r = deg.to_radians();
            dir_code(r.cos(), r.sin())
        };
        assert_eq!(c(0.0), 0);
        assert_eq!(c(90.0), 8);
        assert_eq!(c(180.0), 16);
        assert_eq!(c(-90.0), 24);
        assert_eq!(c(359.0), 31);
        for deg in (0..360).step_by(7) {
            let r = (deg as f32).to_radians();
            let want = ((deg as f32 / 11.25) as u8) % DIR_SECTORS;
            let got = dir_code(r.cos(), r.sin());
            let d = got.abs_diff(want).min(DIR_SECTORS - got.abs_diff(want));
            assert!(d <= 1, "{deg}°: {got} vs {want}");
        }
        assert!(compatible(c(10.0), c(50.0)));
        assert!(compatible(c(350.0), c(20.0)));
        assert!(!compatible(c(0.0), c(90.0)));
        assert!(!compatible(c(0.0), c(180.0)));
        assert!(compatible_flipped(c(0.0), c(175.0)));
        assert!(!compatible_flipped(c(0.0), c(90.0)));
    }

    #[test]
    fn compat_tables_match_the_predicates() {
        for a in 0..DIR_SECTORS {
            for b in 0..DIR_SECTORS {
                let s = EDGE | (b << STATE_BITS);
                assert_eq!(edge_in(s, COMPAT[a as usize]), compatible(a, b), "{a} {b}");
                assert_eq!(
                    edge_in(s, COMPAT_FLIPPED[a as usize]),
                    compatible_flipped(a, b),
                    "{a} {b}"
                );
                // Only EDGE pixels count.
                for st in [NONE, 1, JUNCTION, LINKED] {
                    assert!(!edge_in(st | (b << STATE_BITS), COMPAT[a as usize]));
                }
            }
        }
        for m in 0..=255u8 {
            assert_eq!(two_or_more(m), m.count_ones() >= 2);
        }
    }

    /// The AVX2 block masks equal the per-pixel ones on random states.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn block_masks_match_ring_mask() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let (w, h) = (50usize, 9usize);
        let offs = ring_offsets(w);
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..20 {
            let state: Vec<u8> = (0..w * h)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    // States 0..=4 (EDGE half the time) with any sector.
                    let st = if x & 1 == 0 {
                        EDGE
                    } else {
                        ((x >> 1) % 5) as u8
                    };
                    st | (((x >> 8) % u64::from(DIR_SECTORS)) as u8) << STATE_BITS
                })
                .collect();
            for i in [w + 1, 2 * w + 7, 3 * w + 17] {
                let mut out = [0u8; 32];
                // SAFETY: AVX2 checked above; i + 32 + w + 1 <= len.
                unsafe { crate::edges::simd::ring_masks32(&state, i, &offs, &mut out) };
                for (l, &m) in out.iter().enumerate() {
                    assert_eq!(m, ring_mask(&state, i + l, &offs), "pixel {}", i + l);
                }
            }
        }
    }

    /// Linking with AVX2 (block masks) and without gives the same chains on
    /// a dense random edge image.
    #[test]
    fn vector_and_portable_linking_agree() {
        let (w, h) = (70usize, 40usize);
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut px = Vec::new();
        for y in 1..h - 1 {
            for xx in 1..w - 1 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                if x % 3 != 0 {
                    let a = (x >> 16) as f32 / 65536.0 * 0.8 + (xx / 9) as f32;
                    px.push((xx, y, a.cos() * 20.0, a.sin() * 20.0));
                }
            }
        }
        let (c, state, pixels) = setup(w, h, &px);
        let (mut s1, mut s2) = (state.clone(), state);
        let a = link(&c, &mut s1, &pixels, 1);
        let b = link_impl::<false>(&c, &mut s2, &pixels, 1);
        assert!(a.len() > 50, "{} chains", a.len());
        assert_eq!(a, b);
        assert_eq!(s1, s2);
    }

    #[test]
    fn simple_point_table_basics() {
        assert!(!SIMPLE[0b0000_0000]);
        // Horizontal line middle (W and E): not simple.
        assert!(!SIMPLE[(1 << 2) | (1 << 6)]);
        // Staircase corner (N and E): simple.
        assert!(SIMPLE[(1 << 0) | (1 << 2)]);
        // Interior pixel: not simple (would make a hole).
        assert!(!SIMPLE[0xff]);
        // Diagonal line (NE and SW): not simple.
        assert!(!SIMPLE[(1 << 1) | (1 << 5)]);
        // End of a line (one neighbour) is simple, but never removed.
        assert!(SIMPLE[1 << 2]);
        // N, E, S: the three are connected without the centre → simple.
        assert!(SIMPLE[(1 << 0) | (1 << 2) | (1 << 4)]);
        // N and S only: removing the centre splits them → not simple.
        assert!(!SIMPLE[(1 << 0) | (1 << 4)]);
        // Two background components (N+S edge, E/W background): not simple.
        assert!(!SIMPLE[(1 << 0) | (1 << 1) | (1 << 7) | (1 << 4) | (1 << 3) | (1 << 5)]);
    }
}
