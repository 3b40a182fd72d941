//! A report as a plan of runs. Every run a report needs is named and configured up front; the
//! runs are trained into a runs directory (finished ones are never trained again), or written
//! out as one `dlg-analyze train` command per unfinished run for a cluster; the report is then
//! built from the run directories alone, whichever way they were made, so that
//! `dlg-analyze report NAME --runs DIR` gives the same tables as the command that trained.
//!
//! A runs directory holds `sweep.toml` (which report, with which settings: it never changes
//! its plan), one run directory per planned run, and `plan/NAME.toml`, the config of each run
//! whose command was emitted. A run whose config needs another run's result is emitted in a
//! later wave (its own jobs file) as `dlg-analyze train --planned RUNS NAME`, which completes
//! the config from the finished run when it starts.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::{Config, HierarchyConfig};
use crate::error::{Error, Result};
use crate::learn::hierarchy::HierarchyRun;
use crate::learn::stop::Divergence;
use crate::progress::Progress;
use crate::report::atomic::{write_file, write_toml, Output, RUNS_MANIFEST};
use crate::run::{self, RunResult};

mod train;

pub use train::{check_train_into, ensure_runs, InRuns};

/// Where the emitted commands' configs go, inside the runs directory.
pub const PLAN_DIR: &str = "plan";

/// One run of a report's plan.
pub struct PlannedRun {
    /// The run directory's name inside the runs directory (also the run's analysis name).
    pub name: String,
    /// The progress bar's label.
    pub label: String,
    pub config: RunConfig,
    /// Another run of the plan whose result completes this run's (flat) config.
    pub needs: Option<Need>,
}

/// What a run trains: flat DIAL/RIAL (`run::train`) or hierarchical DIAL
/// (`learn::hierarchy::train`). Both are trained by `dlg-analyze train`.
#[derive(Debug, Clone, PartialEq)]
pub enum RunConfig {
    Flat(Config),
    Hierarchy(HierarchyConfig),
}

/// A finished run of either kind, read back from its run directory.
pub enum RunOutput {
    Flat(Box<RunResult>),
    Hierarchy(Box<HierarchyRun>),
}

impl RunConfig {
    pub fn epochs(&self) -> usize {
        match self {
            Self::Flat(c) => c.epochs,
            Self::Hierarchy(c) => c.epochs,
        }
    }

    pub fn seed(&self) -> u64 {
        match self {
            Self::Flat(c) => c.seed,
            Self::Hierarchy(c) => c.seed,
        }
    }

    /// A config file's text as a run config of either kind (`origin` names it in errors).
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        if run::is_hierarchy_toml(text) {
            HierarchyConfig::from_toml(text, origin).map(Self::Hierarchy)
        } else {
            Config::from_toml(text, origin).map(Self::Flat)
        }
    }

    fn to_toml(&self) -> String {
        match self {
            Self::Flat(c) => c.to_toml(),
            Self::Hierarchy(c) => c.to_toml(),
        }
    }

    fn table(&self) -> toml::Table {
        match self {
            Self::Flat(c) => toml_of(c),
            Self::Hierarchy(c) => toml_of(c),
        }
    }
}

impl RunOutput {
    /// The flat run (the plans of flat reports hold only flat runs).
    pub fn into_flat(self) -> RunResult {
        match self {
            Self::Flat(r) => *r,
            Self::Hierarchy(r) => panic!("run of seed {} is hierarchical", r.config.seed),
        }
    }

    fn config(&self) -> RunConfig {
        match self {
            Self::Flat(r) => RunConfig::Flat(r.config.clone()),
            Self::Hierarchy(r) => RunConfig::Hierarchy(r.config.clone()),
        }
    }

    /// Where and why the run diverged (None: it finished).
    pub fn diverged(&self) -> Option<&Divergence> {
        match self {
            Self::Flat(r) => r.diverged.as_ref(),
            Self::Hierarchy(r) => r.diverged.as_ref(),
        }
    }

    /// "finished", or "diverged at epoch N: ...".
    pub fn outcome(&self) -> String {
        self.diverged()
            .map_or_else(|| "finished".to_string(), ToString::to_string)
    }
}

/// A run's config depends on another run's result (e.g. an extra checkpoint at the epoch that
/// run first reached a level): the run starts once that one is finished.
pub struct Need {
    pub run: String,
    pub complete: fn(&mut Config, &RunResult),
}

/// Every run of a report, and the settings they were derived from (written to `sweep.toml`,
/// from which `dlg-analyze report` rebuilds the plan).
pub struct Plan {
    pub report: &'static str,
    pub quick: bool,
    pub settings: toml::Table,
    pub runs: Vec<PlannedRun>,
}

