//! The progress of training runs on stderr, shared by `train` and the report commands (a layer
//! below both [`crate::cli`] and [`crate::experiments`]): bars on a terminal; off a terminal
//! (a log file, nohup, GNU parallel, Slurm), where bars draw nothing, a plain line per run
//! about every 30 s and one per finished run.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// `--progress`: how the runs' progress is shown on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Progress {
    /// Bars when stderr is a terminal, else lines.
    #[default]
    Auto,
    /// Progress bars (redrawn in place).
    Bars,
    /// A plain line per run about every 30 s (run, epoch / total, last test success, ETA)
    /// and one per finished run.
    Lines,
    /// Nothing.
    None,
}

/// The seconds between two lines of a run in `lines` mode (default 30; for tests).
pub const INTERVAL_ENV: &str = "DLG_ANALYZE_PROGRESS_SECONDS";

impl Progress {
    /// `Auto` decided for this process's stderr.
    pub fn resolve(self) -> Progress {
        match self {
            Progress::Auto if std::io::stderr().is_terminal() => Progress::Bars,
            Progress::Auto => Progress::Lines,
            other => other,
        }
    }

    /// `--quiet` (kept beside `--progress`) means none.
    pub fn unless_quiet(self, quiet: bool) -> Progress {
        if quiet {
            Progress::None
        } else {
            self
        }
    }
}

fn interval() -> Duration {
    let secs = std::env::var(INTERVAL_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .unwrap_or(30.0);
    Duration::from_secs_f64(secs)
}

/// `h:mm:ss` or `m:ss`.
fn clock(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}

fn bar_style() -> ProgressStyle {
    ProgressStyle::with_template(
        "{prefix:>14} [{bar:30}] {pos}/{len} epochs {elapsed_precise} eta {eta} {msg}",
    )
    .expect("valid template")
    .progress_chars("=> ")
}

/// The progress of a set of runs (all runs of a report's plan, over however many waves they
/// are trained in): a bar or lines per run, and how many of the plan's runs are finished.
pub struct Board {
    mode: Progress,
    multi: MultiProgress,
    /// The "all runs" bar (hidden unless bars).
    total: ProgressBar,
    finished: AtomicUsize,
    runs: usize,
}

impl Board {
    /// The board of `runs` runs in all, `finished` of them already.
    pub fn new(mode: Progress, runs: usize, finished: usize) -> Board {
        let mode = mode.resolve();
        let multi = if mode == Progress::Bars {
            MultiProgress::new()
        } else {
            MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
        };
        let total = multi.add(ProgressBar::new(runs as u64));
        total.set_style(
            ProgressStyle::with_template(
                "{prefix:>14} [{bar:30}] {pos}/{len} runs {elapsed_precise}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        total.set_prefix("all runs");
        total.set_position(finished as u64);
        Board {
            mode,
            multi,
            total,
            finished: AtomicUsize::new(finished),
            runs,
        }
    }

    pub fn mode(&self) -> Progress {
        self.mode
    }

    /// Runs finished elsewhere (e.g. by another process sharing the runs directory) count too.
    pub fn set_finished(&self, finished: usize) {
        self.finished.store(finished, Ordering::SeqCst);
        self.total.set_position(finished as u64);
    }

    /// The progress of one run of `epochs` epochs.
    pub fn run(&self, label: &str, epochs: usize) -> RunProgress<'_> {
        let kind = match self.mode {
            Progress::Bars => {
                let pb = self.multi.add(ProgressBar::new(epochs as u64));
                pb.set_style(bar_style());
                pb.set_prefix(label.to_string());
                Kind::Bar(pb)
            }
            Progress::Lines => Kind::Lines(Lines::new(label, epochs)),
            Progress::Auto | Progress::None => Kind::Hidden,
        };
        RunProgress {
            kind,
            board: Some(self),
        }
    }

    /// A run ended (finished or failed): counted in the "all runs" bar.
    fn count(&self) -> usize {
        self.total.inc(1);
        self.finished.fetch_add(1, Ordering::SeqCst) + 1
    }

    /// The end of the board: the "all runs" bar keeps its last frame.
    pub fn finish(&self) {
        if self.mode == Progress::Bars {
            self.total.finish();
        }
    }
}

/// The line state of one run.
struct Lines {
    label: String,
    epochs: usize,
    pos: usize,
    test: Option<f64>,
    start: Instant,
    last: Instant,
    every: Duration,
}

impl Lines {
    fn new(label: &str, epochs: usize) -> Lines {
        let now = Instant::now();
        Lines {
            label: label.to_string(),
            epochs,
            pos: 0,
            test: None,
            start: now,
            last: now,
            every: interval(),
        }
    }

    fn test(&self) -> String {
        self.test
            .map_or("no test yet".into(), |t| format!("last test {t:.3}"))
    }
}

enum Kind {
    Bar(ProgressBar),
    Lines(Lines),
    Hidden,
}

/// The progress of one run: [`RunProgress::tick`] once per epoch, [`RunProgress::finish`] at
/// its end.
pub struct RunProgress<'b> {
    kind: Kind,
    board: Option<&'b Board>,
}

impl RunProgress<'static> {
    /// A run of its own (`dlg-analyze train`), without a board.
    pub fn single(mode: Progress, label: &str, epochs: usize) -> RunProgress<'static> {
        let kind = match mode.resolve() {
            Progress::Bars => {
                let pb = ProgressBar::new(epochs as u64);
                pb.set_style(bar_style());
                pb.set_prefix(label.to_string());
                Kind::Bar(pb)
            }
            Progress::Lines => Kind::Lines(Lines::new(label, epochs)),
            Progress::Auto | Progress::None => Kind::Hidden,
        };
        RunProgress { kind, board: None }
    }
}

impl RunProgress<'_> {
    /// One finished epoch, with its greedy test success if it had a test.
    pub fn tick(&mut self, test: Option<f64>) {
        match &mut self.kind {
            Kind::Bar(pb) => {
                pb.inc(1);
                if let Some(t) = test {
                    pb.set_message(format!("test {t:.3}"));
                }
            }
            Kind::Lines(l) => {
                l.pos += 1;
                l.test = test.or(l.test);
                let now = Instant::now();
                if now.duration_since(l.last) >= l.every && l.pos < l.epochs {
                    l.last = now;
                    let elapsed = now.duration_since(l.start);
                    let eta = elapsed.mul_f64((l.epochs - l.pos) as f64 / l.pos as f64);
                    eprintln!(
                        "{}: epoch {}/{}, {}, {} elapsed, eta {}",
                        l.label,
                        l.pos,
                        l.epochs,
                        l.test(),
                        clock(elapsed),
                        clock(eta)
                    );
                }
            }
            Kind::Hidden => {}
        }
    }

    /// The run ended (`ok`: it finished; else it failed, which its error says).
    pub fn finish(self, ok: bool) {
        let counted = self.board.map(|b| (b.count(), b.runs));
        match self.kind {
            Kind::Bar(pb) => {
                pb.finish_and_clear();
                if let Some(b) = self.board {
                    b.multi.remove(&pb);
                }
            }
            Kind::Lines(l) if ok => {
                let of = counted.map_or(String::new(), |(k, n)| {
                    format!(" ({k} of {n} runs finished)")
                });
                eprintln!(
                    "{}: finished, {} epochs in {}, {}{of}",
                    l.label,
                    l.pos,
                    clock(l.start.elapsed()),
                    l.test()
                );
            }
            Kind::Lines(_) | Kind::Hidden => {}
        }
    }
}
