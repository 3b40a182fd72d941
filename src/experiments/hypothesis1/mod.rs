//! `dlg-analyze hypothesis1`: the paper's Hypothesis 1 (section 4.2.1, 5.1, Table 1), "the
//! sub-tasks are learnable". A sweep of RNN size x layers x seeds over the derived games a)
//! no-limit, b) memory and c) waiting; each cell is one independent `train` run with its own run
//! directory, run here (`--jobs`), or written out as shell commands (`--emit-jobs`) for a cluster
//! and merged afterwards (`dlg-analyze collect DIR`). Finished run directories are never redone.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use page::write_report;
pub use summary::{
    first_reaching, ours, paper_table1, summarise, CellStats, DamagedRun, Summary, Table1Row,
};

use super::runs::{differing_keys, one_line, shell_quote, toml_of};
use super::sweep::{self, Task};
use crate::analyses;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::report::atomic::check_apart;
use crate::report::{write_file, write_toml, Output};
use crate::run;

pub const ANALYSIS: &str = include_str!("../../../analyses/hypothesis1.toml");
/// The file in a runs directory that says which sweep its runs belong to.
pub const MANIFEST: &str = crate::report::atomic::RUNS_MANIFEST;
/// The name of this sweep in a manifest.
pub const SWEEP_NAME: &str = "hypothesis1";

/// `analyses/hypothesis1.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H1Config {
    pub seeds: usize,
    pub first_seed: u64,
    pub success_level: f64,
    /// Tests averaged for the success criterion (and the stop rule).
    pub success_window: usize,
    pub stop_patience: usize,
    pub hidden: Vec<usize>,
    pub layers: Vec<usize>,
    pub window: usize,
    pub games: Vec<GameSweep>,
    pub quick: H1Quick,
}

/// One game of the sweep: a named analysis, its epoch budget and extra overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GameSweep {
    pub analysis: String,
    pub epochs: usize,
    #[serde(default)]
    pub set: Vec<String>,
}

/// What `--quick` changes (every game).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H1Quick {
    pub seeds: usize,
    pub hidden: Vec<usize>,
    pub layers: Vec<usize>,
    pub stop_patience: usize,
    pub epochs: usize,
    #[serde(default)]
    pub set: Vec<String>,
}

