//! Helpers shared by the integration tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ferroflow_engine::record::RecordingReader;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `ferroflow` binary built for this test run.
pub fn ferroflow() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ferroflow"));
    c.current_dir(root());
    c
}

/// Runs `ferroflow ARGS`, returning its output (never panics on failure).
pub fn run_ff(args: &[&str]) -> Output {
    ferroflow()
        .args(args)
        .output()
        .expect("ferroflow binary runs")
}

/// stdout and stderr as one string, for assertions and failure messages.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `ferroflow replay REC --recompute NODE --verify --out OUT`: its output
/// and that output as text.
pub fn replay_verify(rec: &Path, node: &str, out: &Path) -> (Output, String) {
    let o = run_ff(&[
        "replay",
        rec.to_str().unwrap(),
        "--recompute",
        node,
        "--verify",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = text(&o);
    (o, s)
}

/// Runs `ferroflow run GRAPH --quiet --out OUT EXTRA…`, asserting success;
/// returns the recording's path.
pub fn run_graph(graph: &str, out: &Path, extra: &[&str]) -> PathBuf {
    let mut args = vec!["run", graph, "--quiet", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = run_ff(&args);
    assert!(o.status.success(), "{}", text(&o));
    out.join("run.mcap")
}

/// (topic, step, log time, bytes) of every message.
pub fn messages(path: &Path) -> Vec<(String, u64, u64, Vec<u8>)> {
    RecordingReader::open(path)
        .unwrap()
        .read_all()
        .unwrap()
        .into_iter()
        .map(|m| (m.channel.topic.clone(), m.step, m.log_time, m.data))
        .collect()
}

/// A fresh temporary directory, removed when dropped.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temporary directory")
}

/// A Python 3 interpreter in a virtualenv under `target/test-venv` holding
/// the packages of `tests/python/requirements.txt` (the independent readers:
/// mcap, mcap-protobuf-support, meshio, ...). Created on first use, once,
/// under a file lock so parallel tests share it. Panics with a clear
/// message when Python or the package index cannot be reached.
pub fn python() -> PathBuf {
    let venv = root().join("target").join("test-venv");
    let py = venv.join("bin").join("python");
    let reqs = root().join("tests/python/requirements.txt");
    let stamp = venv.join("requirements.installed");
    std::fs::create_dir_all(root().join("target")).expect("target dir");
    let lock =
        std::fs::File::create(root().join("target").join("test-venv.lock")).expect("lock file");
    lock.lock().expect("lock test venv");
    let wanted = std::fs::read_to_string(&reqs).expect("tests/python/requirements.txt");
    let have = std::fs::read_to_string(&stamp).unwrap_or_default();
    if !py.exists() || have != wanted {
        let base = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        check(
            Command::new(&base).args(["-m", "venv"]).arg(&venv),
            "create the test virtualenv",
        );
        check(
            Command::new(&py)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                    "-r",
                ])
                .arg(&reqs),
            "install the Python test readers (tests/python/requirements.txt) from PyPI",
        );
        std::fs::write(&stamp, wanted).expect("write venv stamp");
    }
    py
}

fn check(c: &mut Command, what: &str) {
    let o = c.output().unwrap_or_else(|e| panic!("cannot {what}: {e}"));
    assert!(o.status.success(), "cannot {what}:\n{}", text(&o));
}

/// Runs a Python script file from `tests/python/` in the test virtualenv with `args`.
pub fn run_python(script: &str, args: &[&Path]) -> Output {
    Command::new(python())
        .arg(root().join("tests/python").join(script))
        .args(args)
        .output()
        .expect("python runs")
}
