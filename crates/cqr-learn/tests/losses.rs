//! Every loss against a slow, loop-based f64 version written here: values and gradients
//! (by central differences of the reference), random inputs, several shapes, done = 1 rows
//! and ties in the greedy argmax.

use burn::prelude::*;
use cqr_learn::loss::{QuantileHuberLoss, QuantileReduction};
use cqr_learn::reference::{
    self as dqn, AgentQuantiles, conservative_term, dqn_td, forward, quantile_huber,
};
use cqr_learn::{LossConfig, LossConvention, LossKind, Mixer, TauWeighting, TdLoss, train_device};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// One random problem: per agent z (B,N,A), z_next (B,N,A), actions (B); shared r, d.
#[derive(Clone)]
struct Case {
    b: usize,
    n: usize,
    a: usize,
    z: Vec<Vec<f64>>,
    z_next: Vec<Vec<f64>>,
    actions: Vec<Vec<usize>>,
    reward: Vec<f64>,
    done: Vec<f64>,
}

impl Case {
    fn random(b: usize, n: usize, a: usize, agents: usize, seed: u64) -> Self {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut vals = |len: usize, scale: f64| -> Vec<f64> {
            // f32-representable values so f32 and f64 see the same inputs
            (0..len)
                .map(|_| (rng.random_range(-scale..scale) as f32) as f64)
                .collect()
        };
        let z = (0..agents).map(|_| vals(b * n * a, 2.0)).collect();
        let mut z_next: Vec<Vec<f64>> = (0..agents).map(|_| vals(b * n * a, 2.0)).collect();
        let reward = vals(b, 3.0);
        let mut rng = Pcg64::seed_from_u64(seed ^ 77);
        let actions = (0..agents)
            .map(|_| (0..b).map(|_| rng.random_range(0..a)).collect())
            .collect();
        let mut done: Vec<f64> = (0..b).map(|_| f64::from(rng.random_bool(0.3))).collect();
        done[0] = 1.0; // always at least one terminal row
        // A tie in the greedy argmax at row b−1 of every agent: actions 0 and a−1 get the same
        // (largest) mean but different quantiles (for N > 1), so picking the wrong one
        // changes the target.
        if a >= 2 {
            for zn in &mut z_next {
                let r = b - 1;
                for j in 0..n {
                    let v = if n == 1 {
                        5.0
                    } else {
                        5.0 + (j as f64 - (n - 1) as f64 / 2.0)
                    };
                    zn[(r * n + j) * a] = v;
                    zn[(r * n + j) * a + a - 1] = if n == 1 {
                        5.0
                    } else {
                        5.0 - (j as f64 - (n - 1) as f64 / 2.0) * 0.5
                    };
                }
            }
        }
        Self {
            b,
            n,
            a,
            z,
            z_next,
            actions,
            reward,
            done,
        }
    }

    fn at(v: &[f64], n: usize, a: usize, b: usize, j: usize, k: usize) -> f64 {
        v[(b * n + j) * a + k]
    }
}

