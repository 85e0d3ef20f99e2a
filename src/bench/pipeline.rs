//! `pipeline/ferrofluid`: the coupled step of graphs/ferrofluid.yaml (sph +
//! magnet field + magnetization + Kelvin force fed back `@prev`): a layer
//! 10 mm deep at 1 mm spacing in a square box (64 × 64 mm at 40,960
//! particles), the magnet at its closest approach of Fig. 9 (20 mm below the
//! floor), run long enough for the fluid to heap over the magnet (300 steps;
//! 20 with `--quick`), so the magnetization solve and the force are as busy
//! as they get.
//!
//! Figures: `median_ms` and `mean_ms` per step (the first three steps, cold,
//! left out of both), each node's mean ms per step (`<node>_ms`, all steps),
//! the magnetization's `evaluations_per_step` and its fast sum's load, and
//! the accuracy of what the coupled step computes: at three steps spread
//! over the run (one with `--quick`) the same particles are solved again with
//! the direct sum to a relative residual of 1e-6, and `h_error` and
//! `force_error` are the relative RMS errors of the run's H and Kelvin force
//! density against that reference (whatever the step reuses from earlier
//! steps counts in them).
//!
//! `pipeline/ferrofluid_growth` runs the same scene at 10,240 and 163,840
//! particles (footprint 32 × 32 and 128 × 128 mm; no accuracy check), for the
//! cost's growth with N. `FF_STEPS` overrides the step count (the first
//! 3 steps start the solve cold and are not timed: a run of 3 or fewer has
//! NaN for its times) and `FF_CHECKS` (e.g. `140,141,142`) the steps
//! checked; a value that does not parse is an error. The magnetization node
//! takes the parameters of graphs/ferrofluid.yaml (`theta`, `m2l_theta`,
//! `rebuild_distance` read from it); for tuning, `FF_MAG_PARAMS` adds parameters to it (YAML
//! flow mapping entries, e.g. `theta: 0.22, inner_theta: 0.6`; a key there
//! replaces the graph's).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Result, anyhow};
use ferroflow_engine::prelude::*;
use ferroflow_nodes::force::{ForceSettings, kelvin_force};
use ferroflow_nodes::magnetization::solve::{Law, Preconditioner, SolveSettings, solve};
use ferroflow_nodes::magnetization::tree::rms_relative_error;
use ferroflow_nodes::magnetization::{DipoleSum, Method};

use super::{BenchOptions, BenchRecord, median};

const GRAPH: &str = "
clock: { dt: 0.001, steps: STEPS }
nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid
      spacing: 0.001
      xsph: 0.05
      container: { kind: box, min: [-HALF, -HALF, 0], max: [HALF, HALF, 0.02] }
      fluid: { shape: box, min: [-HALF, -HALF, 0], max: [HALF, HALF, 0.0100001] }
    inputs: { force: force/force@prev }
  - id: magnet
    type: dipole_magnets
    params: { magnets: [ { position: [0, 0, -0.02], moment: [0, 0, 2.0] } ] }
    inputs: { particles: sph/particles }
  - id: magnetization
    type: magnetization
    params: { law: langevin, susceptibility: 1.5, saturation: 30000MAG_EXTRA }
    inputs: { particles: sph/particles, h0: [magnet/h0] }
  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
";

/// The magnetization law of [`GRAPH`].
const LAW: Law = Law::Langevin {
    chi0: 1.5,
    ms: 30000.0,
};
/// The magnetization node's default smoothing (× V^(1/3)).
const MAG_SMOOTHING: f64 = 1.5;
/// The force node's default kernel radius (× spacing).
const FORCE_SMOOTHING: f64 = 2.0;

/// Streams of one step kept for the accuracy check.
#[derive(Default)]
struct Snapshot {
    step: u64,
    particles: Option<Arc<Stream>>,
    h0: Option<Arc<Stream>>,
    h: Option<Arc<Stream>>,
    m: Option<Arc<Stream>>,
    force: Option<Arc<Stream>>,
    /// The magnetization's `tree_rebuilt` at this step.
    rebuilt: Option<f64>,
}

