//! The report's figures (with their CSV data: learning curves, the gradients at the upper
//! channel) and its markdown page.

use std::fmt::Write as _;
use std::path::Path;

use super::summary::{at_checkpoint, floor_of, grade_of, GoalRow, Summary};
use super::{HierarchyRuns, SeriesId};
use crate::experiments::scaffold::{
    curve_series, page_header, paper_section, CurveColumn, CurveRow, PageHeader,
};
use crate::experiments::seed_curves::{seed_curve_panels, Level, SeedCurve, FLOOR_COLOR};
use crate::game::hierarchy::coordinating_goal;
use crate::learn::hierarchy as hier;
use crate::probe::GradAccum;
use crate::report::{fmt_mean_std as fmt, mean, mean_std, sig, LinePanel, SeriesStyle};

/// The columns of the curve CSVs.
pub(super) const CURVE_COLUMNS: [CurveColumn; 7] = [
    CurveColumn::Series("series"),
    CurveColumn::Source,
    CurveColumn::Epoch,
    CurveColumn::Mean("mean"),
    CurveColumn::Std("std"),
    CurveColumn::N("n"),
    CurveColumn::NRunning,
];

/// Every seed's greedy tests with its final grade (a level without a channel has none). A run
/// that stopped early (it held 0.95 for `stop_patience` epochs) ends where it stopped.
pub(super) fn seed_curves(h: &HierarchyRuns) -> Vec<SeedCurve> {
    h.runs
        .iter()
        .flat_map(|(id, rs)| {
            rs.iter().map(move |r| SeedCurve {
                series: id.key().into(),
                label: id.label().into(),
                seed: r.seed,
                grade: grade_of(*id, r),
                points: r.tests.iter().map(|t| (t.0 as f64, Some(t.1))).collect(),
            })
        })
        .collect()
}

/// One panel per series, every seed a line in its grade's colour, with the exact
/// no-communication floor where the level talks.
pub(super) fn curve_panels(curves: &[SeedCurve]) -> Vec<LinePanel> {
    let bars = |key: &str| {
        SeriesId::ALL
            .iter()
            .find(|id| id.key() == key)
            .and_then(|id| floor_of(*id))
            .map(|f| Level {
                label: "no-communication floor (exact)",
                value: f,
                color: FLOOR_COLOR,
            })
            .into_iter()
            .collect()
    };
    seed_curve_panels(curves, bars, "training epoch (batches of 32 trials)")
}

/// The gradients reaching the communication: per-epoch batch statistics (averaged over
/// windows) and the checkpoint probes, for the combined runs' upper channel and flat DIAL.
pub(super) fn gradient_rows(h: &HierarchyRuns, magnitude: bool) -> Vec<CurveRow> {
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
                ..CurveRow::default()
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
                ..CurveRow::default()
            });
        }
    }
    rows
}

fn pick<'a>(rows: &'a [CurveRow], series: &str, source: &str) -> Vec<&'a CurveRow> {
    rows.iter()
        .filter(|r| r.series == series && r.source == source && r.mean.is_some())
        .collect()
}

pub(super) fn gradient_panels(frac: &[CurveRow], mag: &[CurveRow]) -> Vec<LinePanel> {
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
                series.push(curve_series(
                    train,
                    format!("{what} (batches)"),
                    SeriesStyle::Line,
                    id.color(),
                ));
            }
            let ck = pick(rows, id.key(), "checkpoint probe");
            if !ck.is_empty() {
                series.push(curve_series(
                    ck,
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

/// The report page.
pub(super) fn index_md(
    h: &HierarchyRuns,
    s: &Summary,
    goals: &[GoalRow],
    figures: &[(&str, &str)],
    runs: &Path,
) -> String {
    let mut m = String::new();
    m.push_str(&page_header(&PageHeader {
        title: "Table 3: hierarchical DIAL on the Dungeon Lever Game",
        reproduces: &format!(
            "{}: the meta-controller (upper level) exchanges messages and picks a goal, the controller (lower level) walks and pulls, rewarded by the internal critic (docs/reference-code.md §6)",
            paper_section("5.5")
        ),
        seeds: &s.seeds,
        quick: s.quick,
        runs,
        n_runs: s.run_seconds.len(),
        run_seconds: s.seconds,
        report: super::REPORT,
    }));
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
    let _ = writeln!(m, "| policy | average performance (ours) | average epoch to 0.95 (ours) | seeds reaching 0.95 | seeds holding 0.95 (final performance) | final evaluation | no-communication floor | seeds with a protocol | grades (full / partial / none) | seeds listening | paper performance | paper epoch |\n|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &s.table3 {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} of {} | {} of {} | {} | {} | {} | {} | {} | {} | {} |",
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
            r.grades
                .map_or("n/a".into(), |g| format!("{} / {} / {}", g[0], g[1], g[2])),
            r.listening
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
