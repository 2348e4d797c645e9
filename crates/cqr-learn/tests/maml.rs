//! MAML over the offline losses — the meta-gradient against finite differences of
//! the MAML objective, its dependence on η₁, determinism, resume, and a task family whose
//! best initialisation is known.

use std::ops::ControlFlow;

use cqr_learn::maml::{
    EpochMetrics, MetaBudget, MetaConfig, MetaGradMode, MetaGradSpec, MetaLearner, OuterLoss,
    ParamVec, RunHooks, RunOptions, TaskData, TrainConfig, maml_objective, meta_train,
    set_grad_vec, shifted, task_meta_gradient, task_meta_gradient_on_sets, train,
};
use cqr_learn::matmul::{Kernel, with_kernel};
use cqr_learn::reference::gradients_at;
use cqr_learn::{AgentNets, Algorithm, Batch, Checkpoint, Error, detached, train_device};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use uav_env::Transitions;

/// Random multi-agent transitions whose rewards depend on the task through `shift`:
/// r = shift + Σ_i w·o^i (a linear reward of the observations) + a per-action bonus.
fn random_split(
    rows: usize,
    agents: usize,
    obs_dim: usize,
    actions: u32,
    shift: f32,
    seed: u64,
) -> Transitions {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut t = Transitions::with_capacity(agents, obs_dim, rows);
    for _ in 0..rows {
        let mut r = shift;
        for _ in 0..agents {
            let a = rng.random_range(0..actions);
            for k in 0..obs_dim {
                let o: f32 = rng.random_range(-1.0..1.0);
                t.obs.push(o);
                r += 0.3 * o * (k as f32 - 1.0);
                t.next_obs.push(rng.random_range(-1.0..1.0));
            }
            r += 0.5 * a as f32 * shift.signum();
            t.actions.push(a);
            t.power_w.push(0.0);
            t.in_risk.push(0);
            t.penalty.push(0);
            t.served.push(-1);
        }
        t.reward.push(r);
        t.done.push(u8::from(rng.random_range(0..4) == 0));
    }
    t.validate().unwrap();
    t
}

fn tasks(n: usize, rows: usize, agents: usize, obs_dim: usize, actions: u32) -> Vec<TaskData> {
    (0..n)
        .map(|k| {
            let shift = [-1.0f32, 0.5, 1.5, -0.5, 1.0][k % 5];
            TaskData {
                name: format!("task-{k}"),
                support: random_split(rows, agents, obs_dim, actions, shift, 100 + k as u64),
                query: random_split(rows, agents, obs_dim, actions, shift, 200 + k as u64),
            }
        })
        .collect()
}

fn small_meta(alg: Algorithm, agents: usize, obs_dim: usize, actions: usize) -> MetaConfig {
    let mut cfg = MetaConfig::paper(alg, agents, obs_dim, actions);
    cfg.learner.net.hidden = vec![16];
    cfg.learner.batch_size = 16;
    cfg.query_batch_size = 16;
    cfg.tasks_per_epoch = 2;
    cfg.epochs = 4;
    cfg.learner.seed = 7;
    cfg
}

fn unit_direction(nets: &AgentNets, seed: u64) -> ParamVec {
    let mut u = ParamVec::random_like(nets, seed);
    let n = u.sq_norm_per_agent().iter().sum::<f64>().sqrt();
    u.scale(1.0 / n);
    u
}

/// Directional derivative of J along `u` by a central difference with step `h`.
fn fd_directional(
    loss: &cqr_learn::OfflineLoss,
    theta: &AgentNets,
    target: &AgentNets,
    support: &[Batch],
    query: &Batch,
    inner_lr: f64,
    u: &ParamVec,
    h: f64,
) -> f64 {
    let agents = theta.agents();
    let j = |s: f64| {
        let p = shifted(theta, u, &vec![s; agents]);
        f64::from(maml_objective(loss, &p, target, support, query, inner_lr).total)
    };
    (j(h) - j(-h)) / (2.0 * h)
}

