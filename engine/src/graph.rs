//! From a raw spec to a validated graph: node types resolved, parameters
//! checked, every edge typed, same-step cycles refused, and the order in
//! which nodes run. Every problem is collected before anything runs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use petgraph::algo::tarjan_scc;
use petgraph::graph::{DiGraph, NodeIndex};

use crate::node::{BuildContext, Node, NodeError, NodeTypeInfo, Registry};
use crate::params::{ParamSet, validate_params};
use crate::plugin::{PluginIdentity, PluginTypes, load_graph_plugins};
use crate::spec::{
    Diagnostic, Diagnostics, Every, GraphSpec, NodeId, RecordSpec, YamlPath, closest, did_you_mean,
    esc, read_graph_file,
};

/// One connection into an input port.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conn {
    /// Index of the producing node in [`Graph::nodes`].
    pub node: usize,
    /// Index of its output port.
    pub port: usize,
    /// A `@prev` (feedback) edge.
    pub prev: bool,
}

/// A node of a validated graph.
#[derive(Clone, Debug)]
pub struct GraphNode {
    /// Its id.
    pub id: NodeId,
    /// Its type's declaration.
    pub info: NodeTypeInfo,
    /// Its validated parameters.
    pub params: ParamSet,
    /// How often it runs.
    pub every: Every,
    /// Connections, one list per input port of `info`.
    pub inputs: Vec<Vec<Conn>>,
    /// Whether each output port is recorded.
    pub recorded: Vec<bool>,
    /// Record only at steps this schedule makes due (`record: {every: ...}`).
    pub record_every: Option<Every>,
    /// Where it is in the file (`nodes[i]`).
    pub path: YamlPath,
}

/// A validated graph, ready to instantiate and run.
#[derive(Debug)]
pub struct Graph {
    /// The spec it came from.
    pub spec: GraphSpec,
    /// Nodes in file order.
    pub nodes: Vec<GraphNode>,
    /// Run order: groups of node indices; each group depends only on earlier
    /// groups through same-step edges, so the nodes of a group may run at once.
    pub levels: Vec<Vec<usize>>,
    /// Directory of the graph file (relative paths resolve here).
    pub graph_dir: PathBuf,
    /// Identities of the plugins this graph loads (`plugins:`) or whose node
    /// types it uses: name, version, file and hash, for recording metadata.
    pub plugins: Vec<PluginIdentity>,
    /// Node types of the graph's own `plugins:`.
    pub(crate) plugin_types: PluginTypes,
}

/// Reads, parses and validates a graph file with `--set` overrides.
pub fn load_graph(
    path: &Path,
    overrides: &[String],
    registry: &Registry,
) -> Result<Graph, Diagnostics> {
    let (spec, mut diags) = read_graph_file(path, overrides);
    let graph_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    finish_validation(spec, &mut diags, registry, graph_dir)
}

/// Parses and validates graph YAML held in memory (`file` names it in messages).
pub fn load_graph_str(
    text: &str,
    file: &str,
    overrides: &[String],
    registry: &Registry,
) -> Result<Graph, Diagnostics> {
    let (spec, mut diags) = crate::spec::parse_graph(text, file, overrides);
    finish_validation(spec, &mut diags, registry, PathBuf::from("."))
}

impl Graph {
    /// Replaces the clock's span with `steps` or `duration` (the CLI's
    /// `--steps` / `--duration`), in the clock and in the resolved YAML that
    /// recordings store, so that the recorded graph is the one that ran.
    pub fn override_clock_span(&mut self, steps: Option<u64>, duration: Option<f64>) {
        if steps.is_none() && duration.is_none() {
            return;
        }
        let clock = &mut self.spec.clock;
        clock.steps = steps;
        clock.duration = if steps.is_some() { None } else { duration };
        let Ok(mut doc) = serde_yaml::from_str::<serde_yaml::Value>(&self.spec.resolved_yaml)
        else {
            return;
        };
        let Some(root) = doc.as_mapping_mut() else {
            return;
        };
        let key = serde_yaml::Value::from("clock");
        if !root.get(&key).is_some_and(|c| c.is_mapping()) {
            root.insert(key.clone(), serde_yaml::Mapping::new().into());
        }
        let Some(map) = root.get_mut(&key).and_then(|c| c.as_mapping_mut()) else {
            return;
        };
        map.remove("steps");
        map.remove("duration");
        match (clock.steps, clock.duration) {
            (Some(n), _) => map.insert("steps".into(), n.into()),
            (None, Some(d)) => map.insert("duration".into(), d.into()),
            (None, None) => None,
        };
        if let Ok(text) = serde_yaml::to_string(&doc) {
            self.spec.resolved_yaml = text;
        }
    }
}

