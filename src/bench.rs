//! Speed of one full DIAL training epoch against the machine's own matrix-multiply speed,
//! measured in the same run (shared machines are noisy, so only ratios are comparable).
//! Used by `dlg-analyze bench` and `cargo bench --bench epoch`.
//!
//! Two floors, each the time the epoch's product FLOPs ([`epoch_flops`]) take at a measured
//! rate: the shape-matched one, at the rate of candle matmuls of the model's main shape
//! (which repack their operands at every call, so a fused epoch can beat it), and the peak
//! one, at the best rate of the model's own microkernel on a large square product with a
//! prepacked operand (`model::packed::PeakProduct`): a real floor, which no epoch can beat.
//! Both are timed between the epochs' slices (`benches/NOTES.md` entry 12).
//!
//! Every time is taken twice: wall clock, and the CPU time of the measuring thread (runs are
//! single-threaded). On a machine shared with other work the wall clock also counts the time
//! the thread waited for a core; its CPU time does not, so the CPU columns stay comparable
//! between a busy and an idle machine (memory-bandwidth contention still shows in both).

use std::time::Instant;

use candle_core::{DType, Device, Tensor};

use crate::config::Config;
use crate::error::Result;
use crate::learn::Trainer;
use crate::model::RnnKind;

/// One row of the bench table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    pub game: String,
    /// `fused` (the kernels of `model::fused`) or `tensor-ops` (the plain candle version).
    pub kernels: String,
    pub rnn: String,
    pub hidden: usize,
    pub batch: usize,
    pub ms_per_epoch: f64,
    /// Multiply-add FLOPs of the epoch's matrix products (forward, target, backward).
    pub gflop_per_epoch: f64,
    /// Time the same FLOPs take as plain matrix multiplies of the model's main shape.
    pub floor_ms: f64,
    pub ratio: f64,
    pub mean_steps: f64,
    /// The same three from the thread's CPU time.
    pub cpu_ms_per_epoch: f64,
    pub cpu_floor_ms: f64,
    pub cpu_ratio: f64,
    /// The SIMD path of the kernels and products (`model::kernels`).
    pub simd: String,
    /// The microkernel's best rate on the peak product (wall clock), GFLOP/s.
    pub peak_gflops: f64,
    /// Time the epoch's FLOPs take at that rate, and the epoch's time over it.
    pub peak_floor_ms: f64,
    pub peak_ratio: f64,
    /// The same two from the thread's CPU time (the best CPU time of the peak product).
    pub cpu_peak_floor_ms: f64,
    pub cpu_peak_ratio: f64,
}

/// Side of the peak product, columns per microkernel sweep (a multiple of the kernel's 6
/// columns, near a step's 64 rows), and products timed after each slice of epochs.
const PEAK_SIZE: usize = 1024;
const PEAK_BLOCK: usize = 96;
const PEAK_REPS: usize = 2;

/// The best (wall, CPU) times of the peak product, timed between the epochs.
struct Peak {
    product: crate::model::packed::PeakProduct,
    best: (f64, f64),
}

impl Peak {
    fn new() -> Self {
        let product = crate::model::packed::PeakProduct::new(PEAK_SIZE, PEAK_BLOCK);
        std::hint::black_box(product.run());
        Self {
            product,
            best: (f64::INFINITY, f64::INFINITY),
        }
    }

    fn measure(&mut self) {
        for _ in 0..PEAK_REPS {
            let clock = Stopwatch::start();
            std::hint::black_box(self.product.run());
            let (wall, cpu) = clock.elapsed();
            self.best = (self.best.0.min(wall), self.best.1.min(cpu));
        }
    }

    /// GFLOP/s of the best wall-clock and the best CPU time.
    fn rates(&self) -> (f64, f64) {
        let g = self.product.flops() / 1e9;
        (g / self.best.0, g / self.best.1)
    }
}

/// CPU time consumed by the calling thread, in seconds.
pub fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant libc knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// A wall-clock and a thread-CPU stopwatch started together.
struct Stopwatch {
    wall: Instant,
    cpu: f64,
}

impl Stopwatch {
    fn start() -> Self {
        Self {
            wall: Instant::now(),
            cpu: thread_cpu_seconds(),
        }
    }

    /// (wall seconds, CPU seconds) since the start.
    fn elapsed(&self) -> (f64, f64) {
        (
            self.wall.elapsed().as_secs_f64(),
            thread_cpu_seconds() - self.cpu,
        )
    }
}

/// Matrix-product FLOPs of one epoch of `mean_steps` steps over `rows` rows (a multiply-add
/// counts two): per step the online network's forward, the target network's forward and the
/// online network's backward, whose input and weight gradients are each a product of the
/// forward's shapes, so `4 x` [`step_flops`].
pub fn epoch_flops(
    cfg: &Config,
    mean_steps: f64,
    rows: usize,
    n_actions: usize,
    comm_bits: usize,
) -> f64 {
    4.0 * mean_steps * step_flops(cfg, rows, n_actions, comm_bits)
}

