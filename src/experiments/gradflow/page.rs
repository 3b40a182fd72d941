//! The report's figures and its markdown page.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::summary::{lag_means, Summary};
use super::sweep::{dlg_reward_lag, waiting_reward_lag, SweepRow};
use super::{GameId, GradflowRuns};
use crate::error::Result;
use crate::experiments::scaffold::{page_header, paper_section, seed_list, PageHeader};
use crate::probe::gradflow::{FlowStats, Mean};
use crate::report::{
    fmt_mean_std, geometric_mean_std, line_figure_grid, mean, sig, Band, LinePanel, Series,
    SeriesStyle,
};

fn checkpoints(g: &GradflowRuns, game: GameId) -> Vec<usize> {
    match game {
        GameId::Dlg => g.cfg.dlg.probe.checkpoints.clone(),
        _ => g.cfg.waiting.probe.checkpoints.clone(),
    }
}

/// The series drawn checkpoint by checkpoint: those of [`GameId::MAIN`] with runs.
fn shown(g: &GradflowRuns) -> Vec<GameId> {
    GameId::MAIN
        .into_iter()
        .filter(|id| g.runs.iter().any(|r| r.game == *id))
        .collect()
}

/// Seed mean of one per-key statistic at `epoch`.
fn seed_mean(
    g: &GradflowRuns,
    game: GameId,
    epoch: usize,
    f: impl Fn(&FlowStats) -> &BTreeMap<usize, Mean>,
) -> BTreeMap<usize, f64> {
    let mut per: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for r in g.runs.iter().filter(|r| r.game == game) {
        for (_, s) in r.checkpoints.iter().filter(|(e, _)| *e == epoch) {
            for (k, m) in f(s) {
                if let Some(v) = m.mean() {
                    per.entry(*k).or_default().push(v);
                }
            }
        }
    }
    per.into_iter().map(|(k, v)| (k, mean(&v))).collect()
}

fn series(label: String, points: &BTreeMap<usize, f64>, color: usize, log: bool) -> Series {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .map(|(k, v)| (*k as f64, *v))
        .filter(|(_, v)| !log || *v > 0.0)
        .collect();
    Series {
        label,
        x: pts.iter().map(|p| p.0).collect(),
        y: pts.iter().map(|p| p.1).collect(),
        band: None,
        style: SeriesStyle::LineAndMarkers,
        color,
    }
}

fn panel(title: String, x: &str, y: &str, log_y: bool, series: Vec<Series>) -> LinePanel {
    LinePanel {
        title,
        x_label: x.into(),
        y_label: y.into(),
        log_y,
        y_range: None,
        x_range: None,
        series,
    }
}

