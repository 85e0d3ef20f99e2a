//! Starting and closing the recording of `run` and `replay`.

use std::path::Path;

use anyhow::{Context, Result};
use ferroflow_engine::graph::Graph;
use ferroflow_engine::record::{RECORDING_FILE, RecordOptions, Recorder, RunInfo};
use ferroflow_engine::run::RunReport;

/// The command line as typed, for the recording's metadata.
pub fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Creates `out_dir/run.mcap` for `graph`; fails before the first step when
/// the file cannot be written.
pub fn start(
    graph: &Graph,
    steps: u64,
    out_dir: &Path,
    flush_mb: f64,
    from_step: u64,
) -> Result<Recorder> {
    let info = RunInfo::for_graph(graph, steps, command_line());
    start_with(&info, out_dir, flush_mb, from_step)
}

/// As [`start`], with the metadata given.
pub fn start_with(
    info: &RunInfo,
    out_dir: &Path,
    flush_mb: f64,
    from_step: u64,
) -> Result<Recorder> {
    if !(flush_mb >= 0.0 && flush_mb.is_finite()) {
        anyhow::bail!("--flush-mb must be a number of megabytes >= 0, got {flush_mb}");
    }
    let options = RecordOptions {
        flush_bytes: (flush_mb * 1e6) as u64,
        from_step,
        ..RecordOptions::default()
    };
    Ok(Recorder::create(
        &out_dir.join(RECORDING_FILE),
        info,
        options,
    )?)
}

/// Closes the recording (after a failed run too, so what was recorded stays readable).
pub fn finish(recorder: Option<Recorder>, report: Option<&RunReport>) -> Result<()> {
    let Some(r) = recorder else { return Ok(()) };
    let path = r.path().to_path_buf();
    let summary = r
        .finish(report.map(|r| (r.steps, r.cancelled)))
        .with_context(|| format!("the recording {} is incomplete", path.display()))?;
    eprintln!(
        "recorded {} messages ({:.1} MB, {:.1} MB on disk) to {}",
        summary.messages,
        summary.message_bytes as f64 / 1e6,
        summary.file_bytes as f64 / 1e6,
        summary.path.display()
    );
    Ok(())
}