/// The fd-hvp meta-gradient is the gradient of J(θ) = L_q(θ − η₁∇L_s(θ)); FOMAML is not.
fn check_meta_gradient_against_fd(alg: Algorithm, inner_steps: usize) -> (f64, f64) {
    let (agents, obs_dim, actions) = (2, 3, 4);
    let mut cfg = small_meta(alg, agents, obs_dim, actions);
    cfg.learner.batch_size = 32;
    let data = tasks(1, 64, agents, obs_dim, actions as u32);
    let device = train_device();
    let theta = AgentNets::init(&cfg.learner.net, agents, 3, &device).unwrap();
    let target = detached(&theta);
    let loss = cfg.learner.loss.init(cfg.learner.net.quantiles).unwrap();
    let rows: Vec<usize> = (0..32).collect();
    let rows2: Vec<usize> = (32..64).collect();
    let support: Vec<Batch> = [&rows, &rows2][..inner_steps]
        .iter()
        .map(|r| Batch::from_rows(&data[0].support, r, &device))
        .collect();
    let query = Batch::from_rows(&data[0].query, &rows, &device);
    // A large η₁ so that the second-order term is well above the finite-difference noise.
    let inner_lr = 0.3;
    let grad = |mode| {
        let spec = MetaGradSpec {
            inner_lr,
            mode,
            fd_eps: 1e-3,
            outer_loss: OuterLoss::Adapted,
        };
        task_meta_gradient(&loss, &theta, &target, &support, &query, &spec).grad
    };
    let (g_so, g_fo) = (grad(MetaGradMode::FdHvp), grad(MetaGradMode::FirstOrder));
    let g_norm = g_so.sq_norm_per_agent().iter().sum::<f64>().sqrt();
    let (mut err_so, mut err_fo) = (0.0f64, 0.0f64);
    let mut diff = g_so.clone();
    diff.add_scaled(-1.0, &g_fo);
    let n = diff.sq_norm_per_agent().iter().sum::<f64>().sqrt();
    diff.scale(1.0 / n);
    let dirs = (0..3)
        .map(|k| unit_direction(&theta, 50 + k))
        .chain(std::iter::once(diff));
    for (k, u) in dirs.enumerate() {
        // f32: h ≈ 1e-2 balances truncation and rounding; the median of three step sizes
        // discards an estimate whose probe happens to straddle a ReLU kink.
        let mut est: Vec<f64> = [1e-2, 5e-3, 2.5e-3]
            .iter()
            .map(|&h| fd_directional(&loss, &theta, &target, &support, &query, inner_lr, &u, h))
            .collect();
        est.sort_by(f64::total_cmp);
        let fd = est[1];
        let (so, fo) = (g_so.dot(&u), g_fo.dot(&u));
        // Relative to the derivative itself, but never to less than a tenth of ‖g‖: along a
        // direction nearly orthogonal to the gradient the f32 finite difference has no
        // relative precision left (its absolute noise, ≈ 1e-5 here, is the same along every
        // direction, and the rounding differs between CPU kinds).
        let rel = |x: f64| (x - fd).abs() / fd.abs().max(0.1 * g_norm).max(1e-12);
        eprintln!(
            "{alg} k={inner_steps} dir {k}: fd {fd:.6e}  fd-hvp {so:.6e} (rel {:.2e})  first-order {fo:.6e} (rel {:.2e})  ‖g‖ {g_norm:.3e}",
            rel(so),
            rel(fo)
        );
        err_so = err_so.max(rel(so));
        err_fo = err_fo.max(rel(fo));
    }
    (err_so, err_fo)
}

#[test]
fn fd_hvp_meta_gradient_matches_finite_difference_of_the_maml_objective() {
    for (alg, k) in [
        (Algorithm::MCtdeCqr, 1),
        (Algorithm::MICql, 1),
        (Algorithm::MCtdeCql, 2),
    ] {
        let (so, fo) = check_meta_gradient_against_fd(alg, k);
        assert!(so < 1e-2, "{alg}, k = {k}: fd-hvp relative error {so:.3e}");
        assert!(
            so * 3.0 < fo,
            "{alg}, k = {k}: fd-hvp ({so:.3e}) should beat first-order ({fo:.3e}) clearly"
        );
    }
}

fn learner_gradient(
    cfg: &MetaConfig,
    data: &[TaskData],
) -> (Vec<f32>, Vec<cqr_learn::maml::TaskDraw>) {
    let mut m = MetaLearner::new(cfg.clone(), data).unwrap();
    let draws = m.draw();
    let (g, _, _) = m.meta_gradient(&draws);
    (g.to_host(), draws)
}

#[test]
fn meta_gradient_depends_on_the_inner_learning_rate() {
    let data = tasks(3, 48, 2, 3, 4);
    for mode in [MetaGradMode::FirstOrder, MetaGradMode::FdHvp] {
        let mut cfg = small_meta(Algorithm::MCtdeCqr, 2, 3, 4);
        cfg.mode = mode;
        let grads: Vec<Vec<f32>> = [0.0, 0.05, 0.2]
            .iter()
            .map(|&lr| {
                cfg.inner_lr = lr;
                learner_gradient(&cfg, &data).0
            })
            .collect();
        let dist = |a: &[f32], b: &[f32]| {
            let d: f64 = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
            let n: f64 = a.iter().map(|x| f64::from(*x).powi(2)).sum();
            (d / n).sqrt()
        };
        let (d1, d2) = (dist(&grads[1], &grads[0]), dist(&grads[2], &grads[0]));
        eprintln!(
            "{mode}: relative change of the meta-gradient: η₁ = 0.05 → {d1:.3e}, η₁ = 0.2 → {d2:.3e}"
        );
        assert!(d1 > 1e-3 && d2 > d1, "{mode}: {d1} {d2}");
    }
}

