//! `sph`: the fluid (paper §4.1). Incompressible DFSPH (Bender & Koschier
//! 2015) or the paper's weakly compressible scheme, viscosity, Akinci
//! surface tension, boundary-particle walls for a box or a round dish, and
//! a z-order-sorted cell-list neighbour search, parallel and deterministic;
//! optionally a standing surface wave kicked into the fluid (`fluid.wave`,
//! [`wave`]), whose period measures the surface's restoring force.
//!
//! Ports: optional input `particles` (initial fluid, read at step 0 when
//! `fluid.shape: input`), optional input `force` (Kelvin force density,
//! N/m³, index-aligned with the `particles` this node emitted the step
//! before; applied as the acceleration f/ρ0), outputs `particles` and `metrics`.
//!
//! Known limits: the reported pressure of a fluid at rest rises linearly
//! with depth but 20–35 % more steeply than ρg at h = 2 spacings (the SPH
//! gradient of the settled packing is weaker than the continuum's); the
//! surface-tension coefficient is calibrated from σ through the cohesion
//! term's surface energy (`forces::cohesion_coefficient`), the curvature term
//! keeps Akinci's relative weight; water's ν does not damp the settling of an
//! initial lattice at coarse spacing, so rest scenes use a little `xsph`.

pub mod adhesion;
pub mod boundary;
pub mod forces;
pub mod kernel;
pub mod neighbors;
pub mod pressure;
pub mod simd;
pub mod solver;
#[cfg(test)]
mod tests;
pub mod traction;
pub mod wave;

use ferroflow_engine::prelude::*;
use ferroflow_engine::spec::{Seg, YamlPath};
use glam::Vec3;

use crate::lattice::Shape;
pub use boundary::Container;
pub use solver::{Scheme, Solver, SolverSettings, StepInputs, StepStats};

/// Material constants of a fluid preset, SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fluid {
    /// Density, kg/m³.
    pub density: f64,
    /// Kinematic viscosity, m²/s.
    pub viscosity: f64,
    /// Surface tension against air, N/m.
    pub surface_tension: f64,
}

/// Water at 20 °C: ρ = 998.2 kg/m³, dynamic viscosity 1.002 mPa·s
/// (ν = 1.004e-6 m²/s), σ = 0.0728 N/m (CRC Handbook of Chemistry and
/// Physics, "Properties of water"; IAPWS release on the surface tension of water).
pub const WATER: Fluid = Fluid {
    density: 998.2,
    viscosity: 1.004e-6,
    surface_tension: 0.0728,
};

/// Ferrotec EFH-1, an oil-based (light hydrocarbon carrier) commercial
/// ferrofluid, typical values from the Ferrotec EFH series data sheet:
/// density 1.21 g/mL, viscosity 6 mPa·s at 27 °C (ν = 6e-3 / 1210 =
/// 4.96e-6 m²/s), surface tension 29 dyn/cm = 0.029 N/m. (The same sheet
/// gives saturation magnetization 44 mT and initial susceptibility 2.64,
/// which belong to the magnetization node.)
pub const FERROFLUID_EFH1: Fluid = Fluid {
    density: 1210.0,
    viscosity: 6.0e-3 / 1210.0,
    surface_tension: 0.029,
};

fn fluid_specs() -> Vec<ParamSpec> {
    let mut specs = Shape::param_specs();
    specs[0] = ParamSpec::choice(
        "shape",
        &["box", "sphere", "cylinder", "input"],
        "box",
        "initial fluid: a shape filled at `spacing`, or `input`: the `particles` input at step 0",
    )
    .constant();
    specs.push(ParamSpec::bool(
        "clip",
        false,
        "drop the shape's particles that the container does not hold (a layer poured into a dish with a beach); off: such a particle is an error",
    ));
    specs.push(ParamSpec::structure(
        "wave",
        wave::param_specs(),
        "box: one standing surface wave cos(2π (x − min.x)/λ) kicked in at `at`: the velocity of its linear mode in a layer of the box's depth is added to the fluid's",
    ));
    specs
}

