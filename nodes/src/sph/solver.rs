//! The SPH solver state and its time step (paper §4.1, Eq. 1–2), independent
//! of the engine: particles kept sorted along the z-order curve, with the
//! permutation back to the stable external order.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::adhesion::{add_adhesion, adhesion_coefficient};
use super::boundary::{Container, wall_gap};
use super::forces::{ForceSettings, cohesion_coefficient, integrate_forces};
use super::kernel::{Cohesion, CubicSpline};
use super::neighbors::{
    Around, BoundarySet, CellIndex, Chunk, Grid, Local, Soa, WarmStart, build_lists, cell_keys,
    make_chunks, sort_keys,
};
use super::pressure::{
    Dfsph, SolveSettings, WARM_START, apply_pressure, divergence_rates, wcsph_stiffness,
};
use super::traction::{self, add_traction, flat_norm};

/// Pressure scheme.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    /// Divergence-free SPH (Bender & Koschier 2015): incompressible.
    Dfsph,
    /// Weakly compressible SPH with the Tait equation (the paper's scheme).
    Wcsph,
}

/// Constant settings of a solver.
#[derive(Clone, Copy, Debug)]
pub struct SolverSettings {
    pub scheme: Scheme,
    /// Rest density ρ0, kg/m³.
    pub rest_density: f64,
    /// Particle spacing, m.
    pub spacing: f64,
    /// Kernel support radius h, m.
    pub support: f64,
    /// Spacing of the walls' boundary particles, m (≤ spacing).
    pub boundary_spacing: f64,
    /// Tolerated mean compression of the density solve (fraction).
    pub density_tolerance: f64,
    /// Tolerated mean compression rate × dt of the divergence solve (fraction).
    pub divergence_tolerance: f64,
    /// Run the divergence-free solve (DFSPH only).
    pub divergence_solve: bool,
    pub min_iterations: u32,
    pub max_iterations: u32,
    /// Chebyshev acceleration of the density solve: the Jacobi iteration's
    /// estimated spectral radius, 0 for none (see `pressure::CHEBYSHEV_FROM`).
    pub chebyshev: f64,
    /// Courant number: substep dt ≤ cfl · spacing / v_max.
    pub cfl: f64,
    pub max_substeps: u32,
    /// Speed of sound for WCSPH, m/s.
    pub sound_speed: f64,
}

/// Forces that may change every step.
#[derive(Clone, Copy, Debug)]
pub struct StepInputs {
    pub gravity: Vec3,
    /// Kinematic viscosity, m²/s.
    pub viscosity: f64,
    /// Surface tension, N/m.
    pub surface_tension: f64,
    /// XSPH velocity smoothing ε.
    pub xsph: f64,
    /// Contact angle θ of the fluid on the walls, rad; `None`: no adhesion
    /// (the walls do not hold the fluid), see [`super::adhesion`].
    pub contact_angle: Option<f64>,
}

/// What one engine step did.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    pub substeps: u32,
    pub density_iterations: u32,
    pub divergence_iterations: u32,
    /// Mean of max(ρ/ρ0 − 1, 0) over the particles (last substep).
    pub density_error: f64,
    /// Largest ρ/ρ0 − 1 (last substep).
    pub density_error_max: f64,
    /// Residual the density solve stopped at (last substep).
    pub solver_error: f64,
    /// Particle moves that ended beyond a wall face, before the wall response (summed over substeps).
    pub wall_crossings: usize,
    /// Particles the wall response had to hold off a wall (summed over substeps).
    pub wall_contacts: usize,
    /// Particles outside the container at the end of the step (must stay 0).
    pub outside: usize,
    pub max_velocity: f64,
    /// Kinetic energy, J.
    pub kinetic_energy: f64,
    /// Wall time of the phases, ms: neighbour search (sort, lists,
    /// densities, and the divergence solve's warm start fused into it),
    /// divergence solve, non-pressure forces (with the density solve's warm
    /// start), pressure solve, integration.
    pub phase_ms: [f64; 5],
}

/// What a substep leaves, for the step's report: Σ|v|² (m²/s²), max |v|²,
/// particles outside the container.
#[derive(Clone, Copy, Default)]
struct EndState {
    v2_sum: f64,
    v2_max: f64,
    outside: usize,
}

