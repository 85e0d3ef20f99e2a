//! `pipeline/ferrofluid`: the coupled step of graphs/ferrofluid.yaml (sph +
//! magnet field + magnetization + Kelvin force fed back `@prev`) at 40,960
//! particles: a 64 × 64 × 10 layer at 1 mm spacing in a square dish, with
//! the magnet at its closest approach (20 mm below the floor), so the
//! magnetization solve and the force are as busy as they get in Fig. 9.

use std::sync::atomic::AtomicBool;

use anyhow::{Result, anyhow};
use ferroflow_engine::prelude::*;

use super::{BenchOptions, BenchRecord, median_ms};

const GRAPH: &str = "
clock: { dt: 0.001, steps: STEPS }
nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid
      spacing: 0.001
      xsph: 0.05
      container: { kind: box, min: [-0.032, -0.032, 0], max: [0.032, 0.032, 0.02] }
      fluid: { shape: box, min: [-0.032, -0.032, 0], max: [0.032, 0.032, 0.0100001] }
    inputs: { force: force/force@prev }
  - id: magnet
    type: dipole_magnets
    params: { magnets: [ { position: [0, 0, -0.02], moment: [0, 0, 2.0] } ] }
    inputs: { particles: sph/particles }
  - id: magnetization
    type: magnetization
    params: { law: langevin, susceptibility: 1.5, saturation: 30000 }
    inputs: { particles: sph/particles, h0: [magnet/h0] }
  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
";

/// Counts the particles the fluid emits and times each step.
struct ParticleCount(usize, std::time::Instant, Vec<f64>);

impl Observer for ParticleCount {
    fn name(&self) -> &str {
        "particle count"
    }
    fn on_output(
        &mut self,
        _: &ferroflow_engine::graph::Graph,
        _: usize,
        _: usize,
        _: u64,
        _: f64,
        v: &std::sync::Arc<Stream>,
    ) -> Result<(), ferroflow_engine::run::BoxError> {
        if let Some(p) = v.as_particles() {
            self.0 = p.len();
        }
        Ok(())
    }
    fn on_step_end(&mut self, _: u64, _: f64) -> Result<(), ferroflow_engine::run::BoxError> {
        let now = std::time::Instant::now();
        self.2.push((now - self.1).as_secs_f64() * 1e3);
        self.1 = now;
        Ok(())
    }
}

/// Measures ms per coupled step and each node's share.
pub fn ferrofluid(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let steps: u64 = if opts.quick { 10 } else { 60 };
    let registry = crate::run::registry();
    let yaml = GRAPH.replace("STEPS", &steps.to_string());
    let graph =
        load_graph_str(&yaml, "pipeline/ferrofluid", &[], &registry).map_err(|d| anyhow!("{d}"))?;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| anyhow!("{d}"))?;
    let mut count = ParticleCount(0, std::time::Instant::now(), Vec::new());
    let report = engine.run(steps, &mut [&mut count], &AtomicBool::new(false))?;
    let particles = count.0;
    // The first steps start the solve cold; time the warm ones.
    let warm = count.2.split_off(count.2.len().min(3));
    let per_step = median_ms(warm);
    let mut rec =
        BenchRecord::new("pipeline/ferrofluid", particles, per_step).with("steps", report.steps);
    for n in &report.nodes {
        rec = rec
            .with(&format!("{}_ms", n.id), n.mean_ms)
            .with(&format!("{}_share", n.id), n.share);
    }
    Ok(vec![rec])
}
