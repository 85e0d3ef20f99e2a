//! Reading a recording front to back, tolerant of a cut-off end.
//!
//! The file is streamed (constant memory, whatever its size). A chunk is
//! only yielded once it is complete and its CRC checks, so a file cut
//! mid-chunk (a run killed with SIGKILL, a full disk) reads back every
//! message up to its last complete chunk, and the reader reports where and
//! why it stopped ([`RecordingReader::truncated`]) instead of failing.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::{END_METADATA, RUN_METADATA, RecordError, RunInfo, codec};
use crate::stream::{Stream, StreamType};

/// A channel of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    /// Channel id in the file.
    pub id: u16,
    /// `/<node>/<port>`.
    pub topic: String,
    /// `protobuf` or `json`.
    pub message_encoding: String,
    /// `foxglove.PointCloud`, ...
    pub schema_name: String,
    /// `protobuf` or `jsonschema`.
    pub schema_encoding: String,
    /// Channel metadata (stream type, unit, particle spacing and mass).
    pub metadata: BTreeMap<String, String>,
    /// The stream type, when ferroflow wrote the channel.
    pub stream_type: Option<StreamType>,
}

/// One message of a recording.
#[derive(Clone, Debug)]
pub struct RecordedMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// Step (the MCAP sequence).
    pub step: u64,
    /// Simulation time, ns.
    pub log_time: u64,
    /// Encoded message.
    pub data: Vec<u8>,
}

impl RecordedMessage {
    /// Decodes the value.
    pub fn decode(&self) -> Result<Stream, codec::CodecError> {
        let ty = self.channel.stream_type.ok_or_else(|| {
            codec::CodecError::Shape(format!(
                "channel `{}` has no `{}` metadata: not written by ferroflow",
                self.channel.topic,
                codec::META_STREAM_TYPE
            ))
        })?;
        codec::decode(ty, &self.data, &self.channel.metadata)
    }
}

/// Streams the messages of a recording in file order.
pub struct RecordingReader {
    path: PathBuf,
    input: BufReader<File>,
    lr: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    run: Option<RunInfo>,
    end: Option<(u64, bool)>,
    truncated: Option<String>,
    lookahead: Option<RecordedMessage>,
    records: u64,
    done: bool,
}

enum Item {
    Message(RecordedMessage),
    Other,
}

