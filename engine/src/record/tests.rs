//! Recorder, reader and replay over small test-only nodes.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use glam::Vec3;

use super::*;
use crate::graph::load_graph_str;
use crate::node::{NodeError, NodeTypeInfo, PortSpec, ProcessContext, Registry};
use crate::params::ParamSpec;
use crate::replay::{ReplayOptions, prepare};
use crate::run::Engine;
use crate::stream::{Mesh, Metrics, Particles, StreamType, VectorField};

/// Particles drifting along +x at `speed`, with densities.
struct Drift;
impl crate::node::Node for Drift {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let speed = ctx.params().f64_at("speed", ctx.time) as f32;
        let n = ctx.params().int("count") as usize;
        let t = ctx.time as f32;
        let positions: Vec<Vec3> = (0..n)
            .map(|i| {
                Vec3::new(
                    i as f32 * 0.01 + speed * t,
                    (i % 3) as f32 * 1e-3,
                    0.1 / 3.0,
                )
            })
            .collect();
        ctx.emit(
            "particles",
            Particles {
                velocities: vec![Vec3::X * speed; n],
                densities: positions.iter().map(|p| 1000.0 + p.x).collect(),
                pressures: vec![],
                positions,
                spacing: 0.01,
                mass: 1e-3,
            },
        );
        Ok(())
    }
}

/// A field `gain * x` at each particle, and metrics about it.
struct Probe;
impl crate::node::Node for Probe {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let gain = ctx.params().f64_at("gain", ctx.time) as f32;
        let p = ctx.particles("particles").expect("required input").clone();
        let values: Vec<Vec3> = p.positions.iter().map(|x| *x * gain).collect();
        let mut m = Metrics::default();
        m.push(
            "max_h",
            values.iter().map(|v| v.length()).fold(0.0f32, f32::max) as f64,
        );
        m.push("count", values.len() as f64);
        ctx.emit(
            "h",
            VectorField {
                name: "h".into(),
                positions: p.positions.clone(),
                values,
            },
        );
        ctx.emit("metrics", m);
        Ok(())
    }
}

/// A fan of triangles through the particles.
struct Fan;
impl crate::node::Node for Fan {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let f = ctx.vector_field("h").expect("required input");
        let n = f.positions.len() as u32;
        ctx.emit(
            "mesh",
            Mesh {
                vertices: f.positions.clone(),
                normals: vec![Vec3::Z; n as usize],
                triangles: (1..n.saturating_sub(1)).map(|i| [0, i, i + 1]).collect(),
            },
        );
        Ok(())
    }
}

pub(crate) fn test_registry() -> Registry {
    let mut r = Registry::new();
    r.register_fn(
        NodeTypeInfo::new("drift", "particles drifting along +x")
            .output(PortSpec::new(
                "particles",
                StreamType::Particles,
                "the particles",
            ))
            .param(ParamSpec::float("speed", "m/s", 0.5, "drift speed"))
            .param(ParamSpec::int("count", "", 10, "particles")),
        |_, _| Ok(Box::new(Drift)),
    );
    r.register_fn(
        NodeTypeInfo::new("probe", "a linear field at the particles")
            .input(PortSpec::new(
                "particles",
                StreamType::Particles,
                "particles",
            ))
            .output(PortSpec::new("h", StreamType::VectorField, "gain·x").unit("A/m"))
            .output(PortSpec::new("metrics", StreamType::Metrics, "stats"))
            .param(ParamSpec::float("gain", "A/m²", 100.0, "field per metre")),
        |_, _| Ok(Box::new(Probe)),
    );
    r.register_fn(
        NodeTypeInfo::new("fan", "a triangle fan")
            .input(PortSpec::new("h", StreamType::VectorField, "points"))
            .output(PortSpec::new("mesh", StreamType::Mesh, "the fan")),
        |_, _| Ok(Box::new(Fan)),
    );
    r
}

pub(crate) const GRAPH: &str = "clock: {dt: 0.01, steps: 6}
nodes:
  - {id: fluid, type: drift, params: {speed: 0.5, count: 12}}
  - {id: probe, type: probe, inputs: {particles: fluid/particles}}
  - {id: fan, type: fan, inputs: {h: probe/h}}
";

