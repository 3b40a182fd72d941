//! The report's numbers: each seed's outcome, the mean curve over seeds, the published
//! points, the headline statistics and the computed verdict, and the CSV tables.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::{SwitchRuns, PUBLISHED};
use crate::experiments::scaffold::{final_mean, first_reaching, test_points};
use crate::game::switch::no_comm_floor;
use crate::learn::stop::RunSeconds;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{mean, mean_std_by_index, std, Table};
use crate::run::RunResult;

/// One seed's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct SeedOutcome {
    pub seed: u64,
    pub epochs: usize,
    /// First epoch whose greedy test batch reached the level (None: never within the budget).
    pub epoch_reaching: Option<usize>,
    /// Mean of the last `final_tests` tests.
    pub final_mean: f64,
    /// The run's own wall time (index.md only: summary.json depends on the runs only).
    #[serde(skip)]
    pub wall_seconds: f64,
}

/// A seed's outcome from its greedy test points (epoch, normalised reward).
fn outcome(r: &RunResult, level: f64, final_tests: usize) -> SeedOutcome {
    let tests = test_points(r);
    SeedOutcome {
        seed: r.config.seed,
        epochs: r.epochs.len(),
        epoch_reaching: first_reaching(&tests, level),
        final_mean: final_mean(&tests, final_tests).unwrap_or(f64::NAN),
        wall_seconds: r.wall_seconds,
    }
}

/// Each test point with the mean of the last `w` tests up to it (None before the `w`-th
/// test, where there are fewer): the statistic of the DIAL paper's stop rule and of the
/// report's final score.
pub fn rolling_mean(tests: &[(usize, f64)], w: usize) -> Vec<(usize, Option<f64>)> {
    let w = w.max(1);
    (0..tests.len())
        .map(|i| {
            let mean = (i + 1 >= w).then(|| {
                let xs = &tests[i + 1 - w..=i];
                xs.iter().map(|x| x.1).sum::<f64>() / w as f64
            });
            (tests[i].0, mean)
        })
        .collect()
}

/// Mean and std over seeds of the test curves (runs share their test epochs).
pub struct MeanCurve {
    pub epochs: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

pub fn mean_curve(runs: &[RunResult]) -> MeanCurve {
    let curves: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| test_points(r).iter().map(|x| x.1).collect())
        .collect();
    let longest = runs
        .iter()
        .map(test_points)
        .max_by_key(Vec::len)
        .unwrap_or_default();
    let (mean, std) = mean_std_by_index(&curves);
    MeanCurve {
        epochs: longest.iter().map(|x| x.0 as f64).collect(),
        mean,
        std,
    }
}

/// One row of the published curve fixture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PublishedPoint {
    pub method: String,
    pub kind: String,
    pub epoch: f64,
    pub normalised_reward: f64,
}

/// The published n = 3 points (`fixtures/dial/switch3_published.csv`).
pub fn published_points() -> Vec<PublishedPoint> {
    PUBLISHED
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            PublishedPoint {
                method: f[0].to_string(),
                kind: f[1].to_string(),
                epoch: f[2].parse().expect("fixture epoch"),
                normalised_reward: f[3].parse().expect("fixture value"),
            }
        })
        .collect()
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct SwitchSummary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    /// The runs' own wall time, summed (not in summary.json, which depends on the runs only).
    #[serde(skip)]
    pub run_seconds: RunSeconds,
    pub level: f64,
    /// "n3/statistic" -> value (flat and sorted: easy to diff and to regress).
    pub headline: BTreeMap<String, f64>,
    /// The regression baseline's statistics: the final normalised reward and the exact
    /// no-communication floors (seed counts and epochs are too coarse for two quick seeds)
    /// (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    /// n -> epochs of each run (the budget).
    pub budget: BTreeMap<String, usize>,
    pub per_seed: BTreeMap<String, Vec<SeedOutcome>>,
    pub verdict: Vec<String>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    })
}

fn published_epoch(level: f64) -> Option<f64> {
    published_points()
        .into_iter()
        .find(|p| p.method == "dial" && p.kind == "level_reached" && p.normalised_reward == level)
        .map(|p| p.epoch)
}

