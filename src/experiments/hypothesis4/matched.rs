//! Gradient magnitudes at matched success: each series at its own Figure-4 epoch (its first
//! greedy test at the Figure-4 success level), so that a DLG that learns later is not compared
//! with a long-term test that has already converged. The magnitudes are those of the training
//! batches' step-1 messages (both directions, every bit; `grad_steps.csv`), averaged over the
//! report's window of epochs up to that epoch: every epoch has them, so no extra probe is
//! needed.

use std::collections::BTreeMap;

use super::verdict::TestResult;
use super::{H4Runs, SeriesId};
use crate::report::stats::welch_t_test;
use crate::report::{bootstrap_log_ratio, sig};
use crate::run::EpochRow;

/// One seed at its first test at the level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtLevel {
    pub seed: u64,
    pub epoch: usize,
    /// Mean non-zero |gradient| of the step-1 messages over the window up to `epoch`.
    pub mean_abs_nonzero: f64,
}

/// The two series at matched success.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchedSuccess {
    pub level: f64,
    pub window: usize,
    /// The long-term test series compared with (the DLG's cell).
    pub reference: SeriesId,
    pub cell: String,
    pub dlg: Vec<AtLevel>,
    pub dlg_runs: usize,
    pub long_term: Vec<AtLevel>,
    pub long_term_runs: usize,
}

/// A run at its first test with success >= `level` (None: never reached, or no step-1
/// gradient in the window).
fn at_level(rows: &[EpochRow], seed: u64, level: f64, window: usize) -> Option<AtLevel> {
    let i = rows
        .iter()
        .position(|e| e.test_success.is_some_and(|s| s >= level))?;
    let from = (i + 1).saturating_sub(window.max(1));
    let m: Vec<f64> = rows[from..=i]
        .iter()
        .filter_map(|e| e.stats.grads.by_send_step.get(&1)?.mean_abs_nonzero())
        .collect();
    (!m.is_empty()).then(|| AtLevel {
        seed,
        epoch: rows[i].stats.epoch,
        mean_abs_nonzero: m.iter().sum::<f64>() / m.len() as f64,
    })
}

/// The correct-routing DLG and `reference` at matched success (None when either is missing).
pub(super) fn matched_success(
    h: &H4Runs,
    reference: SeriesId,
    cell: String,
) -> Option<MatchedSuccess> {
    let (level, window) = (h.cfg.fig4_success, h.cfg.window);
    let of = |id: SeriesId| -> Option<(Vec<AtLevel>, usize)> {
        let runs = h.runs.get(&id)?;
        Some((
            runs.iter()
                .filter_map(|r| at_level(&r.epochs, r.config.seed, level, window))
                .collect(),
            runs.len(),
        ))
    };
    let (dlg, dlg_runs) = of(SeriesId::DlgCorrect)?;
    let (long_term, long_term_runs) = of(reference)?;
    Some(MatchedSuccess {
        level,
        window,
        reference,
        cell,
        dlg,
        dlg_runs,
        long_term,
        long_term_runs,
    })
}

fn epochs(v: &[AtLevel]) -> String {
    let (lo, hi) = v.iter().fold((usize::MAX, 0), |(a, b), x| {
        (a.min(x.epoch), b.max(x.epoch))
    });
    if v.is_empty() {
        "none".into()
    } else if lo == hi {
        format!("epoch {lo}")
    } else {
        format!("epochs {lo}-{hi}")
    }
}