/// Matrix-product FLOPs of one forward step over `rows` rows: per layer the input and
/// recurrent projections (`[rows, h] x [h, gates h]` each), the head's two layers and the
/// message's embedding (`2 rows (L 2 g h^2 + h^2 + h (actions + bits) + bits h)`).
pub fn step_flops(cfg: &Config, rows: usize, n_actions: usize, comm_bits: usize) -> f64 {
    let h = cfg.model.hidden as f64;
    let gates = match cfg.model.rnn {
        RnnKind::Lstm => 4.0,
        RnnKind::Gru => 3.0,
    };
    let r = rows as f64;
    let rnn = cfg.model.layers as f64 * 2.0 * r * (h * gates * h + h * gates * h);
    let head = 2.0 * r * (h * h + h * (n_actions + comm_bits) as f64);
    let msg = 2.0 * r * comm_bits as f64 * h;
    rnn + head + msg
}

/// Plain `[rows, h] x [h, out]` matmuls, the model's dominant product, timed in slices
/// between the epochs so that the floor sees the machine state the epochs saw.
struct Floor {
    a: Tensor,
    b: Tensor,
    gflop: f64,
    wall: f64,
    cpu: f64,
}

impl Floor {
    fn new(rows: usize, h: usize, out: usize) -> Result<Self> {
        let dev = Device::Cpu;
        let a = Tensor::ones((rows, h), DType::F32, &dev)?;
        let b = Tensor::ones((h, out), DType::F32, &dev)?;
        for _ in 0..3 {
            a.matmul(&b)?;
        }
        Ok(Self {
            a,
            b,
            gflop: 0.0,
            wall: 0.0,
            cpu: 0.0,
        })
    }

    /// Multiply for at least `seconds` more.
    fn measure(&mut self, seconds: f64) -> Result<()> {
        let (rows, h) = self.a.dims2()?;
        let out = self.b.dim(1)?;
        let clock = Stopwatch::start();
        let mut reps = 0u64;
        while clock.wall.elapsed().as_secs_f64() < seconds {
            self.a.matmul(&self.b)?;
            reps += 1;
        }
        let (wall, cpu) = clock.elapsed();
        self.gflop += 2.0 * rows as f64 * h as f64 * out as f64 * reps as f64 / 1e9;
        self.wall += wall;
        self.cpu += cpu;
        Ok(())
    }

    /// GFLOP/s per wall-clock second and per CPU second of the thread.
    fn rates(&self) -> (f64, f64) {
        (self.gflop / self.wall, self.gflop / self.cpu)
    }
}

/// Time `epochs` training epochs of `cfg` after `warmup` epochs. The epochs run in five
/// slices with a tenth of a second of the floor's matmuls and the peak products after each,
/// then an untimed epoch (a machine whose speed
/// drifts then gives the epochs and the floor the same mix of its states).
pub fn bench_epoch(cfg: &Config, warmup: usize, epochs: usize) -> Result<BenchRow> {
    let mut trainer = Trainer::new(cfg)?;
    for _ in 0..warmup {
        trainer.train_epoch()?;
    }
    let q = &trainer.qnet_cfg;
    let rows = q.n_agents * cfg.batch;
    let (n_actions, comm_bits) = (q.n_actions, q.comm_bits);
    let gates = match cfg.model.rnn {
        RnnKind::Lstm => 4,
        RnnKind::Gru => 3,
    };
    let mut floor = Floor::new(rows, cfg.model.hidden, gates * cfg.model.hidden)?;
    let mut peak = Peak::new();
    const SLICES: usize = 5;
    let (mut steps, mut wall, mut cpu) = (0usize, 0.0, 0.0);
    for slice in 0..SLICES {
        let n = epochs * (slice + 1) / SLICES - epochs * slice / SLICES;
        let clock = Stopwatch::start();
        for _ in 0..n {
            steps += trainer.train_epoch()?.steps;
        }
        let (w, c) = clock.elapsed();
        (wall, cpu) = (wall + w, cpu + c);
        floor.measure(0.1)?;
        peak.measure();
        // The peak product's 8 MiB of operands evict the network from the caches; one
        // untimed epoch brings it back, so that the next slice does not pay for the floor.
        trainer.train_epoch()?;
    }
    let ms = wall * 1e3 / epochs as f64;
    let cpu_ms = cpu * 1e3 / epochs as f64;
    let mean_steps = steps as f64 / epochs as f64;
    let flops = epoch_flops(cfg, mean_steps, rows, n_actions, comm_bits);
    let (rate, cpu_rate) = floor.rates();
    let floor_ms = flops / (rate * 1e9) * 1e3;
    let cpu_floor_ms = flops / (cpu_rate * 1e9) * 1e3;
    let (peak_rate, cpu_peak_rate) = peak.rates();
    let peak_floor_ms = flops / (peak_rate * 1e9) * 1e3;
    let cpu_peak_floor_ms = flops / (cpu_peak_rate * 1e9) * 1e3;
    Ok(BenchRow {
        game: cfg.game.name().to_string(),
        kernels: kernels_name(cfg.model.fused).to_string(),
        rnn: format!("{:?}", cfg.model.rnn).to_lowercase(),
        hidden: cfg.model.hidden,
        batch: cfg.batch,
        ms_per_epoch: ms,
        gflop_per_epoch: flops / 1e9,
        floor_ms,
        ratio: ms / floor_ms,
        mean_steps,
        cpu_ms_per_epoch: cpu_ms,
        cpu_floor_ms,
        cpu_ratio: cpu_ms / cpu_floor_ms,
        simd: crate::model::kernels::selected().name().to_string(),
        peak_gflops: peak_rate,
        peak_floor_ms,
        peak_ratio: ms / peak_floor_ms,
        cpu_peak_floor_ms,
        cpu_peak_ratio: cpu_ms / cpu_peak_floor_ms,
    })
}

