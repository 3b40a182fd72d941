//! One batched episode of the game played by the shared Q-network (docs/reference-code.md §4.2). All agents and
//! trials go through one forward per step; the episode ([`crate::episode`]) keeps everything the TD loss, the
//! gradient probes and the reports need, including the communication availability decided in
//! the forward pass (the single place where message routing is decided).

use candle_core::{Device, Tensor, Var};

use rand::Rng as _;

use super::late_mask::late_mask;
use super::rial;
use crate::config::{Algorithm, Imitation, Routing};
use crate::episode::{greedy, to_host, Episode, Mode, StepRecord};
use crate::error::{Error, Result};
use crate::game::{mask_actions, Game};
use crate::model::{dru, QNet};
use crate::rng::Rng;

/// What the rollout needs besides the network and the game.
#[derive(Debug, Clone, Copy)]
pub struct RolloutSettings {
    pub batch: usize,
    pub epsilon: f32,
    pub sigma: f32,
    pub test_threshold: f32,
    pub routing: Routing,
    /// Gradient checks only: add `delta` to one received message element.
    pub perturb: Option<Perturb>,
    /// DIAL or RIAL (docs/reference-code.md §3).
    pub algorithm: Algorithm,
    /// What this (training) episode takes from the expert; ignored in test mode.
    pub imitate: Imitation,
    /// Test mode only: replace every delivered message (the listening measures).
    pub intervention: Option<Intervention>,
    /// Training mode only: the reference code's batch copies (docs/reference-code.md §5.1):
    /// every trial gets trial 0's levers, the DRU adds no noise, and every trial takes trial
    /// 0's action (after exploration), so the whole batch follows trial 0's trajectory.
    pub batch_copies: bool,
    /// Training mode only: every step reads its embeddings from a leaf of its own
    /// ([`StepRecord::input_probe`]), so that the backward pass gives the gradient at the
    /// network's summed input of every step (the same numbers otherwise).
    pub input_probes: bool,
}

/// What a listening test does to the messages the receivers get (Lowe et al., "On the
/// Pitfalls of Measuring Emergent Communication", AAMAS 2019: causal influence by
/// intervention). Applied at every delivery, in test mode, before the delivery mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intervention {
    /// Each trial's receiver gets the message of the same sender in the next trial of the
    /// batch (a cyclic shift): the batch's messages, each delivered to the wrong trial. The
    /// trials' levers are independent, so the message says nothing about this trial's sender,
    /// while its marginal (and the batch's normalisation statistics) stay as they were.
    Shuffled,
    /// Every receiver gets one fixed message: the bit pattern `symbol` (bit k set = bit k on).
    Constant(u32),
    /// Every bit of every delivered message is flipped.
    Flipped,
}

impl Intervention {
    /// `m`: the routed messages `[rows, C]`, rows agent-major in blocks of `batch`.
    fn apply(self, net: &QNet, m: &Tensor, batch: usize, device: &Device) -> Result<Tensor> {
        let (rows, c) = m.dims2()?;
        Ok(match self {
            Self::Shuffled => {
                let idx: Vec<u32> = (0..rows)
                    .map(|row| ((row / batch) * batch + (row % batch + 1) % batch) as u32)
                    .collect();
                m.index_select(&Tensor::from_vec(idx, rows, device)?, 0)?
            }
            Self::Constant(symbol) => {
                let bits: Vec<f32> = (0..rows * c)
                    .map(|i| {
                        if symbol >> (i % c) & 1 == 1 {
                            dru::SATURATED
                        } else {
                            -dru::SATURATED
                        }
                    })
                    .collect();
                net.tensor(bits, &[rows, c], device)?
            }
            Self::Flipped => m.neg()?,
        })
    }
}

/// One received message element shifted by `delta` (for finite differences).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturb {
    /// The step (1-based) at which the message is received.
    pub step: usize,
    pub row: usize,
    pub bit: usize,
    pub delta: f64,
}

