//! How names and numbers the user wrote are shown back in messages.

use std::borrow::Cow;
use std::fmt::Write;

/// `s` with every character that would print invisibly or move the cursor
/// (controls, zero-width and direction marks, soft hyphen, BOM) written as
/// `\u{200b}`, the way Rust's `{:?}` does, so that `k\u{200b}ey` is not shown
/// as `key`.
pub fn esc(s: &str) -> Cow<'_, str> {
    if !s.chars().any(invisible) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if invisible(c) => {
                let _ = write!(out, "\\u{{{:x}}}", c as u32);
            }
            c => out.push(c),
        }
    }
    Cow::Owned(out)
}

fn invisible(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{AD}'
                | '\u{34F}'
                | '\u{61C}'
                | '\u{115F}'
                | '\u{1160}'
                | '\u{17B4}'
                | '\u{17B5}'
                | '\u{180B}'..='\u{180F}'
                | '\u{200B}'..='\u{200F}'
                | '\u{2028}'..='\u{202E}'
                | '\u{2060}'..='\u{206F}'
                | '\u{3164}'
                | '\u{FE00}'..='\u{FE0F}'
                | '\u{FEFF}'
                | '\u{FFA0}'
                | '\u{FFF0}'..='\u{FFF8}'
        )
}

/// A number as a reader wants it: plain between 1e-4 and 1e7 (`0.05`,
/// `1600`), else in shortest scientific form (`1e-300`, `4.1e13`), and
/// `inf` / `NaN` as such, never hundreds of digits.
pub fn num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 || !x.is_finite() || (1e-4..1e7).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// A count estimate: `4.10e13`, or `more than 1e308` when it overflowed.
pub fn count(x: f64) -> String {
    if x.is_finite() {
        if x < 1e6 {
            format!("{x:.0}")
        } else {
            format!("{x:.2e}")
        }
    } else {
        "more than 1e308".into()
    }
}

/// A 3-vector as `[x, y, z]` with [`num`] components.
pub fn vec3(v: [f64; 3]) -> String {
    format!("[{}, {}, {}]", num(v[0]), num(v[1]), num(v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invisible_characters_are_escaped_and_plain_names_kept() {
        assert_eq!(esc("key"), "key");
        assert_eq!(esc("k\u{200b}ey"), "k\\u{200b}ey");
        assert_eq!(esc("a\u{7}"), "a\\u{7}");
        assert_eq!(esc("größe"), "größe");
    }

    #[test]
    fn numbers_never_print_hundreds_of_digits() {
        assert_eq!(num(1e-300), "1e-300");
        assert_eq!(num(1e300), "1e300");
        assert_eq!(num(0.05), "0.05");
        assert_eq!(num(1600.0), "1600");
        assert_eq!(count(f64::INFINITY), "more than 1e308");
        assert_eq!(count(4.096e13), "4.10e13");
        assert_eq!(vec3([1e300, 0.0, -2.5]), "[1e300, 0, -2.5]");
    }
}
