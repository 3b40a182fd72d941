//! What the diagnostic runs of the report (the batch copies, the input gradients) share: their
//! settings, the series a run belongs to, and the order of their table rows.

use super::H4Config;
use crate::config::Config;

/// A diagnostic run of `c`: trained to the last key epoch and probed at every key epoch,
/// without the evaluations (they are about gradients only).
pub(super) fn to_key_epochs(cfg: &H4Config, mut c: Config) -> Config {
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
    c
}

/// The series of the diagnostic run `name` (`{prefix}{series}-seed{seed}`).
pub(super) fn series_of(name: &str, prefix: &str) -> String {
    name.trim_start_matches(prefix)
        .rsplit_once("-seed")
        .map_or(name, |(s, _)| s)
        .to_string()
}

/// Each (series, epoch) of `keys` once, in their first order (the rows go seed by seed).
pub(super) fn first_seen(keys: impl Iterator<Item = (String, usize)>) -> Vec<(String, usize)> {
    let mut out: Vec<(String, usize)> = Vec::new();
    for k in keys {
        if !out.contains(&k) {
            out.push(k);
        }
    }
    out
}
