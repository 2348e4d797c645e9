//! burn's autodiff forward and backward of the offline losses: the reference the host path
//! ([`crate::host_step`], `loss/host.rs`) is tested against. The learner never computes
//! with it — every training step, loss value and meta-gradient runs on the host — so each
//! loss's formula is read, for the learner, in `loss/host.rs`, and here as burn tensor
//! expressions ([`forward`] and its parts), the independent second derivation the tests
//! compare it with. burn keeps what the learner uses it for: parameter storage,
//! initialisation and shapes.

mod autodiff;
mod losses;

pub use autodiff::{autodiff_step, gradients_at, loss_at};
pub use losses::{
    AgentQuantiles, LossParts, bellman_target, chosen, conservative_term, dqn_td, forward,
    greedy_next, log_sum_exp, mix, quantile_huber,
};