/// Declaration of the `sph` node type.
pub fn info() -> NodeTypeInfo {
    NodeTypeInfo::new(
        "sph",
        "Incompressible SPH fluid (DFSPH, or the paper's WCSPH) with viscosity, surface tension and boundary-particle walls (box or round dish).",
    )
    .input(PortSpec::optional("particles", StreamType::Particles, "initial fluid, read at step 0 when fluid.shape is `input`").required_when("fluid.shape", "input"))
    .input(
        PortSpec::optional("force", StreamType::VectorField, "external force density per particle (usually magnetic_force/force@prev), index-aligned with last step's output; applied as f/ρ0")
            .unit("N/m³"),
    )
    .input(
        PortSpec::optional("magnetization", StreamType::VectorField, "magnetization M per particle (usually magnetization/m@prev), index-aligned with last step's output: adds the magnetic normal traction μ0 M_n²/2 at the free surface (less the largest one there, a uniform atmosphere), which the Kelvin body force misses")
            .unit("A/m"),
    )
    .output(PortSpec::new("particles", StreamType::Particles, "fluid particles: positions, velocities, densities, pressures (stable order)"))
    .output(PortSpec::new("metrics", StreamType::Metrics, "kinetic energy, density errors, substeps, iterations, max velocity, particles outside (no wall times: those go to summary.json)"))
    .param(ParamSpec::choice("scheme", &["dfsph", "wcsph"], "dfsph", "pressure solver: incompressible DFSPH or weakly compressible SPH (Tait)").constant())
    .param(ParamSpec::choice("preset", &["water", "ferrofluid"], "water", "material: water at 20 °C, or Ferrotec EFH-1 oil-based ferrofluid").constant())
    .param(ParamSpec::float("density", "kg/m³", 998.2, "rest density (default: the preset's)").positive().constant().optional())
    .param(ParamSpec::float("viscosity", "m²/s", 1.004e-6, "kinematic viscosity ν (default: the preset's)").min(0.0).optional())
    .param(ParamSpec::float("surface_tension", "N/m", 0.0728, "surface tension σ, 0 disables (default: the preset's)").min(0.0).optional())
    .param(ParamSpec::float("contact_angle", "rad", 0.0, "contact angle θ of the fluid on the walls: adhesion to the boundary particles (Akinci et al. 2013) with work of adhesion σ(1 + cos θ); 0 wets fully, π not at all; absent: no adhesion (the fluid draws back from walls)").min(0.0).max(std::f64::consts::PI).optional())
    .param(ParamSpec::float("xsph", "", 0.0, "XSPH velocity smoothing ε (Monaghan 1989): numerical damping of particle noise, 0 disables").min(0.0).max(1.0))
    .param(ParamSpec::float("spacing", "m", 0.02, "particle spacing (rest diameter)").positive().constant())
    .param(ParamSpec::float("support_radius", "m", 0.04, "kernel support radius h (default: 2 × spacing)").positive().constant().optional())
    .param(ParamSpec::float("boundary_spacing", "m", 0.02, "spacing of the walls' boundary particles, from a quarter of `spacing` to `spacing` (default: spacing). Finer walls stand back from the container's surface so the fluid resting on them keeps its rest density. Half the spacing makes the walls smooth to the fluid: at `spacing` the fluid's bottom layer sits in the corrugation of the floor's lattice, which makes a thin wetting layer elastic (a 3 mm layer's standing wave feels 6.1 × its σ at h = 2 spacings, 3.2 × at half; 1.6 × and 1.04 × at h = 2.5; docs/rosensweig.md)").positive().constant().optional())
    .param(ParamSpec::vec3("gravity", "m/s²", [0.0, 0.0, -9.81], "gravitational acceleration"))
    .param(ParamSpec::float("density_tolerance", "", 0.001, "tolerated mean compression of the density solve (fraction of ρ0)").positive().max(0.1).constant())
    .param(ParamSpec::float("divergence_tolerance", "", 0.001, "tolerated mean compression rate × dt of the divergence solve (fraction)").positive().max(0.1).constant())
    .param(ParamSpec::bool("divergence_solve", true, "run DFSPH's divergence-free solve"))
    .param(ParamSpec::int("min_iterations", "", 2, "fewest pressure iterations per solve").min(0.0).max(1000.0))
    .param(ParamSpec::int("max_iterations", "", 100, "most pressure iterations per solve").min(1.0).max(10000.0))
    .param(ParamSpec::float("chebyshev", "", 0.8, "Chebyshev acceleration of the DFSPH density solve from its third iteration (Wang 2015): the estimated spectral radius ρ of its Jacobi iteration, in [0, 1); 0 runs plain Jacobi. At 0.8 a 10 mm layer at 1 mm needs 6.0 iterations a step instead of 10.7").min(0.0).max(0.99).constant())
    .param(ParamSpec::float("cfl", "", 0.4, "Courant number: substep ≤ cfl · spacing / max speed (DFSPH) or / (sound speed + max speed) (WCSPH)").positive().max(2.0).constant())
    .param(ParamSpec::int("max_substeps", "", 64, "most substeps per engine step").min(1.0).max(10000.0))
    .param(ParamSpec::float("sound_speed", "m/s", 0.0, "WCSPH speed of sound; 0: 10 × √(2 |g| fluid height)").min(0.0).constant())
    .param(ParamSpec::structure("fluid", fluid_specs(), "initial fluid: a shape filled on a cubic lattice at `spacing`, or the `particles` input"))
    .param(ParamSpec::structure("container", Container::param_specs(), "the vessel: walls of boundary particles"))
}