/// The slow reference: returns (total, td, conservative).
fn reference(c: &Case, cfg: &LossConfig) -> (f64, f64, f64) {
    let (b, n, a) = (c.b, c.n, c.a);
    let agents = c.z.len();
    let mut preds = vec![vec![vec![0.0; n]; b]; agents];
    let mut nexts = vec![vec![vec![0.0; n]; b]; agents];
    let mut cons = 0.0;
    for i in 0..agents {
        for r in 0..b {
            let act = c.actions[i][r];
            for j in 0..n {
                preds[i][r][j] = Case::at(&c.z[i], n, a, r, j, act);
            }
            // greedy on the mean; first index wins ties
            let mut best = 0;
            let mut best_v = f64::NEG_INFINITY;
            for k in 0..a {
                let m: f64 = (0..n)
                    .map(|j| Case::at(&c.z_next[i], n, a, r, j, k))
                    .sum::<f64>()
                    / n as f64;
                if m > best_v {
                    best_v = m;
                    best = k;
                }
            }
            for j in 0..n {
                nexts[i][r][j] = Case::at(&c.z_next[i], n, a, r, j, best);
            }
            for j in 0..n {
                let lse = (0..a)
                    .map(|k| Case::at(&c.z[i], n, a, r, j, k).exp())
                    .sum::<f64>()
                    .ln();
                cons += (lse - Case::at(&c.z[i], n, a, r, j, act)) / (b * n) as f64;
            }
        }
    }
    let groups: Vec<(Vec<Vec<f64>>, Vec<Vec<f64>>)> = match cfg.mixer {
        Mixer::Independent => preds.into_iter().zip(nexts).collect(),
        Mixer::Vdn => {
            let mut p = vec![vec![0.0; n]; b];
            let mut q = vec![vec![0.0; n]; b];
            for i in 0..agents {
                for r in 0..b {
                    for j in 0..n {
                        p[r][j] += preds[i][r][j];
                        q[r][j] += nexts[i][r][j];
                    }
                }
            }
            vec![(p, q)]
        }
    };
    let taus: Vec<f64> = (0..n)
        .map(|j| (2 * j + 1) as f64 / (2 * n) as f64)
        .collect();
    let huber = |u: f64| {
        if u.abs() <= cfg.kappa {
            0.5 * u * u
        } else {
            cfg.kappa * (u.abs() - 0.5 * cfg.kappa)
        }
    };
    let mut td = 0.0;
    for (p, q) in &groups {
        for r in 0..b {
            let y: Vec<f64> = (0..n)
                .map(|j| c.reward[r] + cfg.gamma * (1.0 - c.done[r]) * q[r][j])
                .collect();
            match cfg.kind {
                LossKind::Dqn | LossKind::Cql => {
                    let u = y[0] - p[r][0];
                    td += match cfg.td_loss {
                        TdLoss::Squared => 0.5 * u * u,
                        TdLoss::Huber if u.abs() <= 1.0 => 0.5 * u * u,
                        TdLoss::Huber => u.abs() - 0.5,
                    } / b as f64;
                }
                LossKind::QrDqn | LossKind::Cqr => {
                    for j in 0..n {
                        for jp in 0..n {
                            let u = y[jp] - p[r][j];
                            let tau = match cfg.convention {
                                LossConvention::Paper | LossConvention::Dabney => taus[j],
                                LossConvention::Authors => taus[jp],
                            };
                            let w = (tau - if u < 0.0 { 1.0 } else { 0.0 }).abs();
                            // paper: (1/N²) Σ_j Σ_j′; dabney, authors: Σ_j mean_j′
                            let norm = match cfg.convention {
                                LossConvention::Paper => (n * n * b) as f64,
                                _ => (n * b) as f64,
                            };
                            td += w * huber(u) / norm;
                        }
                    }
                }
            }
        }
    }
    let (w, alpha) = match (cfg.kind, cfg.convention) {
        (LossKind::Dqn | LossKind::QrDqn, _) => (1.0, 0.0),
        (LossKind::Cql, _) => (1.0, cfg.cql_weight),
        (LossKind::Cqr, LossConvention::Paper) => (1.0, cfg.cql_weight),
        (LossKind::Cqr, _) => (0.5, cfg.cql_weight),
    };
    let cons = match (alpha > 0.0, cfg.kind, cfg.convention) {
        (false, _, _) => 0.0,
        // the authors sum the conservative term over quantiles
        (true, LossKind::Cqr, LossConvention::Authors) => cons * n as f64,
        (true, _, _) => cons,
    };
    (w * td + alpha * cons, td, cons)
}

fn tensor3(v: &[f64], b: usize, n: usize, a: usize, device: &Device) -> Tensor<3> {
    let v: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::from_data(TensorData::new(v, [b, n, a]), device)
}

