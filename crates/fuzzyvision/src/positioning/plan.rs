//! The training pose planner: where the gripper must be when training images are taken.
//!
//! Rotation (paper §3.3, "Optimal choice of training images"): near each
//! optimal angle `0, S, 2S, …` more images are needed. With the effective
//! symmetry `S` ([`effective_symmetry`]: `S < 90°` multiplied by the smallest
//! integer giving `≥ 90°`) the angles are
//! `W = ∪_j ( {round(S/2^i), S − round(S/2^i) : i = 1..6} ∪ {0} ) + j·S`,
//! `j = 0 … 360/S − 1` — for the cube 45, 23, 67, 11, 79, 6, 84, 3, 87, 1, 89,
//! 0, then +90° …: 48 angles. Rotation images are taken near the optimum at
//! (0, 1), (1, 0), (0, 0), (0, −1), (−1, 0) mm; long parts (the slat) add
//! 0/90/180/270° at (±25 mm, ±25 mm). Translation images are taken at 0° on
//! a square grid. Optional extras (beyond the paper): a dense grid near the
//! optimum for a fine stage ([`FinePlan`]) and quasi-random poses mixing
//! translation and rotation over the whole range.

use serde::{Deserialize, Serialize};

use super::{Offset, PositioningError, Result};

/// The symmetry the planner works with: `S` if `S ≥ 90°`, otherwise `S`
/// multiplied by the smallest integer giving at least 90° (screw head 60° → 120°).
/// `S` must divide 360° into a whole number of periods.
pub fn effective_symmetry(symmetry_deg: f64) -> Result<f64> {
    check_symmetry(symmetry_deg)?;
    let factor = (90.0 / symmetry_deg).ceil().max(1.0);
    let s = symmetry_deg * factor;
    // 360 must stay a multiple of the effective symmetry.
    let periods = 360.0 / s;
    if (periods - periods.round()).abs() > 1e-9 {
        let mut k = factor as usize;
        loop {
            k += 1;
            let s = symmetry_deg * k as f64;
            let p = 360.0 / s;
            if (p - p.round()).abs() < 1e-9 {
                return Ok(s);
            }
        }
    }
    Ok(s)
}

/// Checks that `symmetry_deg` is a positive divisor of 360°.
pub fn check_symmetry(symmetry_deg: f64) -> Result<()> {
    let ok = symmetry_deg.is_finite() && symmetry_deg > 0.0 && symmetry_deg <= 360.0 && {
        let p = 360.0 / symmetry_deg;
        (p - p.round()).abs() < 1e-9
    };
    if ok {
        Ok(())
    } else {
        Err(PositioningError::InvalidParameter(format!(
            "the symmetry must be a positive divisor of 360 degrees, got {symmetry_deg}"
        )))
    }
}

/// The paper's heuristic set of training angles, degrees in `[0°, 360°)`,
/// in the formula's order.
pub fn training_angles(symmetry_deg: f64) -> Result<Vec<f64>> {
    let s = effective_symmetry(symmetry_deg)?;
    let mut period: Vec<f64> = Vec::new();
    for i in 1..=6 {
        let a = (s / 2f64.powi(i)).round();
        for v in [a, s - a] {
            if !period.contains(&v) {
                period.push(v);
            }
        }
    }
    if !period.contains(&0.0) {
        period.push(0.0);
    }
    let periods = (360.0 / s).round() as usize;
    Ok((0..periods)
        .flat_map(|j| period.iter().map(move |a| a + j as f64 * s))
        .collect())
}

/// A dense grid near the optimum, for the fine stage of the hierarchy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FinePlan {
    /// Half-width of the square translation grid, mm.
    pub range_mm: f64,
    /// Grid step, mm.
    pub step_mm: f64,
    /// Half-width of the angle range, degrees.
    pub angle_range_deg: f64,
    /// Angle step, degrees.
    pub angle_step_deg: f64,
}

impl Default for FinePlan {
    fn default() -> Self {
        Self {
            range_mm: 3.0,
            step_mm: 1.0,
            angle_range_deg: 6.0,
            angle_step_deg: 3.0,
        }
    }
}

/// Parameters of the training plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanParams {
    /// The part's rotational symmetry, degrees (cube 90, slat 180, screw head 60).
    pub symmetry_deg: f64,
    /// Distance of the four near-optimum rotation positions, mm (paper: 1).
    pub near_mm: f64,
    /// Long part: add 0/90/180/270° images at (±`long_mm`, ±`long_mm`).
    pub long_part: bool,
    /// The long-part offset, mm (paper: 25).
    pub long_mm: f64,
    /// Half-width of the square translation grid at 0°, mm.
    pub translation_range_mm: f64,
    /// Step of the translation grid, mm.
    pub translation_step_mm: f64,
    /// Optional dense near-optimum grid (for a fine stage).
    pub fine: Option<FinePlan>,
    /// Number of extra quasi-random poses over the whole translation range
    /// and symmetry period (Halton sequence), mixing translation and rotation.
    pub mixed: usize,
    /// Beyond the paper: the translation grid at 0° also covers the grid
    /// points within `√2 ·` the range of the optimum (not only the square).
    /// Controllers that learn the gripper-frame translation `R(−α)·t` see,
    /// for a pose at the corner of the range turned by α, a translation of
    /// up to `√2 ·` the range along any direction; the square grid leaves
    /// those beyond its edges to the sparse mixed poses.
    #[serde(default)]
    pub translation_disk: bool,
}

