//! The no-communication floors (`game::floor`) against an independent brute force: the rules
//! re-implemented here after the original code's games (SimplePlan.lua, WaitingPlan.lua,
//! UpperPlan.lua, HierarchyPlan.lua), every deterministic policy of one agent enumerated, and
//! the other agent's exact best response over all its deterministic policies by dynamic
//! programming over its information states. Plus hand-computed values.

use std::collections::{BTreeMap, HashMap};

use approx::assert_abs_diff_eq;
use dlg_analyze::game::floor::{
    dlg_optimum, floors, floors_with_extra_tiles, hierarchy_floors, hierarchy_optimum, optimum,
    optimum_with_extra_tiles, Floors,
};
use dlg_analyze::game::GameKind;

/// DLG levers (2, 2, 3, 4) drawn by a uniform index.
const LEVERS: [(u32, f64); 3] = [(2, 0.5), (3, 0.25), (4, 0.25)];

// ---------------------------------------------------------------------------------------------
// The DLG's rules, written afresh.

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Act {
    Stay,
    Forward,
    Pull,
}

#[derive(Debug, Clone, Copy)]
struct Rules {
    nsteps: usize,
    /// Messages only while both stand on tile 1 (DLG) or at every step after the first.
    comm_limited: bool,
    /// Step 1 allows only "stay" off the lever (the real rule; false only to show that the
    /// comparison notices a changed rule).
    forced_stay: bool,
}

impl Rules {
    /// The only step a joint pull can happen: both agents can stand on their levers no earlier
    /// (lever L is reached at step L, one later with the forced stay), and the trial ends there.
    fn earliest(&self, la: u32, lb: u32) -> usize {
        la.max(lb) as usize + self.forced_stay as usize
    }

    /// Every trial has ended after this step (earliest joint step or episode limit), so no
    /// action after it can change an outcome.
    fn horizon(&self) -> usize {
        self.nsteps.min(self.earliest(4, 4))
    }

    /// The first step an agent can leave tile 1.
    fn first_leave(&self) -> usize {
        if self.forced_stay {
            2
        } else {
            1
        }
    }

    fn legal(&self, t: usize, x: u32, lever: u32) -> Vec<Act> {
        if x == lever {
            vec![Act::Stay, Act::Forward, Act::Pull]
        } else if self.forced_stay && t == 1 {
            vec![Act::Stay]
        } else {
            vec![Act::Stay, Act::Forward]
        }
    }

    /// The availability flag an agent on tile `x` sees at step `t`.
    fn flag(&self, t: usize, x: u32, other_on_tile1: bool) -> bool {
        t > 1 && (!self.comm_limited || (x == 1 && other_on_tile1))
    }
}

/// A node of an agent's information tree: the step and the flags seen at steps 1..=t (its
/// positions follow from its own deterministic actions, its lever is fixed).
type Key = (usize, Vec<bool>);
type Policy = HashMap<Key, Act>;

/// Every deterministic policy of an agent with `lever` on the histories the rules can produce
/// from node (t, x, flags), as lists of (node, action). A pull ends the trial (nothing after it
/// is reachable); so does the horizon.
fn policies(r: &Rules, lever: u32, t: usize, x: u32, flags: &[bool]) -> Vec<Vec<(Key, Act)>> {
    if t > r.horizon() {
        return vec![vec![]];
    }
    let key: Key = (t, flags.to_vec());
    let mut out = Vec::new();
    for a in r.legal(t, x, lever) {
        if a == Act::Pull {
            out.push(vec![(key.clone(), a)]);
            continue;
        }
        let x2 = x + (a == Act::Forward) as u32;
        // The flags possible at t + 1: the other agent may still stand on tile 1, or may have
        // left at some step <= t unless the channel already showed it gone (nobody returns).
        let seen_gone = flags.iter().skip(1).any(|&f| !f);
        let mut next = vec![];
        if !seen_gone {
            next.push(r.flag(t + 1, x2, true));
        }
        if t >= r.first_leave() || seen_gone {
            next.push(r.flag(t + 1, x2, false));
        }
        next.dedup();
        let mut combos: Vec<Vec<(Key, Act)>> = vec![vec![(key.clone(), a)]];
        for f in next {
            let mut fl = flags.to_vec();
            fl.push(f);
            let subs = policies(r, lever, t + 1, x2, &fl);
            combos = combos
                .iter()
                .flat_map(|c| {
                    subs.iter().map(move |s| {
                        let mut v = c.clone();
                        v.extend(s.iter().cloned());
                        v
                    })
                })
                .collect();
        }
        out.extend(combos);
    }
    out
}

