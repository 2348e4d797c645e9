//! The conservative (CQL) regulariser's one host kernel, shared by CQL and CQR: the
//! log-sum-exp of a line of Q-values and its softmax ([`lse_line`]). The term itself,
//!
//! ```text
//! C = mean_b (1/N) Σ_j [ log Σ_ã exp Z_j(o_b, ã) − Z_j(o_b, a_b) ]
//! ```
//!
//! (CQL's α-term with N = 1, paper eqs. `Ind_CQL_MARL` and `Ind_CQL_CTDE`; CQR's with N
//! quantiles, eqs. `Ind_CQR_revised` and `CTDE_CQR`), is computed with its gradient in
//! `loss/host.rs`, and as a burn expression in [`crate::reference::conservative_term`]. The
//! average over j (the 1/N) follows the paper and docs/design.md; the authors' code sums over
//! j, which is the same as α·N (the `authors` [`LossConvention`](super::LossConvention)
//! multiplies the term by N).

use crate::simd::simd_dispatch;

/// Below this shift from the line's maximum, `exp` is floored. Once Q-values spread over
/// more than ~87 across actions (they do: the UAV returns reach −10⁴), `exp` of the low ones
/// lands in f32's subnormal range, and subnormal arithmetic is ~100× slower on x86 — it made
/// a training step 10× slower after a few hundred steps. −60 rather than −87 keeps the
/// backward products (e⁻⁶⁰ ≈ 9·10⁻²⁷ times gradients ~10⁻³) normal too. The floor changes
/// the sum by less than A·10⁻²⁶ relative and the clamped entries' gradients (which would be
/// below that) become 0.
const FLOOR: f32 = -60.0;

simd_dispatch! {
    /// Log-sum-exp of one line `x`, its softmax written to `p`, with the SIMD width the CPU
    /// offers ([`simd_dispatch`]: a fixed order of operations, sixteen running sums whatever
    /// the width, so every width gives the same bits).
    pub(crate) fn lse_line(x: &[f32], p: &mut [f32]) -> f32 = lse_line_any;
}

/// Lanes of the running maxima and sums of [`lse_line`].
const LANES: usize = 16;

#[inline(always)]
fn lse_line_any(x: &[f32], p: &mut [f32]) -> f32 {
    let p = &mut p[..x.len()];
    // The maximum over running maxima (one long chain of `max` does not vectorise).
    // `f32::max` skips a NaN, but a NaN in x still makes its exp, s and the result NaN, so a
    // diverged loss stays visible.
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = x.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..LANES {
            acc[k] = acc[k].max(c[k]);
        }
    }
    let m = rest
        .iter()
        .chain(&acc)
        .fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    for (e, &v) in p.iter_mut().zip(x) {
        *e = exp_floored(v - m);
    }
    // Σ exp as sixteen running sums, added up in a fixed order.
    let mut sums = [0f32; LANES];
    let chunks = p.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..LANES {
            sums[k] += c[k];
        }
    }
    let s = sums.iter().chain(rest).fold(0f32, |s, &v| s + v);
    for (e, &v) in p.iter_mut().zip(x) {
        *e = if v - m < FLOOR { 0.0 } else { *e / s };
    }
    uav_env::portable::ln_f32(s) + m
}

/// `exp(max(d, −60))` for `d ≤ 0` (a shift from the line's maximum), branch-free so a loop
/// of it vectorises: d = n·ln 2 + r with n = round(d/ln 2) and |r| ≤ ln 2 / 2 (ln 2 in two
/// parts, Cody and Waite), e^r by a degree-6 polynomial (Cephes' `expf` coefficients,
/// within 2 ulp of the correctly rounded value on this range), times 2ⁿ built from the
/// exponent bits. A NaN stays NaN.
#[inline(always)]
fn exp_floored(d: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5·2²³ rounds to the nearest integer (ties to even).
    const ROUND: f32 = 12_582_912.0;
    let d = d.max(FLOOR);
    let t = d * LOG2E + ROUND;
    let n = t - ROUND;
    let r = (d - n * LN2_HI) - n * LN2_LO;
    let mut q = 1.987_569_2e-4f32;
    q = q * r + 1.398_199_9e-3;
    q = q * r + 8.333_452e-3;
    q = q * r + 4.166_579_6e-2;
    q = q * r + 1.666_666_5e-1;
    q = q * r + 0.5; // Cephes' 5.0000001201e-1, rounded to f32
    let e = q * r * r + r + 1.0;
    // n ∈ [−87, 0]: 2ⁿ is a normal float. (The low bits of t hold n + 1.5·2²³'s pattern.)
    let n = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    e * f32::from_bits(((n + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The polynomial `exp` is within 2 ulp of the exact value on the whole range used
    /// [−60, 0], and floors below it.
    #[test]
    fn exp_floored_is_within_two_ulp() {
        let mut worst = 0f64;
        let steps = 2_000_000;
        for i in 0..=steps {
            let d = -60.0 * i as f32 / steps as f32;
            let got = f64::from(exp_floored(d));
            let exact = f64::from(d).exp();
            let ulp = f64::from(f32::EPSILON) * exact;
            worst = worst.max((got - exact).abs() / ulp);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp_floored(-1000.0), exp_floored(FLOOR));
        assert_eq!(exp_floored(0.0), 1.0);
    }

    /// Every SIMD width gives the same bits, and the values agree with f64 arithmetic.
    #[test]
    fn lse_line_is_the_same_on_every_width_and_accurate() {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 200.0 - 150.0
        };
        for len in [1usize, 5, 16, 17, 55, 100] {
            let x: Vec<f32> = (0..len).map(|_| next()).collect();
            let (mut p, mut q) = (vec![0f32; len], vec![0f32; len]);
            // The dispatched width (AVX-512 or AVX2 where the CPU has it) against the body
            // compiled for the baseline target (SSE2 on x86-64).
            let v = lse_line_any(&x, &mut p);
            let w = lse_line(&x, &mut q);
            assert_eq!(w.to_bits(), v.to_bits(), "len {len}");
            assert_eq!(
                p.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                q.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
            let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
            let s: f64 = x.iter().map(|&v| (v as f64 - m).max(-60.0).exp()).sum();
            let exact = s.ln() + m;
            assert!(
                (v as f64 - exact).abs() <= 1e-6 * exact.abs().max(1.0),
                "len {len}"
            );
            for (pi, &xi) in p.iter().zip(&x) {
                let e = if (xi as f64 - m) < -60.0 {
                    0.0
                } else {
                    (xi as f64 - m).exp() / s
                };
                assert!((*pi as f64 - e).abs() <= 1e-6 * e + 1e-30, "len {len}");
            }
        }
    }
}
