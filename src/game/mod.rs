//! The Dungeon Lever Game family (paper section 4.1, docs/reference-code.md §1), batched over
//! independent trials. Every game implements [`Game`]; the trainer never looks inside a game.
//!
//! Conventions: steps are counted from 1 as in the paper; actions are 0-based indices
//! (the reference code's action k is our k - 1); agents are 0-based (the reference code's agent 1 = our agent 0).
//! The other agent of a two-agent game is the default sender of a message; a game with more
//! agents (the switch riddle) names the sender itself ([`Game::message_sender`]).

use crate::rng::Rng;

mod batch;
mod dlg;
pub mod floor;
pub mod hierarchy;
mod lower;
mod memory;
pub mod switch;
mod upper;
mod waiting;

pub use dlg::Dlg;
pub use floor::{floors, Floors};
pub use hierarchy::{Controller, MetaController};
pub use lower::Lower;
pub use memory::Memory;
pub use switch::Switch;
pub use upper::Upper;
pub use waiting::Waiting;

/// Bit `a` set = action `a` legal.
pub type ActionMask = u8;

/// Static facts about a game, needed to build the network and the training loop.
#[derive(Debug, Clone, PartialEq)]
pub struct GameInfo {
    pub name: &'static str,
    pub n_agents: usize,
    pub n_actions: usize,
    /// Names of the actions, for logs and reports.
    pub action_names: &'static [&'static str],
    /// Whether the agents have a communication channel at all.
    pub communicates: bool,
    /// Episode limit (`nsteps` of the reference code).
    pub nsteps: usize,
    /// For every observed state component: the number of distinct values (embedding rows).
    /// Observed values lie in `0..state_rows[k]`.
    pub state_rows: Vec<usize>,
    /// The action that pulls a lever, for outcome classification.
    pub pull_action: Option<usize>,
}

/// A batch of independent trials of one game.
pub trait Game: Send {
    fn info(&self) -> &GameInfo;

    /// Start `batch` fresh trials (levers drawn from `rng`), step counter 1, agents on tile 1.
    fn reset(&mut self, batch: usize, rng: &mut Rng);

    /// Give every trial of the batch just reset the levers of trial 0: the reference code's
    /// batch copies of its gradient diagnostics (docs/reference-code.md §5.1). False where the
    /// game has no such copies (nothing changed).
    fn copy_first_trial(&mut self) -> bool {
        false
    }

    /// Number of trials of the current batch.
    fn batch(&self) -> usize;

    /// The current step, counted from 1.
    fn step_count(&self) -> usize;

    /// The observation of `agent` in `trial` at the current step, one value per state
    /// component (`info().state_rows.len()` values).
    fn observe(&self, trial: usize, agent: usize, out: &mut [u32]);

    /// Legal actions of `agent` in `trial` in the current state. Never empty.
    fn legal_actions(&self, trial: usize, agent: usize) -> ActionMask;

    /// Whether `receiver` in `trial` receives, at the current step, the message that the other
    /// agent sent at the previous step. Decided once per step in the forward pass; the trainer
    /// stores the answer with the episode (never re-evaluates it later, docs/reference-code.md §9.1).
    fn comm_available(&self, trial: usize, receiver: usize) -> bool;

    /// The agent whose previous-step message `receiver` in `trial` receives at the current
    /// step (possibly `receiver` itself), None when nothing is delivered. Default: the other
    /// agent of a two-agent game whenever [`Game::comm_available`]; games with more agents
    /// override it (the switch riddle). Decided in the forward pass like the availability.
    fn message_sender(&self, trial: usize, receiver: usize) -> Option<usize> {
        let n = self.info().n_agents;
        (n == 2 && self.comm_available(trial, receiver)).then(|| n - 1 - receiver)
    }

    /// The reference code's backward-pass routing (docs/reference-code.md §9.1, `routing = "paper"` only): is the
    /// message received at `step` routed back to its sender when availability is re-evaluated
    /// on the *current* (final) state? Games whose availability depends only on the step keep
    /// the forward decision (true here); the DLG overrides this.
    fn comm_available_paper(&self, _trial: usize, _receiver: usize, _step: usize) -> bool {
        true
    }

