//! The per-agent Q-network: an MLP from one agent's observation to `N` quantiles of the
//! return of each of its `A` actions (design §4).

use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Most hidden layers a network may have.
pub const MAX_LAYERS: usize = 16;
/// Most parameters one network may have (2³¹: 8 GiB of f32), checked before allocating.
pub const MAX_NET_PARAMS: usize = 1 << 31;

/// Shape of one agent's Q-network: `obs_dim → hidden[0] → … → num_actions · quantiles`, ReLU
/// between layers.
///
/// The paper's network is `obs → 256 → 256 → A·N` ([`QNetConfig::paper`]); DQN and CQL use
/// `quantiles = 1`, QR-DQN and CQR `quantiles = 8`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct QNetConfig {
    /// Length of the agent's observation (2 + D for the UAV env).
    pub obs_dim: usize,
    /// Number of actions (5(D + 1) for the UAV env).
    pub num_actions: usize,
    /// Number of quantiles N (1 = an ordinary Q-network).
    pub quantiles: usize,
    /// Widths of the hidden layers.
    pub hidden: Vec<usize>,
}

impl QNetConfig {
    /// The paper's network: two hidden layers of 256.
    pub fn paper(obs_dim: usize, num_actions: usize, quantiles: usize) -> Self {
        Self {
            obs_dim,
            num_actions,
            quantiles,
            hidden: vec![256, 256],
        }
    }

    /// Checks every size is positive.
    pub fn validate(&self) -> Result<()> {
        let positive = |field, v: usize| {
            if v == 0 {
                Err(Error::config(field, v, "an integer ≥ 1"))
            } else {
                Ok(())
            }
        };
        positive("obs_dim", self.obs_dim)?;
        positive("num_actions", self.num_actions)?;
        positive("quantiles", self.quantiles)?;
        if self.hidden.is_empty() {
            return Err(Error::config(
                "hidden",
                "[]",
                "at least one hidden layer width",
            ));
        }
        for &h in &self.hidden {
            positive("hidden", h)?;
        }
        if self.hidden.len() > MAX_LAYERS {
            return Err(Error::config(
                "hidden",
                format!("{} layers", self.hidden.len()),
                format!("at most {MAX_LAYERS} hidden layers"),
            ));
        }
        match self.checked_num_params() {
            Some(n) if n <= MAX_NET_PARAMS => Ok(()),
            n => Err(Error::config(
                "hidden",
                format!(
                    "{:?} ({} parameters per network)",
                    self.hidden,
                    n.map_or("more than usize::MAX".into(), |n| n.to_string())
                ),
                format!("a network of at most {MAX_NET_PARAMS} parameters"),
            )),
        }
    }

    /// [`QNetConfig::num_params`] in checked arithmetic: `None` when it overflows (a
    /// hostile checkpoint header or config), before anything is allocated.
    pub fn checked_num_params(&self) -> Option<usize> {
        let out = self.num_actions.checked_mul(self.quantiles)?;
        let mut widths = Vec::with_capacity(self.hidden.len().min(MAX_LAYERS + 1) + 2);
        widths.push(self.obs_dim);
        widths.extend(self.hidden.iter().take(MAX_LAYERS + 1));
        widths.push(out);
        widths.windows(2).try_fold(0usize, |acc, w| {
            acc.checked_add(w[0].checked_mul(w[1])?.checked_add(w[1])?)
        })
    }

    /// Widths of all layers, input first: `[obs_dim, hidden.., num_actions · quantiles]`.
    pub fn layer_widths(&self) -> Vec<usize> {
        let mut w = Vec::with_capacity(self.hidden.len() + 2);
        w.push(self.obs_dim);
        w.extend_from_slice(&self.hidden);
        w.push(self.num_actions * self.quantiles);
        w
    }

    /// Number of scalar parameters of one network.
    pub fn num_params(&self) -> usize {
        self.layer_widths()
            .windows(2)
            .map(|w| w[0] * w[1] + w[1])
            .sum()
    }

    /// A network with PyTorch's default `nn.Linear` initialisation (weights and biases
    /// uniform in ±1/√fan_in), drawn from `rng`.
    ///
    /// We draw the weights ourselves instead of using burn's initialisers because those use a
    /// process-global RNG (and lazy initialisation), so two learners initialised concurrently
    /// would not be reproducible. `agent` only enters the parameter ids: ids are
    /// deterministic (`agent`, layer, weight/bias), so an optimiser state saved for a network
    /// can be re-attached to the same network loaded from a checkpoint.
    pub fn init(&self, agent: usize, rng: &mut Pcg64, device: &Device) -> Result<QNet> {
        self.validate()?;
        let widths = self.layer_widths();
        let mut layers = Vec::with_capacity(widths.len() - 1);
        for (l, w) in widths.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let weight: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let bias: Vec<f32> = (0..fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            layers.push(linear_from(agent, l, weight, bias, fan_in, fan_out, device));
        }
        Ok(QNet {
            layers,
            num_actions: self.num_actions,
            quantiles: self.quantiles,
        })
    }

    /// A network with the given parameters: per layer `(weight [fan_in × fan_out] row-major,
    /// bias [fan_out])`, as [`QNet::parameters`] returns them.
    pub fn from_parameters(
        &self,
        agent: usize,
        params: &[(Vec<f32>, Vec<f32>)],
        device: &Device,
    ) -> Result<QNet> {
        self.validate()?;
        let widths = self.layer_widths();
        if params.len() != widths.len() - 1 {
            return Err(Error::shape("layers", params.len(), widths.len() - 1));
        }
        let mut layers = Vec::with_capacity(params.len());
        for (l, ((weight, bias), w)) in params.iter().zip(widths.windows(2)).enumerate() {
            if weight.len() != w[0] * w[1] || bias.len() != w[1] {
                return Err(Error::shape(
                    format!("layer {l} parameters"),
                    format!("{} weights, {} biases", weight.len(), bias.len()),
                    format!("{} weights, {} biases", w[0] * w[1], w[1]),
                ));
            }
            layers.push(linear_from(
                agent,
                l,
                weight.clone(),
                bias.clone(),
                w[0],
                w[1],
                device,
            ));
        }
        Ok(QNet {
            layers,
            num_actions: self.num_actions,
            quantiles: self.quantiles,
        })
    }
}

