//! One training run from config to run directory: train (with tests and checkpoint probes),
//! then write `config.toml`, `epochs.csv`, `grad_steps.csv`, `probe_trials.csv` and `run.json`
//! into a staged directory that replaces the old one only when complete. Reading a run
//! directory back is in `run/read.rs`, claims in `run/claim.rs`, the memory guard in
//! `run/memory.rs`, hierarchical runs in `run/hierarchy.rs`, the CSV tables in `run/tables.rs`.

mod claim;
mod hierarchy;
mod memory;
mod read;
mod tables;

pub use claim::{
    claim_is_stale, claim_path, claim_timeout, claim_wait_limit, read_claim, try_claim, Claim,
    ClaimInfo, ClaimOutcome,
};
pub use hierarchy::{
    hierarchy_epochs_table, is_hierarchy_toml, load_hierarchy_run, write_hierarchy_run_files,
};
pub use memory::{check_memory, memory_available, memory_estimate};
pub use read::{
    read_columns, read_epochs_csv, read_probe_trials, read_run_dir, EpochsCsv, RunFiles,
    PROBE_COLUMNS,
};
use tables::grad_columns;
pub use tables::{
    checkpoint_stats_table, checkpoints_table, epochs_table, grad_steps_table,
    input_gradients_table, message_count_rows, message_info_columns, message_info_table,
    messages_columns, messages_table, probe_table,
};

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::config::Config;
use crate::error::Result;
use crate::learn::evaluate::evaluate_messages;
use crate::learn::hierarchy::HierarchyRow;
use crate::learn::stop::{timed, train_loop, Divergence, RunSeconds, StopRule};
use crate::learn::{EpochStats, Trainer};
use crate::probe::gradflow::FlowStats;
use crate::probe::inputs::InputGrads;
use crate::probe::messages::{MessageEval, PERMUTATIONS, STREAM_FINAL, STREAM_MESSAGES};
use crate::probe::{EpisodeGrads, TrialRecord};
use crate::report::atomic::{write_file, write_json, Output, StagedDir};

/// One row of `epochs.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct EpochRow {
    pub stats: EpochStats,
    pub test_success: Option<f64>,
}

/// An epoch's scalars for TensorBoard: training and greedy test success, the TD loss, and
/// the gradients reaching the messages (all, and those of step-1 messages).
pub fn epoch_scalars(row: &EpochRow) -> Vec<(&'static str, f64)> {
    let s = &row.stats;
    let mut v = vec![("train_success", s.train_success), ("td_loss", s.td_loss)];
    v.extend(row.test_success.map(|t| ("test_success", t)));
    v.extend(grad_scalars(&s.grads));
    v
}

/// A hierarchical epoch's scalars for TensorBoard (the gradients at the upper channel).
pub fn hierarchy_scalars(row: &HierarchyRow) -> Vec<(&'static str, f64)> {
    let s = &row.stats;
    let mut v = vec![
        ("train_success", s.train_success),
        ("upper_td_loss", s.upper_td_loss),
        ("lower_td_loss", s.lower_td_loss),
    ];
    v.extend(row.test.map(|t| ("test_success", t.0)));
    v.extend(grad_scalars(&s.grads));
    v
}

fn grad_scalars(g: &crate::probe::EpisodeGrads) -> Vec<(&'static str, f64)> {
    let step1 = g.by_send_step.get(&1);
    [
        ("message_grad/nonzero_frac", g.all.nonzero_frac()),
        ("message_grad/mean_abs_nonzero", g.all.mean_abs_nonzero()),
        (
            "step1_grad/nonzero_frac",
            step1.and_then(|a| a.nonzero_frac()),
        ),
        (
            "step1_grad/above_eps_frac",
            step1.and_then(|a| a.above_eps_frac()),
        ),
        (
            "step1_grad/mean_abs_nonzero",
            step1.and_then(|a| a.mean_abs_nonzero()),
        ),
    ]
    .into_iter()
    .filter_map(|(k, v)| Some((k, v?)))
    .collect()
}

