//! Outputs never destroy data and inputs are always named: `--out` replaces only an earlier
//! output of the same command, damaged runs are named and not counted, sweeps can share a runs
//! directory, a run that cannot fit or cannot be written is refused before training, SIGINT
//! stops cleanly, and every config error names its key with exit code 2.

mod common;

use common::{
    bin, dead_pid, emit_quick, emit_quick_with, entries, refused, run_bin, s, train_tiny,
    wait_for_entry,
};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use dlg_analyze::report::atomic::{host_name, MARKER};
use dlg_analyze::report::{Output as Kind, StagedDir};
use dlg_analyze::run::{self, ClaimOutcome};

// ---- 1. --out replaces only an earlier output of the same command ---------------------------

#[test]
fn report_out_never_replaces_user_files_or_the_runs_directory() {
    let d = tempfile::tempdir().unwrap();
    // A directory of the user's own files.
    let mine = d.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep me").unwrap();
    refused(
        &["switch", "--quick", "--quiet", "--out", s(&mine)],
        &["is not a `switch` report", MARKER, "left untouched"],
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
        "keep me"
    );
    assert_eq!(entries(&mine), ["notes.txt"]);

    // hypothesis1 with --out equal to --runs: refused before any training or manifest.
    let x = d.path().join("x");
    refused(
        &[
            "hypothesis1",
            "--quick",
            "--quiet",
            "--runs",
            s(&x),
            "--out",
            s(&x),
        ],
        &["is the runs directory"],
    );
    assert!(!x.exists(), "nothing may be created");

    // collect into the runs directory, into its parent, or inside it.
    let nest = d.path().join("nest");
    let runs = nest.join("runs");
    emit_quick(&runs, &d.path().join("jobs.txt"));
    let before = entries(&runs);
    refused(
        &["collect", s(&runs), "--out", s(&runs)],
        &["is the runs directory"],
    );
    refused(
        &["collect", s(&runs), "--out", s(&nest)],
        &["contains the runs directory"],
    );
    refused(
        &["collect", s(&runs), "--out", s(&runs.join("report"))],
        &["lies inside the runs directory"],
    );
    // Another command's report must not pass either (a runs directory elsewhere too).
    let other = d.path().join("other");
    StagedDir::new(&other, Kind::Report("hierarchy"), false)
        .unwrap()
        .commit()
        .unwrap();
    refused(
        &["collect", s(&runs), "--out", s(&other)],
        &["is a `hierarchy` report, not a `hypothesis1` report"],
    );
    assert_eq!(entries(&runs), before, "the runs directory is untouched");

    // An earlier report of the same command is replaced (`collect DIR` is
    // `report hypothesis1 --runs DIR`).
    let report = d.path().join("report");
    for args in [
        vec!["collect", s(&runs), "--out", s(&report)],
        vec![
            "report",
            "hypothesis1",
            "--runs",
            s(&runs),
            "--out",
            s(&report),
        ],
    ] {
        let (code, out, err) = run_bin(&args);
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("from 0 of 12 runs"), "{out}");
    }
    assert!(report.join("index.md").is_file() && report.join(MARKER).is_file());
    let index = std::fs::read_to_string(report.join("index.md")).unwrap();
    assert!(index.contains("wall times sum to 0 s"), "not -0 s");

    // train --force replaces only a run directory.
    refused(
        &["train", "waiting", "--force", "--quiet", "--out", s(&mine)],
        &["is not a run directory"],
    );
    refused(
        &["train", "waiting", "--force", "--quiet", "--out", s(&runs)],
        &["is a sweep's runs directory"],
    );
    refused(
        &[
            "train",
            "waiting",
            "--force",
            "--quiet",
            "--out",
            s(&report),
        ],
        &["is a `hypothesis1` report, not a run directory"],
    );
    let run_dir = d.path().join("run");
    assert_eq!(train_tiny(&run_dir, &[]).0, 0);
    let (code, _, err) = train_tiny(&run_dir, &["--force"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(entries(&mine), ["notes.txt"]);
}

// ---- 2. seeds over the whole u64 range -------------------------------------------------------

#[test]
fn seeds_above_i64_max_train_and_round_trip() {
    let d = tempfile::tempdir().unwrap();
    let a = d.path().join("a");
    let (code, _, err) = train_tiny(&a, &["--seed", "9223372036854775808"]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(a.join("config.toml")).unwrap();
    let cfg = dlg_analyze::Config::from_toml(&text, "config.toml").unwrap();
    assert_eq!(cfg.seed, 9223372036854775808);

    let b = d.path().join("b");
    let (code, _, err) = train_tiny(&b, &["--set", "seed=18446744073709551615"]);
    assert_eq!(code, 0, "{err}");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["seed"].as_u64(), Some(u64::MAX));
    let again = cfg.with_overrides(&["seed=18446744073709551615".into()]);
    assert_eq!(again.unwrap().seed, u64::MAX);
}

// ---- 3. damaged runs are named and not counted -----------------------------------------------

/// A finished tiny run in `dir` (made by the binary).
fn tiny_run(dir: &Path) -> PathBuf {
    let r = dir.join("run");
    let (code, _, err) = train_tiny(&r, &[]);
    assert_eq!(code, 0, "{err}");
    r
}

#[test]
fn read_run_dir_names_every_kind_of_damage_by_file_and_line() {
    let d = tempfile::tempdir().unwrap();
    let good = tiny_run(d.path());
    let files = run::read_run_dir(&good).unwrap();
    assert_eq!(files.rows.len(), 3);
    let csv = std::fs::read_to_string(good.join("epochs.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    let cut = &csv[..csv.len() - lines[3].len() / 2 - 1];
    let header_only = format!("{}\n", lines[0]);
    let bad_number = {
        // Replace the train_success field of line 3 by a word (same number of fields).
        let mut f: Vec<String> = lines[2].split(',').map(str::to_string).collect();
        f[1] = "abc".into();
        let mut l: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        l[2] = f.join(",");
        l.join("\n") + "\n"
    };
    let garbage = format!("{}\n{}\nxx yy\n{}\n", lines[0], lines[1], lines[2]);
    let short = format!("{}\n{}\n{}\n", lines[0], lines[1], lines[2]);
    for (text, needles) in [
        (cut.to_string(), vec!["epochs.csv", "line 4", "cut short"]),
        (header_only, vec!["epochs.csv", "0 epoch rows", "3 epochs"]),
        (
            bad_number,
            vec![
                "epochs.csv",
                "line 3",
                "`train_success` is `abc`, not a number",
            ],
        ),
        (garbage, vec!["epochs.csv", "line 3", "1 fields"]),
        (short, vec!["epochs.csv", "2 epoch rows", "3 epochs"]),
    ] {
        let r = d.path().join("damaged");
        let _ = std::fs::remove_dir_all(&r);
        std::fs::create_dir(&r).unwrap();
        for f in ["run.json", "config.toml"] {
            std::fs::copy(good.join(f), r.join(f)).unwrap();
        }
        std::fs::write(r.join("epochs.csv"), &text).unwrap();
        let err = run::read_run_dir(&r).unwrap_err();
        assert!(err.contains(s(&r)), "names the run: {err}");
        for n in needles {
            assert!(err.contains(n), "`{n}` missing in: {err}");
        }
    }
}

/// Run one emitted line through a shell, with the real binary first on PATH.
fn run_line(line: &str) {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_dlg-analyze"));
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("sh")
        .arg("-c")
        .arg(line)
        .env("PATH", path)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(out.status.success(), "{line}: {out:?}");
}

#[test]
fn collect_lists_a_damaged_run_and_does_not_average_it() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let jobs = d.path().join("jobs.txt");
    emit_quick(&runs, &jobs);
    let text = std::fs::read_to_string(&jobs).unwrap();
    for l in text
        .lines()
        .filter(|l| l.contains("/plan/waiting-h16-l1-seed"))
    {
        run_line(l);
    }
    // Cut one run's epochs.csv in the middle of a row, as a full disk or a bad copy would.
    let csv = runs.join("waiting-h16-l1-seed1/epochs.csv");
    let full = std::fs::read(&csv).unwrap();
    std::fs::write(&csv, &full[..full.len() / 2]).unwrap();
    let out = d.path().join("report");
    let (code, stdout, err) = run_bin(&["collect", s(&runs), "--out", s(&out)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("from 1 of 12 runs; 1 damaged, not counted"),
        "{stdout}"
    );
    assert!(
        err.contains("damaged run waiting-h16-l1-seed1")
            && err.contains(s(&csv))
            && err.contains("line "),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["runs_done"], 1);
    assert_eq!(summary["runs_damaged"][0]["run"], "waiting-h16-l1-seed1");
    let cell = summary["cells"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["game"] == "waiting" && c["hidden"] == 16)
        .unwrap();
    assert_eq!(cell["seeds_done"], 1, "the damaged seed is not averaged in");
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(
        index.contains("- damaged: `waiting-h16-l1-seed1`"),
        "{index}"
    );
    // Training the sweep neither trains over the damaged run nor averages it in: it stops,
    // naming it, before any training (exit 2, the code of damaged input).
    let before = entries(&runs);
    let (code, _, err) = run_bin(&[
        "hypothesis1",
        "--quick",
        "--quiet",
        "--runs",
        s(&runs),
        "--out",
        s(&d.path().join("trained")),
    ]);
    assert_eq!(code, 2, "damaged input, as in check and figures: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for n in [
        "damaged run waiting-h16-l1-seed1",
        s(&csv),
        "line ",
        "delete",
    ] {
        assert!(err.contains(n), "`{n}` missing in: {err}");
    }
    assert_eq!(entries(&runs), before);
    assert_eq!(std::fs::read(&csv).unwrap(), &full[..full.len() / 2]);
}

// ---- 4. claims: sweeps share a runs directory ------------------------------------------------

#[test]
fn a_claim_is_exclusive_and_a_dead_claimant_is_stale() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("cell");
    let claim = match run::try_claim(&dir).unwrap() {
        ClaimOutcome::Claimed(c) => c,
        other => panic!("first claim must succeed: {other:?}"),
    };
    match run::try_claim(&dir).unwrap() {
        ClaimOutcome::Held(info, _) => {
            assert_eq!(info.pid, std::process::id());
            assert_eq!(info.host, host_name());
        }
        other => panic!("second claim must see the first: {other:?}"),
    }
    // A live claim (this test process) stops `train` on that directory.
    refused(
        &["train", "waiting", "--quiet", "--out", s(&dir)],
        &["is being trained by process", "claim file"],
    );
    drop(claim);
    assert!(!run::claim_path(&dir).exists(), "released on drop");
    // A claim of a process that no longer runs is stale.
    std::fs::write(
        run::claim_path(&dir),
        format!(
            r#"{{"host":"{}","pid":{},"since":0}}"#,
            host_name(),
            dead_pid()
        ),
    )
    .unwrap();
    assert!(matches!(
        run::try_claim(&dir).unwrap(),
        ClaimOutcome::Stale(..)
    ));
}

#[test]
fn stale_claims_stop_the_sweep_until_cleared() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let one_seed = ["--seeds", "1"];
    emit_quick_with(&runs, &d.path().join("jobs.txt"), &one_seed);
    let pid = dead_pid();
    for e in ["no-limit", "memory", "waiting"] {
        for h in [16, 32] {
            let dir = runs.join(format!("{e}-h{h}-l1-seed1"));
            std::fs::write(
                run::claim_path(&dir),
                format!(r#"{{"host":"{}","pid":{pid},"since":0}}"#, host_name()),
            )
            .unwrap();
        }
    }
    let out = d.path().join("report");
    let mut args = vec!["hypothesis1", "--quick", "--quiet", "--runs", s(&runs)];
    args.extend_from_slice(&one_seed);
    args.extend_from_slice(&["--out", s(&out)]);
    // A run claimed by a process that no longer runs is refused, naming its claim: perhaps
    // that process still writes elsewhere, so only the user may clear it.
    let before = entries(&runs);
    refused(
        &args,
        &["stale claim", "no longer runs", "--clear-stale-claims"],
    );
    assert_eq!(entries(&runs), before, "nothing trained");
    assert!(!out.exists());
    args.push("--clear-stale-claims");
    let (code, stdout, err) = run_bin(&args);
    assert_eq!(code, 0, "{err}");
    assert_eq!(err.matches("removed the stale claim").count(), 6, "{err}");
    assert!(stdout.contains("from 6 of 6 runs"), "{stdout}");
    let left: Vec<String> = entries(&runs)
        .into_iter()
        .filter(|n| n.ends_with(".claim"))
        .collect();
    assert!(left.is_empty(), "claims left: {left:?}");
}

#[test]
fn two_sweeps_on_one_runs_directory_both_finish_with_one_set_of_runs() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let spawn = |out: &str| {
        bin()
            .args(["hypothesis1", "--quick", "--seeds", "1", "--jobs", "1"])
            .args(["--quiet", "--runs", s(&runs), "--out"])
            .arg(d.path().join(out))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("a"), spawn("b"));
    for (name, child) in [("a", a), ("b", b)] {
        let o: Output = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "sweep {name}: {err}");
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("from 6 of 6 runs"), "{name}: {stdout}");
    }
    let left: Vec<String> = entries(&runs)
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "claims or staging left: {left:?}");
    assert_eq!(entries(&runs).len(), 7, "six runs and sweep.toml");
    assert_eq!(
        std::fs::read(d.path().join("a/table1.csv")).unwrap(),
        std::fs::read(d.path().join("b/table1.csv")).unwrap()
    );
}

