//! The numbers of a sensitivity report: per seed its grade, final success and first epoch at
//! 0.95 test success; per arm the grade counts with exact intervals and the comparison of its
//! full-grade count with the base's; the verdict.

use serde::Serialize;

use super::{ArmView, SensitivityConfig, BASE};
use crate::experiments::scaffold::{first_reaching, run_grade, test_points};
use crate::probe::listening::Grade;
use crate::report::baseline::{HeadlineSpread, Kind, Statistic};
use crate::report::{clopper_pearson, fisher_exact, mean_std, sig, Interval};

/// The test success a run's "first epoch at 0.95" refers to.
pub const FIRST_LEVEL: f64 = 0.95;

/// The level at which a variant's full-grade count differs from the base's (Fisher's exact
/// test, two-sided; also given Bonferroni-corrected for the number of variants).
pub const ALPHA: f64 = 0.05;

/// One run, graded.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedRow {
    pub variant: String,
    pub seed: u64,
    pub success: Option<f64>,
    pub success_lo: Option<f64>,
    pub no_comm_floor: Option<f64>,
    pub grade: Grade,
    pub listening: Option<bool>,
    pub shuffled_success: Option<f64>,
    pub mi_p_value: Option<f64>,
    pub first_epoch_095: Option<usize>,
}

/// One arm's grades.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariantRow {
    pub variant: String,
    pub sets: Vec<String>,
    pub seeds: usize,
    /// Seeds per grade: full, partial, none.
    pub counts: [usize; 3],
    /// 95 % Clopper-Pearson intervals of each grade's share.
    pub share_ci95: [Option<Interval>; 3],
    /// Fisher's exact p-value of "as many full-grade seeds as the base" (None for the base).
    pub full_vs_base_p: Option<f64>,
    /// Seeds that reached [`FIRST_LEVEL`] in training, and the median of their first epochs.
    pub reached_095: usize,
    pub median_first_epoch_095: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub quick: bool,
    pub base_name: String,
    pub seeds: Vec<u64>,
    pub variants: Vec<VariantRow>,
    pub seed_rows: Vec<SeedRow>,
    pub headline_spread: HeadlineSpread,
    pub verdict: Vec<String>,
}

fn seed_rows(arm: &ArmView) -> Vec<SeedRow> {
    arm.runs
        .iter()
        .map(|r| {
            let eval = r.final_eval.as_ref();
            let graded = run_grade(r);
            SeedRow {
                variant: arm.name.to_string(),
                seed: r.config.seed,
                success: eval.map(|e| e.success),
                success_lo: eval.and_then(|e| e.success_interval()).map(|c| c.lo),
                no_comm_floor: graded.map(|g| g.1),
                grade: graded.map_or(Grade::None, |g| g.0),
                listening: eval
                    .and_then(|e| e.listening.as_ref())
                    .map(|l| l.listening()),
                shuffled_success: eval
                    .and_then(|e| e.listening.as_ref())
                    .map(|l| l.shuffled.success),
                mi_p_value: eval.and_then(|e| e.mi_p_value),
                first_epoch_095: first_reaching(&test_points(r), FIRST_LEVEL),
            }
        })
        .collect()
}

fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    crate::report::quantile(v, 0.5)
}

/// Grades, intervals and comparisons of every arm, and the verdict.
pub fn summarise(cfg: &SensitivityConfig, arms: &[ArmView], quick: bool) -> Summary {
    let seeds = crate::experiments::scaffold::seed_list(cfg.first_seed, cfg.seeds);
    let mut spread = HeadlineSpread::new(super::REPORT, quick, &seeds);
    let mut variants = Vec::new();
    let mut all_rows = Vec::new();
    let mut base_full = None;
    for arm in arms {
        let rows = seed_rows(arm);
        let n = rows.len();
        let counts = Grade::ALL.map(|g| rows.iter().filter(|r| r.grade == g).count());
        let share_ci95 = counts.map(|k| clopper_pearson(k as u64, n as u64, 0.05));
        let full = counts[0];
        let full_vs_base_p = base_full.map(|(bk, bn): (usize, usize)| {
            fisher_exact(full as u64, (n - full) as u64, bk as u64, (bn - bk) as u64)
        });
        if arm.name == BASE {
            base_full = Some((full, n));
        }
        let mut firsts: Vec<f64> = rows
            .iter()
            .filter_map(|r| r.first_epoch_095.map(|e| e as f64))
            .collect();
        let success: Vec<Option<f64>> = rows.iter().map(|r| r.success).collect();
        spread.put(
            format!("{}/final_success", arm.name),
            mean_std(&success).map(|m| Statistic::from_mean_std(m, Kind::Share)),
        );
        spread.put(
            format!("{}/full_share", arm.name),
            mean_std(
                &rows
                    .iter()
                    .map(|r| Some(f64::from(u8::from(r.grade == Grade::Full))))
                    .collect::<Vec<_>>(),
            )
            .map(|m| Statistic::from_mean_std(m, Kind::Share)),
        );
        variants.push(VariantRow {
            variant: arm.name.to_string(),
            sets: arm.sets.to_vec(),
            seeds: n,
            counts,
            share_ci95,
            full_vs_base_p,
            reached_095: firsts.len(),
            median_first_epoch_095: median(&mut firsts),
        });
        all_rows.extend(rows);
    }
    let verdict = verdict(cfg, &variants, quick);
    Summary {
        quick,
        base_name: cfg.base_name.clone(),
        seeds,
        variants,
        seed_rows: all_rows,
        headline_spread: spread,
        verdict,
    }
}

