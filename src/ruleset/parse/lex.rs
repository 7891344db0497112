//! The tokenizer: one line into words, quoted strings, `|` and `->`, with the column of each
//! (a `#` starts a comment). Words never hold white space, so the parser can re-join them.

use super::PErr;

/// A token of a line; `col` is the 1-based column of its first character (of the opening
/// quote for a string, whose `text` is the content).
#[derive(Debug, Clone)]
pub(super) struct Tok {
    pub(super) text: String,
    pub(super) col: usize,
    pub(super) quoted: bool,
}

/// Split a line into tokens.
pub(super) fn tokenize(line: &str) -> Result<Vec<Tok>, PErr> {
    let chars: Vec<char> = line.chars().collect();
    let arrow_at = |i: usize| chars[i] == '-' && chars.get(i + 1) == Some(&'>');
    let mut toks = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '#' {
            break;
        }
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        let (text, quoted) = if c == '"' {
            i += 1;
            let mut s = String::new();
            while i < chars.len() && chars[i] != '"' {
                s.push(chars[i]);
                i += 1;
            }
            if i >= chars.len() {
                return Err((start + 1, "unterminated string (missing closing \")".into()));
            }
            i += 1;
            (s, true)
        } else if c == '|' || arrow_at(i) {
            let p = if c == '|' { "|" } else { "->" };
            i += p.len();
            (p.to_string(), false)
        } else if c.is_control() {
            return Err((
                i + 1,
                format!("unexpected control character U+{:04X}", c as u32),
            ));
        } else {
            let mut s = String::new();
            while i < chars.len() {
                let c = chars[i];
                if c.is_whitespace() || c == '#' || c == '"' || c == '|' || arrow_at(i) {
                    break;
                }
                s.push(c);
                i += 1;
            }
            (s, false)
        };
        toks.push(Tok {
            text,
            col: start + 1,
            quoted,
        });
    }
    Ok(toks)
}