/// Refuses, by name, a file that cannot be an MCAP recording (empty, or
/// not starting with MCAP's magic bytes), and rewinds it.
fn check_magic(path: &Path, file: &mut File, len: u64) -> Result<(), RecordError> {
    let not_mcap = |message: String| RecordError::NotMcap {
        path: path.to_path_buf(),
        message,
    };
    if len == 0 {
        return Err(not_mcap("empty file, not an MCAP recording".into()));
    }
    let mut head = Vec::with_capacity(mcap::MAGIC.len());
    let io = |e: std::io::Error| RecordError::Read {
        path: path.to_path_buf(),
        source: Box::new(e),
    };
    file.by_ref()
        .take(mcap::MAGIC.len() as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    let hex = |b: &[u8]| {
        b.iter()
            .map(|x| format!("{x:02x}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    if !mcap::MAGIC.starts_with(&head) {
        return Err(not_mcap(format!(
            "not an MCAP file (bad magic): it starts with {}, an MCAP file with {}",
            hex(&head),
            hex(mcap::MAGIC)
        )));
    }
    if head.len() < mcap::MAGIC.len() {
        return Err(not_mcap(format!(
            "the file ends inside MCAP's magic bytes ({len} of {}): it was cut off before its first record",
            mcap::MAGIC.len()
        )));
    }
    Ok(())
}

impl RecordingReader {
    /// Opens `path` and reads up to the run metadata (or the first message).
    pub fn open(path: &Path) -> Result<RecordingReader, RecordError> {
        let read = |e: std::io::Error| RecordError::Read {
            path: path.to_path_buf(),
            source: Box::new(e),
        };
        let mut file = File::open(path).map_err(read)?;
        let len = file.metadata().map_err(read)?.len();
        check_magic(path, &mut file, len)?;
        // Bounds every record (and a chunk's decompressed size) well above
        // anything this file can hold, so a chunk whose placeholder length
        // (all ones) was never filled in, in a cut-off write, is refused
        // rather than allocated.
        let limit = usize::try_from(len.saturating_mul(32).max(256 << 20)).unwrap_or(usize::MAX);
        let lr = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(limit),
        );
        let mut r = RecordingReader {
            path: path.to_path_buf(),
            input: BufReader::with_capacity(1 << 20, file),
            lr,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            run: None,
            end: None,
            truncated: None,
            lookahead: None,
            records: 0,
            done: false,
        };
        while r.run.is_none() && r.lookahead.is_none() && !r.done {
            if let Some(Item::Message(m)) = r.next_item()? {
                r.lookahead = Some(m);
            }
        }
        Ok(r)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The run metadata, if the file has it (ferroflow writes it first).
    pub fn run_info(&self) -> Option<&RunInfo> {
        self.run.as_ref()
    }

    /// Steps and whether the run was interrupted, from the end record
    /// (known once the reader has passed it; absent from a cut-off file).
    pub fn end(&self) -> Option<(u64, bool)> {
        self.end
    }

    /// Why reading stopped before the end of a complete file, if it did.
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }

    /// Channels seen so far, by id.
    pub fn channels(&self) -> Vec<Arc<ChannelInfo>> {
        let mut v: Vec<_> = self.channels.values().cloned().collect();
        v.sort_by_key(|c| c.id);
        v
    }

    /// The next message, or `None` at the end of the readable part.
    pub fn next_message(&mut self) -> Result<Option<RecordedMessage>, RecordError> {
        if let Some(m) = self.lookahead.take() {
            return Ok(Some(m));
        }
        while !self.done {
            if let Some(Item::Message(m)) = self.next_item()? {
                return Ok(Some(m));
            }
        }
        Ok(None)
    }

    /// Reads to the end, returning every remaining message.
    pub fn read_all(&mut self) -> Result<Vec<RecordedMessage>, RecordError> {
        let mut out = Vec::new();
        while let Some(m) = self.next_message()? {
            out.push(m);
        }
        Ok(out)
    }

    /// Ends reading: `why` says what was found after the readable part;
    /// `why_none` says it when nothing before it was readable (an error then).
    fn stop(&mut self, why: String, why_none: String) -> Result<Option<Item>, RecordError> {
        self.done = true;
        if self.records == 0 {
            return Err(RecordError::Read {
                path: self.path.clone(),
                source: why_none.into(),
            });
        }
        self.truncated = Some(why);
        Ok(None)
    }

    fn next_item(&mut self) -> Result<Option<Item>, RecordError> {
        loop {
            if self.done {
                return Ok(None);
            }
            let (opcode, data) = match self.lr.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Err(mcap::McapError::UnexpectedEof)) => {
                    return self.stop(
                        "the file ends inside a record (the run was cut off): read up to its last complete chunk"
                            .into(),
                        "the file ends inside its first record (the run was cut off before it wrote one)"
                            .into(),
                    );
                }
                Some(Err(e)) => {
                    return self.stop(
                        format!(
                            "unreadable data after the last complete chunk ({e}): read up to there"
                        ),
                        format!("unreadable data before the first complete record ({e})"),
                    );
                }
                Some(Ok(LinearReadEvent::ReadRequest(n))) => {
                    let buf = self.lr.insert(n);
                    let got = match self.input.read(buf) {
                        Ok(k) => k,
                        Err(e) => {
                            return Err(RecordError::Read {
                                path: self.path.clone(),
                                source: Box::new(e),
                            });
                        }
                    };
                    self.lr.notify_read(got);
                    continue;
                }
                Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                    // Messages are most of the file: take them apart here,
                    // copying the payload once (channel u16, sequence u32,
                    // log time u64, publish time u64, then the data).
                    if opcode == mcap::records::op::MESSAGE && data.len() >= 22 {
                        let channel_id = u16::from_le_bytes([data[0], data[1]]);
                        let step = u32::from_le_bytes(data[2..6].try_into().expect("4 bytes"));
                        let log_time = u64::from_le_bytes(data[6..14].try_into().expect("8 bytes"));
                        let payload = data[22..].to_vec();
                        self.records += 1;
                        let Some(channel) = self.channels.get(&channel_id) else {
                            continue;
                        };
                        return Ok(Some(Item::Message(RecordedMessage {
                            channel: channel.clone(),
                            step: step as u64,
                            log_time,
                            data: payload,
                        })));
                    }
                    (opcode, data.to_vec())
                }
            };
            let record = match mcap::parse_record(opcode, &data) {
                Ok(r) => r,
                Err(e) => {
                    return self.stop(
                        format!("a record does not parse ({e}): read up to there"),
                        format!("the first record does not parse ({e})"),
                    );
                }
            };
            self.records += 1;
            return Ok(Some(self.take(record)));
        }
    }

    fn take(&mut self, record: Record<'_>) -> Item {
        match record {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                let stream_type = c
                    .metadata
                    .get(codec::META_STREAM_TYPE)
                    .and_then(|t| StreamType::ALL.into_iter().find(|s| s.name() == t));
                self.channels.insert(
                    c.id,
                    Arc::new(ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                        schema_name,
                        schema_encoding,
                        metadata: c.metadata,
                        stream_type,
                    }),
                );
            }
            Record::Metadata(m) if m.name == RUN_METADATA => {
                self.run = Some(RunInfo::from_map(&m.metadata));
            }
            Record::Metadata(m) if m.name == END_METADATA => {
                let steps = m
                    .metadata
                    .get("steps")
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(0);
                let cancelled = m.metadata.get("cancelled").is_some_and(|s| s == "true");
                self.end = Some((steps, cancelled));
            }
            Record::Message { header, data } => {
                if let Some(channel) = self.channels.get(&header.channel_id) {
                    return Item::Message(RecordedMessage {
                        channel: channel.clone(),
                        step: header.sequence as u64,
                        log_time: header.log_time,
                        data: data.into_owned(),
                    });
                }
            }
            _ => {}
        }
        Item::Other
    }
}

