//! Physics checks of the magnetization solve against analytic magnetostatics.

use glam::Vec3;

use super::solve::{Law, langevin, mean};
use crate::testutil::{field, run_graph};

fn sphere_graph(extra: &str, field_z: f64) -> String {
    format!(
        "clock: {{dt: 0.001, steps: 1}}
nodes:
  - {{id: ball, type: lattice, params: {{shape: sphere, radius: 0.01, spacing: 0.001}}}}
  - {{id: coils, type: uniform_field, params: {{field: [0, 0, {field_z}]}}, inputs: {{particles: ball/particles}}}}
  - id: mag
    type: magnetization
    params: {{ {extra} }}
    inputs: {{particles: ball/particles, h0: [coils/h0]}}
"
    )
}

#[test]
fn sphere_magnetization_matches_analytic_for_chi_half_one_and_three() {
    let h0 = 1e4;
    for chi in [0.5, 1.0, 3.0] {
        for method in ["tree", "direct"] {
            let yaml = sphere_graph(&format!("susceptibility: {chi}, method: {method}"), h0);
            let out = run_graph(&yaml, 1).unwrap();
            let m = mean(&field(&out, "mag/m").values);
            let want = 3.0 * chi / (3.0 + chi) * h0;
            let err = m.z / want - 1.0;
            assert!(
                err.abs() < 0.03,
                "chi {chi} {method}: mean M {m} vs {want} ({err:+.4})"
            );
            assert!(m.x.abs() < 1e-3 * want && m.y.abs() < 1e-3 * want);
            // Inside, H = H0 − M/3 and M = χH.
            let h = mean(&field(&out, "mag/h").values);
            assert!(
                (h.z / (h0 - m.z / 3.0) - 1.0).abs() < 0.03,
                "chi {chi}: H {h}"
            );
            let metrics = out["mag/metrics"].as_metrics().unwrap();
            assert_eq!(metrics.get("converged"), Some(1.0), "{metrics:?}");
        }
    }
}

#[test]
fn langevin_sphere_satisfies_the_saturating_law_with_its_demagnetizing_field() {
    // Strong field: M close to Ms. Scalar reference: M = Ms L(3χ0 (H0 − M/3)/Ms).
    let (chi0, ms, h0) = (2.0, 20e3, 1e5);
    let yaml = sphere_graph(
        &format!("law: langevin, susceptibility: {chi0}, saturation: {ms}, tolerance: 1.0e-5"),
        h0,
    );
    let out = run_graph(&yaml, 1).unwrap();
    let m = mean(&field(&out, "mag/m").values).z;
    let mut want = 0.0;
    for _ in 0..200 {
        want = ms * langevin(3.0 * chi0 * (h0 - want / 3.0) / ms);
    }
    assert!(m < ms, "{m}");
    assert!((m / want - 1.0).abs() < 0.01, "{m} vs {want}");
    // Far below saturation the same node is linear with slope χ0.
    let out = run_graph(
        &sphere_graph(
            &format!("law: langevin, susceptibility: {chi0}, saturation: {ms}"),
            10.0,
        ),
        1,
    )
    .unwrap();
    let m = mean(&field(&out, "mag/m").values).z;
    let lin = 3.0 * chi0 / (3.0 + chi0) * 10.0;
    assert!((m / lin - 1.0).abs() < 0.03, "{m} vs {lin}");
    let _ = Law::Linear { chi: 1.0 };
}

