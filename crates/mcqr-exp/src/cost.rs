//! The work a stage did, for the stage profile (README, `bench/stage_profile.py`): the
//! FLOPs of the host kernels ([`cqr_learn::thread_flops`], counted as the matrix products
//! run) and the CPU seconds of the threads that did them. Each stage writes its own
//! profile file beside its outputs; nothing reads it back into a result.

use std::ops::{Add, AddAssign};

use serde::{Deserialize, Serialize};

/// FLOPs and thread CPU seconds of a piece of work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Cost {
    /// Floating-point operations of the matrix products (2·m·n·k each).
    pub flops: u64,
    /// CPU seconds of the thread(s) that ran it.
    pub cpu_s: f64,
}

impl Cost {
    /// Runs `f` on this thread and returns its result with its cost.
    pub fn measure<T>(f: impl FnOnce() -> T) -> (T, Cost) {
        let flops = cqr_learn::thread_flops();
        let cpu = cpu_time::ThreadTime::now();
        let r = f();
        let cost = Cost {
            flops: cqr_learn::thread_flops() - flops,
            cpu_s: cpu.elapsed().as_secs_f64(),
        };
        (r, cost)
    }
}

impl Add for Cost {
    type Output = Cost;
    fn add(self, o: Cost) -> Cost {
        Cost {
            flops: self.flops + o.flops,
            cpu_s: self.cpu_s + o.cpu_s,
        }
    }
}

impl AddAssign for Cost {
    fn add_assign(&mut self, o: Cost) {
        *self = *self + o;
    }
}

impl std::iter::Sum for Cost {
    fn sum<I: Iterator<Item = Cost>>(it: I) -> Cost {
        it.fold(Cost::default(), Add::add)
    }
}

/// Writes `profile` as `dir/NAME.json` (atomically), with the matrix kernel that did the
/// work (`"kernel"`: [`cqr_learn::matmul::Kernel::name`]).
pub fn write_profile(
    dir: &std::path::Path,
    name: &str,
    profile: &serde_json::Value,
) -> anyhow::Result<()> {
    let mut profile = profile.clone();
    if let Some(o) = profile.as_object_mut() {
        o.insert(
            "kernel".into(),
            cqr_learn::matmul::Kernel::detected().name().into(),
        );
    }
    crate::io::write_atomic(
        &dir.join(format!("{name}.json")),
        serde_json::to_string_pretty(&profile)?.as_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn costs_add_up() {
        let (v, c) = Cost::measure(|| (0..100_000u64).map(|x| x * x).sum::<u64>());
        assert!(v > 0 && c.flops == 0 && c.cpu_s >= 0.0);
        let a = Cost {
            flops: 3,
            cpu_s: 1.5,
        };
        let s: Cost = [a, a].into_iter().sum();
        assert_eq!(
            s,
            Cost {
                flops: 6,
                cpu_s: 3.0
            }
        );
    }
}
