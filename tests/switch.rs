//! Every rule of the switch riddle (dial-anchors section 2.1, the DIAL reference code), checked
//! against an independent per-trial reference model under random play, exact enumerations of
//! all schedules for the oracle and the no-communication floor, and the published constants.

use approx::assert_relative_eq;
use dlg_analyze::game::switch::{self, NONE, TELL};
use dlg_analyze::game::*;
use dlg_analyze::rng::rng_for;
use proptest::prelude::*;
use rand::Rng as _;

fn legal(g: &dyn Game, trial: usize, agent: usize) -> Vec<usize> {
    mask_actions(g.legal_actions(trial, agent)).collect()
}

fn obs(g: &dyn Game, trial: usize, agent: usize) -> u32 {
    let mut out = vec![u32::MAX; g.info().state_rows.len()];
    g.observe(trial, agent, &mut out);
    out[0]
}

fn step(g: &mut dyn Game, actions: &[usize]) -> (Vec<f32>, Vec<bool>) {
    let mut rewards = vec![f32::NAN; g.batch() * g.info().n_agents];
    let mut terminal = vec![false; g.batch()];
    g.step(actions, &mut rewards, &mut terminal);
    (rewards, terminal)
}

/// One trial of the riddle written directly from the rules, not sharing code with the game.
struct Reference {
    n: usize,
    schedule: Vec<usize>,
    day: usize,
    done: bool,
    /// Agents seen in the room up to and including the current day.
    seen: Vec<bool>,
}

impl Reference {
    fn new(n: usize, schedule: Vec<usize>) -> Self {
        let mut seen = vec![false; n];
        seen[schedule[0]] = true;
        Self {
            n,
            schedule,
            day: 1,
            done: false,
            seen,
        }
    }
    fn visitor(&self) -> Option<usize> {
        self.schedule.get(self.day - 1).copied()
    }
    fn in_room(&self, agent: usize) -> bool {
        self.visitor() == Some(agent)
    }
    fn legal(&self, agent: usize) -> Vec<usize> {
        if !self.done && self.in_room(agent) {
            vec![NONE, TELL]
        } else {
            vec![NONE]
        }
    }
    fn sender(&self, receiver: usize) -> Option<usize> {
        (self.day >= 2 && self.in_room(receiver)).then(|| self.schedule[self.day - 2])
    }
    fn step(&mut self, actions: &[usize]) -> f32 {
        let mut r = 0.0;
        if !self.done {
            let v = self.visitor().unwrap();
            if actions[v] == TELL {
                r = if self.seen.iter().all(|&s| s) {
                    1.0
                } else {
                    -1.0
                };
                self.done = true;
            }
            if self.day == self.schedule.len() {
                self.done = true;
            }
        }
        self.day += 1;
        if let Some(v) = self.visitor() {
            self.seen[v] = true;
        }
        r
    }
    fn oracle(&self) -> f32 {
        f32::from(u8::from((0..self.n).all(|a| self.schedule.contains(&a))))
    }
}

