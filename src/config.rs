//! Run configuration: the TOML of an analysis (`analyses/*.toml`), parsed strictly (unknown keys
//! are errors) and validated before any work starts, so a bad value fails with its name.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::game::GameKind;
use crate::model::RnnKind;

/// One training run of flat DIAL (or recurrent DQN for single-agent games).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Which game: dlg, no-limit, memory, waiting, upper, lower.
    pub game: GameKind,
    /// Episode limit; defaults to the game's (spec section 7).
    #[serde(default)]
    pub nsteps: Option<usize>,
    pub seed: u64,
    /// Training epochs (one epoch = one batch of trials, as in the paper).
    pub epochs: usize,
    /// Trials per batch.
    pub batch: usize,
    #[serde(default)]
    pub model: ModelConfig,
    #[serde(default)]
    pub dru: DruConfig,
    #[serde(default)]
    pub train: TrainConfig,
    #[serde(default)]
    pub probe: ProbeConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    pub rnn: RnnKind,
    pub hidden: usize,
    pub layers: usize,
    pub dropout: f32,
    pub batch_norm: bool,
    pub comm_bits: usize,
    pub action_aware: bool,
    /// Fused CPU kernels for batch norm, bias adds and the LSTM cell (same computation as the
    /// tensor-op version, different rounding; false gives the tensor-op version).
    pub fused: bool,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            rnn: RnnKind::Lstm,
            hidden: 128,
            layers: 1,
            dropout: 0.0,
            batch_norm: true,
            comm_bits: 2,
            action_aware: true,
            fused: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DruConfig {
    /// Std of the Gaussian channel noise in training.
    pub sigma: f32,
    /// Test-time discretisation threshold on the logit: 0 (DIAL paper) or 0.5 (reference code).
    pub test_threshold: f32,
}

impl Default for DruConfig {
    fn default() -> Self {
        Self {
            sigma: 2.0,
            test_threshold: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// RMSprop with PyTorch semantics (square average kept across steps).
    Rmsprop,
    Adam,
    /// What the reference code effectively ran (spec 9.2): RMSprop whose state is reset every
    /// step, i.e. `x -= lr * g / (0.1 |g| + 1e-8)`.
    SignSgd,
}

/// How message gradients are routed back to the sender (spec 9.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Routing {
    /// The availability decided in the forward pass is reused in the backward pass.
    Correct,
    /// The reference code's behaviour: availability re-evaluated on the final game state, which
    /// discards the gradient of every DLG trial in which an agent walked.
    Paper,
}

impl Routing {
    /// The routing of a config/flag name (`correct`, `paper`), as serde spells them.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "correct" => Some(Self::Correct),
            "paper" => Some(Self::Paper),
            _ => None,
        }
    }
}

/// The learning algorithm (spec 3.1, 3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// DIAL: real-valued messages through the DRU, gradients flow from receiver to sender.
    #[default]
    Dial,
    /// RIAL: discrete message actions with their own Q-values and TD errors (epsilon-greedy
    /// like the environment actions), no gradient between agents.
    Rial,
}

impl Algorithm {
    pub fn name(self) -> &'static str {
        match self {
            Self::Dial => "dial",
            Self::Rial => "rial",
        }
    }
}

/// Imitation learning (spec 4.2 step c): on imitation episodes the expert's choices replace
/// the agents' own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Imitation {
    #[default]
    #[serde(rename = "none")]
    None,
    /// The expert's environment actions (Hypothesis 3: no protocol is shown).
    #[serde(rename = "actions")]
    Actions,
    /// The expert's actions and its message, the own lever (Hypothesis 2; RIAL only).
    #[serde(rename = "actions+messages")]
    ActionsMessages,
}

impl Imitation {
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Actions => "actions",
            Self::ActionsMessages => "actions+messages",
        }
    }
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

fn is_two(v: &usize) -> bool {
    *v == 2
}

