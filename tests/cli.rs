//! The `gmlg` command line: exit codes, one-line errors, and the rules tools end to end.

mod common;
use common::gmlg;

#[test]
fn gas_json_is_thread_independent_and_conserves_mass() {
    let run = |t: &str| {
        let (c, out, err) = gmlg(&[
            "gas",
            "--width",
            "96",
            "--height",
            "64",
            "--steps",
            "60",
            "--seed",
            "7",
            "--threads",
            t,
            "--json",
        ]);
        assert_eq!(c, 0, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let (a, b) = (run("1"), run("2"));
    assert_eq!(a["state_hash"], b["state_hash"]);
    assert_eq!(a["mass_initial"], a["mass_final"]);
    for k in [
        "mass_initial",
        "mass_final",
        "momentum_final",
        "kinetic_final",
        "state_hash",
        "msups",
    ] {
        assert!(!a[k].is_null(), "missing {k}");
    }
}

#[test]
fn bad_values_give_one_line_errors_with_exit_code_2() {
    for args in [
        vec!["gas", "--pk", "1.5"],
        vec!["gas", "--density=-0.1"],
        vec!["gas", "--threads", "0"],
        vec!["gas", "--width", "0"],
        vec!["gas", "--width", "1000000", "--height", "1000000"],
        vec!["pile", "--size", "2", "--out", "/tmp/gmlg-never"],
        vec!["pile", "--pmu", "2", "--out", "/tmp/gmlg-never"],
        vec!["silo", "--width", "3", "--out", "/tmp/gmlg-never"],
    ] {
        let (c, _, err) = gmlg(&args);
        assert_eq!(c, 2, "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error:"), "{args:?}: {err}");
    }
}

#[test]
fn rules_check_show_dump_diff_audit() {
    let (c, out, _) = gmlg(&["rules", "check"]);
    assert_eq!(c, 0);
    assert!(out.contains("valid rule set"));
    // Fig. 1(a): two rotated pairs at p_k/2 each, the stopped pair with 1 − p_k, with file:line.
    let (c, out, _) = gmlg(&["rules", "show", "N S", "--pk", "0.4"]);
    assert_eq!(c, 0);
    assert!(
        out.contains("case fig1a at") && out.contains("collision.rules:"),
        "{out}"
    );
    assert!(out.contains("NE SW") && out.contains("SE NW"));
    assert!(out.contains("each p = 1/2*p_k = 0.2000"), "{out}");
    assert!(out.contains("each p = -1/2*p_k + 1/2 = 0.3000"), "{out}");
    let (c2, out2, _) = gmlg(&["rules", "show", "9"]);
    assert_eq!(c2, 0);
    assert_eq!(
        out2.lines().next(),
        gmlg(&["rules", "show", "0b1001"]).1.lines().next()
    );
    // A bond input on a perched node names the case that claims it.
    let perched = common::rule_set(
        "cli-rules-perched",
        &[("bond.rules", "bond-perched-sets-off.rules")],
    );
    let show_bond = |extra: &[&str]| {
        let mut a = vec!["rules", "show", "M R", "--family", "bond", "--rules"];
        a.push(perched.to_str().unwrap());
        a.extend_from_slice(extra);
        gmlg(&a)
    };
    let (c, out, err) = show_bond(&["--perched-y"]);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("case set_off_perched at"), "{out}");
    assert_eq!(out, show_bond(&["--perched-y", "--bulk-y"]).1);
    let (_, out, _) = show_bond(&["--bulk-y"]);
    assert!(out.contains("case set_off at"), "{out}");
    let _ = std::fs::remove_dir_all(perched);
    // The dump has one row per (input, outcome).
    let (c, out, _) = gmlg(&["rules", "dump", "--format", "csv", "--family", "bond"]);
    assert_eq!(c, 0);
    let rows: usize = out.lines().count() - 1;
    let t = gmlg::engine::builtin::tables();
    let want: usize = t
        .bond
        .entries
        .iter()
        .map(|e| t.bond.branches(*e).iter().map(|b| b.1.len()).sum::<usize>())
        .sum();
    assert_eq!(rows, want);
    // Diff against an edited copy.
    let base = common::rule_set("cli-rules-base", &[]);
    let dir = common::rule_set(
        "cli-rules-elastic",
        &[("bond.rules", "bond-head-on-elastic.rules")],
    );
    let (c, out, err) = gmlg(&[
        "rules",
        "diff",
        base.to_str().unwrap(),
        dir.to_str().unwrap(),
    ]);
    assert_eq!(c, 0, "{err}");
    assert!(out.trim_end().ends_with("9 input(s) differ"), "{out}");
    let (c, out, _) = gmlg(&["rules", "audit", "--rules", base.to_str().unwrap()]);
    assert_eq!(c, 0);
    assert!(out.contains("set_off"), "{out}");
    // The circuits of the built-in rules, as JSON, and of the edited copy, checked at run time:
    // the elastic head-on bond has other outcomes, so another bond circuit.
    let circuits = |extra: &[&str]| {
        let mut a = vec!["rules", "circuits", "--json"];
        a.extend_from_slice(extra);
        let (c, out, err) = gmlg(&a);
        assert_eq!(c, 0, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let fams: Vec<(String, String)> = v
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f["family"].as_str().unwrap().to_string(),
                    f["fnv1a"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        fams
    };
    let builtin = circuits(&[]);
    let names: Vec<&str> = builtin.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["collision", "friction", "gravity", "bond", "support"]
    );
    assert!(builtin.iter().all(|(_, h)| h.len() == 16), "{builtin:?}");
    let (b, e) = (
        circuits(&["--rules", base.to_str().unwrap()]),
        circuits(&["--rules", dir.to_str().unwrap()]),
    );
    assert_eq!(b[..3], e[..3], "only the bond table changed");
    assert_ne!(b[3], e[3], "the elastic bond gives the same circuit");
    let (c, out, _) = gmlg(&["rules", "circuits"]);
    assert_eq!(c, 0);
    assert!(
        out.contains("checked on every care point") && out.contains("total"),
        "{out}"
    );
    // A broken copy: exit 1 with file:line:col and a caret.
    std::fs::write(dir.join("bond.rules"), "family bond\ncase a\n  when M Q\n").unwrap();
    let (c, _, err) = gmlg(&["rules", "check", "--rules", dir.to_str().unwrap()]);
    assert_eq!(c, 1);
    assert!(
        err.contains("bond.rules:3:10: unknown bond side 'Q'"),
        "{err}"
    );
    assert!(err.contains('^'));
    // And a run with --rules on a copy of the built-in rules equals the built-in run.
    for f in gmlg::ruleset::RULE_FILES {
        std::fs::copy(format!("rules/{f}"), dir.join(f)).unwrap();
    }
    let h = |extra: &[&str]| {
        let mut a = vec![
            "gas", "--width", "40", "--height", "40", "--steps", "50", "--json",
        ];
        a.extend_from_slice(extra);
        serde_json::from_str::<serde_json::Value>(&gmlg(&a).1).unwrap()["state_hash"].clone()
    };
    assert_eq!(h(&[]), h(&["--rules", dir.to_str().unwrap()]));
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&base).unwrap();
}

