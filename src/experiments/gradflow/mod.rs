//! `dlg-analyze gradflow`: why the message gradients of the DLG are small, measured along
//! their path (the mechanism of the paper's Hypothesis 4, section 5.4). Flat DIAL on `dlg`
//! and `waiting` over seeds; at the checkpoints every message gradient is split by the loss
//! step whose TD error it carries (`probe::gradflow`), the TD errors are located, and the
//! receiver's hidden-state Jacobian is measured; a computed verdict names the factor. Two
//! controls: the long-term test with the DLG's recurrent cell (`matched_cell`), so that the
//! recurrence is compared with the same cell, and the lag sweep (`lag_sweep`), the long-term
//! test with its walk lengthened, which varies the lag between message and reward directly.

use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;
mod sweep;

pub use summary::{summarise, verdict, Summary};
pub use sweep::{LagFit, SweepRow};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{check_seeds, final_mean, test_points};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::learn::stop::RunSeconds;
use crate::probe::gradflow::FlowStats;
use crate::report::{write_file, write_toml, Output, StagedDir};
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
    /// Also run the long-term test with the DLG's recurrent cell (`waiting-matched-seed{s}`),
    /// and compare the receiver's recurrence on that pair.
    #[serde(default)]
    pub matched_cell: bool,
    /// The lag sweep: the long-term test with this many extra tiles in front of every lever
    /// (`extra_tiles`; `waiting-lag{k}-seed{s}`, the `waiting` runs where the config is theirs).
    #[serde(default)]
    pub lag_sweep: Vec<usize>,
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
    #[serde(default)]
    pub lag_sweep: Vec<usize>,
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

    /// The settings of `--config FILE`, or the built-in ones.
    pub fn load(opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, REPORT)?;
        Self::from_toml(&text, &origin)
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: GradflowConfig = super::scaffold::parse_settings(text, origin)?;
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
            self.lag_sweep = q.lag_sweep.clone();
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
        check_sweep(&self.lag_sweep, &self.waiting)?;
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

/// The lag sweep's extra tiles: ascending without repeats, each a valid `extra_tiles` of the
/// long-term test's config.
fn check_sweep(sweep: &[usize], waiting: &Config) -> Result<()> {
    if !sweep.windows(2).all(|w| w[0] < w[1]) {
        return Err(Error::config(
            "lag_sweep",
            format!("must be extra tiles sorted ascending without repeats, got {sweep:?}"),
        ));
    }
    for &k in sweep {
        let mut c = waiting.clone();
        c.extra_tiles = k;
        c.validate().map_err(|e| {
            Error::config(
                "lag_sweep",
                format!("{k} extra tiles do not give a valid long-term test: {e}"),
            )
        })?;
    }
    Ok(())
}

/// The series of the report: the two games, the long-term test with the DLG's cell, and the
/// long-term test with extra tiles (the lag sweep).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GameId {
    Dlg,
    Waiting,
    WaitingMatched,
    /// The long-term test with this many extra tiles (and its own config otherwise).
    WaitingLag(usize),
    /// The DLG with the long-term test's cell: with `WaitingMatched`, cell x game.
    DlgMatched,
    /// The long-term test with the DLG's cell and this many extra tiles.
    WaitingMatchedLag(usize),
}

impl GameId {
    /// The series compared checkpoint by checkpoint (the sweep has its own table).
    pub const MAIN: [GameId; 4] = [
        GameId::Dlg,
        GameId::DlgMatched,
        GameId::Waiting,
        GameId::WaitingMatched,
    ];

    pub fn key(self) -> String {
        match self {
            Self::Dlg => "dlg".into(),
            Self::Waiting => "waiting".into(),
            Self::WaitingMatched => "waiting-matched".into(),
            Self::WaitingLag(k) => format!("waiting-lag{k}"),
            Self::DlgMatched => "dlg-matched".into(),
            Self::WaitingMatchedLag(k) => format!("waiting-matched-lag{k}"),
        }
    }

    pub fn label(self) -> String {
        match self {
            Self::Dlg => "DLG".into(),
            Self::Waiting => "long-term test (waiting)".into(),
            Self::WaitingMatched => "long-term test, the DLG's cell".into(),
            Self::WaitingLag(k) => format!("long-term test, {k} extra tiles"),
            Self::DlgMatched => "DLG, the long-term test's cell".into(),
            Self::WaitingMatchedLag(k) => {
                format!("long-term test, the DLG's cell, {k} extra tiles")
            }
        }
    }
}

/// One trained seed of one series, with its checkpoint measurements.
#[derive(Debug, Clone, Serialize)]
pub struct SeedFlow {
    pub game: GameId,
    pub seed: u64,
    /// The run's `extra_tiles` (0 but in the lag sweep).
    pub extra_tiles: usize,
    pub checkpoints: Vec<(usize, FlowStats)>,
    /// Mean greedy test success of the last (up to) 5 tests.
    pub final_test_success: f64,
    /// Whether the final evaluation shows a protocol (`MessageEval::shows_protocol` against
    /// the game's no-communication floor); None without a final evaluation.
    pub shows_protocol: Option<bool>,
    pub seconds: RunSeconds,
}

/// All runs of the report.
pub struct GradflowRuns {
    pub cfg: GradflowConfig,
    pub runs: Vec<SeedFlow>,
}

impl SeedFlow {
    /// The flow measurements of a finished run of `game`.
    pub fn of(game: GameId, r: &RunResult) -> Self {
        let floor = r.config.floors().map(|f| f.no_comm);
        SeedFlow {
            game,
            seed: r.config.seed,
            extra_tiles: r.config.extra_tiles,
            checkpoints: r.flow.clone(),
            shows_protocol: r
                .final_eval
                .as_ref()
                .zip(floor)
                .map(|(f, floor)| f.shows_protocol(floor)),
            final_test_success: final_mean(&test_points(r), 5).unwrap_or(0.0),
            seconds: r.seconds,
        }
    }
}