/// `m2l_theta` widens the accurate tree's cell–cell expansions (fewer
/// per-block multipoles), the sphere's magnetization unchanged;
/// past 0.9 it is refused where it is written.
#[test]
fn m2l_theta_moves_the_trees_work_and_is_bounded() {
    let h0 = 1e4;
    let load = |extra: &str| {
        let out = run_graph(
            &sphere_graph(&format!("susceptibility: 1.0, theta: 0.25{extra}"), h0),
            1,
        )
        .unwrap();
        let metrics = out["mag/metrics"].as_metrics().unwrap().clone();
        let m = mean(&field(&out, "mag/m").values).z;
        (metrics, m)
    };
    let (by_default, m_default) = load("");
    let (wide, m_wide) = load(", m2l_theta: 0.6");
    let get = |m: &ferroflow_engine::prelude::Metrics, k: &str| m.get(k).unwrap();
    assert!(
        get(&wide, "multipoles_per_particle") < 0.9 * get(&by_default, "multipoles_per_particle"),
        "default {by_default:?}\nm2l_theta 0.6 {wide:?}"
    );
    assert!(
        (m_wide / m_default - 1.0).abs() < 1e-3,
        "mean M {m_wide} vs {m_default}"
    );
    let e = run_graph(&sphere_graph("m2l_theta: 0.95", h0), 1).unwrap_err();
    assert!(
        e.contains("m2l_theta") && e.contains("0.9") && e.contains("test.yaml:7"),
        "{e}"
    );
}

#[test]
fn negative_susceptibility_and_zero_volume_are_refused_before_the_first_step() {
    let e = run_graph(&sphere_graph("susceptibility: -1.0", 1e4), 1).unwrap_err();
    assert!(
        e.contains("susceptibility") && e.contains("> 0") && e.contains("test.yaml:7"),
        "{e}"
    );
    let e = run_graph(&sphere_graph("particle_volume: 0", 1e4), 1).unwrap_err();
    assert!(e.contains("particle_volume") && e.contains("> 0"), "{e}");
}

#[test]
fn magnet_exactly_on_a_particle_gives_finite_h_m_and_force() {
    // The lattice has a particle at the origin; the magnet sits on it.
    let yaml = "clock: {dt: 0.001, steps: 2}
nodes:
  - {id: box, type: lattice, params: {shape: box, min: [-0.0045, -0.0045, -0.0045], max: [0.0045, 0.0045, 0.0045], spacing: 0.001}}
  - {id: magnet, type: dipole_magnets, params: {magnets: [{position: [0, 0, 0], moment: [0, 0, 1.0]}]}, inputs: {particles: box/particles}}
  - {id: mag, type: magnetization, params: {susceptibility: 3.0}, inputs: {particles: box/particles, h0: [magnet/h0]}}
  - {id: force, type: magnetic_force, inputs: {particles: box/particles, h: mag/h, m: mag/m}}
";
    // The engine stops with an error on any NaN or infinity, so success means finite.
    let out = run_graph(yaml, 2).unwrap();
    let f = field(&out, "force/force");
    assert!(f.values.iter().all(|v| v.is_finite()));
    let m = field(&out, "mag/m");
    assert!(m.values.iter().all(|v| v.is_finite() && v.length() < 1e12));
}

#[test]
fn blob_below_a_magnet_is_pulled_toward_it() {
    let magnet = Vec3::new(0.0, 0.0, 0.03);
    let yaml = format!(
        "clock: {{dt: 0.001, steps: 1}}
nodes:
  - {{id: blob, type: lattice, params: {{shape: sphere, radius: 0.008, spacing: 0.001}}}}
  - {{id: magnet, type: dipole_magnets, params: {{magnets: [{{position: [0, 0, {}], moment: [0, 0, 1.0]}}]}}, inputs: {{particles: blob/particles}}}}
  - {{id: mag, type: magnetization, params: {{susceptibility: 1.0}}, inputs: {{particles: blob/particles, h0: [magnet/h0]}}}}
  - {{id: force, type: magnetic_force, inputs: {{particles: blob/particles, h: mag/h, m: mag/m}}}}
",
        magnet.z
    );
    let out = run_graph(&yaml, 1).unwrap();
    let f = field(&out, "force/force");
    let total: Vec3 = f.values.iter().copied().sum();
    let toward = magnet.normalize();
    assert!(
        total.dot(toward) > 0.99 * total.length(),
        "net force {total}"
    );
    let pulled = f
        .positions
        .iter()
        .zip(&f.values)
        .filter(|(x, v)| v.dot(magnet - **x) > 0.0)
        .count();
    assert!(
        pulled as f64 > 0.95 * f.values.len() as f64,
        "{pulled} of {}",
        f.values.len()
    );
    // Magnitude: for the linear fluid f ≈ μ0 χ ∇(H²/2); check the centre within 20 %.
    let x0 = Vec3::ZERO;
    let i0 = f
        .positions
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.distance(x0).total_cmp(&b.1.distance(x0)))
        .unwrap()
        .0;
    let h = field(&out, "mag/h").values[i0];
    let m = field(&out, "mag/m").values[i0];
    // On the axis of a dipole |H| ∝ z⁻³, so ∂|H|/∂z = 3|H|/d with d the distance to the magnet.
    let d = (magnet - f.positions[i0]).length();
    let want = crate::magnets::MU0 as f32 * m.length() * 3.0 * h.length() / d;
    assert!(
        (f.values[i0].z / want - 1.0).abs() < 0.2,
        "{} vs {want}",
        f.values[i0].z
    );
}

