//! The raw graph spec as the user wrote it, read with serde_yaml, and the
//! diagnostics that point back into the file.
//!
//! Parsing is forgiving on purpose: it keeps going past a bad key or node so
//! that validation can report every error of a file at once.

mod locate;
mod prescan;
mod syntax;
mod text;

use std::fmt;
use std::path::Path;
use std::sync::Arc;

use serde::Serialize;
use serde_yaml::{Mapping, Value};

pub use locate::{Pos, SourceMap};
pub use prescan::{MAX_BYTES, MAX_DEPTH};
pub use text::{count as fmt_count, esc, num as fmt_num, vec3 as fmt_vec3};

/// One step of a path into a YAML document.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(untagged)]
pub enum Seg {
    /// A mapping key.
    Key(String),
    /// A sequence index.
    Index(usize),
}

/// A path into a YAML document (`nodes[2].params.dt`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct YamlPath(pub Vec<Seg>);

impl YamlPath {
    /// This path extended by `seg`.
    pub fn child(&self, seg: Seg) -> YamlPath {
        let mut p = self.clone();
        p.0.push(seg);
        p
    }
    /// This path extended by key `k`.
    pub fn key(&self, k: &str) -> YamlPath {
        self.child(Seg::Key(k.to_string()))
    }
    /// This path extended by index `i`.
    pub fn index(&self, i: usize) -> YamlPath {
        self.child(Seg::Index(i))
    }
    /// This path followed by `rest`.
    pub fn join(&self, rest: &YamlPath) -> YamlPath {
        let mut p = self.clone();
        p.0.extend(rest.0.iter().cloned());
        p
    }
}

impl fmt::Display for YamlPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// The candidate closest to `word`, when one is close enough to be a typo.
pub fn closest<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (strsim::levenshtein(word, c), *c))
        .filter(|(d, c)| {
            *d <= (c.len().max(word.len()) / 3).max(1) || strsim::jaro_winkler(word, c) > 0.9
        })
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// ` (did you mean `x`?)` when one of `candidates` is close to `word`, else empty.
pub fn did_you_mean(word: &str, candidates: &[&str]) -> String {
    match closest(word, candidates) {
        Some(c) => format!(" (did you mean `{c}`?)"),
        None => String::new(),
    }
}

/// One problem found in a graph, at a place in its file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Diagnostic {
    /// The file as the user named it.
    pub file: String,
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub col: usize,
    /// What is wrong, with the names the user wrote.
    pub message: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            // Not about a place in the file (it could not be read, or a --set).
            return write!(f, "{}: {}", self.file, self.message);
        }
        write!(
            f,
            "{}:{}:{}: {}",
            self.file, self.line, self.col, self.message
        )
    }
}

/// Every problem found in a graph; displayed one per line.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Diagnostics(pub Vec<Diagnostic>);

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{d}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostics {}

/// The text of a graph file and where its values are.
#[derive(Debug)]
pub struct Source {
    /// The file name as the user wrote it (or `<string>`).
    pub file: String,
    /// The YAML text.
    pub text: String,
    /// Positions of values in `text`.
    pub map: SourceMap,
}

impl Source {
    /// A diagnostic at the value at `path`.
    pub fn at(&self, path: &YamlPath, message: impl Into<String>) -> Diagnostic {
        self.at_pos(self.map.value(path), message)
    }
    /// A diagnostic at the key naming the value at `path`.
    pub fn at_key(&self, path: &YamlPath, message: impl Into<String>) -> Diagnostic {
        self.at_pos(self.map.key(path), message)
    }
    fn at_pos(&self, p: Pos, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            file: self.file.clone(),
            line: p.line,
            col: p.col,
            message: message.into(),
        }
    }
}

/// A node id as written in the graph: letters, digits, `_` and `-`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct NodeId(String);

impl NodeId {
    /// Checks the spelling of an id.
    pub fn parse(s: &str) -> Result<NodeId, String> {
        if s.is_empty() {
            return Err("node id must not be empty".into());
        }
        if !s
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(format!(
                "node id `{}` may only hold letters, digits, `_` and `-`",
                esc(s)
            ));
        }
        Ok(NodeId(s.to_string()))
    }
    /// The id.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// `clock:` — how the graph steps through time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClockSpec {
    /// Step, s (> 0).
    pub dt: f64,
    /// Number of steps, if given.
    pub steps: Option<u64>,
    /// Simulated duration, s, if given (steps = round(duration / dt)).
    pub duration: Option<f64>,
    /// Seed for every random choice of every node (default 0).
    pub seed: u64,
}