/// Counts of one topic of a recording.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TopicStats {
    /// `/<node>/<port>`.
    pub topic: String,
    /// Schema name of its (last) channel.
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Stream type, when ferroflow wrote it.
    pub stream_type: Option<String>,
    /// Messages.
    pub messages: u64,
    /// Bytes of message data (before compression).
    pub bytes: u64,
    /// First and last log time, s.
    pub first_time: f64,
    /// See `first_time`.
    pub last_time: f64,
    /// First and last step.
    pub first_step: u64,
    /// See `first_step`.
    pub last_step: u64,
}

/// What a whole pass over a recording finds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RecordingScan {
    /// The file.
    pub path: PathBuf,
    /// The run metadata.
    pub run: Option<RunInfo>,
    /// Topics in order of first appearance.
    pub topics: Vec<TopicStats>,
    /// Messages in all.
    pub messages: u64,
    /// First and last log time over all messages, s.
    pub first_time: f64,
    /// See `first_time`.
    pub last_time: f64,
    /// Last step that has a message.
    pub last_step: Option<u64>,
    /// Steps completed, from the end record (absent when the run was cut off).
    pub end_steps: Option<u64>,
    /// The run was interrupted (Ctrl-C) before its last step.
    pub cancelled: bool,
    /// Why reading stopped early (a cut-off file), if it did.
    pub truncated: Option<String>,
}

impl RecordingScan {
    /// Reads `path` to the end (or to its last complete chunk).
    pub fn scan(path: &Path) -> Result<RecordingScan, RecordError> {
        let mut r = RecordingReader::open(path)?;
        let mut topics: Vec<TopicStats> = Vec::new();
        let mut index: HashMap<String, usize> = HashMap::new();
        let (mut messages, mut first, mut last, mut last_step) = (0u64, u64::MAX, 0u64, None);
        while let Some(m) = r.next_message()? {
            let c = &m.channel;
            let i = *index.entry(c.topic.clone()).or_insert_with(|| {
                topics.push(TopicStats {
                    topic: c.topic.clone(),
                    schema: c.schema_name.clone(),
                    encoding: c.message_encoding.clone(),
                    stream_type: c.stream_type.map(|t| t.name().to_string()),
                    messages: 0,
                    bytes: 0,
                    first_time: m.log_time as f64 * 1e-9,
                    last_time: 0.0,
                    first_step: m.step,
                    last_step: 0,
                });
                topics.len() - 1
            });
            let t = &mut topics[i];
            t.schema.clone_from(&c.schema_name);
            t.messages += 1;
            t.bytes += m.data.len() as u64;
            t.last_time = m.log_time as f64 * 1e-9;
            t.last_step = m.step;
            messages += 1;
            first = first.min(m.log_time);
            last = last.max(m.log_time);
            last_step = Some(last_step.map_or(m.step, |s: u64| s.max(m.step)));
        }
        Ok(RecordingScan {
            path: path.to_path_buf(),
            run: r.run_info().cloned(),
            topics,
            messages,
            first_time: if messages > 0 {
                first as f64 * 1e-9
            } else {
                0.0
            },
            last_time: last as f64 * 1e-9,
            last_step,
            end_steps: r.end().map(|e| e.0),
            cancelled: r.end().is_some_and(|e| e.1),
            truncated: r.truncated().map(str::to_string),
        })
    }

    /// Steps the recording covers: the end record's count, or one past the
    /// last step with a message in a cut-off file.
    pub fn steps(&self) -> u64 {
        self.end_steps
            .unwrap_or_else(|| self.last_step.map_or(0, |s| s + 1))
    }
}
