//! Behaviour tests of the sph node. The physics ones are meant for release
//! builds (`cargo test --release`); each runs in a few seconds there.

use std::sync::Arc;

use ferroflow_engine::params::validate_params;
use glam::{DVec3, Vec3};

use super::*;

fn params(yaml: &str) -> ParamSet {
    let v: serde_yaml::Value = serde_yaml::from_str(yaml).unwrap();
    validate_params(&info().params, &v).unwrap_or_else(|e| panic!("{e:?}"))
}

fn build_err(yaml: &str) -> String {
    match SphNode::build(&params(yaml)) {
        Ok(_) => panic!("expected an error for {yaml}"),
        Err(e) => match &e {
            NodeError::Param { path, message } => format!("{path:?}: {message}"),
            _ => e.to_string(),
        },
    }
}

/// Runs `steps` engine steps of a node, returning the last particles and every metrics.
fn run(node: &mut SphNode, p: &ParamSet, steps: u64, dt: f64) -> (Particles, Vec<Metrics>) {
    let info = info();
    // Inputs: particles, force, magnetization.
    let inputs: Vec<Vec<Arc<Stream>>> = vec![vec![], vec![], vec![]];
    let mut metrics = vec![];
    let mut last = None;
    for step in 0..steps {
        let mut outputs = vec![];
        let mut ctx = ProcessContext::manual(&info, p, &inputs, &mut outputs, step, dt);
        node.process(&mut ctx).unwrap();
        let parts = outputs[0].take().unwrap();
        let m = outputs[1].take().unwrap();
        metrics.push(m.as_metrics().unwrap().clone());
        last = Some(parts);
    }
    (last.unwrap().as_particles().unwrap().clone(), metrics)
}

