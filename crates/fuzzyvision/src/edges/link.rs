//! Thinning, junction splitting, linking into ordered chains, sub-pixel positions.

use super::detect::{Candidates, EDGE, NONE};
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

/// Neighbour mask of pixel `i`: bit `k` set when `RING[k]` is an `EDGE` pixel.
#[inline]
fn ring_mask(state: &[u8], i: usize, offs: &[isize; 8]) -> u8 {
    let mut m = 0u8;
    for (b, &o) in offs.iter().enumerate() {
        m |= u8::from(state[(i as isize + o) as usize] == EDGE) << b;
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
            let m = ring_mask(state, i, &offs);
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
            state[i] == EDGE && ring_mask(state, i, &offs).count_ones() >= 3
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
                || (pass == 0 && ring_mask(state, start, &offs).count_ones() > 1)
            {
                continue;
            }
            path.clear();
            let mut cur = start;
            loop {
                state[cur] = LINKED;
                path.push(cur);
                let next = walk
                    .iter()
                    .map(|&o| (cur as isize + o) as usize)
                    .find(|&j| state[j] == EDGE);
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
                (a % w).abs_diff(b % w) <= 1 && (a / w).abs_diff(b / w) <= 1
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
