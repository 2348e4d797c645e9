//! Trainer, optimiser, policy and checkpoint behaviour.

use burn::optim::GradientsParams;
use burn::prelude::*;
use cqr_learn::maml::ParamVec;
use cqr_learn::reference::{autodiff_step, gradients_at};
use cqr_learn::{
    AdamScope, AgentNets, Algorithm, Batch, Checkpoint, Error, Learner, LearnerConfig,
    LossConvention, Policy, QNetConfig, Risk, TdLoss, axpy, clip_global_norm, load_nets,
    polyak_update, save_nets, train_device,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::Transitions;

/// Two states, three actions, one or more identical agents; shared reward = sum of the
/// agents' rewards. s0: a0 → r 1, go to s1; a1 → r −1, stay. s1: a0 → r 0, end; a1 → r 2,
/// end. a2 is never in the data. With γ = 0.9: Q(s1) = (0, 2, ·), Q(s0) = (2.8, 1.52, ·), so
/// the optimal actions are a0 in s0 and a1 in s1.
fn chain(rows: usize, agents: usize, seed: u64) -> Transitions {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut t = Transitions::with_capacity(agents, 2, rows);
    let one_hot = |s: usize| if s == 0 { [1.0f32, 0.0] } else { [0.0, 1.0] };
    for _ in 0..rows {
        let s = rng.random_range(0..2usize);
        let mut r = 0.0;
        let mut done = 0;
        let mut next = s;
        for _ in 0..agents {
            let a = rng.random_range(0..2u32);
            let (ri, ni, di) = match (s, a) {
                (0, 0) => (1.0, 1, 0),
                (0, _) => (-1.0, 0, 0),
                (_, 0) => (0.0, 1, 1),
                _ => (2.0, 1, 1),
            };
            // all agents see the same state; the transition follows agent 0
            if t.actions.len() % agents == 0 {
                next = ni;
                done = di;
            }
            r += ri;
            t.actions.push(a);
            t.obs.extend_from_slice(&one_hot(s));
        }
        for _ in 0..agents {
            t.next_obs.extend_from_slice(&one_hot(next));
            t.power_w.push(0.0);
            t.in_risk.push(0);
            t.penalty.push(0);
            t.served.push(-1);
        }
        t.reward.push(r);
        t.done.push(done);
    }
    t.validate().unwrap();
    t
}

fn small_config(
    alg: Algorithm,
    agents: usize,
    obs_dim: usize,
    num_actions: usize,
) -> LearnerConfig {
    let mut cfg = LearnerConfig::paper(alg, agents, obs_dim, num_actions);
    cfg.net.hidden = vec![32, 32];
    cfg
}

fn learn_chain(alg: Algorithm, agents: usize) {
    // Same-state agents with the chain's transitions taken from agent 0 only make sense for
    // one agent unless the agents act alike, so multi-agent data uses agent 0's action for
    // all (the VDN sum then sees a consistent reward).
    let mut data = chain(256, 1, 3);
    if agents > 1 {
        let mut multi = Transitions::with_capacity(agents, 2, data.len());
        for r in 0..data.len() {
            for _ in 0..agents {
                multi.obs.extend_from_slice(data.obs_of(r, 0));
                multi.next_obs.extend_from_slice(data.next_obs_of(r, 0));
                multi.actions.push(data.actions[r]);
                multi.power_w.push(0.0);
                multi.in_risk.push(0);
                multi.penalty.push(0);
                multi.served.push(-1);
            }
            multi.reward.push(data.reward[r] * agents as f32);
            multi.done.push(data.done[r]);
        }
        data = multi;
    }
    let mut cfg = small_config(alg, agents, 2, 3);
    cfg.loss.gamma = 0.9;
    cfg.optim.lr = 3e-3;
    cfg.target_tau = 0.05;
    cfg.batch_size = 32;
    cfg.seed = 11;
    let mut learner = Learner::new(cfg).unwrap();
    let stats = learner.fit(&data, 40).unwrap();
    assert!(
        stats.last().unwrap().loss.total < stats[0].loss.total,
        "{alg}: loss did not fall: {stats:?}"
    );
    let policy = Policy::new(learner.online(), Risk::Mean).unwrap();
    let obs: Vec<f32> = [[1.0f32, 0.0], [0.0, 1.0]]
        .iter()
        .flat_map(|o| std::iter::repeat_n(o.to_vec(), agents).flatten())
        .collect();
    let acts = policy.act(&obs, 2).unwrap();
    for i in 0..agents {
        assert_eq!(
            acts[i], 0,
            "{alg}: agent {i} in s0 should take a0 (to s1), took {}",
            acts[i]
        );
        assert_eq!(
            acts[agents + i],
            1,
            "{alg}: agent {i} in s1 should take a1 (r 2), took {}",
            acts[agents + i]
        );
    }
    // the out-of-data action a2 is held below the data actions by the conservative term
    let q = policy
        .action_values(
            0,
            Tensor::<2>::from_data(
                TensorData::new(vec![1.0f32, 0.0, 0.0, 1.0], [2, 2]),
                &Device::flex(),
            ),
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(
        q[2] < q[0] && q[5] < q[4],
        "{alg}: OOD action not conservative: {q:?}"
    );
}

#[test]
fn cql_learns_the_two_state_chain() {
    learn_chain(Algorithm::ICql, 1);
}

#[test]
fn cqr_learns_the_two_state_chain() {
    learn_chain(Algorithm::ICqr, 1);
}

#[test]
fn ctde_cqr_learns_the_two_state_chain_with_two_agents() {
    learn_chain(Algorithm::CtdeCqr, 2);
}

/// Random transitions in the real environment's shape (2 UAVs, obs 12, 55 actions).
fn env_like(rows: usize, seed: u64) -> Transitions {
    let cfg = uav_env::EnvConfig::paper();
    let task = uav_env::TaskDistribution::new(&cfg).sample(seed);
    let mut env = uav_env::Env::new(cfg.clone(), task).unwrap();
    env.reset(seed);
    let (agents, od) = (cfg.uavs as usize, cfg.obs_dim());
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut t = Transitions::with_capacity(agents, od, rows);
    let mut obs = vec![0f32; agents * od];
    for _ in 0..rows {
        env.observe_all(&mut obs);
        let acts: Vec<u32> = (0..agents)
            .map(|_| rng.random_range(0..cfg.num_actions() as u32))
            .collect();
        let step = env.step(&acts).unwrap();
        t.obs.extend_from_slice(&obs);
        t.actions.extend_from_slice(&acts);
        t.reward.push(step.reward as f32);
        env.observe_all(&mut obs);
        t.next_obs.extend_from_slice(&obs);
        t.done.push(u8::from(step.done));
        for _ in 0..agents {
            t.power_w.push(0.0);
            t.in_risk.push(0);
            t.penalty.push(0);
            t.served.push(-1);
        }
        if step.done {
            env.reset_continue();
        }
    }
    t
}

#[test]
fn every_algorithm_trains_on_a_dataset() {
    let data = env_like(192, 5);
    // rewards are in the hundreds; scale them so a few steps at lr 1e-3 visibly fit
    let mut data_scaled = data.clone();
    data_scaled.reward.iter_mut().for_each(|r| *r /= 100.0);
    let all = Batch::all(&data_scaled, &train_device());
    for alg in Algorithm::ALL {
        let mut cfg = small_config(alg, 2, 12, 55);
        cfg.optim.lr = 1e-3;
        let mut learner = Learner::new(cfg).unwrap();
        let before = learner.evaluate(&all);
        let stats = learner.fit(&data_scaled, 3).unwrap();
        let after = learner.evaluate(&all);
        assert_eq!(stats[0].steps, 3, "{alg}");
        assert!(
            after.total.is_finite() && after.total < before.total,
            "{alg}: {before:?} → {after:?}"
        );
        if alg.loss_kind() == cqr_learn::LossKind::Dqn {
            assert_eq!(after.conservative, 0.0);
        } else {
            assert!(after.conservative > 0.0, "{alg}");
        }
    }
}

#[test]
fn same_seed_gives_same_weights_and_different_seed_does_not() {
    let data = env_like(150, 1);
    let run = |seed| {
        let mut cfg = small_config(Algorithm::CtdeCqr, 2, 12, 55);
        cfg.seed = seed;
        let mut l = Learner::new(cfg).unwrap();
        l.fit(&data, 2).unwrap();
        (
            l.online()
                .nets
                .iter()
                .map(|n| n.parameters())
                .collect::<Vec<_>>(),
            l.target().nets[1].parameters(),
        )
    };
    let bits = |p: &[(Vec<f32>, Vec<f32>)]| -> Vec<u32> {
        p.iter()
            .flat_map(|(w, b)| w.iter().chain(b))
            .map(|x| x.to_bits())
            .collect()
    };
    let (a, at) = run(4);
    let (b, bt) = run(4);
    let (c, _) = run(5);
    for i in 0..2 {
        assert_eq!(
            bits(&a[i]),
            bits(&b[i]),
            "agent {i} differs for the same seed"
        );
    }
    assert_eq!(bits(&at), bits(&bt));
    assert_ne!(bits(&a[0]), bits(&c[0]));
}

#[test]
fn global_clipping_matches_clip_grad_norm() {
    let device = train_device();
    let cfg = QNetConfig {
        obs_dim: 3,
        num_actions: 4,
        quantiles: 2,
        hidden: vec![5],
    };
    let nets = AgentNets::init(&cfg, 2, 0, &device).unwrap();
    let x = Tensor::<2>::from_data(
        TensorData::new(vec![1.0f32, -2.0, 3.0, 0.5, 0.1, -4.0], [2, 3]),
        &device,
    );
    let loss = nets.nets[0]
        .forward(x.clone())
        .powi_scalar(2)
        .sum()
        .add(nets.nets[1].forward(x).sum().mul_scalar(30.0));
    let grads = GradientsParams::from_grads(loss.backward(), &nets);
    let flat = |g: &GradientsParams, nets: &[cqr_learn::QNet]| -> Vec<f32> {
        let mut out = Vec::new();
        for n in nets {
            for l in &n.layers {
                out.extend(
                    g.get::<2>(l.weight.id)
                        .unwrap()
                        .into_data()
                        .try_to_vec::<f32>()
                        .unwrap(),
                );
                out.extend(
                    g.get::<1>(l.bias.as_ref().unwrap().id)
                        .unwrap()
                        .into_data()
                        .try_to_vec::<f32>()
                        .unwrap(),
                );
            }
        }
        out
    };
    let raw = flat(&grads, &nets.nets);
    let norm = raw.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
    assert!(norm > 1.0);
    let mut g = grads;
    let reported = clip_global_norm(&nets.nets, &mut g, 1.0);
    assert!((reported as f64 - norm).abs() < 1e-4 * norm);
    let clipped = flat(&g, &nets.nets);
    let coef = 1.0 / (norm + 1e-6);
    for (c, r) in clipped.iter().zip(&raw) {
        assert!(((*c as f64) - (*r as f64) * coef).abs() < 1e-6 * (1.0 + r.abs() as f64));
    }
    let new_norm = clipped
        .iter()
        .map(|&v| (v as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!((new_norm - 1.0).abs() < 1e-4, "{new_norm}");
    // below the threshold nothing changes
    let reported2 = clip_global_norm(&nets.nets, &mut g, 10.0);
    assert!((reported2 - 1.0).abs() < 1e-4);
    assert_eq!(flat(&g, &nets.nets), clipped);
}

#[test]
fn polyak_update_is_the_convex_combination() {
    let device = train_device();
    let cfg = QNetConfig {
        obs_dim: 2,
        num_actions: 3,
        quantiles: 1,
        hidden: vec![4],
    };
    let online = AgentNets::init(&cfg, 2, 1, &device).unwrap();
    let target = AgentNets::init(&cfg, 2, 2, &Device::flex()).unwrap();
    let (o, t) = (online.nets[1].parameters(), target.nets[1].parameters());
    let updated = polyak_update(target, &online, 0.25).unwrap();
    let u = updated.nets[1].parameters();
    for l in 0..2 {
        for k in 0..o[l].0.len() {
            let want = 0.75 * t[l].0[k] + 0.25 * o[l].0[k];
            assert!((u[l].0[k] - want).abs() < 1e-6);
        }
    }
    let other = AgentNets::init(
        &QNetConfig {
            hidden: vec![5],
            ..cfg
        },
        2,
        1,
        &device,
    )
    .unwrap();
    assert!(polyak_update(other, &online, 0.1).is_err());
}

/// A network whose output ignores the input (x = 1 → hidden 1) and returns `z` (flat j·A + a).
fn constant_net(z: &[f32], n: usize, a: usize) -> AgentNets {
    let cfg = QNetConfig {
        obs_dim: 1,
        num_actions: a,
        quantiles: n,
        hidden: vec![1],
    };
    let params = vec![(vec![1.0], vec![0.0]), (vec![0.0; n * a], z.to_vec())];
    AgentNets {
        nets: vec![cfg.from_parameters(0, &params, &Device::flex()).unwrap()],
    }
}

#[test]
fn cvar_policy_avoids_the_risky_action_the_mean_policy_takes() {
    // action 0: quantiles {−10, 5, 5, 5} (mean 1.25, CVaR_.25 −10), listed unsorted;
    // action 1: quantiles {0.5, 0.5, 1, 1} (mean 0.75, CVaR_.25 0.5).
    let (n, a) = (4, 2);
    let q0 = [5.0, 5.0, -10.0, 5.0];
    let q1 = [1.0, 0.5, 1.0, 0.5];
    let z: Vec<f32> = (0..n).flat_map(|j| [q0[j], q1[j]]).collect();
    let nets = constant_net(&z, n, a);
    let mean = Policy::new(&nets, Risk::Mean).unwrap();
    let cvar = Policy::new(&nets, Risk::Cvar { beta: 0.25 }).unwrap();
    assert_eq!(mean.act(&[1.0], 1).unwrap(), vec![0]);
    assert_eq!(cvar.act(&[1.0], 1).unwrap(), vec![1]);
    // CVaR_β at β = 1 is the mean; at β = 0.5 action 0 is (−10 + 5)/2
    let v = |p: &Policy| {
        p.action_values(0, Tensor::<2>::ones([1, 1], &Device::flex()))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(
        v(&Policy::new(&nets, Risk::Cvar { beta: 1.0 }).unwrap()),
        v(&mean)
    );
    let half = v(&Policy::new(&nets, Risk::Cvar { beta: 0.5 }).unwrap());
    assert!(
        (half[0] + 2.5).abs() < 1e-6 && (half[1] - 0.5).abs() < 1e-6,
        "{half:?}"
    );
    // ties go to the lowest action index (actions 1 and 3 share the best value)
    let tied = constant_net(&[0.0, 2.0, 1.0, 2.0], 1, 4);
    assert_eq!(
        Policy::new(&tied, Risk::Mean)
            .unwrap()
            .act(&[1.0, 1.0], 2)
            .unwrap(),
        vec![1, 1]
    );
    assert!("cvar:0".parse::<Risk>().is_err() && "cvar:1.5".parse::<Risk>().is_err());
    assert_eq!(
        "cvar:0.15".parse::<Risk>().unwrap(),
        Risk::Cvar { beta: 0.15 }
    );
}

#[test]
fn batched_actions_equal_one_at_a_time_and_bad_shapes_are_errors() {
    let cfg = QNetConfig::paper(12, 55, 8);
    let nets = AgentNets::init(&cfg, 2, 9, &Device::flex()).unwrap();
    let data = env_like(40, 2);
    for risk in [Risk::Mean, Risk::Cvar { beta: 0.3 }] {
        let p = Policy::new(&nets, risk).unwrap();
        let all = p.act(&data.obs, 40).unwrap();
        for r in 0..40 {
            let one = p.act(&data.obs[r * 24..(r + 1) * 24], 1).unwrap();
            assert_eq!(&all[r * 2..r * 2 + 2], &one[..], "row {r}");
        }
        let e = p.act(&data.obs[..23], 1).unwrap_err();
        assert!(matches!(e, Error::Shape { .. }), "{e}");
    }
}

#[test]
fn checkpoint_round_trip_is_bit_identical_and_bad_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nets.ckpt");
    let mut cfg = small_config(Algorithm::MCtdeCqr, 2, 12, 55);
    cfg.seed = 3;
    let mut learner = Learner::new(cfg.clone()).unwrap();
    learner.fit(&env_like(64, 3), 1).unwrap();
    let extra = serde_json::to_value(&cfg).unwrap();
    save_nets(
        &path,
        learner.online(),
        Some(learner.target()),
        Some(Algorithm::MCtdeCqr),
        extra.clone(),
    )
    .unwrap();
    let ck = Checkpoint::load(&path).unwrap();
    assert_eq!(ck.header.algorithm, Some(Algorithm::MCtdeCqr));
    assert_eq!(ck.header.extra, extra);
    let back = ck.online_nets(&Device::flex()).unwrap();
    let bits = |n: &cqr_learn::QNet| -> Vec<u32> {
        n.parameters()
            .iter()
            .flat_map(|(w, b)| w.iter().chain(b).map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    for i in 0..2 {
        assert_eq!(bits(&back.nets[i]), bits(&learner.online().nets[i]));
        assert_eq!(
            bits(&ck.target_nets(&Device::flex()).unwrap().unwrap().nets[i]),
            bits(&learner.target().nets[i])
        );
    }
    // same outputs after the round trip
    let obs = Tensor::<2>::from_data(TensorData::new(vec![0.5f32; 24], [2, 12]), &Device::flex());
    let a = learner.online().valid().nets[0]
        .forward(obs.clone())
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let b = back.nets[0]
        .forward(obs)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert_eq!(a, b);
    // resaving gives the same bytes
    let path2 = dir.path().join("again.ckpt");
    ck.save(&path2).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&path2).unwrap()
    );
    // no temporary file left behind
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);

    // another shape: the error names the field
    let mut other = cfg.net.clone();
    other.hidden = vec![64, 64];
    let e = load_nets(&path, &other, 2, &Device::flex()).unwrap_err();
    assert!(
        matches!(
            e,
            Error::CheckpointMismatch {
                field: "hidden",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("[32, 32]") && e.to_string().contains("[64, 64]"),
        "{e}"
    );
    let e = load_nets(&path, &cfg.net, 3, &Device::flex()).unwrap_err();
    assert!(e.to_string().contains("agents"), "{e}");
    let mut q = cfg.net.clone();
    q.quantiles = 1;
    assert!(matches!(
        load_nets(&path, &q, 2, &Device::flex()).unwrap_err(),
        Error::CheckpointMismatch {
            field: "quantiles",
            ..
        }
    ));

    // a foreign file
    let foreign = dir.path().join("foreign.bin");
    std::fs::write(&foreign, b"{\"not\": \"a checkpoint\"}").unwrap();
    let e = Checkpoint::load(&foreign).unwrap_err().to_string();
    assert!(e.contains("not an M-CQR checkpoint"), "{e}");
    // truncated
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.ckpt");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let e = Checkpoint::load(&cut).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    std::fs::write(&cut, &bytes[..30]).unwrap();
    assert!(Checkpoint::load(&cut).is_err());
    // corrupt payload
    let mut bad = bytes.clone();
    let last = bad.len() - 1;
    bad[last] ^= 0x40;
    std::fs::write(&cut, &bad).unwrap();
    let e = Checkpoint::load(&cut).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // a diverged network: a NaN or an infinite weight, with a valid checksum
    for x in [f32::NAN, f32::INFINITY] {
        let mut diverged = Checkpoint::load(&path).unwrap();
        diverged.target.as_mut().unwrap()[1][2].1[0] = x;
        diverged.save(&cut).unwrap();
        let e = Checkpoint::load(&cut).unwrap_err().to_string();
        assert!(
            e.contains("target network of agent 1")
                && e.contains("non-finite")
                && e.contains("layer 2"),
            "{e}"
        );
    }
    // missing file
    assert!(matches!(
        Checkpoint::load(dir.path().join("nope")).unwrap_err(),
        Error::Io { .. }
    ));
}

#[test]
fn learner_rejects_inconsistent_configs() {
    let mut cfg = small_config(Algorithm::ICql, 2, 12, 55);
    cfg.net.quantiles = 8;
    let e = Learner::new(cfg).unwrap_err().to_string();
    assert!(e.contains("quantiles"), "{e}");
    let mut cfg = small_config(Algorithm::ICqr, 2, 12, 55);
    cfg.loss.mixer = cqr_learn::Mixer::Vdn;
    assert!(
        Learner::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("loss.mixer")
    );
    let mut cfg = small_config(Algorithm::CtdeCql, 2, 12, 55);
    cfg.batch_size = 0;
    assert!(
        Learner::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("batch_size")
    );
    let mut cfg = small_config(Algorithm::CtdeCql, 2, 12, 55);
    cfg.target_tau = 0.0;
    assert!(
        Learner::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("target_tau")
    );
    // a dataset of the wrong shape
    let cfg = small_config(Algorithm::CtdeCql, 2, 12, 55);
    let mut l = Learner::new(cfg).unwrap();
    let mut data = env_like(10, 1);
    data.actions[3] = 55;
    let e = l.train_epoch(&data).unwrap_err().to_string();
    assert!(e.contains("action 55") && e.contains("0..55"), "{e}");
    let e = l.train_epoch(&chain(10, 2, 1)).unwrap_err().to_string();
    assert!(e.contains("obs_dim"), "{e}");
}

#[test]
fn gradients_at_other_parameters_line_up_with_theta() {
    // MAML's pattern: θ′ = θ − η g built by `axpy` keeps θ's ids, so the gradient at θ′ is
    // keyed like θ's, and feeds the one optimiser step.
    let cfg = small_config(Algorithm::CtdeCql, 2, 12, 55);
    let mut learner = Learner::new(cfg).unwrap();
    let batch = Batch::all(&env_like(32, 8), learner.device());
    let theta = learner.online().clone();
    let (g, v0) = gradients_at(learner.loss(), &theta, learner.target(), &batch);
    let theta_prime = axpy(&theta, -1e-2, &g);
    let (g2, v1) = gradients_at(learner.loss(), &theta_prime, learner.target(), &batch);
    assert!(
        v1.total < v0.total,
        "an SGD step along −g lowers the loss: {v0:?} → {v1:?}"
    );
    for (a, b) in theta.nets.iter().zip(&theta_prime.nets) {
        for (la, lb) in a.layers.iter().zip(&b.layers) {
            assert_eq!(la.weight.id, lb.weight.id);
            assert!(g2.get::<2>(la.weight.id).is_some());
        }
    }
    // θ′ = θ − η g exactly
    let (p, pp) = (theta.nets[1].parameters(), theta_prime.nets[1].parameters());
    let gw = g
        .get::<2>(theta.nets[1].layers[0].weight.id)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    for k in 0..gw.len() {
        assert!((pp[0].0[k] - (p[0].0[k] - 1e-2 * gw[k])).abs() < 1e-6);
    }
    // a central difference along g agrees with the directional derivative ‖g‖²
    let eps = 1e-3;
    let lp = cqr_learn::reference::loss_at(
        learner.loss(),
        &axpy(&theta, eps, &g),
        learner.target(),
        &batch,
    )
    .values()
    .total as f64;
    let lm = cqr_learn::reference::loss_at(
        learner.loss(),
        &axpy(&theta, -eps, &g),
        learner.target(),
        &batch,
    )
    .values()
    .total as f64;
    let mut g_sq = 0.0f64;
    for n in &theta.nets {
        for l in &n.layers {
            g_sq += g
                .get::<2>(l.weight.id)
                .unwrap()
                .square()
                .sum()
                .into_scalar::<f32>() as f64;
            g_sq += g
                .get::<1>(l.bias.as_ref().unwrap().id)
                .unwrap()
                .square()
                .sum()
                .into_scalar::<f32>() as f64;
        }
    }
    let fd = (lp - lm) / (2.0 * eps);
    assert!((fd - g_sq).abs() < 0.05 * g_sq, "fd {fd} vs ‖g‖² {g_sq}");
    let before = learner.online().nets[0].parameters();
    learner.apply_gradients(g2);
    assert_ne!(before, learner.online().nets[0].parameters());
}

#[test]
fn adam_is_torch_adam_and_its_state_round_trips() {
    use cqr_learn::{Mixer, OptimConfig, Optimiser};
    let device = train_device();
    let cfg = QNetConfig {
        obs_dim: 3,
        num_actions: 2,
        quantiles: 1,
        hidden: vec![4],
    };
    let grads_of = |nets: &AgentNets| {
        let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, -2.0, 0.5], [1, 3]), &device);
        GradientsParams::from_grads(
            nets.nets[0].forward(x).powi_scalar(2).sum().backward(),
            nets,
        )
    };
    let oc = OptimConfig {
        lr: 0.01,
        grad_clip: None,
        ..OptimConfig::default()
    };
    let mut opt = Optimiser::new(oc.clone(), Mixer::Independent).unwrap();
    let mut nets = AgentNets::init(&cfg, 1, 0, &device).unwrap();
    // reference: torch.optim.Adam on the first-layer weight
    let mut p: Vec<f64> = nets.nets[0].parameters()[0]
        .0
        .iter()
        .map(|&x| x as f64)
        .collect();
    let (mut m, mut v) = (vec![0.0f64; p.len()], vec![0.0f64; p.len()]);
    for t in 1..=3 {
        let g = grads_of(&nets);
        let gw: Vec<f32> = g
            .get::<2>(nets.nets[0].layers[0].weight.id)
            .unwrap()
            .into_data()
            .try_to_vec()
            .unwrap();
        for k in 0..p.len() {
            let gk = gw[k] as f64;
            m[k] = 0.9 * m[k] + 0.1 * gk;
            v[k] = 0.999 * v[k] + 0.001 * gk * gk;
            let denom = v[k].sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
            p[k] -= 0.01 / (1.0 - 0.9f64.powi(t)) * m[k] / denom;
        }
        nets = opt.step(nets, g).0;
        let got = &nets.nets[0].parameters()[0].0;
        for k in 0..p.len() {
            assert!(
                (got[k] as f64 - p[k]).abs() < 1e-6,
                "step {t} elem {k}: {} vs {}",
                got[k],
                p[k]
            );
        }
    }
    // resuming from saved state equals never having stopped
    let bytes = opt.state_bytes().unwrap();
    let mut resumed = Optimiser::new(oc.clone(), Mixer::Independent).unwrap();
    resumed.load_state_bytes(&bytes).unwrap();
    let a = opt.step(nets.clone(), grads_of(&nets)).0;
    let b = resumed.step(nets.clone(), grads_of(&nets)).0;
    assert_eq!(a.nets[0].parameters(), b.nets[0].parameters());
    let fresh = Optimiser::new(oc.clone(), Mixer::Independent)
        .unwrap()
        .step(nets.clone(), grads_of(&nets))
        .0;
    assert_ne!(a.nets[0].parameters(), fresh.nets[0].parameters());
    assert!(resumed.load_state_bytes(&bytes[..bytes.len() - 3]).is_err());
    assert!(resumed.load_state_bytes(b"something else").is_err());
}

/// `train_step` (the MLPs' forward and backward written out on the host) takes the same
/// steps as `reference::autodiff_step` (burn autodiff end to end), for all ten algorithms: same losses
/// and gradient norms up to float rounding, and weights that stay together over the steps.
#[test]
fn host_train_step_matches_the_autodiff_step() {
    let mut data = env_like(96, 21);
    data.reward.iter_mut().for_each(|r| *r /= 100.0);
    // Every loss convention (quantile losses) and TD kernel (DQN / CQL) as well.
    let variants = Algorithm::ALL.into_iter().flat_map(|alg| {
        let quantile = alg.loss_kind().is_distributional();
        let n = if quantile { 3 } else { 2 };
        (0..n).map(move |k| {
            let mut cfg = small_config(alg, 2, 12, 55);
            if quantile {
                cfg.loss.convention = LossConvention::ALL[k];
            } else {
                cfg.loss.td_loss = TdLoss::ALL[k];
            }
            cfg
        })
    });
    for cfg in variants {
        let alg = format!(
            "{} ({} / {})",
            cfg.algorithm, cfg.loss.convention, cfg.loss.td_loss
        );
        let lr = cfg.optim.lr as f32;
        let (mut host, mut reference) = (
            Learner::new(cfg.clone()).unwrap(),
            Learner::new(cfg).unwrap(),
        );
        let batch = Batch::all(&data, host.device());
        let steps = 6;
        for step in 0..steps {
            let (h, r) = (
                host.train_step(&batch),
                autodiff_step(&mut reference, &batch),
            );
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-4 * (1.0 + b.abs());
            assert!(
                close(h.loss.total, r.loss.total),
                "{alg} step {step}: {h:?} vs {r:?}"
            );
            assert!(close(h.loss.td, r.loss.td), "{alg} step {step}");
            assert!(
                close(h.loss.conservative, r.loss.conservative),
                "{alg} step {step}"
            );
            assert_eq!(h.grad_norm.len(), r.grad_norm.len(), "{alg}");
            for (a, b) in h.grad_norm.iter().zip(&r.grad_norm) {
                assert!(close(*a, *b), "{alg} step {step}: grad norms {a} vs {b}");
            }
        }
        assert_eq!(host.steps(), reference.steps());
        let (mut worst, mut moved, mut far) = (0f32, 0usize, 0usize);
        for (hn, rn) in host.online().nets.iter().zip(&reference.online().nets) {
            for ((hw, hb), (rw, rb)) in hn.parameters().iter().zip(&rn.parameters()) {
                for (a, b) in hw.iter().chain(hb).zip(rw.iter().chain(rb)) {
                    let d = (a - b).abs();
                    worst = worst.max(d);
                    moved += 1;
                    far += usize::from(d > 0.01 * lr);
                }
            }
        }
        // Adam divides by √v, so a gradient entry that is ~0 up to rounding may step either
        // way (≤ 2·lr per step); everything else must agree to a small part of one step.
        eprintln!("{alg}: worst |Δθ| {worst:e} (lr {lr:e}), {far} of {moved} beyond lr/100");
        assert!(
            worst <= 2.0 * lr * steps as f32,
            "{alg}: worst |Δθ| {worst}"
        );
        assert!(
            far * 1000 <= moved,
            "{alg}: {far} of {moved} weights apart by > lr/100"
        );
    }
}

/// A learning rate of 1e30 blows the weights up: `fit` stops with `Error::Diverged` naming
/// the epoch and `lr` instead of training on NaNs.
#[test]
fn absurd_learning_rate_is_a_divergence_error() {
    for alg in [Algorithm::CtdeCqr, Algorithm::ICql] {
        let mut cfg = small_config(alg, 2, 12, 55);
        cfg.optim.lr = 1e30;
        let mut l = Learner::new(cfg).unwrap();
        let err = l.fit(&env_like(64, 3), 5).unwrap_err();
        let Error::Diverged { epoch, what } = &err else {
            panic!("{alg}: {err}");
        };
        assert!(*epoch >= 1 && *epoch <= 5, "{alg}: {epoch}");
        assert_eq!(l.epochs(), epoch - 1, "{alg}: {what}");
        let msg = err.to_string();
        assert!(
            msg.contains("learning rate") && msg.contains("diverged"),
            "{msg}"
        );
    }
}

/// The FLOP counter of the host kernels (the stage profile's count) sees exactly the matrix
/// products of a step: per agent, the forward pass of the online and the target network
/// (2·B·Σ in·out each), ∂W of every layer (2·B·Σ in·out) and ∂X of every layer but the first
/// (2·B·Σ_{l>1} in·out). For CTDE-CQR on the paper network at B = 64 that is ≈ 185 MFLOP.
#[test]
fn the_flop_counter_counts_a_train_step() {
    let mut data = env_like(64, 3);
    data.reward.iter_mut().for_each(|r| *r /= 100.0);
    for alg in [Algorithm::CtdeCqr, Algorithm::ICql] {
        let cfg = LearnerConfig::paper(alg, 2, 12, 55);
        let dims: Vec<usize> = std::iter::once(12)
            .chain(cfg.net.hidden.iter().copied())
            .chain(std::iter::once(55 * cfg.net.quantiles))
            .collect();
        let mac: Vec<u64> = dims.windows(2).map(|w| (w[0] * w[1]) as u64).collect();
        let (b, agents) = (64u64, 2u64);
        let all: u64 = mac.iter().sum();
        let want = agents * 2 * b * (2 * all + all + (all - mac[0]));
        let mut learner = Learner::new(cfg).unwrap();
        let batch = Batch::all(&data, learner.device());
        let before = cqr_learn::thread_flops();
        learner.train_step(&batch);
        let got = cqr_learn::thread_flops() - before;
        assert_eq!(got, want, "{alg}");
        if alg == Algorithm::CtdeCqr {
            assert!((184e6..186e6).contains(&(got as f64)), "{got}");
        }
    }
}

/// A CTDE-CQR learner at the paper's network size trained for a few steps under each matrix
/// kernel this CPU has (and the portable one) ends with bit-identical weights, targets and
/// losses: the kernels only decide how many outputs are computed side by side. The
/// element-wise loops (Adam, Σx², log-sum-exp) follow the kernel's width, so the portable
/// run is also their baseline-target one.
#[test]
fn every_matrix_kernel_trains_to_the_same_bits() {
    use cqr_learn::matmul::{Kernel, with_kernel};
    let data = env_like(200, 9);
    let cfg = uav_env::EnvConfig::paper();
    let run = |kernel: Kernel| {
        with_kernel(kernel, || {
            let lc = LearnerConfig::paper(
                Algorithm::CtdeCqr,
                cfg.uavs as usize,
                cfg.obs_dim(),
                cfg.num_actions(),
            );
            let mut l = Learner::new(lc).unwrap();
            let stats = l.fit(&data, 2).unwrap();
            let bits: Vec<u32> = l
                .online()
                .nets
                .iter()
                .chain(&l.target().nets)
                .flat_map(|n| n.parameters())
                .flat_map(|(w, b)| w.into_iter().chain(b))
                .map(f32::to_bits)
                .collect();
            let loss: Vec<u32> = stats.iter().map(|s| s.loss.total.to_bits()).collect();
            (bits, loss)
        })
    };
    let reference = run(Kernel::Scalar);
    let kernels = Kernel::available();
    eprintln!("kernels on this CPU: {kernels:?}");
    for kernel in kernels {
        let got = run(kernel);
        assert_eq!(
            got.1, reference.1,
            "{kernel}: losses differ from the scalar kernel's"
        );
        assert!(
            got.0 == reference.0,
            "{kernel}: weights differ from the scalar kernel's"
        );
    }
}

/// One step's change of every weight and the gradient it was taken on.
type StepDelta = (Vec<f32>, Vec<f32>);

/// Two fine-tune steps on two different minibatches: per step, the change of every weight
/// and the gradient it was taken on (at the weights before the step).
fn two_steps(scope: AdamScope) -> (f32, Vec<StepDelta>) {
    let data = chain(64, 2, 5);
    let mut cfg = small_config(Algorithm::CtdeCqr, 2, 2, 3);
    cfg.batch_size = 32;
    cfg.seed = 4;
    cfg.adam_scope = scope;
    let lr = cfg.optim.lr as f32;
    let mut l = Learner::new(cfg).unwrap();
    let device = train_device();
    let steps = [(0..32).collect::<Vec<usize>>(), (32..64).collect()]
        .iter()
        .map(|rows| {
            let b = Batch::from_rows(&data, rows, &device);
            let before = ParamVec::of_params(l.online()).to_host();
            let (g, _) = gradients_at(l.loss(), l.online(), l.target(), &b);
            let g = ParamVec::from_grads(l.online(), &g).to_host();
            l.train_step(&b);
            let after = ParamVec::of_params(l.online()).to_host();
            let delta = after.iter().zip(&before).map(|(a, b)| a - b).collect();
            (delta, g)
        })
        .collect();
    (lr, steps)
}

/// Largest |Δθ + lr·sign(g)| / lr over the weights whose gradient is far above Adam's ε
/// (clipping rescales g but keeps its sign), and how many weights that is.
fn sign_step_error(lr: f32, delta: &[f32], g: &[f32]) -> (f32, usize) {
    let mut n = 0;
    let mut worst = 0.0f32;
    for (d, g) in delta.iter().zip(g) {
        if g.abs() > 1e-3 {
            n += 1;
            worst = worst.max((d + lr * g.signum()).abs() / lr);
        }
    }
    (worst, n)
}

/// `adam_scope = minibatch` (the authors' CTDE fine-tune, a `torch.optim.Adam` built inside
/// the batch loop): every step is a first Adam step, lr·g/(|g| + ε) = lr·sign(g) to rounding.
/// With one Adam for the run only the first step is; the second carries momentum.
#[test]
fn a_fresh_adam_every_minibatch_takes_sign_steps() {
    let (lr, fresh) = two_steps(AdamScope::Minibatch);
    for (k, (delta, g)) in fresh.iter().enumerate() {
        let (err, n) = sign_step_error(lr, delta, g);
        assert!(
            n > g.len() / 4,
            "step {k}: only {n} of {} weights with |g| > 1e-3",
            g.len()
        );
        assert!(err < 2e-3, "step {k}: not a sign step (error {err} of lr)");
    }
    let (lr, one) = two_steps(AdamScope::Run);
    let (err, _) = sign_step_error(lr, &one[0].0, &one[0].1);
    assert!(err < 2e-3, "first step of one Adam: error {err} of lr");
    let (err, _) = sign_step_error(lr, &one[1].0, &one[1].1);
    assert!(
        err > 0.05,
        "second step of one Adam looks like a sign step ({err} of lr)"
    );
    // Both start the same: the first steps agree bit for bit.
    assert_eq!(fresh[0].0, one[0].0);
    // The default is not written into a recorded config.
    let cfg = small_config(Algorithm::CtdeCqr, 2, 2, 3);
    assert_eq!(cfg.adam_scope, AdamScope::Run);
    assert!(!serde_json::to_string(&cfg).unwrap().contains("adam_scope"));
}
