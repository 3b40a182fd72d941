//! Crash-safe output: files are written to a temporary sibling and renamed into place, and a
//! report directory is built in a staging directory that replaces the old one only on commit.
//! An interrupted or failed run therefore never leaves a half-written file or report behind.
//!
//! Every staged directory carries a marker file ([`MARKER`]) naming what made it (a report of
//! one command, or a run), so that `--out` replaces only an earlier output of the same kind and
//! never a directory of the user's own files or a sweep's runs directory.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The marker file inside every report and run directory.
pub const MARKER: &str = ".dlg-analyze.json";

/// The file that makes a directory a sweep's runs directory (never replaced by a report).
pub const RUNS_MANIFEST: &str = "sweep.toml";

/// What a staged directory is: a report of a command, or a run directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    Report(&'static str),
    Run,
}

impl Output {
    fn kind(self) -> &'static str {
        match self {
            Output::Report(_) => "report",
            Output::Run => "run",
        }
    }

    fn command(self) -> &'static str {
        match self {
            Output::Report(c) => c,
            Output::Run => "train",
        }
    }

    fn describe(self) -> String {
        match self {
            Output::Report(c) => format!("a `{c}` report"),
            Output::Run => "a run directory".to_string(),
        }
    }
}

/// The content of [`MARKER`]: what made the directory, and which process staged it (so that
/// the staging directory of a dead process can be told from one still being written).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Marker {
    pub kind: String,
    pub command: String,
    pub host: String,
    pub pid: u32,
}

