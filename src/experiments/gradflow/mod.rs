//! `dlg-analyze gradflow`: why the message gradients of the DLG are small, measured along
//! their path (the mechanism of the paper's Hypothesis 4, section 5.4). Flat DIAL on `dlg`
//! and `waiting` over seeds; at the checkpoints every message gradient is split by the loss
//! step whose TD error it carries (`probe::gradflow`), the TD errors are located, and the
//! receiver's hidden-state Jacobian is measured; a computed verdict names the factor.

use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use summary::{summarise, verdict, Summary};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{check_seeds, final_mean, test_points};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::probe::gradflow::FlowStats;
use crate::report::{write_file, write_json, write_toml, Output, StagedDir};
use crate::run::RunResult;

pub const ANALYSIS: &str = include_str!("../../../analyses/gradflow.toml");

/// `analyses/gradflow.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GradflowConfig {
    pub seeds: usize,
    pub first_seed: u64,
    pub directions: usize,
    pub key_epoch: usize,
    pub dlg: Config,
    pub waiting: Config,
    pub quick: QuickOverrides,
}

/// What `--quick` changes (both games).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub seeds: usize,
    pub epochs: usize,
    pub hidden: usize,
    pub probe_trials: usize,
    pub directions: usize,
    pub checkpoints: Vec<usize>,
    pub key_epoch: usize,
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct GradflowOptions {
    pub report: ReportOptions,
}

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "gradflow";

impl GradflowConfig {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/gradflow.toml")
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: GradflowConfig =
            toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.dlg.validate()?;
        cfg.waiting.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &GradflowOptions) -> Result<Self> {
        let opts = &opts.report;
        if opts.quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            self.directions = q.directions;
            self.key_epoch = q.key_epoch;
            for c in [&mut self.dlg, &mut self.waiting] {
                c.epochs = q.epochs;
                c.model.hidden = q.hidden;
                c.probe.probe_trials = q.probe_trials;
                c.probe.checkpoints = q.checkpoints.clone();
            }
        }
        self = crate::config::with_sets(&self, &opts.sets)?;
        if let Some(s) = opts.seeds {
            self.seeds = s;
        }
        check_seeds(self.seeds)?;
        if self.directions == 0 {
            return Err(Error::config("directions", "must be at least 1"));
        }
        for c in [&self.dlg, &self.waiting] {
            c.validate()?;
            if c.train.algorithm != crate::config::Algorithm::Dial {
                return Err(Error::config(
                    "train.algorithm",
                    format!("must be \"dial\" for {} (got RIAL)", c.game.name()),
                ));
            }
            if c.probe.probe_trials == 0 {
                return Err(Error::config("probe.probe_trials", "must be at least 1"));
            }
            if !c.probe.checkpoints.contains(&self.key_epoch) {
                return Err(Error::config(
                    "key_epoch",
                    format!(
                        "epoch {} must be one of the checkpoints of {} ({:?})",
                        self.key_epoch,
                        c.game.name(),
                        c.probe.checkpoints
                    ),
                ));
            }
        }
        Ok(self)
    }
}

/// The two games of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GameId {
    Dlg,
    Waiting,
}

impl GameId {
    pub const ALL: [GameId; 2] = [GameId::Dlg, GameId::Waiting];

    pub fn key(self) -> &'static str {
        match self {
            Self::Dlg => "dlg",
            Self::Waiting => "waiting",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::Dlg => "DLG",
            Self::Waiting => "long-term test (waiting)",
        }
    }
}

/// One trained seed of one game, with its checkpoint measurements.
#[derive(Debug, Clone, Serialize)]
pub struct SeedFlow {
    pub game: GameId,
    pub seed: u64,
    pub checkpoints: Vec<(usize, FlowStats)>,
    /// Mean greedy test success of the last (up to) 5 tests.
    pub final_test_success: f64,
    pub wall_seconds: f64,
}