/// Everything a run produced, in memory.
pub struct RunResult {
    pub config: Config,
    pub epochs: Vec<EpochRow>,
    /// (checkpoint epoch, statistics over the probe's trials)
    pub probe_summaries: Vec<(usize, EpisodeGrads)>,
    pub probe_records: Vec<TrialRecord>,
    pub wall_seconds: f64,
    /// Where the wall time went (`run.json`; `writing` is filled in by [`write_run_files`]).
    pub seconds: RunSeconds,
    /// The epoch of the `probe.at_test_success` probe, if the level was reached.
    pub success_probe_epoch: Option<usize>,
    /// The message evaluations of `probe.message_every` (empty when off).
    pub message_evals: Vec<MessageEval>,
    /// The final evaluation of `probe.final_trials` (None when off or without a channel).
    pub final_eval: Option<MessageEval>,
    /// (checkpoint epoch, gradient-flow statistics) when `probe.flow_directions` > 0.
    pub flow: Vec<(usize, FlowStats)>,
    /// Set when the run diverged: it stopped at that epoch, without its final evaluations.
    pub diverged: Option<Divergence>,
    /// The records of `probe.batch_copy_episodes` (trial 0 of each batch of copies, `trial`
    /// = the episode's number; empty when off).
    pub batch_copies: Vec<TrialRecord>,
    /// (checkpoint epoch, the gradient at every input) with `probe.input_gradients`.
    pub input_gradients: Vec<(usize, InputGrads)>,
}

/// Train `cfg` to the end. `on_epoch` sees every row (progress bars, logs).
pub fn train(cfg: &Config, on_epoch: &mut dyn FnMut(&EpochRow)) -> Result<RunResult> {
    let start = Instant::now();
    let mut seconds = RunSeconds::default();
    let mut trainer = Trainer::new(cfg)?;
    let mut epochs = Vec::with_capacity(cfg.epochs);
    let mut probe_summaries = Vec::new();
    let mut probe_records = Vec::new();
    let mut probe_seconds = 0.0;
    let mut success_probe_epoch = None;
    let mut flow = Vec::new();
    let mut batch_copies = Vec::new();
    let mut input_gradients = Vec::new();
    let mut checkpoint = |t: &mut Trainer, reached: bool| -> Result<()> {
        if cfg.probe.flow_directions > 0 {
            if cfg.probe.checkpoints.contains(&t.epoch) {
                let trials = cfg.probe.probe_trials;
                let f = timed(&mut probe_seconds, || {
                    t.probe_flow(trials, cfg.probe.flow_directions)
                })?;
                flow.push((t.epoch, f));
            }
        } else if cfg.probe.checkpoints.contains(&t.epoch) || reached {
            let (records, summary, inputs) = timed(&mut probe_seconds, || t.probe_with_inputs())?;
            probe_records.extend(records);
            probe_summaries.push((t.epoch, summary));
            input_gradients.extend(inputs.map(|i| (t.epoch, i)));
            let copies = cfg.probe.batch_copy_episodes;
            if copies > 0 {
                batch_copies.extend(timed(&mut probe_seconds, || t.probe_batch_copies(copies))?);
            }
        }
        Ok(())
    };
    checkpoint(&mut trainer, false)?;
    let mut messages = MessageEvals::new(cfg);
    let mut eval_seconds = 0.0;
    timed(&mut eval_seconds, || messages.at(&trainer, false))?;
    // Checkpoints after the stop are skipped.
    let t = &cfg.train;
    let stop = StopRule::new(
        t.stop_at_success,
        t.stop_window,
        t.stop_patience,
        cfg.epochs,
    );
    let diverged = train_loop(
        &mut trainer,
        t.test_every,
        stop,
        &mut seconds,
        |trainer, stats, test_success| {
            let reached = match (cfg.probe.at_test_success, test_success) {
                (Some(level), Some(t)) if success_probe_epoch.is_none() && t >= level => {
                    success_probe_epoch = Some(trainer.epoch);
                    true
                }
                _ => false,
            };
            let row = EpochRow {
                stats,
                test_success,
            };
            on_epoch(&row);
            epochs.push(row);
            checkpoint(trainer, reached)?;
            timed(&mut eval_seconds, || messages.at(trainer, false))
        },
    )?;
    // A diverged network's evaluations would be of non-finite weights.
    let final_eval = if diverged.is_some() {
        None
    } else {
        timed(&mut eval_seconds, || messages.at(&trainer, true))?;
        timed(&mut eval_seconds, || final_evaluation(&trainer, cfg))?
    };
    let wall = start.elapsed().as_secs_f64();
    let seconds = seconds.finish(probe_seconds, eval_seconds, wall);
    Ok(RunResult {
        config: cfg.clone(),
        epochs,
        probe_summaries,
        probe_records,
        wall_seconds: wall,
        seconds,
        success_probe_epoch,
        message_evals: messages.evals,
        final_eval,
        flow,
        diverged,
        batch_copies,
        input_gradients,
    })
}

