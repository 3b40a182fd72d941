//! Flat DIAL (Foerster et al. 2016, docs/reference-code.md §4): play a batch, bootstrap with the target network,
//! one backward through time and through the messages, normalise and clamp, optimiser step.
//! With one agent (or no channel) this is recurrent DQN.

use candle_core::{DType, Device, Tensor};

use super::optim::Optimizer;
use super::rollout::{rollout, target_max_q, Perturb, RolloutSettings};
use crate::config::{Algorithm, Config, Imitation};
use crate::episode::{Episode, Mode};
use crate::error::Result;
use crate::game::Game;
use crate::model::{ParamSet, QNet, QNetConfig};
use crate::probe::gradflow::{episode_flow, EpisodeFlow, FlowStats, StepTd};
use crate::probe::inputs::{input_grads, InputGrads};
use crate::probe::{
    episode_grads, episode_grads_of_trials, probe_gradients, trial_records, EpisodeGrads,
    TrialRecord,
};
use crate::rng::{rng_for, Rng};

/// Independent random streams of one seed, so that e.g. adding checkpoints does not change
/// the training trajectory.
const STREAM_INIT: u64 = 0;
const STREAM_TRAIN: u64 = 1;
const STREAM_TEST: u64 = 2;
const STREAM_PROBE: u64 = 3;
const STREAM_GRADFLOW: u64 = 4;
const STREAM_BATCH_COPIES: u64 = 7;

/// What one training epoch measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpochStats {
    pub epoch: usize,
    pub train_success: f64,
    /// Mean of 1/2 delta^2 over all (step, agent, trial) transitions of the batch.
    pub td_loss: f64,
    pub grads: EpisodeGrads,
    /// Steps the batch's rollout took.
    pub steps: usize,
}

/// The shared loop's view of a flat trainer: a test is followed by the trainer's test-driven
/// schedule (`after_test`).
impl crate::learn::stop::Learner for Trainer {
    type Stats = EpochStats;
    type Test = f64;

    fn epochs_done(&self) -> usize {
        self.epoch
    }

    fn train_one_epoch(&mut self) -> Result<EpochStats> {
        self.train_epoch()
    }

    fn greedy_test(&mut self) -> Result<f64> {
        let te = self.test()?;
        self.after_test(te);
        Ok(te)
    }

    fn success(test: &f64) -> f64 {
        *test
    }

    fn non_finite(&self, stats: &EpochStats) -> Result<Option<&'static str>> {
        Ok(if !stats.td_loss.is_finite() {
            Some("the TD loss")
        } else if !stats.grads.all.is_finite() {
            Some("the message gradients")
        } else if !self.params.all_finite()? {
            Some("the parameters")
        } else {
            None
        })
    }

    fn divergence_setting(&self) -> String {
        format!("train.learning_rate = {:e}", self.cfg.train.learning_rate)
    }
}

pub struct Trainer {
    pub cfg: Config,
    pub qnet_cfg: QNetConfig,
    game: Box<dyn Game>,
    test_game: Box<dyn Game>,
    pub params: ParamSet,
    pub net: QNet,
    target: QNet,
    opt: Optimizer,
    rng: Rng,
    test_rng: Rng,
    probe_rng: Rng,
    copy_rng: Rng,
    device: Device,
    pub settings: RolloutSettings,
    /// Completed updates.
    pub epoch: usize,
}

/// The network shape a config asks for on its game.
pub fn qnet_config(cfg: &Config, game: &dyn Game) -> QNetConfig {
    let info = game.info();
    QNetConfig {
        n_agents: info.n_agents,
        n_actions: info.n_actions,
        comm_bits: if info.communicates {
            cfg.model.comm_bits
        } else {
            0
        },
        state_rows: info.state_rows.clone(),
        action_aware: cfg.model.action_aware,
        rnn: cfg.model.rnn,
        hidden: cfg.model.hidden,
        layers: cfg.model.layers,
        dropout: cfg.model.dropout,
        batch_norm: cfg.model.batch_norm,
        fused: cfg.model.fused,
    }
}

impl Trainer {
    pub fn new(cfg: &Config) -> Result<Self> {
        Self::with_dtype(cfg, DType::F32)
    }

