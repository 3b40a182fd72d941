//! Damaged numbers, diverged runs and bad baselines never become a result: a non-finite number
//! in a run directory is damage for every command (exit 2, file, line and column named), a
//! diverged run is recorded as such and refused by name (exit 3) instead of averaged in, a bad
//! baseline is bad input (exit 2), and the smaller input errors name their field or file.

mod common;

use std::path::{Path, PathBuf};

use common::{emit_quick_with, entries, refused, run_bin, s};

/// A tiny run with a test every epoch and a checkpoint probe at its last epoch (so that it
/// has `probe_trials.csv` and `checkpoints.csv`).
fn probed_run(dir: &Path, seed: &str) -> PathBuf {
    let (code, _, err) = run_bin(&[
        "train",
        "waiting",
        "--quiet",
        "--seed",
        seed,
        "--epochs",
        "3",
        "--set",
        "model.hidden=8",
        "--set",
        "train.test_every=1",
        "--set",
        "probe.checkpoints=[3]",
        "--out",
        s(dir),
    ]);
    assert_eq!(code, 0, "{err}");
    for f in ["epochs.csv", "checkpoints.csv", "probe_trials.csv"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    dir.to_path_buf()
}

/// A copy of run directory `from` at `to` whose CSV `file` holds `value` in `column` of its
/// first data row (line 2).
fn with_value(from: &Path, to: &Path, file: &str, column: &str, value: &str) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
    }
    let text = std::fs::read_to_string(from.join(file)).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let j = lines[0].split(',').position(|c| c == column).unwrap();
    let mut f: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    f[j] = value.into();
    lines[1] = f.join(",");
    std::fs::write(to.join(file), lines.join("\n") + "\n").unwrap();
}

#[test]
fn a_non_finite_number_is_damage_named_by_file_line_and_column_in_every_command() {
    let d = tempfile::tempdir().unwrap();
    let a = probed_run(&d.path().join("a-seed1"), "1");
    let b = probed_run(&d.path().join("a-seed2"), "2");
    let baseline = d.path().join("baseline.json");
    let (code, _, err) = run_bin(&["check", "--write-baseline", s(&baseline), s(&a), s(&b)]);
    assert_eq!(code, 0, "{err}");
    for (file, column, value) in [
        ("epochs.csv", "test_success", "NaN"),
        ("epochs.csv", "td_loss", "inf"),
        ("checkpoints.csv", "grad_nonzero_frac", "NaN"),
        ("checkpoints.csv", "grad_mean_abs_nonzero", "inf"),
        ("probe_trials.csv", "gradient", "NaN"),
    ] {
        let bad = d.path().join(format!("bad-{column}"));
        with_value(&a, &bad, file, column, value);
        let path = bad.join(file);
        let needles = [
            s(&path),
            "line 2",
            &format!("`{column}` is `{value}`"),
            "not a finite number",
        ];
        let fresh = d.path().join(format!("b-{column}.json"));
        // check reads epochs.csv and checkpoints.csv; probe_trials.csv is for the figures.
        if file != "probe_trials.csv" {
            refused(&["check", s(&baseline), s(&bad), s(&b)], &needles);
            refused(
                &["check", "--write-baseline", s(&fresh), s(&bad), s(&b)],
                &needles,
            );
        }
        let out = d.path().join(format!("fig-{column}"));
        refused(&["figures", s(&bad), s(&b), "--out", s(&out)], &needles);
        assert!(!out.exists() && !fresh.exists());
    }
    // The product itself writes an undefined value as an empty field, never as NaN.
    let csv = dlg_analyze::report::Table::new()
        .col_f64("x", vec![f64::NAN, 1.0, f64::INFINITY])
        .col_opt_f64("y", vec![None, Some(f64::NAN), Some(2.0)])
        .to_csv_bytes()
        .unwrap();
    assert_eq!(String::from_utf8(csv).unwrap(), "x,y\n,\n1.0,\n,2.0\n");
}

#[test]
fn a_report_names_a_run_with_a_non_finite_number_as_damaged_with_exit_2() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let train = |out: &str| -> (i32, String, String) {
        let out = d.path().join(out);
        run_bin(&[
            "hypothesis1",
            "--quick",
            "--quiet",
            "--seeds",
            "1",
            "--runs",
            s(&runs),
            "--out",
            s(&out),
        ])
    };
    let (code, _, err) = train("first");
    assert_eq!(code, 0, "{err}");
    let run = runs.join("waiting-h16-l1-seed1");
    let good = d.path().join("good");
    std::fs::rename(&run, &good).unwrap();
    with_value(&good, &run, "epochs.csv", "train_success", "inf");
    let csv = run.join("epochs.csv");
    let (code, stdout, err) = run_bin(&[
        "report",
        "hypothesis1",
        "--runs",
        s(&runs),
        "--out",
        s(&d.path().join("r")),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("from 5 of 6 runs; 1 damaged, not counted"),
        "{stdout}"
    );
    assert!(
        err.contains(s(&csv)) && err.contains("not a finite number"),
        "{err}"
    );
    // Training the sweep over it stops with the code of damaged input, as check and figures.
    let before = entries(&runs);
    let (code, _, err) = train("second");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("damaged run waiting-h16-l1-seed1") && err.contains("line 2"),
        "{err}"
    );
    assert_eq!(entries(&runs), before);
}

