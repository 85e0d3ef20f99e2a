//! Node types from shared libraries built against the `ferroflow-plugin` SDK.
//!
//! [`load_plugin`] opens a library, reads its [`abi::PluginHeader`] and
//! refuses a different ABI version or a `panic = "abort"` build *before
//! calling any of its code*, then calls its entry point and reads the node
//! types it declares. Each becomes a [`NodeFactory`] whose nodes call into
//! the library through the C ABI of [`abi`]. Every such call is caught on
//! the plugin side: a panic comes back as that node's error with its
//! message, and the run stops cleanly. Every factory and node holds an
//! `Arc` of its library, so the library stays loaded while any of them
//! lives (in fact it is never unmapped: code of threads the plugin started
//! may still run). Plugin log events reach the host's `tracing`.

pub mod abi;
mod graph;
mod host;
mod views;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

use serde::{Deserialize, Serialize};

use crate::node::{NodeFactory, NodeTypeInfo, Registry};

pub(crate) use graph::{PluginTypes, load_graph_plugins};

/// Who a plugin is: stored in recordings so a replay can insist on the same build.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PluginIdentity {
    /// Plugin name (its crate name).
    pub name: String,
    /// Plugin version.
    pub version: String,
    /// The library file, absolute (canonical) when it could be resolved.
    pub path: PathBuf,
    /// BLAKE3 hash of the library file, hex.
    pub blake3: String,
    /// Plugin ABI version it was built with.
    pub abi_version: u32,
    /// SDK version it was built with.
    pub sdk_version: String,
}

impl fmt::Display for PluginIdentity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} ({}, blake3 {})",
            self.name,
            self.version,
            self.path.display(),
            &self.blake3[..self.blake3.len().min(16)]
        )
    }
}

