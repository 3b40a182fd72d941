//! Where the message gradient is lost: runs that record, at the key epochs, the gradient at
//! every input of every step (`probe.input_gradients`, `probe::inputs`). The state components,
//! agent id and previous action are embedded and summed, so they share the gradient at the
//! summed input; the received message reaches that sum through its own path (sigmoid, batch
//! norm, linear, ReLU). A message gradient that is small because the TD errors' gradient
//! fades on its way back through the recurrence is small at the summed input of its step too;
//! one lost in the message's path is small at the message only.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::batch_copies::to_key_epochs;
use super::H4Config;
use crate::config::{Config, Routing};
use crate::experiments::runs::{PlannedRun, RunConfig};
use crate::report::{geometric_mean_std, sig, Table};
use crate::run::RunResult;

/// `input_gradients` of the settings: how many seeds (from `first_seed`) get the runs (0 =
/// none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputGradientRuns {
    pub seeds: usize,
}

impl InputGradientRuns {
    pub fn is_off(&self) -> bool {
        self.seeds == 0
    }
}

/// The prefix of the runs' names.
pub(super) const PREFIX: &str = "inputs-";

/// The series: the correct-routing DLG (whose failure at the paper's settings is in question)
/// and the long-term test (which learns).
const SERIES: [(&str, &str); 2] = [
    ("dlg-correct", "DLG, correct routing"),
    ("waiting", "long-term test"),
];

fn series_config(cfg: &H4Config, key: &str) -> Config {
    let mut c = if key == "waiting" {
        cfg.waiting.clone()
    } else {
        let mut d = cfg.dlg.clone();
        d.train.routing = Routing::Correct;
        d
    };
    c.probe.input_gradients = true;
    to_key_epochs(cfg, c)
}

/// The runs of the plan (none when off).
pub(super) fn planned_runs(cfg: &H4Config) -> Vec<PlannedRun> {
    let seeds = cfg.input_gradients.seeds.min(cfg.seeds) as u64;
    SERIES
        .iter()
        .flat_map(|(key, _)| {
            (0..seeds).map(move |i| {
                let mut c = series_config(cfg, key);
                c.seed = cfg.first_seed + i;
                PlannedRun {
                    name: format!("{PREFIX}{key}-seed{}", c.seed),
                    label: format!("inputs {key} s{}", c.seed),
                    config: RunConfig::Flat(c),
                    needs: None,
                }
            })
        })
        .collect()
}

/// One run's gradients at one key epoch and step: the mean |element| at the summed input and
/// at the received message (zeros included; None where the step has none).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputRow {
    pub series: String,
    pub seed: u64,
    pub epoch: usize,
    pub step: usize,
    pub embedded_mean_abs: Option<f64>,
    pub message_count: u64,
    pub message_mean_abs: Option<f64>,
}

impl InputRow {
    /// message / summed input at this step: what the message's path passes back.
    pub fn path_factor(&self) -> Option<f64> {
        let (m, e) = (self.message_mean_abs?, self.embedded_mean_abs?);
        (e > 0.0).then(|| m / e)
    }
}

/// The rows of the runs named `name`, in plan order.
pub(super) fn rows(runs: &[(String, RunResult)]) -> Vec<InputRow> {
    let mut out = Vec::new();
    for (name, r) in runs {
        let series = name
            .trim_start_matches(PREFIX)
            .rsplit_once("-seed")
            .map_or(name.as_str(), |(s, _)| s)
            .to_string();
        for (epoch, g) in &r.input_gradients {
            for (i, s) in g.steps.iter().enumerate() {
                out.push(InputRow {
                    series: series.clone(),
                    seed: r.config.seed,
                    epoch: *epoch,
                    step: i + 1,
                    embedded_mean_abs: s.embedded.mean_abs(),
                    message_count: s.message.count,
                    message_mean_abs: s.message.mean_abs(),
                });
            }
        }
    }
    out
}

/// `input_gradients.csv`.
pub(super) fn table(rows: &[InputRow]) -> Table {
    let f = |g: &dyn Fn(&InputRow) -> Option<f64>| rows.iter().map(g).collect::<Vec<_>>();
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("epoch", rows.iter().map(|r| r.epoch as u64).collect())
        .col_u64("step", rows.iter().map(|r| r.step as u64).collect())
        .col_opt_f64("embedded_mean_abs", f(&|r| r.embedded_mean_abs))
        .col_u64(
            "message_count",
            rows.iter().map(|r| r.message_count).collect(),
        )
        .col_opt_f64("message_mean_abs", f(&|r| r.message_mean_abs))
        .col_opt_f64("path_factor", f(&|r| r.path_factor()))
}

