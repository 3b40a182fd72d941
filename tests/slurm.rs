//! The README's cluster recipe on a real Slurm: a quick `hypothesis4` (one seed, so that its
//! correct-routing DLG waits for the long-term test: two waves) emitted with `--emit-jobs`, the
//! README's sbatch lines run verbatim (read out of README.md, so that this test breaks when the
//! README changes them), the jobs waited for, then `dlg-analyze report`: the same summary.json
//! and CSVs, byte for byte, as the report the command builds itself. Needs a Slurm that answers
//! (`scripts/local-slurm.sh` starts a one-node one; `.ci/run` calls it); elsewhere the test says
//! `skipped: <reason>` and passes.

mod common;

use std::io::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// How long the jobs may take, from submission to the last run directory.
const TIMEOUT: Duration = Duration::from_secs(600);

/// A line on the test's stderr even when the harness captures output (it captures only the
/// print macros).
fn say(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Why no Slurm answers here, if none does.
fn slurm_missing() -> Option<String> {
    let ok = |cmd: &str, args: &[&str]| Command::new(cmd).args(args).output().ok();
    match ok("sbatch", &["--version"]) {
        Some(o) if o.status.success() => {}
        _ => {
            return Some(
                "no sbatch on PATH (scripts/local-slurm.sh starts a one-node Slurm)".into(),
            )
        }
    }
    let Some(o) = ok("sinfo", &["-h", "-N", "-o", "%T"]) else {
        return Some("no sinfo on PATH".into());
    };
    let state = String::from_utf8_lossy(&o.stdout).trim().to_string();
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        return Some(format!("sinfo fails: {}", err.trim()));
    }
    let up = ["idle", "mixed", "allocated", "completing"];
    if !state.lines().any(|s| up.contains(&s)) {
        return Some(format!("no node is up (sinfo: {state:?})"));
    }
    None
}

