//! Parameters of a network and their seeded initialisation (docs/reference-code.md §2.1). candle's own `Init`
//! draws from an unseedable RNG, so we draw every initial value from the run's `Rng`.

use candle_core::{DType, Device, Tensor, Var};
use rand::Rng as _;
use rand_distr::StandardNormal;

use crate::error::Result;
use crate::rng::Rng;

/// How a parameter starts.
#[derive(Debug, Clone, Copy)]
pub enum Init {
    Uniform(f32, f32),
    Normal,
    Const(f32),
}

/// Where a network gets its parameter tensors from: fresh trainable `Var`s (online network)
/// or frozen copies of another network's values (target network, test network).
pub trait ParamSource {
    fn get(&mut self, name: &str, shape: &[usize], init: Init) -> Result<Tensor>;
}

/// The trainable parameters of one network, in construction order (deterministic).
pub struct ParamSet {
    pub names: Vec<String>,
    pub vars: Vec<Var>,
    rng: Rng,
    device: Device,
    dtype: DType,
}

impl ParamSet {
    /// Parameters in `dtype` (F32 for runs; F64 lets tests check gradients tightly).
    pub fn new(rng: Rng, device: &Device, dtype: DType) -> Self {
        Self {
            names: Vec::new(),
            vars: Vec::new(),
            rng,
            device: device.clone(),
            dtype,
        }
    }

    /// Whether every parameter is a finite number (one sum per tensor: a NaN or an infinity
    /// anywhere makes its sum non-finite).
    pub fn all_finite(&self) -> Result<bool> {
        for v in &self.vars {
            let sum = v
                .as_tensor()
                .sum_all()?
                .to_dtype(DType::F64)?
                .to_scalar::<f64>()?;
            if !sum.is_finite() {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Number of scalar parameters.
    pub fn numel(&self) -> usize {
        self.vars.iter().map(|v| v.elem_count()).sum()
    }

    /// Current values, detached and copied: a frozen snapshot (target network).
    pub fn snapshot(&self) -> Result<Snapshot> {
        let values = self
            .vars
            .iter()
            .map(|v| v.as_tensor().detach().copy())
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Snapshot {
            names: self.names.clone(),
            values,
            next: 0,
        })
    }

    /// Current values, detached but sharing storage (no copy): for evaluation between updates.
    pub fn detached(&self) -> Snapshot {
        Snapshot {
            names: self.names.clone(),
            values: self.vars.iter().map(|v| v.as_tensor().detach()).collect(),
            next: 0,
        }
    }
}

impl ParamSource for ParamSet {
    fn get(&mut self, name: &str, shape: &[usize], init: Init) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = match init {
            Init::Uniform(lo, hi) => (0..n).map(|_| self.rng.random_range(lo..hi)).collect(),
            Init::Normal => (0..n)
                .map(|_| self.rng.sample::<f32, _>(StandardNormal))
                .collect(),
            Init::Const(c) => vec![c; n],
        };
        let var =
            Var::from_tensor(&Tensor::from_vec(data, shape, &self.device)?.to_dtype(self.dtype)?)?;
        self.names.push(name.to_string());
        self.vars.push(var.clone());
        Ok(var.as_tensor().clone())
    }
}

/// Frozen parameter values handed out in construction order; building the same network
/// structure from it reproduces the network with these values and no gradient tracking.
pub struct Snapshot {
    names: Vec<String>,
    values: Vec<Tensor>,
    next: usize,
}

impl ParamSource for Snapshot {
    fn get(&mut self, name: &str, shape: &[usize], _init: Init) -> Result<Tensor> {
        let i = self.next;
        self.next += 1;
        match (self.names.get(i), self.values.get(i)) {
            (Some(n), Some(v)) if n == name && v.dims() == shape => Ok(v.clone()),
            _ => Err(crate::error::Error::Other(format!(
                "snapshot does not match the network structure at parameter {name}"
            ))),
        }
    }
}