/// `sweep.toml`: what a runs directory is for.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The report command the runs belong to.
    pub sweep: String,
    pub quick: bool,
    pub settings: toml::Table,
}

/// How runs are trained here.
#[derive(Debug, Clone)]
pub struct RunsOptions {
    pub runs: PathBuf,
    /// Parallel runs; 0 = one per core.
    pub jobs: usize,
    pub progress: Progress,
    /// `--tensorboard DIR`: every run's event file in `DIR/<run>/`.
    pub tensorboard: Option<PathBuf>,
    pub memory_check: bool,
    pub clear_stale_claims: bool,
}

/// What `--emit-jobs` wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Emitted {
    /// The first wave's jobs file (`--emit-jobs FILE`) and its number of commands: the
    /// unfinished runs whose config is known.
    pub file: PathBuf,
    pub written: usize,
    pub finished: usize,
    /// The later waves, in order (wave 2, 3, ...; one per step of the plan's longest chain of
    /// needs, empty once nothing waits): the runs that need the results of earlier waves.
    pub later: Vec<Wave>,
}

/// One later wave of `--emit-jobs`: its jobs file and the runs it holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Wave {
    pub file: PathBuf,
    pub runs: Vec<String>,
}

/// The jobs file of wave `k` (1 = `file` itself): `jobs.txt` -> `jobs.wave2.txt` beside it.
pub fn wave_file(file: &Path, k: usize) -> PathBuf {
    if k <= 1 {
        return file.to_path_buf();
    }
    let stem = file
        .file_stem()
        .map_or_else(|| "jobs".into(), |s| s.to_string_lossy().into_owned());
    let ext = file
        .extension()
        .map_or_else(|| "txt".into(), |e| e.to_string_lossy().into_owned());
    file.with_file_name(format!("{stem}.wave{k}.{ext}"))
}

impl Plan {
    pub fn manifest(&self) -> Manifest {
        Manifest {
            sweep: self.report.to_string(),
            quick: self.quick,
            settings: self.settings.clone(),
        }
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.runs.iter().position(|r| r.name == name)
    }

    /// The run's full config, given the finished runs (None while its need is unmet).
    fn config_of(&self, i: usize, done: &BTreeMap<String, RunOutput>) -> Option<RunConfig> {
        let r = &self.runs[i];
        let mut cfg = r.config.clone();
        if let Some(need) = &r.needs {
            match (&mut cfg, done.get(&need.run)?) {
                (RunConfig::Flat(c), RunOutput::Flat(dep)) => (need.complete)(c, dep),
                _ => return None,
            }
        }
        Some(cfg)
    }

    /// Check the plan itself: unique names, needs that name another run of the plan, no
    /// circle of needs.
    fn validate(&self) -> Result<()> {
        let mut seen = BTreeSet::new();
        for r in &self.runs {
            if !seen.insert(r.name.as_str()) {
                return Err(Error::Other(format!(
                    "plan of `{}` names run `{}` twice",
                    self.report, r.name
                )));
            }
            if let Some(n) = &r.needs {
                if self.index(&n.run).is_none() {
                    return Err(Error::Other(format!(
                        "plan of `{}`: run `{}` needs `{}`, which is no run of the plan",
                        self.report, r.name, n.run
                    )));
                }
            }
        }
        for i in 0..self.runs.len() {
            if self.wave(i).is_none() {
                return Err(Error::Other(format!(
                    "plan of `{}`: the needs of run `{}` go round in a circle",
                    self.report, self.runs[i].name
                )));
            }
        }
        Ok(())
    }

    /// The wave of run `i` when nothing is finished: 1 without needs, else one more than the
    /// run it needs (None: its needs go round in a circle, or name no run).
    fn wave(&self, i: usize) -> Option<usize> {
        let mut k = 1;
        let mut at = i;
        while let Some(n) = &self.runs[at].needs {
            at = self.index(&n.run)?;
            k += 1;
            if k > self.runs.len() {
                return None;
            }
        }
        Some(k)
    }

    /// The number of waves a fresh runs directory needs: the longest chain of needs, plus one.
    pub fn depth(&self) -> usize {
        (0..self.runs.len())
            .filter_map(|i| self.wave(i))
            .max()
            .unwrap_or(1)
    }

    /// The run indices, each after the run it needs (by wave, plan order within a wave).
    fn by_wave(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.runs.len()).collect();
        order.sort_by_key(|&i| self.wave(i).unwrap_or(usize::MAX));
        order
    }
}

