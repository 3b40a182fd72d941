//! `dlg-analyze hypothesis1`: the paper's Hypothesis 1 (section 4.2.1, 5.1, Table 1), "the
//! sub-tasks are learnable". A sweep of RNN size x layers x seeds over the derived games a)
//! no-limit, b) memory and c) waiting; each cell is one run of the report's plan
//! (`experiments::runs`) with its own run directory, trained here (`--jobs`) or written out as
//! `dlg-analyze train` commands (`--emit-jobs`) for a cluster, and reported afterwards from the
//! runs directory (`dlg-analyze report hypothesis1 --runs DIR`, or `collect DIR`), also from
//! part of the grid. Finished run directories are never redone.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use page::write_report;
pub use summary::{
    first_reaching, ours, paper_table1, summarise, CellStats, DamagedRun, Summary, Table1Row,
};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig};
use crate::analyses;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::report::Output;
use crate::run::RunResult;

pub const ANALYSIS: &str = include_str!("../../../analyses/hypothesis1.toml");
/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "hypothesis1";

/// `analyses/hypothesis1.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H1Config {
    pub seeds: usize,
    pub first_seed: u64,
    pub success_level: f64,
    /// Tests averaged for the success criterion (and the stop rule).
    pub success_window: usize,
    pub stop_patience: usize,
    pub hidden: Vec<usize>,
    pub layers: Vec<usize>,
    pub window: usize,
    pub games: Vec<GameSweep>,
    pub quick: H1Quick,
}

/// One game of the sweep: a named analysis, its epoch budget and extra overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GameSweep {
    pub analysis: String,
    pub epochs: usize,
    #[serde(default)]
    pub set: Vec<String>,
}

/// What `--quick` changes (every game).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H1Quick {
    pub seeds: usize,
    pub hidden: Vec<usize>,
    pub layers: Vec<usize>,
    pub stop_patience: usize,
    pub epochs: usize,
    #[serde(default)]
    pub set: Vec<String>,
}

/// Settings of one invocation, after flags are applied (`--set` keys are paths into
/// `analyses/hypothesis1.toml`, e.g. `hidden=[16, 64]` or `stop_patience=50`).
#[derive(Debug, Clone)]
pub struct H1Options {
    pub report: ReportOptions,
}

/// The sweep a report is built for: its resolved settings, and whether it is the quick one.
#[derive(Debug, Clone, PartialEq)]
pub struct H1Sweep {
    pub quick: bool,
    pub settings: H1Config,
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Cell {
    pub game: String,
    pub hidden: usize,
    pub layers: usize,
    pub seed: u64,
}

impl Cell {
    /// The run directory's name inside the runs directory.
    pub fn dir_name(&self) -> String {
        format!(
            "{}-h{}-l{}-seed{}",
            self.game, self.hidden, self.layers, self.seed
        )
    }

    /// The configuration (game, size, layers) this run is a seed of.
    pub fn net(&self) -> (String, usize, usize) {
        (self.game.clone(), self.hidden, self.layers)
    }
}

impl H1Config {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hypothesis1.toml")
    }