/// The final evaluation: `probe.final_trials` greedy test trials of a fresh game from the
/// run's own final stream (training is unchanged by it), with the permutation test.
pub fn final_evaluation(trainer: &Trainer, cfg: &Config) -> Result<Option<MessageEval>> {
    if cfg.probe.final_trials == 0 {
        return Ok(None);
    }
    let mut game = cfg.make_game();
    let mut rng = crate::rng::rng_for(cfg.seed, STREAM_FINAL);
    evaluate_messages(
        trainer,
        game.as_mut(),
        cfg.probe.final_trials,
        PERMUTATIONS,
        &mut rng,
        true,
    )
}

/// The `probe.message_every` evaluations of a run: own game and random stream.
struct MessageEvals {
    every: usize,
    trials: usize,
    game: Box<dyn crate::game::Game>,
    rng: crate::rng::Rng,
    evals: Vec<MessageEval>,
}

impl MessageEvals {
    fn new(cfg: &Config) -> Self {
        Self {
            every: cfg.probe.message_every,
            trials: cfg.probe.message_trials,
            game: cfg.make_game(),
            rng: crate::rng::rng_for(cfg.seed, STREAM_MESSAGES),
            evals: Vec::new(),
        }
    }

    /// Evaluate at epoch 0, every `every` epochs and (`last`) at the final epoch.
    fn at(&mut self, t: &Trainer, last: bool) -> Result<()> {
        let due = t.epoch.is_multiple_of(self.every.max(1)) || last;
        let done = self.evals.last().is_some_and(|e| e.epoch == t.epoch);
        if self.every == 0 || !due || done {
            return Ok(());
        }
        if let Some(e) =
            evaluate_messages(t, self.game.as_mut(), self.trials, 0, &mut self.rng, false)?
        {
            self.evals.push(e);
        }
        Ok(())
    }
}

/// `final.json`: the final evaluation with its derived intervals (its (lever, message)
/// counts are in `final_messages.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct FinalInfo {
    pub epoch: usize,
    pub trials: usize,
    pub wins: u64,
    pub success: f64,
    pub success_interval: Option<crate::report::Interval>,
    pub mi_bits: Vec<f64>,
    pub mi_mm_bits: Vec<f64>,
    pub mi_mm_bits_mean: f64,
    pub mi_p_value: Option<f64>,
    pub success_equal: Option<f64>,
    pub success_unequal: Option<f64>,
    pub early_pull_rate: Option<f64>,
    /// The same trials played again with the messages intervened on (absent in run
    /// directories of earlier versions, as are the fields below).
    #[serde(default)]
    pub listening: Option<crate::probe::listening::Listening>,
    /// Trials won per test batch, the batch size, the 95 % t interval over batch means and
    /// the design effect of batch normalisation's coupling (`MessageEval::design_effect`).
    #[serde(default)]
    pub batch_size: usize,
    #[serde(default)]
    pub batch_wins: Vec<u32>,
    #[serde(default)]
    pub success_interval_batches: Option<crate::report::Interval>,
    #[serde(default)]
    pub design_effect: Option<f64>,
}

impl FinalInfo {
    /// The run's grade against `no_comm_floor`, as [`MessageEval::grade`] gives it (a
    /// `final.json` of an earlier version, without listening measures, grades none).
    pub fn grade(&self, no_comm_floor: f64) -> crate::probe::listening::Grade {
        crate::probe::listening::Grade::of_evaluation(
            self.success_interval.map_or(0.0, |c| c.lo),
            self.success_interval_batches.map(|c| c.lo),
            no_comm_floor,
            self.mi_p_value,
            self.listening.as_ref(),
        )
    }

    pub fn of(e: &MessageEval) -> Self {
        Self {
            epoch: e.epoch,
            trials: e.trials,
            wins: e.wins,
            success: e.success,
            success_interval: e.success_interval(),
            mi_bits: e.mi_bits.clone(),
            mi_mm_bits: e.mi_mm_bits.clone(),
            mi_mm_bits_mean: e.mi_mm_mean(),
            mi_p_value: e.mi_p_value,
            success_equal: e.success_equal,
            success_unequal: e.success_unequal,
            early_pull_rate: e.early_pull_rate,
            listening: e.listening.clone(),
            batch_size: e.batch_size,
            batch_wins: e.batch_wins.clone(),
            success_interval_batches: e.batch_interval(),
            design_effect: e.design_effect(),
        }
    }
}

