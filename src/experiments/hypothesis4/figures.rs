//! Figures 5 and 6 (gradient statistics against epoch, ours beside the paper's points) and
//! Figure 4 (step-1 messages and their gradients by outcome) as rows, tables and panels.

use super::*;
use crate::experiments::seed_curves::{seed_curve_panels, Level, SeedCurve, FLOOR_COLOR};
use crate::game::floor::Floors;
use crate::report::rows::centre_spread;
pub use crate::report::rows::FigRow;
use crate::report::Band;

/// Per-epoch statistic of one run, averaged over windows of `window` epochs: (x, value).
pub(super) fn windowed(
    r: &RunResult,
    window: usize,
    f: impl Fn(&run::EpochRow) -> Option<f64>,
) -> Vec<(f64, Option<f64>)> {
    r.epochs
        .chunks(window)
        .map(|chunk| {
            let vals: Vec<f64> = chunk.iter().filter_map(&f).collect();
            let x = chunk.last().map_or(0, |e| e.stats.epoch) as f64;
            (x, (!vals.is_empty()).then(|| mean(&vals)))
        })
        .collect()
}

/// The checkpoint statistic `f` of every run of a series at `epoch`.
pub(super) fn at_checkpoint(
    runs: &[RunResult],
    epoch: usize,
    f: impl Fn(&crate::probe::GradAccum) -> Option<f64>,
) -> Vec<Option<f64>> {
    runs.iter()
        .map(|r| {
            r.probe_summaries
                .iter()
                .find(|(e, _)| *e == epoch)
                .and_then(|(_, g)| f(&g.all))
        })
        .collect()
}

/// Sources of the rows.
pub const PAPER_SCOPE: &str = "paper scope (checkpoint probe)";
pub const POOLED_PROBE: &str = "pooled (checkpoint probe)";
pub const POOLED_BATCHES: &str = "pooled (training batches)";
pub const PAPER: &str = "paper";

/// The paper's Figure 5/6 points: (epochs, dlg nonzero ratio, dlg avg, long-term avg).
pub fn paper_points() -> Vec<PaperPoint> {
    let num = |s: &str| s.trim().parse::<f64>().ok();
    PAPER_FIG56
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                num(c[0]).unwrap_or(f64::NAN),
                num(c[1]),
                num(c[2]),
                num(c[3]),
            )
        })
        .collect()
}

/// Rows of Figure 5 (`magnitude` false: non-zero share) or Figure 6 (magnitude) for every
/// series and source: the paper scope first, then the pooled statistics, then the paper.
pub fn figure_rows(h: &H4Runs, scope: &[ScopeRow], magnitude: bool) -> Vec<FigRow> {
    let mut rows = Vec::new();
    let pick = |g: &crate::probe::GradAccum| {
        if magnitude {
            g.mean_abs_nonzero()
        } else {
            g.nonzero_frac()
        }
    };
    let mut push = |series: &str, source: &str, epoch: f64, vals: &[Option<f64>]| {
        let (centre, spread, n) = centre_spread(vals, magnitude);
        rows.push(FigRow {
            series: series.into(),
            source: source.into(),
            epoch,
            centre,
            spread,
            n,
        });
    };
    for (id, runs) in &h.runs {
        // A mean over seeds averages the same seeds at every point: a checkpoint only some
        // seeds have (the correct-routing DLG's probe at its own seed's Figure-4 epoch) is in
        // Figure 4, not in these curves.
        let common: Vec<usize> = runs[0]
            .config
            .probe
            .checkpoints
            .iter()
            .copied()
            .filter(|e| runs.iter().all(|r| r.config.probe.checkpoints.contains(e)))
            .collect();
        for &e in &common {
            let vals: Vec<Option<f64>> = summary::scope_of(scope, *id, e)
                .iter()
                .map(|r| {
                    if magnitude {
                        r.mean_abs_nonzero
                    } else {
                        Some(r.nonzero_frac)
                    }
                })
                .collect();
            push(id.key(), PAPER_SCOPE, e as f64, &vals);
        }
        for &e in &common {
            push(
                id.key(),
                POOLED_PROBE,
                e as f64,
                &at_checkpoint(runs, e, pick),
            );
        }
        let per_seed: Vec<Vec<(f64, Option<f64>)>> = runs
            .iter()
            .map(|r| windowed(r, h.cfg.window, |e| pick(&e.stats.grads.all)))
            .collect();
        if let Some(first) = per_seed.first() {
            for (i, (x, _)) in first.iter().enumerate() {
                let vals: Vec<Option<f64>> = per_seed
                    .iter()
                    .map(|s| s.get(i).and_then(|p| p.1))
                    .collect();
                push(id.key(), POOLED_BATCHES, *x, &vals);
            }
        }
    }
    for (e, dlg_ratio, dlg_avg, lt_avg) in paper_points() {
        let pts: Vec<(&str, Option<f64>)> = if magnitude {
            vec![("paper-dlg", dlg_avg), ("paper-waiting", lt_avg)]
        } else {
            vec![("paper-dlg", dlg_ratio)]
        };
        for (series, v) in pts {
            if let Some(v) = v {
                rows.push(FigRow {
                    series: series.into(),
                    source: PAPER.into(),
                    epoch: e,
                    centre: Some(v),
                    spread: None,
                    n: 1,
                });
            }
        }
    }
    rows
}