/// Play every schedule with random legal actions (tell with probability `p_tell` where legal),
/// checking every query and outcome against the reference, also after trials have ended.
fn check_against_reference(n: usize, schedules: Vec<Vec<usize>>, seed: u64, p_tell: f64) {
    let nsteps = schedules[0].len();
    let batch = schedules.len();
    let mut g = Switch::from_schedules(n, nsteps, &schedules);
    let mut refs: Vec<Reference> = schedules
        .iter()
        .map(|s| Reference::new(n, s.clone()))
        .collect();
    let mut choose = rng_for(seed, 1);
    for (b, r) in refs.iter().enumerate() {
        assert_eq!(g.oracle_return(b), Some(r.oracle()));
        assert_eq!(g.earliest_joint_step(b), {
            let mut seen = vec![false; n];
            (1..=nsteps)
                .find(|&d| {
                    seen[r.schedule[d - 1]] = true;
                    seen.iter().all(|&x| x)
                })
                .unwrap_or(nsteps + 1)
        });
    }
    for t in 1..=nsteps {
        assert_eq!(g.step_count(), t);
        let mut actions = vec![NONE; batch * n];
        for (b, r) in refs.iter().enumerate() {
            assert_eq!(g.is_terminal(b), r.done, "terminal, trial {b}, day {t}");
            let mut in_room = 0;
            for i in 0..n {
                let o = obs(&g, b, i);
                assert_eq!(o, u32::from(r.in_room(i)), "observation {b} {i} {t}");
                in_room += o;
                assert_eq!(legal(&g, b, i), r.legal(i), "legal {b} {i} {t}");
                assert_eq!(g.message_sender(b, i), r.sender(i), "sender {b} {i} {t}");
                assert_eq!(g.comm_available(b, i), r.sender(i).is_some());
                if r.legal(i).contains(&TELL) && choose.random_bool(p_tell) {
                    actions[b * n + i] = TELL;
                }
            }
            assert_eq!(in_room, 1, "exactly one prisoner in the room");
        }
        let (rewards, terminal) = step(&mut g, &actions);
        for (b, r) in refs.iter_mut().enumerate() {
            let expected = r.step(&actions[b * n..(b + 1) * n]);
            for i in 0..n {
                // The reward is shared by every prisoner.
                assert_relative_eq!(rewards[b * n + i], expected);
            }
            assert_eq!(terminal[b], r.done, "terminal after day {t}, trial {b}");
        }
    }
    assert!(
        (0..batch).all(|b| g.is_terminal(b)),
        "day T ends every trial"
    );
}

