//! `ferroflow run`, `validate`, `nodes` and `schema`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use ferroflow_engine::graph::{Graph, load_graph};
use ferroflow_engine::node::Registry;
use ferroflow_engine::run::{BoxError, Engine, Observer, RunReport};
use ferroflow_engine::stream::Stream;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `ferroflow run`.
#[derive(Args)]
pub struct RunArgs {
    /// The graph file.
    pub graph: PathBuf,
    /// Output directory (default `out/<graph file stem>/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run this many steps instead of the graph's clock.
    #[arg(long, conflicts_with = "duration")]
    pub steps: Option<u64>,
    /// Run this many simulated seconds instead of the graph's clock.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override a parameter: `node.param=value` (YAML value syntax); repeatable.
    #[arg(long = "set", value_name = "K=V")]
    pub set: Vec<String>,
    /// Write a Chrome/Perfetto trace (a span per node per step) to FILE.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Do not record the run's streams to DIR/run.mcap.
    #[arg(long)]
    pub no_record: bool,
    /// Make the recording readable after a crash at the first step end past
    /// this many MB of new messages (0 = after every step).
    #[arg(long, value_name = "MB", default_value_t = 1.0)]
    pub flush_mb: f64,
    /// Load node types from a plugin library (repeatable).
    #[arg(long = "plugin", value_name = "PATH")]
    pub plugins: Vec<PathBuf>,
}

/// The registry of every node type the CLI knows.
pub fn registry() -> Registry {
    ferroflow_nodes::registry()
}

/// The built-in node types plus those of the `--plugin` libraries.
pub fn registry_with_plugins(plugins: &[PathBuf]) -> Result<Registry> {
    let mut r = registry();
    ferroflow_engine::plugin::load_into(plugins, &mut r).context("cannot load --plugin")?;
    Ok(r)
}

fn load(path: &Path, set: &[String], registry: &Registry) -> Result<Graph> {
    load_graph(path, set, registry)
        .map_err(|d| anyhow::anyhow!("{d}").context(format!("invalid graph {}", path.display())))
}

/// Default output directory: `out/<graph file stem>/`.
pub fn default_out_dir(graph: &Path) -> PathBuf {
    let stem = graph
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    PathBuf::from("out").join(stem)
}

/// Progress: step, simulation time, steps/s, ETA.
struct Progress {
    bar: ProgressBar,
}