impl ClockSpec {
    /// Steps to run: `steps`, or `duration / dt` rounded to the nearest step.
    pub fn total_steps(&self) -> u64 {
        match (self.steps, self.duration) {
            (Some(n), _) => n,
            (None, Some(d)) => (d / self.dt).round().max(0.0) as u64,
            (None, None) => 0,
        }
    }
}

/// How often a node runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Every {
    /// Every N steps (1 = each step), starting at step 0.
    Steps(u64),
    /// Once per period of simulated time, s, starting at step 0.
    Period(f64),
}

impl Every {
    /// Parses `25`, `"25"`, `"1/30s"`, `"0.02s"` or `"20ms"`.
    pub fn parse(v: &Value) -> Result<Every, String> {
        let bad = || {
            format!(
                "`every` expects a whole number of steps (25) or a period in seconds (\"1/30s\", \"0.02s\", \"20ms\"), found {}",
                serde_yaml::to_string(v).unwrap_or_default().trim()
            )
        };
        if let Some(n) = v.as_u64() {
            return if n == 0 {
                Err("`every` must be at least 1 step".into())
            } else {
                Ok(Every::Steps(n))
            };
        }
        let s = v.as_str().ok_or_else(bad)?.trim();
        if let Ok(n) = s.parse::<u64>() {
            return if n == 0 {
                Err("`every` must be at least 1 step".into())
            } else {
                Ok(Every::Steps(n))
            };
        }
        let (num, scale) = if let Some(x) = s.strip_suffix("ms") {
            (x, 1e-3)
        } else if let Some(x) = s.strip_suffix('s') {
            (x, 1.0)
        } else {
            return Err(bad());
        };
        let num = num.trim();
        let secs = match num.split_once('/') {
            Some((a, b)) => {
                let a: f64 = a.trim().parse().map_err(|_| bad())?;
                let b: f64 = b.trim().parse().map_err(|_| bad())?;
                a / b
            }
            None => num.parse::<f64>().map_err(|_| bad())?,
        } * scale;
        if !(secs.is_finite() && secs > 0.0) {
            return Err(format!("`every` period must be a positive time, got {s}"));
        }
        Ok(Every::Period(secs))
    }

    /// Whether a node with this schedule runs at `step` (time `step * dt`).
    pub fn due(&self, step: u64, dt: f64) -> bool {
        match *self {
            Every::Steps(n) => step.is_multiple_of(n),
            Every::Period(p) => {
                if step == 0 {
                    return true;
                }
                // Runs on the first step at or after each multiple of the period.
                let k = |s: u64| ((s as f64 * dt) / p + 1e-9).floor() as i64;
                k(step) > k(step - 1)
            }
        }
    }
}

/// One upstream reference of an input: `node/port` or `node/port@prev`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct InputRef {
    /// Producing node id as written.
    pub node: String,
    /// Producing output port as written.
    pub port: String,
    /// `@prev`: the value from the previous step (a feedback edge).
    pub prev: bool,
    /// Where it was written.
    #[serde(skip)]
    pub path: YamlPath,
}

impl InputRef {
    /// Parses `node/port` or `node/port@prev`.
    pub fn parse(s: &str) -> Result<InputRef, String> {
        let (body, prev) = match s.split_once('@') {
            Some((b, "prev")) => (b, true),
            Some((_, other)) => {
                return Err(format!(
                    "input `{}`: unknown suffix `@{}`; the only suffix is `@prev`",
                    esc(s),
                    esc(other)
                ));
            }
            None => (s, false),
        };
        match body.split_once('/') {
            Some((n, p)) if !n.is_empty() && !p.is_empty() && !p.contains('/') => Ok(InputRef {
                node: n.to_string(),
                port: p.to_string(),
                prev,
                path: YamlPath::default(),
            }),
            _ => Err(format!(
                "input `{}` must be written `node/port` or `node/port@prev`",
                esc(s)
            )),
        }
    }
}

