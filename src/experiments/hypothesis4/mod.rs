//! `dlg-analyze hypothesis4`: the paper's Hypothesis 4 (section 5.4, Figures 4-6, Table 2),
//! measured. Flat DIAL on `dlg` (correct and paper routing) and on `waiting`, several seeds in
//! parallel; the report compares how often and how strongly gradients reach the messages, with
//! the paper's published points beside ours, and says in a computed verdict where we differ.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};

mod figures;
mod page;
mod summary;
mod table2;
mod verdict;

use crate::probe::step1::scatter_table;
pub use crate::probe::step1::{message_points, scatter_panels, MessagePoint};
use crate::report::rows::fig_table;
use figures::{at_checkpoint, panels_table};
pub use figures::{figure_panels, figure_rows, paper_points, success_panels, FigRow};
pub use page::baseline_json;
use page::index_md;
pub use summary::{summarise, ProtocolCount, ScopeRow, SeedRow, Summary};
use table2::code_table;
pub use table2::{code_rows, paper_code, CodeRow};
pub use verdict::{verdict, ScopeAt, SeedOutcome, SeriesOutcome, TestResult, VerdictInputs};

use super::sweep::{self, Job};
use crate::config::{Config, Routing};
use crate::error::{Error, Result};
use crate::probe::TrialRecord;
pub use crate::report::MeanStd;
use crate::report::{
    fmt_mean_std, line_figure, mean, mean_std, scatter_figure, welch_t_test, write_file,
    write_json, write_toml, LinePanel, Output, Series, SeriesStyle, StagedDir, TTest, Table,
};
use crate::run::{self, RunResult};

pub const ANALYSIS: &str = include_str!("../../../analyses/hypothesis4.toml");
const PAPER_FIG56: &str = include_str!("../../../fixtures/paper/shrinkingGrads_tidy.csv");

/// `analyses/hypothesis4.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H4Config {
    pub seeds: usize,
    pub first_seed: u64,
    pub fig4_success: f64,
    pub key_epochs: Vec<usize>,
    pub window: usize,
    /// Also run the long-term test with the DLG's recurrent cell, so that the magnitude
    /// comparison of the verdict compares like with like.
    pub matched_cell: bool,
    pub dlg: Config,
    pub waiting: Config,
    pub quick: QuickOverrides,
}

/// What `--quick` changes (both games).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub seeds: usize,
    pub key_epochs: Vec<usize>,
    pub epochs: usize,
    pub hidden: usize,
    pub probe_trials: usize,
    pub checkpoints: Vec<usize>,
}

/// Which routings of the DLG message gradients to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoutingChoice {
    Correct,
    Paper,
    Both,
}

impl RoutingChoice {
    pub fn parse(s: &str) -> Result<Self> {
        match (s, Routing::from_name(s)) {
            (_, Some(Routing::Correct)) => Ok(Self::Correct),
            (_, Some(Routing::Paper)) => Ok(Self::Paper),
            ("both", None) => Ok(Self::Both),
            (other, None) => Err(Error::config(
                "--routing",
                format!("must be one of correct, paper, both (got `{other}`)"),
            )),
        }
    }

    fn routings(self) -> Vec<Routing> {
        match self {
            Self::Correct => vec![Routing::Correct],
            Self::Paper => vec![Routing::Paper],
            Self::Both => vec![Routing::Correct, Routing::Paper],
        }
    }
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct H4Options {
    pub seeds: Option<usize>,
    /// DLG epochs (`--epochs`).
    pub epochs: Option<usize>,
    pub quick: bool,
    pub routing: RoutingChoice,
    pub out: PathBuf,
    pub jobs: usize,
    pub force: bool,
    pub quiet: bool,
}

impl H4Config {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hypothesis4.toml")
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: H4Config =
            toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.dlg.validate()?;
        cfg.waiting.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &H4Options) -> Result<Self> {
        if opts.quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            self.key_epochs = q.key_epochs.clone();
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
        if let Some(e) = opts.epochs {
            if e == 0 {
                return Err(Error::config("--epochs", "must be an integer >= 1"));
            }
            self.dlg.epochs = e;
            let ck = &mut self.dlg.probe.checkpoints;
            ck.retain(|&c| c <= e);
            if !ck.contains(&e) {
                ck.push(e);
            }
            let both = |k: &usize| {
                self.dlg.probe.checkpoints.contains(k) && self.waiting.probe.checkpoints.contains(k)
            };
            self.key_epochs.retain(both);
            if self.key_epochs.is_empty() {
                return Err(Error::config(
                    "--epochs",
                    format!(
                        "must leave a checkpoint of both games as key epoch (the long-term test's: {:?})",
                        self.waiting.probe.checkpoints
                    ),
                ));
            }
        }
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        for c in [&self.dlg, &self.waiting] {
            c.validate()?;
            for &k in &self.key_epochs {
                if !c.probe.checkpoints.contains(&k) {
                    return Err(Error::config(
                        "key_epochs",
                        format!(
                            "epoch {k} must be one of the checkpoints of {} ({:?})",
                            c.game.name(),
                            c.probe.checkpoints
                        ),
                    ));
                }
            }
        }
        Ok(self)
    }
}

