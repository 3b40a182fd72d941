//! The named analyses of `analyses/`, compiled into the binary so that a named analysis runs
//! from any directory exactly as checked in.

use std::path::Path;

use crate::config::Config;
use crate::error::{Error, Result};

/// (name, TOML text) of every named training analysis.
pub const TRAINING: &[(&str, &str)] = &[
    ("dlg", include_str!("../analyses/dlg.toml")),
    ("no-limit", include_str!("../analyses/no-limit.toml")),
    ("memory", include_str!("../analyses/memory.toml")),
    ("waiting", include_str!("../analyses/waiting.toml")),
    ("upper", include_str!("../analyses/upper.toml")),
    ("lower", include_str!("../analyses/lower.toml")),
    // The DIAL paper's switch riddle, a sanity benchmark of the engine (n = 3 and n = 4).
    ("switch", include_str!("../analyses/switch.toml")),
    ("switch-4", include_str!("../analyses/switch-4.toml")),
];

/// The first comment line of an analysis: what it is.
pub fn describe(text: &str) -> String {
    text.lines()
        .take_while(|l| l.starts_with('#'))
        .map(|l| l.trim_start_matches('#').trim())
        .collect::<Vec<_>>()
        .join(" ")
}

/// A named analysis, or a path to a TOML file.
pub fn load(name_or_path: &str) -> Result<(String, Config)> {
    if let Some((name, text)) = TRAINING.iter().find(|(n, _)| *n == name_or_path) {
        return Ok((
            name.to_string(),
            Config::from_toml(text, &format!("analyses/{name}.toml"))?,
        ));
    }
    let path = Path::new(name_or_path);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::config(
                "analysis",
                format!(
                    "`{}` cannot be read ({e}); must be a named analysis (`dlg-analyze analyses` lists them) or a readable TOML file",
                    path.display()
                ),
            )
        })?;
        let stem = path
            .file_stem()
            .map_or("run".to_string(), |s| s.to_string_lossy().into_owned());
        return Ok((stem, Config::from_toml(&text, &path.display().to_string())?));
    }
    let names: Vec<&str> = TRAINING.iter().map(|(n, _)| *n).collect();
    Err(Error::config(
        "analysis",
        format!(
            "unknown analysis `{name_or_path}`; allowed: {} or a path to a .toml file",
            names.join(", ")
        ),
    ))
}
