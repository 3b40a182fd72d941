//! Exact no-communication floors of the lever games: the best expected success (probability of
//! the rewarded joint pull) of a pair of policies whose messages carry no content, beside the
//! naive "pull on arrival" value and the all-knowing oracle. A learned policy communicates only
//! if it beats the floor, not merely the naive value.
//!
//! Without message content each agent sees its own lever, its position, the step and whether
//! the channel is open ([`Game::comm_available`]); it may remember its whole history, and the
//! two agents may play different policies. The problem is a team problem with one common
//! reward, so a deterministic joint policy is optimal and it suffices to search those.
//!
//! # Method: outcome-equivalent plans
//!
//! A deterministic policy is replaced by the few facts of it that can matter (a *plan*), the
//! success of every pair of plans for every lever pair is simulated with the game itself, and
//! the team objective `sum_{lA,lB} P(lA) P(lB) s[lA][a(lA)][lB][b(lB)]` is maximised exactly:
//! for a fixed per-lever plan tuple of agent 1 the best response of agent 2 separates over its
//! own levers, so enumerating agent 1's tuples with agent 2's best response is exhaustive.
//! Plans with identical or dominated success rows are merged first (a dominated plan never
//! raises a non-negative weighted sum), which keeps the enumeration to a few thousand tuples.
//!
//! Why the plans lose nothing:
//! - **DLG and no-limit.** Nobody can go back to tile 1, so the channel, once closed, stays
//!   closed, and an agent's flag history is "open up to step c - 1, closed from step c". Its own
//!   positions follow from its own (deterministic) actions. So on its own lever a deterministic
//!   policy is one path while it stands on tile 1 with the channel open (stay or leave at each
//!   step: a departure step d) and, after it leaves or sees the channel closed at step c, an
//!   open-loop continuation, since nothing more is ever observed. The other agent sees the
//!   first agent only through the channel, i.e. through d, and the reward sees only the steps of
//!   the pulls (the first pull of anybody ends the trial). So the outcome of any pair of policies
//!   is fixed by each agent's (d, pull step on the open branch, pull step after a closing at
//!   each c <= d): the plan. Every plan is played by a policy (walk at once after committing,
//!   wait on the lever, pull at the planned step), and pull steps or departures after the last
//!   step at which any trial is still running ([`Game::earliest_joint_step`] or the episode
//!   limit) are all "never".
//! - **Waiting game, meta-controller games.** The channel's availability depends on the step
//!   only and every observation follows from the own lever and the step, so a policy is
//!   open-loop: its first pull step (waiting game) or its goal (meta-controllers) is the plan.
//!
//! # What comes out
//!
//! In the DLG the channel's closing turns out to be worth nothing: its floor (0.4375, e.g.
//! lever 2 pulls at step 3, levers 3 and 4 at step 5) is that of the no-limit and waiting games.
//! Intuitively, an agent learns something only by staying on tile 1 past step 2, which loses
//! every trial in which its lever is the larger one (that agent must walk at step 2 to arrive
//! by max(L) + 1), and what it can learn, whether the other walked at step 2, cannot tell the
//! other's lever 3 from 4, as both must walk at step 2 whenever they are the larger lever.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use super::{hierarchy, upper, Dlg, Game, GameKind, Upper, Waiting, DLG_LEVERS};

/// Success rates a report judges a learned policy against.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Floors {
    /// Both agents walk at once and pull on arrival (the meta-controllers: the goal of the own
    /// lever alone, i.e. the upper game's own value, the hierarchy's L - 1).
    pub naive: f64,
    /// The best pair of policies whose messages carry no content.
    pub no_comm: f64,
    /// The best team that sees both levers (1 wherever the episode limit allows a joint pull).
    pub oracle: f64,
}

/// The floors of a game with the optimal no-message joint policy, described in one line.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    pub floors: Floors,
    pub policy: String,
}

/// The floors of a game, None for games without a lever-pull success (memory, lower, switch).
pub fn floors(game: GameKind, nsteps: usize) -> Option<Floors> {
    optimum(game, nsteps).map(|o| o.floors)
}

