//! burn's autodiff forward and backward of the offline loss ([`super::forward`]) at a
//! learner's networks, and a training step through it.

use burn::optim::GradientsParams;

use super::losses::{AgentQuantiles, LossParts, forward};
use crate::batch::Batch;
use crate::loss::{LossValues, OfflineLoss};
use crate::qnet::AgentNets;
use crate::trainer::{Learner, StepStats};

/// The loss of `batch` at parameters `params`, bootstrapping from `target`.
///
/// `params` are the networks being differentiated (on an autodiff device); `target` gives
/// Ẑ(o′, ·) and is treated as a constant — pass the Polyak target networks for ordinary
/// training, or `detached(&params)` for MAML's "targets from stop-gradient θ". Both must
/// have the agent count and shape of `batch` and `loss`.
pub fn loss_at(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
) -> LossParts {
    let agents = params
        .nets
        .iter()
        .zip(&target.nets)
        .enumerate()
        .map(|(i, (net, tgt))| {
            let z = net.forward(batch.obs[i].clone());
            // The bootstrap runs without autodiff: no graph is recorded for it.
            let z_next = tgt.forward(batch.next_obs[i].clone().inner());
            AgentQuantiles {
                z,
                z_next: z_next.autodiff(),
                actions: batch.actions[i].clone(),
            }
        })
        .collect();
    forward(loss, agents, batch.reward.clone(), batch.done.clone())
}

/// Gradients of [`loss_at`] with respect to `params` (burn's autodiff), and the loss values.
pub fn gradients_at(
    loss: &OfflineLoss,
    params: &AgentNets,
    target: &AgentNets,
    batch: &Batch,
) -> (GradientsParams, LossValues) {
    let parts = loss_at(loss, params, target, batch);
    let values = parts.values();
    let grads = GradientsParams::from_grads(parts.total.backward(), params);
    (grads, values)
}

/// [`Learner::train_step`] through burn's autodiff end to end: [`gradients_at`] then
/// [`Learner::apply_gradients`]: the same step up to float rounding.
pub fn autodiff_step(learner: &mut Learner, batch: &Batch) -> StepStats {
    learner.begin_step();
    let (grads, loss) = gradients_at(learner.loss(), learner.online(), learner.target(), batch);
    let grad_norm = learner.apply_gradients(grads);
    StepStats { loss, grad_norm }
}
