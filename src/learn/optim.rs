//! Optimisers for the DIAL update (docs/reference-code.md §4.5). candle-nn has no RMSprop, so the three rules are
//! written here over a list of `Var`s: RMSprop (PyTorch semantics), Adam, and the sign-SGD the
//! reference code effectively ran after its state-reset bug (docs/reference-code.md §9.2).
//!
//! Each rule exists twice: as one in-place pass per parameter (`fused`, the default; the
//! tensor-op version makes a dozen full passes over the parameters per update, each with a
//! fresh allocation; `benches/NOTES.md` entry 5), and as plain tensor ops, the reference the pass is tested
//! against. Both compute the same f32 operations in the same order, so they agree bit for bit.

use std::cell::RefCell;

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, Layout, Tensor, Var};
use num_traits::Float;

use crate::config::OptimizerKind;
use crate::error::Result;
use crate::model::kernels::kernel;
use crate::model::packed::Repack;

pub struct Optimizer {
    kind: OptimizerKind,
    pub learning_rate: f64,
    alpha: f64,
    eps: f64,
    momentum: f64,
    /// Per parameter: RMSprop square average / Adam second moment.
    second: Vec<Option<Tensor>>,
    /// Per parameter: RMSprop momentum buffer / Adam first moment.
    first: Vec<Option<Tensor>>,
    /// State of the fused pass per parameter (both moments, zero before the first step).
    state: Vec<Option<HostState>>,
    steps: u64,
    /// One in-place pass per parameter; false: the tensor-op version.
    pub fused: bool,
}

impl Optimizer {
    pub fn new(
        kind: OptimizerKind,
        n_params: usize,
        learning_rate: f64,
        alpha: f64,
        eps: f64,
        momentum: f64,
    ) -> Self {
        Self {
            kind,
            learning_rate,
            alpha,
            eps,
            momentum,
            second: vec![None; n_params],
            first: vec![None; n_params],
            state: (0..n_params).map(|_| None).collect(),
            steps: 0,
            fused: true,
        }
    }

