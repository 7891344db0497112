//! The parser's state (the file being built, `let` names, the open block) and its dispatch of
//! a line to the method for its directive, with the token helpers those methods share.

use super::PErr;
use super::ast::*;
use super::expr::parse_expr;
use super::lex::Tok;
use super::{RuleError, RuleFile};
use crate::ruleset::lattice::{CTX_NAMES, dir_from_name};
use crate::ruleset::poly::Poly;
use std::collections::BTreeMap;

/// The block that branch lines (`EXPR -> OUTCOME`) and `when` lines belong to.
pub(super) enum Block {
    None,
    /// A case of the current pass, by index.
    Case(usize),
    /// An each-rule of the current pass, by index.
    Each(usize),
    /// The current pass's default.
    Default,
}

pub(super) struct Parser {
    pub(super) file: RuleFile,
    pub(super) lets: BTreeMap<String, Poly>,
    pub(super) block: Block,
    pub(super) seen_family: bool,
    pub(super) explicit_passes: bool,
    pub(super) line_no: usize,
}

impl Parser {
    pub(super) fn new(path: &str, lines: Vec<String>) -> Parser {
        Parser {
            file: RuleFile {
                path: path.to_string(),
                family: FamilyKind::Collision,
                family_loc: Loc { line: 1, col: 1 },
                symmetry: SymSpec::D6,
                context: vec![],
                invariants: vec![],
                persist: None,
                memory: None,
                passes: vec![],
                lines,
            },
            lets: BTreeMap::new(),
            block: Block::None,
            seen_family: false,
            explicit_passes: false,
            line_no: 0,
        }
    }

    /// Read one line's tokens (never empty).
    pub(super) fn line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let kw = first.text.as_str();
        if !self.seen_family && kw != "family" {
            return Err(self.e(
                first.col,
                format!("expected `family NAME` as the first directive, found '{kw}'"),
            ));
        }
        if let Some(arrow) = toks.iter().position(|t| t.text == "->") {
            return self.branch_line(toks, arrow);
        }
        match kw {
            "case" => return self.case_line(toks),
            "each" => return self.each_line(toks),
            "default" => return self.default_line(toks),
            "when" => return self.when_line(toks),
            "family" => self.family_line(toks)?,
            "symmetry" => self.symmetry_line(toks)?,
            "context" => self.context_line(toks)?,
            "invariants" => self.invariants_line(toks)?,
            "let" => self.let_line(toks)?,
            "persist" => self.persist_line(toks)?,
            "memory" => self.memory_line(toks)?,
            "pass" => self.pass_line(toks)?,
            other => {
                return Err(self.e(
                    first.col,
                    format!("unknown directive '{other}' (expected family, symmetry, context, invariants, let, persist, memory, pass, case, each, default, when, or a branch `EXPR -> OUTCOME`)"),
                ));
            }
        }
        // Every other directive closes the open case, each-rule or default.
        self.block = Block::None;
        Ok(())
    }

    pub(super) fn loc(&self, col: usize) -> Loc {
        Loc {
            line: self.line_no,
            col,
        }
    }

    /// An error at a column of the current line.
    pub(super) fn e(&self, col: usize, msg: impl Into<String>) -> RuleError {
        self.file.err(self.loc(col), msg)
    }

    /// A column-located result, located on the current line.
    pub(super) fn locate<T>(&self, r: Result<T, PErr>) -> Result<T, RuleError> {
        r.map_err(|(c, m)| self.e(c, m))
    }

    /// Evaluate an expression that starts at column `col`, with the `let` names so far.
    pub(super) fn expr(&self, text: &str, col: usize) -> Result<Poly, RuleError> {
        self.locate(parse_expr(text, col, &self.lets))
    }

    /// The pass being read: a file without `pass` lines has one, `main`.
    pub(super) fn pass_mut(&mut self) -> &mut Pass {
        if self.file.passes.is_empty() {
            let loc = self.file.family_loc;
            self.file.passes.push(Pass::new("main".into(), loc));
        }
        self.file.passes.last_mut().expect("a pass exists")
    }

    pub(super) fn check_sym_allowed(&self, s: SymSpec, col: usize) -> Result<(), RuleError> {
        let fam = self.file.family;
        let ok = match fam {
            FamilyKind::Bond => matches!(s, SymSpec::Swap | SymSpec::None),
            FamilyKind::Support => matches!(s, SymSpec::Mirror | SymSpec::None),
            _ => !matches!(s, SymSpec::Swap),
        };
        if !ok {
            let allowed = match fam {
                FamilyKind::Bond => "swap or none",
                FamilyKind::Support => "mirror or none",
                _ => "D6, mirror or none",
            };
            return Err(self.e(
                col,
                format!(
                    "symmetry not allowed in the {} family (allowed: {allowed})",
                    fam.name()
                ),
            ));
        }
        Ok(())
    }

    /// The directive's first argument; `missing` is the error when there is none.
    pub(super) fn arg<'t>(&self, toks: &'t [Tok], missing: &str) -> Result<&'t Tok, RuleError> {
        toks.get(1).ok_or_else(|| self.e(toks[0].col, missing))
    }

    /// The direction a token names.
    pub(super) fn dir(&self, t: &Tok) -> Result<usize, RuleError> {
        dir_from_name(&t.text)
            .ok_or_else(|| self.e(t.col, format!("unknown direction '{}'", t.text)))
    }

    /// The slot word `w` (of token `t`) names, which must not be in `seen` yet: else the
    /// error `unknown` or `repeated`.
    pub(super) fn new_slot(
        &self,
        t: &Tok,
        w: &str,
        seen: u16,
        unknown: impl FnOnce() -> String,
        repeated: impl FnOnce() -> String,
    ) -> Result<usize, RuleError> {
        let Some(slot) = parse_slot(w) else {
            return Err(self.e(t.col, unknown()));
        };
        if seen & (1 << slot) != 0 {
            return Err(self.e(t.col, repeated()));
        }
        Ok(slot)
    }

    /// An error unless the line ends before token `n`.
    pub(super) fn expect_end(&self, toks: &[Tok], n: usize) -> Result<(), RuleError> {
        if let Some(t) = toks.get(n) {
            return Err(self.e(t.col, format!("unexpected '{}'", t.text)));
        }
        Ok(())
    }

    /// Re-join tokens into expression text (tokens never contain spaces, so column offsets
    /// are recovered from the first token).
    pub(super) fn rejoin(
        &self,
        toks: &[Tok],
        fallback_col: usize,
    ) -> Result<(String, usize), RuleError> {
        if toks.is_empty() {
            return Err(self.e(fallback_col, "expression expected"));
        }
        let start = toks[0].col;
        let mut s = String::new();
        for t in toks {
            if t.quoted || t.text == "|" || t.text == "->" {
                return Err(self.e(t.col, format!("unexpected '{}' in expression", t.text)));
            }
            while start + s.chars().count() < t.col {
                s.push(' ');
            }
            s.push_str(&t.text);
        }
        Ok((s, start))
    }
}

