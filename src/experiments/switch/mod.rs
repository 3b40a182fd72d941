//! `dlg-analyze switch`: the switch riddle of the DIAL paper (Foerster et al. 2016, section 6.1)
//! as a sanity benchmark of our DIAL engine. n = 3 and n = 4 over seeds in parallel; the greedy
//! test reward normalised by the oracle against epochs, the epoch each seed reaches the level,
//! the published DIAL curve and the no-communication floor beside them, a computed verdict.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::{Deserialize, Serialize};

mod page;
mod summary;

pub use page::figure_panels;
pub use summary::{
    mean_curve, published_points, summarise, MeanCurve, PublishedPoint, SeedOutcome, SwitchSummary,
};

use super::runs::{self, Manifest, Outcome, Plan, PlannedRun, ReportOptions, RunConfig, RunOutput};
use super::scaffold::{apply_flags, check_seeds, seed_list};
use crate::analyses;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::report::{line_figure, write_file, write_toml, Output, StagedDir};
use crate::run::RunResult;

/// The command's name, of its report directory and runs directory.
pub const REPORT: &str = "switch";

pub const SETTINGS: &str = include_str!("../../../analyses/switch-report.toml");
/// The name of [`SETTINGS`] (`dlg-analyze analyses switch-report`).
pub const SETTINGS_NAME: &str = "switch-report";
const PUBLISHED: &str = include_str!("../../../fixtures/dial/switch3_published.csv");

/// `analyses/switch-report.toml`; the run configs are the named analyses `switch` (n = 3)
/// and `switch-4` (n = 4).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchSettings {
    pub seeds: usize,
    pub first_seed: u64,
    pub level: f64,
    pub final_tests: usize,
    pub quick: SwitchQuick,
}

/// What `--quick` changes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchQuick {
    pub seeds: usize,
    pub epochs_n3: usize,
    pub epochs_n4: usize,
    pub hidden: usize,
    pub layers: usize,
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct SwitchOptions {
    pub report: ReportOptions,
    /// Which numbers of prisoners to run (3 and/or 4).
    pub agents: Vec<usize>,
}

/// The report's resolved settings: `analyses/switch-report.toml` and the run config of each
/// number of prisoners (seed overwritten per run). `--set` keys are paths into it, e.g.
/// `report.level=0.9` or `n4.epochs=5000`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchConfig {
    pub report: SwitchSettings,
    /// n = 3: the analysis `switch`.
    pub n3: Config,
    /// n = 4: the analysis `switch-4`.
    pub n4: Config,
}

/// `--agents`, checked, sorted and without repeats.
pub fn check_agents(agents: &[usize]) -> Result<Vec<usize>> {
    if agents.is_empty() {
        return Err(Error::config("--agents", "must name 3, 4 or both"));
    }
    if let Some(other) = agents.iter().find(|n| !matches!(n, 3 | 4)) {
        return Err(Error::config(
            "--agents",
            format!("must be 3 or 4 (the DIAL paper's settings), not {other}"),
        ));
    }
    Ok(agents
        .iter()
        .copied()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect())
}

impl SwitchConfig {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(SETTINGS, "analyses/switch-report.toml")
    }

    /// The settings of `--config FILE`, or the built-in `analyses/switch-report.toml`.
    pub fn load(opts: &ReportOptions) -> Result<Self> {
        let (text, origin) = super::scaffold::settings_text(opts, SETTINGS_NAME)?;
        Self::from_toml(&text, &origin)
    }

    /// The report's settings; the run configs are the named analyses `switch` and `switch-4`
    /// unless the file has a whole `[n3]` or `[n4]` table of its own.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let mut t: toml::Table = super::scaffold::parse_settings(text, origin)?;
        let mut run = |key: &str, analysis: &str| match t.remove(key) {
            Some(toml::Value::Table(c)) => Config::from_toml(
                &toml::to_string(&c).unwrap_or_default(),
                &format!("{origin} [{key}]"),
            ),
            Some(_) => Err(Error::config(
                format!("{origin}: {key}"),
                "must be a table: a whole run config",
            )),
            None => Ok(analyses::load(analysis)?.1),
        };
        let (n3, n4) = (run("n3", "switch")?, run("n4", "switch-4")?);
        let report =
            super::scaffold::parse_settings(&toml::to_string(&t).unwrap_or_default(), origin)?;
        Ok(Self { report, n3, n4 })
    }

    /// Apply `--quick`, `--set` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &SwitchOptions) -> Result<Self> {
        self = apply_flags(
            self,
            &opts.report,
            |c| {
                let q = c.report.quick.clone();
                c.report.seeds = q.seeds;
                for (cfg, epochs) in [(&mut c.n3, q.epochs_n3), (&mut c.n4, q.epochs_n4)] {
                    cfg.epochs = epochs;
                    cfg.model.hidden = q.hidden;
                    cfg.model.layers = q.layers;
                }
            },
            |c| &mut c.report.seeds,
        )?;
        let s = &self.report;
        check_seeds(s.seeds)?;
        if !(s.level > 0.0 && s.level <= 1.0) {
            return Err(Error::config("report.level", "must be in (0, 1]"));
        }
        if s.final_tests == 0 {
            return Err(Error::config("report.final_tests", "must be at least 1"));
        }
        self.n3.validate()?;
        self.n4.validate()?;
        Ok(self)
    }

    /// The run config of `n` prisoners (3 or 4).
    pub fn config(&self, n: usize) -> &Config {
        if n == 3 {
            &self.n3
        } else {
            &self.n4
        }
    }

    pub fn seeds(&self) -> Vec<u64> {
        seed_list(self.report.first_seed, self.report.seeds)
    }

    /// Every run of the report: each seed for each number of prisoners, the longest runs
    /// (n = 4) first.
    pub fn plan(&self, agents: &[usize], quick: bool) -> Plan {
        let mut runs = Vec::new();
        for &n in agents.iter().rev() {
            for seed in self.seeds() {
                let mut config = self.config(n).clone();
                config.seed = seed;
                runs.push(PlannedRun {
                    name: run_name(n, seed),
                    label: format!("n{n} s{seed}"),
                    config: RunConfig::Flat(config),
                    needs: None,
                });
            }
        }
        let mut settings = runs::toml_of(self);
        settings.insert(
            "agents".into(),
            toml::Value::Array(
                agents
                    .iter()
                    .map(|&n| toml::Value::from(n as i64))
                    .collect(),
            ),
        );
        Plan {
            report: REPORT,
            quick,
            settings,
            runs,
        }
    }

    /// The settings and numbers of prisoners a runs directory's `sweep.toml` holds.
    pub fn from_settings(settings: &toml::Table) -> Result<(Self, Vec<usize>)> {
        let mut t = settings.clone();
        let agents: Vec<usize> = t
            .remove("agents")
            .and_then(|v| v.try_into().ok())
            .ok_or_else(|| Error::config("settings.agents", "must be a list of 3 and/or 4"))?;
        let cfg: Self = super::runs::settings_from(t)?;
        Ok((cfg, check_agents(&agents)?))
    }
}

