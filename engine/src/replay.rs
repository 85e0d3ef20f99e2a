//! Replaying a recording: rebuild the recorded graph, let the nodes that are
//! not recomputed emit what was recorded, run the others live on those
//! recorded inputs, and optionally compare the recomputed streams with the
//! recording message by message.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::graph::{Graph, load_graph_str};
use crate::node::{Node, NodeError, ProcessContext, Registry};
use crate::record::{
    RecordError, RecordedMessage, RecordingReader, RecordingScan, RunInfo, encode, time_ns, topic,
};
use crate::run::{BoxError, Engine, Observer};
use crate::spec::did_you_mean;
use crate::stream::Stream;

/// What to replay and how.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// Node ids to run live.
    pub recompute: Vec<String>,
    /// `node.param=value` overrides (their nodes are recomputed too).
    pub set: Vec<String>,
    /// Recompute only the named nodes, not everything downstream of them.
    pub only_named: bool,
    /// Start at this simulation time, s (live nodes start fresh there).
    pub from: Option<f64>,
    /// Stop after this simulation time, s.
    pub to: Option<f64>,
    /// Replay even when a plugin library differs from the build the
    /// recording was made with (otherwise that is refused).
    pub allow_plugin_change: bool,
}

/// Why a replay cannot start.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading the recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The recorded graph (with `--set`) does not validate or build.
    #[error("the graph recorded in {} does not load with this build and these overrides:\n{message}", path.display())]
    Graph {
        /// The recording.
        path: PathBuf,
        /// The diagnostics.
        message: String,
    },
    /// A plugin library differs from the build the recording was made with.
    #[error("{}: refusing to replay with different plugin builds:\n  {}\n(rebuild the recorded plugin, or pass --allow-plugin-change to replay anyway)", path.display(), problems.join("\n  "))]
    PluginChanged {
        /// The recording.
        path: PathBuf,
        /// One line per plugin that differs or is missing.
        problems: Vec<String>,
    },
    /// A bad option.
    #[error("{0}")]
    Usage(String),
}

/// A replay ready to run.
pub struct ReplaySetup {
    /// The engine over the rebuilt graph, with playback nodes in place.
    pub engine: Engine,
    /// Steps to run (up to `--to` and the end of the recording).
    pub steps: u64,
    /// First step that live nodes run and that is recorded (`--from`).
    pub from_step: u64,
    /// Ids of the nodes that run live, in graph order.
    pub live: Vec<String>,
    /// The metadata for the replay's own recording.
    pub info: RunInfo,
    /// What a pass over the recording found (truncation, topics).
    pub scan: RecordingScan,
    /// Checks recomputed streams against the recording.
    pub verifier: Verifier,
    /// Things the user should know (a plugin library that changed).
    pub warnings: Vec<String>,
}

/// The recorded graph with relative `plugins:` paths made absolute against
/// the directory they resolved against when it was recorded (the replay
/// runs from anywhere). Returns the text unchanged when it has none.
fn with_absolute_plugin_paths(yaml: &str, graph_dir: &Path) -> String {
    let Ok(mut doc) = serde_yaml::from_str::<serde_yaml::Value>(yaml) else {
        return yaml.to_string();
    };
    let Some(list) = doc.get_mut("plugins").and_then(|p| p.as_sequence_mut()) else {
        return yaml.to_string();
    };
    for entry in list.iter_mut() {
        if let Some(p) = entry.as_str()
            && Path::new(p).is_relative()
            && !graph_dir.as_os_str().is_empty()
        {
            *entry = serde_yaml::Value::String(graph_dir.join(p).display().to_string());
        }
    }
    serde_yaml::to_string(&doc).unwrap_or_else(|_| yaml.to_string())
}

/// Reads a recording forward one step at a time; shared by the playback
/// nodes and the verifier (steps only move forward).
pub struct PlaybackSource {
    reader: RecordingReader,
    step: Option<u64>,
    current: HashMap<String, RecordedMessage>,
    lookahead: Option<RecordedMessage>,
}