/// Facts about a run that are not in the config: for `run.json`.
#[derive(Debug, Serialize)]
pub struct RunInfo {
    pub analysis: String,
    pub seed: u64,
    pub game: String,
    pub epochs: usize,
    pub dlg_analyze_version: &'static str,
    pub candle_version: &'static str,
    /// The commit of the source the binary was built from (None: not built in a git checkout).
    pub git_commit: Option<String>,
    /// The binary (commit, dirty tree, rustc) and this machine's CPU features and kernel path.
    pub build: crate::build_info::Build,
    pub wall_seconds: f64,
    pub epochs_per_second: f64,
    pub threads: usize,
    pub peak_rss_bytes: Option<u64>,
    pub first_epoch_test_success_095: Option<usize>,
    pub final_test_success: Option<f64>,
    /// Where the wall time went (absent in run directories of earlier versions).
    #[serde(default)]
    pub seconds: RunSeconds,
    /// "finished", or "diverged" (then `diverged` says where and why).
    pub outcome: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diverged: Option<Divergence>,
    /// Which process trained it (several may share a runs directory).
    pub host: String,
    pub pid: u32,
}

/// "2 of 10 runs diverged, and a diverged run is never averaged in: NAME (diverged at epoch
/// 3: ...); ...": the one wording of every command that meets diverged runs (`diverged`:
/// (run, where and why), of `total` runs).
pub fn diverged_runs_note(total: usize, diverged: &[(String, Divergence)]) -> String {
    let list: Vec<String> = diverged.iter().map(|(n, d)| format!("{n} ({d})")).collect();
    format!(
        "{} of {total} runs diverged, and a diverged run is never averaged in: {}",
        diverged.len(),
        list.join("; ")
    )
}

/// The divergence that the run directory `dir` records in its `run.json` (None: finished).
pub fn divergence_of(dir: &Path) -> std::result::Result<Option<Divergence>, String> {
    let path = dir.join("run.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?;
    let info: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| format!("`{}`: not valid JSON: {e}", path.display()))?;
    recorded_divergence(&info).map_err(|e| format!("`{}`: {e}", dir.display()))
}

/// `run.json`'s `outcome` of a run.
pub fn outcome_name(d: &Option<Divergence>) -> &'static str {
    if d.is_some() {
        "diverged"
    } else {
        "finished"
    }
}

/// The divergence a run directory's `run.json` records (None for a finished run, also of an
/// earlier version, which has no `outcome`).
pub fn recorded_divergence(
    info: &serde_json::Value,
) -> std::result::Result<Option<Divergence>, String> {
    match info.get("outcome").and_then(|o| o.as_str()) {
        None | Some("finished") => Ok(None),
        Some("diverged") => serde_json::from_value(info["diverged"].clone())
            .map(Some)
            .map_err(|e| format!("`run.json`: outcome `diverged` without its details: {e}")),
        Some(other) => Err(format!(
            "`run.json`: outcome `{other}`, not `finished` or `diverged`"
        )),
    }
}

pub use crate::build_info::CANDLE_VERSION;

/// What made a report, for its page header: [`crate::build_info::Build::line`].
pub fn provenance() -> String {
    crate::build_info::current().line()
}

/// Peak resident memory of this process (Linux `VmHWM`).
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// First epoch whose test success reached `level`.
pub fn first_epoch_reaching(r: &RunResult, level: f64) -> Option<usize> {
    r.epochs
        .iter()
        .find(|e| e.test_success.is_some_and(|s| s >= level))
        .map(|e| e.stats.epoch)
}

pub fn run_info(analysis: &str, r: &RunResult) -> RunInfo {
    RunInfo::of(RunFacts {
        analysis,
        seed: r.config.seed,
        game: r.config.game.name().to_string(),
        epochs: r.epochs.len(),
        wall_seconds: r.wall_seconds,
        seconds: r.seconds,
        tests: r
            .epochs
            .iter()
            .filter_map(|e| Some((e.stats.epoch, e.test_success?)))
            .collect(),
        diverged: &r.diverged,
    })
}

