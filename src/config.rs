//! Run configuration: the TOML of an analysis (`analyses/*.toml`), parsed strictly (unknown keys
//! are errors) and validated before any work starts, so a bad value fails with its name.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::game::GameKind;
use crate::model::RnnKind;

/// The most tiles a config may add in front of the waiting game's levers.
pub const MAX_EXTRA_TILES: usize = 16;

/// One training run of flat DIAL (or recurrent DQN for single-agent games).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Which game: dlg, no-limit, memory, waiting, upper, lower.
    pub game: GameKind,
    /// Episode limit; defaults to the game's (docs/reference-code.md §7; the switch riddle: 4n - 6).
    #[serde(default)]
    pub nsteps: Option<usize>,
    /// Number of agents, for the switch riddle only (default 3); the DLG games have fixed ones.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agents: Option<usize>,
    /// The waiting game only: every lever stands this many tiles further, so the step-1
    /// message is followed by this many more steps before the earliest joint pull, and the
    /// episode limit grows by as much (`nsteps` counts the steps of the unshifted game).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub extra_tiles: usize,
    #[serde(with = "seed_serde")]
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
    /// What the reference code effectively ran (docs/reference-code.md §9.2): RMSprop whose state is reset every
    /// step, i.e. `x -= lr * g / (0.1 |g| + 1e-8)`.
    SignSgd,
}

impl OptimizerKind {
    /// The name in settings files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rmsprop => "rmsprop",
            Self::Adam => "adam",
            Self::SignSgd => "sign-sgd",
        }
    }
}

/// How message gradients are routed back to the sender (docs/reference-code.md §9.1). Config
/// files name it through serde, flags through clap, both as `correct` and `paper`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Routing {
    /// The availability decided in the forward pass is reused in the backward pass.
    Correct,
    /// The reference code's behaviour: availability re-evaluated on the final game state, which
    /// discards the gradient of every DLG trial in which an agent walked.
    Paper,
}

/// The learning algorithm (docs/reference-code.md §3.1, §3.2).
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

/// Imitation learning (docs/reference-code.md §4.2 step c): on imitation episodes the expert's choices replace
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

fn is_zero(v: &usize) -> bool {
    *v == 0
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

fn is_3000(v: &usize) -> bool {
    *v == 3000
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
    /// The stop level applies to the mean of the last `stop_window` tests (1: a single test;
    /// 10: the reference code's `te_r`, docs/reference-code.md §4.6).
    #[serde(skip_serializing_if = "is_one")]
    pub stop_window: usize,
    /// Clip the global L2 norm of the (normalised) gradient to this value instead of clamping
    /// every element to `grad_clamp` (the PyTorch DIAL port: 10). None: the element clamp.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grad_clip_norm: Option<f64>,
    /// Learning-rate and epsilon schedule after each test (`constant`: none; `test-success`:
    /// the one of the reference's commWith3States driver, docs/reference-code.md §4.5, used by the run script of
    /// the stand-alone controller game). Not written to config files while `constant`.
    #[serde(skip_serializing_if = "TrainSchedule::is_constant")]
    pub schedule: TrainSchedule,
}

/// Learning-rate and epsilon schedules of flat runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainSchedule {
    /// The configured learning rate and epsilon throughout.
    #[default]
    Constant,
    /// Reference code, docs/reference-code.md §4.5 (commWith3States): after each test with success te, te >= 0.99 -> lr * 0.001
    /// and epsilon 0.002; te >= 0.97 -> lr * 0.01, 0.005; te >= 0.95 -> lr * 0.1, 0.01;
    /// te <= 0.8 -> the configured lr and 0.05; otherwise unchanged.
    TestSuccess,
}

impl TrainSchedule {
    fn is_constant(&self) -> bool {
        *self == TrainSchedule::Constant
    }

