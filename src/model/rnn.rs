//! Recurrent cells of the reference code (docs/reference-code.md §2.2): LSTM with optional recurrent batch
//! normalisation (Cooijmans et al.) and the GRU variant, stacked in layers.

use std::sync::Arc;

use candle_core::Tensor;
use candle_nn::ops::sigmoid;
use serde::{Deserialize, Serialize};

use super::fused;
use super::layers::{dropout, BatchNorm, Linear};
use super::params::{Init, ParamSource};
use crate::error::Result;
use crate::rng::Rng;

/// The recurrent cell (`lstm`, `gru` in config files and flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RnnKind {
    Lstm,
    Gru,
}

impl RnnKind {
    /// "LSTM" or "GRU", for sentences.
    pub fn name(self) -> &'static str {
        match self {
            RnnKind::Lstm => "LSTM",
            RnnKind::Gru => "GRU",
        }
    }
}

/// Every parameter of the RNN block starts uniform in [-0.08, 0.08] (docs/reference-code.md §2.1).
const RNN_INIT: Init = Init::Uniform(-0.08, 0.08);

/// The recurrent state of every layer: `h[l]` (and `c[l]` for the LSTM), each `[rows, hidden]`.
#[derive(Clone)]
pub struct RnnState {
    pub h: Vec<Tensor>,
    pub c: Vec<Tensor>,
    /// The whole-network step's packed output (`model::step`), whose first columns are `h`
    /// and `c` of every layer; the next step reads its state from it.
    pub packed: Option<Tensor>,
    /// The top layer's gates of the step that made this state, detached, `[rows, k * hidden]`:
    /// LSTM input then forget gate (k = 2), GRU update gate (k = 1). Only the tensor-op path
    /// (`model.fused = false`) records them; None at the start and in the fused step.
    pub gates: Option<Tensor>,
}

impl RnnState {
    /// The top layer's output.
    pub fn top(&self) -> &Tensor {
        self.h.last().expect("at least one layer")
    }
}

struct LstmBn {
    ih: BatchNorm,
    hh: BatchNorm,
    cell: BatchNorm,
    /// The same six vectors for the whole-network step (`model::step`), which reads them
    /// outside candle's graph.
    fused: Arc<fused::LstmBnParams>,
}

impl LstmBn {
    fn with_fused(ih: BatchNorm, hh: BatchNorm, cell: BatchNorm) -> Self {
        let params = [
            &ih.gamma,
            &ih.beta,
            &hh.gamma,
            &hh.beta,
            &cell.gamma,
            &cell.beta,
        ];
        let fused = Arc::new(fused::LstmBnParams::new(params.map(Tensor::clone)));
        Self {
            ih,
            hh,
            cell,
            fused,
        }
    }
}

enum Cell {
    /// Gates in the order input, forget, output, candidate.
    Lstm {
        ih: Linear,
        hh: Linear,
        bn: Option<LstmBn>,
    },
    /// `zr` from input and state, candidate `n` with the reset gate applied to the state.
    Gru {
        x: Linear,
        h_zr: Linear,
        h_n: Linear,
    },
}

pub struct Rnn {
    kind: RnnKind,
    hidden: usize,
    cells: Vec<Cell>,
    dropout: f32,
}

impl Rnn {
    pub fn new(
        src: &mut dyn ParamSource,
        kind: RnnKind,
        hidden: usize,
        layers: usize,
        batch_norm: bool,
        dropout: f32,
    ) -> Result<Self> {
        let h = hidden;
        let mut cells = Vec::with_capacity(layers);
        for l in 0..layers {
            let p = format!("rnn.l{l}");
            let cell = match kind {
                RnnKind::Lstm => Cell::Lstm {
                    ih: Linear::new(src, &format!("{p}.ih"), h, 4 * h, true, RNN_INIT)?,
                    hh: Linear::new(src, &format!("{p}.hh"), h, 4 * h, false, RNN_INIT)?,
                    bn: if batch_norm {
                        // Drawn in the order ih, hh, cell (the parameter order of a run).
                        let ih =
                            BatchNorm::new(src, &format!("{p}.bn_ih"), 4 * h, RNN_INIT, RNN_INIT)?;
                        let hh =
                            BatchNorm::new(src, &format!("{p}.bn_hh"), 4 * h, RNN_INIT, RNN_INIT)?;
                        let cell =
                            BatchNorm::new(src, &format!("{p}.bn_c"), h, RNN_INIT, RNN_INIT)?;
                        Some(LstmBn::with_fused(ih, hh, cell))
                    } else {
                        None
                    },
                },
                RnnKind::Gru => Cell::Gru {
                    x: Linear::new(src, &format!("{p}.x"), h, 3 * h, true, RNN_INIT)?,
                    h_zr: Linear::new(src, &format!("{p}.h_zr"), h, 2 * h, true, RNN_INIT)?,
                    h_n: Linear::new(src, &format!("{p}.h_n"), h, h, true, RNN_INIT)?,
                },
            };
            cells.push(cell);
        }
        Ok(Self {
            kind,
            hidden,
            cells,
            dropout,
        })
    }