/// What a runs directory holds for one planned run.
enum State {
    Missing,
    Damaged(String),
    Done(RunOutput),
}

/// Read run `name` and check that it was made with `expected`.
fn state(runs: &Path, name: &str, expected: &RunConfig) -> Result<State> {
    let dir = runs.join(name);
    if !dir.exists() {
        return Ok(State::Missing);
    }
    let loaded = match expected {
        RunConfig::Flat(_) => run::load_run(&dir).map(|r| RunOutput::Flat(Box::new(r))),
        RunConfig::Hierarchy(_) => {
            run::load_hierarchy_run(&dir).map(|r| RunOutput::Hierarchy(Box::new(r)))
        }
    };
    let r = match loaded {
        Ok(r) => r,
        Err(reason) => return Ok(State::Damaged(reason)),
    };
    let have = r.config();
    if &have != expected {
        let diff = differing_keys(&have.table(), &expected.table(), "the plan has {}");
        return Err(Error::refused(
            &dir,
            format!(
                "was made with another config than this plan's run `{name}`: {}; delete it, or use another --runs directory",
                diff.join("; ")
            ),
        ));
    }
    Ok(State::Done(r))
}

/// Scan the runs directory: the finished runs (by name), the damaged ones (with the reason),
/// the missing ones whose config is known, and those still waiting for a need.
struct Scan {
    done: BTreeMap<String, RunOutput>,
    damaged: Vec<(String, String)>,
    ready: Vec<(usize, RunConfig)>,
    waiting: Vec<String>,
}

fn scan(plan: &Plan, runs: &Path) -> Result<Scan> {
    scan_from(plan, runs, BTreeMap::new())
}

/// [`scan`], given runs already read back (`done`): a finished run directory never changes,
/// so a loop that scans again after training reads only the runs that are new.
fn scan_from(plan: &Plan, runs: &Path, done: BTreeMap<String, RunOutput>) -> Result<Scan> {
    let mut s = Scan {
        done,
        damaged: Vec::new(),
        ready: Vec::new(),
        waiting: Vec::new(),
    };
    // Each run after the run it needs: its config depends on that one.
    for i in plan.by_wave() {
        let name = &plan.runs[i].name;
        if s.done.contains_key(name) {
            continue;
        }
        let Some(cfg) = plan.config_of(i, &s.done) else {
            s.waiting.push(name.clone());
            continue;
        };
        match state(runs, name, &cfg)? {
            State::Done(r) => {
                s.done.insert(name.clone(), r);
            }
            State::Damaged(reason) => s.damaged.push((name.clone(), reason)),
            State::Missing => s.ready.push((i, cfg)),
        }
    }
    Ok(s)
}

/// A damaged run is never retrained over nor averaged in: the user decides.
fn refuse_damaged(damaged: &[(String, String)]) -> Result<()> {
    if damaged.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = damaged
        .iter()
        .map(|(n, why)| format!("damaged run {n}: {why}"))
        .collect();
    Err(Error::Damaged(format!(
        "{}; delete the damaged run directories to train them again",
        list.join("; ")
    )))
}

/// A report is never built over diverged runs: they are counted and named (a diverged run is
/// a finished run, never trained again, so the report stops here every time).
fn refuse_diverged<'a>(
    plan: &Plan,
    runs: &Path,
    done: impl Iterator<Item = (&'a String, &'a RunOutput)>,
) -> Result<()> {
    let diverged: Vec<(String, Divergence)> = done
        .filter_map(|(n, r)| Some((n.clone(), r.diverged()?.clone())))
        .collect();
    if diverged.is_empty() {
        return Ok(());
    }
    Err(Error::Diverged(format!(
        "the `{}` report is not built from `{}`: {}; its settings make these runs diverge (they are finished, and not trained again)",
        plan.report,
        runs.display(),
        run::diverged_runs_note(plan.runs.len(), &diverged)
    )))
}

/// Write `sweep.toml` into the runs directory (creating it), or check that the one there holds
/// the same plan: a runs directory never changes its plan. A mismatch names the keys.
pub fn write_manifest(runs: &Path, m: &Manifest) -> Result<()> {
    let path = runs.join(RUNS_MANIFEST);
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
                    "this runs directory holds runs of other settings: {}; use the flags it was made with (e.g. --quick, --seeds, --config), or another --runs directory",
                    diff.join("; ")
                ),
            ))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Dot files are ours (claims, staging, a temporary of another process's
            // sweep.toml), as is a sweep.toml that another process has just written.
            let user_file = |e: std::fs::DirEntry| {
                let n = e.file_name();
                !(n.to_string_lossy().starts_with('.') || n == RUNS_MANIFEST)
            };
            let holds_files = std::fs::read_dir(runs).is_ok_and(|it| it.flatten().any(user_file));
            if holds_files {
                return Err(Error::refused(
                    runs,
                    format!("holds files but no {RUNS_MANIFEST}: it is no runs directory, and it is left untouched (choose a new or empty --runs directory)"),
                ));
            }
            std::fs::create_dir_all(runs).map_err(|e| Error::io(runs, e))?;
            write_toml(&path, m)
        }
        Err(e) => Err(Error::io(&path, e)),
    }
}