    /// The (learning rate, epsilon) after a test with success `te`, from the configured
    /// learning rate `lr` and the current values; None: no change.
    pub fn after_test(self, te: f64, lr: f64) -> Option<(f64, f32)> {
        match self {
            TrainSchedule::Constant => None,
            TrainSchedule::TestSuccess => {
                if te >= 0.99 {
                    Some((lr * 0.001, 0.002))
                } else if te >= 0.97 {
                    Some((lr * 0.01, 0.005))
                } else if te >= 0.95 {
                    Some((lr * 0.1, 0.01))
                } else if te <= 0.8 {
                    Some((lr, 0.05))
                } else {
                    None
                }
            }
        }
    }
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
            algorithm: Algorithm::Dial,
            imitation: Imitation::None,
            imitation_every: 2,
            stop_window: 1,
            grad_clip_norm: None,
            schedule: TrainSchedule::Constant,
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
    /// Greedy test trials of the final evaluation after the last epoch (success with a
    /// Wilson interval, lever information of the step-1 messages with a permutation test;
    /// `final.json`), from a random stream of its own. 0 = none.
    #[serde(skip_serializing_if = "is_3000")]
    pub final_trials: usize,
    /// When > 0, the checkpoints measure the message gradient's path instead of taking
    /// per-trial records (`probe::gradflow`: the split by loss step, the TD errors, the
    /// receiver's Jacobian norms from this many random directions, the gates), over
    /// `probe_trials` trials. 0 = off.
    #[serde(skip_serializing_if = "is_default")]
    pub flow_directions: usize,
    /// When > 0, every checkpoint also runs the reference code's gradient diagnostic
    /// (docs/reference-code.md §5.1): this many episodes of batch copies, trial 0 recorded
    /// (`batch_copies.csv`), for comparison with the paper's Figures 5 and 6. 0 = off.
    #[serde(skip_serializing_if = "is_default")]
    pub batch_copy_episodes: usize,
    /// When true, every checkpoint probe also records the gradient at the network's summed
    /// input of every step beside the message's (`input_gradients.csv`; `probe::inputs`).
    #[serde(skip_serializing_if = "is_default")]
    pub input_gradients: bool,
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
            final_trials: 3000,
            flow_directions: 0,
            batch_copy_episodes: 0,
            input_gradients: false,
        }
    }
}

