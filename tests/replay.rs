//! Determinism and replay: runs of the dam break give the same bytes
//! whatever the thread count, a replay that recomputes SPH from step 0
//! reproduces them, and `replay` says only what it knows about damaged or
//! missing recordings.

use std::path::{Path, PathBuf};

use ferroflow_engine::record::RecordingReader;

use crate::support::*;

/// Runs the dam break for `steps` steps on `threads` threads into `out`,
/// with a trace in `out.trace.json`.
fn dam_break(out: &Path, steps: &str, threads: &str) -> PathBuf {
    let o = ferroflow()
        .env("RAYON_NUM_THREADS", threads)
        .args(["run", "graphs/dam_break.yaml", "--quiet", "--steps", steps])
        .arg("--out")
        .arg(out)
        .arg("--trace")
        .arg(out.with_extension("trace.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    out.join("run.mcap")
}

#[test]
fn dam_break_gives_the_same_bytes_on_one_or_two_threads_and_replays_bit_identical() {
    let dir = tempdir();
    let one = dam_break(&dir.path().join("1"), "30", "1");
    let two = dam_break(&dir.path().join("2"), "30", "2");
    let (a, b) = (messages(&one), messages(&two));
    assert_eq!(a.len(), 60, "30 steps of particles and metrics");
    for (x, y) in a.iter().zip(&b) {
        assert!(
            x == y,
            "`{}` differs at step {} between 1 and 2 threads",
            x.0,
            x.1
        );
    }
    assert_eq!(a.len(), b.len());
    // No wall-clock values in the recorded metrics (read as plain JSON)...
    let metrics = a.iter().find(|m| m.0 == "/sph/metrics").unwrap();
    let json: serde_json::Value = serde_json::from_slice(&metrics.3).unwrap();
    let names: Vec<&String> = json.as_object().unwrap().keys().collect();
    assert!(names.iter().any(|n| *n == "kinetic_energy"), "{names:?}");
    assert!(!names.iter().any(|n| n.ends_with("_ms")), "{names:?}");
    // ...they went to summary.json.
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("2/summary.json")).unwrap()).unwrap();
    let phases = &summary["nodes"][0]["phases_s"];
    assert!(phases["neighbours"].as_f64().unwrap() > 0.0, "{summary}");
    // ...and to the trace, step by step.
    let trace = std::fs::read_to_string(dir.path().join("2.trace.json")).unwrap();
    let trace: serde_json::Value = serde_json::from_str(&trace).unwrap();
    let phase_events = trace
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["args"]["message"] == "sph phases" && e["args"]["neighbours_ms"].is_string())
        .count();
    assert_eq!(phase_events, 30);

    // A replay that recomputes SPH from step 0 reproduces every message.
    let out = dir.path().join("replay");
    let (o, s) = replay_verify(&two, "sph", &out);
    assert!(o.status.success(), "{s}");
    assert!(s.contains("verify: ok: 60 recomputed messages"), "{s}");
    assert!(
        messages(&out.join("run.mcap")) == b,
        "the replay's recording differs"
    );
}

