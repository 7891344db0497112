//! A pass prepared for expansion (its cases' images under their symmetries, its each-rules,
//! its default) and the distribution it gives an input: the one claim of its matching
//! images, which must agree, else the each-rules or the default.

use super::each::{EachTable, each_dist, expand_eaches};
use super::principles::{derive_elastic, derive_inelastic, release_each};
use super::symmetry::{sym_group, sym_name, sym_outcome, sym_pattern};
use super::{Dist, FamilyCtx, XCase, describe::describe_input};
use crate::ruleset::lattice::*;
use crate::ruleset::parse::*;
use crate::ruleset::poly::Poly;

/// A pass ready for expansion.
pub(super) struct PassX {
    xcases: Vec<XCase>,
    eaches: Option<EachTable>,
    default: Option<XCase>,
    /// The each-rules are the default (`default each`, or no default beside each-rules).
    default_each: bool,
    default_loc: Loc,
}

/// Check a pass's cases, each-rules and default and expand them.
pub(super) fn prepare_pass(fc: &FamilyCtx, pass: &Pass) -> Result<PassX, RuleError> {
    let mut xcases = Vec::new();
    for (ci, c) in pass.cases.iter().enumerate() {
        xcases.extend(case_images(fc, ci, c)?);
    }
    let eaches = if pass.eaches.is_empty() {
        None
    } else {
        Some(expand_eaches(fc, pass)?)
    };
    let (default, default_each, default_loc) = match &pass.default {
        None => (None, eaches.is_some(), pass.loc),
        Some((rule, loc)) => {
            let (default, default_each) = default_case(fc, rule, *loc, eaches.is_some())?;
            if eaches.is_some() && !default_each {
                return Err(fc.err(*loc, "a pass with each-rules uses them as its default; remove this default or write `default each`"));
            }
            (default, default_each, *loc)
        }
    };
    Ok(PassX {
        xcases,
        eaches,
        default,
        default_each,
        default_loc,
    })
}

/// The branches of a block, each outcome mapped by `image`.
fn image_branches(
    branches: &[Branch],
    image: impl Fn(&Outcome) -> Outcome,
) -> Vec<(Poly, Vec<Outcome>, Loc)> {
    branches
        .iter()
        .map(|b| {
            let outs = b.outcomes.iter().map(|(o, _)| image(o)).collect();
            (b.prob.clone(), outs, b.loc)
        })
        .collect()
}

/// Check case number `ci` and give its images under its symmetry.
fn case_images(fc: &FamilyCtx, ci: usize, c: &Case) -> Result<Vec<XCase>, RuleError> {
    let f = fc.file;
    let Some((pat, _)) = &c.pattern else {
        return Err(fc.err(c.loc, format!("case '{}' has no `when` line", c.name)));
    };
    if c.branches.is_empty() {
        return Err(fc.err(
            c.loc,
            format!("case '{}' has no branches (`EXPR -> OUTCOME`)", c.name),
        ));
    }
    let probs = c.branches.iter().map(|b| (&b.prob, b.loc));
    fc.check_branch_sum(probs, c.loc, &format!("case '{}'", c.name))?;
    let sym = c.symmetry.unwrap_or(f.symmetry);
    if let Pattern::Node(n) = pat
        && n.ctx_care != 0
        && sym == SymSpec::D6
    {
        return Err(fc.err(c.loc, format!("case '{}' depends on the context (gravity's direction) and cannot be rotated: give it `symmetry mirror` or `symmetry none`", c.name)));
    }
    Ok(sym_group(sym)
        .into_iter()
        .map(|g| XCase {
            case: ci,
            sym: g,
            pat: sym_pattern(fc.kind, g, pat),
            branches: image_branches(&c.branches, |o| sym_outcome(fc.kind, g, o)),
            keeps: c.keeps.clone().unwrap_or_else(|| f.invariants.clone()),
            loc: c.loc,
            name: c.name.clone(),
        })
        .collect())
}

