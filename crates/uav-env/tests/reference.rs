//! The environment replays the authors' published environment exactly
//! (`shared/reference/authors_env_trajectories.json`, copied to `tests/data/`).

use serde::Deserialize;
use uav_env::{Env, EnvConfig, Task};

#[derive(Deserialize)]
struct Reference {
    episodes: Vec<Episode>,
}

#[derive(Deserialize)]
struct Episode {
    devices: Vec<[u32; 2]>,
    risk_origin: [u32; 2],
    lambda: f64,
    p_risk: f64,
    initial_uav_cells: Vec<[u32; 2]>,
    steps: Vec<RefStep>,
}

#[derive(Deserialize)]
struct RefStep {
    actions: Vec<u32>,
    state: Vec<f64>,
    reward: f64,
    done: bool,
}

#[test]
fn replays_the_authors_environment_exactly() {
    let text = include_str!("data/authors_env_trajectories.json");
    let reference: Reference = serde_json::from_str(text).unwrap();
    assert_eq!(reference.episodes.len(), 6);
    let mut penalties_seen = 0;
    for (e, ep) in reference.episodes.iter().enumerate() {
        let cfg = EnvConfig {
            p_risk: ep.p_risk,
            ..EnvConfig::paper()
        };
        let task = Task {
            devices: ep.devices.clone(),
            risk_origin: ep.risk_origin,
            lambda: ep.lambda,
            weights: None,
        };
        let mut env = Env::new(cfg, task).unwrap();
        env.reset_to(e as u64, &ep.initial_uav_cells).unwrap();
        assert_eq!(ep.steps.len(), 100);
        for (t, s) in ep.steps.iter().enumerate() {
            let step = env.step(&s.actions).unwrap();
            let state: Vec<f64> = env.state().iter().map(|&v| v as f64).collect();
            assert_eq!(state, s.state, "episode {e} step {t}: state");
            let rel = ((step.reward - s.reward) / s.reward.abs().max(1e-12)).abs();
            assert!(
                rel <= 1e-9,
                "episode {e} step {t}: reward {} vs {} (rel {rel:e})",
                step.reward,
                s.reward
            );
            assert_eq!(step.done, s.done, "episode {e} step {t}: done");
            penalties_seen += env.info().penalty.iter().filter(|&&p| p).count();
        }
    }
    // p_risk = 1 episodes must exercise the penalty, or this test would not check it.
    assert!(penalties_seen > 0);
}