impl fmt::Display for InputRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}/{}{}",
            self.node,
            self.port,
            if self.prev { "@prev" } else { "" }
        )
    }
}

/// One input port's connections.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InputSpec {
    /// Input port name as written.
    pub port: String,
    /// Its sources (several only for ports that accept many).
    pub sources: Vec<InputRef>,
    /// Where the port was named.
    #[serde(skip)]
    pub path: YamlPath,
}

/// Which outputs of a node are recorded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum RecordSpec {
    /// All of them (the default).
    All,
    /// None (`record: false`).
    None,
    /// All but these ports (`record: {exclude: [port, ...]}`).
    Exclude(Vec<String>),
}

/// One entry of `nodes:`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeSpec {
    /// `id:`.
    pub id: NodeId,
    /// `type:`.
    pub type_name: String,
    /// `params:` as written (validated against the node type later).
    pub params: Value,
    /// `inputs:`.
    pub inputs: Vec<InputSpec>,
    /// `every:` (default every step).
    pub every: Every,
    /// `record:` (default all outputs).
    pub record: RecordSpec,
    /// `record: {every: ...}`: record only at steps this schedule makes due
    /// (default: every output whenever the node produces it).
    pub record_every: Option<Every>,
    /// Where the node is: `nodes[i]`.
    #[serde(skip)]
    pub path: YamlPath,
}

/// `plugins:` entry: a shared library to load.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PluginSpec {
    /// The path as written (relative paths are relative to the graph file).
    pub path: String,
    /// Where it was written.
    #[serde(skip)]
    pub yaml_path: YamlPath,
}

/// A whole graph file.
#[derive(Clone, Debug, Serialize)]
pub struct GraphSpec {
    /// `clock:`.
    pub clock: ClockSpec,
    /// `plugins:`.
    pub plugins: Vec<PluginSpec>,
    /// `nodes:`.
    pub nodes: Vec<NodeSpec>,
    /// The document after `--set` overrides, as YAML (stored in recordings).
    #[serde(skip)]
    pub resolved_yaml: String,
    /// The text and positions, for diagnostics.
    #[serde(skip)]
    pub source: Arc<Source>,
}

/// Reads a graph file; a missing or unreadable file is one diagnostic.
pub fn read_graph_file(path: &Path, overrides: &[String]) -> (Option<GraphSpec>, Vec<Diagnostic>) {
    let file = path.display().to_string();
    let unreadable = |message: String| Diagnostic {
        file: file.clone(),
        line: 0,
        col: 0,
        message,
    };
    // Refuse a huge file before reading it all.
    if let Ok(m) = std::fs::metadata(path)
        && m.len() > MAX_BYTES as u64
    {
        let msg = format!(
            "the graph file is {:.1} MiB; a graph file may be at most {} MiB",
            m.len() as f64 / (1u64 << 20) as f64,
            MAX_BYTES >> 20
        );
        return (None, vec![unreadable(msg)]);
    }
    match std::fs::read(path) {
        Ok(bytes) => match syntax::decode(&bytes, &file) {
            Ok(text) => parse_graph(text, &file, overrides),
            Err(d) => (None, vec![d]),
        },
        Err(e) => (
            None,
            vec![unreadable(format!("cannot read graph file: {e}"))],
        ),
    }
}

/// Reads a YAML file that is not a graph (a sweep file) with the graph
/// file's safeguards (size, encoding, nesting depth, repeated keys), giving
/// its value and the [`Source`] that places diagnostics in it.
pub fn read_yaml_source(path: &Path) -> Result<(Value, Arc<Source>), Diagnostic> {
    let file = path.display().to_string();
    let unreadable = |message: String| Diagnostic {
        file: file.clone(),
        line: 0,
        col: 0,
        message,
    };
    if let Ok(m) = std::fs::metadata(path)
        && m.len() > MAX_BYTES as u64
    {
        return Err(unreadable(format!(
            "the file is {:.1} MiB; at most {} MiB are read",
            m.len() as f64 / (1u64 << 20) as f64,
            MAX_BYTES >> 20
        )));
    }
    let bytes = std::fs::read(path).map_err(|e| unreadable(format!("cannot read: {e}")))?;
    let text = syntax::decode(&bytes, &file)?;
    let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
    let value = syntax::parse_yaml(text, &file)?;
    let source = Arc::new(Source {
        file,
        text: text.into(),
        map: SourceMap::build(text),
    });
    Ok((value, source))
}

