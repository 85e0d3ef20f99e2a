//! Recording every stream of a run to one MCAP file, and reading it back.
//!
//! The [`Recorder`] is an [`Observer`]: the engine hands it every output of
//! every node in a fixed order; it passes the shared values to a writer
//! thread that encodes them ([`codec`]) and writes zstd-compressed chunks, so
//! recording overlaps the simulation. Topic `/<node id>/<port>`, log and
//! publish time = simulation time in ns, sequence = step. Chunks end only at
//! step boundaries (at the first step end after `flush_bytes` of messages,
//! and at the end of the run), so a file cut anywhere reads back whole steps
//! up to its last complete chunk ([`reader`]).

pub mod codec;
pub mod reader;

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

use crate::graph::Graph;
use crate::run::{BoxError, Observer};
use crate::stream::Stream;

pub use codec::{CodecError, SchemaDesc, decode, encode, schema_for, time_ns};
pub use reader::{ChannelInfo, RecordedMessage, RecordingReader, RecordingScan, TopicStats};

/// Name of the metadata record describing the run.
pub const RUN_METADATA: &str = "ferroflow.run";
/// Name of the metadata record written when a run ends normally or is interrupted.
pub const END_METADATA: &str = "ferroflow.end";
/// File name of a run's recording inside its output directory.
pub const RECORDING_FILE: &str = "run.mcap";

/// Topic of output `port` of node `node`.
pub fn topic(node: &str, port: &str) -> String {
    format!("/{node}/{port}")
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create recording {}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Writing failed (disk full, I/O error).
    #[error("cannot write recording {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
    /// A value could not be encoded.
    #[error("cannot record `{topic}` at step {step}")]
    Encode {
        /// Topic.
        topic: String,
        /// Step.
        step: u64,
        /// The cause.
        #[source]
        source: CodecError,
    },
    /// Reading failed.
    #[error("cannot read recording {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The file is not an MCAP file at all (empty, or another format).
    #[error("{}: {message}", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What it is instead.
        message: String,
    },
    /// The file is an MCAP file but not one ferroflow wrote.
    #[error("{}: {message}", path.display())]
    NotARun {
        /// The file.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// The writer thread stopped unexpectedly.
    #[error("the recording thread of {} stopped", path.display())]
    Thread {
        /// The file.
        path: PathBuf,
    },
}

/// What a recording says about the run that made it (the `ferroflow.run` metadata record).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The graph after `--set` overrides, as YAML.
    pub graph_yaml: String,
    /// Graph file it came from, as given.
    pub graph_file: String,
    /// `ferroflow_engine::VERSION` of the writer.
    pub engine_version: String,
    /// The graph's seed.
    pub seed: u64,
    /// Engine step, s.
    pub dt: f64,
    /// Steps the run was asked for.
    pub steps: u64,
    /// The command line that made the recording.
    pub command_line: String,
    /// Directory the graph's relative paths (`plugins:`) resolved against, absolute.
    pub graph_dir: String,
    /// The plugin libraries the graph used (name, version, path, BLAKE3), as JSON.
    pub plugins: Vec<crate::plugin::PluginIdentity>,
    /// For a replay: the recording it replayed and the nodes it recomputed.
    pub replay_of: String,
    /// See `replay_of`.
    pub recomputed: String,
}

impl RunInfo {
    /// The metadata for `graph` (with its resolved YAML, seed and clock).
    pub fn for_graph(graph: &Graph, steps: u64, command_line: String) -> RunInfo {
        RunInfo {
            graph_yaml: graph.spec.resolved_yaml.clone(),
            graph_file: graph.spec.source.file.clone(),
            engine_version: crate::VERSION.to_string(),
            seed: graph.spec.clock.seed,
            dt: graph.spec.clock.dt,
            steps,
            command_line,
            graph_dir: std::fs::canonicalize(&graph.graph_dir)
                .unwrap_or_else(|_| graph.graph_dir.clone())
                .display()
                .to_string(),
            plugins: graph.plugins.clone(),
            ..Default::default()
        }
    }

    fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("graph_yaml".into(), self.graph_yaml.clone());
        m.insert("graph_file".into(), self.graph_file.clone());
        m.insert("engine_version".into(), self.engine_version.clone());
        m.insert("seed".into(), self.seed.to_string());
        m.insert("dt".into(), self.dt.to_string());
        m.insert("steps".into(), self.steps.to_string());
        m.insert("command_line".into(), self.command_line.clone());
        m.insert("graph_dir".into(), self.graph_dir.clone());
        m.insert(
            "plugins".into(),
            serde_json::to_string(&self.plugins).expect("identities serialize"),
        );
        if !self.replay_of.is_empty() {
            m.insert("replay_of".into(), self.replay_of.clone());
            m.insert("recomputed".into(), self.recomputed.clone());
        }
        m
    }

    fn from_map(m: &BTreeMap<String, String>) -> RunInfo {
        let s = |k: &str| m.get(k).cloned().unwrap_or_default();
        RunInfo {
            graph_yaml: s("graph_yaml"),
            graph_file: s("graph_file"),
            engine_version: s("engine_version"),
            seed: s("seed").parse().unwrap_or(0),
            dt: s("dt").parse().unwrap_or(0.0),
            steps: s("steps").parse().unwrap_or(0),
            command_line: s("command_line"),
            graph_dir: s("graph_dir"),
            plugins: serde_json::from_str(&s("plugins")).unwrap_or_default(),
            replay_of: s("replay_of"),
            recomputed: s("recomputed"),
        }
    }
}

