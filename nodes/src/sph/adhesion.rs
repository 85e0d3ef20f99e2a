//! Wetting of the walls: the adhesion force of Akinci et al. 2013 (Eq. 7
//! there) between fluid and boundary particles,
//! F_i = −β m_i Σ_k Ψ_k A(|x_i − x_k|) (x_i − x_k)/|x_i − x_k|, Ψ_k = ρ0 ψ_k,
//! with their adhesion kernel A(r) = 0.007/h^3.25 (−4r²/h + 6r − 2h)^(1/4)
//! on h/2 < r ≤ h (Eq. 8 there).
//!
//! Without it the cohesion of the surface tension pulls the fluid together
//! and nothing holds it to the wall: a layer draws back from the dish wall
//! within 0.1 s, as if it did not wet it at all (issue 22). An oil-based
//! ferrofluid wets glass and plastic.
//!
//! β from the contact angle θ: the work of adhesion between the fluid and
//! the wall is W_a = σ(1 + cos θ) (Young–Dupré); for a pair force −u'(r)
//! between two half-spaces of number densities n_f and n_b the work to part
//! them is W = (π/4) n_f n_b ∫ r⁴ u'(r) dr (Kirkwood & Buff 1949, as
//! `forces::cohesion_coefficient` uses it for σ = W_c/2), and with
//! u' = β m Ψ A, n_f m = ρ0, n_b Ψ = ρ0 this gives
//! β = 4 σ (1 + cos θ) / (π ρ0² ∫ r⁴ A(r) dr).

use glam::Vec3;
use rayon::prelude::*;

use super::neighbors::{BoundarySet, Grid};

/// Akinci's adhesion kernel of support `h`, 1/m³.
pub fn adhesion_kernel(r: f32, h: f32) -> f32 {
    if 2.0 * r > h && r <= h {
        0.007 / h.powf(3.25) * (-4.0 * r * r / h + 6.0 * r - 2.0 * h).max(0.0).powf(0.25)
    } else {
        0.0
    }
}

/// ∫₀^h r⁴ A(r) dr, m² (midpoint rule, 4,000 intervals).
fn fourth_moment(h: f32) -> f64 {
    let n = 4000;
    let dr = h as f64 / n as f64;
    (0..n)
        .map(|i| {
            let r = (i as f64 + 0.5) * dr;
            r.powi(4) * adhesion_kernel(r as f32, h) as f64 * dr
        })
        .sum()
}

/// β (m⁴/(kg·s²), per unit of m_i Ψ_k) for surface tension `sigma` (N/m),
/// contact angle `theta` (rad), rest density `rho0` (kg/m³), support `h` (m).
pub fn adhesion_coefficient(sigma: f64, theta: f64, rho0: f64, h: f32) -> f64 {
    4.0 * sigma * (1.0 + theta.cos()) / (std::f64::consts::PI * rho0 * rho0 * fourth_moment(h))
}

/// Adds the adhesion acceleration (m/s²) of each particle at `x` toward the
/// boundary particles within `h` to `out`; `beta` from [`adhesion_coefficient`].
pub fn add_adhesion(
    grid: &Grid,
    boundary: &BoundarySet,
    x: &[Vec3],
    h: f32,
    beta: f32,
    rho0: f32,
    out: &mut [Vec3],
) {
    // a_i = F_i / m_i = −β ρ0 ψ Σ_k A(r) x̂_ik.
    let scale = -beta * rho0 * boundary.volume;
    out.par_iter_mut()
        .zip(x.par_iter())
        .for_each_init(Vec::new, |cells, (a, xi)| {
            grid.around(grid.rank(*xi), cells);
            let mut sum = Vec3::ZERO;
            for &c in cells.iter() {
                let (lo, hi) = (
                    boundary.cells.start[c as usize] as usize,
                    boundary.cells.start[c as usize + 1] as usize,
                );
                for xk in &boundary.x[lo..hi] {
                    let d = *xi - *xk;
                    let r = d.length();
                    if r > 0.0 {
                        sum += adhesion_kernel(r, h) / r * d;
                    }
                }
            }
            *a += scale * sum;
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_lives_on_the_outer_half_of_its_support_and_peaks_at_three_quarters() {
        let h = 2e-3;
        assert_eq!(adhesion_kernel(0.4 * h, h), 0.0);
        assert_eq!(adhesion_kernel(1.01 * h, h), 0.0);
        let peak = adhesion_kernel(0.75 * h, h);
        assert!(peak > adhesion_kernel(0.6 * h, h) && peak > adhesion_kernel(0.9 * h, h));
        // (−4r²/h + 6r − 2h) at r = 3h/4 is h/4.
        let expect = 0.007 / h.powf(3.25) * (0.25 * h).powf(0.25);
        assert!((peak / expect - 1.0).abs() < 1e-4, "{peak} {expect}");
    }

    #[test]
    fn coefficient_scales_with_the_work_of_adhesion() {
        let b0 = adhesion_coefficient(0.029, 0.0, 1210.0, 2e-3);
        let b90 = adhesion_coefficient(0.029, std::f64::consts::FRAC_PI_2, 1210.0, 2e-3);
        assert!(b0 > 0.0 && (b0 / b90 - 2.0).abs() < 1e-9);
        assert!(adhesion_coefficient(0.029, std::f64::consts::PI, 1210.0, 2e-3).abs() < 1e-12 * b0);
    }
}
