//! Rule circuits (`ruleset::circuit`): every family's table as a bit-sliced boolean circuit,
//! checked on every care point, the same at build time and at run time, and fed the table
//! engine's own choices.

mod common;

use gmlg::engine::builtin;
use gmlg::engine::rules::{Lookup, choice};
use gmlg::ruleset::circuit::{Circuit, FALSE, Mismatch};
use gmlg::ruleset::tables::{DET, INVALID};
use gmlg::ruleset::{FamilyTable, compile_dir};
use gmlg::{Params, Rules};

/// The SplitMix64 sequence from state `s` (the engine's output function on a Weyl sequence).
fn splitmix(s: &mut u64) -> u64 {
    let v = gmlg::engine::rng::splitmix(*s);
    *s = s.wrapping_add(0x9e3779b97f4a7c15);
    v
}

#[test]
fn every_builtin_circuit_reproduces_its_table_on_every_care_point() {
    let t = builtin::tables();
    for (k, (name, f)) in t.families().into_iter().enumerate() {
        let c = &builtin::circuits()[k];
        assert!(!c.nodes.is_empty(), "{name}: an empty circuit");
        c.check(f).unwrap_or_else(|m| panic!("{name}: {m}"));
        assert!(Circuit::care_points(f) >= f.entries.iter().filter(|&&e| e != INVALID).count());
    }
}

#[test]
fn circuits_synthesized_at_run_time_from_rules_equal_the_builtin_ones_word_for_word() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules");
    let c = compile_dir(&dir).unwrap_or_else(|e| panic!("{}", e[0]));
    for (k, (name, f)) in c.tables.families().into_iter().enumerate() {
        let run_time = Circuit::synthesize(f);
        assert_eq!(
            run_time.to_words(),
            builtin::circuits()[k].to_words(),
            "{name}: the run-time circuit differs from build.rs's"
        );
        assert_eq!(Circuit::from_words(&run_time.to_words()), Some(run_time));
    }
}

#[test]
fn a_rule_set_given_at_run_time_gets_circuits_that_pass_the_check() {
    // Variants that change the bond and gravity tables (more branches, other outcomes).
    let dir = common::rule_set(
        "circuits-variant",
        &[
            ("bond.rules", "bond-perched-sets-off.rules"),
            ("gravity.rules", "gravity-release-both.rules"),
        ],
    );
    let c = compile_dir(&dir).unwrap_or_else(|e| panic!("{}", e[0]));
    let base = compile_dir(&common::fixture("rules/base")).unwrap_or_else(|e| panic!("{}", e[0]));
    let mut told_apart = 0;
    for ((name, f), (_, g)) in c.tables.families().into_iter().zip(base.tables.families()) {
        let circuit = Circuit::synthesize(f);
        circuit.check(f).unwrap_or_else(|m| panic!("{name}: {m}"));
        // The circuit is the variant's: where the outcomes changed, the base table fails it.
        if circuit.check(g).is_err() {
            told_apart += 1;
        }
    }
    assert!(
        told_apart >= 2,
        "only {told_apart} families tell the variant from the base"
    );
}

#[test]
fn the_check_fails_when_one_output_bit_of_a_circuit_is_cut_to_zero() {
    let t = builtin::tables();
    for (k, (name, f)) in t.families().into_iter().enumerate() {
        let c = &builtin::circuits()[k];
        for (o, &(bit, root)) in c.outputs.iter().enumerate() {
            if root == FALSE {
                continue;
            }
            let mut cut = c.clone();
            cut.outputs[o].1 = FALSE;
            let m = cut.check(f).expect_err(&format!(
                "{name}: output bit {bit} cut to 0 passed the check"
            ));
            let Mismatch::Outcome { table, circuit, .. } = m else {
                panic!("{name}: {m}");
            };
            assert!(
                table >> bit & 1 == 1 && circuit >> bit & 1 == 0,
                "{name}: {m}"
            );
        }
    }
}