fn metric_max(m: &[Metrics], name: &str) -> f64 {
    m.iter()
        .map(|x| x.get(name).unwrap())
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Volume of the fluid as Σ m / max(ρ_i, ρ0): free-surface particles
/// (kernel deficiency) count at their rest volume, compressed ones less.
fn fluid_volume(p: &Particles, rho0: f32) -> f64 {
    p.densities
        .iter()
        .map(|&r| (p.mass / r.max(rho0)) as f64)
        .sum()
}

#[test]
fn rest_column_is_hydrostatic() {
    rest_column("", 0.25, 0.06);
}

/// Walls at half the fluid's spacing (8 × the boundary particles, each of
/// an eighth of the volume, standing back by `wall_gap`) carry the same
/// column. Their smooth face damps the settling packing's numerical motion
/// less than the lattice's corrugation: rms 0.09–0.10 m/s over 0.2–3 s
/// against 0.04–0.09 m/s (measured 2026-12-21), hence the wider limits.
#[test]
fn rest_column_is_hydrostatic_on_finer_walls() {
    rest_column("boundary_spacing: 0.025\n", 0.5, 0.15);
}

/// A column 0.8 m deep at 5 cm spacing, settled for 0.9 s, then tested
/// against hydrostatics; `vmax_limit` and `vrms_limit` (m/s) bound the
/// motion left after settling.
fn rest_column(extra: &str, vmax_limit: f64, vrms_limit: f64) {
    // Starting from a cubic lattice, the particles settle into a denser
    // packing; XSPH damps that numerical motion (water's ν does not, at 5 cm).
    let p = params(&format!(
        "xsph: 0.1\nspacing: 0.05\nsupport_radius: 0.1\nsurface_tension: 0\n\
         container: {{kind: box, min: [0, 0, 0], max: [0.4, 0.4, 1.2]}}\n\
         fluid: {{shape: box, min: [0, 0, 0], max: [0.4, 0.4, 0.8]}}\n{extra}"
    ));
    let mut node = SphNode::build(&p).unwrap();
    let (_, mut m) = run(&mut node, &p, 450, 0.002);
    // The lattice starts at rest density, walls included: its first step
    // compresses nothing (walls at half the spacing flush with the surface
    // gave 6 % at the floor, and the column blew up to 146 m/s).
    let first = m[0].get("density_error_max").unwrap();
    assert!(first < 0.005, "first step's max density error {first}");
    let peak = metric_max(&m, "max_velocity");
    eprintln!("column: first step's max density error {first}, peak velocity {peak} m/s");
    // Free fall over the column's height would reach √(2gH) = 4 m/s.
    assert!(peak < 2.0, "peak velocity while settling {peak} m/s");
    // The last 0.1 s in ten snapshots: the pressure–depth fit below is of
    // their mean, so it tests the state the column rests in, not the jitter
    // of one instant (a single snapshot's correlation moved from 0.95 to
    // 0.89 with nothing but the kernel sums' rounding changed).
    let mut snaps = vec![];
    for _ in 0..10 {
        let (s, ms) = run(&mut node, &p, 5, 0.002);
        m.extend(ms);
        snaps.push(s);
    }
    let parts = snaps.last().unwrap();
    let last = m.last().unwrap();
    let err = last.get("density_error_mean").unwrap();
    assert!(err < 0.005, "mean density error {err}");
    let vmax = last.get("max_velocity").unwrap();
    let vrms = (2.0 * last.get("kinetic_energy").unwrap()
        / (parts.mass as f64 * parts.len() as f64))
        .sqrt();
    eprintln!("column: density error {err}, max velocity {vmax} m/s, rms {vrms} m/s");
    assert!(vmax < vmax_limit, "max velocity after settling {vmax} m/s");
    assert!(vrms < vrms_limit, "rms velocity after settling {vrms} m/s");
    assert_eq!(metric_max(&m, "outside"), 0.0);
    // Pressure against depth below the free surface, fitted by least squares.
    // Per particle (the output keeps their order): mean height and pressure.
    let k = snaps.len() as f64;
    let mean = |f: &dyn Fn(&Particles, usize) -> f64| -> Vec<f64> {
        (0..parts.len())
            .map(|i| snaps.iter().map(|s| f(s, i)).sum::<f64>() / k)
            .collect()
    };
    let z = mean(&|s, i| s.positions[i].z as f64);
    let pressure = mean(&|s, i| s.pressures[i] as f64);
    let top = z.iter().copied().fold(f64::MIN, f64::max) + 0.025;
    let pts: Vec<(f64, f64)> = z
        .iter()
        .zip(&pressure)
        .filter(|(z, _)| top - **z > 0.1)
        .map(|(z, p)| (top - z, *p))
        .collect();
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my).powi(2)).sum();
    let slope = sxy / sxx;
    let r = sxy / (sxx * syy).sqrt();
    let want = WATER.density * 9.81;
    eprintln!("column: dp/ddepth {slope} Pa/m (ρg {want}), correlation {r}");
    // The weight is carried (the column is at rest) by a pressure that is
    // linear in depth; its slope comes out steeper than ρg because the SPH
    // gradient of the settled packing at h = 2 spacings is weaker than the
    // continuum's (known: about 1.2–1.35 ρg here).
    assert!(
        slope > 0.95 * want && slope < 1.45 * want,
        "dp/ddepth = {slope:.0} Pa/m, ρg = {want:.0}"
    );
    assert!(r > 0.97, "pressure is not linear in depth: correlation {r}");
}

#[test]
fn dam_break_keeps_volume_inside_the_box() {
    let p = params(
        "spacing: 0.05\nsupport_radius: 0.1\n\
         container: {kind: box, min: [0, 0, 0], max: [1.0, 0.4, 1.0]}\n\
         fluid: {shape: box, min: [0, 0, 0], max: [0.4, 0.4, 0.8]}\n",
    );
    let mut node = SphNode::build(&p).unwrap();
    let (first, _) = run(&mut node, &p, 1, 0.002);
    let (parts, m) = run(&mut node, &p, 499, 0.002);
    let rho0 = WATER.density as f32;
    let (v0, v1) = (fluid_volume(&first, rho0), fluid_volume(&parts, rho0));
    assert!((v1 / v0 - 1.0).abs() < 0.01, "volume {v0} -> {v1} m³");
    assert_eq!(metric_max(&m, "outside"), 0.0);
    let c = node.container;
    assert!(
        parts
            .positions
            .iter()
            .all(|x| x.is_finite() && c.contains(*x))
    );
    assert!(parts.velocities.iter().all(|v| v.is_finite()));
    // It did break: the front reached the far half of the tank.
    assert!(parts.positions.iter().any(|x| x.x > 0.7));
    // ... and it moved at the speed of a falling column, not faster.
    assert!(metric_max(&m, "max_velocity") < 3.0 * (2.0f64 * 9.81 * 0.8).sqrt());
}

