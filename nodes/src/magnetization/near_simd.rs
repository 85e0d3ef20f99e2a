//! AVX2+FMA loops of [`super::near`]: the distance test of the build (8
//! candidates at a time, the ones within R packed to the front by a lane
//! permutation), the kernel factors, and a row's sum over its pairs (8 at a
//! time, the sources read as 16-byte rows and transposed). Every lane does the same arithmetic
//! in the same order, so results do not depend on the thread count.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use glam::Vec3;

use super::near::{Kernel, Positions};

use crate::lanes8::{PACK, transpose_rows};

/// AVX2 [`super::near`]'s `candidates`: the sorted indices j ≠ t in `runs`
/// with r² < `radius2` into `cand`, their r² into `cand_r2`; returns how many.
///
/// Call only where AVX2 is available, with every run inside the position
/// arrays (which are padded by 8), and both outputs at least the runs'
/// total length plus 8 long.
#[target_feature(enable = "avx2,fma,popcnt")]
pub unsafe fn candidates_avx2(
    pos: &[Vec<f32>; 3],
    runs: &[(usize, usize)],
    t: usize,
    radius2: f32,
    cand: &mut [u32],
    cand_r2: &mut [f32],
) -> usize {
    let total: usize = runs.iter().map(|(a, b)| b - a).sum();
    assert!(cand.len() >= total + 8 && cand_r2.len() >= total + 8);
    let (tx, ty, tz) = (
        _mm256_set1_ps(pos[0][t]),
        _mm256_set1_ps(pos[1][t]),
        _mm256_set1_ps(pos[2][t]),
    );
    let r2max = _mm256_set1_ps(radius2);
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let target = _mm256_set1_epi32(t as i32);
    let mut count = 0;
    for &(a, b) in runs {
        assert!(b + 8 <= pos[0].len() && b + 8 <= pos[1].len() && b + 8 <= pos[2].len());
        let end = _mm256_set1_epi32(b as i32);
        let mut j = a;
        while j < b {
            let idx = _mm256_add_epi32(_mm256_set1_epi32(j as i32), lanes);
            // SAFETY: j + 8 ≤ b + 8 ≤ the arrays' length (asserted above).
            let (qx, qy, qz) = unsafe {
                (
                    _mm256_loadu_ps(pos[0].as_ptr().add(j)),
                    _mm256_loadu_ps(pos[1].as_ptr().add(j)),
                    _mm256_loadu_ps(pos[2].as_ptr().add(j)),
                )
            };
            let (dx, dy, dz) = (
                _mm256_sub_ps(tx, qx),
                _mm256_sub_ps(ty, qy),
                _mm256_sub_ps(tz, qz),
            );
            let r2 = _mm256_fmadd_ps(dx, dx, _mm256_fmadd_ps(dy, dy, _mm256_mul_ps(dz, dz)));
            let inside = _mm256_cmp_ps::<_CMP_LT_OQ>(r2, r2max);
            // idx < b and idx ≠ t
            let valid = _mm256_andnot_si256(
                _mm256_cmpeq_epi32(idx, target),
                _mm256_cmpgt_epi32(end, idx),
            );
            let m = _mm256_movemask_ps(_mm256_and_ps(inside, _mm256_castsi256_ps(valid))) as usize;
            // SAFETY: PACK[m] holds 8 i32; count ≤ the candidates before this
            // group ≤ total, so count + 8 ≤ the outputs' length (asserted).
            unsafe {
                let perm = _mm256_loadu_si256(PACK[m].as_ptr().cast());
                _mm256_storeu_si256(
                    cand.as_mut_ptr().add(count).cast(),
                    _mm256_permutevar8x32_epi32(idx, perm),
                );
                _mm256_storeu_ps(
                    cand_r2.as_mut_ptr().add(count),
                    _mm256_permutevar8x32_ps(r2, perm),
                );
            }
            count += m.count_ones() as usize;
            j += 8;
        }
    }
    count
}

/// AVX2 kernel factors (V/4π) B(r) of each r² (see [`Kernel`]).
///
/// Call only where AVX2 and FMA are available.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn factors_avx2(k: &Kernel, r2: &[f32], out: &mut [f32]) {
    let n = r2.len().min(out.len());
    let s = _mm256_set1_ps;
    let (h, inv_h, inv_h5, kk) = (s(k.h), s(k.inv_h), s(k.inv_h5), s(k.k));
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: i + 8 ≤ n ≤ both lengths.
        let x = unsafe { _mm256_loadu_ps(r2.as_ptr().add(i)) };
        let r = _mm256_sqrt_ps(x);
        let q = _mm256_mul_ps(r, inv_h);
        let poly = _mm256_fmadd_ps(
            q,
            _mm256_fmadd_ps(q, _mm256_fmadd_ps(q, s(-105.0), s(360.0)), s(-420.0)),
            s(168.0),
        );
        let near = _mm256_mul_ps(poly, inv_h5);
        let far = _mm256_div_ps(s(3.0), _mm256_mul_ps(_mm256_mul_ps(x, x), r));
        let b = _mm256_blendv_ps(far, near, _mm256_cmp_ps::<_CMP_LT_OQ>(r, h));
        // SAFETY: as for the load.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(i), _mm256_mul_ps(kk, b)) };
        i += 8;
    }
    for j in i..n {
        out[j] = k.factor_of(r2[j]);
    }
}

