//! `cargo bench --bench epoch`: one full training epoch (rollout with online and target
//! network, backward through time and messages, gradient-capture statistics, optimiser step)
//! of `dlg` and `waiting` at hidden 64, 128 and 512, batch 32, one thread, 1-layer LSTM.
//!
//! First a table: ms per epoch of the fused kernels and of the plain tensor-op version, each
//! against the time plain matrix multiplies of the epoch's FLOPs take in the same run (shared
//! machines are noisy: compare the ratios), and the throughput of 2 runs at once against 1.
//! Each row also sets the epoch against the peak floor: its FLOPs at the best rate of the
//! model's microkernel on a large prepacked product, timed between the epochs (the
//! `peak_product` bench below times that product alone). Then divan's own statistics of the
//! same epochs. `DLG_BENCH_QUICK=1` shortens everything.

use dlg_analyze::bench::{self, BenchOptions};
use dlg_analyze::learn::Trainer;
use dlg_analyze::model::RnnKind;

/// The binary's allocator, so that the bench times what `dlg-analyze` runs.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

const HIDDEN: [usize; 3] = [64, 128, 512];

fn quick() -> bool {
    std::env::var_os("DLG_BENCH_QUICK").is_some()
}

fn options(games: &[&str], kernels: Vec<bool>) -> BenchOptions {
    BenchOptions {
        games: games.iter().map(|g| g.to_string()).collect(),
        hidden: HIDDEN.to_vec(),
        rnn: RnnKind::Lstm,
        layers: 1,
        batch: 32,
        epochs: if quick() { 5 } else { 30 },
        kernels,
    }
}

fn main() {
    // One thread per run: the setting sweeps use.
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let opts = options(&["dlg", "waiting"], vec![true, false]);
    let rows = bench::bench_table(&opts, &mut |r| {
        eprintln!(
            "{} {} hidden {}: {:.2} ms/epoch",
            r.game, r.kernels, r.hidden, r.ms_per_epoch
        )
    })
    .expect("bench runs");
    println!("{}", bench::markdown(&rows));
    for h in [64, 512] {
        let cfg = bench::bench_config("dlg", h, &opts, true).expect("bench config");
        let epochs = if quick() {
            5
        } else if h == 512 {
            20
        } else {
            200
        };
        let (one, two) = bench::scaling(&cfg, 2, epochs).expect("scaling runs");
        println!(
            "scaling (dlg, fused, hidden {h}): 1 run {one:.1} epochs/s, 2 runs at once {two:.1} epochs/s in all = {:.2}x",
            two / one
        );
    }
    println!();
    divan::main();
}

fn trainer(game: &str, hidden: usize, fused: bool) -> Trainer {
    let opts = options(&[game], vec![fused]);
    let cfg = bench::bench_config(game, hidden, &opts, fused).expect("bench config");
    let mut t = Trainer::new(&cfg).expect("trainer");
    for _ in 0..3 {
        t.train_epoch().expect("warm-up epoch");
    }
    t
}

#[divan::bench(args = HIDDEN, sample_count = 10, sample_size = 3)]
fn dlg_epoch_fused(bencher: divan::Bencher, hidden: usize) {
    let mut t = trainer("dlg", hidden, true);
    bencher.bench_local(|| t.train_epoch().expect("epoch"));
}

#[divan::bench(args = HIDDEN, sample_count = 10, sample_size = 3)]
fn dlg_epoch_tensor_ops(bencher: divan::Bencher, hidden: usize) {
    let mut t = trainer("dlg", hidden, false);
    bencher.bench_local(|| t.train_epoch().expect("epoch"));
}

#[divan::bench(args = HIDDEN, sample_count = 10, sample_size = 3)]
fn waiting_epoch_fused(bencher: divan::Bencher, hidden: usize) {
    let mut t = trainer("waiting", hidden, true);
    bencher.bench_local(|| t.train_epoch().expect("epoch"));
}

/// The peak floor's product (`model::packed::PeakProduct`, 1024^3 with prepacked panels): its
/// best time is the floor's rate.
#[divan::bench(sample_count = 10, sample_size = 1)]
fn peak_product(bencher: divan::Bencher) {
    let p = dlg_analyze::model::packed::PeakProduct::new(1024, 96);
    bencher
        .counter(divan::counter::ItemsCount::new(p.flops() as u64))
        .bench_local(|| p.run());
}