/// Volume per particle that makes the interior of a cubic lattice of
/// spacing `s` sit exactly at rest density with this kernel, m³.
pub fn lattice_volume(s: f64, kernel: &CubicSpline) -> f64 {
    let m = (kernel.h() as f64 / s).ceil() as i64 + 1;
    let mut sum = 0.0;
    for k in -m..=m {
        for j in -m..=m {
            for i in -m..=m {
                let r = (DVec3::new(i as f64, j as f64, k as f64) * s).length();
                sum += kernel.w(r as f32) as f64;
            }
        }
    }
    1.0 / sum
}

/// Largest |V ∇W_ij| between fluid particles at `spacing` with support
/// radius `support` (both m), 1/m: the cubic spline's slope peaks at r = h/3.
pub fn max_pair_gradient(spacing: f64, support: f64) -> f64 {
    let kernel = CubicSpline::new(support as f32);
    let r = support as f32 / 3.0;
    lattice_volume(spacing, &kernel) * (kernel.grad_over_r(r) * r).abs() as f64
}

/// The range of [`max_pair_gradient`] the half-precision lists hold well,
/// 1/m: below 3e4 none overflows (f16 ends at 65504), above 1e-2 the
/// gradients at 1 % of it are still normal numbers (from 6.1e-5).
pub const PAIR_GRADIENT_RANGE: (f64, f64) = (1e-2, 3e4);

/// The SPH solver.
pub struct Solver {
    pub settings: SolverSettings,
    pub container: Container,
    kernel: CubicSpline,
    cohesion: Cohesion,
    /// Fluid particle volume V, m³ (mass = ρ0 V).
    pub volume: f64,
    grid: Grid,
    boundary: BoundarySet,
    // State in sorted order.
    x: Vec<Vec3>,
    v: Vec<Vec3>,
    /// External index of each sorted particle.
    id: Vec<u32>,
    /// Stiffness of the density and divergence solves (warm start), m²/s².
    kd: Vec<f32>,
    kv: Vec<f32>,
    /// Cell rank of each particle of `x` as it is now (found by the
    /// integration for the next sort), or empty when not known.
    keys: Vec<u32>,
    // Scratch.
    cells: CellIndex,
    around: Around,
    perm: Vec<u32>,
    chunks: Vec<Chunk>,
    local: Vec<Local>,
    ext: Vec<Vec3>,
    tmp3: Vec<Vec3>,
    tmp3b: Vec<Vec3>,
    tmp1: Vec<f32>,
    tmp1b: Vec<f32>,
    /// The sorted positions as struct of arrays (candidate gathering).
    xs: Soa,
    tmpu: Vec<u32>,
    dfsph: Dfsph,
    last_vmax: f64,
    /// Magnetization per particle (external order) for the magnetic
    /// normal traction ([`traction`]), or empty (no traction).
    magnetization: Vec<Vec3>,
    /// The traction's flat-surface normalization C ([`flat_norm`]).
    traction_norm: f64,
}

impl Solver {
    /// A solver for fluid particles at `x` with velocities `v` (external
    /// order) in `container`. Refuses (with a message) what it cannot simulate.
    pub fn new(
        settings: SolverSettings,
        container: Container,
        x: Vec<Vec3>,
        v: Vec<Vec3>,
    ) -> Result<Solver, String> {
        if x.is_empty() {
            return Err("no fluid particles".into());
        }
        if x.len() >= u32::MAX as usize {
            return Err(format!("{} particles is too many", x.len()));
        }
        let kernel = CubicSpline::new(settings.support as f32);
        let s = settings.spacing;
        let layers = (settings.support / s).ceil().max(1.0) as usize;
        let (lo, hi) = container.bounds();
        let bs = settings.boundary_spacing;
        let gap = wall_gap(s, bs, &kernel);
        let margin = DVec3::splat((layers + 1) as f64 * s + gap);
        let cells = ((hi - lo + 2.0 * margin) / settings.support)
            .ceil()
            .element_product();
        if cells > 3.0e7 {
            return Err(format!(
                "the container needs {cells:.2e} grid cells at support radius {} m (limit 3e7): use a coarser spacing or a smaller container",
                settings.support
            ));
        }
        let grid = Grid::new(lo - margin, hi + margin, settings.support);
        let volume = lattice_volume(s, &kernel);
        // The walls: as many layers of boundary particles as the support
        // needs, each with the volume of its own lattice (Σ V_b W = 1 there).
        let blayers = (settings.support / bs).ceil().max(1.0) as usize;
        let bvolume = lattice_volume(bs, &kernel);
        let walls = container.sample(bs, blayers, gap);
        let boundary = BoundarySet::new(&grid, walls, bvolume as f32);
        let n = x.len();
        Ok(Solver {
            settings,
            container,
            kernel,
            cohesion: Cohesion::new(settings.support as f32),
            volume,
            grid,
            boundary,
            x,
            v,
            id: (0..n as u32).collect(),
            kd: vec![0.0; n],
            kv: vec![0.0; n],
            keys: vec![],
            cells: CellIndex::default(),
            around: Around::default(),
            perm: vec![],
            chunks: vec![],
            local: vec![],
            ext: vec![],
            tmp3: vec![],
            tmp3b: vec![],
            tmp1: vec![],
            tmp1b: vec![],
            xs: Soa::default(),
            tmpu: vec![],
            dfsph: Dfsph::default(),
            last_vmax: 0.0,
            magnetization: vec![],
            traction_norm: flat_norm(&kernel, s, volume),
        })
    }

