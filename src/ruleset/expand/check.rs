//! Validation of what a case gives: branch probabilities never negative and summing to one,
//! and every expanded outcome keeping mass always and the declared momentum and energy.

use super::FamilyCtx;
use super::XCase;
use super::describe::{describe_input, describe_outcome};
use super::symmetry::sym_name;
use crate::ruleset::lattice::*;
use crate::ruleset::parse::{FamilyKind, Inv, Loc, RuleError};
use crate::ruleset::poly::Poly;

/// Mass, momentum and kinetic energy of one side of a transition.
type Balance = (i32, (i32, i32), i32);

impl FamilyCtx<'_> {
    /// Check the branches (probability, where) of a block at `loc`, named `what`.
    pub(super) fn check_branch_sum<'p>(
        &self,
        probs: impl IntoIterator<Item = (&'p Poly, Loc)>,
        loc: Loc,
        what: &str,
    ) -> Result<(), RuleError> {
        let mut sum = Poly::zero();
        for (p, l) in probs {
            if let Err(pt) = p.check_nonneg() {
                return Err(self.err(
                    l,
                    format!(
                        "probability '{}' is negative at p_k={}, p_mu={}, p_g={}",
                        p, pt[0], pt[1], pt[2]
                    ),
                ));
            }
            sum = sum.add(p).map_err(|_| self.too_large(l))?;
        }
        if sum != Poly::one() {
            return Err(self.err(
                loc,
                format!(
                    "branch probabilities of {what} sum to {sum}, not 1 for all parameter values"
                ),
            ));
        }
        Ok(())
    }

    /// Check one outcome `out` that case image `xc` gives input `input` with probability
    /// `prob` against the family's exclusion rules and the image's invariants.
    pub(super) fn check_invariants(
        &self,
        xc: &XCase,
        input: usize,
        ctx: u8,
        out: u32,
        prob: &Poly,
        loc: Loc,
    ) -> Result<(), RuleError> {
        let what = || {
            format!(
                "case '{}' ({}) maps input {} to '{}'",
                xc.name,
                sym_name(self.kind, xc.sym),
                describe_input(self.kind, input, ctx, &self.file.context),
                describe_outcome(self.kind, out)
            )
        };
        let elastic = prob.at_pk_zero().is_zero();
        let ((m_in, p_in, k_in), (m_out, p_out, k_out)) = match self.kind {
            FamilyKind::Support => return Ok(()),
            FamilyKind::Bond => {
                let (x, y, _, _) = bond_from_index(input);
                let (ox, oy) = ((out & 3) as u8, ((out >> 2) & 3) as u8);
                if (y == SIDE_W) != (oy == SIDE_W) || ox == SIDE_W {
                    return Err(self.err(
                        loc,
                        format!(
                            "{}: a wall side stays a wall and nothing else becomes one",
                            what()
                        ),
                    ));
                }
                bond_balance(x, y, ox, oy)
            }
            _ => {
                let (o, _) = NodeState::decode(out);
                if !super::output_valid(self.kind, o) {
                    let rule = if self.kind == FamilyKind::Friction {
                        "a mover with velocity c_d must have arrived through an empty half-bond d+3"
                    } else {
                        "a mover may not leave through a half-bond holding a rest particle"
                    };
                    return Err(self.err(loc, format!("{}: {rule}", what())));
                }
                let balance = |s: NodeState| (s.mass() as i32, s.momentum(), s.kinetic() as i32);
                (balance(NodeState::from_index(input)), balance(o))
            }
        };
        if m_in != m_out {
            return Err(self.err(
                loc,
                format!(
                    "{}: mass {} → {} (mass is always conserved)",
                    what(),
                    m_in,
                    m_out
                ),
            ));
        }
        if xc.keeps.contains(&Inv::Momentum) && p_in != p_out {
            return Err(self.err(
                loc,
                format!(
                    "{}: momentum ({},{}) → ({},{}) not conserved (declared invariant)",
                    what(),
                    p_in.0,
                    p_in.1,
                    p_out.0,
                    p_out.1
                ),
            ));
        }
        if xc.keeps.contains(&Inv::Energy) {
            if elastic && k_in != k_out {
                return Err(self.err(
                    loc,
                    format!("{}: kinetic energy {} → {} in an elastic branch (probability vanishing at p_k = 0)", what(), k_in, k_out),
                ));
            }
            if k_out > k_in {
                return Err(self.err(
                    loc,
                    format!("{}: kinetic energy increases {} → {}", what(), k_in, k_out),
                ));
            }
        }
        Ok(())
    }
}

/// The balance of a bond transition from sides (x, y) to output sides (ox, oy): an input
/// mover (M) heads along the bond, an output one (A) arrives into that side's node.
fn bond_balance(x: u8, y: u8, ox: u8, oy: u8) -> (Balance, Balance) {
    let mass = |s: u8| (s == SIDE_M || s == SIDE_R) as i32;
    let mass_o = |s: u8| (s == SIDE_A || s == SIDE_R) as i32;
    (
        (
            mass(x) + mass(y),
            ((x == SIDE_M) as i32 - (y == SIDE_M) as i32, 0),
            (x == SIDE_M) as i32 + (y == SIDE_M) as i32,
        ),
        (
            mass_o(ox) + mass_o(oy),
            ((oy == SIDE_A) as i32 - (ox == SIDE_A) as i32, 0),
            (ox == SIDE_A) as i32 + (oy == SIDE_A) as i32,
        ),
    )
}
