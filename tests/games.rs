//! Every rule of the game family (docs/reference-code.md §1.2-1.6), checked against
//! expectations derived from docs/reference-code.md by hand: scripted episodes with known outcomes, and
//! independent per-trial reference models played against the batched games under random legal play.

use approx::assert_relative_eq;
use dlg_analyze::game::*;
use dlg_analyze::rng::{rng_for, Rng};
use proptest::prelude::*;
use rand::Rng as _;

// ---------------------------------------------------------------------------------------------
// Helpers

fn rng(seed: u64) -> Rng {
    rng_for(seed, 0)
}

fn legal(g: &dyn Game, trial: usize, agent: usize) -> Vec<usize> {
    mask_actions(g.legal_actions(trial, agent)).collect()
}

fn obs(g: &dyn Game, trial: usize, agent: usize) -> Vec<u32> {
    let mut out = vec![u32::MAX; g.info().state_rows.len()];
    g.observe(trial, agent, &mut out);
    out
}

/// One step; the buffers start poisoned so that the game must overwrite every entry.
fn step(g: &mut dyn Game, actions: &[usize]) -> (Vec<f32>, Vec<bool>) {
    let mut rewards = vec![f32::NAN; g.batch() * g.info().n_agents];
    let mut terminal = vec![false; g.batch()];
    g.step(actions, &mut rewards, &mut terminal);
    (rewards, terminal)
}

/// Play a one-trial game by a script of joint actions; returns (rewards, terminal) per step.
fn play(g: &mut dyn Game, script: &[&[usize]]) -> Vec<(Vec<f32>, bool)> {
    script
        .iter()
        .map(|a| {
            let (r, t) = step(g, a);
            (r, t[0])
        })
        .collect()
}

fn chi_square(counts: &[usize], probs: &[f64]) -> f64 {
    let n: usize = counts.iter().sum();
    counts
        .iter()
        .zip(probs)
        .map(|(&c, &p)| {
            let e = p * n as f64;
            (c as f64 - e).powi(2) / e
        })
        .sum()
}

/// Far above the 1e-6 quantile of chi-square with <= 8 degrees of freedom (41.3), far below what
/// any wrong distribution gives with tens of thousands of draws.
const CHI_LIMIT: f64 = 45.0;
const DRAWS: usize = 40_000;

// Action names of each game (0-based; the reference code's action k is k - 1 here).
const STAY: usize = 0;
const FORWARD: usize = 1;
const DLG_PULL: usize = 2;
const WAIT: usize = 0;
const WAIT_PULL: usize = 1;
const BACKWARD: usize = 2;
const MEM_PULL: usize = 3;
const LOW_PULL: usize = 2;

// ---------------------------------------------------------------------------------------------
// Independent per-trial reference models, written from the reference code's rules.

trait Reference {
    fn legal(&self, agent: usize) -> Vec<usize>;
    fn comm(&self, receiver: usize) -> bool;
    fn obs(&self, agent: usize) -> Vec<u32>;
    fn expert(&self, _agent: usize) -> Option<usize> {
        None
    }
    fn terminal(&self) -> bool;
    /// Rewards of this step, per agent.
    fn step(&mut self, actions: &[usize]) -> Vec<f32>;
}

struct RefDlg {
    nsteps: usize,
    limited: bool,
    t: usize,
    l: [u32; 2],
    x: [u32; 2],
    done: bool,
}

impl Reference for RefDlg {
    fn legal(&self, i: usize) -> Vec<usize> {
        if self.x[i] == self.l[i] {
            vec![STAY, FORWARD, DLG_PULL]
        } else if self.t == 1 {
            vec![STAY]
        } else {
            vec![STAY, FORWARD]
        }
    }
    fn comm(&self, _i: usize) -> bool {
        self.t > 1 && (!self.limited || self.x == [1, 1])
    }
    fn obs(&self, i: usize) -> Vec<u32> {
        vec![self.l[i], self.x[i]]
    }
    fn expert(&self, i: usize) -> Option<usize> {
        let o = 1 - i;
        Some(if self.t == 1 {
            STAY
        } else if self.x[i] < self.l[i] {
            FORWARD
        } else if self.x[i] > self.l[i] {
            STAY
        } else if self.x[o] == self.l[o] {
            DLG_PULL
        } else {
            STAY
        })
    }
    fn terminal(&self) -> bool {
        self.done
    }
    fn step(&mut self, a: &[usize]) -> Vec<f32> {
        let mut r = vec![0.0; 2];
        if !self.done {
            match (a[0] == DLG_PULL, a[1] == DLG_PULL) {
                (true, true) => {
                    r = vec![1.0; 2];
                    self.done = true;
                }
                (true, false) | (false, true) => self.done = true,
                _ => {}
            }
            if self.t == self.l[0].max(self.l[1]) as usize + 1 || self.t == self.nsteps {
                self.done = true;
            }
        }
        self.t += 1;
        for (x, &a) in self.x.iter_mut().zip(a) {
            if a == FORWARD {
                *x += 1;
            }
        }
        r
    }
}

struct RefWaiting {
    nsteps: usize,
    t: usize,
    l: [u32; 2],
    done: bool,
}

impl RefWaiting {
    /// The game walks the agents: x = min(t, L).
    fn x(&self, i: usize) -> u32 {
        (self.t as u32).min(self.l[i])
    }
}

impl Reference for RefWaiting {
    fn legal(&self, i: usize) -> Vec<usize> {
        if self.x(i) >= self.l[i] {
            vec![WAIT, WAIT_PULL]
        } else {
            vec![WAIT]
        }
    }
    fn comm(&self, _i: usize) -> bool {
        self.t == 2
    }
    fn obs(&self, i: usize) -> Vec<u32> {
        vec![self.l[i], self.x(i)]
    }
    fn terminal(&self) -> bool {
        self.done
    }
    fn step(&mut self, a: &[usize]) -> Vec<f32> {
        let mut r = vec![0.0; 2];
        if !self.done {
            let pulls = a.iter().filter(|&&a| a == WAIT_PULL).count();
            if pulls == 2 {
                r = vec![1.0; 2];
            }
            let m = self.l[0].max(self.l[1]) as usize;
            self.done = pulls > 0 || self.t >= m || self.t == self.nsteps;
        }
        self.t += 1;
        r
    }
}

struct RefMemory {
    nsteps: usize,
    t: usize,
    l: u32,
    x: u32,
    done: bool,
}

impl Reference for RefMemory {
    fn legal(&self, _i: usize) -> Vec<usize> {
        if self.x == self.l {
            vec![STAY, FORWARD, BACKWARD, MEM_PULL]
        } else {
            vec![STAY, FORWARD, BACKWARD]
        }
    }
    fn comm(&self, _i: usize) -> bool {
        false
    }
    fn obs(&self, _i: usize) -> Vec<u32> {
        vec![if self.x == 1 { self.l } else { 1 }, self.x]
    }
    fn terminal(&self) -> bool {
        self.done
    }
    fn step(&mut self, a: &[usize]) -> Vec<f32> {
        let mut r = 0.0;
        if !self.done {
            if a[0] == MEM_PULL {
                r = 1.0 / (self.t - self.l as usize + 1) as f32;
                self.done = true;
            }
            if self.t == self.nsteps {
                self.done = true;
            }
        }
        self.t += 1;
        match a[0] {
            FORWARD => self.x += 1,
            BACKWARD => self.x = (self.x - 1).max(1),
            _ => {}
        }
        vec![r]
    }
}

struct RefLower {
    nsteps: usize,
    t: usize,
    l: u32,
    g: u32,
    x: u32,
    done: bool,
}

impl Reference for RefLower {
    fn legal(&self, _i: usize) -> Vec<usize> {
        if self.x == self.l {
            vec![STAY, FORWARD, LOW_PULL]
        } else {
            vec![STAY, FORWARD]
        }
    }
    fn comm(&self, _i: usize) -> bool {
        false
    }
    fn obs(&self, _i: usize) -> Vec<u32> {
        vec![self.l, self.g, self.x]
    }
    fn expert(&self, _i: usize) -> Option<usize> {
        Some(if self.x < self.l {
            FORWARD
        } else if self.x > self.l {
            STAY
        } else if self.t == self.g as usize + 1 {
            LOW_PULL
        } else {
            STAY
        })
    }
    fn terminal(&self) -> bool {
        self.done
    }
    fn step(&mut self, a: &[usize]) -> Vec<f32> {
        let mut r = 0.0;
        if !self.done {
            if a[0] == LOW_PULL {
                if self.t == self.g as usize + 1 {
                    r = 1.0;
                }
                self.done = true;
            }
            if self.t == self.nsteps {
                self.done = true;
            }
        }
        self.t += 1;
        if a[0] == FORWARD {
            self.x += 1;
        }
        vec![r]
    }
}

struct RefUpper {
    nsteps: usize,
    t: usize,
    v: [u32; 2],
    done: bool,
}

