//! A collection's memory estimate and the machine's limit it is checked against.

use anyhow::{Result, bail};
use uav_env::{Behaviour, EnvConfig};

use super::settings::CollectPlan;
use crate::refuse;
use crate::setting::Setting;

/// Bytes of one stored transition of `plan`'s env: observations and next observations
/// (f32), actions (u32), and the reward, done and per-UAV step info (f64 / bytes).
pub(crate) fn transition_bytes(c: &EnvConfig) -> f64 {
    let agents = c.uavs as f64;
    let obs = c.obs_dim() as f64;
    2.0 * agents * obs * 4.0 + agents * 4.0 + 8.0 + 1.0 + agents * (8.0 + 8.0 + 2.0)
}

/// Estimated memory of a collection: (bytes per task being collected, bytes with `jobs`
/// tasks at once). A `dqn` task holds its whole online run (episodes × steps transitions)
/// and its replay of global states.
pub fn memory_estimate(plan: &CollectPlan, jobs: usize) -> (f64, f64) {
    let c = &plan.config;
    let per = transition_bytes(c);
    let rows = match &plan.behaviour {
        Behaviour::Dqn { settings } => {
            let episodes = settings
                .get("episodes")
                .and_then(|v| v.as_u64())
                .unwrap_or(300);
            let replay = settings
                .get("replay_capacity")
                .and_then(|v| v.as_u64())
                .unwrap_or(100_000);
            (episodes * c.episode_len as u64 + replay) as f64
        }
        _ => plan.sizes.total() as f64,
    };
    let per_task = rows * per;
    let at_once = jobs.min(plan.train.len() + plan.test.len()).max(1) as f64;
    (per_task, per_task * at_once)
}

/// The memory a run may use, in bytes: `MCQR_MEMORY_LIMIT` (bytes) when set, else the
/// smaller of this machine's memory (`MemTotal` in /proc/meminfo) and the cgroup's
/// `memory.max`; `None` where neither can be read (no bound is then applied).
pub fn memory_limit() -> Result<Option<f64>> {
    if let Ok(v) = std::env::var("MCQR_MEMORY_LIMIT") {
        let b: u64 = v.trim().parse().map_err(|_| {
            anyhow::anyhow!(
                "MCQR_MEMORY_LIMIT={v}: must be a number of bytes in 1..={}",
                u64::MAX
            )
        })?;
        if b == 0 {
            bail!(
                "MCQR_MEMORY_LIMIT=0: must be a number of bytes in 1..={}",
                u64::MAX
            );
        }
        return Ok(Some(b as f64));
    }
    let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .map(|kb| kb * 1024.0)
    });
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|t| t.trim().parse::<f64>().ok());
    Ok(match (total, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    })
}

/// Refuses a collection whose memory estimate ([`memory_estimate`]) exceeds
/// [`memory_limit`], naming the sizes to lower, before anything is allocated or written.
pub fn check_memory(plan: &CollectPlan, jobs: usize) -> Result<()> {
    let (per_task, total) = memory_estimate(plan, jobs);
    if let Some(limit) = memory_limit()?
        && total > limit
    {
        refuse!(
            Setting::Support,
            format!(" {} / ", plan.sizes.support),
            Setting::Query,
            format!(
                " {}: a collection needs ≈ {:.1} MB per task ({:.1} MB with {} worker thread(s)), more than the {:.1} MB this machine has (MemTotal, cgroup memory.max or MCQR_MEMORY_LIMIT); lower ",
                plan.sizes.query,
                per_task / 1e6,
                total / 1e6,
                jobs.min(plan.train.len() + plan.test.len()).max(1),
                limit / 1e6
            ),
            Setting::Support,
            "/",
            Setting::Query,
            " (or ",
            Setting::DqnEpisodes,
            ") or ",
            Setting::Jobs
        );
    }
    Ok(())
}
