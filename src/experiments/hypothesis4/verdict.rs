//! The verdict: sentences computed from the measured numbers only, each branch with its
//! opposite tested on synthetic inputs (below).

use super::summary::{ListeningRow, MI_ALPHA, RELATIVE_BAR};
use super::*;
use crate::game::floor::Floors;
use crate::probe::listening::Grade;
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
    pub grade: Grade,
    /// None: the run has no listening measures.
    pub listening: Option<ListeningRow>,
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
    /// The DLG's settings in words ("GRU 1 x 128, sigma 2, ..."), for the claim.
    pub dlg_settings: String,
    /// A `--quick` run: the numbers are given, no conclusion is drawn.
    pub quick: bool,
    /// The correct-routing DLG and the matched long-term test at their own Figure-4 epochs.
    pub matched_success: Option<super::matched::MatchedSuccess>,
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
    if let Some(m) = &inp.matched_success {
        v.push(super::matched::paragraph(m, &mut tests));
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
    let ratio = crate::report::bootstrap_log_ratio(&d_log, &w_log);
    let share_sig = t_share.is_some_and(|t| t.p_two_sided < 0.05);
    let mag_sig = t_mag.is_some_and(|t| t.p_two_sided < 0.05);
    let (dm, wm) = (mean(&d_rel), mean(&w_rel));
    let size = match ratio {
        Some((r, ci)) => {
            let (how, x, lo, hi) = if r < 1.0 {
                ("smaller", 1.0 / r, 1.0 / ci.hi, 1.0 / ci.lo)
            } else {
                ("larger", r, ci.lo, ci.hi)
            };
            format!(
                "the DLG's step-1 message gradients are {}x {how} than the long-term test's (ratio of the across-seed geometric means of per-seed mean non-zero magnitudes; 95 % bootstrap interval over seeds {}-{}x {how}; Welch t-test on log10: {})",
                sig(x),
                sig(lo),
                sig(hi),
                test_text(t_mag)
            )
        }
        None => "the magnitudes cannot be compared (no non-zero gradient in a group)".into(),
    };
    let smaller = ratio.is_some_and(|(r, _)| r < 1.0);
    let judgement = if mag_sig && smaller && share_sig && dm < wm && dm < 0.5 {
        "most of the DLG's message gradients are negligible next to the long-term test's: in magnitude they vanish".to_string()
    } else if mag_sig && smaller {
        format!(
            "they are smaller, but {} of them still exceed {} of the long-term test's median: they shrink without vanishing",
            pct(dm),
            pct(RELATIVE_BAR)
        )
    } else if mag_sig {
        "they are larger than the long-term test's: they do not vanish".to_string()
    } else {
        "the magnitudes do not differ significantly at the 5 % level: no evidence of vanishing at this epoch, and the interval above bounds how large a difference these seeds can exclude".to_string()
    };
    let cell = inp.dlg_cell.clone().unwrap_or_default();
    Some(format!(
        "Magnitude at epoch {e}, correct routing, both games with the {cell} cell: {size}. Of the DLG's message gradients {} exceed 1e-8, {} exceed 1e-6 and {} exceed {} of the long-term test's median magnitude (long-term test: {}, {} and {}; Welch t-test of the last share across seeds: {}). So {judgement}. The paper's own measure, the exactly non-zero share, is {} against {}; it counts a gradient of 1e-30 as non-zero, so it cannot show vanishing.",
        ms(&col(d, |s| Some(s.above_1e8))),
        ms(&col(d, |s| Some(s.above_1e6))),
        ms(&d_rel),
        pct(RELATIVE_BAR),
        ms(&col(w, |s| Some(s.above_1e8))),
        ms(&col(w, |s| Some(s.above_1e6))),
        ms(&w_rel),
        test_text(t_share),
        ms(&col(d, |s| Some(s.nonzero_frac))),
        ms(&col(w, |s| Some(s.nonzero_frac))),
    ))
}

/// Seeds per grade of a series, in [`Grade::ALL`] order.
pub fn grade_counts(o: &SeriesOutcome) -> [usize; 3] {
    Grade::ALL.map(|g| o.seeds.iter().filter(|s| s.grade == g).count())
}