/// `sweep.toml` in a runs directory: the resolved settings the runs were made with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub sweep: String,
    pub quick: bool,
    pub settings: H1Config,
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct H1Options {
    pub seeds: Option<usize>,
    pub quick: bool,
    /// The runs directory (one run directory per cell, plus `sweep.toml`).
    pub runs: PathBuf,
    /// The report directory.
    pub out: PathBuf,
    pub jobs: usize,
    /// Write the unfinished runs as commands to this file instead of running them.
    pub emit_jobs: Option<PathBuf>,
    pub force: bool,
    pub quiet: bool,
    /// Remove claims of dead processes of this machine and train their runs.
    pub clear_stale_claims: bool,
    /// Refuse runs whose estimated memory exceeds the memory available.
    pub memory_check: bool,
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Cell {
    pub game: String,
    pub hidden: usize,
    pub layers: usize,
    pub seed: u64,
}

impl Cell {
    /// The run directory's name inside the runs directory.
    pub fn dir_name(&self) -> String {
        format!(
            "{}-h{}-l{}-seed{}",
            self.game, self.hidden, self.layers, self.seed
        )
    }

    /// The configuration (game, size, layers) this run is a seed of.
    pub fn net(&self) -> (String, usize, usize) {
        (self.game.clone(), self.hidden, self.layers)
    }
}

impl H1Config {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hypothesis1.toml")
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: H1Config =
            toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick` and `--seeds`, then check.
    pub fn resolve(mut self, quick: bool, seeds: Option<usize>) -> Result<Self> {
        if quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            self.hidden = q.hidden.clone();
            self.layers = q.layers.clone();
            self.stop_patience = q.stop_patience;
            for g in &mut self.games {
                g.epochs = q.epochs;
                g.set.extend(q.set.iter().cloned());
            }
        }
        if let Some(s) = seeds {
            self.seeds = s;
        }
        self.validate()?;
        Ok(self)
    }

    /// Check every value, and that every cell's training config can be built.
    pub fn validate(&self) -> Result<()> {
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("seeds", "must be an integer in 1..=1000"));
        }
        if !(self.success_level > 0.0 && self.success_level <= 1.0) {
            return Err(Error::config("success_level", "must be in (0, 1]"));
        }
        if self.success_window == 0 || self.success_window > 1000 {
            return Err(Error::config(
                "success_window",
                "must be an integer in 1..=1000",
            ));
        }
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        for (field, v) in [("hidden", &self.hidden), ("layers", &self.layers)] {
            let distinct: BTreeSet<_> = v.iter().collect();
            if v.is_empty() || distinct.len() != v.len() {
                return Err(Error::config(
                    field,
                    "must be a non-empty list without repeats",
                ));
            }
        }
        let names: BTreeSet<&str> = self.games.iter().map(|g| g.analysis.as_str()).collect();
        if self.games.is_empty() || names.len() != self.games.len() {
            return Err(Error::config(
                "games",
                "must list at least one analysis, each once",
            ));
        }
        for g in &self.games {
            if g.epochs == 0 {
                return Err(Error::config(
                    format!("games.{}.epochs", g.analysis),
                    "must be at least 1",
                ));
            }
        }
        // The corner cells catch a bad analysis name, override or size before any work.
        for g in &self.games {
            for &h in [self.hidden.iter().min(), self.hidden.iter().max()]
                .iter()
                .flatten()
            {
                for &l in &self.layers {
                    self.cell_config(&Cell {
                        game: g.analysis.clone(),
                        hidden: *h,
                        layers: l,
                        seed: self.first_seed,
                    })?;
                }
            }
        }
        Ok(())
    }

    pub fn seeds(&self) -> Vec<u64> {
        (0..self.seeds as u64)
            .map(|i| self.first_seed.wrapping_add(i))
            .collect()
    }

    /// Every run: games in order, then layers, RNN size and seed.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for g in &self.games {
            for &l in &self.layers {
                for &h in &self.hidden {
                    for s in self.seeds() {
                        out.push(Cell {
                            game: g.analysis.clone(),
                            hidden: h,
                            layers: l,
                            seed: s,
                        });
                    }
                }
            }
        }
        out
    }

    pub fn game(&self, analysis: &str) -> Option<&GameSweep> {
        self.games.iter().find(|g| g.analysis == analysis)
    }

    /// The `--set` overrides of a cell, in the order `train` applies them.
    pub fn cell_sets(&self, cell: &Cell) -> Vec<String> {
        let mut sets = vec![
            format!("model.hidden={}", cell.hidden),
            format!("model.layers={}", cell.layers),
            format!("train.stop_at_success={}", self.success_level),
            format!("train.stop_window={}", self.success_window),
            format!("train.stop_patience={}", self.stop_patience),
            // No gradient probes: the sweep only needs the test curve.
            "probe.checkpoints=[]".to_string(),
        ];
        if let Some(g) = self.game(&cell.game) {
            sets.extend(g.set.iter().cloned());
        }
        sets
    }

    fn epochs_of(&self, cell: &Cell) -> usize {
        self.game(&cell.game).map_or(0, |g| g.epochs)
    }

    /// The training config of a cell, built exactly as `dlg-analyze train` builds it from the
    /// cell's command line (analysis, then --seed, --epochs, --set).
    pub fn cell_config(&self, cell: &Cell) -> Result<Config> {
        let (_, mut cfg) = analyses::load(&cell.game)?;
        cfg.seed = cell.seed;
        let e = self.epochs_of(cell);
        cfg.epochs = e;
        cfg.probe.checkpoints.retain(|&c| c <= e);
        let cfg = cfg.with_overrides(&self.cell_sets(cell))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The arguments of the cell's `dlg-analyze` command (without the program name).
    pub fn train_args(&self, cell: &Cell, runs: &Path) -> Vec<String> {
        let mut args = vec![
            "train".to_string(),
            cell.game.clone(),
            "--seed".into(),
            cell.seed.to_string(),
            "--epochs".into(),
            self.epochs_of(cell).to_string(),
        ];
        for s in self.cell_sets(cell) {
            args.push("--set".into());
            args.push(s);
        }
        args.push("--quiet".into());
        args.push("--out".into());
        args.push(runs.join(cell.dir_name()).display().to_string());
        args
    }

    /// The cell's command as one shell line.
    pub fn command_line(&self, cell: &Cell, runs: &Path) -> String {
        let mut line = String::from("dlg-analyze");
        for a in self.train_args(cell, runs) {
            line.push(' ');
            line.push_str(&shell_quote(&a));
        }
        line
    }
}

/// What is in a runs directory for one cell.
#[derive(Debug)]
pub enum RunState {
    Missing,
    /// A run directory that is incomplete or unreadable: why (path, file, line).
    Damaged(String),
    Done(Box<RunRecord>),
}

/// A finished run as read back from its run directory (what the report needs).
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub cell: Cell,
    pub config: Config,
    /// (epoch, greedy test success) of every test.
    pub tests: Vec<(usize, f64)>,
    pub epochs_run: usize,
    pub wall_seconds: f64,
    pub epochs_per_second: f64,
}

/// Read the run directory of `cell` and check that it was made with `expected`. A directory
/// exists only once complete (runs are staged and moved into place), so one that is not
/// (damaged afterwards, cut by a full disk or a copy) is [`RunState::Damaged`] with the reason;
/// a complete one with a different config is an error naming the differing fields.
pub fn read_run(dir: &Path, cell: &Cell, expected: &Config) -> Result<RunState> {
    if !dir.exists() {
        return Ok(RunState::Missing);
    }
    let cfg_path = dir.join("config.toml");
    let config = match std::fs::read_to_string(&cfg_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", cfg_path.display()))
        .and_then(|t| {
            Config::from_toml(&t, &cfg_path.display().to_string()).map_err(|e| e.to_string())
        }) {
        Ok(c) => c,
        Err(reason) => return Ok(RunState::Damaged(reason)),
    };
    if &config != expected {
        let diff = differing_keys(
            &toml_of(&config),
            &toml_of(expected),
            "the sweep's cell has {}",
        );
        return Err(Error::Other(format!(
            "`{}` was made with another config than this sweep's cell {}: {}; delete it, or use another runs directory",
            dir.display(),
            cell.dir_name(),
            diff.join("; ")
        )));
    }
    let files = match run::read_run_dir(dir) {
        Ok(f) => f,
        Err(reason) => return Ok(RunState::Damaged(reason)),
    };
    let epochs = files.column("epoch").unwrap_or_default();
    let tests_col = match files.column("test_success") {
        Some(c) => c,
        None => {
            return Ok(RunState::Damaged(format!(
                "`{}` line 1: the header has no `test_success` column",
                dir.join("epochs.csv").display()
            )))
        }
    };
    let tests = epochs
        .iter()
        .zip(&tests_col)
        .filter_map(|(e, t)| match (e, t) {
            (Some(e), Some(t)) => Some((*e as usize, *t)),
            _ => None,
        })
        .collect();
    Ok(RunState::Done(Box::new(RunRecord {
        cell: cell.clone(),
        config,
        tests,
        epochs_run: files.rows.len(),
        wall_seconds: files.info["wall_seconds"].as_f64().unwrap_or(f64::NAN),
        epochs_per_second: files.info["epochs_per_second"].as_f64().unwrap_or(f64::NAN),
    })))
}

/// The runs directory's manifest.
pub fn read_manifest(runs: &Path) -> Result<Manifest> {
    let path = runs.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::Other(format!(
                "`{}` has no {MANIFEST}: it is not a sweep's runs directory (make one with `dlg-analyze hypothesis1 --emit-jobs FILE --runs {}`)",
                runs.display(),
                runs.display()
            ))
        } else {
            Error::io(&path, e)
        }
    })?;
    let m: Manifest =
        toml::from_str(&text).map_err(|e| Error::Other(format!("{}: {e}", path.display())))?;
    if m.sweep != SWEEP_NAME {
        return Err(Error::config(
            format!("{}: sweep", path.display()),
            format!("must be `{SWEEP_NAME}`, not `{}`", m.sweep),
        ));
    }
    m.settings.validate()?;
    Ok(m)
}

/// Every cell of the sweep with what its run directory holds; fails on a run directory made
/// with another config.
pub fn scan(cfg: &H1Config, runs: &Path) -> Result<Vec<(Cell, RunState)>> {
    cfg.cells()
        .into_iter()
        .map(|c| {
            let expected = cfg.cell_config(&c)?;
            let state = read_run(&runs.join(c.dir_name()), &c, &expected)?;
            Ok((c, state))
        })
        .collect()
}

/// Directories in `runs` that are no cell of the sweep (staging directories aside).
pub fn strays(cfg: &H1Config, runs: &Path) -> Vec<String> {
    let names: BTreeSet<String> = cfg.cells().iter().map(Cell::dir_name).collect();
    let mut out: Vec<String> = std::fs::read_dir(runs)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.') && !names.contains(n))
        .collect();
    out.sort();
    out
}

/// Write `sweep.toml` into the runs directory (creating it), or check that the one there was
/// written with the same settings: a runs directory never changes its sweep, since its runs
/// and `collect` go by it. A mismatch is refused with the differing keys.
pub fn write_manifest(runs: &Path, m: &Manifest) -> Result<()> {
    let path = runs.join(MANIFEST);
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let have: toml::Table = toml::from_str(&text).map_err(|e| {
                Error::refused(
                    &path,
                    format!("is not valid TOML: {}", one_line(&e.to_string())),
                )
            })?;
            let diff = differing_keys(&have, &toml_of(m), "these flags give {}");
            if diff.is_empty() {
                return Ok(());
            }
            Err(Error::refused(
                &path,
                format!(
                    "this runs directory holds a sweep with other settings: {}; use the flags it was made with (e.g. --quick, --seeds), or another --runs directory",
                    diff.join("; ")
                ),
            ))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(runs).map_err(|e| Error::io(runs, e))?;
            write_toml(&path, m)
        }
        Err(e) => Err(Error::io(&path, e)),
    }
}

/// What `hypothesis1` did.
pub enum H1Outcome {
    /// `--emit-jobs`: commands written for the unfinished runs.
    Emitted {
        file: PathBuf,
        written: usize,
        finished: usize,
    },
    /// Runs done here, report written.
    Report(Box<Summary>),
}

/// The whole command: resolve, check or write the manifest, then emit the unfinished runs as
/// commands or train them here (each written to its run directory as soon as it ends) and
/// collect. Everything that could refuse the command is checked before any training.
pub fn run_hypothesis1(opts: &H1Options) -> Result<H1Outcome> {
    let cfg = H1Config::load_default()?.resolve(opts.quick, opts.seeds)?;
    let manifest = Manifest {
        sweep: SWEEP_NAME.into(),
        quick: opts.quick,
        settings: cfg.clone(),
    };
    if opts.emit_jobs.is_none() {
        check_apart(&opts.out, &opts.runs)?;
        check_writable(&opts.out, opts.force)?;
        if opts.memory_check {
            let unfinished: Vec<Cell> = cfg
                .cells()
                .into_iter()
                .filter(|c| !opts.runs.join(c.dir_name()).exists())
                .collect();
            check_sweep_memory(&cfg, &unfinished, opts.jobs, &opts.runs)?;
        }
    }
    write_manifest(&opts.runs, &manifest)?;
    let cells = scan(&cfg, &opts.runs)?;
    let todo: Vec<Cell> = cells
        .iter()
        .filter(|(_, s)| matches!(s, RunState::Missing))
        .map(|(c, _)| c.clone())
        .collect();
    let finished = cells
        .iter()
        .filter(|(_, s)| matches!(s, RunState::Done(_)))
        .count();
    if let Some(file) = &opts.emit_jobs {
        let mut text = String::new();
        for c in &todo {
            writeln!(text, "{}", cfg.command_line(c, &opts.runs)).expect("string");
        }
        if let Some(p) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
        }
        write_file(file, text.as_bytes())?;
        return Ok(H1Outcome::Emitted {
            file: file.clone(),
            written: todo.len(),
            finished,
        });
    }
    train_cells(&cfg, &todo, &opts.runs, opts)?;
    collect(&opts.runs, &opts.out, opts.force).map(|s| H1Outcome::Report(Box::new(s)))
}

/// Train `cells` in parallel, each written to its run directory when it ends (so an interrupted
/// sweep keeps every finished run). Biggest networks first, so that the small ones fill the gaps.
///
/// Several processes may share one runs directory (a cluster, two terminals): a run is claimed
/// (see [`run::try_claim`]) before it trains, and a run finished or claimed by another process
/// is skipped; this process then waits until the runs claimed by others are finished, so that
/// its report is complete. Claims of dead processes of this machine are reported and skipped
/// (their runs stay missing) unless `opts.clear_stale_claims`.
pub fn train_cells(cfg: &H1Config, cells: &[Cell], runs: &Path, opts: &H1Options) -> Result<()> {
    let mut pending = cells.to_vec();
    pending.sort_by_key(|c| {
        (
            std::cmp::Reverse(c.hidden * c.hidden * c.layers * cfg.epochs_of(c)),
            c.clone(),
        )
    });
    let mut waiting_for = BTreeSet::new();
    loop {
        pending.retain(|c| !runs.join(c.dir_name()).exists());
        let mut mine = Vec::new();
        let mut held = Vec::new();
        for c in pending {
            let dir = runs.join(c.dir_name());
            match run::try_claim(&dir)? {
                run::ClaimOutcome::Claimed(claim) => {
                    // Finished by another process between the check above and the claim.
                    if !dir.exists() {
                        mine.push((c, claim));
                    }
                }
                run::ClaimOutcome::Held(info, _) => held.push((c, info)),
                run::ClaimOutcome::Stale(info, path) if opts.clear_stale_claims => {
                    eprintln!(
                        "note: removed the stale claim `{}` of {info}, which no longer runs",
                        path.display()
                    );
                    std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
                    match run::try_claim(&dir)? {
                        run::ClaimOutcome::Claimed(claim) => mine.push((c, claim)),
                        run::ClaimOutcome::Held(info, _) | run::ClaimOutcome::Stale(info, _) => {
                            held.push((c, info))
                        }
                    }
                }
                run::ClaimOutcome::Stale(info, path) => eprintln!(
                    "warning: skipping {}: its claim `{}` is stale ({info}, which no longer runs); pass --clear-stale-claims to train it",
                    c.dir_name(),
                    path.display()
                ),
            }
        }
        if !mine.is_empty() {
            train_claimed(cfg, mine, runs, opts)?;
        } else if held.is_empty() {
            return Ok(());
        } else {
            let new: Vec<String> = held
                .iter()
                .filter(|(c, _)| waiting_for.insert(c.dir_name()))
                .map(|(c, info)| format!("{} ({info})", c.dir_name()))
                .collect();
            if !new.is_empty() && !opts.quiet {
                eprintln!(
                    "waiting for runs claimed by other processes: {}",
                    new.join(", ")
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(500));
            crate::interrupt::check()?;
        }
        pending = held.into_iter().map(|(c, _)| c).collect();
    }
}

/// Refuse a sweep whose largest run, times the parallel workers, would not fit in memory.
fn check_sweep_memory(cfg: &H1Config, cells: &[Cell], jobs: usize, runs: &Path) -> Result<()> {
    let workers = sweep::workers(jobs).min(cells.len());
    let configs = cells
        .iter()
        .map(|c| cfg.cell_config(c))
        .collect::<Result<Vec<_>>>()?;
    match configs.into_iter().max_by_key(run::memory_estimate) {
        Some(biggest) => run::check_memory(&biggest, workers, runs, "--no-memory-check"),
        None => Ok(()),
    }
}

/// Train the claimed cells on `opts.jobs` workers; each claim is released when its run is
/// written (or has failed).
fn train_claimed(
    cfg: &H1Config,
    mine: Vec<(Cell, run::Claim)>,
    runs: &Path,
    opts: &H1Options,
) -> Result<()> {
    let mut tasks = Vec::new();
    for (c, claim) in mine {
        let conf = cfg.cell_config(&c)?;
        let dir = runs.join(c.dir_name());
        let game = c.game.clone();
        tasks.push(Task {
            label: format!("{} h{} l{} s{}", c.game, c.hidden, c.layers, c.seed),
            epochs: conf.epochs,
            work: Box::new(move |tick: sweep::Tick<'_>| {
                let r = run::train(&conf, &mut |row| tick(row.test_success))?;
                run::write_run(&dir, &game, &r, false)?;
                drop(claim);
                Ok(())
            }),
        });
    }
    sweep::run_tasks(tasks, sweep::workers(opts.jobs), opts.quiet)?;
    Ok(())
}

/// `dlg-analyze collect DIR`: build the report from the finished run directories in `runs`
/// (cells without one are reported as missing, damaged ones as damaged; neither is counted).
pub fn collect(runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let m = read_manifest(runs)?;
    check_apart(out, runs)?;
    check_writable(out, force)?;
    let cells = scan(&m.settings, runs)?;
    let strays = strays(&m.settings, runs);
    let mut done = Vec::new();
    let mut missing = Vec::new();
    let mut damaged = Vec::new();
    for (c, s) in cells {
        match s {
            RunState::Done(r) => done.push(*r),
            RunState::Missing => missing.push(c),
            RunState::Damaged(reason) => damaged.push((c, reason)),
        }
    }
    let found = RunsFound {
        done: &done,
        missing: &missing,
        damaged: &damaged,
        strays: &strays,
    };
    write_report(&m, runs, &found, out, force)
}

/// What a runs directory holds, for the report.
pub struct RunsFound<'a> {
    pub done: &'a [RunRecord],
    pub missing: &'a [Cell],
    /// Cells whose run directory is damaged, with the reason.
    pub damaged: &'a [(Cell, String)],
    pub strays: &'a [String],
}

/// The default runs directory.
pub fn default_runs(quick: bool) -> PathBuf {
    PathBuf::from(if quick {
        "reports/hypothesis1-quick-runs"
    } else {
        "reports/hypothesis1-runs"
    })
}

/// Fail before hours of training if the report could not be written.
pub fn check_writable(out: &Path, force: bool) -> Result<()> {
    crate::report::atomic::check_writable(out, Output::Report(SWEEP_NAME), force)
}
