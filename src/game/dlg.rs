//! The Dungeon Lever Game (paper section 4.1) and derived game a) "no limit to communication"
//! (docs/reference-code.md §1.2, SimplePlan). Two agents must pull their hidden levers together
//! at the earliest possible step; in the DLG they can only talk while both still stand on tile 1.

use super::batch::TrialState;
use super::{check_step, draw_dlg_lever, mask_of, ActionMask, Game, GameInfo};
use crate::rng::Rng;

const N_AGENTS: usize = 2;
const STAY: usize = 0;
const FORWARD: usize = 1;
const PULL: usize = 2;
/// The largest lever position of the distribution (2, 2, 3, 4).
const MAX_LEVER: u32 = 4;

/// A batch of DLG (`comm_limited`) or no-limit trials.
#[derive(Debug, Clone)]
pub struct Dlg {
    info: GameInfo,
    comm_limited: bool,
    /// Levers and positions (tile numbers from 1) of both agents, terminal flags, step.
    trials: TrialState,
}

impl Dlg {
    /// An empty game (batch 0); `comm_limited` selects the DLG (true) or game a) (false).
    pub fn new(nsteps: usize, comm_limited: bool) -> Self {
        assert!(nsteps >= 1, "nsteps must be at least 1");
        Self {
            info: GameInfo {
                name: if comm_limited { "dlg" } else { "no-limit" },
                n_agents: N_AGENTS,
                n_actions: 3,
                action_names: &["stay", "forward", "pull"],
                communicates: true,
                nsteps,
                // The forced stay at step 1 means x <= max(1, t - 1), and t <= nsteps + 1
                // (the state after the last step is observed too), so x <= nsteps.
                state_rows: vec![MAX_LEVER as usize + 1, nsteps + 1],
                pull_action: Some(PULL),
            },
            comm_limited,
            trials: TrialState::new(N_AGENTS),
        }
    }

    /// A game reset to the given lever positions `[trial][agent]` (each in 2..=4).
    pub fn from_levers(nsteps: usize, comm_limited: bool, levers: &[[u32; 2]]) -> Self {
        let mut game = Self::new(nsteps, comm_limited);
        game.reset_with_levers(levers);
        game
    }

    /// Start `levers.len()` fresh trials with the given lever positions `[trial][agent]`.
    pub fn reset_with_levers(&mut self, levers: &[[u32; 2]]) {
        assert!(
            levers.iter().flatten().all(|l| (2..=MAX_LEVER).contains(l)),
            "DLG levers lie in 2..=4"
        );
        self.trials.start(levers.iter().flatten().copied());
    }

    /// Whether messages are limited to tile 1 (the DLG) or not (game a).
    pub fn comm_limited(&self) -> bool {
        self.comm_limited
    }

    /// The tile `agent` stands on in `trial`.
    pub fn position(&self, trial: usize, agent: usize) -> u32 {
        self.trials.position(trial, agent)
    }

    /// The expert's message symbol (RIAL comm action of docs/reference-code.md §1.2 made 0-based): L - 2, i.e.
    /// 0, 1, 2 for lever 2, 3, 4. Emitted at every step, for imitation.
    pub fn expert_message(&self, trial: usize, agent: usize) -> usize {
        (self.lever(trial, agent) - 2) as usize
    }

    /// Both agents of `trial` stand on tile 1 now.
    fn comm_available_now(&self, trial: usize, _receiver: usize) -> bool {
        self.trials.positions[self.trials.agents(trial)]
            .iter()
            .all(|&x| x == 1)
    }
}

/// The forced stay at step 1 delays arrival at lever L to step L + 1.
fn earliest_joint_step(trials: &TrialState, trial: usize) -> usize {
    trials.max_lever(trial) as usize + 1
}

impl Game for Dlg {
    fn info(&self) -> &GameInfo {
        &self.info
    }

    fn reset(&mut self, batch: usize, rng: &mut Rng) {
        self.trials
            .start((0..batch * N_AGENTS).map(|_| draw_dlg_lever(rng)));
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
        if self.trials.on_lever(trial, agent) {
            mask_of(&[STAY, FORWARD, PULL])
        } else if self.trials.step() == 1 {
            // Forced stay so that the step-1 messages reach both agents on tile 1.
            mask_of(&[STAY])
        } else {
            mask_of(&[STAY, FORWARD])
        }
    }

    fn comm_available(&self, trial: usize, receiver: usize) -> bool {
        self.trials.step() > 1 && (!self.comm_limited || self.comm_available_now(trial, receiver))
    }

    /// The reference code re-evaluates `getCommLimited` on the final positions in the backward
    /// pass (docs/reference-code.md §9.1): a gradient survives only where both agents are still on tile 1.
    fn comm_available_paper(&self, trial: usize, receiver: usize, _step: usize) -> bool {
        !self.comm_limited || self.comm_available_now(trial, receiver)
    }

    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]) {
        check_step(self, actions, rewards, terminal);
        self.trials
            .score_step(self.info.nsteps, rewards, terminal, |trials, b, r| {
                let pulls = trials.count_action(actions, b, PULL);
                if pulls == N_AGENTS {
                    r.fill(1.0);
                }
                // Any pull ends the trial; so does the earliest joint step (checked after the
                // pulls, so a joint pull at that step still pays) and the episode limit.
                pulls > 0 || trials.step() == earliest_joint_step(trials, b)
            });
        // Every trial moves, terminal or not (docs/reference-code.md §1.2).
        for (x, &a) in self.trials.positions.iter_mut().zip(actions) {
            if a == FORWARD {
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
        earliest_joint_step(&self.trials, trial)
    }

    fn expert_action(&self, trial: usize, agent: usize) -> Option<usize> {
        let (x, l) = (
            self.trials.position(trial, agent),
            self.trials.lever(trial, agent),
        );
        Some(if self.trials.step() == 1 || x > l {
            STAY
        } else if x < l {
            FORWARD
        } else if self.trials.on_lever(trial, 1 - agent) {
            PULL
        } else {
            // Wait at the lever for the other agent.
            STAY
        })
    }

    fn expert_message(&self, trial: usize, agent: usize) -> Option<usize> {
        Some(Dlg::expert_message(self, trial, agent))
    }

    fn lever_distribution(&self) -> Option<Vec<(u32, f64)>> {
        Some(super::dlg_lever_distribution())
    }
}
