//! `dlg-analyze hierarchy`: the paper's Table 3 (section 5.5), measured. Hierarchical DIAL on
//! the hierarchical DLG ("Combined"), its halves trained alone ("Upper", "Lower") and flat
//! DIAL on the `dlg` as a baseline, several seeds in parallel; learning curves, the gradients
//! reaching the meta-controller's channel, the learned goals and a computed verdict.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use serde::{Deserialize, Serialize};

mod report;

pub use report::{batch_reaches, summarise, Summary};

use super::sweep::{self, Task};
use crate::config::{Config, HierarchyConfig, HierarchySchedule};
use crate::error::{Error, Result};
use crate::learn::hierarchy::{self as hier, GoalSample, HierarchyRun};
use crate::probe::{EpisodeGrads, GradAccum};
use crate::run::{self, RunResult};

pub const ANALYSIS: &str = include_str!("../../../analyses/hierarchy.toml");
const PAPER_TABLE3: &str = include_str!("../../../fixtures/paper/table3.csv");

/// `analyses/hierarchy.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HierarchyReportConfig {
    pub seeds: usize,
    pub first_seed: u64,
    pub final_tests: usize,
    pub window: usize,
    pub combined: HierarchyConfig,
    pub upper: Config,
    pub lower: Config,
    pub dlg: Config,
    pub quick: QuickOverrides,
}

/// What `--quick` changes (every series).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub seeds: usize,
    pub epochs: usize,
    pub hidden: usize,
    pub probe_trials: usize,
    pub checkpoints: Vec<usize>,
}

/// Which schedules of the combined runs to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScheduleChoice {
    LowerFirst,
    Fixed,
    Both,
}

impl ScheduleChoice {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "lower-first" => Ok(Self::LowerFirst),
            "fixed" => Ok(Self::Fixed),
            "both" => Ok(Self::Both),
            other => Err(Error::config(
                "--schedule",
                format!("must be one of lower-first, fixed, both (got `{other}`)"),
            )),
        }
    }

    /// The schedules to run, the first one being the "Combined" row; `default` is the
    /// analysis's own schedule.
    fn schedules(self, default: HierarchySchedule) -> Vec<HierarchySchedule> {
        let other = match default {
            HierarchySchedule::LowerFirst => HierarchySchedule::Fixed,
            HierarchySchedule::Fixed => HierarchySchedule::LowerFirst,
        };
        match self {
            Self::LowerFirst => vec![HierarchySchedule::LowerFirst],
            Self::Fixed => vec![HierarchySchedule::Fixed],
            Self::Both => vec![default, other],
        }
    }
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct HierarchyOptions {
    pub seeds: Option<usize>,
    pub quick: bool,
    /// None: the analysis's `combined.train.schedule`.
    pub schedule: Option<ScheduleChoice>,
    /// Which of the series `upper`, `lower`, `combined` (with `--schedule`), `flat-dlg` to train;
    /// empty: all.
    pub series: Vec<String>,
    pub out: PathBuf,
    pub jobs: usize,
    pub force: bool,
    pub quiet: bool,
}

impl HierarchyReportConfig {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hierarchy.toml")
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> Result<()> {
        self.combined.validate()?;
        for c in [&self.upper, &self.lower, &self.dlg] {
            c.validate()?;
        }
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        if self.final_tests == 0 {
            return Err(Error::config("final_tests", "must be at least 1"));
        }
        Ok(())
    }

    /// Apply `--quick` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &HierarchyOptions) -> Result<Self> {
        if opts.quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            let c = &mut self.combined;
            c.epochs = q.epochs;
            c.upper.hidden = q.hidden;
            c.lower.hidden = q.hidden;
            c.probe.probe_trials = q.probe_trials;
            c.probe.checkpoints = q.checkpoints.clone();
            for f in [&mut self.upper, &mut self.lower, &mut self.dlg] {
                f.epochs = q.epochs;
                f.model.hidden = q.hidden;
                f.probe.probe_trials = q.probe_trials;
                if !f.probe.checkpoints.is_empty() {
                    f.probe.checkpoints = q.checkpoints.clone();
                }
            }
        }
        if let Some(s) = opts.seeds {
            self.seeds = s;
        }
        if let Some(first) = opts
            .schedule
            .map(|c| c.schedules(self.combined.train.schedule)[0])
        {
            self.combined.train.schedule = first;
        }
        self.check()?;
        Ok(self)
    }
}

