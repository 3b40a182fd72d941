//! Typed column tables written as CSV through polars, plus the helpers that read them back.
//! Floats are written in polars' default shortest round-trip form, so a value read back is
//! bit-identical to the value written and the same table always gives the same bytes.

use std::io::Cursor;
use std::path::Path;

use polars_core::prelude::*;
use polars_io::prelude::*;

use crate::error::{Error, Result};
use crate::report::atomic::write_file;

/// One column's values, kept typed until the frame is built.
#[derive(Debug, Clone)]
enum Values {
    F64(Vec<Option<f64>>),
    I64(Vec<i64>),
    U64(Vec<Option<u64>>),
    Str(Vec<String>),
}

impl Values {
    fn len(&self) -> usize {
        match self {
            Values::F64(v) => v.len(),
            Values::I64(v) => v.len(),
            Values::U64(v) => v.len(),
            Values::Str(v) => v.len(),
        }
    }
}

/// A table built column by column; columns keep the order in which they were added.
#[derive(Debug, Clone, Default)]
pub struct Table {
    columns: Vec<(String, Values)>,
}

impl Table {
    pub fn new() -> Self {
        Self::default()
    }

    fn push(mut self, name: &str, v: Values) -> Self {
        self.columns.push((name.to_string(), v));
        self
    }

    /// A float column. A non-finite value (an undefined statistic, e.g. a mean over nothing)
    /// is written as an empty cell, never as `NaN` or `inf`: every reader of the product's
    /// CSVs takes a non-finite number for damage.
    pub fn col_f64(self, name: &str, values: Vec<f64>) -> Self {
        self.col_opt_f64(name, values.into_iter().map(Some).collect())
    }

    /// A float column with missing values; `None` (and, as in [`Table::col_f64`], a
    /// non-finite value) becomes an empty cell.
    pub fn col_opt_f64(self, name: &str, values: Vec<Option<f64>>) -> Self {
        let v = values
            .into_iter()
            .map(|x| x.filter(|x| x.is_finite()))
            .collect();
        self.push(name, Values::F64(v))
    }

    pub fn col_i64(self, name: &str, values: Vec<i64>) -> Self {
        self.push(name, Values::I64(values))
    }

    pub fn col_u64(self, name: &str, values: Vec<u64>) -> Self {
        self.push(name, Values::U64(values.into_iter().map(Some).collect()))
    }

    /// A count column with missing values; `None` becomes an empty cell.
    pub fn col_opt_u64(self, name: &str, values: Vec<Option<u64>>) -> Self {
        self.push(name, Values::U64(values))
    }

    pub fn col_str<S: Into<String>>(self, name: &str, values: Vec<S>) -> Self {
        self.push(
            name,
            Values::Str(values.into_iter().map(Into::into).collect()),
        )
    }

    /// Number of rows (that of the first column; 0 without columns).
    pub fn height(&self) -> usize {
        self.columns.first().map_or(0, |(_, v)| v.len())
    }

    /// The table as a polars frame. Fails if column lengths differ or a name repeats.
    pub fn to_dataframe(&self) -> Result<DataFrame> {
        let height = self.height();
        for (name, v) in &self.columns {
            if v.len() != height {
                return Err(Error::Csv(format!(
                    "column `{name}` has {} rows, but `{}` has {height}",
                    v.len(),
                    self.columns[0].0
                )));
            }
        }
        let cols: Vec<Column> = self
            .columns
            .iter()
            .map(|(name, v)| {
                let name = PlSmallStr::from_str(name);
                match v {
                    Values::F64(x) => Column::new(name, x),
                    Values::I64(x) => Column::new(name, x),
                    Values::U64(x) => Column::new(name, x),
                    Values::Str(x) => Column::new(name, x),
                }
            })
            .collect();
        Ok(DataFrame::new_infer_height(cols)?)
    }

    /// The CSV text (header line, `,` separator, `\n` line ends).
    pub fn to_csv_bytes(&self) -> Result<Vec<u8>> {
        let mut df = self.to_dataframe()?;
        let mut buf = Vec::new();
        // No float precision/scientific option: polars' default is the shortest string that
        // parses back to the same f64, which is both exact and deterministic.
        CsvWriter::new(&mut buf)
            .include_header(true)
            .finish(&mut df)?;
        Ok(buf)
    }

    /// Write the table to `path` atomically.
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path, &self.to_csv_bytes()?)
    }
}

/// Read a CSV file with a header row. Column types are inferred from the whole file, so a
/// float column whose first rows are empty is not mistaken for text.
pub fn read_csv(path: impl AsRef<Path>) -> Result<DataFrame> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    CsvReadOptions::default()
        .with_has_header(true)
        .with_infer_schema_length(None)
        .into_reader_with_file_handle(Cursor::new(bytes))
        .finish()
        .map_err(|e| Error::Csv(format!("{}: {e}", path.display())))
}

/// Column `name` as floats. Integer columns are converted; an all-empty column (which the
/// reader types as text or null) gives all `None`; empty cells are `None`.
pub fn column_f64(df: &DataFrame, name: &str) -> Result<Vec<Option<f64>>> {
    let col = df.column(name)?;
    match col.dtype() {
        DataType::Float64 => Ok(col.f64()?.iter().collect()),
        DataType::Null => Ok(vec![None; col.len()]),
        DataType::String => col
            .str()?
            .iter()
            .map(|cell| match cell.map(str::trim) {
                None | Some("") => Ok(None),
                Some(s) => s
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|_| Error::Csv(format!("column `{name}`: `{s}` is not a number"))),
            })
            .collect(),
        dt if dt.is_primitive_numeric() => {
            let c = col.cast(&DataType::Float64)?;
            Ok(c.f64()?.iter().collect())
        }
        dt => Err(Error::Csv(format!(
            "column `{name}` has type {dt}, expected numbers"
        ))),
    }
}
