//! Shared runs directories lose no run: `train` inside one writes only its plan's runs and
//! never replaces a finished one (a scheduler's retry is "already finished"), emitted files
//! replace only what the product wrote, claims carry a heartbeat and are taken run by run,
//! waiting ends, and paths a command line cannot carry are refused.

mod common;

use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant, SystemTime};

use common::{bin, emit_quick_with, entries, refused, run_bin, s};
use dlg_analyze::run;

/// The emitted line of run `name` of the jobs file `jobs`, as arguments (the paths of these
/// tests need no quoting).
fn job_args(jobs: &Path, name: &str) -> Vec<String> {
    let text = std::fs::read_to_string(jobs).unwrap();
    let line = text
        .lines()
        .find(|l| l.contains(&format!("/plan/{name}.toml")))
        .unwrap_or_else(|| panic!("no line for {name} in {text}"));
    line.split(' ').skip(1).map(str::to_string).collect()
}

fn run_args(args: &[String], extra: &[&str]) -> (i32, String, String) {
    let mut a: Vec<&str> = args.iter().map(String::as_str).collect();
    a.extend_from_slice(extra);
    run_bin(&a)
}

const RUN: &str = "waiting-h16-l1-seed1";

#[test]
fn train_inside_a_runs_directory_writes_only_its_plans_runs_and_never_replaces_one() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let jobs = d.path().join("jobs.txt");
    emit_quick_with(&runs, &jobs, &["--seeds", "1"]);
    let line = job_args(&jobs, RUN);
    let (code, _, err) = run_args(&line, &[]);
    assert_eq!(code, 0, "{err}");
    let record = std::fs::read(runs.join(RUN).join("record.json")).unwrap();
    // A scheduler's retry of the same line: finished, exit 0, nothing touched.
    for extra in [&[][..], &["--force"][..]] {
        let (code, stdout, err) = run_args(&line, extra);
        assert_eq!(code, 0, "{extra:?}: {err}");
        assert!(stdout.contains("already finished"), "{stdout}");
    }
    // Another config (or --force with it) is refused, without inviting --force.
    for extra in [
        &["--set", "model.hidden=9"][..],
        &["--force", "--seed", "5"][..],
    ] {
        let err = refused(
            &line
                .iter()
                .map(String::as_str)
                .chain(extra.iter().copied())
                .collect::<Vec<_>>(),
            &[
                "planned with another config",
                "only the runs its plan names",
            ],
        );
        assert!(!err.contains("--force"), "{err}");
    }
    assert_eq!(
        std::fs::read(runs.join(RUN).join("record.json")).unwrap(),
        record
    );
    // A run the plan does not name.
    let other = runs.join("mine");
    refused(
        &["train", "waiting", "--force", "--out", s(&other)],
        &["whose plan has no run `mine`"],
    );
    assert!(!other.exists());
}

#[test]
fn emitted_files_replace_only_what_the_product_wrote() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let notes = d.path().join("notes.md");
    std::fs::write(&notes, "my notes\n").unwrap();
    refused(
        &[
            "hypothesis1",
            "--quick",
            "--runs",
            s(&runs),
            "--emit-jobs",
            s(&notes),
        ],
        &[
            s(&notes),
            "not a jobs file written by dlg-analyze",
            "untouched",
        ],
    );
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "my notes\n");
    // Its own jobs file is replaced by the next wave.
    let jobs = d.path().join("jobs.txt");
    emit_quick_with(&runs, &jobs, &[]);
    emit_quick_with(&runs, &jobs, &[]);
    // check --junit: the same rule, with --force to replace a file anyway.
    let run = d.path().join("run");
    let (code, _, err) = common::train_tiny(&run, &[]);
    assert_eq!(code, 0, "{err}");
    let baseline = d.path().join("b.json");
    let (code, _, err) = run_bin(&["check", "--write-baseline", s(&baseline), s(&run)]);
    assert_eq!(code, 0, "{err}");
    let check = |junit: &Path, force: bool| {
        let mut a = vec!["check", s(&baseline), s(&run), "--junit", s(junit)];
        if force {
            a.push("--force");
        }
        run_bin(&a)
    };
    refused(
        &["check", s(&baseline), s(&run), "--junit", s(&notes)],
        &[
            s(&notes),
            "not a JUnit file written by dlg-analyze",
            "--force",
        ],
    );
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "my notes\n");
    let junit = d.path().join("junit.xml");
    for force in [false, false, true] {
        let (code, _, err) = check(&junit, force);
        assert_eq!(code, 0, "{err}");
    }
    let (code, _, err) = check(&notes, true);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read_to_string(&notes)
        .unwrap()
        .contains("<testsuite"));
}

/// The quick one-seed sweep (6 runs) on `runs` into report `out`, with `env`.
fn sweep(runs: &Path, out: &Path, env: &[(&str, &str)], extra: &[&str]) -> Child {
    let mut c = bin();
    c.args([
        "hypothesis1",
        "--quick",
        "--quiet",
        "--seeds",
        "1",
        "--jobs",
        "1",
    ])
    .arg("--runs")
    .arg(runs)
    .arg("--out")
    .arg(out)
    .args(extra)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    c.spawn().unwrap()
}