fn schedules_strategy() -> impl Strategy<Value = (usize, Vec<Vec<usize>>)> {
    (2usize..=5, 1usize..=12, 1usize..=8).prop_flat_map(|(n, t, b)| {
        (
            Just(n),
            prop::collection::vec(prop::collection::vec(0..n, t), b),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// Observation, legality, message routing, rewards and ends follow the rules in every state.
    #[test]
    fn switch_follows_the_reference_rules(
        (n, schedules) in schedules_strategy(),
        seed in 0u64..1000,
        p_tell in prop::sample::select(vec![0.0, 0.2, 0.6, 1.0]),
    ) {
        check_against_reference(n, schedules, seed, p_tell);
    }

    /// Tell is legal exactly for the visitor of a running trial; everybody may always do nothing.
    #[test]
    fn tell_is_legal_iff_in_the_room((n, schedules) in schedules_strategy(), day in 0usize..12) {
        let t = schedules[0].len();
        let mut g = Switch::from_schedules(n, t, &schedules);
        for _ in 0..day.min(t - 1) {
            step(&mut g, &vec![NONE; schedules.len() * n]);
        }
        for (b, s) in schedules.iter().enumerate() {
            for i in 0..n {
                let in_room = s[g.step_count() - 1] == i;
                prop_assert!(legal(&g, b, i).contains(&NONE));
                prop_assert_eq!(legal(&g, b, i).contains(&TELL), in_room);
            }
        }
    }
}

#[test]
fn info_matches_the_dial_code() {
    for n in [3, 4] {
        let g = make_game_with_agents(GameKind::Switch, switch::default_nsteps(n), Some(n));
        let info = g.info();
        assert_eq!(info.name, "switch");
        assert_eq!(info.n_agents, n);
        assert_eq!(
            (info.n_actions, info.action_names),
            (2, &["none", "tell"][..])
        );
        assert!(info.communicates);
        assert_eq!(info.state_rows, vec![2]);
        assert_eq!(info.pull_action, None);
    }
    assert_eq!(switch::default_nsteps(3), 6);
    assert_eq!(switch::default_nsteps(4), 10);
    assert_eq!(GameKind::parse("switch"), Some(GameKind::Switch));
    assert_eq!(GameKind::Switch.default_nsteps(), 6);
    assert!(!GameKind::ALL.contains(&GameKind::Switch));
}

#[test]
fn visitors_are_uniform_independent_and_seeded() {
    let (n, t, batch) = (4, 10, 4000);
    let mut g = Switch::new(n, t);
    g.reset(batch, &mut rng_for(3, 0));
    // Chi-square of the visitor counts per day and of consecutive pairs (independence).
    let mut counts = vec![0usize; n];
    let mut pairs = vec![0usize; n * n];
    for b in 0..batch {
        for d in 1..=t {
            let v = g.visitor(b, d).unwrap();
            counts[v] += 1;
            if d > 1 {
                pairs[g.visitor(b, d - 1).unwrap() * n + v] += 1;
            }
        }
    }
    let chi = |c: &[usize]| {
        let total: usize = c.iter().sum();
        let e = total as f64 / c.len() as f64;
        c.iter().map(|&x| (x as f64 - e).powi(2) / e).sum::<f64>()
    };
    // 1e-6 quantiles: 27.9 (3 dof), 47.0 (15 dof).
    assert!(chi(&counts) < 28.0, "{counts:?}");
    assert!(chi(&pairs) < 47.0, "{pairs:?}");
    let mut again = Switch::new(n, t);
    again.reset(batch, &mut rng_for(3, 0));
    let mut other = Switch::new(n, t);
    other.reset(batch, &mut rng_for(4, 0));
    let sched = |g: &Switch| -> Vec<usize> {
        (0..batch)
            .flat_map(|b| (1..=t).map(move |d| (b, d)))
            .map(|(b, d)| g.visitor(b, d).unwrap())
            .collect()
    };
    assert_eq!(sched(&g), sched(&again));
    assert_ne!(sched(&g), sched(&other));
}

/// Every schedule of `n` agents over `t` days, in lexicographic order.
fn all_schedules(n: usize, t: usize) -> Vec<Vec<usize>> {
    let total = n.pow(t as u32);
    (0..total)
        .map(|mut k| {
            (0..t)
                .map(|_| {
                    let a = k % n;
                    k /= n;
                    a
                })
                .collect()
        })
        .collect()
}

#[test]
fn oracle_is_the_probability_that_everyone_visits() {
    // Exact enumeration of all 3^6 schedules: 540 of 729 contain every prisoner (20/27).
    let schedules = all_schedules(3, 6);
    let g = Switch::from_schedules(3, 6, &schedules);
    let hits: f32 = (0..g.batch()).map(|b| g.oracle_return(b).unwrap()).sum();
    assert_eq!(hits, 540.0);
    assert_relative_eq!(switch::oracle_mean(3, 6), 20.0 / 27.0, epsilon = 1e-12);
    // n = 4, T = 10 (the DIAL paper's second setting), and small cases, against enumeration.
    for (n, t) in [(4, 10), (4, 5), (2, 3), (5, 4)] {
        let s = all_schedules(n, t);
        let g = Switch::from_schedules(n, t, &s);
        let mean = (0..g.batch())
            .map(|b| g.oracle_return(b).unwrap() as f64)
            .sum::<f64>()
            / s.len() as f64;
        assert_relative_eq!(switch::oracle_mean(n, t), mean, epsilon = 1e-12);
    }
    assert_relative_eq!(switch::oracle_mean(4, 10), 0.7806, epsilon = 1e-4);
}

/// Play the no-communication rule through the game on every schedule: its mean reward is the
/// closed form, and the published floors (0.711 / 0.732 of the oracle) come out.
#[test]
fn no_communication_floor_by_enumeration() {
    for (n, t) in [(3, 6), (2, 4), (3, 4), (4, 6)] {
        let s = all_schedules(n, t);
        let mut g = Switch::from_schedules(n, t, &s);
        let batch = s.len();
        let mut total = 0f64;
        for day in 1..=t {
            let mut actions = vec![NONE; batch * n];
            if day == t {
                for (b, sch) in s.iter().enumerate() {
                    let v = sch[t - 1];
                    // The visitor's own count of earlier days in the room; the others share
                    // the rest: P(all others came) from counting, not from the closed form.
                    let own = sch[..t - 1].iter().filter(|&&a| a == v).count();
                    let m = t - 1 - own;
                    let hit = (0..(n - 1).pow(m as u32))
                        .filter(|&k| {
                            let mut k = k;
                            let mut seen = vec![false; n - 1];
                            for _ in 0..m {
                                seen[k % (n - 1)] = true;
                                k /= n - 1;
                            }
                            seen.iter().all(|&x| x)
                        })
                        .count() as f64
                        / ((n - 1).pow(m as u32)) as f64;
                    if hit > 0.5 {
                        actions[b * n + v] = TELL;
                    }
                }
            }
            let (r, _) = step(&mut g, &actions);
            total += (0..batch).map(|b| r[b * n] as f64).sum::<f64>();
        }
        let (raw, norm) = switch::no_comm_floor(n, t);
        assert_relative_eq!(raw, total / batch as f64, epsilon = 1e-12);
        assert_relative_eq!(norm, raw / switch::oracle_mean(n, t), epsilon = 1e-12);
    }
    let (raw3, norm3) = switch::no_comm_floor(3, 6);
    assert_relative_eq!(raw3, 0.527, epsilon = 5e-4);
    assert_relative_eq!(norm3, 0.711, epsilon = 5e-4);
    let (raw4, norm4) = switch::no_comm_floor(4, 10);
    assert_relative_eq!(raw4, 0.572, epsilon = 5e-4);
    assert_relative_eq!(norm4, 0.732, epsilon = 5e-4);
}

#[test]
fn scripted_episodes() {
    // Schedule 0, 1, 2, 0: a tell on day 3 by agent 2 pays +1 to all three.
    let mut g = Switch::from_schedules(3, 4, &[vec![0, 1, 2, 0], vec![0, 1, 2, 0]]);
    // Trial 0 tells on day 2 (too early: -1), trial 1 waits.
    step(&mut g, &[NONE; 6]);
    let (r, t) = step(&mut g, &[NONE, TELL, NONE, NONE, NONE, NONE]);
    assert_eq!((r[0..3].to_vec(), t[0]), (vec![-1.0; 3], true));
    assert_eq!((r[3..6].to_vec(), t[1]), (vec![0.0; 3], false));
    let (r, t) = step(&mut g, &[NONE, NONE, NONE, NONE, NONE, TELL]);
    assert_eq!(r, vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0], "sticky end, then +1");
    assert_eq!(t, vec![true, true]);
    // Nobody tells: 0 at day T, and the trial ends.
    let mut g = Switch::from_schedules(3, 2, &[vec![1, 1]]);
    assert_eq!(step(&mut g, &[NONE; 3]), (vec![0.0; 3], vec![false]));
    assert_eq!(step(&mut g, &[NONE; 3]), (vec![0.0; 3], vec![true]));
    // A prisoner may hear its own message of yesterday.
    let g = {
        let mut g = Switch::from_schedules(3, 3, &[vec![2, 2, 0]]);
        step(&mut g, &[NONE; 3]);
        g
    };
    assert_eq!(g.message_sender(0, 2), Some(2));
    assert_eq!(g.message_sender(0, 0), None);
    assert_eq!(g.lever(0, 2), 1, "first visit on day 1");
    assert_eq!(g.lever(0, 1), 0, "never visits");
    assert_eq!(g.earliest_joint_step(0), 4, "never all: T + 1");
}

#[test]
#[should_panic(expected = "illegal action")]
fn tell_outside_the_room_is_rejected() {
    let mut g = Switch::from_schedules(3, 6, &[vec![0; 6]]);
    step(&mut g, &[NONE, TELL, NONE]);
}

#[test]
#[should_panic(expected = "past the episode limit")]
fn step_after_the_last_day_is_rejected() {
    let mut g = Switch::from_schedules(3, 1, &[vec![0]]);
    step(&mut g, &[NONE; 3]);
    step(&mut g, &[NONE; 3]);
}

// ---------------------------------------------------------------------------------------------
// The engine on the switch: routing of messages, the normalised score, global-norm clipping

fn switch_config(agents: usize, hidden: usize, batch: usize) -> dlg_analyze::Config {
    let text = format!(
        r#"
game = "switch"
agents = {agents}
seed = 3
epochs = 1
batch = {batch}

[model]
rnn = "gru"
hidden = {hidden}
layers = 1
comm_bits = 1

[train]
gamma = 1.0
epsilon = 0.5
grad_clip_norm = 10.0
"#
    );
    dlg_analyze::Config::from_toml(&text, "test config").unwrap()
}

/// In a rollout, the visitor of day t receives exactly the value its sender (the visitor of
/// day t - 1, read from the observations) put into the channel; nobody else receives anything.
#[test]
fn rollout_routes_each_message_from_the_previous_visitor() {
    use dlg_analyze::episode::to_host;
    use dlg_analyze::learn::Trainer;
    for agents in [3, 4] {
        let cfg = switch_config(agents, 16, 24);
        let mut trainer = Trainer::new(&cfg).unwrap();
        let (ep, _) = trainer.episode_loss(&mut rng_for(8, 1), None).unwrap();
        let b = ep.batch;
        let n = agents;
        assert_eq!(ep.n_agents, n);
        let visitor = |s: usize, trial: usize| -> usize {
            let ids = ep.steps[s].ids.to_vec2::<u32>().unwrap();
            let v: Vec<usize> = (0..n).filter(|&a| ids[a * b + trial][0] == 1).collect();
            assert_eq!(v.len(), 1, "one visitor per day");
            v[0]
        };
        let mut self_messages = 0;
        for s in 0..ep.steps.len() {
            let step = &ep.steps[s];
            let received = to_host(step.received.as_ref().unwrap()).unwrap();
            let sent_before =
                (s > 0).then(|| to_host(ep.steps[s - 1].sent.as_ref().unwrap()).unwrap());
            for (row, &got) in received.iter().enumerate() {
                let (trial, agent) = (row % b, row / b);
                let expected_sender =
                    (s > 0 && visitor(s, trial) == agent).then(|| visitor(s - 1, trial));
                assert_eq!(
                    step.senders[row],
                    expected_sender,
                    "step {} row {row}",
                    s + 1
                );
                assert_eq!(step.delivered[row], expected_sender.is_some());
                match expected_sender {
                    Some(from) => {
                        let want = sent_before.as_ref().unwrap()[from * b + trial];
                        assert_eq!(got, want, "step {} row {row}", s + 1);
                        self_messages += usize::from(from == agent);
                    }
                    None => assert_eq!(got, 0.0),
                }
            }
        }
        assert!(self_messages > 0, "some visitor should hear itself");
        // Every trial's oracle and the batch score follow the DIAL code's normalisation.
        let oracle = ep.oracle.as_ref().unwrap();
        let o = oracle.iter().map(|&x| x as f64).sum::<f64>() / b as f64;
        let r = ep.mean_return();
        assert_relative_eq!(ep.score(), dlg_analyze::episode::normalised_reward(r, o));
    }
}

#[test]
fn normalised_reward_is_the_dial_codes() {
    use dlg_analyze::episode::normalised_reward;
    assert_eq!(normalised_reward(0.5, 0.5), 1.0);
    assert_eq!(normalised_reward(0.0, 0.0), 1.0);
    assert_eq!(normalised_reward(-0.25, 0.0), 0.0);
    assert_relative_eq!(normalised_reward(0.375, 0.75), 0.5);
    assert_relative_eq!(normalised_reward(-0.25, 0.5), -0.5);
}

/// PyTorch's clip_grad_norm_: scaled gradients whose global norm exceeds the limit come out
/// with exactly that norm and unchanged direction; smaller ones are untouched.
#[test]
fn global_norm_clip_matches_clip_grad_norm() {
    use candle_core::{Device, Tensor, Var};
    use dlg_analyze::learn::dial::clip_global_norm;
    let dev = Device::Cpu;
    let a = Var::from_vec(vec![1f32, 2.0, 3.0], 3, &dev).unwrap();
    let b = Var::from_vec(vec![-1f32, 0.5], 2, &dev).unwrap();
    let unused = Var::from_vec(vec![7f32], 1, &dev).unwrap();
    // loss = 3 sum(a^2) + 4 sum(b): gradients 6a and 4.
    let loss = ((a.as_tensor().sqr().unwrap().sum_all().unwrap() * 3.0).unwrap()
        + (b.as_tensor().sum_all().unwrap() * 4.0).unwrap())
    .unwrap();
    let grads = loss.backward().unwrap();
    let vars = [a.clone(), b.clone(), unused];
    let raw: Vec<f64> = vec![6.0, 12.0, 18.0, 4.0, 4.0];
    let norm = |s: f64| raw.iter().map(|x| (x * s) * (x * s)).sum::<f64>().sqrt();
    let flat = |gs: &[Option<Tensor>]| -> Vec<f64> {
        gs.iter()
            .flatten()
            .flat_map(|g| g.to_vec1::<f32>().unwrap())
            .map(|x| x as f64)
            .collect()
    };
    // Scale 0.5: norm 11.7 > 10, clipped to 10 (up to the 1e-6 of clip_grad_norm_).
    let gs = clip_global_norm(&vars, &grads, 0.5, 10.0).unwrap();
    assert!(gs[2].is_none(), "an unused parameter has no gradient");
    let got = flat(&gs);
    let n = got.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert_relative_eq!(n, 10.0, max_relative = 1e-5);
    let coef = 10.0 / (norm(0.5) + 1e-6);
    for (g, r) in got.iter().zip(&raw) {
        assert_relative_eq!(*g, r * 0.5 * coef, max_relative = 1e-5);
    }
    // Scale 0.1: norm 2.3 <= 10, unchanged.
    let got = flat(&clip_global_norm(&vars, &grads, 0.1, 10.0).unwrap());
    for (g, r) in got.iter().zip(&raw) {
        assert_relative_eq!(*g, r * 0.1, max_relative = 1e-6);
    }
}

/// The config knows the switch's agent count and horizon, and rejects it elsewhere.
#[test]
fn config_agents_and_horizon() {
    let c3 = switch_config(3, 8, 4);
    assert_eq!((c3.agents(), c3.nsteps()), (3, 6));
    let c4 = switch_config(4, 8, 4);
    assert_eq!((c4.agents(), c4.nsteps()), (4, 10));
    let bad = |text: &str| {
        dlg_analyze::Config::from_toml(text, "t")
            .unwrap_err()
            .to_string()
    };
    let e = bad("game = \"dlg\"\nagents = 3\nseed = 1\nepochs = 1\nbatch = 4\n");
    assert!(e.contains("agents"), "{e}");
    let e = bad("game = \"switch\"\nagents = 1\nseed = 1\nepochs = 1\nbatch = 4\n");
    assert!(e.contains("agents") && e.contains("2..=16"), "{e}");
    let e =
        bad("game = \"switch\"\nseed = 1\nepochs = 1\nbatch = 4\n[train]\ngrad_clip_norm = -1.0\n");
    assert!(e.contains("train.grad_clip_norm"), "{e}");
    // Left out, the new fields change nothing in a config's text.
    let (_, dlg) = dlg_analyze::analyses::load("dlg").unwrap();
    let text = dlg.to_toml();
    assert!(
        !text.contains("agents") && !text.contains("grad_clip_norm"),
        "{text}"
    );
}
