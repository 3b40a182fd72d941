//! Products with a weight packed once per update.
//!
//! gemm packs the weight of `x w` (and of `dy w^T`) into panels for its microkernel at every
//! call: the whole weight read and written again at every step of every episode, a sizeable
//! share of an epoch (`benches/NOTES.md` entry 10). gemm 0.19 has no interface
//! for prepacked operands, so this module keeps the panels of each weight and runs gemm's own
//! AVX-512 microkernels (`gemm_f32::microkernel::avx512f::f32::UKR`) over them.
//!
//! Same bits as gemm: every element of a product is one microkernel's sum over `k`, in order,
//! in chunks of gemm's `kc`; only the blocking of rows and columns and the copies of the
//! operands differ, and they do not change a sum. This holds on gemm's main path, which
//! `main_path` mirrors (gemm sends tiny products to other kernels), and is checked bit for
//! bit against gemm in this module's tests. Elsewhere (f64, no AVX-512 or a narrower path
//! forced by `DLG_ANALYZE_KERNELS`, several threads per product, a shape off the main path)
//! the products go to gemm as before.
//!
//! Panels go stale when the weight changes: the fused optimiser remakes them as it updates the
//! weight ([`Repack`]); any other in-place update calls [`weight_changed`], and a panel of that
//! weight made before is made again at its next use. A change made without either (outside
//! this crate's optimisers) is caught by a spot check of a few elements (`spot_check`).
//!
//! The weight gradient of an episode, `x^T dy` over a weight's tape of records, runs over the
//! same microkernels too ([`tape_weight_grad`]), with both operands packed straight from the
//! records instead of stacked first and packed again by gemm.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, LazyLock, Mutex, Weak};

use candle_core::{Tensor, TensorId};

/// f32 lanes of an AVX-512 register, rows of a panel, columns of a microkernel call: gemm's
/// `N`, `MR` and `NR` for f32 on AVX-512.
const N: usize = 16;
const MR: usize = 64;
const NR: usize = 6;

/// The largest weight (elements) whose input gradients run over panels: up to the hidden-512
/// networks' `[512, 2048]`. On the AMD EPYC the panels beat gemm's `(w dy^T)^T` there too
/// (benches/NOTES.md entry 14); on the Xeon of entry 10 gemm was faster at 512. Larger weights
/// are untested and stay with gemm.
pub const BACKWARD_MAX: usize = 2048 * 1024;

/// How often each variable weight has changed in place. A [`PackCache`] holds its weight's
/// counter, so that a product reads it without the map's lock (seeds run in parallel
/// threads).
static VERSIONS: LazyLock<Mutex<HashMap<TensorId, Arc<AtomicU64>>>> =
    LazyLock::new(Default::default);

/// The change counter of the weight `id` (made at zero on first use).
fn counter(id: TensorId) -> Arc<AtomicU64> {
    // A poisoned lock only means another thread panicked mid-update; the counts still hold.
    let mut map = VERSIONS.lock().unwrap_or_else(|e| e.into_inner());
    map.entry(id).or_default().clone()
}

/// Record that the parameter `w` changed in place (the optimisers call this after every
/// update of a `Var`): its panels made before are remade at their next use.
pub fn weight_changed(w: &Tensor) {
    counter(w.id()).fetch_add(1, Ordering::Release);
}

/// Whether the products take gemm's AVX-512 kernels (the ones whose bits the panels keep):
/// the machine has them and `DLG_ANALYZE_KERNELS` does not force a narrower path.
fn avx512() -> bool {
    super::kernels::selected() == super::kernels::Kernels::Avx512
}

/// Whether gemm computes `[m, k] x [k, n]` (after its own transposition to a column-major
/// destination) on its main path, with the microkernels, and not with its horizontal
/// kernels, `gevv` or a `gemv`.
pub(crate) fn main_path(m: usize, n: usize, k: usize, lhs_cs: usize, rhs_rs: usize) -> bool {
    let horizontal = lhs_cs == 1 && rhs_rs == 1 && m * n <= 16 * 16;
    !horizontal && k > 2 && m > 1 && n > 1
}

/// gemm's depth chunk for `[m, k] x [k, n]` (after its transposition).
pub(crate) fn depth_chunk(m: usize, n: usize, k: usize) -> usize {
    if m <= 64 && n <= 64 {
        k.min(512)
    } else {
        gemm_common::cache::kernel_params(m, n, k, MR, NR, std::mem::size_of::<f32>()).kc
    }
}

/// gemm's AVX-512 microkernel for a block of `rows` (at most `MR`) x `cols` (at most `NR`).
#[cfg(target_arch = "x86_64")]
fn microkernel(rows: usize, cols: usize) -> gemm_common::microkernel::MicroKernelFn<f32> {
    gemm_f32::microkernel::avx512f::f32::UKR[rows.div_ceil(N) - 1][cols - 1]
}

#[cfg(not(target_arch = "x86_64"))]
fn microkernel(_: usize, _: usize) -> gemm_common::microkernel::MicroKernelFn<f32> {
    unreachable!("panels are used only on x86_64 with AVX-512")
}

/// A matrix `[m, k]` in gemm's packed-lhs layout: panels of `MR` rows, each `[k][MR]`
/// (row `i` of the panel at offset `i` of each of its `k` columns), zero-padded.
struct Panels {
    m: usize,
    k: usize,
    data: Vec<f32>,
}