/// [`floors`] of a game with `extra_tiles` in front of every lever (the waiting game's option,
/// [`Waiting::with_extra_tiles`]; `nsteps` the limit as played).
pub fn floors_with_extra_tiles(
    game: GameKind,
    nsteps: usize,
    extra_tiles: usize,
) -> Option<Floors> {
    optimum_with_extra_tiles(game, nsteps, extra_tiles).map(|o| o.floors)
}

/// The floors and the optimal no-message joint policy of `game` with episode limit `nsteps`
/// (None for memory, lower and switch). Computed once per game and limit, then cached.
pub fn optimum(game: GameKind, nsteps: usize) -> Option<Optimum> {
    optimum_with_extra_tiles(game, nsteps, 0)
}

/// [`optimum`] of a game with `extra_tiles` in front of every lever (only the waiting game has
/// them; any other game with extra tiles panics).
pub fn optimum_with_extra_tiles(
    game: GameKind,
    nsteps: usize,
    extra_tiles: usize,
) -> Option<Optimum> {
    type Key = (GameKind, usize, usize);
    static CACHE: OnceLock<Mutex<HashMap<Key, Optimum>>> = OnceLock::new();
    assert!(
        extra_tiles == 0 || game == GameKind::Waiting,
        "extra_tiles is an option of the waiting game"
    );
    let cache = CACHE.get_or_init(Default::default);
    let key = (game, nsteps, extra_tiles);
    if let Some(o) = cache.lock().expect("floor cache").get(&key) {
        return Some(o.clone());
    }
    let o = match game {
        GameKind::Dlg => dlg_solution(nsteps, true),
        GameKind::NoLimit => dlg_solution(nsteps, false),
        GameKind::Waiting => waiting_solution(nsteps, extra_tiles),
        GameKind::Upper => upper_solution(nsteps),
        GameKind::Memory | GameKind::Lower | GameKind::Switch => return None,
    };
    cache.lock().expect("floor cache").insert(key, o.clone());
    Some(o)
}

/// The DLG's no-message floor with episode limit `nsteps` and a one-line description of the
/// optimal joint policy.
pub fn dlg_optimum(nsteps: usize) -> (f64, String) {
    let o = optimum(GameKind::Dlg, nsteps).expect("the DLG has floors");
    (o.floors.no_comm, o.policy)
}

/// The floors of the hierarchical DLG's meta-controller: goals chosen from the own lever only
/// (the step-1 messages carry nothing), success iff both goals equal max(L) - 1 under the
/// hierarchy's lever distribution; naive = goal L - 1 ("pull on arrival").
pub fn hierarchy_floors() -> Floors {
    hierarchy_optimum_cached().floors
}

/// [`hierarchy_floors`]' no-message value with the optimal goals, described in one line.
pub fn hierarchy_optimum() -> (f64, String) {
    let o = hierarchy_optimum_cached();
    (o.floors.no_comm, o.policy.clone())
}

fn hierarchy_optimum_cached() -> &'static Optimum {
    static CACHE: OnceLock<Optimum> = OnceLock::new();
    CACHE.get_or_init(hierarchy_solution)
}

// ---------------------------------------------------------------------------------------------
// The exact team optimum over a table of plan-pair successes.

/// Per-lever plan pairs and their outcomes: `success[lA][a][lB][b]` for agent 1 playing plan
/// `a` with lever index `lA` and agent 2 plan `b` with lever index `lB`. Both agents draw their
/// plans from the same per-lever lists (the games are symmetric in the agents, the table is not
/// assumed to be).
///
/// Levers are drawn uniformly from a list, so P(lever) = weight / total with integer weights
/// (the lever's multiplicity in the list): the search compares exact integers and divides once.
struct Table {
    weights: Vec<u64>,
    total: u64,
    success: Vec<Vec<Vec<Vec<bool>>>>,
}

/// The optimum of a [`Table`]: value and the plan index per lever of each agent.
struct Solved {
    value: f64,
    plans: [Vec<usize>; 2],
}

