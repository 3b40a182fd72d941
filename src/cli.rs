//! Command-line flags (clap) and their translation into validated settings. Every command
//! returns the library's `Error`; `main` maps it to a message and an exit code.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::analyses;
use crate::error::{Error, Result};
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
        /// routing, spec 9.1) (overrides the analysis).
        #[arg(long)]
        routing: Option<String>,
        /// Run directory [default: reports/train/<analysis>-seed<N>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an existing run directory.
        #[arg(long)]
        force: bool,
        /// No progress bar, only the final summary line.
        #[arg(long)]
        quiet: bool,
    },
    /// List the named analyses.
    Analyses,
    /// The Hypothesis-4 report (paper section 5.4, Figures 4-6, Table 2): flat DIAL on `dlg`
    /// and `waiting` over seeds, the gradients reaching every message, a computed verdict.
    /// Settings: analyses/hypothesis4.toml.
    Hypothesis4 {
        /// Number of seeds [default: from the analysis, 5].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (about a minute; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Routing of the DLG message gradients: correct, paper or both.
        #[arg(long, default_value = "both")]
        routing: String,
        /// Report directory [default: reports/hypothesis4, or reports/hypothesis4-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Parallel runs (each single-threaded); 0 = one per core.
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Replace an existing report, once the new one is complete; `--force false` stops
        /// instead of touching it.
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        force: bool,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Also write the report's headline statistics with tolerances as a regression
        /// baseline to this file (used for fixtures/regression/hypothesis4-quick.json).
        #[arg(long)]
        write_baseline: Option<PathBuf>,
    },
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
        /// Schedule of the combined runs: lower-first (spec 6.4), fixed, or both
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
        /// Parallel runs (each single-threaded); 0 = one per core.
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Replace an existing report, once the new one is complete; `--force false` stops
        /// instead of touching it.
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        force: bool,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Also write the report's headline statistics with tolerances as a regression
        /// baseline to this file (used for fixtures/regression/hierarchy-quick.json).
        #[arg(long)]
        write_baseline: Option<PathBuf>,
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
    },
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
            quiet,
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
            cfg.validate()?;
            let dir = out.unwrap_or_else(|| {
                PathBuf::from("reports/train").join(format!("{name}-seed{}", cfg.seed))
            });
            if dir.exists() && !force {
                return Err(Error::Exists { path: dir });
            }
            let pb = progress_bar(cfg.epochs as u64, quiet, &name);
            let result = run::train(&cfg, &mut |row| {
                pb.inc(1);
                if let Some(t) = row.test_success {
                    pb.set_message(format!("test {t:.3}"));
                }
            })?;
            pb.finish_and_clear();
            run::write_run(&dir, &name, &result, force)?;
            let info = run::run_info(&name, &result);
            println!(
                "{name} seed {}: {} epochs in {:.1} s ({:.1} epochs/s); final test success {}; first epoch with test success >= 0.95: {}; wrote {}",
                cfg.seed,
                cfg.epochs,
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
            let mut rows = Vec::new();
            for g in &games {
                for &h in &hidden {
                    let (_, mut cfg) = analyses::load(g)?;
                    cfg.model.hidden = h;
                    cfg.model.rnn = rnn;
                    cfg.model.layers = 1;
                    cfg.batch = batch;
                    cfg.validate()?;
                    let row = crate::bench::bench_epoch(&cfg, 3, epochs)?;
                    eprintln!("{g} hidden {h}: {:.2} ms/epoch", row.ms_per_epoch);
                    rows.push(row);
                }
            }
            println!("threads per run: {}", candle_core::utils::get_num_threads());
            print!("{}", crate::bench::markdown(&rows));
            Ok(())
        }
        Command::Hypothesis4 {
            seeds,
            quick,
            routing,
            out,
            jobs,
            force,
            quiet,
            write_baseline,
        } => {
            use crate::experiments::hypothesis4::{run_hypothesis4, H4Options, RoutingChoice};
            let opts = H4Options {
                seeds,
                quick,
                routing: RoutingChoice::parse(&routing)?,
                out: out.unwrap_or_else(|| {
                    PathBuf::from(if quick {
                        "reports/hypothesis4-quick"
                    } else {
                        "reports/hypothesis4"
                    })
                }),
                jobs,
                force,
                quiet,
            };
            let summary = run_hypothesis4(&opts)?;
            if let Some(path) = write_baseline {
                let text = crate::experiments::hypothesis4::baseline_json(&summary);
                crate::report::write_file(&path, text.as_bytes())?;
                println!("wrote regression baseline {}", path.display());
            }
            for p in &summary.verdict {
                println!("{p}\n");
            }
            println!(
                "wrote {} in {:.0} s (index.md, figures, tables, summary.json)",
                opts.out.display(),
                summary.wall_seconds
            );
            Ok(())
        }
        Command::Hierarchy {
            seeds,
            quick,
            schedule,
            series,
            out,
            jobs,
            force,
            quiet,
            write_baseline,
        } => {
            use crate::experiments::hierarchy::{
                baseline_json, run_hierarchy, HierarchyOptions, ScheduleChoice,
            };
            let opts = HierarchyOptions {
                seeds,
                quick,
                schedule: schedule.as_deref().map(ScheduleChoice::parse).transpose()?,
                series,
                out: out.unwrap_or_else(|| {
                    PathBuf::from(if quick {
                        "reports/hierarchy-quick"
                    } else {
                        "reports/hierarchy"
                    })
                }),
                jobs,
                force,
                quiet,
            };
            let summary = run_hierarchy(&opts)?;
            if let Some(path) = write_baseline {
                crate::report::write_file(&path, baseline_json(&summary).as_bytes())?;
                println!("wrote regression baseline {}", path.display());
            }
            for p in &summary.verdict {
                println!("{p}\n");
            }
            println!(
                "wrote {} in {:.0} s (index.md, figures, tables, summary.json)",
                opts.out.display(),
                summary.wall_seconds
            );
            Ok(())
        }
        Command::Analyses => {
            for (name, text) in analyses::TRAINING {
                println!("{name:<10} {}", analyses::describe(text));
            }
            Ok(())
        }
    }
}