    /// A trainer computing in `dtype` (F64 for tight gradient checks in tests).
    pub fn with_dtype(cfg: &Config, dtype: DType) -> Result<Self> {
        cfg.validate()?;
        crate::alloc::retain_freed_memory();
        let device = Device::Cpu;
        let game = cfg.make_game();
        let test_game = cfg.make_game();
        let qnet_cfg = qnet_config(cfg, game.as_ref());
        let mut params = ParamSet::new(rng_for(cfg.seed, STREAM_INIT), &device, dtype);
        let net = QNet::new(&qnet_cfg, &mut params)?;
        let target = QNet::new(&qnet_cfg, &mut params.snapshot()?)?;
        let t = &cfg.train;
        let mut opt = Optimizer::new(
            t.optimizer,
            params.vars.len(),
            t.learning_rate,
            t.rmsprop_alpha,
            t.rmsprop_eps,
            t.momentum,
        );
        opt.fused = cfg.model.fused;
        let settings = RolloutSettings {
            batch: cfg.batch,
            epsilon: t.epsilon,
            sigma: cfg.dru.sigma,
            test_threshold: cfg.dru.test_threshold,
            routing: t.routing,
            perturb: None,
            algorithm: t.algorithm,
            imitate: Imitation::None,
            intervention: None,
            batch_copies: false,
            input_probes: false,
        };
        Ok(Self {
            cfg: cfg.clone(),
            qnet_cfg,
            game,
            test_game,
            params,
            net,
            target,
            opt,
            rng: rng_for(cfg.seed, STREAM_TRAIN),
            test_rng: rng_for(cfg.seed, STREAM_TEST),
            probe_rng: rng_for(cfg.seed, STREAM_PROBE),
            copy_rng: rng_for(cfg.seed, STREAM_BATCH_COPIES),
            device,
            settings,
            epoch: 0,
        })
    }

    /// Whether the next training episode imitates the expert, and how (docs/reference-code.md §4.2 step 1).
    pub fn imitation_now(&self) -> Imitation {
        let t = &self.cfg.train;
        if (self.epoch + 1).is_multiple_of(t.imitation_every) {
            t.imitation
        } else {
            Imitation::None
        }
    }

    /// One DIAL (or RIAL) epoch: rollout, TD targets, loss, backward, update.
    pub fn train_epoch(&mut self) -> Result<EpochStats> {
        // A SIGINT/SIGTERM/SIGHUP ends the run here, between two updates.
        crate::interrupt::check()?;
        let settings = RolloutSettings {
            imitate: self.imitation_now(),
            ..self.settings
        };
        let ep = rollout(
            &self.net,
            self.game.as_mut(),
            &settings,
            Mode::Train,
            &mut self.rng,
            &self.device,
        )?;
        let (loss, td_loss) = loss_of(&self.target, &ep, &self.cfg, &mut self.rng, &self.device)?;
        let grads = self.net.backward(&loss)?;
        let stats = episode_grads(
            &ep,
            &probe_gradients(&ep, &grads)?,
            self.cfg.probe.nonzero_eps,
        );
        self.update(&grads)?;
        self.epoch += 1;
        if self.epoch.is_multiple_of(self.cfg.train.target_every) {
            self.target = QNet::new(&self.qnet_cfg, &mut self.params.snapshot()?)?;
        }
        Ok(EpochStats {
            epoch: self.epoch,
            train_success: ep.score(),
            td_loss,
            grads: stats,
            steps: ep.steps.len(),
        })
    }

    /// The summed TD loss of one training-mode batch played from `rng` with frozen weights,
    /// optionally with one received message element perturbed (for gradient checks).
    pub fn episode_loss(
        &mut self,
        rng: &mut Rng,
        perturb: Option<Perturb>,
    ) -> Result<(Episode, Tensor)> {
        let settings = RolloutSettings {
            perturb,
            ..self.settings
        };
        let ep = rollout(
            &self.net,
            self.game.as_mut(),
            &settings,
            Mode::Train,
            rng,
            &self.device,
        )?;
        let (loss, _) = loss_of(&self.target, &ep, &self.cfg, rng, &self.device)?;
        Ok((ep, loss))
    }

    /// The online network's function built from tensor ops (`model.fused = false`) on its
    /// current weights: the fused step keeps one forward per backward pass, and the
    /// gradient-flow probe runs several backward passes over one episode.
    pub fn flow_net(&self) -> Result<QNet> {
        let cfg = QNetConfig {
            fused: false,
            ..self.qnet_cfg.clone()
        };
        QNet::new(&cfg, &mut self.params.detached())
    }

    /// As [`Trainer::episode_loss`] on `net` (from [`Trainer::flow_net`]), with the loss split
    /// by step ([`td_step_terms`]).
    pub fn episode_step_terms(
        &mut self,
        net: &QNet,
        rng: &mut Rng,
        perturb: Option<Perturb>,
    ) -> Result<(Episode, Vec<StepTd>)> {
        let settings = RolloutSettings {
            perturb,
            ..self.settings
        };
        let ep = rollout(
            net,
            self.game.as_mut(),
            &settings,
            Mode::Train,
            rng,
            &self.device,
        )?;
        let terms = td_step_terms(&self.target, &ep, &self.cfg, rng, &self.device)?;
        Ok((ep, terms))
    }