impl Table {
    /// A table over the distinct values of `list` (ascending) with their multiplicities.
    fn new(list: &[u32], success: Vec<Vec<Vec<Vec<bool>>>>) -> Self {
        let weights = levers_of(list)
            .iter()
            .map(|l| list.iter().filter(|&&v| v == *l).count() as u64)
            .collect();
        Self {
            weights,
            total: list.len() as u64,
            success,
        }
    }

    fn n_levers(&self) -> usize {
        self.weights.len()
    }

    /// A success mass (sum of weight products) as a probability.
    fn probability(&self, mass: u64) -> f64 {
        mass as f64 / (self.total * self.total) as f64
    }

    fn n_plans(&self, lever: usize) -> usize {
        self.success[lever].len()
    }

    /// The plans of `agent` with lever `l` that no other plan of its dominates (identical
    /// outcome vectors keep the first): their outcomes against every plan of the other agent
    /// for every lever. Dropping the rest keeps the maximum, as weights are non-negative.
    fn undominated(&self, agent: usize, l: usize) -> Vec<usize> {
        let n_other: Vec<usize> = (0..self.n_levers()).map(|k| self.n_plans(k)).collect();
        let outcome = |p: usize| -> Vec<bool> {
            let mut v = Vec::new();
            for (k, &nk) in n_other.iter().enumerate() {
                for q in 0..nk {
                    v.push(if agent == 0 {
                        self.success[l][p][k][q]
                    } else {
                        self.success[k][q][l][p]
                    });
                }
            }
            v
        };
        let rows: Vec<Vec<bool>> = (0..self.n_plans(l)).map(outcome).collect();
        let covers = |big: &[bool], small: &[bool]| big.iter().zip(small).all(|(&b, &s)| b || !s);
        (0..rows.len())
            .filter(|&p| {
                !(0..rows.len())
                    .any(|q| q != p && covers(&rows[q], &rows[p]) && (rows[q] != rows[p] || q < p))
            })
            .collect()
    }

    /// The exact maximum: every tuple of agent 1's undominated plans, agent 2's best response
    /// per own lever. Ties keep the first tuple (plans are listed simplest first).
    fn solve(&self) -> Solved {
        let n = self.n_levers();
        let cand: [Vec<Vec<usize>>; 2] =
            [0, 1].map(|agent| (0..n).map(|l| self.undominated(agent, l)).collect());
        let mut best: Option<(u64, [Vec<usize>; 2])> = None;
        let mut idx = vec![0usize; n];
        loop {
            let a: Vec<usize> = (0..n).map(|l| cand[0][l][idx[l]]).collect();
            let mut mass = 0;
            let mut response = vec![0; n];
            for lb in 0..n {
                let mut top: Option<(u64, usize)> = None;
                for &b in &cand[1][lb] {
                    let v: u64 = (0..n)
                        .filter(|&la| self.success[la][a[la]][lb][b])
                        .map(|la| self.weights[la])
                        .sum();
                    if top.is_none_or(|(t, _)| v > t) {
                        top = Some((v, b));
                    }
                }
                let (v, b) = top.expect("every lever has a plan");
                mass += self.weights[lb] * v;
                response[lb] = b;
            }
            if best.as_ref().is_none_or(|(m, _)| mass > *m) {
                best = Some((mass, [a, response]));
            }
            // Next tuple (odometer over the levers, the first lever fastest).
            let mut l = 0;
            loop {
                if l == n {
                    let (mass, plans) = best.expect("at least one tuple");
                    return Solved {
                        value: self.probability(mass),
                        plans,
                    };
                }
                idx[l] += 1;
                if idx[l] < cand[0][l].len() {
                    break;
                }
                idx[l] = 0;
                l += 1;
            }
        }
    }

    /// The success of one joint plan choice, a plan index per lever and agent (None: that
    /// lever has no such plan and scores 0).
    fn value_of(&self, plans: [&[Option<usize>]; 2]) -> f64 {
        let n = self.n_levers();
        let mut mass = 0;
        for la in 0..n {
            for lb in 0..n {
                if let (Some(a), Some(b)) = (plans[0][la], plans[1][lb]) {
                    if self.success[la][a][lb][b] {
                        mass += self.weights[la] * self.weights[lb];
                    }
                }
            }
        }
        self.probability(mass)
    }

