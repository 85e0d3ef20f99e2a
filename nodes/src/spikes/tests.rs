//! Scene tests of the spikes node: flat layers in analytic fields.

use std::sync::Arc;

use ferroflow_engine::params::validate_params;
use ferroflow_engine::prelude::*;
use glam::{DVec3, Vec3};

use super::fluid::FluidParams;
use super::scene::{self, Scene};
use super::*;

/// Settings from the node's defaults plus `yaml` overrides.
fn settings(yaml: &str) -> SpikeSettings {
    settings_from_yaml(yaml).unwrap()
}

/// The scene's streams as the synthesis reads them (particles at rest).
fn inputs(sc: &Scene) -> SpikeInputs<'_> {
    SpikeInputs {
        mesh: &sc.mesh,
        positions: &sc.particles.positions,
        spacing: sc.particles.spacing,
        h: &sc.h.values,
        m: &sc.m.values,
        magnets: &sc.magnets,
        velocities: &[],
    }
}

fn run(sc: &Scene, s: &SpikeSettings) -> (Mesh, SpikeReport) {
    synthesize(&inputs(sc), s)
}

const MIN: Vec3 = Vec3::new(0.0, 0.0, 0.0);
const MAX: Vec3 = Vec3::new(0.08, 0.08, 0.008);
const SPACING: f32 = 0.002;

fn hc() -> f32 {
    FluidParams::OIL_BASED.critical_field() as f32
}

/// Height of each output vertex above the top of the layer, for the top face
/// (vertices whose x, y are inside the layer by `margin`).
fn top_heights(out: &Mesh, margin: f32) -> Vec<(Vec3, f32)> {
    out.vertices
        .iter()
        .filter(|v| {
            v.z > MAX.z - 0.003
                && v.x > margin
                && v.x < MAX.x - margin
                && v.y > margin
                && v.y < MAX.y - margin
        })
        .map(|v| (*v, v.z - MAX.z))
        .collect()
}

#[test]
fn flat_layer_in_uniform_normal_field_puts_tips_on_a_hexagonal_lattice_at_the_predicted_spacing() {
    let h = 2.0 * hc();
    let sc = scene::uniform_field_scene(MIN, MAX, SPACING, SPACING, Vec3::new(0.0, 0.0, h), 0.8);
    let s = settings("");
    let (out, rep) = run(&sc, &s);
    assert_eq!(rep.lattices.len(), 1);
    let lat = &rep.lattices[0];
    // Eq. 15 with the default α: l = (4π/(√3 k_c)) H_c / |H|, 2λ_c/√3 ≈ 11.8 mm at onset.
    let predicted = 4.0 * std::f32::consts::PI / (3f32.sqrt() * 614.4) * hc() / h;
    assert!(
        (lat.step / predicted - 1.0).abs() < 0.01,
        "l {} vs {}",
        lat.step,
        predicted
    );
    assert!(
        (lat.origin.x - 0.04).abs() < 1e-4 && (lat.origin.y - 0.04).abs() < 1e-4,
        "origin {}",
        lat.origin
    );
    assert!(lat.tips.len() >= 37, "{} tips", lat.tips.len());
    let tips: Vec<Vec3> = lat.tips.values().copied().collect();
    for t in &tips {
        assert!((t.z - MAX.z).abs() < 1e-5, "tip off the surface: {t}");
        let mut d: Vec<(f32, Vec3)> = tips
            .iter()
            .filter(|o| *o != t)
            .map(|o| (o.distance(*t), *o - *t))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(
            (d[0].0 / lat.step - 1.0).abs() < 2e-3,
            "nearest tip {} vs l {}",
            d[0].0,
            lat.step
        );
        // Every neighbour at distance l lies at a multiple of 60° from +x.
        for (dist, v) in d.iter().take_while(|(dist, _)| *dist < 1.01 * lat.step) {
            let a = v.y.atan2(v.x).to_degrees().rem_euclid(60.0);
            assert!(a.min(60.0 - a) < 0.2, "neighbour at {dist} has angle {a}");
        }
    }
    // The interior tips have the full complement of six neighbours.
    let interior = tips
        .iter()
        .filter(|t| t.distance(lat.origin) < 2.5 * lat.step)
        .count();
    for t in tips
        .iter()
        .filter(|t| t.distance(lat.origin) < 2.5 * lat.step)
    {
        let n = tips
            .iter()
            .filter(|o| (o.distance(*t) / lat.step - 1.0).abs() < 2e-3)
            .count();
        assert_eq!(n, 6, "tip {t} has {n} neighbours");
    }
    assert!(interior >= 19);
    // The surface rises 3 C0 at the tips (Eq. 13) and the high points are the tips.
    let c0 = (s.beta * (0.8 * h / 0.8) as f64).min(s.max_amplitude) as f32;
    let heights = top_heights(&out, 0.01);
    let base = heights
        .iter()
        .map(|(_, z)| *z)
        .fold(f32::INFINITY, f32::min)
        + 1.5 * c0; // lowered level
    for (v, z) in &heights {
        if *z - base > 2.7 * c0 {
            let near = tips
                .iter()
                .map(|t| (t.truncate() - v.truncate()).length())
                .fold(f32::INFINITY, f32::min);
            assert!(
                near < 0.15 * lat.step,
                "high vertex {v} is {near} m from any tip"
            );
        }
    }
    for t in tips
        .iter()
        .filter(|t| t.distance(lat.origin) < 2.5 * lat.step)
    {
        let (_, z) = heights
            .iter()
            .min_by(|a, b| {
                (a.0.truncate() - t.truncate())
                    .length()
                    .total_cmp(&(b.0.truncate() - t.truncate()).length())
            })
            .unwrap();
        assert!(
            (z - base) > 2.8 * c0,
            "peak at {t} only {} C0",
            (z - base) / c0
        );
    }
    assert!(rep.vertices_added > 0);
    assert!(((rep.volume_after / rep.volume_before) - 1.0).abs() < 1e-3);
}

