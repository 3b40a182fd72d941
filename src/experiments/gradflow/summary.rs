//! The report's numbers: tables per seed, checkpoint and lag; headline statistics at the key
//! epoch; the verdict on which factor accounts for the DLG's smaller message gradients.

use std::collections::BTreeMap;

use serde::Serialize;

use super::sweep::{self, LagFit, SweepRow};
use super::{GameId, GradflowRuns, SeedFlow};
use crate::learn::stop::RunSeconds;
use crate::probe::gradflow::{FlowStats, Mean};
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{bootstrap_log_ratio, geometric_mean_std, mean, sig, Interval, Table};

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: usize,
    pub key_epoch: usize,
    /// Seed means of the per-seed statistics (`game/statistic@epoch`).
    pub headline: BTreeMap<String, f64>,
    /// The per-seed values behind `headline` (seed order).
    pub per_seed: BTreeMap<String, Vec<f64>>,
    /// The regression baseline's statistics: every per-seed statistic (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    /// Ratios long-term test / DLG at the key epoch (geometric means over seeds): plain keys
    /// for the long-term test with its own cell, `matched/...` with the DLG's cell; and the lag
    /// sweep's fit (`lag_sweep/...`).
    pub ratios: BTreeMap<String, f64>,
    /// The lag sweep's points at the key epoch (empty without a sweep).
    pub lag_sweep: Vec<SweepRow>,
    pub lag_fit: Option<LagFit>,
    /// The same fit of the sweep with the DLG's cell (None without `matched_cell`).
    pub lag_fit_matched: Option<LagFit>,
    pub verdict: Vec<String>,
    /// The runs' own wall time, summed (not in summary.json, which depends on the runs only).
    #[serde(skip)]
    pub run_seconds: RunSeconds,
}

fn pooled(m: &BTreeMap<usize, Mean>) -> Option<f64> {
    let (s, c) = m
        .values()
        .fold((0.0, 0u64), |(s, c), x| (s + x.sum, c + x.count));
    (c > 0).then(|| s / c as f64)
}

/// The lag at which the gradient's mass sits on average (weighted by |contribution|).
pub fn mean_lag(s: &FlowStats) -> Option<f64> {
    let all: f64 = s.by_lag.values().map(|m| m.sum).sum();
    (all > 0.0).then(|| s.by_lag.iter().map(|(l, m)| *l as f64 * m.sum).sum::<f64>() / all)
}

pub(super) fn at(r: &SeedFlow, epoch: usize) -> Option<&FlowStats> {
    r.checkpoints
        .iter()
        .find(|(e, _)| *e == epoch)
        .map(|(_, s)| s)
}

/// The per-seed statistics of one run at `epoch`, each with its kind (all of them go into the
/// regression baseline).
pub fn seed_stats(r: &SeedFlow, epoch: usize) -> Vec<(String, Option<f64>, Kind)> {
    let s = at(r, epoch);
    let name = |x: &str| format!("{}/{x}@{epoch}", r.game.key());
    let mut gates = Vec::new();
    for (g, a) in s.map(|s| s.gates.iter()).into_iter().flatten() {
        gates.push((name(&format!("{g}_mean")), a.value.mean(), Kind::Share));
        gates.push((
            name(&format!("{g}_above_0.95")),
            a.high_share(),
            Kind::Share,
        ));
        gates.push((name(&format!("{g}_below_0.05")), a.low_share(), Kind::Share));
    }
    let mut out = vec![
        (
            name("mean_abs_gradient"),
            s.and_then(|s| s.total.mean()),
            Kind::Magnitude,
        ),
        (
            name("mean_abs_td_error"),
            s.and_then(|s| pooled(&s.abs_delta)),
            Kind::Magnitude,
        ),
        (
            name("jacobian_norm"),
            s.and_then(|s| pooled(&s.jacobian)),
            Kind::Magnitude,
        ),
        (
            name("lag0_share"),
            s.and_then(|s| s.lag_shares().get(&0).copied()),
            Kind::Share,
        ),
        (name("mean_lag"), s.and_then(mean_lag), Kind::Magnitude),
        (
            name("reward_step_share"),
            s.and_then(FlowStats::end_share),
            Kind::Share,
        ),
        (
            format!("{}/final_test_success", r.game.key()),
            Some(r.final_test_success),
            Kind::Share,
        ),
    ];
    out.extend(gates);
    out
}

