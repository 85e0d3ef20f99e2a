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