#[test]
fn no_spikes_at_all_below_the_critical_field() {
    let sc = scene::uniform_field_scene(
        MIN,
        MAX,
        SPACING,
        SPACING,
        Vec3::new(0.0, 0.0, 0.95 * hc()),
        0.8,
    );
    let (out, rep) = run(&sc, &settings(""));
    assert!(rep.lattices.is_empty() && rep.vertices_spiked == 0);
    assert_eq!(out.vertices, sc.mesh.vertices);
    assert_eq!(out.triangles, sc.mesh.triangles);
}

#[test]
fn no_spikes_where_magnetization_is_below_critical() {
    let h = 2.0 * hc();
    let mut sc =
        scene::uniform_field_scene(MIN, MAX, SPACING, SPACING, Vec3::new(0.0, 0.0, h), 0.8);
    let mc = FluidParams::OIL_BASED.critical_magnetization() as f32;
    // |M| = 2 M_c on the left half, 0.6 M_c on the right half.
    for (m, p) in sc.m.values.iter_mut().zip(&sc.particles.positions) {
        *m = Vec3::Z * if p.x < 0.04 { 2.0 * mc } else { 0.6 * mc };
    }
    let (out, rep) = run(&sc, &settings(""));
    assert!(rep.vertices_spiked > 0);
    let heights = top_heights(&out, 0.002);
    let right: Vec<f32> = heights
        .iter()
        .filter(|(v, _)| v.x > 0.04 + 2.0 * SPACING)
        .map(|(_, z)| *z)
        .collect();
    let left: Vec<f32> = heights
        .iter()
        .filter(|(v, _)| v.x < 0.04 - 2.0 * SPACING)
        .map(|(_, z)| *z)
        .collect();
    let spread = |z: &[f32]| {
        z.iter().fold(f32::MIN, |a, b| a.max(*b)) - z.iter().fold(f32::MAX, |a, b| a.min(*b))
    };
    assert!(
        !right.is_empty() && spread(&right) < 1e-6,
        "right half not flat: spread {}",
        spread(&right)
    );
    assert!(
        spread(&left) > 1e-3,
        "no spikes on the left: spread {}",
        spread(&left)
    );
    // Tips are grown only from tips inside the area: past its edge there is one layer at most.
    let lat = &rep.lattices[0];
    for t in lat.tips.values() {
        assert!(
            t.x < 0.04 + 1.5 * lat.step,
            "tip {t} deep in the sub-critical half (l = {})",
            lat.step
        );
    }
}