    /// Both levers seen: the best plan pair per lever pair.
    fn oracle(&self) -> f64 {
        let n = self.n_levers();
        let mut mass = 0;
        for la in 0..n {
            for lb in 0..n {
                if self.success[la]
                    .iter()
                    .any(|row| row[lb].iter().any(|&s| s))
                {
                    mass += self.weights[la] * self.weights[lb];
                }
            }
        }
        self.probability(mass)
    }
}

/// The distinct values of a lever list, ascending.
fn levers_of(list: &[u32]) -> Vec<u32> {
    let mut v = list.to_vec();
    v.sort_unstable();
    v.dedup();
    v
}

/// The last step at which any trial of `game` (reset to every lever pair) can still be
/// running: trials end at their earliest joint step or at the episode limit.
fn horizon(game: &dyn Game, nsteps: usize) -> usize {
    let latest = (0..game.batch())
        .map(|t| game.earliest_joint_step(t))
        .max()
        .unwrap_or(nsteps);
    latest.min(nsteps)
}

/// Every lever pair `[lA, lB]` of `levers`, `lA` slowest.
fn lever_pairs(levers: &[u32]) -> Vec<[u32; 2]> {
    levers
        .iter()
        .flat_map(|&a| levers.iter().map(move |&b| [a, b]))
        .collect()
}

/// The success table `[lA][a][lB][b]` from `run(lA, lB)`, which plays every plan pair of the
/// two levers as one batch, trial `a * n_plans(lB) + b`.
fn outcomes<P>(
    plans: &[Vec<P>],
    mut run: impl FnMut(usize, usize) -> Vec<bool>,
) -> Vec<Vec<Vec<Vec<bool>>>> {
    let n = plans.len();
    let mut success: Vec<Vec<Vec<Vec<bool>>>> = plans
        .iter()
        .map(|p| vec![vec![vec![]; n]; p.len()])
        .collect();
    for (la, rows) in success.iter_mut().enumerate() {
        for (lb, plans_b) in plans.iter().enumerate() {
            let won = run(la, lb);
            for (row, won_b) in rows.iter_mut().zip(won.chunks(plans_b.len())) {
                row[lb] = won_b.to_vec();
            }
        }
    }
    success
}

/// One line describing a joint choice: "both agents: ..." when the agents agree, else each.
fn describe_agents(per_agent: [Vec<String>; 2]) -> String {
    if per_agent[0] == per_agent[1] {
        format!("both agents: {}", per_agent[0].join("; "))
    } else {
        format!(
            "agent 1 ({}), agent 2 ({})",
            per_agent[0].join("; "),
            per_agent[1].join("; ")
        )
    }
}

/// Plays a batch of trials of `game` (already reset) to the end: `act(trial, agent, game)`
/// gives each agent's action (plans are feasible by construction: an illegal action is a bug
/// and panics). Returns whether each trial earned the joint-pull reward.
fn play<G: Game>(
    game: &mut G,
    nsteps: usize,
    mut act: impl FnMut(usize, usize, &G) -> usize,
) -> Vec<bool> {
    let batch = game.batch();
    let mut actions = vec![0; batch * 2];
    let mut rewards = vec![0.0f32; batch * 2];
    let mut terminal = vec![false; batch];
    let mut success = vec![false; batch];
    for _ in 1..=nsteps {
        if terminal.iter().all(|&t| t) {
            break;
        }
        for trial in 0..batch {
            for agent in 0..2 {
                let a = if game.is_terminal(trial) {
                    0
                } else {
                    act(trial, agent, game)
                };
                assert!(
                    game.legal_actions(trial, agent) & (1 << a) != 0,
                    "floor plan: illegal action {a} at step {}",
                    game.step_count()
                );
                actions[trial * 2 + agent] = a;
            }
        }
        game.step(&actions, &mut rewards, &mut terminal);
        for (s, r) in success.iter_mut().zip(rewards.chunks(2)) {
            *s |= r[0] > 0.0;
        }
    }
    success
}

