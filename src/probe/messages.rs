//! What the messages say about the sender's lever (paper sections 5.2 and 5.3), from greedy
//! test trials with frozen weights (played by `learn::evaluate` and `learn::hierarchy`): per
//! sender, the counts of (lever, discretised step-1 message) and their plug-in mutual
//! information; and how the agents pull, to recognise the naive "pull on arrival" solution
//! from data.

use std::collections::BTreeMap;

use serde::Serialize;

use super::listening::{Grade, Listening};
use crate::rng::Rng;

/// The random stream of a seed used for message evaluations (training uses 0-3, see
/// `learn::dial`), so evaluating does not change the training trajectory.
pub const STREAM_MESSAGES: u64 = 4;

/// The random stream of the final evaluation of a run (its trials and its permutation test),
/// apart from the periodic evaluations so that switching those on or off changes nothing here
/// (5 is the hierarchical trainer's goal table).
pub const STREAM_FINAL: u64 = 6;

/// A step-1 message as a symbol: bit k set = message bit k on (above the test threshold 0).
pub fn message_symbol(bits: &[f32]) -> u32 {
    bits.iter()
        .enumerate()
        .fold(0u32, |acc, (k, &v)| acc | (u32::from(v > 0.0) << k))
}

/// A final or periodic evaluation from per-sender (lever, symbol) counts and the win count;
/// the permutation test runs when `permutations > 0`.
pub fn message_eval_of_counts(
    epoch: usize,
    trials: usize,
    wins: usize,
    counts: Vec<BTreeMap<(u32, u32), u64>>,
    permutations: usize,
    rng: &mut Rng,
) -> MessageEval {
    MessageEval {
        epoch,
        trials,
        success: wins as f64 / trials.max(1) as f64,
        wins: wins as u64,
        mi_bits: counts.iter().map(mutual_information_bits).collect(),
        mi_mm_bits: counts.iter().map(mutual_information_mm_bits).collect(),
        mi_p_value: mi_permutation_p_value(&counts, permutations, rng),
        mi_bias_bits: counts.iter().map(mi_bias_bits).collect(),
        counts,
        success_equal: None,
        success_unequal: None,
        early_pull_rate: None,
        listening: None,
        batch_size: 0,
        batch_wins: Vec::new(),
    }
}

pub use super::listening::PROTOCOL_MI_ALPHA;

/// Shuffles of the permutation test: p-values resolve to 1 / 1000, fine enough for the 1 %
/// level at which a protocol is judged.
pub const PERMUTATIONS: usize = 999;

/// One evaluation of the step-1 messages.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct MessageEval {
    pub epoch: usize,
    pub trials: usize,
    /// Greedy test success over the evaluation's trials.
    pub success: f64,
    /// Per sender agent: trials by (sender's lever, discretised message sent at step 1). The
    /// message symbol is the bit pattern of the discretised message (bit k set = bit k on;
    /// RIAL's one-hot symbol s is the pattern 1 << s).
    #[serde(with = "counts_as_triples")]
    pub counts: Vec<BTreeMap<(u32, u32), u64>>,
    /// Trials won (`success * trials`), for intervals.
    pub wins: u64,
    /// Plug-in mutual information (bits) between lever and message, per sender.
    pub mi_bits: Vec<f64>,
    /// Miller-Madow corrected mutual information (bits), per sender: the plug-in value with
    /// each entropy's (K - 1) / 2N correction over the observed support sizes.
    pub mi_mm_bits: Vec<f64>,
    /// Permutation test of "the messages say nothing about the levers": the share of
    /// [`PERMUTATIONS`] lever shuffles (per sender, independently) whose summed plug-in MI over
    /// senders reaches the observed one, (1 + hits) / (1 + shuffles). None when not tested.
    pub mi_p_value: Option<f64>,
    /// Approximate upward bias of the plug-in estimate for independent variables (Miller-Madow:
    /// (K_lever - 1)(K_message - 1) / (2 N ln 2), observed support sizes), per sender.
    pub mi_bias_bits: Vec<f64>,
    /// Success over trials whose two levers are equal / differ.
    pub success_equal: Option<f64>,
    pub success_unequal: Option<f64>,
    /// Over trials whose levers differ: the fraction in which the agent with the nearer lever
    /// pulled at step L + 1, the first step at which it can stand on its lever ("pull on
    /// arrival"). 1 for the naive solution, 0 for the expert.
    pub early_pull_rate: Option<f64>,
    /// The final evaluation's trials played again with the messages intervened on (None for
    /// periodic evaluations, and in run directories of earlier versions).
    #[serde(default)]
    pub listening: Option<Listening>,
    /// Trials won in each test batch of the evaluation, in order, and the batch size. Batch
    /// normalisation couples a batch's trials, so the trials are not independent draws: the
    /// spread of the batch means shows by how much ([`MessageEval::design_effect`]).
    #[serde(default)]
    pub batch_size: usize,
    #[serde(default)]
    pub batch_wins: Vec<u32>,
}

/// JSON maps need string keys: the (lever, message) counts are written as
/// `[lever, message, trials]` triples, per sender.
mod counts_as_triples {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    type Counts = Vec<BTreeMap<(u32, u32), u64>>;

