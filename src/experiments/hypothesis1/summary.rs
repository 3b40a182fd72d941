//! The Hypothesis-1 numbers from finished runs: per configuration the seeds reaching the success
//! level and when, Table 1 (fastest and smallest configuration per game beside the paper's
//! rows), and the computed verdict of `summary.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::{Cell, H1Runs, H1Sweep};
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{mean, std};
use crate::run::RunResult;

const PAPER_TABLE1: &str = include_str!("../../../fixtures/paper/table1.csv");

/// The paper's reading of each derived game.
pub(super) fn game_title(game: &str) -> &str {
    match game {
        "no-limit" => "a) no limit to communication",
        "memory" => "b) single-agent memory test",
        "waiting" => "c) long-term communication test",
        other => other,
    }
}

/// One configuration (game, RNN size, layers) over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct CellStats {
    pub game: String,
    pub rnn: String,
    pub hidden: usize,
    pub layers: usize,
    pub epochs_budget: usize,
    pub seeds_expected: usize,
    pub seeds_done: usize,
    pub seeds_reached: usize,
    /// Per finished seed (seed order): the epoch of its first test reaching the level.
    pub first_epochs: Vec<Option<usize>>,
    /// Mean and std over the seeds that reached the level.
    pub mean_epoch: Option<f64>,
    pub std_epoch: Option<f64>,
    /// Mean over the seeds that reached the level of the mean of their last `success_window`
    /// tests (te_r at the end of the run: the tests after reaching, with early stopping).
    pub performance: Option<f64>,
    /// The same over every finished seed.
    pub final_test_success: Option<f64>,
    /// `final_test_success` with its spread over the seeds, for the regression baseline.
    pub final_test_success_spread: Option<Statistic>,
    /// Every expected seed finished and reached the level.
    pub all_reached: bool,
    /// The runs' own mean wall time (index.md only: summary.json and the CSVs depend on the
    /// runs' results only, so a report rebuilt from the same runs is byte for byte the same).
    #[serde(skip)]
    pub mean_wall_seconds: Option<f64>,
}

/// A row of Table 1: ours or the paper's.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Table1Row {
    pub game: String,
    pub case: String,
    pub source: String,
    pub average_performance: Option<f64>,
    pub average_epoch: Option<f64>,
    pub rnn_size: Option<usize>,
    pub rnn_layers: Option<usize>,
    pub rnn: String,
    pub seeds: Option<usize>,
    /// Ours: the configurations of the game whose seeds all finished, of all in the grid
    /// ("8/8"); only those are ranked.
    pub ranked: Option<String>,
}

/// Everything the verdict uses, for scripts and the regression test.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub seeds: Vec<u64>,
    pub success_level: f64,
    pub stop_patience: usize,
    pub epochs_budget: BTreeMap<String, usize>,
    pub runs_expected: usize,
    pub runs_done: usize,
    pub runs_missing: Vec<String>,
    /// Run directories that are incomplete or unreadable (not counted anywhere else).
    pub runs_damaged: Vec<DamagedRun>,
    pub stray_directories: Vec<String>,
    /// Sum over the finished runs of their wall time (as recorded in run.json; index.md only).
    #[serde(skip)]
    pub run_wall_seconds: f64,
    pub cells: Vec<CellStats>,
    pub table1: Vec<Table1Row>,
    /// "game/hHlL/statistic" -> value (flat, sorted: easy to diff and to regress).
    pub headline: BTreeMap<String, f64>,
    /// The regression baseline's statistics: every cell's final test success and share of
    /// seeds reaching the level (`report::baseline`).
    pub headline_spread: HeadlineSpread,
    pub verdict: Vec<String>,
}

