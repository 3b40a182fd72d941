//! `dlg-analyze gradflow`: why the message gradients of the DLG are small, measured along
//! their path (the mechanism of the paper's Hypothesis 4, section 5.4). Flat DIAL on `dlg`
//! and `waiting` over seeds; at the checkpoints every message gradient is split by the loss
//! step whose TD error it carries (`probe::gradflow`), the TD errors are located, and the
//! receiver's hidden-state Jacobian is measured; a computed verdict names the factor.

use std::path::PathBuf;
use std::time::Instant;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use summary::{summarise, verdict, Summary};

use super::sweep::{self, Task};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::learn::Trainer;
use crate::probe::gradflow::FlowStats;
use crate::report::{write_file, write_json, write_toml, Output, StagedDir};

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
    pub seeds: Option<usize>,
    pub quick: bool,
    pub out: PathBuf,
    pub jobs: usize,
    pub force: bool,
    pub quiet: bool,
}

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

    /// Apply `--quick` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &GradflowOptions) -> Result<Self> {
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
        if let Some(s) = opts.seeds {
            self.seeds = s;
        }
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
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
    pub wall_seconds: f64,
}

/// Train `cfg` and measure the gradient flow at its checkpoints.
pub fn train_seed(
    game: GameId,
    cfg: &Config,
    directions: usize,
    tick: sweep::Tick<'_>,
) -> Result<SeedFlow> {
    let start = Instant::now();
    let mut trainer = Trainer::new(cfg)?;
    let mut checkpoints = Vec::new();
    let mut tests = Vec::new();
    let probe = |t: &mut Trainer, out: &mut Vec<(usize, FlowStats)>| -> Result<()> {
        if cfg.probe.checkpoints.contains(&t.epoch) {
            out.push((t.epoch, t.probe_flow(cfg.probe.probe_trials, directions)?));
        }
        Ok(())
    };
    probe(&mut trainer, &mut checkpoints)?;
    while trainer.epoch < cfg.epochs {
        trainer.train_epoch()?;
        let test = if trainer.epoch.is_multiple_of(cfg.train.test_every) {
            let te = trainer.test()?;
            trainer.after_test(te);
            tests.push(te);
            Some(te)
        } else {
            None
        };
        tick(test);
        probe(&mut trainer, &mut checkpoints)?;
    }
    let last = &tests[tests.len().saturating_sub(5)..];
    Ok(SeedFlow {
        game,
        seed: cfg.seed,
        checkpoints,
        final_test_success: if last.is_empty() {
            0.0
        } else {
            last.iter().sum::<f64>() / last.len() as f64
        },
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Train every run, seeds in parallel.
pub fn train_all(cfg: &GradflowConfig, opts: &GradflowOptions) -> Result<GradflowRuns> {
    let start = Instant::now();
    let mut tasks: Vec<Task<'_, SeedFlow>> = Vec::new();
    for game in GameId::ALL {
        for i in 0..cfg.seeds as u64 {
            let mut c = match game {
                GameId::Dlg => cfg.dlg.clone(),
                GameId::Waiting => cfg.waiting.clone(),
            };
            c.seed = cfg.first_seed + i;
            let directions = cfg.directions;
            tasks.push(Task {
                label: format!("{} s{}", game.key(), c.seed),
                epochs: c.epochs,
                work: Box::new(move |tick| train_seed(game, &c, directions, tick)),
            });
        }
    }
    let runs = sweep::run_tasks(tasks, sweep::workers(opts.jobs), opts.quiet)?;
    Ok(GradflowRuns {
        cfg: cfg.clone(),
        runs,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(g: &GradflowRuns, opts: &GradflowOptions) -> Result<Summary> {
    let staged = StagedDir::new(&opts.out, Output::Report("gradflow"), opts.force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(g, opts.quick);
    write_toml(dir.join("config.toml"), &g.cfg)?;
    summary::lag_table(g).write_csv(dir.join("gradient_by_lag.csv"))?;
    summary::td_table(g).write_csv(dir.join("td_error_by_step.csv"))?;
    summary::jacobian_table(g).write_csv(dir.join("jacobian_norm.csv"))?;
    summary::totals_table(g).write_csv(dir.join("totals.csv"))?;
    summary::gates_table(g).write_csv(dir.join("gates.csv"))?;
    let figures = page::figures(g, &dir)?;
    write_file(
        dir.join("index.md"),
        page::index_md(g, &summary, &figures).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve, train, write.
pub fn run_gradflow(opts: &GradflowOptions) -> Result<Summary> {
    let cfg = GradflowConfig::load_default()?.resolve(opts)?;
    // Fail before training if the report could not be written.
    crate::report::atomic::check_writable(&opts.out, Output::Report("gradflow"), opts.force)?;
    let runs = train_all(&cfg, opts)?;
    write_report(&runs, opts)
}