/// (departure step off tile 1, first pull step) of `policy` when the other agent stands on
/// tile 1 up to step `other_leaves` (then walks off) and never pulls.
fn alone(r: &Rules, policy: &Policy, other_leaves: Option<usize>) -> Behaviour {
    let (mut x, mut flags, mut dep) = (1, vec![], None);
    for t in 1..=r.horizon() {
        flags.push(r.flag(t, x, other_leaves.is_none_or(|d| t <= d)));
        match policy[&(t, flags.clone())] {
            Act::Pull => return (dep, Some(t)),
            Act::Forward => {
                if x == 1 {
                    dep = Some(t);
                }
                x += 1;
            }
            Act::Stay => {}
        }
    }
    (dep, None)
}

/// An agent's policy as the other agent meets it: for every step at which the other may walk
/// off tile 1 (None = never), this agent's (departure, first pull). The other agent sees this
/// agent only through the flag (its stay on tile 1) and the reward sees only the pulls, so two
/// policies with equal signatures are interchangeable against every policy of the other. The
/// departure is kept only where the other can see it: a closing at a step at which the other
/// still stands on tile 1 within the horizon (None otherwise).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Signature(Vec<(Option<usize>, Behaviour)>);

/// (departure step off tile 1, first pull step), None = never within the horizon.
type Behaviour = (Option<usize>, Option<usize>);

impl Signature {
    fn against(&self, other_leaves: Option<usize>) -> Behaviour {
        self.0
            .iter()
            .find(|(d, _)| *d == other_leaves)
            .expect("every departure step listed")
            .1
    }
}

/// All deterministic policies of an agent with `lever`, up to equal signatures.
fn signature_classes(r: &Rules, lever: u32) -> Vec<Signature> {
    let departures: Vec<Option<usize>> = (r.first_leave()..=r.horizon())
        .map(Some)
        .chain([None])
        .collect();
    let mut classes = BTreeMap::new();
    for p in policies(r, lever, 1, 1, &[false]) {
        let policy: Policy = p.into_iter().collect();
        let sig = Signature(
            departures
                .iter()
                .map(|&d| {
                    let (dep, pull) = alone(r, &policy, d);
                    let watched = d.unwrap_or(r.horizon()).min(r.horizon());
                    (d, (dep.filter(|&s| s < watched), pull))
                })
                .collect(),
        );
        classes.insert(sig, ());
    }
    classes.into_keys().collect()
}

/// Agent 2's exact best response with lever `lb` to agent 1's policies `sigs` (one per lever
/// of [`LEVERS`]): the maximum over all its deterministic policies of the success mass, by
/// recursion over its information states (step, position, own departure, flags), `w[k]` the
/// probability of agent 1's lever k together with this history and a still-running trial.
fn best_response(
    r: &Rules,
    lb: u32,
    sigs: &[&Signature; 3],
    t: usize,
    x: u32,
    dep: Option<usize>,
    w: [f64; 3],
) -> f64 {
    if t > r.horizon() || w.iter().all(|&v| v == 0.0) {
        return 0.0;
    }
    let mut best = f64::MIN;
    for a in r.legal(t, x, lb) {
        let x2 = x + (a == Act::Forward) as u32;
        let dep2 = dep.or((x == 1 && a == Act::Forward).then_some(t));
        let (mut gain, mut open, mut closed) = (0.0, [0.0; 3], [0.0; 3]);
        for k in 0..3 {
            if w[k] == 0.0 {
                continue;
            }
            // Agent 1 has met agent 2 walking off at `dep`, or still on tile 1 (then its
            // behaviour up to now is that against a partner who never leaves).
            let (_, a_pull) = sigs[k].against(dep);
            let a_pulls = a_pull == Some(t);
            let b_pulls = a == Act::Pull;
            if a_pulls && b_pulls {
                gain += w[k];
            } else if a_pulls || b_pulls || t == r.earliest(LEVERS[k].0, lb) || t == r.nsteps {
                // A single pull, the earliest joint step or the episode limit ends the trial.
            } else {
                let (a_dep, _) = sigs[k].against(None);
                let a_on = a_dep.is_none_or(|d| t < d);
                if r.flag(t + 1, x2, a_on) {
                    open[k] += w[k];
                } else {
                    closed[k] += w[k];
                }
            }
        }
        let v = gain
            + best_response(r, lb, sigs, t + 1, x2, dep2, open)
            + best_response(r, lb, sigs, t + 1, x2, dep2, closed);
        best = best.max(v);
    }
    best
}