impl Panels {
    /// Pack `a(i, kk) = src[i * rs + kk * cs]` into `buf` (the allocation of the panels this
    /// replaces, if any: the same weight, so its padding is already zero).
    fn pack(mut buf: Vec<f32>, m: usize, k: usize, src: &[f32], rs: usize, cs: usize) -> Self {
        let len = m.div_ceil(MR) * k * MR;
        if buf.len() != len {
            buf.clear();
            buf.resize(len, 0.0);
        }
        if rs == 1 {
            // `w^T`: a panel's column is a run of the weight's row.
            fill_panel_columns(&mut buf, m, k, 0..k, src, cs);
        } else {
            for (p, panel) in buf.chunks_exact_mut(k * MR).enumerate() {
                let rows = MR.min(m - p * MR);
                fill_transposed(panel, rows, k, &src[p * MR * rs..], rs, cs);
            }
        }
        Self { m, k, data: buf }
    }
}

/// Columns `kks` of every panel of an `[m, k]` matrix packed in `data`, row `i` of column `kk`
/// from `src[i + (kk - kks.start) * cs]` (a run of `src` per column and panel).
fn fill_panel_columns(
    data: &mut [f32],
    m: usize,
    k: usize,
    kks: std::ops::Range<usize>,
    src: &[f32],
    cs: usize,
) {
    let panels = data.chunks_exact_mut(k * MR).take(m.div_ceil(MR));
    for (p, panel) in panels.enumerate() {
        fill_columns(panel, MR.min(m - p * MR), kks.clone(), &src[p * MR..], cs);
    }
}

/// Columns `kks` of a panel of `rows` rows, column `kk` from the run
/// `src[(kk - kks.start) * cs..][..rows]`.
fn fill_columns(
    panel: &mut [f32],
    rows: usize,
    kks: std::ops::Range<usize>,
    src: &[f32],
    cs: usize,
) {
    let first = kks.start;
    for kk in kks {
        let start = (kk - first) * cs;
        panel[kk * MR..][..rows].copy_from_slice(&src[start..start + rows]);
    }
}

/// A whole panel of `rows` rows and `k` columns, `a(i, kk) = src[i * rs + kk * cs]`: a
/// transposition, in tiles of 16 x 16, whose reads and writes each touch 16 cache lines, which
/// stay in L1 even when the source's rows are 2 KiB apart (one cache set in 32).
fn fill_transposed(panel: &mut [f32], rows: usize, k: usize, src: &[f32], rs: usize, cs: usize) {
    const T: usize = 16;
    for k0 in (0..k).step_by(T) {
        let kn = T.min(k - k0);
        for r0 in (0..rows).step_by(T) {
            let rn = T.min(rows - r0);
            #[cfg(target_arch = "x86_64")]
            if kn == T && rn == T && cs == 1 {
                let dst = &mut panel[k0 * MR + r0..];
                assert!(dst.len() >= (T - 1) * MR + T);
                let src = &src[r0 * rs + k0..];
                assert!(src.len() >= (T - 1) * rs + T);
                // SAFETY: the machine has AVX-512 (panels exist only there); the tile's 16
                // rows of 16 values and its 16 columns are in bounds of `src` and `dst`
                // (asserted above).
                unsafe { transpose16(src, rs, dst, MR) };
                continue;
            }
            for t in 0..kn {
                let col = &mut panel[(k0 + t) * MR + r0..][..rn];
                let run = &src[r0 * rs + (k0 + t) * cs..];
                for (i, v) in col.iter_mut().enumerate() {
                    *v = run[i * rs];
                }
            }
        }
    }
}

