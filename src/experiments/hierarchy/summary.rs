//! The report's numbers: Table 3 beside the paper's, the learned goals, the headline
//! statistics with the gradients at every checkpoint, the computed verdict, and their CSV
//! tables.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::probe::listening::Grade;

use super::{paper_table3, HierarchyRuns, RunView, SeriesId};
use crate::config::HierarchySchedule;
use crate::experiments::scaffold::{final_mean, first_reaching};
use crate::game::hierarchy::coordinating_goal;
use crate::learn::hierarchy::{self as hier, GoalSample};
use crate::learn::stop::RunSeconds;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{fmt_mean_std as fmt, mean_std, sig, MeanStd, Table};

/// Table 3 level.
const LEVEL: f64 = 0.95;

/// One row of Table 3.
#[derive(Debug, Clone, Serialize)]
pub struct Table3Row {
    pub series: String,
    pub policy: String,
    pub final_success: Option<MeanStd>,
    pub first_epoch_095: Option<MeanStd>,
    pub reached: usize,
    /// Seeds whose final performance (mean of the last tests) is at least 0.95.
    pub held: usize,
    pub seeds: usize,
    pub per_seed_final: Vec<Option<f64>>,
    pub per_seed_first_epoch: Vec<Option<usize>>,
    pub paper_performance: Option<f64>,
    pub paper_epoch: Option<f64>,
    /// Success over each run's final evaluation (at least 3000 greedy trials), mean over seeds.
    pub final_eval_success: Option<MeanStd>,
    /// The exact best success without message content (None: the level does not talk).
    pub no_comm_floor: Option<f64>,
    /// Seeds whose final-evaluation interval lies above the floor with informative messages.
    pub protocol: Option<usize>,
    /// Seeds per grade (full, partial, none) of the final evaluations, as in `hypothesis4`
    /// (None: the level does not talk). A seed without a final evaluation is graded none.
    pub grades: Option<[usize; 3]>,
    /// Seeds whose receivers act on the messages (shuffling them lowers success).
    pub listening: Option<usize>,
}

/// The success bar of a series without message content: `game::floor`.
pub(super) fn floor_of(id: SeriesId) -> Option<f64> {
    use crate::game::floor::{floors, hierarchy_floors};
    use crate::game::GameKind;
    match id {
        SeriesId::Upper => floors(GameKind::Upper, 2).map(|f| f.no_comm),
        SeriesId::Combined | SeriesId::CombinedOther => Some(hierarchy_floors().no_comm),
        SeriesId::FlatDlg => floors(GameKind::Dlg, 8).map(|f| f.no_comm),
        SeriesId::Lower => None,
    }
}

/// The grade of a run of series `id` from its final evaluation against the series' floor
/// (a seed without a final evaluation is graded none; None: the level does not talk).
pub(super) fn grade_of(id: SeriesId, r: &RunView) -> Option<Grade> {
    floor_of(id).map(|f| r.final_eval.as_ref().map_or(Grade::None, |e| e.grade(f)))
}

fn table3_rows(h: &HierarchyRuns) -> Vec<Table3Row> {
    let paper = paper_table3();
    h.runs
        .iter()
        .filter_map(|(id, rs)| {
            let policy = id.paper_row()?;
            let p = paper.iter().find(|p| p.0 == policy);
            let finals: Vec<Option<f64>> = rs
                .iter()
                .map(|r| final_mean(&r.tests, h.cfg.final_tests))
                .collect();
            let firsts: Vec<Option<usize>> =
                rs.iter().map(|r| first_reaching(&r.tests, LEVEL)).collect();
            let floor = floor_of(*id);
            let evals: Vec<Option<f64>> = rs
                .iter()
                .map(|r| r.final_eval.as_ref().map(|e| e.success))
                .collect();
            Some(Table3Row {
                final_eval_success: mean_std(&evals),
                no_comm_floor: floor,
                protocol: floor.map(|f| {
                    rs.iter()
                        .filter(|r| r.final_eval.as_ref().is_some_and(|e| e.shows_protocol(f)))
                        .count()
                }),
                grades: floor.map(|_| {
                    let grades: Vec<Option<Grade>> = rs.iter().map(|r| grade_of(*id, r)).collect();
                    Grade::ALL.map(|g| grades.iter().filter(|x| **x == Some(g)).count())
                }),
                listening: floor.map(|_| {
                    rs.iter()
                        .filter(|r| {
                            r.final_eval
                                .as_ref()
                                .and_then(|e| e.listening.as_ref())
                                .is_some_and(|l| l.listening())
                        })
                        .count()
                }),
                series: id.key().into(),
                policy: id.label().into(),
                final_success: mean_std(&finals),
                first_epoch_095: mean_std(
                    &firsts
                        .iter()
                        .map(|e| e.map(|e| e as f64))
                        .collect::<Vec<_>>(),
                ),
                reached: firsts.iter().flatten().count(),
                held: finals.iter().flatten().filter(|&&f| f >= LEVEL).count(),
                seeds: rs.len(),
                per_seed_final: finals,
                per_seed_first_epoch: firsts,
                paper_performance: p.map(|p| p.1),
                paper_epoch: p.map(|p| p.2),
            })
        })
        .collect()
}

