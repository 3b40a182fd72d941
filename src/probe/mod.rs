//! What arrives at the communication channel: statistics of d loss / d message over every
//! delivered message element (each epoch), and per-trial records at checkpoints (paper
//! section 5.4, Figures 4-6; docs/reference-code.md §5 without the batch-copy bug of 9.3).

use std::collections::BTreeMap;

use candle_core::backprop::GradStore;
use serde::Serialize;

use crate::episode::{to_host, Episode};
use crate::error::Result;

pub mod gradflow;
pub mod inputs;
pub mod listening;
pub mod messages;
pub mod step1;

/// Running statistics of gradient elements.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct GradAccum {
    pub count: u64,
    pub nonzero: u64,
    pub above_eps: u64,
    sum_abs_nonzero: f64,
    sum_sq_abs_nonzero: f64,
}

impl GradAccum {
    pub fn add(&mut self, g: f32, eps: f64) {
        self.count += 1;
        let a = (g as f64).abs();
        if g != 0.0 {
            self.nonzero += 1;
            self.sum_abs_nonzero += a;
            self.sum_sq_abs_nonzero += a * a;
        }
        if a > eps {
            self.above_eps += 1;
        }
    }

    pub fn merge(&mut self, o: &GradAccum) {
        self.count += o.count;
        self.nonzero += o.nonzero;
        self.above_eps += o.above_eps;
        self.sum_abs_nonzero += o.sum_abs_nonzero;
        self.sum_sq_abs_nonzero += o.sum_sq_abs_nonzero;
    }

    /// Whether every gradient added was a finite number (a NaN or infinity makes the sums
    /// non-finite).
    pub fn is_finite(&self) -> bool {
        self.sum_abs_nonzero.is_finite() && self.sum_sq_abs_nonzero.is_finite()
    }

    pub fn nonzero_frac(&self) -> Option<f64> {
        (self.count > 0).then(|| self.nonzero as f64 / self.count as f64)
    }

    pub fn above_eps_frac(&self) -> Option<f64> {
        (self.count > 0).then(|| self.above_eps as f64 / self.count as f64)
    }

    /// Mean |g| over the non-zero elements.
    pub fn mean_abs_nonzero(&self) -> Option<f64> {
        (self.nonzero > 0).then(|| self.sum_abs_nonzero / self.nonzero as f64)
    }

    /// Sample std of |g| over the non-zero elements.
    pub fn std_abs_nonzero(&self) -> Option<f64> {
        (self.nonzero > 1).then(|| {
            let n = self.nonzero as f64;
            let m = self.sum_abs_nonzero / n;
            ((self.sum_sq_abs_nonzero - n * m * m).max(0.0) / (n - 1.0)).sqrt()
        })
    }
}

/// Gradient statistics of one episode: all delivered messages, and split by send step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct EpisodeGrads {
    pub all: GradAccum,
    pub by_send_step: BTreeMap<usize, GradAccum>,
}

impl EpisodeGrads {
    /// Add another episode's statistics (a probe spans several episodes).
    pub fn merge(&mut self, o: &EpisodeGrads) {
        self.all.merge(&o.all);
        for (k, v) in &o.by_send_step {
            self.by_send_step.entry(*k).or_default().merge(v);
        }
    }
}

/// The gradient at every step's probe on the host, `[rows * C]` per step (None where the step
/// has no probe: step 1, or no channel). Read once per episode, shared by the statistics and
/// the per-trial records.
pub fn probe_gradients(ep: &Episode, grads: &GradStore) -> Result<Vec<Option<Vec<f32>>>> {
    ep.steps
        .iter()
        .map(|step| {
            step.probe
                .as_ref()
                .map(|p| var_gradient(grads, p))
                .transpose()
        })
        .collect()
}

/// The gradient of the probe `Var` `p` on the host (zeros where the loss does not reach it).
pub fn var_gradient(grads: &GradStore, p: &candle_core::Var) -> Result<Vec<f32>> {
    Ok(match grads.get(p.as_tensor()) {
        Some(g) => to_host(g)?,
        None => vec![0.0; p.elem_count()],
    })
}

/// Statistics over every delivered message element of a trial still running when it arrives.
/// `gradients` from [`probe_gradients`].
pub fn episode_grads(ep: &Episode, gradients: &[Option<Vec<f32>>], eps: f64) -> EpisodeGrads {
    episode_grads_of_trials(ep, gradients, eps, ep.batch)
}