/// burn's loss and the gradient w.r.t. every agent's z.
fn burn_loss(c: &Case, cfg: &LossConfig) -> ((f32, f32, f32), Vec<Vec<f32>>) {
    let device = train_device();
    let loss = cfg.init(c.n).unwrap();
    let zs: Vec<Tensor<3>> =
        c.z.iter()
            .map(|z| tensor3(z, c.b, c.n, c.a, &device).require_grad())
            .collect();
    let agents = zs
        .iter()
        .enumerate()
        .map(|(i, z)| AgentQuantiles {
            z: z.clone(),
            z_next: tensor3(&c.z_next[i], c.b, c.n, c.a, &device),
            actions: Tensor::from_data(
                TensorData::new(c.actions[i].iter().map(|&x| x as i64).collect(), [c.b, 1]),
                &device,
            ),
        })
        .collect();
    let f = |v: &[f64]| {
        Tensor::<1>::from_data(
            TensorData::new(v.iter().map(|&x| x as f32).collect(), [v.len()]),
            &device,
        )
    };
    let parts = forward(&loss, agents, f(&c.reward), f(&c.done));
    let v = parts.values();
    let grads = parts.total.backward();
    let g = zs
        .iter()
        .map(|z| {
            z.grad(&grads)
                .map(|g| g.into_data().try_to_vec::<f32>().unwrap())
                .unwrap_or_else(|| vec![0.0; c.b * c.n * c.a])
        })
        .collect();
    ((v.total, v.td, v.conservative), g)
}

fn check(c: &Case, cfg: &LossConfig) {
    let (rt, rtd, rc) = reference(c, cfg);
    let ((t, td, cons), grads) = burn_loss(c, cfg);
    let close = |x: f32, y: f64, what: &str| {
        assert!(
            ((x as f64) - y).abs() <= 1e-4 * (1.0 + y.abs()),
            "{what}: burn {x} vs reference {y} ({cfg:?}, B={} N={} A={})",
            c.b,
            c.n,
            c.a
        );
    };
    close(t, rt, "total");
    close(td, rtd, "td");
    close(cons, rc, "conservative");
    // gradients: central differences of the f64 reference
    let h = 1e-6;
    for (i, g) in grads.iter().enumerate() {
        for k in 0..g.len() {
            let mut cp = c.clone();
            cp.z[i][k] += h;
            let mut cm = c.clone();
            cm.z[i][k] -= h;
            let fd = (reference(&cp, cfg).0 - reference(&cm, cfg).0) / (2.0 * h);
            assert!(
                ((g[k] as f64) - fd).abs() <= 1e-4 * (1.0 + fd.abs()),
                "grad agent {i} elem {k}: burn {} vs fd {fd} ({cfg:?}, B={} N={} A={})",
                g[k],
                c.b,
                c.n,
                c.a
            );
        }
    }
}

const SHAPES_1: [(usize, usize, usize); 3] = [(1, 1, 2), (5, 1, 4), (9, 1, 7)];
const SHAPES_N: [(usize, usize, usize); 4] = [(1, 2, 2), (4, 8, 5), (6, 3, 3), (3, 5, 6)];

#[test]
fn dqn_and_cql_match_reference() {
    for kind in [LossKind::Dqn, LossKind::Cql] {
        for mixer in [Mixer::Independent, Mixer::Vdn] {
            for (s, &(b, n, a)) in SHAPES_1.iter().enumerate() {
                for agents in [1, 2, 3] {
                    for td_loss in [TdLoss::Squared, TdLoss::Huber] {
                        let c = Case::random(b, n, a, agents, 100 + s as u64 * 10 + agents as u64);
                        let mut cfg = LossConfig::new(kind, mixer);
                        cfg.cql_weight = 0.7;
                        cfg.td_loss = td_loss;
                        check(&c, &cfg);
                    }
                }
            }
        }
    }
}

#[test]
fn qr_and_cqr_match_reference() {
    for kind in [LossKind::QrDqn, LossKind::Cqr] {
        for mixer in [Mixer::Independent, Mixer::Vdn] {
            for convention in LossConvention::ALL {
                for (s, &(b, n, a)) in SHAPES_N.iter().enumerate() {
                    for agents in [1, 2] {
                        let c = Case::random(b, n, a, agents, 500 + s as u64 * 10 + agents as u64);
                        let mut cfg = LossConfig::new(kind, mixer);
                        cfg.convention = convention;
                        cfg.kappa = if s % 2 == 0 { 1.0 } else { 0.5 };
                        cfg.gamma = 0.9;
                        check(&c, &cfg);
                    }
                }
            }
        }
    }
}

