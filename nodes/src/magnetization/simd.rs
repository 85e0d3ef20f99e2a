//! AVX-512 and AVX2+FMA versions of the block loops of [`super::kernel`],
//! chosen once at run time by `crate::isa::isa_wide`. The portable loops need a square
//! root and a division per pair; here 1/r comes from a reciprocal square root
//! estimate and one Newton step: `rsqrt14` with AVX-512 (relative error ~1e-8
//! before rounding; about twice as fast as the portable loops on Intel),
//! `rsqrt` (12 bits) with AVX2, which leaves 2e-7 (see the test
//! `avx2_rsqrt_error_against_f64`), 1e-6 in 1/r⁵: far below the tree's
//! ~4e-4, and cheaper than a second step on AMD Zen 3, where these loops are
//! bound by the two FMA pipes. Both fold constant factors into per-source
//! or per-cell values. The AVX2 loops take one 8-lane group of targets at a
//! time over all sources (so that nothing spills in 16 registers); the
//! AVX-512 loops hold a whole block (two 16-lane groups) in their 32. Every lane does the
//! same arithmetic in the same order, so results are still independent of the
//! thread count.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;

use super::kernel::{Acc, BLOCK, Multipole, Sources, TargetBlock};

const HALF: usize = BLOCK / 16;

/// Loads 16 floats from lane group `i` of a block array.
macro_rules! ld {
    ($a:expr, $i:expr) => {
        // SAFETY: block arrays hold BLOCK = 16·HALF floats and i < HALF.
        unsafe { _mm512_loadu_ps($a.as_ptr().add(16 * $i)) }
    };
}

/// u (3 − x u²) with u = `_mm512_rsqrt14_ps(x)`: *twice* 1/√x, to ~1e-8
/// relative (one Newton step on the 2⁻¹⁴ estimate), the factor 2 folded
/// into constants as in [`twice_rsqrt_avx2`].
#[inline]
#[target_feature(enable = "avx512f")]
fn twice_rsqrt_avx512(x: __m512) -> __m512 {
    let u = _mm512_rsqrt14_ps(x);
    let t = _mm512_fnmadd_ps(x, _mm512_mul_ps(u, u), _mm512_set1_ps(3.0));
    _mm512_mul_ps(u, t)
}

/// AVX-512 [`super::kernel::p2p`] (`NEAR`), [`super::kernel::p2p_far`]
/// (neither) and [`super::kernel::p2p_moved`] (`CHECK`): the arithmetic of
/// [`p2p_avx2`] on 16 lanes, with all of a block's targets (two
/// 16-lane groups) and sums in registers, so that each source is broadcast
/// once per block instead of once per 8 targets: what AVX-512's 32
/// registers buy even where its arithmetic runs at the AVX2 rate (AMD Zen
/// 4; see `crate::isa::isa_wide`). With `CHECK` the smoothed factor is
/// computed for a source only when one of its pairs with the block has come
/// within `h`.
///
/// Call only where AVX-512F is available (the caller checks).
#[target_feature(enable = "avx512f")]
pub fn p2p_avx512<const NEAR: bool, const CHECK: bool>(
    t: &TargetBlock,
    acc: &mut Acc,
    s: &Sources,
    lo: usize,
    hi: usize,
    h: f32,
) {
    let set = _mm512_set1_ps;
    // Polynomial coefficients of 32 B/3 in q, with the 1/h⁵ folded in (f64, then rounded).
    let hd = h as f64;
    let k = 32.0 / 3.0 / hd.powi(5);
    let (c0, c1, c2, c3) = (
        set((168.0 * k) as f32),
        set((-420.0 * k) as f32),
        set((360.0 * k) as f32),
        set((-105.0 * k) as f32),
    );
    let half_inv_h = set((0.5 / hd) as f32);
    let h2 = set(h * h);
    // Keeps rsqrt finite at r = 0 (the target itself): below f32 rounding of any other r².
    let tiny = set(1e-30);
    let third = set(1.0 / 3.0);
    let groups = t.len.div_ceil(16);
    let mut tx = [_mm512_setzero_ps(); HALF];
    let mut ty = tx;
    let mut tz = tx;
    let mut ax = tx;
    let mut ay = tx;
    let mut az = tx;
    for i in 0..groups {
        tx[i] = ld!(t.x, i);
        ty[i] = ld!(t.y, i);
        tz[i] = ld!(t.z, i);
    }
    let (sx, sy, sz) = (&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
    let (mx, my, mz) = (&s.mx[lo..hi], &s.my[lo..hi], &s.mz[lo..hi]);
    for k in 0..sx.len() {
        let (px, py, pz) = (set(sx[k]), set(sy[k]), set(sz[k]));
        let (qx, qy, qz) = (set(mx[k]), set(my[k]), set(mz[k]));
        let mut d = [[_mm512_setzero_ps(); 4]; HALF];
        let mut close = 0u16;
        for i in 0..groups {
            let dx = _mm512_sub_ps(tx[i], px);
            let dy = _mm512_sub_ps(ty[i], py);
            let dz = _mm512_sub_ps(tz[i], pz);
            let r2 = _mm512_fmadd_ps(dx, dx, _mm512_fmadd_ps(dy, dy, _mm512_mul_ps(dz, dz)));
            if CHECK {
                close |= _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, h2);
            }
            d[i] = [dx, dy, dz, r2];
        }
        let smooth = NEAR || CHECK && close != 0;
        for i in 0..groups {
            let [dx, dy, dz, r2] = d[i];
            let z = if smooth {
                twice_rsqrt_avx512(_mm512_add_ps(r2, tiny))
            } else {
                twice_rsqrt_avx512(r2)
            };
            let z2 = _mm512_mul_ps(z, z);
            let mut b = _mm512_mul_ps(_mm512_mul_ps(z2, z2), z);
            if smooth {
                let q = _mm512_mul_ps(_mm512_mul_ps(r2, z), half_inv_h);
                let near =
                    _mm512_fmadd_ps(q, _mm512_fmadd_ps(q, _mm512_fmadd_ps(q, c3, c2), c1), c0);
                // A blend, not arithmetic: the far factor is infinite at r = 0.
                b = _mm512_mask_blend_ps(_mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, h2), b, near);
            }
            let md = _mm512_fmadd_ps(qx, dx, _mm512_fmadd_ps(qy, dy, _mm512_mul_ps(qz, dz)));
            let t3 = _mm512_mul_ps(r2, third);
            ax[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dx, _mm512_mul_ps(t3, qx)), ax[i]);
            ay[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dy, _mm512_mul_ps(t3, qy)), ay[i]);
            az[i] = _mm512_fmadd_ps(b, _mm512_fmsub_ps(md, dz, _mm512_mul_ps(t3, qz)), az[i]);
        }
    }
    let f = set(3.0 / 32.0);
    for i in 0..groups {
        let (ox, oy, oz) = (ld!(acc.x, i), ld!(acc.y, i), ld!(acc.z, i));
        // SAFETY: as for the loads.
        unsafe {
            _mm512_storeu_ps(
                acc.x.as_mut_ptr().add(16 * i),
                _mm512_fmadd_ps(f, ax[i], ox),
            );
            _mm512_storeu_ps(
                acc.y.as_mut_ptr().add(16 * i),
                _mm512_fmadd_ps(f, ay[i], oy),
            );
            _mm512_storeu_ps(
                acc.z.as_mut_ptr().add(16 * i),
                _mm512_fmadd_ps(f, az[i], oz),
            );
        }
    }
}

