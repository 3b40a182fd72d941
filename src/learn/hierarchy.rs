//! Hierarchical DIAL (paper section 4.3; docs/reference-code.md §6.2-6.4): a
//! meta-controller (upper level) exchanges messages and picks a goal, "pull at step g + 1"; a
//! controller (lower level) walks and pulls, rewarded by the internal critic. The upper level
//! learns with DIAL through its messages (no bootstrap), the lower with recurrent Q-learning and
//! its own target network, both from the same episode. Each level is played by the flat rollout
//! and scored by the flat TD loss; only their connection lives here.

use std::time::Instant;

use candle_core::{DType, Device};

use super::dial::{qnet_config, td_loss};
use super::evaluate::most_sent_symbol;
use super::optim::Optimizer;
use super::rollout::{rollout, Intervention, RolloutSettings};
use crate::config::{Algorithm, Config, HierarchyConfig, HierarchySchedule, Imitation, Routing};
use crate::episode::{to_host, Episode, Mode};
use crate::error::Result;
use crate::game::hierarchy::{goal_of_action, repair_goals, Controller, MetaController};
use crate::learn::stop::{timed, train_loop, Divergence, Learner, RunSeconds, StopRule};
use crate::model::{ParamSet, QNet, QNetConfig};
use crate::probe::listening::{InterventionOutcome, Listening, TrialPlay};
use crate::probe::messages::{
    message_eval_of_counts, message_symbol, MessageEval, PERMUTATIONS, STREAM_FINAL,
};
use crate::probe::{episode_grads, probe_gradients, EpisodeGrads};
use crate::rng::{rng_for, Rng};

/// Random streams of one seed (as in the flat trainer, plus the controller's initialisation and
/// the goal-table evaluation, so that neither changes the training trajectory).
const STREAM_INIT_UPPER: u64 = 0;
const STREAM_TRAIN: u64 = 1;
const STREAM_TEST: u64 = 2;
const STREAM_PROBE: u64 = 3;
const STREAM_INIT_LOWER: u64 = 4;
const STREAM_GOALS: u64 = 5;

/// The learning rates and epsilons of both levels at one epoch.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LevelRates {
    pub upper_lr: f64,
    pub upper_eps: f32,
    pub lower_lr: f64,
    pub lower_eps: f32,
}

/// Reference code, docs/reference-code.md §6.4, "lower converges before upper exploits": the rates after an episode whose mean
/// controller training return is `te`, from the configured rates `lr_up`, `lr_low` and the
/// current ones (the band 0.6 < te < 0.75 keeps them).
pub fn lower_first_schedule(te: f64, lr_up: f64, lr_low: f64, current: LevelRates) -> LevelRates {
    let set = |low_f: f64, low_eps: f32, up_eps: f32, up_f: f64| LevelRates {
        upper_lr: lr_up * up_f,
        upper_eps: up_eps,
        lower_lr: lr_low * low_f,
        lower_eps: low_eps,
    };
    if te >= 1.0 {
        set(1e-4, 0.001, 0.05, 1.0)
    } else if te >= 0.96 {
        set(1e-3, 0.002, 0.05, 0.1)
    } else if te >= 0.92 {
        set(1e-2, 0.005, 0.05, 0.01)
    } else if te >= 0.85 {
        set(0.1, 0.01, 0.05, 1e-3)
    } else if te >= 0.75 {
        set(0.1, 0.01, 0.5, 1e-4)
    } else if te <= 0.6 {
        set(1.0, 0.05, 0.5, 1e-5)
    } else {
        current
    }
}

/// One hierarchical episode: both levels' episodes and what connects them.
pub struct Played {
    pub upper: Episode,
    pub lower: Episode,
    /// `[trial * 2 + agent]`.
    pub levers: Vec<u32>,
    /// The goals the meta-controller chose, before repair, `[trial * 2 + agent]`.
    pub chosen_goals: Vec<u32>,
    /// `[trial]`: a goal had to be repaired (the upper reward is then 0).
    pub failed: Vec<bool>,
    /// Mean upper reward over trials: the combined success.
    pub success: f64,
    /// Mean internal-critic return over trials and agents.
    pub lower_return: f64,
}

