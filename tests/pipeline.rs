//! The shipped Fig. 9 graph (graphs/ferrofluid.yaml) end to end, coarsened
//! with `--set` overrides so it runs in seconds: the coupled SPH + magnetics
//! loop moves the fluid toward the magnet, and the rendered frames show it.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use ferroflow_engine::graph::load_graph;
use ferroflow_engine::prelude::*;
use ferroflow_engine::run::BoxError;
use glam::Vec3;

use crate::support::*;

/// The first and last particles of the fluid, and the last rendered frame.
#[derive(Default)]
struct Capture {
    first: Option<Particles>,
    last: Option<Particles>,
    frame: Option<Image>,
    max_m: f32,
    magnetization_metrics: Option<Metrics>,
}

impl Observer for Capture {
    fn name(&self) -> &str {
        "capture"
    }
    fn on_output(
        &mut self,
        g: &Graph,
        node: usize,
        _: usize,
        _: u64,
        _: f64,
        v: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        match (g.nodes[node].id.as_str(), v.as_ref()) {
            ("sph", Stream::Particles(p)) => {
                if self.first.is_none() {
                    self.first = Some(p.clone());
                }
                self.last = Some(p.clone());
            }
            ("magnetization", Stream::VectorField(f)) if f.name == "m" => {
                self.max_m = f
                    .values
                    .iter()
                    .map(|m| m.length())
                    .fold(self.max_m, f32::max);
            }
            ("frames", Stream::Image(i)) => self.frame = Some(i.clone()),
            ("magnetization", Stream::Metrics(m)) => self.magnetization_metrics = Some(m.clone()),
            _ => {}
        }
        Ok(())
    }
}

/// Runs graphs/ferrofluid.yaml at 2 mm spacing for 0.25 s with the magnet
/// held at `magnet_z` (m) below the dish floor, small frames.
fn run_ferrofluid(magnet_z: f64) -> Capture {
    let reg = ferroflow_nodes::registry();
    let set: Vec<String> = [
        "clock.duration=0.25".to_string(),
        "sph.spacing=0.002".into(),
        format!("magnet.magnets.0.position=[0, 0, {magnet_z}]"),
        "frames.width=120".into(),
        "frames.height=90".into(),
        "frames.samples=1".into(),
        "frames.contact_sheet=\"\"".into(),
        "frames.preview=\"\"".into(),
    ]
    .into();
    let graph = load_graph(&root().join("graphs/ferrofluid.yaml"), &set, &reg)
        .unwrap_or_else(|d| panic!("{d}"));
    let steps = graph.spec.clock.total_steps();
    let dir = tempdir();
    let mut engine = Engine::new(graph, &reg, Some(dir.path())).unwrap_or_else(|d| panic!("{d}"));
    let mut cap = Capture::default();
    let report = engine
        .run(steps, &mut [&mut cap], &AtomicBool::new(false))
        .expect("run");
    assert_eq!(report.steps, 250);
    cap
}

/// Mean horizontal distance of the particles from the magnet's axis, m.
fn mean_radius(p: &Particles) -> f32 {
    p.positions
        .iter()
        .map(|x| Vec3::new(x.x, x.y, 0.0).length())
        .sum::<f32>()
        / p.len() as f32
}

/// Mean absolute difference of two frames over a box of pixels (fractions of width and height).
fn region_diff(a: &Image, b: &Image, x: (f32, f32), y: (f32, f32)) -> f64 {
    let (w, h) = (a.width as usize, a.height as usize);
    let (x0, x1) = ((x.0 * w as f32) as usize, (x.1 * w as f32) as usize);
    let (y0, y1) = ((y.0 * h as f32) as usize, (y.1 * h as f32) as usize);
    let mut sum = 0.0;
    let mut n = 0.0;
    for j in y0..y1 {
        for i in x0..x1 {
            for c in 0..3 {
                let k = (j * w + i) * 3 + c;
                sum += (a.rgb[k] as f64 - b.rgb[k] as f64).abs();
                n += 1.0;
            }
        }
    }
    sum / n
}