impl PlaybackSource {
    fn open(path: &Path) -> Result<PlaybackSource, RecordError> {
        Ok(PlaybackSource {
            reader: RecordingReader::open(path)?,
            step: None,
            current: HashMap::new(),
            lookahead: None,
        })
    }

    /// Makes the messages of `step` current (messages are in step order).
    fn advance_to(&mut self, step: u64) -> Result<(), RecordError> {
        if self.step == Some(step) {
            return Ok(());
        }
        self.current.clear();
        self.step = Some(step);
        loop {
            let m = match self.lookahead.take() {
                Some(m) => m,
                None => match self.reader.next_message()? {
                    Some(m) => m,
                    None => return Ok(()),
                },
            };
            if m.step < step {
                continue;
            }
            if m.step > step {
                self.lookahead = Some(m);
                return Ok(());
            }
            self.current.insert(m.channel.topic.clone(), m);
        }
    }

    fn take(&mut self, topic: &str) -> Option<RecordedMessage> {
        self.current.remove(topic)
    }
}

type Shared = Arc<Mutex<PlaybackSource>>;

fn lock(s: &Shared) -> std::sync::MutexGuard<'_, PlaybackSource> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// Emits a node's recorded outputs at their recorded steps.
struct PlaybackNode {
    source: Shared,
    /// Topic per output port.
    topics: Vec<String>,
    ports: Vec<String>,
    /// The real node, for the values `@prev` consumers see at step 0.
    original: Box<dyn Node>,
}

impl Node for PlaybackNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let messages: Vec<(usize, RecordedMessage)> = {
            let mut s = lock(&self.source);
            s.advance_to(ctx.step)
                .map_err(|e| NodeError::Failed(format!("{e:#}")))?;
            self.topics
                .iter()
                .enumerate()
                .filter_map(|(p, t)| s.take(t).map(|m| (p, m)))
                .collect()
        };
        for (p, m) in messages {
            let value = m.decode().map_err(|e| {
                NodeError::Failed(format!(
                    "recorded `{}` at step {}: {e}",
                    self.topics[p], m.step
                ))
            })?;
            ctx.emit(&self.ports[p], value);
        }
        Ok(())
    }

    fn initial(&mut self, port: &str) -> Option<Stream> {
        self.original.initial(port)
    }
}

/// A live node that starts at `from_step` (`--from`).
struct Gated {
    inner: Box<dyn Node>,
    from_step: u64,
}

impl Node for Gated {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        if ctx.step < self.from_step {
            return Ok(());
        }
        self.inner.process(ctx)
    }
    fn initial(&mut self, port: &str) -> Option<Stream> {
        self.inner.initial(port)
    }
    fn finish(&mut self, ctx: &crate::node::FinishContext<'_>) -> Result<(), NodeError> {
        self.inner.finish(ctx)
    }
    fn phase_seconds(&self) -> Vec<(String, f64)> {
        self.inner.phase_seconds()
    }
}

/// The nodes that run live: the named ones and (unless `only_named`)
/// everything that consumes their outputs, directly or not, through same-step
/// or `@prev` edges.
pub fn live_nodes(graph: &Graph, named: &BTreeSet<usize>, only_named: bool) -> Vec<bool> {
    let mut live = vec![false; graph.nodes.len()];
    for &i in named {
        live[i] = true;
    }
    if only_named {
        return live;
    }
    loop {
        let mut changed = false;
        for (i, n) in graph.nodes.iter().enumerate() {
            if !live[i] && n.inputs.iter().flatten().any(|c| live[c.node]) {
                live[i] = true;
                changed = true;
            }
        }
        if !changed {
            return live;
        }
    }
}

/// The first step at or after `t` seconds.
fn step_at_or_after(t: f64, dt: f64) -> u64 {
    (t / dt - 1e-9).ceil().max(0.0) as u64
}

