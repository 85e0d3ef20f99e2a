//! Plugins end to end: the example and fixture plugins are built as real
//! shared libraries (cargo, from within the test) and loaded by the CLI and
//! the engine: the electromagnet's field against the solenoid formula, an
//! ABI mismatch refused, a panic turned into a clean error, a missing file
//! reported by `validate`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex, OnceLock};

use ferroflow_engine::graph::{Graph, load_graph, load_graph_str};
use ferroflow_engine::prelude::*;
use ferroflow_engine::run::BoxError;

use crate::support::*;

/// The plugin libraries the tests load.
pub struct Built {
    /// The example: `electromagnet`.
    pub electromagnet: PathBuf,
    /// Fixture: `panicker`, which panics at a chosen step.
    pub panicking: PathBuf,
    /// Fixture: a header claiming the next ABI version.
    pub future_abi: PathBuf,
}

const PACKAGES: [&str; 3] = [
    "ferroflow-electromagnet",
    "ferroflow-fixture-panicking",
    "ferroflow-fixture-future-abi",
];

fn library(dir: &Path, crate_name: &str) -> PathBuf {
    dir.join(format!(
        "{}{crate_name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ))
}

/// Builds the plugin crates with the cargo running the tests, into the
/// target directory of this test binary. `like_tests`: build the whole
/// workspace with all targets, so that features resolve exactly as for
/// `cargo test --workspace` and every dependency is reused, not rebuilt.
fn build(profile: &str, like_tests: bool) -> Built {
    let exe = std::env::current_exe().expect("test binary path");
    // target/<profile>/deps/integration-<hash>
    let target = exe
        .parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .expect("test binary lives in target/<profile>/deps")
        .to_path_buf();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(root())
        .args(["build", "--quiet", "--profile", profile, "--target-dir"])
        .arg(&target);
    if like_tests {
        cmd.args(["--workspace", "--all-targets"]);
    } else {
        for p in PACKAGES {
            cmd.args(["-p", p]);
        }
    }
    let o = cmd.output().expect("cargo runs");
    assert!(
        o.status.success(),
        "building the plugins failed:\n{}",
        text(&o)
    );
    let dir = target.join(if profile == "dev" { "debug" } else { profile });
    let b = Built {
        electromagnet: library(&dir, "ferroflow_electromagnet"),
        panicking: library(&dir, "ferroflow_fixture_panicking"),
        future_abi: library(&dir, "ferroflow_fixture_future_abi"),
    };
    for p in [&b.electromagnet, &b.panicking, &b.future_abi] {
        assert!(p.exists(), "cargo built no {}", p.display());
    }
    b
}

/// The plugins, built in the profile of this test binary.
pub fn built() -> &'static Built {
    static B: OnceLock<Built> = OnceLock::new();
    B.get_or_init(|| {
        let exe = std::env::current_exe().expect("test binary path");
        let profile = exe
            .parent()
            .and_then(Path::parent)
            .and_then(Path::file_name)
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "debug".into());
        if profile == "release" {
            release().clone_paths()
        } else {
            build(if profile == "debug" { "dev" } else { &profile }, true)
        }
    })
}

/// The plugins built with `--release`: `graphs/electromagnet.yaml` names
/// `target/release/`, as a user following the README has it.
pub fn release() -> &'static Built {
    static B: OnceLock<Built> = OnceLock::new();
    B.get_or_init(|| {
        let exe = std::env::current_exe().expect("test binary path");
        let in_release = exe
            .parent()
            .and_then(Path::parent)
            .and_then(Path::file_name)
            .is_some_and(|n| n == "release");
        build("release", in_release)
    })
}

impl Built {
    fn clone_paths(&self) -> Built {
        Built {
            electromagnet: self.electromagnet.clone(),
            panicking: self.panicking.clone(),
            future_abi: self.future_abi.clone(),
        }
    }
}

fn write_graph(dir: &Path, name: &str, yaml: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, yaml).unwrap();
    p
}

