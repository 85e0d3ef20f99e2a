//! Non-pressure accelerations: gravity, the external force density,
//! viscosity and surface tension (paper Eq. 2's ν∇²u and F).

use glam::Vec3;
use rayon::prelude::*;

use super::kernel::{Cohesion, CubicSpline};
use super::neighbors::{Chunk, Local, split_mut};
use super::pressure::divergence_increment;
use super::simd::{self, Lanes};

/// The viscosity's regularisation ε: |x_ij|² + ε h² in the denominator.
pub const VISCOSITY_EPS: f32 = 0.01;

/// Coefficients of the non-pressure forces.
#[derive(Clone, Copy, Debug)]
pub struct ForceSettings {
    /// Kinematic viscosity ν, m²/s.
    pub viscosity: f32,
    /// Akinci cohesion coefficient γ (from the surface tension σ, see
    /// [`cohesion_coefficient`]), m⁴/(kg·s²).
    pub gamma: f32,
    /// Rest density ρ0, kg/m³.
    pub rest_density: f32,
    /// Fluid particle volume V, m³.
    pub volume: f32,
    /// Support radius h, m.
    pub h: f32,
    /// Body acceleration (gravity), m/s².
    pub gravity: Vec3,
    /// XSPH velocity smoothing ε (Monaghan 1989), dimensionless.
    pub xsph: f32,
}

/// γ of Akinci et al. 2013 such that a flat interface of their cohesion
/// pair force F = −γ m_i m_j C(r) x̂ carries the surface energy σ: for a
/// pair force −u'(r) at number density n the surface energy is
/// σ = (π n²/8) ∫ r⁴ u'(r) dr (Kirkwood & Buff 1949), with n m = ρ0 this gives
/// γ = 8σ / (π ρ0² ∫ r⁴ C(r) dr).
pub fn cohesion_coefficient(sigma: f64, rest_density: f64, kernel: &Cohesion) -> f64 {
    8.0 * sigma / (std::f64::consts::PI * rest_density * rest_density * kernel.fourth_moment())
}

/// Writes v* = v + dt a_nonpressure into `v_out`.
///
/// Viscosity: the SPH Laplacian of Monaghan 2005 (as in SPlisHSPlasH's
/// "standard" model), a_i = 2(d+2) ν Σ_j V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij.
/// Surface tension (σ > 0): Akinci et al. 2013 cohesion (Eq. 1) plus
/// curvature (Eq. 4), scaled by K_ij = 2ρ0/(ρ_i + ρ_j) (Eq. 6), with the
/// normals n_i = h Σ_j V_j ∇W_ij (Eq. 5) that the list build leaves in
/// `Local::grad_f`.
/// XSPH (ε > 0) blends each velocity towards its neighbours' — numerical
/// damping of particle noise, off by default.
/// `external` is an acceleration per particle (force density / ρ0) or empty.
/// `warm` (or empty) is a pressure stiffness whose acceleration
/// (`pressure::apply_pressure`) is applied in the same pass: the density
/// solve's warm start, fused here to save a pass over the lists.
/// With `rates`, the pass also does what `pressure::divergence_rates` does
/// at the incoming velocities `v` (the divergence solve's last check, fused
/// here for the same reason) and returns its residual; else it returns 0.
///
/// Three loops: viscosity alone (the common case) and the full one (with
/// surface tension or XSPH) have vector versions; the scalar full loop is
/// the reference and the fallback.
#[allow(clippy::too_many_arguments)]
pub fn integrate_forces(
    chunks: &[Chunk],
    local: &[Local],
    x: &[Vec3],
    v: &[Vec3],
    external: &[Vec3],
    cohesion: &Cohesion,
    kernel: &CubicSpline,
    s: &ForceSettings,
    warm: &[f32],
    dt: f32,
    v_out: &mut [Vec3],
    rates: Option<&mut [f32]>,
) -> f64 {
    assert!(warm.is_empty() || warm.len() == v.len());
    let with_rates = rates.is_some();
    let rparts: Vec<Option<&mut [f32]>> = match rates {
        Some(r) => split_mut(chunks, r).into_iter().map(Some).collect(),
        None => (0..chunks.len()).map(|_| None).collect(),
    };
    let visc = 10.0 * s.viscosity;
    // List indices are below the chunks' end, which `split_mut` checks against v_out.
    assert!(x.len() == v.len() && v.len() == v_out.len() && local.len() == v.len());
    let parts = split_mut(chunks, v_out);
    let simple = s.gamma == 0.0 && s.xsph == 0.0;
    let isa = simd::isa();
    let tc = simd::TensionConsts {
        visc,
        gamma: s.gamma,
        xsph: s.xsph > 0.0,
        h: s.h,
        inv_h: 1.0 / s.h,
        w_k: kernel.w0(),
        c_k: cohesion.k(),
        c_c: cohesion.c0(),
        mass: s.rest_density * s.volume,
    };
    let cx = ForcesCx {
        local,
        x,
        v,
        external,
        cohesion,
        kernel,
        s,
        warm,
        dt,
        tc,
    };
    let sums: Vec<f64> = chunks
        .par_iter()
        .zip(parts)
        .zip(rparts)
        .map(|((ch, out), rout)| {
            // SAFETY (all): the instruction set detected (a CPU that runs
            // AVX-512 runs AVX2, see `Isa`); list indices are particles of
            // x, v, local and warm.
            #[cfg(target_arch = "x86_64")]
            match isa {
                simd::Isa::Avx512 if simple => {
                    return unsafe {
                        viscosity_chunk_avx512(ch, local, v, external, s, warm, visc, dt, out, rout)
                    };
                }
                simd::Isa::Avx2 if simple => {
                    return unsafe {
                        viscosity_chunk_avx2(ch, local, v, external, s, warm, visc, dt, out, rout)
                    };
                }
                simd::Isa::Avx2 | simd::Isa::Avx512 => {
                    return unsafe { full_chunk_avx2(&cx, ch, out, rout) };
                }
                simd::Isa::Scalar => {}
            }
            let _ = (isa, simple);
            full_chunk(&cx, ch, out, rout, false)
        })
        .collect();
    if !with_rates {
        return 0.0;
    }
    // Chunk sums added in chunk order: independent of thread scheduling.
    sums.iter().sum::<f64>() / v.len() as f64 * dt as f64
}