fn first_ring_spacing(rep: &SpikeReport) -> f32 {
    let lat = &rep.lattices[0];
    let ring: Vec<f32> = [(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)]
        .iter()
        .map(|k| lat.tips[k].distance(lat.origin))
        .collect();
    ring.iter().sum::<f32>() / ring.len() as f32
}

#[test]
fn tip_spacing_decreases_as_the_magnet_approaches() {
    let (min, max) = (Vec3::ZERO, Vec3::new(0.1, 0.1, 0.01));
    let s = settings("{vertices_per_spike: 1, min_tip_spacing: 0.001}");
    let mut spacing = Vec::new();
    for depth in [0.045f32, 0.035, 0.028] {
        let sc = scene::dipole_scene(
            min,
            max,
            0.0025,
            0.0025,
            &[(
                Vec3::new(0.05, 0.05, max.z - depth),
                Vec3::new(0.0, 0.0, 5.0),
            )],
            0.8,
        );
        let (_, rep) = run(&sc, &s);
        assert_eq!(rep.lattices.len(), 1, "depth {depth}");
        let lat = &rep.lattices[0];
        // Eq. 15: l = α/|H(x0)|, with x0 straight above the magnet.
        assert!((lat.origin.x - 0.05).abs() < 1e-4 && (lat.origin.y - 0.05).abs() < 1e-4);
        assert!((lat.step * lat.h0 / s.alpha as f32 - 1.0).abs() < 1e-4);
        let measured = first_ring_spacing(&rep);
        assert!(
            (measured / lat.step - 1.0).abs() < 0.02,
            "ring-1 tips {measured} vs l {}",
            lat.step
        );
        spacing.push(measured);
    }
    assert!(
        spacing[0] > spacing[1] && spacing[1] > spacing[2],
        "{spacing:?}"
    );
}

#[test]
fn enclosed_volume_is_unchanged_within_one_percent() {
    let (min, max) = (Vec3::ZERO, Vec3::new(0.1, 0.1, 0.01));
    let sc = scene::dipole_scene(
        min,
        max,
        0.0025,
        0.0025,
        &[(Vec3::new(0.05, 0.05, -0.02), Vec3::new(0.0, 0.0, 4.0))],
        0.8,
    );
    let (out, rep) = run(&sc, &settings("{beta: 2.0e-7, max_amplitude: 0.003}"));
    assert!(rep.vertices_spiked > 100);
    let v0 = volume::enclosed_volume(&sc.mesh.vertices, &sc.mesh.triangles, DVec3::ZERO);
    let v1 = volume::enclosed_volume(&out.vertices, &out.triangles, DVec3::ZERO);
    let change = v1 / v0 - 1.0;
    assert!(
        change.abs() < 0.01,
        "volume changed by {:.3} % (uncorrected {:.3} %)",
        100.0 * change,
        100.0 * (rep.volume_spiked / v0 - 1.0)
    );
    // Without the correction the spikes do change the volume (so the check can fail).
    let (raw, _) = run(
        &sc,
        &settings("{beta: 2.0e-7, max_amplitude: 0.003, preserve_volume: false}"),
    );
    let raw_change = volume::enclosed_volume(&raw.vertices, &raw.triangles, DVec3::ZERO) / v0 - 1.0;
    assert!(
        raw_change.abs() > 10.0 * change.abs(),
        "uncorrected {raw_change}, corrected {change}"
    );
}

#[test]
fn spikes_follow_the_field_line_up_to_the_lean_limit() {
    let n = Vec3::Z;
    let f = Vec3::new(0.3, 0.0, 1.0).normalize();
    assert_eq!(synth::lean_direction(Some(f), n, 0.7), f);
    assert_eq!(
        synth::lean_direction(Some(-f), n, 0.7),
        f,
        "field pointing into the fluid still gives an outward spike"
    );
    let flat = synth::lean_direction(Some(Vec3::new(1.0, 0.0, 0.1)), n, 0.7);
    assert!(
        (flat.dot(n).acos() - 0.7).abs() < 1e-5
            && flat.x > 0.0
            && (flat.length() - 1.0).abs() < 1e-6
    );
    assert_eq!(synth::lean_direction(None, n, 0.7), n);
}