    pub fn serialize<S: Serializer>(c: &Counts, s: S) -> Result<S::Ok, S::Error> {
        let triples: Vec<Vec<(u32, u32, u64)>> = c
            .iter()
            .map(|m| m.iter().map(|(&(l, x), &n)| (l, x, n)).collect())
            .collect();
        triples.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Counts, D::Error> {
        let triples = Vec::<Vec<(u32, u32, u64)>>::deserialize(d)?;
        Ok(triples
            .into_iter()
            .map(|v| v.into_iter().map(|(l, x, n)| ((l, x), n)).collect())
            .collect())
    }
}

impl MessageEval {
    /// The mean of the per-sender mutual informations.
    pub fn mi_mean(&self) -> f64 {
        self.mi_bits.iter().sum::<f64>() / self.mi_bits.len().max(1) as f64
    }

    /// The mean of the per-sender Miller-Madow corrected mutual informations.
    pub fn mi_mm_mean(&self) -> f64 {
        self.mi_mm_bits.iter().sum::<f64>() / self.mi_mm_bits.len().max(1) as f64
    }

    /// The rule every report applies to a final evaluation: a protocol was learned when the
    /// lower end of the 95 % Wilson interval of success lies above `no_comm_floor` (the best
    /// success without message content) and the messages are informative at
    /// [`PROTOCOL_MI_ALPHA`].
    pub fn shows_protocol(&self, no_comm_floor: f64) -> bool {
        self.success_interval()
            .is_some_and(|ci| ci.lo > no_comm_floor)
            && self.mi_p_value.is_some_and(|p| p < PROTOCOL_MI_ALPHA)
    }

    /// Whether the receivers act on the messages (false without the listening measures).
    pub fn listening(&self) -> bool {
        self.listening.as_ref().is_some_and(Listening::listening)
    }

    /// The seed's grade against `no_comm_floor` (the best success without message content).
    pub fn grade(&self, no_comm_floor: f64) -> Grade {
        Grade::of_evaluation(
            self.success_interval().map_or(0.0, |ci| ci.lo),
            self.batch_interval().map(|ci| ci.lo),
            no_comm_floor,
            self.mi_p_value,
            self.listening.as_ref(),
        )
    }

    /// The 95 % t interval of the success rate over the evaluation's batch means (None with
    /// fewer than two batches).
    pub fn batch_interval(&self) -> Option<crate::report::Interval> {
        let b = self.batch_size as f64;
        let means: Vec<f64> = self.batch_wins.iter().map(|&w| f64::from(w) / b).collect();
        let n = means.len();
        if n < 2 || self.batch_size == 0 {
            return None;
        }
        let m = crate::report::mean(&means);
        let half =
            crate::report::t_quantile_975(n - 1) * crate::report::std(&means) / (n as f64).sqrt();
        Some(crate::report::Interval {
            lo: (m - half).max(0.0),
            hi: (m + half).min(1.0),
        })
    }

    /// The variance of the batch means over the variance they would have if the trials were
    /// independent, p (1 - p) / batch (1: independent trials; None without batches or
    /// without spread in p).
    pub fn design_effect(&self) -> Option<f64> {
        let b = self.batch_size as f64;
        let means: Vec<f64> = self.batch_wins.iter().map(|&w| f64::from(w) / b).collect();
        let p = crate::report::mean(&means);
        let binomial = p * (1.0 - p) / b;
        (means.len() >= 2 && binomial > 0.0).then(|| crate::report::std(&means).powi(2) / binomial)
    }

    /// The lower end of success that the grades use: the lower of the Wilson bound and the
    /// bound over batch means, so that batch normalisation's coupling of trials cannot make a
    /// seed look surer than it is.
    pub fn success_lo(&self) -> f64 {
        let wilson = self.success_interval().map_or(0.0, |ci| ci.lo);
        self.batch_interval().map_or(wilson, |ci| ci.lo.min(wilson))
    }

