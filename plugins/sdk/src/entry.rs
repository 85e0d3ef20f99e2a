//! The plugin side of the ABI: the entry point and the `extern "C"`
//! functions of the table. Every one of them catches panics: unwinding out
//! of an `extern "C"` function would abort the host process.

use std::any::Any;
use std::cell::RefCell;
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Once, OnceLock};

use ferroflow_engine::node::{BuildContext, FinishContext, NodeError, NodeTypeInfo};
use ferroflow_engine::params::{ParamSet, validate_params};
use ferroflow_engine::plugin::abi::{
    self, ABI_VERSION, FfErrorSink, FfHost, FfPlugin, FfStr, STATUS_ERROR, STATUS_OK, error_kind,
};
use ferroflow_engine::spec::Seg;

use crate::context::{Context, emit_to};
use crate::{Plugin, PluginNode};

/// Everything the library keeps after its entry point ran once.
struct State {
    plugin: Plugin,
    // Kept alive: the table points into it.
    _json: String,
    table: FfPlugin,
}

// SAFETY: the table's pointers refer to `'static` strings and to `_json`,
// which never changes after initialization.
unsafe impl Sync for State {}
unsafe impl Send for State {}

static STATE: OnceLock<Result<State, String>> = OnceLock::new();

/// A node built by this library, as the host holds it.
struct NodeBox {
    node: Box<dyn PluginNode>,
    info: &'static NodeTypeInfo,
    params: ParamSet,
}

fn state() -> &'static State {
    match STATE.get() {
        Some(Ok(s)) => s,
        // The host only calls the table it was given, which exists only after success.
        _ => panic!("ferroflow plugin called before its entry point succeeded"),
    }
}

/// The body of the exported `ferroflow_plugin_entry` (see `export_plugin!`).
#[allow(clippy::not_unsafe_ptr_arg_deref)]
pub fn entry(
    host: *const FfHost,
    name: &'static str,
    version: &'static str,
    register: fn(&mut Plugin),
) -> *const FfPlugin {
    if host.is_null() {
        return std::ptr::null();
    }
    // SAFETY: the host passes a pointer to its static `FfHost`.
    let host: &'static FfHost = unsafe { &*host };
    if host.abi_version != ABI_VERSION {
        return std::ptr::null();
    }
    crate::log::install(host.log, host.max_log_level);
    install_panic_hook();
    let state = STATE.get_or_init(|| {
        let built = catch_unwind(|| {
            let mut plugin = Plugin::default();
            register(&mut plugin);
            let infos: Vec<&NodeTypeInfo> = plugin.node_types().collect();
            let json = serde_json::to_string(&infos)
                .map_err(|e| format!("cannot describe its node types: {e}"))?;
            Ok::<_, String>((plugin, json))
        });
        let (plugin, json) = match built {
            Ok(Ok(v)) => v,
            Ok(Err(e)) => return Err(e),
            Err(p) => {
                return Err(format!(
                    "registering node types panicked: {}",
                    panic_text(p)
                ));
            }
        };
        let table = FfPlugin {
            abi_version: ABI_VERSION,
            name: FfStr::new(name),
            version: FfStr::new(version),
            node_types_json: FfStr::new(&json),
            create,
            initial,
            process,
            finish,
            destroy,
        };
        Ok(State {
            plugin,
            _json: json,
            table,
        })
    });
    match state {
        Ok(s) => &s.table,
        Err(e) => {
            tracing::error!("plugin {name} {version}: {e}");
            std::ptr::null()
        }
    }
}

thread_local! {
    /// Message and place of the last panic on this thread (set by the hook).
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn install_panic_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // This library has its own copy of std, so this hook sees only the
        // plugin's panics. It records the place; the message travels back
        // to the host as the node's error instead of being printed.
        std::panic::set_hook(Box::new(|info| {
            let place = info
                .location()
                .map(|l| format!(" (at {}:{}:{})", l.file(), l.line(), l.column()))
                .unwrap_or_default();
            LAST_PANIC.with(|p| *p.borrow_mut() = Some(place));
        }));
    });
}

fn panic_text(payload: Box<dyn Any + Send>) -> String {
    let msg = if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(a panic with a non-string payload)".to_string()
    };
    let place = LAST_PANIC
        .with(|p| p.borrow_mut().take())
        .unwrap_or_default();
    format!("{msg}{place}")
}

/// An error on its way to the host: kind, detail, message.
type Failure = (u32, String, String);

fn from_node_error(e: NodeError) -> Failure {
    match e {
        NodeError::Param { path, message } => {
            let dotted: Vec<String> = path
                .0
                .iter()
                .map(|s| match s {
                    Seg::Key(k) => k.clone(),
                    Seg::Index(i) => i.to_string(),
                })
                .collect();
            (error_kind::PARAM, dotted.join("."), message)
        }
        NodeError::Input { port, message } => (error_kind::INPUT, port, message),
        NodeError::Io { context, source } => (error_kind::IO, context, source.to_string()),
        NodeError::Failed(m) => (error_kind::FAILED, String::new(), m),
    }
}

/// Runs `f`, turning an error or a panic into a report on `err`.
fn guard(err: &FfErrorSink, f: impl FnOnce() -> Result<(), Failure>) -> u32 {
    let (kind, detail, message) = match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => return STATUS_OK,
        Ok(Err(failure)) => failure,
        Err(payload) => (error_kind::PANIC, String::new(), panic_text(payload)),
    };
    // SAFETY: the sink is the host's, valid for this call.
    unsafe { (err.set)(err.ctx, kind, FfStr::new(&detail), FfStr::new(&message)) };
    STATUS_ERROR
}

