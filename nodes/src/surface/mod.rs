//! `surface`: the fluid's surface as a closed triangle mesh, reconstructed
//! from the particles with Yu & Turk's anisotropic kernels (Yu & Turk 2010,
//! "Reconstructing surfaces of particle-based fluids using anisotropic
//! kernels"; the paper's §5). Stages:
//!
//! 1. [`anisotropy`]: per particle, Laplacian smoothing of the kernel centre
//!    (λ) and a weighted PCA of its neighbourhood, giving an ellipsoidal
//!    kernel with the eigenvalues clamped by k_r, k_s, k_n and N_ε;
//! 2. [`grid`]: the density field φ on a sparse grid, evaluated only in a
//!    narrow band of blocks near the surface;
//! 3. [`marching`]: marching cubes to a closed, consistently oriented,
//!    manifold mesh with vertex normals.
//!
//! The `isotropic` mode uses plain spheres of radius `kernel_radius` at the
//! particle positions (no smoothing), for comparison.

use ferroflow_engine::prelude::*;

pub mod anisotropy;
pub mod grid;
pub mod marching;
pub mod neighbors;
pub mod scenes;

use anisotropy::KernelParams;

/// Value of φ deep inside the fluid (a full neighbourhood at rest density).
const INTERIOR_VALUE: f32 = 1.0;

/// Parameters of one reconstruction, lengths in multiples of the particle spacing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceParams {
    /// Anisotropic (Yu & Turk) or isotropic kernels (default: anisotropic).
    pub anisotropic: bool,
    /// Grid cell edge, × spacing (default 0.5).
    pub cell_size: f32,
    /// Support radius h of the isotropic kernel, × spacing (default 2.0).
    pub kernel_radius: f32,
    /// Neighbourhood radius r for smoothing and PCA, × spacing (default 4.0 = 2h, as Yu & Turk).
    pub neighborhood_radius: f32,
    /// Laplacian smoothing λ of the kernel centres (default see `register`).
    pub smoothing: f32,
    /// Taubin inflation μ after the smoothing, undoing its shrinkage (default see `register`).
    pub inflation: f32,
    /// k_r: largest ratio of kernel axes (default 4).
    pub k_r: f32,
    /// k_s: covariance scale relative to a full neighbourhood's (default 1).
    pub k_s: f32,
    /// k_n: kernel scale of particles with few neighbours (default 0.5).
    pub k_n: f32,
    /// N_ε: particles with at most this many neighbours get the k_n kernel (default 25).
    pub n_eps: usize,
    /// Iso level of φ (volume fraction; default 0.5).
    pub iso_level: f32,
    /// Pieces enclosing less than this, × particle volume, are dropped (default 0.25).
    pub min_piece_volume: f32,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams {
            anisotropic: true,
            cell_size: 0.5,
            kernel_radius: 2.0,
            neighborhood_radius: 4.0,
            smoothing: DEFAULT_SMOOTHING,
            inflation: DEFAULT_INFLATION,
            k_r: 4.0,
            k_s: 1.0,
            k_n: 0.5,
            n_eps: 25,
            iso_level: 0.5,
            min_piece_volume: 0.25,
        }
    }
}

const DEFAULT_SMOOTHING: f32 = 0.9;
const DEFAULT_INFLATION: f32 = 0.95;

/// Figures of one reconstruction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceStats {
    /// Particles flagged as near the surface.
    pub surface_particles: usize,
    /// Blocks of 8³ vertices that exist.
    pub blocks: usize,
    /// Of those, blocks whose field was evaluated.
    pub band_blocks: usize,
}

/// Reconstructs the surface of `particles` (positions and spacing).
/// An empty particle set gives an empty mesh.
pub fn reconstruct(
    particles: &Particles,
    p: &SurfaceParams,
) -> Result<(Mesh, SurfaceStats), String> {
    if particles.is_empty() {
        return Ok((Mesh::default(), SurfaceStats::default()));
    }
    let s = particles.spacing;
    if !(s.is_finite() && s > 0.0) {
        return Err(format!(
            "particle spacing must be a positive length, got {s} m"
        ));
    }
    if let Some(i) = particles.positions.iter().position(|p| !p.is_finite()) {
        return Err(format!(
            "particle {i} has a non-finite position {}",
            particles.positions[i]
        ));
    }
    let kp = KernelParams {
        anisotropic: p.anisotropic,
        h: p.kernel_radius * s,
        r: p.neighborhood_radius * s,
        lambda: p.smoothing,
        inflation: p.inflation,
        k_r: p.k_r,
        k_s: p.k_s,
        k_n: p.k_n,
        n_eps: p.n_eps,
        volume: particles.particle_volume(),
    };
    let kernels = anisotropy::build_kernels(&particles.positions, &kp);
    let grid = grid::DensityGrid::build(&kernels, p.cell_size * s, INTERIOR_VALUE)?;
    let mesh = marching::triangulate(&grid, p.iso_level);
    let mesh = marching::drop_small_pieces(
        mesh,
        p.min_piece_volume as f64 * particles.particle_volume() as f64,
    );
    let stats = SurfaceStats {
        surface_particles: kernels.iter().filter(|k| k.near_surface).count(),
        blocks: grid.keys.len(),
        band_blocks: grid.band_blocks(),
    };
    Ok((mesh, stats))
}

