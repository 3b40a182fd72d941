//! `dlg-analyze hypothesis4`: the paper's Hypothesis 4 (section 5.4, Figures 4-6, Table 2),
//! measured. Flat DIAL on `dlg` (correct and paper routing) and on `waiting`, several seeds in
//! parallel; the report compares how often and how strongly gradients reach the messages, with
//! the paper's published points beside ours, and says in a computed verdict where we differ.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::sweep::{self, Job};
use crate::config::{Config, Routing};
use crate::error::{Error, Result};
use crate::probe::TrialRecord;
use crate::report::{
    line_figure, mean, scatter_figure, std, welch_t_test, write_file, LinePanel, ScatterGroup,
    ScatterPanel, Series, SeriesStyle, StagedDir, TTest, Table,
};
use crate::run::{self, RunResult};

pub const ANALYSIS: &str = include_str!("../../analyses/hypothesis4.toml");
const PAPER_FIG56: &str = include_str!("../../fixtures/paper/shrinkingGrads_tidy.csv");

/// `analyses/hypothesis4.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H4Config {
    pub seeds: usize,
    pub first_seed: u64,
    pub fig4_success: f64,
    pub key_epochs: Vec<usize>,
    pub window: usize,
    pub dlg: Config,
    pub waiting: Config,
    pub quick: QuickOverrides,
}

/// What `--quick` changes (both games).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    pub seeds: usize,
    pub key_epochs: Vec<usize>,
    pub epochs: usize,
    pub hidden: usize,
    pub probe_trials: usize,
    pub checkpoints: Vec<usize>,
}

/// Which routings of the DLG message gradients to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoutingChoice {
    Correct,
    Paper,
    Both,
}

impl RoutingChoice {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "correct" => Ok(Self::Correct),
            "paper" => Ok(Self::Paper),
            "both" => Ok(Self::Both),
            other => Err(Error::config(
                "--routing",
                format!("must be one of correct, paper, both (got `{other}`)"),
            )),
        }
    }

    fn routings(self) -> Vec<Routing> {
        match self {
            Self::Correct => vec![Routing::Correct],
            Self::Paper => vec![Routing::Paper],
            Self::Both => vec![Routing::Correct, Routing::Paper],
        }
    }
}

/// Settings of one invocation, after flags are applied.
#[derive(Debug, Clone)]
pub struct H4Options {
    pub seeds: Option<usize>,
    pub quick: bool,
    pub routing: RoutingChoice,
    pub out: PathBuf,
    pub jobs: usize,
    pub force: bool,
    pub quiet: bool,
}

impl H4Config {
    pub fn load_default() -> Result<Self> {
        Self::from_toml(ANALYSIS, "analyses/hypothesis4.toml")
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: H4Config =
            toml::from_str(text).map_err(|e| Error::Other(format!("{origin}: {e}")))?;
        cfg.dlg.validate()?;
        cfg.waiting.validate()?;
        Ok(cfg)
    }

    /// Apply `--quick` and `--seeds`, then check.
    pub fn resolve(mut self, opts: &H4Options) -> Result<Self> {
        if opts.quick {
            let q = self.quick.clone();
            self.seeds = q.seeds;
            self.key_epochs = q.key_epochs.clone();
            for c in [&mut self.dlg, &mut self.waiting] {
                c.epochs = q.epochs;
                c.model.hidden = q.hidden;
                c.probe.probe_trials = q.probe_trials;
                c.probe.checkpoints = q.checkpoints.clone();
            }
        }
        if let Some(s) = opts.seeds {
            self.seeds = s;
        }
        if self.seeds == 0 || self.seeds > 1000 {
            return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
        }
        if self.window == 0 {
            return Err(Error::config("window", "must be at least 1"));
        }
        for c in [&self.dlg, &self.waiting] {
            c.validate()?;
            for &k in &self.key_epochs {
                if !c.probe.checkpoints.contains(&k) {
                    return Err(Error::config(
                        "key_epochs",
                        format!(
                            "epoch {k} must be one of the checkpoints of {} ({:?})",
                            c.game.name(),
                            c.probe.checkpoints
                        ),
                    ));
                }
            }
        }
        Ok(self)
    }
}

/// A series of runs: one game with one routing, over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SeriesId {
    DlgCorrect,
    DlgPaper,
    Waiting,
}

impl SeriesId {
    pub fn key(self) -> &'static str {
        match self {
            Self::DlgCorrect => "dlg-correct",
            Self::DlgPaper => "dlg-paper",
            Self::Waiting => "waiting",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::DlgCorrect => "DLG, correct routing",
            Self::DlgPaper => "DLG, paper's routing",
            Self::Waiting => "long-term test (waiting)",
        }
    }

    fn color(self) -> usize {
        match self {
            Self::DlgCorrect => 0,
            Self::DlgPaper => 3,
            Self::Waiting => 2,
        }
    }
}

/// All runs of the report.
pub struct H4Runs {
    pub cfg: H4Config,
    pub seeds: Vec<u64>,
    pub runs: BTreeMap<SeriesId, Vec<RunResult>>,
    /// Per seed: the epoch at which `waiting` first reached `fig4_success` (None: never).
    pub fig4_epochs: BTreeMap<u64, Option<usize>>,
    pub wall_seconds: f64,
}

/// Per seed, the Figure-4 epoch found by its `waiting` run (None: never reached), with a
/// condition variable so that the DLG run of the same seed can wait for it.
type Fig4Epochs = (Mutex<HashMap<u64, Option<usize>>>, Condvar);

/// One row of the paper's Figure 5/6 data: epochs, DLG non-zero ratio, DLG mean magnitude,
/// long-term test mean magnitude.
pub type PaperPoint = (f64, Option<f64>, Option<f64>, Option<f64>);

