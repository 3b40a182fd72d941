//! An identity op whose backward multiplies the gradient by a mask that is only known after the
//! forward pass. It reproduces the reference code's routing of message gradients by the *final*
//! game state (docs/reference-code.md §9.1, `routing = "paper"`), which the forward pass cannot know yet.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

use crate::episode::MaskSlot;

pub struct LateMask(pub MaskSlot);

impl CustomOp1 for LateMask {
    fn name(&self) -> &'static str {
        "late-mask"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("late-mask needs a contiguous input")
        };
        let out = match storage {
            CpuStorage::F32(d) => CpuStorage::F32(d[start..end].to_vec()),
            CpuStorage::F64(d) => CpuStorage::F64(d[start..end].to_vec()),
            _ => candle_core::bail!("late-mask supports f32 and f64 only"),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let mask = self.0.lock().expect("mask lock").clone();
        match mask {
            Some(m) => Ok(Some(grad_res.broadcast_mul(&m)?)),
            None => candle_core::bail!("late-mask: backward before the mask was set"),
        }
    }
}

/// Pass `x` through a late mask; returns the output and the slot to fill before backward.
pub fn late_mask(x: &Tensor) -> candle_core::Result<(Tensor, MaskSlot)> {
    let slot: MaskSlot = Arc::new(Mutex::new(None));
    let y = x.contiguous()?.apply_op1(LateMask(slot.clone()))?;
    Ok((y, slot))
}