/// `dst[j * ds + i] = src[i * rs + j]` for a 16 x 16 tile: 16 rows loaded, transposed in
/// registers (unpack, then shuffles of pairs and of 128-bit lanes), 16 columns stored.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn transpose16(src: &[f32], rs: usize, dst: &mut [f32], ds: usize) {
    use std::arch::x86_64::*;
    let (src, dst) = (src.as_ptr(), dst.as_mut_ptr());
    let mut r = [_mm512_setzero_ps(); 16];
    for (i, ri) in r.iter_mut().enumerate() {
        *ri = unsafe { _mm512_loadu_ps(src.add(i * rs)) };
    }
    let mut t = [_mm512_setzero_ps(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    // r[4 g + c], lane l: column 4 l + c of rows 4 g .. 4 g + 4.
    for b in (0..16).step_by(4) {
        r[b] = _mm512_shuffle_ps::<0x44>(t[b], t[b + 2]);
        r[b + 1] = _mm512_shuffle_ps::<0xEE>(t[b], t[b + 2]);
        r[b + 2] = _mm512_shuffle_ps::<0x44>(t[b + 1], t[b + 3]);
        r[b + 3] = _mm512_shuffle_ps::<0xEE>(t[b + 1], t[b + 3]);
    }
    for i in 0..4 {
        t[i] = _mm512_shuffle_f32x4::<0x88>(r[i], r[i + 4]);
        t[i + 4] = _mm512_shuffle_f32x4::<0xDD>(r[i], r[i + 4]);
        t[i + 8] = _mm512_shuffle_f32x4::<0x88>(r[i + 8], r[i + 12]);
        t[i + 12] = _mm512_shuffle_f32x4::<0xDD>(r[i + 8], r[i + 12]);
    }
    // r[j]: column j, all 16 rows.
    for i in 0..8 {
        r[i] = _mm512_shuffle_f32x4::<0x88>(t[i], t[i + 8]);
        r[i + 8] = _mm512_shuffle_f32x4::<0xDD>(t[i], t[i + 8]);
    }
    for (j, rj) in r.iter().enumerate() {
        unsafe { _mm512_storeu_ps(dst.add(j * ds), *rj) };
    }
}

impl Panels {
    /// `self b` as a column-major `[m, n]` (so row-major `[n, m]`), with `b(kk, j) =
    /// rhs[kk + j * rhs_cs]`, summed over `k` in chunks of `kc`.
    fn product(&self, rhs: &[f32], rhs_cs: usize, n: usize, kc: usize) -> Vec<f32> {
        assert!(
            n == 0 || (n - 1) * rhs_cs + self.k <= rhs.len(),
            "packed product: operand out of bounds"
        );
        // SAFETY: `b(kk, j)` for `kk < k`, `j < n` is inside `rhs` (asserted above).
        unsafe {
            self.product_with(n, kc, (1, rhs_cs), |col, depth| {
                rhs.as_ptr().add(col * rhs_cs + depth)
            })
        }
    }

    /// `self b` as in [`Panels::product`], with `b(kk, j)` at `rhs(col, depth)` plus
    /// `(kk - depth) * rs + (j - col) * cs` for the column block starting at `col` (a multiple of
    /// `NR`) and the depth chunk starting at `depth`.
    ///
    /// # Safety
    /// Every such `b(kk, j)` with `kk < k` and `j < n` is a readable f32.
    unsafe fn product_with(
        &self,
        n: usize,
        kc: usize,
        (rs, cs): (usize, usize),
        rhs: impl Fn(usize, usize) -> *const f32,
    ) -> Vec<f32> {
        let (m, k) = (self.m, self.k);
        assert!(avx512(), "packed product: needs AVX-512");
        assert!(k > 0 && kc > 0, "packed product: empty depth");
        let mut dst: Vec<f32> = Vec::with_capacity(m * n);
        let mut depth = 0;
        while depth < k {
            let kb = kc.min(k - depth);
            // gemm's `alpha_status`: the first chunk writes, the later ones add.
            let status = u8::from(depth > 0);
            for p in 0..m.div_ceil(MR) {
                let rows = MR.min(m - p * MR);
                let lhs = &self.data[p * k * MR + depth * MR..];
                let mut col = 0;
                while col < n {
                    let cols = NR.min(n - col);
                    // SAFETY: the machine has AVX-512 (asserted above). The kernel reads `kb`
                    // columns of `MR` floats of the panel (in bounds: the panel has `k - depth`
                    // left), `kb` rows of `cols` columns of the right operand (readable: the
                    // caller's), and writes `rows` x `cols` values of `dst` at unit row stride
                    // and column stride `m`, inside its `m * n`.
                    unsafe {
                        microkernel(rows, cols)(
                            rows,
                            cols,
                            kb,
                            dst.as_mut_ptr().add(col * m + p * MR),
                            lhs.as_ptr(),
                            rhs(col, depth),
                            m as isize,
                            1,
                            MR as isize,
                            rs as isize,
                            cs as isize,
                            1.0,
                            1.0,
                            status,
                            false,
                            false,
                            false,
                            std::ptr::null(),
                        );
                    }
                    col += cols;
                }
            }
            depth += kb;
        }
        // SAFETY: the first chunk's calls wrote every one of the `m * n` values (the panels
        // cover the rows, the column blocks the columns).
        unsafe { dst.set_len(m * n) };
        dst
    }
}

/// [`weight_grad`] of a weight's tape records (`x_r`, `dy_r` tensors), or None where gemm
/// must compute it: f64, or a record that is not a matrix of unit column stride (`dy_r`
/// contiguous).
pub fn tape_weight_grad(xs: &[Tensor], dys: &[Tensor]) -> candle_core::Result<Option<Tensor>> {
    use candle_core::{CpuStorage, DType, Storage};
    let (Some(x0), Some(dy0)) = (xs.first(), dys.first()) else {
        return Ok(None);
    };
    if x0.dtype() != DType::F32 || dy0.dtype() != DType::F32 {
        return Ok(None);
    }
    let (inp, out) = (x0.dim(1)?, dy0.dim(1)?);
    let held: Vec<_> = xs
        .iter()
        .chain(dys)
        .map(|t| t.storage_and_layout())
        .collect();
    let (mut xv, mut dyv) = (Vec::with_capacity(xs.len()), Vec::with_capacity(dys.len()));
    let mut x_rows = Vec::with_capacity(xs.len());
    for (i, (storage, layout)) in held.iter().enumerate() {
        let Storage::Cpu(CpuStorage::F32(values)) = &**storage else {
            return Ok(None);
        };
        let (&[rows, cols], &[rs, cs]) = (layout.dims(), layout.stride()) else {
            return Ok(None);
        };
        let values = &values[layout.start_offset()..];
        if i < xs.len() {
            if cols != inp || (cols > 1 && cs != 1) {
                return Ok(None);
            }
            xv.push((values, rs));
            x_rows.push(rows);
        } else {
            // Records of unequal rows are left to gemm's path, whose stacking reports them.
            let unequal = x_rows[i - xs.len()] != rows;
            if unequal || cols != out || (rows > 1 && rs != out) || (cols > 1 && cs != 1) {
                return Ok(None);
            }
            dyv.push(&values[..rows * out]);
        }
    }
    weight_grad(&xv, &dyv, inp, out)
        .map(|dw| Tensor::from_vec(dw, (inp, out), x0.device()))
        .transpose()
}

/// The weight gradient `sum_r x_r^T dy_r` of a weight's tape, `x_r` `[rows_r, in]` and `dy_r`
/// `[rows_r, out]`, as row-major `[in, out]` with the bits of gemm's `x^T dy` over the stacked
/// records; or None where gemm must compute it. Both operands are packed straight from the
/// records (`dy^T` into panels, `x` into gemm's column blocks), so the records are not stacked
/// first, and gemm does not pack them again (`benches/NOTES.md` entry 16).
pub fn weight_grad(
    xs: &[(&[f32], usize)],
    dys: &[&[f32]],
    inp: usize,
    out: usize,
) -> Option<Vec<f32>> {
    let n: usize = dys.iter().map(|d| d.len() / out.max(1)).sum();
    // gemm's view of `x^T dy` (row-major destination, transposed): `[out, n] x [n, in]`, lhs
    // `dy^T` (column stride `out`), rhs `x` (row stride `in`).
    // A narrow `dy` (a head's few actions, a toy network) would be padded to whole panels of
    // `MR` rows, several times its size: gemm packs it tighter.
    let padded = out.div_ceil(MR) * MR;
    if !one_thread() || !avx512() || !main_path(out, inp, n, out, inp) || 4 * padded > 5 * out {
        return None;
    }
    assert_eq!(xs.len(), dys.len(), "weight gradient: one x per dy");
    let (panels, blocks) = (out.div_ceil(MR), inp.div_ceil(NR));
    let (lhs_len, rhs_len) = (panels * n * MR, blocks * n * NR);
    let (mut lhs_buf, mut rhs) = SCRATCH.with_borrow_mut(std::mem::take);
    // Grown as needed and not cleared: every value read below is written first (the padding
    // of the last panel and of the last column block included).
    lhs_buf.resize(lhs_len.max(lhs_buf.len()), 0.0);
    rhs.resize(rhs_len.max(rhs.len()), 0.0);
    let mut lhs = Panels {
        m: out,
        k: n,
        data: lhs_buf,
    };
    let (full, tail) = (inp / NR, inp % NR);
    let mut k0 = 0;
    for (&(x, x_rs), &dy) in xs.iter().zip(dys) {
        let rows = dy.len() / out;
        assert!(
            rows == 0 || (rows - 1) * x_rs + inp <= x.len(),
            "weight gradient: x record out of bounds"
        );
        // `dy^T` into the panels: column `kk` of a panel is a run of `dy`'s row `kk`.
        fill_panel_columns(&mut lhs.data, out, n, k0..k0 + rows, dy, out);
        if !out.is_multiple_of(MR) {
            let last = &mut lhs.data[(panels - 1) * n * MR..][..n * MR];
            for kk in k0..k0 + rows {
                last[kk * MR + out % MR..(kk + 1) * MR].fill(0.0);
            }
        }
        // `x` into blocks of `NR` columns, each `[n][NR]` (gemm's packed-rhs layout), row by
        // row so that `x` is read in order.
        for r in 0..rows {
            let row = &x[r * x_rs..][..inp];
            let at = (k0 + r) * NR;
            for (c, src) in row.chunks_exact(NR).enumerate() {
                rhs[c * n * NR + at..][..NR].copy_from_slice(src);
            }
            if tail > 0 {
                let block = &mut rhs[full * n * NR + at..][..NR];
                block[..tail].copy_from_slice(&row[full * NR..]);
                block[tail..].fill(0.0);
            }
        }
        k0 += rows;
    }
    let kc = depth_chunk(out, inp, n);
    // SAFETY: column block `col / NR` holds `n` rows of `NR` values, so every `b(kk, j)` with
    // `kk < n` and `j < inp` is inside `rhs`.
    let dw = unsafe {
        lhs.product_with(inp, kc, (NR, 1), |col, depth| {
            rhs.as_ptr().add((col / NR) * n * NR + depth * NR)
        })
    };
    // Kept for the next episode's product, unless an evaluation's large batch made them big.
    if lhs.data.len() + rhs.len() <= SCRATCH_KEPT {
        SCRATCH.set((lhs.data, rhs));
    }
    Some(dw)
}

/// The most f32 values [`weight_grad`] keeps between products (16 MiB).
const SCRATCH_KEPT: usize = 4 << 20;

thread_local! {
    /// [`weight_grad`]'s packed operands, kept for the next product on this thread.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>)> = Default::default();
}

/// One orientation's panels, the weight's version they were made at and the bits of a few of
/// its elements then ([`spot_check`]).
#[derive(Default)]
struct Slot {
    version: u64,
    spots: [u32; 8],
    panels: Option<Arc<Panels>>,
}

/// The bits of eight elements spread over `w`: a safety net for a weight changed in place
/// without [`weight_changed`] (by code outside this crate's optimisers, say `Var::set`),
/// which almost surely changes some of them. Eight loads per product.
fn spot_check(w: &[f32]) -> [u32; 8] {
    let mut spots = [0; 8];
    let n = spots.len().min(w.len());
    for (j, s) in spots[..n].iter_mut().enumerate() {
        *s = w[j * w.len() / n].to_bits();
    }
    spots
}

/// Both orientations' panels of one weight.
#[derive(Default)]
struct Slots {
    forward: Mutex<Slot>,
    backward: Mutex<Slot>,
}

/// The panels of every variable weight that has a [`PackCache`], by weight, so that an
/// optimiser can remake them as it updates the weight ([`Repack`]). Weak: the panels live as
/// long as some `StepLinear` reads them.
static SHARED: LazyLock<Mutex<HashMap<TensorId, Weak<Slots>>>> = LazyLock::new(Default::default);

/// The panels of the variable weight `id`, made empty at first use; entries of dropped
/// weights are cleared then.
fn shared_slots(id: TensorId) -> Arc<Slots> {
    let mut map = SHARED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(slots) = map.get(&id).and_then(Weak::upgrade) {
        return slots;
    }
    map.retain(|_, s| s.strong_count() > 0);
    let slots = Arc::new(Slots::default());
    map.insert(id, Arc::downgrade(&slots));
    slots
}

/// The panels of one weight `w` `[in, out]` (row-major), each orientation made at its first
/// use: `w^T` for `x w`, `w` for `dy w^T`. Kept across steps until the weight changes; shared
/// by every `StepLinear` of a variable weight.
pub struct PackCache {
    /// The weight's change counter if it is a `Var` (which the optimisers change in place). Any
    /// other tensor is immutable (a target network's snapshot), so its panels never go stale.
    variable: Option<Arc<AtomicU64>>,
    slots: Arc<Slots>,
}

impl PackCache {
    /// The cache of the weight `w`'s panels (the values themselves come with each product).
    pub fn new(w: &Tensor) -> Self {
        let variable = w.is_variable();
        Self {
            variable: variable.then(|| counter(w.id())),
            slots: if variable {
                shared_slots(w.id())
            } else {
                Arc::default()
            },
        }
    }

    /// The `[m, k]` panels of `w` in `slot`, made again (in their old allocation) if the
    /// weight changed.
    fn panels(
        &self,
        slot: &Mutex<Slot>,
        w: &[f32],
        (m, k): (usize, usize),
        make: impl FnOnce(Vec<f32>) -> Panels,
    ) -> Arc<Panels> {
        let version = self
            .variable
            .as_ref()
            .map_or(0, |c| c.load(Ordering::Acquire));
        let spots = spot_check(w);
        let mut slot = slot.lock().expect("pack cache lock");
        if let Some(p) = &slot.panels {
            if slot.version == version && (p.m, p.k) == (m, k) && slot.spots == spots {
                return p.clone();
            }
        }
        let buf = slot
            .panels
            .take()
            .and_then(|p| Arc::try_unwrap(p).ok())
            .map(|p| p.data)
            .unwrap_or_default();
        let p = Arc::new(make(buf));
        *slot = Slot {
            version,
            spots,
            panels: Some(p.clone()),
        };
        p
    }

    /// `x w` as row-major `[rows, out]` for `x` with row stride `xs`, or None where gemm must
    /// compute it (see the module's notes).
    pub fn forward(
        &self,
        w: &[f32],
        (inp, out): (usize, usize),
        x: &[f32],
        xs: usize,
        rows: usize,
    ) -> Option<Vec<f32>> {
        // gemm's view: `[out, in] x [in, rows]`, lhs `w^T` (column stride `out`), rhs `x^T`.
        if !one_thread() || !avx512() || !main_path(out, rows, inp, out, 1) {
            return None;
        }
        let panels = self.panels(&self.slots.forward, w, (out, inp), |buf| {
            Panels::pack(buf, out, inp, w, 1, out)
        });
        Some(panels.product(x, xs, rows, depth_chunk(out, rows, inp)))
    }

    /// `dy w^T` as row-major `[rows, in]`, or None where gemm must compute it. `transposed`:
    /// the product gemm would have computed is `(w dy^T)^T` (see `step::input_grad`), whose
    /// path and depth chunk are those of `[rows, out] x [out, in]`.
    pub fn input_grad(
        &self,
        w: &[f32],
        (inp, out): (usize, usize),
        dy: &[f32],
        rows: usize,
        transposed: bool,
    ) -> Option<Vec<f32>> {
        let (path, kc) = if transposed {
            (main_path(rows, inp, out, 1, 1), depth_chunk(rows, inp, out))
        } else {
            (main_path(inp, rows, out, 1, 1), depth_chunk(inp, rows, out))
        };
        if !one_thread() || !avx512() || !path || inp * out > BACKWARD_MAX {
            return None;
        }
        let panels = self.panels(&self.slots.backward, w, (inp, out), |buf| {
            Panels::pack(buf, inp, out, w, out, 1)
        });
        Some(panels.product(dy, out, rows, kc))
    }
}

/// A weight's panels remade block by block while an optimiser updates it in place: each block
/// of [`Repack::ROWS`] rows goes into the panels as soon as it is updated, while it is in
/// cache, instead of the whole weight being read again from memory at its next product
/// (`benches/NOTES.md` entry 16). The panels' bits are those of a fresh pack.
pub struct Repack {
    counter: Arc<AtomicU64>,
    slots: Arc<Slots>,
    /// The panels of `w^T` (`[out, in]`) and of `w` (`[in, out]`) in use, taken out of their
    /// slots until [`Repack::finish`]; a repack dropped before leaves the slots empty, so that
    /// the next product packs afresh.
    forward: Option<Panels>,
    backward: Option<Panels>,
    out: usize,
}

impl Repack {
    /// The rows of a block: one panel of `w`.
    pub const ROWS: usize = MR;

    /// The repack of the weight `w` `[in, out]`, or None where no product reads panels of it
    /// (its next product, if any, packs them).
    pub fn begin(w: &Tensor) -> Option<Self> {
        if !w.is_variable() || w.dtype() != candle_core::DType::F32 || !avx512() {
            return None;
        }
        let (inp, out) = w.dims2().ok()?;
        let slots = {
            let map = SHARED.lock().unwrap_or_else(|e| e.into_inner());
            map.get(&w.id()).and_then(Weak::upgrade)?
        };
        let take = |slot: &Mutex<Slot>, dims: (usize, usize)| {
            let mut slot = slot.lock().expect("pack cache lock");
            let panels = slot.panels.take()?;
            if (panels.m, panels.k) != dims {
                slot.panels = Some(panels);
                return None;
            }
            Arc::try_unwrap(panels)
                .map_err(|shared| slot.panels = Some(shared))
                .ok()
        };
        let forward = take(&slots.forward, (out, inp));
        let backward = take(&slots.backward, (inp, out));
        if forward.is_none() && backward.is_none() {
            return None;
        }
        Some(Self {
            counter: counter(w.id()),
            slots,
            forward,
            backward,
            out,
        })
    }

    /// Rows `row0..` of the updated weight (`row0` a multiple of [`Repack::ROWS`], the block
    /// [`Repack::ROWS`] rows or the weight's last ones) into both panels.
    pub fn rows_done(&mut self, row0: usize, block: &[f32]) {
        let out = self.out;
        let n = block.len() / out;
        assert!(
            row0.is_multiple_of(MR) && n <= MR && n * out == block.len(),
            "repack: a block of whole rows at a panel's start"
        );
        if let Some(f) = &mut self.forward {
            fill_panel_columns(&mut f.data, out, f.k, row0..row0 + n, block, out);
        }
        if let Some(b) = &mut self.backward {
            assert!(
                n == MR.min(b.m - row0),
                "repack: a block short of its panel"
            );
            let panel = &mut b.data[row0 * out..][..out * MR];
            fill_transposed(panel, n, out, block, out, 1);
        }
    }

    /// The panels back in their slots, current for the weight `w` as updated (every row
    /// passed to [`Repack::rows_done`]); records the change as [`weight_changed`] does.
    pub fn finish(self, w: &[f32]) {
        let version = self.counter.fetch_add(1, Ordering::AcqRel) + 1;
        let spots = spot_check(w);
        for (slot, panels) in [
            (&self.slots.forward, self.forward),
            (&self.slots.backward, self.backward),
        ] {
            if let Some(panels) = panels {
                *slot.lock().expect("pack cache lock") = Slot {
                    version,
                    spots,
                    panels: Some(Arc::new(panels)),
                };
            }
        }
    }
}

/// The microkernel's peak: a `[size, size] x [size, size]` f32 product on the calling
/// thread, computed as the model's forward products are (the left operand prepacked into
/// panels once, the right one read in place, `block` columns per call like a step's rows).
/// Without the panels (a narrower path, forced or the CPU's) the same product goes through
/// gemm on that path, whose packing is a `1 / size` share of its work.
pub struct PeakProduct {
    size: usize,
    block: usize,
    w: Vec<f32>,
    x: Vec<f32>,
    panels: Option<Panels>,
}

impl PeakProduct {
    /// The operands, and the left one's panels.
    pub fn new(size: usize, block: usize) -> Self {
        let values = |seed: usize| -> Vec<f32> {
            (0..size * size)
                .map(|i| ((i * 7 + seed) % 17) as f32 / 17.0 - 0.5)
                .collect()
        };
        let (w, x) = (values(1), values(2));
        let panels = avx512().then(|| Panels::pack(Vec::new(), size, size, &w, 1, size));
        Self {
            size,
            block: block.max(1),
            w,
            x,
            panels,
        }
    }

    /// FLOPs of one product (a multiply-add counted as two).
    pub fn flops(&self) -> f64 {
        2.0 * (self.size as f64).powi(3)
    }

    /// One product; returns an element of it (so that it is not optimised away).
    pub fn run(&self) -> f32 {
        let size = self.size;
        match &self.panels {
            Some(p) => {
                let kc = depth_chunk(size, self.block, size);
                let mut sink = 0.0;
                for col in (0..size).step_by(self.block) {
                    let n = self.block.min(size - col);
                    sink += p.product(&self.x[col * size..], size, n, kc)[0];
                }
                sink
            }
            None => {
                let (x, w) = ((&self.x[..], size, 1), (&self.w[..], size, 1));
                crate::model::fused::gemm_product(size, size, size, x, w)[0]
            }
        }
    }
}

/// Whether candle's products run on one thread (as runs do, one per core); with more, gemm
/// would split a product over threads and the panels' one-thread loop would be slower.
#[cfg(not(test))]
fn one_thread() -> bool {
    candle_core::utils::get_num_threads() == 1
}

/// The unit tests check the panels whatever the test runner's thread count.
#[cfg(test)]
fn one_thread() -> bool {
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng as _, SeedableRng};

    /// gemm's `a b` (`a` `[m, k]`, `b` `[k, n]`, each `(values, row stride, column stride)`)
    /// as row-major `[m, n]`: the product the step computes where there are no panels.
    fn gemm_ref(
        m: usize,
        n: usize,
        k: usize,
        a: (&[f32], usize, usize),
        b: (&[f32], usize, usize),
    ) -> Vec<f32> {
        crate::model::fused::gemm_product(m, n, k, a, b)
    }

    fn random(n: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// Whether a test of the panels is skipped (saying so): they exist only on the AVX-512
    /// path.
    fn skipped() -> bool {
        use crate::model::kernels::{self, Kernels};
        if avx512() {
            return false;
        }
        if Kernels::Avx512.supported() {
            let path = kernels::selected().name();
            eprintln!("skipped: {} forces the {path} path", kernels::ENV);
        } else {
            eprintln!("skipped: CPU lacks AVX-512");
        }
        true
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// Every product the step computes with panels has gemm's bits: forward `x w` (also with
    /// `x` a column block of a wider state), and `dy w^T` in both of gemm's forms, over
    /// shapes with partial panels and column blocks, several depth chunks, and the sizes the
    /// models use.
    #[test]
    fn panels_give_gemms_bits() {
        if skipped() {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let shapes = [
            (64, 128, 512),
            (64, 128, 128),
            (64, 128, 5),
            (64, 512, 2048),
            (64, 2048, 512),
            (64, 64, 256),
            (2, 128, 512),
            (7, 33, 132),
            (13, 300, 70),
            (64, 3, 40),
            (64, 1100, 17),
        ];
        for (rows, inp, out) in shapes {
            let w = random(inp * out, &mut rng);
            let wt = Tensor::from_slice(&w, (inp, out), &candle_core::Device::Cpu).unwrap();
            let cache = PackCache::new(&wt);
            // Forward, x contiguous and as columns 3.. of a wider buffer.
            for xs in [inp, inp + 5] {
                let x = random(rows * xs, &mut rng);
                let xo = &x[xs - inp..];
                let want = gemm_ref(rows, out, inp, (xo, xs, 1), (&w, out, 1));
                if let Some(got) = cache.forward(&w, (inp, out), xo, xs, rows) {
                    assert!(
                        same_bits(&got, &want),
                        "forward {rows}x{inp}x{out}, xs {xs}"
                    );
                } else {
                    assert!(!main_path(out, rows, inp, out, 1));
                }
            }
            // Input gradient in both forms.
            let dy = random(rows * out, &mut rng);
            let want = gemm_ref(rows, inp, out, (&dy, out, 1), (&w, 1, out));
            if let Some(got) = cache.input_grad(&w, (inp, out), &dy, rows, false) {
                assert!(same_bits(&got, &want), "input grad {rows}x{inp}x{out}");
            }
            let t = gemm_ref(inp, rows, out, (&w, out, 1), (&dy, 1, out));
            let want: Vec<f32> = (0..rows * inp)
                .map(|e| t[(e % inp) * rows + e / inp])
                .collect();
            if let Some(got) = cache.input_grad(&w, (inp, out), &dy, rows, true) {
                assert!(
                    same_bits(&got, &want),
                    "transposed input grad {rows}x{inp}x{out}"
                );
            }
        }
    }

    /// The weight gradient packed straight from a tape's records has the bits of gemm's
    /// `x^T dy` over the stacked records: records of unequal lengths, `x` read as a column
    /// block of a wider matrix, partial panels and column blocks, several depth chunks, the
    /// sizes the models use; None where gemm takes another path.
    #[test]
    fn weight_grad_from_records_gives_gemms_bits() {
        if skipped() {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let cases: [(usize, usize, &[usize]); 7] = [
            (128, 384, &[32; 8]),
            (512, 2048, &[64; 5]),
            (130, 210, &[7, 33, 64, 1]),
            (64, 3, &[20, 20]),
            (17, 700, &[300, 400, 350]),
            (5, 7, &[1, 1]),
            (1, 64, &[30]),
        ];
        for (inp, out, rows) in cases {
            let wide = inp + 3;
            let xs: Vec<Vec<f32>> = rows.iter().map(|&r| random(r * wide, &mut rng)).collect();
            let dys: Vec<Vec<f32>> = rows.iter().map(|&r| random(r * out, &mut rng)).collect();
            let x: Vec<f32> = xs
                .iter()
                .flat_map(|x| x.chunks_exact(wide).flat_map(|row| row[3..].to_vec()))
                .collect();
            let dy: Vec<f32> = dys.concat();
            let n = x.len() / inp;
            let want = gemm_ref(inp, out, n, (&x, 1, inp), (&dy, out, 1));
            let records: Vec<(&[f32], usize)> = xs.iter().map(|x| (&x[3..], wide)).collect();
            let dyr: Vec<&[f32]> = dys.iter().map(|d| &d[..]).collect();
            match weight_grad(&records, &dyr, inp, out) {
                Some(got) => assert!(same_bits(&got, &want), "{inp}x{out}, rows {rows:?}"),
                None => assert!(
                    !main_path(out, inp, n, out, inp) || out < 64,
                    "{inp}x{out}: no panels"
                ),
            }
        }
    }

    /// Both packs put `a(i, kk)` at row `i % MR` of column `kk` of panel `i / MR`, and zeros
    /// below the last row: the copying pack of `w^T`, and the transposing one of `w` over
    /// whole 16 x 16 tiles (in registers) and partial ones.
    #[test]
    fn packs_follow_the_panel_layout() {
        if skipped() {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for (m, k) in [(128, 512), (64, 16), (33, 47), (16, 17), (70, 130), (5, 3)] {
            let w = random(m * k, &mut rng);
            // `w` itself ([m, k], rows of k) and `w^T` read from the transposed copy.
            let wt: Vec<f32> = (0..k * m).map(|e| w[(e % m) * k + e / m]).collect();
            for (panels, what) in [
                (Panels::pack(Vec::new(), m, k, &w, k, 1), "transposing"),
                (Panels::pack(vec![1.0; 3], m, k, &wt, 1, m), "copying"),
            ] {
                assert_eq!(panels.data.len(), m.div_ceil(MR) * k * MR, "{what} {m}x{k}");
                for (e, &v) in panels.data.iter().enumerate() {
                    let (p, kk, r) = (e / (k * MR), e % (k * MR) / MR, e % MR);
                    let i = p * MR + r;
                    let want = if i < m { w[i * k + kk] } else { 0.0 };
                    assert_eq!(v.to_bits(), want.to_bits(), "{what} {m}x{k} at ({i}, {kk})");
                }
            }
        }
    }

    /// A repack dropped before it finishes leaves no stale panels: the next products pack
    /// afresh. A weight without panels in use has no repack.
    #[test]
    fn an_unfinished_repack_leaves_fresh_packs() {
        if skipped() {
            return;
        }
        let (rows, inp, out) = (64, 70, 130);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let w = random(inp * out, &mut rng);
        let x = random(rows * inp, &mut rng);
        let var = candle_core::Var::from_slice(&w, (inp, out), &candle_core::Device::Cpu).unwrap();
        assert!(Repack::begin(var.as_tensor()).is_none(), "no panels yet");
        let cache = PackCache::new(var.as_tensor());
        cache.forward(&w, (inp, out), &x, inp, rows).unwrap();
        let mut repack = Repack::begin(var.as_tensor()).expect("panels in use");
        let changed: Vec<f32> = w.iter().map(|v| v * 0.5).collect();
        repack.rows_done(0, &changed[..Repack::ROWS * out]);
        drop(repack);
        let got = cache.forward(&changed, (inp, out), &x, inp, rows).unwrap();
        let want = gemm_ref(rows, out, inp, (&x, inp, 1), (&changed, out, 1));
        assert!(
            same_bits(&got, &want),
            "a stale panel after an unfinished repack"
        );
    }

    /// A variable weight is repacked after `weight_changed`, and not after another weight's
    /// change; an immutable one is not repacked; a change made without `weight_changed` is
    /// caught by the spot check. (Element 1 lies between the spot check's elements, so a
    /// change of it alone shows whether the panels were made again.)
    #[test]
    fn panels_follow_weight_changes() {
        if skipped() {
            return;
        }
        let (rows, inp, out) = (64, 32, 80);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut w = random(inp * out, &mut rng);
        let x = random(rows * inp, &mut rng);
        let dev = candle_core::Device::Cpu;
        let var = candle_core::Var::from_slice(&w, (inp, out), &dev).unwrap();
        let other = candle_core::Var::from_slice(&w, (inp, out), &dev).unwrap();
        let frozen_w = Tensor::from_slice(&w, (inp, out), &dev).unwrap();
        let (cache, frozen) = (PackCache::new(var.as_tensor()), PackCache::new(&frozen_w));
        let product = |c: &PackCache, w: &[f32]| c.forward(w, (inp, out), &x, inp, rows).unwrap();
        let want = |w: &[f32]| gemm_ref(rows, out, inp, (&x, inp, 1), (w, out, 1));
        let before = product(&cache, &w);
        let kept = product(&frozen, &w);
        let spots = spot_check(&w);
        w[1] += 1.0;
        assert_eq!(
            spot_check(&w),
            spots,
            "element 1 is one of the spot check's"
        );
        weight_changed(other.as_tensor());
        assert!(
            same_bits(&product(&cache, &w), &before),
            "repacked at another weight's change"
        );
        assert!(
            same_bits(&product(&frozen, &w), &kept),
            "an immutable weight repacked"
        );
        weight_changed(var.as_tensor());
        assert!(
            same_bits(&product(&cache, &w), &want(&w)),
            "not repacked after the change"
        );
        w.iter_mut().for_each(|v| *v *= 2.0);
        assert!(
            same_bits(&product(&cache, &w), &want(&w)),
            "spot check missed a change"
        );
    }
}
