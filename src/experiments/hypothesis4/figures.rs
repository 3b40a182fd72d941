//! Figures 5 and 6 (gradient statistics against epoch, ours beside the paper's points) and
//! Figure 4 (step-1 messages and their gradients by outcome) as rows, tables and panels.

use super::*;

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

/// One point of a figure's CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct FigRow {
    pub series: String,
    pub source: String,
    pub epoch: f64,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub n: usize,
}

pub(super) fn fig_table(rows: &[FigRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("source", rows.iter().map(|r| r.source.clone()).collect())
        .col_f64("epoch", rows.iter().map(|r| r.epoch).collect())
        .col_opt_f64("mean", rows.iter().map(|r| r.mean).collect())
        .col_opt_f64("std", rows.iter().map(|r| r.std).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
}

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

/// Rows of Figure 5 (`nonzero`) or Figure 6 (magnitude) for every series and source.
pub fn figure_rows(h: &H4Runs, magnitude: bool) -> Vec<FigRow> {
    let mut rows = Vec::new();
    let stat_epoch = |e: &run::EpochRow| {
        if magnitude {
            e.stats.grads.all.mean_abs_nonzero()
        } else {
            e.stats.grads.all.nonzero_frac()
        }
    };
    let stat_ck = |g: &crate::probe::GradAccum| {
        if magnitude {
            g.mean_abs_nonzero()
        } else {
            g.nonzero_frac()
        }
    };
    for (id, runs) in &h.runs {
        let per_seed: Vec<Vec<(f64, Option<f64>)>> = runs
            .iter()
            .map(|r| windowed(r, h.cfg.window, stat_epoch))
            .collect();
        if let Some(first) = per_seed.first() {
            for (i, (x, _)) in first.iter().enumerate() {
                let vals: Vec<Option<f64>> = per_seed
                    .iter()
                    .map(|s| s.get(i).and_then(|p| p.1))
                    .collect();
                let ms = mean_std(&vals);
                rows.push(FigRow {
                    series: id.key().into(),
                    source: "training batches".into(),
                    epoch: *x,
                    mean: ms.map(|m| m.mean),
                    std: ms.map(|m| m.std),
                    n: ms.map_or(0, |m| m.n),
                });
            }
        }
        let cfg = match id {
            SeriesId::Waiting => &h.cfg.waiting,
            _ => &h.cfg.dlg,
        };
        for &e in &cfg.probe.checkpoints {
            let ms = mean_std(&at_checkpoint(runs, e, stat_ck));
            rows.push(FigRow {
                series: id.key().into(),
                source: "checkpoint probe".into(),
                epoch: e as f64,
                mean: ms.map(|m| m.mean),
                std: ms.map(|m| m.std),
                n: ms.map_or(0, |m| m.n),
            });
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
                    source: "paper".into(),
                    epoch: e,
                    mean: Some(v),
                    std: None,
                    n: 1,
                });
            }
        }
    }
    rows
}

