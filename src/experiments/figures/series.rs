//! Which runs form a series: `--label NAME=GLOB` flags, then the directory name without its
//! trailing `-seed<N>` (as `dlg-analyze train` names runs), else the run's game and cell.

use glob::{MatchOptions, Pattern};

use super::load::LoadedRun;
use crate::error::{Error, Result};
use crate::report::atomic::absolute;

/// One `--label NAME=GLOB`.
#[derive(Debug, Clone)]
pub struct Label {
    pub name: String,
    pub glob: String,
    pattern: Pattern,
}

impl Label {
    /// Parse `NAME=GLOB` (split at the first `=`).
    pub fn parse(s: &str) -> Result<Self> {
        let bad = |why: String| Error::config("--label", format!("must be NAME=GLOB, {why}"));
        let Some((name, glob)) = s.split_once('=') else {
            return Err(bad(format!("got `{s}` without `=`")));
        };
        let (name, glob) = (name.trim(), glob.trim());
        if name.is_empty() || glob.is_empty() {
            return Err(bad(format!("with a non-empty NAME and GLOB, got `{s}`")));
        }
        let pattern =
            Pattern::new(glob).map_err(|e| bad(format!("`{glob}` is not a glob pattern: {e}")))?;
        Ok(Self {
            name: name.to_string(),
            glob: glob.to_string(),
            pattern,
        })
    }

    /// Whether the label takes `run`: GLOB matches the directory's name, its path as given, or
    /// its absolute path (`*` also matches `/`).
    pub fn matches(&self, run: &LoadedRun) -> bool {
        let opts = MatchOptions::new();
        let abs = absolute(&run.dir);
        [
            run.name.as_str(),
            &run.dir.to_string_lossy(),
            &abs.to_string_lossy(),
        ]
        .iter()
        .any(|s| self.pattern.matches_with(s, opts))
    }
}

/// A series: its name and the indices of its runs (in the order given).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeriesRuns {
    pub name: String,
    pub runs: Vec<usize>,
    /// Named by a `--label` (false: by the runs' directory names or configuration).
    pub labelled: bool,
}

/// The series name of a run that no label takes.
pub fn default_name(run: &LoadedRun) -> String {
    match run.name.rsplit_once("-seed") {
        Some((stem, n))
            if !stem.is_empty() && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) =>
        {
            stem.to_string()
        }
        _ => run.config_name.clone(),
    }
}

/// Group `runs` into series: each run goes to the first label that matches it, else to the
/// series of [`default_name`]. Labelled series come first (in the order of the flags), then the
/// others in order of first appearance. A label matching no run is an error (a typo would
/// otherwise merge its runs into another series unnoticed).
pub fn group(runs: &[LoadedRun], labels: &[Label]) -> Result<Vec<SeriesRuns>> {
    fn add(name: &str, i: usize, labelled: bool, series: &mut Vec<SeriesRuns>) {
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => s.runs.push(i),
            None => series.push(SeriesRuns {
                name: name.to_string(),
                runs: vec![i],
                labelled,
            }),
        }
    }
    let mut series: Vec<SeriesRuns> = Vec::new();
    // Labelled series are created in flag order, so that their order does not depend on
    // which run comes first.
    for l in labels {
        if !series.iter().any(|s| s.name == l.name) {
            series.push(SeriesRuns {
                name: l.name.clone(),
                runs: Vec::new(),
                labelled: true,
            });
        }
    }
    let mut unlabelled = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        match labels.iter().find(|l| l.matches(r)) {
            Some(l) => add(&l.name, i, true, &mut series),
            None => unlabelled.push(i),
        }
    }
    for l in labels {
        if !runs.iter().any(|r| l.matches(r)) {
            return Err(Error::config(
                "--label",
                format!(
                    "`{}={}` matches none of the run directories (GLOB is matched against each directory's name, its path as given and its absolute path)",
                    l.name, l.glob
                ),
            ));
        }
    }
    for i in unlabelled {
        add(&default_name(&runs[i]), i, false, &mut series);
    }
    // A label whose runs all went to an earlier label.
    series.retain(|s| !s.runs.is_empty());
    Ok(series)
}

/// `name` as a file-name part: ASCII letters, digits, `.`, `_` and `-`; others become `-`.
pub fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '-'
            }
        })
        .collect();
    let s = s.trim_matches('.').to_string();
    if s.is_empty() {
        "series".into()
    } else {
        s
    }
}
