//! `ferroflow bench`: fixed scenes, timed, with their accuracy figures.
//!
//! Each case lives in its own module and returns one or more [`BenchRecord`]s.
//! `--json` prints an array of records: `case`, `particles`, `median_ms`,
//! then the case's own figures (accuracy as plain fractions).

mod record;
mod render;
mod spikes;

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use serde::Serialize;

mod capillary_wave;
mod drop_release;
mod magnetization;
mod pipeline;
mod rosensweig;
mod sph;
mod surface;

/// Arguments of `ferroflow bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Print JSON (an array of records) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Run only the cases whose name contains NAME (repeatable).
    #[arg(long, value_name = "NAME")]
    pub case: Vec<String>,
    /// Scale repetitions down for a quick look (fewer steps, fewer repeats).
    #[arg(long)]
    pub quick: bool,
}

/// One measured case.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRecord {
    /// Case name (`sph/dam_break`).
    pub case: String,
    /// Particles in the scene.
    pub particles: usize,
    /// Median wall time per step or per call, ms.
    pub median_ms: f64,
    /// Further figures of the case (`density_error`, `rel_error`, `ns_per_particle_step`, ...).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl BenchRecord {
    /// A record with no extra figures.
    pub fn new(case: &str, particles: usize, median_ms: f64) -> Self {
        BenchRecord {
            case: case.into(),
            particles,
            median_ms,
            extra: Default::default(),
        }
    }
    /// Adds a figure.
    pub fn with(mut self, key: &str, value: impl Into<serde_json::Value>) -> Self {
        self.extra.insert(key.into(), value.into());
        self
    }
}

/// Options every case sees.
pub struct BenchOptions {
    /// Fewer repetitions.
    pub quick: bool,
}

/// A benchmark case: its name prefix and the function that measures it.
pub struct Case {
    /// Name, or name prefix of the records it returns (`sph/dam_break`).
    pub name: &'static str,
    /// Measures it.
    pub run: fn(&BenchOptions) -> Result<Vec<BenchRecord>>,
    /// Runs only when a `--case` names it (too long for every bench run).
    pub opt_in: bool,
}

/// Every case, in the order they run.
fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "engine/lattice_step",
            run: engine_overhead,
            opt_in: false,
        },
        Case {
            name: "sph/dam_break",
            run: sph::dam_break,
            opt_in: false,
        },
        Case {
            name: "record/particles_40960",
            run: record::recording_cost,
            opt_in: false,
        },
        Case {
            name: "magnetization",
            run: magnetization::run,
            opt_in: false,
        },
        Case {
            name: "pipeline/ferrofluid",
            run: pipeline::ferrofluid,
            opt_in: false,
        },
        Case {
            name: "pipeline/growth",
            run: pipeline::growth,
            opt_in: true,
        },
        Case {
            name: "rosensweig",
            run: rosensweig::run,
            opt_in: true,
        },
        Case {
            name: "capillary_wave",
            run: capillary_wave::run,
            opt_in: true,
        },
        Case {
            name: "drop_release",
            run: drop_release::run,
            opt_in: true,
        },
        Case {
            name: "render/spiked_plate_640x480",
            run: render::spiked_plate_frame,
            opt_in: false,
        },
        Case {
            name: "spikes/frame_40960",
            run: spikes::frame,
            opt_in: false,
        },
        Case {
            name: "surface/",
            run: surface::run,
            opt_in: false,
        },
    ]
}

/// A bench tuning variable (`FF_…`): `None` when unset; an error naming the
/// variable, its value and `expected` when it does not parse.
pub fn env_value<T: std::str::FromStr>(name: &str, expected: &str) -> Result<Option<T>>
where
    T::Err: std::fmt::Display,
{
    var_value(name)?
        .map(|s| parse_value(name, &s, expected))
        .transpose()
}

/// A bench tuning variable holding a comma-separated list, as [`env_value`].
pub fn env_list<T: std::str::FromStr>(name: &str, expected: &str) -> Result<Option<Vec<T>>>
where
    T::Err: std::fmt::Display,
{
    var_value(name)?
        .map(|s| parse_list(name, &s, expected))
        .transpose()
}

/// An environment variable: `None` when unset, an error when not Unicode.
fn var_value(name: &str) -> Result<Option<String>> {
    match std::env::var(name) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(e) => bail!("{name}: {e}"),
        Ok(s) => Ok(Some(s)),
    }
}

fn parse_value<T: std::str::FromStr>(name: &str, s: &str, expected: &str) -> Result<T>
where
    T::Err: std::fmt::Display,
{
    s.trim()
        .parse()
        .map_err(|e| anyhow::anyhow!("{name} `{s}`: expected {expected} ({e})"))
}

fn parse_list<T: std::str::FromStr>(name: &str, s: &str, expected: &str) -> Result<Vec<T>>
where
    T::Err: std::fmt::Display,
{
    s.split(',')
        .map(|x| x.trim().parse::<T>())
        .collect::<Result<Vec<T>, _>>()
        .map_err(|e| anyhow::anyhow!("{name} `{s}`: expected {expected} separated by commas ({e})"))
}

/// A shipped graph's run for a bench case: what [`run_shipped`] did.
pub struct ShippedRun {
    /// The `--set` overrides it applied.
    pub sets: Vec<String>,
    /// Steps run.
    pub steps: u64,
    /// Simulated time at the end, s.
    pub end: f64,
    /// Wall time, s.
    pub seconds: f64,
}

