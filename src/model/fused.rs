//! The CPU kernels of the whole-network step (`model::step`, `benches/NOTES.md` entry 4): per-agent
//! batch normalisation, the bias add and ReLU, the summed embeddings, the LSTM layer step
//! (both batch norms, their sum, the gates and the cell batch norm: `LstmStep`) and the GRU
//! cell, each with its hand-written backward, over contiguous host buffers. They replace a
//! dozen small tensor ops per layer (and the block-averaging matrix products that made batch
//! norm cost more FLOPs than the cell). `tests/fused.rs` checks the step over these kernels
//! against the tensor-op version of the same network, outputs and every gradient.
//!
//! The kernels' loops are compiled several times (`model::kernels::kernel!`): for AVX-512,
//! for AVX2 and for the baseline, and the widest the machine has runs, or the one
//! `DLG_ANALYZE_KERNELS` forces. Rust neither reassociates nor contracts floating-point
//! operations, so every version gives the same bits.
//!
//! Weight gradients are deferred ([`WeightTape`]): per step, candle would form `x^T dy`, a
//! zero-filled gradient buffer and a sum for every weight; instead each backward step records
//! `(x, dy)` and the weight gradient of the whole episode is one product over the records
//! (`[in, T rows] x [T rows, out]`; `model::packed` packs them straight into its operands
//! where it can, else they are stacked for gemm).
//!
//! The GEMM call itself (`gemm_product` over `Operand`s) is here too: the step, the
//! deferred weight gradients and `model::packed` all use it, and the modules of the step form
//! layers (`kernels`, then `fused`, `packed`, `step`), none reading a higher one.
//!
//! Layout: rows are agent-major, `[groups * trials, features]`, contiguous; statistics of
//! batch norm are per group (agent), as in `layers::BatchNorm`.

use std::sync::Mutex;

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, Layout, Storage, Tensor, WithDType};
use num_traits::Float;

use super::kernels::kernel;

type CResult<T> = candle_core::Result<T>;

/// The element types the kernels run on (f32 in training, f64 in the gradient checks).
pub(crate) trait Elem: Float + num_traits::NumAssign + WithDType {
    #[inline(always)]
    fn sigmoid(x: Self) -> Self {
        Self::one() / (Self::one() + Self::exp_fast(-x))
    }
    /// `tanh` through `exp` (glibc's `tanhf` is several times slower than `expf`).
    #[inline(always)]
    fn tanh_fast(x: Self) -> Self {
        let e = Self::exp_fast(-(x + x).abs());
        let t = (Self::one() - e) / (Self::one() + e);
        if x < Self::zero() {
            -t
        } else {
            t
        }
    }
    fn exp_fast(x: Self) -> Self;
    /// `v` as f32 values, if `Self` is f32 (for the f32-only products of `model::packed`).
    fn as_f32s(v: &[Self]) -> Option<&[f32]>;
    /// An f32 result of those products as values of `Self` (f32 only).
    fn from_f32s(v: Vec<f32>) -> Vec<Self>;
}

impl Elem for f32 {
    fn as_f32s(v: &[f32]) -> Option<&[f32]> {
        Some(v)
    }

    fn from_f32s(v: Vec<f32>) -> Vec<f32> {
        v
    }

    /// Cephes' `expf` (range reduction by ln 2, degree-5 polynomial): within about 2 ulp of
    /// the correctly rounded value, and branch-free so that the loops vectorise.
    #[inline(always)]
    fn exp_fast(x: f32) -> f32 {
        const LOG2E: f32 = std::f32::consts::LOG2_E;
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        // Round to nearest by adding and subtracting 1.5 * 2^23 (vectorises, unlike floorf).
        const ROUND: f32 = 12_582_912.0;
        let x = x.clamp(-87.0, 88.0);
        let t = x * LOG2E + ROUND;
        let n = t - ROUND;
        let r = x - n * LN2_HI - n * LN2_LO;
        let mut p = 1.987_569_1e-4f32;
        p = p * r + 1.398_199_9e-3;
        p = p * r + 8.333_452e-3;
        p = p * r + 4.166_579_6e-2;
        p = p * r + 1.666_666_5e-1;
        p = p * r + 0.5;
        let y = p * r * r + r + 1.0;
        // 2^n from the integer n held in the low mantissa bits of `t` (an `as i32` cast
        // saturates, which is a branch per element and kept the loops scalar).
        let n_int = t.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
        y * f32::from_bits(((n_int + 127) as u32) << 23)
    }
}

impl Elem for f64 {
    #[inline(always)]
    fn exp_fast(x: f64) -> f64 {
        x.exp()
    }

    fn as_f32s(_: &[f64]) -> Option<&[f32]> {
        None
    }

    fn from_f32s(_: Vec<f32>) -> Vec<f64> {
        unreachable!("f64 values are never f32 (as_f32s gives None)")
    }
}

/// The contiguous slice a layout describes.
pub(crate) fn view<'a, T>(data: &'a [T], layout: &Layout, op: &str) -> CResult<&'a [T]> {
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: input must be contiguous"),
    }
}

