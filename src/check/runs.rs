//! The statistics of a set of `dlg-analyze train` run directories, as `check` compares them
//! with a baseline: per run its final test success (the last test in `epochs.csv`), the
//! final evaluation (`final.json`, when the run made one), the first epoch whose test success
//! reached 0.95, and the probe's gradient statistics at each checkpoint (`checkpoints.csv`);
//! each statistic is the mean over the runs that have it. A damaged run (any of its files cut
//! or unreadable) is named, never averaged in.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::learn::stop::Divergence;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::run::{read_columns, read_run_dir, recorded_divergence, FinalInfo};

/// The test success level of `first_epoch_test_success_095` (as `run.json` records it).
const LEVEL: f64 = 0.95;

/// What one run contributes.
struct RunStats {
    analysis: String,
    seed: u64,
    final_test_success: Option<f64>,
    first_epoch_095: Option<f64>,
    final_eval: Option<FinalInfo>,
    /// (checkpoint epoch, non-zero share, mean |gradient| of the non-zero ones)
    checkpoints: Vec<(u64, Option<f64>, Option<f64>)>,
    diverged: Option<Divergence>,
}

/// Read one run directory completely, or say why it is damaged.
fn read_run(dir: &Path) -> std::result::Result<RunStats, String> {
    let files = read_run_dir(dir)?;
    // The per-trial records a report reads: a cut file is named here too.
    for name in ["probe_trials.csv", crate::run::BATCH_COPIES] {
        let path = dir.join(name);
        if path.is_file() {
            crate::run::read_probe_trials(&path)
                .map_err(|e| format!("`{}`: {e}", path.display()))?;
        }
    }
    let tests: Vec<(f64, f64)> = files
        .column("epoch")
        .zip(files.column("test_success"))
        .map(|(e, t)| {
            e.into_iter()
                .zip(t)
                .filter_map(|(e, t)| Some((e?, t?)))
                .collect()
        })
        .unwrap_or_default();
    let final_path = dir.join("final.json");
    let final_eval = if final_path.is_file() {
        let text = std::fs::read_to_string(&final_path)
            .map_err(|e| format!("`{}`: cannot read: {e}", final_path.display()))?;
        Some(
            serde_json::from_str::<FinalInfo>(&text)
                .map_err(|e| format!("`{}`: not a final evaluation: {e}", final_path.display()))?,
        )
    } else {
        None
    };
    let cp_path = dir.join("checkpoints.csv");
    let checkpoints = if cp_path.is_file() {
        let names = ["epoch", "grad_nonzero_frac", "grad_mean_abs_nonzero"];
        let c = read_columns(&cp_path, &names, &names[..1])?;
        let mut out = Vec::new();
        for (i, e) in c[0].iter().enumerate() {
            let e = e
                .filter(|e| *e >= 0.0 && e.fract() == 0.0)
                .ok_or_else(|| format!("`{}` line {}: no epoch", cp_path.display(), i + 2))?;
            out.push((e as u64, c[1][i], c[2][i]));
        }
        out
    } else {
        Vec::new()
    };
    Ok(RunStats {
        diverged: recorded_divergence(&files.info)
            .map_err(|e| format!("`{}`: {e}", dir.display()))?,
        analysis: files.info["analysis"].as_str().unwrap_or("?").to_string(),
        seed: files.info["seed"].as_u64().unwrap_or(0),
        final_test_success: tests.last().map(|t| t.1),
        first_epoch_095: tests.iter().find(|t| t.1 >= LEVEL).map(|t| t.0),
        final_eval,
        checkpoints,
    })
}

/// The statistics over the run directories `dirs` (each the output of `dlg-analyze train`, of
/// one analysis). Damaged runs give an error naming every one of them and why.
pub fn runs_spread(dirs: &[PathBuf]) -> Result<HeadlineSpread> {
    let mut runs = Vec::new();
    let mut damaged = Vec::new();
    for d in dirs {
        match read_run(d) {
            Ok(r) => runs.push(r),
            Err(reason) => damaged.push(format!("`{}` ({reason})", d.display())),
        }
    }
    if !damaged.is_empty() {
        return Err(Error::config(
            "RUN_DIR",
            format!(
                "{} of {} run directories are damaged or no run directories, and are not averaged in: {}",
                damaged.len(),
                dirs.len(),
                damaged.join("; ")
            ),
        ));
    }
    let diverged: Vec<(String, Divergence)> = dirs
        .iter()
        .zip(&runs)
        .filter_map(|(d, r)| Some((d.display().to_string(), r.diverged.clone()?)))
        .collect();
    if !diverged.is_empty() {
        return Err(Error::Diverged(format!(
            "{}; check or write a baseline of the runs that finished",
            crate::run::diverged_runs_note(dirs.len(), &diverged)
        )));
    }
    let analyses: std::collections::BTreeSet<&str> =
        runs.iter().map(|r| r.analysis.as_str()).collect();
    if analyses.len() > 1 {
        return Err(Error::config(
            "RUN_DIR",
            format!(
                "the runs are of different analyses ({}); their mean would mix them: check one analysis at a time",
                analyses.into_iter().collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    let analysis = runs.first().map_or("?", |r| r.analysis.as_str());
    let seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
    let mut spread = HeadlineSpread::new(&format!("train {analysis}"), false, &seeds);
    let of = |f: &dyn Fn(&RunStats) -> Option<f64>, kind| {
        let v: Vec<f64> = runs
            .iter()
            .filter_map(f)
            .filter(|v| v.is_finite())
            .collect();
        Statistic::of(&v, kind)
    };
    spread.put(
        "final_test_success",
        of(&|r| r.final_test_success, Kind::Share),
    );
    spread.put(
        "reached_095_share",
        of(
            &|r| Some(f64::from(u8::from(r.first_epoch_095.is_some()))),
            Kind::Share,
        ),
    );
    // Over the runs that reached the level (their share is `reached_095_share`).
    spread.put(
        "first_epoch_test_success_095",
        of(&|r| r.first_epoch_095, Kind::Count),
    );
    spread.put(
        "final_success",
        of(&|r| r.final_eval.as_ref().map(|f| f.success), Kind::Share),
    );
    spread.put(
        "final_mi_bits",
        of(
            &|r| r.final_eval.as_ref().map(|f| f.mi_mm_bits_mean),
            Kind::Bits,
        ),
    );
    let mut at: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for r in &runs {
        for &(e, frac, mag) in &r.checkpoints {
            let slot = at.entry(e).or_default();
            slot.0.extend(frac.filter(|v| v.is_finite()));
            slot.1.extend(mag.filter(|v| v.is_finite()));
        }
    }
    for (e, (frac, mag)) in &at {
        spread.put(
            format!("nonzero_frac@{e}"),
            Statistic::of(frac, Kind::Share),
        );
        spread.put(
            format!("mean_abs_nonzero@{e}"),
            Statistic::of(mag, Kind::Magnitude),
        );
    }
    Ok(spread)
}
