//! What every report module shares: the lines its `index.md` starts with, the flags its
//! settings take first, and the learning-curve helpers (the first epoch reaching a level, the
//! mean of the last tests, one curve row with its CSV columns and its figure series).

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::runs::ReportOptions;
use crate::error::{Error, Result};
use crate::learn::stop::RunSeconds;
use crate::report::{mean, Band, Series, SeriesStyle, Table};
use crate::run::{self, RunResult};

/// The paper the reports reproduce, as their pages cite it.
pub const PAPER: &str = "Ossenkopf, Jorgensen, Geihs (SAC'19)";

/// `section S of` the paper.
pub fn paper_section(section: &str) -> String {
    format!("section {section} of {PAPER}")
}

/// What the first lines of a report page say.
pub struct PageHeader<'a> {
    pub title: &'a str,
    /// What the report reproduces, after "Reproduces " (e.g. [`paper_section`] and what it
    /// trains).
    pub reproduces: &'a str,
    pub seeds: &'a [u64],
    pub quick: bool,
    /// The runs directory.
    pub runs: &'a Path,
    pub n_runs: usize,
    /// Where the runs' own time went, summed over runs.
    pub run_seconds: RunSeconds,
    /// The report's command name (`dlg-analyze report NAME`).
    pub report: &'a str,
}

/// The title and first paragraph of every `index.md`: what it reproduces, the seeds, the
/// `--quick` warning, where its runs are and how to rebuild it from them, what made it.
pub fn page_header(h: &PageHeader<'_>) -> String {
    format!(
        "# {}\n\nReproduces {}. Seeds {:?}{}. Its {} runs are in `{}` (they took {}; each run's `run.json` has its own); rebuild this report from them with `dlg-analyze report {} --runs {}`. {}.\n\n",
        h.title,
        h.reproduces,
        h.seeds,
        if h.quick {
            " (`--quick`: small networks, few epochs; not for conclusions)"
        } else {
            ""
        },
        h.n_runs,
        h.runs.display(),
        h.run_seconds.account(),
        h.report,
        h.runs.display(),
        run::provenance()
    )
}

/// A report's summary with what made it (`build`), as its `summary.json` holds it.
#[derive(Serialize)]
struct WithBuild<'a, S: Serialize> {
    #[serde(flatten)]
    summary: &'a S,
    build: crate::build_info::Build,
}

/// Write `summary.json` into the report directory `dir`: the summary's fields, then `build`.
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> Result<()> {
    let build = crate::build_info::current();
    crate::report::write_json(dir.join("summary.json"), &WithBuild { summary, build })
}

/// The most seeds a report runs.
pub const MAX_SEEDS: usize = 1000;

/// `--seeds` (or the settings' `seeds`) is a usable number of seeds.
pub fn check_seeds(seeds: usize) -> Result<()> {
    if seeds == 0 || seeds > MAX_SEEDS {
        return Err(Error::config("--seeds", "must be an integer in 1..=1000"));
    }
    Ok(())
}

/// The seeds `first, first + 1, ...`, `n` of them.
pub fn seed_list(first: u64, n: usize) -> Vec<u64> {
    (0..n as u64).map(|i| first.wrapping_add(i)).collect()
}

/// A report's settings file: `--config FILE`, or the built-in `analyses/NAME.toml`; its text
/// and the name its errors give it. Says in one line when the working directory holds an
/// `analyses/NAME.toml` that differs from the built-in file, which of them is used.
pub fn settings_text(opts: &ReportOptions, name: &str) -> Result<(String, String)> {
    if let Some(note) = crate::analyses::local_copy_note(name, opts.config.as_deref(), "--config ")
    {
        eprintln!("{note}");
    }
    match &opts.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| {
                Error::config("--config", format!("cannot read `{}`: {e}", path.display()))
            })?;
            Ok((text, path.display().to_string()))
        }
        None => {
            let text = crate::analyses::builtin(name)
                .ok_or_else(|| Error::Other(format!("no built-in settings `{name}`")))?;
            Ok((text.to_string(), format!("analyses/{name}.toml")))
        }
    }
}

/// A report's settings parsed from `text` (an unknown field or a wrong type is named, with the
/// allowed ones, under the file's name `origin`).
pub fn parse_settings<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| Error::config(origin, super::runs::one_line(&e.to_string())))
}

