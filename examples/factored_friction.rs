//! How large is friction's circuit when its each-rule is given in factored form, one stop
//! decision bit per mover direction as an input (scheme 3's reading of an each-rule), rather
//! than as the flattened product the table holds? Prints both sizes (ARCHITECTURE.md "Rule
//! circuits").
//!
//!     cargo run --release --no-default-features --example factored_friction
//!
//! Inputs: the 13 bits of a node input (node byte, half-bond rests) and 6 stop bits (bit d:
//! the mover of direction d stops; bits of absent movers must not matter, so every one of
//! the 64 vectors is a care point); the outcome number picks among the placements of the
//! stopped movers (`principles::place`, equally likely). Movers that keep going fluidize the
//! node. This is friction's each-rule alone (rules/friction.rules without its perch cases).

use gmlg::ruleset::circuit::{CarePoint, Circuit};
use gmlg::ruleset::expand::principles::place;
use gmlg::ruleset::lattice::{NODE_INPUTS, NodeState};

fn main() {
    let mut points = Vec::new();
    let mut max_pick = 1;
    for x in 0..NODE_INPUTS {
        let s = NodeState::from_index(x);
        if !s.valid_arrived() {
            continue;
        }
        for stops in 0..64u8 {
            let st = stops & s.movers();
            let kept = s.movers() & !st;
            let placed = place(s, st);
            if placed.is_empty() {
                continue; // no room to stop these movers: the each-rule leaves it out too
            }
            max_pick = max_pick.max(placed.len());
            for (o, p) in placed.iter().enumerate() {
                points.push(CarePoint {
                    input: (x | (stops as usize) << 13) as u32,
                    branch: 0,
                    pick: o as u32,
                    code: p.encode(kept != 0),
                });
            }
        }
    }
    let pick_bits = (usize::BITS - (max_pick - 1).leading_zeros()) as u8;
    let c = Circuit::synthesize_points(19, 0, pick_bits, &points);
    println!(
        "factored each-rule: {} care points, {} variables, {} nodes, {} word operations, depth {}",
        points.len(),
        c.n_vars(),
        c.nodes.len(),
        c.operations(),
        c.depth()
    );
    let f = &gmlg::engine::builtin::tables().friction;
    let flat = &gmlg::engine::builtin::circuits()[1];
    println!(
        "built-in friction (flattened products, perch cases included): {} care points, {} nodes, {} word operations",
        Circuit::care_points(f),
        flat.nodes.len(),
        flat.operations()
    );
}