impl PlanParams {
    /// The paper's plan for symmetry `symmetry_deg`: ±10 mm translation grid
    /// in 2.5 mm steps, no extras.
    pub fn new(symmetry_deg: f64) -> Self {
        Self {
            symmetry_deg,
            near_mm: 1.0,
            long_part: false,
            long_mm: 25.0,
            translation_range_mm: 10.0,
            translation_step_mm: 2.5,
            fine: None,
            mixed: 0,
            translation_disk: false,
        }
    }
}

/// The training poses (gripper offsets from the optimal grasp pose), without duplicates.
pub fn plan(params: &PlanParams) -> Result<Vec<Offset>> {
    check_symmetry(params.symmetry_deg)?;
    let finite_pos = |v: f64| v.is_finite() && v > 0.0;
    if !(finite_pos(params.translation_step_mm)
        && params.translation_range_mm.is_finite()
        && params.translation_range_mm >= 0.0
        && params.near_mm.is_finite()
        && params.long_mm.is_finite())
    {
        return Err(PositioningError::InvalidParameter(
            "plan distances must be finite, steps positive".into(),
        ));
    }
    if params.translation_range_mm / params.translation_step_mm > 200.0 {
        return Err(PositioningError::InvalidParameter(
            "translation grid too dense (more than 401 × 401 poses)".into(),
        ));
    }
    let mut poses: Vec<Offset> = Vec::new();
    let mut push = |o: Offset| {
        let o = Offset::new(o.x_mm + 0.0, o.y_mm + 0.0, o.angle_deg + 0.0);
        if !poses.iter().any(|p| {
            (p.x_mm - o.x_mm).abs() < 1e-9
                && (p.y_mm - o.y_mm).abs() < 1e-9
                && (p.angle_deg - o.angle_deg).abs() < 1e-9
        }) {
            poses.push(o);
        }
    };
    let n = params.near_mm;
    let near = [(0.0, n), (n, 0.0), (0.0, 0.0), (0.0, -n), (-n, 0.0)];
    for a in training_angles(params.symmetry_deg)? {
        for &(x, y) in &near {
            push(Offset::new(x, y, a));
        }
    }
    if params.long_part {
        let l = params.long_mm;
        for a in [0.0, 90.0, 180.0, 270.0] {
            for (x, y) in [(l, l), (l, -l), (-l, l), (-l, -l)] {
                push(Offset::new(x, y, a));
            }
        }
    }
    let grid = |range: f64, step: f64| -> Vec<f64> {
        let k = (range / step + 1e-9).floor() as i64;
        (-k..=k).map(|i| i as f64 * step).collect()
    };
    let g = grid(params.translation_range_mm, params.translation_step_mm);
    for &x in &g {
        for &y in &g {
            push(Offset::new(x, y, 0.0));
        }
    }
    if params.translation_disk {
        let r = params.translation_range_mm * std::f64::consts::SQRT_2;
        let g = grid(r, params.translation_step_mm);
        for &x in &g {
            for &y in &g {
                if x.hypot(y) <= r + 1e-9 {
                    push(Offset::new(x, y, 0.0));
                }
            }
        }
    }
    if let Some(f) = params.fine {
        if !(finite_pos(f.step_mm)
            && finite_pos(f.angle_step_deg)
            && f.range_mm.is_finite()
            && f.range_mm >= 0.0
            && f.angle_range_deg.is_finite()
            && f.angle_range_deg >= 0.0
            && f.range_mm / f.step_mm <= 50.0
            && f.angle_range_deg / f.angle_step_deg <= 50.0)
        {
            return Err(PositioningError::InvalidParameter(
                "fine plan: finite ranges, positive steps, at most 101 values per axis".into(),
            ));
        }
        let gf = grid(f.range_mm, f.step_mm);
        for a in grid(f.angle_range_deg, f.angle_step_deg) {
            for &x in &gf {
                for &y in &gf {
                    push(Offset::new(x, y, a));
                }
            }
        }
    }
    let s = params.symmetry_deg;
    let r = params.translation_range_mm;
    for i in 1..=params.mixed {
        let u = [halton(i, 2), halton(i, 3), halton(i, 5)];
        push(Offset::new(
            (2.0 * u[0] - 1.0) * r,
            (2.0 * u[1] - 1.0) * r,
            (u[2] - 0.5) * s,
        ));
    }
    Ok(poses)
}

