//! `index.md` of the figures directory: series and their run directories, the figures, what
//! some runs lack, and the definitions.

use std::fmt::Write as _;

use crate::probe::listening::Grade;

use super::load::{LoadedRun, RunKind};
use super::series::SeriesRuns;
use super::{FiguresOptions, FiguresSummary};

/// A shell word: quoted when it holds anything but plain path characters.
fn shell_word(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=+,:@".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// The command that regenerates the directory.
fn command(opts: &FiguresOptions) -> String {
    let mut c = String::from("dlg-analyze figures");
    for r in &opts.runs {
        let _ = write!(c, " {}", shell_word(&r.display().to_string()));
    }
    for l in &opts.labels {
        let _ = write!(c, " --label {}", shell_word(l));
    }
    let _ = write!(c, " --out {}", shell_word(&opts.out.display().to_string()));
    c
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

pub(super) fn index_md(
    opts: &FiguresOptions,
    runs: &[LoadedRun],
    series: &[SeriesRuns],
    summary: &FiguresSummary,
    figures: &[(String, String)],
    window: super::rows::CurveWindow,
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "# Figures of {} run director{} in {} series\n",
        runs.len(),
        if runs.len() == 1 { "y" } else { "ies" },
        series.len()
    );
    let _ = writeln!(m, "Made by `dlg-analyze figures` from finished run directories; nothing was trained. Every series is the mean over its runs with a band: mean ± std (sample std over runs) for shares and success, geometric mean ×/÷ geometric std for magnitudes on a log axis. Each figure's data is the CSV of the same name.\n");
    let _ = writeln!(m, "## Series\n");
    let _ = writeln!(
        m,
        "| series | by | runs | grades (full / partial / none / no final evaluation) | run directories (seed, grade) |"
    );
    let _ = writeln!(m, "|---|---|---|---|---|");
    for s in series {
        let dirs: Vec<String> = s
            .runs
            .iter()
            .map(|&i| {
                let r = &runs[i];
                let kind = if r.kind == RunKind::Hierarchical {
                    ", hierarchical"
                } else {
                    ""
                };
                format!(
                    "`{}` ({}{kind}, {})",
                    cell(&r.dir.display().to_string()),
                    r.seed,
                    r.grade.map_or("no grade", Grade::name)
                )
            })
            .collect();
        let count = |g: Option<Grade>| s.runs.iter().filter(|&&i| runs[i].grade == g).count();
        let grades = format!(
            "{} / {} / {} / {}",
            count(Some(Grade::Full)),
            count(Some(Grade::Partial)),
            count(Some(Grade::None)),
            count(None)
        );
        let by = if s.labelled {
            let globs: Vec<String> = opts
                .labels
                .iter()
                .filter_map(|l| l.split_once('='))
                .filter(|(n, _)| n.trim() == s.name)
                .map(|(_, g)| format!("`{}`", cell(g.trim())))
                .collect();
            format!("--label {}", globs.join(", "))
        } else {
            "directory name".into()
        };
        let _ = writeln!(
            m,
            "| {} | {by} | {} | {grades} | {} |",
            cell(&s.name),
            s.runs.len(),
            dirs.join(", ")
        );
    }
    let _ = writeln!(m, "\n## Figures\n");
    for (stem, title) in figures {
        let _ = writeln!(
            m,
            "### {title}\n\n![{stem}]({stem}.png)\n\nData: [`{stem}.csv`]({stem}.csv).\n"
        );
    }
    if !summary.notes.is_empty() {
        let _ = writeln!(m, "## What some runs lack\n");
        for n in &summary.notes {
            let _ = writeln!(m, "- {n}");
        }
        m.push('\n');
    }
    let _ = writeln!(m, "## Definitions\n");
    let _ = writeln!(m, "- **Paper scope** (as the paper's Figures 5 and 6, and the `hypothesis4` report): the gradient of the TD loss on agent 2's step-1 message as agent 1 receives it, per trial of the checkpoint probe, both message bits pooled (`probe_trials.csv`, `send_step` 1, sender 1, receiver 0).");
    let _ = writeln!(m, "- **Pooled**: every delivered message element of the checkpoint probe, every step and direction (`checkpoints.csv`).");
    let _ = writeln!(m, "- **Figure 5**: per run and checkpoint the share of those gradients that are not exactly 0, and the share with |g| above the run's `probe.nonzero_eps` (the `threshold` column); then mean ± std over the series' runs (`n`: runs with a value).");
    let _ = writeln!(m, "- **Figure 6**: per run and checkpoint the mean |g| over the non-zero gradients; then the geometric mean and geometric std over the runs that have one.");
    let _ = writeln!(m, "- **Learning curves**: the greedy test success of `epochs.csv`, {}; every run its own line, coloured by the grade of its final evaluation (`final.json`; not graded without one), no mean over runs.", if window.per_test { "per test epoch".to_string() } else { format!("each run's tests averaged over windows of {} epochs (the `epoch` column is the window's end)", window.epochs) });
    let _ = writeln!(m, "- **Figure 4**: for the first run of each series with per-trial records, at its latest checkpoint, the sender's pre-noise logits of message bits 1 and 2 of every step-1 message, by the trial's outcome (docs/reference-code.md §5.1) and the sender's lever, with 1-std ellipses and the negative mean gradient as arrows.");
    let _ = writeln!(m, "\nRegenerate: `{}`", command(opts));
    m
}