fn is_1024(v: &usize) -> bool {
    *v == 1024
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub gamma: f32,
    pub epsilon: f32,
    pub optimizer: OptimizerKind,
    pub learning_rate: f64,
    pub rmsprop_alpha: f64,
    pub rmsprop_eps: f64,
    pub momentum: f64,
    /// Every gradient element is clamped to [-grad_clamp, grad_clamp] after dividing by
    /// n_agents * batch.
    pub grad_clamp: f64,
    pub target_every: usize,
    pub test_every: usize,
    pub routing: Routing,
    /// End the run early: `stop_patience` epochs after the first test whose success reaches
    /// this level (the epochs after it measure whether the success holds). None: run all epochs.
    pub stop_at_success: Option<f64>,
    pub stop_patience: usize,
    /// The stop level applies to the mean of the last `stop_window` tests (1: a single test;
    /// 10: the reference code's `te_r`, spec 4.6).
    #[serde(skip_serializing_if = "is_one")]
    pub stop_window: usize,
    /// dial (default) or rial.
    #[serde(skip_serializing_if = "is_default")]
    pub algorithm: Algorithm,
    /// none (default), actions, or actions+messages (RIAL only).
    #[serde(skip_serializing_if = "is_default")]
    pub imitation: Imitation,
    /// Training episode e (counted from 1) imitates the expert iff e % imitation_every == 0
    /// (the reference code: every even episode).
    #[serde(skip_serializing_if = "is_two")]
    pub imitation_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            gamma: 0.6,
            epsilon: 0.05,
            optimizer: OptimizerKind::Rmsprop,
            learning_rate: 5e-4,
            rmsprop_alpha: 0.99,
            rmsprop_eps: 1e-8,
            momentum: 0.0,
            grad_clamp: 10.0,
            target_every: 100,
            test_every: 10,
            routing: Routing::Correct,
            stop_at_success: None,
            stop_patience: 100,
            stop_window: 1,
            algorithm: Algorithm::Dial,
            imitation: Imitation::None,
            imitation_every: 2,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeConfig {
    /// A gradient counts as "above eps" when |g| > nonzero_eps.
    pub nonzero_eps: f64,
    /// Epochs (number of completed updates) at which per-trial records are taken.
    pub checkpoints: Vec<usize>,
    /// Trials per checkpoint probe (frozen weights, ordinary batches).
    pub probe_trials: usize,
    /// Also probe at the first test whose success reaches this level (the paper's Figure 4
    /// was taken at 80 % test success).
    pub at_test_success: Option<f64>,
    /// Every this many epochs (and at epochs 0 and the last), play `message_trials` greedy
    /// test trials and record what the step-1 messages say about the sender's lever
    /// (`messages.csv`, `message_info.csv`). 0 = never.
    #[serde(skip_serializing_if = "is_default")]
    pub message_every: usize,
    #[serde(skip_serializing_if = "is_1024")]
    pub message_trials: usize,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self {
            nonzero_eps: 1e-8,
            checkpoints: Vec::new(),
            probe_trials: 3000,
            at_test_success: None,
            message_every: 0,
            message_trials: 1024,
        }
    }
}

fn check(ok: bool, field: &str, allowed: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::config(field, format!("must be {allowed}")))
    }
}

impl Config {
    /// Parse a TOML text; `origin` names it in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        // toml's message shows the offending line and key, and for enums the allowed values.
        let cfg: Config =
            toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    pub fn nsteps(&self) -> usize {
        self.nsteps.unwrap_or_else(|| self.game.default_nsteps())
    }

