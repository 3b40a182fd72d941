//! The numbers of the report: per-seed final evaluations judged against the exact floors, the
//! paper-scope gradient statistics (step-1 message, one direction, per trial, bits apart), the
//! pooled statistics the engine records, the tests across seeds, and `summary.json`.

use super::verdict::{verdict, ScopeAt, SeedOutcome, SeriesOutcome, VerdictInputs};
use super::*;
use crate::experiments::scaffold::{describe_config, final_mean, test_points};
use crate::game::floor::{floors, Floors};
use crate::learn::stop::RunSeconds;
use crate::probe::listening::{Grade, Listening};
use crate::probe::step1::{
    share_above, step1_magnitudes, MagnitudeStats, PAPER_DIRECTION as PAPER_DIRECTION_AGENTS,
};
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{clopper_pearson, quantile, Interval};
use crate::run::FinalInfo;

/// Magnitudes a message gradient must exceed to count as "not vanished" (absolute).
pub const THRESHOLDS: [f64; 2] = [1e-8, 1e-6];
/// The relative bar: a share of the matched long-term test's median magnitude, same epoch.
pub const RELATIVE_BAR: f64 = 0.01;
/// The significance level of the lever-message permutation test for "learned a protocol".
pub use crate::probe::messages::PROTOCOL_MI_ALPHA as MI_ALPHA;

/// The two directions of the step-1 message. The paper's Figures 5 and 6 show agent 2's
/// message as agent 1 receives it (our agents are numbered from 0).
pub const DIRECTIONS: [(usize, usize, &str); 2] = [(1, 0, "2->1"), (0, 1, "1->2")];
/// The paper's direction.
pub const PAPER_DIRECTION: &str = "2->1";

/// One run's final evaluation, judged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedRow {
    pub series: String,
    pub seed: u64,
    pub trials: usize,
    pub success: f64,
    pub success_lo: f64,
    pub success_hi: f64,
    pub no_comm_floor: f64,
    /// Miller-Madow corrected lever-message MI of the step-1 messages, mean over senders.
    pub mi_bits: f64,
    pub mi_p_value: f64,
    pub above_floor: bool,
    pub informative: bool,
    /// Above the floor and informative: the seed learned a protocol.
    pub protocol: bool,
    /// The lower end of the 95 % t interval over the evaluation's batch means, and the design
    /// effect of batch normalisation's coupling of a batch's trials.
    pub success_lo_batches: Option<f64>,
    pub design_effect: Option<f64>,
    /// Full, partial or no protocol ([`Grade`]): success (the lower of the two bounds),
    /// information and listening.
    pub grade: Grade,
    /// The final evaluation's trials played again with the messages intervened on.
    pub listening: Option<ListeningRow>,
    /// Mean of the last 10 test batches during training (the reference code's measure).
    pub last_tests_mean: Option<f64>,
}

/// A seed's listening measures, as `summary.json` and `seeds.csv` give them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ListeningRow {
    /// Shuffling the messages lowers success on the same trials (sign test at 1 %).
    pub listening: bool,
    pub shuffled_success: f64,
    pub constant_success: f64,
    pub flipped_success: f64,
    /// The share of trials in which some agent acts differently with shuffled messages.
    pub action_change_share: f64,
    /// The one-sided sign test's p-value of "shuffling does not lower success".
    pub shuffled_p_drop: f64,
}

impl ListeningRow {
    pub fn of(l: &Listening) -> Self {
        Self {
            listening: l.listening(),
            shuffled_success: l.shuffled.success,
            constant_success: l.constant.success,
            flipped_success: l.flipped.success,
            action_change_share: l.shuffled.action_change_share,
            shuffled_p_drop: l.shuffled.p_drop,
        }
    }
}

/// The paper-scope statistic of one run at one checkpoint, one direction and one bit (`bit`
/// None: both bits pooled), over the probe's trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScopeRow {
    pub series: String,
    pub seed: u64,
    pub epoch: usize,
    pub direction: String,
    pub bit: Option<usize>,
    pub trials: usize,
    pub nonzero_frac: f64,
    pub above_1e8: f64,
    pub above_1e6: f64,
    /// Share above `RELATIVE_BAR` x the matched long-term test's median (None without one).
    pub above_relative: Option<f64>,
    pub mean_abs_nonzero: Option<f64>,
    pub median_abs: Option<f64>,
}

