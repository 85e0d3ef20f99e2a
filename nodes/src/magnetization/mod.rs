//! `magnetization`: the field at every particle including the field of every
//! other magnetized particle (paper Eq. 5–7), solved to a relative residual.
//!
//! Each particle is a small magnetizable sphere of volume V carrying the
//! moment V·M. The total (Maxwell) field at particle i is
//! H_i = H0_i − M_i/3 + V Σ_j T(x_i − x_j) M_j: the sources' field, the
//! particle's own field (−M/3, the Lorentz cavity term of a sphere) and the
//! smoothed dipole field of all others ([`kernel`]). With M = f(H) (linear χ or
//! Langevin) this is solved by Newton's method with conjugate gradients
//! ([`solve`]), the dipole sum by a tree (cell–cell expansions far away,
//! [`fmm`]; Barnes–Hut nearer) or directly ([`tree`]).
//!
//! Time coherence across steps (the node's state; a replay from step 0
//! rebuilds it identically): the solve starts from M extrapolated linearly
//! from the last two steps; the trees and their interaction lists are kept,
//! moved with the particles, until a particle has gone `rebuild_distance`
//! from where it was at the build; and the CG products take a cheaper tree
//! (`inner_theta`), only each Newton step's residual the accurate one.
//! The pairs closer than `near_radius` ([`near`], found with the trees and
//! kept while they are) serve twice: the warm start is corrected by their
//! field summed at the new positions (the part of H that moves fastest and
//! least coherently), and the CG steps are preconditioned by Jacobi sweeps
//! on the near-field system: on the coupled bench one CG product a step
//! instead of two.

pub mod fmm;
mod inverse;
pub mod kernel;
pub mod near;
mod near_simd;
mod simd;
pub mod solve;
pub mod tree;

use std::sync::Arc;

use ferroflow_engine::prelude::*;
use glam::Vec3;

pub use solve::{Law, SolveReport, SolveSettings, langevin};
pub use tree::{DipoleSum, Method};

/// The node's state: the last two steps' magnetization and field, for the
/// warm start (extrapolated linearly in time).
struct MagnetizationNode {
    warm: Vec<Vec3>,
    /// M of the step before `warm`, or empty.
    older: Vec<Vec3>,
    /// The fast sum of an earlier step, moved along with the particles
    /// until one has gone `rebuild_distance` from where it was built.
    sum: Option<DipoleSum>,
    /// The cheaper sum of the solve's CG products (`inner_theta`), kept likewise.
    inner: Option<DipoleSum>,
    /// The near-field pairs of this step (kept for their allocations).
    near: Option<near::NearOperator>,
    /// The field history behind the warm start's predictor.
    predictor: near::Predictor,
    /// Wall time over the run, s, by phase (see [`PHASES`]).
    phase_s: [f64; 5],
}

/// Names of the node's phases in `summary.json`: building or moving the
/// trees, the near field (its pairs, the predictor and the preconditioner's
/// sweeps), the accurate evaluations (each Newton step's residual), the
/// solve's CG products, and the rest (law, warm start, outputs).
const PHASES: [&str; 5] = ["trees", "near", "field", "products", "other"];

/// Keeps the sum in `slot`, moved to `positions`, while it was built for
/// these particles with this smoothing, method and M2L opening angle and
/// none has moved `rebuild_at` (m) since; else builds it anew. Returns
/// whether it built.
fn keep_or_build(
    slot: &mut Option<DipoleSum>,
    positions: &[Vec3],
    h: f32,
    method: Method,
    m2l_theta: f32,
    rebuild_at: f32,
) -> bool {
    let moved = match slot {
        Some(s)
            if s.len() == positions.len()
                && s.smoothing() == h
                && s.method() == method
                && s.m2l_theta() == m2l_theta =>
        {
            s.move_to(positions)
        }
        _ => f32::INFINITY,
    };
    let rebuild = !(moved <= rebuild_at);
    if rebuild {
        *slot = Some(DipoleSum::with_m2l_theta(positions, h, method, m2l_theta));
    }
    rebuild
}