/// Registers `sph`.
pub fn register(r: &mut Registry) {
    r.register_fn(info(), |p, _ctx| Ok(Box::new(SphNode::build(p)?)));
}

/// Prefixes a parameter error's path with `prefix`.
fn under(prefix: &str, e: NodeError) -> NodeError {
    match e {
        NodeError::Param { path, message } => {
            let mut segs = vec![Seg::Key(prefix.into())];
            segs.extend(path.0);
            NodeError::Param {
                path: YamlPath(segs),
                message,
            }
        }
        e => e,
    }
}

/// The `sph` node: builds its solver from a shape at build time, or from
/// the `particles` input at step 0.
pub struct SphNode {
    settings: SolverSettings,
    container: Container,
    preset: Fluid,
    solver: Option<Solver>,
    /// Wall time of the solver's phases over the run, s (see [`PHASES`]).
    phase_s: [f64; 5],
    /// A standing wave still to be kicked in (`fluid.wave`).
    wave: Option<wave::Wave>,
}

/// Names of the solver's phases, in the order of `StepStats::phase_ms`.
pub const PHASES: [&str; 5] = [
    "neighbours",
    "divergence",
    "forces",
    "pressure",
    "integrate",
];

impl SphNode {
    /// Validates parameters and, for a shape, fills the fluid.
    pub fn build(p: &ParamSet) -> Result<SphNode, NodeError> {
        let preset = match p.str("preset") {
            "ferrofluid" => FERROFLUID_EFH1,
            _ => WATER,
        };
        let spacing = p.f64("spacing");
        let support = p
            .get("support_radius")
            .map(|_| p.f64("support_radius"))
            .unwrap_or(2.0 * spacing);
        if support < spacing || support > 5.0 * spacing {
            return Err(NodeError::param(
                "support_radius",
                format!(
                    "support radius {} m must lie between 1 and 5 spacings ({} m)",
                    ferroflow_engine::spec::fmt_num(support),
                    ferroflow_engine::spec::fmt_num(spacing)
                ),
            ));
        }
        // The neighbour lists hold V ∇W_ij in half precision (`neighbors::Chunk`).
        let gmax = solver::max_pair_gradient(spacing, support);
        if !(solver::PAIR_GRADIENT_RANGE.0..=solver::PAIR_GRADIENT_RANGE.1).contains(&gmax) {
            return Err(NodeError::param(
                "spacing",
                format!(
                    "spacing {spacing} m with support radius {support} m gives kernel gradients V∇W up to {gmax:.2e} 1/m; \
                     the neighbour lists hold them in half precision, which needs {:.0e} to {:.0e} 1/m \
                     (at a support of 2 spacings: support radius between 21 µm and 64 m)",
                    solver::PAIR_GRADIENT_RANGE.0,
                    solver::PAIR_GRADIENT_RANGE.1,
                    spacing = ferroflow_engine::spec::fmt_num(spacing),
                    support = ferroflow_engine::spec::fmt_num(support),
                ),
            ));
        }
        let boundary_spacing = p
            .get("boundary_spacing")
            .map(|_| p.f64("boundary_spacing"))
            .unwrap_or(spacing);
        if boundary_spacing < 0.25 * spacing || boundary_spacing > spacing {
            return Err(NodeError::param(
                "boundary_spacing",
                format!(
                    "boundary spacing {} m must lie between a quarter of the spacing and the spacing ({} m)",
                    ferroflow_engine::spec::fmt_num(boundary_spacing),
                    ferroflow_engine::spec::fmt_num(spacing)
                ),
            ));
        }
        let rest_density = p
            .get("density")
            .map(|_| p.f64("density"))
            .unwrap_or(preset.density);
        let (min_it, max_it) = (p.int("min_iterations"), p.int("max_iterations"));
        if min_it > max_it {
            return Err(NodeError::param(
                "min_iterations",
                format!("min_iterations {min_it} exceeds max_iterations {max_it}"),
            ));
        }
        let container = Container::from_params(p.structure("container"))?;
        // Walls and the cells under them are filled at build: bound them first.
        let layers = (support / spacing).ceil().max(1.0);
        let (lo, hi) = container.bounds();
        let margin = glam::DVec3::splat(layers * spacing);
        crate::lattice::check_estimate(
            crate::lattice::lattice_estimate(lo - margin, hi + margin, spacing),
            "the container and its walls",
            spacing,
            (lo, hi),
            "container",
        )?;
        let mut settings = SolverSettings {
            scheme: if p.str("scheme") == "wcsph" {
                Scheme::Wcsph
            } else {
                Scheme::Dfsph
            },
            rest_density,
            spacing,
            support,
            boundary_spacing,
            density_tolerance: p.f64("density_tolerance"),
            divergence_tolerance: p.f64("divergence_tolerance"),
            divergence_solve: p.bool("divergence_solve"),
            min_iterations: min_it as u32,
            max_iterations: max_it as u32,
            chebyshev: p.f64("chebyshev"),
            cfl: p.f64("cfl"),
            max_substeps: p.int("max_substeps") as u32,
            sound_speed: p.f64("sound_speed"),
        };
        let fluid = p.structure("fluid");
        let mut node = SphNode {
            settings,
            container,
            preset,
            solver: None,
            phase_s: [0.0; 5],
            wave: None,
        };
        if fluid.str("shape") != "input" {
            let shape = Shape::from_params(fluid).map_err(|e| under("fluid", e))?;
            let (lo, hi) = shape.bounds();
            crate::lattice::check_estimate(
                crate::lattice::lattice_estimate(lo, hi, spacing),
                "the fluid",
                spacing,
                (lo, hi),
                "fluid",
            )?;
            let mut x = shape.fill(spacing);
            if fluid.bool("clip") {
                x.retain(|q| container.contains(*q));
            }
            if x.is_empty() {
                return Err(NodeError::param(
                    "fluid",
                    format!(
                        "the fluid shape holds no particle at spacing {} m",
                        ferroflow_engine::spec::fmt_num(spacing)
                    ),
                ));
            }
            if let Some(out) = x.iter().find(|q| !container.contains(**q)) {
                return Err(NodeError::param(
                    "fluid",
                    format!(
                        "the fluid shape reaches outside its container (particle at {out} m; container: {container})"
                    ),
                ));
            }
            let height = fluid_height(&x) + 0.5 * spacing;
            if settings.sound_speed == 0.0 {
                settings.sound_speed = 10.0 * (2.0 * 9.81 * height).sqrt();
                node.settings = settings;
            }
            let wave =
                wave::Wave::from_params(fluid.structure("wave"), fluid.str("shape"), (lo, hi))
                    .map_err(|e| under("fluid", under("wave", e)))?;
            node.wave = wave;
            let v = vec![Vec3::ZERO; x.len()];
            node.solver = Some(
                Solver::new(settings, container, x, v).map_err(|m| NodeError::param("fluid", m))?,
            );
        }
        Ok(node)
    }

