//! The lag sweep: the long-term test with its walk lengthened by k extra tiles (the message
//! still goes out at step 1, the earliest joint pull comes k steps later), so the lag between
//! message and reward is varied with everything else fixed. Per k: the message gradient's
//! magnitude, the share of it carried by the TD error of the reward's step, and the learning
//! outcome; a fit of log-magnitude against lag, one slope per seed, gives how fast the
//! gradient fades per step of lag.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::summary::at;
use super::{GameId, GradflowRuns, SeedFlow};
use crate::game::{Dlg, Game, Waiting, DLG_LEVERS};
use crate::report::{geometric_mean_std, mean, mean_std, sig, std, MeanStd, Table};

/// The step at which both games deliver the step-1 messages (docs/reference-code.md §1.2,
/// §1.5): the lags are counted from it, as the probe's are.
pub const DELIVERY_STEP: usize = 2;

/// Every lever pair of the DLG's lever list (16 equally likely pairs), each lever `shift`
/// further.
fn lever_pairs(shift: u32) -> Vec<[u32; 2]> {
    DLG_LEVERS
        .iter()
        .flat_map(|&a| DLG_LEVERS.iter().map(move |&b| [a + shift, b + shift]))
        .collect()
}

/// The mean over trials of `game` of (the step of its earliest joint pull, within the limit)
/// minus [`DELIVERY_STEP`].
fn mean_reward_lag(game: &dyn Game) -> f64 {
    let n = game.batch();
    let limit = game.info().nsteps;
    (0..n)
        .map(|t| game.earliest_joint_step(t).min(limit) as f64 - DELIVERY_STEP as f64)
        .sum::<f64>()
        / n as f64
}

/// The long-term test's lag between the step-1 message's delivery and the reward, averaged
/// over the lever distribution: E[max(L)] + k - 2 (E[max(L)] = 3.1875).
pub fn waiting_reward_lag(nsteps: usize, extra_tiles: usize) -> f64 {
    let mut g = Waiting::with_extra_tiles(nsteps, extra_tiles);
    g.reset_with_levers(&lever_pairs(extra_tiles as u32));
    mean_reward_lag(&g)
}

/// The DLG's lag between the step-1 message's delivery and the reward (the earliest joint
/// pull is at max(L) + 1, docs/reference-code.md §1.2): one step more than the long-term test's.
pub fn dlg_reward_lag(nsteps: usize) -> f64 {
    mean_reward_lag(&Dlg::from_levers(nsteps, true, &lever_pairs(0)))
}

/// One point of the sweep, over its seeds at the key epoch.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub extra_tiles: usize,
    /// Steps from the message's delivery to the reward, mean over the lever distribution.
    pub reward_lag: f64,
    /// The series whose runs make this point (`waiting` for the runs of the main comparison).
    pub series: String,
    /// The recurrent cell of its runs, and whether it is the DLG's (the matched sweep).
    pub cell: String,
    pub matched: bool,
    pub seeds: usize,
    /// Mean |d loss / d message| per seed: mean and std over seeds.
    pub mean_abs_gradient: Option<MeanStd>,
    /// The same as geometric mean and geometric std (the log axis and the fit use logs).
    pub mean_abs_gradient_geo: Option<(f64, f64)>,
    /// The share of the gradient carried by the TD error of the trial's last step, where the
    /// reward comes: mean and std over seeds.
    pub reward_step_share: Option<MeanStd>,
    /// Mean greedy test success of the last tests: mean and std over seeds.
    pub final_test_success: Option<MeanStd>,
    /// The share of seeds whose final evaluation shows a protocol (None without final
    /// evaluations).
    pub protocol_share: Option<f64>,
}