/// The cap on the M2L opening angle of the solve's cheaper tree (the
/// accurate one's is [`tree::THETA_L_MAX`], 0.6, unless `m2l_theta` sets its
/// angle). The CG products only need
/// the correction's field to a few per cent, so the cell–cell expansions may
/// take more of the work from the per-block multipoles: at `inner_theta` 0.5
/// on the settled layer of the coupled bench (40,960 particles), θ_L 0.8
/// instead of 0.6 takes M2P per target 289 → 116 and M2L per group 80 → 48,
/// CPU per product 49–51 → 31–41 ms, error 1.7e-2 → 1.9e-2; the coupled
/// bench (150 steps) h_error 4.7e-4 → 4.9e-4, force_error 9.2e-4 → 8.9e-4,
/// the same 3 evaluations a step, the run's CPU −7 % (2026-12-20). On the
/// lattice layer the error at θ_L 0.8 is 2.5e-2 (the solve converges all the
/// same: each step's residual comes from the accurate tree).
const INNER_M2L_CAP: f32 = 0.8;

/// `2 a − b` in place of `a` (linear extrapolation from b to a, one step on).
fn extrapolate(a: &mut [Vec3], b: &[Vec3]) {
    use rayon::prelude::*;
    a.par_iter_mut()
        .zip(b.par_iter())
        .for_each(|(a, b)| *a = 2.0 * *a - *b);
}

/// Reads the magnetization law at time `t`.
fn law_at(p: &ParamSet, t: f64) -> Law {
    let chi = p.f64_at("susceptibility", t);
    match p.str("law") {
        "langevin" => Law::Langevin {
            chi0: chi,
            ms: p.f64_at("saturation", t),
        },
        _ => Law::Linear { chi },
    }
}

/// The summation method from the parameters.
pub fn method_from(p: &ParamSet) -> Method {
    match p.str("method") {
        "direct" => Method::Direct,
        _ => Method::Tree {
            theta: p.f64("theta") as f32,
            leaf_size: p.int("leaf_size") as usize,
        },
    }
}

/// Sums the multi-input `h0` into one field of `n` values.
pub fn sum_sources<'a>(
    fields: impl Iterator<Item = &'a Stream>,
    n: usize,
) -> Result<Vec<Vec3>, NodeError> {
    let mut h0 = vec![Vec3::ZERO; n];
    for (k, s) in fields.enumerate() {
        let f = s.as_vector_field().ok_or_else(|| NodeError::Input {
            port: "h0".into(),
            message: format!("source {k} is not a vector field"),
        })?;
        if f.values.len() != n {
            return Err(NodeError::Input {
                port: "h0".into(),
                message: format!(
                    "source {k} (`{}`) has {} values but the particles number {n}",
                    f.name,
                    f.values.len()
                ),
            });
        }
        for (a, b) in h0.iter_mut().zip(&f.values) {
            *a += *b;
        }
    }
    Ok(h0)
}

