//! The `--quick` gradient-flow report, produced once: its files, figures and tables, the
//! check of the per-lag split, the verdict, and the headline statistics within the
//! tolerances of `fixtures/regression/gradflow-quick.json`.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use dlg_analyze::experiments::gradflow::{run_gradflow, GradflowOptions};
use dlg_analyze::experiments::runs::{Outcome, ReportOptions};
use dlg_analyze::report::{column_f64, read_csv};

struct Quick {
    _dir: tempfile::TempDir,
    out: PathBuf,
    summary: serde_json::Value,
}

fn quick() -> &'static Quick {
    static Q: OnceLock<Quick> = OnceLock::new();
    Q.get_or_init(|| {
        let dir = common::static_tempdir();
        let out = dir.path().join("gradflow");
        let mut report = ReportOptions::new(&out, true);
        report.jobs = 2;
        report.force = false;
        report.progress = dlg_analyze::progress::Progress::None;
        let opts = GradflowOptions { report };
        assert!(matches!(
            run_gradflow(&opts).expect("quick report runs"),
            Outcome::Report(_)
        ));
        let summary =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        Quick {
            _dir: dir,
            out,
            summary,
        }
    })
}

#[test]
fn quick_report_has_its_figures_and_tables() {
    let q = quick();
    for f in [
        "gradient_by_lag",
        "jacobian_norm",
        "td_error_by_step",
        "gates",
        "lag_sweep",
    ] {
        let img = image::open(q.out.join(format!("{f}.png")))
            .unwrap_or_else(|e| panic!("{f}.png: {e}"))
            .to_rgb8();
        let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(
            non_white as f64 / (img.width() * img.height()) as f64 > 0.01,
            "{f}.png is blank"
        );
    }
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    assert!(index.contains("## Verdict") && index.contains("gradient_by_lag.png"));
    // Each (game, seed, epoch)'s lag shares add up to 1, and some gradient reaches lag >= 1.
    let lag = read_csv(q.out.join("gradient_by_lag.csv")).unwrap();
    let share = column_f64(&lag, "share").unwrap();
    let lags = column_f64(&lag, "lag").unwrap();
    let epochs = column_f64(&lag, "epoch").unwrap();
    let seeds = column_f64(&lag, "seed").unwrap();
    // The game column (text) straight from the file: the first field of each row.
    let games: Vec<String> = std::fs::read_to_string(q.out.join("gradient_by_lag.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    assert_eq!(games.len(), share.len());
    let mut sums: BTreeMap<(String, i64, i64), f64> = BTreeMap::new();
    for i in 0..share.len() {
        *sums
            .entry((
                games[i].clone(),
                seeds[i].unwrap() as i64,
                epochs[i].unwrap() as i64,
            ))
            .or_default() += share[i].unwrap();
    }
    // (Shares are normalised when written, so their sums are no test; their coverage is.)
    assert!(sums.len() >= 2 * 3 * 3, "every game, seed and checkpoint");
    assert!(lags.iter().any(|l| l.unwrap() >= 1.0));
    let jac = read_csv(q.out.join("jacobian_norm.csv")).unwrap();
    assert!(column_f64(&jac, "jacobian_norm")
        .unwrap()
        .iter()
        .all(|x| x.is_some_and(|v| v.is_finite() && v >= 0.0)));
}

/// The cells' gates: the DLG's GRU update gate, the long-term test's LSTM input and forget
/// gates (with extra tiles too), the matched long-term test's GRU update gate; values and
/// shares in [0, 1].
#[test]
fn quick_report_has_the_gates_of_each_cell() {
    let q = quick();
    let text = std::fs::read_to_string(q.out.join("gates.csv")).unwrap();
    let mut seen = std::collections::BTreeSet::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        seen.insert((f[0].to_string(), f[3].to_string()));
        for x in &f[4..7] {
            let v: f64 = x.parse().unwrap();
            assert!((0.0..=1.0).contains(&v), "{line}");
        }
    }
    let want: std::collections::BTreeSet<(String, String)> = [
        ("dlg", "gru_update"),
        ("dlg-matched", "lstm_forget"),
        ("dlg-matched", "lstm_input"),
        ("waiting", "lstm_forget"),
        ("waiting", "lstm_input"),
        ("waiting-lag2", "lstm_forget"),
        ("waiting-lag2", "lstm_input"),
        ("waiting-matched", "gru_update"),
        ("waiting-matched-lag2", "gru_update"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(seen, want);
}

#[test]
fn quick_report_split_adds_up_and_has_a_verdict() {
    let q = quick();
    let gap = q.summary["headline"]["max_sum_gap"].as_f64().unwrap();
    assert!(
        gap < 1e-4,
        "per-lag contributions vs total gradient: gap {gap}"
    );
    // One value per seed and statistic (the sweep's k = 0 point is not counted again).
    for (k, v) in q.summary["per_seed"].as_object().unwrap() {
        assert_eq!(v.as_array().unwrap().len(), 3, "{k}");
    }
    let verdict = q.summary["verdict"].as_array().unwrap();
    assert!(verdict.len() >= 2);
    let last = verdict.last().unwrap().as_str().unwrap();
    assert!(last.starts_with("Verdict:"), "{last}");
    for k in [
        "mean_abs_gradient",
        "mean_abs_td_error",
        "jacobian_norm",
        "lag",
    ] {
        assert!(q.summary["ratios"][k].as_f64().is_some(), "ratio {k}");
    }
}

/// The lag sweep of `--quick` (k = 0, 2): k = 0 is the `waiting` runs themselves, k = 2 runs
/// of its own whose gradient reaches lags the unshifted game cannot have; the table agrees
/// with the per-run totals, and the fit has a slope with an interval over the 3 seeds.
#[test]
fn quick_report_has_the_lag_sweep() {
    let q = quick();
    let runs = PathBuf::from(format!("{}-runs", q.out.display()));
    for s in 1..=3 {
        assert!(runs.join(format!("waiting-lag2-seed{s}")).is_dir());
        assert!(runs.join(format!("waiting-matched-seed{s}")).is_dir());
        assert!(!runs.join(format!("waiting-lag0-seed{s}")).exists());
    }
    let cfg = std::fs::read_to_string(runs.join("waiting-lag2-seed1/config.toml")).unwrap();
    assert!(cfg.contains("extra_tiles = 2"), "{cfg}");
    let matched = std::fs::read_to_string(runs.join("waiting-matched-seed1/config.toml")).unwrap();
    assert!(matched.contains("rnn = \"gru\""), "{matched}");

    let sweep = read_csv(q.out.join("lag_sweep.csv")).unwrap();
    let col = |c: &str| -> Vec<f64> {
        column_f64(&sweep, c)
            .unwrap()
            .into_iter()
            .map(|x| x.unwrap())
            .collect()
    };
    // The long-term test's own cell (LSTM), then the DLG's (GRU).
    assert_eq!(col("extra_tiles"), vec![0.0, 2.0, 0.0, 2.0]);
    let sweep_text = std::fs::read_to_string(q.out.join("lag_sweep.csv")).unwrap();
    let header: Vec<&str> = sweep_text.lines().next().unwrap().split(',').collect();
    let at = header.iter().position(|h| *h == "cell").unwrap();
    let cells: Vec<&str> = sweep_text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(at).unwrap())
        .collect();
    assert_eq!(cells, ["LSTM", "LSTM", "GRU", "GRU"]);
    // E[max(L)] - 2 + k for levers (2, 2, 3, 4).
    assert_eq!(col("reward_lag"), vec![1.1875, 3.1875, 1.1875, 3.1875]);
    assert_eq!(col("seeds"), vec![3.0; 4]);
    for c in [
        "reward_step_share_mean",
        "final_test_success_mean",
        "protocol_share",
    ] {
        assert!(col(c).iter().all(|v| (0.0..=1.0).contains(v)), "{c}");
    }
    // The k = 0 point is the mean over the `waiting` runs' totals at the key epoch.
    let text = std::fs::read_to_string(q.out.join("totals.csv")).unwrap();
    let waiting: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[0] == "waiting" && f[2] == "400")
        .map(|f| f[3].parse().unwrap())
        .collect();
    assert_eq!(waiting.len(), 3);
    let m = waiting.iter().sum::<f64>() / 3.0;
    let got = col("mean_abs_gradient_mean")[0];
    assert!((got - m).abs() <= 1e-12 * m, "{got} vs {m}");
    // Only the shifted game's messages see TD errors 3 or more steps after delivery.
    let lags = std::fs::read_to_string(q.out.join("gradient_by_lag.csv")).unwrap();
    let max_lag = |game: &str| {
        lags.lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[0] == game)
            .map(|f| f[3].parse::<u64>().unwrap())
            .max()
            .unwrap()
    };
    assert!(max_lag("waiting") <= 2);
    assert!(max_lag("waiting-lag2") >= 3);

    assert_eq!(q.summary["lag_fit_matched"]["cell"].as_str(), Some("GRU"));
    assert_eq!(q.summary["lag_fit_matched"]["seeds"].as_u64(), Some(3));
    for s in 1..=3 {
        assert!(runs.join(format!("waiting-matched-lag2-seed{s}")).is_dir());
        let dlg =
            std::fs::read_to_string(runs.join(format!("dlg-matched-seed{s}/config.toml"))).unwrap();
        assert!(
            dlg.contains("rnn = \"lstm\"") && dlg.contains("game = \"dlg\""),
            "{dlg}"
        );
    }
    let fit = &q.summary["lag_fit"];
    assert_eq!(fit["cell"].as_str(), Some("LSTM"));
    assert_eq!(fit["seeds"].as_u64(), Some(3));
    let slope = fit["slope"].as_f64().unwrap();
    let ci = fit["ci"].as_array().unwrap();
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    // The t interval of 3 seeds: t(0.975, 2) = 4.3027 standard errors each side.
    let sd = fit["slope_std"].as_f64().unwrap();
    let half = 4.302_652_7 * sd / 3f64.sqrt();
    assert!((hi - slope - half).abs() < 1e-6 && (slope - lo - half).abs() < 1e-6);
    let ratios = &q.summary["ratios"];
    assert_eq!(
        ratios["lag_sweep/reward_lag_difference"].as_f64(),
        Some(1.0)
    );
    for k in [
        "matched/mean_abs_gradient",
        "matched/mean_abs_gradient_ci_lo",
        "matched/jacobian_norm",
        "lag_sweep/predicted_lag_factor",
        "cell_x_game/game_with_dlg_cell",
        "cell_x_game/game_with_waiting_cell_ci_hi",
        "cell_x_game/cell_in_dlg",
        "cell_x_game/cell_in_waiting_ci_lo",
    ] {
        assert!(ratios[k].as_f64().is_some(), "ratio {k}");
    }
    let verdict: Vec<&str> = q.summary["verdict"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        verdict.iter().any(|v| v.starts_with("Lag sweep")),
        "{verdict:?}"
    );
    assert!(verdict
        .iter()
        .any(|v| v.starts_with("With the DLG's GRU in both games")));
    assert!(
        verdict.last().unwrap().contains("The lag sweep"),
        "{verdict:?}"
    );
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    assert!(index.contains("lag_sweep.png") && index.contains("| pair |"));
}

#[test]
fn quick_report_stays_within_its_regression_baseline() {
    let q = quick();
    common::assert_within_baseline(&q.out, "fixtures/regression/gradflow-quick.json", 10);
}

/// The runs trained by the commands of `--emit-jobs` (run by `xargs -P 2`), then
/// `dlg-analyze report gradflow`: the same CSVs and summary.json as the direct report.
#[test]
fn report_from_emitted_jobs_is_byte_identical() {
    let r = common::rebuild_from_emitted_jobs("gradflow", &["--quick"], &quick().out);
    assert_eq!(r.waves, 1);
    assert!(r.compared.iter().any(|f| f == "summary.json"));
    assert!(r.compared.len() >= 4, "only {:?} compared", r.compared);
}
