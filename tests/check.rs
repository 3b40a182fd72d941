//! `dlg-analyze check`: exit 0 when every statistic holds, 1 when one drifts (named in the
//! table, the error and the JUnit file), 2 on bad input.

use std::path::Path;
use std::process::Command;

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

fn check(args: &[&Path]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .arg("check")
        .args(args)
        .output()
        .unwrap()
}

const BASELINE: &str = r#"{"about": "test", "statistics": {
    "dlg-correct/final_success": {"value": 0.56, "abs_tol": 0.05},
    "waiting/nonzero_frac@100": {"value": 0.9, "abs_tol": 0.1}}}"#;

#[test]
fn check_passes_within_tolerance_and_fails_on_drift() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("base.json");
    write(&base, BASELINE);
    let report = dir.path().join("report");
    std::fs::create_dir(&report).unwrap();
    write(
        &report.join("summary.json"),
        r#"{"headline": {"dlg-correct/final_success": 0.58, "waiting/nonzero_frac@100": 0.95}}"#,
    );
    let ok = check(&[&base, &report]);
    let table = String::from_utf8_lossy(&ok.stdout);
    assert_eq!(ok.status.code(), Some(0), "{table}");
    assert!(
        table.contains("2 of 2 statistics within tolerance"),
        "{table}"
    );

    // A learning rate that moved the success: the drifting statistic is named.
    write(
        &report.join("summary.json"),
        r#"{"headline": {"dlg-correct/final_success": 0.31, "waiting/nonzero_frac@100": 0.95}}"#,
    );
    let junit = dir.path().join("check.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .arg("check")
        .arg(&base)
        .arg(&report)
        .arg("--junit")
        .arg(&junit)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("dlg-correct/final_success") && l.ends_with("DRIFT")),
        "{stdout}"
    );
    assert!(stderr.contains("dlg-correct/final_success"), "{stderr}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains(r#"tests="2" failures="1""#), "{xml}");
    assert!(
        xml.contains(r#"name="dlg-correct/final_success">"#),
        "{xml}"
    );

    // A statistic the report lacks is drift, not a pass.
    write(
        &report.join("summary.json"),
        r#"{"headline": {"waiting/nonzero_frac@100": 0.95}}"#,
    );
    let out = check(&[&base, &report]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("missing"));
}

#[test]
fn check_refuses_bad_input_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("base.json");
    write(&base, BASELINE);
    // Not a report directory.
    let out = check(&[&base, dir.path()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("summary.json"));
    // A baseline whose tolerance is not a number.
    let report = dir.path().join("r");
    std::fs::create_dir(&report).unwrap();
    write(&report.join("summary.json"), r#"{"headline": {}}"#);
    write(
        &base,
        r#"{"statistics": {"x": {"value": 1, "abs_tol": "wide"}}}"#,
    );
    let out = check(&[&base, &report]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("statistics.x.abs_tol"));
}

fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(args)
        .output()
        .unwrap()
}

fn os(s: &str) -> &std::ffi::OsStr {
    std::ffi::OsStr::new(s)
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A summary.json whose headline_spread holds one statistic of each kind, at both sides of
/// its kind's minimum.
const SPREAD_SUMMARY: &str = r#"{"headline": {"a/success": 0.6}, "headline_spread": {
    "command": "hypothesis4 --quick", "seeds": [1, 2, 3, 4], "statistics": {
    "a/success":      {"value": 0.6,   "seed_std": 0.1,    "seeds": 4, "kind": "share"},
    "a/success_flat": {"value": 0.6,   "seed_std": 0.01,   "seeds": 4, "kind": "share"},
    "a/mi":           {"value": 1.2,   "seed_std": 0.09,   "seeds": 9, "kind": "bits"},
    "a/mi_flat":      {"value": 1.2,   "seed_std": 0.0,    "seeds": 1, "kind": "bits"},
    "a/grad":         {"value": 0.002, "seed_std": 0.0001, "seeds": 4, "kind": "magnitude"},
    "a/grad_wide":    {"value": -0.002,"seed_std": 0.004,  "seeds": 4, "kind": "magnitude"},
    "a/epoch":        {"value": 300.0, "seed_std": 20.0,   "seeds": 4, "kind": "count"},
    "a/epoch_wide":   {"value": 300.0, "seed_std": 100.0,  "seeds": 4, "kind": "count"},
    "a/seeds":        {"value": 2.0,   "seed_std": 0.0,    "seeds": 2, "kind": "count"},
    "a/floor":        {"value": 0.375, "seed_std": 0.0,    "seeds": 1, "kind": "exact"}}}}"#;

