//! The whole step of a Q-network as one candle op (`benches/NOTES.md` entry 7): the summed
//! embeddings, the received message's path, every layer (LSTM with its batch norms, or GRU)
//! with its dropout, and the head, forward and backward, over host buffers with candle's CPU
//! GEMM called directly. In candle's graph a step is then one node instead of fifteen or more,
//! and candle's costs per node (a zero-filled gradient buffer and a sum for every input, an
//! allocation for every output) are paid once per step.
//!
//! The op computes what the per-op kernels it replaced computed (benches/NOTES.md entries 7
//! and 9), with the same kernels, the same products (gemm with the arguments of candle's
//! matmul, or gemm's microkernels over a weight's panels, `model::packed`, with the same
//! bits) and gradients summed as candle summed them, so runs keep their bits. Parameters
//! are read outside the graph and their gradients deferred to tapes ([`WeightTape`]): the
//! weight matrices' `(x, dy)` records go on each `Linear`'s tape, every vector parameter's
//! gradient on one [`ParamTape`] record per step. The embedding table is the op's first input,
//! so that candle records the op whenever the network is trainable, and returns the table's
//! gradient as usual.
//!
//! Output `[rows, S + out]`: per layer `h`, then for an LSTM `c` (before the cell batch norm),
//! then the head's output (Q-values, message logits). The next step reads its state from the
//! first `S` columns of this tensor (`S = 2 h L` for an LSTM, `h L` for a GRU).

use std::any::Any;
use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};

use super::fused::{
    self, cpu, gemm_product, with_matrix, Elem, LstmBnParams, LstmStep, Operand, ParamTape,
    WeightTape, LSTM_OUT,
};
use super::kernels::kernel;
use super::packed::PackCache;

type CResult<T> = candle_core::Result<T>;

/// A linear map as the step reads it: weight `[in, out]`, bias, and the tape of the weight's
/// deferred gradient (None for a frozen weight).
pub struct StepLinear {
    pub w: Tensor,
    pub b: Option<Tensor>,
    pub tape: Option<Arc<WeightTape>>,
    /// The weight's panels for gemm's microkernels, kept until the weight changes.
    pub packs: PackCache,
}

/// One recurrent layer.
pub enum StepLayer {
    /// `ih` (with bias) and `hh` (without), the batch-norm parameters if any.
    Lstm {
        ih: StepLinear,
        hh: StepLinear,
        bn: Option<Arc<LstmBnParams>>,
    },
    /// The input's map `x` to `[z | r | n]`, the state's `h_zr` to `[z | r]` and the
    /// candidate's `h_n` of `r h` (all with biases), as `fused::gru_gates` and
    /// `fused::gru_out` combine them.
    Gru {
        x: StepLinear,
        h_zr: StepLinear,
        h_n: StepLinear,
    },
}

/// The received message's path: `relu(linear(BN(sigmoid(m))))` (without BN: of `sigmoid(m)`).
pub struct StepMessage {
    /// `gamma`, `beta` and the epsilon of the batch norm.
    pub bn: Option<(Tensor, Tensor, f64)>,
    pub linear: StepLinear,
}

/// Everything a step reads besides its inputs; one per network.
pub struct StepNet {
    /// Agents: batch-norm statistics are per group of rows.
    pub groups: usize,
    pub hidden: usize,
    /// Input columns of the ids (state components, agent, previous action).
    pub n_inputs: usize,
    pub message: Option<StepMessage>,
    pub layers: Vec<StepLayer>,
    /// Epsilon of the LSTM batch norms.
    pub lstm_eps: f64,
    pub head: [StepLinear; 2],
    /// Every vector parameter in the order of the records on `tape`.
    vectors: Vec<Tensor>,
    tape: ParamTape,
    /// Whether the parameters are trainable (records are kept only then).
    trainable: bool,
}

impl StepNet {
    pub fn new(
        groups: usize,
        n_inputs: usize,
        message: Option<StepMessage>,
        layers: Vec<StepLayer>,
        lstm_eps: f64,
        head: [StepLinear; 2],
        trainable: bool,
    ) -> Self {
        let hidden = head[0].w.dims()[0];
        let mut vectors = Vec::new();
        if let Some(m) = &message {
            if let Some((gamma, beta, _)) = &m.bn {
                vectors.extend([gamma.clone(), beta.clone()]);
            }
            vectors.extend(m.linear.b.clone());
        }
        for l in &layers {
            match l {
                StepLayer::Lstm { ih, bn, .. } => {
                    vectors.extend(ih.b.clone());
                    if let Some(bn) = bn {
                        vectors.extend(bn.params.iter().cloned());
                    }
                }
                StepLayer::Gru { x, h_zr, h_n } => {
                    vectors.extend([x, h_zr, h_n].into_iter().filter_map(|l| l.b.clone()));
                }
            }
        }
        for lin in &head {
            vectors.extend(lin.b.clone());
        }
        Self {
            groups,
            hidden,
            n_inputs,
            message,
            layers,
            lstm_eps,
            head,
            vectors,
            tape: ParamTape::default(),
            trainable,
        }
    }

