//! One method per directive: the file-level ones (`family`, `symmetry`, `context`,
//! `invariants`, `let`, `persist`, `memory`, `pass`) and the block headers (`case`, `each`,
//! `default`, `when`). `Parser::line` dispatches to them.

use super::RuleError;
use super::ast::*;
use super::lex::Tok;
use super::parser::{Block, Parser, parse_ctx_token, parse_dirs, parse_inv, parse_sym};
use crate::ruleset::lattice::{CTX_NAMES, SUPPORT_OUT_NAMES, support_out_code};
use crate::ruleset::poly::PARAM_NAMES;
use crate::ruleset::tables::{MEMORY_CONTACTS, MEMORY_FLUID, MEMORY_INPUTS};

impl Parser {
    /// `family NAME`: also sets the family's default symmetry and invariants.
    pub(super) fn family_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        if self.seen_family {
            return Err(self.e(first.col, "`family` given twice"));
        }
        let name = self.arg(toks, "`family` needs a name")?;
        let f = FamilyKind::from_name(&name.text).ok_or_else(|| {
            self.e(
                name.col,
                format!(
                    "unknown family '{}' (known: collision, friction, gravity, bond, support)",
                    name.text
                ),
            )
        })?;
        self.expect_end(toks, 2)?;
        self.file.family = f;
        self.file.family_loc = self.loc(first.col);
        self.file.symmetry = match f {
            FamilyKind::Collision | FamilyKind::Friction => SymSpec::D6,
            FamilyKind::Gravity | FamilyKind::Support => SymSpec::Mirror,
            FamilyKind::Bond => SymSpec::Swap,
        };
        self.file.invariants = match f {
            FamilyKind::Collision | FamilyKind::Bond => {
                vec![Inv::Mass, Inv::Momentum, Inv::Energy]
            }
            FamilyKind::Friction | FamilyKind::Gravity => vec![Inv::Mass],
            FamilyKind::Support => vec![],
        };
        self.seen_family = true;
        Ok(())
    }

    /// `symmetry D6|mirror|swap|none`.
    pub(super) fn symmetry_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let t = self.arg(toks, "`symmetry` needs D6, mirror, swap or none")?;
        let s = parse_sym(&t.text).ok_or_else(|| {
            self.e(
                t.col,
                format!(
                    "unknown symmetry '{}' (known: D6, mirror, swap, none)",
                    t.text
                ),
            )
        })?;
        self.check_sym_allowed(s, t.col)?;
        self.expect_end(toks, 2)?;
        self.file.symmetry = s;
        Ok(())
    }

    /// `context NAME...`: the context bits a node family reads, kept sorted.
    pub(super) fn context_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        if !self.file.family.is_node() {
            return Err(self.e(
                toks[0].col,
                "`context` applies to node families (collision, friction, gravity) only",
            ));
        }
        let mut ctx = Vec::new();
        for t in &toks[1..] {
            let c = parse_ctx_token(&t.text).ok_or_else(|| {
                self.e(
                    t.col,
                    format!(
                        "unknown context '{}' (known: {})",
                        t.text,
                        CTX_NAMES.join(", ")
                    ),
                )
            })?;
            if ctx.contains(&c) {
                return Err(self.e(t.col, format!("context '{}' listed twice", t.text)));
            }
            ctx.push(c);
        }
        ctx.sort();
        self.file.context = ctx;
        Ok(())
    }

    /// `invariants INV...`.
    pub(super) fn invariants_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let mut v = Vec::new();
        for t in &toks[1..] {
            v.push(self.locate(parse_inv(t))?);
        }
        self.file.invariants = v;
        Ok(())
    }

    /// `let NAME = EXPRESSION`.
    pub(super) fn let_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let name = self.arg(toks, "`let` needs NAME = EXPRESSION")?;
        let ok = name
            .text
            .chars()
            .next()
            .is_some_and(|c| c.is_alphabetic() || c == '_')
            && name.text.chars().all(|c| c.is_alphanumeric() || c == '_');
        if !ok {
            return Err(self.e(name.col, format!("'{}' is not a valid name", name.text)));
        }
        if PARAM_NAMES.contains(&name.text.as_str()) {
            return Err(self.e(
                name.col,
                format!("'{}' is a parameter and cannot be redefined", name.text),
            ));
        }
        if toks.get(2).map(|t| t.text.as_str()) != Some("=") {
            return Err(self.e(
                toks.get(2).map_or(name.col + name.text.len(), |t| t.col),
                "expected '=' after the name",
            ));
        }
        let (text, col) = self.rejoin(&toks[3..], toks[2].col + 1)?;
        let p = self.expr(&text, col)?;
        self.lets.insert(name.text.clone(), p);
        Ok(())
    }

    /// `persist EXPRESSION` (support family).
    pub(super) fn persist_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        if self.file.family != FamilyKind::Support {
            return Err(self.e(first.col, "`persist` belongs to the support family"));
        }
        let (text, col) = self.rejoin(&toks[1..], first.col + "persist".len())?;
        let p = self.expr(&text, col)?;
        self.file.persist = Some((p, text, self.loc(col)));
        Ok(())
    }

    /// `memory [inputs|contacts]` (support family).
    pub(super) fn memory_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        if self.file.family != FamilyKind::Support {
            return Err(self.e(first.col, "`memory` belongs to the support family"));
        }
        if let Some((_, l)) = self.file.memory {
            return Err(self.e(
                first.col,
                format!("`memory` declared twice (first on line {})", l.line),
            ));
        }
        let mode = match toks.get(1) {
            None => MEMORY_FLUID,
            Some(t) if t.text == "inputs" => MEMORY_INPUTS,
            Some(t) if t.text == "contacts" => MEMORY_CONTACTS,
            Some(t) => {
                return Err(self.e(
                    t.col,
                    format!(
                        "unknown memory mode '{}' (expected `memory`, `memory inputs` or `memory contacts`)",
                        t.text
                    ),
                ));
            }
        };
        self.expect_end(toks, 2)?;
        self.file.memory = Some((mode, self.loc(first.col)));
        Ok(())
    }

    /// `pass NAME`: starts a pass; passes come before any case, each-rule or default.
    pub(super) fn pass_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let name = self.arg(toks, "`pass` needs a name")?;
        self.expect_end(toks, 2)?;
        if !self.explicit_passes && !self.file.passes.is_empty() {
            return Err(self.e(
                first.col,
                "`pass` must come before any case, each or default",
            ));
        }
        if self.file.passes.iter().any(|p| p.name == name.text) {
            return Err(self.e(name.col, format!("pass '{}' defined twice", name.text)));
        }
        self.explicit_passes = true;
        let loc = self.loc(first.col);
        self.file.passes.push(Pass::new(name.text.clone(), loc));
        Ok(())
    }

    /// `case NAME ["description"] [symmetry S] [keeps INV...]`: opens a case block.
    pub(super) fn case_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let name = self.arg(toks, "`case` needs a name")?;
        if name.quoted
            || !name
                .text
                .chars()
                .all(|c| c.is_alphanumeric() || c == '_' || c == '.')
        {
            return Err(self.e(
                name.col,
                format!(
                    "'{}' is not a valid case name (letters, digits, _ and .)",
                    name.text
                ),
            ));
        }
        if self
            .file
            .passes
            .iter()
            .flat_map(|p| &p.cases)
            .any(|c| c.name == name.text)
        {
            return Err(self.e(name.col, format!("case '{}' defined twice", name.text)));
        }
        let mut case = Case {
            name: name.text.clone(),
            desc: String::new(),
            loc: self.loc(first.col),
            symmetry: None,
            keeps: None,
            pattern: None,
            branches: vec![],
        };
        let mut i = 2;
        while i < toks.len() {
            let t = &toks[i];
            if t.quoted {
                case.desc = t.text.clone();
                i += 1;
            } else if t.text == "symmetry" {
                let s = toks
                    .get(i + 1)
                    .ok_or_else(|| self.e(t.col, "`symmetry` needs a value"))?;
                let sym = parse_sym(&s.text)
                    .ok_or_else(|| self.e(s.col, format!("unknown symmetry '{}'", s.text)))?;
                self.check_sym_allowed(sym, s.col)?;
                case.symmetry = Some(sym);
                i += 2;
            } else if t.text == "keeps" {
                let mut v = Vec::new();
                i += 1;
                while i < toks.len() && !toks[i].quoted && toks[i].text != "symmetry" {
                    v.push(self.locate(parse_inv(&toks[i]))?);
                    i += 1;
                }
                case.keeps = Some(v);
            } else {
                return Err(self.e(t.col, format!("unexpected '{}' in case header (expected \"description\", symmetry S, keeps INV...)", t.text)));
            }
        }
        let p = self.pass_mut();
        p.cases.push(case);
        self.block = Block::Case(self.pass_mut().cases.len() - 1);
        Ok(())
    }

    /// `each DIRS ["description"]`: opens an each-rule block (node families).
    pub(super) fn each_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        if !self.file.family.is_node() {
            return Err(self.e(first.col, "`each` applies to node families only"));
        }
        let dirs = self.arg(
            toks,
            "`each` needs directions, e.g. `each N,NE` or `each *`",
        )?;
        let m = self.locate(parse_dirs(dirs))?;
        let mut desc = String::new();
        for t in &toks[2..] {
            if t.quoted && desc.is_empty() {
                desc = t.text.clone();
            } else {
                return Err(self.e(t.col, format!("unexpected '{}' after `each`", t.text)));
            }
        }
        let loc = self.loc(first.col);
        let p = self.pass_mut();
        p.eaches.push(Each {
            dirs: m,
            desc,
            loc,
            branches: vec![],
        });
        self.block = Block::Each(self.pass_mut().eaches.len() - 1);
        Ok(())
    }

    /// `default [same|each|loose|bulk|perched]`: a bare `default` opens a block of branches.
    pub(super) fn default_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let loc = self.loc(first.col);
        if self.pass_mut().default.is_some() {
            return Err(self.e(first.col, "this pass already has a default"));
        }
        let support = self.file.family == FamilyKind::Support;
        let rule = match toks.get(1).map(|t| t.text.as_str()) {
            None => DefaultRule::Branches(vec![]),
            Some("same") if !support => DefaultRule::Same,
            Some("each") if self.file.family.is_node() => DefaultRule::Each,
            Some(o) => match support_out_code(o).filter(|_| support) {
                Some(code) => DefaultRule::Support(code),
                None => {
                    let allowed = if support {
                        SUPPORT_OUT_NAMES.join(", ")
                    } else if self.file.family.is_node() {
                        "same, each".to_string()
                    } else {
                        "same".to_string()
                    };
                    return Err(self.e(
                        toks[1].col,
                        format!("unknown default '{o}' (known: {allowed}, or branch lines below)"),
                    ));
                }
            },
        };
        self.expect_end(toks, if toks.len() > 1 { 2 } else { 1 })?;
        let is_branches = matches!(rule, DefaultRule::Branches(_));
        self.pass_mut().default = Some((rule, loc));
        self.block = if is_branches {
            Block::Default
        } else {
            Block::None
        };
        Ok(())
    }

    /// `when PATTERN`: the pattern of the open case.
    pub(super) fn when_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let Block::Case(i) = self.block else {
            return Err(self.e(first.col, "`when` outside a case"));
        };
        let pat = self.pattern(&toks[1..], first.col)?;
        let loc = self.loc(first.col);
        let case = &mut self.pass_mut().cases[i];
        if case.pattern.is_some() {
            return Err(self.file.err(loc, "this case already has a `when` line"));
        }
        case.pattern = Some((pat, loc));
        Ok(())
    }
}
