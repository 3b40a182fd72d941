//! Where the message gradient is lost: runs that record, at the key epochs, the gradient at
//! every input of every step (`probe.input_gradients`, `probe::inputs`). The state components,
//! agent id and previous action are embedded and summed, so they share the gradient at the
//! summed input; the received message reaches that sum through its own path (sigmoid, batch
//! norm, linear, ReLU). A message gradient that is small because the TD errors' gradient
//! fades on its way back through the recurrence is small at the summed input of its step too;
//! one lost in the message's path is small at the message only.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::diagnostic::{first_seen, series_of, to_key_epochs};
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
        let series = series_of(name, PREFIX);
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

/// The factors at one key epoch: long-term test / DLG at the first message step, of the message
/// gradient (`total`), of the summed input's (`input`), and of what the message's path passes
/// (`path` = total / input).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Factors {
    epoch: usize,
    step: usize,
    total: f64,
    input: f64,
    path: f64,
}

fn factors(rows: &[InputRow], epoch: usize) -> Option<Factors> {
    let at = |series: &'static str| {
        let s = first_message_step(rows, series, epoch)?;
        let input = geo(rows, (series, epoch, s), |r| r.embedded_mean_abs)?.0;
        let message = geo(rows, (series, epoch, s), |r| r.message_mean_abs)?.0;
        Some((s, input, message))
    };
    let (step, di, dm) = at("dlg-correct")?;
    let (_, wi, wm) = at("waiting")?;
    let (total, input) = (wm / dm, wi / di);
    Some(Factors {
        epoch,
        step,
        total,
        input,
        path: total / input,
    })
}

/// The verdict's sentence: at each key epoch, how much smaller the DLG's message gradient is
/// than the long-term test's at the first message step, split into the part already at the
/// summed input of that step (the way back from the TD errors through the recurrence) and the
/// part of the message's own path; and which part is the larger.
pub(super) fn verdict(rows: &[InputRow]) -> Option<String> {
    let mut epochs: Vec<usize> = rows.iter().map(|r| r.epoch).collect();
    epochs.sort_unstable();
    epochs.dedup();
    let fs: Vec<Factors> = epochs.iter().filter_map(|&e| factors(rows, e)).collect();
    if fs.is_empty() {
        return (!rows.is_empty()).then(|| "Where the message gradient is lost: at no key epoch do both the DLG and the long-term test have non-zero gradients at a message and at the summed input of its step, so it cannot be said.".to_string());
    }
    let parts: Vec<String> = fs
        .iter()
        .map(|f| {
            format!(
                "at epoch {} the DLG's messages (step {}) get {}x less than the long-term test's, {}x already at the summed input of that step and {}x in the message's own path",
                f.epoch,
                f.step,
                sig(f.total),
                sig(f.input),
                sig(f.path)
            )
        })
        .collect();
    let judgement = if fs.iter().all(|f| f.input >= f.path) {
        "At every key epoch the larger part is lost on the way back from the TD errors to the step the message arrives at, through the recurrence, not in the channel."
    } else if fs.iter().all(|f| f.path > f.input) {
        "At every key epoch the larger part is lost in the message's path (sigmoid, batch norm, linear map), not on the way back to its step."
    } else {
        "Which part is the larger changes with the epoch."
    };
    Some(format!(
        "Where the message gradient is lost (correct routing; geometric means over seeds of the mean |gradient|): {}. {judgement}",
        parts.join("; ")
    ))
}

/// The index.md section: per series and key epoch, the gradient at the summed input of step 1,
/// of the first message step and of the last step, and the message's.
pub(super) fn section_md(rows: &[InputRow]) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "## The gradient at every input\n\nThe same kind of probe as the message gradient's (frozen weights, training-mode batches, the TD loss), with the gradient at every input of every step recorded too. The state components, agent id and previous action are embedded and summed, so they share the gradient at the summed input; the message reaches that sum through its own path (sigmoid, batch norm, linear, ReLU). Mean |element| (zeros included), geometric mean over seeds (range); \"path\" = message / summed input at the first message step:\n\n| series | epoch | input, step 1 | input, first message step | message there | path | input, last step |\n|---|---|---|---|---|---|---|"
    );
    for (series, epoch) in first_seen(rows.iter().map(|r| (r.series.clone(), r.epoch))) {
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
    fn the_loss_is_split_into_the_input_and_the_path() {
        // (Powers of 2, so that the ratios are exact.) 128x less at the DLG's messages: 128x
        // at the summed input, 1x in the path.
        let (recurrence, channel) = ((1.0 / 1024.0, 1.0 / 8192.0), (1.0 / 8.0, 1.0 / 64.0));
        let t = verdict(&games(recurrence, channel)).unwrap();
        assert!(
            t.contains("get 128x less than the long-term test's, 128x already at the summed input of that step and 1.0"),
            "{t}"
        );
        assert!(t.contains("not in the channel"), "{t}");
        // The same input gradient, a path passing 32x less: the channel.
        let (same_input, small_path) = ((1.0 / 128.0, 1.0 / 65536.0), (1.0 / 128.0, 1.0 / 2048.0));
        let t = verdict(&games(same_input, small_path)).unwrap();
        assert!(t.contains("get 32.0x less") && t.contains(", 1.0"), "{t}");
        assert!(t.contains("32.0x in the message's own path"), "{t}");
        assert!(
            t.contains("larger part is lost in the message's path"),
            "{t}"
        );
        // The two epochs disagree.
        let mut rows = games(recurrence, channel);
        for mut r in games(same_input, small_path) {
            r.epoch = 1000;
            rows.push(r);
        }
        let t = verdict(&rows).unwrap();
        assert!(
            t.contains("at epoch 100 ") && t.contains("at epoch 1000 "),
            "{t}"
        );
        assert!(t.contains("changes with the epoch"), "{t}");
        // No message gradient at all in the DLG: nothing to split.
        let t = verdict(&games((1e-2, 0.0), (2e-2, 2e-3))).unwrap();
        assert!(t.contains("cannot be said"), "{t}");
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
