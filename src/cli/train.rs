//! `dlg-analyze train`: one run of a named analysis or a TOML file (flat, or hierarchical with
//! `[upper]` and `[lower]`) into its run directory. Inside a report's runs directory it writes
//! only the run its plan names, with the plan's config, and never replaces a finished one;
//! `train --planned RUNS NAME` trains the plan's run NAME there, its config completed from the
//! finished runs it needs (the later waves of `--emit-jobs`).

use std::path::{Path, PathBuf};

use clap::Args;

use crate::analyses;
use crate::error::{Error, Result};
use crate::experiments::runs::{self as plan_runs, InRuns, RunConfig};
use crate::progress::RunProgress;
use crate::report::tensorboard::RunEvents;
use crate::report::{Output, StagedDir};
use crate::run;

/// The flags of `train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A named analysis (see `dlg-analyze analyses`) or a path to a TOML file.
    #[arg(required_unless_present = "planned")]
    analysis: Option<String>,
    /// Train the run RUN_NAME of the report whose runs directory is RUNS_DIR, into
    /// RUNS_DIR/RUN_NAME: its plan rebuilt from RUNS_DIR/sweep.toml, its config completed from
    /// the finished runs it needs (refused, naming them, while one is not finished). The
    /// commands of the later waves of `--emit-jobs`.
    #[arg(
        long,
        num_args = 2,
        value_names = ["RUNS_DIR", "RUN_NAME"],
        conflicts_with_all = ["analysis", "seed", "epochs", "routing", "out", "force", "set"]
    )]
    planned: Option<Vec<PathBuf>>,
    /// Seed of every random draw (overrides the analysis).
    #[arg(long)]
    seed: Option<u64>,
    /// Number of training epochs (overrides the analysis).
    #[arg(long)]
    epochs: Option<usize>,
    /// Routing of message gradients: correct, or paper (the reference code's final-state
    /// routing, docs/reference-code.md §9.1) (overrides the analysis).
    #[arg(long, value_enum)]
    routing: Option<crate::config::Routing>,
    /// Run directory (default: `reports/train/<analysis>-seed<N>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace an existing run directory (only one that `train` made, and never a run of a
    /// report's runs directory).
    #[arg(long)]
    force: bool,
    /// Train even if the run's estimated memory exceeds the memory available.
    #[arg(long)]
    no_memory_check: bool,
    #[command(flatten)]
    watch: super::WatchFlags,
    /// Override a config value, KEY=VALUE with a TOML value (repeatable; applied after
    /// --seed and --epochs): e.g. `--set model.hidden=64 --set train.stop_at_success=0.95`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// The whole command: the config, the checks that could refuse the run (output, runs
/// directory, memory, another writer), the training, the run directory. A diverged run is
/// written as such and ends with [`Error::Diverged`] (exit 3).
pub fn command(a: TrainArgs) -> Result<()> {
    let (name, cfg, dir) = match &a.planned {
        Some(p) => planned(&p[0], &p[1])?,
        None => {
            let (name, cfg) = config(&a)?;
            let dir = a.out.clone().unwrap_or_else(|| {
                PathBuf::from("reports/train").join(format!("{name}-seed{}", cfg.seed()))
            });
            (name, cfg, dir)
        }
    };
    let in_runs = plan_runs::check_train_into(&dir, &cfg)?;
    if let InRuns::Finished(outcome) = in_runs {
        println!(
            "{name} seed {}: already finished in {} ({outcome}, with this config); nothing to do",
            cfg.seed(),
            dir.display()
        );
        return Ok(());
    }
    // Inside a runs directory nothing is ever replaced: the run is missing there.
    let force = a.force && in_runs == InRuns::No;
    // Everything that could refuse the run is checked before training: the output (staged
    // now, so a bad or long name fails here), the memory, another writer.
    let staged = StagedDir::new(&dir, Output::Run, force)?;
    if let RunConfig::Flat(c) = &cfg {
        if !a.no_memory_check {
            run::check_memory(c, 1, &dir, "--no-memory-check")?;
        }
    }
    let claim = claim_run(&dir)?;
    let mut pb = RunProgress::single(a.watch.progress(), &name, cfg.epochs());
    let mut events = RunEvents::open(a.watch.tensorboard.as_deref(), &run_name(&dir))?;
    let said = match &cfg {
        RunConfig::Flat(c) => {
            let r = run::train(c, &mut |row| {
                events.epoch(row.stats.epoch, &run::epoch_scalars(row));
                pb.tick(row.test_success)
            })?;
            pb.finish(true);
            run::write_run_files(staged.path(), &name, &r)?;
            flat_summary(&name, &r)
        }
        RunConfig::Hierarchy(c) => {
            let r = crate::learn::hierarchy::train(c, &mut |row| {
                events.epoch(row.stats.epoch, &run::hierarchy_scalars(row));
                pb.tick(row.test.map(|t| t.0))
            })?;
            pb.finish(true);
            run::write_hierarchy_run_files(staged.path(), &name, &r)?;
            hierarchy_summary(&name, &r)
        }
    };
    events.close()?;
    staged.commit()?;
    drop(claim);
    match said {
        Ok(line) => {
            println!("{line}; wrote {}", dir.display());
            Ok(())
        }
        Err(diverged) => Err(Error::Diverged(format!(
            "{diverged}; recorded as diverged in {} (run.json's `outcome`), a finished run that is never averaged in",
            dir.display()
        ))),
    }
}

