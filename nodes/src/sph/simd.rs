//! Vector versions of the hot pair loops (neighbour-list build, the
//! density-rate, pressure and viscosity passes) for AVX-512 (16 lanes) and
//! AVX2 (8 lanes, with FMA and F16C), selected at run time with [`isa`] (`crate::isa`)
//! and reached through the [`Lanes`] trait, so each chunk loop is written
//! once and compiled per instruction set; the scalar loops in `neighbors`
//! and `pressure` are the reference and the fallback. Each particle's sum
//! runs over its list in blocks of the lane width and is reduced in a fixed
//! lane order, so results do not depend on the number of threads (they
//! differ between instruction sets, and from the scalar path, in the last
//! bits, as any reordered float sum does).

use glam::Vec3;
use half::f16;

use super::neighbors::Pairs;

pub use crate::isa::{Isa, isa};

/// Candidates within the support radius of one particle, compacted as
/// struct of arrays: offsets d = x_i − x_j and their indices (which also
/// go straight to the neighbour list; the AVX2 kernel sums read them for
/// the warm start). Buffers keep 16 slots of slack for full-width stores.
#[derive(Default)]
pub struct Hits {
    pub dx: Vec<f32>,
    pub dy: Vec<f32>,
    pub dz: Vec<f32>,
    pub id: Vec<u32>,
}

impl Hits {
    /// Makes room for `n` hits (plus the slack).
    pub fn reserve(&mut self, n: usize) {
        let n = n + 16;
        for v in [&mut self.dx, &mut self.dy, &mut self.dz] {
            if v.len() < n {
                v.resize(n, 0.0);
            }
        }
        if self.id.len() < n {
            self.id.resize(n, 0);
        }
    }
}