/// What kind of YAML value `v` is, in words ("a list").
pub fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a list",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}

/// Parses YAML `text` (named `file` in messages), applying `--set` overrides
/// (`node.param.sub=value`, `clock.dt=value`; the value in YAML syntax).
/// Returns the spec with every part that could be read, and every problem.
pub fn parse_graph(
    text: &str,
    file: &str,
    overrides: &[String],
) -> (Option<GraphSpec>, Vec<Diagnostic>) {
    let mut diags = Vec::new();
    let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
    let mut value: Value = match syntax::parse_yaml(text, file) {
        Ok(v) => v,
        Err(d) => {
            diags.push(d);
            return (None, diags);
        }
    };
    let source = Arc::new(Source {
        file: file.into(),
        text: text.into(),
        map: SourceMap::build(text),
    });
    let root = YamlPath::default();
    for o in overrides {
        if let Err(m) = apply_override(&mut value, o) {
            diags.push(Diagnostic {
                file: "--set".into(),
                line: 0,
                col: 0,
                message: m,
            });
        }
    }
    let Some(top) = value.as_mapping() else {
        diags.push(source.at(
            &root,
            format!(
                "a graph file must be a mapping with `clock` and `nodes`, found {}",
                type_name(&value)
            ),
        ));
        return (None, diags);
    };
    check_keys(
        top,
        &["clock", "nodes", "plugins"],
        "the graph",
        &root,
        &source,
        &mut diags,
    );

    let clock = parse_clock(top.get("clock"), &root.key("clock"), &source, &mut diags);
    let plugins = parse_plugins(
        top.get("plugins"),
        &root.key("plugins"),
        &source,
        &mut diags,
    );
    let mut nodes = Vec::new();
    match top.get("nodes") {
        None => diags.push(source.at(&root, "missing `nodes`: a graph needs at least one node")),
        Some(Value::Sequence(list)) => {
            if list.is_empty() {
                diags.push(source.at(
                    &root.key("nodes"),
                    "`nodes` is empty: a graph needs at least one node",
                ));
            }
            for (i, n) in list.iter().enumerate() {
                if let Some(n) = parse_node(n, &root.key("nodes").index(i), &source, &mut diags) {
                    nodes.push(n);
                }
            }
        }
        Some(other) => diags.push(source.at(
            &root.key("nodes"),
            format!(
                "`nodes` must be a list of nodes, found {}",
                type_name(other)
            ),
        )),
    }
    let resolved_yaml = serde_yaml::to_string(&value).unwrap_or_default();
    // A bad clock is already reported; keep validating the rest against a stand-in.
    let clock = clock.unwrap_or(ClockSpec {
        dt: 1.0,
        steps: Some(0),
        duration: None,
        seed: 0,
    });
    (
        Some(GraphSpec {
            clock,
            plugins,
            nodes,
            resolved_yaml,
            source,
        }),
        diags,
    )
}

/// Reports every key of `m` not in `allowed` (with a "did you mean"), at
/// the key; `what` names the mapping in the message ("the graph").
pub fn check_keys(
    m: &Mapping,
    allowed: &[&str],
    what: &str,
    path: &YamlPath,
    src: &Source,
    diags: &mut Vec<Diagnostic>,
) {
    for k in m.keys() {
        match k.as_str() {
            Some(s) if allowed.contains(&s) => {}
            Some(s) => diags.push(src.at_key(
                &path.key(s),
                format!(
                    "unknown key `{}` in {what}{}; expected one of: {}",
                    esc(s),
                    did_you_mean(s, allowed),
                    allowed.join(", ")
                ),
            )),
            None => diags.push(src.at(path, format!("keys of {what} must be strings"))),
        }
    }
}

