//! The bookkeeping every batched game shares: per-agent lever and position vectors, per-trial
//! terminal flags and the step counter, with the reset and reward/terminal loop around them.
//! The rules themselves (legal actions, rewards, movement) stay in the game files.

use std::ops::Range;

/// The state of a batch of trials of `n_agents` agents each, all at the same step.
///
/// Per-agent vectors are laid out `[trial * n_agents + agent]`.
#[derive(Debug, Clone)]
pub(super) struct TrialState {
    n_agents: usize,
    step: usize,
    /// Lever positions (or values), `[trial * n_agents + agent]`.
    pub(super) levers: Vec<u32>,
    /// Tile numbers from 1, `[trial * n_agents + agent]`. Each game moves its agents itself.
    pub(super) positions: Vec<u32>,
    /// `[trial]`, sticky: once true stays true until the next [`TrialState::start`].
    terminal: Vec<bool>,
}

impl TrialState {
    /// An empty batch (0 trials) at step 1.
    pub(super) fn new(n_agents: usize) -> Self {
        Self {
            n_agents,
            step: 1,
            levers: Vec::new(),
            positions: Vec::new(),
            terminal: Vec::new(),
        }
    }

    /// Start fresh trials with the given levers `[trial * n_agents + agent]`: every agent on
    /// tile 1, no trial terminal, step counter 1.
    pub(super) fn start(&mut self, levers: impl IntoIterator<Item = u32>) {
        self.levers.clear();
        self.levers.extend(levers);
        let n = self.levers.len();
        self.positions.clear();
        self.positions.resize(n, 1);
        self.terminal.clear();
        self.terminal.resize(n / self.n_agents, false);
        self.step = 1;
    }

    /// Give every trial the levers of trial 0 (right after [`TrialState::start`]): the
    /// reference code's batch copies (docs/reference-code.md §5.1).
    pub(super) fn copy_first_trial(&mut self) {
        let first = self.levers[..self.n_agents].to_vec();
        let batch = self.batch();
        self.start(
            first
                .iter()
                .copied()
                .cycle()
                .take(batch * self.n_agents)
                .collect::<Vec<_>>(),
        );
    }

    /// Number of trials.
    pub(super) fn batch(&self) -> usize {
        self.terminal.len()
    }

    /// The current step, counted from 1.
    pub(super) fn step(&self) -> usize {
        self.step
    }

    /// Whether `trial` has ended.
    pub(super) fn is_terminal(&self, trial: usize) -> bool {
        self.terminal[trial]
    }

    /// The index of `agent` of `trial` in the per-agent vectors.
    pub(super) fn index(&self, trial: usize, agent: usize) -> usize {
        trial * self.n_agents + agent
    }

    /// The indices of all agents of `trial` in the per-agent vectors (and in `actions`).
    pub(super) fn agents(&self, trial: usize) -> Range<usize> {
        trial * self.n_agents..(trial + 1) * self.n_agents
    }

    pub(super) fn lever(&self, trial: usize, agent: usize) -> u32 {
        self.levers[self.index(trial, agent)]
    }

    pub(super) fn position(&self, trial: usize, agent: usize) -> u32 {
        self.positions[self.index(trial, agent)]
    }

    /// Whether `agent` of `trial` stands on its lever.
    pub(super) fn on_lever(&self, trial: usize, agent: usize) -> bool {
        self.position(trial, agent) == self.lever(trial, agent)
    }

    /// The largest lever of `trial`.
    pub(super) fn max_lever(&self, trial: usize) -> u32 {
        self.levers[self.agents(trial)]
            .iter()
            .max()
            .copied()
            .unwrap_or(0)
    }

    /// How many agents of `trial` take `action` in the joint `actions` (same layout).
    pub(super) fn count_action(&self, actions: &[usize], trial: usize, action: usize) -> usize {
        actions[self.agents(trial)]
            .iter()
            .filter(|&&a| a == action)
            .count()
    }

    /// The observation (lever, position) of `agent` in `trial`.
    pub(super) fn observe_lever_position(&self, trial: usize, agent: usize, out: &mut [u32]) {
        out.copy_from_slice(&[self.lever(trial, agent), self.position(trial, agent)]);
    }

    /// Score the current step and advance the step counter.
    ///
    /// For every trial the rewards of its agents start at zero; a trial that is not yet
    /// terminal is scored by `rule(self, trial, trial_rewards)`, which writes the rewards of
    /// the trial's agents and returns whether the trial ends now. The episode limit `nsteps`
    /// ends every trial. `terminal[trial]` receives the (sticky) flag.
    pub(super) fn score_step(
        &mut self,
        nsteps: usize,
        rewards: &mut [f32],
        terminal: &mut [bool],
        mut rule: impl FnMut(&Self, usize, &mut [f32]) -> bool,
    ) {
        for b in 0..self.batch() {
            let r = &mut rewards[self.agents(b)];
            r.fill(0.0);
            if !self.terminal[b] {
                let ends = rule(self, b, r);
                self.terminal[b] = ends || self.step == nsteps;
            }
            terminal[b] = self.terminal[b];
        }
        self.step += 1;
    }
}
