//! The step scheduler: runs a validated graph through time.
//!
//! Each step runs the due nodes level by level (topological order of the
//! same-step edges); the nodes of one level run at once on rayon's pool.
//! A consumer sees the latest value of each input (so a slower stream keeps
//! its last value), or last step's value through an `@prev` edge. Values
//! are handed over as `Arc<Stream>`. Observers (recording, progress) see
//! every output in a fixed order, so a run is deterministic whatever the
//! thread count.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::Serialize;

use crate::graph::Graph;
use crate::node::{FinishContext, Node, NodeError, ProcessContext, Registry};
use crate::spec::Diagnostics;
use crate::stream::Stream;

/// Boxed error from an observer.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// One node's work in a level: its index, the node, and its inputs by port.
type NodeJob<'a> = (usize, &'a mut Box<dyn Node>, Vec<Vec<Arc<Stream>>>);

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A node failed.
    #[error("node `{node}` (type `{node_type}`) failed at step {step} (t = {time} s)")]
    Node {
        /// Node id.
        node: String,
        /// Node type.
        node_type: String,
        /// Step.
        step: u64,
        /// Simulation time, s.
        time: f64,
        /// The node's error.
        #[source]
        source: NodeError,
    },
    /// A node produced NaN or infinity.
    #[error("node `{node}` produced a non-finite value on output `{port}` at step {step}: {what}")]
    NonFinite {
        /// Node id.
        node: String,
        /// Output port.
        port: String,
        /// Step.
        step: u64,
        /// Which value.
        what: String,
    },
    /// An observer (the recorder, say) failed.
    #[error("{what} failed at step {step}")]
    Observer {
        /// Which observer.
        what: String,
        /// Step.
        step: u64,
        /// The cause.
        #[source]
        source: BoxError,
    },
}

/// Sees everything a run produces.
pub trait Observer {
    /// Name used in error messages (`recording`).
    fn name(&self) -> &str;
    /// Called before step 0.
    fn on_start(&mut self, _graph: &Graph, _steps: u64) -> Result<(), BoxError> {
        Ok(())
    }
    /// Called for each output of each node that ran, in node then port order.
    fn on_output(
        &mut self,
        _graph: &Graph,
        _node: usize,
        _port: usize,
        _step: u64,
        _time: f64,
        _value: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        Ok(())
    }
    /// Called after every node of a step has run.
    fn on_step_end(&mut self, _step: u64, _time: f64) -> Result<(), BoxError> {
        Ok(())
    }
}

/// Cost of one node over a run.
#[derive(Clone, Debug, Serialize)]
pub struct NodeStats {
    /// Node id.
    pub id: String,
    /// Node type.
    pub node_type: String,
    /// Times it ran.
    pub calls: u64,
    /// Wall time inside `process`, s.
    pub total_s: f64,
    /// Mean wall time per call, ms.
    pub mean_ms: f64,
    /// Share of the run's wall time.
    pub share: f64,
    /// Wall time of the node's own phases over the run, s (see
    /// [`Node::phase_seconds`]); empty for most nodes.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub phases_s: BTreeMap<String, f64>,
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// Steps completed.
    pub steps: u64,
    /// Simulation time reached, s.
    pub sim_time: f64,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// Wall time spent in observers (recording, progress), s.
    pub observer_s: f64,
    /// Stopped by a cancel request (Ctrl-C) before the last step.
    pub cancelled: bool,
    /// Per-node cost, in graph order.
    pub nodes: Vec<NodeStats>,
}

/// Calls `f` on every observer in order; the first failure names its observer.
fn notify(
    observers: &mut [&mut dyn Observer],
    step: u64,
    mut f: impl FnMut(&mut dyn Observer) -> Result<(), BoxError>,
) -> Result<(), EngineError> {
    for o in observers.iter_mut() {
        f(&mut **o).map_err(|source| EngineError::Observer {
            what: o.name().to_string(),
            step,
            source,
        })?;
    }
    Ok(())
}