/// Element `i` of the Halton sequence of base `b`, in `[0, 1)`.
fn halton(mut i: usize, b: usize) -> f64 {
    let mut f = 1.0;
    let mut r = 0.0;
    while i > 0 {
        f /= b as f64;
        r += f * (i % b) as f64;
        i /= b;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_angles_match_the_paper() {
        let w = training_angles(90.0).unwrap();
        assert_eq!(w.len(), 48);
        assert_eq!(
            &w[..12],
            &[45.0, 23.0, 67.0, 11.0, 79.0, 6.0, 84.0, 3.0, 87.0, 1.0, 89.0, 0.0]
        );
        assert_eq!(&w[12..15], &[135.0, 113.0, 157.0]);
        assert_eq!(w[47], 270.0);
    }

    #[test]
    fn small_symmetries_are_multiplied_up() {
        assert_eq!(effective_symmetry(60.0).unwrap(), 120.0);
        assert_eq!(effective_symmetry(45.0).unwrap(), 90.0);
        assert_eq!(effective_symmetry(90.0).unwrap(), 90.0);
        assert_eq!(effective_symmetry(180.0).unwrap(), 180.0);
        assert_eq!(effective_symmetry(72.0).unwrap(), 360.0);
        let w = training_angles(60.0).unwrap();
        assert_eq!(w.len(), 36);
        assert!(w.iter().all(|&a| (0.0..360.0).contains(&a)));
        assert!(effective_symmetry(0.0).is_err());
        assert!(effective_symmetry(70.0).is_err());
        assert!(effective_symmetry(f64::NAN).is_err());
    }

    #[test]
    fn plan_contents() {
        let p = plan(&PlanParams::new(90.0)).unwrap();
        // 48 angles × 5 near positions + 9×9 grid at 0° minus the shared (0,0,0).
        assert_eq!(p.len(), 48 * 5 + 81 - 1);
        let mut long = PlanParams::new(180.0);
        long.long_part = true;
        let q = plan(&long).unwrap();
        assert!(q.contains(&Offset::new(-25.0, 25.0, 270.0)));
        assert!(q.contains(&Offset::new(0.0, -1.0, 90.0)));
        let mut mixed = PlanParams::new(90.0);
        mixed.mixed = 10;
        mixed.fine = Some(FinePlan::default());
        let m = plan(&mixed).unwrap();
        assert!(m.len() > p.len() + 10);
        assert!(m
            .iter()
            .all(|o| o.x_mm.abs() <= 10.0 && o.y_mm.abs() <= 10.0 && o.is_finite()));
        let mut bad = PlanParams::new(90.0);
        bad.translation_step_mm = 0.0;
        assert!(plan(&bad).is_err());
    }

    #[test]
    fn the_disk_grid_covers_the_rotated_range() {
        let square = plan(&PlanParams::new(90.0)).unwrap();
        let mut p = PlanParams::new(90.0);
        p.translation_disk = true;
        let disk = plan(&p).unwrap();
        assert!(square.iter().all(|o| disk.contains(o)));
        let extra: Vec<&Offset> = disk.iter().filter(|o| !square.contains(o)).collect();
        // Grid points (2.5 mm) beyond the ±10 mm square within 10·√2 mm:
        // x or y = ±12.5 with the other in {0, ±2.5, ±5}.
        assert_eq!(extra.len(), 4 * 5, "{extra:?}");
        assert!(extra.iter().all(|o| o.angle_deg == 0.0
            && o.x_mm.hypot(o.y_mm) <= 10.0 * std::f64::consts::SQRT_2
            && (o.x_mm.abs() > 10.0 || o.y_mm.abs() > 10.0)));
        assert!(disk.contains(&Offset::new(12.5, -5.0, 0.0)));
        assert!(!disk.contains(&Offset::new(12.5, 7.5, 0.0)));
        // Every gripper-frame translation R(−α)·t of the range is within
        // one grid step of a translation image.
        for k in 0..200 {
            let (t, a) = (k as f64 * 0.37, (k as f64 * 0.61).sin() * 45.0);
            let (x, y) = (10.0 * t.cos().signum(), 10.0 * t.sin().signum());
            let (sn, cs) = (-a).to_radians().sin_cos();
            let u = (cs * x - sn * y, sn * x + cs * y);
            let nearest = disk
                .iter()
                .filter(|o| o.angle_deg == 0.0)
                .map(|o| (o.x_mm - u.0).hypot(o.y_mm - u.1))
                .fold(f64::INFINITY, f64::min);
            assert!(nearest <= 2.5, "{u:?}: {nearest}");
        }
    }
}