// ---- 5. memory guard -------------------------------------------------------------------------

#[test]
fn a_run_too_large_for_the_machine_is_refused_with_its_estimate() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("big");
    let t = Instant::now();
    let err = refused(
        &[
            "train",
            "waiting",
            "--quiet",
            "--set",
            "model.hidden=4096",
            "--set",
            "model.layers=8",
            "--set",
            "batch=4096",
            "--out",
            s(&out),
        ],
        &["needs about", "GiB", "available", "--no-memory-check"],
    );
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "refused before training"
    );
    assert!(!out.exists(), "{err}");
    // A report whose runs (times the parallel workers) cannot fit stops before training too.
    let runs = d.path().join("runs");
    let t = Instant::now();
    refused(
        &[
            "hypothesis1",
            "--quick",
            "--quiet",
            "--set",
            "hidden=[4096]",
            "--set",
            "layers=[8]",
            "--seeds",
            "64",
            "--jobs",
            "64",
            "--runs",
            s(&runs),
            "--out",
            s(&d.path().join("report")),
        ],
        &["needs about", "GiB", "available", "--no-memory-check"],
    );
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "refused before training"
    );
    assert_eq!(entries(&runs), ["sweep.toml"], "no run started");
    // The estimate covers what a small run really uses (its peak in run.json).
    let small = tiny_run(d.path());
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(small.join("run.json")).unwrap()).unwrap();
    let text = std::fs::read_to_string(small.join("config.toml")).unwrap();
    let cfg = dlg_analyze::Config::from_toml(&text, "config.toml").unwrap();
    let peak = info["peak_rss_bytes"].as_u64().unwrap();
    assert!(
        run::memory_estimate(&cfg) >= peak,
        "estimate {} < peak {peak}",
        run::memory_estimate(&cfg)
    );
}