impl Reference for RefUpper {
    fn legal(&self, _i: usize) -> Vec<usize> {
        if self.t == 1 {
            vec![0]
        } else {
            vec![0, 1, 2]
        }
    }
    fn comm(&self, _i: usize) -> bool {
        self.t == 2
    }
    fn obs(&self, i: usize) -> Vec<u32> {
        vec![self.v[i]]
    }
    fn terminal(&self) -> bool {
        self.done
    }
    fn step(&mut self, a: &[usize]) -> Vec<f32> {
        let mut r = vec![0.0; 2];
        if !self.done {
            let target = self.v[0].max(self.v[1]);
            if self.t == 2 && a.iter().all(|&a| a as u32 + 1 == target) {
                r = vec![1.0; 2];
            }
            self.done = self.t == self.nsteps;
        }
        self.t += 1;
        r
    }
}

/// Build the reference models of every trial of a freshly reset game.
fn references(kind: GameKind, g: &dyn Game, goals: &[u32]) -> Vec<Box<dyn Reference>> {
    let nsteps = g.info().nsteps;
    (0..g.batch())
        .map(|b| -> Box<dyn Reference> {
            let l2 = || [g.lever(b, 0), g.lever(b, 1)];
            match kind {
                GameKind::Dlg | GameKind::NoLimit => Box::new(RefDlg {
                    nsteps,
                    limited: kind == GameKind::Dlg,
                    t: 1,
                    l: l2(),
                    x: [1, 1],
                    done: false,
                }),
                GameKind::Waiting => Box::new(RefWaiting {
                    nsteps,
                    t: 1,
                    l: l2(),
                    done: false,
                }),
                GameKind::Upper => Box::new(RefUpper {
                    nsteps,
                    t: 1,
                    v: l2(),
                    done: false,
                }),
                GameKind::Memory => Box::new(RefMemory {
                    nsteps,
                    t: 1,
                    l: g.lever(b, 0),
                    x: 1,
                    done: false,
                }),
                GameKind::Lower => Box::new(RefLower {
                    nsteps,
                    t: 1,
                    l: g.lever(b, 0),
                    g: goals[b],
                    x: 1,
                    done: false,
                }),
                // Not in GameKind::ALL: its rules are checked in tests/switch.rs.
                GameKind::Switch => unreachable!("the switch riddle has its own tests"),
            }
        })
        .collect()
}

/// A game of `kind`, reset with `seed`, and the goals of a lower game (empty otherwise).
fn fresh(kind: GameKind, nsteps: usize, batch: usize, seed: u64) -> (Box<dyn Game>, Vec<u32>) {
    let mut r = rng(seed);
    if kind == GameKind::Lower {
        let mut g = Lower::new(nsteps);
        g.reset(batch, &mut r);
        let goals = (0..batch).map(|b| g.goal(b)).collect();
        (Box::new(g), goals)
    } else {
        let mut g = make_game(kind, nsteps);
        g.reset(batch, &mut r);
        (g, Vec::new())
    }
}

/// Play all `nsteps` steps with random legal actions (the expert's with probability
/// `expert_p`), checking every query and every outcome of the batched game against the
/// reference models, also after trials have ended.
fn check_against_references(kind: GameKind, nsteps: usize, batch: usize, seed: u64, expert_p: f64) {
    let (mut g, goals) = fresh(kind, nsteps, batch, seed);
    let mut refs = references(kind, g.as_ref(), &goals);
    let mut choose = rng_for(seed, 1);
    let n = g.info().n_agents;
    let rows = g.info().state_rows.clone();
    for t in 1..=nsteps + 1 {
        assert_eq!(g.step_count(), t);
        let mut actions = vec![0; batch * n];
        for (b, r) in refs.iter().enumerate() {
            assert_eq!(
                g.is_terminal(b),
                r.terminal(),
                "terminal, trial {b}, step {t}"
            );
            for i in 0..n {
                let o = obs(g.as_ref(), b, i);
                assert_eq!(o, r.obs(i), "observation, trial {b}, agent {i}, step {t}");
                assert!(o.iter().zip(&rows).all(|(&v, &k)| (v as usize) < k));
                assert_eq!(legal(g.as_ref(), b, i), r.legal(i), "legal, {b} {i} {t}");
                assert_eq!(g.comm_available(b, i), r.comm(i), "comm, {b} {i} {t}");
                assert_eq!(g.expert_action(b, i), r.expert(i), "expert, {b} {i} {t}");
                let l = r.legal(i);
                actions[b * n + i] = match r.expert(i) {
                    Some(a) if choose.random_bool(expert_p) => a,
                    _ => l[choose.random_range(0..l.len())],
                };
            }
        }
        if t > nsteps {
            break;
        }
        let (rewards, terminal) = step(g.as_mut(), &actions);
        for (b, r) in refs.iter_mut().enumerate() {
            let expected = r.step(&actions[b * n..(b + 1) * n]);
            for i in 0..n {
                assert_relative_eq!(rewards[b * n + i], expected[i]);
            }
            assert_eq!(
                terminal[b],
                r.terminal(),
                "terminal after step {t}, trial {b}"
            );
        }
    }
    // The episode limit ends every trial.
    assert!((0..batch).all(|b| g.is_terminal(b)));
}