fn runs_of(g: &GradflowRuns, game: GameId) -> Vec<&SeedFlow> {
    g.runs.iter().filter(|r| r.game == game).collect()
}

/// Geometric mean over seeds of a positive statistic.
fn gm(values: &[f64]) -> Option<f64> {
    geometric_mean_std(values).map(|(m, _)| m)
}

/// The mean |contribution| per lag of one game at `epoch`, averaged over seeds.
pub fn lag_means(g: &GradflowRuns, game: GameId, epoch: usize) -> BTreeMap<usize, f64> {
    let mut per: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for r in runs_of(g, game) {
        if let Some(s) = at(r, epoch) {
            for (l, m) in &s.by_lag {
                if let Some(v) = m.mean() {
                    per.entry(*l).or_default().push(v);
                }
            }
        }
    }
    per.into_iter().map(|(l, v)| (l, mean(&v))).collect()
}

pub fn summarise(g: &GradflowRuns, quick: bool) -> Summary {
    let e = g.cfg.key_epoch;
    let mut per_seed: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut kinds: BTreeMap<String, Kind> = BTreeMap::new();
    // The sweep's own runs add the statistics of its table only.
    const SWEEP_STATS: [&str; 4] = [
        "mean_abs_gradient@",
        "reward_step_share@",
        "mean_lag@",
        "final_test_success",
    ];
    let mut series: Vec<GameId> = GameId::MAIN.to_vec();
    for m in g.cfg.sweep_cells() {
        for &k in &g.cfg.lag_sweep {
            let id = g.cfg.sweep_series(k, m);
            if !series.contains(&id) {
                series.push(id);
            }
        }
    }
    for game in series {
        let main = GameId::MAIN.contains(&game);
        for r in runs_of(g, game) {
            for (k, v, kind) in seed_stats(r, e) {
                let wanted = main || SWEEP_STATS.iter().any(|w| k.contains(w));
                if let Some(v) = v.filter(|v| v.is_finite() && wanted) {
                    kinds.insert(k.clone(), kind);
                    per_seed.entry(k).or_default().push(v);
                }
            }
        }
    }
    let mut seeds: Vec<u64> = g.runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let mut spread = HeadlineSpread::new("gradflow", quick, &seeds);
    for (k, v) in &per_seed {
        spread.put(k.clone(), Statistic::of(v, kinds[k]));
    }
    let gap = g
        .runs
        .iter()
        .flat_map(|r| {
            r.checkpoints
                .iter()
                .filter_map(|(_, s)| s.relative_sum_gap())
        })
        .fold(0.0, f64::max);
    let mut headline: BTreeMap<String, f64> =
        per_seed.iter().map(|(k, v)| (k.clone(), mean(v))).collect();
    headline.insert("max_sum_gap".into(), gap);
    let lag_sweep = sweep::sweep_rows(g);
    let lag_fit = sweep::lag_fit(g, &lag_sweep, false);
    let lag_fit_matched = sweep::lag_fit(g, &lag_sweep, true);
    let (ratios, verdict) = verdict(g, &lag_sweep, lag_fit.as_ref(), lag_fit_matched.as_ref());
    Summary {
        quick,
        seeds: g.cfg.seeds,
        key_epoch: e,
        headline,
        per_seed,
        headline_spread: spread,
        ratios,
        lag_sweep,
        lag_fit,
        lag_fit_matched,
        verdict,
        run_seconds: g.runs.iter().map(|r| r.seconds).sum(),
    }
}