// ---- 6. sweep.toml is never rewritten with other settings ------------------------------------

#[test]
fn emitting_with_other_settings_is_refused_naming_the_keys() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let jobs = d.path().join("jobs.txt");
    emit_quick(&runs, &jobs);
    let manifest = std::fs::read(runs.join("sweep.toml")).unwrap();
    refused(
        &[
            "hypothesis1",
            "--quiet",
            "--runs",
            s(&runs),
            "--emit-jobs",
            s(&jobs),
        ],
        &[
            "other settings",
            "quick is true (these flags give false)",
            "settings.seeds is 2 (these flags give 3)",
            "settings.hidden",
        ],
    );
    refused(
        &[
            "hypothesis1",
            "--quick",
            "--seeds",
            "3",
            "--quiet",
            "--runs",
            s(&runs),
            "--out",
            s(&d.path().join("r")),
        ],
        &["settings.seeds is 2 (these flags give 3)"],
    );
    assert_eq!(std::fs::read(runs.join("sweep.toml")).unwrap(), manifest);
}

// ---- 7. SIGINT / SIGTERM / SIGHUP --------------------------------------------------------------

#[test]
fn sigint_sigterm_and_sighup_stop_at_an_epoch_and_remove_the_staging_directory() {
    // SIGHUP: a closed terminal or ssh session, treated like SIGTERM.
    for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("run");
        let child = bin()
            .args(["train", "waiting", "--quiet", "--epochs", "1000000"])
            .args(["--set", "model.hidden=8", "--set", "probe.checkpoints=[]"])
            .arg("--out")
            .arg(&out)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The staging directory exists from before the first epoch; the claim follows it.
        wait_for_entry(d.path(), ".run.claim");
        std::thread::sleep(Duration::from_millis(200));
        unsafe { libc::kill(child.id() as libc::pid_t, signal) };
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{err}");
        assert!(err.contains("interrupted"), "{err}");
        assert!(
            entries(d.path()).is_empty(),
            "staging, claim or run left: {:?}",
            entries(d.path())
        );
    }
}

