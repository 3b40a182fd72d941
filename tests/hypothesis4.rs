//! The `--quick` Hypothesis-4 report, produced once: every PNG decodes and is not blank, the
//! CSVs have their columns and agree with the run directories they summarise (the paper-scope
//! statistic recomputed from a run's per-trial records, the protocol rule from the per-seed
//! evaluations), the summary has the floors and the verdict, and the headline statistics stay
//! within the tolerances of `fixtures/regression/hypothesis4-quick.json`.

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use dlg_analyze::experiments::hypothesis4::{run_hypothesis4, H4Options, RoutingChoice};
use dlg_analyze::experiments::runs::{Outcome, ReportOptions};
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
        let out = dir.path().join("h4");
        let mut report = ReportOptions::new(&out, true);
        report.jobs = 2;
        report.force = false;
        report.progress = dlg_analyze::progress::Progress::None;
        let opts = H4Options {
            report,
            epochs: None,
            routing: RoutingChoice::Both,
            settings: Default::default(),
        };
        assert!(matches!(
            run_hypothesis4(&opts).expect("quick report runs"),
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

fn check_png(path: &std::path::Path, min_w: u32, min_h: u32) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(
        img.width() >= min_w && img.height() >= min_h,
        "{}: {}x{}",
        path.display(),
        img.width(),
        img.height()
    );
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let frac = non_white as f64 / (img.width() * img.height()) as f64;
    assert!(
        frac > 0.02,
        "{} looks blank ({frac:.4} non-white)",
        path.display()
    );
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    colours.sort();
    colours.dedup();
    assert!(
        colours.len() > 20,
        "{} has only {} colours",
        path.display(),
        colours.len()
    );
}

#[test]
fn every_figure_decodes_and_is_not_blank() {
    let q = quick();
    for f in ["fig5_nonzero_fraction", "fig6_mean_nonzero_gradient"] {
        check_png(&q.out.join(format!("{f}.png")), 1200, 1000);
    }
    check_png(&q.out.join("learning_curves.png"), 1200, 500);
    check_png(&q.out.join("robustness.png"), 800, 400);
    // The quick waiting run may or may not reach 80 %: the index says which.
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    if q.out.join("fig4_message_scatter.png").exists() {
        check_png(&q.out.join("fig4_message_scatter.png"), 1200, 400);
        assert!(index.contains("fig4_message_scatter.png"));
    } else {
        assert!(index.contains("Figure 4 was not drawn"));
    }
    for f in [
        "fig5_nonzero_fraction.png",
        "fig6_mean_nonzero_gradient.png",
        "learning_curves.csv",
        "seeds.csv",
        "paper_scope.csv",
        "send_steps.csv",
        "summary.json",
        "config.toml",
    ] {
        assert!(q.out.join(f).exists(), "missing {f}");
    }
    assert!(index.contains("## Verdict"));
}

#[test]
fn figure_csvs_have_their_columns_and_match_the_runs() {
    let q = quick();
    for (f, centre, spread) in [
        ("fig5_nonzero_fraction", "mean", "std"),
        ("fig6_mean_nonzero_gradient", "geo_mean", "geo_std"),
    ] {
        let df = read_csv(q.out.join(format!("{f}.csv"))).unwrap();
        let names = common::column_names(&df);
        assert_eq!(names, ["series", "source", "epoch", centre, spread, "n"]);
        if f == "fig5_nonzero_fraction" {
            // Every point of a mean curve averages all seeds (a checkpoint of one seed only,
            // the DLG's probe at its Figure-4 epoch, is not drawn as the series mean).
            let source = df.column("source").unwrap().str().unwrap().clone();
            let n = column_f64(&df, "n").unwrap();
            for (i, n) in n.iter().enumerate() {
                if source.get(i) != Some("paper") {
                    assert_eq!(*n, Some(2.0), "row {i} of {f}.csv");
                }
            }
        }
        let series = df.column("series").unwrap().str().unwrap().clone();
        for s in [
            "dlg-correct",
            "dlg-paper",
            "waiting",
            "waiting-matched",
            "paper-dlg",
        ] {
            assert!(
                (0..series.len()).any(|i| series.get(i) == Some(s)),
                "{f} lacks series {s}"
            );
        }
    }
    // The checkpoint points of Figure 5 are the mean over seeds of the runs' checkpoints.csv.
    let fig = read_csv(q.out.join("fig5_nonzero_fraction.csv")).unwrap();
    let series = fig.column("series").unwrap().str().unwrap().clone();
    let source = fig.column("source").unwrap().str().unwrap().clone();
    let epoch = column_f64(&fig, "epoch").unwrap();
    let meanv = column_f64(&fig, "mean").unwrap();
    let plotted = (0..fig.height())
        .find(|&i| {
            series.get(i) == Some("dlg-paper")
                && source.get(i) == Some("pooled (checkpoint probe)")
                && epoch[i] == Some(100.0)
        })
        .map(|i| meanv[i].unwrap())
        .expect("dlg-paper checkpoint 100 plotted");
    let mut per_seed = Vec::new();
    for seed in [1, 2] {
        let ck = read_csv(q.runs.join(format!("dlg-paper-seed{seed}/checkpoints.csv"))).unwrap();
        let e = column_f64(&ck, "epoch").unwrap();
        let f = column_f64(&ck, "grad_nonzero_frac").unwrap();
        let i = e.iter().position(|&x| x == Some(100.0)).unwrap();
        per_seed.push(f[i].unwrap());
    }
    let expect = per_seed.iter().sum::<f64>() / per_seed.len() as f64;
    assert!(
        (plotted - expect).abs() < 1e-12,
        "plotted {plotted} vs runs {expect}"
    );
    let t2 = read_csv(q.out.join("table2_converged_messages.csv")).unwrap();
    for c in [
        "game",
        "seed",
        "lever",
        "code",
        "paper_code",
        "n_messages",
        "agreement_bit1",
        "seed_has_distinct_codes",
    ] {
        assert!(t2.column(c).is_ok(), "table2 lacks {c}");
    }
}

#[test]
fn summary_has_floors_headline_numbers_and_a_verdict() {
    let s = &quick().summary;
    assert_eq!(s["quick"], true);
    let v = s["verdict"].as_array().unwrap();
    assert!(v.len() >= 5, "verdict has {} paragraphs", v.len());
    let text: String = v.iter().map(|p| p.as_str().unwrap()).collect();
    for f in ["dlg", "waiting"] {
        let fl = &s["floors"][f];
        let (naive, floor) = (
            fl["naive"].as_f64().unwrap(),
            fl["no_comm"].as_f64().unwrap(),
        );
        assert!((naive - 0.375).abs() < 1e-12, "{f} naive {naive}");
        assert!(floor > naive && floor < 1.0, "{f} floor {floor}");
        assert!(
            text.contains(&dlg_analyze::report::sig(floor)),
            "verdict cites the {f} floor"
        );
    }
    assert!(text.contains("Magnitude at epoch 600, correct routing, both games with the GRU cell"));
    let h = s["headline"].as_object().unwrap();
    for k in [
        "dlg-correct/paper_nonzero_frac@100",
        "dlg-correct/paper_above_1pct_longterm_median@600",
        "dlg-paper/nonzero_frac@100",
        "waiting/nonzero_frac@100",
        "waiting-matched/paper_mean_abs_nonzero@600",
        "waiting/final_test_success",
        "dlg-correct/final_success",
        "dlg-correct/protocol_share",
    ] {
        assert!(h.contains_key(k), "headline lacks {k}");
    }
    let rows = s["seed_rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8);
    for r in rows {
        let g = r["grade"].as_str().unwrap();
        assert!(["full", "partial", "none"].contains(&g), "{r}");
        let l = &r["listening"];
        for k in [
            "shuffled_success",
            "constant_success",
            "flipped_success",
            "action_change_share",
        ] {
            let x = l[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
            assert!((0.0..=1.0).contains(&x), "{k} = {x}");
        }
        assert!(l["listening"].is_boolean());
    }
    assert!(
        text.contains("too short and too few seeds for a conclusion"),
        "{text}"
    );
}

/// Exact binomial P(X >= k) for X ~ Binomial(n, 1/2), summed term by term (independent of
/// the product's log-gamma version).
fn upper_tail_half(k: u64, n: u64) -> f64 {
    let mut term = 0.5f64.powi(n as i32); // C(n, 0) / 2^n
    let mut sum = 0.0;
    for j in 0..=n {
        if j >= k {
            sum += term;
        }
        term *= (n - j) as f64 / (j + 1) as f64;
    }
    sum
}

/// The grade of every seed in `seeds.csv` from the raw counts of its run directory's
/// `final.json` (wins, trials, the permutation p-value, the trials won and lost when the
/// messages are shuffled), with the Wilson bound and the sign test computed here.
#[test]
fn grades_follow_from_each_runs_raw_counts() {
    let q = quick();
    let df = read_csv(q.out.join("seeds.csv")).unwrap();
    let series = df.column("series").unwrap().str().unwrap().clone();
    let grade = df.column("grade").unwrap().str().unwrap().clone();
    let seed = column_f64(&df, "seed").unwrap();
    let floor = column_f64(&df, "no_comm_floor").unwrap();
    assert_eq!(df.height(), 8, "4 series x 2 seeds");
    let mut graded = std::collections::BTreeSet::new();
    for i in 0..df.height() {
        let run = q.runs.join(format!(
            "{}-seed{}/final.json",
            series.get(i).unwrap(),
            seed[i].unwrap()
        ));
        let f: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&run).unwrap()).unwrap();
        let (k, n) = (f["wins"].as_f64().unwrap(), f["trials"].as_f64().unwrap());
        assert!(n >= 3000.0);
        let (z, p) = (1.959_963_984_540_054f64, k / n);
        let wilson = (p + z * z / (2.0 * n)
            - z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt())
            / (1.0 + z * z / n);
        // Batch normalisation couples a batch's trials: the bound over batch means counts too.
        let b = f["batch_size"].as_f64().unwrap();
        let means: Vec<f64> = f["batch_wins"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_f64().unwrap() / b)
            .collect();
        assert_eq!(means.len() as f64 * b, n, "whole batches");
        let m = means.iter().sum::<f64>() / means.len() as f64;
        let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
        let t = dlg_analyze::report::t_quantile_975(means.len() - 1);
        let lo = wilson.min((m - t * (var / means.len() as f64).sqrt()).max(0.0));
        let informative = f["mi_p_value"].as_f64().unwrap() < 0.01;
        let sh = &f["listening"]["shuffled"];
        let (lost, gained) = (sh["lost"].as_u64().unwrap(), sh["gained"].as_u64().unwrap());
        let listening = lost > gained && upper_tail_half(lost, lost + gained) < 0.01;
        let want = if !listening {
            "none"
        } else if lo >= 0.95 {
            "full"
        } else if lo > floor[i].unwrap() && informative {
            "partial"
        } else {
            "none"
        };
        assert_eq!(grade.get(i), Some(want), "{}", run.display());
        graded.insert(want);
    }
    // The quick report's seeds are not all of one grade, so the rule is exercised both ways.
    assert!(graded.len() >= 2, "{graded:?}");
}

/// The learning curves are every seed's own: each row's grade is its seed's grade in
/// `seeds.csv`, and each point is the mean of the run's greedy tests in its window of
/// `epochs.csv` (no mean over seeds, which would hide a split into protocols and failures).
#[test]
fn learning_curves_are_per_seed_with_the_seeds_grades() {
    let q = quick();
    let seeds = read_csv(q.out.join("seeds.csv")).unwrap();
    let s_series = seeds.column("series").unwrap().str().unwrap().clone();
    let s_grade = seeds.column("grade").unwrap().str().unwrap().clone();
    let s_seed = column_f64(&seeds, "seed").unwrap();
    let grade_of: std::collections::BTreeMap<(String, u64), String> = (0..seeds.height())
        .map(|i| {
            (
                (
                    s_series.get(i).unwrap().to_string(),
                    s_seed[i].unwrap() as u64,
                ),
                s_grade.get(i).unwrap().to_string(),
            )
        })
        .collect();

    let df = read_csv(q.out.join("learning_curves.csv")).unwrap();
    let names = common::column_names(&df);
    assert_eq!(names, ["series", "seed", "grade", "epoch", "test_success"]);
    let series = df.column("series").unwrap().str().unwrap().clone();
    let grade = df.column("grade").unwrap().str().unwrap().clone();
    let seed = column_f64(&df, "seed").unwrap();
    let epoch = column_f64(&df, "epoch").unwrap();
    let success = column_f64(&df, "test_success").unwrap();
    let mut curves = std::collections::BTreeSet::new();
    let cfg: toml::Value =
        toml::from_str(&std::fs::read_to_string(q.out.join("config.toml")).unwrap()).unwrap();
    let window = 5 * cfg["window"].as_integer().unwrap() as usize;
    let mut checked = 0;
    for i in 0..df.height() {
        let key = (series.get(i).unwrap().to_string(), seed[i].unwrap() as u64);
        assert_eq!(grade.get(i), Some(grade_of[&key].as_str()), "{key:?}");
        curves.insert(key.clone());
        // The point is the mean of the tests in the window of epochs that ends at it.
        let run = q.runs.join(format!("{}-seed{}/epochs.csv", key.0, key.1));
        let e = read_csv(&run).unwrap();
        let ep = column_f64(&e, "epoch").unwrap();
        let t = column_f64(&e, "test_success").unwrap();
        let end = ep.iter().position(|x| *x == epoch[i]).unwrap();
        let start = (end / window) * window;
        let vals: Vec<f64> = t[start..=end].iter().flatten().copied().collect();
        if let Some(want) = (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64)
        {
            assert!(
                (success[i].unwrap() - want).abs() < 1e-12,
                "{key:?} {:?}",
                epoch[i]
            );
            checked += 1;
        }
    }
    assert_eq!(
        curves,
        grade_of.keys().cloned().collect(),
        "one curve per seed"
    );
    assert!(checked > 0);
}

/// The paper-scope statistic at the last epoch, recomputed from a run's per-trial records.
#[test]
fn paper_scope_rows_are_the_runs_step1_records() {
    let q = quick();
    let scope = read_csv(q.out.join("paper_scope.csv")).unwrap();
    let series = scope.column("series").unwrap().str().unwrap().clone();
    let dir = scope.column("direction").unwrap().str().unwrap().clone();
    let bit = scope.column("bit").unwrap().str().unwrap().clone();
    let seed = column_f64(&scope, "seed").unwrap();
    let epoch = column_f64(&scope, "epoch").unwrap();
    let nonzero = column_f64(&scope, "nonzero_frac").unwrap();
    let above = column_f64(&scope, "above_1e-6").unwrap();
    for run in ["dlg-correct", "dlg-paper", "waiting"] {
        let i = (0..scope.height())
            .find(|&i| {
                series.get(i) == Some(run)
                    && seed[i] == Some(1.0)
                    && epoch[i] == Some(600.0)
                    && dir.get(i) == Some("2->1")
                    && bit.get(i) == Some("both")
            })
            .unwrap_or_else(|| panic!("{run}: no paper-scope row at 600"));
        let recs = read_csv(q.runs.join(format!("{run}-seed1/probe_trials.csv"))).unwrap();
        let (e, st, snd, rcv) = (
            column_f64(&recs, "epoch").unwrap(),
            column_f64(&recs, "send_step").unwrap(),
            column_f64(&recs, "sender").unwrap(),
            column_f64(&recs, "receiver").unwrap(),
        );
        let g = column_f64(&recs, "gradient").unwrap();
        let sel: Vec<f64> = (0..recs.height())
            .filter(|&k| {
                e[k] == Some(600.0)
                    && st[k] == Some(1.0)
                    && snd[k] == Some(1.0)
                    && rcv[k] == Some(0.0)
            })
            .map(|k| g[k].unwrap().abs())
            .collect();
        assert!(!sel.is_empty(), "{run}: no step-1 records");
        let n = sel.len() as f64;
        let nz = sel.iter().filter(|&&x| x != 0.0).count() as f64 / n;
        let a6 = sel.iter().filter(|&&x| x > 1e-6).count() as f64 / n;
        assert!((nonzero[i].unwrap() - nz).abs() < 1e-12, "{run}: {nz}");
        assert!((above[i].unwrap() - a6).abs() < 1e-12, "{run}: {a6}");
    }
}

/// `fixtures/regression/hypothesis4-quick.json`: statistic -> {value, abs_tol}. Regenerate it
/// with `cargo run --release -- hypothesis4 --quick --write-baseline fixtures/regression/hypothesis4-quick.json`.
#[test]
fn quick_statistics_stay_within_their_regression_tolerances() {
    common::assert_within_baseline(
        &quick().out,
        "fixtures/regression/hypothesis4-quick.json",
        8,
    );
}

/// `--epochs` sets the DLG's budget: later checkpoints go, the last epoch is probed, and key
/// epochs that are no longer checkpoints of both games are dropped (none left is an error).
#[test]
fn epochs_override_keeps_the_plan_consistent() {
    use dlg_analyze::experiments::hypothesis4::H4Config;
    let opts = |epochs| {
        let mut report = ReportOptions::new("unused", false);
        report.seeds = Some(3);
        H4Options {
            report,
            epochs: Some(epochs),
            routing: RoutingChoice::Both,
            settings: Default::default(),
        }
    };
    let c = H4Config::load_default()
        .unwrap()
        .resolve(&opts(700))
        .unwrap();
    assert_eq!(c.dlg.epochs, 700);
    assert_eq!(c.dlg.probe.checkpoints.last(), Some(&700));
    assert!(c.dlg.probe.checkpoints.iter().all(|&e| e <= 700));
    assert_eq!(c.key_epochs, [100]);
    assert_eq!(c.seeds, 3);
    for bad in [0, 10] {
        let e = H4Config::load_default()
            .unwrap()
            .resolve(&opts(bad))
            .unwrap_err();
        assert!(e.to_string().contains("--epochs"), "{e}");
    }
}

/// The plan's runs trained by the commands `--emit-jobs` writes, then `dlg-analyze report`:
/// the same CSVs and summary.json, byte for byte, as the report the command built itself.
#[test]
fn report_from_emitted_jobs_is_byte_identical() {
    let r = common::rebuild_from_emitted_jobs("hypothesis4", &["--quick"], &quick().out);
    assert_eq!(
        r.waves, 2,
        "the correct-routing DLG runs wait for the long-term test"
    );
    assert!(r.compared.len() >= 8, "only {:?} compared", r.compared);
    assert!(r.compared.iter().any(|f| f == "summary.json"));
}

/// One `--emit-jobs` writes both waves: the long-term tests in jobs.txt, the correct-routing
/// DLG (which needs its long-term test's Figure-4 epoch) in jobs.wave2.txt as `train --planned`.
/// Run before wave 1, that command fails naming the missing run and writes nothing; run after
/// it (and once more, as a scheduler's retry), it trains the run; emitting again writes no
/// command; the report is the direct one, byte for byte.
#[test]
fn both_waves_emitted_at_once_give_the_direct_report() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let jobs = tmp.path().join("jobs.txt");
    let wave2 = tmp.path().join("jobs.wave2.txt");
    let mut emit: Vec<&str> = common::H4_ONE_SEED.to_vec();
    emit.extend(["--runs", common::s(&runs), "--emit-jobs", common::s(&jobs)]);
    let (code, said, err) = common::run_bin(&emit);
    assert_eq!(code, 0, "{err}");
    assert_eq!(common::wave_files(&jobs), [jobs.clone(), wave2.clone()]);
    let first = std::fs::read_to_string(&jobs).unwrap();
    assert_eq!(first.lines().count(), 2, "{first}");
    assert!(first.contains("/waiting-seed1") && first.contains("/waiting-matched-seed1"));
    assert_eq!(
        std::fs::read_to_string(&wave2).unwrap(),
        format!(
            "dlg-analyze train --planned {} dlg-correct-seed1\n",
            runs.display()
        )
    );
    for line in [
        "jid=$(sbatch --parsable --array=1-2 ",
        "sbatch --dependency=afterok:$jid --array=1-1 ",
        "or with GNU parallel: parallel < ",
    ] {
        assert!(said.contains(line), "`{line}` missing in:\n{said}");
    }

    let bash = |file: &std::path::Path| {
        std::process::Command::new("bash")
            .arg(file)
            .env("PATH", common::path_with_bin())
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap()
    };
    let before = common::tree(tmp.path());
    let early = bash(&wave2);
    let early_err = String::from_utf8_lossy(&early.stderr);
    assert_eq!(early.status.code(), Some(1), "{early_err}");
    assert!(
        early_err.contains(
            "run `dlg-correct-seed1` cannot start yet: it needs the finished run `waiting-seed1`"
        ),
        "{early_err}"
    );
    assert!(
        common::tree(tmp.path()) == before,
        "the refused command wrote"
    );

    common::run_jobs_file(&jobs);
    common::run_jobs_file(&wave2);
    let retry = bash(&wave2);
    assert!(retry.status.success(), "{retry:?}");
    assert!(String::from_utf8_lossy(&retry.stdout).contains("already finished"));
    let (code, again, err) = common::run_bin(&emit);
    assert_eq!(code, 0, "{err}");
    assert!(
        again.contains("wrote 0 commands to") && again.contains("every run is finished"),
        "{again}"
    );
    assert_eq!(std::fs::read_to_string(&wave2).unwrap(), "");

    let compared = common::h4_one_seed_rebuilt_matches_direct(&runs, tmp.path());
    assert!(compared.len() >= 8, "only {compared:?} compared");
}

