//! Where each value of a YAML document is: a map from paths to line/column.
//!
//! serde_yaml gives values without positions; this index, built from
//! yaml-rust2's marked events, lets every later check name `file:line:column`.

use std::collections::{HashMap, HashSet};

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::Marker;

use super::{Seg, YamlPath};

/// A line and column, both 1-based.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Pos {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub col: usize,
}

/// Positions of the keys and values of one YAML document.
#[derive(Clone, Debug, Default)]
pub struct SourceMap {
    values: HashMap<YamlPath, Pos>,
    keys: HashMap<YamlPath, Pos>,
    /// The first key repeated in its mapping: its path, where it was first
    /// written and where the repeat is.
    duplicate: Option<(YamlPath, Pos, Pos)>,
}

impl SourceMap {
    /// Indexes `text`; a document that does not parse gives an empty map
    /// (its syntax error is reported by serde_yaml with its own position).
    pub fn build(text: &str) -> SourceMap {
        let mut b = Builder::default();
        let mut parser = Parser::new_from_str(text);
        if parser.load(&mut b, false).is_err() {
            return SourceMap::default();
        }
        b.map
    }

    /// The first key written twice in one mapping: its path, its first place
    /// and the place of the repeat (serde_yaml refuses it at the mapping's start).
    pub fn duplicate_key(&self) -> Option<&(YamlPath, Pos, Pos)> {
        self.duplicate.as_ref()
    }

    /// Where the second document of `text` starts (`---` after a first
    /// document, or content the parser could not fit into the first one).
    pub fn second_document(text: &str) -> Option<Pos> {
        struct Docs(Vec<Pos>);
        impl MarkedEventReceiver for Docs {
            fn on_event(&mut self, ev: Event, mark: Marker) {
                if let Event::DocumentStart = ev {
                    self.0.push(pos(mark));
                }
            }
        }
        let mut d = Docs(Vec::new());
        // Parse errors after the second document starts do not matter here;
        // one before it is where the parser gave up on the first document.
        let r = Parser::new_from_str(text).load(&mut d, true);
        d.0.get(1)
            .copied()
            .or_else(|| r.err().map(|e| pos(*e.marker())))
    }

    /// Position of the value at `path`, or of its closest ancestor that has one.
    pub fn value(&self, path: &YamlPath) -> Pos {
        let mut p = path.clone();
        loop {
            if let Some(pos) = self.values.get(&p) {
                return *pos;
            }
            if p.0.pop().is_none() {
                return Pos { line: 1, col: 1 };
            }
        }
    }

    /// Position of the key naming the value at `path` (falls back to the value).
    pub fn key(&self, path: &YamlPath) -> Pos {
        self.keys
            .get(path)
            .copied()
            .unwrap_or_else(|| self.value(path))
    }
}

enum Frame {
    Map {
        path: YamlPath,
        key: Option<(String, Marker)>,
        seen: HashSet<String>,
    },
    Seq {
        path: YamlPath,
        index: usize,
    },
}

#[derive(Default)]
struct Builder {
    stack: Vec<Frame>,
    map: SourceMap,
}

fn pos(m: Marker) -> Pos {
    // yaml-rust2 marks lines from 1 and columns from 0.
    Pos {
        line: m.line(),
        col: m.col() + 1,
    }
}

impl Builder {
    /// Handles a node that starts at `mark`; returns its path when it is a
    /// value (not a mapping key), after recording where it is.
    fn node(&mut self, mark: Marker, scalar: Option<&str>) -> Option<YamlPath> {
        match self.stack.last_mut() {
            None => {
                let p = YamlPath::default();
                self.map.values.insert(p.clone(), pos(mark));
                Some(p)
            }
            Some(Frame::Seq { path, index }) => {
                let p = path.child(Seg::Index(*index));
                *index += 1;
                self.map.values.insert(p.clone(), pos(mark));
                Some(p)
            }
            Some(Frame::Map { path, key, seen }) => match key.take() {
                None => {
                    // This node is a key. Complex (non-scalar) keys are indexed as "?".
                    let k = scalar.unwrap_or("?").to_string();
                    if scalar.is_some() && !seen.insert(k.clone()) && self.map.duplicate.is_none() {
                        let p = path.child(Seg::Key(k.clone()));
                        let first = self.map.keys.get(&p).copied().unwrap_or_default();
                        self.map.duplicate = Some((p, first, pos(mark)));
                    }
                    *key = Some((k, mark));
                    None
                }
                Some((k, kmark)) => {
                    let p = path.child(Seg::Key(k));
                    self.map.keys.insert(p.clone(), pos(kmark));
                    self.map.values.insert(p.clone(), pos(mark));
                    Some(p)
                }
            },
        }
    }
}

impl MarkedEventReceiver for Builder {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        match ev {
            Event::Scalar(s, ..) => {
                self.node(mark, Some(&s));
            }
            Event::Alias(_) => {
                self.node(mark, Some("*"));
            }
            Event::SequenceStart(..) => {
                let path = self
                    .node(mark, None)
                    .unwrap_or_else(|| YamlPath(vec![Seg::Key("?".into())]));
                self.stack.push(Frame::Seq { path, index: 0 });
            }
            Event::MappingStart(..) => {
                let path = self
                    .node(mark, None)
                    .unwrap_or_else(|| YamlPath(vec![Seg::Key("?".into())]));
                self.stack.push(Frame::Map {
                    path,
                    key: None,
                    seen: HashSet::new(),
                });
            }
            Event::SequenceEnd | Event::MappingEnd => {
                self.stack.pop();
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_nested_values_and_keys() {
        let text = "clock: {dt: 0.1}\nnodes:\n  - id: a\n    type: lattice\n";
        let m = SourceMap::build(text);
        let p = YamlPath::default()
            .child(Seg::Key("nodes".into()))
            .child(Seg::Index(0))
            .child(Seg::Key("type".into()));
        assert_eq!(m.value(&p), Pos { line: 4, col: 11 });
        assert_eq!(m.key(&p), Pos { line: 4, col: 5 });
        let dt = YamlPath::default()
            .child(Seg::Key("clock".into()))
            .child(Seg::Key("dt".into()));
        assert_eq!(m.value(&dt), Pos { line: 1, col: 13 });
    }
}