fn record(dir: &Path, yaml: &str, set: &[String], options: RecordOptions) -> PathBuf {
    let r = test_registry();
    let graph = load_graph_str(yaml, "test.yaml", set, &r).expect("valid graph");
    let steps = graph.spec.clock.total_steps();
    let info = RunInfo::for_graph(&graph, steps, "test".into());
    let path = dir.join(RECORDING_FILE);
    let mut rec = Recorder::create(&path, &info, options).expect("create");
    let mut engine = Engine::new(graph, &r, Some(dir)).expect("build");
    let report = engine
        .run(steps, &mut [&mut rec], &AtomicBool::new(false))
        .expect("run");
    rec.finish(Some((report.steps, report.cancelled)))
        .expect("finish");
    path
}

#[test]
fn recording_has_a_topic_per_output_and_decodes_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let scan = RecordingScan::scan(&path).unwrap();
    assert!(scan.truncated.is_none(), "{:?}", scan.truncated);
    let names: Vec<(&str, &str)> = scan
        .topics
        .iter()
        .map(|t| (t.topic.as_str(), t.schema.as_str()))
        .collect();
    assert_eq!(
        names,
        [
            ("/fluid/particles", "foxglove.PointCloud"),
            ("/probe/h", "foxglove.PointCloud"),
            ("/probe/metrics", "ferroflow.Metrics"),
            ("/fan/mesh", "foxglove.SceneUpdate"),
        ]
    );
    assert!(scan.topics.iter().all(|t| t.messages == 6));
    assert_eq!((scan.end_steps, scan.cancelled), (Some(6), false));
    assert!((scan.last_time - 0.05).abs() < 1e-12);
    let run = scan.run.as_ref().unwrap();
    assert_eq!(run.engine_version, crate::VERSION);
    assert!(run.graph_yaml.contains("drift"));

    // Step 3's particles decode to what the node made.
    let mut r = RecordingReader::open(&path).unwrap();
    let msgs = r.read_all().unwrap();
    let m = msgs
        .iter()
        .find(|m| m.channel.topic == "/fluid/particles" && m.step == 3)
        .unwrap();
    assert_eq!(m.log_time, 30_000_000);
    let p = m.decode().unwrap();
    let p = p.as_particles().unwrap();
    assert_eq!(p.len(), 12);
    assert_eq!(
        p.positions[2],
        Vec3::new(0.02 + 0.5 * 0.03f32, 2e-3, 0.1 / 3.0)
    );
    assert_eq!((p.spacing, p.mass), (0.01, 1e-3));
    assert_eq!(
        m.channel.metadata.get(codec::META_STREAM_TYPE).unwrap(),
        "particles"
    );
}

#[test]
fn excluded_ports_are_not_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = GRAPH.replace(
        "inputs: {particles: fluid/particles}}",
        "inputs: {particles: fluid/particles}, record: {exclude: [metrics]}}",
    );
    let path = record(dir.path(), &yaml, &[], RecordOptions::default());
    let scan = RecordingScan::scan(&path).unwrap();
    assert!(scan.topics.iter().all(|t| t.topic != "/probe/metrics"));
    assert_eq!(scan.topics.len(), 3);
}

#[test]
fn record_every_records_only_the_steps_its_schedule_makes_due() {
    let dir = tempfile::tempdir().unwrap();
    // 6 steps of 0.01 s; record the fluid every 0.025 s: steps 0, 3, 5.
    let yaml = GRAPH.replace(
        "params: {speed: 0.5, count: 12}}",
        "params: {speed: 0.5, count: 12}, record: {every: 1/40s}}",
    );
    let path = record(dir.path(), &yaml, &[], RecordOptions::default());
    let steps: Vec<u64> = RecordingReader::open(&path)
        .unwrap()
        .read_all()
        .unwrap()
        .into_iter()
        .filter(|m| m.channel.topic == "/fluid/particles")
        .map(|m| m.step)
        .collect();
    assert_eq!(steps, [0, 3, 5]);
    let scan = RecordingScan::scan(&path).unwrap();
    let probe = scan.topics.iter().find(|t| t.topic == "/probe/h").unwrap();
    assert_eq!(probe.messages, 6, "other nodes still record every step");
}

#[test]
fn same_graph_gives_identical_message_bytes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let read = |p: &Path| -> Vec<(String, u64, u64, Vec<u8>)> {
        RecordingReader::open(p)
            .unwrap()
            .read_all()
            .unwrap()
            .into_iter()
            .map(|m| (m.channel.topic.clone(), m.step, m.log_time, m.data))
            .collect()
    };
    let one = read(&record(a.path(), GRAPH, &[], RecordOptions::default()));
    let two = read(&record(
        b.path(),
        GRAPH,
        &[],
        RecordOptions {
            flush_bytes: 0,
            ..Default::default()
        },
    ));
    assert_eq!(one.len(), 24);
    assert!(one == two, "messages differ between two runs");
}

