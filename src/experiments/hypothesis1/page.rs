//! The Hypothesis-1 page: learning curves per game, the CSV tables, `index.md`, and the report
//! directory written from the numbers of [`super::summary`].

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::summary::*;
use super::{Cell, H1Config, H1Runs, H1Sweep};
use crate::error::Result;
use crate::experiments::scaffold::{curve_series, curve_table, CurveColumn, CurveRow};
use crate::report::{
    line_figure, mean, mean_std_by_index, write_file, write_toml, LinePanel, Output, Series,
    SeriesStyle, StagedDir, Table,
};

/// Per run: trailing mean over `window` tests. Returns (test epochs, smoothed values).
fn smoothed(r: &Done<'_>, window: usize) -> (Vec<f64>, Vec<f64>) {
    let v: Vec<f64> = r.tests.iter().map(|x| x.1).collect();
    let y = (0..v.len())
        .map(|i| mean(&v[i.saturating_sub(window - 1)..=i]))
        .collect();
    (r.tests.iter().map(|x| x.0 as f64).collect(), y)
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
                    series: game.into(),
                    hidden: h,
                    layers: l,
                    // Test epochs are whole numbers; the CSV writes them as floats.
                    epoch: x as usize,
                    mean: Some(mu[i]),
                    std: Some(sd[i]),
                    n: ys.iter().filter(|y| y.len() > i).count(),
                    ..CurveRow::default()
                });
            }
        }
    }
    rows
}

fn curve_csv(rows: &[CurveRow]) -> Table {
    use CurveColumn as C;
    curve_table(
        rows,
        &[
            C::Series("game"),
            C::Hidden,
            C::Layers,
            C::EpochFloat,
            C::Mean("mean_test_success"),
            C::Std("std_test_success"),
            C::N("seeds"),
        ],
    )
}

/// One panel per layer count, one curve per RNN size, the level as a line, the paper's rows of
/// that layer count as markers at (average epoch, average performance).
pub fn curve_panels(m: &H1Sweep, rows: &[CurveRow], game: &str) -> Vec<LinePanel> {
    let s = &m.settings;
    let paper = paper_table1();
    let max_x = rows.iter().map(|r| r.epoch as f64).fold(10.0, f64::max);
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
                series.push(curve_series(
                    rs,
                    format!("RNN {h}x{l} (mean ± std over seeds)"),
                    SeriesStyle::Line,
                    i,
                ));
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
        curve_csv(&rows).write_csv(dir.join(format!("{file}.csv")))?;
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
    crate::experiments::scaffold::write_summary(&dir, &sum)?;
    staged.commit()?;
    Ok(sum)
}
