//! Field sources: `dipole_magnets` (bar magnets as point dipoles, Eq. 3–4)
//! and `uniform_field` (the field inside Helmholtz coils).
//!
//! Each emits `h0`, the source's field H at every particle (A/m), and
//! `magnets`, a description of itself for spikes and render. Sources add:
//! `magnetization` sums every `h0` it is given.
//!
//! Moments are in A·m² (SI, H = (1/4π)(3(m·r̂)r̂ − m)/r³). The paper writes a
//! magnet as pole charges ±q_m a distance d apart, m = q_m d (Eq. 3), with the
//! field −(1/4πμ)∇(m·r/r³) (Eq. 4): the Weber convention, q_m in Wb. The SI
//! moment is then m = q_m d / μ0 (A·m²). A charge in the Ampère convention
//! (A·m) is q_m/μ0 in Wb terms, i.e. give `pole_charge` = μ0 · q (A·m).

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};

use crate::magnetization::kernel::dipole_field;

/// Vacuum permeability μ0, H/m.
pub const MU0: f64 = 1.256_637_062_12e-6;

/// One magnet's declaration inside the `magnets` list.
fn magnet_fields() -> Vec<ParamSpec> {
    vec![
        ParamSpec::vec3(
            "position",
            "m",
            [0.0, 0.0, -0.05],
            "centre of the magnet (midpoint between its poles)",
        ),
        ParamSpec::vec3(
            "moment",
            "A·m²",
            [0.0, 0.0, 1.0],
            "dipole moment m (default unless `pole_charge` and `pole_vector` are given)",
        )
        .optional(),
        ParamSpec::float(
            "pole_charge",
            "Wb",
            0.0,
            "paper's form (Eq. 3): pole charge q_m, Weber convention; m = q_m d / μ0",
        )
        .positive()
        .optional(),
        ParamSpec::vec3(
            "pole_vector",
            "m",
            [0.0, 0.0, 0.01],
            "paper's form (Eq. 3): vector d from the south to the north pole",
        )
        .optional(),
        ParamSpec::float(
            "length",
            "m",
            0.0,
            "physical length along the axis, for render (0: a point)",
        )
        .min(0.0),
        ParamSpec::float(
            "radius",
            "m",
            0.0,
            "physical radius, for render (0: a point)",
        )
        .min(0.0),
    ]
}

/// How one magnet's moment is given.
#[derive(Clone, Copy, Debug)]
enum MomentForm {
    Moment,
    Poles,
}

struct DipoleMagnets {
    forms: Vec<MomentForm>,
    label: String,
}

/// Moment (A·m²) of magnet `m` at time `t`.
fn moment_at(m: &ParamSet, form: MomentForm, t: f64) -> DVec3 {
    match form {
        MomentForm::Moment => m.vec3_at("moment", t),
        MomentForm::Poles => m.f64_at("pole_charge", t) * m.vec3_at("pole_vector", t) / MU0,
    }
}

/// The particles a field source evaluates its field at.
pub(crate) fn particles_of<'a>(ctx: &'a ProcessContext<'_>) -> Result<&'a Particles, NodeError> {
    ctx.particles("particles").ok_or_else(|| NodeError::Input {
        port: "particles".into(),
        message: "no particles yet".into(),
    })
}

/// A field source's ports: `particles` in, `h0` (`h0`: what the field is)
/// and `magnets` (`magnets`: what the sources are) out.
pub(crate) fn source_ports(info: NodeTypeInfo, h0: &str, magnets: &str) -> NodeTypeInfo {
    info.input(PortSpec::new(
        "particles",
        StreamType::Particles,
        "where to evaluate the field",
    ))
    .output(PortSpec::new("h0", StreamType::VectorField, h0).unit("A/m"))
    .output(PortSpec::new("magnets", StreamType::Magnets, magnets))
}

/// Emits a source's field `values` at the particles `positions` and its description.
pub(crate) fn emit_sources(
    ctx: &mut ProcessContext<'_>,
    positions: Vec<Vec3>,
    values: Vec<Vec3>,
    sources: Vec<FieldSource>,
) {
    ctx.emit(
        "h0",
        VectorField {
            name: "h0".into(),
            positions,
            values,
        },
    );
    ctx.emit("magnets", Magnets { sources });
}

