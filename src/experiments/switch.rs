//! `dlg-analyze switch`: the switch riddle of the DIAL paper (Foerster et al. 2016, section 6.1)
//! as a sanity benchmark of our DIAL engine. n = 3 and n = 4 over seeds in parallel; the greedy
//! test reward normalised by the oracle against epochs, the epoch each seed reaches the level,
//! the published DIAL curve and the no-communication floor beside them, a computed verdict.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use crate::analyses;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::game::switch::no_comm_floor;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{
    line_figure, mean, mean_std_by_index, std, write_file, write_json, write_toml, Band, LinePanel,
    Output, Series, SeriesStyle, StagedDir, Table,
};
use crate::run::{first_epoch_reaching, RunResult};

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "switch";

pub const SETTINGS: &str = include_str!("../../analyses/switch-report.toml");
const PUBLISHED: &str = include_str!("../../fixtures/dial/switch3_published.csv");

/// `analyses/switch-report.toml`; the run configs are the named analyses `switch` (n = 3)
/// and `switch-4` (n = 4).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchSettings {
    pub seeds: usize,
    pub first_seed: u64,
    pub level: f64,
    pub final_tests: usize,
    pub quick: SwitchQuick,
}

/// What `--quick` changes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchQuick {
    pub seeds: usize,
    pub epochs_n3: usize,
    pub epochs_n4: usize,
    pub hidden: usize,
    pub layers: usize,
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct SwitchOptions {
    pub report: ReportOptions,
    /// Which numbers of prisoners to run (3 and/or 4).
    pub agents: Vec<usize>,
}

/// The report's resolved settings: `analyses/switch-report.toml` and the run config of each
/// number of prisoners (seed overwritten per run). `--set` keys are paths into it, e.g.
/// `report.level=0.9` or `n4.epochs=5000`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchConfig {
    pub report: SwitchSettings,
    /// n = 3: the analysis `switch`.
    pub n3: Config,
    /// n = 4: the analysis `switch-4`.
    pub n4: Config,
}

/// `--agents`, checked, sorted and without repeats.
pub fn check_agents(agents: &[usize]) -> Result<Vec<usize>> {
    if agents.is_empty() {
        return Err(Error::config("--agents", "must name 3, 4 or both"));
    }
    if let Some(other) = agents.iter().find(|n| !matches!(n, 3 | 4)) {
        return Err(Error::config(
            "--agents",
            format!("must be 3 or 4 (the DIAL paper's settings), not {other}"),
        ));
    }
    Ok(agents
        .iter()
        .copied()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect())
}

impl SwitchConfig {
    pub fn load_default() -> Result<Self> {
        let report: SwitchSettings = toml::from_str(SETTINGS)
            .map_err(|e| Error::Other(format!("analyses/switch-report.toml: {e}")))?;
        Ok(Self {
            report,
            n3: analyses::load("switch")?.1,
            n4: analyses::load("switch-4")?.1,
        })
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &SwitchOptions) -> Result<Self> {
        if opts.report.quick {
            let q = self.report.quick.clone();
            self.report.seeds = q.seeds;
            for (cfg, epochs) in [(&mut self.n3, q.epochs_n3), (&mut self.n4, q.epochs_n4)] {
                cfg.epochs = epochs;
                cfg.model.hidden = q.hidden;
                cfg.model.layers = q.layers;
            }
        }
        self = crate::config::with_sets(&self, &opts.report.sets)?;
        if let Some(s) = opts.report.seeds {
            self.report.seeds = s;
        }
        let s = &self.report;
        if s.seeds == 0 || s.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
        if !(s.level > 0.0 && s.level <= 1.0) {
            return Err(Error::config("report.level", "must be in (0, 1]"));
        }
        if s.final_tests == 0 {
            return Err(Error::config("report.final_tests", "must be at least 1"));
        }
        self.n3.validate()?;
        self.n4.validate()?;
        Ok(self)
    }

    /// The run config of `n` prisoners (3 or 4).
    pub fn config(&self, n: usize) -> &Config {
        if n == 3 {
            &self.n3
        } else {
            &self.n4
        }
    }

    pub fn seeds(&self) -> Vec<u64> {
        let s = &self.report;
        (0..s.seeds as u64)
            .map(|i| s.first_seed.wrapping_add(i))
            .collect()
    }

