//! Thinning, junction splitting, linking into ordered chains, sub-pixel positions.

use super::detect::{Candidates, DIR_SECTORS, EDGE, NONE};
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
const MAX_DIR_STEP: u8 = 5;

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

/// Neighbour mask of pixel `i`: bit `k` set when `RING[k]` is an `EDGE`
/// pixel whose gradient direction is [`compatible`] with that of `i`.
#[inline]
fn ring_mask(state: &[u8], dir: &[u8], i: usize, offs: &[isize; 8]) -> u8 {
    let mut m = 0u8;
    let di = dir[i];
    for (b, &o) in offs.iter().enumerate() {
        let j = (i as isize + o) as usize;
        m |= u8::from(state[j] == EDGE && compatible(di, dir[j])) << b;
    }
    m
}

/// Links the `EDGE` pixels of `state` (listed in raster order in `pixels`)
/// into chains with sub-pixel points. Consumes the state.
pub(super) fn link(
    cands: &Candidates,
    state: &mut [u8],
    pixels: &[u32],
    min_chain_points: usize,
) -> Vec<EdgeChain> {
    let w = cands.w;
    let dir = &cands.dir[..];
    let offs = ring_offsets(w);

    // Thinning: remove simple points that are not chain ends, so that the
    // edge is one pixel wide (8-connected) and staircase corners do not look
    // like junctions. Sequential, in raster order, at most two sweeps.
    for _ in 0..2 {
        let mut changed = false;
        for &p in pixels {
            let i = p as usize;
            if state[i] != EDGE {
                continue;
            }
            let m = ring_mask(state, dir, i, &offs);
            if m.count_ones() >= 2 && SIMPLE[m as usize] {
                state[i] = NONE;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }

    // Junctions: 3 or more neighbours. Marked all at once (decided on the
    // thinned mask), then left out, so the rest are simple paths and cycles.
    let junctions: Vec<u32> = pixels
        .iter()
        .copied()
        .filter(|&p| {
            let i = p as usize;
            state[i] == EDGE && ring_mask(state, dir, i, &offs).count_ones() >= 3
        })
        .collect();
    for &p in &junctions {
        state[p as usize] = JUNCTION;
    }

    // Walk order: edge-neighbours (4-connected) first, so a walk never skips
    // a pixel of the path.
    let walk: [isize; 8] = [0, 2, 4, 6, 1, 3, 5, 7].map(|k| offs[k]);
    let mut chains = Vec::new();
    let mut path: Vec<usize> = Vec::new();
    // Pass 0: open chains from their end points (≤ 1 neighbour). Pass 1: the
    // remaining pixels lie on cycles.
    for pass in 0..2 {
        for &p in pixels {
            let start = p as usize;
            if state[start] != EDGE
                || (pass == 0 && ring_mask(state, dir, start, &offs).count_ones() > 1)
            {
                continue;
            }
            path.clear();
            let mut cur = start;
            loop {
                state[cur] = LINKED;
                path.push(cur);
                let dc = dir[cur];
                let next = walk
                    .iter()
                    .map(|&o| (cur as isize + o) as usize)
                    .find(|&j| state[j] == EDGE && compatible(dc, dir[j]))
                    .or_else(|| {
                        walk.iter()
                            .map(|&o| (cur as isize + o) as usize)
                            .find(|&j| state[j] == EDGE && compatible_flipped(dc, dir[j]))
                    });
                match next {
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
                    && (compatible(dir[a], dir[b]) || compatible_flipped(dir[a], dir[b]))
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
fn build_chain(cands: &Candidates, path: &[usize], closed: bool) -> EdgeChain {
    let mut points: Vec<EdgePoint> = path.iter().map(|&i| cands.at(i)).collect();
    // Orientation: the gradient should be the walking direction turned +90°
    // (clockwise on screen): cross(t, g) = tx·gy − ty·gx > 0.
    let n = points.len();
    let mut cross = 0.0f32;
    for k in 0..n {
        let p = points[k];
        let (prev, next) = (points[k.saturating_sub(1)], points[(k + 1).min(n - 1)]);
        let (tx, ty) = (next.x - prev.x, next.y - prev.y);
        cross += (tx * p.gy - ty * p.gx) / p.magnitude().max(1e-12);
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
        let mut c = Candidates {
            w,
            row_start: vec![0; h + 1],
            xs: Vec::new(),
            points: Vec::new(),
            dir: vec![0; w * h],
        };
        let mut state = vec![NONE; w * h];
        for &(x, y, gx, gy) in &sorted {
            c.xs.push(x as u16);
            c.points.push(EdgePoint {
                x: x as f32,
                y: y as f32,
                gx,
                gy,
            });
            c.dir[y * w + x] = dir_code(gx, gy);
            state[y * w + x] = EDGE;
        }
        for y in 0..h {
            c.row_start[y + 1] = sorted.iter().filter(|p| p.1 <= y).count() as u32;
        }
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