    /// The solver, once it exists.
    pub fn solver(&self) -> Option<&Solver> {
        self.solver.as_ref()
    }

    fn start_from_input(&mut self, ctx: &ProcessContext<'_>) -> Result<(), NodeError> {
        let input = |m: &str| NodeError::Input {
            port: "particles".into(),
            message: m.into(),
        };
        let p = ctx
            .particles("particles")
            .ok_or_else(|| input("fluid.shape is `input` but no particles arrived at step 0"))?;
        if p.is_empty() {
            return Err(input("zero particles"));
        }
        if p.velocities.len() != p.len() {
            return Err(input(&format!(
                "{} velocities for {} positions",
                p.velocities.len(),
                p.len()
            )));
        }
        if let Some(q) = p.positions.iter().find(|q| !self.container.contains(**q)) {
            return Err(input(&format!(
                "particle at {q} m lies outside the container"
            )));
        }
        let mut settings = self.settings;
        if settings.sound_speed == 0.0 {
            settings.sound_speed =
                10.0 * (2.0 * 9.81 * (fluid_height(&p.positions) + 0.5 * settings.spacing)).sqrt();
        }
        self.solver = Some(
            Solver::new(
                settings,
                self.container,
                p.positions.clone(),
                p.velocities.clone(),
            )
            .map_err(|m| input(&m))?,
        );
        Ok(())
    }
}

fn fluid_height(x: &[Vec3]) -> f64 {
    let (lo, hi) = x
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
            (a.min(p.z), b.max(p.z))
        });
    (hi - lo).max(0.0) as f64
}