/// All runs of the report.
pub struct GradflowRuns {
    pub cfg: GradflowConfig,
    pub runs: Vec<SeedFlow>,
}

impl SeedFlow {
    /// The flow measurements of a finished run of `game`.
    pub fn of(game: GameId, r: &RunResult) -> Self {
        SeedFlow {
            game,
            seed: r.config.seed,
            checkpoints: r.flow.clone(),
            final_test_success: final_mean(&test_points(r), 5).unwrap_or(0.0),
            wall_seconds: r.wall_seconds,
        }
    }
}

fn run_name(game: GameId, seed: u64) -> String {
    format!("{}-seed{seed}", game.key())
}

impl GradflowConfig {
    /// Every run of the report: each game over the seeds, its checkpoints measuring the flow.
    pub fn plan(&self, quick: bool) -> Plan {
        let mut runs = Vec::new();
        for game in GameId::ALL {
            for i in 0..self.seeds as u64 {
                let mut c = match game {
                    GameId::Dlg => self.dlg.clone(),
                    GameId::Waiting => self.waiting.clone(),
                };
                c.seed = self.first_seed + i;
                c.probe.flow_directions = self.directions;
                runs.push(PlannedRun {
                    name: run_name(game, c.seed),
                    label: format!("{} s{}", game.key(), c.seed),
                    config: RunConfig::Flat(c),
                    needs: None,
                });
            }
        }
        Plan {
            report: REPORT,
            quick,
            settings: runs::toml_of(self),
            runs,
        }
    }
}

/// The runs of the plan, as the report reads them.
fn flows(cfg: &GradflowConfig, plan: &Plan, results: Vec<RunOutput>) -> GradflowRuns {
    let results: Vec<RunResult> = results.into_iter().map(RunOutput::into_flat).collect();
    let runs = plan
        .runs
        .iter()
        .zip(&results)
        .map(|(p, r)| {
            let game = GameId::ALL
                .into_iter()
                .find(|g| p.name == run_name(*g, r.config.seed))
                .expect("every planned run is of a game");
            SeedFlow::of(game, r)
        })
        .collect();
    GradflowRuns {
        cfg: cfg.clone(),
        runs,
    }
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    g: &GradflowRuns,
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(g, quick);
    write_toml(dir.join("config.toml"), &g.cfg)?;
    summary::lag_table(g).write_csv(dir.join("gradient_by_lag.csv"))?;
    summary::td_table(g).write_csv(dir.join("td_error_by_step.csv"))?;
    summary::jacobian_table(g).write_csv(dir.join("jacobian_norm.csv"))?;
    summary::totals_table(g).write_csv(dir.join("totals.csv"))?;
    summary::gates_table(g).write_csv(dir.join("gates.csv"))?;
    let figures = page::figures(g, &dir)?;
    write_file(
        dir.join("index.md"),
        page::index_md(g, &summary, &figures, runs).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_gradflow(opts: &GradflowOptions) -> Result<Outcome<Summary>> {
    let cfg = GradflowConfig::load_default()?.resolve(opts)?;
    let r = &opts.report;
    let plan = cfg.plan(r.quick);
    runs::execute(&plan, r, |results| {
        write_report(
            &flows(&cfg, &plan, results),
            &r.out,
            r.force,
            r.quick,
            &r.runs_dir(),
        )
    })
}

/// `dlg-analyze report gradflow --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let cfg: GradflowConfig = toml::Value::Table(m.settings.clone())
        .try_into()
        .map_err(|e| {
            Error::Other(format!(
                "{} settings: {e}",
                crate::report::atomic::RUNS_MANIFEST
            ))
        })?;
    let plan = cfg.plan(m.quick);
    crate::report::atomic::check_apart(out, runs)?;
    crate::report::atomic::check_writable(out, Output::Report(REPORT), force)?;
    let results = runs::load_runs(&plan, runs)?;
    write_report(&flows(&cfg, &plan, results), out, force, m.quick, runs)
}