impl Observer for Progress {
    fn name(&self) -> &str {
        "progress"
    }
    fn on_output(
        &mut self,
        _: &Graph,
        _: usize,
        _: usize,
        _: u64,
        _: f64,
        _: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        Ok(())
    }
    fn on_step_end(&mut self, step: u64, time: f64) -> Result<(), BoxError> {
        self.bar.set_position(step + 1);
        self.bar.set_message(format!("t = {time:.4} s"));
        Ok(())
    }
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let _log = crate::logging::init(args.trace.as_deref())?;
    let registry = registry_with_plugins(&args.plugins)?;
    let mut graph = load(&args.graph, &args.set, &registry)?;
    // --steps / --duration replace whichever of the two the file gave
    // (in the recorded graph too).
    if let Some(d) = args.duration
        && !(d.is_finite() && d >= 0.0)
    {
        bail!("--duration must be a number of seconds >= 0, got {d}");
    }
    graph.override_clock_span(args.steps, args.duration);
    let steps = graph.spec.clock.total_steps();
    if steps == 0 {
        bail!(
            "{}: the clock gives no steps to run: set `clock.steps` or `clock.duration`, or pass --steps",
            args.graph.display()
        );
    }
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&args.graph));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output directory {}", out_dir.display()))?;
    let mut engine = Engine::new(graph, &registry, Some(&out_dir)).map_err(|d| {
        anyhow::anyhow!("{d}").context(format!("invalid graph {}", args.graph.display()))
    })?;

    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || {
            if c.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
    }
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(steps)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} step {pos}/{len} {msg} [{bar:30}] {per_sec} ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let mut progress = Progress { bar };
    let mut recorder = if args.no_record {
        None
    } else {
        Some(crate::record::start(
            engine.graph(),
            steps,
            &out_dir,
            args.flush_mb,
            0,
        )?)
    };
    let started = Instant::now();
    let result = {
        let mut observers: Vec<&mut dyn Observer> = Vec::new();
        if let Some(r) = recorder.as_mut() {
            observers.push(r);
        }
        observers.push(&mut progress);
        engine.run(steps, &mut observers, &cancel)
    };
    progress.bar.finish_and_clear();
    let recording = crate::record::finish(recorder, result.as_ref().ok());
    let report = result.with_context(|| format!("run of {} stopped", args.graph.display()))?;
    recording?;
    write_summary(&report, &out_dir)?;
    print_summary(&report, started.elapsed().as_secs_f64());
    if report.cancelled {
        eprintln!(
            "interrupted after step {}: outputs so far are in {}",
            report.steps,
            out_dir.display()
        );
        return Ok(ExitCode::from(130));
    }
    eprintln!("outputs in {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

fn write_summary(report: &RunReport, out_dir: &Path) -> Result<()> {
    let path = out_dir.join("summary.json");
    let text = serde_json::to_string_pretty(report)?;
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn print_summary(report: &RunReport, wall: f64) {
    eprintln!(
        "{} steps, {:.4} s simulated in {:.2} s ({:.1} steps/s)",
        report.steps,
        report.sim_time,
        wall,
        report.steps as f64 / wall.max(1e-9)
    );
    eprintln!(
        "{:<20} {:<18} {:>8} {:>11} {:>11} {:>7}",
        "node", "type", "calls", "total s", "mean ms", "share"
    );
    for n in &report.nodes {
        eprintln!(
            "{:<20} {:<18} {:>8} {:>11.3} {:>11.3} {:>6.1}%",
            n.id,
            n.node_type,
            n.calls,
            n.total_s,
            n.mean_ms,
            n.share * 100.0
        );
        if !n.phases_s.is_empty() {
            let per_call = |s: f64| s * 1e3 / n.calls.max(1) as f64;
            let phases: Vec<String> = n
                .phases_s
                .iter()
                .map(|(name, s)| format!("{name} {:.3}", per_call(*s)))
                .collect();
            eprintln!("{:<20} mean ms: {}", "", phases.join(", "));
        }
    }
}

pub fn validate(graphs: &[PathBuf], set: &[String], plugins: &[PathBuf]) -> Result<ExitCode> {
    let registry = registry_with_plugins(plugins)?;
    let mut ok = true;
    for g in graphs {
        let result = load_graph(g, set, &registry)
            .and_then(|graph| graph.instantiate(&registry, None).map(|_| ()));
        match result {
            Ok(()) => outln!("{}: ok", g.display()),
            Err(d) => {
                ok = false;
                eprintln!("{d}");
                eprintln!(
                    "{}: {} error{}",
                    g.display(),
                    d.0.len(),
                    if d.0.len() == 1 { "" } else { "s" }
                );
            }
        }
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

pub fn nodes(json: bool, plugins: &[PathBuf]) -> Result<ExitCode> {
    let registry = registry_with_plugins(plugins)?;
    let infos = registry.infos();
    if json {
        outln!("{}", serde_json::to_string_pretty(&infos)?);
        return Ok(ExitCode::SUCCESS);
    }
    for info in infos {
        outln!("{}  ({})\n    {}", info.name, info.origin, info.doc);
        for (what, ports) in [("input", &info.inputs), ("output", &info.outputs)] {
            for p in ports {
                let req = if what == "input" && !p.required {
                    ", optional"
                } else {
                    ""
                };
                let multi = if p.multi { ", many" } else { "" };
                let unit = if p.unit.is_empty() {
                    String::new()
                } else {
                    format!(" [{}]", p.unit)
                };
                outln!(
                    "    {what:<6} {:<14} {}{req}{multi}{unit}: {}",
                    p.name,
                    p.ty,
                    p.doc
                );
            }
        }
        print_params(&info.params, "");
        outln!();
    }
    Ok(ExitCode::SUCCESS)
}

/// One line per parameter; a struct's fields follow it as `name.field`, and
/// those of a list of structs as `name[].field`, so that every key a graph
/// may write is listed.
fn print_params(params: &[ferroflow_engine::params::ParamSpec], prefix: &str) {
    use ferroflow_engine::params::ParamType::{List, Struct};
    for p in params {
        let name = format!("{prefix}{}", p.name);
        let unit = if p.unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", p.unit)
        };
        let default = match (&p.default, p.required) {
            (_, true) => "required".to_string(),
            (Some(d), _) => format!("default {}", serde_json::to_string(d).unwrap_or_default()),
            (None, _) => "optional".to_string(),
        };
        outln!(
            "    param  {name:<14} {}{unit}, {default}: {}",
            type_word(&p.ty),
            p.doc
        );
        match &p.ty {
            Struct { fields } => print_params(fields, &format!("{name}.")),
            List { item } => {
                if let Struct { fields } = item.as_ref() {
                    print_params(fields, &format!("{name}[]."));
                }
            }
            _ => {}
        }
    }
}

fn type_word(t: &ferroflow_engine::params::ParamType) -> String {
    use ferroflow_engine::params::ParamType::*;
    match t {
        Float => "float".into(),
        Int => "int".into(),
        Bool => "bool".into(),
        Str => "string".into(),
        Enum { choices } => choices.join("|"),
        Vec3 => "vec3".into(),
        List { item } => format!("list of {}", type_word(item)),
        Struct { .. } => "struct".into(),
    }
}

pub fn schema(graphs: &[PathBuf], plugins: &[PathBuf]) -> Result<ExitCode> {
    let mut registry = registry_with_plugins(plugins)?;
    for g in graphs {
        ferroflow_engine::plugin::load_graph_file_plugins(g, &mut registry).map_err(|d| {
            anyhow::anyhow!("{d}").context(format!("cannot load the plugins of {}", g.display()))
        })?;
    }
    let s = ferroflow_engine::schema::graph_schema(&registry);
    outln!("{}", serde_json::to_string_pretty(&s)?);
    Ok(ExitCode::SUCCESS)
}