/// Compute the summary and the verdict from the runs.
pub fn summarise(h: &SwitchRuns) -> SwitchSummary {
    let s = &h.cfg.report;
    let level = s.level;
    let mut headline = BTreeMap::new();
    let mut spread = HeadlineSpread::new("switch", h.quick, &h.cfg.seeds());
    let mut per_seed = BTreeMap::new();
    let mut budget = BTreeMap::new();
    let mut verdict = Vec::new();
    for (&n, runs) in &h.runs {
        let key = format!("n{n}");
        let cfg = h.cfg.config(n);
        let outcomes: Vec<SeedOutcome> = runs
            .iter()
            .map(|r| outcome(r, level, s.final_tests))
            .collect();
        let reached: Vec<f64> = outcomes
            .iter()
            .filter_map(|o| o.epoch_reaching.map(|e| e as f64))
            .collect();
        let finals: Vec<f64> = outcomes.iter().map(|o| o.final_mean).collect();
        let curve = mean_curve(runs);
        let curve_epoch = curve
            .epochs
            .iter()
            .zip(&curve.mean)
            .find(|(_, &m)| m >= level)
            .map(|(&e, _)| e);
        let (floor_raw, floor) = no_comm_floor(n, cfg.nsteps());
        let k = reached.len();
        let total = outcomes.len();
        headline.insert(format!("{key}/seeds_reaching"), k as f64);
        headline.insert(format!("{key}/fraction_reaching"), k as f64 / total as f64);
        headline.insert(format!("{key}/final_mean"), mean(&finals));
        headline.insert(format!("{key}/final_std"), std(&finals));
        headline.insert(format!("{key}/no_comm_floor"), floor);
        headline.insert(format!("{key}/no_comm_floor_raw"), floor_raw);
        spread.put(
            format!("{key}/final_mean"),
            Statistic::of(&finals, Kind::Share),
        );
        spread.put(
            format!("{key}/no_comm_floor"),
            Some(Statistic::exact(floor)),
        );
        spread.put(
            format!("{key}/no_comm_floor_raw"),
            Some(Statistic::exact(floor_raw)),
        );
        if let Some(m) = median(reached.clone()) {
            headline.insert(format!("{key}/median_epoch_reaching"), m);
        }
        if let Some(e) = curve_epoch {
            headline.insert(format!("{key}/mean_curve_epoch_reaching"), e);
        }
        budget.insert(key.clone(), cfg.epochs);

        let epochs_list = outcomes
            .iter()
            .map(|o| match o.epoch_reaching {
                Some(e) => format!("seed {} at epoch {e}", o.seed),
                None => format!("seed {} never", o.seed),
            })
            .collect::<Vec<_>>()
            .join(", ");
        let most = 2 * k > total;
        let mut p = format!(
            "n = {n} (T = {}, {} epochs per run): {k} of {total} seeds reach {level} of the oracle in a greedy test batch ({epochs_list}){}.",
            cfg.nsteps(),
            cfg.epochs,
            median(reached.clone())
                .map_or(String::new(), |m| format!("; median epoch {m:.0}")),
        );
        // With a stop rule the mean over seeds is, after the first stop, over the runs still
        // training: the convergence sentence below replaces it.
        match curve_epoch {
            _ if cfg.train.stop_at_success.is_some() => Ok(()),
            Some(e) => write!(
                p,
                " The mean curve over seeds first reaches {level} at epoch {e:.0}."
            ),
            None => write!(
                p,
                " The mean curve over seeds never reaches {level} within the budget."
            ),
        }
        .expect("string write");
        if n == 3 {
            if let Some(pe) = published_epoch(level) {
                let cmp = match curve_epoch {
                    Some(e) if e <= pe * 1.5 => "in line with",
                    Some(e) if e <= pe * 3.0 => "slower than, but within 3x of,",
                    _ => "clearly slower than",
                };
                write!(
                    p,
                    " That is {cmp} the published DIAL curve (PyTorch port, 20 seeds, smoothed: {level} at epoch ≈{pe:.0})."
                )
                .expect("string write");
            }
            write!(
                p,
                " Must-show check (\"≥ {level} within {} epochs in most seeds\"): {}.",
                cfg.epochs,
                if most { "passed" } else { "NOT passed" }
            )
            .expect("string write");
        } else {
            let t = &cfg.train;
            match t.stop_at_success {
                Some(stop) => {
                    // A run ends before its budget only once the stop rule held.
                    let converged: Vec<String> = outcomes
                        .iter()
                        .filter(|o| o.epochs < cfg.epochs)
                        .map(|o| format!("seed {} by epoch {}", o.seed, o.epochs))
                        .collect();
                    let c = converged.len();
                    headline.insert(format!("{key}/seeds_converged"), c as f64);
                    write!(
                        p,
                        " {c} of {total} seeds converged by the DIAL paper's rule, the mean of the last {} greedy tests at {stop} of the oracle or more, within {} epochs ({}). The DIAL paper (Fig. 4b) has DIAL with parameter sharing converge on n = 4 within 50,000 epochs: {}.",
                        t.stop_window,
                        cfg.epochs,
                        if converged.is_empty() { "none".into() } else { converged.join(", ") },
                        if c == total {
                            "reproduced in every seed".to_string()
                        } else if 2 * c > total {
                            format!("reproduced in most seeds, not in {} of {total}", total - c)
                        } else {
                            format!("NOT reproduced ({c} of {total} seeds)")
                        }
                    )
                    .expect("string write");
                    if c > 0 {
                        write!(p, " A run's curve ends where it stopped: the mean curve at an epoch is over the runs still training then.")
                            .expect("string write");
                    }
                }
                None => write!(
                    p,
                    " The DIAL paper trains n = 4 for 50,000 epochs; this report's budget is {} epochs without its stop rule, so a seed that has not reached the level is not a failure to reproduce the paper.",
                    cfg.epochs
                )
                .expect("string write"),
            }
        }
        let final_m = mean(&finals);
        let beats = final_m > floor + 0.05;
        write!(
            p,
            " Mean of the last {} tests: {:.3} ± {:.3} of the oracle, {} the no-communication floor of {floor:.3} (the best \"tell on the last day if likely\" rule without messages).",
            s.final_tests,
            final_m,
            std(&finals),
            if beats {
                "above"
            } else if final_m >= floor - 0.05 {
                "at"
            } else {
                "below"
            }
        )
        .expect("string write");
        verdict.push(p);
        per_seed.insert(key, outcomes);
    }
    if h.quick {
        verdict.push(
            "This is the --quick report (small networks, few epochs, 2 seeds): a smoke test of the pipeline, not a benchmark result.".into(),
        );
    }
    SwitchSummary {
        quick: h.quick,
        seeds: h.cfg.seeds(),
        run_seconds: h.runs.values().flatten().map(|r| r.seconds).sum(),
        level,
        headline,
        headline_spread: spread,
        budget,
        per_seed,
        verdict,
    }
}