/// The judged final evaluation of every run of a series.
pub(super) fn seed_rows(id: SeriesId, runs: &[RunResult], floor: &Floors) -> Vec<SeedRow> {
    runs.iter()
        .filter_map(|r| {
            let eval = r.final_eval.as_ref()?;
            let f = FinalInfo::of(eval);
            let ci = f.success_interval.unwrap_or(Interval { lo: 0.0, hi: 1.0 });
            let p = f.mi_p_value.unwrap_or(1.0);
            let above_floor = ci.lo > floor.no_comm;
            let informative = p < MI_ALPHA;
            debug_assert_eq!(
                above_floor && informative,
                eval.shows_protocol(floor.no_comm)
            );
            Some(SeedRow {
                series: id.key().into(),
                seed: r.config.seed,
                trials: f.trials,
                success: f.success,
                success_lo: ci.lo,
                success_hi: ci.hi,
                no_comm_floor: floor.no_comm,
                mi_bits: f.mi_mm_bits_mean,
                mi_p_value: p,
                above_floor,
                informative,
                protocol: above_floor && informative,
                success_lo_batches: eval.batch_interval().map(|c| c.lo),
                design_effect: eval.design_effect(),
                grade: eval.grade(floor.no_comm),
                listening: eval.listening.as_ref().map(ListeningRow::of),
                last_tests_mean: final_test(std::slice::from_ref(r))[0],
            })
        })
        .collect()
}

