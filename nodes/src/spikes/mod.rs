//! `spikes`: procedural Rosensweig spikes mapped onto the fluid surface (§4.3, Eq. 12–16).
//!
//! Per frame: the mapping area is where the particles' |M| exceeds M_c
//! (Eq. 16, [`fluid`]); for each field source the texture origin is where
//! the line through it meets the free surface, and the pattern's symmetry
//! axes are traced over the surface with step l = α/|H(x0)| (Eq. 15,
//! [`mapping`]); the mesh is refined where spikes go ([`refine`]); each
//! vertex is displaced along the local field by C0·z(x, y) with C0 = β|H|
//! (Eq. 13/12 and 14, [`pattern`]), patterns of several sources blending by
//! field strength; finally the surrounding surface is lowered so the
//! enclosed volume is unchanged ([`volume`]).

pub mod fluid;
pub mod grid;
pub mod mapping;
pub mod pattern;
pub mod refine;
pub mod sample;
pub mod scene;
pub mod synth;
pub mod tips;
pub mod volume;

#[cfg(test)]
mod tests;

use ferroflow_engine::prelude::*;
use fluid::{Critical, FluidParams};
use pattern::{AutoPattern, Mode, Pattern, PatternKind};
pub use synth::{SpikeInputs, SpikeReport, SpikeSettings, synthesize};

/// The `spikes` node.
pub struct SpikesNode {
    kind: PatternKind,
    /// `pattern: auto`: the hysteretic choice, updated after each frame.
    auto: Option<AutoPattern>,
    cached: Option<Pattern>,
    /// The tracked tips of the run (`tracking: true`).
    tracker: tips::Tracker,
}

/// Fluid parameters from the node's parameters at time `t`.
pub fn fluid_from(p: &ParamSet, t: f64) -> FluidParams {
    FluidParams {
        density: p.f64_at("density", t),
        density_above: p.f64_at("density_above", t),
        surface_tension: p.f64_at("surface_tension", t),
        gravity: p.f64_at("gravity", t),
        susceptibility: p.f64_at("chi", t),
    }
}

/// Settings from parameters written as YAML (`"{beta: 2.0e-7}"`; empty for the
/// defaults), evaluated at time 0: for benches, tools and tests that run
/// [`synthesize`] outside a graph.
pub fn settings_from_yaml(yaml: &str) -> Result<SpikeSettings, String> {
    let v: serde_yaml::Value =
        serde_yaml::from_str(if yaml.trim().is_empty() { "{}" } else { yaml })
            .map_err(|e| e.to_string())?;
    let p = ferroflow_engine::params::validate_params(&param_specs(), &v).map_err(|e| {
        e.iter()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    })?;
    let mut node = SpikesNode::from_params(&p).map_err(|e| e.to_string())?;
    node.settings(&p, 0.0).map_err(|e| e.to_string())
}

impl SpikesNode {
    /// The node for validated parameters `p`.
    pub fn from_params(p: &ParamSet) -> Result<SpikesNode, NodeError> {
        let auto = (p.str("pattern") == "auto")
            .then(|| AutoPattern::new(p.f64("square_above"), p.f64("square_hysteresis")));
        let kind = match p.str("pattern") {
            "hexagonal" | "auto" => PatternKind::Hexagonal,
            "square" => PatternKind::Square,
            _ => PatternKind::General(modes_from(p)?),
        };
        if p.bool("tracking") && matches!(kind, PatternKind::General(_)) {
            return Err(NodeError::param(
                "tracking",
                "tracked tips take the hexagonal or square pattern (their profile is its radial mean); pattern `general` needs `tracking: false`",
            ));
        }
        let mut node = SpikesNode {
            kind,
            auto,
            cached: None,
            tracker: tips::Tracker::default(),
        };
        node.settings(p, 0.0)?;
        Ok(node)
    }

