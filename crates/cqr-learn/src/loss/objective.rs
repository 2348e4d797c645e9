//! How every offline loss weights its TD part against its conservative term.

/// The weights of a loss's parts:
/// `L = td_weight · Σ_groups td(pred, y) + cql_weight · Σ_i conservative_scale · C^i`, with
/// td the type's TD loss (its formula in its documentation; computed in `loss/host.rs`, and
/// as a burn expression in [`crate::reference`]).
pub trait TdObjective {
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
