//! Transcendental functions with the same bits on every machine.
//!
//! The platform's libm (`f64::ln`, `f64::log10`, `f32::ln`, `f64::powi`, …) is not the same
//! code everywhere: glibc, musl, macOS and Windows round differently in the last place, and
//! `powi`'s precision is unspecified. Every transcendental in a result path of this
//! workspace — a reward, a metric, a loss, an optimiser step — goes through this module
//! instead, which computes it in software ([`libm`], a pure-Rust port of musl's routines:
//! its `arch` feature, which other dependencies enable, swaps in hardware instructions only
//! for `sqrt`, `fma` and `rint` — exactly rounded operations — and never for the logarithms
//! used here) or with exactly rounded operations only.
//!
//! | function | used for |
//! |---|---|
//! | [`ln`] | the Exp(1) draw of Rayleigh fading (the env's random stream) |
//! | [`log10`] | power in dBm (the metrics) |
//! | [`ln_f32`] | the log-sum-exp of the conservative term (`cqr-learn`) |
//! | [`powi`] | Adam's bias corrections βᵗ (`cqr-learn`) |
//!
//! `exp` of the log-sum-exp is `cqr-learn`'s own polynomial (plain IEEE arithmetic in a
//! fixed order); `sqrt`, `floor`, `ceil`, `round`, `mul_add`, `min` and `max` are exactly
//! rounded IEEE operations and need nothing. A unit test pins values of each function, so a change of implementation cannot pass unnoticed.

/// Natural logarithm, the same bits on every machine.
#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

/// Base-10 logarithm, the same bits on every machine.
#[inline]
pub fn log10(x: f64) -> f64 {
    libm::log10(x)
}

/// Natural logarithm in f32, the same bits on every machine.
#[inline]
pub fn ln_f32(x: f32) -> f32 {
    libm::logf(x)
}

/// `xⁿ` by binary powering (square and multiply, from the lowest bit of `n`), so its result
/// is a fixed sequence of exactly rounded products.
#[inline]
pub fn powi(mut x: f64, n: u64) -> f64 {
    let mut n = n;
    let mut r = 1.0;
    loop {
        if n & 1 == 1 {
            r *= x;
        }
        n >>= 1;
        if n == 0 {
            return r;
        }
        x *= x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned bits: the same on every machine, whatever its libm.
    #[test]
    fn values_are_pinned() {
        let cases: [(f64, u64); 4] = [
            (ln(2.0), 0x3FE62E42FEFA39EF),
            (ln(1e-300), 0xC085963447F87FB5),
            (log10(50.5), 0x3FFB40AE75C94136),
            (log10(1e-3), 0xC008000000000000),
        ];
        for (i, (got, bits)) in cases.into_iter().enumerate() {
            assert_eq!(
                got.to_bits(),
                bits,
                "case {i}: {got:e} bits {:#X}",
                got.to_bits()
            );
        }
        assert_eq!(
            ln_f32(1.5).to_bits(),
            0x3ECF991F,
            "{:#X}",
            ln_f32(1.5).to_bits()
        );
        assert_eq!(powi(0.999, 0), 1.0);
        assert_eq!(powi(0.5, 10), 1.0 / 1024.0);
        let p = powi(0.999, 1000);
        assert!((p - 0.999f64.powf(1000.0)).abs() < 1e-13, "{p}");
    }
}
