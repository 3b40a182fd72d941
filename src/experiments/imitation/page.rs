//! The report's figures (with `curves.csv`, their data) and its markdown page.

use std::fmt::Write as _;
use std::path::Path;

use super::summary::{
    ImitationSummary, NAIVE_EARLY_PULL_MIN, NAIVE_MI_MAX, NAIVE_SUCCESS_TOL, PROTOCOL_MI_ALPHA,
    STUCK_SUCCESS_MAX,
};
use super::{Hypothesis, ImitationRuns};
use crate::error::Result;
use crate::experiments::scaffold::{
    page_header, paper_section, run_grade, test_points, PageHeader,
};
use crate::experiments::seed_curves::{
    seed_curve_panels, seed_values_table, Level, SeedCurve, FLOOR_COLOR,
};
use crate::report::{line_figure, mean, sig};

fn opt(v: Option<f64>) -> String {
    v.map_or("n/a".into(), sig)
}

/// Per seed: greedy test success averaged over windows of `window` tests, at the window's last
/// epoch.
pub fn test_curves(r: &ImitationRuns) -> Vec<Vec<(usize, f64)>> {
    r.runs
        .iter()
        .map(|run| {
            let tests = test_points(run);
            tests
                .chunks(r.cfg.window)
                .map(|c| {
                    let ys: Vec<f64> = c.iter().map(|p| p.1).collect();
                    (c.last().expect("non-empty chunk").0, mean(&ys))
                })
                .collect()
        })
        .collect()
}

fn eval_curves(
    r: &ImitationRuns,
    f: impl Fn(&crate::probe::messages::MessageEval) -> Option<f64>,
) -> Vec<Vec<(usize, f64)>> {
    r.runs
        .iter()
        .map(|run| {
            run.message_evals
                .iter()
                .filter_map(|e| f(e).map(|v| (e.epoch, v)))
                .collect()
        })
        .collect()
}

/// Per-seed curves as [`SeedCurve`]s of the series `series`, each with its run's grade.
fn by_seed(
    r: &ImitationRuns,
    series: &str,
    label: &str,
    curves: Vec<Vec<(usize, f64)>>,
) -> Vec<SeedCurve> {
    r.runs
        .iter()
        .zip(curves)
        .map(|(run, c)| SeedCurve {
            series: series.into(),
            label: label.into(),
            seed: run.config.seed,
            grade: run_grade(run).map(|g| g.0),
            points: c.into_iter().map(|(x, y)| (x as f64, Some(y))).collect(),
        })
        .collect()
}

/// `curves.csv` (the figures' data, seed by seed) and the figures `learning_curve.png`,
/// `messages.png`: every seed its own line in its final grade's colour, no mean over seeds.
pub(super) fn figures(r: &ImitationRuns, summary: &ImitationSummary, dir: &Path) -> Result<()> {
    let success = by_seed(
        r,
        "test_success",
        &format!("greedy test batches, windows of {} tests", r.cfg.window),
        test_curves(r),
    );
    let eval_success = by_seed(
        r,
        "eval_success",
        &format!("evaluations of {} trials", r.cfg.run.probe.message_trials),
        eval_curves(r, |e| Some(e.success)),
    );
    let mi = by_seed(
        r,
        "mi_bits",
        "mutual information lever ; message (plug-in, mean of the senders)",
        eval_curves(r, |e| Some(e.mi_mean())),
    );
    let early = by_seed(
        r,
        "early_pull_rate",
        "nearer agent pulls on arrival (different levers)",
        eval_curves(r, |e| e.early_pull_rate),
    );
    let all: Vec<SeedCurve> = [&success, &eval_success, &mi, &early]
        .into_iter()
        .flatten()
        .cloned()
        .collect();
    seed_values_table(&all, "value").write_csv(dir.join("curves.csv"))?;

    let alg = r.cfg.run.train.algorithm.name().to_uppercase();
    let bars = |_: &str| {
        vec![
            Level {
                label: "naive: pull on arrival",
                value: summary.naive_baseline,
                color: 6,
            },
            Level {
                label: "oracle",
                value: summary.oracle,
                color: 0,
            },
        ]
    };
    let mut panels = seed_curve_panels(&success, bars, "epoch");
    panels.extend(seed_curve_panels(&eval_success, bars, "epoch"));
    if let Some(p) = panels.get_mut(1) {
        p.y_label = "evaluation success".into();
    }
    line_figure(
        dir.join("learning_curve.png"),
        &format!(
            "{alg} + imitation ({}) on the DLG: success per seed, coloured by the seed's final grade",
            r.cfg.run.train.imitation.name(),
        ),
        &panels,
    )?;
    let entropy = summary.lever_entropy_bits;
    let mut panels = seed_curve_panels(
        &mi,
        |_| {
            vec![Level {
                label: "lever entropy H(L)",
                value: entropy,
                color: FLOOR_COLOR,
            }]
        },
        "epoch",
    );
    panels.extend(seed_curve_panels(&early, |_| Vec::new(), "epoch"));
    if let Some(p) = panels.get_mut(0) {
        p.y_label = "bits".into();
        p.y_range = Some((0.0, entropy * 1.1));
    }
    if let Some(p) = panels.get_mut(1) {
        p.y_label = "fraction of trials".into();
    }
    line_figure(
        dir.join("messages.png"),
        "What the step-1 messages say about the sender's lever, and how the agents pull, per seed",
        &panels,
    )?;
    Ok(())
}