    /// Width of one layer's part of the packed state: `h` and `c` (LSTM) or `h` (GRU).
    pub fn layer_width(&self) -> usize {
        match self.layers.first() {
            Some(StepLayer::Gru { .. }) => self.hidden,
            _ => 2 * self.hidden,
        }
    }

    /// Width of the packed state.
    pub fn state_width(&self) -> usize {
        self.layer_width() * self.layers.len()
    }

    /// Width of the head's output.
    pub fn out_width(&self) -> usize {
        self.head[1].w.dims()[1]
    }

    /// Add the vector parameters' recorded gradients to `grads` (`weights = false`: drop them).
    pub fn collect(
        &self,
        grads: &mut candle_core::backprop::GradStore,
        weights: bool,
    ) -> CResult<()> {
        if weights {
            let refs: Vec<&Tensor> = self.vectors.iter().collect();
            self.tape.collect(&refs, grads)
        } else {
            self.tape.clear();
            Ok(())
        }
    }

    fn linears(&self) -> impl Iterator<Item = &StepLinear> {
        let msg = self.message.iter().map(|m| &m.linear);
        let rnn = self.layers.iter().flat_map(|l| match l {
            StepLayer::Lstm { ih, hh, .. } => vec![ih, hh],
            StepLayer::Gru { x, h_zr, h_n } => vec![x, h_zr, h_n],
        });
        msg.chain(rnn).chain(&self.head)
    }
}

/// Dropout masks of one step, as `layers::dropout` draws them (0 or `1 / (1 - p)`).
#[derive(Default)]
pub struct StepMasks {
    /// The inputs of layers 1.. (index `l - 1`).
    pub layers: Vec<Option<Vec<f32>>>,
    /// The head's input.
    pub head: Option<Vec<f32>>,
}

/// One step of `net`: from the embedding `table`, the `[rows, n_inputs]` offset `ids`, the
/// received `message` `[rows, C]` (None: the network has no channel or nothing arrives) and
/// the packed `state` (a previous step's output, or zeros `[rows, 2 h L]`), the packed output.
pub fn step(
    net: &Arc<StepNet>,
    table: &Tensor,
    ids: &Tensor,
    message: Option<&Tensor>,
    state: &Tensor,
    masks: StepMasks,
) -> CResult<Tensor> {
    net.tape.check_collected()?;
    for lin in net.linears() {
        if let Some(t) = &lin.tape {
            t.check_collected()?;
        }
    }
    let ids = ids.flatten_all()?.to_vec1::<u32>()?;
    let rows = table.dim(0)?;
    if let Some(&bad) = ids.iter().find(|&&i| i as usize >= rows) {
        candle_core::bail!("network step: id {bad} out of range for {rows} embedding rows")
    }
    let op = NetStep {
        net: net.clone(),
        ids,
        masks,
        acts: Mutex::new(None),
    };
    let table = table.contiguous()?;
    let state = state.contiguous()?;
    match message {
        Some(m) => table.apply_op3(&m.contiguous()?, &state, op),
        None => table.apply_op2(&state, op),
    }
}

struct NetStep {
    net: Arc<StepNet>,
    ids: Vec<u32>,
    masks: StepMasks,
    /// The forward pass's values the backward reads ([`Acts`] of the op's dtype).
    acts: Mutex<Option<Box<dyn Any + Send + Sync>>>,
}

/// A batch norm's `[gamma; beta]` as the forward read them, and its `(mean, inv_std)`.
type BnValues<T> = (Vec<T>, (Vec<T>, Vec<T>));

struct MessageActs<T> {
    sig: Vec<T>,
    bn: Option<BnValues<T>>,
    /// The linear map's input (the batch norm's output).
    u: Vec<T>,
    /// Its output after the ReLU.
    r: Vec<T>,
}

struct LayerActs<T> {
    /// The layer's input (after dropout).
    input: Vec<T>,
    /// Whether the layer's previous `h` was zeros (its products skipped).
    h_prev_zero: bool,
    cell: CellActs<T>,
}

enum CellActs<T> {
    Lstm(LstmActs<T>),
    Gru(GruActs<T>),
}

impl<T> CellActs<T> {
    /// The cell kernel's output; the layer's part of the next state (`h`, and an LSTM's `c`)
    /// leads each row.
    fn res(&self) -> &[T] {
        match self {
            CellActs::Lstm(acts) => &acts.res,
            CellActs::Gru(acts) => &acts.res,
        }
    }

