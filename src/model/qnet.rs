//! The recurrent Q-network shared by all agents (docs/reference-code.md §2.1, §2.4): summed embeddings of the
//! observation, agent id and previous action, plus the received message through
//! sigmoid -> batch norm -> linear -> ReLU; an LSTM/GRU; a head giving Q-values and message logits.

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor};
use candle_nn::ops::sigmoid;

use std::sync::Arc;

use super::layers::{dropout, dropout_mask, torch_linear_init, BatchNorm, Linear, SummedEmbedding};
use super::params::{Init, ParamSource};
use super::rnn::{Rnn, RnnKind, RnnState};
use super::step::{StepMasks, StepMessage, StepNet};
use crate::error::Result;
use crate::rng::Rng;

/// Everything that fixes the network's shape.
#[derive(Debug, Clone, PartialEq)]
pub struct QNetConfig {
    pub n_agents: usize,
    pub n_actions: usize,
    /// Message width C; 0 = no channel.
    pub comm_bits: usize,
    /// Embedding rows of each observed state component.
    pub state_rows: Vec<usize>,
    pub action_aware: bool,
    pub rnn: RnnKind,
    pub hidden: usize,
    pub layers: usize,
    pub dropout: f32,
    pub batch_norm: bool,
    /// The whole network step as one op over the fused kernels (`model::step`,
    /// `model::fused`); false: the plain tensor-op version of the same computation (the
    /// reference the fused step is tested against).
    pub fused: bool,
}

impl QNetConfig {
    /// Number of input columns per row: state components, agent id, previous action.
    pub fn n_inputs(&self) -> usize {
        self.state_rows.len() + 1 + usize::from(self.action_aware)
    }
}

struct MessagePath {
    bn: Option<BatchNorm>,
    linear: Linear,
}

pub struct QNet {
    pub cfg: QNetConfig,
    embed: SummedEmbedding,
    message: Option<MessagePath>,
    rnn: Rnn,
    head1: Linear,
    head2: Linear,
    /// The whole step as one op (`model::step`): fused networks.
    step: Option<Arc<StepNet>>,
}

impl QNet {
    /// Build the network, taking every parameter from `src` in a fixed order.
    pub fn new(cfg: &QNetConfig, src: &mut dyn ParamSource) -> Result<Self> {
        let h = cfg.hidden;
        let mut rows = cfg.state_rows.clone();
        rows.push(cfg.n_agents);
        if cfg.action_aware {
            rows.push(cfg.n_actions + 1); // 0 = no previous action (step 1)
        }
        let embed = SummedEmbedding::new(src, "embed", &rows, h)?;
        let message = if cfg.comm_bits > 0 {
            let c = cfg.comm_bits;
            let bn = if cfg.batch_norm {
                Some(BatchNorm::new(
                    src,
                    "msg.bn",
                    c,
                    Init::Uniform(0.0, 1.0),
                    Init::Const(0.0),
                )?)
            } else {
                None
            };
            let linear = Linear::new(src, "msg.linear", c, h, true, torch_linear_init(c))?;
            Some(MessagePath { bn, linear })
        } else {
            None
        };
        let rnn = Rnn::new(src, cfg.rnn, h, cfg.layers, cfg.batch_norm, cfg.dropout)?;
        let head1 = Linear::new(src, "head.1", h, h, true, torch_linear_init(h))?;
        let out = cfg.n_actions + cfg.comm_bits;
        let head2 = Linear::new(src, "head.2", h, out, true, torch_linear_init(h))?;
        let mut net = Self {
            cfg: cfg.clone(),
            embed,
            message,
            rnn,
            head1,
            head2,
            step: None,
        };
        net.step = net.step_net().map(Arc::new);
        Ok(net)
    }

    /// The parameters as the whole-network step reads them, for a fused network.
    fn step_net(&self) -> Option<StepNet> {
        if !self.cfg.fused {
            return None;
        }
        let (layers, lstm_eps) = self.rnn.step_layers();
        let message = self.message.as_ref().map(|m| StepMessage {
            bn: m
                .bn
                .as_ref()
                .map(|bn| (bn.gamma.clone(), bn.beta.clone(), bn.eps)),
            linear: m.linear.step_linear(),
        });
        Some(StepNet::new(
            self.cfg.n_agents,
            self.cfg.n_inputs(),
            message,
            layers,
            lstm_eps,
            [self.head1.step_linear(), self.head2.step_linear()],
            self.embed.table.is_variable(),
        ))
    }

    /// Input ids tensor `[rows, n_inputs]` from raw values laid out row by row in the order
    /// state components, agent id, previous action (+1, 0 at step 1).
    pub fn input_ids(&self, raw: &[u32], device: &Device) -> Result<Tensor> {
        let k = self.embed.offsets.len();
        let shifted: Vec<u32> = raw
            .iter()
            .enumerate()
            .map(|(i, v)| v + self.embed.offsets[i % k])
            .collect();
        Ok(Tensor::from_vec(shifted, (raw.len() / k, k), device)?)
    }

    /// Gradients of `loss` with respect to every tensor it depends on, including the weights'
    /// deferred gradients (`model::fused`): always use this rather than `loss.backward()`.
    pub fn backward(&self, loss: &Tensor) -> Result<GradStore> {
        self.backward_with(loss, true)
    }

    /// As [`QNet::backward`] but without the weight gradients (for passes that only read the
    /// gradients at the messages: the checkpoint probes).
    pub fn backward_inputs(&self, loss: &Tensor) -> Result<GradStore> {
        self.backward_with(loss, false)
    }

