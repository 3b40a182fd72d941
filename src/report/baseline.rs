//! Regression baselines: every report's `summary.json` carries, beside its `headline`, a
//! `headline_spread` ([`HeadlineSpread`]) with what a baseline needs of each chosen headline
//! statistic (mean over seeds, seed std, number of seeds, kind), and [`baseline_json`] turns
//! it into a baseline file (`fixtures/regression/*.json`, read by `dlg-analyze check`) with
//! one tolerance rule ([`Statistic::tolerance`]) for every report.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::stats::{mean, std, MeanStd};
use crate::error::{Error, Result};

/// What a statistic measures, which sets the smallest tolerance it gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A share or rate in [0, 1] (success rates, fractions of gradients, gate means).
    Share,
    /// Mutual information in bits.
    Bits,
    /// A magnitude whose scale varies over orders (gradients, norms, TD errors, lags).
    Magnitude,
    /// A count or an epoch.
    Count,
    /// A value computed exactly, the same in every seed (a floor, an oracle).
    Exact,
}

impl Kind {
    /// The smallest tolerance of a statistic of this kind with value `value`: it absorbs
    /// float rounding between platforms where the seeds happen to agree.
    pub fn minimum(self, value: f64) -> f64 {
        match self {
            Kind::Share | Kind::Bits => 0.05,
            Kind::Magnitude => 0.25 * value.abs(),
            Kind::Count => (0.25 * value.abs()).max(1.0),
            Kind::Exact => 1e-9,
        }
    }
}

/// The rule of [`Statistic::tolerance`], as every baseline file's `about` states it.
pub const TOLERANCE_RULE: &str = "abs_tol = max(4 x seed_std / sqrt(seeds), minimum by kind): four standard errors of the mean over the seeds, so that another draw of seeds from the same distribution stays inside with high probability; the minimum absorbs float rounding between platforms. Minimum: share (success rates, fractions in [0, 1]) 0.05; bits (mutual information) 0.05; magnitude (gradients, norms, TD errors, lags) 25 % of |value|; count (epochs, numbers of seeds) 25 % of |value| and at least 1; exact (analytic values, the same in every seed) 1e-9.";

/// One headline statistic with its spread over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Statistic {
    /// Mean over the seeds (or the exact value).
    pub value: f64,
    /// Sample standard deviation over the seeds (0 for one seed).
    pub seed_std: f64,
    /// How many seeds (or runs) the mean is over.
    pub seeds: usize,
    pub kind: Kind,
}

impl Statistic {
    /// Mean and sample std of `values` (one per seed); None when there are none.
    pub fn of(values: &[f64], kind: Kind) -> Option<Self> {
        (!values.is_empty()).then(|| Self {
            value: mean(values),
            seed_std: std(values),
            seeds: values.len(),
            kind,
        })
    }

    /// From a [`MeanStd`] over seeds.
    pub fn from_mean_std(m: MeanStd, kind: Kind) -> Self {
        Self {
            value: m.mean,
            seed_std: m.std,
            seeds: m.n,
            kind,
        }
    }

    /// An exactly computed value.
    pub fn exact(value: f64) -> Self {
        Self {
            value,
            seed_std: 0.0,
            seeds: 1,
            kind: Kind::Exact,
        }
    }

    /// The baseline tolerance: see [`TOLERANCE_RULE`].
    pub fn tolerance(&self) -> f64 {
        let spread = if self.seeds > 0 {
            4.0 * self.seed_std / (self.seeds as f64).sqrt()
        } else {
            0.0
        };
        spread.max(self.kind.minimum(self.value))
    }
}

/// `summary.json`'s `headline_spread`: the statistics a report puts into its baseline.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HeadlineSpread {
    /// The command that made the output, as typed after `dlg-analyze` (`hypothesis4 --quick`).
    pub command: String,
    pub seeds: Vec<u64>,
    pub statistics: BTreeMap<String, Statistic>,
}

impl HeadlineSpread {
    /// An empty spread of `command` (`report` plus ` --quick` for a quick report).
    pub fn new(report: &str, quick: bool, seeds: &[u64]) -> Self {
        Self {
            command: format!("{report}{}", if quick { " --quick" } else { "" }),
            seeds: seeds.to_vec(),
            statistics: BTreeMap::new(),
        }
    }

    /// Add `name` (nothing for None, or a value that is not finite).
    pub fn put(&mut self, name: impl Into<String>, s: Option<Statistic>) {
        if let Some(s) = s.filter(|s| s.value.is_finite() && s.seed_std.is_finite()) {
            self.statistics.insert(name.into(), s);
        }
    }

    /// Read the `headline_spread` of a `summary.json` value; `origin` names the file in errors.
    pub fn from_summary(summary: &serde_json::Value, origin: &str) -> Result<Self> {
        let spread = summary.get("headline_spread").ok_or_else(|| {
            Error::config(
                origin,
                "has no `headline_spread` (the per-statistic mean, seed std, seeds and kind a baseline is made of); it was written by an older dlg-analyze: make the report again",
            )
        })?;
        serde_json::from_value(spread.clone()).map_err(|e| {
            Error::config(
                format!("{origin}: headline_spread"),
                format!("must be {{command, seeds, statistics: name -> {{value, seed_std, seeds, kind}}}}: {e}"),
            )
        })
    }
}

/// The baseline file of `spread`: every statistic with its value, tolerance (the one rule)
/// and what the tolerance was derived from.
pub fn baseline_json(spread: &HeadlineSpread) -> String {
    let stats: BTreeMap<&String, serde_json::Value> = spread
        .statistics
        .iter()
        .map(|(k, s)| {
            (
                k,
                serde_json::json!({
                    "value": s.value,
                    "abs_tol": s.tolerance(),
                    "seed_std": s.seed_std,
                    "seeds": s.seeds,
                    "kind": s.kind,
                }),
            )
        })
        .collect();
    let doc = serde_json::json!({
        "about": format!(
            "Statistics of `dlg-analyze {}` ({} seeds; value = mean over the seeds) with tolerances. Tolerance rule: {TOLERANCE_RULE} Check with: dlg-analyze check FILE DIR...; regenerate (explicitly) with: dlg-analyze check --write-baseline FILE --force DIR... (DIR: the command's output directory, or its run directories for `train`; a report's --write-baseline FILE does the same).",
            spread.command,
            spread.seeds.len()
        ),
        "command": spread.command,
        "seeds": spread.seeds,
        "statistics": stats,
    });
    serde_json::to_string_pretty(&doc).expect("baseline serialises") + "\n"
}
