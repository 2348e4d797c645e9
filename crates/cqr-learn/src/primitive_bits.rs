//! Every element-wise primitive of a result path gives the same bits at every SIMD width
//! and on every architecture.
//!
//! Two checks per primitive, on inputs chosen to expose a change in the order or the kind of
//! rounding steps: sums that cancel (large values of both signs beside small ones), values at
//! and below the smallest normal f32, and lengths that are a multiple of no vector width.
//!
//! 1. **Widths on this CPU:** the primitive under every matrix kernel this CPU can run (each
//!    kernel caps the element-wise SIMD width, [`crate::matmul::Kernel::simd_width`]) gives
//!    the bits of the portable one.
//! 2. **Across architectures:** the SHA-256 of the portable outputs equals the one recorded
//!    in `tests/data/primitive-bits.sha256` (made on x86-64). The test suite runs this test
//!    on an aarch64 build too (NEON, under `qemu-aarch64`; `scripts/test.sh`), so a
//!    primitive whose bits depend on the architecture fails there, naming itself.
//!
//! `MCQR_RECORD_PRIMITIVE_BITS=1` prints the digests instead of comparing them (to record
//! them once, with the reason, when a change has to move bits).

use std::collections::BTreeMap;

use burn::prelude::*;
use sha2::{Digest, Sha256};

use crate::matmul::{Kernel, with_kernel};
use crate::optim::{AdamStep, adam_pass, sum_squares};
use crate::simd::{dot_f32, sum_f32};

/// Lengths around and between every vector width (1, 4, 8, 16 lanes, blocks of 32, 64, 128).
const LENGTHS: [usize; 16] = [0, 1, 3, 4, 7, 8, 9, 15, 16, 17, 31, 33, 63, 65, 129, 1003];

/// A xorshift stream of f32 values in [−scale/2, scale/2).
struct Stream(u64);