/// A series of runs over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum SeriesId {
    Upper,
    Lower,
    /// The combined runs with the analysis's schedule (or the first one `--schedule` names).
    Combined,
    /// With the other schedule (`--schedule both`).
    CombinedOther,
    FlatDlg,
}

impl SeriesId {
    pub fn key(self) -> &'static str {
        match self {
            Self::Upper => "upper",
            Self::Lower => "lower",
            Self::Combined => "combined",
            Self::CombinedOther => "combined-other-schedule",
            Self::FlatDlg => "flat-dlg",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::Upper => "Upper (upper game, flat DIAL)",
            Self::Lower => "Lower (lower game, recurrent DQN)",
            Self::Combined => "Combined (hierarchical DIAL)",
            Self::CombinedOther => "Combined (hierarchical DIAL, the other schedule)",
            Self::FlatDlg => "flat DIAL on the DLG",
        }
    }

    /// The Table 3 row of the paper this series stands for.
    pub fn paper_row(self) -> Option<&'static str> {
        match self {
            Self::Upper => Some("Upper"),
            Self::Lower => Some("Lower"),
            Self::Combined | Self::CombinedOther => Some("Combined"),
            Self::FlatDlg => None,
        }
    }

    fn color(self) -> usize {
        match self {
            Self::Upper => 0,
            Self::Lower => 2,
            Self::Combined => 3,
            Self::CombinedOther => 4,
            Self::FlatDlg => 7,
        }
    }
}

/// What the report needs of one run, flat or hierarchical.
#[derive(Debug, Clone)]
pub struct RunView {
    pub seed: u64,
    /// The epoch budget of the run (it may have stopped earlier).
    pub budget: usize,
    /// (epoch, greedy test success)
    pub tests: Vec<(usize, f64)>,
    /// (epoch, gradient statistics of the batch's delivered messages), every epoch.
    pub grads: Vec<(usize, GradAccum)>,
    /// (checkpoint epoch, statistics over the probe's trials)
    pub checkpoints: Vec<(usize, EpisodeGrads)>,
    /// Greedy goals after training (combined runs only).
    pub goals: Vec<GoalSample>,
    /// The final evaluation (success over at least 3000 greedy trials, message information).
    pub final_eval: Option<crate::probe::messages::MessageEval>,
    pub wall_seconds: f64,
}

impl RunView {
    fn from_flat(r: &RunResult) -> Self {
        Self {
            seed: r.config.seed,
            budget: r.config.epochs,
            tests: r
                .epochs
                .iter()
                .filter_map(|e| e.test_success.map(|t| (e.stats.epoch, t)))
                .collect(),
            grads: r
                .epochs
                .iter()
                .map(|e| (e.stats.epoch, e.stats.grads.all.clone()))
                .collect(),
            checkpoints: r.probe_summaries.clone(),
            goals: Vec::new(),
            final_eval: r.final_eval.clone(),
            wall_seconds: r.wall_seconds,
        }
    }

    fn from_hierarchy(r: &HierarchyRun) -> Self {
        Self {
            seed: r.config.seed,
            budget: r.config.epochs,
            tests: r
                .epochs
                .iter()
                .filter_map(|e| e.test.map(|(s, _)| (e.stats.epoch, s)))
                .collect(),
            grads: r
                .epochs
                .iter()
                .map(|e| (e.stats.epoch, e.stats.grads.all.clone()))
                .collect(),
            checkpoints: r.probe_summaries.clone(),
            goals: r.goals.clone(),
            final_eval: r.final_eval.clone(),
            wall_seconds: r.wall_seconds,
        }
    }

    /// The mean of the last `n` tests.
    pub fn final_success(&self, n: usize) -> Option<f64> {
        let last: Vec<f64> = self.tests.iter().rev().take(n).map(|t| t.1).collect();
        (!last.is_empty()).then(|| last.iter().sum::<f64>() / last.len() as f64)
    }

    /// The first test epoch with success >= `level` (as `run::first_epoch_reaching`).
    pub fn first_reaching(&self, level: f64) -> Option<usize> {
        self.tests.iter().find(|t| t.1 >= level).map(|t| t.0)
    }
}

/// One finished run of any series.
enum Finished {
    Flat(Box<RunResult>),
    Hierarchy(Box<HierarchyRun>),
}

/// All runs of the report.
pub struct HierarchyRuns {
    pub cfg: HierarchyReportConfig,
    pub seeds: Vec<u64>,
    pub runs: BTreeMap<SeriesId, Vec<RunView>>,
    /// The full results, for the run directories.
    flat: Vec<(SeriesId, RunResult)>,
    combined: Vec<(SeriesId, HierarchyRun)>,
    pub wall_seconds: f64,
}