    /// Apply one joint action: `actions[trial * n_agents + agent]`. Writes the reward of this
    /// step to `rewards` (same layout) and sets `terminal[trial]` (sticky: once true stays true;
    /// rewards after a trial's terminal step are zero). Advances the step counter.
    ///
    /// Every action must be legal in the current state (terminal trials included; action 0 is
    /// always legal), and at most `nsteps` steps may be taken per episode: both are trainer
    /// bugs, so this panics instead of silently applying them.
    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]);

    /// Whether `trial` has ended.
    fn is_terminal(&self, trial: usize) -> bool;

    /// The lever position of `agent` in `trial` (the hidden information agents must share).
    fn lever(&self, trial: usize, agent: usize) -> u32;

    /// The earliest step of a joint pull in `trial` (`getEarliest` of the reference code, docs/reference-code.md §5.1).
    fn earliest_joint_step(&self, trial: usize) -> usize;

    /// The expert's action (docs/reference-code.md §1.2 / §1.4) in the current state, where the game has one.
    fn expert_action(&self, _trial: usize, _agent: usize) -> Option<usize> {
        None
    }

    /// The expert's discrete message symbol (docs/reference-code.md §1.2: RIAL imitation), where the game has one.
    fn expert_message(&self, _trial: usize, _agent: usize) -> Option<usize> {
        None
    }

    /// The distribution of one agent's lever position, `(value, probability)`, where levers
    /// are drawn independently per agent (for baselines such as "pull on arrival").
    fn lever_distribution(&self) -> Option<Vec<(u32, f64)>> {
        None
    }

    /// The return an all-knowing team would get in `trial` (drawn at reset), for games whose
    /// score is normalised by it (the switch riddle, DIAL paper section 6.1); None elsewhere.
    fn oracle_return(&self, _trial: usize) -> Option<f32> {
        None
    }
}

/// The games by what they test (paper Table 1 and Table 3 names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GameKind {
    /// The Dungeon Lever Game: messages only while both agents stand on tile 1 (docs/reference-code.md §1.2).
    Dlg,
    /// Derived game a): the DLG with a message at every step after the first (docs/reference-code.md §1.2).
    NoLimit,
    /// Derived game b): one agent must remember its lever position (docs/reference-code.md §1.3).
    Memory,
    /// Derived game c): only the step-1 messages are ever delivered (docs/reference-code.md §1.5).
    Waiting,
    /// The stand-alone meta-controller game: agree on the goal max(lever values) (docs/reference-code.md §1.6).
    Upper,
    /// The stand-alone controller game: pull at the step given by a goal (docs/reference-code.md §1.4).
    Lower,
    /// The switch riddle of the DIAL paper (Foerster et al. 2016), n agents; not one of the
    /// DLG family in [`GameKind::ALL`], a sanity benchmark of the DIAL engine.
    Switch,
}

impl GameKind {
    /// The Dungeon Lever Game family. The switch riddle ([`GameKind::Switch`]) is not in it:
    /// it is a benchmark of the engine with its own agent count.
    pub const ALL: [GameKind; 6] = [
        GameKind::Dlg,
        GameKind::NoLimit,
        GameKind::Memory,
        GameKind::Waiting,
        GameKind::Upper,
        GameKind::Lower,
    ];

    /// The name used in configuration files and reports (the serde name).
    pub fn name(self) -> &'static str {
        match self {
            GameKind::Dlg => "dlg",
            GameKind::NoLimit => "no-limit",
            GameKind::Memory => "memory",
            GameKind::Waiting => "waiting",
            GameKind::Upper => "upper",
            GameKind::Lower => "lower",
            GameKind::Switch => "switch",
        }
    }

    /// The episode limit of the reference run scripts (docs/reference-code.md §1).
    pub fn default_nsteps(self) -> usize {
        match self {
            GameKind::Dlg | GameKind::NoLimit | GameKind::Waiting => 8,
            GameKind::Memory => 10,
            GameKind::Upper => 2,
            GameKind::Lower => 4,
            GameKind::Switch => switch::default_nsteps(SWITCH_DEFAULT_AGENTS),
        }
    }

    /// The kind named `s` (exactly as [`GameKind::name`] spells it).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .chain([GameKind::Switch])
            .find(|k| k.name() == s)
    }
}

impl std::fmt::Display for GameKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The number of prisoners of the switch riddle when a config names none.
pub const SWITCH_DEFAULT_AGENTS: usize = 3;

/// A fresh game of `kind` with episode limit `nsteps` and `agents` agents (only the switch
/// riddle has a choice; None = its default of 3). Call [`Game::reset`] before use.
pub fn make_game_with_agents(
    kind: GameKind,
    nsteps: usize,
    agents: Option<usize>,
) -> Box<dyn Game> {
    match kind {
        GameKind::Switch => Box::new(Switch::new(agents.unwrap_or(SWITCH_DEFAULT_AGENTS), nsteps)),
        other => make_game(other, nsteps),
    }
}