/// What a run's `run.json` takes from the run, flat or hierarchical.
pub struct RunFacts<'a> {
    pub analysis: &'a str,
    pub seed: u64,
    pub game: String,
    pub epochs: usize,
    pub wall_seconds: f64,
    pub seconds: RunSeconds,
    /// (epoch, success) of every greedy test, in order.
    pub tests: Vec<(usize, f64)>,
    pub diverged: &'a Option<Divergence>,
}

impl RunInfo {
    /// `run.json` of a run: its facts, and the versions, machine and process that made it.
    pub fn of(f: RunFacts<'_>) -> Self {
        let build = crate::build_info::current();
        Self {
            analysis: f.analysis.to_string(),
            seed: f.seed,
            game: f.game,
            epochs: f.epochs,
            dlg_analyze_version: env!("CARGO_PKG_VERSION"),
            candle_version: CANDLE_VERSION,
            git_commit: build.git_commit.clone(),
            build,
            wall_seconds: f.wall_seconds,
            epochs_per_second: f.epochs as f64 / f.seconds.epochs.max(1e-9),
            threads: candle_core::utils::get_num_threads(),
            peak_rss_bytes: peak_rss_bytes(),
            first_epoch_test_success_095: f.tests.iter().find(|t| t.1 >= 0.95).map(|t| t.0),
            final_test_success: f.tests.last().map(|t| t.1),
            seconds: f.seconds,
            outcome: outcome_name(f.diverged),
            diverged: f.diverged.clone(),
            host: crate::report::atomic::host_name(),
            pid: std::process::id(),
        }
    }
}

/// Write the run directory `dir` (staged, then moved into place).
pub fn write_run(dir: &Path, analysis: &str, r: &RunResult, force: bool) -> Result<()> {
    let staged = StagedDir::new(dir, Output::Run, force)?;
    write_run_files(staged.path(), analysis, r)?;
    staged.commit().map(|_| ())
}

/// The files of a run directory, into an existing directory.
pub fn write_run_files(dir: &Path, analysis: &str, r: &RunResult) -> Result<()> {
    let start = Instant::now();
    write_file(dir.join("config.toml"), r.config.to_toml().as_bytes())?;
    epochs_table(r).write_csv(dir.join("epochs.csv"))?;
    grad_steps_table(r).write_csv(dir.join("grad_steps.csv"))?;
    if !r.probe_summaries.is_empty() {
        probe_table(&r.probe_records).write_csv(dir.join("probe_trials.csv"))?;
        checkpoints_table(r).write_csv(dir.join("checkpoints.csv"))?;
    }
    if r.config.probe.batch_copy_episodes > 0 {
        probe_table(&r.batch_copies).write_csv(dir.join(BATCH_COPIES))?;
    }
    if r.config.probe.input_gradients {
        input_gradients_table(&r.input_gradients).write_csv(dir.join(INPUT_GRADIENTS))?;
    }
    if !r.message_evals.is_empty() {
        message_info_table(&r.message_evals).write_csv(dir.join("message_info.csv"))?;
        messages_table(&r.message_evals).write_csv(dir.join("messages.csv"))?;
    }
    write_final(dir, &r.final_eval)?;
    let record = RecordRef {
        epochs: &r.epochs,
        probe_summaries: &r.probe_summaries,
        success_probe_epoch: r.success_probe_epoch,
        message_evals: &r.message_evals,
        final_eval: &r.final_eval,
        flow: &r.flow,
        diverged: &r.diverged,
        input_gradients: &r.input_gradients,
    };
    write_record(dir, &record)?;
    let mut info = run_info(analysis, r);
    info.seconds.writing = start.elapsed().as_secs_f64();
    write_json(dir.join("run.json"), &info)
}

/// `final.json` and `final_messages.csv` of a run's final evaluation (none without one).
fn write_final(dir: &Path, f: &Option<MessageEval>) -> Result<()> {
    if let Some(f) = f {
        write_json(dir.join("final.json"), &FinalInfo::of(f))?;
        messages_table(std::slice::from_ref(f)).write_csv(dir.join("final_messages.csv"))?;
    }
    Ok(())
}

/// [`RECORD`] of a run: compact, since it is for the program (the CSVs are for reading) and a
/// long run's is large.
fn write_record(dir: &Path, record: &impl Serialize) -> Result<()> {
    let bytes = serde_json::to_vec(record)
        .map_err(|e| crate::error::Error::Other(format!("{RECORD}: cannot serialise: {e}")))?;
    write_file(dir.join(RECORD), &bytes)
}

