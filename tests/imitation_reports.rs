//! The `--quick` Hypothesis-2 and Hypothesis-3 reports, each produced once: the PNGs decode and
//! are not blank, the CSVs have their columns and agree with the summary, the verdict names
//! every seed's solution, the headline statistics stay within the tolerances of
//! `fixtures/regression/hypothesis{2,3}-quick.json`, and the report rebuilt from the runs of its
//! emitted commands is the same.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use dlg_analyze::experiments::imitation::{run_imitation, Hypothesis, ImitationOptions};
use dlg_analyze::experiments::runs::{Outcome, ReportOptions};
use dlg_analyze::report::{column_f64, read_csv};

struct Quick {
    _dir: tempfile::TempDir,
    out: PathBuf,
    /// The runs directory beside the report.
    runs: PathBuf,
    summary: serde_json::Value,
}

fn produce(h: Hypothesis) -> Quick {
    let dir = common::static_tempdir();
    let out = dir.path().join(h.name());
    let mut report = ReportOptions::new(&out, true);
    report.jobs = 2;
    report.force = false;
    report.progress = dlg_analyze::progress::Progress::None;
    let opts = ImitationOptions { report };
    assert!(matches!(
        run_imitation(h, &opts).expect("quick report runs"),
        Outcome::Report(_)
    ));
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    Quick {
        _dir: dir,
        runs: opts.report.runs_dir(),
        out,
        summary,
    }
}

/// The name of seed 1's run in the runs directory.
fn seed1_run(h: Hypothesis) -> &'static str {
    match h {
        Hypothesis::Two => "rial-seed1",
        Hypothesis::Three => "dial-seed1",
    }
}

fn quick(h: Hypothesis) -> &'static Quick {
    static H2: OnceLock<Quick> = OnceLock::new();
    static H3: OnceLock<Quick> = OnceLock::new();
    match h {
        Hypothesis::Two => H2.get_or_init(|| produce(h)),
        Hypothesis::Three => H3.get_or_init(|| produce(h)),
    }
}

fn check_png(path: &Path) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let frac = non_white as f64 / (img.width() * img.height()) as f64;
    assert!(frac > 0.02, "{} looks blank ({frac:.4})", path.display());
}

fn check_report(h: Hypothesis) {
    let q = quick(h);
    for f in ["learning_curve.png", "messages.png"] {
        check_png(&q.out.join(f));
    }
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    assert!(index.contains("![learning curve](learning_curve.png)"));
    assert!(index.contains("## Differences from the paper"));
    let seeds = read_csv(q.out.join("seeds.csv")).unwrap();
    let success = column_f64(&seeds, "final_success").unwrap();
    let per_seed = q.summary["per_seed"].as_array().unwrap();
    assert_eq!(success.len(), per_seed.len());
    for (s, p) in success.iter().zip(per_seed) {
        assert_eq!(s.unwrap(), p["final_success"].as_f64().unwrap());
        let name = p["solution"].as_str().unwrap();
        assert!(index.contains(name), "{name} not in index.md");
        // Every seed is graded from its final evaluation's listening measures.
        let g = p["grade"].as_str().unwrap();
        assert!(["full", "partial", "none"].contains(&g), "{p}");
        assert!(p["listening"].is_boolean(), "{p}");
    }
    let verdict: String = q.summary["verdict"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        verdict.contains("Grades of the final evaluations"),
        "{verdict}"
    );
    // The curves are seed by seed, each row with its seed's grade: no mean over seeds.
    let curves = read_csv(q.out.join("curves.csv")).unwrap();
    let names = common::column_names(&curves);
    assert_eq!(names, ["series", "seed", "grade", "epoch", "value"]);
    let c_series = curves.column("series").unwrap().str().unwrap().clone();
    let c_grade = curves.column("grade").unwrap().str().unwrap().clone();
    let c_seed = column_f64(&curves, "seed").unwrap();
    let seed_col = column_f64(&seeds, "seed").unwrap();
    for (i, p) in per_seed.iter().enumerate() {
        let seed = seed_col[i].unwrap();
        for series in ["test_success", "eval_success", "mi_bits"] {
            let rows: Vec<usize> = (0..curves.height())
                .filter(|&j| c_seed[j] == Some(seed) && c_series.get(j) == Some(series))
                .collect();
            assert!(!rows.is_empty(), "no {series} curve for seed {seed}");
            for j in rows {
                assert_eq!(c_grade.get(j), p["grade"].as_str(), "seed {seed}");
            }
        }
    }
    let info = read_csv(q.out.join("message_info.csv")).unwrap();
    let mi = column_f64(&info, "mi_bits_mean").unwrap();
    let h_lever = q.summary["lever_entropy_bits"].as_f64().unwrap();
    assert!(mi
        .iter()
        .all(|m| (0.0..=h_lever + 1e-9).contains(&m.unwrap())));
    // The runs are beside the report, not in it; the page says where and how to rebuild.
    assert!(!q.out.join("runs").exists());
    assert!(q.runs.join(seed1_run(h)).join("epochs.csv").exists());
    assert!(q.runs.join(seed1_run(h)).join("message_info.csv").exists());
    assert!(index.contains(&format!(
        "dlg-analyze report {} --runs {}",
        h.name(),
        q.runs.display()
    )));
    // summary.json depends on the runs only: no timings.
    let text = std::fs::read_to_string(q.out.join("summary.json")).unwrap();
    assert!(!text.contains("seconds"), "timings in summary.json");
    assert!(!q.summary["verdict"].as_array().unwrap().is_empty());
    // The baselines are computed, not written in: the DLG's levers give 0.375, the expert 1.
    assert_eq!(q.summary["naive_baseline"].as_f64().unwrap(), 0.375);
    assert_eq!(q.summary["oracle"].as_f64().unwrap(), 1.0);
    assert!((h_lever - 1.5).abs() < 1e-12);
}

fn check_regression(h: Hypothesis) {
    common::assert_within_baseline(
        &quick(h).out,
        &format!("fixtures/regression/{}-quick.json", h.name()),
        2,
    );
}

#[test]
fn hypothesis2_quick_report_is_complete() {
    check_report(Hypothesis::Two);
}

#[test]
fn hypothesis2_quick_report_matches_its_regression_baseline() {
    check_regression(Hypothesis::Two);
}

#[test]
fn hypothesis3_quick_report_is_complete() {
    check_report(Hypothesis::Three);
}

#[test]
fn hypothesis3_quick_report_matches_its_regression_baseline() {
    check_regression(Hypothesis::Three);
}

/// The runs trained by the commands `--emit-jobs` writes (run by `xargs -P 2`), then
/// `dlg-analyze report`: the same CSVs and summary.json, byte for byte, as the report the
/// command built itself.
fn check_rebuilt(h: Hypothesis) {
    let r = common::rebuild_from_emitted_jobs(h.name(), &["--quick"], &quick(h).out);
    assert_eq!(r.waves, 1, "no run waits for another");
    for f in [
        "curves.csv",
        "final_messages.csv",
        "message_info.csv",
        "seeds.csv",
        "summary.json",
    ] {
        assert!(r.compared.iter().any(|c| c == f), "{f} not compared");
    }
}

#[test]
fn hypothesis2_report_from_emitted_jobs_is_byte_identical() {
    check_rebuilt(Hypothesis::Two);
}

#[test]
fn hypothesis3_report_from_emitted_jobs_is_byte_identical() {
    check_rebuilt(Hypothesis::Three);
}