// ---------------------------------------------------------------------------------------------
// DLG and no-limit game.

const STAY: usize = 0;
const FORWARD: usize = 1;
const PULL: usize = 2;

/// What one agent with one lever does (see the module docs for why this is all that matters).
#[derive(Debug, Clone, PartialEq)]
struct DlgPlan {
    /// The step at which it walks off tile 1 while the channel is still open.
    depart: usize,
    /// Its pull step after that departure (None: never).
    pull_open: Option<usize>,
    /// `(c, pull step)` for every step c <= depart at which it can see the channel closed while
    /// still on tile 1 (it then walks at once), ascending by c.
    pull_closed: Vec<(usize, Option<usize>)>,
}

impl DlgPlan {
    /// Its pull step after committing on `closed_at` (the closing step seen, None for its own
    /// departure on the open branch).
    fn pull_after(&self, closed_at: Branch) -> Option<usize> {
        match closed_at {
            Some(c) => {
                self.pull_closed
                    .iter()
                    .find(|&&(step, _)| step == c)
                    .expect("a closing the plan provides for")
                    .1
            }
            None => self.pull_open,
        }
    }
}

/// Every plan of an agent with `lever` whose steps lie within `horizon`, simplest first
/// (earliest departure, earliest pulls). Nobody can leave tile 1 before step `first_leave`, so
/// a closing can be seen from step `first_leave + 1` on. A pull step is feasible from the
/// lever's arrival on: leaving tile 1 at step s reaches lever L at step s + L - 1.
fn dlg_plans(lever: u32, first_leave: usize, horizon: usize) -> Vec<DlgPlan> {
    let pulls = |leave: usize| -> Vec<Option<usize>> {
        (leave + lever as usize - 1..=horizon)
            .map(Some)
            .chain([None])
            .collect()
    };
    let mut out = Vec::new();
    for depart in first_leave..=horizon.max(first_leave) {
        // Cartesian product over the closed branches.
        let mut closed: Vec<Vec<(usize, Option<usize>)>> = vec![vec![]];
        for c in first_leave + 1..=depart {
            closed = closed
                .into_iter()
                .flat_map(|prefix| {
                    pulls(c).into_iter().map(move |p| {
                        let mut v = prefix.clone();
                        v.push((c, p));
                        v
                    })
                })
                .collect();
        }
        for pull_open in pulls(depart) {
            for pull_closed in &closed {
                out.push(DlgPlan {
                    depart,
                    pull_open,
                    pull_closed: pull_closed.clone(),
                });
            }
        }
    }
    out
}

/// One agent playing a [`DlgPlan`] in one trial.
#[derive(Debug, Clone, Copy, Default)]
struct DlgAgent {
    /// Set once the agent has left tile 1 or seen the channel closed.
    committed: Option<Branch>,
}

impl DlgAgent {
    fn act(&mut self, plan: &DlgPlan, game: &Dlg, trial: usize, agent: usize) -> usize {
        let t = game.step_count();
        let mut obs = [0u32; 2];
        game.observe(trial, agent, &mut obs);
        let [lever, x] = obs;
        if self.committed.is_none() && t >= 2 && x == 1 && !game.comm_available(trial, agent) {
            self.committed = Some(Some(t));
        }
        match self.committed {
            None if t == plan.depart => {
                self.committed = Some(None);
                FORWARD
            }
            None => STAY,
            Some(branch) => match plan.pull_after(branch) {
                Some(p) if t == p => {
                    assert!(x == lever, "floor plan pulls off its lever");
                    PULL
                }
                Some(_) if x < lever => FORWARD,
                _ => STAY,
            },
        }
    }
}

/// The branch a plan commits on: the closing step it saw on tile 1, None for its own departure.
type Branch = Option<usize>;