kernel! {
/// Per-group, per-feature mean and 1/sqrt(var + eps) of `x` `[rows, f]` (biased variance, as
/// Torch normalises in training mode). Returns `(mean, inv_std)`, each `[groups * f]`.
pub(crate) fn group_stats<T: Elem>(x: &[T], f: usize, groups: usize, eps: f64) -> (Vec<T>, Vec<T>) {
    let rows = x.len() / f;
    let n = rows / groups;
    let nt = T::from(n).expect("row count");
    let eps = T::from(eps).expect("eps");
    let mut mean = vec![T::zero(); groups * f];
    let mut inv = vec![T::zero(); groups * f];
    for g in 0..groups {
        let m = &mut mean[g * f..(g + 1) * f];
        let block = &x[g * n * f..(g + 1) * n * f];
        for row in block.chunks_exact(f) {
            for (mj, &xj) in m.iter_mut().zip(row) {
                *mj += xj;
            }
        }
        m.iter_mut().for_each(|v| *v /= nt);
        let v = &mut inv[g * f..(g + 1) * f];
        for row in block.chunks_exact(f) {
            for ((vj, &xj), &mj) in v.iter_mut().zip(row).zip(m.iter()) {
                let d = xj - mj;
                *vj += d * d;
            }
        }
        v.iter_mut()
            .for_each(|s| *s = T::one() / (*s / nt + eps).sqrt());
    }
    (mean, inv)
}
}

kernel! {
/// `y = gamma * xhat + beta` into `out`, `gb = [gamma; beta]` (`2 f`), with the statistics
/// `(mean, inv)` of [`group_stats`].
pub(crate) fn bn_forward<T: Elem>(
    x: &[T],
    gb: &[T],
    stats: (&[T], &[T]),
    f: usize,
    groups: usize,
    out: &mut [T],
) {
    let (mean, inv) = stats;
    let n = x.len() / f / groups;
    let (gamma, beta) = gb.split_at(f);
    for (r, (row, o)) in x.chunks_exact(f).zip(out.chunks_exact_mut(f)).enumerate() {
        let g = r / n;
        let (m, s) = (&mean[g * f..(g + 1) * f], &inv[g * f..(g + 1) * f]);
        // Zipped, not indexed: bounds checks kept the indexed loop scalar.
        let cols = o
            .iter_mut()
            .zip(row)
            .zip(m.iter().zip(s))
            .zip(gamma.iter().zip(beta));
        for (((oj, &xj), (&mj, &sj)), (&gj, &bj)) in cols {
            *oj = gj * (xj - mj) * sj + bj;
        }
    }
}
}

/// Per-group batch norm of `x` `[rows, f]` into a new vector, with `gb = [gamma; beta]`:
/// [`group_stats`], then [`bn_forward`]. Returns the output and the statistics (which the
/// backward reads).
pub(crate) fn batch_norm_forward<T: Elem>(
    x: &[T],
    gb: &[T],
    f: usize,
    groups: usize,
    eps: f64,
) -> (Vec<T>, (Vec<T>, Vec<T>)) {
    let mut out = vec![T::zero(); x.len()];
    let stats = group_stats(x, f, groups, eps);
    bn_forward(x, gb, (&stats.0, &stats.1), f, groups, &mut out);
    (out, stats)
}

kernel! {
/// Backward of [`bn_forward`]: from `dy` (`[rows, f]`) the input gradient, appended to `dx`,
/// and `[dgamma; dbeta]` added into `dgb` (`2 f`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn bn_backward<T: Elem>(
    dy: &[T],
    x: &[T],
    gb: &[T],
    stats: (&[T], &[T]),
    f: usize,
    groups: usize,
    dx: &mut Vec<T>,
    dgb: &mut [T],
) {
    let (mean, inv) = stats;
    let n = x.len() / f / groups;
    let nt = T::from(n).expect("row count");
    let gamma = &gb[..f];
    let (dgamma, dbeta) = dgb.split_at_mut(f);
    let mut sum_d = vec![T::zero(); f];
    let mut sum_dx = vec![T::zero(); f];
    let mut scale = vec![T::zero(); f];
    // Each output row is made in `row` and appended: no zero-filled `[rows, f]` first.
    let mut row = vec![T::zero(); f];
    dx.reserve(x.len());
    for g in 0..groups {
        let (m, s) = (&mean[g * f..(g + 1) * f], &inv[g * f..(g + 1) * f]);
        let span = g * n * f..(g + 1) * n * f;
        sum_d.fill(T::zero());
        sum_dx.fill(T::zero());
        // Per feature: sums of dxhat and of dxhat * xhat over the group's rows, and the
        // parameters' gradients, in one pass over each row.
        for (dyr, xr) in dy[span.clone()]
            .chunks_exact(f)
            .zip(x[span.clone()].chunks_exact(f))
        {
            let stats = m.iter().zip(s).zip(gamma);
            let sums = sum_d.iter_mut().zip(sum_dx.iter_mut());
            let grads = dgamma.iter_mut().zip(dbeta.iter_mut());
            let cols = dyr.iter().zip(xr).zip(stats).zip(sums.zip(grads));
            for (((&dyj, &xj), ((&mj, &sj), &gj)), ((sd, sx), (dg, db))) in cols {
                let xh = (xj - mj) * sj;
                let d = dyj * gj;
                *db += dyj;
                *dg += dyj * xh;
                *sd += d;
                *sx += d * xh;
            }
        }
        // `s / n` once per feature: the same value the per-element `s / n * (..)` divides out.
        for (k, &sj) in scale.iter_mut().zip(s) {
            *k = sj / nt;
        }
        let rows = dy[span.clone()]
            .chunks_exact(f)
            .zip(x[span].chunks_exact(f));
        for (dyr, xr) in rows {
            let stats = m.iter().zip(s).zip(gamma.iter().zip(&scale));
            let sums = sum_d.iter().zip(&sum_dx);
            let cols = row.iter_mut().zip(dyr.iter().zip(xr)).zip(stats).zip(sums);
            for (((dxj, (&dyj, &xj)), ((&mj, &sj), (&gj, &kj))), (&sd, &sx)) in cols {
                let xhat = (xj - mj) * sj;
                let d = dyj * gj;
                *dxj = kj * (nt * d - sd - xhat * sx);
            }
            dx.extend_from_slice(&row);
        }
    }
}
}

