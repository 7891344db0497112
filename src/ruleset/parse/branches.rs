//! Branch lines `EXPR -> OUTCOME [| OUTCOME ...]`: the probability, then the outcome in the
//! open block's terms (an each-rule's action, or a node, bond or support outcome).

use super::RuleError;
use super::ast::*;
use super::lex::Tok;
use super::parser::{Block, Parser};
use crate::ruleset::lattice::{
    SIDE_A, SIDE_EMPTY, SIDE_R, SIDE_W, SUPPORT_OUT_NAMES, support_out_code,
};

impl Parser {
    /// A branch line; `arrow` is the index of its `->`.
    pub(super) fn branch_line(&mut self, toks: &[Tok], arrow: usize) -> Result<(), RuleError> {
        let (text, col) = self.rejoin(&toks[..arrow], toks[arrow].col)?;
        let prob = self.expr(&text, col)?;
        let loc = self.loc(col);
        let rhs = &toks[arrow + 1..];
        if rhs.is_empty() {
            return Err(self.e(toks[arrow].col + 2, "outcome expected after '->'"));
        }
        match self.block {
            Block::Each(i) => {
                let (action, fluidize) = self.each_action(rhs)?;
                let b = EachBranch {
                    prob,
                    loc,
                    action,
                    fluidize,
                };
                self.pass_mut().eaches[i].branches.push(b);
            }
            Block::Case(_) | Block::Default => {
                let mut outcomes = Vec::new();
                for alt in rhs.split(|t| t.text == "|") {
                    let c = alt.first().map_or(toks[arrow].col + 2, |t| t.col);
                    if alt.is_empty() {
                        return Err(self.e(c, "empty outcome between '|'"));
                    }
                    outcomes.push((self.outcome(alt)?, self.loc(c)));
                }
                let b = Branch {
                    prob,
                    loc,
                    outcomes,
                };
                match self.block {
                    Block::Case(i) => self.pass_mut().cases[i].branches.push(b),
                    _ => {
                        if let Some((DefaultRule::Branches(v), _)) = &mut self.pass_mut().default {
                            v.push(b)
                        }
                    }
                }
            }
            Block::None => {
                return Err(self.e(
                    toks[0].col,
                    "branch line outside a case, each or default block",
                ));
            }
        }
        Ok(())
    }

    /// The action of an each-rule branch: keep, stop or turn DIR, and whether it fluidizes.
    fn each_action(&self, rhs: &[Tok]) -> Result<(EachAction, bool), RuleError> {
        let mut fluidize = false;
        let mut action = None;
        let mut i = 0;
        while i < rhs.len() {
            let t = &rhs[i];
            match t.text.as_str() {
                "fluidize" => fluidize = true,
                "keep" | "stop" | "turn" if action.is_some() => {
                    return Err(self.e(t.col, "one action per branch"));
                }
                "keep" => action = Some(EachAction::Keep),
                "stop" => action = Some(EachAction::Stop),
                "turn" => {
                    let d = rhs
                        .get(i + 1)
                        .ok_or_else(|| self.e(t.col, "`turn` needs a direction"))?;
                    action = Some(EachAction::Turn(self.dir(d)?));
                    i += 1;
                }
                o => {
                    return Err(self.e(
                        t.col,
                        format!("unknown action '{o}' (known: keep, stop, turn DIR, fluidize)"),
                    ));
                }
            }
            i += 1;
        }
        let a = action
            .ok_or_else(|| self.e(rhs[0].col, "an action (keep, stop, turn DIR) is needed"))?;
        Ok((a, fluidize))
    }

