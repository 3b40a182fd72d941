//! Progress off a terminal, as under nohup, GNU parallel or Slurm: with stderr piped the
//! binary prints a plain line per run every `DLG_ANALYZE_PROGRESS_SECONDS` (run, epoch / total,
//! last test, ETA) and one per finished run, counting every run of the plan over all waves.

use std::process::Command;

fn dlg(args: &[&str], interval: &str, dir: &std::path::Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(args)
        .env("DLG_ANALYZE_PROGRESS_SECONDS", interval)
        .current_dir(dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {err}");
    err
}

/// The epochs of the progress lines of run `label`, in order.
fn epochs_of(err: &str, label: &str, total: usize) -> Vec<usize> {
    let prefix = format!("{label}: epoch ");
    err.lines()
        .filter_map(|l| l.strip_prefix(&prefix))
        .map(|rest| {
            let (pos, rest) = rest.split_once('/').unwrap();
            assert!(rest.starts_with(&format!("{total}, ")), "{rest}");
            assert!(rest.contains(" elapsed, eta "), "{rest}");
            pos.parse().unwrap()
        })
        .collect()
}

mod common;

/// [`common::H4_ONE_SEED`] into `--out`.
const H4: [&str; 9] = {
    let h = common::H4_ONE_SEED;
    [h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], "--out"]
};

#[test]
fn lines_off_a_terminal_name_each_run_and_count_every_run_of_the_plan() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = H4.to_vec();
    args.push("every-epoch");
    let err = dlg(&args, "0", dir.path());
    for label in ["waiting s1", "waiting-matched s1", "dlg-correct s1"] {
        let e = epochs_of(&err, label, 600);
        assert!(e.len() > 500, "{label}: {} lines\n{err:.2000}", e.len());
        assert!(e.windows(2).all(|w| w[0] < w[1]), "{label}: {e:?}");
        let done: Vec<&str> = err
            .lines()
            .filter(|l| l.starts_with(&format!("{label}: finished, 600 epochs in ")))
            .collect();
        assert_eq!(done.len(), 1, "{label}\n{err:.2000}");
        assert!(done[0].contains("last test "), "{}", done[0]);
    }
    // The count runs over the whole plan, across the second wave, not from 0 in each.
    for k in 1..=3 {
        let n = err
            .lines()
            .filter(|l| l.ends_with(&format!("({k} of 3 runs finished)")))
            .count();
        assert_eq!(n, 1, "{k} of 3\n{err:.2000}");
    }
    // A long interval: only the finished lines.
    let mut args = H4.to_vec();
    args.push("long-interval");
    let err = dlg(&args, "1000", dir.path());
    assert!(!err.contains(": epoch "), "{err}");
    assert_eq!(err.matches(" runs finished)").count(), 3, "{err}");
    for mode in ["none", "bars"] {
        let mut args = H4.to_vec();
        let out = format!("mode-{mode}");
        args.extend_from_slice(&[&out, "--progress", mode]);
        let err = dlg(&args, "0", dir.path());
        assert!(
            !err.contains(": epoch ") && !err.contains("finished"),
            "{mode}: {err}"
        );
    }
}

#[test]
fn a_single_run_prints_lines_too_and_bad_modes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let err = dlg(
        &["train", "switch", "--epochs", "30", "--out", "run"],
        "0",
        dir.path(),
    );
    let e = epochs_of(&err, "switch", 30);
    assert_eq!(e, (1..30).collect::<Vec<_>>(), "{err}");
    assert!(err.contains("switch: finished, 30 epochs in "), "{err}");
    assert!(!err.contains("runs finished"), "{err}");
    let quiet = dlg(
        &[
            "train", "switch", "--epochs", "30", "--out", "run2", "--quiet",
        ],
        "0",
        dir.path(),
    );
    assert!(!quiet.contains("switch: "), "{quiet}");
    let out = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(["switch", "--quick", "--progress", "sideways"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sideways") && err.contains("auto, bars, lines, none"),
        "{err}"
    );
}