/// The flags every report's settings take first, in this order: `--quick`'s overrides
/// (`quick`), `--set`, `--seeds` (into the field `seeds` points at). The caller checks the
/// result ([`check_seeds`] among its checks).
pub fn apply_flags<T>(
    mut cfg: T,
    opts: &ReportOptions,
    quick: impl FnOnce(&mut T),
    seeds: impl FnOnce(&mut T) -> &mut usize,
) -> Result<T>
where
    T: Serialize + DeserializeOwned + Clone,
{
    if opts.quick {
        quick(&mut cfg);
    }
    let mut cfg = crate::config::with_sets(&cfg, &opts.sets)?;
    if let Some(s) = opts.seeds {
        *seeds(&mut cfg) = s;
    }
    Ok(cfg)
}

/// (epoch, greedy test success) of every test of a run, in epoch order.
pub fn test_points(r: &RunResult) -> Vec<(usize, f64)> {
    r.epochs
        .iter()
        .filter_map(|e| e.test_success.map(|t| (e.stats.epoch, t)))
        .collect()
}

/// The epoch of the first test whose success reached `level` (as `run.json`'s
/// `first_epoch_test_success_095`); None if none did.
pub fn first_reaching(tests: &[(usize, f64)], level: f64) -> Option<usize> {
    tests.iter().find(|t| t.1 >= level).map(|t| t.0)
}

/// A run's settings in words, for the sentences that hold only under them.
pub fn describe_config(cfg: &crate::config::Config) -> String {
    let m = &cfg.model;
    let t = &cfg.train;
    format!(
        "{} {} x {}, batch norm {}, dropout {}, sigma {}, lr {}, epsilon {}, {}, {} epochs of batch {}",
        format!("{:?}", m.rnn).to_uppercase(),
        m.layers,
        m.hidden,
        if m.batch_norm { "on" } else { "off" },
        m.dropout,
        cfg.dru.sigma,
        t.learning_rate,
        t.epsilon,
        t.optimizer.name(),
        cfg.epochs,
        cfg.batch
    )
}

/// A run's grade against its game's exact no-communication floor (0 for a game without one),
/// with that floor; None without a final evaluation.
pub fn run_grade(r: &RunResult) -> Option<(crate::probe::listening::Grade, f64)> {
    let eval = r.final_eval.as_ref()?;
    let floor =
        crate::game::floor::floors(r.config.game, r.config.nsteps()).map_or(0.0, |f| f.no_comm);
    Some((eval.grade(floor), floor))
}

/// The mean of the last `n` tests (None without tests). Summed from the last test back, so
/// every report gets the same bits for the same tests.
pub fn final_mean(tests: &[(usize, f64)], n: usize) -> Option<f64> {
    let last: Vec<f64> = tests.iter().rev().take(n).map(|t| t.1).collect();
    (!last.is_empty()).then(|| mean(&last))
}

/// One point of a curve CSV: the mean ± std over the runs of a series at one epoch. A report
/// fills the fields its CSV has ([`curve_table`] names them) and leaves the others at their
/// defaults.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CurveRow {
    /// The series (`hypothesis1`: the game).
    pub series: String,
    /// What the values are measured on (`hierarchy`: greedy test, training batches,
    /// checkpoint probe).
    pub source: String,
    /// The configuration's RNN size and layers (`hypothesis1`).
    pub hidden: usize,
    pub layers: usize,
    pub epoch: usize,
    /// The window of epochs ending at `epoch` whose tests the point averages (`figures`).
    pub window: usize,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    /// The runs the point averages.
    pub n: usize,
    /// Runs still training at `epoch` (`hierarchy`: the others count with their final
    /// performance).
    pub n_running: usize,
}