/// The first step at which the series' runs receive messages at `epoch` (the DLG's and the
/// long-term test's first message arrives at step 2).
fn first_message_step(rows: &[InputRow], series: &str, epoch: usize) -> Option<usize> {
    rows.iter()
        .filter(|r| r.series == series && r.epoch == epoch && r.message_count > 0)
        .map(|r| r.step)
        .min()
}

/// Geometric mean over seeds of `f` of the rows of (series, epoch, step), with its range and
/// the number of seeds with a positive value.
fn geo(
    rows: &[InputRow],
    (series, epoch, step): (&str, usize, usize),
    f: fn(&InputRow) -> Option<f64>,
) -> Option<(f64, f64, f64, usize)> {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.series == series && r.epoch == epoch && r.step == step)
        .filter_map(f)
        .filter(|&x| x > 0.0)
        .collect();
    let (g, _) = geometric_mean_std(&v)?;
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, 0f64), |(a, b), &x| (a.min(x), b.max(x)));
    Some((g, lo, hi, v.len()))
}

fn geo_text(g: Option<(f64, f64, f64, usize)>) -> String {
    match g {
        None => "0".into(),
        Some((g, _, _, 1)) => format!("{} (1 seed)", sig(g)),
        Some((g, lo, hi, n)) => format!("{} ({}-{}, {n} seeds)", sig(g), sig(lo), sig(hi)),
    }
}

/// The verdict's sentence, at the first key epoch: the DLG's and the long-term test's
/// gradients at the summed input and at the message of the first message step, and where the
/// DLG's smaller message gradient is lost.
pub(super) fn verdict(rows: &[InputRow]) -> Option<String> {
    let e = rows.iter().map(|r| r.epoch).min()?;
    let at = |series: &'static str| {
        let s = first_message_step(rows, series, e)?;
        let input = geo(rows, (series, e, s), |r| r.embedded_mean_abs)?.0;
        let message = geo(rows, (series, e, s), |r| r.message_mean_abs).map_or(0.0, |g| g.0);
        Some((s, input, message))
    };
    let (ds, di, dm) = at("dlg-correct")?;
    let (ws, wi, wm) = at("waiting")?;
    let head = format!(
        "Where the message gradient is lost (correct routing, epoch {e}, geometric means over seeds of mean |gradient|): in the DLG the summed input of step {ds}, where the first message arrives, gets {} and the message {}; in the long-term test (step {ws}) {} and {}.",
        sig(di),
        sig(dm),
        sig(wi),
        sig(wm)
    );
    let (input_ratio, path_ratio) = (wi / di, (wm / wi) / (dm / di).max(f64::MIN_POSITIVE));
    let judgement = if dm == 0.0 {
        " No DLG message gets a non-zero gradient there, so the comparison of paths is void."
            .to_string()
    } else if input_ratio >= 3.0 && path_ratio < 3.0 {
        format!(
            " The DLG's gradient is {}x smaller already at the summed input, and its message's path passes a similar share ({} against {}): it is lost on the way back from the TD errors to that step, not in the channel.",
            sig(input_ratio),
            sig(dm / di),
            sig(wm / wi)
        )
    } else if path_ratio >= 3.0 {
        format!(
            " The message's path passes {}x less of the DLG's gradient than of the long-term test's ({} against {}): it is lost in the channel (sigmoid, batch norm, linear map) more than on the way back through the recurrence ({}x at the summed input).",
            sig(path_ratio),
            sig(dm / di),
            sig(wm / wi),
            sig(input_ratio)
        )
    } else {
        format!(
            " Neither the summed input ({}x) nor the message's path ({}x) differs by a factor of 3 or more between the games.",
            sig(input_ratio),
            sig(path_ratio)
        )
    };
    Some(format!("{head}{judgement}"))
}