/// A `[rows, 1]` 0/1 column from per-row flags, in the network's dtype.
fn row_mask(net: &QNet, flags: impl Iterator<Item = bool>, device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = flags.map(|f| f32::from(u8::from(f))).collect();
    let rows = v.len();
    net.tensor(v, &[rows, 1], device)
}

/// Swap the two agents' blocks of rows: receiver `i` gets sender `1 - i`'s message.
pub fn from_other_agent(sent: &Tensor, batch: usize) -> Result<Tensor> {
    Ok(Tensor::cat(
        &[sent.narrow(0, batch, batch)?, sent.narrow(0, 0, batch)?],
        0,
    )?)
}

/// The message every row receives from the previous step's `sent` `[rows, C]`: row
/// `agent * batch + trial` gets the message of `senders[row]` in the same trial. Rows without a
/// sender get an arbitrary row (the delivery mask zeroes it). Two-agent exchanges keep the
/// block swap of [`from_other_agent`], so their autograd graph (and every sum in the backward
/// pass) is the one they always had.
pub fn route_messages(sent: &Tensor, senders: &[Option<usize>], batch: usize) -> Result<Tensor> {
    let rows = senders.len();
    let swap = rows == 2 * batch
        && senders
            .iter()
            .enumerate()
            .all(|(row, s)| s.is_none_or(|a| a == 1 - row / batch));
    if swap {
        return from_other_agent(sent, batch);
    }
    let idx: Vec<u32> = senders
        .iter()
        .enumerate()
        .map(|(row, s)| (s.unwrap_or(row / batch) * batch + row % batch) as u32)
        .collect();
    Ok(sent.index_select(&Tensor::from_vec(idx, rows, sent.device())?, 0)?)
}

/// Build the input ids of every row at the current state.
fn observe(net: &QNet, game: &dyn Game, prev: &[Option<usize>], device: &Device) -> Result<Tensor> {
    let info = game.info();
    let (b, n) = (game.batch(), info.n_agents);
    let k = net.cfg.n_inputs();
    let comps = info.state_rows.len();
    let mut raw = vec![0u32; n * b * k];
    let mut obs = vec![0u32; comps];
    for agent in 0..n {
        for trial in 0..b {
            let row = agent * b + trial;
            game.observe(trial, agent, &mut obs);
            let dst = &mut raw[row * k..(row + 1) * k];
            dst[..comps].copy_from_slice(&obs);
            dst[comps] = agent as u32;
            if net.cfg.action_aware {
                dst[comps + 1] = prev[row].map_or(0, |a| a as u32 + 1);
            }
        }
    }
    net.input_ids(&raw, device)
}

