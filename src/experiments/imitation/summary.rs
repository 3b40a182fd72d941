//! The report's numbers: each seed's final evaluation and its solution named from the data,
//! the naive baseline, the oracle, the computed verdict, `seeds.csv`.

use std::collections::BTreeMap;

use serde::Serialize;

use super::{Hypothesis, ImitationRuns};
use crate::config::Config;
use crate::experiments::scaffold::{final_mean, first_reaching, run_grade, test_points};
use crate::game::make_game;
use crate::learn::stop::RunSeconds;
use crate::probe::listening::Grade;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{mean, sig, std, Table};
use crate::rng::rng_for;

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
    /// Full, partial or no protocol from the final evaluation (success, information,
    /// listening; `probe::listening`), and whether its receivers act on the messages.
    pub grade: Option<Grade>,
    pub listening: Option<bool>,
    /// Final success with the messages shuffled across trials.
    pub shuffled_success: Option<f64>,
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
    pub run_seconds: RunSeconds,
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
            let tests = test_points(run);
            let mi = last.mi_mean();
            SeedResult {
                seed: run.config.seed,
                final_epoch: last.epoch,
                final_success: last.success,
                final_trials: last.trials,
                last10_test_success: final_mean(&tests, 10),
                first_epoch_test_success_095: first_reaching(&tests, 0.95),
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
                grade: run_grade(run).map(|g| g.0),
                listening: run
                    .final_eval
                    .as_ref()
                    .and_then(|f| f.listening.as_ref())
                    .map(|l| l.listening()),
                shuffled_success: run
                    .final_eval
                    .as_ref()
                    .and_then(|f| f.listening.as_ref())
                    .map(|l| l.shuffled.success),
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
        run_seconds: r.runs.iter().map(|x| x.seconds).sum(),
    };
    summary.verdict = verdict(&summary);
    summary.verdict.push(grades_sentence(&summary));
    summary
}

/// The seeds by grade: how many learned a full or partial protocol their receivers act on.
fn grades_sentence(s: &ImitationSummary) -> String {
    let count = |g: Grade| s.per_seed.iter().filter(|x| x.grade == Some(g)).count();
    let listening = s
        .per_seed
        .iter()
        .filter(|x| x.listening == Some(true))
        .count();
    format!(
        "Grades of the final evaluations (full: success at least {} at the lower end of its interval and the receivers listen; partial: above the no-communication floor, informative and listening; none: anything else): full {}, partial {}, none {} of {}; the receivers act on the messages (shuffling them across trials lowers success on the same trials) in {listening} of {} seeds.",
        crate::report::sig(crate::probe::listening::FULL_SUCCESS),
        count(Grade::Full),
        count(Grade::Partial),
        s.per_seed.len() - count(Grade::Full) - count(Grade::Partial),
        s.per_seed.len(),
        s.per_seed.len(),
    )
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

pub(super) fn seeds_table(s: &ImitationSummary) -> Table {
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
        .col_str(
            "grade",
            p.iter()
                .map(|x| x.grade.map_or("n/a", Grade::name).to_string())
                .collect(),
        )
        .col_opt_f64(
            "shuffled_success",
            p.iter().map(|x| x.shuffled_success).collect(),
        )
        .col_u64(
            "naive_phase_evaluations",
            p.iter().map(|x| x.naive_phase.len() as u64).collect(),
        )
}
