//! RIAL (Foerster et al. 2016; docs/reference-code.md §3.2): the C extra outputs of the shared
//! Q-network are Q-values of C discrete message actions, chosen epsilon-greedily like the
//! environment actions and trained by their own TD error. The channel carries the chosen
//! symbol as a constant, so no gradient passes between agents.
//!
//! The symbol is put into the channel as a saturated logit (+20 at the symbol, -20 elsewhere),
//! so that the receiver's existing message path (sigmoid, batch norm, linear, ReLU) sees a
//! one-hot vector; the reference code fed the one-hot straight into a linear layer.

use candle_core::{Device, Tensor};
use rand::Rng as _;

use crate::config::{Config, Imitation};
use crate::episode::{greedy, to_host, Episode, Mode, RialStep};
use crate::error::Result;
use crate::game::Game;
use crate::model::dru::SATURATED;
use crate::model::QNet;
use crate::rng::Rng;

/// Choose every row's message action: the expert's symbol on imitation episodes that imitate
/// messages, else greedy on the message Q-values with an independent epsilon draw (training).
#[allow(clippy::too_many_arguments)]
pub fn choose_messages(
    net: &QNet,
    game: &dyn Game,
    comm_q: &Tensor,
    epsilon: f32,
    mode: Mode,
    imitate: Imitation,
    step: usize,
    rng: &mut Rng,
    device: &Device,
) -> Result<RialStep> {
    let b = game.batch();
    let rows = b * game.info().n_agents;
    let c = net.cfg.comm_bits;
    let q = comm_q.contiguous()?;
    let q_host = to_host(&q)?;
    let all: u8 = ((1u16 << c) - 1) as u8;
    let symbols: Vec<usize> = (0..rows)
        .map(|row| {
            if imitate == Imitation::ActionsMessages {
                return game
                    .expert_message(row % b, row / b)
                    .expect("message imitation needs an expert (checked by Config::validate)");
            }
            let g = greedy(&q_host[row * c..(row + 1) * c], all);
            if mode == Mode::Train && rng.random::<f32>() < epsilon {
                rng.random_range(0..c)
            } else {
                g
            }
        })
        .collect();
    let sends = (0..rows)
        .map(|row| step == 1 || game.comm_available(row % b, row / b))
        .collect();
    Ok(RialStep {
        sent: one_hot_logits(net, &symbols, c, device)?,
        q,
        q_host,
        symbols,
        sends,
    })
}

/// `[rows, c]` with +20 at each row's symbol and -20 elsewhere.
pub fn one_hot_logits(net: &QNet, symbols: &[usize], c: usize, device: &Device) -> Result<Tensor> {
    let mut v = vec![-SATURATED; symbols.len() * c];
    for (row, &sym) in symbols.iter().enumerate() {
        v[row * c + sym] = SATURATED;
    }
    net.tensor(v, &[symbols.len(), c], device)
}

/// The bootstrap values of RIAL's TD targets, per step and row, from the target network run
/// on the episode's own observations and received symbols: the max over legal actions, or
/// with a message action at that step the mean of it and the max over message actions (the
/// DIAL original's `model_avg_q`).
pub fn target_values(target: &QNet, ep: &Episode, device: &Device) -> Result<Vec<Vec<f32>>> {
    let rows = ep.n_agents * ep.batch;
    let (a_n, c) = (target.cfg.n_actions, target.cfg.comm_bits);
    let width = a_n + c;
    let mut state = target.zero_state(rows, device)?;
    let mut values = Vec::with_capacity(ep.steps.len());
    for step in &ep.steps {
        let (next, out) = target.forward(&step.ids, step.received.as_ref(), &state, None)?;
        state = next;
        let q = to_host(&out)?;
        let v = (0..rows)
            .map(|row| {
                let qs = &q[row * width..(row + 1) * width];
                let max_a = qs[greedy(&qs[..a_n], step.legal[row])];
                match &step.rial {
                    Some(r) if r.sends[row] => {
                        let max_c = qs[a_n..].iter().copied().fold(f32::NEG_INFINITY, f32::max);
                        0.5 * (max_a + max_c)
                    }
                    _ => max_a,
                }
            })
            .collect();
        values.push(v);
    }
    Ok(values)
}

/// RIAL's summed TD loss: 1/2 delta^2 of every alive environment action plus 1/2 delta_comm^2
/// of every message action taken (docs/reference-code.md §3.2, §4.3), both with the same target; also the mean
/// per TD term.
pub fn td_loss(
    target: &QNet,
    ep: &Episode,
    cfg: &Config,
    device: &Device,
) -> Result<(Tensor, f64)> {
    let v_next = target_values(target, ep, device)?;
    let b = ep.batch;
    let rows = ep.n_agents * b;
    let a_n = target.cfg.n_actions;
    let c = target.cfg.comm_bits;
    let gamma = cfg.train.gamma;
    let (mut q_taken, mut y, mut w) = (Vec::new(), Vec::new(), Vec::new());
    let (mut sum_sq, mut count) = (0f64, 0usize);
    for (s, step) in ep.steps.iter().enumerate() {
        let targets: Vec<f32> = (0..rows)
            .map(|row| {
                let trial = row % b;
                let bootstrap = if step.alive[trial] && !step.terminal[trial] {
                    gamma * v_next[s + 1][row]
                } else {
                    0.0
                };
                step.rewards[row] + bootstrap
            })
            .collect();
        let idx: Vec<u32> = step.actions.iter().map(|&a| a as u32).collect();
        q_taken.push(
            step.q
                .gather(&Tensor::from_vec(idx, (rows, 1), device)?, 1)?
                .reshape(rows)?,
        );
        #[allow(clippy::needless_range_loop)] // `row` indexes several per-row arrays at once
        for row in 0..rows {
            let alive = step.alive[row % b];
            y.push(targets[row]);
            w.push(f32::from(u8::from(alive)));
            if alive {
                let d = (step.q_host[row * a_n + step.actions[row]] - targets[row]) as f64;
                sum_sq += 0.5 * d * d;
                count += 1;
            }
        }
        if let Some(r) = &step.rial {
            let idx: Vec<u32> = r.symbols.iter().map(|&m| m as u32).collect();
            q_taken.push(
                r.q.gather(&Tensor::from_vec(idx, (rows, 1), device)?, 1)?
                    .reshape(rows)?,
            );
            #[allow(clippy::needless_range_loop)] // as above
            for row in 0..rows {
                let on = step.alive[row % b] && r.sends[row];
                y.push(targets[row]);
                w.push(f32::from(u8::from(on)));
                if on {
                    let d = (r.q_host[row * c + r.symbols[row]] - targets[row]) as f64;
                    sum_sq += 0.5 * d * d;
                    count += 1;
                }
            }
        }
    }
    let n = y.len();
    let q = Tensor::cat(&q_taken, 0)?;
    let y = target.tensor(y, &[n], device)?;
    let w = target.tensor(w, &[n], device)?;
    let loss = ((q - y)?.sqr()? * w)?.sum_all()?.affine(0.5, 0.0)?;
    Ok((loss, sum_sq / count.max(1) as f64))
}