#[test]
fn zero_inner_learning_rate_gives_the_multi_task_gradient() {
    let data = tasks(3, 48, 2, 3, 4);
    for alg in [Algorithm::MCtdeCqr, Algorithm::MICql] {
        for mode in [MetaGradMode::FirstOrder, MetaGradMode::FdHvp] {
            let mut cfg = small_meta(alg, 2, 3, 4);
            cfg.mode = mode;
            cfg.inner_lr = 0.0;
            let m = MetaLearner::new(cfg.clone(), &data).unwrap();
            let mut m2 = MetaLearner::new(cfg.clone(), &data).unwrap();
            let draws = m2.draw();
            let (g, _, _) = m.meta_gradient(&draws);
            // The plain multi-task gradient: mean over the tasks of ∇L_query(θ).
            let theta = m.params();
            let target = detached(theta);
            let mut expected: Option<ParamVec> = None;
            for d in &draws {
                // the gradient of the query loss on the kernels the meta-gradient uses
                let (v, _) = cqr_learn::maml::grad_vec(m.loss(), theta, &target, &d.query);
                match expected.as_mut() {
                    Some(e) => e.add_scaled(1.0, &v),
                    None => expected = Some(v),
                }
            }
            let mut expected = expected.unwrap();
            expected.scale(1.0 / draws.len() as f64);
            assert_eq!(g.to_host(), expected.to_host(), "{alg} {mode}");
        }
    }
}

#[test]
fn a_meta_epoch_is_deterministic_for_a_seed() {
    let data = tasks(3, 48, 2, 3, 4);
    let cfg = small_meta(Algorithm::MCtdeCqr, 2, 3, 4);
    let run = || {
        let mut m = MetaLearner::new(cfg.clone(), &data).unwrap();
        let stats: Vec<_> = (0..2).map(|_| m.meta_epoch().unwrap()).collect();
        (ParamVec::of_params(m.params()).to_host(), stats)
    };
    let (a, sa) = run();
    let (b, sb) = run();
    assert_eq!(a, b);
    assert_eq!(sa, sb);
    let mut other = cfg.clone();
    other.learner.seed = 8;
    let mut m = MetaLearner::new(other, &data).unwrap();
    m.meta_epoch().unwrap();
    assert_ne!(ParamVec::of_params(m.params()).to_host(), a);
}

/// Stops a run after `n` epochs, as an interruption would.
struct StopAfter(usize);