    /// Check every value against its allowed range.
    pub fn validate(&self) -> Result<()> {
        let m = &self.model;
        let t = &self.train;
        let min_steps = match self.game {
            GameKind::Upper => 2,
            GameKind::Lower => 4,
            GameKind::Memory => 7,
            _ => 5,
        };
        check(
            (min_steps..=32).contains(&self.nsteps()),
            "nsteps",
            &format!(
                "an integer in {min_steps}..=32 for game {}",
                self.game.name()
            ),
        )?;
        check(
            self.batch >= 2 && self.batch <= 4096,
            "batch",
            "an integer in 2..=4096",
        )?;
        check(self.epochs <= 10_000_000, "epochs", "at most 10000000")?;
        check(
            m.hidden >= 1 && m.hidden <= 4096,
            "model.hidden",
            "an integer in 1..=4096",
        )?;
        check(
            m.layers >= 1 && m.layers <= 8,
            "model.layers",
            "an integer in 1..=8",
        )?;
        check(
            (0.0..1.0).contains(&m.dropout),
            "model.dropout",
            "a probability in [0, 1)",
        )?;
        check(
            (1..=8).contains(&m.comm_bits),
            "model.comm_bits",
            "an integer in 1..=8",
        )?;
        check(
            self.dru.sigma.is_finite() && self.dru.sigma >= 0.0,
            "dru.sigma",
            "a finite number >= 0",
        )?;
        check(
            self.dru.test_threshold.is_finite(),
            "dru.test_threshold",
            "a finite number (0 as in the DIAL paper, 0.5 as in the reference code)",
        )?;
        check((0.0..=1.0).contains(&t.gamma), "train.gamma", "in [0, 1]")?;
        check(
            (0.0..=1.0).contains(&t.epsilon),
            "train.epsilon",
            "in [0, 1]",
        )?;
        check(
            t.learning_rate.is_finite() && t.learning_rate > 0.0,
            "train.learning_rate",
            "a finite number > 0",
        )?;
        check(
            (0.0..1.0).contains(&t.rmsprop_alpha),
            "train.rmsprop_alpha",
            "in [0, 1)",
        )?;
        check(t.rmsprop_eps > 0.0, "train.rmsprop_eps", "> 0")?;
        check(
            (0.0..1.0).contains(&t.momentum),
            "train.momentum",
            "in [0, 1)",
        )?;
        check(
            t.grad_clamp.is_finite() && t.grad_clamp > 0.0,
            "train.grad_clamp",
            "a finite number > 0",
        )?;
        check(t.target_every >= 1, "train.target_every", "an integer >= 1")?;
        check(t.test_every >= 1, "train.test_every", "an integer >= 1")?;
        check(
            (1..=1000).contains(&t.stop_window),
            "train.stop_window",
            "an integer in 1..=1000",
        )?;
        if let Some(level) = t.stop_at_success {
            check(
                level > 0.0 && level <= 1.0,
                "train.stop_at_success",
                "a success rate in (0, 1]",
            )?;
        }
        check(
            self.probe.nonzero_eps >= 0.0,
            "probe.nonzero_eps",
            "a number >= 0",
        )?;
        check(
            self.probe.probe_trials >= 1 && self.probe.probe_trials <= 1_000_000,
            "probe.probe_trials",
            "an integer in 1..=1000000",
        )?;
        if let Some(level) = self.probe.at_test_success {
            check(
                (0.0..=1.0).contains(&level),
                "probe.at_test_success",
                "a success rate in [0, 1]",
            )?;
        }
        self.validate_rial_imitation()?;
        if let Some(&c) = self.probe.checkpoints.iter().find(|&&c| c > self.epochs) {
            return Err(Error::config(
                "probe.checkpoints",
                format!(
                    "must be epochs within 0..={} (epochs = {}), got {c}",
                    self.epochs, self.epochs
                ),
            ));
        }
        Ok(())
    }
}