    /// Settings at time `t`: derived values (k_c, M_c, α) filled in where not given.
    pub fn settings(&mut self, p: &ParamSet, t: f64) -> Result<SpikeSettings, NodeError> {
        let fluid = fluid_from(p, t);
        if fluid.delta_rho() <= 0.0 {
            return Err(NodeError::param(
                "density",
                format!(
                    "the fluid ({} kg/m³) must be denser than what is above it ({} kg/m³) for spikes to form",
                    fluid.density, fluid.density_above
                ),
            ));
        }
        let k = if p.has("k") {
            p.f64_at("k", t)
        } else {
            fluid.critical_wavenumber()
        };
        let pattern = match &self.cached {
            Some(pt) if pt.k == k && pt.kind == self.kind => pt.clone(),
            _ => Pattern::new(self.kind.clone(), k),
        };
        self.cached = Some(pattern.clone());
        let m_c = if p.has("m_c") {
            p.f64_at("m_c", t)
        } else {
            fluid.critical_magnetization()
        };
        // Default α: at the onset field H_c = M_c/χ the tips are one texture
        // period apart, i.e. the physical 2λ_c/√3 when k = k_c; they close up as 1/|H|.
        let alpha = if p.has("alpha") {
            p.f64_at("alpha", t)
        } else {
            pattern.spacing() * m_c / fluid.susceptibility
        };
        let up = p.vec3("up").as_vec3();
        let Some(up) = up.try_normalize() else {
            return Err(NodeError::param("up", "`up` must be a non-zero vector"));
        };
        Ok(SpikeSettings {
            pattern,
            m_c,
            critical: if p.has("m_c") {
                Critical::Fixed(m_c)
            } else {
                Critical::Secant(fluid)
            },
            alpha,
            max_lean: p.f64_at("max_lean", t) as f32,
            min_tip_spacing: if p.has("min_tip_spacing") {
                p.f64_at("min_tip_spacing", t)
            } else {
                2.0 * std::f64::consts::PI / k / 3.0
            },
            beta: p.f64_at("beta", t),
            max_amplitude: p.f64_at("max_amplitude", t),
            amplitude_per_spacing: p.f64_at("amplitude_per_spacing", t),
            up,
            free_surface_cos: p.f64("free_surface_cos") as f32,
            taper: p.f64_at("taper", t) as f32,
            orientation: p.f64_at("orientation", t) as f32,
            max_rings: p.int("max_rings") as usize,
            vertices_per_spike: p.f64("vertices_per_spike") as f32,
            min_edge: p.f64("min_edge") as f32,
            max_vertices: p.int("max_vertices") as usize,
            blend_exponent: p.f64("blend_exponent") as f32,
            preserve_volume: p.bool("preserve_volume"),
            fluid,
            kinematic_viscosity: p.f64_at("viscosity", t) / fluid.density,
        })
    }
}

fn input_error(port: &str, message: String) -> NodeError {
    NodeError::Input {
        port: port.into(),
        message,
    }
}

