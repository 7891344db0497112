//! Parser for the `.rules` format (taught in `rules/README.md`). Every error carries the
//! file, line and column it is about; input size, line length and nesting are bounded, so a
//! hostile file gives an error, never a panic or a runaway.
//!
//! `parse_file` checks the bytes and cuts them into lines, `lex` tokenizes each line and the
//! `Parser` reads it: `parser` holds its state and dispatch, `directives` one method per
//! directive, `patterns` the `when` lines, `branches` the `EXPR -> OUTCOME` lines and `expr`
//! their probabilities. What it builds is the syntax tree of `ast`, re-exported here.

mod ast;
mod branches;
mod directives;
mod expr;
mod lex;
mod parser;
mod patterns;

pub use ast::*;
use std::fmt;

/// Largest rule file accepted, in bytes.
pub const MAX_FILE_BYTES: usize = 1 << 20;
/// Longest line accepted, in characters.
pub const MAX_LINE_CHARS: usize = 1000;
/// Deepest parenthesis nesting accepted in an expression.
pub const MAX_NESTING: usize = 32;

/// An error inside one line: (1-based column, message); the parser adds the line.
type PErr = (usize, String);

/// A located error in a rule file: `path:line:column: message`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuleError {
    pub path: String,
    pub line: usize,
    pub col: usize,
    pub msg: String,
    /// The offending source line (empty when not applicable).
    pub source_line: String,
}

impl fmt::Display for RuleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}: {}", self.path, self.line, self.col, self.msg)
    }
}

impl std::error::Error for RuleError {}

impl RuleError {
    /// An error with no source line to show (about a whole file, or bytes that are no text).
    pub fn new(path: impl Into<String>, line: usize, col: usize, msg: impl Into<String>) -> Self {
        RuleError {
            path: path.into(),
            line,
            col,
            msg: msg.into(),
            source_line: String::new(),
        }
    }

    /// The error for a file of `len` bytes, over `MAX_FILE_BYTES`.
    pub fn too_large(path: impl Into<String>, len: u64) -> Self {
        RuleError::new(
            path,
            1,
            1,
            format!("file is {len} bytes; rule files are limited to {MAX_FILE_BYTES} bytes"),
        )
    }

    /// The error with the offending line and a caret under the column.
    pub fn with_caret(&self) -> String {
        if self.source_line.is_empty() {
            return self.to_string();
        }
        let pad: String = self
            .source_line
            .chars()
            .take(self.col.saturating_sub(1))
            .map(|c| if c == '\t' { '\t' } else { ' ' })
            .collect();
        format!("{}\n    {}\n    {}^", self, self.source_line, pad)
    }
}

/// Parse a rule file from raw bytes. `path` is used in error messages.
pub fn parse_file(path: &str, bytes: &[u8]) -> Result<RuleFile, RuleError> {
    if bytes.len() > MAX_FILE_BYTES {
        return Err(RuleError::too_large(path, bytes.len() as u64));
    }
    let text = std::str::from_utf8(bytes).map_err(|e| not_utf8(path, bytes, e.valid_up_to()))?;
    let lines: Vec<String> = text.lines().map(|l| l.to_string()).collect();
    let mut p = parser::Parser::new(path, lines.clone());
    for (i, line) in lines.iter().enumerate() {
        p.line_no = i + 1;
        let at = |col, msg, source_line| RuleError {
            path: path.into(),
            line: i + 1,
            col,
            msg,
            source_line,
        };
        let n = line.chars().count();
        if n > MAX_LINE_CHARS {
            return Err(at(
                MAX_LINE_CHARS + 1,
                format!("line is {n} characters long; at most {MAX_LINE_CHARS} are allowed"),
                line.chars().take(120).collect(),
            ));
        }
        let toks = lex::tokenize(line).map_err(|(c, m)| at(c, m, line.clone()))?;
        if toks.is_empty() {
            continue;
        }
        p.line(&toks)?;
    }
    if !p.seen_family {
        return Err(RuleError::new(
            path,
            1,
            1,
            "empty rule file: expected `family NAME` as the first directive",
        ));
    }
    Ok(p.file)
}

/// The error for bytes that are not UTF-8 from offset `valid` on, at the line and column
/// where the valid text stops.
fn not_utf8(path: &str, bytes: &[u8], valid: usize) -> RuleError {
    let good = &bytes[..valid];
    let line = good.iter().filter(|b| **b == b'\n').count() + 1;
    let last = good.iter().rposition(|b| *b == b'\n').map_or(0, |p| p + 1);
    let col = String::from_utf8_lossy(&good[last..]).chars().count() + 1;
    RuleError::new(
        path,
        line,
        col,
        format!(
            "invalid UTF-8 (byte 0x{:02X}); rule files are UTF-8 text",
            bytes[valid]
        ),
    )
}
