//! A researcher's own settings and what an output says made it: `analyses NAME` prints a
//! built-in settings file, `--config FILE` replaces it (checked as it is, honoured by emitted
//! jobs and by `report --runs`), a differing `analyses/NAME.toml` in the working directory is
//! named; every run.json, summary.json and report page records the binary's own commit, also
//! when the command runs outside any git checkout.

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The built-in switch settings with n = 3 trained for 100 `--quick` epochs instead of 400.
fn edited_switch_settings(dir: &Path) -> std::path::PathBuf {
    let out = run(bin().args(["analyses", "switch-report"]));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("epochs_n3 = 400"), "{text}");
    let p = dir.join("my-switch.toml");
    std::fs::write(&p, text.replace("epochs_n3 = 400", "epochs_n3 = 100")).unwrap();
    p
}

#[test]
fn analyses_name_prints_the_built_in_file_and_names_the_allowed_ones() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("analyses");
    for name in ["hypothesis4", "switch-report", "dlg", "hierarchy"] {
        let out = run(bin().args(["analyses", name]));
        assert_eq!(
            out.stdout,
            std::fs::read(root.join(format!("{name}.toml"))).unwrap(),
            "{name}"
        );
    }
    let list = run(bin().arg("analyses"));
    let list = String::from_utf8_lossy(&list.stdout);
    for name in ["dlg", "hypothesis1", "switch-report"] {
        assert!(list.lines().any(|l| l.starts_with(name)), "{list}");
    }
    let out = bin().args(["analyses", "hypothesis5"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("hypothesis5")
            && err.contains("hypothesis4, hypothesis4-paper, switch-report"),
        "{err}"
    );
    let help = run(bin().args(["hypothesis4", "--help"]));
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("Built-in settings (a copy is analyses/hypothesis4.toml; pass --config to use an edited one)"),
        "{help}"
    );
}

#[test]
fn a_bad_config_file_names_its_field_and_the_allowed_ones() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("analyses/hypothesis4.toml"),
    )
    .unwrap();
    std::fs::write(&p, text.replace("window = 10", "windw = 10")).unwrap();
    for (args, want) in [
        (
            vec!["hypothesis4", "--config"],
            vec!["unknown field `windw`", "`window`", "bad.toml"],
        ),
        (
            vec!["hypothesis4", "--config", "/nonexistent/x.toml"],
            vec!["--config", "/nonexistent/x.toml"],
        ),
    ] {
        let mut cmd = bin();
        cmd.args(&args);
        if args.len() == 2 {
            cmd.arg(&p);
        }
        let out = cmd
            .args(["--quick", "--quiet"])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        for w in want {
            assert!(stderr(&out).contains(w), "{w}: {}", stderr(&out));
        }
    }
    // A value out of range in the file is named as the built-in one's would be.
    std::fs::write(&p, text.replace("window = 10", "window = 0")).unwrap();
    let out = bin()
        .args(["hypothesis4", "--quick", "--quiet", "--config"])
        .arg(&p)
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("`window`"), "{}", stderr(&out));
}