/// The slope of ln(mean |message gradient|) against the lag between message and reward, one
/// least-squares slope per seed over the sweep's points, with a t interval over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct LagFit {
    /// The recurrent cell of the sweep's runs.
    pub cell: String,
    /// Seeds with a gradient at two or more lags.
    pub seeds: usize,
    /// Mean over seeds of d ln|g| / d lag (negative: the gradient fades with lag).
    pub slope: f64,
    pub slope_std: f64,
    /// The 95 % t interval of the mean slope (two or more seeds).
    pub ci: Option<(f64, f64)>,
}

impl LagFit {
    /// The factor one more step of lag multiplies the gradient by, exp(slope) (below 1: it
    /// fades).
    pub fn factor_per_step(&self) -> f64 {
        self.slope.exp()
    }

    /// What the fit says about fading, with the per-step factor its interval excludes.
    pub fn fading(&self) -> String {
        let Some((lo, hi)) = self.ci else {
            return format!(
                "with the {} one seed gives no interval on fading",
                self.cell
            );
        };
        let (flo, fhi) = (lo.exp(), hi.exp());
        if hi < 0.0 {
            format!(
                "with the {} the gradient fades with the lag: each step multiplies it by {} (95 % CI {} to {})",
                self.cell,
                sig(self.factor_per_step()),
                sig(flo),
                sig(fhi)
            )
        } else if lo > 0.0 {
            format!(
                "with the {} the gradient grows with the lag: each step multiplies it by {} (95 % CI {} to {}), no fading",
                self.cell,
                sig(self.factor_per_step()),
                sig(flo),
                sig(fhi)
            )
        } else {
            format!(
                "with the {} there is no evidence of fading with the lag; a per-step factor below {} (a loss of more than {} % per step of lag) is excluded (95 %)",
                self.cell,
                sig(flo),
                sig(100.0 * (1.0 - flo))
            )
        }
    }
}

fn runs_of(g: &GradflowRuns, id: GameId) -> Vec<&SeedFlow> {
    g.runs.iter().filter(|r| r.game == id).collect()
}

/// The sweep's points in ascending k (empty without a sweep).
pub fn sweep_rows(g: &GradflowRuns) -> Vec<SweepRow> {
    let e = g.cfg.key_epoch;
    let points: Vec<(bool, usize)> = g
        .cfg
        .sweep_cells()
        .into_iter()
        .flat_map(|m| g.cfg.lag_sweep.iter().map(move |&k| (m, k)))
        .collect();
    points
        .into_iter()
        .map(|(matched, k)| {
            let id = g.cfg.sweep_series(k, matched);
            let config = g.cfg.sweep_config(k, matched);
            let runs = runs_of(g, id);
            let grads: Vec<Option<f64>> = runs
                .iter()
                .map(|r| at(r, e).and_then(|s| s.total.mean()))
                .collect();
            let positive: Vec<f64> = grads
                .iter()
                .flatten()
                .copied()
                .filter(|v| *v > 0.0)
                .collect();
            let protocols: Vec<bool> = runs.iter().filter_map(|r| r.shows_protocol).collect();
            SweepRow {
                extra_tiles: k,
                reward_lag: waiting_reward_lag(config.nsteps(), k),
                series: id.key(),
                cell: cell_name(&config).into(),
                matched,
                seeds: runs.len(),
                mean_abs_gradient: mean_std(&grads),
                mean_abs_gradient_geo: geometric_mean_std(&positive),
                reward_step_share: mean_std(
                    &runs
                        .iter()
                        .map(|r| at(r, e).and_then(|s| s.end_share()))
                        .collect::<Vec<_>>(),
                ),
                final_test_success: mean_std(
                    &runs
                        .iter()
                        .map(|r| Some(r.final_test_success))
                        .collect::<Vec<_>>(),
                ),
                protocol_share: (!protocols.is_empty()).then(|| {
                    protocols.iter().filter(|p| **p).count() as f64 / protocols.len() as f64
                }),
            }
        })
        .collect()
}

/// Least-squares slope of `y` on `x` (None without two distinct x).
fn ols_slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (points.len() >= 2 && sxx > 0.0).then(|| sxy / sxx)
}