/// `dlg-analyze report` names what is missing instead of building half a report.
#[test]
fn report_from_incomplete_runs_names_the_missing_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let bin = env!("CARGO_BIN_EXE_dlg-analyze");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let emitted = run(&[
        "hypothesis4",
        "--quick",
        "--runs",
        runs.to_str().unwrap(),
        "--emit-jobs",
        tmp.path().join("jobs.txt").to_str().unwrap(),
    ]);
    assert!(emitted.status.success());
    let out = run(&[
        "report",
        "hypothesis4",
        "--runs",
        runs.to_str().unwrap(),
        "--out",
        tmp.path().join("r").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("runs missing") && err.contains("dlg-correct-seed1"),
        "{err}"
    );
    assert!(!tmp.path().join("r").exists());
    let wrong = run(&["report", "switch", "--runs", runs.to_str().unwrap()]);
    assert_eq!(wrong.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("hypothesis4"));
}

/// `dlg-analyze check` fails, naming the statistic, on a report made with a deliberately
/// changed learning rate (one tenth of it for both games): the baseline can tell.
#[test]
fn check_fails_on_a_report_with_a_changed_learning_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("slow-lr");
    let bin = env!("CARGO_BIN_EXE_dlg-analyze");
    let made = std::process::Command::new(bin)
        .args(["hypothesis4", "--quick", "--quiet", "--jobs", "2", "--out"])
        .arg(&out)
        .args([
            "--set",
            "dlg.train.learning_rate=1e-4",
            "--set",
            "waiting.train.learning_rate=1e-4",
        ])
        .output()
        .unwrap();
    assert!(made.status.success(), "{made:?}");
    let baseline = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/regression/hypothesis4-quick.json");
    let checked = std::process::Command::new(bin)
        .arg("check")
        .arg(&baseline)
        .arg(&out)
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&checked.stdout);
    assert_eq!(checked.status.code(), Some(1), "{table}");
    // The learning outcome is what a slower learning rate moves first.
    let drifted: Vec<&str> = table
        .lines()
        .filter(|l| l.trim_end().ends_with("DRIFT"))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(
        drifted.iter().any(|s| s.ends_with("/final_success")),
        "no final success among the drifted rows {drifted:?}:\n{table}"
    );
    let said = String::from_utf8_lossy(&checked.stderr);
    assert!(drifted.iter().all(|s| said.contains(s)), "{said}");
}