/// Ratio of the largest to the smallest principal second moment of the positions.
fn anisotropy(x: &[Vec3]) -> f64 {
    let n = x.len() as f64;
    let c = x.iter().map(|p| p.as_dvec3()).sum::<DVec3>() / n;
    let mut m = [[0.0f64; 3]; 3];
    for p in x {
        let d = p.as_dvec3() - c;
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += d[a] * d[b] / n;
            }
        }
    }
    let m = glam::DMat3::from_cols_array_2d(&m);
    // Power iterations for the largest and (on the inverse) smallest eigenvalue.
    let eig = |a: glam::DMat3| {
        let mut v = DVec3::new(0.6, 0.7, 0.4);
        for _ in 0..200 {
            v = (a * v).normalize();
        }
        v.dot(a * v)
    };
    eig(m) * eig(m.inverse())
}

fn droplet(tension: f64) -> (f64, f64, Particles) {
    let p = params(&format!(
        "spacing: 0.001\nsurface_tension: {tension}\ngravity: [0, 0, 0]\n\
         container: {{kind: box, min: [-0.02, -0.02, -0.02], max: [0.02, 0.02, 0.02]}}\n\
         fluid: {{shape: box, min: [-0.006, -0.003, -0.003], max: [0.006, 0.003, 0.003]}}\n"
    ));
    let mut node = SphNode::build(&p).unwrap();
    let (first, _) = run(&mut node, &p, 1, 0.0005);
    let (last, _) = run(&mut node, &p, 199, 0.0005);
    (
        anisotropy(&first.positions),
        anisotropy(&last.positions),
        last,
    )
}

#[test]
fn free_droplet_rounds_up_under_surface_tension() {
    let (a0, a1, last) = droplet(WATER.surface_tension);
    assert!(a0 > 3.5, "initial anisotropy {a0}");
    assert!(
        a1 < 1.5,
        "a 2:1:1 water block of 12 mm is still elongated after 0.1 s: {a0} -> {a1}"
    );
    // Held together: no particle flew off.
    let c = last.positions.iter().map(|p| p.as_dvec3()).sum::<DVec3>() / last.len() as f64;
    assert!(
        last.positions
            .iter()
            .all(|p| (p.as_dvec3() - c).length() < 0.008)
    );
    // Without surface tension nothing pulls it round.
    let (_, b1, _) = droplet(0.0);
    assert!(b1 > 3.0, "anisotropy without surface tension {b1}");
}

