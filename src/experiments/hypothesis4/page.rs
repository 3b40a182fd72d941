//! The report page (`index.md`) and the regression baseline of a quick report.

use super::summary::Summary;
use super::table2::{paper_code, CodeRow};
use super::*;
use crate::experiments::scaffold::{page_header, paper_section, PageHeader};
use crate::report::sig;

/// The report page.
pub(super) fn index_md(
    h: &H4Runs,
    s: &Summary,
    codes: &[CodeRow],
    fig4_note: &str,
    figures: &[(&str, &str)],
    runs: &std::path::Path,
) -> String {
    let mut m = String::new();
    m.push_str(&page_header(&PageHeader {
        title: "Hypothesis 4: do the gradients reaching the communication vanish?",
        reproduces: &format!(
            "{}: flat DIAL on the Dungeon Lever Game (`dlg`) and on the long-term communication test (`waiting`)",
            paper_section("5.4")
        ),
        seeds: &s.seeds,
        quick: s.quick,
        runs,
        n_runs: h.runs.values().map(Vec::len).sum::<usize>() + h.other_runs.0,
        run_seconds: s.run_seconds,
        report: REPORT,
    }));
    let _ = writeln!(m, "## Success bars\n");
    let _ = writeln!(
        m,
        "| game | pull on arrival | no-communication floor (exact) | oracle |\n|---|---|---|---|"
    );
    for (game, f) in &s.floors {
        let _ = writeln!(
            m,
            "| {game} | {} | {} | {} |",
            sig(f.naive),
            sig(f.no_comm),
            sig(f.oracle)
        );
    }
    let _ = writeln!(m, "\nThe floor is the best expected success of any pair of policies whose messages carry no content (each agent sees its own lever, position, step and whether the channel is open), computed by exhaustive enumeration (`game::floor`). Beating it is the bar for \"learned to communicate\".\n");
    let _ = writeln!(m, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(m, "{p}\n");
    }
    let _ = writeln!(m, "## Per seed: final evaluation\n");
    let _ = writeln!(m, "| series | seed | trials | success (95 % Wilson) | MI bits (Miller-Madow) | permutation p | protocol |\n|---|---|---|---|---|---|---|");
    for r in &s.seed_rows {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} ({}-{}) | {} | {} | {} |",
            r.series,
            r.seed,
            r.trials,
            sig(r.success),
            sig(r.success_lo),
            sig(r.success_hi),
            sig(r.mi_bits),
            sig(r.mi_p_value),
            if r.protocol { "yes" } else { "no" }
        );
    }
    let _ = writeln!(m, "\nData: [`seeds.csv`](seeds.csv).\n");
    let _ = writeln!(
        m,
        "## Key numbers (checkpoint probes of {} trials, mean ± std over seeds)\n",
        h.cfg.dlg.probe.probe_trials
    );
    let _ = writeln!(m, "Paper scope: agent 2's step-1 message as agent 1 receives it, one value per trial (both bits; per bit and the other direction in [`paper_scope.csv`](paper_scope.csv)). Pooled: every delivered message of every step, both directions (per send step in [`send_steps.csv`](send_steps.csv)).\n");
    let _ = writeln!(
        m,
        "| series | statistic | {} |",
        s.key_epochs
            .iter()
            .map(|e| format!("epoch {e}"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(m, "|---|---|{}", "---|".repeat(s.key_epochs.len()));
    for id in h.runs.keys() {
        for (stat, name) in [
            ("paper_nonzero_frac", "non-zero share (paper scope)"),
            ("paper_above_1e-6", "share above 1e-6 (paper scope)"),
            (
                "paper_above_1pct_longterm_median",
                "share above 1 % of the long-term median (paper scope)",
            ),
            (
                "paper_mean_abs_nonzero",
                "mean non-zero \\|g\\| (paper scope)",
            ),
            ("nonzero_frac", "non-zero fraction (pooled)"),
            ("mean_abs_nonzero", "mean non-zero \\|g\\| (pooled)"),
        ] {
            let cells: Vec<String> = s
                .key_epochs
                .iter()
                .map(|e| {
                    let k = format!("{}/{stat}@{e}", id.key());
                    match (s.headline.get(&k), s.headline_std.get(&k)) {
                        (Some(a), Some(b)) => format!("{} ± {}", sig(*a), sig(*b)),
                        _ => "n/a".into(),
                    }
                })
                .collect();
            let _ = writeln!(m, "| {} | {name} | {} |", id.label(), cells.join(" | "));
        }
    }
    let paper = paper_points();
    let paper_row = |pick: fn(&PaperPoint) -> Option<f64>| -> String {
        s.key_epochs
            .iter()
            .map(|e| {
                paper
                    .iter()
                    .find(|p| p.0 == *e as f64)
                    .and_then(pick)
                    .map_or("n/a".into(), sig)
            })
            .collect::<Vec<_>>()
            .join(" | ")
    };
    let _ = writeln!(
        m,
        "| paper, DLG (Figure 5) | non-zero share | {} |",
        paper_row(|p| p.1)
    );
    let _ = writeln!(
        m,
        "| paper, DLG (Figure 6) | mean non-zero \\|g\\| | {} |\n",
        paper_row(|p| p.2)
    );
    if !s.tests.is_empty() {
        let _ = writeln!(
            m,
            "Welch t-tests across seeds:\n\n| comparison | t | df | p |\n|---|---|---|---|"
        );
        for (k, t) in &s.tests {
            let _ = writeln!(
                m,
                "| {k} | {:.2} | {:.1} | {} |",
                t.t,
                t.df,
                sig(t.p_two_sided)
            );
        }
        let _ = writeln!(m);
    }
    for (file, caption) in figures {
        let _ = writeln!(
            m,
            "## {caption}\n\n![{caption}]({file}.png)\n\nData: [`{file}.csv`]({file}.csv)\n"
        );
        if *file == "robustness" {
            if let Some(r) = &s.robustness {
                let _ = writeln!(
                    m,
                    "The base is this report's correct-routing DLG ({}); each row changes one setting of it.\n\n{}",
                    crate::experiments::scaffold::describe_config(&h.cfg.dlg),
                    crate::experiments::sensitivity::variants_md(&r.variants)
                );
            }
        }
    }
    let _ = writeln!(m, "{fig4_note}\n");
    let _ = writeln!(m, "## Table 2: the converged code of the long-term test\n");
    let _ = writeln!(m, "Sign of each message bit's logit (relative to the test threshold) sent at step 1, per sender lever, at the last epoch; agreement = share of messages with the majority sign. Paper (2 bits): lever 2 `--`, 3 `-+`, 4 `++` (any permutation of bits and signs is an equally good code).\n");
    let _ = writeln!(m, "| seed | lever | code | paper | agreement per bit | distinct codes for 2/3/4 |\n|---|---|---|---|---|---|");
    for r in codes.iter().filter(|r| r.game == "waiting") {
        let _ = writeln!(
            m,
            "| {} | {} | `{}` | `{}` | {} | {} |",
            r.seed,
            r.lever,
            r.code,
            paper_code(r.lever),
            r.agreement
                .iter()
                .map(|a| format!("{a:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            if r.seed_distinct { "yes" } else { "no" }
        );
    }
    let distinct = codes
        .iter()
        .filter(|r| r.game == "waiting" && r.lever == 2 && r.seed_distinct)
        .count();
    let _ = writeln!(m, "\n{distinct} of {} seeds converged to a distinct code for each lever. Data: [`table2_converged_messages.csv`](table2_converged_messages.csv) (also for `dlg`).\n", h.seeds.len());
    let _ = writeln!(m, "## What was run\n");
    let _ = writeln!(m, "Both games' full configurations are in [`config.toml`](config.toml); each run's directory (epochs.csv, grad_steps.csv, checkpoints.csv, probe_trials.csv, final.json, record.json, run.json) is in the runs directory named above. Message gradients are the exact d(sum of 1/2 TD errors)/d(message) captured by a zero probe variable on every delivered message (before the 1/(agents x batch) normalisation). Checkpoint probes run {} ordinary training-mode trials with frozen weights (not the paper's batch copies, which hide the inputs behind batch normalisation, docs/reference-code.md section 9.3). Per-epoch curves are the training batches' statistics averaged over windows of {} epochs.", h.cfg.dlg.probe.probe_trials, h.cfg.window);
    m
}

/// `findings.md`: the short table the README quotes, one row per series (regenerated with the
/// report, so that the README's numbers are the report's).
pub(super) fn findings_md(h: &H4Runs, s: &Summary) -> String {
    let mut m = String::new();
    let last = s.key_epochs.iter().max().copied().unwrap_or(0);
    let _ = writeln!(
        m,
        "| series | cell | grades (full / partial / none) | final success per seed, best first | seeds whose receivers listen | step-1 gradients above 1 % of the long-term median, epoch {last} (mean ± std) |\n|---|---|---|---|---|---|"
    );
    for (id, runs) in &h.runs {
        let key = id.key();
        let rows: Vec<&summary::SeedRow> = s.seed_rows.iter().filter(|r| r.series == key).collect();
        let grades = crate::probe::listening::Grade::ALL
            .map(|g| rows.iter().filter(|r| r.grade == g).count().to_string())
            .join(" / ");
        let mut success: Vec<f64> = rows.iter().map(|r| r.success).collect();
        success.sort_by(|a, b| b.total_cmp(a));
        let success = success
            .iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let listening = rows
            .iter()
            .filter(|r| r.listening.as_ref().is_some_and(|l| l.listening))
            .count();
        let share = match (
            s.headline
                .get(&format!("{key}/paper_above_1pct_longterm_median@{last}")),
            s.headline_std
                .get(&format!("{key}/paper_above_1pct_longterm_median@{last}")),
        ) {
            (Some(a), Some(b)) => format!("{} ± {}", sig(*a), sig(*b)),
            _ => "n/a".into(),
        };
        let label = runs.first().map_or(id.label().to_string(), |r| {
            summary::series_label(h, *id, &r.config)
        });
        let _ = writeln!(
            m,
            "| {label} | {} | {grades} of {} | {success} | {listening} of {} | {share} |",
            runs.first()
                .map_or(String::new(), |r| summary::cell_name(&r.config)),
            rows.len(),
            rows.len(),
        );
    }
    let floors: Vec<String> = s
        .floors
        .iter()
        .map(|(g, f)| format!("{g} {} (pull on arrival {})", sig(f.no_comm), sig(f.naive)))
        .collect();
    let _ = writeln!(
        m,
        "\nNo-communication floors (exact): {}. {} seeds. DLG settings: {}.",
        floors.join(", "),
        s.seeds.len(),
        crate::experiments::scaffold::describe_config(&h.cfg.dlg),
    );
    m
}