pub(super) fn seeds_table(rows: &[SeedRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("trials", rows.iter().map(|r| r.trials as u64).collect())
        .col_f64("success", rows.iter().map(|r| r.success).collect())
        .col_f64("success_lo95", rows.iter().map(|r| r.success_lo).collect())
        .col_f64("success_hi95", rows.iter().map(|r| r.success_hi).collect())
        .col_opt_f64(
            "success_lo95_batches",
            rows.iter().map(|r| r.success_lo_batches).collect(),
        )
        .col_opt_f64(
            "design_effect",
            rows.iter().map(|r| r.design_effect).collect(),
        )
        .col_f64(
            "no_comm_floor",
            rows.iter().map(|r| r.no_comm_floor).collect(),
        )
        .col_f64("mi_bits_mm", rows.iter().map(|r| r.mi_bits).collect())
        .col_f64("mi_p_value", rows.iter().map(|r| r.mi_p_value).collect())
        .col_str(
            "above_floor",
            rows.iter().map(|r| yes_no(r.above_floor)).collect(),
        )
        .col_str(
            "informative",
            rows.iter().map(|r| yes_no(r.informative)).collect(),
        )
        .col_str(
            "protocol",
            rows.iter().map(|r| yes_no(r.protocol)).collect(),
        )
        .col_str(
            "grade",
            rows.iter().map(|r| r.grade.name().to_string()).collect(),
        )
        .col_str(
            "listening",
            rows.iter()
                .map(|r| {
                    r.listening
                        .as_ref()
                        .map_or("n/a".into(), |l| yes_no(l.listening))
                })
                .collect(),
        )
        .col_opt_f64(
            "shuffled_success",
            listening_col(rows, |l| l.shuffled_success),
        )
        .col_opt_f64(
            "constant_success",
            listening_col(rows, |l| l.constant_success),
        )
        .col_opt_f64(
            "flipped_success",
            listening_col(rows, |l| l.flipped_success),
        )
        .col_opt_f64(
            "action_change_share",
            listening_col(rows, |l| l.action_change_share),
        )
        .col_opt_f64(
            "shuffled_p_drop",
            listening_col(rows, |l| l.shuffled_p_drop),
        )
        .col_opt_f64(
            "last_tests_mean",
            rows.iter().map(|r| r.last_tests_mean).collect(),
        )
}

fn listening_col(rows: &[SeedRow], f: fn(&ListeningRow) -> f64) -> Vec<Option<f64>> {
    rows.iter().map(|r| r.listening.as_ref().map(f)).collect()
}

fn yes_no(b: bool) -> String {
    if b { "yes" } else { "no" }.into()
}

/// The median |g| of the paper-direction step-1 messages of a series at `epoch`, pooled over
/// its seeds: the bar of "above 1 % of the long-term test's median".
pub(super) fn pooled_median(runs: &[RunResult], epoch: usize) -> Option<f64> {
    let all: Vec<f64> = runs
        .iter()
        .flat_map(|r| step1_magnitudes(&r.probe_records, epoch, PAPER_DIRECTION_AGENTS, None))
        .collect();
    quantile(&all, 0.5)
}

/// The long-term test series a series' magnitudes are measured against: same cell.
pub(super) fn reference_of(h: &H4Runs, id: SeriesId) -> Option<SeriesId> {
    let cell = |s: SeriesId| {
        h.runs
            .get(&s)
            .and_then(|r| r.first())
            .map(|r| r.config.model.rnn)
    };
    let mine = cell(id)?;
    [SeriesId::WaitingMatched, SeriesId::Waiting]
        .into_iter()
        .find(|&w| cell(w) == Some(mine))
}

/// Every paper-scope row of the report: per series, seed, checkpoint, direction, and bit
/// (each bit, then both pooled).
pub(super) fn scope_rows(h: &H4Runs) -> Vec<ScopeRow> {
    let mut rows = Vec::new();
    for (&id, runs) in &h.runs {
        let reference = reference_of(h, id).and_then(|w| h.runs.get(&w));
        let bits = runs.first().map_or(0, |r| r.config.model.comm_bits);
        // The bar depends on the epoch only: one median per checkpoint, not one per run.
        let mut bars: BTreeMap<usize, Option<f64>> = BTreeMap::new();
        for r in runs {
            for &(epoch, _) in &r.probe_summaries {
                let bar = *bars.entry(epoch).or_insert_with(|| {
                    reference
                        .and_then(|w| pooled_median(w, epoch))
                        .map(|m| RELATIVE_BAR * m)
                });
                for &(s, rc, name) in &DIRECTIONS {
                    for bit in (0..bits).map(Some).chain([None]) {
                        let g = step1_magnitudes(&r.probe_records, epoch, (s, rc), bit);
                        let Some(stats) = MagnitudeStats::of(&g) else {
                            continue;
                        };
                        let share = |t: f64| share_above(&g, t);
                        rows.push(ScopeRow {
                            series: id.key().into(),
                            seed: r.config.seed,
                            epoch,
                            direction: name.into(),
                            bit,
                            trials: stats.n,
                            nonzero_frac: stats.nonzero_frac,
                            above_1e8: share(THRESHOLDS[0]),
                            above_1e6: share(THRESHOLDS[1]),
                            above_relative: bar.map(share),
                            mean_abs_nonzero: stats.mean_abs_nonzero,
                            median_abs: quantile(&g, 0.5),
                        });
                    }
                }
            }
        }
    }
    rows
}

pub(super) fn scope_table(rows: &[ScopeRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("epoch", rows.iter().map(|r| r.epoch as u64).collect())
        .col_str(
            "direction",
            rows.iter().map(|r| r.direction.clone()).collect(),
        )
        .col_str(
            "bit",
            rows.iter()
                .map(|r| r.bit.map_or("both".into(), |b| (b + 1).to_string()))
                .collect(),
        )
        .col_u64("trials", rows.iter().map(|r| r.trials as u64).collect())
        .col_f64(
            "nonzero_frac",
            rows.iter().map(|r| r.nonzero_frac).collect(),
        )
        .col_f64("above_1e-8", rows.iter().map(|r| r.above_1e8).collect())
        .col_f64("above_1e-6", rows.iter().map(|r| r.above_1e6).collect())
        .col_opt_f64(
            "above_1pct_longterm_median",
            rows.iter().map(|r| r.above_relative).collect(),
        )
        .col_opt_f64(
            "mean_abs_nonzero",
            rows.iter().map(|r| r.mean_abs_nonzero).collect(),
        )
        .col_opt_f64("median_abs", rows.iter().map(|r| r.median_abs).collect())
}

/// `send_steps.csv`: the pooled checkpoint statistics split by the step a message was sent.
pub(super) fn send_steps_table(h: &H4Runs) -> Table {
    let mut rows: Vec<(String, u64, u64, u64, &crate::probe::GradAccum)> = Vec::new();
    for (id, runs) in &h.runs {
        for r in runs {
            for (epoch, g) in &r.probe_summaries {
                for (step, acc) in &g.by_send_step {
                    rows.push((
                        id.key().into(),
                        r.config.seed,
                        *epoch as u64,
                        *step as u64,
                        acc,
                    ));
                }
            }
        }
    }
    Table::new()
        .col_str("series", rows.iter().map(|r| r.0.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.1).collect())
        .col_u64("epoch", rows.iter().map(|r| r.2).collect())
        .col_u64("send_step", rows.iter().map(|r| r.3).collect())
        .col_u64("count", rows.iter().map(|r| r.4.count).collect())
        .col_opt_f64(
            "nonzero_frac",
            rows.iter().map(|r| r.4.nonzero_frac()).collect(),
        )
        .col_opt_f64(
            "mean_abs_nonzero",
            rows.iter().map(|r| r.4.mean_abs_nonzero()).collect(),
        )
}

/// The paper-scope rows of one series, epoch, the paper's direction and both bits pooled:
/// one per seed.
pub(super) fn scope_of(rows: &[ScopeRow], id: SeriesId, epoch: usize) -> Vec<&ScopeRow> {
    rows.iter()
        .filter(|r| {
            r.series == id.key()
                && r.epoch == epoch
                && r.direction == PAPER_DIRECTION
                && r.bit.is_none()
        })
        .collect()
}

/// A series' count of seeds with a protocol, with its exact 95 % interval.
#[derive(Debug, Clone, Serialize)]
pub struct ProtocolCount {
    pub seeds_with_protocol: usize,
    pub seeds: usize,
    pub share_ci95: Option<Interval>,
    pub floors: Floors,
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    /// The runs' own wall time, summed (not in summary.json, which depends on the runs only).
    #[serde(skip)]
    pub run_seconds: RunSeconds,
    pub key_epochs: Vec<usize>,
    /// The success bars per game: pull on arrival, the exact best without message content,
    /// and the oracle.
    pub floors: BTreeMap<String, Floors>,
    /// Per series: how many seeds learned a protocol.
    pub protocol: BTreeMap<String, ProtocolCount>,
    /// The per-seed final evaluations (also `seeds.csv`).
    pub seed_rows: Vec<SeedRow>,
    /// "series/statistic@epoch" -> mean over seeds (flat, sorted: easy to diff and to regress).
    /// `paper_*` statistics are the paper's scope (step-1 message, agent 2 -> agent 1, per
    /// trial); the others pool every delivered message.
    pub headline: BTreeMap<String, f64>,
    /// Same keys, std over seeds.
    pub headline_std: BTreeMap<String, f64>,
    /// The regression baseline's statistics: the final evaluations and, at the key epochs,
    /// the gradient shares and magnitudes (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    pub tests: BTreeMap<String, TestResult>,
    pub fig4_epochs: BTreeMap<String, Option<usize>>,
    /// The correct-routing DLG changed one setting at a time (None without `robustness`).
    pub robustness: Option<crate::experiments::sensitivity::Summary>,
    pub verdict: Vec<String>,
}

/// The robustness section's grades: the correct-routing DLG series as its base, then the
/// variants.
pub(super) fn robustness_summary(
    h: &H4Runs,
    quick: bool,
) -> Option<crate::experiments::sensitivity::Summary> {
    use crate::experiments::sensitivity::{summarise, ArmView, BASE};
    let (sens, arms) = h.robustness.as_ref()?;
    let base = ArmView {
        name: BASE,
        sets: &[],
        runs: h.runs.get(&SeriesId::DlgCorrect)?.iter().collect(),
    };
    let views: Vec<ArmView> = std::iter::once(base)
        .chain(arms.iter().map(|a| a.view()))
        .collect();
    Some(summarise(sens, &views, quick))
}

/// Compute the summary and the verdict from the runs.
pub fn summarise(h: &H4Runs, quick: bool) -> Summary {
    summarise_scope(h, &scope_rows(h), quick)
}

/// [`summarise`] with the paper-scope rows already computed (the report writes them too).
pub(super) fn summarise_scope(h: &H4Runs, scope: &[ScopeRow], quick: bool) -> Summary {
    let mut headline = BTreeMap::new();
    let mut headline_std = BTreeMap::new();
    let mut spread = HeadlineSpread::new("hypothesis4", quick, &h.seeds);
    // `kind`: the statistic's kind if it goes into the baseline.
    let mut put = |k: String, v: Option<MeanStd>, kind: Option<Kind>| {
        if let Some(m) = v {
            if let Some(kind) = kind {
                spread.put(k.clone(), Some(Statistic::from_mean_std(m, kind)));
            }
            headline.insert(k.clone(), m.mean);
            headline_std.insert(k, m.std);
        }
    };
    let mut floor_map = BTreeMap::new();
    let mut protocol = BTreeMap::new();
    let mut seed_table = Vec::new();
    let mut outcomes = Vec::new();
    let mut tests = BTreeMap::new();
    for (&id, runs) in &h.runs {
        let cfg = &runs[0].config;
        let Some(fl) = floors(cfg.game, cfg.nsteps()) else {
            continue;
        };
        floor_map.insert(cfg.game.name().to_string(), fl);
        let rows = seed_rows(id, runs, &fl);
        let k = rows.iter().filter(|r| r.protocol).count();
        protocol.insert(
            id.key().to_string(),
            ProtocolCount {
                seeds_with_protocol: k,
                seeds: rows.len(),
                share_ci95: clopper_pearson(k as u64, rows.len() as u64, 0.05),
                floors: fl,
            },
        );
        let some = |f: fn(&SeedRow) -> f64| -> Vec<Option<f64>> {
            rows.iter().map(|r| Some(f(r))).collect()
        };
        put(
            format!("{}/final_success", id.key()),
            mean_std(&some(|r| r.success)),
            Some(Kind::Share),
        );
        put(
            format!("{}/final_mi_bits", id.key()),
            mean_std(&some(|r| r.mi_bits)),
            Some(Kind::Bits),
        );
        put(
            format!("{}/protocol_share", id.key()),
            mean_std(&some(|r| f64::from(u8::from(r.protocol)))),
            Some(Kind::Share),
        );
        put(
            format!("{}/final_test_success", id.key()),
            mean_std(&final_test(runs)),
            Some(Kind::Share),
        );
        outcomes.push((
            id,
            SeriesOutcome {
                label: series_label(h, id, cfg),
                cell: cell_name(cfg),
                floors: fl,
                seeds: rows
                    .iter()
                    .map(|r| SeedOutcome {
                        seed: r.seed,
                        trials: r.trials,
                        success: r.success,
                        ci: Interval {
                            lo: r.success_lo,
                            hi: r.success_hi,
                        },
                        mi_bits: r.mi_bits,
                        p_value: r.mi_p_value,
                        grade: r.grade,
                        listening: r.listening.clone(),
                    })
                    .collect(),
            },
        ));
        seed_table.extend(rows);
    }

    // Checkpoint statistics: paper scope and pooled.
    let all_epochs: Vec<usize> = {
        let mut e: Vec<usize> = h.cfg.dlg.probe.checkpoints.clone();
        e.extend(&h.cfg.waiting.probe.checkpoints);
        e.sort();
        e.dedup();
        e
    };
    let pooled = |id: SeriesId, epoch: usize, magnitude: bool| -> Vec<Option<f64>> {
        h.runs.get(&id).map_or(Vec::new(), |rs| {
            at_checkpoint(rs, epoch, |g| {
                if magnitude {
                    g.mean_abs_nonzero()
                } else {
                    g.nonzero_frac()
                }
            })
        })
    };
    let mut scope_at: BTreeMap<(SeriesId, usize), Vec<ScopeAt>> = BTreeMap::new();
    for &id in h.runs.keys() {
        for &e in &all_epochs {
            let key = h.cfg.key_epochs.contains(&e);
            let share = key.then_some(Kind::Share);
            let magnitude = key.then_some(Kind::Magnitude);
            put(
                format!("{}/nonzero_frac@{e}", id.key()),
                mean_std(&pooled(id, e, false)),
                share,
            );
            put(
                format!("{}/mean_abs_nonzero@{e}", id.key()),
                mean_std(&pooled(id, e, true)),
                magnitude,
            );
            let rows = scope_of(scope, id, e);
            if rows.is_empty() {
                continue;
            }
            let col = |f: &dyn Fn(&ScopeRow) -> Option<f64>| -> Vec<Option<f64>> {
                rows.iter().map(|r| f(r)).collect()
            };
            put(
                format!("{}/paper_nonzero_frac@{e}", id.key()),
                mean_std(&col(&|r| Some(r.nonzero_frac))),
                share,
            );
            put(
                format!("{}/paper_above_1e-8@{e}", id.key()),
                mean_std(&col(&|r| Some(r.above_1e8))),
                share,
            );
            put(
                format!("{}/paper_above_1e-6@{e}", id.key()),
                mean_std(&col(&|r| Some(r.above_1e6))),
                share,
            );
            put(
                format!("{}/paper_above_1pct_longterm_median@{e}", id.key()),
                mean_std(&col(&|r| r.above_relative)),
                share,
            );
            put(
                format!("{}/paper_mean_abs_nonzero@{e}", id.key()),
                mean_std(&col(&|r| r.mean_abs_nonzero)),
                magnitude,
            );
            scope_at.insert(
                (id, e),
                rows.iter()
                    .map(|r| ScopeAt {
                        nonzero_frac: r.nonzero_frac,
                        above_1e8: r.above_1e8,
                        above_1e6: r.above_1e6,
                        above_relative: r.above_relative,
                        mean_abs_nonzero: r.mean_abs_nonzero,
                    })
                    .collect(),
            );
        }
    }

    let dlg_cell = h
        .runs
        .get(&SeriesId::DlgCorrect)
        .and_then(|r| r.first())
        .map(|r| cell_name(&r.config));
    let matched = h
        .runs
        .contains_key(&SeriesId::DlgCorrect)
        .then(|| reference_of(h, SeriesId::DlgCorrect))
        .flatten();
    let paper = paper_points();
    let paper_at = |e: usize| paper.iter().find(|p| p.0 == e as f64).and_then(|p| p.1);
    let inputs = VerdictInputs {
        paper_fig5: (paper_at(0), paper_at(1000)),
        first_epoch: *h.cfg.dlg.probe.checkpoints.iter().min().unwrap_or(&0),
        key_epochs: h.cfg.key_epochs.clone(),
        scope: scope_at,
        matched_reference: matched,
        dlg_cell: dlg_cell.clone(),
        outcomes,
        dlg_settings: describe_config(&h.cfg.dlg),
        quick,
        matched_success: matched.and_then(|r| {
            super::matched::matched_success(h, r, dlg_cell.clone().unwrap_or_default())
        }),
    };
    let (mut verdict, verdict_tests) = verdict(&inputs);
    tests.extend(verdict_tests);
    if !quick {
        verdict.extend(super::batch_copies::verdict(&h.batch_copies, &paper));
        verdict.extend(super::inputs::verdict(&h.input_gradients));
    }
    let robustness = robustness_summary(h, quick);
    if let Some(r) = robustness.as_ref().filter(|_| !quick) {
        // After the claim: over which settings it holds.
        let body: Vec<&str> = r.verdict.iter().skip(1).map(String::as_str).collect();
        verdict.push(format!(
            "Robustness of the correct-routing result (`robustness` in the settings; one setting changed at a time): {}",
            body.join(" ")
        ));
    }
    Summary {
        quick,
        seeds: h.seeds.clone(),
        run_seconds: h
            .runs
            .values()
            .flatten()
            .map(|r| r.seconds)
            .sum::<RunSeconds>()
            + h.other_runs.1,
        key_epochs: h.cfg.key_epochs.clone(),
        floors: floor_map,
        protocol,
        seed_rows: seed_table,
        headline,
        headline_std,
        headline_spread: spread,
        tests,
        fig4_epochs: h
            .fig4_epochs
            .iter()
            .map(|(s, e)| (s.to_string(), *e))
            .collect(),
        robustness,
        verdict,
    }
}

/// The series' label, with its optimiser where the report compares two.
pub(super) fn series_label(h: &H4Runs, id: SeriesId, cfg: &Config) -> String {
    let dlg = matches!(
        id,
        SeriesId::DlgCorrect | SeriesId::DlgPaper | SeriesId::DlgCorrectAlt | SeriesId::DlgPaperAlt
    );
    if h.cfg.alt_optimizer.is_some() && dlg {
        let routing = match cfg.train.routing {
            Routing::Correct => "correct routing",
            Routing::Paper => "paper's routing",
        };
        format!("DLG, {routing}, {}", cfg.train.optimizer.name())
    } else {
        id.label().into()
    }
}

/// "GRU" or "LSTM", for sentences.
pub(super) fn cell_name(cfg: &Config) -> String {
    cfg.model.rnn.name().to_string()
}

/// Per run: the mean of its last 10 greedy test batches (as the reference code's `te_r`).
pub(super) fn final_test(runs: &[RunResult]) -> Vec<Option<f64>> {
    runs.iter()
        .map(|r| final_mean(&test_points(r), 10))
        .collect()
}
