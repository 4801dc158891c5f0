//! Per-step cost of the Table-2 cube controller, and a digest of its
//! predictions (to show that a speed change leaves the results unchanged).
//!
//! `cargo run --release -p fuzzyvision --example positioning_step -- MODEL.json [REPS] [CASE]`
//!
//! The model is `grasp simulate --part cube`'s controller (the bench's
//! `table2_cube`: 680 training images, fine level, angle refinement); it is
//! trained on the first run and saved to `MODEL.json`, then loaded, so that
//! runs of two builds compare the same model. Cases: the yellow cube and the
//! 20 % covered cube at the remote start and near the optimum (the bench's
//! images), each with and without the angle refinement near the optimum.
//! Each case's step is run `REPS` (default 200) times; reported are the
//! minimum and the median of the calling thread's CPU time per step. The
//! digest (FNV-1a over the bits of every predicted offset) covers these
//! cases and 40 further images per part near the optimum (random offsets
//! within ±1 mm / ±2°, optimal and poor light), so any change of a result
//! changes it. `CASE` runs only the cases whose name contains it (for
//! profiling).

use fuzzyvision::positioning::{Offset, PositioningModel};
use fuzzyvision::timing::thread_time_seconds;
use fuzzyvision_sim::{render_hand_view, HandShot, Light, TablePose};

fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x100_0000_01b3);
    }
}

fn digest_offset(h: &mut u64, o: &Offset) {
    for v in [o.x_mm, o.y_mm, o.angle_deg] {
        fnv(h, &v.to_bits().to_le_bytes());
    }
}

#[path = "../benches/common/table2_cube.rs"]
mod table2_cube;
use table2_cube::table2_cube;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first() else {
        eprintln!("usage: positioning_step MODEL.json [REPS] [CASE]");
        std::process::exit(2);
    };
    let reps: usize = match args.get(1).map(|s| s.parse()) {
        None => 200,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("error: REPS must be a positive integer");
            std::process::exit(2);
        }
    };
    let only = args.get(2).cloned().unwrap_or_default();
    let model = match std::fs::read_to_string(path) {
        Ok(text) => match PositioningModel::from_json(&text) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("error: {path}: {e}");
                std::process::exit(1);
            }
        },
        Err(_) => {
            eprintln!("training the Table-2 cube controller (680 images) → {path}");
            let m = table2_cube();
            if let Err(e) = std::fs::write(path, m.to_json()) {
                eprintln!("error: writing {path}: {e}");
                std::process::exit(1);
            }
            PositioningModel::from_json(&m.to_json()).expect("round trip")
        }
    };
    let plain = model.clone().with_angle_refinement(None);
    let mut cases = Vec::new();
    for (look, cover) in [("cube", None), ("covered_cube", Some(0.2))] {
        let mut shot = HandShot::new("cube").unwrap();
        shot.cover = cover;
        let (scene, _) = shot.world().unwrap();
        for (at, pose) in [
            ("start", TablePose::new(10.0, -10.0, 36.0)),
            ("near", TablePose::new(0.3, -0.2, 0.5)),
        ] {
            let image = render_hand_view(&scene, pose, Light::Optimal, 7).unwrap();
            cases.push((format!("{look}/{at}"), false, image.clone()));
            if at == "near" {
                cases.push((format!("{look}/{at}/no_refine"), true, image));
            }
        }
    }
    let mut digest = 0xcbf2_9ce4_8422_2325u64;
    println!("case                        min ms   median ms  (thread CPU per step, {reps} reps)");
    for (name, no_refine, image) in &cases {
        if !name.contains(&only) {
            continue;
        }
        let m = if *no_refine { &plain } else { &model };
        let mut times = Vec::with_capacity(reps);
        let mut last = None;
        for _ in 0..reps {
            let t0 = thread_time_seconds();
            let o = m.predict(image).expect("predict");
            times.push(thread_time_seconds() - t0);
            last = Some(o);
        }
        let o = last.unwrap();
        digest_offset(&mut digest, &o);
        times.sort_by(f64::total_cmp);
        println!(
            "{name:<26} {:>7.3} {:>10.3}   offset ({:.4}, {:.4}, {:.4}°)",
            times[0] * 1e3,
            times[reps / 2] * 1e3,
            o.x_mm,
            o.y_mm,
            o.angle_deg
        );
    }
    if only.is_empty() {
        // More results for the digest: near-optimum images of both looks.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut refined = 0;
        for cover in [None, Some(0.2)] {
            let mut shot = HandShot::new("cube").unwrap();
            shot.cover = cover;
            let (scene, _) = shot.world().unwrap();
            for k in 0..40 {
                let light = if k % 2 == 0 {
                    Light::Optimal
                } else {
                    Light::Poor
                };
                let pose = TablePose::new(next(), next(), 2.0 * next());
                let image = render_hand_view(&scene, pose, light, 100 + k).unwrap();
                let o = model.predict(&image).expect("predict");
                let p = plain.predict(&image).expect("predict");
                refined += usize::from(o.angle_deg != p.angle_deg);
                digest_offset(&mut digest, &o);
                digest_offset(&mut digest, &p);
            }
        }
        println!("near-optimum images refined: {refined} of 80");
    }
    println!("digest {digest:016x}");
}
