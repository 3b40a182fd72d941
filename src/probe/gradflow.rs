//! How the gradient reaches a message: the message gradient split by the loss step whose TD
//! error it comes from, where the TD error sits, and how strongly the receiver's hidden state
//! depends on the message along the way (the mechanism of the paper's Hypothesis 4, section
//! 5.4: a gradient fading through the recurrence between the message and the reward).
//!
//! Everything is measured on a frozen-weight training-mode batch: one backward pass per loss
//! step (the loss is a sum over steps, so the per-step gradients add up to the total), and
//! one backward of `u . h_t` per random direction `u` for the hidden-state Jacobian.

use std::collections::BTreeMap;

use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use super::probe_gradients;
use crate::episode::{to_host, Episode};
use crate::error::Result;
use crate::model::QNet;
use crate::rng::Rng;

/// One step's share of the TD loss (from [`crate::learn::dial::td_step_terms`]): the loss term
/// and its TD errors, the input of [`episode_flow`].
pub struct StepTd {
    /// 1/2 sum over the step's rows of w delta^2 (a scalar in the autograd graph).
    pub loss: candle_core::Tensor,
    /// delta = Q(taken) - target of every row `agent * batch + trial` (0 where weight 0).
    pub delta: Vec<f32>,
    /// The row's loss weight (1 while its trial runs, else 0).
    pub weight: Vec<f32>,
}

/// The gradient flow of one probe batch. Step indices are 0-based positions in `ep.steps`;
/// the message in `probe` of step `s` is received at step `s + 1` (1-based).
pub struct EpisodeFlow {
    /// `by_loss_step[t][s]`: d (1/2 sum of the step-`t` TD errors squared) / d (message at
    /// step `s`), `[rows * C]`; None where step `s` has no probe.
    pub by_loss_step: Vec<Vec<Option<Vec<f32>>>>,
    /// d (total loss) / d message from one backward of the summed loss.
    pub total: Vec<Option<Vec<f32>>>,
    /// TD error and loss weight of every step and row.
    pub delta: Vec<Vec<f32>>,
    pub weight: Vec<Vec<f32>>,
    /// `jacobian_sq[t][s]`: per row, the mean over directions `u` of `||J^T u||^2` with
    /// `J = d h_t / d (message received at step s + 1)` and `h_t` the hidden state of the
    /// row's agent (all trials of that agent: with batch norm they are coupled); its
    /// expectation is `||J||_F^2`. Empty when no directions were asked for.
    pub jacobian_sq: Vec<Vec<Option<Vec<f64>>>>,
    /// The top layer's gates of every step on the host (`StepRecord::gates`) and the width of
    /// one gate (the hidden size).
    pub gates: Vec<Option<Vec<f32>>>,
    pub hidden: usize,
}

/// Measure one episode. `terms` from [`crate::learn::dial::td_step_terms`] on the same
/// episode, `total` the summed loss; `directions` random directions per (step, agent) for the
/// Jacobian norms (0: none), drawn from `rng`.
pub fn episode_flow(
    net: &QNet,
    ep: &Episode,
    terms: &[StepTd],
    total: &candle_core::Tensor,
    directions: usize,
    rng: &mut Rng,
) -> Result<EpisodeFlow> {
    let by_loss_step = terms
        .iter()
        .map(|term| probe_gradients(ep, &net.backward_inputs(&term.loss)?))
        .collect::<Result<Vec<_>>>()?;
    let total = probe_gradients(ep, &net.backward_inputs(total)?)?;
    let jacobian_sq = if directions == 0 {
        Vec::new()
    } else {
        jacobian_norms_sq(net, ep, directions, rng)?
    };
    let gates = ep
        .steps
        .iter()
        .map(|s| s.gates.as_ref().map(to_host).transpose())
        .collect::<Result<Vec<_>>>()?;
    Ok(EpisodeFlow {
        gates,
        hidden: net.cfg.hidden,
        by_loss_step,
        total,
        delta: terms.iter().map(|t| t.delta.clone()).collect(),
        weight: terms.iter().map(|t| t.weight.clone()).collect(),
        jacobian_sq,
    })
}

/// One standard-normal direction `[rows, hidden]`, zero outside `agent`'s rows.
pub fn agent_direction(
    net: &QNet,
    ep: &Episode,
    agent: usize,
    rng: &mut Rng,
) -> Result<candle_core::Tensor> {
    let (b, h) = (ep.batch, net.cfg.hidden);
    let rows = ep.n_agents * b;
    let u: Vec<f32> = (0..rows * h)
        .map(|i| {
            if i / h / b == agent {
                StandardNormal.sample(rng)
            } else {
                0.0
            }
        })
        .collect();
    net.tensor(u, &[rows, h], ep.steps[0].hidden.device())
}