    /// One outcome (an alternative between `|`) of a case or default branch.
    fn outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        match self.file.family {
            FamilyKind::Support => self.support_outcome(alt),
            FamilyKind::Bond => self.bond_outcome(alt),
            _ => self.node_outcome(alt),
        }
    }

    /// `bulk`, `perched` or `loose`.
    fn support_outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        if alt.len() != 1 {
            return Err(self.e(
                alt.get(1).map_or(alt[0].col, |t| t.col),
                format!(
                    "a support outcome is one word: {}",
                    SUPPORT_OUT_NAMES.join(", ")
                ),
            ));
        }
        let o = alt[0].text.as_str();
        support_out_code(o).map(Outcome::Support).ok_or_else(|| {
            self.e(
                alt[0].col,
                format!(
                    "unknown support outcome '{o}' (known: {})",
                    SUPPORT_OUT_NAMES.join(", ")
                ),
            )
        })
    }

    /// Two sides X Y (or `same`), with `fluidize(X)` / `fluidize(Y)`.
    fn bond_outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        let mut sides = Vec::new();
        let (mut fx, mut fy) = (false, false);
        for t in alt {
            match t.text.as_str() {
                "fluidize(X)" => fx = true,
                "fluidize(Y)" => fy = true,
                "0" => sides.push((SIDE_EMPTY, t.col)),
                "A" => sides.push((SIDE_A, t.col)),
                "R" => sides.push((SIDE_R, t.col)),
                "W" => sides.push((SIDE_W, t.col)),
                "same" => sides.push((255, t.col)),
                o => {
                    return Err(self.e(
                        t.col,
                        format!("unknown bond outcome '{o}' (sides 0, A arriving mover, R rest, W wall; same; fluidize(X), fluidize(Y))"),
                    ));
                }
            }
        }
        if sides.len() == 1 && sides[0].0 == 255 {
            return Ok(Outcome::Bond {
                x: 255,
                y: 255,
                fx,
                fy,
            });
        }
        if sides.len() != 2 || sides.iter().any(|s| s.0 == 255) {
            return Err(self.e(
                alt[0].col,
                "a bond outcome names two sides, X then Y (or `same`)",
            ));
        }
        if sides[0].0 == SIDE_W {
            return Err(self.e(sides[0].1, "the wall is always on the Y side"));
        }
        Ok(Outcome::Bond {
            x: sides[0].0,
            y: sides[1].0,
            fx,
            fy,
        })
    }

    /// A state, `same`, `stop [DIRS]`, `derive elastic|inelastic` or `release DIR...`,
    /// with `fluidize`.
    fn node_outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        let mut fluidize = false;
        let toks: Vec<&Tok> = alt
            .iter()
            .filter(|t| {
                if t.text == "fluidize" {
                    fluidize = true;
                    false
                } else {
                    true
                }
            })
            .collect();
        let Some(head) = toks.first() else {
            return Ok(Outcome::Node {
                op: NodeOut::Same,
                fluidize,
            });
        };
        let op = match head.text.as_str() {
            "same" => {
                if let Some(t) = toks.get(1) {
                    return Err(self.e(t.col, format!("unexpected '{}' after `same`", t.text)));
                }
                NodeOut::Same
            }
            "stop" => {
                if toks.len() == 1 {
                    NodeOut::Stop(None)
                } else {
                    let mut m = 0u8;
                    for t in &toks[1..] {
                        m |= 1 << self.dir(t)?;
                    }
                    NodeOut::Stop(Some(m))
                }
            }
            "derive" => {
                let k = toks
                    .get(1)
                    .ok_or_else(|| self.e(head.col, "`derive` needs elastic or inelastic"))?;
                let kind = match k.text.as_str() {
                    "elastic" => DeriveKind::Elastic,
                    "inelastic" => DeriveKind::Inelastic,
                    o => {
                        return Err(self.e(
                            k.col,
                            format!("unknown derivation '{o}' (known: elastic, inelastic)"),
                        ));
                    }
                };
                if let Some(t) = toks.get(2) {
                    return Err(self.e(t.col, format!("unexpected '{}'", t.text)));
                }
                NodeOut::Derive(kind)
            }
            "release" => {
                if toks.len() < 2 {
                    return Err(self.e(head.col, "`release` needs a direction"));
                }
                let mut mask = 0u8;
                for d in &toks[1..] {
                    let dd = self.dir(d)?;
                    if mask & (1 << dd) != 0 {
                        return Err(self.e(d.col, format!("'{}' listed twice", d.text)));
                    }
                    mask |= 1 << dd;
                }
                NodeOut::Release(mask)
            }
            _ => {
                let mut v = 0u16;
                for t in &toks {
                    let s = t.text.as_str();
                    if s == "-" {
                        continue;
                    }
                    let slot = self.new_slot(
                        t,
                        s,
                        v,
                        || format!("unknown outcome token '{s}' (a state, same, stop [DIRS], derive elastic|inelastic, release DIR; fluidize)"),
                        || format!("'{s}' listed twice"),
                    )?;
                    v |= 1 << slot;
                }
                NodeOut::Literal(v)
            }
        };
        Ok(Outcome::Node { op, fluidize })
    }
}
