//! What made an output: the binary's version, the git commit of the source it was built from
//! and whether that tree had uncommitted changes (both embedded by `build.rs`, "unknown" for a
//! build outside a git checkout), the rustc that compiled it, and at run time the CPU's SIMD
//! features and the kernel path taken (`model::kernels`). Recorded in every `run.json`,
//! `summary.json` and report page, and printed by `dlg-analyze --version`; nothing here
//! depends on the directory a command runs in.

use serde::{Deserialize, Serialize};

use crate::model::kernels;

/// The candle release the binary links (Cargo.toml's requirement).
pub const CANDLE_VERSION: &str = "0.11";

/// The binary and the machine it runs on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Build {
    pub version: String,
    pub candle: String,
    /// The source's commit; None when the build was not made in a git checkout of it.
    pub git_commit: Option<String>,
    /// Whether tracked files differed from that commit when the binary was built (None:
    /// unknown).
    pub git_dirty: Option<bool>,
    pub rustc: String,
    /// The CPU features the whole binary was compiled for.
    pub target_features: Vec<String>,
    /// The SIMD features this CPU has, of those the kernels can use.
    pub cpu_features: Vec<String>,
    /// The kernel path of this process (`DLG_ANALYZE_KERNELS`, else the widest the CPU has).
    pub kernels: String,
}

/// The features the kernels' paths depend on, as `is_x86_feature_detected!` names them.
#[cfg(target_arch = "x86_64")]
fn cpu_features() -> Vec<String> {
    macro_rules! detected {
        ($($f:tt),*) => {
            [$((
                $f,
                std::arch::is_x86_feature_detected!($f),
            )),*]
        };
    }
    detected!(
        "sse4.2", "avx", "avx2", "fma", "bmi2", "f16c", "avx512f", "avx512vl", "avx512bw",
        "avx512dq"
    )
    .into_iter()
    .filter(|(_, on)| *on)
    .map(|(f, _)| f.to_string())
    .collect()
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_features() -> Vec<String> {
    Vec::new()
}

/// `Some(value)` unless build.rs said "unknown".
fn known(value: &'static str) -> Option<&'static str> {
    (value != "unknown" && !value.is_empty()).then_some(value)
}

/// This binary on this machine.
pub fn current() -> Build {
    Build {
        version: env!("CARGO_PKG_VERSION").to_string(),
        candle: CANDLE_VERSION.to_string(),
        git_commit: known(env!("DLG_ANALYZE_GIT_COMMIT")).map(str::to_string),
        git_dirty: known(env!("DLG_ANALYZE_GIT_TREE")).map(|t| t == "dirty"),
        rustc: env!("DLG_ANALYZE_RUSTC").to_string(),
        target_features: env!("DLG_ANALYZE_TARGET_FEATURES")
            .split(',')
            .filter(|f| !f.is_empty())
            .map(str::to_string)
            .collect(),
        cpu_features: cpu_features(),
        kernels: match kernels::from_env() {
            Ok(k) => k.name().to_string(),
            Err(e) => format!("none ({e})"),
        },
    }
}

impl Build {
    /// "commit C" with the state of its tree, or why there is none.
    pub fn commit(&self) -> String {
        match (&self.git_commit, self.git_dirty) {
            (Some(c), Some(true)) => format!("git commit {c} with uncommitted changes"),
            (Some(c), _) => format!("git commit {c}"),
            (None, _) => "git commit unknown (not built in a git checkout)".to_string(),
        }
    }

    /// One line for a report page: version, source, compiler, kernel path and CPU.
    pub fn line(&self) -> String {
        format!(
            "dlg-analyze {} (candle {}), {}, {}, kernels {} (CPU: {})",
            self.version,
            self.candle,
            self.commit(),
            self.rustc,
            self.kernels,
            self.features()
        )
    }

    fn features(&self) -> String {
        if self.cpu_features.is_empty() {
            "no SIMD features detected".to_string()
        } else {
            self.cpu_features.join(" ")
        }
    }

    /// `dlg-analyze --version`, after the name and version.
    pub fn long_version(&self) -> String {
        format!(
            "{}\n{}\nbuilt by {} for target features {}\ncandle {}\nCPU features: {}\nkernels: {} ({}=generic|avx2|avx512 forces a path)",
            self.version,
            self.commit(),
            self.rustc,
            self.target_features.join(","),
            self.candle,
            self.features(),
            self.kernels,
            kernels::ENV
        )
    }
}