/// Reads the recording at `path`, rebuilds its graph from `registry` with
/// `opts.set`, and makes the engine of the replay.
pub fn prepare(
    path: &Path,
    registry: &Registry,
    opts: &ReplayOptions,
    out_dir: Option<&Path>,
    command_line: String,
) -> Result<ReplaySetup, ReplayError> {
    let scan = RecordingScan::scan(path)?;
    let run = scan.run.clone().ok_or_else(|| RecordError::NotARun {
        path: path.to_path_buf(),
        message: "no `ferroflow.run` metadata record: this MCAP file was not written by ferroflow"
            .into(),
    })?;
    for s in &opts.set {
        if s.starts_with("clock.") {
            return Err(ReplayError::Usage(format!(
                "--set {s}: a replay keeps the recorded clock; choose the time span with --from and --to"
            )));
        }
    }
    let name = format!("{} (recorded graph)", path.display());
    let yaml = with_absolute_plugin_paths(&run.graph_yaml, Path::new(&run.graph_dir));
    let mut graph =
        load_graph_str(&yaml, &name, &opts.set, registry).map_err(|d| ReplayError::Graph {
            path: path.to_path_buf(),
            message: d.to_string(),
        })?;
    graph.graph_dir = PathBuf::from(&run.graph_dir);
    let mut warnings = Vec::new();
    if let Err(problems) = crate::plugin::compare_plugin_builds(&run.plugins, &graph.plugins) {
        if !opts.allow_plugin_change {
            return Err(ReplayError::PluginChanged {
                path: path.to_path_buf(),
                problems,
            });
        }
        warnings.extend(problems.into_iter().map(|p| {
            format!("{p}; replaying anyway (--allow-plugin-change), recomputed nodes may differ")
        }));
    }
    let ids: Vec<&str> = graph.nodes.iter().map(|n| n.id.as_str()).collect();
    let mut named = BTreeSet::new();
    let set_nodes = opts.set.iter().filter_map(|s| s.split(['.', '=']).next());
    for id in opts.recompute.iter().map(String::as_str).chain(set_nodes) {
        let i = graph.node_index(id).ok_or_else(|| {
            ReplayError::Usage(format!(
                "the recorded graph has no node `{id}`{}; its nodes are: {}",
                did_you_mean(id, &ids),
                ids.join(", ")
            ))
        })?;
        named.insert(i);
    }
    let live = live_nodes(&graph, &named, opts.only_named);

    // Live nodes read recorded outputs of the others: those must be there.
    let recorded: HashSet<&str> = scan.topics.iter().map(|t| t.topic.as_str()).collect();
    for (i, n) in graph.nodes.iter().enumerate().filter(|(i, _)| live[*i]) {
        for (pi, conns) in n.inputs.iter().enumerate() {
            for c in conns.iter().filter(|c| !live[c.node]) {
                let producer = &graph.nodes[c.node];
                let t = topic(producer.id.as_str(), &producer.info.outputs[c.port].name);
                if !recorded.contains(t.as_str()) && n.info.inputs[pi].required {
                    return Err(ReplayError::Usage(format!(
                        "node `{}` runs live and reads `{t}`, which is not in the recording; add `{}` to --recompute",
                        graph.nodes[i].id, producer.id
                    )));
                }
            }
        }
    }

    let dt = graph.spec.clock.dt;
    let mut steps = scan.steps();
    if let Some(to) = opts.to {
        steps = steps.min((to / dt + 1e-9).floor().max(0.0) as u64 + 1);
    }
    let from_step = opts.from.map_or(0, |t| step_at_or_after(t, dt));
    if from_step >= steps.max(1) && steps > 0 {
        return Err(ReplayError::Usage(format!(
            "--from {} s is past the recording's end (step {} of {steps})",
            opts.from.unwrap_or(0.0),
            from_step
        )));
    }

    let built = graph
        .instantiate(registry, out_dir)
        .map_err(|d| ReplayError::Graph {
            path: path.to_path_buf(),
            message: d.to_string(),
        })?;
    let source: Shared = Arc::new(Mutex::new(PlaybackSource::open(path)?));
    let nodes: Vec<Box<dyn Node>> = built
        .into_iter()
        .enumerate()
        .map(|(i, original)| -> Box<dyn Node> {
            let g = &graph.nodes[i];
            if live[i] {
                if from_step > 0 {
                    Box::new(Gated {
                        inner: original,
                        from_step,
                    })
                } else {
                    original
                }
            } else {
                Box::new(PlaybackNode {
                    source: source.clone(),
                    topics: g
                        .info
                        .outputs
                        .iter()
                        .map(|p| topic(g.id.as_str(), &p.name))
                        .collect(),
                    ports: g.info.outputs.iter().map(|p| p.name.clone()).collect(),
                    original,
                })
            }
        })
        .collect();
    let live_ids: Vec<String> = graph
        .nodes
        .iter()
        .zip(&live)
        .filter(|(_, l)| **l)
        .map(|(n, _)| n.id.to_string())
        .collect();
    let mut info = RunInfo::for_graph(&graph, steps, command_line);
    info.replay_of = path.display().to_string();
    info.recomputed = live_ids.join(",");
    let live_topics: HashSet<String> = graph
        .nodes
        .iter()
        .zip(&live)
        .filter(|(_, l)| **l)
        .flat_map(|(n, _)| n.info.outputs.iter().map(|p| topic(n.id.as_str(), &p.name)))
        .filter(|t| recorded.contains(t.as_str()))
        .collect();
    let verifier = Verifier {
        source,
        live_topics,
        from_step,
        compared: 0,
        first: None,
    };
    Ok(ReplaySetup {
        warnings,
        engine: Engine::with_nodes(graph, nodes, out_dir),
        steps,
        from_step,
        live: live_ids,
        info,
        scan,
        verifier,
    })
}

