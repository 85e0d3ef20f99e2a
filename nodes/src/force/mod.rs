//! `magnetic_force`: the Kelvin force density f = μ0 (M·∇)H at each particle
//! (paper Eq. 9–11), for SPH's `force` input (N/m³; SPH adds f/ρ).
//!
//! Sign: the paper writes F = −∇φ with φ = μ|H|²/2 (Eq. 9–10), which would
//! push the fluid out of strong field. Rosensweig's Kelvin force is
//! f = μ0 (M·∇)H, which for a linear fluid is +μ0 χ ∇(H²/2) and for M ∥ H is
//! μ0 M ∇|H|: the fluid is pulled toward stronger field, toward the magnet.
//! We compute f = μ0 J M with J the symmetrized SPH gradient of H
//! (∇×H = 0 makes (M·∇)H = (∇H)ᵀM; symmetrizing removes the discrete curl).
//!
//! The gradient (Eq. 11 uses Σ_j m_j φ_j/ρ_j ∇w_ij with the kernel of Eq. 8)
//! is taken in difference form, Σ_j V_j (H_j − H_i) ⊗ ∇w_ij, and by default
//! renormalized with the inverse of L_i = Σ_j V_j ∇w_ij ⊗ (x_j − x_i) so it is
//! exact for linear fields even where the neighbourhood is cut by the free
//! surface. Surface levitation: the plain sum of Eq. 11 does not vanish for a
//! constant field when a particle misses neighbours, which at the free
//! surface gives a large spurious force along the surface normal — the
//! reported levitation of body-force models. The difference form removes the
//! constant part and the correction the linear part, so surface particles feel
//! the force of the smooth field only. What a body force cannot represent is
//! the magnetic normal traction μ0 M_n²/2 at the interface (the drive of the
//! Rosensweig instability): the `sph` node adds it at the free surface when
//! given the magnetization (`sph::traction`), else it is left to the
//! procedural spikes.

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::isa::{Isa, isa};
use crate::magnets::MU0;

/// Settings of the force computation.
#[derive(Clone, Copy, Debug)]
pub struct ForceSettings {
    /// Kernel radius h of Eq. 8, m.
    pub radius: f64,
    /// Renormalize the gradient (exact for linear fields).
    pub correct: bool,
}

/// Lanes of the AVX2 loops.
const LANES: usize = 8;

/// Zeros after the sorted SoA arrays: the AVX2 filter reads three vectors
/// from the start of every run, however short.
const PAD: usize = 3 * LANES;

/// Sub-cells per column cell along x: a particle's neighbour window along
/// x is its own sub-cell and [`SUB`] on either side, 2h + h/8 instead of
/// the 3h of three whole cells.
const SUB: usize = 8;

/// Sorted particles per parallel task (big enough to amortize a task, small
/// enough that both cores stay busy to the end).
const CHUNK: usize = 512;

/// The particles binned for one force pass: columns of side ≥ h across y
/// and z, each cut into sub-cells of side/[`SUB`] along x, numbered x fastest,
/// so the particles within ±h of x in one column are one contiguous run of
/// the sorted arrays. A particle's neighbours are then at most 9 runs.
/// Sorted by a stable counting sort, so a particle's neighbours, and the
/// order its sums visit them in, do not depend on the thread count.
#[derive(Default)]
struct Binned {
    /// Positions and volumes in sorted order, SoA (the neighbour filter
    /// reads 8 candidates at a time), [`PAD`] zeros of padding.
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    v: Vec<f32>,
    /// Per sorted slot `[x, y, z, 0, Hx, Hy, Hz, 0]`: one 32-byte load gives
    /// a neighbour's offset and field difference.
    rec: Vec<[f32; 8]>,
    /// Sorted slot → particle index.
    order: Vec<u32>,
    /// Scratch of the sort: each particle's sub-cell, each sub-cell's next free slot.
    keys: Vec<u32>,
    next: Vec<u32>,
    /// Particle index → sorted slot.
    slot: Vec<u32>,
    /// First slot of each sub-cell (and one past the last), sub-cells numbered
    /// ((column z · ny + column y) · nsx + sub-cell x).
    starts: Vec<u32>,
    lo: Vec3,
    /// Inverse of the column side across y and z (the side ≥ the search reach), 1/m.
    inv_side: f32,
    /// Inverse of the sub-cell side along x, 1/m.
    inv_sub: f32,
    ny: usize,
    nz: usize,
    nsx: usize,
}

