//! `dlg-analyze hierarchy`: the paper's Table 3 (section 5.5), measured. Hierarchical DIAL on
//! the hierarchical DLG ("Combined"), its halves trained alone ("Upper", "Lower") and flat
//! DIAL on the `dlg` as a baseline, several seeds in parallel; learning curves, the gradients
//! reaching the meta-controller's channel, the learned goals and a computed verdict.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use summary::{batch_reaches, summarise, Summary, Table3Row};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{apply_flags, check_seeds, curve_table, seed_list, test_points};
use crate::config::{Config, HierarchyConfig, HierarchySchedule};
use crate::error::{Error, Result};
use crate::learn::hierarchy::{GoalSample, HierarchyRun};
use crate::learn::stop::RunSeconds;
use crate::probe::{EpisodeGrads, GradAccum};
use crate::report::{line_figure, write_file, write_toml, Output, StagedDir};
use crate::run::RunResult;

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

/// Which schedules of the combined runs to train (`--schedule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ScheduleChoice {
    LowerFirst,
    Fixed,
    Both,
}

impl ScheduleChoice {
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
    pub report: ReportOptions,
    /// None: the analysis's `combined.train.schedule`.
    pub schedule: Option<ScheduleChoice>,
    /// Which of the series `upper`, `lower`, `combined` (with `--schedule`), `flat-dlg` to train
    /// (`combined` stands for both schedules); empty: all.
    pub series: Vec<SeriesId>,
}

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "hierarchy";