/// Mean sideways lean d.x / d.z of the spiked top vertices with x in [x0, x1].
fn mean_lean(before: &Mesh, after: &Mesh, top: f32, x0: f32, x1: f32) -> f32 {
    let (mut sum, mut n) = (0.0f32, 0);
    for (a, b) in before.vertices.iter().zip(&after.vertices) {
        let d = *b - *a;
        if a.z > top - 1e-6 && (x0..x1).contains(&a.x) && d.z > 1e-4 {
            sum += d.x / d.z;
            n += 1;
        }
    }
    assert!(n > 10, "only {n} spiked vertices in [{x0}, {x1}]");
    sum / n as f32
}

#[test]
fn two_magnets_each_map_a_pattern_and_spikes_lean_with_the_combined_field() {
    let (min, max) = (Vec3::ZERO, Vec3::new(0.12, 0.06, 0.01));
    let a = (Vec3::new(0.03, 0.03, -0.02), Vec3::new(0.0, 0.0, 3.0));
    let b = (Vec3::new(0.09, 0.03, -0.02), Vec3::new(0.0, 0.0, 3.0));
    let s = settings("{vertices_per_spike: 4}");
    let both = scene::dipole_scene(min, max, 0.0025, 0.0025, &[a, b], 0.8);
    let (out, rep) = run(&both, &s);
    assert_eq!(rep.lattices.len(), 2);
    assert!(
        (rep.lattices[0].origin.x - 0.03).abs() < 1e-3
            && (rep.lattices[1].origin.x - 0.09).abs() < 1e-3
    );
    // Above one magnet the spikes lean outward along its field lines; on the
    // side facing the other magnet, that magnet's field pulls them back upright.
    let alone = scene::dipole_scene(min, max, 0.0025, 0.0025, &[a], 0.8);
    let (out_alone, _) = run(&alone, &s);
    let lean_alone = mean_lean(&alone.mesh, &out_alone, max.z, 0.04, 0.05);
    let lean_both = mean_lean(&both.mesh, &out, max.z, 0.04, 0.05);
    assert!(lean_alone > 0.2, "single magnet: lean {lean_alone}");
    assert!(
        lean_both < 0.8 * lean_alone,
        "with the second magnet: lean {lean_both} vs alone {lean_alone}"
    );
    // On the far side of magnet A they lean outward (−x) either way.
    let far_alone = mean_lean(&alone.mesh, &out_alone, max.z, 0.01, 0.02);
    let far_both = mean_lean(&both.mesh, &out, max.z, 0.01, 0.02);
    assert!(
        far_alone < -0.2 && far_both < -0.2,
        "far side {far_both} vs {far_alone}"
    );
}

#[test]
fn node_reports_misaligned_fields_as_an_input_error() {
    let r = crate::registry();
    let f = r.get("spikes").unwrap();
    let params = validate_params(
        &f.info().params,
        &serde_yaml::Value::Mapping(Default::default()),
    )
    .unwrap();
    let bctx = BuildContext {
        node_id: "s".into(),
        dt: 0.01,
        steps: 1,
        seed: 0,
        out_dir: None,
        graph_dir: ".".into(),
    };
    let mut node = f.build(&params, &bctx).unwrap();
    let sc =
        scene::uniform_field_scene(MIN, MAX, 0.004, 0.004, Vec3::new(0.0, 0.0, 2.0 * hc()), 0.8);
    let mut m = sc.m.clone();
    m.values.pop();
    let inputs: Vec<Vec<Arc<Stream>>> = vec![
        vec![Arc::new(sc.mesh.clone().into())],
        vec![Arc::new(sc.particles.clone().into())],
        vec![Arc::new(sc.h.clone().into())],
        vec![Arc::new(m.into())],
        vec![Arc::new(sc.magnets.clone().into())],
    ];
    let mut outputs = Vec::new();
    let mut ctx = ProcessContext::manual(f.info(), &params, &inputs, &mut outputs, 0, 0.01);
    let err = node.process(&mut ctx).unwrap_err().to_string();
    assert!(
        err.contains("input `m`") && err.contains("index-aligned"),
        "{err}"
    );
    // With aligned fields it emits a spiked mesh and its metrics.
    let inputs: Vec<Vec<Arc<Stream>>> = vec![
        vec![Arc::new(sc.mesh.clone().into())],
        vec![Arc::new(sc.particles.clone().into())],
        vec![Arc::new(sc.h.clone().into())],
        vec![Arc::new(sc.m.clone().into())],
        vec![Arc::new(sc.magnets.clone().into())],
    ];
    let mut outputs = Vec::new();
    let mut ctx = ProcessContext::manual(f.info(), &params, &inputs, &mut outputs, 0, 0.01);
    node.process(&mut ctx).unwrap();
    let metrics = outputs[1].as_ref().unwrap().as_metrics().unwrap().clone();
    assert!(metrics.get("tips").unwrap() > 6.0);
    assert!(
        (metrics.get("m_c").unwrap() - FluidParams::OIL_BASED.critical_magnetization()).abs()
            < 1e-9
    );
    assert!(metrics.get("volume_change").unwrap().abs() < 1e-3);
}

