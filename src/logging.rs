//! Logging and tracing: `RUST_LOG` filters stderr logs; `--trace FILE`
//! writes a Chrome/Perfetto trace with a span per node per step.

use std::path::Path;

use anyhow::Context;

use tracing_subscriber::prelude::*;
use tracing_subscriber::{EnvFilter, fmt};

/// Keeps the trace file open until dropped.
pub struct LogGuard {
    _chrome: Option<tracing_chrome::FlushGuard>,
}

/// Installs the global subscriber. Logs go to stderr (default level `warn`).
/// Fails, naming the file, when the trace file cannot be created (the
/// tracing-chrome layer would panic on it).
pub fn init(trace: Option<&Path>) -> anyhow::Result<LogGuard> {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    let stderr = fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_filter(filter);
    let (chrome, guard) = match trace {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| {
                format!("cannot create the trace file {} (--trace)", path.display())
            })?;
            let (layer, guard) = tracing_chrome::ChromeLayerBuilder::new()
                .writer(file)
                .include_args(true)
                .build();
            (Some(layer), Some(guard))
        }
        None => (None, None),
    };
    let _ = tracing_subscriber::registry()
        .with(stderr)
        .with(chrome)
        .try_init();
    Ok(LogGuard { _chrome: guard })
}
