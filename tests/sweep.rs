//! The Hypothesis-1 sweep: `--emit-jobs` writes commands that the real binary runs into run
//! directories that `report hypothesis1` (`collect`) accepts, also for part of the grid;
//! resuming skips finished runs; a run directory made with another config is refused; the
//! `--quick` report's figures, tables and regression baseline, the same when rebuilt from the
//! emitted jobs.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use dlg_analyze::experiments::hypothesis1::{self as h1, CellStats, H1Config, H1Options};
use dlg_analyze::experiments::runs::{self, Outcome, ReportOptions, RunConfig};
use dlg_analyze::report::{column_f64, read_csv};
use dlg_analyze::Config;

fn opts(dir: &Path) -> H1Options {
    let mut report = ReportOptions::new(dir.join("report"), true);
    report.runs = Some(dir.join("runs"));
    report.jobs = 2;
    report.progress = dlg_analyze::progress::Progress::None;
    H1Options { report }
}

/// `--emit-jobs` into `file`: what it wrote (it must not train).
fn emit(o: &H1Options, file: PathBuf) -> runs::Emitted {
    let mut o = o.clone();
    o.report.emit_jobs = Some(file);
    match h1::run_hypothesis1(&o).unwrap() {
        Outcome::Emitted(e) => e,
        Outcome::Report(_) => panic!("--emit-jobs must not train"),
    }
}

/// `dlg-analyze report hypothesis1 --runs RUNS` (and `collect RUNS`).
fn collect(runs: &Path, out: &Path) -> dlg_analyze::Result<h1::Summary> {
    h1::report_from_runs(&runs::read_manifest(runs)?, runs, out, false)
}

/// The emitted lines of the runs of waiting 16x1 (both seeds).
fn is_waiting_16(line: &str) -> bool {
    line.contains("/plan/waiting-h16-l1-seed")
}

/// Run one emitted line through a shell, with the real binary first on PATH.
fn run_line(line: &str) -> std::process::Output {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_dlg-analyze"));
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    Command::new("sh")
        .arg("-c")
        .arg(line)
        .env("PATH", path)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap()
}

struct Emitted {
    dir: tempfile::TempDir,
    lines: Vec<String>,
    ran: Vec<String>,
}

/// Emit the quick sweep's jobs and run two of them (the two cheapest) through the binary.
fn emitted() -> &'static Emitted {
    static E: OnceLock<Emitted> = OnceLock::new();
    E.get_or_init(|| {
        let dir = common::static_tempdir();
        let e = emit(&opts(dir.path()), dir.path().join("jobs.txt"));
        assert_eq!((e.written, e.finished), (12, 0));
        let text = std::fs::read_to_string(dir.path().join("jobs.txt")).unwrap();
        let lines: Vec<String> = text.lines().map(str::to_string).collect();
        let ran: Vec<String> = lines.iter().filter(|l| is_waiting_16(l)).cloned().collect();
        assert_eq!(ran.len(), 2, "two seeds of waiting 16x1 in {lines:#?}");
        for l in &ran {
            let out = run_line(l);
            assert!(
                out.status.success(),
                "`{l}` failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Emitted { dir, lines, ran }
    })
}

#[test]
fn emitted_jobs_run_through_the_binary_and_collect_into_a_partial_report() {
    let e = emitted();
    let runs = e.dir.path().join("runs");
    // Every line trains one cell from the config written for it, into its run directory.
    let cfg = H1Config::load_default()
        .unwrap()
        .resolve(true, &[], None)
        .unwrap();
    for (line, cell) in e.lines.iter().zip(cfg.plan_cells()) {
        let name = cell.dir_name();
        let plan_file = runs.join("plan").join(format!("{name}.toml"));
        assert_eq!(
            line,
            &format!(
                "dlg-analyze train {} --out {}",
                plan_file.display(),
                runs.join(&name).display()
            )
        );
        let text = std::fs::read_to_string(&plan_file).unwrap();
        let written = Config::from_toml(&text, &name).unwrap();
        assert_eq!(written, cfg.cell_config(&cell).unwrap(), "{name}");
        assert!(written.probe.checkpoints.is_empty());
    }
    assert_eq!(e.lines.len(), 12);
    assert!(runs.join("sweep.toml").exists());
    assert!(runs.join("waiting-h16-l1-seed1/run.json").exists());
    let out = e.dir.path().join("collected");
    // The report checks each run's config.toml against the cell it should be: the binary's run
    // matches the library's cell config exactly.
    let s = collect(&runs, &out).unwrap();
    assert_eq!((s.runs_done, s.runs_expected), (2, 12));
    assert_eq!(s.runs_missing.len(), 10);
    assert!(s.runs_missing.contains(&"memory-h32-l1-seed2".to_string()));
    let cell = s
        .cells
        .iter()
        .find(|c| c.game == "waiting" && c.hidden == 16)
        .unwrap();
    assert_eq!(cell.seeds_done, 2);
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("This report is partial: 10 of 12 runs are missing."));
    assert!(index.contains("## Table 1"));
    // The per-run table is read back from the run directories the binary wrote.
    let runs_csv = read_csv(out.join("runs.csv")).unwrap();
    assert_eq!(runs_csv.height(), 2);
    let epochs = column_f64(
        &read_csv(runs.join("waiting-h16-l1-seed1/epochs.csv")).unwrap(),
        "epoch",
    )
    .unwrap();
    let run_len = column_f64(&runs_csv, "epochs_run").unwrap()[0].unwrap();
    assert_eq!(run_len as usize, epochs.len());
}

