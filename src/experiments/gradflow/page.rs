//! The report's figures and its markdown page.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::summary::{lag_means, Summary};
use super::{GameId, GradflowRuns};
use crate::error::Result;
use crate::experiments::scaffold::{page_header, paper_section, seed_list, PageHeader};
use crate::probe::gradflow::{FlowStats, Mean};
use crate::report::{line_figure_grid, mean, sig, LinePanel, Series, SeriesStyle};

fn checkpoints(g: &GradflowRuns, game: GameId) -> Vec<usize> {
    match game {
        GameId::Dlg => g.cfg.dlg.probe.checkpoints.clone(),
        GameId::Waiting => g.cfg.waiting.probe.checkpoints.clone(),
    }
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
pub fn figures(g: &GradflowRuns, dir: &Path) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    let mut lag_panels = Vec::new();
    for game in GameId::ALL {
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
        let panels: Vec<LinePanel> = GameId::ALL
            .iter()
            .map(|&game| {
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
                panel(game.label().into(), x, y, log, ser)
            })
            .collect();
        line_figure_grid(dir.join(format!("{file}.png")), title, &panels, 2)?;
        out.push((file.into(), title.into()));
    }

    // Gate activity against the checkpoint epoch: mean and saturated shares, per game.
    let mut panels = Vec::new();
    for game in GameId::ALL {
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
            game.label().into(),
            "epoch",
            "gate value / share",
            false,
            ser,
        ));
    }
    let title = "The receiving cell's gates (top layer, running trials from step 2 on)";
    line_figure_grid(dir.join("gates.png"), title, &panels, 2)?;
    out.push(("gates".into(), title.into()));
    Ok(out)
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
    md.push_str("## Verdict\n\n");
    for p in &s.verdict {
        let _ = writeln!(md, "{p}\n");
    }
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
    md.push_str("## Files\n\n`gradient_by_lag.csv`, `td_error_by_step.csv` (with the loss share per step), `jacobian_norm.csv`, `gates.csv`, `totals.csv`, `summary.json`, `config.toml`.\n");
    md
}
