//! Derived game b) "single-agent memory test" (paper Table 1, reference-code spec section 1.3,
//! SingleLeverPlan): one agent sees its lever position only while on tile 1 and must remember it
//! to pull there; the reward 1/(t - L + 1) falls with every step of delay.

use super::{check_step, mask_of, ActionMask, Game, GameInfo};
use crate::rng::Rng;
use rand::Rng as _;

const STAY: usize = 0;
const FORWARD: usize = 1;
const BACKWARD: usize = 2;
const PULL: usize = 3;
const MIN_LEVER: u32 = 2;
const MAX_LEVER: u32 = 6;
/// The lever column's value when the agent is off tile 1.
const HIDDEN: u32 = 1;

/// A batch of memory-game trials (one agent each).
#[derive(Debug, Clone)]
pub struct Memory {
    info: GameInfo,
    step: usize,
    /// `[trial]`
    levers: Vec<u32>,
    /// `[trial]`, tile numbers from 1.
    positions: Vec<u32>,
    /// `[trial]`
    terminal: Vec<bool>,
}

impl Memory {
    /// An empty game (batch 0).
    pub fn new(nsteps: usize) -> Self {
        assert!(nsteps >= 1, "nsteps must be at least 1");
        Self {
            info: GameInfo {
                name: "memory",
                n_agents: 1,
                n_actions: 4,
                action_names: &["stay", "forward", "backward", "pull"],
                communicates: false,
                nsteps,
                // Forward is legal from step 1 and t <= nsteps + 1, so x <= nsteps + 1.
                state_rows: vec![MAX_LEVER as usize + 1, nsteps + 2],
                pull_action: Some(PULL),
            },
            step: 1,
            levers: Vec::new(),
            positions: Vec::new(),
            terminal: Vec::new(),
        }
    }

    /// A game reset to the given lever positions `[trial]` (each in 2..=6).
    pub fn from_levers(nsteps: usize, levers: &[u32]) -> Self {
        let mut game = Self::new(nsteps);
        game.reset_with_levers(levers);
        game
    }

    /// Start `levers.len()` fresh trials with the given lever positions.
    pub fn reset_with_levers(&mut self, levers: &[u32]) {
        assert!(
            levers.iter().all(|l| (MIN_LEVER..=MAX_LEVER).contains(l)),
            "memory-game levers lie in 2..=6"
        );
        self.levers = levers.to_vec();
        self.start();
    }

    /// The tile the agent stands on in `trial`.
    pub fn position(&self, trial: usize) -> u32 {
        self.positions[trial]
    }

    fn start(&mut self) {
        let n = self.levers.len();
        self.positions.clear();
        self.positions.resize(n, 1);
        self.terminal.clear();
        self.terminal.resize(n, false);
        self.step = 1;
    }
}

impl Game for Memory {
    fn info(&self) -> &GameInfo {
        &self.info
    }

    fn reset(&mut self, batch: usize, rng: &mut Rng) {
        self.levers.clear();
        self.levers
            .extend((0..batch).map(|_| rng.random_range(MIN_LEVER..=MAX_LEVER)));
        self.start();
    }

    fn batch(&self) -> usize {
        self.terminal.len()
    }

    fn step_count(&self) -> usize {
        self.step
    }

    fn observe(&self, trial: usize, _agent: usize, out: &mut [u32]) {
        let x = self.positions[trial];
        let lever = if x == 1 { self.levers[trial] } else { HIDDEN };
        out.copy_from_slice(&[lever, x]);
    }

    fn legal_actions(&self, trial: usize, _agent: usize) -> ActionMask {
        if self.positions[trial] == self.levers[trial] {
            mask_of(&[STAY, FORWARD, BACKWARD, PULL])
        } else {
            mask_of(&[STAY, FORWARD, BACKWARD])
        }
    }

    fn comm_available(&self, _trial: usize, _receiver: usize) -> bool {
        false
    }

    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]) {
        check_step(self, actions, rewards, terminal);
        let t = self.step;
        for b in 0..self.batch() {
            rewards[b] = 0.0;
            if !self.terminal[b] {
                if actions[b] == PULL {
                    // Pull is legal only on the lever, which is reached at step L at the
                    // earliest, so the denominator is at least 1.
                    rewards[b] = 1.0 / (t as f32 - self.levers[b] as f32 + 1.0);
                }
                self.terminal[b] = actions[b] == PULL || t == self.info.nsteps;
            }
            terminal[b] = self.terminal[b];
        }
        self.step += 1;
        // Every trial moves, terminal or not.
        for (x, &a) in self.positions.iter_mut().zip(actions) {
            match a {
                FORWARD => *x += 1,
                BACKWARD if *x > 1 => *x -= 1,
                _ => {}
            }
        }
    }

    fn is_terminal(&self, trial: usize) -> bool {
        self.terminal[trial]
    }

    fn lever(&self, trial: usize, _agent: usize) -> u32 {
        self.levers[trial]
    }

    fn earliest_joint_step(&self, trial: usize) -> usize {
        // Walking straight reaches lever L at step L.
        self.levers[trial] as usize
    }
}