fn parse_clock(
    v: Option<&Value>,
    path: &YamlPath,
    src: &Source,
    diags: &mut Vec<Diagnostic>,
) -> Option<ClockSpec> {
    let Some(v) = v else {
        diags.push(src.at(
            &YamlPath::default(),
            "missing `clock`: give at least `clock: { dt: SECONDS, steps: N }`",
        ));
        return None;
    };
    let Some(m) = v.as_mapping() else {
        diags.push(src.at(
            path,
            format!("`clock` must be a mapping, found {}", type_name(v)),
        ));
        return None;
    };
    check_keys(
        m,
        &["dt", "steps", "duration", "seed"],
        "`clock`",
        path,
        src,
        diags,
    );
    let before = diags.len();
    let dt = match m.get("dt").map(|d| (d, d.as_f64())) {
        None => {
            diags.push(src.at(path, "missing `clock.dt` (the step, in seconds)"));
            0.0
        }
        Some((_, Some(dt))) if dt > 0.0 && dt.is_finite() => dt,
        Some((d, _)) => {
            diags.push(src.at(
                &path.key("dt"),
                format!(
                    "`clock.dt` must be a positive number of seconds, got {}",
                    show(d)
                ),
            ));
            0.0
        }
    };
    let steps = match m.get("steps") {
        None => None,
        Some(s) => match s.as_u64() {
            Some(n) => Some(n),
            None => {
                diags.push(src.at(
                    &path.key("steps"),
                    format!("`clock.steps` must be a whole number >= 0, got {}", show(s)),
                ));
                None
            }
        },
    };
    let duration = match m.get("duration") {
        None => None,
        Some(d) => match d.as_f64() {
            Some(x) if x >= 0.0 && x.is_finite() => Some(x),
            _ => {
                diags.push(src.at(
                    &path.key("duration"),
                    format!(
                        "`clock.duration` must be a number of seconds >= 0, got {}",
                        show(d)
                    ),
                ));
                None
            }
        },
    };
    if m.contains_key("steps") && m.contains_key("duration") {
        // At the second of the two as written: that is the one to remove or keep.
        let (first, second) = {
            let (s, d) = (
                src.map.key(&path.key("steps")),
                src.map.key(&path.key("duration")),
            );
            if s <= d {
                ("steps", "duration")
            } else {
                ("duration", "steps")
            }
        };
        diags.push(src.at_key(
            &path.key(second),
            format!(
                "`clock` gives both `{first}` and `{second}`: give one (steps = duration / dt)"
            ),
        ));
    }
    let seed = match m.get("seed") {
        None => 0,
        Some(s) => s.as_u64().unwrap_or_else(|| {
            diags.push(src.at(
                &path.key("seed"),
                format!("`clock.seed` must be a whole number >= 0, got {}", show(s)),
            ));
            0
        }),
    };
    (diags.len() == before).then_some(ClockSpec {
        dt,
        steps,
        duration,
        seed,
    })
}

/// A value as the user wrote it, briefly: strings quoted, numbers short.
pub fn show(v: &Value) -> String {
    match v {
        Value::String(s) => format!("{s:?}"),
        Value::Number(n) => n.as_f64().map(fmt_num).unwrap_or_else(|| n.to_string()),
        _ => serde_yaml::to_string(v)
            .unwrap_or_default()
            .trim()
            .to_string(),
    }
}

fn parse_plugins(
    v: Option<&Value>,
    path: &YamlPath,
    src: &Source,
    diags: &mut Vec<Diagnostic>,
) -> Vec<PluginSpec> {
    let mut out = Vec::new();
    match v {
        None | Some(Value::Null) => {}
        Some(Value::Sequence(list)) => {
            for (i, p) in list.iter().enumerate() {
                match p.as_str() {
                    Some(s) => out.push(PluginSpec {
                        path: s.to_string(),
                        yaml_path: path.index(i),
                    }),
                    None => diags.push(src.at(
                        &path.index(i),
                        format!(
                            "a plugin is the path of a shared library, found {}",
                            type_name(p)
                        ),
                    )),
                }
            }
        }
        Some(other) => diags.push(src.at(
            path,
            format!(
                "`plugins` must be a list of library paths, found {}",
                type_name(other)
            ),
        )),
    }
    out
}

