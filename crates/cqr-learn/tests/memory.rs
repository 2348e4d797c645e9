//! The learner's memory stays flat over many training steps.
//!
//! A collection task runs 60,000 DQN steps and an evaluation job of the paper's Table I
//! 188,000 fine-tune steps in one process, so anything a step leaves behind adds up to
//! gigabytes. The host step hands every parameter back to its module as a fresh leaf
//! tensor; on the autodiff device each such leaf is registered in burn's global autodiff
//! graph, which is swept only when some `backward` runs — and the host step runs none. This
//! test is its own file, hence its own process: the resident set it reads is this test's
//! alone.

use cqr_learn::{Algorithm, Batch, Learner, LearnerConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::Transitions;

/// Resident set size of this process in bytes (`/proc/self/statm`, Linux).
fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Random transitions in the environment's shape (2 UAVs, obs 12, 55 actions).
fn data(rows: usize) -> Transitions {
    let mut rng = Pcg64::seed_from_u64(3);
    let (agents, od) = (2, 12);
    let mut t = Transitions::with_capacity(agents, od, rows);
    for _ in 0..rows {
        for _ in 0..agents {
            t.obs
                .extend((0..od).map(|_| rng.random_range(0.0..100.0f32)));
            t.next_obs
                .extend((0..od).map(|_| rng.random_range(0.0..100.0f32)));
            t.actions.push(rng.random_range(0..55));
            t.power_w.push(0.0);
            t.in_risk.push(0);
            t.penalty.push(0);
            t.served.push(-1);
        }
        t.reward.push(rng.random_range(-400.0..-20.0));
        t.done.push(0);
    }
    t
}

#[test]
fn training_steps_leave_nothing_behind() {
    let Some(_) = rss_bytes() else {
        eprintln!("skipped: /proc/self/statm is not readable here (not Linux?)");
        return;
    };
    let d = data(64);
    for alg in [Algorithm::IDqn, Algorithm::CtdeCqr] {
        let mut learner = Learner::new(LearnerConfig::paper(alg, 2, 12, 55)).unwrap();
        let batch = Batch::all(&d, learner.device());
        // warm-up: every scratch buffer and the optimiser's moments reach their size
        for _ in 0..50 {
            learner.train_step(&batch);
        }
        let before = rss_bytes().unwrap();
        let steps = 1500;
        for _ in 0..steps {
            learner.train_step(&batch);
        }
        let grown = rss_bytes().unwrap().saturating_sub(before);
        // unswept, burn's records of the dead leaves grew it by ≈ 20 KB a step (30 MB here)
        assert!(
            grown < 8 << 20,
            "{alg}: the resident set grew by {} KB over {steps} training steps",
            grown >> 10
        );
        // a loss evaluated without its gradient (validation) leaves nothing either: its graph
        // (≈ 8 MB an evaluation), or unswept, its untracked parameters' records (65–440 KB)
        let all = Batch::all(&data(1024), learner.device());
        learner.evaluate(&all);
        let before = rss_bytes().unwrap();
        let evaluations = 150;
        for _ in 0..evaluations {
            learner.evaluate(&all);
        }
        let grown = rss_bytes().unwrap().saturating_sub(before);
        assert!(
            grown < 8 << 20,
            "{alg}: the resident set grew by {} KB over {evaluations} evaluations",
            grown >> 10
        );
    }
}

/// The online DQN behaviour acts greedily on its weights taken out of their modules between
/// two training steps (handed back as fresh leaves, like the host step's): a long run grows
/// the process no more than a short one.
#[test]
fn greedy_actions_of_a_behaviour_run_leave_nothing_behind() {
    use cqr_learn::{OnlineDqnConfig, train_behaviour};
    use uav_env::{EnvConfig, TaskDistribution};
    let Some(_) = rss_bytes() else {
        eprintln!("skipped: /proc/self/statm is not readable here (not Linux?)");
        return;
    };
    let mut env = EnvConfig::paper();
    env.episode_len = 20;
    let task = TaskDistribution::new(&env).sample(1);
    let run = |episodes: usize| {
        let cfg = OnlineDqnConfig {
            episodes,
            eps_steps: 10,
            batch_size: 16,
            replay_capacity: 64,
            prefill_random: 16,
            support: 0..10,
            query: 10..20,
            seed: 5,
            ..OnlineDqnConfig::default()
        };
        train_behaviour(&env, &task, &cfg, |_| {}).unwrap()
    };
    run(10);
    let before = rss_bytes().unwrap();
    // 1,500 steps, each ≈ 2 greedy actions (ε ≈ 0.05 after 10 steps)
    let long = run(75);
    let grown = rss_bytes().unwrap().saturating_sub(before);
    assert_eq!(long.returns.len(), 75);
    assert!(
        grown < 8 << 20,
        "the resident set grew by {} KB over a behaviour run of 1,500 steps",
        grown >> 10
    );
}