/// Wait for `child` at most `limit`; (exit code, stdout, stderr). A child still running then
/// is killed and the test fails.
fn finish(mut child: Child, limit: Duration) -> (i32, String, String) {
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > limit {
            child.kill().unwrap();
            let o = child.wait_with_output().unwrap();
            panic!(
                "still running after {limit:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A claim of `dir` by a process on another machine, with its heartbeat `age` old.
fn foreign_claim(dir: &Path, age: Duration) {
    let path = run::claim_path(dir);
    std::fs::write(&path, r#"{"host":"node-b","pid":4242,"since":1}"#).unwrap();
    let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.set_modified(SystemTime::now() - age).unwrap();
}

#[test]
fn a_claim_whose_heartbeat_stopped_is_stale_on_any_host_and_waiting_ends() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    emit_quick_with(&runs, &d.path().join("jobs.txt"), &["--seeds", "1"]);
    let dir = runs.join(RUN);
    let fast = [
        ("DLG_ANALYZE_CLAIM_TIMEOUT", "2"),
        ("DLG_ANALYZE_CLAIM_WAIT", "3"),
    ];
    // A dead node's claim: its heartbeat is older than the timeout.
    foreign_claim(&dir, Duration::from_secs(10));
    let (code, _, err) = finish(
        sweep(&runs, &d.path().join("a"), &fast, &[]),
        Duration::from_secs(60),
    );
    assert_eq!(code, 2, "{err}");
    for n in ["stale claim", "node-b", "heartbeat", "--clear-stale-claims"] {
        assert!(err.contains(n), "`{n}` missing in: {err}");
    }
    // A live claim on another host (its heartbeat goes on): the others are trained, the wait
    // says so once, and ends after the limit naming the claim and the flag.
    let beating = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let b = beating.clone();
    let claim_dir = dir.clone();
    foreign_claim(&dir, Duration::ZERO);
    let beat = std::thread::spawn(move || {
        while b.load(std::sync::atomic::Ordering::SeqCst) {
            foreign_claim(&claim_dir, Duration::ZERO);
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    let t = Instant::now();
    let (code, _, err) = finish(
        sweep(&runs, &d.path().join("b"), &fast, &[]),
        Duration::from_secs(90),
    );
    assert_eq!(code, 1, "{err}");
    assert_eq!(
        err.matches("waiting for runs claimed").count(),
        1,
        "one line per change: {err}"
    );
    for n in [RUN, "node-b", "without a change", "--clear-stale-claims"] {
        assert!(err.contains(n), "`{n}` missing in: {err}");
    }
    assert!(t.elapsed() > Duration::from_secs(3));
    assert_eq!(
        entries(&runs)
            .iter()
            .filter(|e| e.contains("-seed1") && !e.starts_with('.'))
            .count(),
        5
    );
    // Once its heartbeat stops, the claim turns stale and the flag clears it.
    beating.store(false, std::sync::atomic::Ordering::SeqCst);
    beat.join().unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let (code, stdout, err) = finish(
        sweep(&runs, &d.path().join("c"), &fast, &["--clear-stale-claims"]),
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("removed the stale claim"), "{err}");
    assert!(stdout.contains("from 6 of 6 runs"), "{stdout}");
}

#[test]
fn two_processes_with_one_job_each_share_the_runs_of_a_plan() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let (a, b) = (
        sweep(&runs, &d.path().join("a"), &[], &[]),
        sweep(&runs, &d.path().join("b"), &[], &[]),
    );
    let pids = [a.id(), b.id()];
    for c in [a, b] {
        let (code, stdout, err) = finish(c, Duration::from_secs(300));
        assert_eq!(code, 0, "{err}");
        assert!(stdout.contains("from 6 of 6 runs"), "{stdout}");
    }
    let mut by = std::collections::BTreeMap::new();
    for e in entries(&runs).iter().filter(|e| e.contains("-seed1")) {
        let info: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(runs.join(e).join("run.json")).unwrap())
                .unwrap();
        let pid = info["pid"].as_u64().unwrap() as u32;
        *by.entry(pid).or_insert(0) += 1;
    }
    assert_eq!(by.values().sum::<i32>(), 6, "{by:?}");
    for p in pids {
        assert!(
            by.get(&p).is_some_and(|n| *n >= 1),
            "process {p} trained none: {by:?}"
        );
    }
}

#[test]
fn emitting_refuses_a_runs_path_that_a_command_line_cannot_carry() {
    let d = tempfile::tempdir().unwrap();
    let jobs = d.path().join("jobs.txt");
    let newline = d.path().join("a\nb");
    refused(
        &[
            "switch",
            "--quick",
            "--runs",
            s(&newline),
            "--emit-jobs",
            s(&jobs),
        ],
        &["`--runs`", "control character", "'\\n'"],
    );
    let mut bytes = d.path().as_os_str().as_bytes().to_vec();
    bytes.extend_from_slice(b"/r\xffs");
    let odd = PathBuf::from(std::ffi::OsStr::from_bytes(&bytes));
    let o = bin()
        .args(["switch", "--quick", "--runs"])
        .arg(&odd)
        .args(["--emit-jobs", s(&jobs)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("`--runs`") && err.contains("0xff") && err.contains("not UTF-8"),
        "{err}"
    );
    assert!(!jobs.exists() && !newline.exists() && !odd.exists());
}