#[test]
fn layer_gathers_toward_a_magnet_below_and_frames_show_it() {
    let near = run_ferrofluid(-0.015);
    let far = run_ferrofluid(-0.5);
    let (n0, n1) = (near.first.as_ref().unwrap(), near.last.as_ref().unwrap());
    let f1 = far.last.as_ref().unwrap();
    assert!(n1.positions.iter().all(|p| p.is_finite()));
    // Near: magnetized well above M_c ≈ 6.5 kA/m; far: hardly at all.
    assert!(near.max_m > 10_000.0, "max |M| near = {}", near.max_m);
    assert!(far.max_m < 1_000.0, "max |M| far = {}", far.max_m);
    // The solve reports the fast sum's load: some sources summed directly,
    // fewer than all of them (in this small 1,400-particle dish about half
    // lie in the near field), the rest through multipoles.
    let m = near.magnetization_metrics.as_ref().unwrap();
    let (direct, multipoles) = (
        m.get("direct_sources_per_particle").unwrap(),
        m.get("multipoles_per_particle").unwrap(),
    );
    assert!(
        direct > 1.0 && direct < 0.75 * n1.len() as f64 && multipoles > 1.0,
        "direct {direct}, multipoles {multipoles} per particle of {}",
        n1.len()
    );
    // The Kelvin force pulls the fluid toward the magnet's axis: after the
    // same time the mean radius is smaller than without the magnet (where the
    // coarse initial lattice only settles) by at least 1% of the dish radius.
    let (r0, rn, rf) = (mean_radius(n0), mean_radius(n1), mean_radius(f1));
    assert!(
        rf - rn > 0.0003,
        "mean radius from {r0}: near {rn}, far {rf}"
    );
    // The fluid above the magnet rises: the highest particle near the axis.
    let top = |p: &Particles| {
        p.positions
            .iter()
            .filter(|x| x.x.hypot(x.y) < 0.005)
            .map(|x| x.z)
            .fold(f32::MIN, f32::max)
    };
    assert!(
        top(n1) > top(f1) + 0.001,
        "heap above the magnet: near {} vs far {}",
        top(n1),
        top(f1)
    );
    // Frames: the region above the magnet (the image centre, where the camera
    // looks) differs between near and far far more than a corner of the backdrop.
    let (a, b) = (near.frame.as_ref().unwrap(), far.frame.as_ref().unwrap());
    let centre = region_diff(a, b, (0.4, 0.6), (0.35, 0.55));
    let corner = region_diff(a, b, (0.0, 0.15), (0.0, 0.15));
    assert!(
        centre > 8.0 && centre > 4.0 * corner,
        "centre differs by {centre:.1}, corner by {corner:.1}"
    );
}

/// `ferroflow bench --quick --case pipeline/ferrofluid`: the coupled step at
/// 40,960 particles reports its cost per node and, at its last step, the
/// error of the run's H and Kelvin force against a fresh direct solve of the
/// same particles (relative residual 1e-6). The run's solve reuses its trees
/// across steps, starts from the last steps' M and takes its CG products from
/// a cheaper tree, so this is where what it reuses or skips shows: the
/// bench's accuracy targets hold.
#[test]
fn coupled_bench_reports_cost_and_accuracy_within_targets() {
    let o = run_ff(&[
        "bench",
        "--json",
        "--quick",
        "--case",
        "pipeline/ferrofluid",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("bench --json prints JSON");
    let case = v.as_array().and_then(|a| a.first()).expect("one record");
    assert_eq!(case["case"], "pipeline/ferrofluid", "{case}");
    assert_eq!(case["particles"], 40960, "{case}");
    for key in [
        "median_ms",
        "mean_ms",
        "sph_ms",
        "magnetization_ms",
        "force_ms",
    ] {
        assert!(
            case[key].as_f64().is_some_and(|ms| ms > 0.0),
            "{key}: {case}"
        );
    }
    let evals = case["evaluations_per_step"].as_f64().unwrap_or(0.0);
    assert!((1.0..10.0).contains(&evals), "{case}");
    let h = case["h_error"].as_f64().expect("h_error");
    let f = case["force_error"].as_f64().expect("force_error");
    assert!(h > 0.0 && h <= 1e-3, "H error {h} (target 1e-3): {case}");
    assert!(f > 0.0 && f <= 1e-2, "force error {f} (target 1 %): {case}");
}