/// Read `sweep.toml` of a runs directory.
pub fn read_manifest(runs: &Path) -> Result<Manifest> {
    let path = runs.join(RUNS_MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::config(
                "--runs",
                format!(
                    "`{}` has no {RUNS_MANIFEST}: it is not a report's runs directory (a report command makes one, e.g. `dlg-analyze hypothesis4 --emit-jobs FILE --runs {}`)",
                    runs.display(),
                    runs.display()
                ),
            )
        } else {
            Error::io(&path, e)
        }
    })?;
    toml::from_str(&text).map_err(|e| {
        Error::config(
            path.display().to_string(),
            format!("not a runs manifest: {}", one_line(&e.to_string())),
        )
    })
}

/// How every line of a jobs file starts (what tells a jobs file that `--emit-jobs` wrote).
const JOB_PREFIX: &str = "dlg-analyze train ";

/// `path` as text for an emitted command line, refused (exit 2, naming `flag` and the
/// character) if a line of shell cannot carry it: a control character such as a newline
/// would split the command, and bytes that are not UTF-8 cannot be written exactly.
fn shell_safe_path(path: &Path, flag: &str) -> Result<String> {
    let Some(text) = path.to_str() else {
        let bytes = path.as_os_str().as_encoded_bytes();
        let bad = std::str::from_utf8(bytes)
            .err()
            .and_then(|e| bytes.get(e.valid_up_to()).copied())
            .unwrap_or(0);
        return Err(Error::config(
            flag,
            format!(
                "`{}` holds the byte 0x{bad:02x}, which is not UTF-8: an emitted command could not name it exactly; choose a path of UTF-8 characters",
                path.display()
            ),
        ));
    };
    if let Some(c) = text.chars().find(|c| c.is_control()) {
        return Err(Error::config(
            flag,
            format!(
                "`{}` holds the control character {:?} (U+{:04X}), which would split or garble an emitted command line; choose a path without it",
                text.escape_debug(),
                c,
                c as u32
            ),
        ));
    }
    Ok(text.trim_end_matches('/').to_string())
}

/// `--emit-jobs FILE`: one `dlg-analyze train` command per unfinished run whose config is
/// known, its config written to `plan/NAME.toml` in the runs directory; the unfinished runs
/// that need another run's result go into the jobs file of their wave ([`wave_file`]), one
/// `dlg-analyze train --planned RUNS NAME` each, run once the earlier waves are finished. Every
/// wave file of the plan is written, empty when none of its runs waits.
pub fn emit_jobs(plan: &Plan, runs: &Path, file: &Path) -> Result<Emitted> {
    plan.validate()?;
    let runs_text = shell_safe_path(runs, "--runs")?;
    let files: Vec<PathBuf> = (1..=plan.depth()).map(|k| wave_file(file, k)).collect();
    for f in &files {
        crate::report::atomic::check_file_replaceable(
            f,
            "a jobs file",
            |text| text.lines().all(|l| l.starts_with(JOB_PREFIX)),
            false,
            "delete it, or choose another --emit-jobs FILE",
        )?;
    }
    write_manifest(runs, &plan.manifest())?;
    let s = scan(plan, runs)?;
    refuse_damaged(&s.damaged)?;
    let mut texts = vec![String::new(); files.len()];
    let mut names: Vec<Vec<String>> = vec![Vec::new(); files.len()];
    for (i, cfg) in &s.ready {
        let name = &plan.runs[*i].name;
        write_planned(runs, name, cfg)?;
        // No progress flag: off a terminal (a cluster's log) the run prints lines.
        let args = [
            format!("{runs_text}/{PLAN_DIR}/{name}.toml"),
            "--out".into(),
            format!("{runs_text}/{name}"),
        ];
        let line: Vec<String> = args.iter().map(|a| shell_quote(a)).collect();
        writeln!(texts[0], "{JOB_PREFIX}{}", line.join(" ")).expect("string");
        names[0].push(name.clone());
    }
    // A waiting run comes one wave after the run it needs (which is ready or waits itself).
    let mut wave_of: BTreeMap<&str, usize> = s
        .ready
        .iter()
        .map(|(i, _)| (plan.runs[*i].name.as_str(), 1))
        .collect();
    for name in &s.waiting {
        let i = plan.index(name).expect("a run of the plan");
        let need = plan.runs[i]
            .needs
            .as_ref()
            .expect("a waiting run has a need");
        let k = wave_of.get(need.run.as_str()).map_or(2, |k| k + 1);
        wave_of.insert(name, k);
        let args = ["--planned".to_string(), runs_text.clone(), name.clone()];
        let line: Vec<String> = args.iter().map(|a| shell_quote(a)).collect();
        writeln!(texts[k - 1], "{JOB_PREFIX}{}", line.join(" ")).expect("string");
        names[k - 1].push(name.clone());
    }
    if let Some(p) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
    }
    for (f, text) in files.iter().zip(&texts) {
        write_file(f, text.as_bytes())?;
    }
    let later = files
        .into_iter()
        .zip(names)
        .skip(1)
        .map(|(file, runs)| Wave { file, runs })
        .collect();
    Ok(Emitted {
        file: file.to_path_buf(),
        written: s.ready.len(),
        finished: s.done.len(),
        later,
    })
}