    /// Number of fluid particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Always false: a solver refuses to start without particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Number of wall particles.
    pub fn boundary_len(&self) -> usize {
        self.boundary.x.len()
    }

    /// Sets the magnetization (A/m, external order, one per particle) that
    /// the next steps apply the magnetic normal traction of; empty: none.
    pub fn set_magnetization(&mut self, m: &[Vec3]) {
        self.magnetization.clear();
        self.magnetization.extend_from_slice(m);
    }

    /// Mass of one particle, kg.
    pub fn mass(&self) -> f64 {
        self.settings.rest_density * self.volume
    }

    /// Sorts the state along the z-order curve and rebuilds the neighbour
    /// lists; scales the stiffness of the density and divergence solves by
    /// their warm-start fractions `warm_kd` and `warm_kv` and, for DFSPH with
    /// the divergence solve (`warm_kv` > 0), applies the divergence solve's
    /// warm start over `dt` in the same pass.
    fn neighbours(&mut self, dt: f32, warm_kd: f32, warm_kv: f32) {
        // The last substep's integration found the keys of the positions
        // it wrote; else (the first substep) they are found here.
        if self.keys.len() != self.x.len() {
            cell_keys(&self.grid, &self.x, &mut self.keys);
        }
        sort_keys(&self.grid, &self.keys, &mut self.cells, &mut self.perm);
        // The keys are those of the old order: stale from here on.
        self.keys.clear();
        self.permute(warm_kd, warm_kv);
        make_chunks(&self.cells, &mut self.chunks);
        self.around.update(&self.grid, &self.cells, &self.boundary);
        self.local.resize(self.x.len(), Local::default());
        build_lists(
            &self.around,
            &self.cells,
            &self.x,
            &self.xs,
            &self.boundary,
            &self.kernel,
            self.volume as f32,
            &mut self.chunks,
            &mut self.local,
            (warm_kv > 0.0).then(|| WarmStart {
                k: &self.kv,
                v: &mut self.v,
                dt,
            }),
        );
    }

