//! `dlg-analyze hypothesis4`: the paper's Hypothesis 4 (section 5.4, Figures 4-6, Table 2),
//! measured. Flat DIAL on `dlg` (correct and paper routing) and on `waiting`, several seeds in
//! parallel; the report compares how often and how strongly gradients reach the messages, with
//! the paper's published points beside ours, and says in a computed verdict where we differ.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

mod batch_copies;
mod diagnostic;
mod figures;
mod inputs;
mod matched;
mod page;
mod summary;
mod table2;
mod training;
mod verdict;

use crate::probe::step1::scatter_table;
pub use crate::probe::step1::{message_points, scatter_panels, MessagePoint};
use crate::report::rows::fig_table;
pub use batch_copies::{BatchCopies, CopyRow};
use figures::at_checkpoint;
pub use figures::{figure_panels, figure_rows, paper_points, success_panels, FigRow};
pub use inputs::{InputGradientRuns, InputRow};

use page::index_md;
pub use summary::{summarise, ProtocolCount, ScopeRow, SeedRow, Summary};
use table2::code_table;
pub use table2::{code_rows, paper_code, CodeRow};
pub use verdict::{verdict, ScopeAt, SeedOutcome, SeriesOutcome, TestResult, VerdictInputs};

use super::runs::{
    self, Manifest, Need, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput,
};
use super::scaffold::{apply_flags, check_seeds, seed_list};
use super::sensitivity::{arms_of, Arm, SensitivityConfig};
use crate::config::{Config, OptimizerKind, Routing};
use crate::error::{Error, Result};
use crate::learn::stop::RunSeconds;
use crate::probe::TrialRecord;
pub use crate::report::MeanStd;
use crate::report::{
    fmt_mean_std, line_figure_grid, mean, mean_std, scatter_figure, welch_t_test, write_file,
    write_toml, LinePanel, Output, Series, SeriesStyle, StagedDir, TTest, Table,
};
use crate::run::{self, RunResult};

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "hypothesis4";

pub const ANALYSIS: &str = include_str!("../../../analyses/hypothesis4.toml");
/// The paper's own settings (`--settings paper`).
pub const PAPER_ANALYSIS: &str = include_str!("../../../analyses/hypothesis4-paper.toml");
const PAPER_FIG56: &str = include_str!("../../../fixtures/paper/shrinkingGrads_tidy.csv");

/// `analyses/hypothesis4.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H4Config {
    /// The report's directory name (`reports/NAME`): one per settings file, so that the
    /// reports of two settings never replace each other.
    #[serde(default = "default_report_name")]
    pub report_name: String,
    /// A second arm of each DLG series with this optimiser instead of `dlg.train.optimizer`.
    #[serde(default)]
    pub alt_optimizer: Option<OptimizerKind>,
    /// The robustness section: the correct-routing DLG changed one setting at a time
    /// (`KEY=VALUE` each, as `dlg-analyze sensitivity --vary`), over the report's seeds.
    #[serde(default)]
    pub robustness: Vec<String>,
    /// Seeds per robustness variant (the first ones of the report's; default: all of them).
    /// The base keeps all the report's seeds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robustness_seeds: Option<usize>,
    /// Runs that probe the same weights with ordinary batches and with the reference code's
    /// batch copies (off by default).
    #[serde(default, skip_serializing_if = "BatchCopies::is_off")]
    pub batch_copies: BatchCopies,
    /// Runs that record the gradient at every input of every step at the key epochs (off by
    /// default).
    #[serde(default, skip_serializing_if = "InputGradientRuns::is_off")]
    pub input_gradients: InputGradientRuns,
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

fn default_report_name() -> String {
    REPORT.into()
}

/// Which built-in settings the report runs (`--settings`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum H4Settings {
    /// `analyses/hypothesis4.toml`: GRU-128, sized to run in minutes.
    #[default]
    Default,
    /// `analyses/hypothesis4-paper.toml`: the paper's networks and hyperparameters.
    Paper,
}

impl H4Settings {
    /// The name of the built-in settings file (`analyses/NAME.toml`).
    pub fn file(self) -> &'static str {
        match self {
            Self::Default => "hypothesis4",
            Self::Paper => "hypothesis4-paper",
        }
    }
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

/// Which routings of the DLG message gradients to run (`--routing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum RoutingChoice {
    Correct,
    Paper,
    Both,
}

impl RoutingChoice {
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
    pub report: ReportOptions,
    /// DLG epochs (`--epochs`).
    pub epochs: Option<usize>,
    pub routing: RoutingChoice,
    pub settings: H4Settings,
}

impl H4Config {
    pub fn load_default() -> Result<Self> {
        Self::load_builtin(H4Settings::Default)
    }

