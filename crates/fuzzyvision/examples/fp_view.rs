//! Debug view of false detections, for the verification stage.
//!
//! ```sh
//! cargo run --release -p fuzzyvision --example fp_view -- M.json random3 1013 /tmp/fp [CANDIDATE...]
//! ```
//!
//! Recognises one simulated scene (`KIND SEED` as `Scene::preset` takes them)
//! and writes to OUTDIR: the scene with the ground truth (green lines and
//! labels) and the detections (blue when correct, red when false — no truth
//! instance of the part within 15 px of its centre), ×3 crops around each
//! false detection (annotated and raw), and, for each listed candidate index
//! of the trace, a crop with its model contour samples coloured by edge
//! support (yellow supported, magenta unseen; `AT=X,Y` moves that crop). On
//! stderr, for each false detection, the truth instances near it, the
//! verification outcome of the hypotheses of the truth instances there, and
//! the candidates near it with their scores before and after conflict
//! resolution. With `FOCUS=X,Y` in the environment, also the candidates
//! within 60 px of that place (a missed instance's centre, say).
use fuzzyvision::overlay::{draw_edges, draw_label, draw_polygon, draw_segment, put_pixel};
use fuzzyvision::recognition::{ModelBase, PartModel, RecognitionParams, Recognizer};
use fuzzyvision_sim::{render_scene, Scene};
use image::{Rgb, RgbImage};

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn ap(m: &[f64; 9], p: [f64; 2]) -> [f64; 2] {
    let w = m[6] * p[0] + m[7] * p[1] + m[8];
    [
        (m[0] * p[0] + m[1] * p[1] + m[2]) / w,
        (m[3] * p[0] + m[4] * p[1] + m[5]) / w,
    ]
}

/// One line of the trace's candidate `k`: part, centre, scores, outcome.
fn print_candidate(k: usize, c: &fuzzyvision::recognition::TracedCandidate) {
    eprintln!(
        "   cand#{k} {} at [{:.0},{:.0}] score {:.2} gain {:.0} rescored {:.2} accepted {}{}",
        c.part,
        c.center[0],
        c.center[1],
        c.score,
        c.gain,
        c.rescored,
        c.accepted,
        c.rejected_by
            .as_deref()
            .map(|r| format!(" (rejected: {r})"))
            .unwrap_or_default()
    );
}

fn crop(img: &RgbImage, c: [f64; 2], path: &str) {
    let (cx, cy) = (c[0] as i64, c[1] as i64);
    let half = 110i64;
    let mut out = RgbImage::new(3 * 2 * half as u32, 3 * 2 * half as u32);
    for y in 0..2 * half {
        for x in 0..2 * half {
            let (sx, sy) = (cx - half + x, cy - half + y);
            if sx < 0 || sy < 0 || sx >= img.width() as i64 || sy >= img.height() as i64 {
                continue;
            }
            let p = *img.get_pixel(sx as u32, sy as u32);
            for dy in 0..3 {
                for dx in 0..3 {
                    out.put_pixel((3 * x + dx) as u32, (3 * y + dy) as u32, p);
                }
            }
        }
    }
    out.save(path)
        .unwrap_or_else(|e| fail(format!("{path}: {e}")));
}

fn draw_pose(img: &mut RgbImage, part: &PartModel, m: &[f64; 9], col: Rgb<u8>) {
    for l in &part.lines {
        draw_segment(img, ap(m, l.p0), ap(m, l.p1), col);
    }
    for e in &part.ellipses {
        let n = 48;
        for k in 0..n {
            let t0 = k as f64 / n as f64 * std::f64::consts::TAU;
            let t1 = (k + 1) as f64 / n as f64 * std::f64::consts::TAU;
            draw_segment(img, ap(m, e.point_at(t0)), ap(m, e.point_at(t1)), col);
        }
    }
}

