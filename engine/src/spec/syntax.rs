//! From a file's bytes to a YAML value, every failure placed at its line:
//! the pre-scan first (encoding, characters, depth), then serde_yaml, whose
//! errors are moved to the place they are about where it reports none or
//! the wrong one (a repeated key, a second document, an integer too large).

use serde_yaml::Value;

use super::prescan::{self, ScanError};
use super::{Diagnostic, Pos, Seg, SourceMap};

fn diag(file: &str, pos: Pos, message: String) -> Diagnostic {
    Diagnostic {
        file: file.into(),
        line: pos.line,
        col: pos.col,
        message,
    }
}

/// The text of a graph file's bytes (UTF-8, byte-order mark dropped).
pub fn decode<'a>(bytes: &'a [u8], file: &str) -> Result<&'a str, Diagnostic> {
    prescan::decode(bytes).map_err(|ScanError { pos, message }| diag(file, pos, message))
}

/// Parses `text` (a leading byte-order mark is dropped) into one YAML value.
pub fn parse_yaml(text: &str, file: &str) -> Result<Value, Diagnostic> {
    let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
    prescan::check(text).map_err(|ScanError { pos, message }| diag(file, pos, message))?;
    serde_yaml::from_str(text).map_err(|e| placed_error(text, file, &e))
}

/// serde_yaml's error, at the place it is about.
fn placed_error(text: &str, file: &str, e: &serde_yaml::Error) -> Diagnostic {
    let at = e.location().map(|l| Pos {
        line: l.line(),
        col: l.column(),
    });
    // serde_yaml appends " at line L column C"; the position is already in front.
    let full = e.to_string();
    let msg = full.split(" at line ").next().unwrap_or(&full).to_string();
    if msg.contains("more than one document") {
        return second_document(text, file);
    }
    let map = msg
        .contains("duplicate entry")
        .then(|| SourceMap::build(text));
    if let Some((path, first, pos)) = map.as_ref().and_then(|m| m.duplicate_key()) {
        let key = match path.0.last() {
            Some(Seg::Key(k)) => k.clone(),
            _ => "?".into(),
        };
        return diag(
            file,
            *pos,
            format!(
                "key `{}` is given twice in the same mapping (first on line {}); give it once",
                super::esc(&key),
                first.line
            ),
        );
    }
    if let Some(d) = integer_too_large(&msg, at, file) {
        return d;
    }
    // Where serde_yaml gives no place, where yaml-rust2 stops; never line 0.
    let at = at
        .filter(|p| p.line > 0)
        .or_else(|| SourceMap::second_document(text))
        .filter(|p| p.line > 0)
        .unwrap_or(Pos { line: 1, col: 1 });
    diag(file, at, format!("YAML syntax error: {msg}"))
}

/// `nodes[0].params.radius: invalid type: integer `1e30` as u128, ...`: a
/// literal beyond every integer type is a range error of its parameter.
fn integer_too_large(msg: &str, at: Option<Pos>, file: &str) -> Option<Diagnostic> {
    let (path, rest) = msg.split_once(": invalid type: integer `")?;
    let (digits, _) = rest.split_once('`')?;
    let name = path.rsplit(['.', '[']).next().unwrap_or(path);
    Some(diag(
        file,
        at.unwrap_or_default(),
        format!(
            "parameter `{name}` ({path}): integer {digits} is out of range (integers may be at most {} in magnitude; write a decimal point for a real number)",
            u64::MAX
        ),
    ))
}

fn second_document(text: &str, file: &str) -> Diagnostic {
    let content = |l: &&str| !l.trim().is_empty() && !l.trim_start().starts_with('#');
    let indent = |l: &str| l.len() - l.trim_start_matches([' ', '\t']).len();
    let first = text.lines().find(content).map(indent).unwrap_or(0);
    if first > 0 {
        // The parser took the indented first line as a document of its own;
        // the trouble shows at the first line indented less.
        let line = text
            .lines()
            .enumerate()
            .skip_while(|(_, l)| !content(l))
            .skip(1)
            .find(|(_, l)| content(l) && indent(l) < first)
            .map_or(1, |(i, _)| i + 1);
        return diag(
            file,
            Pos { line, col: 1 },
            format!(
                "the first line is indented ({first} spaces) but this one is not: top-level keys (`clock`, `nodes`) start in column 1"
            ),
        );
    }
    // Never line 0: at worst the first line of content.
    let fallback = Pos {
        line: text.lines().position(|l| content(&l)).map_or(1, |i| i + 1),
        col: 1,
    };
    diag(
        file,
        SourceMap::second_document(text)
            .filter(|p| p.line > 0)
            .unwrap_or(fallback),
        "a second YAML document starts here; a graph file holds one document: remove the `---` and what follows, or merge it".into(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> Diagnostic {
        parse_yaml(text, "t.yaml").unwrap_err()
    }

    #[test]
    fn repeated_key_is_placed_at_the_repeat() {
        let d = err("a: 1\nb:\n  h: x\n  k: 2\n  h: y\n");
        assert_eq!((d.line, d.col), (5, 3), "{d}");
        assert!(d.message.contains("`h` is given twice"), "{d}");
        assert!(d.message.contains("first on line 3"), "{d}");
    }

    #[test]
    fn second_document_and_indented_first_line_are_placed() {
        let d = err("a: 1\n---\nb: 2\n");
        assert_eq!(d.line, 2, "{d}");
        let d = err("# c\n  a: 1\nb: 2\n");
        assert_eq!(d.line, 3, "{d}");
        assert!(d.message.contains("indented"), "{d}");
    }

    #[test]
    fn bom_is_accepted_and_huge_integers_are_range_errors() {
        assert!(parse_yaml("\u{FEFF}a: 1\n", "t.yaml").is_ok());
        let d = err("a:\n  radius: 99999999999999999999999999\n");
        assert_eq!(d.line, 2, "{d}");
        assert!(d.message.contains("parameter `radius`"), "{d}");
        assert!(d.message.contains("out of range"), "{d}");
    }
}