    /// The row width of [`CellActs::res`].
    fn res_width(&self, h: usize) -> usize {
        match self {
            CellActs::Lstm(_) => LSTM_OUT * h,
            CellActs::Gru(_) => 2 * h,
        }
    }
}

struct LstmActs<T> {
    /// The two products (before their batch norms) and the previous `c`.
    a: Vec<T>,
    b: Vec<T>,
    c_prev: Vec<T>,
    /// The cell kernel's packed output `[rows, 7h]`.
    res: Vec<T>,
    step: LstmStep<T>,
    gb: Option<Vec<T>>,
}

struct GruActs<T> {
    /// The previous `h`.
    hp: Vec<T>,
    /// `fused::gru_gates`' outputs: `[z | r]` and `r h`, the candidate map's input.
    zr: Vec<T>,
    rh: Vec<T>,
    /// `fused::gru_out`'s output `[h' | n]`.
    res: Vec<T>,
}

struct Acts<T> {
    message: Option<MessageActs<T>>,
    layers: Vec<LayerActs<T>>,
    /// The head's input (after dropout) and its first layer's output.
    y: Vec<T>,
    z: Vec<T>,
}

/// `x w` for `x` `[rows, in]` given as an operand (row-major, or a column block of the state):
/// over the weight's panels where they apply, else through gemm; the same bits either way.
fn matmul<T: Elem>(x: Operand<T>, rows: usize, lin: &StepLinear) -> CResult<Vec<T>> {
    let (inp, out) = lin.w.dims2()?;
    with_matrix(&lin.w, |w| {
        // Panels need f32, a row-major weight and rows of `x` with unit column stride.
        if let (Some(wv), Some(xv), true) = (
            T::as_f32s(w.0),
            T::as_f32s(x.0),
            (w.1, w.2, x.2) == (out, 1, 1),
        ) {
            if let Some(y) = lin.packs.forward(wv, (inp, out), xv, x.1, rows) {
                return T::from_f32s(y);
            }
        }
        gemm_product(rows, out, inp, x, w)
    })
}

/// `x w + b`, then (`relu`) the ReLU.
fn linear<T: Elem>(lin: &StepLinear, x: &[T], rows: usize, relu: bool) -> CResult<Vec<T>> {
    let inp = x.len() / rows;
    let mut y = matmul((x, inp, 1), rows, lin)?;
    let out = y.len() / rows;
    match &lin.b {
        Some(b) => fused::add_rows(&mut y, &b.to_vec1::<T>()?, out, relu),
        None if relu => fused::add_rows(&mut y, &[], out, true),
        None => {}
    }
    Ok(y)
}

/// [`linear`], or for an input of zeros (`zero`) the bias alone, which is what the product
/// of zeros plus the bias gives.
fn linear_or_bias<T: Elem>(lin: &StepLinear, x: &[T], rows: usize, zero: bool) -> CResult<Vec<T>> {
    if !zero {
        return linear(lin, x, rows, false);
    }
    let out = lin.w.dim(1)?;
    let mut y = vec![T::zero(); rows * out];
    if let Some(b) = &lin.b {
        fused::add_rows(&mut y, &b.to_vec1::<T>()?, out, false);
    }
    Ok(y)
}

/// The input gradient `dy w^T` (for a large weight as `(w dy^T)^T`, see
/// [`fused::TRANSPOSED_DX_MIN`]): over the weight's panels where they apply, with the bits
/// of the product gemm would compute, else through gemm.
fn input_grad<T: Elem>(dy: &[T], rows: usize, lin: &StepLinear) -> CResult<Vec<T>> {
    let w = &lin.w;
    let (inp, out) = w.dims2()?;
    let transposed = w.elem_count() >= fused::TRANSPOSED_DX_MIN;
    with_matrix(w, |(wv, w_rs, w_cs)| {
        // Panels need f32 and a row-major weight (`dy` is contiguous).
        if let (Some(wf), Some(dyf), true) =
            (T::as_f32s(wv), T::as_f32s(dy), (w_rs, w_cs) == (out, 1))
        {
            if let Some(dx) = lin.packs.input_grad(wf, (inp, out), dyf, rows, transposed) {
                return T::from_f32s(dx);
            }
        }
        if transposed {
            let t = gemm_product(inp, rows, out, (wv, w_rs, w_cs), (dy, 1, out));
            let mut dx = vec![T::zero(); rows * inp];
            for (i, col) in t.chunks_exact(rows).enumerate() {
                for (r, &v) in col.iter().enumerate() {
                    dx[r * inp + i] = v;
                }
            }
            dx
        } else {
            gemm_product(rows, inp, out, (dy, out, 1), (wv, w_cs, w_rs))
        }
    })
}