/// What the full loop ([`full_chunk`]) reads besides its chunk.
#[derive(Clone, Copy)]
struct ForcesCx<'a> {
    local: &'a [Local],
    x: &'a [Vec3],
    v: &'a [Vec3],
    external: &'a [Vec3],
    cohesion: &'a Cohesion,
    kernel: &'a CubicSpline,
    s: &'a ForceSettings,
    warm: &'a [f32],
    dt: f32,
    tc: simd::TensionConsts,
}

/// One particle's pair sums of the full loop, the scalar reference: (Σ of
/// the pair accelerations visc·a_visc − a_pressure + γ·a_tension, m/s²;
/// Σ (v_j − v_i) W_ij, m/s⁴; the density rate Σ (v_i − v_j)·V_j ∇W_ij, 1/s).
#[inline(always)]
fn full_sums_scalar(cx: &ForcesCx<'_>, ch: &Chunk, i: usize) -> (Vec3, Vec3, f32) {
    let ForcesCx {
        local,
        x,
        v,
        cohesion,
        kernel,
        s,
        warm,
        tc,
        ..
    } = *cx;
    let eps = VISCOSITY_EPS * s.h * s.h;
    let tension = s.gamma > 0.0;
    let (xi, vi) = (x[i], v[i]);
    let ni = local[i].grad_f * s.h;
    let p = ch.of(i);
    let mut av = Vec3::ZERO;
    let mut at = Vec3::ZERO;
    let mut ax = Vec3::ZERO;
    let mut ap = Vec3::ZERO;
    let mut rate = 0.0;
    let ki = warm.get(i).copied().unwrap_or(0.0);
    for k in 0..p.len() {
        let (j, gij) = p.get(k);
        let d = xi - x[j];
        let r2 = d.length_squared();
        let vij = vi - v[j];
        av += gij * (vij.dot(d) / (r2 + eps));
        rate += vij.dot(gij);
        if let Some(kj) = warm.get(j) {
            ap += gij * (ki + kj);
        }
        if s.xsph > 0.0 {
            ax -= vij * kernel.w(r2.sqrt());
        }
        if tension {
            let r = r2.sqrt();
            let kij = 2.0 / (local[i].density + local[j].density);
            let coh = d * (tc.mass * cohesion.c(r) / r.max(1e-12));
            // Akinci et al. weigh curvature against cohesion with masses in kg
            // (F = −γ m_i (n_i − n_j)): the same γ here, times 1 kg/m³.
            let curv = ni - local[j].grad_f * s.h;
            at -= (coh + curv) * kij;
        }
    }
    (av * tc.visc - ap + at * s.gamma, ax, rate)
}

