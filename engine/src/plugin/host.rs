//! The host side of the ABI: opening a library, the callbacks the engine
//! hands plugins, and the factory and node that call into a library.

use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_yaml::{Mapping, Value};

use super::abi::{self, FfStr, error_kind};
use super::{LoadedPlugin, PluginError, PluginIdentity};
use crate::node::{BuildContext, FinishContext, Node, NodeError, NodeFactory, NodeTypeInfo};
use crate::node::{PortSpec, ProcessContext};
use crate::params::{Interp, ParamSet, ParamValue, Signal};
use crate::stream::Stream;

/// Checks what the header says against this engine, before any plugin code runs.
pub(super) fn check_header(
    path: &Path,
    magic: [u8; 8],
    abi_version: u32,
    panic_unwind: impl FnOnce() -> u32,
) -> Result<(), PluginError> {
    if magic != abi::MAGIC {
        return Err(PluginError::Magic {
            path: path.to_path_buf(),
        });
    }
    if abi_version != abi::ABI_VERSION {
        return Err(PluginError::AbiMismatch {
            path: path.to_path_buf(),
            found: abi_version,
            expected: abi::ABI_VERSION,
        });
    }
    // Only read once the version says the rest of the layout is ours.
    if panic_unwind() != 1 {
        return Err(PluginError::PanicAbort {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

static HOST: abi::FfHost = abi::FfHost {
    abi_version: abi::ABI_VERSION,
    max_log_level: host_max_log_level,
    log: host_log,
};

extern "C" fn host_max_log_level() -> u32 {
    use tracing::level_filters::LevelFilter;
    match LevelFilter::current() {
        LevelFilter::OFF => abi::log_level::OFF,
        LevelFilter::ERROR => abi::log_level::ERROR,
        LevelFilter::WARN => abi::log_level::WARN,
        LevelFilter::INFO => abi::log_level::INFO,
        LevelFilter::DEBUG => abi::log_level::DEBUG,
        _ => abi::log_level::TRACE,
    }
}

extern "C" fn host_log(level: u32, target: FfStr, message: FfStr) {
    // Never unwind into the plugin.
    let _ = catch_unwind(|| {
        // SAFETY: the plugin passes strings valid for this call.
        let (target, message) = unsafe { (target.to_str_lossy(), message.to_str_lossy()) };
        use abi::log_level as l;
        match level {
            l::ERROR => tracing::error!(plugin = %target, "{message}"),
            l::WARN => tracing::warn!(plugin = %target, "{message}"),
            l::INFO => tracing::info!(plugin = %target, "{message}"),
            l::DEBUG => tracing::debug!(plugin = %target, "{message}"),
            _ => tracing::trace!(plugin = %target, "{message}"),
        }
    });
}

/// Opens the library, checks its header, calls its entry and reads its declarations.
pub(super) fn open(path: &Path, blake3: String) -> Result<LoadedPlugin, PluginError> {
    let p = path.to_path_buf();
    // SAFETY: loading a library runs its initializers; plugins built with the
    // SDK have none of their own. This is the trust a user gives a plugin
    // by naming it.
    let lib = unsafe { libloading::Library::new(path) }.map_err(|source| PluginError::Open {
        path: p.clone(),
        source,
    })?;
    let missing = |symbol: &[u8]| PluginError::Symbol {
        path: p.clone(),
        symbol: String::from_utf8_lossy(&symbol[..symbol.len() - 1]).into_owned(),
    };
    // SAFETY: the symbol is a static `PluginHeader`; only the first two
    // fields (identical in every ABI version) are read before the check.
    let header: *const abi::PluginHeader = unsafe {
        *lib.get::<*const abi::PluginHeader>(abi::HEADER_SYMBOL)
            .map_err(|_| missing(abi::HEADER_SYMBOL))?
    };
    if header.is_null() {
        return Err(missing(abi::HEADER_SYMBOL));
    }
    // SAFETY: as above; reading field by field through raw pointers.
    let (magic, version) = unsafe {
        (
            std::ptr::addr_of!((*header).magic).read(),
            std::ptr::addr_of!((*header).abi_version).read(),
        )
    };
    // SAFETY: called only when the version matches, so the layout is ours.
    check_header(path, magic, version, || unsafe { (*header).panic_unwind })?;
    // SAFETY: the version matches, so the full header has our layout.
    let sdk_version = unsafe { (*header).sdk_version.to_str_lossy().into_owned() };

    type Entry = extern "C" fn(*const abi::FfHost) -> *const abi::FfPlugin;
    // SAFETY: the ABI version says the entry has this signature.
    let entry: Entry = unsafe {
        *lib.get::<Entry>(abi::ENTRY_SYMBOL)
            .map_err(|_| missing(abi::ENTRY_SYMBOL))?
    };
    let table = entry(&HOST);
    let fail = |message: String| PluginError::Entry {
        path: p.clone(),
        message,
    };
    if table.is_null() {
        return Err(fail(
            "its entry point failed (see the log for the reason)".into(),
        ));
    }
    // SAFETY: non-null; a static of the library, which stays loaded.
    let t = unsafe { &*table };
    if t.abi_version != abi::ABI_VERSION {
        return Err(PluginError::AbiMismatch {
            path: p.clone(),
            found: t.abi_version,
            expected: abi::ABI_VERSION,
        });
    }
    // SAFETY: strings of the static table.
    let (name, version, json) = unsafe {
        (
            t.name.to_str_lossy().into_owned(),
            t.version.to_str_lossy().into_owned(),
            t.node_types_json.to_str_lossy().into_owned(),
        )
    };
    let mut types: Vec<NodeTypeInfo> = serde_json::from_str(&json)
        .map_err(|e| fail(format!("cannot read its node type declarations: {e}")))?;
    for ty in &mut types {
        ty.origin = format!("plugin {name} {version}");
        check_declaration(ty).map_err(fail)?;
    }
    Ok(LoadedPlugin {
        identity: PluginIdentity {
            name,
            version,
            path: p.clone(),
            blake3,
            abi_version: t.abi_version,
            sdk_version,
        },
        types,
        table,
        _lib: std::mem::ManuallyDrop::new(lib),
    })
}

fn check_declaration(t: &NodeTypeInfo) -> Result<(), String> {
    let dup = |ports: &[PortSpec], what: &str| -> Result<(), String> {
        for (i, p) in ports.iter().enumerate() {
            if ports[..i].iter().any(|q| q.name == p.name) {
                return Err(format!(
                    "node type `{}` declares {what} `{}` twice",
                    t.name, p.name
                ));
            }
        }
        Ok(())
    };
    if t.name.is_empty() {
        return Err("a node type has an empty name".into());
    }
    dup(&t.inputs, "input")?;
    dup(&t.outputs, "output")
}

/// Collects the error a plugin reports through an [`abi::FfErrorSink`].
#[derive(Default)]
struct ErrorSlot {
    error: Option<NodeError>,
}

unsafe extern "C" fn set_error(ctx: *mut c_void, kind: u32, detail: FfStr, message: FfStr) {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: `ctx` is the `ErrorSlot` the host passed for this call.
        let slot = unsafe { &mut *ctx.cast::<ErrorSlot>() };
        if slot.error.is_some() {
            return;
        }
        // SAFETY: strings valid for this call.
        let (detail, message) = unsafe {
            (
                detail.to_str_lossy().into_owned(),
                message.to_str_lossy().into_owned(),
            )
        };
        slot.error = Some(match kind {
            error_kind::PARAM => NodeError::param(&detail, message),
            error_kind::INPUT => NodeError::Input {
                port: detail,
                message,
            },
            error_kind::IO => NodeError::io(detail, std::io::Error::other(message)),
            error_kind::PANIC => NodeError::Failed(format!("plugin panicked: {message}")),
            _ => NodeError::Failed(message),
        });
    }));
}

impl ErrorSlot {
    fn sink(&mut self) -> abi::FfErrorSink {
        abi::FfErrorSink {
            ctx: (self as *mut ErrorSlot).cast(),
            set: set_error,
        }
    }

    fn into_error(self, plugin: &PluginIdentity, what: &str) -> NodeError {
        self.error.unwrap_or_else(|| {
            NodeError::Failed(format!(
                "plugin {} {}: {what} failed without saying why",
                plugin.name, plugin.version
            ))
        })
    }
}

/// Receives the outputs a plugin emits, copying each into a [`Stream`].
struct Outputs<'a> {
    info: &'a NodeTypeInfo,
    slots: &'a mut [Option<Arc<Stream>>],
    error: Option<String>,
}

