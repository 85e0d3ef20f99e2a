//! Plugin logging: a plugin library has its own copy of `tracing` and its
//! global dispatcher, so its events would vanish. This subscriber, installed
//! by the entry point, forwards each event to the host's log callback,
//! where it joins the host's `tracing` output (inside the node's span).

use std::fmt::{self, Write};

use ferroflow_engine::plugin::abi::{FfStr, log_level};
use tracing::field::{Field, Visit};
use tracing::span::{Attributes, Id, Record};
use tracing::subscriber::Interest;
use tracing::{Event, Level, Metadata, Subscriber};

type LogFn = extern "C" fn(u32, FfStr, FfStr);
type LevelFn = extern "C" fn() -> u32;

struct HostLog {
    log: LogFn,
    max_level: LevelFn,
}

fn code(l: &Level) -> u32 {
    match *l {
        Level::ERROR => log_level::ERROR,
        Level::WARN => log_level::WARN,
        Level::INFO => log_level::INFO,
        Level::DEBUG => log_level::DEBUG,
        Level::TRACE => log_level::TRACE,
    }
}

/// Collects an event's fields: the message, then ` key=value` pairs.
#[derive(Default)]
struct Fields {
    message: String,
    rest: String,
}

impl Visit for Fields {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.rest, " {}={value}", field.name());
        }
    }
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.rest, " {}={value:?}", field.name());
        }
    }
}

impl Subscriber for HostLog {
    // The host's level may change after loading: decide per event.
    fn register_callsite(&self, _: &'static Metadata<'static>) -> Interest {
        Interest::sometimes()
    }
    fn enabled(&self, m: &Metadata<'_>) -> bool {
        code(m.level()) <= (self.max_level)()
    }
    fn new_span(&self, _: &Attributes<'_>) -> Id {
        // Spans stay in the plugin; the host's node span already encloses the call.
        Id::from_u64(1)
    }
    fn record(&self, _: &Id, _: &Record<'_>) {}
    fn record_follows_from(&self, _: &Id, _: &Id) {}
    fn event(&self, e: &Event<'_>) {
        let mut f = Fields::default();
        e.record(&mut f);
        f.message.push_str(&f.rest);
        let m = e.metadata();
        (self.log)(
            code(m.level()),
            FfStr::new(m.target()),
            FfStr::new(&f.message),
        );
    }
    fn enter(&self, _: &Id) {}
    fn exit(&self, _: &Id) {}
}

/// Makes the host's callback this library's global `tracing` subscriber (once).
pub(crate) fn install(log: LogFn, max_level: LevelFn) {
    // Fails only when already installed (the library was loaded before).
    let _ = tracing::subscriber::set_global_default(HostLog { log, max_level });
}
