//! The report's figure and its markdown page.

use std::fmt::Write as _;
use std::path::Path;

use super::summary::{mean_curve, published_points, rolling_mean, PublishedPoint, SwitchSummary};
use super::SwitchRuns;
use crate::experiments::scaffold::test_points;
use crate::experiments::scaffold::{page_header, PageHeader};
use crate::game::switch::no_comm_floor;
use crate::report::{Band, LinePanel, Series, SeriesStyle};

/// One panel per number of prisoners: mean ± std over seeds, the published points (n = 3),
/// the no-communication floor and the oracle. Runs with a stop rule (n = 4) end at different
/// epochs, where a mean over seeds would be over the runs still training: their panel draws
/// each seed's mean of its last `final_tests` tests (the rule's statistic) instead.
pub fn figure_panels(h: &SwitchRuns) -> Vec<LinePanel> {
    let mut panels = Vec::new();
    for (&n, runs) in &h.runs {
        let cfg = h.cfg.config(n);
        let c = mean_curve(runs);
        // Runs that stop early are drawn up to the longest one, not to the budget.
        let x_max = if cfg.train.stop_at_success.is_some() {
            runs.iter()
                .map(|r| r.epochs.len())
                .max()
                .unwrap_or(cfg.epochs) as f64
        } else {
            cfg.epochs as f64
        };
        let flat = |label: &str, y: f64, color: usize| Series {
            label: label.to_string(),
            x: vec![0.0, x_max],
            y: vec![y, y],
            band: None,
            style: SeriesStyle::Line,
            color,
        };
        let w = h.cfg.report.final_tests;
        let mut series = if cfg.train.stop_at_success.is_some() {
            runs.iter()
                .enumerate()
                .map(|(i, r)| {
                    // From the w-th test on: before it there is no mean of the last w.
                    let m: Vec<(usize, f64)> = rolling_mean(&test_points(r), w)
                        .into_iter()
                        .filter_map(|(e, m)| Some((e, m?)))
                        .collect();
                    Series {
                        label: format!(
                            "seed {}, mean of last {w} tests{}",
                            r.config.seed,
                            if m.is_empty() {
                                " (fewer tests: none)"
                            } else {
                                ""
                            }
                        ),
                        x: m.iter().map(|p| p.0 as f64).collect(),
                        y: m.iter().map(|p| p.1).collect(),
                        band: None,
                        style: SeriesStyle::Line,
                        // Palette 2, 3 and 7 are the oracle, the published points, the floor.
                        color: [0, 1, 4, 5, 6, 8, 9][i % 7],
                    }
                })
                .collect()
        } else {
            vec![Series {
                label: format!("ours, mean ± std over {} seeds", runs.len()),
                x: c.epochs.clone(),
                y: c.mean.clone(),
                band: Some(Band::PlusMinus(c.std.clone())),
                style: SeriesStyle::Line,
                color: 0,
            }]
        };
        if n == 3 {
            let pts: Vec<PublishedPoint> = published_points()
                .into_iter()
                .filter(|p| p.method == "dial" && p.epoch <= x_max)
                .collect();
            series.push(Series {
                label: "published DIAL (PyTorch port, 20 seeds)".into(),
                x: pts.iter().map(|p| p.epoch).collect(),
                y: pts.iter().map(|p| p.normalised_reward).collect(),
                band: None,
                style: SeriesStyle::Markers,
                color: 3,
            });
        }
        series.push(flat(
            "no-communication floor",
            no_comm_floor(n, cfg.nsteps()).1,
            7,
        ));
        series.push(flat("oracle", 1.0, 2));
        panels.push(LinePanel {
            title: format!("n = {n}, T = {}", cfg.nsteps()),
            x_label: "epoch (32 episodes each)".into(),
            y_label: "greedy test reward / oracle".into(),
            log_y: false,
            y_range: Some((-0.5, 1.1)),
            x_range: Some((0.0, x_max)),
            series,
        });
    }
    panels
}