impl Node for DipoleMagnets {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let t = ctx.time;
        let p = ctx.params();
        let core = p.f64_at("core_radius", t) as f32;
        let mut sources = Vec::new();
        for (i, (item, form)) in p.list("magnets").iter().zip(&self.forms).enumerate() {
            let m = item.as_struct().expect("validated struct");
            sources.push(FieldSource {
                kind: SourceKind::Dipole,
                label: format!("{}/{i}", self.label),
                position: m.vec3_at("position", t).as_vec3(),
                moment: moment_at(m, *form, t).as_vec3(),
                field: Vec3::ZERO,
                length: m.f64_at("length", t) as f32,
                radius: m.f64_at("radius", t) as f32,
            });
        }
        let particles = particles_of(ctx)?;
        let values = field_of_dipoles(&sources, &particles.positions, core);
        let positions = particles.positions.clone();
        emit_sources(ctx, positions, values, sources);
        Ok(())
    }
}

/// Field (A/m) of dipole `sources` at `positions`, smoothed within `core` (m) of
/// each dipole so that a particle exactly on a magnet gets a finite value.
pub fn field_of_dipoles(sources: &[FieldSource], positions: &[Vec3], core: f32) -> Vec<Vec3> {
    use rayon::prelude::*;
    positions
        .par_iter()
        .map(|x| {
            sources
                .iter()
                .map(|s| dipole_field(*x, s.position, s.moment, core))
                .sum()
        })
        .collect()
}

struct UniformField;

impl Node for UniformField {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let t = ctx.time;
        let field = ctx.params().vec3_at("field", t).as_vec3();
        let center = ctx.params().vec3_at("center", t).as_vec3();
        let particles = particles_of(ctx)?;
        let n = particles.len();
        let positions = particles.positions.clone();
        let source = FieldSource {
            kind: SourceKind::Uniform,
            label: "uniform".into(),
            position: center,
            moment: Vec3::ZERO,
            field,
            length: 0.0,
            radius: 0.0,
        };
        emit_sources(ctx, positions, vec![field; n], vec![source]);
        Ok(())
    }
}