    /// The gradient flow of one batch played from `rng` with frozen weights
    /// ([`crate::probe::gradflow`]), with `directions` random directions per step and agent
    /// for the hidden-state Jacobian.
    pub fn episode_flow(
        &mut self,
        net: &QNet,
        rng: &mut Rng,
        directions: usize,
    ) -> Result<(Episode, EpisodeFlow)> {
        let (ep, terms) = self.episode_step_terms(net, rng, None)?;
        let mut total = terms[0].loss.clone();
        for t in &terms[1..] {
            total = (total + &t.loss)?;
        }
        let flow = episode_flow(net, &ep, &terms, &total, directions, rng)?;
        Ok((ep, flow))
    }

    /// Gradient-flow statistics over `trials` training-mode trials with frozen weights, from
    /// a stream of their own (a function of the seed and the epoch), so that they neither
    /// change training nor the other probes.
    pub fn probe_flow(&mut self, trials: usize, directions: usize) -> Result<FlowStats> {
        if self.cfg.train.algorithm != Algorithm::Dial {
            return Err(crate::error::Error::Other(
                "the gradient-flow probe needs train.algorithm = \"dial\"".into(),
            ));
        }
        let mut rng = rng_for(
            self.cfg
                .seed
                .wrapping_mul(1_000_003)
                .wrapping_add(self.epoch as u64),
            STREAM_GRADFLOW,
        );
        let net = self.flow_net()?;
        let mut stats = FlowStats::default();
        let mut done = 0;
        while done < trials {
            let (ep, flow) = self.episode_flow(&net, &mut rng, directions)?;
            stats.add(&ep, &flow, trials - done);
            done += self.cfg.batch;
        }
        Ok(stats)
    }

    /// Divide by n_agents * batch, clamp every element (docs/reference-code.md §4.5) or clip the global norm
    /// (`train.grad_clip_norm`), step.
    fn update(&mut self, grads: &candle_core::backprop::GradStore) -> Result<()> {
        let scale = 1.0 / (self.qnet_cfg.n_agents * self.cfg.batch) as f64;
        if let Some(max_norm) = self.cfg.train.grad_clip_norm {
            let gs = clip_global_norm(&self.params.vars, grads, scale, max_norm)?;
            return self.opt.step(&self.params.vars, &gs);
        }
        let clamp = self.cfg.train.grad_clamp;
        self.opt.step_from(&self.params.vars, grads, scale, clamp)
    }

    /// Apply `train.schedule` after a test with success `te` (docs/reference-code.md §4.5; no-op when constant).
    pub fn after_test(&mut self, te: f64) {
        if let Some((lr, eps)) = self
            .cfg
            .train
            .schedule
            .after_test(te, self.cfg.train.learning_rate)
        {
            self.opt.learning_rate = lr;
            self.settings.epsilon = eps;
        }
    }

    /// A greedy test batch with discretised messages; returns the mean return (success rate).
    pub fn test(&mut self) -> Result<f64> {
        let net = QNet::new(&self.qnet_cfg, &mut self.params.detached())?;
        let ep = rollout(
            &net,
            self.test_game.as_mut(),
            &self.settings,
            Mode::Test,
            &mut self.test_rng,
            &self.device,
        )?;
        Ok(ep.score())
    }

    /// Per-trial gradient records over `probe_trials` trials with frozen weights: ordinary
    /// training-mode batches (noise, exploration, dropout), backward, no update.
    pub fn probe(&mut self) -> Result<(Vec<TrialRecord>, EpisodeGrads)> {
        let (records, all, _) = self.probe_with_inputs()?;
        Ok((records, all))
    }

