//! ferroflow's built-in nodes, one module per node family.

use ferroflow_engine::node::Registry;

pub mod coils;
pub mod export;
pub mod force;
pub mod isa;
#[cfg(target_arch = "x86_64")]
pub mod lanes8;
pub mod lattice;
pub mod magnetization;
pub mod magnets;
pub mod probe;
pub mod render;
pub mod sph;
pub mod spikes;
pub mod surface;
#[cfg(test)]
mod testutil;

/// A node's phase times as `Node::phase_seconds` reports them: each name
/// with its seconds.
pub(crate) fn named_seconds(names: &[&str], seconds: &[f64]) -> Vec<(String, f64)> {
    names
        .iter()
        .zip(seconds)
        .map(|(name, s)| (name.to_string(), *s))
        .collect()
}

/// A registry holding every built-in node type.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    register_all(&mut r);
    r
}

/// Registers every built-in node type.
pub fn register_all(r: &mut Registry) {
    lattice::register(r);
    sph::register(r);
    magnets::register(r);
    coils::register(r);
    magnetization::register(r);
    force::register(r);
    render::register(r);
    spikes::register(r);
    surface::register(r);
    export::register(r);
    probe::register(r);
}