pub(super) fn table3_table(rows: &[Table3Row]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("policy", rows.iter().map(|r| r.policy.clone()).collect())
        .col_opt_f64(
            "final_test_success_mean",
            rows.iter()
                .map(|r| r.final_success.map(|m| m.mean))
                .collect(),
        )
        .col_opt_f64(
            "final_test_success_std",
            rows.iter()
                .map(|r| r.final_success.map(|m| m.std))
                .collect(),
        )
        .col_opt_f64(
            "first_epoch_095_mean",
            rows.iter()
                .map(|r| r.first_epoch_095.map(|m| m.mean))
                .collect(),
        )
        .col_opt_f64(
            "first_epoch_095_std",
            rows.iter()
                .map(|r| r.first_epoch_095.map(|m| m.std))
                .collect(),
        )
        .col_u64(
            "seeds_reaching_095",
            rows.iter().map(|r| r.reached as u64).collect(),
        )
        .col_u64(
            "seeds_holding_095",
            rows.iter().map(|r| r.held as u64).collect(),
        )
        .col_u64("seeds", rows.iter().map(|r| r.seeds as u64).collect())
        .col_opt_f64(
            "final_eval_success_mean",
            rows.iter()
                .map(|r| r.final_eval_success.map(|m| m.mean))
                .collect(),
        )
        .col_opt_f64(
            "no_comm_floor",
            rows.iter().map(|r| r.no_comm_floor).collect(),
        )
        .col_opt_f64(
            "seeds_with_protocol",
            rows.iter().map(|r| r.protocol.map(|k| k as f64)).collect(),
        )
        .col_opt_u64(
            "grade_full",
            rows.iter().map(|r| r.grades.map(|g| g[0] as u64)).collect(),
        )
        .col_opt_u64(
            "grade_partial",
            rows.iter().map(|r| r.grades.map(|g| g[1] as u64)).collect(),
        )
        .col_opt_u64(
            "grade_none",
            rows.iter().map(|r| r.grades.map(|g| g[2] as u64)).collect(),
        )
        .col_opt_u64(
            "seeds_listening",
            rows.iter().map(|r| r.listening.map(|k| k as u64)).collect(),
        )
        .col_f64(
            "share_reaching_095",
            rows.iter()
                .map(|r| r.reached as f64 / r.seeds.max(1) as f64)
                .collect(),
        )
        .col_opt_f64(
            "paper_average_performance",
            rows.iter().map(|r| r.paper_performance).collect(),
        )
        .col_opt_f64(
            "paper_average_epoch",
            rows.iter().map(|r| r.paper_epoch).collect(),
        )
}

pub(super) fn at_checkpoint(rs: &[RunView], epoch: usize, magnitude: bool) -> Vec<Option<f64>> {
    rs.iter()
        .map(|r| {
            r.checkpoints
                .iter()
                .find(|c| c.0 == epoch)
                .and_then(|(_, g)| {
                    if magnitude {
                        g.all.mean_abs_nonzero()
                    } else {
                        g.all.nonzero_frac()
                    }
                })
        })
        .collect()
}

/// One row of the goal table: one seed and lever pair.
#[derive(Debug, Clone, Serialize)]
pub struct GoalRow {
    pub seed: u64,
    pub levers: [u32; 2],
    pub trials: usize,
    /// The most frequent goal of each agent (ties: the smaller goal).
    pub goals: [u32; 2],
    pub coordinating_goal: u32,
    /// Share of trials in which each agent chose the coordinating goal.
    pub share_coordinating: [f64; 2],
    pub share_both_coordinating: f64,
    pub share_success: f64,
}

