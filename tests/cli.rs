//! The binary as a user runs it: bad input gives a clear message naming the field and the
//! allowed values and a non-zero exit; a run writes its directory; same seed, same bytes,
//! whatever the thread count.

use std::path::Path;
use std::process::{Command, Output};

mod common;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
}

fn write_toml(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.display().to_string()
}

const SMALL: &str = r#"
game = "waiting"
seed = 3
epochs = 12
batch = 4
[model]
rnn = "lstm"
hidden = 8
layers = 1
dropout = 0.2
comm_bits = 2
[train]
test_every = 5
[probe]
checkpoints = [0, 10]
probe_trials = 8
"#;

/// Run `cmd`, which must succeed (its stderr in the message if not), and return its output.
fn succeeds(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Run and return (exit code, stderr).
fn fails(args: &[&str]) -> (i32, String) {
    let out = bin().args(args).output().unwrap();
    assert!(!out.status.success(), "expected failure for {args:?}");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!err.contains("panicked"), "a panic reached the user: {err}");
    (out.status.code().unwrap_or(-1), err)
}

#[test]
fn unknown_analysis_names_the_allowed_ones() {
    let (_, err) = fails(&["train", "nonsense", "--quiet"]);
    assert!(err.contains("unknown analysis `nonsense`"), "{err}");
    assert!(
        err.contains("dlg") && err.contains("waiting") && err.contains("no-limit"),
        "{err}"
    );
}

#[test]
fn bad_values_name_their_field() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("hidden = 8", "hidden = 0", "model.hidden"),
        (
            "[train]",
            "[train]\nlearning_rate = -0.1",
            "train.learning_rate",
        ),
        ("comm_bits = 2", "comm_bits = 9", "model.comm_bits"),
        ("dropout = 0.2", "dropout = 1.5", "model.dropout"),
        ("batch = 4", "batch = 1", "batch"),
        (
            "checkpoints = [0, 10]",
            "checkpoints = [0, 99]",
            "probe.checkpoints",
        ),
    ];
    for (i, (from, to, field)) in cases.iter().enumerate() {
        let p = write_toml(
            dir.path(),
            &format!("bad{i}.toml"),
            &SMALL.replacen(from, to, 1),
        );
        let (code, err) = fails(&[
            "train",
            &p,
            "--quiet",
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ]);
        assert_eq!(code, 2, "{err}");
        assert!(
            err.contains(&format!("`{field}`")),
            "error for {to} must name {field}: {err}"
        );
        assert!(
            err.contains("must be"),
            "error must say what is allowed: {err}"
        );
    }
}

#[test]
fn unknown_keys_and_variants_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_toml(
        dir.path(),
        "k.toml",
        &SMALL.replacen("hidden = 8", "hiden = 8", 1),
    );
    let (_, err) = fails(&["train", &p, "--quiet"]);
    assert!(
        err.contains("hiden") && err.contains("unknown field"),
        "{err}"
    );
    let p = write_toml(
        dir.path(),
        "r.toml",
        &SMALL.replacen("[train]", "[train]\nrouting = \"wrong\"", 1),
    );
    let (_, err) = fails(&["train", &p, "--quiet"]);
    assert!(
        err.contains("wrong") && err.contains("correct") && err.contains("paper"),
        "{err}"
    );
    let p = write_toml(
        dir.path(),
        "g.toml",
        &SMALL.replacen("\"waiting\"", "\"chess\"", 1),
    );
    let (_, err) = fails(&["train", &p, "--quiet"]);
    assert!(err.contains("chess") && err.contains("dlg"), "{err}");
    let ok = write_toml(dir.path(), "ok.toml", SMALL);
    let (code, err) = fails(&["train", &ok, "--quiet", "--routing", "sideways"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("'--routing") && err.contains("[possible values: correct, paper]"),
        "{err}"
    );
}

#[test]
fn unwritable_output_and_existing_run_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_toml(dir.path(), "ok.toml", SMALL);
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "not a directory").unwrap();
    let target = blocker.join("run");
    let (_, err) = fails(&["train", &p, "--quiet", "--out", target.to_str().unwrap()]);
    assert!(
        err.contains(blocker.to_str().unwrap()),
        "error must name the path: {err}"
    );

    let out = dir.path().join("run");
    succeeds(bin().args(["train", &p, "--quiet", "--out", out.to_str().unwrap()]));
    let before = std::fs::read(out.join("epochs.csv")).unwrap();
    let (code, err) = fails(&["train", &p, "--quiet", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("--force"), "{err}");
    assert_eq!(
        std::fs::read(out.join("epochs.csv")).unwrap(),
        before,
        "old run must be intact"
    );
}

