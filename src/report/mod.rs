//! The reporting layer: figures (PNG), tables (CSV), the statistics behind them, and atomic
//! output so that a report directory is either complete or untouched.

pub mod atomic;

/// "1 seed", "2 seeds": `n` and the noun in its number.
pub fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}
pub mod baseline;
pub mod figure;
pub mod rows;
pub mod stats;
pub mod table;
pub mod tensorboard;

pub use atomic::{write_file, write_json, write_toml, Output, StagedDir};
pub use figure::bars::{stacked_bars, Bar};
pub use figure::{
    line_figure, line_figure_grid, line_figure_size, line_grid_size, palette, scatter_figure,
    scatter_figure_size, Band, LinePanel, ScatterGroup, ScatterPanel, Series, SeriesStyle,
    LINE_PANEL_SIZE, SCATTER_PANEL_SIZE, TITLE_HEIGHT,
};
pub use stats::{
    bootstrap_log_ratio, clopper_pearson, fisher_exact, fmt_mean_std, geometric_mean_std, mean,
    mean_std, mean_std_by_index, quantile, std, t_quantile_975, welch_t_test, wilson_interval,
    Ellipse, Interval, MeanStd, TTest,
};
pub use table::{column_f64, read_csv, Table};

/// A number with 3 significant digits, as the report pages print them (scientific notation
/// outside 0.001..10000).
pub fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().log10().floor() as i32;
    if (-3..4).contains(&mag) {
        format!("{:.*}", (2 - mag).max(0) as usize, v)
    } else {
        format!("{v:.2e}")
    }
}