#[test]
fn staging_directories_of_dead_processes_are_cleaned_at_the_next_start() {
    let d = tempfile::tempdir().unwrap();
    let pid = dead_pid();
    let ours = d.path().join(format!(".old.tmp-{pid}-0"));
    std::fs::create_dir(&ours).unwrap();
    std::fs::write(
        ours.join(MARKER),
        format!(
            r#"{{"kind":"run","command":"train","host":"{}","pid":{pid}}}"#,
            host_name()
        ),
    )
    .unwrap();
    // Without a marker of this machine: perhaps another machine's, so only named.
    let foreign = d.path().join(format!(".other.tmp-{pid}-3"));
    std::fs::create_dir(&foreign).unwrap();
    let (code, _, err) = train_tiny(&d.path().join("run"), &[]);
    assert_eq!(code, 0, "{err}");
    assert!(!ours.exists(), "{err}");
    assert!(
        err.contains(&format!("removed `{}`", ours.display())),
        "{err}"
    );
    assert!(foreign.exists());
    assert!(
        err.contains(s(&foreign)) && err.contains("delete it"),
        "{err}"
    );
}

// ---- 8. --out is checked before training -----------------------------------------------------

#[test]
fn an_unwritable_out_fails_before_training() {
    let d = tempfile::tempdir().unwrap();
    let long = d.path().join("a".repeat(250));
    let t = Instant::now();
    let mut args = vec![
        "train",
        "waiting",
        "--quiet",
        "--epochs",
        "1000000",
        "--set",
        "model.hidden=8",
        "--out",
    ];
    args.push(s(&long));
    refused(&args, &["`--out`", "at most", "bytes", "255"]);
    // Below a file: named before training as well.
    let file = d.path().join("file");
    std::fs::write(&file, "x").unwrap();
    let below = file.join("x").join("run");
    args.pop();
    args.push(s(&below));
    refused(&args, &[s(&file), "is a file"]);
    assert!(t.elapsed() < Duration::from_secs(5), "no training happened");
}