/// A column of a curve CSV; the text is its header where reports name it differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CurveColumn {
    Series(&'static str),
    Source,
    Hidden,
    Layers,
    /// The epoch as an integer.
    Epoch,
    /// The epoch as a float (`10.0`).
    EpochFloat,
    Window,
    Mean(&'static str),
    Std(&'static str),
    N(&'static str),
    NRunning,
}

/// The curve CSV of `rows`, with `columns` in this order.
pub fn curve_table(rows: &[CurveRow], columns: &[CurveColumn]) -> Table {
    let count =
        |f: fn(&CurveRow) -> usize| -> Vec<u64> { rows.iter().map(|r| f(r) as u64).collect() };
    columns.iter().fold(Table::new(), |t, c| match *c {
        CurveColumn::Series(name) => {
            t.col_str(name, rows.iter().map(|r| r.series.clone()).collect())
        }
        CurveColumn::Source => t.col_str("source", rows.iter().map(|r| r.source.clone()).collect()),
        CurveColumn::Hidden => t.col_u64("hidden", count(|r| r.hidden)),
        CurveColumn::Layers => t.col_u64("layers", count(|r| r.layers)),
        CurveColumn::Epoch => t.col_u64("epoch", count(|r| r.epoch)),
        CurveColumn::EpochFloat => {
            t.col_f64("epoch", rows.iter().map(|r| r.epoch as f64).collect())
        }
        CurveColumn::Window => t.col_u64("window", count(|r| r.window)),
        CurveColumn::Mean(name) => t.col_opt_f64(name, rows.iter().map(|r| r.mean).collect()),
        CurveColumn::Std(name) => t.col_opt_f64(name, rows.iter().map(|r| r.std).collect()),
        CurveColumn::N(name) => t.col_u64(name, count(|r| r.n)),
        CurveColumn::NRunning => t.col_u64("n_running", count(|r| r.n_running)),
    })
}

/// A curve as a figure's series: the mean against the epoch, with a ± std band when drawn
/// as a line (a missing mean is a gap, a missing std no band).
pub fn curve_series<'a>(
    rows: impl IntoIterator<Item = &'a CurveRow>,
    label: impl Into<String>,
    style: SeriesStyle,
    color: usize,
) -> Series {
    let rows: Vec<&CurveRow> = rows.into_iter().collect();
    Series {
        label: label.into(),
        x: rows.iter().map(|r| r.epoch as f64).collect(),
        y: rows.iter().map(|r| r.mean.unwrap_or(f64::NAN)).collect(),
        band: (style == SeriesStyle::Line)
            .then(|| Band::PlusMinus(rows.iter().map(|r| r.std.unwrap_or(0.0)).collect())),
        style,
        color,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_reaching_is_the_first_test_at_the_level() {
        let t = [(10, 0.5), (20, 0.95), (30, 0.9), (40, 1.0)];
        assert_eq!(first_reaching(&t, 0.95), Some(20));
        assert_eq!(first_reaching(&t, 0.99), Some(40));
        assert_eq!(first_reaching(&t, 1.01), None);
        assert_eq!(first_reaching(&[], 0.0), None);
    }

    #[test]
    fn final_mean_averages_the_last_tests() {
        let t = [(10, 0.0), (20, 0.5), (30, 0.25), (40, 1.0)];
        assert_eq!(final_mean(&t, 2), Some(0.625));
        assert_eq!(final_mean(&t, 10), Some(0.4375));
        assert_eq!(final_mean(&t, 0), None);
        assert_eq!(final_mean(&[], 3), None);
    }

    #[test]
    fn seeds_are_checked_and_listed() {
        assert!(check_seeds(0).is_err());
        assert!(check_seeds(MAX_SEEDS + 1).is_err());
        assert!(check_seeds(1).is_ok() && check_seeds(MAX_SEEDS).is_ok());
        assert_eq!(seed_list(7, 3), vec![7, 8, 9]);
        assert_eq!(seed_list(u64::MAX, 2), vec![u64::MAX, 0]);
    }

    #[test]
    fn curve_columns_keep_each_reports_types_and_names() {
        let rows = [CurveRow {
            series: "a".into(),
            epoch: 10,
            mean: Some(0.5),
            n: 2,
            ..CurveRow::default()
        }];
        let csv = |cols: &[CurveColumn]| {
            String::from_utf8(curve_table(&rows, cols).to_csv_bytes().unwrap()).unwrap()
        };
        assert_eq!(
            csv(&[
                CurveColumn::Series("game"),
                CurveColumn::Epoch,
                CurveColumn::Mean("mean"),
                CurveColumn::Std("std"),
            ]),
            "game,epoch,mean,std\na,10,0.5,\n"
        );
        assert_eq!(
            csv(&[CurveColumn::EpochFloat, CurveColumn::N("seeds")]),
            "epoch,seeds\n10.0,2\n"
        );
    }

    #[test]
    fn the_header_names_the_runs_and_warns_when_quick() {
        let header = |quick| {
            page_header(&PageHeader {
                title: "T",
                reproduces: &paper_section("5.4"),
                seeds: &[1, 2],
                quick,
                runs: Path::new("/r"),
                n_runs: 4,
                run_seconds: RunSeconds {
                    epochs: 1.8,
                    tests: 0.2,
                    probes: 0.4,
                    ..Default::default()
                },
                report: "hypothesis4",
            })
        };
        let q = header(true);
        assert!(
            q.starts_with("# T\n\nReproduces section 5.4 of Ossenkopf"),
            "{q}"
        );
        assert!(q.contains("Seeds [1, 2] (`--quick`"), "{q}");
        assert!(
            q.contains("Its 4 runs are in `/r` (they took 2 s summed over runs: 75 % in training epochs, 8 % in greedy tests, 17 % in probes and evaluations, 0 % writing"),
            "{q}"
        );
        assert!(
            q.contains("`dlg-analyze report hypothesis4 --runs /r`"),
            "{q}"
        );
        assert!(!header(false).contains("--quick"));
    }
}