pub(super) fn goal_rows(h: &HierarchyRuns) -> Vec<GoalRow> {
    let mut out = Vec::new();
    let Some(rs) = h.runs.get(&SeriesId::Combined) else {
        return out;
    };
    for r in rs {
        for a in 2..=4u32 {
            for b in 2..=4u32 {
                let s: Vec<&GoalSample> = r.goals.iter().filter(|g| g.levers == [a, b]).collect();
                if s.is_empty() {
                    continue;
                }
                let n = s.len() as f64;
                let cg = coordinating_goal([a, b]);
                let majority = |i: usize| {
                    (1..=3u32)
                        .max_by_key(|&g| {
                            (
                                s.iter().filter(|x| x.goals[i] == g).count(),
                                std::cmp::Reverse(g),
                            )
                        })
                        .unwrap_or(1)
                };
                let share =
                    |f: &dyn Fn(&GoalSample) -> bool| s.iter().filter(|x| f(x)).count() as f64 / n;
                out.push(GoalRow {
                    seed: r.seed,
                    levers: [a, b],
                    trials: s.len(),
                    goals: [majority(0), majority(1)],
                    coordinating_goal: cg,
                    share_coordinating: [
                        share(&|x| x.goals[0] == cg),
                        share(&|x| x.goals[1] == cg),
                    ],
                    share_both_coordinating: share(&|x| x.goals == [cg, cg]),
                    share_success: share(&|x| x.success),
                });
            }
        }
    }
    out
}

pub(super) fn goal_table(rows: &[GoalRow]) -> Table {
    Table::new()
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("lever_1", rows.iter().map(|r| r.levers[0] as u64).collect())
        .col_u64("lever_2", rows.iter().map(|r| r.levers[1] as u64).collect())
        .col_u64("trials", rows.iter().map(|r| r.trials as u64).collect())
        .col_u64("goal_1", rows.iter().map(|r| r.goals[0] as u64).collect())
        .col_u64("goal_2", rows.iter().map(|r| r.goals[1] as u64).collect())
        .col_u64(
            "coordinating_goal",
            rows.iter().map(|r| r.coordinating_goal as u64).collect(),
        )
        .col_f64(
            "share_agent1_coordinating",
            rows.iter().map(|r| r.share_coordinating[0]).collect(),
        )
        .col_f64(
            "share_agent2_coordinating",
            rows.iter().map(|r| r.share_coordinating[1]).collect(),
        )
        .col_f64(
            "share_both_coordinating",
            rows.iter().map(|r| r.share_both_coordinating).collect(),
        )
        .col_f64(
            "share_success",
            rows.iter().map(|r| r.share_success).collect(),
        )
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    /// Per run, wall seconds: "series/seed" -> s (not in summary.json, which depends on the
    /// runs only).
    #[serde(skip)]
    pub run_seconds: BTreeMap<String, f64>,
    /// Where the runs' time went, summed (not in summary.json either).
    #[serde(skip)]
    pub seconds: RunSeconds,
    pub table3: Vec<Table3Row>,
    /// "series/statistic" -> mean over seeds (flat, sorted: easy to diff and to regress).
    pub headline: BTreeMap<String, f64>,
    /// The regression baseline's statistics: final test success, goal share, the gradients
    /// at every checkpoint (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    pub verdict: Vec<String>,
}

