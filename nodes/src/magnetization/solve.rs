//! The magnetization solve (Eq. 5): find M with M = f(H) at every particle,
//! H = H0 − M/3 + V Σ_j T(x_i − x_j) M_j.
//!
//! For a linear fluid the system (I/χ + N) M = H0 (N: the discrete
//! demagnetization operator, N = I/3 − V T) is symmetric positive definite,
//! so we use conjugate gradients with a Jacobi preconditioner (the paper uses
//! Gauss–Seidel, which needs particles updated one after another and so does
//! not fit a fast summation; plain Jacobi diverges on thin layers once χ > 1).
//! The Langevin law is handled by Picard iteration on the secant
//! susceptibility χ_i = |M(H_i)|/|H_i| ≤ χ0: each outer step is a linear SPD
//! solve, warm-started from the last.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::tree::DipoleSum;

/// Magnetization law M(H), M ∥ H.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    /// M = χ H.
    Linear {
        /// Susceptibility χ (dimensionless, > 0).
        chi: f64,
    },
    /// M = Ms L(3 χ0 |H| / Ms) Ĥ, L(ξ) = coth ξ − 1/ξ.
    Langevin {
        /// Initial susceptibility χ0 (dimensionless, > 0).
        chi0: f64,
        /// Saturation magnetization Ms, A/m.
        ms: f64,
    },
}

/// The Langevin function L(ξ) = coth ξ − 1/ξ, using its series
/// ξ/3 − ξ³/45 + 2ξ⁵/945 − ξ⁷/4725 for |ξ| < 0.05 (truncation < 1e-14), where the difference cancels.
pub fn langevin(xi: f64) -> f64 {
    let a = xi.abs();
    if a < 0.05 {
        let x2 = xi * xi;
        xi * (1.0 / 3.0 + x2 * (-1.0 / 45.0 + x2 * (2.0 / 945.0 - x2 / 4725.0)))
    } else if a > 20.0 {
        xi.signum() - 1.0 / xi
    } else {
        1.0 / xi.tanh() - 1.0 / xi
    }
}

impl Law {
    /// Secant susceptibility |M(H)|/|H| at field magnitude `h` (A/m); χ0 at h = 0.
    pub fn secant_chi(&self, h: f64) -> f64 {
        match *self {
            Law::Linear { chi } => chi,
            Law::Langevin { chi0, ms } => {
                let xi = 3.0 * chi0 * h / ms;
                if xi < 1e-2 {
                    // 3L(ξ)/ξ = 1 − ξ²/15 + 2ξ⁴/315: no 0/0 at H = 0.
                    let x2 = xi * xi;
                    chi0 * (1.0 + x2 * (-1.0 / 15.0 + x2 * 2.0 / 315.0))
                } else {
                    ms * langevin(xi) / h
                }
            }
        }
    }

    /// M (A/m) at field `h` (A/m).
    pub fn magnetization(&self, h: Vec3) -> Vec3 {
        let hd = h.as_dvec3();
        (hd * self.secant_chi(hd.length())).as_vec3()
    }
}

/// Solver settings.
#[derive(Clone, Copy, Debug)]
pub struct SolveSettings {
    /// Relative residual ‖H0 − A M‖ / ‖H0‖ to reach.
    pub tolerance: f64,
    /// Most field evaluations (CG iterations, over all outer steps).
    pub max_iterations: usize,
    /// Particle volume V, m³.
    pub volume: f64,
}

/// What a solve did.
#[derive(Clone, Copy, Debug, Default)]
pub struct SolveReport {
    /// Field evaluations (initial residual plus CG iterations).
    pub evaluations: usize,
    /// Outer (nonlinear) steps.
    pub outer: usize,
    /// Final relative residual ‖M/χ(H) − H‖ / ‖H0‖ of the nonlinear equations.
    pub residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
}

const CHUNK: usize = 4096;