impl HierarchyReportConfig {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hierarchy.toml")
    }

    /// The settings of `--config FILE`, or the built-in ones.
    pub fn load(opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, REPORT)?;
        Self::from_toml(&text, &origin)
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: Self = super::scaffold::parse_settings(text, origin)?;
        cfg.check()?;
        Ok(cfg)
    }

    fn check(&self) -> Result<()> {
        self.combined.validate()?;
        for c in [&self.upper, &self.lower, &self.dlg] {
            c.validate()?;
        }
        check_seeds(self.seeds)?;
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        if self.final_tests == 0 {
            return Err(Error::config("final_tests", "must be at least 1"));
        }
        Ok(())
    }

    /// Apply `--quick`, `--set`, `--seeds` and `--schedule`, then check.
    pub fn resolve(mut self, opts: &HierarchyOptions) -> Result<Self> {
        self = apply_flags(
            self,
            &opts.report,
            |cfg| {
                let q = cfg.quick.clone();
                cfg.seeds = q.seeds;
                let c = &mut cfg.combined;
                c.epochs = q.epochs;
                c.upper.hidden = q.hidden;
                c.lower.hidden = q.hidden;
                c.probe.probe_trials = q.probe_trials;
                c.probe.checkpoints = q.checkpoints.clone();
                for f in [&mut cfg.upper, &mut cfg.lower, &mut cfg.dlg] {
                    f.epochs = q.epochs;
                    f.model.hidden = q.hidden;
                    f.probe.probe_trials = q.probe_trials;
                    if !f.probe.checkpoints.is_empty() {
                        f.probe.checkpoints = q.checkpoints.clone();
                    }
                }
            },
            |cfg| &mut cfg.seeds,
        )?;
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

/// A series of runs over seeds; `--series` names them by [`SeriesId::key`] (`combined` for
/// both schedules).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, clap::ValueEnum)]
pub enum SeriesId {
    #[value(help = "the upper game alone, flat DIAL")]
    Upper,
    #[value(help = "the lower game alone, recurrent DQN")]
    Lower,
    /// The combined runs with the analysis's schedule (or the first one `--schedule` names).
    #[value(help = "hierarchical DIAL, with every schedule `--schedule` names")]
    Combined,
    /// With the other schedule (`--schedule both`).
    #[value(skip)]
    CombinedOther,
    #[value(help = "flat DIAL on the DLG")]
    FlatDlg,
}

impl SeriesId {
    pub const ALL: [SeriesId; 5] = [
        Self::Upper,
        Self::Lower,
        Self::Combined,
        Self::CombinedOther,
        Self::FlatDlg,
    ];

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
    pub seconds: RunSeconds,
}

impl RunView {
    fn from_flat(r: &RunResult) -> Self {
        Self {
            seed: r.config.seed,
            budget: r.config.epochs,
            tests: test_points(r),
            grads: r
                .epochs
                .iter()
                .map(|e| (e.stats.epoch, e.stats.grads.all.clone()))
                .collect(),
            checkpoints: r.probe_summaries.clone(),
            goals: Vec::new(),
            final_eval: r.final_eval.clone(),
            wall_seconds: r.wall_seconds,
            seconds: r.seconds,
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
            seconds: r.seconds,
        }
    }
}

/// All runs of the report.
pub struct HierarchyRuns {
    pub cfg: HierarchyReportConfig,
    pub seeds: Vec<u64>,
    pub runs: BTreeMap<SeriesId, Vec<RunView>>,
}

impl HierarchyOptions {
    fn wants(&self, id: SeriesId) -> bool {
        let named = match id {
            SeriesId::CombinedOther => SeriesId::Combined,
            other => other,
        };
        self.series.is_empty() || self.series.contains(&named)
    }
}

fn run_name(id: SeriesId, seed: u64) -> String {
    format!("{}-seed{seed}", id.key())
}

impl HierarchyReportConfig {
    /// Every run of the report: the combined runs (per chosen schedule) first, as they take
    /// longest, then the stand-alone halves and flat DIAL on the DLG, each over the seeds.
    pub fn plan(&self, opts: &HierarchyOptions) -> Plan {
        let seeds = seed_list(self.first_seed, self.seeds);
        let mut runs = Vec::new();
        let default = self.combined.train.schedule;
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
                let mut c = self.combined.clone();
                c.seed = seed;
                c.train.schedule = schedule;
                runs.push(PlannedRun {
                    name: run_name(id, seed),
                    label: format!("{} s{seed}", id.key()),
                    config: RunConfig::Hierarchy(c),
                    needs: None,
                });
            }
        }
        for (id, base) in [
            (SeriesId::Upper, &self.upper),
            (SeriesId::Lower, &self.lower),
            (SeriesId::FlatDlg, &self.dlg),
        ] {
            if !opts.wants(id) {
                continue;
            }
            for &seed in &seeds {
                let mut c = base.clone();
                c.seed = seed;
                runs.push(PlannedRun {
                    name: run_name(id, seed),
                    label: format!("{} s{seed}", id.key()),
                    config: RunConfig::Flat(c),
                    needs: None,
                });
            }
        }
        let mut settings = runs::toml_of(self);
        if let Some(c) = opts.schedule {
            settings.insert("schedule_choice".into(), runs::choice_name(&c));
        }
        if !opts.series.is_empty() {
            settings.insert(
                "series_choice".into(),
                toml::Value::Array(
                    opts.series
                        .iter()
                        .map(|s| toml::Value::String(s.key().into()))
                        .collect(),
                ),
            );
        }
        Plan {
            report: REPORT,
            quick: opts.report.quick,
            settings,
            runs,
        }
    }

    /// The settings and the `--schedule` and `--series` choices a runs directory's
    /// `sweep.toml` holds.
    pub fn from_settings(
        settings: &toml::Table,
    ) -> Result<(Self, Option<ScheduleChoice>, Vec<SeriesId>)> {
        let mut t = settings.clone();
        let schedule = match t.remove("schedule_choice") {
            Some(toml::Value::String(s)) => Some(
                <ScheduleChoice as clap::ValueEnum>::from_str(&s, false)
                    .map_err(|e| Error::config("settings.schedule_choice", e))?,
            ),
            _ => None,
        };
        let series = match t.remove("series_choice") {
            Some(toml::Value::Array(a)) => a
                .iter()
                .map(|v| {
                    <SeriesId as clap::ValueEnum>::from_str(v.as_str().unwrap_or_default(), false)
                        .map_err(|e| Error::config("settings.series_choice", e))
                })
                .collect::<Result<Vec<_>>>()?,
            _ => Vec::new(),
        };
        let cfg: Self = super::runs::settings_from(t)?;
        Ok((cfg, schedule, series))
    }
}

