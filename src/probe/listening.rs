//! Whether the receivers act on the messages ("positive listening", Lowe et al., "On the
//! Pitfalls of Measuring Emergent Communication", AAMAS 2019), beside whether the messages
//! carry lever information ("positive signalling", the permutation test of
//! [`super::messages`]): the final evaluation's trials are played again with the delivered
//! messages intervened on (`learn::rollout::Intervention`), and a seed is graded from both.

use serde::{Deserialize, Serialize};
use statrs::function::gamma::ln_gamma;

use crate::report::{wilson_interval, Interval};

/// The level at which the permutation test must find lever information in the step-1 messages
/// for a run to count as having learned a protocol.
pub const PROTOCOL_MI_ALPHA: f64 = 0.01;

/// The level of the one-sided sign test by which shuffled messages must lower success for a
/// seed to count as listening.
pub const LISTENING_ALPHA: f64 = 0.01;

/// The lower end of the 95 % Wilson interval of success a "full" protocol reaches.
pub const FULL_SUCCESS: f64 = 0.95;

/// The trials of one evaluation as played: per trial whether it was won and every agent's
/// action at every step it was alive (agent-major per step).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrialPlay {
    pub won: bool,
    pub actions: Vec<usize>,
}

/// The same trials played with one intervention, compared trial by trial with the real play.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InterventionOutcome {
    pub success: f64,
    pub wins: u64,
    pub success_interval: Option<Interval>,
    /// The share of trials in which some agent acted differently at some step.
    pub action_change_share: f64,
    /// Trials won with the real messages and lost under the intervention, and the reverse.
    pub lost: u64,
    pub gained: u64,
    /// Exact one-sided sign (McNemar) test of "the intervention does not lower success":
    /// P(X >= lost) for X ~ Binomial(lost + gained, 1/2). 1 without discordant trials.
    pub p_drop: f64,
}

impl InterventionOutcome {
    /// Compare `played` (under the intervention) with `real`, trial by trial.
    pub fn compare(real: &[TrialPlay], played: &[TrialPlay]) -> Self {
        assert_eq!(real.len(), played.len(), "the same trials are played again");
        let n = real.len() as u64;
        let wins = played.iter().filter(|p| p.won).count() as u64;
        let pairs = || real.iter().zip(played);
        let lost = pairs().filter(|(r, p)| r.won && !p.won).count() as u64;
        let gained = pairs().filter(|(r, p)| !r.won && p.won).count() as u64;
        let changed = pairs().filter(|(r, p)| r.actions != p.actions).count();
        Self {
            success: wins as f64 / n.max(1) as f64,
            wins,
            success_interval: wilson_interval(wins, n),
            action_change_share: changed as f64 / n.max(1) as f64,
            lost,
            gained,
            p_drop: sign_test_p(lost, gained),
        }
    }
}

/// The listening measures of one final evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Listening {
    pub trials: usize,
    /// Messages delivered to the wrong trial (same marginal).
    pub shuffled: InterventionOutcome,
    /// One constant message: the pattern sent most often at step 1 in the real play.
    pub constant: InterventionOutcome,
    pub constant_symbol: u32,
    /// Every bit of every message flipped.
    pub flipped: InterventionOutcome,
}

impl Listening {
    /// The receivers listen when shuffling the messages lowers success on the same trials
    /// (one-sided sign test at [`LISTENING_ALPHA`]). Only the message content differs between
    /// the two plays (greedy policies, the same levers), so the drop is caused by the content.
    /// A receiver that ignores messages acts the same in both plays: no discordant trial, p = 1.
    pub fn listening(&self) -> bool {
        let s = &self.shuffled;
        s.lost > s.gained && s.p_drop < LISTENING_ALPHA
    }
}

/// P(X >= k) for X ~ Binomial(k + m, 1/2): the one-sided p-value of the exact sign test.
pub fn sign_test_p(k: u64, m: u64) -> f64 {
    let n = k + m;
    if n == 0 {
        return 1.0;
    }
    let ln_choose = |j: u64| {
        ln_gamma(n as f64 + 1.0) - ln_gamma(j as f64 + 1.0) - ln_gamma((n - j) as f64 + 1.0)
    };
    let ln_half = -(n as f64) * std::f64::consts::LN_2;
    (k..=n)
        .map(|j| (ln_choose(j) + ln_half).exp())
        .sum::<f64>()
        .min(1.0)
}

/// The grade of a seed from its final evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Grade {
    /// Success's Wilson lower bound at least [`FULL_SUCCESS`], and listening.
    Full,
    /// Above the no-communication floor, informative messages, listening, but not full.
    Partial,
    /// Anything else.
    None,
}

impl Grade {
    pub const ALL: [Grade; 3] = [Grade::Full, Grade::Partial, Grade::None];

    /// `success_lo`: the lower end of the success interval; `informative`: the permutation
    /// test of lever information passed; `listening`: [`Listening::listening`] (false without
    /// the measures).
    pub fn of(success_lo: f64, floor: f64, informative: bool, listening: bool) -> Self {
        if !listening {
            Grade::None
        } else if success_lo >= FULL_SUCCESS {
            Grade::Full
        } else if success_lo > floor && informative {
            Grade::Partial
        } else {
            Grade::None
        }
    }

    /// The grade of a final evaluation from its parts: the Wilson and the batch-means lower
    /// bounds of success (the lower counts), the permutation p-value of lever information,
    /// and the listening measures (None: none recorded, no listening).
    pub fn of_evaluation(
        wilson_lo: f64,
        batch_lo: Option<f64>,
        no_comm_floor: f64,
        mi_p_value: Option<f64>,
        listening: Option<&Listening>,
    ) -> Self {
        let lo = batch_lo.map_or(wilson_lo, |b| b.min(wilson_lo));
        let informative = mi_p_value.is_some_and(|p| p < PROTOCOL_MI_ALPHA);
        Self::of(
            lo,
            no_comm_floor,
            informative,
            listening.is_some_and(Listening::listening),
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            Grade::Full => "full",
            Grade::Partial => "partial",
            Grade::None => "none",
        }
    }
}