unsafe extern "C" fn emit(ctx: *mut c_void, port: u32, value: *const abi::FfStream) -> u32 {
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: `ctx` is the `Outputs` the host passed for this call.
        let out = unsafe { &mut *ctx.cast::<Outputs<'_>>() };
        let Some(spec) = out.info.outputs.get(port as usize) else {
            out.error = Some(format!(
                "emitted on output number {port}, but node type `{}` has {} outputs",
                out.info.name,
                out.info.outputs.len()
            ));
            return abi::STATUS_ERROR;
        };
        if value.is_null() {
            out.error = Some(format!("emitted nothing (a null value) on `{}`", spec.name));
            return abi::STATUS_ERROR;
        }
        // SAFETY: the plugin keeps the view valid during this call.
        match unsafe { (*value).read() } {
            Ok(v) if v.stream_type() != spec.ty => {
                out.error = Some(format!(
                    "emitted {} on output `{}`, which is declared {}",
                    v.stream_type(),
                    spec.name,
                    spec.ty
                ));
                abi::STATUS_ERROR
            }
            Ok(v) => {
                out.slots[port as usize] = Some(Arc::new(v.to_stream()));
                abi::STATUS_OK
            }
            Err(e) => {
                out.error = Some(format!("emitted a bad value on `{}`: {e}", spec.name));
                abi::STATUS_ERROR
            }
        }
    }));
    r.unwrap_or(abi::STATUS_ERROR)
}

