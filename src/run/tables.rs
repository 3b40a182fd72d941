//! The CSV tables of a run directory (`epochs.csv`, `grad_steps.csv`, `probe_trials.csv`,
//! `checkpoints.csv`, `message_info.csv`, `messages.csv`, `input_gradients.csv`), also used by
//! the reports that print the same columns.

use super::RunResult;
use crate::probe::inputs::{InputGrads, Moments};
use crate::probe::messages::MessageEval;
use crate::probe::{EpisodeGrads, GradAccum, TrialRecord};
use crate::report::table::Table;

/// `message_info.csv`: one row per message evaluation.
pub fn message_info_table(evals: &[MessageEval]) -> Table {
    message_info_columns(Table::new(), evals)
}

/// The columns of [`message_info_table`] added to `t` (e.g. after a seed column).
pub fn message_info_columns(t: Table, evals: &[MessageEval]) -> Table {
    let e = evals;
    let per = |k: usize| e.iter().map(|x| x.mi_bits.get(k).copied()).collect();
    t.col_u64("epoch", e.iter().map(|x| x.epoch as u64).collect())
        .col_u64("trials", e.iter().map(|x| x.trials as u64).collect())
        .col_f64("success", e.iter().map(|x| x.success).collect())
        .col_opt_f64(
            "success_equal_levers",
            e.iter().map(|x| x.success_equal).collect(),
        )
        .col_opt_f64(
            "success_unequal_levers",
            e.iter().map(|x| x.success_unequal).collect(),
        )
        .col_opt_f64(
            "early_pull_rate",
            e.iter().map(|x| x.early_pull_rate).collect(),
        )
        .col_opt_f64("mi_bits_sender0", per(0))
        .col_opt_f64("mi_bits_sender1", per(1))
        .col_f64("mi_bits_mean", e.iter().map(|x| x.mi_mean()).collect())
        .col_f64(
            "mi_bias_bits",
            e.iter()
                .map(|x| x.mi_bias_bits.iter().sum::<f64>() / x.mi_bias_bits.len().max(1) as f64)
                .collect(),
        )
}

/// `messages.csv`: the (lever, message) counts of every evaluation, one row per non-empty cell.
pub fn messages_table(evals: &[MessageEval]) -> Table {
    messages_columns(Table::new(), evals)
}

/// The rows of [`messages_table`] as (epoch, sender, lever, message, trials).
pub fn message_count_rows(evals: &[MessageEval]) -> Vec<(u64, u64, u64, u64, u64)> {
    evals
        .iter()
        .flat_map(|e| {
            e.counts.iter().enumerate().flat_map(move |(sender, t)| {
                t.iter().map(move |(&(l, m), &k)| {
                    (e.epoch as u64, sender as u64, l as u64, m as u64, k)
                })
            })
        })
        .collect()
}

/// The columns of [`messages_table`] added to `t`.
pub fn messages_columns(t: Table, evals: &[MessageEval]) -> Table {
    let rows = message_count_rows(evals);
    t.col_u64("epoch", rows.iter().map(|x| x.0).collect())
        .col_u64("sender", rows.iter().map(|x| x.1).collect())
        .col_u64("sender_lever", rows.iter().map(|x| x.2).collect())
        .col_u64("message", rows.iter().map(|x| x.3).collect())
        .col_u64("trials", rows.iter().map(|x| x.4).collect())
}

/// `epochs.csv`: one row per epoch.
pub fn epochs_table(r: &RunResult) -> Table {
    let e = &r.epochs;
    let t = Table::new()
        .col_u64("epoch", e.iter().map(|x| x.stats.epoch as u64).collect())
        .col_f64(
            "train_success",
            e.iter().map(|x| x.stats.train_success).collect(),
        )
        .col_opt_f64("test_success", e.iter().map(|x| x.test_success).collect())
        .col_f64("td_loss", e.iter().map(|x| x.stats.td_loss).collect());
    let grads: Vec<&GradAccum> = e.iter().map(|x| &x.stats.grads.all).collect();
    grad_columns(t, "grad_", &grads, true)
}

/// The columns of one gradient statistic per row, named `prefix` + `count`, `nonzero_frac`,
/// (`full`: `above_eps_frac`), `mean_abs_nonzero`, (`full`: `std_abs_nonzero`).
pub(super) fn grad_columns(t: Table, prefix: &str, g: &[&GradAccum], full: bool) -> Table {
    let name = |c: &str| format!("{prefix}{c}");
    let t = t
        .col_u64(&name("count"), g.iter().map(|x| x.count).collect())
        .col_opt_f64(
            &name("nonzero_frac"),
            g.iter().map(|x| x.nonzero_frac()).collect(),
        );
    let t = if full {
        t.col_opt_f64(
            &name("above_eps_frac"),
            g.iter().map(|x| x.above_eps_frac()).collect(),
        )
    } else {
        t
    };
    let t = t.col_opt_f64(
        &name("mean_abs_nonzero"),
        g.iter().map(|x| x.mean_abs_nonzero()).collect(),
    );
    if full {
        t.col_opt_f64(
            &name("std_abs_nonzero"),
            g.iter().map(|x| x.std_abs_nonzero()).collect(),
        )
    } else {
        t
    }
}

