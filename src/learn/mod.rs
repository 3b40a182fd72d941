//! Learning: episode rollout, flat DIAL, optimisers.

pub mod dial;
pub mod evaluate;
pub mod hierarchy;
pub mod late_mask;
pub mod optim;
pub mod rial;
pub mod rollout;
pub mod stop;

pub use dial::{loss_of, td_loss, EpochStats, Trainer};
pub use rollout::{rollout, Perturb, RolloutSettings};
