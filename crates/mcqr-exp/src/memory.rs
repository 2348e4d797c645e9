//! Memory estimates of the learner stages (train, meta-train, eval), checked before a
//! network is allocated, as `collect` checks its own ([`crate::collect::check_memory`]):
//! a stage that would not fit is refused with a message naming the flags that size it.

use anyhow::{Result, bail};
use cqr_learn::QNetConfig;

use crate::collect::memory_limit;

/// The most memory any learner stage may plan for, whatever the machine has (1 TiB).
pub const MAX_LEARNER_BYTES: f64 = (1u64 << 40) as f64;

/// Copies of the parameters a learner holds: online and target networks, gradient, Adam's
/// two moments and the host copies of the deterministic kernels.
const LEARNER_COPIES: f64 = 8.0;
/// Activations kept per layer and row: forward and backward of the online network on the
/// observations, the target network on the next observations, and their host copies.
const ACTIVATION_COPIES: f64 = 6.0;

/// What sizes a learner's memory: its network, agents, minibatch rows, and the further
/// parameter copies of a meta-gradient (θ′ after each inner step, the finite-difference
/// probes) or of concurrent fine-tunes.
#[derive(Debug, Clone)]
pub struct LearnerSize<'a> {
    /// One agent's network.
    pub net: &'a QNetConfig,
    /// Agents (one network each).
    pub agents: usize,
    /// Rows of a minibatch.
    pub batch: usize,
    /// Parameter copies beyond a plain learner's (meta-train: inner steps + 4).
    pub extra_copies: usize,
    /// Learners alive at once (eval: its worker threads).
    pub learners: usize,
    /// Parameter copies held once beside the learners (eval: every seed's checkpoint,
    /// online and target).
    pub shared_copies: usize,
}

impl LearnerSize<'_> {
    /// Estimated bytes; infinite when a size overflows.
    pub fn bytes(&self) -> f64 {
        let params = self
            .net
            .checked_num_params()
            .map_or(f64::INFINITY, |n| n as f64);
        let widths: f64 = [
            self.net.obs_dim,
            self.net.num_actions.saturating_mul(self.net.quantiles),
        ]
        .iter()
        .chain(&self.net.hidden)
        .map(|&w| w as f64)
        .sum();
        let agents = self.agents as f64;
        let per_learner = params * agents * (LEARNER_COPIES + self.extra_copies as f64) * 4.0
            + self.batch as f64 * widths * agents * ACTIVATION_COPIES * 4.0;
        per_learner * self.learners.max(1) as f64
            + params * agents * self.shared_copies as f64 * 4.0
    }
}

/// Refuses a learner stage (`what`: `train`, `meta-train`, `eval`) whose estimate exceeds
/// the machine's memory ([`memory_limit`]) or [`MAX_LEARNER_BYTES`], naming `flags`, the
/// settings that size it.
pub fn check_learner_memory(what: &str, flags: &str, size: &LearnerSize<'_>) -> Result<()> {
    let need = size.bytes();
    let machine = memory_limit()?;
    let limit = machine.map_or(MAX_LEARNER_BYTES, |m| m.min(MAX_LEARNER_BYTES));
    // Larger than the limit, or not comparable (NaN): refused.
    if need.partial_cmp(&limit).is_none_or(|o| o.is_gt()) {
        bail!(
            "{flags}: {what} needs ≈ {:.1} MB ({} agent(s) of {} parameters, minibatch {}), more than the {:.1} MB {}; lower {flags}",
            need / 1e6,
            size.agents,
            size.net
                .checked_num_params()
                .map_or("an overflowing number of".into(), |n| n.to_string()),
            size.batch,
            limit / 1e6,
            if machine.is_some_and(|m| m <= MAX_LEARNER_BYTES) {
                "this machine has (MemTotal, cgroup memory.max or MCQR_MEMORY_LIMIT)"
            } else {
                "any learner may plan for"
            }
        );
    }
    Ok(())
}

/// [`check_learner_memory`] for one learner of `learner`'s size, with `extra_copies` more
/// parameter copies (meta-train: inner steps + 4); `names` are the front end's names of the
/// settings that size it.
pub fn check_one_learner(
    what: &str,
    names: &str,
    learner: &cqr_learn::LearnerConfig,
    extra_copies: usize,
) -> Result<()> {
    check_learner_memory(
        what,
        names,
        &LearnerSize {
            net: &learner.net,
            agents: learner.agents,
            batch: learner.batch_size,
            extra_copies,
            learners: 1,
            shared_copies: 0,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_learner_that_would_not_fit_is_refused_naming_its_flags() {
        let net = QNetConfig::paper(12, 55, 8);
        let small = LearnerSize {
            net: &net,
            agents: 2,
            batch: 64,
            extra_copies: 0,
            learners: 1,
            shared_copies: 0,
        };
        assert!(small.bytes() < 1e8, "{}", small.bytes());
        let wide = QNetConfig {
            hidden: vec![60_000, 60_000],
            ..net.clone()
        };
        let big = LearnerSize {
            net: &wide,
            agents: 2,
            batch: 64,
            extra_copies: 1000,
            learners: 1,
            shared_copies: 0,
        };
        let e = check_learner_memory("meta-train", "--hidden/--inner-steps", &big)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--hidden/--inner-steps: meta-train needs"),
            "{e}"
        );
    }
}