#[test]
fn invalid_parameters_are_refused_before_the_first_step() {
    for (yaml, word) in [("density: 0", "density"), ("spacing: -0.01", "spacing")] {
        let v: serde_yaml::Value = serde_yaml::from_str(yaml).unwrap();
        let e = validate_params(&info().params, &v).unwrap_err();
        assert!(e.iter().any(|e| e.message.contains(word)), "{e:?}");
    }
    let e = build_err(
        "container: {kind: box, min: [0, 0, 0], max: [1, 1, 1]}\nfluid: {shape: box, min: [0.5, 0.5, 0.5], max: [1.5, 1.5, 1.5]}",
    );
    assert!(e.contains("fluid") && e.contains("outside"), "{e}");
    let e = build_err(
        "container: {kind: dish, radius: 0.05, height: 0.02}\nfluid: {shape: cylinder, radius: 0.08, height: 0.01}\nspacing: 0.005",
    );
    assert!(e.contains("outside"), "{e}");
    // A beach: both of its figures or neither, inside the dish; a layer
    // poured over it is an error unless clipped.
    let beach = "container: {kind: dish, radius: 0.05, height: 0.02, beach_width: 0.01, beach_height: 0.003}\nspacing: 0.005\nfluid: {shape: cylinder, radius: 0.05, height: 0.005";
    let e = build_err(&format!("{beach}}}"));
    assert!(e.contains("outside"), "{e}");
    assert!(SphNode::build(&params(&format!("{beach}, clip: true}}"))).is_ok());
    let e = build_err("container: {kind: dish, radius: 0.05, height: 0.02, beach_width: 0.01}");
    assert!(e.contains("beach_height") && e.contains("both"), "{e}");
    let e = build_err(
        "container: {kind: dish, radius: 0.05, height: 0.02, beach_width: 0.06, beach_height: 0.003}",
    );
    assert!(
        e.contains("beach_width") && e.contains("narrower than the radius"),
        "{e}"
    );
    let e = build_err("container: {kind: box, min: [0, 0, 0], max: [1, -1, 1]}");
    assert!(e.contains("container") && e.contains("max"), "{e}");
    let e = build_err("spacing: 0.01\nsupport_radius: 0.001");
    assert!(e.contains("support_radius"), "{e}");
    for bs in ["0.002", "0.011"] {
        let e = build_err(&format!("spacing: 0.01\nboundary_spacing: {bs}"));
        assert!(
            e.contains("boundary_spacing")
                && e.contains("between a quarter of the spacing and the spacing"),
            "{e}"
        );
    }
    // A scale whose kernel gradients the half-precision lists cannot hold.
    let e = build_err(
        "spacing: 0.000005\ncontainer: {kind: box, min: [0, 0, 0], max: [0.0001, 0.0001, 0.0001]}\nfluid: {shape: box, min: [0, 0, 0], max: [0.00005, 0.00005, 0.00005]}",
    );
    assert!(e.contains("spacing") && e.contains("half precision"), "{e}");
    // The and the graphs' scales pass the check.
    for (s, h) in [(0.05, 0.1), (0.001, 0.002), (0.0005, 0.001), (0.01, 0.05)] {
        let g = solver::max_pair_gradient(s, h);
        assert!(
            (solver::PAIR_GRADIENT_RANGE.0..solver::PAIR_GRADIENT_RANGE.1).contains(&g),
            "{s} {h}: {g}"
        );
    }
    // Zero particles from the input stream: refused at step 0, before stepping.
    let p = params("fluid: {shape: input}");
    let mut node = SphNode::build(&p).unwrap();
    let info = info();
    let inputs: Vec<Vec<Arc<Stream>>> =
        vec![vec![Arc::new(Particles::default().into())], vec![], vec![]];
    let mut outputs = vec![];
    let mut ctx = ProcessContext::manual(&info, &p, &inputs, &mut outputs, 0, 0.001);
    let e = node.process(&mut ctx).unwrap_err().to_string();
    assert!(e.contains("particles") && e.contains("zero"), "{e}");
}

#[test]
fn force_input_reaches_the_particle_it_was_computed_for() {
    // Lone particles far apart (no neighbours), in external order not sorted
    // along the z-order curve: each must get exactly its own force.
    let x = vec![
        Vec3::new(0.9, 0.9, 0.9),
        Vec3::new(0.1, 0.1, 0.1),
        Vec3::new(0.5, 0.9, 0.1),
        Vec3::new(0.1, 0.5, 0.9),
    ];
    let n = x.len();
    let initial = Particles {
        velocities: vec![Vec3::ZERO; n],
        positions: x,
        spacing: 0.02,
        mass: 0.008,
        ..Default::default()
    };
    let p = params(
        "gravity: [0, 0, 0]\nsurface_tension: 0\nfluid: {shape: input}\ncontainer: {kind: box, min: [0, 0, 0], max: [1, 1, 1]}",
    );
    let mut node = SphNode::build(&p).unwrap();
    let info = info();
    let f: Vec<Vec3> = (0..n)
        .map(|i| Vec3::new(i as f32 + 1.0, 0.0, -(i as f32)))
        .collect();
    let force = VectorField {
        name: "force".into(),
        positions: initial.positions.clone(),
        values: f.clone(),
    };
    let dt = 0.001;
    for step in 0..2 {
        let inputs: Vec<Vec<Arc<Stream>>> = vec![
            vec![Arc::new(initial.clone().into())],
            vec![Arc::new(force.clone().into())],
            vec![],
        ];
        let mut outputs = vec![];
        let mut ctx = ProcessContext::manual(&info, &p, &inputs, &mut outputs, step, dt);
        node.process(&mut ctx).unwrap();
        let out = outputs[0].take().unwrap();
        let out = out.as_particles().unwrap();
        for (i, fi) in f.iter().enumerate() {
            let want = *fi / WATER.density as f32 * dt as f32 * (step + 1) as f32;
            assert!(
                (out.velocities[i] - want).length() < 1e-6 * (1.0 + want.length()),
                "particle {i}: {} vs {want}",
                out.velocities[i]
            );
        }
    }
    // A force field of the wrong length is refused.
    let bad = VectorField {
        name: "force".into(),
        positions: vec![],
        values: vec![Vec3::ZERO; 3],
    };
    let inputs: Vec<Vec<Arc<Stream>>> = vec![vec![], vec![Arc::new(bad.into())], vec![]];
    let mut outputs = vec![];
    let mut ctx = ProcessContext::manual(&info, &p, &inputs, &mut outputs, 2, dt);
    let e = node.process(&mut ctx).unwrap_err().to_string();
    assert!(e.contains("force"), "{e}");
}