/// Draw the figures; returns (file stem, caption) of each.
pub fn figures(
    g: &GradflowRuns,
    sweep_rows: &[SweepRow],
    dir: &Path,
) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    let mut lag_panels = Vec::new();
    for game in shown(g) {
        for e in checkpoints(g, game) {
            let pts = lag_means(g, game, e);
            lag_panels.push(panel(
                format!("{}, epoch {e}", game.label()),
                "lag: loss step - delivery step",
                "mean |contribution|",
                true,
                vec![series("mean over seeds".into(), &pts, 0, true)],
            ));
        }
    }
    let title = "Message gradient by the lag of its TD error (log axis)";
    line_figure_grid(dir.join("gradient_by_lag.png"), title, &lag_panels, 4)?;
    out.push(("gradient_by_lag".into(), title.into()));

    for (file, title, y, log, pick) in [
        (
            "jacobian_norm",
            "Receiver's carry: ||d h_t / d message|| against steps since delivery (log axis)",
            "Jacobian norm",
            true,
            (|s: &FlowStats| &s.jacobian) as fn(&FlowStats) -> &BTreeMap<usize, Mean>,
        ),
        (
            "td_error_by_step",
            "Where the TD error is: mean |delta| per step",
            "mean |delta|",
            false,
            |s: &FlowStats| &s.abs_delta,
        ),
    ] {
        let panels: Vec<LinePanel> = shown(g)
            .into_iter()
            .map(|game| {
                let ser = checkpoints(g, game)
                    .iter()
                    .enumerate()
                    .map(|(i, &e)| {
                        series(format!("epoch {e}"), &seed_mean(g, game, e, pick), i, log)
                    })
                    .collect();
                let x = if file == "jacobian_norm" {
                    "steps since delivery"
                } else {
                    "step"
                };
                panel(game.label(), x, y, log, ser)
            })
            .collect();
        let cols = panels.len().clamp(1, 3);
        line_figure_grid(dir.join(format!("{file}.png")), title, &panels, cols)?;
        out.push((file.into(), title.into()));
    }

    // Gate activity against the checkpoint epoch: mean and saturated shares, per game.
    let mut panels = Vec::new();
    for game in shown(g) {
        let mut per: BTreeMap<String, BTreeMap<usize, [Vec<f64>; 3]>> = BTreeMap::new();
        for r in g.runs.iter().filter(|r| r.game == game) {
            for (e, s) in &r.checkpoints {
                for (name, a) in &s.gates {
                    let slot = per.entry(name.clone()).or_default().entry(*e).or_default();
                    for (v, x) in
                        slot.iter_mut()
                            .zip([a.value.mean(), a.high_share(), a.low_share()])
                    {
                        v.extend(x);
                    }
                }
            }
        }
        let mut ser = Vec::new();
        for (i, (name, by_epoch)) in per.iter().enumerate() {
            for (j, what) in ["mean", "share > 0.95", "share < 0.05"].iter().enumerate() {
                let pts: BTreeMap<usize, f64> = by_epoch
                    .iter()
                    .filter(|(_, v)| !v[j].is_empty())
                    .map(|(e, v)| (*e, mean(&v[j])))
                    .collect();
                ser.push(series(format!("{name}: {what}"), &pts, 3 * i + j, false));
            }
        }
        panels.push(panel(
            game.label(),
            "epoch",
            "gate value / share",
            false,
            ser,
        ));
    }
    let title = "The receiving cell's gates (top layer, running trials from step 2 on)";
    let cols = panels.len().clamp(1, 3);
    line_figure_grid(dir.join("gates.png"), title, &panels, cols)?;
    out.push(("gates".into(), title.into()));
    if !sweep_rows.is_empty() {
        sweep_figure(g, sweep_rows, dir)?;
        out.push(("lag_sweep".into(), SWEEP_TITLE.into()));
    }
    Ok(out)
}

const SWEEP_TITLE: &str =
    "Lag sweep: the long-term test with k extra tiles, against the lag between message and reward";

/// One point per sweep row where `f` has a value, with its band half-width or factor.
fn sweep_series(
    rows: &[SweepRow],
    label: &str,
    color: usize,
    f: impl Fn(&SweepRow) -> Option<(f64, f64)>,
    band: fn(Vec<f64>) -> Band,
) -> Series {
    let pts: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter_map(|r| f(r).map(|(y, w)| (r.reward_lag, y, w)))
        .collect();
    Series {
        label: label.into(),
        x: pts.iter().map(|p| p.0).collect(),
        y: pts.iter().map(|p| p.1).collect(),
        band: Some(band(pts.iter().map(|p| p.2).collect())),
        style: SeriesStyle::LineAndMarkers,
        color,
    }
}

/// One marker: a series of the main comparison at its reward lag (geometric mean over seeds).
fn marker(g: &GradflowRuns, id: GameId, lag: f64, color: usize) -> Option<Series> {
    let v: Vec<f64> = g
        .runs
        .iter()
        .filter(|r| r.game == id)
        .filter_map(|r| {
            r.checkpoints
                .iter()
                .find(|(e, _)| *e == g.cfg.key_epoch)
                .and_then(|(_, s)| s.total.mean())
        })
        .filter(|v| *v > 0.0)
        .collect();
    let (m, f) = geometric_mean_std(&v)?;
    Some(Series {
        label: format!("{} (geometric mean over seeds)", id.label()),
        x: vec![lag],
        y: vec![m],
        band: Some(Band::TimesDivide(vec![f])),
        style: SeriesStyle::Markers,
        color,
    })
}

