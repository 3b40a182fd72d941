//! `dlg-analyze figures RUN_DIR...`: Figures 5 and 6, the learning curves and (where a run has
//! per-trial records) Figure 4 of any set of run directories, grouped into series by
//! `--label NAME=GLOB`, each series drawn as the mean over its runs with a band. Nothing is
//! trained; the definitions are those of the `hypothesis4` report (docs/results/hypothesis4.md).

use std::path::{Path, PathBuf};

use serde::Serialize;

mod load;
mod page;
mod rows;
mod series;

pub use load::{load_run, Checkpoint, LoadedRun, RunKind};
pub use rows::{ShareRow, ABOVE, NONZERO, PAPER_SCOPE, POOLED};
pub use series::{default_name, Label, SeriesRuns};

use crate::error::{Error, Result};
use crate::probe::step1::{message_points, scatter_columns, scatter_panels};
use crate::report::atomic::absolute;
use crate::report::rows::fig_table;
use crate::report::{
    line_figure, line_figure_grid, scatter_figure, write_file, Output, StagedDir, Table,
};

/// The settings of one invocation.
#[derive(Debug, Clone)]
pub struct FiguresOptions {
    pub runs: Vec<PathBuf>,
    /// `NAME=GLOB` flags, in order.
    pub labels: Vec<String>,
    pub out: PathBuf,
    pub force: bool,
}

/// One series of the figures.
#[derive(Debug, Clone, Serialize)]
pub struct SeriesInfo {
    pub name: String,
    /// Its run directories, as given.
    pub runs: Vec<PathBuf>,
    pub labelled: bool,
}

/// What `figures` wrote (also `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct FiguresSummary {
    pub out: PathBuf,
    pub series: Vec<SeriesInfo>,
    /// The figures written, by file stem (a PNG and a CSV each).
    pub figures: Vec<String>,
    /// What some runs lack (no probe files, hierarchical, no step-1 messages).
    pub notes: Vec<String>,
}

/// Refuse an `--out` that is, contains or lies inside one of the run directories.
fn check_out_apart(out: &Path, runs: &[LoadedRun]) -> Result<()> {
    let o = absolute(out);
    for r in runs {
        let d = absolute(&r.dir);
        let reason = if d.starts_with(&o) {
            "is or contains"
        } else if o.starts_with(&d) {
            "lies inside"
        } else {
            continue;
        };
        return Err(Error::refused(
            out,
            format!(
                "--out {reason} the run directory `{}`; the figures must be written elsewhere (nothing was changed)",
                r.dir.display()
            ),
        ));
    }
    Ok(())
}

/// Read the runs (each once: a directory given twice counts once), group them into series.
fn load_all(opts: &FiguresOptions) -> Result<(Vec<LoadedRun>, Vec<SeriesRuns>)> {
    if opts.runs.is_empty() {
        return Err(Error::config(
            "RUN_DIR",
            "must name at least one run directory",
        ));
    }
    let labels = opts
        .labels
        .iter()
        .map(|l| Label::parse(l))
        .collect::<Result<Vec<_>>>()?;
    let mut seen = Vec::new();
    let mut runs = Vec::new();
    for dir in &opts.runs {
        let abs = absolute(dir);
        if seen.contains(&abs) {
            continue;
        }
        seen.push(abs);
        runs.push(load_run(dir)?);
    }
    let diverged: Vec<(String, crate::learn::stop::Divergence)> = runs
        .iter()
        .filter_map(|r| Some((r.dir.display().to_string(), r.diverged.clone()?)))
        .collect();
    if !diverged.is_empty() {
        return Err(Error::Diverged(format!(
            "{}; pass only the runs that finished",
            crate::run::diverged_runs_note(runs.len(), &diverged)
        )));
    }
    let series = series::group(&runs, &labels)?;
    Ok((runs, series))
}

/// What each run lacks, one line per run that lacks something.
fn run_notes(runs: &[LoadedRun]) -> Vec<String> {
    let mut notes = Vec::new();
    for r in runs {
        let d = r.dir.display();
        if r.kind == RunKind::Hierarchical {
            notes.push(format!("`{d}`: a hierarchical run: in the learning curves and the pooled statistics (its checkpoints probe the meta-controller's channel); it has no per-trial records, so it is not in the paper's scope or Figure 4."));
            continue;
        }
        match (&r.checkpoints, &r.records) {
            (None, None) => notes.push(format!(
                "`{d}`: no probe files (no `probe.checkpoints`): in the learning curves only."
            )),
            (Some(_), None) => notes.push(format!(
                "`{d}`: no probe_trials.csv: not in the paper's scope or Figure 4."
            )),
            (None, Some(_)) => notes.push(format!(
                "`{d}`: no checkpoints.csv: not in the pooled statistics."
            )),
            (Some(_), Some(recs)) => {
                let epochs = r.checkpoint_epochs();
                let scoped = epochs
                    .iter()
                    .filter(|&&e| {
                        recs.iter().any(|x| {
                            x.epoch == e
                                && x.send_step == 1
                                && (x.sender, x.receiver) == crate::probe::step1::PAPER_DIRECTION
                        })
                    })
                    .count();
                if scoped < epochs.len() {
                    notes.push(format!("`{d}`: step-1 messages from agent 2 to agent 1 at {scoped} of its {} checkpoints: the paper's scope has only those.", epochs.len()));
                }
            }
        }
        if r.tests.is_empty() {
            notes.push(format!(
                "`{d}`: no greedy test in epochs.csv: not in the learning curves."
            ));
        }
    }
    notes
}