/// A series of runs: one game with one routing, over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SeriesId {
    DlgCorrect,
    DlgPaper,
    /// The long-term test with its own (the paper's) cell.
    Waiting,
    /// The long-term test with the DLG's cell (`matched_cell`).
    WaitingMatched,
}

impl SeriesId {
    pub fn key(self) -> &'static str {
        match self {
            Self::DlgCorrect => "dlg-correct",
            Self::DlgPaper => "dlg-paper",
            Self::Waiting => "waiting",
            Self::WaitingMatched => "waiting-matched",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::DlgCorrect => "DLG, correct routing",
            Self::DlgPaper => "DLG, paper's routing",
            Self::Waiting => "long-term test (waiting)",
            Self::WaitingMatched => "long-term test, the DLG's cell",
        }
    }

    fn color(self) -> usize {
        match self {
            Self::DlgCorrect => 0,
            Self::DlgPaper => 3,
            Self::Waiting => 2,
            Self::WaitingMatched => 5,
        }
    }
}

/// All runs of the report.
pub struct H4Runs {
    pub cfg: H4Config,
    pub seeds: Vec<u64>,
    pub runs: BTreeMap<SeriesId, Vec<RunResult>>,
    /// Per seed: the epoch at which `waiting` first reached `fig4_success` (None: never).
    pub fig4_epochs: BTreeMap<u64, Option<usize>>,
    pub wall_seconds: f64,
}

/// Per seed, the Figure-4 epoch found by its `waiting` run (None: never reached), with a
/// condition variable so that the DLG run of the same seed can wait for it.
type Fig4Epochs = (Mutex<HashMap<u64, Option<usize>>>, Condvar);

/// One row of the paper's Figure 5/6 data: epochs, DLG non-zero ratio, DLG mean magnitude,
/// long-term test mean magnitude.
pub type PaperPoint = (f64, Option<f64>, Option<f64>, Option<f64>);