#[test]
fn wcsph_column_stays_put() {
    let p = params(
        "scheme: wcsph\nspacing: 0.05\nsupport_radius: 0.1\nsurface_tension: 0\n\
         container: {kind: box, min: [0, 0, 0], max: [0.3, 0.3, 0.8]}\n\
         fluid: {shape: box, min: [0, 0, 0], max: [0.3, 0.3, 0.5]}\n",
    );
    let mut node = SphNode::build(&p).unwrap();
    let (parts, m) = run(&mut node, &p, 100, 0.002);
    assert!(
        metric_max(&m, "substeps") > 1.0,
        "WCSPH needs acoustic substeps"
    );
    assert_eq!(metric_max(&m, "outside"), 0.0);
    let last = m.last().unwrap();
    assert!(last.get("density_error_mean").unwrap() < 0.02);
    assert!(parts.positions.iter().all(|x| x.z < 0.55));
}

#[test]
fn runs_are_deterministic() {
    let yaml = "spacing: 0.05\nsupport_radius: 0.1\ncontainer: {kind: dish, radius: 0.3, height: 0.3}\nfluid: {shape: cylinder, radius: 0.2, height: 0.2, center: [0, 0, 0.05]}\n";
    let p = params(yaml);
    let go = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut node = SphNode::build(&p).unwrap();
            run(&mut node, &p, 30, 0.002).0
        })
    };
    assert_eq!(go(1), go(2));
}

#[test]
fn ferrofluid_layer_rests_flat_in_a_dish() {
    let p = params(
        "preset: ferrofluid\nspacing: 0.001\nxsph: 0.05\n\
         container: {kind: dish, radius: 0.01, height: 0.008}\n\
         fluid: {shape: cylinder, radius: 0.01, height: 0.004}\n",
    );
    let mut node = SphNode::build(&p).unwrap();
    let (parts, m) = run(&mut node, &p, 300, 0.001);
    assert_eq!(metric_max(&m, "outside"), 0.0);
    let last = m.last().unwrap();
    assert!(last.get("density_error_mean").unwrap() < 0.005);
    // Small against the 0.24 m/s of a free fall over the layer's depth.
    assert!(
        last.get("max_velocity").unwrap() < 0.15,
        "{:?}",
        last.values
    );
    let vrms = (2.0 * last.get("kinetic_energy").unwrap()
        / (parts.mass as f64 * parts.len() as f64))
        .sqrt();
    assert!(vrms < 0.04, "rms velocity {vrms} m/s");
    // Flat: the top of every 2 mm column away from the wall's meniscus
    // lies within 1.5 spacings of the others.
    let mut tops = std::collections::BTreeMap::new();
    for x in &parts.positions {
        let key = ((x.x / 0.002).floor() as i32, (x.y / 0.002).floor() as i32);
        let centre = Vec3::new(key.0 as f32 + 0.5, key.1 as f32 + 0.5, 0.0) * 0.002;
        if centre.length() < 0.006 {
            let t = tops.entry(key).or_insert(f32::MIN);
            *t = t.max(x.z);
        }
    }
    let (lo, hi) = tops
        .values()
        .fold((f32::MAX, f32::MIN), |(a, b), z| (a.min(*z), b.max(*z)));
    assert!(
        hi - lo < 0.0015 && hi < 0.005,
        "layer top between {lo} and {hi} m"
    );
}

