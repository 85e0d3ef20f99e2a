//! ferroflow plugin `electromagnet`: a current-carrying coil as a field
//! source. Its field at the particles follows the Biot–Savart law, each turn
//! an exact circular loop (elliptic integrals, see [`coil`]); the current is
//! keyframeable and may alternate, so a graph can raise and drop the
//! Rosensweig spikes by switching it — the paper's future work of
//! controlling the field with electric currents.
//!
//! With `model: sheet` the coil is the ideal solenoid in closed form
//! instead: one evaluation per particle rather than N, for fluids that move.
//!
//! Node type `electromagnet` follows the field-source contract: input
//! `particles`; outputs `h0` (the coil's H at each particle, A/m), `magnets`
//! (one `coil` source whose moment is the dipole equivalent N·I·π r²) and
//! `metrics`.

pub mod coil;

use ferroflow_plugin::prelude::*;
use ferroflow_plugin::{Signal, tracing};
use rayon::prelude::*;

use coil::Coil;

/// An `electromagnet` node.
struct Electromagnet {
    label: String,
    turns: u32,
    /// `sheet`: the ideal solenoid's closed form instead of the turn sum.
    sheet: bool,
    /// Field per ampere at each particle, for the positions and geometry it
    /// was computed with: H is linear in I, so while neither changes a new
    /// current only rescales it.
    cache: Option<UnitField>,
}

struct UnitField {
    positions: Vec<Vec3>,
    geometry: Coil,
    h_per_amp: Vec<DVec3>,
}

fn axis_at(p: &ParamSet, t: f64) -> Option<DVec3> {
    p.vec3_at("axis", t).try_normalize()
}

impl Electromagnet {
    fn h(&self, coil: &Coil, x: DVec3) -> DVec3 {
        if self.sheet {
            coil.h_sheet_at(x)
        } else {
            coil.h_at(x)
        }
    }

    fn coil_at(&self, p: &ParamSet, t: f64) -> Result<Coil, NodeError> {
        let axis = axis_at(p, t).ok_or_else(|| {
            NodeError::Failed(format!("parameter `axis` is the zero vector at t = {t} s"))
        })?;
        let mut current = p.f64_at("current", t);
        let f = p.f64_at("frequency", t);
        if f > 0.0 {
            // Eq.: I(t) = I_peak(t) · cos(2π f t) for an alternating current.
            current *= (2.0 * std::f64::consts::PI * f * t).cos();
        }
        Ok(Coil {
            center: p.vec3_at("position", t),
            axis,
            radius: p.f64_at("radius", t),
            length: p.f64_at("length", t),
            turns: self.turns,
            current,
        })
    }
}

impl PluginNode for Electromagnet {
    fn process(&mut self, ctx: &mut Context<'_>) -> Result<(), NodeError> {
        let particles = ctx.particles("particles").ok_or_else(|| NodeError::Input {
            port: "particles".into(),
            message: "no particles".into(),
        })?;
        let coil = self.coil_at(ctx.params(), ctx.time)?;
        let geometry = Coil {
            current: 1.0,
            ..coil
        };
        let fresh = match &self.cache {
            Some(c) => c.geometry != geometry || c.positions != particles.positions,
            None => true,
        };
        if fresh {
            // Biot–Savart: every turn's exact loop field at every particle.
            let h_per_amp: Vec<DVec3> = particles
                .positions
                .par_iter()
                .map(|x| self.h(&geometry, x.as_dvec3()))
                .collect();
            tracing::debug!(
                particles = particles.len(),
                turns = self.turns,
                "recomputed the coil's field"
            );
            self.cache = Some(UnitField {
                positions: particles.positions.to_vec(),
                geometry,
                h_per_amp,
            });
        }
        let unit = self.cache.as_ref().map(|c| &c.h_per_amp[..]).unwrap_or(&[]);
        let values: Vec<Vec3> = unit.iter().map(|h| (*h * coil.current).as_vec3()).collect();
        ctx.emit(
            "h0",
            VectorField {
                name: "h0".into(),
                positions: particles.positions.to_vec(),
                values,
            },
        );
        let moment = coil.moment();
        ctx.emit(
            "magnets",
            Magnets {
                sources: vec![FieldSource {
                    kind: SourceKind::Coil,
                    label: self.label.clone(),
                    position: coil.center.as_vec3(),
                    moment: moment.as_vec3(),
                    field: Vec3::ZERO,
                    length: coil.length as f32,
                    radius: coil.radius as f32,
                }],
            },
        );
        let mut m = Metrics::default();
        m.push("current_a", coil.current);
        m.push("moment_am2", moment.dot(coil.axis));
        m.push(
            "h_center_a_per_m",
            self.h(&coil, coil.center).dot(coil.axis),
        );
        ctx.emit("metrics", m);
        Ok(())
    }
}

