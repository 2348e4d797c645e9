//! `cqr-learn`: the offline distributional multi-agent learners of Eldeeb & Alves on burn
//! (Flex CPU backend): Q-networks, the DQN / CQL / QR-DQN / CQR losses, independent or CTDE
//! through a VDN mixer, an offline trainer, the online DQN behaviour policy, greedy and
//! CVaR policies, and checkpoints.
//!
//! ```no_run
//! use cqr_learn::{Algorithm, Learner, LearnerConfig, Policy, Risk};
//! # fn data() -> uav_env::Transitions { unimplemented!() }
//! let data: uav_env::Transitions = data(); // an offline dataset split
//! let cfg = LearnerConfig::paper(Algorithm::CtdeCqr, data.agents, data.obs_dim, 55);
//! let mut learner = Learner::new(cfg)?;
//! for epoch in learner.fit(&data, 20)? {
//!     println!("loss {:?}", epoch.loss);
//! }
//! let policy = Policy::new(learner.online(), Risk::Cvar { beta: 0.15 })?;
//! let actions = policy.act(&data.obs[..data.agents * data.obs_dim], 1)?;
//! # Ok::<(), cqr_learn::Error>(())
//! ```
//!
//! # Paper equations → items
//!
//! Doc comments cite the paper's equations by their LaTeX label (its printed numbers shift
//! between versions). Where docs/design.md fixes a reading, the item says which.
//!
//! | label | what | implemented by |
//! |---|---|---|
//! | `bellman_error` | DQN TD loss | [`loss::DqnLoss`] ([`reference::bellman_target`], [`reference::greedy_next`]) |
//! | `Ind_CQL_MARL` | independent CQL | [`loss::CqlLoss`] + the conservative term ([`reference::conservative_term`]) under [`Mixer::Independent`] |
//! | `value_dec_eq` | VDN value decomposition | [`Mixer::Vdn`] ([`reference::mix`]) |
//! | `Ind_DQN_CTDE` | CTDE DQN | [`loss::DqnLoss`] under [`Mixer::Vdn`] |
//! | `Ind_CQL_CTDE` | CTDE CQL | [`loss::CqlLoss`] under [`Mixer::Vdn`] |
//! | `QRDQN_eq` | QR-DQN loss | [`loss::QuantileHuberLoss`] ([`loss::QuantileReduction`], [`LossConvention`]) |
//! | `quantile_loss` | quantile Huber ζ_τ | [`loss::QuantileHuberLoss`] ([`reference::quantile_huber`]; sign typo fixed) |
//! | `maml_1` | MAML inner update | [`maml::adapt`], [`maml::task_meta_gradient`] |
//! | `maml_2` | MAML outer update | [`MetaLearner::meta_epoch`] |
//! | `Ind_CQR_revised` | independent CQR | [`loss::CqrLoss`] under [`Mixer::Independent`] |
//! | `CTDE_CQR` | CTDE CQR | [`loss::CqrLoss`] under [`Mixer::Vdn`] |
//! | `task_update` | per-task inner step on the support set | [`maml::task_meta_gradient_on_sets`] ([`MetaBudget::WholeSet`]) |
//! | `meta_optimization` | outer step on the query sets | [`MetaLearner::meta_epoch`], [`maml::hessian_vector_product`] (second order) |
//! | `Meta_off_Alg` | Algorithm 1 (M-I-CQR, M-CTDE-CQR) | [`MetaLearner`], [`meta_train`] ([`MetaConfig`], [`MetaBudget`]) |

pub mod algorithm;
pub mod batch;
pub mod checkpoint;
mod device;
pub mod error;
mod host_step;
pub mod loss;
pub mod maml;
pub mod matmul;
pub mod online;
pub mod optim;
pub mod params;
pub mod policy;
#[cfg(test)]
mod primitive_bits;
pub mod qnet;
pub mod reference;
mod simd;
pub mod trainer;

pub use algorithm::Algorithm;
pub use batch::{Batch, check_dataset, shuffled_batches};
pub use checkpoint::{Checkpoint, CheckpointHeader, load_nets, save_nets};
pub use error::{Error, Result};
pub use loss::{
    LossConfig, LossConvention, LossKind, LossSettings, LossValues, Mixer, OfflineLoss,
    TauWeighting, TdLoss,
};
pub use maml::{
    MetaBudget, MetaConfig, MetaGradMode, MetaLearner, MultiTaskLearner, OuterLoss, RunOptions,
    TaskData, TrainConfig, meta_train, train,
};
pub use matmul::thread_flops;
pub use online::{BehaviourRun, EpisodeReport, OnlineDqnConfig, record_behaviour, train_behaviour};
pub use optim::{OptimConfig, Optimiser, clip_global_norm, detached, polyak_update};
pub use params::axpy;
pub use policy::{Policy, Risk};
pub use qnet::{AgentNets, QNet, QNetConfig};
pub use trainer::{
    AdamScope, EpochStats, Learner, LearnerConfig, StepStats, release_autodiff_records,
    train_device,
};
