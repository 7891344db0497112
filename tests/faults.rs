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
        err.contains(&format!("in use by a running gmlg (pid {})", child.id())),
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
fn a_resume_says_that_it_does_not_continue_the_interrupted_runs_recording() {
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
    // The same --record file again: refused, the first part kept.
    let o = out.to_str().unwrap();
    let m = mcap.to_str().unwrap();
    let (c, _, err) = gmlg(&["pile", "--resume", o, "--quiet", "--record", m]);
    assert_eq!(c, 2, "{err}");
    assert_eq!(std::fs::read(&mcap).unwrap(), first);
    // Without --record: it runs and says that it records nothing.
    let (c, _, err) = gmlg(&["pile", "--resume", o, "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(err.contains("records nothing"), "{err}");
    assert_eq!(std::fs::read(&mcap).unwrap(), first, "never overwritten");
}

#[test]
fn bench_with_a_baseline_directory_that_is_not_one_fails_before_any_run() {
    let (c, out, err) = gmlg(&["bench", "--baseline", "/nonexistent", "--reps", "1"]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("no fhp.c"), "{err}");
    assert!(out.is_empty(), "no rows measured first: {out}");
}
