//! `dlg-analyze check BASELINE DIR...`: measured statistics against a regression baseline
//! (`statistics`: name -> {value, abs_tol}), as a table and, for CI systems, as JUnit XML.
//! DIR is a report directory (its `summary.json` headline) or a set of `dlg-analyze train`
//! run directories (the mean over the runs, `check/runs.rs`). Drift is a result, not an
//! error: the command exits 1 on it. `check --write-baseline FILE DIR...` writes the
//! baseline instead (`report::baseline`).

mod runs;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

pub use runs::runs_spread;

use crate::error::{Error, Result};
use crate::report::baseline::{baseline_json, HeadlineSpread};

/// One statistic of the baseline, checked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckRow {
    pub statistic: String,
    pub baseline: f64,
    /// None: the report does not have the statistic (counts as drift).
    pub measured: Option<f64>,
    pub tolerance: f64,
    pub ok: bool,
}

/// What `check` measures.
#[derive(Debug, Clone)]
pub enum Measured {
    /// A report's `summary.json`, and its path (for messages).
    Summary(serde_json::Value, PathBuf),
    /// The statistics over run directories.
    Runs(HeadlineSpread),
}

impl Measured {
    /// The measured value of statistic `k`.
    pub fn get(&self, k: &str) -> Option<f64> {
        match self {
            // Reports keep their statistics under `headline`; a few also at the top level.
            Measured::Summary(s, _) => s
                .get("headline")
                .and_then(|h| h.get(k))
                .or_else(|| {
                    s.get("headline_spread")?
                        .get("statistics")?
                        .get(k)?
                        .get("value")
                })
                .or_else(|| s.get(k))
                .and_then(|v| v.as_f64()),
            Measured::Runs(spread) => spread.statistics.get(k).map(|s| s.value),
        }
    }

    /// The statistics a baseline is made of.
    pub fn spread(&self) -> Result<HeadlineSpread> {
        match self {
            Measured::Summary(s, path) => {
                HeadlineSpread::from_summary(s, &path.display().to_string())
            }
            Measured::Runs(spread) => Ok(spread.clone()),
        }
    }
}

/// A JSON file (a baseline, a report's `summary.json`): a file that cannot be read (missing,
/// a directory) or parsed, or that repeats a key, is bad input (exit 2), named.
fn read_json(p: &Path) -> Result<serde_json::Value> {
    let bad = |m: String| Error::config(p.display().to_string(), m);
    let text = std::fs::read_to_string(p).map_err(|e| bad(format!("cannot be read: {e}")))?;
    serde_json::from_str::<strict::Json>(&text)
        .map(|j| j.0)
        .map_err(|e| bad(format!("is not valid JSON: {e}")))
}

/// JSON read into a `serde_json::Value` that refuses a repeated key (serde_json keeps the
/// last one silently, so a baseline edited by hand could check another value than it shows).
mod strict {
    use serde::de::{Deserialize, Deserializer, Error as _, MapAccess, SeqAccess, Visitor};
    use serde_json::{Map, Value};

    pub struct Json(pub Value);

    impl<'de> Deserialize<'de> for Json {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            d.deserialize_any(V).map(Json)
        }
    }

    struct V;

    impl<'de> Visitor<'de> for V {
        type Value = Value;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON value")
        }
        fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
            Ok(Value::Bool(v))
        }
        fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
            Ok(v.into())
        }
        fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
            Ok(v.into())
        }
        fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
            Ok(v.into())
        }
        fn visit_str<E>(self, v: &str) -> Result<Value, E> {
            Ok(Value::String(v.to_string()))
        }
        fn visit_unit<E>(self) -> Result<Value, E> {
            Ok(Value::Null)
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
            let mut out = Vec::new();
            while let Some(Json(v)) = seq.next_element()? {
                out.push(v);
            }
            Ok(Value::Array(out))
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
            let mut out = Map::new();
            while let Some(k) = map.next_key::<String>()? {
                if out.contains_key(&k) {
                    return Err(A::Error::custom(format!("the key `{k}` appears twice")));
                }
                let Json(v) = map.next_value()?;
                out.insert(k, v);
            }
            Ok(Value::Object(out))
        }
    }
}