/// With z = 2/R from the twice-rsqrt steps, 1/R² = z²/4 and 1/R⁵ = z⁵/32:
/// the powers of two and the constant factors of the M2P go into the
/// cell's moments, S' = (15/128) S, so that R·S'·R z² = (15 R·S·R/R²)/32,
/// D/32 and 3D/32; then f' = f/32 is linear in them and 4πH = z⁵ f'. As
/// (c, D/32, 3D/32, S' as xx yy zz xy xz yz, −3 tr S/32, 0).
fn folded(c: &Multipole) -> [f32; 17] {
    let f = 15.0 / 128.0;
    let k3 = 3.0 / 32.0;
    let tr = c.s[0] + c.s[1] + c.s[2];
    [
        c.c[0],
        c.c[1],
        c.c[2],
        c.d[0] / 32.0,
        c.d[1] / 32.0,
        c.d[2] / 32.0,
        c.d[0] * k3,
        c.d[1] * k3,
        c.d[2] * k3,
        c.s[0] * f,
        c.s[1] * f,
        c.s[2] * f,
        c.s[3] * f,
        c.s[4] * f,
        c.s[5] * f,
        -k3 * tr,
        0.0,
    ]
}

/// The factor of S'R in the folded M2P: 6 S R/32 = 1.6 S' R.
const SIX_FOLDED: f32 = 6.0 * 128.0 / (15.0 * 32.0);