/// The plan tables of the DLG (`comm_limited`) or the no-limit game, with the branch each plan
/// took in each trial (for the description): `taken[lA][lB][a * n_plans(lB) + b]` = [branch of
/// agent 1, branch of agent 2], None where the trial ended first.
struct DlgTable {
    levers: Vec<u32>,
    first_leave: usize,
    plans: Vec<Vec<DlgPlan>>,
    table: Table,
    taken: Vec<Vec<Vec<[Option<Branch>; 2]>>>,
}

fn dlg_table(nsteps: usize, comm_limited: bool) -> DlgTable {
    let levers = levers_of(&DLG_LEVERS);
    let h = horizon(
        &Dlg::from_levers(nsteps, comm_limited, &lever_pairs(&levers)),
        nsteps,
    );
    // The forced stay at step 1 (if the rules have it) shows as "forward" being illegal there.
    let first_leave = if Dlg::from_levers(nsteps, comm_limited, &[[2, 2]]).legal_actions(0, 0)
        & (1 << FORWARD)
        == 0
    {
        2
    } else {
        1
    };
    let plans: Vec<Vec<DlgPlan>> = levers
        .iter()
        .map(|&l| dlg_plans(l, first_leave, h))
        .collect();
    let n = levers.len();
    let mut taken = vec![vec![vec![]; n]; n];
    let success = outcomes(&plans, |la, lb| {
        let (na, nb) = (plans[la].len(), plans[lb].len());
        let mut game = Dlg::from_levers(
            nsteps,
            comm_limited,
            &vec![[levers[la], levers[lb]]; na * nb],
        );
        let mut agents = vec![[DlgAgent::default(); 2]; na * nb];
        let won = play(&mut game, nsteps, |trial, agent, g| {
            let plan = if agent == 0 {
                &plans[la][trial / nb]
            } else {
                &plans[lb][trial % nb]
            };
            agents[trial][agent].act(plan, g, trial, agent)
        });
        taken[la][lb] = agents.iter().map(|s| s.map(|s| s.committed)).collect();
        won
    });
    DlgTable {
        table: Table::new(&DLG_LEVERS, success),
        first_leave,
        levers,
        plans,
        taken,
    }
}

fn step_phrase(pull: Option<usize>) -> String {
    match pull {
        Some(p) => format!("pull at step {p}"),
        None => "never pull".into(),
    }
}

/// The plan of `agent` with lever index `l`, naming only the branches it takes against the
/// other agent's chosen plans.
fn describe_dlg_plan(t: &DlgTable, solved: &Solved, agent: usize, l: usize) -> String {
    let plan = &t.plans[l][solved.plans[agent][l]];
    let mut branches: Vec<Branch> = Vec::new();
    for k in 0..t.levers.len() {
        let (la, lb) = if agent == 0 { (l, k) } else { (k, l) };
        let (a, b) = (solved.plans[0][la], solved.plans[1][lb]);
        if let Some(branch) = t.taken[la][lb][a * t.plans[lb].len() + b][agent] {
            if !branches.contains(&branch) {
                branches.push(branch);
            }
        }
    }
    branches.sort();
    let mut parts = Vec::new();
    for branch in branches {
        parts.push(match branch {
            None if plan.depart == t.first_leave => {
                format!(
                    "walk at step {}, {}",
                    plan.depart,
                    step_phrase(plan.pull_open)
                )
            }
            None => format!(
                "stay on tile 1 until step {} while the channel is open, then walk, {}",
                plan.depart,
                step_phrase(plan.pull_open)
            ),
            Some(c) => format!(
                "if the channel closes at step {c}, walk, {}",
                step_phrase(plan.pull_after(Some(c)))
            ),
        });
    }
    if parts.is_empty() {
        // The episode ends before the plan does anything.
        parts.push("stay on tile 1".into());
    }
    format!("lever {}: {}", t.levers[l], parts.join(", "))
}