impl Outputs<'_> {
    fn emitter(&mut self) -> abi::FfEmitter {
        abi::FfEmitter {
            ctx: (self as *mut Self).cast(),
            emit,
        }
    }
}

/// A node type of a plugin.
pub(super) struct PluginFactory {
    pub(super) plugin: Arc<LoadedPlugin>,
    pub(super) index: u32,
    pub(super) info: NodeTypeInfo,
}

fn path_str(p: &Option<PathBuf>) -> String {
    p.as_ref()
        .map(|p| p.to_string_lossy().into_owned())
        .unwrap_or_default()
}

impl NodeFactory for PluginFactory {
    fn info(&self) -> &NodeTypeInfo {
        &self.info
    }

    fn plugin(&self) -> Option<&PluginIdentity> {
        Some(&self.plugin.identity)
    }

    fn build(&self, params: &ParamSet, ctx: &BuildContext) -> Result<Box<dyn Node>, NodeError> {
        let json = serde_json::to_string(&params_to_value(params))
            .map_err(|e| NodeError::Failed(format!("cannot pass parameters to plugin: {e}")))?;
        let out_dir = path_str(&ctx.out_dir);
        let graph_dir = ctx.graph_dir.to_string_lossy().into_owned();
        let bctx = abi::FfBuildContext {
            node_id: FfStr::new(&ctx.node_id),
            dt: ctx.dt,
            steps: ctx.steps,
            seed: ctx.seed,
            out_dir: FfStr::new(&out_dir),
            graph_dir: FfStr::new(&graph_dir),
        };
        let mut slot = ErrorSlot::default();
        let mut raw: *mut c_void = std::ptr::null_mut();
        // SAFETY: every pointer passed lives for the call; the plugin
        // catches its own panics.
        let status = unsafe {
            (self.plugin.table().create)(
                self.index,
                FfStr::new(&json),
                &bctx,
                &mut raw,
                slot.sink(),
            )
        };
        if status != abi::STATUS_OK || raw.is_null() {
            return Err(slot.into_error(&self.plugin.identity, "building the node"));
        }
        Ok(Box::new(LibraryNode {
            plugin: self.plugin.clone(),
            raw,
            info: self.info.clone(),
        }))
    }
}

