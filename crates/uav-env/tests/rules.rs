//! Each step rule of design §1 on hand-computed cases, determinism, snapshots and the
//! batched environment.

use uav_env::{BatchEnv, Env, EnvConfig, Error, Fading, Task, TaskDistribution, encode_action};

/// Paper config with p_risk = 0, one task with known cells: risk region x ∈ [6, 9], y ∈ [0, 4].
fn setup() -> (EnvConfig, Task) {
    let cfg = EnvConfig {
        p_risk: 0.0,
        ..EnvConfig::paper()
    };
    let devices = vec![
        [0, 0],
        [9, 9],
        [3, 4],
        [5, 5],
        [0, 9],
        [9, 0],
        [2, 2],
        [7, 7],
        [1, 8],
        [4, 4],
    ];
    (
        cfg,
        Task {
            devices,
            risk_origin: [6, 0],
            lambda: 200.0,
            weights: None,
        },
    )
}

const NONE: u32 = 10; // "schedule no device" with D = 10

#[test]
fn power_for_a_known_distance_and_lambda() {
    let (cfg, task) = setup();
    let mut env = Env::new(cfg, task).unwrap();
    env.reset_to(0, &[[3, 1], [0, 5]]).unwrap();
    // UAV 0 hovers at (3, 1) and serves device 2 at (3, 4): 3 cells = 300 m.
    // p = (300² + 100²)·(2^5 − 1)·1e-12/1e-3 = 100 000·3.1e-8 = 3.1e-3 W.
    let step = env
        .step(&[encode_action(2, 0), encode_action(NONE, 0)])
        .unwrap();
    let p = 3.1e-3;
    assert!((env.info().power_w[0] - p).abs() < 1e-15);
    assert_eq!(env.info().power_w[1], 0.0);
    assert_eq!(env.info().served, vec![Some(2), None]);
    // AoI: device 2 was served (1), the other nine aged to 2: mean 1.9. r = −λp − 1.9.
    let expect = -200.0 * p - 1.9;
    assert!(
        (step.reward - expect).abs() < 1e-12,
        "{} vs {expect}",
        step.reward
    );
    assert!(step.reward < 0.0);
}

#[test]
fn clamping_at_all_four_edges() {
    let (cfg, task) = setup();
    let mut env = Env::new(cfg, task).unwrap();
    // +x from x = 9 and −x from x = 1 (moves 2, clamps to 0).
    env.reset_to(0, &[[4, 9], [1, 9]]).unwrap();
    env.step(&[encode_action(NONE, 1), encode_action(NONE, 2)])
        .unwrap();
    assert_eq!(env.uav_cells(), &[[6, 9], [0, 9]]);
    env.step(&[encode_action(NONE, 1), encode_action(NONE, 2)])
        .unwrap();
    env.step(&[encode_action(NONE, 1), encode_action(NONE, 2)])
        .unwrap();
    assert_eq!(env.uav_cells(), &[[9, 9], [0, 9]]);
    // +y at y = 9 clamps; −y from y = 1 clamps to 0.
    env.reset_to(0, &[[0, 9], [2, 1]]).unwrap();
    env.step(&[encode_action(NONE, 3), encode_action(NONE, 4)])
        .unwrap();
    assert_eq!(env.uav_cells(), &[[0, 9], [2, 0]]);
}

#[test]
fn aoi_cap_and_served_device_shows_one() {
    let (mut cfg, task) = setup();
    cfg.aoi_max = 5;
    let mut env = Env::new(cfg, task).unwrap();
    env.reset_to(0, &[[0, 9], [0, 9]]).unwrap();
    for _ in 0..10 {
        env.step(&[encode_action(NONE, 0), encode_action(NONE, 0)])
            .unwrap();
    }
    assert!(env.aoi().iter().all(|&a| a == 5));
    let step = env
        .step(&[encode_action(4, 0), encode_action(NONE, 0)])
        .unwrap();
    assert_eq!(env.aoi()[4], 1);
    assert_eq!(env.observations()[2 + 4], 1.0);
    // Served device 4 is at the UAV's cell: p = h²·3.1e-8 = 3.1e-4 W.
    let expect = -200.0 * 3.1e-4 - (9.0 * 5.0 + 1.0) / 10.0;
    assert!((step.reward - expect).abs() < 1e-12);
}

