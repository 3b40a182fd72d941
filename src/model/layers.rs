//! The small building blocks of the Q-network (docs/reference-code.md §2.1): linear maps, summed embeddings,
//! batch normalisation with statistics per agent, and seeded inverted dropout.

use std::sync::Arc;

use candle_core::backprop::GradStore;
use candle_core::Tensor;
use rand::Rng as _;

use super::fused::WeightTape;
use super::params::{Init, ParamSource};
use crate::error::Result;
use crate::rng::Rng;

/// Torch's default `Linear` initialisation: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
pub fn torch_linear_init(fan_in: usize) -> Init {
    let k = 1.0 / (fan_in as f32).sqrt();
    Init::Uniform(-k, k)
}

/// `y = x W + b`, with `W` stored as `[in, out]` so the product needs no transpose. Its
/// `forward` is the tensor-op version; a fused network reads the map in its whole-network
/// step (`model::step`), which defers the weight's gradient to the map's tape.
pub struct Linear {
    pub w: Tensor,
    pub b: Option<Tensor>,
    /// Records of the weight's uses for its deferred gradient; only for a trainable weight.
    tape: Option<Arc<WeightTape>>,
}

impl Linear {
    pub fn new(
        src: &mut dyn ParamSource,
        name: &str,
        inp: usize,
        out: usize,
        bias: bool,
        init: Init,
    ) -> Result<Self> {
        let w = src.get(&format!("{name}.weight"), &[inp, out], init)?;
        let b = if bias {
            Some(src.get(&format!("{name}.bias"), &[out], init)?)
        } else {
            None
        };
        let tape = w.is_variable().then(Default::default);
        Ok(Self { w, b, tape })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.matmul(&self.w)?;
        Ok(match &self.b {
            Some(b) => (y + repeat_rows(b, x.dim(0)?)?)?,
            None => y,
        })
    }

    /// `relu(x W + b)`.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward(x)?.relu()?)
    }

    /// This map as the whole-network step reads it (`model::step`).
    pub(crate) fn step_linear(&self) -> super::step::StepLinear {
        super::step::StepLinear {
            w: self.w.clone(),
            b: self.b.clone(),
            tape: self.tape.clone(),
            packs: super::packed::PackCache::new(&self.w),
        }
    }

    /// Form the deferred weight gradient of the last backward pass into `grads`; with
    /// `weights = false` only drop its records.
    pub fn collect_weight_grad(&self, grads: &mut GradStore, weights: bool) -> Result<()> {
        if let Some(tape) = &self.tape {
            if weights {
                tape.collect(&self.w, grads, super::packed::tape_weight_grad)?;
            } else {
                tape.clear();
            }
        }
        Ok(())
    }
}

/// Batch normalisation in training mode: statistics over the trials of each agent separately
/// (the reference code runs one network clone per agent and step, each normalising over the
/// batch of trials). Rows are laid out agent-major: `[groups * trials, features]`.
pub struct BatchNorm {
    pub gamma: Tensor,
    pub beta: Tensor,
    pub eps: f64,
}

impl BatchNorm {
    pub fn new(
        src: &mut dyn ParamSource,
        name: &str,
        features: usize,
        gamma: Init,
        beta: Init,
    ) -> Result<Self> {
        Ok(Self {
            gamma: src.get(&format!("{name}.gamma"), &[features], gamma)?,
            beta: src.get(&format!("{name}.beta"), &[features], beta)?,
            eps: 1e-5,
        })
    }

    pub fn forward(&self, x: &Tensor, groups: usize) -> Result<Tensor> {
        self.forward_with(x, groups, false)
    }

    /// `BN(sigmoid(x))`.
    pub fn forward_sigmoid(&self, x: &Tensor, groups: usize) -> Result<Tensor> {
        self.forward_with(x, groups, true)
    }

    fn forward_with(&self, x: &Tensor, groups: usize, sigmoid: bool) -> Result<Tensor> {
        let x = &if sigmoid {
            candle_nn::ops::sigmoid(x)?
        } else {
            x.clone()
        };
        let rows = x.dim(0)?;
        let avg = group_average(rows, groups, x)?;
        let mean = avg.matmul(x)?; // every row: the mean of its agent's rows
        let centred = (x - mean)?;
        let var = avg.matmul(&centred.sqr()?)?; // biased, as Torch normalises
        let xhat = (centred / (var + self.eps)?.sqrt()?)?;
        Ok(((xhat * repeat_rows(&self.gamma, rows)?)? + repeat_rows(&self.beta, rows)?)?)
    }
}

/// `v` (`[features]`) on `rows` rows. Written as a matrix product rather than a broadcast:
/// the broadcast's gradient is a sum over rows, which candle reduces slowly over a non-last
/// dimension (`benches/NOTES.md` entry 3); a product's gradient is a product.
pub fn repeat_rows(v: &Tensor, rows: usize) -> Result<Tensor> {
    let ones = Tensor::ones((rows, 1), v.dtype(), v.device())?;
    Ok(ones.matmul(&v.reshape((1, v.elem_count()))?)?)
}

