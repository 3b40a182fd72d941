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

/// (name, TOML text) of every report's built-in settings; the report command of the same name
/// uses them unless `--config FILE` gives an edited copy (`switch-report` is `switch`'s).
pub const REPORTS: &[(&str, &str)] = &[
    ("gradflow", include_str!("../analyses/gradflow.toml")),
    ("hierarchy", include_str!("../analyses/hierarchy.toml")),
    ("hypothesis1", include_str!("../analyses/hypothesis1.toml")),
    ("hypothesis2", include_str!("../analyses/hypothesis2.toml")),
    ("hypothesis3", include_str!("../analyses/hypothesis3.toml")),
    ("hypothesis4", include_str!("../analyses/hypothesis4.toml")),
    (
        "hypothesis4-paper",
        include_str!("../analyses/hypothesis4-paper.toml"),
    ),
    (
        "switch-report",
        include_str!("../analyses/switch-report.toml"),
    ),
];

/// The built-in text of `analyses/NAME.toml`, a training analysis or a report's settings.
pub fn builtin(name: &str) -> Option<&'static str> {
    TRAINING
        .iter()
        .chain(REPORTS)
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
}

/// `dlg-analyze analyses NAME`: the built-in file, or an error naming every built-in one.
pub fn builtin_or_error(name: &str) -> Result<&'static str> {
    builtin(name).ok_or_else(|| {
        let names: Vec<&str> = TRAINING.iter().chain(REPORTS).map(|(n, _)| *n).collect();
        Error::config(
            "NAME",
            format!(
                "no built-in settings `{name}`; allowed: {}",
                names.join(", ")
            ),
        )
    })
}

/// The one line a command says when the working directory holds `analyses/NAME.toml` and it
/// differs from the built-in file: which of the two is used (`config`: the `--config` file, if
/// any) and how to use the other (`flag`: how a file is passed, e.g. `--config`). None when
/// there is no such file or it is the built-in one.
pub fn local_copy_note(name: &str, config: Option<&Path>, flag: &str) -> Option<String> {
    let builtin = builtin(name)?;
    let local = Path::new("analyses").join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&local).ok()?;
    if text == builtin {
        return None;
    }
    let local = local.display();
    Some(match config {
        None => format!(
            "note: using the built-in settings `{name}`, not `{local}` here, which differs from them; pass `{flag}{local}` to use that file"
        ),
        Some(c) => format!(
            "note: using `{flag}{}`; without it the built-in settings `{name}` are used, which differ from `{local}` here",
            c.display()
        ),
    })
}

/// The first comment paragraph of an analysis: what it is.
pub fn describe(text: &str) -> String {
    text.lines()
        .take_while(|l| l.starts_with('#') && l.trim() != "#")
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