fn finish_validation(
    spec: Option<GraphSpec>,
    diags: &mut Vec<Diagnostic>,
    registry: &Registry,
    graph_dir: PathBuf,
) -> Result<Graph, Diagnostics> {
    let Some(spec) = spec else {
        return Err(Diagnostics(std::mem::take(diags)));
    };
    // Plugin node types are registered before validation, like built-ins.
    let (registry, plugin_types, mut plugins) =
        load_graph_plugins(registry, &spec, &graph_dir, diags);
    let mut graph = validate(spec, &registry, diags, graph_dir);
    for n in &graph.nodes {
        if let Some(id) = registry.get(&n.info.name).and_then(|f| f.plugin())
            && !plugins.iter().any(|p| p.blake3 == id.blake3)
        {
            plugins.push(id.clone());
        }
    }
    graph.plugins = plugins;
    graph.plugin_types = plugin_types;
    if diags.is_empty() {
        Ok(graph)
    } else {
        diags.sort_by_key(|d| (d.line, d.col));
        Err(Diagnostics(std::mem::take(diags)))
    }
}

fn validate(
    spec: GraphSpec,
    registry: &Registry,
    diags: &mut Vec<Diagnostic>,
    graph_dir: PathBuf,
) -> Graph {
    let src = spec.source.clone();
    let mut index: HashMap<&str, usize> = HashMap::new();
    let mut nodes: Vec<Option<GraphNode>> = Vec::new();
    for (i, n) in spec.nodes.iter().enumerate() {
        if let Some(&first) = index.get(n.id.as_str()) {
            let first_line = src.map.value(&spec.nodes[first].path.key("id")).line;
            diags.push(src.at(
                &n.path.key("id"),
                format!(
                    "duplicate node id `{}` (first defined on line {first_line})",
                    n.id
                ),
            ));
        } else {
            index.insert(n.id.as_str(), i);
        }
        let Some(factory) = registry.get(&n.type_name) else {
            let names = registry.names();
            diags.push(src.at(
                &n.path.key("type"),
                format!(
                    "node `{}` has unknown type `{}`{}",
                    n.id,
                    esc(&n.type_name),
                    did_you_mean(&n.type_name, &names)
                ),
            ));
            nodes.push(None);
            continue;
        };
        let info = factory.info().clone();
        let params = match validate_params(&info.params, &n.params) {
            Ok(p) => p,
            Err(errs) => {
                for e in errs {
                    diags.push(src.at(
                        &n.path.key("params").join(&e.path),
                        format!("node `{}`: {}", n.id, e.message),
                    ));
                }
                ParamSet::default()
            }
        };
        let recorded = info
            .outputs
            .iter()
            .map(|o| match &n.record {
                RecordSpec::All => true,
                RecordSpec::None => false,
                RecordSpec::Exclude(ex) => !ex.contains(&o.name),
            })
            .collect();
        if let RecordSpec::Exclude(ex) = &n.record {
            for port in ex {
                if info.output_index(port).is_none() {
                    let outs: Vec<&str> = info.outputs.iter().map(|o| o.name.as_str()).collect();
                    diags.push(src.at(
                        &n.path.key("record"),
                        format!(
                            "node `{}`: `record.exclude` names unknown output `{port}`{}",
                            n.id,
                            did_you_mean(port, &outs)
                        ),
                    ));
                }
            }
        }
        nodes.push(Some(GraphNode {
            id: n.id.clone(),
            inputs: vec![Vec::new(); info.inputs.len()],
            info,
            params,
            every: n.every,
            recorded,
            record_every: n.record_every,
            path: n.path.clone(),
        }));
    }

    // Wire inputs.
    let ids: Vec<&str> = spec.nodes.iter().map(|n| n.id.as_str()).collect();
    for (i, n) in spec.nodes.iter().enumerate() {
        let Some(me) = nodes[i].as_ref() else {
            continue;
        };
        let my_info = me.info.clone();
        let mut wired = vec![Vec::new(); my_info.inputs.len()];
        for input in &n.inputs {
            let Some(pi) = my_info.input_index(&input.port) else {
                let names: Vec<&str> = my_info.inputs.iter().map(|p| p.name.as_str()).collect();
                let list = if names.is_empty() {
                    "it has no inputs".to_string()
                } else {
                    format!("its inputs are: {}", names.join(", "))
                };
                diags.push(src.at_key(
                    &input.path,
                    format!(
                        "node `{}` (type `{}`) has no input `{}`{}; {list}",
                        n.id,
                        my_info.name,
                        esc(&input.port),
                        did_you_mean(&input.port, &names)
                    ),
                ));
                continue;
            };
            let port = &my_info.inputs[pi];
            if input.sources.len() > 1 && !port.multi {
                diags.push(src.at(
                    &input.path,
                    format!(
                        "input `{}/{}` takes one source, but {} are given",
                        n.id,
                        input.port,
                        input.sources.len()
                    ),
                ));
            }
            for r in &input.sources {
                let Some(&pn) = index.get(r.node.as_str()) else {
                    diags.push(src.at(
                        &r.path,
                        format!(
                            "input `{}/{}` refers to unknown node `{}`{}",
                            n.id,
                            input.port,
                            esc(&r.node),
                            did_you_mean(&r.node, &ids)
                        ),
                    ));
                    continue;
                };
                let Some(producer) = nodes[pn].as_ref() else {
                    continue;
                };
                let Some(po) = producer.info.output_index(&r.port) else {
                    let outs: Vec<&str> = producer
                        .info
                        .outputs
                        .iter()
                        .map(|o| o.name.as_str())
                        .collect();
                    let hint = match closest(&r.port, &outs) {
                        Some(c) => format!(" (did you mean `{}/{c}`?)", r.node),
                        None => format!("; `{}` outputs: {}", r.node, outs.join(", ")),
                    };
                    diags.push(src.at(
                        &r.path,
                        format!(
                            "output `{}/{}` mapped to input `{}/{}` does not exist{hint}",
                            r.node,
                            esc(&r.port),
                            n.id,
                            input.port
                        ),
                    ));
                    continue;
                };
                let out_ty = producer.info.outputs[po].ty;
                if out_ty != port.ty {
                    diags.push(src.at(
                        &r.path,
                        format!(
                            "type mismatch: output `{}/{}` carries {out_ty}, but input `{}/{}` expects {}",
                            r.node, r.port, n.id, input.port, port.ty
                        ),
                    ));
                    continue;
                }
                wired[pi].push(Conn {
                    node: pn,
                    port: po,
                    prev: r.prev,
                });
            }
        }
        for p in &my_info.inputs {
            let named = n.inputs.iter().any(|inp| inp.port == p.name);
            if p.required && !named {
                diags.push(src.at(
                    &n.path.key("id"),
                    format!(
                        "node `{}` (type `{}`): required input `{}` ({}) is not connected",
                        n.id, my_info.name, p.name, p.ty
                    ),
                ));
            }
            if let Some((param, word)) = &p.required_when
                && !named
                && param_word(&me.params, param) == Some(word.as_str())
            {
                let mut at = n.path.key("params");
                for k in param.split('.') {
                    at = at.key(k);
                }
                diags.push(src.at(
                    &at,
                    format!(
                        "node `{}` (type `{}`): `{param}: {word}` needs input `{}` ({}) connected",
                        n.id, my_info.name, p.name, p.ty
                    ),
                ));
            }
        }
        if let Some(me) = nodes[i].as_mut() {
            me.inputs = wired;
        }
    }

    // Same-step dependency graph, cycles and levels.
    let mut dg: DiGraph<usize, ()> = DiGraph::new();
    let idx: Vec<NodeIndex> = (0..nodes.len()).map(|i| dg.add_node(i)).collect();
    for (i, n) in nodes.iter().enumerate() {
        let Some(n) = n else { continue };
        for c in n.inputs.iter().flatten().filter(|c| !c.prev) {
            dg.update_edge(idx[c.node], idx[i], ());
        }
    }
    let mut in_cycle = vec![false; nodes.len()];
    let mut sccs = tarjan_scc(&dg);
    sccs.sort_by_key(|s| s.iter().map(|n| n.index()).min());
    for scc in sccs {
        let self_loop = scc.len() == 1 && dg.contains_edge(scc[0], scc[0]);
        if scc.len() < 2 && !self_loop {
            continue;
        }
        let members: Vec<usize> = scc.iter().map(|n| n.index()).collect();
        for &m in &members {
            in_cycle[m] = true;
        }
        let cycle = cycle_through(&dg, &members);
        let names: Vec<&str> = cycle.iter().map(|&k| spec.nodes[k].id.as_str()).collect();
        let first = cycle[0];
        diags.push(src.at(
            &spec.nodes[first].path.key("inputs"),
            format!(
                "cycle of same-step edges: {} -> {}; mark one of its inputs `@prev` to feed back the previous step's value",
                names.join(" -> "),
                names[0]
            ),
        ));
    }
    let mut level = vec![0usize; nodes.len()];
    let levels = if in_cycle.iter().any(|&c| c) {
        vec![(0..nodes.len()).collect()]
    } else {
        let order = petgraph::algo::toposort(&dg, None).unwrap_or_default();
        for n in &order {
            let i = n.index();
            for p in dg.neighbors_directed(*n, petgraph::Direction::Incoming) {
                level[i] = level[i].max(level[p.index()] + 1);
            }
        }
        let depth = level.iter().copied().max().map_or(0, |m| m + 1);
        let mut levels = vec![Vec::new(); depth];
        for (i, &l) in level.iter().enumerate() {
            levels[l].push(i);
        }
        levels
    };

    Graph {
        nodes: nodes.into_iter().flatten().collect(),
        levels: if diags.is_empty() { levels } else { Vec::new() },
        spec,
        graph_dir,
        plugins: Vec::new(),
        plugin_types: PluginTypes::default(),
    }
}

