//! The spikes node seen from the CLI: it is listed with its parameters, and
//! its benchmark case reports the figures `shared/checks/bench_check.py spikes` reads.

use crate::support::{run_ff, text};

#[test]
fn spikes_node_is_listed_with_its_fluid_parameters() {
    let o = run_ff(&["nodes"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    for word in ["spikes", "surface_tension", "kg/m³", "m_c", "alpha", "beta"] {
        assert!(t.contains(word), "`ferroflow nodes` lacks {word}: {t}");
    }
}

#[test]
fn spikes_bench_case_reports_a_40960_particle_frame() {
    let o = run_ff(&["bench", "--json", "--quick", "--case", "spikes"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("bench --json prints JSON");
    let case = v.as_array().and_then(|a| a.first()).expect("one record");
    assert_eq!(case["case"], "spikes/frame_40960");
    assert_eq!(case["particles"], 40960);
    assert!(case["median_ms"].as_f64().is_some_and(|ms| ms > 0.0));
    assert!(
        case["volume_error"].as_f64().is_some_and(|e| e < 0.01),
        "{case}"
    );
    assert!(case["tips"].as_u64().is_some_and(|n| n > 50), "{case}");
}