/// Train every run of the report, seeds in parallel.
pub fn train_all(cfg: &H4Config, opts: &H4Options) -> Result<H4Runs> {
    let start = Instant::now();
    let seeds: Vec<u64> = (0..cfg.seeds as u64).map(|i| cfg.first_seed + i).collect();
    // waiting publishes its Figure-4 epoch per seed; the correct-routing DLG run of the same
    // seed is probed at that epoch too ("also for dlg at the same epoch").
    let fig4: Arc<Fig4Epochs> = Arc::default();
    let mut jobs: Vec<Job> = Vec::new();
    let mut order: Vec<SeriesId> = Vec::new();
    for &seed in &seeds {
        let mut w = cfg.waiting.clone();
        w.seed = seed;
        w.probe.at_test_success = Some(cfg.fig4_success);
        let f = fig4.clone();
        jobs.push(Job {
            label: format!("waiting s{seed}"),
            config: Box::new(move || Ok(w)),
            on_done: Some(Box::new(move |r: Option<&RunResult>| {
                let (m, cv) = &*f;
                m.lock()
                    .expect("fig4")
                    .insert(seed, r.and_then(|r| r.success_probe_epoch));
                cv.notify_all();
            })),
        });
        order.push(SeriesId::Waiting);
    }
    for routing in opts.routing.routings() {
        for &seed in &seeds {
            let mut d = cfg.dlg.clone();
            d.seed = seed;
            d.train.routing = routing;
            let (id, label) = match routing {
                Routing::Correct => (SeriesId::DlgCorrect, format!("dlg s{seed}")),
                Routing::Paper => (SeriesId::DlgPaper, format!("dlg-paper s{seed}")),
            };
            let f = fig4.clone();
            let config: Box<dyn FnOnce() -> Result<Config> + Send> = if routing == Routing::Correct
            {
                Box::new(move || {
                    let (m, cv) = &*f;
                    let mut map = m.lock().expect("fig4");
                    while !map.contains_key(&seed) {
                        map = cv.wait(map).expect("fig4");
                    }
                    if let Some(Some(e)) = map.get(&seed) {
                        if *e <= d.epochs && !d.probe.checkpoints.contains(e) {
                            d.probe.checkpoints.push(*e);
                        }
                    }
                    Ok(d)
                })
            } else {
                Box::new(move || Ok(d))
            };
            jobs.push(Job {
                label,
                config,
                on_done: None,
            });
            order.push(id);
        }
    }
    let results = sweep::run_jobs(jobs, sweep::workers(opts.jobs), opts.quiet)?;
    let mut runs: BTreeMap<SeriesId, Vec<RunResult>> = BTreeMap::new();
    for (id, r) in order.into_iter().zip(results) {
        runs.entry(id).or_default().push(r);
    }
    let fig4_epochs = runs
        .get(&SeriesId::Waiting)
        .map(|rs| {
            rs.iter()
                .map(|r| (r.config.seed, r.success_probe_epoch))
                .collect()
        })
        .unwrap_or_default();
    Ok(H4Runs {
        cfg: cfg.clone(),
        seeds,
        runs,
        fig4_epochs,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Mean and sample std over seeds of the values that exist.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

fn mean_std(values: &[Option<f64>]) -> Option<MeanStd> {
    let v: Vec<f64> = values
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    (!v.is_empty()).then(|| MeanStd {
        mean: mean(&v),
        std: std(&v),
        n: v.len(),
    })
}

/// Per-epoch statistic of one run, averaged over windows of `window` epochs: (x, value).
fn windowed(
    r: &RunResult,
    window: usize,
    f: impl Fn(&run::EpochRow) -> Option<f64>,
) -> Vec<(f64, Option<f64>)> {
    r.epochs
        .chunks(window)
        .map(|chunk| {
            let vals: Vec<f64> = chunk.iter().filter_map(&f).collect();
            let x = chunk.last().map_or(0, |e| e.stats.epoch) as f64;
            (x, (!vals.is_empty()).then(|| mean(&vals)))
        })
        .collect()
}

/// The checkpoint statistic `f` of every run of a series at `epoch`.
fn at_checkpoint(
    runs: &[RunResult],
    epoch: usize,
    f: impl Fn(&crate::probe::GradAccum) -> Option<f64>,
) -> Vec<Option<f64>> {
    runs.iter()
        .map(|r| {
            r.probe_summaries
                .iter()
                .find(|(e, _)| *e == epoch)
                .and_then(|(_, g)| f(&g.all))
        })
        .collect()
}

/// One point of a figure's CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct FigRow {
    pub series: String,
    pub source: String,
    pub epoch: f64,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub n: usize,
}

fn fig_table(rows: &[FigRow]) -> Table {
    Table::new()
        .col_str("series", rows.iter().map(|r| r.series.clone()).collect())
        .col_str("source", rows.iter().map(|r| r.source.clone()).collect())
        .col_f64("epoch", rows.iter().map(|r| r.epoch).collect())
        .col_opt_f64("mean", rows.iter().map(|r| r.mean).collect())
        .col_opt_f64("std", rows.iter().map(|r| r.std).collect())
        .col_u64("n", rows.iter().map(|r| r.n as u64).collect())
}

/// The paper's Figure 5/6 points: (epochs, dlg nonzero ratio, dlg avg, long-term avg).
pub fn paper_points() -> Vec<PaperPoint> {
    let num = |s: &str| s.trim().parse::<f64>().ok();
    PAPER_FIG56
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                num(c[0]).unwrap_or(f64::NAN),
                num(c[1]),
                num(c[2]),
                num(c[3]),
            )
        })
        .collect()
}

