//! The shipped graphs/rosensweig.yaml (issue 22), shrunk with `--set` so it
//! runs in seconds: a dish 30 mm across (about 2,100 particles at the
//! graph's 1 mm), the uniform field ramped to 0.8 of its critical value. The `surface_pattern` node measures the
//! layer every 1/30 s; below onset the layer must stay flat. (The full
//! case, through the critical field: `ferroflow bench --case rosensweig`.)

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use ferroflow_engine::graph::load_graph;
use ferroflow_engine::prelude::*;
use ferroflow_engine::run::BoxError;

use crate::support::*;

/// Every metrics message of the `pattern` node, with its time.
#[derive(Default)]
struct Rows(Vec<(f64, Metrics)>);

impl Observer for Rows {
    fn name(&self) -> &str {
        "pattern rows"
    }
    fn on_output(
        &mut self,
        g: &Graph,
        node: usize,
        _: usize,
        _: u64,
        t: f64,
        v: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        if let ("pattern", Stream::Metrics(m)) = (g.nodes[node].id.as_str(), v.as_ref()) {
            self.0.push((t, m.clone()));
        }
        Ok(())
    }
}

#[test]
fn layer_stays_flat_below_the_critical_field_and_its_pattern_is_measured() {
    let reg = ferroflow_nodes::registry();
    // H0_c = 10.72 kA/m for χ = 1.5 (the graph's header): the ramp ends at
    // 8.5 kA/m, 0.79 H0_c.
    let set: Vec<String> = [
        "clock.duration=0.5",
        "sph.container.radius=0.015",
        "sph.fluid.radius=0.015",
        "pattern.radius=0.01",
        "field.field={keys: [[0.0, [0, 0, 0]], [0.5, [0, 0, 8500]]]}",
        "frames.width=64",
        "frames.height=48",
        "frames.samples=1",
        "frames.contact_sheet=\"\"",
        "frames.preview=\"\"",
    ]
    .map(String::from)
    .into();
    let graph = load_graph(&root().join("graphs/rosensweig.yaml"), &set, &reg)
        .unwrap_or_else(|d| panic!("{d}"));
    let steps = graph.spec.clock.total_steps();
    let dir = tempdir();
    let mut engine = Engine::new(graph, &reg, Some(dir.path())).unwrap_or_else(|d| panic!("{d}"));
    let mut rows = Rows::default();
    engine
        .run(steps, &mut [&mut rows], &AtomicBool::new(false))
        .expect("run");
    assert_eq!(rows.0.len(), 15, "one measurement every 1/30 s");
    let names = [
        "applied_field",
        "applied_over_critical",
        "m_center",
        "m_over_mc",
        "mean_height",
        "rms_height",
        "rms_over_spacing",
        "wavelength",
        "wavelength_over_lambda_c",
        "peaks",
        "psi6",
        "peak_distance",
    ];
    let mut last_ratio = 0.0;
    for (t, m) in &rows.0 {
        for name in names {
            let v = m
                .get(name)
                .unwrap_or_else(|| panic!("no `{name}` at t = {t} s"));
            assert!(v.is_finite(), "`{name}` = {v} at t = {t} s");
        }
        let ratio = m.get("applied_over_critical").unwrap();
        let rms = m.get("rms_over_spacing").unwrap();
        // The layer (3 mm) is measured, not empty.
        let mean = m.get("mean_height").unwrap();
        assert!(
            mean > 1.5e-3 && mean < 4.5e-3,
            "mean height {mean} m at t = {t} s"
        );
        // M inside the layer follows the applied field (B continuous:
        // M = χ H0 / (1 + χ) for a wide layer; the small dish is not wide,
        // so M may be higher, never much lower).
        let m_ratio = m.get("m_over_mc").unwrap();
        assert!(
            m_ratio > 0.95 * ratio - 0.01,
            "M/Mc {m_ratio} at H0/H0c {ratio}"
        );
        // Flat below 0.8 of the critical field once the initial lattice has
        // settled (its RMS height is 0.3 spacings at 0.05 s, below 0.17 from 0.2 s).
        if *t >= 0.2 {
            assert!(ratio < 0.8, "the ramp ends below 0.8 H0c: {ratio}");
            assert!(
                rms < 0.2,
                "RMS height {rms} spacings at H0/H0c = {ratio} (t = {t} s)"
            );
        }
        last_ratio = ratio;
    }
    assert!(last_ratio > 0.7, "the ramp reached {last_ratio} H0c");
}

/// A measured disk larger than the fluid is an error naming the parameter
/// (it used to be measured anyway: 79 s for one step at radius 0.5 m).
#[test]
fn a_disk_past_the_fluid_is_refused() {
    let o = run_ff(&[
        "run",
        "graphs/rosensweig.yaml",
        "--steps",
        "1",
        "--no-record",
        "--quiet",
        "--out",
        tempdir().path().to_str().unwrap(),
        "--set",
        "pattern.radius=0.5",
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("node `pattern`")
            && t.contains("parameter `radius`")
            && t.contains("reaches past the fluid"),
        "{t}"
    );
}