/// The ratios of one pair (a long-term test series against the DLG) at the key epoch:
/// (ratio, DLG's value, long-term test's value) of the magnitudes, and the lag factor.
struct PairRatios {
    total: (f64, f64, f64),
    /// The 95 % bootstrap interval over seeds of `total`'s ratio.
    total_ci: Option<Interval>,
    td: (f64, f64, f64),
    jac: (f64, f64, f64),
    same_lag: f64,
    lag: f64,
}

/// Per seed, log10 of the mean |d loss / d message| of `game` at the key epoch.
fn total_logs(g: &GradflowRuns, game: GameId) -> Vec<f64> {
    runs_of(g, game)
        .iter()
        .filter_map(|r| at(r, g.cfg.key_epoch).and_then(|s| s.total.mean()))
        .filter(|m| *m > 0.0)
        .map(f64::log10)
        .collect()
}

/// The ratio of the geometric means of `a` over `b` (mean |d loss / d message| at the key
/// epoch) with its 95 % bootstrap interval over seeds.
fn total_ratio(g: &GradflowRuns, a: GameId, b: GameId) -> Option<(f64, Interval)> {
    bootstrap_log_ratio(&total_logs(g, a), &total_logs(g, b))
}

fn fmt_ratio(r: Option<(f64, Interval)>) -> String {
    r.map_or("n/a".into(), |(x, ci)| {
        format!(
            "{} (95 % bootstrap interval {}-{})",
            sig(x),
            sig(ci.lo),
            sig(ci.hi)
        )
    })
}

impl PairRatios {
    /// The total's ratio with its bootstrap interval.
    fn ratio_text(&self) -> String {
        match self.total_ci {
            Some(ci) => fmt_ratio(Some((self.total.0, ci))),
            None => sig(self.total.0),
        }
    }
}

fn pair_ratios(g: &GradflowRuns, other: GameId) -> Option<PairRatios> {
    let e = g.cfg.key_epoch;
    let stat = |game: GameId, f: &dyn Fn(&FlowStats) -> Option<f64>| -> Option<f64> {
        let v: Vec<f64> = runs_of(g, game)
            .iter()
            .filter_map(|r| at(r, e).and_then(f))
            .collect();
        gm(&v)
    };
    let ratio = |f: &dyn Fn(&FlowStats) -> Option<f64>| -> Option<(f64, f64, f64)> {
        let (d, w) = (stat(GameId::Dlg, f)?, stat(other, f)?);
        (d > 0.0).then(|| (w / d, d, w))
    };
    let total = ratio(&|s| s.total.mean())?;
    let td = ratio(&|s| pooled(&s.abs_delta))?;
    let jac = ratio(&|s| pooled(&s.jacobian))?;
    let (ld, lw) = (lag_means(g, GameId::Dlg, e), lag_means(g, other, e));
    let same: Vec<f64> = ld
        .iter()
        .filter_map(|(l, d)| lw.get(l).filter(|_| *d > 0.0).map(|w| w / d))
        .filter(|x| *x > 0.0)
        .collect();
    let same_lag = gm(&same).unwrap_or(f64::NAN);
    Some(PairRatios {
        total,
        total_ci: total_ratio(g, other, GameId::Dlg).map(|r| r.1),
        td,
        jac,
        same_lag,
        lag: total.0 / same_lag,
    })
}

fn insert_ratios(out: &mut BTreeMap<String, f64>, prefix: &str, p: &PairRatios) {
    for (k, v) in [
        ("mean_abs_gradient", p.total.0),
        (
            "mean_abs_gradient_ci_lo",
            p.total_ci.map_or(f64::NAN, |c| c.lo),
        ),
        (
            "mean_abs_gradient_ci_hi",
            p.total_ci.map_or(f64::NAN, |c| c.hi),
        ),
        ("mean_abs_td_error", p.td.0),
        ("jacobian_norm", p.jac.0),
        ("same_lag_gradient", p.same_lag),
        ("lag", p.lag),
    ] {
        if v.is_finite() {
            out.insert(format!("{prefix}{k}"), v);
        }
    }
}