/// The first place a recomputed stream differs from the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// Topic.
    pub topic: String,
    /// Step.
    pub step: u64,
    /// What differs.
    pub what: String,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "`{}` differs at step {}: {}",
            self.topic, self.step, self.what
        )
    }
}

/// Compares every recomputed message with the recorded one of the same
/// topic and step (encoded bytes: float32 bit for bit).
pub struct Verifier {
    source: Shared,
    live_topics: HashSet<String>,
    from_step: u64,
    compared: u64,
    first: Option<Difference>,
}

impl Verifier {
    /// Messages compared so far.
    pub fn compared(&self) -> u64 {
        self.compared
    }
    /// The first difference, if any.
    pub fn first_difference(&self) -> Option<&Difference> {
        self.first.as_ref()
    }
    fn differ(&mut self, topic: &str, step: u64, what: String) {
        if self.first.is_none() {
            self.first = Some(Difference {
                topic: topic.to_string(),
                step,
                what,
            });
        }
    }
}

impl Observer for Verifier {
    fn name(&self) -> &str {
        "verification"
    }

    fn on_output(
        &mut self,
        graph: &Graph,
        node: usize,
        port: usize,
        step: u64,
        time: f64,
        value: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        let g = &graph.nodes[node];
        let t = topic(g.id.as_str(), &g.info.outputs[port].name);
        if step < self.from_step || !self.live_topics.contains(&t) {
            return Ok(());
        }
        // Only what the recorder kept can be compared (`record: {every: ...}`).
        let kept = g.recorded[port]
            && g.record_every
                .is_none_or(|e| e.due(step, graph.spec.clock.dt));
        if !kept {
            return Ok(());
        }
        let recorded = {
            let mut s = lock(&self.source);
            s.advance_to(step)?;
            s.take(&t)
        };
        self.compared += 1;
        let Some(rec) = recorded else {
            self.differ(
                &t,
                step,
                "recomputed a message the recording does not have".into(),
            );
            return Ok(());
        };
        let now = encode(value, time_ns(time), &t)?;
        if now != rec.data {
            let what = match rec.decode() {
                Ok(old) => describe_difference(&old, value),
                Err(e) => format!("the recorded message does not decode ({e})"),
            };
            self.differ(&t, step, what);
        }
        Ok(())
    }

