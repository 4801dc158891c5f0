//! FNV-1a digest of extracted features, shared by the feature examples so
//! their digests can be compared (an output-identity check for speed work).

use fuzzyvision::features::Features;

/// FNV-1a over the bits of every feature, in output order.
pub fn digest(h: &mut u64, f: &Features) {
    let mut eat = |v: f64| {
        for b in v.to_bits().to_le_bytes() {
            *h ^= u64::from(b);
            *h = h.wrapping_mul(0x100_0000_01b3);
        }
    };
    eat(f.lines.len() as f64);
    for l in &f.lines {
        l.p0.iter().chain(&l.p1).for_each(|&v| eat(v));
        l.line.iter().for_each(|&v| eat(v));
        eat(l.residual_px);
        eat(l.support.len() as f64);
        l.support.iter().flatten().for_each(|&v| eat(v.into()));
    }
    eat(f.ellipses.len() as f64);
    for e in &f.ellipses {
        e.center.iter().chain(&e.semi_axes).for_each(|&v| eat(v));
        eat(e.angle_rad);
        e.conic.iter().for_each(|&v| eat(v));
        eat(e.residual_px);
        eat(e.coverage_deg);
        eat(e.support.len() as f64);
        e.support.iter().flatten().for_each(|&v| eat(v.into()));
    }
}