    /// Every run of the report: each seed for each number of prisoners, the longest runs
    /// (n = 4) first.
    pub fn plan(&self, agents: &[usize], quick: bool) -> Plan {
        let mut runs = Vec::new();
        for &n in agents.iter().rev() {
            for seed in self.seeds() {
                let mut config = self.config(n).clone();
                config.seed = seed;
                runs.push(PlannedRun {
                    name: run_name(n, seed),
                    label: format!("n{n} s{seed}"),
                    config: RunConfig::Flat(config),
                    needs: None,
                });
            }
        }
        let mut settings = runs::toml_of(self);
        settings.insert(
            "agents".into(),
            toml::Value::Array(
                agents
                    .iter()
                    .map(|&n| toml::Value::from(n as i64))
                    .collect(),
            ),
        );
        Plan {
            report: REPORT,
            quick,
            settings,
            runs,
        }
    }

    /// The settings and numbers of prisoners a runs directory's `sweep.toml` holds.
    pub fn from_settings(settings: &toml::Table) -> Result<(Self, Vec<usize>)> {
        let mut t = settings.clone();
        let agents: Vec<usize> = t
            .remove("agents")
            .and_then(|v| v.try_into().ok())
            .ok_or_else(|| Error::config("settings.agents", "must be a list of 3 and/or 4"))?;
        let cfg: Self = toml::Value::Table(t).try_into().map_err(|e| {
            Error::Other(format!(
                "{} settings: {e}",
                crate::report::atomic::RUNS_MANIFEST
            ))
        })?;
        Ok((cfg, check_agents(&agents)?))
    }
}

/// The name of the run of `n` prisoners and `seed` in the runs directory.
fn run_name(n: usize, seed: u64) -> String {
    format!("n{n}-seed{seed}")
}

/// Every run of the report: n -> runs in seed order.
pub struct SwitchRuns {
    pub cfg: SwitchConfig,
    pub quick: bool,
    pub runs: BTreeMap<usize, Vec<RunResult>>,
}

/// The runs in plan order, grouped by the number of prisoners.
fn group_runs(cfg: &SwitchConfig, plan: &Plan, results: Vec<RunOutput>) -> SwitchRuns {
    let mut runs: BTreeMap<usize, Vec<RunResult>> = BTreeMap::new();
    for (p, r) in plan
        .runs
        .iter()
        .zip(results.into_iter().map(RunOutput::into_flat))
    {
        let n = [3, 4]
            .into_iter()
            .find(|&n| p.name == run_name(n, r.config.seed))
            .expect("every planned run has 3 or 4 prisoners");
        runs.entry(n).or_default().push(r);
    }
    SwitchRuns {
        cfg: cfg.clone(),
        quick: plan.quick,
        runs,
    }
}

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

/// The greedy test points of a run: (epoch, normalised reward).
fn test_points(r: &RunResult) -> Vec<(usize, f64)> {
    r.epochs
        .iter()
        .filter_map(|e| e.test_success.map(|t| (e.stats.epoch, t)))
        .collect()
}

fn outcome(r: &RunResult, level: f64, final_tests: usize) -> SeedOutcome {
    let tests = test_points(r);
    let last: Vec<f64> = tests.iter().rev().take(final_tests).map(|x| x.1).collect();
    SeedOutcome {
        seed: r.config.seed,
        epochs: r.epochs.len(),
        epoch_reaching: first_epoch_reaching(r, level),
        final_mean: mean(&last),
        wall_seconds: r.wall_seconds,
    }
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
    pub run_seconds: f64,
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
        match curve_epoch {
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
            write!(
                p,
                " The DIAL paper trains n = 4 for 50,000 epochs; this report's budget is {} epochs, so a seed that has not reached the level is not a failure to reproduce the paper.",
                cfg.epochs
            )
            .expect("string write");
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
        run_seconds: h.runs.values().flatten().map(|r| r.wall_seconds).sum(),
        level,
        headline,
        headline_spread: spread,
        budget,
        per_seed,
        verdict,
    }
}

