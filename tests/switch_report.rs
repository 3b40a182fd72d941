//! The `--quick` switch report, produced once: the figure decodes and is not blank, the CSVs
//! agree with the runs, the summary has a verdict, the headline statistics stay within the
//! tolerances of `fixtures/regression/switch-quick.json`, and the report rebuilt from the runs of
//! its emitted commands is the same.

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use dlg_analyze::experiments::runs::{Outcome, ReportOptions};
use dlg_analyze::experiments::switch::{run_switch, SwitchOptions};
use dlg_analyze::report::{column_f64, read_csv};

struct Quick {
    _dir: tempfile::TempDir,
    out: PathBuf,
    /// The runs directory beside the report.
    runs: PathBuf,
    summary: serde_json::Value,
}

fn quick() -> &'static Quick {
    static Q: OnceLock<Quick> = OnceLock::new();
    Q.get_or_init(|| {
        let dir = common::static_tempdir();
        let out = dir.path().join("switch");
        let mut report = ReportOptions::new(&out, true);
        report.jobs = 2;
        report.force = false;
        report.progress = dlg_analyze::progress::Progress::None;
        let opts = SwitchOptions {
            report,
            agents: vec![3, 4],
        };
        assert!(matches!(
            run_switch(&opts).expect("quick report runs"),
            Outcome::Report(_)
        ));
        let summary =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        Quick {
            _dir: dir,
            runs: opts.report.runs_dir(),
            out,
            summary,
        }
    })
}

#[test]
fn figure_decodes_and_is_not_blank() {
    let q = quick();
    let img = image::open(q.out.join("switch_normalised_reward.png"))
        .unwrap()
        .to_rgb8();
    assert!(
        img.width() >= 1200 && img.height() >= 500,
        "{}x{}",
        img.width(),
        img.height()
    );
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(non_white as f64 / (img.width() * img.height()) as f64 > 0.02);
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    assert!(index.contains("## Verdict") && index.contains("switch_normalised_reward.png"));
    for f in [
        "summary.json",
        "config.toml",
        "published_dial.csv",
        "seeds.csv",
    ] {
        assert!(q.out.join(f).exists(), "missing {f}");
    }
    // The runs are beside the report, not in it; the page says where and how to rebuild.
    assert!(!q.out.join("runs").exists());
    assert!(index.contains(&format!(
        "dlg-analyze report switch --runs {}",
        q.runs.display()
    )));
}

/// The plotted mean is the mean over seeds of the runs' own epochs.csv test column, and the
/// per-seed epoch reaching the level is the runs' first test at or above it.
#[test]
fn csvs_match_the_runs() {
    let q = quick();
    let level = q.summary["level"].as_f64().unwrap();
    let mean = read_csv(q.out.join("curve_mean.csv")).unwrap();
    let agents = column_f64(&mean, "agents").unwrap();
    let epoch = column_f64(&mean, "epoch").unwrap();
    let m = column_f64(&mean, "mean").unwrap();
    let seeds = read_csv(q.out.join("seeds.csv")).unwrap();
    let reach = column_f64(&seeds, "epoch_reaching_level").unwrap();
    let mut row = 0;
    for n in [3u64, 4] {
        let mut curves = Vec::new();
        for seed in [1, 2] {
            let df = read_csv(q.runs.join(format!("n{n}-seed{seed}/epochs.csv"))).unwrap();
            let e = column_f64(&df, "epoch").unwrap();
            let t = column_f64(&df, "test_success").unwrap();
            let pts: Vec<(f64, f64)> = e
                .iter()
                .zip(&t)
                .filter_map(|(e, t)| Some((e.unwrap(), (*t)?)))
                .collect();
            let first = pts.iter().find(|p| p.1 >= level).map(|p| p.0);
            assert_eq!(reach[row], first, "n {n} seed {seed}");
            row += 1;
            curves.push(pts);
        }
        for (i, (e, _)) in curves[0].iter().enumerate() {
            let want = (curves[0][i].1 + curves[1][i].1) / 2.0;
            let j = (0..mean.height())
                .find(|&j| agents[j] == Some(n as f64) && epoch[j] == Some(*e))
                .expect("plotted epoch");
            assert!((m[j].unwrap() - want).abs() < 1e-12, "n {n} epoch {e}");
        }
    }
}

#[test]
fn summary_has_headline_numbers_and_a_verdict() {
    let s = &quick().summary;
    assert_eq!(s["quick"], true);
    assert!(s["verdict"].as_array().unwrap().len() >= 3);
    let h = s["headline"].as_object().unwrap();
    for k in [
        "n3/final_mean",
        "n3/seeds_reaching",
        "n4/final_mean",
        "n4/no_comm_floor",
    ] {
        assert!(h.contains_key(k), "headline lacks {k}");
    }
    // summary.json and the CSVs depend on the runs only: no timings.
    let q = quick();
    for f in ["summary.json", "seeds.csv"] {
        let text = std::fs::read_to_string(q.out.join(f)).unwrap();
        assert!(!text.contains("seconds"), "timings in {f}");
    }
}

/// `fixtures/regression/switch-quick.json`: statistic -> {value, abs_tol}. Regenerate it with
/// `cargo run --release -- switch --quick --write-baseline fixtures/regression/switch-quick.json`.
#[test]
fn quick_statistics_stay_within_their_regression_tolerances() {
    common::assert_within_baseline(&quick().out, "fixtures/regression/switch-quick.json", 4);
}

/// The runs trained by the commands `--emit-jobs` writes (run by `xargs -P 2`), then
/// `dlg-analyze report switch`: the same CSVs and summary.json, byte for byte, as the report
/// the command built itself.
#[test]
fn report_from_emitted_jobs_is_byte_identical() {
    let r = common::rebuild_from_emitted_jobs("switch", &["--quick"], &quick().out);
    assert_eq!(r.waves, 1, "no run waits for another");
    for f in [
        "curve_mean.csv",
        "curves.csv",
        "published_dial.csv",
        "seeds.csv",
        "summary.json",
    ] {
        assert!(r.compared.iter().any(|c| c == f), "{f} not compared");
    }
}

/// Bad flags fail at once with exit code 2, naming the flag and the allowed values.
#[test]
fn switch_rejects_bad_input_before_training() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["--agents", "5"], "--agents"),
        (vec!["--seeds", "0"], "--seeds"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
            .arg("switch")
            .args(&args)
            .args(["--quiet", "--out"])
            .arg(dir.path().join("r"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(!dir.path().join("r").exists(), "nothing written");
}