/// The line panels of Figure 5 or 6 from their rows: one panel per DLG routing, each with the
/// long-term test as reference, our checkpoint probes and the paper's points.
pub fn figure_panels(rows: &[FigRow], magnitude: bool) -> Vec<LinePanel> {
    let pick = |series: &str, source: &str| -> Vec<&FigRow> {
        rows.iter()
            .filter(|r| r.series == series && r.source == source && r.mean.is_some())
            .collect()
    };
    let series_of =
        |rs: &[&FigRow], label: String, style: SeriesStyle, color: usize, band: bool| Series {
            label,
            x: rs.iter().map(|r| r.epoch).collect(),
            y: rs.iter().map(|r| r.mean.unwrap_or(f64::NAN)).collect(),
            band: band.then(|| rs.iter().map(|r| r.std.unwrap_or(0.0)).collect()),
            style,
            color,
        };
    let mut panels = Vec::new();
    for dlg in [SeriesId::DlgCorrect, SeriesId::DlgPaper] {
        let train = pick(dlg.key(), "training batches");
        if train.is_empty() {
            continue;
        }
        // The long-term test first, so that the DLG curves are drawn on top of it.
        let mut series = Vec::new();
        let w = pick(SeriesId::Waiting.key(), "training batches");
        if !w.is_empty() {
            series.push(series_of(
                &w,
                format!("{} (batches)", SeriesId::Waiting.label()),
                SeriesStyle::Line,
                SeriesId::Waiting.color(),
                true,
            ));
        }
        series.push(series_of(
            &train,
            format!("{} (batches, mean ± std)", dlg.label()),
            SeriesStyle::Line,
            dlg.color(),
            true,
        ));
        let ck = pick(dlg.key(), "checkpoint probe");
        series.push(series_of(
            &ck,
            format!("{} (checkpoint probes)", dlg.label()),
            SeriesStyle::Markers,
            dlg.color(),
            false,
        ));
        let paper_dlg = pick("paper-dlg", "paper");
        series.push(series_of(
            &paper_dlg,
            "paper, DLG (Fig. 5/6)".into(),
            SeriesStyle::LineAndMarkers,
            7,
            false,
        ));
        if magnitude {
            let paper_w = pick("paper-waiting", "paper");
            series.push(series_of(
                &paper_w,
                "paper, long-term test (Fig. 6)".into(),
                SeriesStyle::LineAndMarkers,
                4,
                false,
            ));
        }
        panels.push(LinePanel {
            title: dlg.label().to_string(),
            x_label: "training epoch (batches of trials)".into(),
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

/// Step-1 messages of a probe at `epoch`, one entry per (trial, receiver): the sender's two
/// first logits, the gradient on them, the sender's lever and the outcome case.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePoint {
    pub trial: usize,
    pub receiver: usize,
    pub sender_lever: u32,
    pub case: u8,
    pub logit: [f64; 2],
    pub gradient: [f64; 2],
}

pub fn message_points(records: &[TrialRecord], epoch: usize) -> Vec<MessagePoint> {
    let mut map: BTreeMap<(usize, usize), MessagePoint> = BTreeMap::new();
    for r in records
        .iter()
        .filter(|r| r.epoch == epoch && r.send_step == 1 && r.bit < 2)
    {
        let p = map.entry((r.trial, r.receiver)).or_insert(MessagePoint {
            trial: r.trial,
            receiver: r.receiver,
            sender_lever: r.sender_lever,
            case: r.case,
            logit: [f64::NAN; 2],
            gradient: [f64::NAN; 2],
        });
        p.logit[r.bit] = r.logit as f64;
        p.gradient[r.bit] = r.gradient as f64;
    }
    map.into_values()
        .filter(|p| p.logit.iter().all(|v| v.is_finite()))
        .collect()
}

pub(super) fn scatter_table(points: &[MessagePoint], game: &str, seed: u64, epoch: usize) -> Table {
    Table::new()
        .col_str("game", vec![game.to_string(); points.len()])
        .col_u64("seed", vec![seed; points.len()])
        .col_u64("epoch", vec![epoch as u64; points.len()])
        .col_u64("trial", points.iter().map(|p| p.trial as u64).collect())
        .col_u64(
            "receiver",
            points.iter().map(|p| p.receiver as u64).collect(),
        )
        .col_u64(
            "sender_lever",
            points.iter().map(|p| p.sender_lever as u64).collect(),
        )
        .col_u64("case", points.iter().map(|p| p.case as u64).collect())
        .col_f64("logit_bit1", points.iter().map(|p| p.logit[0]).collect())
        .col_f64("logit_bit2", points.iter().map(|p| p.logit[1]).collect())
        .col_f64(
            "gradient_bit1",
            points.iter().map(|p| p.gradient[0]).collect(),
        )
        .col_f64(
            "gradient_bit2",
            points.iter().map(|p| p.gradient[1]).collect(),
        )
}

/// Figure 4's panels: success grouped by the sender's lever (intention), and the two failure
/// kinds (reaction), each group with its std ellipse and the negative mean gradient.
pub fn scatter_panels(points: &[MessagePoint]) -> Vec<ScatterPanel> {
    let kinds = [
        (3u8, "success: both pulled at the earliest step"),
        (1u8, "failure: receiver pulled too early"),
        (2u8, "failure: receiver waited too long"),
    ];
    kinds
        .iter()
        .map(|(case, title)| ScatterPanel {
            title: title.to_string(),
            x_label: "message bit 1 (logit)".into(),
            y_label: "message bit 2 (logit)".into(),
            groups: [2u32, 3, 4]
                .iter()
                .map(|&lever| {
                    let pts: Vec<&MessagePoint> = points
                        .iter()
                        .filter(|p| p.case == *case && p.sender_lever == lever)
                        .collect();
                    let arrow = (!pts.is_empty()).then(|| {
                        let n = pts.len() as f64;
                        (
                            -pts.iter().map(|p| p.gradient[0]).sum::<f64>() / n,
                            -pts.iter().map(|p| p.gradient[1]).sum::<f64>() / n,
                        )
                    });
                    ScatterGroup {
                        label: format!("sender lever {lever}"),
                        points: pts.iter().map(|p| (p.logit[0], p.logit[1])).collect(),
                        arrow,
                        color: lever as usize - 2,
                    }
                })
                .collect(),
        })
        .collect()
}
