//! The magnetization solve (Eq. 5): find M with M = f(H) at every particle,
//! H = H0 − M/3 + V Σ_j T(x_i − x_j) M_j.
//!
//! For a linear fluid the system (I/χ + N) M = H0 (N: the discrete
//! demagnetization operator, N = I/3 − V T) is symmetric positive definite,
//! so we use conjugate gradients with a Jacobi preconditioner (the paper uses
//! Gauss–Seidel, which needs particles updated one after another and so does
//! not fit a fast summation; plain Jacobi diverges on thin layers once χ > 1).
//! The Langevin law is handled by Newton's method on M (each step a linear
//! SPD solve with the law's tangent, see [`solve`]), warm-started from the
//! last step.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::inverse::inverse_langevin;
use super::near::NearOperator;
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
    /// Wall time of the evaluations with the accurate sum, s.
    pub field_s: f64,
    /// Wall time of the CG products (with `inner` where given), s.
    pub products_s: f64,
    /// Wall time of the near-field sweeps of the preconditioner, s.
    pub near_s: f64,
}

/// The CG steps' preconditioner: block Jacobi, (G_i + I/3)⁻¹ at every
/// particle, then `sweeps` Jacobi sweeps z ← (G + I/3)⁻¹ (r + K z) on the
/// near-field system (G + I/3 − K) z = r, K = [`NearOperator`] (symmetric, so
/// the preconditioner is too). Measured on the coupled bench (40,960
/// particles, 150 steps, the predictor of [`predictor_step`] on): the first
/// CG step leaves a relative residual of 2.0e-3 with block Jacobi alone,
/// 8.9e-4 / 5.4e-4 with 1 sweep at R = 2 spacings (without / with the
/// predictor), 4.2e-4 with 2 sweeps (max 7.5e-4), 4.2e-4 with 3.
pub struct Preconditioner<'a> {
    /// The near-field operator, or none for block Jacobi alone.
    pub near: Option<&'a mut NearOperator>,
    /// Jacobi sweeps on the near-field system.
    pub sweeps: usize,
}

impl Preconditioner<'static> {
    /// Block Jacobi alone.
    pub fn block_jacobi() -> Self {
        Self {
            near: None,
            sweeps: 0,
        }
    }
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

/// dL/dξ = 1/ξ² − 1/sinh²ξ, by its series 1/3 − ξ²/15 + 2ξ⁴/189 for
/// |ξ| < 0.05 (where the difference cancels).
pub fn langevin_slope(xi: f64) -> f64 {
    let a = xi.abs();
    if a < 0.05 {
        let x2 = xi * xi;
        1.0 / 3.0 + x2 * (-1.0 / 15.0 + x2 * 2.0 / 189.0)
    } else if a > 20.0 {
        1.0 / (xi * xi)
    } else {
        1.0 / (xi * xi) - 1.0 / xi.sinh().powi(2)
    }
}

/// The law inverted at one particle: the field H = g(M) at which the law
/// gives M, and the tangent dg/dM = a I + b m̂m̂ᵀ (a = 1/χ_secant,
/// b = 1/χ_differential − 1/χ_secant; both χ in the direction of M).
#[derive(Clone, Copy, Debug, Default)]
struct Inverse {
    h: Vec3,
    a: f32,
    b: f32,
    u: Vec3,
}

impl Inverse {
    /// G x = a x + b (u·x) u.
    fn tangent(&self, x: Vec3) -> Vec3 {
        self.a * x + self.b * self.u.dot(x) * self.u
    }
    /// (G + I/3)⁻¹ x, the block-Jacobi preconditioner.
    fn precondition(&self, x: Vec3) -> Vec3 {
        let d = self.a + 1.0 / 3.0;
        (x - (self.b / (d + self.b)) * self.u.dot(x) * self.u) / d
    }
}

