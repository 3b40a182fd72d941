//! The numbers behind the figures, per series over its runs: Figure 5 (shares of non-zero and
//! of above-threshold message gradients), Figure 6 (mean magnitude of the non-zero ones), each
//! in the paper's scope and pooled, and the learning curves; with the line panels that draw
//! them.

use super::load::LoadedRun;
use super::series::SeriesRuns;
use crate::experiments::seed_curves::{seed_curve_panels, SeedCurve};
use crate::probe::step1::{share_above, step1_magnitudes, MagnitudeStats, PAPER_DIRECTION};
use crate::report::rows::{centre_spread, FigRow};
use crate::report::{mean, Band, LinePanel, Series, SeriesStyle, Table};

/// The paper's scope: the step-1 message, agent 2 -> agent 1, per trial (both bits pooled),
/// from `probe_trials.csv`.
pub const PAPER_SCOPE: &str = "paper scope";
/// Every delivered message element of the checkpoint probe, from `checkpoints.csv`.
pub const POOLED: &str = "pooled";
/// Share of gradients that are not exactly zero.
pub const NONZERO: &str = "nonzero";
/// Share of gradients with |g| above the run's `probe.nonzero_eps`.
pub const ABOVE: &str = "above_threshold";

/// The target number of points of a learning curve: tests are averaged over windows of
/// `ceil(last epoch / CURVE_POINTS)` epochs.
pub const CURVE_POINTS: usize = 100;

/// A run's paper-scope statistics at a checkpoint: (share non-zero, share above its
/// threshold, mean |g| of the non-zero ones); None without step-1 records there.
fn paper_scope(run: &LoadedRun, epoch: usize) -> Option<(f64, f64, Option<f64>)> {
    let records = run.records.as_deref()?;
    let g = step1_magnitudes(records, epoch, PAPER_DIRECTION, None);
    let stats = MagnitudeStats::of(&g)?;
    Some((
        stats.nonzero_frac,
        share_above(&g, run.nonzero_eps),
        stats.mean_abs_nonzero,
    ))
}

/// A run's pooled statistic `f` at a checkpoint (None without that checkpoint).
fn pooled(
    run: &LoadedRun,
    epoch: usize,
    f: impl Fn(&super::load::Checkpoint) -> Option<f64>,
) -> Option<f64> {
    run.checkpoints
        .as_deref()?
        .iter()
        .find(|c| c.epoch == epoch)
        .and_then(f)
}

/// The checkpoint epochs of any run of a series, ascending.
fn epochs_of(runs: &[&LoadedRun]) -> Vec<usize> {
    let mut e: Vec<usize> = runs.iter().flat_map(|r| r.checkpoint_epochs()).collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// One row of `fig5_nonzero_fraction.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct ShareRow {
    pub series: String,
    pub source: &'static str,
    pub statistic: &'static str,
    pub epoch: usize,
    pub mean: f64,
    pub std: f64,
    pub n: usize,
    /// The threshold of [`ABOVE`] when every run of the series has the same one.
    pub threshold: Option<f64>,
}

/// The threshold shared by the runs (None if they differ).
fn common_threshold(runs: &[&LoadedRun]) -> Option<f64> {
    let t = runs.first()?.nonzero_eps;
    runs.iter().all(|r| r.nonzero_eps == t).then_some(t)
}

/// Figure 5's rows: per series, source, statistic and checkpoint the mean and std over the
/// runs that have a value there (no row where none has).
pub fn share_rows(all: &[LoadedRun], series: &[SeriesRuns]) -> Vec<ShareRow> {
    let mut rows = Vec::new();
    for s in series {
        let runs: Vec<&LoadedRun> = s.runs.iter().map(|&i| &all[i]).collect();
        let threshold = common_threshold(&runs);
        for (source, statistic) in [
            (PAPER_SCOPE, NONZERO),
            (PAPER_SCOPE, ABOVE),
            (POOLED, NONZERO),
            (POOLED, ABOVE),
        ] {
            for e in epochs_of(&runs) {
                let vals: Vec<Option<f64>> = runs
                    .iter()
                    .map(|r| match (source, statistic) {
                        (PAPER_SCOPE, NONZERO) => paper_scope(r, e).map(|p| p.0),
                        (PAPER_SCOPE, _) => paper_scope(r, e).map(|p| p.1),
                        (_, NONZERO) => pooled(r, e, |c| c.nonzero_frac),
                        _ => pooled(r, e, |c| c.above_eps_frac),
                    })
                    .collect();
                let (Some(mean), Some(std), n) = centre_spread(&vals, false) else {
                    continue;
                };
                rows.push(ShareRow {
                    series: s.name.clone(),
                    source,
                    statistic,
                    epoch: e,
                    mean,
                    std,
                    n,
                    threshold: (statistic == ABOVE).then_some(threshold).flatten(),
                });
            }
        }
    }
    rows
}