// ---- 9. two writers of one run directory -----------------------------------------------------

#[test]
fn concurrent_commits_to_one_directory_all_succeed() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    for round in 0..20 {
        std::thread::scope(|scope| {
            for w in 0..3 {
                let out = &out;
                scope.spawn(move || {
                    let staged = StagedDir::new(out, Kind::Run, true).unwrap();
                    std::fs::write(staged.path().join("w"), format!("{round}-{w}")).unwrap();
                    staged.commit().unwrap();
                });
            }
        });
        let w = std::fs::read_to_string(out.join("w")).unwrap();
        assert!(w.starts_with(&format!("{round}-")), "{w}");
        assert_eq!(entries(d.path()), ["out"], "nothing left beside it");
    }
}

#[test]
fn two_train_force_writers_never_fail_obscurely() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    for _ in 0..3 {
        let spawn = || {
            bin()
                .args(["train", "waiting", "--quiet", "--force", "--epochs", "60"])
                .args(["--set", "model.hidden=8", "--set", "probe.checkpoints=[]"])
                .arg("--out")
                .arg(&out)
                .stderr(Stdio::piped())
                .stdout(Stdio::null())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn(), spawn());
        for c in [a, b] {
            let o = c.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            match o.status.code() {
                Some(0) => {}
                Some(2) => assert!(err.contains("is being trained by process"), "{err}"),
                other => panic!("exit {other:?}: {err}"),
            }
        }
        run::read_run_dir(&out).unwrap();
        assert_eq!(entries(d.path()), ["run"]);
    }
}