impl RunHooks for StopAfter {
    fn on_epoch(&mut self, m: &EpochMetrics) -> ControlFlow<()> {
        if m.epoch >= self.0 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

fn online_values(path: &std::path::Path) -> Vec<Vec<(Vec<f32>, Vec<f32>)>> {
    Checkpoint::load(path).unwrap().online
}

#[test]
fn resume_equals_uninterrupted_bit_for_bit() {
    for budget in MetaBudget::ALL {
        let mut cfg = small_meta(Algorithm::MICqr, 2, 3, 4);
        cfg.budget = budget;
        resume_case(&cfg);
    }
}

/// The state directories a run directory holds, sorted.
fn state_dirs(run: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(run.join("state"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn resume_case(cfg: &MetaConfig) {
    let cfg = cfg.clone();
    let data = tasks(3, 40, 2, 3, 4);
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let full = meta_train(&cfg, &data, &RunOptions::new(&a), &mut ()).unwrap();
    assert_eq!(full.epochs, 4);
    assert!(!full.stopped);
    assert_eq!(state_dirs(&a), ["epoch-000004"]);
    // A finished run killed while removing its older state (here: half of epoch 3's
    // files gone) and resumed: the remains are removed, and nothing else changes.
    let before = std::fs::read(a.join("last.ckpt")).unwrap();
    let stale = a.join("state/epoch-000003");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("state.json"), "{}").unwrap();
    let again = meta_train(&cfg, &data, &RunOptions::new(&a).resuming(true), &mut ()).unwrap();
    assert_eq!(again.epochs, 4);
    assert_eq!(state_dirs(&a), ["epoch-000004"]);
    assert_eq!(std::fs::read(a.join("last.ckpt")).unwrap(), before);

    let part = meta_train(&cfg, &data, &RunOptions::new(&b), &mut StopAfter(2)).unwrap();
    assert!(part.stopped && part.epochs == 2);
    // A torn write of a later epoch must not survive the resume.
    let m = b.join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&m).unwrap();
    text.push_str("{\"epoch\": 3, \"tas");
    std::fs::write(&m, text).unwrap();
    // A later state whose writing was cut short (no state.json, not in LATEST).
    let torn = b.join("state/epoch-000003");
    std::fs::create_dir_all(&torn).unwrap();
    std::fs::write(torn.join("nets.ckpt"), "torn").unwrap();
    // Without --resume the directory is refused.
    let err = meta_train(&cfg, &data, &RunOptions::new(&b), &mut ()).unwrap_err();
    assert!(err.to_string().contains("out"), "{err}");
    // Resuming with other settings is refused, naming the field.
    let mut other = cfg.clone();
    other.inner_lr = 0.5;
    let err = meta_train(&other, &data, &RunOptions::new(&b).resuming(true), &mut ()).unwrap_err();
    assert!(err.to_string().contains("inner_lr"), "{err}");

    let resumed = meta_train(&cfg, &data, &RunOptions::new(&b).resuming(true), &mut ()).unwrap();
    assert_eq!(resumed.epochs, 4);
    assert_eq!(state_dirs(&b), ["epoch-000004"]);
    for f in ["last.ckpt", "best.ckpt"] {
        assert_eq!(online_values(&a.join(f)), online_values(&b.join(f)), "{f}");
    }
    assert_eq!(
        std::fs::read_to_string(a.join("metrics.jsonl")).unwrap(),
        std::fs::read_to_string(b.join("metrics.jsonl")).unwrap()
    );
    assert_eq!(full.best_epoch, resumed.best_epoch);
    assert_eq!(
        std::fs::read(a.join("config.json")).unwrap(),
        std::fs::read(b.join("config.json")).unwrap()
    );
}

#[test]
fn multi_task_train_resumes_bit_for_bit() {
    let data = tasks(2, 40, 2, 3, 4);
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let mut cfg = TrainConfig::paper(Algorithm::CtdeCqr, 2, 3, 4, 3);
    cfg.learner.net.hidden = vec![16];
    cfg.learner.batch_size = 16;
    cfg.eval_batch_size = 25;
    train(&cfg, &data, &RunOptions::new(&a), &mut ()).unwrap();
    train(&cfg, &data, &RunOptions::new(&b), &mut StopAfter(1)).unwrap();
    let s = train(&cfg, &data, &RunOptions::new(&b).resuming(true), &mut ()).unwrap();
    assert_eq!(s.epochs, 3);
    assert_eq!(
        online_values(&a.join("last.ckpt")),
        online_values(&b.join("last.ckpt"))
    );
    let lines = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
    assert_eq!(
        lines,
        std::fs::read_to_string(b.join("metrics.jsonl")).unwrap()
    );
    assert_eq!(lines.lines().count(), 3);
    // Meta algorithms belong to meta-train, and the reverse.
    let mut bad = cfg.clone();
    bad.learner = MetaConfig::paper(Algorithm::MCtdeCqr, 2, 3, 4).learner;
    let err = train(&bad, &data, &RunOptions::new(dir.path().join("c")), &mut ()).unwrap_err();
    assert!(err.to_string().contains("algorithm"), "{err}");
}

/// One state, two actions, episodes of one step: task c pays μ_c for either action, so after
/// training Q ≡ μ_c. μ ∈ {1, 2, 4, 5}: the best initialisation for one small inner step is
/// Q ≡ 3, the mean (the MAML objective is a quadratic, symmetric about it).
fn bandit_tasks() -> Vec<TaskData> {
    [1.0f32, 2.0, 4.0, 5.0]
        .iter()
        .enumerate()
        .map(|(k, &mu)| {
            let split = |seed: u64| {
                let mut rng = Pcg64::seed_from_u64(seed);
                let mut t = Transitions::with_capacity(1, 1, 64);
                for _ in 0..64 {
                    t.obs.push(1.0);
                    t.next_obs.push(1.0);
                    t.actions.push(rng.random_range(0..2));
                    t.reward.push(mu);
                    t.done.push(1);
                    t.power_w.push(0.0);
                    t.in_risk.push(0);
                    t.penalty.push(0);
                    t.served.push(-1);
                }
                t
            };
            TaskData {
                name: format!("bandit-{k}"),
                support: split(10 + k as u64),
                query: split(20 + k as u64),
            }
        })
        .collect()
}

#[test]
fn meta_learns_the_known_best_initialisation() {
    let data = bandit_tasks();
    let mut cfg = MetaConfig::paper(Algorithm::MICql, 1, 1, 2);
    cfg.learner.net.hidden = vec![16];
    cfg.learner.loss.cql_weight = 0.0; // plain regression on r: the known optimum is exact
    cfg.learner.optim.lr = 1e-2;
    // All tasks and all rows every epoch: the objective is deterministic, so Adam settles.
    cfg.learner.batch_size = 64;
    cfg.query_batch_size = 64;
    cfg.tasks_per_epoch = 4;
    cfg.inner_lr = 0.05;
    cfg.learner.seed = 1;
    let mut m = MetaLearner::new(cfg.clone(), &data).unwrap();
    // θ is replaced, never mutated, by a step: a clone keeps the initial values.
    let random_init = m.params().clone();
    for _ in 0..300 {
        m.meta_epoch().unwrap();
    }
    let loss = m.loss().clone();
    let device = train_device();
    // Query loss after one inner step, mean over all tasks, from an initialisation.
    let adapted_query = |init: &AgentNets| {
        let theta = init;
        let target = detached(theta);
        let rows: Vec<usize> = (0..64).collect();
        data.iter()
            .map(|t| {
                let s = Batch::from_rows(&t.support, &rows, &device);
                let q = Batch::from_rows(&t.query, &rows, &device);
                maml_objective(&loss, theta, &target, &[s], &q, cfg.inner_lr).total
            })
            .sum::<f32>()
            / data.len() as f32
    };
    let (learned, random) = (adapted_query(m.params()), adapted_query(&random_init));
    let q = m.params().nets[0]
        .forward(burn::Tensor::<2>::ones([1, 1], &device))
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    eprintln!(
        "query loss after one inner step: meta-learned {learned:.4}, random init {random:.4}; Q = {q:?}"
    );
    assert!(learned < 0.25 * random, "{learned} vs {random}");
    // (Q ≡ 3, the mean reward, is the best initialisation among those with a fixed
    // tangent kernel K; MAML may also grow K so that one step of η₁ nearly fits any task,
    // which is why Q itself is not asserted.)
}

#[test]
fn config_errors_name_the_field() {
    let data = tasks(2, 20, 2, 3, 4);
    let base = small_meta(Algorithm::MCtdeCqr, 2, 3, 4);
    let check = |f: &dyn Fn(&mut MetaConfig), field: &str| {
        let mut c = base.clone();
        f(&mut c);
        let err = MetaLearner::new(c, &data).unwrap_err();
        assert!(matches!(err, Error::Config { .. }), "{err}");
        assert!(err.to_string().contains(field), "{field}: {err}");
    };
    check(&|c| c.inner_steps = 0, "inner_steps");
    check(&|c| c.tasks_per_epoch = 3, "tasks_per_epoch");
    check(&|c| c.inner_lr = -1.0, "inner_lr");
    check(&|c| c.fd_eps = 0.0, "fd_eps");
    check(&|c| c.fd_eps = 1e30, "fd_eps");
    check(&|c| c.query_batch_size = 0, "query_batch_size");
    check(&|c| c.learner.algorithm = Algorithm::CtdeCqr, "algorithm");
    assert_eq!(
        "fd-hvp".parse::<MetaGradMode>().unwrap(),
        MetaGradMode::FdHvp
    );
    assert!(
        "second"
            .parse::<MetaGradMode>()
            .unwrap_err()
            .to_string()
            .contains("first-order")
    );
    // Data that does not fit the networks names the task.
    let wrong = tasks(2, 20, 2, 5, 4);
    let err = MetaLearner::new(base.clone(), &wrong)
        .unwrap_err()
        .to_string();
    assert!(err.contains("task-0") && err.contains("obs_dim"), "{err}");
}

/// The `whole-set` meta-gradient (first order) is, per task, the mean over the query
/// minibatches of ∇L_q at θ′ = θ − η₁·(mean over the support minibatches of ∇L_s(θ)), all in
/// row order, averaged over the tasks — computed here by hand with burn's autodiff.
#[test]
fn whole_set_meta_gradient_is_the_mean_of_minibatch_gradients() {
    // 40 rows in minibatches of 16: 16 + 16 + 8 (a short last one).
    let data = tasks(3, 40, 2, 3, 4);
    for alg in [Algorithm::MCtdeCqr, Algorithm::MICql] {
        let mut cfg = small_meta(alg, 2, 3, 4);
        cfg.mode = MetaGradMode::FirstOrder;
        cfg.inner_lr = 0.1;
        let mut m = MetaLearner::new(cfg.clone(), &data).unwrap();
        let picks = [2usize, 0];
        let (g, _, _) = m.whole_set_meta_gradient(&picks);
        let device = train_device();
        let theta = m.params().clone();
        let target = detached(&theta);
        let loss = m.loss().clone();
        let minibatches = |t: &Transitions| -> Vec<Batch> {
            let rows: Vec<usize> = (0..t.len()).collect();
            rows.chunks(16)
                .map(|r| Batch::from_rows(t, r, &device))
                .collect()
        };
        let mean_grad = |p: &AgentNets, batches: &[Batch]| {
            let mut sum: Option<ParamVec> = None;
            for b in batches {
                let (g, _) = gradients_at(&loss, p, &target, b);
                let v = ParamVec::from_grads(p, &g);
                match sum.as_mut() {
                    Some(s) => s.add_scaled(1.0, &v),
                    None => sum = Some(v),
                }
            }
            let mut s = sum.unwrap();
            s.scale(1.0 / batches.len() as f64);
            s
        };
        let mut expected: Option<ParamVec> = None;
        for &u in &picks {
            let support = minibatches(&data[u].support);
            assert_eq!(support.len(), 3);
            let gs = mean_grad(&theta, &support);
            let adapted = shifted(&theta, &gs, &[-cfg.inner_lr; 2]);
            let gq = mean_grad(&adapted, &minibatches(&data[u].query));
            match expected.as_mut() {
                Some(e) => e.add_scaled(1.0, &gq),
                None => expected = Some(gq),
            }
        }
        let mut expected = expected.unwrap();
        expected.scale(0.5);
        let (g, e) = (g.to_host(), expected.to_host());
        let err: f64 = g
            .iter()
            .zip(&e)
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum();
        let norm: f64 = e.iter().map(|x| f64::from(*x).powi(2)).sum();
        let rel = (err / norm).sqrt();
        assert!(rel < 1e-5, "{alg}: relative error {rel:e}");
    }
}

/// The `minibatch` budget with the `dabney` convention, two meta-epochs: θ hashes to the
/// values recorded here, under every matrix kernel this CPU has — one record for every
/// machine, since each kernel computes each product as the same chain of fused
/// multiply-adds and no platform libm is in the path.
#[test]
fn minibatch_budget_reproduces_the_recorded_behaviour() {
    let split = |rows: usize, seed: u64| {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut t = Transitions::with_capacity(2, 3, rows);
        for _ in 0..rows {
            for _ in 0..2 {
                for _ in 0..3 {
                    t.obs.push(rng.random_range(-1.0..1.0));
                    t.next_obs.push(rng.random_range(-1.0..1.0));
                }
                t.actions.push(rng.random_range(0..4));
                t.power_w.push(0.0);
                t.in_risk.push(0);
                t.penalty.push(0);
                t.served.push(-1);
            }
            t.reward.push(rng.random_range(-2.0..1.0));
            t.done.push(u8::from(rng.random_range(0..4) == 0));
        }
        t
    };
    let data: Vec<TaskData> = (0..3)
        .map(|k| TaskData {
            name: format!("t{k}"),
            support: split(40, 10 + k),
            query: split(40, 20 + k),
        })
        .collect();
    let recorded = [
        (Algorithm::MCtdeCqr, RECORDED_CTDE_CQR),
        (Algorithm::MICql, RECORDED_I_CQL),
    ];
    for kernel in Kernel::available() {
        for (alg, (sum, hash)) in recorded {
            let (s, h) = with_kernel(kernel, || minibatch_run(&data, alg));
            eprintln!("{alg} under the {kernel} kernel: θ sum {s:?}, hash {h:#018x}");
            assert_eq!(
                s.to_bits(),
                sum.to_bits(),
                "{alg}, {kernel}: θ sum {s:?} vs {sum:?}"
            );
            assert_eq!(h, hash, "{alg}, {kernel}: θ differs from the recorded run");
        }
    }
}

/// θ's (sum, hash) of [`minibatch_budget_reproduces_the_recorded_behaviour`].
const RECORDED_CTDE_CQR: (f64, u64) = (-2.5680664522515144, 0x162d_0b7d_673e_0fcd);
const RECORDED_I_CQL: (f64, u64) = (4.098465983639471, 0xbc1c_8a99_6f22_ec7c);

/// θ after two minibatch-budget meta-epochs: (sum, FNV hash of the bits).
fn minibatch_run(data: &[TaskData], alg: Algorithm) -> (f64, u64) {
    let mut cfg = MetaConfig::paper(alg, 2, 3, 4);
    cfg.learner.net.hidden = vec![8];
    cfg.learner.batch_size = 16;
    cfg.query_batch_size = 16;
    cfg.tasks_per_epoch = 2;
    cfg.learner.seed = 11;
    cfg.learner.loss.convention = cqr_learn::LossConvention::Dabney;
    cfg.budget = MetaBudget::Minibatch;
    let mut m = MetaLearner::new(cfg, data).unwrap();
    for _ in 0..2 {
        assert_eq!(m.meta_epoch().unwrap().steps, 1);
    }
    let v = ParamVec::of_params(m.params()).to_host();
    let h = v.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ u64::from(x.to_bits())).wrapping_mul(0x0100_0000_01b3)
    });
    let s: f64 = v.iter().map(|&x| f64::from(x)).sum();
    (s, h)
}