impl Law {
    /// H = g(M) and its tangent (see [`Inverse`]). Magnetizations at or
    /// beyond saturation are taken just below it.
    fn inverse(&self, m: Vec3) -> Inverse {
        let md = m.as_dvec3();
        let len = md.length();
        match *self {
            Law::Linear { chi } => Inverse {
                h: (md / chi).as_vec3(),
                a: (1.0 / chi) as f32,
                b: 0.0,
                u: Vec3::ZERO,
            },
            Law::Langevin { chi0, ms } => {
                if len == 0.0 {
                    return Inverse {
                        h: Vec3::ZERO,
                        a: (1.0 / chi0) as f32,
                        b: 0.0,
                        u: Vec3::ZERO,
                    };
                }
                // y = L(ξ): from a table (see [`super::inverse`]).
                let y = (len / ms).min(1.0 - 1e-9);
                let (xi, slope) = inverse_langevin(y);
                let h_len = xi * ms / (3.0 * chi0);
                let chi_s = len / h_len;
                let chi_d = 3.0 * chi0 * slope;
                let u = md / len;
                Inverse {
                    h: (u * h_len).as_vec3(),
                    a: (1.0 / chi_s) as f32,
                    b: (1.0 / chi_d - 1.0 / chi_s) as f32,
                    u: u.as_vec3(),
                }
            }
        }
    }
}

/// Applies the Newton matrix: y = (G_i + I/3) x − V T x.
fn apply(
    sum: &mut DipoleSum,
    v: f32,
    inv: &[Inverse],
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
        .zip(x.par_iter().zip(inv.par_iter()))
        .for_each(|(y, (x, g))| *y = g.tangent(*x) + *x / 3.0 - *y);
}

