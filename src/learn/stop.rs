//! The training loop every run shares (flat `run::train` and hierarchical
//! `learn::hierarchy::train`): an epoch, a greedy test every `test_every` epochs, and the
//! early-stop rule: once the mean of the last `window` tests reaches `level`, the run ends
//! `patience` epochs later (or at its budget).

use std::collections::VecDeque;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::Result;

/// What the shared loop needs of a trainer.
pub trait Learner {
    /// One epoch's statistics.
    type Stats;
    /// One greedy test's result.
    type Test;
    /// Updates done so far.
    fn epochs_done(&self) -> usize;
    fn train_one_epoch(&mut self) -> Result<Self::Stats>;
    /// A greedy test (and whatever the trainer does after one, e.g. its schedule).
    fn greedy_test(&mut self) -> Result<Self::Test>;
    /// The test's success, for the stop rule.
    fn success(test: &Self::Test) -> f64;
    /// What of this epoch became non-finite ("the TD loss", "the message gradients", "the
    /// parameters"), if anything: the run has diverged.
    fn non_finite(&self, stats: &Self::Stats) -> Result<Option<&'static str>>;
    /// The setting that most likely made a run diverge, with its value
    /// ("train.learning_rate = 1e30").
    fn divergence_setting(&self) -> String;
}

/// Why and where a run diverged: recorded in its run directory (`run.json`, the record) as
/// the run's outcome. A diverged run is a finished run: never trained again, never averaged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    /// The epoch whose update made the numbers non-finite (its row is not recorded).
    pub epoch: usize,
    /// What became non-finite.
    pub what: String,
    /// The likely cause, with its value.
    pub setting: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "diverged at epoch {}: {} became non-finite (NaN or infinite); likely cause: {} (too high)",
            self.epoch, self.what, self.setting
        )
    }
}

/// Where a run's wall time went, in seconds on its own thread (`run.json`'s `seconds`; the
/// timing table of `benches/NOTES.md` sets the epochs against the rest).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSeconds {
    /// Training epochs: rollouts of the online and target networks, backward, optimiser step.
    pub epochs: f64,
    /// The greedy tests every `test_every` epochs.
    pub tests: f64,
    /// Checkpoint probes (message gradients, gradient flow).
    pub probes: f64,
    /// Message evaluations, the final evaluation, the goal table.
    pub evaluations: f64,
    /// Writing the run directory (all its files but `run.json`).
    pub writing: f64,
    /// Everything else: setup, per-epoch records, progress.
    pub other: f64,
}

impl RunSeconds {
    pub fn total(&self) -> f64 {
        self.epochs + self.tests + self.probes + self.evaluations + self.writing + self.other
    }

    /// The loop's epochs and tests with the run's probes and evaluations; `other` is what is
    /// left of the run's `wall` time.
    pub fn finish(self, probes: f64, evaluations: f64, wall: f64) -> Self {
        let mut s = Self {
            probes,
            evaluations,
            ..self
        };
        s.other = wall - s.total();
        s
    }

    /// "N s summed over runs, X % of it in training epochs, ...": the page header's account.
    pub fn account(&self) -> String {
        let t = self.total().max(1e-9);
        let pct = |x: f64| 100.0 * x / t;
        format!(
            "{:.0} s summed over runs: {:.0} % in training epochs, {:.0} % in greedy tests, {:.0} % in probes and evaluations, {:.0} % writing run directories and the rest",
            self.total(),
            pct(self.epochs),
            pct(self.tests),
            pct(self.probes + self.evaluations),
            pct(self.writing + self.other),
        )
    }
}

impl std::ops::Add for RunSeconds {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            epochs: self.epochs + o.epochs,
            tests: self.tests + o.tests,
            probes: self.probes + o.probes,
            evaluations: self.evaluations + o.evaluations,
            writing: self.writing + o.writing,
            other: self.other + o.other,
        }
    }
}

impl std::iter::Sum for RunSeconds {
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::default(), |a, b| a + b)
    }
}

/// Time spent in `f`, added to `*acc`.
pub fn timed<T>(acc: &mut f64, f: impl FnOnce() -> T) -> T {
    let s = Instant::now();
    let out = f();
    *acc += s.elapsed().as_secs_f64();
    out
}

/// Train until the budget or the stop rule ends the run, or until it diverges (returned: the
/// diverged epoch is not handed on, so no non-finite number is recorded); `after_epoch` gets
/// every epoch's statistics and test (checkpoints, records, progress bars). Adds the epochs'
/// and the tests' time to `seconds`.
pub fn train_loop<L: Learner>(
    t: &mut L,
    test_every: usize,
    mut stop: StopRule,
    seconds: &mut RunSeconds,
    mut after_epoch: impl FnMut(&mut L, L::Stats, Option<L::Test>) -> Result<()>,
) -> Result<Option<Divergence>> {
    while t.epochs_done() < stop.last_epoch() {
        let stats = timed(&mut seconds.epochs, || t.train_one_epoch())?;
        if let Some(what) = t.non_finite(&stats)? {
            return Ok(Some(Divergence {
                epoch: t.epochs_done(),
                what: what.to_string(),
                setting: t.divergence_setting(),
            }));
        }
        let test = if t.epochs_done().is_multiple_of(test_every) {
            Some(timed(&mut seconds.tests, || t.greedy_test())?)
        } else {
            None
        };
        if let Some(x) = &test {
            stop.after_test(t.epochs_done(), L::success(x));
        }
        after_epoch(t, stats, test)?;
    }
    Ok(None)
}

/// The stop rule's state over one run.
#[derive(Debug, Clone)]
pub struct StopRule {
    level: Option<f64>,
    window: usize,
    patience: usize,
    budget: usize,
    recent: VecDeque<f64>,
    stop_after: Option<usize>,
}

impl StopRule {
    /// `level` None: never stop before `budget`. `window` >= 1 tests are averaged.
    pub fn new(level: Option<f64>, window: usize, patience: usize, budget: usize) -> Self {
        Self {
            level,
            window: window.max(1),
            patience,
            budget,
            recent: VecDeque::new(),
            stop_after: None,
        }
    }

    /// Record the test at `epoch`; returns true when this test started the countdown.
    pub fn after_test(&mut self, epoch: usize, success: f64) -> bool {
        let Some(level) = self.level else {
            return false;
        };
        self.recent.push_back(success);
        if self.recent.len() > self.window {
            self.recent.pop_front();
        }
        let mean = self.recent.iter().sum::<f64>() / self.recent.len() as f64;
        if self.recent.len() == self.window && mean >= level && self.stop_after.is_none() {
            self.stop_after = Some(self.budget.min(epoch + self.patience));
            return true;
        }
        false
    }

    /// The epoch after which the run ends: its budget, or earlier once the level was held.
    pub fn last_epoch(&self) -> usize {
        self.stop_after.unwrap_or(self.budget)
    }
}