fn parse_node(
    v: &Value,
    path: &YamlPath,
    src: &Source,
    diags: &mut Vec<Diagnostic>,
) -> Option<NodeSpec> {
    let Some(m) = v.as_mapping() else {
        diags.push(src.at(
            path,
            format!(
                "a node must be a mapping with `id` and `type`, found {}",
                type_name(v)
            ),
        ));
        return None;
    };
    check_keys(
        m,
        &["id", "type", "params", "inputs", "every", "record"],
        "a node",
        path,
        src,
        diags,
    );
    let id = match m.get("id") {
        None => {
            diags.push(src.at(path, "node without `id`"));
            None
        }
        Some(Value::String(s)) => NodeId::parse(s)
            .map_err(|e| diags.push(src.at(&path.key("id"), e)))
            .ok(),
        Some(other) => {
            diags.push(src.at(
                &path.key("id"),
                format!("node `id` must be a string, found {}", type_name(other)),
            ));
            None
        }
    };
    let type_name_ = match m.get("type") {
        None => {
            let who = id
                .as_ref()
                .map(|i| format!("node `{i}`"))
                .unwrap_or_else(|| "node".into());
            diags.push(src.at(path, format!("{who} has no `type`")));
            None
        }
        Some(Value::String(s)) => Some(s.clone()),
        Some(other) => {
            diags.push(src.at(
                &path.key("type"),
                format!("node `type` must be a string, found {}", type_name(other)),
            ));
            None
        }
    };
    let params = m.get("params").cloned().unwrap_or(Value::Null);
    let mut inputs = Vec::new();
    match m.get("inputs") {
        None | Some(Value::Null) => {}
        Some(Value::Mapping(im)) => {
            for (k, v) in im {
                let Some(port) = k.as_str() else {
                    diags.push(src.at(&path.key("inputs"), "input port names must be strings"));
                    continue;
                };
                let ppath = path.key("inputs").key(port);
                let mut sources = Vec::new();
                let mut one = |s: &Value, p: YamlPath, diags: &mut Vec<Diagnostic>| match s
                    .as_str()
                    .map(InputRef::parse)
                {
                    Some(Ok(mut r)) => {
                        r.path = p;
                        sources.push(r);
                    }
                    Some(Err(e)) => diags.push(src.at(&p, e)),
                    None => diags.push(src.at(
                        &p,
                        format!(
                            "input `{port}` must name `node/port`, found {}",
                            type_name(s)
                        ),
                    )),
                };
                match v {
                    Value::Sequence(list) if list.is_empty() => diags.push(src.at(
                        &ppath,
                        format!(
                            "input `{}` lists no source: give `node/port` or a list of them, or leave the input out",
                            esc(port)
                        ),
                    )),
                    Value::Sequence(list) => {
                        for (i, s) in list.iter().enumerate() {
                            one(s, ppath.index(i), diags);
                        }
                    }
                    s => one(s, ppath.clone(), diags),
                }
                inputs.push(InputSpec {
                    port: port.to_string(),
                    sources,
                    path: ppath,
                });
            }
        }
        Some(other) => diags.push(src.at(
            &path.key("inputs"),
            format!(
                "`inputs` must map input ports to `node/port`, found {}",
                type_name(other)
            ),
        )),
    }
    let every = match m.get("every") {
        None => Every::Steps(1),
        Some(e) => Every::parse(e).unwrap_or_else(|msg| {
            diags.push(src.at(&path.key("every"), msg));
            Every::Steps(1)
        }),
    };
    let (record, record_every) = parse_record(m.get("record"), &path.key("record"), src, diags);
    Some(NodeSpec {
        id: id?,
        type_name: type_name_?,
        params,
        inputs,
        every,
        record,
        record_every,
        path: path.clone(),
    })
}