#[test]
fn greedy_next_breaks_ties_to_the_lowest_action() {
    let device = Device::flex();
    // row 0: actions 0 and 2 share the best mean (2.0); their quantiles differ
    let z = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 0.0, 3.0, 3.0, 1.0, 1.0], [1, 2, 3]),
        &device,
    );
    let next = dqn::greedy_next(z).into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(next, vec![1.0, 3.0]);
}

fn qr_on(pred: &[f32], target: &[f32], n: usize, w: TauWeighting) -> (f32, Vec<f32>) {
    let device = train_device();
    let b = pred.len() / n;
    let p = Tensor::<2>::from_data(TensorData::new(pred.to_vec(), [b, n]), &device).require_grad();
    let t = Tensor::<2>::from_data(TensorData::new(target.to_vec(), [b, n]), &device);
    let q = QuantileHuberLoss::new(n, 1.0, w, QuantileReduction::SumMean).unwrap();
    let l = quantile_huber(&q, p.clone(), t);
    let v = l.clone().into_scalar::<f32>();
    let g = p
        .grad(&l.backward())
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    (v, g)
}

#[test]
fn quantile_loss_hand_computed_two_quantiles() {
    // τ = (0.25, 0.75); pred (0, 1); target (0.5, 3).
    // u = [[0.5, 3], [−0.5, 2]] (rows j = predicted, columns j′ = target)
    // predicted-τ weights [[.25, .25], [.25, .75]], Huber [[.125, 2.5], [.125, 1.5]]
    // L = (.03125 + .625)/2 + (.03125 + 1.125)/2 = 0.90625
    let (v, g) = qr_on(&[0.0, 1.0], &[0.5, 3.0], 2, TauWeighting::Predicted);
    assert!((v - 0.90625).abs() < 1e-6, "{v}");
    // dL/dpred_0 = −½(.25·.5 + .25·1) = −0.1875; dL/dpred_1 = −½(.25·(−.5) + .75·1) = −0.3125
    assert!(
        (g[0] + 0.1875).abs() < 1e-6 && (g[1] + 0.3125).abs() < 1e-6,
        "{g:?}"
    );
    // authors' (target-τ) weights [[.25, .75], [.75, .75]] → (.03125 + 1.875)/2 + (.09375 + 1.125)/2
    let (v, _) = qr_on(&[0.0, 1.0], &[0.5, 3.0], 2, TauWeighting::Target);
    assert!((v - 1.5625).abs() < 1e-6, "{v}");
}

#[test]
fn quantile_loss_is_zero_when_prediction_equals_target() {
    // A point mass predicted exactly: every u is 0, so loss and gradient vanish.
    let pred = [1.5f32, 1.5, 1.5, 1.5, -2.0, -2.0, -2.0, -2.0];
    for w in [TauWeighting::Predicted, TauWeighting::Target] {
        let (v, g) = qr_on(&pred, &pred, 4, w);
        assert_eq!(v, 0.0);
        assert!(g.iter().all(|&x| x == 0.0), "{g:?}");
    }
    // …and it is positive as soon as they differ
    let (v, _) = qr_on(
        &pred,
        &[1.5, 1.5, 1.5, 1.6, -2.0, -2.0, -2.0, -2.0],
        4,
        TauWeighting::Predicted,
    );
    assert!(v > 0.0);
    // the DQN loss likewise
    let device = Device::flex();
    let t = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -1.0], [2, 1]), &device);
    assert_eq!(
        dqn_td(TdLoss::Squared, t.clone(), t).into_scalar::<f32>(),
        0.0
    );
}