impl Binned {
    /// Bins `positions` (with their volumes and H) for a search reach
    /// `reach`, reusing this value's buffers.
    fn fill(&mut self, positions: &[Vec3], volumes: &[f32], h: &[Vec3], reach: f32) {
        let n = positions.len();
        let empty = || (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        let (lo, hi) = positions
            .par_iter()
            .fold(empty, |(a, b), p| (a.min(*p), b.max(*p)))
            .reduce(empty, |(a, b), (c, d)| (a.min(c), b.max(d)));
        let (lo, hi) = if n == 0 {
            (Vec3::ZERO, Vec3::ZERO)
        } else {
            (lo, hi)
        };
        let ext = (hi - lo).max(Vec3::splat(reach));
        // Never more than ~8 sub-cells per particle (scattered particles):
        // SUB · ext³/side³ ≤ 8 n.
        let min_side = (SUB as f32 * ext.element_product() / (8.0 * n.max(1) as f32)).cbrt();
        // 1/side rounded may make the effective side an ulp short of `reach`:
        // the reach already has a margin of 1e-4 for that.
        let side = reach.max(min_side).max(f32::MIN_POSITIVE);
        let count = |e: f32, inv: f32| (e * inv) as usize + 1;
        self.lo = lo;
        self.inv_side = 1.0 / side;
        self.inv_sub = SUB as f32 / side;
        self.ny = count(ext.y, self.inv_side);
        self.nz = count(ext.z, self.inv_side);
        self.nsx = count(ext.x, self.inv_sub);
        let (ny, nsx) = (self.ny, self.nsx);
        let mut keys = std::mem::take(&mut self.keys);
        let this = &*self;
        positions
            .par_iter()
            .map(|p| {
                let (cy, cz) = this.column(*p);
                ((cz * ny + cy) * nsx + this.sub_cell(p.x)) as u32
            })
            .collect_into_vec(&mut keys);
        let starts = &mut self.starts;
        starts.clear();
        starts.resize(self.ny * self.nz * self.nsx + 1, 0);
        for &k in &keys {
            starts[k as usize + 1] += 1;
        }
        for i in 1..starts.len() {
            starts[i] += starts[i - 1];
        }
        self.next.clear();
        self.next.extend_from_slice(starts);
        self.order.resize(n, 0);
        self.slot.resize(n, 0);
        for (i, &k) in keys.iter().enumerate() {
            let s = self.next[k as usize];
            self.next[k as usize] += 1;
            self.order[s as usize] = i as u32;
            self.slot[i] = s;
        }
        self.keys = keys;
        let order = &self.order;
        let gather = |out: &mut Vec<f32>, f: &(dyn Fn(usize) -> f32 + Sync)| {
            order
                .par_iter()
                .map(|&i| f(i as usize))
                .collect_into_vec(out);
            out.extend_from_slice(&[0.0; PAD]);
        };
        gather(&mut self.x, &|i| positions[i].x);
        gather(&mut self.y, &|i| positions[i].y);
        gather(&mut self.z, &|i| positions[i].z);
        gather(&mut self.v, &|i| volumes[i]);
        order
            .par_iter()
            .map(|&i| {
                let (p, f) = (positions[i as usize], h[i as usize]);
                [p.x, p.y, p.z, 0.0, f.x, f.y, f.z, 0.0]
            })
            .collect_into_vec(&mut self.rec);
    }

    /// Column (y, z) of a position, clamped to the grid (the saturating
    /// float → int cast floors every coordinate ≥ 0 and sends the rest to 0).
    fn column(&self, p: Vec3) -> (usize, usize) {
        let c = |v: f32, lo: f32, n: usize| (((v - lo) * self.inv_side) as usize).min(n - 1);
        (c(p.y, self.lo.y, self.ny), c(p.z, self.lo.z, self.nz))
    }

    /// Sub-cell along x of coordinate `x`, clamped to the grid.
    fn sub_cell(&self, x: f32) -> usize {
        (((x - self.lo.x) * self.inv_sub) as usize).min(self.nsx - 1)
    }

    /// The slot ranges that hold every particle within `reach` of slot `k`
    /// (and some a little farther): per column of the 3 × 3 around its own,
    /// the sub-cells from [`SUB`] before its own to [`SUB`] after, which
    /// cover x ± reach. Fixed order: z, then y, then x. Returns how many of
    /// `runs` it filled.
    fn runs(&self, k: usize, runs: &mut [(u32, u32); 9]) -> usize {
        let p = Vec3::new(self.x[k], self.y[k], self.z[k]);
        let (cy, cz) = self.column(p);
        let c = self.sub_cell(p.x);
        let (a, b) = (c.saturating_sub(SUB), (c + SUB + 1).min(self.nsx));
        let mut n = 0;
        for z in cz.saturating_sub(1)..(cz + 2).min(self.nz) {
            for y in cy.saturating_sub(1)..(cy + 2).min(self.ny) {
                let base = (z * self.ny + y) * self.nsx;
                let (lo, hi) = (self.starts[base + a], self.starts[base + b]);
                runs[n] = (lo, hi);
                n += (lo < hi) as usize;
            }
        }
        n
    }
}

/// The 15 neighbour sums of one particle i, over j with s = V_j (1 − r²/h²)²
/// (zero beyond h), e = x_j − x_i, dH = H_j − H_i:
/// `[Σ s eₐe_b for ab = xx xy xz yy yz zz, Σ s eₐ dH_b for ab = xx xy xz yx … zz]`.
type Sums = [f32; 15];

/// Per-task scratch of the neighbour filter: the slots within h of the
/// current particle and their weights s, in visiting order.
#[derive(Default)]
struct Hits {
    slot: Vec<u32>,
    w: Vec<f32>,
}

impl Hits {
    /// Room for every candidate of `runs` plus a full vector of slack.
    fn reserve(&mut self, runs: &[(u32, u32)]) {
        let need = runs.iter().map(|(a, b)| (b - a) as usize).sum::<usize>() + LANES;
        if self.slot.len() < need {
            self.slot.resize(need, 0);
            self.w.resize(need, 0.0);
        }
    }
}

/// [`Sums`] in plain code: a branch-free filter that keeps the slots within
/// h, then the sums over those, one neighbour at a time.
fn sums_scalar(b: &Binned, k: usize, runs: &[(u32, u32)], inv_h2: f32, hits: &mut Hits) -> Sums {
    hits.reserve(runs);
    let (xi, yi, zi) = (b.x[k], b.y[k], b.z[k]);
    let mut n = 0;
    for &(lo, hi) in runs {
        for j in lo as usize..hi as usize {
            let (ex, ey, ez) = (b.x[j] - xi, b.y[j] - yi, b.z[j] - zi);
            let q = 1.0 - (ex * ex + ey * ey + ez * ez) * inv_h2;
            hits.slot[n] = j as u32;
            hits.w[n] = q * q * b.v[j];
            n += (q > 0.0) as usize;
        }
    }
    let ri = b.rec[k];
    let mut s = [0.0f32; 15];
    for (&j, &w) in hits.slot[..n].iter().zip(&hits.w[..n]) {
        let r = b.rec[j as usize];
        let (ex, ey, ez) = (r[0] - ri[0], r[1] - ri[1], r[2] - ri[2]);
        let (dx, dy, dz) = (r[4] - ri[4], r[5] - ri[5], r[6] - ri[6]);
        let (wx, wy, wz) = (w * ex, w * ey, w * ez);
        s[0] += wx * ex;
        s[1] += wx * ey;
        s[2] += wx * ez;
        s[3] += wy * ey;
        s[4] += wy * ez;
        s[5] += wz * ez;
        s[6] += wx * dx;
        s[7] += wx * dy;
        s[8] += wx * dz;
        s[9] += wy * dx;
        s[10] += wy * dy;
        s[11] += wy * dz;
        s[12] += wz * dx;
        s[13] += wz * dy;
        s[14] += wz * dz;
    }
    s
}

#[cfg(target_arch = "x86_64")]
use crate::lanes8::PACK;

/// [`Sums`] with AVX2 + FMA. The filter tests 8 consecutive slots of a run
/// at once and packs the ones within h (slot and weight) to the front of
/// the hit list; most candidates of the 9 runs are farther than h, so the
/// sums then run over hits only: per hit one 32-byte record load gives
/// (e, dH), and three FMAs of eₐ·(w e, w dH) add a row of L and of G (two
/// sets of accumulators alternate to hide the FMA latency; they are added
/// at the end in a fixed order).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
fn sums_avx2(b: &Binned, k: usize, runs: &[(u32, u32)], inv_h2: f32, hits: &mut Hits) -> Sums {
    use std::arch::x86_64::*;
    hits.reserve(runs);
    let n = b.v.len() - PAD;
    let xi = _mm256_set1_ps(b.x[k]);
    let yi = _mm256_set1_ps(b.y[k]);
    let zi = _mm256_set1_ps(b.z[k]);
    let vinv_h2 = _mm256_set1_ps(inv_h2);
    let one = _mm256_set1_ps(1.0);
    let zero = _mm256_setzero_ps();
    let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let mut count = 0usize;
    macro_rules! filter {
        ($j:expr, $hi:expr) => {{
            let j: usize = $j;
            debug_assert!(j + LANES <= n + PAD);
            macro_rules! ld {
                // SAFETY: j < the run's start + 3 LANES (or < its end) ≤ n + 2 LANES,
                // and the SoA arrays hold n + PAD floats.
                ($a:expr) => {
                    unsafe { _mm256_loadu_ps($a.as_ptr().add(j)) }
                };
            }
            let ex = _mm256_sub_ps(ld!(b.x), xi);
            let ey = _mm256_sub_ps(ld!(b.y), yi);
            let ez = _mm256_sub_ps(ld!(b.z), zi);
            let r2 = _mm256_fmadd_ps(ez, ez, _mm256_fmadd_ps(ey, ey, _mm256_mul_ps(ex, ex)));
            let q = _mm256_fnmadd_ps(r2, vinv_h2, one);
            // Lanes at or past the run's end are dead (all of them when j ≥ end).
            let tail = _mm256_cmpgt_epi32(_mm256_set1_epi32($hi as i32 - j as i32), iota);
            let live = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(q, zero),
                _mm256_castsi256_ps(tail),
            );
            let bits = _mm256_movemask_ps(live) as usize;
            let w = _mm256_mul_ps(_mm256_mul_ps(q, q), ld!(b.v));
            // SAFETY: PACK has 256 rows of 8 i32.
            let perm = unsafe { _mm256_loadu_si256(PACK[bits].as_ptr().cast()) };
            let slots = _mm256_add_epi32(_mm256_set1_epi32(j as i32), iota);
            // SAFETY: count + 8 ≤ the candidates so far + LANES ≤ the
            // lists' length (`reserve`).
            unsafe {
                _mm256_storeu_si256(
                    hits.slot.as_mut_ptr().add(count).cast(),
                    _mm256_permutevar8x32_epi32(slots, perm),
                );
                _mm256_storeu_ps(
                    hits.w.as_mut_ptr().add(count),
                    _mm256_permutevar8x32_ps(w, perm),
                );
            }
            count += bits.count_ones() as usize;
        }};
    }
    for &(lo, hi) in runs {
        let (lo, hi) = (lo as usize, hi as usize);
        // A run holds ~17 candidates (4 particles per mm of column at 1 mm
        // spacing over 2h + h/8): always three vectors, masked, so that no
        // branch depends on the run's length; longer runs go on after.
        filter!(lo, hi);
        filter!(lo + LANES, hi);
        filter!(lo + 2 * LANES, hi);
        let mut j = lo + 3 * LANES;
        while j < hi {
            filter!(j, hi);
            j += LANES;
        }
    }
    // SAFETY: k < n, a record is 8 floats.
    let ri = unsafe { _mm256_loadu_ps(b.rec[k].as_ptr()) };
    let mut acc = [zero; 6];
    let mut t = 0;
    macro_rules! hit {
        ($t:expr, $a:expr) => {{
            let j = hits.slot[$t] as usize;
            let r = &b.rec[j];
            // SAFETY: a record is 8 floats.
            let d = _mm256_sub_ps(unsafe { _mm256_loadu_ps(r.as_ptr()) }, ri);
            let wd = _mm256_mul_ps(_mm256_set1_ps(hits.w[$t]), d);
            let ex = _mm256_sub_ps(_mm256_set1_ps(r[0]), xi);
            let ey = _mm256_sub_ps(_mm256_set1_ps(r[1]), yi);
            let ez = _mm256_sub_ps(_mm256_set1_ps(r[2]), zi);
            acc[$a] = _mm256_fmadd_ps(ex, wd, acc[$a]);
            acc[$a + 1] = _mm256_fmadd_ps(ey, wd, acc[$a + 1]);
            acc[$a + 2] = _mm256_fmadd_ps(ez, wd, acc[$a + 2]);
        }};
    }
    while t + 2 <= count {
        hit!(t, 0);
        hit!(t + 1, 3);
        t += 2;
    }
    if t < count {
        hit!(t, 0);
    }
    let mut rows = [[0.0f32; 8]; 3];
    for (a, row) in rows.iter_mut().enumerate() {
        // SAFETY: a row is 8 floats.
        unsafe { _mm256_storeu_ps(row.as_mut_ptr(), _mm256_add_ps(acc[a], acc[a + 3])) };
    }
    let [x, y, z] = rows;
    [
        x[0], x[1], x[2], y[1], y[2], z[2], // L: e e
        x[4], x[5], x[6], y[4], y[5], y[6], z[4], z[5], z[6], // G: e dH
    ]
}