/// The series names `--series` accepts.
pub const SERIES: [&str; 4] = ["upper", "lower", "combined", "flat-dlg"];

impl HierarchyOptions {
    /// Check `--series`: every name one of [`SERIES`].
    pub fn check(&self) -> Result<()> {
        match self.series.iter().find(|s| !SERIES.contains(&s.as_str())) {
            Some(bad) => Err(Error::config(
                "--series",
                format!("must be a list of {} (got `{bad}`)", SERIES.join(", ")),
            )),
            None => Ok(()),
        }
    }

    fn wants(&self, id: SeriesId) -> bool {
        let key = match id {
            SeriesId::CombinedOther => "combined",
            other => other.key(),
        };
        self.series.is_empty() || self.series.iter().any(|s| s == key)
    }
}

/// Train every run of the report, one per core, combined runs first (they take longest).
pub fn train_all(cfg: &HierarchyReportConfig, opts: &HierarchyOptions) -> Result<HierarchyRuns> {
    opts.check()?;
    let start = Instant::now();
    let seeds: Vec<u64> = (0..cfg.seeds as u64)
        .map(|i| cfg.first_seed.wrapping_add(i))
        .collect();
    let mut tasks: Vec<Task<Finished>> = Vec::new();
    let mut order = Vec::new();
    let default = cfg.combined.train.schedule;
    let schedules = opts
        .schedule
        .map_or(vec![default], |c| c.schedules(default));
    for (k, schedule) in schedules.into_iter().enumerate() {
        let id = if k == 0 {
            SeriesId::Combined
        } else {
            SeriesId::CombinedOther
        };
        if !opts.wants(id) {
            continue;
        }
        for &seed in &seeds {
            let mut c = cfg.combined.clone();
            c.seed = seed;
            c.train.schedule = schedule;
            tasks.push(Task {
                label: format!("{} s{seed}", id.key()),
                epochs: c.epochs,
                work: Box::new(move |tick: sweep::Tick<'_>| {
                    hier::train(&c, &mut |row| tick(row.test.map(|t| t.0)))
                        .map(|r| Finished::Hierarchy(Box::new(r)))
                }),
            });
            order.push(id);
        }
    }
    for (id, base) in [
        (SeriesId::Upper, &cfg.upper),
        (SeriesId::Lower, &cfg.lower),
        (SeriesId::FlatDlg, &cfg.dlg),
    ] {
        if !opts.wants(id) {
            continue;
        }
        for &seed in &seeds {
            let mut c = base.clone();
            c.seed = seed;
            tasks.push(Task {
                label: format!("{} s{seed}", id.key()),
                epochs: c.epochs,
                work: Box::new(move |tick: sweep::Tick<'_>| {
                    run::train(&c, &mut |row| tick(row.test_success))
                        .map(|r| Finished::Flat(Box::new(r)))
                }),
            });
            order.push(id);
        }
    }
    let results = sweep::run_tasks(tasks, sweep::workers(opts.jobs), opts.quiet)?;
    let mut runs: BTreeMap<SeriesId, Vec<RunView>> = BTreeMap::new();
    let (mut flat, mut combined) = (Vec::new(), Vec::new());
    for (id, r) in order.into_iter().zip(results) {
        match r {
            Finished::Flat(r) => {
                runs.entry(id).or_default().push(RunView::from_flat(&r));
                flat.push((id, *r));
            }
            Finished::Hierarchy(r) => {
                runs.entry(id)
                    .or_default()
                    .push(RunView::from_hierarchy(&r));
                combined.push((id, *r));
            }
        }
    }
    Ok(HierarchyRuns {
        cfg: cfg.clone(),
        seeds,
        runs,
        flat,
        combined,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// The paper's Table 3: (policy, average performance, average epoch).
pub fn paper_table3() -> Vec<(String, f64, f64)> {
    PAPER_TABLE3
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Some((
                c.first()?.to_string(),
                c.get(1)?.trim().parse().ok()?,
                c.get(2)?.trim().parse().ok()?,
            ))
        })
        .collect()
}

/// The whole command: resolve, train, write.
pub fn run_hierarchy(opts: &HierarchyOptions) -> Result<Summary> {
    opts.check()?;
    let cfg = HierarchyReportConfig::load_default()?.resolve(opts)?;
    crate::report::atomic::check_writable(
        &opts.out,
        crate::report::Output::Report("hierarchy"),
        opts.force,
    )?;
    let runs = train_all(&cfg, opts)?;
    report::write_report(&runs, opts)
}