fn fail(msg: String) -> ! {
    eprintln!("fp_view: {msg}");
    std::process::exit(2);
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 4 {
        fail("usage: fp_view MODEL KIND SEED OUTDIR [CANDIDATE...]".into());
    }
    let mb = ModelBase::load(std::path::Path::new(&a[0])).unwrap_or_else(|e| fail(e.to_string()));
    let rec = Recognizer::new(mb.clone());
    let seed: u64 = a[2]
        .parse()
        .unwrap_or_else(|_| fail(format!("bad seed {:?}", a[2])));
    let scene = Scene::preset(&a[1], seed).unwrap_or_else(|e| fail(e.to_string()));
    let r = render_scene(&scene).unwrap_or_else(|e| fail(e.to_string()));
    std::fs::create_dir_all(&a[3]).unwrap_or_else(|e| fail(format!("{}: {e}", a[3])));
    let params = RecognitionParams {
        keep_intermediate: true,
        trace: true,
        ..RecognitionParams::default()
    };
    let out = rec
        .recognize(&r.image, &params)
        .unwrap_or_else(|e| fail(e.to_string()));
    let edges = out
        .edges
        .as_ref()
        .expect("keep_intermediate keeps the edges");
    // gradient angle per pixel
    let (w, h) = (edges.width as usize, edges.height as usize);
    let mut ang = vec![f64::NAN; w * h];
    for c in &edges.chains {
        for p in &c.points {
            let (x, y) = (p.x.round() as i64, p.y.round() as i64);
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                ang[y as usize * w + x as usize] = (p.gy as f64).atan2(p.gx as f64);
            }
        }
    }
    let supported = |q: [f64; 2], normal: f64| {
        let (x, y) = (q[0].round() as i64, q[1].round() as i64);
        (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                if u < 0 || v < 0 || u as usize >= w || v as usize >= h {
                    return false;
                }
                let g = ang[v as usize * w + u as usize];
                if g.is_nan() {
                    return false;
                }
                let d = (g - normal).rem_euclid(std::f64::consts::PI);
                !(0.4..=std::f64::consts::PI - 0.4).contains(&d)
            })
        })
    };
    let mut base = r.image.clone();
    for p in base.pixels_mut() {
        for c in p.0.iter_mut() {
            *c /= 2;
        }
    }
    draw_edges(&mut base, edges, Rgb([150, 150, 150]));
    let mut img = base.clone();
    for inst in &r.truth.instances {
        for l in &inst.lines {
            draw_segment(&mut img, l.p0_px, l.p1_px, Rgb([0, 160, 0]));
        }
        draw_label(
            &mut img,
            &inst.part,
            inst.centre_px[0] as i32,
            inst.centre_px[1] as i32 + 8,
            11.0,
            Rgb([0, 255, 0]),
        );
    }
    let tr = out.trace.as_ref().expect("traced");
    // FOCUS=X,Y: the candidates near a place (a missed instance, say)
    if let Some(f) = std::env::var("FOCUS").ok().and_then(|v| {
        let (x, y) = v.split_once(',')?;
        Some([x.trim().parse::<f64>().ok()?, y.trim().parse::<f64>().ok()?])
    }) {
        eprintln!("FOCUS [{:.0},{:.0}]", f[0], f[1]);
        for (k, c) in tr.candidates.iter().enumerate() {
            if dist(c.center, f) < 60.0 {
                print_candidate(k, c);
            }
        }
    }
    for d in &out.detections {
        let ok = r
            .truth
            .instances
            .iter()
            .any(|i| i.part == d.part && dist(i.centre_px, d.center) <= 15.0);
        let col = if ok {
            Rgb([60, 120, 255])
        } else {
            Rgb([255, 0, 0])
        };
        let part = mb.part(&d.part).expect("a detection names a model part");
        draw_pose(&mut img, part, &d.homography, col);
        draw_polygon(
            &mut img,
            &d.outline,
            Rgb(if ok { [0, 60, 200] } else { [255, 120, 0] }),
        );
        draw_label(
            &mut img,
            &format!("{} {:.2}", d.part, d.score),
            d.center[0] as i32,
            d.center[1] as i32 - 14,
            12.0,
            col,
        );
        if !ok {
            eprintln!(
                "FP {} at [{:.0},{:.0}] score {:.2}",
                d.part, d.center[0], d.center[1], d.score
            );
            for i in &r.truth.instances {
                if dist(i.centre_px, d.center) < 150.0 {
                    eprintln!(
                        "   truth {} at [{:.0},{:.0}] vis {:.2}",
                        i.part, i.centre_px[0], i.centre_px[1], i.visible_fraction
                    );
                }
            }
            for i in &r.truth.instances {
                if dist(i.centre_px, d.center) < 60.0 {
                    let hs: Vec<String> = tr
                        .hypotheses
                        .iter()
                        .filter(|h| h.part == i.part && dist(h.center, i.centre_px) < 30.0)
                        .map(|h| format!("{:?}:{:.2}", h.outcome, h.score))
                        .collect();
                    eprintln!("   hyps of truth {}: {}", i.part, hs.join(" "));
                }
            }
            for (k, c) in tr.candidates.iter().enumerate() {
                if dist(c.center, d.center) < 150.0 {
                    print_candidate(k, c);
                }
            }
        }
    }
    for d in &out.detections {
        let ok = r
            .truth
            .instances
            .iter()
            .any(|i| i.part == d.part && dist(i.centre_px, d.center) <= 15.0);
        if !ok {
            crop(
                &img,
                d.center,
                &format!(
                    "{}/{}_{}_{}_{:.0}.png",
                    a[3], a[1], seed, d.part, d.center[0]
                ),
            );
            crop(
                &r.image,
                d.center,
                &format!(
                    "{}/{}_{}_{}_{:.0}_raw.png",
                    a[3], a[1], seed, d.part, d.center[0]
                ),
            );
        }
    }
    let path = format!("{}/{}_{}.png", a[3], a[1], seed);
    img.save(&path)
        .unwrap_or_else(|e| fail(format!("{path}: {e}")));
    for arg in &a[4..] {
        let Some(c) = arg.parse::<usize>().ok().and_then(|k| tr.candidates.get(k)) else {
            fail(format!("no candidate {arg:?} (0..{})", tr.candidates.len()));
        };
        let k = arg;
        let part = mb.part(&c.part).expect("a candidate names a model part");
        let mut im = base.clone();
        let m = &c.homography;
        let mut mark = |p: [f64; 2], t: [f64; 2]| {
            let q = ap(m, p);
            let q2 = ap(m, [p[0] + t[0], p[1] + t[1]]);
            let normal = (q2[1] - q[1]).atan2(q2[0] - q[0]) + std::f64::consts::FRAC_PI_2;
            let col = if supported(q, normal) {
                Rgb([255, 255, 0])
            } else {
                Rgb([255, 0, 255])
            };
            put_pixel(&mut im, q[0], q[1], col);
        };
        for l in &part.lines {
            let len = dist(l.p0, l.p1);
            let t = [(l.p1[0] - l.p0[0]) / len, (l.p1[1] - l.p0[1]) / len];
            let n = (len / 2.0).ceil() as usize;
            for i in 0..n {
                let s = (i as f64 + 0.5) / n as f64 * len;
                mark([l.p0[0] + s * t[0], l.p0[1] + s * t[1]], t);
            }
        }
        for e in &part.ellipses {
            let n = 60;
            for i in 0..n {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                let p = e.point_at(t);
                let p2 = e.point_at(t + 1e-3);
                let d = dist(p, p2);
                mark(p, [(p2[0] - p[0]) / d, (p2[1] - p[1]) / d]);
            }
        }
        eprintln!("cand#{k} {} score {:.2}", c.part, c.score);
        let at = std::env::var("AT").ok().map(|v| {
            let q: Vec<f64> = v
                .split(',')
                .map(|x| x.parse().unwrap_or_else(|_| fail(format!("bad AT={v:?}"))))
                .collect();
            if q.len() != 2 {
                fail(format!("AT={v:?}: want X,Y"));
            }
            [q[0], q[1]]
        });
        crop(
            &im,
            at.unwrap_or(c.center),
            &format!("{}/{}_{}_cand{}.png", a[3], a[1], seed, k),
        );
    }
}