impl Summary {
    /// What the command says about the report: its verdict, the damaged runs left out, and
    /// how many runs it rests on.
    pub fn rebuilt(&self) -> crate::experiments::Rebuilt {
        crate::experiments::Rebuilt {
            verdict: self.verdict.clone(),
            notes: self
                .runs_damaged
                .iter()
                .map(|d| format!("damaged run {}: {}", d.run, d.reason))
                .collect(),
            wrote: format!(
                " from {} of {} runs{} (index.md, table1.csv, curves, summary.json)",
                self.runs_done,
                self.runs_expected,
                if self.runs_damaged.is_empty() {
                    String::new()
                } else {
                    format!("; {} damaged, not counted", self.runs_damaged.len())
                }
            ),
        }
    }
}

/// A damaged run directory of the sweep and why it is one (file and line).
#[derive(Debug, Clone, Serialize)]
pub struct DamagedRun {
    pub run: String,
    pub reason: String,
}

/// The paper's Table 1 (`fixtures/paper/table1.csv`).
pub fn paper_table1() -> Vec<Table1Row> {
    PAPER_TABLE1
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Table1Row {
                game: f[0].into(),
                case: f[1].into(),
                source: "paper".into(),
                average_performance: f[2].parse().ok(),
                average_epoch: f[3].parse().ok(),
                rnn_size: f[4].parse().ok(),
                rnn_layers: f[5].parse().ok(),
                rnn: "lstm (paper text)".into(),
                seeds: None,
                ranked: None,
            }
        })
        .collect()
}

/// The epoch of the first test at which the mean of the last `window` tests reaches `level`
/// (the reference code's te_r for window 10); None if it never does.
pub fn first_reaching(tests: &[(usize, f64)], level: f64, window: usize) -> Option<usize> {
    let w = window.max(1);
    (w - 1..tests.len())
        .find(|&i| mean(&tests[i + 1 - w..=i].iter().map(|x| x.1).collect::<Vec<_>>()) >= level)
        .map(|i| tests[i].0)
}

/// The mean of the last `window` tests of a run (te_r at its end).
pub(super) fn final_window(tests: &[(usize, f64)], window: usize) -> Option<f64> {
    let v: Vec<f64> = tests
        .iter()
        .rev()
        .take(window.max(1))
        .map(|x| x.1)
        .collect();
    (!v.is_empty()).then(|| mean(&v))
}

pub(super) fn opt_mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| mean(v))
}

/// A finished run with the greedy tests the report reads of it.
pub struct Done<'a> {
    pub cell: &'a Cell,
    pub run: &'a RunResult,
    /// (epoch, greedy test success) of every test.
    pub tests: Vec<(usize, f64)>,
}

/// The finished runs sorted by cell.
pub(super) fn done_runs(found: &H1Runs) -> Vec<Done<'_>> {
    let mut done: Vec<Done<'_>> = found
        .done
        .iter()
        .map(|(cell, run)| Done {
            cell,
            run,
            tests: run
                .epochs
                .iter()
                .filter_map(|e| e.test_success.map(|t| (e.stats.epoch, t)))
                .collect(),
        })
        .collect();
    done.sort_by(|a, b| a.cell.cmp(b.cell));
    done
}