/// Deterministic parallel Σ f(i) in f64: fixed chunks, summed in order.
fn psum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).sum())
        .collect();
    parts.iter().sum()
}

/// Applies A: y = (1/χ_i + 1/3) x − V T x.
fn apply(
    sum: &mut DipoleSum,
    v: f32,
    diag: &[f32],
    x: &[Vec3],
    moments: &mut [Vec3],
    y: &mut [Vec3],
) {
    moments
        .par_iter_mut()
        .zip(x.par_iter())
        .for_each(|(m, x)| *m = *x * v);
    sum.field(moments, y);
    y.par_iter_mut()
        .zip(x.par_iter().zip(diag.par_iter()))
        .for_each(|(y, (x, d))| *y = *x * *d - *y);
}

/// Solves for M given H0 at every particle. `m` holds the warm start and
/// receives the result; `h` holds an estimate of the total field H (A/m),
/// used for the first secant susceptibility (last step's H, or H0 − M/3),
/// and receives H for the returned M.
pub fn solve(
    sum: &mut DipoleSum,
    law: Law,
    h0: &[Vec3],
    m: &mut [Vec3],
    h: &mut [Vec3],
    s: &SolveSettings,
) -> SolveReport {
    let n = h0.len();
    let v = s.volume as f32;
    let mut rep = SolveReport::default();
    let b_norm = psum(n, |i| h0[i].length_squared() as f64).sqrt();
    if n == 0 || b_norm == 0.0 {
        m.iter_mut().for_each(|x| *x = Vec3::ZERO);
        h.copy_from_slice(h0);
        rep.converged = true;
        return rep;
    }
    let mut tmp = vec![Vec3::ZERO; n];
    let mut ax = vec![Vec3::ZERO; n];
    let mut r = vec![Vec3::ZERO; n];
    let mut z = vec![Vec3::ZERO; n];
    let mut p = vec![Vec3::ZERO; n];
    let mut diag = vec![0f32; n];
    // Field used for the secant susceptibility; `exact` once it is H(M) for the current M.
    let mut hcur: Vec<Vec3> = h.to_vec();
    let mut exact = false;
    let max_outer = match law {
        Law::Linear { .. } => 1,
        Law::Langevin { .. } => 50,
    };
    loop {
        rep.outer += 1;
        diag.par_iter_mut()
            .zip(hcur.par_iter())
            .for_each(|(d, hh)| {
                *d = (1.0 / law.secant_chi(hh.as_dvec3().length()) + 1.0 / 3.0) as f32;
            });
        // r = b − A x; once H(M) is known, r = H(M) − M/χ needs no evaluation.
        if exact {
            r.par_iter_mut()
                .zip(hcur.par_iter().zip(m.par_iter().zip(diag.par_iter())))
                .for_each(|(r, (hh, (mm, d)))| *r = *hh - *mm * (*d - 1.0 / 3.0));
        } else {
            apply(sum, v, &diag, m, &mut tmp, &mut ax);
            rep.evaluations += 1;
            r.par_iter_mut()
                .zip(h0.par_iter().zip(ax.par_iter()))
                .for_each(|(r, (b, a))| *r = *b - *a);
        }
        let precond = |z: &mut [Vec3], r: &[Vec3], diag: &[f32]| {
            z.par_iter_mut()
                .zip(r.par_iter().zip(diag.par_iter()))
                .for_each(|(z, (r, d))| *z = *r / *d);
        };
        precond(&mut z, &r, &diag);
        p.copy_from_slice(&z);
        let mut rz = psum(n, |i| r[i].dot(z[i]) as f64);
        let mut rnorm = psum(n, |i| r[i].length_squared() as f64).sqrt();
        while rnorm / b_norm > s.tolerance && rep.evaluations < s.max_iterations {
            apply(sum, v, &diag, &p, &mut tmp, &mut ax);
            rep.evaluations += 1;
            let pap = psum(n, |i| p[i].dot(ax[i]) as f64);
            if !(pap > 0.0) {
                // Not positive definite here (particles far closer than their spacing).
                break;
            }
            let alpha = (rz / pap) as f32;
            m.par_iter_mut()
                .zip(p.par_iter())
                .for_each(|(x, p)| *x += alpha * *p);
            r.par_iter_mut()
                .zip(ax.par_iter())
                .for_each(|(r, a)| *r -= alpha * *a);
            precond(&mut z, &r, &diag);
            let rz_new = psum(n, |i| r[i].dot(z[i]) as f64);
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            p.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(p, z)| *p = *z + beta * *p);
            rnorm = psum(n, |i| r[i].length_squared() as f64).sqrt();
        }
        // H(M) = H0 − M/3 + V T M = r + (1/χ) M, with r = H0 − A M the CG
        // residual (its recurrence matches the true residual to rounding), so
        // no further evaluation is needed.
        h.par_iter_mut()
            .zip(r.par_iter().zip(m.par_iter().zip(diag.par_iter())))
            .for_each(|(h, (r, (mm, d)))| *h = *r + *mm * (*d - 1.0 / 3.0));
        // Residual of the nonlinear equations: M/χ(H) − H, relative to H0.
        let res = psum(n, |i| {
            let chi = law.secant_chi(h[i].as_dvec3().length());
            (m[i].as_dvec3() / chi - h[i].as_dvec3()).length_squared()
        })
        .sqrt()
            / b_norm;
        rep.residual = res;
        rep.converged = res <= s.tolerance * 2.0;
        if rep.converged || rep.outer >= max_outer || rep.evaluations >= s.max_iterations {
            break;
        }
        hcur.copy_from_slice(h);
        exact = true;
    }
    rep
}

