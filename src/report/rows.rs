//! The points of a figure over seeds as CSV rows: for shares the mean and std over runs, for
//! magnitudes (log axes) the geometric mean and geometric std (a factor).

use crate::report::stats::{geometric_mean_std, mean_std};
use crate::report::Table;

/// One point of a figure's CSV: for fractions the mean and std over seeds, for magnitudes the
/// geometric mean and geometric std (a factor) over seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct FigRow {
    pub series: String,
    pub source: String,
    pub epoch: f64,
    pub centre: Option<f64>,
    pub spread: Option<f64>,
    pub n: usize,
}

/// Centre, spread and count of the values that exist: mean ± std, or for magnitudes the
/// geometric mean ×/÷ geometric std of the positive ones.
pub fn centre_spread(vals: &[Option<f64>], magnitude: bool) -> (Option<f64>, Option<f64>, usize) {
    if magnitude {
        let v: Vec<f64> = vals.iter().flatten().copied().collect();
        match geometric_mean_std(&v) {
            Some((g, s)) => (Some(g), Some(s), v.iter().filter(|x| **x > 0.0).count()),
            None => (None, None, 0),
        }
    } else {
        let ms = mean_std(vals);
        (ms.map(|m| m.mean), ms.map(|m| m.std), ms.map_or(0, |m| m.n))
    }
}

/// The rows as a table: series, source, epoch, mean and std (`geo_mean`, `geo_std` for
/// magnitudes), n.
pub fn fig_table(rows: &[FigRow], magnitude: bool) -> Table {
    let (c, sp) = if magnitude {
        ("geo_mean", "geo_std")
    } else {
        ("mean", "std")
    };
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("source", rows.iter().map(|r| r.source.clone()).collect())
        .col_f64("epoch", rows.iter().map(|r| r.epoch).collect())
        .col_opt_f64(c, rows.iter().map(|r| r.centre).collect())
        .col_opt_f64(sp, rows.iter().map(|r| r.spread).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
}
