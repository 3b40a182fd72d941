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

use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::sig;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::game::make_game;
use crate::report::{
    line_figure, mean, mean_std_by_index, std, write_file, write_json, write_toml, Band, LinePanel,
    Output, Series, SeriesStyle, StagedDir, Table,
};
use crate::rng::rng_for;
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

    fn analysis(self) -> &'static str {
        match self {
            Self::Two => include_str!("../../analyses/hypothesis2.toml"),
            Self::Three => include_str!("../../analyses/hypothesis3.toml"),
        }
    }

    fn title(self) -> &'static str {
        match self {
            Self::Two => "Hypothesis 2: the combined task can be mapped (RIAL + imitation of actions and messages)",
            Self::Three => "Hypothesis 3: sparse reward is not the cause (DIAL + imitation of actions only)",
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
    pub fn load(h: Hypothesis) -> Result<Self> {
        let origin = format!("analyses/{}.toml", h.name());
        let cfg: Self =
            toml::from_str(h.analysis()).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.run.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &ImitationOptions) -> Result<Self> {
        if opts.report.quick {
            let q = &self.quick;
            self.seeds = q.seeds;
            self.run.epochs = q.epochs;
            self.run.model.hidden = q.hidden;
            self.run.model.layers = q.layers;
            self.run.probe.message_every = q.message_every;
            self.run.probe.message_trials = q.message_trials;
        }
        self = crate::config::with_sets(&self, &opts.report.sets)?;
        if let Some(s) = opts.report.seeds {
            self.seeds = s;
        }
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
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
        (0..self.seeds as u64)
            .map(|i| self.first_seed.wrapping_add(i))
            .collect()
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
        toml::Value::Table(settings.clone())
            .try_into()
            .map_err(|e| {
                Error::Other(format!(
                    "{} settings: {e}",
                    crate::report::atomic::RUNS_MANIFEST
                ))
            })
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

/// Thresholds that name a seed's solution (stated in the report). A protocol is judged as in
/// every report, by [`MessageEval::shows_protocol`](crate::probe::messages::MessageEval).
pub use crate::probe::messages::PROTOCOL_MI_ALPHA;
pub const NAIVE_SUCCESS_TOL: f64 = 0.1;
pub const NAIVE_MI_MAX: f64 = 0.1;
pub const NAIVE_EARLY_PULL_MIN: f64 = 0.8;
pub const STUCK_SUCCESS_MAX: f64 = 0.1;

/// What one seed ended with, from its last message evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    pub seed: u64,
    pub final_epoch: usize,
    /// Greedy success over the final evaluation's trials.
    pub final_success: f64,
    pub final_trials: usize,
    /// Mean of the last 10 greedy test batches (as the reference code's `te_r`).
    pub last10_test_success: Option<f64>,
    pub first_epoch_test_success_095: Option<usize>,
    /// Mean over the two senders of the plug-in MI (bits) at the final evaluation.
    pub final_mi_bits: f64,
    pub final_mi_bias_bits: f64,
    pub final_early_pull_rate: Option<f64>,
    pub final_success_equal_levers: Option<f64>,
    pub final_success_unequal_levers: Option<f64>,
    /// protocol, naive (pull on arrival), naive policy with informative messages, stuck (no
    /// joint pulls) or partial.
    pub solution: String,
    /// Epochs of the evaluations whose success and pulls are those of the naive policy
    /// (success within NAIVE_SUCCESS_TOL of the baseline, pull on arrival >= NAIVE_EARLY_PULL_MIN),
    /// with the MI (bits) there.
    pub naive_phase: Vec<(usize, f64)>,
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct ImitationSummary {
    pub hypothesis: Hypothesis,
    pub quick: bool,
    pub seeds: Vec<u64>,
    pub epochs: usize,
    pub algorithm: String,
    pub imitation: String,
    /// P(L1 = L2) from the game's lever distribution: the success of "pull on arrival".
    pub naive_baseline: f64,
    /// The exact best success without message content (`game::floor`).
    pub no_comm_floor: f64,
    /// Success of the expert policy played on `oracle_trials` trials.
    pub oracle: f64,
    pub oracle_trials: usize,
    /// H(L) in bits: the most a message can say about one lever.
    pub lever_entropy_bits: f64,
    pub per_seed: Vec<SeedResult>,
    pub mean_final_success: f64,
    pub std_final_success: f64,
    pub mean_final_mi_bits: f64,
    pub std_final_mi_bits: f64,
    /// The regression baseline's statistics: the final success and mutual information, the
    /// exact naive baseline and the oracle (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    /// Seeds per solution name.
    pub solutions: BTreeMap<String, usize>,
    pub verdict: Vec<String>,
    /// The runs' own wall time, summed (not in summary.json, which depends on the runs only).
    #[serde(skip)]
    pub run_seconds: f64,
}

/// The success of the game's expert on `trials` trials (the oracle line).
pub fn expert_success(cfg: &Config, trials: usize) -> f64 {
    let mut game = make_game(cfg.game, cfg.nsteps());
    let mut rng = rng_for(cfg.seed, 5);
    game.reset(trials, &mut rng);
    let n = game.info().n_agents;
    let mut rewards = vec![0f32; trials * n];
    let mut terminal = vec![false; trials];
    let mut won = vec![false; trials];
    for _ in 0..cfg.nsteps() {
        if (0..trials).all(|t| game.is_terminal(t)) {
            break;
        }
        let actions: Vec<usize> = (0..trials * n)
            .map(|i| game.expert_action(i / n, i % n).unwrap_or(0))
            .collect();
        game.step(&actions, &mut rewards, &mut terminal);
        for t in 0..trials {
            won[t] |= rewards[t * n] > 0.0;
        }
    }
    won.iter().filter(|&&w| w).count() as f64 / trials as f64
}

/// Name a seed's solution from its protocol test (`MessageEval::shows_protocol` of its final
/// evaluation), final success, MI and pulls.
pub fn classify(
    protocol: bool,
    success: f64,
    mi: f64,
    early_pull: Option<f64>,
    naive: f64,
) -> &'static str {
    if protocol {
        "protocol"
    } else if (success - naive).abs() <= NAIVE_SUCCESS_TOL
        && mi <= NAIVE_MI_MAX
        && early_pull.is_some_and(|e| e >= NAIVE_EARLY_PULL_MIN)
    {
        "naive (pull on arrival)"
    } else if (success - naive).abs() <= NAIVE_SUCCESS_TOL
        && early_pull.is_some_and(|e| e >= NAIVE_EARLY_PULL_MIN)
    {
        "naive policy, informative messages"
    } else if success <= STUCK_SUCCESS_MAX {
        "stuck (no joint pulls)"
    } else {
        "partial"
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("n/a".into(), sig)
}

/// Compute the summary and the verdict from the runs.
pub fn summarise(r: &ImitationRuns, quick: bool) -> ImitationSummary {
    let cfg = &r.cfg.run;
    let game = make_game(cfg.game, cfg.nsteps());
    let dist = game.lever_distribution().expect("checked in resolve");
    let naive: f64 = dist.iter().map(|(_, p)| p * p).sum();
    let h_lever: f64 = -dist.iter().map(|(_, p)| p * p.log2()).sum::<f64>();
    let no_comm_floor = crate::game::floor::floors(cfg.game, cfg.nsteps())
        .expect("a lever game (checked in resolve)")
        .no_comm;
    let oracle_trials = 4096;
    let oracle = expert_success(cfg, oracle_trials);
    let per_seed: Vec<SeedResult> = r
        .runs
        .iter()
        .map(|run| {
            let last = run.message_evals.last().expect("message_every >= 1");
            let tests: Vec<f64> = run
                .epochs
                .iter()
                .rev()
                .filter_map(|e| e.test_success)
                .take(10)
                .collect();
            let mi = last.mi_mean();
            SeedResult {
                seed: run.config.seed,
                final_epoch: last.epoch,
                final_success: last.success,
                final_trials: last.trials,
                last10_test_success: (!tests.is_empty()).then(|| mean(&tests)),
                first_epoch_test_success_095: run::first_epoch_reaching(run, 0.95),
                final_mi_bits: mi,
                final_mi_bias_bits: mean(&last.mi_bias_bits),
                final_early_pull_rate: last.early_pull_rate,
                final_success_equal_levers: last.success_equal,
                final_success_unequal_levers: last.success_unequal,
                solution: classify(
                    run.final_eval
                        .as_ref()
                        .is_some_and(|f| f.shows_protocol(no_comm_floor)),
                    last.success,
                    mi,
                    last.early_pull_rate,
                    naive,
                )
                .to_string(),
                naive_phase: run
                    .message_evals
                    .iter()
                    .filter(|e| {
                        (e.success - naive).abs() <= NAIVE_SUCCESS_TOL
                            && e.early_pull_rate.is_some_and(|x| x >= NAIVE_EARLY_PULL_MIN)
                    })
                    .map(|e| (e.epoch, e.mi_mean()))
                    .collect(),
            }
        })
        .collect();
    let succ: Vec<f64> = per_seed.iter().map(|s| s.final_success).collect();
    let mis: Vec<f64> = per_seed.iter().map(|s| s.final_mi_bits).collect();
    let mut spread = HeadlineSpread::new(r.hypothesis.name(), quick, &r.seeds);
    spread.put("mean_final_success", Statistic::of(&succ, Kind::Share));
    spread.put("mean_final_mi_bits", Statistic::of(&mis, Kind::Bits));
    spread.put("naive_baseline", Some(Statistic::exact(naive)));
    spread.put("oracle", Some(Statistic::exact(oracle)));
    let mut solutions = BTreeMap::new();
    for s in &per_seed {
        *solutions.entry(s.solution.clone()).or_insert(0) += 1;
    }
    let mut summary = ImitationSummary {
        hypothesis: r.hypothesis,
        quick,
        seeds: r.seeds.clone(),
        epochs: cfg.epochs,
        algorithm: cfg.train.algorithm.name().into(),
        imitation: cfg.train.imitation.name().into(),
        naive_baseline: naive,
        no_comm_floor,
        oracle,
        oracle_trials,
        lever_entropy_bits: h_lever,
        mean_final_success: mean(&succ),
        std_final_success: std(&succ),
        mean_final_mi_bits: mean(&mis),
        std_final_mi_bits: std(&mis),
        headline_spread: spread,
        per_seed,
        solutions,
        verdict: Vec::new(),
        run_seconds: r.runs.iter().map(|x| x.wall_seconds).sum(),
    };
    summary.verdict = verdict(&summary);
    summary
}

fn seeds_with(s: &ImitationSummary, name: &str) -> Vec<u64> {
    s.per_seed
        .iter()
        .filter(|x| x.solution == name)
        .map(|x| x.seed)
        .collect()
}

/// The verdict, computed from the summary.
fn verdict(s: &ImitationSummary) -> Vec<String> {
    let n = s.per_seed.len();
    let protocol = seeds_with(s, "protocol");
    let naive = seeds_with(s, "naive (pull on arrival)");
    let naive_informative = seeds_with(s, "naive policy, informative messages");
    let early: Vec<f64> = s
        .per_seed
        .iter()
        .filter_map(|x| x.final_early_pull_rate)
        .collect();
    let mut out = Vec::new();
    out.push(format!(
        "Final greedy test success {} ± {} over {n} seeds after {} epochs (naive \"pull on arrival\" {}, oracle {}); the step-1 messages carry {} ± {} bits about the sender's lever (at most H(L) = {} bits); in trials with different levers the nearer agent pulled on arrival in {} of them on average.",
        sig(s.mean_final_success),
        sig(s.std_final_success),
        s.epochs,
        sig(s.naive_baseline),
        sig(s.oracle),
        sig(s.mean_final_mi_bits),
        sig(s.std_final_mi_bits),
        sig(s.lever_entropy_bits),
        if early.is_empty() { "n/a".into() } else { sig(mean(&early)) },
    ));
    let names: Vec<String> = s
        .solutions
        .iter()
        .map(|(k, v)| format!("{k}: {v}"))
        .collect();
    out.push(format!("Solutions by seed: {}.", names.join(", ")));
    let phases: Vec<String> = s
        .per_seed
        .iter()
        .filter(|x| !x.naive_phase.is_empty())
        .map(|x| {
            let mis: Vec<f64> = x.naive_phase.iter().map(|p| p.1).collect();
            format!(
                "seed {} at {} evaluations between epochs {} and {} (MI there {}-{} bits)",
                x.seed,
                x.naive_phase.len(),
                x.naive_phase[0].0,
                x.naive_phase[x.naive_phase.len() - 1].0,
                sig(mis.iter().copied().fold(f64::INFINITY, f64::min)),
                sig(mis.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
            )
        })
        .collect();
    out.push(if phases.is_empty() {
        "No evaluation of any seed showed the naive policy (success near the baseline with the nearer agent pulling on arrival).".into()
    } else {
        format!(
            "During training {} of {n} seeds played the naive policy (success within {NAIVE_SUCCESS_TOL} of {}, the nearer agent pulling on arrival in >= {NAIVE_EARLY_PULL_MIN} of the trials with different levers): {}.",
            phases.len(),
            sig(s.naive_baseline),
            phases.join("; ")
        )
    });
    match s.hypothesis {
        Hypothesis::Two => {
            if 2 * protocol.len() > n {
                out.push(format!(
                    "Reproduced: RIAL with imitation of the expert's actions and messages learns a coordinating policy with a lever code in {} of {n} seeds (seeds {:?}), as the paper reports.",
                    protocol.len(),
                    protocol
                ));
            } else {
                out.push(format!(
                    "Not reproduced with these settings: only {} of {n} seeds learn a protocol (final success interval above the no-communication floor {}, messages informative at the {PROTOCOL_MI_ALPHA} level). The paper's network was far larger and trained much longer (see the differences below).",
                    protocol.len(),
                    sig(s.no_comm_floor)
                ));
            }
        }
        Hypothesis::Three => {
            if 2 * naive.len() > n {
                out.push(format!(
                    "Reproduced: {} of {n} seeds (seeds {:?}) end in the naive solution the paper describes: success within {NAIVE_SUCCESS_TOL} of {}, messages carrying <= {NAIVE_MI_MAX} bits about the lever, and the nearer agent pulling on arrival in >= {NAIVE_EARLY_PULL_MIN} of the trials with different levers.",
                    naive.len(),
                    naive,
                    sig(s.naive_baseline)
                ));
            } else if 2 * (naive.len() + naive_informative.len()) > n {
                out.push(format!(
                    "Partly reproduced: {} of {n} seeds (seeds {:?}) end in the naive policy (success within {NAIVE_SUCCESS_TOL} of {}, the nearer agent pulling on arrival in >= {NAIVE_EARLY_PULL_MIN} of the trials with different levers), but in {} of them (seeds {:?}) the messages do carry the lever (> {NAIVE_MI_MAX} bits): the receivers do not use them. The paper found messages that \"did not mirror their lever positions in any way\".",
                    naive.len() + naive_informative.len(),
                    {
                        let mut v = naive.clone();
                        v.extend(&naive_informative);
                        v.sort();
                        v
                    },
                    sig(s.naive_baseline),
                    naive_informative.len(),
                    naive_informative
                ));
            } else if 2 * protocol.len() > n {
                out.push(format!(
                    "Not reproduced: {} of {n} seeds (seeds {:?}) learn a protocol (final success interval above the no-communication floor {}, messages informative at the {PROTOCOL_MI_ALPHA} level) instead of the paper's naive solution; only {} end naive.",
                    protocol.len(),
                    protocol,
                    sig(s.no_comm_floor),
                    naive.len()
                ));
            } else {
                out.push(format!(
                    "Not clearly reproduced: the naive solution of the paper appears in {} of {n} seeds, a protocol in {}; the other seeds are named above.",
                    naive.len(),
                    protocol.len()
                ));
            }
        }
    }
    out
}

/// One point of a curve CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveRow {
    pub series: String,
    pub epoch: f64,
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

fn curve_table(rows: &[CurveRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_f64("epoch", rows.iter().map(|r| r.epoch).collect())
        .col_f64("mean", rows.iter().map(|r| r.mean).collect())
        .col_f64("std", rows.iter().map(|r| r.std).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
}

/// Mean and std over seeds of per-seed curves `(x, y)` that share their x positions.
fn over_seeds(series: &str, curves: &[Vec<(f64, f64)>]) -> Vec<CurveRow> {
    let ys: Vec<Vec<f64>> = curves
        .iter()
        .map(|c| c.iter().map(|p| p.1).collect())
        .collect();
    let (m, s) = mean_std_by_index(&ys);
    let longest = curves
        .iter()
        .max_by_key(|c| c.len())
        .cloned()
        .unwrap_or_default();
    longest
        .iter()
        .enumerate()
        .map(|(i, &(x, _))| CurveRow {
            series: series.into(),
            epoch: x,
            mean: m[i],
            std: s[i],
            n: curves.iter().filter(|c| c.len() > i).count(),
        })
        .collect()
}

/// Per seed: greedy test success averaged over windows of `window` tests, at the window's last
/// epoch.
pub fn test_curves(r: &ImitationRuns) -> Vec<Vec<(f64, f64)>> {
    r.runs
        .iter()
        .map(|run| {
            let tests: Vec<(f64, f64)> = run
                .epochs
                .iter()
                .filter_map(|e| e.test_success.map(|t| (e.stats.epoch as f64, t)))
                .collect();
            tests
                .chunks(r.cfg.window)
                .map(|c| {
                    let ys: Vec<f64> = c.iter().map(|p| p.1).collect();
                    (c.last().expect("non-empty chunk").0, mean(&ys))
                })
                .collect()
        })
        .collect()
}

fn eval_curves(
    r: &ImitationRuns,
    f: impl Fn(&crate::probe::messages::MessageEval) -> Option<f64>,
) -> Vec<Vec<(f64, f64)>> {
    r.runs
        .iter()
        .map(|run| {
            run.message_evals
                .iter()
                .filter_map(|e| f(e).map(|v| (e.epoch as f64, v)))
                .collect()
        })
        .collect()
}

fn line(label: &str, rows: &[CurveRow], color: usize) -> Series {
    Series {
        label: label.into(),
        x: rows.iter().map(|r| r.epoch).collect(),
        y: rows.iter().map(|r| r.mean).collect(),
        band: Some(Band::PlusMinus(rows.iter().map(|r| r.std).collect())),
        style: SeriesStyle::Line,
        color,
    }
}

fn level(label: &str, value: f64, x_max: f64, color: usize) -> Series {
    Series {
        label: label.into(),
        x: vec![0.0, x_max],
        y: vec![value, value],
        band: None,
        style: SeriesStyle::Line,
        color,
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
    let x_max = r.cfg.run.epochs as f64;

    let success = over_seeds("test_success", &test_curves(r));
    let eval_success = over_seeds("eval_success", &eval_curves(r, |e| Some(e.success)));
    let mi = over_seeds("mi_bits", &eval_curves(r, |e| Some(e.mi_mean())));
    let early = over_seeds("early_pull_rate", &eval_curves(r, |e| e.early_pull_rate));
    let mut all = success.clone();
    all.extend(eval_success.iter().cloned());
    all.extend(mi.iter().cloned());
    all.extend(early.iter().cloned());
    curve_table(&all).write_csv(dir.join("curves.csv"))?;

    let alg = r.cfg.run.train.algorithm.name().to_uppercase();
    line_figure(
        dir.join("learning_curve.png"),
        &format!(
            "{alg} + imitation ({}) on the DLG: greedy test success, mean ± std over {} seeds",
            r.cfg.run.train.imitation.name(),
            r.seeds.len()
        ),
        &[LinePanel {
            title: "test success".into(),
            x_label: "epoch".into(),
            y_label: "success rate".into(),
            log_y: false,
            y_range: Some((0.0, 1.05)),
            x_range: Some((0.0, x_max)),
            series: vec![
                line(
                    &format!("test batches (window of {})", r.cfg.window),
                    &success,
                    0,
                ),
                line(
                    &format!("evaluations ({} trials)", r.cfg.run.probe.message_trials),
                    &eval_success,
                    2,
                ),
                level(
                    &format!("naive: pull on arrival ({})", sig(summary.naive_baseline)),
                    summary.naive_baseline,
                    x_max,
                    3,
                ),
                level(
                    &format!("oracle ({})", sig(summary.oracle)),
                    summary.oracle,
                    x_max,
                    7,
                ),
            ],
        }],
    )?;
    line_figure(
        dir.join("messages.png"),
        "What the step-1 messages say about the sender's lever, and how the agents pull",
        &[
            LinePanel {
                title: "mutual information lever ; message (plug-in)".into(),
                x_label: "epoch".into(),
                y_label: "bits".into(),
                log_y: false,
                y_range: Some((0.0, summary.lever_entropy_bits * 1.1)),
                x_range: Some((0.0, x_max)),
                series: vec![
                    line("mean over seeds and senders", &mi, 0),
                    level(
                        &format!("H(L) = {} bits", sig(summary.lever_entropy_bits)),
                        summary.lever_entropy_bits,
                        x_max,
                        7,
                    ),
                ],
            },
            LinePanel {
                title: "nearer agent pulls on arrival (different levers)".into(),
                x_label: "epoch".into(),
                y_label: "fraction of trials".into(),
                log_y: false,
                y_range: Some((0.0, 1.05)),
                x_range: Some((0.0, x_max)),
                series: vec![line("mean over seeds", &early, 3)],
            },
        ],
    )?;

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
    seeds_table(&summary).write_csv(dir.join("seeds.csv"))?;

    write_file(
        dir.join("index.md"),
        index_md(r, &summary, &counts_md(r), runs).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}

fn seeds_table(s: &ImitationSummary) -> Table {
    let p = &s.per_seed;
    Table::new()
        .col_u64("seed", p.iter().map(|x| x.seed).collect())
        .col_u64(
            "final_epoch",
            p.iter().map(|x| x.final_epoch as u64).collect(),
        )
        .col_f64("final_success", p.iter().map(|x| x.final_success).collect())
        .col_u64(
            "final_trials",
            p.iter().map(|x| x.final_trials as u64).collect(),
        )
        .col_opt_f64(
            "last10_test_success",
            p.iter().map(|x| x.last10_test_success).collect(),
        )
        .col_opt_f64(
            "first_epoch_test_success_095",
            p.iter()
                .map(|x| x.first_epoch_test_success_095.map(|e| e as f64))
                .collect(),
        )
        .col_f64("final_mi_bits", p.iter().map(|x| x.final_mi_bits).collect())
        .col_f64(
            "final_mi_bias_bits",
            p.iter().map(|x| x.final_mi_bias_bits).collect(),
        )
        .col_opt_f64(
            "final_early_pull_rate",
            p.iter().map(|x| x.final_early_pull_rate).collect(),
        )
        .col_str("solution", p.iter().map(|x| x.solution.clone()).collect())
        .col_u64(
            "naive_phase_evaluations",
            p.iter().map(|x| x.naive_phase.len() as u64).collect(),
        )
}

/// The final (lever, message) counts of sender 0 of every seed as a markdown table.
fn counts_md(r: &ImitationRuns) -> String {
    let mut md = String::new();
    for run in &r.runs {
        let Some(last) = run.message_evals.last() else {
            continue;
        };
        let table = &last.counts[0];
        let symbols: Vec<u32> = {
            let mut v: Vec<u32> = table.keys().map(|k| k.1).collect();
            v.sort();
            v.dedup();
            v
        };
        let levers: Vec<u32> = {
            let mut v: Vec<u32> = table.keys().map(|k| k.0).collect();
            v.sort();
            v.dedup();
            v
        };
        let _ = writeln!(
            md,
            "\nSeed {}, epoch {}, sender = agent 1 (trials by lever and message; message = bit pattern):\n",
            run.config.seed, last.epoch
        );
        let head: Vec<String> = symbols
            .iter()
            .map(|m| format!("m={m:0w$b}", w = r.cfg.run.model.comm_bits))
            .collect();
        let _ = writeln!(md, "| lever | {} |", head.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(symbols.len()));
        for l in levers {
            let cells: Vec<String> = symbols
                .iter()
                .map(|m| table.get(&(l, *m)).copied().unwrap_or(0).to_string())
                .collect();
            let _ = writeln!(md, "| {l} | {} |", cells.join(" | "));
        }
    }
    md
}

/// Every deliberate difference from the paper's experiment, from the settings used.
fn differences(r: &ImitationRuns) -> Vec<String> {
    let c = &r.cfg.run;
    let m = &c.model;
    let (paper_net, paper_other) = match r.hypothesis {
        Hypothesis::Two => ("LSTM 2x512", "epsilon 0.05, dropout 0.3, C = 3"),
        Hypothesis::Three => ("LSTM 5x448", "sigma 20, epsilon 0.01, dropout 0.3, C = 3"),
    };
    let mut d = vec![
        format!(
            "Network {} {}x{} instead of the paper's {paper_net} (docs/reference-code.md §7.2), and {} epochs instead of 31250: the paper's nets cost far too much here (2 shared cores). Other settings of the paper's run ({paper_other}): here epsilon {}, dropout {}, C = {}, sigma {}.",
            format!("{:?}", m.rnn).to_uppercase(),
            m.layers,
            m.hidden,
            c.epochs,
            c.train.epsilon,
            m.dropout,
            m.comm_bits,
            c.dru.sigma
        ),
        format!(
            "Learning rate {} (paper: 5e-4); standard RMSprop (the 2018 runs predate the fork's state-reset bug, docs/reference-code.md §4.5).",
            c.train.learning_rate
        ),
        "Legal actions as in our DIAL DLG for both algorithms (forced stay at step 1, stay/forward off the lever). The reference code's RIAL ranges force \"forward\" off the lever and allow no stay at step 1, so its agents never stood on tile 1 together at step 2 and no RIAL message could be delivered (docs/reference-code.md §1.2).".into(),
        "Test episodes run without dropout (the reference kept it on); bootstrap targets use the legal actions of the next state (docs/reference-code.md §4.3).".into(),
    ];
    if c.train.algorithm == crate::config::Algorithm::Rial {
        d.push("RIAL messages enter the receiver as +-20 logits of the one-hot symbol through the same sigmoid, batch norm, linear and ReLU as DIAL messages (the reference: one-hot into a linear layer only); the previous message action is not an input; bootstraps average the max over actions and over message actions when a message action is taken (the DIAL original's `model_avg_q`); the target network sees the messages actually received.".into());
    }
    d
}

fn index_md(r: &ImitationRuns, s: &ImitationSummary, counts: &str, runs: &Path) -> String {
    let c = &r.cfg.run;
    let name = r.hypothesis.name();
    let mut md = String::new();
    let _ = writeln!(md, "# {}\n", r.hypothesis.title());
    let _ = writeln!(
        md,
        "{} seeds ({:?}), {} epochs of {} trials each{}. Its {} runs are in `{}` (they trained for {:.0} s, summed over runs); rebuild this report from them with `dlg-analyze report {name} --runs {}`.\n",
        s.seeds.len(),
        s.seeds,
        c.epochs,
        c.batch,
        if s.quick { " (`--quick`)" } else { "" },
        r.runs.len(),
        runs.display(),
        s.run_seconds,
        runs.display()
    );
    let _ = writeln!(md, "{}\n", r.hypothesis.paper());
    let _ = writeln!(md, "## Verdict (computed from the data)\n");
    for p in &s.verdict {
        let _ = writeln!(md, "{p}\n");
    }
    let _ = writeln!(
        md,
        "## Learning curve\n\n![learning curve](learning_curve.png)\n"
    );
    let _ = writeln!(
        md,
        "Greedy test success (no exploration, no imitation, discretised messages): the test batch of every {}th epoch averaged over windows of {} tests, and every {} epochs an evaluation on {} trials. The naive baseline is P(L1 = L2) = {} computed from the game's lever distribution (pulling on arrival wins exactly when the levers are equal); the oracle is the expert policy played on {} trials ({}).\n",
        c.train.test_every,
        r.cfg.window,
        c.probe.message_every,
        c.probe.message_trials,
        sig(s.naive_baseline),
        s.oracle_trials,
        sig(s.oracle)
    );
    let _ = writeln!(md, "## Messages\n\n![messages](messages.png)\n");
    let _ = writeln!(
        md,
        "Mutual information between a sender's lever and its discretised step-1 message (the message every trial delivers), estimated by the plug-in estimator from the evaluation's greedy test trials (each trial gives one (lever, message) pair per sender; the two senders' estimates are averaged). Its upward bias for independent variables is about (K_L - 1)(K_M - 1) / (2 N ln 2) bits (Miller-Madow; K = observed values, N = trials), listed per seed below; the estimate is bounded by H(L) = {} bits (log2 3 = 1.585 would need equally likely levers). \"Pull on arrival\": among trials with different levers, the fraction in which the agent with the nearer lever pulled at step L + 1, the first step it can stand on its lever (1 for the naive solution, 0 for the expert, who waits).\n",
        sig(s.lever_entropy_bits)
    );
    let _ = writeln!(md, "## Per seed (final evaluation)\n");
    let _ = writeln!(
        md,
        "| seed | epoch | success ({} trials) | equal levers | different levers | last 10 tests | first test >= 0.95 | MI (bits) | MI bias | pull on arrival | solution |",
        s.per_seed.first().map_or(0, |x| x.final_trials)
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for x in &s.per_seed {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            x.seed,
            x.final_epoch,
            sig(x.final_success),
            opt(x.final_success_equal_levers),
            opt(x.final_success_unequal_levers),
            opt(x.last10_test_success),
            x.first_epoch_test_success_095
                .map_or("never".into(), |e| e.to_string()),
            sig(x.final_mi_bits),
            sig(x.final_mi_bias_bits),
            opt(x.final_early_pull_rate),
            x.solution
        );
    }
    let _ = writeln!(
        md,
        "\nSolutions are named from the final evaluations: **protocol** if the 95 % Wilson interval of the success over the run's final evaluation (`final.json`, at least 3000 greedy trials) lies above the exact no-communication floor {} and a permutation test finds lever information in the step-1 messages at the {PROTOCOL_MI_ALPHA} level; otherwise, from the last message evaluation: **naive (pull on arrival)** if |success - {}| <= {NAIVE_SUCCESS_TOL}, MI <= {NAIVE_MI_MAX} bits and pull on arrival >= {NAIVE_EARLY_PULL_MIN}; **naive policy, informative messages** if the success and pull conditions of the naive solution hold but MI > {NAIVE_MI_MAX} bits; **stuck** if success <= {STUCK_SUCCESS_MAX}; else **partial**.\n",
        sig(s.no_comm_floor),
        sig(s.naive_baseline)
    );
    let _ = writeln!(md, "{counts}");
    let _ = writeln!(md, "## Differences from the paper\n");
    for d in differences(r) {
        let _ = writeln!(md, "- {d}");
    }
    let _ = writeln!(
        md,
        "\n## Files\n\n`curves.csv` (the figures' data: series, epoch, mean, std, n over seeds), `message_info.csv` (every evaluation of every seed), `final_messages.csv` (lever x message counts of the last evaluation), `seeds.csv`, `summary.json`, `config.toml` (the settings); each run's files (epochs.csv, message_info.csv, messages.csv, final.json, record.json, run.json) are in its directory in the runs directory named above.\n\nRegenerate: `dlg-analyze {name}{}`.",
        if s.quick { " --quick" } else { "" }
    );
    md
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_imitation(h: Hypothesis, opts: &ImitationOptions) -> Result<Outcome<ImitationSummary>> {
    let cfg = ImitationConfig::load(h)?.resolve(opts)?;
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

/// `dlg-analyze report hypothesis2|hypothesis3 --runs DIR`: the report from the run directories
/// alone.
pub fn report_from_runs(
    m: &Manifest,
    runs: &Path,
    out: &Path,
    force: bool,
) -> Result<ImitationSummary> {
    let h = Hypothesis::from_name(&m.sweep).ok_or_else(|| {
        Error::config(
            "sweep",
            format!("must be hypothesis2 or hypothesis3, not `{}`", m.sweep),
        )
    })?;
    let cfg = ImitationConfig::from_settings(&m.settings)?;
    let plan = cfg.plan(h, m.quick);
    crate::report::atomic::check_apart(out, runs)?;
    crate::report::atomic::check_writable(out, Output::Report(h.name()), force)?;
    let results = runs::load_runs(&plan, runs)?;
    write_report(&cfg.runs_of(h, results), out, force, m.quick, runs)
}