/// The ratios long-term test / DLG at the key epoch and the verdict they give. A factor
/// accounts for the deficit if its own ratio reaches half of the total's on a log scale; the
/// lag factor is the part of the deficit left when contributions are compared at equal lags.
/// The receiver's recurrence is compared on the pair with the same cell where there is one
/// (`matched_cell`), the rest on the games as the paper runs them; the lag sweep tests the lag
/// factor directly.
pub fn verdict(
    g: &GradflowRuns,
    rows: &[SweepRow],
    fit: Option<&LagFit>,
    fit_matched: Option<&LagFit>,
) -> (BTreeMap<String, f64>, Vec<String>) {
    let e = g.cfg.key_epoch;
    let mut ratios = BTreeMap::new();
    let mut out = Vec::new();
    if let Some(f) = fit {
        ratios.insert("lag_sweep/slope".into(), f.slope);
        ratios.insert("lag_sweep/factor_per_step".into(), f.factor_per_step());
        if let Some((lo, hi)) = f.ci {
            ratios.insert("lag_sweep/slope_ci_lo".into(), lo);
            ratios.insert("lag_sweep/slope_ci_hi".into(), hi);
        }
    }
    let Some(paper) = pair_ratios(g, GameId::Waiting) else {
        out.push(format!(
            "At epoch {e} the probes of one game have no delivered message with a gradient: the data do not decide."
        ));
        if let Some(t) = sweep::test_lag_claim(g, rows, fit, None) {
            out.push(t.description);
            out.push(t.conclusion);
        }
        return (ratios, out);
    };
    insert_ratios(&mut ratios, "", &paper);
    let matched_id = g.cfg.matched_series();
    let matched = matched_id.and_then(|id| pair_ratios(g, id));
    if let Some(m) = &matched {
        insert_ratios(&mut ratios, "matched/", m);
    }
    let mean_lag_of = |game| {
        let v: Vec<f64> = runs_of(g, game)
            .iter()
            .filter_map(|r| at(r, e).and_then(mean_lag))
            .collect();
        (!v.is_empty()).then(|| mean(&v))
    };
    let fmt_lag = |x: Option<f64>| x.map_or("n/a".into(), |v| format!("{v:.2}"));
    let cell = |c: &crate::config::Config| match c.model.rnn {
        crate::model::RnnKind::Lstm => "LSTM",
        crate::model::RnnKind::Gru => "GRU",
    };
    let (dlg_cell, waiting_cell) = (cell(&g.cfg.dlg), cell(&g.cfg.waiting));
    out.push(format!(
        "At epoch {e} ({} seeds per game; geometric means over seeds; the DLG with its {dlg_cell} against the long-term test with its {waiting_cell}) the mean |d loss / d message| is {} in the DLG and {} in the long-term test (ratio {}). \
         TD errors: mean |delta| {} vs {} (ratio {}). Receiver's carry: mean ||d h_t / d message|| {} vs {} (ratio {}). \
         Lag: the gradient sits on average {} steps after delivery in the DLG, {} in the long-term test; compared at equal lags the long-term test's contributions are {}x the DLG's, which leaves a factor {} to the lags.",
        g.cfg.seeds,
        sig(paper.total.1),
        sig(paper.total.2),
        paper.ratio_text(),
        sig(paper.td.1),
        sig(paper.td.2),
        sig(paper.td.0),
        sig(paper.jac.1),
        sig(paper.jac.2),
        sig(paper.jac.0),
        fmt_lag(mean_lag_of(GameId::Dlg)),
        fmt_lag(mean_lag_of(GameId::Waiting)),
        sig(paper.same_lag),
        sig(paper.lag),
    ));
    // The recurrence on the pair with one cell where there is one.
    let (r_jac, jac_pair) = match (&matched, matched_id) {
        (Some(m), Some(GameId::WaitingMatched)) => {
            out.push(format!(
                "With the DLG's {dlg_cell} in both games (the long-term test run with it too): mean |d loss / d message| {} vs {} (ratio {}), mean |delta| ratio {}, receiver's carry {} vs {} (ratio {}); the gradient sits on average {} steps after delivery; at equal lags the ratio is {}, which leaves a factor {} to the lags.",
                sig(m.total.1),
                sig(m.total.2),
                m.ratio_text(),
                sig(m.td.0),
                sig(m.jac.1),
                sig(m.jac.2),
                sig(m.jac.0),
                fmt_lag(mean_lag_of(GameId::WaitingMatched)),
                sig(m.same_lag),
                sig(m.lag),
            ));
            (
                m.jac.0,
                format!("compared with the {dlg_cell} in both games"),
            )
        }
        (Some(m), Some(_)) => (m.jac.0, format!("both games run the {dlg_cell}")),
        _ => (
            paper.jac.0,
            format!("compared across cells, {dlg_cell} against {waiting_cell}: no matched run"),
        ),
    };
    let test = sweep::test_lag_claim(g, rows, fit, paper.lag.is_finite().then_some(paper.lag));
    if let Some(t) = &test {
        out.push(t.description.clone());
        if let Some(p) = &t.prediction {
            ratios.insert(
                "lag_sweep/reward_lag_difference".into(),
                p.reward_lag_difference,
            );
            ratios.insert("lag_sweep/predicted_lag_factor".into(), p.factor);
            if let Some((lo, hi)) = p.ci {
                ratios.insert("lag_sweep/predicted_lag_factor_ci_lo".into(), lo);
                ratios.insert("lag_sweep/predicted_lag_factor_ci_hi".into(), hi);
            }
        }
    }
    let mut sweep_says = String::new();
    if let Some(t) = cell_by_game(g, dlg_cell, waiting_cell, &mut ratios) {
        sweep_says.push(' ');
        sweep_says.push_str(&t);
    }
    if let Some(f) = fit_matched {
        sweep_says.push_str(&format!(
            " The lag sweep with the DLG's {} (the long-term test run with it, k extra tiles): slope {} per step ({} seeds{}): {}.",
            f.cell,
            sig(f.slope),
            f.seeds,
            f.ci.map_or(String::new(), |(lo, hi)| format!(", 95 % CI {} to {}", sig(lo), sig(hi))),
            f.fading()
        ));
    }
    if let Some(t) = test {
        sweep_says.push(' ');
        sweep_says.push_str(&t.conclusion);
    }
    let r_total = paper.total.0;
    if r_total < 2.0 {
        out.push(format!(
            "Verdict: the DLG's message gradients are not markedly smaller here (the long-term test's are {}x, below a factor of 2), so there is no deficit for lag, TD error or recurrence to account for.{sweep_says}",
            sig(r_total)
        ));
        return (ratios, out);
    }
    let half = 0.5 * r_total.ln();
    let jac_name = format!("the receiver's recurrence ({jac_pair})");
    let named: Vec<String> = [
        ("the lag between message and TD error", paper.lag),
        ("the TD-error magnitude", paper.td.0),
        (jac_name.as_str(), r_jac),
    ]
    .iter()
    .filter(|(_, r)| r.is_finite() && r.ln() >= half)
    .map(|(n, r)| format!("{n} (factor {})", sig(*r)))
    .collect();
    out.push(if named.is_empty() {
        format!(
            "Verdict: the data do not decide: none of lag, TD-error magnitude or the receiver's Jacobian ({jac_pair}) reaches half of the total deficit (factor {}) on a log scale.{sweep_says}",
            sig(r_total)
        )
    } else {
        format!(
            "Verdict: of the DLG's {}x smaller message gradients, {} {} for at least half on a log scale.{sweep_says}",
            sig(r_total),
            named.join(" and "),
            if named.len() == 1 { "accounts" } else { "account" }
        )
    });
    (ratios, out)
}

