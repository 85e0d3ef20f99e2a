//! `sph/dam_break`: the issue-4 scene (graphs/dam_break.yaml): 40,960 water
//! particles at 0.05 m spacing, support radius 0.1 m, in a 4.0 × 1.6 × 3.0 m
//! tank, dt = 2 ms, timed over the first 500 steps (1 s of collapse and run-up).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Result, anyhow};
use ferroflow_engine::graph::Graph;
use ferroflow_engine::prelude::*;

use super::{BenchOptions, BenchRecord, median};

/// Records each step's wall time and the sph node's metrics.
struct Probe {
    last: Instant,
    step_ms: Vec<f64>,
    metrics: Vec<Metrics>,
}

impl Observer for Probe {
    fn name(&self) -> &str {
        "bench probe"
    }
    fn on_output(
        &mut self,
        _g: &Graph,
        _node: usize,
        _port: usize,
        _step: u64,
        _time: f64,
        value: &Arc<Stream>,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        if let Some(m) = value.as_metrics() {
            self.metrics.push(m.clone());
        }
        Ok(())
    }
    fn on_step_end(
        &mut self,
        _step: u64,
        _time: f64,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let now = Instant::now();
        self.step_ms.push((now - self.last).as_secs_f64() * 1e3);
        self.last = now;
        Ok(())
    }
}

fn mean(m: &[Metrics], name: &str) -> f64 {
    m.iter().filter_map(|x| x.get(name)).sum::<f64>() / m.len().max(1) as f64
}

fn max(m: &[Metrics], name: &str) -> f64 {
    m.iter()
        .filter_map(|x| x.get(name))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Runs the dam break and reports ms per step and the density error reached.
pub fn dam_break(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let registry = crate::run::registry();
    let steps: u64 = if opts.quick { 100 } else { 500 };
    let yaml = include_str!("../../graphs/dam_break.yaml");
    let graph = load_graph_str(yaml, "graphs/dam_break.yaml", &[], &registry)
        .map_err(|d| anyhow!("{d}"))?;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| anyhow!("{d}"))?;
    let mut probe = Probe {
        last: Instant::now(),
        step_ms: vec![],
        metrics: vec![],
    };
    let report = {
        let mut obs: [&mut dyn Observer; 1] = [&mut probe];
        probe_run(&mut engine, steps, &mut obs)?
    };
    // The solver's phase times (summary.json's `phases_s`), ms per step.
    let phase_ms = |name: &str| {
        let s = report
            .nodes
            .iter()
            .find_map(|n| n.phases_s.get(name).copied());
        s.unwrap_or(f64::NAN) * 1e3 / report.steps.max(1) as f64
    };
    let m = &probe.metrics;
    let n = m.first().and_then(|x| x.get("particles")).unwrap_or(0.0) as usize;
    let ms = median(probe.step_ms.clone());
    let outside: f64 = m.iter().filter_map(|x| x.get("outside")).sum();
    Ok(vec![
        BenchRecord::new("sph/dam_break", n, ms)
            .with("density_error", mean(m, "density_error_mean"))
            .with("max_step_density_error", max(m, "density_error_mean"))
            .with("ns_per_particle_step", ms * 1e6 / n.max(1) as f64)
            .with("mean_ms", probe.step_ms.iter().sum::<f64>() / steps as f64)
            .with("substeps_mean", mean(m, "substeps"))
            .with("density_iterations_mean", mean(m, "density_iterations"))
            .with(
                "divergence_iterations_mean",
                mean(m, "divergence_iterations"),
            )
            .with("steps", steps)
            .with("neighbours_ms", phase_ms("neighbours"))
            .with("divergence_ms", phase_ms("divergence"))
            .with("forces_ms", phase_ms("forces"))
            .with("pressure_ms", phase_ms("pressure"))
            .with("integrate_ms", phase_ms("integrate"))
            .with("outside", outside)
            .with(
                "threads",
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1),
            ),
    ])
}

fn probe_run(engine: &mut Engine, steps: u64, obs: &mut [&mut dyn Observer]) -> Result<RunReport> {
    Ok(engine.run(steps, obs, &AtomicBool::new(false))?)
}
