//! AVX2 kernels of the edge stage, each the exact lane-by-lane equivalent of
//! a portable function (same IEEE operations in the same order: `sqrt`,
//! `div`, `min`/`max` on non-NaN values, no fused multiply-add), so results
//! are bit-identical with and without AVX2. Callers check the CPU first.

use std::arch::x86_64::*;

use super::link::MAX_DIR_STEP;

use super::detect::{Candidates, GradRow, DIR_SECTORS, EDGE, SECTOR_SCALE, STATE_BITS, STATE_MASK};

/// The candidates of state row `y` for the pixels `1..st.len() + 1`
/// (`st.len()` a multiple of 8, `st[k]` the state of pixel `k + 1`), 8
/// pixels at a time: exactly what `detect::candidate_at` computes for each,
/// pushed in raster order, and the direction sectors stored in the high
/// bits of `st`. Blocks of 8 without a candidate cost one test.
///
/// # Safety
/// The CPU must support AVX2. `c`, `u`, `d` must hold at least
/// `st.len() + 2` values per row.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn row_candidates_avx2(
    st: &mut [u8],
    y: usize,
    u: &GradRow,
    c: &GradRow,
    d: &GradRow,
    cands: &mut Candidates,
) {
    debug_assert_eq!(st.len() % 8, 0);
    let n = st.len();
    // State bytes are NONE, WEAK or EDGE here (no sector yet).
    debug_assert!(st.iter().all(|&v| v <= 2));
    assert!(c.gx.len() >= n + 2 && c.gy.len() >= n + 2 && c.m2.len() >= n + 2);
    assert!(u.m2.len() >= n + 2 && d.m2.len() >= n + 2);
    let base = y * cands.w;
    let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let zero = _mm256_setzero_ps();
    let half = _mm256_set1_ps(0.5);
    let two = _mm256_set1_ps(2.0);
    let yf = _mm256_set1_ps(y as f32);
    let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let sector_scale = _mm256_set1_ps(SECTOR_SCALE);
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};
    for x0 in (0..n).step_by(8) {
        let sp = st.as_mut_ptr().add(x0);
        let sword = (sp as *const u64).read_unaligned();
        if sword == 0 {
            continue;
        }
        // Lane l is pixel x + l.
        let x = x0 + 1;
        let gx = _mm256_loadu_ps(c.gx.as_ptr().add(x));
        let gy = _mm256_loadu_ps(c.gy.as_ptr().add(x));
        let b2 = _mm256_loadu_ps(c.m2.as_ptr().add(x));
        let left = _mm256_loadu_ps(c.m2.as_ptr().add(x - 1));
        let right = _mm256_loadu_ps(c.m2.as_ptr().add(x + 1));
        let up = _mm256_loadu_ps(u.m2.as_ptr().add(x));
        let dn = _mm256_loadu_ps(d.m2.as_ptr().add(x));
        let ax = _mm256_and_ps(gx, abs_mask);
        let ay = _mm256_and_ps(gy, abs_mask);
        // Sub-pixel offset (devernay_offset) along the NMS axis.
        let horiz = _mm256_cmp_ps::<_CMP_GE_OQ>(ax, ay);
        let a = _mm256_sqrt_ps(_mm256_blendv_ps(up, left, horiz));
        let b = _mm256_sqrt_ps(b2);
        let cc = _mm256_sqrt_ps(_mm256_blendv_ps(dn, right, horiz));
        let den = _mm256_add_ps(_mm256_sub_ps(a, _mm256_mul_ps(two, b)), cc);
        let q = _mm256_div_ps(_mm256_mul_ps(half, _mm256_sub_ps(a, cc)), den);
        // clamp(-0.5, 0.5) of a non-NaN value; lanes with den >= 0 (where q
        // may be NaN) become +0.0.
        let q = _mm256_min_ps(_mm256_max_ps(q, _mm256_set1_ps(-0.5)), half);
        let off = _mm256_and_ps(q, _mm256_cmp_ps::<_CMP_LT_OQ>(den, zero));
        // x + off or x + 0.0 (likewise y): adding a masked offset.
        let xf = _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(x as i32), iota));
        let px = _mm256_add_ps(xf, _mm256_and_ps(off, horiz));
        let py = _mm256_add_ps(yf, _mm256_andnot_ps(horiz, off));
        // Direction sector (dir_code).
        let lo = _mm256_min_ps(ax, ay);
        let hi = _mm256_max_ps(ax, ay);
        let r = _mm256_and_ps(_mm256_div_ps(lo, hi), _mm256_cmp_ps::<_CMP_GT_OQ>(hi, zero));
        let t1 = _mm256_mul_ps(_mm256_set1_ps(FRAC_PI_4), r);
        let t2 = _mm256_mul_ps(
            _mm256_mul_ps(_mm256_set1_ps(0.273), r),
            _mm256_sub_ps(_mm256_set1_ps(1.0), r),
        );
        let mut ang = _mm256_add_ps(t1, t2);
        ang = _mm256_blendv_ps(
            ang,
            _mm256_sub_ps(_mm256_set1_ps(FRAC_PI_2), ang),
            _mm256_cmp_ps::<_CMP_GT_OQ>(ay, ax),
        );
        ang = _mm256_blendv_ps(
            ang,
            _mm256_sub_ps(_mm256_set1_ps(PI), ang),
            _mm256_cmp_ps::<_CMP_LT_OQ>(gx, zero),
        );
        ang = _mm256_blendv_ps(
            ang,
            _mm256_sub_ps(_mm256_set1_ps(TAU), ang),
            _mm256_cmp_ps::<_CMP_LT_OQ>(gy, zero),
        );
        // Truncation as `as i32` (the value is in [0, 32]), then mod 32.
        let sector = _mm256_and_si256(
            _mm256_cvttps_epi32(_mm256_mul_ps(ang, sector_scale)),
            _mm256_set1_epi32(31),
        );
        // Sectors to bytes, shifted into the high bits of the state byte of
        // the candidates only.
        let s16 = _mm256_packus_epi32(sector, sector);
        let s8 = _mm256_packus_epi16(s16, s16);
        let lo4 = _mm_cvtsi128_si32(_mm256_castsi256_si128(s8)) as u32;
        let hi4 = _mm_cvtsi128_si32(_mm256_extracti128_si256::<1>(s8)) as u32;
        let sectors = u64::from(lo4) | u64::from(hi4) << 32;
        let sv = _mm_cvtsi64_si128(sword as i64);
        let nz = _mm_cmpgt_epi8(sv, _mm_setzero_si128());
        let lanes = (_mm_movemask_epi8(nz) & 0xff) as u8;
        let nz_bytes = _mm_cvtsi128_si64(nz) as u64;
        (sp as *mut u64).write_unaligned(sword | ((sectors << STATE_BITS) & nz_bytes));
        // Transpose (px, py, gx, gy) into 8 EdgePoints and append the
        // candidates' without branches.
        let t0 = _mm256_unpacklo_ps(px, py); // x0 y0 x1 y1 | x4 y4 x5 y5
        let t1 = _mm256_unpackhi_ps(px, py); // x2 y2 x3 y3 | x6 y6 x7 y7
        let t2 = _mm256_unpacklo_ps(gx, gy);
        let t3 = _mm256_unpackhi_ps(gx, gy);
        let p04 = _mm256_shuffle_ps::<0b01_00_01_00>(t0, t2);
        let p15 = _mm256_shuffle_ps::<0b11_10_11_10>(t0, t2);
        let p26 = _mm256_shuffle_ps::<0b01_00_01_00>(t1, t3);
        let p37 = _mm256_shuffle_ps::<0b11_10_11_10>(t1, t3);
        let pts = [
            _mm256_castps256_ps128(p04),
            _mm256_castps256_ps128(p15),
            _mm256_castps256_ps128(p26),
            _mm256_castps256_ps128(p37),
            _mm256_extractf128_ps::<1>(p04),
            _mm256_extractf128_ps::<1>(p15),
            _mm256_extractf128_ps::<1>(p26),
            _mm256_extractf128_ps::<1>(p37),
        ];
        let o = cands.slots8().as_mut_ptr() as *mut f32;
        let mut j = 0usize;
        for (l, p) in pts.iter().enumerate() {
            // j <= l < 8: inside the 8 slots of 4 f32 each (EdgePoint is repr(C)).
            _mm_storeu_ps(o.add(4 * j), *p);
            j += usize::from(lanes >> l & 1);
        }
        cands.commit8(base + x, lanes);
    }
}