// ---------------------------------------------------------------------------------------------
// Batch normalisation

/// `d <- d * ((1 - s) * s)`: candle-nn's sigmoid backward from its output `s`.
pub(crate) fn through_sigmoid<T: Elem>(d: &mut [T], s: &[T]) {
    for (dv, &sv) in d.iter_mut().zip(s) {
        *dv *= (T::one() - sv) * sv;
    }
}

/// candle-nn's sigmoid, operation for operation (`1 / (exp(-x) + 1)`, the library `exp`), so
/// that the fused message path gives the bits of the unfused one.
pub(crate) fn sigmoid_exact<T: Elem>(x: &[T]) -> Vec<T> {
    x.iter()
        .map(|&v| T::one() / ((-v).exp() + T::one()))
        .collect()
}

kernel! {
/// The sum over the rows of `x` `[rows, f]`, row after row from zero.
pub(crate) fn column_sum<T: Elem>(x: &[T], f: usize) -> Vec<T> {
    let mut out = vec![T::zero(); f];
    for row in x.chunks_exact(f) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
    out
}
}

// ---------------------------------------------------------------------------------------------
// Linear maps with deferred weight gradients

/// Records made by the backward passes of ops whose parameter gradients are formed later, at
/// `QNet::backward` ([`WeightTape`], [`ParamTape`]): a list behind a lock, as the ops only
/// hold `&self`.
pub struct Tape<R>(Mutex<Vec<R>>);

impl<R> Default for Tape<R> {
    fn default() -> Self {
        Self(Mutex::new(Vec::new()))
    }
}

impl<R> Tape<R> {
    pub(crate) fn entries(&self) -> std::sync::MutexGuard<'_, Vec<R>> {
        // A poisoned lock only means another thread panicked mid-push; the data is still a list.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn is_empty(&self) -> bool {
        self.entries().is_empty()
    }

    /// Drop the records without forming the gradient (a backward pass that only needs the
    /// gradients at the messages).
    pub fn clear(&self) {
        self.entries().clear();
    }

    /// An error if an earlier backward pass left records that were never collected: its
    /// gradients would silently be missing or mixed into the next pass's.
    pub(crate) fn check_collected(&self) -> CResult<()> {
        if !self.is_empty() {
            candle_core::bail!(
                "parameter gradients of an earlier backward pass were never collected \
                 (use QNet::backward or QNet::backward_inputs instead of Tensor::backward)"
            )
        }
        Ok(())
    }
}

/// Add `g` to the gradient of `p` in `grads`.
fn add_grad(grads: &mut GradStore, p: &Tensor, g: Tensor) -> CResult<()> {
    let g = match grads.remove(p) {
        Some(prev) => (prev + g)?,
        None => g,
    };
    grads.insert(p, g);
    Ok(())
}

/// The `(x, dy)` pairs of one weight matrix's uses, recorded during a backward pass.
pub type WeightTape = Tape<(Tensor, Tensor)>;

impl WeightTape {
    /// Add `sum_t x_t^T dy_t`, computed as one product, to the gradient of `w` in `grads`;
    /// empties the tape. `from_records` computes it from the records themselves where it can
    /// (`model::packed::tape_weight_grad`, a higher layer); else gemm multiplies the stacked
    /// records.
    pub fn collect(
        &self,
        w: &Tensor,
        grads: &mut GradStore,
        from_records: impl FnOnce(&[Tensor], &[Tensor]) -> CResult<Option<Tensor>>,
    ) -> CResult<()> {
        let entries = std::mem::take(&mut *self.entries());
        if entries.is_empty() {
            return Ok(());
        }
        let (xs, dys): (Vec<Tensor>, Vec<Tensor>) = entries.into_iter().unzip();
        let dw = match from_records(&xs, &dys)? {
            Some(dw) => dw,
            None => {
                let (x, dy) = (Tensor::cat(&xs, 0)?, Tensor::cat(&dys, 0)?);
                match x.dtype() {
                    candle_core::DType::F64 => x_t_dy::<f64>(&x, &dy)?,
                    _ => x_t_dy::<f32>(&x, &dy)?,
                }
            }
        };
        add_grad(grads, w, dw)
    }
}

/// The CPU storage of a tensor.
pub(crate) fn cpu(s: &Storage) -> CResult<&CpuStorage> {
    match s {
        Storage::Cpu(s) => Ok(s),
        _ => candle_core::bail!("network step: CPU tensors only"),
    }
}

/// A matrix operand: values, and the strides of a row and of a column.
pub(crate) type Operand<'a, T> = (&'a [T], usize, usize);

/// `a b` (`[m, k] x [k, n]`) as a new row-major `[m, n]`, through gemm with the arguments
/// candle's CPU matmul passes it (so the bits of `Tensor::matmul`, on the widest path; a
/// forced narrower one rounds differently, `model::kernels`), into a buffer that is not
/// zero-filled first.
pub(crate) fn gemm_product<T: Elem>(
    m: usize,
    n: usize,
    k: usize,
    a: Operand<T>,
    b: Operand<T>,
) -> Vec<T> {
    let last = |(v, rs, cs): Operand<T>, rows: usize, cols: usize| {
        assert!(
            rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < v.len(),
            "network step: operand out of bounds"
        );
    };
    last(a, m, k);
    last(b, k, n);
    let mut dst = Vec::with_capacity(m * n);
    if m * n == 0 {
        return dst;
    }
    let parallelism = match candle_core::utils::get_num_threads() {
        1 => gemm::Parallelism::None,
        t => gemm::Parallelism::Rayon(t),
    };
    // SAFETY: both operands are in bounds (checked above); `dst` has room for `m * n` values,
    // and gemm writes every one of them (`read_dst = false`) before the length is set.
    unsafe {
        super::kernels::gemm(
            super::kernels::selected(),
            super::kernels::GemmArgs {
                m,
                n,
                k,
                dst: dst.as_mut_ptr(),
                dst_cs: 1,
                dst_rs: n as isize,
                lhs: a.0.as_ptr(),
                lhs_cs: a.2 as isize,
                lhs_rs: a.1 as isize,
                rhs: b.0.as_ptr(),
                rhs_cs: b.2 as isize,
                rhs_rs: b.1 as isize,
                parallelism,
            },
        );
        dst.set_len(m * n);
    }
    dst
}

