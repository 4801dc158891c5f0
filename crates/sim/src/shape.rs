//! Signed-distance shapes in a part's model plane (mm): the renderer's
//! anti-aliasing and all occlusion tests use these.

/// One convex or simple primitive region.
#[derive(Debug, Clone)]
pub(crate) enum Prim {
    /// Disc of radius `r` centred at `c`.
    Circle { c: [f64; 2], r: f64 },
    /// Axis-aligned box with half extents `h`, centred at `c`, corners rounded by `r`
    /// (the box's outer extent stays `h`).
    RoundedBox { c: [f64; 2], h: [f64; 2], r: f64 },
    /// A simple polygon (any orientation), optionally rounded by `r`: the
    /// region is `{p : sdf(inset polygon) - r <= 0}`; the stored vertices are
    /// already inset.
    Polygon { v: Vec<[f64; 2]>, r: f64 },
}

impl Prim {
    #[inline]
    pub(crate) fn sdf(&self, p: [f64; 2]) -> f64 {
        match self {
            Prim::Circle { c, r } => ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt() - r,
            Prim::RoundedBox { c, h, r } => {
                let qx = (p[0] - c[0]).abs() - (h[0] - r);
                let qy = (p[1] - c[1]).abs() - (h[1] - r);
                let ox = qx.max(0.0);
                let oy = qy.max(0.0);
                (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0) - r
            }
            Prim::Polygon { v, r } => polygon_sdf(v, p) - r,
        }
    }

    /// Axis-aligned bounding box `[xmin, ymin, xmax, ymax]`.
    pub(crate) fn bbox(&self) -> [f64; 4] {
        match self {
            Prim::Circle { c, r } => [c[0] - r, c[1] - r, c[0] + r, c[1] + r],
            Prim::RoundedBox { c, h, .. } => [c[0] - h[0], c[1] - h[1], c[0] + h[0], c[1] + h[1]],
            Prim::Polygon { v, r } => {
                let mut b = [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY];
                for q in v {
                    b[0] = b[0].min(q[0] - r);
                    b[1] = b[1].min(q[1] - r);
                    b[2] = b[2].max(q[0] + r);
                    b[3] = b[3].max(q[1] + r);
                }
                b
            }
        }
    }
}

/// Exact signed distance to a simple polygon (negative inside).
fn polygon_sdf(v: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = v.len();
    let mut d = f64::INFINITY;
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (v[j], v[i]);
        let ex = b[0] - a[0];
        let ey = b[1] - a[1];
        let wx = p[0] - a[0];
        let wy = p[1] - a[1];
        let t = ((wx * ex + wy * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0);
        let dx = wx - ex * t;
        let dy = wy - ey * t;
        d = d.min(dx * dx + dy * dy);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x_cross = a[0] + (p[1] - a[1]) * ex / ey;
            if p[0] < x_cross {
                inside = !inside;
            }
        }
        j = i;
    }
    let d = d.sqrt();
    if inside {
        -d
    } else {
        d
    }
}

/// A region built from primitives: the union of `add` minus the union of `sub`.
#[derive(Debug, Clone)]
pub(crate) struct Shape {
    pub(crate) add: Vec<Prim>,
    pub(crate) sub: Vec<Prim>,
    /// Bounding box of the region, model mm.
    pub(crate) bbox: [f64; 4],
}

impl Shape {
    pub(crate) fn new(add: Vec<Prim>, sub: Vec<Prim>) -> Self {
        let mut b = [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY];
        for p in &add {
            let q = p.bbox();
            b[0] = b[0].min(q[0]);
            b[1] = b[1].min(q[1]);
            b[2] = b[2].max(q[2]);
            b[3] = b[3].max(q[3]);
        }
        Self { add, sub, bbox: b }
    }