// ---- 10. config errors: exit 2, the key named ------------------------------------------------

#[test]
fn config_errors_exit_2_and_name_their_key() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("x");
    let o = s(&out);
    fn with<'a>(o: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec!["train", "waiting", "--quiet", "--out", o];
        a.extend_from_slice(extra);
        a
    }
    let train = |extra: &[&'static str]| with(o, extra);
    refused(
        &train(&["--epochs", "20", "--set", "epochs=0"]),
        &["`epochs`", "1..=10000000"],
    );
    refused(&train(&["--epochs", "0"]), &["`epochs`"]);
    refused(
        &train(&["--set", "train.rmsprop_eps=inf"]),
        &["`train.rmsprop_eps`", "finite"],
    );
    refused(
        &train(&["--set", "probe.checkpoints=[20, 0]"]),
        &["`probe.checkpoints`", "sorted ascending without repeats"],
    );
    refused(
        &train(&["--set", "probe.checkpoints=[0, 20, 20]"]),
        &["`probe.checkpoints`", "without repeats"],
    );
    refused(
        &train(&["--set", "model.hidden=\"wide\""]),
        &["`model.hidden`", "--set"],
    );
    let file = d.path().join("bad.toml");
    std::fs::write(
        &file,
        "game = \"waiting\"\nseed = 1\nepochs = 3\nbatch = 4\n[model]\nhidden = \"wide\"\n",
    )
    .unwrap();
    refused(
        &["train", s(&file), "--quiet", "--out", o],
        &["`model.hidden`", "line 6"],
    );
    std::fs::write(
        &file,
        "game = \"waiting\"\nseed = 1\nepochs = 3\nbatch = 4\n[train]\nrmsprop_eps = nan\n",
    )
    .unwrap();
    refused(
        &["train", s(&file), "--quiet", "--out", o],
        &["`train.rmsprop_eps`"],
    );
    refused(
        &["collect", s(&d.path().join("nowhere"))],
        &["`DIR`", "does not exist"],
    );
    assert!(!out.exists());
}

// ---- 11. tests clean up after themselves -----------------------------------------------------

#[test]
fn static_fixture_directories_are_removed_at_exit() {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    if let Ok(note) = std::env::var("DLG_ANALYZE_FIXTURE_NOTE") {
        // The child: a fixture held in a static, as the quick-report tests hold theirs.
        let dir = DIR.get_or_init(common::static_tempdir);
        std::fs::write(dir.path().join("data"), "x").unwrap();
        std::fs::write(note, s(dir.path())).unwrap();
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let note = d.path().join("note");
    let o = Command::new(std::env::current_exe().unwrap())
        .args(["static_fixture_directories_are_removed_at_exit", "--exact"])
        .env("DLG_ANALYZE_FIXTURE_NOTE", &note)
        .output()
        .unwrap();
    assert!(o.status.success(), "{o:?}");
    let dir = PathBuf::from(std::fs::read_to_string(&note).unwrap());
    assert!(dir.is_absolute());
    assert!(!dir.exists(), "{} was left behind", dir.display());
}
