//! The step-1 messages of a checkpoint probe, the scope of the paper's Figures 4-6: their
//! gradient magnitudes (Figures 5 and 6: agent 2's message as agent 1 receives it, per trial)
//! and their logits with the gradient on them (Figure 4, grouped by the sender's lever and the
//! trial's outcome, docs/reference-code.md §5.1).

use std::collections::BTreeMap;

use crate::probe::TrialRecord;
use crate::report::{mean, ScatterGroup, ScatterPanel, Table};

/// The (sender, receiver) of the paper's Figures 5 and 6: agent 2's message as agent 1
/// receives it (agents numbered from 0).
pub const PAPER_DIRECTION: (usize, usize) = (1, 0);

/// |gradient| of the step-1 messages at `epoch` in direction `(sender, receiver)`, per bit
/// (`bit` None: all bits).
pub fn step1_magnitudes(
    records: &[TrialRecord],
    epoch: usize,
    dir: (usize, usize),
    bit: Option<usize>,
) -> Vec<f64> {
    records
        .iter()
        .filter(|x| {
            x.epoch == epoch
                && x.send_step == 1
                && (x.sender, x.receiver) == dir
                && bit.is_none_or(|b| x.bit == b)
        })
        .map(|x| (x.gradient as f64).abs())
        .collect()
}

/// Shares and mean magnitude of a set of |gradient| values (None for an empty set).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnitudeStats {
    pub n: usize,
    pub nonzero_frac: f64,
    /// Mean over the non-zero values (None if all are zero).
    pub mean_abs_nonzero: Option<f64>,
}

impl MagnitudeStats {
    pub fn of(g: &[f64]) -> Option<Self> {
        if g.is_empty() {
            return None;
        }
        let nz: Vec<f64> = g.iter().copied().filter(|&x| x != 0.0).collect();
        Some(Self {
            n: g.len(),
            nonzero_frac: nz.len() as f64 / g.len() as f64,
            mean_abs_nonzero: (!nz.is_empty()).then(|| mean(&nz)),
        })
    }
}

/// The share of `g` strictly above `t`.
pub fn share_above(g: &[f64], t: f64) -> f64 {
    g.iter().filter(|&&x| x > t).count() as f64 / g.len() as f64
}

/// Step-1 messages of a probe at `epoch`, one entry per (trial, receiver): the sender's two
/// first logits, the gradient on them, the sender's lever and the outcome case.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePoint {
    pub trial: usize,
    pub receiver: usize,
    pub sender_lever: u32,
    pub case: u8,
    pub logit: [f64; 2],
    pub gradient: [f64; 2],
}

/// The [`MessagePoint`]s of the probe at `epoch` (trials whose message has at least two bits).
pub fn message_points(records: &[TrialRecord], epoch: usize) -> Vec<MessagePoint> {
    let mut map: BTreeMap<(usize, usize), MessagePoint> = BTreeMap::new();
    for r in records
        .iter()
        .filter(|r| r.epoch == epoch && r.send_step == 1 && r.bit < 2)
    {
        let p = map.entry((r.trial, r.receiver)).or_insert(MessagePoint {
            trial: r.trial,
            receiver: r.receiver,
            sender_lever: r.sender_lever,
            case: r.case,
            logit: [f64::NAN; 2],
            gradient: [f64::NAN; 2],
        });
        p.logit[r.bit] = r.logit as f64;
        p.gradient[r.bit] = r.gradient as f64;
    }
    map.into_values()
        .filter(|p| p.logit.iter().all(|v| v.is_finite()))
        .collect()
}

/// Figure 4's data: `game`, `seed` and `epoch` columns, then [`scatter_columns`].
pub fn scatter_table(points: &[MessagePoint], game: &str, seed: u64, epoch: usize) -> Table {
    let t = Table::new()
        .col_str("game", vec![game.to_string(); points.len()])
        .col_u64("seed", vec![seed; points.len()])
        .col_u64("epoch", vec![epoch as u64; points.len()]);
    scatter_columns(t, points)
}

/// The columns of the points (trial, receiver, lever, case, logits, gradients) added to `t`.
pub fn scatter_columns(t: Table, points: &[MessagePoint]) -> Table {
    t.col_u64("trial", points.iter().map(|p| p.trial as u64).collect())
        .col_u64(
            "receiver",
            points.iter().map(|p| p.receiver as u64).collect(),
        )
        .col_u64(
            "sender_lever",
            points.iter().map(|p| p.sender_lever as u64).collect(),
        )
        .col_u64("case", points.iter().map(|p| p.case as u64).collect())
        .col_f64("logit_bit1", points.iter().map(|p| p.logit[0]).collect())
        .col_f64("logit_bit2", points.iter().map(|p| p.logit[1]).collect())
        .col_f64(
            "gradient_bit1",
            points.iter().map(|p| p.gradient[0]).collect(),
        )
        .col_f64(
            "gradient_bit2",
            points.iter().map(|p| p.gradient[1]).collect(),
        )
}

/// Figure 4's panels: success grouped by the sender's lever (intention), and the two failure
/// kinds (reaction), each group with its std ellipse and the negative mean gradient.
pub fn scatter_panels(points: &[MessagePoint]) -> Vec<ScatterPanel> {
    let kinds = [
        (3u8, "success: both pulled at the earliest step"),
        (1u8, "failure: receiver pulled too early"),
        (2u8, "failure: receiver waited too long"),
    ];
    kinds
        .iter()
        .map(|(case, title)| ScatterPanel {
            title: title.to_string(),
            x_label: "message bit 1 (logit)".into(),
            y_label: "message bit 2 (logit)".into(),
            groups: [2u32, 3, 4]
                .iter()
                .map(|&lever| {
                    let pts: Vec<&MessagePoint> = points
                        .iter()
                        .filter(|p| p.case == *case && p.sender_lever == lever)
                        .collect();
                    let arrow = (!pts.is_empty()).then(|| {
                        let n = pts.len() as f64;
                        (
                            -pts.iter().map(|p| p.gradient[0]).sum::<f64>() / n,
                            -pts.iter().map(|p| p.gradient[1]).sum::<f64>() / n,
                        )
                    });
                    ScatterGroup {
                        label: format!("sender lever {lever}"),
                        points: pts.iter().map(|p| (p.logit[0], p.logit[1])).collect(),
                        arrow,
                        color: lever as usize - 2,
                    }
                })
                .collect(),
        })
        .collect()
}
