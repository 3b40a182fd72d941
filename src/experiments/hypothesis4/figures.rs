//! Figures 5 and 6 (gradient statistics against epoch, ours beside the paper's points) and
//! Figure 4 (step-1 messages and their gradients by outcome) as rows, tables and panels.

use super::*;
use crate::probe::listening::Grade;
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

/// The colour of a seed's line in the learning curves: its final grade (None: no final
/// evaluation, e.g. a run still training).
fn grade_color(grade: Option<Grade>) -> usize {
    match grade {
        Some(Grade::Full) => 2,
        Some(Grade::Partial) => 4,
        Some(Grade::None) => 3,
        None => 5,
    }
}

fn grade_name(grade: Option<Grade>) -> &'static str {
    grade.map_or("not graded", Grade::name)
}

/// One seed's learning curve: the greedy test success, windowed, and the run's final grade.
pub struct SeedCurve {
    pub series: SeriesId,
    pub game: &'static str,
    pub seed: u64,
    pub grade: Option<Grade>,
    pub points: Vec<(f64, Option<f64>)>,
}

/// Every seed's learning curve, series by series in the report's order, seeds in order.
pub fn seed_curves(h: &H4Runs) -> Vec<SeedCurve> {
    h.runs
        .iter()
        .flat_map(|(id, runs)| {
            runs.iter().map(|r| SeedCurve {
                series: *id,
                game: r.config.game.name(),
                seed: r.config.seed,
                grade: crate::experiments::scaffold::run_grade(r).map(|g| g.0),
                points: windowed(r, h.cfg.window * 5, |e| e.test_success),
            })
        })
        .collect()
}

/// `learning_curves.csv`: one row per seed and window, with the seed's final grade.
pub fn seed_curves_table(curves: &[SeedCurve]) -> Table {
    let rows: Vec<(&SeedCurve, f64, Option<f64>)> = curves
        .iter()
        .flat_map(|c| c.points.iter().map(move |&(x, y)| (c, x, y)))
        .collect();
    Table::new()
        .col_str(
            "series",
            rows.iter().map(|r| r.0.series.key().to_string()).collect(),
        )
        .col_u64("seed", rows.iter().map(|r| r.0.seed).collect())
        .col_str(
            "grade",
            rows.iter()
                .map(|r| grade_name(r.0.grade).to_string())
                .collect(),
        )
        .col_f64("epoch", rows.iter().map(|r| r.1).collect())
        .col_opt_f64("test_success", rows.iter().map(|r| r.2).collect())
}

/// The learning curves, one panel per series: every seed's greedy test success (windowed) as
/// its own line, coloured by the seed's final grade, with the success bars of its game as
/// flat lines. A set of seeds that splits into protocols and failures is bimodal, so no mean
/// over seeds is drawn.
pub fn success_panels(
    curves: &[SeedCurve],
    bars: &BTreeMap<String, crate::game::floor::Floors>,
) -> Vec<LinePanel> {
    let mut ids: Vec<SeriesId> = curves.iter().map(|c| c.series).collect();
    ids.dedup();
    let mut panels = Vec::new();
    for id in ids {
        // Grade by grade (full first), so that every panel's legend has the same order.
        let rank = |g: Option<Grade>| g.map_or(Grade::ALL.len(), |g| g as usize);
        let mut seeds: Vec<&SeedCurve> = curves.iter().filter(|c| c.series == id).collect();
        seeds.sort_by_key(|c| (rank(c.grade), c.seed));
        let x_max = seeds
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.0))
            .fold(0.0_f64, f64::max);
        let mut series = Vec::new();
        // The legend names each grade once, with its count; the other seeds of the grade
        // are drawn unlabelled in the same colour.
        let mut named = Vec::new();
        for c in &seeds {
            let label = if named.contains(&c.grade) {
                String::new()
            } else {
                named.push(c.grade);
                let n = seeds.iter().filter(|o| o.grade == c.grade).count();
                format!("{} ({n} of {} seeds)", grade_name(c.grade), seeds.len())
            };
            series.push(Series {
                label,
                x: c.points.iter().map(|p| p.0).collect(),
                y: c.points.iter().map(|p| p.1.unwrap_or(f64::NAN)).collect(),
                band: None,
                style: SeriesStyle::Line,
                color: grade_color(c.grade),
            });
        }
        if let Some(f) = bars.get(seeds[0].game) {
            for (label, v, color) in [
                ("pull on arrival", f.naive, 6),
                ("no-communication floor (exact)", f.no_comm, 7),
                ("oracle", f.oracle, 0),
            ] {
                series.push(Series {
                    label: format!("{label} {}", crate::report::sig(v)),
                    x: vec![0.0, x_max],
                    y: vec![v, v],
                    band: None,
                    style: SeriesStyle::Line,
                    color,
                });
            }
        }
        panels.push(LinePanel {
            title: format!("{}: per seed", id.label()),
            x_label: "training epoch".into(),
            y_label: "greedy test success".into(),
            log_y: false,
            y_range: Some((0.0, 1.05)),
            x_range: Some((0.0, x_max.max(1.0))),
            series,
        });
    }
    panels
}