/// `--planned RUNS NAME`: the run's name, its config (completed from the runs it needs, and
/// written to `plan/NAME.toml` as `--emit-jobs` writes the configs it knows) and its run
/// directory, `RUNS/NAME`.
fn planned(runs: &Path, name: &Path) -> Result<(String, RunConfig, PathBuf)> {
    let name = name.to_str().unwrap_or_default().to_string();
    let m = plan_runs::read_manifest(runs)?;
    let plan = crate::experiments::plan_from_manifest(&m, runs)?;
    let cfg = plan_runs::planned_config(&plan, runs, &name)?;
    let dir = runs.join(&name);
    Ok((name, cfg, dir))
}

/// The run's name and config from the analysis, the flags and `--set`, validated.
fn config(a: &TrainArgs) -> Result<(String, RunConfig)> {
    let analysis = a
        .analysis
        .as_deref()
        .expect("clap requires it without --planned");
    let hierarchical = std::fs::read_to_string(analysis).is_ok_and(|t| run::is_hierarchy_toml(&t));
    if !hierarchical {
        if let Some(note) = analyses::local_copy_note(analysis, None, "") {
            eprintln!("{note}");
        }
        let (name, mut cfg) = analyses::load(analysis)?;
        if let Some(r) = a.routing {
            cfg.train.routing = r;
        }
        if let Some(s) = a.seed {
            cfg.seed = s;
        }
        if let Some(e) = a.epochs {
            cfg.epochs = e;
            cfg.probe.checkpoints.retain(|&c| c <= e);
        }
        let cfg = cfg.with_overrides(&a.set)?;
        cfg.validate()?;
        return Ok((name, RunConfig::Flat(cfg)));
    }
    if a.routing.is_some() {
        return Err(Error::config(
            "--routing",
            "applies to flat runs only; a hierarchical run routes its gradients correctly",
        ));
    }
    let file = Path::new(analysis);
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    let name = file
        .file_stem()
        .map_or("run".to_string(), |s| s.to_string_lossy().into_owned());
    let mut cfg = crate::config::HierarchyConfig::from_toml(&text, analysis)?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(e) = a.epochs {
        cfg.epochs = e;
        cfg.probe.checkpoints.retain(|&c| c <= e);
    }
    let cfg = crate::config::with_sets(&cfg, &a.set)?;
    cfg.validate()?;
    // No memory estimate for hierarchical runs: they are small.
    Ok((name, RunConfig::Hierarchy(cfg)))
}

/// The summary line of a finished flat run, or (Err) what its divergence says.
fn flat_summary(name: &str, r: &run::RunResult) -> std::result::Result<String, String> {
    let seed = r.config.seed;
    if let Some(d) = &r.diverged {
        return Err(format!("{name} seed {seed}: {d}"));
    }
    let info = run::run_info(name, r);
    Ok(format!(
        "{name} seed {seed}: {} epochs in {:.1} s (the epochs themselves {:.1} s, {:.1} epochs/s; see run.json's seconds); final test success {}; first epoch with test success >= 0.95: {}",
        r.epochs.len(),
        r.wall_seconds,
        r.seconds.epochs,
        info.epochs_per_second,
        info.final_test_success.map_or("-".into(), |v| format!("{v:.3}")),
        info.first_epoch_test_success_095.map_or("never".into(), |e| e.to_string()),
    ))
}

/// [`flat_summary`] of a hierarchical run.
fn hierarchy_summary(
    name: &str,
    r: &crate::learn::hierarchy::HierarchyRun,
) -> std::result::Result<String, String> {
    let seed = r.config.seed;
    if let Some(d) = &r.diverged {
        return Err(format!("{name} seed {seed} (hierarchical): {d}"));
    }
    Ok(format!(
        "{name} seed {seed} (hierarchical): {} epochs in {:.1} s; final test success {}",
        r.epochs.len(),
        r.wall_seconds,
        r.epochs
            .iter()
            .rev()
            .find_map(|e| e.test)
            .map_or("-".into(), |t| format!("{:.3}", t.0)),
    ))
}

/// Claim the run directory `dir` for this process: refused while another live process trains
/// it; a stale claim (its claimant no longer runs, or its heartbeat stopped) is taken over
/// (with a note).
fn claim_run(dir: &Path) -> Result<run::Claim> {
    for _ in 0..2 {
        match run::try_claim(dir)? {
            run::ClaimOutcome::Claimed(c) => return Ok(c),
            run::ClaimOutcome::Held(info, path) => {
                return Err(Error::refused(
                    dir,
                    format!(
                        "is being trained by {info} (claim file `{}`); wait for it, or delete the claim file if that process is gone",
                        path.display()
                    ),
                ))
            }
            run::ClaimOutcome::Stale(info, path) => {
                eprintln!(
                    "note: removed the stale claim `{}` of {info}",
                    path.display()
                );
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    Err(Error::refused(dir, "its claim file keeps reappearing"))
}

/// The run's name under `--tensorboard DIR`: its run directory's.
fn run_name(dir: &Path) -> String {
    dir.file_name()
        .map_or("run".to_string(), |n| n.to_string_lossy().into_owned())
}