#[test]
fn vdn_equals_the_explicit_sum() {
    let c = Case::random(6, 4, 5, 3, 9);
    let device = train_device();
    let mut cfg = LossConfig::new(LossKind::Cqr, Mixer::Vdn);
    cfg.convention = LossConvention::Dabney;
    let loss = cfg.init(c.n).unwrap();
    let agents: Vec<AgentQuantiles> = (0..3)
        .map(|i| AgentQuantiles {
            z: tensor3(&c.z[i], c.b, c.n, c.a, &device),
            z_next: tensor3(&c.z_next[i], c.b, c.n, c.a, &device),
            actions: Tensor::from_data(
                TensorData::new(c.actions[i].iter().map(|&x| x as i64).collect(), [c.b, 1]),
                &device,
            ),
        })
        .collect();
    let f = |v: &[f64]| {
        Tensor::<1>::from_data(
            TensorData::new(v.iter().map(|&x| x as f32).collect(), [v.len()]),
            &device,
        )
    };
    let parts = forward(&loss, agents.clone(), f(&c.reward), f(&c.done)).values();
    // explicit: Σ_i Z^i(o, a^i) against r + γ(1−d) Σ_i Ẑ^i(o′, a*^i)
    let mut pred = dqn::chosen(agents[0].z.clone(), agents[0].actions.clone());
    let mut next = dqn::greedy_next(agents[0].z_next.clone());
    let mut cons = conservative_term(agents[0].z.clone(), agents[0].actions.clone());
    for a in &agents[1..] {
        pred = pred.add(dqn::chosen(a.z.clone(), a.actions.clone()));
        next = next.add(dqn::greedy_next(a.z_next.clone()));
        cons = cons.add(conservative_term(a.z.clone(), a.actions.clone()));
    }
    let y = dqn::bellman_target(f(&c.reward), f(&c.done), next, cfg.gamma);
    let q = QuantileHuberLoss::new(
        c.n,
        1.0,
        TauWeighting::Predicted,
        QuantileReduction::SumMean,
    )
    .unwrap();
    let td = quantile_huber(&q, pred, y).into_scalar::<f32>();
    let cons = cons.into_scalar::<f32>();
    assert!(
        (parts.td - td).abs() < 1e-5 * (1.0 + td.abs()),
        "{} vs {td}",
        parts.td
    );
    assert!((parts.conservative - cons).abs() < 1e-5 * (1.0 + cons.abs()));
    assert!((parts.total - (0.5 * td + cons)).abs() < 1e-5 * (1.0 + parts.total.abs()));
    // and VDN differs from independent learners on the same data
    let mut ind = LossConfig::new(LossKind::Cqr, Mixer::Independent);
    ind.convention = LossConvention::Dabney;
    let ind = ind.init(c.n).unwrap();
    let ind = forward(&ind, agents, f(&c.reward), f(&c.done)).values();
    assert!((ind.td - parts.td).abs() > 1e-3);
}

#[test]
fn config_rejects_bad_values_naming_the_field() {
    let mut cfg = LossConfig::new(LossKind::Cql, Mixer::Vdn);
    assert!(cfg.init(8).unwrap_err().to_string().contains("quantiles"));
    cfg.gamma = 1.5;
    let e = cfg.init(1).unwrap_err().to_string();
    assert!(e.contains("gamma") && e.contains("[0, 1]"), "{e}");
    let mut cfg = LossConfig::new(LossKind::Cqr, Mixer::Vdn);
    cfg.kappa = 0.0;
    assert!(cfg.init(8).unwrap_err().to_string().contains("kappa"));
    cfg.kappa = 1.0;
    cfg.cql_weight = -1.0;
    assert!(cfg.init(8).unwrap_err().to_string().contains("alpha"));
}