#[test]
fn general_pattern_refuses_terms_of_different_wavenumber() {
    let r = crate::registry();
    let f = r.get("spikes").unwrap();
    let v: serde_yaml::Value =
        serde_yaml::from_str("{pattern: general, modes: [{n1: 1, n2: 0}, {n1: 1, n2: 1}]}")
            .unwrap();
    let params = validate_params(&f.info().params, &v).unwrap();
    let bctx = BuildContext {
        node_id: "s".into(),
        dt: 0.01,
        steps: 1,
        seed: 0,
        out_dir: None,
        graph_dir: ".".into(),
    };
    let err = f
        .build(&params, &bctx)
        .err()
        .expect("must refuse")
        .to_string();
    assert!(err.contains("n1² + n2²"), "{err}");
}

#[test]
fn square_pattern_puts_tips_on_a_square_lattice_and_alpha_overrides_the_spacing() {
    let h = 2.0 * hc();
    let sc = scene::uniform_field_scene(MIN, MAX, SPACING, SPACING, Vec3::new(0.0, 0.0, h), 0.8);
    let (out, rep) = run(
        &sc,
        &settings("{pattern: square, alpha: 100.0, vertices_per_spike: 6}"),
    );
    let lat = &rep.lattices[0];
    assert!(
        (lat.step - 100.0 / h).abs() < 1e-6,
        "l {} vs α/|H| {}",
        lat.step,
        100.0 / h
    );
    let tips: Vec<Vec3> = lat.tips.values().copied().collect();
    for t in tips
        .iter()
        .filter(|t| t.distance(lat.origin) < 2.5 * lat.step)
    {
        let nb: Vec<Vec3> = tips
            .iter()
            .filter(|o| (o.distance(*t) / lat.step - 1.0).abs() < 2e-3)
            .map(|o| *o - *t)
            .collect();
        assert_eq!(nb.len(), 4, "tip {t}");
        for v in nb {
            let a = v.y.atan2(v.x).to_degrees().rem_euclid(90.0);
            assert!(a.min(90.0 - a) < 0.2, "angle {a}");
        }
    }
    assert!((rep.volume_after / rep.volume_before - 1.0).abs() < 1e-3);
    assert!(out.vertices.len() > sc.mesh.vertices.len());
}

#[test]
fn general_pattern_of_eq_12_runs_through_the_node() {
    let sc =
        scene::uniform_field_scene(MIN, MAX, 0.004, 0.004, Vec3::new(0.0, 0.0, 2.0 * hc()), 0.8);
    let s = settings(
        "{pattern: general, modes: [{n1: 1, n2: 0, c1: 0.0, c2: 1.0}, {n1: 0, n2: 1, c1: 1.0, c2: 0.0}], vertices_per_spike: 4}",
    );
    let (out, rep) = run(&sc, &s);
    assert!(rep.vertices_spiked > 0 && rep.tip_count() > 9);
    // The origin tip is the pattern's peak (2 C0 for sin kx + sin ky).
    let c0 = (s.beta * 2.0 * hc() as f64).min(s.max_amplitude) as f32;
    let top = out.vertices.iter().map(|v| v.z).fold(f32::MIN, f32::max) - MAX.z;
    assert!(
        top > 1.6 * c0 && top < 2.2 * c0,
        "highest point {} C0",
        top / c0
    );
}

