//! The SDK for ferroflow node plugins.
//!
//! A plugin is a `cdylib` crate that depends on this one. It declares node
//! types exactly as built-in nodes do (a [`NodeTypeInfo`] with ports and
//! parameters, a constructor, a `process` step), reads its inputs as
//! borrowed views of the built-in stream types, emits owned values, and
//! exports its one entry point with [`export_plugin!`]. It writes no
//! `unsafe` code: the SDK owns the C ABI ([`abi`]), catches every panic at
//! the boundary (it becomes that node's error, with its message), and
//! forwards `tracing` events to the host's log.
//!
//! ```
//! use ferroflow_plugin::prelude::*;
//!
//! /// Emits `value` as a metric each step.
//! struct Constant(f64);
//!
//! impl PluginNode for Constant {
//!     fn process(&mut self, ctx: &mut Context<'_>) -> Result<(), NodeError> {
//!         let mut m = Metrics::default();
//!         m.push("value", self.0 * ctx.params().f64_at("gain", ctx.time));
//!         ctx.emit("out", m);
//!         Ok(())
//!     }
//! }
//!
//! fn register(p: &mut Plugin) {
//!     p.register_fn(
//!         NodeTypeInfo::new("constant", "Emits a constant.")
//!             .output(PortSpec::new("out", StreamType::Metrics, "the value"))
//!             .param(ParamSpec::float("gain", "", 1.0, "factor (keyframeable)")),
//!         |_params, _ctx| Ok(Box::new(Constant(2.0))),
//!     );
//! }
//!
//! ferroflow_plugin::export_plugin!(register);
//! # fn main() {}
//! ```
//!
//! Build it with `cargo build --release -p my-plugin` and load it with
//! `plugins: [path/to/libmy_plugin.so]` in a graph (relative to the graph
//! file) or `ferroflow run --plugin path/to/libmy_plugin.so`.

mod context;
mod entry;
mod log;

pub use context::Context;
pub use ferroflow_engine::node::{BuildContext, FinishContext, NodeError, NodeTypeInfo, PortSpec};
pub use ferroflow_engine::params::{ParamSet, ParamSpec, ParamType, ParamValue, Signal};
pub use ferroflow_engine::plugin::abi;
pub use ferroflow_engine::plugin::abi::{
    ImageRef, MeshRef, ParticlesRef, ScalarFieldRef, StreamRef, VectorFieldRef,
};
pub use ferroflow_engine::stream::{
    FieldSource, Image, Magnets, Mesh, Metrics, Particles, ScalarField, SourceKind, Stream,
    StreamType, VectorField,
};
pub use glam;
/// `tracing`, whose events the SDK forwards to the host log.
pub use tracing;

/// Re-exported engine declarations.
pub use ferroflow_engine::node;
pub use ferroflow_engine::params;

/// The names a plugin author needs.
pub mod prelude {
    pub use crate::{
        BuildContext, Context, FieldSource, FinishContext, Image, ImageRef, Magnets, Mesh, MeshRef,
        Metrics, NodeError, NodeTypeInfo, ParamSet, ParamSpec, ParamType, Particles, ParticlesRef,
        Plugin, PluginNode, PortSpec, ScalarField, ScalarFieldRef, SourceKind, Stream, StreamRef,
        StreamType, VectorField, VectorFieldRef,
    };
    pub use glam::{DVec3, Vec3};
}

/// A running plugin node: the plugin-side twin of the engine's `Node`.
/// One required method; the rest have defaults.
pub trait PluginNode: Send {
    /// Runs one step: read inputs, emit outputs.
    fn process(&mut self, ctx: &mut Context<'_>) -> Result<(), NodeError>;

    /// The value `@prev` consumers of output `port` see at step 0 (default: none).
    fn initial(&mut self, _port: &str) -> Option<Stream> {
        None
    }

    /// Called once after the last step.
    fn finish(&mut self, _ctx: &FinishContext<'_>) -> Result<(), NodeError> {
        Ok(())
    }
}

type Builder =
    Box<dyn Fn(&ParamSet, &BuildContext) -> Result<Box<dyn PluginNode>, NodeError> + Send + Sync>;

/// The node types a plugin declares (what its `register` function fills).
#[derive(Default)]
pub struct Plugin {
    types: Vec<(NodeTypeInfo, Builder)>,
}

impl Plugin {
    /// Declares a node type and its constructor. The parameters handed to
    /// `build` were validated against `info.params` (defaults filled in);
    /// refuse values you cannot use with [`NodeError::param`].
    pub fn register_fn<F>(&mut self, info: NodeTypeInfo, build: F)
    where
        F: Fn(&ParamSet, &BuildContext) -> Result<Box<dyn PluginNode>, NodeError>
            + Send
            + Sync
            + 'static,
    {
        self.types.push((info, Box::new(build)));
    }

    /// The declarations so far.
    pub fn node_types(&self) -> impl Iterator<Item = &NodeTypeInfo> {
        self.types.iter().map(|(i, _)| i)
    }
}

/// Exports the plugin's ABI header and entry point. Call it once, at the
/// crate root, with the function that registers the node types:
/// `ferroflow_plugin::export_plugin!(register);` where
/// `fn register(p: &mut Plugin)`. The plugin's name and version are its
/// crate's (`CARGO_PKG_NAME`, `CARGO_PKG_VERSION`).
#[macro_export]
macro_rules! export_plugin {
    ($register:path) => {
        /// ABI header read by the engine before it calls anything.
        #[unsafe(no_mangle)]
        pub static FERROFLOW_PLUGIN_HEADER: $crate::abi::PluginHeader =
            $crate::abi::PluginHeader::new(cfg!(panic = "unwind"));

        /// The plugin's entry point (called by the engine once the header checks pass).
        #[unsafe(no_mangle)]
        pub extern "C" fn ferroflow_plugin_entry(
            host: *const $crate::abi::FfHost,
        ) -> *const $crate::abi::FfPlugin {
            $crate::__private::entry(
                host,
                env!("CARGO_PKG_NAME"),
                env!("CARGO_PKG_VERSION"),
                $register,
            )
        }
    };
}

#[doc(hidden)]
pub mod __private {
    pub use crate::entry::entry;
}