/// Where [`select`] appends the indices of its hits: nowhere, whole, or as
/// 16-bit offsets from a base written over a list's [`Chunk::PAD`] zeros
/// (which it restores after them; see `Chunk::nbr16`).
///
/// [`Chunk::PAD`]: super::neighbors::Chunk::PAD
pub enum IndexOut<'a> {
    None,
    Wide(&'a mut Vec<u32>),
    Narrow(&'a mut Vec<u16>, u32),
}

/// Kernel constants of the cubic spline as the vector loops need them.
#[derive(Clone, Copy)]
pub struct SplineConsts {
    /// 1/h, 1/m.
    pub inv_h: f32,
    /// 8/(π h³) × V: the kernel prefactor times the neighbour volume, 1.
    pub kv: f32,
    /// 48/(π h⁴) × V: the gradient prefactor times the volume, 1/m.
    pub lv: f32,
    /// r below which 1/r is taken as 0 (coincident particles), m.
    pub r_min: f32,
    /// The viscosity's ε h², m² (see `Chunk::cv`).
    pub eps: f32,
}

/// Coefficients of the full non-pressure pass (viscosity with surface
/// tension and/or XSPH, `forces::integrate_forces`) as its vector loop
/// needs them.
#[derive(Clone, Copy)]
pub struct TensionConsts {
    /// Viscosity prefactor 2(d + 2)ν, m²/s.
    pub visc: f32,
    /// Akinci cohesion coefficient γ (0: no surface tension), m⁴/(kg·s²).
    pub gamma: f32,
    /// Whether XSPH is on (its sum is found only then).
    pub xsph: bool,
    /// Support radius h and 1/h, m and 1/m.
    pub h: f32,
    pub inv_h: f32,
    /// The cubic spline's 8/(π h³), 1/m³.
    pub w_k: f32,
    /// The cohesion kernel's 32/(π h⁹) and h⁶/64 (`kernel::Cohesion`).
    pub c_k: f32,
    pub c_c: f32,
    /// Particle mass ρ0 V, kg.
    pub mass: f32,
}

/// The vector loops of one instruction set ([`Avx512`], [`Avx2`]), so the
/// chunk loops that call them are written once and compiled per set inside
/// a `#[target_feature]` function of that set (where these inline). The
/// pass sums also have a [`Scalar`] version, the reference loops.
///
/// # Safety
/// Every method needs the CPU to run the implementor's instruction set
/// (see [`isa`]), besides what each method states.
pub trait Lanes {
    /// Whether these are vector loops (the list build has its own scalar path).
    const VECTOR: bool;

    /// Compacts into `hits` the candidates (SoA `xs`, `ys`, `zs`, `ids`)
    /// closer than √h2 to `p`, except the one whose index is `own`
    /// (u32::MAX: none), and appends their indices to `idx_out`. Returns the
    /// number of hits, in candidate order.
    ///
    /// # Safety
    /// `hits` must hold `xs.len() + 16` slots.
    #[allow(clippy::too_many_arguments)]
    unsafe fn select(
        xs: &[f32],
        ys: &[f32],
        zs: &[f32],
        ids: &[u32],
        p: Vec3,
        own: u32,
        h2: f32,
        hits: &mut Hits,
        idx_out: IndexOut<'_>,
    ) -> usize;

    /// Keeps (in place, in order) the candidates closer than √h2 to the box
    /// `lo..hi` (see the AVX-512 `cull_to_box`).
    ///
    /// # Safety
    /// Each vector must have 16 slots of spare capacity.
    unsafe fn cull_to_box(
        x: &mut Vec<f32>,
        y: &mut Vec<f32>,
        z: &mut Vec<f32>,
        idx: &mut Vec<u32>,
        lo: Vec3,
        hi: Vec3,
        h2: f32,
    );

    /// Replaces `dst` and `idx` by the points `runs` of `src` and their
    /// indices. Returns their number.
    ///
    /// # Safety
    /// Each array of `src` must hold 32 readable elements past every run.
    unsafe fn gather_runs(
        src: [&[f32]; 3],
        runs: &[(u32, u32)],
        dst: [&mut Vec<f32>; 3],
        idx: &mut Vec<u32>,
    ) -> usize;

    /// Kernel sums over the first `m` hits: (Σ V W, Σ V ∇W, Σ |V ∇W|²,
    /// and with `warm` = (k, k_i) perhaps Σ (k_i + k_j) V ∇W: `None` where
    /// this set leaves the warm start to `pressure_sum` over the finished
    /// list), and if `STORE` each hit's V ∇W_ij and c_ij appended to `out`.
    ///
    /// # Safety
    /// `hits` must hold `m + 16` slots; `out` is `Some` if `STORE`; with
    /// `warm`, the hits' indices lie inside its k.
    unsafe fn kernel_sums<const STORE: bool>(
        hits: &Hits,
        m: usize,
        c: SplineConsts,
        out: Option<[&mut Vec<f16>; 4]>,
        warm: Option<(&[f32], f32)>,
    ) -> (f32, Vec3, f32, Option<Vec3>);

    /// Σ_j (v_i − v_j)·V_j ∇W_ij over one particle's list, 1/s.
    ///
    /// # Safety
    /// Every index of the list lies inside `v`.
    unsafe fn density_rate(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32;

    /// Σ_j (k_i + k_j) V_j ∇W_ij over one particle's list, m/s².
    ///
    /// # Safety
    /// Every index of the list lies inside `kk`.
    unsafe fn pressure_sum(p: Pairs<'_>, kk: &[f32], ki: f32) -> Vec3;

    /// The viscosity, pressure (if `kk` is not empty) and density-rate sums
    /// of `forces::integrate_forces`' vector loop (see the AVX-512 one).
    ///
    /// # Safety
    /// Every index of the list lies inside `v` and `kk` (unless empty).
    unsafe fn viscosity_sum(
        p: Pairs<'_>,
        v: &[Vec3],
        kk: &[f32],
        vi: Vec3,
        ki: f32,
    ) -> (Vec3, Vec3, f32);
}

/// The AVX-512 loops (16 lanes).
pub struct Avx512;
/// The AVX2 loops (8 lanes, with FMA, F16C and POPCNT).
pub struct Avx2;
/// The scalar reference loops: the pass sums only (the list build and the
/// viscosity pass have their own scalar paths).
pub struct Scalar;

impl Lanes for Scalar {
    const VECTOR: bool = false;
    unsafe fn select(
        _: &[f32],
        _: &[f32],
        _: &[f32],
        _: &[u32],
        _: Vec3,
        _: u32,
        _: f32,
        _: &mut Hits,
        _: IndexOut<'_>,
    ) -> usize {
        unreachable!("the scalar list build filters on its own")
    }
    unsafe fn cull_to_box(
        _: &mut Vec<f32>,
        _: &mut Vec<f32>,
        _: &mut Vec<f32>,
        _: &mut Vec<u32>,
        _: Vec3,
        _: Vec3,
        _: f32,
    ) {
        unreachable!("the scalar list build does not cull")
    }
    unsafe fn gather_runs(
        _: [&[f32]; 3],
        _: &[(u32, u32)],
        _: [&mut Vec<f32>; 3],
        _: &mut Vec<u32>,
    ) -> usize {
        unreachable!("the scalar list build gathers on its own")
    }
    unsafe fn kernel_sums<const STORE: bool>(
        _: &Hits,
        _: usize,
        _: SplineConsts,
        _: Option<[&mut Vec<f16>; 4]>,
        _: Option<(&[f32], f32)>,
    ) -> (f32, Vec3, f32, Option<Vec3>) {
        unreachable!("the scalar list build sums on its own")
    }
    #[inline(always)]
    unsafe fn density_rate(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
        let mut d = 0.0;
        for n in 0..p.len() {
            let (j, g) = p.get(n);
            d += (vi - v[j]).dot(g);
        }
        d
    }
    #[inline(always)]
    unsafe fn pressure_sum(p: Pairs<'_>, kk: &[f32], ki: f32) -> Vec3 {
        let mut a = Vec3::ZERO;
        for n in 0..p.len() {
            let (j, g) = p.get(n);
            a += g * (ki + kk[j]);
        }
        a
    }
    unsafe fn viscosity_sum(
        _: Pairs<'_>,
        _: &[Vec3],
        _: &[f32],
        _: Vec3,
        _: f32,
    ) -> (Vec3, Vec3, f32) {
        unreachable!("the scalar viscosity pass has its own loop")
    }
}

/// Forwards the [`Lanes`] methods to a module's functions of the same names.
#[cfg(target_arch = "x86_64")]
macro_rules! forward_lanes {
    ($t:ty, $m:ident) => {
        impl Lanes for $t {
            const VECTOR: bool = true;
            #[inline(always)]
            unsafe fn select(
                xs: &[f32],
                ys: &[f32],
                zs: &[f32],
                ids: &[u32],
                p: Vec3,
                own: u32,
                h2: f32,
                hits: &mut Hits,
                idx_out: IndexOut<'_>,
            ) -> usize {
                // SAFETY: forwarded from the caller.
                unsafe { $m::select(xs, ys, zs, ids, p, own, h2, hits, idx_out) }
            }
            #[inline(always)]
            unsafe fn cull_to_box(
                x: &mut Vec<f32>,
                y: &mut Vec<f32>,
                z: &mut Vec<f32>,
                idx: &mut Vec<u32>,
                lo: Vec3,
                hi: Vec3,
                h2: f32,
            ) {
                // SAFETY: forwarded from the caller.
                unsafe { $m::cull_to_box(x, y, z, idx, lo, hi, h2) }
            }
            #[inline(always)]
            unsafe fn gather_runs(
                src: [&[f32]; 3],
                runs: &[(u32, u32)],
                dst: [&mut Vec<f32>; 3],
                idx: &mut Vec<u32>,
            ) -> usize {
                // SAFETY: forwarded from the caller.
                unsafe { $m::gather_runs(src, runs, dst, idx) }
            }
            #[inline(always)]
            unsafe fn kernel_sums<const STORE: bool>(
                hits: &Hits,
                m: usize,
                c: SplineConsts,
                out: Option<[&mut Vec<f16>; 4]>,
                warm: Option<(&[f32], f32)>,
            ) -> (f32, Vec3, f32, Option<Vec3>) {
                // SAFETY: forwarded from the caller.
                unsafe { $m::kernel_sums::<STORE>(hits, m, c, out, warm) }
            }
            #[inline(always)]
            unsafe fn density_rate(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
                // SAFETY: forwarded from the caller.
                unsafe { $m::density_rate(p, v, vi) }
            }
            #[inline(always)]
            unsafe fn pressure_sum(p: Pairs<'_>, kk: &[f32], ki: f32) -> Vec3 {
                // SAFETY: forwarded from the caller.
                unsafe { $m::pressure_sum(p, kk, ki) }
            }
            #[inline(always)]
            unsafe fn viscosity_sum(
                p: Pairs<'_>,
                v: &[Vec3],
                kk: &[f32],
                vi: Vec3,
                ki: f32,
            ) -> (Vec3, Vec3, f32) {
                // SAFETY: forwarded from the caller.
                unsafe { $m::viscosity_sum(p, v, kk, vi, ki) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
forward_lanes!(Avx512, x86);
#[cfg(target_arch = "x86_64")]
forward_lanes!(Avx2, avx2);

#[cfg(target_arch = "x86_64")]
pub use x86::*;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::super::neighbors::{CV_MAX, Chunk, Index, Pairs};
    use super::{Hits, IndexOut, SplineConsts};
    use glam::Vec3;
    use half::f16;
    use std::arch::x86_64::*;

    /// Lanes `k..k + 16` of a half-precision pair array as f32, lanes
    /// outside `lanes` zero.
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); `k + 16 <= a.len()` (the lists' padding, see `Pairs`).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    unsafe fn load_half(a: &[f16], k: usize, lanes: __mmask16) -> __m512 {
        debug_assert!(k + 16 <= a.len());
        // SAFETY: 16 elements (32 bytes) from k lie inside `a`, as promised.
        unsafe {
            _mm512_maskz_cvtph_ps(
                lanes,
                _mm256_loadu_si256(a.as_ptr().add(k) as *const __m256i),
            )
        }
    }

    /// Stores 16 lanes as half precision at `p` (round to nearest even).
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); `p` valid for 16 writes.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    unsafe fn store_half(p: *mut f16, v: __m512) {
        // SAFETY: forwarded from the caller.
        unsafe {
            _mm256_storeu_si256(
                p as *mut __m256i,
                _mm512_cvtps_ph::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(v),
            )
        }
    }

    /// The neighbour indices `k..k + 16` of a list, lanes outside `lanes` zero.
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); lanes of `lanes` lie in
    /// the list, and a narrow list runs 16 entries past `k` (its padding,
    /// see `Pairs::padded`).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    unsafe fn load_index(p: &Pairs<'_>, k: usize, lanes: __mmask16) -> __m512i {
        // SAFETY: as the caller promises.
        unsafe {
            match p.idx {
                Index::Narrow { rel, base, .. } => {
                    debug_assert!(k + 16 <= rel.len());
                    let r = _mm256_loadu_si256(rel.as_ptr().add(k) as *const __m256i);
                    _mm512_maskz_add_epi32(
                        lanes,
                        _mm512_cvtepu16_epi32(r),
                        _mm512_set1_epi32(base as i32),
                    )
                }
                Index::Wide(w) => _mm512_maskz_loadu_epi32(lanes, w.as_ptr().add(k) as *const i32),
            }
        }
    }

    #[inline(always)]
    fn tail(rem: usize) -> __mmask16 {
        if rem >= 16 {
            0xffff
        } else {
            ((1u32 << rem) - 1) as u16
        }
    }

    /// The lane sums of eight vectors at once, each in the tree order of
    /// [`hsum`] (lane k with k + 8, then k + 4, k + 2, k + 1), so bitwise
    /// the same as eight calls: 16 shuffles and 8 additions instead of 64
    /// operations. A pass ends every particle with such sums (the viscosity
    /// pass with seven), and the shuffles share their port with the work.
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`) (a safe `target_feature` function: callers outside such
    /// functions call it in `unsafe`).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub fn hsum8(v: [__m512; 8]) -> [f32; 8] {
        // Lane k + k + 8: vector pairs (a, b) → [a0+a2, a1+a3, b0+b2, b1+b3]
        // by 128-bit lane.
        let l1 = |a: __m512, b: __m512| {
            _mm512_add_ps(
                _mm512_shuffle_f32x4::<0b01_00_01_00>(a, b),
                _mm512_shuffle_f32x4::<0b11_10_11_10>(a, b),
            )
        };
        let (s01, s23, s45, s67) = (
            l1(v[0], v[1]),
            l1(v[2], v[3]),
            l1(v[4], v[5]),
            l1(v[6], v[7]),
        );
        // k + k + 4: 128-bit lane L of the result holds vector L (resp. L + 4).
        let l2 = |a: __m512, b: __m512| {
            _mm512_add_ps(
                _mm512_shuffle_f32x4::<0b10_00_10_00>(a, b),
                _mm512_shuffle_f32x4::<0b11_01_11_01>(a, b),
            )
        };
        let (t0, t1) = (l2(s01, s23), l2(s45, s67));
        // k + k + 2, per lane [x0+x2, y0+y2, x1+x3, y1+y3] (x: vector L, y: L + 4).
        let u = _mm512_add_ps(_mm512_unpacklo_ps(t0, t1), _mm512_unpackhi_ps(t0, t1));
        // k + k + 1: element 4L is vector L's sum, 4L + 1 vector L + 4's.
        let w = _mm512_add_ps(u, _mm512_permute_ps::<0b01_00_11_10>(u));
        let order = _mm512_set_epi32(0, 0, 0, 0, 0, 0, 0, 0, 13, 9, 5, 1, 12, 8, 4, 0);
        let r = _mm512_permutexvar_ps(order, w);
        let mut out = [0.0f32; 16];
        // SAFETY: 16 floats into a 16-float array.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), r) };
        [
            out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
        ]
    }

    /// The sum of the lanes of `v`: lane k with k + 8, then k + 4, k + 2,
    /// k + 1 (the tree of [`hsum8`]).
    ///
    /// # Safety
    /// AVX-512F, as [`hsum8`].
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub fn hsum(v: __m512) -> f32 {
        let a = _mm512_add_ps(v, _mm512_shuffle_f32x4::<0b11_10_11_10>(v, v));
        let b = _mm512_add_ps(a, _mm512_shuffle_f32x4::<0b01_01_01_01>(a, a));
        let c = _mm512_add_ps(b, _mm512_permute_ps::<0b11_10_11_10>(b));
        let d = _mm512_add_ps(c, _mm512_permute_ps::<0b01_01_01_01>(c));
        _mm512_cvtss_f32(d)
    }

    /// Compacts into `hits` the candidates (SoA `xs`, `ys`, `zs`, `ids`)
    /// closer than √h2 to `p`, except the one whose index is `own`
    /// (u32::MAX: none). Returns the number of hits, in candidate order.
    ///
    /// # Safety
    /// The CPU must support AVX-512F and POPCNT; `hits` must hold `xs.len() + 16` slots.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn select(
        xs: &[f32],
        ys: &[f32],
        zs: &[f32],
        ids: &[u32],
        p: Vec3,
        own: u32,
        h2: f32,
        hits: &mut Hits,
        mut idx_out: IndexOut<'_>,
    ) -> usize {
        let n = xs.len();
        assert!(ys.len() == n && zs.len() == n && ids.len() == n);
        assert!(hits.dx.len() >= n + 16);
        assert!(hits.dy.len() >= n + 16 && hits.dz.len() >= n + 16);
        let (io, io16, vbase) = match &mut idx_out {
            IndexOut::Wide(o) => {
                o.reserve(n + 16);
                (
                    o.as_mut_ptr().wrapping_add(o.len()) as *mut i32,
                    std::ptr::null_mut(),
                    0,
                )
            }
            IndexOut::Narrow(o, base) => {
                assert!(o.len() >= Chunk::PAD);
                o.reserve(n + 32);
                let at = o.len() - Chunk::PAD;
                (
                    std::ptr::null_mut(),
                    o.as_mut_ptr().wrapping_add(at) as *mut __m256i,
                    *base,
                )
            }
            IndexOut::None => (std::ptr::null_mut(), std::ptr::null_mut(), 0),
        };
        let vbase = _mm512_set1_epi32(vbase as i32);
        let (px, py, pz) = (
            _mm512_set1_ps(p.x),
            _mm512_set1_ps(p.y),
            _mm512_set1_ps(p.z),
        );
        let (vh2, vown) = (_mm512_set1_ps(h2), _mm512_set1_epi32(own as i32));
        let mut m = 0usize;
        let mut k = 0usize;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: masked loads read only lanes k..k+rem, inside the slices;
            // the stores write 16 lanes at m ≤ k, inside the n + 16 slots.
            unsafe {
                let x = _mm512_maskz_loadu_ps(lanes, xs.as_ptr().add(k));
                let y = _mm512_maskz_loadu_ps(lanes, ys.as_ptr().add(k));
                let z = _mm512_maskz_loadu_ps(lanes, zs.as_ptr().add(k));
                let id = _mm512_maskz_loadu_epi32(lanes, ids.as_ptr().add(k) as *const i32);
                let (dx, dy, dz) = (
                    _mm512_sub_ps(px, x),
                    _mm512_sub_ps(py, y),
                    _mm512_sub_ps(pz, z),
                );
                // Same operations, same order as the scalar filter.
                let r2 = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                    _mm512_mul_ps(dz, dz),
                );
                let mask = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(r2, vh2)
                    & _mm512_cmpneq_epi32_mask(id, vown)
                    & lanes;
                // Compress in registers and store whole vectors: much faster
                // than compress-stores to memory on current cores.
                _mm512_storeu_ps(
                    hits.dx.as_mut_ptr().add(m),
                    _mm512_maskz_compress_ps(mask, dx),
                );
                _mm512_storeu_ps(
                    hits.dy.as_mut_ptr().add(m),
                    _mm512_maskz_compress_ps(mask, dy),
                );
                _mm512_storeu_ps(
                    hits.dz.as_mut_ptr().add(m),
                    _mm512_maskz_compress_ps(mask, dz),
                );
                if !io.is_null() {
                    _mm512_storeu_epi32(io.add(m), _mm512_maskz_compress_epi32(mask, id));
                }
                if !io16.is_null() {
                    let rel = _mm512_sub_epi32(_mm512_maskz_compress_epi32(mask, id), vbase);
                    _mm256_storeu_si256(
                        (io16 as *mut u16).add(m) as *mut __m256i,
                        _mm512_cvtepi32_epi16(rel),
                    );
                }
                m += mask.count_ones() as usize;
            }
            k += 16;
        }
        match idx_out {
            // SAFETY: m ≤ n indices were written into the reserved capacity.
            IndexOut::Wide(o) => unsafe { o.set_len(o.len() + m) },
            IndexOut::Narrow(o, _) => {
                // SAFETY: the blocks wrote from the old padding on; 16 zeros
                // after the m offsets restore it, inside the n + 32 reserved.
                unsafe {
                    _mm256_storeu_si256(
                        (io16 as *mut u16).add(m) as *mut __m256i,
                        _mm256_setzero_si256(),
                    );
                    o.set_len(o.len() + m);
                }
            }
            IndexOut::None => {}
        }
        m
    }

    /// Keeps (in place, in order) the candidates `x`, `y`, `z`, `idx` closer
    /// than √h2 to the box `lo..hi`: those farther from the box than h are
    /// farther than h from every point in it. The distance is taken per axis
    /// with the filter's operations and order, and rounding is monotone, so
    /// no candidate that [`select`] would keep for a point of the box is
    /// dropped: the lists come out the same.
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub unsafe fn cull_to_box(
        x: &mut Vec<f32>,
        y: &mut Vec<f32>,
        z: &mut Vec<f32>,
        idx: &mut Vec<u32>,
        lo: Vec3,
        hi: Vec3,
        h2: f32,
    ) {
        let n = x.len();
        assert!(y.len() == n && z.len() == n && idx.len() == n);
        for c in [x.capacity(), y.capacity(), z.capacity(), idx.capacity()] {
            assert!(c >= n + 16);
        }
        let zero = _mm512_setzero_ps();
        let (lx, ly, lz) = (
            _mm512_set1_ps(lo.x),
            _mm512_set1_ps(lo.y),
            _mm512_set1_ps(lo.z),
        );
        let (hx, hy, hz) = (
            _mm512_set1_ps(hi.x),
            _mm512_set1_ps(hi.y),
            _mm512_set1_ps(hi.z),
        );
        let vh2 = _mm512_set1_ps(h2);
        // Per axis: how far the candidate lies outside the box (≥ 0).
        let out = |c: __m512, l: __m512, h: __m512| {
            _mm512_max_ps(
                _mm512_max_ps(_mm512_sub_ps(l, c), _mm512_sub_ps(c, h)),
                zero,
            )
        };
        let (px, py, pz, pi) = (
            x.as_mut_ptr(),
            y.as_mut_ptr(),
            z.as_mut_ptr(),
            idx.as_mut_ptr() as *mut i32,
        );
        let mut m = 0usize;
        let mut k = 0usize;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: masked loads of lanes k..n; the whole-vector stores write
            // m..m + 16 with m ≤ k: elements already read, or spare capacity
            // (≥ n + 16, asserted).
            unsafe {
                let cx = _mm512_maskz_loadu_ps(lanes, px.add(k));
                let cy = _mm512_maskz_loadu_ps(lanes, py.add(k));
                let cz = _mm512_maskz_loadu_ps(lanes, pz.add(k));
                let ci = _mm512_maskz_loadu_epi32(lanes, pi.add(k));
                let (dx, dy, dz) = (out(cx, lx, hx), out(cy, ly, hy), out(cz, lz, hz));
                let d2 = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                    _mm512_mul_ps(dz, dz),
                );
                let mask = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(d2, vh2) & lanes;
                _mm512_storeu_ps(px.add(m), _mm512_maskz_compress_ps(mask, cx));
                _mm512_storeu_ps(py.add(m), _mm512_maskz_compress_ps(mask, cy));
                _mm512_storeu_ps(pz.add(m), _mm512_maskz_compress_ps(mask, cz));
                _mm512_storeu_epi32(pi.add(m), _mm512_maskz_compress_epi32(mask, ci));
                m += mask.count_ones() as usize;
            }
            k += 16;
        }
        // SAFETY: m ≤ n, all written.
        unsafe {
            x.set_len(m);
            y.set_len(m);
            z.set_len(m);
            idx.set_len(m);
        }
    }

    /// Appends the candidates `runs` (index ranges) of the arrays `src`
    /// (x, y, z) to `dst` and their indices to `idx`, two whole 16-lane
    /// blocks per run and more only for longer runs: the runs are about a
    /// block long, and a masked loop per run and array mispredicts its exit
    /// every time. Returns the number appended.
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); each array of `src` must hold 32 readable elements past the
    /// end of every run (padding).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub unsafe fn gather_runs(
        src: [&[f32]; 3],
        runs: &[(u32, u32)],
        dst: [&mut Vec<f32>; 3],
        idx: &mut Vec<u32>,
    ) -> usize {
        let total: usize = runs.iter().map(|&(a, b)| (b - a) as usize).sum();
        let [dx, dy, dz] = dst;
        for d in [&mut *dx, &mut *dy, &mut *dz] {
            d.clear();
            d.reserve(total + 32);
        }
        idx.clear();
        idx.reserve(total + 32);
        let iota = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
        let (ox, oy, oz, oi) = (
            dx.as_mut_ptr(),
            dy.as_mut_ptr(),
            dz.as_mut_ptr(),
            idx.as_mut_ptr() as *mut i32,
        );
        let mut m = 0usize;
        for &(a, b) in runs {
            let (a, b) = (a as usize, b as usize);
            assert!(a <= b && src.iter().all(|s| b + 32 <= s.len()));
            let mut k = a;
            // SAFETY: reads stay within b + 32 ≤ len (asserted); writes stay
            // within m + (b − a) + 32 ≤ total + 32, the reserved capacity.
            unsafe {
                loop {
                    for o in [0, 16] {
                        let at = k + o;
                        _mm512_storeu_ps(ox.add(m + o), _mm512_loadu_ps(src[0].as_ptr().add(at)));
                        _mm512_storeu_ps(oy.add(m + o), _mm512_loadu_ps(src[1].as_ptr().add(at)));
                        _mm512_storeu_ps(oz.add(m + o), _mm512_loadu_ps(src[2].as_ptr().add(at)));
                        _mm512_storeu_epi32(
                            oi.add(m + o),
                            _mm512_add_epi32(_mm512_set1_epi32(at as i32), iota),
                        );
                    }
                    let done = (b - k).min(32);
                    m += done;
                    k += done;
                    if k >= b {
                        break;
                    }
                }
            }
        }
        debug_assert_eq!(m, total);
        // SAFETY: the first `total` elements were written above.
        unsafe {
            dx.set_len(total);
            dy.set_len(total);
            dz.set_len(total);
            idx.set_len(total);
        }
        total
    }

    /// Kernel sums over the first `m` hits: returns (Σ V W, Σ V ∇W, Σ |V ∇W|²)
    /// (cubic spline of `kernel::CubicSpline`, evaluated branch-free) and,
    /// if `STORE`, appends each hit's V ∇W_ij and c_ij to the lists `out`
    /// (half precision, over their padding; see `Chunk`). One instance per
    /// use, so each has one call site and inlines. Declines the warm start
    /// (`None`: the list build sums it over the finished list; the AVX2
    /// loop fuses it).
    ///
    /// # Safety
    /// The CPU must support AVX-512F and POPCNT; `hits` must hold `m + 16` slots;
    /// `out` is `Some` if `STORE`.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub unsafe fn kernel_sums<const STORE: bool>(
        hits: &Hits,
        m: usize,
        c: SplineConsts,
        mut out: Option<[&mut Vec<f16>; 4]>,
        _warm: Option<(&[f32], f32)>,
    ) -> (f32, Vec3, f32, Option<Vec3>) {
        assert!(hits.dx.len() >= m + 16 && hits.dy.len() >= m + 16 && hits.dz.len() >= m + 16);
        assert_eq!(out.is_some(), STORE);
        let store = STORE;
        // Written over the padding at the end of the lists (see `Chunk::PAD`).
        let end = |o: &mut Vec<f16>| {
            assert!(o.len() >= Chunk::PAD);
            o.reserve(m + 32);
            o.as_mut_ptr().wrapping_add(o.len() - Chunk::PAD)
        };
        let null = std::ptr::null_mut;
        let (px, py, pz, pc) = match out.as_mut() {
            Some([ox, oy, oz, oc]) => (end(ox), end(oy), end(oz), end(oc)),
            None => (null(), null(), null(), null()),
        };
        let eps = _mm512_set1_ps(c.eps);
        let inv_h = _mm512_set1_ps(c.inv_h);
        let one = _mm512_set1_ps(1.0);
        let half = _mm512_set1_ps(0.5);
        let (two, three, six) = (
            _mm512_set1_ps(2.0),
            _mm512_set1_ps(3.0),
            _mm512_set1_ps(6.0),
        );
        let r_min = _mm512_set1_ps(c.r_min);
        let (cmin, cmax) = (_mm512_set1_ps(-CV_MAX), _mm512_set1_ps(CV_MAX));
        let mut w_acc = _mm512_setzero_ps();
        let (mut gx_acc, mut gy_acc, mut gz_acc) = (
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
        );
        let mut sq_acc = _mm512_setzero_ps();
        let lv = _mm512_set1_ps(c.lv);
        let mut k = 0;
        while k < m {
            let lanes = tail(m - k);
            // SAFETY: masked loads of lanes k..m, full store inside m + 16 slots.
            unsafe {
                let dx = _mm512_maskz_loadu_ps(lanes, hits.dx.as_ptr().add(k));
                let dy = _mm512_maskz_loadu_ps(lanes, hits.dy.as_ptr().add(k));
                let dz = _mm512_maskz_loadu_ps(lanes, hits.dz.as_ptr().add(k));
                // r² again (same operations as the filter) rather than one more
                // compress per candidate block there: the compresses are what
                // the filter is bound by.
                let r2 = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                    _mm512_mul_ps(dz, dz),
                );
                let r = _mm512_sqrt_ps(r2);
                let q = _mm512_mul_ps(r, inv_h);
                let a = _mm512_sub_ps(one, q);
                let near = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(q, half);
                // near: 6q²(q − 1) + 1, far: 2a³
                let w_near = _mm512_add_ps(
                    _mm512_mul_ps(
                        _mm512_mul_ps(six, _mm512_mul_ps(q, q)),
                        _mm512_sub_ps(q, one),
                    ),
                    one,
                );
                let w_far = _mm512_mul_ps(_mm512_mul_ps(two, a), _mm512_mul_ps(a, a));
                let w = _mm512_mask_blend_ps(near, w_far, w_near);
                // near: (3q − 2)q, far: −a²
                let g_near = _mm512_mul_ps(_mm512_sub_ps(_mm512_mul_ps(three, q), two), q);
                let g_far = _mm512_sub_ps(_mm512_setzero_ps(), _mm512_mul_ps(a, a));
                let g = _mm512_mask_blend_ps(near, g_far, g_near);
                let ok = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(r, r_min) & lanes;
                let inv_r = _mm512_maskz_div_ps(ok, one, r);
                let gs = _mm512_mul_ps(_mm512_mul_ps(lv, g), inv_r);
                w_acc = _mm512_add_ps(w_acc, _mm512_maskz_mov_ps(lanes, w));
                let (gx, gy, gz) = (
                    _mm512_mul_ps(dx, gs),
                    _mm512_mul_ps(dy, gs),
                    _mm512_mul_ps(dz, gs),
                );
                if store {
                    // Lanes past m hold zeros (their d is 0, so are g and c).
                    store_half(px.add(k), gx);
                    store_half(py.add(k), gy);
                    store_half(pz.add(k), gz);
                    // c = 1/(s (r² + ε h²)), 0 where s = 0, clamped (see `Chunk::cv`).
                    let s_ok = _mm512_cmp_ps_mask::<_CMP_NEQ_OQ>(gs, _mm512_setzero_ps()) & lanes;
                    let cv =
                        _mm512_maskz_div_ps(s_ok, one, _mm512_mul_ps(gs, _mm512_add_ps(r2, eps)));
                    let cv = _mm512_min_ps(_mm512_max_ps(cv, cmin), cmax);
                    store_half(pc.add(k), cv);
                }
                gx_acc = _mm512_add_ps(gx_acc, gx);
                gy_acc = _mm512_add_ps(gy_acc, gy);
                gz_acc = _mm512_add_ps(gz_acc, gz);
                sq_acc = _mm512_add_ps(
                    sq_acc,
                    _mm512_add_ps(
                        _mm512_add_ps(_mm512_mul_ps(gx, gx), _mm512_mul_ps(gy, gy)),
                        _mm512_mul_ps(gz, gz),
                    ),
                );
            }
            k += 16;
        }
        if let Some(o) = out {
            let full = m.div_ceil(16) * 16;
            for (o, p) in o.into_iter().zip([px, py, pz, pc]) {
                // SAFETY: the blocks wrote `full` values from p (zeros past m),
                // this block of zeros the 16 after them: m values and PAD zeros,
                // inside the m + 32 reserved past the old end.
                unsafe {
                    store_half(p.add(full), _mm512_setzero_ps());
                    o.set_len(o.len() + m);
                }
            }
        }
        let z = _mm512_setzero_ps();
        let [w, gx, gy, gz, sq, ..] = hsum8([w_acc, gx_acc, gy_acc, gz_acc, sq_acc, z, z, z]);
        (c.kv * w, Vec3::new(gx, gy, gz), sq, None)
    }

    /// Gathers the `Vec3`s at `idx3` (indices already × 3) as three vectors
    /// of components: x and y together as 64-bit elements (two 8-lane
    /// gathers, then a de-interleave), z alone: 32 element loads instead of
    /// 48, and the passes that gather velocities wait on their loads.
    ///
    /// # Safety
    /// Every lane of `mask` must index inside `base`.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    unsafe fn gather3(base: &[Vec3], idx3: __m512i, mask: __mmask16) -> (__m512, __m512, __m512) {
        let p = base.as_ptr() as *const f32;
        let z = _mm512_setzero_ps();
        let zd = _mm512_setzero_pd();
        // SAFETY: the caller guarantees the indices; Vec3 is three packed f32,
        // so (x, y) are 8 bytes at byte offset 4 × idx3 (gathers need no alignment).
        unsafe {
            let lo = _mm512_mask_i32gather_pd::<4>(
                zd,
                mask as __mmask8,
                _mm512_castsi512_si256(idx3),
                p as *const f64,
            );
            let hi = _mm512_mask_i32gather_pd::<4>(
                zd,
                (mask >> 8) as __mmask8,
                _mm512_extracti64x4_epi64::<1>(idx3),
                p as *const f64,
            );
            let (lo, hi) = (_mm512_castpd_ps(lo), _mm512_castpd_ps(hi));
            let even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
            let odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
            (
                _mm512_permutex2var_ps(lo, even, hi),
                _mm512_permutex2var_ps(lo, odd, hi),
                _mm512_mask_i32gather_ps::<4>(z, mask, idx3, p.add(2)),
            )
        }
    }

    /// Σ_j (v_i − v_j)·V_j ∇W_ij over one particle's list (the fluid part
    /// of the density rate, 1/s).
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); every index of the list lies inside `v`.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub unsafe fn density_rate(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let (vx, vy, vz) = (
            _mm512_set1_ps(vi.x),
            _mm512_set1_ps(vi.y),
            _mm512_set1_ps(vi.z),
        );
        let mut acc = _mm512_setzero_ps();
        let mut k = 0;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: the indices loaded as `load_index` requires, whole blocks inside
            // the padded pair arrays (checked above); gathered indices are list entries.
            unsafe {
                let j = load_index(&p, k, lanes);
                let gx = load_half(p.gx, k, lanes);
                let gy = load_half(p.gy, k, lanes);
                let gz = load_half(p.gz, k, lanes);
                // 3j as j + 2j: vpmulld has a 10-cycle latency on the gather's path.
                let j3 = _mm512_add_epi32(j, _mm512_add_epi32(j, j));
                let (ux, uy, uz) = gather3(v, j3, lanes);
                let d = _mm512_add_ps(
                    _mm512_add_ps(
                        _mm512_mul_ps(_mm512_sub_ps(vx, ux), gx),
                        _mm512_mul_ps(_mm512_sub_ps(vy, uy), gy),
                    ),
                    _mm512_mul_ps(_mm512_sub_ps(vz, uz), gz),
                );
                acc = _mm512_add_ps(acc, d);
            }
            k += 16;
        }
        hsum(acc)
    }

    /// Σ_j (k_i + k_j) V_j ∇W_ij over one particle's list (the fluid part
    /// of the pressure acceleration, m/s²).
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); every index of the list lies inside `kk`.
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    pub unsafe fn pressure_sum(p: Pairs<'_>, kk: &[f32], ki: f32) -> Vec3 {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let vki = _mm512_set1_ps(ki);
        let (mut ax, mut ay, mut az) = (
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
            _mm512_setzero_ps(),
        );
        let mut k = 0;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: the indices loaded as `load_index` requires, whole blocks inside
            // the padded pair arrays (checked above); gathered indices are list entries.
            unsafe {
                let j = load_index(&p, k, lanes);
                let kj = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), lanes, j, kk.as_ptr());
                let s = _mm512_add_ps(vki, kj);
                ax = _mm512_add_ps(ax, _mm512_mul_ps(load_half(p.gx, k, lanes), s));
                ay = _mm512_add_ps(ay, _mm512_mul_ps(load_half(p.gy, k, lanes), s));
                az = _mm512_add_ps(az, _mm512_mul_ps(load_half(p.gz, k, lanes), s));
            }
            k += 16;
        }
        let z = _mm512_setzero_ps();
        let [x, y, z, ..] = hsum8([ax, ay, az, z, z, z, z, z]);
        Vec3::new(x, y, z)
    }

    /// Over one particle's list: Σ_j V_j ∇W_ij (v_ij·x_ij)/(|x_ij|² + εh²)
    /// (the viscosity sum of `forces::integrate_forces`, before its factor,
    /// as (v_ij·V_j ∇W_ij) c_ij with the list's `cv`: no gather of x_j),
    /// if `kk` is not empty, Σ_j (k_i + k_j) V_j ∇W_ij (see [`pressure_sum`]),
    /// and Σ_j v_ij·V_j ∇W_ij (see [`density_rate`]).
    ///
    /// # Safety
    /// AVX-512F and POPCNT (see `simd::avx512`); every index of the list lies inside `x`, `v` and `kk`
    /// (unless empty).
    #[inline]
    #[target_feature(enable = "avx512f,popcnt")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn viscosity_sum(
        p: Pairs<'_>,
        v: &[Vec3],
        kk: &[f32],
        vi: Vec3,
        ki: f32,
    ) -> (Vec3, Vec3, f32) {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let warm = !kk.is_empty();
        let (vx, vy, vz) = (
            _mm512_set1_ps(vi.x),
            _mm512_set1_ps(vi.y),
            _mm512_set1_ps(vi.z),
        );
        let vki = _mm512_set1_ps(ki);
        let z = _mm512_setzero_ps();
        let (mut ax, mut ay, mut az) = (z, z, z);
        let (mut px, mut py, mut pz) = (z, z, z);
        let mut rate = z;
        let mut k = 0;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: the indices loaded as `load_index` requires, whole blocks inside
            // the padded pair arrays (checked above); gathered indices are list entries.
            unsafe {
                let j = load_index(&p, k, lanes);
                let j3 = _mm512_add_epi32(j, _mm512_add_epi32(j, j));
                let (ux, uy, uz) = gather3(v, j3, lanes);
                let gx = load_half(p.gx, k, lanes);
                let gy = load_half(p.gy, k, lanes);
                let gz = load_half(p.gz, k, lanes);
                let c = load_half(p.cv, k, lanes);
                // v_ij·V_j ∇W_ij: the density rate's term, and times c_ij
                // the viscosity's (v_ij·x_ij)/(|x_ij|² + εh²).
                let vg = _mm512_add_ps(
                    _mm512_add_ps(
                        _mm512_mul_ps(_mm512_sub_ps(vx, ux), gx),
                        _mm512_mul_ps(_mm512_sub_ps(vy, uy), gy),
                    ),
                    _mm512_mul_ps(_mm512_sub_ps(vz, uz), gz),
                );
                rate = _mm512_add_ps(rate, vg);
                let f = _mm512_mul_ps(vg, c);
                ax = _mm512_add_ps(ax, _mm512_mul_ps(gx, f));
                ay = _mm512_add_ps(ay, _mm512_mul_ps(gy, f));
                az = _mm512_add_ps(az, _mm512_mul_ps(gz, f));
                if warm {
                    let kj = _mm512_mask_i32gather_ps::<4>(z, lanes, j, kk.as_ptr());
                    let s = _mm512_add_ps(vki, kj);
                    px = _mm512_add_ps(px, _mm512_mul_ps(gx, s));
                    py = _mm512_add_ps(py, _mm512_mul_ps(gy, s));
                    pz = _mm512_add_ps(pz, _mm512_mul_ps(gz, s));
                }
            }
            k += 16;
        }
        let [ax, ay, az, px, py, pz, rate, _] = hsum8([ax, ay, az, px, py, pz, rate, z]);
        (Vec3::new(ax, ay, az), Vec3::new(px, py, pz), rate)
    }
}

/// The AVX2 loops (8 lanes): the AVX-512 ones of `x86` with the same
/// operations in the same order per lane, blocks of 8 instead of 16. AVX2
/// has no masks and no compress: lane masks are all-ones lanes of a vector
/// (`maskload` reads only those), and the filters compact their hits with
/// a permutation looked up from the hit bits ([`COMPACT`]).
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::super::neighbors::{CV_MAX, Chunk, Index, Local, Pairs};
    use super::{Hits, IndexOut, SplineConsts, TensionConsts};
    use glam::Vec3;
    use half::f16;
    use std::arch::x86_64::*;

    /// For each 8-bit hit mask, the lanes of its set bits in order, as
    /// 4-bit fields (field k: the source lane of output lane k), for
    /// `_mm256_permutevar8x32_*` (which reads the low 3 bits of each lane).
    pub(super) static COMPACT: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut m = 0;
        while m < 256 {
            let (mut v, mut k, mut lane) = (0u32, 0, 0);
            while lane < 8 {
                if m & (1 << lane) != 0 {
                    v |= (lane as u32) << (4 * k);
                    k += 1;
                }
                lane += 1;
            }
            t[m] = v;
            m += 1;
        }
        t
    };

    /// The permutation that moves the lanes of `bits` to the front, in order.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    fn compaction(bits: u32) -> __m256i {
        _mm256_srlv_epi32(
            _mm256_set1_epi32(COMPACT[bits as usize & 0xff] as i32),
            _mm256_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28),
        )
    }

    /// All-ones in lanes `0..rem` (all 8 if `rem >= 8`), zero elsewhere.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    fn tail(rem: usize) -> __m256i {
        let r = rem.min(8) as i32;
        _mm256_cmpgt_epi32(
            _mm256_set1_epi32(r),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        )
    }

    /// Lanes `k..k + 8` of a half-precision pair array as f32, lanes outside
    /// `lanes` zero.
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); `k + 8 <= a.len()`
    /// (the lists' padding, see `Pairs`).
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn load_half(a: &[f16], k: usize, lanes: __m256i) -> __m256 {
        debug_assert!(k + 8 <= a.len());
        // SAFETY: 8 elements (16 bytes) from k lie inside `a`, as promised.
        unsafe {
            let h = _mm_loadu_si128(a.as_ptr().add(k) as *const __m128i);
            _mm256_and_ps(_mm256_cvtph_ps(h), _mm256_castsi256_ps(lanes))
        }
    }

    /// Stores 8 lanes as half precision at `p` (round to nearest even).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); `p` valid for 8 writes.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn store_half(p: *mut f16, v: __m256) {
        // SAFETY: forwarded from the caller.
        unsafe {
            _mm_storeu_si128(
                p as *mut __m128i,
                _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(v),
            )
        }
    }

    /// The neighbour indices `k..k + 8` of a list, lanes outside `lanes` zero.
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); lanes of `lanes` lie
    /// in the list, and a narrow list runs 8 entries past `k` (its padding,
    /// see `Pairs::padded`).
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn load_index(p: &Pairs<'_>, k: usize, lanes: __m256i) -> __m256i {
        // SAFETY: as the caller promises (`maskload` reads only the lanes of `lanes`).
        unsafe {
            match p.idx {
                Index::Narrow { rel, base, .. } => {
                    debug_assert!(k + 8 <= rel.len());
                    let r = _mm_loadu_si128(rel.as_ptr().add(k) as *const __m128i);
                    _mm256_and_si256(
                        _mm256_add_epi32(_mm256_cvtepu16_epi32(r), _mm256_set1_epi32(base as i32)),
                        lanes,
                    )
                }
                Index::Wide(w) => _mm256_maskload_epi32(w.as_ptr().add(k) as *const i32, lanes),
            }
        }
    }

    /// The lane sums of eight vectors at once, each in the tree order of
    /// [`hsum`] (lane k with k + 4, then k + 2, k + 1), so bitwise the same
    /// as eight calls.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    pub fn hsum8(v: [__m256; 8]) -> [f32; 8] {
        // k + k + 4: pairs (a, b) → [a0+a4, a1+a5, a2+a6, a3+a7 | b0+b4, …].
        let l1 = |a: __m256, b: __m256| {
            _mm256_add_ps(
                _mm256_permute2f128_ps::<0x20>(a, b),
                _mm256_permute2f128_ps::<0x31>(a, b),
            )
        };
        let (s01, s23, s45, s67) = (
            l1(v[0], v[1]),
            l1(v[2], v[3]),
            l1(v[4], v[5]),
            l1(v[6], v[7]),
        );
        // k + k + 2: per 128-bit half, [x0+x2, x1+x3, y0+y2, y1+y3] (half 0:
        // x = vector 0 / 4, y = 2 / 6 of the pair; half 1: 1 / 5, 3 / 7).
        let l2 = |a: __m256, b: __m256| {
            _mm256_add_ps(
                _mm256_shuffle_ps::<0b01_00_01_00>(a, b),
                _mm256_shuffle_ps::<0b11_10_11_10>(a, b),
            )
        };
        let (t0, t1) = (l2(s01, s23), l2(s45, s67));
        // k + k + 1: half 0 holds the sums of vectors 0, 2, 4, 6, half 1 of 1, 3, 5, 7.
        let w = _mm256_hadd_ps(t0, t1);
        let r = _mm256_permutevar8x32_ps(w, _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7));
        let mut out = [0.0f32; 8];
        // SAFETY: 8 floats into an 8-float array.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), r) };
        out
    }

    /// The sum of the lanes of `v`: lane k with k + 4, then k + 2, k + 1
    /// (the tree of [`hsum8`]).
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    pub fn hsum(v: __m256) -> f32 {
        let a = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let b = _mm_add_ps(a, _mm_movehl_ps(a, a));
        let c = _mm_add_ss(b, _mm_shuffle_ps::<0b01_01_01_01>(b, b));
        _mm_cvtss_f32(c)
    }

    /// r² = (dx² + dy²) + dz²: the scalar filter's operations and order.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    fn sq3(dx: __m256, dy: __m256, dz: __m256) -> __m256 {
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
            _mm256_mul_ps(dz, dz),
        )
    }

    /// AVX2 `select` (see `Lanes::select`). Not a `target_feature` function,
    /// so that it always inlines into the list build (see [`density_rate`]).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`), run inside a function
    /// compiled for them; `hits` must hold `xs.len() + 16` slots.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn select(
        xs: &[f32],
        ys: &[f32],
        zs: &[f32],
        ids: &[u32],
        p: Vec3,
        own: u32,
        h2: f32,
        hits: &mut Hits,
        mut idx_out: IndexOut<'_>,
    ) -> usize {
        let n = xs.len();
        assert!(ys.len() == n && zs.len() == n && ids.len() == n);
        assert!(hits.dx.len() >= n + 16);
        assert!(hits.dy.len() >= n + 16 && hits.dz.len() >= n + 16 && hits.id.len() >= n + 16);
        let (io, io16, vbase) = match &mut idx_out {
            IndexOut::Wide(o) => {
                o.reserve(n + 16);
                (
                    o.as_mut_ptr().wrapping_add(o.len()) as *mut i32,
                    std::ptr::null_mut(),
                    0,
                )
            }
            IndexOut::Narrow(o, base) => {
                assert!(o.len() >= Chunk::PAD);
                o.reserve(n + 32);
                let at = o.len() - Chunk::PAD;
                (std::ptr::null_mut(), o.as_mut_ptr().wrapping_add(at), *base)
            }
            IndexOut::None => (std::ptr::null_mut(), std::ptr::null_mut(), 0),
        };
        // SAFETY: AVX as the caller runs.
        let (vbase, px, py, pz, vh2, vown) = unsafe {
            (
                _mm256_set1_epi32(vbase as i32),
                _mm256_set1_ps(p.x),
                _mm256_set1_ps(p.y),
                _mm256_set1_ps(p.z),
                _mm256_set1_ps(h2),
                _mm256_set1_epi32(own as i32),
            )
        };
        let mut m = 0usize;
        // One block of 8 candidates from k: whole (`lanes` None: plain
        // loads, no lane mask; all but the last block) or the last, partial one.
        blocks(
            n,
            #[inline(always)]
            |k, mask| {
                // SAFETY: AVX as the caller runs.
                let lanes = mask.map(|l| unsafe { _mm256_castps_si256(l) });
                // SAFETY: whole blocks read lanes k..k + 8 ≤ n, masked ones only
                // lanes k..n, inside the slices; the stores write 8 lanes at
                // m ≤ k, inside the n + 16 slots (indices: the n + 16, resp.
                // n + 32, reserved).
                unsafe {
                    let (x, y, z, id) = match lanes {
                        None => (
                            _mm256_loadu_ps(xs.as_ptr().add(k)),
                            _mm256_loadu_ps(ys.as_ptr().add(k)),
                            _mm256_loadu_ps(zs.as_ptr().add(k)),
                            _mm256_loadu_si256(ids.as_ptr().add(k) as *const __m256i),
                        ),
                        Some(l) => (
                            _mm256_maskload_ps(xs.as_ptr().add(k), l),
                            _mm256_maskload_ps(ys.as_ptr().add(k), l),
                            _mm256_maskload_ps(zs.as_ptr().add(k), l),
                            _mm256_maskload_epi32(ids.as_ptr().add(k) as *const i32, l),
                        ),
                    };
                    let (dx, dy, dz) = (
                        _mm256_sub_ps(px, x),
                        _mm256_sub_ps(py, y),
                        _mm256_sub_ps(pz, z),
                    );
                    let near =
                        _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(sq3(dx, dy, dz), vh2));
                    let own = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(id, vown)));
                    let live = lanes.map_or(0xff, |l| _mm256_movemask_ps(_mm256_castsi256_ps(l)));
                    let bits = (near & !own & live) as u32;
                    let perm = compaction(bits);
                    _mm256_storeu_ps(
                        hits.dx.as_mut_ptr().add(m),
                        _mm256_permutevar8x32_ps(dx, perm),
                    );
                    _mm256_storeu_ps(
                        hits.dy.as_mut_ptr().add(m),
                        _mm256_permutevar8x32_ps(dy, perm),
                    );
                    _mm256_storeu_ps(
                        hits.dz.as_mut_ptr().add(m),
                        _mm256_permutevar8x32_ps(dz, perm),
                    );
                    let ids = _mm256_permutevar8x32_epi32(id, perm);
                    _mm256_storeu_si256(hits.id.as_mut_ptr().add(m) as *mut __m256i, ids);
                    if !io.is_null() {
                        _mm256_storeu_si256(io.add(m) as *mut __m256i, ids);
                    }
                    if !io16.is_null() {
                        // Offsets below 2¹⁶ in the hit lanes (the chunk is narrow):
                        // the unsigned saturation keeps them; lanes past the hits
                        // are overwritten (or are the padding restored below).
                        let rel = _mm256_sub_epi32(ids, vbase);
                        let packed = _mm_packus_epi32(
                            _mm256_castsi256_si128(rel),
                            _mm256_extracti128_si256::<1>(rel),
                        );
                        _mm_storeu_si128(io16.add(m) as *mut __m128i, packed);
                    }
                    m += bits.count_ones() as usize;
                }
            },
        );
        // Indices 0 after the hits: the warm start's loads in `kernel_sums`
        // read up to 7 past them.
        // SAFETY: 8 slots from m ≤ n, inside the n + 16.
        unsafe {
            _mm256_storeu_si256(
                hits.id.as_mut_ptr().add(m) as *mut __m256i,
                _mm256_setzero_si256(),
            )
        };
        match idx_out {
            // SAFETY: m ≤ n indices were written into the reserved capacity.
            IndexOut::Wide(o) => unsafe { o.set_len(o.len() + m) },
            IndexOut::Narrow(o, _) => {
                // SAFETY: the blocks wrote from the old padding on; 16 zeros
                // after the m offsets restore it, inside the n + 32 reserved.
                unsafe {
                    _mm256_storeu_si256(io16.add(m) as *mut __m256i, _mm256_setzero_si256());
                    o.set_len(o.len() + m);
                }
            }
            IndexOut::None => {}
        }
        m
    }

    /// AVX2 `cull_to_box` (see the AVX-512 one: same test, so the lists
    /// come out the same).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`).
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    pub unsafe fn cull_to_box(
        x: &mut Vec<f32>,
        y: &mut Vec<f32>,
        z: &mut Vec<f32>,
        idx: &mut Vec<u32>,
        lo: Vec3,
        hi: Vec3,
        h2: f32,
    ) {
        let n = x.len();
        assert!(y.len() == n && z.len() == n && idx.len() == n);
        for c in [x.capacity(), y.capacity(), z.capacity(), idx.capacity()] {
            assert!(c >= n + 16);
        }
        let zero = _mm256_setzero_ps();
        let (lx, ly, lz) = (
            _mm256_set1_ps(lo.x),
            _mm256_set1_ps(lo.y),
            _mm256_set1_ps(lo.z),
        );
        let (hx, hy, hz) = (
            _mm256_set1_ps(hi.x),
            _mm256_set1_ps(hi.y),
            _mm256_set1_ps(hi.z),
        );
        let vh2 = _mm256_set1_ps(h2);
        // Per axis: how far the candidate lies outside the box (≥ 0).
        let out = |c: __m256, l: __m256, h: __m256| {
            _mm256_max_ps(
                _mm256_max_ps(_mm256_sub_ps(l, c), _mm256_sub_ps(c, h)),
                zero,
            )
        };
        let (px, py, pz, pi) = (
            x.as_mut_ptr(),
            y.as_mut_ptr(),
            z.as_mut_ptr(),
            idx.as_mut_ptr() as *mut i32,
        );
        let mut m = 0usize;
        let mut k = 0usize;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: masked loads of lanes k..n; the whole-vector stores write
            // m..m + 8 with m ≤ k: elements already read, or spare capacity
            // (≥ n + 16, asserted).
            unsafe {
                let cx = _mm256_maskload_ps(px.add(k), lanes);
                let cy = _mm256_maskload_ps(py.add(k), lanes);
                let cz = _mm256_maskload_ps(pz.add(k), lanes);
                let ci = _mm256_maskload_epi32(pi.add(k), lanes);
                let d2 = sq3(out(cx, lx, hx), out(cy, ly, hy), out(cz, lz, hz));
                let near = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(d2, vh2));
                let live = _mm256_movemask_ps(_mm256_castsi256_ps(lanes));
                let bits = (near & live) as u32;
                let perm = compaction(bits);
                _mm256_storeu_ps(px.add(m), _mm256_permutevar8x32_ps(cx, perm));
                _mm256_storeu_ps(py.add(m), _mm256_permutevar8x32_ps(cy, perm));
                _mm256_storeu_ps(pz.add(m), _mm256_permutevar8x32_ps(cz, perm));
                _mm256_storeu_si256(
                    pi.add(m) as *mut __m256i,
                    _mm256_permutevar8x32_epi32(ci, perm),
                );
                m += bits.count_ones() as usize;
            }
            k += 8;
        }
        // SAFETY: m ≤ n, all written.
        unsafe {
            x.set_len(m);
            y.set_len(m);
            z.set_len(m);
            idx.set_len(m);
        }
    }

    /// AVX2 `gather_runs`: four whole 8-lane blocks per run (32 elements,
    /// as the AVX-512 one's two of 16), more only for longer runs.
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); each array of `src`
    /// must hold 32 readable elements past the end of every run (padding).
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    pub unsafe fn gather_runs(
        src: [&[f32]; 3],
        runs: &[(u32, u32)],
        dst: [&mut Vec<f32>; 3],
        idx: &mut Vec<u32>,
    ) -> usize {
        let total: usize = runs.iter().map(|&(a, b)| (b - a) as usize).sum();
        let [dx, dy, dz] = dst;
        for d in [&mut *dx, &mut *dy, &mut *dz] {
            d.clear();
            d.reserve(total + 32);
        }
        idx.clear();
        idx.reserve(total + 32);
        let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let (ox, oy, oz, oi) = (
            dx.as_mut_ptr(),
            dy.as_mut_ptr(),
            dz.as_mut_ptr(),
            idx.as_mut_ptr() as *mut __m256i,
        );
        let mut m = 0usize;
        for &(a, b) in runs {
            let (a, b) = (a as usize, b as usize);
            assert!(a <= b && src.iter().all(|s| b + 32 <= s.len()));
            let mut k = a;
            // SAFETY: reads stay within b + 32 ≤ len (asserted); writes stay
            // within m + (b − a) + 32 ≤ total + 32, the reserved capacity.
            unsafe {
                loop {
                    for o in [0, 8, 16, 24] {
                        let at = k + o;
                        _mm256_storeu_ps(ox.add(m + o), _mm256_loadu_ps(src[0].as_ptr().add(at)));
                        _mm256_storeu_ps(oy.add(m + o), _mm256_loadu_ps(src[1].as_ptr().add(at)));
                        _mm256_storeu_ps(oz.add(m + o), _mm256_loadu_ps(src[2].as_ptr().add(at)));
                        _mm256_storeu_si256(
                            (oi as *mut i32).add(m + o) as *mut __m256i,
                            _mm256_add_epi32(_mm256_set1_epi32(at as i32), iota),
                        );
                    }
                    let done = (b - k).min(32);
                    m += done;
                    k += done;
                    if k >= b {
                        break;
                    }
                }
            }
        }
        debug_assert_eq!(m, total);
        // SAFETY: the first `total` elements were written above.
        unsafe {
            dx.set_len(total);
            dy.set_len(total);
            dz.set_len(total);
            idx.set_len(total);
        }
        total
    }

    /// AVX2 `kernel_sums` (see the AVX-512 one), with the warm start's
    /// Σ (k_i + k_j) V ∇W_ij if `warm` = (k, k_i): from the gradients in
    /// single precision as they are found, k_j loaded at the hits' indices
    /// (`Hits::id`, written by [`select`]), instead of summed over the
    /// finished list (its half-precision gradients read back, its indices
    /// decoded): the list build with the warm start took 5.88 ms that way,
    /// 5.72 ms so (5.30 without warm start; dam break at step 250, two
    /// threads, the least of 400 alternated runs; gathering k_j instead
    /// was slower, 6.13 against 5.89).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); `hits` must hold
    /// `m + 16` slots; `out` is `Some` if `STORE`; with `warm`, the first
    /// `m` hit indices lie inside its k.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    pub unsafe fn kernel_sums<const STORE: bool>(
        hits: &Hits,
        m: usize,
        c: SplineConsts,
        mut out: Option<[&mut Vec<f16>; 4]>,
        warm: Option<(&[f32], f32)>,
    ) -> (f32, Vec3, f32, Option<Vec3>) {
        assert!(hits.dx.len() >= m + 16 && hits.dy.len() >= m + 16 && hits.dz.len() >= m + 16);
        assert!(warm.is_none() || hits.id.len() >= m + 16);
        let (kw, vki) = match warm {
            Some((k, ki)) => (k.as_ptr(), ki),
            None => (std::ptr::null(), 0.0),
        };
        let vki = _mm256_set1_ps(vki);
        assert_eq!(out.is_some(), STORE);
        // Written over the padding at the end of the lists (see `Chunk::PAD`).
        let end = |o: &mut Vec<f16>| {
            assert!(o.len() >= Chunk::PAD);
            o.reserve(m + 32);
            o.as_mut_ptr().wrapping_add(o.len() - Chunk::PAD)
        };
        let null = std::ptr::null_mut;
        let (px, py, pz, pc) = match out.as_mut() {
            Some([ox, oy, oz, oc]) => (end(ox), end(oy), end(oz), end(oc)),
            None => (null(), null(), null(), null()),
        };
        let s = _mm256_set1_ps;
        let (eps, inv_h, lv, r_min) = (s(c.eps), s(c.inv_h), s(c.lv), s(c.r_min));
        let (one, half, two, three, six) = (s(1.0), s(0.5), s(2.0), s(3.0), s(6.0));
        let (cmin, cmax) = (s(-CV_MAX), s(CV_MAX));
        let zero = _mm256_setzero_ps();
        let (mut w_acc, mut gx_acc, mut gy_acc, mut gz_acc, mut sq_acc) =
            (zero, zero, zero, zero, zero);
        let (mut px_acc, mut py_acc, mut pz_acc) = (zero, zero, zero);
        let mut k = 0;
        while k < m {
            let lanes = _mm256_castsi256_ps(tail(m - k));
            // SAFETY: masked loads of lanes k..m, full stores inside the m + 32 reserved;
            // the gather reads k at the indices of lanes k..m, inside it as promised.
            unsafe {
                let li = _mm256_castps_si256(lanes);
                let dx = _mm256_maskload_ps(hits.dx.as_ptr().add(k), li);
                let dy = _mm256_maskload_ps(hits.dy.as_ptr().add(k), li);
                let dz = _mm256_maskload_ps(hits.dz.as_ptr().add(k), li);
                let r2 = sq3(dx, dy, dz);
                let r = _mm256_sqrt_ps(r2);
                let q = _mm256_mul_ps(r, inv_h);
                let a = _mm256_sub_ps(one, q);
                let near = _mm256_cmp_ps::<_CMP_LE_OQ>(q, half);
                // near: 6q²(q − 1) + 1, far: 2a³
                let w_near = _mm256_add_ps(
                    _mm256_mul_ps(
                        _mm256_mul_ps(six, _mm256_mul_ps(q, q)),
                        _mm256_sub_ps(q, one),
                    ),
                    one,
                );
                let w_far = _mm256_mul_ps(_mm256_mul_ps(two, a), _mm256_mul_ps(a, a));
                let w = _mm256_blendv_ps(w_far, w_near, near);
                // near: (3q − 2)q, far: −a²
                let g_near = _mm256_mul_ps(_mm256_sub_ps(_mm256_mul_ps(three, q), two), q);
                let g_far = _mm256_sub_ps(zero, _mm256_mul_ps(a, a));
                let g = _mm256_blendv_ps(g_far, g_near, near);
                let ok = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(r, r_min), lanes);
                let inv_r = _mm256_and_ps(_mm256_div_ps(one, r), ok);
                let gs = _mm256_mul_ps(_mm256_mul_ps(lv, g), inv_r);
                w_acc = _mm256_add_ps(w_acc, _mm256_and_ps(w, lanes));
                let (gx, gy, gz) = (
                    _mm256_mul_ps(dx, gs),
                    _mm256_mul_ps(dy, gs),
                    _mm256_mul_ps(dz, gs),
                );
                if STORE {
                    // Lanes past m hold zeros (their d is 0, so are g and c).
                    store_half(px.add(k), gx);
                    store_half(py.add(k), gy);
                    store_half(pz.add(k), gz);
                    // c = 1/(s (r² + ε h²)), 0 where s = 0, clamped (see `Chunk::cv`).
                    let s_ok = _mm256_and_ps(_mm256_cmp_ps::<_CMP_NEQ_OQ>(gs, zero), lanes);
                    let cv = _mm256_and_ps(
                        _mm256_div_ps(one, _mm256_mul_ps(gs, _mm256_add_ps(r2, eps))),
                        s_ok,
                    );
                    let cv = _mm256_min_ps(_mm256_max_ps(cv, cmin), cmax);
                    store_half(pc.add(k), cv);
                }
                gx_acc = _mm256_add_ps(gx_acc, gx);
                gy_acc = _mm256_add_ps(gy_acc, gy);
                gz_acc = _mm256_add_ps(gz_acc, gz);
                sq_acc = _mm256_add_ps(sq_acc, sq3(gx, gy, gz));
                if !kw.is_null() {
                    // k_j by scalar loads (faster than a gather here, see
                    // `scalars`), at the hits' indices; lanes past m read
                    // indices of candidates or the zeros `select` leaves
                    // after its hits (their g is 0).
                    let js: [usize; 8] =
                        std::array::from_fn(|l| *hits.id.as_ptr().add(k + l) as usize);
                    let kj = scalars_at(kw, &js);
                    let s = _mm256_add_ps(vki, kj);
                    px_acc = _mm256_add_ps(px_acc, _mm256_mul_ps(gx, s));
                    py_acc = _mm256_add_ps(py_acc, _mm256_mul_ps(gy, s));
                    pz_acc = _mm256_add_ps(pz_acc, _mm256_mul_ps(gz, s));
                }
            }
            k += 8;
        }
        if let Some(o) = out {
            let full = m.div_ceil(8) * 8;
            for (o, p) in o.into_iter().zip([px, py, pz, pc]) {
                // SAFETY: the blocks wrote `full` values from p (zeros past m),
                // these two blocks of zeros the 16 after them: m values and PAD
                // zeros, inside the m + 32 reserved past the old end.
                unsafe {
                    store_half(p.add(full), zero);
                    store_half(p.add(full + 8), zero);
                    o.set_len(o.len() + m);
                }
            }
        }
        let [w, gx, gy, gz, sq, px, py, pz] = hsum8([
            w_acc, gx_acc, gy_acc, gz_acc, sq_acc, px_acc, py_acc, pz_acc,
        ]);
        let warm_sum = (!kw.is_null()).then_some(Vec3::new(px, py, pz));
        (c.kv * w, Vec3::new(gx, gy, gz), sq, warm_sum)
    }

    /// Gathers the `Vec3`s at `idx3` (indices already × 3) as three vectors
    /// of components: x and y together as 64-bit elements (two 4-lane
    /// gathers, then a de-interleave), z alone: 16 element loads instead of 24.
    ///
    /// # Safety
    /// Every lane of `mask` must index inside `base`.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn gather3(base: &[Vec3], idx3: __m256i, mask: __m256i) -> (__m256, __m256, __m256) {
        let p = base.as_ptr() as *const f32;
        let (z, zd) = (_mm256_setzero_ps(), _mm256_setzero_pd());
        // SAFETY: the caller guarantees the indices; Vec3 is three packed f32,
        // so (x, y) are 8 bytes at byte offset 4 × idx3 (gathers need no alignment).
        unsafe {
            let (i_lo, i_hi) = (
                _mm256_castsi256_si128(idx3),
                _mm256_extracti128_si256::<1>(idx3),
            );
            let (m_lo, m_hi) = (
                _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_castsi256_si128(mask))),
                _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(mask))),
            );
            let lo = _mm256_castpd_ps(_mm256_mask_i32gather_pd::<4>(
                zd,
                p as *const f64,
                i_lo,
                m_lo,
            ));
            let hi = _mm256_castpd_ps(_mm256_mask_i32gather_pd::<4>(
                zd,
                p as *const f64,
                i_hi,
                m_hi,
            ));
            // lo = x0 y0 x1 y1 | x2 y2 x3 y3, hi = x4 y4 x5 y5 | x6 y6 x7 y7:
            // even elements x0 x1 x4 x5 | x2 x3 x6 x7, then 64-bit pairs 0 2 1 3.
            let ev = _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi);
            let od = _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi);
            let fix = |v: __m256| {
                _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(v)))
            };
            (
                fix(ev),
                fix(od),
                _mm256_mask_i32gather_ps::<4>(z, p.add(2), idx3, _mm256_castsi256_ps(mask)),
            )
        }
    }

    /// A list's neighbour indices as the row passes read them, 8 at a time
    /// from `k` (lanes past the list as [`indices`] has them), relative to
    /// a base that [`by_index`] folds into the arrays' pointers: no
    /// addition per index, and the index kind is matched once per list,
    /// not per block.
    trait Idx: Copy {
        /// # Safety
        /// As [`indices`].
        unsafe fn at(self, k: usize) -> [usize; 8];
    }

    /// A narrow list's 16-bit offsets (from its chunk's base).
    #[derive(Clone, Copy)]
    struct Rel(*const u16);

    impl Idx for Rel {
        #[inline(always)]
        unsafe fn at(self, k: usize) -> [usize; 8] {
            // SAFETY: the list's padding runs 8 entries past k (see `indices`).
            std::array::from_fn(|l| unsafe { *self.0.add(k + l) } as usize)
        }
    }

    /// A wide list's indices and its last position.
    #[derive(Clone, Copy)]
    struct Whole(*const u32, usize);

    impl Idx for Whole {
        #[inline(always)]
        unsafe fn at(self, k: usize) -> [usize; 8] {
            // SAFETY: positions up to the last, inside the list.
            std::array::from_fn(|l| unsafe { *self.0.add((k + l).min(self.1)) } as usize)
        }
    }

    /// Runs `$body` with `$idx` the list's index reader ([`Idx`]) and
    /// `$base` the index its entries count from, once per index kind.
    macro_rules! by_index {
        ($p:expr, |$idx:ident, $base:ident| $body:expr) => {
            match $p.idx {
                Index::Narrow { rel, base, .. } => {
                    let ($idx, $base) = (Rel(rel.as_ptr()), base as usize);
                    $body
                }
                Index::Wide(w) => {
                    let ($idx, $base) = (Whole(w.as_ptr(), w.len().saturating_sub(1)), 0usize);
                    $body
                }
            }
        };
    }

    /// The list's indices `k..k + 8` (k < its length). Lanes past the list
    /// hold an index that is valid all the same: in a narrow list the
    /// entries after it (the next particle's list or the zero padding, i.e.
    /// `base`: all in the chunk's candidate range, below `Pairs::hi`), in a
    /// wide one its last entry. Scalar loads: the loads below need them as
    /// integers, not as a vector.
    ///
    /// # Safety
    /// A narrow list runs 8 entries past `k` (its padding, see `Pairs::padded`).
    #[inline(always)]
    unsafe fn indices(p: &Pairs<'_>, k: usize) -> [usize; 8] {
        // SAFETY: as the caller promises; a wide list is not empty since k < len.
        unsafe { by_index!(p, |idx, base| idx.at(k).map(|j| base + j)) }
    }

    /// `kk` at the eight indices `j`, by scalar loads (on Zen 3 faster than
    /// a gather: 5.7 against 9.2 cycles per block, measured).
    ///
    /// # Safety
    /// Every `j` lies inside `kk`.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn scalars(kk: &[f32], j: &[usize; 8]) -> __m256 {
        // SAFETY: as the caller promises.
        unsafe { scalars_at(kk.as_ptr(), j) }
    }

    /// `*p.add(j)` at the eight indices `j` (see [`scalars`]).
    ///
    /// # Safety
    /// AVX as the caller runs; every `p.add(j)` is readable.
    #[inline(always)]
    unsafe fn scalars_at(p: *const f32, j: &[usize; 8]) -> __m256 {
        // SAFETY: as the caller promises.
        unsafe {
            _mm256_setr_ps(
                *p.add(j[0]),
                *p.add(j[1]),
                *p.add(j[2]),
                *p.add(j[3]),
                *p.add(j[4]),
                *p.add(j[5]),
                *p.add(j[6]),
                *p.add(j[7]),
            )
        }
    }

    /// The `Vec3`s at `p` (as floats) at the eight indices `j` as three
    /// vectors of components, each read as one 16-byte row (its x, y, z and
    /// the next element's x) and transposed: on Zen 3 8.5 against 21.5
    /// cycles per block for the gathers of [`gather3`] (measured).
    ///
    /// # Safety
    /// AVX as the caller runs; every 16 bytes from `p.add(3 * j)` are
    /// readable (element j + 1 exists).
    #[inline(always)]
    unsafe fn rows3(p: *const f32, j: &[usize; 8]) -> (__m256, __m256, __m256) {
        // SAFETY: as the caller promises.
        unsafe { crate::lanes8::transpose_rows(|l| _mm_loadu_ps(p.add(3 * j[l]))) }
    }

    /// The velocities of neighbours `k..k + 8` as components, gathered,
    /// lanes outside `lanes` zero (the passes' cold path, see
    /// [`density_rate_gathered`]).
    ///
    /// # Safety
    /// As [`gather3`]; the list as [`load_index`] needs.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn gathered3(
        p: &Pairs<'_>,
        v: &[Vec3],
        k: usize,
        lanes: __m256i,
    ) -> (__m256, __m256, __m256) {
        // SAFETY: as the caller promises.
        unsafe {
            let j = load_index(p, k, lanes);
            gather3(v, _mm256_add_epi32(j, _mm256_add_epi32(j, j)), lanes)
        }
    }

    /// AVX2 `density_rate` (see the AVX-512 one).
    ///
    /// Not a `target_feature` function, so that it always inlines into the
    /// pass (`pressure::rate_chunk_avx2`, compiled for AVX2 as a whole):
    /// called per particle, its call, register set-up and lane sum were
    /// a fifth of the pass. Callers must run in such a function.
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`); every index of the
    /// list lies inside `v`.
    #[inline(always)]
    pub unsafe fn density_rate(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
        // SAFETY: forwarded; rows only where they stay inside `v`.
        unsafe {
            if (p.hi as usize) < v.len() {
                density_rate_rows(p, v, vi)
            } else {
                density_rate_gathered(p, v, vi)
            }
        }
    }

    /// [`density_rate`] with gathers, out of line: only the lists of the few
    /// chunks whose candidates reach the last particle take it, and the
    /// common path inlines into the pass without it.
    ///
    /// # Safety
    /// As [`density_rate`].
    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn density_rate_gathered(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let (vx, vy, vz) = (
            _mm256_set1_ps(vi.x),
            _mm256_set1_ps(vi.y),
            _mm256_set1_ps(vi.z),
        );
        let mut acc = _mm256_setzero_ps();
        let mut k = 0;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: the indices loaded as `load_index` requires, whole blocks inside
            // the padded pair arrays (checked above); gathered indices are list entries.
            unsafe {
                let gx = load_half(p.gx, k, lanes);
                let gy = load_half(p.gy, k, lanes);
                let gz = load_half(p.gz, k, lanes);
                let (ux, uy, uz) = gathered3(&p, v, k, lanes);
                acc = _mm256_add_ps(acc, rate_terms(vx, vy, vz, ux, uy, uz, gx, gy, gz));
            }
            k += 8;
        }
        hsum(acc)
    }

    /// (v_i − v_j)·V_j ∇W_ij per lane, in the scalar loop's order.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rate_terms(
        vx: __m256,
        vy: __m256,
        vz: __m256,
        ux: __m256,
        uy: __m256,
        uz: __m256,
        gx: __m256,
        gy: __m256,
        gz: __m256,
    ) -> __m256 {
        // SAFETY: arithmetic only, AVX as the caller runs.
        unsafe {
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_mul_ps(_mm256_sub_ps(vx, ux), gx),
                    _mm256_mul_ps(_mm256_sub_ps(vy, uy), gy),
                ),
                _mm256_mul_ps(_mm256_sub_ps(vz, uz), gz),
            )
        }
    }

    /// [`density_rate`] with the neighbour velocities read as rows
    /// (`p.hi < v.len()`), whole blocks unmasked (see [`blocks`]).
    ///
    /// # Safety
    /// As [`density_rate`]; `p.hi < v.len()`.
    #[inline(always)]
    unsafe fn density_rate_rows(p: Pairs<'_>, v: &[Vec3], vi: Vec3) -> f32 {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        // SAFETY: AVX2 as the caller runs; the indices read as `indices`
        // requires, the pairs in whole blocks inside the padded arrays
        // (checked above); rows as `rows3` requires, since every index lies
        // below `p.hi` < `v.len()`.
        unsafe {
            let (vx, vy, vz) = (
                _mm256_set1_ps(vi.x),
                _mm256_set1_ps(vi.y),
                _mm256_set1_ps(vi.z),
            );
            let mut acc = _mm256_setzero_ps();
            by_index!(p, |idx, base| {
                let vb = (v.as_ptr() as *const f32).add(3 * base);
                blocks(
                    n,
                    #[inline(always)]
                    |k, mask| {
                        let (ux, uy, uz) = rows3(vb, &idx.at(k));
                        let (gx, gy, gz) = (half8(p.gx, k), half8(p.gy, k), half8(p.gz, k));
                        let d = rate_terms(vx, vy, vz, ux, uy, uz, gx, gy, gz);
                        acc = _mm256_add_ps(acc, keep(d, mask));
                    },
                )
            });
            hsum(acc)
        }
    }

    /// A half-precision pair array's lanes `k..k + 8` as f32.
    ///
    /// # Safety
    /// AVX and F16C as the caller runs; `k + 8 <= a.len()`.
    #[inline(always)]
    unsafe fn half8(a: &[f16], k: usize) -> __m256 {
        debug_assert!(k + 8 <= a.len());
        // SAFETY: as the caller promises.
        unsafe { _mm256_cvtph_ps(_mm_loadu_si128(a.as_ptr().add(k) as *const __m128i)) }
    }

    /// Runs `block(k, mask)` over a list of `n` pairs in blocks of 8: whole
    /// blocks with `mask` `None`, a last partial one with its lanes'
    /// mask. The passes' lanes past a list read the next list's pairs or
    /// the zero padding and particles below `Pairs::hi` (all finite), so a
    /// block masks its terms once instead of every load.
    #[inline(always)]
    fn blocks(n: usize, mut block: impl FnMut(usize, Option<__m256>)) {
        let mut k = 0;
        while k + 8 <= n {
            block(k, None);
            k += 8;
        }
        if k < n {
            // SAFETY: AVX2 as the caller (a pass compiled for it) runs.
            block(k, Some(unsafe { _mm256_castsi256_ps(tail(n - k)) }));
        }
    }

    /// `v` with the lanes outside `mask` zero (all kept if `None`).
    ///
    /// # Safety
    /// AVX as the caller runs.
    #[inline(always)]
    unsafe fn keep(v: __m256, mask: Option<__m256>) -> __m256 {
        // SAFETY: as the caller promises.
        mask.map_or(v, |m| unsafe { _mm256_and_ps(v, m) })
    }

    /// AVX2 `pressure_sum` (see the AVX-512 one). Not a `target_feature`
    /// function, so that it always inlines (see [`density_rate`]).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`), run inside a function
    /// compiled for them; every index of the list lies inside `kk`.
    #[inline(always)]
    pub unsafe fn pressure_sum(p: Pairs<'_>, kk: &[f32], ki: f32) -> Vec3 {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        // SAFETY: AVX2 as the caller runs; the indices read as `indices`
        // requires and the pairs in whole blocks inside the padded arrays
        // (checked above); `kk` at list entries (and, past the list, at
        // entries of the chunk's candidate range, inside `kk` too).
        unsafe {
            let vki = _mm256_set1_ps(ki);
            let z = _mm256_setzero_ps();
            let (mut ax, mut ay, mut az) = (z, z, z);
            by_index!(p, |idx, base| {
                let kb = kk.as_ptr().add(base);
                blocks(
                    n,
                    #[inline(always)]
                    |k, mask| {
                        let kj = scalars_at(kb, &idx.at(k));
                        let s = keep(_mm256_add_ps(vki, kj), mask);
                        ax = _mm256_add_ps(ax, _mm256_mul_ps(half8(p.gx, k), s));
                        ay = _mm256_add_ps(ay, _mm256_mul_ps(half8(p.gy, k), s));
                        az = _mm256_add_ps(az, _mm256_mul_ps(half8(p.gz, k), s));
                    },
                )
            });
            let [x, y, z, ..] = hsum8([ax, ay, az, z, z, z, z, z]);
            Vec3::new(x, y, z)
        }
    }

    /// AVX2 `viscosity_sum` (see the AVX-512 one). Not a `target_feature`
    /// function, so that it always inlines (see [`density_rate`]).
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`), run inside a function
    /// compiled for them; every index of the list lies inside `v` and `kk`
    /// (unless empty).
    #[inline(always)]
    pub unsafe fn viscosity_sum(
        p: Pairs<'_>,
        v: &[Vec3],
        kk: &[f32],
        vi: Vec3,
        ki: f32,
    ) -> (Vec3, Vec3, f32) {
        // SAFETY: forwarded; rows only where they stay inside `v`.
        unsafe {
            if (p.hi as usize) < v.len() {
                viscosity_sum_rows(p, v, kk, vi, ki)
            } else {
                viscosity_sum_gathered(p, v, kk, vi, ki)
            }
        }
    }

    /// [`viscosity_sum`] with gathers, out of line: only the lists of the few
    /// chunks whose candidates reach the last particle take it, and the
    /// common path inlines into the pass without it.
    ///
    /// # Safety
    /// As [`viscosity_sum`].
    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx2,fma,f16c,popcnt")]
    unsafe fn viscosity_sum_gathered(
        p: Pairs<'_>,
        v: &[Vec3],
        kk: &[f32],
        vi: Vec3,
        ki: f32,
    ) -> (Vec3, Vec3, f32) {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let warm = !kk.is_empty();
        let (vx, vy, vz) = (
            _mm256_set1_ps(vi.x),
            _mm256_set1_ps(vi.y),
            _mm256_set1_ps(vi.z),
        );
        let vki = _mm256_set1_ps(ki);
        let z = _mm256_setzero_ps();
        let (mut ax, mut ay, mut az) = (z, z, z);
        let (mut px, mut py, mut pz) = (z, z, z);
        let mut rate = z;
        let mut k = 0;
        while k < n {
            let lanes = tail(n - k);
            // SAFETY: the indices loaded as `load_index` requires, whole blocks inside
            // the padded pair arrays (checked above); gathered indices are list entries.
            unsafe {
                let (ux, uy, uz) = gathered3(&p, v, k, lanes);
                let gx = load_half(p.gx, k, lanes);
                let gy = load_half(p.gy, k, lanes);
                let gz = load_half(p.gz, k, lanes);
                let c = load_half(p.cv, k, lanes);
                let vg = rate_terms(vx, vy, vz, ux, uy, uz, gx, gy, gz);
                rate = _mm256_add_ps(rate, vg);
                let f = _mm256_mul_ps(vg, c);
                ax = _mm256_add_ps(ax, _mm256_mul_ps(gx, f));
                ay = _mm256_add_ps(ay, _mm256_mul_ps(gy, f));
                az = _mm256_add_ps(az, _mm256_mul_ps(gz, f));
                if warm {
                    let kj =
                        _mm256_and_ps(scalars(kk, &indices(&p, k)), _mm256_castsi256_ps(lanes));
                    let s = _mm256_add_ps(vki, kj);
                    px = _mm256_add_ps(px, _mm256_mul_ps(gx, s));
                    py = _mm256_add_ps(py, _mm256_mul_ps(gy, s));
                    pz = _mm256_add_ps(pz, _mm256_mul_ps(gz, s));
                }
            }
            k += 8;
        }
        let [ax, ay, az, px, py, pz, rate, _] = hsum8([ax, ay, az, px, py, pz, rate, z]);
        (Vec3::new(ax, ay, az), Vec3::new(px, py, pz), rate)
    }

    /// [`viscosity_sum`] with the neighbour velocities read as rows
    /// (`p.hi < v.len()`), whole blocks unmasked (see [`blocks`]).
    ///
    /// # Safety
    /// As [`viscosity_sum`]; `p.hi < v.len()`.
    #[inline(always)]
    unsafe fn viscosity_sum_rows(
        p: Pairs<'_>,
        v: &[Vec3],
        kk: &[f32],
        vi: Vec3,
        ki: f32,
    ) -> (Vec3, Vec3, f32) {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        let warm = !kk.is_empty();
        // SAFETY: AVX2 as the caller runs; the indices read as `indices`
        // requires, the pairs in whole blocks inside the padded arrays
        // (checked above); rows as `rows3` requires (every index below
        // `p.hi` < `v.len()`), `kk` at indices below `p.hi` too.
        unsafe {
            let (vx, vy, vz) = (
                _mm256_set1_ps(vi.x),
                _mm256_set1_ps(vi.y),
                _mm256_set1_ps(vi.z),
            );
            let vki = _mm256_set1_ps(ki);
            let z = _mm256_setzero_ps();
            let (mut ax, mut ay, mut az) = (z, z, z);
            let (mut px, mut py, mut pz) = (z, z, z);
            let mut rate = z;
            by_index!(p, |idx, base| {
                let vb = (v.as_ptr() as *const f32).add(3 * base);
                // Not dereferenced unless `warm` (then `kk` covers the list).
                let kb = kk.as_ptr().wrapping_add(base);
                blocks(
                    n,
                    #[inline(always)]
                    |k, mask| {
                        let js = idx.at(k);
                        let (ux, uy, uz) = rows3(vb, &js);
                        let (gx, gy, gz) = (half8(p.gx, k), half8(p.gy, k), half8(p.gz, k));
                        let c = half8(p.cv, k);
                        let vg = keep(rate_terms(vx, vy, vz, ux, uy, uz, gx, gy, gz), mask);
                        rate = _mm256_add_ps(rate, vg);
                        let f = _mm256_mul_ps(vg, c);
                        ax = _mm256_add_ps(ax, _mm256_mul_ps(gx, f));
                        ay = _mm256_add_ps(ay, _mm256_mul_ps(gy, f));
                        az = _mm256_add_ps(az, _mm256_mul_ps(gz, f));
                        if warm {
                            let s = keep(_mm256_add_ps(vki, scalars_at(kb, &js)), mask);
                            px = _mm256_add_ps(px, _mm256_mul_ps(gx, s));
                            py = _mm256_add_ps(py, _mm256_mul_ps(gy, s));
                            pz = _mm256_add_ps(pz, _mm256_mul_ps(gz, s));
                        }
                    },
                )
            });
            let [ax, ay, az, px, py, pz, rate, _] = hsum8([ax, ay, az, px, py, pz, rate, z]);
            (Vec3::new(ax, ay, az), Vec3::new(px, py, pz), rate)
        }
    }

    /// Eight 16-byte rows at `p + stride · j` (in floats) as four vectors of
    /// components (a 4 × 4 transpose per 128-bit half, see [`rows3`]).
    ///
    /// # Safety
    /// AVX as the caller runs; every 16 bytes from `p.add(stride * j)` are readable.
    #[inline(always)]
    unsafe fn rows4(
        p: *const f32,
        stride: usize,
        j: &[usize; 8],
    ) -> (__m256, __m256, __m256, __m256) {
        // SAFETY: as the caller promises.
        unsafe { crate::lanes8::transpose_rows4(|l| _mm_loadu_ps(p.add(stride * j[l]))) }
    }

    /// The pair sums of `forces::integrate_forces`' full loop (viscosity,
    /// the fused pressure warm start if `kk` is not empty, the density rate,
    /// and XSPH and surface tension as `c` asks) over one particle's list,
    /// 8 pairs at a time, with neighbour positions, velocities and
    /// (Σ V∇W, density) read as rows. Returns (Σ of the pair accelerations
    /// visc·a_visc − a_pressure + γ·a_tension, m/s²; the XSPH sum
    /// Σ (v_j − v_i) W_ij, m/s⁴; the density rate, 1/s); the rate in the
    /// operations and lane order of [`density_rate`], so bitwise its value.
    ///
    /// Not a `target_feature` function, so that it inlines into its pass.
    ///
    /// # Safety
    /// AVX2, FMA, F16C and POPCNT (see `simd::isa`), run inside a function
    /// compiled for them; every index of the list lies below `p.hi`, and
    /// `p.hi` < `v.len()` = `x.len()` = `local.len()` (= `kk.len()` unless empty).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn tension_sum(
        p: Pairs<'_>,
        x: &[Vec3],
        v: &[Vec3],
        local: &[Local],
        kk: &[f32],
        i: usize,
        ki: f32,
        c: &TensionConsts,
    ) -> (Vec3, Vec3, f32) {
        let n = p.len();
        assert!(p.padded(), "pair arrays without their padding");
        assert!((p.hi as usize) < v.len() && v.len() == x.len() && x.len() == local.len());
        let warm = !kk.is_empty();
        let tension = c.gamma != 0.0;
        let (xi, vi, li) = (x[i], v[i], local[i]);
        // SAFETY: AVX2 as the caller runs; the indices read as `indices`
        // requires, the pairs in whole blocks inside the padded arrays
        // (checked above); rows of x, v and local at indices below `p.hi`
        // < their length (checked), so element j + 1 exists for `rows3`,
        // and a `Local` row (grad_f, density) is its first 16 bytes.
        unsafe {
            let set = |a: f32| _mm256_set1_ps(a);
            let (vx, vy, vz) = (set(vi.x), set(vi.y), set(vi.z));
            let (px, py, pz) = (set(xi.x), set(xi.y), set(xi.z));
            let (nx, ny, nz) = (
                set(c.h * li.grad_f.x),
                set(c.h * li.grad_f.y),
                set(c.h * li.grad_f.z),
            );
            let (vh, rho_i, vki) = (set(c.h), set(li.density), set(ki));
            let (visc, gamma, mass) = (set(c.visc), set(c.gamma), set(c.mass));
            let (inv_h, wk, ck, cc) = (set(c.inv_h), set(c.w_k), set(c.c_k), set(c.c_c));
            let (one, two, half, six) = (set(1.0), set(2.0), set(0.5), set(6.0));
            let tiny = set(1e-12);
            let z = _mm256_setzero_ps();
            let (mut ax, mut ay, mut az) = (z, z, z);
            let (mut sx, mut sy, mut sz) = (z, z, z);
            let mut rate = z;
            let lstride = std::mem::size_of::<Local>() / 4;
            by_index!(p, |idx, base| {
                let vb = (v.as_ptr() as *const f32).add(3 * base);
                let xb = (x.as_ptr() as *const f32).add(3 * base);
                let lb = (local.as_ptr() as *const f32).add(lstride * base);
                // Not dereferenced unless `warm` (then `kk` covers the list).
                let kb = kk.as_ptr().wrapping_add(base);
                blocks(
                    n,
                    #[inline(always)]
                    |k, mask| {
                        let js = idx.at(k);
                        let (ux, uy, uz) = rows3(vb, &js);
                        let (gx, gy, gz) = (half8(p.gx, k), half8(p.gy, k), half8(p.gz, k));
                        let cv = half8(p.cv, k);
                        let vg = keep(rate_terms(vx, vy, vz, ux, uy, uz, gx, gy, gz), mask);
                        rate = _mm256_add_ps(rate, vg);
                        // Viscosity minus the warm start's pressure, both along g.
                        let mut f = _mm256_mul_ps(_mm256_mul_ps(vg, cv), visc);
                        if warm {
                            let s = keep(_mm256_add_ps(vki, scalars_at(kb, &js)), mask);
                            f = _mm256_sub_ps(f, s);
                        }
                        ax = _mm256_fmadd_ps(gx, f, ax);
                        ay = _mm256_fmadd_ps(gy, f, ay);
                        az = _mm256_fmadd_ps(gz, f, az);
                        if !(c.xsph || tension) {
                            return;
                        }
                        let (qx, qy, qz) = rows3(xb, &js);
                        let (dx, dy, dz) = (
                            _mm256_sub_ps(px, qx),
                            _mm256_sub_ps(py, qy),
                            _mm256_sub_ps(pz, qz),
                        );
                        let r = _mm256_sqrt_ps(sq3(dx, dy, dz));
                        if c.xsph {
                            // W(r): k(6q²(q − 1) + 1) for q ≤ 1/2, 2k(1 − q)³ beyond.
                            let q = _mm256_mul_ps(r, inv_h);
                            let a = _mm256_sub_ps(one, q);
                            let near = _mm256_fmadd_ps(
                                _mm256_mul_ps(six, _mm256_mul_ps(q, q)),
                                _mm256_sub_ps(q, one),
                                one,
                            );
                            let far = _mm256_mul_ps(two, _mm256_mul_ps(_mm256_mul_ps(a, a), a));
                            let w =
                                _mm256_blendv_ps(far, near, _mm256_cmp_ps::<_CMP_LE_OQ>(q, half));
                            let w = keep(_mm256_mul_ps(wk, w), mask);
                            // Σ (v_j − v_i) W_ij.
                            sx = _mm256_fmadd_ps(_mm256_sub_ps(ux, vx), w, sx);
                            sy = _mm256_fmadd_ps(_mm256_sub_ps(uy, vy), w, sy);
                            sz = _mm256_fmadd_ps(_mm256_sub_ps(uz, vz), w, sz);
                        }
                        if tension {
                            let (mx, my, mz, rho_j) = rows4(lb, lstride, &js);
                            // K_ij = 2ρ0/(ρ_i + ρ_j) (densities as ratios).
                            let kij = _mm256_div_ps(two, _mm256_add_ps(rho_i, rho_j));
                            // C(r) = k((h − r) r)³ beyond h/2, k(2((h − r) r)³ − h⁶/64) within.
                            let hr = _mm256_mul_ps(_mm256_sub_ps(vh, r), r);
                            let hr3 = _mm256_mul_ps(_mm256_mul_ps(hr, hr), hr);
                            let inner = _mm256_fmsub_ps(two, hr3, cc);
                            let far = _mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_add_ps(r, r), vh);
                            let cr = _mm256_mul_ps(ck, _mm256_blendv_ps(inner, hr3, far));
                            let cr = _mm256_and_ps(cr, _mm256_cmp_ps::<_CMP_GT_OQ>(r, z));
                            // Cohesion m C(r) x_ij/r and curvature n_i − n_j (n = h Σ V∇W).
                            let s = _mm256_div_ps(_mm256_mul_ps(mass, cr), _mm256_max_ps(r, tiny));
                            let t = keep(_mm256_mul_ps(kij, gamma), mask);
                            let tx = _mm256_fmadd_ps(dx, s, _mm256_fnmadd_ps(vh, mx, nx));
                            let ty = _mm256_fmadd_ps(dy, s, _mm256_fnmadd_ps(vh, my, ny));
                            let tz = _mm256_fmadd_ps(dz, s, _mm256_fnmadd_ps(vh, mz, nz));
                            ax = _mm256_fnmadd_ps(tx, t, ax);
                            ay = _mm256_fnmadd_ps(ty, t, ay);
                            az = _mm256_fnmadd_ps(tz, t, az);
                        }
                    },
                )
            });
            let [ax, ay, az, sx, sy, sz, rate, _] = hsum8([ax, ay, az, sx, sy, sz, rate, z]);
            (Vec3::new(ax, ay, az), Vec3::new(sx, sy, sz), rate)
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use std::arch::x86_64::*;

    #[test]
    fn joint_lane_sums_match_single_ones_bitwise() {
        if isa() != Isa::Avx512 {
            return;
        }
        let mut s = 99u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Mixed magnitudes, so a different order of additions rounds differently.
            let u = (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            u * 10f32.powi(((s >> 20) % 7) as i32 - 3)
        };
        let mut differs_from_serial = 0;
        for _ in 0..200 {
            let lanes: Vec<[f32; 16]> = (0..8).map(|_| std::array::from_fn(|_| rnd())).collect();
            // SAFETY: AVX-512F checked above; 16-float arrays.
            let (joint, single) = unsafe {
                let v: [__m512; 8] = std::array::from_fn(|k| _mm512_loadu_ps(lanes[k].as_ptr()));
                (hsum8(v), v.map(|x| hsum(x)))
            };
            for k in 0..8 {
                assert_eq!(joint[k].to_bits(), single[k].to_bits(), "vector {k}");
                let exact: f64 = lanes[k].iter().map(|&x| x as f64).sum();
                let scale: f64 = lanes[k].iter().map(|&x| x.abs() as f64).sum();
                assert!(
                    (joint[k] as f64 - exact).abs() <= 1e-6 * scale,
                    "vector {k}"
                );
                let serial: f32 = lanes[k].iter().sum();
                differs_from_serial += (serial != joint[k]) as usize;
            }
        }
        // The data can tell orders apart (else the bitwise check proves nothing).
        assert!(differs_from_serial > 100, "{differs_from_serial}");
    }

    /// The AVX2 joint lane sums against single ones, as above for AVX-512.
    #[test]
    fn avx2_joint_lane_sums_match_single_ones_bitwise() {
        if crate::isa::detected() < Isa::Avx2 {
            return;
        }
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            u * 10f32.powi(((s >> 20) % 7) as i32 - 3)
        };
        let mut differs_from_serial = 0;
        for _ in 0..400 {
            let lanes: Vec<[f32; 8]> = (0..8).map(|_| std::array::from_fn(|_| rnd())).collect();
            // SAFETY: AVX2 checked above; 8-float arrays.
            let (joint, single) = unsafe {
                let v: [__m256; 8] = std::array::from_fn(|k| _mm256_loadu_ps(lanes[k].as_ptr()));
                (super::avx2::hsum8(v), v.map(|x| super::avx2::hsum(x)))
            };
            for k in 0..8 {
                assert_eq!(joint[k].to_bits(), single[k].to_bits(), "vector {k}");
                let exact: f64 = lanes[k].iter().map(|&x| x as f64).sum();
                let scale: f64 = lanes[k].iter().map(|&x| x.abs() as f64).sum();
                assert!(
                    (joint[k] as f64 - exact).abs() <= 1e-6 * scale,
                    "vector {k}: {} vs {exact}",
                    joint[k]
                );
                let serial: f32 = lanes[k].iter().sum();
                differs_from_serial += (serial != joint[k]) as usize;
            }
        }
        assert!(differs_from_serial > 100, "{differs_from_serial}");
    }

    /// The hit compaction table: each entry lists the set bits' lanes in order.
    #[test]
    fn compaction_table_lists_set_lanes_in_order() {
        for (m, &v) in super::avx2::COMPACT.iter().enumerate() {
            let want: Vec<u32> = (0..8).filter(|l| m & (1 << l) != 0).collect();
            let got: Vec<u32> = (0..want.len()).map(|k| (v >> (4 * k)) & 0xf).collect();
            assert_eq!(got, want, "mask {m:08b}");
        }
    }
}