/// `[rows, rows]` block matrix averaging the rows of each of `groups` equal blocks.
fn group_average(rows: usize, groups: usize, like: &Tensor) -> Result<Tensor> {
    let n = rows / groups;
    let w = 1.0 / n as f32;
    let data: Vec<f32> = (0..rows * rows)
        .map(|i| {
            if (i / rows) / n == (i % rows) / n {
                w
            } else {
                0.0
            }
        })
        .collect();
    Ok(Tensor::from_vec(data, (rows, rows), like.device())?.to_dtype(like.dtype())?)
}

/// One table holding every embedding of the input (state components, agent id, previous
/// action) stacked; each input column indexes its own block of rows, and the looked-up rows
/// are summed (the reference code's CAddTable). One gather per step instead of one per input.
pub struct SummedEmbedding {
    pub table: Tensor, // [total rows, hidden]
    pub offsets: Vec<u32>,
    pub hidden: usize,
}

impl SummedEmbedding {
    pub fn new(
        src: &mut dyn ParamSource,
        name: &str,
        rows: &[usize],
        hidden: usize,
    ) -> Result<Self> {
        let mut offsets = Vec::with_capacity(rows.len());
        let mut total = 0u32;
        for &r in rows {
            offsets.push(total);
            total += r as u32;
        }
        let table = src.get(name, &[total as usize, hidden], Init::Normal)?;
        Ok(Self {
            table,
            offsets,
            hidden,
        })
    }

    /// `ids`: `[n, k]` raw values (already offset by [`Self::offsets`]), u32. Returns
    /// `[n, hidden]`.
    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        self.forward_on(&self.table, ids)
    }

    /// [`Self::forward`] reading `table` instead of the layer's own (an input probe's).
    pub fn forward_on(&self, table: &Tensor, ids: &Tensor) -> Result<Tensor> {
        let (n, k) = ids.dims2()?;
        let rows = table.index_select(&ids.flatten_all()?, 0)?;
        Ok(rows.reshape((n, k, self.hidden))?.sum(1)?)
    }
}

/// Inverted dropout with a mask from the run's RNG (candle's own dropout is unseedable).
pub fn dropout(x: &Tensor, p: f32, rng: &mut Rng) -> Result<Tensor> {
    let Some(mask) = dropout_mask(x.elem_count(), p, rng) else {
        return Ok(x.clone());
    };
    let mask = Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?;
    Ok((x * mask)?)
}

/// The mask of [`dropout`] for `n` elements: 0 with probability `p`, else `1 / (1 - p)`; None
/// (and nothing drawn) for `p <= 0`.
///
/// The draws are those of `n` calls of `rng.random::<f32>()` (rand's `[0, 1)` value from the
/// top 24 bits of a `u32`), taken as one block, and the mask is formed without a branch: at
/// the paper's `p` a branch per element mispredicted about every other time, and the mask of
/// one step cost as much as a layer's batch norms (benches/NOTES.md entry 8).
pub fn dropout_mask(n: usize, p: f32, rng: &mut Rng) -> Option<Vec<f32>> {
    if p <= 0.0 {
        return None;
    }
    let keep = 1.0 / (1.0 - p);
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    let mut bits = vec![0u32; n];
    rng.fill(&mut bits[..]);
    Some(
        bits.iter()
            .map(|&b| {
                if (b >> 8) as f32 * SCALE < p {
                    0.0
                } else {
                    keep
                }
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mask is the one of `n` single draws, and leaves the generator where they would.
    #[test]
    fn dropout_mask_matches_one_draw_per_element() {
        for (n, p, skip) in [
            (1, 0.5, 0),
            (63, 0.6, 5),
            (64, 0.1, 64),
            (8192, 0.6, 17),
            (1000, 0.99, 3),
        ] {
            let (mut a, mut b) = (crate::rng::rng_for(7, 1), crate::rng::rng_for(7, 1));
            for _ in 0..skip {
                // Start inside a block of the generator's buffer.
                a.random::<u32>();
                b.random::<u32>();
            }
            let keep = 1.0 / (1.0 - p);
            let reference: Vec<f32> = (0..n)
                .map(|_| if b.random::<f32>() < p { 0.0 } else { keep })
                .collect();
            assert_eq!(
                dropout_mask(n, p, &mut a).unwrap(),
                reference,
                "n {n}, p {p}"
            );
            assert_eq!(
                a.random::<u64>(),
                b.random::<u64>(),
                "generator state after n {n}"
            );
        }
        let mut r = crate::rng::rng_for(7, 1);
        let before = r.clone();
        assert!(dropout_mask(10, 0.0, &mut r).is_none());
        assert_eq!(r, before, "nothing drawn without dropout");
    }
}