/// Compute the summary and the verdict from the runs.
pub fn summarise(h: &HierarchyRuns, quick: bool) -> Summary {
    let table3 = table3_rows(h);
    let mut headline = BTreeMap::new();
    let mut spread = HeadlineSpread::new("hierarchy", quick, &h.seeds);
    for r in &table3 {
        if let Some(m) = r.final_success {
            headline.insert(format!("{}/final_test_success", r.series), m.mean);
            spread.put(
                format!("{}/final_test_success", r.series),
                Some(Statistic::from_mean_std(m, Kind::Share)),
            );
        }
        headline.insert(
            format!("{}/share_reaching_095", r.series),
            r.reached as f64 / r.seeds.max(1) as f64,
        );
        if let Some(m) = r.final_eval_success {
            headline.insert(format!("{}/final_eval_success", r.series), m.mean);
        }
        if let Some(k) = r.protocol {
            headline.insert(
                format!("{}/protocol_share", r.series),
                k as f64 / r.seeds.max(1) as f64,
            );
        }
    }
    if let Some(rs) = h.runs.get(&SeriesId::FlatDlg) {
        let f: Vec<Option<f64>> = rs
            .iter()
            .map(|r| final_mean(&r.tests, h.cfg.final_tests))
            .collect();
        if let Some(m) = mean_std(&f) {
            headline.insert("flat-dlg/final_test_success".into(), m.mean);
            spread.put(
                "flat-dlg/final_test_success",
                Some(Statistic::from_mean_std(m, Kind::Share)),
            );
        }
    }
    for id in [
        SeriesId::Combined,
        SeriesId::CombinedOther,
        SeriesId::FlatDlg,
    ] {
        let Some(rs) = h.runs.get(&id) else { continue };
        let epochs: std::collections::BTreeSet<usize> = rs
            .iter()
            .flat_map(|r| r.checkpoints.iter().map(|c| c.0))
            .collect();
        for e in epochs {
            for (magnitude, name, kind) in [
                (false, "nonzero_frac", Kind::Share),
                (true, "mean_abs_nonzero", Kind::Magnitude),
            ] {
                if let Some(m) = mean_std(&at_checkpoint(rs, e, magnitude)) {
                    headline.insert(format!("{}/{name}@{e}", id.key()), m.mean);
                    spread.put(
                        format!("{}/{name}@{e}", id.key()),
                        Some(Statistic::from_mean_std(m, kind)),
                    );
                }
            }
        }
    }
    let goals = goal_rows(h);
    if !goals.is_empty() {
        let total: usize = goals.iter().map(|g| g.trials).sum();
        let both: f64 = goals
            .iter()
            .map(|g| g.share_both_coordinating * g.trials as f64)
            .sum();
        let pooled = both / total.max(1) as f64;
        headline.insert("combined/goal_share_both_coordinating".into(), pooled);
        // The headline pools every trial; its spread is that of each seed's pooled share.
        let mut per_seed: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
        for g in &goals {
            let e = per_seed.entry(g.seed).or_default();
            e.0 += g.share_both_coordinating * g.trials as f64;
            e.1 += g.trials;
        }
        let shares: Vec<f64> = per_seed
            .values()
            .map(|&(b, n)| b / n.max(1) as f64)
            .collect();
        spread.put(
            "combined/goal_share_both_coordinating",
            Statistic::of(&shares, Kind::Share).map(|s| Statistic { value: pooled, ..s }),
        );
    }
    let run_seconds = h
        .runs
        .iter()
        .flat_map(|(id, rs)| {
            rs.iter()
                .map(move |r| (format!("{}/{}", id.key(), r.seed), r.wall_seconds))
        })
        .collect();
    let verdict = verdict(h, &table3, &headline, &goals);
    Summary {
        quick,
        seeds: h.seeds.clone(),
        run_seconds,
        seconds: h.runs.values().flatten().map(|r| r.seconds).sum(),
        table3,
        headline,
        headline_spread: spread,
        verdict,
    }
}

fn schedule_name(s: HierarchySchedule) -> &'static str {
    match s {
        HierarchySchedule::LowerFirst => "lower-first (docs/reference-code.md §6.4)",
        HierarchySchedule::Fixed => "fixed (configured rates throughout)",
    }
}

/// The probability that a batch of `n` trials, each a success with probability `p`, has a
/// success rate of at least `level`.
pub fn batch_reaches(p: f64, n: usize, level: f64) -> f64 {
    let k0 = (level * n as f64 - 1e-9).ceil() as usize;
    let ln_choose = |k: usize| -> f64 {
        (1..=k)
            .map(|i| ((n - k + i) as f64).ln() - (i as f64).ln())
            .sum()
    };
    (k0..=n)
        .map(|k| {
            if p <= 0.0 {
                f64::from(u8::from(k == 0))
            } else if p >= 1.0 {
                f64::from(u8::from(k == n))
            } else {
                (ln_choose(k) + k as f64 * p.ln() + (n - k) as f64 * (1.0 - p).ln()).exp()
            }
        })
        .sum()
}