fn dlg_solution(nsteps: usize, comm_limited: bool) -> Optimum {
    let t = dlg_table(nsteps, comm_limited);
    let solved = t.table.solve();
    // Pull on arrival: walk at once, pull when the lever is reached.
    let naive: Vec<Option<usize>> = t
        .levers
        .iter()
        .zip(&t.plans)
        .map(|(&l, plans)| {
            let arrive = Some(t.first_leave + l as usize - 1).filter(|&s| s <= nsteps);
            plans.iter().position(|p| {
                p.depart == t.first_leave && p.pull_open == arrive && p.pull_closed.is_empty()
            })
        })
        .collect();
    let describe = |agent| {
        (0..t.levers.len())
            .map(|l| describe_dlg_plan(&t, &solved, agent, l))
            .collect()
    };
    Optimum {
        floors: Floors {
            naive: t.table.value_of([&naive, &naive]),
            no_comm: solved.value,
            oracle: t.table.oracle(),
        },
        policy: describe_agents([describe(0), describe(1)]),
    }
}

// ---------------------------------------------------------------------------------------------
// Waiting game: the plan is the pull step.

fn waiting_solution(nsteps: usize, extra_tiles: usize) -> Optimum {
    const PULL: usize = 1;
    // The lever list as played: every lever `extra_tiles` further (same probabilities).
    let list: Vec<u32> = DLG_LEVERS.iter().map(|l| l + extra_tiles as u32).collect();
    let levers = levers_of(&list);
    let game_of = |levers: &[[u32; 2]]| {
        let mut g = Waiting::with_extra_tiles(nsteps, extra_tiles);
        g.reset_with_levers(levers);
        g
    };
    let h = horizon(&game_of(&lever_pairs(&levers)), nsteps);
    // Pull is legal from step L on (the game walks the agent to its lever).
    let plans: Vec<Vec<Option<usize>>> = levers
        .iter()
        .map(|&l| (l as usize..=h).map(Some).chain([None]).collect())
        .collect();
    let n = levers.len();
    let success = outcomes(&plans, |la, lb| {
        let (na, nb) = (plans[la].len(), plans[lb].len());
        let mut game = game_of(&vec![[levers[la], levers[lb]]; na * nb]);
        play(&mut game, nsteps, |trial, agent, g| {
            let pull = if agent == 0 {
                plans[la][trial / nb]
            } else {
                plans[lb][trial % nb]
            };
            if pull == Some(g.step_count()) {
                PULL
            } else {
                0
            }
        })
    });
    let table = Table::new(&list, success);
    let solved = table.solve();
    let naive: Vec<Option<usize>> = levers
        .iter()
        .zip(&plans)
        .map(|(&l, p)| p.iter().position(|&s| s == Some(l as usize)))
        .collect();
    let describe = |agent: usize| {
        (0..n)
            .map(|l| {
                format!(
                    "lever {}: {}",
                    levers[l],
                    step_phrase(plans[l][solved.plans[agent][l]])
                )
            })
            .collect()
    };
    Optimum {
        floors: Floors {
            naive: table.value_of([&naive, &naive]),
            no_comm: solved.value,
            oracle: table.oracle(),
        },
        policy: describe_agents([describe(0), describe(1)]),
    }
}

// ---------------------------------------------------------------------------------------------
// Meta-controller games: the plan is the goal.

/// The goal table of a meta-controller game whose lever values are drawn uniformly from
/// `list`: `win(values, goals)` says whether a goal pair wins; naive goal = `naive(value)`.
fn goal_solution(
    list: &[u32],
    goals: &[u32],
    win: impl Fn([u32; 2], [u32; 2]) -> bool,
    naive: impl Fn(u32) -> u32,
    what: &str,
) -> Optimum {
    let values = levers_of(list);
    let n = values.len();
    let plans = vec![goals.to_vec(); n];
    let success = outcomes(&plans, |la, lb| {
        goals
            .iter()
            .flat_map(|&ga| goals.iter().map(move |&gb| [ga, gb]))
            .map(|g| win([values[la], values[lb]], g))
            .collect()
    });
    let table = Table::new(list, success);
    let solved = table.solve();
    let naive: Vec<Option<usize>> = values
        .iter()
        .map(|&v| goals.iter().position(|&g| g == naive(v)))
        .collect();
    let describe = |agent: usize| {
        (0..n)
            .map(|l| {
                format!(
                    "{what} {}: goal {}",
                    values[l], goals[solved.plans[agent][l]]
                )
            })
            .collect()
    };
    Optimum {
        floors: Floors {
            naive: table.value_of([&naive, &naive]),
            no_comm: solved.value,
            oracle: table.oracle(),
        },
        policy: describe_agents([describe(0), describe(1)]),
    }
}

