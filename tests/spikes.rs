//! The spikes node seen from the CLI: it is listed with its parameters, and
//! its benchmark case reports the figures `shared/checks/bench_check.py spikes` reads.

use std::path::Path;

use crate::support::{run_ff, run_graph, run_python, tempdir, text};

#[test]
fn spikes_node_is_listed_with_its_fluid_parameters() {
    let o = run_ff(&["nodes"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    for word in ["spikes", "surface_tension", "kg/m³", "m_c", "alpha", "beta"] {
        assert!(t.contains(word), "`ferroflow nodes` lacks {word}: {t}");
    }
}

#[test]
fn spikes_bench_case_reports_a_40960_particle_frame() {
    let o = run_ff(&["bench", "--json", "--quick", "--case", "spikes"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("bench --json prints JSON");
    let case = v.as_array().and_then(|a| a.first()).expect("one record");
    assert_eq!(case["case"], "spikes/frame_40960");
    assert_eq!(case["particles"], 40960);
    assert!(case["median_ms"].as_f64().is_some_and(|ms| ms > 0.0));
    assert!(
        case["volume_error"].as_f64().is_some_and(|e| e < 0.01),
        "{case}"
    );
    assert!(case["tips"].as_u64().is_some_and(|n| n > 50), "{case}");
}

/// Tracked tips (issue 21) are recorded as a point cloud that an
/// independent reader (Python `mcap`) decodes: the fields id, height, age,
/// velocity and spacing, ids kept over frames, heights grown from 0 but
/// not past β|H| (capped), ages equal to the time since the first frame.
#[test]
fn tracked_tips_are_recorded_as_a_point_cloud_with_ids_heights_and_ages() {
    let dir = tempdir();
    let rec = run_graph(
        "graphs/ferrofluid_layer.yaml",
        dir.path(),
        &[
            "--set",
            "spikes.tracking=true",
            "--steps",
            "4",
            "--set",
            "frames.width=64",
            "--set",
            "frames.height=48",
        ],
    );
    let o = run_python("read_mcap.py", &[&rec, Path::new("/spikes/tips")]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["topics"]["/spikes/tips"]["count"], 4, "{}", v["topics"]);
    let pc = &v["point_cloud"];
    let fields: Vec<&str> = pc["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert_eq!(
        fields,
        [
            "x",
            "y",
            "z",
            "id",
            "height",
            "age",
            "velocity_x",
            "velocity_y",
            "velocity_z",
            "spacing"
        ]
    );
    let points = pc["points"].as_array().unwrap();
    assert!(points.len() > 10, "{} tips", points.len());
    let col = |p: &serde_json::Value, k: usize| p[k].as_f64().unwrap();
    let mut ids: Vec<i64> = points.iter().map(|p| col(p, 3) as i64).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), points.len(), "ids are unique");
    // A static lattice: every tip was born at the first frame, 3 ms before the last.
    for p in points {
        assert!((col(p, 5) - 0.003).abs() < 1e-6, "age {}", col(p, 5));
        let (h, l) = (col(p, 4), col(p, 9));
        assert!(
            h > 0.0 && h <= 2e-3 + 1e-9 && h < 0.3 * l + 1e-9,
            "height {h} for spacing {l}"
        );
    }
}

/// Issue 21's flow check: in `graphs/flow.yaml` (run at 1.2 mm spacing,
/// about 6,500 particles, to 1.8 s, small frames) the tracked tips move
/// with the surface fluid under them: over the slide (1.0–1.8 s) their mean
/// velocity along the slide is within 25 % of the fluid's (measured by the
/// independent Python reader). A lattice re-seeded from the field each
/// frame (tips snapping to it: relax_time 1 ms, no registration; replayed
/// on the same recording) runs ahead of the fluid and fails the same check.
#[test]
fn tracked_tips_move_with_the_fluid_under_them_in_the_flow_graph() {
    let dir = tempdir();
    let rec = run_graph(
        "graphs/flow.yaml",
        &dir.path().join("run"),
        &[
            "--duration",
            "1.8",
            "--set",
            "sph.spacing=0.0012",
            "--set",
            "frames.width=96",
            "--set",
            "frames.height=72",
        ],
    );
    let ratio = |tips: &Path| {
        let o = run_python(
            "tip_flow.py",
            &[tips, Path::new("1.0"), Path::new("1.8"), &rec],
        );
        assert!(o.status.success(), "{}", text(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(v["frames"].as_u64().unwrap() >= 20, "{v}");
        assert!(
            v["fluid_velocity"][0].as_f64().unwrap() > 5e-3,
            "the fluid slides: {v}"
        );
        (v["ratio_x"].as_f64().unwrap(), v)
    };
    let (carried, v) = ratio(&rec);
    assert!((carried - 1.0).abs() <= 0.25, "tips against the fluid: {v}");
    let reseeded = dir.path().join("reseeded");
    let o = run_ff(&[
        "replay",
        rec.to_str().unwrap(),
        "--recompute",
        "spikes",
        "--only",
        "--set",
        "spikes.relax_time=0.001",
        "--set",
        "spikes.registration=0",
        "--out",
        reseeded.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (snapped, v) = ratio(&reseeded.join("run.mcap"));
    assert!(
        (snapped - 1.0).abs() > 0.25,
        "a re-seeded lattice should not pass: {v}"
    );
}

mod graph {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    use ferroflow_engine::prelude::*;
    use ferroflow_engine::run::BoxError;
    use ferroflow_nodes::spikes::scene;
    use glam::Vec3;

    /// Test node `flat_layer_frame`: a flat layer (8 × 8 × 0.8 cm, 4 mm
    /// particles) in a uniform normal field `field` (A/m, keyframeable), M = 0.8 H.
    struct Frame;
    impl Node for Frame {
        fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
            let h = ctx.params().f64_at("field", ctx.time) as f32;
            let sc = scene::uniform_field_scene(
                Vec3::ZERO,
                Vec3::new(0.08, 0.08, 0.008),
                0.004,
                0.004,
                Vec3::new(0.0, 0.0, h),
                0.8,
            );
            ctx.emit("mesh", sc.mesh);
            ctx.emit("particles", sc.particles);
            ctx.emit("h", sc.h);
            ctx.emit("m", sc.m);
            ctx.emit("magnets", sc.magnets);
            Ok(())
        }
    }

    fn registry() -> Registry {
        let mut r = ferroflow_nodes::registry();
        r.register_fn(
            NodeTypeInfo::new("flat_layer_frame", "test: a flat layer in a uniform field")
                .output(PortSpec::new("mesh", StreamType::Mesh, "surface"))
                .output(PortSpec::new(
                    "particles",
                    StreamType::Particles,
                    "particles",
                ))
                .output(PortSpec::new("h", StreamType::VectorField, "H"))
                .output(PortSpec::new("m", StreamType::VectorField, "M"))
                .output(PortSpec::new("magnets", StreamType::Magnets, "source"))
                .param(ParamSpec::float("field", "A/m", 16000.0, "normal field")),
            |_, _| Ok(Box::new(Frame)),
        );
        r
    }

    /// (step, highest point of the spiked mesh above the layer, tips) per step.
    #[derive(Default)]
    struct Capture(Vec<(u64, f32, f64)>);
    impl Observer for Capture {
        fn name(&self) -> &str {
            "capture"
        }
        fn on_output(
            &mut self,
            g: &Graph,
            node: usize,
            port: usize,
            step: u64,
            _: f64,
            v: &Arc<Stream>,
        ) -> Result<(), BoxError> {
            let n = &g.nodes[node];
            if n.id.as_str() != "spikes" {
                return Ok(());
            }
            match (n.info.outputs[port].name.as_str(), v.as_ref()) {
                ("mesh", Stream::Mesh(m)) => {
                    let top = m.vertices.iter().map(|v| v.z).fold(f32::MIN, f32::max) - 0.008;
                    self.0.push((step, top, 0.0));
                }
                ("metrics", Stream::Metrics(m)) => {
                    self.0.last_mut().unwrap().2 = m.get("tips").unwrap()
                }
                _ => {}
            }
            Ok(())
        }
    }

    /// The spikes node's (supercriticality, square) metrics per step.
    #[derive(Default)]
    struct Pattern(Vec<(f64, f64)>);
    impl Observer for Pattern {
        fn name(&self) -> &str {
            "pattern"
        }
        fn on_output(
            &mut self,
            g: &Graph,
            node: usize,
            port: usize,
            _: u64,
            _: f64,
            v: &Arc<Stream>,
        ) -> Result<(), BoxError> {
            let n = &g.nodes[node];
            if let ("spikes", "metrics", Stream::Metrics(m)) = (
                n.id.as_str(),
                n.info.outputs[port].name.as_str(),
                v.as_ref(),
            ) {
                self.0
                    .push((m.get("supercriticality").unwrap(), m.get("square").unwrap()));
            }
            Ok(())
        }
    }

    #[test]
    fn pattern_auto_turns_square_above_the_threshold_and_back_only_below_it_minus_the_hysteresis() {
        // H_c = M_c/χ ≈ 7,937 A/m for the default fluid (χ 0.8, as the layer's
        // M = 0.8 H), so M/M_c = H/H_c: 1.1, 1.25, 1.35, 1.25, 1.21, 1.15, 1.25.
        // A frame's M/M_c sets the next frame's pattern.
        let hc = 7936.7;
        let ratios = [1.1, 1.25, 1.35, 1.25, 1.21, 1.15, 1.25];
        let keys: Vec<String> = ratios
            .iter()
            .enumerate()
            .map(|(i, r)| format!("[{:.1}, {}]", i as f64 * 0.1, r * hc))
            .collect();
        let yaml = format!(
            "clock: {{dt: 0.1, steps: 7}}\nnodes:\n  - id: frame\n    type: flat_layer_frame\n    params: {{field: {{keys: [{}]}}}}\n  - id: spikes\n    type: spikes\n    params: {{pattern: auto, square_above: 1.3, square_hysteresis: 0.1}}\n    inputs: {{mesh: frame/mesh, particles: frame/particles, h: frame/h, m: frame/m, magnets: frame/magnets}}\n",
            keys.join(", ")
        );
        let reg = registry();
        let graph = load_graph_str(&yaml, "auto.yaml", &[], &reg).unwrap_or_else(|d| panic!("{d}"));
        let mut engine = Engine::new(graph, &reg, None).unwrap_or_else(|d| panic!("{d}"));
        let mut cap = Pattern::default();
        engine
            .run(7, &mut [&mut cap], &AtomicBool::new(false))
            .unwrap();
        let c = cap.0;
        assert_eq!(c.len(), 7, "{c:?}");
        for ((sup, _), r) in c.iter().zip(ratios) {
            assert!(
                (sup / r - 1.0).abs() < 0.01,
                "M/M_c {sup} against {r}: {c:?}"
            );
        }
        let square: Vec<f64> = c.iter().map(|x| x.1).collect();
        assert_eq!(square, [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], "{c:?}");
    }

    #[test]
    fn fading_field_flattens_the_surface_in_a_yaml_graph() {
        // Fig. 10: the field falls from 2 H_c through H_c to zero; H_c = M_c/χ ≈ 7.94 kA/m.
        let yaml = "clock: {dt: 0.1, steps: 4}\nnodes:\n  - id: frame\n    type: flat_layer_frame\n    params: {field: {keys: [[0.0, 16000], [0.1, 12000], [0.2, 7000], [0.3, 0]]}}\n  - id: spikes\n    type: spikes\n    inputs: {mesh: frame/mesh, particles: frame/particles, h: frame/h, m: frame/m, magnets: frame/magnets}\n";
        let reg = registry();
        let graph = load_graph_str(yaml, "fade.yaml", &[], &reg).unwrap_or_else(|d| panic!("{d}"));
        let mut engine = Engine::new(graph, &reg, None).unwrap_or_else(|d| panic!("{d}"));
        let mut cap = Capture::default();
        engine
            .run(4, &mut [&mut cap], &AtomicBool::new(false))
            .unwrap();
        let c = cap.0;
        assert_eq!(c.len(), 4, "{c:?}");
        assert!(c[0].1 > c[1].1 && c[1].1 > 1e-3 && c[0].2 > 0.0, "{c:?}");
        assert!(
            c[2].1.abs() < 1e-7 && c[2].2 == 0.0,
            "below the critical field the surface is flat: {c:?}"
        );
        assert!(c[3].1.abs() < 1e-7, "{c:?}");
    }
}
