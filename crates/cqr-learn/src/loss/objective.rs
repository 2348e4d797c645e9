//! The TD part every offline loss has, and its weights.

use burn::prelude::*;

/// The TD part of a loss and how it is weighted against the conservative term:
/// `L = td_weight · Σ_groups td(pred, y) + cql_weight · Σ_i conservative_scale · C^i`.
pub trait TdObjective {
    /// TD loss of one group.
    ///
    /// # Shapes
    /// - `pred`: `(B, N)`; `target`: `(B, N)` (detached); output `(1)`
    fn td(&self, pred: Tensor<2>, target: Tensor<2>) -> Tensor<1>;
    /// Weight of the TD part (CQR: ½ or 1 by [`LossConvention`](super::LossConvention); 1 otherwise).
    fn td_weight(&self) -> f64 {
        1.0
    }
    /// Weight α of the conservative term (0 for DQN and QR-DQN).
    fn cql_weight(&self) -> f64 {
        0.0
    }
    /// Factor turning the quantile-averaged conservative term C^i into the one the loss
    /// uses (N for the `authors` convention's sum over quantiles, 1 otherwise).
    fn conservative_scale(&self) -> f64 {
        1.0
    }
}
