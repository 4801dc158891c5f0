//! Synthetic views: features and edges drawn exactly from primitives.
use super::*;
use crate::edges::{EdgeChain, EdgePoint};
use crate::features::{EllipseFeature, LineFeature};
use crate::geometry::Ellipse;
use crate::recognition::acquisition::{learn_part_from_features, LearnParams, ViewFeatures};
use crate::recognition::configurations::tests::slat_prims;
use crate::recognition::configurations::{Conic, Primitives, Segment};
use nalgebra::Vector3;

/// Maps primitives by a homography.
pub(crate) fn map_prims(p: &Primitives, h: &Homography) -> Primitives {
    Primitives {
        lines: p
            .lines
            .iter()
            .filter_map(|l| Segment::new(h.apply_xy(l.p0)?, h.apply_xy(l.p1)?))
            .collect(),
        conics: p
            .conics
            .iter()
            .filter_map(|c| {
                Ellipse::from_conic(&h.apply_conic(&c.conic))
                    .ok()
                    .map(Conic::new)
            })
            .collect(),
    }
}

/// Features and edges of primitives in a `w × h` image.
pub(crate) fn view_of(p: &Primitives, w: u32, h: u32) -> (Edges, Features) {
    let mut chains = Vec::new();
    let mut features = Features::default();
    for l in &p.lines {
        let n = (l.length.ceil() as usize).max(2);
        let pts = (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                EdgePoint {
                    x: (l.p0[0] + t * (l.p1[0] - l.p0[0])) as f32,
                    y: (l.p0[1] + t * (l.p1[1] - l.p0[1])) as f32,
                    gx: l.line[0] as f32,
                    gy: l.line[1] as f32,
                }
            })
            .collect();
        chains.push(EdgeChain {
            points: pts,
            closed: false,
        });
        features.lines.push(LineFeature {
            p0: l.p0,
            p1: l.p1,
            line: l.line,
            residual_px: 0.1,
            support: vec![],
        });
    }
    for c in &p.conics {
        let e = &c.ellipse;
        let n = 200;
        let pts = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                let q = e.point_at(t);
                let g = c.conic * Vector3::new(q[0], q[1], 1.0);
                EdgePoint {
                    x: q[0] as f32,
                    y: q[1] as f32,
                    gx: g[0] as f32,
                    gy: g[1] as f32,
                }
            })
            .collect();
        chains.push(EdgeChain {
            points: pts,
            closed: true,
        });
        features.ellipses.push(EllipseFeature {
            center: e.center,
            semi_axes: e.semi_axes,
            angle_rad: e.angle_rad,
            conic: c.conic,
            residual_px: 0.1,
            coverage_deg: 360.0,
            support: vec![],
        });
    }
    let edges = Edges {
        width: w,
        height: h,
        chains,
        ..Edges::default()
    };
    (edges, features)
}

pub(crate) fn similarity(angle_deg: f64, scale: f64, tx: f64, ty: f64) -> Homography {
    let (s, c) = angle_deg.to_radians().sin_cos();
    Homography::new(Matrix3::new(
        scale * c,
        -scale * s,
        tx,
        scale * s,
        scale * c,
        ty,
        0.0,
        0.0,
        1.0,
    ))
    .unwrap()
}

/// A recogniser knowing only a 7-hole slat (learned from four exact views),
/// and the reference view's pose.
pub(crate) fn slat7_recognizer() -> (Recognizer, Homography) {
    slat_recognizer("slat7", 7)
}

/// A recogniser knowing only a slat with `holes` holes, named `name`
/// ([`slat_model`]), and the reference view's pose.
pub(crate) fn slat_recognizer(name: &str, holes: usize) -> (Recognizer, Homography) {
    let (m, reference) = slat_model(name, holes);
    let mut mb = ModelBase::new();
    mb.upsert(m);
    (Recognizer::new(mb), reference)
}

/// A 7-hole slat learned from four exact views under the name `name`, and
/// the reference view's pose.
pub(crate) fn slat7_model(name: &str) -> (PartModel, Homography) {
    slat_model(name, 7)
}

/// A slat with `holes` holes learned from four exact views under the name
/// `name`, and the reference view's pose.
pub(crate) fn slat_model(name: &str, holes: usize) -> (PartModel, Homography) {
    let slat = slat_prims(holes, 7.5, 50.0, 40.0, [0.0, 0.0]);
    let hs: Vec<Homography> = (0..4)
        .map(|k| similarity(25.0 * k as f64, 1.0 + 0.05 * k as f64, 320.0, 240.0))
        .collect();
    let views: Vec<ViewFeatures> = hs
        .iter()
        .map(|h| {
            let (edges, features) = view_of(&map_prims(&slat, h), 640, 480);
            ViewFeatures {
                image: None,
                edges,
                features,
            }
        })
        .collect();
    let m7 = learn_part_from_features(name, &views, &LearnParams::default()).unwrap();
    let reference = hs[m7.reference_view];
    (m7, reference)
}
