//! Test helpers: a runner for YAML graphs of built-in nodes (keeping the
//! last value of every output) and pseudo-random test data.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use ferroflow_engine::prelude::*;
use ferroflow_engine::run::BoxError;

#[derive(Default)]
struct Keep {
    last: BTreeMap<String, Arc<Stream>>,
}

impl Observer for Keep {
    fn name(&self) -> &str {
        "test observer"
    }
    fn on_output(
        &mut self,
        graph: &Graph,
        node: usize,
        port: usize,
        _step: u64,
        _time: f64,
        value: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        let g = &graph.nodes[node];
        let key = format!("{}/{}", g.id.as_str(), g.info.outputs[port].name);
        self.last.insert(key, value.clone());
        Ok(())
    }
}

/// Runs `yaml` for `steps` steps; returns the last value of each output by `node/port`.
pub fn run_graph(yaml: &str, steps: u64) -> Result<BTreeMap<String, Arc<Stream>>, String> {
    let registry = crate::registry();
    let graph = load_graph_str(yaml, "test.yaml", &[], &registry).map_err(|d| d.to_string())?;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| d.to_string())?;
    let mut keep = Keep::default();
    engine
        .run(steps, &mut [&mut keep], &AtomicBool::new(false))
        .map_err(|e| format!("{:#}", anyhow_like(&e)))?;
    Ok(keep.last)
}

fn anyhow_like(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut c = e.source();
    while let Some(x) = c {
        s.push_str(": ");
        s.push_str(&x.to_string());
        c = x.source();
    }
    s
}

/// The vector field on output `key`.
pub fn field<'a>(out: &'a BTreeMap<String, Arc<Stream>>, key: &str) -> &'a VectorField {
    out.get(key)
        .and_then(|s| s.as_vector_field())
        .unwrap_or_else(|| panic!("no vector field on {key}"))
}

/// Deterministic pseudo-random 64-bit words (SplitMix64), for test data.
pub fn splitmix64(seed: u64) -> impl FnMut() -> u64 {
    let mut s = seed;
    move || {
        s = s.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
}
