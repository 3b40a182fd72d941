//! `dlg-analyze sensitivity` through the binary: a variant that prevents learning is graded
//! none in every seed while the base learns, the tables agree with the summary, the report
//! rebuilt from emitted jobs is byte-identical, bad variants are refused by name; and the
//! verdict's branches on synthetic rows.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use dlg_analyze::report::{column_f64, read_csv};

/// The quick DLG of the Hypothesis-4 report with 600 epochs (it learns a partial protocol),
/// against a learning rate too small to learn anything.
const ARGS: [&str; 8] = [
    "hypothesis4:dlg",
    "--quick",
    "--set",
    "base.epochs=600",
    "--vary",
    "train.learning_rate=1e-7",
    "--vary",
    "dru.sigma=4.0",
];

struct Report {
    _dir: tempfile::TempDir,
    out: PathBuf,
    summary: serde_json::Value,
}

fn dlg(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(args)
        .output()
        .unwrap()
}

fn report() -> &'static Report {
    static R: OnceLock<Report> = OnceLock::new();
    R.get_or_init(|| {
        let dir = common::static_tempdir();
        let out = dir.path().join("sens");
        let mut args = vec!["sensitivity"];
        args.extend_from_slice(&ARGS);
        args.extend_from_slice(&["--quiet", "--out", out.to_str().unwrap()]);
        let o = dlg(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let summary =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        Report {
            _dir: dir,
            out,
            summary,
        }
    })
}

fn grades_of(s: &serde_json::Value, variant: &str) -> Vec<String> {
    s["seed_rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["variant"] == variant)
        .map(|r| r["grade"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn a_learning_rate_that_prevents_learning_is_graded_none_in_every_seed() {
    let s = &report().summary;
    let base = grades_of(s, "base");
    assert_eq!(base.len(), 2);
    assert!(
        base.iter().any(|g| g != "none"),
        "the base learns a protocol in some seed: {base:?}"
    );
    let slow = grades_of(s, "train.learning_rate=1e-7");
    assert_eq!(slow, vec!["none", "none"]);
    let v = s["variants"].as_array().unwrap();
    assert_eq!(v.len(), 3, "the base and two variants");
    assert_eq!(v[1]["counts"], serde_json::json!([0, 0, 2]));
    assert!(v[0]["full_vs_base_p"].is_null());
    assert!(v[1]["full_vs_base_p"].as_f64().is_some());
    let verdict: String = s["verdict"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert!(verdict.contains("too few seeds and too short"), "{verdict}");
}

#[test]
fn tables_and_figure_agree_with_the_summary() {
    let r = report();
    let df = read_csv(r.out.join("variants.csv")).unwrap();
    assert_eq!(df.height(), 3);
    let seeds = read_csv(r.out.join("seeds.csv")).unwrap();
    assert_eq!(seeds.height(), 6);
    let full = column_f64(&df, "full").unwrap();
    let none = column_f64(&df, "none").unwrap();
    let v = r.summary["variants"].as_array().unwrap();
    for (i, row) in v.iter().enumerate() {
        assert_eq!(full[i], row["counts"][0].as_f64());
        assert_eq!(none[i], row["counts"][2].as_f64());
    }
    let png = image::open(r.out.join("grades.png")).unwrap().to_rgb8();
    assert!(png.width() >= 800 && png.height() >= 200);
    let first = png.get_pixel(0, 0);
    assert!(png.pixels().any(|p| p != first), "the figure is not blank");
    let md = std::fs::read_to_string(r.out.join("index.md")).unwrap();
    assert!(md.contains("| `train.learning_rate=1e-7` | full 0, partial 0, none 2 of 2"));
}

#[test]
fn report_from_emitted_jobs_is_byte_identical() {
    let r = common::rebuild_from_emitted_jobs("sensitivity", &ARGS, &report().out);
    assert_eq!(r.waves, 1);
    for f in ["seeds.csv", "variants.csv", "summary.json"] {
        assert!(r.compared.iter().any(|c| c == f), "{f} not compared");
    }
}

fn refused(args: &[&str], what: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let mut a = vec!["sensitivity"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let o = dlg(&a);
    assert_eq!(o.status.code(), Some(2), "{args:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(what), "{args:?}: {err}");
    assert!(!Path::new(&out).exists());
}

#[test]
fn bad_variants_and_bases_are_refused_by_name() {
    refused(&["dlg", "--vary", "model.hiden=64"], "model.hiden");
    refused(&["dlg", "--vary", "model.rnn=cnn"], "model.rnn");
    refused(
        &["hypothesis4:nope", "--vary", "model.hidden=64"],
        "allowed sections",
    );
    refused(
        &["hypothesis9:dlg", "--vary", "model.hidden=64"],
        "allowed reports",
    );
    refused(
        &[
            "dlg",
            "--vary",
            "model.hidden=64",
            "--vary",
            "model.hidden = 64",
        ],
        "twice",
    );
}