/// Times each step, counts the magnetization's evaluations and keeps the
/// streams of the steps to check.
struct Watch {
    particles: usize,
    last: Instant,
    step_ms: Vec<f64>,
    evaluations: Vec<f64>,
    direct_per_particle: Vec<f64>,
    check_steps: Vec<u64>,
    snapshots: Vec<Snapshot>,
}

impl Observer for Watch {
    fn name(&self) -> &str {
        "pipeline bench"
    }
    fn on_output(
        &mut self,
        graph: &ferroflow_engine::graph::Graph,
        node: usize,
        port: usize,
        step: u64,
        _: f64,
        v: &Arc<Stream>,
    ) -> Result<(), ferroflow_engine::run::BoxError> {
        let n = &graph.nodes[node];
        let key = format!("{}/{}", n.id, n.info.outputs[port].name);
        if key == "magnetization/metrics"
            && let Some(m) = v.as_metrics()
        {
            for (name, value) in &m.values {
                match name.as_str() {
                    "evaluations" => self.evaluations.push(*value),
                    "direct_sources_per_particle" => self.direct_per_particle.push(*value),
                    _ => {}
                }
            }
        }
        if let Some(p) = v.as_particles() {
            self.particles = p.len();
        }
        if !self.check_steps.contains(&step) {
            return Ok(());
        }
        if self.snapshots.last().is_none_or(|s| s.step != step) {
            self.snapshots.push(Snapshot {
                step,
                ..Default::default()
            });
        }
        let s = self.snapshots.last_mut().expect("pushed above");
        if key == "magnetization/metrics" {
            s.rebuilt = v.as_metrics().and_then(|m| m.get("tree_rebuilt"));
        }
        let slot = match key.as_str() {
            "sph/particles" => &mut s.particles,
            "magnet/h0" => &mut s.h0,
            "magnetization/h" => &mut s.h,
            "magnetization/m" => &mut s.m,
            "force/force" => &mut s.force,
            _ => return Ok(()),
        };
        *slot = Some(v.clone());
        Ok(())
    }
    fn on_step_end(&mut self, _: u64, _: f64) -> Result<(), ferroflow_engine::run::BoxError> {
        let now = Instant::now();
        self.step_ms.push((now - self.last).as_secs_f64() * 1e3);
        self.last = now;
        Ok(())
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Relative RMS errors of H and of the force at one snapshot against a
/// reference solve with the direct sum (relative residual 1e-6).
fn accuracy(s: &Snapshot) -> Result<(f64, f64)> {
    let missing = |what: &str| anyhow!("step {}: no `{what}` captured", s.step);
    let p = s
        .particles
        .as_deref()
        .and_then(Stream::as_particles)
        .ok_or_else(|| missing("sph/particles"))?;
    let field = |v: &Option<Arc<Stream>>, what: &str| {
        v.as_deref()
            .and_then(Stream::as_vector_field)
            .map(|f| f.values.clone())
            .ok_or_else(|| missing(what))
    };
    let h0 = field(&s.h0, "magnet/h0")?;
    let h_run = field(&s.h, "magnetization/h")?;
    let m_run = field(&s.m, "magnetization/m")?;
    let f_run = field(&s.force, "force/force")?;
    let volume = p.particle_volume() as f64;
    let smoothing = (MAG_SMOOTHING * volume.cbrt()) as f32;
    let mut sum = DipoleSum::new(&p.positions, smoothing, Method::Direct);
    // Started from the run's solution: the reference converges to its own
    // tolerance whatever the start.
    let mut m = m_run.clone();
    let mut h = h_run.clone();
    let settings = SolveSettings {
        tolerance: 1e-6,
        max_iterations: 400,
        volume,
    };
    let rep = solve(
        &mut sum,
        None,
        LAW,
        &h0,
        &mut m,
        &mut h,
        &settings,
        Preconditioner::block_jacobi(),
    );
    if !rep.converged {
        return Err(anyhow!(
            "step {}: the reference solve stopped at residual {:.2e}",
            s.step,
            rep.residual
        ));
    }
    let volumes: Vec<f32> = p
        .densities
        .iter()
        .map(|rho| {
            if *rho > 0.0 {
                p.mass / rho
            } else {
                p.particle_volume()
            }
        })
        .collect();
    let f_ref = kelvin_force(
        &p.positions,
        &volumes,
        &h,
        &m,
        &ForceSettings {
            radius: FORCE_SMOOTHING * p.spacing as f64,
            correct: true,
        },
    );
    Ok((
        rms_relative_error(&h_run, &h),
        rms_relative_error(&f_run, &f_ref),
    ))
}

/// Runs the coupled scene with a layer `side` × `side` particles across.
fn run_scene(side: usize, steps: u64, checks: &[u64], name: &str) -> Result<BenchRecord> {
    let registry = crate::run::registry();
    let half = side as f64 * 0.0005 + 1e-7;
    let yaml = GRAPH
        .replace("STEPS", &steps.to_string())
        .replace("HALF", &format!("{half}"))
        .replace("MAG_EXTRA", &mag_extra());
    let graph = load_graph_str(&yaml, name, &[], &registry).map_err(|d| anyhow!("{d}"))?;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| anyhow!("{d}"))?;
    let mut watch = Watch {
        particles: 0,
        last: Instant::now(),
        step_ms: Vec::new(),
        evaluations: Vec::new(),
        direct_per_particle: Vec::new(),
        check_steps: checks.to_vec(),
        snapshots: Vec::new(),
    };
    let report = engine.run(steps, &mut [&mut watch], &AtomicBool::new(false))?;
    // The first steps start the solve cold; time the warm ones.
    let warm = watch.step_ms.split_off(watch.step_ms.len().min(3));
    let mut rec = BenchRecord::new(name, watch.particles, median(warm.clone()))
        .with("mean_ms", mean(&warm))
        .with("steps", report.steps)
        .with("threads", rayon::current_num_threads() as u64)
        .with("evaluations_per_step", mean(&watch.evaluations))
        .with(
            "direct_sources_per_particle",
            watch
                .direct_per_particle
                .last()
                .copied()
                .unwrap_or(f64::NAN),
        );
    for n in &report.nodes {
        rec = rec.with(&format!("{}_ms", n.id), n.mean_ms);
    }
    if !watch.snapshots.is_empty() {
        let mut h_err: f64 = 0.0;
        let mut f_err: f64 = 0.0;
        let mut at = Vec::new();
        for s in &watch.snapshots {
            let (h, f) = accuracy(s)?;
            at.push(serde_json::json!({
                "step": s.step,
                "h_error": h,
                "force_error": f,
                "tree_rebuilt": s.rebuilt,
            }));
            h_err = h_err.max(h);
            f_err = f_err.max(f);
        }
        rec = rec
            .with("h_error", h_err)
            .with("force_error", f_err)
            .with("accuracy_at", serde_json::Value::Array(at));
    }
    Ok(rec)
}

/// The run's steps: `FF_STEPS`, else 20 with `--quick` and 300 without.
fn steps(opts: &BenchOptions) -> Result<u64> {
    match super::env_value::<u64>("FF_STEPS", "a whole number of steps")? {
        Some(0) => Err(anyhow!("FF_STEPS `0`: expected at least 1 step")),
        Some(n) => Ok(n),
        None => Ok(if opts.quick { 20 } else { 300 }),
    }
}

/// `pipeline/ferrofluid` at 40,960 particles, with its accuracy figures.
pub fn ferrofluid(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let steps = steps(opts)?;
    // Three steps spread over the run (the last one only with --quick).
    let checks: Vec<u64> = match super::env_list("FF_CHECKS", "step numbers")? {
        Some(list) => list,
        None if opts.quick => vec![steps - 1],
        None => vec![steps / 3, 2 * steps / 3, steps - 1],
    };
    if let Some(late) = checks.iter().find(|&&c| c >= steps) {
        return Err(anyhow!(
            "FF_CHECKS: step {late} is past the run's last step, {} (steps are numbered from 0)",
            steps - 1
        ));
    }
    Ok(vec![run_scene(64, steps, &checks, "pipeline/ferrofluid")?])
}

/// `pipeline/ferrofluid_growth`: the same at 10,240 and 163,840 particles.
pub fn growth(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    let steps = steps(opts)?;
    [32, 128]
        .into_iter()
        .map(|side| run_scene(side, steps, &[], "pipeline/ferrofluid"))
        .collect()
}

/// `FF_MAG_PARAMS`, as entries to append to the magnetization's parameters.
fn mag_extra() -> String {
    let extra = std::env::var("FF_MAG_PARAMS").unwrap_or_default();
    mag_params(&extra)
}

/// The tree parameters of graphs/ferrofluid.yaml's magnetization that the
/// bench takes (the rest of [`GRAPH`]'s magnetization is the graph's too).
const GRAPH_TREE_PARAMS: [&str; 3] = ["theta", "m2l_theta", "rebuild_distance"];

/// Those of [`GRAPH_TREE_PARAMS`] that graphs/ferrofluid.yaml sets, as
/// (name, value).
fn graph_tree_params() -> Vec<(&'static str, f64)> {
    let g: serde_yaml::Value = serde_yaml::from_str(include_str!("../../graphs/ferrofluid.yaml"))
        .expect("graphs/ferrofluid.yaml is YAML (its own tests parse it)");
    let node = g["nodes"]
        .as_sequence()
        .and_then(|n| n.iter().find(|n| n["id"] == "magnetization"));
    GRAPH_TREE_PARAMS
        .iter()
        .filter_map(|&k| Some((k, node?["params"][k].as_f64()?)))
        .collect()
}

/// The magnetization parameters the bench adds to [`GRAPH`]: the tree
/// parameters of graphs/ferrofluid.yaml and `extra` (YAML flow mapping
/// entries), whose keys replace the graph's.
fn mag_params(extra: &str) -> String {
    let given: Vec<&str> = extra
        .split(',')
        .filter_map(|e| e.split_once(':'))
        .map(|(k, _)| k.trim())
        .collect();
    let mut out = String::new();
    for (k, v) in graph_tree_params() {
        if !given.contains(&k) {
            out.push_str(&format!(", {k}: {v}"));
        }
    }
    if !extra.trim().is_empty() {
        out.push_str(", ");
        out.push_str(extra);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_takes_the_default_graphs_tree_parameters_unless_told_otherwise() {
        let g: serde_yaml::Value =
            serde_yaml::from_str(include_str!("../../graphs/ferrofluid.yaml")).unwrap();
        let node = g["nodes"]
            .as_sequence()
            .unwrap()
            .iter()
            .find(|n| n["id"] == "magnetization")
            .unwrap();
        let value = |k: &str| node["params"][k].as_f64().unwrap();
        let (theta, m2l, rebuild) = (
            value("theta"),
            value("m2l_theta"),
            value("rebuild_distance"),
        );
        let tail = format!("m2l_theta: {m2l}, rebuild_distance: {rebuild}");
        assert_eq!(mag_params(""), format!(", theta: {theta}, {tail}"));
        assert_eq!(
            mag_params("inner_theta: 0.6"),
            format!(", theta: {theta}, {tail}, inner_theta: 0.6")
        );
        assert_eq!(
            mag_params("inner_theta: 0.6, theta: 0.22"),
            format!(", {tail}, inner_theta: 0.6, theta: 0.22")
        );
        assert_eq!(
            mag_params(" m2l_theta: 0.5,theta: 0.3"),
            format!(", rebuild_distance: {rebuild},  m2l_theta: 0.5,theta: 0.3")
        );
    }
}