    fn on_step_end(&mut self, step: u64, _time: f64) -> Result<(), BoxError> {
        if step < self.from_step {
            return Ok(());
        }
        let mut s = lock(&self.source);
        s.advance_to(step)?;
        let mut missing: Vec<String> = s
            .current
            .keys()
            .filter(|t| self.live_topics.contains(*t))
            .cloned()
            .collect();
        drop(s);
        missing.sort();
        if let Some(t) = missing.first() {
            self.differ(
                t,
                step,
                "recorded, but the recompute produced no message".into(),
            );
        }
        Ok(())
    }
}

/// The first metric that differs (by name, bit for bit), or one that only
/// one side has.
fn metrics_difference(a: &crate::stream::Metrics, b: &crate::stream::Metrics) -> Option<String> {
    let changed = a.values.iter().find_map(|(name, x)| {
        let y = b.get(name)?;
        (x.to_bits() != y.to_bits()).then(|| format!("{name}: recorded {x:?}, now {y:?}"))
    });
    let names = |m: &crate::stream::Metrics| -> Vec<String> {
        m.values.iter().map(|(n, _)| n.clone()).collect()
    };
    let (an, bn) = (names(a), names(b));
    changed
        .or_else(|| {
            let gone: Vec<&str> = an
                .iter()
                .filter(|n| !bn.contains(n))
                .map(|n| n.as_str())
                .collect();
            (!gone.is_empty()).then(|| format!("recorded, but not recomputed: {}", gone.join(", ")))
        })
        .or_else(|| {
            let new: Vec<&str> = bn
                .iter()
                .filter(|n| !an.contains(n))
                .map(|n| n.as_str())
                .collect();
            (!new.is_empty()).then(|| format!("recomputed, but not recorded: {}", new.join(", ")))
        })
        .or_else(|| (an != bn).then(|| "the same metrics in another order".to_string()))
}

/// Says where two values of one topic first differ.
pub fn describe_difference(old: &Stream, new: &Stream) -> String {
    fn vecs(name: &str, a: &[glam::Vec3], b: &[glam::Vec3]) -> Option<String> {
        if a.len() != b.len() {
            return Some(format!(
                "{name}: {} values recorded, {} now",
                a.len(),
                b.len()
            ));
        }
        let i = a
            .iter()
            .zip(b)
            .position(|(x, y)| x.to_array().map(f32::to_bits) != y.to_array().map(f32::to_bits))?;
        Some(format!("{name}[{i}]: recorded {}, now {}", a[i], b[i]))
    }
    fn floats(name: &str, a: &[f32], b: &[f32]) -> Option<String> {
        if a.len() != b.len() {
            return Some(format!(
                "{name}: {} values recorded, {} now",
                a.len(),
                b.len()
            ));
        }
        let i = a
            .iter()
            .zip(b)
            .position(|(x, y)| x.to_bits() != y.to_bits())?;
        Some(format!("{name}[{i}]: recorded {}, now {}", a[i], b[i]))
    }
    let found = match (old, new) {
        (Stream::Particles(a), Stream::Particles(b)) => {
            vecs("positions", &a.positions, &b.positions)
                .or_else(|| vecs("velocities", &a.velocities, &b.velocities))
                .or_else(|| floats("densities", &a.densities, &b.densities))
                .or_else(|| floats("pressures", &a.pressures, &b.pressures))
        }
        (Stream::VectorField(a), Stream::VectorField(b)) => vecs(&a.name, &a.values, &b.values)
            .or_else(|| vecs("positions", &a.positions, &b.positions)),
        (Stream::ScalarField(a), Stream::ScalarField(b)) => floats(&a.name, &a.values, &b.values)
            .or_else(|| vecs("positions", &a.positions, &b.positions)),
        (Stream::Mesh(a), Stream::Mesh(b)) => vecs("vertices", &a.vertices, &b.vertices)
            .or_else(|| vecs("normals", &a.normals, &b.normals))
            .or_else(|| {
                (a.triangles != b.triangles).then(|| {
                    format!(
                        "triangles: {} recorded, {} now",
                        a.triangles.len(),
                        b.triangles.len()
                    )
                })
            }),
        (Stream::Metrics(a), Stream::Metrics(b)) => metrics_difference(a, b),
        _ => None,
    };
    found.unwrap_or_else(|| "the encoded messages differ".into())
}