/// Figure 4 of each series: the first run with per-trial records, at its latest checkpoint.
/// Returns (file stem, title, series name, run, epoch) of every figure written.
fn write_fig4(
    dir: &Path,
    runs: &[LoadedRun],
    series: &[SeriesRuns],
    notes: &mut Vec<String>,
) -> Result<Vec<(String, String)>> {
    let mut written = Vec::new();
    let mut stems: Vec<String> = Vec::new();
    for s in series {
        let Some(run) = s
            .runs
            .iter()
            .map(|&i| &runs[i])
            .find(|r| r.records.as_ref().is_some_and(|x| !x.is_empty()))
        else {
            notes.push(format!(
                "Series `{}`: no run with per-trial records, so no Figure 4.",
                s.name
            ));
            continue;
        };
        let records = run.records.as_deref().unwrap_or_default();
        let epoch = records.iter().map(|r| r.epoch).max().unwrap_or_default();
        let pts = message_points(records, epoch);
        if pts.is_empty() {
            notes.push(format!(
                "Series `{}`: `{}` has no step-1 messages of two or more bits at epoch {epoch}, so no Figure 4.",
                s.name,
                run.dir.display()
            ));
            continue;
        }
        let base = format!("fig4_{}", series::slug(&s.name));
        let mut stem = base.clone();
        let mut k = 2;
        while stems.contains(&stem) {
            stem = format!("{base}-{k}");
            k += 1;
        }
        stems.push(stem.clone());
        let n = pts.len();
        let t = Table::new()
            .col_str("series", vec![s.name.clone(); n])
            .col_str("run", vec![run.dir.display().to_string(); n])
            .col_u64("seed", vec![run.seed; n])
            .col_u64("epoch", vec![epoch as u64; n]);
        scatter_columns(t, &pts).write_csv(dir.join(format!("{stem}.csv")))?;
        let title = format!(
            "Figure 4: step-1 messages of {} ({}, epoch {epoch}); arrows: -mean gradient",
            s.name, run.name
        );
        scatter_figure(
            dir.join(format!("{stem}.png")),
            &title,
            &scatter_panels(&pts),
            3,
        )?;
        written.push((stem, title));
    }
    Ok(written)
}

/// The whole command: read and check every run, then write the figures directory.
pub fn figures(opts: &FiguresOptions) -> Result<FiguresSummary> {
    let (runs, series) = load_all(opts)?;
    check_out_apart(&opts.out, &runs)?;
    let staged = StagedDir::new(&opts.out, Output::Report("figures"), opts.force)?;
    let dir = staged.path().to_path_buf();
    let mut notes = run_notes(&runs);
    let mut figures: Vec<(String, String)> = Vec::new();

    let shares = rows::share_rows(&runs, &series);
    rows::share_table(&shares).write_csv(dir.join("fig5_nonzero_fraction.csv"))?;
    let title = "Figure 5: share of message gradients that reach the communication channel";
    line_figure_grid(
        dir.join("fig5_nonzero_fraction.png"),
        title,
        &rows::share_panels(&shares, &series),
        2,
    )?;
    figures.push(("fig5_nonzero_fraction".into(), title.into()));

    let mags = rows::magnitude_rows(&runs, &series);
    fig_table(&mags, true).write_csv(dir.join("fig6_mean_nonzero_gradient.csv"))?;
    let title = "Figure 6: mean magnitude of the non-zero message gradients (log axis)";
    line_figure(
        dir.join("fig6_mean_nonzero_gradient.png"),
        title,
        &rows::magnitude_panels(&mags, &series),
    )?;
    figures.push(("fig6_mean_nonzero_gradient".into(), title.into()));

    let window = rows::curve_window(&runs);
    let curves = rows::seed_curves(&runs, &series, window);
    crate::experiments::seed_curves::seed_curves_table(&curves)
        .write_csv(dir.join("learning_curves.csv"))?;
    let title = "Learning curves: every run's greedy test success, coloured by its final grade";
    line_figure_grid(
        dir.join("learning_curves.png"),
        title,
        &rows::curve_panels(&curves, window),
        2,
    )?;
    figures.push(("learning_curves".into(), title.into()));

    figures.extend(write_fig4(&dir, &runs, &series, &mut notes)?);

    let summary = FiguresSummary {
        out: opts.out.clone(),
        series: series
            .iter()
            .map(|s| SeriesInfo {
                name: s.name.clone(),
                runs: s.runs.iter().map(|&i| runs[i].dir.clone()).collect(),
                labelled: s.labelled,
            })
            .collect(),
        figures: figures.iter().map(|f| f.0.clone()).collect(),
        notes,
    };
    write_file(
        dir.join("index.md"),
        page::index_md(opts, &runs, &series, &summary, &figures, window).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}