#[test]
fn two_uavs_serving_the_same_device_both_pay() {
    let (cfg, task) = setup();
    let mut env = Env::new(cfg, task).unwrap();
    env.reset_to(0, &[[0, 0], [0, 2]]).unwrap();
    let step = env
        .step(&[encode_action(0, 0), encode_action(0, 0)])
        .unwrap();
    let p0 = 1e4 * 3.1e-8; // at the device
    let p1 = (4e4 + 1e4) * 3.1e-8; // 2 cells away
    assert_eq!(env.info().served, vec![Some(0), Some(0)]);
    assert_eq!(env.aoi()[0], 1);
    let expect = -200.0 * (p0 + p1) - 1.9;
    assert!((step.reward - expect).abs() < 1e-12);
}

#[test]
fn done_exactly_at_t_and_step_after_is_an_error() {
    let (mut cfg, task) = setup();
    cfg.episode_len = 7;
    let mut env = Env::new(cfg, task).unwrap();
    env.reset(3);
    for t in 1..=7 {
        let s = env.step(&[0, 0]).unwrap();
        assert_eq!(s.done, t == 7, "t = {t}");
    }
    assert!(matches!(
        env.step(&[0, 0]),
        Err(Error::EpisodeOver { t: 7 })
    ));
    env.reset(3);
    assert_eq!(env.t(), 0);
    assert!(env.aoi().iter().all(|&a| a == 1));
}

#[test]
fn uavs_start_outside_the_risk_region() {
    let cfg = EnvConfig::paper();
    let dist = TaskDistribution::new(&cfg);
    for seed in 0..2000u64 {
        let task = dist.sample(seed);
        let mut env = Env::new(cfg.clone(), task.clone()).unwrap();
        env.reset(seed);
        for c in env.uav_cells() {
            assert!(
                !task.in_risk(&cfg, c[0], c[1]),
                "seed {seed}: start {c:?} inside risk"
            );
        }
    }
    let (cfg, task) = setup();
    let mut env = Env::new(cfg, task).unwrap();
    assert!(
        env.reset_to(0, &[[6, 0], [0, 0]])
            .unwrap_err()
            .to_string()
            .contains("risk region")
    );
    assert!(env.reset_to(0, &[[10, 0], [0, 0]]).is_err());
    assert!(env.reset_to(0, &[[1, 0]]).is_err());
}

#[test]
fn penalty_frequency_matches_p_risk() {
    // A UAV hovering inside the region for 100 000 steps: the penalty rate must match
    // p_risk = 0.1 within 4 standard deviations (σ = sqrt(p(1−p)/n) ≈ 0.00095).
    let (mut cfg, task) = setup();
    cfg.p_risk = 0.1;
    cfg.episode_len = 1000;
    let mut env = Env::new(cfg, task).unwrap();
    let (mut fired, mut steps) = (0u64, 0u64);
    for ep in 0..100 {
        env.reset_to(ep, &[[5, 0], [0, 9]]).unwrap();
        // Move +x once into x = 7 (inside), then hover.
        env.step(&[encode_action(NONE, 1), encode_action(NONE, 0)])
            .unwrap();
        for _ in 1..1000 {
            let s = env
                .step(&[encode_action(NONE, 0), encode_action(NONE, 0)])
                .unwrap();
            let info = env.info();
            assert!(info.in_risk[0] && !info.in_risk[1]);
            assert!(!info.penalty[1]);
            fired += info.penalty[0] as u64;
            steps += 1;
            let expect_penalty = if info.penalty[0] { 300.0 } else { 0.0 };
            assert!((s.reward + expect_penalty + info.aoi_mean).abs() < 1e-9);
        }
    }
    let rate = fired as f64 / steps as f64;
    let sigma = (0.1f64 * 0.9 / steps as f64).sqrt();
    assert!(
        (rate - 0.1).abs() < 4.0 * sigma,
        "rate {rate}, sigma {sigma}"
    );
}

