//! Claims: who is training a run directory right now (sweeps shared by several processes or
//! nodes). A claim is the file `.<name>.claim` beside the run directory, created exclusively;
//! while its run trains, the claimant refreshes the file's modification time (its heartbeat)
//! every tenth of [`claim_timeout`]. A claim is stale when its claimant ran on this machine
//! and no longer runs, or when its heartbeat is older than the timeout, on any host (a dead
//! node, a reused pid, a stopped process).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, SystemTime};

use crate::error::Result;
use crate::report::atomic::{host_name, pid_alive};

/// After how long without a heartbeat a claim is stale: 600 s, or the seconds of
/// `DLG_ANALYZE_CLAIM_TIMEOUT`.
pub fn claim_timeout() -> Duration {
    env_seconds("DLG_ANALYZE_CLAIM_TIMEOUT", 600.0)
}

/// How long a report waits for runs claimed by other processes while none of those claims
/// changes: 24 hours, or the seconds of `DLG_ANALYZE_CLAIM_WAIT`.
pub fn claim_wait_limit() -> Duration {
    env_seconds("DLG_ANALYZE_CLAIM_WAIT", 86_400.0)
}

/// A positive number of seconds from the environment variable `var`, else `default`.
fn env_seconds(var: &str, default: f64) -> Duration {
    let secs = std::env::var(var)
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .unwrap_or(default);
    Duration::from_secs_f64(secs)
}

/// What a claim file says, and how old its heartbeat is.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClaimInfo {
    pub host: String,
    pub pid: u32,
    /// Seconds since the Unix epoch.
    pub since: u64,
    /// Seconds since the claim file's last heartbeat (its modification time), when read.
    #[serde(skip)]
    pub heartbeat_age: Option<f64>,
}

impl std::fmt::Display for ClaimInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "process {} on {}", self.pid, self.host)?;
        // A claim file caught before its content was written has no time (0).
        if self.since > 0 {
            let age = now_seconds().saturating_sub(self.since);
            write!(f, ", claimed {age} s ago")?;
        }
        if let Some(h) = self.heartbeat_age {
            write!(f, ", last heartbeat {h:.0} s ago")?;
        }
        Ok(())
    }
}

impl ClaimInfo {
    fn unknown() -> Self {
        Self {
            host: "?".into(),
            pid: 0,
            since: 0,
            heartbeat_age: None,
        }
    }

    /// Why the claim is stale, if it is: its claimant ran on this machine and no longer runs,
    /// or its heartbeat is older than [`claim_timeout`].
    pub fn stale_reason(&self) -> Option<String> {
        let timeout = claim_timeout().as_secs_f64();
        if self.host == host_name() && !pid_alive(self.pid) {
            Some("which no longer runs".into())
        } else if self.heartbeat_age.is_some_and(|h| h > timeout) {
            Some(format!(
                "whose heartbeat stopped more than {timeout:.0} s ago (DLG_ANALYZE_CLAIM_TIMEOUT)"
            ))
        } else {
            None
        }
    }
}

fn now_seconds() -> u64 {
    SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// A held claim on a run directory: a thread refreshes its heartbeat until it is dropped,
/// which removes the claim file.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
    stop: Arc<(Mutex<bool>, Condvar)>,
    beat: Option<std::thread::JoinHandle<()>>,
}

impl Claim {
    fn new(path: PathBuf) -> Self {
        let stop = Arc::new((Mutex::new(false), Condvar::new()));
        let (p, s) = (path.clone(), Arc::clone(&stop));
        let every = claim_timeout() / 10;
        let beat = std::thread::spawn(move || heartbeat(&p, &s, every));
        Self {
            path,
            stop,
            beat: Some(beat),
        }
    }
}

/// Touch `path` every `every` until `stop` is set; ends early if the file is gone (someone
/// cleared the claim).
fn heartbeat(path: &Path, stop: &(Mutex<bool>, Condvar), every: Duration) {
    let (flag, cv) = stop;
    let mut stopped = flag.lock().expect("claim flag");
    loop {
        let (s, _) = cv.wait_timeout(stopped, every).expect("claim flag");
        stopped = s;
        if *stopped {
            return;
        }
        let touched = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_modified(SystemTime::now()));
        if touched.is_err() {
            return;
        }
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        *self.stop.0.lock().expect("claim flag") = true;
        self.stop.1.notify_all();
        if let Some(b) = self.beat.take() {
            let _ = b.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The result of [`try_claim`].
#[derive(Debug)]
pub enum ClaimOutcome {
    /// The run is ours to train.
    Claimed(Claim),
    /// Another live process (or one on another machine whose heartbeat goes on) trains it.
    Held(ClaimInfo, PathBuf),
    /// Its claimant is gone: see [`ClaimInfo::stale_reason`].
    Stale(ClaimInfo, PathBuf),
}

/// `.<name>.claim` beside the run directory `dir`.
pub fn claim_path(dir: &Path) -> PathBuf {
    let name = dir
        .file_name()
        .map_or("run".into(), |n| n.to_string_lossy().into_owned());
    let file = format!(".{name}.claim");
    match dir.parent() {
        Some(p) => p.join(file),
        None => file.into(),
    }
}

/// The claim file of `dir`, if any (an unreadable one, e.g. caught between its creation and
/// its write, counts as held by an unknown process until its heartbeat is too old).
pub fn read_claim(dir: &Path) -> Option<ClaimInfo> {
    let path = claim_path(dir);
    let text = std::fs::read_to_string(&path).ok()?;
    let mut info: ClaimInfo = serde_json::from_str(&text).unwrap_or_else(|_| ClaimInfo::unknown());
    info.heartbeat_age = std::fs::metadata(&path)
        .and_then(|m| m.modified())
        .ok()
        .map(|t| {
            SystemTime::now()
                .duration_since(t)
                .map_or(0.0, |d| d.as_secs_f64())
        });
    Some(info)
}

/// Whether a claim is stale (see [`ClaimInfo::stale_reason`]).
pub fn claim_is_stale(c: &ClaimInfo) -> bool {
    c.stale_reason().is_some()
}

/// Claim the run directory `dir` by creating its claim file exclusively (O_EXCL, so of two
/// processes only one succeeds) with this process's host, pid and time.
pub fn try_claim(dir: &Path) -> Result<ClaimOutcome> {
    use std::io::Write;
    let path = claim_path(dir);
    if let Some(p) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p).map_err(|e| crate::Error::io(p, e))?;
    }
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
    {
        Ok(mut f) => {
            // Made first: its drop removes the file if the write fails.
            let claim = Claim::new(path.clone());
            let info = ClaimInfo {
                host: host_name(),
                pid: std::process::id(),
                since: now_seconds(),
                heartbeat_age: None,
            };
            let text = serde_json::to_string(&info).expect("claim serialises");
            f.write_all(text.as_bytes())
                .and_then(|_| f.sync_all())
                .map_err(|e| crate::Error::io(&path, e))?;
            Ok(ClaimOutcome::Claimed(claim))
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let info = read_claim(dir).unwrap_or_else(ClaimInfo::unknown);
            Ok(if claim_is_stale(&info) {
                ClaimOutcome::Stale(info, path)
            } else {
                ClaimOutcome::Held(info, path)
            })
        }
        Err(e) => Err(crate::Error::io(&path, e)),
    }
}
