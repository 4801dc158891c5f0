//! The Table-2 cube controller, shared by `benches/positioning.rs` and
//! `examples/positioning_step.rs` (included by `#[path]`), so that the bench
//! and the example's digest measure the same model.

use fuzzyvision::positioning::model::FineStage;
use fuzzyvision::positioning::plan::FinePlan;
use fuzzyvision::positioning::{plan, PlanParams, PositioningModel, RefineParams, TrainingSample};
use fuzzyvision_sim::{render_hand_view, HandShot, Light, TablePose};

/// The cube controller of `grasp simulate --part cube` (Table 2): its
/// training plan (±10 mm grid in 2.5 mm extended to the disk of radius
/// 10·√2 mm, the paper's angles, the dense near-optimum grid in 1° steps
/// whose angles off the 3° grid train the fine level only, 100 mixed
/// poses) and its configuration (recommended, fine level ±3 mm / ±6° with
/// 4 components, the angle refinement).
pub fn table2_cube() -> PositioningModel {
    let mut p = PlanParams::new(90.0);
    p.translation_range_mm = 10.0;
    p.translation_step_mm = 2.5;
    p.fine = Some(FinePlan {
        angle_step_deg: 1.0,
        ..FinePlan::default()
    });
    p.mixed = 100;
    p.translation_disk = true;
    let poses = plan(&p).expect("training plan");
    let (scene, _) = HandShot::new("cube").unwrap().world().unwrap();
    let samples: Vec<TrainingSample> = poses
        .iter()
        .enumerate()
        .map(|(i, o)| TrainingSample {
            image: render_hand_view(
                &scene,
                TablePose::new(o.x_mm, o.y_mm, o.angle_deg),
                Light::Optimal,
                1u64.wrapping_mul(1_000_003).wrapping_add(i as u64),
            )
            .unwrap(),
            offset: *o,
            part_px: None,
        })
        .collect();
    let coarse = FinePlan::default();
    let fine_only: Vec<bool> = poses
        .iter()
        .map(|o| {
            let k = o.angle_deg / coarse.angle_step_deg;
            o.angle_deg.abs() < coarse.angle_range_deg + 1e-9
                && o.x_mm.abs() <= coarse.range_mm + 1e-9
                && o.y_mm.abs() <= coarse.range_mm + 1e-9
                && (k - k.round()).abs() > 1e-6
        })
        .collect();
    PositioningModel::recommended(90.0)
        .fine(Some(FineStage {
            range_mm: 3.0,
            angle_range_deg: 6.0,
            components: Some(4),
        }))
        .refine(Some(RefineParams::default()))
        .fit_with_fine_only(&samples, &fine_only)
        .expect("training")
}
