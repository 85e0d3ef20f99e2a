//! `coils`: circular current loops (electromagnets, Helmholtz and other coil
//! pairs) and their exact field at every particle.
//!
//! A loop of radius a carrying N turns of current I (the product NI in A,
//! SI) has, at axial distance z from its plane and radial distance ρ from its
//! axis (Simpson et al. 2001, "Simple analytic expressions for the magnetic
//! field of a circular current loop", NASA/TM; B = μ0 H):
//!
//! - α² = a² + r² − 2aρ, β² = a² + r² + 2aρ, r² = ρ² + z², m = 4aρ/β²,
//! - H_z = NI / (2π α² β) · [(a² − r²) E(m) + α² K(m)],
//! - H_ρ = NI z / (2π α² β ρ) · [(a² + r²) E(m) − α² K(m)],
//!
//! K and E the complete elliptic integrals of parameter m (crate `ellip`).
//! On the axis this is NI a² / (2 (a² + z²)^{3/2}); far away, the field of
//! a dipole of moment NI π a² along the axis. Unlike `uniform_field`, a
//! coil pair's field is uniform only near its centre: in the mid-plane of a
//! Helmholtz pair (spacing = radius a) it is within 0.6 % of the centre's out
//! to a/3 and falls off beyond (0.97 at a/2, 0.88 at 2a/3, 0.80 at 3a/4), as
//! over a real experiment's dish; a pair closer than that is strongest near
//! its windings instead.

use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::magnets::{emit_sources, particles_of, source_ports};

/// One coil's declaration inside the `coils` list.
fn coil_fields() -> Vec<ParamSpec> {
    vec![
        ParamSpec::vec3("center", "m", [0.0, 0.0, 0.0], "centre of the loop"),
        ParamSpec::vec3(
            "axis",
            "",
            [0.0, 0.0, 1.0],
            "normal of the loop's plane (any length but zero); the field at the centre points along it for a positive current",
        ),
        ParamSpec::float(
            "radius",
            "m",
            0.05,
            "radius a of the loop (of the winding's mean turn)",
        )
        .positive(),
        ParamSpec::float(
            "current",
            "A",
            1.0,
            "current I in each turn (negative: reversed)",
        ),
        ParamSpec::float(
            "turns",
            "",
            1.0,
            "number of turns N (the field scales with N I)",
        )
        .positive(),
    ]
}

/// H (A/m) at `x` of a circular loop centred at `c` with unit normal `n`,
/// radius `a` (m) and `ni` ampere-turns. Within 1e-9 a of the wire itself the
/// field is that at 1e-9 a (it diverges there).
pub fn loop_field(x: DVec3, c: DVec3, n: DVec3, a: f64, ni: f64) -> DVec3 {
    let r = x - c;
    let z = r.dot(n);
    let radial = r - z * n;
    let rho = radial.length();
    let r2 = rho * rho + z * z;
    let alpha2 = (a * a + r2 - 2.0 * a * rho).max((1e-9 * a).powi(2));
    let beta2 = a * a + r2 + 2.0 * a * rho;
    let beta = beta2.sqrt();
    // m = 1 − α²/β², written without the cancellation near the axis.
    let m = (4.0 * a * rho / beta2).min(1.0 - 1e-16);
    let (k, e) = ellip::ellipke(m).unwrap_or((f64::INFINITY, 1.0));
    let c0 = ni / (2.0 * std::f64::consts::PI * alpha2 * beta);
    let hz = c0 * ((a * a - r2) * e + alpha2 * k);
    // H_ρ vanishes on the axis (its bracket is O(ρ) there).
    let h_rho = if rho > 1e-12 * a {
        c0 * z / rho * ((a * a + r2) * e - alpha2 * k)
    } else {
        0.0
    };
    let along = if rho > 1e-12 * a {
        radial / rho
    } else {
        DVec3::ZERO
    };
    hz * n + h_rho * along
}

/// One coil at one time.
#[derive(Clone, Copy, Debug)]
struct Coil {
    center: DVec3,
    axis: DVec3,
    radius: f64,
    ampere_turns: f64,
}

struct Coils {
    label: String,
}

impl Coils {
    /// The coils at time `t`, or the error that names a zero axis.
    fn at(p: &ParamSet, t: f64) -> Result<Vec<Coil>, NodeError> {
        let mut out = Vec::new();
        for (i, item) in p.list("coils").iter().enumerate() {
            let c = item.as_struct().expect("validated struct");
            let axis = c.vec3_at("axis", t);
            let Some(axis) = axis.try_normalize() else {
                return Err(NodeError::param(
                    &format!("coils.{i}.axis"),
                    format!(
                        "coils.{i}.axis: the loop's normal is {axis} at t = {t} s: expected a non-zero vector"
                    ),
                ));
            };
            out.push(Coil {
                center: c.vec3_at("center", t),
                axis,
                radius: c.f64_at("radius", t),
                ampere_turns: c.f64_at("current", t) * c.f64_at("turns", t),
            });
        }
        Ok(out)
    }
}

