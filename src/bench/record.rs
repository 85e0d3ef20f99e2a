//! `record/particles_40960`: what recording adds to a step, on the SPH
//! target scene size (a 32 x 32 x 40 block of 40,960 particles, every step
//! recorded as a `foxglove.PointCloud` with positions and velocities).
//!
//! The particles come from a static `lattice`, which costs nothing itself,
//! so the figure is the recorder's own cost per step: the run with the
//! recorder (closing the file included) minus the run without.

use std::sync::atomic::AtomicBool;

use anyhow::{Result, anyhow};
use ferroflow_engine::prelude::*;
use ferroflow_engine::record::{RecordOptions, Recorder, RunInfo};

use super::{BenchOptions, BenchRecord, median, time_ms};

pub fn recording_cost(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let registry = crate::run::registry();
    let steps: u64 = if opts.quick { 20 } else { 100 };
    let yaml = format!(
        "clock: {{dt: 0.001, steps: {steps}}}\nnodes:\n  - {{id: fluid, type: lattice, params: {{shape: box, max: [0.32, 0.32, 0.4], spacing: 0.01}}}}\n"
    );
    let path = std::env::temp_dir().join(format!("ferroflow-bench-{}.mcap", std::process::id()));
    let mut failed: Option<anyhow::Error> = None;
    let mut bytes = 0u64;
    let mut run = |record: bool| {
        let graph = match load_graph_str(&yaml, "bench", &[], &registry) {
            Ok(g) => g,
            Err(d) => return failed = Some(anyhow!("{d}")),
        };
        let info = RunInfo::for_graph(&graph, steps, "bench".into());
        let mut engine = match Engine::new(graph, &registry, None) {
            Ok(e) => e,
            Err(d) => return failed = Some(anyhow!("{d}")),
        };
        let cancel = AtomicBool::new(false);
        let result = if record {
            let mut rec = match Recorder::create(&path, &info, RecordOptions::default()) {
                Ok(r) => r,
                Err(e) => return failed = Some(e.into()),
            };
            let r = engine.run(steps, &mut [&mut rec], &cancel);
            match rec.finish(Some((steps, false))) {
                Ok(s) => bytes = s.message_bytes,
                Err(e) => return failed = Some(e.into()),
            }
            r
        } else {
            engine.run(steps, &mut [], &cancel)
        };
        if let Err(e) = result {
            failed = Some(e.into());
        }
    };
    let reps = if opts.quick { 3 } else { 5 };
    let without = median(time_ms(reps, || run(false))) / steps as f64;
    let with = median(time_ms(reps, || run(true))) / steps as f64;
    let _ = std::fs::remove_file(&path);
    if let Some(e) = failed {
        return Err(e);
    }
    let particles = 32 * 32 * 40;
    let cost = (with - without).max(0.0);
    Ok(vec![
        BenchRecord::new("record/particles_40960", particles, cost)
            .with("ms_per_step_without", without)
            .with("ms_per_step_with", with)
            .with("mb_per_step", bytes as f64 / steps as f64 / 1e6)
            .with("steps", steps),
    ])
}