/// Rows of Figure 5 (`nonzero`) or Figure 6 (magnitude) for every series and source.
pub fn figure_rows(h: &H4Runs, magnitude: bool) -> Vec<FigRow> {
    let mut rows = Vec::new();
    let stat_epoch = |e: &run::EpochRow| {
        if magnitude {
            e.stats.grads.all.mean_abs_nonzero()
        } else {
            e.stats.grads.all.nonzero_frac()
        }
    };
    let stat_ck = |g: &crate::probe::GradAccum| {
        if magnitude {
            g.mean_abs_nonzero()
        } else {
            g.nonzero_frac()
        }
    };
    for (id, runs) in &h.runs {
        let per_seed: Vec<Vec<(f64, Option<f64>)>> = runs
            .iter()
            .map(|r| windowed(r, h.cfg.window, stat_epoch))
            .collect();
        if let Some(first) = per_seed.first() {
            for (i, (x, _)) in first.iter().enumerate() {
                let vals: Vec<Option<f64>> = per_seed
                    .iter()
                    .map(|s| s.get(i).and_then(|p| p.1))
                    .collect();
                let ms = mean_std(&vals);
                rows.push(FigRow {
                    series: id.key().into(),
                    source: "training batches".into(),
                    epoch: *x,
                    mean: ms.map(|m| m.mean),
                    std: ms.map(|m| m.std),
                    n: ms.map_or(0, |m| m.n),
                });
            }
        }
        let cfg = match id {
            SeriesId::Waiting => &h.cfg.waiting,
            _ => &h.cfg.dlg,
        };
        for &e in &cfg.probe.checkpoints {
            let ms = mean_std(&at_checkpoint(runs, e, stat_ck));
            rows.push(FigRow {
                series: id.key().into(),
                source: "checkpoint probe".into(),
                epoch: e as f64,
                mean: ms.map(|m| m.mean),
                std: ms.map(|m| m.std),
                n: ms.map_or(0, |m| m.n),
            });
        }
    }
    for (e, dlg_ratio, dlg_avg, lt_avg) in paper_points() {
        let pts: Vec<(&str, Option<f64>)> = if magnitude {
            vec![("paper-dlg", dlg_avg), ("paper-waiting", lt_avg)]
        } else {
            vec![("paper-dlg", dlg_ratio)]
        };
        for (series, v) in pts {
            if let Some(v) = v {
                rows.push(FigRow {
                    series: series.into(),
                    source: "paper".into(),
                    epoch: e,
                    mean: Some(v),
                    std: None,
                    n: 1,
                });
            }
        }
    }
    rows
}

/// The line panels of Figure 5 or 6 from their rows: one panel per DLG routing, each with the
/// long-term test as reference, our checkpoint probes and the paper's points.
pub fn figure_panels(rows: &[FigRow], magnitude: bool) -> Vec<LinePanel> {
    let pick = |series: &str, source: &str| -> Vec<&FigRow> {
        rows.iter()
            .filter(|r| r.series == series && r.source == source && r.mean.is_some())
            .collect()
    };
    let series_of =
        |rs: &[&FigRow], label: String, style: SeriesStyle, color: usize, band: bool| Series {
            label,
            x: rs.iter().map(|r| r.epoch).collect(),
            y: rs.iter().map(|r| r.mean.unwrap_or(f64::NAN)).collect(),
            band: band.then(|| rs.iter().map(|r| r.std.unwrap_or(0.0)).collect()),
            style,
            color,
        };
    let mut panels = Vec::new();
    for dlg in [SeriesId::DlgCorrect, SeriesId::DlgPaper] {
        let train = pick(dlg.key(), "training batches");
        if train.is_empty() {
            continue;
        }
        // The long-term test first, so that the DLG curves are drawn on top of it.
        let mut series = Vec::new();
        let w = pick(SeriesId::Waiting.key(), "training batches");
        if !w.is_empty() {
            series.push(series_of(
                &w,
                format!("{} (batches)", SeriesId::Waiting.label()),
                SeriesStyle::Line,
                SeriesId::Waiting.color(),
                true,
            ));
        }
        series.push(series_of(
            &train,
            format!("{} (batches, mean ± std)", dlg.label()),
            SeriesStyle::Line,
            dlg.color(),
            true,
        ));
        let ck = pick(dlg.key(), "checkpoint probe");
        series.push(series_of(
            &ck,
            format!("{} (checkpoint probes)", dlg.label()),
            SeriesStyle::Markers,
            dlg.color(),
            false,
        ));
        let paper_dlg = pick("paper-dlg", "paper");
        series.push(series_of(
            &paper_dlg,
            "paper, DLG (Fig. 5/6)".into(),
            SeriesStyle::LineAndMarkers,
            7,
            false,
        ));
        if magnitude {
            let paper_w = pick("paper-waiting", "paper");
            series.push(series_of(
                &paper_w,
                "paper, long-term test (Fig. 6)".into(),
                SeriesStyle::LineAndMarkers,
                4,
                false,
            ));
        }
        panels.push(LinePanel {
            title: dlg.label().to_string(),
            x_label: "training epoch (batches of trials)".into(),
            y_label: if magnitude {
                "mean |dL/dm| of non-zero gradients".into()
            } else {
                "fraction of message gradients ≠ 0".into()
            },
            log_y: magnitude,
            y_range: if magnitude { None } else { Some((0.0, 1.05)) },
            x_range: None,
            series,
        });
    }
    panels
}

/// Step-1 messages of a probe at `epoch`, one entry per (trial, receiver): the sender's two
/// first logits, the gradient on them, the sender's lever and the outcome case.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePoint {
    pub trial: usize,
    pub receiver: usize,
    pub sender_lever: u32,
    pub case: u8,
    pub logit: [f64; 2],
    pub gradient: [f64; 2],
}

pub fn message_points(records: &[TrialRecord], epoch: usize) -> Vec<MessagePoint> {
    let mut map: BTreeMap<(usize, usize), MessagePoint> = BTreeMap::new();
    for r in records
        .iter()
        .filter(|r| r.epoch == epoch && r.send_step == 1 && r.bit < 2)
    {
        let p = map.entry((r.trial, r.receiver)).or_insert(MessagePoint {
            trial: r.trial,
            receiver: r.receiver,
            sender_lever: r.sender_lever,
            case: r.case,
            logit: [f64::NAN; 2],
            gradient: [f64::NAN; 2],
        });
        p.logit[r.bit] = r.logit as f64;
        p.gradient[r.bit] = r.gradient as f64;
    }
    map.into_values()
        .filter(|p| p.logit.iter().all(|v| v.is_finite()))
        .collect()
}