/// Stand-in for the coupled SPH run (which lives with the `sph` node): a thin
/// layer with a magnet below, moved by the Kelvin force alone (explicit Euler,
/// no pressure) for a few steps, re-solving the magnetization each step.
#[test]
fn layer_above_a_magnet_moves_toward_it_in_a_short_run() {
    use super::solve::{Preconditioner, SolveSettings, solve};
    use super::{DipoleSum, Method};
    use crate::force::{ForceSettings, kelvin_force};
    use crate::lattice::Shape;
    use crate::magnets::field_of_dipoles;
    use glam::DVec3;

    let s = 0.001;
    let mut pos = Shape::Box {
        min: DVec3::new(-0.012, -0.012, 0.0),
        max: DVec3::new(0.012, 0.012, 0.004),
    }
    .fill(s);
    let n = pos.len();
    let rho = 1200.0f32;
    let magnet = ferroflow_engine::stream::FieldSource {
        kind: ferroflow_engine::stream::SourceKind::Dipole,
        label: "m".into(),
        position: Vec3::new(0.0, 0.0, -0.03),
        moment: Vec3::new(0.0, 0.0, 1.0),
        field: Vec3::ZERO,
        length: 0.0,
        radius: 0.0,
    };
    let law = Law::Langevin {
        chi0: 1.5,
        ms: 30e3,
    };
    let settings = SolveSettings {
        tolerance: 1e-3,
        max_iterations: 100,
        volume: s * s * s,
    };
    let mut vel = vec![Vec3::ZERO; n];
    let mut m = vec![Vec3::ZERO; n];
    let dt = 1e-3f32;
    let start = mean(&pos);
    for _ in 0..5 {
        let h0 = field_of_dipoles(std::slice::from_ref(&magnet), &pos, 1e-3);
        let mut sum = DipoleSum::new(
            &pos,
            1.5e-3,
            Method::Tree {
                theta: 0.18,
                leaf_size: 16,
            },
        );
        let mut h: Vec<Vec3> = h0.iter().zip(&m).map(|(a, b)| *a - *b / 3.0).collect();
        let rep = solve(
            &mut sum,
            None,
            law,
            &h0,
            &mut m,
            &mut h,
            &settings,
            Preconditioner::block_jacobi(),
        );
        assert!(rep.converged, "{rep:?}");
        let f = kelvin_force(
            &pos,
            &vec![(s * s * s) as f32; n],
            &h,
            &m,
            &ForceSettings {
                radius: 2.0 * s,
                correct: true,
            },
        );
        for i in 0..n {
            vel[i] += f[i] / rho * dt;
            pos[i] += vel[i] * dt;
        }
    }
    let moved = mean(&pos) - start;
    // Toward the magnet: down, and not sideways (the set-up is symmetric).
    assert!(moved.z < -1e-7, "centre of mass moved {moved}");
    assert!(
        moved.x.abs() < 0.05 * moved.z.abs() && moved.y.abs() < 0.05 * moved.z.abs(),
        "{moved}"
    );
    // Particles right above the magnet move most.
    let i0 = (0..n)
        .min_by(|&a, &b| {
            pos[a]
                .truncate()
                .length()
                .total_cmp(&pos[b].truncate().length())
        })
        .unwrap();
    assert!(vel[i0].z < 0.0);
}

