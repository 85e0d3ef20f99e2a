//! Pressure: the two DFSPH solvers (Bender & Koschier 2015, 2017) and the
//! weakly compressible equation of state (the paper's scheme, Tait/Becker &
//! Teschner 2007).
//!
//! Pressures are carried as stiffness k_i = p_i ρ0 / ρ_i² (m²/s²), so the
//! symmetric pressure acceleration reads
//! a_i = −Σ_j V_j (k_i + k_j) ∇W_ij − 2 k_i Σ_b ψ_b ∇W_ib:
//! boundary particles mirror the fluid pressure, k_b = k_i (Akinci et al.
//! 2012; Band et al. 2018), in the same symmetric form as fluid pairs, since
//! our walls continue the fluid lattice. (With k_i alone the floor carries
//! only about 70 % of the weight per unit pressure and the hydrostatic
//! pressure comes out 45 % too steep.)

use glam::Vec3;
use rayon::prelude::*;

use super::neighbors::{Chunk, Local, split_mut, split_opt};
use super::simd::{self, Lanes};

/// The divergence solve leaves particles with fewer neighbours (fluid and
/// wall) alone, as SPlisHSPlasH does: at a deficient free surface the
/// velocity divergence estimate is unreliable, and correcting it kicks
/// splashes (20 of the ~33 neighbours of a full neighbourhood at h = 2 spacings).
const DIVERGENCE_MIN_NEIGHBOURS: u32 = 20;

/// Outcome of one iterative solve.
#[derive(Clone, Copy, Debug, Default)]
pub struct SolveStats {
    pub iterations: u32,
    /// Mean residual (fraction of rest density) when it stopped.
    pub error: f64,
}

/// Applies the pressure acceleration of stiffness `k` over `dt`:
/// v_i −= dt (Σ_j V_j (k_i + k_j) ∇W_ij + 2 k_i Σ_b ψ_b ∇W_ib), and adds
/// k to `total` if given (a solve's summed stiffness: in the same pass,
/// not in a serial loop after it).
pub fn apply_pressure(
    chunks: &[Chunk],
    local: &[Local],
    k: &[f32],
    v: &mut [Vec3],
    dt: f32,
    total: Option<&mut [f32]>,
) {
    // The lists index particles 0..n: the gathers below rely on k covering them.
    assert_eq!(v.len(), k.len());
    let parts = split_mut(chunks, v);
    let totals = split_opt(chunks, total.inspect(|t| assert_eq!(t.len(), k.len())));
    let isa = simd::isa();
    chunks
        .par_iter()
        .zip(parts)
        .zip(totals)
        .for_each(|((ch, out), total)| match isa {
            // SAFETY (both): the instruction set detected; list indices are particles of `k`.
            #[cfg(target_arch = "x86_64")]
            simd::Isa::Avx512 => unsafe { apply_chunk_avx512(ch, local, k, out, total, dt) },
            #[cfg(target_arch = "x86_64")]
            simd::Isa::Avx2 => unsafe { apply_chunk_avx2(ch, local, k, out, total, dt) },
            _ => apply_chunk::<simd::Scalar>(ch, local, k, out, total, dt),
        });
}

/// One chunk of [`apply_pressure`], with `L`'s fluid sum. Safe to call
/// only where the CPU runs `L`'s instruction set and the chunk's list
/// indices lie inside `k`, which the callers check.
#[inline(always)]
fn apply_chunk<L: Lanes>(
    ch: &Chunk,
    local: &[Local],
    k: &[f32],
    out: &mut [Vec3],
    mut total: Option<&mut [f32]>,
    dt: f32,
) {
    for i in ch.begin..ch.end {
        let ki = k[i];
        // SAFETY: as the caller checks.
        let a = local[i].grad_b * (2.0 * ki) + unsafe { L::pressure_sum(ch.of(i), k, ki) };
        out[i - ch.begin] -= a * dt;
        if let Some(t) = total.as_deref_mut() {
            t[i - ch.begin] += ki;
        }
    }
}