    /// Reorders the state into the sorted order `perm` (slot i takes old
    /// element perm[i]), scaling the stiffness kd and kv by `wd` and `wv`,
    /// and fills the positions' struct-of-arrays copy, in one parallel pass
    /// (one wake-up of the pool instead of eight, and no buffers allocated
    /// per substep).
    fn permute(&mut self, wd: f32, wv: f32) {
        let n = self.x.len();
        self.tmp3.resize(n, Vec3::ZERO);
        self.tmp3b.resize(n, Vec3::ZERO);
        self.tmp1.resize(n, 0.0);
        self.tmp1b.resize(n, 0.0);
        self.tmpu.resize(n, 0);
        self.xs.resize(n);
        const C: usize = 4096;
        let (x, v, kd, kv, id, perm) = (&self.x, &self.v, &self.kd, &self.kv, &self.id, &self.perm);
        let xs = &mut self.xs;
        self.tmp3
            .par_chunks_mut(C)
            .zip(self.tmp3b.par_chunks_mut(C))
            .zip(self.tmp1.par_chunks_mut(C))
            .zip(self.tmp1b.par_chunks_mut(C))
            .zip(self.tmpu.par_chunks_mut(C))
            .zip(xs.x[..n].par_chunks_mut(C))
            .zip(xs.y[..n].par_chunks_mut(C))
            .zip(xs.z[..n].par_chunks_mut(C))
            .enumerate()
            .for_each(|(c, (((((((px, pv), pkd), pkv), pid), sx), sy), sz))| {
                for k in 0..px.len() {
                    let p = perm[c * C + k] as usize;
                    px[k] = x[p];
                    pv[k] = v[p];
                    pkd[k] = kd[p] * wd;
                    pkv[k] = kv[p] * wv;
                    pid[k] = id[p];
                    (sx[k], sy[k], sz[k]) = (x[p].x, x[p].y, x[p].z);
                }
            });
        std::mem::swap(&mut self.x, &mut self.tmp3);
        std::mem::swap(&mut self.v, &mut self.tmp3b);
        std::mem::swap(&mut self.kd, &mut self.tmp1);
        std::mem::swap(&mut self.kv, &mut self.tmp1b);
        std::mem::swap(&mut self.id, &mut self.tmpu);
    }

    /// Advances by `dt` in CFL-limited substeps. `external` is an
    /// acceleration per particle in external order (or empty), m/s².
    pub fn step(&mut self, dt: f64, inputs: &StepInputs, external: &[Vec3]) -> StepStats {
        let st = self.settings;
        let g = inputs.gravity.length() as f64;
        let vmax = self.last_vmax + g * dt;
        let signal = match st.scheme {
            Scheme::Dfsph => vmax,
            Scheme::Wcsph => st.sound_speed + vmax,
        };
        let dt_cfl = st.cfl * st.spacing / signal.max(1e-12);
        let substeps = ((dt / dt_cfl).ceil() as u32).clamp(1, st.max_substeps);
        let h = dt / substeps as f64;
        let mut stats = StepStats {
            substeps,
            ..Default::default()
        };
        let mut end = EndState::default();
        for _ in 0..substeps {
            end = self.substep(h as f32, inputs, external, &mut stats);
        }
        stats.kinetic_energy = 0.5 * self.mass() * end.v2_sum;
        stats.outside = end.outside;
        stats.max_velocity = end.v2_max.sqrt();
        self.last_vmax = stats.max_velocity;
        stats
    }