impl Node for Coils {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let coils = Coils::at(ctx.params(), ctx.time)?;
        let particles = particles_of(ctx)?;
        let values: Vec<Vec3> = particles
            .positions
            .par_iter()
            .map(|x| {
                let x = x.as_dvec3();
                coils
                    .iter()
                    .map(|c| loop_field(x, c.center, c.axis, c.radius, c.ampere_turns))
                    .sum::<DVec3>()
                    .as_vec3()
            })
            .collect();
        let positions = particles.positions.clone();
        let sources = coils
            .iter()
            .enumerate()
            .map(|(i, c)| FieldSource {
                kind: SourceKind::Coil,
                label: format!("{}/{i}", self.label),
                position: c.center.as_vec3(),
                // The far field's dipole: N I π a² along the normal.
                moment: (c.axis * c.ampere_turns * std::f64::consts::PI * c.radius * c.radius)
                    .as_vec3(),
                field: Vec3::ZERO,
                length: 0.0,
                radius: c.radius as f32,
            })
            .collect();
        emit_sources(ctx, positions, values, sources);
        Ok(())
    }
}

/// Registers `coils`.
pub fn register(r: &mut Registry) {
    let info = NodeTypeInfo::new(
        "coils",
        "Circular current loops (electromagnets, coil pairs): the exact field of each loop from elliptic integrals; every value keyframeable.",
    );
    let info = source_ports(
        info,
        "the coils' field H at each particle",
        "the coils (centre, dipole-equivalent moment N I π a², radius)",
    )
    .param(ParamSpec::list(
        "coils",
        ParamType::Struct {
            fields: coil_fields(),
        },
        "the loops; their fields add",
    ));
    r.register_fn(info, |p, ctx| {
        // A zero normal given as a constant is refused with the graph's line;
        // one reached by keyframes later, when the step meets it.
        Coils::at(p, 0.0)?;
        Ok(Box::new(Coils {
            label: ctx.node_id.clone(),
        }))
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const A: f64 = 0.04;
    const NI: f64 = 1500.0;

    /// Biot–Savart by the midpoint rule over `n` straight pieces of the
    /// loop centred at the origin in the z = 0 plane (error ~ (2π/n)²).
    fn biot_savart(x: DVec3, a: f64, ni: f64, n: usize) -> DVec3 {
        let mut h = DVec3::ZERO;
        for k in 0..n {
            let (t0, t1) = (
                2.0 * PI * k as f64 / n as f64,
                2.0 * PI * (k + 1) as f64 / n as f64,
            );
            let p0 = DVec3::new(a * t0.cos(), a * t0.sin(), 0.0);
            let p1 = DVec3::new(a * t1.cos(), a * t1.sin(), 0.0);
            let dl = p1 - p0;
            let r = x - 0.5 * (p0 + p1);
            h += ni * dl.cross(r) / (4.0 * PI * r.length().powi(3));
        }
        h
    }

    fn rel(a: DVec3, b: DVec3) -> f64 {
        (a - b).length() / b.length()
    }

    #[test]
    fn on_the_axis_the_field_is_ni_a2_over_2_a2_plus_z2_to_the_3_2() {
        for z in [0.0, 0.01, -0.03, 0.2] {
            // Just off the axis the radial part, (ρ/2)·∂H_z/∂z, is ~1e-8 of H.
            for (rho, tol) in [(0.0, 1e-12), (1e-9, 1e-7)] {
                let x = DVec3::new(rho, 0.0, z);
                let h = loop_field(x, DVec3::ZERO, DVec3::Z, A, NI);
                let want = NI * A * A / (2.0 * (A * A + z * z).powf(1.5));
                assert!(
                    rel(h, DVec3::Z * want) < tol,
                    "z {z}, ρ {rho}: {h} vs {want}"
                );
            }
        }
    }

    #[test]
    fn off_the_axis_the_field_matches_biot_savart() {
        for x in [
            DVec3::new(0.02, 0.0, 0.0),
            DVec3::new(0.03, 0.01, 0.005),
            DVec3::new(-0.05, 0.02, -0.01),
            DVec3::new(0.001, -0.002, 0.03),
            DVec3::new(0.039, 0.0, 0.002),
        ] {
            let h = loop_field(x, DVec3::ZERO, DVec3::Z, A, NI);
            let want = biot_savart(x, A, NI, 20_000);
            assert!(rel(h, want) < 1e-6, "{x}: {h} vs Biot–Savart {want}");
        }
        // A tilted, displaced loop: the same field in its own frame.
        let (c, n) = (
            DVec3::new(0.01, -0.02, 0.03),
            DVec3::new(1.0, 1.0, 0.0).normalize(),
        );
        let (u, v) = n.any_orthonormal_pair();
        let local = DVec3::new(0.025, -0.01, 0.012);
        let x = c + local.x * u + local.y * v + local.z * n;
        let h = loop_field(x, c, n, A, NI);
        let hl = biot_savart(local, A, NI, 20_000);
        let want = hl.x * u + hl.y * v + hl.z * n;
        assert!(rel(h, want) < 1e-6, "tilted: {h} vs {want}");
    }

    #[test]
    fn far_away_the_loop_is_a_dipole_of_ni_pi_a2() {
        let m = NI * PI * A * A;
        for dir in [DVec3::Z, DVec3::X, DVec3::new(1.0, 2.0, 2.0).normalize()] {
            let r = 100.0 * A;
            let h = loop_field(dir * r, DVec3::ZERO, DVec3::Z, A, NI);
            let md = DVec3::Z * m;
            let dipole = (3.0 * md.dot(dir) * dir - md) / (4.0 * PI * r.powi(3));
            // The next term is relatively (a/r)² = 1e-4.
            assert!(rel(h, dipole) < 3e-4, "{dir}: {h} vs dipole {dipole}");
        }
    }

    #[test]
    fn a_helmholtz_pair_is_uniform_to_1e_4_within_a_tenth_of_its_radius() {
        let pair = |x: DVec3| {
            loop_field(x, DVec3::Z * (-A / 2.0), DVec3::Z, A, NI)
                + loop_field(x, DVec3::Z * (A / 2.0), DVec3::Z, A, NI)
        };
        let centre = pair(DVec3::ZERO);
        let want = (0.8f64).powf(1.5) * NI / A;
        assert!(rel(centre, DVec3::Z * want) < 1e-12, "{centre} vs {want}");
        // The deviation grows as (r/a)⁴ (144/125 (r/a)⁴ on the axis: 1.15e-4 at 0.1 a).
        for x in [DVec3::new(0.1 * A, 0.0, 0.0), DVec3::new(0.0, 0.0, 0.1 * A)] {
            let d = rel(pair(x), centre);
            assert!(d < 2e-4 && d > 1e-6, "{x}: deviation {d}");
        }
        // Towards the windings the mid-plane field falls off (0.88 at 2a/3).
        let rim = pair(DVec3::new(2.0 * A / 3.0, 0.0, 0.0)).z / centre.z;
        assert!(
            (0.87..0.89).contains(&rim),
            "at 2a/3 the field is {rim} of the centre's"
        );
    }

    #[test]
    fn the_node_emits_the_sum_of_its_loops_at_each_particle_with_keyframed_current() {
        let yaml = "clock: {dt: 0.5, steps: 2}
nodes:
  - {id: p, type: lattice}
  - id: c
    type: coils
    params:
      coils:
        - {center: [0, 0, -0.02], radius: 0.04, current: {keys: [[0.0, 0.0], [1.0, 200.0]]}, turns: 10}
        - {center: [0, 0, 0.02], radius: 0.04, axis: [0, 0, 2], current: 100.0, turns: 10}
    inputs: {particles: p/particles}
";
        let out = crate::testutil::run_graph(yaml, 2).unwrap();
        let h = crate::testutil::field(&out, "c/h0");
        assert!(!h.positions.is_empty());
        // Step 1 is t = 0.5 s: the first coil at 100 A, as the second.
        for (x, v) in h.positions.iter().zip(&h.values) {
            let x = x.as_dvec3();
            let want = loop_field(x, DVec3::Z * -0.02, DVec3::Z, 0.04, 1000.0)
                + loop_field(x, DVec3::Z * 0.02, DVec3::Z, 0.04, 1000.0);
            assert!(rel(v.as_dvec3(), want) < 1e-6, "{x}: {v} vs {want}");
        }
        let m = out["c/magnets"].as_magnets().expect("magnets");
        assert_eq!(m.sources.len(), 2);
        assert_eq!(m.sources[1].kind, SourceKind::Coil);
        let moment = 1000.0 * PI * 0.04 * 0.04;
        assert!((m.sources[1].moment.z as f64 - moment).abs() < 1e-6 * moment);
    }

    #[test]
    fn a_coil_without_a_normal_is_refused_naming_it() {
        let yaml = "clock: {dt: 0.5, steps: 1}
nodes:
  - {id: p, type: lattice}
  - {id: c, type: coils, params: {coils: [{radius: 0.04}, {radius: 0.04, axis: [0, 0, 0]}]}, inputs: {particles: p/particles}}
";
        let e = crate::testutil::run_graph(yaml, 1).unwrap_err();
        assert!(
            e.contains("coils.1.axis") && e.contains("non-zero") && e.contains("test.yaml:4"),
            "{e}"
        );
        // Keyframed into zero: refused at the step that reaches it.
        let yaml = "clock: {dt: 0.5, steps: 3}
nodes:
  - {id: p, type: lattice}
  - {id: c, type: coils, params: {coils: [{axis: {keys: [[0.0, [0, 0, 1]], [1.0, [0, 0, 0]]]}}]}, inputs: {particles: p/particles}}
";
        let e = crate::testutil::run_graph(yaml, 3).unwrap_err();
        assert!(e.contains("coils.0.axis") && e.contains("t = 1 s"), "{e}");
    }
}
