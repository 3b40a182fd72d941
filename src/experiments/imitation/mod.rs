//! `dlg-analyze hypothesis2` and `hypothesis3`: the paper's Hypotheses 2 and 3 (sections
//! 4.2.2-4.2.3, 5.2-5.3), measured on the DLG with imitation learning over seeds.
//!
//! - Hypothesis 2 ("the combined task can be mapped"): RIAL, imitating the expert's actions
//!   and its message (the own lever) on every other episode.
//! - Hypothesis 3 ("sparse reward is not the cause"): DIAL, imitating the expert's actions only.
//!
//! Both reports give the greedy test success against the naive "pull on arrival" baseline and
//! the oracle, and what the step-1 messages say about the sender's lever (plug-in mutual
//! information over greedy test trials); every seed's solution is named from the data.

use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use page::test_curves;
pub use summary::{
    classify, expert_success, summarise, ImitationSummary, SeedResult, NAIVE_EARLY_PULL_MIN,
    NAIVE_MI_MAX, NAIVE_SUCCESS_TOL, PROTOCOL_MI_ALPHA, STUCK_SUCCESS_MAX,
};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{apply_flags, check_seeds, seed_list};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::game::make_game;
use crate::report::{write_file, write_toml, Output, StagedDir, Table};
use crate::run::{self, RunResult};

/// Which of the two reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Hypothesis {
    Two,
    Three,
}

impl Hypothesis {
    pub fn name(self) -> &'static str {
        match self {
            Self::Two => "hypothesis2",
            Self::Three => "hypothesis3",
        }
    }

    /// The report of a command name (`hypothesis2`, `hypothesis3`).
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Two, Self::Three]
            .into_iter()
            .find(|h| h.name() == name)
    }

    fn title(self) -> &'static str {
        match self {
            Self::Two => "Hypothesis 2: the combined task can be mapped (RIAL + imitation of actions and messages)",
            Self::Three => "Hypothesis 3: sparse reward is not the cause (DIAL + imitation of actions only)",
        }
    }

    /// The paper's section of its result.
    fn section(self) -> &'static str {
        match self {
            Self::Two => "5.2",
            Self::Three => "5.3",
        }
    }

    /// What the paper reports (sections 5.2, 5.3).
    fn paper(self) -> &'static str {
        match self {
            Self::Two => "The paper (section 5.2): RIAL with imitation of the expert's messages and actions solves the DLG; \"a single RNN can map the policy necessary to solve the Dungeon Lever Game; although, it cannot develop a communication protocol itself\" (no numbers given).",
            Self::Three => "The paper (section 5.3): DIAL with imitation of the actions only \"did not result in evolving a communication protocol but the network learned a naive solution\": both agents pull as soon as they reach their lever, and \"the communication did not mirror their lever positions in any way\" (no numbers given).",
        }
    }
}

/// `analyses/hypothesis2.toml`, `analyses/hypothesis3.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImitationConfig {
    pub seeds: usize,
    pub first_seed: u64,
    /// The learning curve averages this many consecutive greedy test batches per point.
    pub window: usize,
    /// The training run of every seed (its `probe.message_every` evaluations give the final
    /// success and the mutual information).
    pub run: Config,
    pub quick: QuickOverrides,
}

/// What `--quick` changes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub seeds: usize,
    pub epochs: usize,
    pub hidden: usize,
    pub layers: usize,
    pub message_every: usize,
    pub message_trials: usize,
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct ImitationOptions {
    pub report: ReportOptions,
}

impl ImitationConfig {
    /// The settings of `--config FILE`, or the built-in ones of `h`.
    pub fn load(h: Hypothesis, opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, h.name())?;
        let cfg: Self = super::scaffold::parse_settings(&text, &origin)?;
        cfg.run.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &ImitationOptions) -> Result<Self> {
        self = apply_flags(
            self,
            &opts.report,
            |c| {
                let q = &c.quick;
                c.seeds = q.seeds;
                c.run.epochs = q.epochs;
                c.run.model.hidden = q.hidden;
                c.run.model.layers = q.layers;
                c.run.probe.message_every = q.message_every;
                c.run.probe.message_trials = q.message_trials;
            },
            |c| &mut c.seeds,
        )?;
        check_seeds(self.seeds)?;
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        if self.run.probe.message_every == 0 {
            return Err(Error::config(
                "run.probe.message_every",
                "must be at least 1 (the report is built from the message evaluations)",
            ));
        }
        let game = make_game(self.run.game, self.run.nsteps());
        if game.lever_distribution().is_none() || game.info().n_agents != 2 {
            return Err(Error::config(
                "run.game",
                format!(
                    "must be a two-agent lever game with a naive baseline (dlg, no-limit), not {}",
                    self.run.game
                ),
            ));
        }
        self.run.validate()?;
        Ok(self)
    }
}

