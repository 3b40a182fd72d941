//! `cargo bench --bench epoch`: one full training epoch of `dlg` and `waiting` at hidden 64,
//! 128 and 512 (batch 32, one thread, 1-layer LSTM), each against the time of plain matrix
//! multiplies of the same FLOPs measured in the same run.

use dlg_analyze::{analyses, bench};

fn main() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let quick = std::env::args().any(|a| a == "--quick");
    let epochs = if quick { 5 } else { 30 };
    let mut rows = Vec::new();
    for game in ["dlg", "waiting"] {
        for hidden in [64, 128, 512] {
            let (_, mut cfg) = analyses::load(game).expect("named analysis");
            cfg.model.hidden = hidden;
            cfg.model.rnn = dlg_analyze::model::RnnKind::Lstm;
            cfg.model.layers = 1;
            cfg.batch = 32;
            rows.push(bench::bench_epoch(&cfg, 3, epochs).expect("bench runs"));
        }
    }
    print!("{}", bench::markdown(&rows));
}