fn failed(m: impl Into<String>) -> Failure {
    (error_kind::FAILED, String::new(), m.into())
}

/// # Safety
/// `s` must be valid for the call.
unsafe fn opt_path<'a>(s: FfStr) -> Option<&'a Path> {
    // SAFETY: forwarded.
    let s = unsafe { s.to_str() }.ok()?;
    (!s.is_empty()).then(|| Path::new(s))
}

unsafe extern "C" fn create(
    type_index: u32,
    params_json: FfStr,
    ctx: *const abi::FfBuildContext,
    node: *mut *mut c_void,
    err: FfErrorSink,
) -> u32 {
    guard(&err, || {
        let st = state();
        let (info, build) = st
            .plugin
            .types
            .get(type_index as usize)
            .ok_or_else(|| failed(format!("no node type number {type_index}")))?;
        // SAFETY: the host passes strings and a context valid for the call.
        let (json, ctx) = unsafe { (params_json.to_str_lossy(), &*ctx) };
        let value: serde_yaml::Value = serde_json::from_str(&json)
            .map_err(|e| failed(format!("cannot read the parameters the engine passed: {e}")))?;
        let params = validate_params(&info.params, &value).map_err(|errs| {
            let e = &errs[0];
            let dotted: Vec<String> = e
                .path
                .0
                .iter()
                .map(|s| match s {
                    Seg::Key(k) => k.clone(),
                    Seg::Index(i) => i.to_string(),
                })
                .collect();
            (error_kind::PARAM, dotted.join("."), e.message.clone())
        })?;
        // SAFETY: strings of the context, valid for the call.
        let bctx = unsafe {
            BuildContext {
                node_id: ctx.node_id.to_str_lossy().into_owned(),
                dt: ctx.dt,
                steps: ctx.steps,
                seed: ctx.seed,
                out_dir: opt_path(ctx.out_dir).map(Path::to_path_buf),
                graph_dir: PathBuf::from(ctx.graph_dir.to_str_lossy().into_owned()),
            }
        };
        let built = build(&params, &bctx).map_err(from_node_error)?;
        let boxed = Box::new(NodeBox {
            node: built,
            info,
            params,
        });
        // SAFETY: the host passes a place for the node pointer.
        unsafe { *node = Box::into_raw(boxed).cast() };
        Ok(())
    })
}

unsafe extern "C" fn process(
    node: *mut c_void,
    ctx: *const abi::FfProcessContext,
    err: FfErrorSink,
) -> u32 {
    guard(&err, || {
        // SAFETY: `node` came from `create`; the host gives it to one call at a time.
        let nb = unsafe { &mut *node.cast::<NodeBox>() };
        // SAFETY: the context and everything it points at live for the call.
        let ctx = unsafe { &*ctx };
        // SAFETY: as above.
        let slots = unsafe { ctx.inputs.as_slice() };
        let mut inputs = Vec::with_capacity(slots.len());
        for s in slots {
            // SAFETY: as above.
            let vals = unsafe { s.values.as_slice() };
            let mut refs = Vec::with_capacity(vals.len());
            for v in vals {
                // SAFETY: as above.
                refs.push(unsafe { v.read() }.map_err(|e| failed(format!("bad input: {e}")))?);
            }
            inputs.push(refs);
        }
        if inputs.len() != nb.info.inputs.len() {
            return Err(failed(format!(
                "the engine passed {} inputs, node type `{}` declares {}",
                inputs.len(),
                nb.info.name,
                nb.info.inputs.len()
            )));
        }
        let mut pctx = Context {
            step: ctx.step,
            time: ctx.time,
            dt: ctx.dt,
            elapsed: ctx.elapsed,
            info: nb.info,
            params: &nb.params,
            inputs,
            // SAFETY: as above.
            out_dir: unsafe { opt_path(ctx.out_dir) },
            emitter: &ctx.emitter,
        };
        nb.node.process(&mut pctx).map_err(from_node_error)
    })
}

unsafe extern "C" fn initial(
    node: *mut c_void,
    port: u32,
    out: abi::FfEmitter,
    err: FfErrorSink,
) -> u32 {
    guard(&err, || {
        // SAFETY: as in `process`.
        let nb = unsafe { &mut *node.cast::<NodeBox>() };
        let name = nb
            .info
            .outputs
            .get(port as usize)
            .map(|p| p.name.clone())
            .ok_or_else(|| failed(format!("no output number {port}")))?;
        if let Some(v) = nb.node.initial(&name) {
            emit_to(&out, port, &v);
        }
        Ok(())
    })
}

unsafe extern "C" fn finish(
    node: *mut c_void,
    ctx: *const abi::FfFinishContext,
    err: FfErrorSink,
) -> u32 {
    guard(&err, || {
        // SAFETY: as in `process`.
        let (nb, ctx) = unsafe { (&mut *node.cast::<NodeBox>(), &*ctx) };
        let fctx = FinishContext {
            steps: ctx.steps,
            time: ctx.time,
            // SAFETY: as above.
            out_dir: unsafe { opt_path(ctx.out_dir) },
        };
        nb.node.finish(&fctx).map_err(from_node_error)
    })
}

unsafe extern "C" fn destroy(node: *mut c_void) {
    if node.is_null() {
        return;
    }
    // SAFETY: `node` came from `create` and the host drops it once.
    let nb = unsafe { Box::from_raw(node.cast::<NodeBox>()) };
    if let Err(p) = catch_unwind(AssertUnwindSafe(move || drop(nb))) {
        tracing::error!("dropping a node panicked: {}", panic_text(p));
    }
}
