//! Derived game c) "long-term communication test" (paper Table 1, reference-code spec section
//! 1.5, WaitingPlan): the game walks both agents to their levers, only the step-1 messages are
//! delivered (at step 2), and the agents must remember them to pull together at step max(L).

use super::{check_step, draw_dlg_lever, mask_of, ActionMask, Game, GameInfo};
use crate::rng::Rng;

const N_AGENTS: usize = 2;
const WAIT: usize = 0;
const PULL: usize = 1;
/// The largest lever position of the distribution (2, 2, 3, 4).
const MAX_LEVER: u32 = 4;

/// A batch of waiting-game trials.
#[derive(Debug, Clone)]
pub struct Waiting {
    info: GameInfo,
    step: usize,
    /// `[trial * 2 + agent]`
    levers: Vec<u32>,
    /// `[trial * 2 + agent]`, always min(step, lever).
    positions: Vec<u32>,
    /// `[trial]`
    terminal: Vec<bool>,
}

impl Waiting {
    /// An empty game (batch 0).
    pub fn new(nsteps: usize) -> Self {
        assert!(nsteps >= 1, "nsteps must be at least 1");
        // x = min(t, L) with t <= nsteps + 1 (the state after the last step is observed too).
        let max_x = (nsteps + 1).min(MAX_LEVER as usize);
        Self {
            info: GameInfo {
                name: "waiting",
                n_agents: N_AGENTS,
                n_actions: 2,
                action_names: &["wait", "pull"],
                communicates: true,
                nsteps,
                state_rows: vec![MAX_LEVER as usize + 1, max_x + 1],
                pull_action: Some(PULL),
            },
            step: 1,
            levers: Vec::new(),
            positions: Vec::new(),
            terminal: Vec::new(),
        }
    }

    /// A game reset to the given lever positions `[trial][agent]` (each in 2..=4).
    pub fn from_levers(nsteps: usize, levers: &[[u32; 2]]) -> Self {
        let mut game = Self::new(nsteps);
        game.reset_with_levers(levers);
        game
    }

    /// Start `levers.len()` fresh trials with the given lever positions `[trial][agent]`.
    pub fn reset_with_levers(&mut self, levers: &[[u32; 2]]) {
        assert!(
            levers.iter().flatten().all(|l| (2..=MAX_LEVER).contains(l)),
            "waiting-game levers lie in 2..=4"
        );
        self.levers = levers.iter().flatten().copied().collect();
        self.start();
    }

    /// The tile `agent` stands on in `trial`.
    pub fn position(&self, trial: usize, agent: usize) -> u32 {
        self.positions[trial * N_AGENTS + agent]
    }

    fn start(&mut self) {
        let n = self.levers.len();
        self.positions.clear();
        self.positions.resize(n, 1);
        self.terminal.clear();
        self.terminal.resize(n / N_AGENTS, false);
        self.step = 1;
    }
}

impl Game for Waiting {
    fn info(&self) -> &GameInfo {
        &self.info
    }

    fn reset(&mut self, batch: usize, rng: &mut Rng) {
        self.levers.clear();
        self.levers
            .extend((0..batch * N_AGENTS).map(|_| draw_dlg_lever(rng)));
        self.start();
    }

    fn batch(&self) -> usize {
        self.terminal.len()
    }

    fn step_count(&self) -> usize {
        self.step
    }

    fn observe(&self, trial: usize, agent: usize, out: &mut [u32]) {
        let k = trial * N_AGENTS + agent;
        out.copy_from_slice(&[self.levers[k], self.positions[k]]);
    }

    fn legal_actions(&self, trial: usize, agent: usize) -> ActionMask {
        let k = trial * N_AGENTS + agent;
        if self.positions[k] >= self.levers[k] {
            mask_of(&[WAIT, PULL])
        } else {
            mask_of(&[WAIT])
        }
    }

    fn comm_available(&self, _trial: usize, _receiver: usize) -> bool {
        // Only the step-1 messages are ever delivered, whatever the state.
        self.step == 2
    }

    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]) {
        check_step(self, actions, rewards, terminal);
        let t = self.step;
        for b in 0..self.batch() {
            let r = &mut rewards[b * N_AGENTS..(b + 1) * N_AGENTS];
            r.fill(0.0);
            if !self.terminal[b] {
                let agents = b * N_AGENTS..(b + 1) * N_AGENTS;
                let pulls = actions[agents.clone()]
                    .iter()
                    .filter(|&&a| a == PULL)
                    .count();
                if pulls == N_AGENTS {
                    r.fill(1.0);
                }
                // Both standing on their levers means t == max(L): the trial is cut there
                // (after the pull checks, so a joint pull at that step still pays).
                let both_on_levers = agents.clone().all(|k| self.positions[k] == self.levers[k]);
                self.terminal[b] = pulls > 0 || both_on_levers || t == self.info.nsteps;
            }
            terminal[b] = self.terminal[b];
        }
        self.step += 1;
        // The game walks every agent of every trial towards its lever, whatever the actions.
        for (x, &l) in self.positions.iter_mut().zip(&self.levers) {
            if *x < l {
                *x += 1;
            }
        }
    }

    fn is_terminal(&self, trial: usize) -> bool {
        self.terminal[trial]
    }

    fn lever(&self, trial: usize, agent: usize) -> u32 {
        self.levers[trial * N_AGENTS + agent]
    }

    fn earliest_joint_step(&self, trial: usize) -> usize {
        // No forced stay: agent i stands on its lever from step L_i on.
        let max = self.levers[trial * N_AGENTS..(trial + 1) * N_AGENTS]
            .iter()
            .max()
            .copied()
            .unwrap_or(0);
        max as usize
    }
}