/// The verdict's paragraph, and the test it rests on.
pub(super) fn paragraph(m: &MatchedSuccess, tests: &mut BTreeMap<String, TestResult>) -> String {
    let head = format!(
        "At matched success (each series at its own first greedy test with success >= {}, the Figure-4 level; the training batches' step-1 message gradients, both directions, averaged over the {} epochs up to it): the DLG (correct routing) reaches the level in {} of {} seeds ({}), the long-term test with the {} cell in {} of {} ({}).",
        sig(m.level),
        m.window,
        m.dlg.len(),
        m.dlg_runs,
        epochs(&m.dlg),
        m.cell,
        m.long_term.len(),
        m.long_term_runs,
        epochs(&m.long_term),
    );
    let logs = |v: &[AtLevel]| -> Vec<f64> {
        v.iter()
            .map(|x| x.mean_abs_nonzero)
            .filter(|&x| x > 0.0)
            .map(f64::log10)
            .collect()
    };
    let (d, w) = (logs(&m.dlg), logs(&m.long_term));
    if d.len() < 2 || w.len() < 2 {
        return format!("{head} Too few seeds reach the level in one of them for a comparison at matched success.");
    }
    let t = welch_t_test(&d, &w);
    if let Some(t) = t {
        tests.insert(
            format!(
                "log10 step-1 mean_abs_nonzero at the Figure-4 epoch: dlg-correct vs {}",
                m.reference.key()
            ),
            t.into(),
        );
    }
    let Some((r, ci)) = bootstrap_log_ratio(&d, &w) else {
        return format!("{head} The magnitudes cannot be compared.");
    };
    let (how, x, lo, hi) = if r < 1.0 {
        ("smaller", 1.0 / r, 1.0 / ci.hi, 1.0 / ci.lo)
    } else {
        ("larger", r, ci.lo, ci.hi)
    };
    let test = t.map_or("not computable".into(), |t| {
        format!(
            "t = {:.2}, df = {:.1}, p = {}",
            t.t,
            t.df,
            sig(t.p_two_sided)
        )
    });
    let judgement = if t.is_some_and(|t| t.p_two_sided < 0.05) {
        format!("at equal success the DLG's message gradients are {how} than the long-term test's")
    } else {
        "at equal success the magnitudes do not differ significantly at the 5 % level, and the interval bounds the difference these seeds can exclude".to_string()
    };
    format!(
        "{head} There the DLG's gradients are {}x {how} (ratio of the across-seed geometric means; 95 % bootstrap interval over seeds {}-{}x {how}; Welch t-test on log10: {test}): {judgement}.",
        sig(x),
        sig(lo),
        sig(hi),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeds(mags: &[f64], epoch: usize) -> Vec<AtLevel> {
        mags.iter()
            .enumerate()
            .map(|(i, &m)| AtLevel {
                seed: i as u64 + 1,
                epoch: epoch + 10 * i,
                mean_abs_nonzero: m,
            })
            .collect()
    }

    fn matched(dlg: Vec<AtLevel>, long_term: Vec<AtLevel>) -> MatchedSuccess {
        MatchedSuccess {
            level: 0.8,
            window: 10,
            reference: SeriesId::WaitingMatched,
            cell: "GRU".into(),
            dlg_runs: 3,
            long_term_runs: 3,
            dlg,
            long_term,
        }
    }

    fn row(epoch: usize, test: Option<f64>, grad: f32) -> EpochRow {
        let mut grads = crate::probe::EpisodeGrads::default();
        grads.by_send_step.entry(1).or_default().add(grad, 1e-8);
        EpochRow {
            stats: crate::learn::EpochStats {
                epoch,
                train_success: 0.0,
                td_loss: 0.0,
                grads,
                steps: 8,
            },
            test_success: test,
        }
    }

    #[test]
    fn the_level_is_the_first_test_reaching_it_averaged_over_the_window() {
        let rows: Vec<EpochRow> = (1..=30)
            .map(|e| {
                let test = (e % 10 == 0).then_some(e as f64 / 30.0);
                row(e, test, e as f32)
            })
            .collect();
        // Tests: 0.33 at 10, 0.67 at 20, 1.0 at 30; 0.6 is first reached at epoch 20.
        let a = at_level(&rows, 7, 0.6, 4).unwrap();
        assert_eq!((a.seed, a.epoch), (7, 20));
        assert!((a.mean_abs_nonzero - 18.5).abs() < 1e-9, "{a:?}"); // epochs 17-20
        assert!(at_level(&rows, 7, 1.01, 4).is_none());
        let a = at_level(&rows, 7, 0.3, 50).unwrap();
        assert!((a.mean_abs_nonzero - 5.5).abs() < 1e-9, "{a:?}"); // epochs 1-10
    }

    #[test]
    fn matched_success_says_smaller_larger_or_no_difference() {
        let w = seeds(&[0.1, 0.12, 0.09], 200);
        let mut tests = BTreeMap::new();
        let t = paragraph(
            &matched(seeds(&[1e-3, 2e-3, 1.5e-3], 700), w.clone()),
            &mut tests,
        );
        assert!(t.contains("x smaller"), "{t}");
        assert!(t.contains("the DLG's message gradients are smaller"), "{t}");
        assert!(t.contains("epochs 700-720"), "{t}");
        assert_eq!(tests.len(), 1);
        let t = paragraph(
            &matched(seeds(&[1.0, 1.3, 0.9], 700), w.clone()),
            &mut tests,
        );
        assert!(t.contains("are larger"), "{t}");
        let t = paragraph(
            &matched(seeds(&[0.1, 0.115, 0.095], 700), w.clone()),
            &mut tests,
        );
        assert!(t.contains("do not differ significantly"), "{t}");
        let t = paragraph(&matched(seeds(&[1e-3], 700), w), &mut tests);
        assert!(t.contains("in 1 of 3 seeds"), "{t}");
        assert!(t.contains("Too few seeds"), "{t}");
    }
}