pub fn share_table(rows: &[ShareRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("source", rows.iter().map(|r| r.source).collect())
        .col_str("statistic", rows.iter().map(|r| r.statistic).collect())
        .col_u64("epoch", rows.iter().map(|r| r.epoch as u64).collect())
        .col_f64("mean", rows.iter().map(|r| r.mean).collect())
        .col_f64("std", rows.iter().map(|r| r.std).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
        .col_opt_f64("threshold", rows.iter().map(|r| r.threshold).collect())
}

/// Figure 6's rows: per series, source and checkpoint the geometric mean and geometric std of
/// the runs' mean |g| over non-zero gradients (runs whose gradients were all zero there have
/// no magnitude and are not counted).
pub fn magnitude_rows(all: &[LoadedRun], series: &[SeriesRuns]) -> Vec<FigRow> {
    let mut rows = Vec::new();
    for s in series {
        let runs: Vec<&LoadedRun> = s.runs.iter().map(|&i| &all[i]).collect();
        for source in [PAPER_SCOPE, POOLED] {
            for e in epochs_of(&runs) {
                let vals: Vec<Option<f64>> = runs
                    .iter()
                    .map(|r| {
                        if source == PAPER_SCOPE {
                            paper_scope(r, e).and_then(|p| p.2)
                        } else {
                            pooled(r, e, |c| c.mean_abs_nonzero)
                        }
                    })
                    .collect();
                let (centre, spread, n) = centre_spread(&vals, true);
                if centre.is_none() {
                    continue;
                }
                rows.push(FigRow {
                    series: s.name.clone(),
                    source: source.into(),
                    epoch: e as f64,
                    centre,
                    spread,
                    n,
                });
            }
        }
    }
    rows
}

/// The window of the learning curves: a multiple of the spacing of the tests (the gcd of
/// their epochs, `train.test_every` for runs made alike), so that each window holds the same
/// number of tests, with about [`CURVE_POINTS`] windows over the longest run. `per_test`: one
/// test per window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CurveWindow {
    pub epochs: usize,
    pub per_test: bool,
}

pub fn curve_window(all: &[LoadedRun]) -> CurveWindow {
    fn gcd(a: usize, b: usize) -> usize {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }
    let epochs = || all.iter().flat_map(|r| r.tests.iter().map(|t| t.0));
    let step = epochs().fold(0, gcd).max(1);
    let last = epochs().max().unwrap_or(1);
    let k = (last / step).div_ceil(CURVE_POINTS).max(1);
    CurveWindow {
        epochs: k * step,
        per_test: k == 1,
    }
}

/// Every run's learning curve: the mean of its tests in each window of `window` epochs
/// (window k holds the epochs (k - 1) * window + 1 ..= k * window), with its final grade.
pub fn seed_curves(
    all: &[LoadedRun],
    series: &[SeriesRuns],
    window: CurveWindow,
) -> Vec<SeedCurve> {
    let window = window.epochs;
    let end_of = |epoch: usize| epoch.div_ceil(window).max(1) * window;
    series
        .iter()
        .flat_map(|s| {
            s.runs.iter().map(move |&i| {
                let r = &all[i];
                // The tests are in epoch order, so each window's tests lie side by side.
                let points = r
                    .tests
                    .chunk_by(|a, b| end_of(a.0) == end_of(b.0))
                    .map(|w| {
                        let v: Vec<f64> = w.iter().map(|t| t.1).collect();
                        (end_of(w[0].0) as f64, Some(mean(&v)))
                    })
                    .collect();
                SeedCurve {
                    series: s.name.clone(),
                    label: s.name.clone(),
                    seed: r.seed,
                    grade: r.grade,
                    points,
                }
            })
        })
        .collect()
}

/// A series' legend label: its name and how many runs it averages.
fn legend(s: &SeriesRuns, spread: &str) -> String {
    match s.runs.len() {
        1 => format!("{} (1 run)", s.name),
        k => format!("{} ({spread} over {k} runs)", s.name),
    }
}

/// Figure 5's panels, 2 x 2: the share non-zero and the share above the threshold (rows), in
/// the paper's scope and pooled (columns).
pub fn share_panels(rows: &[ShareRow], series: &[SeriesRuns]) -> Vec<LinePanel> {
    let mut panels = Vec::new();
    for (statistic, what) in [
        (NONZERO, "share of message gradients ≠ 0"),
        (ABOVE, "share of message gradients above the threshold"),
    ] {
        for (source, title) in [
            (
                PAPER_SCOPE,
                "paper scope: step-1 message, agent 2 -> 1, per trial",
            ),
            (POOLED, "pooled: every delivered message, checkpoint probes"),
        ] {
            let lines = series
                .iter()
                .enumerate()
                .filter_map(|(i, s)| {
                    let rs: Vec<&ShareRow> = rows
                        .iter()
                        .filter(|r| r.series == s.name && r.source == source)
                        .filter(|r| r.statistic == statistic)
                        .collect();
                    (!rs.is_empty()).then(|| Series {
                        label: legend(s, "mean ± std"),
                        x: rs.iter().map(|r| r.epoch as f64).collect(),
                        y: rs.iter().map(|r| r.mean).collect(),
                        band: Some(Band::PlusMinus(rs.iter().map(|r| r.std).collect())),
                        style: SeriesStyle::LineAndMarkers,
                        color: i,
                    })
                })
                .collect();
            panels.push(LinePanel {
                title: format!("{title}: {}", short(statistic)),
                x_label: "training epoch".into(),
                y_label: what.into(),
                log_y: false,
                y_range: Some((0.0, 1.05)),
                x_range: None,
                series: lines,
            });
        }
    }
    panels
}

fn short(statistic: &str) -> &'static str {
    if statistic == NONZERO {
        "≠ 0"
    } else {
        "above threshold"
    }
}