kernel! {
/// `x * mask` elementwise (dropout forward, and its backward on the gradient).
fn apply_mask<T: Elem>(x: &mut [T], mask: &[f32]) {
    for (v, &m) in x.iter_mut().zip(mask) {
        *v *= T::from(m).expect("mask value");
    }
}
}

/// Record `(x, dy)` on a weight's tape (nothing for a frozen weight).
fn record<T: Elem>(lin: &StepLinear, x: Tensor, dy: Vec<T>, rows: usize) -> CResult<()> {
    record_tensor(lin, x, || host_tensor(dy, rows))
}

/// [`record`] with `dy` already a tensor (made only for a trainable weight).
fn record_tensor(lin: &StepLinear, x: Tensor, dy: impl FnOnce() -> CResult<Tensor>) -> CResult<()> {
    if let Some(tape) = &lin.tape {
        tape.entries().push((x, dy()?));
    }
    Ok(())
}

fn host_tensor<T: Elem>(v: Vec<T>, rows: usize) -> CResult<Tensor> {
    let cols = v.len() / rows;
    Tensor::from_vec(v, (rows, cols), &candle_core::Device::Cpu)
}

/// The columns `cols` of the row-major `x` (rows of `width`), as a contiguous matrix.
fn columns<T: Copy>(x: &[T], width: usize, cols: std::ops::Range<usize>) -> Vec<T> {
    let mut out = Vec::with_capacity(x.len() / width * cols.len());
    for row in x.chunks_exact(width) {
        out.extend_from_slice(&row[cols.clone()]);
    }
    out
}

/// The previous state as a layer reads it: the packed state, its row width, and the layer's
/// first column.
type PrevState<'a, T> = (&'a [T], usize, usize);

/// One LSTM layer's forward (`ih`, `hh`, the batch norms' parameters) from its input and the
/// previous `h` and `c` (products with a zero `h`, `h_prev_zero`, skipped).
fn lstm_layer<T: Elem>(
    (ih, hh, bn): (&StepLinear, &StepLinear, Option<&LstmBnParams>),
    mut step: LstmStep<T>,
    input: &[T],
    (st, sw, hc): PrevState<T>,
    h_prev_zero: bool,
    h: usize,
) -> CResult<LstmActs<T>> {
    let rows = st.len() / sw;
    let a = linear(ih, input, rows, false)?;
    let b = if h_prev_zero {
        vec![T::zero(); rows * 4 * h]
    } else {
        matmul((&st[hc..], sw, 1), rows, hh)?
    };
    let c_prev = columns(st, sw, hc + h..hc + 2 * h);
    let gb = bn.map(|bn| bn.packed::<T>()).transpose()?;
    let gb_pre = gb.as_ref().map(|g| &g[..16 * h]);
    let pre = fused::lstm_pre(&a, &b, gb_pre, h, &mut step);
    let gb_c = gb.as_ref().map_or(&[][..], |g| &g[16 * h..]);
    let res = fused::lstm_forward(&pre, &c_prev, gb_c, h, &mut step);
    Ok(LstmActs {
        a,
        b,
        c_prev,
        res,
        step,
        gb,
    })
}

/// One GRU layer's forward (`x`, `h_zr`, `h_n`) from its input and the previous `h`
/// (products with a zero `h`, `h_prev_zero`, skipped).
fn gru_layer<T: Elem>(
    (xl, h_zr, h_n): (&StepLinear, &StepLinear, &StepLinear),
    input: &[T],
    (st, sw, hc): PrevState<T>,
    h_prev_zero: bool,
    h: usize,
) -> CResult<GruActs<T>> {
    let rows = st.len() / sw;
    let xw = linear(xl, input, rows, false)?;
    let hp = columns(st, sw, hc..hc + h);
    // With a zero state `r h` is zeros too.
    let hzr = linear_or_bias(h_zr, &hp, rows, h_prev_zero)?;
    let (zr, rh) = fused::gru_gates(&xw, &hzr, &hp, h);
    let hn = linear_or_bias(h_n, &rh, rows, h_prev_zero)?;
    let res = fused::gru_out(&xw, &hn, &zr, &hp, h);
    Ok(GruActs { hp, zr, rh, res })
}

/// What one layer's backward reads and writes besides its own activations.
struct LayerGrad<'a, T> {
    rows: usize,
    h: usize,
    /// The layer's first column in the packed state.
    hc: usize,
    /// The gradient of the packed output, rows of `width`.
    grad: &'a [T],
    width: usize,
    /// The gradient of the layer's output `h` from above (the next layer or the head).
    d_above: &'a [T],
    /// The state input, and its gradient (rows of `sw`), written where it is on the graph.
    state: &'a Tensor,
    dstate: &'a mut [T],
    sw: usize,
    /// The layer's vector parameters' gradients, in the order of `StepNet::vectors`.
    vectors: Vec<T>,
}

