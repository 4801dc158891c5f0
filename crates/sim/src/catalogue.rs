//! The catalogue of construction-kit parts: dimensions, colours, heights,
//! model-plane geometry (outline, holes, line segments and circles).
//!
//! Every part's model frame has its origin at the part's centre, which is
//! also its optimal grasp point; the x axis runs along the part's long axis
//! (the gripper jaws close across it, along y). Units are mm. The model
//! plane is the part's top face.

use std::str::FromStr;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::shape::{inset_convex, Prim, Shape};

/// The kit's colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Colour {
    /// Yellow (slats, cubes, screws).
    Yellow,
    /// Red (rims, slats).
    Red,
    /// Blue (slats, cubes).
    Blue,
    /// Green.
    Green,
    /// Orange (nuts).
    Orange,
    /// White (tyres).
    White,
    /// Natural wood.
    Wood,
}

impl Colour {
    /// All colours.
    pub const ALL: [Colour; 7] = [
        Colour::Yellow,
        Colour::Red,
        Colour::Blue,
        Colour::Green,
        Colour::Orange,
        Colour::White,
        Colour::Wood,
    ];

    /// Diffuse reflectance (albedo) in RGB, each in [0, 1].
    pub fn albedo(self) -> [f64; 3] {
        match self {
            Colour::Yellow => [0.93, 0.78, 0.12],
            Colour::Red => [0.78, 0.12, 0.10],
            Colour::Blue => [0.10, 0.28, 0.72],
            Colour::Green => [0.13, 0.55, 0.22],
            Colour::Orange => [0.95, 0.48, 0.10],
            Colour::White => [0.92, 0.92, 0.89],
            Colour::Wood => [0.80, 0.62, 0.40],
        }
    }

    /// Lower-case name as used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Colour::Yellow => "yellow",
            Colour::Red => "red",
            Colour::Blue => "blue",
            Colour::Green => "green",
            Colour::Orange => "orange",
            Colour::White => "white",
            Colour::Wood => "wood",
        }
    }
}

impl FromStr for Colour {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self> {
        Colour::ALL
            .into_iter()
            .find(|c| c.name() == s.to_ascii_lowercase())
            .ok_or_else(|| SimError::UnknownColour(s.to_string()))
    }
}

/// A straight boundary segment in the model plane, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start point, mm.
    pub p0_mm: [f64; 2],
    /// End point, mm.
    pub p1_mm: [f64; 2],
}

/// A circle in the model plane, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    /// Centre, mm.
    pub centre_mm: [f64; 2],
    /// Radius, mm.
    pub radius_mm: f64,
}

/// The outer boundary of a part's top face.
#[derive(Debug, Clone, PartialEq)]
pub enum Outline {
    /// A convex polygon (counter-clockwise vertices, mm) whose corners are
    /// rounded with `corner_radius_mm` (the vertices are the sharp corners).
    RoundedPolygon {
        /// Sharp corner points, counter-clockwise, mm.
        vertices_mm: Vec<[f64; 2]>,
        /// Corner rounding radius, mm.
        corner_radius_mm: f64,
    },
    /// A circle centred at the origin.
    Circle {
        /// Radius, mm.
        radius_mm: f64,
    },
    /// An irregular shape that is not described by primitives (unmodelled
    /// parts); use [`Part::signed_distance_mm`] to query it.
    Freeform,
}

/// One part of the construction kit.
#[derive(Debug, Clone)]
pub struct Part {
    /// Catalogue name (e.g. `slat3`).
    pub name: &'static str,
    /// Default colour.
    pub colour: Colour,
    /// Height (thickness) of the part, mm; the top face is at this height
    /// above whatever the part lies on.
    pub height_mm: f64,
    /// Rotational symmetry of the top face, degrees (360 = none beyond full turn
    /// for round parts it means "any angle").
    pub symmetry_deg: f64,
    /// `false` for parts that are never modelled (the "unknown" objects).
    pub known: bool,
    /// Outer boundary of the top face.
    pub outline: Outline,
    /// Holes through the part (circles).
    pub holes: Vec<Circle>,
    /// Straight boundary line segments (the straight parts of the outline).
    pub lines: Vec<Segment>,
    /// All circle primitives: circular outlines first, then holes.
    pub circles: Vec<Circle>,
    pub(crate) shape: Shape,
}