/// Runs a shipped graph (`text`, read from `file`) to its end with the
/// `--set` overrides that the variable `var` holds (separated by `;`), then
/// those of `extra`, feeding `observer`.
pub fn run_shipped(
    text: &str,
    file: &str,
    var: &str,
    extra: &[&str],
    observer: &mut dyn ferroflow_engine::run::Observer,
) -> Result<ShippedRun> {
    use ferroflow_engine::prelude::*;
    let registry = crate::run::registry();
    let mut sets: Vec<String> = var_value(var)?
        .unwrap_or_default()
        .split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    sets.extend(extra.iter().map(|s| s.to_string()));
    let graph = load_graph_str(text, file, &sets, &registry).map_err(|d| anyhow::anyhow!("{d}"))?;
    let steps = graph.spec.clock.total_steps();
    let end = steps as f64 * graph.spec.clock.dt;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| anyhow::anyhow!("{d}"))?;
    let start = Instant::now();
    let report = engine.run(
        steps,
        &mut [observer],
        &std::sync::atomic::AtomicBool::new(false),
    )?;
    Ok(ShippedRun {
        sets,
        steps: report.steps,
        end,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The median of `samples` (wall times in ms, or any figure); NaN for none.
pub fn median(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(|a, b| a.total_cmp(b));
    if samples.is_empty() {
        return f64::NAN;
    }
    let n = samples.len();
    if n % 2 == 1 {
        samples[n / 2]
    } else {
        0.5 * (samples[n / 2 - 1] + samples[n / 2])
    }
}

/// Times `f` `reps` times, returning each wall time in ms.
pub fn time_ms(reps: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// The engine's own per-step overhead on a trivial graph.
fn engine_overhead(opts: &BenchOptions) -> Result<Vec<BenchRecord>> {
    use ferroflow_engine::prelude::*;
    let registry = crate::run::registry();
    let steps = if opts.quick { 200 } else { 2000 };
    let yaml = format!(
        "clock: {{dt: 0.001, steps: {steps}}}\nnodes:\n  - {{id: a, type: lattice, params: {{shape: box, max: [0.1, 0.1, 0.1], spacing: 0.01}}}}\n"
    );
    let graph =
        load_graph_str(&yaml, "bench", &[], &registry).map_err(|d| anyhow::anyhow!("{d}"))?;
    let mut engine = Engine::new(graph, &registry, None).map_err(|d| anyhow::anyhow!("{d}"))?;
    let mut failed = None;
    let samples = time_ms(5, || {
        if let Err(e) = engine.run(steps, &mut [], &std::sync::atomic::AtomicBool::new(false)) {
            failed = Some(e);
        }
    });
    if let Some(e) = failed {
        return Err(e.into());
    }
    let particles = 1000; // 10 x 10 x 10 lattice
    let per_step = median(samples) / steps as f64;
    Ok(vec![
        BenchRecord::new("engine/lattice_step", particles, per_step).with("steps", steps),
    ])
}

pub fn bench(args: BenchArgs) -> Result<ExitCode> {
    let opts = BenchOptions { quick: args.quick };
    let selected: Vec<Case> = cases()
        .into_iter()
        .filter(|c| {
            if args.case.is_empty() {
                !c.opt_in
            } else {
                args.case.iter().any(|n| c.name.contains(n.as_str()))
            }
        })
        .collect();
    if selected.is_empty() {
        let names: Vec<&str> = cases().iter().map(|c| c.name).collect();
        bail!(
            "no benchmark case matches {:?}; cases: {}",
            args.case,
            names.join(", ")
        );
    }
    let mut records = Vec::new();
    for c in selected {
        if !args.json {
            eprintln!("running {} ...", c.name);
        }
        records.extend((c.run)(&opts).map_err(|e| e.context(format!("benchmark {}", c.name)))?);
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&records)?);
    } else {
        outln!(
            "{:<34} {:>10} {:>12}  figures",
            "case",
            "particles",
            "median ms"
        );
        for r in &records {
            let extra: Vec<String> = r.extra.iter().map(|(k, v)| format!("{k}={v}")).collect();
            outln!(
                "{:<34} {:>10} {:>12.3}  {}",
                r.case,
                r.particles,
                r.median_ms,
                extra.join(" ")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tuning_variables_parse_or_say_what_was_expected() {
        assert_eq!(
            parse_value::<u64>("FF_STEPS", " 12 ", "a number").unwrap(),
            12
        );
        let e = parse_value::<u64>("FF_STEPS", "x", "a whole number of steps").unwrap_err();
        assert_eq!(
            e.to_string(),
            "FF_STEPS `x`: expected a whole number of steps (invalid digit found in string)"
        );
        assert_eq!(
            parse_list::<u64>("FF_CHECKS", "3, 7", "steps").unwrap(),
            [3, 7]
        );
        let e = parse_list::<usize>("FF_SIDES", "8,a", "layer sizes").unwrap_err();
        assert_eq!(
            e.to_string(),
            "FF_SIDES `8,a`: expected layer sizes separated by commas (invalid digit found in string)"
        );
        // Unset is no value, not an error.
        assert!(
            env_value::<u64>("FF_SURELY_UNSET_VARIABLE", "x")
                .unwrap()
                .is_none()
        );
    }
}