/// A fast run of `dlg` into `out`, with `extra` flags; (exit code, stdout, stderr).
fn small_dlg(out: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec!["train", "dlg", "--set", "model.hidden=16", "--epochs", "30"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--quiet", "--out", s(out)]);
    run_bin(&args)
}

#[test]
fn a_diverged_run_stops_is_recorded_as_diverged_and_is_never_averaged_in() {
    let d = tempfile::tempdir().unwrap();
    let div = d.path().join("div-seed1");
    let (code, _, err) = small_dlg(&div, &["--set", "train.learning_rate=1e30"]);
    assert_eq!(code, 3, "the documented code of a diverged run: {err}");
    for n in [
        "diverged at epoch",
        "non-finite",
        "train.learning_rate = 1e30",
        "recorded as diverged",
    ] {
        assert!(err.contains(n), "`{n}` missing in: {err}");
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(div.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["outcome"], "diverged");
    let epoch = info["diverged"]["epoch"].as_u64().unwrap();
    assert!((1..30).contains(&epoch), "stopped at the epoch: {info}");
    assert_eq!(
        info["epochs"].as_u64().unwrap(),
        epoch - 1,
        "the diverged epoch is not recorded"
    );
    for f in [
        "epochs.csv",
        "grad_steps.csv",
        "checkpoints.csv",
        "probe_trials.csv",
    ] {
        if let Ok(t) = std::fs::read_to_string(div.join(f)) {
            assert!(!t.contains("NaN") && !t.contains("inf"), "{f}: {t}");
        }
    }
    dlg_analyze::run::load_run(&div).unwrap();
    // Other commands count and name it instead of averaging it in.
    let ok = d.path().join("ok-seed1");
    let (code, _, err) = small_dlg(&ok, &[]);
    assert_eq!(code, 0, "{err}");
    let fig = d.path().join("fig");
    for args in [
        vec!["figures", s(&div), s(&ok), "--out", s(&fig)],
        vec![
            "check",
            "--write-baseline",
            s(&d.path().join("b.json")),
            s(&div),
            s(&ok),
        ],
    ] {
        let (code, _, err) = run_bin(&args);
        assert_eq!(code, 3, "{args:?}: {err}");
        assert!(
            err.contains("1 of 2 runs diverged") && err.contains(s(&div)),
            "{err}"
        );
    }
    assert!(!fig.exists() && !d.path().join("b.json").exists());
}

#[test]
fn a_report_counts_diverged_runs_and_never_trains_them_again() {
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    let args = |out: &str| {
        vec![
            "hypothesis2".to_string(),
            "--quick".into(),
            "--quiet".into(),
            "--seeds".into(),
            "2".into(),
            "--set".into(),
            "run.train.learning_rate=1e30".into(),
            "--runs".into(),
            s(&runs).into(),
            "--out".into(),
            s(&d.path().join(out)).into(),
        ]
    };
    let call = |out: &str| {
        let a = args(out);
        run_bin(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let (code, _, err) = call("r");
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("2 of 2 runs diverged") && err.contains("rial-seed1"),
        "{err}"
    );
    assert!(!d.path().join("r").exists(), "no report averages them");
    let record = runs.join("rial-seed1/record.json");
    let before = std::fs::metadata(&record).unwrap().modified().unwrap();
    let (code, _, err) = call("r");
    assert_eq!(code, 3, "{err}");
    assert_eq!(
        std::fs::metadata(&record).unwrap().modified().unwrap(),
        before,
        "a diverged run is a finished run: not trained again"
    );
}

#[test]
fn a_bad_baseline_is_bad_input_named_with_exit_2() {
    let d = tempfile::tempdir().unwrap();
    let run = probed_run(&d.path().join("run"), "1");
    let file = d.path().join("baseline.json");
    let stat = r#"{"value": 0.0, "abs_tol": 1.0}"#;
    for (text, needle) in [
        (r#"{"statistics": {}}"#.to_string(), "has no statistics"),
        (
            format!(
                r#"{{"statistics": {{"final_test_success": {stat}, "final_test_success": {stat}}}}}"#
            ),
            "`final_test_success` appears twice",
        ),
    ] {
        std::fs::write(&file, text).unwrap();
        refused(&["check", s(&file), s(&run)], &[s(&file), needle]);
    }
    let missing = d.path().join("missing.json");
    refused(
        &["check", s(&missing), s(&run)],
        &[s(&missing), "cannot be read"],
    );
    refused(
        &["check", s(d.path()), s(&run)],
        &[s(d.path()), "cannot be read"],
    );
}

#[test]
fn smaller_input_errors_name_their_field_or_file() {
    let d = tempfile::tempdir().unwrap();
    let jobs = d.path().join("jobs.txt");
    let runs = d.path().join("runs");
    refused(
        &[
            "switch",
            "--quick",
            "--set",
            "report.first_seed=18446744073709551615",
            "--runs",
            s(&runs),
            "--emit-jobs",
            s(&jobs),
        ],
        &[
            "`report.first_seed`",
            "18446744073709551615",
            "9223372036854775807",
        ],
    );
    // A directory of the user's own files is no runs directory: refused, untouched.
    let mine = d.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.md"), "mine").unwrap();
    refused(
        &[
            "hypothesis1",
            "--quick",
            "--runs",
            s(&mine),
            "--emit-jobs",
            s(&jobs),
        ],
        &[s(&mine), "no runs directory", "untouched"],
    );
    assert_eq!(entries(&mine), ["notes.md"]);
    assert!(!jobs.exists());
    let missing = d.path().join("missing.toml");
    refused(
        &["train", s(&missing), "--out", s(&d.path().join("x"))],
        &[s(&missing), "dlg-analyze analyses"],
    );
    // An emitted sweep still works in a new directory.
    emit_quick_with(&runs, &jobs, &["--seeds", "1"]);
}