impl<T: Elem> LayerGrad<'_, T> {
    /// Per row the gradient of the layer's `h` (from above and from the next step), then
    /// (`c`: an LSTM's) that of its `c` from the next step: `[rows, h]` or `[rows, 2h]`.
    fn d_out(&self, c: bool) -> Vec<T> {
        let (h, hc) = (self.h, self.hc);
        let w = if c { 2 * h } else { h };
        // Row by row in a row buffer, appended (benches/NOTES.md entry 11).
        let mut out = Vec::with_capacity(self.rows * w);
        let mut d = vec![T::zero(); w];
        let rows = self
            .grad
            .chunks_exact(self.width)
            .zip(self.d_above.chunks_exact(h));
        for (gr, da) in rows {
            for ((dv, &a), &b) in d[..h].iter_mut().zip(da).zip(&gr[hc..hc + h]) {
                *dv = a + b;
            }
            if c {
                d[h..].copy_from_slice(&gr[hc + h..hc + 2 * h]);
            }
            out.extend_from_slice(&d);
        }
        out
    }

    /// An LSTM layer (`ih`, `hh`, with batch norm or not): the input's gradient.
    fn lstm(
        &mut self,
        (ih, hh, bn): (&StepLinear, &StepLinear, bool),
        acts: LstmActs<T>,
        input: Vec<T>,
        h_prev_zero: bool,
    ) -> CResult<Vec<T>> {
        let LstmActs {
            a,
            b,
            c_prev,
            res,
            step,
            gb,
        } = acts;
        let (rows, h, hc) = (self.rows, self.h, self.hc);
        // The gradient of the layer's `h` and `c` (the cell kernel's other outputs are
        // internal values).
        let dout = self.d_out(true);
        let packed =
            fused::lstm_step_backward(&dout, &res, (&a, &b), &c_prev, gb.as_deref(), h, &step);
        let n = rows * 4 * h;
        let (da, db) = (&packed[..n], &packed[n..2 * n]);
        let dcp = &packed[2 * n..2 * n + rows * h];
        if ih.b.is_some() {
            self.vectors.extend(fused::column_sum(da, 4 * h));
        }
        if bn {
            self.vectors.extend_from_slice(&packed[2 * n + rows * h..]);
        }
        let dx = input_grad(da, rows, ih)?;
        // A state that is not on the graph (the first step's zeros) needs no gradient.
        if self.state.track_op() {
            let dh_prev = input_grad(db, rows, hh)?;
            for ((ds, dh), dc) in self
                .dstate
                .chunks_exact_mut(self.sw)
                .zip(dh_prev.chunks_exact(h))
                .zip(dcp.chunks_exact(h))
            {
                ds[hc..hc + h].copy_from_slice(dh);
                ds[hc + h..hc + 2 * h].copy_from_slice(dc);
            }
        }
        // The products' records are views of the kernel's output, not copies.
        let len = packed.len();
        let packed = Tensor::from_vec(packed, len, self.state.device())?;
        let part = |start| packed.narrow(0, start, n)?.reshape((rows, 4 * h));
        record_tensor(ih, host_tensor(input, rows)?, || part(0))?;
        // A zero state's record adds only zeros: leaving it out gives the same gradient (its
        // bits can differ where the shorter sum changes gemm's blocking of it). Kept where it
        // is the weight's only use, which then gets its zero gradient as before.
        let only_use = hh.tape.as_ref().is_some_and(|t| t.is_empty());
        if !h_prev_zero || only_use {
            record_tensor(hh, self.state.narrow(1, hc, h)?.detach(), || part(n))?;
        }
        Ok(dx)
    }

    /// A GRU layer (`x`, `h_zr`, `h_n`): the input's gradient.
    fn gru(
        &mut self,
        (xl, h_zr, h_n): (&StepLinear, &StepLinear, &StepLinear),
        acts: GruActs<T>,
        input: Vec<T>,
    ) -> CResult<Vec<T>> {
        let GruActs { hp, zr, rh, res } = acts;
        let (rows, h, hc) = (self.rows, self.h, self.hc);
        // The gradient of `h'` (the candidate `n` is an internal value).
        let dh = self.d_out(false);
        // `[d pre_n | d z | d h]`.
        let d_out = fused::gru_out_backward(&dh, &res, &zr, &hp, h);
        // Gradients that candle would sum from +0 get that sum (for the bits of -0).
        let mut dhn = Vec::with_capacity(rows * h);
        for row in d_out.chunks_exact(3 * h) {
            dhn.extend(row[..h].iter().map(|&v| T::zero() + v));
        }
        let drh = input_grad(&dhn, rows, h_n)?;
        // `[d pre_zr (2h) | d h (h)]`.
        let p3 = fused::gru_gates_backward(&d_out, &drh, &zr, &hp, h);
        let mut dzr = Vec::with_capacity(rows * 2 * h);
        for r3 in p3.chunks_exact(3 * h) {
            dzr.extend(r3[..2 * h].iter().map(|&v| T::zero() + v));
        }
        // The input map's gradient: each part is one half's (the other's is +0).
        let mut dxw = Vec::with_capacity(rows * 3 * h);
        for (zr, n) in dzr.chunks_exact(2 * h).zip(dhn.chunks_exact(h)) {
            dxw.extend_from_slice(zr);
            dxw.extend_from_slice(n);
        }
        for (lin, d, f) in [(xl, &dxw, 3 * h), (h_zr, &dzr, 2 * h), (h_n, &dhn, h)] {
            if lin.b.is_some() {
                self.vectors.extend(fused::column_sum(d, f));
            }
        }
        let dx = input_grad(&dxw, rows, xl)?;
        if self.state.track_op() {
            let dh_zr = input_grad(&dzr, rows, h_zr)?;
            for ((ds, a), r3) in self
                .dstate
                .chunks_exact_mut(self.sw)
                .zip(dh_zr.chunks_exact(h))
                .zip(p3.chunks_exact(3 * h))
            {
                let d = ds[hc..hc + h].iter_mut().zip(a).zip(&r3[2 * h..]);
                for ((dv, &a), &b) in d {
                    *dv = a + b;
                }
            }
        }
        // A zero state's records are kept, unlike the LSTM's: leaving them out shortens the
        // collection's sum, which can change gemm's blocking of it and so the bits of the
        // per-op GRU this replaced (switch: 96 rows).
        record(xl, host_tensor(input, rows)?, dxw, rows)?;
        record(h_zr, host_tensor(hp, rows)?, dzr, rows)?;
        record(h_n, host_tensor(rh, rows)?, dhn, rows)?;
        Ok(dx)
    }
}