impl Config {
    /// The checks of `train.algorithm`, `train.imitation` and the message evaluation.
    fn validate_rial_imitation(&self) -> Result<()> {
        let t = &self.train;
        if t.algorithm == Algorithm::Rial && t.routing == Routing::Paper {
            return Err(Error::config(
                "train.routing",
                "must be \"correct\" with train.algorithm = \"rial\" (RIAL sends no gradient between agents, so there is nothing to route)",
            ));
        }
        if t.imitation == Imitation::ActionsMessages && t.algorithm != Algorithm::Rial {
            return Err(Error::config(
                "train.imitation",
                "must be \"none\" or \"actions\" with train.algorithm = \"dial\" (\"actions+messages\" needs the discrete messages of \"rial\")",
            ));
        }
        check(
            (1..=1000).contains(&t.imitation_every),
            "train.imitation_every",
            "an integer in 1..=1000",
        )?;
        if t.imitation != Imitation::None {
            let mut game = crate::game::make_game(self.game, self.nsteps());
            game.reset(1, &mut crate::rng::rng_for(0, 0));
            let has_expert = game.expert_action(0, 0).is_some()
                && (t.imitation != Imitation::ActionsMessages
                    || game.expert_message(0, 0).is_some());
            if has_expert && t.imitation == Imitation::ActionsMessages {
                // The expert's symbols (e.g. lever - 2 in the DLG) must be message actions.
                game.reset(256, &mut crate::rng::rng_for(0, 0));
                let most = (0..256)
                    .flat_map(|b| (0..game.info().n_agents).map(move |a| (b, a)))
                    .filter_map(|(b, a)| game.expert_message(b, a))
                    .max()
                    .unwrap_or(0);
                check(
                    self.model.comm_bits > most,
                    "model.comm_bits",
                    &format!(
                        "at least {} with train.imitation = \"actions+messages\" on {} (one message action per expert symbol)",
                        most + 1,
                        self.game.name()
                    ),
                )?;
            }
            if !has_expert {
                return Err(Error::config(
                    "train.imitation",
                    format!(
                        "must be \"none\" for game {}: it has no expert for \"{}\" (the DLG and no-limit have one)",
                        self.game.name(),
                        t.imitation.name()
                    ),
                ));
            }
        }
        check(
            (1..=1_000_000).contains(&self.probe.message_trials),
            "probe.message_trials",
            "an integer in 1..=1000000",
        )
    }
}

// ---- `--set KEY=VALUE` overrides (sweeps: one `train` command per sweep cell) ----

impl Config {
    /// This config with `key.path=value` overrides applied (e.g. `model.hidden=64`,
    /// `train.stop_at_success=0.95`, `probe.checkpoints=[]`), then validated. A value is read as
    /// a TOML value, and as a string if it is not one (`game=waiting`). An unknown key fails
    /// with the allowed keys of its table.
    pub fn with_overrides(&self, sets: &[String]) -> Result<Config> {
        if sets.is_empty() {
            return Ok(self.clone());
        }
        let mut root: toml::Table = toml::from_str(&self.to_toml()).expect("config round-trips");
        for s in sets {
            let (key, text) = s.split_once('=').ok_or_else(|| {
                Error::config(
                    "--set",
                    format!("`{s}` is not KEY=VALUE (e.g. model.hidden=64)"),
                )
            })?;
            let key = key.trim();
            let value = toml::from_str::<toml::Table>(&format!("v = {}", text.trim()))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(text.trim().to_string()));
            let parts: Vec<&str> = key.split('.').collect();
            if parts.iter().any(|p| p.is_empty()) {
                return Err(Error::config(
                    "--set",
                    format!("`{key}` is not a key path (e.g. model.hidden)"),
                ));
            }
            let mut table = &mut root;
            for p in &parts[..parts.len() - 1] {
                let entry = table
                    .entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                table = entry.as_table_mut().ok_or_else(|| {
                    Error::config("--set", format!("`{p}` in `{key}` is a value, not a table"))
                })?;
            }
            table.insert(parts[parts.len() - 1].to_string(), value);
        }
        let cfg: Config = toml::Value::Table(root)
            .try_into()
            .map_err(|e| Error::config("--set", e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}
