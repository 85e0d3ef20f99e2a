//! Integration tests over the public interfaces: the CLI, YAML graphs,
//! recordings and plugins. One binary (`integration`) so they link once.
//! Each area of the project adds a module here.

mod support;
mod test_nodes;

mod cli;
mod fuzz;
mod magnetics;
mod pipeline;
mod plugins;
mod record;
mod render;
mod replay;
mod rosensweig;
mod scheduler;
mod sph;
mod spikes;
mod surface;
mod sweep;
mod sweep_slurm;
mod validation;
