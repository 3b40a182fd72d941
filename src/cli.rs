//! Command-line flags (clap) and their translation into validated settings. Every command
//! returns the library's `Error`; `main` maps it to a message and an exit code.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::analyses;
use crate::error::{Error, Result};
use crate::report::{Output, StagedDir};
use crate::run;

#[derive(Debug, Parser)]
#[command(
    name = "dlg-analyze",
    version,
    about = "Train flat DIAL on the Dungeon Lever Game family and report the gradients that reach the communication channel"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train one run of an analysis and write its run directory
    /// (config.toml, epochs.csv, grad_steps.csv, probe_trials.csv, checkpoints.csv, run.json).
    Train {
        /// A named analysis (see `dlg-analyze analyses`) or a path to a TOML file.
        analysis: String,
        /// Seed of every random draw (overrides the analysis).
        #[arg(long)]
        seed: Option<u64>,
        /// Number of training epochs (overrides the analysis).
        #[arg(long)]
        epochs: Option<usize>,
        /// Routing of message gradients: correct, or paper (the reference code's final-state
        /// routing, docs/reference-code.md §9.1) (overrides the analysis).
        #[arg(long)]
        routing: Option<String>,
        /// Run directory (default: `reports/train/<analysis>-seed<N>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing run directory (only one that `train` made).
        #[arg(long)]
        force: bool,
        /// Train even if the run's estimated memory exceeds the memory available.
        #[arg(long)]
        no_memory_check: bool,
        /// No progress bar, only the final summary line.
        #[arg(long)]
        quiet: bool,
        /// Override a config value, KEY=VALUE with a TOML value (repeatable; applied after
        /// --seed and --epochs): e.g. `--set model.hidden=64 --set train.stop_at_success=0.95`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// List the named analyses.
    Analyses,
    /// Check a report's headline statistics (DIR/summary.json) against a regression baseline
    /// (fixtures/regression/*.json: statistic -> value and tolerance). Prints a table; exits
    /// 0 when every statistic holds, 1 when any drifted, 2 on bad input.
    Check {
        /// The baseline JSON file.
        baseline: PathBuf,
        /// The report directory.
        dir: PathBuf,
        /// Also write the result as JUnit XML (one test case per statistic).
        #[arg(long, value_name = "FILE")]
        junit: Option<PathBuf>,
    },
    /// The Hypothesis-4 report (paper section 5.4, Figures 4-6, Table 2): flat DIAL on `dlg`
    /// and `waiting` over seeds, the gradients reaching every message, a computed verdict.
    /// Settings: analyses/hypothesis4.toml.
    Hypothesis4 {
        /// Number of seeds [default: from the analysis, 10].
        #[arg(long)]
        seeds: Option<usize>,
        /// Training epochs of the DLG runs [default: from the analysis, 3000]; checkpoints
        /// beyond it are dropped and the last epoch is probed.
        #[arg(long)]
        epochs: Option<usize>,
        /// Small networks, few epochs, 2 seeds (about a minute; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Routing of the DLG message gradients: correct, paper or both.
        #[arg(long, default_value = "both")]
        routing: String,
        /// Report directory [default: reports/hypothesis4, or reports/hypothesis4-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The gradient-flow report (paper section 5.4, Hypothesis 4's mechanism): flat DIAL on
    /// `dlg` and `waiting`; each message gradient split by the lag of its TD error, the TD
    /// errors per step, the receiver's hidden-state Jacobian, a computed verdict.
    /// Settings: analyses/gradflow.toml.
    Gradflow {
        /// Number of seeds [default: from the analysis].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (under a minute and a half; for CI).
        #[arg(long)]
        quick: bool,
        /// Report directory [default: reports/gradflow, or reports/gradflow-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The Hypothesis-2 report (paper sections 4.2.2, 5.2): RIAL with imitation of the expert's
    /// actions and messages on `dlg` over seeds; learning curve against the naive baseline and
    /// the oracle, what the messages say about the lever. Settings: analyses/hypothesis2.toml.
    Hypothesis2(ImitationArgs),
    /// The Hypothesis-3 report (paper sections 4.2.3, 5.3): DIAL with imitation of the expert's
    /// actions only on `dlg` over seeds; success, the lever-message mutual information per
    /// evaluation, and a naive "pull on arrival" solution named from the data.
    /// Settings: analyses/hypothesis3.toml.
    Hypothesis3(ImitationArgs),
    /// The Table-3 report (paper section 5.5): hierarchical DIAL on the hierarchical DLG, its
    /// halves trained alone, flat DIAL on the DLG as baseline; learning curves, the gradients at
    /// the meta-controller's channel, the learned goals, a computed verdict.
    /// Settings: analyses/hierarchy.toml.
    Hierarchy {
        /// Number of seeds [default: from the analysis, 5].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (well under 90 s; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Schedule of the combined runs: lower-first (docs/reference-code.md §6.4), fixed, or both
        /// [default: the analysis's `combined.train.schedule`].
        #[arg(long)]
        schedule: Option<String>,
        /// Train only these series (comma-separated: upper, lower, combined, flat-dlg)
        /// [default: all].
        #[arg(long, value_delimiter = ',')]
        series: Vec<String>,
        /// Report directory [default: reports/hierarchy, or reports/hierarchy-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// Time full training epochs (rollout, target, backward, probes, update) at several network
    /// sizes, each against the time of plain matrix multiplies of the same FLOPs.
    Bench {
        /// Games to time (named analyses).
        #[arg(long, value_delimiter = ',', default_value = "dlg,waiting")]
        games: Vec<String>,
        /// Hidden sizes.
        #[arg(long, value_delimiter = ',', default_value = "64,128,512")]
        hidden: Vec<usize>,
        /// Recurrent cell: lstm or gru.
        #[arg(long, default_value = "lstm")]
        rnn: String,
        /// Trials per batch.
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Timed epochs per configuration (after 3 warm-up epochs).
        #[arg(long, default_value_t = 30)]
        epochs: usize,
        /// Kernels: fused (model::fused), tensor-ops (plain candle ops), or both.
        #[arg(long, value_delimiter = ',', default_value = "fused,tensor-ops")]
        kernels: Vec<String>,
        /// Also measure the throughput of 2 independent single-threaded runs at once against
        /// one (dlg, the first hidden size).
        #[arg(long)]
        scaling: bool,
    },
    /// The Hypothesis-1 report (paper section 5.1, Table 1): RNN size x layers x seeds on the
    /// derived games no-limit, memory and waiting; the fastest and the smallest configuration
    /// reaching 95 % test success in every seed. Settings: analyses/hypothesis1.toml. Runs
    /// already finished in the runs directory are skipped (resume); run directories are never
    /// replaced.
    Hypothesis1 {
        /// Number of seeds [default: from the analysis, 3].
        #[arg(long)]
        seeds: Option<usize>,
        /// Tiny grid, few epochs, 2 seeds (well under a minute; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Runs directory, one run directory per cell plus sweep.toml
        /// [default: reports/hypothesis1-runs, or reports/hypothesis1-quick-runs].
        #[arg(long)]
        runs: Option<PathBuf>,
        /// Report directory [default: reports/hypothesis1, or reports/hypothesis1-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not train: write one `dlg-analyze train ...` command per unfinished run to FILE
        /// (for a Slurm job array or GNU parallel), then merge with `dlg-analyze collect`.
        #[arg(long, value_name = "FILE")]
        emit_jobs: Option<PathBuf>,
        /// Remove claims left in the runs directory by processes of this machine that no
        /// longer run, and train those runs (by default they are reported and skipped).
        #[arg(long)]
        clear_stale_claims: bool,
        /// Train even if the runs' estimated memory exceeds the memory available.
        #[arg(long)]
        no_memory_check: bool,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The switch riddle of the DIAL paper as a sanity benchmark of the DIAL engine: n = 3 and
    /// n = 4 over seeds, reward normalised by the oracle against epochs, the published DIAL
    /// curve and the no-communication floor beside it, a computed verdict.
    /// Settings: analyses/switch-report.toml, analyses/switch.toml, analyses/switch-4.toml.
    Switch {
        /// Number of seeds [default: from the settings, 5].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (well under a minute; for CI).
        #[arg(long)]
        quick: bool,
        /// Numbers of prisoners to run: 3, 4 or both.
        #[arg(long, value_delimiter = ',', default_value = "3,4")]
        agents: Vec<usize>,
        /// Report directory [default: reports/switch, or reports/switch-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// Build a sweep's report from the finished run directories in DIR (made by
    /// `hypothesis1 --emit-jobs` and the emitted commands); missing runs are listed as such.
    Collect {
        /// The runs directory (holds sweep.toml).
        dir: PathBuf,
        /// Report directory [default: reports/hypothesis1, or reports/hypothesis1-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an earlier report of this command (never any other directory), once the new
        /// one is complete.
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        force: bool,
    },
    /// Figures 5 and 6, the learning curves and (from per-trial records) Figure 4 of any run
    /// directories made by `dlg-analyze train`, grouped into series: each series is the mean
    /// over its runs with a band, each figure a PNG with its CSV. Nothing is trained.
    Figures {
        /// Run directories (`config.toml`, `epochs.csv`, `run.json`, and `checkpoints.csv`,
        /// `probe_trials.csv` where the run had checkpoints); a damaged one stops the command.
        #[arg(required = true, value_name = "RUN_DIR")]
        runs: Vec<PathBuf>,
        /// Series NAME takes the run directories whose name, path or absolute path matches GLOB
        /// (repeatable; the first matching label wins). Runs no label takes form series named
        /// after their directory without its trailing `-seed<N>` (else game and cell).
        #[arg(long = "label", value_name = "NAME=GLOB")]
        labels: Vec<String>,
        /// Figures directory.
        #[arg(long, default_value = "reports/figures")]
        out: PathBuf,
        /// Replace an earlier output of this command (never any other directory), once the new
        /// one is complete; `--force false` stops instead of touching it.
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        force: bool,
    },
}

/// The flags of `hypothesis2` and `hypothesis3`.
#[derive(Debug, Args)]
pub struct ImitationArgs {
    /// Number of seeds [default: from the analysis].
    #[arg(long)]
    seeds: Option<usize>,
    /// Small network, few epochs, 2 seeds (well under a minute; for CI and a first look).
    #[arg(long)]
    quick: bool,
    /// Report directory [default: `reports/<name>`, or `reports/<name>-quick`].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    flags: ReportFlags,
}

/// The flags every report command shares.
#[derive(Debug, Args)]
pub struct ReportFlags {
    /// Parallel runs (each single-threaded); 0 = one per core.
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Replace an earlier report of this command (never any other directory), once the new
    /// one is complete; `--force false` stops instead of touching it.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    force: bool,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
    /// Also write the report's headline statistics with tolerances as a regression baseline
    /// to this file (used for `fixtures/regression/<name>-quick.json`).
    #[arg(long)]
    write_baseline: Option<PathBuf>,
}

/// `reports/<name>`, or `reports/<name>-quick` for a `--quick` report.
fn default_report_dir(name: &str, quick: bool) -> PathBuf {
    PathBuf::from(format!(
        "reports/{name}{}",
        if quick { "-quick" } else { "" }
    ))
}

/// `--write-baseline FILE`: the report's regression baseline, written only when asked for.
fn save_baseline(path: Option<PathBuf>, json: impl FnOnce() -> String) -> Result<()> {
    if let Some(path) = path {
        crate::report::write_file(&path, json().as_bytes())?;
        println!("wrote regression baseline {}", path.display());
    }
    Ok(())
}

/// The end of a report command: its verdict, and where it went.
fn print_report(verdict: &[String], out: &std::path::Path, seconds: f64, contents: &str) {
    for p in verdict {
        println!("{p}\n");
    }
    println!("wrote {} in {seconds:.0} s ({contents})", out.display());
}

fn run_imitation_report(
    h: crate::experiments::imitation::Hypothesis,
    a: ImitationArgs,
) -> Result<()> {
    use crate::experiments::imitation::{baseline_json, run_imitation, ImitationOptions};
    let opts = ImitationOptions {
        seeds: a.seeds,
        quick: a.quick,
        out: a
            .out
            .unwrap_or_else(|| default_report_dir(h.name(), a.quick)),
        jobs: a.flags.jobs,
        force: a.flags.force,
        quiet: a.flags.quiet,
    };
    let summary = run_imitation(h, &opts)?;
    save_baseline(a.flags.write_baseline, || baseline_json(&summary))?;
    print_report(
        &summary.verdict,
        &opts.out,
        summary.wall_seconds,
        "index.md, figures, tables, summary.json",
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

/// A progress bar over `len` epochs, hidden when quiet.
pub fn progress_bar(len: u64, quiet: bool, label: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>14} [{bar:30}] {pos}/{len} epochs {elapsed_precise} eta {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train {
            analysis,
            seed,
            epochs,
            routing,
            out,
            force,
            no_memory_check,
            quiet,
            set,
        } => {
            let (name, mut cfg) = analyses::load(&analysis)?;
            if let Some(r) = routing {
                cfg.train.routing = crate::config::Routing::from_name(&r).ok_or_else(|| {
                    Error::config("--routing", format!("must be correct or paper, not `{r}`"))
                })?;
            }
            if let Some(s) = seed {
                cfg.seed = s;
            }
            if let Some(e) = epochs {
                cfg.epochs = e;
                cfg.probe.checkpoints.retain(|&c| c <= e);
            }
            let cfg = cfg.with_overrides(&set)?;
            cfg.validate()?;
            let dir = out.unwrap_or_else(|| {
                PathBuf::from("reports/train").join(format!("{name}-seed{}", cfg.seed))
            });
            // Everything that could refuse the run is checked before training: the output
            // (staged now, so a bad or long name fails here), the memory, another writer.
            let staged = StagedDir::new(&dir, Output::Run, force)?;
            if !no_memory_check {
                run::check_memory(&cfg, 1, &dir, "--no-memory-check")?;
            }
            let claim = claim_run(&dir)?;
            let pb = progress_bar(cfg.epochs as u64, quiet, &name);
            let result = run::train(&cfg, &mut |row| {
                pb.inc(1);
                if let Some(t) = row.test_success {
                    pb.set_message(format!("test {t:.3}"));
                }
            })?;
            pb.finish_and_clear();
            run::write_run_files(staged.path(), &name, &result)?;
            staged.commit()?;
            drop(claim);
            let info = run::run_info(&name, &result);
            println!(
                "{name} seed {}: {} epochs in {:.1} s ({:.1} epochs/s); final test success {}; first epoch with test success >= 0.95: {}; wrote {}",
                cfg.seed,
                result.epochs.len(),
                result.wall_seconds,
                info.epochs_per_second,
                info.final_test_success.map_or("-".into(), |v| format!("{v:.3}")),
                info.first_epoch_test_success_095.map_or("never".into(), |e| e.to_string()),
                dir.display()
            );
            Ok(())
        }
        Command::Bench {
            games,
            hidden,
            rnn,
            batch,
            epochs,
            kernels,
            scaling,
        } => {
            let rnn = match rnn.as_str() {
                "lstm" => crate::model::RnnKind::Lstm,
                "gru" => crate::model::RnnKind::Gru,
                other => {
                    return Err(Error::config(
                        "--rnn",
                        format!("must be lstm or gru, not `{other}`"),
                    ))
                }
            };
            if epochs == 0 {
                return Err(Error::config("--epochs", "must be at least 1"));
            }
            let kernels = kernels
                .iter()
                .map(|k| match k.as_str() {
                    "fused" => Ok(true),
                    "tensor-ops" => Ok(false),
                    other => Err(Error::config(
                        "--kernels",
                        format!("must be fused and/or tensor-ops, not `{other}`"),
                    )),
                })
                .collect::<Result<Vec<_>>>()?;
            let opts = crate::bench::BenchOptions {
                games,
                hidden,
                rnn,
                batch,
                epochs,
                kernels,
            };
            let rows = crate::bench::bench_table(&opts, &mut |row| {
                eprintln!(
                    "{} {} hidden {}: {:.2} ms/epoch",
                    row.game, row.kernels, row.hidden, row.ms_per_epoch
                )
            })?;
            println!("threads per run: {}", candle_core::utils::get_num_threads());
            print!("{}", crate::bench::markdown(&rows));
            if scaling {
                let h = opts.hidden[0];
                let cfg = crate::bench::bench_config("dlg", h, &opts, opts.kernels[0])?;
                let (one, two) = crate::bench::scaling(&cfg, 2, epochs.max(20))?;
                println!(
                    "scaling (dlg, hidden {h}): 1 run {one:.1} epochs/s, 2 runs at once {two:.1} epochs/s in all: {:.2}x",
                    two / one
                );
            }
            Ok(())
        }
        Command::Hypothesis4 {
            seeds,
            epochs,
            quick,
            routing,
            out,
            flags,
        } => {
            use crate::experiments::hypothesis4::{run_hypothesis4, H4Options, RoutingChoice};
            let opts = H4Options {
                seeds,
                epochs,
                quick,
                routing: RoutingChoice::parse(&routing)?,
                out: out.unwrap_or_else(|| default_report_dir("hypothesis4", quick)),
                jobs: flags.jobs,
                force: flags.force,
                quiet: flags.quiet,
            };
            let summary = run_hypothesis4(&opts)?;
            save_baseline(flags.write_baseline, || {
                crate::experiments::hypothesis4::baseline_json(&summary)
            })?;
            print_report(
                &summary.verdict,
                &opts.out,
                summary.wall_seconds,
                "index.md, figures, tables, summary.json",
            );
            Ok(())
        }
        Command::Gradflow {
            seeds,
            quick,
            out,
            flags,
        } => {
            use crate::experiments::gradflow::{baseline_json, run_gradflow, GradflowOptions};
            let opts = GradflowOptions {
                seeds,
                quick,
                out: out.unwrap_or_else(|| default_report_dir("gradflow", quick)),
                jobs: flags.jobs,
                force: flags.force,
                quiet: flags.quiet,
            };
            let summary = run_gradflow(&opts)?;
            save_baseline(flags.write_baseline, || baseline_json(&summary))?;
            print_report(
                &summary.verdict,
                &opts.out,
                summary.wall_seconds,
                "index.md, figures, tables, summary.json",
            );
            Ok(())
        }
        Command::Switch {
            seeds,
            quick,
            agents,
            out,
            flags,
        } => {
            use crate::experiments::switch::{baseline_json, run_switch, SwitchOptions};
            let opts = SwitchOptions {
                seeds,
                quick,
                agents,
                out: out.unwrap_or_else(|| default_report_dir("switch", quick)),
                jobs: flags.jobs,
                force: flags.force,
                quiet: flags.quiet,
            };
            let summary = run_switch(&opts)?;
            save_baseline(flags.write_baseline, || baseline_json(&summary))?;
            print_report(
                &summary.verdict,
                &opts.out,
                summary.wall_seconds,
                "index.md, figure, tables, summary.json",
            );
            Ok(())
        }
        Command::Hypothesis2(a) => {
            run_imitation_report(crate::experiments::imitation::Hypothesis::Two, a)
        }
        Command::Hypothesis3(a) => {
            run_imitation_report(crate::experiments::imitation::Hypothesis::Three, a)
        }
        Command::Hierarchy {
            seeds,
            quick,
            schedule,
            series,
            out,
            flags,
        } => {
            use crate::experiments::hierarchy::{
                baseline_json, run_hierarchy, HierarchyOptions, ScheduleChoice,
            };
            let opts = HierarchyOptions {
                seeds,
                quick,
                schedule: schedule.as_deref().map(ScheduleChoice::parse).transpose()?,
                series,
                out: out.unwrap_or_else(|| default_report_dir("hierarchy", quick)),
                jobs: flags.jobs,
                force: flags.force,
                quiet: flags.quiet,
            };
            let summary = run_hierarchy(&opts)?;
            save_baseline(flags.write_baseline, || baseline_json(&summary))?;
            print_report(
                &summary.verdict,
                &opts.out,
                summary.wall_seconds,
                "index.md, figures, tables, summary.json",
            );
            Ok(())
        }
        Command::Check {
            baseline,
            dir,
            junit,
        } => {
            let rows = crate::check::check_dir(&baseline, &dir)?;
            print!("{}", crate::check::render_table(&rows));
            if let Some(path) = junit {
                let suite = format!("dlg-analyze check {}", baseline.display());
                crate::report::write_file(path, crate::check::junit_xml(&rows, &suite).as_bytes())?;
            }
            let drift: Vec<&str> = rows
                .iter()
                .filter(|r| !r.ok)
                .map(|r| r.statistic.as_str())
                .collect();
            if drift.is_empty() {
                Ok(())
            } else {
                Err(Error::Other(format!(
                    "{} statistic(s) drifted from {}: {}",
                    drift.len(),
                    baseline.display(),
                    drift.join(", ")
                )))
            }
        }
        Command::Analyses => {
            for (name, text) in analyses::TRAINING {
                println!("{name:<10} {}", analyses::describe(text));
            }
            Ok(())
        }
        Command::Hypothesis1 {
            seeds,
            quick,
            runs,
            out,
            emit_jobs,
            clear_stale_claims,
            no_memory_check,
            flags,
        } => {
            use crate::experiments::hypothesis1::{self as h1, H1Options, H1Outcome};
            let opts = H1Options {
                seeds,
                quick,
                runs: runs.unwrap_or_else(|| h1::default_runs(quick)),
                out: out.unwrap_or_else(|| default_report_dir("hypothesis1", quick)),
                jobs: flags.jobs,
                emit_jobs,
                force: flags.force,
                quiet: flags.quiet,
                clear_stale_claims,
                memory_check: !no_memory_check,
            };
            let start = std::time::Instant::now();
            match h1::run_hypothesis1(&opts)? {
                H1Outcome::Emitted {
                    file,
                    written,
                    finished,
                } => {
                    println!(
                        "wrote {written} commands to {} ({finished} runs already finished in {}); run them, then: dlg-analyze collect {}",
                        file.display(),
                        opts.runs.display(),
                        opts.runs.display()
                    );
                }
                H1Outcome::Report(summary) => {
                    save_baseline(flags.write_baseline, || h1::baseline_json(&summary))?;
                    print_h1(&summary, &opts.out, start.elapsed().as_secs_f64());
                }
            }
            Ok(())
        }
        Command::Collect { dir, out, force } => {
            use crate::experiments::hypothesis1 as h1;
            let start = std::time::Instant::now();
            if !dir.is_dir() {
                return Err(Error::config(
                    "DIR",
                    format!(
                        "`{}` does not exist or is no directory; must be the runs directory of a sweep (made by `dlg-analyze hypothesis1`)",
                        dir.display()
                    ),
                ));
            }
            let quick = h1::read_manifest(&dir)?.quick;
            let out = out.unwrap_or_else(|| default_report_dir("hypothesis1", quick));
            let summary = h1::collect(&dir, &out, force)?;
            print_h1(&summary, &out, start.elapsed().as_secs_f64());
            Ok(())
        }
        Command::Figures {
            runs,
            labels,
            out,
            force,
        } => {
            use crate::experiments::figures::{figures, FiguresOptions};
            let s = figures(&FiguresOptions {
                runs,
                labels,
                out,
                force,
            })?;
            for n in &s.notes {
                eprintln!("note: {n}");
            }
            let series: Vec<String> = s
                .series
                .iter()
                .map(|x| match x.runs.len() {
                    1 => format!("{} (1 run)", x.name),
                    k => format!("{} ({k} runs)", x.name),
                })
                .collect();
            println!(
                "wrote {} (index.md, {}.png/.csv) for {}",
                s.out.display(),
                s.figures.join(", "),
                series.join(", ")
            );
            Ok(())
        }
    }
}

fn print_h1(s: &crate::experiments::hypothesis1::Summary, out: &std::path::Path, secs: f64) {
    for p in &s.verdict {
        println!("{p}\n");
    }
    for d in &s.runs_damaged {
        eprintln!("damaged run {}: {}", d.run, d.reason);
    }
    println!(
        "wrote {} in {secs:.0} s from {} of {} runs{} (index.md, table1.csv, curves, summary.json)",
        out.display(),
        s.runs_done,
        s.runs_expected,
        if s.runs_damaged.is_empty() {
            String::new()
        } else {
            format!("; {} damaged, not counted", s.runs_damaged.len())
        }
    );
}