/// Seeds over the whole u64 range in TOML, whose integers are i64: a seed above i64::MAX is
/// written as a string of digits, and both forms are read.
pub mod seed_serde {
    use serde::{de, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(seed: &u64, s: S) -> Result<S::Ok, S::Error> {
        if i64::try_from(*seed).is_ok() {
            s.serialize_u64(*seed)
        } else {
            s.serialize_str(&seed.to_string())
        }
    }

    struct Seed;

    impl de::Visitor<'_> for Seed {
        type Value = u64;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "a seed: an integer in 0..={}", u64::MAX)
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<u64, E> {
            Ok(v)
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<u64, E> {
            u64::try_from(v).map_err(|_| E::invalid_value(de::Unexpected::Signed(v), &self))
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<u64, E> {
            v.trim()
                .parse()
                .map_err(|_| E::invalid_value(de::Unexpected::Str(v), &self))
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        d.deserialize_any(Seed)
    }
}

/// A TOML parse or type error of `text` (from `origin`) as a config error naming the key at
/// the error's position (`table.key`), on one line.
pub fn toml_error(e: &toml::de::Error, text: &str, origin: &str) -> Error {
    let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    let at = e.span().map(|s| s.start);
    let line = at.map(|a| text[..a.min(text.len())].matches('\n').count() + 1);
    let key = at.and_then(|a| key_at(text, a));
    let place = match line {
        Some(l) => format!("{origin}, line {l}"),
        None => origin.to_string(),
    };
    Error::config(
        key.unwrap_or_else(|| origin.to_string()),
        format!("{message} (in {place})"),
    )
}

/// The dotted key (`[table]` header plus key) of the line holding byte `at` of a TOML text.
fn key_at(text: &str, at: usize) -> Option<String> {
    let mut table = String::new();
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if t.starts_with('[') {
            table = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
        if at < offset + line.len() {
            if t.starts_with('[') {
                return Some(table);
            }
            let key = t.split_once('=')?.0.trim().trim_matches('"');
            return Some(if table.is_empty() {
                key.to_string()
            } else {
                format!("{table}.{key}")
            });
        }
        offset += line.len();
    }
    None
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
        // toml's message names the offending value, and for enums the allowed values.
        let cfg: Config = toml::from_str(text).map_err(|e| toml_error(&e, text, origin))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// The episode limit as played: `nsteps` (or the game's default) plus `extra_tiles`.
    pub fn nsteps(&self) -> usize {
        self.base_nsteps() + self.extra_tiles
    }

    /// The episode limit of the unshifted game: `nsteps`, or the game's default.
    fn base_nsteps(&self) -> usize {
        self.nsteps.unwrap_or_else(|| match self.game {
            GameKind::Switch => crate::game::switch::default_nsteps(self.agents()),
            other => other.default_nsteps(),
        })
    }

    /// A fresh game of this config (its limit, agents and extra tiles); reset it before use.
    pub fn make_game(&self) -> Box<dyn crate::game::Game> {
        crate::game::make_game_with_options(self.game, self.nsteps(), self.agents, self.extra_tiles)
    }

    /// The success floors of this config's game ([`crate::game::floor`]), None for games
    /// without a lever-pull success.
    pub fn floors(&self) -> Option<crate::game::Floors> {
        crate::game::floor::floors_with_extra_tiles(self.game, self.nsteps(), self.extra_tiles)
    }

    /// The number of agents of the switch riddle (its default where the config names none).
    pub fn agents(&self) -> usize {
        self.agents.unwrap_or(crate::game::SWITCH_DEFAULT_AGENTS)
    }

    /// Check every value against its allowed range.
    pub fn validate(&self) -> Result<()> {
        let m = &self.model;
        let t = &self.train;
        let min_steps = match self.game {
            GameKind::Upper => 2,
            GameKind::Lower => 4,
            GameKind::Memory => 7,
            GameKind::Switch => 1,
            _ => 5,
        };
        if let Some(n) = self.agents {
            use crate::game::switch::{MAX_AGENTS, MIN_AGENTS};
            check(
                self.game == GameKind::Switch,
                "agents",
                &format!(
                    "left out for game {} (only the switch riddle has a choice of agents)",
                    self.game.name()
                ),
            )?;
            check(
                (MIN_AGENTS..=MAX_AGENTS).contains(&n),
                "agents",
                &format!("an integer in {MIN_AGENTS}..={MAX_AGENTS}"),
            )?;
        }
        check(
            self.extra_tiles == 0 || self.game == GameKind::Waiting,
            "extra_tiles",
            &format!(
                "0 (or left out) for game {}: only the waiting game has extra tiles",
                self.game.name()
            ),
        )?;
        check(
            self.extra_tiles <= MAX_EXTRA_TILES,
            "extra_tiles",
            &format!("an integer in 0..={MAX_EXTRA_TILES}"),
        )?;
        check(
            (min_steps..=32).contains(&self.base_nsteps()),
            "nsteps",
            &format!(
                "an integer in {min_steps}..=32 for game {}",
                self.game.name()
            ),
        )?;
        check(
            self.nsteps() <= 32,
            "nsteps",
            &format!(
                "at most {} with extra_tiles = {} (the limit as played, nsteps + extra_tiles, is at most 32)",
                32usize.saturating_sub(self.extra_tiles),
                self.extra_tiles
            ),
        )?;
        check(
            self.batch >= 2 && self.batch <= 4096,
            "batch",
            "an integer in 2..=4096",
        )?;
        check(
            (1..=10_000_000).contains(&self.epochs),
            "epochs",
            "an integer in 1..=10000000",
        )?;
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
        check(
            t.rmsprop_eps.is_finite() && t.rmsprop_eps > 0.0,
            "train.rmsprop_eps",
            "a finite number > 0",
        )?;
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
        if let Some(norm) = t.grad_clip_norm {
            check(
                norm.is_finite() && norm > 0.0,
                "train.grad_clip_norm",
                "a finite number > 0 (or left out for the per-element clamp)",
            )?;
        }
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
            self.probe.nonzero_eps.is_finite() && self.probe.nonzero_eps >= 0.0,
            "probe.nonzero_eps",
            "a finite number >= 0",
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
        if self.probe.batch_copy_episodes > 0 {
            check(
                matches!(self.game, GameKind::Dlg | GameKind::Waiting)
                    && self.train.algorithm == Algorithm::Dial
                    && self.probe.flow_directions == 0,
                "probe.batch_copy_episodes",
                "0 (off), or an episode count for DIAL on the dlg or waiting game without \
                 probe.flow_directions (the reference's diagnostic exists for those only)",
            )?;
            check(
                self.probe.batch_copy_episodes <= 100_000,
                "probe.batch_copy_episodes",
                "an integer in 0..=100000",
            )?;
        }
        if self.probe.input_gradients {
            check(
                self.probe.flow_directions == 0,
                "probe.input_gradients",
                "false, or true without probe.flow_directions (whose checkpoints take no \
                 ordinary probe)",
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
        check(
            self.probe.checkpoints.windows(2).all(|w| w[0] < w[1]),
            "probe.checkpoints",
            &format!(
                "sorted ascending without repeats, got {:?}",
                self.probe.checkpoints
            ),
        )?;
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
            let mut game = self.make_game();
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
        )?;
        check(
            self.probe.final_trials <= 1_000_000,
            "probe.final_trials",
            "an integer in 0..=1000000",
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
        let cfg = with_sets(self, sets)?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// `value` with `--set KEY=VALUE` overrides applied (KEY a dotted path into its TOML form,
/// VALUE a TOML value, or a bare string); a bad key or type names the override it came from.
/// The caller validates the result.
pub fn with_sets<T>(value: &T, sets: &[String]) -> Result<T>
where
    T: Serialize + serde::de::DeserializeOwned + Clone,
{
    if sets.is_empty() {
        return Ok(value.clone());
    }
    let mut root = toml::Table::try_from(value).expect("settings convert to a TOML table");
    // (key, value text, table after this override): to name the override a type error
    // comes from.
    let mut steps: Vec<(String, String, toml::Table)> = Vec::new();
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
        steps.push((key.to_string(), text.trim().to_string(), root.clone()));
    }
    let out: T = toml::Value::Table(root).try_into().map_err(|e| {
        let Some((key, text, _)) = steps
            .iter()
            .find(|(_, _, t)| toml::Value::Table(t.clone()).try_into::<T>().is_err())
        else {
            return Error::config("--set", format!("{} (from --set)", first_line(&e)));
        };
        if is_integer_literal(text) && first_line(&e).contains("invalid type: string") {
            // TOML holds integers of i64 only: a larger one was read as a string.
            let (side, bound) = if text.starts_with('-') {
                ("smaller than the smallest", i64::MIN)
            } else {
                ("larger than the largest", i64::MAX)
            };
            return Error::config(
                key.clone(),
                format!("`{text}` is {side} integer a setting can hold ({bound}) (from --set)"),
            );
        }
        Error::config(key.clone(), format!("{} (from --set)", first_line(&e)))
    })?;
    Ok(out)
}

/// The first line of an error's message.
fn first_line(e: &impl std::fmt::Display) -> String {
    e.to_string().lines().next().unwrap_or_default().to_string()
}

/// Whether `s` is written as a decimal integer (sign, digits, `_` separators).
fn is_integer_literal(s: &str) -> bool {
    let digits = s.strip_prefix(['+', '-']).unwrap_or(s);
    !digits.is_empty()
        && digits.starts_with(|c: char| c.is_ascii_digit())
        && digits.chars().all(|c| c.is_ascii_digit() || c == '_')
}

// ---------------------------------------------------------------------------------------------
// Hierarchical DIAL (paper section 4.3, docs/reference-code.md §6): one run of the meta-controller (upper)
// and the controller (lower) on the hierarchical DLG.

/// How the two levels' learning rates and exploration change during training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HierarchySchedule {
    /// Reference code, docs/reference-code.md §6.4, "lower converges before upper exploits": driven every epoch by the
    /// controller's mean training return, the upper level explores (epsilon 0.5) with an almost
    /// zero learning rate until the controller is good, then the controller's rate shrinks and
    /// the meta-controller's grows to its full value.
    LowerFirst,
    /// Both levels train with their configured learning rates and epsilons throughout.
    Fixed,
}

/// One level of the hierarchy: its network and its exploration and learning rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelConfig {
    pub rnn: RnnKind,
    pub hidden: usize,
    pub layers: usize,
    pub dropout: f32,
    pub batch_norm: bool,
    /// Whether the previous own action is an input (docs/reference-code.md §2.3: the upper has none).
    pub action_aware: bool,
    /// Epsilon of the epsilon-greedy policy (the starting value under a schedule).
    pub epsilon: f32,
    pub learning_rate: f64,
    /// Discount of the bootstrap target; the reference's upper level does not bootstrap (0).
    pub gamma: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HierarchyTrainConfig {
    pub schedule: HierarchySchedule,
    pub optimizer: OptimizerKind,
    pub rmsprop_alpha: f64,
    pub rmsprop_eps: f64,
    pub momentum: f64,
    pub grad_clamp: f64,
    /// The controller's target network is refreshed every this many epochs.
    pub target_every: usize,
    pub test_every: usize,
    /// As `train.stop_at_success` of flat runs, on the combined (upper) test success.
    pub stop_at_success: Option<f64>,
    pub stop_patience: usize,
}

impl Default for HierarchyTrainConfig {
    fn default() -> Self {
        let flat = TrainConfig::default();
        Self {
            schedule: HierarchySchedule::LowerFirst,
            optimizer: flat.optimizer,
            rmsprop_alpha: flat.rmsprop_alpha,
            rmsprop_eps: flat.rmsprop_eps,
            momentum: flat.momentum,
            grad_clamp: flat.grad_clamp,
            target_every: flat.target_every,
            test_every: flat.test_every,
            stop_at_success: None,
            stop_patience: flat.stop_patience,
        }
    }
}

/// One training run of hierarchical DIAL on the hierarchical DLG.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HierarchyConfig {
    #[serde(with = "seed_serde")]
    pub seed: u64,
    pub epochs: usize,
    pub batch: usize,
    /// The controller's episode limit (4 in the reference).
    pub nsteps: usize,
    /// Message width of the meta-controller's channel.
    pub comm_bits: usize,
    pub upper: LevelConfig,
    pub lower: LevelConfig,
    #[serde(default)]
    pub dru: DruConfig,
    #[serde(default)]
    pub train: HierarchyTrainConfig,
    #[serde(default)]
    pub probe: ProbeConfig,
}

impl HierarchyConfig {
    /// The flat view of one level (`upper` or `lower`): its network, gamma, epsilon and
    /// learning rate in a flat [`Config`], so that the flat rollout and TD loss serve it.
    pub fn level(&self, upper: bool) -> Config {
        let l = if upper { &self.upper } else { &self.lower };
        let t = &self.train;
        Config {
            game: if upper {
                GameKind::Upper
            } else {
                GameKind::Lower
            },
            nsteps: None,
            agents: None,
            extra_tiles: 0,
            seed: self.seed,
            epochs: self.epochs,
            batch: self.batch,
            model: ModelConfig {
                rnn: l.rnn,
                hidden: l.hidden,
                layers: l.layers,
                dropout: l.dropout,
                batch_norm: l.batch_norm,
                comm_bits: self.comm_bits,
                action_aware: l.action_aware,
                ..ModelConfig::default()
            },
            dru: self.dru.clone(),
            train: TrainConfig {
                gamma: l.gamma,
                epsilon: l.epsilon,
                optimizer: t.optimizer,
                learning_rate: l.learning_rate,
                rmsprop_alpha: t.rmsprop_alpha,
                rmsprop_eps: t.rmsprop_eps,
                momentum: t.momentum,
                grad_clamp: t.grad_clamp,
                target_every: t.target_every,
                test_every: t.test_every,
                routing: Routing::Correct,
                stop_at_success: t.stop_at_success,
                stop_patience: t.stop_patience,
                ..TrainConfig::default()
            },
            probe: self.probe.clone(),
        }
    }

    /// Check every value against its allowed range (field names as in the TOML).
    pub fn validate(&self) -> Result<()> {
        check(
            (2..=32).contains(&self.nsteps),
            "nsteps",
            "an integer in 2..=32 (the controller's episode limit; 4 in the reference)",
        )?;
        for (name, upper) in [("upper", true), ("lower", false)] {
            self.level(upper).validate().map_err(|e| match e {
                Error::Config { field, message } => {
                    let level_field = match field.as_str() {
                        "model.comm_bits" => "comm_bits".to_string(),
                        "train.gamma" | "train.epsilon" | "train.learning_rate" => {
                            format!("{name}.{}", &field["train.".len()..])
                        }
                        f if f.starts_with("model.") => format!("{name}.{}", &f["model.".len()..]),
                        _ => field,
                    };
                    Error::Config {
                        field: level_field,
                        message,
                    }
                }
                other => other,
            })?;
        }
        Ok(())
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: HierarchyConfig =
            toml::from_str(text).map_err(|e| toml_error(&e, text, origin))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }
}