impl Node for SphNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        if self.solver.is_none() {
            self.start_from_input(ctx)?;
        }
        let p = ctx.params();
        let t = ctx.time;
        let inputs = StepInputs {
            gravity: p.vec3_at("gravity", t).as_vec3(),
            viscosity: p
                .get("viscosity")
                .map(|_| p.f64_at("viscosity", t))
                .unwrap_or(self.preset.viscosity),
            surface_tension: p
                .get("surface_tension")
                .map(|_| p.f64_at("surface_tension", t))
                .unwrap_or(self.preset.surface_tension),
            xsph: p.f64_at("xsph", t),
            contact_angle: p.get("contact_angle").map(|_| p.f64_at("contact_angle", t)),
        };
        let mut settings_changed = self.settings;
        settings_changed.divergence_solve = p.bool("divergence_solve");
        settings_changed.min_iterations = p.int("min_iterations") as u32;
        settings_changed.max_iterations = p.int("max_iterations") as u32;
        settings_changed.max_substeps = p.int("max_substeps") as u32;
        let solver = self.solver.as_mut().expect("solver built above");
        let n = solver.len();
        // Force density (N/m³) to acceleration: a = f / ρ0 (the particle's rest volume carries it).
        let mut accel = Vec::new();
        if let Some(f) = ctx.vector_field("force") {
            if f.values.len() != n {
                return Err(NodeError::Input {
                    port: "force".into(),
                    message: format!(
                        "{} force values for {n} particles (the force must come from this node's previous output)",
                        f.values.len()
                    ),
                });
            }
            let inv = (1.0 / solver.settings.rest_density) as f32;
            accel.extend(f.values.iter().map(|f| *f * inv));
        }
        match ctx.vector_field("magnetization") {
            Some(m) if m.values.len() != n => {
                return Err(NodeError::Input {
                    port: "magnetization".into(),
                    message: format!(
                        "{} magnetization values for {n} particles (it must come from this node's previous output)",
                        m.values.len()
                    ),
                });
            }
            Some(m) => solver.set_magnetization(&m.values),
            None => solver.set_magnetization(&[]),
        }
        solver.settings.divergence_solve = settings_changed.divergence_solve;
        solver.settings.min_iterations = settings_changed
            .min_iterations
            .min(settings_changed.max_iterations);
        solver.settings.max_iterations = settings_changed.max_iterations;
        solver.settings.max_substeps = settings_changed.max_substeps;
        if let Some(w) = self.wave.filter(|w| t >= w.at - 1e-6 * ctx.dt) {
            solver.add_velocity(|x| w.velocity(x));
            self.wave = None;
        }
        let stats = solver.step(ctx.dt, &inputs, &accel);
        let mut out = Particles {
            spacing: solver.settings.spacing as f32,
            mass: solver.mass() as f32,
            ..Default::default()
        };
        solver.export(
            &mut out.positions,
            &mut out.velocities,
            &mut out.densities,
            &mut out.pressures,
        );
        let mut m = Metrics::default();
        m.push("kinetic_energy", stats.kinetic_energy);
        m.push("density_error_mean", stats.density_error);
        m.push("density_error_max", stats.density_error_max);
        m.push("solver_error", stats.solver_error);
        m.push("substeps", stats.substeps as f64);
        m.push("density_iterations", stats.density_iterations as f64);
        m.push("divergence_iterations", stats.divergence_iterations as f64);
        m.push("max_velocity", stats.max_velocity);
        m.push("outside", stats.outside as f64);
        m.push("wall_crossings", stats.wall_crossings as f64);
        m.push("wall_contacts", stats.wall_contacts as f64);
        m.push("particles", n as f64);
        // Wall times stay out of the stream (they differ run to run): they
        // reach summary.json through `phase_seconds`.
        for (total, ms) in self.phase_s.iter_mut().zip(stats.phase_ms) {
            *total += ms * 1e-3;
        }
        // ...and to the trace (`--trace`) and `RUST_LOG=debug`, step by step.
        let [
            neighbours_ms,
            divergence_ms,
            forces_ms,
            pressure_ms,
            integrate_ms,
        ] = stats.phase_ms;
        tracing::debug!(
            step = ctx.step,
            neighbours_ms,
            divergence_ms,
            forces_ms,
            pressure_ms,
            integrate_ms,
            density_iterations = stats.density_iterations,
            divergence_iterations = stats.divergence_iterations,
            "sph phases"
        );
        ctx.emit("particles", out);
        ctx.emit("metrics", m);
        Ok(())
    }

    fn phase_seconds(&self) -> Vec<(String, f64)> {
        crate::named_seconds(&PHASES, &self.phase_s)
    }
}
