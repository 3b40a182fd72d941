//! The report of `dlg-analyze hierarchy`: Table 3, learning curves, the gradients at the
//! meta-controller's channel, the goal table, the computed verdict, `index.md`, `summary.json`
//! and the regression baseline.

use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::sig;
use std::fmt::Write as _;

use super::*;
use crate::game::hierarchy::coordinating_goal;
use crate::report::{
    fmt_mean_std as fmt, line_figure, mean, mean_std, write_file, write_json, write_toml, Band,
    LinePanel, MeanStd, Output, Series, SeriesStyle, StagedDir, Table,
};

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
}

/// The success bar of a series without message content: `game::floor`.
fn floor_of(id: SeriesId) -> Option<f64> {
    use crate::game::floor::{floors, hierarchy_floors};
    use crate::game::GameKind;
    match id {
        SeriesId::Upper => floors(GameKind::Upper, 2).map(|f| f.no_comm),
        SeriesId::Combined | SeriesId::CombinedOther => Some(hierarchy_floors().no_comm),
        SeriesId::FlatDlg => floors(GameKind::Dlg, 8).map(|f| f.no_comm),
        SeriesId::Lower => None,
    }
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
                .map(|r| r.final_success(h.cfg.final_tests))
                .collect();
            let firsts: Vec<Option<usize>> = rs.iter().map(|r| r.first_reaching(LEVEL)).collect();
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

fn table3_table(rows: &[Table3Row]) -> Table {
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

/// One point of a curve CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveRow {
    pub series: String,
    pub source: String,
    pub epoch: usize,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub n: usize,
    /// Runs still training at this epoch (the others count with their final performance).
    pub n_running: usize,
}

fn curve_table(rows: &[CurveRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("source", rows.iter().map(|r| r.source.clone()).collect())
        .col_u64("epoch", rows.iter().map(|r| r.epoch as u64).collect())
        .col_opt_f64("mean", rows.iter().map(|r| r.mean).collect())
        .col_opt_f64("std", rows.iter().map(|r| r.std).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
        .col_u64(
            "n_running",
            rows.iter().map(|r| r.n_running as u64).collect(),
        )
}

/// Test success against epoch, mean and std over seeds. A run that stopped early (it held 0.95
/// for `stop_patience` epochs) counts from then on with its final performance.
fn learning_curves(h: &HierarchyRuns) -> Vec<CurveRow> {
    let mut rows = Vec::new();
    for (id, rs) in &h.runs {
        let test_epochs: std::collections::BTreeSet<usize> = rs
            .iter()
            .flat_map(|r| r.tests.iter().map(|t| t.0))
            .collect();
        let budget = rs.iter().map(|r| r.budget).max().unwrap_or(0);
        let every = test_epochs.iter().next().copied().unwrap_or(10).max(1);
        for e in (every..=budget).step_by(every) {
            let mut running = 0;
            let vals: Vec<Option<f64>> = rs
                .iter()
                .map(|r| match r.tests.iter().find(|t| t.0 == e) {
                    Some(t) => {
                        running += 1;
                        Some(t.1)
                    }
                    None if r.tests.last().is_some_and(|t| t.0 < e) => {
                        r.final_success(h.cfg.final_tests)
                    }
                    None => None,
                })
                .collect();
            if running == 0 && !test_epochs.contains(&e) {
                continue;
            }
            let ms = mean_std(&vals);
            rows.push(CurveRow {
                series: id.key().into(),
                source: "greedy test".into(),
                epoch: e,
                mean: ms.map(|m| m.mean),
                std: ms.map(|m| m.std),
                n: ms.map_or(0, |m| m.n),
                n_running: running,
            });
        }
    }
    rows
}

/// The gradients reaching the communication: per-epoch batch statistics (averaged over
/// windows) and the checkpoint probes, for the combined runs' upper channel and flat DIAL.
fn gradient_rows(h: &HierarchyRuns, magnitude: bool) -> Vec<CurveRow> {
    let stat = |g: &GradAccum| {
        if magnitude {
            g.mean_abs_nonzero()
        } else {
            g.nonzero_frac()
        }
    };
    let mut rows = Vec::new();
    for id in [
        SeriesId::Combined,
        SeriesId::CombinedOther,
        SeriesId::FlatDlg,
    ] {
        let Some(rs) = h.runs.get(&id) else { continue };
        let budget = rs.iter().map(|r| r.budget).max().unwrap_or(0);
        let w = h.cfg.window;
        for end in (w..=budget).step_by(w) {
            let mut running = 0;
            let vals: Vec<Option<f64>> = rs
                .iter()
                .map(|r| {
                    let v: Vec<f64> = r
                        .grads
                        .iter()
                        .filter(|(e, _)| *e > end - w && *e <= end)
                        .filter_map(|(_, g)| stat(g))
                        .collect();
                    (!v.is_empty()).then(|| {
                        running += 1;
                        mean(&v)
                    })
                })
                .collect();
            if running == 0 {
                continue;
            }
            let ms = mean_std(&vals);
            rows.push(CurveRow {
                series: id.key().into(),
                source: "training batches".into(),
                epoch: end,
                mean: ms.map(|m| m.mean),
                std: ms.map(|m| m.std),
                n: ms.map_or(0, |m| m.n),
                n_running: running,
            });
        }
        let epochs: std::collections::BTreeSet<usize> = rs
            .iter()
            .flat_map(|r| r.checkpoints.iter().map(|c| c.0))
            .collect();
        for e in epochs {
            let vals = at_checkpoint(rs, e, magnitude);
            let ms = mean_std(&vals);
            rows.push(CurveRow {
                series: id.key().into(),
                source: "checkpoint probe".into(),
                epoch: e,
                mean: ms.map(|m| m.mean),
                std: ms.map(|m| m.std),
                n: ms.map_or(0, |m| m.n),
                n_running: ms.map_or(0, |m| m.n),
            });
        }
    }
    rows
}

fn at_checkpoint(rs: &[RunView], epoch: usize, magnitude: bool) -> Vec<Option<f64>> {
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

fn series_of(rows: &[&CurveRow], label: String, style: SeriesStyle, color: usize) -> Series {
    Series {
        label,
        x: rows.iter().map(|r| r.epoch as f64).collect(),
        y: rows.iter().map(|r| r.mean.unwrap_or(f64::NAN)).collect(),
        band: (style == SeriesStyle::Line)
            .then(|| Band::PlusMinus(rows.iter().map(|r| r.std.unwrap_or(0.0)).collect())),
        style,
        color,
    }
}

fn pick<'a>(rows: &'a [CurveRow], series: &str, source: &str) -> Vec<&'a CurveRow> {
    rows.iter()
        .filter(|r| r.series == series && r.source == source && r.mean.is_some())
        .collect()
}

fn curve_panels(h: &HierarchyRuns, rows: &[CurveRow]) -> Vec<LinePanel> {
    let series = h
        .runs
        .keys()
        .map(|id| {
            series_of(
                &pick(rows, id.key(), "greedy test"),
                format!("{} (mean ± std)", id.label()),
                SeriesStyle::Line,
                id.color(),
            )
        })
        .filter(|s| !s.x.is_empty())
        .collect();
    vec![LinePanel {
        title: "greedy test success".into(),
        x_label: "training epoch (batches of 32 trials)".into(),
        y_label: "test success".into(),
        log_y: false,
        y_range: Some((0.0, 1.05)),
        x_range: None,
        series,
    }]
}

fn gradient_panels(frac: &[CurveRow], mag: &[CurveRow]) -> Vec<LinePanel> {
    let mut panels = Vec::new();
    for (rows, magnitude) in [(frac, false), (mag, true)] {
        let mut series = Vec::new();
        for id in [
            SeriesId::FlatDlg,
            SeriesId::CombinedOther,
            SeriesId::Combined,
        ] {
            let what = if id == SeriesId::FlatDlg {
                "flat DIAL on the DLG".to_string()
            } else {
                format!("{}, upper channel", id.label())
            };
            let train = pick(rows, id.key(), "training batches");
            if !train.is_empty() {
                series.push(series_of(
                    &train,
                    format!("{what} (batches)"),
                    SeriesStyle::Line,
                    id.color(),
                ));
            }
            let ck = pick(rows, id.key(), "checkpoint probe");
            if !ck.is_empty() {
                series.push(series_of(
                    &ck,
                    format!("{what} (checkpoint probes)"),
                    SeriesStyle::Markers,
                    id.color(),
                ));
            }
        }
        panels.push(LinePanel {
            title: if magnitude {
                "mean non-zero |gradient| at the messages".into()
            } else {
                "non-zero fraction of message gradients".into()
            },
            x_label: "training epoch".into(),
            y_label: if magnitude {
                "mean |dL/dm| of non-zero gradients".into()
            } else {
                "fraction of message gradients ≠ 0".into()
            },
            log_y: magnitude,
            y_range: if magnitude { None } else { Some((0.0, 1.05)) },
            x_range: None,
            series,
        });
    }
    panels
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

fn goal_rows(h: &HierarchyRuns) -> Vec<GoalRow> {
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

fn goal_table(rows: &[GoalRow]) -> Table {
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
            .map(|r| r.final_success(h.cfg.final_tests))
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
            Some(format!(
                "{}: {} over the final evaluations, {} of {} seeds learned a protocol against the floor {}",
                r.policy,
                fmt(r.final_eval_success),
                r.protocol?,
                r.seeds,
                sig(r.no_comm_floor?)
            ))
        })
        .collect();
    if !judged.is_empty() {
        v.push(format!(
            "Judged as in `hypothesis4` (each run's final evaluation of at least 3000 greedy trials; a protocol when the 95 % Wilson interval of its success lies above the exact best success without message content, `game::floor`, and the meta-controller's step-1 messages carry lever information at the 1 % level): {}.",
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

/// The report page.
fn index_md(
    h: &HierarchyRuns,
    s: &Summary,
    goals: &[GoalRow],
    figures: &[(&str, &str)],
    runs: &Path,
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "# Table 3: hierarchical DIAL on the Dungeon Lever Game\n"
    );
    let _ = writeln!(
        m,
        "Reproduces section 5.5 of Ossenkopf, Jorgensen, Geihs (SAC'19): the meta-controller (upper level) exchanges messages and picks a goal, the controller (lower level) walks and pulls, rewarded by the internal critic (docs/reference-code.md §6). Seeds {:?}{}. Its {} runs are in `{}` (they trained for {:.0} s, summed over runs); rebuild this report from them with `dlg-analyze report hierarchy --runs {}`. {}.\n",
        s.seeds,
        if s.quick { " (`--quick`: small networks, few epochs; not for conclusions)" } else { "" },
        s.run_seconds.len(),
        runs.display(),
        s.run_seconds.values().sum::<f64>(),
        runs.display(),
        run::provenance()
    );
    let _ = writeln!(m, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(m, "{p}\n");
    }
    let _ = writeln!(m, "## Table 3\n");
    let _ = writeln!(
        m,
        "Average performance: the mean over seeds of each run's last {} greedy test batches (32 trials each). Average epoch: the first epoch whose test reached 0.95, averaged over the seeds that got there.\n",
        h.cfg.final_tests
    );
    let _ = writeln!(m, "| policy | average performance (ours) | average epoch to 0.95 (ours) | seeds reaching 0.95 | seeds holding 0.95 (final performance) | final evaluation | no-communication floor | seeds with a protocol | paper performance | paper epoch |\n|---|---|---|---|---|---|---|---|---|---|");
    for r in &s.table3 {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} of {} | {} of {} | {} | {} | {} | {} | {} |",
            r.policy,
            fmt(r.final_success),
            fmt(r.first_epoch_095),
            r.reached,
            r.seeds,
            r.held,
            r.seeds,
            fmt(r.final_eval_success),
            r.no_comm_floor.map_or("n/a".into(), sig),
            r.protocol
                .map_or("n/a".into(), |k| format!("{k} of {}", r.seeds)),
            r.paper_performance.map_or("n/a".into(), sig),
            r.paper_epoch.map_or("n/a".into(), |e| format!("{e}"))
        );
    }
    let _ = writeln!(
        m,
        "\nWhy the Upper row stays below the paper's 1.0 with these settings, measured in `docs/results/upper-row.md`: not a rule or evaluation difference; flat DIAL gives one of the three lever values a weak step-1 code that the test's discretisation (each bit cut at 0) merges with another value or splits, while the same weights play 0.99-1.00 with the noisy training channel; with the reference script's settings and its effective sign-SGD every seed reaches 1.000."
    );
    let _ = writeln!(
        m,
        "\nPer seed (final performance, first epoch at 0.95):\n\n| policy | {} |\n|---|{}",
        s.seeds
            .iter()
            .map(|x| format!("seed {x}"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(s.seeds.len())
    );
    for r in &s.table3 {
        let cells: Vec<String> = r
            .per_seed_final
            .iter()
            .zip(&r.per_seed_first_epoch)
            .map(|(f, e)| {
                format!(
                    "{} @ {}",
                    f.map_or("n/a".into(), sig),
                    e.map_or("never".into(), |e| e.to_string())
                )
            })
            .collect();
        let _ = writeln!(m, "| {} | {} |", r.policy, cells.join(" | "));
    }
    let _ = writeln!(m, "\nData: [`table3_hierarchy.csv`](table3_hierarchy.csv); paper values from `fixtures/paper/table3.csv`.\n");
    for (file, caption) in figures {
        let _ = writeln!(
            m,
            "## {caption}\n\n![{caption}]({file}.png)\n\nData: [`{file}.csv`]({file}.csv)\n"
        );
    }
    let _ = writeln!(m, "## Learned goals\n");
    let _ = writeln!(m, "Greedy test trials after training ({} per seed). Goal g means \"pull at step g + 1\"; the coordinating goal is max(L) - 1. Cells: the most frequent goal of agent 1 / agent 2, and the share of trials in which both chose the coordinating goal.\n", hier::GOAL_TABLE_BATCHES * h.cfg.combined.batch);
    let seeds: Vec<u64> = h.seeds.clone();
    let _ = writeln!(
        m,
        "| levers | coordinating goal | {} |\n|---|---|{}",
        seeds
            .iter()
            .map(|x| format!("seed {x}"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(seeds.len())
    );
    for a in 2..=4u32 {
        for b in 2..=4u32 {
            let cells: Vec<String> = seeds
                .iter()
                .map(|&sd| {
                    goals
                        .iter()
                        .find(|g| g.seed == sd && g.levers == [a, b])
                        .map_or("no trial".into(), |g| {
                            format!(
                                "{} / {}{} ({:.0} %)",
                                g.goals[0],
                                g.goals[1],
                                if g.goals == [g.coordinating_goal; 2] {
                                    " ✓"
                                } else {
                                    " ✗"
                                },
                                100.0 * g.share_both_coordinating
                            )
                        })
                })
                .collect();
            let _ = writeln!(
                m,
                "| ({a}, {b}) | {} | {} |",
                coordinating_goal([a, b]),
                cells.join(" | ")
            );
        }
    }
    let _ = writeln!(
        m,
        "\nData: [`goal_table.csv`](goal_table.csv).\n\n## What was run\n"
    );
    let c = &h.cfg.combined;
    let _ = writeln!(m, "All configurations are in [`config.toml`](config.toml); each run's files are in the runs directory named above. Combined: upper LSTM {}x{} (dropout {}), lower LSTM {}x{} (dropout {}), {} message bits, DRU sigma {}, batch {}, lr {} for both levels, schedule `{:?}`, at most {} epochs, stopping {} epochs after the first greedy test at {:?}. Upper and Lower rows: the stand-alone `upper` and `lower` games trained with the flat trainer (lower with the test-success schedule of the reference's commWith3States driver: `{:?}`). Settings that differ from the paper's scripts: network widths 128 instead of 512 (2x228 for the stand-alone upper), at most {} epochs instead of 31250, early stopping, standard RMSprop instead of the reference's effective sign-SGD (docs/reference-code.md §9.2). Message gradients are the exact d(sum of 1/2 TD errors)/d(message) at a zero probe on every delivered message; the checkpoint probes run {} ordinary training-mode trials with frozen weights. Learning curves: a run that stopped early counts from then on with its final performance (`n_running` in the CSV says how many were still training).",
        c.upper.layers, c.upper.hidden, c.upper.dropout, c.lower.layers, c.lower.hidden, c.lower.dropout, c.comm_bits, c.dru.sigma, c.batch, c.upper.learning_rate, c.train.schedule, c.epochs, c.train.stop_patience, c.train.stop_at_success,
        h.cfg.lower.train.schedule, c.epochs, c.probe.probe_trials);
    m
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    h: &HierarchyRuns,
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(h, quick);
    write_toml(dir.join("config.toml"), &h.cfg)?;
    table3_table(&summary.table3).write_csv(dir.join("table3_hierarchy.csv"))?;
    let mut figures = Vec::new();
    let curves = learning_curves(h);
    curve_table(&curves).write_csv(dir.join("learning_curves.csv"))?;
    line_figure(
        dir.join("learning_curves.png"),
        "Greedy test success against epoch (mean ± std over seeds)",
        &curve_panels(h, &curves),
    )?;
    figures.push(("learning_curves", "Learning curves"));
    let frac = gradient_rows(h, false);
    let mag = gradient_rows(h, true);
    curve_table(&frac).write_csv(dir.join("upper_channel_gradients_nonzero_fraction.csv"))?;
    curve_table(&mag).write_csv(dir.join("upper_channel_gradients_mean_nonzero.csv"))?;
    line_figure(
        dir.join("upper_channel_gradients.png"),
        "Gradients reaching the communication: the hierarchy's upper channel vs flat DIAL on the DLG",
        &gradient_panels(&frac, &mag),
    )?;
    figures.push((
        "upper_channel_gradients",
        "Gradients at the upper channel (data: the two upper_channel_gradients_*.csv)",
    ));
    let goals = goal_rows(h);
    goal_table(&goals).write_csv(dir.join("goal_table.csv"))?;

    write_file(
        dir.join("index.md"),
        index_md(h, &summary, &goals, &figures, runs).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &summary)?;
    staged.commit()?;
    Ok(summary)
}