/// [`episode_grads`] over the first `trials` trials of the batch only (a probe's last batch
/// may reach beyond its trial count).
pub fn episode_grads_of_trials(
    ep: &Episode,
    gradients: &[Option<Vec<f32>>],
    eps: f64,
    trials: usize,
) -> EpisodeGrads {
    let mut out = EpisodeGrads::default();
    let b = ep.batch;
    for (s, (step, g)) in ep.steps.iter().zip(gradients).enumerate() {
        let Some(g) = g else {
            continue;
        };
        let c = g.len() / step.delivered.len();
        let send_step = s; // received at step s + 1, sent at step s (1-based)
        for (row, &d) in step.delivered.iter().enumerate() {
            if !d || !step.alive[row % b] || row % b >= trials {
                continue;
            }
            for &x in &g[row * c..(row + 1) * c] {
                out.all.add(x, eps);
                out.by_send_step.entry(send_step).or_default().add(x, eps);
            }
        }
    }
    out
}

/// One delivered message element at a checkpoint probe.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialRecord {
    pub epoch: usize,
    pub trial: usize,
    pub sender: usize,
    pub receiver: usize,
    pub send_step: usize,
    pub bit: usize,
    /// The sender's pre-noise logit.
    pub logit: f32,
    /// The value the receiver got (logit plus DRU noise).
    pub message: f32,
    pub gradient: f32,
    pub sender_lever: u32,
    pub receiver_lever: u32,
    /// Outcome class of docs/reference-code.md §5.1 with this receiver as "agent 1".
    pub case: u8,
}

/// Reference code, docs/reference-code.md §5.1: classify the trial's end from the receiver's point of view.
/// 1 receiver pulled too early, 2 receiver waited too long, 3 joint success at the earliest
/// step, 4 receiver pulled at the earliest step but the sender did not, 5 receiver waited and
/// the sender pulled too early, 0 otherwise.
pub fn outcome_case(
    end_step: usize,
    earliest: usize,
    receiver_pulled: bool,
    sender_pulled: bool,
) -> u8 {
    use std::cmp::Ordering::*;
    match end_step.cmp(&earliest) {
        Less if receiver_pulled => 1,
        Less if sender_pulled => 5,
        Less => 0,
        Equal if receiver_pulled && sender_pulled => 3,
        Equal if receiver_pulled => 4,
        Equal => 2,
        Greater => 0,
    }
}

/// Per-trial records of one probe episode. `first_trial` numbers trials across episodes;
/// only trials with global index below `limit` are kept.
pub fn trial_records(
    ep: &Episode,
    gradients: &[Option<Vec<f32>>],
    epoch: usize,
    first_trial: usize,
    limit: usize,
    pull_action: Option<usize>,
) -> Result<Vec<TrialRecord>> {
    let b = ep.batch;
    let n = ep.n_agents;
    let mut out = Vec::new();
    if n != 2 {
        return Ok(out);
    }
    let pulled = |trial: usize, agent: usize, step: usize| -> bool {
        step >= 1 && Some(ep.steps[step - 1].actions[agent * b + trial]) == pull_action
    };
    for (s, (step, g)) in ep.steps.iter().zip(gradients).enumerate() {
        let Some(g) = g else {
            continue;
        };
        let c = g.len() / step.delivered.len();
        let sent_step = &ep.steps[s - 1]; // a probe exists only from step 2 on
        let logits: Vec<f32> = match &sent_step.logits {
            Some(l) => to_host(l)?,
            None => continue,
        };
        let received: Vec<f32> = match &step.received {
            Some(r) => to_host(r)?,
            None => continue,
        };
        for (row, &d) in step.delivered.iter().enumerate() {
            let (trial, receiver) = (row % b, row / b);
            if !d || !step.alive[trial] || first_trial + trial >= limit {
                continue;
            }
            let sender = 1 - receiver;
            let end = ep.end_step(trial);
            let case = outcome_case(
                end,
                ep.earliest[trial],
                pulled(trial, receiver, end),
                pulled(trial, sender, end),
            );
            for bit in 0..c {
                out.push(TrialRecord {
                    epoch,
                    trial: first_trial + trial,
                    sender,
                    receiver,
                    send_step: s,
                    bit,
                    logit: logits[(sender * b + trial) * c + bit],
                    message: received[row * c + bit],
                    gradient: g[row * c + bit],
                    sender_lever: ep.levers[trial * n + sender],
                    receiver_lever: ep.levers[trial * n + receiver],
                    case,
                });
            }
        }
    }
    Ok(out)
}