/// AVX-512 [`super::kernel::m2p`]: the arithmetic of [`m2p_avx2`] (constant
/// factors folded into each cell's moments, 1/R from
/// [`twice_rsqrt_avx512`]) on 16 lanes, all of a block's targets and sums
/// in registers, so each cell is loaded once per block.
///
/// Call only where AVX-512F is available (the caller checks).
#[target_feature(enable = "avx512f")]
pub fn m2p(t: &TargetBlock, acc: &mut Acc, cells: &[Multipole]) {
    let s = _mm512_set1_ps;
    let six = s(SIX_FOLDED);
    let groups = t.len.div_ceil(16);
    let mut tx = [_mm512_setzero_ps(); HALF];
    let mut ty = tx;
    let mut tz = tx;
    let mut ax = tx;
    let mut ay = tx;
    let mut az = tx;
    for i in 0..groups {
        tx[i] = ld!(t.x, i);
        ty[i] = ld!(t.y, i);
        tz[i] = ld!(t.z, i);
        ax[i] = ld!(acc.x, i);
        ay[i] = ld!(acc.y, i);
        az[i] = ld!(acc.z, i);
    }
    for c in cells {
        let p = folded(c);
        let (cx, cy, cz) = (s(p[0]), s(p[1]), s(p[2]));
        let (d32x, d32y, d32z) = (s(p[3]), s(p[4]), s(p[5]));
        let (d3x, d3y, d3z) = (s(p[6]), s(p[7]), s(p[8]));
        let (sxx, syy, szz) = (s(p[9]), s(p[10]), s(p[11]));
        let (sxy, sxz, syz) = (s(p[12]), s(p[13]), s(p[14]));
        let tr = s(p[15]);
        for i in 0..groups {
            let rx = _mm512_sub_ps(tx[i], cx);
            let ry = _mm512_sub_ps(ty[i], cy);
            let rz = _mm512_sub_ps(tz[i], cz);
            let r2 = _mm512_fmadd_ps(rx, rx, _mm512_fmadd_ps(ry, ry, _mm512_mul_ps(rz, rz)));
            let z = twice_rsqrt_avx512(r2);
            let z2 = _mm512_mul_ps(z, z);
            let z5 = _mm512_mul_ps(_mm512_mul_ps(z2, z2), z);
            // 3 D·R/32 − 3 tr S/32
            let dr = _mm512_fmadd_ps(
                d3x,
                rx,
                _mm512_fmadd_ps(d3y, ry, _mm512_fmadd_ps(d3z, rz, tr)),
            );
            let srx = _mm512_fmadd_ps(sxx, rx, _mm512_fmadd_ps(sxy, ry, _mm512_mul_ps(sxz, rz)));
            let sry = _mm512_fmadd_ps(sxy, rx, _mm512_fmadd_ps(syy, ry, _mm512_mul_ps(syz, rz)));
            let srz = _mm512_fmadd_ps(sxz, rx, _mm512_fmadd_ps(syz, ry, _mm512_mul_ps(szz, rz)));
            let rsr = _mm512_fmadd_ps(rx, srx, _mm512_fmadd_ps(ry, sry, _mm512_mul_ps(rz, srz)));
            // a/32 = (15 RSR/R² − 3 tr S + 3 D·R)/32
            let a = _mm512_fmadd_ps(rsr, z2, dr);
            let fx = _mm512_fmsub_ps(a, rx, _mm512_fmadd_ps(six, srx, _mm512_mul_ps(r2, d32x)));
            let fy = _mm512_fmsub_ps(a, ry, _mm512_fmadd_ps(six, sry, _mm512_mul_ps(r2, d32y)));
            let fz = _mm512_fmsub_ps(a, rz, _mm512_fmadd_ps(six, srz, _mm512_mul_ps(r2, d32z)));
            ax[i] = _mm512_fmadd_ps(z5, fx, ax[i]);
            ay[i] = _mm512_fmadd_ps(z5, fy, ay[i]);
            az[i] = _mm512_fmadd_ps(z5, fz, az[i]);
        }
    }
    for i in 0..groups {
        // SAFETY: as for the loads.
        unsafe {
            _mm512_storeu_ps(acc.x.as_mut_ptr().add(16 * i), ax[i]);
            _mm512_storeu_ps(acc.y.as_mut_ptr().add(16 * i), ay[i]);
            _mm512_storeu_ps(acc.z.as_mut_ptr().add(16 * i), az[i]);
        }
    }
}

/// Loads 8 floats from 8-lane group `i` of a block array.
macro_rules! ld8 {
    ($a:expr, $i:expr) => {
        // SAFETY: block arrays hold BLOCK floats and i < len.div_ceil(8) ≤ BLOCK / 8.
        unsafe { _mm256_loadu_ps($a.as_ptr().add(8 * $i)) }
    };
}

/// u (3 − x u²) with u = `_mm256_rsqrt_ps(x)`: *twice* 1/√x, to ~2e-7
/// relative (one Newton step on the 1.5·2⁻¹² estimate; the error is
/// 1.5 ε² and always makes the result small, see the test
/// `avx2_rsqrt_error_against_f64`). The factor 2 is left in because it costs
/// nothing: the callers fold the powers of two it brings into per-source or
/// per-cell constants (exactly, being powers of two), which saves the
/// multiply by 0.5 of the textbook step y (1.5 − 0.5 x y²).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn twice_rsqrt_avx2(x: __m256) -> __m256 {
    let u = _mm256_rsqrt_ps(x);
    let t = _mm256_fnmadd_ps(x, _mm256_mul_ps(u, u), _mm256_set1_ps(3.0));
    _mm256_mul_ps(u, t)
}