/// μ0 J_sym M from one particle's [`Sums`], in f64; `k` = 945/(32π h⁵)
/// turns them into L and G of the poly6 gradient (Eq. 8) in SI units.
fn force_from_sums(s: &Sums, k: f64, m: Vec3, correct: bool) -> Vec3 {
    let f = |i: usize| k * s[i] as f64;
    // L_ab = Σ V ∇ₐw e_b (symmetric), G_ab = Σ V ∇ₐw dH_b.
    let (lxx, lxy, lxz, lyy, lyz, lzz) = (f(0), f(1), f(2), f(3), f(4), f(5));
    let g = [
        [f(6), f(7), f(8)],
        [f(9), f(10), f(11)],
        [f(12), f(13), f(14)],
    ];
    // g = L J (J_ab = ∂_a H_b), so J = L⁻¹ g where L is well conditioned;
    // L⁻¹ = cofactors / det, symmetric like L.
    let c = [
        [
            lyy * lzz - lyz * lyz,
            lxz * lyz - lxy * lzz,
            lxy * lyz - lxz * lyy,
        ],
        [0.0, lxx * lzz - lxz * lxz, lxy * lxz - lxx * lyz],
        [0.0, 0.0, lxx * lyy - lxy * lxy],
    ];
    let det = lxx * c[0][0] + lxy * c[0][1] + lxz * c[0][2];
    let jac = if correct && det.abs() > 1e-3 {
        let r = 1.0 / det;
        let inv = [
            [c[0][0] * r, c[0][1] * r, c[0][2] * r],
            [c[0][1] * r, c[1][1] * r, c[1][2] * r],
            [c[0][2] * r, c[1][2] * r, c[2][2] * r],
        ];
        let mut j = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                j[a][b] = inv[a][0] * g[0][b] + inv[a][1] * g[1][b] + inv[a][2] * g[2][b];
            }
        }
        j
    } else {
        g
    };
    // f = μ0 ½ (J + Jᵀ) M.
    let m = m.as_dvec3().to_array();
    let mut out = [0.0f64; 3];
    for (a, o) in out.iter_mut().enumerate() {
        *o = 0.5 * MU0 * (0..3).map(|b| (jac[a][b] + jac[b][a]) * m[b]).sum::<f64>();
    }
    DVec3::from_array(out).as_vec3()
}