impl NetStep {
    fn rows(&self) -> usize {
        self.ids.len() / self.net.n_inputs
    }

    fn forward<T: Elem>(
        &self,
        table: &[T],
        message: Option<&[T]>,
        state: (&CpuStorage, &Layout),
    ) -> CResult<Vec<T>> {
        let net = &*self.net;
        let (h, g, rows) = (net.hidden, net.groups, self.rows());
        let (sw, width) = (state.1.dims()[1], net.state_width() + net.out_width());
        let mut x = fused::gather_sum(table, &self.ids, h, net.n_inputs);
        let mut msg_acts = None;
        if let (Some(m), Some(path)) = (message, &net.message) {
            let c = m.len() / rows;
            // The DRU's sigmoid sits at the receiver.
            let sig = fused::sigmoid_exact(m);
            let (u, bn) = match &path.bn {
                Some((gamma, beta, eps)) => {
                    let gb = Tensor::cat(&[gamma, beta], 0)?.to_vec1::<T>()?;
                    let (u, stats) = fused::batch_norm_forward(&sig, &gb, c, g, *eps);
                    (u, Some((gb, stats)))
                }
                None => (sig.clone(), None),
            };
            let r = linear(&path.linear, &u, rows, true)?;
            for (xv, &rv) in x.iter_mut().zip(&r) {
                *xv += rv;
            }
            msg_acts = Some(MessageActs { sig, bn, u, r });
        }
        let st = fused::view(T::cpu_storage_as_slice(state.0)?, state.1, "network step")?;
        let mut layers = Vec::with_capacity(net.layers.len());
        let mut input = x;
        let lw = net.layer_width();
        for (l, layer) in net.layers.iter().enumerate() {
            if let Some(Some(mask)) = l.checked_sub(1).map(|i| &self.masks.layers[i]) {
                apply_mask(&mut input, mask);
            }
            let hc = lw * l;
            // The first step's state is zeros, and so are its products (gemm's would be +0
            // everywhere: it sums from +0, and +0 + -0 = +0).
            let h_prev_zero = st
                .chunks_exact(sw)
                .all(|r| r[hc..hc + h].iter().all(|&v| v == T::zero()));
            let prev = (st, sw, hc);
            let cell = match layer {
                StepLayer::Lstm { ih, hh, bn } => {
                    let step = LstmStep::new(g, net.lstm_eps, bn.is_some());
                    let layer = (ih, hh, bn.as_deref());
                    CellActs::Lstm(lstm_layer(layer, step, &input, prev, h_prev_zero, h)?)
                }
                StepLayer::Gru { x, h_zr, h_n } => {
                    CellActs::Gru(gru_layer((x, h_zr, h_n), &input, prev, h_prev_zero, h)?)
                }
            };
            let h_new = columns(cell.res(), cell.res_width(h), 0..h);
            layers.push(LayerActs {
                input: std::mem::replace(&mut input, h_new),
                h_prev_zero,
                cell,
            });
        }
        let mut y = input;
        if let Some(mask) = &self.masks.head {
            apply_mask(&mut y, mask);
        }
        let z = linear(&net.head[0], &y, rows, true)?;
        let q = linear(&net.head[1], &z, rows, false)?;
        // The packed output, row by row: each layer's part of the next state (`h`, and an
        // LSTM's `c`, which lead each row of its kernel's output), then the heads' values.
        // Appended, not written over a zero-filled buffer (benches/NOTES.md entry 11).
        let mut out = Vec::with_capacity(rows * width);
        for r in 0..rows {
            for la in &layers {
                let rw = la.cell.res_width(h);
                out.extend_from_slice(&la.cell.res()[r * rw..r * rw + lw]);
            }
            out.extend_from_slice(&q[r * net.out_width()..(r + 1) * net.out_width()]);
        }
        let acts = Acts {
            message: msg_acts,
            layers,
            y,
            z,
        };
        *self.acts.lock().unwrap_or_else(|e| e.into_inner()) = Some(Box::new(acts));
        Ok(out)
    }