fn sweep_figure(g: &GradflowRuns, all: &[SweepRow], dir: &Path) -> Result<()> {
    let (rows, matched): (Vec<SweepRow>, Vec<SweepRow>) =
        all.iter().cloned().partition(|r| !r.matched);
    let rows = &rows[..];
    let cell_of = |v: &[SweepRow]| v.first().map_or(String::new(), |r| r.cell.clone());
    let mut magnitude = vec![sweep_series(
        rows,
        &format!(
            "long-term test ({}), k extra tiles: geometric mean ×/÷ std over seeds",
            cell_of(rows)
        ),
        0,
        |r| r.mean_abs_gradient_geo,
        Band::TimesDivide,
    )];
    if !matched.is_empty() {
        magnitude.push(sweep_series(
            &matched,
            &format!(
                "long-term test with the DLG's cell ({}), k extra tiles",
                cell_of(&matched)
            ),
            1,
            |r| r.mean_abs_gradient_geo,
            Band::TimesDivide,
        ));
    }
    let lag_w = waiting_reward_lag(g.cfg.waiting.nsteps(), g.cfg.waiting.extra_tiles);
    magnitude.extend(marker(
        g,
        GameId::Dlg,
        dlg_reward_lag(g.cfg.dlg.nsteps()),
        3,
    ));
    if g.cfg.matched_series() == Some(GameId::WaitingMatched) {
        magnitude.extend(marker(g, GameId::WaitingMatched, lag_w, 2));
    }
    magnitude.extend(marker(
        g,
        GameId::DlgMatched,
        dlg_reward_lag(g.cfg.dlg.nsteps()),
        4,
    ));
    let outcome = vec![
        sweep_series(
            rows,
            "final test success (mean ± std)",
            0,
            |r| r.final_test_success.map(|m| (m.mean, m.std)),
            Band::PlusMinus,
        ),
        sweep_series(
            rows,
            "share of seeds with a protocol",
            1,
            |r| r.protocol_share.map(|p| (p, 0.0)),
            Band::PlusMinus,
        ),
        sweep_series(
            rows,
            "gradient share of the reward step's TD error (mean ± std)",
            4,
            |r| r.reward_step_share.map(|m| (m.mean, m.std)),
            Band::PlusMinus,
        ),
    ];
    let x = "lag between the message's delivery and the reward (steps, mean over levers)";
    let mut panels = vec![
        panel(
            format!(
                "mean |d loss / d message| at epoch {} (log axis)",
                g.cfg.key_epoch
            ),
            x,
            "mean |gradient|",
            true,
            magnitude,
        ),
        panel(
            "learning outcome and where the gradient comes from".into(),
            x,
            "success / share",
            false,
            outcome,
        ),
    ];
    panels[1].y_range = Some((0.0, 1.05));
    line_figure_grid(dir.join("lag_sweep.png"), SWEEP_TITLE, &panels, 2)
}

pub fn index_md(
    g: &GradflowRuns,
    s: &Summary,
    figures: &[(String, String)],
    runs: &std::path::Path,
) -> String {
    let mut md = page_header(&PageHeader {
        title: "Gradient flow to the messages",
        reproduces: &format!(
            "the message gradients of {} (its Hypothesis 4) and measures along their path why they are small",
            paper_section("5.4")
        ),
        seeds: &seed_list(g.cfg.first_seed, g.cfg.seeds),
        quick: s.quick,
        runs,
        n_runs: g.runs.len(),
        run_seconds: s.run_seconds,
        report: super::REPORT,
    });
    let _ = writeln!(
        md,
        "Flat DIAL on the DLG and on the long-term test, {} seeds each, measured at the checkpoints {:?} (DLG) and {:?} (long-term test) on {} training-mode trials with frozen weights. Each delivered message's gradient is split into the contributions of the TD errors of the later steps (one backward pass per loss step); the receiver's hidden-state Jacobian norm is estimated from {} random directions per step and agent. Method: docs/results/gradflow.md.\n",
        s.seeds,
        g.cfg.dlg.probe.checkpoints,
        g.cfg.waiting.probe.checkpoints,
        g.cfg.dlg.probe.probe_trials,
        g.cfg.directions
    );
    let matched = match g.cfg.matched_series() {
        Some(GameId::WaitingMatched) => format!(
            " The long-term test also runs with the DLG's cell ({}, `waiting-matched` runs), and the receiver's recurrence is compared on that pair.",
            cell_name(g.cfg.dlg.model.rnn)
        ),
        Some(_) => " Both games run the same cell.".to_string(),
        None => " The games run different cells and no matched run was asked for: the recurrence is compared across cells.".to_string(),
    };
    let sweep = if g.cfg.lag_sweep.is_empty() {
        String::new()
    } else {
        format!(
            " The lag sweep runs the long-term test with {:?} extra tiles in front of every lever (same seeds; the message still goes out at step 1, the earliest joint pull comes k steps later, the episode limit grows by k).",
            g.cfg.lag_sweep
        )
    };
    let _ = writeln!(md, "Controls:{matched}{sweep}\n");
    md.push_str("## Verdict\n\n");
    for p in &s.verdict {
        let _ = writeln!(md, "{p}\n");
    }
    md.push_str(&ratio_table(g, s));
    md.push_str(&sweep_table_md(s));
    let _ = writeln!(
        md,
        "Check of the split: the per-step contributions add up to the total gradient; summed |gap| / summed |gradient| is at most {} over all checkpoints (f32 rounding).\n",
        sig(s.headline.get("max_sum_gap").copied().unwrap_or(f64::NAN))
    );
    let _ = writeln!(
        md,
        "## Headline statistics (epoch {}, mean over seeds)\n",
        s.key_epoch
    );
    md.push_str("| statistic | value |\n|---|---|\n");
    for (k, v) in &s.headline {
        let _ = writeln!(md, "| {k} | {} |", sig(*v));
    }
    md.push_str("\n## Figures\n\n");
    for (file, caption) in figures {
        let _ = writeln!(md, "### {caption}\n\n![{caption}]({file}.png)\n");
    }
    md.push_str("## Files\n\n`gradient_by_lag.csv`, `td_error_by_step.csv` (with the loss share per step), `jacobian_norm.csv`, `gates.csv`, `totals.csv` (every run, the sweep's included), `lag_sweep.csv`, `summary.json`, `config.toml`.\n");
    md
}