/// [`apply_chunk`] compiled for AVX-512 as a whole, so the per-particle
/// vector sum is inlined (no call and register reset per particle).
///
/// # Safety
/// AVX-512F and POPCNT (see `simd::isa`); the chunk's list indices lie inside `k`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,popcnt")]
unsafe fn apply_chunk_avx512(
    ch: &Chunk,
    local: &[Local],
    k: &[f32],
    out: &mut [Vec3],
    total: Option<&mut [f32]>,
    dt: f32,
) {
    apply_chunk::<simd::Avx512>(ch, local, k, out, total, dt);
}

/// [`apply_chunk`] compiled for AVX2 as a whole.
///
/// # Safety
/// AVX2, FMA, F16C and POPCNT (see `simd::isa`); the chunk's list indices lie inside `k`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c,popcnt")]
unsafe fn apply_chunk_avx2(
    ch: &Chunk,
    local: &[Local],
    k: &[f32],
    out: &mut [Vec3],
    total: Option<&mut [f32]>,
    dt: f32,
) {
    apply_chunk::<simd::Avx2>(ch, local, k, out, total, dt);
}

/// Rate of change of ρ_i/ρ0 from the velocities (static walls):
/// Σ_j V_j (v_i − v_j)·∇W_ij + v_i·Σ_b ψ_b ∇W_ib, 1/s. Writes it per
/// particle through `f(i, rate, out)` and returns the chunk sums of what `f` reports.
fn density_rate_pass<F>(chunks: &[Chunk], local: &[Local], v: &[Vec3], out: &mut [f32], f: F) -> f64
where
    F: Fn(usize, f32) -> (f32, f64) + Sync,
{
    // The lists index particles 0..n: the gathers below rely on v covering them.
    assert_eq!(out.len(), v.len());
    let parts = split_mut(chunks, out);
    let isa = simd::isa();
    let sums: Vec<f64> = chunks
        .par_iter()
        .zip(parts)
        .map(|(ch, out)| match isa {
            // SAFETY (both): the instruction set detected; list indices are particles of `v`.
            #[cfg(target_arch = "x86_64")]
            simd::Isa::Avx512 => unsafe { rate_chunk_avx512(ch, local, v, out, &f) },
            #[cfg(target_arch = "x86_64")]
            simd::Isa::Avx2 => unsafe { rate_chunk_avx2(ch, local, v, out, &f) },
            _ => rate_chunk::<simd::Scalar, F>(ch, local, v, out, &f),
        })
        .collect();
    // Chunk sums added in chunk order: independent of thread scheduling.
    sums.iter().sum()
}

/// One chunk of [`density_rate_pass`], with `L`'s fluid sum. Safe to call
/// only where the CPU runs `L`'s instruction set and the chunk's list
/// indices lie inside `v`, which the callers check.
#[inline(always)]
fn rate_chunk<L: Lanes, F>(ch: &Chunk, local: &[Local], v: &[Vec3], out: &mut [f32], f: &F) -> f64
where
    F: Fn(usize, f32) -> (f32, f64),
{
    let mut s = 0.0;
    for i in ch.begin..ch.end {
        let vi = v[i];
        // SAFETY: as the caller checks.
        let d = vi.dot(local[i].grad_b) + unsafe { L::density_rate(ch.of(i), v, vi) };
        let (o, e) = f(i, d);
        out[i - ch.begin] = o;
        s += e;
    }
    s
}

/// [`rate_chunk`] compiled for AVX-512 as a whole (see [`apply_chunk_avx512`]).
///
/// # Safety
/// AVX-512F and POPCNT (see `simd::isa`); the chunk's list indices lie inside `v`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,popcnt")]
unsafe fn rate_chunk_avx512<F>(
    ch: &Chunk,
    local: &[Local],
    v: &[Vec3],
    out: &mut [f32],
    f: &F,
) -> f64
where
    F: Fn(usize, f32) -> (f32, f64),
{
    rate_chunk::<simd::Avx512, F>(ch, local, v, out, f)
}

/// [`rate_chunk`] compiled for AVX2 as a whole.
///
/// # Safety
/// AVX2, FMA, F16C and POPCNT (see `simd::isa`); the chunk's list indices lie inside `v`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c,popcnt")]
unsafe fn rate_chunk_avx2<F>(ch: &Chunk, local: &[Local], v: &[Vec3], out: &mut [f32], f: &F) -> f64
where
    F: Fn(usize, f32) -> (f32, f64),
{
    rate_chunk::<simd::Avx2, F>(ch, local, v, out, f)
}