fn kind_strategy() -> impl Strategy<Value = GameKind> {
    prop::sample::select(GameKind::ALL.to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// Every rule of every game at once, against the reference models.
    #[test]
    fn games_follow_the_reference_rules(
        kind in kind_strategy(),
        nsteps in 1usize..=10,
        batch in 1usize..=12,
        seed in any::<u64>(),
        expert_p in prop::sample::select(vec![0.0, 0.5, 0.9]),
    ) {
        check_against_references(kind, nsteps, batch, seed, expert_p);
    }

    /// DLG: pull is legal iff the agent stands on its lever; forward iff the step is past 1
    /// (or the agent is on its lever); stay always.
    #[test]
    fn dlg_pull_legal_iff_on_lever(seed in any::<u64>(), limited in any::<bool>(), nsteps in 1usize..=10) {
        let mut g = Dlg::new(nsteps, limited);
        g.reset(8, &mut rng(seed));
        let mut choose = rng_for(seed, 1);
        for _ in 0..nsteps {
            let mut actions = vec![0; 16];
            for b in 0..8 {
                for i in 0..2 {
                    let o = obs(&g, b, i);
                    let on_lever = o[1] == g.lever(b, i);
                    let m = g.legal_actions(b, i);
                    prop_assert_eq!(m & (1 << DLG_PULL) != 0, on_lever);
                    prop_assert_eq!(m & (1 << FORWARD) != 0, g.step_count() > 1 || on_lever);
                    prop_assert!(m & (1 << STAY) != 0);
                    let l = legal(&g, b, i);
                    actions[b * 2 + i] = l[choose.random_range(0..l.len())];
                }
            }
            step(&mut g, &actions);
        }
    }

    /// DLG: a message is delivered iff step > 1 and both agents stand on tile 1; without the
    /// limit iff step > 1.
    #[test]
    fn dlg_message_iff_both_on_tile_1(seed in any::<u64>(), nsteps in 1usize..=10) {
        let mut dlg = Dlg::new(nsteps, true);
        let mut free = Dlg::new(nsteps, false);
        dlg.reset(8, &mut rng(seed));
        free.reset(8, &mut rng(seed));
        let mut choose = rng_for(seed, 1);
        for _ in 0..nsteps {
            let t = dlg.step_count();
            let mut actions = vec![0; 16];
            for b in 0..8 {
                let both_on_1 = obs(&dlg, b, 0)[1] == 1 && obs(&dlg, b, 1)[1] == 1;
                for i in 0..2 {
                    prop_assert_eq!(dlg.comm_available(b, i), t > 1 && both_on_1);
                    prop_assert_eq!(free.comm_available(b, i), t > 1);
                    // Stay more often than not, so both often remain on tile 1 for a while.
                    let l = legal(&dlg, b, i);
                    actions[b * 2 + i] = if choose.random_bool(0.6) { STAY } else {
                        l[choose.random_range(0..l.len())]
                    };
                }
            }
            step(&mut dlg, &actions);
            step(&mut free, &actions);
        }
    }

    /// Observations always index the embedding tables, also after the last step.
    #[test]
    fn observations_below_state_rows(kind in kind_strategy(), nsteps in 1usize..=12, seed in any::<u64>()) {
        let (mut g, _) = fresh(kind, nsteps, 16, seed);
        let n = g.info().n_agents;
        let rows = g.info().state_rows.clone();
        let mut choose = rng_for(seed, 1);
        for t in 1..=nsteps + 1 {
            let mut actions = vec![0; 16 * n];
            for b in 0..16 {
                for i in 0..n {
                    let o = obs(g.as_ref(), b, i);
                    prop_assert_eq!(o.len(), rows.len());
                    for (v, k) in o.iter().zip(&rows) {
                        prop_assert!((*v as usize) < *k, "{:?} vs {:?}", o, rows);
                    }
                    // Prefer moving forward to push positions to their bound.
                    let l = legal(g.as_ref(), b, i);
                    actions[b * n + i] = if l.contains(&FORWARD) && choose.random_bool(0.8) {
                        FORWARD
                    } else {
                        l[choose.random_range(0..l.len())]
                    };
                }
            }
            if t <= nsteps {
                step(g.as_mut(), &actions);
            }
        }
    }

    /// Memory: a pull at step t pays exactly 1 / (t - L + 1), however the agent got there.
    #[test]
    fn memory_reward_is_one_over_delay(l in 2u32..=6, delays in prop::collection::vec(0usize..3, 0..4)) {
        // A long episode so that every detour fits (at most 6 + 5 steps before the pull).
        let mut g = Memory::from_levers(20, &[l]);
        let mut x = 1u32;
        // Detours (stay, forward + backward, backward on tile 1) before walking on.
        let mut script = Vec::new();
        for d in &delays {
            match d {
                0 => script.push(STAY),
                1 => { script.push(FORWARD); script.push(BACKWARD); }
                _ => script.push(BACKWARD),
            }
        }
        script.extend(std::iter::repeat_n(FORWARD, l as usize - 1));
        for &a in &script {
            let (r, term) = step(&mut g, &[a]);
            prop_assert_eq!(r[0], 0.0);
            prop_assert!(!term[0]);
            x = match a { FORWARD => x + 1, BACKWARD => (x - 1).max(1), _ => x };
        }
        prop_assert_eq!(x, l);
        let t = g.step_count();
        prop_assert_eq!(t, script.len() + 1);
        let (r, term) = step(&mut g, &[MEM_PULL]);
        assert_relative_eq!(r[0], 1.0 / (t as f32 - l as f32 + 1.0));
        prop_assert!(term[0]);
    }
}

// ---------------------------------------------------------------------------------------------
// GameKind, factory and static facts

#[test]
fn game_kinds_have_names_and_defaults() {
    let expected = [
        (GameKind::Dlg, "dlg", 8),
        (GameKind::NoLimit, "no-limit", 8),
        (GameKind::Memory, "memory", 10),
        (GameKind::Waiting, "waiting", 8),
        (GameKind::Upper, "upper", 2),
        (GameKind::Lower, "lower", 4),
    ];
    assert_eq!(GameKind::ALL.len(), expected.len());
    for (kind, name, nsteps) in expected {
        assert!(GameKind::ALL.contains(&kind));
        assert_eq!(kind.name(), name);
        assert_eq!(kind.to_string(), name);
        assert_eq!(kind.default_nsteps(), nsteps);
        assert_eq!(GameKind::parse(name), Some(kind));
        assert_eq!(serde_json::to_string(&kind).unwrap(), format!("\"{name}\""));
        assert_eq!(
            serde_json::from_str::<GameKind>(&format!("\"{name}\"")).unwrap(),
            kind
        );
        let g = make_game(kind, nsteps + 1);
        assert_eq!(g.info().name, name);
        assert_eq!(g.info().nsteps, nsteps + 1);
    }
    assert_eq!(GameKind::parse("hierarchy"), None);
    assert_eq!(GameKind::parse("DLG"), None);
}

#[test]
fn game_infos_match_the_spec() {
    // (kind, agents, actions, communicates, pull, state rows for nsteps = 7)
    let n = 7;
    type Facts = (GameKind, usize, usize, bool, Option<usize>, Vec<usize>);
    let expected: [Facts; 6] = [
        // L <= 4; x <= nsteps because of the forced first stay.
        (GameKind::Dlg, 2, 3, true, Some(2), vec![5, n + 1]),
        (GameKind::NoLimit, 2, 3, true, Some(2), vec![5, n + 1]),
        // L-or-1 <= 6; x <= nsteps + 1.
        (GameKind::Memory, 1, 4, false, Some(3), vec![7, n + 2]),
        // x = min(t, L) <= 4.
        (GameKind::Waiting, 2, 2, true, Some(1), vec![5, 5]),
        (GameKind::Upper, 2, 3, true, None, vec![4]),
        // L <= 4, g <= 3, x <= nsteps + 1.
        (GameKind::Lower, 1, 3, false, Some(2), vec![5, 4, n + 2]),
    ];
    for (kind, agents, actions, comm, pull, rows) in expected {
        let g = make_game(kind, n);
        let info = g.info();
        assert_eq!(info.n_agents, agents, "{kind}");
        assert_eq!(info.n_actions, actions, "{kind}");
        assert_eq!(info.action_names.len(), actions, "{kind}");
        assert_eq!(info.communicates, comm, "{kind}");
        assert_eq!(info.pull_action, pull, "{kind}");
        assert_eq!(info.state_rows, rows, "{kind}");
    }
    // Short waiting episodes never see x beyond nsteps + 1.
    assert_eq!(Waiting::new(1).info().state_rows, vec![5, 3]);
    assert_eq!(Waiting::new(2).info().state_rows, vec![5, 4]);
}

/// The state-row bounds are attained: an agent that always walks reaches them.
#[test]
fn state_rows_are_tight() {
    for n in 1..=10 {
        // DLG: forward from step 2 on reaches x = nsteps after the last step.
        for limited in [true, false] {
            let mut g = Dlg::from_levers(n, limited, &[[4, 4]]);
            step(&mut g, &[STAY, STAY]);
            for _ in 1..n {
                step(&mut g, &[FORWARD, FORWARD]);
            }
            assert_eq!(obs(&g, 0, 0), vec![4, n as u32]);
            assert_eq!(g.info().state_rows, vec![5, n + 1]);
        }
        // Waiting: x = min(nsteps + 1, 4) after the last step with L = 4.
        let mut g = Waiting::from_levers(n, &[[4, 4]]);
        for _ in 0..n {
            step(&mut g, &[WAIT, WAIT]);
        }
        let x = (n as u32 + 1).min(4);
        assert_eq!(obs(&g, 0, 1), vec![4, x]);
        assert_eq!(g.info().state_rows, vec![5, x as usize + 1]);
        // Memory: L = 6 shown on tile 1; forward from step 1 reaches x = nsteps + 1.
        let mut g = Memory::from_levers(n, &[6]);
        assert_eq!(obs(&g, 0, 0), vec![6, 1]);
        for _ in 0..n {
            step(&mut g, &[FORWARD]);
        }
        assert_eq!(obs(&g, 0, 0)[1], n as u32 + 1);
        assert_eq!(g.info().state_rows, vec![7, n + 2]);
        // Lower: L = 4, g = 3, x = nsteps + 1.
        let mut g = Lower::from_levers_goals(n, &[4], &[3]);
        for _ in 0..n {
            step(&mut g, &[FORWARD]);
        }
        assert_eq!(obs(&g, 0, 0), vec![4, 3, n as u32 + 1]);
        assert_eq!(g.info().state_rows, vec![5, 4, n + 2]);
    }
    let g = Upper::from_levers(2, &[[3, 1]]);
    assert_eq!(obs(&g, 0, 0), vec![3]);
    assert_eq!(g.info().state_rows, vec![4]);
}

// ---------------------------------------------------------------------------------------------
// Resets and lever distributions

#[test]
fn reset_starts_every_trial_on_tile_1_at_step_1() {
    for kind in GameKind::ALL {
        let (mut g, _) = fresh(kind, kind.default_nsteps(), 50, 3);
        // Play a little, then reset again: nothing of the old episode survives.
        let n = g.info().n_agents;
        step(g.as_mut(), &vec![0; 50 * n]);
        g.reset(30, &mut rng(4));
        assert_eq!(g.batch(), 30);
        assert_eq!(g.step_count(), 1);
        for b in 0..30 {
            assert!(!g.is_terminal(b));
            for i in 0..n {
                let o = obs(g.as_ref(), b, i);
                let l = g.lever(b, i);
                match kind {
                    GameKind::Dlg | GameKind::NoLimit | GameKind::Waiting => {
                        assert_eq!(o, vec![l, 1])
                    }
                    GameKind::Memory => assert_eq!(o, vec![l, 1]),
                    GameKind::Lower => assert_eq!((o[0], o[2]), (l, 1)),
                    GameKind::Upper => assert_eq!(o, vec![l]),
                    GameKind::Switch => unreachable!("not in GameKind::ALL"),
                }
            }
        }
    }
}

#[test]
fn reset_is_deterministic_under_a_seed() {
    let snapshot = |g: &dyn Game| -> Vec<Vec<u32>> {
        (0..g.batch())
            .flat_map(|b| (0..g.info().n_agents).map(move |i| (b, i)))
            .map(|(b, i)| {
                let mut o = obs(g, b, i);
                o.push(g.lever(b, i));
                o
            })
            .collect()
    };
    for kind in GameKind::ALL {
        let (a, _) = fresh(kind, kind.default_nsteps(), 64, 11);
        let (b, _) = fresh(kind, kind.default_nsteps(), 64, 11);
        let (c, _) = fresh(kind, kind.default_nsteps(), 64, 12);
        assert_eq!(snapshot(a.as_ref()), snapshot(b.as_ref()), "{kind}");
        assert_ne!(snapshot(a.as_ref()), snapshot(c.as_ref()), "{kind}");
    }
}

/// Counts of the values `lo..=hi` over `draws`.
fn histogram(values: impl Iterator<Item = u32>, lo: u32, hi: u32) -> Vec<usize> {
    let mut h = vec![0; (hi - lo + 1) as usize];
    for v in values {
        assert!((lo..=hi).contains(&v), "value {v} outside {lo}..={hi}");
        h[(v - lo) as usize] += 1;
    }
    h
}

#[test]
fn dlg_and_waiting_levers_are_2_2_3_4_independent_per_agent() {
    for kind in [GameKind::Dlg, GameKind::NoLimit, GameKind::Waiting] {
        let (g, _) = fresh(kind, 8, DRAWS, 21);
        for i in 0..2 {
            let h = histogram((0..DRAWS).map(|b| g.lever(b, i)), 2, 4);
            let chi = chi_square(&h, &[0.5, 0.25, 0.25]);
            assert!(chi < CHI_LIMIT, "{kind} agent {i}: {h:?} chi2 {chi}");
        }
        // Independence: the joint distribution is the product of the marginals.
        let p = [0.5, 0.25, 0.25];
        let joint = histogram(
            (0..DRAWS).map(|b| (g.lever(b, 0) - 2) * 3 + g.lever(b, 1) - 2),
            0,
            8,
        );
        let probs: Vec<f64> = (0..9).map(|k| p[k / 3] * p[k % 3]).collect();
        let chi = chi_square(&joint, &probs);
        assert!(chi < CHI_LIMIT, "{kind} joint: {joint:?} chi2 {chi}");
    }
}

#[test]
fn upper_lever_values_are_1_1_2_3() {
    let (g, _) = fresh(GameKind::Upper, 2, DRAWS, 22);
    for i in 0..2 {
        let h = histogram((0..DRAWS).map(|b| g.lever(b, i)), 1, 3);
        let chi = chi_square(&h, &[0.5, 0.25, 0.25]);
        assert!(chi < CHI_LIMIT, "agent {i}: {h:?} chi2 {chi}");
    }
    let joint = histogram(
        (0..DRAWS).map(|b| (g.lever(b, 0) - 1) * 3 + g.lever(b, 1) - 1),
        0,
        8,
    );
    let p = [0.5, 0.25, 0.25];
    let probs: Vec<f64> = (0..9).map(|k| p[k / 3] * p[k % 3]).collect();
    assert!(chi_square(&joint, &probs) < CHI_LIMIT, "{joint:?}");
}

#[test]
fn memory_levers_are_uniform_2_to_6() {
    let (g, _) = fresh(GameKind::Memory, 10, DRAWS, 23);
    let h = histogram((0..DRAWS).map(|b| g.lever(b, 0)), 2, 6);
    let chi = chi_square(&h, &[0.2; 5]);
    assert!(chi < CHI_LIMIT, "{h:?} chi2 {chi}");
}

#[test]
fn lower_levers_uniform_and_goals_uniform_in_feasible_range() {
    let mut g = Lower::new(4);
    g.reset(DRAWS, &mut rng(24));
    let h = histogram((0..DRAWS).map(|b| g.lever(b, 0)), 2, 4);
    assert!(chi_square(&h, &[1.0 / 3.0; 3]) < CHI_LIMIT, "{h:?}");
    for l in 2..=4u32 {
        let goals: Vec<u32> = (0..DRAWS)
            .filter(|&b| g.lever(b, 0) == l)
            .map(|b| g.goal(b))
            .collect();
        // g in L-1..=3, uniform.
        let h = histogram(goals.iter().copied(), l - 1, 3);
        let k = h.len();
        assert_eq!(k, 5 - l as usize);
        if k > 1 {
            let chi = chi_square(&h, &vec![1.0 / k as f64; k]);
            assert!(chi < CHI_LIMIT, "L = {l}: {h:?} chi2 {chi}");
        }
        // The goal is observed as the second component.
        for b in (0..DRAWS).filter(|&b| g.lever(b, 0) == l).take(20) {
            assert_eq!(obs(&g, b, 0), vec![l, g.goal(b), 1]);
        }
    }
}

#[test]
fn earliest_joint_steps() {
    let levers = [[2, 2], [2, 4], [3, 2], [4, 3]];
    let dlg = Dlg::from_levers(8, true, &levers);
    let free = Dlg::from_levers(8, false, &levers);
    let waiting = Waiting::from_levers(8, &levers);
    for (b, l) in levers.iter().enumerate() {
        let m = *l.iter().max().unwrap() as usize;
        assert_eq!(dlg.earliest_joint_step(b), m + 1);
        assert_eq!(free.earliest_joint_step(b), m + 1);
        assert_eq!(waiting.earliest_joint_step(b), m);
        assert_eq!(dlg.lever(b, 0), l[0]);
        assert_eq!(dlg.lever(b, 1), l[1]);
    }
    let upper = Upper::from_levers(2, &[[1, 3], [2, 2]]);
    assert_eq!(upper.earliest_joint_step(0), 2);
    assert_eq!(upper.earliest_joint_step(1), 2);
    assert_eq!(upper.lever(0, 1), 3);
    let memory = Memory::from_levers(10, &[2, 5, 6]);
    assert_eq!(
        (0..3)
            .map(|b| memory.earliest_joint_step(b))
            .collect::<Vec<_>>(),
        vec![2, 5, 6]
    );
    let lower = Lower::from_levers_goals(4, &[2, 2, 3, 4], &[1, 3, 2, 3]);
    assert_eq!(
        (0..4)
            .map(|b| lower.earliest_joint_step(b))
            .collect::<Vec<_>>(),
        vec![2, 4, 3, 4]
    );
}

// ---------------------------------------------------------------------------------------------
// DLG and no-limit (docs/reference-code.md §1.2)

/// Walk both agents straight to their levers (after the forced stay) and pull together at
/// step max(L) + 1.
fn dlg_optimal_script(l: [u32; 2]) -> Vec<[usize; 2]> {
    let m = l[0].max(l[1]) as usize + 1;
    (1..=m)
        .map(|t| {
            let mut a = [STAY; 2];
            for i in 0..2 {
                // At step t (>= 2) agent i stands on tile t - 1.
                if t == m {
                    a[i] = DLG_PULL;
                } else if t >= 2 && (t as u32 - 1) < l[i] {
                    a[i] = FORWARD;
                }
            }
            a
        })
        .collect()
}

#[test]
fn dlg_joint_pull_at_max_lever_plus_1_pays_both() {
    for limited in [true, false] {
        for l0 in 2..=4 {
            for l1 in 2..=4 {
                let mut g = Dlg::from_levers(8, limited, &[[l0, l1]]);
                let script = dlg_optimal_script([l0, l1]);
                let m = l0.max(l1) as usize + 1;
                for (k, a) in script.iter().enumerate() {
                    assert_eq!(g.step_count(), k + 1);
                    let (r, term) = step(&mut g, a);
                    if k + 1 < m {
                        assert_eq!((r, term[0]), (vec![0.0, 0.0], false), "step {}", k + 1);
                    } else {
                        assert_eq!((r, term[0]), (vec![1.0, 1.0], true), "{l0} {l1}");
                    }
                }
            }
        }
    }
}

#[test]
fn dlg_single_pull_ends_the_trial_with_nothing() {
    for limited in [true, false] {
        // Agent 0 pulls as soon as it arrives (step 3) while agent 1 walks on to lever 3.
        let mut g = Dlg::from_levers(8, limited, &[[2, 3]]);
        let out = play(
            &mut g,
            &[&[STAY, STAY], &[FORWARD, FORWARD], &[DLG_PULL, FORWARD]],
        );
        assert_eq!(out[2], (vec![0.0, 0.0], true));
        // Agent 1 pulls alone, even at the earliest joint step.
        let mut g = Dlg::from_levers(8, limited, &[[2, 2]]);
        let out = play(
            &mut g,
            &[&[STAY, STAY], &[FORWARD, FORWARD], &[STAY, DLG_PULL]],
        );
        assert_eq!(out[1], (vec![0.0, 0.0], false));
        assert_eq!(out[2], (vec![0.0, 0.0], true));
    }
}

#[test]
fn dlg_trial_ends_at_max_lever_plus_1_without_a_pull() {
    // L = (3, 2): M = 4. Agent 1 waits at its lever from step 3; nobody pulls at step 4.
    let mut g = Dlg::from_levers(8, true, &[[3, 2]]);
    let out = play(
        &mut g,
        &[
            &[STAY, STAY],
            &[FORWARD, FORWARD],
            &[FORWARD, STAY],
            &[STAY, STAY],
        ],
    );
    let terms: Vec<bool> = out.iter().map(|o| o.1).collect();
    assert_eq!(terms, vec![false, false, false, true]);
    assert!(out.iter().all(|o| o.0 == vec![0.0, 0.0]));
    // A joint pull after that step pays nothing and the trial stays ended.
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD, DLG_PULL]);
    assert_eq!(legal(&g, 0, 1), vec![STAY, FORWARD, DLG_PULL]);
    let (r, term) = step(&mut g, &[DLG_PULL, DLG_PULL]);
    assert_eq!((r, term[0]), (vec![0.0, 0.0], true));
}

