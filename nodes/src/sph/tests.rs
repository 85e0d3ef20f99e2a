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
    let inputs: Vec<Vec<Arc<Stream>>> = vec![vec![], vec![]];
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

#[test]
fn dam_break_debug() {
    let yaml = "surface_tension: 0\nspacing: 0.05\nsupport_radius: 0.1\ncontainer: {kind: box, min: [0,0,0], max: [1.0, 0.4, 1.0]}\nfluid: {shape: box, min: [0,0,0], max: [0.4,0.4,0.8]}\n";
    let p = params(yaml);
    let mut node = SphNode::build(&p).unwrap();
    let (parts, m) = run(&mut node, &p, 500, 0.002);
    for (i, x) in m.iter().enumerate().step_by(10) {
        eprintln!("{i}: {:?}", x.values);
    }
    let c = node.container;
    assert!(parts.positions.iter().all(|x| c.contains(*x)));
    assert_eq!(metric_max(&m, "outside"), 0.0);
}

#[test]
fn dam_break_probe() {
    let yaml = "surface_tension: 0\nmax_substeps: 4\nspacing: 0.05\nsupport_radius: 0.1\ncontainer: {kind: box, min: [0,0,0], max: [1.0, 0.4, 1.0]}\nfluid: {shape: box, min: [0,0,0], max: [0.4,0.4,0.8]}\n";
    let p = params(yaml);
    let mut node = SphNode::build(&p).unwrap();
    let info = info();
    let inputs: Vec<Vec<Arc<Stream>>> = vec![vec![], vec![]];
    for step in 0..300 {
        let mut outputs = vec![];
        let mut ctx = ProcessContext::manual(&info, &p, &inputs, &mut outputs, step, 0.002);
        node.process(&mut ctx).unwrap();
        let parts = outputs[0].take().unwrap();
        let parts = parts.as_particles().unwrap();
        let m = outputs[1].take().unwrap();
        let m = m.as_metrics().unwrap();
        if step >= 180 && step % 5 == 0 {
            let mut idx: Vec<usize> = (0..parts.len()).collect();
            idx.sort_by(|a, b| {
                parts.velocities[*b]
                    .length()
                    .total_cmp(&parts.velocities[*a].length())
            });
            eprintln!("step {step} {:?}", m.values);
            for &i in &idx[..3] {
                eprintln!(
                    "   rho {:.1} x {:.3} v {:.2} p {:.0}",
                    parts.densities[i], parts.positions[i], parts.velocities[i], parts.pressures[i]
                );
            }
        }
    }
}