    /// [`Trainer::probe`], and with `probe.input_gradients` the gradient at every input of
    /// every step on the same batches (`probe::inputs`; the records are the same either way).
    pub fn probe_with_inputs(
        &mut self,
    ) -> Result<(Vec<TrialRecord>, EpisodeGrads, Option<InputGrads>)> {
        let limit = self.cfg.probe.probe_trials;
        let with_inputs = self.cfg.probe.input_gradients;
        let settings = RolloutSettings {
            input_probes: with_inputs,
            ..self.settings
        };
        let mut records = Vec::new();
        let mut all = EpisodeGrads::default();
        let mut inputs = with_inputs.then(InputGrads::default);
        let mut done = 0;
        while done < limit {
            let ep = rollout(
                &self.net,
                self.game.as_mut(),
                &settings,
                Mode::Train,
                &mut self.probe_rng,
                &self.device,
            )?;
            let (loss, _) = loss_of(
                &self.target,
                &ep,
                &self.cfg,
                &mut self.probe_rng,
                &self.device,
            )?;
            let grads = self.net.backward_inputs(&loss)?;
            let pull = self.game.info().pull_action;
            let gradients = probe_gradients(&ep, &grads)?;
            records.extend(trial_records(
                &ep, &gradients, self.epoch, done, limit, pull,
            )?);
            all.merge(&episode_grads_of_trials(
                &ep,
                &gradients,
                self.cfg.probe.nonzero_eps,
                limit - done,
            ));
            if let Some(acc) = inputs.as_mut() {
                let n_inputs = self.qnet_cfg.n_inputs();
                acc.merge(&input_grads(
                    &ep,
                    &grads,
                    &gradients,
                    n_inputs,
                    limit - done,
                )?);
            }
            done += self.cfg.batch;
        }
        Ok((records, all, inputs))
    }

    /// The reference code's gradient diagnostic (docs/reference-code.md §5.1, with the
    /// batch-normalisation effect of §9.3 kept on purpose): `episodes` episodes with frozen
    /// weights, each a batch of copies of trial 0 ([`RolloutSettings::batch_copies`]; no DRU
    /// noise in the online and the target pass), of which only trial 0 is recorded, as the
    /// reference printed it. Each record's `trial` is the episode's number.
    pub fn probe_batch_copies(&mut self, episodes: usize) -> Result<Vec<TrialRecord>> {
        let settings = RolloutSettings {
            batch_copies: true,
            ..self.settings
        };
        let mut cfg = self.cfg.clone();
        cfg.dru.sigma = 0.0;
        let pull = self.game.info().pull_action;
        let mut records = Vec::new();
        for episode in 0..episodes {
            let ep = rollout(
                &self.net,
                self.game.as_mut(),
                &settings,
                Mode::Train,
                &mut self.copy_rng,
                &self.device,
            )?;
            let (loss, _) = loss_of(&self.target, &ep, &cfg, &mut self.copy_rng, &self.device)?;
            let grads = self.net.backward_inputs(&loss)?;
            let gradients = probe_gradients(&ep, &grads)?;
            records.extend(
                trial_records(&ep, &gradients, self.epoch, 0, 1, pull)?
                    .into_iter()
                    .map(|r| TrialRecord {
                        trial: episode,
                        ..r
                    }),
            );
        }
        Ok(records)
    }
}

/// The TD loss of the configured algorithm: [`td_loss`] (DIAL) or [`super::rial::td_loss`].
pub fn loss_of(
    target: &QNet,
    ep: &Episode,
    cfg: &Config,
    rng: &mut Rng,
    device: &Device,
) -> Result<(Tensor, f64)> {
    match cfg.train.algorithm {
        Algorithm::Dial => td_loss(target, ep, cfg, rng, device),
        Algorithm::Rial => super::rial::td_loss(target, ep, cfg, device),
    }
}

/// The gradients of `vars`, scaled by `scale`, then multiplied by `max_norm / (norm + 1e-6)`
/// where their global L2 norm exceeds `max_norm` (PyTorch's `clip_grad_norm_`, as the DIAL
/// port uses it).
pub fn clip_global_norm(
    vars: &[candle_core::Var],
    grads: &candle_core::backprop::GradStore,
    scale: f64,
    max_norm: f64,
) -> Result<Vec<Option<Tensor>>> {
    // Detached, as in `update`: the optimiser must not keep the episode's graph alive.
    let gs = vars
        .iter()
        .map(|v| {
            grads
                .get(v.as_tensor())
                .map(|g| g.detach() * scale)
                .transpose()
        })
        .collect::<candle_core::Result<Vec<_>>>()?;
    let mut sum_sq = 0f64;
    for g in gs.iter().flatten() {
        sum_sq += g
            .sqr()?
            .sum_all()?
            .to_dtype(DType::F64)?
            .to_scalar::<f64>()?;
    }
    let norm = sum_sq.sqrt();
    if norm <= max_norm {
        return Ok(gs);
    }
    let coef = max_norm / (norm + 1e-6);
    Ok(gs
        .into_iter()
        .map(|g| g.map(|g| g * coef).transpose())
        .collect::<candle_core::Result<Vec<_>>>()?)
}

