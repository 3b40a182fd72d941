//! Command-line flags (clap) and their translation into validated settings. Every command
//! returns the library's `Error`; `main` maps it to a message and an exit code.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

mod reports;
mod sensitivity;
mod train;

use crate::analyses;
use crate::error::{Error, Result};
use crate::progress::Progress;
use reports::{default_report_dir, report_from_runs};
use reports::{finished, imitation_command, print_h1, report_command, save_baseline};
use sensitivity::{sensitivity_command, SensitivityArgs};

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
    /// Exits 3 when the run diverges (its loss, gradients or parameters became non-finite):
    /// the run directory records it as diverged.
    Train(train::TrainArgs),
    /// List the named analyses and the reports' built-in settings; with NAME, print one of
    /// them (a copy to edit for `train FILE` or a report's `--config FILE`).
    Analyses {
        /// A named analysis or a report's settings (e.g. `dlg`, `hypothesis4`).
        name: Option<String>,
    },
    /// Check measured statistics against a regression baseline (fixtures/regression/*.json:
    /// statistic -> value and tolerance): a report's headline (DIR/summary.json), or the mean
    /// over `train` run directories (final test success, final evaluation, first epoch at
    /// 0.95 test success, the probe's gradients per checkpoint). Prints a table; exits 0 when
    /// every statistic holds, 1 when any drifted, 2 on bad input (a baseline that is empty,
    /// unreadable or repeats a key) or a damaged run directory, 3 when a run diverged.
    /// With --write-baseline FILE, writes the baseline of DIR... instead.
    #[command(
        override_usage = "dlg-analyze check [--junit FILE] BASELINE DIR...\n       dlg-analyze check --write-baseline FILE [--force] DIR..."
    )]
    Check {
        /// The baseline JSON file, then one report directory or one or more run directories
        /// (with --write-baseline: only the directories).
        #[arg(value_name = "BASELINE DIR", required = true, num_args = 1..)]
        paths: Vec<PathBuf>,
        /// Also write the result as JUnit XML (one test case per statistic).
        #[arg(long, value_name = "FILE")]
        junit: Option<PathBuf>,
        /// Do not check: write the directories' baseline to FILE, tolerances from the spread
        /// over seeds (the rule is in the file's `about`).
        #[arg(long, value_name = "FILE")]
        write_baseline: Option<PathBuf>,
        /// Replace an existing --write-baseline FILE, or a --junit FILE that `check` did not
        /// write.
        #[arg(long)]
        force: bool,
    },
    /// The Hypothesis-4 report (paper section 5.4, Figures 4-6, Table 2): flat DIAL on `dlg`
    /// and `waiting` over seeds, the gradients reaching every message, a computed verdict.
    /// Built-in settings (a copy is analyses/hypothesis4.toml; pass --config to use an edited one).
    Hypothesis4 {
        /// Number of seeds [default: from the analysis, 10].
        #[arg(long)]
        seeds: Option<usize>,
        /// Training epochs of the DLG runs [default: from the analysis, 3000]; checkpoints
        /// beyond it are dropped and the last epoch is probed.
        #[arg(long)]
        epochs: Option<usize>,
        /// Small networks, few epochs, 2 seeds (under half a minute on 2 cores; for CI and a
        /// first look).
        #[arg(long)]
        quick: bool,
        /// Routing of the DLG message gradients: correct, paper or both.
        #[arg(long, value_enum, default_value_t = crate::experiments::hypothesis4::RoutingChoice::Both)]
        routing: crate::experiments::hypothesis4::RoutingChoice,
        /// Built-in settings: `default` (analyses/hypothesis4.toml, GRU-128, minutes) or
        /// `paper` (analyses/hypothesis4-paper.toml: the paper's GRU-512 DLG with sign-SGD and
        /// RMSprop, the long-term test of its gradient script; hours on 2 cores).
        #[arg(long, value_enum, default_value_t = crate::experiments::hypothesis4::H4Settings::Default)]
        settings: crate::experiments::hypothesis4::H4Settings,
        /// Report directory [default: reports/hypothesis4 (reports/hypothesis4-paper with
        /// --settings paper), with -quick for --quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        plan: PlanFlags,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The gradient-flow report (paper section 5.4, Hypothesis 4's mechanism): flat DIAL on
    /// `dlg` and `waiting`; each message gradient split by the lag of its TD error, the TD
    /// errors per step, the receiver's hidden-state Jacobian, a computed verdict.
    /// Built-in settings (a copy is analyses/gradflow.toml; pass --config to use an edited one).
    Gradflow {
        /// Number of seeds [default: from the analysis].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (under half a minute on 2 cores; for CI).
        #[arg(long)]
        quick: bool,
        /// Report directory [default: reports/gradflow, or reports/gradflow-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        plan: PlanFlags,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The Hypothesis-2 report (paper sections 4.2.2, 5.2): RIAL with imitation of the expert's
    /// actions and messages on `dlg` over seeds; learning curve against the naive baseline and
    /// the oracle, what the messages say about the lever.
    /// Built-in settings (a copy is analyses/hypothesis2.toml; pass --config to use an edited one).
    Hypothesis2(ImitationArgs),
    /// The Hypothesis-3 report (paper sections 4.2.3, 5.3): DIAL with imitation of the expert's
    /// actions only on `dlg` over seeds; success, the lever-message mutual information per
    /// evaluation, and a naive "pull on arrival" solution named from the data.
    /// Built-in settings (a copy is analyses/hypothesis3.toml; pass --config to use an edited one).
    Hypothesis3(ImitationArgs),
    /// The Table-3 report (paper section 5.5): hierarchical DIAL on the hierarchical DLG, its
    /// halves trained alone, flat DIAL on the DLG as baseline; learning curves, the gradients at
    /// the meta-controller's channel, the learned goals, a computed verdict.
    /// Built-in settings (a copy is analyses/hierarchy.toml; pass --config to use an edited one).
    Hierarchy {
        /// Number of seeds [default: from the analysis, 5].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (seconds; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Schedule of the combined runs: lower-first (docs/reference-code.md §6.4), fixed, or both
        /// [default: the analysis's `combined.train.schedule`].
        #[arg(long, value_enum)]
        schedule: Option<crate::experiments::hierarchy::ScheduleChoice>,
        /// Train only these series (comma-separated: upper, lower, combined, flat-dlg)
        /// [default: all].
        #[arg(long, value_enum, value_delimiter = ',')]
        series: Vec<crate::experiments::hierarchy::SeriesId>,
        /// Report directory [default: reports/hierarchy, or reports/hierarchy-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        plan: PlanFlags,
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
        #[arg(long, value_enum, default_value_t = crate::model::RnnKind::Lstm)]
        rnn: crate::model::RnnKind,
        /// Recurrent layers (the switch riddle's network has 2).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=8))]
        layers: u64,
        /// Trials per batch.
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Timed epochs per configuration (after 3 warm-up epochs).
        #[arg(long, default_value_t = 30)]
        epochs: usize,
        /// Kernels: fused (model::fused), tensor-ops (plain candle ops), or both.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "fused,tensor-ops"
        )]
        kernels: Vec<crate::bench::StepKernels>,
        /// Also measure the throughput of 2 independent single-threaded runs at once against
        /// one (dlg, the first hidden size).
        #[arg(long)]
        scaling: bool,
    },
    /// The Hypothesis-1 report (paper section 5.1, Table 1): RNN size x layers x seeds on the
    /// derived games no-limit, memory and waiting; the fastest and the smallest configuration
    /// reaching 95 % test success in every seed. Built-in settings (a copy is analyses/hypothesis1.toml; pass --config to use an edited one). Runs
    /// already finished in the runs directory are skipped (resume); run directories are never
    /// replaced.
    Hypothesis1 {
        /// Number of seeds [default: from the analysis, 3].
        #[arg(long)]
        seeds: Option<usize>,
        /// Tiny grid, few epochs, 2 seeds (seconds; for CI and a first look).
        #[arg(long)]
        quick: bool,
        /// Report directory [default: reports/hypothesis1, or reports/hypothesis1-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        plan: PlanFlags,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// The switch riddle of the DIAL paper as a sanity benchmark of the DIAL engine: n = 3 and
    /// n = 4 over seeds, reward normalised by the oracle against epochs, the published DIAL
    /// curve and the no-communication floor beside it, a computed verdict.
    /// Built-in settings (a copy is analyses/switch-report.toml; pass --config to use an edited one). The runs are the
    /// analyses `switch` (n = 3) and `switch-4` (n = 4), unless that file has whole `[n3]` or
    /// `[n4]` tables.
    Switch {
        /// Number of seeds [default: from the settings, 5].
        #[arg(long)]
        seeds: Option<usize>,
        /// Small networks, few epochs, 2 seeds (seconds; for CI).
        #[arg(long)]
        quick: bool,
        /// Numbers of prisoners to run: 3, 4 or both.
        #[arg(long, value_delimiter = ',', default_value = "3,4", value_parser = agents_parser())]
        agents: Vec<usize>,
        /// Report directory [default: reports/switch, or reports/switch-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        plan: PlanFlags,
        #[command(flatten)]
        flags: ReportFlags,
    },
    /// How a result depends on its settings: from a base configuration, one variant per
    /// `--vary KEY=VALUE` (one factor at a time), each over the same seeds; every seed graded
    /// full, partial or none (success, lever information, listening); grade shares per
    /// variant with exact intervals, Fisher's test against the base, a computed verdict.
    Sensitivity(SensitivityArgs),
    /// Rebuild a report from its runs directory alone, without training (the runs made by the
    /// report command itself, or by the commands of its `--emit-jobs`). Missing and damaged
    /// runs are named (damaged: exit 2); diverged runs are counted and named (exit 3).
    Report {
        /// The report: gradflow, hierarchy, hypothesis1, hypothesis2, hypothesis3, hypothesis4,
        /// sensitivity or switch.
        name: String,
        /// The runs directory (holds sweep.toml).
        #[arg(long)]
        runs: PathBuf,
        /// Report directory [default: reports/NAME, or reports/NAME-quick].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace an earlier report of this command (never any other directory), once the new
        /// one is complete.
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        force: bool,
    },
    /// The Hypothesis-1 report from the finished run directories in DIR (made by `hypothesis1`,
    /// or by the commands of its `--emit-jobs`): the same as `dlg-analyze report hypothesis1
    /// --runs DIR`; missing and damaged runs are listed as such.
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
        /// `probe_trials.csv` where the run had checkpoints); a damaged one stops the command
        /// (exit 2), and so do diverged ones (exit 3).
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
    /// Small network, few epochs, 2 seeds (seconds; for CI and a first look).
    #[arg(long)]
    quick: bool,
    /// Report directory [default: `reports/<name>`, or `reports/<name>-quick`].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    plan: PlanFlags,
    #[command(flatten)]
    flags: ReportFlags,
}

