//! The CLI end to end: run, validate, nodes.

use crate::support::*;

#[test]
fn run_writes_summary_of_node_costs() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps"], 10);
    assert_eq!(summary["nodes"][0]["id"], "sphere");
    assert_eq!(summary["nodes"][0]["calls"], 10);
}

#[test]
fn trace_file_holds_a_span_per_node_per_step() {
    let dir = tempdir();
    let trace = dir.path().join("trace.json");
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--steps",
        "4",
        "--out",
        dir.path().to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let events: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&trace).unwrap()).unwrap();
    let node_spans = events
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["name"] == "node" && e["ph"] == "B" && e["args"]["node"] == "sphere")
        .count();
    assert_eq!(node_spans, 4, "one span per node per step");
}

#[test]
fn steps_flag_overrides_the_graph_clock() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--steps",
        "3",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["steps"], 3);
    assert!(
        text(&o).contains("mean ms"),
        "prints the table of node costs: {}",
        text(&o)
    );
}

#[test]
fn nodes_json_lists_ports_and_parameters_with_units_and_defaults() {
    let o = run_ff(&["nodes", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let lattice = v
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == "lattice")
        .expect("lattice listed");
    assert_eq!(lattice["outputs"][0]["name"], "particles");
    assert_eq!(lattice["outputs"][0]["type"], "particles");
    let spacing = lattice["params"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "spacing")
        .unwrap();
    assert_eq!(spacing["unit"], "m");
    assert_eq!(spacing["default"], 0.01);
    assert!(!spacing["doc"].as_str().unwrap().is_empty());
    let human = run_ff(&["nodes"]);
    assert!(
        text(&human).contains("param  spacing        float [m], default 0.01"),
        "{}",
        text(&human)
    );
    // A struct's fields and a list of structs' item fields are listed too,
    // with the dotted key a graph writes.
    for line in [
        "param  fluid.wave.wavelength float [m], default 0.01",
        "param  magnets[].position vec3 [m], default [0.0,0.0,-0.05]",
    ] {
        assert!(text(&human).contains(line), "`{line}` in {}", text(&human));
    }
}

#[test]
fn schema_describes_node_types_and_their_parameters() {
    let o = run_ff(&["schema"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = serde_json::to_string(&v).unwrap();
    assert!(!text.contains("$ref"), "inline schema");
    let types = &v["properties"]["nodes"]["items"]["properties"]["type"]["enum"];
    assert!(types.as_array().unwrap().iter().any(|t| t == "lattice"));
    let variants = v["properties"]["nodes"]["items"]["allOf"]
        .as_array()
        .unwrap();
    let lattice = variants
        .iter()
        .find(|x| x["if"]["properties"]["type"]["const"] == "lattice")
        .unwrap();
    let spacing = &lattice["then"]["properties"]["params"]["properties"]["spacing"];
    assert_eq!(spacing["exclusiveMinimum"], 0.0);
}

#[test]
fn missing_graph_file_is_a_clear_error() {
    let o = run_ff(&["run", "graphs/no_such_graph.yaml", "--quiet"]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("graphs/no_such_graph.yaml: cannot read graph file"),
        "{}",
        text(&o)
    );
}

#[test]
fn unwritable_output_directory_is_a_clear_error() {
    let dir = tempdir();
    let file = dir.path().join("a_file");
    std::fs::write(&file, "x").unwrap();
    let out = file.join("sub");
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("cannot create output directory"),
        "{}",
        text(&o)
    );
}

#[test]
fn an_uncreatable_trace_file_is_a_clear_error() {
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--no-record",
        "--trace",
        "/nonexistent-dir/trace.json",
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("cannot create the trace file /nonexistent-dir/trace.json (--trace)"),
        "{t}"
    );
    assert!(!t.contains("panicked"), "{t}");
}
