//! A seeded fuzz of validation over the shipped graphs: each case mutates
//! one graph of `graphs/` (lines deleted, duplicated, swapped or cut;
//! numbers replaced by huge, negative, non-finite or textual values;
//! brackets, quotes, control and invisible characters inserted) and
//! validates it in-process as `ferroflow validate` does. Every case must
//! finish (a worker thread, waited for with a deadline), never panic, and
//! every refusal must name a line of the file.
//!
//! Deterministic: the seed is fixed, so a failure names a case that
//! reproduces. The mutations avoid plain rescaling of a number by a small
//! factor: a graph made 10 times finer is valid and legitimately slow.

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use ferroflow_engine::graph::load_graph_str;

use crate::support::root;
use crate::test_nodes::registry;

/// Cases in all (spread over the shipped graphs), and the seed.
const CASES: usize = 1000;
const SEED: u64 = 0x5EED_F10A_2026_1220;
/// Far above what any case takes; only a hang reaches it.
const DEADLINE: Duration = Duration::from_secs(20);

/// Marsaglia's xorshift64*: small, deterministic, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
        xs[self.below(xs.len())]
    }
}

const VALUES: &[&str] = &[
    "1e300",
    "-1e300",
    "1e9",
    "-1",
    "-0.0",
    "0",
    ".nan",
    ".inf",
    "-.inf",
    "99999999999999999999999999",
    "\"0.05\"",
    "abc",
    "[]",
    "{}",
    "[1, 2]",
    "null",
    "true",
    "1e-300",
];

const INSERTS: &[&str] = &[
    "[",
    "]",
    "{",
    "}",
    "\"",
    "'",
    ": ",
    "- ",
    "---\n",
    "\t",
    "\u{7}",
    "\u{200b}",
    "&a ",
    "*a",
    "@prev",
    "/",
    "#",
    "\n  ",
    "\u{feff}",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
];

/// Byte offsets of the numbers in `text` (runs of digits, `.`, `e`, `-`
/// starting with a digit or `-digit`).
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            || (b[i] == b'-' && b.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        let after_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !after_word {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || b"+-.eE".contains(&b[i])) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn char_floor(text: &str, mut i: usize) -> usize {
    i = i.min(text.len());
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// One mutation of `text`.
fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let n = lines.len().max(1);
    match rng.below(7) {
        0 if !lines.is_empty() => {
            lines.remove(rng.below(n));
        }
        1 if !lines.is_empty() => {
            let i = rng.below(n);
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        2 if lines.len() > 1 => {
            let (a, b) = (rng.below(n), rng.below(n));
            lines.swap(a, b);
        }
        3 | 4 => {
            let nums = numbers(text);
            if !nums.is_empty() {
                let (s, e) = nums[rng.below(nums.len())];
                return format!("{}{}{}", &text[..s], rng.pick(VALUES), &text[e..]);
            }
        }
        5 => {
            let at = char_floor(text, rng.below(text.len() + 1));
            return format!("{}{}{}", &text[..at], rng.pick(INSERTS), &text[at..]);
        }
        _ => {
            let at = char_floor(text, rng.below(text.len() + 1));
            return text[..at].to_string();
        }
    }
    lines.join("\n")
}

fn shipped() -> Vec<(String, String)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("graphs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read_to_string(&p).unwrap())
        })
        .collect()
}

/// Validates `text` on a worker thread: `Ok(None)` valid, `Ok(Some(lines))`
/// refused (the line of each diagnostic), `Err` a panic or a hang.
fn validate_bounded(text: String) -> Result<Option<Vec<(usize, String)>>, String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let run = std::panic::catch_unwind(|| {
            let log = Default::default();
            let reg = registry(&log);
            let result = load_graph_str(&text, "fuzz.yaml", &[], &reg)
                .and_then(|g| g.instantiate(&reg, None).map(|_| ()));
            result.err().map(|d| {
                d.0.iter()
                    .map(|d| (d.line, d.to_string()))
                    .collect::<Vec<_>>()
            })
        });
        let _ = tx.send(run.map_err(|_| "panicked".to_string()));
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(r) => r,
        Err(_) => Err(format!("no answer within {DEADLINE:?}")),
    }
}

#[test]
fn validation_of_mutated_shipped_graphs_is_bounded_and_placed() {
    let graphs = shipped();
    assert!(graphs.len() >= 5, "the shipped graphs are the corpus");
    let mut rng = Rng(SEED);
    let mut refused = 0;
    for case in 0..CASES {
        let (name, text) = &graphs[case % graphs.len()];
        let mut m = mutate(text, &mut rng);
        // Some cases stack a second mutation.
        if rng.below(3) == 0 {
            m = mutate(&m, &mut rng);
        }
        let got = validate_bounded(m.clone())
            .unwrap_or_else(|e| panic!("case {case} ({name}) {e}; the graph:\n{m}"));
        if let Some(diags) = got {
            refused += 1;
            for (line, shown) in diags {
                assert!(
                    line > 0,
                    "case {case} ({name}): a refusal without a line: {shown}\nthe graph:\n{m}"
                );
            }
        }
    }
    // The mutations must bite: most cases are refused, some survive.
    assert!(
        refused > CASES / 3 && refused < CASES,
        "{refused} of {CASES} refused"
    );
}

#[test]
fn the_mutator_is_deterministic_and_changes_the_text() {
    let text = "a: 1\nb: [2, 3.5e-2]\nc: x2\n";
    assert_eq!(numbers(text).len(), 3);
    let (mut r1, mut r2) = (Rng(SEED), Rng(SEED));
    let changed = (0..50)
        .filter(|_| {
            let (m1, m2) = (mutate(text, &mut r1), mutate(text, &mut r2));
            assert_eq!(m1, m2);
            m1 != text
        })
        .count();
    assert!(changed > 40, "{changed}");
}