/// Write run `name`'s config to `plan/NAME.toml`, the file that `train` checks a run of the
/// runs directory against.
fn write_planned(runs: &Path, name: &str, cfg: &RunConfig) -> Result<PathBuf> {
    let plan_dir = runs.join(PLAN_DIR);
    std::fs::create_dir_all(&plan_dir).map_err(|e| Error::io(&plan_dir, e))?;
    let cfg_file = plan_dir.join(format!("{name}.toml"));
    let text = cfg.to_toml();
    // A retried command finds its config there already: nothing to write.
    if std::fs::read_to_string(&cfg_file).is_ok_and(|t| t == text) {
        return Ok(cfg_file);
    }
    write_file(&cfg_file, text.as_bytes())?;
    Ok(cfg_file)
}

/// `dlg-analyze train --planned RUNS NAME`: the full config of the plan's run `name`,
/// completed from the finished runs it needs (read from `runs`), written to its
/// `plan/NAME.toml`. Refused, naming the run, while a run it needs is not finished (nothing
/// is written then).
pub fn planned_config(plan: &Plan, runs: &Path, name: &str) -> Result<RunConfig> {
    plan.validate()?;
    let Some(i) = plan.index(name) else {
        return Err(Error::config(
            "--planned",
            format!(
                "the plan of the `{}` report in `{}` has no run `{name}`",
                plan.report,
                runs.display()
            ),
        ));
    };
    let cfg = completed(plan, runs, i, name)?;
    write_planned(runs, name, &cfg)?;
    Ok(cfg)
}

/// The config of run `i`, its needs completed from their finished runs (`wanted`: the run
/// asked for, named in the error).
fn completed(plan: &Plan, runs: &Path, i: usize, wanted: &str) -> Result<RunConfig> {
    let r = &plan.runs[i];
    let mut cfg = r.config.clone();
    let Some(need) = &r.needs else {
        return Ok(cfg);
    };
    let missing = || {
        Error::Other(format!(
            "run `{wanted}` cannot start yet: it needs the finished run `{}`, which `{}` does not hold; run the earlier wave's jobs first (nothing was written)",
            need.run,
            runs.display()
        ))
    };
    // The run it needs is named before that run's own needs are looked at.
    if !runs.join(&need.run).exists() {
        return Err(missing());
    }
    let j = plan.index(&need.run).expect("a validated plan");
    let dep_cfg = completed(plan, runs, j, wanted)?;
    let dep = match state(runs, &need.run, &dep_cfg)? {
        State::Done(dep) => dep,
        State::Missing => return Err(missing()),
        State::Damaged(reason) => {
            return Err(Error::Damaged(format!(
                "run `{wanted}` cannot start: it needs the run `{}`, which is damaged: {reason}; delete it to train it again",
                need.run
            )))
        }
    };
    match (&mut cfg, &dep) {
        (RunConfig::Flat(c), RunOutput::Flat(d)) => (need.complete)(c, d),
        _ => {
            return Err(Error::Other(format!(
                "plan of `{}`: run `{}` needs `{}`, which is no flat run",
                plan.report, r.name, need.run
            )))
        }
    }
    Ok(cfg)
}

