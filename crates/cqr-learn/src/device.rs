//! The device training runs on, and the sweep of burn's autodiff records that the host
//! step (which runs no backward) needs after every step.

use burn::prelude::*;

/// The device training runs on: Flex with autodiff.
pub fn train_device() -> Device {
    Device::flex().autodiff()
}

/// Frees what burn's autodiff still records of tensors that no longer exist.
///
/// burn registers every tracked tensor — each leaf made trainable, each result of an op on
/// one — in a process-wide graph, and sweeps the records of dropped tensors only when some
/// `backward` runs. The host step makes fresh trainable leaves every step and runs no
/// backward; unswept, the dead leaves' records accumulate (≈ 20 KB per DQN step: a
/// collection task's process grew by 0.5 GB, an evaluation job's would by tens of GB). A
/// loss that is only a number is computed by [`crate::trainer::loss_values_at`] instead, since this sweep
/// does not reach a graph hanging off live leaves. This runs burn's own sweep, the backward
/// of a one-element tensor; records of tensors still alive, in this thread or another, are
/// kept. `tests/memory.rs` checks that training and evaluating leave the process's memory
/// flat.
pub fn release_autodiff_records() {
    let x = Tensor::<1>::zeros([1], &train_device()).require_grad();
    let _ = x.sum().backward();
}
