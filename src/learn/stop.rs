//! The early-stop rule every training loop shares (flat `run::train` and hierarchical
//! `learn::hierarchy::train`): once the mean of the last `window` greedy tests reaches
//! `level`, the run ends `patience` epochs later (or at its budget).

use std::collections::VecDeque;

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
