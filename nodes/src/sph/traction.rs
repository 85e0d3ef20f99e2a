//! The magnetic normal traction μ0 M_n²/2 at the free surface (issue 22).
//!
//! The Kelvin body force μ0 (M·∇)H of `magnetic_force` misses the part of
//! the force that sits in the interface itself: across it M_n falls from its
//! value in the fluid to 0 while B_n is continuous, so H_n rises by M_n, and
//! ∫ μ0 M_n dH_n = μ0 M_n²/2, a pull along the outward normal (Rosensweig,
//! *Ferrohydrodynamics* §4.3: the magnetic normal traction of the
//! ferrohydrodynamic boundary condition). Without it a flat layer's linear
//! stability gives M_c² = (2/μ0)(1 + μ_r)√(Δρgσ) instead of Cowley &
//! Rosensweig's (2/μ0)(1 + 1/μ_r)√(Δρgσ): onset at √μ_r M_c, 1.58 M_c for
//! χ = 1.5 (derivation and figures in docs/rosensweig.md).
//!
//! The traction is a force density spread over the surface layer, the
//! continuum-surface-force way (Brackbill et al. 1992): with the colour
//! gradient g_i = Σ_j V_j ∇W(x_i − x_j) over fluid *and* wall particles (so it
//! vanishes in the bulk and at the walls, and points into the fluid at a
//! free surface), n̂ = −g/|g| and
//! f_i = −(μ0 (M_i·n̂_i)²/2 − p_ref) g_i / C.
//! - C is the integral of −g·n̂ across a flat surface of the cubic lattice
//!   the fluid starts on, per unit area ([`flat_norm`]): a flat surface
//!   carries exactly the traction per area.
//! - p_ref, a uniform pressure on the free surface (an atmosphere), is the
//!   largest traction on the surface (over particles whose |g| is at least
//!   0.3 of a flat surface's, C/d). A uniform normal stress on the free
//!   surface of an incompressible fluid moves nothing (it adds a constant to
//!   the pressure); without it the surface would need tension, μ0 M_n²/2 ≈
//!   26 Pa on a flat layer at M_c and several times that on a crest, which
//!   free-surface SPH, whose pressure is clamped at 0, does not have: with
//!   the surface mean as reference the particles on crests were torn off
//!   the surface and flew (docs/rosensweig.md). With the largest traction
//!   as reference every particle is pushed inward, less where M_n is
//!   larger: only the traction's variation along the surface, the drive of
//!   the instability, acts.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::kernel::CubicSpline;
use super::neighbors::{BoundarySet, CellIndex, Grid};
use crate::magnets::MU0;

/// −Σ over the layers of a flat surface of the cubic lattice (spacing d,
/// particle volume `volume`) of d·g_z: the integral of the colour gradient
/// across the surface, dimensionless.
pub fn flat_norm(kernel: &CubicSpline, spacing: f64, volume: f64) -> f64 {
    let reach = (kernel.h() as f64 / spacing).ceil() as i64;
    let mut total = 0.0;
    for l in 0..=reach {
        let mut gz = 0.0;
        for m in 0..=(l + reach) {
            for a in -reach..=reach {
                for b in -reach..=reach {
                    if a == 0 && b == 0 && m == l {
                        continue;
                    }
                    // x_i − x_j for i at depth l, j at depth m.
                    let d = DVec3::new(a as f64, b as f64, (m - l) as f64) * spacing;
                    gz += volume * kernel.grad(d.as_vec3()).z as f64;
                }
            }
        }
        total -= spacing * gz;
    }
    total
}

/// The fluid's state the traction reads (sorted order).
pub struct Fluid<'a> {
    pub grid: &'a Grid,
    pub cells: &'a CellIndex,
    pub x: &'a [Vec3],
    /// Fluid particle volume, m³.
    pub volume: f32,
    /// Magnetization of sorted particle i, A/m.
    pub m: &'a (dyn Fn(usize) -> Vec3 + Sync),
}

/// Adds the traction's acceleration f/ρ0 (m/s²) to `out` (sorted order);
/// `spacing` (m) sets which particles count as surface for p_ref. Returns
/// p_ref, Pa.
pub fn add_traction(
    fluid: &Fluid<'_>,
    boundary: &BoundarySet,
    kernel: &CubicSpline,
    rest_density: f64,
    norm: f64,
    spacing: f64,
    out: &mut [Vec3],
) -> f64 {
    let n = fluid.x.len();
    let h2 = kernel.h() * kernel.h();
    // Per particle: g (1/m) and the traction p = μ0 (M·n̂)²/2 (Pa).
    let per: Vec<(Vec3, f64)> = (0..n)
        .into_par_iter()
        .map_init(Vec::new, |cells, i| {
            let xi = fluid.x[i];
            fluid.grid.around(fluid.grid.rank(xi), cells);
            let mut g = Vec3::ZERO;
            let mut add = |xs: &[Vec3], v: f32| {
                for xj in xs {
                    let d = xi - *xj;
                    let r2 = d.length_squared();
                    if r2 < h2 && r2 > 0.0 {
                        g += v * kernel.grad(d);
                    }
                }
            };
            for &c in cells.iter() {
                let c = c as usize;
                let (a, b) = (
                    fluid.cells.start[c] as usize,
                    fluid.cells.start[c + 1] as usize,
                );
                add(&fluid.x[a..b], fluid.volume);
                let (a, b) = (
                    boundary.cells.start[c] as usize,
                    boundary.cells.start[c + 1] as usize,
                );
                add(&boundary.x[a..b], boundary.volume);
            }
            let len = g.length();
            let p = if len > 0.0 {
                let mn = (fluid.m)(i).dot(-g / len) as f64;
                0.5 * MU0 * mn * mn
            } else {
                0.0
            };
            (g, p)
        })
        .collect();
    // p_ref: the largest traction on the surface (a max: the same for any
    // thread count).
    let g_min = (0.3 * norm / spacing) as f32;
    let reference = per
        .par_iter()
        .filter(|(g, _)| g.length() >= g_min)
        .map(|(_, p)| *p)
        .reduce(|| 0.0, f64::max);
    let scale = 1.0 / (norm * rest_density);
    out.par_iter_mut()
        .zip(per.par_iter())
        .for_each(|(a, (g, p))| {
            *a += (-((p - reference) * scale) as f32) * *g;
        });
    reference
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_norm_is_the_colour_jump_across_a_lattice_surface() {
        // Support 2 spacings: the lattice volume V = 1/Σ W makes Σ_j V W = 1
        // in the bulk; the colour falls from 1 to about half at the top layer
        // and the integral of its gradient over the particle layers is what
        // the top two layers see of that fall.
        let s = 1e-3;
        let k = CubicSpline::new(2e-3);
        let v = super::super::solver::lattice_volume(s, &k);
        let c = flat_norm(&k, s, v);
        assert!(c > 0.3 && c < 0.8, "{c}");
        // Independent of the spacing at a fixed support ratio.
        let k2 = CubicSpline::new(4e-3);
        let c2 = flat_norm(&k2, 2e-3, super::super::solver::lattice_volume(2e-3, &k2));
        assert!((c2 / c - 1.0).abs() < 1e-4, "{c} {c2}");
    }
}