/// The rows (x, y, z, _) at the 8 indices `j` of `rows` as three vectors of
/// components: 16-byte loads and a 4 × 4 transpose per 128-bit half (on
/// this host far cheaper than three gathers, as in the SPH passes).
///
/// # Safety
/// AVX as the caller runs; every index is within `rows`.
#[inline(always)]
unsafe fn rows3(rows: &[[f32; 4]], j: &[u32]) -> (__m256, __m256, __m256) {
    // SAFETY: as the caller promises.
    unsafe {
        let p = rows.as_ptr().cast::<f32>();
        transpose_rows(|l| _mm_loadu_ps(p.add(4 * *j.get_unchecked(l) as usize)))
    }
}

/// AVX2 sum of one row of the near operator (see [`super::near`]'s `row_sum`).
///
/// Call only where AVX2 and FMA are available, with `cols` and `factor` of
/// equal length, a multiple of 8, and every index (and `t`) within `x4`
/// and `at.rows`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn row_sum_avx2(
    t: usize,
    cols: &[u32],
    factor: &[f32],
    x4: &[[f32; 4]],
    at: &Positions<'_>,
) -> Vec3 {
    let len = cols.len();
    assert!(len.is_multiple_of(8) && factor.len() == len);
    let n = x4.len().min(at.rows.len());
    assert!(t < n);
    debug_assert!(cols.iter().all(|&j| (j as usize) < n));
    let s = _mm256_set1_ps;
    let third = s(1.0 / 3.0);
    let p = at.rows[t];
    let (tx, ty, tz) = (s(p[0]), s(p[1]), s(p[2]));
    let (mut ax, mut ay, mut az) = (
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
    );
    for g in (0..len).step_by(8) {
        // SAFETY: g + 8 ≤ len, the arrays' length; the indices are within
        // `x4` and `at.rows` (the caller's contract).
        let (j, f0) = unsafe {
            (
                cols.get_unchecked(g..g + 8),
                _mm256_loadu_ps(factor.as_ptr().add(g)),
            )
        };
        let (xx, xy, xz) = unsafe { rows3(x4, j) };
        let (qx, qy, qz) = unsafe { rows3(at.rows, j) };
        let (dx, dy, dz) = (
            _mm256_sub_ps(tx, qx),
            _mm256_sub_ps(ty, qy),
            _mm256_sub_ps(tz, qz),
        );
        let r2 = _mm256_fmadd_ps(dx, dx, _mm256_fmadd_ps(dy, dy, _mm256_mul_ps(dz, dz)));
        let f = match at.live {
            None => f0,
            Some((k, inv_r2)) => {
                let r = _mm256_sqrt_ps(r2);
                let q = _mm256_mul_ps(r, s(k.inv_h));
                let poly = _mm256_fmadd_ps(
                    q,
                    _mm256_fmadd_ps(q, _mm256_fmadd_ps(q, s(-105.0), s(360.0)), s(-420.0)),
                    s(168.0),
                );
                let near = _mm256_mul_ps(poly, s(k.inv_h5));
                let far = _mm256_div_ps(s(3.0), _mm256_mul_ps(_mm256_mul_ps(r2, r2), r));
                let b = _mm256_blendv_ps(far, near, _mm256_cmp_ps::<_CMP_LT_OQ>(r, s(k.h)));
                let u = _mm256_max_ps(_mm256_fnmadd_ps(r2, s(inv_r2), s(1.0)), _mm256_setzero_ps());
                // The pairs only (the padding, factor 0, stays 0).
                let pair = _mm256_cmp_ps::<_CMP_NEQ_OQ>(f0, _mm256_setzero_ps());
                let w = _mm256_mul_ps(_mm256_mul_ps(s(k.k), b), _mm256_mul_ps(u, u));
                _mm256_and_ps(pair, w)
            }
        };
        let xd = _mm256_fmadd_ps(xx, dx, _mm256_fmadd_ps(xy, dy, _mm256_mul_ps(xz, dz)));
        let a = _mm256_mul_ps(f, xd);
        let c = _mm256_mul_ps(f, _mm256_mul_ps(r2, third));
        ax = _mm256_fnmadd_ps(c, xx, _mm256_fmadd_ps(a, dx, ax));
        ay = _mm256_fnmadd_ps(c, xy, _mm256_fmadd_ps(a, dy, ay));
        az = _mm256_fnmadd_ps(c, xz, _mm256_fmadd_ps(a, dz, az));
    }
    Vec3::new(hsum(ax), hsum(ay), hsum(az))
}

/// The sum of a vector's 8 lanes, in a fixed order.
#[inline]
#[target_feature(enable = "avx2")]
fn hsum(v: __m256) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_shuffle_ps::<1>(s, s));
    _mm_cvtss_f32(s)
}