/// Figure 6's panels: the paper's scope and pooled, log axis, geometric bands.
pub fn magnitude_panels(rows: &[FigRow], series: &[SeriesRuns]) -> Vec<LinePanel> {
    [
        (
            PAPER_SCOPE,
            "paper scope: step-1 message, agent 2 -> 1, per trial",
        ),
        (POOLED, "pooled: every delivered message, checkpoint probes"),
    ]
    .iter()
    .map(|(source, title)| LinePanel {
        title: title.to_string(),
        x_label: "training epoch".into(),
        y_label: "mean |dL/dm| of non-zero gradients".into(),
        log_y: true,
        y_range: None,
        x_range: None,
        series: series
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let rs: Vec<&FigRow> = rows
                    .iter()
                    .filter(|r| r.series == s.name && r.source == *source)
                    .collect();
                (!rs.is_empty()).then(|| Series {
                    label: legend(s, "geometric mean ×/÷ geometric std"),
                    x: rs.iter().map(|r| r.epoch).collect(),
                    y: rs.iter().map(|r| r.centre.unwrap_or(f64::NAN)).collect(),
                    band: Some(Band::TimesDivide(
                        rs.iter().map(|r| r.spread.unwrap_or(1.0)).collect(),
                    )),
                    style: SeriesStyle::LineAndMarkers,
                    color: i,
                })
            })
            .collect(),
    })
    .collect()
}

/// The learning curves: one panel, every series' mean ± std.
/// One panel per series, every run its own line in its grade's colour
/// ([`crate::experiments::seed_curves`]).
pub fn curve_panels(curves: &[SeedCurve], window: CurveWindow) -> Vec<LinePanel> {
    let x_label = if window.per_test {
        "training epoch".to_string()
    } else {
        format!(
            "training epoch (mean of each run's tests per {} epochs)",
            window.epochs
        )
    };
    seed_curve_panels(curves, |_| Vec::new(), &x_label)
}