fn scatter_table(points: &[MessagePoint], game: &str, seed: u64, epoch: usize) -> Table {
    Table::new()
        .col_str("game", vec![game.to_string(); points.len()])
        .col_u64("seed", vec![seed; points.len()])
        .col_u64("epoch", vec![epoch as u64; points.len()])
        .col_u64("trial", points.iter().map(|p| p.trial as u64).collect())
        .col_u64(
            "receiver",
            points.iter().map(|p| p.receiver as u64).collect(),
        )
        .col_u64(
            "sender_lever",
            points.iter().map(|p| p.sender_lever as u64).collect(),
        )
        .col_u64("case", points.iter().map(|p| p.case as u64).collect())
        .col_f64("logit_bit1", points.iter().map(|p| p.logit[0]).collect())
        .col_f64("logit_bit2", points.iter().map(|p| p.logit[1]).collect())
        .col_f64(
            "gradient_bit1",
            points.iter().map(|p| p.gradient[0]).collect(),
        )
        .col_f64(
            "gradient_bit2",
            points.iter().map(|p| p.gradient[1]).collect(),
        )
}

/// Figure 4's panels: success grouped by the sender's lever (intention), and the two failure
/// kinds (reaction), each group with its std ellipse and the negative mean gradient.
pub fn scatter_panels(points: &[MessagePoint]) -> Vec<ScatterPanel> {
    let kinds = [
        (3u8, "success: both pulled at the earliest step"),
        (1u8, "failure: receiver pulled too early"),
        (2u8, "failure: receiver waited too long"),
    ];
    kinds
        .iter()
        .map(|(case, title)| ScatterPanel {
            title: title.to_string(),
            x_label: "message bit 1 (logit)".into(),
            y_label: "message bit 2 (logit)".into(),
            groups: [2u32, 3, 4]
                .iter()
                .map(|&lever| {
                    let pts: Vec<&MessagePoint> = points
                        .iter()
                        .filter(|p| p.case == *case && p.sender_lever == lever)
                        .collect();
                    let arrow = (!pts.is_empty()).then(|| {
                        let n = pts.len() as f64;
                        (
                            -pts.iter().map(|p| p.gradient[0]).sum::<f64>() / n,
                            -pts.iter().map(|p| p.gradient[1]).sum::<f64>() / n,
                        )
                    });
                    ScatterGroup {
                        label: format!("sender lever {lever}"),
                        points: pts.iter().map(|p| (p.logit[0], p.logit[1])).collect(),
                        arrow,
                        color: lever as usize - 2,
                    }
                })
                .collect(),
        })
        .collect()
}

/// Table 2: the converged code per lever and seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CodeRow {
    pub game: String,
    pub seed: u64,
    pub lever: u32,
    pub code: String,
    pub n_messages: usize,
    /// Per bit: the share of messages whose bit has the majority sign.
    pub agreement: Vec<f64>,
    /// Whether this seed's levers 2, 3 and 4 all have different codes.
    pub seed_distinct: bool,
}

/// Read the sign pattern of the step-1 logits (relative to the test threshold) per lever.
pub fn code_rows(game: &str, runs: &[RunResult]) -> Vec<CodeRow> {
    let mut out = Vec::new();
    for r in runs {
        let epoch = r.config.epochs;
        let thr = r.config.dru.test_threshold;
        let bits = r.config.model.comm_bits;
        let mut rows = Vec::new();
        for lever in [2u32, 3, 4] {
            let recs: Vec<&TrialRecord> = r
                .probe_records
                .iter()
                .filter(|x| x.epoch == epoch && x.send_step == 1 && x.sender_lever == lever)
                .collect();
            if recs.is_empty() {
                // No probe at the last epoch (or no such lever drawn): no code to read.
                rows.push(CodeRow {
                    game: game.to_string(),
                    seed: r.config.seed,
                    lever,
                    code: "n/a".into(),
                    n_messages: 0,
                    agreement: Vec::new(),
                    seed_distinct: false,
                });
                continue;
            }
            let mut code = String::new();
            let mut agreement = Vec::new();
            let mut n = 0;
            for bit in 0..bits {
                let vals: Vec<bool> = recs
                    .iter()
                    .filter(|x| x.bit == bit)
                    .map(|x| x.logit > thr)
                    .collect();
                n = vals.len();
                let plus = vals.iter().filter(|&&v| v).count() as f64 / vals.len().max(1) as f64;
                code.push(if plus >= 0.5 { '+' } else { '-' });
                agreement.push(plus.max(1.0 - plus));
            }
            rows.push(CodeRow {
                game: game.to_string(),
                seed: r.config.seed,
                lever,
                code,
                n_messages: n,
                agreement,
                seed_distinct: false,
            });
        }
        let distinct = rows.iter().all(|r| r.n_messages > 0)
            && rows[0].code != rows[1].code
            && rows[1].code != rows[2].code
            && rows[0].code != rows[2].code;
        for row in &mut rows {
            row.seed_distinct = distinct;
        }
        out.extend(rows);
    }
    out
}

fn code_table(rows: &[CodeRow]) -> Table {
    let bits = rows.iter().map(|r| r.agreement.len()).max().unwrap_or(0);
    let mut t = Table::new()
        .col_str("game", rows.iter().map(|r| r.game.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("lever", rows.iter().map(|r| r.lever as u64).collect())
        .col_str("code", rows.iter().map(|r| r.code.clone()).collect())
        .col_str(
            "paper_code",
            rows.iter()
                .map(|r| paper_code(r.lever).to_string())
                .collect(),
        )
        .col_u64(
            "n_messages",
            rows.iter().map(|r| r.n_messages as u64).collect(),
        );
    for b in 0..bits {
        t = t.col_opt_f64(
            &format!("agreement_bit{}", b + 1),
            rows.iter().map(|r| r.agreement.get(b).copied()).collect(),
        );
    }
    t.col_str(
        "seed_has_distinct_codes",
        rows.iter().map(|r| r.seed_distinct.to_string()).collect(),
    )
}

/// The paper's Table 2 (long-term test, 2 bits).
pub fn paper_code(lever: u32) -> &'static str {
    match lever {
        2 => "--",
        3 => "-+",
        4 => "++",
        _ => "",
    }
}

/// A Welch t-test as written to `summary.json`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TestResult {
    pub t: f64,
    pub df: f64,
    pub p_two_sided: f64,
}