/// The stand-alone meta-controller game, played by the game itself (goals at step 2).
fn upper_solution(nsteps: usize) -> Optimum {
    let goals = [1, 2, 3];
    goal_solution(
        &upper::VALUES,
        &goals,
        |values, goals| {
            let mut game = Upper::from_levers(nsteps, &[values]);
            play(&mut game, nsteps, |_, agent, g| {
                if g.step_count() == 2 {
                    goals[agent] as usize - 1
                } else {
                    0
                }
            })[0]
        },
        |v| v,
        "value",
    )
}

/// The hierarchical DLG's meta-controller: both goals must be the coordinating goal.
fn hierarchy_solution() -> Optimum {
    let goals: Vec<u32> = (1..=hierarchy::MAX_GOAL).collect();
    goal_solution(
        &hierarchy::LEVERS,
        &goals,
        |levers, goals| {
            goals
                .iter()
                .all(|&g| g == hierarchy::coordinating_goal(levers))
        },
        |l| l - 1,
        "lever",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plays one DLG trial of two plans and says whether it paid.
    fn wins(levers: [u32; 2], plans: [&DlgPlan; 2]) -> bool {
        let mut game = Dlg::from_levers(8, true, &[levers]);
        let mut agents = [DlgAgent::default(); 2];
        play(&mut game, 8, |_, agent, g| {
            agents[agent].act(plans[agent], g, 0, agent)
        })[0]
    }

    /// A plan with closing branches from step 3 on (the DLG's forced stay).
    fn plan(depart: usize, pull_open: Option<usize>, closed: &[Option<usize>]) -> DlgPlan {
        DlgPlan {
            depart,
            pull_open,
            pull_closed: (3..).zip(closed.iter().copied()).collect(),
        }
    }

    #[test]
    fn a_plan_reacts_to_the_channel_closing() {
        // Lever 2 listens on tile 1 at step 3: closed (the other walked at step 2) -> pull at 4,
        // still open -> walk at step 3 and pull at step 5.
        let listener = plan(3, Some(5), &[Some(4)]);
        let walks_at_2 = plan(2, Some(4), &[]);
        let walks_at_3 = plan(3, Some(5), &[Some(5)]);
        assert!(wins([2, 3], [&listener, &walks_at_2]));
        assert!(!wins([2, 3], [&plan(3, Some(5), &[Some(5)]), &walks_at_2]));
        // A lever 3 that stays at step 2 reaches its lever at step 5, the joint step of a 4.
        assert!(!wins([2, 3], [&listener, &walks_at_3]));
        assert!(wins([4, 3], [&plan(2, Some(5), &[]), &walks_at_3]));
    }

    #[test]
    fn plans_are_feasible_and_distinct() {
        for lever in 2..=4 {
            let plans = dlg_plans(lever, 2, 5);
            for (i, p) in plans.iter().enumerate() {
                assert!(!plans[..i].contains(p), "{p:?} listed twice");
                let arrive = |leave: usize| leave + lever as usize - 1;
                assert!(p.pull_open.is_none_or(|t| t >= arrive(p.depart)), "{p:?}");
                for &(c, pull) in &p.pull_closed {
                    assert!(pull.is_none_or(|t| t >= arrive(c)), "{p:?}");
                }
            }
        }
        // Lever 2, pull choices (open branch x closings at 3, 4, 5) per departure step 2..=5:
        // 4, 3 x 3, 2 x 3 x 2, 1 x 3 x 2 x 1.
        assert_eq!(dlg_plans(2, 2, 5).len(), 4 + 9 + 12 + 6);
    }
}