/// The `electromagnet` declaration.
pub fn info() -> NodeTypeInfo {
    NodeTypeInfo::new(
        "electromagnet",
        "A coil of `turns` circular loops carrying `current` (keyframeable; alternating when \
         `frequency` > 0): a field source whose H at the particles is the Biot–Savart sum of \
         exact loop fields (elliptic integrals). Its far field is a dipole of moment N·I·π r².",
    )
    .input(PortSpec::new(
        "particles",
        StreamType::Particles,
        "where to evaluate the field",
    ))
    .output(
        PortSpec::new(
            "h0",
            StreamType::VectorField,
            "the coil's field H at each particle",
        )
        .unit("A/m"),
    )
    .output(PortSpec::new(
        "magnets",
        StreamType::Magnets,
        "the coil as a `coil` source (moment N·I·π r² along the axis)",
    ))
    .output(PortSpec::new(
        "metrics",
        StreamType::Metrics,
        "current_a, moment_am2, h_center_a_per_m",
    ))
    .param(
        ParamSpec::int("turns", "", 200, "number of turns (loops) of the winding")
            .min(1.0)
            .max(1.0e6)
            .constant(),
    )
    .param(
        ParamSpec::choice(
            "model",
            &["turns", "sheet"],
            "turns",
            "turns: sum of N exact loop fields (N evaluations per particle); sheet: the ideal \
             solenoid in closed form (one evaluation; differs only within a turn pitch of the wire)",
        )
        .constant(),
    )
    .param(ParamSpec::float("radius", "m", 0.02, "radius of each turn").positive())
    .param(
        ParamSpec::float(
            "length",
            "m",
            0.02,
            "length of the winding along the axis (0: all turns in one plane)",
        )
        .min(0.0),
    )
    .param(ParamSpec::vec3(
        "position",
        "m",
        [0.0, 0.0, -0.03],
        "centre of the coil",
    ))
    .param(ParamSpec::vec3(
        "axis",
        "",
        [0.0, 0.0, 1.0],
        "direction of the axis (normalized); positive current drives H along it",
    ))
    .param(ParamSpec::float(
        "current",
        "A",
        2.0,
        "current in each turn (its peak when `frequency` > 0); keyframe it to switch the coil",
    ))
    .param(
        ParamSpec::float(
            "frequency",
            "Hz",
            0.0,
            "0 for direct current; otherwise the current is multiplied by cos(2π f t)",
        )
        .min(0.0),
    )
}

fn build(params: &ParamSet, ctx: &BuildContext) -> Result<Box<dyn PluginNode>, NodeError> {
    // A zero axis can be seen now at every key; between keys it is caught when run.
    let keys: Vec<DVec3> = match params.vec3_signal("axis") {
        Signal::Const(v) => vec![v],
        Signal::Keys(k, _) => k.iter().map(|(_, v)| *v).collect(),
    };
    if keys.iter().any(|v| v.try_normalize().is_none()) {
        return Err(NodeError::param(
            "axis",
            "`axis` must be a non-zero direction, e.g. [0, 0, 1]",
        ));
    }
    Ok(Box::new(Electromagnet {
        label: ctx.node_id.clone(),
        turns: params.int("turns") as u32,
        sheet: params.str("model") == "sheet",
        cache: None,
    }))
}

fn register(p: &mut Plugin) {
    p.register_fn(info(), build);
}

ferroflow_plugin::export_plugin!(register);
