//! What every report command shares on the command line: its options from the flags, the
//! steps after its run (the baseline, what it says), and `report NAME --runs DIR`.

use std::path::PathBuf;

use super::{ImitationArgs, PlanFlags, ReportFlags};
use crate::error::{Error, Result};

/// `reports/<name>`, or `reports/<name>-quick` for a `--quick` report.
pub(super) fn default_report_dir(name: &str, quick: bool) -> PathBuf {
    PathBuf::from(format!(
        "reports/{name}{}",
        if quick { "-quick" } else { "" }
    ))
}

/// `--write-baseline FILE`: the regression baseline of the report just written to `out`,
/// only when asked for (the same file as `check --write-baseline FILE --force OUT`).
pub(super) fn save_baseline(path: Option<PathBuf>, out: &std::path::Path) -> Result<()> {
    if let Some(path) = path {
        let n = crate::check::write_baseline(&[out.to_path_buf()], &path, true)?;
        println!(
            "wrote regression baseline {} ({n} statistics)",
            path.display()
        );
    }
    Ok(())
}

/// A report command's outcome: the summary of the report it wrote, or None after it emitted
/// its runs' commands (said here).
pub(super) fn finished<S>(
    name: &str,
    opts: &crate::experiments::runs::ReportOptions,
    outcome: crate::experiments::runs::Outcome<S>,
) -> Option<S> {
    use crate::experiments::runs::Outcome;
    match outcome {
        Outcome::Report(s) => Some(*s),
        Outcome::Emitted(e) => {
            say_emitted(name, &opts.runs_dir(), &e);
            None
        }
    }
}

/// What `--emit-jobs` wrote, and how to run it: every wave file with commands, each wave
/// submitted at once after the one before it (Slurm's `afterok`, or GNU parallel's `&&`).
fn say_emitted(name: &str, runs: &std::path::Path, e: &crate::experiments::runs::Emitted) {
    use crate::experiments::runs::shell_quote;
    use crate::report::count;
    println!(
        "wrote {} to {} ({} already finished in {})",
        count(e.written, "command", "commands"),
        e.file.display(),
        count(e.finished, "run", "runs"),
        runs.display()
    );
    for w in &e.later {
        if w.runs.is_empty() {
            println!(
                "wrote 0 commands to {}: no run waits for the results of others",
                w.file.display()
            );
        } else {
            let (who, how) = match w.runs.len() {
                1 => ("the run that needs".to_string(), "its config is completed"),
                n => (
                    format!("the {n} runs that need"),
                    "each one's config is completed",
                ),
            };
            println!(
                "wrote {} to {} for {who} the results of the wave before ({}): {how} from them when it starts",
                count(w.runs.len(), "command", "commands"),
                w.file.display(),
                w.runs.join(", "),
            );
        }
    }
    let waves: Vec<(String, usize)> = std::iter::once((&e.file, e.written))
        .chain(e.later.iter().map(|w| (&w.file, w.runs.len())))
        .filter(|(_, n)| *n > 0)
        .map(|(f, n)| (shell_quote(&f.to_string_lossy()), n))
        .collect();
    if waves.is_empty() {
        println!(
            "every run is finished; build the report: dlg-analyze report {name} --runs {}",
            runs.display()
        );
        return;
    }
    if waves.len() > 1 {
        println!("submit every wave at once, each to start when the one before has succeeded:");
    } else {
        println!("run them with Slurm:");
    }
    let last = waves.len() - 1;
    for (k, (file, n)) in waves.iter().enumerate() {
        let wrap = format!("sed -n \"${{SLURM_ARRAY_TASK_ID}}p\" {file} | bash");
        let after = if k == 0 {
            String::new()
        } else {
            " --dependency=afterok:$jid".into()
        };
        let (open, parsable, close) = if k < last {
            ("jid=$(", " --parsable", ")")
        } else {
            ("", "", "")
        };
        println!(
            "  {open}sbatch{parsable}{after} --array=1-{n} --cpus-per-task=1 --export=ALL,RAYON_NUM_THREADS=1 --wrap {}{close}",
            shell_quote(&wrap)
        );
    }
    let parallel: Vec<String> = waves
        .iter()
        .map(|(f, _)| format!("parallel < {f}"))
        .collect();
    println!("or with GNU parallel: {}", parallel.join(" && "));
    println!(
        "then build the report: dlg-analyze report {name} --runs {}",
        runs.display()
    );
}