/// The divergence solve's stiffness increment of particle `l` with density
/// rate `d` (1/s) and its share of the residual: κ^v_i = (1/dt) Dρ_i/Dt α_i
/// in density-ratio form where the fluid compresses, 0 elsewhere.
///
/// Without a branch: whether a particle compresses is a coin toss to the
/// predictor, and the mispredictions cost a quarter of the rate pass
/// (1.84 vs 1.36 ms single-thread at dam-break step 250). The results are
/// bitwise those of the branch (+0 where it returned 0).
#[inline(always)]
pub fn divergence_increment(l: &Local, d: f32, inv_dt: f32) -> (f32, f64) {
    let keep = d > 0.0 && l.count_all >= DIVERGENCE_MIN_NEIGHBOURS;
    let (m32, m64) = (
        0u32.wrapping_sub(keep as u32),
        0u64.wrapping_sub(keep as u64),
    );
    (
        f32::from_bits((d * inv_dt * l.alpha).to_bits() & m32),
        f64::from_bits((d as f64).to_bits() & m64),
    )
}

/// The divergence solve's rate pass: writes each particle's stiffness
/// increment into `dk` and returns the residual, the mean compression rate
/// × dt (fraction).
pub fn divergence_rates(
    chunks: &[Chunk],
    local: &[Local],
    v: &[Vec3],
    dk: &mut [f32],
    dt: f32,
) -> f64 {
    let inv_dt = 1.0 / dt;
    density_rate_pass(chunks, local, v, dk, |i, d| {
        divergence_increment(&local[i], d, inv_dt)
    }) / v.len() as f64
        * dt as f64
}

/// Scratch of the DFSPH solves.
#[derive(Default)]
pub struct Dfsph {
    /// Stiffness increment of the current iteration, m²/s².
    dk: Vec<f32>,
    /// The density solve's Chebyshev iterates: velocities and stiffnesses
    /// one iteration back, and a copy of the current ones.
    v_back: Vec<Vec3>,
    v_copy: Vec<Vec3>,
    k_back: Vec<f32>,
    k_copy: Vec<f32>,
}

/// Settings of one solve.
#[derive(Clone, Copy)]
pub struct SolveSettings {
    pub tolerance: f64,
    pub min_iterations: u32,
    pub max_iterations: u32,
    /// Estimated spectral radius ρ of the Jacobi iteration for the density
    /// solve's Chebyshev acceleration ([`CHEBYSHEV_FROM`]); 0: none.
    pub chebyshev: f32,
}

/// The density solve's iteration from which Chebyshev semi-iterative
/// acceleration (Wang 2015, "A Chebyshev semi-iterative approach for
/// accelerating projective and position-based dynamics") extrapolates each
/// Jacobi iterate: q⁽ᵏ⁺¹⁾ = ω_k (q̂⁽ᵏ⁺¹⁾ − q⁽ᵏ⁻¹⁾) + q⁽ᵏ⁻¹⁾ over velocities
/// and summed stiffnesses, ω = 2/(2 − ρ²) at this iteration, then
/// ω ← 4/(4 − ρ² ω). Why: each Jacobi iteration carries pressure one
/// neighbour further, so a deep layer whose weight the warm start leaves
/// half unsupported needs as many iterations as it is particles deep
/// (10.7 a step in the coupled bench's 10 mm layer at 1 mm and 1 ms).
/// Measured there (bench graph, steps 20–59): ρ 0.8 from the first
/// iteration 5.0, from the second 6.0, from the third 6.3 iterations; from
/// the first, the resting column's rms speed rose to 0.066 m/s (limit
/// 0.06) at ρ 0.7 and a kicked standing wave lost a quarter of its mode:
/// solves that end within two iterations (the column, the dam break, the
/// wave) stay plain Jacobi.
pub const CHEBYSHEV_FROM: u32 = 2;