#[test]
fn per_query_minibatch_takes_one_outer_step_per_query_minibatch() {
    // 40 query rows in minibatches of 16: three outer steps per epoch.
    let data = tasks(3, 40, 2, 3, 4);
    let mut cfg = small_meta(Algorithm::MCtdeCql, 2, 3, 4);
    cfg.budget = MetaBudget::PerQueryMinibatch;
    let mut m = MetaLearner::new(cfg.clone(), &data).unwrap();
    let s = m.meta_epoch().unwrap();
    assert_eq!(s.steps, 3);
    assert_eq!(m.steps(), 3);
    assert_eq!(m.meta_epoch().unwrap().steps, 3);
    assert_eq!((m.epoch(), m.steps()), (2, 6));
    // the other budgets take one
    for budget in [MetaBudget::WholeSet, MetaBudget::Minibatch] {
        cfg.budget = budget;
        let mut m = MetaLearner::new(cfg.clone(), &data).unwrap();
        assert_eq!(m.meta_epoch().unwrap().steps, 1, "{budget}");
    }
    // names
    for b in MetaBudget::ALL {
        assert_eq!(b.to_string().parse::<MetaBudget>().unwrap(), b);
        assert_eq!(serde_json::to_value(b).unwrap(), b.name());
    }
    let e = "epoch".parse::<MetaBudget>().unwrap_err().to_string();
    assert!(
        e.contains("whole-set, minibatch, per-query-minibatch"),
        "{e}"
    );
    assert_eq!(
        MetaConfig::paper(Algorithm::MCtdeCqr, 2, 3, 4).budget,
        MetaBudget::WholeSet
    );
}