/// The word held by the parameter at dotted `path` (`fluid.shape`), if any.
fn param_word<'a>(params: &'a ParamSet, path: &str) -> Option<&'a str> {
    let mut set = params;
    let mut parts = path.split('.').peekable();
    while let Some(k) = parts.next() {
        let v = set.get(k)?;
        if parts.peek().is_none() {
            return match v {
                crate::params::ParamValue::Str(s) => Some(s),
                _ => None,
            };
        }
        set = v.as_struct()?;
    }
    None
}

/// A cycle through the strongly connected `members`, starting at the lowest index.
fn cycle_through(dg: &DiGraph<usize, ()>, members: &[usize]) -> Vec<usize> {
    let start = *members.iter().min().unwrap_or(&0);
    if dg.contains_edge(NodeIndex::new(start), NodeIndex::new(start)) {
        return vec![start];
    }
    // Breadth-first from start's successors back to start, within the component.
    let mut prev: HashMap<usize, usize> = HashMap::new();
    let mut queue = std::collections::VecDeque::new();
    queue.push_back(start);
    while let Some(u) = queue.pop_front() {
        let mut succ: Vec<usize> = dg.neighbors(NodeIndex::new(u)).map(|n| n.index()).collect();
        succ.sort_unstable();
        for v in succ {
            if !members.contains(&v) {
                continue;
            }
            if v == start {
                let mut path = vec![u];
                let mut x = u;
                while x != start {
                    x = prev[&x];
                    path.push(x);
                }
                path.reverse();
                return path;
            }
            if let std::collections::hash_map::Entry::Vacant(e) = prev.entry(v) {
                e.insert(u);
                queue.push_back(v);
            }
        }
    }
    members.to_vec()
}