/// The exact no-message optimum: every policy class tuple of agent 1, agent 2's best response.
fn brute_force(r: &Rules) -> f64 {
    let classes: Vec<Vec<Signature>> = LEVERS
        .iter()
        .map(|&(l, _)| signature_classes(r, l))
        .collect();
    let prior = LEVERS.map(|(_, p)| p);
    let mut best = 0.0f64;
    for s2 in &classes[0] {
        for s3 in &classes[1] {
            for s4 in &classes[2] {
                let sigs = [s2, s3, s4];
                let v: f64 = LEVERS
                    .iter()
                    .map(|&(lb, p)| p * best_response(r, lb, &sigs, 1, 1, None, prior))
                    .sum();
                best = best.max(v);
            }
        }
    }
    best
}

fn dlg_rules(nsteps: usize, comm_limited: bool) -> Rules {
    Rules {
        nsteps,
        comm_limited,
        forced_stay: true,
    }
}

#[test]
fn dlg_floor_matches_brute_force_at_every_episode_limit() {
    for nsteps in 1..=8 {
        let product = floors(GameKind::Dlg, nsteps).unwrap().no_comm;
        let brute = brute_force(&dlg_rules(nsteps, true));
        assert_abs_diff_eq!(product, brute, epsilon = 1e-12);
    }
}

#[test]
fn no_limit_floor_matches_brute_force_at_every_episode_limit() {
    for nsteps in 1..=8 {
        let product = floors(GameKind::NoLimit, nsteps).unwrap().no_comm;
        let brute = brute_force(&dlg_rules(nsteps, false));
        assert_abs_diff_eq!(product, brute, epsilon = 1e-12);
    }
}

#[test]
fn brute_force_notices_a_changed_rule() {
    // Without the forced stay at step 1 every lever is reached a step earlier, so at episode
    // limits 2 to 4 more trials can succeed (at 1 none can, from 5 on the floor is the same):
    // the comparison above would fail.
    let differs = (1..=8).filter(|&n| {
        let changed = Rules {
            nsteps: n,
            comm_limited: true,
            forced_stay: false,
        };
        (brute_force(&changed) - floors(GameKind::Dlg, n).unwrap().no_comm).abs() > 1e-6
    });
    assert_eq!(differs.collect::<Vec<_>>(), vec![2, 3, 4]);
}

#[test]
fn dlg_floors_by_hand() {
    let f = floors(GameKind::Dlg, 8).unwrap();
    // Pull on arrival wins iff the levers are equal: sum P(L)^2.
    assert_abs_diff_eq!(f.naive, 0.25 + 0.0625 + 0.0625, epsilon = 1e-12);
    // "Pull at step 5" wins whenever a lever is 4: 1 - 0.75^2, and nothing beats it.
    assert_abs_diff_eq!(f.no_comm, 1.0 - 0.75 * 0.75, epsilon = 1e-12);
    assert_abs_diff_eq!(f.oracle, 1.0, epsilon = 1e-12);
    // Episode limit 4 cuts every trial with a lever 4 (joint step 5): oracle P(both <= 3).
    let short = floors(GameKind::Dlg, 4).unwrap();
    assert_abs_diff_eq!(short.oracle, 0.75 * 0.75, epsilon = 1e-12);
    assert_abs_diff_eq!(short.naive, 0.25 + 0.0625, epsilon = 1e-12);
    assert_floors(floors(GameKind::NoLimit, 8).unwrap(), f);
}

