//! Reading a run directory's CSV files back: complete or named as damaged, never half-read.
//! Every number where the schema has one must be finite (the product writes an undefined
//! value as an empty field), so a NaN or an infinity is damage, named by file, line and column.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use crate::probe::TrialRecord;

/// The columns of `probe_trials.csv`, in the order of [`probe_table`](super::probe_table).
pub const PROBE_COLUMNS: [&str; 12] = [
    "epoch",
    "trial",
    "sender",
    "receiver",
    "send_step",
    "bit",
    "logit",
    "message",
    "gradient",
    "sender_lever",
    "receiver_lever",
    "case",
];

/// Whether the file ends with a newline: a CSV cut inside its last row does not.
fn ends_with_newline(path: &Path) -> std::result::Result<bool, String> {
    let mut f =
        std::fs::File::open(path).map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?;
    let len = f
        .metadata()
        .map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?
        .len();
    if len == 0 {
        return Ok(false);
    }
    let mut last = [0u8];
    f.seek(SeekFrom::End(-1))
        .and_then(|_| f.read_exact(&mut last))
        .map_err(|e| format!("`{}`: cannot read: {e}", path.display()))?;
    Ok(last[0] == b'\n')
}

/// The reason a CSV field holding `NaN` or an infinity is damage: the product writes an
/// undefined value as an empty field, and every statistic it records is finite.
fn not_finite(file: &dyn std::fmt::Display, line: usize, column: &str, v: f64) -> String {
    format!("`{file}` line {line}: `{column}` is `{v}`, not a finite number (an undefined value is an empty field)")
}

/// The columns `names` of a CSV file as floats, each checked: present, finite, and (for
/// `required`) a number in every row. Errors name the file and, for a bad value, its line
/// and column.
pub fn read_columns(
    path: &Path,
    names: &[&str],
    required: &[&str],
) -> std::result::Result<Vec<Vec<Option<f64>>>, String> {
    let name = path.display();
    if !ends_with_newline(path)? {
        return Err(format!("`{name}`: the file ends inside a row (cut short)"));
    }
    let df = crate::report::table::read_csv(path).map_err(|e| format!("`{name}`: {e}"))?;
    names
        .iter()
        .map(|c| {
            if df.column(c).is_err() {
                return Err(format!("`{name}` line 1: the header has no `{c}` column"));
            }
            let v =
                crate::report::table::column_f64(&df, c).map_err(|e| format!("`{name}`: {e}"))?;
            if let Some((i, x)) = v
                .iter()
                .enumerate()
                .find_map(|(i, x)| x.filter(|x| !x.is_finite()).map(|x| (i, x)))
            {
                return Err(not_finite(&name, i + 2, c, x));
            }
            if required.contains(c) {
                if let Some(i) = v.iter().position(Option::is_none) {
                    return Err(format!("`{name}` line {}: `{c}` is empty", i + 2));
                }
            }
            Ok(v)
        })
        .collect()
}

/// `probe_trials.csv` of [`probe_table`](super::probe_table) back into records (every field checked).
pub fn read_probe_trials(path: &Path) -> std::result::Result<Vec<TrialRecord>, String> {
    let c = read_columns(path, &PROBE_COLUMNS, &PROBE_COLUMNS)?;
    let v = |j: usize, i: usize| c[j][i].unwrap_or_default();
    Ok((0..c[0].len())
        .map(|i| TrialRecord {
            epoch: v(0, i) as usize,
            trial: v(1, i) as usize,
            sender: v(2, i) as usize,
            receiver: v(3, i) as usize,
            send_step: v(4, i) as usize,
            bit: v(5, i) as usize,
            logit: v(6, i) as f32,
            message: v(7, i) as f32,
            gradient: v(8, i) as f32,
            sender_lever: v(9, i) as u32,
            receiver_lever: v(10, i) as u32,
            case: v(11, i) as u8,
        })
        .collect())
}

/// The columns of `epochs.csv` that every row fills (the others are empty where not measured).
const REQUIRED_COLUMNS: [&str; 4] = ["epoch", "train_success", "td_loss", "grad_count"];
/// The same for a hierarchical run, which has a TD loss per level.
pub(super) const HIERARCHY_REQUIRED_COLUMNS: [&str; 5] = [
    "epoch",
    "train_success",
    "upper_td_loss",
    "lower_td_loss",
    "grad_count",
];