/// Reads `record:`: `true`, `false`, or `{exclude: [port, ...], every: N | "1/30s"}`.
fn parse_record(
    v: Option<&Value>,
    path: &YamlPath,
    src: &Source,
    diags: &mut Vec<Diagnostic>,
) -> (RecordSpec, Option<Every>) {
    let expected = "`record` must be true, false or {exclude: [port, ...], every: N | \"1/30s\"}";
    match v {
        None | Some(Value::Bool(true)) => (RecordSpec::All, None),
        Some(Value::Bool(false)) => (RecordSpec::None, None),
        Some(Value::Mapping(r)) => {
            check_keys(r, &["exclude", "every"], "`record`", path, src, diags);
            let spec = match r.get("exclude") {
                None => RecordSpec::All,
                Some(Value::Sequence(list)) => {
                    let mut ports = Vec::new();
                    for (i, p) in list.iter().enumerate() {
                        match p.as_str() {
                            Some(s) => ports.push(s.to_string()),
                            None => diags.push(src.at(
                                &path.key("exclude").index(i),
                                format!(
                                    "`record.exclude` lists output port names, found {}",
                                    show(p)
                                ),
                            )),
                        }
                    }
                    RecordSpec::Exclude(ports)
                }
                Some(other) => {
                    diags.push(src.at(
                        &path.key("exclude"),
                        format!(
                            "`record.exclude` must be a list of output ports, found {}",
                            show(other)
                        ),
                    ));
                    RecordSpec::All
                }
            };
            let every = r.get("every").and_then(|e| {
                Every::parse(e)
                    .map_err(|msg| diags.push(src.at(&path.key("every"), format!("record: {msg}"))))
                    .ok()
            });
            (spec, every)
        }
        Some(other) => {
            diags.push(src.at(path, format!("{expected}, found {}", show(other))));
            (RecordSpec::All, None)
        }
    }
}