#[test]
fn log_sum_exp_is_exact_for_moderate_spreads_and_finite_for_huge_ones() {
    use cqr_learn::reference::log_sum_exp;
    let device = train_device();
    let x = Tensor::<2>::from_data(
        TensorData::new(vec![0.0f32, -5.0, -30.0, 900.0, -100.0, 890.0], [2, 3]),
        &device,
    )
    .require_grad();
    let l = log_sum_exp(x.clone(), 1);
    let v = l.clone().into_data().try_to_vec::<f32>().unwrap();
    let want0 = (1.0f64 + (-5.0f64).exp() + (-30.0f64).exp()).ln();
    let want1 = 900.0 + (1.0f64 + (-1000.0f64).exp() + (-10.0f64).exp()).ln();
    assert!(
        (v[0] as f64 - want0).abs() < 1e-6 && (v[1] as f64 - want1).abs() < 1e-3,
        "{v:?}"
    );
    // gradient = softmax; the entry 1000 below the max gets (exactly) 0, not a subnormal
    let g = x
        .grad(&l.sum().backward())
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let s = 1.0 + (-10.0f64).exp();
    assert!(
        (g[3] as f64 - 1.0 / s).abs() < 1e-6
            && g[4] == 0.0
            && (g[5] as f64 - (-10.0f64).exp() / s).abs() < 1e-7,
        "{g:?}"
    );
    assert!(g.iter().all(|x| x.is_normal() || *x == 0.0), "{g:?}");
}

/// Log-sum-exp along any axis (lines of 11 > 8 values, so both the vectorised maximum and
/// its remainder are used) equals the f64 formula, and a NaN anywhere in a line makes that
/// line's value NaN (a diverged loss stays visible) without touching the other lines.
#[test]
fn log_sum_exp_on_every_axis_and_nan_lines() {
    use cqr_learn::reference::log_sum_exp;
    let device = train_device();
    let (a, b, c) = (3usize, 11usize, 2usize);
    let vals: Vec<f32> = (0..a * b * c)
        .map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.7)
        .collect();
    let at = |i: usize, j: usize, k: usize| vals[(i * b + j) * c + k] as f64;
    let x = Tensor::<3>::from_data(TensorData::new(vals.clone(), [a, b, c]), &device);
    for dim in 0..3 {
        let got = log_sum_exp(x.clone(), dim)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let mut want = Vec::new();
        let dims = [a, b, c];
        let mut out = dims;
        out[dim] = 1;
        for i in 0..out[0] {
            for j in 0..out[1] {
                for k in 0..out[2] {
                    let line: Vec<f64> = (0..dims[dim])
                        .map(|t| match dim {
                            0 => at(t, j, k),
                            1 => at(i, t, k),
                            _ => at(i, j, t),
                        })
                        .collect();
                    let m = line.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    want.push(m + line.iter().map(|v| (v - m).exp()).sum::<f64>().ln());
                }
            }
        }
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (*g as f64 - w).abs() < 1e-5,
                "dim {dim}: {got:?} vs {want:?}"
            );
        }
    }
    let mut with_nan = vals;
    with_nan[(b + 9) * c] = f32::NAN; // line (i = 1, k = 0) along dim 1, in the remainder
    let x = Tensor::<3>::from_data(TensorData::new(with_nan, [a, b, c]), &device);
    let got = log_sum_exp(x, 1).into_data().try_to_vec::<f32>().unwrap();
    for (n, v) in got.iter().enumerate() {
        assert_eq!(v.is_nan(), n == c, "line {n}: {got:?}");
    }
}

/// The loss of one hand-made problem: B = 1, N = 2, A = 2, one agent, done = 1 (y = r).
fn hand_case(kind: LossKind, convention: LossConvention, td_loss: TdLoss, alpha: f64) -> [f32; 3] {
    let device = train_device();
    let mut cfg = LossConfig::new(kind, Mixer::Independent);
    cfg.convention = convention;
    cfg.td_loss = td_loss;
    cfg.cql_weight = alpha;
    let n = if kind.is_distributional() { 2 } else { 1 };
    let loss = cfg.init(n).unwrap();
    // Z(o, ·): quantile 0 = (0, ln 3), quantile 1 = (1, 1 + ln 3) for N = 2; (0, ln 3) for N = 1.
    let l3 = 3f32.ln();
    let z = if n == 2 {
        vec![0.0, l3, 1.0, 1.0 + l3]
    } else {
        vec![0.0, l3]
    };
    let z = Tensor::<3>::from_data(TensorData::new(z, [1, n, 2]), &device);
    let parts = forward(
        &loss,
        vec![AgentQuantiles {
            z,
            z_next: Tensor::zeros([1, n, 2], &device),
            actions: Tensor::from_data(TensorData::new(vec![0i64], [1, 1]), &device),
        }],
        // reward: y = 0.5 (N = 1: u = 0.5) or y_j′ = 3 (N = 2) with done = 1
        Tensor::from_data(
            TensorData::new(vec![if n == 2 { 3.0f32 } else { 0.5 }], [1]),
            &device,
        ),
        Tensor::ones([1], &device),
    );
    let v = parts.values();
    [v.total, v.td, v.conservative]
}

