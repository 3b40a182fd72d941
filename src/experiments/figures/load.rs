//! Reading the run directories given to `figures`: a flat run (`dlg-analyze train`, or a run
//! directory of a report), checked whole by [`run::read_run_dir`], or a hierarchical run of the
//! `hierarchy` report. A damaged or foreign directory is an error naming it and the damaged
//! file, so it is never averaged in.

use std::path::{Path, PathBuf};

use crate::config::{Config, HierarchyConfig};
use crate::error::{Error, Result};
use crate::probe::TrialRecord;
use crate::report::atomic::MARKER;
use crate::run;

/// What made a run directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunKind {
    /// Flat DIAL (or recurrent DQN): `config.toml` is a [`Config`].
    Flat,
    /// Hierarchical DIAL: `config.toml` is a [`HierarchyConfig`]; its checkpoints probe the
    /// meta-controller's channel, and it has no per-trial records.
    Hierarchical,
}

/// One row of `checkpoints.csv`: the pooled statistics over every delivered message element
/// of a checkpoint probe.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub epoch: usize,
    pub count: u64,
    pub nonzero_frac: Option<f64>,
    pub above_eps_frac: Option<f64>,
    pub mean_abs_nonzero: Option<f64>,
}

/// A run directory as read for the figures.
#[derive(Debug, Clone)]
pub struct LoadedRun {
    /// The path as given on the command line.
    pub dir: PathBuf,
    /// Its last component.
    pub name: String,
    pub kind: RunKind,
    /// `game-rnn` (flat) or `hierarchy` (hierarchical), for series without a label.
    pub config_name: String,
    pub seed: u64,
    /// `probe.nonzero_eps`: the threshold of "above the threshold".
    pub nonzero_eps: f64,
    /// (epoch, greedy test success) of every test.
    pub tests: Vec<(usize, f64)>,
    /// `checkpoints.csv` (None where the run has none).
    pub checkpoints: Option<Vec<Checkpoint>>,
    /// `probe_trials.csv` (None where the run has none).
    pub records: Option<Vec<TrialRecord>>,
    /// Where and why the run diverged (such a run is never drawn).
    pub diverged: Option<crate::learn::stop::Divergence>,
    /// The grade of its final evaluation (`final.json`) against its game's exact floor
    /// (None: no final evaluation, or a game without a floor).
    pub grade: Option<crate::probe::listening::Grade>,
}

impl LoadedRun {
    /// The epochs of its checkpoint probes, from both probe files, ascending.
    pub fn checkpoint_epochs(&self) -> Vec<usize> {
        let mut e: Vec<usize> = self
            .checkpoints
            .iter()
            .flatten()
            .map(|c| c.epoch)
            .chain(self.records.iter().flatten().map(|r| r.epoch))
            .collect();
        e.sort_unstable();
        e.dedup();
        e
    }
}

fn damaged(dir: &Path, reason: String) -> Error {
    Error::refused(
        dir,
        format!("damaged run directory, left out of the figures: {reason}"),
    )
}

/// Read the run directory `dir`, or fail naming what makes it no run or a damaged one.
/// The grade of a flat run's `final.json` (None without one or without a floor for its game).
fn grade_of(dir: &Path, cfg: &Config) -> Result<Option<crate::probe::listening::Grade>> {
    let path = dir.join("final.json");
    let Some(floor) = crate::game::floor::floors(cfg.game, cfg.nsteps()) else {
        return Ok(None);
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(&path, e)),
    };
    let f: run::FinalInfo = serde_json::from_str(&text).map_err(|e| {
        damaged(
            dir,
            format!("`{}`: not a final evaluation: {e}", path.display()),
        )
    })?;
    Ok(Some(f.grade(floor.no_comm)))
}

