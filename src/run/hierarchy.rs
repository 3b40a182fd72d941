//! Hierarchical runs (`learn::hierarchy`): the same run directory as a flat run, with the two
//! levels' columns.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::read::{read_run_dir_with, HIERARCHY_REQUIRED_COLUMNS};
use super::{
    checkpoint_stats_table, grad_columns, write_final, write_record, RunFacts, RunInfo, RECORD,
};
use crate::config::HierarchyConfig;
use crate::error::Result;
use crate::learn::hierarchy::{GoalSample, HierarchyRow, HierarchyRun};
use crate::learn::stop::{Divergence, RunSeconds};
use crate::probe::messages::MessageEval;
use crate::probe::{EpisodeGrads, GradAccum};
use crate::report::atomic::{write_file, write_json};
use crate::report::table::Table;

/// The files of a hierarchical run directory, into an existing directory: `config.toml`,
/// `epochs.csv`, `checkpoints.csv`, `final.json` and `final_messages.csv`, [`RECORD`] and
/// `run.json`.
pub fn write_hierarchy_run_files(dir: &Path, analysis: &str, r: &HierarchyRun) -> Result<()> {
    let start = Instant::now();
    write_file(dir.join("config.toml"), r.config.to_toml().as_bytes())?;
    hierarchy_epochs_table(r).write_csv(dir.join("epochs.csv"))?;
    if !r.probe_summaries.is_empty() {
        checkpoint_stats_table(&r.probe_summaries).write_csv(dir.join("checkpoints.csv"))?;
    }
    write_final(dir, &r.final_eval)?;
    let record = HierarchyRecordRef {
        epochs: &r.epochs,
        probe_summaries: &r.probe_summaries,
        goals: &r.goals,
        final_eval: &r.final_eval,
        diverged: &r.diverged,
    };
    write_record(dir, &record)?;
    let info = RunInfo::of(RunFacts {
        analysis,
        seed: r.config.seed,
        game: "hierarchy".into(),
        epochs: r.epochs.len(),
        wall_seconds: r.wall_seconds,
        seconds: RunSeconds {
            writing: start.elapsed().as_secs_f64(),
            ..r.seconds
        },
        tests: r
            .epochs
            .iter()
            .filter_map(|e| Some((e.stats.epoch, e.test?.0)))
            .collect(),
        diverged: &r.diverged,
    });
    write_json(dir.join("run.json"), &info)
}

#[derive(Serialize)]
struct HierarchyRecordRef<'a> {
    epochs: &'a [HierarchyRow],
    probe_summaries: &'a [(usize, EpisodeGrads)],
    goals: &'a [GoalSample],
    final_eval: &'a Option<MessageEval>,
    #[serde(skip_serializing_if = "Option::is_none")]
    diverged: &'a Option<Divergence>,
}

#[derive(serde::Deserialize)]
struct HierarchyRecordOwned {
    epochs: Vec<HierarchyRow>,
    probe_summaries: Vec<(usize, EpisodeGrads)>,
    goals: Vec<GoalSample>,
    final_eval: Option<MessageEval>,
    #[serde(default)]
    diverged: Option<Divergence>,
}

/// A finished hierarchical run directory read back (as [`load_run`] for flat runs).
pub fn load_hierarchy_run(dir: &Path) -> std::result::Result<HierarchyRun, String> {
    let files = read_run_dir_with(dir, &HIERARCHY_REQUIRED_COLUMNS)?;
    let cfg_path = dir.join("config.toml");
    let config = std::fs::read_to_string(&cfg_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", cfg_path.display()))
        .and_then(|t| {
            HierarchyConfig::from_toml(&t, &cfg_path.display().to_string())
                .map_err(|e| e.to_string())
        })?;
    let rec_path = dir.join(RECORD);
    let text = std::fs::read_to_string(&rec_path)
        .map_err(|e| format!("`{}`: cannot read: {e}", rec_path.display()))?;
    let rec: HierarchyRecordOwned = serde_json::from_str(&text).map_err(|e| {
        format!(
            "`{}`: not a hierarchical run record: {e}",
            rec_path.display()
        )
    })?;
    if rec.epochs.len() != files.rows.len() {
        return Err(format!(
            "`{}`: {} epochs, but `epochs.csv` has {}",
            rec_path.display(),
            rec.epochs.len(),
            files.rows.len()
        ));
    }
    Ok(HierarchyRun {
        config,
        epochs: rec.epochs,
        probe_summaries: rec.probe_summaries,
        goals: rec.goals,
        final_eval: rec.final_eval,
        wall_seconds: files.info["wall_seconds"].as_f64().unwrap_or(f64::NAN),
        seconds: serde_json::from_value(files.info["seconds"].clone()).unwrap_or_default(),
        diverged: rec.diverged,
    })
}

/// Whether a TOML text is a hierarchical run's config (`[upper]` and `[lower]` levels, no
/// `game`) rather than a flat one.
pub fn is_hierarchy_toml(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .is_ok_and(|t| !t.contains_key("game") && t.get("upper").is_some_and(toml::Value::is_table))
}

/// `epochs.csv` of a combined run: one row per epoch.
pub fn hierarchy_epochs_table(r: &HierarchyRun) -> Table {
    let e = &r.epochs;
    let t = Table::new()
        .col_u64("epoch", e.iter().map(|x| x.stats.epoch as u64).collect())
        .col_f64(
            "train_success",
            e.iter().map(|x| x.stats.train_success).collect(),
        )
        .col_f64(
            "train_lower_return",
            e.iter().map(|x| x.stats.lower_return).collect(),
        )
        .col_opt_f64(
            "test_success",
            e.iter().map(|x| x.test.map(|t| t.0)).collect(),
        )
        .col_opt_f64(
            "test_lower_return",
            e.iter().map(|x| x.test.map(|t| t.1)).collect(),
        )
        .col_f64(
            "failed_frac",
            e.iter().map(|x| x.stats.failed_frac).collect(),
        )
        .col_f64(
            "upper_td_loss",
            e.iter().map(|x| x.stats.upper_td_loss).collect(),
        )
        .col_f64(
            "lower_td_loss",
            e.iter().map(|x| x.stats.lower_td_loss).collect(),
        )
        .col_f64(
            "upper_lr",
            e.iter().map(|x| x.stats.rates.upper_lr).collect(),
        )
        .col_f64(
            "upper_epsilon",
            e.iter().map(|x| x.stats.rates.upper_eps as f64).collect(),
        )
        .col_f64(
            "lower_lr",
            e.iter().map(|x| x.stats.rates.lower_lr).collect(),
        )
        .col_f64(
            "lower_epsilon",
            e.iter().map(|x| x.stats.rates.lower_eps as f64).collect(),
        );
    let grads: Vec<&GradAccum> = e.iter().map(|x| &x.stats.grads.all).collect();
    grad_columns(t, "grad_", &grads, false)
}