#[test]
fn dlg_joint_pull_before_the_earliest_step_is_impossible() {
    // Both agents stand on their levers at step max(L) + 1 at the earliest, so a joint pull
    // cannot come early; walking with no pause is the only way to be there in time.
    for seed in 0..200 {
        let mut g = Dlg::new(8, true);
        g.reset(16, &mut rng(seed));
        let mut choose = rng_for(seed, 1);
        for _ in 0..8 {
            let t = g.step_count();
            let mut actions = vec![0; 32];
            for b in 0..16 {
                let both = (0..2).all(|i| legal(&g, b, i).contains(&DLG_PULL));
                if both {
                    assert!(t >= g.earliest_joint_step(b));
                }
                if both && !g.is_terminal(b) {
                    assert_eq!(t, g.earliest_joint_step(b));
                }
                for i in 0..2 {
                    let l = legal(&g, b, i);
                    actions[b * 2 + i] = if l.contains(&FORWARD) && choose.random_bool(0.7) {
                        FORWARD
                    } else {
                        l[choose.random_range(0..l.len())]
                    };
                }
            }
            step(&mut g, &actions);
        }
    }
}

#[test]
#[should_panic(expected = "illegal action")]
fn dlg_pull_off_the_lever_is_rejected() {
    let mut g = Dlg::from_levers(8, true, &[[2, 2]]);
    step(&mut g, &[STAY, STAY]);
    step(&mut g, &[DLG_PULL, DLG_PULL]);
}

