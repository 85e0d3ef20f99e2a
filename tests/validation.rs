//! Validation before the first step: every error kind, with its text and
//! place, from fixture files that state what they expect.
//!
//! Each `tests/fixtures/graphs/invalid-*.yaml` starts with comment lines
//! `# expect: LINE[:COL]: text`; validation must report exactly those
//! errors (one diagnostic per line, at that place, containing that text).
//! Every `valid-*.yaml` there and every graph in `graphs/` must validate.

use std::path::{Path, PathBuf};

use ferroflow_engine::graph::load_graph;
use ferroflow_engine::prelude::*;
use proptest::prelude::*;

use crate::support::*;
use crate::test_nodes::registry;

fn fixtures(prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("tests/fixtures/graphs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .collect();
    v.sort();
    v
}

fn validate(path: &Path, reg: &Registry) -> Result<(), Diagnostics> {
    let graph = load_graph(path, &[], reg)?;
    graph.instantiate(reg, None).map(|_| ())
}

struct Expect {
    line: usize,
    col: Option<usize>,
    text: String,
}

fn expectations(path: &Path) -> Vec<Expect> {
    // Lossy: some fixtures hold invalid UTF-8 on purpose (not in the `# expect:` lines).
    String::from_utf8_lossy(&std::fs::read(path).unwrap())
        .lines()
        .filter_map(|l| l.strip_prefix("# expect: "))
        .map(|e| {
            let (place, text) = e.split_once(": ").expect("`# expect: LINE[:COL]: text`");
            let mut it = place.split(':').map(|n| n.parse::<usize>().unwrap());
            Expect {
                line: it.next().unwrap(),
                col: it.next(),
                text: text.to_string(),
            }
        })
        .collect()
}

#[test]
fn each_invalid_fixture_reports_exactly_its_errors_at_their_places() {
    let log = Default::default();
    let reg = registry(&log);
    let files = fixtures("invalid-");
    assert!(files.len() >= 14, "one fixture per error kind");
    for f in files {
        let want = expectations(&f);
        assert!(!want.is_empty(), "{} states no expectation", f.display());
        let got = validate(&f, &reg)
            .expect_err(&format!("{} should be invalid", f.display()))
            .0;
        let shown = got
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("\n");
        assert_eq!(
            got.len(),
            want.len(),
            "{}: expected {} errors, got:\n{shown}",
            f.display(),
            want.len()
        );
        for w in &want {
            let ok = got.iter().any(|d| {
                d.line == w.line && w.col.is_none_or(|c| d.col == c) && d.message.contains(&w.text)
            });
            assert!(
                ok,
                "{}: no error at {}:{:?} containing {:?}; got:\n{shown}",
                f.display(),
                w.line,
                w.col,
                w.text
            );
            assert!(
                got.iter().all(|d| d.file == f.display().to_string()),
                "diagnostics name the file"
            );
        }
    }
}

#[test]
fn valid_fixtures_and_every_shipped_graph_validate() {
    let log = Default::default();
    let reg = registry(&log);
    let mut files = fixtures("valid-");
    let shipped: Vec<PathBuf> = std::fs::read_dir(root().join("graphs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    assert!(!shipped.is_empty());
    // graphs/electromagnet.yaml loads the example plugin from target/release.
    crate::plugins::release();
    files.extend(shipped);
    for f in files {
        if let Err(d) = validate(&f, &reg) {
            panic!("{} should validate:\n{d}", f.display());
        }
    }
}

#[test]
fn cli_validate_exits_1_with_errors_on_stderr_and_0_when_valid() {
    let bad = run_ff(&[
        "validate",
        "graphs/lattice_sphere.yaml",
        "tests/fixtures/graphs/invalid-unknown-type.yaml",
    ]);
    assert_eq!(bad.status.code(), Some(1), "{}", text(&bad));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("tests/fixtures/graphs/invalid-unknown-type.yaml:5:11: node `grid` has unknown type `latice` (did you mean `lattice`?)"),
        "{err}"
    );
    let good = run_ff(&["validate", "graphs/lattice_sphere.yaml"]);
    assert_eq!(good.status.code(), Some(0), "{}", text(&good));
}

#[test]
fn set_overrides_are_validated_like_the_file() {
    let o = run_ff(&[
        "validate",
        "graphs/lattice_sphere.yaml",
        "--set",
        "sphere.radius=-1",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("parameter `radius` must be > 0, got -1"),
        "{}",
        text(&o)
    );
    let o = run_ff(&[
        "validate",
        "graphs/lattice_sphere.yaml",
        "--set",
        "sphre.radius=1",
    ]);
    assert!(
        text(&o).contains("no node `sphre` (did you mean `sphere`?)"),
        "{}",
        text(&o)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    /// Validation (parse, wire, build nodes) never panics, whatever the graph says.
    #[test]
    fn validation_never_panics_on_mutated_graphs(cut in 0usize..400, junk in "[ -~\n]{0,12}") {
        let text = std::fs::read_to_string(root().join("tests/fixtures/graphs/valid-feedback.yaml")).unwrap();
        let cut = cut.min(text.len());
        let cut = (0..=cut).rev().find(|&i| text.is_char_boundary(i)).unwrap();
        let mutated = format!("{}{junk}{}", &text[..cut], &text[cut..]);
        let log = Default::default();
        let reg = registry(&log);
        if let Ok(g) = ferroflow_engine::graph::load_graph_str(&mutated, "m.yaml", &[], &reg) {
            let _ = g.instantiate(&reg, None);
        }
    }
}