    /// The settings of `--config FILE`, or the built-in ones.
    pub fn load(opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, REPORT)?;
        Self::from_toml(&text, &origin)
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: H1Config = super::scaffold::parse_settings(text, origin)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, quick: bool, sets: &[String], seeds: Option<usize>) -> Result<Self> {
        if quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            self.hidden = q.hidden.clone();
            self.layers = q.layers.clone();
            self.stop_patience = q.stop_patience;
            for g in &mut self.games {
                g.epochs = q.epochs;
                g.set.extend(q.set.iter().cloned());
            }
        }
        self = crate::config::with_sets(&self, sets)?;
        if let Some(s) = seeds {
            self.seeds = s;
        }
        self.validate()?;
        Ok(self)
    }

    /// Check every value, and that every cell's training config can be built.
    pub fn validate(&self) -> Result<()> {
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("seeds", "must be an integer in 1..=1000"));
        }
        if !(self.success_level > 0.0 && self.success_level <= 1.0) {
            return Err(Error::config("success_level", "must be in (0, 1]"));
        }
        if self.success_window == 0 || self.success_window > 1000 {
            return Err(Error::config(
                "success_window",
                "must be an integer in 1..=1000",
            ));
        }
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        for (field, v) in [("hidden", &self.hidden), ("layers", &self.layers)] {
            let distinct: BTreeSet<_> = v.iter().collect();
            if v.is_empty() || distinct.len() != v.len() {
                return Err(Error::config(
                    field,
                    "must be a non-empty list without repeats",
                ));
            }
        }
        let names: BTreeSet<&str> = self.games.iter().map(|g| g.analysis.as_str()).collect();
        if self.games.is_empty() || names.len() != self.games.len() {
            return Err(Error::config(
                "games",
                "must list at least one analysis, each once",
            ));
        }
        for g in &self.games {
            if g.epochs == 0 {
                return Err(Error::config(
                    format!("games.{}.epochs", g.analysis),
                    "must be at least 1",
                ));
            }
        }
        // The corner cells catch a bad analysis name, override or size before any work.
        for g in &self.games {
            for &h in [self.hidden.iter().min(), self.hidden.iter().max()]
                .iter()
                .flatten()
            {
                for &l in &self.layers {
                    self.cell_config(&Cell {
                        game: g.analysis.clone(),
                        hidden: *h,
                        layers: l,
                        seed: self.first_seed,
                    })?;
                }
            }
        }
        Ok(())
    }

    pub fn seeds(&self) -> Vec<u64> {
        (0..self.seeds as u64)
            .map(|i| self.first_seed.wrapping_add(i))
            .collect()
    }

    /// Every run: games in order, then layers, RNN size and seed.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for g in &self.games {
            for &l in &self.layers {
                for &h in &self.hidden {
                    for s in self.seeds() {
                        out.push(Cell {
                            game: g.analysis.clone(),
                            hidden: h,
                            layers: l,
                            seed: s,
                        });
                    }
                }
            }
        }
        out
    }

    pub fn game(&self, analysis: &str) -> Option<&GameSweep> {
        self.games.iter().find(|g| g.analysis == analysis)
    }

    /// The `--set` overrides of a cell, in the order `train` applies them.
    pub fn cell_sets(&self, cell: &Cell) -> Vec<String> {
        let mut sets = vec![
            format!("model.hidden={}", cell.hidden),
            format!("model.layers={}", cell.layers),
            format!("train.stop_at_success={}", self.success_level),
            format!("train.stop_window={}", self.success_window),
            format!("train.stop_patience={}", self.stop_patience),
            // No gradient probes: the sweep only needs the test curve.
            "probe.checkpoints=[]".to_string(),
        ];
        if let Some(g) = self.game(&cell.game) {
            sets.extend(g.set.iter().cloned());
        }
        sets
    }

    fn epochs_of(&self, cell: &Cell) -> usize {
        self.game(&cell.game).map_or(0, |g| g.epochs)
    }

    /// The training config of a cell, built exactly as `dlg-analyze train` builds it from the
    /// cell's command line (analysis, then --seed, --epochs, --set).
    pub fn cell_config(&self, cell: &Cell) -> Result<Config> {
        let (_, mut cfg) = analyses::load(&cell.game)?;
        cfg.seed = cell.seed;
        let e = self.epochs_of(cell);
        cfg.epochs = e;
        cfg.probe.checkpoints.retain(|&c| c <= e);
        let cfg = cfg.with_overrides(&self.cell_sets(cell))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Every run in training order: the biggest networks and budgets first, so that the small
    /// ones fill the gaps (`runs::ensure_runs` trains in plan order).
    pub fn plan_cells(&self) -> Vec<Cell> {
        let mut cells = self.cells();
        cells.sort_by_key(|c| {
            (
                std::cmp::Reverse(c.hidden * c.hidden * c.layers * self.epochs_of(c)),
                c.clone(),
            )
        });
        cells
    }

    /// The plan: one run per cell, named by [`Cell::dir_name`], in [`Self::plan_cells`] order.
    pub fn plan(&self, quick: bool) -> Result<Plan> {
        let runs = self
            .plan_cells()
            .iter()
            .map(|c| {
                Ok(PlannedRun {
                    name: c.dir_name(),
                    label: format!("{} h{} l{} s{}", c.game, c.hidden, c.layers, c.seed),
                    config: RunConfig::Flat(self.cell_config(c)?),
                    needs: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Plan {
            report: REPORT,
            quick,
            settings: runs::toml_of(self),
            runs,
        })
    }

    /// The settings the `sweep.toml` of the runs directory `runs` holds.
    pub fn from_settings(settings: &toml::Table, runs: &Path) -> Result<Self> {
        let cfg: Self = toml::Value::Table(settings.clone())
            .try_into()
            .map_err(|e| {
                Error::config(
                    format!(
                        "{}: settings",
                        runs.join(crate::report::atomic::RUNS_MANIFEST).display()
                    ),
                    format!(
                        "are no `{REPORT}` settings of this version ({}); use a new --runs directory",
                        runs::one_line(&e.to_string())
                    ),
                )
            })?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// A runs directory's content as the report reads it.
pub struct H1Runs {
    /// The finished runs, in plan order.
    pub done: Vec<(Cell, RunResult)>,
    pub missing: Vec<Cell>,
    /// Cells whose run directory is damaged, with the reason.
    pub damaged: Vec<(Cell, String)>,
    /// Directories in the runs directory that are no cell of the sweep.
    pub strays: Vec<String>,
}

impl H1Runs {
    /// The runs directory's findings by cell; missing and damaged cells in the order of
    /// [`H1Config::cells`].
    fn of(settings: &H1Config, found: runs::RunsFound) -> Self {
        let plan_cells = settings.plan_cells();
        let rank: BTreeMap<String, (usize, Cell)> = settings
            .cells()
            .into_iter()
            .enumerate()
            .map(|(i, c)| (c.dir_name(), (i, c)))
            .collect();
        let mut missing: Vec<&(usize, Cell)> =
            found.missing.iter().map(|n| &rank[n.as_str()]).collect();
        missing.sort_by_key(|(i, _)| *i);
        let mut damaged: Vec<(&(usize, Cell), String)> = found
            .damaged
            .into_iter()
            .map(|(n, why)| (&rank[n.as_str()], why))
            .collect();
        damaged.sort_by_key(|((i, _), _)| *i);
        Self {
            done: found
                .done
                .into_iter()
                .map(|(i, r)| (plan_cells[i].clone(), r.into_flat()))
                .collect(),
            missing: missing.into_iter().map(|(_, c)| c.clone()).collect(),
            damaged: damaged
                .into_iter()
                .map(|((_, c), why)| (c.clone(), why))
                .collect(),
            strays: found.strays,
        }
    }
}

/// The whole command: resolve, then emit the unfinished runs as commands, or train them here
/// (each written to its run directory as soon as it ends) and write the report. Everything
/// that could refuse the command is checked before any training.
pub fn run_hypothesis1(opts: &H1Options) -> Result<Outcome<Summary>> {
    let r = &opts.report;
    let settings = H1Config::load(r)?.resolve(r.quick, &r.sets, r.seeds)?;
    let plan = settings.plan(r.quick)?;
    let sweep = H1Sweep {
        quick: r.quick,
        settings,
    };
    let runs_dir = r.runs_dir();
    runs::execute(&plan, r, |results| {
        let found = runs::RunsFound {
            done: results.into_iter().enumerate().collect(),
            missing: Vec::new(),
            damaged: Vec::new(),
            strays: runs::strays(&plan, &runs_dir),
        };
        write_report(
            &sweep,
            &runs_dir,
            &H1Runs::of(&sweep.settings, found),
            &r.out,
            r.force,
        )
    })
}

/// The settings and plan of the runs directory `runs` (its `sweep.toml`, `m`).
pub fn planned(m: &Manifest, runs: &Path) -> Result<(H1Config, Plan)> {
    if m.sweep != REPORT {
        return Err(Error::config(
            format!(
                "{}: sweep",
                runs.join(crate::report::atomic::RUNS_MANIFEST).display()
            ),
            format!("must be `{REPORT}`, not `{}`", m.sweep),
        ));
    }
    let settings = H1Config::from_settings(&m.settings, runs)?;
    let plan = settings.plan(m.quick)?;
    Ok((settings, plan))
}

/// `dlg-analyze report hypothesis1 --runs DIR` (also `dlg-analyze collect DIR`): the report
/// from the finished run directories in `runs`; cells without one are reported as missing,
/// damaged ones as damaged, and neither is counted.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let (settings, plan) = planned(m, runs)?;
    crate::report::atomic::check_apart(out, runs)?;
    check_writable(out, force)?;
    let found = runs::scan_runs(&plan, runs)?;
    let sweep = H1Sweep {
        quick: m.quick,
        settings,
    };
    let found = H1Runs::of(&sweep.settings, found);
    write_report(&sweep, runs, &found, out, force)
}

/// Fail before hours of training if the report could not be written.
pub fn check_writable(out: &Path, force: bool) -> Result<()> {
    crate::report::atomic::check_writable(out, Output::Report(REPORT), force)
}