#[test]
#[should_panic(expected = "illegal action")]
fn dlg_forward_at_step_1_is_rejected() {
    let mut g = Dlg::from_levers(8, true, &[[2, 2]]);
    step(&mut g, &[FORWARD, STAY]);
}

#[test]
fn dlg_trial_ends_at_nsteps() {
    // L = (4, 4): M = 5 lies beyond nsteps = 3, so the episode limit cuts the trial.
    let mut g = Dlg::from_levers(3, true, &[[4, 4], [4, 2]]);
    let mut terms = Vec::new();
    for _ in 0..3 {
        let a = if g.step_count() == 1 {
            [STAY; 4]
        } else {
            [FORWARD; 4]
        };
        let (r, t) = step(&mut g, &a);
        assert_eq!(r, vec![0.0; 4]);
        terms.push(t);
    }
    assert_eq!(
        terms,
        vec![vec![false, false], vec![false, false], vec![true, true]]
    );
    // Even a one-step episode ends at its first step.
    let mut g = Dlg::from_levers(1, false, &[[2, 3]]);
    assert_eq!(step(&mut g, &[STAY, STAY]).1, vec![true]);
}

#[test]
#[should_panic(expected = "past the episode limit")]
fn dlg_step_after_the_episode_limit_is_rejected() {
    let mut g = Dlg::from_levers(2, true, &[[2, 2]]);
    for _ in 0..3 {
        step(&mut g, &[STAY, STAY]);
    }
}

#[test]
fn dlg_terminal_is_sticky_rewards_zero_and_agents_keep_moving() {
    for limited in [true, false] {
        // Two trials: trial 0 ends by a single pull at step 3, trial 1 plays on.
        let mut g = Dlg::from_levers(8, limited, &[[2, 2], [4, 4]]);
        step(&mut g, &[STAY; 4]);
        step(&mut g, &[FORWARD; 4]);
        let (r, t) = step(&mut g, &[DLG_PULL, STAY, FORWARD, FORWARD]);
        assert_eq!((r, t), (vec![0.0; 4], vec![true, false]));
        // Both on their levers again at step 4: a joint pull pays nothing after the end.
        assert_eq!(obs(&g, 0, 0), vec![2, 2]);
        assert_eq!(obs(&g, 0, 1), vec![2, 2]);
        let (r, t) = step(&mut g, &[DLG_PULL, DLG_PULL, FORWARD, FORWARD]);
        assert_eq!((r, t), (vec![0.0; 4], vec![true, false]));
        // Terminal agents still walk.
        // (Trial 1 reaches its joint pull at step max(L) + 1 = 5 meanwhile.)
        let (r, t) = step(&mut g, &[FORWARD, STAY, DLG_PULL, DLG_PULL]);
        assert_eq!((r, t), (vec![0.0, 0.0, 1.0, 1.0], vec![true, true]));
        assert_eq!(obs(&g, 0, 0), vec![2, 3]);
        assert_eq!(obs(&g, 0, 1), vec![2, 2]);
        let (r, t) = step(&mut g, &[FORWARD, FORWARD, FORWARD, STAY]);
        assert_eq!((r, t), (vec![0.0; 4], vec![true, true]));
        assert_eq!(obs(&g, 0, 0), vec![2, 4]);
        assert_eq!(obs(&g, 0, 1), vec![2, 3]);
        assert_eq!(obs(&g, 1, 0), vec![4, 5]);
        assert_eq!(obs(&g, 1, 1), vec![4, 4]);
        assert!(g.is_terminal(0) && g.is_terminal(1));
    }
}

#[test]
fn dlg_legal_actions_follow_position_and_step() {
    let mut g = Dlg::from_levers(8, true, &[[3, 2]]);
    // Step 1: forced stay.
    assert_eq!(legal(&g, 0, 0), vec![STAY]);
    assert_eq!(legal(&g, 0, 1), vec![STAY]);
    step(&mut g, &[STAY, STAY]);
    // Off the lever: stay or forward.
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD]);
    step(&mut g, &[FORWARD, FORWARD]);
    // Agent 1 on lever 2: everything; agent 0 on tile 2 < 3: no pull.
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD]);
    assert_eq!(legal(&g, 0, 1), vec![STAY, FORWARD, DLG_PULL]);
    step(&mut g, &[FORWARD, FORWARD]);
    // Agent 1 walked past its lever: it can never pull again.
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD, DLG_PULL]);
    assert_eq!(legal(&g, 0, 1), vec![STAY, FORWARD]);
}

#[test]
fn dlg_messages_only_while_both_on_tile_1() {
    let mut g = Dlg::from_levers(8, true, &[[2, 3], [2, 3], [4, 4]]);
    let mut free = Dlg::from_levers(8, false, &[[2, 3], [2, 3], [4, 4]]);
    let comm = |g: &Dlg| -> Vec<bool> {
        (0..3)
            .flat_map(|b| (0..2).map(move |i| (b, i)))
            .map(|(b, i)| g.comm_available(b, i))
            .collect()
    };
    // Step 1: nothing was sent yet.
    assert_eq!(comm(&g), vec![false; 6]);
    assert_eq!(comm(&free), vec![false; 6]);
    let script: [[usize; 6]; 3] = [
        [STAY; 6],
        // Trial 0: agent 0 walks; trial 1: agent 1 walks; trial 2: both stay.
        [FORWARD, STAY, STAY, FORWARD, STAY, STAY],
        [STAY, FORWARD, STAY, STAY, FORWARD, STAY],
    ];
    step(&mut g, &script[0]);
    step(&mut free, &script[0]);
    // Step 2: the forced stay guarantees delivery of the step-1 messages.
    assert_eq!(comm(&g), vec![true; 6]);
    step(&mut g, &script[1]);
    step(&mut free, &script[1]);
    // One agent off tile 1 cuts both directions.
    assert_eq!(comm(&g), vec![false, false, false, false, true, true]);
    assert_eq!(comm(&free), vec![true; 6]);
    step(&mut g, &script[2]);
    step(&mut free, &script[2]);
    assert_eq!(comm(&g), vec![false, false, false, false, false, false]);
    assert_eq!(comm(&free), vec![true; 6]);
}

#[test]
fn dlg_agents_observe_own_lever_and_position_only() {
    let mut g = Dlg::from_levers(8, true, &[[2, 4]]);
    assert_eq!(obs(&g, 0, 0), vec![2, 1]);
    assert_eq!(obs(&g, 0, 1), vec![4, 1]);
    step(&mut g, &[STAY, STAY]);
    step(&mut g, &[FORWARD, STAY]);
    step(&mut g, &[STAY, FORWARD]);
    step(&mut g, &[FORWARD, FORWARD]);
    assert_eq!(obs(&g, 0, 0), vec![2, 3]);
    assert_eq!(obs(&g, 0, 1), vec![4, 3]);
}

/// Play a batch to the end with the expert; returns each trial's summed rewards and the step of
/// its reward (0 if none).
fn play_expert(g: &mut dyn Game) -> (Vec<f32>, Vec<usize>) {
    let n = g.info().n_agents;
    let batch = g.batch();
    let mut total = vec![0.0; batch * n];
    let mut paid_at = vec![0; batch];
    while g.step_count() <= g.info().nsteps && !(0..batch).all(|b| g.is_terminal(b)) {
        let t = g.step_count();
        let actions: Vec<usize> = (0..batch * n)
            .map(|k| g.expert_action(k / n, k % n).unwrap())
            .collect();
        let (r, _) = step(g, &actions);
        for (k, v) in r.iter().enumerate() {
            total[k] += v;
            if *v != 0.0 {
                paid_at[k / n] = t;
            }
        }
    }
    (total, paid_at)
}