/// The two implementations of a network step that `bench --kernels` compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StepKernels {
    /// The kernels of `model::fused` (`model.fused = true`).
    Fused,
    /// Plain candle tensor ops.
    TensorOps,
}

impl StepKernels {
    /// The `model.fused` setting of the choice.
    pub fn fused(self) -> bool {
        self == Self::Fused
    }
}

fn kernels_name(fused: bool) -> &'static str {
    if fused {
        "fused"
    } else {
        "tensor-ops"
    }
}

/// What to time: every game x hidden size x kernel choice.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub games: Vec<String>,
    pub hidden: Vec<usize>,
    pub rnn: RnnKind,
    /// Recurrent layers (1 for the table of `benches/NOTES.md`; the switch riddle's net has 2).
    pub layers: usize,
    pub batch: usize,
    pub epochs: usize,
    /// `true` = fused kernels, `false` = tensor ops; both for a before/after table.
    pub kernels: Vec<bool>,
}

/// The config of one bench cell: the named analysis with the bench's shape.
pub fn bench_config(game: &str, hidden: usize, opts: &BenchOptions, fused: bool) -> Result<Config> {
    let (_, mut cfg) = crate::analyses::load(game)?;
    cfg.model.hidden = hidden;
    cfg.model.rnn = opts.rnn;
    cfg.model.layers = opts.layers;
    cfg.model.fused = fused;
    cfg.batch = opts.batch;
    cfg.validate()?;
    Ok(cfg)
}

/// Time every cell of `opts`; `on_row` sees each row as it is measured.
pub fn bench_table(
    opts: &BenchOptions,
    on_row: &mut dyn FnMut(&BenchRow),
) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for g in &opts.games {
        for &h in &opts.hidden {
            for &fused in &opts.kernels {
                let row = bench_epoch(&bench_config(g, h, opts, fused)?, 3, opts.epochs)?;
                on_row(&row);
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// Throughput of independent runs on `workers` threads at once (each run single-threaded, as
/// seeds run in a sweep) and of one run alone, in epochs/s (the mean of two timings each).
/// Perfect scaling gives `workers` times the one run's.
pub fn scaling(cfg: &Config, workers: usize, epochs: usize) -> Result<(f64, f64)> {
    let run = |n: usize| -> Result<f64> {
        let start = Instant::now();
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..n)
                .map(|i| {
                    let mut c = cfg.clone();
                    c.seed = c.seed.wrapping_add(i as u64);
                    scope.spawn(move || -> Result<()> {
                        let mut t = Trainer::new(&c)?;
                        for _ in 0..epochs {
                            t.train_epoch()?;
                        }
                        Ok(())
                    })
                })
                .collect();
            handles
                .into_iter()
                .try_for_each(|h| h.join().expect("bench thread"))
        })?;
        Ok((n * epochs) as f64 / start.elapsed().as_secs_f64())
    };
    // Alternated, twice each, so that a drift of the machine's speed falls on both.
    let (mut one, mut many) = (0.0, 0.0);
    for _ in 0..2 {
        one += run(1)? / 2.0;
        many += run(workers)? / 2.0;
    }
    Ok((one, many))
}

/// The bench table as Markdown.
pub fn markdown(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "| game | kernels | rnn | hidden | batch | steps/epoch | ms/epoch | GFLOP/epoch | FLOP-floor ms | ratio | peak GFLOP/s | peak-floor ms | peak ratio | CPU ms/epoch | CPU FLOP-floor ms | CPU ratio | CPU peak-floor ms | CPU peak ratio | simd |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.2} | {:.3} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} |\n",
            r.game,
            r.kernels,
            r.rnn,
            r.hidden,
            r.batch,
            r.mean_steps,
            r.ms_per_epoch,
            r.gflop_per_epoch,
            r.floor_ms,
            r.ratio,
            r.peak_gflops,
            r.peak_floor_ms,
            r.peak_ratio,
            r.cpu_ms_per_epoch,
            r.cpu_floor_ms,
            r.cpu_ratio,
            r.cpu_peak_floor_ms,
            r.cpu_peak_ratio,
            r.simd
        );
    }
    s
}
