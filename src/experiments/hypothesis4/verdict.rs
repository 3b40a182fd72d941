//! The verdict: sentences computed from the measured numbers only, each branch with its
//! opposite tested on synthetic inputs (below).

use super::summary::{MI_ALPHA, RELATIVE_BAR};
use super::*;
use crate::game::floor::Floors;
use crate::report::{sig, Interval};

/// A Welch t-test as written to `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TestResult {
    pub t: f64,
    pub df: f64,
    pub p_two_sided: f64,
}

impl From<TTest> for TestResult {
    fn from(t: TTest) -> Self {
        Self {
            t: t.t,
            df: t.df,
            p_two_sided: t.p_two_sided,
        }
    }
}

/// One seed's final evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedOutcome {
    pub seed: u64,
    /// Trials of the final evaluation.
    pub trials: usize,
    pub success: f64,
    /// 95 % Wilson interval of `success`.
    pub ci: Interval,
    /// Miller-Madow corrected lever-message MI of the step-1 messages (bits).
    pub mi_bits: f64,
    /// Permutation p-value of that MI.
    pub p_value: f64,
}

impl SeedOutcome {
    pub fn above_floor(&self, f: &Floors) -> bool {
        self.ci.lo > f.no_comm
    }

    pub fn informative(&self) -> bool {
        self.p_value < MI_ALPHA
    }

    /// The rule of the report: success above the exact floor *and* informative messages.
    pub fn protocol(&self, f: &Floors) -> bool {
        self.above_floor(f) && self.informative()
    }
}

/// The final evaluations of one series.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesOutcome {
    pub label: String,
    pub cell: String,
    pub floors: Floors,
    pub seeds: Vec<SeedOutcome>,
}

/// The paper-scope statistic of one seed at one checkpoint (step-1 message, agent 2 -> 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScopeAt {
    pub nonzero_frac: f64,
    pub above_1e8: f64,
    pub above_1e6: f64,
    pub above_relative: Option<f64>,
    pub mean_abs_nonzero: Option<f64>,
}

/// Everything the verdict reads: no run data, so that each branch can be fed by a test.
#[derive(Debug, Clone, Default)]
pub struct VerdictInputs {
    /// The paper's Figure 5 non-zero fractions at epochs 0 and 1000.
    pub paper_fig5: (Option<f64>, Option<f64>),
    pub first_epoch: usize,
    pub key_epochs: Vec<usize>,
    /// Per (series, checkpoint): one entry per seed.
    pub scope: BTreeMap<(SeriesId, usize), Vec<ScopeAt>>,
    /// The long-term test series with the DLG's cell, if it was run.
    pub matched_reference: Option<SeriesId>,
    pub dlg_cell: Option<String>,
    pub outcomes: Vec<(SeriesId, SeriesOutcome)>,
}

fn pct(x: f64) -> String {
    format!("{} %", sig(100.0 * x))
}

fn ms(v: &[f64]) -> String {
    fmt_mean_std(mean_std(&v.iter().map(|&x| Some(x)).collect::<Vec<_>>()))
}

fn test_text(t: Option<TTest>) -> String {
    t.map_or(
        "not computable (fewer than two seeds per group or no spread)".into(),
        |t| {
            format!(
                "t = {:.2}, df = {:.1}, p = {}",
                t.t,
                t.df,
                sig(t.p_two_sided)
            )
        },
    )
}

/// The verdict's paragraphs and the tests across seeds they rest on.
pub fn verdict(inp: &VerdictInputs) -> (Vec<String>, BTreeMap<String, TestResult>) {
    let mut v = Vec::new();
    let mut tests = BTreeMap::new();
    let last_key = *inp.key_epochs.iter().max().unwrap_or(&0);
    v.push(format!(
        "The paper reports that in the Dungeon Lever Game the share of non-zero gradients reaching the communication falls to almost zero as the agents learn to walk (Figure 5: {} at epoch 0, {} at epoch 1000), while in the long-term communication test every message keeps receiving gradient, and concludes that DIAL fails on the DLG because its gradients vanish (Hypothesis 4). Below, every statistic is the paper's scope unless said otherwise: the gradient on agent 2's step-1 message as agent 1 receives it, per trial of a checkpoint probe, both bits.",
        inp.paper_fig5.0.map_or("n/a".into(), sig),
        inp.paper_fig5.1.map_or("n/a".into(), sig),
    ));
    if let Some(p) = paper_routing_paragraph(inp, last_key) {
        v.push(p);
    }
    for &e in &inp.key_epochs {
        if let Some(p) = magnitude_paragraph(inp, e, &mut tests) {
            v.push(p);
        }
    }
    v.extend(outcome_paragraphs(inp));
    (v, tests)
}