/// What one training epoch measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HierarchyEpoch {
    pub epoch: usize,
    /// Combined success of the training batch (mean upper reward).
    pub train_success: f64,
    /// Mean internal-critic return of the batch (drives the schedule).
    pub lower_return: f64,
    /// Share of trials with a repaired (infeasible) goal.
    pub failed_frac: f64,
    pub upper_td_loss: f64,
    pub lower_td_loss: f64,
    /// The gradients reaching the meta-controller's messages.
    pub grads: EpisodeGrads,
    /// The rates used for this epoch's updates.
    pub rates: LevelRates,
}

/// The two levels, their optimisers and the controller's target network.
pub struct HierarchyTrainer {
    pub cfg: HierarchyConfig,
    upper_cfg: Config,
    lower_cfg: Config,
    upper_qcfg: QNetConfig,
    lower_qcfg: QNetConfig,
    meta: MetaController,
    controller: Controller,
    pub upper_params: ParamSet,
    pub upper_net: QNet,
    upper_opt: Optimizer,
    lower_params: ParamSet,
    lower_net: QNet,
    lower_target: QNet,
    lower_opt: Optimizer,
    pub rates: LevelRates,
    rng: Rng,
    test_rng: Rng,
    probe_rng: Rng,
    device: Device,
    /// Completed updates.
    pub epoch: usize,
}

impl HierarchyTrainer {
    pub fn new(cfg: &HierarchyConfig) -> Result<Self> {
        cfg.validate()?;
        crate::alloc::retain_freed_memory();
        let device = Device::Cpu;
        let (upper_cfg, lower_cfg) = (cfg.level(true), cfg.level(false));
        let meta = MetaController::new();
        let controller = Controller::new(cfg.nsteps);
        let upper_qcfg = qnet_config(&upper_cfg, &meta);
        let lower_qcfg = qnet_config(&lower_cfg, &controller);
        let mut upper_params =
            ParamSet::new(rng_for(cfg.seed, STREAM_INIT_UPPER), &device, DType::F32);
        let upper_net = QNet::new(&upper_qcfg, &mut upper_params)?;
        let mut lower_params =
            ParamSet::new(rng_for(cfg.seed, STREAM_INIT_LOWER), &device, DType::F32);
        let lower_net = QNet::new(&lower_qcfg, &mut lower_params)?;
        let lower_target = QNet::new(&lower_qcfg, &mut lower_params.snapshot()?)?;
        let opt = |c: &Config, n: usize| {
            let t = &c.train;
            let mut o = Optimizer::new(
                t.optimizer,
                n,
                t.learning_rate,
                t.rmsprop_alpha,
                t.rmsprop_eps,
                t.momentum,
            );
            o.fused = c.model.fused;
            o
        };
        let upper_opt = opt(&upper_cfg, upper_params.vars.len());
        let lower_opt = opt(&lower_cfg, lower_params.vars.len());
        let rates = LevelRates {
            upper_lr: cfg.upper.learning_rate,
            upper_eps: cfg.upper.epsilon,
            lower_lr: cfg.lower.learning_rate,
            lower_eps: cfg.lower.epsilon,
        };
        Ok(Self {
            cfg: cfg.clone(),
            upper_cfg,
            lower_cfg,
            upper_qcfg,
            lower_qcfg,
            meta,
            controller,
            upper_params,
            upper_net,
            upper_opt,
            lower_params,
            lower_net,
            lower_target,
            lower_opt,
            rates,
            rng: rng_for(cfg.seed, STREAM_TRAIN),
            test_rng: rng_for(cfg.seed, STREAM_TEST),
            probe_rng: rng_for(cfg.seed, STREAM_PROBE),
            device,
            epoch: 0,
        })
    }

    fn settings(&self, upper: bool) -> RolloutSettings {
        RolloutSettings {
            batch: self.cfg.batch,
            epsilon: if upper {
                self.rates.upper_eps
            } else {
                self.rates.lower_eps
            },
            sigma: self.cfg.dru.sigma,
            test_threshold: self.cfg.dru.test_threshold,
            routing: Routing::Correct,
            perturb: None,
            algorithm: Algorithm::Dial,
            imitate: Imitation::None,
            intervention: None,
            batch_copies: false,
            input_probes: false,
        }
    }

