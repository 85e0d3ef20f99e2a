//! Non-pressure accelerations: gravity, the external force density,
//! viscosity and surface tension (paper Eq. 2's ν∇²u and F).

use glam::Vec3;
use rayon::prelude::*;

use super::kernel::{Cohesion, CubicSpline};
use super::neighbors::{Chunk, Local, split_mut};
use super::simd;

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

/// Surface normals n_i = h Σ_j V_j ∇W_ij (Akinci et al. 2013, Eq. 5).
pub fn normals(chunks: &[Chunk], h: f32, n: &mut [Vec3]) {
    let parts = split_mut(chunks, n);
    chunks.par_iter().zip(parts).for_each(|(ch, out)| {
        for i in ch.begin..ch.end {
            let p = ch.of(i);
            let sum: Vec3 = (0..p.len()).map(|k| p.get(k).1).sum();
            out[i - ch.begin] = sum * h;
        }
    });
}

/// Writes v* = v + dt a_nonpressure into `v_out`.
///
/// Viscosity: the SPH Laplacian of Monaghan 2005 (as in SPlisHSPlasH's
/// "standard" model), a_i = 2(d+2) ν Σ_j V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij.
/// Surface tension (σ > 0): Akinci et al. 2013 cohesion (Eq. 1) plus
/// curvature (Eq. 4), scaled by K_ij = 2ρ0/(ρ_i + ρ_j) (Eq. 6).
/// XSPH (ε > 0) blends each velocity towards its neighbours' — numerical
/// damping of particle noise, off by default.
/// `external` is an acceleration per particle (force density / ρ0) or empty.
/// `warm` (or empty) is a pressure stiffness whose acceleration
/// (`pressure::apply_pressure`) is applied in the same pass: the density
/// solve's warm start, fused here to save a pass over the lists.
#[allow(clippy::too_many_arguments)]
pub fn integrate_forces(
    chunks: &[Chunk],
    local: &[Local],
    x: &[Vec3],
    v: &[Vec3],
    normals: &[Vec3],
    external: &[Vec3],
    cohesion: &Cohesion,
    kernel: &CubicSpline,
    s: &ForceSettings,
    warm: &[f32],
    dt: f32,
    v_out: &mut [Vec3],
) {
    assert!(warm.is_empty() || warm.len() == v.len());
    let eps = 0.01 * s.h * s.h;
    let visc = 10.0 * s.viscosity;
    let mass = s.rest_density * s.volume;
    let tension = s.gamma > 0.0 && !normals.is_empty();
    // List indices are below the chunks' end, which `split_mut` checks against v_out.
    assert!(x.len() == v.len() && v.len() == v_out.len());
    let parts = split_mut(chunks, v_out);
    // Viscosity (and the warm start) alone, the common case, has a vector loop.
    let simple = !tension && s.xsph == 0.0;
    let avx512 = simple && simd::avx512();
    chunks.par_iter().zip(parts).for_each(|(ch, out)| {
        #[cfg(target_arch = "x86_64")]
        if avx512 {
            // SAFETY: AVX-512F checked; list indices are particles of x, v and warm.
            unsafe {
                viscosity_chunk_avx512(ch, local, x, v, external, s, warm, eps, visc, dt, out)
            };
            return;
        }
        let _ = avx512;
        for i in ch.begin..ch.end {
            let (xi, vi) = (x[i], v[i]);
            let p = ch.of(i);
            let mut a = s.gravity;
            if let Some(e) = external.get(i) {
                a += *e;
            }
            let mut av = Vec3::ZERO;
            let mut at = Vec3::ZERO;
            let mut ax = Vec3::ZERO;
            let mut ap = Vec3::ZERO;
            let ki = warm.get(i).copied().unwrap_or(0.0);
            for k in 0..p.len() {
                let (j, gij) = p.get(k);
                let d = xi - x[j];
                let r2 = d.length_squared();
                let vij = vi - v[j];
                av += gij * (vij.dot(d) / (r2 + eps));
                if let Some(kj) = warm.get(j) {
                    ap += gij * (ki + kj);
                }
                if s.xsph > 0.0 {
                    ax -= vij * kernel.w(r2.sqrt());
                }
                if tension {
                    let r = r2.sqrt();
                    let kij = 2.0 / (local[i].density + local[j].density);
                    let coh = d * (mass * cohesion.c(r) / r.max(1e-12));
                    // Akinci et al. weigh curvature against cohesion with masses in kg
                    // (F = −γ m_i (n_i − n_j)): the same γ here, times 1 kg/m³.
                    let curv = normals[i] - normals[j];
                    at -= (coh + curv) * kij;
                }
            }
            a += av * visc + at * s.gamma;
            if !warm.is_empty() {
                a -= ap + local[i].grad_b * (2.0 * ki);
            }
            // XSPH: v_i += ε Σ_j V_j (v_j − v_i) W_ij.
            out[i - ch.begin] = vi + a * dt + ax * (s.xsph * s.volume);
        }
    });
}

/// The chunk loop of [`integrate_forces`] for viscosity without surface
/// tension or XSPH, compiled for AVX-512 as a whole (same terms as the
/// scalar loop).
///
/// # Safety
/// AVX-512F; the chunk's list indices lie inside `x`, `v` (same length) and
/// `warm` (unless empty).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn viscosity_chunk_avx512(
    ch: &Chunk,
    local: &[Local],
    x: &[Vec3],
    v: &[Vec3],
    external: &[Vec3],
    s: &ForceSettings,
    warm: &[f32],
    eps: f32,
    visc: f32,
    dt: f32,
    out: &mut [Vec3],
) {
    for i in ch.begin..ch.end {
        let (xi, vi) = (x[i], v[i]);
        let mut a = s.gravity;
        if let Some(e) = external.get(i) {
            a += *e;
        }
        let ki = warm.get(i).copied().unwrap_or(0.0);
        // SAFETY: forwarded from the caller.
        let (av, ap) = unsafe { simd::viscosity_sum(ch.of(i), x, v, warm, xi, vi, ki, eps) };
        a += av * visc;
        if !warm.is_empty() {
            a -= ap + local[i].grad_b * (2.0 * ki);
        }
        out[i - ch.begin] = vi + a * dt;
    }
}
