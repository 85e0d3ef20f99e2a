//! Helpers shared by the AVX2 (8-lane) loops of the SPH, the magnetic
//! force and the magnetization's near field.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

/// For each 8-bit lane mask, the indices of its set lanes in order, then
/// zeros: a lane permutation (`vpermd`) with it packs the set lanes to the
/// front.
pub const PACK: [[i32; 8]; 256] = {
    let mut t = [[0i32; 8]; 256];
    let mut m = 0;
    while m < 256 {
        let (mut n, mut l) = (0, 0);
        while l < 8 {
            if (m >> l) & 1 == 1 {
                t[m][n] = l;
                n += 1;
            }
            l += 1;
        }
        m += 1;
    }
    t
};

/// Eight 16-byte rows (x, y, z, _) as three vectors of components, lane l
/// from row l: [`transpose_rows4`] without the fourth (which the inlined
/// code then never computes).
///
/// # Safety
/// AVX as the caller runs (inlined into the caller's `target_feature`).
#[inline(always)]
pub unsafe fn transpose_rows(row: impl Fn(usize) -> __m128) -> (__m256, __m256, __m256) {
    // SAFETY: as the caller promises.
    let (x, y, z, _) = unsafe { transpose_rows4(row) };
    (x, y, z)
}

/// Eight 16-byte rows as four vectors of components, lane l from row l: a
/// 4 × 4 transpose per 128-bit half. Reading rows and transposing is far
/// cheaper than gathers on Zen 3 and 4 (8.5 against 21.5 cycles per 8
/// elements of three components on Zen 3, measured).
///
/// # Safety
/// AVX as the caller runs (inlined into the caller's `target_feature`).
#[inline(always)]
pub unsafe fn transpose_rows4(row: impl Fn(usize) -> __m128) -> (__m256, __m256, __m256, __m256) {
    // SAFETY: register operations only, under the caller's AVX.
    unsafe {
        // Row l in 128-bit half 0, row l + 4 in half 1.
        let r0 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(row(0)), row(4));
        let r1 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(row(1)), row(5));
        let r2 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(row(2)), row(6));
        let r3 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(row(3)), row(7));
        // x0 x1 y0 y1 | x4 x5 y4 y5, z0 z1 w0 w1 | z4 z5 w4 w5, and rows 2, 3 (6, 7) alike.
        let t0 = _mm256_castps_pd(_mm256_unpacklo_ps(r0, r1));
        let t1 = _mm256_castps_pd(_mm256_unpackhi_ps(r0, r1));
        let t2 = _mm256_castps_pd(_mm256_unpacklo_ps(r2, r3));
        let t3 = _mm256_castps_pd(_mm256_unpackhi_ps(r2, r3));
        (
            _mm256_castpd_ps(_mm256_unpacklo_pd(t0, t2)),
            _mm256_castpd_ps(_mm256_unpackhi_pd(t0, t2)),
            _mm256_castpd_ps(_mm256_unpacklo_pd(t1, t3)),
            _mm256_castpd_ps(_mm256_unpackhi_pd(t1, t3)),
        )
    }
}
