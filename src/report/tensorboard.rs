//! TensorBoard event files, written as a run trains (`--tensorboard DIR`: one run per
//! subdirectory, so `tensorboard --logdir DIR` shows a report's runs while they train).
//!
//! The format is TensorFlow's, written here to avoid a TensorFlow dependency: a TFRecord file
//! (per record: the length as u64 little-endian, its masked CRC-32C, the data, the data's
//! masked CRC-32C) of `Event` protocol buffers: `wall_time` (field 1, double), `step` (2,
//! int64), `file_version` (3, string; the first event) or `summary` (5), a `Summary` of
//! `Value`s with `tag` (1, string) and `simple_value` (2, float).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// CRC-32C (Castagnoli), bytewise from a table built once.
pub fn crc32c(data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, e) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0x82F6_3B78 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *e = c;
        }
        t
    });
    !data.iter().fold(!0u32, |c, &b| {
        table[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8)
    })
}

/// TFRecord's masked CRC (so that a CRC of data holding CRCs stays well distributed).
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field (wire type 2).
fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, ((field as u64) << 3) | 2);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// One `Event`: the file version, or the scalars of one step.
fn event(wall_time: f64, step: u64, body: EventBody<'_>) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(0x09); // field 1, 64-bit
    e.extend_from_slice(&wall_time.to_le_bytes());
    if step > 0 {
        e.push(0x10); // field 2, varint
        varint(&mut e, step);
    }
    match body {
        EventBody::Version(v) => bytes_field(&mut e, 3, v.as_bytes()),
        EventBody::Scalars(values) => {
            let mut summary = Vec::new();
            for (tag, value) in values {
                let mut v = Vec::new();
                bytes_field(&mut v, 1, tag.as_bytes());
                v.push(0x15); // field 2, 32-bit
                v.extend_from_slice(&(*value as f32).to_le_bytes());
                bytes_field(&mut summary, 1, &v);
            }
            bytes_field(&mut e, 5, &summary);
        }
    }
    e
}

enum EventBody<'a> {
    Version(&'a str),
    Scalars(&'a [(&'a str, f64)]),
}

/// An event file being written, one run's.
pub struct EventWriter {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl EventWriter {
    /// A new event file in `dir` (created): `events.out.tfevents.<seconds>.dlg-analyze`, the
    /// name TensorBoard looks for.
    pub fn create(dir: &Path) -> Result<EventWriter> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let now = wall_time();
        let path = dir.join(format!(
            "events.out.tfevents.{}.dlg-analyze.{}",
            now as u64,
            std::process::id()
        ));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        let mut w = EventWriter {
            path,
            file: std::io::BufWriter::new(file),
        };
        w.record(&event(now, 0, EventBody::Version("brain.Event:2")))?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut r = Vec::with_capacity(data.len() + 16);
        r.extend_from_slice(&len);
        r.extend_from_slice(&masked_crc(&len).to_le_bytes());
        r.extend_from_slice(data);
        r.extend_from_slice(&masked_crc(data).to_le_bytes());
        self.file
            .write_all(&r)
            .map_err(|e| Error::io(&self.path, e))
    }

    /// The scalars of one step (non-finite values are left out), flushed so that TensorBoard
    /// sees them while the run trains.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f64)]) -> Result<()> {
        let finite: Vec<(&str, f64)> = values
            .iter()
            .copied()
            .filter(|(_, v)| v.is_finite())
            .collect();
        if finite.is_empty() {
            return Ok(());
        }
        self.record(&event(wall_time(), step, EventBody::Scalars(&finite)))?;
        self.file.flush().map_err(|e| Error::io(&self.path, e))
    }
}

/// `--tensorboard DIR` for one run: its events in `DIR/<run>/`, or nothing without the flag.
/// A failed write stops the writing, not the training; [`RunEvents::close`] reports it.
pub struct RunEvents {
    writer: Option<EventWriter>,
    failed: Option<Error>,
}

impl RunEvents {
    pub fn open(dir: Option<&Path>, run: &str) -> Result<RunEvents> {
        let writer = dir.map(|d| EventWriter::create(&d.join(run))).transpose()?;
        Ok(RunEvents {
            writer,
            failed: None,
        })
    }

    /// The scalars of one epoch.
    pub fn epoch(&mut self, epoch: usize, values: &[(&str, f64)]) {
        if let Some(w) = &mut self.writer {
            if let Err(e) = w.scalars(epoch as u64, values) {
                self.failed = Some(e);
                self.writer = None;
            }
        }
    }

    /// The end of the run: the first write error, if any.
    pub fn close(self) -> Result<()> {
        self.failed.map_or(Ok(()), Err)
    }
}

fn wall_time() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_its_check_value() {
        // The standard check value of CRC-32C.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }
}