/// How the recorder writes.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// End a chunk (and flush the file) at the first step end after this many
    /// bytes of messages; 0 = after every step that produced data.
    pub flush_bytes: u64,
    /// zstd level (1 = fastest; 0 = zstd's default, 3).
    pub compression_level: u32,
    /// Record only messages of steps at or after this one (replay `--from`).
    pub from_step: u64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            flush_bytes: 1 << 20,
            compression_level: 1,
            from_step: 0,
        }
    }
}

/// What a finished recording holds.
#[derive(Clone, Debug, Serialize)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Bytes of message data (before compression).
    pub message_bytes: u64,
    /// Size of the file, bytes.
    pub file_bytes: u64,
}

enum Job {
    Start(Vec<Vec<Option<TopicDesc>>>),
    Message {
        node: usize,
        port: usize,
        step: u64,
        time: f64,
        value: Arc<Stream>,
    },
    StepEnd,
    Finish(Option<(u64, bool)>),
}

#[derive(Clone)]
struct TopicDesc {
    topic: String,
    node_type: String,
    unit: String,
}

/// Records a run: an [`Observer`] writing `/<node>/<port>` channels to an MCAP file.
pub struct Recorder {
    path: PathBuf,
    tx: Option<SyncSender<Job>>,
    thread: Option<JoinHandle<Result<RecordSummary, RecordError>>>,
    from_step: u64,
    recorded: Vec<Vec<bool>>,
}

