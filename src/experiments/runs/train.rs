//! Training a plan's runs here, and `dlg-analyze train` into a runs directory. Several
//! processes or nodes share a runs directory as workers share a queue: a worker claims a run
//! when it starts it (`run::try_claim`), and skips a run another process holds; a process with
//! nothing left to start waits for the others' claims, saying so once per change, and gives up
//! when none changed for `run::claim_wait_limit`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Instant;

use super::{
    differing_keys, in_plan_order, refuse_damaged, refuse_diverged, scan_from, state, Plan,
    RunConfig, RunOutput, RunsOptions, State, PLAN_DIR,
};
use crate::error::{Error, Result};
use crate::experiments::sweep::{self, Task};
use crate::learn::hierarchy as hier;
use crate::report::atomic::{Output, StagedDir};
use crate::report::tensorboard::RunEvents;
use crate::run;

/// Train every unfinished run of the plan here (each written to its run directory as soon as
/// it ends, so an interrupted report keeps its finished runs), then read all of them back, in
/// plan order. Runs that another live process claimed are left to it and waited for.
pub fn ensure_runs(plan: &Plan, opts: &RunsOptions) -> Result<Vec<RunOutput>> {
    plan.validate()?;
    super::write_manifest(&opts.runs, &plan.manifest())?;
    let mut wait = Waiting::new();
    let mut known = BTreeMap::new();
    // One board over every wave: the "all runs" count is of the whole plan.
    let mut board: Option<sweep::Board> = None;
    loop {
        let mut s = scan_from(plan, &opts.runs, std::mem::take(&mut known))?;
        refuse_damaged(&s.damaged)?;
        if s.ready.is_empty() && s.waiting.is_empty() {
            if let Some(b) = &board {
                b.set_finished(s.done.len());
                b.finish();
            }
            refuse_diverged(plan, &opts.runs, s.done.iter())?;
            return in_plan_order(plan, s.done);
        }
        let b = board
            .get_or_insert_with(|| sweep::Board::new(opts.progress, plan.runs.len(), s.done.len()));
        b.set_finished(s.done.len());
        known = std::mem::take(&mut s.done);
        if opts.memory_check {
            check_memory(&s.ready, opts)?;
        }
        clear_stale(plan, &s.ready, opts)?;
        let outcomes = train_ready(plan, s.ready, opts, b)?;
        if outcomes.iter().any(|o| !matches!(o, Started::Held(..))) {
            continue;
        }
        let held: BTreeMap<String, run::ClaimInfo> = outcomes
            .into_iter()
            .filter_map(|o| match o {
                Started::Held(n, info) => Some((n, info)),
                _ => None,
            })
            .collect();
        if held.is_empty() {
            // Only runs waiting for a need that is itself not ready: cannot happen with a
            // validated plan, but never spin.
            return Err(Error::Other(format!(
                "runs {} wait for runs that cannot be trained",
                s.waiting.join(", ")
            )));
        }
        wait.on(&held)?;
        std::thread::sleep(std::time::Duration::from_millis(500));
        crate::interrupt::check()?;
    }
}

/// Refuse to start runs whose estimated memory (times the workers) exceeds what is available.
fn check_memory(ready: &[(usize, RunConfig)], opts: &RunsOptions) -> Result<()> {
    let biggest = ready
        .iter()
        .filter_map(|(_, c)| match c {
            RunConfig::Flat(c) => Some(c),
            RunConfig::Hierarchy(_) => None,
        })
        .max_by_key(|c| run::memory_estimate(c));
    match biggest {
        Some(c) => {
            let workers = sweep::workers(opts.jobs).min(ready.len());
            run::check_memory(c, workers, &opts.runs, "--no-memory-check")
        }
        None => Ok(()),
    }
}

/// Stale claims on the ready runs: removed with `--clear-stale-claims` (each with a note),
/// otherwise refused before anything trains (perhaps that process still writes elsewhere, so
/// only the user may clear them).
fn clear_stale(plan: &Plan, ready: &[(usize, RunConfig)], opts: &RunsOptions) -> Result<()> {
    for (i, _) in ready {
        let dir = opts.runs.join(&plan.runs[*i].name);
        let Some(info) = run::read_claim(&dir) else {
            continue;
        };
        let Some(why) = info.stale_reason() else {
            continue;
        };
        let path = run::claim_path(&dir);
        if !opts.clear_stale_claims {
            return Err(Error::refused(
                &dir,
                format!(
                    "has a stale claim `{}` ({info}, {why}); pass --clear-stale-claims to train it",
                    path.display()
                ),
            ));
        }
        eprintln!(
            "note: removed the stale claim `{}` of {info}, {why}",
            path.display()
        );
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(&path, e)),
            _ => {}
        }
    }
    Ok(())
}

/// What a worker did with a ready run.
enum Started {
    Trained,
    /// Claimed by another process (its name and claim).
    Held(String, run::ClaimInfo),
    /// Finished by another process meanwhile, or its claim turned stale: the next scan sees.
    Skipped,
}

/// Train the ready runs on `opts.jobs` workers, each claimed when its worker starts it and
/// written as `dlg-analyze train` writes it; the claim is released when the run is written
/// (or has failed).
fn train_ready(
    plan: &Plan,
    ready: Vec<(usize, RunConfig)>,
    opts: &RunsOptions,
    board: &sweep::Board,
) -> Result<Vec<Started>> {
    let tasks = ready
        .into_iter()
        .map(|(i, cfg)| {
            let p = &plan.runs[i];
            let dir = opts.runs.join(&p.name);
            let name = p.name.clone();
            let tb = opts.tensorboard.clone();
            Task {
                label: p.label.clone(),
                epochs: cfg.epochs(),
                work: Box::new(move |tick: sweep::Tick<'_>| {
                    let claim = match run::try_claim(&dir)? {
                        run::ClaimOutcome::Claimed(c) => c,
                        run::ClaimOutcome::Held(info, _) => return Ok(Started::Held(name, info)),
                        run::ClaimOutcome::Stale(..) => return Ok(Started::Skipped),
                    };
                    if dir.exists() {
                        return Ok(Started::Skipped);
                    }
                    train_one(&cfg, &dir, &name, tb.as_deref(), tick)?;
                    drop(claim);
                    Ok(Started::Trained)
                })
                    as Box<dyn FnOnce(sweep::Tick<'_>) -> Result<Started> + Send>,
            }
        })
        .collect();
    sweep::run_tasks(tasks, sweep::workers(opts.jobs), board)
}