/// What a runs directory holds of a plan, read without training: the finished runs (with their
/// index in the plan, in plan order), the missing ones (also those whose need is missing), the
/// damaged ones with the reason, and the directories that are no run of the plan.
pub struct RunsFound {
    pub done: Vec<(usize, RunOutput)>,
    pub missing: Vec<String>,
    pub damaged: Vec<(String, String)>,
    pub strays: Vec<String>,
}

/// Read every run of the plan that the runs directory holds, in plan order; fails only on a
/// run directory made with another config than its planned run (named, with the keys), and
/// on diverged runs (counted and named).
pub fn scan_runs(plan: &Plan, runs: &Path) -> Result<RunsFound> {
    plan.validate()?;
    let mut s = scan(plan, runs)?;
    refuse_diverged(plan, runs, s.done.iter())?;
    let mut damaged = Vec::new();
    let mut missing = Vec::new();
    let mut done = Vec::new();
    for (i, p) in plan.runs.iter().enumerate() {
        if let Some(r) = s.done.remove(&p.name) {
            done.push((i, r));
        } else if let Some(j) = s.damaged.iter().position(|(n, _)| n == &p.name) {
            damaged.push(s.damaged.swap_remove(j));
        } else {
            missing.push(p.name.clone());
        }
    }
    Ok(RunsFound {
        done,
        missing,
        damaged,
        strays: strays(plan, runs),
    })
}

/// Directories in the runs directory that are no run of the plan (the plan's configs,
/// staging directories and claims aside), sorted.
pub fn strays(plan: &Plan, runs: &Path) -> Vec<String> {
    let names: BTreeSet<&str> = plan.runs.iter().map(|r| r.name.as_str()).collect();
    let mut out: Vec<String> = std::fs::read_dir(runs)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.') && n != PLAN_DIR && !names.contains(n.as_str()))
        .collect();
    out.sort();
    out
}

/// Every run of the plan read from the runs directory, without training: fails naming every
/// missing and damaged run.
pub fn load_runs(plan: &Plan, runs: &Path) -> Result<Vec<RunOutput>> {
    let found = scan_runs(plan, runs)?;
    let mut problems: Vec<String> = found
        .damaged
        .iter()
        .map(|(n, why)| format!("damaged run {n}: {why}"))
        .collect();
    if !found.missing.is_empty() {
        problems.push(format!(
            "{} of {} runs missing: {}",
            found.missing.len(),
            plan.runs.len(),
            found.missing.join(", ")
        ));
    }
    if !problems.is_empty() {
        let e = if found.damaged.is_empty() {
            Error::Other
        } else {
            Error::Damaged
        };
        return Err(e(format!(
            "cannot build the `{}` report from `{}`: {}",
            plan.report,
            runs.display(),
            problems.join("; ")
        )));
    }
    Ok(found.done.into_iter().map(|(_, r)| r).collect())
}

fn in_plan_order(plan: &Plan, mut done: BTreeMap<String, RunOutput>) -> Result<Vec<RunOutput>> {
    plan.runs
        .iter()
        .map(|p| {
            done.remove(&p.name)
                .ok_or_else(|| Error::Other(format!("run {} is not finished", p.name)))
        })
        .collect()
}

/// `dlg-analyze report NAME --runs DIR`: every run of the plan read back for a report to be
/// written to `out`, once `out` is known to be writable there (apart from the runs directory,
/// and no directory but an earlier report of the same command).
pub fn runs_for_report(
    plan: &Plan,
    runs: &Path,
    out: &Path,
    force: bool,
) -> Result<Vec<RunOutput>> {
    crate::report::atomic::check_apart(out, runs)?;
    crate::report::atomic::check_writable(out, Output::Report(plan.report), force)?;
    load_runs(plan, runs)
}

