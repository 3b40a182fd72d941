//! The report directory: `variants.csv`, `seeds.csv`, the grade shares per variant as PNG,
//! `index.md` and `summary.json`.

use std::fmt::Write as _;
use std::path::Path;

use super::summary::{counts_text, summarise, SeedRow, Summary, VariantRow};
use super::{Arm, SensitivityConfig, REPORT};
use crate::error::Result;
use crate::experiments::scaffold::{page_header, PageHeader};
use crate::experiments::seed_curves::grade_color;
use crate::probe::listening::Grade;
use crate::report::{
    sig, stacked_bars, write_file, write_json, write_toml, Bar, Output, StagedDir, Table,
};

/// `variants.csv`: one row per arm.
pub fn variants_table(rows: &[VariantRow]) -> Table {
    let ci = |g: usize, lo: bool| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| r.share_ci95[g].map(|c| if lo { c.lo } else { c.hi }))
            .collect()
    };
    let count = |g: usize| rows.iter().map(|r| r.counts[g] as u64).collect();
    Table::new()
        .col_str("variant", rows.iter().map(|r| r.variant.clone()).collect())
        .col_str("sets", rows.iter().map(|r| r.sets.join("; ")).collect())
        .col_u64("seeds", rows.iter().map(|r| r.seeds as u64).collect())
        .col_u64("full", count(0))
        .col_u64("partial", count(1))
        .col_u64("none", count(2))
        .col_opt_f64("full_share_lo95", ci(0, true))
        .col_opt_f64("full_share_hi95", ci(0, false))
        .col_opt_f64("partial_share_lo95", ci(1, true))
        .col_opt_f64("partial_share_hi95", ci(1, false))
        .col_opt_f64("none_share_lo95", ci(2, true))
        .col_opt_f64("none_share_hi95", ci(2, false))
        .col_opt_f64(
            "full_vs_base_fisher_p",
            rows.iter().map(|r| r.full_vs_base_p).collect(),
        )
        .col_u64(
            "seeds_reaching_095",
            rows.iter().map(|r| r.reached_095 as u64).collect(),
        )
        .col_opt_f64(
            "median_first_epoch_095",
            rows.iter().map(|r| r.median_first_epoch_095).collect(),
        )
}

fn seeds_table(rows: &[SeedRow]) -> Table {
    Table::new()
        .col_str("variant", rows.iter().map(|r| r.variant.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_str(
            "grade",
            rows.iter().map(|r| r.grade.name().to_string()).collect(),
        )
        .col_opt_f64("success", rows.iter().map(|r| r.success).collect())
        .col_opt_f64("success_lo95", rows.iter().map(|r| r.success_lo).collect())
        .col_opt_f64(
            "no_comm_floor",
            rows.iter().map(|r| r.no_comm_floor).collect(),
        )
        .col_opt_f64("mi_p_value", rows.iter().map(|r| r.mi_p_value).collect())
        .col_str(
            "listening",
            rows.iter()
                .map(|r| {
                    match r.listening {
                        Some(true) => "yes",
                        Some(false) => "no",
                        None => "n/a",
                    }
                    .to_string()
                })
                .collect(),
        )
        .col_opt_f64(
            "shuffled_success",
            rows.iter().map(|r| r.shuffled_success).collect(),
        )
        .col_opt_f64(
            "first_epoch_095",
            rows.iter()
                .map(|r| r.first_epoch_095.map(|e| e as f64))
                .collect(),
        )
}

/// The arms' grades as a markdown table.
pub fn variants_md(rows: &[VariantRow]) -> String {
    let mut md = String::new();
    md.push_str("| setting | grades | full share (95 % CI) | Fisher p vs base | reached 0.95 in training | median first epoch at 0.95 |\n|---|---|---|---|---|---|\n");
    for v in rows {
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {} | {} of {} | {} |",
            v.variant,
            counts_text(v),
            v.share_ci95[0].map_or("n/a".into(), |c| format!("{}-{}", sig(c.lo), sig(c.hi))),
            v.full_vs_base_p.map_or("-".into(), sig),
            v.reached_095,
            v.seeds,
            v.median_first_epoch_095.map_or("-".into(), sig),
        );
    }
    md
}

fn index_md(cfg: &SensitivityConfig, arms: &[Arm], s: &Summary, runs: &Path) -> String {
    let mut md = page_header(&PageHeader {
        title: "Sensitivity: grades of each setting, one factor at a time",
        reproduces: "no figure of the paper; it asks under which settings a result holds",
        seeds: &s.seeds,
        quick: s.quick,
        runs,
        n_runs: arms.iter().map(|a| a.runs.len()).sum(),
        run_seconds: arms.iter().flat_map(|a| &a.runs).map(|r| r.seconds).sum(),
        report: REPORT,
    });
    md.push_str("## Verdict\n\n");
    for p in &s.verdict {
        let _ = writeln!(md, "{p}\n");
    }
    md.push_str("## Grades per setting\n\n![grades](grades.png)\n\n");
    md.push_str(&variants_md(&s.variants));
    md.push_str("\n## Every seed\n\n| setting | seed | grade | final success | listening | success with shuffled messages | first epoch at 0.95 |\n|---|---|---|---|---|---|---|\n");
    for r in &s.seed_rows {
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {} | {} | {} | {} |",
            r.variant,
            r.seed,
            r.grade.name(),
            r.success.map_or("-".into(), |x| format!("{x:.3}")),
            r.listening.map_or("n/a", |l| if l { "yes" } else { "no" }),
            r.shuffled_success.map_or("-".into(), |x| format!("{x:.3}")),
            r.first_epoch_095.map_or("never".into(), |e| e.to_string()),
        );
    }
    let _ = writeln!(
        md,
        "\nThe base is `{}` with the settings in `config.toml`; each variant applies its `sets` to it. Tables: `variants.csv`, `seeds.csv`; numbers for scripts: `summary.json`.",
        cfg.base_name
    );
    md
}

/// The grade shares of every arm as stacked bars.
pub fn robustness_figure(path: &Path, title: &str, rows: &[VariantRow]) -> Result<()> {
    let bars: Vec<Bar> = rows
        .iter()
        .map(|v| Bar {
            label: v.variant.clone(),
            counts: v.counts.to_vec(),
        })
        .collect();
    let colors = Grade::ALL.map(|g| grade_color(Some(g)));
    stacked_bars(path, title, &Grade::ALL.map(Grade::name), &colors, &bars)
}

/// Write the report directory (staged; replaces an old one only when complete).
pub fn write_report(
    cfg: &SensitivityConfig,
    arms: &[Arm],
    out: &Path,
    force: bool,
    quick: bool,
    runs: &Path,
) -> Result<Summary> {
    let staged = StagedDir::new(out, Output::Report(REPORT), force)?;
    let dir = staged.path().to_path_buf();
    let views: Vec<_> = arms.iter().map(Arm::view).collect();
    let s = summarise(cfg, &views, quick);
    write_toml(dir.join("config.toml"), cfg)?;
    variants_table(&s.variants).write_csv(dir.join("variants.csv"))?;
    seeds_table(&s.seed_rows).write_csv(dir.join("seeds.csv"))?;
    robustness_figure(
        &dir.join("grades.png"),
        &format!("Grades of the seeds per setting (base: {})", cfg.base_name),
        &s.variants,
    )?;
    write_file(
        dir.join("index.md"),
        index_md(cfg, arms, &s, runs).as_bytes(),
    )?;
    write_json(dir.join("summary.json"), &s)?;
    staged.commit()?;
    Ok(s)
}