fn verdict(
    h: &HierarchyRuns,
    table3: &[Table3Row],
    headline: &BTreeMap<String, f64>,
    goals: &[GoalRow],
) -> Vec<String> {
    let mut v = Vec::new();
    let row = |k: &str| table3.iter().find(|r| r.series == k);
    let per_seed = |r: &Table3Row| {
        r.per_seed_final
            .iter()
            .zip(&r.per_seed_first_epoch)
            .zip(&h.seeds)
            .map(|((f, e), s)| {
                format!(
                    "seed {s}: {} ({})",
                    f.map_or("n/a".into(), sig),
                    e.map_or("never 0.95".into(), |e| format!("0.95 at epoch {e}"))
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    if let Some(c) = row("combined") {
        let most = c.reached * 2 > c.seeds;
        let held = c
            .per_seed_final
            .iter()
            .flatten()
            .filter(|&&f| f >= LEVEL)
            .count();
        v.push(format!(
            "Combined (hierarchical DIAL, schedule `{}`): greedy test success {} (mean of the last {} tests per seed), {} of {} seeds reached 0.95 in some test batch of 32 trials (first at epoch {} on average over those), and {held} of {} held 0.95 on average over their last {} tests. Per seed: {}. {}",
            schedule_name(h.cfg.combined.train.schedule),
            fmt(c.final_success),
            h.cfg.final_tests,
            c.reached,
            c.seeds,
            fmt(c.first_epoch_095),
            c.seeds,
            h.cfg.final_tests,
            per_seed(c),
            match (most, held * 2 > c.seeds) {
                (true, true) => "Most seeds reach and hold 0.95: the hierarchy learns the hierarchical DLG, as the paper reports.".to_string(),
                (true, false) => format!(
                    "Most seeds reach 0.95 in a test batch (the paper's criterion, as far as it can be inferred), but most do not hold it: their final performance ({}) stays below 0.95 and below the paper's 0.996 (at a true success rate of {} one test batch of {} trials reaches 0.95 with probability {}, and a run has hundreds of tests).",
                    fmt(c.final_success),
                    c.final_success.map_or("n/a".into(), |m| sig(m.mean)),
                    h.cfg.combined.batch,
                    c.final_success.map_or("n/a".into(), |m| sig(batch_reaches(m.mean, h.cfg.combined.batch, LEVEL)))
                ),
                _ => "Fewer than half of the seeds reach 0.95: the paper's result (0.996, epoch 1510) is not reproduced with these settings.".to_string(),
            }
        ));
        let paper = (c.paper_performance, c.paper_epoch);
        if let (Some(pp), Some(pe), Some(ours)) = (paper.0, paper.1, c.final_success) {
            v.push(format!(
                "Against the paper's Combined row ({} at epoch {}): our performance differs by {:+.3}; our average epoch to 0.95 is {}. The paper's networks were larger (upper LSTM 2x512, lower 1x512), it trained 31250 epochs with the reference's effective sign-SGD, and it does not say how many runs it averaged or how its epoch was measured; we use LSTM-{} / LSTM-{}, standard RMSprop and at most {} epochs with early stopping {} epochs after the first test at 0.95.",
                sig(pp),
                pe,
                ours.mean - pp,
                c.first_epoch_095.map_or("n/a (no seed reached it)".into(), |m| format!(
                    "{} ({:+.0} epochs)",
                    sig(m.mean),
                    m.mean - pe
                )),
                h.cfg.combined.upper.hidden,
                h.cfg.combined.lower.hidden,
                h.cfg.combined.epochs,
                h.cfg.combined.train.stop_patience,
            ));
        }
    }
    for k in ["upper", "lower"] {
        if let Some(r) = row(k) {
            v.push(format!(
                "{}: {} ({} of {} seeds reached 0.95, on average at epoch {}; paper {} at epoch {}).",
                r.policy,
                fmt(r.final_success),
                r.reached,
                r.seeds,
                fmt(r.first_epoch_095),
                r.paper_performance.map_or("n/a".into(), sig),
                r.paper_epoch.map_or("n/a".into(), |e| format!("{e}")),
            ));
        }
    }
    if let Some(r) = row("combined-other-schedule") {
        let other = match h.cfg.combined.train.schedule {
            HierarchySchedule::LowerFirst => HierarchySchedule::Fixed,
            HierarchySchedule::Fixed => HierarchySchedule::LowerFirst,
        };
        v.push(format!(
            "With the other schedule, `{}`: {} ({} of {} seeds reached 0.95, first at epoch {}).",
            schedule_name(other),
            fmt(r.final_success),
            r.reached,
            r.seeds,
            fmt(r.first_epoch_095)
        ));
    }
    // Gradients: the last checkpoint both series have.
    let last_common = h
        .cfg
        .combined
        .probe
        .checkpoints
        .iter()
        .rev()
        .find(|e| {
            headline.contains_key(&format!("combined/nonzero_frac@{e}"))
                && headline.contains_key(&format!("flat-dlg/nonzero_frac@{e}"))
        })
        .copied();
    if let Some(e) = last_common {
        let g = |k: &str| headline.get(k).copied();
        let (cf, df) = (
            g(&format!("combined/nonzero_frac@{e}")),
            g(&format!("flat-dlg/nonzero_frac@{e}")),
        );
        let (cm, dm) = (
            g(&format!("combined/mean_abs_nonzero@{e}")),
            g(&format!("flat-dlg/mean_abs_nonzero@{e}")),
        );
        let ratio = match (cm, dm) {
            (Some(a), Some(b)) if b > 0.0 => Some(a / b),
            _ => None,
        };
        v.push(format!(
            "Gradients reaching the communication at checkpoint epoch {e} (probes of {} trials, mean over seeds whose run got there): upper channel of the hierarchy non-zero fraction {}, mean non-zero |g| {}; flat DIAL on the DLG {} and {} (ratio of magnitudes {}). {}",
            h.cfg.combined.probe.probe_trials,
            cf.map_or("n/a".into(), sig),
            cm.map_or("n/a".into(), sig),
            df.map_or("n/a".into(), sig),
            dm.map_or("n/a".into(), sig),
            ratio.map_or("n/a".into(), sig),
            match ratio {
                Some(r) if r > 1.0 && cf.unwrap_or(0.0) > 0.9 =>
                    "In the hierarchy every delivered message keeps receiving gradient and the gradients are larger than flat DIAL's: only the meta-controller's two steps lie between message and reward, so the walking sequence cannot blur them, as the paper argues.",
                Some(_) if cf.unwrap_or(0.0) > 0.9 =>
                    "Every delivered message keeps receiving gradient in the hierarchy, but its gradients are not larger than flat DIAL's at this checkpoint (with correct routing flat DIAL's gradients do not vanish either).",
                _ => "The hierarchy does not keep more of its message gradients non-zero than flat DIAL here.",
            }
        ));
    }
    if !goals.is_empty() {
        let pairs = goals
            .iter()
            .filter(|g| g.goals == [g.coordinating_goal, g.coordinating_goal])
            .count();
        v.push(format!(
            "Learned goals (greedy, {} test trials per seed): in {} of {} (seed, lever pair) cells both agents' most frequent goal is the coordinating one, max(L) - 1; over all trials both agents chose it in {} of trials.",
            hier::GOAL_TABLE_BATCHES * h.cfg.combined.batch,
            pairs,
            goals.len(),
            headline
                .get("combined/goal_share_both_coordinating")
                .map_or("n/a".into(), |x| format!("{:.1} %", 100.0 * x))
        ));
    }
    let judged: Vec<String> = table3
        .iter()
        .filter_map(|r| {
            let g = r.grades?;
            Some(format!(
                "{}: {} over the final evaluations, {} of {} seeds learned a protocol against the floor {}; grades full {} / partial {} / none {}; receivers act on the messages in {} of {} seeds",
                r.policy,
                fmt(r.final_eval_success),
                r.protocol?,
                r.seeds,
                sig(r.no_comm_floor?),
                g[0],
                g[1],
                g[2],
                r.listening?,
                r.seeds
            ))
        })
        .collect();
    if !judged.is_empty() {
        v.push(format!(
            "Judged as in `hypothesis4` (each run's final evaluation of at least 3000 greedy trials; a protocol when the 95 % Wilson interval of its success lies above the exact best success without message content, `game::floor`, and the meta-controller's step-1 messages carry lever information at the 1 % level; grades: full = the lower end of success's interval at least 0.95 and listening, partial = a listening protocol short of that, none = anything else; listening = shuffling the received messages across the trials of a batch lowers success on the same trials, one-sided sign test at 1 %): {}.",
            judged.join("; ")
        ));
    }
    if let Some(m) = headline.get("flat-dlg/final_test_success") {
        v.push(format!(
            "Flat DIAL on the DLG, the baseline: final test success {} (mean over seeds; {} epochs). Note that the DLG's levers (0.5/0.25/0.25) and its rewarded step (max(L) + 1, a forced stay at step 1) differ from the hierarchical game's (0.6/0.3/0.1, max(L)), docs/reference-code.md §9.4, so the curves compare learning speed, not identical tasks.",
            sig(*m),
            h.cfg.dlg.epochs
        ));
    }
    v
}
