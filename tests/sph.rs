//! The sph node through the CLI: the dam-break graph runs and writes its summary.

use crate::support::*;

#[test]
fn dam_break_graph_runs_briefly() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/dam_break.yaml",
        "--steps",
        "20",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps"], 20);
    assert_eq!(summary["nodes"][0]["id"], "sph");
}

#[test]
fn sph_graphs_validate() {
    for g in ["graphs/dam_break.yaml", "graphs/dish_rest.yaml"] {
        let o = run_ff(&["validate", g]);
        assert!(o.status.success(), "{g}: {}", text(&o));
    }
}

/// `ferroflow bench --case capillary_wave` (graphs/capillary_wave.yaml): a
/// standing wave kicked into a settled layer swings, and without surface
/// tension it is the gravity wave of linear theory, √(g k tanh kd), within
/// 12 % (the SPH's is 7 % slow at 1 mm); with surface tension it is faster,
/// and the σ read off the difference is finite and positive.
#[test]
fn capillary_wave_bench_fits_a_swing_and_the_gravity_wave() {
    let o = run_ff(&["bench", "--json", "--case", "capillary_wave"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("bench --json prints JSON");
    let r = v.as_array().and_then(|a| a.first()).expect("one record");
    let get = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k}: {r}"));
    assert_eq!(r["particles"], 1350, "{r}");
    for k in ["fit_rms_over_amplitude", "fit_rms_over_amplitude_reference"] {
        assert!(get(k) < 0.25, "{k}: {r}");
    }
    let (w, w0, theory) = (
        get("omega_1_s"),
        get("omega_reference_1_s"),
        get("gravity_omega_theory_1_s"),
    );
    assert!(
        (w0 / theory - 1.0).abs() < 0.12,
        "gravity wave {w0} against {theory}: {r}"
    );
    assert!(w > w0 && get("sigma_n_m") > 0.0, "{r}");
    // The kick's swing: w0/ω of the mode, about 0.03/72 m without σ.
    assert!((1e-4..1e-3).contains(&get("amplitude_reference_m")), "{r}");
}