fn jacobian_norms_sq(
    net: &QNet,
    ep: &Episode,
    directions: usize,
    rng: &mut Rng,
) -> Result<Vec<Vec<Option<Vec<f64>>>>> {
    let b = ep.batch;
    let rows = ep.n_agents * b;
    let mut out = Vec::with_capacity(ep.steps.len());
    for step in &ep.steps {
        let mut acc: Vec<Option<Vec<f64>>> = ep
            .steps
            .iter()
            .map(|s| s.probe.as_ref().map(|_| vec![0.0; rows]))
            .collect();
        for agent in 0..ep.n_agents {
            for _ in 0..directions {
                let u = agent_direction(net, ep, agent, rng)?;
                let proj = (&step.hidden * u)?.sum_all()?;
                let grads = probe_gradients(ep, &net.backward_inputs(&proj)?)?;
                for (a, g) in acc.iter_mut().zip(&grads) {
                    let (Some(a), Some(g)) = (a, g) else { continue };
                    let c = g.len() / rows;
                    for row in agent * b..(agent + 1) * b {
                        let sq: f64 = g[row * c..(row + 1) * c]
                            .iter()
                            .map(|&x| (x as f64) * (x as f64))
                            .sum();
                        a[row] += sq / directions as f64;
                    }
                }
            }
        }
        out.push(acc);
    }
    Ok(out)
}

/// Running sums and counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Mean {
    pub sum: f64,
    pub count: u64,
}

impl Mean {
    pub fn add(&mut self, x: f64) {
        self.sum += x;
        self.count += 1;
    }
    pub fn merge(&mut self, o: &Mean) {
        self.sum += o.sum;
        self.count += o.count;
    }
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

/// Activity of one gate: mean value and how often it is saturated.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct GateAccum {
    pub value: Mean,
    /// Elements above 0.95 and below 0.05.
    pub high: u64,
    pub low: u64,
}

impl GateAccum {
    pub fn add(&mut self, x: f64) {
        self.value.add(x);
        self.high += u64::from(x > 0.95);
        self.low += u64::from(x < 0.05);
    }
    pub fn merge(&mut self, o: &GateAccum) {
        self.value.merge(&o.value);
        self.high += o.high;
        self.low += o.low;
    }
    pub fn high_share(&self) -> Option<f64> {
        (self.value.count > 0).then(|| self.high as f64 / self.value.count as f64)
    }
    pub fn low_share(&self) -> Option<f64> {
        (self.value.count > 0).then(|| self.low as f64 / self.value.count as f64)
    }
}

/// Gradient-flow statistics over the probe batches of one checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct FlowStats {
    /// |contribution| per delivered message element and lag (loss step - delivery step),
    /// over the loss steps at which the receiver's trial still runs.
    pub by_lag: BTreeMap<usize, Mean>,
    /// The part of `by_lag` whose loss step is the last step of the receiver's trial, where its
    /// reward (or its failure) comes: per element, the |contribution| of that step's TD error.
    #[serde(default)]
    pub at_end: Mean,
    /// |d loss / d message| of the same elements (the total gradient).
    pub total: Mean,
    /// Sum over the same elements of |sum of contributions - total gradient| (a numerical
    /// check of the split: relative to `total.sum` it is rounding only).
    pub sum_gap: f64,
    /// |delta| per loss step (1-based) over the rows of running trials.
    pub abs_delta: BTreeMap<usize, Mean>,
    /// 1/2 delta^2 summed per loss step (1-based), for the loss share.
    pub loss: BTreeMap<usize, f64>,
    /// The estimated Frobenius norm ||d h_t / d message|| per steps since delivery
    /// (t - delivery step), over delivered messages of running trials.
    pub jacobian: BTreeMap<usize, Mean>,
    /// The receiving cell's gates (top layer) over the rows of running trials from step 2 on
    /// (when messages arrive): `lstm_input`, `lstm_forget` or `gru_update`.
    pub gates: BTreeMap<String, GateAccum>,
}