impl Part {
    /// Signed distance from a model-plane point (mm) to the top face's
    /// boundary: negative inside the material, positive outside or in a hole.
    pub fn signed_distance_mm(&self, p_mm: [f64; 2]) -> f64 {
        self.shape.sdf(p_mm)
    }

    /// Bounding box of the top face in the model frame `[xmin, ymin, xmax, ymax]`, mm.
    pub fn bbox_mm(&self) -> [f64; 4] {
        self.shape.bbox
    }

    /// Area of the top face (mm², numerically integrated on a 0.25 mm grid).
    pub fn area_mm2(&self) -> f64 {
        let b = self.shape.bbox;
        let step = 0.25;
        let mut n = 0usize;
        let mut y = b[1] + step / 2.0;
        while y < b[3] {
            let mut x = b[0] + step / 2.0;
            while x < b[2] {
                if self.shape.sdf([x, y]) < 0.0 {
                    n += 1;
                }
                x += step;
            }
            y += step;
        }
        n as f64 * step * step
    }

    /// Whether the top face is round (circular outline).
    pub fn is_round(&self) -> bool {
        matches!(self.outline, Outline::Circle { .. })
    }
}

/// Slat pitch between hole centres, mm.
pub const SLAT_PITCH_MM: f64 = 25.0;
/// Slat width, mm.
pub const SLAT_WIDTH_MM: f64 = 20.0;
/// Radius of the slat (and cube) holes, mm.
pub const HOLE_RADIUS_MM: f64 = 3.75;

fn rounded_polygon_part(
    name: &'static str,
    colour: Colour,
    height_mm: f64,
    symmetry_deg: f64,
    vertices: Vec<[f64; 2]>,
    r: f64,
    holes: Vec<Circle>,
) -> Part {
    let inset = inset_convex(&vertices, r);
    let n = inset.len();
    let mut lines = Vec::with_capacity(n);
    for i in 0..n {
        let a = inset[i];
        let b = inset[(i + 1) % n];
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        // outward normal of a CCW polygon is the right normal
        let (nx, ny) = (ey / len * r, -ex / len * r);
        lines.push(Segment {
            p0_mm: [a[0] + nx, a[1] + ny],
            p1_mm: [b[0] + nx, b[1] + ny],
        });
    }
    let add = if vertices.len() == 4 && is_centred_rect(&vertices) {
        let hx = vertices.iter().map(|v| v[0].abs()).fold(0.0, f64::max);
        let hy = vertices.iter().map(|v| v[1].abs()).fold(0.0, f64::max);
        vec![Prim::RoundedBox {
            c: [0.0, 0.0],
            h: [hx, hy],
            r,
        }]
    } else {
        vec![Prim::Polygon { v: inset, r }]
    };
    let sub = holes
        .iter()
        .map(|h| Prim::Circle {
            c: h.centre_mm,
            r: h.radius_mm,
        })
        .collect();
    Part {
        name,
        colour,
        height_mm,
        symmetry_deg,
        known: true,
        outline: Outline::RoundedPolygon {
            vertices_mm: vertices,
            corner_radius_mm: r,
        },
        circles: holes.clone(),
        holes,
        lines,
        shape: Shape::new(add, sub),
    }
}

fn is_centred_rect(v: &[[f64; 2]]) -> bool {
    let hx = v[0][0].abs();
    let hy = v[0][1].abs();
    v.iter()
        .all(|p| (p[0].abs() - hx).abs() < 1e-9 && (p[1].abs() - hy).abs() < 1e-9)
}