/// The flags of a report whose runs live in a runs directory.
#[derive(Debug, Args)]
pub struct PlanFlags {
    /// Runs directory: one run directory per planned run, plus sweep.toml; finished runs in it
    /// are never trained again [default: beside the report, `<out>-runs`].
    #[arg(long)]
    runs: Option<PathBuf>,
    /// Do not train: write one `dlg-analyze train ...` command per unfinished run to FILE (for
    /// a Slurm job array or GNU parallel), then build the report with `dlg-analyze report`.
    #[arg(long, value_name = "FILE")]
    emit_jobs: Option<PathBuf>,
    /// The report's settings file, replacing the built-in one (`dlg-analyze analyses NAME`
    /// prints that; edit a copy), checked as the built-in one is.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override a setting of the report's settings file, KEY=VALUE with a TOML value
    /// (repeatable), e.g. `--set dlg.train.learning_rate=5e-4`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Remove stale claims from the runs directory (their process on this machine no longer
    /// runs, or their heartbeat is older than DLG_ANALYZE_CLAIM_TIMEOUT seconds, 600 by
    /// default, on any host) and train those runs (by default such a run is refused).
    #[arg(long)]
    clear_stale_claims: bool,
    /// Train even if the runs' estimated memory exceeds the memory available.
    #[arg(long)]
    no_memory_check: bool,
}