#[test]
fn a_clockwise_mesh_gets_the_same_spikes() {
    let h = 2.0 * hc();
    let mut sc = scene::uniform_field_scene(MIN, MAX, 0.004, 0.004, Vec3::new(0.0, 0.0, h), 0.8);
    let s = settings("{vertices_per_spike: 4}");
    let (ccw, _) = run(&sc, &s);
    for t in &mut sc.mesh.triangles {
        t.swap(1, 2);
    }
    sc.mesh.normals.clear();
    let (cw, rep) = run(&sc, &s);
    assert!(rep.vertices_spiked > 0 && rep.volume_before < 0.0);
    let top = |m: &Mesh| m.vertices.iter().map(|v| v.z).fold(f32::MIN, f32::max);
    assert!(
        (top(&cw) - top(&ccw)).abs() < 1e-4,
        "{} vs {}",
        top(&cw),
        top(&ccw)
    );
    assert!(
        cw.normals
            .iter()
            .zip(&cw.vertices)
            .filter(|(_, v)| v.z > MAX.z + 1e-3)
            .all(|(n, _)| n.z > -0.5)
    );
}

#[test]
fn synthesis_is_deterministic() {
    let sc = scene::dipole_scene(
        Vec3::ZERO,
        Vec3::new(0.06, 0.06, 0.01),
        0.0025,
        0.0025,
        &[(Vec3::new(0.03, 0.03, -0.015), Vec3::new(0.0, 0.0, 2.0))],
        0.8,
    );
    let s = settings("{vertices_per_spike: 6}");
    let (a, ra) = run(&sc, &s);
    let (b, _) = run(&sc, &s);
    assert!(ra.vertices_spiked > 0);
    assert!(a == b, "two runs on the same frame differ");
}

/// Two heaps of fluid (the caps of two overlapping spheres on a floor),
/// reconstructed by the surface node, each over a magnet: field lines
/// converge onto each heap, so lattice lines traced over one heap and down
/// into the saddle land their tips on tips already placed.
fn two_heaps() -> Scene {
    let spacing = 0.001f32;
    let r = 0.012f64;
    let centres = [
        DVec3::new(-0.008, 0.0, -0.004),
        DVec3::new(0.008, 0.0, -0.004),
    ];
    let mut positions = Vec::new();
    let n = (0.03 / spacing as f64) as i32;
    for i in -n..=n {
        for j in -n..=n {
            for k in 0..=n {
                let p = DVec3::new(i as f64, j as f64, k as f64 + 0.5) * spacing as f64;
                if centres.iter().any(|c| (p - *c).length() <= r) {
                    positions.push(p.as_vec3());
                }
            }
        }
    }
    let particles = Particles {
        velocities: vec![Vec3::ZERO; positions.len()],
        positions,
        densities: Vec::new(),
        pressures: Vec::new(),
        spacing,
        mass: 1210.0 * spacing.powi(3),
    };
    let (mesh, _) =
        crate::surface::reconstruct(&particles, &crate::surface::SurfaceParams::default()).unwrap();
    let magnets = Magnets {
        sources: [-0.008f32, 0.008]
            .iter()
            .enumerate()
            .map(|(i, &x)| FieldSource {
                kind: SourceKind::Dipole,
                label: format!("magnet/{i}"),
                position: Vec3::new(x, 0.0, -0.018),
                moment: Vec3::new(0.0, 0.0, 1.5),
                field: Vec3::ZERO,
                length: 0.0,
                radius: 0.0,
            })
            .collect(),
    };
    scene::fields_from(particles, mesh, magnets, 0.8)
}