struct SurfaceNode {
    anisotropic: bool,
    n_eps: usize,
}

impl Node for SurfaceNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let t = ctx.time;
        let pr = ctx.params();
        let f = |n: &str| pr.f64_at(n, t) as f32;
        let params = SurfaceParams {
            anisotropic: self.anisotropic,
            cell_size: f("cell_size"),
            kernel_radius: f("kernel_radius"),
            neighborhood_radius: f("neighborhood_radius"),
            smoothing: f("smoothing"),
            inflation: f("inflation"),
            k_r: f("k_r"),
            k_s: f("k_s"),
            k_n: f("k_n"),
            n_eps: self.n_eps,
            iso_level: f("iso_level"),
            min_piece_volume: f("min_piece_volume"),
        };
        let particles = ctx.particles("particles").ok_or_else(|| NodeError::Input {
            port: "particles".into(),
            message: "no particles yet".into(),
        })?;
        let (mesh, _) = reconstruct(particles, &params).map_err(|message| NodeError::Input {
            port: "particles".into(),
            message,
        })?;
        ctx.emit("mesh", mesh);
        Ok(())
    }
}

/// Registers `surface`.
pub fn register(r: &mut Registry) {
    let d = SurfaceParams::default();
    let info = NodeTypeInfo::new(
        "surface",
        "Fluid surface as a closed triangle mesh: Yu & Turk (2010) anisotropic kernels (smoothed centres, weighted PCA), \
         density on a narrow-band sparse grid, marching cubes, vertex normals. Lengths are multiples of the particle spacing.",
    )
    .input(PortSpec::new("particles", StreamType::Particles, "the fluid particles"))
    .output(PortSpec::new("mesh", StreamType::Mesh, "closed surface mesh, counter-clockwise seen from outside, unit vertex normals pointing out").unit("m"))
    .param(ParamSpec::choice("mode", &["anisotropic", "isotropic"], "anisotropic", "anisotropic: Yu & Turk kernels; isotropic: spheres of radius kernel_radius at the particles (for comparison)").constant())
    .param(ParamSpec::float("cell_size", "", d.cell_size as f64, "grid cell edge, × particle spacing").min(0.1).max(4.0))
    .param(ParamSpec::float("kernel_radius", "", d.kernel_radius as f64, "support radius h of the isotropic kernel, × particle spacing").greater_than(0.5).max(8.0))
    .param(ParamSpec::float("neighborhood_radius", "", d.neighborhood_radius as f64, "radius r of the neighbourhood for smoothing and PCA (Yu & Turk: r = 2h), × particle spacing").greater_than(1.0).max(8.0))
    .param(ParamSpec::float("smoothing", "", d.smoothing as f64, "λ of the Laplacian smoothing of kernel centres (Yu & Turk): 0 none, 1 centres at the neighbourhood mean").min(0.0).max(1.0))
    .param(ParamSpec::float("inflation", "", d.inflation as f64, "Taubin's μ: after smoothing, centres move back by μ times their own Laplacian, which undoes the shrinkage of smoothed boundaries (0 = plain Yu & Turk)").min(0.0).max(1.5))
    .param(ParamSpec::float("k_r", "", d.k_r as f64, "k_r: largest ratio between a kernel's longest and shortest axis").min(1.0))
    .param(ParamSpec::float("k_s", "", d.k_s as f64, "k_s: covariance scale relative to a full neighbourhood's, so 1 gives interior kernels of radius h (Yu & Turk's 1400 is in their units)").positive())
    .param(ParamSpec::float("k_n", "", d.k_n as f64, "k_n: kernel scale, × h, of particles with at most N_ε neighbours").positive())
    .param(ParamSpec::int("n_eps", "", d.n_eps as i64, "N_ε: particles with at most this many neighbours within r get the small k_n kernel").min(0.0).constant())
    .param(ParamSpec::float("iso_level", "", d.iso_level as f64, "level of the density field φ (volume fraction, 1 inside at rest) taken as the surface").greater_than(0.0).max(0.95))
    .param(ParamSpec::float("min_piece_volume", "", d.min_piece_volume as f64, "pieces of the mesh enclosing less than this, × particle volume, are dropped (specks and sub-particle bubbles at sharp corners); 0 keeps all").min(0.0));
    r.register_fn(info, |p, _ctx| {
        Ok(Box::new(SurfaceNode {
            anisotropic: p.str("mode") == "anisotropic",
            n_eps: p.int("n_eps") as usize,
        }))
    });
}

#[cfg(test)]
mod tests;