/// Buffers of the force pass, kept between steps by the node.
#[derive(Default)]
struct Workspace {
    binned: Binned,
    sorted: Vec<Vec3>,
}

/// Kelvin force density (N/m³) at each particle: μ0 J_sym M, J the SPH gradient of H.
/// `volumes` are per particle, m³.
///
/// The neighbour sums run in f32 over particles binned and sorted into
/// columns (see `Binned`): coordinate and field differences of f32 inputs
/// are exact or rounded once, so the sums carry f32 rounding only (the test
/// `fast_path_matches_the_f64_reference` bounds the result against plain
/// f64); the 3×3 solve and the symmetrization are in f64.
pub fn kelvin_force(
    positions: &[Vec3],
    volumes: &[f32],
    h: &[Vec3],
    m: &[Vec3],
    s: &ForceSettings,
) -> Vec<Vec3> {
    let mut out = Vec::new();
    let simd = isa() >= Isa::Avx2;
    kelvin_force_on(
        &mut Workspace::default(),
        positions,
        volumes,
        h,
        m,
        s,
        simd,
        &mut out,
    );
    out
}

/// [`kelvin_force`] into `out`, with the AVX2 loop (`simd`, where the CPU
/// has it) or the scalar one, reusing the buffers of `work`.
#[allow(clippy::too_many_arguments)]
fn kelvin_force_on(
    work: &mut Workspace,
    positions: &[Vec3],
    volumes: &[f32],
    h: &[Vec3],
    m: &[Vec3],
    s: &ForceSettings,
    simd: bool,
    out: &mut Vec<Vec3>,
) {
    let simd = simd && cfg!(target_arch = "x86_64") && isa() >= Isa::Avx2;
    let n = positions.len();
    assert!(
        volumes.len() == n && h.len() == n && m.len() == n,
        "kelvin_force: inputs of unequal length"
    );
    let radius = s.radius as f32;
    // The search reaches a hair past h so that rounding in the binning never
    // drops a neighbour; its weight there is (1 − r²/h²)² ≈ 0 anyway.
    let reach = radius * (1.0 + 1e-4);
    work.binned.fill(positions, volumes, h, reach);
    let b = &work.binned;
    let inv_h2 = 1.0 / (radius * radius);
    // ∇w of Eq. 8 (poly6): ∇_i w = −945/(32π h⁹) (h² − r²)² (x_i − x_j),
    // = k (1 − r²/h²)² (x_j − x_i) with k = 945/(32π h⁵).
    let k = 945.0 / (32.0 * std::f64::consts::PI * s.radius.powi(5));
    let sorted = &mut work.sorted;
    sorted.clear();
    sorted.resize(n, Vec3::ZERO);
    sorted
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, out)| {
            let mut runs = [(0u32, 0u32); 9];
            let mut hits = Hits::default();
            for (o, f) in out.iter_mut().enumerate() {
                let slot = c * CHUNK + o;
                let nr = b.runs(slot, &mut runs);
                let runs = &runs[..nr];
                let sums = if simd {
                    #[cfg(target_arch = "x86_64")]
                    {
                        // SAFETY: `isa()` found AVX2, FMA and POPCNT on this CPU.
                        unsafe { sums_avx2(b, slot, runs, inv_h2, &mut hits) }
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    unreachable!()
                } else {
                    sums_scalar(b, slot, runs, inv_h2, &mut hits)
                };
                *f = force_from_sums(&sums, k, m[b.order[slot] as usize], s.correct);
            }
        });
    let sorted = &*sorted;
    b.slot
        .par_iter()
        .map(|&s| sorted[s as usize])
        .collect_into_vec(out);
}