/// One chunk of [`integrate_forces`]' full loop, with the AVX2 pair sums
/// where `vector` (and the rows they read stay inside the arrays), else the
/// scalar ones. Safe to call with `vector` only where the CPU runs AVX2,
/// FMA, F16C and POPCNT and the list indices lie inside x, v, local and
/// warm (unless empty), which the callers check.
#[inline(always)]
fn full_chunk(
    cx: &ForcesCx<'_>,
    ch: &Chunk,
    out: &mut [Vec3],
    mut rout: Option<&mut [f32]>,
    vector: bool,
) -> f64 {
    let ForcesCx {
        local,
        v,
        external,
        s,
        warm,
        dt,
        ..
    } = *cx;
    let inv_dt = 1.0 / dt;
    // Rows of x, v and local read up to 16 bytes from an index below `hi`.
    let rows = vector && (ch.hi as usize) < v.len();
    let mut residual = 0.0;
    for i in ch.begin..ch.end {
        let vi = v[i];
        let mut a = s.gravity;
        if let Some(e) = external.get(i) {
            a += *e;
        }
        let ki = warm.get(i).copied().unwrap_or(0.0);
        let (ap, ax, rate) = if rows {
            #[cfg(target_arch = "x86_64")]
            {
                // SAFETY: AVX2 as the caller promises; indices below ch.hi < len.
                unsafe { simd::avx2::tension_sum(ch.of(i), cx.x, v, local, warm, i, ki, &cx.tc) }
            }
            #[cfg(not(target_arch = "x86_64"))]
            unreachable!("vector loops on x86-64 only")
        } else {
            full_sums_scalar(cx, ch, i)
        };
        a += ap;
        if !warm.is_empty() {
            a -= local[i].grad_b * (2.0 * ki);
        }
        // XSPH: v_i += ε Σ_j V_j (v_j − v_i) W_ij.
        out[i - ch.begin] = vi + a * dt + ax * (s.xsph * s.volume);
        if let Some(r) = rout.as_deref_mut() {
            // Summed as `pressure::density_rate_pass` does.
            let rate = vi.dot(local[i].grad_b) + rate;
            let (dk, e) = divergence_increment(&local[i], rate, inv_dt);
            r[i - ch.begin] = dk;
            residual += e;
        }
    }
    residual
}

/// [`full_chunk`] compiled for AVX2 as a whole, with the vector pair sums.
///
/// # Safety
/// AVX2, FMA, F16C and POPCNT (see `simd::isa`); the chunk's list indices
/// lie inside x, v, local and warm (unless empty).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c,popcnt")]
unsafe fn full_chunk_avx2(
    cx: &ForcesCx<'_>,
    ch: &Chunk,
    out: &mut [Vec3],
    rout: Option<&mut [f32]>,
) -> f64 {
    full_chunk(cx, ch, out, rout, true)
}

/// The chunk loop of [`integrate_forces`] for viscosity without surface
/// tension or XSPH, with `L`'s vector sums (same terms as the scalar loop,
/// the viscosity's through the lists' `cv`: no x_j). Safe to call only
/// where the CPU runs `L`'s instruction set and the chunk's list indices
/// lie inside `v` and `warm` (unless empty), which the callers check.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn viscosity_chunk<L: Lanes>(
    ch: &Chunk,
    local: &[Local],
    v: &[Vec3],
    external: &[Vec3],
    s: &ForceSettings,
    warm: &[f32],
    visc: f32,
    dt: f32,
    out: &mut [Vec3],
    mut rates: Option<&mut [f32]>,
) -> f64 {
    let inv_dt = 1.0 / dt;
    let mut residual = 0.0;
    for i in ch.begin..ch.end {
        let vi = v[i];
        let mut a = s.gravity;
        if let Some(e) = external.get(i) {
            a += *e;
        }
        let ki = warm.get(i).copied().unwrap_or(0.0);
        // SAFETY: as the caller checks.
        let (av, ap, rate) = unsafe { L::viscosity_sum(ch.of(i), v, warm, vi, ki) };
        a += av * visc;
        if !warm.is_empty() {
            a -= ap + local[i].grad_b * (2.0 * ki);
        }
        out[i - ch.begin] = vi + a * dt;
        if let Some(r) = rates.as_deref_mut() {
            let rate = vi.dot(local[i].grad_b) + rate;
            let (dk, e) = divergence_increment(&local[i], rate, inv_dt);
            r[i - ch.begin] = dk;
            residual += e;
        }
    }
    residual
}

