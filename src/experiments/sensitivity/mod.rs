//! `dlg-analyze sensitivity`: how a result depends on its settings, one factor at a time.
//! From a base configuration each variant changes one setting (`--vary KEY=VALUE`); every
//! variant, and the base, runs over the same seeds, and each seed is graded (full, partial or
//! no protocol: success, lever information and listening, `probe::listening`). The report
//! says in how many settings a protocol forms and which factors change the outcome.

use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use page::{robustness_figure, variants_md, variants_table};
pub use summary::{summarise, SeedRow, Summary, VariantRow};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{apply_flags, check_seeds, seed_list};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::run::RunResult;

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "sensitivity";

/// The settings of a sensitivity report (the runs directory's `sweep.toml` holds them).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensitivityConfig {
    /// Where the base came from (a named analysis, a file, or a report's section).
    pub base_name: String,
    pub base: Config,
    pub seeds: usize,
    pub first_seed: u64,
    /// The base changed one factor at a time.
    pub variants: Vec<Variant>,
}

/// A variant of the base: its `KEY=VALUE` overrides (one factor, usually one key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub name: String,
    pub sets: Vec<String>,
}

/// The base's name in tables and run names.
pub const BASE: &str = "base";

impl Variant {
    /// The variant of one `--vary KEY=VALUE`.
    pub fn of_vary(vary: &str) -> Self {
        Self {
            name: vary.trim().to_string(),
            sets: vec![vary.trim().to_string()],
        }
    }

    /// A file-system-safe form of the name for run directories (`model.rnn=lstm` ->
    /// `model.rnn-lstm`).
    pub fn slug(&self) -> String {
        self.name
            .chars()
            .filter(|c| !matches!(c, '"' | '\'' | ' '))
            .map(|c| match c {
                '=' => '-',
                c if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') => c,
                _ => '_',
            })
            .collect()
    }
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct SensitivityOptions {
    pub report: ReportOptions,
    pub base_name: String,
    pub base: Config,
    /// `--vary KEY=VALUE`, one variant each.
    pub vary: Vec<String>,
}

/// What `--quick` does to the base (variants change it afterwards): 2 seeds, a network of at
/// most 64 units, at most 300 epochs.
fn quick(cfg: &mut SensitivityConfig) {
    cfg.seeds = 2;
    cfg.base.model.hidden = cfg.base.model.hidden.min(64);
    cfg.base.epochs = cfg.base.epochs.min(300);
}

/// The default number of seeds per variant.
pub const DEFAULT_SEEDS: usize = 10;

impl SensitivityConfig {
    /// The settings of `opts`: the base without gradient probes (this report grades seeds;
    /// the final evaluation stays), `--quick`, `--set` (on this table: `base.KEY=VALUE`),
    /// `--seeds`; every variant checked before any run starts.
    pub fn resolve(opts: &SensitivityOptions) -> Result<Self> {
        if opts.vary.is_empty() {
            return Err(Error::config(
                "--vary",
                "give at least one KEY=VALUE setting to vary (e.g. --vary model.rnn=lstm)",
            ));
        }
        let cfg = Self::new(&opts.base_name, &opts.base, DEFAULT_SEEDS, 1, &opts.vary)?;
        let cfg = apply_flags(cfg, &opts.report, quick, |c| &mut c.seeds)?;
        check_seeds(cfg.seeds)?;
        cfg.check()?;
        Ok(cfg)
    }

    /// The settings of `base` with one variant per `vary`, the base without gradient probes
    /// (the grades come from the final evaluation, which stays).
    pub fn new(
        base_name: &str,
        base: &Config,
        seeds: usize,
        first_seed: u64,
        vary: &[String],
    ) -> Result<Self> {
        let mut base = base.clone();
        base.probe.checkpoints.clear();
        base.probe.at_test_success = None;
        if base.probe.final_trials == 0 {
            return Err(Error::config(
                "probe.final_trials",
                "must be at least 1: the grades come from the final evaluation",
            ));
        }
        Ok(Self {
            base_name: base_name.to_string(),
            base,
            seeds,
            first_seed,
            variants: vary.iter().map(|v| Variant::of_vary(v)).collect(),
        })
    }

    /// Every variant must be a valid configuration with a name of its own.
    pub fn check(&self) -> Result<()> {
        self.base.validate()?;
        let mut slugs = vec![BASE.to_string()];
        for v in &self.variants {
            self.config_of(Some(v))
                .map_err(|e| Error::config(format!("--vary {}", v.name), e.to_string()))?;
            let slug = v.slug();
            if slugs.contains(&slug) {
                return Err(Error::config(
                    format!("--vary {}", v.name),
                    "names a variant twice (or the base)",
                ));
            }
            slugs.push(slug);
        }
        Ok(())
    }

