//! The magnetics graphs through the CLI.

use crate::support::*;

#[test]
fn magnet_sphere_graph_runs_and_reports_its_solve() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/magnet_sphere.yaml",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps"], 10);
    let ids: Vec<&str> = summary["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["sphere", "coils", "magnetization", "force"]);
}

#[test]
fn negative_susceptibility_is_refused_with_its_location() {
    let o = run_ff(&[
        "validate",
        "graphs/magnet_sphere.yaml",
        "--set",
        "magnetization.susceptibility=-2",
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("susceptibility") && t.contains("> 0"), "{t}");
}