    /// Built-in settings.
    pub fn load_builtin(settings: H4Settings) -> Result<Self> {
        Self::from_toml(
            crate::analyses::builtin(settings.file()).expect("built in"),
            &format!("analyses/{}.toml", settings.file()),
        )
    }

    /// The settings of `--config FILE`, or the built-in ones of `settings`.
    pub fn load(settings: H4Settings, opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, settings.file())?;
        Self::from_toml(&text, &origin)
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: H4Config = super::scaffold::parse_settings(text, origin)?;
        cfg.dlg.validate()?;
        cfg.waiting.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick`, `--set`, `--seeds` and `--epochs`, then check.
    pub fn resolve(mut self, opts: &H4Options) -> Result<Self> {
        self = apply_flags(
            self,
            &opts.report,
            |cfg| {
                let q = cfg.quick.clone();
                cfg.seeds = q.seeds;
                cfg.key_epochs = q.key_epochs.clone();
                for c in [&mut cfg.dlg, &mut cfg.waiting] {
                    c.epochs = q.epochs;
                    c.model.hidden = q.hidden;
                    c.probe.probe_trials = q.probe_trials;
                    c.probe.checkpoints = q.checkpoints.clone();
                }
            },
            |cfg| &mut cfg.seeds,
        )?;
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
        check_seeds(self.seeds)?;
        self.robustness_config()?;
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
    /// The DLG with `alt_optimizer`, each routing.
    DlgCorrectAlt,
    DlgPaperAlt,
    /// The long-term test with its own (the paper's) cell.
    Waiting,
    /// The long-term test with the DLG's cell (`matched_cell`).
    WaitingMatched,
}

impl SeriesId {
    pub const ALL: [SeriesId; 6] = [
        Self::DlgCorrect,
        Self::DlgPaper,
        Self::DlgCorrectAlt,
        Self::DlgPaperAlt,
        Self::Waiting,
        Self::WaitingMatched,
    ];

    pub fn key(self) -> &'static str {
        match self {
            Self::DlgCorrect => "dlg-correct",
            Self::DlgPaper => "dlg-paper",
            Self::DlgCorrectAlt => "dlg-correct-alt",
            Self::DlgPaperAlt => "dlg-paper-alt",
            Self::Waiting => "waiting",
            Self::WaitingMatched => "waiting-matched",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::DlgCorrect => "DLG, correct routing",
            Self::DlgPaper => "DLG, paper's routing",
            Self::DlgCorrectAlt => "DLG, correct routing, other optimiser",
            Self::DlgPaperAlt => "DLG, paper's routing, other optimiser",
            Self::Waiting => "long-term test (waiting)",
            Self::WaitingMatched => "long-term test, the DLG's cell",
        }
    }

    fn color(self) -> usize {
        match self {
            Self::DlgCorrect => 0,
            Self::DlgPaper => 3,
            Self::DlgCorrectAlt => 1,
            Self::DlgPaperAlt => 4,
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
    /// The robustness section's settings and the runs of its variants (its base is the
    /// correct-routing DLG series).
    pub robustness: Option<(SensitivityConfig, Vec<Arm>)>,
    /// The batch-copy comparisons (empty without `batch_copies`).
    pub batch_copies: Vec<CopyRow>,
    /// The input-gradient runs' rows (empty without `input_gradients`).
    pub input_gradients: Vec<InputRow>,
    /// The runs outside the series (robustness, batch copies, input gradients): how many, and
    /// where their time went, for the page's account of the whole plan.
    pub other_runs: (usize, RunSeconds),
}

/// One row of the paper's Figure 5/6 data: epochs, DLG non-zero ratio, DLG mean magnitude,
/// long-term test mean magnitude.
pub type PaperPoint = (f64, Option<f64>, Option<f64>, Option<f64>);

/// The prefix of the robustness section's run names.
const ROBUST: &str = "robust-";

/// The name of a series' run of `seed` in the runs directory.
fn run_name(id: SeriesId, seed: u64) -> String {
    format!("{}-seed{seed}", id.key())
}

/// The correct-routing DLG run of a seed is also probed at the epoch where the long-term test
/// of the same seed first reached the Figure-4 level ("also for dlg at the same epoch").
fn probe_at_fig4_epoch(dlg: &mut Config, waiting: &RunResult) {
    if let Some(e) = waiting.success_probe_epoch {
        if e <= dlg.epochs && !dlg.probe.checkpoints.contains(&e) {
            dlg.probe.checkpoints.push(e);
            // Checkpoints must be sorted (Config::validate).
            dlg.probe.checkpoints.sort_unstable();
        }
    }
}

impl H4Config {
    /// Every run of the report: per seed the long-term test (and its matched-cell twin), and
    /// the DLG with each chosen routing.
    pub fn plan(&self, routing: RoutingChoice, quick: bool) -> Result<Plan> {
        let seeds = seed_list(self.first_seed, self.seeds);
        let mut runs = Vec::new();
        let mut add = |id: SeriesId, seed: u64, config: Config, needs: Option<Need>| {
            runs.push(PlannedRun {
                name: run_name(id, seed),
                label: format!("{} s{seed}", id.key()),
                config: RunConfig::Flat(config),
                needs,
            })
        };
        for &seed in &seeds {
            let mut w = self.waiting.clone();
            w.seed = seed;
            w.probe.at_test_success = Some(self.fig4_success);
            add(SeriesId::Waiting, seed, w, None);
        }
        if self.matched_cell && self.waiting.model.rnn != self.dlg.model.rnn {
            for &seed in &seeds {
                let mut w = self.waiting.clone();
                w.seed = seed;
                w.model.rnn = self.dlg.model.rnn;
                w.model.layers = self.dlg.model.layers;
                add(SeriesId::WaitingMatched, seed, w, None);
            }
        }
        let arms = [(self.dlg.train.optimizer, false)]
            .into_iter()
            .chain(self.alt_optimizer.map(|o| (o, true)));
        for (optimizer, alt) in arms {
            for r in routing.routings() {
                for &seed in &seeds {
                    let mut d = self.dlg.clone();
                    d.seed = seed;
                    d.train.routing = r;
                    d.train.optimizer = optimizer;
                    let (id, needs) = match (r, alt) {
                        (Routing::Correct, false) => (
                            SeriesId::DlgCorrect,
                            Some(Need {
                                run: run_name(SeriesId::Waiting, seed),
                                complete: probe_at_fig4_epoch,
                            }),
                        ),
                        (Routing::Paper, false) => (SeriesId::DlgPaper, None),
                        (Routing::Correct, true) => (SeriesId::DlgCorrectAlt, None),
                        (Routing::Paper, true) => (SeriesId::DlgPaperAlt, None),
                    };
                    add(id, seed, d, needs);
                }
            }
        }
        runs.extend(batch_copies::planned_runs(self));
        runs.extend(inputs::planned_runs(self));
        if let Some(sens) = self.robustness_config()? {
            // Its base is the correct-routing DLG series above.
            runs.extend(sens.planned_runs(ROBUST, false)?);
        }
        let mut settings = runs::toml_of(self);
        settings.insert("routing".into(), runs::choice_name(&routing));
        Ok(Plan {
            report: REPORT,
            quick,
            settings,
            runs,
        })
    }

    /// The robustness section's settings: its base is the correct-routing DLG of this report
    /// (whose runs it reuses), its variants `robustness` (None when empty).
    pub fn robustness_config(&self) -> Result<Option<SensitivityConfig>> {
        if self.robustness.is_empty() {
            return Ok(None);
        }
        let mut base = self.dlg.clone();
        base.train.routing = Routing::Correct;
        if self.robustness_seeds == Some(0) {
            return Err(Error::config("robustness_seeds", "must be at least 1"));
        }
        let seeds = self.robustness_seeds.unwrap_or(self.seeds).min(self.seeds);
        let s = SensitivityConfig::new(
            "this report's correct-routing DLG",
            &base,
            seeds,
            self.first_seed,
            &self.robustness,
        )?;
        s.check()
            .map_err(|e| Error::config("robustness", e.to_string()))?;
        Ok(Some(s))
    }

    /// The settings and routing a runs directory's `sweep.toml` holds.
    pub fn from_settings(settings: &toml::Table) -> Result<(Self, RoutingChoice)> {
        let mut t = settings.clone();
        let routing = match t.remove("routing") {
            Some(toml::Value::String(r)) => <RoutingChoice as clap::ValueEnum>::from_str(&r, false)
                .map_err(|e| Error::config("settings.routing", e))?,
            _ => {
                return Err(Error::config(
                    "settings.routing",
                    "must be correct, paper or both",
                ))
            }
        };
        let cfg: H4Config = super::runs::settings_from(t)?;
        Ok((cfg, routing))
    }
}

/// The runs in plan order, grouped by series.
fn group_runs(cfg: &H4Config, plan: &Plan, results: Vec<RunOutput>) -> Result<H4Runs> {
    let seeds = seed_list(cfg.first_seed, cfg.seeds);
    let mut runs: BTreeMap<SeriesId, Vec<RunResult>> = BTreeMap::new();
    let mut robust = Vec::new();
    let mut copies = Vec::new();
    let mut input_runs = Vec::new();
    for (p, r) in plan
        .runs
        .iter()
        .zip(results.into_iter().map(RunOutput::into_flat))
    {
        if p.name.starts_with(ROBUST) {
            robust.push(r);
            continue;
        }
        if p.name.starts_with(batch_copies::PREFIX) {
            copies.push((p.name.clone(), r));
            continue;
        }
        if p.name.starts_with(inputs::PREFIX) {
            input_runs.push((p.name.clone(), r));
            continue;
        }
        let id = SeriesId::ALL
            .into_iter()
            .find(|id| p.name == run_name(*id, r.config.seed))
            .expect("every planned run belongs to a series");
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
    // Every run outside the series, for the page's account of the plan.
    let others: Vec<&RunResult> = robust
        .iter()
        .chain(copies.iter().chain(&input_runs).map(|(_, r)| r))
        .collect();
    let other_runs = (others.len(), others.iter().map(|r| r.seconds).sum());
    let robustness = cfg.robustness_config()?.map(|sens| {
        let arms = arms_of(&sens, robust, false);
        (sens, arms)
    });
    Ok(H4Runs {
        cfg: cfg.clone(),
        seeds,
        runs,
        fig4_epochs,
        robustness,
        batch_copies: batch_copies::rows(&copies),
        input_gradients: inputs::rows(&input_runs),
        other_runs,
    })
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    h: &H4Runs,
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let scope = summary::scope_rows(h);
    let summary = summary::summarise_scope(h, &scope, quick);
    write_toml(dir.join("config.toml"), &h.cfg)?;

    summary::seeds_table(&summary.seed_rows).write_csv(dir.join("seeds.csv"))?;
    summary::scope_table(&scope).write_csv(dir.join("paper_scope.csv"))?;
    summary::send_steps_table(h).write_csv(dir.join("send_steps.csv"))?;

    let mut figures: Vec<(&str, &str)> = Vec::new();
    let seed_curves = figures::seed_curves(h);
    crate::experiments::seed_curves::seed_curves_table(&seed_curves)
        .write_csv(dir.join("learning_curves.csv"))?;
    let curves = success_panels(h, &seed_curves, &summary.floors);
    line_figure_grid(
        dir.join("learning_curves.png"),
        "Greedy test success per seed, coloured by the seed's final grade, against the exact success bars",
        &curves,
        2,
    )?;
    figures.push((
        "learning_curves",
        "Learning curves: every seed's greedy test success, coloured by its final grade (full, partial, none), with pull on arrival, the no-communication floor and the oracle",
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
    if let Some(r) = &summary.robustness {
        crate::experiments::sensitivity::variants_table(&r.variants)
            .write_csv(dir.join("robustness.csv"))?;
        let title =
            "Robustness: grades of the correct-routing DLG seeds, one setting changed at a time";
        crate::experiments::sensitivity::robustness_figure(
            &dir.join("robustness.png"),
            title,
            &r.variants,
        )?;
        figures.push(("robustness", title));
    }

    let mut index = index_md(h, &summary, &codes, &fig4_note, &figures, runs);
    let trained = training::rows(h);
    training::table(&trained).write_csv(dir.join("training.csv"))?;
    index.push_str(&training::section_md(h, &trained));
    if !h.batch_copies.is_empty() {
        batch_copies::table(&h.batch_copies).write_csv(dir.join("batch_copies.csv"))?;
        index.push_str(&batch_copies::section_md(
            &h.batch_copies,
            &paper_points(),
            h.cfg.batch_copies.episodes,
        ));
    }
    if !h.input_gradients.is_empty() {
        inputs::table(&h.input_gradients).write_csv(dir.join("input_gradients.csv"))?;
        index.push_str(&inputs::section_md(&h.input_gradients));
    }
    write_file(dir.join("index.md"), index.as_bytes())?;
    write_file(
        dir.join("findings.md"),
        page::findings_md(h, &summary).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_hypothesis4(opts: &H4Options) -> Result<Outcome<Summary>> {
    let cfg = H4Config::load(opts.settings, &opts.report)?.resolve(opts)?;
    let plan = cfg.plan(opts.routing, opts.report.quick)?;
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        let h = group_runs(&cfg, &plan, results)?;
        write_report(&h, &r.out, r.force, r.quick, &r.runs_dir())
    })
}

/// The settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(H4Config, Plan)> {
    let (cfg, routing) = H4Config::from_settings(&m.settings)?;
    let plan = cfg.plan(routing, m.quick)?;
    Ok((cfg, plan))
}

/// `dlg-analyze report hypothesis4 --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let (cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    let h = group_runs(&cfg, &plan, results)?;
    write_report(&h, out, force, m.quick, runs)
}

/// Fail before hours of training if the report could not be written.
pub fn check_writable(out: &Path, force: bool) -> Result<()> {
    crate::report::atomic::check_writable(out, Output::Report(REPORT), force)
}
