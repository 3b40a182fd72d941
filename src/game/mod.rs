//! The Dungeon Lever Game family (paper section 4.1, reference-code spec section 1), batched over
//! independent trials. Every game implements [`Game`]; the trainer never looks inside a game.
//!
//! Conventions: steps are counted from 1 as in the paper; actions are 0-based indices
//! (the spec's action k is our k - 1); agents are 0-based (spec agent 1 = our agent 0).
//! The other agent of a two-agent game is the only possible sender of a message.

use crate::rng::Rng;

mod dlg;
mod lower;
mod memory;
mod upper;
mod waiting;

pub use dlg::Dlg;
pub use lower::Lower;
pub use memory::Memory;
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
    /// stores the answer with the episode (never re-evaluates it later, spec 9.1).
    fn comm_available(&self, trial: usize, receiver: usize) -> bool;

    /// Apply one joint action: `actions[trial * n_agents + agent]`. Writes the reward of this
    /// step to `rewards` (same layout) and sets `terminal[trial]` (sticky: once true stays true;
    /// rewards after a trial's terminal step are zero). Advances the step counter.
    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]);

    /// Whether `trial` has ended.
    fn is_terminal(&self, trial: usize) -> bool;

    /// The lever position of `agent` in `trial` (the hidden information agents must share).
    fn lever(&self, trial: usize, agent: usize) -> u32;

    /// The earliest step of a joint pull in `trial` (`getEarliest` of the spec, section 5.1).
    fn earliest_joint_step(&self, trial: usize) -> usize;

    /// The expert's action (spec 1.2 / 1.4) in the current state, where the game has one.
    fn expert_action(&self, _trial: usize, _agent: usize) -> Option<usize> {
        None
    }
}

/// Legal actions as indices.
pub fn mask_actions(mask: ActionMask) -> impl Iterator<Item = usize> {
    (0..8).filter(move |a| mask & (1 << a) != 0)
}