    /// `(d table, d message, d state)` from the gradient of the packed output.
    fn backward<T: Elem>(
        &self,
        grad: &[T],
        table_rows: usize,
        state: &Tensor,
    ) -> CResult<[Tensor; 3]> {
        let net = &*self.net;
        let (h, g, rows) = (net.hidden, net.groups, self.rows());
        let (s0, out_w) = (net.state_width(), net.out_width());
        let width = s0 + out_w;
        let sw = state.dim(1)?;
        let acts = self
            .acts
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .and_then(|a| a.downcast::<Acts<T>>().ok())
            .ok_or_else(|| {
                candle_core::Error::Msg("network step: backward without its forward".into())
            })?;
        let Acts {
            message,
            mut layers,
            y,
            z,
        } = *acts;
        // The head.
        let d2 = columns(grad, width, s0..width);
        let db2 = fused::column_sum(&d2, out_w);
        let mut dz = input_grad(&d2, rows, &net.head[1])?;
        fused::relu_mask(&mut dz, &z);
        record(&net.head[1], host_tensor(z, rows)?, d2, rows)?;
        let db1 = fused::column_sum(&dz, h);
        let mut dy = input_grad(&dz, rows, &net.head[0])?;
        record(&net.head[0], host_tensor(y, rows)?, dz, rows)?;
        if let Some(mask) = &self.masks.head {
            apply_mask(&mut dy, mask);
        }
        // The layers, top down. `d_above`: the gradient of the layer's output from above.
        let mut d_above = dy;
        let mut dstate = vec![T::zero(); rows * sw];
        let mut layer_vectors = Vec::with_capacity(net.layers.len());
        let lw = net.layer_width();
        for (l, layer) in net.layers.iter().enumerate().rev() {
            let la = layers.pop().expect("one record per layer");
            let mut lg = LayerGrad {
                rows,
                h,
                hc: lw * l,
                grad,
                width,
                d_above: &d_above,
                state,
                dstate: &mut dstate,
                sw,
                vectors: Vec::new(),
            };
            let mut dx = match (layer, la.cell) {
                (StepLayer::Lstm { ih, hh, bn }, CellActs::Lstm(acts)) => {
                    lg.lstm((ih, hh, bn.is_some()), acts, la.input, la.h_prev_zero)?
                }
                (StepLayer::Gru { x, h_zr, h_n }, CellActs::Gru(acts)) => {
                    lg.gru((x, h_zr, h_n), acts, la.input)?
                }
                _ => candle_core::bail!("network step: layer and activations of two kinds"),
            };
            layer_vectors.push(lg.vectors);
            if let Some(Some(mask)) = l.checked_sub(1).map(|i| &self.masks.layers[i]) {
                apply_mask(&mut dx, mask);
            }
            d_above = dx;
        }
        layer_vectors.reverse();
        // The first layer's input: the embeddings plus the message path's output.
        let dtable = fused::scatter_add(&d_above, &self.ids, h, net.n_inputs, table_rows);
        let mut vectors: Vec<T> = Vec::new();
        let mut dmsg = None;
        if let (Some(ma), Some(path)) = (message, &net.message) {
            let c = ma.sig.len() / rows;
            let mut dr = d_above;
            fused::relu_mask(&mut dr, &ma.r);
            let dbm = fused::column_sum(&dr, h);
            let du = input_grad(&dr, rows, &path.linear)?;
            record(&path.linear, host_tensor(ma.u, rows)?, dr, rows)?;
            let mut dm = match &ma.bn {
                Some((gb, st)) => {
                    let (mut dm, mut dgb) = (Vec::new(), vec![T::zero(); 2 * c]);
                    let stats = (&st.0[..], &st.1[..]);
                    fused::bn_backward(&du, &ma.sig, gb, stats, c, g, &mut dm, &mut dgb);
                    vectors.extend(dgb);
                    dm
                }
                None => du,
            };
            fused::through_sigmoid(&mut dm, &ma.sig);
            if path.linear.b.is_some() {
                vectors.extend(dbm);
            }
            dmsg = Some(host_tensor(dm, rows)?);
        } else if let Some(path) = &net.message {
            // No message arrived: the path's parameters get a zero gradient from this step
            // (the rollouts always pass one, zeros at the first step).
            let c = path.linear.w.dim(0)?;
            let n =
                2 * c * usize::from(path.bn.is_some()) + h * usize::from(path.linear.b.is_some());
            vectors.resize(n, T::zero());
        }
        for v in layer_vectors {
            vectors.extend(v);
        }
        for (lin, db) in net.head.iter().zip([db1, db2]) {
            if lin.b.is_some() {
                vectors.extend(db);
            }
        }
        if net.trainable {
            let n = vectors.len();
            net.tape
                .entries()
                .push(Tensor::from_vec(vectors, n, state.device())?);
        }
        let dmsg = match dmsg {
            Some(d) => d,
            None => Tensor::zeros((rows, 0), state.dtype(), state.device())?,
        };
        Ok([
            host_tensor(dtable, table_rows)?,
            dmsg,
            host_tensor(dstate, rows)?,
        ])
    }
}