/// The neighbour masks (`link::ring_mask`) of the 32 pixels `i..i + 32`:
/// bit `b` of `out[l]` set when pixel `i + l + offs[b]` is an `EDGE` pixel
/// whose direction sector is within [`MAX_DIR_STEP`] sectors of
/// that of pixel `i + l`.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn ring_masks32(state: &[u8], i: usize, offs: &[isize; 8], out: &mut [u8; 32]) {
    let (lo, hi) = (
        offs.iter().copied().min().unwrap_or(0),
        offs.iter().copied().max().unwrap_or(0),
    );
    assert!(i as isize + lo >= 0 && (i as isize + hi) as usize + 32 <= state.len());
    let p = state.as_ptr();
    let m7 = _mm256_set1_epi8(STATE_MASK as i8);
    let edge = _mm256_set1_epi8(EDGE as i8);
    let m31 = _mm256_set1_epi8(31);
    let step = _mm256_set1_epi8(MAX_DIR_STEP as i8);
    let span = _mm256_set1_epi8(2 * MAX_DIR_STEP as i8);
    const _: () = assert!(STATE_BITS == 3 && DIR_SECTORS == 32);
    let c = _mm256_loadu_si256(p.add(i) as *const __m256i);
    // Sector of each byte: its top 5 bits (a 16-bit shift brings the next
    // byte's low bits into bits 5..8, masked off).
    let dc = _mm256_and_si256(_mm256_srli_epi16::<3>(c), m31);
    let mut m = _mm256_setzero_si256();
    for (b, &o) in offs.iter().enumerate() {
        let s = _mm256_loadu_si256(p.offset(i as isize + o) as *const __m256i);
        let is_edge = _mm256_cmpeq_epi8(_mm256_and_si256(s, m7), edge);
        let ds = _mm256_and_si256(_mm256_srli_epi16::<3>(s), m31);
        // Compatible: (ds − dc) mod 32 in −S..=S, i.e. (ds − dc + S) mod 32 <= 2S.
        let d = _mm256_and_si256(_mm256_add_epi8(_mm256_sub_epi8(ds, dc), step), m31);
        let ok = _mm256_cmpeq_epi8(_mm256_min_epu8(d, span), d);
        let bit = _mm256_set1_epi8((1u8 << b) as i8);
        m = _mm256_or_si256(m, _mm256_and_si256(_mm256_and_si256(is_edge, ok), bit));
    }
    _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, m);
}