    /// One training epoch (docs/reference-code.md §6.2-6.3): upper phase, goals and their repair, lower phase,
    /// upper rewards, the schedule, the two losses and the two optimiser steps.
    pub fn train_epoch(&mut self) -> Result<HierarchyEpoch> {
        // A SIGINT/SIGTERM/SIGHUP ends the run here, between two updates.
        crate::interrupt::check()?;
        let mut rng = std::mem::replace(&mut self.rng, rng_for(0, 0));
        let played = self.play(Mode::Train, &mut rng);
        self.rng = rng;
        let played = played?;

        // Reference code, docs/reference-code.md §6.4: the schedule reads this episode's controller return, before both steps.
        if self.cfg.train.schedule == HierarchySchedule::LowerFirst {
            self.rates = lower_first_schedule(
                played.lower_return,
                self.cfg.upper.learning_rate,
                self.cfg.lower.learning_rate,
                self.rates,
            );
        }
        let rates = self.rates;

        let mut rng = std::mem::replace(&mut self.rng, rng_for(0, 0));
        let upper = self.upper_loss(&played, &mut rng);
        self.rng = rng;
        let (upper_loss, upper_td) = upper?;
        let upper_grads = self.upper_net.backward(&upper_loss)?;
        let grads = episode_grads(
            &played.upper,
            &probe_gradients(&played.upper, &upper_grads)?,
            self.cfg.probe.nonzero_eps,
        );

        // Lower: recurrent Q-learning with its own target network; no gradient reaches the
        // upper level (goals are discrete inputs).
        let (lower_loss, lower_td) = td_loss(
            &self.lower_target,
            &played.lower,
            &self.lower_cfg,
            &mut self.rng,
            &self.device,
        )?;
        let lower_grads = self.lower_net.backward(&lower_loss)?;

        let scale = 1.0 / (2 * self.cfg.batch) as f64;
        let clamp = self.cfg.train.grad_clamp;
        self.upper_opt.learning_rate = rates.upper_lr;
        self.upper_opt
            .step_from(&self.upper_params.vars, &upper_grads, scale, clamp)?;
        self.lower_opt.learning_rate = rates.lower_lr;
        self.lower_opt
            .step_from(&self.lower_params.vars, &lower_grads, scale, clamp)?;

        self.epoch += 1;
        if self.epoch.is_multiple_of(self.cfg.train.target_every) {
            self.lower_target = QNet::new(&self.lower_qcfg, &mut self.lower_params.snapshot()?)?;
        }
        Ok(HierarchyEpoch {
            epoch: self.epoch,
            train_success: played.success,
            lower_return: played.lower_return,
            failed_frac: played.failed.iter().filter(|&&f| f).count() as f64
                / played.failed.len() as f64,
            upper_td_loss: upper_td,
            lower_td_loss: lower_td,
            grads,
            rates,
        })
    }

    /// The upper level's summed TD loss on a played episode: delta = r - Q(a) at both steps
    /// (gamma 0: no bootstrap), DIAL through the step-1 messages. The "target" is the online
    /// net itself; with gamma 0 it only fills the bootstrap slots that are multiplied by 0.
    fn upper_loss(&self, played: &Played, rng: &mut Rng) -> Result<(candle_core::Tensor, f64)> {
        let upper_frozen = QNet::new(&self.upper_qcfg, &mut self.upper_params.detached())?;
        td_loss(
            &upper_frozen,
            &played.upper,
            &self.upper_cfg,
            rng,
            &self.device,
        )
    }

    /// One training-mode episode played from `rng` with the current weights (no update) and
    /// the upper level's loss on it, as the training step computes it: for gradient checks
    /// (backward through [`Self::upper_net`]).
    pub fn upper_episode_loss(&mut self, rng: &mut Rng) -> Result<(Played, candle_core::Tensor)> {
        let played = self.play(Mode::Train, rng)?;
        let (loss, _) = self.upper_loss(&played, rng)?;
        Ok((played, loss))
    }

    /// Play one hierarchical episode with the current networks (`Test`: greedy on detached
    /// copies, discretised messages).
    fn play(&mut self, mode: Mode, rng: &mut Rng) -> Result<Played> {
        self.play_with(mode, rng, None)
    }