/// "full 3, partial 2, none 5 of 10".
pub fn counts_text(v: &VariantRow) -> String {
    format!(
        "full {}, partial {}, none {} of {}",
        v.counts[0], v.counts[1], v.counts[2], v.seeds
    )
}

fn share(v: &VariantRow) -> f64 {
    v.counts[0] as f64 / v.seeds.max(1) as f64
}

/// The sentences of the report, from the variant rows only (so that each branch is tested).
pub fn verdict(cfg: &SensitivityConfig, rows: &[VariantRow], quick: bool) -> Vec<String> {
    let mut v = Vec::new();
    let Some(base) = rows.iter().find(|r| r.variant == BASE) else {
        return v;
    };
    v.push(format!(
        "Base ({}: {}): {}. Each variant changes one setting of the base and runs {}; a seed's grade is full (success at least {} at the lower end of its 95 % interval (the lower of the Wilson bound and the bound over test batches), and its receivers act on the messages), partial (above the no-communication floor, informative and listening) or none.",
        cfg.base_name,
        crate::experiments::scaffold::describe_config(&cfg.base),
        counts_text(base),
        variant_seeds(cfg, base),
        sig(crate::probe::listening::FULL_SUCCESS),
    ));
    if quick {
        v.push(format!(
            "This is a `--quick` run ({} seeds, small networks, few epochs): too few seeds and too short for a conclusion about the settings; the numbers are for checking the pipeline.",
            cfg.seeds
        ));
        return v;
    }
    let settings = rows.len();
    let with_full = rows.iter().filter(|r| r.counts[0] > 0).count();
    let any: Vec<&VariantRow> = rows
        .iter()
        .filter(|r| r.counts[0] + r.counts[1] > 0)
        .collect();
    let (lo, hi) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(share(r)), hi.max(share(r)))
        });
    let names = |sel: &mut dyn Iterator<Item = &VariantRow>| {
        sel.map(|r| format!("`{}`", r.variant))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let name_at = |x: f64| names(&mut rows.iter().filter(|r| share(r) == x));
    // The settings with any protocol are named where they are the exception.
    let any_text = if any.is_empty() || 2 * any.len() > settings {
        any.len().to_string()
    } else {
        format!(
            "{} ({}: {})",
            any.len(),
            names(&mut any.iter().copied()),
            any.iter()
                .map(|r| counts_text(r))
                .collect::<Vec<_>>()
                .join("; ")
        )
    };
    let range = if lo == hi {
        format!(
            "the share of full protocols is {} in every setting",
            sig(lo)
        )
    } else {
        format!(
            "the share of full protocols ranges from {} ({}) to {} ({})",
            sig(lo),
            name_at(lo),
            sig(hi),
            name_at(hi)
        )
    };
    v.push(format!(
        "In {with_full} of {settings} settings (the base and {} variants) at least one seed reaches a full protocol, in {any_text} at least one a full or partial one; {range}.",
        settings - 1,
    ));
    let tests = rows
        .iter()
        .filter(|r| r.full_vs_base_p.is_some())
        .count()
        .max(1);
    let deciding: Vec<String> = rows
        .iter()
        .filter_map(|r| r.full_vs_base_p.filter(|&p| p < ALPHA).map(|p| (r, p)))
        .map(|(r, p)| {
            format!(
                "`{}` ({}; p = {}{})",
                r.variant,
                counts_text(r),
                sig(p),
                if p * (tests as f64) < ALPHA {
                    ", also after Bonferroni correction"
                } else {
                    ""
                }
            )
        })
        .collect();
    v.push(if deciding.is_empty() {
        format!(
            "No variant's count of full protocols differs from the base's at the {} level (Fisher's exact test, two-sided, per variant): with {} seeds per variant only large changes of the share can be told apart.",
            pct(ALPHA),
            cfg.seeds
        )
    } else {
        format!(
            "The count of full protocols differs from the base's ({}) at the {} level (Fisher's exact test, two-sided, per variant; {tests} comparisons) for {}.",
            counts_text(base),
            pct(ALPHA),
            deciding.join("; ")
        )
    });
    v
}