/// The fit of ln(mean |gradient|) against the reward lag, per seed (None with fewer than two
/// sweep points or no seed with a gradient at two of them).
pub fn lag_fit(g: &GradflowRuns, rows: &[SweepRow], matched: bool) -> Option<LagFit> {
    let e = g.cfg.key_epoch;
    let rows: Vec<&SweepRow> = rows.iter().filter(|r| r.matched == matched).collect();
    let cell = rows.first()?.cell.clone();
    let mut seeds: Vec<u64> = g.runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let slopes: Vec<f64> = seeds
        .iter()
        .filter_map(|&seed| {
            let points: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|row| {
                    let r = g
                        .runs
                        .iter()
                        .find(|r| r.game.key() == row.series && r.seed == seed)?;
                    let m = at(r, e)?.total.mean().filter(|m| *m > 0.0)?;
                    Some((row.reward_lag, m.ln()))
                })
                .collect();
            ols_slope(&points)
        })
        .collect();
    fit_of_slopes(&slopes, cell)
}

/// "LSTM" or "GRU".
pub fn cell_name(c: &crate::config::Config) -> &'static str {
    match c.model.rnn {
        crate::model::RnnKind::Lstm => "LSTM",
        crate::model::RnnKind::Gru => "GRU",
    }
}

/// The mean of per-seed slopes with its 95 % t interval (None without slopes).
fn fit_of_slopes(slopes: &[f64], cell: String) -> Option<LagFit> {
    if slopes.is_empty() {
        return None;
    }
    let (slope, sd, n) = (mean(slopes), std(slopes), slopes.len());
    let ci = (n >= 2).then(|| {
        let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
            .expect("t distribution with n - 1 >= 1 degrees of freedom")
            .inverse_cdf(0.975);
        let half = t * sd / (n as f64).sqrt();
        (slope - half, slope + half)
    });
    Some(LagFit {
        cell,
        seeds: n,
        slope,
        slope_std: sd,
        ci,
    })
}

/// What the sweep says about the lag claim of the verdict.
pub struct SweepTest {
    /// Sentences describing the sweep (for the verdict's list).
    pub description: String,
    /// One sentence for the verdict itself.
    pub conclusion: String,
    pub prediction: Option<Prediction>,
}

/// The sweep's prediction for the DLG: its reward comes `reward_lag_difference` steps later
/// than the long-term test's, which should cost the ratio `factor` (95 % interval `ci`).
pub struct Prediction {
    pub reward_lag_difference: f64,
    pub factor: f64,
    pub ci: Option<(f64, f64)>,
}

fn fmt_ms(m: Option<MeanStd>) -> String {
    crate::report::fmt_mean_std(m)
}