/// An absurd learning rate makes the run fail with `Error::Diverged` naming the epoch and
/// `lr`, and leaves `status.json` saying so; a normal run ends `finished`.
#[test]
fn divergence_stops_the_run_with_an_error_and_a_status() {
    use cqr_learn::maml::{RunState, RunStatus};
    let data = tasks(3, 40, 2, 3, 4);
    let dir = tempfile::tempdir().unwrap();
    for budget in [MetaBudget::WholeSet, MetaBudget::Minibatch] {
        let mut cfg = small_meta(Algorithm::MCtdeCqr, 2, 3, 4);
        cfg.budget = budget;
        cfg.learner.optim.lr = 1e30;
        let out = dir.path().join(format!("meta-{budget}"));
        let err = meta_train(&cfg, &data, &RunOptions::new(&out), &mut ()).unwrap_err();
        let Error::Diverged { epoch, .. } = &err else {
            panic!("{budget}: not a divergence: {err}");
        };
        let msg = err.to_string();
        assert!(
            msg.contains("learning rate") && msg.contains(&format!("epoch {epoch}")),
            "{msg}"
        );
        let s = RunStatus::read(&out).unwrap();
        assert_eq!(
            (s.state, s.epoch, s.epochs),
            (RunState::Diverged, *epoch, 4)
        );
        let raw: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("status.json")).unwrap()).unwrap();
        assert_eq!(raw["state"], "diverged");
    }
    let mut cfg = TrainConfig::paper(Algorithm::CtdeCql, 2, 3, 4, 3);
    cfg.learner.net.hidden = vec![16];
    cfg.learner.batch_size = 16;
    cfg.learner.optim.lr = 1e30;
    let out = dir.path().join("train");
    let err = train(&cfg, &data, &RunOptions::new(&out), &mut ()).unwrap_err();
    assert!(matches!(err, Error::Diverged { .. }), "{err}");
    assert_eq!(RunStatus::read(&out).unwrap().state, RunState::Diverged);
    // and a sane run finishes
    let cfg = small_meta(Algorithm::MICql, 2, 3, 4);
    let out = dir.path().join("fine");
    meta_train(&cfg, &data, &RunOptions::new(&out), &mut ()).unwrap();
    let s = RunStatus::read(&out).unwrap();
    assert_eq!((s.state, s.epoch, s.epochs), (RunState::Finished, 4, 4));
}

