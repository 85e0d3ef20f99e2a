//! Node types that exist only in the tests: they log the order in which they
//! run and what they saw, so scheduler semantics can be asserted.

use std::sync::{Arc, Mutex};

use ferroflow_engine::prelude::*;

/// Shared log of `(step, node id, what it saw)`.
pub type Log = Arc<Mutex<Vec<(u64, String, Vec<f64>)>>>;

/// Built-in nodes plus `ticker`, `sum` and `points`, all logging into `log`.
///
/// - `ticker`: output `out` (metrics `{value}`), param `value` (keyframeable),
///   emits `value(t)` each time it runs.
/// - `sum`: inputs `a` (metrics, required), `more` (metrics, optional, many);
///   output `out` = sum of the `value`s it saw plus 1 (so chains count up).
/// - `points`: output `particles` (one particle at x = step).
pub fn registry(log: &Log) -> Registry {
    let mut r = ferroflow_nodes::registry();
    let l = log.clone();
    r.register_fn(
        NodeTypeInfo::new("ticker", "test: emits `value`")
            .output(PortSpec::new("out", StreamType::Metrics, "value"))
            .param(ParamSpec::float("value", "", 1.0, "value to emit")),
        move |_, ctx| {
            Ok(Box::new(Ticker {
                id: ctx.node_id.clone(),
                log: l.clone(),
            }))
        },
    );
    let l = log.clone();
    r.register_fn(
        NodeTypeInfo::new("sum", "test: sums its inputs plus one")
            .input(PortSpec::new("a", StreamType::Metrics, "first input"))
            .input(PortSpec::optional("more", StreamType::Metrics, "more inputs").multi())
            .output(PortSpec::new("out", StreamType::Metrics, "sum + 1")),
        move |_, ctx| {
            Ok(Box::new(Sum {
                id: ctx.node_id.clone(),
                log: l.clone(),
            }))
        },
    );
    r.register_fn(
        NodeTypeInfo::new("points", "test: one particle at x = step").output(PortSpec::new(
            "particles",
            StreamType::Particles,
            "one particle",
        )),
        |_, _| Ok(Box::new(Points)),
    );
    r
}

struct Ticker {
    id: String,
    log: Log,
}

fn metric(v: f64) -> Metrics {
    let mut m = Metrics::default();
    m.push("value", v);
    m
}

impl Node for Ticker {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let v = ctx.params().f64_at("value", ctx.time);
        self.log
            .lock()
            .unwrap()
            .push((ctx.step, self.id.clone(), vec![v]));
        ctx.emit("out", metric(v));
        Ok(())
    }
}

struct Sum {
    id: String,
    log: Log,
}

impl Node for Sum {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let mut seen: Vec<f64> = ctx
            .metrics("a")
            .and_then(|m| m.get("value"))
            .into_iter()
            .collect();
        seen.extend(
            ctx.inputs("more")
                .filter_map(|s| s.as_metrics())
                .filter_map(|m| m.get("value")),
        );
        self.log
            .lock()
            .unwrap()
            .push((ctx.step, self.id.clone(), seen.clone()));
        ctx.emit("out", metric(seen.iter().sum::<f64>() + 1.0));
        Ok(())
    }

    fn initial(&mut self, _port: &str) -> Option<Stream> {
        Some(metric(100.0).into())
    }
}

struct Points;

impl Node for Points {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let p = Particles {
            positions: vec![glam::Vec3::new(ctx.step as f32, 0.0, 0.0)],
            velocities: vec![glam::Vec3::ZERO],
            spacing: 1.0,
            ..Default::default()
        };
        ctx.emit("particles", p);
        Ok(())
    }
}