/// `f(values, row stride, column stride)` of a 2-D parameter tensor.
pub(crate) fn with_matrix<T: Elem, R>(w: &Tensor, f: impl FnOnce(Operand<T>) -> R) -> CResult<R> {
    let (guard, layout) = w.storage_and_layout();
    let values = T::cpu_storage_as_slice(cpu(&guard)?)?;
    let (rs, cs) = (layout.stride()[0], layout.stride()[1]);
    Ok(f((&values[layout.start_offset()..], rs, cs)))
}

/// `x^T dy` for contiguous `x` `[n, in]` and `dy` `[n, out]`: gemm with the arguments of
/// candle's `x.t().matmul(dy)` (so its bits), into a buffer that is not zero-filled first.
fn x_t_dy<T: Elem>(x: &Tensor, dy: &Tensor) -> CResult<Tensor> {
    let ((n, inp), out) = (x.dims2()?, dy.dim(1)?);
    let dw = with_matrix::<T, _>(x, |(xv, x_rs, x_cs)| {
        with_matrix::<T, _>(dy, |dyv| gemm_product(inp, out, n, (xv, x_cs, x_rs), dyv))
    })??;
    Tensor::from_vec(dw, (inp, out), x.device())
}

/// Weights of at least this many elements get their input gradient as `(w dy^T)^T`: candle's
/// GEMM multiplies by the transposed view `w^T` at about half its rate, and `w` itself is
/// contiguous. For a small one the copy of the transposed result costs more than that saves
/// (`benches/NOTES.md` entry 6).
pub(crate) const TRANSPOSED_DX_MIN: usize = 128 * 512;

kernel! {
/// `y += b` on every row of `y` `[rows, f]`, then (`relu`) candle's ReLU, `max(y, 0)`.
pub(crate) fn add_rows<T: Elem>(y: &mut [T], b: &[T], f: usize, relu: bool) {
    for row in y.chunks_exact_mut(f) {
        for (o, &bj) in row.iter_mut().zip(b) {
            *o += bj;
        }
    }
    if relu {
        y.iter_mut().for_each(|v| *v = Float::max(*v, T::zero()));
    }
}
}

kernel! {
/// `g <- g * (y > 0)` in place: the gradient through a ReLU from its output `y` (zero where
/// the input was negative). A select, not a branch: the sign of a ReLU's output is a coin
/// flip to the branch predictor.
pub(crate) fn relu_mask<T: Elem>(g: &mut [T], y: &[T]) {
    for (gv, &yv) in g.iter_mut().zip(y) {
        // Zero also where y is NaN.
        *gv = if yv > T::zero() { *gv } else { T::zero() };
    }
}
}

// ---------------------------------------------------------------------------------------------
// Summed embeddings

kernel! {
/// `out[r] = sum_j table[ids[r, j]]`: the rows of `table` `[rows, h]` named by the `[n, k]`
/// `ids`, summed per input row (the reference code's CAddTable of lookups).
pub(crate) fn gather_sum<T: Elem>(table: &[T], ids: &[u32], h: usize, k: usize) -> Vec<T> {
    let n = ids.len() / k;
    let mut out = vec![T::zero(); n * h];
    for (o, row_ids) in out.chunks_exact_mut(h).zip(ids.chunks_exact(k)) {
        for &id in row_ids {
            let src = &table[id as usize * h..(id as usize + 1) * h];
            for (ov, &t) in o.iter_mut().zip(src) {
                *ov += t;
            }
        }
    }
    out
}
}

kernel! {
/// Backward of [`gather_sum`]: each row of `grad` `[n, h]` added into the table rows it was
/// looked up from, giving `[table_rows, h]`.
pub(crate) fn scatter_add<T: Elem>(
    grad: &[T],
    ids: &[u32],
    h: usize,
    k: usize,
    table_rows: usize,
) -> Vec<T> {
    let mut out = vec![T::zero(); table_rows * h];
    for (g, row_ids) in grad.chunks_exact(h).zip(ids.chunks_exact(k)) {
        for &id in row_ids {
            let dst = &mut out[id as usize * h..(id as usize + 1) * h];
            for (d, &gv) in dst.iter_mut().zip(g) {
                *d += gv;
            }
        }
    }
    out
}
}

// ---------------------------------------------------------------------------------------------
// LSTM cell

/// Width of the packed output of [`lstm_forward`], in units of `h`.
pub(crate) const LSTM_OUT: usize = 7;