impl Node for SpikesNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let settings = self.settings(ctx.params(), ctx.time)?;
        let missing = |p: &str| input_error(p, "no value yet".into());
        let mesh = ctx.mesh("mesh").ok_or_else(|| missing("mesh"))?;
        let particles = ctx
            .particles("particles")
            .ok_or_else(|| missing("particles"))?;
        let h = ctx.vector_field("h").ok_or_else(|| missing("h"))?;
        let m = ctx.vector_field("m").ok_or_else(|| missing("m"))?;
        let magnets = ctx.magnets("magnets").ok_or_else(|| missing("magnets"))?;
        for (port, f) in [("h", h), ("m", m)] {
            if f.values.len() != particles.len() {
                return Err(input_error(
                    port,
                    format!(
                        "{} values for {} particles (fields must be index-aligned with `particles`)",
                        f.values.len(),
                        particles.len()
                    ),
                ));
            }
        }
        let nv = mesh.vertices.len();
        if let Some(t) = mesh
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= nv))
        {
            return Err(input_error(
                "mesh",
                format!("triangle {t:?} refers past the {nv} vertices"),
            ));
        }
        if (particles.spacing.is_nan() || particles.spacing <= 0.0) && !particles.is_empty() {
            return Err(input_error(
                "particles",
                format!("particle spacing must be > 0 m, got {}", particles.spacing),
            ));
        }
        let inputs = SpikeInputs {
            mesh,
            positions: &particles.positions,
            spacing: particles.spacing,
            h: &h.values,
            m: &m.values,
            magnets,
            velocities: &particles.velocities,
        };
        let p = ctx.params();
        let (out, report) = if p.bool("tracking") {
            let fluid = fluid_from(p, ctx.time);
            let nu = p.f64_at("viscosity", ctx.time) / fluid.density;
            let k = settings.pattern.k;
            // The pattern rearranges through the same viscous flow that damps
            // a surface wave of its wavenumber: both default to 1/(2νk²).
            let viscous = tips::decay_time(nu, k);
            let dynamics = tips::Dynamics {
                relax_time: if p.has("relax_time") {
                    p.f64_at("relax_time", ctx.time)
                } else {
                    viscous
                } as f32,
                growth_time: p
                    .has("growth_time")
                    .then(|| p.f64_at("growth_time", ctx.time) as f32),
                decay_time: if p.has("decay_time") {
                    p.f64_at("decay_time", ctx.time)
                } else {
                    viscous
                } as f32,
                fusion: p.f64_at("fusion", ctx.time) as f32,
                birth: p.f64_at("birth", ctx.time) as f32,
                registration: p.f64_at("registration", ctx.time) as f32,
            };
            let heights = synth::Heights::Tracked {
                tracker: &mut self.tracker,
                time: ctx.time,
                dynamics,
                square: matches!(self.kind, PatternKind::Square),
            };
            synth::synthesize_with(&inputs, &settings, heights)
        } else {
            synthesize(&inputs, &settings)
        };
        if let Some(auto) = &mut self.auto {
            // The next frame's pattern (hysteresis makes a frame's lag immaterial).
            self.kind = auto.update(report.supercriticality);
        }
        let mut metrics = Metrics::default();
        metrics.push("m_c", settings.m_c);
        metrics.push("supercriticality", report.supercriticality);
        metrics.push(
            "square",
            f64::from(matches!(settings.pattern.kind, PatternKind::Square)),
        );
        metrics.push("k", settings.pattern.k);
        metrics.push("max_m", report.max_m);
        metrics.push("tips", report.tip_count() as f64);
        metrics.push(
            "tip_spacing",
            report.lattices.first().map_or(0.0, |l| l.step as f64),
        );
        if ctx.params().bool("tracking") {
            let tips = &self.tracker.tips;
            metrics.push("tracked_tips", tips.len() as f64);
            metrics.push("births", report.events.births as f64);
            metrics.push("deaths", report.events.deaths as f64);
            metrics.push("merges", report.events.merges as f64);
            let max_height = tips.iter().map(|t| t.height).fold(0.0f32, f32::max);
            metrics.push("max_tip_height", max_height as f64);
            let n = tips.len().max(1) as f32;
            let mean_v = tips.iter().map(|t| t.velocity).sum::<glam::Vec3>() / n;
            metrics.push("mean_tip_velocity_x", mean_v.x as f64);
            metrics.push("mean_tip_velocity_y", mean_v.y as f64);
            metrics.push("mean_tip_velocity_z", mean_v.z as f64);
        }
        metrics.push("vertices", out.vertices.len() as f64);
        metrics.push("vertices_added", report.vertices_added as f64);
        let rel = |v: f64| {
            if report.volume_before != 0.0 {
                v / report.volume_before - 1.0
            } else {
                0.0
            }
        };
        metrics.push("volume_change_uncorrected", rel(report.volume_spiked));
        metrics.push("volume_change", rel(report.volume_after));
        if report.refinement_capped {
            tracing::warn!(
                max_vertices = settings.max_vertices,
                "spikes: refinement stopped at max_vertices"
            );
        }
        ctx.emit("mesh", out);
        ctx.emit("tips", tips_stream(&self.tracker.tips));
        ctx.emit("metrics", metrics);
        Ok(())
    }
}