#[test]
fn fields_of_several_sources_add() {
    // Two coils of 4 and 6 kA/m act like one of 10 kA/m.
    let one = run_graph(&sphere_graph("susceptibility: 1.0", 1e4), 1).unwrap();
    let yaml = sphere_graph("susceptibility: 1.0", 4e3)
        .replace("h0: [coils/h0]", "h0: [coils/h0, more/h0]")
        + "  - {id: more, type: uniform_field, params: {field: [0, 0, 6000]}, inputs: {particles: ball/particles}}\n";
    let two = run_graph(&yaml, 1).unwrap();
    let (a, b) = (
        mean(&field(&one, "mag/m").values),
        mean(&field(&two, "mag/m").values),
    );
    assert!((a - b).length() < 1e-3 * a.length(), "{a} {b}");
}

#[test]
fn solve_converges_on_a_disordered_compressed_layer_with_high_susceptibility() {
    // SPH particles are not on a lattice: jitter a layer by up to ±0.35 spacing
    // (some pairs come within 0.3 spacing) and solve with χ = 5.
    use super::solve::{Preconditioner, SolveSettings, solve};
    use super::{DipoleSum, Method};
    use crate::lattice::Shape;
    use glam::DVec3;
    let s = 0.001f32;
    let mut seed = 12345u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    };
    let pos: Vec<Vec3> = Shape::Box {
        min: DVec3::new(0.0, 0.0, 0.0),
        max: DVec3::new(0.03, 0.03, 0.003),
    }
    .fill(s as f64)
    .into_iter()
    .map(|p| p + Vec3::new(rnd(), rnd(), rnd()) * 0.7 * s)
    .collect();
    let n = pos.len();
    let h0 = vec![Vec3::new(0.0, 0.0, 1e4); n];
    for method in [
        Method::Direct,
        Method::Tree {
            theta: 0.18,
            leaf_size: 16,
        },
    ] {
        let mut sum = DipoleSum::new(&pos, 1.5 * s, method);
        let mut m = vec![Vec3::ZERO; n];
        let mut h = h0.clone();
        let settings = SolveSettings {
            tolerance: 1e-4,
            max_iterations: 300,
            volume: (s * s * s) as f64,
        };
        let rep = solve(
            &mut sum,
            None,
            Law::Linear { chi: 5.0 },
            &h0,
            &mut m,
            &mut h,
            &settings,
            Preconditioner::block_jacobi(),
        );
        assert!(rep.converged, "{method:?}: {rep:?}");
        // A thin layer magnetized across: demagnetizing factor ~1 in the middle,
        // M ≈ χH0/(1 + χ) = 8.3 kA/m; less than 1 near the edges (more M).
        let mz = mean(&m).z;
        assert!(mz > 0.9 * 8333.0 && mz < 1.6 * 8333.0, "{mz}");
        assert!(m.iter().all(|v| v.is_finite()));
        // The near-field preconditioner (pairs within 2 spacings, 2 Jacobi
        // sweeps): the same M to within the tolerances, in fewer products.
        let mut near = super::near::NearOperator::build(&pos, 1.5 * s, s * s * s, 2.0 * s);
        let mut m2 = vec![Vec3::ZERO; n];
        let rep2 = solve(
            &mut sum,
            None,
            Law::Linear { chi: 5.0 },
            &h0,
            &mut m2,
            &mut h,
            &settings,
            Preconditioner {
                near: Some(&mut near),
                sweeps: 2,
            },
        );
        assert!(rep2.converged, "{method:?} near: {rep2:?}");
        let diff = (m
            .iter()
            .zip(&m2)
            .map(|(a, b)| (*a - *b).length_squared() as f64)
            .sum::<f64>()
            / m.iter().map(|a| a.length_squared() as f64).sum::<f64>())
        .sqrt();
        assert!(
            diff < 5e-4,
            "{method:?}: near-preconditioned M differs by {diff:e}"
        );
        // (Measured: 9 CG products against 13 with block Jacobi alone.)
        assert!(
            (rep2.evaluations - 1) * 4 <= (rep.evaluations - 1) * 3,
            "{method:?}: {} evaluations with the near preconditioner, {} without",
            rep2.evaluations,
            rep.evaluations
        );
    }
}