impl Node for MagnetizationNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let start = std::time::Instant::now();
        let particles = ctx.particles("particles").ok_or_else(|| NodeError::Input {
            port: "particles".into(),
            message: "no particles yet".into(),
        })?;
        let n = particles.len();
        let h0 = sum_sources(ctx.inputs("h0"), n)?;
        let p = ctx.params();
        let volume = if p.has("particle_volume") {
            p.f64_at("particle_volume", ctx.time)
        } else {
            particles.particle_volume() as f64
        };
        if !(volume > 0.0) {
            return Err(NodeError::Input {
                port: "particles".into(),
                message: format!(
                    "particle spacing {} m gives particle volume {volume} m³; set `particle_volume` (m³, > 0)",
                    particles.spacing
                ),
            });
        }
        let h = (p.f64("smoothing") * volume.cbrt()) as f32;
        let law = law_at(p, ctx.time);
        let settings = SolveSettings {
            tolerance: p.f64("tolerance"),
            max_iterations: p.int("max_iterations") as usize,
            volume,
        };
        // Time coherence: the trees, their cells and interaction lists are
        // kept while particles move little (measured on recorded steps of the
        // coupled bench: reused over 5 steps, up to 0.76 spacings, the sum's
        // error is unchanged, at 0.96 it grows by a third; the bench's H error
        // is the same with 0.5 and 0.75, which rebuilds every 4–6 steps, and
        // 7 % larger at the end of a tree's life with 1.0, which rebuilds
        // every 12–13: 2026-12-22).
        let rebuild_at = (p.f64("rebuild_distance") * volume.cbrt()) as f32;
        let method = method_from(p);
        let positions = &particles.positions;
        let trees = std::time::Instant::now();
        let m2l_theta = match method {
            _ if p.has("m2l_theta") => p.f64("m2l_theta") as f32,
            Method::Tree { theta, .. } => tree::default_m2l_theta(theta, tree::THETA_L_MAX),
            Method::Direct => tree::THETA_L_MAX,
        };
        let rebuilt = keep_or_build(&mut self.sum, positions, h, method, m2l_theta, rebuild_at);
        // The CG products of the solve take a cheaper tree (defect correction).
        let inner_method = match method {
            Method::Tree { theta, leaf_size } if p.f64("inner_theta") as f32 > theta => {
                Some(Method::Tree {
                    theta: p.f64("inner_theta") as f32,
                    leaf_size,
                })
            }
            _ => None,
        };
        match inner_method {
            Some(m @ Method::Tree { theta, .. }) => {
                let m2l_theta = tree::default_m2l_theta(theta, INNER_M2L_CAP);
                _ = keep_or_build(&mut self.inner, positions, h, m, m2l_theta, rebuild_at)
            }
            _ => self.inner = None,
        }
        let trees_s = trees.elapsed().as_secs_f64();
        let sum = self.sum.as_mut().expect("built above");
        let near_clock = std::time::Instant::now();
        // The near-field pairs are found with the trees and kept while they
        // are (moved, factors of the build; measured on the coupled bench:
        // finding them every step costs more than the CG product they save).
        let radius = (p.f64("near_radius") * volume.cbrt()) as f32;
        if radius > 0.0 {
            match &mut self.near {
                Some(op) if !rebuilt && op.matches(n, h, volume as f32, radius) => {
                    op.move_to(positions)
                }
                Some(op) => op.rebuild(positions, h, volume as f32, radius),
                None => {
                    self.near = Some(near::NearOperator::build(
                        positions,
                        h,
                        volume as f32,
                        radius,
                    ))
                }
            }
        } else {
            self.near = None;
        }
        let mut near_s = near_clock.elapsed().as_secs_f64();
        let last_m = self.warm.clone();
        if self.older.len() == n && self.warm.len() == n {
            extrapolate(&mut self.warm, &self.older);
        }
        if self.warm.len() != n {
            // Cold start: each particle as an isolated sphere in H0.
            self.warm = h0
                .iter()
                .map(|x| {
                    let chi = law.secant_chi(x.as_dvec3().length()) as f32;
                    *x * (3.0 * chi / (3.0 + chi))
                })
                .collect();
        }
        let near_clock = std::time::Instant::now();
        match self.near.as_mut() {
            Some(op) => {
                if let Some(h_est) = self.predictor.estimate(op, &h0, &self.warm) {
                    solve::predictor_step(law, &mut self.warm, &h_est);
                }
            }
            None => self.predictor.clear(),
        }
        near_s += near_clock.elapsed().as_secs_f64();
        let mut hfield = vec![Vec3::ZERO; n];
        let rep = solve::solve(
            sum,
            self.inner.as_mut(),
            law,
            &h0,
            &mut self.warm,
            &mut hfield,
            &settings,
            solve::Preconditioner {
                near: self.near.as_mut(),
                sweeps: p.int("near_sweeps") as usize,
            },
        );
        if self.near.is_some() {
            self.predictor.record(&hfield, &h0);
        }
        if !rep.converged {
            tracing::warn!(
                step = ctx.step,
                residual = rep.residual,
                evaluations = rep.evaluations,
                "magnetization did not reach its tolerance"
            );
        }
        let mut metrics = Metrics::default();
        metrics.push("evaluations", rep.evaluations as f64);
        metrics.push("outer_iterations", rep.outer as f64);
        metrics.push("residual", rep.residual);
        metrics.push("converged", if rep.converged { 1.0 } else { 0.0 });
        metrics.push("tree_rebuilt", if rebuilt { 1.0 } else { 0.0 });
        let mean_m = solve::mean(&self.warm);
        metrics.push("mean_m_x", mean_m.x);
        metrics.push("mean_m_y", mean_m.y);
        metrics.push("mean_m_z", mean_m.z);
        let max_h = hfield.iter().map(|v| v.length()).fold(0.0f32, f32::max);
        metrics.push("max_h", max_h as f64);
        // The fast sum's load per target particle (what an evaluation costs).
        let counts = sum.interaction_counts();
        metrics.push("direct_sources_per_particle", counts.direct_per_target);
        metrics.push("multipoles_per_particle", counts.multipoles_per_target);
        metrics.push("m2l_per_group", counts.m2l_per_group);
        let near_pairs = self.near.as_ref().map_or(0.0, |o| o.pairs_per_particle());
        metrics.push("near_pairs_per_particle", near_pairs);
        let positions = particles.positions.clone();
        self.older = last_m;
        ctx.emit(
            "h",
            VectorField {
                name: "h".into(),
                positions: positions.clone(),
                values: hfield,
            },
        );
        ctx.emit(
            "m",
            VectorField {
                name: "m".into(),
                positions,
                values: self.warm.clone(),
            },
        );
        ctx.emit_arc("metrics", Arc::new(metrics.into()));
        let total = start.elapsed().as_secs_f64();
        let solve = [trees_s, near_s + rep.near_s, rep.field_s, rep.products_s];
        for (acc, s) in self.phase_s.iter_mut().zip(solve) {
            *acc += s;
        }
        self.phase_s[4] += total - solve.iter().sum::<f64>();
        Ok(())
    }

    fn phase_seconds(&self) -> Vec<(String, f64)> {
        crate::named_seconds(&PHASES, &self.phase_s)
    }
}