impl From<TTest> for TestResult {
    fn from(t: TTest) -> Self {
        Self {
            t: t.t,
            df: t.df,
            p_two_sided: t.p_two_sided,
        }
    }
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    pub wall_seconds: f64,
    pub key_epochs: Vec<usize>,
    /// "series/statistic@epoch" -> mean over seeds (flat, sorted: easy to diff and to regress).
    pub headline: BTreeMap<String, f64>,
    /// Same keys, std over seeds.
    pub headline_std: BTreeMap<String, f64>,
    pub tests: BTreeMap<String, TestResult>,
    pub fig4_epochs: BTreeMap<String, Option<usize>>,
    pub verdict: Vec<String>,
}

fn fmt(v: Option<MeanStd>) -> String {
    match v {
        Some(m) if m.n > 1 => format!("{} ± {}", sig(m.mean), sig(m.std)),
        Some(m) => sig(m.mean),
        None => "n/a".into(),
    }
}

/// A number with 3 significant digits.
fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().log10().floor() as i32;
    if (-3..4).contains(&mag) {
        format!("{:.*}", (2 - mag).max(0) as usize, v)
    } else {
        format!("{v:.2e}")
    }
}

/// Per run: the mean of its last 10 greedy test batches (as the reference code's `te_r`; one
/// batch of 32 trials alone is too noisy to call a run converged or not).
fn final_test(runs: &[RunResult]) -> Vec<Option<f64>> {
    runs.iter()
        .map(|r| {
            let last: Vec<f64> = r
                .epochs
                .iter()
                .rev()
                .filter_map(|e| e.test_success)
                .take(10)
                .collect();
            (!last.is_empty()).then(|| mean(&last))
        })
        .collect()
}

/// Compute the summary and the verdict paragraph from the runs.
pub fn summarise(h: &H4Runs, quick: bool) -> Summary {
    let mut headline = BTreeMap::new();
    let mut headline_std = BTreeMap::new();
    let mut tests = BTreeMap::new();
    let mut put = |k: String, v: Option<MeanStd>| {
        if let Some(m) = v {
            headline.insert(k.clone(), m.mean);
            headline_std.insert(k, m.std);
        }
    };
    let get = |id: SeriesId, epoch: usize, magnitude: bool| -> Vec<Option<f64>> {
        h.runs.get(&id).map_or(Vec::new(), |rs| {
            at_checkpoint(rs, epoch, |g| {
                if magnitude {
                    g.mean_abs_nonzero()
                } else {
                    g.nonzero_frac()
                }
            })
        })
    };
    let ids: Vec<SeriesId> = h.runs.keys().copied().collect();
    let all_epochs: Vec<usize> = {
        let mut e: Vec<usize> = h.cfg.dlg.probe.checkpoints.clone();
        e.extend(&h.cfg.waiting.probe.checkpoints);
        e.sort();
        e.dedup();
        e
    };
    for &id in &ids {
        for &e in &all_epochs {
            put(
                format!("{}/nonzero_frac@{e}", id.key()),
                mean_std(&get(id, e, false)),
            );
            put(
                format!("{}/mean_abs_nonzero@{e}", id.key()),
                mean_std(&get(id, e, true)),
            );
        }
        put(
            format!("{}/final_test_success", id.key()),
            mean_std(&final_test(&h.runs[&id])),
        );
    }
    let vals = |v: Vec<Option<f64>>| -> Vec<f64> { v.into_iter().flatten().collect() };
    let logs = |v: Vec<Option<f64>>| -> Vec<f64> {
        v.into_iter()
            .flatten()
            .filter(|x| *x > 0.0)
            .map(f64::log10)
            .collect()
    };
    for &e in &h.cfg.key_epochs {
        for dlg in [SeriesId::DlgCorrect, SeriesId::DlgPaper] {
            if !h.runs.contains_key(&dlg) {
                continue;
            }
            if let Some(t) = welch_t_test(
                &vals(get(dlg, e, false)),
                &vals(get(SeriesId::Waiting, e, false)),
            ) {
                tests.insert(
                    format!("nonzero_frac@{e}: {} vs waiting", dlg.key()),
                    t.into(),
                );
            }
            if let Some(t) = welch_t_test(
                &logs(get(dlg, e, true)),
                &logs(get(SeriesId::Waiting, e, true)),
            ) {
                tests.insert(
                    format!("log10 mean_abs_nonzero@{e}: {} vs waiting", dlg.key()),
                    t.into(),
                );
            }
        }
    }
    let verdict = verdict(h, &get, &tests);
    Summary {
        quick,
        seeds: h.seeds.clone(),
        wall_seconds: h.wall_seconds,
        key_epochs: h.cfg.key_epochs.clone(),
        headline,
        headline_std,
        tests,
        fig4_epochs: h
            .fig4_epochs
            .iter()
            .map(|(s, e)| (s.to_string(), *e))
            .collect(),
        verdict,
    }
}