fn assert_floors(got: Floors, want: Floors) {
    assert_abs_diff_eq!(got.naive, want.naive, epsilon = 1e-12);
    assert_abs_diff_eq!(got.no_comm, want.no_comm, epsilon = 1e-12);
    assert_abs_diff_eq!(got.oracle, want.oracle, epsilon = 1e-12);
}

#[test]
fn dlg_optimum_is_described() {
    let (value, policy) = dlg_optimum(8);
    assert_abs_diff_eq!(
        value,
        floors(GameKind::Dlg, 8).unwrap().no_comm,
        epsilon = 0.0
    );
    for l in ["lever 2: ", "lever 3: ", "lever 4: "] {
        assert!(policy.contains(l), "{policy}");
    }
    assert!(policy.contains("pull at step 5"), "{policy}");
}

// ---------------------------------------------------------------------------------------------
// Games whose every observation follows from the own lever and the step: a policy is its first
// pull step (waiting game) or its goal (meta-controllers), so all maps lever -> choice of both
// agents are enumerated.

/// Every map from the levers of `dist` to `options(lever)`.
fn maps(
    dist: &[(u32, f64)],
    options: &dyn Fn(u32) -> Vec<Option<usize>>,
) -> Vec<Vec<Option<usize>>> {
    let mut out = vec![vec![]];
    for &(l, _) in dist {
        out = out
            .into_iter()
            .flat_map(|m: Vec<Option<usize>>| {
                options(l).into_iter().map(move |o| {
                    let mut m = m.clone();
                    m.push(o);
                    m
                })
            })
            .collect();
    }
    out
}

/// Best team value over all pairs of maps, `wins(la, lb, choice_a, choice_b)`.
fn best_pair(
    dist: &[(u32, f64)],
    options: &dyn Fn(u32) -> Vec<Option<usize>>,
    wins: &dyn Fn(u32, u32, Option<usize>, Option<usize>) -> bool,
) -> f64 {
    let all = maps(dist, options);
    let mut best = 0.0f64;
    for ma in &all {
        for mb in &all {
            let mut v = 0.0;
            for (i, &(la, pa)) in dist.iter().enumerate() {
                for (j, &(lb, pb)) in dist.iter().enumerate() {
                    if wins(la, lb, ma[i], mb[j]) {
                        v += pa * pb;
                    }
                }
            }
            best = best.max(v);
        }
    }
    best
}

/// The waiting game step by step: the game walks both agents (x = min(t, L)), pull is legal from
/// step L on; both pull: won; one pulls, both on their levers, or the limit: over.
fn waiting_wins(nsteps: usize, la: u32, lb: u32, ta: Option<usize>, tb: Option<usize>) -> bool {
    for t in 1..=nsteps {
        let (pa, pb) = (ta == Some(t), tb == Some(t));
        if pa && pb {
            return true;
        }
        let both_on = t >= la as usize && t >= lb as usize;
        if pa || pb || both_on {
            return false;
        }
    }
    false
}

#[test]
fn waiting_floor_matches_brute_force_and_hand_values() {
    for nsteps in 1..=8 {
        let options = |l: u32| -> Vec<Option<usize>> {
            (l as usize..=nsteps).map(Some).chain([None]).collect()
        };
        let brute = best_pair(&LEVERS, &options, &|la, lb, a, b| {
            waiting_wins(nsteps, la, lb, a, b)
        });
        let f = floors(GameKind::Waiting, nsteps).unwrap();
        assert_abs_diff_eq!(f.no_comm, brute, epsilon = 1e-12);
    }
    // Pull on arrival wins iff the levers are equal; everybody pulling at step 4 wins iff a
    // lever is 4.
    let want = Floors {
        naive: 0.375,
        no_comm: 1.0 - 0.75 * 0.75,
        oracle: 1.0,
    };
    assert_floors(floors(GameKind::Waiting, 8).unwrap(), want);
}