    fn substep(
        &mut self,
        dt: f32,
        inputs: &StepInputs,
        external: &[Vec3],
        stats: &mut StepStats,
    ) -> EndState {
        let st = self.settings;
        let mut clock = std::time::Instant::now();
        let mut lap = |slot: usize, stats: &mut StepStats| {
            let now = std::time::Instant::now();
            stats.phase_ms[slot] += (now - clock).as_secs_f64() * 1e3;
            clock = now;
        };
        let solve = |tolerance, chebyshev| SolveSettings {
            tolerance,
            min_iterations: st.min_iterations,
            max_iterations: st.max_iterations,
            chebyshev,
        };
        let divergence = st.scheme == Scheme::Dfsph && st.divergence_solve;
        // The density solve's warm start rides along with the forces.
        let fused_warm = st.scheme == Scheme::Dfsph;
        // The solves' warm-start scaling rides along with the sort, the
        // divergence solve's warm start with the list build.
        let warm = WARM_START;
        self.neighbours(
            dt,
            if fused_warm { warm } else { 1.0 },
            if divergence { warm } else { 0.0 },
        );
        lap(0, stats);
        let n = self.x.len();
        // Density error of the current positions (found with the
        // densities), summed in chunk order.
        let (sum, max) = self
            .chunks
            .iter()
            .fold((0.0, f64::NEG_INFINITY), |(a, b), c| {
                (a + c.compression, f64::max(b, c.compression_max))
            });
        stats.density_error = sum / n as f64;
        stats.density_error_max = max;

        // Non-pressure forces: their coefficients.
        let cohesion = &self.cohesion;
        let gamma = if inputs.surface_tension > 0.0 {
            cohesion_coefficient(inputs.surface_tension, st.rest_density, cohesion) as f32
        } else {
            0.0
        };
        self.ext.clear();
        if !external.is_empty() {
            let id = &self.id;
            self.ext
                .par_extend((0..n).into_par_iter().map(|i| external[id[i] as usize]));
        }
        // Wetting (Akinci et al. 2013 adhesion), with the surface tension's σ.
        if let Some(theta) = inputs
            .contact_angle
            .filter(|_| inputs.surface_tension > 0.0)
        {
            let h = self.kernel.h();
            let beta = adhesion_coefficient(inputs.surface_tension, theta, st.rest_density, h);
            self.ext.resize(n, Vec3::ZERO);
            add_adhesion(
                &self.grid,
                &self.boundary,
                &self.x,
                h,
                beta as f32,
                st.rest_density as f32,
                &mut self.ext,
            );
        }
        // The magnetic normal traction at the free surface.
        if self.magnetization.len() == n {
            self.ext.resize(n, Vec3::ZERO);
            let (id, m) = (&self.id, &self.magnetization);
            let fluid = traction::Fluid {
                grid: &self.grid,
                cells: &self.cells,
                x: &self.x,
                volume: self.volume as f32,
                m: &|i| m[id[i] as usize],
            };
            let p_ref = add_traction(
                &fluid,
                &self.boundary,
                &self.kernel,
                st.rest_density,
                self.traction_norm,
                st.spacing,
                &mut self.ext,
            );
            tracing::trace!(p_ref, "magnetic normal traction");
        }
        let fs = ForceSettings {
            viscosity: inputs.viscosity as f32,
            gamma,
            rest_density: st.rest_density as f32,
            volume: self.volume as f32,
            h: self.kernel.h(),
            gravity: inputs.gravity,
            xsph: inputs.xsph as f32,
        };
        self.tmp3.resize(n, Vec3::ZERO);
        let warm: &[f32] = if fused_warm { &self.kd } else { &[] };
        // The surface normals of the surface tension come with the lists
        // (`Local::grad_f`).
        let (chunks, local, x, kernel) = (&self.chunks, &self.local, &self.x, &self.kernel);
        let ext = &self.ext;
        let forces = |v: &[Vec3], out: &mut [Vec3], rates: Option<&mut [f32]>| {
            integrate_forces(
                chunks, local, x, v, ext, cohesion, kernel, &fs, warm, dt, out, rates,
            )
        };
        // The forces' pass reads the velocities the divergence solve leaves:
        // the solve's last check (a pass over the same lists) rides along
        // with it. The forces are kept if the solve stops there; were they
        // found at velocities the solve then changed, they are found again.
        let mut forces_done = false;
        if divergence {
            let tmp3 = &mut self.tmp3;
            let s = self.dfsph.divergence(
                chunks,
                local,
                &mut self.v,
                &mut self.kv,
                dt,
                solve(st.divergence_tolerance, 0.0),
                |v, dk, last| {
                    if last {
                        forces_done = true;
                        forces(v, tmp3, Some(dk))
                    } else {
                        forces_done = false;
                        divergence_rates(chunks, local, v, dk, dt)
                    }
                },
            );
            stats.divergence_iterations += s.iterations;
            // Stopped before any update: the forces are still to be found.
            forces_done &= s.iterations > 0;
        }
        // Without the divergence solve kv stays 0: the sort's permutation
        // scaled it by a warm start of 0.
        lap(1, stats);
        if !forces_done {
            forces(&self.v, &mut self.tmp3, None);
        }
        std::mem::swap(&mut self.v, &mut self.tmp3);

        lap(2, stats);
        // Pressure.
        match st.scheme {
            Scheme::Dfsph => {
                let s = self.dfsph.density(
                    &self.chunks,
                    &self.local,
                    &mut self.v,
                    &mut self.kd,
                    dt,
                    solve(st.density_tolerance, st.chebyshev as f32),
                );
                stats.density_iterations += s.iterations;
                stats.solver_error = s.error;
            }
            Scheme::Wcsph => {
                wcsph_stiffness(&self.local, st.sound_speed as f32, &mut self.kd);
                apply_pressure(&self.chunks, &self.local, &self.kd, &mut self.v, dt, None);
            }
        }

        lap(3, stats);
        // Positions (symplectic Euler), with the wall as a safety net; in
        // the same pass, the cell keys of the next sort and what the step
        // reports of the state it ends in.
        let c = self.container;
        let band = (0.25 * st.spacing) as f32;
        let grid = &self.grid;
        self.keys.resize(n, 0);
        let parts: Vec<(usize, usize, EndState)> = self
            .x
            .par_chunks_mut(4096)
            .zip(self.v.par_chunks_mut(4096))
            .zip(self.keys.par_chunks_mut(4096))
            .map(|((xs, vs), ks)| {
                let (mut crossed, mut hit) = (0, 0);
                let mut end = EndState::default();
                for ((x, v), k) in xs.iter_mut().zip(vs.iter_mut()).zip(ks) {
                    *x += *v * dt;
                    crossed += !c.contains(*x) as usize;
                    hit += c.collide(x, v, band) as usize;
                    *k = grid.rank(*x);
                    let s = v.length_squared() as f64;
                    end.v2_sum += s;
                    end.v2_max = end.v2_max.max(s);
                    end.outside += !c.contains(*x) as usize;
                }
                (crossed, hit, end)
            })
            .collect();
        // Summed in chunk order: independent of thread scheduling.
        let mut end = EndState::default();
        for (crossed, hit, e) in parts {
            stats.wall_crossings += crossed;
            stats.wall_contacts += hit;
            end.v2_sum += e.v2_sum;
            end.v2_max = end.v2_max.max(e.v2_max);
            end.outside += e.outside;
        }
        lap(4, stats);
        end
    }

