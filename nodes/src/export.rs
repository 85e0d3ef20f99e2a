//! `export_mesh`: writes each mesh it receives as a numbered file.
pub fn register(_r: &mut ferroflow_engine::node::Registry) {}