/// The tracked tips as a point cloud: id (exact up to 2²⁴), height C0 (m),
/// age (s), velocity (m/s) and spacing l (m).
fn tips_stream(tips: &[tips::Tip]) -> Points {
    let col = |f: &dyn Fn(&tips::Tip) -> f32| tips.iter().map(f).collect::<Vec<f32>>();
    Points {
        positions: tips.iter().map(|t| t.position).collect(),
        columns: vec![
            ("id".into(), col(&|t| t.id as f32)),
            ("height".into(), col(&|t| t.height)),
            ("age".into(), col(&|t| t.age)),
            ("velocity_x".into(), col(&|t| t.velocity.x)),
            ("velocity_y".into(), col(&|t| t.velocity.y)),
            ("velocity_z".into(), col(&|t| t.velocity.z)),
            ("spacing".into(), col(&|t| t.spacing)),
        ],
    }
}

fn mode_fields() -> Vec<ParamSpec> {
    vec![
        ParamSpec::int(
            "n1",
            "",
            1,
            "integer wavenumber along x (k1 = k n1 / √(n1² + n2²))",
        )
        .constant(),
        ParamSpec::int(
            "n2",
            "",
            0,
            "integer wavenumber along y (k2 = k n2 / √(n1² + n2²))",
        )
        .constant(),
        ParamSpec::float("c0", "", 1.0, "relative amplitude of the term").constant(),
        ParamSpec::float("c1", "", 0.0, "C1: weight of cos k1 x against sin k1 x").constant(),
        ParamSpec::float("c2", "", 1.0, "C2: weight of cos k2 y against sin k2 y").constant(),
    ]
}