/// The parameter declarations (shared with the bench).
pub fn param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::choice("law", &["linear", "langevin"], "linear", "magnetization law: M = χH, or M = Ms L(3χ0 H/Ms) (Yoshikawa et al. 2011)").constant(),
        ParamSpec::float("susceptibility", "", 1.0, "χ (linear) or initial susceptibility χ0 (langevin); > 0").positive(),
        ParamSpec::float("saturation", "A/m", 30e3, "saturation magnetization Ms (langevin only)").positive(),
        ParamSpec::float("particle_volume", "m³", 0.0, "volume V of one particle (default: the particles' spacing³)").positive().optional(),
        ParamSpec::float("smoothing", "", 1.5, "near-field smoothing radius h as a multiple of V^(1/3); exact dipole field beyond h").positive().constant(),
        ParamSpec::choice("method", &["tree", "direct"], "tree", "dipole sum: octree with cell–cell (FMM) far field and Barnes–Hut near field (O(N)), or direct (N², the reference)").constant(),
        ParamSpec::float("theta", "", 0.22, "opening angle of the tree, the accuracy parameter: a cell of radius b is used as a multipole at distance d from a block when b < θ d, and expanded about a target cell when the two radii add to less than min(2.05 θ, 0.6) d (see `m2l_theta`); relative RMS error of the dipole sum ≈ 0.1·θ³ (below 0.15·θ³; at 0.22: 3.5e-4 on a lattice layer, 1.6e-3 on a settled heap, where H, the sum plus the sources' field, is within 5e-4)").positive().max(1.0).constant(),
        ParamSpec::float("m2l_theta", "", 0.0, "opening angle θ_L of the accurate tree's cell–cell (order-6) expansions: a cell is expanded about a target cell when the two radii add to less than θ_L d (default min(2.05 θ, 0.6)); larger takes work from the per-block quadrupoles: at θ 0.25, 0.6 instead of 0.51 takes 3 % off the coupled bench's magnetization (40,960 particles, H within 7.4–7.8e-4 of the direct solve once heaped, 6.7–8.2e-4 with 0.51), but on a regular lattice doubles the sum's error (2.1e-3 against 1.0e-3)").positive().max(0.9).optional().constant(),
        ParamSpec::int("leaf_size", "", 24, "most particles in an octree leaf (24: cheapest on a settled layer; leaves are summed directly or as one multipole)").min(1.0).max(4096.0),
        ParamSpec::float("inner_theta", "", 0.5, "opening angle of the cheaper tree that the solve's CG products use, only the residual at each Newton step using the accurate one (defect correction: the correction is off by that tree's error, ~2e-2 at 0.5, times its own small size; its cell–cell expansions are accepted up to θ_L = min(2.05 θ, 0.8)); at or below `theta`, every product uses the accurate tree").min(0.0).max(1.0).constant(),
        ParamSpec::float("rebuild_distance", "", 0.75, "the tree and its interaction lists are kept across steps and rebuilt once a particle has moved this far from where it was at the build, as a multiple of V^(1/3); 0 rebuilds every step (coupled bench, 40,960 particles: 0.75 rebuilds every 6 steps, H within 6.9–7.8e-4 of the direct solve over a tree's life; 1.0 every 12–13 steps, within 7.2–8.3e-4, magnetization −6 %)").min(0.0).constant(),
        ParamSpec::float("tolerance", "", 1e-3, "relative residual ‖H0 − A M‖/‖H0‖ at which the solve stops (the tree's field error is 3–6e-4 at the default θ)").positive().max(0.5).constant(),
        ParamSpec::int("max_iterations", "", 200, "most field evaluations per step").min(1.0),
        ParamSpec::float("near_radius", "", 2.0, "radius R of the near field as a multiple of V^(1/3): the pairs closer than R (found when the trees are built, kept while they are) are summed at the new positions in each step's predicted warm start and make the CG preconditioner (`near_sweeps`); 0 = neither (extrapolated warm start, block Jacobi). At 2 (~26 pairs a particle) the coupled bench takes one CG product a step instead of two").min(0.0).max(4.0).constant(),
        ParamSpec::int("near_sweeps", "", 2, "Jacobi sweeps on the near-field system in the CG preconditioner (0 = block Jacobi alone): 1 / 2 / 3 leave 5.4e-4 / 4.2e-4 / 4.2e-4 after the coupled bench's first CG product").min(0.0).max(8.0).constant(),
    ]
}

