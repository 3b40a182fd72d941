//! The switch riddle of Foerster et al. 2016 (section 6.1), exactly as their reference code
//! implements it (dial-anchors section 2.1): n prisoners, one of them drawn uniformly into the
//! room each day; the visitor may say "tell" (+1 for everyone if all have visited, else -1) and
//! hears the 1-bit message of the previous day's visitor, possibly itself.

use rand::Rng as _;

use super::{check_step, mask_of, ActionMask, Game, GameInfo};
use crate::rng::Rng;

/// Do nothing (the only action outside the room).
pub const NONE: usize = 0;
/// Claim that every prisoner has been in the room; ends the trial.
pub const TELL: usize = 1;

/// The fewest and most prisoners the game supports (T = 4n - 6 must be at least 1; the
/// embedding of agent ids and the schedule are small either way).
pub const MIN_AGENTS: usize = 2;
pub const MAX_AGENTS: usize = 16;

/// The horizon of the DIAL paper: T = 4n - 6 days (6 for n = 3, 10 for n = 4).
pub const fn default_nsteps(n_agents: usize) -> usize {
    4 * n_agents - 6
}

/// A batch of switch-riddle trials.
#[derive(Debug, Clone)]
pub struct Switch {
    info: GameInfo,
    /// The visitor of every day: `[trial * nsteps + day - 1]`, fixed at reset.
    schedule: Vec<usize>,
    /// `[trial]`, sticky until the next reset.
    terminal: Vec<bool>,
    /// The current day, counted from 1.
    day: usize,
}

impl Switch {
    /// An empty game (batch 0) of `n_agents` prisoners over `nsteps` days.
    pub fn new(n_agents: usize, nsteps: usize) -> Self {
        assert!(
            (MIN_AGENTS..=MAX_AGENTS).contains(&n_agents),
            "the switch riddle has {MIN_AGENTS}..={MAX_AGENTS} agents"
        );
        assert!(nsteps >= 1, "nsteps must be at least 1");
        Self {
            info: GameInfo {
                name: "switch",
                n_agents,
                n_actions: 2,
                action_names: &["none", "tell"],
                communicates: true,
                nsteps,
                // 0 = outside the room, 1 = in the room.
                state_rows: vec![2],
                pull_action: None,
            },
            schedule: Vec::new(),
            terminal: Vec::new(),
            day: 1,
        }
    }

    /// A game reset to the given schedules `[trial][day - 1]` (each `nsteps` long).
    pub fn from_schedules(n_agents: usize, nsteps: usize, schedules: &[Vec<usize>]) -> Self {
        let mut game = Self::new(n_agents, nsteps);
        game.reset_with_schedules(schedules);
        game
    }

    /// Start `schedules.len()` fresh trials with the given visitors `[trial][day - 1]`.
    pub fn reset_with_schedules(&mut self, schedules: &[Vec<usize>]) {
        let (n, t) = (self.info.n_agents, self.info.nsteps);
        assert!(
            schedules
                .iter()
                .all(|s| s.len() == t && s.iter().all(|&a| a < n)),
            "a schedule names one of the {n} agents for each of the {t} days"
        );
        self.start(schedules.iter().flatten().copied());
    }

    fn start(&mut self, schedule: impl IntoIterator<Item = usize>) {
        self.schedule.clear();
        self.schedule.extend(schedule);
        self.terminal.clear();
        self.terminal
            .resize(self.schedule.len() / self.info.nsteps, false);
        self.day = 1;
    }

    /// The agent in the room of `trial` on `day` (1-based), None after the last day.
    pub fn visitor(&self, trial: usize, day: usize) -> Option<usize> {
        let t = self.info.nsteps;
        (1..=t)
            .contains(&day)
            .then(|| self.schedule[trial * t + day - 1])
    }

    /// Whether every agent has been in the room of `trial` on some day up to `day`.
    pub fn all_visited_by(&self, trial: usize, day: usize) -> bool {
        let t = self.info.nsteps;
        let days = &self.schedule[trial * t..trial * t + day.min(t)];
        (0..self.info.n_agents).all(|a| days.contains(&a))
    }

    fn in_room(&self, trial: usize, agent: usize) -> bool {
        self.visitor(trial, self.day) == Some(agent)
    }
}

impl Game for Switch {
    fn info(&self) -> &GameInfo {
        &self.info
    }

    fn reset(&mut self, batch: usize, rng: &mut Rng) {
        let n = self.info.n_agents;
        let draws: Vec<usize> = (0..batch * self.info.nsteps)
            .map(|_| rng.random_range(0..n))
            .collect();
        self.start(draws);
    }