kernel! {
/// The pointwise part of an LSTM step (gates in the order input, forget, output, candidate):
/// from the gate pre-activations `pre` `[rows, 4h]` and the previous cell `c_prev` `[rows, h]`,
/// `c = f c_prev + i g`, `h = o tanh(BN(c))` (BN with `gb_c = [gamma; beta]` when `bn`, else
/// the identity and `gb_c` is ignored); the cell batch norm's statistics go into `op`.
///
/// Output `[rows, 7h]`: `h`, then `c` (before BN, the state the next step carries), then the
/// activated gates (4h) and `tanh(BN(c))` (h), which the backward reads instead of
/// recomputing the transcendental functions.
pub(crate) fn lstm_forward<T: Elem>(
    pre: &[T],
    c_prev: &[T],
    gb: &[T],
    h: usize,
    op: &mut LstmStep<T>,
) -> Vec<T> {
    let rows = c_prev.len() / h;
    let w = LSTM_OUT * h;
    // Rows are made in a row buffer and appended: a zero-filled output written over costs
    // more than the copy (benches/NOTES.md entry 11). The row's `h` and `tanh(BN(c))` are
    // written over in the second pass.
    let mut out = Vec::with_capacity(rows * w);
    let mut c = Vec::with_capacity(rows * h);
    let mut o = vec![T::zero(); w];
    for (p, cp) in pre.chunks_exact(4 * h).zip(c_prev.chunks_exact(h)) {
        let (cr, rest) = o[h..].split_at_mut(h);
        let a = &mut rest[..4 * h];
        for (ak, &pk) in a[..3 * h].iter_mut().zip(&p[..3 * h]) {
            *ak = T::sigmoid(pk);
        }
        for (ak, &pk) in a[3 * h..].iter_mut().zip(&p[3 * h..]) {
            *ak = T::tanh_fast(pk);
        }
        let (ig, rest) = a.split_at(h);
        let (fg, rest) = rest.split_at(h);
        let gg = &rest[h..];
        for ((ck, &cpk), ((&fk, &ik), &gk)) in cr.iter_mut().zip(cp).zip(fg.iter().zip(ig).zip(gg))
        {
            *ck = fk * cpk + ik * gk;
        }
        c.extend_from_slice(cr);
        out.extend_from_slice(&o);
    }
    let cn = if op.bn {
        let (y, stats) = batch_norm_forward(&c, gb, h, op.groups, op.eps);
        op.c_stats = stats;
        y
    } else {
        c
    };
    for (o, cnr) in out.chunks_exact_mut(w).zip(cn.chunks_exact(h)) {
        // The row: h, c, the activated gates (4h), tanh(BN(c)).
        let (h_out, rest) = o.split_at_mut(h);
        let (gates, th_out) = rest[h..].split_at_mut(4 * h);
        // One output per loop: a loop writing several slices of one row is left scalar
        // (too many possible overlaps for the vectoriser to check).
        for (t, &x) in th_out.iter_mut().zip(cnr) {
            *t = T::tanh_fast(x);
        }
        for ((hk, &og), &t) in h_out.iter_mut().zip(&gates[2 * h..3 * h]).zip(&*th_out) {
            *hk = og * t; // o-gate * tanh(BN(c))
        }
    }
    out
}
}

kernel! {
/// Backward of [`lstm_forward`]: `dout` `[rows, 2h]` is the gradient of the packed output's
/// `h` and `c` parts (the rest are internal values, which get none). Returns
/// `(dpre, dc_prev, dgb)`.
fn lstm_backward<T: Elem>(
    dout: &[T],
    res: &[T],
    c_prev: &[T],
    gb: &[T],
    h: usize,
    op: &LstmStep<T>,
) -> (Vec<T>, Vec<T>, Vec<T>) {
    let rows = c_prev.len() / h;
    let w = LSTM_OUT * h;
    // Outputs made row by row in row buffers and appended (benches/NOTES.md entry 11).
    let mut dpre = Vec::with_capacity(rows * 4 * h);
    let mut dcp = Vec::with_capacity(rows * h);
    let mut dgb = vec![T::zero(); 2 * h];
    // d tanh(BN(c)) -> d BN(c)
    let mut dc = Vec::with_capacity(rows * h);
    let mut d = vec![T::zero(); h];
    for (g, o) in dout.chunks_exact(2 * h).zip(res.chunks_exact(w)) {
        let cols = d
            .iter_mut()
            .zip(&g[..h])
            .zip(o[4 * h..5 * h].iter().zip(&o[6 * h..]));
        for ((dk, &gk), (&ok, &th)) in cols {
            *dk = gk * ok * (T::one() - th * th);
        }
        dc.extend_from_slice(&d);
    }
    if op.bn {
        let mut c = Vec::with_capacity(rows * h);
        for o in res.chunks_exact(w) {
            c.extend_from_slice(&o[h..2 * h]);
        }
        let mut dx = Vec::new();
        let st = (&op.c_stats.0[..], &op.c_stats.1[..]);
        bn_backward(&dc, &c, gb, st, h, op.groups, &mut dx, &mut dgb);
        dc = dx;
    }
    let (mut dp, mut dcp_r) = (vec![T::zero(); 4 * h], vec![T::zero(); h]);
    for r in 0..rows {
        let (g, o) = (&dout[r * 2 * h..(r + 1) * 2 * h], &res[r * w..(r + 1) * w]);
        let (i, f, og, gg) = (
            &o[2 * h..3 * h],
            &o[3 * h..4 * h],
            &o[4 * h..5 * h],
            &o[5 * h..6 * h],
        );
        let (dh, dc_next, th) = (&g[..h], &g[h..2 * h], &o[6 * h..7 * h]);
        let (dc_r, cp) = (&dc[r * h..(r + 1) * h], &c_prev[r * h..(r + 1) * h]);
        let (di, rest) = dp.split_at_mut(h);
        let (df, rest) = rest.split_at_mut(h);
        let (dog, dgg) = rest.split_at_mut(h);
        let one = T::one();
        // The cell gradient first, then one output per loop (so that each vectorises).
        let dct = &mut dcp_r[..];
        for ((d, &a), &b) in dct.iter_mut().zip(dc_r).zip(dc_next) {
            *d = a + b;
        }
        for (((d, &dc), &g), &iv) in di.iter_mut().zip(&*dct).zip(gg).zip(i) {
            *d = dc * g * iv * (one - iv);
        }
        for (((d, &dc), &c), &fv) in df.iter_mut().zip(&*dct).zip(cp).zip(f) {
            *d = dc * c * fv * (one - fv);
        }
        for (((d, &dhv), &t), &o) in dog.iter_mut().zip(dh).zip(th).zip(og) {
            *d = dhv * t * o * (one - o);
        }
        for (((d, &dc), &iv), &g) in dgg.iter_mut().zip(&*dct).zip(i).zip(gg) {
            *d = dc * iv * (one - g * g);
        }
        for (d, &fv) in dct.iter_mut().zip(f) {
            *d *= fv; // dc_prev = dct * f
        }
        dpre.extend_from_slice(&dp);
        dcp.extend_from_slice(&dcp_r);
    }
    (dpre, dcp, dgb)
}
}

