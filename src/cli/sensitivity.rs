//! `dlg-analyze sensitivity`: its flags and its base, a named analysis, a file, or a game
//! section of a built-in Hypothesis-4 settings file.

use std::path::PathBuf;

use super::reports::report_command;
use super::{PlanFlags, ReportFlags};
use crate::analyses;
use crate::error::{Error, Result};

/// The flags of `dlg-analyze sensitivity`.
#[derive(Debug, clap::Args)]
pub struct SensitivityArgs {
    /// The base: a named analysis (`dlg-analyze analyses`), a TOML file, or a report's game
    /// section: `hypothesis4:dlg` (the default Hypothesis-4 report's DLG), `hypothesis4-paper:dlg`
    /// (the paper's), `hypothesis4:waiting`, `hypothesis4-paper:waiting`.
    base: String,
    /// One variant: the base with KEY=VALUE (a TOML value), e.g. `--vary model.rnn=lstm`
    /// (repeatable: one variant each).
    #[arg(long, value_name = "KEY=VALUE", required = true)]
    vary: Vec<String>,
    /// Seeds per variant [default: 10].
    #[arg(long)]
    seeds: Option<usize>,
    /// At most 64 units and 300 epochs, 2 seeds (a check of the pipeline).
    #[arg(long)]
    quick: bool,
    /// Report directory [default: reports/sensitivity, or reports/sensitivity-quick].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    plan: PlanFlags,
    #[command(flatten)]
    flags: ReportFlags,
}

/// The base configuration of `sensitivity BASE`: `REPORT:GAME` names a game section of a
/// built-in Hypothesis-4 settings file, anything else is an analysis or a file.
fn sensitivity_base(base: &str) -> Result<crate::config::Config> {
    use crate::experiments::hypothesis4::{H4Config, H4Settings};
    let Some((report, game)) = base.split_once(':') else {
        return Ok(analyses::load(base)?.1);
    };
    let settings = match report {
        "hypothesis4" => H4Settings::Default,
        "hypothesis4-paper" => H4Settings::Paper,
        _ => {
            return Err(Error::config(
                "BASE",
                format!(
                    "`{report}` in `{base}`: allowed reports are hypothesis4 and hypothesis4-paper"
                ),
            ))
        }
    };
    let h = H4Config::load_builtin(settings)?;
    match game {
        "dlg" => Ok(h.dlg),
        "waiting" => Ok(h.waiting),
        _ => Err(Error::config(
            "BASE",
            format!("`{game}` in `{base}`: allowed sections are dlg and waiting"),
        )),
    }
}

/// `dlg-analyze sensitivity`.
pub(super) fn sensitivity_command(a: SensitivityArgs) -> Result<()> {
    let base = sensitivity_base(&a.base)?;
    report_command(
        "sensitivity",
        a.seeds,
        a.quick,
        a.out,
        a.plan,
        a.flags,
        |report| {
            use crate::experiments::sensitivity::{run_sensitivity, SensitivityOptions};
            let opts = SensitivityOptions {
                report,
                base_name: a.base,
                base,
                vary: a.vary,
            };
            Ok(run_sensitivity(&opts)?.map(|s| s.verdict))
        },
    )
}