fn rect(hx: f64, hy: f64) -> Vec<[f64; 2]> {
    vec![[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]
}

fn hexagon(across_flats_mm: f64) -> Vec<[f64; 2]> {
    let r = across_flats_mm / 2.0 / (30f64).to_radians().cos();
    (0..6)
        .map(|k| {
            let a = (60.0 * k as f64).to_radians();
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

fn hole(x: f64, y: f64, r: f64) -> Circle {
    Circle {
        centre_mm: [x, y],
        radius_mm: r,
    }
}

fn slat(name: &'static str, holes_n: usize, colour: Colour) -> Part {
    let len = SLAT_PITCH_MM * holes_n as f64;
    let holes = (0..holes_n)
        .map(|i| {
            hole(
                (i as f64 - (holes_n as f64 - 1.0) / 2.0) * SLAT_PITCH_MM,
                0.0,
                HOLE_RADIUS_MM,
            )
        })
        .collect();
    rounded_polygon_part(
        name,
        colour,
        6.0,
        180.0,
        rect(len / 2.0, SLAT_WIDTH_MM / 2.0),
        5.0,
        holes,
    )
}

fn round_part(
    name: &'static str,
    colour: Colour,
    height_mm: f64,
    outer_mm: f64,
    hole_mm: f64,
) -> Part {
    let outer = hole(0.0, 0.0, outer_mm);
    let inner = hole(0.0, 0.0, hole_mm);
    Part {
        name,
        colour,
        height_mm,
        symmetry_deg: 360.0,
        known: true,
        outline: Outline::Circle {
            radius_mm: outer_mm,
        },
        holes: vec![inner],
        lines: vec![],
        circles: vec![outer, inner],
        shape: Shape::new(
            vec![Prim::Circle {
                c: [0.0, 0.0],
                r: outer_mm,
            }],
            vec![Prim::Circle {
                c: [0.0, 0.0],
                r: hole_mm,
            }],
        ),
    }
}

fn freeform(
    name: &'static str,
    colour: Colour,
    height_mm: f64,
    add: Vec<Prim>,
    sub: Vec<Prim>,
) -> Part {
    Part {
        name,
        colour,
        height_mm,
        symmetry_deg: 360.0,
        known: false,
        outline: Outline::Freeform,
        holes: vec![],
        lines: vec![],
        circles: vec![],
        shape: Shape::new(add, sub),
    }
}

fn build() -> Vec<Part> {
    let mut cube = rounded_polygon_part(
        "cube",
        Colour::Yellow,
        30.0,
        90.0,
        rect(15.0, 15.0),
        1.5,
        vec![hole(0.0, 0.0, 4.0)],
    );
    cube.symmetry_deg = 90.0;
    let spanner = freeform(
        "spanner",
        Colour::Green,
        5.0,
        vec![
            Prim::RoundedBox {
                c: [-5.0, 0.0],
                h: [50.0, 7.0],
                r: 3.0,
            },
            Prim::Circle {
                c: [50.0, 0.0],
                r: 16.0,
            },
            Prim::Circle {
                c: [-58.0, 0.0],
                r: 11.0,
            },
        ],
        vec![
            Prim::RoundedBox {
                c: [62.0, 0.0],
                h: [12.0, 6.5],
                r: 0.0,
            },
            Prim::Circle {
                c: [50.0, 0.0],
                r: 6.5,
            },
            Prim::Polygon {
                v: vec![
                    [-64.0, -3.0],
                    [-61.0, -6.0],
                    [-55.0, -6.0],
                    [-52.0, -3.0],
                    [-52.0, 3.0],
                    [-55.0, 6.0],
                    [-61.0, 6.0],
                    [-64.0, 3.0],
                ],
                r: 0.0,
            },
        ],
    );
    let angle_block = freeform(
        "angle_block",
        Colour::Wood,
        15.0,
        vec![Prim::Polygon {
            v: vec![
                [-30.0, -20.0],
                [30.0, -20.0],
                [30.0, -2.0],
                [-12.0, -2.0],
                [-12.0, 20.0],
                [-30.0, 20.0],
            ],
            r: 0.0,
        }],
        vec![],
    );
    let tri: Vec<[f64; 2]> = (0..3)
        .map(|k| {
            let a = (90.0 + 120.0 * k as f64).to_radians();
            [34.6 * a.cos(), 34.6 * a.sin()]
        })
        .collect();
    let triangle_plate = freeform(
        "triangle_plate",
        Colour::Blue,
        6.0,
        vec![Prim::Polygon {
            v: inset_convex(&tri, 4.0),
            r: 4.0,
        }],
        vec![
            Prim::Circle {
                c: [0.0, 0.0],
                r: 4.0,
            },
            Prim::RoundedBox {
                c: [0.0, 16.0],
                h: [3.0, 6.0],
                r: 2.9,
            },
        ],
    );
    vec![
        slat("slat3", 3, Colour::Yellow),
        slat("slat5", 5, Colour::Red),
        slat("slat7", 7, Colour::Blue),
        rounded_polygon_part(
            "nut",
            Colour::Orange,
            14.0,
            60.0,
            hexagon(30.0),
            1.0,
            vec![hole(0.0, 0.0, 6.0)],
        ),
        round_part("rim", Colour::Red, 12.0, 22.0, 4.0),
        round_part("tyre", Colour::White, 12.0, 32.0, 22.0),
        cube,
        rounded_polygon_part(
            "screw_head",
            Colour::Yellow,
            10.0,
            60.0,
            hexagon(22.0),
            0.8,
            vec![],
        ),
        spanner,
        angle_block,
        triangle_plate,
    ]
}

/// All parts of the catalogue (known parts first, then the unmodelled ones).
pub fn all_parts() -> &'static [Part] {
    static PARTS: OnceLock<Vec<Part>> = OnceLock::new();
    PARTS.get_or_init(build)
}

/// The modelled (known) parts only.
pub fn known_parts() -> impl Iterator<Item = &'static Part> {
    all_parts().iter().filter(|p| p.known)
}

/// Looks a part up by name.
pub fn part(name: &str) -> Option<&'static Part> {
    all_parts().iter().find(|p| p.name == name)
}

/// Looks a part up by name, with an error naming the known parts.
pub fn find_part(name: &str) -> Result<&'static Part> {
    part(name).ok_or_else(|| {
        SimError::UnknownPart(
            name.to_string(),
            all_parts()
                .iter()
                .map(|p| p.name)
                .collect::<Vec<_>>()
                .join(", "),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalogue_has_the_paper_parts() {
        for n in [
            "slat3",
            "slat5",
            "slat7",
            "nut",
            "rim",
            "tyre",
            "cube",
            "screw_head",
            "spanner",
        ] {
            assert!(part(n).is_some(), "{n}");
        }
        assert!(!part("spanner").unwrap().known);
        assert!(part("bolt").is_none());
        assert!(find_part("bolt").unwrap_err().to_string().contains("bolt"));
    }

    #[test]
    fn slat_geometry() {
        let s = part("slat3").unwrap();
        assert_eq!(s.holes.len(), 3);
        assert_eq!(s.lines.len(), 4);
        assert_eq!(s.symmetry_deg, 180.0);
        // long sides at y = ±10, straight for the length minus the two corners
        let long: Vec<_> = s
            .lines
            .iter()
            .filter(|l| (l.p0_mm[1] - l.p1_mm[1]).abs() < 1e-9)
            .collect();
        assert_eq!(long.len(), 2);
        for l in long {
            assert!((l.p0_mm[1].abs() - 10.0).abs() < 1e-9);
            assert!(((l.p0_mm[0] - l.p1_mm[0]).abs() - 65.0).abs() < 1e-9);
        }
        // every line lies on the boundary
        for l in &s.lines {
            for t in [0.0, 0.5, 1.0] {
                let p = [
                    l.p0_mm[0] + t * (l.p1_mm[0] - l.p0_mm[0]),
                    l.p0_mm[1] + t * (l.p1_mm[1] - l.p0_mm[1]),
                ];
                assert!(s.signed_distance_mm(p).abs() < 1e-9);
            }
        }
        assert!(s.signed_distance_mm([25.0, 0.0]) > 3.0);
    }

    #[test]
    fn nut_lines_lie_on_hexagon() {
        let n = part("nut").unwrap();
        assert_eq!(n.lines.len(), 6);
        for l in &n.lines {
            let m = [
                (l.p0_mm[0] + l.p1_mm[0]) / 2.0,
                (l.p0_mm[1] + l.p1_mm[1]) / 2.0,
            ];
            assert!(n.signed_distance_mm(m).abs() < 1e-9);
            assert!(((m[0].powi(2) + m[1].powi(2)).sqrt() - 15.0).abs() < 1e-9);
        }
    }

    #[test]
    fn areas_are_plausible() {
        let c = part("cube").unwrap().area_mm2();
        let expect = 900.0 - (4.0 - std::f64::consts::PI) * 1.5 * 1.5 - std::f64::consts::PI * 16.0;
        assert!((c - expect).abs() < 3.0, "{c} vs {expect}");
        for p in all_parts() {
            assert!(p.area_mm2() > 100.0, "{}", p.name);
        }
    }

    #[test]
    fn colours_parse() {
        assert_eq!("Orange".parse::<Colour>().unwrap(), Colour::Orange);
        assert!("purple".parse::<Colour>().is_err());
    }
}