/// One LSTM layer at one step, for the kernels [`lstm_pre`], [`lstm_forward`] and
/// [`lstm_step_backward`] (called by `model::step`): from the two products
/// `a = x W_ih + b_ih` and `b = h W_hh` (each `[rows, 4h]`) and `c_prev`, the packed
/// [`lstm_forward`] output of `BN_ih(a) + BN_hh(b)` (or `a + b` without batch norm). Keeps the
/// forward pass's batch-norm statistics for the backward.
pub(crate) struct LstmStep<T> {
    groups: usize,
    eps: f64,
    bn: bool,
    /// `(mean, inv_std)` of the batch norms of `a`, `b` and the cell, from the forward
    /// (empty without batch norm).
    ih_stats: (Vec<T>, Vec<T>),
    hh_stats: (Vec<T>, Vec<T>),
    c_stats: (Vec<T>, Vec<T>),
}

/// The batch-norm parameters of one LSTM layer, in the packed order
/// `[gamma_ih, beta_ih, gamma_hh, beta_hh, gamma_c, beta_c]` (`4h, 4h, 4h, 4h, h, h`).
pub struct LstmBnParams {
    pub params: [Tensor; 6],
}

impl<T> LstmStep<T> {
    /// A step before its forward; `bn`: whether the layer has batch norms.
    pub(crate) fn new(groups: usize, eps: f64, bn: bool) -> Self {
        Self {
            groups,
            eps,
            bn,
            ih_stats: (Vec::new(), Vec::new()),
            hh_stats: (Vec::new(), Vec::new()),
            c_stats: (Vec::new(), Vec::new()),
        }
    }
}

impl LstmBnParams {
    pub fn new(params: [Tensor; 6]) -> Self {
        Self { params }
    }

    /// The six vectors, concatenated, as host values of the op's dtype.
    pub(crate) fn packed<T: WithDType>(&self) -> CResult<Vec<T>> {
        let mut out = Vec::new();
        for p in &self.params {
            out.extend(p.to_vec1::<T>()?);
        }
        Ok(out)
    }
}

/// The per-step gradients of a packed parameter vector, recorded by backward passes of ops
/// that read their parameters outside candle's graph (`model::step`).
pub type ParamTape = Tape<Tensor>;

impl ParamTape {
    /// Sum the records in the order the backward pass made them (candle's own order of summing
    /// a parameter's gradients, so runs keep their bits), split the sum into `params` in order
    /// and add each part to its gradient in `grads`; empties the tape.
    pub fn collect(&self, params: &[&Tensor], grads: &mut GradStore) -> CResult<()> {
        let records = std::mem::take(&mut *self.entries());
        let mut sum: Option<Tensor> = None;
        for g in records.iter() {
            sum = Some(match sum {
                None => g.clone(),
                Some(s) => (s + g)?,
            });
        }
        let Some(sum) = sum else { return Ok(()) };
        let mut offset = 0;
        for p in params {
            let n = p.elem_count();
            add_grad(grads, p, sum.narrow(0, offset, n)?.reshape(p.shape())?)?;
            offset += n;
        }
        Ok(())
    }
}

kernel! {
/// `BN_ih(a) + BN_hh(b)` (or `a + b`) into a new vector; `gb` holds the ih and hh parameters.
pub(crate) fn lstm_pre<T: Elem>(
    a: &[T],
    b: &[T],
    gb: Option<&[T]>,
    h: usize,
    op: &mut LstmStep<T>,
) -> Vec<T> {
    let f = 4 * h;
    let Some(gb) = gb else {
        return a.iter().zip(b).map(|(&x, &y)| x + y).collect();
    };
    let (groups, eps) = (op.groups, op.eps);
    let n = a.len() / f / groups;
    let (ma, ia) = group_stats(a, f, groups, eps);
    let (mb, ib) = group_stats(b, f, groups, eps);
    let (ga, ba) = gb[..2 * f].split_at(f);
    let (gh, bh) = gb[2 * f..4 * f].split_at(f);
    // Both batch norms and their sum in one pass, each term as `bn_forward` computes it (so
    // the bits of normalising into two buffers and adding them). Slice loops, not `extend`
    // over an iterator, which is not inlined into the clones of `kernel!` and stays
    // scalar. Each row is made in `o` and copied onto the output (no zero-filled output
    // first: benches/NOTES.md entry 11).
    let mut out = Vec::with_capacity(a.len());
    let mut o = vec![T::zero(); f];
    for (r, (ra, rb)) in a.chunks_exact(f).zip(b.chunks_exact(f)).enumerate() {
        let span = (r / n) * f..(r / n + 1) * f;
        let sa = ra.iter().zip(&ma[span.clone()]).zip(&ia[span.clone()]);
        let sb = rb.iter().zip(&mb[span.clone()]).zip(&ib[span]);
        let pa = ga.iter().zip(ba);
        let pb = gh.iter().zip(bh);
        for ((oj, (((&xa, &m1), &s1), (&g1, &b1))), (((&xb, &m2), &s2), (&g2, &b2))) in
            o.iter_mut().zip(sa.zip(pa)).zip(sb.zip(pb))
        {
            *oj = (g1 * (xa - m1) * s1 + b1) + (g2 * (xb - m2) * s2 + b2);
        }
        out.extend_from_slice(&o);
    }
    op.ih_stats = (ma, ia);
    op.hh_stats = (mb, ib);
    out
}
}