fn cell_name(r: crate::model::RnnKind) -> &'static str {
    r.name()
}

/// The ratios of the verdict, each with the pair it compares.
fn ratio_table(g: &GradflowRuns, s: &Summary) -> String {
    let (dc, wc) = (
        cell_name(g.cfg.dlg.model.rnn),
        cell_name(g.cfg.waiting.model.rnn),
    );
    let paper = format!("long-term test ({wc}) / DLG ({dc})");
    let matched = format!("long-term test ({dc}) / DLG ({dc})");
    let mut md = String::from(
        "### Ratios (long-term test / DLG, epoch of the verdict)\n\n| ratio | pair | value |\n|---|---|---|\n",
    );
    let rows = s
        .ratios
        .iter()
        .filter(|(k, _)| !k.contains('/'))
        .map(|(k, v)| (k.as_str(), paper.as_str(), *v))
        .chain(s.ratios.iter().filter_map(|(k, v)| {
            k.strip_prefix("matched/")
                .map(|n| (n, matched.as_str(), *v))
        }))
        .chain(s.ratios.get("lag_sweep/predicted_lag_factor").map(|v| {
            (
                "lag (predicted by the lag sweep)",
                "long-term test with extra tiles",
                *v,
            )
        }));
    for (name, pair, v) in rows {
        let _ = writeln!(md, "| {name} | {pair} | {} |", sig(v));
    }
    let used = match g.cfg.matched_series() {
        Some(GameId::WaitingMatched) => format!("the receiver's recurrence (jacobian_norm) from the pair with the same cell ({dc} in both), the total, the TD error and the lag from the games as the paper runs them ({wc} against {dc})"),
        Some(_) => format!("every ratio from the one pair (both games run the {dc})"),
        None => format!("every ratio from the games as the paper runs them ({wc} against {dc})"),
    };
    let _ = writeln!(md, "\nThe verdict takes {used}.\n");
    md
}

/// The sweep's points as a markdown table (empty without a sweep).
fn sweep_table_md(s: &Summary) -> String {
    if s.lag_sweep.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "### Lag sweep (`lag_sweep.csv`)\n\n| extra tiles k | lag message -> reward | runs | mean \\|gradient\\| | geometric mean | reward-step share | final test success | protocol |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &s.lag_sweep {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {} × {} | {} | {} | {} | {} | {} |",
            r.extra_tiles,
            r.reward_lag,
            r.seeds,
            r.series,
            fmt_mean_std(r.mean_abs_gradient),
            r.mean_abs_gradient_geo
                .map_or("n/a".into(), |(m, f)| format!("{} ×/÷ {}", sig(m), sig(f))),
            fmt_mean_std(r.reward_step_share),
            fmt_mean_std(r.final_test_success),
            r.protocol_share
                .map_or("n/a".into(), |p| format!("{:.0} % of seeds", 100.0 * p)),
        );
    }
    for f in s.lag_fit.iter().chain(&s.lag_fit_matched) {
        let _ = writeln!(
            md,
            "\nFit of ln(mean |gradient|) against the lag ({}), one least-squares slope per seed: {} ± {} (std over {} seeds){}; each step of lag multiplies the gradient by {}: {}. \"Protocol\": the final evaluation's success interval lies above the no-communication floor and its messages carry lever information (`MessageEval::shows_protocol`).",
            f.cell,
            sig(f.slope),
            sig(f.slope_std),
            f.seeds,
            f.ci.map_or(String::new(), |(lo, hi)| format!(", 95 % CI {} to {}", sig(lo), sig(hi))),
            sig(f.factor_per_step()),
            f.fading(),
        );
    }
    md.push('\n');
    md
}