/// Train one run and write its run directory (a diverged run is written as such: it is a
/// finished run); with `tensorboard`, its event file as it trains.
fn train_one(
    cfg: &RunConfig,
    dir: &Path,
    name: &str,
    tensorboard: Option<&Path>,
    tick: sweep::Tick<'_>,
) -> Result<()> {
    let mut events = RunEvents::open(tensorboard, name)?;
    match cfg {
        RunConfig::Flat(c) => {
            let r = run::train(c, &mut |row| {
                events.epoch(row.stats.epoch, &run::epoch_scalars(row));
                tick(row.test_success)
            })?;
            run::write_run(dir, name, &r, false)?;
        }
        RunConfig::Hierarchy(c) => {
            let r = hier::train(c, &mut |row| {
                events.epoch(row.stats.epoch, &run::hierarchy_scalars(row));
                tick(row.test.map(|t| t.0))
            })?;
            let staged = StagedDir::new(dir, Output::Run, false)?;
            run::write_hierarchy_run_files(staged.path(), name, &r)?;
            staged.commit()?;
        }
    }
    events.close()
}

/// Waiting for runs that other processes hold: one line whenever the set of held runs changes
/// (also under `--quiet`: it says why nothing happens), and an error once it has not changed
/// for [`run::claim_wait_limit`].
struct Waiting {
    held: BTreeSet<String>,
    since: Instant,
    limit: std::time::Duration,
}

impl Waiting {
    fn new() -> Self {
        Self {
            held: BTreeSet::new(),
            since: Instant::now(),
            limit: run::claim_wait_limit(),
        }
    }

    fn on(&mut self, held: &BTreeMap<String, run::ClaimInfo>) -> Result<()> {
        let names: BTreeSet<String> = held.keys().cloned().collect();
        let list = || {
            held.iter()
                .map(|(n, info)| format!("{n} ({info})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if names != self.held {
            self.held = names;
            self.since = Instant::now();
            eprintln!("waiting for runs claimed by other processes: {}", list());
            return Ok(());
        }
        if self.since.elapsed() > self.limit {
            return Err(Error::Other(format!(
                "waited {:.0} s (DLG_ANALYZE_CLAIM_WAIT) without a change for runs claimed by other processes: {}; if those processes are gone, their claims turn stale {:.0} s after their last heartbeat (DLG_ANALYZE_CLAIM_TIMEOUT) and --clear-stale-claims clears them, or delete the claim files",
                self.limit.as_secs_f64(),
                list(),
                run::claim_timeout().as_secs_f64()
            )));
        }
        Ok(())
    }
}

/// Where `dlg-analyze train --out DIR` writes, seen from the runs directories.
#[derive(Debug, PartialEq)]
pub enum InRuns {
    /// Not in a runs directory.
    No,
    /// A run of the plan that is not there yet.
    Missing,
    /// A run of the plan, finished with this config (its outcome): nothing to do.
    Finished(String),
}

/// Check that `train` may write the run `cfg` to `dir`. Inside a report's runs directory it
/// writes only a run that its plan names (`plan/NAME.toml`, written by `--emit-jobs`), with
/// the plan's config, and never replaces a finished one: a finished run with the same config
/// is [`InRuns::Finished`] (a scheduler's retry), any other is refused, naming the reason.
pub fn check_train_into(dir: &Path, cfg: &RunConfig) -> Result<InRuns> {
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let Some(runs) = crate::report::atomic::runs_dir_around(parent) else {
        return Ok(InRuns::No);
    };
    let only = "train writes into a runs directory only the runs its plan names, with the plan's config (the commands of --emit-jobs)";
    if crate::report::atomic::absolute(parent) != runs {
        return Err(Error::refused(
            dir,
            format!(
                "lies below a run directory of the runs directory `{}`; {only}",
                runs.display()
            ),
        ));
    }
    let name = dir
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let plan_file = runs.join(PLAN_DIR).join(format!("{name}.toml"));
    let planned = match std::fs::read_to_string(&plan_file) {
        Ok(text) => RunConfig::from_toml(&text, &plan_file.display().to_string())?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::refused(
                dir,
                format!(
                "is in the runs directory `{}`, whose plan has no run `{name}` (no `{}`); {only}",
                runs.display(),
                plan_file.display()
            ),
            ))
        }
        Err(e) => return Err(Error::io(&plan_file, e)),
    };
    if &planned != cfg {
        let diff = differing_keys(&cfg.table(), &planned.table(), "the plan has {}");
        return Err(Error::refused(
            dir,
            format!(
                "is the run `{name}` of the runs directory `{}`, planned with another config: {}; {only}",
                runs.display(),
                diff.join("; ")
            ),
        ));
    }
    match state(&runs, &name, cfg)? {
        State::Missing => Ok(InRuns::Missing),
        State::Done(r) => Ok(InRuns::Finished(r.outcome())),
        State::Damaged(reason) => Err(Error::Damaged(format!(
            "damaged run {name}: {reason}; delete `{}` to train it again",
            dir.display()
        ))),
    }
}