/// AVX2+FMA [`super::kernel::p2p`] (`NEAR`), [`super::kernel::p2p_far`]
/// (neither `NEAR` nor `CHECK`: every pair is at least `h` apart, so neither
/// the smoothed polynomial nor the select is computed) and
/// [`super::kernel::p2p_moved`] (`CHECK`: the pairs were at least `h` apart
/// when the tree was built, so the smoothed factor is computed only for the
/// 8 pairs where one has since come within `h`, a compare per 8 pairs).
///
/// Written for the FMA pipes, which bound it on AMD Zen 3 (the portable
/// loop's square root and division are slower there than this 1/r): with
/// z = 2/r from [`twice_rsqrt_avx2`], each call sums
/// (32 B/3)((m·d) d − (r²/3) m) and adds 3/32 of that to `acc`, where
/// 32 B/3 = z⁵ outside h and (32/3)(168 − 420q + 360q² − 105q³)/h⁵,
/// q = r² z/(2h), inside: 23 multiplies and FMAs per 8 pairs beyond h
/// (`NEAR` adds 5 and a compare and blend).
///
/// Call only where AVX2 and FMA are available (the caller checks).
#[target_feature(enable = "avx2,fma")]
pub fn p2p_avx2<const NEAR: bool, const CHECK: bool>(
    t: &TargetBlock,
    acc: &mut Acc,
    s: &Sources,
    lo: usize,
    hi: usize,
    h: f32,
) {
    let set = _mm256_set1_ps;
    // Polynomial coefficients of 32 B/3 in q, with the 1/h⁵ folded in (f64, then rounded).
    let hd = h as f64;
    let k = 32.0 / 3.0 / hd.powi(5);
    let (c0, c1, c2, c3) = (
        set((168.0 * k) as f32),
        set((-420.0 * k) as f32),
        set((360.0 * k) as f32),
        set((-105.0 * k) as f32),
    );
    let half_inv_h = set((0.5 / hd) as f32);
    let h2 = set(h * h);
    // Keeps rsqrt finite at r = 0 (the target itself): below f32 rounding of any other r².
    let tiny = set(1e-30);
    let third = set(1.0 / 3.0);
    let (sx, sy, sz) = (&s.x[lo..hi], &s.y[lo..hi], &s.z[lo..hi]);
    let (mx, my, mz) = (&s.mx[lo..hi], &s.my[lo..hi], &s.mz[lo..hi]);
    // One 8-lane group at a time over all sources: its targets, sums and the
    // pair's temporaries fit the 16 registers (all four groups at once spill
    // the sums to the stack every source). Each lane's sum runs over the
    // sources in order either way.
    for i in 0..t.len.div_ceil(8) {
        let (tx, ty, tz) = (ld8!(t.x, i), ld8!(t.y, i), ld8!(t.z, i));
        // Σ (32 B/3) w, w = (m·d) d − (r²/3) m; 4πH = (3/32) of it.
        let mut ax = _mm256_setzero_ps();
        let mut ay = ax;
        let mut az = ax;
        for k in 0..sx.len() {
            let dx = _mm256_sub_ps(tx, set(sx[k]));
            let dy = _mm256_sub_ps(ty, set(sy[k]));
            let dz = _mm256_sub_ps(tz, set(sz[k]));
            let r2 = _mm256_fmadd_ps(dx, dx, _mm256_fmadd_ps(dy, dy, _mm256_mul_ps(dz, dz)));
            // Beyond h at the tree's build, but a kept tree's particles have
            // moved since: a pair that came within h takes the smoothed factor.
            let smooth =
                NEAR || CHECK && _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(r2, h2)) != 0;
            let z = if smooth {
                twice_rsqrt_avx2(_mm256_add_ps(r2, tiny))
            } else {
                twice_rsqrt_avx2(r2)
            };
            let z2 = _mm256_mul_ps(z, z);
            let mut b = _mm256_mul_ps(_mm256_mul_ps(z2, z2), z);
            if smooth {
                let q = _mm256_mul_ps(_mm256_mul_ps(r2, z), half_inv_h);
                let near =
                    _mm256_fmadd_ps(q, _mm256_fmadd_ps(q, _mm256_fmadd_ps(q, c3, c2), c1), c0);
                // A blend, not arithmetic: the far factor is infinite at r = 0.
                b = _mm256_blendv_ps(b, near, _mm256_cmp_ps::<_CMP_LT_OQ>(r2, h2));
            }
            let (qx, qy, qz) = (set(mx[k]), set(my[k]), set(mz[k]));
            let md = _mm256_fmadd_ps(qx, dx, _mm256_fmadd_ps(qy, dy, _mm256_mul_ps(qz, dz)));
            let t3 = _mm256_mul_ps(r2, third);
            ax = _mm256_fmadd_ps(b, _mm256_fmsub_ps(md, dx, _mm256_mul_ps(t3, qx)), ax);
            ay = _mm256_fmadd_ps(b, _mm256_fmsub_ps(md, dy, _mm256_mul_ps(t3, qy)), ay);
            az = _mm256_fmadd_ps(b, _mm256_fmsub_ps(md, dz, _mm256_mul_ps(t3, qz)), az);
        }
        let f = set(3.0 / 32.0);
        let (ox, oy, oz) = (ld8!(acc.x, i), ld8!(acc.y, i), ld8!(acc.z, i));
        // SAFETY: as for the loads.
        unsafe {
            _mm256_storeu_ps(acc.x.as_mut_ptr().add(8 * i), _mm256_fmadd_ps(f, ax, ox));
            _mm256_storeu_ps(acc.y.as_mut_ptr().add(8 * i), _mm256_fmadd_ps(f, ay, oy));
            _mm256_storeu_ps(acc.z.as_mut_ptr().add(8 * i), _mm256_fmadd_ps(f, az, oz));
        }
    }
}