/// Describe the sweep and test the claim that the lag between message and TD error accounts
/// for a factor `lag_factor` of the DLG's smaller gradients (None: the verdict has no such
/// factor). The sweep predicts the factor that the DLG's later reward alone should cost:
/// exp(-slope * (lag_DLG - lag_long-term test)).
pub fn test_lag_claim(
    g: &GradflowRuns,
    rows: &[SweepRow],
    fit: Option<&LagFit>,
    lag_factor: Option<f64>,
) -> Option<SweepTest> {
    let rows: Vec<&SweepRow> = rows.iter().filter(|r| !r.matched).collect();
    if rows.is_empty() {
        return None;
    }
    let e = g.cfg.key_epoch;
    let points: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "k = {} (lag {:.2}): |gradient| {}, reward-step share {}, success {}{}",
                r.extra_tiles,
                r.reward_lag,
                fmt_ms(r.mean_abs_gradient),
                fmt_ms(r.reward_step_share),
                fmt_ms(r.final_test_success),
                r.protocol_share.map_or(String::new(), |p| format!(
                    ", protocol in {:.0} % of seeds",
                    100.0 * p
                ))
            )
        })
        .collect();
    let mut description = format!(
        "Lag sweep (the long-term test with k extra tiles in front of every lever, so the lag between the step-1 message's delivery and the reward grows by k; epoch {e}, seed means ± std): {}.",
        points.join("; ")
    );
    let lag_w = waiting_reward_lag(g.cfg.waiting.nsteps(), g.cfg.waiting.extra_tiles);
    let delta = dlg_reward_lag(g.cfg.dlg.nsteps()) - lag_w;
    let Some(fit) = fit else {
        return Some(SweepTest {
            description,
            conclusion:
                "The lag sweep does not decide: no seed has a message gradient at two of its lags."
                    .into(),
            prediction: None,
        });
    };
    let pred = (-fit.slope * delta).exp();
    let pred_ci = fit
        .ci
        .map(|(lo, hi)| ((-hi * delta).exp(), (-lo * delta).exp()));
    let ci_text = |ci: Option<(f64, f64)>| {
        ci.map_or("no interval: one seed".into(), |(a, b)| {
            format!("95 % CI {} to {}", sig(a), sig(b))
        })
    };
    description.push_str(&format!(
        " Fit of ln(mean |gradient|) against the lag, one slope per seed ({} seeds): {} per step ({}), i.e. each step of lag multiplies the gradient by {}: {}. The DLG's reward comes {:.2} steps later after the delivery than the long-term test's, so from the lag alone the sweep predicts a ratio long-term test / DLG of {} ({}).",
        fit.seeds,
        sig(fit.slope),
        ci_text(fit.ci),
        sig(fit.factor_per_step()),
        fit.fading(),
        delta,
        sig(pred),
        ci_text(pred_ci),
    ));
    let conclusion = match (pred_ci, lag_factor) {
        (None, _) => "The lag sweep does not decide: its slope has no interval (one seed).".to_string(),
        (Some(_), None) => format!(
            "The lag sweep predicts a factor {} from the lag; the comparison of the games gives no lag factor to test it against.",
            sig(pred)
        ),
        (Some((lo, hi)), Some(claim)) => {
            let covers_claim = lo <= claim && claim <= hi;
            let covers_none = lo <= 1.0 && 1.0 <= hi;
            if covers_claim && covers_none {
                format!(
                    "The lag sweep does not decide: its predicted ratio ({} to {}) covers both the lag factor {} and no fading at all (1).",
                    sig(lo),
                    sig(hi),
                    sig(claim)
                )
            } else if covers_claim {
                format!(
                    "The lag sweep supports the lag: lengthening the lag by the DLG's extra {:.2} steps divides the gradient by {} to {}, which covers the lag factor {}.",
                    delta,
                    sig(lo),
                    sig(hi),
                    sig(claim)
                )
            } else if hi < claim {
                format!(
                    "The lag sweep contradicts the lag factor {}: lengthening the lag by the DLG's extra {:.2} steps divides the gradient by a factor of {} to {}{}, far less than the lag factor.",
                    sig(claim),
                    delta,
                    sig(lo),
                    sig(hi),
                    if covers_none { " (no change, 1, included)" } else { "" }
                )
            } else {
                format!(
                    "The lag sweep fades the gradient more than the lag factor {} says: it divides the gradient by {} to {} over the DLG's extra {:.2} steps.",
                    sig(claim),
                    sig(lo),
                    sig(hi),
                    delta
                )
            }
        }
    };
    Some(SweepTest {
        description,
        conclusion,
        prediction: Some(Prediction {
            reward_lag_difference: delta,
            factor: pred,
            ci: pred_ci,
        }),
    })
}

