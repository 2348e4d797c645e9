//! Acting: greedy on the mean of the quantiles, or risk-averse greedy on their CVaR_β.

use std::fmt;
use std::str::FromStr;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::host_step::{Layer, mlp_forward};
use crate::qnet::{AgentNets, QNetConfig};

/// What the greedy policy maximises over actions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Risk {
    /// The mean of the N quantiles, i.e. the expected return (the paper's and its code's
    /// policy).
    Mean,
    /// CVaR_β, the mean of the worst β-fraction of the return distribution (the risk measure
    /// the paper motivates). β ∈ (0, 1]; β = 1 is the mean.
    Cvar {
        /// β.
        beta: f64,
    },
}

impl Risk {
    /// Checks β.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Risk::Cvar { beta } if !(beta > 0.0 && beta <= 1.0) => {
                Err(Error::config("beta", beta, "a number in (0, 1]"))
            }
            _ => Ok(()),
        }
    }

    /// Weights over the *sorted* quantiles j = 0..N (ascending) such that Σ_j w_j θ_(j) is the
    /// risk measure. Quantile j stands for the probability interval [j/N, (j+1)/N), so
    /// CVaR_β = (1/β) ∫₀^β F⁻¹ = Σ_j θ_(j) · clamp(β − j/N, 0, 1/N) / β.
    pub fn quantile_weights(&self, n: usize) -> Vec<f32> {
        match *self {
            Risk::Mean => vec![1.0 / n as f32; n],
            Risk::Cvar { beta } => (0..n)
                .map(|j| {
                    let lo = j as f64 / n as f64;
                    ((beta - lo).clamp(0.0, 1.0 / n as f64) / beta) as f32
                })
                .collect(),
        }
    }
}

impl fmt::Display for Risk {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Risk::Mean => f.write_str("mean"),
            Risk::Cvar { beta } => write!(f, "cvar:{beta}"),
        }
    }
}

impl FromStr for Risk {
    type Err = Error;
    /// `mean` or `cvar:β` (e.g. `cvar:0.15`).
    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim().to_ascii_lowercase();
        let risk = if s == "mean" {
            Risk::Mean
        } else if let Some(b) = s.strip_prefix("cvar:") {
            let beta = b
                .parse::<f64>()
                .map_err(|_| Error::config("beta", b, "a number in (0, 1]"))?;
            Risk::Cvar { beta }
        } else {
            return Err(Error::UnknownName {
                what: "risk measure",
                got: s,
                allowed: "mean, cvar:β with β in (0, 1]".into(),
            });
        };
        risk.validate()?;
        Ok(risk)
    }
}

/// A greedy policy over one network per agent, acting on many observations at once.
#[derive(Debug, Clone)]
pub struct Policy {
    /// The networks' shape.
    config: QNetConfig,
    /// Per agent, per layer (weight, bias) on the host: the forward pass runs on these.
    params: Vec<Vec<(Vec<f32>, Vec<f32>)>>,
    risk: Risk,
    weights: Vec<f32>,
    device: Device,
}

impl Policy {
    /// A policy acting with (a host copy of the parameters of) `nets`.
    pub fn new(nets: &AgentNets, risk: Risk) -> Result<Self> {
        risk.validate()?;
        let device = Device::flex();
        let config = nets.config();
        let weights = risk.quantile_weights(config.quantiles);
        let widths = config.layer_widths();
        // (a layer without bias — never built by this crate — acts as one with zero bias)
        let params = nets
            .nets
            .iter()
            .map(|q| {
                q.parameters()
                    .into_iter()
                    .zip(&widths[1..])
                    .map(|((w, b), &out)| (w, if b.is_empty() { vec![0.0; out] } else { b }))
                    .collect()
            })
            .collect();
        Ok(Self {
            config,
            params,
            risk,
            weights,
            device,
        })
    }

    /// The risk measure.
    pub fn risk(&self) -> Risk {
        self.risk
    }

