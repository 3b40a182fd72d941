//! Derived game c) "long-term communication test" (paper Table 1, docs/reference-code.md
//! §1.5, WaitingPlan): the game walks both agents to their levers, only the step-1 messages are
//! delivered (at step 2), and the agents must remember them to pull together at step max(L).
//!
//! `extra_tiles` k lengthens the walk (the lag sweep of `dlg-analyze gradflow`): every lever
//! stands k tiles further, so the message still goes out at step 1 but the earliest joint pull
//! comes k steps later; with k = 0 it is the game of the reference code.

use super::batch::TrialState;
use super::{check_step, draw_dlg_lever, mask_of, ActionMask, Game, GameInfo};
use crate::rng::Rng;

const N_AGENTS: usize = 2;
const WAIT: usize = 0;
const PULL: usize = 1;
/// The smallest and largest lever positions of the distribution (2, 2, 3, 4), before the
/// extra tiles.
const MIN_LEVER: u32 = 2;
const MAX_LEVER: u32 = 4;

/// A batch of waiting-game trials.
#[derive(Debug, Clone)]
pub struct Waiting {
    info: GameInfo,
    /// Levers and positions (always min(step, lever)) of both agents, terminal flags, step.
    trials: TrialState,
    /// Tiles added in front of every lever.
    extra_tiles: u32,
}

impl Waiting {
    /// An empty game (batch 0).
    pub fn new(nsteps: usize) -> Self {
        Self::with_extra_tiles(nsteps, 0)
    }

    /// An empty game (batch 0) whose levers stand `extra_tiles` tiles further than the
    /// reference's (each in (2..=4) + extra_tiles). `nsteps` is the episode limit as played:
    /// a config adds the extra tiles to its own limit (`Config::nsteps`).
    pub fn with_extra_tiles(nsteps: usize, extra_tiles: usize) -> Self {
        assert!(nsteps >= 1, "nsteps must be at least 1");
        let extra_tiles = u32::try_from(extra_tiles).expect("extra_tiles fits u32");
        let max_lever = MAX_LEVER + extra_tiles;
        // x = min(t, L) with t <= nsteps + 1 (the state after the last step is observed too).
        let max_x = (nsteps + 1).min(max_lever as usize);
        Self {
            info: GameInfo {
                name: "waiting",
                n_agents: N_AGENTS,
                n_actions: 2,
                action_names: &["wait", "pull"],
                communicates: true,
                nsteps,
                state_rows: vec![max_lever as usize + 1, max_x + 1],
                pull_action: Some(PULL),
            },
            trials: TrialState::new(N_AGENTS),
            extra_tiles,
        }
    }

    /// A game reset to the given lever positions `[trial][agent]` (each in 2..=4).
    pub fn from_levers(nsteps: usize, levers: &[[u32; 2]]) -> Self {
        let mut game = Self::new(nsteps);
        game.reset_with_levers(levers);
        game
    }

    /// The tiles added in front of every lever.
    pub fn extra_tiles(&self) -> usize {
        self.extra_tiles as usize
    }

    /// Start `levers.len()` fresh trials with the given lever positions `[trial][agent]`
    /// (each in (2..=4) + extra tiles: the positions as played).
    pub fn reset_with_levers(&mut self, levers: &[[u32; 2]]) {
        let range = MIN_LEVER + self.extra_tiles..=MAX_LEVER + self.extra_tiles;
        assert!(
            levers.iter().flatten().all(|l| range.contains(l)),
            "waiting-game levers lie in {range:?}"
        );
        self.trials.start(levers.iter().flatten().copied());
    }

    /// The tile `agent` stands on in `trial`.
    pub fn position(&self, trial: usize, agent: usize) -> u32 {
        self.trials.position(trial, agent)
    }
}

impl Game for Waiting {
    fn info(&self) -> &GameInfo {
        &self.info
    }

    fn reset(&mut self, batch: usize, rng: &mut Rng) {
        let k = self.extra_tiles;
        self.trials
            .start((0..batch * N_AGENTS).map(|_| draw_dlg_lever(rng) + k));
    }

    fn copy_first_trial(&mut self) -> bool {
        self.trials.copy_first_trial();
        true
    }

    fn batch(&self) -> usize {
        self.trials.batch()
    }

    fn step_count(&self) -> usize {
        self.trials.step()
    }

    fn observe(&self, trial: usize, agent: usize, out: &mut [u32]) {
        self.trials.observe_lever_position(trial, agent, out);
    }

    fn legal_actions(&self, trial: usize, agent: usize) -> ActionMask {
        if self.trials.position(trial, agent) >= self.trials.lever(trial, agent) {
            mask_of(&[WAIT, PULL])
        } else {
            mask_of(&[WAIT])
        }
    }

    fn comm_available(&self, _trial: usize, _receiver: usize) -> bool {
        // Only the step-1 messages are ever delivered, whatever the state.
        self.trials.step() == 2
    }

    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]) {
        check_step(self, actions, rewards, terminal);
        self.trials
            .score_step(self.info.nsteps, rewards, terminal, |trials, b, r| {
                let pulls = trials.count_action(actions, b, PULL);
                if pulls == N_AGENTS {
                    r.fill(1.0);
                }
                // Both standing on their levers means t == max(L): the trial is cut there
                // (after the pull checks, so a joint pull at that step still pays).
                let both_on_levers = (0..N_AGENTS).all(|i| trials.on_lever(b, i));
                pulls > 0 || both_on_levers
            });
        // The game walks every agent of every trial towards its lever, whatever the actions.
        let trials = &mut self.trials;
        for (x, &l) in trials.positions.iter_mut().zip(&trials.levers) {
            if *x < l {
                *x += 1;
            }
        }
    }

    fn is_terminal(&self, trial: usize) -> bool {
        self.trials.is_terminal(trial)
    }

    fn lever(&self, trial: usize, agent: usize) -> u32 {
        self.trials.lever(trial, agent)
    }

    fn earliest_joint_step(&self, trial: usize) -> usize {
        // No forced stay: agent i stands on its lever from step L_i on.
        self.trials.max_lever(trial) as usize
    }
}