/// Read `dirs`: one report directory (with a `summary.json`), or run directories.
pub fn read_measured(dirs: &[PathBuf]) -> Result<Measured> {
    let summary = |d: &Path| d.join("summary.json");
    match dirs {
        [] => Err(Error::config("DIR", "at least one directory is needed")),
        [d] if summary(d).is_file() => Ok(Measured::Summary(read_json(&summary(d))?, summary(d))),
        _ => {
            if let Some(d) = dirs.iter().find(|d| summary(d).is_file()) {
                return Err(Error::config(
                    "DIR",
                    format!(
                        "`{}` is a report directory: check one report directory, or only run directories",
                        d.display()
                    ),
                ));
            }
            if let [d] = dirs {
                if !d.join("run.json").exists() {
                    return Err(Error::config(
                        "DIR",
                        format!(
                            "must be a report directory with a summary.json or `dlg-analyze train` run directories ({} has neither summary.json nor run.json)",
                            d.display()
                        ),
                    ));
                }
            }
            Ok(Measured::Runs(runs_spread(dirs)?))
        }
    }
}

/// Compare `measured` with `baseline` (a regression file); `origin` names the baseline in
/// errors.
pub fn check_measured(
    baseline: &serde_json::Value,
    measured: &Measured,
    origin: &str,
) -> Result<Vec<CheckRow>> {
    let stats = baseline
        .get("statistics")
        .and_then(|s| s.as_object())
        .ok_or_else(|| Error::config(origin, "has no `statistics` object"))?;
    if stats.is_empty() {
        return Err(Error::config(
            origin,
            "has no statistics (`statistics` is empty), so it would check nothing",
        ));
    }
    stats
        .iter()
        .map(|(k, spec)| {
            let num = |field: &str| {
                spec.get(field).and_then(|v| v.as_f64()).ok_or_else(|| {
                    Error::config(
                        format!("{origin}: statistics.{k}.{field}"),
                        "must be a number",
                    )
                })
            };
            let (value, tol) = (num("value")?, num("abs_tol")?);
            if tol.is_nan() || tol < 0.0 {
                return Err(Error::config(
                    format!("{origin}: statistics.{k}.abs_tol"),
                    "must be a number >= 0",
                ));
            }
            let measured = measured.get(k);
            Ok(CheckRow {
                statistic: k.clone(),
                baseline: value,
                measured,
                tolerance: tol,
                ok: measured.is_some_and(|m| (m - value).abs() <= tol),
            })
        })
        .collect()
}

/// Read `baseline_path` and `dirs` (see [`read_measured`]) and check them.
pub fn check_dirs(baseline_path: &Path, dirs: &[PathBuf]) -> Result<Vec<CheckRow>> {
    let measured = read_measured(dirs)?;
    let baseline = read_json(baseline_path)?;
    check_measured(&baseline, &measured, &baseline_path.display().to_string())
}

/// Write the baseline of `dirs` (a report directory's `headline_spread`, or the statistics
/// over run directories) to `file`; an existing file only with `force`. Returns the number
/// of statistics.
pub fn write_baseline(dirs: &[PathBuf], file: &Path, force: bool) -> Result<usize> {
    if !force && file.exists() {
        return Err(Error::Exists {
            path: file.to_path_buf(),
        });
    }
    let spread = read_measured(dirs)?.spread()?;
    if spread.statistics.is_empty() {
        return Err(Error::config(
            "DIR",
            "has no statistics for a baseline (an empty headline_spread)",
        ));
    }
    crate::report::write_file(file, baseline_json(&spread).as_bytes())?;
    Ok(spread.statistics.len())
}

