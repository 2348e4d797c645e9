//! Workspace-level end-to-end determinism: dataset collection → MCAP write/read → offline
//! CTDE-CQR training → batched greedy evaluation, run twice from the same seeds, must give
//! the same bytes, the same weights and the same metrics bit for bit.

use cqr_learn::{Algorithm, Learner, LearnerConfig, Policy as LearnedPolicy, Risk};
use uav_env::{Behaviour, Dataset, EnvConfig, EvalMetrics, SplitSizes, TaskDistribution, evaluate};

/// Adapts the learned (burn) policy to the environment's batched `Policy` trait.
struct Greedy(LearnedPolicy);

impl uav_env::Policy for Greedy {
    fn act(&mut self, obs: &[f32], actions: &mut [u32]) {
        let n = actions.len() / self.0.agents();
        actions.copy_from_slice(
            &self
                .0
                .act(obs, n)
                .expect("observation batch has the policy's shape"),
        );
    }
}

fn run(dir: &std::path::Path) -> (Vec<u8>, Vec<(Vec<f32>, Vec<f32>)>, EvalMetrics) {
    let cfg = EnvConfig {
        episode_len: 20,
        ..EnvConfig::paper()
    };
    let task = TaskDistribution::new(&cfg).sample(3);
    let sizes = SplitSizes {
        support: 200,
        query: 200,
    };
    let ds = Dataset::collect(
        "task-0",
        &cfg,
        &task,
        &Behaviour::EpsDet { epsilon: 0.3 },
        11,
        sizes,
    )
    .unwrap();
    let path = dir.join("task-0.mcap");
    ds.write(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let back = Dataset::read(&path).unwrap();
    assert_eq!(back, ds);

    let mut lc = LearnerConfig::paper(Algorithm::CtdeCqr, 2, cfg.obs_dim(), cfg.num_actions());
    lc.net.hidden = vec![32, 32];
    lc.seed = 5;
    let mut learner = Learner::new(lc).unwrap();
    learner.fit(&back.support, 2).unwrap();
    let weights = learner
        .online()
        .nets
        .iter()
        .flat_map(|n| n.parameters())
        .collect();
    let mut policy =
        Greedy(LearnedPolicy::new(learner.online(), Risk::Cvar { beta: 0.5 }).unwrap());
    let metrics = evaluate(&cfg, &task, &mut policy, 8, 21, 0.15).unwrap();
    (bytes, weights, metrics)
}

#[test]
fn collect_train_evaluate_is_bit_deterministic() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (bytes_a, w_a, m_a) = run(a.path());
    let (bytes_b, w_b, m_b) = run(b.path());
    assert_eq!(bytes_a, bytes_b, "dataset bytes differ");
    assert!(w_a == w_b, "trained weights differ");
    assert_eq!(
        m_a.returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
        m_b.returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(m_a, m_b);
    assert_eq!(m_a.episodes, 8);
    assert!(m_a.returns.iter().all(|r| r.is_finite() && *r < 0.0));
}