    /// Apply one update from raw gradients: each is first scaled by `scale` and clamped to
    /// `[-clamp, clamp]` (docs/reference-code.md §4.5). Parameters without a gradient are left alone.
    pub fn step_from(
        &mut self,
        vars: &[Var],
        grads: &GradStore,
        scale: f64,
        clamp: f64,
    ) -> Result<()> {
        if self.fused {
            let gs: Vec<Option<Tensor>> = vars
                .iter()
                .map(|v| grads.get(v.as_tensor()).cloned())
                .collect();
            return self.step_fused(vars, &gs, Some((scale, clamp)));
        }
        let gs = vars
            .iter()
            .map(|v| {
                // A Var's gradient is not detached by candle and keeps the episode's graph
                // alive; the optimiser's state must not hold on to it (`benches/NOTES.md` entry 1).
                grads
                    .get(v.as_tensor())
                    .map(|g| (g.detach() * scale)?.clamp(-clamp, clamp))
                    .transpose()
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        self.step(vars, &gs)
    }

    /// Apply one update; `grads[i]` is the (already normalised and clamped) gradient of
    /// `vars[i]`, None where the parameter received none.
    pub fn step(&mut self, vars: &[Var], grads: &[Option<Tensor>]) -> Result<()> {
        if self.fused {
            return self.step_fused(vars, grads, None);
        }
        self.steps += 1;
        let lr = self.learning_rate;
        for (i, (var, g)) in vars.iter().zip(grads).enumerate() {
            let Some(g) = g else { continue };
            let theta = var.as_tensor();
            let update = match self.kind {
                OptimizerKind::Rmsprop => {
                    let g2 = g.sqr()?;
                    let v = match &self.second[i] {
                        Some(v) => ((v * self.alpha)? + (g2 * (1.0 - self.alpha))?)?,
                        None => (g2 * (1.0 - self.alpha))?,
                    };
                    let mut upd = (g / (v.sqrt()? + self.eps)?)?;
                    self.second[i] = Some(v);
                    if self.momentum > 0.0 {
                        let buf = match &self.first[i] {
                            Some(b) => ((b * self.momentum)? + &upd)?,
                            None => upd.clone(),
                        };
                        self.first[i] = Some(buf.clone());
                        upd = buf;
                    }
                    (upd * lr)?
                }
                OptimizerKind::Adam => {
                    let (b1, b2) = (0.9f64, 0.999f64);
                    let m = match &self.first[i] {
                        Some(m) => ((m * b1)? + (g * (1.0 - b1))?)?,
                        None => (g * (1.0 - b1))?,
                    };
                    let v = match &self.second[i] {
                        Some(v) => ((v * b2)? + (g.sqr()? * (1.0 - b2))?)?,
                        None => (g.sqr()? * (1.0 - b2))?,
                    };
                    let t = self.steps as i32;
                    let m_hat = (&m / (1.0 - b1.powi(t)))?;
                    let v_hat = (&v / (1.0 - b2.powi(t)))?;
                    self.first[i] = Some(m);
                    self.second[i] = Some(v);
                    ((m_hat / (v_hat.sqrt()? + 1e-8)?)? * lr)?
                }
                OptimizerKind::SignSgd => {
                    // m reset to 0 each call: m = 0.01 g^2, so sqrt(m) = 0.1 |g| (docs/reference-code.md §4.5).
                    let denom = (g.abs()? * 0.1)?.affine(1.0, 1e-8)?;
                    ((g / denom)? * lr)?
                }
            };
            var.set(&(theta - update)?)?;
            crate::model::packed::weight_changed(var.as_tensor());
        }
        Ok(())
    }
}

impl Optimizer {
    /// The fused version of [`Optimizer::step`] (with `prep`: of [`Optimizer::step_from`]).
    fn step_fused(
        &mut self,
        vars: &[Var],
        grads: &[Option<Tensor>],
        prep: Option<(f64, f64)>,
    ) -> Result<()> {
        self.steps += 1;
        let t = self.steps as i32;
        let rule = match self.kind {
            OptimizerKind::Rmsprop => Rule::Rmsprop {
                alpha: self.alpha,
                eps: self.eps,
                momentum: self.momentum,
            },
            // The tensor version divides by (1 - b^t), which candle computes as a product
            // with its reciprocal.
            OptimizerKind::Adam => Rule::Adam {
                inv1: 1.0 / (1.0 - 0.9f64.powi(t)),
                inv2: 1.0 / (1.0 - 0.999f64.powi(t)),
            },
            OptimizerKind::SignSgd => Rule::SignSgd,
        };
        for (i, (var, g)) in vars.iter().zip(grads).enumerate() {
            let Some(g) = g else { continue };
            let theta = var.as_tensor();
            let n = theta.elem_count();
            let state = self.state[i].get_or_insert_with(|| HostState::zeros(theta.dtype(), n));
            let g = g.detach().contiguous()?;
            let repack = Repack::begin(theta);
            let repacks = repack.is_some();
            let op = FusedStep {
                rule,
                lr: self.learning_rate,
                prep,
                state: RefCell::new(state),
                repack: RefCell::new(repack),
            };
            theta.inplace_op2(&g, &op)?;
            // A finished repack has recorded the change itself.
            if !repacks || op.repack.into_inner().is_some() {
                crate::model::packed::weight_changed(theta);
            }
        }
        Ok(())
    }
}

/// Both moments of one parameter, in its dtype.
enum HostState {
    F32(Vec<f32>, Vec<f32>),
    F64(Vec<f64>, Vec<f64>),
}

impl HostState {
    fn zeros(dtype: candle_core::DType, n: usize) -> Self {
        match dtype {
            candle_core::DType::F64 => Self::F64(vec![0.0; n], vec![0.0; n]),
            _ => Self::F32(vec![0.0; n], vec![0.0; n]),
        }
    }
}

#[derive(Clone, Copy)]
enum Rule {
    Rmsprop { alpha: f64, eps: f64, momentum: f64 },
    Adam { inv1: f64, inv2: f64 },
    SignSgd,
}

/// `theta -= update(g)` in place, moments updated alongside.
struct FusedStep<'a> {
    rule: Rule,
    lr: f64,
    prep: Option<(f64, f64)>,
    state: RefCell<&'a mut HostState>,
    /// The weight's panels, remade block by block as the update leaves each block in cache;
    /// taken (and finished) by the pass, or None: they are made again at the next product.
    repack: RefCell<Option<Repack>>,
}

/// candle's `x * a + b` (its `affine`, which every tensor-scalar operation goes through).
#[inline(always)]
fn affine<T: Float>(x: T, a: T, b: T) -> T {
    x * a + b
}

kernel! {
/// One rule over one parameter. Every line is the tensor version's operation, in its order:
/// the scalar forms `x * c`, `x / c`, `x + c` are candle's `affine(c, 0)`, `affine(1/c, 0)`
/// and `affine(1, c)`, `clamp` is `maximum` then `minimum`.
/// Compiled for AVX-512, AVX2 and the baseline (as the kernels of `model::fused`; same bits).
fn fused_step<T: Float>(
    theta: &mut [T],
    g: &[T],
    first: &mut [T],
    second: &mut [T],
    rule: Rule,
    lr: f64,
    prep: Option<(f64, f64)>,
) {
    let c = |x: f64| T::from(x).expect("finite constant");
    match prep {
        Some((s, k)) => {
            let (s, lo, hi, zero) = (c(s), c(-k), c(k), T::zero());
            let prep = |gj: T| {
                let gj = affine(gj, s, zero);
                let gj = if gj < lo { lo } else { gj };
                if gj > hi {
                    hi
                } else {
                    gj
                }
            };
            apply_rule(theta, g, first, second, rule, c(lr), prep)
        }
        None => apply_rule(theta, g, first, second, rule, c(lr), |gj| gj),
    }
}
}

/// The rule's loop, one per rule (and preparation) so that each vectorises.
#[inline(always)]
fn apply_rule<T: Float>(
    theta: &mut [T],
    g: &[T],
    first: &mut [T],
    second: &mut [T],
    rule: Rule,
    lr: T,
    prep: impl Fn(T) -> T,
) {
    let c = |x: f64| T::from(x).expect("finite constant");
    let (zero, one) = (T::zero(), T::one());
    let elems = theta
        .iter_mut()
        .zip(g)
        .zip(first.iter_mut().zip(second.iter_mut()));
    match rule {
        Rule::Rmsprop {
            alpha,
            eps,
            momentum,
        } => {
            let (a, a1, eps, mom) = (c(alpha), c(1.0 - alpha), c(eps), c(momentum));
            let square_avg = |v: &mut T, gj: T| {
                *v = affine(*v, a, zero) + affine(gj * gj, a1, zero);
                gj / affine(v.sqrt(), one, eps)
            };
            // Two loops rather than a branch inside one: the compiler turns that branch into
            // masked loads and stores of the momentum buffer, which cost even when the mask
            // is empty (`benches/NOTES.md` entry 14).
            if momentum > 0.0 {
                for ((th, &gj), (m, v)) in elems {
                    let u = affine(*m, mom, zero) + square_avg(v, prep(gj));
                    *m = u;
                    *th = *th - affine(u, lr, zero);
                }
            } else {
                for ((th, &gj), v) in theta.iter_mut().zip(g).zip(second.iter_mut()) {
                    let u = square_avg(v, prep(gj));
                    *th = *th - affine(u, lr, zero);
                }
            }
        }
        Rule::Adam { inv1, inv2 } => {
            let (b1, b1c, b2, b2c) = (c(0.9), c(1.0 - 0.9), c(0.999), c(1.0 - 0.999));
            let (inv1, inv2, eps) = (c(inv1), c(inv2), c(1e-8));
            for ((th, &gj), (m, v)) in elems {
                let gj = prep(gj);
                *m = affine(*m, b1, zero) + affine(gj, b1c, zero);
                *v = affine(*v, b2, zero) + affine(gj * gj, b2c, zero);
                let (m_hat, v_hat) = (affine(*m, inv1, zero), affine(*v, inv2, zero));
                *th = *th - affine(m_hat / affine(v_hat.sqrt(), one, eps), lr, zero);
            }
        }
        Rule::SignSgd => {
            let (tenth, eps) = (c(0.1), c(1e-8));
            for ((th, &gj), _) in elems {
                let gj = prep(gj);
                let denom = affine(affine(gj.abs(), tenth, zero), one, eps);
                *th = *th - affine(gj / denom, lr, zero);
            }
        }
    }
}

impl InplaceOp2 for FusedStep<'_> {
    fn name(&self) -> &'static str {
        "fused-optimizer-step"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        src: &CpuStorage,
        src_l: &Layout,
    ) -> candle_core::Result<()> {
        let (Some((a, b)), Some((c, d))) = (dst_l.contiguous_offsets(), src_l.contiguous_offsets())
        else {
            candle_core::bail!("{}: parameter and gradient must be contiguous", self.name())
        };
        let mut state = self.state.borrow_mut();
        match (dst, src, &mut **state) {
            (CpuStorage::F32(theta), CpuStorage::F32(g), HostState::F32(m, v)) => {
                let (theta, g) = (&mut theta[a..b], &g[c..d]);
                match self.repack.borrow_mut().take() {
                    // Elementwise, so the blocks give the bits of one pass.
                    Some(mut repack) => {
                        let block = Repack::ROWS * dst_l.dims()[1];
                        for (i, ((th, g), (m, v))) in theta
                            .chunks_mut(block)
                            .zip(g.chunks(block))
                            .zip(m.chunks_mut(block).zip(v.chunks_mut(block)))
                            .enumerate()
                        {
                            fused_step(th, g, m, v, self.rule, self.lr, self.prep);
                            repack.rows_done(i * Repack::ROWS, th);
                        }
                        repack.finish(theta);
                    }
                    None => fused_step(theta, g, m, v, self.rule, self.lr, self.prep),
                }
            }
            (CpuStorage::F64(theta), CpuStorage::F64(g), HostState::F64(m, v)) => fused_step(
                &mut theta[a..b],
                &g[c..d],
                m,
                v,
                self.rule,
                self.lr,
                self.prep,
            ),
            _ => candle_core::bail!("{}: f32 or f64 of one dtype only", self.name()),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::{self, Kernels};
    use crate::model::packed::PackCache;
    use candle_core::Device;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        use rand::{Rng as _, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The fused pass remakes the panels that products of a weight read, block by block as it
    /// updates the weight: after every step, for every rule, the products of both orientations
    /// have the bits of panels packed afresh from the updated weight, over shapes with partial
    /// panels and several blocks.
    #[test]
    fn fused_step_remakes_the_panels_in_use() {
        if kernels::selected() != Kernels::Avx512 {
            eprintln!("skipped: panels exist only on the AVX-512 path");
            return;
        }
        let rows = 32;
        for (inp, out) in [(130, 200), (64, 512), (512, 2048)] {
            for kind in [
                OptimizerKind::Rmsprop,
                OptimizerKind::Adam,
                OptimizerKind::SignSgd,
            ] {
                let w0 = random(inp * out, 1);
                let var = Var::from_slice(&w0, (inp, out), &Device::Cpu).unwrap();
                let cache = PackCache::new(var.as_tensor());
                let (x, dy) = (random(rows * inp, 2), random(rows * out, 3));
                let products = |c: &PackCache, w: &[f32]| {
                    let f = c
                        .forward(w, (inp, out), &x, inp, rows)
                        .expect("forward panels");
                    let b = c
                        .input_grad(w, (inp, out), &dy, rows, false)
                        .expect("input-gradient panels");
                    (bits(&f), bits(&b))
                };
                products(&cache, &w0);
                assert!(Repack::begin(var.as_tensor()).is_some(), "panels in use");
                let mut opt = Optimizer::new(kind, 1, 0.01, 0.95, 1e-6, 0.0);
                for step in 0..3 {
                    let g =
                        Tensor::from_slice(&random(inp * out, 10 + step), (inp, out), &Device::Cpu)
                            .unwrap();
                    opt.step(std::slice::from_ref(&var), &[Some(g)]).unwrap();
                    let w = var
                        .as_tensor()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap();
                    assert_ne!(bits(&w), bits(&w0), "{kind:?}: the weight moved");
                    let snapshot = Tensor::from_slice(&w, (inp, out), &Device::Cpu).unwrap();
                    let fresh = PackCache::new(&snapshot);
                    assert!(
                        products(&cache, &w) == products(&fresh, &w),
                        "{kind:?} {inp}x{out} step {step}: products over the remade panels"
                    );
                }
            }
        }
    }
}