#[test]
fn weighted_aoi_reward() {
    let (cfg, mut task) = setup();
    let mut w = vec![0.0; 10];
    w[1] = 2.0;
    task.weights = Some(w);
    let mut env = Env::new(cfg, task).unwrap();
    env.reset_to(0, &[[0, 9], [0, 9]]).unwrap();
    let s = env
        .step(&[encode_action(NONE, 0), encode_action(NONE, 0)])
        .unwrap();
    assert_eq!(s.reward, -4.0); // 2.0 × A_1 = 2.0 × 2
}

/// Hash of every observation and reward of a fixed-seed run (FNV-1a over the bits).
fn trajectory_hash(seed: u64) -> u64 {
    let cfg = EnvConfig::paper();
    let task = TaskDistribution::new(&cfg).sample(11);
    let mut env = Env::new(cfg.clone(), task).unwrap();
    let mut policy = uav_env::RandomPolicy::new(&cfg, seed);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut mix = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    let mut actions = vec![0u32; 2];
    for ep in 0..5 {
        env.reset(seed + ep);
        loop {
            let obs = env.observations();
            uav_env::Policy::act(&mut policy, &obs, &mut actions);
            let s = env.step(&actions).unwrap();
            obs.iter().for_each(|o| mix(o.to_bits() as u64));
            mix(s.reward.to_bits());
            if s.done {
                break;
            }
        }
    }
    h
}

#[test]
fn golden_trajectory_and_run_twice_bit_equality() {
    let h = trajectory_hash(2024);
    assert_eq!(h, trajectory_hash(2024));
    assert_ne!(h, trajectory_hash(2025));
    // Pinned: a change of dynamics, PRNG or seeding changes this value.
    assert_eq!(h, GOLDEN, "golden trajectory hash changed: {h:#018x}");
}

const GOLDEN: u64 = 0xa309_1657_9eff_690d;

#[test]
fn snapshot_restore_step_equals_never_saved() {
    let cfg = EnvConfig {
        p_risk: 0.5,
        fading: Fading::Rayleigh,
        ..EnvConfig::paper()
    };
    let task = TaskDistribution::new(&cfg).sample(5);
    let mut a = Env::new(cfg.clone(), task.clone()).unwrap();
    a.reset(99);
    let mut policy = uav_env::RandomPolicy::new(&cfg, 1);
    let mut actions = vec![0u32; 2];
    let script: Vec<Vec<u32>> = (0..100)
        .map(|_| {
            uav_env::Policy::act(&mut policy, &[], &mut actions);
            actions.clone()
        })
        .collect();
    for acts in &script[..40] {
        a.step(acts).unwrap();
    }
    let snap = a.snapshot();
    let json = serde_json::to_string(&snap).unwrap();
    let rest_a: Vec<_> = script[40..]
        .iter()
        .map(|acts| (a.step(acts).unwrap(), a.info().clone(), a.state()))
        .collect();
    let mut b = Env::new(cfg, task).unwrap();
    b.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    let rest_b: Vec<_> = script[40..]
        .iter()
        .map(|acts| (b.step(acts).unwrap(), b.info().clone(), b.state()))
        .collect();
    assert_eq!(rest_a, rest_b);
}