/// A finished run directory as read back by [`read_run_dir`].
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// `run.json`.
    pub info: serde_json::Value,
    /// The header of `epochs.csv`.
    pub columns: Vec<String>,
    /// Its rows, one value per column (None: empty field).
    pub rows: Vec<Vec<Option<f64>>>,
}

impl RunFiles {
    /// The values of column `name` (None for a column the file does not have).
    pub fn column(&self, name: &str) -> Option<Vec<Option<f64>>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

/// Read the run directory `dir` and check that it is complete: `run.json` parses and names its
/// epochs, `epochs.csv` parses fully (every row as wide as the header, every required field a
/// number, the file ends with its last row's newline), its epochs count 1, 2, ... and their
/// number is the one `run.json` records (the epochs run, an early stop included). A damaged
/// run gives `Err` with a one-line reason naming the file and, where there is one, the line.
pub fn read_run_dir(dir: &Path) -> std::result::Result<RunFiles, String> {
    read_run_dir_with(dir, &REQUIRED_COLUMNS)
}

/// [`read_run_dir`] with the columns every row of `epochs.csv` must fill.
pub(super) fn read_run_dir_with(
    dir: &Path,
    required: &[&str],
) -> std::result::Result<RunFiles, String> {
    let info_path = dir.join("run.json");
    let info_text = std::fs::read_to_string(&info_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", info_path.display()))?;
    let info: serde_json::Value = serde_json::from_str(&info_text)
        .map_err(|e| format!("`{}`: not valid JSON: {e}", info_path.display()))?;
    let epochs = info["epochs"]
        .as_u64()
        .ok_or_else(|| format!("`{}`: no `epochs` count", info_path.display()))?;
    let csv = dir.join("epochs.csv");
    let (columns, rows) = read_epochs_csv(&csv, required)?;
    let name = csv.display();
    if rows.len() as u64 != epochs {
        return Err(format!(
            "`{name}`: {} epoch rows, but `{}` records {epochs} epochs",
            rows.len(),
            info_path.display()
        ));
    }
    Ok(RunFiles {
        info,
        columns,
        rows,
    })
}

/// The header of an `epochs.csv` and its rows, one value per column (None: empty field).
pub type EpochsCsv = (Vec<String>, Vec<Vec<Option<f64>>>);

/// The `epochs.csv` of a run (flat or hierarchical) parsed fully: every row as wide as the
/// header, every field of a `required` column a number (the others a number or empty), the
/// file ends with its last row's newline, its epochs count 1, 2, ... Returns the header and
/// the rows; a damaged file gives a one-line reason naming the file and the line.
pub fn read_epochs_csv(csv: &Path, required: &[&str]) -> std::result::Result<EpochsCsv, String> {
    let name = csv.display();
    let text = std::fs::read_to_string(csv).map_err(|e| format!("`{name}`: cannot read: {e}"))?;
    if !text.ends_with('\n') {
        return Err(format!(
            "`{name}` line {}: the file ends inside a row (cut short)",
            text.lines().count()
        ));
    }
    let mut lines = text.lines();
    let columns: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    if let Some(c) = required.iter().find(|c| !columns.iter().any(|h| h == *c)) {
        return Err(format!("`{name}` line 1: the header has no `{c}` column"));
    }
    let required: Vec<bool> = columns
        .iter()
        .map(|c| required.contains(&c.as_str()))
        .collect();
    let epoch_col = columns
        .iter()
        .position(|c| c == "epoch")
        .ok_or_else(|| format!("`{name}` line 1: the header has no `epoch` column"))?;
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != columns.len() {
            return Err(format!(
                "`{name}` line {line_no}: {} fields, the header has {}",
                fields.len(),
                columns.len()
            ));
        }
        let mut row = Vec::with_capacity(fields.len());
        for (j, f) in fields.iter().enumerate() {
            if f.is_empty() {
                if required[j] {
                    return Err(format!(
                        "`{name}` line {line_no}: `{}` is empty",
                        columns[j]
                    ));
                }
                row.push(None);
                continue;
            }
            let v: f64 = f.parse().map_err(|_| {
                format!(
                    "`{name}` line {line_no}: `{}` is `{f}`, not a number",
                    columns[j]
                )
            })?;
            if !v.is_finite() {
                return Err(not_finite(&name, line_no, &columns[j], v));
            }
            row.push(Some(v));
        }
        if row[epoch_col] != Some((i + 1) as f64) {
            return Err(format!(
                "`{name}` line {line_no}: epoch {} where {} was expected",
                fields[epoch_col],
                i + 1
            ));
        }
        rows.push(row);
    }
    Ok((columns, rows))
}
