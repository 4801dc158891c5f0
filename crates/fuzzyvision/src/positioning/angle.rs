//! The continuous, symmetry-aware angle encoding `L_a`, `L_b` (paper Eq. 11, Fig. 11).
//!
//! A part of rotational symmetry `S` looks the same at `α` and `α + S`, so
//! the angle itself is not a continuous function of the image. With
//! `β = (360°/S)·α` (one symmetry period mapped onto a full turn):
//!
//! * `L_a = |sin(β/2)|` — continuous and `360°`-periodic in `β`; `2·arcsin(L_a)`
//!   gives `|β|` in `[0°, 180°]` (Fig. 11 plots `|sin(½α)|`);
//! * `L_b = sin(β)` — continuous, periodic; its sign is the sign of `β`
//!   (for `β` in `(−180°, 180°)`).
//!
//! Reconstruction ([`decode_angle_paper`]): `α = (S/360°)·sign(L_b)·2·arcsin(L_a)`.
//! This is the *offset* (the measured rotation of the gripper relative to the
//! part); the paper's extra minus sign turns it into the correction, which
//! [`super::Offset::correction`] does here.
//!
//! [`decode_angle`] (used by the models) uses both values at once: since
//! `cos β = 1 − 2·sin²(β/2) = 1 − 2·L_a²`, `β = atan2(L_b, 1 − 2·L_a²)`. It is
//! exact for exact codes like the paper's formula, but smooth everywhere
//! (`L_a²` has no kink at `β = 0`, where `|sin(β/2)|` has one and a learned,
//! smooth `L_a` overshoots) and it degrades gracefully when the two learned
//! values disagree, instead of flipping between branches.

use serde::{Deserialize, Serialize};

/// The two learned targets encoding an angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleCode {
    /// `|sin((360°/S)·α/2)|`, in `[0, 1]`.
    pub la: f64,
    /// `sin((360°/S)·α)`, in `[−1, 1]`.
    pub lb: f64,
}

/// Encodes `angle_deg` for symmetry `symmetry_deg` (> 0).
pub fn encode_angle(angle_deg: f64, symmetry_deg: f64) -> AngleCode {
    let beta = (360.0 / symmetry_deg * angle_deg).to_radians();
    AngleCode {
        la: (beta / 2.0).sin().abs(),
        lb: beta.sin(),
    }
}

/// The paper's reconstruction `α = (S/360°)·sign(L_b)·|2·arcsin(L_a)|`, in
/// `[−S/2, S/2]`; inputs are clamped to their ranges.
pub fn decode_angle_paper(code: AngleCode, symmetry_deg: f64) -> f64 {
    let la = clamp_unit(code.la).abs();
    let sign = if code.lb < 0.0 { -1.0 } else { 1.0 };
    let beta_deg = sign * 2.0 * la.asin().to_degrees();
    symmetry_deg / 360.0 * beta_deg
}

/// The reconstruction used by the models: `β = atan2(L_b, 1 − 2·L_a²)`,
/// `α = (S/360°)·β`. Result in `[−S/2, S/2]`.
pub fn decode_angle(code: AngleCode, symmetry_deg: f64) -> f64 {
    let la = clamp_unit(code.la);
    let lb = clamp_unit(code.lb);
    let beta = lb.atan2(1.0 - 2.0 * la * la).to_degrees();
    symmetry_deg / 360.0 * beta
}

fn clamp_unit(v: f64) -> f64 {
    if v.is_nan() {
        0.0
    } else {
        v.clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::positioning::wrap_angle;

    fn same_modulo(a: f64, b: f64, s: f64) -> bool {
        let d = wrap_angle(a - b, s);
        d.abs() < 1e-9
    }

    #[test]
    fn round_trip_over_the_full_range_for_every_symmetry() {
        for s in [60.0, 90.0, 180.0, 360.0] {
            for i in -3600..=3600 {
                let alpha = i as f64 * 0.1; // −360° … 360°
                let code = encode_angle(alpha, s);
                assert!((0.0..=1.0).contains(&code.la));
                for decoded in [decode_angle(code, s), decode_angle_paper(code, s)] {
                    assert!(
                        same_modulo(decoded, alpha, s),
                        "S {s} alpha {alpha} decoded {decoded}"
                    );
                    assert!(decoded.abs() <= s / 2.0 + 1e-9);
                }
            }
        }
    }

    #[test]
    fn signs_follow_the_rotation_direction() {
        // A small counter-clockwise offset gives positive L_b and decodes positive.
        let c = encode_angle(5.0, 90.0);
        assert!(c.lb > 0.0 && c.la > 0.0);
        assert!((decode_angle(c, 90.0) - 5.0).abs() < 1e-9);
        let c = encode_angle(-5.0, 90.0);
        assert!(c.lb < 0.0 && c.la > 0.0);
        assert!((decode_angle(c, 90.0) + 5.0).abs() < 1e-9);
    }

    #[test]
    fn encoding_is_continuous_across_the_symmetry_period() {
        for s in [60.0, 90.0, 180.0, 360.0] {
            let a = encode_angle(s / 2.0 - 1e-6, s);
            let b = encode_angle(-s / 2.0 + 1e-6, s);
            assert!((a.la - b.la).abs() < 1e-6 && (a.lb - b.lb).abs() < 1e-6);
        }
    }

    #[test]
    fn decoding_tolerates_out_of_range_estimates() {
        // L_a clamped to 1 (β near ±180°), L_b's sign picks the side.
        let a = decode_angle(AngleCode { la: 1.3, lb: -0.1 }, 90.0);
        assert!((-45.0..-40.0).contains(&a), "{a}");
        let a = decode_angle_paper(AngleCode { la: 1.3, lb: -0.1 }, 90.0);
        assert!((a + 45.0).abs() < 1e-9);
        assert!(decode_angle(
            AngleCode {
                la: f64::NAN,
                lb: 0.2
            },
            90.0
        )
        .is_finite());
    }
}