/// Registers `magnetization`.
pub fn register(r: &mut Registry) {
    let mut info = NodeTypeInfo::new(
        "magnetization",
        "Solves for the magnetization of every particle in the field of the sources and of all other particles (Eq. 5–7): linear or Langevin law, CG to a relative residual, Barnes–Hut or direct dipole sum.",
    )
    .input(PortSpec::new("particles", StreamType::Particles, "the fluid particles"))
    .input(PortSpec::new("h0", StreamType::VectorField, "field of each source at the particles; all inputs add").multi().unit("A/m"))
    .output(PortSpec::new("h", StreamType::VectorField, "total field H at each particle").unit("A/m"))
    .output(PortSpec::new("m", StreamType::VectorField, "magnetization M at each particle").unit("A/m"))
    .output(PortSpec::new("metrics", StreamType::Metrics, "evaluations, outer_iterations, residual, converged, tree_rebuilt (1 when the tree was built this step), mean_m_{x,y,z} (A/m), max_h (A/m), direct_sources_per_particle, multipoles_per_particle, m2l_per_group (the fast sum's load), near_pairs_per_particle (pairs within `near_radius`)"));
    info.params = param_specs();
    r.register_fn(info, |_p, _ctx| {
        Ok(Box::new(MagnetizationNode {
            warm: Vec::new(),
            older: Vec::new(),
            sum: None,
            inner: None,
            near: None,
            predictor: near::Predictor::default(),
            phase_s: [0.0; 5],
        }))
    });
}

#[cfg(test)]
mod tests;