    /// The configuration of a variant (None: the base).
    pub fn config_of(&self, v: Option<&Variant>) -> Result<Config> {
        match v {
            None => Ok(self.base.clone()),
            Some(v) => self.base.with_overrides(&v.sets),
        }
    }

    /// The base and every variant, with their run-name prefix.
    pub fn arms(&self) -> Vec<(String, Option<&Variant>)> {
        std::iter::once((BASE.to_string(), None))
            .chain(self.variants.iter().map(|v| (v.slug(), Some(v))))
            .collect()
    }

    /// Every run: each variant (the base first) for each seed.
    pub fn plan(&self, quick: bool) -> Result<Plan> {
        Ok(Plan {
            report: REPORT,
            quick,
            settings: runs::toml_of(self),
            runs: self.planned_runs("", true)?,
        })
    }

    /// The runs of every arm (the base only `with_base`) for each seed, named
    /// `{prefix}{arm}-seed{seed}`.
    pub fn planned_runs(&self, prefix: &str, with_base: bool) -> Result<Vec<PlannedRun>> {
        let mut runs = Vec::new();
        for (slug, v) in self.arms().into_iter().skip(usize::from(!with_base)) {
            let cfg = self.config_of(v)?;
            for seed in seed_list(self.first_seed, self.seeds) {
                let mut c = cfg.clone();
                c.seed = seed;
                runs.push(PlannedRun {
                    name: format!("{prefix}{slug}-seed{seed}"),
                    label: format!("{slug} s{seed}"),
                    config: RunConfig::Flat(c),
                    needs: None,
                });
            }
        }
        Ok(runs)
    }

    pub fn from_settings(settings: &toml::Table) -> Result<Self> {
        super::runs::settings_from(settings.clone())
    }
}

/// The runs of one arm (the base or a variant), over seeds.
pub struct Arm {
    /// `base`, or the variant's name.
    pub name: String,
    /// The variant's overrides (empty for the base).
    pub sets: Vec<String>,
    pub runs: Vec<RunResult>,
}

/// An arm's runs by reference (another report's series can be an arm without a copy).
pub struct ArmView<'a> {
    pub name: &'a str,
    pub sets: &'a [String],
    pub runs: Vec<&'a RunResult>,
}

impl Arm {
    pub fn view(&self) -> ArmView<'_> {
        ArmView {
            name: &self.name,
            sets: &self.sets,
            runs: self.runs.iter().collect(),
        }
    }
}

/// The runs in plan order, grouped by arm.
fn group_runs(cfg: &SensitivityConfig, results: Vec<RunOutput>) -> Vec<Arm> {
    arms_of(
        cfg,
        results.into_iter().map(RunOutput::into_flat).collect(),
        true,
    )
}

/// `runs` (in plan order, each arm's seeds together) grouped by the arms of `cfg`, the base
/// first unless `with_base` is false.
pub fn arms_of(cfg: &SensitivityConfig, runs: Vec<RunResult>, with_base: bool) -> Vec<Arm> {
    let mut runs = runs.into_iter();
    cfg.arms()
        .into_iter()
        .skip(usize::from(!with_base))
        .map(|(_, v)| Arm {
            name: v.map_or(BASE.to_string(), |v| v.name.clone()),
            sets: v.map_or(Vec::new(), |v| v.sets.clone()),
            runs: runs.by_ref().take(cfg.seeds).collect(),
        })
        .collect()
}

/// The whole command: plan, then emit the runs' commands or train what is missing and write
/// the report from the run directories.
pub fn run_sensitivity(opts: &SensitivityOptions) -> Result<Outcome<Summary>> {
    let cfg = SensitivityConfig::resolve(opts)?;
    let plan = cfg.plan(opts.report.quick)?;
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        let arms = group_runs(&cfg, results);
        page::write_report(&cfg, &arms, &r.out, r.force, r.quick, &r.runs_dir())
    })
}

/// The settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(SensitivityConfig, Plan)> {
    let cfg = SensitivityConfig::from_settings(&m.settings)?;
    let plan = cfg.plan(m.quick)?;
    Ok((cfg, plan))
}

/// `dlg-analyze report sensitivity --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(m: &Manifest, runs: &Path, out: &Path, force: bool) -> Result<Summary> {
    let (cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    let arms = group_runs(&cfg, results);
    page::write_report(&cfg, &arms, out, force, m.quick, runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variant_names_become_safe_run_names() {
        assert_eq!(Variant::of_vary("model.rnn=lstm").slug(), "model.rnn-lstm");
        assert_eq!(
            Variant::of_vary("train.optimizer=\"sign-sgd\"").slug(),
            "train.optimizer-sign-sgd"
        );
        assert_eq!(Variant::of_vary("a.b=[1, 2]").slug(), "a.b-_1_2_");
    }
}