/// `curves.csv`: every greedy test of every run, with the mean of its last `final_tests`
/// tests up to it.
pub(super) fn curves_table(h: &SwitchRuns) -> Table {
    let w = h.cfg.report.final_tests;
    let mut rows: Vec<(u64, u64, u64, f64, Option<f64>)> = Vec::new();
    for (&n, runs) in &h.runs {
        for r in runs {
            let tests = test_points(r);
            for ((e, v), (_, m)) in tests.iter().zip(rolling_mean(&tests, w)) {
                rows.push((n as u64, r.config.seed, *e as u64, *v, m));
            }
        }
    }
    Table::new()
        .col_u64("agents", rows.iter().map(|x| x.0).collect())
        .col_u64("seed", rows.iter().map(|x| x.1).collect())
        .col_u64("epoch", rows.iter().map(|x| x.2).collect())
        .col_f64("normalised_reward", rows.iter().map(|x| x.3).collect())
        .col_opt_f64(
            &format!("mean_of_last_{w}_tests"),
            rows.iter().map(|x| x.4).collect(),
        )
}

/// `curve_mean.csv`: the plotted mean and std over seeds.
pub(super) fn mean_table(h: &SwitchRuns) -> Table {
    let mut rows: Vec<(u64, f64, f64, f64)> = Vec::new();
    for (&n, runs) in &h.runs {
        let c = mean_curve(runs);
        for i in 0..c.epochs.len() {
            rows.push((n as u64, c.epochs[i], c.mean[i], c.std[i]));
        }
    }
    Table::new()
        .col_u64("agents", rows.iter().map(|x| x.0).collect())
        .col_f64("epoch", rows.iter().map(|x| x.1).collect())
        .col_f64("mean", rows.iter().map(|x| x.2).collect())
        .col_f64("std", rows.iter().map(|x| x.3).collect())
}