/// The line panels of Figure 5 or 6: per DLG routing one panel of the paper-scope statistic
/// (primary: what the paper plotted) and one of the pooled statistics, each with the long-term
/// test series as reference and the paper's points.
pub fn figure_panels(rows: &[FigRow], magnitude: bool) -> Vec<LinePanel> {
    let pick = |series: &str, source: &str| -> Vec<&FigRow> {
        rows.iter()
            .filter(|r| r.series == series && r.source == source && r.centre.is_some())
            .collect()
    };
    let series_of =
        |rs: &[&FigRow], label: String, style: SeriesStyle, color: usize, band: bool| {
            let spread: Vec<f64> = rs
                .iter()
                .map(|r| r.spread.unwrap_or(if magnitude { 1.0 } else { 0.0 }))
                .collect();
            Series {
                label,
                x: rs.iter().map(|r| r.epoch).collect(),
                y: rs.iter().map(|r| r.centre.unwrap_or(f64::NAN)).collect(),
                band: band.then_some(if magnitude {
                    Band::TimesDivide(spread)
                } else {
                    Band::PlusMinus(spread)
                }),
                style,
                color,
            }
        };
    let spread_name = if magnitude {
        "geometric mean ×/÷ geometric std"
    } else {
        "mean ± std"
    };
    let mut panels = Vec::new();
    for dlg in [
        SeriesId::DlgCorrect,
        SeriesId::DlgPaper,
        SeriesId::DlgCorrectAlt,
        SeriesId::DlgPaperAlt,
    ] {
        if pick(dlg.key(), PAPER_SCOPE).is_empty() {
            continue;
        }
        for (source, style, what) in [
            (
                PAPER_SCOPE,
                SeriesStyle::LineAndMarkers,
                "step-1 message, agent 2 -> 1, per trial",
            ),
            (
                POOLED_BATCHES,
                SeriesStyle::Line,
                "every delivered message, training batches",
            ),
        ] {
            let mut series = Vec::new();
            // The long-term test first, so that the DLG curves are drawn on top of it.
            for w in [SeriesId::Waiting, SeriesId::WaitingMatched] {
                let rs = pick(w.key(), source);
                if !rs.is_empty() {
                    series.push(series_of(
                        &rs,
                        w.label().to_string(),
                        style,
                        w.color(),
                        true,
                    ));
                }
            }
            series.push(series_of(
                &pick(dlg.key(), source),
                format!("{} ({spread_name} over seeds)", dlg.label()),
                style,
                dlg.color(),
                true,
            ));
            if source == POOLED_BATCHES {
                let ck = pick(dlg.key(), POOLED_PROBE);
                series.push(series_of(
                    &ck,
                    format!("{} (checkpoint probes)", dlg.label()),
                    SeriesStyle::Markers,
                    dlg.color(),
                    false,
                ));
            }
            series.push(series_of(
                &pick("paper-dlg", PAPER),
                "paper, DLG (Fig. 5/6)".into(),
                SeriesStyle::LineAndMarkers,
                7,
                false,
            ));
            if magnitude {
                series.push(series_of(
                    &pick("paper-waiting", PAPER),
                    "paper, long-term test (Fig. 6)".into(),
                    SeriesStyle::LineAndMarkers,
                    4,
                    false,
                ));
            }
            panels.push(LinePanel {
                title: format!("{}: {what}", dlg.label()),
                x_label: "training epoch (batches of trials)".into(),
                y_label: if magnitude {
                    "mean |dL/dm| of non-zero gradients".into()
                } else {
                    "share of message gradients ≠ 0".into()
                },
                log_y: magnitude,
                y_range: if magnitude { None } else { Some((0.0, 1.05)) },
                x_range: None,
                series,
            });
        }
    }
    panels
}

/// Every seed's learning curve (greedy test success, windowed) with its final grade, series
/// by series in the report's order.
pub fn seed_curves(h: &H4Runs) -> Vec<SeedCurve> {
    h.runs
        .iter()
        .flat_map(|(id, runs)| {
            runs.iter().map(|r| SeedCurve {
                series: id.key().into(),
                label: id.label().into(),
                seed: r.config.seed,
                grade: crate::experiments::scaffold::run_grade(r).map(|g| g.0),
                points: windowed(r, h.cfg.window * 5, |e| e.test_success),
            })
        })
        .collect()
}

/// The learning curves, one panel per series, every seed its own line coloured by its grade
/// ([`crate::experiments::seed_curves`]), with pull on arrival, the no-communication floor and
/// the oracle of the series' game.
pub fn success_panels(
    h: &H4Runs,
    curves: &[SeedCurve],
    floors: &BTreeMap<String, Floors>,
) -> Vec<LinePanel> {
    let bars = |key: &str| {
        let game = h
            .runs
            .iter()
            .find(|(id, _)| id.key() == key)
            .map(|(_, rs)| rs[0].config.game.name());
        game.and_then(|g| floors.get(g))
            .map(|f| {
                vec![
                    Level {
                        label: "pull on arrival",
                        value: f.naive,
                        color: 6,
                    },
                    Level {
                        label: "no-communication floor (exact)",
                        value: f.no_comm,
                        color: FLOOR_COLOR,
                    },
                    Level {
                        label: "oracle",
                        value: f.oracle,
                        color: 0,
                    },
                ]
            })
            .unwrap_or_default()
    };
    seed_curve_panels(curves, bars, "training epoch")
}