    /// [`Self::play`] with an intervention on the messages the meta-controllers receive (test
    /// mode only, the listening measures).
    fn play_with(
        &mut self,
        mode: Mode,
        rng: &mut Rng,
        intervention: Option<Intervention>,
    ) -> Result<Played> {
        let b = self.cfg.batch;
        let (mut upper_settings, lower_settings) = (self.settings(true), self.settings(false));
        upper_settings.intervention = intervention;
        let detached;
        let (upper_net, lower_net) = match mode {
            Mode::Train => (&self.upper_net, &self.lower_net),
            Mode::Test => {
                detached = (
                    QNet::new(&self.upper_qcfg, &mut self.upper_params.detached())?,
                    QNet::new(&self.lower_qcfg, &mut self.lower_params.detached())?,
                );
                (&detached.0, &detached.1)
            }
        };
        let meta_game = &mut self.meta;

        // 1. Meta-controller phase: message at step 1, goal at step 2.
        let mut upper = rollout(
            upper_net,
            meta_game,
            &upper_settings,
            mode,
            rng,
            &self.device,
        )?;
        let levers = meta_game.levers();
        let goal_step = upper.steps.last().expect("the upper episode has 2 steps");
        // rows are agent-major (agent * b + trial); goals are [trial * 2 + agent]
        let chosen_goals: Vec<u32> = (0..2 * b)
            .map(|i| goal_of_action(goal_step.actions[(i % 2) * b + i / 2]))
            .collect();

        // 2. Feasibility repair of goals the controller cannot meet.
        let (goals, failed) = repair_goals(&levers, &chosen_goals, rng);

        // 3. Controller phase on the same levers, towards the (repaired) goals.
        self.controller.start(&levers, &goals);
        let lower = rollout(
            lower_net,
            &mut self.controller,
            &lower_settings,
            mode,
            rng,
            &self.device,
        )?;

        // 4. Upper rewards: 0 at step 1; at step 2 the joint pull at max(L), zeroed in failed
        // trials.
        let paid: Vec<bool> = (0..b)
            .map(|t| self.controller.upper_reward(t) && !failed[t])
            .collect();
        let last = upper.steps.len() - 1;
        for row in 0..2 * b {
            let r = f32::from(u8::from(paid[row % b]));
            upper.steps[last].rewards[row] = r;
            upper.returns[row] = r;
        }
        let success = paid.iter().filter(|&&p| p).count() as f64 / b as f64;
        let lower_return = lower.mean_return();
        Ok(Played {
            upper,
            lower,
            levers,
            chosen_goals,
            failed,
            success,
            lower_return,
        })
    }

    /// A greedy test episode: (combined success, mean internal-critic return).
    pub fn test(&mut self) -> Result<(f64, f64)> {
        let mut rng = std::mem::replace(&mut self.test_rng, rng_for(0, 0));
        let played = self.play(Mode::Test, &mut rng);
        self.test_rng = rng;
        let p = played?;
        Ok((p.success, p.lower_return))
    }

    /// Gradient statistics at the meta-controller's channel over `probe.probe_trials` ordinary
    /// training-mode trials with frozen weights (backward, no update).
    pub fn probe(&mut self) -> Result<EpisodeGrads> {
        let mut all = EpisodeGrads::default();
        let mut done = 0;
        while done < self.cfg.probe.probe_trials {
            let mut rng = std::mem::replace(&mut self.probe_rng, rng_for(0, 0));
            let played = self.play(Mode::Train, &mut rng);
            let p = match played {
                Ok(p) => p,
                Err(e) => {
                    self.probe_rng = rng;
                    return Err(e);
                }
            };
            let loss = self.upper_loss(&p, &mut rng);
            self.probe_rng = rng;
            let grads = self.upper_net.backward_inputs(&loss?.0)?;
            all.merge(&episode_grads(
                &p.upper,
                &probe_gradients(&p.upper, &grads)?,
                self.cfg.probe.nonzero_eps,
            ));
            done += self.cfg.batch;
        }
        Ok(all)
    }