impl PlanFlags {
    /// The shared report options of these flags.
    fn options(
        self,
        flags: &ReportFlags,
        seeds: Option<usize>,
        quick: bool,
        out: PathBuf,
    ) -> crate::experiments::runs::ReportOptions {
        crate::experiments::runs::ReportOptions {
            seeds,
            quick,
            out,
            runs: self.runs,
            emit_jobs: self.emit_jobs,
            jobs: flags.jobs,
            force: flags.force,
            progress: flags.watch.progress(),
            tensorboard: flags.watch.tensorboard.clone(),
            config: self.config,
            sets: self.set,
            memory_check: !self.no_memory_check,
            clear_stale_claims: self.clear_stale_claims,
        }
    }
}

/// How a command's runs can be watched while they train: its progress on stderr and
/// TensorBoard event files (every run command and report).
#[derive(Debug, Args)]
pub struct WatchFlags {
    /// No progress (the same as `--progress none`).
    #[arg(long)]
    quiet: bool,
    /// Progress on stderr: bars, lines (a line per run about every 30 s and one per finished
    /// run, for logs), none, or auto (bars on a terminal, else lines).
    #[arg(long, value_enum, default_value_t = Progress::Auto)]
    progress: Progress,
    /// Write TensorBoard event files as the runs train (test success, TD loss, the message
    /// gradients), one run per subdirectory of DIR named as its run directory:
    /// `tensorboard --logdir DIR`.
    #[arg(long, value_name = "DIR")]
    tensorboard: Option<PathBuf>,
}

