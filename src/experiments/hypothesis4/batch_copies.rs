//! The paper's Figure 6 magnitudes explained: the reference code measured its message gradients
//! on batches of copies of one trial (docs/reference-code.md §5.1), and with batch normalisation
//! a batch of copies has zero variance, so the backward pass of the message's normalisation
//! divides by sqrt(1e-5) instead of the batch's spread (§9.3). These runs measure the same
//! weights both ways at the key epochs: our per-trial probe of ordinary batches and the
//! reference's batch copies, with and without batch normalisation.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::diagnostic::{first_seen, series_of, to_key_epochs};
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
    c.probe.batch_copy_episodes = cfg.batch_copies.episodes;
    to_key_epochs(cfg, c)
}

/// The comparison runs of the plan (none when off), each [`to_key_epochs`].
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
        let series = series_of(name, PREFIX);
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

/// Geometric mean over seeds of a positive statistic of the rows of `series` at `epoch`.
fn geo_of(
    rows: &[CopyRow],
    series: &str,
    epoch: usize,
    f: fn(&CopyRow) -> Option<f64>,
) -> Option<f64> {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.series == series && r.epoch == epoch)
        .filter_map(f)
        .collect();
    geometric_mean_std(&v).map(|g| g.0)
}

/// The verdict's sentence on Figure 6's scale, at the first key epoch: whether the batch
/// copies, through batch normalisation, turn our per-trial magnitudes into the paper's.
pub(super) fn verdict(rows: &[CopyRow], paper: &[PaperPoint]) -> Option<String> {
    let e = rows.iter().map(|r| r.epoch).min()?;
    let factor = |s| geo_of(rows, s, e, |r| r.factor);
    let (bn, no_bn) = (factor("waiting")?, factor("waiting-no-bn")?);
    let copies = geo_of(rows, "waiting", e, |r| r.copies_mean_abs_nonzero)?;
    let ours = geo_of(rows, "waiting", e, |r| r.ordinary_mean_abs_nonzero)?;
    let p = paper_value(paper, "waiting", e).map_or("n/a".into(), sig);
    let head = format!(
        "Figure 6's scale: at epoch {e} the long-term test's mean non-zero message gradient is {} with our per-trial probe and {} with the reference's batch copies of the same weights (paper {p}; geometric means over seeds): a factor {}, against {} without batch normalisation.",
        sig(ours),
        sig(copies),
        sig(bn),
        sig(no_bn)
    );
    let judgement = if bn >= 10.0 && no_bn < 3.0 {
        " So the paper's magnitudes are those of its diagnostic: a batch of copies has no variance, and batch normalisation's backward pass divides by sqrt(1e-5) instead of the batch's spread (docs/reference-code.md section 9.3)."
    } else {
        " So the batch copies do not account for the difference in scale."
    };
    let dlg = match geo_of(rows, "dlg-paper", e, |r| r.copies_mean_abs_nonzero) {
        None => format!(" The DLG with the paper's routing has no non-zero step-1 gradient at epoch {e} with batch copies either (its agents walk from the first epochs, Figure 5), so its point cannot be compared."),
        Some(c) => format!(
            " The DLG with the paper's routing: {} with batch copies (paper {}).",
            sig(c),
            paper_value(paper, "dlg-paper", e).map_or("n/a".into(), sig)
        ),
    };
    Some(format!("{head}{judgement}{dlg}"))
}

/// The index.md section: per series and key epoch, the two probes' magnitudes across seeds
/// (geometric means of the per-seed means, with their range), the factor, and the paper's.
pub(super) fn section_md(rows: &[CopyRow], paper: &[PaperPoint], episodes: usize) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "## Figure 6 with the reference's batch copies\n\nThe same frozen weights probed two ways at each key epoch: our probe of ordinary training batches, and the reference code's diagnostic (docs/reference-code.md section 5.1: every trial of a batch a copy of trial 0, no DRU noise, trial 0's actions for all, trial 0 recorded; {episodes} episodes). With batch normalisation a batch of copies has no variance, and the normalisation of the received message divides the gradient by sqrt(1e-5) instead of the batch's spread (section 9.3). Mean non-zero |gradient| of agent 2's step-1 message at agent 1, geometric mean over seeds of the per-seed means (range):\n\n| series | epoch | ordinary batches | batch copies | factor | paper |\n|---|---|---|---|---|---|"
    );
    for (series, epoch) in first_seen(rows.iter().map(|r| (r.series.clone(), r.epoch))) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(series: &str, seed: u64, ordinary: Option<f64>, copies: Option<f64>) -> CopyRow {
        CopyRow {
            series: series.into(),
            seed,
            epoch: 100,
            ordinary_n: 3000,
            ordinary_nonzero_frac: Some(1.0),
            ordinary_mean_abs_nonzero: ordinary,
            copies_n: 1000,
            copies_nonzero_frac: Some(1.0),
            copies_mean_abs_nonzero: copies,
            factor: copies.zip(ordinary).map(|(c, o)| c / o),
        }
    }

    fn paper() -> Vec<PaperPoint> {
        vec![(100.0, Some(0.261), Some(0.0044), Some(0.24))]
    }

    #[test]
    fn the_scale_is_the_diagnostics_only_when_batch_norm_makes_the_factor() {
        let rows = vec![
            row("waiting", 1, Some(1e-4), Some(0.1)),
            row("waiting", 2, Some(4e-4), Some(0.1)),
            row("waiting-no-bn", 1, Some(1e-4), Some(2e-4)),
            row("dlg-paper", 1, None, None),
        ];
        let t = verdict(&rows, &paper()).unwrap();
        assert!(t.contains("a factor 500, against 2.00 without"), "{t}");
        assert!(
            t.contains("the paper's magnitudes are those of its diagnostic"),
            "{t}"
        );
        assert!(t.contains("cannot be compared"), "{t}");
        // The same factor without batch norm: the copies themselves, not batch norm.
        let rows = vec![
            row("waiting", 1, Some(1e-4), Some(0.1)),
            row("waiting-no-bn", 1, Some(1e-4), Some(0.1)),
            row("dlg-paper", 1, Some(1e-5), Some(1e-3)),
        ];
        let t = verdict(&rows, &paper()).unwrap();
        assert!(t.contains("do not account"), "{t}");
        assert!(
            t.contains("0.00100 with batch copies (paper 0.00440)"),
            "{t}"
        );
        assert!(verdict(&[], &paper()).is_none());
    }

    #[test]
    fn the_section_has_one_row_per_series_and_epoch_over_the_seeds() {
        let mut rows = Vec::new();
        for seed in 1..=3 {
            for epoch in [100, 1000] {
                rows.push(CopyRow {
                    epoch,
                    ..row("waiting", seed, Some(1e-4), Some(0.1))
                });
            }
        }
        let md = section_md(&rows, &paper(), 1000);
        assert_eq!(md.matches("| long-term test | 100 |").count(), 1, "{md}");
        assert_eq!(md.matches("| long-term test | 1000 |").count(), 1, "{md}");
        assert!(md.contains("3 seeds"), "{md}");
    }
}