#[test]
fn re_emitting_skips_the_finished_runs() {
    let e = emitted();
    let d = tempfile::tempdir().unwrap();
    let again = emit(&opts(e.dir.path()), d.path().join("again.txt"));
    assert_eq!((again.written, again.finished), (10, 2));
    let again = std::fs::read_to_string(d.path().join("again.txt")).unwrap();
    for l in &e.ran {
        assert!(!again.contains(l.as_str()), "finished run re-emitted: {l}");
    }
    // An emitted line whose run has finished (a scheduler's retry) leaves it as it is and
    // says so, with success.
    let out = run_line(&e.ran[0]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("already finished"));
}

#[test]
fn a_run_directory_made_with_another_config_is_refused_by_name() {
    let e = emitted();
    let d = tempfile::tempdir().unwrap();
    let runs = d.path().join("runs");
    std::fs::create_dir_all(runs.join("waiting-h16-l1-seed1")).unwrap();
    std::fs::copy(
        e.dir.path().join("runs/sweep.toml"),
        runs.join("sweep.toml"),
    )
    .unwrap();
    for f in std::fs::read_dir(e.dir.path().join("runs/waiting-h16-l1-seed1")).unwrap() {
        let src = f.unwrap().path();
        let f = src.file_name().unwrap().to_str().unwrap().to_string();
        let mut text = std::fs::read_to_string(&src).unwrap();
        if f == "config.toml" {
            text = text.replace("hidden = 16", "hidden = 17");
        }
        std::fs::write(runs.join("waiting-h16-l1-seed1").join(&f), text).unwrap();
    }
    let err = collect(&runs, &d.path().join("r")).unwrap_err().to_string();
    assert!(err.contains("waiting-h16-l1-seed1"), "{err}");
    assert!(
        err.contains("model.hidden is 17 (the plan has 16)"),
        "{err}"
    );
    // A directory without run.json is no finished run: listed as damaged, not counted.
    let config = runs.join("waiting-h16-l1-seed1/config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, text.replace("hidden = 17", "hidden = 16")).unwrap();
    std::fs::remove_file(runs.join("waiting-h16-l1-seed1/run.json")).unwrap();
    let s = collect(&runs, &d.path().join("r")).unwrap();
    assert_eq!(s.runs_done, 0);
    assert_eq!(s.runs_damaged.len(), 1);
    assert_eq!(s.runs_damaged[0].run, "waiting-h16-l1-seed1");
    assert!(
        s.runs_damaged[0].reason.contains("run.json"),
        "{:?}",
        s.runs_damaged
    );
    // And a directory without a manifest is no runs directory.
    let err = collect(d.path(), &d.path().join("r"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("sweep.toml"), "{err}");
}

#[test]
fn set_overrides_apply_typed_values_and_name_bad_keys() {
    let (_, base) = dlg_analyze::analyses::load("waiting").unwrap();
    let sets = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let c = base
        .with_overrides(&sets(&[
            "model.hidden=64",
            "train.stop_at_success=0.95",
            "probe.checkpoints=[]",
            "model.rnn=gru",
        ]))
        .unwrap();
    assert_eq!(c.model.hidden, 64);
    assert_eq!(c.train.stop_at_success, Some(0.95));
    assert!(c.probe.checkpoints.is_empty());
    assert_eq!(c.model.rnn, dlg_analyze::model::RnnKind::Gru);
    assert_eq!(c.batch, base.batch);
    let err = |v: &[&str]| base.with_overrides(&sets(v)).unwrap_err().to_string();
    assert!(err(&["model.hiden=64"]).contains("hiden"));
    assert!(err(&["model.hidden"]).contains("KEY=VALUE"));
    assert!(err(&["model.hidden=0"]).contains("model.hidden"));
    assert!(err(&["model.rnn=rnn"]).contains("lstm"));
    assert!(base.with_overrides(&[]).unwrap() == base);
}

#[test]
fn the_plan_builds_every_cell_config_biggest_first_and_bad_settings_fail_by_name() {
    let cfg = H1Config::load_default().unwrap();
    assert_eq!(cfg.cells().len(), 3 * 4 * 2 * 3);
    let c = &cfg.cells()[5];
    let built: Config = cfg.cell_config(c).unwrap();
    assert_eq!(built.model.hidden, c.hidden);
    assert_eq!(built.model.layers, c.layers);
    assert_eq!(built.seed, c.seed);
    assert_eq!(built.train.stop_at_success, Some(cfg.success_level));
    assert!(built.probe.checkpoints.is_empty());
    // One planned run per cell, named after it, with its config; the biggest runs first.
    let plan = cfg.plan(false).unwrap();
    assert_eq!(plan.runs.len(), cfg.cells().len());
    let size = |r: &runs::PlannedRun| match &r.config {
        RunConfig::Flat(c) => c.model.hidden * c.model.hidden * c.model.layers * c.epochs,
        RunConfig::Hierarchy(_) => panic!("hypothesis1 runs are flat"),
    };
    assert!(plan.runs.windows(2).all(|w| size(&w[0]) >= size(&w[1])));
    for (r, cell) in plan.runs.iter().zip(cfg.plan_cells()) {
        assert_eq!(r.name, cell.dir_name());
        assert!(r.config == RunConfig::Flat(cfg.cell_config(&cell).unwrap()));
    }
    // `--set` applies to the settings, and a bad key is named.
    let set = |v: &[&str]| {
        let sets: Vec<String> = v.iter().map(|s| s.to_string()).collect();
        H1Config::load_default().unwrap().resolve(true, &sets, None)
    };
    assert_eq!(set(&["hidden=[8]"]).unwrap().cells().len(), 3 * 2);
    assert!(set(&["hiden=[8]"])
        .unwrap_err()
        .to_string()
        .contains("hiden"));
    // The emitted lines quote a runs directory with a space.
    let d = tempfile::tempdir().unwrap();
    let mut o = opts(d.path());
    o.report.runs = Some(d.path().join("r u"));
    emit(&o, d.path().join("jobs.txt"));
    let first = std::fs::read_to_string(d.path().join("jobs.txt")).unwrap();
    let first = first.lines().next().unwrap().to_string();
    let name = cfg.resolve(true, &[], None).unwrap().plan_cells()[0].dir_name();
    let runs_dir = d.path().join("r u");
    assert!(
        first.contains(&format!("'{}/plan/{name}.toml'", runs_dir.display()))
            && first.ends_with(&format!("--out '{}/{name}'", runs_dir.display())),
        "{first}"
    );
    let cfg = H1Config::load_default().unwrap();
    let bad = |edit: &dyn Fn(&mut H1Config)| {
        let mut b = cfg.clone();
        edit(&mut b);
        b.validate().unwrap_err().to_string()
    };
    assert!(bad(&|b| b.hidden.clear()).contains("hidden"));
    assert!(bad(&|b| b.seeds = 0).contains("seeds"));
    assert!(bad(&|b| b.games[0].analysis = "nope".into()).contains("unknown analysis"));
    assert!(bad(&|b| b.games[1].set = vec!["train.gama=1".into()]).contains("gama"));
    assert!(bad(&|b| b.success_level = 1.5).contains("success_level"));
}

fn stats(hidden: usize, layers: usize, epoch: Option<f64>, all: bool) -> CellStats {
    CellStats {
        game: "waiting".into(),
        rnn: "lstm".into(),
        hidden,
        layers,
        epochs_budget: 1000,
        seeds_expected: 3,
        seeds_done: 3,
        seeds_reached: if all { 3 } else { 2 },
        first_epochs: vec![],
        mean_epoch: epoch,
        std_epoch: Some(0.0),
        performance: Some(0.97),
        final_test_success: Some(0.97),
        final_test_success_spread: None,
        all_reached: all,
        mean_wall_seconds: None,
    }
}

#[test]
fn fastest_and_smallest_only_count_configurations_reaching_in_every_seed() {
    let cells = vec![
        stats(64, 1, Some(100.0), false), // fastest of all, but one seed never reached
        stats(64, 2, Some(900.0), true),
        stats(128, 1, Some(500.0), true),
        stats(512, 1, Some(300.0), true),
    ];
    let (f, s) = h1::ours("waiting", &cells);
    assert_eq!((f.unwrap().hidden, f.unwrap().layers), (512, 1));
    assert_eq!((s.unwrap().hidden, s.unwrap().layers), (64, 2));
    let none = vec![stats(64, 1, Some(100.0), false)];
    let (f, s) = h1::ours("waiting", &none);
    assert!(f.is_none() && s.is_none());
}

#[test]
fn the_paper_rows_are_those_of_table_1() {
    let rows = h1::paper_table1();
    assert_eq!(rows.len(), 6);
    let r = |g: &str, c: &str| rows.iter().find(|r| r.game == g && r.case == c).unwrap();
    let w = r("waiting", "smallest");
    assert_eq!((w.rnn_size, w.rnn_layers), (Some(64), Some(1)));
    assert_eq!(w.average_epoch, Some(6320.0));
    let m = r("memory", "fastest");
    assert_eq!((m.rnn_size, m.rnn_layers), (Some(512), Some(2)));
    assert_eq!(m.average_performance, Some(0.982));
}

struct Quick {
    dir: tempfile::TempDir,
    summary: serde_json::Value,
}

fn quick() -> &'static Quick {
    static Q: OnceLock<Quick> = OnceLock::new();
    Q.get_or_init(|| {
        let dir = common::static_tempdir();
        let o = opts(dir.path());
        assert!(matches!(
            h1::run_hypothesis1(&o).unwrap(),
            Outcome::Report(_)
        ));
        let summary = serde_json::from_str(
            &std::fs::read_to_string(o.report.out.join("summary.json")).unwrap(),
        )
        .unwrap();
        Quick { dir, summary }
    })
}

fn check_png(path: &Path) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(
        img.width() >= 800 && img.height() >= 500,
        "{}",
        path.display()
    );
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(
        non_white as f64 / (img.width() * img.height()) as f64 > 0.02,
        "{} looks blank",
        path.display()
    );
}