/// `s` quoted for a POSIX shell when it holds anything but safe characters.
pub fn shell_quote(s: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "._-/=:,+@%".contains(c);
    if !s.is_empty() && s.chars().all(safe) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// The command-line name of a flag's choice (as stored in `sweep.toml`).
pub fn choice_name(v: &impl clap::ValueEnum) -> toml::Value {
    let name = v.to_possible_value().expect("every choice has a name");
    toml::Value::String(name.get_name().to_string())
}

/// A report's settings from the table its runs directory's `sweep.toml` holds.
pub fn settings_from<T: serde::de::DeserializeOwned>(t: toml::Table) -> Result<T> {
    toml::Value::Table(t)
        .try_into()
        .map_err(|e| Error::Other(format!("{RUNS_MANIFEST} settings: {e}")))
}

/// `value` as a TOML table.
pub fn toml_of(value: &impl Serialize) -> toml::Table {
    toml::Table::try_from(value).unwrap_or_default()
}

/// "key is A (B)" for every `table.key` whose values differ between `have` and `want`, where
/// `want_is` phrases B (e.g. "the plan has {}").
pub fn differing_keys(have: &toml::Table, want: &toml::Table, want_is: &str) -> Vec<String> {
    let (have, want) = (flatten(have), flatten(want));
    let keys: BTreeSet<&String> = have.keys().chain(want.keys()).collect();
    let none = "(none)".to_string();
    keys.into_iter()
        .filter(|k| have.get(*k) != want.get(*k))
        .map(|k| {
            format!(
                "{k} is {} ({})",
                have.get(k).unwrap_or(&none),
                want_is.replace("{}", want.get(k).unwrap_or(&none))
            )
        })
        .collect()
}

/// A TOML table as `table.key` -> value text, to name the fields where two differ.
fn flatten(t: &toml::Table) -> BTreeMap<String, String> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut BTreeMap<String, String>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(sub) => walk(&key, sub, out),
                v => {
                    out.insert(key, v.to_string());
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    walk("", t, &mut out);
    out
}

/// A multi-line message (toml's, with its source excerpt) as one line.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

// ---------------------------------------------------------------------------------------------
// The options every report command shares.

/// The settings of a report invocation that every report shares, after flags are applied.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// `--seeds` (None: the analysis's).
    pub seeds: Option<usize>,
    pub quick: bool,
    /// The report directory.
    pub out: PathBuf,
    /// The runs directory (None: beside the report, `<out>-runs`).
    pub runs: Option<PathBuf>,
    /// Write the unfinished runs' commands here instead of training.
    pub emit_jobs: Option<PathBuf>,
    /// Parallel runs; 0 = one per core.
    pub jobs: usize,
    /// Replace an earlier report of this command.
    pub force: bool,
    /// `--progress` (`--quiet`: none).
    pub progress: Progress,
    /// `--tensorboard DIR`.
    pub tensorboard: Option<PathBuf>,
    /// `--config FILE`: the report's settings file instead of the built-in one.
    pub config: Option<PathBuf>,
    /// `--set KEY=VALUE` overrides of the report's settings (its analysis TOML).
    pub sets: Vec<String>,
    pub memory_check: bool,
    pub clear_stale_claims: bool,
}

impl ReportOptions {
    /// Defaults for a report written to `out` (as the command line gives them).
    pub fn new(out: impl Into<PathBuf>, quick: bool) -> Self {
        Self {
            seeds: None,
            quick,
            out: out.into(),
            runs: None,
            emit_jobs: None,
            jobs: 0,
            force: true,
            progress: Progress::Auto,
            tensorboard: None,
            config: None,
            sets: Vec::new(),
            memory_check: true,
            clear_stale_claims: false,
        }
    }

    /// The runs directory: `--runs`, or `<out>-runs` beside the report.
    pub fn runs_dir(&self) -> PathBuf {
        self.runs.clone().unwrap_or_else(|| {
            let mut s = self.out.as_os_str().to_os_string();
            s.push("-runs");
            PathBuf::from(s)
        })
    }

    pub fn runs_options(&self) -> RunsOptions {
        RunsOptions {
            runs: self.runs_dir(),
            jobs: self.jobs,
            progress: self.progress,
            tensorboard: self.tensorboard.clone(),
            memory_check: self.memory_check,
            clear_stale_claims: self.clear_stale_claims,
        }
    }
}

/// What a report command did.
pub enum Outcome<S> {
    /// `--emit-jobs`: commands written for the unfinished runs; no report.
    Emitted(Emitted),
    /// Runs finished (trained here where missing), report written.
    Report(Box<S>),
}

impl<S> Outcome<S> {
    /// The same outcome with the report's summary mapped (e.g. to its verdict).
    pub fn map<T>(self, f: impl FnOnce(S) -> T) -> Outcome<T> {
        match self {
            Outcome::Emitted(e) => Outcome::Emitted(e),
            Outcome::Report(s) => Outcome::Report(Box::new(f(*s))),
        }
    }
}

