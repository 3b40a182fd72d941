//! Table 2: the sign pattern of each message bit per lever in the converged protocol.

use super::*;

/// Table 2: the converged code per lever and seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CodeRow {
    pub game: String,
    pub seed: u64,
    pub lever: u32,
    pub code: String,
    pub n_messages: usize,
    /// Per bit: the share of messages whose bit has the majority sign.
    pub agreement: Vec<f64>,
    /// Whether this seed's levers 2, 3 and 4 all have different codes.
    pub seed_distinct: bool,
}

/// Read the sign pattern of the step-1 logits (relative to the test threshold) per lever.
pub fn code_rows(game: &str, runs: &[RunResult]) -> Vec<CodeRow> {
    let mut out = Vec::new();
    for r in runs {
        let epoch = r.config.epochs;
        let thr = r.config.dru.test_threshold;
        let bits = r.config.model.comm_bits;
        let mut rows = Vec::new();
        for lever in [2u32, 3, 4] {
            let recs: Vec<&TrialRecord> = r
                .probe_records
                .iter()
                .filter(|x| x.epoch == epoch && x.send_step == 1 && x.sender_lever == lever)
                .collect();
            if recs.is_empty() {
                // No probe at the last epoch (or no such lever drawn): no code to read.
                rows.push(CodeRow {
                    game: game.to_string(),
                    seed: r.config.seed,
                    lever,
                    code: "n/a".into(),
                    n_messages: 0,
                    agreement: Vec::new(),
                    seed_distinct: false,
                });
                continue;
            }
            let mut code = String::new();
            let mut agreement = Vec::new();
            let mut n = 0;
            for bit in 0..bits {
                let vals: Vec<bool> = recs
                    .iter()
                    .filter(|x| x.bit == bit)
                    .map(|x| x.logit > thr)
                    .collect();
                n = vals.len();
                let plus = vals.iter().filter(|&&v| v).count() as f64 / vals.len().max(1) as f64;
                code.push(if plus >= 0.5 { '+' } else { '-' });
                agreement.push(plus.max(1.0 - plus));
            }
            rows.push(CodeRow {
                game: game.to_string(),
                seed: r.config.seed,
                lever,
                code,
                n_messages: n,
                agreement,
                seed_distinct: false,
            });
        }
        let distinct = rows.iter().all(|r| r.n_messages > 0)
            && rows[0].code != rows[1].code
            && rows[1].code != rows[2].code
            && rows[0].code != rows[2].code;
        for row in &mut rows {
            row.seed_distinct = distinct;
        }
        out.extend(rows);
    }
    out
}

pub(super) fn code_table(rows: &[CodeRow]) -> Table {
    let bits = rows.iter().map(|r| r.agreement.len()).max().unwrap_or(0);
    let mut t = Table::new()
        .col_str("game", rows.iter().map(|r| r.game.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.seed).collect())
        .col_u64("lever", rows.iter().map(|r| r.lever as u64).collect())
        .col_str("code", rows.iter().map(|r| r.code.clone()).collect())
        .col_str(
            "paper_code",
            rows.iter()
                .map(|r| paper_code(r.lever).to_string())
                .collect(),
        )
        .col_u64(
            "n_messages",
            rows.iter().map(|r| r.n_messages as u64).collect(),
        );
    for b in 0..bits {
        t = t.col_opt_f64(
            &format!("agreement_bit{}", b + 1),
            rows.iter().map(|r| r.agreement.get(b).copied()).collect(),
        );
    }
    t.col_str(
        "seed_has_distinct_codes",
        rows.iter().map(|r| r.seed_distinct.to_string()).collect(),
    )
}

/// The paper's Table 2 (long-term test, 2 bits).
pub fn paper_code(lever: u32) -> &'static str {
    match lever {
        2 => "--",
        3 => "-+",
        4 => "++",
        _ => "",
    }
}