pub fn load_run(dir: &Path) -> Result<LoadedRun> {
    if !dir.is_dir() {
        return Err(Error::config(
            "RUN_DIR",
            format!(
                "`{}` does not exist or is no directory; must be a run directory made by `dlg-analyze train`",
                dir.display()
            ),
        ));
    }
    if let Some(kind) = marker_kind(dir) {
        if kind != "run" {
            return Err(Error::refused(
                dir,
                format!(
                    "is {kind}, not a run directory (its {MARKER} says so); {}",
                    pass_hint(dir)
                ),
            ));
        }
    }
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| {
        Error::refused(
            dir,
            format!(
                "is not a run directory: `{}` cannot be read ({e}); {}",
                cfg_path.display(),
                pass_hint(dir)
            ),
        )
    })?;
    let origin = cfg_path.display().to_string();
    let name = dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut run = match Config::from_toml(&text, &origin) {
        Ok(cfg) => {
            let files = run::read_run_dir(dir).map_err(|r| damaged(dir, r))?;
            LoadedRun {
                dir: dir.to_path_buf(),
                name,
                kind: RunKind::Flat,
                config_name: format!(
                    "{}-{}",
                    cfg.game.name(),
                    format!("{:?}", cfg.model.rnn).to_lowercase()
                ),
                seed: cfg.seed,
                nonzero_eps: cfg.probe.nonzero_eps,
                tests: tests_of(&files.columns, &files.rows),
                checkpoints: None,
                records: None,
                diverged: None,
                grade: grade_of(dir, &cfg)?,
            }
        }
        Err(flat_err) => match HierarchyConfig::from_toml(&text, &origin) {
            Ok(cfg) => {
                let csv = dir.join("epochs.csv");
                let (columns, rows) = run::read_epochs_csv(&csv, &["epoch", "train_success"])
                    .map_err(|r| damaged(dir, r))?;
                LoadedRun {
                    dir: dir.to_path_buf(),
                    name,
                    kind: RunKind::Hierarchical,
                    config_name: "hierarchy".into(),
                    seed: cfg.seed,
                    nonzero_eps: cfg.probe.nonzero_eps,
                    tests: tests_of(&columns, &rows),
                    checkpoints: None,
                    records: None,
                    diverged: None,
                    grade: None,
                }
            }
            Err(_) => {
                return Err(Error::refused(
                    dir,
                    format!("is not a run directory: its config.toml is no run's configuration ({flat_err})"),
                ))
            }
        },
    };
    run.diverged = run::divergence_of(dir).map_err(|r| damaged(dir, r))?;
    let ck = dir.join("checkpoints.csv");
    if ck.exists() {
        run.checkpoints = Some(read_checkpoints(&ck).map_err(|r| damaged(dir, r))?);
    }
    let pt = dir.join("probe_trials.csv");
    if run.kind == RunKind::Flat && pt.exists() {
        run.records = Some(run::read_probe_trials(&pt).map_err(|r| damaged(dir, r))?);
    }
    Ok(run)
}

/// What to pass instead of `dir`: the run directories it holds (directly or under `runs/`,
/// as in a report), or those made by `dlg-analyze train`.
fn pass_hint(dir: &Path) -> String {
    let holds_runs = |d: &Path| {
        std::fs::read_dir(d).ok().is_some_and(|mut it| {
            it.any(|e| e.is_ok_and(|e| e.path().join("epochs.csv").is_file()))
        })
    };
    for d in [dir.to_path_buf(), dir.join("runs")] {
        if holds_runs(&d) {
            return format!(
                "it holds run directories: pass them, e.g. `{}`",
                d.join("*").display()
            );
        }
    }
    "pass the run directories made by `dlg-analyze train`".into()
}

/// The `kind` of a directory's marker, phrased: "a `hypothesis4` report", "run".
fn marker_kind(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join(MARKER)).ok()?;
    let m: crate::report::atomic::Marker = serde_json::from_str(&text).ok()?;
    Some(if m.kind == "run" {
        "run".into()
    } else {
        format!("a `{}` {}", m.command, m.kind)
    })
}

/// (epoch, test success) of the rows that hold a test.
fn tests_of(columns: &[String], rows: &[Vec<Option<f64>>]) -> Vec<(usize, f64)> {
    let at = |name: &str| columns.iter().position(|c| c == name);
    let (Some(e), Some(t)) = (at("epoch"), at("test_success")) else {
        return Vec::new();
    };
    rows.iter()
        .filter_map(|r| Some((r[e]? as usize, r[t]?)))
        .collect()
}

/// `checkpoints.csv` of [`run::checkpoint_stats_table`].
pub fn read_checkpoints(path: &Path) -> std::result::Result<Vec<Checkpoint>, String> {
    let names = [
        "epoch",
        "grad_count",
        "grad_nonzero_frac",
        "grad_above_eps_frac",
        "grad_mean_abs_nonzero",
    ];
    let c = run::read_columns(path, &names, &names[..2])?;
    Ok((0..c[0].len())
        .map(|i| Checkpoint {
            epoch: c[0][i].unwrap_or_default() as usize,
            count: c[1][i].unwrap_or_default() as u64,
            nonzero_frac: c[2][i],
            above_eps_frac: c[3][i],
            mean_abs_nonzero: c[4][i],
        })
        .collect())
}