/// Cuts a copy of `path` at `len` bytes.
fn cut(path: &Path, len: u64, to: &Path) {
    std::fs::copy(path, to).unwrap();
    let f = std::fs::OpenOptions::new().write(true).open(to).unwrap();
    f.set_len(len).unwrap();
}

#[test]
fn a_file_cut_mid_chunk_reads_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    // One chunk per step.
    let path = record(
        dir.path(),
        GRAPH,
        &[],
        RecordOptions {
            flush_bytes: 0,
            ..Default::default()
        },
    );
    let full = RecordingReader::open(&path).unwrap().read_all().unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    // Cut at many places; every cut must read back whole steps, a prefix of the full file.
    let (mut seen_partial, mut cut_short) = (false, 0);
    for frac in [0.1, 0.2, 0.3, 0.4, 0.6, 0.9] {
        let cut_path = dir.path().join("cut.mcap");
        cut(&path, (len as f64 * frac) as u64, &cut_path);
        let mut r = RecordingReader::open(&cut_path).unwrap();
        let got = r.read_all().unwrap();
        assert!(r.truncated().is_some(), "cut at {frac} not reported");
        assert!(got.len() <= full.len());
        cut_short += usize::from(got.len() < full.len());
        assert!(
            got.len().is_multiple_of(4),
            "cut at {frac}: a partial step ({} messages)",
            got.len()
        );
        for (g, f) in got.iter().zip(&full) {
            assert_eq!(
                (&g.channel.topic, g.step, &g.data),
                (&f.channel.topic, f.step, &f.data)
            );
        }
        seen_partial |= !got.is_empty();
    }
    assert!(
        seen_partial && cut_short >= 3,
        "{cut_short} cuts lost messages"
    );
}

#[test]
fn a_cut_file_with_the_header_only_still_opens() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let cut_path = dir.path().join("cut.mcap");
    cut(&path, 200, &cut_path);
    let scan = RecordingScan::scan(&cut_path).unwrap();
    assert!(scan.truncated.is_some());
    assert_eq!(scan.messages, 0);
    // Not an MCAP file at all is an error, not a warning.
    std::fs::write(&cut_path, b"hello world, not mcap").unwrap();
    let e = RecordingScan::scan(&cut_path).unwrap_err();
    assert!(
        format!("{e}").contains("not an MCAP file (bad magic)"),
        "{e}"
    );
    std::fs::write(&cut_path, b"").unwrap();
    let e = RecordingScan::scan(&cut_path).unwrap_err();
    assert!(
        format!("{e}").contains("empty file, not an MCAP recording"),
        "{e}"
    );
    // Cut inside the magic bytes: too short to tell, so it says that.
    std::fs::write(&cut_path, &mcap::MAGIC[..3]).unwrap();
    let e = RecordingScan::scan(&cut_path).unwrap_err();
    assert!(
        format!("{e}").contains("cut off before its first record"),
        "{e}"
    );
}

#[test]
fn a_full_disk_stops_the_run_with_a_clear_error() {
    if !Path::new("/dev/full").exists() {
        return;
    }
    let r = test_registry();
    let graph = load_graph_str(GRAPH, "test.yaml", &[], &r).unwrap();
    let info = RunInfo::for_graph(&graph, 6, "test".into());
    let e = match Recorder::create(Path::new("/dev/full"), &info, RecordOptions::default()) {
        Err(e) => e,
        Ok(_) => panic!("writing to /dev/full succeeded"),
    };
    let mut text = e.to_string();
    let mut cause = std::error::Error::source(&e);
    while let Some(c) = cause {
        text += &format!(": {c}");
        cause = c.source();
    }
    assert!(text.contains("/dev/full"), "{text}");
    assert!(text.to_lowercase().contains("no space"), "{text}");
}

#[test]
fn an_unwritable_directory_is_reported_with_its_path() {
    let r = test_registry();
    let graph = load_graph_str(GRAPH, "test.yaml", &[], &r).unwrap();
    let info = RunInfo::for_graph(&graph, 6, "test".into());
    let bad = Path::new("/nonexistent-dir-ferroflow/run.mcap");
    let e = Recorder::create(bad, &info, RecordOptions::default())
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("cannot create recording /nonexistent-dir-ferroflow/run.mcap"),
        "{e}"
    );
}

