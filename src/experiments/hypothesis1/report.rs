//! The Hypothesis-1 report from finished runs: per configuration the seeds reaching the success
//! level and when, Table 1 (fastest and smallest configuration per game beside the paper's
//! rows), learning curves per game, a computed verdict, `summary.json` and the baseline.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::{Cell, H1Config, H1Runs, H1Sweep};
use crate::error::Result;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{
    line_figure, mean, mean_std_by_index, std, write_file, write_json, write_toml, Band, LinePanel,
    Output, Series, SeriesStyle, StagedDir, Table,
};
use crate::run::RunResult;

const PAPER_TABLE1: &str = include_str!("../../../fixtures/paper/table1.csv");

/// The paper's reading of each derived game.
fn game_title(game: &str) -> &str {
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
fn final_window(tests: &[(usize, f64)], window: usize) -> Option<f64> {
    let v: Vec<f64> = tests
        .iter()
        .rev()
        .take(window.max(1))
        .map(|x| x.1)
        .collect();
    (!v.is_empty()).then(|| mean(&v))
}

fn opt_mean(v: &[f64]) -> Option<f64> {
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
fn done_runs(found: &H1Runs) -> Vec<Done<'_>> {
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

fn rnn_name(c: &crate::config::Config) -> String {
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

fn row_of(game: &str, case: &str, c: Option<&CellStats>, ranked: String) -> Table1Row {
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

fn f3(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

fn f0(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.0}"))
}

fn net(c: &CellStats) -> String {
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

/// Per run: trailing mean over `window` tests. Returns (test epochs, smoothed values).
fn smoothed(r: &Done<'_>, window: usize) -> (Vec<f64>, Vec<f64>) {
    let v: Vec<f64> = r.tests.iter().map(|x| x.1).collect();
    let y = (0..v.len())
        .map(|i| mean(&v[i.saturating_sub(window - 1)..=i]))
        .collect();
    (r.tests.iter().map(|x| x.0 as f64).collect(), y)
}

/// One row of a learning-curve CSV.
#[derive(Debug, Clone)]
pub struct CurveRow {
    pub game: String,
    pub hidden: usize,
    pub layers: usize,
    pub epoch: f64,
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

/// Mean ± std over seeds of the smoothed test success of every configuration of `game`.
pub fn curve_rows(m: &H1Sweep, done: &[Done<'_>], game: &str) -> Vec<CurveRow> {
    let s = &m.settings;
    let mut rows = Vec::new();
    for &l in &s.layers {
        for &h in &s.hidden {
            let runs: Vec<&Done<'_>> = done
                .iter()
                .filter(|r| r.cell.game == game && r.cell.hidden == h && r.cell.layers == l)
                .collect();
            let curves: Vec<(Vec<f64>, Vec<f64>)> =
                runs.iter().map(|r| smoothed(r, s.window)).collect();
            let Some(xs) = curves.iter().map(|c| &c.0).max_by_key(|x| x.len()) else {
                continue;
            };
            let ys: Vec<Vec<f64>> = curves.iter().map(|c| c.1.clone()).collect();
            let (mu, sd) = mean_std_by_index(&ys);
            for (i, &x) in xs.iter().enumerate() {
                rows.push(CurveRow {
                    game: game.into(),
                    hidden: h,
                    layers: l,
                    epoch: x,
                    mean: mu[i],
                    std: sd[i],
                    n: ys.iter().filter(|y| y.len() > i).count(),
                });
            }
        }
    }
    rows
}

fn curve_table(rows: &[CurveRow]) -> Table {
    Table::new()
        .col_str("game", rows.iter().map(|r| r.game.clone()).collect())
        .col_u64("hidden", rows.iter().map(|r| r.hidden as u64).collect())
        .col_u64("layers", rows.iter().map(|r| r.layers as u64).collect())
        .col_f64("epoch", rows.iter().map(|r| r.epoch).collect())
        .col_f64("mean_test_success", rows.iter().map(|r| r.mean).collect())
        .col_f64("std_test_success", rows.iter().map(|r| r.std).collect())
        .col_u64("seeds", rows.iter().map(|r| r.n as u64).collect())
}

/// One panel per layer count, one curve per RNN size, the level as a line, the paper's rows of
/// that layer count as markers at (average epoch, average performance).
pub fn curve_panels(m: &H1Sweep, rows: &[CurveRow], game: &str) -> Vec<LinePanel> {
    let s = &m.settings;
    let paper = paper_table1();
    let max_x = rows.iter().map(|r| r.epoch).fold(10.0, f64::max);
    s.layers
        .iter()
        .map(|&l| {
            let mut series = Vec::new();
            for (i, &h) in s.hidden.iter().enumerate() {
                let rs: Vec<&CurveRow> = rows
                    .iter()
                    .filter(|r| r.layers == l && r.hidden == h)
                    .collect();
                if rs.is_empty() {
                    continue;
                }
                series.push(Series {
                    label: format!("RNN {h}x{l} (mean ± std over seeds)"),
                    x: rs.iter().map(|r| r.epoch).collect(),
                    y: rs.iter().map(|r| r.mean).collect(),
                    band: Some(Band::PlusMinus(rs.iter().map(|r| r.std).collect())),
                    style: SeriesStyle::Line,
                    color: i,
                });
            }
            series.push(Series {
                label: format!("success level {}", s.success_level),
                x: vec![0.0, max_x],
                y: vec![s.success_level; 2],
                band: None,
                style: SeriesStyle::Line,
                color: 7,
            });
            for p in paper
                .iter()
                .filter(|p| p.game == game && p.rnn_layers == Some(l))
            {
                series.push(Series {
                    label: format!("paper {} {}x{}", p.case, p.rnn_size.unwrap_or(0), l),
                    x: vec![p.average_epoch.unwrap_or(f64::NAN)],
                    y: vec![p.average_performance.unwrap_or(f64::NAN)],
                    band: None,
                    style: SeriesStyle::Markers,
                    color: if p.case == "fastest" { 8 } else { 9 },
                });
            }
            LinePanel {
                title: format!(
                    "{}, {l} layer{}",
                    game_title(game),
                    if l == 1 { "" } else { "s" }
                ),
                x_label: "epoch".into(),
                y_label: format!("greedy test success (mean of {} tests)", s.window),
                log_y: false,
                y_range: Some((0.0, 1.02)),
                x_range: None,
                series,
            }
        })
        .collect()
}

fn runs_table(done: &[Done<'_>], level: f64, window: usize) -> Table {
    Table::new()
        .col_str("game", done.iter().map(|r| r.cell.game.clone()).collect())
        .col_u64(
            "hidden",
            done.iter().map(|r| r.cell.hidden as u64).collect(),
        )
        .col_u64(
            "layers",
            done.iter().map(|r| r.cell.layers as u64).collect(),
        )
        .col_u64("seed", done.iter().map(|r| r.cell.seed).collect())
        .col_u64(
            "epochs_run",
            done.iter().map(|r| r.run.epochs.len() as u64).collect(),
        )
        .col_opt_f64(
            "first_epoch_reaching",
            done.iter()
                .map(|r| first_reaching(&r.tests, level, window).map(|e| e as f64))
                .collect(),
        )
        .col_opt_f64(
            "final_test_success",
            done.iter()
                .map(|r| final_window(&r.tests, window))
                .collect(),
        )
}

fn cells_table(cells: &[CellStats]) -> Table {
    let c = cells;
    Table::new()
        .col_str("game", c.iter().map(|x| x.game.clone()).collect())
        .col_str("rnn", c.iter().map(|x| x.rnn.clone()).collect())
        .col_u64("hidden", c.iter().map(|x| x.hidden as u64).collect())
        .col_u64("layers", c.iter().map(|x| x.layers as u64).collect())
        .col_u64(
            "epochs_budget",
            c.iter().map(|x| x.epochs_budget as u64).collect(),
        )
        .col_u64(
            "seeds_expected",
            c.iter().map(|x| x.seeds_expected as u64).collect(),
        )
        .col_u64(
            "seeds_done",
            c.iter().map(|x| x.seeds_done as u64).collect(),
        )
        .col_u64(
            "seeds_reached",
            c.iter().map(|x| x.seeds_reached as u64).collect(),
        )
        .col_opt_f64("mean_first_epoch", c.iter().map(|x| x.mean_epoch).collect())
        .col_opt_f64("std_first_epoch", c.iter().map(|x| x.std_epoch).collect())
        .col_opt_f64("performance", c.iter().map(|x| x.performance).collect())
        .col_opt_f64(
            "final_test_success",
            c.iter().map(|x| x.final_test_success).collect(),
        )
        .col_str(
            "reaches_in_every_seed",
            c.iter()
                .map(|x| if x.all_reached { "yes" } else { "no" })
                .collect(),
        )
}

fn table1_table(rows: &[Table1Row]) -> Table {
    let r = rows;
    Table::new()
        .col_str("game", r.iter().map(|x| x.game.clone()).collect())
        .col_str("case", r.iter().map(|x| x.case.clone()).collect())
        .col_str("source", r.iter().map(|x| x.source.clone()).collect())
        .col_opt_f64(
            "average_performance",
            r.iter().map(|x| x.average_performance).collect(),
        )
        .col_opt_f64("average_epoch", r.iter().map(|x| x.average_epoch).collect())
        .col_opt_u64(
            "rnn_size",
            r.iter().map(|x| x.rnn_size.map(|v| v as u64)).collect(),
        )
        .col_opt_u64(
            "rnn_layers",
            r.iter().map(|x| x.rnn_layers.map(|v| v as u64)).collect(),
        )
        .col_str("rnn", r.iter().map(|x| x.rnn.clone()).collect())
        .col_opt_u64(
            "seeds",
            r.iter().map(|x| x.seeds.map(|v| v as u64)).collect(),
        )
        .col_str(
            "configurations_ranked",
            r.iter()
                .map(|x| x.ranked.clone().unwrap_or_default())
                .collect(),
        )
}

fn opt_usize(v: Option<usize>) -> String {
    v.map_or("-".into(), |x| x.to_string())
}

fn index_md(m: &H1Sweep, runs: &Path, sum: &Summary, figures: &[(String, String)]) -> String {
    let s = &m.settings;
    let mut md = String::new();
    let w = &mut md;
    writeln!(
        w,
        "# Hypothesis 1: the sub-tasks are learnable (paper Table 1){}\n",
        if m.quick { " — quick run" } else { "" }
    )
    .ok();
    writeln!(w, "The paper (section 4.2.1, 5.1) rules out that the Dungeon Lever Game fails because its sub-tasks cannot be learned: for each derived game it reports the fastest and the smallest network that reach 95 % test success in repeated runs (Table 1). This report sweeps RNN size {:?} x layers {:?} over seeds {:?} for each game and ranks the configurations that reach test success {} in every seed.\n", s.hidden, s.layers, sum.seeds, s.success_level).ok();
    writeln!(w, "## Settings\n").ok();
    writeln!(w, "- Every other setting is that of the game's own analysis (`analyses/<game>.toml`, the paper's run scripts, docs/reference-code.md §7.1), including its RNN type; the paper's text says LSTM throughout, its game-a) script uses GRU. The settings of the paper's \"smallest net\" rows are not in its repository (docs/reference-code.md §7.1), so they are the same scripts with a smaller RNN here.").ok();
    for g in &s.games {
        let c = s.cell_config(&Cell {
            game: g.analysis.clone(),
            hidden: s.hidden[0],
            layers: s.layers[0],
            seed: s.first_seed,
        });
        let desc = c.map_or("?".into(), |c| format!(
            "{} RNN, batch {}, dropout {}, learning rate {}, epsilon {}, gamma {}, comm bits {}, sigma {}",
            rnn_name(&c), c.batch, c.model.dropout, c.train.learning_rate, c.train.epsilon, c.train.gamma, c.model.comm_bits, c.dru.sigma));
        writeln!(
            w,
            "- `{}` ({}): budget {} epochs per run; {desc}{}.",
            g.analysis,
            game_title(&g.analysis),
            g.epochs,
            if g.set.is_empty() {
                String::new()
            } else {
                format!("; overrides {:?}", g.set)
            }
        )
        .ok();
    }
    writeln!(w, "- Success criterion: a run reaches the level at the first test (one every 10 epochs, one batch of the game's batch size) at which the mean of its last {} tests is at least {} (the reference code's te_r, docs/reference-code.md §4.6). It then runs {} more epochs and stops (`train.stop_at_success`, `stop_window`, `stop_patience`), or ends at its budget. The paper ran 4500 (a), 31250 (b) and 5000 (c) epochs; a configuration that does not reach the level within the budget here is reported as not reaching it, which says nothing about longer runs.", s.success_window, s.success_level, s.stop_patience).ok();
    writeln!(w, "- \"Average epoch\": the mean over seeds of the epoch at which the run reached the level. \"Average performance\": the mean over seeds of the mean of the run's last {} tests (te_r at the end of the run, i.e. the tests after reaching). Fastest: the lowest average epoch among configurations reaching the level in every seed; smallest: the lowest RNN size (then fewer layers) among them.", s.success_window).ok();
    writeln!(w, "- Runs: {} of {} finished, in `{}` (one run directory per cell: `config.toml`, `epochs.csv`, `run.json`); their wall times sum to {:.0} s.{}\n",
        sum.runs_done, sum.runs_expected, runs.display(), sum.run_wall_seconds,
        if sum.runs_missing.is_empty() { String::new() } else { format!(" Missing: {}.", sum.runs_missing.join(", ")) }).ok();
    if !sum.runs_damaged.is_empty() {
        writeln!(w, "Damaged run directories (not counted; delete them and run the sweep again to redo them):\n").ok();
        for d in &sum.runs_damaged {
            writeln!(w, "- damaged: `{}`: {}", d.run, d.reason).ok();
        }
        writeln!(w).ok();
    }
    if !sum.stray_directories.is_empty() {
        writeln!(
            w,
            "Directories in the runs directory that are no cell of this sweep (ignored): {}.\n",
            sum.stray_directories.join(", ")
        )
        .ok();
    }
    writeln!(w, "## Table 1\n").ok();
    writeln!(w, "| game | case | source | average performance | average epoch | RNN size | RNN layers | RNN | seeds | configurations ranked (all seeds finished) |").ok();
    writeln!(w, "|---|---|---|---|---|---|---|---|---|---|").ok();
    for r in &sum.table1 {
        writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            game_title(&r.game),
            r.case,
            r.source,
            f3(r.average_performance),
            f0(r.average_epoch),
            opt_usize(r.rnn_size),
            opt_usize(r.rnn_layers),
            r.rnn,
            opt_usize(r.seeds),
            r.ranked.as_deref().unwrap_or("-"),
        )
        .ok();
    }
    writeln!(
        w,
        "\nOur rows rank only the configurations whose seeds all finished (last column); while some are missing, \"fastest\" and \"smallest\" are among those only. CSV: `table1.csv`; the paper's rows from `fixtures/paper/table1.csv`.\n"
    )
    .ok();
    writeln!(w, "## Every configuration\n").ok();
    writeln!(w, "| game | RNN | seeds done | seeds reaching {} | epoch reaching, per seed | mean ± std epoch | performance | last {} tests, all seeds | mean wall s |", s.success_level, s.success_window).ok();
    writeln!(w, "|---|---|---|---|---|---|---|---|---|").ok();
    for c in &sum.cells {
        let firsts: Vec<String> = c
            .first_epochs
            .iter()
            .map(|e| e.map_or("never".into(), |e| e.to_string()))
            .collect();
        writeln!(
            w,
            "| {} | {} {} | {} / {} | {} | {} | {} ± {} | {} | {} | {} |",
            c.game,
            c.rnn,
            net(c),
            c.seeds_done,
            c.seeds_expected,
            c.seeds_reached,
            if firsts.is_empty() {
                "-".into()
            } else {
                firsts.join(", ")
            },
            f0(c.mean_epoch),
            f0(c.std_epoch),
            f3(c.performance),
            f3(c.final_test_success),
            f0(c.mean_wall_seconds)
        )
        .ok();
    }
    writeln!(
        w,
        "\nCSV: `configurations.csv` (per configuration), `runs.csv` (per run).\n"
    )
    .ok();
    writeln!(w, "## Learning curves\n").ok();
    writeln!(w, "Greedy test success, a trailing mean over {} tests per seed, then mean ± std over seeds. A run that stopped early ends its curve; after that the mean is over the seeds still running (column `seeds` of the CSV). Markers: the paper's Table-1 rows of the same layer count at (average epoch, average performance).\n", s.window).ok();
    for (file, title) in figures {
        writeln!(
            w,
            "### {title}\n\n![{title}]({file}.png)\n\nData: `{file}.csv`\n"
        )
        .ok();
    }
    writeln!(w, "## Verdict\n").ok();
    for p in &sum.verdict {
        writeln!(w, "{p}\n").ok();
    }
    writeln!(w, "## Files\n\n`index.md` (this page), `summary.json` (every number above), `config.toml` (the sweep's settings), `table1.csv`, `configurations.csv`, `runs.csv`, `curves_<game>.png/.csv`.").ok();
    md
}

/// The report's `config.toml`: the sweep's settings, as in its runs directory's `sweep.toml`.
#[derive(Serialize)]
struct ReportConfig<'a> {
    sweep: &'a str,
    quick: bool,
    settings: &'a H1Config,
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    m: &H1Sweep,
    runs: &Path,
    found: &H1Runs,
    out: &Path,
    force: bool,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(super::REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let sum = summarise(m, found);
    let config = ReportConfig {
        sweep: super::REPORT,
        quick: m.quick,
        settings: &m.settings,
    };
    write_toml(dir.join("config.toml"), &config)?;
    table1_table(&sum.table1).write_csv(dir.join("table1.csv"))?;
    cells_table(&sum.cells).write_csv(dir.join("configurations.csv"))?;
    let sorted = done_runs(found);
    runs_table(&sorted, m.settings.success_level, m.settings.success_window)
        .write_csv(dir.join("runs.csv"))?;
    let mut figures = Vec::new();
    for g in &m.settings.games {
        let rows = curve_rows(m, &sorted, &g.analysis);
        let file = format!("curves_{}", g.analysis);
        curve_table(&rows).write_csv(dir.join(format!("{file}.csv")))?;
        let title = format!(
            "Learning curves, {} (RNN size x layers)",
            game_title(&g.analysis)
        );
        line_figure(
            dir.join(format!("{file}.png")),
            &title,
            &curve_panels(m, &rows, &g.analysis),
        )?;
        figures.push((file, title));
    }
    write_file(
        dir.join("index.md"),
        index_md(m, runs, &sum, &figures).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &sum)?;
    staged.commit()?;
    Ok(sum)
}
