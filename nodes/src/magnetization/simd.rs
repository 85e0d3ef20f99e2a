//! AVX-512 versions of the block loops of [`super::kernel`], used when the
//! CPU has AVX-512F (checked at run time). The portable loops need a square
//! root and a division per pair; here 1/r comes from `rsqrt14` refined by one
//! Newton step (relative error ~1e-8, below f32 rounding), about twice as
//! fast. Same arithmetic order for every lane count, so results are still
//! independent of the thread count.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use super::kernel::{Acc, BLOCK, Multipole, Sources, TargetBlock};

const HALF: usize = BLOCK / 16;

#[inline]
#[target_feature(enable = "avx512f")]
fn rsqrt_nr(x: __m512) -> __m512 {
    // y ≈ 1/√x to 2⁻¹⁴; one Newton step y (1.5 − 0.5 x y²).
    let y = _mm512_rsqrt14_ps(x);
    let hx = _mm512_mul_ps(_mm512_set1_ps(0.5), x);
    let t = _mm512_fnmadd_ps(_mm512_mul_ps(hx, y), y, _mm512_set1_ps(1.5));
    _mm512_mul_ps(y, t)
}

/// Loads 16 floats from lane group `i` of a block array.
macro_rules! ld {
    ($a:expr, $i:expr) => {
        // SAFETY: block arrays hold BLOCK = 16·HALF floats and i < HALF.
        unsafe { _mm512_loadu_ps($a.as_ptr().add(16 * $i)) }
    };
}

/// AVX-512 [`super::kernel::p2p`].
///
/// Call only where AVX-512F is available (the caller checks).
#[target_feature(enable = "avx512f")]
pub fn p2p(t: &TargetBlock, acc: &mut Acc, s: &Sources, lo: usize, hi: usize, h: f32) {
    let inv_h = 1.0 / h;
    let inv_h5 = inv_h * inv_h * inv_h * inv_h * inv_h;
    let h2 = _mm512_set1_ps(h * h);
    let vinv_h = _mm512_set1_ps(inv_h);
    let vinv_h5 = _mm512_set1_ps(inv_h5);
    let tiny = _mm512_set1_ps(1e-30);
    let third = _mm512_set1_ps(1.0 / 3.0);
    let three = _mm512_set1_ps(3.0);
    let (c0, c1, c2, c3) = (
        _mm512_set1_ps(168.0),
        _mm512_set1_ps(-420.0),
        _mm512_set1_ps(360.0),
        _mm512_set1_ps(-105.0),
    );
    let mut tx = [_mm512_setzero_ps(); HALF];
    let mut ty = tx;
    let mut tz = tx;
    let mut ax = tx;
    let mut ay = tx;
    let mut az = tx;
    for i in 0..HALF {
        tx[i] = ld!(t.x, i);
        ty[i] = ld!(t.y, i);
        tz[i] = ld!(t.z, i);
        ax[i] = ld!(acc.x, i);
        ay[i] = ld!(acc.y, i);
        az[i] = ld!(acc.z, i);
    }
    let (sx, sy, sz) = (&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
    let (mx, my, mz) = (&s.mx[lo..hi], &s.my[lo..hi], &s.mz[lo..hi]);
    for k in 0..sx.len() {
        let px = _mm512_set1_ps(sx[k]);
        let py = _mm512_set1_ps(sy[k]);
        let pz = _mm512_set1_ps(sz[k]);
        let qx = _mm512_set1_ps(mx[k]);
        let qy = _mm512_set1_ps(my[k]);
        let qz = _mm512_set1_ps(mz[k]);
        for i in 0..HALF {
            let dx = _mm512_sub_ps(tx[i], px);
            let dy = _mm512_sub_ps(ty[i], py);
            let dz = _mm512_sub_ps(tz[i], pz);
            let r2 = _mm512_fmadd_ps(dx, dx, _mm512_fmadd_ps(dy, dy, _mm512_mul_ps(dz, dz)));
            let y = rsqrt_nr(_mm512_max_ps(r2, tiny));
            let y2 = _mm512_mul_ps(y, y);
            let far = _mm512_mul_ps(three, _mm512_mul_ps(_mm512_mul_ps(y2, y2), y));
            let q = _mm512_mul_ps(_mm512_mul_ps(r2, y), vinv_h);
            let poly = _mm512_fmadd_ps(q, _mm512_fmadd_ps(q, _mm512_fmadd_ps(q, c3, c2), c1), c0);
            let near = _mm512_mul_ps(poly, vinv_h5);
            let is_near = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, h2);
            let b = _mm512_mask_blend_ps(is_near, far, near);
            let md = _mm512_fmadd_ps(qx, dx, _mm512_fmadd_ps(qy, dy, _mm512_mul_ps(qz, dz)));
            let t3 = _mm512_mul_ps(r2, third);
            ax[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dx, _mm512_mul_ps(t3, qx)), ax[i]);
            ay[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dy, _mm512_mul_ps(t3, qy)), ay[i]);
            az[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dz, _mm512_mul_ps(t3, qz)), az[i]);
        }
    }
    for i in 0..HALF {
        // SAFETY: as for the loads.
        unsafe {
            _mm512_storeu_ps(acc.x.as_mut_ptr().add(16 * i), ax[i]);
            _mm512_storeu_ps(acc.y.as_mut_ptr().add(16 * i), ay[i]);
            _mm512_storeu_ps(acc.z.as_mut_ptr().add(16 * i), az[i]);
        }
    }
}