/// Solves for M given H0 at every particle by Newton's method on
/// F(M) = H(M) − g(M) = 0, H(M) = H0 − M/3 + V T M and g the law inverted
/// (H as a function of M): each step solves the symmetric positive definite
/// (G + N) ΔM = F(M) (G = dg/dM, N = I/3 − V T) by conjugate gradients with a
/// block-Jacobi preconditioner. For a linear law this is one CG solve of
/// (I/χ + N) M = H0. H after a step follows from the CG recurrences, H(M + ΔM)
/// = H(M) − N ΔM, so a step costs one field evaluation per CG iteration and
/// only the first step one more for F. `m` holds the warm start and receives
/// the result; `h` receives H for the returned M (its input is not used).
///
/// With `inner`, a cheaper, less accurate sum over the same particles, the
/// CG products use it and only F(M) at the start uses `sum` (defect
/// correction): ΔM is then off by about the inner sum's relative error, and
/// so are H's change N ΔM and the residual estimated after the step. That is
/// small while ΔM is small against M (a warm start), and the next solve
/// starts from an accurate F again.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    sum: &mut DipoleSum,
    mut inner: Option<&mut DipoleSum>,
    law: Law,
    h0: &[Vec3],
    m: &mut [Vec3],
    h: &mut [Vec3],
    s: &SolveSettings,
    pre: Preconditioner<'_>,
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
    let norm = |x: &[Vec3]| psum(n, |i| x[i].length_squared() as f64).sqrt() / b_norm;
    let mut tmp = vec![Vec3::ZERO; n];
    let mut ax = vec![Vec3::ZERO; n];
    let mut r = vec![Vec3::ZERO; n];
    let mut z = vec![Vec3::ZERO; n];
    let mut p = vec![Vec3::ZERO; n];
    let mut dm = vec![Vec3::ZERO; n];
    let mut f = vec![Vec3::ZERO; n];
    let mut inv = vec![Inverse::default(); n];
    let sweeps = pre.sweeps;
    let mut near = pre.near.filter(|_| sweeps > 0);
    let mut kz = match near {
        Some(_) => vec![Vec3::ZERO; n],
        None => Vec::new(),
    };
    // H(M) for the current M: one evaluation.
    let clock = std::time::Instant::now();
    total_field(sum, v, h0, m, &mut tmp, h);
    rep.field_s += clock.elapsed().as_secs_f64();
    rep.evaluations += 1;
    let residual = |m: &[Vec3], h: &[Vec3], inv: &mut [Inverse], f: &mut [Vec3]| {
        inv.par_iter_mut()
            .zip(f.par_iter_mut())
            .zip(m.par_iter().zip(h.par_iter()))
            .for_each(|((g, f), (m, h))| {
                *g = law.inverse(*m);
                *f = *h - g.h;
            });
        norm(f)
    };
    let mut res = residual(m, h, &mut inv, &mut f);
    let max_outer = match law {
        Law::Linear { .. } => 1,
        Law::Langevin { .. } => 50,
    };
    // The first residual may already do; after a Newton step, within twice the tolerance.
    let mut limit = s.tolerance;
    while res > limit && rep.outer < max_outer && rep.evaluations < s.max_iterations {
        rep.outer += 1;
        limit = 2.0 * s.tolerance;
        // CG on (G + N) ΔM = F from ΔM = 0.
        dm.par_iter_mut().for_each(|x| *x = Vec3::ZERO);
        r.copy_from_slice(&f);
        // z = P r and r·z; block Jacobi alone should the near sweeps ever
        // give r·z ≤ 0 (P not positive definite: particles far closer
        // than their spacing), for the rest of the solve.
        let mut precond = |z: &mut [Vec3], r: &[Vec3], inv: &[Inverse], rep: &mut SolveReport| {
            let clock = std::time::Instant::now();
            let block = |z: &mut [Vec3]| {
                z.par_iter_mut()
                    .zip(r.par_iter().zip(inv.par_iter()))
                    .for_each(|(z, (r, g))| *z = g.precondition(*r))
            };
            block(z);
            if let Some(op) = near.as_deref_mut() {
                for _ in 0..sweeps {
                    op.apply(z, &mut kz, false);
                    z.par_iter_mut()
                        .zip(r.par_iter().zip(inv.par_iter().zip(kz.par_iter())))
                        .for_each(|(z, (r, (g, k)))| *z = g.precondition(*r + *k));
                }
            }
            let mut rz = psum(n, |i| r[i].dot(z[i]) as f64);
            if near.is_some() && !(rz > 0.0) {
                near = None;
                block(z);
                rz = psum(n, |i| r[i].dot(z[i]) as f64);
            }
            rep.near_s += clock.elapsed().as_secs_f64();
            rz
        };
        let mut rz = precond(&mut z, &r, &inv, &mut rep);
        p.copy_from_slice(&z);
        let mut rnorm = res;
        while rnorm > s.tolerance && rep.evaluations < s.max_iterations {
            let op = match inner.as_deref_mut() {
                Some(cheap) => cheap,
                None => &mut *sum,
            };
            let clock = std::time::Instant::now();
            apply(op, v, &inv, &p, &mut tmp, &mut ax);
            rep.products_s += clock.elapsed().as_secs_f64();
            rep.evaluations += 1;
            let pap = psum(n, |i| p[i].dot(ax[i]) as f64);
            if !(pap > 0.0) {
                // Not positive definite here (particles far closer than their spacing).
                break;
            }
            let alpha = (rz / pap) as f32;
            dm.par_iter_mut()
                .zip(p.par_iter())
                .for_each(|(x, p)| *x += alpha * *p);
            r.par_iter_mut()
                .zip(ax.par_iter())
                .for_each(|(r, a)| *r -= alpha * *a);
            rnorm = norm(&r);
            if rnorm <= s.tolerance || rep.evaluations >= s.max_iterations {
                break;
            }
            let rz_new = precond(&mut z, &r, &inv, &mut rep);
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            p.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(p, z)| *p = *z + beta * *p);
        }
        // N ΔM = (G + N) ΔM − G ΔM, and (G + N) ΔM = F − r: into `ax`.
        ax.par_iter_mut()
            .zip(f.par_iter().zip(r.par_iter()))
            .zip(dm.par_iter().zip(inv.par_iter()))
            .for_each(|((nd, (f, r)), (d, g))| *nd = *f - *r - g.tangent(*d));
        // Step s ΔM with H = H(M) − s N ΔM (exact: H is linear in M), halved
        // while it does not lower the residual.
        let mut step = 1.0f32;
        let before = res;
        loop {
            p.par_iter_mut()
                .zip(m.par_iter().zip(dm.par_iter()))
                .for_each(|(t, (m, d))| *t = *m + step * *d);
            z.par_iter_mut()
                .zip(h.par_iter().zip(ax.par_iter()))
                .for_each(|(t, (h, nd))| *t = *h - step * *nd);
            res = residual(&p, &z, &mut inv, &mut f);
            if res < before || step < 0.1 {
                break;
            }
            step *= 0.5;
        }
        m.copy_from_slice(&p);
        h.copy_from_slice(&z);
    }
    rep.residual = res;
    rep.converged = res <= limit;
    rep
}