/// Registers `dipole_magnets` and `uniform_field`.
pub fn register(r: &mut Registry) {
    let info = NodeTypeInfo::new(
        "dipole_magnets",
        "Bar magnets as point dipoles (Eq. 3–4): moment in A·m² or pole charge q_m (Wb) and pole vector d, m = q_m d/μ0; every value keyframeable.",
    );
    let info = source_ports(
        info,
        "the magnets' field H at each particle",
        "the magnets (position, moment, size)",
    )
    .param(ParamSpec::list(
        "magnets",
        ParamType::Struct {
            fields: magnet_fields(),
        },
        "the magnets; their fields add",
    ))
    .param(
        ParamSpec::float(
            "core_radius",
            "m",
            1e-3,
            "within this distance of a dipole its field is smoothed to stay finite; exact beyond",
        )
        .positive(),
    );
    r.register_fn(info, |p, ctx| {
        let mut forms = Vec::new();
        for (i, item) in p.list("magnets").iter().enumerate() {
            let m = item.as_struct().expect("validated struct");
            let poles = (m.has("pole_charge"), m.has("pole_vector"));
            let form = match (m.has("moment"), poles) {
                (true, (false, false)) => MomentForm::Moment,
                (false, (true, true)) => MomentForm::Poles,
                (false, (false, false)) => {
                    return Err(NodeError::param(
                        &format!("magnets.{i}"),
                        "give the magnet a `moment` (A·m²), or `pole_charge` (Wb) and `pole_vector` (m)",
                    ));
                }
                (true, _) => {
                    return Err(NodeError::param(
                        &format!("magnets.{i}.moment"),
                        "give either `moment` or `pole_charge` with `pole_vector`, not both",
                    ));
                }
                (false, (q, _)) => {
                    let missing = if q { "pole_vector" } else { "pole_charge" };
                    return Err(NodeError::param(
                        &format!("magnets.{i}"),
                        format!("`pole_charge` and `pole_vector` go together: `{missing}` is missing"),
                    ));
                }
            };
            forms.push(form);
        }
        Ok(Box::new(DipoleMagnets {
            forms,
            label: ctx.node_id.clone(),
        }))
    });
    let info = NodeTypeInfo::new(
        "uniform_field",
        "A uniform field H0 (the field inside Helmholtz coils), keyframeable.",
    );
    let info = source_ports(
        info,
        "the field at each particle",
        "the source, as a uniform field",
    )
    .param(ParamSpec::vec3(
        "field",
        "A/m",
        [0.0, 0.0, 10e3],
        "the field H0",
    ))
    .param(ParamSpec::vec3(
        "center",
        "m",
        [0.0, 0.0, 0.0],
        "centre of the coils, for display",
    ));
    r.register_fn(info, |_p, _ctx| Ok(Box::new(UniformField)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn src(m: Vec3) -> FieldSource {
        FieldSource {
            kind: SourceKind::Dipole,
            label: "m".into(),
            position: Vec3::ZERO,
            moment: m,
            field: Vec3::ZERO,
            length: 0.0,
            radius: 0.0,
        }
    }

    #[test]
    fn dipole_field_on_axis_is_m_over_2_pi_r3_and_on_equator_minus_m_over_4_pi_r3() {
        let m = 2.5f64;
        let s = [src(Vec3::new(0.0, 0.0, m as f32))];
        for r in [0.01f64, 0.05, 0.2] {
            let pts = [Vec3::new(0.0, 0.0, r as f32), Vec3::new(r as f32, 0.0, 0.0)];
            let h = field_of_dipoles(&s, &pts, 1e-3);
            let axis = m / (2.0 * PI * r.powi(3));
            let equator = -m / (4.0 * PI * r.powi(3));
            assert!(
                (h[0].z as f64 / axis - 1.0).abs() < 1e-5,
                "axis r={r}: {} vs {axis}",
                h[0].z
            );
            assert!(
                (h[1].z as f64 / equator - 1.0).abs() < 1e-5,
                "equator r={r}: {} vs {equator}",
                h[1].z
            );
            assert!(h[0].x.abs() < 1e-6 * h[0].z.abs() && h[1].x.abs() < 1e-6 * h[1].z.abs());
        }
    }

    #[test]
    fn magnet_exactly_on_a_particle_gives_finite_field() {
        let s = [src(Vec3::new(0.0, 0.0, 1.0))];
        let h = field_of_dipoles(&s, &[Vec3::ZERO, Vec3::new(0.0, 0.0, 1e-7)], 1e-3);
        assert!(h.iter().all(|v| v.is_finite()), "{h:?}");
    }

    #[test]
    fn pole_form_converts_with_mu0_and_keyframes_move_the_magnet() {
        let yaml = "clock: {dt: 0.5, steps: 3}
nodes:
  - {id: p, type: lattice, params: {shape: box, min: [0, 0, 0], max: [0.01, 0.01, 0.01], spacing: 0.005}}
  - id: a
    type: dipole_magnets
    params:
      magnets:
        - {position: {keys: [[0, [0, 0, -0.1]], [1, [0, 0, -0.05]]]}, moment: [0, 0, 2.0]}
    inputs: {particles: p/particles}
  - id: b
    type: dipole_magnets
    params:
      magnets:
        - {position: [0, 0, -0.05], pole_charge: 2.513274e-7, pole_vector: [0, 0, 10.0]}
    inputs: {particles: p/particles}
";
        // After 3 steps t = 1 s: magnet a has reached z = -0.05 m.
        let out = crate::testutil::run_graph(yaml, 3).unwrap();
        let (a, b) = (
            crate::testutil::field(&out, "a/h0"),
            crate::testutil::field(&out, "b/h0"),
        );
        // q_m d / mu0 = 2.513274e-7 * 10 / 1.2566e-6 = 2.0 A m^2.
        for (x, y) in a.values.iter().zip(&b.values) {
            assert!((*x - *y).length() < 1e-5 * x.length(), "{x} {y}");
        }
        let m = out["a/magnets"].as_magnets().unwrap();
        assert_eq!(m.sources[0].position, Vec3::new(0.0, 0.0, -0.05));
    }

    #[test]
    fn magnet_without_moment_is_refused_naming_the_magnet() {
        let yaml = "clock: {dt: 0.5, steps: 1}
nodes:
  - {id: p, type: lattice}
  - {id: a, type: dipole_magnets, params: {magnets: [{position: [0, 0, 0], pole_charge: 1.0}]}, inputs: {particles: p/particles}}
";
        let e = crate::testutil::run_graph(yaml, 1).unwrap_err();
        assert!(
            e.contains("pole_vector") && e.contains("test.yaml:4"),
            "{e}"
        );
    }
}
