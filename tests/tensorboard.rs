//! `--tensorboard DIR`: TensorBoard event files written as runs train, one run per
//! subdirectory, read back here by an independent reader of the TFRecord format (lengths and
//! data checked against their masked CRC-32C) and of the `Event` protocol buffers, and set
//! against the run's own epochs.csv.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

/// CRC-32C, bitwise (independent of the product's table).
fn crc32c(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0x82F6_3B78
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn masked(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(b: &[u8], i: &mut usize) -> u64 {
    let (mut v, mut shift) = (0u64, 0);
    loop {
        let x = b[*i];
        *i += 1;
        v |= ((x & 0x7f) as u64) << shift;
        if x & 0x80 == 0 {
            return v;
        }
        shift += 7;
    }
}

/// The protobuf fields of `b`: (field number, wire type, value bytes or varint).
fn fields(b: &[u8]) -> Vec<(u64, u64, Vec<u8>, u64)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let key = varint(b, &mut i);
        let (field, wire) = (key >> 3, key & 7);
        match wire {
            0 => {
                let v = varint(b, &mut i);
                out.push((field, wire, Vec::new(), v));
            }
            1 => {
                out.push((field, wire, b[i..i + 8].to_vec(), 0));
                i += 8;
            }
            2 => {
                let n = varint(b, &mut i) as usize;
                out.push((field, wire, b[i..i + n].to_vec(), 0));
                i += n;
            }
            5 => {
                out.push((field, wire, b[i..i + 4].to_vec(), 0));
                i += 4;
            }
            w => panic!("wire type {w}"),
        }
    }
    out
}

/// An event file: its file version, and per step the scalars (tag -> value).
fn read_events(path: &Path) -> (String, BTreeMap<u64, BTreeMap<String, f32>>) {
    let b = std::fs::read(path).unwrap();
    let mut i = 0;
    let mut version = String::new();
    let mut steps: BTreeMap<u64, BTreeMap<String, f32>> = BTreeMap::new();
    while i < b.len() {
        let len_bytes = &b[i..i + 8];
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(b[i + 8..i + 12].try_into().unwrap());
        assert_eq!(crc, masked(len_bytes), "length CRC at byte {i}");
        let data = &b[i + 12..i + 12 + len];
        let dcrc = u32::from_le_bytes(b[i + 12 + len..i + 16 + len].try_into().unwrap());
        assert_eq!(dcrc, masked(data), "data CRC at byte {i}");
        i += 16 + len;
        let mut step = 0;
        let mut values = BTreeMap::new();
        for (f, wire, bytes, v) in fields(data) {
            match (f, wire) {
                (1, 1) => {
                    let t = f64::from_le_bytes(bytes.try_into().unwrap());
                    assert!(t > 1.6e9, "wall time {t}");
                }
                (2, 0) => step = v,
                (3, 2) => version = String::from_utf8(bytes).unwrap(),
                (5, 2) => {
                    for (vf, _, value, _) in fields(&bytes) {
                        assert_eq!(vf, 1);
                        let mut tag = String::new();
                        let mut x = f32::NAN;
                        for (k, _, b, _) in fields(&value) {
                            match k {
                                1 => tag = String::from_utf8(b).unwrap(),
                                2 => x = f32::from_le_bytes(b.try_into().unwrap()),
                                k => panic!("Value field {k}"),
                            }
                        }
                        values.insert(tag, x);
                    }
                }
                other => panic!("Event field {other:?}"),
            }
        }
        if !values.is_empty() {
            assert!(steps.insert(step, values).is_none(), "step {step} twice");
        }
    }
    (version, steps)
}

/// The one event file of a run's subdirectory.
fn event_file(dir: &Path) -> std::path::PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("events.out.tfevents."), "{name}");
    files[0].clone()
}

/// Every epoch of the run directory's epochs.csv has its event, with the same values (as
/// f32), and the test success exactly where the run tested.
fn check_against_epochs(events: &Path, run: &Path) {
    let (version, steps) = read_events(events);
    assert_eq!(version, "brain.Event:2");
    let csv = std::fs::read_to_string(run.join("epochs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ce, ct, cl, cg) = (
        col("epoch"),
        col("test_success"),
        col("td_loss"),
        col("grad_nonzero_frac"),
    );
    let mut n = 0;
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        let epoch: u64 = v[ce].parse().unwrap();
        let s = &steps[&epoch];
        assert_eq!(
            s["td_loss"],
            v[cl].parse::<f64>().unwrap() as f32,
            "epoch {epoch}"
        );
        assert_eq!(
            s["message_grad/nonzero_frac"],
            v[cg].parse::<f64>().unwrap() as f32
        );
        match v[ct] {
            "" => assert!(!s.contains_key("test_success"), "epoch {epoch}"),
            t => assert_eq!(s["test_success"], t.parse::<f64>().unwrap() as f32),
        }
        assert!(s.contains_key("step1_grad/mean_abs_nonzero"), "{s:?}");
        n += 1;
    }
    assert_eq!(n, steps.len(), "events of epochs the run does not have");
    assert!(n > 0);
}

fn dlg(args: &[&str], dir: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_train_run_writes_its_events_as_it_trains() {
    let dir = tempfile::tempdir().unwrap();
    dlg(
        &[
            "train",
            "waiting",
            "--epochs",
            "40",
            "--quiet",
            "--tensorboard",
            "tb",
            "--out",
            "run",
        ],
        dir.path(),
    );
    check_against_epochs(
        &event_file(&dir.path().join("tb/run")),
        &dir.path().join("run"),
    );
}

#[test]
fn a_report_writes_one_subdirectory_per_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = common::H4_ONE_SEED.to_vec();
    args.extend(["--quiet", "--tensorboard", "tb", "--out", "rep"]);
    dlg(&args, dir.path());
    let mut subdirs: Vec<String> = std::fs::read_dir(dir.path().join("tb"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    subdirs.sort();
    assert_eq!(
        subdirs,
        [
            "dlg-correct-seed1",
            "waiting-matched-seed1",
            "waiting-seed1"
        ]
    );
    for run in &subdirs {
        check_against_epochs(
            &event_file(&dir.path().join("tb").join(run)),
            &dir.path().join("rep-runs").join(run),
        );
    }
}