/// [`viscosity_chunk`] compiled for AVX-512 as a whole.
///
/// # Safety
/// AVX-512F and POPCNT (see `simd::isa`); the chunk's list indices lie inside `v` and `warm` (unless empty).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn viscosity_chunk_avx512(
    ch: &Chunk,
    local: &[Local],
    v: &[Vec3],
    external: &[Vec3],
    s: &ForceSettings,
    warm: &[f32],
    visc: f32,
    dt: f32,
    out: &mut [Vec3],
    rates: Option<&mut [f32]>,
) -> f64 {
    viscosity_chunk::<simd::Avx512>(ch, local, v, external, s, warm, visc, dt, out, rates)
}

/// [`viscosity_chunk`] compiled for AVX2 as a whole.
///
/// # Safety
/// AVX2, FMA, F16C and POPCNT (see `simd::isa`); the chunk's list indices lie inside `v` and `warm` (unless empty).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn viscosity_chunk_avx2(
    ch: &Chunk,
    local: &[Local],
    v: &[Vec3],
    external: &[Vec3],
    s: &ForceSettings,
    warm: &[f32],
    visc: f32,
    dt: f32,
    out: &mut [Vec3],
    rates: Option<&mut [f32]>,
) -> f64 {
    viscosity_chunk::<simd::Avx2>(ch, local, v, external, s, warm, visc, dt, out, rates)
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::super::neighbors::{
        Around, BoundarySet, CellIndex, Grid, Soa, build_lists, make_chunks, sort_by_cell,
    };
    use super::super::pressure::divergence_rates;
    use super::*;

    /// The divergence check carried by the forces' pass gives the same
    /// increments and residual as the rate pass it replaces.
    #[test]
    fn fused_divergence_check_matches_the_rate_pass() {
        let mut s = 99u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        // A jittered lattice block (spacing 0.05 m, h = 0.1 m) with a wall layer below.
        let mut x = vec![];
        for k in 0..10 {
            for j in 0..10 {
                for i in 0..10 {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * 0.05 + Vec3::splat(0.1);
                    x.push(p + Vec3::new(rnd(), rnd(), rnd()) * 0.01);
                }
            }
        }
        let wall: Vec<Vec3> = (0..400)
            .map(|n| Vec3::new((n % 20) as f32 * 0.03, (n / 20) as f32 * 0.03, 0.06))
            .collect();
        let grid = Grid::new(DVec3::ZERO, DVec3::splat(1.0), 0.1);
        let (mut keys, mut cells, mut perm) = (vec![], CellIndex::default(), vec![]);
        sort_by_cell(&grid, &x, &mut keys, &mut cells, &mut perm);
        let x: Vec<Vec3> = perm.iter().map(|&p| x[p as usize]).collect();
        let boundary = BoundarySet::new(&grid, wall, 1.0e-4);
        let mut chunks = vec![];
        make_chunks(&cells, &mut chunks);
        let mut local = vec![Local::default(); x.len()];
        let kernel = CubicSpline::new(0.1);
        let volume = 1.25e-4;
        let mut around = Around::default();
        around.update(&grid, &cells, &boundary);
        build_lists(
            &around,
            &cells,
            &x,
            &Soa::new(&x),
            &boundary,
            &kernel,
            volume,
            &mut chunks,
            &mut local,
            None,
        );
        let v: Vec<Vec3> = (0..x.len())
            .map(|_| Vec3::new(rnd(), rnd(), rnd()))
            .collect();
        let dt = 0.002;
        let mut dk_pass = vec![0.0; x.len()];
        let err_pass = divergence_rates(&chunks, &local, &v, &mut dk_pass, dt);
        let s = ForceSettings {
            viscosity: 1e-6,
            gamma: 0.0,
            rest_density: 1000.0,
            volume,
            h: 0.1,
            gravity: Vec3::new(0.0, 0.0, -9.81),
            xsph: 0.0,
        };
        let mut out = vec![Vec3::ZERO; x.len()];
        let mut dk_fused = vec![0.0; x.len()];
        let cohesion = Cohesion::new(0.1);
        let pass = |s: &ForceSettings, out: &mut [Vec3], rates: Option<&mut [f32]>| {
            integrate_forces(
                &chunks,
                &local,
                &x,
                &v,
                &[],
                &cohesion,
                &kernel,
                s,
                &[],
                dt,
                out,
                rates,
            )
        };
        let err_fused = pass(&s, &mut out, Some(&mut dk_fused));
        assert!(err_pass > 0.0 && dk_pass.iter().filter(|&&d| d > 0.0).count() > 100);
        assert_eq!(err_fused, err_pass);
        assert_eq!(dk_fused, dk_pass);
        // Without the check the pass reports no residual and leaves forces alike.
        let mut out2 = vec![Vec3::ZERO; x.len()];
        let none = pass(&s, &mut out2, None);
        assert_eq!(none, 0.0);
        assert_eq!(out, out2);

        // The viscosity (through the lists' c_ij on the vector path) against
        // its formula from positions, in f64: 2(d+2)ν Σ_j V_j ∇W_ij (v_ij·x_ij)/(|x_ij|² + εh²).
        let s = ForceSettings {
            viscosity: 1e-2,
            gravity: Vec3::ZERO,
            ..s
        };
        pass(&s, &mut out, None);
        let eps = (VISCOSITY_EPS * 0.1 * 0.1) as f64;
        let (mut worst, mut scale) = (0.0f64, 0.0f64);
        for ch in &chunks {
            for i in ch.begin..ch.end {
                let p = ch.of(i);
                let mut a = glam::DVec3::ZERO;
                for k in 0..p.len() {
                    let (j, g) = p.get(k);
                    let d = (x[i] - x[j]).as_dvec3();
                    let vij = (v[i] - v[j]).as_dvec3();
                    a += g.as_dvec3() * (vij.dot(d) / (d.length_squared() + eps));
                }
                let want = a * (10.0 * s.viscosity as f64) * dt as f64;
                let got = (out[i] - v[i]).as_dvec3();
                worst = worst.max((got - want).length());
                scale = scale.max(want.length());
            }
        }
        assert!(scale > 1e-4, "viscous change {scale} m/s");
        // c_ij is stored in half precision: each term rounds by up to 2⁻¹¹.
        assert!(
            worst < 1e-3 * scale,
            "viscosity off by {worst} m/s of {scale}"
        );
    }

    /// The full loop (surface tension, XSPH, the fused warm start and
    /// divergence check) on the vector path against the scalar reference:
    /// the same velocities up to rounding, and the same divergence check
    /// bitwise where the vector sums ran (their rate is the rate pass's).
    #[test]
    fn full_vector_loop_matches_the_scalar_one() {
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        // A jittered 1 mm lattice block (h = 2 mm) on a wall, several chunks.
        let mut x = vec![];
        for k in 0..8 {
            for j in 0..24 {
                for i in 0..24 {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * 0.001 + Vec3::splat(0.004);
                    x.push(p + Vec3::new(rnd(), rnd(), rnd()) * 0.0002);
                }
            }
        }
        let wall: Vec<Vec3> = (0..32 * 32)
            .map(|n| Vec3::new((n % 32) as f32, (n / 32) as f32, 2.5) * 0.001)
            .collect();
        let h = 0.002;
        let grid = Grid::new(DVec3::ZERO, DVec3::splat(0.04), h as f64);
        let (mut keys, mut cells, mut perm) = (vec![], CellIndex::default(), vec![]);
        sort_by_cell(&grid, &x, &mut keys, &mut cells, &mut perm);
        let x: Vec<Vec3> = perm.iter().map(|&p| x[p as usize]).collect();
        let n = x.len();
        let volume = 1e-9;
        let boundary = BoundarySet::new(&grid, wall, volume);
        let mut chunks = vec![];
        make_chunks(&cells, &mut chunks);
        let mut local = vec![Local::default(); n];
        let kernel = CubicSpline::new(h);
        let mut around = Around::default();
        around.update(&grid, &cells, &boundary);
        build_lists(
            &around,
            &cells,
            &x,
            &Soa::new(&x),
            &boundary,
            &kernel,
            volume,
            &mut chunks,
            &mut local,
            None,
        );
        assert!(chunks.len() > 2, "{} chunks", chunks.len());
        let v: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(rnd(), rnd(), rnd()) * 0.1)
            .collect();
        let warm: Vec<f32> = (0..n).map(|_| (rnd() + 0.5) * 0.2).collect();
        let ext: Vec<Vec3> = (0..n).map(|_| Vec3::new(0.0, rnd(), 3.0)).collect();
        let dt = 0.001;
        let cohesion = Cohesion::new(h);
        let fs = ForceSettings {
            viscosity: 5e-6,
            gamma: cohesion_coefficient(0.029, 1210.0, &cohesion) as f32,
            rest_density: 1210.0,
            volume,
            h,
            gravity: Vec3::new(0.0, 0.0, -9.81),
            xsph: 0.05,
        };
        let visc = 10.0 * fs.viscosity;
        let cx = ForcesCx {
            local: &local,
            x: &x,
            v: &v,
            external: &ext,
            cohesion: &cohesion,
            kernel: &kernel,
            s: &fs,
            warm: &warm,
            dt,
            tc: simd::TensionConsts {
                visc,
                gamma: fs.gamma,
                xsph: true,
                h,
                inv_h: 1.0 / h,
                w_k: kernel.w0(),
                c_k: cohesion.k(),
                c_c: cohesion.c0(),
                mass: fs.rest_density * volume,
            },
        };
        // The reference: the scalar loop, chunk by chunk.
        let mut want = vec![Vec3::ZERO; n];
        let mut want_dk = vec![0.0f32; n];
        for ((ch, out), r) in chunks
            .iter()
            .zip(split_mut(&chunks, &mut want))
            .zip(split_mut(&chunks, &mut want_dk))
        {
            full_chunk(&cx, ch, out, Some(r), false);
        }
        let mut got = vec![Vec3::ZERO; n];
        let mut got_dk = vec![0.0f32; n];
        integrate_forces(
            &chunks,
            &local,
            &x,
            &v,
            &ext,
            &cohesion,
            &kernel,
            &fs,
            &warm,
            dt,
            &mut got,
            Some(&mut got_dk),
        );
        // Each term's scale: the change of velocity by each force alone.
        let dv: Vec<f32> = (0..n).map(|i| (want[i] - v[i]).length()).collect();
        let scale = dv.iter().copied().fold(0.0, f32::max);
        assert!(scale > 1e-3, "velocity change {scale} m/s");
        let worst = (0..n)
            .map(|i| (got[i] - want[i]).length())
            .fold(0.0, f32::max);
        assert!(worst < 2e-5 * scale, "off by {worst} m/s of {scale}");
        // Surface tension and XSPH did act: without them the velocities differ.
        let plain = ForceSettings {
            gamma: 0.0,
            xsph: 0.0,
            ..fs
        };
        let mut bare = vec![Vec3::ZERO; n];
        integrate_forces(
            &chunks, &local, &x, &v, &ext, &cohesion, &kernel, &plain, &warm, dt, &mut bare, None,
        );
        let moved = (0..n)
            .map(|i| (bare[i] - want[i]).length())
            .fold(0.0, f32::max);
        assert!(
            moved > 100.0 * worst.max(1e-9),
            "tension and XSPH moved {moved} m/s"
        );
        // The fused check against the rate pass.
        let mut dk = vec![0.0f32; n];
        divergence_rates(&chunks, &local, &v, &mut dk, dt);
        let vector = simd::isa() >= simd::Isa::Avx2;
        // The full loop runs 8 lanes on AVX-512 too, the rate pass 16 there:
        // the same terms summed in another order, equal to f32 rounding.
        let same_lanes = simd::isa() == simd::Isa::Avx2;
        let dk_max = dk.iter().fold(0.0f32, |a, b| a.max(b.abs()));
        let mut rows = 0;
        for ch in &chunks {
            for i in ch.begin..ch.end {
                if vector && (ch.hi as usize) < n {
                    if same_lanes {
                        assert_eq!(got_dk[i], dk[i], "particle {i}");
                    } else {
                        let tol = 1e-6 * dk_max;
                        assert!(
                            (got_dk[i] - dk[i]).abs() <= tol,
                            "particle {i}: {} vs {}",
                            got_dk[i],
                            dk[i]
                        );
                    }
                    rows += 1;
                } else {
                    assert!((got_dk[i] - dk[i]).abs() <= 1e-4 * dk[i].abs().max(1.0));
                }
            }
        }
        assert!(!vector || rows > n / 2, "{rows} of {n} on the vector path");
    }
}
