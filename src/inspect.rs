//! `ferroflow inspect RUN.mcap`: what a recording holds.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use ferroflow_engine::record::RecordingScan;

/// Arguments of `ferroflow inspect`.
#[derive(Args)]
pub struct InspectArgs {
    /// The recording (`out/<graph>/run.mcap`).
    pub recording: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn inspect(args: InspectArgs) -> Result<ExitCode> {
    let scan = RecordingScan::scan(&args.recording)?;
    if let Some(why) = &scan.truncated {
        eprintln!("warning: {}: {why}", args.recording.display());
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&scan)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("recording {}", args.recording.display());
    match &scan.run {
        Some(run) => {
            println!("  engine   ferroflow {}", run.engine_version);
            println!("  command  {}", run.command_line);
            println!(
                "  graph    {} (seed {}, dt {} s)",
                run.graph_file, run.seed, run.dt
            );
            for p in &run.plugins {
                println!("  plugin   {p}");
            }
            if !run.replay_of.is_empty() {
                println!(
                    "  replay of {} (recomputed: {})",
                    run.replay_of, run.recomputed
                );
            }
        }
        None => println!("  (no ferroflow run metadata: not written by ferroflow)"),
    }
    let state = match (scan.end_steps, scan.cancelled) {
        (Some(n), false) => format!("{n} steps, complete"),
        (Some(n), true) => format!("{n} steps, interrupted (Ctrl-C)"),
        (None, _) => format!("cut off: {} steps readable", scan.steps()),
    };
    println!(
        "  time     {:.6} s .. {:.6} s, {} messages, {state}",
        scan.first_time, scan.last_time, scan.messages
    );
    println!();
    println!(
        "{:<32} {:<24} {:>9} {:>12} {:>12} {:>12}",
        "topic", "schema", "messages", "first s", "last s", "bytes"
    );
    for t in &scan.topics {
        println!(
            "{:<32} {:<24} {:>9} {:>12.6} {:>12.6} {:>12}",
            t.topic, t.schema, t.messages, t.first_time, t.last_time, t.bytes
        );
    }
    if let Some(run) = &scan.run {
        println!("\ngraph (resolved):");
        for line in run.graph_yaml.lines() {
            println!("  {line}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