fn scope(inp: &VerdictInputs, id: SeriesId, e: usize) -> Option<&Vec<ScopeAt>> {
    inp.scope.get(&(id, e)).filter(|s| !s.is_empty())
}

/// Under the reference code's routing the step-1 message is credited only in trials that end
/// with both agents still on tile 1 (docs/reference-code.md section 9.1), so its non-zero share
/// *is* the share of such trials.
fn paper_routing_paragraph(inp: &VerdictInputs, last_key: usize) -> Option<String> {
    let first = scope(inp, SeriesId::DlgPaper, inp.first_epoch)?;
    let last = scope(inp, SeriesId::DlgPaper, last_key)?;
    let a: Vec<f64> = first.iter().map(|s| s.nonzero_frac).collect();
    let b: Vec<f64> = last.iter().map(|s| s.nonzero_frac).collect();
    let vanished = b.iter().filter(|&&x| x < 0.05).count();
    let start_low = mean(&a) < 0.05;
    let outcome = if vanished == b.len() && !start_low {
        "it falls below 0.05 in every seed: the collapse of Figure 5 is reproduced".to_string()
    } else if vanished == b.len() {
        format!(
            "it is below 0.05 in every seed at the end, and at epoch {} only {} of the probe trials already ended with both agents on tile 1, against the paper's start near {}: its end state is reproduced, its start is not",
            inp.first_epoch,
            pct(mean(&a)),
            inp.paper_fig5.0.map_or("n/a".into(), sig)
        )
    } else {
        format!(
            "it is below 0.05 in {vanished} of {} seeds; in the others {} of the probe trials still ended with both agents on tile 1, so the collapse of Figure 5 is reproduced only in part",
            b.len(),
            b.iter()
                .filter(|&&x| x >= 0.05)
                .map(|&x| pct(x))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Some(format!(
        "With the paper's routing (a message's gradient is routed back only if the channel is still open in the trial's final state, docs/reference-code.md section 9.1), the share of trials whose step-1 message receives any gradient is {} at epoch {} and {} at epoch {last_key}: {outcome}. That share is the share of trials ending with both agents on tile 1, a property of the routing, not of the gradient's size.",
        ms(&a),
        inp.first_epoch,
        ms(&b),
    ))
}

/// Vanishing judged by magnitude, on the same cell in both games.
fn magnitude_paragraph(
    inp: &VerdictInputs,
    e: usize,
    tests: &mut BTreeMap<String, TestResult>,
) -> Option<String> {
    let reference = inp.matched_reference?;
    let d = scope(inp, SeriesId::DlgCorrect, e)?;
    let w = scope(inp, reference, e)?;
    let col = |s: &[ScopeAt], f: fn(&ScopeAt) -> Option<f64>| -> Vec<f64> {
        s.iter().filter_map(f).collect()
    };
    let (d_rel, w_rel) = (col(d, |s| s.above_relative), col(w, |s| s.above_relative));
    let logs = |s: &[ScopeAt]| -> Vec<f64> {
        s.iter()
            .filter_map(|x| x.mean_abs_nonzero)
            .filter(|&m| m > 0.0)
            .map(f64::log10)
            .collect()
    };
    let (d_log, w_log) = (logs(d), logs(w));
    let t_share = welch_t_test(&d_rel, &w_rel);
    let t_mag = welch_t_test(&d_log, &w_log);
    let key = reference.key();
    if let Some(t) = t_share {
        tests.insert(
            format!("paper_above_1pct_longterm_median@{e}: dlg-correct vs {key}"),
            t.into(),
        );
    }
    if let Some(t) = t_mag {
        tests.insert(
            format!("log10 paper_mean_abs_nonzero@{e}: dlg-correct vs {key}"),
            t.into(),
        );
    }
    let ratio =
        (!d_log.is_empty() && !w_log.is_empty()).then(|| 10f64.powf(mean(&d_log) - mean(&w_log)));
    let significant = t_share.is_some_and(|t| t.p_two_sided < 0.05);
    let (dm, wm) = (mean(&d_rel), mean(&w_rel));
    let judgement = if significant && dm < wm && dm < 0.5 {
        "most of the DLG's message gradients are negligible next to the long-term test's: in magnitude they vanish"
    } else if significant && dm < wm {
        "fewer of the DLG's message gradients reach the long-term test's scale, but most do: they shrink without vanishing"
    } else if significant {
        "more of the DLG's message gradients reach that scale than the long-term test's own: they do not vanish"
    } else {
        "the shares do not differ significantly at the 5 % level: these data show no vanishing"
    };
    let cell = inp.dlg_cell.clone().unwrap_or_default();
    Some(format!(
        "Magnitude at epoch {e}, correct routing, both games with the {cell} cell: of the DLG's message gradients {} exceed 1e-8, {} exceed 1e-6 and {} exceed {} of the long-term test's median magnitude (long-term test: {}, {} and {}); Welch t-test of the last share across seeds: {}. The geometric mean of the non-zero magnitudes is {} times the long-term test's (t-test on log10: {}). So {judgement}. The paper's own measure, the exactly non-zero share, is {} against {}; it counts a gradient of 1e-30 as non-zero, so it cannot show vanishing.",
        ms(&col(d, |s| Some(s.above_1e8))),
        ms(&col(d, |s| Some(s.above_1e6))),
        ms(&d_rel),
        pct(RELATIVE_BAR),
        ms(&col(w, |s| Some(s.above_1e8))),
        ms(&col(w, |s| Some(s.above_1e6))),
        ms(&w_rel),
        test_text(t_share),
        ratio.map_or("n/a".into(), sig),
        test_text(t_mag),
        ms(&col(d, |s| Some(s.nonzero_frac))),
        ms(&col(w, |s| Some(s.nonzero_frac))),
    ))
}

/// What was learned, per series, against the exact floors; then what it means for the claim.
fn outcome_paragraphs(inp: &VerdictInputs) -> Vec<String> {
    let mut v = Vec::new();
    let count = |o: &SeriesOutcome| o.seeds.iter().filter(|s| s.protocol(&o.floors)).count();
    let mut lines = Vec::new();
    for (_, o) in &inp.outcomes {
        let n = o.seeds.len();
        let k = count(o);
        let ci = crate::report::clopper_pearson(k as u64, n as u64, 0.05);
        let only_floor = o
            .seeds
            .iter()
            .filter(|s| s.above_floor(&o.floors) && !s.informative())
            .count();
        let only_info = o
            .seeds
            .iter()
            .filter(|s| !s.above_floor(&o.floors) && s.informative())
            .count();
        lines.push(format!(
            "{} ({}): final success {} over seeds; {k} of {n} seeds learned a protocol (95 % Clopper-Pearson interval of the share {}){}{}",
            o.label,
            o.cell,
            ms(&o.seeds.iter().map(|s| s.success).collect::<Vec<_>>()),
            ci.map_or("n/a".into(), |c| format!("{}-{}", sig(c.lo), sig(c.hi))),
            if only_floor > 0 {
                format!(
                    "; {} the floor without informative step-1 messages",
                    crate::report::count(only_floor, "beats", "beat")
                )
            } else {
                String::new()
            },
            if only_info > 0 {
                format!(
                    "; {}",
                    crate::report::count(
                        only_info,
                        "has informative messages but does not beat the floor",
                        "have informative messages but do not beat the floor"
                    )
                )
            } else {
                String::new()
            },
        ));
    }
    if let Some((_, o)) = inp.outcomes.first() {
        v.push(format!(
            "Final evaluation of every run: {} greedy test trials from a random stream of their own. A seed learned a protocol only if the lower end of its 95 % Wilson interval of success lies above the exact best success without message content (the no-communication floor, computed by enumerating all such policies: DLG {}, long-term test {}; pull on arrival {}, oracle {}) and its step-1 messages carry lever information at the 1 % level (permutation test of the Miller-Madow corrected mutual information). {}.",
            inp.outcomes
                .iter()
                .flat_map(|(_, o)| o.seeds.iter().map(|s| s.trials))
                .min()
                .map_or("no".into(), |t| format!("at least {t}")),
            floor_of(inp, &[SeriesId::DlgCorrect, SeriesId::DlgPaper]).map_or("n/a".into(), sig),
            floor_of(inp, &[SeriesId::Waiting, SeriesId::WaitingMatched]).map_or("n/a".into(), sig),
            sig(o.floors.naive),
            sig(o.floors.oracle),
            lines.join(". ")
        ));
    }
    let find = |id: SeriesId| inp.outcomes.iter().find(|(s, _)| *s == id).map(|(_, o)| o);
    let waiting_ok = [SeriesId::WaitingMatched, SeriesId::Waiting]
        .into_iter()
        .filter_map(find)
        .map(count)
        .max();
    if let Some(d) = find(SeriesId::DlgCorrect) {
        let (k, n) = (count(d), d.seeds.len());
        let claim = if k == 0 {
            format!(
                "No correct-routing DLG seed learned a protocol within these epochs (0 of {n}), so this report does not refute the paper's claim that flat DIAL cannot learn the DLG."
            )
        } else {
            let paper = find(SeriesId::DlgPaper).map_or(String::new(), |p| {
                format!(
                    ", against {} of {} with the paper's routing",
                    count(p),
                    p.seeds.len()
                )
            });
            format!(
                "{k} of {n} correct-routing DLG seeds learned a protocol{paper}: flat DIAL can learn the DLG, against the paper's claim{}.",
                if k < n { ", though not in every seed" } else { "" }
            )
        };
        let control = match waiting_ok {
            Some(0) => " The control failed: no long-term test seed learned a protocol either, so these runs cannot tell the DLG's difficulty from a failure of the learner.".to_string(),
            Some(kw) => format!(
                " The control works: {} learned a protocol.",
                crate::report::count(kw, "long-term test seed", "long-term test seeds")
            ),
            None => String::new(),
        };
        v.push(format!("{claim}{control}"));
    }
    v
}

fn floor_of(inp: &VerdictInputs, ids: &[SeriesId]) -> Option<f64> {
    inp.outcomes
        .iter()
        .find(|(s, _)| ids.contains(s))
        .map(|(_, o)| o.floors.no_comm)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FLOORS: Floors = Floors {
        naive: 0.375,
        no_comm: 0.5,
        oracle: 1.0,
    };

    fn seed(success: f64, half: f64, p: f64) -> SeedOutcome {
        SeedOutcome {
            seed: 1,
            trials: 3008,
            success,
            ci: Interval {
                lo: success - half,
                hi: success + half,
            },
            mi_bits: 0.5,
            p_value: p,
        }
    }

    fn series(seeds: Vec<SeedOutcome>) -> SeriesOutcome {
        SeriesOutcome {
            label: "s".into(),
            cell: "GRU".into(),
            floors: FLOORS,
            seeds,
        }
    }

    fn at(nonzero: f64, rel: f64, mag: f64) -> ScopeAt {
        ScopeAt {
            nonzero_frac: nonzero,
            above_1e8: rel,
            above_1e6: rel,
            above_relative: Some(rel),
            mean_abs_nonzero: Some(mag),
        }
    }

    fn text(inp: &VerdictInputs) -> String {
        verdict(inp).0.join("\n")
    }

    #[test]
    fn a_seed_needs_both_the_floor_and_information() {
        assert!(seed(0.9, 0.02, 0.001).protocol(&FLOORS));
        assert!(!seed(0.9, 0.02, 0.5).protocol(&FLOORS), "uninformative");
        assert!(
            !seed(0.51, 0.02, 0.001).protocol(&FLOORS),
            "interval reaches the floor"
        );
    }

    fn outcomes(dlg: Vec<SeedOutcome>, waiting: Vec<SeedOutcome>) -> VerdictInputs {
        VerdictInputs {
            outcomes: vec![
                (SeriesId::DlgCorrect, series(dlg)),
                (SeriesId::WaitingMatched, series(waiting)),
            ],
            ..Default::default()
        }
    }

    #[test]
    fn the_claim_stands_when_no_dlg_seed_learns_and_falls_when_one_does() {
        let good = || seed(0.95, 0.01, 0.001);
        let naive = || seed(0.45, 0.02, 0.3);
        let none = text(&outcomes(vec![naive(), naive()], vec![good(), good()]));
        assert!(none.contains("does not refute the paper's claim"), "{none}");
        assert!(none.contains("The control works: 2"), "{none}");
        let some = text(&outcomes(vec![good(), naive()], vec![good(), good()]));
        assert!(
            some.contains("1 of 2 correct-routing DLG seeds learned a protocol"),
            "{some}"
        );
        assert!(
            some.contains("against the paper's claim, though not in every seed"),
            "{some}"
        );
        assert!(!some.contains("does not refute"), "{some}");
    }

    #[test]
    fn a_failed_control_is_said() {
        let naive = || seed(0.45, 0.02, 0.3);
        let t = text(&outcomes(vec![naive()], vec![naive()]));
        assert!(t.contains("The control failed"), "{t}");
        let t = text(&outcomes(vec![naive()], vec![seed(0.95, 0.01, 0.001)]));
        assert!(!t.contains("The control failed"), "{t}");
    }

    #[test]
    fn floor_beaters_without_information_are_counted() {
        let t = text(&outcomes(vec![seed(0.8, 0.02, 0.5)], vec![]));
        assert!(
            t.contains("1 beats the floor without informative step-1 messages"),
            "{t}"
        );
        let t = text(&outcomes(vec![seed(0.3, 0.02, 0.001)], vec![]));
        assert!(
            t.contains("1 has informative messages but does not beat the floor"),
            "{t}"
        );
    }

    fn magnitudes(dlg: Vec<ScopeAt>, waiting: Vec<ScopeAt>) -> VerdictInputs {
        let mut scope = BTreeMap::new();
        scope.insert((SeriesId::DlgCorrect, 100), dlg);
        scope.insert((SeriesId::WaitingMatched, 100), waiting);
        VerdictInputs {
            key_epochs: vec![100],
            scope,
            matched_reference: Some(SeriesId::WaitingMatched),
            dlg_cell: Some("GRU".into()),
            ..Default::default()
        }
    }

    #[test]
    fn vanishing_is_judged_by_magnitude_and_its_opposite_too() {
        let w = vec![at(1.0, 0.99, 0.1), at(1.0, 0.98, 0.12), at(1.0, 0.99, 0.09)];
        let small = vec![at(1.0, 0.1, 1e-4), at(1.0, 0.12, 2e-4), at(1.0, 0.08, 1e-4)];
        let t = text(&magnitudes(small, w.clone()));
        assert!(t.contains("in magnitude they vanish"), "{t}");
        let shrunk = vec![at(1.0, 0.8, 0.05), at(1.0, 0.82, 0.04), at(1.0, 0.79, 0.05)];
        let t = text(&magnitudes(shrunk, w.clone()));
        assert!(t.contains("shrink without vanishing"), "{t}");
        let same = vec![
            at(1.0, 0.97, 0.1),
            at(1.0, 0.995, 0.11),
            at(1.0, 0.985, 0.1),
        ];
        let t = text(&magnitudes(same, w));
        assert!(t.contains("show no vanishing"), "{t}");
        // A larger DLG share, significantly.
        let w_low = vec![at(1.0, 0.5, 0.1), at(1.0, 0.52, 0.1), at(1.0, 0.49, 0.1)];
        let big = vec![at(1.0, 0.9, 0.1), at(1.0, 0.92, 0.1), at(1.0, 0.91, 0.1)];
        let t = text(&magnitudes(big, w_low));
        assert!(t.contains("they do not vanish"), "{t}");
    }

    #[test]
    fn no_magnitude_sentence_without_the_matched_cell() {
        let mut inp = magnitudes(vec![at(1.0, 0.1, 1e-4)], vec![at(1.0, 0.9, 0.1)]);
        inp.matched_reference = None;
        assert!(!text(&inp).contains("Magnitude at epoch"));
    }

    fn routing(first: Vec<f64>, last: Vec<f64>) -> VerdictInputs {
        let mut scope = BTreeMap::new();
        let mk = |v: Vec<f64>| v.into_iter().map(|x| at(x, x, 0.1)).collect::<Vec<_>>();
        scope.insert((SeriesId::DlgPaper, 0), mk(first));
        scope.insert((SeriesId::DlgPaper, 1000), mk(last));
        VerdictInputs {
            first_epoch: 0,
            key_epochs: vec![1000],
            paper_fig5: (Some(0.208), Some(0.000333)),
            scope,
            ..Default::default()
        }
    }

    #[test]
    fn the_paper_routing_collapse_is_told_from_its_numbers() {
        let t = text(&routing(vec![0.3, 0.25], vec![0.01, 0.02]));
        assert!(t.contains("the collapse of Figure 5 is reproduced"), "{t}");
        let t = text(&routing(vec![0.01, 0.02], vec![0.0, 0.01]));
        assert!(
            t.contains("its end state is reproduced, its start is not"),
            "{t}"
        );
        assert!(t.contains("only 1.50 % of the probe trials"), "{t}");
        let t = text(&routing(vec![0.3, 0.25], vec![0.01, 0.4]));
        assert!(t.contains("below 0.05 in 1 of 2 seeds"), "{t}");
        assert!(t.contains("40.0 %"), "{t}");
        assert!(t.contains("reproduced only in part"), "{t}");
    }
}
