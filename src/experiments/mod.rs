//! The paper's experiments as reports: many runs over seeds, then figures, tables and a
//! computed verdict.

pub mod figures;
pub mod gradflow;
pub mod hierarchy;
pub mod hypothesis1;
pub mod hypothesis4;
pub mod imitation;
pub mod runs;
pub mod scaffold;
pub mod sensitivity;
pub mod sweep;
pub mod switch;

/// The plan of the runs directory `runs` whose `sweep.toml` is `m`, rebuilt as
/// `dlg-analyze report NAME --runs DIR` rebuilds it (for `train --planned`).
pub fn plan_from_manifest(m: &runs::Manifest, runs: &std::path::Path) -> crate::Result<runs::Plan> {
    Ok(match m.sweep.as_str() {
        "gradflow" => gradflow::planned(m)?.1,
        "hierarchy" => hierarchy::planned(m)?.1,
        "hypothesis1" => hypothesis1::planned(m, runs)?.1,
        "hypothesis2" | "hypothesis3" => imitation::planned(m)?.2,
        "hypothesis4" => hypothesis4::planned(m)?.1,
        "sensitivity" => sensitivity::planned(m)?.1,
        "switch" => switch::planned(m)?.1,
        other => {
            return Err(crate::Error::config(
                format!(
                    "{}: sweep",
                    runs.join(crate::report::atomic::RUNS_MANIFEST).display()
                ),
                format!("`{other}` is no report of this version"),
            ))
        }
    })
}
