//! Embeds what the binary was built from, so that a run records the source it came from and
//! not whatever repository it happens to run in: the git commit of this package's checkout and
//! whether its tracked files differed from that commit ("unknown" for a build outside a git
//! checkout, e.g. from a tarball), and the rustc version.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let dir = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    // Rebuilt when the sources change (the dirty flag) or the checkout moves to another commit.
    for p in [
        "build.rs",
        "Cargo.toml",
        "Cargo.lock",
        "src",
        "analyses",
        "fixtures",
    ] {
        println!("cargo:rerun-if-changed={p}");
    }
    // Only this package's own checkout counts: a tarball unpacked inside another repository
    // must not record that repository's commit.
    let top = git(&dir, &["rev-parse", "--show-toplevel"]).map(PathBuf::from);
    let own = top.is_some_and(|t| t.canonicalize().ok() == dir.canonicalize().ok());
    let (commit, dirty) = if own {
        let git_dir = git(&dir, &["rev-parse", "--git-dir"]).map(|d| dir.join(d));
        let common = git(&dir, &["rev-parse", "--git-common-dir"]).map(|d| dir.join(d));
        let branch = git(&dir, &["rev-parse", "--symbolic-full-name", "HEAD"]);
        let watched = [
            git_dir.as_ref().map(|d| d.join("HEAD")),
            git_dir.as_ref().map(|d| d.join("index")),
            common.as_ref().map(|d| d.join("packed-refs")),
            common.as_ref().zip(branch.as_ref()).map(|(d, b)| d.join(b)),
        ];
        // Only files that exist: cargo reruns a build script on every build while a watched
        // file is missing (a branch's ref lives in packed-refs or its own file).
        for p in watched.into_iter().flatten().filter(|p| p.exists()) {
            println!("cargo:rerun-if-changed={}", p.display());
        }
        let commit = git(&dir, &["rev-parse", "HEAD"]);
        let dirty = git(&dir, &["status", "--porcelain", "--untracked-files=no"]).map(|s| {
            if s.is_empty() {
                "clean"
            } else {
                "dirty"
            }
        });
        (commit, dirty)
    } else {
        (None, None)
    };
    println!(
        "cargo:rustc-env=DLG_ANALYZE_GIT_COMMIT={}",
        commit.as_deref().unwrap_or("unknown")
    );
    println!(
        "cargo:rustc-env=DLG_ANALYZE_GIT_TREE={}",
        dirty.unwrap_or("unknown")
    );
    // The features the whole binary was compiled for (the kernels add wider paths at run time).
    println!(
        "cargo:rustc-env=DLG_ANALYZE_TARGET_FEATURES={}",
        std::env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default()
    );
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let version = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    println!(
        "cargo:rustc-env=DLG_ANALYZE_RUSTC={}",
        version.as_deref().unwrap_or("unknown")
    );
}
