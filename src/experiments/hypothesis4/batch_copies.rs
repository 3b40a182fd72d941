//! The paper's Figure 6 magnitudes explained: the reference code measured its message gradients
//! on batches of copies of one trial (docs/reference-code.md §5.1), and with batch normalisation
//! a batch of copies has zero variance, so the backward pass of the message's normalisation
//! divides by sqrt(1e-5) instead of the batch's spread (§9.3). These runs measure the same
//! weights both ways at the key epochs: our per-trial probe of ordinary batches and the
//! reference's batch copies, with and without batch normalisation.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::{H4Config, PaperPoint};
use crate::config::{Config, Routing};
use crate::experiments::runs::{PlannedRun, RunConfig};
use crate::probe::step1::{step1_magnitudes, MagnitudeStats, PAPER_DIRECTION};
use crate::report::{geometric_mean_std, sig, Table};
use crate::run::RunResult;

/// `batch_copies` of the settings: how many seeds (from `first_seed`) get the comparison runs
/// and how many copy episodes each key epoch plays (0 seeds = no such runs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchCopies {
    pub seeds: usize,
    pub episodes: usize,
}

impl BatchCopies {
    pub fn is_off(&self) -> bool {
        self.seeds == 0
    }
}

/// The prefix of the comparison runs' names.
pub(super) const PREFIX: &str = "copies-";

/// The comparison series: the paper's Figure 6 series (the DLG with the paper's routing, and
/// the long-term test), and the long-term test without batch normalisation, where the copies
/// should make no such difference.
const SERIES: [(&str, &str); 3] = [
    ("dlg-paper", "DLG, paper's routing"),
    ("waiting", "long-term test"),
    ("waiting-no-bn", "long-term test without batch norm"),
];

fn series_config(cfg: &H4Config, key: &str) -> Config {
    let mut c = match key {
        "dlg-paper" => {
            let mut d = cfg.dlg.clone();
            d.train.routing = Routing::Paper;
            d
        }
        _ => cfg.waiting.clone(),
    };
    if key == "waiting-no-bn" {
        c.model.batch_norm = false;
    }
    let last = cfg.key_epochs.iter().max().copied().unwrap_or(0);
    c.epochs = last.min(c.epochs).max(1);
    c.probe.checkpoints = cfg
        .key_epochs
        .iter()
        .copied()
        .filter(|&e| e <= c.epochs)
        .collect();
    c.probe.at_test_success = None;
    c.probe.message_every = 0;
    c.probe.final_trials = 0;
    c.probe.batch_copy_episodes = cfg.batch_copies.episodes;
    c
}

/// The comparison runs of the plan (none when off): up to the last key epoch, probed both ways
/// at every key epoch, without final evaluations (they are about gradients only).
pub(super) fn planned_runs(cfg: &H4Config) -> Vec<PlannedRun> {
    let mut runs = Vec::new();
    for (key, _) in SERIES {
        let seeds = cfg.batch_copies.seeds.min(cfg.seeds) as u64;
        for seed in (0..seeds).map(|i| cfg.first_seed + i) {
            let mut c = series_config(cfg, key);
            c.seed = seed;
            runs.push(PlannedRun {
                name: format!("{PREFIX}{key}-seed{seed}"),
                label: format!("copies {key} s{seed}"),
                config: RunConfig::Flat(c),
                needs: None,
            });
        }
    }
    runs
}

/// One comparison at one key epoch: the same weights probed with ordinary batches and with
/// batch copies (paper scope: agent 2's step-1 message as agent 1 receives it).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CopyRow {
    pub series: String,
    pub seed: u64,
    pub epoch: usize,
    pub ordinary_n: usize,
    pub ordinary_nonzero_frac: Option<f64>,
    pub ordinary_mean_abs_nonzero: Option<f64>,
    pub copies_n: usize,
    pub copies_nonzero_frac: Option<f64>,
    pub copies_mean_abs_nonzero: Option<f64>,
    /// copies / ordinary mean non-zero magnitude (None where either has no non-zero value).
    pub factor: Option<f64>,
}

/// The comparison rows of the runs named `name`, in plan order.
pub(super) fn rows(runs: &[(String, RunResult)]) -> Vec<CopyRow> {
    let mut out = Vec::new();
    for (name, r) in runs {
        let series = name
            .trim_start_matches(PREFIX)
            .rsplit_once("-seed")
            .map_or(name.as_str(), |(s, _)| s)
            .to_string();
        for &epoch in &r.config.probe.checkpoints {
            let of = |records| {
                MagnitudeStats::of(&step1_magnitudes(records, epoch, PAPER_DIRECTION, None))
            };
            let (o, c) = (of(&r.probe_records), of(&r.batch_copies));
            let mean = |s: Option<MagnitudeStats>| s.and_then(|s| s.mean_abs_nonzero);
            out.push(CopyRow {
                series: series.clone(),
                seed: r.config.seed,
                epoch,
                ordinary_n: o.map_or(0, |s| s.n),
                ordinary_nonzero_frac: o.map(|s| s.nonzero_frac),
                ordinary_mean_abs_nonzero: mean(o),
                copies_n: c.map_or(0, |s| s.n),
                copies_nonzero_frac: c.map(|s| s.nonzero_frac),
                copies_mean_abs_nonzero: mean(c),
                factor: mean(c).zip(mean(o)).map(|(c, o)| c / o),
            });
        }
    }
    out
}