/// Statistics per configuration, in the manifest's order.
pub fn cell_stats(m: &H1Sweep, done: &[Done<'_>]) -> Vec<CellStats> {
    let s = &m.settings;
    let (level, window) = (s.success_level, s.success_window);
    let mut nets: Vec<(String, usize, usize)> = Vec::new();
    for c in s.cells() {
        if !nets.contains(&c.net()) {
            nets.push(c.net());
        }
    }
    nets.into_iter()
        .map(|(game, hidden, layers)| {
            let mut runs: Vec<&Done<'_>> = done
                .iter()
                .filter(|r| r.cell.net() == (game.clone(), hidden, layers))
                .collect();
            runs.sort_by_key(|r| r.cell.seed);
            let first: Vec<Option<usize>> = runs
                .iter()
                .map(|r| first_reaching(&r.tests, level, window))
                .collect();
            let reached: Vec<f64> = first.iter().flatten().map(|&e| e as f64).collect();
            let perf: Vec<f64> = runs
                .iter()
                .zip(&first)
                .filter(|(_, f)| f.is_some())
                .filter_map(|(r, _)| final_window(&r.tests, window))
                .collect();
            let fin: Vec<f64> = runs
                .iter()
                .filter_map(|r| final_window(&r.tests, window))
                .collect();
            let walls: Vec<f64> = runs.iter().map(|r| r.run.wall_seconds).collect();
            let rnn = runs.first().map_or_else(
                || {
                    s.cell_config(&Cell {
                        game: game.clone(),
                        hidden,
                        layers,
                        seed: s.first_seed,
                    })
                    .map_or("?".into(), |c| rnn_name(&c))
                },
                |r| rnn_name(&r.run.config),
            );
            CellStats {
                epochs_budget: s.game(&game).map_or(0, |g| g.epochs),
                rnn,
                hidden,
                layers,
                seeds_expected: s.seeds,
                seeds_done: runs.len(),
                seeds_reached: reached.len(),
                mean_epoch: opt_mean(&reached),
                std_epoch: (!reached.is_empty()).then(|| std(&reached)),
                performance: opt_mean(&perf),
                final_test_success: opt_mean(&fin),
                final_test_success_spread: Statistic::of(&fin, Kind::Share),
                all_reached: runs.len() == s.seeds && reached.len() == s.seeds,
                mean_wall_seconds: opt_mean(&walls),
                first_epochs: first,
                game,
            }
        })
        .collect()
}

pub(super) fn rnn_name(c: &crate::config::Config) -> String {
    match c.model.rnn {
        crate::model::RnnKind::Lstm => "lstm".into(),
        crate::model::RnnKind::Gru => "gru".into(),
    }
}

/// Our fastest and smallest configuration of `game` among those reaching the level in every
/// seed. Fastest: lowest mean first epoch (ties: the smaller net); smallest: lowest RNN size,
/// then fewer layers (ties: the faster).
pub fn ours<'a>(
    game: &str,
    cells: &'a [CellStats],
) -> (Option<&'a CellStats>, Option<&'a CellStats>) {
    let ok: Vec<&CellStats> = cells
        .iter()
        .filter(|c| c.game == game && c.all_reached)
        .collect();
    let key_e = |c: &CellStats| c.mean_epoch.unwrap_or(f64::INFINITY);
    let fastest = ok.iter().copied().min_by(|a, b| {
        key_e(a)
            .total_cmp(&key_e(b))
            .then((a.hidden, a.layers).cmp(&(b.hidden, b.layers)))
    });
    let smallest = ok.iter().copied().min_by(|a, b| {
        (a.hidden, a.layers)
            .cmp(&(b.hidden, b.layers))
            .then(key_e(a).total_cmp(&key_e(b)))
    });
    (fastest, smallest)
}

pub(super) fn row_of(game: &str, case: &str, c: Option<&CellStats>, ranked: String) -> Table1Row {
    Table1Row {
        game: game.into(),
        case: case.into(),
        source: "ours".into(),
        average_performance: c.and_then(|c| c.performance),
        average_epoch: c.and_then(|c| c.mean_epoch),
        rnn_size: c.map(|c| c.hidden),
        rnn_layers: c.map(|c| c.layers),
        rnn: c.map_or("none reached".into(), |c| c.rnn.clone()),
        seeds: c.map(|c| c.seeds_reached),
        ranked: Some(ranked),
    }
}

/// Table 1: per game our fastest and smallest rows, then the paper's.
pub fn table1(m: &H1Sweep, cells: &[CellStats]) -> Vec<Table1Row> {
    let paper = paper_table1();
    let mut rows = Vec::new();
    for g in &m.settings.games {
        let (f, s) = ours(&g.analysis, cells);
        let of_game: Vec<&CellStats> = cells.iter().filter(|c| c.game == g.analysis).collect();
        let ranked = format!(
            "{}/{}",
            of_game
                .iter()
                .filter(|c| c.seeds_done == c.seeds_expected)
                .count(),
            of_game.len()
        );
        rows.push(row_of(&g.analysis, "fastest", f, ranked.clone()));
        rows.push(row_of(&g.analysis, "smallest", s, ranked));
        rows.extend(paper.iter().filter(|p| p.game == g.analysis).cloned());
    }
    rows
}

