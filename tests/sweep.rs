//! Sweeps: plan, run, skip-complete, status, merge, bad input, `sweep local` against one task at a
//! time, and a real Slurm (skipped when none is reachable; `scripts/slurm-local.sh up` makes one).

mod common;
use common::scratch;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const GMLG: &str = env!("CARGO_BIN_EXE_gmlg");

fn gmlg(args: &[&str]) -> Output {
    Command::new(GMLG)
        .args(args)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_JOB_ID")
        .env_remove("SLURM_JOB_ID")
        .output()
        .expect("running gmlg")
}

fn ok(args: &[&str]) -> String {
    let o = gmlg(args);
    assert!(
        o.status.success(),
        "gmlg {args:?} failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs gmlg, expects exit `code`, returns stderr (which must be one line).
fn fails(args: &[&str], code: i32) -> String {
    let o = gmlg(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(code),
        "gmlg {args:?}: stdout {} stderr {err}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A small pile sweep: L = 8, 10; p_mu 0.34, 0.5; `runs` runs; 30 grains after 10.
fn plan(dir: &Path, runs: &str, seed: &str) {
    ok(&[
        "sweep",
        "plan",
        "--sizes",
        "8,10",
        "--pmu",
        "0.34,0.5",
        "--runs",
        runs,
        "--grains",
        "30",
        "--warmup",
        "10",
        "--seed",
        seed,
        "--out",
        s(dir),
    ]);
}

/// Every file under `dir`, by relative path.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(base: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(base).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut m = BTreeMap::new();
    walk(dir, dir, &mut m);
    m
}

fn manifest_lines(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect()
}

fn write_lines(dir: &Path, lines: &[String]) {
    std::fs::write(dir.join("manifest.jsonl"), lines.join("\n") + "\n").unwrap();
}

#[test]
fn plan_writes_only_a_deterministic_manifest() {
    let d = scratch("plan");
    plan(&d.join("a"), "3", "7");
    plan(&d.join("b"), "3", "7");
    assert_eq!(
        tree(&d.join("a")).keys().collect::<Vec<_>>(),
        ["manifest.jsonl"]
    );
    let a = manifest_lines(&d.join("a"));
    assert_eq!(a, manifest_lines(&d.join("b")), "same plan, same manifest");
    assert_eq!(a.len(), 1 + 2 * 2 * 3);
    let h: serde_json::Value = serde_json::from_str(&a[0]).unwrap();
    assert_eq!(h["tasks"], 12);
    assert_eq!(h["master_seed"], 7);
    assert_eq!(h["gmlg_version"], gmlg::VERSION);
    let seeds: Vec<u64> = a[1..]
        .iter()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["seed"]
                .as_u64()
                .unwrap()
        })
        .collect();
    let mut uniq = seeds.clone();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), seeds.len(), "every task its own seed");
    // Another master seed: other seeds and another sweep id.
    plan(&d.join("c"), "3", "8");
    let c = manifest_lines(&d.join("c"));
    assert_ne!(a[0], c[0]);
    assert_ne!(a[1], c[1]);
    // Seeds depend on what a task is, not on the grid around it.
    ok(&[
        "sweep",
        "plan",
        "--sizes",
        "10",
        "--pmu",
        "0.5",
        "--runs",
        "3",
        "--grains",
        "30",
        "--warmup",
        "10",
        "--seed",
        "7",
        "--out",
        s(&d.join("d")),
    ]);
    let dl = manifest_lines(&d.join("d"));
    let seed_of = |l: &str| serde_json::from_str::<serde_json::Value>(l).unwrap()["seed"].clone();
    // In a, L=10 p_mu=0.5 is the last (size, p_mu) pair: tasks 9, 10, 11.
    for r in 0..3 {
        assert_eq!(seed_of(&dl[1 + r]), seed_of(&a[10 + r]));
    }
    // An existing directory is refused.
    let e = fails(
        &[
            "sweep",
            "plan",
            "--sizes",
            "8",
            "--pmu",
            "0.5",
            "--runs",
            "1",
            "--grains",
            "3",
            "--out",
            s(&d.join("a")),
        ],
        2,
    );
    assert!(e.contains("already exists"), "{e}");
    let e = fails(
        &[
            "sweep",
            "plan",
            "--sizes",
            "8",
            "--pmu",
            "1.5",
            "--runs",
            "1",
            "--grains",
            "3",
            "--out",
            s(&d.join("e")),
        ],
        2,
    );
    assert!(e.contains("'1.5'") && e.contains("a probability"), "{e}");
    assert!(!d.join("e").exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_task_runs_atomically_once_and_is_skipped_when_complete() {
    let d = scratch("run").join("sw");
    plan(&d, "1", "1");
    let out = ok(&["sweep", "run", s(&d), "--task", "2"]);
    assert!(out.contains("done in"), "{out}");
    let t2 = d.join("tasks/0002");
    for f in [
        "grains.csv",
        "run.json",
        "pile.png",
        "task.json",
        "done.json",
    ] {
        assert!(t2.join(f).exists(), "{f}");
    }
    assert_eq!(
        std::fs::read_to_string(t2.join("grains.csv"))
            .unwrap()
            .lines()
            .count(),
        31
    );
    // Nothing but the finished task in tasks/.
    let names: Vec<String> = std::fs::read_dir(d.join("tasks"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["0002"]);
    let done = std::fs::read(t2.join("done.json")).unwrap();
    let marker: serde_json::Value = serde_json::from_slice(&done).unwrap();
    let sw = gmlg::sweep::Sweep::load(&d).unwrap();
    assert_eq!(marker["sweep_id"], sw.header.sweep_id.as_str());
    assert_eq!(marker["task_hash"], sw.task_hash(2).as_str());
    // Again: nothing done, nothing touched.
    let out = ok(&["sweep", "run", s(&d), "--task", "2"]);
    assert!(out.contains("already complete"), "{out}");
    assert_eq!(std::fs::read(t2.join("done.json")).unwrap(), done);
    assert_eq!(
        gmlg::sweep::run_task(&d, 2).unwrap(),
        gmlg::sweep::TaskOutcome::Skipped
    );
    // The task index comes from SLURM_ARRAY_TASK_ID when --task is absent.
    let o = Command::new(GMLG)
        .args(["sweep", "run", s(&d)])
        .env("SLURM_ARRAY_TASK_ID", "3")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join("tasks/0003/done.json").exists());
    // Leftovers of a killed attempt (a tmp dir and a lock of a dead pid) are cleared.
    let dead = 999_999_999u32;
    std::fs::create_dir_all(d.join(format!("tasks/0001.tmp-{dead}"))).unwrap();
    std::fs::write(d.join(format!("tasks/0001.tmp-{dead}/grains.csv")), "junk").unwrap();
    std::fs::write(
        d.join("tasks/0001.lock"),
        format!(
            r#"{{"pid":{dead},"host":"{}","slurm_job":null,"started_unix_ms":0}}"#,
            gmlg::io::lock::hostname()
        ),
    )
    .unwrap();
    // An incomplete final dir (no done.json) is replaced too.
    std::fs::create_dir_all(d.join("tasks/0001")).unwrap();
    std::fs::write(d.join("tasks/0001/grains.csv"), "partial").unwrap();
    assert_eq!(sw.status()[1], gmlg::sweep::TaskState::Missing);
    ok(&["sweep", "run", s(&d), "--task", "1"]);
    assert!(d.join("tasks/0001/done.json").exists());
    assert!(!d.join(format!("tasks/0001.tmp-{dead}")).exists());
    assert!(!d.join("tasks/0001.lock").exists());
    // Out of range, no index at all.
    let e = fails(&["sweep", "run", s(&d), "--task", "4"], 2);
    assert!(
        e.contains("out of range") && e.contains("4 tasks, numbered 0..=3"),
        "{e}"
    );
    let e = fails(&["sweep", "run", s(&d)], 2);
    assert!(
        e.contains("--task N") && e.contains("SLURM_ARRAY_TASK_ID"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(d.parent().unwrap());
}

#[test]
fn status_tells_done_running_missing_failed() {
    let base = scratch("status");
    let rules = base.join("rules");
    std::fs::create_dir_all(&rules).unwrap();
    for e in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/rules")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "rules") {
            std::fs::copy(&p, rules.join(p.file_name().unwrap())).unwrap();
        }
    }
    let d = base.join("sw");
    ok(&[
        "sweep",
        "plan",
        "--sizes",
        "8",
        "--pmu",
        "0.34,0.5",
        "--runs",
        "2",
        "--grains",
        "30",
        "--warmup",
        "10",
        "--rules",
        s(&rules),
        "--out",
        s(&d),
    ]);
    ok(&["sweep", "run", s(&d), "--task", "0"]);
    // Task 1 fails: its rule directory is gone (as on a node that cannot see it).
    std::fs::rename(&rules, base.join("rules-moved")).unwrap();
    let o = gmlg(&["sweep", "run", s(&d), "--task", "1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("task 1 failed"));
    let f: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("tasks/0001.failed.json")).unwrap()).unwrap();
    assert!(!f["error"].as_str().unwrap().is_empty());
    assert!(!d.join("tasks/0001").exists());
    // Task 2 "runs": a lock held by a live process (this test).
    std::fs::write(
        d.join("tasks/0002.lock"),
        format!(
            r#"{{"pid":{},"host":"{}","slurm_job":null,"started_unix_ms":0}}"#,
            std::process::id(),
            gmlg::io::lock::hostname()
        ),
    )
    .unwrap();
    let out = ok(&["sweep", "status", s(&d)]);
    let state = |n: usize| {
        out.lines()
            .find(|l| l.split_whitespace().next() == Some(&n.to_string()))
            .and_then(|l| l.split_whitespace().nth(1))
            .unwrap()
            .to_string()
    };
    assert_eq!(
        [state(0), state(1), state(2), state(3)],
        ["done", "failed", "running", "missing"],
        "{out}"
    );
    assert!(
        out.contains("4 tasks: 1 done, 1 running, 1 missing, 1 failed"),
        "{out}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&ok(&["sweep", "status", s(&d), "--json"])).unwrap();
    assert_eq!(j["tasks"][1]["status"], "failed");
    // Running elsewhere: `run` refuses, `local` leaves it alone.
    let o = gmlg(&["sweep", "run", s(&d), "--task", "2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already running"));
    // A tmp dir of a live process also counts as running.
    std::fs::remove_file(d.join("tasks/0002.lock")).unwrap();
    std::fs::create_dir_all(d.join(format!("tasks/0003.tmp-{}", std::process::id()))).unwrap();
    let out = ok(&["sweep", "status", s(&d)]);
    assert!(
        out.contains("1 done, 1 running, 1 missing, 1 failed"),
        "{out}"
    );
    // With the rules back, the failed task succeeds and its failure record goes.
    std::fs::rename(base.join("rules-moved"), &rules).unwrap();
    ok(&["sweep", "run", s(&d), "--task", "1"]);
    assert!(!d.join("tasks/0001.failed.json").exists());
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn local_equals_one_task_at_a_time_and_merges_byte_identically() {
    let base = scratch("local");
    let (a, b) = (base.join("a"), base.join("b"));
    plan(&a, "2", "3");
    std::fs::create_dir_all(&b).unwrap();
    std::fs::copy(a.join("manifest.jsonl"), b.join("manifest.jsonl")).unwrap();
    // Merging before anything ran: refused, with --partial too (there is nothing to merge),
    // and nothing written.
    let o = gmlg(&["sweep", "merge", s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("8 of 8 tasks are not done"));
    let o = gmlg(&["sweep", "merge", s(&a), "--partial"]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("none of the 8 tasks is done: nothing to merge"),
        "{e}"
    );
    assert!(!a.join("merged").exists(), "an empty merge written");
    let out = ok(&["sweep", "local", s(&a), "--jobs", "2", "--quiet"]);
    assert!(out.contains("8 tasks ran, 0 failed"), "{out}");
    for n in 0..8 {
        ok(&["sweep", "run", s(&b), "--task", &n.to_string()]);
    }
    // A second local run has nothing to do.
    let out = ok(&["sweep", "local", s(&a), "--jobs", "2", "--quiet"]);
    assert!(out.contains("0 tasks ran"), "{out}");
    for n in 0..8 {
        let f = format!("tasks/{n:04}/grains.csv");
        assert_eq!(
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
            "{f}"
        );
    }
    ok(&["sweep", "merge", s(&a)]);
    ok(&["sweep", "merge", s(&b)]);
    let (ma, mb) = (tree(&a.join("merged")), tree(&b.join("merged")));
    assert_eq!(ma, mb);
    let names: Vec<&String> = ma.keys().collect();
    assert_eq!(
        names,
        [
            "index.csv",
            "index.json",
            "pile/L10_pmu0.34/grains.csv",
            "pile/L10_pmu0.5/grains.csv",
            "pile/L8_pmu0.34/grains.csv",
            "pile/L8_pmu0.5/grains.csv"
        ]
    );
    // The group file is the runs' grains.csv with task, run, seed in front.
    let g = String::from_utf8(ma["pile/L8_pmu0.5/grains.csv"].clone()).unwrap();
    let mut want = format!("task,run,seed,{}\n", gmlg::io::grains::HEADER);
    let sw = gmlg::sweep::Sweep::load(&a).unwrap();
    for n in [2usize, 3] {
        let src = std::fs::read_to_string(a.join(format!("tasks/{n:04}/grains.csv"))).unwrap();
        for l in src.lines().skip(1) {
            want.push_str(&format!("{n},{},{},{l}\n", n - 2, sw.tasks[n].seed()));
        }
    }
    assert_eq!(g, want);
    let idx = String::from_utf8(ma["index.csv"].clone()).unwrap();
    assert_eq!(idx.lines().count(), 9);
    assert!(idx.lines().nth(3).unwrap().starts_with("2,pile,0,"));
    assert!(
        idx.contains(",done,tasks/0002,pile/L8_pmu0.5,10,30,"),
        "{idx}"
    );
    let j: serde_json::Value = serde_json::from_slice(&ma["index.json"]).unwrap();
    assert_eq!(j["complete"], true);
    assert_eq!(j["sweep"]["sweep_id"], sw.header.sweep_id.as_str());
    assert_eq!(j["groups"].as_array().unwrap().len(), 4);
    assert_eq!(j["tasks"][7]["output"], "tasks/0007");
    // --partial with a task gone.
    std::fs::remove_dir_all(b.join("tasks/0004")).unwrap();
    ok(&["sweep", "merge", s(&b), "--partial"]);
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("merged/index.json")).unwrap()).unwrap();
    assert_eq!(j["complete"], false);
    assert_eq!(j["tasks"][4]["status"], "missing");
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn a_silo_sweep_runs_and_merges() {
    let d = scratch("silo").join("sw");
    ok(&[
        "sweep",
        "plan",
        "--kind",
        "silo",
        "--width",
        "10",
        "--pmu",
        "0.5",
        "--runs",
        "2",
        "--grains",
        "150",
        "--sample-every",
        "5",
        "--extra-rows",
        "6",
        "--out",
        s(&d),
    ]);
    // The rows above the box (steady filling) are part of each task and of its silo.
    let man = std::fs::read_to_string(d.join("manifest.jsonl")).unwrap();
    assert!(
        man.lines().nth(1).unwrap().contains("\"extra_rows\":6"),
        "{man}"
    );
    ok(&["sweep", "local", s(&d), "--jobs", "2", "--quiet"]);
    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("tasks/0000/angle.json")).unwrap())
            .unwrap();
    let bare = gmlg::experiments::silo::SiloConfig::new(10, 150, 1).height() as u64;
    assert_eq!(a["height"].as_u64(), Some(bare + 6), "{a}");
    ok(&["sweep", "merge", s(&d)]);
    let ang = std::fs::read_to_string(d.join("merged/silo/W10_pmu0.5/angles.csv")).unwrap();
    assert_eq!(ang.lines().count(), 3, "{ang}");
    assert!(
        ang.lines().next().unwrap().ends_with(",samples_used,drift"),
        "{ang}"
    );
    for row in ang.lines().skip(1) {
        let drift = row.rsplit(',').next().unwrap();
        assert!(drift.parse::<f64>().is_ok(), "each run's drift: {ang}");
    }
    let slope = std::fs::read_to_string(d.join("merged/silo/W10_pmu0.5/slope.csv")).unwrap();
    assert!(slope.starts_with("task,run,seed,grain,update,angle_deg\n0,0,"));
    // A silo sweep takes --width, and rows above the box belong to silos only.
    let xd = d.join("x");
    let x = s(&xd);
    let plan_args = [
        "sweep", "plan", "--pmu", "0.5", "--runs", "1", "--grains", "5", "--out", x,
    ];
    for (extra, want) in [
        (&["--kind", "silo", "--sizes", "10"][..], "--width"),
        (
            &["--sizes", "10", "--extra-rows", "6"][..],
            "--extra-rows is for --kind silo",
        ),
    ] {
        let e = fails(&[&plan_args[..], extra].concat(), 2);
        assert!(e.contains(want), "{extra:?}: {e}");
    }
    let _ = std::fs::remove_dir_all(d.parent().unwrap());
}

#[test]
fn nonsense_manifests_are_reported_by_file_and_line() {
    let base = scratch("bad");
    let good = base.join("good");
    plan(&good, "1", "1");
    let lines = manifest_lines(&good);
    let case = |name: &str, edit: &dyn Fn(&mut Vec<String>), want_line: usize, want: &str| {
        let d = base.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let mut l = lines.clone();
        edit(&mut l);
        write_lines(&d, &l);
        for args in [
            vec!["sweep", "status", s(&d)],
            vec!["sweep", "run", s(&d), "--task", "0"],
            vec!["sweep", "merge", s(&d)],
        ] {
            let e = fails(&args, 2);
            let loc = format!("manifest.jsonl:{want_line}: ");
            assert!(e.contains(&loc) && e.contains(want), "{name}: {e}");
        }
        assert!(!d.join("tasks").exists(), "{name}: nothing ran");
    };
    case(
        "garbage",
        &|l| l[3] = "{\"kind\": pile, oops".into(),
        4,
        "not a task line",
    );
    case(
        "prob",
        &|l| l[2] = l[2].replace("\"p_mu\":0.5", "\"p_mu\":1.7"),
        3,
        "p_mu = 1.7",
    );
    case(
        "field",
        &|l| l[1] = l[1].replace("\"size\"", "\"sise\""),
        2,
        "unknown field `sise`",
    );
    case(
        "kind",
        &|l| l[1] = l[1].replace("\"pile\"", "\"heap\""),
        2,
        "unknown variant `heap`",
    );
    case(
        "size",
        &|l| l[1] = l[1].replace("\"size\":8", "\"size\":2"),
        2,
        "at least 4",
    );
    case(
        "order",
        &|l| l.swap(1, 2),
        2,
        "task 1 where task 0 was expected",
    );
    case(
        "truncated",
        &|l| {
            l.pop();
        },
        4,
        "announces 4 tasks but the manifest holds 3",
    );
    case(
        "header",
        &|l| l[0] = "hello".into(),
        1,
        "not a gmlg sweep header",
    );
    case(
        "warmup",
        &|l| l[1] = l[1].replace("\"warmup\":\"10\"", "\"warmup\":\"soon\""),
        2,
        "warmup",
    );
    let e = fails(&["sweep", "status", s(&base.join("nowhere"))], 2);
    assert!(e.contains("no such directory"), "{e}");
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn a_sweep_planned_under_the_earlier_random_scheme_is_refused_before_any_task_runs() {
    // A manifest of a gmlg before `random_scheme` existed names none: scheme 1. Its tasks
    // would draw other random numbers than its done tasks did, so none is run.
    let base = scratch("scheme");
    let d = base.join("sweep");
    plan(&d, "1", "1");
    let mut l = manifest_lines(&d);
    let mut h: serde_json::Value = serde_json::from_str(&l[0]).unwrap();
    assert_eq!(h["random_scheme"], 2, "{h}");
    h.as_object_mut().unwrap().remove("random_scheme");
    l[0] = h.to_string();
    write_lines(&d, &l);
    for args in [
        vec!["sweep", "run", s(&d), "--task", "0"],
        vec!["sweep", "local", s(&d), "--quiet"],
    ] {
        let e = fails(&args, 2);
        assert!(
            e.contains("planned with random-number scheme 1") && e.contains("draws with scheme 2"),
            "{e}"
        );
    }
    assert!(!d.join("tasks/0000/grains.csv").exists(), "nothing ran");
    // Its status still lists it, and says why it will not run here.
    let out = ok(&["sweep", "status", s(&d)]);
    assert!(
        out.contains("4 missing")
            && out.contains("not runnable here:")
            && out.contains("random-number scheme 1"),
        "{out}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&ok(&["sweep", "status", s(&d), "--json"])).unwrap();
    assert_eq!(
        (j["random_scheme"].as_u64(), j["runnable"].as_bool()),
        (Some(1), Some(false))
    );
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn output_of_another_sweep_is_refused() {
    let base = scratch("foreign");
    let (a, c) = (base.join("a"), base.join("c"));
    plan(&a, "1", "1");
    plan(&c, "1", "2");
    ok(&["sweep", "run", s(&a), "--task", "0"]);
    std::fs::create_dir_all(c.join("tasks")).unwrap();
    std::fs::rename(a.join("tasks/0000"), c.join("tasks/0000")).unwrap();
    for args in [
        vec!["sweep", "run", s(&c), "--task", "0"],
        vec!["sweep", "local", s(&c), "--quiet"],
        vec!["sweep", "merge", s(&c), "--partial"],
    ] {
        let e = fails(&args, 2);
        assert!(e.contains("different sweep"), "{e}");
    }
    let out = ok(&["sweep", "status", s(&c)]);
    assert!(
        out.contains("foreign") && out.contains("1 with output of another sweep"),
        "{out}"
    );
    assert!(!c.join("tasks/0001").exists(), "local ran nothing");
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn submit_writes_the_array_and_merge_scripts_and_needs_sbatch() {
    let d = scratch("submit").join("sw");
    plan(&d, "1", "1");
    let out = ok(&[
        "sweep",
        "submit",
        s(&d),
        "--partition",
        "short",
        "--time",
        "0:10:00",
        "--max-parallel",
        "3",
        "--dry-run",
    ]);
    let abs = std::fs::canonicalize(&d).unwrap();
    let array = std::fs::read_to_string(d.join("slurm/array.sbatch")).unwrap();
    let merge = std::fs::read_to_string(d.join("slurm/merge.sbatch")).unwrap();
    assert!(out.contains(&array) && out.contains(&merge), "{out}");
    assert!(array.contains("#SBATCH --array=0-3%3\n"), "{array}");
    assert!(array.contains("#SBATCH --signal=B:TERM@60\n"), "{array}");
    assert!(
        array.contains("#SBATCH --partition=short\n") && array.contains("#SBATCH --time=0:10:00\n")
    );
    assert!(
        array.contains(&format!("exec '{GMLG}' sweep run '{}'\n", abs.display())),
        "{array}"
    );
    assert!(
        merge.contains(&format!("exec '{GMLG}' sweep merge '{}'\n", abs.display())),
        "{merge}"
    );
    assert!(d.join("slurm/logs").is_dir());
    let o = Command::new(GMLG)
        .args(["sweep", "submit", s(&d)])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("sbatch not found") && e.contains("--dry-run") && e.contains("sweep local"),
        "{e}"
    );
    let e = fails(
        &["sweep", "submit", s(&d), "--partition", "a b", "--dry-run"],
        2,
    );
    assert!(e.contains("--partition"), "{e}");
    let _ = std::fs::remove_dir_all(d.parent().unwrap());
}

// ---------------------------------------------------------------------------------------------
// A real Slurm.

/// SLURM_CONF from the environment or from `scripts/slurm-local.sh up`'s env file.
fn slurm_conf() -> Option<String> {
    if let Ok(c) = std::env::var("SLURM_CONF") {
        return Some(c);
    }
    let dir = std::env::var("GMLG_SLURM_DIR").unwrap_or_else(|_| "/tmp/gmlg-slurm".into());
    let env = std::fs::read_to_string(Path::new(&dir).join("env")).ok()?;
    env.lines()
        .find_map(|l| l.trim().strip_prefix("export SLURM_CONF="))
        .map(|s| s.trim().to_string())
}

fn slurm_cmd(conf: &Option<String>, prog: &str) -> Command {
    let mut c = Command::new(prog);
    if let Some(conf) = conf {
        c.env("SLURM_CONF", conf);
    }
    c.env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_JOB_ID")
        .env_remove("SLURM_JOB_ID");
    c
}

fn submit(conf: &Option<String>, dir: &Path) -> (String, String) {
    let o = slurm_cmd(conf, GMLG)
        .args(["sweep", "submit", s(dir), "--max-parallel", "2"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "submit: {out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let id = |what: &str| {
        out.lines()
            .find_map(|l| l.strip_prefix(what))
            .and_then(|r| r.split_whitespace().next())
            .unwrap_or_else(|| panic!("no '{what}' in {out}"))
            .to_string()
    };
    (id("submitted array job "), id("submitted merge job "))
}

/// Wait until squeue lists none of `jobs` (bounded); the seconds it took.
fn wait_for(conf: &Option<String>, jobs: &str, bound: Duration) -> f64 {
    let t = Instant::now();
    loop {
        let o = slurm_cmd(conf, "squeue")
            .args(["-h", "-j", jobs, "-o", "%i %T"])
            .output()
            .unwrap();
        let listed = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if o.status.success() && listed.is_empty() {
            return t.elapsed().as_secs_f64();
        }
        assert!(
            t.elapsed() < bound,
            "jobs {jobs} still queued after {bound:?}: {listed}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn job_state(conf: &Option<String>, job: &str) -> String {
    let o = slurm_cmd(conf, "scontrol")
        .args(["show", "job", job])
        .output()
        .unwrap();
    let t = String::from_utf8_lossy(&o.stdout);
    let states: Vec<&str> = t
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("JobState="))
        .collect();
    states.join(",")
}

#[test]
fn slurm_array_with_merge_job_equals_local_and_resubmission_redoes_only_the_missing_task() {
    let conf = slurm_conf();
    match slurm_cmd(&conf, "sinfo").args(["-h", "-o", "%T"]).output() {
        Ok(o) if o.status.success() && !String::from_utf8_lossy(&o.stdout).trim().is_empty() => {}
        Ok(o) => {
            println!(
                "skipped: no Slurm reachable (sinfo: {}); start one with `scripts/slurm-local.sh up`",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .collect::<Vec<_>>()
                    .join("; ")
            );
            return;
        }
        Err(e) => {
            println!(
                "skipped: no Slurm reachable (sinfo: {e}); start one with `scripts/slurm-local.sh up`"
            );
            return;
        }
    }
    let base = scratch("slurm");
    let (a, b) = (base.join("slurm"), base.join("local"));
    ok(&[
        "sweep",
        "plan",
        "--sizes",
        "8,10",
        "--pmu",
        "0.34",
        "--runs",
        "2",
        "--grains",
        "30",
        "--warmup",
        "10",
        "--out",
        s(&a),
    ]);
    std::fs::create_dir_all(&b).unwrap();
    std::fs::copy(a.join("manifest.jsonl"), b.join("manifest.jsonl")).unwrap();

    let (arr, merge) = submit(&conf, &a);
    let secs = wait_for(&conf, &format!("{arr},{merge}"), Duration::from_secs(180));
    println!("slurm: array job {arr} + merge job {merge} finished in {secs:.1} s");
    assert_eq!(job_state(&conf, &merge), "COMPLETED", "merge job {merge}");
    let st = job_state(&conf, &arr);
    assert!(
        !st.is_empty() && st.split(',').all(|x| x == "COMPLETED"),
        "array {arr}: {st}"
    );
    assert!(
        a.join("merged/index.json").exists(),
        "the merge job wrote merged/"
    );

    ok(&["sweep", "local", s(&b), "--jobs", "2", "--quiet"]);
    ok(&["sweep", "merge", s(&b)]);
    assert_eq!(
        tree(&a.join("merged")),
        tree(&b.join("merged")),
        "Slurm merge = local merge"
    );
    for n in 0..4 {
        let m: serde_json::Value = serde_json::from_slice(
            &std::fs::read(a.join(format!("tasks/{n:04}/done.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(
            m["slurm_job"],
            format!("{arr}_{n}").as_str(),
            "task {n} ran in the array"
        );
    }

    // "Kill" task 1: its output is gone. Resubmit the whole array: only task 1 runs again.
    let before: Vec<Vec<u8>> = (0..4)
        .map(|n| std::fs::read(a.join(format!("tasks/{n:04}/done.json"))).unwrap())
        .collect();
    let grains1 = std::fs::read(a.join("tasks/0001/grains.csv")).unwrap();
    std::fs::remove_dir_all(a.join("tasks/0001")).unwrap();
    let st = ok(&["sweep", "status", s(&a)]);
    assert!(st.contains("3 done, 0 running, 1 missing"), "{st}");
    let (arr2, merge2) = submit(&conf, &a);
    let secs = wait_for(&conf, &format!("{arr2},{merge2}"), Duration::from_secs(180));
    println!("slurm: resubmitted array job {arr2} + merge job {merge2} finished in {secs:.1} s");
    assert_eq!(job_state(&conf, &merge2), "COMPLETED");
    for (n, old) in before.iter().enumerate() {
        let now = std::fs::read(a.join(format!("tasks/{n:04}/done.json"))).unwrap();
        if n == 1 {
            assert_ne!(&now, old, "task 1 was redone");
            let m: serde_json::Value = serde_json::from_slice(&now).unwrap();
            assert_eq!(m["slurm_job"], format!("{arr2}_1").as_str());
        } else {
            assert_eq!(&now, old, "task {n} was not redone");
        }
    }
    assert_eq!(
        std::fs::read(a.join("tasks/0001/grains.csv")).unwrap(),
        grains1
    );
    let logs =
        std::fs::read_to_string(a.join(format!("slurm/logs/task-0-job-{arr2}.out"))).unwrap();
    assert!(logs.contains("already complete"), "{logs}");
    assert_eq!(tree(&a.join("merged")), tree(&b.join("merged")));
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn a_done_task_whose_files_were_damaged_is_reported_rerun_and_never_merged() {
    let d = scratch("damaged").join("sw");
    plan(&d, "1", "1");
    ok(&["sweep", "local", s(&d), "--quiet"]);
    // The tasks' measurements (run.json and done.json also hold times and hosts).
    let outputs = |d: &Path| {
        let mut t = tree(&d.join("tasks"));
        t.retain(|k, _| k.ends_with("grains.csv") || k.ends_with("pile.png"));
        t
    };
    let good = outputs(&d);
    let csv = d.join("tasks/0001/grains.csv");
    let full = std::fs::read(&csv).unwrap();
    let marker: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("tasks/0001/done.json")).unwrap()).unwrap();
    assert_eq!(marker["files"]["grains.csv"]["bytes"], full.len() as u64);
    // Half the rows, then a cut mid-row, then one changed digit: each is damage.
    let half = full.len() / 2;
    let cut_mid_row = full.iter().rposition(|&b| b == b'\n').unwrap() - 3;
    let mut changed = full.clone();
    let k = full.len() - 4;
    changed[k] = if changed[k] == b'1' { b'2' } else { b'1' };
    for (what, bytes) in [
        ("half the rows", full[..half].to_vec()),
        ("cut mid-row", full[..cut_mid_row].to_vec()),
        ("a changed digit", changed),
    ] {
        std::fs::write(&csv, &bytes).unwrap();
        let st = ok(&["sweep", "status", s(&d)]);
        assert!(st.contains("damaged"), "{what}: {st}");
        assert!(st.contains("1 damaged (to be rerun)"), "{what}: {st}");
        let err = fails(&["sweep", "merge", s(&d)], 1);
        assert!(err.contains("(1 damaged)"), "{what}: {err}");
        assert!(!d.join("merged").exists(), "{what}: nothing merged");
        // `sweep local` reruns exactly the damaged task, to the same bytes.
        let out = ok(&["sweep", "local", s(&d)]);
        assert!(out.contains(": 1 tasks ran"), "{what}: {out}");
        assert!(outputs(&d) == good, "{what}: rerun to the same files");
    }
    ok(&["sweep", "merge", s(&d)]);
}

#[test]
fn two_concurrent_local_runs_of_one_sweep_both_succeed_and_run_each_task_once() {
    let d = scratch("concurrent").join("sw");
    plan(&d, "3", "2");
    let spawn = || {
        Command::new(GMLG)
            .args(["sweep", "local", s(&d), "--jobs", "1", "--quiet"])
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env_remove("SLURM_ARRAY_JOB_ID")
            .env_remove("SLURM_JOB_ID")
            .output()
    };
    let (a, b) = std::thread::scope(|sc| {
        let a = sc.spawn(spawn);
        let b = sc.spawn(spawn);
        (a.join().unwrap().unwrap(), b.join().unwrap().unwrap())
    });
    for o in [&a, &b] {
        assert!(
            o.status.success(),
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let ran = |o: &Output| -> usize {
        let t = String::from_utf8_lossy(&o.stdout);
        let i = t.find(" tasks ran").expect("summary");
        t[..i].rsplit(' ').next().unwrap().parse().unwrap()
    };
    assert_eq!(ran(&a) + ran(&b), 12, "each of the 12 tasks ran once");
    let st = ok(&["sweep", "status", s(&d)]);
    assert!(st.contains("12 done"), "{st}");
}

#[test]
fn a_plan_of_more_tasks_than_a_sweep_holds_is_refused_at_once_and_writes_nothing() {
    let d = scratch("huge").join("sw");
    let err = fails(
        &[
            "sweep",
            "plan",
            "--sizes",
            "8,10",
            "--pmu",
            "0.5",
            "--runs",
            "100000000",
            "--grains",
            "10",
            "--out",
            s(&d),
        ],
        2,
    );
    assert!(err.contains("--runs 100000000"), "{err}");
    assert!(err.contains("200000000 tasks"), "{err}");
    assert!(err.contains("split it into several sweeps"), "{err}");
    assert!(!d.exists(), "nothing written");
}