impl WatchFlags {
    pub(super) fn progress(&self) -> Progress {
        self.progress.unless_quiet(self.quiet)
    }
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
    #[command(flatten)]
    watch: WatchFlags,
    /// Also write the report's headline statistics with tolerances as a regression baseline
    /// to this file, replacing it (used for `fixtures/regression/<name>-quick.json`; the
    /// same as `dlg-analyze check --write-baseline FILE --force OUT`).
    #[arg(long)]
    write_baseline: Option<PathBuf>,
}

/// `switch --agents`: the DIAL paper's numbers of prisoners, 3 and 4 (listed by `--help`).
fn agents_parser() -> impl clap::builder::TypedValueParser<Value = usize> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(["3", "4"])
        .map(|s| s.parse::<usize>().expect("a possible value"))
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(a) => train::command(a),
        Command::Bench {
            games,
            hidden,
            rnn,
            layers,
            batch,
            epochs,
            kernels,
            scaling,
        } => {
            if epochs == 0 {
                return Err(Error::config("--epochs", "must be at least 1"));
            }
            let kernels = kernels.iter().map(|k| k.fused()).collect();
            let opts = crate::bench::BenchOptions {
                games,
                hidden,
                rnn,
                layers: layers as usize,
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
            settings,
            out,
            plan,
            flags,
        } => {
            use crate::experiments::hypothesis4::{run_hypothesis4, H4Config, H4Options};
            // Each settings file has its own report directory.
            let dir = H4Config::load_builtin(settings)?.report_name;
            let out = out.or_else(|| Some(default_report_dir(&dir, quick)));
            report_command("hypothesis4", seeds, quick, out, plan, flags, |report| {
                let opts = H4Options {
                    report,
                    epochs,
                    routing,
                    settings,
                };
                Ok(run_hypothesis4(&opts)?.map(|s| s.verdict))
            })
        }
        Command::Report {
            name,
            runs,
            out,
            force,
        } => report_from_runs(&name, &runs, out, force),
        Command::Gradflow {
            seeds,
            quick,
            out,
            plan,
            flags,
        } => report_command("gradflow", seeds, quick, out, plan, flags, |report| {
            use crate::experiments::gradflow::{run_gradflow, GradflowOptions};
            Ok(run_gradflow(&GradflowOptions { report })?.map(|s| s.verdict))
        }),
        Command::Switch {
            seeds,
            quick,
            agents,
            out,
            plan,
            flags,
        } => report_command("switch", seeds, quick, out, plan, flags, |report| {
            use crate::experiments::switch::{run_switch, SwitchOptions};
            Ok(run_switch(&SwitchOptions { report, agents })?.map(|s| s.verdict))
        }),
        Command::Sensitivity(a) => sensitivity_command(a),
        Command::Hypothesis2(a) => {
            imitation_command(crate::experiments::imitation::Hypothesis::Two, a)
        }
        Command::Hypothesis3(a) => {
            imitation_command(crate::experiments::imitation::Hypothesis::Three, a)
        }
        Command::Hierarchy {
            seeds,
            quick,
            schedule,
            series,
            out,
            plan,
            flags,
        } => report_command("hierarchy", seeds, quick, out, plan, flags, |report| {
            use crate::experiments::hierarchy::{run_hierarchy, HierarchyOptions};
            let opts = HierarchyOptions {
                report,
                schedule,
                series,
            };
            Ok(run_hierarchy(&opts)?.map(|s| s.verdict))
        }),
        Command::Check {
            paths,
            junit,
            write_baseline,
            force,
        } => crate::check::command(&paths, junit.as_deref(), write_baseline.as_deref(), force),
        Command::Analyses { name } => analyses_command(name.as_deref()),
        Command::Hypothesis1 {
            seeds,
            quick,
            out,
            plan,
            flags,
        } => {
            use crate::experiments::hypothesis1::{run_hypothesis1, H1Options};
            let start = std::time::Instant::now();
            let out = out.unwrap_or_else(|| default_report_dir("hypothesis1", quick));
            let opts = H1Options {
                report: plan.options(&flags, seeds, quick, out),
            };
            let Some(summary) = finished("hypothesis1", &opts.report, run_hypothesis1(&opts)?)
            else {
                return Ok(());
            };
            save_baseline(flags.write_baseline, &opts.report.out)?;
            print_h1(&summary, &opts.report.out, start.elapsed().as_secs_f64());
            Ok(())
        }
        Command::Collect { dir, out, force } => {
            let start = std::time::Instant::now();
            if !dir.is_dir() {
                return Err(Error::config(
                    "DIR",
                    format!(
                        "`{}` does not exist or is no directory; must be the runs directory of a `hypothesis1` report",
                        dir.display()
                    ),
                ));
            }
            let m = crate::experiments::runs::read_manifest(&dir)?;
            let out = out.unwrap_or_else(|| default_report_dir("hypothesis1", m.quick));
            let summary = crate::experiments::hypothesis1::report_from_runs(&m, &dir, &out, force)?;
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

/// `dlg-analyze analyses [NAME]`.
fn analyses_command(name: Option<&str>) -> Result<()> {
    if let Some(name) = name {
        print!("{}", analyses::builtin_or_error(name)?);
        return Ok(());
    }
    for (name, text) in analyses::TRAINING {
        println!("{name:<13} {}", analyses::describe(text));
    }
    println!("\nreport settings (`dlg-analyze analyses NAME` prints one; a report's --config takes an edited copy):");
    for (name, text) in analyses::REPORTS {
        println!("{name:<13} {}", analyses::describe(text));
    }
    Ok(())
}