/// The node's parameter declarations.
pub fn param_specs() -> Vec<ParamSpec> {
    let f = FluidParams::OIL_BASED;
    vec![
        ParamSpec::choice("pattern", &["hexagonal", "square", "general", "auto"], "hexagonal",
            "height field: hexagonal (Eq. 13), square (cos kx + cos ky), general (Eq. 12 with `modes`), or auto (hexagonal, square above `square_above`)").constant(),
        ParamSpec::float("square_above", "", 1.3, "pattern auto: largest M/M_c on the free surface above which hexagons turn square (provisional: the transition is well above onset and hysteretic, Gollwitzer, Rehberg & Richter 2006, arXiv nlin/0607059, whose measured thresholds were not readable here)").min(1.0).constant(),
        ParamSpec::float("square_hysteresis", "", 0.1, "pattern auto: squares turn back to hexagons only below square_above minus this (provisional, as square_above)").min(0.0).constant(),
        ParamSpec::list("modes", ParamType::Struct { fields: mode_fields() },
            "terms of Eq. 12 for pattern: general; all must share n1² + n2²"),
        ParamSpec::float("k", "1/m", 614.5, "wavenumber of the height field; default: the fluid's k_c = √(Δρ g/σ)").positive().optional(),
        ParamSpec::float("density", "kg/m³", f.density, "ferrofluid density ρ1 (nominal oil-based fluid, EMG909-like)").positive(),
        ParamSpec::float("density_above", "kg/m³", f.density_above, "density ρ2 of the medium above (air)").min(0.0),
        ParamSpec::float("surface_tension", "N/m", f.surface_tension, "surface tension σ of the fluid against the medium above").positive(),
        ParamSpec::float("gravity", "m/s²", f.gravity, "gravitational acceleration g").positive(),
        ParamSpec::float("chi", "", f.susceptibility, "initial magnetic susceptibility χ: μ̂ = μ0(1 + χ) in Eq. 16, H_c = M_c/χ").positive(),
        ParamSpec::float("m_c", "A/m", 6349.0, "override of the critical magnetization; default: Eq. 16 from the fluid parameters at each surface point, with the secant susceptibility |M|/|H| of the particles there (χ for a linear fluid, lower where the Langevin law saturates); the metric m_c is the value at chi").positive().optional(),
        ParamSpec::float("alpha", "A", 94.0, "α of Eq. 15 (tip spacing l = α/|H(x0)|); default: pattern period × H_c, so spikes stand 2λ_c/√3 apart at onset").positive().optional(),
        ParamSpec::float("max_lean", "rad", 0.7, "spikes stand along the field line, but lean at most this far from the surface normal").min(0.0).max(1.5),
        ParamSpec::float("min_tip_spacing", "m", 3.4e-3, "floor on the tip spacing l of Eq. 15 (1/|H| would shrink it without bound near a magnet); default: λ = 2π/k over 3").positive().optional(),
        ParamSpec::float("beta", "m²/A", 1.0e-7, "β of Eq. 14: amplitude C0 = β|H|, H the particles' field at the surface (hexagonal peaks rise 3 C0)").min(0.0),
        ParamSpec::float("max_amplitude", "m", 0.002, "cap on C0").min(0.0),
        ParamSpec::float("amplitude_per_spacing", "", 0.3, "cap on C0 as a fraction of the tip spacing l (peak to valley 4.5 C0 stays near the spacing)").min(0.0),
        ParamSpec::vec3("up", "", [0.0, 0.0, 1.0], "upward direction (against gravity); spikes stand on surface facing it").constant(),
        ParamSpec::float("free_surface_cos", "", 0.3, "smallest cosine between a surface normal and `up` for the free surface").min(-1.0).max(0.99).constant(),
        ParamSpec::float("taper", "", 0.1, "spikes fade in between M_c and (1 + taper) M_c").min(0.0),
        ParamSpec::float("orientation", "rad", 0.0, "angle of the pattern's first symmetry axis about the surface normal, from +x"),
        ParamSpec::int("max_rings", "", 40, "most rings of tips around each origin (lattice steps along the symmetry axes)").min(1.0).max(2000.0).constant(),
        ParamSpec::float("vertices_per_spike", "", 10.0, "refine the surface to this many edges between neighbouring tips").min(1.0).constant(),
        ParamSpec::float("min_edge", "m", 2.0e-4, "shortest edge refinement makes").positive().constant(),
        ParamSpec::int("max_vertices", "", 1_000_000, "refinement stops at this many vertices").min(3.0).max(1.0e8).constant(),
        ParamSpec::float("blend_exponent", "", 2.0, "patterns of several sources blend with weights |H_source|^p").min(0.0).constant(),
        ParamSpec::bool("preserve_volume", true, "lower the surrounding surface so the enclosed volume is unchanged"),
        ParamSpec::bool("tracking", false, "tips as persistent entities (beyond the paper, its §7 limitations 2 and 3): they flow with the fluid, relax toward the lattice of Eq. 15, are born where it opens, merge when they meet, and grow and decay at finite rates; false: each frame's lattice (the paper)").constant(),
        ParamSpec::float("viscosity", "Pa·s", 6.0e-3, "dynamic viscosity of the fluid (tracked tips: the growth rate's viscous term and the decay time 1/(2νk²))").positive(),
        ParamSpec::float("relax_time", "s", 0.26, "tracked tips: time constant of the pull toward this frame's lattice site; default: the viscous time 1/(2νk²) of a surface wave at the pattern's k, as decay_time (shorter pulls tips ahead of the fluid: 0.1 s made them 1.36× as fast as the fluid in flow.yaml, 0.26 s 1.12×)").positive().optional(),
        ParamSpec::float("growth_time", "s", 0.014, "tracked tips: time constant of growth; default: the inverse of the linear growth rate at the tip's M (14 ms at 1.2 M_c for the default fluid, slower near onset)").positive().optional(),
        ParamSpec::float("decay_time", "s", 0.26, "tracked tips: time constant of decay; default: viscous damping 1/(2νk²) of a surface wave at the pattern's k").positive().optional(),
        ParamSpec::float("fusion", "", 0.5, "tracked tips closer than this fraction of the tip spacing l merge into one").positive().max(1.0),
        ParamSpec::float("registration", "", 1.0, "tracked tips: fraction of the tips' mean offset from this frame's lattice by which the lattice moves to meet them; 1: the fluid carries the pattern (the field sets its spacing and extent), 0: the pattern is held to the field line through each source").min(0.0).max(1.0),
        ParamSpec::float("birth", "", 0.7, "a lattice site farther than this fraction of l from every tracked tip gives birth to a tip of height 0 (above `fusion`, so a newborn tip is not at once merged: 0.5 with fusion 0.5 made fusion.yaml 500 births and 296 merges, 0.7 246 and 79)").positive().max(1.0),
    ]
}