#[test]
fn a_standing_wave_is_kicked_in_at_its_time() {
    let e = build_err(
        "fluid: {shape: sphere, radius: 0.1, center: [0.5, 0.5, 0.5], wave: {speed: 0.01}}",
    );
    assert!(
        e.contains("wave") && e.contains("`box`") && e.contains("`sphere`"),
        "{e}"
    );
    let layer = "preset: ferrofluid\nspacing: 0.001\ncontainer: {kind: box, min: [0, 0, 0], max: [0.03, 0.015, 0.012], open_top: true}\nfluid: {shape: box, min: [0, 0, 0], max: [0.03, 0.015, 0.003], ";
    let e = build_err(&format!(
        "{layer}wave: {{speed: 0.01, wavelength: 0.007}}}}"
    ));
    assert!(
        e.contains("wavelength") && e.contains("8.571 half wavelengths"),
        "{e}"
    );
    // Kicked at 2 ms: before it the layer has no cos(kx) motion; one step
    // after, its top row moves as the mode, w0 sinh(k z')/sinh(k d) at
    // z' = 2.5 mm.
    let (w0, k) = (0.02f64, std::f64::consts::TAU / 0.01);
    let p = params(&format!(
        "{layer}wave: {{speed: {w0}, wavelength: 0.01, at: 0.002}}}}"
    ));
    let mode = |parts: &Particles| {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (x, v) in parts.positions.iter().zip(&parts.velocities) {
            if x.z > 0.002 {
                let c = (k * x.x as f64).cos();
                num += v.z as f64 * c;
                den += c * c;
            }
        }
        num / den
    };
    let want = w0 * (k * 0.0025).sinh() / (k * 0.003).sinh();
    let (before, _) = run(&mut SphNode::build(&p).unwrap(), &p, 2, 0.001);
    assert!(mode(&before).abs() < 0.1 * want, "{} {want}", mode(&before));
    let (after, _) = run(&mut SphNode::build(&p).unwrap(), &p, 3, 0.001);
    assert!(
        (mode(&after) / want - 1.0).abs() < 0.25,
        "{} {want}",
        mode(&after)
    );
}

/// The density solve's Chebyshev acceleration (`chebyshev`): a layer 10
/// particles deep at 1 mm and 1 ms (the coupled bench's, 16 mm across)
/// needs 6 iterations a step as plain Jacobi, which carries pressure one
/// neighbour per iteration (10.7 at the bench's 64 mm); accelerated it must
/// need far fewer (4.0) for the same tolerance, and rest the same (kinetic
/// energy, compression).
#[test]
fn chebyshev_cuts_a_deep_layers_density_iterations() {
    let layer = |rho: f64| {
        let p = params(&format!(
            "preset: ferrofluid\nspacing: 0.001\nxsph: 0.05\nchebyshev: {rho}\n\
             container: {{kind: box, min: [-0.008, -0.008, 0], max: [0.008, 0.008, 0.02]}}\n\
             fluid: {{shape: box, min: [-0.008, -0.008, 0], max: [0.008, 0.008, 0.0100001]}}"
        ));
        let mut node = SphNode::build(&p).unwrap();
        let (_, m) = run(&mut node, &p, 60, 0.001);
        let mean = |k: &str| m[20..].iter().map(|x| x.get(k).unwrap()).sum::<f64>() / 40.0;
        (
            mean("density_iterations"),
            mean("kinetic_energy"),
            mean("solver_error"),
        )
    };
    let (plain, ke0, e0) = layer(0.0);
    let (fast, ke1, e1) = layer(0.8);
    eprintln!(
        "density iterations {plain} plain, {fast} accelerated; kinetic energy {ke0:e} / {ke1:e} J; error {e0:e} / {e1:e}"
    );
    assert!(plain > 5.0, "plain Jacobi: {plain} iterations a step");
    assert!(fast < 0.75 * plain, "accelerated: {fast} against {plain}");
    assert!(e1 <= 1e-3 && e0 <= 1e-3, "mean compression {e0} / {e1}");
    assert!(
        (ke1 / ke0 - 1.0).abs() < 0.2,
        "kinetic energy {ke0:e} / {ke1:e}"
    );
}