/// Cell x game at the key epoch: the long-term test / DLG ratio with each cell in both games
/// (the game's effect) and LSTM / GRU in each game (the cell's), each with its bootstrap
/// interval over seeds. "Comes with the cell, not the game" only when both game intervals
/// hold 1 and a cell interval excludes it; "with the game" when both game intervals exclude 1
/// on the same side. None without the four series.
fn cell_by_game(
    g: &GradflowRuns,
    dlg_cell: &str,
    waiting_cell: &str,
    ratios: &mut BTreeMap<String, f64>,
) -> Option<String> {
    use GameId::{Dlg, DlgMatched, Waiting, WaitingMatched};
    // (name, numerator, denominator): with the DLG's cell, with the long-term test's; then
    // the long-term test's cell over the DLG's in the DLG and in the long-term test.
    let pairs = [
        ("game_with_dlg_cell", WaitingMatched, Dlg),
        ("game_with_waiting_cell", Waiting, DlgMatched),
        ("cell_in_dlg", DlgMatched, Dlg),
        ("cell_in_waiting", Waiting, WaitingMatched),
    ];
    let mut r = Vec::new();
    for (name, a, b) in pairs {
        let x = total_ratio(g, a, b)?;
        ratios.insert(format!("cell_x_game/{name}"), x.0);
        ratios.insert(format!("cell_x_game/{name}_ci_lo"), x.1.lo);
        ratios.insert(format!("cell_x_game/{name}_ci_hi"), x.1.hi);
        r.push(x);
    }
    let text = format!(
        "Cell x game (mean |d loss / d message|, ratios of geometric means over seeds): the long-term test / DLG ratio is {} with the {dlg_cell} in both games and {} with the {waiting_cell}; {waiting_cell} / {dlg_cell} is {} in the DLG and {} in the long-term test.",
        fmt_ratio(Some(r[0])),
        fmt_ratio(Some(r[1])),
        fmt_ratio(Some(r[2])),
        fmt_ratio(Some(r[3])),
    );
    let cis: Vec<Interval> = r.iter().map(|x| x.1).collect();
    Some(format!(
        "{text} So {}.",
        cell_game_judgement([cis[0], cis[1], cis[2], cis[3]])
    ))
}