impl Graph {
    /// Builds every node, collecting each node's refusal of its parameters as
    /// a diagnostic at the parameter's place in the file.
    pub fn instantiate(
        &self,
        registry: &Registry,
        out_dir: Option<&Path>,
    ) -> Result<Vec<Box<dyn Node>>, Diagnostics> {
        let mut diags = Vec::new();
        let mut built = Vec::new();
        let src = &self.spec.source;
        for n in &self.nodes {
            let factory = self
                .plugin_types
                .get(&n.info.name)
                .or_else(|| registry.get(&n.info.name));
            let Some(factory) = factory else {
                diags.push(src.at(
                    &n.path.key("type"),
                    format!("node `{}`: type `{}` is not registered", n.id, n.info.name),
                ));
                continue;
            };
            let ctx = BuildContext {
                node_id: n.id.to_string(),
                dt: self.spec.clock.dt,
                steps: self.spec.clock.total_steps(),
                seed: self.spec.clock.seed,
                out_dir: out_dir.map(Path::to_path_buf),
                graph_dir: self.graph_dir.clone(),
            };
            match factory.build(&n.params, &ctx) {
                Ok(node) => built.push(node),
                Err(NodeError::Param { path, message }) => {
                    diags.push(src.at(
                        &n.path.key("params").join(&path),
                        format!("node `{}`: {message}", n.id),
                    ));
                }
                Err(e) => diags.push(src.at(
                    &n.path.key("type"),
                    format!("node `{}` could not be built: {e}", n.id),
                )),
            }
        }
        if diags.is_empty() {
            Ok(built)
        } else {
            Err(Diagnostics(diags))
        }
    }

    /// Index of node `id`.
    pub fn node_index(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.id.as_str() == id)
    }
}