#[test]
fn dlg_expert_wins_every_trial_at_the_earliest_step() {
    for limited in [true, false] {
        let mut g = Dlg::new(8, limited);
        g.reset(20_000, &mut rng(31));
        let (total, paid_at) = play_expert(&mut g);
        assert!(total.iter().all(|&r| r == 1.0));
        for (b, &t) in paid_at.iter().enumerate() {
            assert_eq!(t, g.lever(b, 0).max(g.lever(b, 1)) as usize + 1);
        }
    }
}

#[test]
fn dlg_expert_waits_at_the_lever_for_the_other_agent() {
    let mut g = Dlg::from_levers(8, true, &[[2, 4]]);
    assert_eq!(g.expert_action(0, 0), Some(STAY));
    step(&mut g, &[STAY, STAY]);
    assert_eq!(g.expert_action(0, 0), Some(FORWARD));
    step(&mut g, &[FORWARD, FORWARD]);
    // Agent 0 on its lever, agent 1 not yet: wait.
    assert_eq!(g.expert_action(0, 0), Some(STAY));
    assert_eq!(g.expert_action(0, 1), Some(FORWARD));
    step(&mut g, &[FORWARD, FORWARD]);
    // Agent 0 past its lever: stay.
    assert_eq!(g.expert_action(0, 0), Some(STAY));
}

#[test]
fn dlg_expert_message_is_lever_minus_2() {
    let g = Dlg::from_levers(8, true, &[[2, 3], [4, 2]]);
    assert_eq!(g.expert_message(0, 0), 0);
    assert_eq!(g.expert_message(0, 1), 1);
    assert_eq!(g.expert_message(1, 0), 2);
    assert_eq!(g.expert_message(1, 1), 0);
}

#[test]
fn games_without_an_expert_say_so() {
    for kind in [GameKind::Memory, GameKind::Waiting, GameKind::Upper] {
        let (g, _) = fresh(kind, kind.default_nsteps(), 4, 5);
        assert_eq!(g.expert_action(0, 0), None, "{kind}");
    }
}

// ---------------------------------------------------------------------------------------------
// Waiting (docs/reference-code.md §1.5)

#[test]
fn waiting_game_walks_the_agents_whatever_they_do() {
    for seed in 0..100 {
        let mut g = Waiting::new(8);
        g.reset(16, &mut rng(seed));
        let mut choose = rng_for(seed, 1);
        for t in 1..=9u32 {
            for b in 0..16 {
                for i in 0..2 {
                    assert_eq!(obs(&g, b, i), vec![g.lever(b, i), t.min(g.lever(b, i))]);
                }
            }
            if t == 9 {
                break;
            }
            let actions: Vec<usize> = (0..32)
                .map(|k| {
                    let l = legal(&g, k / 2, k % 2);
                    l[choose.random_range(0..l.len())]
                })
                .collect();
            step(&mut g, &actions);
        }
    }
}

#[test]
fn waiting_joint_pull_at_max_lever_pays_both() {
    for l0 in 2..=4u32 {
        for l1 in 2..=4u32 {
            let m = l0.max(l1) as usize;
            let mut g = Waiting::from_levers(8, &[[l0, l1]]);
            for t in 1..m {
                let (r, term) = step(&mut g, &[WAIT, WAIT]);
                assert_eq!((r, term[0]), (vec![0.0; 2], false), "{l0} {l1} step {t}");
            }
            assert_eq!(g.step_count(), m);
            let (r, term) = step(&mut g, &[WAIT_PULL, WAIT_PULL]);
            assert_eq!((r, term[0]), (vec![1.0; 2], true), "{l0} {l1}");
        }
    }
}

#[test]
fn waiting_single_or_early_pull_ends_the_trial_with_nothing() {
    // L = (2, 4): agent 0 may pull from step 2 on; pulling before step 4 ends the trial.
    let mut g = Waiting::from_levers(8, &[[2, 4], [2, 4]]);
    step(&mut g, &[WAIT; 4]);
    let (r, t) = step(&mut g, &[WAIT_PULL, WAIT, WAIT, WAIT]);
    assert_eq!((r, t), (vec![0.0; 4], vec![true, false]));
    step(&mut g, &[WAIT; 4]);
    // Trial 1: at step 4 only agent 1 pulls.
    let (r, t) = step(&mut g, &[WAIT, WAIT, WAIT, WAIT_PULL]);
    assert_eq!((r, t), (vec![0.0; 4], vec![true, true]));
}

#[test]
fn waiting_trial_ends_when_both_stand_on_their_levers() {
    let mut g = Waiting::from_levers(8, &[[3, 3], [2, 4]]);
    let out: Vec<Vec<bool>> = (0..4).map(|_| step(&mut g, &[WAIT; 4]).1).collect();
    assert_eq!(
        out,
        vec![
            vec![false, false],
            vec![false, false],
            vec![true, false],
            vec![true, true]
        ]
    );
    // A joint pull after the cut pays nothing.
    let (r, t) = step(&mut g, &[WAIT_PULL; 4]);
    assert_eq!((r, t), (vec![0.0; 4], vec![true, true]));
}

#[test]
fn waiting_trial_ends_at_nsteps() {
    let mut g = Waiting::from_levers(2, &[[4, 4]]);
    assert_eq!(step(&mut g, &[WAIT, WAIT]).1, vec![false]);
    assert_eq!(step(&mut g, &[WAIT, WAIT]).1, vec![true]);
}

#[test]
fn waiting_pull_legal_from_the_lever_step_on() {
    let mut g = Waiting::from_levers(8, &[[2, 4]]);
    for t in 1..=6 {
        assert_eq!(
            legal(&g, 0, 0),
            if t >= 2 {
                vec![WAIT, WAIT_PULL]
            } else {
                vec![WAIT]
            }
        );
        assert_eq!(
            legal(&g, 0, 1),
            if t >= 4 {
                vec![WAIT, WAIT_PULL]
            } else {
                vec![WAIT]
            }
        );
        step(&mut g, &[WAIT, WAIT]);
    }
}

#[test]
fn waiting_and_upper_deliver_only_the_step_1_messages() {
    let mut w = Waiting::from_levers(8, &[[2, 2], [4, 3]]);
    let mut u = Upper::from_levers(6, &[[1, 2], [3, 3]]);
    for t in 1..=6 {
        for b in 0..2 {
            for i in 0..2 {
                assert_eq!(w.comm_available(b, i), t == 2, "waiting step {t}");
                assert_eq!(u.comm_available(b, i), t == 2, "upper step {t}");
            }
        }
        step(&mut w, &[WAIT; 4]);
        step(&mut u, &[0; 4]);
    }
}

// ---------------------------------------------------------------------------------------------
// Waiting with extra tiles (the lag sweep): every lever k tiles further, the limit k longer.

/// What a trainer sees of one agent: observation, legal actions, channel, sender, lever and
/// whether the trial has ended.
type Visible = (Vec<u32>, ActionMask, bool, Option<usize>, u32, bool);

/// Everything a trainer can see of a game at the current step, for every trial and agent.
fn visible(g: &dyn Game) -> Vec<Visible> {
    (0..g.batch())
        .flat_map(|b| (0..g.info().n_agents).map(move |i| (b, i)))
        .map(|(b, i)| {
            (
                obs(g, b, i),
                g.legal_actions(b, i),
                g.comm_available(b, i),
                g.message_sender(b, i),
                g.lever(b, i),
                g.is_terminal(b),
            )
        })
        .collect()
}

#[test]
fn waiting_with_no_extra_tiles_is_the_waiting_game_bit_for_bit() {
    for seed in 0..50 {
        let mut a = make_game(GameKind::Waiting, 8);
        let mut b = make_game_with_options(GameKind::Waiting, 8, None, 0);
        let mut c: Box<dyn Game> = Box::new(Waiting::with_extra_tiles(8, 0));
        assert_eq!(a.info(), b.info());
        assert_eq!(a.info(), c.info());
        let (mut ra, mut rb, mut rc) = (rng(seed), rng(seed), rng(seed));
        a.reset(16, &mut ra);
        b.reset(16, &mut rb);
        c.reset(16, &mut rc);
        // The same draws from the stream, so training streams stay aligned.
        let next: [u64; 3] = [ra.random(), rb.random(), rc.random()];
        assert!(next[0] == next[1] && next[1] == next[2]);
        let mut choose = rng_for(seed, 1);
        for _ in 0..8 {
            assert_eq!(visible(a.as_ref()), visible(b.as_ref()));
            assert_eq!(visible(a.as_ref()), visible(c.as_ref()));
            assert_eq!(a.step_count(), c.step_count());
            for t in 0..16 {
                assert_eq!(a.earliest_joint_step(t), c.earliest_joint_step(t));
            }
            let actions: Vec<usize> = (0..32)
                .map(|k| {
                    let l = legal(a.as_ref(), k / 2, k % 2);
                    l[choose.random_range(0..l.len())]
                })
                .collect();
            let sa = step(a.as_mut(), &actions);
            assert_eq!(sa, step(b.as_mut(), &actions));
            assert_eq!(sa, step(c.as_mut(), &actions));
        }
    }
}