/// A graph with its nodes built, ready to run.
pub struct Engine {
    graph: Graph,
    nodes: Vec<Box<dyn Node>>,
    out_dir: Option<PathBuf>,
}

impl Engine {
    /// Builds every node of `graph` from `registry`.
    pub fn new(
        graph: Graph,
        registry: &Registry,
        out_dir: Option<&Path>,
    ) -> Result<Engine, Diagnostics> {
        let nodes = graph.instantiate(registry, out_dir)?;
        Ok(Engine {
            graph,
            nodes,
            out_dir: out_dir.map(Path::to_path_buf),
        })
    }

    /// Uses nodes built elsewhere (one per graph node, in order), for replay.
    pub fn with_nodes(graph: Graph, nodes: Vec<Box<dyn Node>>, out_dir: Option<&Path>) -> Engine {
        assert_eq!(graph.nodes.len(), nodes.len(), "one node per graph node");
        Engine {
            graph,
            nodes,
            out_dir: out_dir.map(Path::to_path_buf),
        }
    }

    /// The graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Runs `steps` steps (or until `cancel` is set, finishing the current step).
    pub fn run(
        &mut self,
        steps: u64,
        observers: &mut [&mut dyn Observer],
        cancel: &AtomicBool,
    ) -> Result<RunReport, EngineError> {
        let started = Instant::now();
        let graph = &self.graph;
        let dt = graph.spec.clock.dt;
        let n = graph.nodes.len();
        let mut latest: Vec<Vec<Option<Arc<Stream>>>> = graph
            .nodes
            .iter()
            .map(|g| vec![None; g.info.outputs.len()])
            .collect();
        for (i, g) in graph.nodes.iter().enumerate() {
            for (p, port) in g.info.outputs.iter().enumerate() {
                latest[i][p] = self.nodes[i].initial(&port.name).map(Arc::new);
            }
        }
        let mut last_run: Vec<Option<u64>> = vec![None; n];
        let mut calls = vec![0u64; n];
        let mut busy = vec![Duration::ZERO; n];
        let mut observer_time = Duration::ZERO;
        notify(observers, 0, |o| o.on_start(graph, steps))?;
        let mut done = 0;
        let mut cancelled = false;
        let mut failure = None;
        'steps: for step in 0..steps {
            if cancel.load(Ordering::SeqCst) {
                cancelled = true;
                break;
            }
            let time = step as f64 * dt;
            let _step_span = tracing::debug_span!("step", step).entered();
            let prev = latest.clone();
            for level in &graph.levels {
                // Gather the due nodes of this level and their inputs.
                let mut jobs: Vec<(usize, Vec<Vec<Arc<Stream>>>)> = Vec::new();
                for &i in level {
                    let g = &graph.nodes[i];
                    if !g.every.due(step, dt) {
                        continue;
                    }
                    let inputs: Vec<Vec<Arc<Stream>>> = g
                        .inputs
                        .iter()
                        .map(|conns| {
                            conns
                                .iter()
                                .filter_map(|c| {
                                    let src = if c.prev { &prev } else { &latest };
                                    src[c.node][c.port].clone()
                                })
                                .collect()
                        })
                        .collect();
                    let ready = g
                        .info
                        .inputs
                        .iter()
                        .zip(&inputs)
                        .all(|(p, v)| !p.required || !v.is_empty());
                    if ready {
                        jobs.push((i, inputs));
                    } else {
                        tracing::debug!(node = %g.id, step, "skipped: a required input has no value yet");
                    }
                }
                // Run them; each job owns its node exclusively.
                let mut slots: Vec<Option<&mut Box<dyn Node>>> =
                    self.nodes.iter_mut().map(Some).collect();
                let mut work: Vec<_> = jobs
                    .into_iter()
                    .map(|(i, inputs)| {
                        (
                            i,
                            slots[i].take().expect("each node once per level"),
                            inputs,
                        )
                    })
                    .collect();
                let out_dir = self.out_dir.as_deref();
                let last = &last_run;
                let run_one = |(i, node, inputs): &mut NodeJob<'_>| {
                    let g = &graph.nodes[*i];
                    let _span = tracing::info_span!("node", node = %g.id, step).entered();
                    let mut outputs = vec![None; g.info.outputs.len()];
                    let elapsed = last[*i].map_or(dt, |l| (step - l) as f64 * dt);
                    let mut ctx = ProcessContext {
                        step,
                        time,
                        dt,
                        elapsed,
                        info: &g.info,
                        params: &g.params,
                        inputs: inputs.as_slice(),
                        outputs: &mut outputs,
                        out_dir,
                    };
                    let t0 = Instant::now();
                    let r = node.process(&mut ctx);
                    (r, outputs, t0.elapsed())
                };
                let results: Vec<_> = if work.len() > 1 {
                    work.par_iter_mut().map(run_one).collect()
                } else {
                    work.iter_mut().map(run_one).collect()
                };
                for ((i, _, _), (r, outputs, took)) in work.iter().zip(results) {
                    let i = *i;
                    let g = &graph.nodes[i];
                    calls[i] += 1;
                    busy[i] += took;
                    last_run[i] = Some(step);
                    if let Err(source) = r {
                        failure = Some(EngineError::Node {
                            node: g.id.to_string(),
                            node_type: g.info.name.clone(),
                            step,
                            time,
                            source,
                        });
                        break 'steps;
                    }
                    for (p, out) in outputs.into_iter().enumerate() {
                        let Some(value) = out else { continue };
                        if let Some(what) = value.first_non_finite() {
                            failure = Some(EngineError::NonFinite {
                                node: g.id.to_string(),
                                port: g.info.outputs[p].name.clone(),
                                step,
                                what,
                            });
                            break 'steps;
                        }
                        let t0 = Instant::now();
                        let r = notify(observers, step, |o| {
                            o.on_output(graph, i, p, step, time, &value)
                        });
                        observer_time += t0.elapsed();
                        if let Err(e) = r {
                            failure = Some(e);
                            break 'steps;
                        }
                        latest[i][p] = Some(value);
                    }
                }
            }
            let t0 = Instant::now();
            let r = notify(observers, step, |o| o.on_step_end(step, time));
            observer_time += t0.elapsed();
            if let Err(e) = r {
                failure = Some(e);
                break 'steps;
            }
            done = step + 1;
        }
        let sim_time = done as f64 * dt;
        let fctx = FinishContext {
            steps: done,
            time: sim_time,
            out_dir: self.out_dir.as_deref(),
        };
        for (i, node) in self.nodes.iter_mut().enumerate() {
            if let Err(source) = node.finish(&fctx) {
                let g = &self.graph.nodes[i];
                failure.get_or_insert(EngineError::Node {
                    node: g.id.to_string(),
                    node_type: g.info.name.clone(),
                    step: done,
                    time: sim_time,
                    source,
                });
            }
        }
        if let Some(e) = failure {
            return Err(e);
        }
        let wall = started.elapsed().as_secs_f64();
        let nodes = self
            .graph
            .nodes
            .iter()
            .enumerate()
            .map(|(i, g)| NodeStats {
                id: g.id.to_string(),
                node_type: g.info.name.clone(),
                calls: calls[i],
                total_s: busy[i].as_secs_f64(),
                mean_ms: if calls[i] > 0 {
                    busy[i].as_secs_f64() * 1e3 / calls[i] as f64
                } else {
                    0.0
                },
                share: if wall > 0.0 {
                    busy[i].as_secs_f64() / wall
                } else {
                    0.0
                },
                phases_s: self.nodes[i].phase_seconds().into_iter().collect(),
            })
            .collect();
        Ok(RunReport {
            steps: done,
            sim_time,
            wall_s: wall,
            observer_s: observer_time.as_secs_f64(),
            cancelled,
            nodes,
        })
    }
}