/// The edited settings are what the runs train, the emitted jobs carry them, and the report
/// rebuilt from those jobs' runs is byte for byte the report the command built itself.
#[test]
fn a_config_file_is_used_by_the_runs_the_emitted_jobs_and_the_rebuilt_report() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = edited_switch_settings(dir.path());
    let cfg_arg = cfg.to_str().unwrap();
    let direct = dir.path().join("direct");
    run(bin()
        .args([
            "switch", "--quick", "--agents", "3", "--quiet", "--config", cfg_arg, "--out",
        ])
        .arg(&direct));
    let runs = dir.path().join("direct-runs");
    let epochs = std::fs::read_to_string(runs.join("n3-seed1/epochs.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(epochs, 100, "the run trained the built-in 400 epochs");
    let r = common::rebuild_from_emitted_jobs(
        "switch",
        &["--quick", "--agents", "3", "--config", cfg_arg],
        &direct,
    );
    assert!(
        r.compared.iter().any(|f| f == "summary.json"),
        "{:?}",
        r.compared
    );
    // The runs directory keeps its settings: without --config the same flags are refused.
    let out = bin()
        .args(["switch", "--quick", "--agents", "3", "--quiet", "--runs"])
        .arg(&runs)
        .arg("--out")
        .arg(dir.path().join("other"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("epochs is 100 (these flags give 400)")
            && stderr(&out).contains("--config"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_differing_local_copy_of_the_settings_is_named_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = edited_switch_settings(dir.path());
    std::fs::create_dir(dir.path().join("analyses")).unwrap();
    let local = dir.path().join("analyses/switch-report.toml");
    let emit = |extra: &[&str]| {
        let out = run(bin()
            .args(["switch", "--quick", "--emit-jobs", "jobs.txt"])
            .args(extra)
            .current_dir(dir.path()));
        stderr(&out)
    };
    // The built-in file itself: nothing to say.
    std::fs::write(
        &local,
        run(bin().args(["analyses", "switch-report"])).stdout,
    )
    .unwrap();
    assert!(!emit(&[]).contains("note:"));
    std::fs::copy(&cfg, &local).unwrap();
    let said = emit(&["--runs", "r1"]);
    assert_eq!(
        said.lines().filter(|l| l.starts_with("note:")).count(),
        1,
        "{said}"
    );
    assert!(
        said.contains("using the built-in settings `switch-report`")
            && said.contains("--config analyses/switch-report.toml"),
        "{said}"
    );
    let said = emit(&["--runs", "r2", "--config", "analyses/switch-report.toml"]);
    assert!(
        said.contains("using `--config analyses/switch-report.toml`")
            && said.contains("without it the built-in settings"),
        "{said}"
    );
}

fn git(args: &[&str]) -> String {
    let out = Command::new("git")
        .arg("-C")
        .arg(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "git {args:?}");
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// A run and a report made in a directory outside any git checkout record the commit the
/// binary was built from (and whether its tree was dirty), not the working directory's.
#[test]
fn outputs_made_outside_any_checkout_record_the_binarys_commit() {
    let dir = tempfile::tempdir().unwrap();
    let outside = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(
        !outside.status.success(),
        "the temporary directory lies in a git checkout"
    );
    let head = git(&["rev-parse", "HEAD"]);
    let clean_now = git(&["status", "--porcelain", "--untracked-files=no"]).is_empty();
    run(bin()
        .args([
            "switch", "--quick", "--agents", "3", "--quiet", "--out", "rep",
        ])
        .current_dir(dir.path()));
    let json = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(p)).unwrap()).unwrap()
    };
    let info = json("rep-runs/n3-seed1/run.json");
    assert_eq!(info["git_commit"], head.as_str());
    let summary = json("rep/summary.json");
    for build in [&info["build"], &summary["build"]] {
        assert_eq!(build["git_commit"], head.as_str());
        assert!(build["git_dirty"].is_boolean(), "{build}");
        if clean_now {
            // A clean tree now means the build script last ran on it (it reruns on commits).
            assert_eq!(build["git_dirty"], false);
        }
        assert!(
            build["rustc"].as_str().unwrap().starts_with("rustc "),
            "{build}"
        );
        assert!(!build["kernels"].as_str().unwrap().is_empty());
        assert!(build["cpu_features"].is_array());
    }
    let index = std::fs::read_to_string(dir.path().join("rep/index.md")).unwrap();
    assert!(index.contains(&format!("git commit {head}")), "{index}");
    // The cell is named as in the text, not as the enum variant.
    assert!(
        index.contains("GRU 2 x 64") && !index.contains("Gru"),
        "{index}"
    );
    let version = run(bin().arg("--version").current_dir(dir.path()));
    let version = String::from_utf8_lossy(&version.stdout);
    assert!(
        version.contains(&head) && version.contains("rustc ") && version.contains("kernels: "),
        "{version}"
    );
    // The same binary and seed give the same summary.json, provenance included.
    run(bin()
        .args(["report", "switch", "--runs", "rep-runs", "--out", "again"])
        .current_dir(dir.path()));
    assert_eq!(
        std::fs::read(dir.path().join("rep/summary.json")).unwrap(),
        std::fs::read(dir.path().join("again/summary.json")).unwrap()
    );
}
