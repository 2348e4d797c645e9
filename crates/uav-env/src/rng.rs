//! The environment's named, portable PRNG.
//!
//! All randomness of `uav-env` (task sampling, reset, risk draws, fading, random policies)
//! comes from [`EnvRng`]: PCG-64 MCG (`rand_pcg::Pcg64Mcg`, 128-bit state, XSL-RR output),
//! whose output stream is fixed by its published algorithm. The conversions to floats and
//! ranges are written here rather than taken from `rand`'s distributions so that a `rand`
//! upgrade can never change a trajectory.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// Seeded PRNG: PCG-64 MCG plus portable conversions.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EnvRng(Pcg64Mcg);

impl EnvRng {
    /// A generator seeded from a 64-bit seed (expanded with SplitMix64, as `rand_core`'s
    /// `seed_from_u64` does; that expansion is part of rand_core's stable contract).
    pub fn seed_from(seed: u64) -> Self {
        EnvRng(Pcg64Mcg::seed_from_u64(seed))
    }

    /// A generator for stream `stream` of the run seeded `seed`: independent streams
    /// for the n environments of a batch, the tasks of a collection, etc.
    pub fn stream(seed: u64, stream: u64) -> Self {
        Self::seed_from(splitmix64(
            seed ^ splitmix64(stream.wrapping_add(0x9E37_79B9_7F4A_7C15)),
        ))
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in [0, n) (Lemire's widening multiply with rejection: unbiased).
    /// `n` must be positive.
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        debug_assert!(n > 0);
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = (self.next_u64() as u128) * (n as u128);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }

    /// True with probability `p` (p ≤ 0 never, p ≥ 1 always, without consuming fewer draws).
    #[inline]
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Exp(1) draw (inverse CDF), used for Rayleigh fading power gains |g|².
    #[inline]
    pub fn exp1(&mut self) -> f64 {
        // 1 − U ∈ (0, 1], so the log is finite.
        -crate::portable::ln(1.0 - self.uniform())
    }
}

/// SplitMix64 finaliser, used to derive independent seeds.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a, 64 bit: a cheap, stable hash of bytes (directory keys, corruption checks; not a
/// cryptographic one).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// First three outputs of `EnvRng::seed_from(42)`.
    const PINNED: [u64; 3] = [
        0x92d6_e5d9_42f4_ad9b,
        0x2220_622a_f23e_6e6f,
        0x5b1e_9c79_7ef9_e726,
    ];

    #[test]
    fn stream_is_pinned() {
        // Pins the generator so a dependency change that alters the stream fails loudly.
        let mut r = EnvRng::seed_from(42);
        let v: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(v, PINNED, "EnvRng stream changed: {v:#x?}");
        assert_ne!(
            EnvRng::stream(1, 0).next_u64(),
            EnvRng::stream(1, 1).next_u64()
        );
    }

    #[test]
    fn below_and_uniform_ranges() {
        let mut r = EnvRng::seed_from(7);
        let mut counts = [0u32; 5];
        for _ in 0..50_000 {
            counts[r.below(5) as usize] += 1;
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
        }
        for c in counts {
            assert!((9_000..11_000).contains(&c), "{counts:?}");
        }
    }
}
