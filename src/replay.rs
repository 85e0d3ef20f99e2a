//! `ferroflow replay RUN.mcap`: re-run chosen nodes on recorded inputs.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::Args;
use ferroflow_engine::record::RecordingReader;
use ferroflow_engine::replay::{ReplayOptions, ReplaySetup, prepare};
use ferroflow_engine::run::Observer;

/// Arguments of `ferroflow replay`.
#[derive(Args)]
pub struct ReplayArgs {
    /// The recording to replay.
    pub recording: PathBuf,
    /// Nodes to run live (comma-separated ids); everything downstream of them runs live too.
    #[arg(long, value_delimiter = ',', value_name = "IDS")]
    pub recompute: Vec<String>,
    /// Recompute only the named nodes, not what is downstream of them.
    #[arg(long)]
    pub only: bool,
    /// Override a parameter: `node.param=value` (its node is recomputed); repeatable.
    #[arg(long = "set", value_name = "K=V")]
    pub set: Vec<String>,
    /// Output directory of the replay's own recording (default `<recording dir>/replay/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compare every recomputed stream with the recording; exit 1 on a difference.
    #[arg(long)]
    pub verify: bool,
    /// Start at this simulation time, s (recomputed nodes start fresh there).
    #[arg(long, value_name = "T")]
    pub from: Option<f64>,
    /// Stop after this simulation time, s.
    #[arg(long, value_name = "T")]
    pub to: Option<f64>,
    /// Load node types from a plugin library (repeatable); the recording's own plugins load by themselves.
    #[arg(long = "plugin", value_name = "PATH")]
    pub plugins: Vec<PathBuf>,
    /// Replay even when a plugin library differs from the build the recording used.
    #[arg(long)]
    pub allow_plugin_change: bool,
    /// Do not record the replay.
    #[arg(long)]
    pub no_record: bool,
    /// As for `run`: flush the replay's recording every MB (0 = every step).
    #[arg(long, value_name = "MB", default_value_t = 1.0)]
    pub flush_mb: f64,
}

pub fn replay(args: ReplayArgs) -> Result<ExitCode> {
    let (mut setup, out_dir) = plan(&args)?;
    for w in &setup.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(why) = &setup.scan.truncated {
        eprintln!("warning: {}: {why}", args.recording.display());
    }
    eprintln!(
        "replaying steps {}..{} of {}; live: {}",
        setup.from_step,
        setup.steps,
        args.recording.display(),
        if setup.live.is_empty() {
            "none (playback only)".to_string()
        } else {
            setup.live.join(", ")
        }
    );
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || {
            if c.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
    }
    let mut recorder = if args.no_record {
        None
    } else {
        Some(crate::record::start_with(
            &setup.info,
            &out_dir,
            args.flush_mb,
            setup.from_step,
        )?)
    };
    let steps = setup.steps;
    let from_step = setup.from_step;
    let result = {
        let mut observers: Vec<&mut dyn Observer> = Vec::new();
        if let Some(r) = recorder.as_mut() {
            observers.push(r);
        }
        if args.verify {
            observers.push(&mut setup.verifier);
        }
        setup.engine.run(steps, &mut observers, &cancel)
    };
    let recording = crate::record::finish(recorder, result.as_ref().ok());
    let report =
        result.with_context(|| format!("replay of {} stopped", args.recording.display()))?;
    recording?;
    eprintln!(
        "{} steps replayed (live from step {from_step})",
        report.steps.saturating_sub(from_step)
    );
    if args.verify && !verified(&setup) {
        return Ok(ExitCode::from(1));
    }
    Ok(if report.cancelled {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}

/// Reads the recording, loads its plugins and prepares the replay; creates
/// the output directory only once all of that worked.
fn plan(args: &ReplayArgs) -> Result<(ReplaySetup, PathBuf)> {
    // Read the recording's head first: a missing, empty or foreign file is
    // reported as such before anything is created.
    let head = RecordingReader::open(&args.recording)?;
    // The plugins of the recording (by their recorded absolute paths; those
    // given with `--plugin` at record time are not in the graph YAML) and
    // any named here.
    let mut plugins = args.plugins.clone();
    if let Some(run) = head.run_info() {
        plugins.extend(
            run.plugins
                .iter()
                .map(|p| p.path.clone())
                .filter(|p| p.exists()),
        );
    }
    drop(head);
    let registry = crate::run::registry_with_plugins(&plugins)?;
    let out_dir = args.out.clone().unwrap_or_else(|| {
        args.recording
            .parent()
            .map(|p| p.join("replay"))
            .unwrap_or_else(|| PathBuf::from("replay"))
    });
    let target = out_dir.join(ferroflow_engine::record::RECORDING_FILE);
    if !args.no_record && same_file(&target, &args.recording) {
        bail!(
            "the replay would overwrite the recording it reads ({}): choose another --out",
            target.display()
        );
    }
    let opts = ReplayOptions {
        recompute: args.recompute.clone(),
        set: args.set.clone(),
        only_named: args.only,
        from: args.from,
        to: args.to,
        allow_plugin_change: args.allow_plugin_change,
    };
    let setup = prepare(
        &args.recording,
        &registry,
        &opts,
        Some(&out_dir),
        crate::record::command_line(),
    )
    .with_context(|| format!("cannot replay {}", args.recording.display()))?;
    // Created once the replay can start: a refused replay leaves nothing behind.
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output directory {}", out_dir.display()))?;
    Ok((setup, out_dir))
}

/// Prints the verdict of `--verify`: false on a difference, and when it
/// compared nothing (that proves nothing).
fn verified(setup: &ReplaySetup) -> bool {
    if let Some(d) = setup.verifier.first_difference() {
        eprintln!("verify: FAILED: {d}");
        return false;
    }
    if setup.verifier.compared() == 0 {
        eprintln!("verify: FAILED: {}", nothing_compared(setup));
        return false;
    }
    eprintln!(
        "verify: ok: {} recomputed messages match the recording",
        setup.verifier.compared()
    );
    true
}

/// Both paths name one existing file (a path that does not exist yet is
/// no file to overwrite).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Why `--verify` compared no message: it proves nothing, so it fails.
fn nothing_compared(setup: &ReplaySetup) -> String {
    let mut why = if setup.live.is_empty() {
        "nothing was recomputed, so nothing was compared: name nodes with --recompute or --set"
            .to_string()
    } else {
        format!(
            "0 messages compared: the recording holds no message of the recomputed nodes ({}) in steps {}..{}",
            setup.live.join(", "),
            setup.from_step,
            setup.steps
        )
    };
    if let Some(cut) = &setup.scan.truncated {
        why.push_str(&format!("; {}: {cut}", setup.scan.path.display()));
    }
    why
}