/// The default of a pass declared at `loc`: its case (none for `default each`) and whether
/// the each-rules are the default.
fn default_case(
    fc: &FamilyCtx,
    rule: &DefaultRule,
    loc: Loc,
    has_eaches: bool,
) -> Result<(Option<XCase>, bool), RuleError> {
    let mk = |branches| XCase {
        case: usize::MAX,
        sym: Sym::ID,
        pat: Pattern::any(fc.kind),
        branches,
        keeps: fc.file.invariants.clone(),
        loc,
        name: "default".into(),
    };
    let certain = |o: Outcome| Ok((Some(mk(vec![(Poly::one(), vec![o], loc)])), false));
    match rule {
        DefaultRule::Same if fc.kind == FamilyKind::Bond => certain(Outcome::Bond {
            x: 255,
            y: 255,
            fx: false,
            fy: false,
        }),
        DefaultRule::Same => certain(Outcome::Node {
            op: NodeOut::Same,
            fluidize: false,
        }),
        DefaultRule::Support(b) => certain(Outcome::Support(*b)),
        DefaultRule::Each => {
            if !has_eaches {
                return Err(fc.err(loc, "`default each` but this pass has no each-rules"));
            }
            Ok((None, true))
        }
        DefaultRule::Branches(bs) => {
            if bs.is_empty() {
                return Err(fc.err(
                    loc,
                    "`default` without branches (write `default same` or branch lines below it)",
                ));
            }
            fc.check_branch_sum(bs.iter().map(|b| (&b.prob, b.loc)), loc, "the default")?;
            Ok((Some(mk(image_branches(bs, Outcome::clone))), false))
        }
    }
}

/// Does a pattern match an input? `input` is the node state slots, the bond index or the
/// support index; `ctx` the full context value.
fn matches(p: &Pattern, input: usize, ctx: u8) -> bool {
    match p {
        Pattern::Node(n) => {
            let s = NodeState::from_index(input);
            let slots = slots_of(s);
            slots & n.care == n.val
                && ctx & n.ctx_care == n.ctx_val
                && n.movers.is_none_or(|(c, k)| c.test(s.kinetic(), k))
                && n.rest.is_none_or(|(c, k)| c.test(s.rest(), k))
        }
        Pattern::Bond(b) => {
            let (x, y, kx, ky) = bond_from_index(input);
            b.x & (1 << x) != 0
                && b.y & (1 << y) != 0
                && b.kx & (1 << kx) != 0
                && b.ky & (1 << ky) != 0
        }
        Pattern::Support(sp) => {
            let Some((fluid, se, s, sw)) = support_from_index(input) else {
                return false;
            };
            sp.fluid.is_none_or(|f| f == fluid)
                && sp.se & (1 << se) != 0
                && sp.s & (1 << s) != 0
                && sp.sw & (1 << sw) != 0
        }
    }
}

/// The distribution a pass gives an input, and the case (name, line) that decided it.
pub(super) fn pass_dist(
    fc: &FamilyCtx,
    pass: &Pass,
    px: &PassX,
    input: usize,
    ctx: u8,
) -> Result<(Dist, (String, usize)), RuleError> {
    let mut found: Option<(Dist, &XCase)> = None;
    for xc in &px.xcases {
        if !matches(&xc.pat, input, ctx) {
            continue;
        }
        let d = fc.case_dist(xc, input, ctx)?;
        match &found {
            None => found = Some((d, xc)),
            Some((d0, x0)) => {
                if *d0 != d {
                    return Err(fc.err(xc.loc, conflict(fc, x0, xc, input, ctx)));
                }
            }
        }
    }
    if let Some((d, xc)) = found {
        return Ok((d, (xc.name.clone(), xc.loc.line)));
    }
    if px.default_each {
        let t = px.eaches.as_ref().expect("each table");
        let d = each_dist(fc, t, input, &fc.file.invariants, px.default_loc)?;
        return Ok((d, ("each".into(), px.default_loc.line)));
    }
    if let Some(xc) = &px.default {
        let d = fc.case_dist(xc, input, ctx)?;
        return Ok((d, ("default".into(), xc.loc.line)));
    }
    Err(fc.err(
        pass.loc,
        format!(
            "input {} is claimed by no case and pass '{}' declares no default",
            describe_input(fc.kind, input, ctx, &fc.file.context),
            pass.name
        ),
    ))
}