/// Fraction of the last substep's stiffness a DFSPH solve starts from (warm
/// start). The caller scales the stiffness by it and applies it to the
/// velocities before the solve, fused into the pass before it (the list
/// build for the divergence solve, the non-pressure forces for the density
/// solve): the applied pressure depends only on k and the pairs, not on v,
/// so it commutes with that pass and saves one pass.
///
/// Why not more, though the density solve rebuilds the other half every
/// substep (8.5 iterations per step in a 10-particle-deep layer at 1 mm and
/// 1 ms, where one step of gravity compresses the bottom by 1 %, against
/// ~1 per substep in the dam break; since 2026-12-21 [`CHEBYSHEV_FROM`]
/// accelerates those iterations instead): measured 2026-12-19 on that layer,
/// 0.7 / 0.85 / 0.95 for the density solve gave 6.6 / 4.5 / 2.8 iterations,
/// but the resting water column's test fails from 0.8 (particles faster
/// than 0.25 m/s) and the dam break and droplet tests at 0.9; the whole
/// stiffness with up to half of it released in the first iteration where
/// the prediction expands (2.2 iterations) threw the dam break's first
/// particles at 4.5 instead of 1.4 m/s and failed the column as well;
/// releasing in every iteration (a two-sided Jacobi) diverged.
///
/// Tried 2026-12-20 (issue 19) on the same layer (SPH alone, 60 steps:
/// mean density iterations of steps 20–59, 8.7 with this code) and on the
/// column test (max speed, limit 0.25 m/s; rms speed, limit 0.06 m/s; 0.178
/// / 0.046 with this code). Where a particle is compressed the solve only
/// ever adds stiffness, so any warm start near 1 ratchets the pressure up;
/// the column, whose gravity compresses it per step (g dt²/spacing 0.08 %)
/// less than the tolerance, runs on the warm start and its two forced
/// iterations, and jitters:
/// - a projected two-sided Jacobi (the whole last stiffness; where the
///   prediction expands and k > 0, k lowered by ω e α/dt², never below 0):
///   ω = 0.5 diverged on the layer within 5 steps; ω = 0.25 took 2.2
///   iterations stopping on the compression alone (with the residual that
///   also counts over-pressure, min(−e, k dt²/α), it stays above 1e-3 for
///   over 15 iterations: half the layer sits just below rest density), but
///   the column reached 0.34 m/s (ω 0.5) and 0.67 m/s (ω 0.25, LCP residual);
/// - SPlisHSPlasH's condition (the stiffness kept only where the particle is
///   compressed; tested on the current density ρ_i from the lists, not on a
///   prediction, which would cost a pass): whole where ρ_i ≥ 1 / nothing
///   elsewhere 4.0 iterations but column 0.51 m/s; whole / half 3.05, 0.50
///   m/s; 0.9 / half 0.30 m/s; 0.8 / half 0.44 m/s; 0.7 / half 6.5
///   iterations and the column at 0.183 / 0.051 m/s when the half was
///   applied as 0.7 × (0.5 / 0.7), but 0.227 / 0.067 m/s (fails) with the
///   same factors applied directly: the column's speeds hang on rounding
///   there, and its rms rises with the warm start (0.046 → 0.05–0.07);
/// - min_iterations 0 (no forced iterations) blew up the dam break with
///   any warm start from 0.9; min_iterations 1 for the density solve failed
///   the column (0.43 m/s): the second iteration is needed; 1 for the
///   divergence solve alone passed (0.243 / 0.056 m/s, a thin margin) and
///   saved only 0.3 of its 2.0 iterations per step on the layer.
pub const WARM_START: f32 = 0.5;

impl Dfsph {
    /// Divergence-free solve (Bender & Koschier 2017, Alg. 2): drives
    /// Dρ/Dt to zero where the fluid is compressing. `kv` holds the summed
    /// stiffness (in: the warm start, [`WARM_START`] × the last, already
    /// applied to `v`; out: this substep's total). After each
    /// pressure update, `check(v, dk, last)` must do what
    /// [`divergence_rates`] does (write each particle's stiffness increment
    /// into `dk`, return the residual); `last` tells that the solve may stop
    /// after it, so a caller can fuse the pass that follows the solve into it.
    #[allow(clippy::too_many_arguments)]
    pub fn divergence(
        &mut self,
        chunks: &[Chunk],
        local: &[Local],
        v: &mut [Vec3],
        kv: &mut [f32],
        dt: f32,
        s: SolveSettings,
        mut check: impl FnMut(&mut [Vec3], &mut [f32], bool) -> f64,
    ) -> SolveStats {
        let n = v.len();
        self.dk.resize(n, 0.0);
        let mut it = 0;
        let mut err = divergence_rates(chunks, local, v, &mut self.dk, dt);
        loop {
            if (err <= s.tolerance && it >= s.min_iterations) || it >= s.max_iterations {
                break;
            }
            apply_pressure(chunks, local, &self.dk, v, dt, Some(&mut *kv));
            it += 1;
            // This check may be the last (the solve may stop after it).
            let last = it >= s.min_iterations;
            err = check(v, &mut self.dk, last);
        }
        SolveStats {
            iterations: it,
            error: err,
        }
    }

