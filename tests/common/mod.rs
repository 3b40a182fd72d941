//! Shared helpers of the integration tests.
#![allow(dead_code)]

use dlg_analyze::Config;

/// `hypothesis4 --quick` with one seed, the correct routing and no robustness section,
/// seconds to train: the long-term test with its cell and with the DLG's, then (a second wave,
/// once its long-term test has finished) the DLG.
pub const H4_ONE_SEED: [&str; 8] = [
    "hypothesis4",
    "--quick",
    "--routing",
    "correct",
    "--seeds",
    "1",
    "--set",
    "robustness=[]",
];

/// A small, fast configuration of `game` (all other values as in the analyses).
pub fn small(game: &str, rnn: &str, hidden: usize, batch: usize, epochs: usize) -> Config {
    let text = format!(
        r#"
game = "{game}"
seed = 7
epochs = {epochs}
batch = {batch}

[model]
rnn = "{rnn}"
hidden = {hidden}
layers = 1
dropout = 0.0
comm_bits = 2

[dru]
sigma = 2.0

[train]
gamma = 0.9
epsilon = 0.05
learning_rate = 5e-4
"#
    );
    Config::from_toml(&text, "test config").expect("valid test config")
}

/// A quick report's headline statistics against its regression baseline
/// (`fixtures/regression/<name>-quick.json`: statistic -> {value, abs_tol}), checked by the
/// user's command, `dlg-analyze check BASELINE DIR`; the baseline must hold at least
/// `min_stats` statistics.
pub fn assert_within_baseline(report_dir: &std::path::Path, baseline: &str, min_stats: usize) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(baseline);
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let stats = fixture["statistics"].as_object().unwrap();
    assert!(stats.len() >= min_stats, "baseline has too few statistics");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .arg("check")
        .arg(&path)
        .arg(report_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "statistics left their tolerance ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Paths of [`static_tempdir`]s, removed when the test process exits.
static STATIC_DIRS: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());

extern "C" fn remove_static_dirs() {
    if let Ok(dirs) = STATIC_DIRS.lock() {
        for d in dirs.iter() {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// A temporary directory for a fixture held in a `static` (shared by the tests of one file):
/// statics are never dropped, so the directory is removed by an exit handler instead.
pub fn static_tempdir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let mut dirs = STATIC_DIRS.lock().unwrap();
    if dirs.is_empty() {
        // SAFETY: registers a plain function without arguments, run once at exit.
        unsafe { libc::atexit(remove_static_dirs) };
    }
    dirs.push(dir.path().to_path_buf());
    dir
}

/// What [`rebuild_from_emitted_jobs`] did.
pub struct Rebuilt {
    /// The jobs files with commands that one `--emit-jobs` wrote (more than one when runs
    /// need others' results: `jobs.txt`, `jobs.wave2.txt`, ...).
    pub waves: usize,
    /// The files compared byte for byte.
    pub compared: Vec<String>,
}

/// The jobs files of one `--emit-jobs FILE` (`jobs.txt`, then `jobs.wave2.txt`, ... while
/// they exist).
pub fn wave_files(jobs: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut files = vec![jobs.to_path_buf()];
    for k in 2.. {
        let f = jobs.with_file_name(format!(
            "{}.wave{k}.txt",
            jobs.file_stem().unwrap().to_string_lossy()
        ));
        if !f.exists() {
            break;
        }
        files.push(f);
    }
    files
}

/// The binary's directory first on PATH, as for a user who installed it.
pub fn path_with_bin() -> String {
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_dlg-analyze"));
    format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    )
}

/// Run the commands of a jobs file by bash, two at a time (`xargs -P 2`), with the binary on
/// PATH; panics, with their output, if one fails.
pub fn run_jobs_file(file: &std::path::Path) {
    let text = std::fs::read_to_string(file).unwrap();
    assert!(
        text.lines().all(|l| l.starts_with("dlg-analyze train ")),
        "{text}"
    );
    let ran = std::process::Command::new("xargs")
        .args(["-P", "2", "-I", "CMD", "bash", "-c", "CMD"])
        .stdin(std::fs::File::open(file).unwrap())
        .env("PATH", path_with_bin())
        .output()
        .unwrap();
    assert!(
        ran.status.success(),
        "{text}: {}{}",
        String::from_utf8_lossy(&ran.stdout),
        String::from_utf8_lossy(&ran.stderr)
    );
}

/// The report `NAME ARGS` (e.g. `hypothesis4 --quick`) made as on a cluster: one `--emit-jobs`
/// (into a new runs directory), its jobs files run wave after wave by bash, two commands at a
/// time, with the binary's directory on PATH; emitting again then writes no command; then
/// `dlg-analyze report NAME --runs DIR`. Every `*.csv` and `summary.json` of `direct` (the
/// report the command built itself with the same settings) must be byte for byte the same in
/// the rebuilt report.
pub fn rebuild_from_emitted_jobs(name: &str, args: &[&str], direct: &std::path::Path) -> Rebuilt {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let jobs = tmp.path().join("jobs.txt");
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_dlg-analyze"));
    let dlg = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let runs_arg = runs.to_str().unwrap();
    let jobs_arg = jobs.to_str().unwrap();
    let mut emit = vec![name];
    emit.extend_from_slice(args);
    emit.extend_from_slice(&["--runs", runs_arg, "--emit-jobs", jobs_arg]);
    dlg(&emit);
    let files = wave_files(&jobs);
    let mut waves = 0;
    for f in &files {
        if std::fs::metadata(f).unwrap().len() > 0 {
            run_jobs_file(f);
            waves += 1;
        }
    }
    let said = dlg(&emit);
    assert!(
        said.contains("wrote 0 commands") && said.contains("every run is finished"),
        "{said}"
    );
    for f in &files {
        assert_eq!(std::fs::read_to_string(f).unwrap(), "", "{}", f.display());
    }
    let rebuilt = tmp.path().join("rebuilt");
    dlg(&[
        "report",
        name,
        "--runs",
        runs_arg,
        "--out",
        rebuilt.to_str().unwrap(),
    ]);
    let compared = assert_same_report(direct, &rebuilt, name);
    Rebuilt { waves, compared }
}

/// Every `*.csv` and `summary.json` of the report `direct` is byte for byte the same in
/// `rebuilt` (of the report `name`); the names of the files compared, sorted.
pub fn assert_same_report(
    direct: &std::path::Path,
    rebuilt: &std::path::Path,
    name: &str,
) -> Vec<String> {
    let mut compared = Vec::new();
    for entry in std::fs::read_dir(direct).unwrap() {
        let p = entry.unwrap().path();
        let file = p.file_name().unwrap().to_string_lossy().into_owned();
        if !(file.ends_with(".csv") || file == "summary.json") {
            continue;
        }
        let other = rebuilt.join(&file);
        assert!(
            std::fs::read(&p).unwrap() == std::fs::read(&other).unwrap(),
            "{file} differs between the direct {name} report and the one rebuilt from emitted jobs"
        );
        compared.push(file);
    }
    compared.sort();
    assert!(compared.iter().any(|f| f == "summary.json"), "{compared:?}");
    compared
}

/// The one-seed quick hypothesis4 report rebuilt from `runs` (into `dir/rebuilt`) against the
/// same report made directly (into `dir/direct`): the files compared, byte for byte.
pub fn h4_one_seed_rebuilt_matches_direct(runs: &Path, dir: &Path) -> Vec<String> {
    let rebuilt = dir.join("rebuilt");
    let (code, _, err) = run_bin(&[
        "report",
        "hypothesis4",
        "--runs",
        s(runs),
        "--out",
        s(&rebuilt),
    ]);
    assert_eq!(code, 0, "{err}");
    let direct = dir.join("direct");
    let mut args: Vec<&str> = H4_ONE_SEED.to_vec();
    args.extend(["--quiet", "--jobs", "2", "--out", s(&direct)]);
    let (code, _, err) = run_bin(&args);
    assert_eq!(code, 0, "{err}");
    assert_same_report(&direct, &rebuilt, "hypothesis4")
}

/// Every file below `dir` with its content (to tell that a command wrote nothing).
pub fn tree(dir: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.push((p.clone(), Vec::new()));
                stack.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                out.push((p, bytes));
            }
        }
    }
    out.sort();
    out
}