impl NetStep {
    /// Forward in the dtype of the table.
    fn cpu_forward(
        &self,
        table: (&CpuStorage, &Layout),
        message: Option<(&CpuStorage, &Layout)>,
        state: (&CpuStorage, &Layout),
    ) -> CResult<(CpuStorage, Shape)> {
        fn run<T: Elem>(
            op: &NetStep,
            table: (&CpuStorage, &Layout),
            message: Option<(&CpuStorage, &Layout)>,
            state: (&CpuStorage, &Layout),
        ) -> CResult<CpuStorage> {
            let name = "network step";
            let t = fused::view(T::cpu_storage_as_slice(table.0)?, table.1, name)?;
            let m = match message {
                Some((s, l)) => Some(fused::view(T::cpu_storage_as_slice(s)?, l, name)?),
                None => None,
            };
            Ok(T::to_cpu_storage_owned(op.forward(t, m, state)?))
        }
        let width = self.net.state_width() + self.net.out_width();
        let shape = Shape::from((self.rows(), width));
        let out = match table.0 {
            CpuStorage::F32(_) => run::<f32>(self, table, message, state)?,
            CpuStorage::F64(_) => run::<f64>(self, table, message, state)?,
            _ => candle_core::bail!("network step: f32 or f64 only"),
        };
        Ok((out, shape))
    }

    fn tensor_backward(
        &self,
        table: &Tensor,
        state: &Tensor,
        grad: &Tensor,
    ) -> CResult<[Tensor; 3]> {
        fn run<T: Elem>(
            op: &NetStep,
            table_rows: usize,
            state: &Tensor,
            grad: &Tensor,
        ) -> CResult<[Tensor; 3]> {
            let (guard, layout) = grad.storage_and_layout();
            let g = fused::view(
                T::cpu_storage_as_slice(cpu(&guard)?)?,
                layout,
                "network step",
            )?;
            op.backward(g, table_rows, state)
        }
        let grad = grad.contiguous()?;
        let rows = table.dim(0)?;
        match grad.dtype() {
            candle_core::DType::F32 => run::<f32>(self, rows, state, &grad),
            candle_core::DType::F64 => run::<f64>(self, rows, state, &grad),
            d => candle_core::bail!("network step: f32 or f64 only, not {d:?}"),
        }
    }
}

/// `(table, message, state)`.
impl CustomOp3 for NetStep {
    fn name(&self) -> &'static str {
        "network-step"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        self.cpu_forward((s1, l1), Some((s2, l2)), (s3, l3))
    }

    fn bwd(
        &self,
        table: &Tensor,
        _message: &Tensor,
        state: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let [dt, dm, ds] = self.tensor_backward(table, state, grad)?;
        Ok((Some(dt), Some(dm), Some(ds)))
    }
}

/// `(table, state)`: no message.
impl CustomOp2 for NetStep {
    fn name(&self) -> &'static str {
        "network-step"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        self.cpu_forward((s1, l1), None, (s2, l2))
    }

    fn bwd(
        &self,
        table: &Tensor,
        state: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>)> {
        let [dt, _, ds] = self.tensor_backward(table, state, grad)?;
        Ok((Some(dt), Some(ds)))
    }
}