/// AVX-512 [`super::kernel::m2p`].
///
/// Call only where AVX-512F is available (the caller checks).
#[target_feature(enable = "avx512f")]
pub fn m2p(t: &TargetBlock, acc: &mut Acc, cells: &[Multipole]) {
    let mut tx = [_mm512_setzero_ps(); HALF];
    let mut ty = tx;
    let mut tz = tx;
    let mut ax = tx;
    let mut ay = tx;
    let mut az = tx;
    for i in 0..HALF {
        tx[i] = ld!(t.x, i);
        ty[i] = ld!(t.y, i);
        tz[i] = ld!(t.z, i);
        ax[i] = ld!(acc.x, i);
        ay[i] = ld!(acc.y, i);
        az[i] = ld!(acc.z, i);
    }
    let s = _mm512_set1_ps;
    for c in cells {
        let (cx, cy, cz) = (s(c.c[0]), s(c.c[1]), s(c.c[2]));
        let (dx, dy, dz) = (s(c.d[0]), s(c.d[1]), s(c.d[2]));
        let (sxx, syy, szz) = (s(c.s[0]), s(c.s[1]), s(c.s[2]));
        let (sxy, sxz, syz) = (s(c.s[3]), s(c.s[4]), s(c.s[5]));
        let tr3 = s(3.0 * (c.s[0] + c.s[1] + c.s[2]));
        for i in 0..HALF {
            let rx = _mm512_sub_ps(tx[i], cx);
            let ry = _mm512_sub_ps(ty[i], cy);
            let rz = _mm512_sub_ps(tz[i], cz);
            let r2 = _mm512_fmadd_ps(rx, rx, _mm512_fmadd_ps(ry, ry, _mm512_mul_ps(rz, rz)));
            let y = rsqrt_nr(r2);
            let inv_r2 = _mm512_mul_ps(y, y);
            let inv_r5 = _mm512_mul_ps(_mm512_mul_ps(inv_r2, inv_r2), y);
            let dr = _mm512_fmadd_ps(dx, rx, _mm512_fmadd_ps(dy, ry, _mm512_mul_ps(dz, rz)));
            let srx = _mm512_fmadd_ps(sxx, rx, _mm512_fmadd_ps(sxy, ry, _mm512_mul_ps(sxz, rz)));
            let sry = _mm512_fmadd_ps(sxy, rx, _mm512_fmadd_ps(syy, ry, _mm512_mul_ps(syz, rz)));
            let srz = _mm512_fmadd_ps(sxz, rx, _mm512_fmadd_ps(syz, ry, _mm512_mul_ps(szz, rz)));
            let rsr = _mm512_fmadd_ps(rx, srx, _mm512_fmadd_ps(ry, sry, _mm512_mul_ps(rz, srz)));
            // a = 15 RSR/R² − 3 tr S + 3 D·R
            let a = _mm512_fmadd_ps(
                _mm512_mul_ps(s(15.0), rsr),
                inv_r2,
                _mm512_fmsub_ps(s(3.0), dr, tr3),
            );
            let six = s(6.0);
            let fx = _mm512_fmsub_ps(a, rx, _mm512_fmadd_ps(six, srx, _mm512_mul_ps(r2, dx)));
            let fy = _mm512_fmsub_ps(a, ry, _mm512_fmadd_ps(six, sry, _mm512_mul_ps(r2, dy)));
            let fz = _mm512_fmsub_ps(a, rz, _mm512_fmadd_ps(six, srz, _mm512_mul_ps(r2, dz)));
            ax[i] = _mm512_fmadd_ps(inv_r5, fx, ax[i]);
            ay[i] = _mm512_fmadd_ps(inv_r5, fy, ay[i]);
            az[i] = _mm512_fmadd_ps(inv_r5, fz, az[i]);
        }
    }
    for i in 0..HALF {
        // SAFETY: as for the loads.
        unsafe {
            _mm512_storeu_ps(acc.x.as_mut_ptr().add(16 * i), ax[i]);
            _mm512_storeu_ps(acc.y.as_mut_ptr().add(16 * i), ay[i]);
            _mm512_storeu_ps(acc.z.as_mut_ptr().add(16 * i), az[i]);
        }
    }
}