/// `seeds.csv`: one row per run.
pub(super) fn seeds_table(summary: &SwitchSummary) -> Table {
    let rows: Vec<(&String, &SeedOutcome)> = summary
        .per_seed
        .iter()
        .flat_map(|(k, v)| v.iter().map(move |o| (k, o)))
        .collect();
    Table::new()
        .col_str(
            "agents",
            rows.iter().map(|x| x.0.trim_start_matches('n')).collect(),
        )
        .col_u64("seed", rows.iter().map(|x| x.1.seed).collect())
        .col_u64("epochs", rows.iter().map(|x| x.1.epochs as u64).collect())
        .col_opt_f64(
            "epoch_reaching_level",
            rows.iter()
                .map(|x| x.1.epoch_reaching.map(|e| e as f64))
                .collect(),
        )
        .col_f64("final_mean", rows.iter().map(|x| x.1.final_mean).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::switch::SwitchConfig;
    use crate::learn::dial::EpochStats;
    use crate::run::EpochRow;

    /// A run of `epochs` epochs whose every 10th epoch has a test of `success`.
    fn run(cfg: &crate::config::Config, seed: u64, epochs: usize, success: f64) -> RunResult {
        let mut config = cfg.clone();
        config.seed = seed;
        RunResult {
            config,
            epochs: (1..=epochs)
                .map(|e| EpochRow {
                    stats: EpochStats {
                        epoch: e,
                        train_success: 0.0,
                        td_loss: 0.0,
                        grads: Default::default(),
                        steps: 10,
                    },
                    test_success: e.is_multiple_of(10).then_some(success),
                })
                .collect(),
            probe_summaries: Vec::new(),
            batch_copies: Vec::new(),
            input_gradients: Vec::new(),
            probe_records: Vec::new(),
            wall_seconds: 0.0,
            seconds: RunSeconds::default(),
            success_probe_epoch: None,
            message_evals: Vec::new(),
            final_eval: None,
            flow: Vec::new(),
            diverged: None,
        }
    }

    #[test]
    fn rolling_mean_is_over_the_last_w_tests() {
        let t = [(10, 0.0), (20, 1.0), (30, 0.5)];
        assert_eq!(
            rolling_mean(&t, 2),
            vec![(10, None), (20, Some(0.5)), (30, Some(0.75))]
        );
        let each: Vec<(usize, Option<f64>)> = t.iter().map(|&(e, v)| (e, Some(v))).collect();
        assert_eq!(rolling_mean(&t, 1), each);
        assert!(rolling_mean(&t, 4).iter().all(|p| p.1.is_none()));
    }

    /// A run that ended before its budget met the stop rule; the verdict counts those.
    #[test]
    fn n4_verdict_counts_the_runs_the_stop_rule_ended() {
        let mut cfg = SwitchConfig::load_default().unwrap();
        cfg.n4.epochs = 400;
        cfg.report.seeds = 2;
        let verdict = |a: usize, b: usize| {
            let runs =
                BTreeMap::from([(4, vec![run(&cfg.n4, 1, a, 0.96), run(&cfg.n4, 2, b, 0.96)])]);
            let h = SwitchRuns {
                cfg: cfg.clone(),
                quick: false,
                runs,
            };
            let s = summarise(&h);
            (s.verdict[0].clone(), s.headline["n4/seeds_converged"])
        };
        let (v, c) = verdict(100, 400);
        assert_eq!(c, 1.0);
        assert!(v.contains("1 of 2 seeds converged"), "{v}");
        assert!(v.contains("seed 1 by epoch 100"), "{v}");
        assert!(v.contains("NOT reproduced (1 of 2 seeds)"), "{v}");
        let (v, c) = verdict(100, 250);
        assert_eq!(c, 2.0);
        assert!(v.contains("reproduced in every seed"), "{v}");
    }
}