#[test]
fn waiting_extra_tiles_shift_the_levers_of_the_same_draws() {
    for seed in 0..20 {
        let mut a = Waiting::new(8);
        let mut b = Waiting::with_extra_tiles(10, 2);
        a.reset(64, &mut rng(seed));
        b.reset(64, &mut rng(seed));
        for t in 0..64 {
            for i in 0..2 {
                assert_eq!(b.lever(t, i), a.lever(t, i) + 2);
                assert_eq!(obs(&b, t, i), vec![a.lever(t, i) + 2, 1]);
            }
            assert_eq!(b.earliest_joint_step(t), a.earliest_joint_step(t) + 2);
        }
    }
    // Lever values up to 6 and positions up to 6 are observed.
    assert_eq!(
        Waiting::with_extra_tiles(10, 2).info().state_rows,
        vec![7, 7]
    );
    assert_eq!(
        Waiting::with_extra_tiles(3, 2).info().state_rows,
        vec![7, 5]
    );
}

#[test]
fn waiting_with_two_extra_tiles_pays_the_joint_pull_at_max_lever_plus_two() {
    for l0 in 2..=4u32 {
        for l1 in 2..=4u32 {
            let m = l0.max(l1) as usize + 2;
            let mut g = Waiting::with_extra_tiles(10, 2);
            g.reset_with_levers(&[[l0 + 2, l1 + 2]]);
            assert_eq!(g.earliest_joint_step(0), m);
            for t in 1..m {
                for i in 0..2 {
                    let x = (t as u32).min([l0, l1][i] + 2);
                    assert_eq!(
                        obs(&g, 0, i),
                        vec![[l0, l1][i] + 2, x],
                        "{l0} {l1} step {t}"
                    );
                }
                let (r, term) = step(&mut g, &[WAIT, WAIT]);
                assert_eq!((r, term[0]), (vec![0.0; 2], false), "{l0} {l1} step {t}");
            }
            assert_eq!(g.step_count(), m);
            let (r, term) = step(&mut g, &[WAIT_PULL, WAIT_PULL]);
            assert_eq!((r, term[0]), (vec![1.0; 2], true), "{l0} {l1}");
        }
    }
}

#[test]
fn waiting_with_two_extra_tiles_forbids_and_punishes_pulling_too_early() {
    // Levers 2 and 4 of the reference stand on tiles 4 and 6: pull is legal from steps 4 and 6.
    let mut g = Waiting::with_extra_tiles(10, 2);
    g.reset_with_levers(&[[4, 6]]);
    for t in 1..=7 {
        let want = |l: usize| {
            if t >= l {
                vec![WAIT, WAIT_PULL]
            } else {
                vec![WAIT]
            }
        };
        assert_eq!(legal(&g, 0, 0), want(4), "step {t}");
        assert_eq!(legal(&g, 0, 1), want(6), "step {t}");
        if t < 6 {
            step(&mut g, &[WAIT, WAIT]);
        }
    }
    // A single pull on the nearer lever before step 6 ends the trial with nothing.
    for pull_at in [4usize, 5] {
        let mut g = Waiting::with_extra_tiles(10, 2);
        g.reset_with_levers(&[[4, 6], [4, 6]]);
        for _ in 1..pull_at {
            assert_eq!(step(&mut g, &[WAIT; 4]).1, vec![false, false]);
        }
        let (r, t) = step(&mut g, &[WAIT_PULL, WAIT, WAIT, WAIT]);
        assert_eq!(
            (r, t),
            (vec![0.0; 4], vec![true, false]),
            "pull at {pull_at}"
        );
    }
    // The step-1 messages are still the only ones delivered, at step 2.
    let mut g = Waiting::with_extra_tiles(10, 2);
    g.reset_with_levers(&[[6, 6]]);
    for t in 1..=6 {
        assert_eq!(g.comm_available(0, 0), t == 2, "step {t}");
        step(&mut g, &[WAIT, WAIT]);
    }
}

#[test]
fn waiting_with_two_extra_tiles_keeps_the_episode_limit_as_tight() {
    // The reference game with limit 2 cuts a (4, 4) trial at step 2; with two extra tiles the
    // limit as played is 4 and cuts the (6, 6) trial at step 4.
    let mut g = Waiting::with_extra_tiles(4, 2);
    g.reset_with_levers(&[[6, 6]]);
    for t in 1..=4 {
        assert_eq!(step(&mut g, &[WAIT, WAIT]).1, vec![t == 4], "step {t}");
    }
    // Both on their levers ends the trial at max(L) + 2 within a limit of 8 + 2.
    let mut g = Waiting::with_extra_tiles(10, 2);
    g.reset_with_levers(&[[5, 5], [4, 6]]);
    let ends: Vec<Vec<bool>> = (0..6).map(|_| step(&mut g, &[WAIT; 4]).1).collect();
    assert_eq!(ends[3], vec![false, false]);
    assert_eq!(ends[4], vec![true, false]);
    assert_eq!(ends[5], vec![true, true]);
    // A config's limit as played: its nsteps (or the default 8) plus the extra tiles.
    let cfg = |text: &str| dlg_analyze::config::Config::from_toml(text, "test");
    let base = "game = \"waiting\"\nseed = 1\nepochs = 1\nbatch = 2\n";
    let c = cfg(&format!("{base}extra_tiles = 2\n")).unwrap();
    assert_eq!(c.nsteps(), 10);
    assert_eq!(c.make_game().info().nsteps, 10);
    assert_eq!(c.make_game().info().state_rows, vec![7, 7]);
    let c = cfg(&format!("{base}nsteps = 6\nextra_tiles = 3\n")).unwrap();
    assert_eq!(c.nsteps(), 9);
    assert_eq!(cfg(base).unwrap().nsteps(), 8);
    // Written back only when set.
    assert!(!cfg(base).unwrap().to_toml().contains("extra_tiles"));
    assert!(c.to_toml().contains("extra_tiles = 3"));
    // Only the waiting game has extra tiles, and the limit as played stays within 32.
    let e = cfg("game = \"dlg\"\nseed = 1\nepochs = 1\nbatch = 2\nextra_tiles = 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("extra_tiles"), "{e}");
    let e = cfg(&format!("{base}nsteps = 30\nextra_tiles = 4\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nsteps"), "{e}");
}

#[test]
#[should_panic(expected = "levers lie in")]
fn waiting_with_extra_tiles_rejects_unshifted_levers() {
    let mut g = Waiting::with_extra_tiles(10, 2);
    g.reset_with_levers(&[[2, 4]]);
}

// ---------------------------------------------------------------------------------------------
// Memory (docs/reference-code.md §1.3)

#[test]
fn memory_walking_straight_pays_1() {
    for l in 2..=6u32 {
        let mut g = Memory::from_levers(10, &[l]);
        for _ in 1..l {
            assert_eq!(step(&mut g, &[FORWARD]), (vec![0.0], vec![false]));
        }
        assert_eq!(g.step_count(), l as usize);
        assert_eq!(step(&mut g, &[MEM_PULL]), (vec![1.0], vec![true]));
    }
}

#[test]
fn memory_delays_divide_the_reward() {
    // L = 3. One stay: pull at step 4 -> 1/2.
    let mut g = Memory::from_levers(10, &[3]);
    let out = play(&mut g, &[&[STAY], &[FORWARD], &[FORWARD], &[MEM_PULL]]);
    assert_relative_eq!(out[3].0[0], 0.5);
    // Forward, backward, forward, forward: pull at step 5 -> 1/3.
    let mut g = Memory::from_levers(10, &[3]);
    let out = play(
        &mut g,
        &[&[FORWARD], &[BACKWARD], &[FORWARD], &[FORWARD], &[MEM_PULL]],
    );
    assert_relative_eq!(out[4].0[0], 1.0 / 3.0);
    assert!(out[4].1);
    // Backward on tile 1 does not move: pull at step 4 on lever 2 -> 1/3.
    let mut g = Memory::from_levers(10, &[2]);
    let out = play(&mut g, &[&[BACKWARD], &[BACKWARD], &[FORWARD], &[MEM_PULL]]);
    assert_relative_eq!(out[3].0[0], 1.0 / 3.0);
    // Overshoot and come back: L = 2, forward x2, backward, pull at step 4 -> 1/3.
    let mut g = Memory::from_levers(10, &[2]);
    let out = play(&mut g, &[&[FORWARD], &[FORWARD], &[BACKWARD], &[MEM_PULL]]);
    assert_relative_eq!(out[3].0[0], 1.0 / 3.0);
}

#[test]
fn memory_lever_visible_only_on_tile_1() {
    let mut g = Memory::from_levers(10, &[4]);
    assert_eq!(obs(&g, 0, 0), vec![4, 1]);
    step(&mut g, &[BACKWARD]);
    assert_eq!(obs(&g, 0, 0), vec![4, 1]);
    step(&mut g, &[FORWARD]);
    assert_eq!(obs(&g, 0, 0), vec![1, 2]);
    step(&mut g, &[FORWARD]);
    assert_eq!(obs(&g, 0, 0), vec![1, 3]);
    step(&mut g, &[BACKWARD]);
    step(&mut g, &[BACKWARD]);
    assert_eq!(obs(&g, 0, 0), vec![4, 1]);
}

#[test]
fn memory_pull_legal_only_on_the_lever() {
    let mut g = Memory::from_levers(10, &[3]);
    let all = vec![STAY, FORWARD, BACKWARD, MEM_PULL];
    let moves = vec![STAY, FORWARD, BACKWARD];
    for (a, expected) in [
        (FORWARD, &moves),
        (FORWARD, &all),
        (FORWARD, &moves),
        (BACKWARD, &all),
    ] {
        step(&mut g, &[a]);
        assert_eq!(&legal(&g, 0, 0), expected);
    }
    assert_eq!(Memory::from_levers(10, &[2]).legal_actions(0, 0), 0b0111);
}

#[test]
fn memory_trial_ends_at_nsteps_and_stays_ended() {
    let mut g = Memory::from_levers(10, &[6, 2]);
    for t in 1..=10 {
        let (r, term) = step(&mut g, &[STAY, FORWARD]);
        assert_eq!(r, vec![0.0, 0.0]);
        assert_eq!(term, vec![t == 10, t == 10], "step {t}");
    }
    // Trial 1 walked on after its lever: it stands on tile 11 now.
    assert_eq!(obs(&g, 1, 0), vec![1, 11]);
    // A pull after the end pays nothing: pull on lever 2 after an early end.
    let mut g = Memory::from_levers(10, &[2]);
    step(&mut g, &[FORWARD]);
    assert_eq!(step(&mut g, &[MEM_PULL]), (vec![1.0], vec![true]));
    step(&mut g, &[FORWARD]);
    assert_eq!(obs(&g, 0, 0), vec![1, 3]);
    step(&mut g, &[BACKWARD]);
    assert_eq!(step(&mut g, &[MEM_PULL]), (vec![0.0], vec![true]));
}

#[test]
fn single_agent_games_never_communicate() {
    for kind in [GameKind::Memory, GameKind::Lower] {
        let (mut g, _) = fresh(kind, kind.default_nsteps(), 8, 6);
        assert!(!g.info().communicates);
        for _ in 0..kind.default_nsteps() {
            assert!((0..8).all(|b| !g.comm_available(b, 0)));
            step(g.as_mut(), &[FORWARD; 8]);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Lower (docs/reference-code.md §1.4)

#[test]
fn lower_pays_only_a_pull_at_goal_plus_1() {
    let nsteps = 4;
    for l in 2..=4u32 {
        for goal in l - 1..=3 {
            // Walk straight to the lever (arrive at step L), wait, pull at step t.
            for t in l as usize..=nsteps {
                let mut g = Lower::from_levers_goals(nsteps, &[l], &[goal]);
                while g.step_count() < t {
                    let a = if g.step_count() < l as usize {
                        FORWARD
                    } else {
                        STAY
                    };
                    assert_eq!(step(&mut g, &[a]), (vec![0.0], vec![false]));
                }
                let expected = if t == goal as usize + 1 { 1.0 } else { 0.0 };
                assert_eq!(step(&mut g, &[LOW_PULL]), (vec![expected], vec![true]));
            }
        }
    }
}

#[test]
fn lower_has_no_forced_stay_and_pull_only_on_the_lever() {
    let mut g = Lower::from_levers_goals(4, &[3], &[3]);
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD]);
    step(&mut g, &[FORWARD]);
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD]);
    step(&mut g, &[FORWARD]);
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD, LOW_PULL]);
    step(&mut g, &[FORWARD]);
    assert_eq!(legal(&g, 0, 0), vec![STAY, FORWARD]);
}

