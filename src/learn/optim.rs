//! Optimisers for the DIAL update (spec 4.5). candle-nn has no RMSprop, so the three rules are
//! written here over a list of `Var`s: RMSprop (PyTorch semantics), Adam, and the sign-SGD the
//! reference code effectively ran after its state-reset bug (spec 9.2).

use candle_core::{Tensor, Var};

use crate::config::OptimizerKind;
use crate::error::Result;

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
    steps: u64,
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
            steps: 0,
        }
    }

    /// Apply one update; `grads[i]` is the (already normalised and clamped) gradient of
    /// `vars[i]`, None where the parameter received none.
    pub fn step(&mut self, vars: &[Var], grads: &[Option<Tensor>]) -> Result<()> {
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
                    // m reset to 0 each call: m = 0.01 g^2, so sqrt(m) = 0.1 |g| (spec 4.5).
                    let denom = (g.abs()? * 0.1)?.affine(1.0, 1e-8)?;
                    ((g / denom)? * lr)?
                }
            };
            var.set(&(theta - update)?)?;
        }
        Ok(())
    }
}
