//! The headline statistics, the computed verdict, the report page and the regression baseline.

use super::*;
use crate::report::sig;

/// A Welch t-test as written to `summary.json`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TestResult {
    pub t: f64,
    pub df: f64,
    pub p_two_sided: f64,
}

impl From<TTest> for TestResult {
    fn from(t: TTest) -> Self {
        Self {
            t: t.t,
            df: t.df,
            p_two_sided: t.p_two_sided,
        }
    }
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    pub wall_seconds: f64,
    pub key_epochs: Vec<usize>,
    /// "series/statistic@epoch" -> mean over seeds (flat, sorted: easy to diff and to regress).
    pub headline: BTreeMap<String, f64>,
    /// Same keys, std over seeds.
    pub headline_std: BTreeMap<String, f64>,
    pub tests: BTreeMap<String, TestResult>,
    pub fig4_epochs: BTreeMap<String, Option<usize>>,
    pub verdict: Vec<String>,
}

pub(super) use crate::report::fmt_mean_std as fmt;

/// Per run: the mean of its last 10 greedy test batches (as the reference code's `te_r`; one
/// batch of 32 trials alone is too noisy to call a run converged or not).
pub(super) fn final_test(runs: &[RunResult]) -> Vec<Option<f64>> {
    runs.iter()
        .map(|r| {
            let last: Vec<f64> = r
                .epochs
                .iter()
                .rev()
                .filter_map(|e| e.test_success)
                .take(10)
                .collect();
            (!last.is_empty()).then(|| mean(&last))
        })
        .collect()
}

/// Compute the summary and the verdict paragraph from the runs.
pub fn summarise(h: &H4Runs, quick: bool) -> Summary {
    let mut headline = BTreeMap::new();
    let mut headline_std = BTreeMap::new();
    let mut tests = BTreeMap::new();
    let mut put = |k: String, v: Option<MeanStd>| {
        if let Some(m) = v {
            headline.insert(k.clone(), m.mean);
            headline_std.insert(k, m.std);
        }
    };
    let get = |id: SeriesId, epoch: usize, magnitude: bool| -> Vec<Option<f64>> {
        h.runs.get(&id).map_or(Vec::new(), |rs| {
            at_checkpoint(rs, epoch, |g| {
                if magnitude {
                    g.mean_abs_nonzero()
                } else {
                    g.nonzero_frac()
                }
            })
        })
    };
    let ids: Vec<SeriesId> = h.runs.keys().copied().collect();
    let all_epochs: Vec<usize> = {
        let mut e: Vec<usize> = h.cfg.dlg.probe.checkpoints.clone();
        e.extend(&h.cfg.waiting.probe.checkpoints);
        e.sort();
        e.dedup();
        e
    };
    for &id in &ids {
        for &e in &all_epochs {
            put(
                format!("{}/nonzero_frac@{e}", id.key()),
                mean_std(&get(id, e, false)),
            );
            put(
                format!("{}/mean_abs_nonzero@{e}", id.key()),
                mean_std(&get(id, e, true)),
            );
        }
        put(
            format!("{}/final_test_success", id.key()),
            mean_std(&final_test(&h.runs[&id])),
        );
    }
    let vals = |v: Vec<Option<f64>>| -> Vec<f64> { v.into_iter().flatten().collect() };
    let logs = |v: Vec<Option<f64>>| -> Vec<f64> {
        v.into_iter()
            .flatten()
            .filter(|x| *x > 0.0)
            .map(f64::log10)
            .collect()
    };
    for &e in &h.cfg.key_epochs {
        for dlg in [SeriesId::DlgCorrect, SeriesId::DlgPaper] {
            if !h.runs.contains_key(&dlg) {
                continue;
            }
            if let Some(t) = welch_t_test(
                &vals(get(dlg, e, false)),
                &vals(get(SeriesId::Waiting, e, false)),
            ) {
                tests.insert(
                    format!("nonzero_frac@{e}: {} vs waiting", dlg.key()),
                    t.into(),
                );
            }
            if let Some(t) = welch_t_test(
                &logs(get(dlg, e, true)),
                &logs(get(SeriesId::Waiting, e, true)),
            ) {
                tests.insert(
                    format!("log10 mean_abs_nonzero@{e}: {} vs waiting", dlg.key()),
                    t.into(),
                );
            }
        }
    }
    let verdict = verdict(h, &get, &tests);
    Summary {
        quick,
        seeds: h.seeds.clone(),
        wall_seconds: h.wall_seconds,
        key_epochs: h.cfg.key_epochs.clone(),
        headline,
        headline_std,
        tests,
        fig4_epochs: h
            .fig4_epochs
            .iter()
            .map(|(s, e)| (s.to_string(), *e))
            .collect(),
        verdict,
    }
}

