//! What a plugin node sees and does in one step.

use std::path::Path;

use ferroflow_engine::node::NodeTypeInfo;
use ferroflow_engine::params::ParamSet;
use ferroflow_engine::plugin::abi::{
    self, FfEmitter, ImageRef, MeshRef, ParticlesRef, ScalarFieldRef, StreamRef, StreamView,
    VectorFieldRef,
};
use ferroflow_engine::stream::{Magnets, Metrics, Stream};

/// The plugin-side twin of the engine's `ProcessContext`: inputs are
/// borrowed views of the engine's values (no copy), outputs are owned
/// values handed to the engine.
pub struct Context<'a> {
    /// Step index, from 0.
    pub step: u64,
    /// Simulation time of this step, s.
    pub time: f64,
    /// Engine step, s.
    pub dt: f64,
    /// Simulated time since this node last ran, s.
    pub elapsed: f64,
    pub(crate) info: &'a NodeTypeInfo,
    pub(crate) params: &'a ParamSet,
    pub(crate) inputs: Vec<Vec<StreamRef<'a>>>,
    pub(crate) out_dir: Option<&'a Path>,
    pub(crate) emitter: &'a FfEmitter,
}

impl<'a> Context<'a> {
    /// The node's parameters (validated; keyframed ones read with `f64_at(name, ctx.time)`).
    pub fn params(&self) -> &ParamSet {
        self.params
    }

    /// Output directory of the run, if it writes files.
    pub fn out_dir(&self) -> Option<&Path> {
        self.out_dir
    }

    fn slot(&self, port: &str) -> &[StreamRef<'a>] {
        let i = self
            .info
            .input_index(port)
            .unwrap_or_else(|| panic!("node type `{}` has no input `{port}`", self.info.name));
        &self.inputs[i]
    }

    /// The value on input `port` (the first, for a multi-input), if any yet.
    pub fn input(&self, port: &str) -> Option<&StreamRef<'a>> {
        self.slot(port).first()
    }

    /// Every value on a multi-input `port`.
    pub fn inputs(&self, port: &str) -> impl Iterator<Item = &StreamRef<'a>> {
        self.slot(port).iter()
    }

    /// Input `port` as particles.
    pub fn particles(&self, port: &str) -> Option<ParticlesRef<'a>> {
        match self.input(port) {
            Some(StreamRef::Particles(p)) => Some(*p),
            _ => None,
        }
    }

    /// Input `port` as a scalar field.
    pub fn scalar_field(&self, port: &str) -> Option<ScalarFieldRef<'a>> {
        match self.input(port) {
            Some(StreamRef::ScalarField(f)) => Some(*f),
            _ => None,
        }
    }

    /// Input `port` as a vector field.
    pub fn vector_field(&self, port: &str) -> Option<VectorFieldRef<'a>> {
        match self.input(port) {
            Some(StreamRef::VectorField(f)) => Some(*f),
            _ => None,
        }
    }

    /// Input `port` as a mesh.
    pub fn mesh(&self, port: &str) -> Option<MeshRef<'a>> {
        match self.input(port) {
            Some(StreamRef::Mesh(m)) => Some(*m),
            _ => None,
        }
    }

    /// Input `port` as an image.
    pub fn image(&self, port: &str) -> Option<ImageRef<'a>> {
        match self.input(port) {
            Some(StreamRef::Image(i)) => Some(*i),
            _ => None,
        }
    }

    /// Input `port` as magnets.
    pub fn magnets(&self, port: &str) -> Option<&Magnets> {
        match self.input(port) {
            Some(StreamRef::Magnets(m)) => Some(m),
            _ => None,
        }
    }

    /// Input `port` as metrics.
    pub fn metrics(&self, port: &str) -> Option<&Metrics> {
        match self.input(port) {
            Some(StreamRef::Metrics(m)) => Some(m),
            _ => None,
        }
    }

    /// Publishes `value` on output `port` for this step. The engine copies
    /// it and checks it against the port's declared type; a refusal fails
    /// the node with the engine's reason once `process` returns.
    pub fn emit(&mut self, port: &str, value: impl Into<Stream>) {
        let i = self
            .info
            .output_index(port)
            .unwrap_or_else(|| panic!("node type `{}` has no output `{port}`", self.info.name));
        emit_to(self.emitter, i as u32, &value.into());
    }
}

/// Hands `value` to the host's emitter.
pub(crate) fn emit_to(e: &FfEmitter, port: u32, value: &Stream) {
    let view = StreamView::new(value);
    // SAFETY: the emitter is the host's, valid for the current call; the
    // view borrows `value`, which outlives the call. The host records its
    // own reason when it refuses, so the status needs no handling here.
    let _status = unsafe { (e.emit)(e.ctx, port, view.raw() as *const abi::FfStream) };
}