kernel! {
/// Backward of one [`LstmStep`] from the gradient `dout` `[rows, 2h]` of its `h` and `c`:
/// `[da; db; dc_prev; dgb]` (`dgb` of the packed batch-norm parameters, without batch norm
/// empty).
pub(crate) fn lstm_step_backward<T: Elem>(
    dout: &[T],
    res: &[T],
    ab: (&[T], &[T]),
    c_prev: &[T],
    gb: Option<&[T]>,
    h: usize,
    op: &LstmStep<T>,
) -> Vec<T> {
    let rows = c_prev.len() / h;
    let (a, b) = ab;
    let f = 4 * h;
    let gb_c = gb.map_or(&[][..], |g| &g[16 * h..]);
    // [dpre; dc_prev; dgb_c] from the cell
    let (dpre, dcp, dgb_c) = lstm_backward(dout, res, c_prev, gb_c, h, op);
    let (dpre, dcp) = (&dpre[..], &dcp[..]);
    // Appended part by part (not a zero-filled buffer written over: `benches/NOTES.md` entry 11).
    let mut out = Vec::with_capacity(2 * rows * f + rows * h + 18 * h);
    match gb {
        None => {
            out.extend_from_slice(dpre);
            out.extend_from_slice(dpre);
            out.extend_from_slice(dcp);
        }
        Some(gb) => {
            let groups = op.groups;
            let mut dgb = vec![T::zero(); 4 * f];
            let (dgb_ih, dgb_hh) = dgb.split_at_mut(2 * f);
            let st = (&op.ih_stats.0[..], &op.ih_stats.1[..]);
            bn_backward(dpre, a, &gb[..2 * f], st, f, groups, &mut out, dgb_ih);
            let st = (&op.hh_stats.0[..], &op.hh_stats.1[..]);
            bn_backward(dpre, b, &gb[2 * f..4 * f], st, f, groups, &mut out, dgb_hh);
            out.extend_from_slice(dcp);
            out.extend_from_slice(&dgb);
            out.extend_from_slice(&dgb_c[..2 * h]);
        }
    }
    out
}
}

// ---------------------------------------------------------------------------------------------
// GRU cell (the reference GRU: h' = h + z (n - h), n = tanh(x_n + W_n (r h) + b_n)), in two
// halves around the candidate's product, as `model::step` runs them.

// The GRU kernels: zipped loops, one output slice per loop (indexed loops kept their bounds
// checks and stayed scalar), each compiled for AVX-512 / AVX2 / baseline. Each output row is
// made in a row buffer and appended (benches/NOTES.md entry 11).

kernel! {
/// The first half: from the input projection `xw` `[rows, 3h]` (z, r, n parts), the state
/// projection `hzr` `[rows, 2h]` and the state `hp` `[rows, h]`, the gates
/// `[z | r] = sigmoid(x_zr + hzr)` `[rows, 2h]` and `r h` `[rows, h]`, which goes through the
/// candidate's linear map.
pub(crate) fn gru_gates<T: Elem>(xw: &[T], hzr: &[T], hp: &[T], h: usize) -> (Vec<T>, Vec<T>) {
    let (mut zr, mut rh) = (
        Vec::with_capacity(hp.len() * 2),
        Vec::with_capacity(hp.len()),
    );
    let (mut o, mut rh_row) = (vec![T::zero(); 2 * h], vec![T::zero(); h]);
    let rows = xw
        .chunks_exact(3 * h)
        .zip(hzr.chunks_exact(2 * h).zip(hp.chunks_exact(h)));
    for (x, (a, hr)) in rows {
        for ((ov, &xv), &av) in o.iter_mut().zip(&x[..2 * h]).zip(a) {
            *ov = T::sigmoid(xv + av);
        }
        for ((ov, &rv), &hv) in rh_row.iter_mut().zip(&o[h..]).zip(hr) {
            *ov = rv * hv;
        }
        zr.extend_from_slice(&o);
        rh.extend_from_slice(&rh_row);
    }
    (zr, rh)
}
}

kernel! {
/// The second half: from `xw`, the candidate's state term `hn = W_n (r h) + b_n` `[rows, h]`,
/// the gates `zr` of [`gru_gates`] and the state `hp`, per row `[h + z (n - h) (h) | n (h)]`,
/// `n = tanh(x_n + hn)`.
pub(crate) fn gru_out<T: Elem>(xw: &[T], hn: &[T], zr: &[T], hp: &[T], h: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(hn.len() * 2);
    let mut o = vec![T::zero(); 2 * h];
    let rows = xw
        .chunks_exact(3 * h)
        .zip(hn.chunks_exact(h))
        .zip(zr.chunks_exact(2 * h).zip(hp.chunks_exact(h)));
    for ((x, a), (zr, hp)) in rows {
        let (h_out, n_out) = o.split_at_mut(h);
        for ((nv, &xv), &av) in n_out.iter_mut().zip(&x[2 * h..]).zip(a) {
            *nv = T::tanh_fast(xv + av);
        }
        for (((hv, &nv), &zv), &hpv) in h_out.iter_mut().zip(&*n_out).zip(&zr[..h]).zip(hp) {
            *hv = hpv + zv * (nv - hpv);
        }
        out.extend_from_slice(&o);
    }
    out
}
}