/// `grad_steps.csv`: the epoch statistics split by the step at which the message was sent.
pub fn grad_steps_table(r: &RunResult) -> Table {
    // (epoch, send step, statistics) for every epoch and send step that delivered messages
    let rows: Vec<(u64, u64, &GradAccum)> = r
        .epochs
        .iter()
        .flat_map(|row| {
            row.stats
                .grads
                .by_send_step
                .iter()
                .map(move |(step, g)| (row.stats.epoch as u64, *step as u64, g))
        })
        .collect();
    let t = Table::new()
        .col_u64("epoch", rows.iter().map(|x| x.0).collect())
        .col_u64("send_step", rows.iter().map(|x| x.1).collect());
    let grads: Vec<&GradAccum> = rows.iter().map(|x| x.2).collect();
    grad_columns(t, "", &grads, true)
}

/// `probe_trials.csv`: one row per delivered message element at each checkpoint.
pub fn probe_table(records: &[TrialRecord]) -> Table {
    let r = records;
    Table::new()
        .col_u64("epoch", r.iter().map(|x| x.epoch as u64).collect())
        .col_u64("trial", r.iter().map(|x| x.trial as u64).collect())
        .col_u64("sender", r.iter().map(|x| x.sender as u64).collect())
        .col_u64("receiver", r.iter().map(|x| x.receiver as u64).collect())
        .col_u64("send_step", r.iter().map(|x| x.send_step as u64).collect())
        .col_u64("bit", r.iter().map(|x| x.bit as u64).collect())
        .col_f64("logit", r.iter().map(|x| x.logit as f64).collect())
        .col_f64("message", r.iter().map(|x| x.message as f64).collect())
        .col_f64("gradient", r.iter().map(|x| x.gradient as f64).collect())
        .col_u64(
            "sender_lever",
            r.iter().map(|x| x.sender_lever as u64).collect(),
        )
        .col_u64(
            "receiver_lever",
            r.iter().map(|x| x.receiver_lever as u64).collect(),
        )
        .col_u64("case", r.iter().map(|x| x.case as u64).collect())
}

/// `checkpoints.csv`: gradient statistics over each checkpoint's probe trials.
pub fn checkpoints_table(r: &RunResult) -> Table {
    checkpoint_stats_table(&r.probe_summaries)
}

/// The `checkpoints.csv` table of any trainer's (checkpoint epoch, probe statistics) pairs.
pub fn checkpoint_stats_table(p: &[(usize, EpisodeGrads)]) -> Table {
    Table::new()
        .col_u64("epoch", p.iter().map(|x| x.0 as u64).collect())
        .col_u64("grad_count", p.iter().map(|x| x.1.all.count).collect())
        .col_opt_f64(
            "grad_nonzero_frac",
            p.iter().map(|x| x.1.all.nonzero_frac()).collect(),
        )
        .col_opt_f64(
            "grad_above_eps_frac",
            p.iter().map(|x| x.1.all.above_eps_frac()).collect(),
        )
        .col_opt_f64(
            "grad_mean_abs_nonzero",
            p.iter().map(|x| x.1.all.mean_abs_nonzero()).collect(),
        )
        .col_opt_f64(
            "grad_std_abs_nonzero",
            p.iter().map(|x| x.1.all.std_abs_nonzero()).collect(),
        )
}

/// [`INPUT_GRADIENTS`]: one row per checkpoint, step and input (`embedded`: the summed input
/// that the state components, agent id and previous action share; `message`: the received
/// message), with the mean absolute and root-mean-square element, zeros included.
pub fn input_gradients_table(p: &[(usize, InputGrads)]) -> Table {
    let mut rows: Vec<(usize, usize, &str, &Moments)> = Vec::new();
    for (epoch, g) in p {
        for (s, st) in g.steps.iter().enumerate() {
            rows.push((*epoch, s + 1, "embedded", &st.embedded));
            rows.push((*epoch, s + 1, "message", &st.message));
        }
    }
    Table::new()
        .col_u64("epoch", rows.iter().map(|r| r.0 as u64).collect())
        .col_u64("step", rows.iter().map(|r| r.1 as u64).collect())
        .col_str("input", rows.iter().map(|r| r.2.to_string()).collect())
        .col_u64("count", rows.iter().map(|r| r.3.count).collect())
        .col_opt_f64("mean_abs", rows.iter().map(|r| r.3.mean_abs()).collect())
        .col_opt_f64("rms", rows.iter().map(|r| r.3.rms()).collect())
}
