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
///
/// The value is computed off the graph and the gradient is attached through its closed form,
/// ∂ lse/∂x = softmax(x): `lse + Σ (x − x̄)·p` with x̄ = x detached and p the (detached)
/// softmax. `x − x̄` is exactly 0, so the value keeps its bits; the graph holds one product
/// instead of the chain sub → clamp → exp → sum → log, whose backward recomputed `exp`.
/// The detached maximum, sum, logarithm and softmax are one pass over the values on the host
/// (`lse_and_softmax`) rather than ten tensor kernels, each allocating its output.
pub fn log_sum_exp<const D: usize>(x: Tensor<D>, dim: usize) -> Tensor<D> {
    let xd = x.clone().detach();
    let (value, p) = lse_and_softmax(&xd, dim);
    value.add(x.sub(xd).mul(p).sum_dim(dim))
}

/// Below this shift from the maximum, `exp` is floored (see [`log_sum_exp`]).
const FLOOR: f32 = -60.0;

/// Log-sum-exp along `dim` (that axis kept with length 1) and the softmax along `dim`, of
/// a tensor without gradient: per line, m = max, s = Σ exp(max(x − m, −60)),
/// lse = ln s + m, p = exp(x − m)/s, and p = 0 where x − m < −60.
fn lse_and_softmax<const D: usize>(x: &Tensor<D>, dim: usize) -> (Tensor<D>, Tensor<D>) {
    let dims = x.dims();
    let device = x.device();
    let values = x
        .clone()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 after convert");
    let len = dims[dim];
    let inner: usize = dims[dim + 1..].iter().product();
    let outer: usize = dims[..dim].iter().product();
    let mut lse = vec![0f32; outer * inner];
    let mut p = vec![0f32; values.len()];
    if inner == 1 {
        // The usual case (the last axis): each line is contiguous.
        for ((x, p), lse) in values
            .chunks_exact(len)
            .zip(p.chunks_exact_mut(len))
            .zip(&mut lse)
        {
            *lse = lse_line(x, p);
        }
    } else {
        let (mut x, mut q) = (vec![0f32; len], vec![0f32; len]);
        for o in 0..outer {
            for i in 0..inner {
                let at = |k: usize| (o * len + k) * inner + i;
                x.iter_mut()
                    .enumerate()
                    .for_each(|(k, v)| *v = values[at(k)]);
                lse[o * inner + i] = lse_line(&x, &mut q);
                q.iter().enumerate().for_each(|(k, &v)| p[at(k)] = v);
            }
        }
    }
    let mut lse_dims = dims;
    lse_dims[dim] = 1;
    (
        Tensor::from_data(TensorData::new(lse, lse_dims), &device),
        Tensor::from_data(TensorData::new(p, dims), &device),
    )
}

/// Log-sum-exp of one line `x`, its softmax written to `p`.
fn lse_line(x: &[f32], p: &mut [f32]) -> f32 {
    // The maximum over eight running maxima (one long chain of `max` does not vectorise).
    // `f32::max` skips a NaN, but a NaN in x still makes its exp, s and the result NaN, so a
    // diverged loss stays visible.
    let mut acc = [f32::NEG_INFINITY; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            acc[k] = acc[k].max(c[k]);
        }
    }
    let m = rest
        .iter()
        .chain(&acc)
        .fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let mut s = 0f32;
    for (e, &v) in p.iter_mut().zip(x) {
        *e = (v - m).max(FLOOR).exp();
        s += *e;
    }
    for (e, &v) in p.iter_mut().zip(x) {
        *e = if v - m < FLOOR { 0.0 } else { *e / s };
    }
    s.ln() + m
}

/// The conservative term of one agent:
///
/// ```text
/// C = mean_b (1/N) Σ_j [ log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b) ]
/// ```
///
/// With N = 1 this is CQL's α-term, paper eq. `Ind_CQL_MARL` (and, summed over agents,
/// eq. `Ind_CQL_CTDE`); with N quantiles it is CQR's, eqs. `Ind_CQR_revised` and
/// `CTDE_CQR`. It pushes down the soft-max of Q over all
/// actions while pushing up the Q of the action in the data, so actions the data never took
/// are not over-estimated.
///
/// The average over j (the 1/N) follows the paper and the SPEC; the authors' code sums over
/// j, which is the same as α·N (the `authors` [`LossConvention`](super::LossConvention)
/// multiplies this term by N).
///
/// # Shapes
/// - `z`: `(B, N, A)`, the online network's quantiles at o
/// - `actions`: `(B, 1)`, the data action
/// - output: `(1)`
pub fn conservative_term(z: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<1> {
    let [b, n, _] = z.dims();
    let z_a = z.clone().gather(2, action_index(actions, b, n)); // (B, N, 1)
    conservative_from(z, z_a)
}

/// [`conservative_term`] given the already gathered `z_a = Z_j(o_b, a_b)` `(B, N, 1)` (the
/// loss shares one gather between this term and the TD part).
pub(crate) fn conservative_from(z: Tensor<3>, z_a: Tensor<3>) -> Tensor<1> {
    let lse = log_sum_exp(z, 2); // (B, N, 1)
    lse.sub(z_a).mean()
}

/// `(B, 1)` actions → `(B, N, 1)` gather index along the action axis.
pub(crate) fn action_index(actions: Tensor<2, Int>, b: usize, n: usize) -> Tensor<3, Int> {
    let idx = actions.reshape([b, 1, 1]);
    if n == 1 { idx } else { idx.repeat_dim(1, n) }
}
