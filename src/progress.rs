//! The progress bar of a training run, shared by `train` and the report commands (a layer
//! below both [`crate::cli`] and [`crate::experiments`]).

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar over `len` epochs, hidden when quiet.
pub fn progress_bar(len: u64, quiet: bool, label: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>14} [{bar:30}] {pos}/{len} epochs {elapsed_precise} eta {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}
