//! Crash-safe output: files are written to a temporary sibling and renamed into place, and a
//! report directory is built in a staging directory that replaces the old one only on commit.
//! An interrupted or failed run therefore never leaves a half-written file or report behind.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::error::{Error, Result};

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

/// A report directory under construction. Write into [`StagedDir::path`], then
/// [`StagedDir::commit`] to move it to its final place. Dropping it uncommitted (an error, a
/// panic) deletes the staging directory and leaves any earlier report untouched.
#[derive(Debug)]
pub struct StagedDir {
    final_dir: PathBuf,
    tmp: PathBuf,
    force: bool,
    committed: bool,
}

impl StagedDir {
    /// Stage `final_dir`. Fails with [`Error::Exists`] if it exists and `force` is false.
    /// Missing parent directories are created.
    pub fn new(final_dir: impl AsRef<Path>, force: bool) -> Result<Self> {
        let final_dir = final_dir.as_ref().to_path_buf();
        if final_dir.file_name().is_none() {
            return Err(Error::config(
                "output directory",
                format!("`{}` has no final component", final_dir.display()),
            ));
        }
        if !force && final_dir.exists() {
            return Err(Error::Exists { path: final_dir });
        }
        let parent = parent_dir(&final_dir);
        fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        loop {
            let tmp = sibling(&final_dir, "tmp");
            match fs::create_dir(&tmp) {
                Ok(()) => {
                    return Ok(StagedDir {
                        final_dir,
                        tmp,
                        force,
                        committed: false,
                    })
                }
                // A leftover of a killed process that had our pid: take the next number.
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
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
    /// given). The old directory is first renamed to a backup and restored if the second rename
    /// fails, so there is always a complete report at the final path or the old one is back.
    pub fn commit(mut self) -> Result<PathBuf> {
        let parent = parent_dir(&self.final_dir).to_path_buf();
        // symlink_metadata: a dangling symlink at the final path still counts as existing.
        let exists = fs::symlink_metadata(&self.final_dir).is_ok();
        if exists && !self.force {
            return Err(Error::Exists {
                path: self.final_dir.clone(),
            });
        }
        if exists {
            let backup = sibling(&self.final_dir, "old");
            fs::rename(&self.final_dir, &backup).map_err(|e| Error::io(&self.final_dir, e))?;
            if let Err(e) = fs::rename(&self.tmp, &self.final_dir) {
                let _ = fs::rename(&backup, &self.final_dir);
                return Err(Error::io(&self.final_dir, e));
            }
            self.committed = true;
            sync_dir(&parent);
            // The new report is in place; a backup that cannot be removed only wastes space.
            if backup.is_dir() {
                let _ = fs::remove_dir_all(&backup);
            } else {
                let _ = fs::remove_file(&backup);
            }
        } else {
            fs::rename(&self.tmp, &self.final_dir).map_err(|e| Error::io(&self.final_dir, e))?;
            self.committed = true;
            sync_dir(&parent);
        }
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