/// The sbatch commands of the README's "Sweeps on a cluster" block, each with its continuation
/// lines, verbatim.
fn readme_sbatch_lines() -> Vec<String> {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let section = readme
        .split("## Sweeps on a cluster")
        .nth(1)
        .expect("README has a section `Sweeps on a cluster`");
    let block = section
        .split("```sh\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .find(|b| b.contains("sbatch"))
        .expect("the section has a sh block with sbatch");
    let mut commands = Vec::new();
    let mut open = String::new();
    for line in block.lines() {
        open.push_str(line);
        if line.ends_with('\\') {
            open.push('\n');
            continue;
        }
        let command = std::mem::take(&mut open);
        if command.trim_start().starts_with("jid=$(sbatch") || command.starts_with("sbatch") {
            commands.push(command);
        }
    }
    commands
}

/// Slurm's word on the jobs `ids`: one `id|state|reason` line per job or array task.
fn squeue(ids: &[String]) -> String {
    let out = Command::new("squeue")
        .args(["-h", "-t", "all", "-o", "%i|%T|%r", "-j", &ids.join(",")])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// What the jobs wrote (Slurm's `slurm-*.out` files in the submission directory).
fn job_logs(dir: &Path) -> String {
    let mut out = String::new();
    for name in common::entries(dir) {
        if name.starts_with("slurm-") {
            let text = std::fs::read_to_string(dir.join(&name)).unwrap_or_default();
            out.push_str(&format!("--- {name}\n{text}"));
        }
    }
    out
}

#[test]
fn readme_sbatch_lines_on_slurm_give_the_direct_report() {
    if let Some(reason) = slurm_missing() {
        say(&format!("skipped: {reason}"));
        return;
    }
    let start = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().canonicalize().unwrap();
    let runs = dir.join("runs");
    let jobs = dir.join("jobs.txt");
    let mut emit: Vec<&str> = common::H4_ONE_SEED.to_vec();
    emit.extend(["--runs", common::s(&runs), "--emit-jobs", "jobs.txt"]);
    let said = common::bin()
        .args(&emit)
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(said.status.success(), "{said:?}");
    let files = common::wave_files(&jobs);
    assert_eq!(files.len(), 2, "{files:?}");
    // The run directories the waves write: `--out RUNS/NAME`, or `--planned RUNS NAME`.
    let mut names = Vec::new();
    for f in &files {
        for line in std::fs::read_to_string(f).unwrap().lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            names.push(match words.iter().position(|w| *w == "--out") {
                Some(i) => words[i + 1].rsplit('/').next().unwrap().to_string(),
                None => words.last().unwrap().to_string(),
            });
        }
    }
    assert_eq!(names.len(), 3, "{names:?}");

    // The jobs run with the submitter's environment (`--export=ALL`): the binary just built
    // comes first on their PATH.
    let which = Command::new("bash")
        .args(["-c", "command -v dlg-analyze"])
        .env("PATH", common::path_with_bin())
        .output()
        .unwrap();
    assert_eq!(
        Path::new(String::from_utf8_lossy(&which.stdout).trim()),
        Path::new(env!("CARGO_BIN_EXE_dlg-analyze"))
    );

    let lines = readme_sbatch_lines();
    assert_eq!(
        lines.len(),
        2,
        "the README's sbatch lines, one per wave: {lines:?}"
    );
    assert!(lines[1].contains("jobs.wave2.txt") && lines[1].contains("afterok:$jid"));
    let script = format!(
        "set -euo pipefail\n{}\n{}\necho \"wave 1: $jid\"\n",
        lines[0], lines[1]
    );
    let submitted = Command::new("bash")
        .args(["-c", &script])
        .current_dir(&dir)
        .env("PATH", common::path_with_bin())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&submitted.stdout).into_owned();
    assert!(
        submitted.status.success(),
        "{script}\n{out}{}",
        String::from_utf8_lossy(&submitted.stderr)
    );
    let number = |l: &str| {
        l.rsplit(|c: char| !c.is_ascii_digit())
            .find(|w| !w.is_empty())
            .map(str::to_string)
    };
    let mut ids: Vec<String> = out
        .lines()
        .filter(|l| l.starts_with("Submitted batch job") || l.starts_with("wave 1: "))
        .filter_map(number)
        .collect();
    ids.sort_by_key(|id| id.parse::<u64>().unwrap_or(0));
    assert_eq!(ids.len(), 2, "{out}");
    let submitted_at = Instant::now();

    let active = [
        "PENDING",
        "RUNNING",
        "COMPLETING",
        "CONFIGURING",
        "SUSPENDED",
    ];
    let failed = [
        "FAILED",
        "CANCELLED",
        "TIMEOUT",
        "NODE_FAIL",
        "OUT_OF_MEMORY",
        "BOOT_FAIL",
        "DEADLINE",
        "PREEMPTED",
    ];
    loop {
        let queue = squeue(&ids);
        let states: Vec<(&str, &str)> = queue
            .lines()
            .filter_map(|l| {
                let mut f = l.split('|');
                Some((f.nth(1)?, f.next()?))
            })
            .collect();
        let broken = states
            .iter()
            .any(|(s, r)| failed.contains(s) || r.contains("DependencyNeverSatisfied"));
        let timed_out = submitted_at.elapsed() > TIMEOUT;
        if broken || timed_out {
            let _ = Command::new("scancel").args(&ids).status();
            panic!(
                "the jobs {}:\n{queue}\n{}",
                if broken {
                    "failed"
                } else {
                    "did not finish in time"
                },
                job_logs(&dir)
            );
        }
        let all_written = names.iter().all(|n| runs.join(n).is_dir());
        if all_written && !states.iter().any(|(s, _)| active.contains(s)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let jobs_seconds = submitted_at.elapsed().as_secs_f64();

    let compared = common::h4_one_seed_rebuilt_matches_direct(&runs, &dir);
    say(&format!(
        "slurm: jobs {} ({} runs in 2 waves, the README's sbatch lines) finished {jobs_seconds:.1} s after submission; {} files byte-identical to the direct report; {:.1} s in all",
        ids.join(", "),
        names.len(),
        compared.len(),
        start.elapsed().as_secs_f64()
    ));
}