impl Recorder {
    /// Creates `path` (replacing a file there), writes the header and the
    /// run metadata, and starts the writer thread.
    pub fn create(
        path: &Path,
        info: &RunInfo,
        options: RecordOptions,
    ) -> Result<Recorder, RecordError> {
        let create = |source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        };
        let write = |source| RecordError::Write {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(create)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.compression_level)
            // One compression thread: the simulation has the cores; and the
            // chunks are small enough that zstd's workers would not help.
            .compression_threads(0)
            .profile("ferroflow")
            // Chunks end at step boundaries only (see `flush_bytes`).
            .chunk_size(None)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(write)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.into(),
                metadata: info.to_map(),
            })
            .map_err(write)?;
        // Make the header and metadata visible (and fail now on a full disk).
        writer.flush().map_err(write)?;
        let (tx, rx) = sync_channel(16);
        let thread_path = path.to_path_buf();
        let flush_bytes = options.flush_bytes;
        let thread = std::thread::Builder::new()
            .name("ferroflow-recorder".into())
            .spawn(move || write_loop(writer, rx, thread_path, flush_bytes))
            .map_err(create)?;
        Ok(Recorder {
            path: path.to_path_buf(),
            tx: Some(tx),
            thread: Some(thread),
            from_step: options.from_step,
            recorded: Vec::new(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the end record (`end` = steps completed and whether the run was
    /// interrupted; `None` after a failed run), finishes the file (chunk
    /// indexes, summary) and returns what it holds, or the first error of the
    /// writer thread.
    pub fn finish(mut self, end: Option<(u64, bool)>) -> Result<RecordSummary, RecordError> {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Job::Finish(end));
        }
        self.join()
    }

    fn join(&mut self) -> Result<RecordSummary, RecordError> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(RecordError::Thread {
                    path: self.path.clone(),
                })
            }),
            None => Err(RecordError::Thread {
                path: self.path.clone(),
            }),
        }
    }

    fn send(&mut self, job: Job) -> Result<(), BoxError> {
        let sent = match &self.tx {
            Some(tx) => tx.send(job).is_ok(),
            None => false,
        };
        if sent {
            return Ok(());
        }
        // The writer thread stopped: report why.
        match self.join() {
            Err(e) => Err(Box::new(e)),
            Ok(_) => Err(Box::new(RecordError::Thread {
                path: self.path.clone(),
            })),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Not finished explicitly (a panic, an early return): close the file anyway.
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}

impl Observer for Recorder {
    fn name(&self) -> &str {
        "recording"
    }

    fn on_start(&mut self, graph: &Graph, _steps: u64) -> Result<(), BoxError> {
        let topics = graph
            .nodes
            .iter()
            .map(|n| {
                n.info
                    .outputs
                    .iter()
                    .zip(&n.recorded)
                    .map(|(p, &rec)| {
                        rec.then(|| TopicDesc {
                            topic: topic(n.id.as_str(), &p.name),
                            node_type: n.info.name.clone(),
                            unit: p.unit.clone(),
                        })
                    })
                    .collect()
            })
            .collect();
        self.recorded = graph.nodes.iter().map(|n| n.recorded.clone()).collect();
        self.send(Job::Start(topics))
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
        if step < self.from_step || !self.recorded[node][port] {
            return Ok(());
        }
        if let Some(every) = graph.nodes[node].record_every
            && !every.due(step, graph.spec.clock.dt)
        {
            return Ok(());
        }
        self.send(Job::Message {
            node,
            port,
            step,
            time,
            value: value.clone(),
        })
    }

    fn on_step_end(&mut self, _step: u64, _time: f64) -> Result<(), BoxError> {
        self.send(Job::StepEnd)
    }
}

/// A channel as the writer thread knows it.
struct OpenChannel {
    id: u16,
    /// What a new value must share with the channel's earlier ones (schema
    /// and channel metadata); a change opens a new channel on the same topic.
    signature: String,
}

fn signature(value: &Stream) -> String {
    match value {
        Stream::Particles(p) => format!("{:08x}/{:08x}", p.spacing.to_bits(), p.mass.to_bits()),
        Stream::Metrics(m) => m
            .values
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join("\u{1f}"),
        other => other.stream_type().name().to_string(),
    }
}

fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    rx: Receiver<Job>,
    path: PathBuf,
    flush_bytes: u64,
) -> Result<RecordSummary, RecordError> {
    let write = |source| RecordError::Write {
        path: path.clone(),
        source,
    };
    let mut topics: Vec<Vec<Option<TopicDesc>>> = Vec::new();
    let mut channels: HashMap<(usize, usize), OpenChannel> = HashMap::new();
    let mut pending = 0u64;
    let mut messages = 0u64;
    let mut message_bytes = 0u64;
    let mut end = None;
    // A closed channel without `Finish` (the recorder was dropped) still closes the file.
    while let Ok(job) = rx.recv() {
        match job {
            Job::Start(t) => topics = t,
            Job::Message {
                node,
                port,
                step,
                time,
                value,
            } => {
                let Some(desc) = topics
                    .get(node)
                    .and_then(|t| t.get(port))
                    .and_then(Option::as_ref)
                else {
                    continue;
                };
                let sig = signature(&value);
                let id = match channels.get(&(node, port)) {
                    Some(c) if c.signature == sig => c.id,
                    _ => {
                        let schema = schema_for(&value);
                        let schema_id = writer
                            .add_schema(&schema.name, &schema.encoding, &schema.data)
                            .map_err(write)?;
                        let mut meta = BTreeMap::new();
                        meta.insert(
                            codec::META_STREAM_TYPE.to_string(),
                            value.stream_type().name().to_string(),
                        );
                        meta.insert("ferroflow.node_type".to_string(), desc.node_type.clone());
                        if !desc.unit.is_empty() {
                            meta.insert(codec::META_UNIT.to_string(), desc.unit.clone());
                        }
                        if let Stream::Particles(p) = value.as_ref() {
                            meta.insert(codec::META_SPACING.to_string(), p.spacing.to_string());
                            meta.insert(codec::META_MASS.to_string(), p.mass.to_string());
                        }
                        let id = writer
                            .add_channel(schema_id, &desc.topic, &schema.message_encoding, &meta)
                            .map_err(write)?;
                        channels.insert((node, port), OpenChannel { id, signature: sig });
                        id
                    }
                };
                let ns = time_ns(time);
                let data =
                    encode(&value, ns, &desc.topic).map_err(|source| RecordError::Encode {
                        topic: desc.topic.clone(),
                        step,
                        source,
                    })?;
                drop(value);
                writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: id,
                            sequence: step as u32,
                            log_time: ns,
                            publish_time: ns,
                        },
                        &data,
                    )
                    .map_err(write)?;
                pending += data.len() as u64;
                messages += 1;
                message_bytes += data.len() as u64;
            }
            Job::StepEnd => {
                if pending > 0 && pending >= flush_bytes {
                    writer.flush().map_err(write)?;
                    pending = 0;
                }
            }
            Job::Finish(e) => {
                end = e;
                break;
            }
        }
    }
    if let Some((steps, cancelled)) = end {
        let mut m = BTreeMap::new();
        m.insert("steps".to_string(), steps.to_string());
        m.insert("cancelled".to_string(), cancelled.to_string());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: END_METADATA.into(),
                metadata: m,
            })
            .map_err(write)?;
    }
    writer.finish().map_err(write)?;
    let inner = writer.into_inner();
    let file = inner
        .into_inner()
        .map_err(|e| write(mcap::McapError::Io(e.into_error())))?;
    file.sync_all().map_err(|e| write(mcap::McapError::Io(e)))?;
    let file_bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
    Ok(RecordSummary {
        path,
        messages,
        message_bytes,
        file_bytes,
    })
}

#[cfg(test)]
mod tests;
