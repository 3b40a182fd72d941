//! One batched episode as the rollout (`learn::rollout`) records it: per step the inputs, the
//! Q-values, the actions, the messages with their probes and the routing decided in the
//! forward pass. The TD losses of `learn` and the gradient probes of [`crate::probe`] read it;
//! it sits below both, so that the probes depend on the record and not on the trainer.

use std::sync::{Arc, Mutex};

use candle_core::{DType, Tensor, Var};

use crate::error::Result;
use crate::game::mask_actions;

/// Training: exploration, DRU noise, dropout, probes. Test: greedy, discretised messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Train,
    Test,
}

/// Paper routing: where the late mask (`learn::late_mask`) is put once the episode has ended:
/// `[rows, 1]`, broadcast over the bits.
pub type MaskSlot = Arc<Mutex<Option<Tensor>>>;

/// One step of an episode. Rows are agent-major: `row = agent * batch + trial`.
pub struct StepRecord {
    /// Network input ids `[rows, n_inputs]`.
    pub ids: Tensor,
    /// Whether the row's agent receives a message at this step (decided in the forward pass).
    pub delivered: Vec<bool>,
    /// The agent whose previous message the row receives (None where nothing is delivered).
    pub senders: Vec<Option<usize>>,
    /// Whether each trial was still running at the start of this step `[batch]`.
    pub alive: Vec<bool>,
    /// Online Q-values `[rows, n_actions]` (part of the autograd graph in training).
    pub q: Tensor,
    /// The same values on the host, row-major.
    pub q_host: Vec<f32>,
    pub legal: Vec<u8>,
    pub actions: Vec<usize>,
    pub rewards: Vec<f32>,
    /// Terminal flags after this step `[batch]`.
    pub terminal: Vec<bool>,
    /// Zero `Var` added to the received messages `[rows, C]`: its gradient is d loss / d message.
    pub probe: Option<Var>,
    /// Input probes only ([`crate::learn::RolloutSettings::input_probes`]): the step's
    /// embedding rows `[rows * n_inputs, hidden]` as a leaf the forward read them from; the
    /// gradient of its row `r * n_inputs` is d loss / d (row `r`'s summed input).
    pub input_probe: Option<Var>,
    /// Pre-noise logits `[rows, C]` sent at this step, and the value put into the channel.
    pub logits: Option<Tensor>,
    pub sent: Option<Tensor>,
    /// The received message values `[rows, C]` (zeros where nothing is delivered).
    pub received: Option<Tensor>,
    /// The top layer's hidden state after this step `[rows, hidden]` (in the autograd graph in
    /// training: the gradient-flow probe differentiates it with respect to the messages).
    pub hidden: Tensor,
    /// The top layer's gate values of this step (`RnnState::gates`; tensor-op network only).
    pub gates: Option<Tensor>,
    /// Paper routing only: the mask applied to the message gradient in the backward pass.
    pub late_mask: Option<MaskSlot>,
    /// RIAL only: the message actions and their Q-values.
    pub rial: Option<RialStep>,
}

/// One batched episode, as [`crate::learn::rollout()`] plays it.
pub struct Episode {
    pub batch: usize,
    pub n_agents: usize,
    pub steps: Vec<StepRecord>,
    /// Lever of every (trial, agent): `[trial * n_agents + agent]`.
    pub levers: Vec<u32>,
    pub earliest: Vec<usize>,
    /// Return of every row (sum of its rewards).
    pub returns: Vec<f32>,
    /// The oracle return of every trial, for games normalised by it (the switch riddle).
    pub oracle: Option<Vec<f32>>,
}

impl Episode {
    /// The last step (1-based) at which `trial` was running.
    pub fn end_step(&self, trial: usize) -> usize {
        self.steps
            .iter()
            .rposition(|s| s.alive[trial])
            .map_or(0, |i| i + 1)
    }

    /// Mean return over trials and agents: the success rate in the coordination games.
    pub fn mean_return(&self) -> f64 {
        self.returns.iter().map(|&r| r as f64).sum::<f64>() / self.returns.len() as f64
    }

    /// The batch's score: the mean return, divided by the mean oracle return where the game
    /// has an oracle (the DIAL code's per-batch normalisation: 1 where both are equal, 0
    /// where the oracle gets nothing).
    pub fn score(&self) -> f64 {
        match &self.oracle {
            None => self.mean_return(),
            Some(o) => normalised_reward(
                self.mean_return(),
                o.iter().map(|&x| x as f64).sum::<f64>() / o.len() as f64,
            ),
        }
    }
}

/// `reward / oracle` as the DIAL code computes it per batch: 1 where both are equal (0 / 0
/// included), 0 where the oracle mean is 0.
pub fn normalised_reward(reward: f64, oracle: f64) -> f64 {
    if reward == oracle {
        1.0
    } else if oracle == 0.0 {
        0.0
    } else {
        reward / oracle
    }
}

/// A tensor's values as host `f32`, row-major.
pub fn to_host(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_dtype(DType::F32)?.to_vec1()?)
}

/// RIAL's message actions of one step (`learn::rial`). Rows are agent-major like the
/// episode's.
pub struct RialStep {
    /// Q-values of the message actions `[rows, C]` (in the autograd graph in training).
    pub q: Tensor,
    pub q_host: Vec<f32>,
    /// The chosen symbol of every row, in `0..C`.
    pub symbols: Vec<usize>,
    /// Whether the row took a message action at this step: at step 1 and while the game
    /// delivers messages (the reference's comm range: both agents on tile 1 in the DLG).
    /// Only these get a message TD error.
    pub sends: Vec<bool>,
    /// The channel value `[rows, C]`: +20 at the symbol, -20 elsewhere (no gradient).
    pub sent: Tensor,
}

/// Greedy action within the legal set; ties go to the lowest index (as Torch's max on CPU).
pub fn greedy(q: &[f32], legal: u8) -> usize {
    let mut best = usize::MAX;
    for a in mask_actions(legal) {
        if best == usize::MAX || q[a] > q[best] {
            best = a;
        }
    }
    best
}