/// Deterministic parameter id: agent, layer, weight (0) or bias (1).
pub(crate) fn param_id(agent: usize, layer: usize, bias: bool) -> ParamId {
    // A fixed high tag keeps these ids apart from burn's random ids.
    ParamId::from(
        0x6d63_7172_0000_0000u64 | ((agent as u64) << 16) | ((layer as u64) << 1) | bias as u64,
    )
}

fn linear_from(
    agent: usize,
    layer: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
    fan_in: usize,
    fan_out: usize,
    device: &Device,
) -> Linear {
    let w = Tensor::<2>::from_data(TensorData::new(weight, [fan_in, fan_out]), device);
    let b = Tensor::<1>::from_data(TensorData::new(bias, [fan_out]), device);
    Linear {
        // `set_require_grad` on the Param (not the tensor) also records the setting when the
        // device is plain, so the network becomes trainable if later moved to autodiff.
        weight: Param::initialized(param_id(agent, layer, false), w).set_require_grad(true),
        bias: Some(Param::initialized(param_id(agent, layer, true), b).set_require_grad(true)),
    }
}

/// One agent's Q-network. Built by [`QNetConfig::init`].
#[derive(Module, Debug)]
pub struct QNet {
    /// The affine layers, input first; ReLU between them.
    pub layers: Vec<Linear>,
    /// A, the number of actions.
    pub num_actions: usize,
    /// N, the number of quantiles.
    pub quantiles: usize,
}

impl QNet {
    /// Quantiles of every action.
    ///
    /// # Shapes
    /// - `obs`: `(B, obs_dim)`
    /// - output: `(B, N, A)`; output `[b, j, a]` is Z_j(o_b, a), flattened from the last layer
    ///   as `j·A + a` (the authors' `view(B, N, A)`).
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<3> {
        let [batch, _] = obs.dims();
        let last = self.layers.len() - 1;
        let mut x = obs;
        for (l, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if l < last {
                x = relu(x);
            }
        }
        x.reshape([batch, self.quantiles, self.num_actions])
    }

    /// Length of the observation this network takes.
    pub fn obs_dim(&self) -> usize {
        self.layers[0].weight.dims()[0]
    }

    /// Hidden widths of this network.
    pub fn hidden(&self) -> Vec<usize> {
        self.layers[..self.layers.len() - 1]
            .iter()
            .map(|l| l.weight.dims()[1])
            .collect()
    }

    /// The config this network was built from.
    pub fn config(&self) -> QNetConfig {
        QNetConfig {
            obs_dim: self.obs_dim(),
            num_actions: self.num_actions,
            quantiles: self.quantiles,
            hidden: self.hidden(),
        }
    }

    /// Copies the parameters out: per layer `(weight [fan_in × fan_out] row-major, bias)`.
    pub fn parameters(&self) -> Vec<(Vec<f32>, Vec<f32>)> {
        self.layers
            .iter()
            .map(|l| {
                let w = l
                    .weight
                    .val()
                    .into_data()
                    .try_into_vec::<f32>()
                    .expect("f32 weights");
                let b = l
                    .bias
                    .as_ref()
                    .map(|b| {
                        b.val()
                            .into_data()
                            .try_into_vec::<f32>()
                            .expect("f32 biases")
                    })
                    .unwrap_or_default();
                (w, b)
            })
            .collect()
    }
}

/// The networks of all agents, agent `i` at index `i`: the parameters θ = (θ¹, …, θᴵ) that a
/// loss, an optimiser step or a MAML adaptation acts on as one module.
#[derive(Module, Debug)]
pub struct AgentNets {
    /// One network per agent.
    pub nets: Vec<QNet>,
}

impl AgentNets {
    /// Whether every layer of every network has a bias: the networks the host step computes
    /// with (every network this crate builds has).
    pub fn every_layer_has_a_bias(&self) -> bool {
        self.nets
            .iter()
            .all(|q| q.layers.iter().all(|l| l.bias.is_some()))
    }

    /// `agents` networks of shape `cfg`, initialised from `seed` (agent 0 first, from one
    /// PCG-64 stream, so the same seed always gives the same weights).
    pub fn init(cfg: &QNetConfig, agents: usize, seed: u64, device: &Device) -> Result<Self> {
        if agents == 0 {
            return Err(Error::config("agents", 0, "an integer ≥ 1"));
        }
        let mut rng = Pcg64::seed_from_u64(seed);
        let nets = (0..agents)
            .map(|i| cfg.init(i, &mut rng, device))
            .collect::<Result<_>>()?;
        Ok(Self { nets })
    }

    /// Number of agents.
    pub fn agents(&self) -> usize {
        self.nets.len()
    }

    /// The (shared) network config.
    pub fn config(&self) -> QNetConfig {
        self.nets[0].config()
    }

    /// The same networks as fresh leaf parameters on `device`, with the same
    /// (deterministic) ids.
    pub(crate) fn rebuilt(&self, device: &Device) -> Result<AgentNets> {
        let cfg = self.config();
        let nets = self
            .nets
            .iter()
            .enumerate()
            .map(|(i, n)| cfg.from_parameters(i, &n.parameters(), device))
            .collect::<Result<_>>()?;
        Ok(AgentNets { nets })
    }
}