/// The final (lever, message) counts of sender 0 of every seed as a markdown table.
pub(super) fn counts_md(r: &ImitationRuns) -> String {
    let mut md = String::new();
    for run in &r.runs {
        let Some(last) = run.message_evals.last() else {
            continue;
        };
        let table = &last.counts[0];
        let symbols: Vec<u32> = {
            let mut v: Vec<u32> = table.keys().map(|k| k.1).collect();
            v.sort();
            v.dedup();
            v
        };
        let levers: Vec<u32> = {
            let mut v: Vec<u32> = table.keys().map(|k| k.0).collect();
            v.sort();
            v.dedup();
            v
        };
        let _ = writeln!(
            md,
            "\nSeed {}, epoch {}, sender = agent 1 (trials by lever and message; message = bit pattern):\n",
            run.config.seed, last.epoch
        );
        let head: Vec<String> = symbols
            .iter()
            .map(|m| format!("m={m:0w$b}", w = r.cfg.run.model.comm_bits))
            .collect();
        let _ = writeln!(md, "| lever | {} |", head.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(symbols.len()));
        for l in levers {
            let cells: Vec<String> = symbols
                .iter()
                .map(|m| table.get(&(l, *m)).copied().unwrap_or(0).to_string())
                .collect();
            let _ = writeln!(md, "| {l} | {} |", cells.join(" | "));
        }
    }
    md
}

/// Every deliberate difference from the paper's experiment, from the settings used.
fn differences(r: &ImitationRuns) -> Vec<String> {
    let c = &r.cfg.run;
    let m = &c.model;
    let (paper_net, paper_other) = match r.hypothesis {
        Hypothesis::Two => ("LSTM 2x512", "epsilon 0.05, dropout 0.3, C = 3"),
        Hypothesis::Three => ("LSTM 5x448", "sigma 20, epsilon 0.01, dropout 0.3, C = 3"),
    };
    let mut d = vec![
        format!(
            "Network {} {}x{} instead of the paper's {paper_net} (docs/reference-code.md §7.2), and {} epochs instead of 31250: the paper's nets cost far too much here (2 shared cores). Other settings of the paper's run ({paper_other}): here epsilon {}, dropout {}, C = {}, sigma {}.",
            m.rnn.name(),
            m.layers,
            m.hidden,
            c.epochs,
            c.train.epsilon,
            m.dropout,
            m.comm_bits,
            c.dru.sigma
        ),
        format!(
            "Learning rate {} (paper: 5e-4); standard RMSprop (the 2018 runs predate the fork's state-reset bug, docs/reference-code.md §4.5).",
            c.train.learning_rate
        ),
        "Legal actions as in our DIAL DLG for both algorithms (forced stay at step 1, stay/forward off the lever). The reference code's RIAL ranges force \"forward\" off the lever and allow no stay at step 1, so its agents never stood on tile 1 together at step 2 and no RIAL message could be delivered (docs/reference-code.md §1.2).".into(),
        "Test episodes run without dropout (the reference kept it on); bootstrap targets use the legal actions of the next state (docs/reference-code.md §4.3).".into(),
    ];
    if c.train.algorithm == crate::config::Algorithm::Rial {
        d.push("RIAL messages enter the receiver as +-20 logits of the one-hot symbol through the same sigmoid, batch norm, linear and ReLU as DIAL messages (the reference: one-hot into a linear layer only); the previous message action is not an input; bootstraps average the max over actions and over message actions when a message action is taken (the DIAL original's `model_avg_q`); the target network sees the messages actually received.".into());
    }
    d
}

