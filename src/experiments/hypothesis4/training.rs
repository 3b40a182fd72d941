//! What the runs did while they trained, so that a failing series can be told apart from a
//! failing channel: how often a training trial was rewarded, the TD error, how long the
//! episodes lasted (walking agents end them early) and the gradient on the step-1 messages of
//! the training batches, at the start and at the end of training.

use std::fmt::Write as _;

use super::{H4Runs, SeriesId};
use crate::report::{sig, Table};
use crate::run::EpochRow;

/// Epochs averaged at each end of training.
pub const SPAN: usize = 100;

/// One run's start and end (means over the first and the last [`SPAN`] epochs).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingRow {
    pub series: String,
    pub seed: u64,
    pub epochs: usize,
    pub rewarded: [f64; 2],
    pub td_loss: [f64; 2],
    pub steps: [f64; 2],
    /// Mean non-zero |gradient| of the step-1 messages (None: none in the span).
    pub step1_gradient: [Option<f64>; 2],
}

fn span_mean(rows: &[EpochRow], f: impl Fn(&EpochRow) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rows.iter().filter_map(f).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The rows of every run of the main series, in series and seed order.
pub(super) fn rows(h: &H4Runs) -> Vec<TrainingRow> {
    let mut out = Vec::new();
    for (id, runs) in &h.runs {
        for r in runs {
            let e = &r.epochs;
            if e.is_empty() {
                continue;
            }
            let n = SPAN.min(e.len());
            let ends = [&e[..n], &e[e.len() - n..]];
            let both = |f: &dyn Fn(&EpochRow) -> Option<f64>| ends.map(|s| span_mean(s, f));
            let nan = |x: [Option<f64>; 2]| x.map(|v| v.unwrap_or(f64::NAN));
            out.push(TrainingRow {
                series: id.key().to_string(),
                seed: r.config.seed,
                epochs: e.len(),
                rewarded: nan(both(&|x| Some(x.stats.train_success))),
                td_loss: nan(both(&|x| Some(x.stats.td_loss))),
                steps: nan(both(&|x| Some(x.stats.steps as f64))),
                step1_gradient: both(&|x| x.stats.grads.by_send_step.get(&1)?.mean_abs_nonzero()),
            });
        }
    }
    out
}

/// `training.csv`.
pub(super) fn table(rows: &[TrainingRow]) -> Table {
    let col = |f: &dyn Fn(&TrainingRow) -> f64| rows.iter().map(f).collect::<Vec<_>>();
    let opt = |f: &dyn Fn(&TrainingRow) -> Option<f64>| rows.iter().map(f).collect::<Vec<_>>();
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("epochs", rows.iter().map(|r| r.epochs as u64).collect())
        .col_f64("rewarded_first", col(&|r| r.rewarded[0]))
        .col_f64("rewarded_last", col(&|r| r.rewarded[1]))
        .col_f64("td_loss_first", col(&|r| r.td_loss[0]))
        .col_f64("td_loss_last", col(&|r| r.td_loss[1]))
        .col_f64("steps_first", col(&|r| r.steps[0]))
        .col_f64("steps_last", col(&|r| r.steps[1]))
        .col_opt_f64("step1_gradient_first", opt(&|r| r.step1_gradient[0]))
        .col_opt_f64("step1_gradient_last", opt(&|r| r.step1_gradient[1]))
}

/// "a-b" over the seeds' values (one value: itself; none: n/a).
fn range(v: &[f64]) -> String {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    match v.iter().copied().fold(None, |acc: Option<(f64, f64)>, x| {
        Some(acc.map_or((x, x), |(a, b)| (a.min(x), b.max(x))))
    }) {
        None => "n/a".into(),
        Some((a, b)) if a == b => sig(a),
        Some((a, b)) => format!("{}-{}", sig(a), sig(b)),
    }
}

/// The index.md section: per series the range over seeds of each measure at both ends.
pub(super) fn section_md(h: &H4Runs, rows: &[TrainingRow]) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "## What the runs did in training\n\nPer series, the range over seeds of the mean over the first and the last {SPAN} training epochs: the share of training trials rewarded (exploring, noisy channel), the TD loss (mean 1/2 delta^2 per transition), the steps a training batch ran (until its last trial ended: agents that pull end a trial) and the mean non-zero |gradient| on the step-1 messages of the training batches. A series that is rarely rewarded has little for any gradient to carry, whatever its routing.\n\n| series | rewarded, first -> last | TD loss, first -> last | batch steps, first -> last | step-1 gradient, first -> last |\n|---|---|---|---|---|"
    );
    for id in h.runs.keys() {
        let sel: Vec<&TrainingRow> = rows.iter().filter(|r| r.series == id.key()).collect();
        if sel.is_empty() {
            continue;
        }
        let pair = |f: &dyn Fn(&TrainingRow) -> [f64; 2]| {
            let a: Vec<f64> = sel.iter().map(|r| f(r)[0]).collect();
            let b: Vec<f64> = sel.iter().map(|r| f(r)[1]).collect();
            format!("{} -> {}", range(&a), range(&b))
        };
        let label = label_of(h, *id);
        let _ = writeln!(
            m,
            "| {label} | {} | {} | {} | {} |",
            pair(&|r| r.rewarded),
            pair(&|r| r.td_loss),
            pair(&|r| r.steps),
            pair(&|r| r.step1_gradient.map(|g| g.unwrap_or(f64::NAN))),
        );
    }
    let _ = writeln!(m, "\nData: [`training.csv`](training.csv) (per seed).\n");
    m
}

fn label_of(h: &H4Runs, id: SeriesId) -> String {
    h.runs
        .get(&id)
        .and_then(|r| r.first())
        .map_or(id.label().to_string(), |r| {
            super::summary::series_label(h, id, &r.config)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_name_the_spread_or_the_single_value() {
        assert_eq!(range(&[0.5, 0.25, f64::NAN]), "0.250-0.500");
        assert_eq!(range(&[0.5]), "0.500");
        assert_eq!(range(&[f64::NAN]), "n/a");
    }
}