// ---- Running the binary (the safety tests: every case through the user's command) ----------

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"));
    c.env("RAYON_NUM_THREADS", "1");
    c
}

/// Run the binary with `args`; (exit code, stdout, stderr).
pub fn run_bin(args: &[&str]) -> (i32, String, String) {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!err.contains("panicked"), "a panic reached the user: {err}");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string(),
        err,
    )
}

/// The binary must refuse `args` with exit code 2 and a one-line message containing every
/// one of `needles`; returns the message.
pub fn refused(args: &[&str], needles: &[&str]) -> String {
    let (code, _, err) = run_bin(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` missing in: {err}");
    }
    err
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A tiny training run's flags (well under a second).
pub const TINY: [&str; 6] = [
    "--epochs",
    "3",
    "--set",
    "model.hidden=8",
    "--set",
    "probe.checkpoints=[]",
];

pub fn train_tiny(out: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec!["train", "waiting", "--quiet", "--out", s(out)];
    args.extend(TINY);
    args.extend(extra);
    run_bin(&args)
}

/// Names of the entries of `dir`, sorted.
pub fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// An emitted (not trained) quick sweep in `runs`.
pub fn emit_quick(runs: &Path, jobs: &Path) {
    emit_quick_with(runs, jobs, &[]);
}

pub fn emit_quick_with(runs: &Path, jobs: &Path, extra: &[&str]) {
    let mut args = vec![
        "hypothesis1",
        "--quick",
        "--quiet",
        "--runs",
        s(runs),
        "--emit-jobs",
        s(jobs),
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = run_bin(&args);
    assert_eq!(code, 0, "{err}");
}

/// The pid of a process that has exited.
pub fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

/// Wait until `dir` holds an entry starting with `prefix`.
pub fn wait_for_entry(dir: &Path, prefix: &str) {
    let t = Instant::now();
    while !entries(dir).iter().any(|e| e.starts_with(prefix)) {
        assert!(t.elapsed() < Duration::from_secs(20), "no {prefix} in time");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A table's column names, in order.
pub fn column_names(df: &polars_core::frame::DataFrame) -> Vec<String> {
    df.get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect()
}