/// All runs of a report.
pub struct ImitationRuns {
    pub hypothesis: Hypothesis,
    pub cfg: ImitationConfig,
    pub seeds: Vec<u64>,
    pub runs: Vec<RunResult>,
}

impl ImitationConfig {
    pub fn seeds(&self) -> Vec<u64> {
        seed_list(self.first_seed, self.seeds)
    }

    /// Every run of the report: the training run of every seed.
    pub fn plan(&self, h: Hypothesis, quick: bool) -> Plan {
        let alg = self.run.train.algorithm.name();
        let runs = self
            .seeds()
            .into_iter()
            .map(|s| {
                let mut config = self.run.clone();
                config.seed = s;
                PlannedRun {
                    name: format!("{alg}-seed{s}"),
                    label: format!("{alg} s{s}"),
                    config: RunConfig::Flat(config),
                    needs: None,
                }
            })
            .collect();
        Plan {
            report: h.name(),
            quick,
            settings: runs::toml_of(self),
            runs,
        }
    }

    /// The settings a runs directory's `sweep.toml` holds.
    pub fn from_settings(settings: &toml::Table) -> Result<Self> {
        super::runs::settings_from(settings.clone())
    }

    /// The runs of the plan, in seed order.
    fn runs_of(&self, h: Hypothesis, runs: Vec<RunOutput>) -> ImitationRuns {
        ImitationRuns {
            hypothesis: h,
            cfg: self.clone(),
            seeds: self.seeds(),
            runs: runs.into_iter().map(RunOutput::into_flat).collect(),
        }
    }
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    r: &ImitationRuns,
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<ImitationSummary> {
    let staged = StagedDir::new(out, Output::Report(r.hypothesis.name()), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(r, quick);
    write_toml(dir.join("config.toml"), &r.cfg)?;
    page::figures(r, &summary, &dir)?;

    // Per seed and evaluation, and the final (lever, message) counts.
    let mut seed_col = Vec::new();
    let mut evals = Vec::new();
    let mut last_seed = Vec::new();
    let mut last_evals = Vec::new();
    for run in &r.runs {
        for e in &run.message_evals {
            seed_col.push(run.config.seed);
            evals.push(e.clone());
        }
        if let Some(last) = run.message_evals.last() {
            let n = run::message_count_rows(std::slice::from_ref(last)).len();
            last_seed.extend(std::iter::repeat_n(run.config.seed, n));
            last_evals.push(last.clone());
        }
    }
    run::message_info_columns(Table::new().col_u64("seed", seed_col), &evals)
        .write_csv(dir.join("message_info.csv"))?;
    run::messages_columns(Table::new().col_u64("seed", last_seed), &last_evals)
        .write_csv(dir.join("final_messages.csv"))?;
    summary::seeds_table(&summary).write_csv(dir.join("seeds.csv"))?;

    write_file(
        dir.join("index.md"),
        page::index_md(r, &summary, &page::counts_md(r), runs).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_imitation(h: Hypothesis, opts: &ImitationOptions) -> Result<Outcome<ImitationSummary>> {
    let cfg = ImitationConfig::load(h, &opts.report)?.resolve(opts)?;
    let plan = cfg.plan(h, opts.report.quick);
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        write_report(
            &cfg.runs_of(h, results),
            &r.out,
            r.force,
            r.quick,
            &r.runs_dir(),
        )
    })
}

/// The report, settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(Hypothesis, ImitationConfig, Plan)> {
    let h = Hypothesis::from_name(&m.sweep).ok_or_else(|| {
        Error::config(
            "sweep",
            format!("must be hypothesis2 or hypothesis3, not `{}`", m.sweep),
        )
    })?;
    let cfg = ImitationConfig::from_settings(&m.settings)?;
    let plan = cfg.plan(h, m.quick);
    Ok((h, cfg, plan))
}

/// `dlg-analyze report hypothesis2|hypothesis3 --runs DIR`: the report from the run directories
/// alone.
pub fn report_from_runs(
    m: &Manifest,
    runs: &Path,
    out: &Path,
    force: bool,
) -> Result<ImitationSummary> {
    let (h, cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    write_report(&cfg.runs_of(h, results), out, force, m.quick, runs)
}