#[test]
fn bad_actions_are_errors_naming_the_range() {
    let (cfg, task) = setup();
    let mut env = Env::new(cfg.clone(), task.clone()).unwrap();
    let e = env.step(&[55, 0]).unwrap_err().to_string();
    assert!(e.contains("0..55") && e.contains("uav 0"), "{e}");
    let e = env.step(&[0]).unwrap_err().to_string();
    assert!(e.contains("expected one per UAV (2)"), "{e}");
    assert_eq!(env.t(), 0);
    let mut b = BatchEnv::replicate(&cfg, &task, 3, 0).unwrap();
    let before = b.obs().to_vec();
    let e = b.step(&[0, 0, 0, 0, 0, 99]).unwrap_err().to_string();
    assert!(e.contains("env 2"), "{e}");
    assert_eq!(b.obs(), &before[..]);
    assert!(b.step(&[0; 5]).is_err());
}

#[test]
fn rayleigh_fading_loses_packets_above_p_max() {
    let (mut cfg, task) = setup();
    cfg.fading = Fading::Rayleigh;
    cfg.p_max_w = 3.1e-3; // the no-fading power at 300 m
    let mut env = Env::new(cfg, task).unwrap();
    let (mut lost, mut ok) = (0, 0);
    for ep in 0..200 {
        env.reset_to(ep, &[[3, 1], [0, 9]]).unwrap();
        env.step(&[encode_action(2, 0), encode_action(NONE, 0)])
            .unwrap();
        let info = env.info();
        if info.lost[0] {
            lost += 1;
            assert_eq!(info.power_w[0], 0.0);
            assert_eq!(info.served[0], None);
            assert_eq!(env.aoi()[2], 2);
        } else {
            ok += 1;
            assert!(info.power_w[0] <= 3.1e-3 && info.power_w[0] > 0.0);
            assert_eq!(env.aoi()[2], 1);
        }
    }
    // P(lost) = P(|g|² < 1) = 1 − e⁻¹ ≈ 0.63.
    assert!(lost > 90 && ok > 40, "lost {lost}, ok {ok}");
}

#[test]
fn batch_matches_single_envs_and_auto_resets() {
    let cfg = EnvConfig {
        episode_len: 10,
        ..EnvConfig::paper()
    };
    let mut tasks = TaskDistribution::new(&cfg).sample_n(4, 8);
    // Mixed weighted and unweighted tasks in one batch.
    tasks[1].weights = Some((0..10).map(|d| d as f64 / 45.0).collect());
    let mut batch = BatchEnv::new(&cfg, &tasks, 77).unwrap();
    let mut singles: Vec<Env> = tasks
        .iter()
        .map(|t| Env::new(cfg.clone(), t.clone()).unwrap())
        .collect();
    for (k, env) in singles.iter_mut().enumerate() {
        env.reset(uav_env::EnvRng::stream(77, k as u64).next_u64());
    }
    let mut policy = uav_env::RandomPolicy::new(&cfg, 3);
    let mut actions = vec![0u32; 8];
    for t in 0..25 {
        uav_env::Policy::act(&mut policy, batch.obs(), &mut actions);
        batch.step(&actions).unwrap();
        for (k, env) in singles.iter_mut().enumerate() {
            let s = env.step(&actions[2 * k..2 * k + 2]).unwrap();
            assert_eq!(batch.rewards()[k], s.reward);
            assert_eq!(batch.dones()[k], s.done as u8);
            let obs = env.observations();
            let mut states = vec![0f32; 4 * 14];
            batch.states_into(&mut states);
            if !s.done {
                assert_eq!(
                    &states[k * 14..(k + 1) * 14],
                    &env.state()[..],
                    "t {t} env {k}: state"
                );
            }
            if s.done {
                assert_eq!(&batch.final_obs()[k * 24..(k + 1) * 24], &obs[..]);
                env.reset_continue();
            } else {
                assert_eq!(
                    &batch.obs()[k * 24..(k + 1) * 24],
                    &obs[..],
                    "t {t} env {k}"
                );
            }
        }
    }
}
