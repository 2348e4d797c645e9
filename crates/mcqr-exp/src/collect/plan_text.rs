//! The text of `collect --dry-run`.

use std::path::Path;

use uav_env::Behaviour;

use super::memory::{check_memory, memory_estimate};
use super::settings::{CollectPlan, existing_collection};
use crate::setting::{Setting, chain_text};

/// What a collection will do, as lines of text (`collect --dry-run`), with a note where
/// `out` already holds collection files and `force` is not given; a refusal names each
/// setting as `say` says it (the CLI: its flag).
pub fn plan_text(
    plan: &CollectPlan,
    out: &Path,
    jobs: usize,
    force: bool,
    say: impl Fn(Setting) -> String,
) -> String {
    let mut t = String::new();
    macro_rules! println {
        ($($a:tt)*) => {{ t.push_str(&format!($($a)*)); t.push('\n'); }};
    }
    let s = plan.sizes;
    println!(
        "collect {} train + {} test tasks into {}",
        plan.train.len(),
        plan.test.len(),
        out.display()
    );
    println!(
        "  behaviour {} | support {} + query {} transitions per task | seed {} | tasks {} | {} worker thread(s)",
        plan.behaviour, s.support, s.query, plan.seed, plan.tasks_source, jobs
    );
    let c = &plan.config;
    println!(
        "  env: {}×{} grid, {} devices, {} UAVs, episode {} steps, p_risk {}, fading {}",
        c.grid, c.grid, c.devices, c.uavs, c.episode_len, c.p_risk, c.fading
    );
    for e in plan.train.iter().chain(&plan.test) {
        println!(
            "  {:<12} λ = {:<6} risk origin ({}, {})  seed {:>20}  -> {}",
            e.name, e.task.lambda, e.task.risk_origin[0], e.task.risk_origin[1], e.seed, e.file
        );
    }
    let (per_task, total) = memory_estimate(plan, jobs);
    println!(
        "  memory: ≈ {:.1} MB per task being collected, ≈ {:.1} MB at once with {} worker thread(s) (estimate: the task's transitions{})",
        per_task / 1e6,
        total / 1e6,
        jobs.min(plan.train.len() + plan.test.len()).max(1),
        if matches!(plan.behaviour, Behaviour::Dqn { .. }) {
            ", the online DQN's whole recorded experience and its replay"
        } else {
            ""
        }
    );
    if let Err(e) = check_memory(plan, jobs) {
        println!("  refused: {}", chain_text(&e, &say));
    }
    println!("  then tasks.json");
    let existing = existing_collection(out);
    if !existing.is_empty() && !force {
        println!(
            "note: {} already holds {} collection file(s); a real run needs {}",
            out.display(),
            existing.len(),
            say(Setting::Force)
        );
    }
    t
}