/// The file of a run directory that holds its statistics exactly (the CSVs round them for
/// reading; reports are rebuilt from this file, see [`load_run`]).
pub const RECORD: &str = "record.json";

/// The records of the reference code's batch-copy diagnostic (`probe.batch_copy_episodes`),
/// in the columns of `probe_trials.csv`.
pub const BATCH_COPIES: &str = "batch_copies.csv";

/// The gradient at every input of every step at each checkpoint (`probe.input_gradients`).
pub const INPUT_GRADIENTS: &str = "input_gradients.csv";

/// What [`RECORD`] holds: every field of [`RunResult`] but the config (`config.toml`), the
/// per-trial probe records (`probe_trials.csv`, exact as written) and the timings (`run.json`).
#[derive(Serialize)]
struct RecordRef<'a> {
    epochs: &'a [EpochRow],
    probe_summaries: &'a [(usize, EpisodeGrads)],
    success_probe_epoch: Option<usize>,
    message_evals: &'a [MessageEval],
    final_eval: &'a Option<MessageEval>,
    #[serde(skip_serializing_if = "<[_]>::is_empty")]
    flow: &'a [(usize, FlowStats)],
    #[serde(skip_serializing_if = "Option::is_none")]
    diverged: &'a Option<Divergence>,
    #[serde(skip_serializing_if = "<[_]>::is_empty")]
    input_gradients: &'a [(usize, InputGrads)],
}

#[derive(serde::Deserialize)]
struct RecordOwned {
    epochs: Vec<EpochRow>,
    probe_summaries: Vec<(usize, EpisodeGrads)>,
    success_probe_epoch: Option<usize>,
    message_evals: Vec<MessageEval>,
    final_eval: Option<MessageEval>,
    #[serde(default)]
    flow: Vec<(usize, FlowStats)>,
    #[serde(default)]
    diverged: Option<Divergence>,
    #[serde(default)]
    input_gradients: Vec<(usize, InputGrads)>,
}

/// A finished run directory read back into the [`RunResult`] that wrote it: bit for bit the
/// same statistics and records (timings aside), so that a report built from run directories is
/// the report built from the runs in memory. A damaged directory gives `Err` with a one-line
/// reason naming the file.
pub fn load_run(dir: &Path) -> std::result::Result<RunResult, String> {
    let files = read_run_dir(dir)?;
    let cfg_path = dir.join("config.toml");
    let config = std::fs::read_to_string(&cfg_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", cfg_path.display()))
        .and_then(|t| {
            Config::from_toml(&t, &cfg_path.display().to_string()).map_err(|e| e.to_string())
        })?;
    let rec_path = dir.join(RECORD);
    let text = std::fs::read_to_string(&rec_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", rec_path.display()))?;
    let rec: RecordOwned = serde_json::from_str(&text)
        .map_err(|e| format!("`{}`: not a run record: {e}", rec_path.display()))?;
    if rec.epochs.len() != files.rows.len() {
        return Err(format!(
            "`{}`: {} epochs, but `epochs.csv` has {}",
            rec_path.display(),
            rec.epochs.len(),
            files.rows.len()
        ));
    }
    let trials_path = dir.join("probe_trials.csv");
    let probe_records = if rec.probe_summaries.is_empty() {
        Vec::new()
    } else {
        read_probe_trials(&trials_path).map_err(|e| format!("`{}`: {e}", trials_path.display()))?
    };
    let copies_path = dir.join(BATCH_COPIES);
    let batch_copies = if config.probe.batch_copy_episodes == 0 {
        Vec::new()
    } else {
        read_probe_trials(&copies_path).map_err(|e| format!("`{}`: {e}", copies_path.display()))?
    };
    let num = |k: &str| files.info[k].as_f64().unwrap_or(f64::NAN);
    let wall_seconds = num("wall_seconds");
    let seconds = serde_json::from_value(files.info["seconds"].clone()).unwrap_or_default();
    Ok(RunResult {
        config,
        seconds,
        epochs: rec.epochs,
        probe_summaries: rec.probe_summaries,
        probe_records,
        wall_seconds,
        success_probe_epoch: rec.success_probe_epoch,
        message_evals: rec.message_evals,
        final_eval: rec.final_eval,
        flow: rec.flow,
        diverged: rec.diverged,
        batch_copies,
        input_gradients: rec.input_gradients,
    })
}