#[test]
fn run_directory_has_every_file_and_is_byte_identical_across_threads() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_toml(dir.path(), "ok.toml", SMALL);
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.path().join(format!("run{threads}"));
        succeeds(bin().env("RAYON_NUM_THREADS", threads).args([
            "train",
            &p,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]));
        for f in [
            "config.toml",
            "epochs.csv",
            "grad_steps.csv",
            "probe_trials.csv",
            "checkpoints.csv",
            "run.json",
        ] {
            assert!(out.join(f).is_file(), "missing {f}");
        }
        let epochs = std::fs::read_to_string(out.join("epochs.csv")).unwrap();
        let header = epochs.lines().next().unwrap();
        for col in [
            "epoch",
            "train_success",
            "test_success",
            "td_loss",
            "grad_count",
            "grad_nonzero_frac",
            "grad_above_eps_frac",
            "grad_mean_abs_nonzero",
        ] {
            assert!(
                header.split(',').any(|c| c == col),
                "epochs.csv lacks {col}: {header}"
            );
        }
        assert_eq!(epochs.lines().count(), 13, "header + 12 epochs");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
        assert_eq!(json["seed"], 3);
        assert!(json["epochs_per_second"].as_f64().unwrap() > 0.0);
        // Where the time went: every part measured, and together the run's wall time (plus the
        // writing, which the wall time does not include).
        let part = |k: &str| json["seconds"][k].as_f64().unwrap_or(-1.0);
        for k in [
            "epochs",
            "tests",
            "probes",
            "evaluations",
            "writing",
            "other",
        ] {
            assert!(part(k) >= 0.0, "run.json's seconds.{k}: {json}");
        }
        assert!(part("epochs") > 0.0 && part("probes") > 0.0, "{json}");
        let wall = json["wall_seconds"].as_f64().unwrap();
        let parts: f64 = ["epochs", "tests", "probes", "evaluations", "other"]
            .iter()
            .map(|k| part(k))
            .sum();
        assert!(
            (parts - wall).abs() < 1e-6 * wall.max(1.0),
            "{parts} vs {wall}"
        );
        outputs.push((
            epochs,
            std::fs::read(out.join("probe_trials.csv")).unwrap(),
            std::fs::read(out.join("grad_steps.csv")).unwrap(),
        ));
    }
    assert!(
        outputs[0] == outputs[1],
        "outputs differ between 1 and 2 threads"
    );
}

#[test]
fn analyses_lists_every_named_analysis() {
    let out = succeeds(bin().arg("analyses"));
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["dlg", "no-limit", "memory", "waiting", "upper", "lower"] {
        assert!(
            text.lines().any(|l| l.starts_with(name)),
            "{name} missing: {text}"
        );
    }
    let help = bin().args(["train", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for flag in ["--seed", "--epochs", "--out", "--force", "--quiet"] {
        assert!(help.contains(flag), "train --help lacks {flag}");
    }
}

#[test]
fn hypothesis4_rejects_bad_input_before_training() {
    let (code, err) = fails(&["hypothesis4", "--routing", "sideways", "--quiet"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("'--routing") && err.contains("[possible values: correct, paper, both]"),
        "{err}"
    );
    let (code, err) = fails(&["hypothesis4", "--seeds", "0", "--quiet"]);
    assert_eq!(code, 2);
    assert!(err.contains("`--seeds`"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "x").unwrap();
    let out = blocker.join("report");
    let (_, err) = fails(&[
        "hypothesis4",
        "--quick",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        err.contains(blocker.to_str().unwrap()),
        "error must name the path: {err}"
    );
}

/// `bench` prints one table row per cell: the epoch's time, its FLOPs, the floors' times
/// for them (shape-matched and peak), and the ratios (a functional check; speed itself is
/// the bench's job).
#[test]
fn bench_prints_epoch_time_floor_and_their_ratio() {
    let out = succeeds(
        bin()
            .args([
                "bench",
                "--games",
                "waiting",
                "--kernels",
                "fused",
                "--epochs",
                "5",
            ])
            .args(["--hidden", "8,16"])
            .env("RAYON_NUM_THREADS", "1"),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| l.starts_with("| waiting"))
        .map(|l| l.split('|').map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    for (r, hidden) in rows.iter().zip(["8", "16"]) {
        // | game | kernels | rnn | hidden | batch | steps | ms | GFLOP | floor ms | ratio | ...
        assert_eq!(r[4], hidden);
        let num = |i: usize| -> f64 { r[i].parse().unwrap() };
        let (ms, gflop, floor, ratio) = (num(7), num(8), num(9), num(10));
        assert!(ms > 0.0 && gflop > 0.0 && floor > 0.0, "{r:?}");
        // The ratio of the unrounded times, within the table's rounding to 0.01.
        let (lo, hi) = (
            (ms - 0.005) / (floor + 0.005),
            (ms + 0.005) / (floor - 0.005),
        );
        assert!(ratio >= lo - 0.005 && ratio <= hi + 0.005, "{r:?}");
        // The peak floor: the same FLOPs at the microkernel's peak, well below the floor of
        // these tiny products (so the epoch's ratio to it is the larger), at a positive rate.
        let (peak_gflops, peak_floor, peak_ratio) = (num(11), num(12), num(13));
        assert!(peak_gflops > 0.0 && peak_floor <= floor, "{r:?}");
        assert!(peak_ratio > ratio, "{r:?}");
    }
}

#[test]
fn report_names_an_unknown_report_and_the_reports() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = fails(&["report", "swich", "--runs", dir.path().to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown report `swich`; the reports are: gradflow, hierarchy, hypothesis1, hypothesis2, hypothesis3, hypothesis4, sensitivity, switch"),
        "{err}"
    );
}

/// `--emit-jobs` counts in words that agree with their numbers (one run is in wave 2 here).
#[test]
fn emitted_jobs_are_counted_in_singular_and_plural() {
    let dir = tempfile::tempdir().unwrap();
    let out = succeeds(
        bin()
            .args(common::H4_ONE_SEED)
            .args(["--emit-jobs", "jobs.txt"])
            .current_dir(dir.path()),
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("wrote 2 commands to jobs.txt (0 runs already finished in"),
        "{said}"
    );
    assert!(
        said.contains("wrote 1 command to jobs.wave2.txt for the run that needs the results of the wave before (dlg-correct-seed1): its config is completed"),
        "{said}"
    );
}