/// A node living in a plugin library.
struct LibraryNode {
    plugin: Arc<LoadedPlugin>,
    raw: *mut c_void,
    info: NodeTypeInfo,
}

// SAFETY: the SDK requires plugin nodes to be `Send`; the pointer is owned.
unsafe impl Send for LibraryNode {}

impl Node for LibraryNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        // Views of every input value, alive until the call returns.
        let views: Vec<Vec<abi::StreamView<'_>>> = ctx
            .inputs
            .iter()
            .map(|vals| vals.iter().map(|s| abi::StreamView::new(s)).collect())
            .collect();
        let raws: Vec<Vec<abi::FfStream>> = views
            .iter()
            .map(|v| v.iter().map(|s| *s.raw()).collect())
            .collect();
        let inputs: Vec<abi::FfInput> = raws
            .iter()
            .map(|r| abi::FfInput {
                values: abi::FfSlice::new(r),
            })
            .collect();
        let out_dir = ctx
            .out_dir
            .map(|p| p.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut outputs = Outputs {
            info: &self.info,
            slots: ctx.outputs.as_mut_slice(),
            error: None,
        };
        let pctx = abi::FfProcessContext {
            step: ctx.step,
            time: ctx.time,
            dt: ctx.dt,
            elapsed: ctx.elapsed,
            inputs: abi::FfSlice::new(&inputs),
            out_dir: FfStr::new(&out_dir),
            emitter: outputs.emitter(),
        };
        let mut slot = ErrorSlot::default();
        // SAFETY: `raw` is a live node of this library; the context points
        // at data alive for the call.
        let status = unsafe { (self.plugin.table().process)(self.raw, &pctx, slot.sink()) };
        if let Some(e) = outputs.error {
            return Err(NodeError::Failed(e));
        }
        if status != abi::STATUS_OK {
            return Err(slot.into_error(&self.plugin.identity, "process"));
        }
        Ok(())
    }

    fn initial(&mut self, port: &str) -> Option<Stream> {
        let index = self.info.output_index(port)?;
        let mut slots = vec![None; self.info.outputs.len()];
        let mut outputs = Outputs {
            info: &self.info,
            slots: &mut slots,
            error: None,
        };
        let mut slot = ErrorSlot::default();
        // SAFETY: as in `process`.
        let status = unsafe {
            (self.plugin.table().initial)(self.raw, index as u32, outputs.emitter(), slot.sink())
        };
        if let Some(e) = outputs.error.take() {
            tracing::error!(plugin = %self.plugin.identity.name, "initial value of `{port}`: {e}");
            return None;
        }
        if status != abi::STATUS_OK {
            let e = slot.into_error(&self.plugin.identity, "initial");
            tracing::error!(plugin = %self.plugin.identity.name, "initial value of `{port}`: {e}");
            return None;
        }
        slots[index].take().map(Arc::unwrap_or_clone)
    }

    fn finish(&mut self, ctx: &FinishContext<'_>) -> Result<(), NodeError> {
        let out_dir = ctx
            .out_dir
            .map(|p| p.to_string_lossy().into_owned())
            .unwrap_or_default();
        let fctx = abi::FfFinishContext {
            steps: ctx.steps,
            time: ctx.time,
            out_dir: FfStr::new(&out_dir),
        };
        let mut slot = ErrorSlot::default();
        // SAFETY: as in `process`.
        let status = unsafe { (self.plugin.table().finish)(self.raw, &fctx, slot.sink()) };
        if status != abi::STATUS_OK {
            return Err(slot.into_error(&self.plugin.identity, "finish"));
        }
        Ok(())
    }
}

impl Drop for LibraryNode {
    fn drop(&mut self) {
        // SAFETY: `raw` came from this library's `create` and is dropped once;
        // the library is still loaded (we hold an `Arc` of it).
        unsafe { (self.plugin.table().destroy)(self.raw) };
    }
}