fn verdict(
    h: &H4Runs,
    get: &dyn Fn(SeriesId, usize, bool) -> Vec<Option<f64>>,
    tests: &BTreeMap<String, TestResult>,
) -> Vec<String> {
    let mut v = Vec::new();
    let first = *h.cfg.dlg.probe.checkpoints.iter().min().unwrap_or(&0);
    let last_key = *h.cfg.key_epochs.iter().max().unwrap_or(&0);
    let paper = paper_points();
    let paper_at = |e: usize| paper.iter().find(|p| p.0 == e as f64);
    let frac = |id, e| mean_std(&get(id, e, false));
    let mag = |id, e| mean_std(&get(id, e, true));
    v.push(format!(
        "The paper reports that in the Dungeon Lever Game the share of non-zero gradients reaching the communication falls to almost zero as the agents learn to walk (Figure 5: {} at epoch 0, {} at epoch 1000), while in the long-term communication test every message keeps receiving gradient, and concludes that DIAL fails on the DLG because its gradients vanish (Hypothesis 4).",
        paper_at(0).and_then(|p| p.1).map_or("n/a".into(), sig),
        paper_at(1000).and_then(|p| p.1).map_or("n/a".into(), sig),
    ));
    if h.runs.contains_key(&SeriesId::DlgPaper) {
        let (a, b) = (
            frac(SeriesId::DlgPaper, first),
            frac(SeriesId::DlgPaper, last_key),
        );
        let per_seed: Vec<f64> = get(SeriesId::DlgPaper, last_key, false)
            .into_iter()
            .flatten()
            .collect();
        let vanished = per_seed.iter().filter(|&&x| x < 0.05).count();
        let start_low = a.is_some_and(|m| m.mean < 0.05);
        let outcome = if vanished == per_seed.len() && !start_low {
            "the fraction falls to almost zero (below 0.05 in every seed): the collapse of Figure 5 is reproduced".to_string()
        } else if vanished == per_seed.len() {
            "the fraction is almost zero from the start (our untrained agents leave tile 1 at once), so the paper's start near 0.2 is not reproduced, but its end state is".to_string()
        } else {
            format!(
                "the fraction is below 0.05 in {vanished} of {} seeds; in the others it stays at {} (seeds whose policy keeps both agents on tile 1 in many trials), so the collapse of Figure 5 is reproduced only in part",
                per_seed.len(),
                per_seed.iter().filter(|&&x| x >= 0.05).map(|&x| sig(x)).collect::<Vec<_>>().join(", ")
            )
        };
        v.push(format!(
            "With the paper's routing of message gradients (availability re-evaluated on the final game state, spec 9.1) our DLG runs give a non-zero fraction of {} at epoch {first} and {} at epoch {last_key}: {outcome}.",
            fmt(a),
            fmt(b),
        ));
    }
    if h.runs.contains_key(&SeriesId::DlgCorrect) {
        let b = frac(SeriesId::DlgCorrect, last_key);
        let w = frac(SeriesId::Waiting, last_key);
        let kept = b.is_some_and(|m| m.mean > 0.5);
        v.push(format!(
            "With the routing decided in the forward pass (correct DIAL), the DLG non-zero fraction at epoch {last_key} is {} (long-term test: {}). {}",
            fmt(b),
            fmt(w),
            if kept {
                "Gradients do reach the DLG's messages: the vanishing share in the paper is an artefact of its routing, not of the learning problem."
            } else {
                "Even with correct routing few gradients reach the DLG's messages."
            }
        ));
        for &e in &h.cfg.key_epochs {
            let (md, mw) = (mag(SeriesId::DlgCorrect, e), mag(SeriesId::Waiting, e));
            let test = tests.get(&format!(
                "log10 mean_abs_nonzero@{e}: dlg-correct vs waiting"
            ));
            let ratio = match (md, mw) {
                (Some(a), Some(b)) if b.mean > 0.0 => Some(a.mean / b.mean),
                _ => None,
            };
            let judgement = match (ratio, test) {
                (Some(r), Some(t)) if t.p_two_sided < 0.05 && r < 0.1 => "the DLG's message gradients are significantly and much (over 10x) smaller",
                (Some(r), Some(t)) if t.p_two_sided < 0.05 && r < 1.0 => "the DLG's message gradients are significantly smaller, by less than a factor of 10",
                (Some(_), Some(t)) if t.p_two_sided < 0.05 => "the DLG's message gradients are significantly larger",
                _ => "the difference is not significant at the 5 % level",
            };
            v.push(format!(
                "Magnitude at epoch {e} (correct routing): DLG {} against long-term test {} (ratio {}; Welch t-test on log10 magnitudes across seeds: {}): {judgement}.",
                fmt(md),
                fmt(mw),
                ratio.map_or("n/a".into(), sig),
                test.map_or("not computable (fewer than two seeds per group)".into(), |t| format!(
                    "t = {:.2}, df = {:.1}, p = {}",
                    t.t,
                    t.df,
                    sig(t.p_two_sided)
                )),
            ));
        }
    }
    let succ = |id: SeriesId| h.runs.get(&id).and_then(|r| mean_std(&final_test(r)));
    let reached = |id: SeriesId| {
        h.runs.get(&id).map_or(0, |rs| {
            rs.iter()
                .filter(|r| run::first_epoch_reaching(r, 0.95).is_some())
                .count()
        })
    };
    let n = h.seeds.len();
    // A seed "clearly beats" the naive policy when its last-10-test mean exceeds 0.5.
    let per_seed = |id: SeriesId| -> Vec<f64> {
        h.runs.get(&id).map_or(Vec::new(), |rs| {
            final_test(rs).into_iter().flatten().collect()
        })
    };
    let beats = |id: SeriesId| per_seed(id).iter().filter(|&&x| x > 0.5).count();
    let list = |id: SeriesId| {
        per_seed(id)
            .iter()
            .map(|&x| sig(x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let k = beats(SeriesId::DlgCorrect);
    v.push(format!(
        "Final greedy test success (mean of the last 10 test batches): long-term test {} ({} of {n} seeds reached 0.95 at some test); DLG correct routing {} (per seed {}; {} of {n} reached 0.95); DLG paper routing {} (per seed {}). The naive 'pull on arrival' policy scores 0.375 in both games. {}",
        fmt(succ(SeriesId::Waiting)),
        reached(SeriesId::Waiting),
        fmt(succ(SeriesId::DlgCorrect)),
        list(SeriesId::DlgCorrect),
        reached(SeriesId::DlgCorrect),
        fmt(succ(SeriesId::DlgPaper)),
        list(SeriesId::DlgPaper),
        if !h.runs.contains_key(&SeriesId::DlgCorrect) {
            String::new()
        } else if k == 0 {
            "No correct-routing seed clearly beats the naive policy (above 0.5) within these epochs, so this report does not refute the paper's claim that flat DIAL cannot learn the DLG.".to_string()
        } else {
            format!(
                "{k} of {n} correct-routing seeds clearly beat the naive policy (above 0.5), against {} of {n} with the paper's routing: flat DIAL can learn a DLG protocol when its message gradients are routed correctly, against the paper's claim, though not reliably within these epochs.",
                beats(SeriesId::DlgPaper)
            )
        }
    ));
    v
}

/// The report page.
fn index_md(
    h: &H4Runs,
    s: &Summary,
    codes: &[CodeRow],
    fig4_note: &str,
    figures: &[(&str, &str)],
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "# Hypothesis 4: do the gradients reaching the communication vanish?\n"
    );
    let _ = writeln!(
        m,
        "Reproduces section 5.4 of Ossenkopf, Jorgensen, Geihs (SAC'19): flat DIAL on the Dungeon Lever Game (`dlg`) and on the long-term communication test (`waiting`), seeds {:?}{}. Wall time {:.0} s. dlg-analyze {} (candle {}), git commit {}.\n",
        s.seeds,
        if s.quick { " (`--quick`: small networks, few epochs; not for conclusions)" } else { "" },
        s.wall_seconds,
        env!("CARGO_PKG_VERSION"),
        run::CANDLE_VERSION,
        run::git_commit().unwrap_or_else(|| "unknown".into())
    );
    let _ = writeln!(m, "## Verdict\n");
    for p in &s.verdict {
        let _ = writeln!(m, "{p}\n");
    }
    let _ = writeln!(
        m,
        "## Key numbers (checkpoint probes of {} trials, mean ± std over seeds)\n",
        h.cfg.dlg.probe.probe_trials
    );
    let _ = writeln!(
        m,
        "| series | statistic | {} |",
        s.key_epochs
            .iter()
            .map(|e| format!("epoch {e}"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(m, "|---|---|{}", "---|".repeat(s.key_epochs.len()));
    for id in h.runs.keys() {
        for (stat, name) in [
            ("nonzero_frac", "non-zero fraction"),
            ("mean_abs_nonzero", "mean non-zero \\|g\\|"),
        ] {
            let cells: Vec<String> = s
                .key_epochs
                .iter()
                .map(|e| {
                    let k = format!("{}/{stat}@{e}", id.key());
                    match (s.headline.get(&k), s.headline_std.get(&k)) {
                        (Some(a), Some(b)) => format!("{} ± {}", sig(*a), sig(*b)),
                        _ => "n/a".into(),
                    }
                })
                .collect();
            let _ = writeln!(m, "| {} | {name} | {} |", id.label(), cells.join(" | "));
        }
    }
    let paper = paper_points();
    let paper_row = |pick: fn(&PaperPoint) -> Option<f64>| -> String {
        s.key_epochs
            .iter()
            .map(|e| {
                paper
                    .iter()
                    .find(|p| p.0 == *e as f64)
                    .and_then(pick)
                    .map_or("n/a".into(), sig)
            })
            .collect::<Vec<_>>()
            .join(" | ")
    };
    let _ = writeln!(
        m,
        "| paper, DLG (Figure 5) | non-zero fraction | {} |",
        paper_row(|p| p.1)
    );
    let _ = writeln!(
        m,
        "| paper, DLG (Figure 6) | mean non-zero \\|g\\| | {} |\n",
        paper_row(|p| p.2)
    );
    if !s.tests.is_empty() {
        let _ = writeln!(
            m,
            "Welch t-tests across seeds:\n\n| comparison | t | df | p |\n|---|---|---|---|"
        );
        for (k, t) in &s.tests {
            let _ = writeln!(
                m,
                "| {k} | {:.2} | {:.1} | {} |",
                t.t,
                t.df,
                sig(t.p_two_sided)
            );
        }
        let _ = writeln!(m);
    }
    for (file, caption) in figures {
        let _ = writeln!(
            m,
            "## {caption}\n\n![{caption}]({file}.png)\n\nData: [`{file}.csv`]({file}.csv)\n"
        );
    }
    let _ = writeln!(m, "{fig4_note}\n");
    let _ = writeln!(m, "## Table 2: the converged code of the long-term test\n");
    let _ = writeln!(m, "Sign of each message bit's logit (relative to the test threshold) sent at step 1, per sender lever, at the last epoch; agreement = share of messages with the majority sign. Paper (2 bits): lever 2 `--`, 3 `-+`, 4 `++` (any permutation of bits and signs is an equally good code).\n");
    let _ = writeln!(m, "| seed | lever | code | paper | agreement per bit | distinct codes for 2/3/4 |\n|---|---|---|---|---|---|");
    for r in codes.iter().filter(|r| r.game == "waiting") {
        let _ = writeln!(
            m,
            "| {} | {} | `{}` | `{}` | {} | {} |",
            r.seed,
            r.lever,
            r.code,
            paper_code(r.lever),
            r.agreement
                .iter()
                .map(|a| format!("{a:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            if r.seed_distinct { "yes" } else { "no" }
        );
    }
    let distinct = codes
        .iter()
        .filter(|r| r.game == "waiting" && r.lever == 2 && r.seed_distinct)
        .count();
    let _ = writeln!(m, "\n{distinct} of {} seeds converged to a distinct code for each lever. Data: [`table2_converged_messages.csv`](table2_converged_messages.csv) (also for `dlg`).\n", h.seeds.len());
    let _ = writeln!(m, "## What was run\n");
    let _ = writeln!(m, "Both games' full configurations are in [`config.toml`](config.toml); each run's directory is under `runs/` (epochs.csv, grad_steps.csv, checkpoints.csv, run.json). Message gradients are the exact d(sum of 1/2 TD errors)/d(message) captured by a zero probe variable on every delivered message (before the 1/(agents x batch) normalisation); \"non-zero\" means exactly non-zero. Checkpoint probes run {} ordinary training-mode trials with frozen weights (not the paper's batch copies, which hide the inputs behind batch normalisation, spec 9.3). Per-epoch curves are the training batches' statistics averaged over windows of {} epochs.", h.cfg.dlg.probe.probe_trials, h.cfg.window);
    m
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(h: &H4Runs, opts: &H4Options) -> Result<Summary> {
    let staged = StagedDir::new(&opts.out, opts.force)?;
    let dir = staged.path().to_path_buf();
    let summary = summarise(h, opts.quick);
    write_file(
        dir.join("config.toml"),
        toml::to_string(&h.cfg)
            .expect("config serialises")
            .as_bytes(),
    )?;

    let mut figures: Vec<(&str, &str)> = Vec::new();
    for (magnitude, file, title) in [
        (
            false,
            "fig5_nonzero_fraction",
            "Figure 5: proportion of non-zero gradients reaching the communication",
        ),
        (
            true,
            "fig6_mean_nonzero_gradient",
            "Figure 6: average magnitude of the non-zero message gradients",
        ),
    ] {
        let rows = figure_rows(h, magnitude);
        fig_table(&rows).write_csv(dir.join(format!("{file}.csv")))?;
        line_figure(
            dir.join(format!("{file}.png")),
            title,
            &figure_panels(&rows, magnitude),
        )?;
        figures.push((file, title));
    }

    // Figure 4 at the first seed whose waiting run reached the success level.
    let fig4_note;
    let chosen = h.fig4_epochs.iter().find_map(|(s, e)| e.map(|e| (*s, e)));
    match chosen {
        Some((seed, epoch)) => {
            for (id, file) in [
                (SeriesId::Waiting, "fig4_message_scatter"),
                (SeriesId::DlgCorrect, "fig4_message_scatter_dlg"),
            ] {
                let Some(run) = h
                    .runs
                    .get(&id)
                    .and_then(|rs| rs.iter().find(|r| r.config.seed == seed))
                else {
                    continue;
                };
                let pts = message_points(&run.probe_records, epoch);
                scatter_table(&pts, id.key(), seed, epoch)
                    .write_csv(dir.join(format!("{file}.csv")))?;
                let title = format!(
                    "Figure 4: step-1 messages of {} (seed {seed}, epoch {epoch}); arrows: -mean gradient",
                    id.label()
                );
                scatter_figure(
                    dir.join(format!("{file}.png")),
                    &title,
                    &scatter_panels(&pts),
                    3,
                )?;
            }
            fig4_note = format!(
                "Figure 4 shows seed {seed} at epoch {epoch}, where its long-term test first reached {:.0} % greedy test success (the paper: 80 % after 1600 epochs), and the DLG run (correct routing) of the same seed at the same epoch. Points are the sender's pre-noise logits of bits 1 and 2; ellipses one standard deviation; arrows the negative mean gradient (the direction the receiver's loss pushes the message).",
                h.cfg.fig4_success * 100.0
            );
            figures.push((
                "fig4_message_scatter",
                "Figure 4: messages and their gradients, long-term test",
            ));
            if h.runs.contains_key(&SeriesId::DlgCorrect) {
                figures.push((
                    "fig4_message_scatter_dlg",
                    "Figure 4 (DLG): messages and their gradients at the same epoch",
                ));
            }
        }
        None => {
            fig4_note = format!(
                "No `waiting` run reached {:.0} % test success, so Figure 4 was not drawn.",
                h.cfg.fig4_success * 100.0
            );
        }
    }

    let mut codes = Vec::new();
    for (id, game) in [
        (SeriesId::Waiting, "waiting"),
        (SeriesId::DlgCorrect, "dlg"),
    ] {
        if let Some(rs) = h.runs.get(&id) {
            codes.extend(code_rows(game, rs));
        }
    }
    code_table(&codes).write_csv(dir.join("table2_converged_messages.csv"))?;

    // The runs themselves (large per-trial tables only for the epochs the report shows).
    for (id, rs) in &h.runs {
        for r in rs {
            let rd = dir
                .join("runs")
                .join(format!("{}-seed{}", id.key(), r.config.seed));
            std::fs::create_dir_all(&rd).map_err(|e| Error::io(&rd, e))?;
            let keep: Vec<usize> = [
                Some(r.config.epochs),
                h.fig4_epochs.get(&r.config.seed).copied().flatten(),
            ]
            .into_iter()
            .flatten()
            .collect();
            let trimmed = RunResult {
                config: r.config.clone(),
                epochs: r.epochs.clone(),
                probe_summaries: r.probe_summaries.clone(),
                probe_records: r
                    .probe_records
                    .iter()
                    .filter(|x| keep.contains(&x.epoch))
                    .cloned()
                    .collect(),
                wall_seconds: r.wall_seconds,
                train_seconds: r.train_seconds,
                success_probe_epoch: r.success_probe_epoch,
            };
            run::write_run_files(&rd, id.key(), &trimmed)?;
        }
    }

    write_file(
        dir.join("index.md"),
        index_md(h, &summary, &codes, &fig4_note, &figures).as_bytes(),
    )?;
    write_file(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)
            .expect("summary serialises")
            .as_bytes(),
    )?;
    staged.commit()?;
    Ok(summary)
}

/// The whole command: resolve, train, write.
pub fn run_hypothesis4(opts: &H4Options) -> Result<Summary> {
    let cfg = H4Config::load_default()?.resolve(opts)?;
    check_writable(&opts.out, opts.force)?;
    let runs = train_all(&cfg, opts)?;
    write_report(&runs, opts)
}

/// Fail before hours of training if the report could not be written.
pub fn check_writable(out: &Path, force: bool) -> Result<()> {
    let staged = StagedDir::new(out, force)?;
    drop(staged);
    Ok(())
}

/// The regression baseline of a (quick) report: its headline statistics at the key epochs with
/// explicit tolerances (fractions and success rates absolute, magnitudes relative).
pub fn baseline_json(s: &Summary) -> String {
    let mut stats = serde_json::Map::new();
    for (k, &v) in &s.headline {
        let at_key = s.key_epochs.iter().any(|e| k.ends_with(&format!("@{e}")));
        let tol = if k.contains("nonzero_frac") && at_key {
            0.1
        } else if k.contains("mean_abs_nonzero") && at_key {
            0.5 * v.abs()
        } else if k.ends_with("final_test_success") {
            0.25
        } else {
            continue;
        };
        stats.insert(k.clone(), serde_json::json!({ "value": v, "abs_tol": tol }));
    }
    let doc = serde_json::json!({
        "about": "Headline statistics of `dlg-analyze hypothesis4 --quick` with tolerances; checked by tests/hypothesis4.rs. Regenerate (explicitly) with: cargo run --release -- hypothesis4 --quick --write-baseline fixtures/regression/hypothesis4-quick.json",
        "seeds": s.seeds,
        "statistics": stats,
    });
    serde_json::to_string_pretty(&doc).expect("baseline serialises") + "\n"
}