    fn batch(&self) -> usize {
        self.terminal.len()
    }

    fn step_count(&self) -> usize {
        self.day
    }

    fn observe(&self, trial: usize, agent: usize, out: &mut [u32]) {
        out[0] = u32::from(self.in_room(trial, agent));
    }

    fn legal_actions(&self, trial: usize, agent: usize) -> ActionMask {
        if !self.terminal[trial] && self.in_room(trial, agent) {
            mask_of(&[NONE, TELL])
        } else {
            mask_of(&[NONE])
        }
    }

    fn comm_available(&self, trial: usize, receiver: usize) -> bool {
        self.message_sender(trial, receiver).is_some()
    }

    fn message_sender(&self, trial: usize, receiver: usize) -> Option<usize> {
        // Today's visitor hears yesterday's visitor; on day 1 nobody has switched yet.
        if self.day > 1 && self.in_room(trial, receiver) {
            self.visitor(trial, self.day - 1)
        } else {
            None
        }
    }

    fn step(&mut self, actions: &[usize], rewards: &mut [f32], terminal: &mut [bool]) {
        check_step(self, actions, rewards, terminal);
        let n = self.info.n_agents;
        for b in 0..self.batch() {
            let r = &mut rewards[b * n..(b + 1) * n];
            r.fill(0.0);
            if !self.terminal[b] {
                let visitor = self.visitor(b, self.day).expect("a day within the limit");
                if actions[b * n + visitor] == TELL {
                    r.fill(if self.all_visited_by(b, self.day) {
                        1.0
                    } else {
                        -1.0
                    });
                    self.terminal[b] = true;
                }
                self.terminal[b] |= self.day == self.info.nsteps;
            }
            terminal[b] = self.terminal[b];
        }
        self.day += 1;
    }

    fn is_terminal(&self, trial: usize) -> bool {
        self.terminal[trial]
    }

    /// The hidden information of a prisoner: the day of its first visit (0 = none).
    fn lever(&self, trial: usize, agent: usize) -> u32 {
        (1..=self.info.nsteps)
            .find(|&d| self.visitor(trial, d) == Some(agent))
            .map_or(0, |d| d as u32)
    }

    /// The first day on which a "tell" pays (everyone has visited), `nsteps + 1` if never.
    fn earliest_joint_step(&self, trial: usize) -> usize {
        (1..=self.info.nsteps)
            .find(|&d| self.all_visited_by(trial, d))
            .unwrap_or(self.info.nsteps + 1)
    }

    /// The "god" reward of the DIAL code: 1 if every prisoner appears in the schedule.
    fn oracle_return(&self, trial: usize) -> Option<f32> {
        Some(f32::from(u8::from(
            self.all_visited_by(trial, self.info.nsteps),
        )))
    }
}

/// P(every one of `n` agents appears in `m` uniform draws), by inclusion-exclusion.
pub fn prob_all_appear(n: usize, m: usize) -> f64 {
    let mut binom = 1f64; // C(n, k)
    let mut p = 0f64;
    for k in 0..=n {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        p += sign * binom * ((n - k) as f64 / n as f64).powi(m as i32);
        binom = binom * (n - k) as f64 / (k + 1) as f64;
    }
    p
}

/// The expected oracle reward of `n` agents over `nsteps` days: P(everyone visits).
pub fn oracle_mean(n: usize, nsteps: usize) -> f64 {
    prob_all_appear(n, nsteps)
}

/// The no-communication rule of dial-anchors section 2.1: nobody tells before the last day;
/// the last day's visitor tells iff, given how many of the other days it spent in the room
/// itself, it is more likely than not that all the others have visited. Returns its expected
/// (raw reward, reward divided by the expected oracle reward): 0.527 / 0.711 for n = 3 and
/// 0.572 / 0.732 for n = 4. A learned protocol must beat it to show communication.
pub fn no_comm_floor(n: usize, nsteps: usize) -> (f64, f64) {
    let others = n - 1;
    let q = 1.0 / n as f64;
    let mut reward = 0f64;
    let mut binom = 1f64; // C(nsteps - 1, k)
    for k in 0..nsteps {
        // k of the other nsteps - 1 days in the room itself; the rest went to the others.
        let p_k = binom * q.powi(k as i32) * (1.0 - q).powi((nsteps - 1 - k) as i32);
        let p_all = prob_all_appear(others, nsteps - 1 - k);
        if p_all > 0.5 {
            reward += p_k * (2.0 * p_all - 1.0);
        }
        binom = binom * (nsteps - 1 - k) as f64 / (k + 1) as f64;
    }
    (reward, reward / oracle_mean(n, nsteps))
}