#[test]
fn lower_trial_ends_at_nsteps_and_keeps_moving() {
    let mut g = Lower::from_levers_goals(4, &[2, 4], &[1, 3]);
    for t in 1..=4 {
        let (r, term) = step(&mut g, &[FORWARD, STAY]);
        assert_eq!(r, vec![0.0, 0.0]);
        assert_eq!(term, vec![t == 4, t == 4]);
    }
    assert_eq!(obs(&g, 0, 0), vec![2, 1, 5]);
    assert_eq!(obs(&g, 1, 0), vec![4, 3, 1]);
    // After an early pull (step 2, goal says 3) nothing more is paid, not even a pull at the
    // paying step g + 1 = 3.
    let mut g = Lower::from_levers_goals(4, &[2], &[2]);
    step(&mut g, &[FORWARD]);
    assert_eq!(step(&mut g, &[LOW_PULL]), (vec![0.0], vec![true]));
    assert_eq!(g.expert_action(0, 0), Some(LOW_PULL));
    assert_eq!(step(&mut g, &[LOW_PULL]), (vec![0.0], vec![true]));
    let mut g = Lower::from_levers_goals(6, &[2], &[1]);
    step(&mut g, &[FORWARD]);
    assert_eq!(step(&mut g, &[LOW_PULL]), (vec![1.0], vec![true]));
    step(&mut g, &[FORWARD]);
    step(&mut g, &[FORWARD]);
    assert_eq!(obs(&g, 0, 0), vec![2, 1, 4]);
    assert_eq!(step(&mut g, &[STAY]), (vec![0.0], vec![true]));
}

#[test]
fn lower_expert_wins_every_trial() {
    let mut g = Lower::new(4);
    g.reset(20_000, &mut rng(41));
    let goals: Vec<u32> = (0..g.batch()).map(|b| g.goal(b)).collect();
    let (total, paid_at) = play_expert(&mut g);
    assert!(total.iter().all(|&r| r == 1.0));
    for (b, &t) in paid_at.iter().enumerate() {
        assert_eq!(t, goals[b] as usize + 1);
    }
}

#[test]
fn lower_expert_follows_the_spec() {
    let mut g = Lower::from_levers_goals(6, &[2], &[2]);
    assert_eq!(g.expert_action(0, 0), Some(FORWARD));
    step(&mut g, &[FORWARD]);
    // On the lever at step 2, goal says step 3: wait.
    assert_eq!(g.expert_action(0, 0), Some(STAY));
    step(&mut g, &[STAY]);
    assert_eq!(g.expert_action(0, 0), Some(LOW_PULL));
    step(&mut g, &[FORWARD]);
    // Past the lever: stay.
    assert_eq!(g.expert_action(0, 0), Some(STAY));
}

// ---------------------------------------------------------------------------------------------
// Upper (docs/reference-code.md §1.6)

#[test]
fn upper_pays_iff_both_goals_equal_the_max_value() {
    for v0 in 1..=3u32 {
        for v1 in 1..=3u32 {
            for a0 in 0..3usize {
                for a1 in 0..3usize {
                    let mut g = Upper::from_levers(2, &[[v0, v1]]);
                    assert_eq!(step(&mut g, &[0, 0]), (vec![0.0; 2], vec![false]));
                    let paid = a0 as u32 + 1 == v0.max(v1) && a1 as u32 + 1 == v0.max(v1);
                    let r = if paid { 1.0 } else { 0.0 };
                    assert_eq!(step(&mut g, &[a0, a1]), (vec![r; 2], vec![true]));
                }
            }
        }
    }
}

#[test]
fn upper_legal_actions_and_observations() {
    let mut g = Upper::from_levers(3, &[[2, 3]]);
    assert_eq!(obs(&g, 0, 0), vec![2]);
    assert_eq!(obs(&g, 0, 1), vec![3]);
    assert_eq!(legal(&g, 0, 0), vec![0]);
    step(&mut g, &[0, 0]);
    assert_eq!(legal(&g, 0, 0), vec![0, 1, 2]);
    assert_eq!(legal(&g, 0, 1), vec![0, 1, 2]);
    assert_eq!(obs(&g, 0, 1), vec![3]);
    assert_eq!(Upper::goal_of_action(2), 3);
}

#[test]
fn upper_ends_only_at_nsteps_and_pays_only_at_step_2() {
    // nsteps = 3: the right goals at step 3 pay nothing; the trial ends at step 3.
    let mut g = Upper::from_levers(3, &[[1, 2]]);
    assert_eq!(step(&mut g, &[0, 0]).1, vec![false]);
    assert_eq!(step(&mut g, &[0, 0]), (vec![0.0; 2], vec![false]));
    assert_eq!(step(&mut g, &[1, 1]), (vec![0.0; 2], vec![true]));
    // nsteps = 1 ends at the first step.
    let mut g = Upper::from_levers(1, &[[1, 1]]);
    assert_eq!(step(&mut g, &[0, 0]), (vec![0.0; 2], vec![true]));
}