#[test]
fn pile_writes_its_outputs_and_refuses_an_existing_dir() {
    let dir = std::env::temp_dir().join(format!("gmlg-cli-pile-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let (c, _, err) = gmlg(&[
        "pile", "--size", "8", "--grains", "30", "--warmup", "10", "--out", d, "--force", "--quiet",
    ]);
    assert_eq!(c, 0, "{err}");
    for f in ["grains.csv", "run.json", "pile.png"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let run_json = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap()
    };
    let run = run_json();
    assert_eq!(run["warmup_capped"], 0, "{run}");
    assert!(!err.contains("hit the cap"), "{err}");
    // A cap of 2 updates cuts every grain's avalanche, in the warm-up too: counted apart in
    // run.json, and a warning says so.
    let (c, _, err) = gmlg(&[
        "pile",
        "--size",
        "8",
        "--grains",
        "2",
        "--warmup",
        "3",
        "--max-updates-per-grain",
        "2",
        "--out",
        d,
        "--force",
        "--quiet",
    ]);
    assert_eq!(c, 0, "{err}");
    let run = run_json();
    assert_eq!(
        (run["warmup_capped"].as_u64(), run["grains_capped"].as_u64()),
        (Some(3), Some(2)),
        "{run}"
    );
    assert!(
        err.contains("warning: 5 grain(s) (3 of the warm-up, 2 measured) hit the cap of 2 updates"),
        "{err}"
    );
    let (c, _, err) = gmlg(&[
        "pile", "--size", "8", "--grains", "30", "--out", d, "--quiet",
    ]);
    assert_eq!(c, 2);
    assert!(err.contains("exists"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn reproduce_quick_writes_a_complete_report() {
    let dir = std::env::temp_dir().join(format!("gmlg-cli-repro-{}", std::process::id()));
    let (c, out, err) = gmlg(&["reproduce", "--quick", "--out", dir.to_str().unwrap()]);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("report:"), "{out}");
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for v in ["V1", "V2", "V3", "V4", "V5", "V6", "V7"] {
        assert!(
            report.contains(&format!("| {v} |")),
            "{v} missing:\n{report}"
        );
    }
    assert!(
        report.contains("![fig4_angle.png](analysis/fig4_angle.png)"),
        "{report}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("verdicts.json")).unwrap()).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 7);
    for r in v.as_array().unwrap() {
        assert!(["reproduced", "partly", "not"].contains(&r["verdict"].as_str().unwrap()));
    }
    // A second run reuses every finished task.
    let (c, _, err) = gmlg(&["reproduce", "--quick", "--out", dir.to_str().unwrap()]);
    assert_eq!(c, 0, "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn gates_silo_only_runs_g4_alone() {
    let small = [
        "gates",
        "--silo-only",
        "--silo-runs",
        "1",
        "--silo-width",
        "16",
        "--silo-grains",
        "500",
    ];
    let (c, out, err) = gmlg(&[&small[..], &["--threads", "2", "--json"]].concat());
    assert_eq!(c, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["runs"].as_array().unwrap().len(), 0, "no half-piles");
    let silo = j["silo"].as_array().unwrap();
    assert_eq!(silo.len(), 5, "p_mu 0.1 … 0.9: {silo:?}");
    assert!(silo.iter().all(|s| s["runs"] == 1));
    let gates = j["gates"].as_array().unwrap();
    assert_eq!(gates.len(), 1, "{gates:?}");
    assert!(gates[0]["name"].as_str().unwrap().starts_with("G4"));
    assert!(gates[0]["detail"].as_str().unwrap().contains("W=16"));
    // The table form names the silo and prints no half-pile table.
    let (c, out, err) = gmlg(&small);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("silo (G4): W = 16"), "{out}");
    assert!(!out.contains("half-piles"), "{out}");
    assert!(out.contains("G4 silo (V1)"), "{out}");
    // Conflicting or empty requests are refused with exit code 2.
    let (c, _, err) = gmlg(&["gates", "--silo-only", "--quick"]);
    assert_eq!(c, 2, "{err}");
    let (c, _, err) = gmlg(&["gates", "--silo-only", "--silo-runs", "0"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("runs nothing"), "{err}");
    let (c, _, err) = gmlg(&["gates", "--quick", "--silo-width", "4"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("at least 8 columns"), "{err}");
    assert!(
        err.contains("G4's silo: ") && err.contains("--silo-width 4"),
        "{err}"
    );
    assert!(
        !err.contains("(--silo-width"),
        "the width is named once: {err}"
    );
    // --silo-pmu replaces V1's frictions; it needs two or more rising probabilities.
    let (c, out, err) = gmlg(&[&small[..], &["--silo-pmu", "0.2,0.8", "--json"]].concat());
    assert_eq!(c, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let pm: Vec<f64> = j["silo"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["p_mu"].as_f64().unwrap())
        .collect();
    assert_eq!(pm, [0.2, 0.8]);
    assert!(j["silo"][0]["drift"].is_number(), "{out}");
    for (bad, why) in [
        ("0.2", "at least two"),
        ("0.5,0.2", "must rise"),
        ("0.2,1.5", "[0, 1]"),
    ] {
        let (c, _, err) = gmlg(&["gates", "--silo-only", "--silo-pmu", bad]);
        assert_eq!(c, 2, "{bad}: {err}");
        assert!(err.contains(why), "{bad}: {err}");
    }
}

#[test]
fn silo_extra_rows_make_room_for_steady_filling() {
    let dir = std::env::temp_dir().join(format!("gmlg-cli-tall-{}", std::process::id()));
    let run = |extra: &str| -> serde_json::Value {
        let d = dir.join(extra);
        let (c, _, err) = gmlg(&[
            "silo",
            "--width",
            "10",
            "--grains",
            "3000",
            "--extra-rows",
            extra,
            "--out",
            d.to_str().unwrap(),
            "--force",
            "--quiet",
        ]);
        assert_eq!(c, 0, "{err}");
        serde_json::from_str(&std::fs::read_to_string(d.join("angle.json")).unwrap()).unwrap()
    };
    let (short, tall) = (run("0"), run("30"));
    // The default box: 1.5·W + drop height 4 + 10 rows; the extra rows come on top.
    assert_eq!(short["height"], 29, "{short}");
    assert_eq!(tall["height"], 59, "{tall}");
    // The short box is full long before 3 000 grains; the tall one holds many more.
    let n = |j: &serde_json::Value| j["samples"].as_u64().unwrap();
    assert!(n(&tall) > n(&short) + 20, "{} vs {}", n(&tall), n(&short));
    assert!(tall["angles"]["drift"].is_number(), "{tall}");
    std::fs::remove_dir_all(&dir).unwrap();
}