#[test]
fn written_baseline_tolerances_follow_the_one_rule() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    std::fs::create_dir(&report).unwrap();
    write(&report.join("summary.json"), SPREAD_SUMMARY);
    let base = dir.path().join("base.json");
    let out = run(&[
        os("check"),
        os("--write-baseline"),
        base.as_os_str(),
        report.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let b = read_json(&base);
    // abs_tol = max(4 x seed_std / sqrt(seeds), minimum by kind), worked out by hand.
    let expected = [
        ("a/success", 0.2),       // 4 x 0.1 / 2 over the share minimum 0.05
        ("a/success_flat", 0.05), // 4 x 0.01 / 2 = 0.02 under it
        ("a/mi", 0.12),           // 4 x 0.09 / 3 over the 0.05 bits
        ("a/mi_flat", 0.05),      // one seed: the minimum
        ("a/grad", 0.0005),       // 4 x 0.0001 / 2 = 0.0002 under 25 % of 0.002
        ("a/grad_wide", 0.008),   // 4 x 0.004 / 2 over 25 % of |-0.002|
        ("a/epoch", 75.0),        // 4 x 20 / 2 = 40 under 25 % of 300
        ("a/epoch_wide", 200.0),  // 4 x 100 / 2 over it
        ("a/seeds", 1.0),         // 25 % of 2 under the count minimum 1
        ("a/floor", 1e-9),        // exact
    ];
    let stats = b["statistics"].as_object().unwrap();
    assert_eq!(stats.len(), expected.len());
    for (k, tol) in expected {
        let got = stats[k]["abs_tol"].as_f64().unwrap();
        assert!(
            (got - tol).abs() <= 1e-12 * tol.max(1.0),
            "{k}: {got} != {tol}"
        );
    }
    assert_eq!(stats["a/grad_wide"]["value"].as_f64(), Some(-0.002));
    assert_eq!(stats["a/epoch"]["kind"], "count");
    assert_eq!(stats["a/mi"]["seeds"], 9);
    assert_eq!(b["seeds"], serde_json::json!([1, 2, 3, 4]));
    let about = b["about"].as_str().unwrap();
    assert!(
        about.contains("max(4 x seed_std / sqrt(seeds), minimum by kind)")
            && about.contains("hypothesis4 --quick"),
        "{about}"
    );
    // The report passes its own baseline.
    let out = check(&[&base, &report]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn write_baseline_refuses_to_overwrite_and_names_a_missing_spread() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    std::fs::create_dir(&report).unwrap();
    write(&report.join("summary.json"), SPREAD_SUMMARY);
    let base = dir.path().join("base.json");
    write(&base, "keep me");
    let args = [
        os("check"),
        os("--write-baseline"),
        base.as_os_str(),
        report.as_os_str(),
    ];
    let out = run(&args);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read_to_string(&base).unwrap(), "keep me");
    let mut forced = args.to_vec();
    forced.push(os("--force"));
    assert!(run(&forced).status.success());
    assert!(read_json(&base)["statistics"]["a/floor"].is_object());

    // A summary without the spread: named, nothing written.
    write(
        &report.join("summary.json"),
        r#"{"headline": {"a/success": 0.6}}"#,
    );
    let fresh = dir.path().join("fresh.json");
    let out = run(&[
        os("check"),
        os("--write-baseline"),
        fresh.as_os_str(),
        report.as_os_str(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("headline_spread") && err.contains("summary.json"),
        "{err}"
    );
    assert!(!fresh.exists());
}

/// A hand-made run directory as `dlg-analyze train` writes it: test success `tests` at
/// epochs 1, 2, 3 (None: no test), a final evaluation, one checkpoint at epoch 0.
fn fake_run(
    dir: &Path,
    seed: u64,
    tests: [Option<f64>; 3],
    final_eval: (f64, f64),
    checkpoint: (f64, f64),
) {
    std::fs::create_dir_all(dir).unwrap();
    write(
        &dir.join("run.json"),
        &format!(r#"{{"analysis": "waiting", "seed": {seed}, "game": "waiting", "epochs": 3}}"#),
    );
    let mut csv = String::from("epoch,train_success,test_success,td_loss,grad_count\n");
    for (i, t) in tests.iter().enumerate() {
        let t = t.map_or(String::new(), |t| t.to_string());
        csv.push_str(&format!("{},0.5,{t},0.1,10\n", i + 1));
    }
    write(&dir.join("epochs.csv"), &csv);
    write(
        &dir.join("final.json"),
        &format!(
            r#"{{"epoch": 3, "trials": 100, "wins": 50, "success": {}, "success_interval": null,
                "mi_bits": [0.1], "mi_mm_bits": [0.1], "mi_mm_bits_mean": {}, "mi_p_value": null,
                "success_equal": null, "success_unequal": null, "early_pull_rate": null}}"#,
            final_eval.0, final_eval.1
        ),
    );
    write(
        &dir.join("checkpoints.csv"),
        &format!(
            "epoch,grad_count,grad_nonzero_frac,grad_above_eps_frac,grad_mean_abs_nonzero,grad_std_abs_nonzero\n0,100,{},1.0,{},0.001\n",
            checkpoint.0, checkpoint.1
        ),
    );
}

#[test]
fn check_on_run_directories_uses_the_mean_over_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    fake_run(
        &a,
        1,
        [None, Some(0.2), Some(0.5)],
        (0.6, 1.0),
        (1.0, 0.002),
    );
    fake_run(
        &b,
        2,
        [Some(0.5), Some(0.96), Some(0.9)],
        (0.8, 0.5),
        (0.5, 0.004),
    );
    let base = dir.path().join("runs.json");
    let out = run(&[
        os("check"),
        os("--write-baseline"),
        base.as_os_str(),
        a.as_os_str(),
        b.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = read_json(&base)["statistics"].clone();
    let value = |k: &str| {
        s[k]["value"]
            .as_f64()
            .unwrap_or_else(|| panic!("no {k}: {s}"))
    };
    let close = |k: &str, v: f64| assert!((value(k) - v).abs() < 1e-12, "{k}: {} != {v}", value(k));
    close("final_test_success", 0.7); // (0.5 + 0.9) / 2: the last test of each run
    close("final_success", 0.7); // (0.6 + 0.8) / 2
    close("final_mi_bits", 0.75); // (1.0 + 0.5) / 2
    close("reached_095_share", 0.5); // only b reached 0.95 (epoch 2)
    close("first_epoch_test_success_095", 2.0);
    assert_eq!(s["first_epoch_test_success_095"]["seeds"], 1);
    close("nonzero_frac@0", 0.75);
    close("mean_abs_nonzero@0", 0.003);
    // seed std of (0.5, 0.9) = 0.2 sqrt(2) = 0.2828...; 4 x 0.2828 / sqrt(2) = 0.8
    assert!((s["final_test_success"]["abs_tol"].as_f64().unwrap() - 0.8).abs() < 1e-12);
    let about = read_json(&base)["about"].as_str().unwrap().to_string();
    assert!(about.contains("train waiting"), "{about}");

    // The runs pass their own baseline; a baseline they drifted from fails, with the mean.
    let out = check(&[&base, &a, &b]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let drifted = dir.path().join("drifted.json");
    write(
        &drifted,
        r#"{"statistics": {"final_test_success": {"value": 0.5, "abs_tol": 0.1}}}"#,
    );
    let out = check(&[&drifted, &a, &b]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.lines().any(|l| l.starts_with("final_test_success")
            && l.contains("0.700000")
            && l.ends_with("DRIFT")),
        "{stdout}"
    );
    // Only `a`: its own values.
    let out = check(&[&drifted, &a]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn a_damaged_run_directory_is_named_and_not_averaged_in() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    fake_run(
        &a,
        1,
        [None, Some(0.2), Some(0.5)],
        (0.6, 1.0),
        (1.0, 0.002),
    );
    fake_run(
        &b,
        2,
        [Some(0.5), Some(0.96), Some(0.9)],
        (0.8, 0.5),
        (0.5, 0.004),
    );
    // Cut short in its last row, as a copy that stopped.
    let csv = std::fs::read_to_string(b.join("epochs.csv")).unwrap();
    write(&b.join("epochs.csv"), &csv[..csv.len() - 4]);
    let base = dir.path().join("base.json");
    write(
        &base,
        r#"{"statistics": {"final_test_success": {"value": 0.5, "abs_tol": 0.1}}}"#,
    );
    let new = dir.path().join("new.json");
    for args in [
        vec![os("check"), base.as_os_str(), a.as_os_str(), b.as_os_str()],
        vec![
            os("check"),
            os("--write-baseline"),
            new.as_os_str(),
            a.as_os_str(),
            b.as_os_str(),
        ],
    ] {
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&format!("`{}`", b.display())) && err.contains("epochs.csv"),
            "{err}"
        );
        assert!(!err.contains(&format!("`{}`", a.display())), "{err}");
        assert!(out.stdout.is_empty(), "nothing is checked");
    }
    assert!(!new.exists());
    // A final.json that is no final evaluation is damage too.
    fake_run(
        &b,
        2,
        [Some(0.5), Some(0.96), Some(0.9)],
        (0.8, 0.5),
        (0.5, 0.004),
    );
    write(&b.join("final.json"), r#"{"success": "high"}"#);
    let out = check(&[&base, &a, &b]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("final.json"), "{err}");
}

/// Real `train` run directories: the baseline's final test success is the mean of each
/// run's last test in epochs.csv, its checkpoint statistics those of checkpoints.csv.
#[test]
fn check_reads_the_run_directories_train_writes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("small.toml");
    write(
        &cfg,
        "game = \"waiting\"\nseed = 3\nepochs = 12\nbatch = 4\n[model]\nrnn = \"lstm\"\nhidden = 8\nlayers = 1\ndropout = 0.0\ncomm_bits = 2\n[train]\ntest_every = 5\n[probe]\ncheckpoints = [0, 10]\nprobe_trials = 8\n",
    );
    let mut runs = Vec::new();
    for seed in ["3", "4"] {
        let out_dir = dir.path().join(format!("seed{seed}"));
        let out = run(&[
            os("train"),
            cfg.as_os_str(),
            os("--quiet"),
            os("--seed"),
            os(seed),
            os("--out"),
            out_dir.as_os_str(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        runs.push(out_dir);
    }
    // Read the files independently of dlg-analyze.
    let column = |path: &Path, name: &str| -> Vec<Option<f64>> {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let i = lines
            .next()
            .unwrap()
            .split(',')
            .position(|c| c == name)
            .unwrap();
        lines
            .map(|l| l.split(',').nth(i).unwrap().parse().ok())
            .collect()
    };
    let last_test: Vec<f64> = runs
        .iter()
        .map(|r| {
            column(&r.join("epochs.csv"), "test_success")
                .into_iter()
                .flatten()
                .last()
                .unwrap()
        })
        .collect();
    let frac_at_10: Vec<f64> = runs
        .iter()
        .map(|r| {
            let p = r.join("checkpoints.csv");
            let e = column(&p, "epoch");
            let f = column(&p, "grad_nonzero_frac");
            f[e.iter().position(|e| *e == Some(10.0)).unwrap()].unwrap()
        })
        .collect();
    let base = dir.path().join("base.json");
    let mut args = vec![os("check"), os("--write-baseline"), base.as_os_str()];
    args.extend(runs.iter().map(|r| r.as_os_str()));
    let out = run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let b = read_json(&base);
    let s = &b["statistics"];
    let close = |k: &str, v: f64| {
        let got = s[k]["value"]
            .as_f64()
            .unwrap_or_else(|| panic!("no {k}: {s}"));
        assert!((got - v).abs() < 1e-12, "{k}: {got} != {v}");
    };
    close("final_test_success", (last_test[0] + last_test[1]) / 2.0);
    close("nonzero_frac@10", (frac_at_10[0] + frac_at_10[1]) / 2.0);
    assert_eq!(s["final_test_success"]["seeds"], 2);
    assert_eq!(b["seeds"], serde_json::json!([3, 4]));
    let mut args = vec![os("check"), base.as_os_str()];
    args.extend(runs.iter().map(|r| r.as_os_str()));
    let out = run(&args);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // A per-trial record file cut short is named, as a report would find it.
    let trials = runs[1].join("probe_trials.csv");
    let text = std::fs::read_to_string(&trials).unwrap();
    write(&trials, &text[..text.len() - 3]);
    let out = run(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("probe_trials.csv"), "{stderr}");
}
