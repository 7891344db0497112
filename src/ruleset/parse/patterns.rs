//! `when` lines: the patterns of node families (slots, counts, context), of the bond family
//! (the two sides and their bulk flags) and of the support family (flag and lower classes).

use super::RuleError;
use super::ast::*;
use super::lex::Tok;
use super::parser::{Parser, parse_ctx_token};
use crate::ruleset::lattice::{
    ALL_BOND_KINDS, BULK_KINDS, PERCHED_KINDS, SIDE_EMPTY, SIDE_M, SIDE_R, SIDE_W, class_mask,
    class_words,
};

impl Parser {
    /// The pattern of a `when` line (`toks` after `when`, at column `when_col`).
    pub(super) fn pattern(&self, toks: &[Tok], when_col: usize) -> Result<Pattern, RuleError> {
        match self.file.family {
            FamilyKind::Bond => self.bond_pattern(toks, when_col).map(Pattern::Bond),
            FamilyKind::Support => self.support_pattern(toks).map(Pattern::Support),
            _ => self.node_pattern(toks).map(Pattern::Node),
        }
    }

    fn node_pattern(&self, toks: &[Tok]) -> Result<NodePattern, RuleError> {
        let mut p = NodePattern::default();
        let mut star = false;
        let mut mentioned = 0u16;
        for t in toks {
            let s = t.text.as_str();
            if t.quoted {
                return Err(self.e(t.col, "unexpected string in pattern"));
            }
            if s == "*" {
                star = true;
                continue;
            }
            if s == "-" {
                continue;
            }
            for (key, slot) in [("movers", 0), ("rest", 1)] {
                if let Some(rest) = s.strip_prefix(key) {
                    let (cmp, num) = if let Some(n) = rest.strip_prefix(">=") {
                        (Cmp::Ge, n)
                    } else if let Some(n) = rest.strip_prefix("<=") {
                        (Cmp::Le, n)
                    } else if let Some(n) = rest.strip_prefix('=') {
                        (Cmp::Eq, n)
                    } else {
                        return Err(
                            self.e(t.col, format!("expected {key}=N, {key}>=N or {key}<=N"))
                        );
                    };
                    let n: u32 = num.parse().ok().filter(|n| *n <= 7).ok_or_else(|| {
                        self.e(t.col, format!("'{num}' is not a count from 0 to 7"))
                    })?;
                    if slot == 0 {
                        p.movers = Some((cmp, n));
                    } else {
                        p.rest = Some((cmp, n));
                    }
                }
            }
            if s.starts_with("movers") || s.starts_with("rest") {
                continue;
            }
            let (mode, body) = match s.as_bytes().first() {
                Some(b'!') => (0u8, &s[1..]),
                Some(b'?') => (2u8, &s[1..]),
                _ => (1u8, s),
            };
            if let Some(c) = parse_ctx_token(body) {
                if !self.file.context.contains(&c) {
                    return Err(self.e(
                        t.col,
                        format!("context '{body}' is not declared by this family's `context` line"),
                    ));
                }
                if mode != 2 {
                    p.ctx_care |= 1 << c;
                    if mode == 1 {
                        p.ctx_val |= 1 << c;
                    }
                }
                continue;
            }
            let slot = self.new_slot(
                t,
                body,
                mentioned,
                || format!("unknown token '{s}' in pattern (movers N NE SE S SW NW, centre o, half-bond rest rN…rNW, prefixes ! and ?, *, movers=N, rest=N, context)"),
                || format!("slot '{body}' mentioned twice"),
            )?;
            mentioned |= 1 << slot;
            match mode {
                0 => p.care |= 1 << slot,
                1 => {
                    p.care |= 1 << slot;
                    p.val |= 1 << slot;
                }
                _ => {}
            }
        }
        if !star {
            p.care |= !mentioned & 0x1fff;
        }
        Ok(p)
    }

    fn bond_pattern(&self, toks: &[Tok], when_col: usize) -> Result<BondPattern, RuleError> {
        let mut sides = Vec::new();
        let mut p = BondPattern {
            x: 0,
            y: 0,
            kx: ALL_BOND_KINDS,
            ky: ALL_BOND_KINDS,
        };
        for t in toks {
            let s = t.text.as_str();
            let (neg, body) = s.strip_prefix('!').map_or((false, s), |b| (true, b));
            match body {
                "bulk(X)" | "bulk(Y)" | "perched(X)" | "perched(Y)" => {
                    let set = if body.starts_with("bulk") {
                        BULK_KINDS
                    } else {
                        PERCHED_KINDS
                    };
                    let allow = if neg { ALL_BOND_KINDS & !set } else { set };
                    if body.ends_with("(X)") {
                        p.kx &= allow;
                    } else {
                        p.ky &= allow;
                    }
                }
                _ if neg => {
                    return Err(self.e(
                        t.col,
                        format!(
                            "unknown condition '{s}' (known: bulk(X), bulk(Y), perched(X), perched(Y), with optional !)"
                        ),
                    ));
                }
                _ => {
                    let mut m = 0u8;
                    for part in body.split(',') {
                        m |= match part {
                            "0" => 1 << SIDE_EMPTY,
                            "M" => 1 << SIDE_M,
                            "R" => 1 << SIDE_R,
                            "W" => 1 << SIDE_W,
                            "*" => 0xf,
                            _ => {
                                return Err(self.e(
                                    t.col,
                                    format!("unknown bond side '{part}' (known: 0 empty, M mover, R rest, W wall, *)"),
                                ));
                            }
                        };
                    }
                    sides.push((m, t.col));
                }
            }
        }
        if sides.len() != 2 {
            return Err(self.e(
                when_col,
                format!(
                    "a bond pattern names two sides, X then Y (found {})",
                    sides.len()
                ),
            ));
        }
        if sides[0].0 == 1 << SIDE_W {
            return Err(self.e(sides[0].1, "the wall is always written on the Y side"));
        }
        p.x = sides[0].0 & !(1 << SIDE_W);
        p.y = sides[1].0;
        Ok(p)
    }

    fn support_pattern(&self, toks: &[Tok]) -> Result<SupportPattern, RuleError> {
        let mut p = SupportPattern::ANY;
        for t in toks {
            let s = t.text.as_str();
            match s {
                "undisturbed" => p.fluid = Some(false),
                "fluidized" => p.fluid = Some(true),
                _ => {
                    let Some((dir, classes)) = s.split_once('=') else {
                        return Err(self.e(t.col, format!("unknown token '{s}' (expected undisturbed, fluidized, SE=…, S=…, SW=…)")));
                    };
                    let mut m = 0u8;
                    for c in classes.split(',') {
                        m |= class_mask(c).ok_or_else(|| {
                            self.e(
                                t.col + dir.len() + 1,
                                format!("unknown class '{c}' (known: {})", class_words()),
                            )
                        })?;
                    }
                    match dir {
                        "SE" => p.se = m,
                        "S" => p.s = m,
                        "SW" => p.sw = m,
                        _ => {
                            return Err(self.e(
                                t.col,
                                format!("support looks at SE, S and SW only, not '{dir}'"),
                            ));
                        }
                    }
                }
            }
        }
        Ok(p)
    }
}