    /// The 95 % Wilson interval of the success rate.
    pub fn success_interval(&self) -> Option<crate::report::Interval> {
        crate::report::wilson_interval(self.wins, self.trials as u64)
    }
}

/// Miller-Madow corrected I(X; Y) in bits: the plug-in estimate plus the entropies' bias
/// corrections, (K_x - 1 + K_y - 1 - (K_xy - 1)) / (2 N ln 2) with observed support sizes.
pub fn mutual_information_mm_bits(counts: &BTreeMap<(u32, u32), u64>) -> f64 {
    let n: u64 = counts.values().sum();
    if n == 0 {
        return 0.0;
    }
    type Key = (u32, u32);
    let support = |f: fn(&Key) -> Key| {
        counts
            .iter()
            .filter(|(_, &k)| k > 0)
            .map(|(xy, _)| f(xy))
            .collect::<std::collections::BTreeSet<_>>()
            .len() as f64
    };
    let kx = support(|&(x, _)| (x, 0));
    let ky = support(|&(_, y)| (0, y));
    let kxy = support(|&xy| xy);
    let correction =
        ((kx - 1.0) + (ky - 1.0) - (kxy - 1.0)) / (2.0 * n as f64 * std::f64::consts::LN_2);
    mutual_information_bits(counts) + correction
}

/// Plug-in MI in bits of paired dense codes (`x < kx`, `y < ky`), for the permutation test.
fn dense_mi_bits(x: &[usize], y: &[usize], kx: usize, ky: usize, joint: &mut [u64]) -> f64 {
    joint.iter_mut().for_each(|c| *c = 0);
    for (&a, &b) in x.iter().zip(y) {
        joint[a * ky + b] += 1;
    }
    let n = x.len() as f64;
    let mut px = vec![0.0; kx];
    let mut py = vec![0.0; ky];
    for a in 0..kx {
        for b in 0..ky {
            let p = joint[a * ky + b] as f64 / n;
            px[a] += p;
            py[b] += p;
        }
    }
    let mut mi = 0.0;
    for a in 0..kx {
        for b in 0..ky {
            let k = joint[a * ky + b];
            if k > 0 {
                let p = k as f64 / n;
                mi += p * (p / (px[a] * py[b])).log2();
            }
        }
    }
    mi.max(0.0)
}

/// The permutation p-value of [`MessageEval::mi_p_value`] for per-sender (lever, message)
/// counts: shuffling a sender's levers against its messages keeps both marginals and destroys
/// any dependence, so the summed MI of the shuffles is its null distribution.
pub fn mi_permutation_p_value(
    counts: &[BTreeMap<(u32, u32), u64>],
    permutations: usize,
    rng: &mut Rng,
) -> Option<f64> {
    use rand::seq::SliceRandom;
    struct Coded {
        x: Vec<usize>,
        y: Vec<usize>,
        kx: usize,
        ky: usize,
    }
    let coded: Vec<Coded> = counts
        .iter()
        .map(|t| {
            let xs: Vec<u32> = t
                .keys()
                .map(|k| k.0)
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .collect();
            let ys: Vec<u32> = t
                .keys()
                .map(|k| k.1)
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .collect();
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for (&(a, b), &k) in t {
                let (i, j) = (
                    xs.binary_search(&a).expect("lever listed"),
                    ys.binary_search(&b).expect("message listed"),
                );
                for _ in 0..k {
                    x.push(i);
                    y.push(j);
                }
            }
            Coded {
                x,
                y,
                kx: xs.len().max(1),
                ky: ys.len().max(1),
            }
        })
        .collect();
    if permutations == 0 || coded.iter().all(|c| c.x.is_empty()) {
        return None;
    }
    let mut joint = Vec::new();
    let mut total = |cs: &[Coded], xs: &[Vec<usize>]| -> f64 {
        cs.iter()
            .zip(xs)
            .map(|(c, x)| {
                joint.resize(c.kx * c.ky, 0);
                dense_mi_bits(x, &c.y, c.kx, c.ky, &mut joint)
            })
            .sum()
    };
    let mut shuffled: Vec<Vec<usize>> = coded.iter().map(|c| c.x.clone()).collect();
    let observed = total(&coded, &shuffled);
    // Ties within rounding of the observed value count as reaching it (conservative).
    let tol = 1e-12 * observed.abs().max(1.0);
    let mut hits = 0usize;
    for _ in 0..permutations {
        for x in shuffled.iter_mut() {
            x.shuffle(rng);
        }
        if total(&coded, &shuffled) >= observed - tol {
            hits += 1;
        }
    }
    Some((1 + hits) as f64 / (1 + permutations) as f64)
}

/// Plug-in estimate of I(X; Y) in bits from joint counts.
pub fn mutual_information_bits(counts: &BTreeMap<(u32, u32), u64>) -> f64 {
    let n: u64 = counts.values().sum();
    if n == 0 {
        return 0.0;
    }
    let n = n as f64;
    let mut px: BTreeMap<u32, f64> = BTreeMap::new();
    let mut py: BTreeMap<u32, f64> = BTreeMap::new();
    for (&(x, y), &k) in counts {
        *px.entry(x).or_default() += k as f64 / n;
        *py.entry(y).or_default() += k as f64 / n;
    }
    let mut mi = 0.0;
    for (&(x, y), &k) in counts {
        if k == 0 {
            continue;
        }
        let pxy = k as f64 / n;
        mi += pxy * (pxy / (px[&x] * py[&y])).log2();
    }
    mi.max(0.0)
}

/// Miller-Madow bias of the plug-in MI under independence, in bits.
pub fn mi_bias_bits(counts: &BTreeMap<(u32, u32), u64>) -> f64 {
    let n: u64 = counts.values().sum();
    if n == 0 {
        return 0.0;
    }
    let kx = counts
        .iter()
        .filter(|(_, &k)| k > 0)
        .map(|(&(x, _), _)| x)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let ky = counts
        .iter()
        .filter(|(_, &k)| k > 0)
        .map(|(&(_, y), _)| y)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    (kx.saturating_sub(1) * ky.saturating_sub(1)) as f64 / (2.0 * n as f64 * std::f64::consts::LN_2)
}