/// Play one batch of `game` with `net`. In training the graph from every probe to the Q-values
/// is kept for the backward pass.
pub fn rollout(
    net: &QNet,
    game: &mut dyn Game,
    s: &RolloutSettings,
    mode: Mode,
    rng: &mut Rng,
    device: &Device,
) -> Result<Episode> {
    let info = game.info().clone();
    let (b, n, a_n) = (s.batch, info.n_agents, info.n_actions);
    let rows = n * b;
    let c = net.cfg.comm_bits;
    game.reset(b, rng);
    let copies = s.batch_copies && mode == Mode::Train;
    if copies && !game.copy_first_trial() {
        return Err(Error::config(
            "probe.batch_copy_episodes",
            "batch copies exist for the dlg and waiting games only",
        ));
    }
    let sigma = if copies { 0.0 } else { s.sigma };
    let levers = (0..b)
        .flat_map(|t| (0..n).map(move |i| (t, i)))
        .map(|(t, i)| game.lever(t, i))
        .collect();
    let earliest = (0..b).map(|t| game.earliest_joint_step(t)).collect();
    let oracle = (0..b).map(|t| game.oracle_return(t)).collect();

    let mut state = net.zero_state(rows, device)?;
    let mut prev_actions: Vec<Option<usize>> = vec![None; rows];
    let mut prev_sent: Option<Tensor> = None;
    let mut returns = vec![0f32; rows];
    let mut steps: Vec<StepRecord> = Vec::new();
    let mut game_actions = vec![0usize; rows];
    let mut game_rewards = vec![0f32; rows];
    let mut terminal = vec![false; b];

    for t in 1..=info.nsteps {
        let alive: Vec<bool> = (0..b).map(|tr| !game.is_terminal(tr)).collect();
        if !alive.iter().any(|&x| x) {
            break;
        }
        let ids = observe(net, game, &prev_actions, device)?;
        let senders: Vec<Option<usize>> = (0..rows)
            .map(|row| {
                if c > 0 && t > 1 {
                    game.message_sender(row % b, row / b)
                } else {
                    None
                }
            })
            .collect();
        let delivered: Vec<bool> = senders.iter().map(Option::is_some).collect();

        // The received message: the sender's previous message where delivered, else 0.
        let (mut probe, mut slot, mut received) = (None, None, None);
        if c > 0 {
            let msg = match &prev_sent {
                None => Tensor::zeros((rows, c), net.dtype(), device)?,
                Some(sent) => {
                    let mut m = route_messages(sent, &senders, b)?;
                    if mode == Mode::Train {
                        let p = Var::zeros((rows, c), net.dtype(), device)?;
                        m = (m + p.as_tensor())?;
                        probe = Some(p);
                        if s.routing == Routing::Paper {
                            let (masked, sl) = late_mask(&m)?;
                            m = masked;
                            slot = Some(sl);
                        }
                        if s.algorithm == Algorithm::Rial {
                            // RIAL: the channel carries no gradient back to the sender.
                            m = m.detach();
                        }
                    }
                    if let Some(i) = s.intervention.filter(|_| mode == Mode::Test) {
                        m = i.apply(net, &m, b, device)?;
                    }
                    if let Some(p) = s.perturb.filter(|p| p.step == t) {
                        let mut d = vec![0f32; rows * c];
                        d[p.row * c + p.bit] = 1.0;
                        m = (m + net.tensor(d, &[rows, c], device)?.affine(p.delta, 0.0)?)?;
                    }
                    m.broadcast_mul(&row_mask(net, delivered.iter().copied(), device)?)?
                }
            };
            received = Some(msg);
        }

        let dropout_rng = if mode == Mode::Train {
            Some(&mut *rng)
        } else {
            None
        };
        let input_probe = if s.input_probes && mode == Mode::Train {
            Some(Var::from_tensor(&net.embedding_rows(&ids)?)?)
        } else {
            None
        };
        let (next_state, out) = match &input_probe {
            Some(table) => {
                let (r, k) = ids.dims2()?;
                let own = Tensor::arange(0u32, (r * k) as u32, device)?.reshape((r, k))?;
                net.forward_on(
                    table.as_tensor(),
                    &own,
                    received.as_ref(),
                    &state,
                    dropout_rng,
                )?
            }
            None => net.forward(&ids, received.as_ref(), &state, dropout_rng)?,
        };
        state = next_state;
        let hidden = state.top().clone();
        let gates = state.gates.clone();
        let q = out.narrow(1, 0, a_n)?.contiguous()?;
        let imitate = if mode == Mode::Train {
            s.imitate
        } else {
            Imitation::None
        };
        let mut rial_step = None;
        let (logits, sent) = if c > 0 {
            let logits = out.narrow(1, a_n, c)?;
            let sent = match (s.algorithm, mode) {
                (Algorithm::Rial, _) => {
                    let r = rial::choose_messages(
                        net, game, &logits, s.epsilon, mode, imitate, t, rng, device,
                    )?;
                    let sent = r.sent.clone();
                    rial_step = Some(r);
                    sent
                }
                (Algorithm::Dial, Mode::Train) => dru::regularise(&logits, sigma, rng)?,
                (Algorithm::Dial, Mode::Test) => dru::discretise(&logits, s.test_threshold)?,
            };
            (Some(logits), Some(sent))
        } else {
            (None, None)
        };

        // One host round trip per step: the action choice needs the Q-values.
        let q_host = to_host(&q)?;
        let legal: Vec<u8> = (0..rows)
            .map(|row| game.legal_actions(row % b, row / b))
            .collect();
        let mut actions: Vec<usize> = (0..rows)
            .map(|row| {
                if imitate != Imitation::None {
                    return game
                        .expert_action(row % b, row / b)
                        .expect("imitation needs an expert (checked by Config::validate)");
                }
                let g = greedy(&q_host[row * a_n..(row + 1) * a_n], legal[row]);
                if mode == Mode::Train && rng.random::<f32>() < s.epsilon {
                    let choices: Vec<usize> = mask_actions(legal[row]).collect();
                    choices[rng.random_range(0..choices.len())]
                } else {
                    g
                }
            })
            .collect();
        if copies {
            for row in 0..rows {
                actions[row] = actions[(row / b) * b];
            }
        }

        for row in 0..rows {
            game_actions[(row % b) * n + row / b] = actions[row];
        }
        game.step(&game_actions, &mut game_rewards, &mut terminal);
        let rewards: Vec<f32> = (0..rows)
            .map(|row| {
                let (trial, agent) = (row % b, row / b);
                if alive[trial] {
                    game_rewards[trial * n + agent]
                } else {
                    0.0
                }
            })
            .collect();
        for (r, x) in returns.iter_mut().zip(&rewards) {
            *r += x;
        }
        for (row, p) in prev_actions.iter_mut().enumerate() {
            *p = Some(actions[row]);
        }
        prev_sent = sent.clone();
        steps.push(StepRecord {
            ids,
            delivered,
            senders,
            alive,
            q,
            q_host,
            legal,
            actions,
            rewards,
            terminal: terminal.clone(),
            probe,
            input_probe,
            logits,
            sent,
            received,
            hidden,
            gates,
            late_mask: slot,
            rial: rial_step,
        });
    }

    // Paper routing: the reference code decides the gradient's way back on the final state.
    for (i, step) in steps.iter().enumerate() {
        if let Some(slot) = &step.late_mask {
            let final_state =
                (0..rows).map(|row| game.comm_available_paper(row % b, row / b, i + 1));
            *slot.lock().expect("mask lock") = Some(row_mask(net, final_state, device)?);
        }
    }

    Ok(Episode {
        batch: b,
        n_agents: n,
        steps,
        levers,
        earliest,
        returns,
        oracle,
    })
}