/// The waiting game with k extra tiles: levers (2, 2, 3, 4) + k, the limit as played
/// `nsteps + k`; the brute force plays the shifted levers with the same rules.
#[test]
fn waiting_floor_with_extra_tiles_matches_brute_force() {
    for k in [1usize, 2, 4] {
        let shifted: Vec<(u32, f64)> = LEVERS.iter().map(|&(l, p)| (l + k as u32, p)).collect();
        for base in [2usize, 3, 8] {
            let nsteps = base + k;
            let options = |l: u32| -> Vec<Option<usize>> {
                (l as usize..=nsteps).map(Some).chain([None]).collect()
            };
            let brute = best_pair(&shifted, &options, &|la, lb, a, b| {
                waiting_wins(nsteps, la, lb, a, b)
            });
            let f = floors_with_extra_tiles(GameKind::Waiting, nsteps, k).unwrap();
            assert_abs_diff_eq!(f.no_comm, brute, epsilon = 1e-12);
            // Shifting every lever and the limit by k changes nothing but the step numbers.
            assert_floors(f, floors(GameKind::Waiting, base).unwrap());
        }
        let o = optimum_with_extra_tiles(GameKind::Waiting, 8 + k, k).unwrap();
        assert!(
            o.policy.contains(&format!("lever {}: ", 4 + k)),
            "k = {k}: {}",
            o.policy
        );
    }
    // The config's floors are those of the game it builds.
    let mut cfg = dlg_analyze::config::Config::from_toml(
        "game = \"waiting\"\nseed = 1\nepochs = 1\nbatch = 2\nextra_tiles = 2\n",
        "test",
    )
    .unwrap();
    assert_eq!(cfg.nsteps(), 10);
    assert_floors(
        cfg.floors().unwrap(),
        floors_with_extra_tiles(GameKind::Waiting, 10, 2).unwrap(),
    );
    cfg.extra_tiles = 0;
    assert_floors(cfg.floors().unwrap(), floors(GameKind::Waiting, 8).unwrap());
}

#[test]
fn upper_floor_matches_brute_force_and_hand_values() {
    let values = [(1, 0.5), (2, 0.25), (3, 0.25)];
    let goals = |_: u32| -> Vec<Option<usize>> { (1..=3).map(Some).collect() };
    // Goals are chosen and paid at step 2 only: both must be max(values).
    let brute = best_pair(&values, &goals, &|va, vb, a, b| {
        let m = Some(va.max(vb) as usize);
        a == m && b == m
    });
    assert_abs_diff_eq!(brute, 0.4375, epsilon = 1e-12);
    let f = floors(GameKind::Upper, 2).unwrap();
    assert_abs_diff_eq!(f.no_comm, brute, epsilon = 1e-12);
    assert_abs_diff_eq!(f.naive, 0.375, epsilon = 1e-12);
    assert_abs_diff_eq!(f.oracle, 1.0, epsilon = 1e-12);
    // An episode of one step never reaches the goal step.
    let none = Floors {
        naive: 0.0,
        no_comm: 0.0,
        oracle: 0.0,
    };
    assert_floors(floors(GameKind::Upper, 1).unwrap(), none);
}

#[test]
fn hierarchy_floor_matches_brute_force_and_hand_values() {
    let levers = [(2, 0.6), (3, 0.3), (4, 0.1)];
    let goals = |_: u32| -> Vec<Option<usize>> { (1..=3).map(Some).collect() };
    let brute = best_pair(&levers, &goals, &|la, lb, a, b| {
        let g = Some(la.max(lb) as usize - 1);
        a == g && b == g
    });
    let f = hierarchy_floors();
    assert_abs_diff_eq!(f.no_comm, brute, epsilon = 1e-12);
    // Goal L - 1 wins iff the levers are equal: 0.36 + 0.09 + 0.01, and that is the optimum.
    assert_abs_diff_eq!(f.naive, 0.46, epsilon = 1e-12);
    assert_abs_diff_eq!(f.no_comm, 0.46, epsilon = 1e-12);
    assert_abs_diff_eq!(f.oracle, 1.0, epsilon = 1e-12);
    let (v, policy) = hierarchy_optimum();
    assert_abs_diff_eq!(v, f.no_comm, epsilon = 0.0);
    assert!(policy.contains("lever 4: goal 3"), "{policy}");
}

#[test]
fn games_without_a_joint_pull_have_no_floors() {
    for g in [GameKind::Memory, GameKind::Lower, GameKind::Switch] {
        assert_eq!(floors(g, g.default_nsteps()), None);
        assert!(optimum(g, g.default_nsteps()).is_none());
    }
}