/// The name of the run of `n` prisoners and `seed` in the runs directory.
fn run_name(n: usize, seed: u64) -> String {
    format!("n{n}-seed{seed}")
}

/// Every run of the report: n -> runs in seed order.
pub struct SwitchRuns {
    pub cfg: SwitchConfig,
    pub quick: bool,
    pub runs: BTreeMap<usize, Vec<RunResult>>,
}

/// The runs in plan order, grouped by the number of prisoners.
fn group_runs(cfg: &SwitchConfig, plan: &Plan, results: Vec<RunOutput>) -> SwitchRuns {
    let mut runs: BTreeMap<usize, Vec<RunResult>> = BTreeMap::new();
    for (p, r) in plan
        .runs
        .iter()
        .zip(results.into_iter().map(RunOutput::into_flat))
    {
        let n = [3, 4]
            .into_iter()
            .find(|&n| p.name == run_name(n, r.config.seed))
            .expect("every planned run has 3 or 4 prisoners");
        runs.entry(n).or_default().push(r);
    }
    SwitchRuns {
        cfg: cfg.clone(),
        quick: plan.quick,
        runs,
    }
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(h: &SwitchRuns, out: &Path, force: bool, runs: &Path) -> Result<SwitchSummary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(h);
    #[derive(Serialize)]
    struct PlanFile<'a> {
        quick: bool,
        settings: &'a SwitchSettings,
        runs: BTreeMap<String, &'a Config>,
    }
    let plan = PlanFile {
        quick: h.quick,
        settings: &h.cfg.report,
        runs: h
            .runs
            .keys()
            .map(|&n| (format!("n{n}"), h.cfg.config(n)))
            .collect(),
    };
    write_toml(dir.join("config.toml"), &plan)?;
    summary::curves_table(h).write_csv(dir.join("curves.csv"))?;
    summary::mean_table(h).write_csv(dir.join("curve_mean.csv"))?;
    summary::seeds_table(&summary).write_csv(dir.join("seeds.csv"))?;
    write_file(dir.join("published_dial.csv"), PUBLISHED.as_bytes())?;
    line_figure(
        dir.join("switch_normalised_reward.png"),
        "Switch riddle: greedy test reward normalised by the oracle",
        &figure_panels(h),
    )?;
    write_file(
        dir.join("index.md"),
        page::index_md(h, &summary, runs).as_bytes(),
    )?;
    super::scaffold::write_summary(&dir, &summary)?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve the settings, plan the runs, then emit their commands or train
/// what is missing and write the report from the run directories.
pub fn run_switch(opts: &SwitchOptions) -> Result<Outcome<SwitchSummary>> {
    let agents = check_agents(&opts.agents)?;
    let cfg = SwitchConfig::load(&opts.report)?.resolve(opts)?;
    let plan = cfg.plan(&agents, opts.report.quick);
    let r = &opts.report;
    runs::execute(&plan, r, |results| {
        write_report(
            &group_runs(&cfg, &plan, results),
            &r.out,
            r.force,
            &r.runs_dir(),
        )
    })
}

/// The settings and plan of a runs directory's `sweep.toml`.
pub fn planned(m: &Manifest) -> Result<(SwitchConfig, Plan)> {
    let (cfg, agents) = SwitchConfig::from_settings(&m.settings)?;
    let plan = cfg.plan(&agents, m.quick);
    Ok((cfg, plan))
}

/// `dlg-analyze report switch --runs DIR`: the report from the run directories alone.
pub fn report_from_runs(
    m: &Manifest,
    runs: &Path,
    out: &Path,
    force: bool,
) -> Result<SwitchSummary> {
    let (cfg, plan) = planned(m)?;
    let results = runs::runs_for_report(&plan, runs, out, force)?;
    write_report(&group_runs(&cfg, &plan, results), out, force, runs)
}
