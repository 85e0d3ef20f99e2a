//! The graph's `plugins:` list: loaded before validation so that plugin
//! node types are checked like built-ins; a library that cannot be loaded
//! is a diagnostic at its entry.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::sync::Arc;

use super::{PluginIdentity, load_plugin};
use crate::node::{NodeFactory, Registry};
use crate::spec::{Diagnostic, GraphSpec};

/// Node types the graph's own `plugins:` provided (kept with the graph so
/// it can be instantiated from a registry that lacks them).
#[derive(Clone, Default)]
pub(crate) struct PluginTypes(BTreeMap<String, Arc<dyn NodeFactory>>);

impl fmt::Debug for PluginTypes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.0.keys()).finish()
    }
}

impl PluginTypes {
    pub(crate) fn get(&self, name: &str) -> Option<&Arc<dyn NodeFactory>> {
        self.0.get(name)
    }
}

/// Loads every `plugins:` entry (paths relative to `graph_dir`). Returns the
/// registry extended with their node types (borrowed when there are none),
/// the types themselves, and the identities of the loaded libraries.
pub(crate) fn load_graph_plugins<'r>(
    registry: &'r Registry,
    spec: &GraphSpec,
    graph_dir: &Path,
    diags: &mut Vec<Diagnostic>,
) -> (
    std::borrow::Cow<'r, Registry>,
    PluginTypes,
    Vec<PluginIdentity>,
) {
    if spec.plugins.is_empty() {
        return (
            std::borrow::Cow::Borrowed(registry),
            PluginTypes::default(),
            Vec::new(),
        );
    }
    let mut reg = registry.clone();
    let mut types = PluginTypes::default();
    let mut ids: Vec<PluginIdentity> = Vec::new();
    for p in &spec.plugins {
        let path = Path::new(&p.path);
        let path = if path.is_absolute() {
            path.to_path_buf()
        } else {
            graph_dir.join(path)
        };
        let plugin = match load_plugin(&path) {
            Ok(pl) => pl,
            Err(e) => {
                let mut msg = e.to_string();
                let mut cause = std::error::Error::source(&e);
                while let Some(c) = cause {
                    msg.push_str(&format!(": {c}"));
                    cause = c.source();
                }
                diags.push(spec.source.at(&p.yaml_path, msg));
                continue;
            }
        };
        if !ids.iter().any(|i| i.blake3 == plugin.identity().blake3) {
            ids.push(plugin.identity().clone());
        }
        for f in plugin.factories() {
            let name = f.info().name.clone();
            // The same library given twice (or also by `--plugin`) is fine.
            let same = reg
                .get(&name)
                .and_then(|old| old.plugin())
                .is_some_and(|old| old.blake3 == plugin.identity().blake3);
            if same {
                types.0.entry(name).or_insert(f);
                continue;
            }
            match reg.register(f.clone()) {
                Ok(()) => {
                    types.0.insert(name, f);
                }
                Err(m) => diags.push(spec.source.at(&p.yaml_path, m)),
            }
        }
    }
    (std::borrow::Cow::Owned(reg), types, ids)
}