/// `batch_copies.csv`.
pub(super) fn table(rows: &[CopyRow]) -> Table {
    let f = |g: &dyn Fn(&CopyRow) -> Option<f64>| rows.iter().map(g).collect::<Vec<_>>();
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("epoch", rows.iter().map(|r| r.epoch as u64).collect())
        .col_u64(
            "ordinary_n",
            rows.iter().map(|r| r.ordinary_n as u64).collect(),
        )
        .col_opt_f64("ordinary_nonzero_frac", f(&|r| r.ordinary_nonzero_frac))
        .col_opt_f64(
            "ordinary_mean_abs_nonzero",
            f(&|r| r.ordinary_mean_abs_nonzero),
        )
        .col_u64("copies_n", rows.iter().map(|r| r.copies_n as u64).collect())
        .col_opt_f64("copies_nonzero_frac", f(&|r| r.copies_nonzero_frac))
        .col_opt_f64("copies_mean_abs_nonzero", f(&|r| r.copies_mean_abs_nonzero))
        .col_opt_f64("factor", f(&|r| r.factor))
}

/// The paper's Figure 6 value of a series at `epoch` (None where it has none).
fn paper_value(paper: &[PaperPoint], series: &str, epoch: usize) -> Option<f64> {
    let p = paper.iter().find(|p| p.0 == epoch as f64)?;
    match series {
        "dlg-paper" => p.2,
        "waiting" => p.3,
        _ => None,
    }
}

const NONE: &str = "no non-zero gradient";

fn geo(values: &[Option<f64>], none: &str) -> String {
    let v: Vec<f64> = values.iter().flatten().copied().collect();
    match geometric_mean_std(&v) {
        Some((g, _)) => {
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, 0f64), |(a, b), &x| (a.min(x), b.max(x)));
            if v.len() > 1 {
                format!("{} ({}-{}, {} seeds)", sig(g), sig(lo), sig(hi), v.len())
            } else {
                format!("{} (1 seed)", sig(g))
            }
        }
        None => none.into(),
    }
}

/// The index.md section: per series and key epoch, the two probes' magnitudes across seeds
/// (geometric means of the per-seed means, with their range), the factor, and the paper's.
pub(super) fn section_md(rows: &[CopyRow], paper: &[PaperPoint], episodes: usize) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "## Figure 6 with the reference's batch copies\n\nThe same frozen weights probed two ways at each key epoch: our probe of ordinary training batches, and the reference code's diagnostic (docs/reference-code.md section 5.1: every trial of a batch a copy of trial 0, no DRU noise, trial 0's actions for all, trial 0 recorded; {episodes} episodes). With batch normalisation a batch of copies has no variance, and the normalisation of the received message divides the gradient by sqrt(1e-5) instead of the batch's spread (section 9.3). Mean non-zero |gradient| of agent 2's step-1 message at agent 1, geometric mean over seeds of the per-seed means (range):\n\n| series | epoch | ordinary batches | batch copies | factor | paper |\n|---|---|---|---|---|---|"
    );
    let mut keys: Vec<(String, usize)> = rows.iter().map(|r| (r.series.clone(), r.epoch)).collect();
    keys.dedup();
    for (series, epoch) in keys {
        let sel: Vec<&CopyRow> = rows
            .iter()
            .filter(|r| r.series == series && r.epoch == epoch)
            .collect();
        let label = SERIES
            .iter()
            .find(|(k, _)| *k == series)
            .map_or(series.as_str(), |(_, l)| l);
        let col =
            |g: &dyn Fn(&CopyRow) -> Option<f64>| sel.iter().map(|r| g(r)).collect::<Vec<_>>();
        let _ = writeln!(
            m,
            "| {label} | {epoch} | {} | {} | {} | {} |",
            geo(&col(&|r| r.ordinary_mean_abs_nonzero), NONE),
            geo(&col(&|r| r.copies_mean_abs_nonzero), NONE),
            geo(&col(&|r| r.factor), "-"),
            paper_value(paper, &series, epoch).map_or("-".into(), sig),
        );
    }
    let _ = writeln!(
        m,
        "\nData: [`batch_copies.csv`](batch_copies.csv) (also the non-zero shares).\n"
    );
    m
}