#[test]
fn each_convention_has_its_hand_computed_value() {
    // N = 2, τ = (¼, ¾); pred Z_j(o, a=0) = (0, 1); y_j′ = 3 for both j′.
    // u_jj′ = (3, 3) for j = 0 and (2, 2) for j = 1, all positive: weight τ.
    // Huber_1: 2.5 (u = 3), 1.5 (u = 2).
    //   predicted τ: ρ = [[¼·2.5, ¼·2.5], [¾·1.5, ¾·1.5]] → Σ_j Σ_j′ ρ = 1.25 + 2.25 = 3.5
    //   target τ:    ρ = [[¼·2.5, ¾·2.5], [¼·1.5, ¾·1.5]] → Σ_j Σ_j′ ρ = 2.5 + 1.5 = 4
    // paper:   (1/N²)·3.5 = 0.875;   dabney: Σ_j mean_j′ = 1.75;   authors: 4/2 = 2.
    // Conservative, per quantile: lse(0, ln 3) − 0 = ln 4; lse(1, 1 + ln 3) − 1 = ln 4.
    //   mean over j: ln 4 (paper, dabney); sum over j: 2 ln 4 (authors).
    let ln4 = 4f32.ln();
    let close = |x: f32, y: f32, what: &str| assert!((x - y).abs() < 1e-5, "{what}: {x} vs {y}");
    let alpha = 0.5;
    let cases = [
        (LossConvention::Paper, 0.875, 1.0, ln4),
        (LossConvention::Dabney, 1.75, 0.5, ln4),
        (LossConvention::Authors, 2.0, 0.5, 2.0 * ln4),
    ];
    for (conv, td, w, cons) in cases {
        let [t, qtd, qc] = hand_case(LossKind::Cqr, conv, TdLoss::Squared, alpha as f64);
        close(qtd, td, &format!("{conv} quantile term"));
        close(qc, cons, &format!("{conv} conservative term"));
        close(t, w * td + alpha * cons, &format!("{conv} total"));
        // QR-DQN: the same quantile term at weight 1, no conservative term
        let [t, qtd, qc] = hand_case(LossKind::QrDqn, conv, TdLoss::Squared, alpha as f64);
        close(qtd, td, &format!("{conv} QR-DQN"));
        close(t, td, &format!("{conv} QR-DQN total"));
        assert_eq!(qc, 0.0);
        // the TD kernel is the DQN / CQL one: no effect here
        assert_eq!(
            hand_case(LossKind::Cqr, conv, TdLoss::Huber, alpha as f64),
            hand_case(LossKind::Cqr, conv, TdLoss::Squared, alpha as f64)
        );
    }
    // dabney's CQR quantile part (½·1.75) is N/2 = 1 times paper's (0.875) at N = 2; the
    // ratio of the terms themselves is N.
    // authors' conservative part is α·N times the mean.
    for conv in LossConvention::ALL {
        assert_eq!(conv.to_string().parse::<LossConvention>().unwrap(), conv);
    }
    let e = "dabny".parse::<LossConvention>().unwrap_err().to_string();
    assert!(e.contains("paper, dabney, authors"), "{e}");
    let json = serde_json::to_string(&LossConvention::Dabney).unwrap();
    assert_eq!(json, "\"dabney\"");
}

