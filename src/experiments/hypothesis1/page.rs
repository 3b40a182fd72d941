//! The Hypothesis-1 report's learning curves (figures with their CSV data), its markdown page,
//! and the report directory.

use std::fmt::Write as _;
use std::path::Path;

use super::summary::{
    cells_table, f0, f3, game_title, net, paper_table1, rnn_name, runs_table, summarise,
    table1_table, Summary,
};
use super::{Cell, Manifest, RunRecord, RunsFound};
use crate::error::Result;
use crate::experiments::scaffold::{curve_series, curve_table, CurveColumn, CurveRow};
use crate::report::{
    line_figure, mean, mean_std_by_index, write_file, write_json, write_toml, LinePanel, Output,
    Series, SeriesStyle, StagedDir,
};

/// The columns of `curves_<game>.csv`.
const CURVE_COLUMNS: [CurveColumn; 7] = [
    CurveColumn::Series("game"),
    CurveColumn::Hidden,
    CurveColumn::Layers,
    CurveColumn::EpochFloat,
    CurveColumn::Mean("mean_test_success"),
    CurveColumn::Std("std_test_success"),
    CurveColumn::N("seeds"),
];

/// Per run: trailing mean over `window` tests. Returns (test epochs, smoothed values).
fn smoothed(r: &RunRecord, window: usize) -> (Vec<usize>, Vec<f64>) {
    let v: Vec<f64> = r.tests.iter().map(|x| x.1).collect();
    let y = (0..v.len())
        .map(|i| mean(&v[i.saturating_sub(window - 1)..=i]))
        .collect();
    (r.tests.iter().map(|x| x.0).collect(), y)
}

/// Mean ± std over seeds of the smoothed test success of every configuration of `game`.
pub fn curve_rows(m: &Manifest, done: &[RunRecord], game: &str) -> Vec<CurveRow> {
    let s = &m.settings;
    let mut rows = Vec::new();
    for &l in &s.layers {
        for &h in &s.hidden {
            let runs: Vec<&RunRecord> = done
                .iter()
                .filter(|r| r.cell.game == game && r.cell.hidden == h && r.cell.layers == l)
                .collect();
            let curves: Vec<(Vec<usize>, Vec<f64>)> =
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
                    epoch: x,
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

/// One panel per layer count, one curve per RNN size, the level as a line, the paper's rows of
/// that layer count as markers at (average epoch, average performance).
pub fn curve_panels(m: &Manifest, rows: &[CurveRow], game: &str) -> Vec<LinePanel> {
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

fn opt_usize(v: Option<usize>) -> String {
    v.map_or("-".into(), |x| x.to_string())
}

fn index_md(m: &Manifest, runs: &Path, sum: &Summary, figures: &[(String, String)]) -> String {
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

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    m: &Manifest,
    runs: &Path,
    found: &RunsFound<'_>,
    out: &Path,
    force: bool,
) -> Result<Summary> {
    let done = found.done;
    let staged = StagedDir::new(out, Output::Report(super::SWEEP_NAME), force)?;
    let dir = staged.path().to_path_buf();
    let sum = summarise(m, found);
    write_toml(dir.join("config.toml"), m)?;
    table1_table(&sum.table1).write_csv(dir.join("table1.csv"))?;
    cells_table(&sum.cells).write_csv(dir.join("configurations.csv"))?;
    let mut sorted: Vec<RunRecord> = done.to_vec();
    sorted.sort_by(|a, b| a.cell.cmp(&b.cell));
    runs_table(&sorted, m.settings.success_level, m.settings.success_window)
        .write_csv(dir.join("runs.csv"))?;
    let mut figures = Vec::new();
    for g in &m.settings.games {
        let rows = curve_rows(m, &sorted, &g.analysis);
        let file = format!("curves_{}", g.analysis);
        curve_table(&rows, &CURVE_COLUMNS).write_csv(dir.join(format!("{file}.csv")))?;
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