/// Train every run of the report, seeds in parallel.
pub fn train_all(cfg: &H4Config, opts: &H4Options) -> Result<H4Runs> {
    let start = Instant::now();
    let seeds: Vec<u64> = (0..cfg.seeds as u64).map(|i| cfg.first_seed + i).collect();
    // waiting publishes its Figure-4 epoch per seed; the correct-routing DLG run of the same
    // seed is probed at that epoch too ("also for dlg at the same epoch").
    let fig4: Arc<Fig4Epochs> = Arc::default();
    let mut jobs: Vec<Job> = Vec::new();
    let mut order: Vec<SeriesId> = Vec::new();
    for &seed in &seeds {
        let mut w = cfg.waiting.clone();
        w.seed = seed;
        w.probe.at_test_success = Some(cfg.fig4_success);
        let f = fig4.clone();
        jobs.push(Job {
            label: format!("waiting s{seed}"),
            config: Box::new(move || Ok(w)),
            on_done: Some(Box::new(move |r: Option<&RunResult>| {
                let (m, cv) = &*f;
                m.lock()
                    .expect("fig4")
                    .insert(seed, r.and_then(|r| r.success_probe_epoch));
                cv.notify_all();
            })),
        });
        order.push(SeriesId::Waiting);
    }
    if cfg.matched_cell && cfg.waiting.model.rnn != cfg.dlg.model.rnn {
        for &seed in &seeds {
            let mut w = cfg.waiting.clone();
            w.seed = seed;
            w.model.rnn = cfg.dlg.model.rnn;
            jobs.push(Job {
                label: format!("waiting-matched s{seed}"),
                config: Box::new(move || Ok(w)),
                on_done: None,
            });
            order.push(SeriesId::WaitingMatched);
        }
    }
    for routing in opts.routing.routings() {
        for &seed in &seeds {
            let mut d = cfg.dlg.clone();
            d.seed = seed;
            d.train.routing = routing;
            let (id, label) = match routing {
                Routing::Correct => (SeriesId::DlgCorrect, format!("dlg s{seed}")),
                Routing::Paper => (SeriesId::DlgPaper, format!("dlg-paper s{seed}")),
            };
            let f = fig4.clone();
            let config: Box<dyn FnOnce() -> Result<Config> + Send> = if routing == Routing::Correct
            {
                Box::new(move || {
                    let (m, cv) = &*f;
                    let mut map = m.lock().expect("fig4");
                    while !map.contains_key(&seed) {
                        map = cv.wait(map).expect("fig4");
                    }
                    if let Some(Some(e)) = map.get(&seed) {
                        if *e <= d.epochs && !d.probe.checkpoints.contains(e) {
                            d.probe.checkpoints.push(*e);
                            // Checkpoints must be sorted (Config::validate).
                            d.probe.checkpoints.sort_unstable();
                        }
                    }
                    Ok(d)
                })
            } else {
                Box::new(move || Ok(d))
            };
            jobs.push(Job {
                label,
                config,
                on_done: None,
            });
            order.push(id);
        }
    }
    let results = sweep::run_jobs(jobs, sweep::workers(opts.jobs), opts.quiet)?;
    let mut runs: BTreeMap<SeriesId, Vec<RunResult>> = BTreeMap::new();
    for (id, r) in order.into_iter().zip(results) {
        runs.entry(id).or_default().push(r);
    }
    let fig4_epochs = runs
        .get(&SeriesId::Waiting)
        .map(|rs| {
            rs.iter()
                .map(|r| (r.config.seed, r.success_probe_epoch))
                .collect()
        })
        .unwrap_or_default();
    Ok(H4Runs {
        cfg: cfg.clone(),
        seeds,
        runs,
        fig4_epochs,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(h: &H4Runs, opts: &H4Options) -> Result<Summary> {
    let staged = StagedDir::new(&opts.out, Output::Report("hypothesis4"), opts.force)?;
    let dir = staged.path().to_path_buf();
    let scope = summary::scope_rows(h);
    let summary = summary::summarise_scope(h, &scope, opts.quick);
    write_toml(dir.join("config.toml"), &h.cfg)?;

    summary::seeds_table(&summary.seed_rows).write_csv(dir.join("seeds.csv"))?;
    summary::scope_table(&scope).write_csv(dir.join("paper_scope.csv"))?;
    summary::send_steps_table(h).write_csv(dir.join("send_steps.csv"))?;

    let mut figures: Vec<(&str, &str)> = Vec::new();
    let curves = success_panels(h, &summary.floors);
    panels_table(&curves).write_csv(dir.join("learning_curves.csv"))?;
    line_figure(
        dir.join("learning_curves.png"),
        "Greedy test success against the exact success bars",
        &curves,
    )?;
    figures.push((
        "learning_curves",
        "Learning curves: greedy test success, with pull on arrival, the no-communication floor and the oracle",
    ));
    for (magnitude, file, title) in [
        (
            false,
            "fig5_nonzero_fraction",
            "Figure 5: share of non-zero gradients reaching the communication",
        ),
        (
            true,
            "fig6_mean_nonzero_gradient",
            "Figure 6: average magnitude of the non-zero message gradients (log axis)",
        ),
    ] {
        let rows = figure_rows(h, &scope, magnitude);
        fig_table(&rows, magnitude).write_csv(dir.join(format!("{file}.csv")))?;
        let panels = figure_panels(&rows, magnitude);
        crate::report::line_figure_grid(dir.join(format!("{file}.png")), title, &panels, 2)?;
        figures.push((file, title));
    }

    // Figure 4 at the first seed whose waiting run reached the success level.
    let fig4_note;
    let chosen = h.fig4_epochs.iter().find_map(|(s, e)| e.map(|e| (*s, e)));
    match chosen {
        Some((seed, epoch)) => {
            for (id, file) in [
                (SeriesId::Waiting, "fig4_message_scatter"),
                (SeriesId::DlgCorrect, "fig4_message_scatter_dlg"),
            ] {
                let Some(run) = h
                    .runs
                    .get(&id)
                    .and_then(|rs| rs.iter().find(|r| r.config.seed == seed))
                else {
                    continue;
                };
                let pts = message_points(&run.probe_records, epoch);
                scatter_table(&pts, id.key(), seed, epoch)
                    .write_csv(dir.join(format!("{file}.csv")))?;
                let title = format!(
                    "Figure 4: step-1 messages of {} (seed {seed}, epoch {epoch}); arrows: -mean gradient",
                    id.label()
                );
                scatter_figure(
                    dir.join(format!("{file}.png")),
                    &title,
                    &scatter_panels(&pts),
                    3,
                )?;
            }
            fig4_note = format!(
                "Figure 4 shows seed {seed} at epoch {epoch}, where its long-term test first reached {:.0} % greedy test success (the paper: 80 % after 1600 epochs), and the DLG run (correct routing) of the same seed at the same epoch. Points are the sender's pre-noise logits of bits 1 and 2; ellipses one standard deviation; arrows the negative mean gradient (the direction the receiver's loss pushes the message).",
                h.cfg.fig4_success * 100.0
            );
            figures.push((
                "fig4_message_scatter",
                "Figure 4: messages and their gradients, long-term test",
            ));
            if h.runs.contains_key(&SeriesId::DlgCorrect) {
                figures.push((
                    "fig4_message_scatter_dlg",
                    "Figure 4 (DLG): messages and their gradients at the same epoch",
                ));
            }
        }
        None => {
            fig4_note = format!(
                "No `waiting` run reached {:.0} % test success, so Figure 4 was not drawn.",
                h.cfg.fig4_success * 100.0
            );
        }
    }

    let mut codes = Vec::new();
    for (id, game) in [
        (SeriesId::Waiting, "waiting"),
        (SeriesId::DlgCorrect, "dlg"),
    ] {
        if let Some(rs) = h.runs.get(&id) {
            codes.extend(code_rows(game, rs));
        }
    }
    code_table(&codes).write_csv(dir.join("table2_converged_messages.csv"))?;

    // The runs themselves (large per-trial tables only for the epochs the report shows).
    for (id, rs) in &h.runs {
        for r in rs {
            let rd = dir
                .join("runs")
                .join(format!("{}-seed{}", id.key(), r.config.seed));
            std::fs::create_dir_all(&rd).map_err(|e| Error::io(&rd, e))?;
            let keep: Vec<usize> = [
                Some(r.config.epochs),
                h.fig4_epochs.get(&r.config.seed).copied().flatten(),
            ]
            .into_iter()
            .flatten()
            .collect();
            let trimmed = RunResult {
                config: r.config.clone(),
                epochs: r.epochs.clone(),
                probe_summaries: r.probe_summaries.clone(),
                probe_records: r
                    .probe_records
                    .iter()
                    .filter(|x| keep.contains(&x.epoch))
                    .cloned()
                    .collect(),
                wall_seconds: r.wall_seconds,
                train_seconds: r.train_seconds,
                success_probe_epoch: r.success_probe_epoch,
                message_evals: r.message_evals.clone(),
                final_eval: r.final_eval.clone(),
            };
            run::write_run_files(&rd, id.key(), &trimmed)?;
        }
    }

    write_file(
        dir.join("index.md"),
        index_md(h, &summary, &codes, &fig4_note, &figures).as_bytes(),
    )?;
    write_file(
        dir.join("findings.md"),
        page::findings_md(h, &summary).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve, train, write.
pub fn run_hypothesis4(opts: &H4Options) -> Result<Summary> {
    let cfg = H4Config::load_default()?.resolve(opts)?;
    check_writable(&opts.out, opts.force)?;
    let runs = train_all(&cfg, opts)?;
    write_report(&runs, opts)
}

/// Fail before hours of training if the report could not be written.
pub fn check_writable(out: &Path, force: bool) -> Result<()> {
    crate::report::atomic::check_writable(out, Output::Report("hypothesis4"), force)
}