/// "full 6, partial 4, none 0 of 10 (full 0.26-0.88)": the grades with the exact 95 %
/// interval of each non-empty grade's share.
fn grades_text(o: &SeriesOutcome) -> String {
    let n = o.seeds.len();
    let counts = grade_counts(o);
    let parts: Vec<String> = Grade::ALL
        .iter()
        .zip(counts)
        .map(|(g, k)| format!("{} {k}", g.name()))
        .collect();
    let cis: Vec<String> = Grade::ALL
        .iter()
        .zip(counts)
        .filter(|(_, k)| *k > 0)
        .filter_map(|(g, k)| {
            crate::report::clopper_pearson(k as u64, n as u64, 0.05)
                .map(|c| format!("{} {}-{}", g.name(), sig(c.lo), sig(c.hi)))
        })
        .collect();
    format!(
        "{} of {n} seeds (95 % Clopper-Pearson intervals of the shares: {})",
        parts.join(", "),
        cis.join(", ")
    )
}

/// Every seed's final success, best first: a bimodal set is shown as it is, not as a mean.
fn per_seed_success(o: &SeriesOutcome) -> String {
    let mut v: Vec<&SeedOutcome> = o.seeds.iter().collect();
    v.sort_by(|a, b| b.success.total_cmp(&a.success).then(a.seed.cmp(&b.seed)));
    v.iter()
        .map(|s| format!("{:.3} ({})", s.success, s.grade.name()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The listening measures of a series in one clause.
fn listening_text(o: &SeriesOutcome) -> String {
    let l: Vec<&ListeningRow> = o
        .seeds
        .iter()
        .filter_map(|s| s.listening.as_ref())
        .collect();
    if l.is_empty() {
        return "no listening measures were recorded".into();
    }
    let k = l.iter().filter(|x| x.listening).count();
    let col = |f: fn(&ListeningRow) -> f64| ms(&l.iter().map(|x| f(x)).collect::<Vec<_>>());
    format!(
        "receivers act on the messages in {k} of {} seeds (shuffling the messages across trials lowers success on the same trials, one-sided sign test at 1 %); success with shuffled messages {}, with one constant message {}, with every bit flipped {}; share of trials in which an agent acts differently when the messages are shuffled {}",
        l.len(),
        col(|x| x.shuffled_success),
        col(|x| x.constant_success),
        col(|x| x.flipped_success),
        col(|x| x.action_change_share),
    )
}

/// What was learned, per series, against the exact floors and by listening; then what it
/// means for the claim.
fn outcome_paragraphs(inp: &VerdictInputs) -> Vec<String> {
    let mut v = Vec::new();
    let mut lines = Vec::new();
    for (_, o) in &inp.outcomes {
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
            "{} ({}): grades {}; final success per seed {}; {}{}{}",
            o.label,
            o.cell,
            grades_text(o),
            per_seed_success(o),
            listening_text(o),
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
            "Final evaluation of every run: {} greedy test trials from a random stream of their own, then the same trials again with the delivered messages shuffled across trials, replaced by one constant message, and with every bit flipped. Grades per seed: full = the lower end of success's 95 % interval at least {} and the receivers listen (the lower of the Wilson bound and the t bound over the test batches' means: batch normalisation couples a batch's trials, and `seeds.csv` gives each seed's design effect); partial = that lower end above the exact best success without message content (the no-communication floor, computed by enumerating all such policies: DLG {}, long-term test {}; pull on arrival {}, oracle {}), step-1 messages with lever information at the 1 % level (permutation test of the plug-in mutual information summed over senders) and listening, but not full; none = anything else. {}.",
            inp.outcomes
                .iter()
                .flat_map(|(_, o)| o.seeds.iter().map(|s| s.trials))
                .min()
                .map_or("no".into(), |t| format!("at least {t}")),
            sig(crate::probe::listening::FULL_SUCCESS),
            floor_of(inp, &[SeriesId::DlgCorrect, SeriesId::DlgPaper]).map_or("n/a".into(), sig),
            floor_of(inp, &[SeriesId::Waiting, SeriesId::WaitingMatched]).map_or("n/a".into(), sig),
            sig(o.floors.naive),
            sig(o.floors.oracle),
            lines.join(". ")
        ));
    }
    let find = |id: SeriesId| inp.outcomes.iter().find(|(s, _)| *s == id).map(|(_, o)| o);
    if inp.quick {
        v.push(format!(
            "This is a `--quick` run ({} seeds, small networks, few epochs): too short and too few seeds for a conclusion about the paper's claim; the numbers above are for checking the engine. The default report (`dlg-analyze hypothesis4`) draws the conclusion.",
            inp.outcomes.first().map_or(0, |(_, o)| o.seeds.len())
        ));
        return v;
    }
    let full = |o: &SeriesOutcome| grade_counts(o)[0];
    let waiting_ok = [SeriesId::WaitingMatched, SeriesId::Waiting]
        .into_iter()
        .filter_map(find)
        .map(full)
        .max();
    if let Some(d) = find(SeriesId::DlgCorrect) {
        let [f, p, z] = grade_counts(d);
        let n = d.seeds.len();
        let paper = find(SeriesId::DlgPaper).map_or(String::new(), |o| {
            let [pf, pp, _] = grade_counts(o);
            format!(
                "; with the paper's routing {pf} full and {pp} partial of {}",
                o.seeds.len()
            )
        });
        let settings = &inp.dlg_settings;
        let claim = if f >= MIN_FULL_FOR_CAN_LEARN {
            format!(
                "Under these settings ({settings}) flat DIAL can learn the DLG, against the paper's claim: {f} of {n} correct-routing seeds reach a full protocol, {p} a partial one, {z} none{paper}. This holds for these settings only; how it changes with them is the robustness section's question."
            )
        } else if f + p > 0 {
            format!(
                "Under these settings ({settings}) flat DIAL learns the DLG only in part: {f} of {n} correct-routing seeds reach a full protocol (at least {MIN_FULL_FOR_CAN_LEARN} are needed to say it can learn the game), {p} a partial one, {z} none{paper}."
            )
        } else {
            format!(
                "No correct-routing DLG seed learned a protocol under these settings ({settings}; 0 of {n} full or partial{paper}), so this report does not refute the paper's claim that flat DIAL cannot learn the DLG."
            )
        };
        let control = match waiting_ok {
            Some(0) => " The control failed: no long-term test seed reached a full protocol either, so these runs cannot tell the DLG's difficulty from a failure of the learner.".to_string(),
            Some(kw) => format!(
                " The control works: {} reached a full protocol.",
                crate::report::count(kw, "long-term test seed", "long-term test seeds")
            ),
            None => String::new(),
        };
        // The second optimiser changes only the optimiser: the same claim, said of it.
        let alt = find(SeriesId::DlgCorrectAlt).map_or(String::new(), |o| {
            let [af, ap, az] = grade_counts(o);
            let said = if af >= MIN_FULL_FOR_CAN_LEARN {
                "so with that optimiser flat DIAL can learn the DLG here"
            } else if af + ap > 0 {
                "so the optimiser alone moves the correct routing from no protocol to some, without the full protocols needed to say it can learn the game"
            } else {
                "no protocol with that optimiser either"
            };
            format!(
                " The second optimiser's arm ({}; only the optimiser differs): {af} full, {ap} partial, {az} none of {}: {said}.",
                o.label,
                o.seeds.len()
            )
        });
        v.push(format!("{claim}{control}{alt}"));
    }
    v
}

/// Full-grade seeds needed before the report says flat DIAL "can learn" a game: one seed can
/// be luck at the 5 % level of ten tries, two rarely are.
pub const MIN_FULL_FOR_CAN_LEARN: usize = 2;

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
            grade: Grade::of(success - half, FLOORS.no_comm, p < MI_ALPHA, true),
            listening: None,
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
    fn the_second_optimisers_arm_is_judged_by_the_same_rule() {
        let good = || seed(0.97, 0.01, 0.001);
        let partial = || seed(0.7, 0.02, 0.001);
        let naive = || seed(0.45, 0.02, 0.3);
        let mut inp = outcomes(vec![naive(), naive()], vec![good(), good()]);
        inp.outcomes.push((
            SeriesId::DlgCorrectAlt,
            series(vec![good(), partial(), naive()]),
        ));
        let t = text(&inp);
        assert!(t.contains("does not refute"), "{t}");
        assert!(t.contains("1 full, 1 partial, 1 none of 3"), "{t}");
        assert!(t.contains("without the full protocols needed"), "{t}");
        inp.outcomes.pop();
        inp.outcomes.push((
            SeriesId::DlgCorrectAlt,
            series(vec![good(), good(), naive()]),
        ));
        assert!(text(&inp).contains("with that optimiser flat DIAL can learn the DLG here"));
        inp.outcomes.pop();
        inp.outcomes
            .push((SeriesId::DlgCorrectAlt, series(vec![naive(), naive()])));
        assert!(text(&inp).contains("no protocol with that optimiser either"));
    }

    #[test]
    fn the_claim_needs_two_full_seeds_and_names_its_settings() {
        let good = || seed(0.97, 0.01, 0.001);
        let partial = || seed(0.7, 0.02, 0.001);
        let naive = || seed(0.45, 0.02, 0.3);
        let mut inp = outcomes(vec![naive(), naive()], vec![good(), good()]);
        inp.dlg_settings = "GRU 1 x 128".into();
        let none = text(&inp);
        assert!(none.contains("does not refute the paper's claim"), "{none}");
        assert!(none.contains("(GRU 1 x 128;"), "{none}");
        assert!(none.contains("The control works: 2"), "{none}");
        let one = text(&outcomes(vec![good(), partial(), naive()], vec![good()]));
        assert!(one.contains("learns the DLG only in part"), "{one}");
        assert!(
            one.contains("1 of 3 correct-routing seeds reach a full"),
            "{one}"
        );
        assert!(!one.contains("can learn the DLG"), "{one}");
        let two = text(&outcomes(vec![good(), good(), naive()], vec![good()]));
        assert!(two.contains("flat DIAL can learn the DLG"), "{two}");
        assert!(
            two.contains(
                "2 of 3 correct-routing seeds reach a full protocol, 0 a partial one, 1 none"
            ),
            "{two}"
        );
        assert!(!two.contains("does not refute"), "{two}");
    }

    #[test]
    fn grades_are_counted_and_seeds_listed_not_averaged() {
        let t = text(&outcomes(
            vec![
                seed(0.97, 0.01, 0.001),
                seed(0.6, 0.02, 0.001),
                seed(0.3, 0.02, 0.5),
            ],
            vec![],
        ));
        assert!(
            t.contains("grades full 1, partial 1, none 1 of 3 seeds"),
            "{t}"
        );
        assert!(
            t.contains("final success per seed 0.970 (full), 0.600 (partial), 0.300 (none)"),
            "{t}"
        );
        assert!(!t.contains(" ± "), "no mean for a mixed set: {t}");
    }

    #[test]
    fn a_quick_run_draws_no_conclusion() {
        let good = || seed(0.97, 0.01, 0.001);
        let mut inp = outcomes(vec![good(), good()], vec![good()]);
        inp.quick = true;
        let t = text(&inp);
        assert!(
            t.contains("too short and too few seeds for a conclusion"),
            "{t}"
        );
        assert!(!t.contains("can learn"), "{t}");
        inp.quick = false;
        assert!(!text(&inp).contains("too few seeds for a conclusion"));
    }

    #[test]
    fn a_failed_control_is_said() {
        let naive = || seed(0.45, 0.02, 0.3);
        let t = text(&outcomes(vec![naive()], vec![naive()]));
        assert!(t.contains("The control failed"), "{t}");
        let t = text(&outcomes(vec![naive()], vec![seed(0.97, 0.01, 0.001)]));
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
        assert!(t.contains("x smaller than the long-term test's"), "{t}");
        let shrunk = vec![at(1.0, 0.8, 0.05), at(1.0, 0.82, 0.04), at(1.0, 0.79, 0.05)];
        let t = text(&magnitudes(shrunk, w.clone()));
        assert!(t.contains("shrink without vanishing"), "{t}");
        // Same size: not significant, which is never read as "no vanishing".
        let same = vec![
            at(1.0, 0.97, 0.1),
            at(1.0, 0.995, 0.11),
            at(1.0, 0.985, 0.09),
        ];
        let t = text(&magnitudes(same, w.clone()));
        assert!(t.contains("do not differ significantly"), "{t}");
        assert!(!t.contains("they do not vanish"), "{t}");
        assert!(!t.contains("shrink without"), "{t}");
        // Larger magnitudes, significantly.
        let big = vec![at(1.0, 0.99, 1.0), at(1.0, 0.99, 1.2), at(1.0, 0.99, 0.9)];
        let t = text(&magnitudes(big, w));
        assert!(t.contains("they do not vanish"), "{t}");
        assert!(t.contains("x larger than the long-term test's"), "{t}");
    }

    #[test]
    fn the_bootstrap_interval_holds_the_ratio_and_shrinks_with_agreement() {
        let (r, ci) =
            crate::report::bootstrap_log_ratio(&[-2.0, -2.1, -1.9], &[-1.0, -1.1, -0.9]).unwrap();
        assert!((r - 0.1).abs() < 1e-12, "{r}");
        assert!(ci.lo < r && r < ci.hi, "{ci:?}");
        assert!(ci.hi < 1.0, "clearly smaller: {ci:?}");
        let (_, wide) =
            crate::report::bootstrap_log_ratio(&[-3.0, -1.0, -2.0], &[-1.0, -1.1, -0.9]).unwrap();
        assert!(wide.hi - wide.lo > ci.hi - ci.lo, "{wide:?} vs {ci:?}");
        assert!(crate::report::bootstrap_log_ratio(&[], &[1.0]).is_none());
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
