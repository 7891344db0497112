//! Readable names of table inputs and outcome codes, in the rule files' own notation, for
//! the expander's messages and the auditing tools.

use crate::ruleset::lattice::*;
use crate::ruleset::parse::FamilyKind;

/// A readable description of a table input (`ctx`: the full context value of node families).
pub fn describe_input(kind: FamilyKind, input: usize, ctx: u8, ctx_bits: &[u8]) -> String {
    match kind {
        FamilyKind::Bond => {
            let (x, y, kx, ky) = bond_from_index(input);
            let kind = |k: u8, side: &str| match k {
                0 => String::new(),
                _ => format!(" {}({side})", BOND_KIND_NAMES[k as usize]),
            };
            format!(
                "{} {}{}{}",
                BOND_IN_NAMES[x as usize],
                BOND_IN_NAMES[y as usize],
                kind(kx, "X"),
                kind(ky, "Y")
            )
        }
        FamilyKind::Support => {
            let cls = |i: usize| CLASS_NAMES[((input >> i) & 7).min(N_CLASSES - 1)];
            format!(
                "{} SE={} S={} SW={}",
                if input & 1 == 1 {
                    "fluidized"
                } else {
                    "undisturbed"
                },
                cls(1),
                cls(4),
                cls(7)
            )
        }
        _ => format!(
            "'{}'{}",
            NodeState::from_index(input).notation(),
            describe_context(ctx, ctx_bits)
        ),
    }
}

/// The context bits `ctx_bits` of a full context value, each as ` NAME` or ` !NAME`.
pub fn describe_context(ctx: u8, ctx_bits: &[u8]) -> String {
    let mut s = String::new();
    for &b in ctx_bits {
        s.push_str(if ctx & (1 << b) != 0 { " " } else { " !" });
        s.push_str(CTX_NAMES[b as usize]);
    }
    s
}

/// A readable description of an outcome code of a family.
pub fn describe_outcome(kind: FamilyKind, code: u32) -> String {
    match kind {
        FamilyKind::Bond => {
            let x = code & 3;
            let y = (code >> 2) & 3;
            let mut s = format!(
                "{} {}",
                BOND_OUT_NAMES[x as usize], BOND_OUT_NAMES[y as usize]
            );
            if code & 16 != 0 {
                s.push_str(" fluidize(X)");
            }
            if code & 32 != 0 {
                s.push_str(" fluidize(Y)");
            }
            s
        }
        FamilyKind::Support => SUPPORT_OUT_NAMES
            .get(code as usize)
            .copied()
            .unwrap_or("?")
            .into(),
        _ => {
            let (st, fl) = NodeState::decode(code);
            let mut s = st.notation();
            if fl {
                s.push_str(" fluidize");
            }
            s
        }
    }
}