/// A fresh game of `kind` with episode limit `nsteps`, `agents` agents (the switch riddle
/// only, as in [`make_game_with_agents`]) and `extra_tiles` tiles in front of every lever (the
/// waiting game only, [`Waiting::with_extra_tiles`]; must be 0 for the others).
pub fn make_game_with_options(
    kind: GameKind,
    nsteps: usize,
    agents: Option<usize>,
    extra_tiles: usize,
) -> Box<dyn Game> {
    match kind {
        GameKind::Waiting => Box::new(Waiting::with_extra_tiles(nsteps, extra_tiles)),
        other => {
            assert_eq!(
                extra_tiles, 0,
                "extra_tiles is an option of the waiting game"
            );
            make_game_with_agents(other, nsteps, agents)
        }
    }
}

/// A fresh game of `kind` with episode limit `nsteps` (call [`Game::reset`] before use).
pub fn make_game(kind: GameKind, nsteps: usize) -> Box<dyn Game> {
    match kind {
        GameKind::Dlg => Box::new(Dlg::new(nsteps, true)),
        GameKind::NoLimit => Box::new(Dlg::new(nsteps, false)),
        GameKind::Memory => Box::new(Memory::new(nsteps)),
        GameKind::Waiting => Box::new(Waiting::new(nsteps)),
        GameKind::Upper => Box::new(Upper::new(nsteps)),
        GameKind::Lower => Box::new(Lower::new(nsteps)),
        GameKind::Switch => Box::new(Switch::new(SWITCH_DEFAULT_AGENTS, nsteps)),
    }
}

/// Lever positions of the DLG and the waiting game (docs/reference-code.md §1.2, §1.5): an index uniform in 0..4
/// picks from (2, 2, 3, 4), so P(2) = 0.5 and P(3) = P(4) = 0.25.
pub(crate) fn draw_dlg_lever(rng: &mut Rng) -> u32 {
    use rand::Rng as _;
    DLG_LEVERS[rng.random_range(0..DLG_LEVERS.len())]
}

/// The list a DLG lever is drawn from uniformly (docs/reference-code.md §1.2).
pub const DLG_LEVERS: [u32; 4] = [2, 2, 3, 4];

/// `(lever, probability)` of `draw_dlg_lever`, ascending by lever.
pub fn dlg_lever_distribution() -> Vec<(u32, f64)> {
    let mut out: Vec<(u32, f64)> = Vec::new();
    for &l in &DLG_LEVERS {
        match out.iter_mut().find(|(v, _)| *v == l) {
            Some((_, p)) => *p += 1.0 / DLG_LEVERS.len() as f64,
            None => out.push((l, 1.0 / DLG_LEVERS.len() as f64)),
        }
    }
    out.sort_by_key(|&(v, _)| v);
    out
}

/// The argument checks shared by every [`Game::step`]: buffer sizes, the episode limit and
/// legality of every action.
pub(crate) fn check_step<G: Game + ?Sized>(
    game: &G,
    actions: &[usize],
    rewards: &[f32],
    terminal: &[bool],
) {
    let n_agents = game.info().n_agents;
    let batch = game.batch();
    assert_eq!(
        actions.len(),
        batch * n_agents,
        "actions: [batch * n_agents]"
    );
    assert_eq!(
        rewards.len(),
        batch * n_agents,
        "rewards: [batch * n_agents]"
    );
    assert_eq!(terminal.len(), batch, "terminal: [batch]");
    assert!(
        game.step_count() <= game.info().nsteps,
        "{}: step {} is past the episode limit {}",
        game.info().name,
        game.step_count(),
        game.info().nsteps
    );
    for trial in 0..batch {
        for agent in 0..n_agents {
            let a = actions[trial * n_agents + agent];
            assert!(
                a < 8 && game.legal_actions(trial, agent) & (1 << a) != 0,
                "{}: illegal action {a} of agent {agent} in trial {trial} at step {}",
                game.info().name,
                game.step_count()
            );
        }
    }
}

/// The mask with exactly the actions `actions` legal.
pub(crate) const fn mask_of(actions: &[usize]) -> ActionMask {
    let mut m = 0;
    let mut i = 0;
    while i < actions.len() {
        m |= 1 << actions[i];
        i += 1;
    }
    m
}

/// Legal actions as indices.
pub fn mask_actions(mask: ActionMask) -> impl Iterator<Item = usize> {
    (0..8).filter(move |a| mask & (1 << a) != 0)
}