    /// Signed distance (mm, negative inside). Exact near the boundary for the
    /// shapes of the catalogue; a bound elsewhere.
    #[inline]
    pub(crate) fn sdf(&self, p: [f64; 2]) -> f64 {
        let mut d = f64::INFINITY;
        for a in &self.add {
            d = d.min(a.sdf(p));
        }
        // Holes only matter where we are inside or close to the outer region.
        if d < 2.0 {
            for s in &self.sub {
                d = d.max(-s.sdf(p));
            }
        }
        d
    }

    /// Quick rejection: distance from `p` to the bounding box (0 inside).
    #[inline]
    pub(crate) fn bbox_distance(&self, p: [f64; 2]) -> f64 {
        let dx = (self.bbox[0] - p[0]).max(p[0] - self.bbox[2]).max(0.0);
        let dy = (self.bbox[1] - p[1]).max(p[1] - self.bbox[3]).max(0.0);
        dx.max(dy)
    }
}

/// Insets a convex polygon (counter-clockwise) by `r` mm.
pub(crate) fn inset_convex(v: &[[f64; 2]], r: f64) -> Vec<[f64; 2]> {
    let n = v.len();
    // Offset every edge line inward, then intersect consecutive lines.
    let lines: Vec<([f64; 2], [f64; 2])> = (0..n)
        .map(|i| {
            let a = v[i];
            let b = v[(i + 1) % n];
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = (ex * ex + ey * ey).sqrt();
            // inward normal of a CCW polygon is the left normal
            let nx = -ey / len;
            let ny = ex / len;
            ([a[0] + nx * r, a[1] + ny * r], [ex / len, ey / len])
        })
        .collect();
    (0..n)
        .map(|i| {
            let (p1, d1) = lines[(i + n - 1) % n];
            let (p2, d2) = lines[i];
            // p1 + s d1 = p2 + t d2
            let det = d1[0] * (-d2[1]) - d1[1] * (-d2[0]);
            let rx = p2[0] - p1[0];
            let ry = p2[1] - p1[1];
            let s = (rx * (-d2[1]) - ry * (-d2[0])) / det;
            [p1[0] + s * d1[0], p1[1] + s * d1[1]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounded_box_distances() {
        let b = Prim::RoundedBox {
            c: [0.0, 0.0],
            h: [10.0, 5.0],
            r: 2.0,
        };
        assert!((b.sdf([12.0, 0.0]) - 2.0).abs() < 1e-12);
        assert!((b.sdf([0.0, -5.0])).abs() < 1e-12);
        assert!((b.sdf([0.0, 0.0]) + 5.0).abs() < 1e-12);
        // corner is rounded: the sharp corner (10, 5) lies outside
        assert!(b.sdf([10.0, 5.0]) > 0.5);
    }

    #[test]
    fn polygon_matches_box() {
        let sq = vec![[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        let p = Prim::Polygon {
            v: sq.clone(),
            r: 0.0,
        };
        let b = Prim::RoundedBox {
            c: [0.0, 0.0],
            h: [1.0, 1.0],
            r: 0.0,
        };
        for q in [[0.3, 0.2], [2.0, 0.5], [-3.0, 4.0], [0.99, -0.5]] {
            assert!((p.sdf(q) - b.sdf(q)).abs() < 1e-12, "{q:?}");
        }
        let inset = inset_convex(&sq, 0.25);
        assert!((inset[2][0] - 0.75).abs() < 1e-12 && (inset[2][1] - 0.75).abs() < 1e-12);
    }

    #[test]
    fn holes_are_subtracted() {
        let s = Shape::new(
            vec![Prim::Circle {
                c: [0.0, 0.0],
                r: 10.0,
            }],
            vec![Prim::Circle {
                c: [0.0, 0.0],
                r: 3.0,
            }],
        );
        assert!((s.sdf([0.0, 0.0]) - 3.0).abs() < 1e-12);
        assert!(s.sdf([5.0, 0.0]) < 0.0);
        assert!(s.sdf([11.0, 0.0]) > 0.0);
    }
}
