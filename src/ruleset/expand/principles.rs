//! The model's principles as functions of a node state (MODEL.md §5.1): the placement rule,
//! exchange, maximum mixing and maximum dissipation, and the release of rest particles. The
//! expander derives outcomes with them; the audit compares declared cases against them.

use super::output_valid;
use crate::ruleset::lattice::{CENTRE, MOVERS, NodeState, momentum_of, opp};
use crate::ruleset::parse::FamilyKind;

/// The placement rule (MODEL.md §5.1): movers in `stoppers` come to rest; one of them, chosen
/// uniformly, at the centre if it is free; the others on the half-bond they arrived through
/// (or, if that is taken, the one they would have left through).
pub fn place(s: NodeState, stoppers: u8) -> Vec<NodeState> {
    let stoppers = stoppers & s.movers();
    if stoppers == 0 {
        return vec![s];
    }
    let base = NodeState::new(s.node & !stoppers, s.hb);
    let dirs: Vec<usize> = (0..6).filter(|d| stoppers & (1 << d) != 0).collect();
    let put = |mut st: NodeState, skip: Option<usize>| -> Option<NodeState> {
        for &d in &dirs {
            if Some(d) == skip {
                continue;
            }
            let a = opp(d);
            if st.hb & (1 << a) == 0 {
                st.hb |= 1 << a;
            } else if st.hb & (1 << d) == 0 {
                st.hb |= 1 << d;
            } else {
                return None;
            }
        }
        Some(st)
    };
    let mut out = Vec::new();
    if !base.centre() {
        for &c in &dirs {
            let st = NodeState::new(base.node | CENTRE, base.hb);
            if let Some(st) = put(st, Some(c))
                && !out.contains(&st)
            {
                out.push(st);
            }
        }
    } else if let Some(st) = put(base, None) {
        out.push(st);
    }
    out
}

/// Exchange: each mover whose way out is blocked by a rest particle launches it along its
/// own direction and comes to rest itself (placement rule).
pub fn exchange(s: NodeState) -> Vec<NodeState> {
    let b = s.movers() & s.hb;
    if b == 0 {
        return vec![s];
    }
    // The launched particles leave along the blocked directions; the blocked movers stop.
    let launched = NodeState::new(s.node, s.hb & !b);
    // Place the stopped movers as if they were movers of `launched` that stop, without
    // removing the movers (they continue as the launched particles).
    let as_stoppers = NodeState::new((launched.node & !MOVERS) | b, launched.hb);
    let placed = place(as_stoppers, b);
    placed
        .into_iter()
        .map(|p| NodeState::new(s.node & MOVERS | (p.node & CENTRE), p.hb))
        .filter(|p| p.valid_departing())
        .collect()
}

/// Maximum mixing (MODEL.md §5.1): all mover sets with the same mass, momentum and kinetic
/// energy that use free half-bonds; the input excluded when others exist; exchange when none.
pub fn derive_elastic(s: NodeState) -> Vec<NodeState> {
    let m = s.movers();
    let p = momentum_of(m);
    let n = m.count_ones();
    let a: Vec<u8> = (0u8..64)
        .filter(|&x| x.count_ones() == n && momentum_of(x) == p && x & s.hb == 0)
        .collect();
    let pick: Vec<u8> = if a.len() >= 2 {
        a.iter().copied().filter(|&x| x != m).collect()
    } else {
        a
    };
    if pick.is_empty() {
        return exchange(s);
    }
    pick.into_iter()
        .map(|x| NodeState::new(x | (s.node & CENTRE), s.hb))
        .collect()
}

/// Maximum dissipation (MODEL.md §5.1): momentum and mass kept, the fewest movers the free
/// slots allow; the stopped particles placed by the placement rule.
pub fn derive_inelastic(s: NodeState) -> Vec<NodeState> {
    let m = s.movers();
    let p = momentum_of(m);
    let n = m.count_ones();
    for k in 0..=n {
        let mut outs: Vec<NodeState> = Vec::new();
        for mp in (0u8..64).filter(|&x| x.count_ones() == k && momentum_of(x) == p && x & s.hb == 0)
        {
            let need = n - k;
            let pool = m & !mp;
            for sub in (0u8..64).filter(|&x| x & !pool == 0 && x.count_ones() == need) {
                let st = NodeState::new(s.node & !m | sub, s.hb);
                for placed in place(st, sub) {
                    let fin = NodeState::new(mp | (placed.node & CENTRE), placed.hb);
                    if fin.valid_departing() && fin.mass() == s.mass() && !outs.contains(&fin) {
                        outs.push(fin);
                    }
                }
            }
        }
        if !outs.is_empty() {
            outs.sort();
            return outs;
        }
    }
    exchange(s)
}

/// Release one rest particle of the node as a mover in direction `d`.
fn release(kind: FamilyKind, s: NodeState, d: usize) -> Vec<NodeState> {
    if s.node & (1 << d) != 0 {
        return vec![s];
    }
    let mut out = Vec::new();
    let mut try_push = |st: NodeState| {
        if output_valid(kind, st) && !out.contains(&st) {
            out.push(st);
        }
    };
    if s.centre() {
        try_push(NodeState::new((s.node & !CENTRE) | (1 << d), s.hb));
    }
    for e in 0..6 {
        if s.hb & (1 << e) != 0 {
            try_push(NodeState::new(s.node | (1 << d), s.hb & !(1 << e)));
        }
    }
    if out.is_empty() { vec![s] } else { out }
}

/// Release one rest particle per direction of the bit set `dirs`: the distinct resulting
/// states, equally likely alternatives (which rest particles go, and, when the node holds
/// fewer rest particles than directions, which directions get one). Every order of the
/// directions is composed, so no direction is favoured.
pub(super) fn release_each(kind: FamilyKind, s: NodeState, dirs: u8) -> Vec<NodeState> {
    fn orders(ds: &[usize]) -> Vec<Vec<usize>> {
        if ds.len() <= 1 {
            return vec![ds.to_vec()];
        }
        let mut out = Vec::new();
        for (k, &d) in ds.iter().enumerate() {
            let mut rest = ds.to_vec();
            rest.remove(k);
            for mut o in orders(&rest) {
                o.insert(0, d);
                out.push(o);
            }
        }
        out
    }
    let ds: Vec<usize> = (0..6).filter(|d| dirs & (1 << d) != 0).collect();
    let mut all: Vec<NodeState> = Vec::new();
    for order in orders(&ds) {
        let mut states = vec![s];
        for &d in &order {
            let mut next: Vec<NodeState> = Vec::new();
            for st in &states {
                for o in release(kind, *st, d) {
                    if !next.contains(&o) {
                        next.push(o);
                    }
                }
            }
            states = next;
        }
        for st in states {
            if !all.contains(&st) {
                all.push(st);
            }
        }
    }
    all
}