/// `--settings paper` plans the paper's runs: the DLG of run_simpleplan_2-grad.sh with both
/// routings and both optimisers, the long-term test of run_waitingplan_2-grad.sh, 10 seeds;
/// its jobs are emitted into their own runs directory.
#[test]
fn paper_settings_plan_the_papers_runs() {
    use dlg_analyze::config::{Config, OptimizerKind, Routing};
    use dlg_analyze::experiments::hypothesis4::{H4Config, H4Settings};
    use dlg_analyze::game::GameKind;
    use dlg_analyze::model::RnnKind;
    let c = H4Config::load_builtin(H4Settings::Paper).unwrap();
    assert_eq!(c.report_name, "hypothesis4-paper");
    assert_eq!(c.seeds, 10);
    let d = &c.dlg;
    assert_eq!(
        (d.model.rnn, d.model.layers, d.model.hidden),
        (RnnKind::Gru, 1, 512)
    );
    assert_eq!((d.model.dropout, d.dru.sigma), (0.6, 3.0));
    assert_eq!((d.train.epsilon, d.train.learning_rate), (0.01, 5e-4));
    assert_eq!((d.epochs, d.batch), (4500, 32));
    assert_eq!(d.train.optimizer, OptimizerKind::SignSgd);
    assert_eq!(c.alt_optimizer, Some(OptimizerKind::Rmsprop));
    let w = &c.waiting;
    assert_eq!(
        (w.model.rnn, w.model.layers, w.model.hidden, w.batch),
        (RnnKind::Lstm, 2, 512, 10)
    );
    assert_eq!((w.model.dropout, w.model.comm_bits), (0.5, 3));
    let plan = c.plan(RoutingChoice::Both, false).unwrap();
    let dlg: Vec<_> = plan
        .runs
        .iter()
        .filter(|r| {
            !["robust-", "copies-", "inputs-"]
                .iter()
                .any(|p| r.name.starts_with(p))
        })
        .filter_map(|r| match &r.config {
            dlg_analyze::experiments::runs::RunConfig::Flat(cfg) if cfg.game == GameKind::Dlg => {
                Some((cfg.train.routing, cfg.train.optimizer))
            }
            _ => None,
        })
        .collect();
    assert_eq!(dlg.len(), 40, "2 routings x 2 optimisers x 10 seeds");
    for arm in [
        (Routing::Correct, OptimizerKind::SignSgd),
        (Routing::Paper, OptimizerKind::SignSgd),
        (Routing::Correct, OptimizerKind::Rmsprop),
        (Routing::Paper, OptimizerKind::Rmsprop),
    ] {
        assert_eq!(dlg.iter().filter(|a| **a == arm).count(), 10, "{arm:?}");
    }
    // The batch-copy comparison: 3 series x 3 seeds, to the last key epoch, probed both ways.
    let copies: Vec<&Config> = plan
        .runs
        .iter()
        .filter(|r| r.name.starts_with("copies-"))
        .map(|r| match &r.config {
            dlg_analyze::experiments::runs::RunConfig::Flat(cfg) => cfg,
            _ => panic!("flat"),
        })
        .collect();
    assert_eq!(copies.len(), 9);
    for cfg in &copies {
        assert_eq!(cfg.epochs, 1000);
        assert_eq!(cfg.probe.checkpoints, vec![100, 1000]);
        assert_eq!(cfg.probe.batch_copy_episodes, 1000);
        assert!(cfg.seed <= 3);
        if cfg.game == GameKind::Dlg {
            assert_eq!(cfg.train.routing, Routing::Paper);
            assert_eq!(cfg.train.optimizer, OptimizerKind::SignSgd);
        }
    }
    assert_eq!(copies.iter().filter(|c| !c.model.batch_norm).count(), 3);
    // The input-gradient runs: the correct-routing DLG and the long-term test, 3 seeds each,
    // to the last key epoch, recording the gradient at every input.
    let inputs: Vec<&Config> = plan
        .runs
        .iter()
        .filter(|r| r.name.starts_with("inputs-"))
        .map(|r| match &r.config {
            dlg_analyze::experiments::runs::RunConfig::Flat(cfg) => cfg,
            _ => panic!("flat"),
        })
        .collect();
    assert_eq!(inputs.len(), 6);
    for cfg in &inputs {
        assert!(cfg.probe.input_gradients);
        assert_eq!((cfg.epochs, cfg.seed <= 3), (1000, true));
        assert_eq!(cfg.probe.checkpoints, vec![100, 1000]);
        assert_eq!(cfg.train.routing, Routing::Correct);
    }
    assert_eq!(inputs.iter().filter(|c| c.game == GameKind::Dlg).count(), 3);
    // 20 long-term test runs (its own cell and the DLG's), 40 DLG runs, the batch-copy
    // comparison's 9, the input gradients' 6, and the robustness section's 7 variants of the
    // correct-routing DLG on its first 3 seeds (`robustness_seeds`).
    assert_eq!(c.robustness_seeds, Some(3));
    assert_eq!(plan.runs.len(), 60 + 9 + 6 + 7 * 3);
    let robust: Vec<u64> = plan
        .runs
        .iter()
        .filter(|r| r.name.starts_with("robust-"))
        .map(|r| match &r.config {
            dlg_analyze::experiments::runs::RunConfig::Flat(cfg) => cfg.seed,
            _ => panic!("flat"),
        })
        .collect();
    assert_eq!(robust.len(), 21);
    assert!(robust.iter().all(|&s| (1..=3).contains(&s)), "{robust:?}");

    let dir = tempfile::tempdir().unwrap();
    let jobs = dir.path().join("jobs.txt");
    let runs = dir.path().join("runs");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(["hypothesis4", "--settings", "paper", "--runs"])
        .arg(&runs)
        .arg("--emit-jobs")
        .arg(&jobs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&jobs).unwrap();
    // The correct-routing sign-SGD runs wait for their seed's long-term test (Figure 4's epoch).
    assert_eq!(text.lines().count(), 50 + 9 + 6 + 21, "{text}");
    assert!(text.contains("dlg-paper-alt-seed10"), "{text}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("dlg-analyze report hypothesis4 --runs"),
        "{stdout}"
    );
}
