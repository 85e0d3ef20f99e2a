//! AVX-512 versions of the hot pair loops (neighbour-list build, the
//! density-rate and pressure passes), selected at run time with
//! [`avx512`]; the scalar loops in `neighbors` and `pressure` are the
//! reference and the fallback. Each particle's sum runs over its list in
//! 16-lane blocks and is reduced in a fixed lane order, so results do not
//! depend on the number of threads (they differ from the scalar path in
//! the last bits, as any reordered float sum does).

/// Whether the AVX-512F loops can run on this CPU (detected once; they are
/// compiled with POPCNT too, which every AVX-512 CPU has: the filters count
/// their hits per block, and without it the count is a dozen shifts and
/// adds), unless
/// the environment variable `FERROFLOW_SPH_SCALAR` is set: then the scalar
/// reference loops run everywhere (to test them on machines with AVX-512:
/// `FERROFLOW_SPH_SCALAR=1 cargo test --release -p ferroflow-nodes sph`).
#[inline]
pub fn avx512() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        let scalar = std::env::var_os("FERROFLOW_SPH_SCALAR").is_some();
        #[cfg(target_arch = "x86_64")]
        {
            !scalar
                && std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("popcnt")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = scalar;
            false
        }
    })
}

/// Candidates within the support radius of one particle, compacted as
/// struct of arrays: offsets d = x_i − x_j (their indices go straight to
/// the neighbour list). Buffers keep 16 slots of slack for full-width stores.
#[derive(Default)]
pub struct Hits {
    pub dx: Vec<f32>,
    pub dy: Vec<f32>,
    pub dz: Vec<f32>,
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
    /// use, so each has one call site and inlines.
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
    ) -> (f32, Vec3, f32) {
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
        (c.kv * w, Vec3::new(gx, gy, gz), sq)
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

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use std::arch::x86_64::*;

    #[test]
    fn joint_lane_sums_match_single_ones_bitwise() {
        if !avx512() {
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
}
