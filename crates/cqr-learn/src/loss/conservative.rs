//! The conservative (CQL) regulariser, shared by CQL and CQR.

use burn::prelude::*;

/// Log-sum-exp over `dim`, stabilised by subtracting the (detached) maximum.
///
/// The maximum is a constant shift, so detaching it changes no gradient; it only keeps
/// `exp` from overflowing when Q-values are large (returns here are in the hundreds).
///
/// The shifted values are also floored at −60 before `exp`. Once Q-values spread over more
/// than ~87 across actions (they do: the UAV returns reach −10⁴), `exp` of the low ones lands
/// in f32's subnormal range, and subnormal arithmetic is ~100× slower on x86 — it made a
/// training step 10× slower after a few hundred steps. −60 rather than −87 keeps the
/// backward products (e⁻⁶⁰ ≈ 9·10⁻²⁷ times gradients ~10⁻³) normal too. The floor changes the
/// sum by less than A·10⁻²⁶ relative and the clamped entries' gradients (which would be
/// below that) become 0.
pub fn log_sum_exp<const D: usize>(x: Tensor<D>, dim: usize) -> Tensor<D> {
    let m = x.clone().detach().max_dim(dim);
    x.sub(m.clone())
        .clamp_min(-60.0)
        .exp()
        .sum_dim(dim)
        .log()
        .add(m)
}

/// The conservative term of one agent:
///
/// ```text
/// C = mean_b (1/N) Σ_j [ log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b) ]
/// ```
///
/// With N = 1 this is CQL's α-term, paper eq. (2) `Ind_CQL_MARL` (and, summed over agents,
/// eq. (5) `Ind_CQL_CTDE`); with N quantiles it is CQR's, eq. (10) `Ind_CQR_revised` (the
/// SPEC cites it as eq. 9) and eq. (11) `CTDE_CQR`. It pushes down the soft-max of Q over all
/// actions while pushing up the Q of the action in the data, so actions the data never took
/// are not over-estimated.
///
/// The average over j (the 1/N) follows the paper and the SPEC; the authors' code sums over
/// j, which is the same as α·N.
///
/// # Shapes
/// - `z`: `(B, N, A)`, the online network's quantiles at o
/// - `actions`: `(B, 1)`, the data action
/// - output: `(1)`
pub fn conservative_term(z: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<1> {
    let [b, n, _] = z.dims();
    let lse = log_sum_exp(z.clone(), 2); // (B, N, 1)
    let z_a = z.gather(2, action_index(actions, b, n)); // (B, N, 1)
    lse.sub(z_a).mean()
}

/// `(B, 1)` actions → `(B, N, 1)` gather index along the action axis.
pub(crate) fn action_index(actions: Tensor<2, Int>, b: usize, n: usize) -> Tensor<3, Int> {
    let idx = actions.reshape([b, 1, 1]);
    if n == 1 { idx } else { idx.repeat_dim(1, n) }
}