/// The steps every report command takes with its plan: emit the unfinished runs' commands, or
/// check that the report can be written, train what is missing and hand every run (read back
/// from its run directory) to `report`.
pub fn execute<S>(
    plan: &Plan,
    opts: &ReportOptions,
    report: impl FnOnce(Vec<RunOutput>) -> Result<S>,
) -> Result<Outcome<S>> {
    let runs = opts.runs_dir();
    if let Some(file) = &opts.emit_jobs {
        return emit_jobs(plan, &runs, file).map(Outcome::Emitted);
    }
    crate::report::atomic::check_apart(&opts.out, &runs)?;
    crate::report::atomic::check_writable(
        &opts.out,
        crate::report::Output::Report(plan.report),
        opts.force,
    )?;
    let results = ensure_runs(plan, &opts.runs_options())?;
    report(results).map(|s| Outcome::Report(Box::new(s)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny flat run of seed `seed` (well under a second).
    fn tiny(seed: u64) -> RunConfig {
        let (_, mut c) = crate::analyses::load("waiting").unwrap();
        c.seed = seed;
        c.epochs = 3;
        c.model.hidden = 8;
        c.probe.checkpoints.clear();
        RunConfig::Flat(c)
    }

    /// A chain of needs: `b` needs `a`, `c` needs `b` (each one's seed one more than the
    /// finished run's, so the completed configs tell which run they came from).
    fn chain() -> Plan {
        let next_seed: fn(&mut Config, &RunResult) = |c, dep| c.seed = dep.config.seed + 1;
        let run = |name: &str, needs: Option<&str>| PlannedRun {
            name: name.into(),
            label: name.into(),
            config: tiny(100),
            needs: needs.map(|n| Need {
                run: n.into(),
                complete: next_seed,
            }),
        };
        Plan {
            report: "chain",
            quick: true,
            settings: toml::Table::new(),
            runs: vec![run("c", Some("b")), run("b", Some("a")), run("a", None)],
        }
    }

    #[test]
    fn wave_files_sit_beside_the_jobs_file() {
        let f = Path::new("/x/jobs.txt");
        assert_eq!(wave_file(f, 1), f);
        assert_eq!(wave_file(f, 2), Path::new("/x/jobs.wave2.txt"));
        assert_eq!(wave_file(Path::new("jobs"), 3), Path::new("jobs.wave3.txt"));
    }

    #[test]
    fn a_circle_of_needs_is_refused() {
        let mut p = chain();
        p.runs[2].needs = Some(Need {
            run: "c".into(),
            complete: |_, _| {},
        });
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("go round in a circle"), "{e}");
    }

    /// A chain of three runs is emitted as three waves at once; a later wave's run is refused,
    /// naming the run it needs, until that one is finished; then its config is completed from
    /// it; once all are finished, emitting writes no command and empty wave files.
    #[test]
    fn a_chain_of_needs_is_emitted_in_waves() {
        let plan = chain();
        assert_eq!(plan.depth(), 3);
        let tmp = tempfile::tempdir().unwrap();
        let runs = tmp.path().join("runs");
        let jobs = tmp.path().join("jobs.txt");
        let e = emit_jobs(&plan, &runs, &jobs).unwrap();
        assert_eq!((e.written, e.finished), (1, 0));
        let later: Vec<(PathBuf, Vec<String>)> =
            e.later.into_iter().map(|w| (w.file, w.runs)).collect();
        let r = runs.display();
        assert_eq!(
            later,
            [
                (tmp.path().join("jobs.wave2.txt"), vec!["b".to_string()]),
                (tmp.path().join("jobs.wave3.txt"), vec!["c".to_string()]),
            ]
        );
        let read = |k| std::fs::read_to_string(wave_file(&jobs, k)).unwrap();
        assert_eq!(
            read(1),
            format!("dlg-analyze train {r}/plan/a.toml --out {r}/a\n")
        );
        assert_eq!(read(2), format!("dlg-analyze train --planned {r} b\n"));
        assert_eq!(read(3), format!("dlg-analyze train --planned {r} c\n"));

        let e = planned_config(&plan, &runs, "c").unwrap_err().to_string();
        assert!(
            e.contains("run `c` cannot start yet: it needs the finished run `b`"),
            "{e}"
        );
        assert!(!runs.join(PLAN_DIR).join("c.toml").exists());

        let opts = RunsOptions {
            runs: runs.clone(),
            jobs: 1,
            progress: Progress::None,
            tensorboard: None,
            memory_check: false,
            clear_stale_claims: false,
        };
        ensure_runs(&plan, &opts).unwrap();
        let seed = |name: &str| planned_config(&plan, &runs, name).unwrap().seed();
        assert_eq!((seed("a"), seed("b"), seed("c")), (100, 101, 102));
        let e = emit_jobs(&plan, &runs, &jobs).unwrap();
        assert_eq!((e.written, e.finished), (0, 3));
        assert!(e.later.iter().all(|w| w.runs.is_empty()));
        assert!((1..=3).all(|k| read(k).is_empty()));
    }
}
