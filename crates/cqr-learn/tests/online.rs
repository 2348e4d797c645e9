//! The online DQN behaviour trainer (design §3) on a shortened environment.

use cqr_learn::{OnlineDqnConfig, record_behaviour, train_behaviour};
use uav_env::{EnvConfig, TaskDistribution};

fn tiny() -> (EnvConfig, OnlineDqnConfig) {
    let mut env = EnvConfig::paper();
    env.episode_len = 10;
    let cfg = OnlineDqnConfig {
        episodes: 6,
        hidden: vec![16],
        eps_steps: 30,
        batch_size: 8,
        replay_capacity: 40,
        prefill_random: 10,
        support: 20..30,
        query: 30..45,
        seed: 7,
        ..OnlineDqnConfig::default()
    };
    (env, cfg)
}

#[test]
fn behaviour_run_keeps_the_configured_windows_of_its_experience() {
    let (env, cfg) = tiny();
    let task = TaskDistribution::new(&env).sample(3);
    let mut reports = Vec::new();
    let run = train_behaviour(&env, &task, &cfg, |r| reports.push(*r)).unwrap();
    assert_eq!(reports.len(), 6);
    assert_eq!(reports.last().unwrap().steps, 60);
    assert_eq!(run.returns.len(), 6);
    assert!(run.returns.iter().all(|r| r.is_finite() && *r < 0.0));
    for (t, rows) in [(&run.support, 10), (&run.query, 15)] {
        t.validate().unwrap();
        assert_eq!((t.len(), t.agents, t.obs_dim), (rows, 2, env.obs_dim()));
        assert!(t.actions.iter().all(|&a| (a as usize) < env.num_actions()));
    }
    // rows are consecutive steps: next_obs of a row is the obs of the next unless done,
    // and done falls on every 10th recorded step (support starts at step 20)
    let s = &run.support;
    for k in 0..s.len() {
        assert_eq!(s.done[k] == 1, (20 + k + 1) % 10 == 0, "row {k}");
        if k + 1 < s.len() && s.done[k] == 0 {
            assert_eq!(s.next_obs_of(k, 0), s.obs_of(k + 1, 0));
        }
    }
    // same seed, same data; the query window starts where the support ends
    let again = train_behaviour(&env, &task, &cfg, |_| {}).unwrap();
    assert_eq!(again.support, run.support);
    assert_eq!(again.query, run.query);
    let other = train_behaviour(
        &env,
        &task,
        &OnlineDqnConfig {
            seed: 8,
            ..cfg.clone()
        },
        |_| {},
    )
    .unwrap();
    assert_ne!(other.support.actions, run.support.actions);
}

#[test]
fn recording_only_the_windows_gives_the_same_rows_with_less_training() {
    // windows end at row 45 of 60: the last episode and a half are not needed
    let (env, cfg) = tiny();
    let task = TaskDistribution::new(&env).sample(3);
    let full = train_behaviour(&env, &task, &cfg, |_| {}).unwrap();
    let mut reports = Vec::new();
    let (support, query) = record_behaviour(&env, &task, &cfg, |r| reports.push(*r)).unwrap();
    assert_eq!(support, full.support);
    assert_eq!(query, full.query);
    // it stopped inside episode 4 (rows 40..50), at row 45: four episodes finished
    assert_eq!(reports.len(), 4);
    assert_eq!(reports.last().unwrap().steps, 40);
    // windows that reach the last row need the whole run
    let to_end = OnlineDqnConfig {
        query: 30..60,
        ..cfg.clone()
    };
    let full = train_behaviour(&env, &task, &to_end, |_| {}).unwrap();
    let mut n = 0;
    let (s, q) = record_behaviour(&env, &task, &to_end, |_| n += 1).unwrap();
    assert_eq!((s, q), (full.support, full.query));
    assert_eq!(
        n, 5,
        "the run stops at the last row, before reporting the last episode"
    );
}

#[test]
fn epsilon_schedule_and_validation() {
    let cfg = OnlineDqnConfig::default();
    assert_eq!(cfg.epsilon(0), 1.0);
    assert!((cfg.epsilon(5_000) - 0.505).abs() < 1e-12);
    assert!((cfg.epsilon(10_000) - 0.01).abs() < 1e-12);
    assert!((cfg.epsilon(50_000) - 0.01).abs() < 1e-12);
    // the paper's windows need 28,000 steps: 300 episodes × 100 is enough, 200 × 100 is not
    cfg.validate(100).unwrap();
    let short = OnlineDqnConfig {
        episodes: 200,
        ..cfg.clone()
    };
    let e = short.validate(100).unwrap_err().to_string();
    assert!(e.contains("support") && e.contains("20000"), "{e}");
    let e = OnlineDqnConfig {
        batch_size: 0,
        ..cfg.clone()
    }
    .validate(100)
    .unwrap_err()
    .to_string();
    assert!(e.contains("batch_size"), "{e}");
}