#[test]
fn quick_report_has_its_figures_tables_and_verdict() {
    let q = quick();
    let out = q.dir.path().join("report");
    for g in ["no-limit", "memory", "waiting"] {
        check_png(&out.join(format!("curves_{g}.png")));
        let df = read_csv(out.join(format!("curves_{g}.csv"))).unwrap();
        for c in [
            "hidden",
            "layers",
            "epoch",
            "mean_test_success",
            "std_test_success",
            "seeds",
        ] {
            assert!(df.column(c).is_ok(), "curves_{g}.csv lacks {c}");
        }
        assert!(df.height() > 0);
    }
    let t1 = read_csv(out.join("table1.csv")).unwrap();
    assert_eq!(t1.height(), 12, "2 ours + 2 paper rows per game");
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("## Verdict") && index.contains("curves_waiting.png"));
    let s = &q.summary;
    assert_eq!(s["runs_done"], 12);
    assert!(s["runs_missing"].as_array().unwrap().is_empty());
    assert!(s["verdict"].as_array().unwrap().len() >= 4);
    // The table's "ours" rows are the summary's configurations that reached in every seed.
    for row in s["table1"].as_array().unwrap() {
        if row["source"] == "ours" && !row["rnn_size"].is_null() {
            let cell = s["cells"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| {
                    c["game"] == row["game"]
                        && c["hidden"] == row["rnn_size"]
                        && c["layers"] == row["rnn_layers"]
                })
                .unwrap();
            assert_eq!(cell["all_reached"], true);
            assert_eq!(cell["mean_epoch"], row["average_epoch"]);
        }
    }
}