#[test]
fn paper_and_dabney_quantile_terms_differ_by_n_over_2_for_cqr() {
    // Random problems with N = 3 and N = 8: dabney's weighted quantile part ½·Σ_j mean_j′ is
    // N/2 times paper's (1/N²)·Σ_j Σ_j′, and the conservative parts agree.
    for (n, seed) in [(3usize, 31u64), (8, 32)] {
        let c = Case::random(2, n, 3, 1, seed);
        let mut paper = LossConfig::new(LossKind::Cqr, Mixer::Independent);
        paper.cql_weight = 0.0;
        let mut dabney = paper.clone();
        dabney.convention = LossConvention::Dabney;
        let (p, _, _) = reference(&c, &paper);
        let (d, _, _) = reference(&c, &dabney);
        assert!((d / p - n as f64 / 2.0).abs() < 1e-9, "N = {n}: {d} / {p}");
        let ((bp, _, _), _) = burn_loss(&c, &paper);
        let ((bd, _, _), _) = burn_loss(&c, &dabney);
        assert!(((bd / bp) as f64 - n as f64 / 2.0).abs() < 1e-5, "N = {n}");
    }
}

#[test]
fn huber_td_loss_hand_computed() {
    // N = 1, A = 2: Q(o, 0) = 0, Q(o, 1) = ln 3; y = r = 0.5 (done).
    // u = 0.5 ≤ 1: squared ½u² = 0.125, Huber the same.
    let [_, sq, _] = hand_case(LossKind::Cql, LossConvention::Paper, TdLoss::Squared, 1.0);
    let [t, hu, cons] = hand_case(LossKind::Cql, LossConvention::Paper, TdLoss::Huber, 1.0);
    assert!(
        (sq - 0.125).abs() < 1e-7 && (hu - 0.125).abs() < 1e-7,
        "{sq} {hu}"
    );
    assert!((cons - 4f32.ln()).abs() < 1e-6 && (t - 0.125 - cons).abs() < 1e-6);
    // Far out, u = 3 − (−1) = 4: squared ½·16 = 8, Huber 4 − ½ = 3.5; gradient −4 vs −1.
    let device = train_device();
    for (td_loss, value, grad) in [
        (TdLoss::Squared, 8.0f32, -4.0f32),
        (TdLoss::Huber, 3.5, -1.0),
    ] {
        let pred =
            Tensor::<2>::from_data(TensorData::new(vec![-1.0f32], [1, 1]), &device).require_grad();
        let y = Tensor::<2>::from_data(TensorData::new(vec![3.0f32], [1, 1]), &device);
        let l = dqn_td(td_loss, pred.clone(), y);
        assert_eq!(l.clone().into_scalar::<f32>(), value, "{td_loss}");
        let g = pred.grad(&l.backward()).unwrap().into_scalar::<f32>();
        assert_eq!(g, grad, "{td_loss}");
    }
    assert_eq!("huber".parse::<TdLoss>().unwrap(), TdLoss::Huber);
    let e = "l1".parse::<TdLoss>().unwrap_err().to_string();
    assert!(e.contains("squared, huber"), "{e}");
    // DQN (no conservative term) too, and the default is squared
    assert_eq!(
        LossConfig::new(LossKind::Dqn, Mixer::Vdn).td_loss,
        TdLoss::Squared
    );
    let [t, td, _] = hand_case(LossKind::Dqn, LossConvention::Authors, TdLoss::Huber, 1.0);
    assert!((t - 0.125).abs() < 1e-7 && t == td);
}

#[test]
fn loss_config_defaults_and_old_configs() {
    let cfg = LossConfig::new(LossKind::Cqr, Mixer::Vdn);
    assert_eq!(cfg.convention, LossConvention::Paper);
    assert_eq!(cfg.td_loss, TdLoss::Squared);
    assert_eq!(cfg.cql_weight, 1.0);
    assert_eq!(cfg.tau_weighting(), TauWeighting::Predicted);
    // A config written before the conventions existed reads as paper / squared.
    let mut v = serde_json::to_value(&cfg).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("convention");
    o.remove("td_loss");
    let back: LossConfig = serde_json::from_value(v).unwrap();
    assert_eq!(back, cfg);
    let v = serde_json::to_value(&cfg).unwrap();
    assert_eq!(v["convention"], "paper");
    assert_eq!(v["td_loss"], "squared");
}
