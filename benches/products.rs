//! `cargo bench --bench products`: the step's products with a weight, gemm (which packs the
//! weight at every call) against the weight's panels (`model::packed`, packed once per
//! update), and the packing, at the LSTM weights' shapes of hidden 128, 256 and 512
//! (64 rows: batch 32, two agents). One thread, as runs use. Compare within a run.

use dlg_analyze::model::packed::PackCache;
use rand::{Rng as _, SeedableRng};

fn main() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    divan::main();
}

const SHAPES: [(usize, usize, usize); 3] = [(64, 128, 512), (64, 256, 1024), (64, 512, 2048)];

struct Case {
    rows: usize,
    inp: usize,
    out: usize,
    w: Vec<f32>,
    x: Vec<f32>,
    dy: Vec<f32>,
}

fn case(i: usize) -> Case {
    let (rows, inp, out) = SHAPES[i];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i as u64);
    let mut v = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    Case {
        rows,
        inp,
        out,
        w: v(inp * out),
        x: v(rows * inp),
        dy: v(rows * out),
    }
}

/// The weight as an immutable tensor (panels made once).
fn frozen(c: &Case) -> candle_core::Tensor {
    candle_core::Tensor::from_slice(&c.w, (c.inp, c.out), &candle_core::Device::Cpu)
        .expect("weight")
}

/// gemm's `a b` as `model::step` calls it (row-major `[m, n]`).
fn gemm_product(
    m: usize,
    n: usize,
    k: usize,
    (a, a_rs, a_cs): (&[f32], usize, usize),
    (b, b_rs, b_cs): (&[f32], usize, usize),
) -> Vec<f32> {
    let mut dst = vec![0.0f32; m * n];
    // SAFETY: the operands hold every element their strides address.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    dst
}

/// `x w` through gemm.
#[divan::bench(args = [0, 1, 2])]
fn forward_gemm(bencher: divan::Bencher, i: usize) {
    let c = case(i);
    bencher.bench(|| gemm_product(c.rows, c.out, c.inp, (&c.x, c.inp, 1), (&c.w, c.out, 1)));
}

/// `x w` over the weight's panels (made before the timing).
#[divan::bench(args = [0, 1, 2])]
fn forward_panels(bencher: divan::Bencher, i: usize) {
    let c = case(i);
    let cache = PackCache::new(&frozen(&c));
    let shape = (c.inp, c.out);
    cache
        .forward(&c.w, shape, &c.x, c.inp, c.rows)
        .expect("AVX-512");
    bencher.bench(|| cache.forward(&c.w, shape, &c.x, c.inp, c.rows));
}

/// `dy w^T` through gemm, as `(w dy^T)^T` (the step's form for these weights).
#[divan::bench(args = [0, 1, 2])]
fn input_grad_gemm(bencher: divan::Bencher, i: usize) {
    let c = case(i);
    bencher.bench(|| gemm_product(c.inp, c.rows, c.out, (&c.w, c.out, 1), (&c.dy, 1, c.out)));
}

/// `dy w^T` over the panels of `w`. Beyond `packed::BACKWARD_MAX` (hidden 512) there are
/// no panels and this times only the refusal: the step then calls gemm.
#[divan::bench(args = [0, 1, 2])]
fn input_grad_panels(bencher: divan::Bencher, i: usize) {
    let c = case(i);
    let cache = PackCache::new(&frozen(&c));
    let shape = (c.inp, c.out);
    cache.input_grad(&c.w, shape, &c.dy, c.rows, true);
    bencher.bench(|| cache.input_grad(&c.w, shape, &c.dy, c.rows, true));
}

/// Both products right after an update (`weight_changed`): both orientations packed again
/// (in their old allocations), then multiplied. Minus `forward_panels` and
/// `input_grad_panels`, the cost of packing once per update.
#[divan::bench(args = [0, 1, 2])]
fn update_then_products(bencher: divan::Bencher, i: usize) {
    let c = case(i);
    let shape = (c.inp, c.out);
    let var = candle_core::Var::from_slice(&c.w, (c.inp, c.out), &candle_core::Device::Cpu)
        .expect("weight");
    let cache = PackCache::new(var.as_tensor());
    bencher.bench(|| {
        dlg_analyze::model::packed::weight_changed(var.as_tensor());
        cache.forward(&c.w, shape, &c.x, c.inp, c.rows);
        cache.input_grad(&c.w, shape, &c.dy, c.rows, true);
    });
}