/// The message for two images `x0`, `xc` that give an input different outcomes.
fn conflict(fc: &FamilyCtx, x0: &XCase, xc: &XCase, input: usize, ctx: u8) -> String {
    let shown = describe_input(fc.kind, input, ctx, &fc.file.context);
    if x0.case == xc.case {
        format!(
            "case '{}' is not invariant under its symmetry: its images ({} and {}) give input {} different outcomes; restrict the pattern or use a smaller symmetry",
            xc.name,
            sym_name(fc.kind, x0.sym),
            sym_name(fc.kind, xc.sym),
            shown
        )
    } else {
        format!(
            "case '{}' ({}) claims input {} that case '{}' (line {}, {}) already claims with other outcomes",
            xc.name,
            sym_name(fc.kind, xc.sym),
            shown,
            x0.name,
            x0.loc.line,
            sym_name(fc.kind, x0.sym)
        )
    }
}

impl FamilyCtx<'_> {
    /// The distribution a case image gives for an input.
    fn case_dist(&self, xc: &XCase, input: usize, ctx: u8) -> Result<Dist, RuleError> {
        let mut dist = Dist::new();
        for (prob, outs, bloc) in &xc.branches {
            let mut codes: Vec<u32> = Vec::new();
            for o in outs {
                for c in self.outcome_states(xc, o, input, *bloc)? {
                    if !codes.contains(&c) {
                        codes.push(c);
                    }
                }
            }
            let share = self.share(prob, codes.len(), *bloc)?;
            for c in codes {
                self.check_invariants(xc, input, ctx, c, prob, *bloc)?;
                self.add_to(&mut dist, c, &share, *bloc)?;
            }
        }
        Ok(dist)
    }

    /// All outcome codes an outcome spec gives for one input.
    fn outcome_states(
        &self,
        xc: &XCase,
        o: &Outcome,
        input: usize,
        loc: Loc,
    ) -> Result<Vec<u32>, RuleError> {
        match o {
            Outcome::Support(b) => Ok(vec![*b as u32]),
            Outcome::Bond { x, y, fx, fy } => {
                let (ix, iy, _, _) = bond_from_index(input);
                let (ox, oy) = if *x == 255 {
                    let keep = |s: u8, side: &str| -> Result<u8, RuleError> {
                        if s == SIDE_M {
                            Err(self.err(
                                loc,
                                format!(
                                    "`same` keeps no mover: the {side} side holds one (input {})",
                                    describe_input(self.kind, input, 0, &[])
                                ),
                            ))
                        } else {
                            Ok(s)
                        }
                    };
                    (keep(ix, "X")?, keep(iy, "Y")?)
                } else {
                    (*x, *y)
                };
                Ok(vec![bond_out(ox, oy, *fx, *fy)])
            }
            Outcome::Node { op, fluidize } => {
                let s = NodeState::from_index(input);
                let states = match op {
                    NodeOut::Same => vec![s],
                    NodeOut::Literal(v) => {
                        let care = match &xc.pat {
                            Pattern::Node(n) => n.care,
                            _ => 0x1fff,
                        };
                        vec![state_of_slots((slots_of(s) & !care) | v)]
                    }
                    NodeOut::Stop(m) => self.place_stopped(s, m.unwrap_or(MOVERS), s, loc)?,
                    NodeOut::Derive(DeriveKind::Elastic) => derive_elastic(s),
                    NodeOut::Derive(DeriveKind::Inelastic) => derive_inelastic(s),
                    NodeOut::Release(m) => release_each(self.kind, s, *m),
                };
                Ok(states.into_iter().map(|st| st.encode(*fluidize)).collect())
            }
        }
    }
}