/// H = H0 − M/3 + V T M.
pub fn total_field(
    sum: &mut DipoleSum,
    v: f32,
    h0: &[Vec3],
    m: &[Vec3],
    moments: &mut [Vec3],
    h: &mut [Vec3],
) {
    moments
        .par_iter_mut()
        .zip(m.par_iter())
        .for_each(|(mo, m)| *mo = *m * v);
    sum.field(moments, h);
    h.par_iter_mut()
        .zip(h0.par_iter().zip(m.par_iter()))
        .for_each(|(h, (h0, m))| *h = *h0 - *m / 3.0 + *h);
}

/// Mean of vectors in f64 (for checks and metrics).
pub fn mean(v: &[Vec3]) -> DVec3 {
    v.iter().map(|x| x.as_dvec3()).sum::<DVec3>() / v.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn langevin_has_initial_slope_chi0_and_saturates_at_ms() {
        let law = Law::Langevin {
            chi0: 2.0,
            ms: 30e3,
        };
        // Initial slope.
        for h in [0.0, 1e-9, 1e-3, 1.0] {
            let chi = law.secant_chi(h);
            assert!((chi / 2.0 - 1.0).abs() < 1e-6, "h {h}: chi {chi}");
        }
        // Saturation.
        let m = law.magnetization(Vec3::new(0.0, 0.0, 1e8)).z as f64;
        assert!((m / 30e3 - 1.0).abs() < 1e-3, "{m}");
        // Continuity across the series switch and agreement with the closed form.
        let (lo, hi) = (
            langevin(0.05 * (1.0 - 1e-12)),
            langevin(0.05 * (1.0 + 1e-12)),
        );
        assert!((lo / hi - 1.0).abs() < 1e-11, "{lo} {hi}");
        let x: f64 = 0.5;
        assert!((langevin(x) - (1.0 / x.tanh() - 1.0 / x)).abs() < 1e-15);
        // No cancellation error near 0: L(ξ)/ξ → 1/3 to full precision.
        assert!((langevin(1e-8) / 1e-8 - 1.0 / 3.0).abs() < 1e-15);
        assert_eq!(law.magnetization(Vec3::ZERO), Vec3::ZERO);
    }
}
