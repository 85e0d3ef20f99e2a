//! Checks of a graph file's bytes before any YAML parser sees them: the
//! encoding, characters YAML refuses, the size and the nesting depth.
//!
//! They come first because they bound the parsers' work (libyaml takes
//! seconds to a minute to refuse 100,000 nested `[` or `{a: `, the cost
//! grows with the square of the depth) and because the parsers report these
//! problems without a line, or at line 1.

use super::Pos;

/// Deepest nesting of flow collections (`[`, `{`) a graph may use. The
/// shipped graphs use 4; serde_yaml itself refuses past 128.
pub const MAX_DEPTH: usize = 64;

/// Largest graph file, bytes (the shipped graphs are a few KiB).
pub const MAX_BYTES: usize = 4 << 20;

/// A problem found by the pre-scan, at a place in the file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScanError {
    /// Where (line 0: the whole file).
    pub pos: Pos,
    /// What is wrong.
    pub message: String,
}

/// The text of a graph file's bytes: UTF-8 without a leading byte-order mark.
pub fn decode(bytes: &[u8]) -> Result<&str, ScanError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| {
        let ok = &bytes[..e.valid_up_to()];
        // `ok` is valid UTF-8 by construction.
        let before = std::str::from_utf8(ok).unwrap_or_default();
        let bad = bytes[e.valid_up_to()];
        ScanError {
            pos: pos_after(before),
            message: format!("invalid UTF-8 (byte 0x{bad:02X}): a graph file must be UTF-8 text"),
        }
    })
}

/// The line and column just after `prefix` (columns count characters).
fn pos_after(prefix: &str) -> Pos {
    let line = prefix.matches('\n').count() + 1;
    let col = prefix.rsplit('\n').next().unwrap_or("").chars().count() + 1;
    Pos { line, col }
}

/// Refuses text YAML cannot hold or that would make the parsers' work
/// unbounded: too large a file, control characters, deep flow nesting.
pub fn check(text: &str) -> Result<(), ScanError> {
    if text.len() > MAX_BYTES {
        return Err(ScanError {
            pos: Pos::default(),
            message: format!(
                "the graph file is {:.1} MiB; a graph file may be at most {} MiB",
                text.len() as f64 / (1u64 << 20) as f64,
                MAX_BYTES >> 20
            ),
        });
    }
    check_compact_sequences(text)?;
    let mut depth = 0usize;
    let mut quote: Option<char> = None;
    let mut comment = false;
    let mut prev = '\n';
    let (mut line, mut col) = (1usize, 0usize);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        col += 1;
        let here = Pos { line, col };
        if c == '\n' {
            (line, col) = (line + 1, 0);
            comment = false;
            prev = c;
            continue;
        }
        if is_forbidden(c) {
            return Err(ScanError {
                pos: here,
                message: format!(
                    "control character {} is not allowed in YAML (only tabs, newlines and printable characters are)",
                    char_name(c)
                ),
            });
        }
        if comment {
            prev = c;
            continue;
        }
        match (quote, c) {
            (Some('"'), '\\') if chars.next_if(|&n| n != '\n').is_some() => {
                // An escape: the next character is not a closing quote.
                col += 1;
            }
            (Some('\''), '\'') if chars.peek() == Some(&'\'') => {
                chars.next();
                col += 1;
            }
            (Some(q), _) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '#') if prev.is_whitespace() => comment = true,
            (None, '"' | '\'') if starts_scalar(prev) => quote = Some(c),
            (None, '[' | '{') => {
                depth += 1;
                if depth > MAX_DEPTH {
                    return Err(ScanError {
                        pos: here,
                        message: format!(
                            "`{c}` opens a collection nested {depth} deep; a graph may nest at most {MAX_DEPTH} levels"
                        ),
                    });
                }
            }
            (None, ']' | '}') => depth = depth.saturating_sub(1),
            _ => {}
        }
        prev = c;
    }
    Ok(())
}

/// `- - - - x` nests a sequence per dash on one line: bound those too.
fn check_compact_sequences(text: &str) -> Result<(), ScanError> {
    for (i, line) in text.lines().enumerate() {
        let mut rest = line.trim_start_matches(' ');
        let mut depth = 0;
        while let Some(r) = rest.strip_prefix("- ").or_else(|| rest.strip_prefix("? ")) {
            depth += 1;
            if depth > MAX_DEPTH {
                return Err(ScanError {
                    pos: Pos {
                        line: i + 1,
                        col: line.chars().count() - rest.chars().count() + 1,
                    },
                    message: format!(
                        "`-` opens a list nested {depth} deep; a graph may nest at most {MAX_DEPTH} levels"
                    ),
                });
            }
            rest = r.trim_start_matches(' ');
        }
    }
    Ok(())
}

/// Whether a quote after `prev` starts a quoted scalar (in block context a
/// quote inside a plain scalar, as in `it's`, is an ordinary character).
fn starts_scalar(prev: char) -> bool {
    prev.is_whitespace() || matches!(prev, ':' | '-' | ',' | '[' | '{' | '?')
}

/// Characters YAML 1.2 does not allow in a stream (its `c-printable`
/// excludes C0 controls but tab, LF and CR; DEL; C1 controls but NEL; and
/// the surrogates and non-characters, which a Rust `char` cannot be).
fn is_forbidden(c: char) -> bool {
    matches!(c, '\u{0}'..='\u{8}' | '\u{B}' | '\u{C}' | '\u{E}'..='\u{1F}' | '\u{7F}')
        || (('\u{80}'..='\u{9F}').contains(&c) && c != '\u{85}')
        || matches!(c, '\u{FFFE}' | '\u{FFFF}')
}

/// `U+0007` style name of a character.
fn char_name(c: char) -> String {
    format!("U+{:04X}", c as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bom_is_dropped_and_bad_utf8_is_placed() {
        assert_eq!(decode(b"\xEF\xBB\xBFa: 1").unwrap(), "a: 1");
        let e = decode(b"a: 1\nbb: \xFF\n").unwrap_err();
        assert_eq!(e.pos, Pos { line: 2, col: 5 });
        assert!(e.message.contains("0xFF"), "{}", e.message);
    }

    #[test]
    fn control_characters_are_placed() {
        let e = check("a: 1\nb: x\u{7}\n").unwrap_err();
        assert_eq!(e.pos, Pos { line: 2, col: 5 });
        assert!(e.message.contains("U+0007"), "{}", e.message);
        assert!(check("a: \"tab\there\"\r\n").is_ok());
    }

    #[test]
    fn deep_nesting_is_refused_quickly_and_quotes_do_not_count() {
        let deep = "[".repeat(100_000);
        let e = check(&deep).unwrap_err();
        assert_eq!(
            e.pos,
            Pos {
                line: 1,
                col: MAX_DEPTH + 1
            }
        );
        assert!(check(&"{a: ".repeat(MAX_DEPTH)).is_ok());
        assert!(check(&"{a: ".repeat(MAX_DEPTH + 1)).is_err());
        let quoted = format!(
            "a: \"{}\"\nb: '{}'\n# {}\n",
            "[".repeat(200),
            "{".repeat(200),
            "[".repeat(200)
        );
        assert!(check(&quoted).is_ok());
        assert!(check("a: it's [1, [2]]\n").is_ok());
        let e = check(&format!("{}x", "- ".repeat(100_000))).unwrap_err();
        assert_eq!(
            e.pos,
            Pos {
                line: 1,
                col: 2 * MAX_DEPTH + 1
            }
        );
    }
}