impl Stream {
    fn next(&mut self, scale: f32) -> f32 {
        let x = &mut self.0;
        *x ^= *x << 13;
        *x ^= *x >> 7;
        *x ^= *x << 17;
        ((*x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * scale
    }
}

/// `n` values mixing the cases that expose rounding: cancelling pairs of large values, small
/// values beside them, subnormals and values at the normal threshold, exact zeros of both
/// signs.
fn hostile(n: usize, seed: u64) -> Vec<f32> {
    let mut s = Stream(seed | 1);
    (0..n)
        .map(|i| match i % 9 {
            0 => s.next(2.0e7),
            1 => -s.next(2.0e7),
            2 => s.next(1.0),
            3 => s.next(1e-3),
            4 => f32::MIN_POSITIVE * s.next(4.0),
            5 => f32::from_bits(1 + (s.next(1.0).to_bits() & 0x3f_ffff)),
            6 => {
                if i % 2 == 0 {
                    0.0
                } else {
                    -0.0
                }
            }
            7 => s.next(3.0e4),
            _ => s.next(1e-30),
        })
        .collect()
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|f| f.to_bits()).collect()
}

/// Each primitive's outputs on every hostile input, as the bits of f32 (or f64) values.
type Outputs = BTreeMap<&'static str, Vec<u64>>;

/// Runs every primitive on every input (under whatever kernel the caller set).
fn outputs() -> Outputs {
    let mut out: Outputs = BTreeMap::new();
    let mut put = |name: &'static str, v: Vec<u64>| out.entry(name).or_default().extend(v);
    for (k, &n) in LENGTHS.iter().enumerate() {
        let x = hostile(n, 11 + k as u64);
        let y = hostile(n, 101 + k as u64);
        put("sum_f32", vec![u64::from(sum_f32(&x).to_bits())]);
        put("dot_f32", vec![u64::from(dot_f32(&x, &y).to_bits())]);
        put("sum_squares", vec![sum_squares(&x).to_bits()]);

        // The Adam pass with and without clipping and Polyak target; gradients of all sizes.
        let small = |v: &[f32], s: f32| v.iter().map(|a| a * s).collect::<Vec<f32>>();
        for (coef, polyak) in [(1.0, false), (0.37, false), (1.0, true)] {
            let step = AdamStep {
                b1: 0.9,
                b2: 0.999,
                step_size: 1e-3,
                inv_bc2_sqrt: 31.6,
                eps: 1e-8,
                coef,
            };
            let mut theta = small(&y, 1e-7);
            let mut m = small(&x, 1e-9);
            let mut v: Vec<f32> = small(&y, 1e-12).iter().map(|a| a.abs()).collect();
            let mut target = small(&x, 1e-7);
            let grad = small(&x, 1e-6);
            let tgt = polyak.then_some((&mut target[..], 0.995f32, 0.005f32));
            adam_pass(&step, &mut theta, &grad, &mut m, &mut v, tgt);
            for part in [&theta, &m, &v, &target] {
                put("adam_pass", bits(part).into_iter().map(u64::from).collect());
            }
        }

        // Log-sum-exp and softmax of a line (the conservative term's inner loop).
        let line: Vec<f32> = y.iter().map(|a| a * 1e-6).collect();
        let mut p = vec![0f32; line.len()];
        if !line.is_empty() {
            let lse = crate::loss::conservative::lse_line(&line, &mut p);
            put("lse_line", vec![u64::from(lse.to_bits())]);
            put("lse_line", bits(&p).into_iter().map(u64::from).collect());
        }
    }
    // The parameter-space vectors of meta-training: ‖v‖² per agent, ⟨u, v⟩ and u + a·v on a
    // small network's shape.
    let device = Device::flex();
    let cfg = crate::qnet::QNetConfig {
        obs_dim: 13,
        num_actions: 5,
        quantiles: 3,
        hidden: vec![9, 17],
    };
    let nets = crate::qnet::AgentNets::init(&cfg, 2, 7, &device).expect("a valid network");
    let u = crate::maml::ParamVec::random_like(&nets, 3);
    let mut v = crate::maml::ParamVec::random_like(&nets, 4);
    put(
        "param_vec",
        u.sq_norm_per_agent().iter().map(|x| x.to_bits()).collect(),
    );
    put("param_vec", vec![u.dot(&v).to_bits()]);
    v.add_scaled_per_agent(&[-0.3, 1e-4], &u);
    v.scale_per_agent(&[0.5 / 3e-3, 7.0]);
    put(
        "param_vec",
        v.to_host().iter().map(|x| u64::from(x.to_bits())).collect(),
    );
    out
}

/// The SHA-256 of one primitive's outputs, hex.
fn digest(values: &[u64]) -> String {
    let mut h = Sha256::new();
    for v in values {
        h.update(v.to_le_bytes());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn every_width_gives_the_bits_of_the_portable_loop() {
    let portable = with_kernel(Kernel::Scalar, outputs);
    for kernel in Kernel::available() {
        let got = with_kernel(kernel, outputs);
        for (name, want) in &portable {
            assert!(
                got[name] == *want,
                "{name}: the {kernel} kernel's width gives other bits than the portable loop"
            );
        }
    }
}

#[test]
fn every_architecture_gives_the_recorded_bits() {
    let recorded = include_str!("../tests/data/primitive-bits.sha256");
    let recorded: BTreeMap<&str, &str> = recorded
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (hash, name) = l.split_once("  ").expect("`HASH  NAME` lines");
            (name.trim(), hash.trim())
        })
        .collect();
    let got = with_kernel(Kernel::available()[0], outputs);
    if std::env::var_os("MCQR_RECORD_PRIMITIVE_BITS").is_some() {
        for (name, values) in &got {
            println!("{}  {name}", digest(values));
        }
        return;
    }
    let mut differ = Vec::new();
    for (name, values) in &got {
        match recorded.get(name) {
            Some(want) if *want == digest(values) => {}
            Some(_) => differ.push(format!("{name} (other bits)")),
            None => differ.push(format!("{name} (no recorded digest)")),
        }
    }
    assert!(
        differ.is_empty(),
        "on {} ({} kernel) these primitives give other bits than recorded: {}",
        std::env::consts::ARCH,
        Kernel::available()[0],
        differ.join(", ")
    );
}