impl FlowStats {
    /// Add the first `trials` trials of an episode.
    pub fn add(&mut self, ep: &Episode, flow: &EpisodeFlow, trials: usize) {
        let b = ep.batch;
        let rows = ep.n_agents * b;
        for (s, g) in flow.total.iter().enumerate() {
            let Some(g) = g else { continue };
            let step = &ep.steps[s];
            let c = g.len() / rows;
            let delivery = s + 1; // 1-based step at which the message is received
            for row in 0..rows {
                let trial = row % b;
                if !step.delivered[row] || !step.alive[trial] || trial >= trials {
                    continue;
                }
                let end = ep.end_step(trial);
                for bit in 0..c {
                    let i = row * c + bit;
                    let mut sum = 0f64;
                    for (t, by) in flow.by_loss_step.iter().enumerate() {
                        let x = by[s].as_ref().map_or(0.0, |v| v[i] as f64);
                        sum += x;
                        if t + 1 >= delivery && t < end {
                            self.by_lag
                                .entry(t + 1 - delivery)
                                .or_default()
                                .add(x.abs());
                            if t + 1 == end {
                                self.at_end.add(x.abs());
                            }
                        }
                    }
                    let tot = g[i] as f64;
                    self.total.add(tot.abs());
                    self.sum_gap += (sum - tot).abs();
                }
                for (t, jac) in flow.jacobian_sq.iter().enumerate() {
                    if t + 1 >= delivery && t < end {
                        if let Some(j) = &jac[s] {
                            self.jacobian
                                .entry(t + 1 - delivery)
                                .or_default()
                                .add(j[row].sqrt());
                        }
                    }
                }
            }
        }
        for (s, g) in flow.gates.iter().enumerate().skip(1) {
            let Some(g) = g else { continue };
            let h = flow.hidden;
            let names: &[&str] = if g.len() == 2 * rows * h {
                &["lstm_input", "lstm_forget"]
            } else {
                &["gru_update"]
            };
            let k = names.len();
            for row in 0..rows {
                let trial = row % b;
                if !ep.steps[s].alive[trial] || trial >= trials {
                    continue;
                }
                for (j, name) in names.iter().enumerate() {
                    let acc = self.gates.entry((*name).to_string()).or_default();
                    for &x in &g[row * k * h + j * h..row * k * h + (j + 1) * h] {
                        acc.add(x as f64);
                    }
                }
            }
        }
        for (t, (d, w)) in flow.delta.iter().zip(&flow.weight).enumerate() {
            for row in 0..rows {
                if w[row] > 0.0 && row % b < trials {
                    let x = d[row] as f64;
                    self.abs_delta.entry(t + 1).or_default().add(x.abs());
                    *self.loss.entry(t + 1).or_default() += 0.5 * x * x;
                }
            }
        }
    }

    pub fn merge(&mut self, o: &FlowStats) {
        for (k, v) in &o.by_lag {
            self.by_lag.entry(*k).or_default().merge(v);
        }
        self.at_end.merge(&o.at_end);
        self.total.merge(&o.total);
        self.sum_gap += o.sum_gap;
        for (k, v) in &o.abs_delta {
            self.abs_delta.entry(*k).or_default().merge(v);
        }
        for (k, v) in &o.loss {
            *self.loss.entry(*k).or_default() += v;
        }
        for (k, v) in &o.jacobian {
            self.jacobian.entry(*k).or_default().merge(v);
        }
        for (k, v) in &o.gates {
            self.gates.entry(k.clone()).or_default().merge(v);
        }
    }

    /// The gap of the split relative to the summed |total gradient|.
    pub fn relative_sum_gap(&self) -> Option<f64> {
        (self.total.sum > 0.0).then(|| self.sum_gap / self.total.sum)
    }

    /// Each lag's share of the summed |contribution|.
    pub fn lag_shares(&self) -> BTreeMap<usize, f64> {
        let all: f64 = self.by_lag.values().map(|m| m.sum).sum();
        self.by_lag
            .iter()
            .map(|(k, m)| (*k, if all > 0.0 { m.sum / all } else { 0.0 }))
            .collect()
    }

    /// The share of the summed |contribution| that comes from the TD error of the trial's last
    /// step (the reward's step; see `at_end`).
    pub fn end_share(&self) -> Option<f64> {
        let all: f64 = self.by_lag.values().map(|m| m.sum).sum();
        (all > 0.0).then(|| self.at_end.sum / all)
    }

    /// Each loss step's share of the loss.
    pub fn loss_shares(&self) -> BTreeMap<usize, f64> {
        let all: f64 = self.loss.values().sum();
        self.loss
            .iter()
            .map(|(k, v)| (*k, if all > 0.0 { v / all } else { 0.0 }))
            .collect()
    }
}
