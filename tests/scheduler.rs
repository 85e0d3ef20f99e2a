//! Scheduler semantics: topological order, `every:`, `@prev`, latest value
//! of slower streams, and identical outputs for any thread count.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use ferroflow_engine::prelude::*;
use ferroflow_engine::run::BoxError;

use crate::test_nodes::{Log, registry};

fn run_graph(yaml: &str, threads: usize) -> (Log, Vec<(String, u64, String)>) {
    let log: Log = Default::default();
    let reg = registry(&log);
    let graph = load_graph_str(yaml, "test.yaml", &[], &reg).unwrap_or_else(|d| panic!("{d}"));
    let steps = graph.spec.clock.total_steps();
    let mut engine = Engine::new(graph, &reg, None).unwrap_or_else(|d| panic!("{d}"));
    let mut cap = Capture::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| engine.run(steps, &mut [&mut cap], &AtomicBool::new(false)))
        .unwrap();
    (log, cap.0)
}

/// Every output as (topic, step, debug text of the value).
#[derive(Default)]
struct Capture(Vec<(String, u64, String)>);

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
        self.0.push((
            format!("/{}/{}", n.id, n.info.outputs[port].name),
            step,
            format!("{v:?}"),
        ));
        Ok(())
    }
}

fn seen(log: &Log, id: &str) -> Vec<(u64, Vec<f64>)> {
    log.lock()
        .unwrap()
        .iter()
        .filter(|(_, n, _)| n == id)
        .map(|(s, _, v)| (*s, v.clone()))
        .collect()
}

#[test]
fn nodes_run_after_their_same_step_inputs() {
    // Written in reverse order on purpose.
    let yaml = "clock: {dt: 0.1, steps: 2}\nnodes:\n  - {id: c, type: sum, inputs: {a: b/out}}\n  - {id: b, type: sum, inputs: {a: a/out}}\n  - {id: a, type: ticker}\n";
    let (log, _) = run_graph(yaml, 1);
    let order: Vec<String> = log
        .lock()
        .unwrap()
        .iter()
        .map(|(s, n, _)| format!("{s}{n}"))
        .collect();
    assert_eq!(order, ["0a", "0b", "0c", "1a", "1b", "1c"]);
    // Each sum sees this step's value of its input: a = 1, b = 2, c = 3.
    assert_eq!(seen(&log, "c"), vec![(0, vec![2.0]), (1, vec![2.0])]);
}

#[test]
fn every_n_steps_and_consumers_see_latest_value() {
    let yaml = "clock: {dt: 0.1, steps: 7}\nnodes:\n  - {id: t, type: ticker, every: 3, params: {value: {keys: [[0, 0], [1, 10]]}}}\n  - {id: s, type: sum, inputs: {a: t/out}}\n";
    let (log, _) = run_graph(yaml, 1);
    let t: Vec<u64> = seen(&log, "t").iter().map(|(s, _)| *s).collect();
    assert_eq!(t, [0, 3, 6]);
    // The consumer runs every step, seeing the ticker's latest value (keyframed 10·t).
    let s = seen(&log, "s");
    let got: Vec<f64> = s.iter().map(|(_, v)| v[0]).collect();
    let want = [0.0, 0.0, 0.0, 3.0, 3.0, 3.0, 6.0];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-9, "{got:?}");
    }
}

#[test]
fn every_period_runs_once_per_simulated_interval() {
    let yaml = "clock: {dt: 0.01, steps: 10}\nnodes:\n  - {id: t, type: ticker, every: 1/40s}\n";
    let (log, _) = run_graph(yaml, 1);
    let t: Vec<u64> = seen(&log, "t").iter().map(|(s, _)| *s).collect();
    // Periods of 0.025 s on a 0.01 s clock: first steps at or after 0, 0.025, 0.05, 0.075.
    assert_eq!(t, [0, 3, 5, 8]);
}

#[test]
fn prev_edges_deliver_last_steps_value_and_initial_value_at_step_0() {
    // A feedback loop a -> b -> a, broken by @prev: fine.
    let yaml = "clock: {dt: 0.1, steps: 3}\nnodes:\n  - {id: t, type: ticker}\n  - {id: a, type: sum, inputs: {a: t/out, more: b/out@prev}}\n  - {id: b, type: sum, inputs: {a: a/out}}\n";
    let (log, _) = run_graph(yaml, 1);
    // Step 0: a sees t = 1 and b's initial value 100; b sees a = 102.
    // Step 1: a sees 1 and b's step-0 output 103 -> 105; b -> 106.
    assert_eq!(
        seen(&log, "a"),
        vec![
            (0, vec![1.0, 100.0]),
            (1, vec![1.0, 103.0]),
            (2, vec![1.0, 106.0])
        ]
    );
    assert_eq!(
        seen(&log, "b"),
        vec![(0, vec![102.0]), (1, vec![105.0]), (2, vec![108.0])]
    );
}

#[test]
fn optional_prev_input_without_initial_value_is_empty_at_step_0() {
    let yaml = "clock: {dt: 0.1, steps: 2}\nnodes:\n  - {id: t, type: ticker}\n  - {id: s, type: sum, inputs: {a: t/out, more: [t/out@prev]}}\n";
    let (log, _) = run_graph(yaml, 1);
    assert_eq!(seen(&log, "s"), vec![(0, vec![1.0]), (1, vec![1.0, 1.0])]);
}

#[test]
fn outputs_are_identical_with_one_and_two_threads() {
    // Two independent branches in one level run at the same time with 2 threads.
    let yaml = "clock: {dt: 0.05, steps: 20}\nnodes:\n  - {id: t, type: ticker, params: {value: {keys: [[0, 0], [1, 5]], interp: smooth}}}\n  - {id: x, type: sum, inputs: {a: t/out}}\n  - {id: y, type: sum, inputs: {a: t/out, more: [x/out@prev]}}\n  - {id: z, type: sum, inputs: {a: x/out, more: [y/out]}}\n  - {id: p, type: points}\n  - {id: l, type: lattice, params: {shape: sphere, radius: 0.01, spacing: 0.002}}\n";
    let (_, one) = run_graph(yaml, 1);
    let (_, two) = run_graph(yaml, 2);
    assert_eq!(one.len(), 20 * 6);
    assert!(one == two, "outputs differ between 1 and 2 threads");
}