    /// The final evaluation of a run, as `run::final_evaluation` for flat DIAL: at least
    /// `trials` greedy test trials from the run's final stream, their combined success, the
    /// lever information of the meta-controller's step-1 messages with the permutation test,
    /// and the same trials played again under each [`Intervention`] on the messages the
    /// meta-controllers receive (listening). Each batch is replayed from the random state it
    /// started with, since the goal repair draws from the stream.
    pub fn final_evaluation(&mut self, trials: usize) -> Result<Option<MessageEval>> {
        let c = self.upper_qcfg.comm_bits;
        if trials == 0 || c == 0 {
            return Ok(None);
        }
        let mut rng = rng_for(self.cfg.seed, STREAM_FINAL);
        let b = self.cfg.batch;
        let mut counts = vec![std::collections::BTreeMap::new(); 2];
        let (mut played, mut wins) = (0usize, 0usize);
        let (mut starts, mut real) = (Vec::new(), Vec::new());
        while played < trials {
            starts.push(rng.clone());
            let p = self.play(Mode::Test, &mut rng)?;
            real.extend(trial_plays(&p));
            let sent = to_host(
                p.upper.steps[0]
                    .sent
                    .as_ref()
                    .expect("the meta-controller talks"),
            )?;
            for t in 0..b {
                for (agent, table) in counts.iter_mut().enumerate() {
                    let row = agent * b + t;
                    let symbol = message_symbol(&sent[row * c..(row + 1) * c]);
                    *table
                        .entry((p.levers[2 * t + agent], symbol))
                        .or_insert(0u64) += 1;
                }
                wins += usize::from(p.upper.returns[t] > 0.5);
            }
            played += b;
        }
        let mut eval =
            message_eval_of_counts(self.epoch, played, wins, counts, PERMUTATIONS, &mut rng);
        eval.batch_size = b;
        eval.batch_wins = real
            .chunks(b)
            .map(|c| c.iter().filter(|p| p.won).count() as u32)
            .collect();
        let symbol = most_sent_symbol(&eval.counts);
        let mut under = |i: Intervention| -> Result<InterventionOutcome> {
            let mut plays = Vec::with_capacity(real.len());
            for start in &starts {
                let p = self.play_with(Mode::Test, &mut start.clone(), Some(i))?;
                plays.extend(trial_plays(&p));
            }
            Ok(InterventionOutcome::compare(&real, &plays))
        };
        let (shuffled, constant, flipped) = (
            under(Intervention::Shuffled)?,
            under(Intervention::Constant(symbol))?,
            under(Intervention::Flipped)?,
        );
        eval.listening = Some(Listening {
            trials: real.len(),
            shuffled,
            constant,
            constant_symbol: symbol,
            flipped,
        });
        Ok(Some(eval))
    }

    /// The greedy goals of `batches` test batches from their own random stream: one sample per
    /// trial (levers, chosen goals before repair).
    pub fn goal_samples(&mut self, batches: usize) -> Result<Vec<GoalSample>> {
        let mut rng = rng_for(self.cfg.seed, STREAM_GOALS);
        let mut out = Vec::new();
        for _ in 0..batches {
            let p = self.play(Mode::Test, &mut rng)?;
            for t in 0..self.cfg.batch {
                out.push(GoalSample {
                    levers: [p.levers[2 * t], p.levers[2 * t + 1]],
                    goals: [p.chosen_goals[2 * t], p.chosen_goals[2 * t + 1]],
                    success: p.upper.returns[t] > 0.5,
                });
            }
        }
        Ok(out)
    }
}

/// One greedy test trial's levers and the goals the meta-controller chose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GoalSample {
    pub levers: [u32; 2],
    pub goals: [u32; 2],
    /// The trial earned the upper reward.
    pub success: bool,
}

// ---------------------------------------------------------------------------------------------
// A whole run: epochs, tests, checkpoint probes, early stop (the semantics of `run::train`).

/// One epoch's row of a hierarchical run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HierarchyRow {
    pub stats: HierarchyEpoch,
    /// Greedy test (combined success, internal-critic return), every `test_every` epochs.
    pub test: Option<(f64, f64)>,
}

/// Everything a hierarchical run produced.
pub struct HierarchyRun {
    pub config: HierarchyConfig,
    pub epochs: Vec<HierarchyRow>,
    /// (checkpoint epoch, gradient statistics at the upper channel over the probe's trials)
    pub probe_summaries: Vec<(usize, EpisodeGrads)>,
    /// Greedy goals after training (see [`HierarchyTrainer::goal_samples`]).
    pub goals: Vec<GoalSample>,
    /// The final evaluation of `probe.final_trials` trials (None when 0).
    pub final_eval: Option<MessageEval>,
    pub wall_seconds: f64,
    /// Where the wall time went (`run.json`).
    pub seconds: RunSeconds,
    /// Set when the run diverged: it stopped at that epoch.
    pub diverged: Option<Divergence>,
}