#[test]
fn straight_line_code_interpreter_and_scalar_walk_agree_on_arbitrary_planes() {
    let mut s = 7u64;
    for (k, c) in builtin::circuits().iter().enumerate() {
        for _ in 0..200 {
            let planes: Vec<u64> = (0..c.n_vars()).map(|_| splitmix(&mut s)).collect();
            let mut fast = vec![0u64; c.outputs.len()];
            builtin::eval_circuit(k, &planes, &mut fast);
            let interp = c.eval_planes(&planes);
            assert_eq!(fast, interp, "family {k}");
            // Lane 0..64 one at a time: the variables' bits of that lane.
            for lane in 0..64 {
                let mut code = 0u32;
                for (o, &(bit, _)) in c.outputs.iter().enumerate() {
                    code |= ((interp[o] >> lane & 1) as u32) << bit;
                }
                let a: Vec<u64> = planes.iter().map(|p| p >> lane & 1).collect();
                let (mut x, mut b, mut p) = (0usize, 0usize, 0usize);
                for (i, v) in c.order.iter().enumerate() {
                    let bit = a[i] as usize;
                    match *v {
                        gmlg::ruleset::circuit::Var::Input(j) => x |= bit << j,
                        gmlg::ruleset::circuit::Var::Branch(j) => b |= bit << j,
                        gmlg::ruleset::circuit::Var::Pick(j) => p |= bit << j,
                    }
                }
                assert_eq!(c.eval(x, b, p), code, "family {k} lane {lane}");
            }
        }
    }
}

/// Every family's circuit, fed the branch and outcome numbers `choice` gives for a random
/// variable, returns the outcome the table engine's `pick_with` picks with that variable.
fn circuit_follows_the_engine(params: Params, seed: u64) {
    let rules = Rules::builtin(params).unwrap();
    let t = builtin::tables();
    let lookups: [&Lookup; 5] = [
        &rules.collision,
        &rules.friction,
        &rules.gravity,
        &rules.bond,
        &rules.support,
    ];
    let mut s = seed;
    for (k, ((name, f), l)) in t.families().into_iter().zip(lookups).enumerate() {
        let c = &builtin::circuits()[k];
        let valid: Vec<usize> = (0..f.entries.len())
            .filter(|&i| f.entries[i] != INVALID)
            .collect();
        let random: Vec<usize> = valid
            .iter()
            .copied()
            .filter(|&i| f.entries[i] & DET == 0)
            .collect();
        for n in 0..4000 {
            // Half the draws on random entries, where the choice matters.
            let pool: &Vec<usize> = if n % 2 == 0 && !random.is_empty() {
                &random
            } else {
                &valid
            };
            let x = pool[(splitmix(&mut s) % pool.len() as u64) as usize];
            let r = splitmix(&mut s);
            let want = rules.pick_with(l, x, r);
            let (b, o) = choice(f, f.entries[x], &rules.thr, r);
            assert_eq!(
                c.eval(x, b, o),
                want,
                "{name} input {x} r {r:#x} choice ({b}, {o})"
            );
        }
    }
}

#[test]
fn fed_the_engines_choice_a_circuit_gives_the_outcome_the_table_engine_picks() {
    circuit_follows_the_engine(Params::default(), 1);
    circuit_follows_the_engine(
        Params {
            p_k: 0.9,
            p_mu: 0.2,
            p_g: 0.6,
        },
        2,
    );
}

#[test]
fn with_branches_of_probability_zero_the_choice_skips_them_as_the_engine_does() {
    for (p_k, p_mu, p_g) in [(0.0, 1.0, 0.0), (1.0, 0.0, 1.0), (0.0, 0.0, 1.0)] {
        circuit_follows_the_engine(Params { p_k, p_mu, p_g }, 3);
    }
}

#[test]
fn a_certain_entry_is_branch_zero_outcome_zero_whatever_the_variable() {
    let f: &FamilyTable = &builtin::tables().support;
    let x = f
        .entries
        .iter()
        .position(|&e| e != INVALID && e & DET != 0)
        .unwrap();
    let rules = Rules::builtin(Params::default()).unwrap();
    for r in [0, u64::MAX, 0x8000_0000_0000_0000] {
        assert_eq!(choice(f, f.entries[x], &rules.thr, r), (0, 0));
    }
}

#[test]
fn a_circuit_checked_against_a_table_of_another_shape_is_refused_as_such() {
    let t = builtin::tables();
    let bond = &builtin::circuits()[3];
    let m = bond
        .check(&t.collision)
        .expect_err("the bond circuit passed collision's check");
    assert!(matches!(m, Mismatch::Shape { .. }), "{m}");
    assert!(
        m.to_string().contains("(input, branch, outcome) bits"),
        "{m}"
    );
}
