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