/// Applies one `--set key=value` to the document.
pub fn apply_override(doc: &mut Value, o: &str) -> Result<(), String> {
    let Some((key, raw)) = o.split_once('=') else {
        return Err(format!("--set `{o}`: expected `node.param=value`"));
    };
    let value: Value = serde_yaml::from_str(raw)
        .map_err(|e| format!("--set `{o}`: the value is not valid YAML: {e}"))?;
    let parts: Vec<&str> = key.split('.').collect();
    if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
        return Err(format!(
            "--set `{o}`: expected `node.param=value` (or `clock.dt=value`)"
        ));
    }
    let top = doc
        .as_mapping_mut()
        .ok_or_else(|| format!("--set `{o}`: the graph is not a mapping"))?;
    let mut target: &mut Value = if parts[0] == "clock" {
        top.entry("clock".into())
            .or_insert(Value::Mapping(Mapping::new()))
    } else {
        let nodes = top
            .get_mut("nodes")
            .and_then(|n| n.as_sequence_mut())
            .ok_or_else(|| format!("--set `{o}`: the graph has no nodes"))?;
        let ids: Vec<String> = nodes
            .iter()
            .filter_map(|n| n.get("id").and_then(|i| i.as_str()).map(String::from))
            .collect();
        let Some(node) = nodes
            .iter_mut()
            .find(|n| n.get("id").and_then(|i| i.as_str()) == Some(parts[0]))
        else {
            let refs: Vec<&str> = ids.iter().map(|s| s.as_str()).collect();
            return Err(format!(
                "--set `{o}`: no node `{}`{}",
                parts[0],
                did_you_mean(parts[0], &refs)
            ));
        };
        let nm = node
            .as_mapping_mut()
            .ok_or_else(|| format!("--set `{o}`: node `{}` is not a mapping", parts[0]))?;
        let params = nm
            .entry("params".into())
            .or_insert(Value::Mapping(Mapping::new()));
        if params.is_null() {
            *params = Value::Mapping(Mapping::new());
        }
        params
    };
    let rest = &parts[1..];
    for (i, part) in rest.iter().enumerate() {
        let last = i + 1 == rest.len();
        target = match target {
            Value::Sequence(s) => {
                let idx: usize = part
                    .parse()
                    .map_err(|_| format!("--set `{o}`: `{part}` must be a list index"))?;
                let len = s.len();
                s.get_mut(idx).ok_or_else(|| {
                    format!("--set `{o}`: index {idx} is past the end of a list of {len}")
                })?
            }
            Value::Mapping(m) => {
                if last {
                    m.insert(Value::from(*part), value);
                    return Ok(());
                }
                m.entry(Value::from(*part))
                    .or_insert(Value::Mapping(Mapping::new()))
            }
            _ => {
                return Err(format!(
                    "--set `{o}`: `{part}` is inside a value that is neither a mapping nor a list"
                ));
            }
        };
        if last {
            *target = value;
            return Ok(());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parses_steps_and_periods() {
        assert_eq!(Every::parse(&Value::from(25)).unwrap(), Every::Steps(25));
        assert_eq!(
            Every::parse(&Value::from("1/30s")).unwrap(),
            Every::Period(1.0 / 30.0)
        );
        assert_eq!(
            Every::parse(&Value::from("20ms")).unwrap(),
            Every::Period(0.02)
        );
        assert!(Every::parse(&Value::from(0)).is_err());
        assert!(Every::parse(&Value::from("fast")).is_err());
    }

    #[test]
    fn period_schedule_runs_once_per_period() {
        let e = Every::Period(0.01);
        let due: Vec<u64> = (0..25).filter(|&s| e.due(s, 0.004)).collect();
        // t = 0, 0.012 (first >= 0.01), 0.02 (first >= 0.02), ...
        assert_eq!(due, vec![0, 3, 5, 8, 10, 13, 15, 18, 20, 23]);
    }

    #[test]
    fn input_refs_parse_prev() {
        let r = InputRef::parse("force/force@prev").unwrap();
        assert!(r.prev);
        assert_eq!((r.node.as_str(), r.port.as_str()), ("force", "force"));
        assert!(InputRef::parse("force").is_err());
        assert!(InputRef::parse("a/b@next").is_err());
    }

    #[test]
    fn overrides_set_nested_params_and_clock() {
        let mut v: Value = serde_yaml::from_str(
            "clock: {dt: 1}\nnodes:\n  - {id: a, type: t, params: {m: [{x: 1}]}}",
        )
        .unwrap();
        apply_override(&mut v, "a.m.0.x=2").unwrap();
        apply_override(&mut v, "a.new=[1, 2, 3]").unwrap();
        apply_override(&mut v, "clock.dt=0.5").unwrap();
        assert_eq!(v["nodes"][0]["params"]["m"][0]["x"], Value::from(2));
        assert_eq!(v["nodes"][0]["params"]["new"][2], Value::from(3));
        assert_eq!(v["clock"]["dt"], Value::from(0.5));
        let e = apply_override(&mut v, "b.x=1").unwrap_err();
        assert!(e.contains("no node `b`"), "{e}");
    }
}

#[cfg(test)]
mod prop {
    use super::*;
    use proptest::prelude::*;

    fn yamlish() -> impl Strategy<Value = String> {
        let atom = prop_oneof![
            Just("clock".to_string()),
            Just("nodes".to_string()),
            Just("id".to_string()),
            Just("type".to_string()),
            Just("inputs".to_string()),
            Just("params".to_string()),
            Just("every".to_string()),
            Just("keys".to_string()),
            Just("a/b@prev".to_string()),
            Just("1/30s".to_string()),
            "[a-z]{1,6}",
            "-?[0-9]{1,4}(\\.[0-9]{1,3})?",
        ];
        let punct = prop_oneof![
            Just(": ".to_string()),
            Just("\n".to_string()),
            Just("\n  ".to_string()),
            Just("\n  - ".to_string()),
            Just("- ".to_string()),
            Just("{".to_string()),
            Just("}".to_string()),
            Just("[".to_string()),
            Just("]".to_string()),
            Just(", ".to_string()),
            Just("&x ".to_string()),
            Just("*x".to_string()),
            Just("\"".to_string()),
        ];
        proptest::collection::vec(prop_oneof![atom, punct], 0..60).prop_map(|v| v.concat())
    }

    proptest! {
        #[test]
        fn parser_never_panics_on_arbitrary_text(s in "\\PC{0,200}") {
            let _ = parse_graph(&s, "fuzz.yaml", &[]);
        }

        #[test]
        fn parser_never_panics_on_yaml_like_text(s in yamlish()) {
            let _ = parse_graph(&s, "fuzz.yaml", &[]);
            let _ = SourceMap::build(&s);
        }

        #[test]
        fn overrides_never_panic(o in "[a-z.0-9=\\[\\], ]{0,30}") {
            let mut v: Value = serde_yaml::from_str("clock: {dt: 1}\nnodes:\n  - {id: a, type: t, params: {m: [1, {x: 2}]}}").unwrap();
            let _ = apply_override(&mut v, &o);
        }
    }
}