/// The judgement of [`cell_by_game`] from the intervals of its four ratios (game with the
/// DLG's cell, game with the long-term test's, cell in the DLG, cell in the long-term test).
fn cell_game_judgement(r: [Interval; 4]) -> &'static str {
    let holds_one = |x: &Interval| x.lo <= 1.0 && 1.0 <= x.hi;
    let above = |x: &Interval| x.lo > 1.0;
    let below = |x: &Interval| x.hi < 1.0;
    if holds_one(&r[0]) && holds_one(&r[1]) && !(holds_one(&r[2]) && holds_one(&r[3])) {
        "with one cell in both games the games do not differ, while the cell changes the gradient: the gap comes with the cell, not with the game"
    } else if (above(&r[0]) && above(&r[1])) || (below(&r[0]) && below(&r[1])) {
        "with either cell in both games the games differ in the same direction: the gap comes with the game"
    } else {
        "these intervals do not separate the cell's effect from the game's"
    }
}

fn key_cols(rows: &[(GameId, u64, usize)]) -> Table {
    Table::new()
        .col_str("game", rows.iter().map(|r| r.0.key()).collect())
        .col_u64("seed", rows.iter().map(|r| r.1).collect())
        .col_u64("epoch", rows.iter().map(|r| r.2 as u64).collect())
}

/// Per game, seed, checkpoint and lag: mean |contribution| and its share.
pub fn lag_table(g: &GradflowRuns) -> Table {
    let (mut keys, mut lag, mut m, mut share, mut n) = (vec![], vec![], vec![], vec![], vec![]);
    for r in &g.runs {
        for (e, s) in &r.checkpoints {
            let shares = s.lag_shares();
            for (l, x) in &s.by_lag {
                keys.push((r.game, r.seed, *e));
                lag.push(*l as u64);
                m.push(x.mean());
                share.push(shares.get(l).copied());
                n.push(x.count);
            }
        }
    }
    key_cols(&keys)
        .col_u64("lag", lag)
        .col_opt_f64("mean_abs_contribution", m)
        .col_opt_f64("share", share)
        .col_u64("elements", n)
}

