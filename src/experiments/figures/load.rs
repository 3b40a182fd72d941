//! Reading the run directories given to `figures`: a flat run (`dlg-analyze train`, or a run
//! directory of a report), checked whole by [`run::read_run_dir`], or a hierarchical run of the
//! `hierarchy` report. A damaged or foreign directory is an error naming it and the damaged
//! file, so it is never averaged in.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::config::{Config, HierarchyConfig};
use crate::error::{Error, Result};
use crate::probe::TrialRecord;
use crate::report::atomic::MARKER;
use crate::report::{column_f64, read_csv};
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

/// The columns of `probe_trials.csv`, in the order of [`run::probe_table`].
const PROBE_COLUMNS: [&str; 12] = [
    "epoch",
    "trial",
    "sender",
    "receiver",
    "send_step",
    "bit",
    "logit",
    "message",
    "gradient",
    "sender_lever",
    "receiver_lever",
    "case",
];

fn damaged(dir: &Path, reason: String) -> Error {
    Error::refused(
        dir,
        format!("damaged run directory, left out of the figures: {reason}"),
    )
}

/// Read the run directory `dir`, or fail naming what makes it no run or a damaged one.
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
    let ck = dir.join("checkpoints.csv");
    if ck.exists() {
        run.checkpoints = Some(read_checkpoints(&ck).map_err(|r| damaged(dir, r))?);
    }
    let pt = dir.join("probe_trials.csv");
    if run.kind == RunKind::Flat && pt.exists() {
        run.records = Some(read_probe_trials(&pt).map_err(|r| damaged(dir, r))?);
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

/// Whether the file ends with a newline: a CSV cut inside its last row does not.
fn ends_with_newline(path: &Path) -> std::result::Result<bool, String> {
    let mut f =
        std::fs::File::open(path).map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?;
    let len = f
        .metadata()
        .map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?
        .len();
    if len == 0 {
        return Ok(false);
    }
    let mut last = [0u8];
    f.seek(SeekFrom::End(-1))
        .and_then(|_| f.read_exact(&mut last))
        .map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?;
    Ok(last[0] == b'\n')
}

/// The columns `names` of a CSV file as floats, each checked: present, and (for `required`)
/// a number in every row. Errors name the file and, for a missing value, its line.
fn read_columns(
    path: &Path,
    names: &[&str],
    required: &[&str],
) -> std::result::Result<Vec<Vec<Option<f64>>>, String> {
    let name = path.display();
    if !ends_with_newline(path)? {
        return Err(format!("`{name}`: the file ends inside a row (cut short)"));
    }
    let df = read_csv(path).map_err(|e| format!("`{name}`: {e}"))?;
    names
        .iter()
        .map(|c| {
            if df.column(c).is_err() {
                return Err(format!("`{name}` line 1: the header has no `{c}` column"));
            }
            let v = column_f64(&df, c).map_err(|e| format!("`{name}`: {e}"))?;
            if required.contains(c) {
                if let Some(i) = v.iter().position(Option::is_none) {
                    return Err(format!("`{name}` line {}: `{c}` is empty", i + 2));
                }
            }
            Ok(v)
        })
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
    let c = read_columns(path, &names, &names[..2])?;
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

/// `probe_trials.csv` of [`run::probe_table`] back into records.
pub fn read_probe_trials(path: &Path) -> std::result::Result<Vec<TrialRecord>, String> {
    let c = read_columns(path, &PROBE_COLUMNS, &PROBE_COLUMNS)?;
    let v = |j: usize, i: usize| c[j][i].unwrap_or_default();
    Ok((0..c[0].len())
        .map(|i| TrialRecord {
            epoch: v(0, i) as usize,
            trial: v(1, i) as usize,
            sender: v(2, i) as usize,
            receiver: v(3, i) as usize,
            send_step: v(4, i) as usize,
            bit: v(5, i) as usize,
            logit: v(6, i) as f32,
            message: v(7, i) as f32,
            gradient: v(8, i) as f32,
            sender_lever: v(9, i) as u32,
            receiver_lever: v(10, i) as u32,
            case: v(11, i) as u8,
        })
        .collect())
}