pub(super) fn verdict(
    h: &H4Runs,
    get: &dyn Fn(SeriesId, usize, bool) -> Vec<Option<f64>>,
    tests: &BTreeMap<String, TestResult>,
) -> Vec<String> {
    let mut v = Vec::new();
    let first = *h.cfg.dlg.probe.checkpoints.iter().min().unwrap_or(&0);
    let last_key = *h.cfg.key_epochs.iter().max().unwrap_or(&0);
    let paper = paper_points();
    let paper_at = |e: usize| paper.iter().find(|p| p.0 == e as f64);
    let frac = |id, e| mean_std(&get(id, e, false));
    let mag = |id, e| mean_std(&get(id, e, true));
    v.push(format!(
        "The paper reports that in the Dungeon Lever Game the share of non-zero gradients reaching the communication falls to almost zero as the agents learn to walk (Figure 5: {} at epoch 0, {} at epoch 1000), while in the long-term communication test every message keeps receiving gradient, and concludes that DIAL fails on the DLG because its gradients vanish (Hypothesis 4).",
        paper_at(0).and_then(|p| p.1).map_or("n/a".into(), sig),
        paper_at(1000).and_then(|p| p.1).map_or("n/a".into(), sig),
    ));
    if h.runs.contains_key(&SeriesId::DlgPaper) {
        let (a, b) = (
            frac(SeriesId::DlgPaper, first),
            frac(SeriesId::DlgPaper, last_key),
        );
        let per_seed: Vec<f64> = get(SeriesId::DlgPaper, last_key, false)
            .into_iter()
            .flatten()
            .collect();
        let vanished = per_seed.iter().filter(|&&x| x < 0.05).count();
        let start_low = a.is_some_and(|m| m.mean < 0.05);
        let outcome = if vanished == per_seed.len() && !start_low {
            "the fraction falls to almost zero (below 0.05 in every seed): the collapse of Figure 5 is reproduced".to_string()
        } else if vanished == per_seed.len() {
            "the fraction is almost zero from the start (our untrained agents leave tile 1 at once), so the paper's start near 0.2 is not reproduced, but its end state is".to_string()
        } else {
            format!(
                "the fraction is below 0.05 in {vanished} of {} seeds; in the others it stays at {} (seeds whose policy keeps both agents on tile 1 in many trials), so the collapse of Figure 5 is reproduced only in part",
                per_seed.len(),
                per_seed.iter().filter(|&&x| x >= 0.05).map(|&x| sig(x)).collect::<Vec<_>>().join(", ")
            )
        };
        v.push(format!(
            "With the paper's routing of message gradients (availability re-evaluated on the final game state, spec 9.1) our DLG runs give a non-zero fraction of {} at epoch {first} and {} at epoch {last_key}: {outcome}.",
            fmt(a),
            fmt(b),
        ));
    }
    if h.runs.contains_key(&SeriesId::DlgCorrect) {
        let b = frac(SeriesId::DlgCorrect, last_key);
        let w = frac(SeriesId::Waiting, last_key);
        let kept = b.is_some_and(|m| m.mean > 0.5);
        v.push(format!(
            "With the routing decided in the forward pass (correct DIAL), the DLG non-zero fraction at epoch {last_key} is {} (long-term test: {}). {}",
            fmt(b),
            fmt(w),
            if kept {
                "Gradients do reach the DLG's messages: the vanishing share in the paper is an artefact of its routing, not of the learning problem."
            } else {
                "Even with correct routing few gradients reach the DLG's messages."
            }
        ));
        for &e in &h.cfg.key_epochs {
            let (md, mw) = (mag(SeriesId::DlgCorrect, e), mag(SeriesId::Waiting, e));
            let test = tests.get(&format!(
                "log10 mean_abs_nonzero@{e}: dlg-correct vs waiting"
            ));
            let ratio = match (md, mw) {
                (Some(a), Some(b)) if b.mean > 0.0 => Some(a.mean / b.mean),
                _ => None,
            };
            let judgement = match (ratio, test) {
                (Some(r), Some(t)) if t.p_two_sided < 0.05 && r < 0.1 => "the DLG's message gradients are significantly and much (over 10x) smaller",
                (Some(r), Some(t)) if t.p_two_sided < 0.05 && r < 1.0 => "the DLG's message gradients are significantly smaller, by less than a factor of 10",
                (Some(_), Some(t)) if t.p_two_sided < 0.05 => "the DLG's message gradients are significantly larger",
                _ => "the difference is not significant at the 5 % level",
            };
            v.push(format!(
                "Magnitude at epoch {e} (correct routing): DLG {} against long-term test {} (ratio {}; Welch t-test on log10 magnitudes across seeds: {}): {judgement}.",
                fmt(md),
                fmt(mw),
                ratio.map_or("n/a".into(), sig),
                test.map_or("not computable (fewer than two seeds per group)".into(), |t| format!(
                    "t = {:.2}, df = {:.1}, p = {}",
                    t.t,
                    t.df,
                    sig(t.p_two_sided)
                )),
            ));
        }
    }
    let succ = |id: SeriesId| h.runs.get(&id).and_then(|r| mean_std(&final_test(r)));
    let reached = |id: SeriesId| {
        h.runs.get(&id).map_or(0, |rs| {
            rs.iter()
                .filter(|r| run::first_epoch_reaching(r, 0.95).is_some())
                .count()
        })
    };
    let n = h.seeds.len();
    // A seed "clearly beats" the naive policy when its last-10-test mean exceeds 0.5.
    let per_seed = |id: SeriesId| -> Vec<f64> {
        h.runs.get(&id).map_or(Vec::new(), |rs| {
            final_test(rs).into_iter().flatten().collect()
        })
    };
    let beats = |id: SeriesId| per_seed(id).iter().filter(|&&x| x > 0.5).count();
    let list = |id: SeriesId| {
        per_seed(id)
            .iter()
            .map(|&x| sig(x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let k = beats(SeriesId::DlgCorrect);
    v.push(format!(
        "Final greedy test success (mean of the last 10 test batches): long-term test {} ({} of {n} seeds reached 0.95 at some test); DLG correct routing {} (per seed {}; {} of {n} reached 0.95); DLG paper routing {} (per seed {}). The naive 'pull on arrival' policy scores 0.375 in both games. {}",
        fmt(succ(SeriesId::Waiting)),
        reached(SeriesId::Waiting),
        fmt(succ(SeriesId::DlgCorrect)),
        list(SeriesId::DlgCorrect),
        reached(SeriesId::DlgCorrect),
        fmt(succ(SeriesId::DlgPaper)),
        list(SeriesId::DlgPaper),
        if !h.runs.contains_key(&SeriesId::DlgCorrect) {
            String::new()
        } else if k == 0 {
            "No correct-routing seed clearly beats the naive policy (above 0.5) within these epochs, so this report does not refute the paper's claim that flat DIAL cannot learn the DLG.".to_string()
        } else {
            format!(
                "{k} of {n} correct-routing seeds clearly beat the naive policy (above 0.5), against {} of {n} with the paper's routing: flat DIAL can learn a DLG protocol when its message gradients are routed correctly, against the paper's claim, though not reliably within these epochs.",
                beats(SeriesId::DlgPaper)
            )
        }
    ));
    v
}

/// The report page.
pub(super) fn index_md(
    h: &H4Runs,
    s: &Summary,
    codes: &[CodeRow],
    fig4_note: &str,
    figures: &[(&str, &str)],
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "# Hypothesis 4: do the gradients reaching the communication vanish?\n"
    );
    let _ = writeln!(
        m,
        "Reproduces section 5.4 of Ossenkopf, Jorgensen, Geihs (SAC'19): flat DIAL on the Dungeon Lever Game (`dlg`) and on the long-term communication test (`waiting`), seeds {:?}{}. Wall time {:.0} s. dlg-analyze {} (candle {}), git commit {}.\n",
        s.seeds,
        if s.quick { " (`--quick`: small networks, few epochs; not for conclusions)" } else { "" },
        s.wall_seconds,
        env!("CARGO_PKG_VERSION"),
        run::CANDLE_VERSION,
        run::git_commit().unwrap_or_else(|| "unknown".into())
    );
    let _ = writeln!(m, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(m, "{p}\n");
    }
    let _ = writeln!(
        m,
        "## Key numbers (checkpoint probes of {} trials, mean ± std over seeds)\n",
        h.cfg.dlg.probe.probe_trials
    );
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
            ("nonzero_frac", "non-zero fraction"),
            ("mean_abs_nonzero", "mean non-zero \\|g\\|"),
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
        "| paper, DLG (Figure 5) | non-zero fraction | {} |",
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
    let _ = writeln!(m, "Both games' full configurations are in [`config.toml`](config.toml); each run's directory is under `runs/` (epochs.csv, grad_steps.csv, checkpoints.csv, run.json). Message gradients are the exact d(sum of 1/2 TD errors)/d(message) captured by a zero probe variable on every delivered message (before the 1/(agents x batch) normalisation); \"non-zero\" means exactly non-zero. Checkpoint probes run {} ordinary training-mode trials with frozen weights (not the paper's batch copies, which hide the inputs behind batch normalisation, spec 9.3). Per-epoch curves are the training batches' statistics averaged over windows of {} epochs.", h.cfg.dlg.probe.probe_trials, h.cfg.window);
    m
}

/// The regression baseline of a (quick) report: its headline statistics at the key epochs with
/// explicit tolerances (fractions and success rates absolute, magnitudes relative).
pub fn baseline_json(s: &Summary) -> String {
    let mut stats = serde_json::Map::new();
    for (k, &v) in &s.headline {
        let at_key = s.key_epochs.iter().any(|e| k.ends_with(&format!("@{e}")));
        let tol = if k.contains("nonzero_frac") && at_key {
            0.1
        } else if k.contains("mean_abs_nonzero") && at_key {
            0.5 * v.abs()
        } else if k.ends_with("final_test_success") {
            0.25
        } else {
            continue;
        };
        stats.insert(k.clone(), serde_json::json!({ "value": v, "abs_tol": tol }));
    }
    let doc = serde_json::json!({
        "about": "Headline statistics of `dlg-analyze hypothesis4 --quick` with tolerances; checked by tests/hypothesis4.rs. Regenerate (explicitly) with: cargo run --release -- hypothesis4 --quick --write-baseline fixtures/regression/hypothesis4-quick.json",
        "seeds": s.seeds,
        "statistics": stats,
    });
    serde_json::to_string_pretty(&doc).expect("baseline serialises") + "\n"
}