/// `lag_sweep.csv`: one row per sweep point.
pub fn sweep_table(rows: &[SweepRow]) -> Table {
    let ms = |f: &dyn Fn(&SweepRow) -> Option<MeanStd>, std: bool| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| f(r).map(|m| if std { m.std } else { m.mean }))
            .collect()
    };
    let grad = |r: &SweepRow| r.mean_abs_gradient;
    let share = |r: &SweepRow| r.reward_step_share;
    let succ = |r: &SweepRow| r.final_test_success;
    Table::new()
        .col_u64(
            "extra_tiles",
            rows.iter().map(|r| r.extra_tiles as u64).collect(),
        )
        .col_f64("reward_lag", rows.iter().map(|r| r.reward_lag).collect())
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("cell", rows.iter().map(|r| r.cell.clone()).collect())
        .col_u64("seeds", rows.iter().map(|r| r.seeds as u64).collect())
        .col_opt_f64("mean_abs_gradient_mean", ms(&grad, false))
        .col_opt_f64("mean_abs_gradient_std", ms(&grad, true))
        .col_opt_f64(
            "mean_abs_gradient_geomean",
            rows.iter()
                .map(|r| r.mean_abs_gradient_geo.map(|g| g.0))
                .collect(),
        )
        .col_opt_f64("reward_step_share_mean", ms(&share, false))
        .col_opt_f64("reward_step_share_std", ms(&share, true))
        .col_opt_f64("final_test_success_mean", ms(&succ, false))
        .col_opt_f64("final_test_success_std", ms(&succ, true))
        .col_opt_f64(
            "protocol_share",
            rows.iter().map(|r| r.protocol_share).collect(),
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_slope_is_least_squares() {
        // y = 1, 3, 2 at x = 0, 1, 2: slope (sum (x - 1)(y - 2)) / 2 = 0.5.
        assert_eq!(ols_slope(&[(0.0, 1.0), (1.0, 3.0), (2.0, 2.0)]), Some(0.5));
        assert_eq!(ols_slope(&[(1.0, 1.0), (1.0, 3.0)]), None, "one distinct x");
        assert_eq!(ols_slope(&[(1.0, 1.0)]), None);
    }

    #[test]
    fn the_fit_is_the_mean_slope_with_a_t_interval() {
        let f = fit_of_slopes(&[-0.5, -0.3, -0.4], "LSTM".into()).unwrap();
        assert!((f.slope + 0.4).abs() < 1e-12);
        assert!((f.slope_std - 0.1).abs() < 1e-12);
        // t(0.975, 2) = 4.302653: half-width 4.302653 * 0.1 / sqrt(3) = 0.248414.
        let (lo, hi) = f.ci.unwrap();
        assert!((lo + 0.648_414).abs() < 1e-6, "{lo}");
        assert!((hi + 0.151_586).abs() < 1e-6, "{hi}");
        assert!((f.factor_per_step() - (-0.4f64).exp()).abs() < 1e-12);
        assert!(
            fit_of_slopes(&[0.2], "LSTM".into()).unwrap().ci.is_none(),
            "one seed: no interval"
        );
        assert!(fit_of_slopes(&[], "LSTM".into()).is_none());
    }

    #[test]
    fn fading_is_said_from_the_interval_with_the_factor_it_excludes() {
        let fades = fit_of_slopes(&[-0.5, -0.3, -0.4], "GRU".into()).unwrap();
        let t = fades.fading();
        assert!(t.contains("with the GRU the gradient fades"), "{t}");
        // exp(-0.4) = 0.670, CI exp(-0.648) = 0.523 to exp(-0.152) = 0.859.
        assert!(
            t.contains("0.670") && t.contains("0.523") && t.contains("0.859"),
            "{t}"
        );
        let flat = fit_of_slopes(&[-0.1, 0.05, 0.02], "LSTM".into()).unwrap();
        let t = flat.fading();
        assert!(t.contains("no evidence of fading"), "{t}");
        let (lo, _) = flat.ci.unwrap();
        assert!(
            t.contains(&format!("factor below {}", sig(lo.exp()))),
            "{t}"
        );
        assert!(t.contains("is excluded (95 %)"), "{t}");
        let grows = fit_of_slopes(&[0.5, 0.3, 0.4], "LSTM".into()).unwrap();
        assert!(grows.fading().contains("grows with the lag"));
        let one = fit_of_slopes(&[0.5], "LSTM".into()).unwrap();
        assert!(one.fading().contains("no interval"));
    }
}
