//! The table of bad invocations: for every command, each kind of bad value (unknown flags and
//! commands, missing arguments, non-numbers, negative and out-of-range numbers, probabilities
//! outside [0, 1], zero where at least 1 is needed, sizes, scales and counts too large to run,
//! conflicting flags, missing inputs, inputs that are not what they should be, outputs that
//! already exist) is refused the convention's way: the exit code (2 bad usage or input, 1 a
//! failed run), one line `error: …` naming what is wrong (a rule set's errors, and only those,
//! follow it with their lines), nothing on stdout, nothing written, no panic and no backtrace
//! even with RUST_BACKTRACE=1, and no real work started.

mod common;
use common::{gmlg, scratch};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How the message is laid out.
#[derive(Clone, Copy, Debug)]
enum Form {
    /// One line `error: …`.
    OneLine,
    /// A rule set that does not compile: `error: …` with this fragment on its first line, then
    /// the rule-file errors (file:line:col, carets) on the following lines.
    RuleFile(&'static str),
}

/// One bad invocation and what it must say.
struct Case {
    args: Vec<String>,
    code: i32,
    says: String,
    form: Form,
}

/// The table, built row by row.
#[derive(Default)]
struct Table(Vec<Case>);

impl Table {
    fn row<S: AsRef<str>>(&mut self, args: &[S], code: i32, says: &str) {
        self.push(args, code, says, Form::OneLine);
    }
    fn rules_row<S: AsRef<str>>(&mut self, args: &[S], first: &'static str, says: &str) {
        self.push(args, 1, says, Form::RuleFile(first));
    }
    fn push<S: AsRef<str>>(&mut self, args: &[S], code: i32, says: &str, form: Form) {
        self.0.push(Case {
            args: args.iter().map(|s| s.as_ref().to_string()).collect(),
            code,
            says: says.to_string(),
            form,
        });
    }
}

/// `a` then `b`, owned.
fn cat(a: &[&str], b: &[&str]) -> Vec<String> {
    a.iter().chain(b).map(|s| s.to_string()).collect()
}

/// Every file under `d` with its length and modification time (directories with `None`).
fn tree(d: &Path) -> BTreeMap<PathBuf, Option<(u64, std::time::SystemTime)>> {
    let mut m = BTreeMap::new();
    let mut todo = vec![d.to_path_buf()];
    while let Some(p) = todo.pop() {
        for e in std::fs::read_dir(&p).unwrap() {
            let e = e.unwrap();
            let md = e.metadata().unwrap();
            if md.is_dir() {
                m.insert(e.path(), None);
                todo.push(e.path());
            } else {
                m.insert(e.path(), Some((md.len(), md.modified().unwrap())));
            }
        }
    }
    m
}

/// `gmlg ARGS` with RUST_BACKTRACE=1: (exit code, stdout, stderr).
fn gmlg_backtrace(args: &[String]) -> (i32, String, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gmlg"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// The inputs the table points at, in a scratch directory.
struct Inputs {
    d: PathBuf,
}

impl Inputs {
    fn new() -> Inputs {
        let d = scratch("bad-invocations");
        std::fs::create_dir(d.join("empty")).unwrap();
        std::fs::create_dir(d.join("exists")).unwrap();
        std::fs::write(d.join("file.txt"), "not what you think\n").unwrap();
        std::fs::write(d.join("empty.mcap"), "").unwrap();
        std::fs::write(d.join("text.mcap"), "hello, not an MCAP file\n").unwrap();
        std::fs::write(d.join("existing.mcap"), "").unwrap();
        // A real recording (a few updates of a tiny gas) and its first 100 bytes.
        let good = d.join("good.mcap");
        let (c, _, err) = gmlg(&[
            "gas",
            "--width",
            "8",
            "--height",
            "8",
            "--steps",
            "3",
            "--record",
            good.to_str().unwrap(),
        ]);
        assert_eq!(c, 0, "{err}");
        let bytes = std::fs::read(&good).unwrap();
        std::fs::write(d.join("cut.mcap"), &bytes[..100]).unwrap();
        // A planned sweep of one task, a manifest of garbage and an empty one.
        let plan = d.join("plan");
        let (c, _, err) = gmlg(&[
            "sweep",
            "plan",
            "--sizes",
            "8",
            "--pmu",
            "0.5",
            "--runs",
            "1",
            "--grains",
            "1",
            "--warmup",
            "0",
            "--out",
            plan.to_str().unwrap(),
        ]);
        assert_eq!(c, 0, "{err}");
        for (name, text) in [("badplan", "garbage\n"), ("emptyplan", "")] {
            std::fs::create_dir(d.join(name)).unwrap();
            std::fs::write(d.join(name).join("manifest.jsonl"), text).unwrap();
        }
        // A rule set whose collision.rules uses an unknown parameter.
        let broken = common::rule_set("bad-invocations-rules", &[]);
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/broken/unknown_param.rules"),
            broken.join("collision.rules"),
        )
        .unwrap();
        let to = d.join("broken-rules");
        std::fs::rename(&broken, &to).unwrap();
        Inputs { d }
    }
    /// The path of `name` in the scratch directory, as an argument.
    fn p(&self, name: &str) -> String {
        self.d.join(name).to_str().unwrap().to_string()
    }
}

/// A flag and the name clap shows for its value.
type Flag = (&'static str, &'static str);

/// The probability flags of each command (with the arguments that make the rest of its
/// command line valid) and each value they refuse.
fn probabilities(t: &mut Table, i: &Inputs) {
    let out = i.p("prob-out");
    let plan = i.p("prob-plan");
    let pile = ["pile", "--out", &out];
    let silo = ["silo", "--out", &out];
    let repro = ["reproduce", "--out", &out];
    let show = ["rules", "show", "N S"];
    #[rustfmt::skip]
    let sweep = ["sweep", "plan", "--sizes", "8", "--runs", "1", "--grains", "1", "--out", &plan];
    let commands: [(&[&str], &[Flag]); 7] = [
        (
            &["gas"],
            &[
                ("--pk", "P_K"),
                ("--pmu", "P_MU"),
                ("--pg", "P_G"),
                ("--density", "DENSITY"),
                ("--rest-density", "REST_DENSITY"),
            ],
        ),
        (
            &pile,
            &[("--pk", "P_K"), ("--pmu", "P_MU"), ("--pg", "P_G")],
        ),
        (
            &silo,
            &[("--pk", "P_K"), ("--pmu", "P_MU"), ("--pg", "P_G")],
        ),
        (
            &["gates"],
            &[
                ("--pk", "P_K"),
                ("--pg", "P_G"),
                ("--pmu", "PMU"),
                ("--silo-pmu", "SILO_PMU"),
            ],
        ),
        (&repro, &[("--pk", "P_K"), ("--pg", "P_G")]),
        (
            &show,
            &[("--pk", "P_K"), ("--pmu", "P_MU"), ("--pg", "P_G")],
        ),
        (
            &sweep,
            &[("--pk", "P_K"), ("--pg", "P_G"), ("--pmu", "PMU")],
        ),
    ];
    for (base, flags) in commands {
        for (flag, name) in flags {
            for v in ["-0.5", "1.5", "nan", "inf", "abc"] {
                let mut args = base.to_vec();
                // sweep plan requires --pmu: when another flag is under test, give a good one.
                if base[0] == "sweep" && *flag != "--pmu" {
                    args.extend(["--pmu", "0.5"]);
                }
                args.extend([*flag, v]);
                let why = if v == "abc" {
                    "not a number"
                } else {
                    "a probability must lie in [0, 1]"
                };
                t.row(
                    &args,
                    2,
                    &format!("invalid value '{v}' for '{flag} <{name}>': {why}"),
                );
            }
        }
    }
    // In a list, the one bad value is named.
    t.row(
        &["gates", "--pmu", "0.2,1.5,0.8"],
        2,
        "invalid value '1.5' for '--pmu <PMU>'",
    );
    t.row(
        &["gates", "--silo-pmu", "0.1,-0.3"],
        2,
        "invalid value '-0.3' for '--silo-pmu <SILO_PMU>'",
    );
    #[rustfmt::skip]
    t.row(
        &["sweep", "plan", "--sizes", "8", "--runs", "1", "--grains", "1", "--pmu", "0.5,nan", "--out", &plan],
        2,
        "invalid value 'nan' for '--pmu <PMU>'",
    );
}

/// Thread and job counts: at least 1, at most a few per core, whole numbers.
fn threads(t: &mut Table, i: &Inputs) {
    let out = i.p("threads-out");
    let plan = i.p("plan");
    let commands: [(&[&str], &str, &str); 6] = [
        (&["gas"], "--threads", "THREADS"),
        (&["pile", "--out", &out], "--threads", "THREADS"),
        (&["silo", "--out", &out], "--threads", "THREADS"),
        (&["gates"], "--threads", "THREADS"),
        (&["reproduce", "--out", &out], "--jobs", "JOBS"),
        (&["sweep", "local", &plan], "--jobs", "JOBS"),
    ];
    for (base, flag, name) in commands {
        for (v, why) in [
            ("0", "must be at least 1"),
            ("100000", "at most"),
            ("two", "not a whole number"),
        ] {
            let mut args = base.to_vec();
            args.extend([flag, v]);
            t.row(
                &args,
                2,
                &format!("invalid value '{v}' for '{flag} <{name}>': {why}"),
            );
        }
    }
}

/// Zero where at least 1 is needed, and image scales outside what can be drawn.
fn zeros_and_scales(t: &mut Table, i: &Inputs) {
    let out = i.p("zero-out");
    let plan = i.p("zero-plan");
    let sweep_plan = i.p("plan");
    let rec = i.p("zero.mcap");
    let png = i.p("zero-png");
    let good = i.p("good.mcap");
    #[rustfmt::skip]
    let zeros: &[(&[&str], &str, &str)] = &[
        (&["gas", "--width", "0"], "--width", "WIDTH"),
        (&["gas", "--height", "0"], "--height", "HEIGHT"),
        (&["pile", "--grains", "0", "--out", &out], "--grains", "GRAINS"),
        (&["pile", "--max-updates-per-grain", "0", "--out", &out], "--max-updates-per-grain", "MAX_UPDATES_PER_GRAIN"),
        (&["silo", "--grains", "0", "--out", &out], "--grains", "GRAINS"),
        (&["silo", "--interval", "0", "--out", &out], "--interval", "INTERVAL"),
        (&["silo", "--sample-every", "0", "--out", &out], "--sample-every", "SAMPLE_EVERY"),
        (&["gates", "--grains", "0"], "--grains", "GRAINS"),
        (&["gates", "--silo-grains", "0"], "--silo-grains", "SILO_GRAINS"),
        (&["bench", "--reps", "0"], "--reps", "REPS"),
        (&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "0", "--grains", "1", "--out", &plan], "--runs", "RUNS"),
        (&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "0", "--out", &plan], "--grains", "GRAINS"),
        (&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--max-updates-per-grain", "0", "--out", &plan], "--max-updates-per-grain", "MAX_UPDATES_PER_GRAIN"),
        (&["sweep", "plan", "--kind", "silo", "--width", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--interval", "0", "--out", &plan], "--interval", "INTERVAL"),
        (&["sweep", "plan", "--kind", "silo", "--width", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--sample-every", "0", "--out", &plan], "--sample-every", "SAMPLE_EVERY"),
        (&["sweep", "submit", &sweep_plan, "--dry-run", "--max-parallel", "0"], "--max-parallel", "MAX_PARALLEL"),
        (&["replay", &good, "--png", &png, "--png-every", "0"], "--png-every", "K"),
    ];
    for (args, flag, name) in zeros {
        t.row(
            args,
            2,
            &format!("invalid value '0' for '{flag} <{name}>': must be at least 1"),
        );
    }
    // The recording flags of every experiment.
    for base in [
        vec!["gas"],
        vec!["pile", "--out", &out],
        vec!["silo", "--out", &out],
    ] {
        let with = |extra: &[&str]| cat(&base, extra);
        t.row(
            &with(&["--record", &rec, "--record-every", "0"]),
            2,
            "invalid value '0' for '--record-every <K>': must be at least 1",
        );
        t.row(
            &with(&["--png", &png, "--png-every", "0"]),
            2,
            "invalid value '0' for '--png-every <K>': must be at least 1",
        );
        for s in ["0", "65"] {
            t.row(
                &with(&["--record", &rec, "--record-scale", s]),
                2,
                &format!(
                    "invalid value '{s}' for '--record-scale <S>': must be 1 to 64 pixels per node spacing"
                ),
            );
        }
        for s in ["1", "65"] {
            t.row(
                &with(&["--png", &png, "--png-scale", s]),
                2,
                &format!(
                    "invalid value '{s}' for '--png-scale <S>': must be 2 to 64 pixels per node spacing"
                ),
            );
        }
    }
    for s in ["1", "1000"] {
        t.row(
            &["replay", &good, "--png", &png, "--png-scale", s],
            2,
            &format!("invalid value '{s}' for '--png-scale <S>': must be 2 to 64"),
        );
    }
}

/// Sizes too small for the geometry, and sizes, scales and counts too large to run.
fn sizes(t: &mut Table, i: &Inputs) {
    let out = i.p("size-out");
    let plan = i.p("size-plan");
    #[rustfmt::skip]
    let pile_plan = |sizes: &str| cat(&["sweep", "plan", "--sizes", sizes, "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan], &[]);
    #[rustfmt::skip]
    let silo_plan = |extra: &[&str]| cat(&["sweep", "plan", "--kind", "silo", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan], extra);
    #[rustfmt::skip]
    let rows: Vec<(Vec<String>, &str)> = vec![
        (cat(&["gas", "--width", "1", "--height", "1"], &[]), "--width/--height 1×1: both sides must be at least 2"),
        (cat(&["gas", "--width", "1000000", "--height", "1000000"], &[]), "--width/--height 1000000×1000000: the nodes would need"),
        (cat(&["gas", "--width", "99999999999999999999999"], &[]), "invalid value '99999999999999999999999' for '--width <WIDTH>': not a whole number"),
        (cat(&["pile", "--size", "2", "--out", &out], &[]), "--size 2: the half-pile needs at least 4 support columns"),
        (cat(&["pile", "--size", "0", "--out", &out], &[]), "--size 0: the half-pile needs at least 4 support columns"),
        (cat(&["pile", "--size", "100000000", "--out", &out], &[]), "--size 100000000: the box would hold"),
        (cat(&["silo", "--width", "3", "--out", &out], &[]), "--width 3: the silo needs at least 8 columns"),
        (cat(&["silo", "--width", "100000000", "--out", &out], &[]), "--width 100000000: the box would hold"),
        (cat(&["silo", "--extra-rows", "100000000", "--width", "8", "--out", &out], &[]), "--extra-rows 100000000: the box would hold"),
        (cat(&["gates", "--sizes", "2"], &[]), "--sizes: every L must be at least 4"),
        (cat(&["gates", "--sizes", "24,0"], &[]), "--sizes: every L must be at least 4"),
        (cat(&["gates", "--silo-width", "3"], &[]), "G4's silo: --silo-width 3: the silo needs at least 8 columns"),
        (cat(&["gates", "--silo-width", "100000000"], &[]), "G4's silo: --silo-width 100000000: the box would hold"),
        (cat(&["gates", "--silo-extra-rows", "100000000"], &[]), "G4's silo: --silo-extra-rows 100000000: the box would hold"),
        (pile_plan("2"), "--sizes 2: the half-pile needs at least 4 support columns"),
        (pile_plan("8,100000000"), "--sizes 100000000: the box would hold"),
        (silo_plan(&["--width", "3"]), "--width 3: the silo needs at least 8 columns"),
        (silo_plan(&["--width", "100000000"]), "--width 100000000: the box would hold"),
        (silo_plan(&["--width", "8", "--extra-rows", "100000000"]), "--extra-rows 100000000: the box would hold"),
    ];
    for (args, says) in rows {
        t.row(&args, 2, says);
    }
    #[rustfmt::skip]
    t.row(
        &["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "100000000", "--grains", "1", "--out", &plan],
        2,
        "--runs 100000000: 100000000 tasks (sizes × frictions × runs) is more than one sweep holds",
    );
    #[rustfmt::skip]
    t.row(
        &["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "99999999999", "--grains", "1", "--out", &plan],
        2,
        "invalid value '99999999999' for '--runs <RUNS>': not a whole number",
    );
    #[rustfmt::skip]
    t.row(
        &["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--runs", "2", "--out", &plan],
        2,
        "the argument '--runs <RUNS>' cannot be used multiple times",
    );
    t.row(
        &[
            "sweep",
            "run",
            &i.p("plan"),
            "--task",
            "99999999999999999999999",
        ],
        2,
        "invalid value '99999999999999999999999' for '--task <TASK>': number too large",
    );
    t.row(
        &["sweep", "run", &i.p("plan"), "--task", "1"],
        2,
        "task 1 is out of range: this sweep has 1 tasks, numbered 0..=0",
    );
}

/// Values that are not numbers, or negative where a count is asked for.
fn not_numbers(t: &mut Table, i: &Inputs) {
    let out = i.p("num-out");
    let plan = i.p("plan");
    let new_plan = i.p("num-plan");
    let good = i.p("good.mcap");
    let rec = i.p("num.mcap");
    let empty = i.p("empty");
    #[rustfmt::skip]
    let rows: &[(&[&str], &str)] = &[
        (&["gas", "--steps", "x"], "invalid value 'x' for '--steps <STEPS>': invalid digit found in string"),
        (&["gas", "--width", "1.5"], "invalid value '1.5' for '--width <WIDTH>': not a whole number"),
        (&["gas", "--height", "ten"], "invalid value 'ten' for '--height <HEIGHT>': not a whole number"),
        (&["gas", "--seed", "0x10"], "invalid value '0x10' for '--seed <SEED>'"),
        (&["pile", "--warmup", "x", "--out", &out], "invalid value 'x' for '--warmup <WARMUP>': warmup x: a number of grains or `auto`"),
        (&["pile", "--size", "big", "--out", &out], "invalid value 'big' for '--size <SIZE>'"),
        (&["pile", "--checkpoint-every", "soon", "--out", &out], "invalid value 'soon' for '--checkpoint-every <CHECKPOINT_EVERY>'"),
        (&["pile", "--record", &rec, "--record-min-lifetime", "x", "--out", &out], "invalid value 'x' for '--record-min-lifetime <T>'"),
        (&["silo", "--extra-rows", "many", "--out", &out], "invalid value 'many' for '--extra-rows <EXTRA_ROWS>'"),
        (&["gates", "--warmup", "auto"], "invalid value 'auto' for '--warmup <WARMUP>'"),
        (&["gates", "--sizes", "x"], "invalid value 'x' for '--sizes <SIZES>'"),
        (&["gates", "--silo-runs", "three"], "invalid value 'three' for '--silo-runs <SILO_RUNS>'"),
        (&["reproduce", "--seed", "x", "--out", &out], "invalid value 'x' for '--seed <SEED>'"),
        (&["bench", "--reps", "x"], "invalid value 'x' for '--reps <REPS>': not a whole number"),
        (&["sweep", "plan", "--sizes", "x", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &new_plan], "invalid value 'x' for '--sizes <SIZES>'"),
        (&["sweep", "plan", "--sizes", "8,-3", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &new_plan], "invalid value '-3' for '--sizes <SIZES>'"),
        (&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--warmup", "some", "--out", &new_plan], "invalid value 'some' for '--warmup <WARMUP>': warmup some: a number of grains or `auto`"),
        (&["sweep", "run", &plan, "--task", "x"], "invalid value 'x' for '--task <TASK>'"),
        (&["sweep", "submit", &plan, "--dry-run", "--max-parallel", "x"], "invalid value 'x' for '--max-parallel <MAX_PARALLEL>': not a whole number"),
        (&["analyze", &empty, "--out", &out, "--bins-per-decade", "0"], "invalid value '0' for '--bins-per-decade <BINS_PER_DECADE>': must be a positive number"),
        (&["analyze", &empty, "--out", &out, "--bins-per-decade", "nan"], "invalid value 'nan' for '--bins-per-decade <BINS_PER_DECADE>': must be a positive number"),
        (&["analyze", &empty, "--out", &out, "--min-count", "x"], "invalid value 'x' for '--min-count <MIN_COUNT>'"),
        (&["analyze", &empty, "--out", &out, "--boot", "1.5"], "invalid value '1.5' for '--boot <BOOT>'"),
        (&["analyze", &empty, "--out", &out, "--gamma", "x"], "invalid value 'x' for '--gamma <GAMMA>'"),
        (&["replay", &good, "--every", "x"], "invalid value 'x' for '--every <K>'"),
        (&["replay", &good, "--grain", "x"], "invalid value 'x' for '--grain <N>'"),
        (&["rules", "show", "N S", "--context", "16"], "invalid value '16' for '--context <CONTEXT>': 16 is not in 0..16"),
        (&["rules", "show", "N S", "--context", "x"], "invalid value 'x' for '--context <CONTEXT>'"),
        (&["rules", "show", "N S", "--blocked", "64"], "invalid value '64' for '--blocked <BLOCKED>': a 6-bit mask (decimal, 0b…, 0x…)"),
        (&["rules", "show", "N S", "--blocked", "x"], "invalid value 'x' for '--blocked <BLOCKED>': a 6-bit mask"),
    ];
    for (args, says) in rows {
        t.row(args, 2, says);
    }
    // A negative number where a count is asked for is not a value at all.
    #[rustfmt::skip]
    let negative: &[&[&str]] = &[
        &["gas", "--steps", "-1"],
        &["gas", "--width", "-3"],
        &["gas", "--seed", "-1"],
        &["pile", "--size", "-1", "--out", &out],
        &["pile", "--grains", "-5", "--out", &out],
        &["silo", "--extra-rows", "-1", "--out", &out],
        &["gates", "--silo-runs", "-1"],
        &["bench", "--reps", "-1"],
        &["sweep", "run", &plan, "--task", "-1"],
        &["analyze", &empty, "--out", &out, "--boot", "-1"],
        &["replay", &good, "--grain", "-1"],
        &["rules", "show", "N S", "--context", "-1"],
    ];
    for args in negative {
        let v = args
            .iter()
            .find(|a| a.starts_with('-') && a[1..].starts_with(|c: char| c.is_ascii_digit()))
            .unwrap();
        t.row(args, 2, &format!("unexpected argument '{v}' found"));
    }
}

/// Unknown commands and flags, stray operands, values given to switches, missing arguments.
fn usage(t: &mut Table, i: &Inputs) {
    let out = i.p("usage-out");
    let plan = i.p("plan");
    let good = i.p("good.mcap");
    let empty = i.p("empty");
    t.row(&["bogus"], 2, "unrecognized subcommand 'bogus'");
    t.row(&["rules", "bogus"], 2, "unrecognized subcommand 'bogus'");
    t.row(&["sweep", "bogus"], 2, "unrecognized subcommand 'bogus'");
    #[rustfmt::skip]
    let every: &[&[&str]] = &[
        &["gas"], &["pile", "--out", &out], &["silo", "--out", &out], &["gates"],
        &["reproduce", "--out", &out], &["bench"], &["rules", "check"], &["rules", "show", "N"],
        &["rules", "dump"], &["rules", "diff", &empty, &empty], &["rules", "audit"],
        &["rules", "circuits"],
        &["sweep", "plan"], &["sweep", "run", &plan], &["sweep", "local", &plan],
        &["sweep", "submit", &plan], &["sweep", "status", &plan], &["sweep", "merge", &plan],
        &["analyze", &empty, "--out", &out], &["replay", &good],
    ];
    for base in every {
        let mut args = base.to_vec();
        args.push("--bogus");
        t.row(&args, 2, "unexpected argument '--bogus' found");
    }
    #[rustfmt::skip]
    let rows: &[(&[&str], &str)] = &[
        (&["gas", "extra"], "unexpected argument 'extra' found"),
        (&["rules", "check", "extra"], "unexpected argument 'extra' found"),
        (&["sweep", "merge", &plan, "extra"], "unexpected argument 'extra' found"),
        (&["replay", &good, &good], "unexpected argument"),
        (&["gas", "--json=yes"], "unexpected value 'yes' for '--json' found"),
        (&["bench", "--json=2"], "unexpected value '2' for '--json' found"),
        (&["sweep", "status", &plan, "--json=1"], "unexpected value '1' for '--json' found"),
        (&["replay", &good, "--info=1"], "unexpected value '1' for '--info' found"),
        (&["gas", "--pk"], "a value is required for '--pk <P_K>' but none was supplied"),
        (&["pile", "--resume"], "a value is required for '--resume <DIR>' but none was supplied"),
        (&["sweep", "submit", &plan, "--partition"], "a value is required for '--partition <PARTITION>'"),
        (&["analyze"], "the following required arguments were not provided: --out <OUT>, <DIRS>..."),
        (&["analyze", "--out", &out], "the following required arguments were not provided: <DIRS>..."),
        (&["analyze", &empty], "the following required arguments were not provided: --out <OUT>"),
        (&["replay"], "the following required arguments were not provided: <FILE>"),
        (&["rules", "show"], "the following required arguments were not provided: <STATE>"),
        (&["rules", "diff"], "the following required arguments were not provided: <A>, <B>"),
        (&["rules", "diff", &empty], "the following required arguments were not provided: <B>"),
        (&["sweep", "run"], "the following required arguments were not provided: <DIR>"),
        (&["sweep", "local"], "the following required arguments were not provided: <DIR>"),
        (&["sweep", "submit"], "the following required arguments were not provided: <DIR>"),
        (&["sweep", "status"], "the following required arguments were not provided: <DIR>"),
        (&["sweep", "merge"], "the following required arguments were not provided: <DIR>"),
        (&["sweep", "plan", "--sizes", "8", "--out", &out], "the following required arguments were not provided: --pmu <PMU>, --runs <RUNS>, --grains <GRAINS>"),
        (&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1"], "the following required arguments were not provided: --out <OUT>"),
        (&["sweep", "plan", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &out], "--sizes: give at least one value"),
        (&["sweep", "plan", "--kind", "silo", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &out], "--width: give at least one value"),
    ];
    for (args, says) in rows {
        t.row(args, 2, says);
    }
    // (inside a Slurm array job the task comes from the environment)
    if std::env::var_os("SLURM_ARRAY_TASK_ID").is_none() {
        t.row(
            &["sweep", "run", &plan],
            2,
            "no task given: pass --task N (0..=0) or run inside a Slurm array job",
        );
    }
}

/// Bad names and notations: enums, ranges, grain selections, states, Slurm options.
fn strings(t: &mut Table, i: &Inputs) {
    let good = i.p("good.mcap");
    let out = i.p("str-out");
    let plan = i.p("plan");
    let new_plan = i.p("str-plan");
    let empty = i.p("empty");
    let rec = i.p("str.mcap");
    #[rustfmt::skip]
    let rows: &[(&[&str], &str)] = &[
        (&["analyze", &empty, "--out", &out, "--lifetime-from", "birth"], "invalid value 'birth' for '--lifetime-from <LIFETIME_FROM>' [possible values: injection, contact, motion]"),
        (&["analyze", &empty, "--out", &out, "--t-range", "5"], "invalid value '5' for '--t-range <LO:HI>': expected LO:HI"),
        (&["analyze", &empty, "--out", &out, "--t-range", "5:2"], "invalid value '5:2' for '--t-range <LO:HI>': expected LO:HI with 0 < LO < HI"),
        (&["analyze", &empty, "--out", &out, "--m-range", "0:2"], "invalid value '0:2' for '--m-range <LO:HI>': expected LO:HI with 0 < LO < HI"),
        (&["analyze", &empty, "--out", &out, "--e-range", "a:b"], "invalid value 'a:b' for '--e-range <LO:HI>': expected LO:HI with 0 < LO < HI"),
        (&["rules", "dump", "--format", "xml"], "invalid value 'xml' for '--format <FORMAT>' [possible values: csv, markdown, json]"),
        (&["rules", "dump", "--family", "magic"], "invalid value 'magic' for '--family <FAMILY>' [possible values: collision, friction, gravity, bond, support]"),
        (&["rules", "show", "N", "--family", "magic"], "invalid value 'magic' for '--family <FAMILY>'"),
        (&["sweep", "plan", "--kind", "gas", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &new_plan], "invalid value 'gas' for '--kind <KIND>' [possible values: pile, silo]"),
        (&["pile", "--record", &rec, "--record-grains", "5..2", "--out", &out], "--record-grains 5..2: the range is empty (B must exceed A)"),
        (&["pile", "--record", &rec, "--record-grains", "3..3", "--out", &out], "--record-grains 3..3: the range is empty"),
        (&["pile", "--record", &rec, "--record-grains", "abc", "--out", &out], "--record-grains abc: expected A..B (grains A to B-1 of grains.csv), A.. or N"),
        (&["silo", "--record", &rec, "--record-grains", "x..", "--out", &out], "--record-grains x..: expected A..B"),
        (&["sweep", "submit", &plan, "--dry-run", "--partition", "a b"], "--partition \"a b\": use letters, digits and _ . , : - + only"),
        (&["sweep", "submit", &plan, "--dry-run", "--partition", "x;rm"], "--partition \"x;rm\": use letters, digits"),
        (&["sweep", "submit", &plan, "--dry-run", "--time", ""], "--time \"\": use letters, digits and _ . , : - + only"),
        (&["sweep", "submit", &plan, "--dry-run", "--time", "1 h"], "--time \"1 h\": use letters, digits"),
        (&["sweep", "submit", &plan, "--dry-run", "--time", "abc"], "--time abc: not a Slurm time limit: MINUTES, MINUTES:SECONDS"),
        (&["sweep", "submit", &plan, "--dry-run", "--time", "1:2:3:4"], "--time 1:2:3:4: not a Slurm time limit"),
        (&["sweep", "submit", &plan, "--dry-run", "--time", "2-"], "--time 2-: not a Slurm time limit"),
        (&["replay", &good, "--grain", "5"], "grain 5 is not in this recording (recorded grains: none)"),
        (&["replay", &good, "--grain", "5", "--info"], "grain 5 is not in this recording"),
    ];
    for (args, says) in rows {
        t.row(args, 2, says);
    }
    // States for `rules show` (collision family unless said).
    #[rustfmt::skip]
    let states: &[(&[&str], &str)] = &[
        (&["xyz"], "unknown token 'xyz' in state (movers N NE SE S SW NW, centre o, rest rN…rNW, '-')"),
        (&["N-S"], "unknown token 'N-S' in state"),
        (&["rQ"], "unknown token 'rQ' in state"),
        (&["0xZZ"], "unknown token '0xZZ' in state"),
        (&["0b102"], "unknown token '0b102' in state"),
        (&["8192"], "state 8192 is out of range (0..8191 = half-bond pattern·128 + node byte)"),
        (&["0x2000"], "state 8192 is out of range"),
        (&["99999999999"], "state 99999999999 is out of range"),
        (&["N N"], "'N' is named twice in state 'N N' (a slot holds one particle)"),
        (&["o S o"], "'o' is named twice in state 'o S o'"),
        (&["rNE N rNE"], "'rNE' is named twice"),
        (&["X", "--family", "bond"], "bond state 'X': two sides X Y from 0, M, R (Y also W), e.g. \"M R\""),
        (&["M", "--family", "bond"], "bond state 'M': two sides X Y"),
        (&["W M", "--family", "bond"], "bond state 'W M': two sides X Y"),
        (&["M R 0", "--family", "bond"], "bond state 'M R 0': two sides X Y"),
        (&["solid", "--family", "support"], "support state 'solid': three classes SE S SW from none, solid, bulk, fbulk, perched, fperched"),
        (&["solid bulk foo", "--family", "support"], "support state 'solid bulk foo': three classes"),
        (&["solid bulk none none", "--family", "support"], "support state 'solid bulk none none': three classes"),
    ];
    for (rest, says) in states {
        let mut args = vec!["rules", "show"];
        args.extend_from_slice(rest);
        t.row(&args, 2, says);
    }
}

/// Flags that exclude each other, and options that do not apply.
fn conflicts(t: &mut Table, i: &Inputs) {
    let run = i.p("exists");
    let out = i.p("conflict-out");
    let plan = i.p("conflict-plan");
    let rec = i.p("conflict.mcap");
    let rules = i.p("broken-rules");
    // `pile --resume` takes every setting from its checkpoint.
    for (flag, value, shown) in [
        ("--size", Some("30"), "'--size <SIZE>'"),
        ("--grains", Some("5"), "'--grains <GRAINS>'"),
        ("--warmup", Some("3"), "'--warmup <WARMUP>'"),
        (
            "--max-updates-per-grain",
            Some("3"),
            "'--max-updates-per-grain <MAX_UPDATES_PER_GRAIN>'",
        ),
        ("--seed", Some("5"), "'--seed <SEED>'"),
        ("--out", Some(out.as_str()), "'--out <OUT>'"),
        ("--force", None, "'--force'"),
        ("--full-updates", None, "'--full-updates'"),
        ("--pmu", Some("0.3"), "'--pmu <P_MU>'"),
        ("--pk", Some("0.3"), "'--pk <P_K>'"),
        ("--pg", Some("0.3"), "'--pg <P_G>'"),
        ("--rules", Some(rules.as_str()), "'--rules <DIR>'"),
    ] {
        let mut args = vec!["pile", "--resume", &run, flag];
        args.extend(value);
        t.row(
            &args,
            2,
            &format!("the argument '--resume <DIR>' cannot be used with {shown}"),
        );
    }
    #[rustfmt::skip]
    let rows: &[(&[&str], &str)] = &[
        (&["gas", "--periodic", "--closed"], "the argument '--periodic' cannot be used with '--closed'"),
        (&["gas", "--closed", "--periodic"], "the argument '--closed' cannot be used with '--periodic'"),
        (&["reproduce", "--quick", "--full", "--out", &out], "the argument '--quick' cannot be used with '--full'"),
        (&["gates", "--silo-only", "--sizes", "24"], "the argument '--silo-only' cannot be used with '--sizes <SIZES>'"),
        (&["gates", "--silo-only", "--quick"], "the argument '--silo-only' cannot be used with '--quick'"),
        (&["gates", "--silo-only", "--silo-runs", "0"], "--silo-only with --silo-runs 0 runs nothing"),
        (&["gates", "--silo-pmu", "0.5"], "--silo-pmu: G4 needs at least two friction values"),
        (&["gates", "--silo-pmu", "0.5,0.3"], "--silo-pmu: the values must rise"),
        (&["gas", "--record-grains", "1..3"], "--record-grains and --record-min-lifetime need --record FILE or --png DIR"),
        (&["pile", "--record-min-lifetime", "5", "--out", &out], "--record-grains and --record-min-lifetime need --record FILE or --png DIR"),
        (&["gas", "--record", &rec, "--record-grains", "1..3"], "--record-grains and --record-min-lifetime apply to pile and silo runs; a gas has no grains"),
        (&["gas", "--record", &rec, "--record-min-lifetime", "5"], "apply to pile and silo runs; a gas has no grains"),
        (&["silo", "--record", &rec, "--record-min-lifetime", "5", "--out", &out], "--record-min-lifetime applies to the pile (the silo's avalanches overlap); use --record-grains"),
        (&["reproduce", "--pmu", "0.5", "--out", &out], "unexpected argument '--pmu' found"),
        (&["silo", "--resume", &run], "unexpected argument '--resume' found"),
        (&["sweep", "plan", "--sizes", "8", "--width", "40", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan], "--width is for --kind silo; a pile sweep takes --sizes"),
        (&["sweep", "plan", "--sizes", "8", "--extra-rows", "5", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan], "--extra-rows is for --kind silo"),
        (&["sweep", "plan", "--kind", "silo", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan], "--sizes is for --kind pile; a silo sweep takes --width"),
    ];
    for (args, says) in rows {
        t.row(args, 2, says);
    }
}

/// Inputs that do not exist or are not what they should be.
fn inputs(t: &mut Table, i: &Inputs) {
    let missing = i.p("missing");
    let file = i.p("file.txt");
    let empty = i.p("empty");
    let out = i.p("input-out");
    let plan = i.p("input-plan");
    let good = i.p("good.mcap");
    // --rules: a directory that is not there, or a file.
    #[rustfmt::skip]
    let with_rules: &[&[&str]] = &[
        &["gas"], &["pile", "--out", &out], &["silo", "--out", &out], &["gates"],
        &["reproduce", "--out", &out], &["rules", "check"], &["rules", "show", "N S"],
        &["rules", "dump"], &["rules", "audit"], &["replay", &good],
        &["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan],
    ];
    for base in with_rules {
        let mut args = base.to_vec();
        args.extend(["--rules", &missing]);
        t.row(
            &args,
            2,
            &format!("--rules {missing}: No such file or directory"),
        );
    }
    for base in [&["gas"][..], &["pile", "--out", &out], &["rules", "check"]] {
        let mut args = base.to_vec();
        args.extend(["--rules", &file]);
        t.row(&args, 2, &format!("--rules {file}: not a directory"));
    }
    t.row(
        &["rules", "diff", &missing, &empty],
        2,
        &format!("{missing}: No such file or directory"),
    );
    t.row(
        &["rules", "diff", &i.p("broken-rules"), &file],
        2,
        &format!("{file}: not a directory"),
    );
    // Sweep directories: missing, a file, no manifest, a manifest of garbage or of nothing.
    for sub in ["run", "local", "submit", "status", "merge"] {
        for (dir, says) in [
            (
                &missing,
                "no such directory (a sweep directory is made by `gmlg sweep plan`)",
            ),
            (
                &file,
                "a file, not a directory (a sweep directory is made by `gmlg sweep plan`)",
            ),
            (&empty, "manifest.jsonl: cannot read the manifest"),
            (&i.p("badplan"), "manifest.jsonl:1: not a gmlg sweep header"),
            (
                &i.p("emptyplan"),
                "manifest.jsonl:1: empty manifest: no header line",
            ),
        ] {
            let at = if says.starts_with("manifest") {
                "/"
            } else {
                ": "
            };
            t.row(&["sweep", sub, dir], 2, &format!("{dir}{at}{says}"));
        }
    }
    t.row(
        &["sweep", "merge", &i.p("plan")],
        1,
        "1 of 1 tasks are not done (0 missing); run them (gmlg sweep local/run/submit) or merge what is there with --partial",
    );
    // Recordings: missing, a directory, empty, text, cut short (exit 2: bad input).
    #[rustfmt::skip]
    let recordings: &[(&[&str], String)] = &[
        (&["replay", &i.p("missing.mcap")], format!("{}: no such file", i.p("missing.mcap"))),
        (&["replay", &empty], format!("{empty}: a directory, not a recording")),
        (&["replay", &i.p("empty.mcap")], "not an MCAP file (it does not start with the MCAP magic bytes)".into()),
        (&["replay", &i.p("text.mcap"), "--info"], "not an MCAP file".into()),
        (&["replay", &file], format!("{file}: not an MCAP file")),
        (&["replay", &i.p("cut.mcap")], "the file is damaged or cut short after 0 complete messages".into()),
        (&["replay", &i.p("cut.mcap"), "--allow-truncated"], "an MCAP file, but not a gmlg recording".into()),
    ];
    for (args, says) in recordings {
        t.row(args, 2, says);
    }
    t.row(
        &["replay", &i.p("cut.mcap"), "--quiet"],
        2,
        "`--allow-truncated` replays what is readable",
    );
    // Run directories for analyze and pile --resume; the C yardstick for bench.
    #[rustfmt::skip]
    let rows: &[(&[&str], String)] = &[
        (&["analyze", &missing, "--out", &out], format!("{missing}: not a directory")),
        (&["analyze", &file, "--out", &out], format!("{file}: not a directory")),
        (&["analyze", &empty, "--out", &out], format!("{empty}: neither a pile output (grains.csv + run.json), a silo output (slope.csv + angle.json) nor a merged sweep (index.json)")),
        (&["analyze", &i.p("plan"), &empty, "--out", &out], format!("{}: neither a pile output", i.p("plan"))),
        (&["pile", "--resume", &missing], format!("{missing}: no checkpoint.json: not an interrupted pile run directory")),
        (&["pile", "--resume", &empty], format!("{empty}: no checkpoint.json")),
        (&["pile", "--resume", &file], format!("{file}: no checkpoint.json")),
        (&["bench", "--baseline", &missing, "--reps", "1"], format!("{missing}: no fhp.c here: not the C yardstick's directory")),
        (&["bench", "--baseline", &empty, "--reps", "1"], format!("{empty}: no fhp.c here")),
    ];
    for (args, says) in rows {
        t.row(args, 2, says);
    }
}

/// Rule sets that do not compile (exit 1, the rule-file errors after the first line).
fn rule_files(t: &mut Table, i: &Inputs) {
    let broken = i.p("broken-rules");
    let empty = i.p("empty");
    let out = i.p("rules-out");
    let plan = i.p("rules-plan");
    let good = i.p("good.mcap");
    let unknown = "collision.rules:5:3: unknown parameter 'p_x' (known: p_k, p_mu, p_g and names defined by `let`)";
    let unread = "collision.rules:1:1: cannot read: No such file or directory";
    #[rustfmt::skip]
    let run: &[&[&str]] = &[
        &["gas"], &["pile", "--out", &out], &["silo", "--out", &out], &["gates"],
        &["reproduce", "--out", &out], &["replay", &good],
        &["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", &plan],
    ];
    for base in run {
        for (dir, says) in [(&broken, unknown), (&empty, unread)] {
            let mut args = base.to_vec();
            args.extend(["--rules", dir]);
            t.rules_row(&args, "rule set is invalid:", &format!("{dir}/{says}"));
        }
    }
    // The rules tools give the first error on the first line, and count them last.
    #[rustfmt::skip]
    let tools: &[&[&str]] = &[
        &["rules", "check"], &["rules", "show", "N S"], &["rules", "dump"], &["rules", "audit"],
    ];
    for base in tools {
        let mut args = base.to_vec();
        args.extend(["--rules", &broken]);
        t.rules_row(
            &args,
            "collision.rules:5:3: unknown parameter 'p_x'",
            &format!("{broken}: 1 error(s)"),
        );
        let mut args = base.to_vec();
        args.extend(["--rules", &empty]);
        t.rules_row(
            &args,
            "collision.rules:1:1: cannot read",
            &format!("{empty}: 5 error(s)"),
        );
    }
    let builtin = concat!(env!("CARGO_MANIFEST_DIR"), "/rules");
    t.rules_row(
        &["rules", "diff", &broken, builtin],
        "unknown parameter 'p_x'",
        &format!("{broken}: 1 error(s)"),
    );
    t.rules_row(
        &["rules", "diff", builtin, &empty],
        "cannot read",
        &format!("{empty}: 5 error(s)"),
    );
}

/// Outputs that exist, are files, or cannot be made.
fn outputs(t: &mut Table, i: &Inputs) {
    let exists = i.p("exists");
    let file = i.p("file.txt");
    let existing = i.p("existing.mcap");
    let out = i.p("output-out");
    let good = i.p("good.mcap");
    #[rustfmt::skip]
    let plan_args = |o: &str| cat(&["sweep", "plan", "--sizes", "8", "--pmu", "0.5", "--runs", "1", "--grains", "1", "--out", o], &[]);
    #[rustfmt::skip]
    let rows: Vec<(Vec<String>, String)> = vec![
        (vec!["pile".into(), "--out".into(), exists.clone()], format!("--out {exists}: already exists; use --force to overwrite, or --resume to continue")),
        (vec!["silo".into(), "--out".into(), exists.clone()], format!("--out {exists}: already exists; use --force to overwrite")),
        (plan_args(&exists), format!("--out {exists}: already exists; a plan goes into a new directory (choose another name or remove it)")),
        (plan_args(&file), format!("--out {file}: already exists; a plan goes into a new directory")),
        (vec!["pile".into(), "--out".into(), file.clone()], format!("--out {file}: is a file, not a directory")),
        (vec!["pile".into(), "--out".into(), file.clone(), "--force".into()], format!("--out {file}: is a file, not a directory")),
        (vec!["silo".into(), "--out".into(), file.clone(), "--force".into()], format!("--out {file}: is a file, not a directory")),
        (vec!["reproduce".into(), "--out".into(), file.clone()], format!("--out {file}: is a file")),
    ];
    for (args, says) in rows {
        t.row(&args, 2, &says);
    }
    for base in [
        vec!["gas"],
        vec!["pile", "--out", &out],
        vec!["silo", "--out", &out],
    ] {
        let with = |extra: &[&str]| cat(&base, extra);
        t.row(
            &with(&["--record", &existing]),
            2,
            &format!("--record {existing}: the file exists; use --force to overwrite it"),
        );
        let txt = i.p("frames.txt");
        t.row(
            &with(&["--record", &txt]),
            2,
            &format!("--record {txt}: the file name must end in .mcap (Foxglove) or .rrd (Rerun)"),
        );
        let nodir = i.p("missing/x.mcap");
        t.row(
            &with(&["--record", &nodir]),
            2,
            &format!(
                "--record {nodir}: the directory {} does not exist",
                i.p("missing")
            ),
        );
        t.row(
            &with(&["--png", &file]),
            2,
            &format!("--png {file}: is a file, not a directory"),
        );
        if !cfg!(feature = "rerun") {
            let rrd = i.p("x.rrd");
            t.row(
                &with(&["--record", &rrd]),
                2,
                &format!("--record {rrd}: this gmlg was built without the `rerun` feature"),
            );
        }
    }
    t.row(
        &["replay", &good, "--png", &file],
        2,
        &format!("--png {file}: is a file, not a directory"),
    );
    let txt = i.p("out.txt");
    t.row(
        &["replay", &good, "--to", &txt],
        2,
        &format!("--to {txt}: the file name must end in .rrd"),
    );
    if !cfg!(feature = "rerun") {
        let rrd = i.p("out.rrd");
        let png = i.p("replay-png");
        t.row(
            &["replay", &good, "--png", &png, "--to", &rrd],
            2,
            &format!("--to {rrd}: this gmlg was built without the `rerun` feature"),
        );
    }
}

/// Check one case: its exit code and message, with and without RUST_BACKTRACE=1.
fn check(case: &Case, d: &Path) -> Result<(), String> {
    let args: Vec<&str> = case.args.iter().map(|s| s.as_str()).collect();
    let before = tree(d);
    let t0 = Instant::now();
    let (code, out, err) = gmlg(&args);
    let took = t0.elapsed();
    let bt = gmlg_backtrace(&case.args);
    let after = tree(d);
    let fail = |why: &str| Err(format!("{args:?}: {why}\n  exit {code}, stderr: {err}"));
    if code != case.code {
        return fail(&format!("exit code {code}, expected {}", case.code));
    }
    if !err.contains(&case.says) {
        return fail(&format!("stderr does not contain {:?}", case.says));
    }
    if !out.is_empty() {
        return fail(&format!("stdout not empty: {out}"));
    }
    let lines: Vec<&str> = err.trim_end().lines().collect();
    let first = lines.first().copied().unwrap_or("");
    if !first.starts_with("error: ") {
        return fail("the first line is not `error: …`");
    }
    match case.form {
        Form::OneLine if lines.len() != 1 => return fail("not one line"),
        Form::RuleFile(f) if !first.contains(f) || lines.len() < 2 => {
            return fail(&format!(
                "not `error: …{f}…` followed by the rule-file errors"
            ));
        }
        _ => {}
    }
    if before != after {
        let new: Vec<_> = after.keys().filter(|p| !before.contains_key(*p)).collect();
        return fail(&format!("files written or changed (new: {new:?})"));
    }
    if took > Duration::from_secs(10) {
        return fail(&format!("took {took:?}: real work started"));
    }
    if bt != (code, out.clone(), err.clone()) {
        return fail(&format!(
            "with RUST_BACKTRACE=1: exit {}, stdout {:?}, stderr {:?}",
            bt.0, bt.1, bt.2
        ));
    }
    for e in [&err, &bt.2] {
        if e.contains("stack backtrace") || e.contains("panicked") {
            return fail("a panic or a backtrace");
        }
    }
    Ok(())
}

#[test]
fn every_bad_invocation_exits_with_its_code_and_one_line_naming_the_problem_and_writes_nothing() {
    let i = Inputs::new();
    let mut t = Table::default();
    probabilities(&mut t, &i);
    threads(&mut t, &i);
    zeros_and_scales(&mut t, &i);
    sizes(&mut t, &i);
    not_numbers(&mut t, &i);
    usage(&mut t, &i);
    strings(&mut t, &i);
    conflicts(&mut t, &i);
    inputs(&mut t, &i);
    rule_files(&mut t, &i);
    outputs(&mut t, &i);
    let mut seen = std::collections::HashSet::new();
    for c in &t.0 {
        assert!(seen.insert(&c.args), "a row twice: {:?}", c.args);
    }
    assert!(t.0.len() >= 150, "only {} rows", t.0.len());
    let failures: Vec<String> = t.0.iter().filter_map(|c| check(c, &i.d).err()).collect();
    assert!(
        failures.is_empty(),
        "{} of {} bad invocations misbehave:\n{}",
        failures.len(),
        t.0.len(),
        failures.join("\n")
    );
    assert!(!Path::new(&i.p("missing")).exists());
}