/// The whole command. `paths`: BASELINE DIR..., or only DIR... with `write`.
pub fn command(
    paths: &[PathBuf],
    junit: Option<&Path>,
    write: Option<&Path>,
    force: bool,
) -> Result<()> {
    if let Some(file) = write {
        if junit.is_some() {
            return Err(Error::config(
                "--junit",
                "is the result of a check; not with --write-baseline",
            ));
        }
        let n = write_baseline(paths, file, force)?;
        println!(
            "wrote regression baseline {} ({n} statistics)",
            file.display()
        );
        return Ok(());
    }
    let [baseline, dirs @ ..] = paths else {
        return Err(Error::config("BASELINE", "is missing"));
    };
    if dirs.is_empty() {
        return Err(Error::config(
            "DIR",
            "is missing: check BASELINE DIR... (a report directory or run directories)",
        ));
    }
    if let Some(path) = junit {
        crate::report::atomic::check_file_replaceable(
            path,
            "a JUnit file",
            |text| text.contains(JUNIT_SUITE),
            force,
            "pass --force to replace it, or choose another --junit FILE",
        )?;
    }
    let rows = check_dirs(baseline, dirs)?;
    print!("{}", render_table(&rows));
    if let Some(path) = junit {
        let suite = format!("dlg-analyze check {}", baseline.display());
        crate::report::write_file(path, junit_xml(&rows, &suite).as_bytes())?;
    }
    let drift: Vec<&str> = rows
        .iter()
        .filter(|r| !r.ok)
        .map(|r| r.statistic.as_str())
        .collect();
    if drift.is_empty() {
        Ok(())
    } else {
        Err(Error::Other(format!(
            "{} statistic(s) drifted from {}: {}",
            drift.len(),
            baseline.display(),
            drift.join(", ")
        )))
    }
}

/// Six decimals; small magnitudes (gradients, exact tolerances) in scientific notation so
/// that they do not print as 0.
fn num(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-3 {
        format!("{v:.4e}")
    } else {
        format!("{v:.6}")
    }
}

/// The table printed by `check`.
pub fn render_table(rows: &[CheckRow]) -> String {
    let w = rows
        .iter()
        .map(|r| r.statistic.len())
        .max()
        .unwrap_or(9)
        .max(9);
    let mut out = format!(
        "{:<w$}  {:>12}  {:>12}  {:>12}  result\n",
        "statistic", "baseline", "measured", "tolerance"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{:<w$}  {:>12}  {:>12}  {:>12}  {}",
            r.statistic,
            num(r.baseline),
            r.measured.map_or("missing".into(), num),
            num(r.tolerance),
            if r.ok { "ok" } else { "DRIFT" }
        );
    }
    let drift = rows.iter().filter(|r| !r.ok).count();
    let _ = writeln!(
        out,
        "{} of {} statistics within tolerance{}",
        rows.len() - drift,
        rows.len(),
        if drift > 0 {
            format!("; {drift} drifted")
        } else {
            String::new()
        }
    );
    out
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// What every JUnit file of `check` holds (its suite's name): the mark of a file that
/// `--junit` may replace.
const JUNIT_SUITE: &str = "<testsuite name=\"dlg-analyze check ";

/// The rows as a JUnit XML test suite: one test case per statistic, a failure per drift.
pub fn junit_xml(rows: &[CheckRow], suite: &str) -> String {
    let failures = rows.iter().filter(|r| !r.ok).count();
    let mut x = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\">\n",
        xml_escape(suite),
        rows.len()
    );
    for r in rows {
        let _ = write!(
            x,
            "    <testcase classname=\"{}\" name=\"{}\"",
            xml_escape(suite),
            xml_escape(&r.statistic)
        );
        if r.ok {
            x.push_str("/>\n");
        } else {
            let _ = write!(
                x,
                ">\n      <failure message=\"{}\"/>\n    </testcase>\n",
                xml_escape(&format!(
                    "measured {} against baseline {} ± {}",
                    r.measured.map_or("missing".into(), |m| m.to_string()),
                    r.baseline,
                    r.tolerance
                ))
            );
        }
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}