/// The `magnetic_force` node; its buffers live from step to step.
#[derive(Default)]
struct MagneticForce {
    work: Workspace,
}

fn vector_input<'a>(
    ctx: &'a ProcessContext<'_>,
    port: &str,
    n: usize,
) -> Result<&'a [Vec3], NodeError> {
    let f = ctx.vector_field(port).ok_or_else(|| NodeError::Input {
        port: port.into(),
        message: "no value yet".into(),
    })?;
    if f.values.len() != n {
        return Err(NodeError::Input {
            port: port.into(),
            message: format!(
                "`{}` has {} values but the particles number {n}",
                f.name,
                f.values.len()
            ),
        });
    }
    Ok(&f.values)
}

impl Node for MagneticForce {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let particles = ctx.particles("particles").ok_or_else(|| NodeError::Input {
            port: "particles".into(),
            message: "no particles yet".into(),
        })?;
        let n = particles.len();
        let h = vector_input(ctx, "h", n)?;
        let m = vector_input(ctx, "m", n)?;
        let p = ctx.params();
        let rest = particles.particle_volume();
        if !(rest > 0.0) {
            return Err(NodeError::Input {
                port: "particles".into(),
                message: format!(
                    "particle spacing {} m gives no particle volume",
                    particles.spacing
                ),
            });
        }
        let volumes: Vec<f32> = if particles.densities.len() == n && particles.mass > 0.0 {
            particles
                .densities
                .iter()
                .map(|rho| {
                    if *rho > 0.0 {
                        particles.mass / rho
                    } else {
                        rest
                    }
                })
                .collect()
        } else {
            vec![rest; n]
        };
        let settings = ForceSettings {
            radius: p.f64("smoothing") * (rest as f64).cbrt(),
            correct: p.bool("gradient_correction"),
        };
        let mut force = Vec::new();
        let simd = isa() >= Isa::Avx2;
        kelvin_force_on(
            &mut self.work,
            &particles.positions,
            &volumes,
            h,
            m,
            &settings,
            simd,
            &mut force,
        );
        ctx.emit(
            "force",
            VectorField {
                name: "force".into(),
                positions: particles.positions.clone(),
                values: force,
            },
        );
        Ok(())
    }
}

/// Registers `magnetic_force`.
pub fn register(r: &mut Registry) {
    let info = NodeTypeInfo::new(
        "magnetic_force",
        "Kelvin force density f = μ0 (M·∇)H at each particle (Eq. 9–11, sign corrected: toward stronger field), SPH gradient of H with the kernel of Eq. 8.",
    )
    .input(PortSpec::new("particles", StreamType::Particles, "the fluid particles"))
    .input(PortSpec::new("h", StreamType::VectorField, "total field H at each particle").unit("A/m"))
    .input(PortSpec::new("m", StreamType::VectorField, "magnetization M at each particle").unit("A/m"))
    .output(PortSpec::new("force", StreamType::VectorField, "Kelvin force density").unit("N/m³"))
    .param(ParamSpec::float("smoothing", "", 2.0, "kernel radius h of Eq. 8 as a multiple of the particle spacing").greater_than(1.0).constant())
    .param(ParamSpec::bool("gradient_correction", true, "renormalize the SPH gradient so it is exact for linear fields (removes the free-surface artefact)"));
    r.register_fn(info, |_p, _ctx| Ok(Box::new(MagneticForce::default())));
}

#[cfg(test)]
mod tests;
