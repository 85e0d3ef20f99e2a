//! Recordings end to end: `run` writes them, an independent reader (Python's
//! `mcap` and `mcap-protobuf-support`) decodes them, `inspect` and `replay`
//! read them whole or cut off, `replay --verify` catches a change, and two
//! runs give the same message bytes whatever the thread count.

use std::path::Path;
use std::process::Output;

use ferroflow_engine::record::RecordingReader;

use crate::support::*;

fn inspect_json(path: &Path) -> (serde_json::Value, Output) {
    let o = run_ff(&["inspect", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    (
        serde_json::from_slice(&o.stdout).expect("inspect --json prints JSON"),
        o,
    )
}

#[test]
fn python_mcap_reads_topics_schemas_and_point_values() {
    let dir = tempdir();
    let rec = run_graph("graphs/lattice_sphere.yaml", dir.path(), &[]);
    let o = run_python("read_mcap.py", &[&rec]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = &v["topics"]["/sphere/particles"];
    assert_eq!(t["schema"], "foxglove.PointCloud");
    assert_eq!(t["schema_encoding"], "protobuf");
    assert_eq!(t["message_encoding"], "protobuf");
    assert_eq!(t["count"], 10);
    assert_eq!(v["topics"].as_object().unwrap().len(), 1);
    assert!(
        v["metadata"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m == "ferroflow.run")
    );
    let pc = &v["point_cloud"];
    assert_eq!(pc["frame_id"], "world");
    assert_eq!(pc["sequence"], 0);
    assert_eq!(pc["timestamp_ns"], 0);
    let fields: Vec<&str> = pc["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert_eq!(
        fields,
        ["x", "y", "z", "velocity_x", "velocity_y", "velocity_z"]
    );
    // The lattice: cell centres at (k + 1/2) mm inside a 10 mm sphere, at rest.
    let points = pc["points"].as_array().unwrap();
    assert_eq!(points.len(), pc["count"].as_u64().unwrap() as usize);
    assert!(points.len() > 4000, "{}", points.len());
    for p in points {
        let p: Vec<f64> = p
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        assert!(r2 <= 1e-4 * (1.0 + 1e-6), "point {p:?} outside the sphere");
        for c in &p[..3] {
            let k = c * 1000.0 - 0.5;
            assert!((k - k.round()).abs() < 1e-4, "point {p:?} off the lattice");
        }
        assert_eq!(&p[3..], [0.0, 0.0, 0.0]);
    }
    // And Python's values are exactly ours, float32 for float32.
    let ours = RecordingReader::open(&rec)
        .unwrap()
        .next_message()
        .unwrap()
        .unwrap();
    let ours = ours.decode().unwrap();
    let ours = ours.as_particles().unwrap();
    for (i, p) in points.iter().enumerate() {
        let x = p[0].as_f64().unwrap() as f32;
        assert_eq!(x.to_bits(), ours.positions[i].x.to_bits(), "point {i}");
    }
}

#[test]
fn inspect_lists_graph_channels_counts_and_sizes() {
    let dir = tempdir();
    let rec = run_graph("graphs/lattice_pair.yaml", dir.path(), &[]);
    let (v, _) = inspect_json(&rec);
    assert_eq!(v["messages"], 16);
    assert_eq!(v["end_steps"], 8);
    assert!(v["truncated"].is_null());
    assert!((v["last_time"].as_f64().unwrap() - 0.007).abs() < 1e-12);
    let run = &v["run"];
    assert!(run["graph_yaml"].as_str().unwrap().contains("puddle"));
    assert!(
        run["command_line"]
            .as_str()
            .unwrap()
            .contains("lattice_pair.yaml")
    );
    assert_eq!(run["engine_version"], env!("CARGO_PKG_VERSION"));
    let topics: Vec<&str> = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["topic"].as_str().unwrap())
        .collect();
    assert_eq!(topics, ["/sphere/particles", "/puddle/particles"]);
    for t in v["topics"].as_array().unwrap() {
        assert_eq!(t["schema"], "foxglove.PointCloud");
        assert_eq!(t["messages"], 8);
        assert!(t["bytes"].as_u64().unwrap() > 8 * 4000 * 24);
    }
    let o = run_ff(&["inspect", rec.to_str().unwrap()]);
    let s = text(&o);
    assert!(
        o.status.success() && s.contains("/puddle/particles") && s.contains("foxglove.PointCloud"),
        "{s}"
    );
    assert!(s.contains("8 steps, complete"), "{s}");
}

#[test]
fn no_record_writes_no_recording() {
    let dir = tempdir();
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--no-record",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!dir.path().join("run.mcap").exists());
}

#[test]
fn a_cut_recording_is_read_up_to_its_last_complete_chunk() {
    let dir = tempdir();
    // One chunk per step.
    let rec = run_graph("graphs/lattice_pair.yaml", dir.path(), &["--flush-mb", "0"]);
    let full = messages(&rec);
    let cut = dir.path().join("cut.mcap");
    std::fs::copy(&rec, &cut).unwrap();
    let len = std::fs::metadata(&rec).unwrap().len();
    // Past the first chunks, inside a later one (the summary is small next to the data).
    std::fs::OpenOptions::new()
        .write(true)
        .open(&cut)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    let (v, o) = inspect_json(&cut);
    assert!(text(&o).contains("warning:"), "{}", text(&o));
    assert!(v["truncated"].is_string());
    assert!(v["end_steps"].is_null());
    let got = v["messages"].as_u64().unwrap() as usize;
    assert!(
        got > 0 && got < full.len() && got.is_multiple_of(2),
        "{got} of {}",
        full.len()
    );
    // The readable part is exactly the first messages of the whole file.
    assert_eq!(messages(&cut), full[..got]);

    let out = dir.path().join("replay");
    let (o, s) = replay_verify(&cut, "puddle", &out);
    assert!(o.status.success(), "{s}");
    assert!(s.contains("warning:") && s.contains("verify: ok"), "{s}");
    assert_eq!(messages(&out.join("run.mcap")).len(), got);
}

#[test]
fn replay_verify_passes_unchanged_and_names_the_topic_after_a_change() {
    let dir = tempdir();
    let rec = run_graph("graphs/lattice_pair.yaml", dir.path(), &[]);
    let r = rec.to_str().unwrap();
    let out = dir.path().join("replay");
    let (o, s) = replay_verify(&rec, "puddle", &out);
    assert!(o.status.success(), "{s}");
    assert!(
        s.contains("live: puddle") && s.contains("verify: ok: 8 recomputed messages"),
        "{s}"
    );
    // Played-back and recomputed streams alike are recorded again, identically.
    assert_eq!(messages(&out.join("run.mcap")), messages(&rec));

    let o = run_ff(&[
        "replay",
        r,
        "--set",
        "puddle.radius=0.021",
        "--verify",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = text(&o);
    assert_eq!(o.status.code(), Some(1), "{s}");
    assert!(
        s.contains("verify: FAILED: `/puddle/particles` differs at step 0"),
        "{s}"
    );

    // --from/--to: the span only.
    let o = run_ff(&[
        "replay",
        r,
        "--recompute",
        "sphere",
        "--from",
        "0.002",
        "--to",
        "0.004",
        "--verify",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = text(&o);
    assert!(
        o.status.success() && s.contains("verify: ok: 3 recomputed"),
        "{s}"
    );
    let (v, _) = inspect_json(&out.join("run.mcap"));
    assert_eq!(v["messages"], 6);
    assert!((v["first_time"].as_f64().unwrap() - 0.002).abs() < 1e-12);

    let o = run_ff(&["replay", r, "--recompute", "spher"]);
    let s = text(&o);
    assert!(
        !o.status.success() && s.contains("did you mean `sphere`"),
        "{s}"
    );
}

#[test]
fn two_runs_give_identical_message_bytes_with_one_or_two_threads() {
    let dir = tempdir();
    let mut recs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.path().join(threads);
        let o = ferroflow()
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "run",
                "graphs/lattice_pair.yaml",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        recs.push(messages(&out.join("run.mcap")));
    }
    assert_eq!(recs[0].len(), 16);
    assert!(
        recs[0] == recs[1],
        "message bytes differ between 1 and 2 threads"
    );
}

/// Starts a long run of the pair graph, flushing every step, and waits until
/// its recording holds a few chunks.
// The caller kills and waits for the child; if it never writes, the test fails.
#[allow(clippy::zombie_processes)]
fn start_long_run(out: &Path) -> std::process::Child {
    let child = ferroflow()
        .args([
            "run",
            "graphs/lattice_pair.yaml",
            "--quiet",
            "--steps",
            "1000000",
            "--flush-mb",
            "0",
        ])
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("ferroflow starts");
    let rec = out.join("run.mcap");
    // Bounded wait for progress (not a timing assertion): 5 minutes at most.
    for _ in 0..3000 {
        if std::fs::metadata(&rec).map(|m| m.len()).unwrap_or(0) > 400_000 {
            return child;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("the run wrote no recording");
}

#[test]
fn a_killed_run_leaves_a_readable_recording() {
    let dir = tempdir();
    let mut child = start_long_run(dir.path());
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let rec = dir.path().join("run.mcap");
    let (v, o) = inspect_json(&rec);
    assert!(text(&o).contains("warning:"), "{}", text(&o));
    assert!(v["end_steps"].is_null());
    let n = v["messages"].as_u64().unwrap();
    assert!(n >= 2 && n % 2 == 0, "{n} messages: whole steps only");
    let out = dir.path().join("replay");
    let o = run_ff(&[
        "replay",
        rec.to_str().unwrap(),
        "--recompute",
        "sphere",
        "--verify",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success() && text(&o).contains("verify: ok"),
        "{}",
        text(&o)
    );
}

#[test]
fn ctrl_c_finishes_the_step_and_closes_the_recording() {
    let dir = tempdir();
    let child = start_long_run(dir.path());
    let k = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(k.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let (v, o) = inspect_json(&dir.path().join("run.mcap"));
    assert!(!text(&o).contains("warning:"), "{}", text(&o));
    assert!(v["truncated"].is_null());
    assert_eq!(v["cancelled"], true);
    let steps = v["end_steps"].as_u64().unwrap();
    assert_eq!(v["messages"].as_u64().unwrap(), 2 * steps);
}