    fn backward_with(&self, loss: &Tensor, weights: bool) -> Result<GradStore> {
        let mut grads = loss.backward()?;
        let message = self.message.as_ref().map(|m| &m.linear);
        let heads = [&self.head1, &self.head2];
        for linear in message.into_iter().chain(self.rnn.linears()).chain(heads) {
            linear.collect_weight_grad(&mut grads, weights)?;
        }
        if let Some(step) = &self.step {
            step.collect(&mut grads, weights)?;
        }
        Ok(grads)
    }

    pub fn zero_state(&self, rows: usize, device: &Device) -> Result<RnnState> {
        match &self.step {
            Some(step) => {
                let width = step.state_width();
                self.packed_state(step, Tensor::zeros((rows, width), self.dtype(), device)?)
            }
            None => self.rnn.zero_state(rows, self.dtype(), device),
        }
    }

    /// The floating-point type of the parameters.
    pub fn dtype(&self) -> DType {
        self.embed.table.dtype()
    }

    /// A host vector as a tensor of the network's dtype.
    pub fn tensor(&self, data: Vec<f32>, shape: &[usize], device: &Device) -> Result<Tensor> {
        Ok(Tensor::from_vec(data, shape, device)?.to_dtype(self.dtype())?)
    }

    /// One step for all agents and trials at once. `ids`: `[rows, n_inputs]`; `message`: the
    /// received messages `[rows, C]` (zeros where none arrives); `rng`: Some in training mode
    /// (dropout on). Returns the new state and `[rows, n_actions + C]` (Q-values, then logits).
    pub fn forward(
        &self,
        ids: &Tensor,
        message: Option<&Tensor>,
        state: &RnnState,
        rng: Option<&mut Rng>,
    ) -> Result<(RnnState, Tensor)> {
        self.forward_on(&self.embed.table, ids, message, state, rng)
    }

    /// The embedding rows `ids` select, `[rows * n_inputs, hidden]`, outside the graph: as an
    /// input probe's table (read with ids `0..rows * n_inputs` by [`QNet::forward_on`]), the
    /// gradient of its row `r * n_inputs + k` is the loss's gradient at row `r`'s summed input.
    pub fn embedding_rows(&self, ids: &Tensor) -> Result<Tensor> {
        Ok(self
            .embed
            .table
            .index_select(&ids.flatten_all()?, 0)?
            .detach())
    }

    /// [`QNet::forward`] with the embeddings looked up in `table` (the network's own, or an
    /// input probe's from [`QNet::embedding_rows`]).
    pub fn forward_on(
        &self,
        table: &Tensor,
        ids: &Tensor,
        message: Option<&Tensor>,
        state: &RnnState,
        mut rng: Option<&mut Rng>,
    ) -> Result<(RnnState, Tensor)> {
        if let Some(step) = &self.step {
            return self.forward_step(step, table, ids, message, state, rng);
        }
        let groups = self.cfg.n_agents;
        let mut x = self.embed.forward_on(table, ids)?; // [rows, hidden]
        if let (Some(path), Some(m)) = (&self.message, message) {
            // The DRU's sigmoid sits at the receiver.
            let s = match &path.bn {
                Some(bn) => bn.forward_sigmoid(m, groups)?,
                None => sigmoid(m)?,
            };
            x = (x + path.linear.forward_relu(&s)?)?;
        }
        let state = self.rnn.step(&x, state, groups, rng.as_deref_mut())?;
        let mut y = state.top().clone();
        if let Some(r) = rng {
            y = dropout(&y, self.cfg.dropout, r)?;
        }
        let out = self.head2.forward(&self.head1.forward_relu(&y)?)?;
        Ok((state, out))
    }

    /// [`QNet::forward`] as one op (`model::step`). Dropout masks are drawn in the order of
    /// the tensor-op path: the inputs of layers 1.., then the head's input.
    fn forward_step(
        &self,
        step: &Arc<StepNet>,
        table: &Tensor,
        ids: &Tensor,
        message: Option<&Tensor>,
        state: &RnnState,
        rng: Option<&mut Rng>,
    ) -> Result<(RnnState, Tensor)> {
        let (rows, h, layers) = (ids.dim(0)?, self.cfg.hidden, self.cfg.layers);
        let mut masks = StepMasks::default();
        if let Some(r) = rng {
            for _ in 1..layers {
                masks
                    .layers
                    .push(dropout_mask(rows * h, self.cfg.dropout, r));
            }
            masks.head = dropout_mask(rows * h, self.cfg.dropout, r);
        } else {
            masks.layers = vec![None; layers.saturating_sub(1)];
        }
        let packed = state.packed.as_ref().ok_or_else(|| {
            crate::error::Error::Other(
                "a fused network needs its packed state (QNet::zero_state)".into(),
            )
        })?;
        let message = message.filter(|_| self.message.is_some());
        let out = super::step::step(step, table, ids, message, packed, masks)?;
        let head = out.narrow(1, step.state_width(), step.out_width())?;
        Ok((self.packed_state(step, out)?, head))
    }

    /// The state held in a packed step tensor (`model::step`): `h` (and for an LSTM `c`) of
    /// every layer as views of its first columns, and the tensor itself for the next step.
    fn packed_state(&self, step: &StepNet, packed: Tensor) -> Result<RnnState> {
        let (h, lw) = (self.cfg.hidden, step.layer_width());
        let view = |offset| -> Result<Vec<Tensor>> {
            Ok((0..self.cfg.layers)
                .map(|l| packed.narrow(1, lw * l + offset, h))
                .collect::<candle_core::Result<_>>()?)
        };
        Ok(RnnState {
            h: view(0)?,
            c: match self.cfg.rnn {
                RnnKind::Lstm => view(h)?,
                RnnKind::Gru => Vec::new(),
            },
            packed: Some(packed.clone()),
            gates: None,
        })
    }
}