#[test]
fn grown_lattices_do_not_fold_over_themselves_on_heaps() {
    let sc = two_heaps();
    let (_, rep) = run(&sc, &settings(""));
    assert_eq!(rep.lattices.len(), 2);
    for lat in &rep.lattices {
        let on: Vec<Vec3> = lat
            .tips
            .iter()
            .filter(|(k, _)| !lat.virtual_tips.contains(k))
            .map(|(_, p)| *p)
            .collect();
        let mut closest = f32::INFINITY;
        for (a, p) in on.iter().enumerate() {
            for q in &on[a + 1..] {
                closest = closest.min(p.distance(*q));
            }
        }
        assert!(
            closest >= 0.5 * lat.step,
            "{} tips on the surface, two of them {closest} m apart at step l = {} m",
            on.len(),
            lat.step
        );
    }
}

/// Tracked tips under a steady uniform field (issue 21): after settling no
/// tip is born or dies between frames, ids persist, tips stand still within
/// 5 % of the spacing, heights approach C0 without a jump past the growth
/// rate, and the volume is kept.
#[test]
fn tracked_tips_settle_under_a_steady_field() {
    let h = 1.5 * hc();
    let sc = scene::uniform_field_scene(MIN, MAX, SPACING, SPACING, Vec3::new(0.0, 0.0, h), 0.8);
    let s = settings("{tracking: true}");
    let inputs = inputs(&sc);
    let dynamics = tips::Dynamics {
        relax_time: 0.26,
        growth_time: None,
        decay_time: 0.26,
        fusion: 0.5,
        birth: 0.7,
        registration: 1.0,
    };
    let mut tracker = tips::Tracker::default();
    let mut last: Vec<tips::Tip> = Vec::new();
    let mut last_height = 0.0f32;
    for k in 0..20 {
        let heights = synth::Heights::Tracked {
            tracker: &mut tracker,
            time: k as f64 / 30.0,
            dynamics,
            square: false,
        };
        let (out, report) = synth::synthesize_with(&inputs, &s, heights);
        let tips = &tracker.tips;
        assert!(!tips.is_empty(), "frame {k}: no tips");
        let max_h = tips.iter().map(|t| t.height).fold(0.0f32, f32::max);
        if k == 0 {
            assert_eq!(max_h, 0.0, "tips are born at height 0");
            assert_eq!(report.events.births, tips.len());
        } else {
            assert!(
                max_h >= last_height,
                "frame {k}: heights fell under a steady field"
            );
            let rate = tips::growth_rate(
                1.5 * s.m_c,
                s.m_c,
                s.fluid.delta_rho(),
                s.fluid.density,
                s.fluid.gravity,
                s.fluid.critical_wavenumber(),
                s.kinematic_viscosity,
            ) as f32;
            // Each tip: one frame of first-order growth toward its C0 (Eq. 14
            // with the caps) at most, h' − h ≤ (C0 − h)(1 − e^(−rate/30)).
            let step = 1.0 - (-rate / 30.0).exp();
            for a in tips {
                if let Some(b) = last.iter().find(|b| b.id == a.id) {
                    let c0 = (s.beta * h as f64)
                        .min(s.max_amplitude)
                        .min(s.amplitude_per_spacing * a.spacing as f64)
                        as f32;
                    let cap = (c0 - b.height) * step;
                    assert!(
                        a.height - b.height <= cap * 1.001 + 1e-9,
                        "frame {k}: tip {} {} → {} (at most {cap} more)",
                        a.id,
                        b.height,
                        a.height
                    );
                }
            }
        }
        if k >= 5 {
            let e = report.events;
            assert_eq!((e.births, e.deaths, e.merges), (0, 0, 0), "frame {k}");
            let ids: Vec<u64> = tips.iter().map(|t| t.id).collect();
            let before: Vec<u64> = last.iter().map(|t| t.id).collect();
            assert_eq!(ids, before, "frame {k}: ids changed");
            for (a, b) in tips.iter().zip(&last) {
                let jitter = a.position.distance(b.position) / a.spacing;
                assert!(jitter <= 0.05, "frame {k}: tip {} moved {jitter} l", a.id);
            }
            let dv = report.volume_after / report.volume_before - 1.0;
            assert!(dv.abs() <= 0.01, "frame {k}: volume change {dv}");
        }
        if k == 19 {
            // Settled: the spikes stand, close to C0 = β|H| (capped).
            assert!(report.vertices_spiked > 0);
            assert!(out.vertices.len() > sc.mesh.vertices.len());
        }
        last = tips.clone();
        last_height = max_h;
    }
}