/// `curves.csv`: every greedy test of every run.
fn curves_table(h: &SwitchRuns) -> Table {
    let mut rows: Vec<(u64, u64, u64, f64)> = Vec::new();
    for (&n, runs) in &h.runs {
        for r in runs {
            for (e, v) in test_points(r) {
                rows.push((n as u64, r.config.seed, e as u64, v));
            }
        }
    }
    Table::new()
        .col_u64("agents", rows.iter().map(|x| x.0).collect())
        .col_u64("seed", rows.iter().map(|x| x.1).collect())
        .col_u64("epoch", rows.iter().map(|x| x.2).collect())
        .col_f64("normalised_reward", rows.iter().map(|x| x.3).collect())
}

/// `curve_mean.csv`: the plotted mean and std over seeds.
fn mean_table(h: &SwitchRuns) -> Table {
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
fn seeds_table(summary: &SwitchSummary) -> Table {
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

/// One panel per number of prisoners: mean ± std over seeds, the published points (n = 3),
/// the no-communication floor and the oracle.
pub fn figure_panels(h: &SwitchRuns) -> Vec<LinePanel> {
    let mut panels = Vec::new();
    for (&n, runs) in &h.runs {
        let cfg = h.cfg.config(n);
        let c = mean_curve(runs);
        let x_max = cfg.epochs as f64;
        let flat = |label: &str, y: f64, color: usize| Series {
            label: label.to_string(),
            x: vec![0.0, x_max],
            y: vec![y, y],
            band: None,
            style: SeriesStyle::Line,
            color,
        };
        let mut series = vec![Series {
            label: format!("ours, mean ± std over {} seeds", runs.len()),
            x: c.epochs.clone(),
            y: c.mean.clone(),
            band: Some(Band::PlusMinus(c.std.clone())),
            style: SeriesStyle::Line,
            color: 0,
        }];
        if n == 3 {
            let pts: Vec<PublishedPoint> = published_points()
                .into_iter()
                .filter(|p| p.method == "dial" && p.epoch <= x_max)
                .collect();
            series.push(Series {
                label: "published DIAL (PyTorch port, 20 seeds)".into(),
                x: pts.iter().map(|p| p.epoch).collect(),
                y: pts.iter().map(|p| p.normalised_reward).collect(),
                band: None,
                style: SeriesStyle::Markers,
                color: 3,
            });
        }
        series.push(flat(
            "no-communication floor",
            no_comm_floor(n, cfg.nsteps()).1,
            7,
        ));
        series.push(flat("oracle", 1.0, 2));
        panels.push(LinePanel {
            title: format!("n = {n}, T = {}", cfg.nsteps()),
            x_label: "epoch (32 episodes each)".into(),
            y_label: "greedy test reward / oracle".into(),
            log_y: false,
            y_range: Some((-0.5, 1.1)),
            x_range: Some((0.0, x_max)),
            series,
        });
    }
    panels
}

fn index_md(h: &SwitchRuns, s: &SwitchSummary, runs: &Path) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# The switch riddle: a sanity benchmark of our DIAL\n");
    let _ = writeln!(
        md,
        "Regenerate with `dlg-analyze switch{}` (settings: `analyses/switch-report.toml`, runs: `analyses/switch.toml`, `analyses/switch-4.toml`). {} seeds. Its {} runs are in `{}` (they trained for {:.0} s, summed over runs); rebuild this report from them with `dlg-analyze report switch --runs {}`.\n",
        if s.quick { " --quick" } else { "" },
        s.seeds.len(),
        h.runs.values().map(Vec::len).sum::<usize>(),
        runs.display(),
        s.run_seconds,
        runs.display()
    );
    let _ = writeln!(md, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(md, "- {p}");
    }
    let _ = writeln!(md, "\n## Normalised reward against epochs\n");
    let _ = writeln!(md, "![normalised reward](switch_normalised_reward.png)\n");
    let _ = writeln!(
        md,
        "Each point is one greedy test batch of 32 episodes (discretised messages), its mean reward divided by the mean oracle reward of the same batch (1 where all prisoners visit, else 0), as in the DIAL code; the band is ± one std over seeds. Markers: the published DIAL curve for n = 3 (`fixtures/dial/`). Grey: the no-communication floor computed exactly by `game::switch::no_comm_floor`. Data: `curve_mean.csv`, `curves.csv`.\n"
    );
    let _ = writeln!(md, "## Per seed\n");
    let _ = writeln!(
        md,
        "| n | seed | epochs | first epoch ≥ {} | mean of last {} tests | wall s |\n|---|---|---|---|---|---|",
        s.level, h.cfg.report.final_tests
    );
    for (k, outs) in &s.per_seed {
        for o in outs {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.3} | {:.0} |",
                k.trim_start_matches('n'),
                o.seed,
                o.epochs,
                o.epoch_reaching
                    .map_or("never".to_string(), |e| e.to_string()),
                o.final_mean,
                o.wall_seconds
            );
        }
    }
    let _ = writeln!(md, "\n## Settings\n");
    for (n, cfg) in h.runs.keys().map(|&n| (n, h.cfg.config(n))) {
        let m = &cfg.model;
        let t = &cfg.train;
        let _ = writeln!(
            md,
            "- n = {n}: T = {}, {} epochs, batch {}, {:?} {} x {}, comm bits {}, sigma {}, RMSprop lr {} momentum {}, {}, epsilon {}, gamma {}, target every {}, test every {}.",
            cfg.nsteps(),
            cfg.epochs,
            cfg.batch,
            m.rnn,
            m.layers,
            m.hidden,
            m.comm_bits,
            cfg.dru.sigma,
            t.learning_rate,
            t.momentum,
            t.grad_clip_norm
                .map_or(format!("element clamp {}", t.grad_clamp), |c| format!(
                    "global-norm clip {c}"
                )),
            t.epsilon,
            t.gamma,
            t.target_every,
            t.test_every
        );
    }
    let _ = writeln!(
        md,
        "\nDifferences from the PyTorch port: the sigmoid of the DRU sits at the receiver (as in the Lua code), batch norm on the message input only (the port also normalises inside the output MLP), test messages are thresholded at logit 0 (the port: 0.5), the loss is 1/2 sum of squared TD errors (the port: the sum, which only rescales the gradient before clipping). Each run's directory (`n<N>-seed<S>`: epochs.csv, grad_steps.csv, record.json, run.json) is in the runs directory named above."
    );
    md
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(h: &SwitchRuns, out: &Path, force: bool, runs: &Path) -> Result<SwitchSummary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(h);
    #[derive(Serialize)]
    struct PlanFile<'a> {
        quick: bool,
        settings: &'a SwitchSettings,
        runs: BTreeMap<String, &'a Config>,
    }
    let plan = PlanFile {
        quick: h.quick,
        settings: &h.cfg.report,
        runs: h
            .runs
            .keys()
            .map(|&n| (format!("n{n}"), h.cfg.config(n)))
            .collect(),
    };
    write_toml(dir.join("config.toml"), &plan)?;
    curves_table(h).write_csv(dir.join("curves.csv"))?;
    mean_table(h).write_csv(dir.join("curve_mean.csv"))?;
    seeds_table(&summary).write_csv(dir.join("seeds.csv"))?;
    write_file(dir.join("published_dial.csv"), PUBLISHED.as_bytes())?;
    line_figure(
        dir.join("switch_normalised_reward.png"),
        "Switch riddle: greedy test reward normalised by the oracle",
        &figure_panels(h),
    )?;
    write_file(dir.join("index.md"), index_md(h, &summary, runs).as_bytes())?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_switch(opts: &SwitchOptions) -> Result<Outcome<SwitchSummary>> {
    let agents = check_agents(&opts.agents)?;
    let cfg = SwitchConfig::load_default()?.resolve(opts)?;
    let plan = cfg.plan(&agents, opts.report.quick);
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        write_report(
            &group_runs(&cfg, &plan, results),
            &r.out,
            r.force,
            &r.runs_dir(),
        )
    })
}

/// `dlg-analyze report switch --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(
    m: &Manifest,
    runs: &Path,
    out: &Path,
    force: bool,
) -> Result<SwitchSummary> {
    let (cfg, agents) = SwitchConfig::from_settings(&m.settings)?;
    let plan = cfg.plan(&agents, m.quick);
    crate::report::atomic::check_apart(out, runs)?;
    crate::report::atomic::check_writable(out, Output::Report(REPORT), force)?;
    let results = runs::load_runs(&plan, runs)?;
    write_report(&group_runs(&cfg, &plan, results), out, force, runs)
}
