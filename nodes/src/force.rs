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
//! Rosensweig instability): that is left to the procedural spikes.

use ferroflow_engine::prelude::*;
use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;

use crate::magnets::MU0;

/// A uniform grid of particle indices for fixed-radius neighbour queries.
pub struct Grid {
    cell: f32,
    origin: Vec3,
    dims: [usize; 3],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// Bins `positions` in cells of at least `radius` (m).
    pub fn new(positions: &[Vec3], radius: f32) -> Grid {
        let n = positions.len().max(1);
        let (lo, hi) = positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        );
        let (lo, hi) = if positions.is_empty() {
            (Vec3::ZERO, Vec3::ZERO)
        } else {
            (lo, hi)
        };
        let ext = (hi - lo).max(Vec3::splat(radius));
        // Never more than ~8 cells per particle (scattered particles).
        let min_cell = (ext.element_product() / (8.0 * n as f32)).cbrt();
        let cell = radius.max(min_cell).max(f32::MIN_POSITIVE);
        let d = (ext / cell).floor() + Vec3::ONE;
        let dims = [d.x as usize, d.y as usize, d.z as usize];
        let mut g = Grid {
            cell,
            origin: lo,
            dims,
            starts: vec![0; dims[0] * dims[1] * dims[2] + 1],
            items: vec![0; positions.len()],
        };
        let keys: Vec<usize> = positions.iter().map(|p| g.key(g.coords(*p))).collect();
        for &k in &keys {
            g.starts[k + 1] += 1;
        }
        for i in 1..g.starts.len() {
            g.starts[i] += g.starts[i - 1];
        }
        let mut fill = g.starts.clone();
        for (i, &k) in keys.iter().enumerate() {
            g.items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        g
    }

    fn coords(&self, p: Vec3) -> [usize; 3] {
        let c = ((p - self.origin) / self.cell).floor().max(Vec3::ZERO);
        [
            (c.x as usize).min(self.dims[0] - 1),
            (c.y as usize).min(self.dims[1] - 1),
            (c.z as usize).min(self.dims[2] - 1),
        ]
    }

    fn key(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `f(j)` for every indexed particle within one cell of `p` (a superset of radius).
    pub fn for_near(&self, p: Vec3, mut f: impl FnMut(usize)) {
        let c = self.coords(p);
        let r = |i: usize, d: usize| i.saturating_sub(1)..(i + 2).min(d);
        for z in r(c[2], self.dims[2]) {
            for y in r(c[1], self.dims[1]) {
                for x in r(c[0], self.dims[0]) {
                    let k = self.key([x, y, z]);
                    for &j in &self.items[self.starts[k] as usize..self.starts[k + 1] as usize] {
                        f(j as usize);
                    }
                }
            }
        }
    }
}

/// Settings of the force computation.
#[derive(Clone, Copy, Debug)]
pub struct ForceSettings {
    /// Kernel radius h of Eq. 8, m.
    pub radius: f64,
    /// Renormalize the gradient (exact for linear fields).
    pub correct: bool,
}

/// Kelvin force density (N/m³) at each particle: μ0 J_sym M, J the SPH gradient of H.
/// `volumes` are per particle, m³.
pub fn kelvin_force(
    positions: &[Vec3],
    volumes: &[f32],
    h: &[Vec3],
    m: &[Vec3],
    s: &ForceSettings,
) -> Vec<Vec3> {
    let radius = s.radius;
    let grid = Grid::new(positions, radius as f32);
    let r2max = radius * radius;
    // ∇w of Eq. 8 (poly6): ∇_i w = −945/(32π h⁹) (h² − r²)² (x_i − x_j).
    let c = 945.0 / (32.0 * std::f64::consts::PI * radius.powi(9));
    positions
        .par_iter()
        .enumerate()
        .map(|(i, &xi)| {
            let xi_d = xi.as_dvec3();
            let hi = h[i].as_dvec3();
            let mut l = DMat3::ZERO;
            let mut g = DMat3::ZERO; // columns: Σ V (H_b,j − H_b,i) ∇w, b = x, y, z
            grid.for_near(xi, |j| {
                if j == i {
                    return;
                }
                let d = xi_d - positions[j].as_dvec3();
                let r2 = d.length_squared();
                if r2 >= r2max {
                    return;
                }
                let q = r2max - r2;
                let grad = -c * q * q * d * volumes[j] as f64;
                let dx = -d; // x_j − x_i
                let dh = h[j].as_dvec3() - hi;
                l += outer(grad, dx);
                g += outer(grad, dh);
            });
            // g = L J (J_ab = ∂_a H_b), so J = L⁻¹ g where L is well conditioned.
            let jac = if s.correct && l.determinant().abs() > 1e-3 {
                l.inverse() * g
            } else {
                g
            };
            let sym = 0.5 * (jac + jac.transpose());
            (MU0 * (sym * m[i].as_dvec3())).as_vec3()
        })
        .collect()
}

/// a ⊗ b as a matrix with entry (row r, column c) = a_r b_c.
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

struct MagneticForce;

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
        let force = kelvin_force(&particles.positions, &volumes, h, m, &settings);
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
    r.register_fn(info, |_p, _ctx| Ok(Box::new(MagneticForce)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::Shape;

    #[test]
    fn gradient_of_a_linear_field_is_exact_up_to_the_surface() {
        // H = H0 + G x with symmetric G (curl-free), M constant: f = μ0 G M everywhere.
        let pos = Shape::Sphere {
            center: DVec3::ZERO,
            radius: 0.01,
        }
        .fill(0.001);
        let gmat = DMat3::from_cols_array(&[1e5, 2e4, 0.0, 2e4, -3e4, 1e4, 0.0, 1e4, -7e4]);
        let h: Vec<Vec3> = pos
            .iter()
            .map(|x| (DVec3::new(0.0, 0.0, 1e4) + gmat * x.as_dvec3()).as_vec3())
            .collect();
        let m = vec![Vec3::new(100.0, -50.0, 5000.0); pos.len()];
        let vol = vec![1e-9f32; pos.len()];
        let f = kelvin_force(
            &pos,
            &vol,
            &h,
            &m,
            &ForceSettings {
                radius: 0.002,
                correct: true,
            },
        );
        let want = (MU0 * (gmat * m[0].as_dvec3())).as_vec3();
        let worst = f.iter().map(|v| (*v - want).length()).fold(0.0, f32::max);
        assert!(worst < 1e-3 * want.length(), "worst {worst} vs {want}");
    }
}