pub(super) fn index_md(h: &SwitchRuns, s: &SwitchSummary, runs: &Path) -> String {
    let mut md = String::new();
    md.push_str(&page_header(&PageHeader {
        title: "The switch riddle: a sanity benchmark of our DIAL",
        reproduces: &format!(
            "section 6.1 of Foerster, Assael, de Freitas, Whiteson (NIPS'16), the switch riddle, with `dlg-analyze switch{}` (every setting of the report and its runs: `config.toml` beside this page)",
            if s.quick { " --quick" } else { "" }
        ),
        seeds: &s.seeds,
        quick: s.quick,
        runs,
        n_runs: h.runs.values().map(Vec::len).sum(),
        run_seconds: s.run_seconds,
        report: super::REPORT,
    }));
    let _ = writeln!(md, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(md, "- {p}");
    }
    let _ = writeln!(md, "\n## Normalised reward against epochs\n");
    let _ = writeln!(md, "![normalised reward](switch_normalised_reward.png)\n");
    let _ = writeln!(
        md,
        "Each point is one greedy test batch of 32 episodes (discretised messages), its mean reward divided by the mean oracle reward of the same batch (1 where all prisoners visit, else 0), as in the DIAL code; the band is ± one std over seeds. A panel whose runs end at the DIAL paper's stop rule (n = 4) draws each seed's mean of its last {} tests instead, the rule's statistic, ending where the run stopped. Markers: the published DIAL curve for n = 3 (`fixtures/dial/`). Grey: the no-communication floor computed exactly by `game::switch::no_comm_floor`. Data: `curve_mean.csv`, `curves.csv`.\n",
        h.cfg.report.final_tests
    );
    let _ = writeln!(md, "## Per seed\n");
    let _ = writeln!(
        md,
        "| n | seed | epochs | first epoch ≥ {} | mean of last {} tests | wall s |\n|---|---|---|---|---|---|",
        s.level, h.cfg.report.final_tests
    );
    for (k, outs) in &s.per_seed {
        for o in outs {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.3} | {:.0} |",
                k.trim_start_matches('n'),
                o.seed,
                o.epochs,
                o.epoch_reaching
                    .map_or("never".to_string(), |e| e.to_string()),
                o.final_mean,
                o.wall_seconds
            );
        }
    }
    let _ = writeln!(md, "\n## Settings\n");
    for (n, cfg) in h.runs.keys().map(|&n| (n, h.cfg.config(n))) {
        let m = &cfg.model;
        let t = &cfg.train;
        let _ = writeln!(
            md,
            "- n = {n}: T = {}, {} epochs, batch {}, {} {} x {}, comm bits {}, sigma {}, RMSprop lr {} momentum {}, {}, epsilon {}, gamma {}, target every {}, test every {}.",
            cfg.nsteps(),
            cfg.epochs,
            cfg.batch,
            m.rnn.name(),
            m.layers,
            m.hidden,
            m.comm_bits,
            cfg.dru.sigma,
            t.learning_rate,
            t.momentum,
            t.grad_clip_norm
                .map_or(format!("element clamp {}", t.grad_clamp), |c| format!(
                    "global-norm clip {c}"
                )),
            t.epsilon,
            t.gamma,
            t.target_every,
            t.test_every
        );
    }
    let _ = writeln!(
        md,
        "\nDifferences from the PyTorch port: the sigmoid of the DRU sits at the receiver (as in the Lua code), batch norm on the message input only (the port also normalises inside the output MLP), test messages are thresholded at logit 0 (the port: 0.5), the loss is 1/2 sum of squared TD errors (the port: the sum, which only rescales the gradient before clipping). Each run's directory (`n<N>-seed<S>`: epochs.csv, grad_steps.csv, record.json, run.json) is in the runs directory named above."
    );
    md
}