pub(super) fn parse_sym(s: &str) -> Option<SymSpec> {
    match s {
        "D6" | "d6" => Some(SymSpec::D6),
        "mirror" => Some(SymSpec::Mirror),
        "swap" => Some(SymSpec::Swap),
        "none" => Some(SymSpec::None),
        _ => None,
    }
}

pub(super) fn parse_inv(t: &Tok) -> Result<Inv, PErr> {
    match t.text.as_str() {
        "mass" => Ok(Inv::Mass),
        "momentum" => Ok(Inv::Momentum),
        "energy" => Ok(Inv::Energy),
        o => Err((
            t.col,
            format!("unknown invariant '{o}' (known: mass, momentum, energy)"),
        )),
    }
}

pub(super) fn parse_ctx_token(s: &str) -> Option<u8> {
    CTX_NAMES.iter().position(|n| *n == s).map(|i| i as u8)
}

/// A direction list `N,NE,…` (or `*`, all six) as a bit set.
pub(super) fn parse_dirs(t: &Tok) -> Result<u8, PErr> {
    if t.text == "*" {
        return Ok(0x3f);
    }
    let mut m = 0u8;
    for part in t.text.split(',') {
        let d = dir_from_name(part).ok_or((
            t.col,
            format!("unknown direction '{part}' (known: N NE SE S SW NW, or c0..c5)"),
        ))?;
        m |= 1 << d;
    }
    Ok(m)
}

/// The node slot a word names (bits as in `NodePattern`): a mover `N`…`NW` (0..5), the
/// centre `o` (6) or a rest on a half-bond `rN`…`rNW` (7..12).
pub(super) fn parse_slot(s: &str) -> Option<usize> {
    if s == "o" {
        Some(6)
    } else if let Some(d) = s.strip_prefix('r').and_then(dir_from_name) {
        Some(7 + d)
    } else {
        dir_from_name(s)
    }
}