/// The target network's bootstrap values (docs/reference-code.md §4.2 g), computed after the rollout on the same
/// observations: for every step and row, the max target Q-value over that step's legal actions.
/// The target has its own noisy channel with the episode's stored availability and no dropout.
pub fn target_max_q(
    target: &QNet,
    ep: &Episode,
    sigma: f32,
    rng: &mut Rng,
    device: &Device,
) -> Result<Vec<Vec<f32>>> {
    let (b, c) = (ep.batch, target.cfg.comm_bits);
    let rows = ep.n_agents * b;
    let a_n = target.cfg.n_actions;
    let mut state = target.zero_state(rows, device)?;
    let mut prev_sent: Option<Tensor> = None;
    let mut out_max = Vec::with_capacity(ep.steps.len());
    for step in &ep.steps {
        let received =
            if c > 0 {
                Some(match &prev_sent {
                    None => Tensor::zeros((rows, c), target.dtype(), device)?,
                    Some(sent) => route_messages(sent, &step.senders, b)?.broadcast_mul(
                        &row_mask(target, step.delivered.iter().copied(), device)?,
                    )?,
                })
            } else {
                None
            };
        let (next, out) = target.forward(&step.ids, received.as_ref(), &state, None)?;
        state = next;
        if c > 0 {
            prev_sent = Some(dru::regularise(&out.narrow(1, a_n, c)?, sigma, rng)?);
        }
        let q = to_host(&out.narrow(1, 0, a_n)?)?;
        let maxes = (0..rows)
            .map(|row| {
                let qs = &q[row * a_n..(row + 1) * a_n];
                qs[greedy(qs, step.legal[row])]
            })
            .collect();
        out_max.push(maxes);
    }
    Ok(out_max)
}