/// Registers `spikes`.
pub fn register(r: &mut Registry) {
    let mut info = NodeTypeInfo::new(
        "spikes",
        "Procedural Rosensweig spikes (paper §4.3, Eq. 12–16) mapped onto the surface mesh where |M| > M_c, along the field lines.",
    )
    .input(PortSpec::new("mesh", StreamType::Mesh, "the reconstructed fluid surface (closed, outward CCW triangles)").unit("m"))
    .input(PortSpec::new("particles", StreamType::Particles, "the fluid particles the surface was built from"))
    .input(PortSpec::new("h", StreamType::VectorField, "total field H at the particles").unit("A/m"))
    .input(PortSpec::new("m", StreamType::VectorField, "magnetization M at the particles").unit("A/m"))
    .input(PortSpec::new("magnets", StreamType::Magnets, "the field sources (origins of the patterns, field lines)"))
    .output(PortSpec::new("mesh", StreamType::Mesh, "the surface with spikes").unit("m"))
    .output(PortSpec::new("metrics", StreamType::Metrics, "m_c, supercriticality (largest M/M_c on the free surface), square (1 while the pattern is square), k, tips, tip_spacing, vertices, volume_change (relative); with tracking: tracked_tips, births, deaths, merges, max_tip_height (m), mean_tip_velocity_{x,y,z} (m/s)"))
    .output(PortSpec::new("tips", StreamType::Points, "the tracked tips (tracking: true; else none): id, height (m), age (s), velocity_{x,y,z} (m/s), spacing (m)").unit("m"));
    info.params = param_specs();
    r.register_fn(info, |p, _ctx| Ok(Box::new(SpikesNode::from_params(p)?)));
}

/// The terms of Eq. 12 from `modes`, checked against the paper's constraint.
fn modes_from(p: &ParamSet) -> Result<Vec<Mode>, NodeError> {
    let list = p.list("modes");
    if list.is_empty() {
        return Err(NodeError::param(
            "modes",
            "pattern `general` needs at least one term in `modes` (Eq. 12)",
        ));
    }
    let mut modes = Vec::new();
    for (i, v) in list.iter().enumerate() {
        let s = v
            .as_struct()
            .ok_or_else(|| NodeError::param(&format!("modes.{i}"), "expected a mapping"))?;
        let m = Mode {
            n1: s.int("n1") as i32,
            n2: s.int("n2") as i32,
            c0: s.f64("c0"),
            c1: s.f64("c1"),
            c2: s.f64("c2"),
        };
        let n2 = m.n1 * m.n1 + m.n2 * m.n2;
        if n2 == 0 {
            return Err(NodeError::param(
                &format!("modes.{i}.n1"),
                "n1 and n2 cannot both be 0",
            ));
        }
        if let Some(first) = modes.first().map(|f: &Mode| f.n1 * f.n1 + f.n2 * f.n2)
            && n2 != first
        {
            return Err(NodeError::param(
                &format!("modes.{i}"),
                format!(
                    "every term of Eq. 12 must share n1² + n2²: term 0 has {first}, term {i} has {n2}"
                ),
            ));
        }
        modes.push(m);
    }
    Ok(modes)
}
