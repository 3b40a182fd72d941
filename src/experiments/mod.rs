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
pub mod seed_curves;
pub mod sensitivity;
pub mod sweep;
pub mod switch;

use std::path::Path;

use runs::{Manifest, Plan};

/// A report rebuilt from its runs directory: what the command says about it.
pub struct Rebuilt {
    /// The verdict's paragraphs.
    pub verdict: Vec<String>,
    /// Lines for stderr (e.g. damaged runs left out).
    pub notes: Vec<String>,
    /// The end of the closing line "wrote DIR in N s...", e.g. " (index.md, figures, ...)".
    pub wrote: String,
}

impl Rebuilt {
    fn of(verdict: Vec<String>, contents: &str) -> Self {
        Self {
            verdict,
            notes: Vec::new(),
            wrote: format!(" ({contents})"),
        }
    }
}

/// One report of the set, as the commands that work on any report's runs directory see it.
pub struct ReportKind {
    /// The report command's name, and the `sweep` of its runs directories.
    pub name: &'static str,
    /// Its plan, rebuilt from a runs directory's `sweep.toml` (`train --planned`).
    pub plan: fn(&Manifest, &Path) -> crate::Result<Plan>,
    /// Its report from the run directories alone, into `out` (`report NAME --runs DIR`).
    pub report: fn(&Manifest, &Path, &Path, bool) -> crate::Result<Rebuilt>,
}

const FIGURES: &str = "index.md, figures, tables, summary.json";
const FIGURE: &str = "index.md, figure, tables, summary.json";

/// Every report that runs on the runs pipeline.
pub const REPORT_KINDS: &[ReportKind] = &[
    ReportKind {
        name: "gradflow",
        plan: |m, _| Ok(gradflow::planned(m)?.1),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                gradflow::report_from_runs(m, runs, out, force)?.verdict,
                FIGURES,
            ))
        },
    },
    ReportKind {
        name: "hierarchy",
        plan: |m, _| Ok(hierarchy::planned(m)?.1),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                hierarchy::report_from_runs(m, runs, out, force)?.verdict,
                FIGURES,
            ))
        },
    },
    ReportKind {
        name: "hypothesis1",
        plan: |m, runs| Ok(hypothesis1::planned(m, runs)?.1),
        report: |m, runs, out, force| {
            Ok(hypothesis1::report_from_runs(m, runs, out, force)?.rebuilt())
        },
    },
    ReportKind {
        name: "hypothesis2",
        plan: |m, _| Ok(imitation::planned(m)?.2),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                imitation::report_from_runs(m, runs, out, force)?.verdict,
                FIGURES,
            ))
        },
    },
    ReportKind {
        name: "hypothesis3",
        plan: |m, _| Ok(imitation::planned(m)?.2),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                imitation::report_from_runs(m, runs, out, force)?.verdict,
                FIGURES,
            ))
        },
    },
    ReportKind {
        name: "hypothesis4",
        plan: |m, _| Ok(hypothesis4::planned(m)?.1),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                hypothesis4::report_from_runs(m, runs, out, force)?.verdict,
                FIGURES,
            ))
        },
    },
    ReportKind {
        name: "sensitivity",
        plan: |m, _| Ok(sensitivity::planned(m)?.1),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                sensitivity::report_from_runs(m, runs, out, force)?.verdict,
                FIGURE,
            ))
        },
    },
    ReportKind {
        name: "switch",
        plan: |m, _| Ok(switch::planned(m)?.1),
        report: |m, runs, out, force| {
            Ok(Rebuilt::of(
                switch::report_from_runs(m, runs, out, force)?.verdict,
                FIGURE,
            ))
        },
    },
];

/// The report of that name (None: no report of the runs pipeline).
pub fn report_kind(name: &str) -> Option<&'static ReportKind> {
    REPORT_KINDS.iter().find(|k| k.name == name)
}

/// The plan of the runs directory `runs` whose `sweep.toml` is `m`, rebuilt as
/// `dlg-analyze report NAME --runs DIR` rebuilds it (for `train --planned`).
pub fn plan_from_manifest(m: &Manifest, runs: &Path) -> crate::Result<Plan> {
    match report_kind(&m.sweep) {
        Some(k) => (k.plan)(m, runs),
        None => Err(crate::Error::config(
            format!(
                "{}: sweep",
                runs.join(crate::report::atomic::RUNS_MANIFEST).display()
            ),
            format!("`{}` is no report of this version", m.sweep),
        )),
    }
}