/// AVX2+FMA [`super::kernel::m2p`]: [`m2p`] on 8 lanes, the same operations
/// in the same order per lane (only the 1/r refinement differs).
///
/// Call only where AVX2 and FMA are available (the caller checks).
#[target_feature(enable = "avx2,fma")]
pub fn m2p_avx2(t: &TargetBlock, acc: &mut Acc, cells: &[Multipole]) {
    /// Cells prepared per chunk (on the stack, 4.4 KB).
    const CHUNK: usize = 64;
    let s = _mm256_set1_ps;
    let six = s(SIX_FOLDED);
    let mut prep = [[0.0f32; 17]; CHUNK];
    for chunk in cells.chunks(CHUNK) {
        // The cells' moments with the constant factors folded in.
        for (p, c) in prep.iter_mut().zip(chunk) {
            *p = folded(c);
        }
        // One 8-lane group at a time over the chunk, so that its targets and
        // sums stay in registers; each lane still sums the cells in order.
        for i in 0..t.len.div_ceil(8) {
            let (tx, ty, tz) = (ld8!(t.x, i), ld8!(t.y, i), ld8!(t.z, i));
            let (mut ax, mut ay, mut az) = (ld8!(acc.x, i), ld8!(acc.y, i), ld8!(acc.z, i));
            for p in &prep[..chunk.len()] {
                let rx = _mm256_sub_ps(tx, s(p[0]));
                let ry = _mm256_sub_ps(ty, s(p[1]));
                let rz = _mm256_sub_ps(tz, s(p[2]));
                let r2 = _mm256_fmadd_ps(rx, rx, _mm256_fmadd_ps(ry, ry, _mm256_mul_ps(rz, rz)));
                let z = twice_rsqrt_avx2(r2);
                let z2 = _mm256_mul_ps(z, z);
                let z5 = _mm256_mul_ps(_mm256_mul_ps(z2, z2), z);
                // 3 D·R/32 − 3 tr S/32
                let dr = _mm256_fmadd_ps(
                    s(p[6]),
                    rx,
                    _mm256_fmadd_ps(s(p[7]), ry, _mm256_fmadd_ps(s(p[8]), rz, s(p[15]))),
                );
                let (sxx, syy, szz) = (s(p[9]), s(p[10]), s(p[11]));
                let (sxy, sxz, syz) = (s(p[12]), s(p[13]), s(p[14]));
                let srx =
                    _mm256_fmadd_ps(sxx, rx, _mm256_fmadd_ps(sxy, ry, _mm256_mul_ps(sxz, rz)));
                let sry =
                    _mm256_fmadd_ps(sxy, rx, _mm256_fmadd_ps(syy, ry, _mm256_mul_ps(syz, rz)));
                let srz =
                    _mm256_fmadd_ps(sxz, rx, _mm256_fmadd_ps(syz, ry, _mm256_mul_ps(szz, rz)));
                let rsr =
                    _mm256_fmadd_ps(rx, srx, _mm256_fmadd_ps(ry, sry, _mm256_mul_ps(rz, srz)));
                // a/32 = (15 RSR/R² − 3 tr S + 3 D·R)/32
                let a = _mm256_fmadd_ps(rsr, z2, dr);
                let fx =
                    _mm256_fmsub_ps(a, rx, _mm256_fmadd_ps(six, srx, _mm256_mul_ps(r2, s(p[3]))));
                let fy =
                    _mm256_fmsub_ps(a, ry, _mm256_fmadd_ps(six, sry, _mm256_mul_ps(r2, s(p[4]))));
                let fz =
                    _mm256_fmsub_ps(a, rz, _mm256_fmadd_ps(six, srz, _mm256_mul_ps(r2, s(p[5]))));
                ax = _mm256_fmadd_ps(z5, fx, ax);
                ay = _mm256_fmadd_ps(z5, fy, ay);
                az = _mm256_fmadd_ps(z5, fz, az);
            }
            // SAFETY: as for the loads.
            unsafe {
                _mm256_storeu_ps(acc.x.as_mut_ptr().add(8 * i), ax);
                _mm256_storeu_ps(acc.y.as_mut_ptr().add(8 * i), ay);
                _mm256_storeu_ps(acc.z.as_mut_ptr().add(8 * i), az);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::magnetization::kernel::{m2p_portable, p2p_portable};

    fn has_avx2_fma() -> bool {
        let ok = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        if !ok {
            eprintln!("skipped: this CPU has no AVX2+FMA");
        }
        ok
    }

    /// Deterministic pseudo-random numbers in [0, 1) (SplitMix64).
    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut next = crate::testutil::splitmix64(seed);
        move || (next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Largest relative error of `f` against 1/√x in f64 over every f32 in
    /// [1, 4) (the estimate depends on the mantissa and the exponent's
    /// parity only) and over powers of ten from 1e-30 to 1e30.
    fn max_rsqrt_error(f: impl Fn(__m256) -> __m256) -> f64 {
        let mut xs: Vec<f32> = (1.0f32.to_bits()..4.0f32.to_bits())
            .map(f32::from_bits)
            .collect();
        xs.extend((-30..=30).map(|e| 10f32.powi(e)));
        xs.extend((-30..=30).map(|e| 3.7 * 10f32.powi(e)));
        while !xs.len().is_multiple_of(8) {
            xs.push(2.0);
        }
        let mut worst = 0.0f64;
        for c in xs.chunks_exact(8) {
            let mut y = [0.0f32; 8];
            // SAFETY: `c` and `y` hold 8 floats each.
            unsafe { _mm256_storeu_ps(y.as_mut_ptr(), f(_mm256_loadu_ps(c.as_ptr()))) };
            for (x, y) in c.iter().zip(y) {
                let want = 1.0 / (*x as f64).sqrt();
                worst = worst.max((y as f64 / want - 1.0).abs());
            }
        }
        worst
    }

    #[test]
    fn avx2_rsqrt_error_against_f64() {
        if !has_avx2_fma() {
            return;
        }
        // SAFETY (both closures): the CPU has AVX2 and FMA (checked above).
        let raw = max_rsqrt_error(|x| unsafe { _mm256_rsqrt_ps(x) });
        let one =
            max_rsqrt_error(|x| unsafe { _mm256_mul_ps(_mm256_set1_ps(0.5), twice_rsqrt_avx2(x)) });
        eprintln!("rsqrt relative error: estimate {raw:.2e}, one Newton step {one:.2e}");
        assert!(raw < 1.5 / 4096.0, "{raw}");
        // 1.5 ε² for the estimate's ε = 1.5·2⁻¹² is 2.0e-7, plus f32 rounding;
        // the tree's own error is ~4e-4.
        assert!(one < 2.6e-7, "{one}");
    }

    /// Lane `j` of the vector sums `got` against the f64 field `want` and
    /// the portable loop's `portable`, each within `tol` of `scale` (the
    /// sum of the terms' magnitudes); returns the worst error against f64.
    fn check_lane(
        got: &Acc,
        portable: &Acc,
        j: usize,
        want: [f64; 3],
        scale: f64,
        tol: f64,
    ) -> f64 {
        let g = [got.x[j], got.y[j], got.z[j]];
        let p = [portable.x[j], portable.y[j], portable.z[j]];
        let mut worst = 0.0f64;
        for a in 0..3 {
            assert!(g[a].is_finite(), "lane {j}");
            let e = (g[a] as f64 - want[a]).abs() / scale;
            worst = worst.max(e);
            assert!(e < tol, "lane {j} axis {a}: {} vs f64 {}", g[a], want[a]);
            let ep = (g[a] - p[a]).abs() as f64 / scale;
            assert!(ep < tol, "lane {j} axis {a}: {} vs portable {}", g[a], p[a]);
        }
        worst
    }

    /// Field ·4π of `s` at (x, y, z) in f64, with the kernel of
    /// [`super::super::kernel`], and the sum of the terms' magnitudes (the
    /// scale of f32 rounding, since near terms cancel).
    fn p2p_f64(s: &Sources, x: [f64; 3], h: f64) -> ([f64; 3], f64) {
        let mut f = [0.0; 3];
        let mut scale = 0.0;
        for k in 0..s.x.len() {
            let d = [
                x[0] - s.x[k] as f64,
                x[1] - s.y[k] as f64,
                x[2] - s.z[k] as f64,
            ];
            let m = [s.mx[k] as f64, s.my[k] as f64, s.mz[k] as f64];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let r = r2.sqrt();
            let b = if r < h {
                let q = r / h;
                (168.0 + q * (-420.0 + q * (360.0 - 105.0 * q))) / h.powi(5)
            } else {
                3.0 / (r2 * r2 * r)
            };
            let md = m[0] * d[0] + m[1] * d[1] + m[2] * d[2];
            let mut t = 0.0;
            for a in 0..3 {
                let v = b * (md * d[a] - r2 / 3.0 * m[a]);
                f[a] += v;
                t += v * v;
            }
            scale += t.sqrt();
        }
        (f, scale)
    }

    /// A P2P loop: (targets, sums, sources, lo, hi, h).
    type P2p<'a> = &'a dyn Fn(&TargetBlock, &mut Acc, &Sources, usize, usize, f32);

    #[test]
    fn avx2_p2p_matches_f64_and_portable_near_and_far() {
        if !has_avx2_fma() {
            return;
        }
        // SAFETY (all three): the CPU has AVX2 and FMA (checked above).
        check_p2p_loops(
            &|t, a, s, lo, hi, h| unsafe { p2p_avx2::<true, false>(t, a, s, lo, hi, h) },
            &|t, a, s, lo, hi, h| unsafe { p2p_avx2::<false, false>(t, a, s, lo, hi, h) },
            &|t, a, s, lo, hi, h| unsafe { p2p_avx2::<false, true>(t, a, s, lo, hi, h) },
        );
    }

    #[test]
    fn avx512_p2p_matches_f64_and_portable_near_and_far() {
        if !is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: this CPU has no AVX-512F");
            return;
        }
        // SAFETY (all three): the CPU has AVX-512F (checked above).
        check_p2p_loops(
            &|t, a, s, lo, hi, h| unsafe { p2p_avx512::<true, false>(t, a, s, lo, hi, h) },
            &|t, a, s, lo, hi, h| unsafe { p2p_avx512::<false, false>(t, a, s, lo, hi, h) },
            &|t, a, s, lo, hi, h| unsafe { p2p_avx512::<false, true>(t, a, s, lo, hi, h) },
        );
    }

    /// The near, far and moved-tree loops `near`, `far` and `moved` of one
    /// instruction set against f64 sums and the portable loop: near and far
    /// pairs, sources split over two calls as the tree makes them, and the
    /// moved-tree loop equal to the near loop where pairs came within h.
    fn check_p2p_loops(near_loop: P2p<'_>, far_loop: P2p<'_>, moved_loop: P2p<'_>) {
        let mut r = rng(7);
        let h = 1.5e-3;
        // Sources in an 8 mm cube (a few with the target positions, r = 0),
        // targets in its central 4 mm: pairs from 0 to ~5 h apart, about 3 %
        // of them inside h; plus far sources 5–10 cm away.
        let mut s = Sources::default();
        let mut rnd = |a: f64| (r() - 0.5) * a;
        let tx: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let ty: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let tz: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        for k in 0..300 {
            let p = if k % 50 == 0 {
                let j = k / 50;
                glam::Vec3::new(tx[j], ty[j], tz[j])
            } else if k % 10 == 0 {
                let d = glam::DVec3::new(rnd(1.0), rnd(1.0), rnd(1.0)).normalize();
                (d * (0.05 + 0.1 * rnd(1.0).abs())).as_vec3()
            } else {
                glam::DVec3::new(rnd(8e-3), rnd(8e-3), rnd(8e-3)).as_vec3()
            };
            let m = glam::DVec3::new(rnd(2e-9), rnd(2e-9), 1e-9 + rnd(2e-9)).as_vec3();
            s.push(p, m);
        }
        let t = TargetBlock::load(&tx, &ty, &tz);
        let mut got = Acc::default();
        // Two calls over halves of the sources, as the tree makes them.
        near_loop(&t, &mut got, &s, 0, 137, h as f32);
        near_loop(&t, &mut got, &s, 137, 300, h as f32);
        let mut portable = Acc::default();
        p2p_portable(&t, &mut portable, &s, 0, 137, h as f32);
        p2p_portable(&t, &mut portable, &s, 137, 300, h as f32);
        let (mut near, mut worst) = (0, 0.0f64);
        for j in 0..BLOCK {
            let x = [tx[j] as f64, ty[j] as f64, tz[j] as f64];
            near += (0..300)
                .filter(|&k| {
                    let d = glam::Vec3::new(tx[j] - s.x[k], ty[j] - s.y[k], tz[j] - s.z[k]);
                    d.length() < h as f32
                })
                .count();
            let (want, scale) = p2p_f64(&s, x, h);
            // f32 rounding of ~300 terms of ~30 operations each, and
            // 5 × 2e-7 from 1/r⁵ (one Newton step).
            let e = check_lane(&got, &portable, j, want, scale, 2e-6);
            worst = worst.max(e);
        }
        eprintln!(
            "p2p: {near} near pairs of {}, error / Σ|term| {worst:.1e}",
            300 * BLOCK
        );
        assert!(near > 100, "{near} pairs inside h");
        // The far-only loop on the far sources (all ≥ 5 cm > h away).
        let mut far = Sources::default();
        for k in (0..300).filter(|k| k % 10 == 0 && k % 50 != 0) {
            far.push(
                glam::Vec3::new(s.x[k], s.y[k], s.z[k]),
                glam::Vec3::new(s.mx[k], s.my[k], s.mz[k]),
            );
        }
        let mut got = Acc::default();
        far_loop(&t, &mut got, &far, 0, far.x.len(), h as f32);
        for j in 0..BLOCK {
            let (want, scale) = p2p_f64(&far, [tx[j] as f64, ty[j] as f64, tz[j] as f64], h);
            let g = [got.x[j], got.y[j], got.z[j]];
            for a in 0..3 {
                // 5 × 2e-7 from 1/r⁵ (one Newton step), plus rounding.
                let e = (g[a] as f64 - want[a]).abs() / scale;
                assert!(
                    e < 2e-6,
                    "far lane {j} axis {a}: {} vs f64 {}",
                    g[a],
                    want[a]
                );
            }
        }
        // Pairs that came within h (a kept tree's moved particles) take the
        // smoothed factor in the moved tree's loop: the same sums as `p2p`.
        let (mut all_far, mut all_near) = (Acc::default(), Acc::default());
        moved_loop(&t, &mut all_far, &s, 0, s.x.len(), h as f32);
        near_loop(&t, &mut all_near, &s, 0, s.x.len(), h as f32);
        for j in 0..BLOCK {
            let (f, n) = (
                [all_far.x[j], all_far.y[j], all_far.z[j]],
                [all_near.x[j], all_near.y[j], all_near.z[j]],
            );
            assert_eq!(f, n, "lane {j}: moved-tree loop {f:?} vs near loop {n:?}");
        }
    }

    #[test]
    fn avx2_m2p_matches_f64_and_portable() {
        if !has_avx2_fma() {
            return;
        }
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        check_m2p_loop(&|t, a, c| unsafe { m2p_avx2(t, a, c) });
    }

    #[test]
    fn avx512_m2p_matches_f64_and_portable() {
        if !is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: this CPU has no AVX-512F");
            return;
        }
        // SAFETY: the CPU has AVX-512F (checked above).
        check_m2p_loop(&|t, a, c| unsafe { m2p(t, a, c) });
    }

    /// An M2P loop against f64 sums and the portable loop.
    fn check_m2p_loop(m2p_loop: &dyn Fn(&TargetBlock, &mut Acc, &[Multipole])) {
        let mut r = rng(11);
        let mut rnd = |a: f64| (r() - 0.5) * a;
        let tx: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let ty: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let tz: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        // Cells 1–5 cm away with dipoles ~1e-6 A·m² and first moments of
        // cells ~4 mm across.
        let cells: Vec<Multipole> = (0..200)
            .map(|_| {
                let d = glam::DVec3::new(rnd(1.0), rnd(1.0), rnd(1.0)).normalize();
                let c = d * (0.01 + 0.04 * rnd(1.0).abs());
                let mut m = Multipole {
                    c: c.as_vec3().to_array(),
                    ..Default::default()
                };
                m.d = [
                    rnd(2e-6) as f32,
                    rnd(2e-6) as f32,
                    (1e-6 + rnd(2e-6)) as f32,
                ];
                m.s = [(); 6].map(|_| rnd(4e-9) as f32);
                m
            })
            .collect();
        let t = TargetBlock::load(&tx, &ty, &tz);
        let mut got = Acc::default();
        m2p_loop(&t, &mut got, &cells);
        let mut portable = Acc::default();
        m2p_portable(&t, &mut portable, &cells);
        let mut worst = 0.0f64;
        for j in 0..BLOCK {
            let x = glam::DVec3::new(tx[j] as f64, ty[j] as f64, tz[j] as f64);
            let (mut want, mut scale) = (glam::DVec3::ZERO, 0.0);
            for c in &cells {
                let r = x - glam::Vec3::from(c.c).as_dvec3();
                let d = glam::Vec3::from(c.d).as_dvec3();
                let [sxx, syy, szz, sxy, sxz, syz] = c.s.map(|v| v as f64);
                let sr = glam::DVec3::new(
                    sxx * r.x + sxy * r.y + sxz * r.z,
                    sxy * r.x + syy * r.y + syz * r.z,
                    sxz * r.x + syz * r.y + szz * r.z,
                );
                let (r2, tr) = (r.length_squared(), sxx + syy + szz);
                let inv_r5 = r2.powf(-2.5);
                // [3(D·R)R − R²D]/R⁵ + [15(R·S·R)R/R² − 6SR − 3 tr(S) R]/R⁵
                let a = 15.0 * r.dot(sr) / r2 - 3.0 * tr + 3.0 * d.dot(r);
                want += inv_r5 * (a * r - 6.0 * sr - r2 * d);
                scale += inv_r5
                    * ((15.0 * r.dot(sr).abs() / r2 + 3.0 * tr.abs() + 3.0 * d.dot(r).abs())
                        * r.length()
                        + 6.0 * sr.length()
                        + r2 * d.length());
            }
            worst = worst.max(check_lane(&got, &portable, j, want.to_array(), scale, 5e-7));
        }
        eprintln!("m2p: error / Σ|term| {worst:.1e}");
    }

    #[test]
    fn part_filled_blocks_sum_their_targets_as_a_full_block_does() {
        if !has_avx2_fma() {
            return;
        }
        let mut r = rng(5);
        let mut rnd = |a: f64| (r() - 0.5) * a;
        let tx: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let ty: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let tz: Vec<f32> = (0..BLOCK).map(|_| rnd(4e-3) as f32).collect();
        let mut s = Sources::default();
        for _ in 0..200 {
            let p = glam::DVec3::new(rnd(8e-3), rnd(8e-3), rnd(8e-3)).as_vec3();
            s.push(
                p,
                glam::DVec3::new(rnd(2e-9), rnd(2e-9), rnd(2e-9)).as_vec3(),
            );
        }
        let cells: Vec<Multipole> = (0..50)
            .map(|k| Multipole {
                c: [0.02 + k as f32 * 1e-3, rnd(1e-2) as f32, rnd(1e-2) as f32],
                d: [(); 3].map(|_| rnd(2e-6) as f32),
                s: [(); 6].map(|_| rnd(4e-9) as f32),
            })
            .collect();
        let sums = |len: usize| {
            let t = TargetBlock::load(&tx[..len], &ty[..len], &tz[..len]);
            let (mut a, mut p) = (Acc::default(), Acc::default());
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            unsafe {
                p2p_avx2::<true, false>(&t, &mut a, &s, 0, 120, 1.5e-3);
                p2p_avx2::<false, false>(&t, &mut a, &s, 120, 200, 1e-6);
                m2p_avx2(&t, &mut a, &cells);
            }
            p2p_portable(&t, &mut p, &s, 0, 120, 1.5e-3);
            m2p_portable(&t, &mut p, &cells);
            (a, p)
        };
        let (full, full_portable) = sums(BLOCK);
        for len in [1, 7, 8, 9, 17, 31] {
            let (part, part_portable) = sums(len);
            for j in 0..len {
                for (got, want) in [
                    (part.x[j], full.x[j]),
                    (part.y[j], full.y[j]),
                    (part.z[j], full.z[j]),
                    (part_portable.x[j], full_portable.x[j]),
                    (part_portable.z[j], full_portable.z[j]),
                ] {
                    assert_eq!(got.to_bits(), want.to_bits(), "len {len}, lane {j}");
                }
            }
        }
    }
}