/// The index.md section: per series and key epoch, the gradient at the summed input of step 1,
/// of the first message step and of the last step, and the message's.
pub(super) fn section_md(rows: &[InputRow]) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "## The gradient at every input\n\nThe same kind of probe as the message gradient's (frozen weights, training-mode batches, the TD loss), with the gradient at every input of every step recorded too. The state components, agent id and previous action are embedded and summed, so they share the gradient at the summed input; the message reaches that sum through its own path (sigmoid, batch norm, linear, ReLU). Mean |element| (zeros included), geometric mean over seeds (range); \"path\" = message / summed input at the first message step:\n\n| series | epoch | input, step 1 | input, first message step | message there | path | input, last step |\n|---|---|---|---|---|---|---|"
    );
    let mut keys: Vec<(String, usize)> = Vec::new();
    for r in rows {
        let k = (r.series.clone(), r.epoch);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (series, epoch) in keys {
        let label = SERIES
            .iter()
            .find(|(k, _)| *k == series)
            .map_or(series.as_str(), |(_, l)| l);
        let last = rows
            .iter()
            .filter(|r| r.series == series && r.epoch == epoch && r.embedded_mean_abs > Some(0.0))
            .map(|r| r.step)
            .max()
            .unwrap_or(1);
        let first = first_message_step(rows, &series, epoch);
        let k = |s| (series.as_str(), epoch, s);
        let (input_m, message, path) = match first {
            Some(s) => (
                format!(
                    "{} (step {s})",
                    geo_text(geo(rows, k(s), |r| r.embedded_mean_abs))
                ),
                geo_text(geo(rows, k(s), |r| r.message_mean_abs)),
                geo_text(geo(rows, k(s), InputRow::path_factor)),
            ),
            None => ("-".into(), "no message".into(), "-".into()),
        };
        let _ = writeln!(
            m,
            "| {label} | {epoch} | {} | {input_m} | {message} | {path} | {} (step {last}) |",
            geo_text(geo(rows, k(1), |r| r.embedded_mean_abs)),
            geo_text(geo(rows, k(last), |r| r.embedded_mean_abs)),
        );
    }
    let _ = writeln!(
        m,
        "\nData: [`input_gradients.csv`](input_gradients.csv) (every step of every seed).\n"
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(series: &str, seed: u64, step: usize, input: f64, message: Option<f64>) -> InputRow {
        InputRow {
            series: series.into(),
            seed,
            epoch: 100,
            step,
            embedded_mean_abs: Some(input),
            message_count: u64::from(message.is_some()) * 64,
            message_mean_abs: message,
        }
    }

    fn games(dlg: (f64, f64), waiting: (f64, f64)) -> Vec<InputRow> {
        vec![
            row("dlg-correct", 1, 1, 1.0, None),
            row("dlg-correct", 1, 2, dlg.0, Some(dlg.1)),
            row("waiting", 1, 1, 1.0, None),
            row("waiting", 1, 2, waiting.0, Some(waiting.1)),
        ]
    }

    #[test]
    fn the_loss_is_placed_where_the_factors_say() {
        // Small at the DLG's summed input already, the same path share: the recurrence.
        let t = verdict(&games((1e-3, 1e-4), (1e-1, 1e-2))).unwrap();
        assert!(
            t.contains("100x smaller already at the summed input"),
            "{t}"
        );
        assert!(t.contains("not in the channel"), "{t}");
        // The same input gradient, a path passing 50x less: the channel.
        let t = verdict(&games((1e-2, 2e-5), (1e-2, 1e-3))).unwrap();
        assert!(t.contains("passes 50.0x less"), "{t}");
        assert!(t.contains("lost in the channel"), "{t}");
        // Neither differs.
        let t = verdict(&games((1e-2, 1e-3), (2e-2, 2e-3))).unwrap();
        assert!(t.contains("Neither the summed input (2.00x)"), "{t}");
        // No message gradient at all in the DLG.
        let t = verdict(&games((1e-2, 0.0), (2e-2, 2e-3))).unwrap();
        assert!(t.contains("comparison of paths is void"), "{t}");
        assert!(verdict(&[]).is_none());
    }

    #[test]
    fn the_section_has_a_row_per_series_and_epoch() {
        let mut rows = games((1e-3, 1e-4), (1e-1, 1e-2));
        rows.push(row("dlg-correct", 2, 2, 4e-3, Some(1e-4)));
        let md = section_md(&rows);
        assert_eq!(
            md.matches("| DLG, correct routing | 100 |").count(),
            1,
            "{md}"
        );
        assert!(
            md.contains("0.00200 (0.00100-0.00400, 2 seeds) (step 2)"),
            "{md}"
        );
        assert!(md.contains("| long-term test | 100 |"), "{md}");
    }
}