    /// Every linear map of every layer.
    pub fn linears(&self) -> Vec<&Linear> {
        self.cells
            .iter()
            .flat_map(|cell| match cell {
                Cell::Lstm { ih, hh, .. } => vec![ih, hh],
                Cell::Gru { x, h_zr, h_n } => vec![x, h_zr, h_n],
            })
            .collect()
    }

    /// The layers as the whole-network step reads them, and the batch norms' epsilon.
    pub(crate) fn step_layers(&self) -> (Vec<super::step::StepLayer>, f64) {
        let mut eps = 1e-5;
        let layers = self
            .cells
            .iter()
            .map(|cell| match cell {
                Cell::Lstm { ih, hh, bn } => {
                    if let Some(bn) = bn {
                        eps = bn.cell.eps;
                    }
                    super::step::StepLayer::Lstm {
                        ih: ih.step_linear(),
                        hh: hh.step_linear(),
                        bn: bn.as_ref().map(|bn| bn.fused.clone()),
                    }
                }
                Cell::Gru { x, h_zr, h_n } => super::step::StepLayer::Gru {
                    x: x.step_linear(),
                    h_zr: h_zr.step_linear(),
                    h_n: h_n.step_linear(),
                },
            })
            .collect();
        (layers, eps)
    }

    pub fn zero_state(
        &self,
        rows: usize,
        dtype: candle_core::DType,
        device: &candle_core::Device,
    ) -> Result<RnnState> {
        let z = Tensor::zeros((rows, self.hidden), dtype, device)?;
        let n = self.cells.len();
        Ok(RnnState {
            h: vec![z.clone(); n],
            c: match self.kind {
                RnnKind::Lstm => vec![z; n],
                RnnKind::Gru => Vec::new(),
            },
            packed: None,
            gates: None,
        })
    }

    /// One time step for all rows, as plain tensor ops (a fused network runs `model::step`
    /// instead). `groups` = number of agents (batch-norm statistics are per
    /// agent); `rng` = Some for training-mode dropout between layers.
    pub fn step(
        &self,
        x: &Tensor,
        state: &RnnState,
        groups: usize,
        mut rng: Option<&mut Rng>,
    ) -> Result<RnnState> {
        let h = self.hidden;
        let mut input = x.clone();
        let mut out = RnnState {
            h: Vec::with_capacity(self.cells.len()),
            c: Vec::with_capacity(state.c.len()),
            packed: None,
            gates: None,
        };
        for (l, cell) in self.cells.iter().enumerate() {
            if l > 0 {
                if let Some(r) = rng.as_deref_mut() {
                    input = dropout(&input, self.dropout, r)?;
                }
            }
            let h_prev = &state.h[l];
            let h_new = match cell {
                Cell::Lstm { ih, hh, bn } => {
                    let (mut a, mut b) = (ih.forward(&input)?, hh.forward(h_prev)?);
                    if let Some(bn) = bn {
                        a = bn.ih.forward(&a, groups)?;
                        b = bn.hh.forward(&b, groups)?;
                    }
                    let pre = (a + b)?;
                    let gates = sigmoid(&pre.narrow(1, 0, 3 * h)?)?;
                    let (i, f, o) = (
                        gates.narrow(1, 0, h)?,
                        gates.narrow(1, h, h)?,
                        gates.narrow(1, 2 * h, h)?,
                    );
                    let g = pre.narrow(1, 3 * h, h)?.tanh()?;
                    out.gates = Some(Tensor::cat(&[&i, &f], 1)?.detach());
                    let c = ((f * &state.c[l])? + (i * g)?)?;
                    let c_out = match bn {
                        Some(bn) => bn.cell.forward(&c, groups)?,
                        None => c.clone(),
                    };
                    out.c.push(c);
                    (o * c_out.tanh()?)?
                }
                Cell::Gru { x, h_zr, h_n } => {
                    let xw = x.forward(&input)?;
                    let zr = sigmoid(&(xw.narrow(1, 0, 2 * h)? + h_zr.forward(h_prev)?)?)?;
                    let (z, r) = (zr.narrow(1, 0, h)?, zr.narrow(1, h, h)?);
                    out.gates = Some(z.detach());
                    let n = (xw.narrow(1, 2 * h, h)? + h_n.forward(&(r * h_prev)?)?)?.tanh()?;
                    // h' = z * n + (1 - z) * h  (the reference GRU's convention)
                    (h_prev + (z * (n - h_prev)?)?)?
                }
            };
            input = h_new.clone();
            out.h.push(h_new);
        }
        Ok(out)
    }
}
