//! The gradient at every input of the network, step by step (`probe.input_gradients`): the
//! state components, the agent id and the previous action are embedded and summed, so they all
//! receive one gradient per step, d loss / d (summed input); the received message reaches the
//! same sum through its own path (sigmoid, batch norm, linear, ReLU), and its gradient is the
//! message probe's. Side by side they tell where a small message gradient is lost: on the way
//! back through the recurrence (small at the summed input too) or in the message's path (small
//! at the message only).

use candle_core::backprop::GradStore;
use serde::Serialize;

use crate::episode::Episode;
use crate::error::Result;

/// Sums of gradient elements, zeros included.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Moments {
    pub count: u64,
    pub sum_abs: f64,
    pub sum_sq: f64,
}

impl Moments {
    pub fn add(&mut self, g: f32) {
        let g = f64::from(g);
        self.count += 1;
        self.sum_abs += g.abs();
        self.sum_sq += g * g;
    }

    pub fn merge(&mut self, o: &Moments) {
        self.count += o.count;
        self.sum_abs += o.sum_abs;
        self.sum_sq += o.sum_sq;
    }

    /// Mean absolute element (None without elements).
    pub fn mean_abs(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_abs / self.count as f64)
    }

    /// Root mean square element.
    pub fn rms(&self) -> Option<f64> {
        (self.count > 0).then(|| (self.sum_sq / self.count as f64).sqrt())
    }
}

/// One step's gradients: at the summed input (every element of every row whose trial runs)
/// and at the received message (every delivered element of those rows).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct InputStep {
    pub embedded: Moments,
    pub message: Moments,
}

/// A checkpoint's input gradients, `steps[t - 1]` for step `t`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct InputGrads {
    pub steps: Vec<InputStep>,
}

impl InputGrads {
    pub fn merge(&mut self, o: &InputGrads) {
        if self.steps.len() < o.steps.len() {
            self.steps.resize(o.steps.len(), InputStep::default());
        }
        for (a, b) in self.steps.iter_mut().zip(&o.steps) {
            a.embedded.merge(&b.embedded);
            a.message.merge(&b.message);
        }
    }
}

/// The input gradients of an episode played with input probes, over its first `trials`
/// trials. `messages`: the message gradients of [`super::probe_gradients`] on the same
/// backward pass; `n_inputs`: the network's input columns.
pub fn input_grads(
    ep: &Episode,
    grads: &GradStore,
    messages: &[Option<Vec<f32>>],
    n_inputs: usize,
    trials: usize,
) -> Result<InputGrads> {
    let b = ep.batch;
    let mut out = InputGrads::default();
    for (step, msg) in ep.steps.iter().zip(messages) {
        let mut s = InputStep::default();
        let rows = step.delivered.len();
        let running = |row: usize| step.alive[row % b] && row % b < trials;
        if let Some(p) = &step.input_probe {
            let g = super::var_gradient(grads, p)?;
            let hidden = g.len() / (rows * n_inputs);
            for row in (0..rows).filter(|&r| running(r)) {
                // Every column of a row sums into the same input: its first one's gradient.
                let at = row * n_inputs * hidden;
                g[at..at + hidden].iter().for_each(|&x| s.embedded.add(x));
            }
        }
        if let Some(m) = msg {
            let c = m.len() / rows;
            for row in (0..rows).filter(|&r| running(r) && step.delivered[r]) {
                m[row * c..(row + 1) * c]
                    .iter()
                    .for_each(|&x| s.message.add(x));
            }
        }
        out.steps.push(s);
    }
    Ok(out)
}