#[test]
fn running_the_sweep_again_trains_nothing() {
    let q = quick();
    let runs = q.dir.path().join("runs");
    let info = |p: &str| std::fs::read(runs.join(p).join("run.json")).unwrap();
    let before = info("waiting-h32-l1-seed2");
    let mut o = opts(q.dir.path());
    o.report.out = q.dir.path().join("report2");
    let t = std::time::Instant::now();
    h1::run_hypothesis1(&o).unwrap();
    // run.json holds the wall time, so a rerun would have rewritten it.
    assert_eq!(before, info("waiting-h32-l1-seed2"));
    assert!(t.elapsed().as_secs_f64() < 30.0);
    assert_eq!(
        std::fs::read(q.dir.path().join("report/table1.csv")).unwrap(),
        std::fs::read(q.dir.path().join("report2/table1.csv")).unwrap()
    );
}

/// The runs trained by the commands `--emit-jobs` writes (run by `xargs -P 2`), then
/// `dlg-analyze report hypothesis1`: the same CSVs and summary.json, byte for byte, as the
/// report the command built itself.
#[test]
fn hypothesis1_report_from_emitted_jobs_is_byte_identical() {
    let direct = quick().dir.path().join("report");
    let r = common::rebuild_from_emitted_jobs("hypothesis1", &["--quick"], &direct);
    assert_eq!(r.waves, 1, "no run waits for another");
    for f in [
        "configurations.csv",
        "curves_memory.csv",
        "curves_no-limit.csv",
        "curves_waiting.csv",
        "runs.csv",
        "summary.json",
        "table1.csv",
    ] {
        assert!(r.compared.iter().any(|c| c == f), "{f} not compared");
    }
}

