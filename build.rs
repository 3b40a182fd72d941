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
        for (what, rel) in [
            ("--git-dir", "HEAD"),
            ("--git-dir", "index"),
            ("--git-common-dir", "packed-refs"),
        ] {
            if let Some(d) = git(&dir, &["rev-parse", what]) {
                println!("cargo:rerun-if-changed={}", dir.join(d).join(rel).display());
            }
        }
        if let (Some(d), Some(r)) = (
            git(&dir, &["rev-parse", "--git-common-dir"]),
            git(&dir, &["rev-parse", "--symbolic-full-name", "HEAD"]),
        ) {
            println!("cargo:rerun-if-changed={}", dir.join(d).join(r).display());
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