    /// Number of agents.
    pub fn agents(&self) -> usize {
        self.params.len()
    }

    /// The value the policy ranks actions by, for agent `agent` on `obs` `(B, obs_dim)`:
    /// `(B, A)`.
    pub fn action_values(&self, agent: usize, obs: Tensor<2>) -> Tensor<2> {
        let [b, _] = obs.dims();
        let obs = obs.into_data().convert::<f32>();
        let z = self.forward(agent, obs.as_slice::<f32>().expect("f32 after convert"), b);
        let a = self.config.num_actions;
        let v = self.rank_values(&z, b, a);
        Tensor::from_data(TensorData::new(v, [b, a]), &self.device)
    }

    /// Risk values `(B·A)` from quantiles laid out `(B, N, A)`, on the host: the per-(row,
    /// action) sort CVaR needs is of N = 8 values, far cheaper here than as a
    /// tensor sort over a strided axis (which cost more than the network's forward pass).
    fn rank_values(&self, z: &[f32], b: usize, a: usize) -> Vec<f32> {
        let n = z.len() / (b * a);
        let w = &self.weights;
        let sort = n > 1 && matches!(self.risk, Risk::Cvar { .. });
        let mut out = vec![0f32; b * a];
        let mut q = vec![0f32; n];
        for r in 0..b {
            for k in 0..a {
                for (j, qj) in q.iter_mut().enumerate() {
                    *qj = z[(r * n + j) * a + k];
                }
                if sort {
                    // quantile estimates need not be monotone in j; CVaR is over the sorted ones
                    q.sort_unstable_by(f32::total_cmp);
                }
                out[r * a + k] = q.iter().zip(w).map(|(x, wj)| x * wj).sum();
            }
        }
        out
    }

    /// Greedy actions for `n` joint observations laid out `[row][agent][obs_dim]` (as
    /// [`Transitions::obs`](uav_env::Transitions)). Returns `n × agents` actions, row-major.
    /// Ties go to the lowest action index.
    pub fn act(&self, obs: &[f32], n: usize) -> Result<Vec<u32>> {
        let agents = self.agents();
        let od = self.config.obs_dim;
        if obs.len() != n * agents * od {
            return Err(Error::shape(
                "observations",
                format!("{} values", obs.len()),
                format!(
                    "{} = {n} rows × {agents} agents × obs_dim {od}",
                    n * agents * od
                ),
            ));
        }
        let mut out = vec![0u32; n * agents];
        if n == 0 {
            return Ok(out);
        }
        for i in 0..agents {
            let mut o = Vec::with_capacity(n * od);
            for r in 0..n {
                let s = (r * agents + i) * od;
                o.extend_from_slice(&obs[s..s + od]);
            }
            let z = self.forward(i, &o, n); // (n, N, A)
            let a = self.config.num_actions;
            let v = self.rank_values(&z, n, a);
            for r in 0..n {
                // first maximum wins ties, as torch.argmax / numpy.argmax
                let row = &v[r * a..(r + 1) * a];
                let mut best = 0;
                for k in 1..a {
                    if row[k] > row[best] {
                        best = k;
                    }
                }
                out[r * agents + i] = best as u32;
            }
        }
        Ok(out)
    }

    /// Agent `agent`'s network on `rows` observations (row-major), on the host: the
    /// `(rows, N, A)` outputs, flattened. The same sums as [`QNet::forward`](crate::QNet::forward).
    fn forward(&self, agent: usize, obs: &[f32], rows: usize) -> Vec<f32> {
        let layers: Vec<Layer> = self.params[agent]
            .iter()
            .map(|(w, b)| Layer {
                weight: w,
                bias: b,
                fan_in: w.len() / b.len(),
                fan_out: b.len(),
            })
            .collect();
        let mut outs = Vec::new();
        mlp_forward(&layers, obs, rows, &mut outs);
        outs.pop().expect("at least one layer")
    }
}