impl Learner for HierarchyTrainer {
    type Stats = HierarchyEpoch;
    /// (combined success, internal-critic return)
    type Test = (f64, f64);

    fn epochs_done(&self) -> usize {
        self.epoch
    }

    fn train_one_epoch(&mut self) -> Result<HierarchyEpoch> {
        self.train_epoch()
    }

    fn greedy_test(&mut self) -> Result<(f64, f64)> {
        self.test()
    }

    fn success(test: &(f64, f64)) -> f64 {
        test.0
    }

    fn non_finite(&self, s: &HierarchyEpoch) -> Result<Option<&'static str>> {
        Ok(if !s.upper_td_loss.is_finite() {
            Some("the upper level's TD loss")
        } else if !s.lower_td_loss.is_finite() {
            Some("the lower level's TD loss")
        } else if !s.grads.all.is_finite() {
            Some("the message gradients")
        } else if !self.upper_params.all_finite()? || !self.lower_params.all_finite()? {
            Some("the parameters")
        } else {
            None
        })
    }

    fn divergence_setting(&self) -> String {
        format!(
            "upper.learning_rate = {:e} or lower.learning_rate = {:e}",
            self.cfg.upper.learning_rate, self.cfg.lower.learning_rate
        )
    }
}

/// Test batches of the goal table (32 trials each by default: 3200 trials).
pub const GOAL_TABLE_BATCHES: usize = 100;

/// Train `cfg` to the end (or `train.stop_patience` epochs after the first test reaching
/// `train.stop_at_success`). `on_epoch` sees every row.
pub fn train(
    cfg: &HierarchyConfig,
    on_epoch: &mut dyn FnMut(&HierarchyRow),
) -> Result<HierarchyRun> {
    let start = Instant::now();
    let mut seconds = RunSeconds::default();
    let mut t = HierarchyTrainer::new(cfg)?;
    let mut epochs = Vec::with_capacity(cfg.epochs);
    let mut probe_summaries = Vec::new();
    let mut probe_seconds = 0.0;
    if cfg.probe.checkpoints.contains(&0) {
        probe_summaries.push((0, timed(&mut probe_seconds, || t.probe())?));
    }
    // A single test reaching the level starts the countdown (a window of 1).
    let tr = &cfg.train;
    let stop = StopRule::new(tr.stop_at_success, 1, tr.stop_patience, cfg.epochs);
    let diverged = train_loop(
        &mut t,
        cfg.train.test_every,
        stop,
        &mut seconds,
        |t, stats, test| {
            let row = HierarchyRow { stats, test };
            on_epoch(&row);
            epochs.push(row);
            if cfg.probe.checkpoints.contains(&t.epoch) {
                probe_summaries.push((t.epoch, timed(&mut probe_seconds, || t.probe())?));
            }
            Ok(())
        },
    )?;
    let mut eval_seconds = 0.0;
    // A diverged network's goals and evaluation would be of non-finite weights.
    let (goals, final_eval) = if diverged.is_some() {
        (Vec::new(), None)
    } else {
        let goals = timed(&mut eval_seconds, || t.goal_samples(GOAL_TABLE_BATCHES))?;
        let final_eval = timed(&mut eval_seconds, || {
            t.final_evaluation(cfg.probe.final_trials)
        })?;
        (goals, final_eval)
    };
    let wall = start.elapsed().as_secs_f64();
    let seconds = seconds.finish(probe_seconds, eval_seconds, wall);
    Ok(HierarchyRun {
        config: cfg.clone(),
        epochs,
        probe_summaries,
        goals,
        final_eval,
        seconds,
        wall_seconds: wall,
        diverged,
    })
}

/// Every trial of a hierarchical test episode as played: won (the meta-controllers' reward)
/// and the meta-controllers' actions, the goals the messages inform.
fn trial_plays(p: &Played) -> Vec<TrialPlay> {
    super::evaluate::trial_plays(&p.upper, |trial| p.upper.returns[trial] > 0.5)
}