/// Checks that the plugins a recording was made with are the ones loaded
/// now, by name and file hash (for `replay`). Returns one line per difference.
pub fn compare_plugin_builds(
    recorded: &[PluginIdentity],
    loaded: &[PluginIdentity],
) -> Result<(), Vec<String>> {
    let mut problems = Vec::new();
    for r in recorded {
        match loaded.iter().find(|l| l.name == r.name) {
            None => problems.push(format!(
                "the recording used plugin {r}, which is not loaded now"
            )),
            Some(l) if l.blake3 != r.blake3 => problems.push(format!(
                "plugin `{}` differs from the build the recording used: recorded {} {} (blake3 {}), loaded {} {} (blake3 {})",
                r.name, r.version, r.path.display(), r.blake3, l.version, l.path.display(), l.blake3
            )),
            Some(_) => {}
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

/// Why a plugin could not be loaded. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    /// The file could not be read.
    #[error("cannot read plugin `{}`", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The dynamic loader refused the file.
    #[error("cannot load plugin `{}` as a shared library", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: libloading::Error,
    },
    /// A required symbol is missing.
    #[error("`{}` is not a ferroflow plugin: it exports no `{symbol}` (build it with the `ferroflow-plugin` SDK's `export_plugin!`)", path.display())]
    Symbol {
        /// The file.
        path: PathBuf,
        /// The missing symbol.
        symbol: String,
    },
    /// The header's magic bytes are wrong.
    #[error("`{}` exports `FERROFLOW_PLUGIN_HEADER` but it is not a ferroflow plugin header", path.display())]
    Magic {
        /// The file.
        path: PathBuf,
    },
    /// Built for another ABI version.
    #[error("plugin `{}` was built for plugin ABI version {found}, but this ferroflow (engine {engine}) requires ABI version {expected}; rebuild the plugin against a matching `ferroflow-plugin`", path.display(), engine = crate::VERSION)]
    AbiMismatch {
        /// The file.
        path: PathBuf,
        /// Its ABI version.
        found: u32,
        /// Ours.
        expected: u32,
    },
    /// Built with `panic = "abort"`.
    #[error("plugin `{}` was built with panic = \"abort\": a panic in it would abort the whole run instead of failing its node; build it with panic = \"unwind\" (the default)", path.display())]
    PanicAbort {
        /// The file.
        path: PathBuf,
    },
    /// The entry point or its declarations failed.
    #[error("plugin `{}`: {message}", path.display())]
    Entry {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// A loaded plugin library and the node types it declares.
pub struct LoadedPlugin {
    identity: PluginIdentity,
    types: Vec<NodeTypeInfo>,
    table: *const abi::FfPlugin,
    /// Never unloaded: threads the plugin started (a rayon pool, say) may
    /// still run its code after the last node is gone. Every factory and
    /// node holds an `Arc` of this, so the table is valid while they live.
    _lib: std::mem::ManuallyDrop<libloading::Library>,
}

// SAFETY: `table` points at an immutable static of the library, which is
// kept mapped by `_lib`; its functions may be called from any thread.
unsafe impl Send for LoadedPlugin {}
unsafe impl Sync for LoadedPlugin {}

impl fmt::Debug for LoadedPlugin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LoadedPlugin")
            .field("identity", &self.identity)
            .field(
                "types",
                &self.types.iter().map(|t| &t.name).collect::<Vec<_>>(),
            )
            .finish()
    }
}

impl LoadedPlugin {
    /// Name, version, file and hash.
    pub fn identity(&self) -> &PluginIdentity {
        &self.identity
    }

    /// The node types it declares.
    pub fn node_types(&self) -> &[NodeTypeInfo] {
        &self.types
    }

    pub(crate) fn table(&self) -> &abi::FfPlugin {
        // SAFETY: checked non-null at load; valid while `_lib` is loaded.
        unsafe { &*self.table }
    }

    /// One factory per node type; each keeps the library loaded.
    pub fn factories(self: &Arc<Self>) -> Vec<Arc<dyn NodeFactory>> {
        self.types
            .iter()
            .enumerate()
            .map(|(i, info)| {
                Arc::new(host::PluginFactory {
                    plugin: self.clone(),
                    index: i as u32,
                    info: info.clone(),
                }) as Arc<dyn NodeFactory>
            })
            .collect()
    }

    /// Registers every node type into `registry`. A name that is already
    /// taken (by a built-in or another plugin) is an error naming both origins.
    pub fn register_into(self: &Arc<Self>, registry: &mut Registry) -> Result<(), String> {
        for f in self.factories() {
            registry.register(f)?;
        }
        Ok(())
    }
}

/// Libraries loaded in this process, by canonical path: a second load of the
/// same file shares the first while it lives.
static LOADED: Mutex<BTreeMap<PathBuf, Weak<LoadedPlugin>>> = Mutex::new(BTreeMap::new());

/// The file a plugin path names: the path itself, or, when that does not
/// exist and it has no extension, the platform's library file name in the
/// same directory (`target/release/ferroflow_electromagnet` ->
/// `target/release/libferroflow_electromagnet.so`).
pub fn resolve_library_path(path: &Path) -> PathBuf {
    if path.exists() || path.extension().is_some() {
        return path.to_path_buf();
    }
    let Some(name) = path.file_name() else {
        return path.to_path_buf();
    };
    let file = format!(
        "{}{}{}",
        std::env::consts::DLL_PREFIX,
        name.to_string_lossy(),
        std::env::consts::DLL_SUFFIX
    );
    path.with_file_name(file)
}

/// Loads the plugin library at `path` (see [`resolve_library_path`]); a
/// relative path is relative to the working directory. Only that file is
/// loaded: the dynamic loader is handed its absolute, canonical path, never a
/// bare name it would look up in the system's library search path.
pub fn load_plugin(path: &Path) -> Result<Arc<LoadedPlugin>, PluginError> {
    let path = resolve_library_path(path);
    let read = |source| PluginError::Read {
        path: path.clone(),
        source,
    };
    let canonical = std::path::absolute(&path)
        .and_then(std::fs::canonicalize)
        .map_err(read)?;
    let bytes = std::fs::read(&canonical).map_err(read)?;
    let mut loaded = LOADED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = loaded.get(&canonical).and_then(Weak::upgrade) {
        return Ok(p);
    }
    let hash = blake3::hash(&bytes).to_hex().to_string();
    let mut plugin = host::open(&canonical, hash)?;
    // Recordings name the file absolutely: a replay may run from elsewhere.
    plugin.identity.path = canonical.clone();
    let plugin = Arc::new(plugin);
    tracing::info!(plugin = %plugin.identity, types = plugin.types.len(), "loaded plugin");
    loaded.retain(|_, w| w.strong_count() > 0);
    loaded.insert(canonical, Arc::downgrade(&plugin));
    Ok(plugin)
}

/// Loads the `plugins:` of the graph file at `path` (relative to its folder)
/// into `registry`, without validating the rest of the graph: for
/// `ferroflow schema GRAPH`, whose graph may be half written. Fails when the
/// file does not parse or a library does not load, with file and line.
pub fn load_graph_file_plugins(
    path: &Path,
    registry: &mut Registry,
) -> Result<(), crate::spec::Diagnostics> {
    let (spec, mut diags) = crate::spec::read_graph_file(path, &[]);
    let Some(spec) = spec else {
        return Err(crate::spec::Diagnostics(diags));
    };
    diags.clear();
    let graph_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let (reg, _, _) = load_graph_plugins(registry, &spec, &graph_dir, &mut diags);
    if !diags.is_empty() {
        return Err(crate::spec::Diagnostics(diags));
    }
    *registry = reg.into_owned();
    Ok(())
}

/// Loads each library and registers its node types into `registry`
/// (the CLI's `--plugin PATH`).
pub fn load_into(
    paths: &[PathBuf],
    registry: &mut Registry,
) -> Result<Vec<Arc<LoadedPlugin>>, PluginError> {
    let mut out = Vec::new();
    for p in paths {
        let plugin = load_plugin(p)?;
        plugin
            .register_into(registry)
            .map_err(|message| PluginError::Entry {
                path: p.clone(),
                message,
            })?;
        out.push(plugin);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bare_library_name_resolves_to_the_platform_file_name() {
        let p = resolve_library_path(Path::new("/nonexistent/dir/ferroflow_x"));
        let want = format!(
            "/nonexistent/dir/{}ferroflow_x{}",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        );
        assert_eq!(p, PathBuf::from(want));
        let q = resolve_library_path(Path::new("/nonexistent/libfoo.so"));
        assert_eq!(q, PathBuf::from("/nonexistent/libfoo.so"));
    }

    #[test]
    fn a_missing_library_is_an_error_naming_the_file() {
        let e = load_plugin(Path::new("/nonexistent/libnothing.so")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("cannot read plugin `/nonexistent/libnothing.so`"),
            "{msg}"
        );
    }

    #[test]
    fn a_file_that_is_no_library_is_refused() {
        let dir = std::env::temp_dir().join(format!("ff-plugin-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("libjunk.so");
        std::fs::write(&f, b"not an ELF file").unwrap();
        let e = load_plugin(&f).unwrap_err();
        assert!(matches!(e, PluginError::Open { .. }), "{e}");
        assert!(e.to_string().contains("libjunk.so"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replay_check_names_a_plugin_whose_build_changed() {
        let id = |hash: &str| PluginIdentity {
            name: "electromagnet".into(),
            version: "0.1.0".into(),
            path: "libx.so".into(),
            blake3: hash.into(),
            abi_version: abi::ABI_VERSION,
            sdk_version: "0.1.0".into(),
        };
        assert!(compare_plugin_builds(&[id("aa")], &[id("aa")]).is_ok());
        let e = compare_plugin_builds(&[id("aa")], &[id("bb")]).unwrap_err();
        assert!(e[0].contains("plugin `electromagnet` differs"), "{e:?}");
        let e = compare_plugin_builds(&[id("aa")], &[]).unwrap_err();
        assert!(e[0].contains("not loaded now"), "{e:?}");
    }
}