fn run_name(game: GameId, seed: u64) -> String {
    format!("{}-seed{seed}", game.key())
}

impl GradflowConfig {
    /// The long-term test with the DLG's cell, when `matched_cell` asks for it and the cells
    /// differ.
    fn matched_config(&self) -> Option<Config> {
        (self.matched_cell && self.waiting.model.rnn != self.dlg.model.rnn).then(|| {
            let mut c = self.waiting.clone();
            c.model.rnn = self.dlg.model.rnn;
            c
        })
    }

    /// The series whose long-term test has the DLG's cell: the `waiting` runs themselves
    /// when the cells agree, the matched runs when they were asked for, else none.
    pub fn matched_series(&self) -> Option<GameId> {
        if self.waiting.model.rnn == self.dlg.model.rnn {
            Some(GameId::Waiting)
        } else {
            self.matched_cell.then_some(GameId::WaitingMatched)
        }
    }

    /// The DLG with the long-term test's cell, when the long-term test also runs with the
    /// DLG's (cell x game).
    fn dlg_matched_config(&self) -> Option<Config> {
        self.matched_config().map(|_| {
            let mut c = self.dlg.clone();
            c.model.rnn = self.waiting.model.rnn;
            c
        })
    }

    /// The cells of the lag sweep: the long-term test's own (`false`), and the DLG's
    /// (`true`) where the long-term test runs with it too.
    pub fn sweep_cells(&self) -> Vec<bool> {
        let mut v = vec![false];
        if self.matched_config().is_some() {
            v.push(true);
        }
        v
    }

    /// The long-term test with `k` extra tiles, all else as `waiting` (or, `matched`, as the
    /// long-term test with the DLG's cell).
    pub fn sweep_config(&self, k: usize, matched: bool) -> Config {
        let mut c = self.sweep_base(matched);
        c.extra_tiles = k;
        c
    }

    fn sweep_base(&self, matched: bool) -> Config {
        match matched.then(|| self.matched_config()).flatten() {
            Some(c) => c,
            None => self.waiting.clone(),
        }
    }

    /// The series of sweep point `k`: the `waiting` (`waiting-matched`) runs when its config
    /// is theirs.
    pub fn sweep_series(&self, k: usize, matched: bool) -> GameId {
        let same = self.sweep_config(k, matched) == self.sweep_base(matched);
        match (same, matched && self.matched_config().is_some()) {
            (true, false) => GameId::Waiting,
            (true, true) => GameId::WaitingMatched,
            (false, false) => GameId::WaitingLag(k),
            (false, true) => GameId::WaitingMatchedLag(k),
        }
    }

    /// Every run of the report in plan order, with its series: each series over the seeds,
    /// its checkpoints measuring the flow.
    fn planned(&self) -> Vec<(GameId, Config)> {
        let mut series = vec![
            (GameId::Dlg, self.dlg.clone()),
            (GameId::Waiting, self.waiting.clone()),
        ];
        series.extend(self.matched_config().map(|c| (GameId::WaitingMatched, c)));
        for &k in &self.lag_sweep {
            let id = self.sweep_series(k, false);
            if id != GameId::Waiting {
                series.push((id, self.sweep_config(k, false)));
            }
        }
        // Cell x game, and the sweep with the DLG's cell: after the series above, so that a
        // runs directory of fewer series keeps its runs.
        series.extend(self.dlg_matched_config().map(|c| (GameId::DlgMatched, c)));
        if self.matched_config().is_some() {
            for &k in &self.lag_sweep {
                let id = self.sweep_series(k, true);
                if id != GameId::WaitingMatched {
                    series.push((id, self.sweep_config(k, true)));
                }
            }
        }
        let mut out = Vec::new();
        for (id, base) in series {
            for i in 0..self.seeds as u64 {
                let mut c = base.clone();
                c.seed = self.first_seed + i;
                c.probe.flow_directions = self.directions;
                out.push((id, c));
            }
        }
        out
    }

    /// Every run of the report.
    pub fn plan(&self, quick: bool) -> Plan {
        let runs = self
            .planned()
            .into_iter()
            .map(|(id, c)| PlannedRun {
                name: run_name(id, c.seed),
                label: format!("{} s{}", id.key(), c.seed),
                config: RunConfig::Flat(c),
                needs: None,
            })
            .collect();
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
        .zip(cfg.planned())
        .zip(&results)
        .map(|((p, (game, _)), r)| {
            assert_eq!(p.name, run_name(game, r.config.seed), "runs in plan order");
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
    sweep::sweep_table(&summary.lag_sweep).write_csv(dir.join("lag_sweep.csv"))?;
    let figures = page::figures(g, &summary.lag_sweep, &dir)?;
    write_file(
        dir.join("index.md"),
        page::index_md(g, &summary, &figures, runs).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_gradflow(opts: &GradflowOptions) -> Result<Outcome<Summary>> {
    let cfg = GradflowConfig::load(&opts.report)?.resolve(opts)?;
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

/// The settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(GradflowConfig, Plan)> {
    let cfg: GradflowConfig = runs::settings_from(m.settings.clone())?;
    let plan = cfg.plan(m.quick);
    Ok((cfg, plan))
}

/// `dlg-analyze report gradflow --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let (cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    write_report(&flows(&cfg, &plan, results), out, force, m.quick, runs)
}