/// This machine's host name (empty if it cannot be read).
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return String::new();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// Whether process `pid` runs on this machine (a process of another user counts).
pub fn pid_alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if p <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks for existence and permission.
    let rc = unsafe { libc::kill(p, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn read_marker(dir: &Path) -> Option<std::result::Result<Marker, String>> {
    let path = dir.join(MARKER);
    let text = fs::read_to_string(&path).ok()?;
    Some(serde_json::from_str(&text).map_err(|e| e.to_string()))
}

/// The nearest directory at or above `dir` that holds a sweep's [`RUNS_MANIFEST`].
pub fn runs_dir_around(dir: &Path) -> Option<PathBuf> {
    let abs = absolute(dir);
    abs.ancestors()
        .find(|a| a.join(RUNS_MANIFEST).is_file())
        .map(Path::to_path_buf)
}

/// A runs directory anywhere below `dir` (itself included).
fn runs_dir_below(dir: &Path) -> Option<PathBuf> {
    if dir.join(RUNS_MANIFEST).is_file() {
        return Some(dir.to_path_buf());
    }
    let entries = fs::read_dir(dir).ok()?;
    for e in entries.flatten() {
        // file_type does not follow symlinks: a link to elsewhere is not walked.
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            if let Some(found) = runs_dir_below(&e.path()) {
                return Some(found);
            }
        }
    }
    None
}

/// `path` made absolute (against the working directory), `.` and `..` resolved lexically after
/// the longest existing prefix is canonicalised (so symlinks there are followed).
pub fn absolute(path: &Path) -> PathBuf {
    let joined = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    let mut existing = joined.clone();
    let mut rest = Vec::new();
    while fs::canonicalize(&existing).is_err() {
        match (existing.file_name(), existing.parent()) {
            (Some(n), Some(p)) => {
                rest.push(n.to_os_string());
                existing = p.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = fs::canonicalize(&existing).unwrap_or(existing);
    for n in rest.into_iter().rev() {
        match n.to_str() {
            Some(".") => {}
            Some("..") => {
                out.pop();
            }
            _ => out.push(n),
        }
    }
    out
}

/// Refuse `out` if it is, contains or lies inside the runs directory `runs`.
pub fn check_apart(out: &Path, runs: &Path) -> Result<()> {
    let (o, r) = (absolute(out), absolute(runs));
    let reason = if o == r {
        Some(format!("is the runs directory `{}`", runs.display()))
    } else if r.starts_with(&o) {
        Some(format!("contains the runs directory `{}`", runs.display()))
    } else if o.starts_with(&r) {
        Some(format!(
            "lies inside the runs directory `{}`",
            runs.display()
        ))
    } else {
        None
    };
    match reason {
        Some(r) => Err(Error::refused(
            out,
            format!("--out {r}; a report must be written elsewhere (nothing was changed)"),
        )),
        None => Ok(()),
    }
}

/// Whether `final_dir` may be replaced by a new `what`: it does not exist, or it is an earlier
/// output of the same kind (its marker says so) that holds no runs directory. Anything else
/// fails with [`Error::Refused`] and is left untouched.
pub fn check_replaceable(final_dir: &Path, what: Output) -> Result<()> {
    let refuse = |reason: String| {
        Err(Error::refused(
            final_dir,
            format!("{reason}; it is left untouched (choose another --out, or delete it yourself)"),
        ))
    };
    if let Output::Report(_) = what {
        if let Some(runs) = final_dir.parent().and_then(runs_dir_around) {
            return refuse(format!(
                "lies inside the runs directory `{}`, which a report must not replace",
                runs.display()
            ));
        }
    }
    let meta = match fs::symlink_metadata(final_dir) {
        Ok(m) => m,
        // Not there (or below a file, which `StagedDir::new` names): nothing to replace.
        Err(e)
            if e.kind() == std::io::ErrorKind::NotFound
                || e.raw_os_error() == Some(libc::ENOTDIR) =>
        {
            return Ok(())
        }
        Err(e) => return Err(Error::io(final_dir, e)),
    };
    if meta.file_type().is_symlink() {
        return refuse(format!("is a symbolic link, not {}", what.describe()));
    }
    if !meta.is_dir() {
        return refuse(format!("is a file, not {}", what.describe()));
    }
    if final_dir.join(RUNS_MANIFEST).is_file() {
        return refuse(format!(
            "is a sweep's runs directory (it holds {RUNS_MANIFEST}), not {}",
            what.describe()
        ));
    }
    match read_marker(final_dir) {
        None => refuse(format!(
            "is not {} made by dlg-analyze (it has no {MARKER})",
            what.describe()
        )),
        Some(Err(e)) => refuse(format!("has an unreadable {MARKER} ({e})")),
        Some(Ok(m)) if m.kind != what.kind() || m.command != what.command() => {
            let is = if m.kind == "run" {
                "a run directory".to_string()
            } else {
                format!("a `{}` report", m.command)
            };
            refuse(format!("is {is}, not {}", what.describe()))
        }
        Some(Ok(_)) => match runs_dir_below(final_dir) {
            Some(runs) => refuse(format!("contains the runs directory `{}`", runs.display())),
            None => Ok(()),
        },
    }
}

/// `name` as `.<name>.<tag>-<pid>-<n>` split into (tag, pid) if it is one of our temporaries.
fn temporary_pid(name: &str) -> Option<(&str, u32)> {
    let rest = name.strip_prefix('.')?;
    let (_, tail) = rest.rsplit_once('.')?;
    let (tag, nums) = tail.split_once('-')?;
    let (pid, n) = nums.split_once('-')?;
    if !(tag == "tmp" || tag == "old") || n.is_empty() || !n.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((tag, pid.parse().ok()?))
}

/// Staging and backup directories in `dir` left by processes of this machine that no longer
/// run (killed before they could clean up): removed, each with a note on stderr. A leftover
/// without a marker of this machine is only named, since a process on another machine may
/// still be writing it (a runs directory on a shared filesystem).
pub fn clean_leftovers(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let host = host_name();
    let me = std::process::id();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((_, pid)) = temporary_pid(&name) else {
            continue;
        };
        if pid == me || pid_alive(pid) || !e.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let path = e.path();
        let ours = matches!(read_marker(&path), Some(Ok(m)) if m.host == host);
        if ours && fs::remove_dir_all(&path).is_ok() {
            eprintln!(
                "note: removed `{}`, left by process {pid}, which no longer runs",
                path.display()
            );
        } else {
            eprintln!(
                "note: `{}` looks left by process {pid}, which does not run on this machine; delete it if no other machine writes here",
                path.display()
            );
        }
    }
}

/// The first existing ancestor of `dir` that is not a directory, if any.
fn file_in_the_way(dir: &Path) -> Option<PathBuf> {
    dir.ancestors()
        .filter(|a| !a.as_os_str().is_empty())
        .find(|a| fs::symlink_metadata(a).is_ok())
        .filter(|a| !a.is_dir())
        .map(Path::to_path_buf)
}

/// rename(2) that swaps two existing paths atomically (Linux renameat2 RENAME_EXCHANGE).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let ca = std::ffi::CString::new(a.as_os_str().as_bytes())?;
    let cb = std::ffi::CString::new(b.as_os_str().as_bytes())?;
    // SAFETY: two valid NUL-terminated paths relative to the working directory.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

fn remove_any(path: &Path) {
    if path.is_dir() {
        let _ = fs::remove_dir_all(path);
    } else {
        let _ = fs::remove_file(path);
    }
}

/// Distinguishes temporary names made by one process (the pid separates processes).
static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// `.<name>.<tag>-<pid>-<n>` next to `path`, which does not exist yet at the time of the call.
fn sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let file = format!(".{name}.{tag}-{}-{n}", std::process::id());
    match path.parent() {
        Some(p) => p.join(file),
        None => PathBuf::from(file),
    }
}

/// The directory holding `path` ("." for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Make a rename durable. Best effort: some filesystems refuse to fsync a directory, and the
/// rename itself has already succeeded.
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Whether the file `path` may be written: it does not exist, or it is a file that this
/// product wrote (`ours` recognises its content), or `force`. Anything else (a user's file, a
/// directory) is refused and left untouched; `what` names the output, `instead` how to go on.
pub fn check_file_replaceable(
    path: &Path,
    what: &str,
    ours: impl Fn(&str) -> bool,
    force: bool,
    instead: &str,
) -> Result<()> {
    let meta = match fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(path, e)),
    };
    let refuse = |is: &str| {
        Err(Error::refused(
            path,
            format!("{is}, not {what} written by dlg-analyze; it is left untouched ({instead})"),
        ))
    };
    if meta.is_dir() {
        return refuse("is a directory");
    }
    let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
    if force || ours(&String::from_utf8_lossy(&bytes)) {
        Ok(())
    } else {
        refuse("exists")
    }
}