fn coil_graph(plugin: &Path, extra: &str) -> String {
    format!(
        "clock: {{ dt: 0.01, steps: 4 }}\n\
         plugins: [{plugin}]\n\
         nodes:\n\
         \x20 - id: column\n\
         \x20   type: lattice\n\
         \x20   params: {{ shape: box, min: [-0.0005, -0.0005, -0.02], max: [0.0005, 0.0005, 0.02], spacing: 0.001 }}\n\
         \x20 - id: coil\n\
         \x20   type: electromagnet\n\
         \x20   params:\n\
         \x20     turns: 200\n\
         \x20     radius: 0.02\n\
         \x20     length: 0.02\n\
         \x20     position: [0, 0, -0.005]\n\
         \x20     current: {{ keys: [[0, 0], [0.015, 0], [0.016, 3.0]] }}\n{extra}\
         \x20   inputs: {{ particles: column/particles }}\n",
        plugin = plugin.display()
    )
}

/// Writes the coil graph over `plugin` into `dir` and runs it through the
/// CLI into `dir/out`; returns the graph and the output directory.
fn run_coil_graph(dir: &Path, plugin: &Path) -> (PathBuf, PathBuf) {
    let graph = write_graph(dir, "coil.yaml", &coil_graph(plugin, ""));
    let out = dir.join("out");
    let o = run_ff(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    (graph, out)
}

#[test]
fn electromagnet_runs_from_the_cli_and_lists_in_nodes() {
    let b = built();
    let dir = tempdir();
    let (graph, out) = run_coil_graph(dir.path(), &b.electromagnet);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let coil = &summary["nodes"][1];
    assert_eq!(coil["id"], "coil");
    assert_eq!(coil["node_type"], "electromagnet");
    assert_eq!(coil["calls"], 4);

    // The same library from the graph and from --plugin is one library.
    let o = run_ff(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--steps",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--plugin",
        b.electromagnet.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));

    let o = run_ff(&["nodes", "--plugin", b.electromagnet.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("electromagnet  (plugin ferroflow-electromagnet 0.1.0)"),
        "{t}"
    );
    assert!(t.contains("param  current"), "{t}");
}

/// The values an observer saw, with their steps.
type Seen = Arc<Mutex<Vec<(u64, Arc<Stream>)>>>;

/// Collects every value of one output.
struct Collect {
    node: String,
    port: String,
    seen: Seen,
}

impl Observer for Collect {
    fn name(&self) -> &str {
        "collect"
    }
    fn on_output(
        &mut self,
        graph: &Graph,
        node: usize,
        port: usize,
        step: u64,
        _: f64,
        value: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        let n = &graph.nodes[node];
        if n.id.as_str() == self.node && n.info.outputs[port].name == self.port {
            self.seen.lock().unwrap().push((step, value.clone()));
        }
        Ok(())
    }
}

fn ideal_solenoid(n: f64, i: f64, a: f64, l: f64, z: f64) -> f64 {
    let (p, q) = (z + 0.5 * l, z - 0.5 * l);
    n * i / (2.0 * l) * (p / (p * p + a * a).sqrt() - q / (q * q + a * a).sqrt())
}

#[test]
fn plugin_field_at_the_particles_matches_the_solenoid_formula_and_switches() {
    let b = built();
    let reg = ferroflow_nodes::registry();
    let graph = load_graph_str(&coil_graph(&b.electromagnet, ""), "coil.yaml", &[], &reg)
        .unwrap_or_else(|d| panic!("{d}"));
    // The identity of the library, for the recording's metadata.
    assert_eq!(graph.plugins.len(), 1);
    let id = &graph.plugins[0];
    assert_eq!(id.name, "ferroflow-electromagnet");
    assert_eq!(id.blake3.len(), 64);
    assert!(id.blake3.chars().all(|c| c.is_ascii_hexdigit()));

    let mut engine = Engine::new(graph, &reg, None).unwrap_or_else(|d| panic!("{d}"));
    let h0 = Arc::new(Mutex::new(Vec::new()));
    let magnets = Arc::new(Mutex::new(Vec::new()));
    let mut c1 = Collect {
        node: "coil".into(),
        port: "h0".into(),
        seen: h0.clone(),
    };
    let mut c2 = Collect {
        node: "coil".into(),
        port: "magnets".into(),
        seen: magnets.clone(),
    };
    let report = engine
        .run(4, &mut [&mut c1, &mut c2], &AtomicBool::new(false))
        .unwrap();
    assert_eq!(report.steps, 4);
    let h0 = h0.lock().unwrap();
    assert_eq!(h0.len(), 4);
    // Current off until t = 0.015 s: no field at steps 0 and 1.
    for (step, v) in &h0[..2] {
        let f = v.as_vector_field().unwrap();
        assert!(
            f.values.iter().all(|h| *h == glam::Vec3::ZERO),
            "step {step}"
        );
    }
    // Step 2 (t = 0.02 s): 3 A. On the axis H matches the solenoid formula.
    let f = h0[2].1.as_vector_field().unwrap();
    assert_eq!(f.name, "h0");
    assert!(f.values.len() >= 39, "{} particles", f.values.len());
    for (x, h) in f.positions.iter().zip(&f.values) {
        let want = ideal_solenoid(200.0, 3.0, 0.02, 0.02, x.z as f64 + 0.005);
        let got = h.z as f64;
        assert!(
            (got - want).abs() < 0.01 * want,
            "z = {}: {got} vs {want}",
            x.z
        );
    }
    let m = magnets.lock().unwrap();
    let src = &m[2].1.as_magnets().unwrap().sources[0];
    assert_eq!(src.kind, SourceKind::Coil);
    let want = 200.0 * 3.0 * std::f64::consts::PI * 0.02 * 0.02;
    assert!(
        ((src.moment.z as f64) - want).abs() < 1e-5 * want,
        "{src:?}"
    );
}

#[test]
fn plugin_node_types_are_validated_like_built_ins() {
    let b = built();
    let reg = ferroflow_nodes::registry();
    let yaml = coil_graph(&b.electromagnet, "\x20     curent: 2\n");
    let d = load_graph_str(&yaml, "coil.yaml", &[], &reg).unwrap_err();
    let t = d.to_string();
    assert!(t.contains("did you mean `current`"), "{t}");
    let yaml = coil_graph(&b.electromagnet, "\x20     axis: [0, 0, 0]\n");
    let g = load_graph_str(&yaml, "coil.yaml", &[], &reg).unwrap();
    let d = g
        .instantiate(&reg, None)
        .err()
        .expect("a zero axis is refused");
    let t = d.to_string();
    assert!(
        t.contains("coil.yaml:15:") && t.contains("`axis` must be a non-zero direction"),
        "{t}"
    );
}

#[test]
fn a_plugin_built_for_another_abi_version_is_refused() {
    let b = built();
    let dir = tempdir();
    let yaml = format!(
        "clock: {{ dt: 0.1, steps: 2 }}\nplugins:\n  - {}\nnodes:\n  - {{ id: l, type: lattice }}\n",
        b.future_abi.display()
    );
    let g = write_graph(dir.path(), "future.yaml", &yaml);
    let o = run_ff(&["validate", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    let want = format!(
        "future.yaml:3:5: plugin `{}` was built for plugin ABI version {}, but this ferroflow (engine {}) requires ABI version {}",
        b.future_abi.display(),
        ferroflow_engine::plugin::abi::ABI_VERSION + 1,
        ferroflow_engine::VERSION,
        ferroflow_engine::plugin::abi::ABI_VERSION
    );
    assert!(t.contains(&want), "{t}");
    // The same through --plugin; the fixture's entry point aborts if called.
    let o = run_ff(&[
        "run",
        "graphs/lattice_sphere.yaml",
        "--quiet",
        "--plugin",
        b.future_abi.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("requires ABI version"), "{}", text(&o));
}

#[test]
fn a_panicking_plugin_ends_the_run_with_a_clear_error() {
    let b = built();
    let dir = tempdir();
    let yaml = format!(
        "clock: {{ dt: 0.01, steps: 5 }}\nplugins: [{}]\nnodes:\n  - id: p\n    type: panicker\n    params: {{ panic_at: 2 }}\n",
        b.panicking.display()
    );
    let g = write_graph(dir.path(), "panic.yaml", &yaml);
    let out = dir.path().join("out");
    let o = ferroflow()
        .args(["run", g.to_str().unwrap(), "--quiet", "--out"])
        .arg(&out)
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let t = text(&o);
    // A clean exit with an error, not an abort.
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("node `p` (type `panicker`) failed at step 2 (t = 0.02 s): plugin panicked: deliberate panic at step 2"),
        "{t}"
    );
    assert!(
        t.contains("plugins/fixtures/panicking/src/lib.rs:"),
        "the panic's place: {t}"
    );
    // The plugin's tracing events reached the host's log.
    assert!(t.contains("panicker ran"), "{t}");
    // A plugin's ordinary error is that node's error too.
    let yaml = yaml.replace("panic_at: 2", "fail_at: 1");
    let g = write_graph(dir.path(), "fail.yaml", &yaml);
    let o = run_ff(&[
        "run",
        g.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("failed at step 1") && t.contains("input `none`: deliberate failure at step 1"),
        "{t}"
    );
}

#[test]
fn a_missing_plugin_file_is_reported_by_validate() {
    let o = run_ff(&[
        "validate",
        "tests/fixtures/graphs/invalid-plugin-missing.yaml",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("tests/fixtures/graphs/invalid-plugin-missing.yaml:5:5: cannot read plugin `tests/fixtures/graphs/../no-such-dir/libferroflow_nothing.so`: No such file or directory"),
        "{t}"
    );
    let o = run_ff(&[
        "validate",
        "graphs/lattice_sphere.yaml",
        "--plugin",
        "no-such-dir/libx.so",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("cannot read plugin `no-such-dir/libx.so`"),
        "{}",
        text(&o)
    );
}

#[test]
fn plugin_nodes_take_inputs_give_initial_values_and_have_their_outputs_checked() {
    let b = built();
    let log: crate::test_nodes::Log = Default::default();
    let reg = crate::test_nodes::registry(&log);
    let yaml = format!(
        "clock: {{ dt: 0.1, steps: 3 }}\nplugins: [{}]\nnodes:\n\
         \x20 - {{ id: five, type: ticker, params: {{ value: 5 }} }}\n\
         \x20 - {{ id: p, type: panicker, inputs: {{ in: five/out }} }}\n\
         \x20 - {{ id: s, type: sum, inputs: {{ a: p/out@prev }} }}\n",
        b.panicking.display()
    );
    let g = load_graph_str(&yaml, "io.yaml", &[], &reg).unwrap_or_else(|d| panic!("{d}"));
    let mut e = Engine::new(g, &reg, None).unwrap_or_else(|d| panic!("{d}"));
    e.run(3, &mut [], &AtomicBool::new(false)).unwrap();
    let seen: Vec<(u64, Vec<f64>)> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, id, _)| id == "s")
        .map(|(s, _, v)| (*s, v.clone()))
        .collect();
    // Step 0: the plugin's initial value; then last step's step + 5.
    assert_eq!(seen, vec![(0, vec![-1.0]), (1, vec![5.0]), (2, vec![6.0])]);

    let yaml = yaml.replace(
        "type: panicker,",
        "type: panicker, params: { wrong_type_at: 1 },",
    );
    let g = load_graph_str(&yaml, "io.yaml", &[], &reg).unwrap_or_else(|d| panic!("{d}"));
    let mut e = Engine::new(g, &reg, None).unwrap_or_else(|d| panic!("{d}"));
    let err = e.run(3, &mut [], &AtomicBool::new(false)).unwrap_err();
    let t = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(
        t.contains("node `p` (type `panicker`) failed at step 1")
            && t.contains("emitted mesh on output `out`, which is declared metrics"),
        "{t}"
    );
}

#[test]
fn replay_refuses_a_changed_plugin_build_unless_allowed() {
    let b = built();
    let dir = tempdir();
    // A private copy of the library, so that changing it touches nothing else.
    let lib = dir.path().join(b.electromagnet.file_name().unwrap());
    std::fs::copy(&b.electromagnet, &lib).unwrap();
    let (_, out) = run_coil_graph(dir.path(), &lib);
    let rec = out.join("run.mcap");
    let replay = |extra: &[&str]| {
        let mut args = vec![
            "replay",
            rec.to_str().unwrap(),
            "--recompute",
            "coil",
            "--no-record",
        ];
        args.extend_from_slice(extra);
        run_ff(&args)
    };
    let o = replay(&["--verify"]);
    assert!(
        o.status.success(),
        "unchanged library replays: {}",
        text(&o)
    );

    // Another build of the same plugin: the file's bytes (and so its blake3) differ.
    let mut bytes = std::fs::read(&lib).unwrap();
    bytes.extend_from_slice(b"another build");
    std::fs::write(&lib, bytes).unwrap();
    let o = replay(&[]);
    assert!(
        !o.status.success(),
        "a changed build must be refused: {}",
        text(&o)
    );
    let t = text(&o);
    assert!(
        t.contains("refusing to replay with different plugin builds"),
        "{t}"
    );
    assert!(
        t.contains("plugin `ferroflow-electromagnet` differs from the build the recording used"),
        "{t}"
    );
    assert!(t.contains("--allow-plugin-change"), "{t}");

    let o = replay(&["--allow-plugin-change", "--verify"]);
    assert!(o.status.success(), "allowed: {}", text(&o));
    assert!(text(&o).contains("replaying anyway"), "{}", text(&o));
}

/// The highest vertex of the surface and of the spiked surface.
#[derive(Default)]
struct Heights {
    surface: f32,
    spikes: f32,
}

impl Observer for Heights {
    fn name(&self) -> &str {
        "heights"
    }
    fn on_output(
        &mut self,
        g: &Graph,
        node: usize,
        _: usize,
        _: u64,
        _: f64,
        v: &Arc<Stream>,
    ) -> Result<(), BoxError> {
        if let Stream::Mesh(m) = v.as_ref() {
            let top = m.vertices.iter().map(|p| p.z).fold(f32::MIN, f32::max);
            match g.nodes[node].id.as_str() {
                "surface" => self.surface = top,
                "spikes" => self.spikes = top,
                _ => {}
            }
        }
        Ok(())
    }
}

/// The shipped graphs/electromagnet.yaml (coarsened, one step) with the
/// coil's current held at `amps`.
fn electromagnet_graph_heights(amps: f64) -> Heights {
    release();
    let reg = ferroflow_nodes::registry();
    let set: Vec<String> = [
        "clock.duration=0.001".to_string(),
        "sph.spacing=0.0015".into(),
        format!("coil.current={amps}"),
        "frames.width=64".into(),
        "frames.height=48".into(),
        "frames.samples=1".into(),
        "frames.contact_sheet=\"\"".into(),
        "frames.preview=\"\"".into(),
    ]
    .into();
    let graph = load_graph(&root().join("graphs/electromagnet.yaml"), &set, &reg)
        .unwrap_or_else(|d| panic!("{d}"));
    let dir = tempdir();
    let mut engine = Engine::new(graph, &reg, Some(dir.path())).unwrap_or_else(|d| panic!("{d}"));
    let mut h = Heights::default();
    engine
        .run(1, &mut [&mut h], &AtomicBool::new(false))
        .unwrap_or_else(|e| panic!("{e}"));
    h
}

#[test]
fn the_shipped_electromagnet_graph_raises_spikes_only_while_the_current_flows() {
    let on = electromagnet_graph_heights(4.0);
    let off = electromagnet_graph_heights(0.0);
    // Same fluid, same surface: only the spikes differ.
    assert!(
        (on.surface - off.surface).abs() < 1e-6,
        "{} vs {}",
        on.surface,
        off.surface
    );
    assert!(
        (off.spikes - off.surface).abs() < 1e-4,
        "no current, no spikes: spiked top {} m, surface top {} m",
        off.spikes,
        off.surface
    );
    assert!(
        on.spikes - on.surface > 1e-3,
        "4 A: spikes should stand over a millimetre above the surface: spiked top {} m, surface top {} m",
        on.spikes,
        on.surface
    );
}

#[test]
fn a_plugin_named_bare_loads_from_the_graphs_folder_or_the_working_directory_only() {
    let b = built();
    let dir = tempdir();
    let file = b.electromagnet.file_name().unwrap().to_str().unwrap();
    std::fs::copy(&b.electromagnet, dir.path().join(file)).unwrap();
    // `plugins: [ferroflow_electromagnet]` beside the graph: the platform's
    // prefix and suffix are added, in the graph's folder.
    let bare = coil_graph(Path::new("ferroflow_electromagnet"), "");
    let graph = write_graph(dir.path(), "coil.yaml", &bare);
    let o = run_ff(&["validate", graph.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let in_dir = |args: &[&str], env: Option<&Path>| {
        let mut c = ferroflow();
        c.current_dir(dir.path()).args(args);
        if let Some(p) = env {
            c.env("LD_LIBRARY_PATH", p);
        }
        c.output().unwrap()
    };
    let o = in_dir(&["validate", "coil.yaml"], None);
    assert!(o.status.success(), "{}", text(&o));
    // `--plugin libferroflow_electromagnet.so`: in the working directory.
    let o = in_dir(&["nodes", "--plugin", file], None);
    assert!(
        o.status.success() && text(&o).contains("electromagnet  (plugin"),
        "{}",
        text(&o)
    );
    // Only that file: a junk file of that name there is refused even when
    // the system's library search path holds the real library.
    let elsewhere = tempdir();
    std::fs::copy(&b.electromagnet, elsewhere.path().join(file)).unwrap();
    std::fs::write(dir.path().join(file), b"not a library").unwrap();
    let o = in_dir(&["nodes", "--plugin", file], Some(elsewhere.path()));
    let t = text(&o);
    assert!(
        !o.status.success(),
        "loaded a library it was not given:\n{t}"
    );
    assert!(
        t.contains(dir.path().to_str().unwrap()) && t.contains(file),
        "{t}"
    );
}

/// `ferroflow schema ARGS` into `dir/NAME.json`; then the shipped
/// electromagnet graph checked against it by Python's `jsonschema`.
fn electromagnet_graph_against_schema(dir: &Path, name: &str, args: &[&str]) -> Output {
    let mut all = vec!["schema"];
    all.extend_from_slice(args);
    let o = run_ff(&all);
    assert!(o.status.success(), "{}", text(&o));
    let schema = dir.join(format!("{name}.json"));
    std::fs::write(&schema, &o.stdout).unwrap();
    let graph = root().join("graphs/electromagnet.yaml");
    run_python("validate_schema.py", &[&schema, &graph])
}

#[test]
fn schema_describes_plugin_node_types_from_plugin_or_a_graphs_plugins() {
    let lib = release().electromagnet.to_str().unwrap().to_string();
    let dir = tempdir();
    let o = electromagnet_graph_against_schema(dir.path(), "builtin", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("'electromagnet' is not one of"),
        "{}",
        text(&o)
    );
    for (name, args) in [
        ("plugin", vec!["--plugin", lib.as_str()]),
        ("graph", vec!["graphs/electromagnet.yaml"]),
    ] {
        let o = electromagnet_graph_against_schema(dir.path(), name, &args);
        assert!(o.status.success(), "schema {args:?}:\n{}", text(&o));
        let v: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.path().join(format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        let variants = v["properties"]["nodes"]["items"]["allOf"]
            .as_array()
            .unwrap();
        let coil = variants
            .iter()
            .find(|x| x["if"]["properties"]["type"]["const"] == "electromagnet")
            .expect("an electromagnet variant");
        let params = &coil["then"]["properties"]["params"]["properties"];
        assert!(params.get("current").is_some(), "{params}");
    }
    // A graph whose plugin does not load is an error with its file and line.
    let bad = write_graph(
        dir.path(),
        "bad.yaml",
        &coil_graph(Path::new("no_such_plugin"), ""),
    );
    let o = run_ff(&["schema", bad.to_str().unwrap()]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("bad.yaml:2:") && t.contains("cannot read plugin"),
        "{t}"
    );
}