pub(super) fn f3(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

pub(super) fn f0(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.0}"))
}

pub(super) fn net(c: &CellStats) -> String {
    format!("{}x{}", c.hidden, c.layers)
}

/// Compute the summary and the verdict from the finished runs.
pub fn summarise(m: &H1Sweep, found: &H1Runs) -> Summary {
    let (missing, strays) = (&found.missing, &found.strays);
    let done = done_runs(found);
    let s = &m.settings;
    let cells = cell_stats(m, &done);
    let table1 = table1(m, &cells);
    let mut headline = BTreeMap::new();
    let mut spread = HeadlineSpread::new("hypothesis1", m.quick, &s.seeds());
    for c in &cells {
        let k = format!("{}/h{}-l{}", c.game, c.hidden, c.layers);
        if let Some(v) = c.final_test_success {
            headline.insert(format!("{k}/final_test_success"), v);
            spread.put(
                format!("{k}/final_test_success"),
                c.final_test_success_spread,
            );
        }
        if c.seeds_done > 0 {
            headline.insert(
                format!("{k}/reached_fraction"),
                c.seeds_reached as f64 / c.seeds_done as f64,
            );
            let reached: Vec<f64> = c
                .first_epochs
                .iter()
                .map(|f| f64::from(u8::from(f.is_some())))
                .collect();
            spread.put(
                format!("{k}/reached_fraction"),
                Statistic::of(&reached, Kind::Share),
            );
        }
    }
    let paper = paper_table1();
    let mut verdict = Vec::new();
    let mut learnable = Vec::new();
    let mut not_shown = Vec::new();
    for g in &s.games {
        let game = g.analysis.as_str();
        let gc: Vec<&CellStats> = cells.iter().filter(|c| c.game == game).collect();
        let complete = gc.iter().filter(|c| c.seeds_done == s.seeds).count();
        let ok = gc.iter().filter(|c| c.all_reached).count();
        let (fastest, smallest) = ours(game, &cells);
        let p = |case: &str| paper.iter().find(|r| r.game == game && r.case == case);
        let paper_txt = |case: &str| {
            p(case).map_or("not in the paper".into(), |r| {
                format!(
                    "{}x{} at epoch {} ({})",
                    r.rnn_size.unwrap_or(0),
                    r.rnn_layers.unwrap_or(0),
                    f0(r.average_epoch),
                    f3(r.average_performance)
                )
            })
        };
        let mut para = format!(
            "{} ({}): {} of {} configurations finished all {} seeds; {} reach test success {} in every seed within {} epochs.",
            game_title(game),
            gc.first().map_or("?", |c| c.rnn.as_str()),
            complete,
            gc.len(),
            s.seeds,
            ok,
            s.success_level,
            g.epochs
        );
        match (fastest, smallest) {
            (Some(f), Some(sm)) => {
                learnable.push(game.to_string());
                let pf = p("fastest");
                let faster = match pf.and_then(|r| r.average_epoch) {
                    Some(e) if f.mean_epoch.is_some_and(|x| x < e) => " (faster than the paper's)",
                    Some(_) => " (slower than the paper's)",
                    None => "",
                };
                let ps = p("smallest");
                let size_cmp = match ps.and_then(|r| r.rnn_size.zip(r.rnn_layers)) {
                    Some(n) if (sm.hidden, sm.layers) < n => "smaller than the paper's smallest",
                    Some(n) if (sm.hidden, sm.layers) == n => "the paper's smallest size",
                    Some(_) => "larger than the paper's smallest",
                    None => "",
                };
                let grid_min = s.hidden.iter().min().copied().unwrap_or(0);
                let floor = if sm.hidden == grid_min {
                    format!(", the smallest size of the grid ({grid_min}), so the true smallest may be smaller")
                } else {
                    String::new()
                };
                write!(
                    para,
                    " Fastest: {} at mean epoch {} ± {} (performance {}; paper: {}){faster}. Smallest: {} at mean epoch {} (performance {}; paper: {}): {size_cmp}{floor}.",
                    net(f),
                    f0(f.mean_epoch),
                    f0(f.std_epoch),
                    f3(f.performance),
                    paper_txt("fastest"),
                    net(sm),
                    f0(sm.mean_epoch),
                    f3(sm.performance),
                    paper_txt("smallest"),
                )
                .expect("string");
            }
            _ => {
                not_shown.push(game.to_string());
                let best = gc.iter().filter(|c| c.seeds_done > 0).max_by(|a, b| {
                    (a.seeds_reached as f64 / a.seeds_done as f64)
                        .total_cmp(&(b.seeds_reached as f64 / b.seeds_done as f64))
                        .then(
                            a.final_test_success
                                .unwrap_or(0.0)
                                .total_cmp(&b.final_test_success.unwrap_or(0.0)),
                        )
                });
                match best {
                    Some(b) => write!(
                        para,
                        " No configuration qualifies, so Table 1 is not reproduced for this game within the budget; the best is {} with {} of {} finished seeds reaching the level (mean of the last tests {}). Paper: fastest {}, smallest {}.",
                        net(b),
                        b.seeds_reached,
                        b.seeds_done,
                        f3(b.final_test_success),
                        paper_txt("fastest"),
                        paper_txt("smallest")
                    )
                    .expect("string"),
                    None => write!(para, " No run of this game has finished.").expect("string"),
                }
            }
        }
        let partial: Vec<String> = gc
            .iter()
            .filter(|c| c.seeds_done < s.seeds)
            .map(|c| format!("{} ({} of {} seeds)", net(c), c.seeds_done, s.seeds))
            .collect();
        if !partial.is_empty() {
            write!(
                para,
                " Not ranked because runs are missing: {}.",
                partial.join(", ")
            )
            .expect("string");
        }
        verdict.push(para);
    }
    verdict.push(format!(
        "Hypothesis 1 (the sub-tasks are learnable with this algorithm and model): {}{}",
        if learnable.is_empty() {
            "not shown for any game within these budgets.".to_string()
        } else {
            format!(
                "supported for {} (some configuration reaches {} in every seed).",
                learnable.join(", "),
                s.success_level
            )
        },
        if not_shown.is_empty() || learnable.is_empty() {
            String::new()
        } else {
            format!(" Not shown within the budget for {}.", not_shown.join(", "))
        }
    ));
    if !missing.is_empty() {
        verdict.push(format!(
            "This report is partial: {} of {} runs are missing.",
            missing.len(),
            s.cells().len()
        ));
    }
    if !found.damaged.is_empty() {
        verdict.push(format!(
            "{} of {} run directories are damaged and not counted: {}.",
            found.damaged.len(),
            s.cells().len(),
            found
                .damaged
                .iter()
                .map(|(c, _)| c.dir_name())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Summary {
        quick: m.quick,
        seeds: s.seeds(),
        success_level: s.success_level,
        stop_patience: s.stop_patience,
        epochs_budget: s
            .games
            .iter()
            .map(|g| (g.analysis.clone(), g.epochs))
            .collect(),
        runs_expected: s.cells().len(),
        runs_done: done.len(),
        runs_missing: missing.iter().map(Cell::dir_name).collect(),
        runs_damaged: found
            .damaged
            .iter()
            .map(|(c, reason)| DamagedRun {
                run: c.dir_name(),
                reason: reason.clone(),
            })
            .collect(),
        stray_directories: strays.to_vec(),
        // + 0.0: an empty sum of floats is -0.0, which would print as "-0 s".
        run_wall_seconds: done.iter().map(|r| r.run.wall_seconds).sum::<f64>() + 0.0,
        cells,
        table1,
        headline,
        headline_spread: spread,
        verdict,
    }
}