/// "the same 10 seeds", or "the base's first 3 seeds (1-3)" where the variants run fewer.
fn variant_seeds(cfg: &SensitivityConfig, base: &VariantRow) -> String {
    if base.seeds == cfg.seeds {
        format!("the same {} seeds", cfg.seeds)
    } else {
        let last = cfg.first_seed + cfg.seeds as u64 - 1;
        format!(
            "the base's first {} seeds ({}-{last}; the base has {})",
            cfg.seeds, cfg.first_seed, base.seeds
        )
    }
}

fn pct(x: f64) -> String {
    format!("{} %", sig(100.0 * x))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, counts: [usize; 3], p: Option<f64>) -> VariantRow {
        let n: usize = counts.iter().sum();
        VariantRow {
            variant: name.into(),
            sets: vec![],
            seeds: n,
            counts,
            share_ci95: counts.map(|k| clopper_pearson(k as u64, n as u64, 0.05)),
            full_vs_base_p: p,
            reached_095: counts[0],
            median_first_epoch_095: None,
        }
    }

    fn cfg() -> SensitivityConfig {
        SensitivityConfig {
            base_name: "dlg".into(),
            base: crate::analyses::load("dlg").unwrap().1,
            seeds: 10,
            first_seed: 1,
            variants: vec![],
        }
    }

    fn text(rows: &[VariantRow], quick: bool) -> String {
        verdict(&cfg(), rows, quick).join("\n")
    }

    #[test]
    fn the_range_of_settings_and_the_deciding_factors_are_said() {
        let rows = [
            row(BASE, [8, 1, 1], None),
            row("model.rnn=lstm", [0, 2, 8], Some(fisher_exact(0, 10, 8, 2))),
            row("dru.sigma=3", [7, 2, 1], Some(fisher_exact(7, 3, 8, 2))),
        ];
        let t = text(&rows, false);
        assert!(
            t.contains("In 2 of 3 settings (the base and 2 variants)"),
            "{t}"
        );
        assert!(
            t.contains("ranges from 0 (`model.rnn=lstm`) to 0.800 (`base`)"),
            "{t}"
        );
        assert!(
            t.contains("for `model.rnn=lstm` (full 0, partial 2, none 8 of 10"),
            "{t}"
        );
        assert!(t.contains("also after Bonferroni correction"), "{t}");
        assert!(!t.contains("`dru.sigma=3` (full"), "{t}");
        assert!(
            t.contains("in 3 at least one a full or partial one;"),
            "{t}"
        );
        assert!(t.contains("runs the same 10 seeds"), "{t}");
    }

    #[test]
    fn variants_with_fewer_seeds_than_the_base_are_said_so() {
        // A base of 10 seeds with no protocol, variants on its first 3 seeds.
        let mut c = cfg();
        c.seeds = 3;
        let rows = [
            row(BASE, [0, 0, 10], None),
            row(
                "model.hidden=128",
                [0, 2, 1],
                Some(fisher_exact(0, 3, 0, 10)),
            ),
            row("train.epsilon=0.05", [0, 0, 3], Some(1.0)),
        ];
        let t = verdict(&c, &rows, false).join("\n");
        assert!(
            t.contains("runs the base's first 3 seeds (1-3; the base has 10)"),
            "{t}"
        );
        assert!(
            t.contains("In 0 of 3 settings (the base and 2 variants) at least one seed reaches a full protocol, in 1 (`model.hidden=128`: full 0, partial 2, none 1 of 3) at least one a full or partial one; the share of full protocols is 0 in every setting."),
            "{t}"
        );
        assert!(t.contains("with 3 seeds per variant"), "{t}");
    }

    #[test]
    fn no_deciding_factor_is_said_too_and_quick_concludes_nothing() {
        let rows = [
            row(BASE, [5, 0, 5], None),
            row("dru.sigma=3", [4, 1, 5], Some(fisher_exact(4, 6, 5, 5))),
        ];
        let t = text(&rows, false);
        assert!(
            t.contains("No variant's count of full protocols differs"),
            "{t}"
        );
        let q = text(&rows, true);
        assert!(q.contains("too few seeds and too short"), "{q}");
        assert!(!q.contains("No variant's count"), "{q}");
    }

    #[test]
    fn fisher_matches_exact_values() {
        // R: fisher.test(matrix(c(0, 10, 8, 2), 2))$p.value = 0.0007144
        assert!((fisher_exact(0, 10, 8, 2) - 0.000_714_4).abs() < 1e-6);
        // fisher.test(matrix(c(3, 1, 1, 3), 2))$p.value = 0.4857
        assert!((fisher_exact(3, 1, 1, 3) - 0.485_714).abs() < 1e-5);
        assert!((fisher_exact(5, 5, 5, 5) - 1.0).abs() < 1e-12);
    }
}
