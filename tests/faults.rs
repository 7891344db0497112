//! Runs stopped, killed or overlapping: SIGINT, SIGTERM (Slurm's time limit) and SIGHUP
//! checkpoint a pile and exit with 128 + the signal; a run killed outright can still be resumed
//! from the checkpoint written when it started; a resume refuses a grains.csv shorter than its
//! checkpoint instead of padding it; an output directory belongs to one run at a time.

mod common;
use common::{gmlg, scratch};
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// A pile long enough (seconds) that a signal sent once it has started arrives before it ends.
const PILE: [&str; 12] = [
    "pile",
    "--size",
    "12",
    "--grains",
    "20000",
    "--warmup",
    "0",
    "--seed",
    "5",
    "--threads",
    "1",
    "--quiet",
];

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_gmlg"))
        .args(args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn pile_into(out: &Path) -> Vec<String> {
    let mut a: Vec<String> = PILE.iter().map(|s| s.to_string()).collect();
    a.extend(["--out".into(), out.to_str().unwrap().into()]);
    a
}

/// Wait until `file` exists (the run has started its loop), then a little longer.
fn wait_for(file: &Path, child: &mut Child) {
    let t0 = Instant::now();
    while !file.exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{} never appeared",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

fn grains(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("grains.csv")).unwrap()
}

fn reference(d: &Path) -> String {
    let r = d.join("reference");
    let a = pile_into(&r);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let (code, _, err) = gmlg(&a);
    assert_eq!(code, 0, "{err}");
    grains(&r)
}

#[test]
fn sigint_sigterm_and_sighup_checkpoint_a_pile_that_resumes_to_the_same_grains_csv() {
    let d = scratch("signals");
    let want = reference(&d);
    for (sig, code, name) in [
        (libc::SIGTERM, 143, "SIGTERM"),
        (libc::SIGHUP, 129, "SIGHUP"),
        (libc::SIGINT, 130, "SIGINT"),
    ] {
        let out = d.join(name);
        let a = pile_into(&out);
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        let mut child = spawn(&a);
        wait_for(&out.join("checkpoint.json"), &mut child);
        signal(&child, sig);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{name}: {err}");
        assert!(err.contains(&format!("interrupted by {name}")), "{err}");
        assert!(err.contains("--resume"), "{err}");
        let part = grains(&out);
        assert!(
            part.len() < want.len() && want.starts_with(&part),
            "{name}: a prefix"
        );
        let (c, _, err) = gmlg(&["pile", "--resume", out.to_str().unwrap(), "--quiet"]);
        assert_eq!(c, 0, "{err}");
        assert!(grains(&out) == want, "{name}: resumed grains.csv differs");
        assert!(
            !out.join("checkpoint.json").exists(),
            "a finished run removes it"
        );
    }
}

#[test]
fn a_pile_killed_before_any_timed_checkpoint_resumes_from_the_one_written_at_its_start() {
    let d = scratch("sigkill");
    let want = reference(&d);
    let out = d.join("killed");
    let a = pile_into(&out);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let mut child = spawn(&a);
    wait_for(&out.join("checkpoint.json"), &mut child);
    signal(&child, libc::SIGKILL);
    let st = child.wait().unwrap();
    assert_eq!(st.code(), None, "killed, no exit code");
    assert!(
        out.join(".gmlg.lock").exists(),
        "a killed run leaves its (now stale) lock"
    );
    // The rerun is refused (the directory exists), the resume is not.
    let (c, _, err) = gmlg(&a);
    assert_eq!(c, 2, "{err}");
    let (c, _, err) = gmlg(&["pile", "--resume", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(grains(&out) == want, "resumed grains.csv differs");
    assert!(
        !out.join(".gmlg.lock").exists(),
        "the resumed run released it"
    );
}

#[test]
fn a_directory_in_use_is_refused_to_a_second_run_even_with_force_and_freed_when_it_ends() {
    let d = scratch("in-use");
    let out = d.join("run");
    let a = pile_into(&out);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let mut child = spawn(&a);
    wait_for(&out.join("checkpoint.json"), &mut child);
    let o = out.to_str().unwrap();
    let second = [
        "pile", "--size", "8", "--grains", "50", "--warmup", "0", "--quiet", "--force", "--out", o,
    ];
    let (c, _, err) = gmlg(&second);
    assert_eq!(c, 2, "{err}");
    assert!(
        err.contains(&format!("in use by a running gmlg (pid {} on", child.id())),
        "{err}"
    );
    let (c, _, err) = gmlg(&["pile", "--resume", o, "--quiet"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("in use"), "{err}");
    assert!(
        child.try_wait().unwrap().is_none(),
        "the first run was not disturbed"
    );
    signal(&child, libc::SIGTERM);
    assert_eq!(child.wait().unwrap().code(), Some(143));
    assert!(!out.join(".gmlg.lock").exists());
    let (c, _, err) = gmlg(&second);
    assert_eq!(c, 0, "free again: {err}");
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["size"], 8, "run.json is the second run's");
    assert_eq!(grains(&out).lines().count(), 51, "and so is grains.csv");
}

#[test]
fn resume_refuses_a_grains_csv_shorter_than_its_checkpoint_and_leaves_it_alone() {
    let d = scratch("short-csv");
    let out = d.join("run");
    let a = pile_into(&out);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let mut child = spawn(&a);
    wait_for(&out.join("checkpoint.json"), &mut child);
    signal(&child, libc::SIGTERM);
    assert_eq!(child.wait().unwrap().code(), Some(143));
    let csv = out.join("grains.csv");
    let full = std::fs::read(&csv).unwrap();
    assert!(full.len() > 40, "rows were written before the signal");
    std::fs::write(&csv, &full[..10]).unwrap();
    let (c, _, err) = gmlg(&["pile", "--resume", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 2, "bad input: {err}");
    assert!(
        err.contains("holds 10 bytes but the checkpoint covers"),
        "{err}"
    );
    assert_eq!(std::fs::read(&csv).unwrap(), &full[..10], "no hole written");
    // Deleted outright: the same refusal, and nothing created.
    std::fs::remove_file(&csv).unwrap();
    let (c, _, err) = gmlg(&["pile", "--resume", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("holds 0 bytes"), "{err}");
}

#[test]
fn a_recorded_gas_stopped_by_sighup_closes_its_recording_and_exits_129() {
    let d = scratch("gas-hup");
    let mcap = d.join("gas.mcap");
    let mut child = spawn(&[
        "gas",
        "--width",
        "64",
        "--height",
        "64",
        "--steps",
        "100000000",
        "--record",
        mcap.to_str().unwrap(),
        "--record-every",
        "10",
    ]);
    let t0 = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 200_000 {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(t0.elapsed() < Duration::from_secs(60), "nothing recorded");
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(&child, libc::SIGHUP);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(129), "{err}");
    assert!(err.contains("interrupted by SIGHUP"), "{err}");
    let (c, out, err) = gmlg(&["replay", mcap.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 0, "a complete, replayable file: {err}");
    assert!(out.contains("exact replay:"), "{out}");
}

#[test]
fn record_refuses_an_existing_file_without_force_and_a_missing_directory_before_any_output() {
    let d = scratch("record-exists");
    let mcap = d.join("old.mcap");
    std::fs::write(&mcap, b"earlier recording").unwrap();
    let out = d.join("run");
    let o = out.to_str().unwrap();
    let m = mcap.to_str().unwrap();
    let pile = [
        "pile", "--size", "8", "--grains", "20", "--warmup", "0", "--quiet", "--out", o,
        "--record", m,
    ];
    let (c, _, err) = gmlg(&pile);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("the file exists; use --force"), "{err}");
    assert_eq!(
        std::fs::read(&mcap).unwrap(),
        b"earlier recording",
        "untouched"
    );
    assert!(
        !out.exists(),
        "refused before the output directory was made"
    );
    let gas = [
        "gas", "--width", "16", "--height", "16", "--steps", "3", "--record", m,
    ];
    let (c, _, err) = gmlg(&gas);
    assert_eq!(c, 2, "{err}");
    let mut forced = gas.to_vec();
    forced.push("--force");
    let (c, _, err) = gmlg(&forced);
    assert_eq!(c, 0, "--force overwrites: {err}");
    assert_ne!(std::fs::read(&mcap).unwrap(), b"earlier recording");
    // A recording into a directory that does not exist: refused before options.json, so the
    // corrected command runs.
    let bad = d.join("no/such/dir/x.mcap");
    let mut p = pile.to_vec();
    *p.last_mut().unwrap() = bad.to_str().unwrap();
    let (c, _, err) = gmlg(&p);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("does not exist"), "{err}");
    assert!(!out.exists());
    let fresh = d.join("new.mcap");
    *p.last_mut().unwrap() = fresh.to_str().unwrap();
    let (c, _, err) = gmlg(&p);
    assert_eq!(c, 0, "{err}");
    assert!(fresh.exists());
}

#[test]
fn a_resume_records_into_a_new_segment_never_over_the_interrupted_runs_recording() {
    let d = scratch("resume-record");
    let out = d.join("run");
    let mcap = d.join("first.mcap");
    let mut a = pile_into(&out);
    a.extend(["--record".into(), mcap.to_str().unwrap().into()]);
    a.extend(["--record-every".into(), "1000".into()]);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let mut child = spawn(&a);
    wait_for(&out.join("checkpoint.json"), &mut child);
    signal(&child, libc::SIGTERM);
    assert_eq!(child.wait().unwrap().code(), Some(143));
    let first = std::fs::read(&mcap).unwrap();
    let quiet = d.join("quiet");
    copy_run(&out, &quiet);
    // The same --record file again: refused, the first part kept, a new segment named.
    let o = out.to_str().unwrap();
    let m = mcap.to_str().unwrap();
    let (c, _, err) = gmlg(&["pile", "--resume", o, "--quiet", "--record", m]);
    assert_eq!(c, 2, "{err}");
    let second = d.join("first-2.mcap");
    assert!(
        err.contains(&format!("--record {}", second.display())),
        "{err}"
    );
    assert_eq!(std::fs::read(&mcap).unwrap(), first);
    // Into that segment: both parts replay exactly.
    let s = second.to_str().unwrap();
    let (c, _, err) = gmlg(&[
        "pile",
        "--resume",
        o,
        "--quiet",
        "--record",
        s,
        "--record-every",
        "1000",
    ]);
    assert_eq!(c, 0, "{err}");
    assert_eq!(std::fs::read(&mcap).unwrap(), first, "never overwritten");
    for f in [m, s] {
        let (c, out, err) = gmlg(&["replay", f, "--quiet"]);
        assert_eq!(c, 0, "{f}: {err}");
        assert!(out.contains("exact replay:"), "{out}");
    }
    // Without --record: it runs and says that it records nothing.
    let (c, _, err) = gmlg(&["pile", "--resume", quiet.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(err.contains("records nothing"), "{err}");
}

#[test]
fn bench_with_a_baseline_directory_that_is_not_one_fails_before_any_run() {
    let (c, out, err) = gmlg(&["bench", "--baseline", "/nonexistent", "--reps", "1"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("no fhp.c"), "{err}");
    assert!(out.is_empty(), "no rows measured first: {out}");
}

/// A pile interrupted by SIGTERM in `out`, with rows written.
fn interrupted_pile(out: &Path) {
    let a = pile_into(out);
    let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
    let mut child = spawn(&a);
    wait_for(&out.join("checkpoint.json"), &mut child);
    std::thread::sleep(Duration::from_millis(150));
    signal(&child, libc::SIGTERM);
    assert_eq!(child.wait().unwrap().code(), Some(143));
}

fn copy_run(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in ["grains.csv", "checkpoint.json", "options.json", "run.json"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
}

#[test]
fn a_damaged_or_inconsistent_checkpoint_is_refused_with_what_is_wrong_and_nothing_written() {
    use gmlg::experiments::checkpoint::{read_checkpoint, write_checkpoint};
    let d = scratch("ckpt-integrity");
    let good = d.join("good");
    interrupted_pile(&good);
    let ck = read_checkpoint(&good).expect("the run's own checkpoint reads");
    assert!(ck.csv_bytes > 200, "rows were covered");
    type Tamper = Box<dyn Fn(&Path)>;
    let seal = |f: Box<dyn Fn(&mut gmlg::experiments::checkpoint::Checkpoint)>| -> Tamper {
        Box::new(move |dir: &Path| {
            let mut c = read_checkpoint(dir).unwrap();
            f(&mut c);
            write_checkpoint(&dir.join("checkpoint.json"), &c).unwrap();
        })
    };
    let cases: Vec<(&str, Tamper, &str)> = vec![
        (
            "a flipped digit in the file",
            Box::new(|dir: &Path| {
                let p = dir.join("checkpoint.json");
                let t = std::fs::read_to_string(&p).unwrap();
                let i = t.find("\"node_hex\":\"").unwrap() + 40;
                let flip = if &t[i..=i] == "0" { "1" } else { "0" };
                std::fs::write(&p, format!("{}{flip}{}", &t[..i], &t[i + 1..])).unwrap();
            }),
            "not to its checksum",
        ),
        (
            "the file cut short",
            Box::new(|dir: &Path| {
                let p = dir.join("checkpoint.json");
                let t = std::fs::read(&p).unwrap();
                std::fs::write(&p, &t[..t.len() - 5]).unwrap();
            }),
            "has no checksum",
        ),
        (
            "a sealed but corrupted lattice",
            seal(Box::new(|c| {
                let i = c.node_hex.len() / 2;
                let flip = if &c.node_hex[i..=i] == "0" { "1" } else { "0" };
                c.node_hex.replace_range(i..=i, flip);
            })),
            "the state is damaged",
        ),
        (
            "a checkpoint drawn with the earlier random-number scheme",
            seal(Box::new(|c| c.random_scheme = 1)),
            "made with random-number scheme 1, this gmlg draws with scheme 2",
        ),
        (
            "csv_bytes 0",
            seal(Box::new(|c| c.csv_bytes = 0)),
            "not to the checkpoint's",
        ),
        (
            "a driver state counting more grains than the rows",
            seal(Box::new(|c| c.driver["measured"] = 999_999.into())),
            "counts 999999 measured grains",
        ),
        (
            "a sealed size no run could have",
            seal(Box::new(|c| c.cfg.size = 2)),
            "checkpoint",
        ),
        (
            "sealed parameters out of range",
            seal(Box::new(|c| c.params.p_mu = 1.5)),
            "checkpoint",
        ),
        (
            "a changed row in grains.csv",
            Box::new(|dir: &Path| {
                let p = dir.join("grains.csv");
                let t = std::fs::read_to_string(&p).unwrap();
                let line2 = t.find('\n').unwrap() + 1;
                std::fs::write(&p, format!("{}9{}", &t[..line2], &t[line2 + 1..])).unwrap();
            }),
            "the file was changed after the checkpoint",
        ),
    ];
    for (k, (what, tamper, says)) in cases.iter().enumerate() {
        let dir = d.join(format!("case{k}"));
        copy_run(&good, &dir);
        tamper(&dir);
        let before = std::fs::read(dir.join("grains.csv")).unwrap();
        let (c, _, err) = gmlg(&["pile", "--resume", dir.to_str().unwrap(), "--quiet"]);
        assert_eq!(c, 2, "{what}: refused as bad input: {err}");
        assert!(err.contains(says), "{what}: {err}");
        assert!(err.contains("start"), "{what}: says what to do: {err}");
        assert!(
            !err.contains("--size") && !err.contains("--pmu"),
            "{what}: names a flag never given: {err}"
        );
        assert_eq!(
            std::fs::read(dir.join("grains.csv")).unwrap(),
            before,
            "{what}: grains.csv untouched"
        );
    }
    // The untouched copy resumes.
    let (c, _, err) = gmlg(&["pile", "--resume", good.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 0, "{err}");
}

#[test]
fn bad_values_are_refused_before_any_work_with_the_flag_that_is_wrong() {
    let d = scratch("bad-values");
    let run = d.join("run");
    let r = run.to_str().unwrap();
    let x = d.join("x.mcap");
    let x = x.to_str().unwrap();
    // (invocation, exit code, fragment of the one-line message)
    let cases: &[(&[&str], i32, &str)] = &[
        (
            &["replay", x, "--png-every", "0"],
            2,
            "'--png-every <K>': must be at least 1",
        ),
        (
            &["replay", x, "--png-scale", "100000"],
            2,
            "'--png-scale <S>': must be 2 to 64",
        ),
        (
            &["gas", "--record-scale", "100000", "--record", x],
            2,
            "'--record-scale <S>'",
        ),
        (
            &["gas", "--png-scale", "1", "--png", r],
            2,
            "'--png-scale <S>'",
        ),
        (
            &["gas", "--record-every", "0", "--record", x],
            2,
            "'--record-every <K>'",
        ),
        (
            &["pile", "--resume", r, "--size", "30"],
            2,
            "'--resume <DIR>' cannot be used with '--size",
        ),
        (
            &["pile", "--resume", r, "--pmu", "0.3"],
            2,
            "cannot be used with '--pmu",
        ),
        (
            &["pile", "--resume", r, "--out", r],
            2,
            "cannot be used with '--out",
        ),
        (
            &["pile", "--resume", r, "--rules", r],
            2,
            "cannot be used with '--rules",
        ),
        (
            &["gas", "--threads", "100000"],
            2,
            "'--threads <THREADS>': at most",
        ),
        (
            &["gas", "--pk", "-0.5"],
            2,
            "'-0.5' for '--pk <P_K>': a probability",
        ),
        (
            &["gates", "--grains", "0", "--quick"],
            2,
            "'--grains <GRAINS>': must be at least 1",
        ),
        (
            &["gates", "--threads", "0", "--quick"],
            2,
            "must be at least 1",
        ),
        (
            &["silo", "--extra-rows", "100000000", "--out", r],
            2,
            "--extra-rows 100000000",
        ),
    ];
    for (args, code, says) in cases {
        let (c, out, err) = gmlg(args);
        assert_eq!(c, *code, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: one line: {err}"
        );
        assert!(out.is_empty(), "{args:?}: nothing on stdout: {out}");
        assert!(!run.exists(), "{args:?}: nothing written");
    }
}

#[test]
fn an_mcap_without_its_closing_magic_is_cut_short_not_accepted() {
    let d = scratch("mcap-tail");
    let full = d.join("full.mcap");
    let f = full.to_str().unwrap();
    let (c, _, err) = gmlg(&[
        "gas", "--width", "16", "--height", "16", "--steps", "10", "--record", f,
    ]);
    assert_eq!(c, 0, "{err}");
    let bytes = std::fs::read(&full).unwrap();
    let (c, _, err) = gmlg(&["replay", f, "--quiet"]);
    assert_eq!(c, 0, "the whole file replays: {err}");
    for cut in [1usize, 4, 8] {
        let p = d.join(format!("cut{cut}.mcap"));
        std::fs::write(&p, &bytes[..bytes.len() - cut]).unwrap();
        let p = p.to_str().unwrap();
        let (c, _, err) = gmlg(&["replay", p, "--quiet"]);
        assert_ne!(c, 0, "cut by {cut}: refused");
        assert!(err.contains("without the closing MCAP magic"), "{err}");
        assert!(err.contains("--allow-truncated"), "{err}");
        let (c, out, err) = gmlg(&["replay", p, "--quiet", "--allow-truncated"]);
        assert_eq!(c, 0, "{err}");
        assert!(
            out.contains("exact replay:"),
            "everything before the cut: {out}"
        );
    }
}

/// The first `tasks/NNNN.tmp-*` directory of sweep `d` holding a checkpoint, if any.
fn task_checkpoint(d: &Path) -> Option<std::path::PathBuf> {
    std::fs::read_dir(d.join("tasks"))
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().contains(".tmp-") && p.join("checkpoint.json").exists())
}

#[test]
fn a_sweep_task_stopped_by_sigterm_keeps_its_checkpoint_and_the_next_run_continues_it_exactly() {
    let d = scratch("sweep-sigterm");
    let plan = |name: &str| {
        let out = d.join(name);
        let (c, _, err) = gmlg(&[
            "sweep",
            "plan",
            "--sizes",
            "12",
            "--pmu",
            "0.5",
            "--runs",
            "2",
            "--grains",
            "20000",
            "--warmup",
            "0",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(c, 0, "{err}");
        out
    };
    let want = plan("reference");
    let (c, _, err) = gmlg(&[
        "sweep",
        "local",
        want.to_str().unwrap(),
        "--jobs",
        "1",
        "--quiet",
    ]);
    assert_eq!(c, 0, "{err}");
    // `sweep run` (one Slurm array task) and `sweep local` both stop on SIGTERM.
    let cut = plan("cut");
    let c_ = cut.to_str().unwrap();
    for (args, task) in [
        (vec!["sweep", "run", c_, "--task", "1"], 1),
        (vec!["sweep", "local", c_, "--jobs", "1", "--quiet"], 0),
    ] {
        let mut child = spawn(&args);
        let t0 = Instant::now();
        while task_checkpoint(&cut).is_none() {
            assert!(child.try_wait().unwrap().is_none(), "{args:?} ended early");
            assert!(t0.elapsed() < Duration::from_secs(60), "no checkpoint");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(300));
        signal(&child, libc::SIGTERM);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(143), "{args:?}: {err}");
        assert!(err.contains(&format!("task {task} ")), "{err}");
        assert!(err.contains("stopped by SIGTERM"), "{err}");
        assert!(err.contains("checkpoint"), "{err}");
        let (_, status, _) = gmlg(&["sweep", "status", c_]);
        assert!(status.contains("interrupted"), "{status}");
        assert!(
            status.contains("checkpoint at grain ") && status.contains(" of 20000 in tasks/"),
            "{status}"
        );
        assert!(!cut.join(format!("tasks/{task:04}/done.json")).exists());
    }
    let (c, _, err) = gmlg(&["sweep", "local", c_, "--jobs", "1", "--quiet"]);
    assert_eq!(c, 0, "{err}");
    for t in ["0000", "0001"] {
        let g = |s: &Path| std::fs::read(s.join("tasks").join(t).join("grains.csv")).unwrap();
        assert!(
            g(&cut) == g(&want),
            "task {t}: continued grains.csv differs"
        );
    }
    assert!(task_checkpoint(&cut).is_none(), "nothing left behind");
}

/// `gmlg args` under the resource limit `resource` = `limit` (SIGXFSZ ignored, so that a
/// write past RLIMIT_FSIZE fails with EFBIG like one on a full disk fails with ENOSPC).
fn gmlg_with_limit(
    args: &[&str],
    resource: libc::__rlimit_resource_t,
    limit: u64,
) -> (i32, String, String) {
    use std::os::unix::process::CommandExt;
    let mut c = Command::new(env!("CARGO_BIN_EXE_gmlg"));
    c.args(args);
    // SAFETY: between fork and exec only async-signal-safe calls (setrlimit, signal).
    unsafe {
        c.pre_exec(move || {
            let l = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            if libc::setrlimit(resource, &l) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn gmlg_with_file_limit(args: &[&str], limit: u64) -> (i32, String) {
    let (c, _, err) = gmlg_with_limit(args, libc::RLIMIT_FSIZE, limit);
    (c, err)
}

#[test]
fn a_full_disk_fails_the_run_naming_the_write_leaves_no_partial_file_and_resume_completes_it() {
    let d = scratch("full-disk");
    let args = |out: &Path| -> Vec<String> {
        [
            "pile", "--size", "16", "--grains", "150", "--warmup", "0", "--seed", "3", "--quiet",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.to_str().unwrap().to_string()])
        .collect()
    };
    let want = d.join("reference");
    let a = args(&want);
    let (c, _, err) = gmlg(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert_eq!(c, 0, "{err}");
    let png = std::fs::metadata(want.join("pile.png")).unwrap().len();
    let csv = std::fs::metadata(want.join("grains.csv")).unwrap().len();
    let mut failed_at = std::collections::BTreeSet::new();
    // Limits that cut the first checkpoint, the final pile.png (the checkpoints and grains.csv
    // of this run fit in 4 KiB, its picture does not) and grains.csv.
    assert!(
        csv < png && png > 4096,
        "csv {csv}, png {png}: pick other limits"
    );
    for limit in [1024, 4096, csv - 1] {
        let out = d.join(format!("limit-{limit}"));
        let a = args(&out);
        let (c, err) =
            gmlg_with_file_limit(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>(), limit);
        assert_eq!(c, 1, "limit {limit}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(err.starts_with("error: writing "), "{err}");
        assert!(err.contains("File too large"), "the OS's reason: {err}");
        failed_at.insert(
            err.split_whitespace()
                .nth(2)
                .unwrap()
                .rsplit('/')
                .next()
                .unwrap()
                .to_string(),
        );
        // Nothing half-written: no temporary file, a PNG only if complete, run.json (the
        // completion record) only if everything else was written.
        for e in std::fs::read_dir(&out).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            assert!(!name.ends_with(".tmp"), "limit {limit}: left {name}");
        }
        if let Ok(b) = std::fs::read(out.join("pile.png")) {
            assert!(
                b.ends_with(&[0xAE, 0x42, 0x60, 0x82]),
                "limit {limit}: a cut PNG"
            );
        }
        assert!(
            !out.join("run.json").exists(),
            "limit {limit}: run.json of a failed run"
        );
        // Space again: the run continues from its last checkpoint (or, failed before its
        // first, runs again) to the uninterrupted result, as the message says.
        let (c, _, err) = if out.join("checkpoint.json").exists() {
            assert!(
                err.contains("checkpoint is kept") && err.contains("--resume"),
                "{err}"
            );
            gmlg(&["pile", "--resume", out.to_str().unwrap(), "--quiet"])
        } else {
            assert!(err.contains("run it again with --force"), "{err}");
            let mut a = args(&out);
            a.push("--force".into());
            gmlg(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>())
        };
        assert_eq!(c, 0, "limit {limit}: {err}");
        assert!(
            grains(&out) == grains(&want),
            "limit {limit}: resumed grains.csv differs"
        );
        assert!(out.join("pile.png").exists() && out.join("run.json").exists());
    }
    assert!(
        failed_at.len() >= 2,
        "the limits cut different files: {failed_at:?}"
    );
}

#[test]
fn work_that_would_not_fit_in_memory_is_refused_before_it_starts_with_the_estimate() {
    let d = scratch("memory");
    let p = |name: &str| d.join(name).to_str().unwrap().to_string();
    let (rec, pngs, out) = (p("r.mcap"), p("pngs"), p("run"));
    let (c, _, err) = gmlg(&[
        "gas", "--width", "512", "--height", "512", "--steps", "2", "--record", &rec,
    ]);
    assert_eq!(c, 0, "{err}");
    // 1 GiB of address space (ulimit -v): what the process may still allocate.
    let gib = 1u64 << 30;
    let cases: &[(&[&str], &str)] = &[
        (
            &[
                "gas", "--width", "16384", "--height", "16384", "--steps", "1",
            ],
            "--width/--height 16384×16384: the lattice needs about 2.5 GiB but",
        ),
        (
            &["silo", "--width", "6000", "--grains", "1", "--out", &out],
            "--width 6000: the 6002×9014 box needs about",
        ),
        // 2.4·10⁷ nodes: 0.2 GiB of lattice, but a checkpoint's text on top.
        (
            &["pile", "--size", "4000", "--grains", "1", "--out", &out],
            "--size 4000: the 4002×",
        ),
        (
            &[
                "gas",
                "--width",
                "512",
                "--height",
                "512",
                "--png",
                &pngs,
                "--png-scale",
                "64",
            ],
            "--png-scale 64: a 512×512 lattice's pictures would be 28387×32800 pixels: drawing one needs about 5.2 GiB",
        ),
        (
            &[
                "gas",
                "--width",
                "512",
                "--height",
                "512",
                "--record",
                &p("x.mcap"),
                "--record-scale",
                "64",
            ],
            "--record-scale 64: a 512×512 lattice's pictures",
        ),
        (
            &["replay", &rec, "--png", &pngs, "--png-scale", "64"],
            "--png-scale 64",
        ),
    ];
    for (args, says) in cases {
        let (c, _, err) = gmlg_with_limit(args, libc::RLIMIT_AS, gib);
        assert_eq!(c, 2, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            err.contains("available (the address-space limit (ulimit -v))"),
            "{err}"
        );
        assert!(
            !Path::new(&out).exists() && !Path::new(&pngs).exists(),
            "{args:?}: wrote"
        );
    }
    // What fits still runs under the same limit.
    let (c, _, err) = gmlg_with_limit(
        &[
            "gas", "--width", "512", "--height", "512", "--steps", "2", "--png", &pngs,
        ],
        libc::RLIMIT_AS,
        gib,
    );
    assert_eq!(c, 0, "{err}");
    assert!(
        std::fs::read_dir(&pngs).unwrap().count() > 0,
        "frames written"
    );
}