/// The predictor of a step's warm start: one block-Jacobi step on the law
/// at the estimated field, m ← m + (G + I/3)⁻¹ (h_est − g(m)) at every
/// particle (G the law's inverse tangent at m). With h_est from
/// [`super::near::Predictor`], the first accurate residual on the coupled
/// bench is 6.8e-3 instead of 1.0e-2 (more sweeps on the near field here
/// gave the same).
pub fn predictor_step(law: Law, m: &mut [Vec3], h_est: &[Vec3]) {
    m.par_iter_mut().zip(h_est.par_iter()).for_each(|(m, h)| {
        let g = law.inverse(*m);
        *m += g.precondition(*h - g.h);
    });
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

    /// The law's inverse at a particle (from the table of ξ = L⁻¹(y)): the
    /// field must be the law's inverse to f32 rounding, against a bisection
    /// on L in f64, from the linear range to near saturation.
    #[test]
    fn inverse_law_is_exact_to_single_precision() {
        let (chi0, ms) = (1.5, 30e3);
        let law = Law::Langevin { chi0, ms };
        for k in 1..200 {
            let y = k as f64 / 200.0;
            let m = Vec3::new(0.0, 0.0, (y * ms) as f32);
            let yf = m.z as f64 / ms;
            let want = super::super::inverse::inverse_by_bisection(yf) * ms / (3.0 * chi0);
            let got = law.inverse(m).h.z as f64;
            let e = (got - want).abs() / want;
            assert!(
                e < 3e-7,
                "M/Ms {yf}: H {got} against {want} (relative {e:e})"
            );
        }
    }

    #[test]
    fn inverse_law_returns_the_field_and_its_tangent_matches_finite_differences() {
        let law = Law::Langevin {
            chi0: 1.5,
            ms: 30e3,
        };
        for h in [
            Vec3::new(0.0, 0.0, 1e-3),
            Vec3::new(300.0, -200.0, 5e3),
            Vec3::new(0.0, 2e4, 3e4),
            Vec3::new(1e6, 0.0, 0.0),
        ] {
            let m = law.magnetization(h);
            let inv = law.inverse(m);
            let e = (inv.h - h).length() / h.length();
            assert!(e < 1e-4, "h {h}: g(M(h)) = {} (relative error {e})", inv.h);
            // dg/dM along and across M, against central differences in f64.
            let md = m.as_dvec3();
            for dir in [md.normalize(), md.normalize().any_orthonormal_vector()] {
                let eps = 1e-4 * md.length().max(1.0);
                let hi = law.inverse((md + dir * eps).as_vec3()).h.as_dvec3();
                let lo = law.inverse((md - dir * eps).as_vec3()).h.as_dvec3();
                let fd = (hi - lo) / (2.0 * eps);
                let an = inv.tangent(dir.as_vec3()).as_dvec3();
                let rel = (fd - an).length() / an.length();
                assert!(
                    rel < 2e-2,
                    "h {h}, dir {dir}: tangent {an} vs differences {fd}"
                );
            }
        }
        // The linear law: g(M) = M/χ, tangent I/χ.
        let lin = Law::Linear { chi: 2.0 };
        let inv = lin.inverse(Vec3::new(2.0, 4.0, -6.0));
        assert_eq!(inv.h, Vec3::new(1.0, 2.0, -3.0));
        assert_eq!(inv.tangent(Vec3::X), Vec3::X * 0.5);
    }
}
