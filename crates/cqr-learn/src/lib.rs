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

pub mod algorithm;
pub mod batch;
pub mod checkpoint;
pub mod error;
mod host_step;
pub mod loss;
pub mod maml;
pub mod online;
pub mod optim;
pub mod params;
pub mod policy;
pub mod qnet;
pub mod trainer;

pub use algorithm::Algorithm;
pub use batch::{Batch, check_dataset, shuffled_batches};
pub use checkpoint::{Checkpoint, CheckpointHeader, load_nets, save_nets};
pub use error::{Error, Result};
pub use loss::{
    AgentQuantiles, LossConfig, LossConvention, LossKind, LossParts, LossValues, Mixer,
    OfflineLoss, TauWeighting, TdLoss,
};
pub use maml::{
    MetaBudget, MetaConfig, MetaGradMode, MetaLearner, MultiTaskLearner, RunOptions, TaskData,
    TrainConfig, meta_train, train,
};
pub use online::{BehaviourRun, EpisodeReport, OnlineDqnConfig, train_behaviour};
pub use optim::{OptimConfig, Optimiser, clip_global_norm, detached, polyak_update};
pub use params::axpy;
pub use policy::{Policy, Risk};
pub use qnet::{AgentNets, QNet, QNetConfig};
pub use trainer::{
    EpochStats, Learner, LearnerConfig, StepStats, gradients_at, loss_at, train_device,
};