/// The end of a report command: its verdict, and where it went.
fn print_report(verdict: &[String], out: &std::path::Path, seconds: f64, contents: &str) {
    for p in verdict {
        println!("{p}\n");
    }
    println!("wrote {} in {seconds:.0} s ({contents})", out.display());
}

/// `hypothesis2` or `hypothesis3`.
pub(super) fn imitation_command(
    h: crate::experiments::imitation::Hypothesis,
    a: ImitationArgs,
) -> Result<()> {
    use crate::experiments::imitation::{run_imitation, ImitationOptions};
    report_command(
        h.name(),
        a.seeds,
        a.quick,
        a.out,
        a.plan,
        a.flags,
        |report| Ok(run_imitation(h, &ImitationOptions { report })?.map(|s| s.verdict)),
    )
}

/// A report command: its options from the shared flags, then `run`, which trains (or emits the
/// runs' commands) and gives the report's verdict; the baseline when asked for, and where the
/// report went.
pub(super) fn report_command(
    name: &str,
    seeds: Option<usize>,
    quick: bool,
    out: Option<PathBuf>,
    plan: PlanFlags,
    flags: ReportFlags,
    run: impl FnOnce(
        crate::experiments::runs::ReportOptions,
    ) -> Result<crate::experiments::runs::Outcome<Vec<String>>>,
) -> Result<()> {
    let start = std::time::Instant::now();
    let out = out.unwrap_or_else(|| default_report_dir(name, quick));
    let report = plan.options(&flags, seeds, quick, out);
    let Some(verdict) = finished(name, &report, run(report.clone())?) else {
        return Ok(());
    };
    save_baseline(flags.write_baseline, &report.out)?;
    print_report(
        &verdict,
        &report.out,
        start.elapsed().as_secs_f64(),
        "index.md, figures, tables, summary.json",
    );
    Ok(())
}

/// `dlg-analyze report NAME --runs DIR`: the report NAME from its runs directory alone.
pub(super) fn report_from_runs(
    name: &str,
    runs: &std::path::Path,
    out: Option<PathBuf>,
    force: bool,
) -> Result<()> {
    use crate::experiments::{report_kind, REPORT_KINDS};
    let Some(kind) = report_kind(name) else {
        let names: Vec<&str> = REPORT_KINDS.iter().map(|k| k.name).collect();
        return Err(Error::config(
            "NAME",
            format!(
                "unknown report `{name}`; the reports are: {}",
                names.join(", ")
            ),
        ));
    };
    let start = std::time::Instant::now();
    let m = crate::experiments::runs::read_manifest(runs)?;
    if m.sweep != name {
        return Err(Error::config(
            "NAME",
            format!(
                "`{}` holds the runs of a `{}` report, not `{name}`",
                runs.display(),
                m.sweep
            ),
        ));
    }
    // A report of other built-in settings has its own directory (`report_name`).
    let dir_name = m
        .settings
        .get("report_name")
        .and_then(toml::Value::as_str)
        .unwrap_or(name);
    let out = out.unwrap_or_else(|| default_report_dir(dir_name, m.quick));
    let r = (kind.report)(&m, runs, &out, force)?;
    for p in &r.verdict {
        println!("{p}\n");
    }
    for n in &r.notes {
        eprintln!("{n}");
    }
    println!(
        "wrote {} in {:.0} s{}",
        out.display(),
        start.elapsed().as_secs_f64(),
        r.wrote
    );
    Ok(())
}

pub(super) fn print_h1(
    s: &crate::experiments::hypothesis1::Summary,
    out: &std::path::Path,
    secs: f64,
) {
    let r = s.rebuilt();
    for p in &r.verdict {
        println!("{p}\n");
    }
    for n in &r.notes {
        eprintln!("{n}");
    }
    println!("wrote {} in {secs:.0} s{}", out.display(), r.wrote);
}
