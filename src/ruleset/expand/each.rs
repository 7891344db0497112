//! Each-rules (`each DIRS`): every listed mover keeps going, stops or turns on its own, and
//! the node's distribution is the product over its movers, the stopped ones placed by the
//! placement rule.

use super::{Dist, FamilyCtx, XCase, output_valid};
use crate::ruleset::lattice::{DIR_NAMES, NodeState, Sym};
use crate::ruleset::parse::*;
use crate::ruleset::poly::Poly;

/// Expanded each-rule: for each direction, its branches.
pub(super) type EachTable = [Option<(Vec<(Poly, EachAction, bool)>, Loc)>; 6];

/// Check a pass's each-rules and give every direction its branches, under the file's
/// symmetry; two rules that give a direction different branches conflict.
pub(super) fn expand_eaches(fc: &FamilyCtx, pass: &Pass) -> Result<EachTable, RuleError> {
    let mut t: EachTable = Default::default();
    for e in &pass.eaches {
        if e.branches.is_empty() {
            return Err(fc.err(e.loc, "`each` rule without branches"));
        }
        let probs = e.branches.iter().map(|b| (&b.prob, b.loc));
        fc.check_branch_sum(probs, e.loc, "this each-rule")?;
        for g in super::symmetry::sym_group(fc.file.symmetry) {
            for d in 0..6 {
                if e.dirs & (1 << d) == 0 {
                    continue;
                }
                let gd = g.dir(d);
                let mut br: Vec<(Poly, EachAction, bool)> = e
                    .branches
                    .iter()
                    .map(|b| {
                        let a = match b.action {
                            EachAction::Turn(x) => EachAction::Turn(g.dir(x)),
                            a => a,
                        };
                        (b.prob.clone(), a, b.fluidize)
                    })
                    .collect();
                br.sort_by(|a, b| format!("{:?}", a).cmp(&format!("{:?}", b)));
                match &t[gd] {
                    Some((old, l)) if *old != br => {
                        return Err(fc.err(
                            e.loc,
                            format!("each-rule gives direction {} other branches than the each-rule at line {}", DIR_NAMES[gd], l.line),
                        ));
                    }
                    _ => t[gd] = Some((br, e.loc)),
                }
            }
        }
    }
    Ok(t)
}

/// The distribution the each-table `t` gives a node input (a mover of a direction without
/// rule keeps going), its outcomes checked against `keeps`.
pub(super) fn each_dist(
    fc: &FamilyCtx,
    t: &EachTable,
    input: usize,
    keeps: &[Inv],
    loc: Loc,
) -> Result<Dist, RuleError> {
    let s = NodeState::from_index(input);
    let dirs: Vec<usize> = (0..6).filter(|d| s.node & (1 << d) != 0).collect();
    // Enumerate every combination of branch choices.
    let choices: Vec<Vec<(Poly, EachAction, bool)>> = dirs
        .iter()
        .map(|&d| {
            t[d].as_ref()
                .map(|(b, _)| b.clone())
                .unwrap_or_else(|| vec![(Poly::one(), EachAction::Keep, false)])
        })
        .collect();
    let xc = XCase {
        case: usize::MAX,
        sym: Sym::ID,
        pat: Pattern::Node(NodePattern::default()),
        branches: vec![],
        keeps: keeps.to_vec(),
        loc,
        name: "each".into(),
    };
    let mut dist = Dist::new();
    let mut idx = vec![0usize; dirs.len()];
    loop {
        let mut prob = Poly::one();
        let mut stops = 0u8;
        let mut turns: Vec<(usize, usize)> = Vec::new();
        let mut fl = false;
        for (k, &d) in dirs.iter().enumerate() {
            let (p, a, f) = &choices[k][idx[k]];
            prob = prob.mul(p).map_err(|_| fc.too_large(loc))?;
            fl |= *f;
            match a {
                EachAction::Keep => {}
                EachAction::Stop => stops |= 1 << d,
                EachAction::Turn(to) => turns.push((d, *to)),
            }
        }
        if !prob.is_zero() {
            let mut st = s;
            for (from, to) in turns {
                let cand = NodeState::new((st.node & !(1 << from)) | (1 << to), st.hb);
                if st.node & (1 << to) == 0 && output_valid(fc.kind, cand) {
                    st = cand;
                }
            }
            let placed = fc.place_stopped(st, stops, s, loc)?;
            let share = fc.share(&prob, placed.len(), loc)?;
            for p in placed {
                let code = p.encode(fl);
                fc.check_invariants(&xc, input, 0, code, &prob, loc)?;
                fc.add_to(&mut dist, code, &share, loc)?;
            }
        }
        // advance the odometer
        let mut k = 0;
        loop {
            if k == idx.len() {
                return Ok(dist);
            }
            idx[k] += 1;
            if idx[k] < choices[k].len() {
                break;
            }
            idx[k] = 0;
            k += 1;
        }
    }
}
