//! Minibatches of [`Transitions`] as tensors, and seeded shuffling.

use burn::prelude::*;
use rand::RngExt;
use rand_pcg::Pcg64;
use uav_env::Transitions;

use crate::error::{Error, Result};
use crate::qnet::QNetConfig;

/// One minibatch of multi-agent transitions on a device.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Per agent, observations `(B, obs_dim)`.
    pub obs: Vec<Tensor<2>>,
    /// Per agent, next observations `(B, obs_dim)`.
    pub next_obs: Vec<Tensor<2>>,
    /// Per agent, actions `(B, 1)`.
    pub actions: Vec<Tensor<2, Int>>,
    /// Shared reward `(B)`.
    pub reward: Tensor<1>,
    /// Done flags as 0./1. `(B)`.
    pub done: Tensor<1>,
}

impl Batch {
    /// Rows `rows` of `data` (call [`check_dataset`] once beforehand; this only indexes).
    pub fn from_rows(data: &Transitions, rows: &[usize], device: &Device) -> Self {
        let (agents, od, b) = (data.agents, data.obs_dim, rows.len());
        let mut obs = Vec::with_capacity(agents);
        let mut next_obs = Vec::with_capacity(agents);
        let mut actions = Vec::with_capacity(agents);
        for i in 0..agents {
            let mut o = Vec::with_capacity(b * od);
            let mut o2 = Vec::with_capacity(b * od);
            let mut a = Vec::with_capacity(b);
            for &r in rows {
                o.extend_from_slice(data.obs_of(r, i));
                o2.extend_from_slice(data.next_obs_of(r, i));
                a.push(data.actions[r * agents + i] as i64);
            }
            obs.push(Tensor::from_data(TensorData::new(o, [b, od]), device));
            next_obs.push(Tensor::from_data(TensorData::new(o2, [b, od]), device));
            actions.push(Tensor::from_data(TensorData::new(a, [b, 1]), device));
        }
        let reward: Vec<f32> = rows.iter().map(|&r| data.reward[r]).collect();
        let done: Vec<f32> = rows.iter().map(|&r| f32::from(data.done[r] != 0)).collect();
        Self {
            obs,
            next_obs,
            actions,
            reward: Tensor::from_data(TensorData::new(reward, [b]), device),
            done: Tensor::from_data(TensorData::new(done, [b]), device),
        }
    }

    /// All rows of `data`.
    pub fn all(data: &Transitions, device: &Device) -> Self {
        let rows: Vec<usize> = (0..data.len()).collect();
        Self::from_rows(data, &rows, device)
    }

    /// Number of rows B.
    pub fn len(&self) -> usize {
        self.reward.dims()[0]
    }

    /// True when B = 0.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Checks that `data` fits `agents` networks of shape `net`: column lengths, agent count,
/// observation length, action range and finite values. Run once per dataset.
pub fn check_dataset(data: &Transitions, agents: usize, net: &QNetConfig) -> Result<()> {
    data.validate()
        .map_err(|e| Error::shape("transitions", e, "consistent column lengths"))?;
    if data.agents != agents {
        return Err(Error::shape("transitions.agents", data.agents, agents));
    }
    if data.obs_dim != net.obs_dim {
        return Err(Error::shape(
            "transitions.obs_dim",
            data.obs_dim,
            net.obs_dim,
        ));
    }
    if data.is_empty() {
        return Err(Error::shape("transitions", "0 rows", "at least 1 row"));
    }
    for (k, &a) in data.actions.iter().enumerate() {
        if a as usize >= net.num_actions {
            return Err(Error::Action {
                row: k / agents,
                agent: k % agents,
                action: a,
                num_actions: net.num_actions,
            });
        }
    }
    let finite = |name: &str, xs: &[f32]| match xs.iter().position(|x| !x.is_finite()) {
        Some(p) => Err(Error::shape(
            format!("transitions.{name}[{p}]"),
            xs[p],
            "a finite number",
        )),
        None => Ok(()),
    };
    finite("obs", &data.obs)?;
    finite("next_obs", &data.next_obs)?;
    finite("reward", &data.reward)?;
    Ok(())
}

/// Fisher–Yates shuffle of `0..n` with `rng`, split into minibatches of `batch_size` (the
/// last one shorter unless `drop_last`, as PyTorch's `DataLoader(shuffle=True)`).
pub fn shuffled_batches(
    n: usize,
    batch_size: usize,
    drop_last: bool,
    rng: &mut Pcg64,
) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        idx.swap(i, j);
    }
    idx.chunks(batch_size.max(1))
        .filter(|c| !drop_last || c.len() == batch_size)
        .map(|c| c.to_vec())
        .collect()
}
