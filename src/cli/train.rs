//! `dlg-analyze train`: one run of a named analysis or a TOML file, flat or hierarchical,
//! into its run directory.

use std::path::PathBuf;

use clap::Args;

use crate::analyses;
use crate::error::{Error, Result};
use crate::progress::{Progress, RunProgress};
use crate::report::tensorboard::RunEvents;
use crate::report::{Output, StagedDir};
use crate::run;

/// The flags of `train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A named analysis (see `dlg-analyze analyses`) or a path to a TOML file.
    pub analysis: String,
    /// Seed of every random draw (overrides the analysis).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of training epochs (overrides the analysis).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Routing of message gradients: correct, or paper (the reference code's final-state
    /// routing, docs/reference-code.md §9.1) (overrides the analysis).
    #[arg(long, value_enum)]
    pub routing: Option<crate::config::Routing>,
    /// Run directory (default: `reports/train/<analysis>-seed<N>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing run directory (only one that `train` made).
    #[arg(long)]
    pub force: bool,
    /// Train even if the run's estimated memory exceeds the memory available.
    #[arg(long)]
    pub no_memory_check: bool,
    /// No progress, only the final summary line (the same as `--progress none`).
    #[arg(long)]
    pub quiet: bool,
    /// Progress on stderr: bars, lines (one about every 30 s, for logs), none, or auto
    /// (bars on a terminal, else lines).
    #[arg(long, value_enum, default_value_t = Progress::Auto)]
    pub progress: Progress,
    /// Write a TensorBoard event file as the run trains (test success, TD loss, the message
    /// gradients) into DIR/<run directory's name>/: `tensorboard --logdir DIR`.
    #[arg(long, value_name = "DIR")]
    pub tensorboard: Option<PathBuf>,
    /// Override a config value, KEY=VALUE with a TOML value (repeatable; applied after
    /// --seed and --epochs): e.g. `--set model.hidden=64 --set train.stop_at_success=0.95`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// `dlg-analyze train`: everything that could refuse the run is checked before training.
pub fn command(a: TrainArgs) -> Result<()> {
    let progress = a.progress.unless_quiet(a.quiet);
    let hierarchical =
        std::fs::read_to_string(&a.analysis).is_ok_and(|t| run::is_hierarchy_toml(&t));
    if hierarchical {
        if a.routing.is_some() {
            return Err(Error::config(
                "--routing",
                "applies to flat runs only; a hierarchical run routes its gradients correctly",
            ));
        }
        return train_hierarchy(&a, progress);
    }
    if let Some(note) = analyses::local_copy_note(&a.analysis, None, "") {
        eprintln!("{note}");
    }
    let (name, mut cfg) = analyses::load(&a.analysis)?;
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
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports/train").join(format!("{name}-seed{}", cfg.seed)));
    // Everything that could refuse the run is checked before training: the output
    // (staged now, so a bad or long name fails here), the memory, another writer.
    let staged = StagedDir::new(&dir, Output::Run, a.force)?;
    if !a.no_memory_check {
        run::check_memory(&cfg, 1, &dir, "--no-memory-check")?;
    }
    let claim = claim_run(&dir)?;
    let mut pb = RunProgress::single(progress, &name, cfg.epochs);
    let mut events = RunEvents::open(a.tensorboard.as_deref(), &run_name(&dir))?;
    let result = run::train(&cfg, &mut |row| {
        events.epoch(row.stats.epoch, &run::epoch_scalars(row));
        pb.tick(row.test_success)
    })?;
    pb.finish(true);
    events.close()?;
    run::write_run_files(staged.path(), &name, &result)?;
    staged.commit()?;
    drop(claim);
    let info = run::run_info(&name, &result);
    println!(
        "{name} seed {}: {} epochs in {:.1} s (the epochs themselves {:.1} s, {:.1} epochs/s; see run.json's seconds); final test success {}; first epoch with test success >= 0.95: {}; wrote {}",
        cfg.seed,
        result.epochs.len(),
        result.wall_seconds,
        result.seconds.epochs,
        info.epochs_per_second,
        info.final_test_success.map_or("-".into(), |v| format!("{v:.3}")),
        info.first_epoch_test_success_095.map_or("never".into(), |e| e.to_string()),
        dir.display()
    );
    Ok(())
}

/// Claim the run directory `dir` for this process: refused while another live process trains
/// it; a claim left by a dead process of this machine is taken over (with a note).
fn claim_run(dir: &std::path::Path) -> Result<run::Claim> {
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
                    "note: removed the stale claim `{}` of {info}, which no longer runs",
                    path.display()
                );
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    Err(Error::refused(dir, "its claim file keeps reappearing"))
}

/// `dlg-analyze train FILE` for a hierarchical config (`[upper]`, `[lower]`): the same steps
/// as a flat run, with `learn::hierarchy`.
fn train_hierarchy(a: &TrainArgs, progress: Progress) -> Result<()> {
    let path = a.analysis.as_str();
    let file = std::path::Path::new(path);
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    let name = file
        .file_stem()
        .map_or("run".to_string(), |s| s.to_string_lossy().into_owned());
    let mut cfg = crate::config::HierarchyConfig::from_toml(&text, path)?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(e) = a.epochs {
        cfg.epochs = e;
        cfg.probe.checkpoints.retain(|&c| c <= e);
    }
    let cfg = crate::config::with_sets(&cfg, &a.set)?;
    cfg.validate()?;
    let _ = a.no_memory_check; // no memory estimate for hierarchical runs: they are small
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports/train").join(format!("{name}-seed{}", cfg.seed)));
    let staged = StagedDir::new(&dir, Output::Run, a.force)?;
    let claim = claim_run(&dir)?;
    let mut pb = RunProgress::single(progress, &name, cfg.epochs);
    let mut events = RunEvents::open(a.tensorboard.as_deref(), &run_name(&dir))?;
    let r = crate::learn::hierarchy::train(&cfg, &mut |row| {
        events.epoch(row.stats.epoch, &run::hierarchy_scalars(row));
        pb.tick(row.test.map(|t| t.0))
    })?;
    pb.finish(true);
    events.close()?;
    run::write_hierarchy_run_files(staged.path(), &name, &r)?;
    staged.commit()?;
    drop(claim);
    println!(
        "{name} seed {} (hierarchical): {} epochs in {:.1} s; final test success {}; wrote {}",
        cfg.seed,
        r.epochs.len(),
        r.wall_seconds,
        r.epochs
            .iter()
            .rev()
            .find_map(|e| e.test)
            .map_or("-".into(), |t| format!("{:.3}", t.0)),
        dir.display()
    );
    Ok(())
}

/// The run's name under `--tensorboard DIR`: its run directory's.
fn run_name(dir: &std::path::Path) -> String {
    dir.file_name()
        .map_or("run".to_string(), |n| n.to_string_lossy().into_owned())
}