pub(super) fn index_md(
    r: &ImitationRuns,
    s: &ImitationSummary,
    counts: &str,
    runs: &Path,
) -> String {
    let c = &r.cfg.run;
    let name = r.hypothesis.name();
    let mut md = String::new();
    md.push_str(&page_header(&PageHeader {
        title: r.hypothesis.title(),
        reproduces: &format!(
            "{}: {} + imitation ({}) on the DLG, {} epochs of {} trials each",
            paper_section(r.hypothesis.section()),
            c.train.algorithm.name().to_uppercase(),
            c.train.imitation.name(),
            c.epochs,
            c.batch
        ),
        seeds: &s.seeds,
        quick: s.quick,
        runs,
        n_runs: r.runs.len(),
        run_seconds: s.run_seconds,
        report: name,
    }));
    let _ = writeln!(md, "{}\n", r.hypothesis.paper());
    let _ = writeln!(md, "## Verdict (computed from the data)\n");
    for p in &s.verdict {
        let _ = writeln!(md, "{p}\n");
    }
    let _ = writeln!(
        md,
        "## Learning curve\n\n![learning curve](learning_curve.png)\n"
    );
    let _ = writeln!(
        md,
        "Greedy test success (no exploration, no imitation, discretised messages): the test batch of every {}th epoch averaged over windows of {} tests, and every {} epochs an evaluation on {} trials. The naive baseline is P(L1 = L2) = {} computed from the game's lever distribution (pulling on arrival wins exactly when the levers are equal); the oracle is the expert policy played on {} trials ({}).\n",
        c.train.test_every,
        r.cfg.window,
        c.probe.message_every,
        c.probe.message_trials,
        sig(s.naive_baseline),
        s.oracle_trials,
        sig(s.oracle)
    );
    let _ = writeln!(md, "## Messages\n\n![messages](messages.png)\n");
    let _ = writeln!(
        md,
        "Mutual information between a sender's lever and its discretised step-1 message (the message every trial delivers), estimated by the plug-in estimator from the evaluation's greedy test trials (each trial gives one (lever, message) pair per sender; the two senders' estimates are averaged). Its upward bias for independent variables is about (K_L - 1)(K_M - 1) / (2 N ln 2) bits (Miller-Madow; K = observed values, N = trials), listed per seed below; the estimate is bounded by H(L) = {} bits (log2 3 = 1.585 would need equally likely levers). \"Pull on arrival\": among trials with different levers, the fraction in which the agent with the nearer lever pulled at step L + 1, the first step it can stand on its lever (1 for the naive solution, 0 for the expert, who waits).\n",
        sig(s.lever_entropy_bits)
    );
    let _ = writeln!(md, "## Per seed (final evaluation)\n");
    let _ = writeln!(
        md,
        "| seed | epoch | success ({} trials) | equal levers | different levers | last 10 tests | first test >= 0.95 | MI (bits) | MI bias | pull on arrival | solution |",
        s.per_seed.first().map_or(0, |x| x.final_trials)
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for x in &s.per_seed {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            x.seed,
            x.final_epoch,
            sig(x.final_success),
            opt(x.final_success_equal_levers),
            opt(x.final_success_unequal_levers),
            opt(x.last10_test_success),
            x.first_epoch_test_success_095
                .map_or("never".into(), |e| e.to_string()),
            sig(x.final_mi_bits),
            sig(x.final_mi_bias_bits),
            opt(x.final_early_pull_rate),
            x.solution
        );
    }
    let _ = writeln!(
        md,
        "\nSolutions are named from the final evaluations: **protocol** if the 95 % Wilson interval of the success over the run's final evaluation (`final.json`, at least 3000 greedy trials) lies above the exact no-communication floor {} and a permutation test finds lever information in the step-1 messages at the {PROTOCOL_MI_ALPHA} level; otherwise, from the last message evaluation: **naive (pull on arrival)** if |success - {}| <= {NAIVE_SUCCESS_TOL}, MI <= {NAIVE_MI_MAX} bits and pull on arrival >= {NAIVE_EARLY_PULL_MIN}; **naive policy, informative messages** if the success and pull conditions of the naive solution hold but MI > {NAIVE_MI_MAX} bits; **stuck** if success <= {STUCK_SUCCESS_MAX}; else **partial**.\n",
        sig(s.no_comm_floor),
        sig(s.naive_baseline)
    );
    let _ = writeln!(md, "{counts}");
    let _ = writeln!(md, "## Differences from the paper\n");
    for d in differences(r) {
        let _ = writeln!(md, "- {d}");
    }
    let _ = writeln!(
        md,
        "\n## Files\n\n`curves.csv` (the figures' data, seed by seed: series, seed, grade, epoch, value), `message_info.csv` (every evaluation of every seed), `final_messages.csv` (lever x message counts of the last evaluation), `seeds.csv`, `summary.json`, `config.toml` (the settings); each run's files (epochs.csv, message_info.csv, messages.csv, final.json, record.json, run.json) are in its directory in the runs directory named above.\n\nRegenerate: `dlg-analyze {name}{}`.",
        if s.quick { " --quick" } else { "" }
    );
    md
}