/// Resuming a directory that holds no run is refused, and nothing is written.
#[test]
fn resuming_a_new_or_empty_directory_is_refused() {
    let cfg = small_meta(Algorithm::MICqr, 2, 3, 4);
    let data = tasks(3, 40, 2, 3, 4);
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for out in [empty.clone(), dir.path().join("new")] {
        let e = meta_train(&cfg, &data, &RunOptions::new(&out).resuming(true), &mut ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("resume") && e.contains("new or empty"), "{e}");
        assert!(
            !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
            "{} was written into",
            out.display()
        );
    }
    assert!(
        !dir.path().join("new").exists(),
        "a refused resume created its directory"
    );
}

/// The optimiser state, the networks and the metrics history carry checksums in the saved
/// state, so a flipped byte in `optim.bin`, another run's `nets.ckpt` or a truncated
/// `metrics.jsonl` is refused on resume instead of resuming silently.
#[test]
fn damaged_state_or_history_is_refused_on_resume() {
    let cfg = small_meta(Algorithm::MICqr, 2, 3, 4);
    let data = tasks(3, 40, 2, 3, 4);
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str| {
        let out = dir.path().join(name);
        meta_train(&cfg, &data, &RunOptions::new(&out), &mut StopAfter(3)).unwrap();
        out
    };
    let resume = |out: &std::path::Path| {
        meta_train(&cfg, &data, &RunOptions::new(out).resuming(true), &mut ())
    };
    // A flipped byte in the optimiser state.
    let a = run("a");
    let latest = std::fs::read_to_string(a.join("state/LATEST")).unwrap();
    let optim = a.join("state").join(latest.trim()).join("optim.bin");
    let mut bytes = std::fs::read(&optim).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x10;
    std::fs::write(&optim, bytes).unwrap();
    let e = resume(&a).unwrap_err().to_string();
    assert!(e.contains("optim.bin") && e.contains("checksum"), "{e}");
    // A metrics history that lost its first line.
    let b = run("b");
    let m = b.join("metrics.jsonl");
    let text = std::fs::read_to_string(&m).unwrap();
    let rest: String = text.lines().skip(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(&m, rest).unwrap();
    let e = resume(&b).unwrap_err().to_string();
    assert!(
        e.contains("metrics.jsonl") && e.contains("truncated"),
        "{e}"
    );
    // Another run's networks (same shape and epoch, another seed) put in the state's
    // place: resuming would continue from weights this run never had.
    let d = run("d");
    let mut other_cfg = cfg.clone();
    other_cfg.learner.seed += 1;
    let other = dir.path().join("other");
    meta_train(
        &other_cfg,
        &data,
        &RunOptions::new(&other),
        &mut StopAfter(3),
    )
    .unwrap();
    let state_nets = |r: &std::path::Path| {
        let latest = std::fs::read_to_string(r.join("state/LATEST")).unwrap();
        r.join("state").join(latest.trim()).join("nets.ckpt")
    };
    assert_ne!(
        std::fs::read(state_nets(&d)).unwrap(),
        std::fs::read(state_nets(&other)).unwrap()
    );
    std::fs::copy(state_nets(&other), state_nets(&d)).unwrap();
    let e = resume(&d).unwrap_err().to_string();
    assert!(
        e.contains("nets.ckpt") && e.contains("another run's networks"),
        "{e}"
    );
    // Intact, it resumes.
    let c = run("c");
    assert_eq!(resume(&c).unwrap().epochs, cfg.epochs);
}

/// The authors' outer loss (`meta.outer_loss = "initial"`): the meta-gradient is the gradient
/// of the query loss at θ itself, whatever the mode and η₁, on one minibatch and on sets;
/// MAML's (at θ′) is not.
#[test]
fn initial_outer_loss_is_the_query_gradient_at_theta() {
    let (agents, obs_dim, actions) = (2, 3, 4);
    for alg in [Algorithm::MCtdeCqr, Algorithm::MICql] {
        let cfg = small_meta(alg, agents, obs_dim, actions);
        let data = tasks(1, 64, agents, obs_dim, actions as u32);
        let device = train_device();
        let theta = AgentNets::init(&cfg.learner.net, agents, 3, &device).unwrap();
        let target = detached(&theta);
        let loss = cfg.learner.loss.init(cfg.learner.net.quantiles).unwrap();
        let batches = |t: &Transitions| -> Vec<Batch> {
            [(0..32).collect::<Vec<usize>>(), (32..64).collect()]
                .iter()
                .map(|r| Batch::from_rows(t, r, &device))
                .collect()
        };
        let (support, query) = (batches(&data[0].support), batches(&data[0].query));
        let spec = |mode, outer_loss| MetaGradSpec {
            inner_lr: 0.3,
            mode,
            fd_eps: 1e-3,
            outer_loss,
        };
        let max_diff = |a: &ParamVec, b: &ParamVec| {
            a.to_host()
                .iter()
                .zip(b.to_host())
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max)
        };
        // One query minibatch.
        // (the gradient on the kernels the meta-gradient uses)
        let (at_theta, _) = cqr_learn::maml::grad_vec(&loss, &theta, &target, &query[0]);
        for mode in [MetaGradMode::FdHvp, MetaGradMode::FirstOrder] {
            let g = task_meta_gradient(
                &loss,
                &theta,
                &target,
                &support,
                &query[0],
                &spec(mode, OuterLoss::Initial),
            );
            assert_eq!(g.grad.to_host(), at_theta.to_host(), "{alg} {mode}");
            let maml = task_meta_gradient(
                &loss,
                &theta,
                &target,
                &support,
                &query[0],
                &spec(mode, OuterLoss::Adapted),
            );
            let d = max_diff(&maml.grad, &at_theta);
            assert!(
                d > 1e-4,
                "{alg} {mode}: MAML's gradient equals ∇L_q(θ) ({d})"
            );
            // The support loss at θ is reported either way.
            assert_eq!(g.support, maml.support, "{alg} {mode}");
        }
        // Whole sets (the default budget).
        let (set_at_theta, _) = set_grad_vec(&loss, &theta, &target, &query);
        let g = task_meta_gradient_on_sets(
            &loss,
            &theta,
            &target,
            &support,
            1,
            &query,
            &spec(MetaGradMode::FdHvp, OuterLoss::Initial),
        );
        assert_eq!(g.grad.to_host(), set_at_theta.to_host(), "{alg} sets");
        let maml = task_meta_gradient_on_sets(
            &loss,
            &theta,
            &target,
            &support,
            1,
            &query,
            &spec(MetaGradMode::FdHvp, OuterLoss::Adapted),
        );
        assert!(max_diff(&maml.grad, &set_at_theta) > 1e-4, "{alg} sets");
    }
    // The config key reaches the spec, and a default config does not record it.
    let mut cfg = small_meta(Algorithm::MCtdeCqr, 2, 3, 4);
    assert_eq!(cfg.spec().outer_loss, OuterLoss::Adapted);
    assert!(!serde_json::to_string(&cfg).unwrap().contains("outer_loss"));
    cfg.outer_loss = OuterLoss::Initial;
    assert_eq!(cfg.spec().outer_loss, OuterLoss::Initial);
    let json = serde_json::to_string(&cfg).unwrap();
    assert!(json.contains(r#""outer_loss":"initial""#), "{json}");
    let back: MetaConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
}