    /// Adds `dv(x)` to the velocity of the particle at each `x`, m/s.
    pub fn add_velocity(&mut self, dv: impl Fn(Vec3) -> Vec3 + Sync) {
        self.v
            .par_iter_mut()
            .zip(self.x.par_iter())
            .for_each(|(v, &x)| *v += dv(x));
    }

    /// Writes the state in external order.
    pub fn export(
        &self,
        pos: &mut Vec<Vec3>,
        vel: &mut Vec<Vec3>,
        dens: &mut Vec<f32>,
        press: &mut Vec<f32>,
    ) {
        let n = self.x.len();
        let rho0 = self.settings.rest_density as f32;
        let has_local = self.local.len() == n;
        for o in [&mut *pos, &mut *vel] {
            o.clear();
            o.reserve(n);
        }
        for o in [&mut *dens, &mut *press] {
            o.clear();
            o.reserve(n);
        }
        // One parallel pass reading the sorted state in order and writing
        // each particle to its external slot: random reads stall, random
        // writes do not (the inverse permutation built serially and four
        // parallel gathers through it took 0.39 ms at dam-break step 250 on
        // two threads, this 0.26 ms).
        struct Out(*mut Vec3, *mut Vec3, *mut f32, *mut f32);
        // SAFETY: shared only to write disjoint elements (below).
        unsafe impl Sync for Out {}
        let out = Out(
            pos.as_mut_ptr(),
            vel.as_mut_ptr(),
            dens.as_mut_ptr(),
            press.as_mut_ptr(),
        );
        let (x, v, local, kd, kv, id) =
            (&self.x, &self.v, &self.local, &self.kd, &self.kv, &self.id);
        debug_assert!({
            let mut seen = vec![false; n];
            id.iter()
                .all(|&e| !std::mem::replace(&mut seen[e as usize], true))
        });
        const C: usize = 4096;
        (0..n.div_ceil(C)).into_par_iter().for_each(|c| {
            let out = &out;
            for i in c * C..(c * C + C).min(n) {
                let e = id[i] as usize;
                assert!(e < n);
                // p = k ρ² / ρ0 with ρ = ρ0 r
                let r = if has_local { local[i].density } else { 1.0 };
                // SAFETY: `id` is a permutation of 0..n (the identity at
                // construction, only ever reordered by `permute`), so every
                // slot e < n (checked) is written by exactly one i; the
                // buffers hold capacity n.
                unsafe {
                    out.0.add(e).write(x[i]);
                    out.1.add(e).write(v[i]);
                    out.2.add(e).write(r * rho0);
                    out.3.add(e).write((kd[i] + kv[i]) * r * r * rho0);
                }
            }
        });
        // SAFETY: all n elements were written (each slot once, see above).
        unsafe {
            pos.set_len(n);
            vel.set_len(n);
            dens.set_len(n);
            press.set_len(n);
        }
    }
}