/// Per game, seed, checkpoint and loss step: mean |delta| and the loss share.
pub fn td_table(g: &GradflowRuns) -> Table {
    let (mut keys, mut step, mut m, mut share) = (vec![], vec![], vec![], vec![]);
    for r in &g.runs {
        for (e, s) in &r.checkpoints {
            let shares = s.loss_shares();
            for (t, x) in &s.abs_delta {
                keys.push((r.game, r.seed, *e));
                step.push(*t as u64);
                m.push(x.mean());
                share.push(shares.get(t).copied());
            }
        }
    }
    key_cols(&keys)
        .col_u64("step", step)
        .col_opt_f64("mean_abs_td_error", m)
        .col_opt_f64("loss_share", share)
}

/// Per game, seed, checkpoint and steps since delivery: the estimated Jacobian norm.
pub fn jacobian_table(g: &GradflowRuns) -> Table {
    let (mut keys, mut k, mut m) = (vec![], vec![], vec![]);
    for r in &g.runs {
        for (e, s) in &r.checkpoints {
            for (since, x) in &s.jacobian {
                keys.push((r.game, r.seed, *e));
                k.push(*since as u64);
                m.push(x.mean());
            }
        }
    }
    key_cols(&keys)
        .col_u64("steps_since_delivery", k)
        .col_opt_f64("jacobian_norm", m)
}

/// Per game, seed and checkpoint: the total gradient and the check of the split.
pub fn totals_table(g: &GradflowRuns) -> Table {
    let (mut keys, mut m, mut gap, mut succ) = (vec![], vec![], vec![], vec![]);
    for r in &g.runs {
        for (e, s) in &r.checkpoints {
            keys.push((r.game, r.seed, *e));
            m.push(s.total.mean());
            gap.push(s.relative_sum_gap());
            succ.push(r.final_test_success);
        }
    }
    key_cols(&keys)
        .col_opt_f64("mean_abs_gradient", m)
        .col_opt_f64("relative_gap_of_split", gap)
        .col_f64("final_test_success", succ)
}

/// Per game, seed, checkpoint and gate: mean value and the saturated shares.
pub fn gates_table(g: &GradflowRuns) -> Table {
    let (mut keys, mut gate, mut m, mut hi, mut lo) = (vec![], vec![], vec![], vec![], vec![]);
    for r in &g.runs {
        for (e, s) in &r.checkpoints {
            for (name, a) in &s.gates {
                keys.push((r.game, r.seed, *e));
                gate.push(name.clone());
                m.push(a.value.mean());
                hi.push(a.high_share());
                lo.push(a.low_share());
            }
        }
    }
    key_cols(&keys)
        .col_str("gate", gate)
        .col_opt_f64("mean", m)
        .col_opt_f64("share_above_0.95", hi)
        .col_opt_f64("share_below_0.05", lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(lo: f64, hi: f64) -> Interval {
        Interval { lo, hi }
    }

    #[test]
    fn cell_or_game_only_where_the_intervals_say_so() {
        let one = iv(0.5, 2.0);
        let big = iv(3.0, 20.0);
        assert!(cell_game_judgement([one, one, big, one])
            .contains("comes with the cell, not with the game"));
        assert!(cell_game_judgement([one, one, one, iv(0.1, 0.5)]).contains("comes with the cell"));
        assert!(cell_game_judgement([big, big, one, one]).contains("comes with the game"));
        // One game interval holds 1, the other does not: undecided.
        assert!(cell_game_judgement([one, big, big, one]).contains("do not separate"));
        // Neither factor differs: undecided, not "the cell".
        assert!(cell_game_judgement([one, one, one, one]).contains("do not separate"));
    }
}