    /// Constant-density solve (Bender & Koschier 2017, Alg. 3): predicts
    /// ρ*_i = ρ_i + dt Dρ_i/Dt, and corrects velocities until the mean
    /// compression is below tolerance. `kd` as `kv` above.
    #[allow(clippy::too_many_arguments)]
    pub fn density(
        &mut self,
        chunks: &[Chunk],
        local: &[Local],
        v: &mut [Vec3],
        kd: &mut [f32],
        dt: f32,
        s: SolveSettings,
    ) -> SolveStats {
        let n = v.len();
        self.dk.resize(n, 0.0);
        let inv_dt2 = 1.0 / (dt * dt);
        let rho2 = s.chebyshev * s.chebyshev;
        let mut omega = 1.0f32;
        let mut it = 0;
        let mut err;
        loop {
            err = density_rate_pass(chunks, local, v, &mut self.dk, |i, d| {
                let l = &local[i];
                // Predicted density, clamped at rest density: a free surface
                // expands freely (no tensile pressure).
                let e = (l.density + dt * d - 1.0).max(0.0);
                (e * inv_dt2 * l.alpha, e as f64)
            }) / n as f64;
            if (err <= s.tolerance && it >= s.min_iterations) || it >= s.max_iterations {
                break;
            }
            // Iterate it − 1 is needed from CHEBYSHEV_FROM on: copy from the one before.
            let keep = rho2 > 0.0 && it + 1 >= CHEBYSHEV_FROM;
            if keep {
                self.v_copy.clear();
                self.v_copy.extend_from_slice(v);
                self.k_copy.clear();
                self.k_copy.extend_from_slice(kd);
            }
            apply_pressure(chunks, local, &self.dk, v, dt, Some(&mut *kd));
            if rho2 > 0.0 && it >= CHEBYSHEV_FROM {
                omega = if it == CHEBYSHEV_FROM {
                    2.0 / (2.0 - rho2)
                } else {
                    4.0 / (4.0 - rho2 * omega)
                };
                extrapolate(v, &self.v_back, omega);
                extrapolate(kd, &self.k_back, omega);
            }
            if keep {
                std::mem::swap(&mut self.v_back, &mut self.v_copy);
                std::mem::swap(&mut self.k_back, &mut self.k_copy);
            }
            it += 1;
        }
        SolveStats {
            iterations: it,
            error: err,
        }
    }
}

/// x ← back + ω (x − back), in parallel.
fn extrapolate<T>(x: &mut [T], back: &[T], omega: f32)
where
    T: Copy
        + Send
        + Sync
        + std::ops::Sub<Output = T>
        + std::ops::Add<Output = T>
        + std::ops::Mul<f32, Output = T>,
{
    x.par_iter_mut()
        .zip(back.par_iter())
        .for_each(|(x, b)| *x = *b + (*x - *b) * omega);
}

/// Weakly compressible pressure (Tait equation, Becker & Teschner 2007):
/// p = B((ρ/ρ0)^7 − 1), B = ρ0 c²/7, clamped at 0; stored as k = p ρ0/ρ².
pub fn wcsph_stiffness(local: &[Local], sound_speed: f32, k: &mut [f32]) {
    let b = sound_speed * sound_speed / 7.0; // B / ρ0
    k.par_iter_mut().zip(local).for_each(|(k, l)| {
        let r = l.density;
        *k = if r <= 1.0 {
            0.0
        } else {
            b * (r.powi(7) - 1.0) / (r * r)
        };
    });
}