fn replay(
    path: &Path,
    out: &Path,
    opts: ReplayOptions,
) -> (
    crate::replay::ReplaySetup,
    RecordSummary,
    crate::run::RunReport,
) {
    let r = test_registry();
    let mut setup = prepare(path, &r, &opts, Some(out), "replay".into()).expect("replay prepares");
    let mut rec = Recorder::create(
        &out.join(RECORDING_FILE),
        &setup.info,
        RecordOptions {
            from_step: setup.from_step,
            ..Default::default()
        },
    )
    .unwrap();
    let steps = setup.steps;
    let report = setup
        .engine
        .run(
            steps,
            &mut [&mut rec, &mut setup.verifier],
            &AtomicBool::new(false),
        )
        .expect("replay runs");
    let summary = rec.finish(Some((report.steps, report.cancelled))).unwrap();
    (setup, summary, report)
}

#[test]
fn replay_of_an_unchanged_recompute_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let out = dir.path().join("replay");
    std::fs::create_dir_all(&out).unwrap();
    let opts = ReplayOptions {
        recompute: vec!["probe".into()],
        ..Default::default()
    };
    let (setup, summary, _) = replay(&path, &out, opts);
    assert_eq!(
        setup.live,
        ["probe", "fan"],
        "downstream nodes run live too"
    );
    assert_eq!(setup.verifier.first_difference(), None);
    assert_eq!(setup.verifier.compared(), 18);
    assert_eq!(summary.messages, 24);
    // The replay's recording holds the same messages as the original.
    let a = RecordingReader::open(&path).unwrap().read_all().unwrap();
    let b = RecordingReader::open(&out.join(RECORDING_FILE))
        .unwrap()
        .read_all()
        .unwrap();
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.data == y.data && x.channel.topic == y.channel.topic)
    );
}

#[test]
fn replay_with_a_changed_parameter_names_the_first_differing_topic() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let out = dir.path().join("replay");
    std::fs::create_dir_all(&out).unwrap();
    let opts = ReplayOptions {
        set: vec!["probe.gain=200".into()],
        ..Default::default()
    };
    let (setup, _, _) = replay(&path, &out, opts);
    let d = setup.verifier.first_difference().expect("a difference");
    assert_eq!((d.topic.as_str(), d.step), ("/probe/h", 0));
    assert!(
        d.what
            .starts_with("h[0]: recorded [0, 0, 3.3333335], now [0, 0, 6.666667]"),
        "{d}"
    );
}

#[test]
fn replay_from_to_runs_live_nodes_in_the_span_only() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let out = dir.path().join("replay");
    std::fs::create_dir_all(&out).unwrap();
    let opts = ReplayOptions {
        recompute: vec!["fan".into()],
        from: Some(0.02),
        to: Some(0.04),
        ..Default::default()
    };
    let (setup, _, report) = replay(&path, &out, opts);
    assert_eq!((setup.from_step, setup.steps, report.steps), (2, 5, 5));
    assert_eq!(setup.verifier.first_difference(), None);
    assert_eq!(setup.verifier.compared(), 3);
    let scan = RecordingScan::scan(&out.join(RECORDING_FILE)).unwrap();
    let fan = scan.topics.iter().find(|t| t.topic == "/fan/mesh").unwrap();
    assert_eq!((fan.first_step, fan.last_step, fan.messages), (2, 4, 3));
}

#[test]
fn replay_reads_a_cut_recording_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(
        dir.path(),
        GRAPH,
        &[],
        RecordOptions {
            flush_bytes: 0,
            ..Default::default()
        },
    );
    let cut_path = dir.path().join("cut.mcap");
    cut(
        &path,
        std::fs::metadata(&path).unwrap().len() * 4 / 10,
        &cut_path,
    );
    let out = dir.path().join("replay");
    std::fs::create_dir_all(&out).unwrap();
    let opts = ReplayOptions {
        recompute: vec!["fan".into()],
        ..Default::default()
    };
    let (setup, _, report) = replay(&cut_path, &out, opts);
    assert!(setup.scan.truncated.is_some());
    assert!(report.steps > 0 && report.steps < 6, "{}", report.steps);
    assert_eq!(setup.verifier.first_difference(), None);
}

#[test]
fn replay_refuses_unknown_nodes_and_clock_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let path = record(dir.path(), GRAPH, &[], RecordOptions::default());
    let r = test_registry();
    let bad = |opts: ReplayOptions| match prepare(&path, &r, &opts, None, String::new()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted"),
    };
    let e = bad(ReplayOptions {
        recompute: vec!["prob".into()],
        ..Default::default()
    });
    assert!(
        e.contains("no node `prob`") && e.contains("did you mean `probe`"),
        "{e}"
    );
    let e = bad(ReplayOptions {
        set: vec!["clock.dt=0.1".into()],
        ..Default::default()
    });
    assert!(e.contains("keeps the recorded clock"), "{e}");
}