kernel! {
/// Backward of [`gru_out`]: from the gradient `dh` `[rows, h]` of `h'` (`n` is an internal
/// value), its output `o`, the gates `zr` and the state `hp`, per row
/// `[d pre_n | d z | d h]` `[rows, 3h]`, `d h` the state's gradient through `(1 - z) h`.
pub(crate) fn gru_out_backward<T: Elem>(dh: &[T], o: &[T], zr: &[T], hp: &[T], h: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(dh.len() * 3);
    let mut d = vec![T::zero(); 3 * h];
    let one = T::one();
    let per_row = dh
        .chunks_exact(h)
        .zip(o.chunks_exact(2 * h))
        .zip(zr.chunks_exact(2 * h).zip(hp.chunks_exact(h)));
    for ((dh, o), (zr, hp)) in per_row {
        let (n, z) = (&o[h..], &zr[..h]);
        let (dpre_n, rest) = d.split_at_mut(h);
        let (dz, dhp) = rest.split_at_mut(h);
        for (dv, ((&dhv, &nv), &zv)) in dpre_n.iter_mut().zip(dh.iter().zip(n).zip(z)) {
            *dv = dhv * zv * (one - nv * nv);
        }
        for (dv, ((&dhv, &nv), &hpv)) in dz.iter_mut().zip(dh.iter().zip(n).zip(hp)) {
            *dv = dhv * (nv - hpv);
        }
        for (dv, (&dhv, &zv)) in dhp.iter_mut().zip(dh.iter().zip(z)) {
            *dv = dhv * (one - zv);
        }
        out.extend_from_slice(&d);
    }
    out
}
}

kernel! {
/// Backward of [`gru_gates`]: from [`gru_out_backward`]'s `[d pre_n | d z | d h]`, the
/// gradient `drh` of `r h` (through the candidate's map), the gates `zr` and the state `hp`,
/// per row `[d pre_zr (2h) | d h (h)]` (`pre_zr = x_zr + hzr`; `d h` this half's part of the
/// state's gradient plus [`gru_out_backward`]'s). The sums are candle's of the per-op version
/// this replaced, whose gradient of `r` summed a +0 and that of `r h` started from +0.
pub(crate) fn gru_gates_backward<T: Elem>(
    dout: &[T],
    drh: &[T],
    zr: &[T],
    hp: &[T],
    h: usize,
) -> Vec<T> {
    let mut out = Vec::with_capacity(drh.len() * 3);
    let mut d = vec![T::zero(); 3 * h];
    let (zero, one) = (T::zero(), T::one());
    let per_row = dout
        .chunks_exact(3 * h)
        .zip(drh.chunks_exact(h))
        .zip(zr.chunks_exact(2 * h).zip(hp.chunks_exact(h)));
    for ((g, drh), (zr, hp)) in per_row {
        let (z, rg) = (&zr[..h], &zr[h..]);
        let (g_z, g_h) = (&g[h..2 * h], &g[2 * h..]);
        let (dz, rest) = d.split_at_mut(h);
        let (dr_out, dn) = rest.split_at_mut(h);
        for ((dv, &gv), &zv) in dz.iter_mut().zip(g_z).zip(z) {
            *dv = gv * zv * (one - zv);
        }
        for (dv, ((&g2, &hpv), &rv)) in dr_out.iter_mut().zip(drh.iter().zip(hp).zip(rg)) {
            let dr = zero + (zero + g2) * hpv;
            *dv = dr * rv * (one - rv);
        }
        for (dv, ((&g2, &g3), &rv)) in dn.iter_mut().zip(drh.iter().zip(g_h).zip(rg)) {
            *dv = (zero + g2) * rv + g3;
        }
        out.extend_from_slice(&d);
    }
    out
}
}

#[cfg(test)]
mod tests {
    use super::Elem;

    /// The f32 `exp` within 4e-7 relative and `tanh`/sigmoid within 3e-7 absolute of f64's.
    #[test]
    fn fast_transcendentals_are_accurate() {
        let mut worst = (0f64, 0f64, 0f64);
        for i in -200_000..=200_000 {
            let x = i as f32 * 4.3e-4; // [-86, 86]
            let e = (f32::exp_fast(x) as f64 - (x as f64).exp()).abs() / (x as f64).exp();
            let t = (f32::tanh_fast(x) as f64 - (x as f64).tanh()).abs();
            let s = (<f32 as Elem>::sigmoid(x) as f64 - 1.0 / (1.0 + (-(x as f64)).exp())).abs();
            worst = (worst.0.max(e), worst.1.max(t), worst.2.max(s));
        }
        assert!(worst.0 < 4e-7, "exp relative error {:e}", worst.0);
        assert!(worst.1 < 3e-7, "tanh absolute error {:e}", worst.1);
        assert!(worst.2 < 3e-7, "sigmoid absolute error {:e}", worst.2);
        // The ends of the clamped range, where 2^n is built from the extreme exponents.
        for x in [-1e4f32, -87.0, -86.99, 87.99, 88.0, 1e4] {
            let c = x.clamp(-87.0, 88.0) as f64;
            let e = (f32::exp_fast(x) as f64 - c.exp()).abs() / c.exp();
            assert!(e < 4e-7, "exp({x}) relative error {e:e}");
        }
    }
}