/// The runs in plan order, grouped by series.
fn group_runs(cfg: &HierarchyReportConfig, plan: &Plan, results: Vec<RunOutput>) -> HierarchyRuns {
    let seeds = seed_list(cfg.first_seed, cfg.seeds);
    let mut runs: BTreeMap<SeriesId, Vec<RunView>> = BTreeMap::new();
    for (p, r) in plan.runs.iter().zip(results) {
        let (seed, view) = match &r {
            RunOutput::Flat(r) => (r.config.seed, RunView::from_flat(r)),
            RunOutput::Hierarchy(r) => (r.config.seed, RunView::from_hierarchy(r)),
        };
        let id = SeriesId::ALL
            .into_iter()
            .find(|id| p.name == run_name(*id, seed))
            .expect("every planned run belongs to a series");
        runs.entry(id).or_default().push(view);
    }
    HierarchyRuns {
        cfg: cfg.clone(),
        seeds,
        runs,
    }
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

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    h: &HierarchyRuns,
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(h, quick);
    write_toml(dir.join("config.toml"), &h.cfg)?;
    summary::table3_table(&summary.table3).write_csv(dir.join("table3_hierarchy.csv"))?;
    let mut figures = Vec::new();
    let curves = page::seed_curves(h);
    crate::experiments::seed_curves::seed_curves_table(&curves)
        .write_csv(dir.join("learning_curves.csv"))?;
    crate::report::line_figure_grid(
        dir.join("learning_curves.png"),
        "Greedy test success per seed, coloured by the seed's final grade",
        &page::curve_panels(&curves),
        2,
    )?;
    figures.push((
        "learning_curves",
        "Learning curves: every seed's greedy tests, coloured by its final grade (full, partial, none), with the exact no-communication floor",
    ));
    let frac = page::gradient_rows(h, false);
    let mag = page::gradient_rows(h, true);
    curve_table(&frac, &page::CURVE_COLUMNS)
        .write_csv(dir.join("upper_channel_gradients_nonzero_fraction.csv"))?;
    curve_table(&mag, &page::CURVE_COLUMNS)
        .write_csv(dir.join("upper_channel_gradients_mean_nonzero.csv"))?;
    line_figure(
        dir.join("upper_channel_gradients.png"),
        "Gradients reaching the communication: the hierarchy's upper channel vs flat DIAL on the DLG",
        &page::gradient_panels(&frac, &mag),
    )?;
    figures.push((
        "upper_channel_gradients",
        "Gradients at the upper channel (data: the two upper_channel_gradients_*.csv)",
    ));
    let goals = summary::goal_rows(h);
    summary::goal_table(&goals).write_csv(dir.join("goal_table.csv"))?;

    write_file(
        dir.join("index.md"),
        page::index_md(h, &summary, &goals, &figures, runs).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_hierarchy(opts: &HierarchyOptions) -> Result<Outcome<Summary>> {
    let cfg = HierarchyReportConfig::load(&opts.report)?.resolve(opts)?;
    let plan = cfg.plan(opts);
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        let h = group_runs(&cfg, &plan, results);
        write_report(&h, &r.out, r.force, r.quick, &r.runs_dir())
    })
}

/// The settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(HierarchyReportConfig, Plan)> {
    let (cfg, schedule, series) = HierarchyReportConfig::from_settings(&m.settings)?;
    // The plan reads only the choices and `quick` of the options.
    let opts = HierarchyOptions {
        report: ReportOptions::new("", m.quick),
        schedule,
        series,
    };
    let plan = cfg.plan(&opts);
    Ok((cfg, plan))
}

/// `dlg-analyze report hierarchy --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let (cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    let h = group_runs(&cfg, &plan, results);
    write_report(&h, out, force, m.quick, runs)
}