/// `fixtures/regression/hypothesis1-quick.json`: statistic -> {value, abs_tol}. Regenerate it
/// with `cargo run --release -- hypothesis1 --quick --write-baseline fixtures/regression/hypothesis1-quick.json`.
#[test]
fn quick_statistics_stay_within_their_regression_tolerances() {
    common::assert_within_baseline(
        &quick().dir.path().join("report"),
        "fixtures/regression/hypothesis1-quick.json",
        12,
    );
}

#[test]
fn reaching_the_level_means_the_mean_of_the_last_tests_reaches_it() {
    let t = [
        (10, 1.0),
        (20, 0.0),
        (30, 1.0),
        (40, 1.0),
        (50, 0.9),
        (60, 1.0),
    ];
    assert_eq!(h1::first_reaching(&t, 0.95, 1), Some(10));
    // 3-test means: 0.667, 0.667, 0.967 (epoch 50), 0.967 (epoch 60).
    assert_eq!(h1::first_reaching(&t, 0.95, 3), Some(50));
    assert_eq!(h1::first_reaching(&t, 0.97, 3), None);
    assert_eq!(h1::first_reaching(&t[..2], 0.5, 3), None);
}

/// `train.stop_window = k`: the run stops `stop_patience` epochs after the first test at which
/// the mean of the last k tests reaches the level, and runs the full run's trajectory until then.
#[test]
fn the_stop_rule_can_average_several_tests() {
    let (_, mut cfg) = dlg_analyze::analyses::load("waiting").unwrap();
    cfg = cfg
        .with_overrides(
            &[
                "model.hidden=32",
                "model.dropout=0.0",
                "train.learning_rate=0.002",
                "probe.checkpoints=[]",
            ]
            .map(String::from),
        )
        .unwrap();
    cfg.epochs = 300;
    let full = dlg_analyze::run::train(&cfg, &mut |_| {}).unwrap();
    let tests: Vec<(usize, f64)> = full
        .epochs
        .iter()
        .filter_map(|e| e.test_success.map(|t| (e.stats.epoch, t)))
        .collect();
    // The best 3-test mean of the full run is reached by definition; stop there.
    let level = tests
        .windows(3)
        .map(|w| w.iter().map(|x| x.1).sum::<f64>() / 3.0)
        .fold(0.0, f64::max);
    let reach = h1::first_reaching(&tests, level, 3).unwrap();
    cfg.train.stop_at_success = Some(level);
    cfg.train.stop_window = 3;
    cfg.train.stop_patience = 20;
    let stopped = dlg_analyze::run::train(&cfg, &mut |_| {}).unwrap();
    assert_eq!(stopped.epochs.len(), (reach + 20).min(300));
    for (a, b) in stopped.epochs.iter().zip(&full.epochs) {
        assert_eq!(a.stats.td_loss.to_bits(), b.stats.td_loss.to_bits());
        assert_eq!(a.test_success, b.test_success);
    }
    // A single test at that level may come earlier; it must not stop a 3-test rule.
    let single = h1::first_reaching(&tests, level, 1).unwrap();
    assert!(single <= reach);
}