/// `value` as TOML through [`write_file`] (a report's or sweep's resolved settings).
pub fn write_toml(path: impl AsRef<Path>, value: &impl serde::Serialize) -> Result<()> {
    let path = path.as_ref();
    let text = toml::to_string(value)
        .map_err(|e| Error::Other(format!("{}: cannot serialise: {e}", path.display())))?;
    write_file(path, text.as_bytes())
}

/// `value` as pretty-printed JSON through [`write_file`] (a report's `summary.json`, a run's
/// `run.json`).
pub fn write_json(path: impl AsRef<Path>, value: &impl serde::Serialize) -> Result<()> {
    let path = path.as_ref();
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::Other(format!("{}: cannot serialise: {e}", path.display())))?;
    write_file(path, text.as_bytes())
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory (so the rename
/// stays on one filesystem), fsync, rename. Readers see either the old or the new content.
/// The parent directory must exist.
pub fn write_file(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let tmp = sibling(path, "tmp");
    let write = || -> std::io::Result<()> {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)
    };
    if let Err(e) = write() {
        let _ = fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    sync_dir(parent_dir(path));
    Ok(())
}

/// A report or run directory under construction. Write into [`StagedDir::path`], then
/// [`StagedDir::commit`] to move it to its final place. Dropping it uncommitted (an error, an
/// interrupt, a panic) deletes the staging directory and leaves any earlier output untouched.
#[derive(Debug)]
pub struct StagedDir {
    final_dir: PathBuf,
    tmp: PathBuf,
    what: Output,
    force: bool,
    committed: bool,
}

impl StagedDir {
    /// Stage `final_dir` as a `what`. Fails with [`Error::Refused`] if it exists and is not an
    /// earlier output of the same kind (see [`check_replaceable`]), with [`Error::Exists`] if
    /// it exists and `force` is false. Missing parent directories are created; leftovers of
    /// dead processes beside it are cleaned first.
    pub fn new(final_dir: impl AsRef<Path>, what: Output, force: bool) -> Result<Self> {
        let final_dir = final_dir.as_ref().to_path_buf();
        let Some(name) = final_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
        else {
            return Err(Error::config(
                "output directory",
                format!("`{}` has no final component", final_dir.display()),
            ));
        };
        check_replaceable(&final_dir, what)?;
        if !force && fs::symlink_metadata(&final_dir).is_ok() {
            return Err(Error::Exists { path: final_dir });
        }
        let parent = parent_dir(&final_dir);
        if let Some(file) = file_in_the_way(parent) {
            return Err(Error::refused(
                &file,
                format!(
                    "is a file, so `{}` cannot be created below it",
                    final_dir.display()
                ),
            ));
        }
        fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        clean_leftovers(parent);
        let marker = Marker {
            kind: what.kind().into(),
            command: what.command().into(),
            host: host_name(),
            pid: std::process::id(),
        };
        loop {
            let tmp = sibling(&final_dir, "tmp");
            match fs::create_dir(&tmp) {
                Ok(()) => {
                    let staged = StagedDir {
                        final_dir,
                        tmp,
                        what,
                        force,
                        committed: false,
                    };
                    write_json(staged.tmp.join(MARKER), &marker)?;
                    return Ok(staged);
                }
                // A leftover of a killed process that had our pid: take the next number.
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) if e.raw_os_error() == Some(libc::ENAMETOOLONG) => {
                    let tmp_name = tmp.file_name().map_or(0, |n| n.len());
                    return Err(Error::config(
                        "--out",
                        format!(
                            "must have a last component of at most {} bytes, not {}: its staging name `.<name>.tmp-<pid>-<n>` would have {tmp_name}, over the filesystem's 255",
                            name.len().saturating_sub(tmp_name.saturating_sub(255)),
                            name.len()
                        ),
                    ));
                }
                Err(e) => return Err(Error::io(tmp, e)),
            }
        }
    }

    /// The staging directory to write into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Where the directory goes on commit.
    pub fn final_path(&self) -> &Path {
        &self.final_dir
    }

    /// Move the staged directory into place, replacing an existing one (only if `force` was
    /// given and it is still replaceable). The two are swapped in one atomic rename, so there
    /// is always a complete directory at the final path, also when two processes commit to it
    /// at once (the last one wins).
    pub fn commit(mut self) -> Result<PathBuf> {
        let parent = parent_dir(&self.final_dir).to_path_buf();
        loop {
            // symlink_metadata: a dangling symlink at the final path still counts as existing.
            let exists = fs::symlink_metadata(&self.final_dir).is_ok();
            if !exists {
                match fs::rename(&self.tmp, &self.final_dir) {
                    Ok(()) => break,
                    // Another process committed in between: replace its output instead.
                    Err(e)
                        if e.kind() == std::io::ErrorKind::AlreadyExists
                            || e.raw_os_error() == Some(libc::ENOTEMPTY) =>
                    {
                        continue
                    }
                    Err(e) => return Err(Error::io(&self.final_dir, e)),
                }
            }
            if !self.force {
                return Err(Error::Exists {
                    path: self.final_dir.clone(),
                });
            }
            // Checked again: hours may have passed since `new`.
            check_replaceable(&self.final_dir, self.what)?;
            match exchange(&self.tmp, &self.final_dir) {
                Ok(()) => {
                    // The staging path now holds the old directory.
                    self.committed = true;
                    sync_dir(&parent);
                    remove_any(&self.tmp);
                    return Ok(self.final_dir.clone());
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e)
                    if e.kind() == std::io::ErrorKind::Unsupported
                        || e.raw_os_error() == Some(libc::EINVAL)
                        || e.raw_os_error() == Some(libc::ENOSYS) =>
                {
                    // No atomic exchange here: move the old one aside, then restore it if the
                    // second rename fails.
                    let backup = sibling(&self.final_dir, "old");
                    match fs::rename(&self.final_dir, &backup) {
                        Ok(()) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                        Err(e) => return Err(Error::io(&self.final_dir, e)),
                    }
                    if let Err(e) = fs::rename(&self.tmp, &self.final_dir) {
                        let _ = fs::rename(&backup, &self.final_dir);
                        return Err(Error::io(&self.final_dir, e));
                    }
                    self.committed = true;
                    sync_dir(&parent);
                    remove_any(&backup);
                    return Ok(self.final_dir.clone());
                }
                Err(e) => return Err(Error::io(&self.final_dir, e)),
            }
        }
        self.committed = true;
        sync_dir(&parent);
        Ok(self.final_dir.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Fail before hours of work if `out` could not be written as a `what` (refused, existing
/// without `force`, or not creatable): a staging directory is made and removed again.
pub fn check_writable(out: &Path, what: Output, force: bool) -> Result<()> {
    drop(StagedDir::new(out, what, force)?);
    Ok(())
}