/// Runs the lattice pair (16 messages, one chunk per step) into `dir`.
fn pair_recording(dir: &Path) -> PathBuf {
    let o = run_ff(&[
        "run",
        "graphs/lattice_pair.yaml",
        "--quiet",
        "--flush-mb",
        "0",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    dir.join("run.mcap")
}

#[test]
fn verify_fails_when_it_compared_nothing() {
    let dir = tempdir();
    let rec = pair_recording(&dir.path().join("run"));
    let cut = dir.path().join("cut.mcap");
    std::fs::copy(&rec, &cut).unwrap();
    let len = std::fs::metadata(&rec).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&cut)
        .unwrap()
        .set_len(len / 100)
        .unwrap();
    // The cut keeps the head (graph metadata) but no whole chunk.
    let mut r = RecordingReader::open(&cut).unwrap();
    assert!(r.run_info().is_some());
    assert_eq!(r.read_all().unwrap().len(), 0);
    let out = dir.path().join("replay");
    let (o, s) = replay_verify(&cut, "puddle", &out);
    assert_eq!(o.status.code(), Some(1), "{s}");
    assert!(
        s.contains("verify: FAILED: 0 messages compared") && s.contains("cut off"),
        "{s}"
    );
    assert!(!s.contains("verify: ok"), "{s}");

    // A replay with nothing live compares nothing either.
    let o = run_ff(&[
        "replay",
        rec.to_str().unwrap(),
        "--verify",
        "--no-record",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = text(&o);
    assert_eq!(o.status.code(), Some(1), "{s}");
    assert!(s.contains("verify: FAILED: nothing was recomputed"), "{s}");
}

/// `replay FILE --out DIR`: fails, names FILE, says `expected`, creates no DIR.
fn replay_refuses(file: &Path, expected: &str) {
    let out = file.with_extension("replay");
    let (o, s) = replay_verify(file, "puddle", &out);
    assert_eq!(o.status.code(), Some(1), "{s}");
    assert!(
        s.contains(file.to_str().unwrap()) && s.contains(expected),
        "{s}"
    );
    assert!(!s.contains("overwrite") && !s.contains("cut off"), "{s}");
    assert!(!out.exists(), "{} was created", out.display());
}

#[test]
fn replay_names_a_missing_empty_or_foreign_file_and_creates_nothing() {
    let dir = tempdir();
    replay_refuses(&dir.path().join("missing.mcap"), "No such file");
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    replay_refuses(&empty, "empty file, not an MCAP recording");
    let noise = dir.path().join("noise.mcap");
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    let bytes: Vec<u8> = (0..4096)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    std::fs::write(&noise, bytes).unwrap();
    replay_refuses(&noise, "not an MCAP file (bad magic)");
    // `inspect` says the same.
    let o = run_ff(&["inspect", empty.to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o).contains("empty file, not an MCAP recording"),
        "{}",
        text(&o)
    );
}

/// The `ferroflow.run` metadata of a recording as an independent reader
/// (Python's `mcap`) sees it, with its resolved graph parsed.
fn run_metadata(rec: &Path) -> (serde_json::Value, serde_yaml::Value) {
    let o = run_python("read_mcap.py", &[rec]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let run = v["metadata_records"]["ferroflow.run"].clone();
    let graph = serde_yaml::from_str(run["graph_yaml"].as_str().unwrap()).unwrap();
    (run, graph)
}

#[test]
fn the_recorded_graph_has_the_clock_that_ran() {
    let dir = tempdir();
    let out = dir.path().join("steps");
    let o = run_ff(&[
        "run",
        "graphs/lattice_pair.yaml",
        "--quiet",
        "--steps",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (run, graph) = run_metadata(&out.join("run.mcap"));
    assert_eq!(run["steps"], "3");
    let clock = &graph["clock"];
    assert_eq!(clock["steps"].as_u64(), Some(3), "{clock:?}");
    assert!(clock.get("duration").is_none(), "{clock:?}");
    assert_eq!(clock["dt"].as_f64(), Some(0.001), "{clock:?}");
    // The graph's nodes are untouched.
    assert_eq!(graph["nodes"][0]["id"].as_str(), Some("sphere"));

    let out = dir.path().join("duration");
    let o = run_ff(&[
        "run",
        "graphs/lattice_pair.yaml",
        "--quiet",
        "--duration",
        "0.004",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (run, graph) = run_metadata(&out.join("run.mcap"));
    assert_eq!(run["steps"], "4");
    assert_eq!(graph["clock"]["duration"].as_f64(), Some(0.004));
    assert!(graph["clock"].get("steps").is_none());
}

#[test]
fn verify_compares_only_the_steps_a_node_records() {
    let dir = tempdir();
    let yaml = std::fs::read_to_string(root().join("graphs/lattice_pair.yaml"))
        .unwrap()
        .replace(
            "  - id: puddle\n    type: lattice\n",
            "  - id: puddle\n    type: lattice\n    record: { every: 3 }\n",
        );
    assert!(yaml.contains("every: 3"));
    let graph = dir.path().join("pair.yaml");
    std::fs::write(&graph, yaml).unwrap();
    let rec = run_graph(graph.to_str().unwrap(), &dir.path().join("run"), &[]);
    // 8 steps of the sphere, steps 0, 3 and 6 of the puddle.
    assert_eq!(messages(&rec).len(), 11);
    let o = run_ff(&[
        "replay",
        rec.to_str().unwrap(),
        "--recompute",
        "puddle",
        "--verify",
        "--out",
        dir.path().join("replay").to_str().unwrap(),
    ]);
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    assert!(s.contains("verify: ok: 3 recomputed messages"), "{s}");
}