/// The TD targets of one step (docs/reference-code.md §4.3) for every row (`agent * batch + trial`), with their
/// loss weights: `r + gamma * next_max` while the trial runs on, `r` at its terminal step, and
/// target 0 with weight 0 for a trial that had ended before this step (no loss from it).
/// `next_max` holds the target network's max Q-values of the next step; it is read only for
/// rows that bootstrap, so the last step of an episode may pass `None`.
pub fn td_targets(
    rewards: &[f32],
    alive: &[bool],
    terminal: &[bool],
    next_max: Option<&[f32]>,
    gamma: f32,
) -> (Vec<f32>, Vec<f32>) {
    let b = alive.len();
    rewards
        .iter()
        .enumerate()
        .map(|(row, &r)| {
            let trial = row % b;
            if !alive[trial] {
                return (0.0, 0.0);
            }
            let bootstrap = if terminal[trial] {
                0.0
            } else {
                let next = next_max.expect("a step that does not end its trial has a next step");
                gamma * next[row]
            };
            (r + bootstrap, 1.0)
        })
        .unzip()
}

/// The summed TD loss 1/2 sum delta^2 over alive transitions (docs/reference-code.md §4.3), with bootstrap values
/// from the target network; also returns its mean per transition.
pub fn td_loss(
    target: &QNet,
    ep: &Episode,
    cfg: &Config,
    rng: &mut Rng,
    device: &Device,
) -> Result<(Tensor, f64)> {
    let q_next = target_max_q(target, ep, cfg.dru.sigma, rng, device)?;
    let rows = ep.n_agents * ep.batch;
    let a_n = target.cfg.n_actions;
    let (mut q_taken, mut y, mut w) = (Vec::new(), Vec::new(), Vec::new());
    let (mut sum_sq, mut count) = (0f64, 0usize);
    for (s, step) in ep.steps.iter().enumerate() {
        let idx: Vec<u32> = step.actions.iter().map(|&a| a as u32).collect();
        q_taken.push(
            step.q
                .gather(&Tensor::from_vec(idx, (rows, 1), device)?, 1)?,
        );
        let (ys, ws) = td_targets(
            &step.rewards,
            &step.alive,
            &step.terminal,
            q_next.get(s + 1).map(Vec::as_slice),
            cfg.train.gamma,
        );
        for row in 0..rows {
            if ws[row] > 0.0 {
                let d = (step.q_host[row * a_n + step.actions[row]] - ys[row]) as f64;
                sum_sq += 0.5 * d * d;
                count += 1;
            }
        }
        y.extend(ys);
        w.extend(ws);
    }
    let n = y.len();
    let q = Tensor::cat(&q_taken, 0)?.reshape(n)?;
    let y = target.tensor(y, &[n], device)?;
    let w = target.tensor(w, &[n], device)?;
    let loss = ((q - y)?.sqr()? * w)?.sum_all()?.affine(0.5, 0.0)?;
    Ok((loss, sum_sq / count.max(1) as f64))
}

/// [`td_loss`] split by step: the per-step terms whose sum is its loss (same targets, same
/// random draws of the target network's channel). A separate function, so that the training
/// loss keeps its exact summation order.
pub fn td_step_terms(
    target: &QNet,
    ep: &Episode,
    cfg: &Config,
    rng: &mut Rng,
    device: &Device,
) -> Result<Vec<StepTd>> {
    let q_next = target_max_q(target, ep, cfg.dru.sigma, rng, device)?;
    let rows = ep.n_agents * ep.batch;
    let a_n = target.cfg.n_actions;
    let mut out = Vec::with_capacity(ep.steps.len());
    for (s, step) in ep.steps.iter().enumerate() {
        let idx: Vec<u32> = step.actions.iter().map(|&a| a as u32).collect();
        let q = step
            .q
            .gather(&Tensor::from_vec(idx, (rows, 1), device)?, 1)?
            .reshape(rows)?;
        let (ys, ws) = td_targets(
            &step.rewards,
            &step.alive,
            &step.terminal,
            q_next.get(s + 1).map(Vec::as_slice),
            cfg.train.gamma,
        );
        let delta = (0..rows)
            .map(|row| {
                if ws[row] > 0.0 {
                    step.q_host[row * a_n + step.actions[row]] - ys[row]
                } else {
                    0.0
                }
            })
            .collect();
        let y = target.tensor(ys, &[rows], device)?;
        let w = target.tensor(ws.clone(), &[rows], device)?;
        let loss = ((q - y)?.sqr()? * w)?.sum_all()?.affine(0.5, 0.0)?;
        out.push(StepTd {
            loss,
            delta,
            weight: ws,
        });
    }
    Ok(out)
}