/// A validated parameter set written back in the graph's syntax, so the
/// plugin (which validates it again against the same declaration) sees
/// exactly the values the engine validated, defaults included.
pub(crate) fn params_to_value(p: &ParamSet) -> Value {
    let mut m = Mapping::new();
    for name in p.names() {
        if let Some(v) = p.get(name) {
            m.insert(Value::from(name), param_value(v));
        }
    }
    Value::Mapping(m)
}

fn param_value(v: &ParamValue) -> Value {
    fn vec3(v: glam::DVec3) -> Value {
        Value::Sequence(vec![v.x.into(), v.y.into(), v.z.into()])
    }
    fn keys<T>(keys: &[(f64, T)], interp: Interp, f: impl Fn(&T) -> Value) -> Value {
        let mut m = Mapping::new();
        let list = keys
            .iter()
            .map(|(t, v)| Value::Sequence(vec![(*t).into(), f(v)]))
            .collect();
        m.insert("keys".into(), Value::Sequence(list));
        let interp = match interp {
            Interp::Linear => "linear",
            Interp::Smooth => "smooth",
        };
        m.insert("interp".into(), interp.into());
        Value::Mapping(m)
    }
    match v {
        ParamValue::Float(Signal::Const(x)) => (*x).into(),
        ParamValue::Float(Signal::Keys(k, i)) => keys(k, *i, |x| (*x).into()),
        ParamValue::Vec3(Signal::Const(x)) => vec3(*x),
        ParamValue::Vec3(Signal::Keys(k, i)) => keys(k, *i, |x| vec3(*x)),
        ParamValue::Int(i) => (*i).into(),
        ParamValue::Bool(b) => (*b).into(),
        ParamValue::Str(s) => s.as_str().into(),
        ParamValue::List(l) => Value::Sequence(l.iter().map(param_value).collect()),
        ParamValue::Struct(s) => params_to_value(s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{ParamSpec, ParamType, validate_params};

    #[test]
    fn abi_mismatch_is_refused_naming_file_and_both_versions() {
        let e = check_header(Path::new("plugins/libold.so"), abi::MAGIC, 7, || 1).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("plugins/libold.so"), "{msg}");
        assert!(msg.contains("ABI version 7"), "{msg}");
        assert!(
            msg.contains(&format!("requires ABI version {}", abi::ABI_VERSION)),
            "{msg}"
        );
    }

    #[test]
    fn panic_abort_builds_are_refused_before_anything_is_called() {
        let e = check_header(Path::new("libp.so"), abi::MAGIC, abi::ABI_VERSION, || 0).unwrap_err();
        assert!(e.to_string().contains("panic = \"abort\""), "{e}");
        let e = check_header(Path::new("libp.so"), *b"NOTMAGIC", 1, || 1).unwrap_err();
        assert!(matches!(e, PluginError::Magic { .. }));
        check_header(Path::new("libp.so"), abi::MAGIC, abi::ABI_VERSION, || 1).unwrap();
    }

    #[test]
    fn validated_parameters_survive_the_trip_to_a_plugin() {
        let specs = vec![
            ParamSpec::float("current", "A", 1.0, "current"),
            ParamSpec::vec3("position", "m", [0.0, 0.0, 0.0], "centre"),
            ParamSpec::int("turns", "", 10, "turns"),
            ParamSpec::bool("on", true, "on"),
            ParamSpec::choice("mode", &["a", "b"], "a", "mode"),
            ParamSpec::list(
                "extra",
                ParamType::Struct {
                    fields: vec![ParamSpec::float("x", "m", 0.5, "x")],
                },
                "extras",
            ),
        ];
        let given: Value = serde_yaml::from_str(
            "current: {keys: [[0, 0], [0.5, 2.5]], interp: smooth}\nposition: {keys: [[0, [0,0,-1]], [1, [0,0,0.1]]]}\nturns: 3\nmode: b\nextra: [{x: 0.25}, {}]",
        )
        .unwrap();
        let set = validate_params(&specs, &given).unwrap();
        let json = serde_json::to_string(&params_to_value(&set)).unwrap();
        let back: Value = serde_json::from_str(&json).unwrap();
        assert_eq!(validate_params(&specs, &back).unwrap(), set);
    }
}
