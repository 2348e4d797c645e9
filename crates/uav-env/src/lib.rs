//! `uav-env`: the UAV-assisted IoT network of Eldeeb & Alves ("Meta-Offline and
//! Distributional Multi-Agent RL for Risk-Aware Decision-Making"), exact to the authors'
//! published environment, seeded, and fast.
//!
//! I UAVs fly over an L×L grid of cells and each step schedules one of D ground devices,
//! trading the devices' Age of Information (AoI) against their transmit power, while a
//! risky no-fly region fines UAVs that enter it with probability `p_risk`.
//!
//! ```
//! use uav_env::{Env, EnvConfig, TaskDistribution};
//!
//! let cfg = EnvConfig::paper();
//! let task = TaskDistribution::new(&cfg).sample(7);
//! let mut env = Env::new(cfg.clone(), task).unwrap();
//! env.reset(42);
//! let mut ret = 0.0;
//! loop {
//!     // Both UAVs hover and schedule device 0.
//!     let step = env.step(&[0, 0]).unwrap();
//!     ret += step.reward;
//!     if step.done { break; }
//! }
//! assert!(ret < 0.0);
//! let obs = env.observations(); // 2 UAVs × (x, y, A_1..A_10)
//! assert_eq!(obs.len(), 2 * cfg.obs_dim());
//! ```
//!
//! Beside the env: [`dataset`] (self-describing MCAP datasets, design §3), [`manifest`]
//! (a collection's verified `tasks.json`), [`protocol`] (the meta-test's job seeds, score
//! rows and rows files, design §5), [`Metric`] (the one definition of every reported
//! statistic, design §2) and [`write_atomic`] (the project's atomic file write).
//!
//! No ML or Python dependency: the learner (`cqr-learn`) and the Python module
//! (`mcqr_env`) build on this crate.

mod atomic;
mod batch;
pub mod collection;
mod config;
pub mod dataset;
mod env;
mod error;
mod kernel;
pub mod lock;
pub mod manifest;
mod metrics;
pub mod paths;
mod policy;
pub mod portable;
pub mod protocol;
mod rng;
mod step;
mod task;
pub mod textfile;
mod transitions;

pub use atomic::{remove_stale_temps, temp_path, write_atomic, write_atomic_with};
pub use batch::BatchEnv;
pub use collection::{Collection, GenericEntry, GenericManifest};
pub use config::{EnvConfig, Fading};
pub use dataset::{
    Behaviour, Dataset, DatasetError, DatasetMeta, DatasetShape, SplitSizes, SplitStats,
};
pub use env::{DIRECTIONS, Env, EnvState, Step, StepInfo, decode_action, encode_action};
pub use error::{Error, Result};
pub use manifest::{Manifest, ManifestEntry, TestTasks};
pub use metrics::{
    EvalMetrics, Metric, RETURN_SCALE, ScoreKey, Scores, UavMetrics, cvar, dbm, evaluate, mean,
};
pub use policy::{Baseline, DetPolicy, Policy, RandomPolicy};
pub use protocol::{
    BASELINES, EVALUATED, JobSeeds, LEARNERS, RowsFile, ScoreRow, job_seeds, score_policy,
};
pub use rng::{EnvRng, fnv1a64, splitmix64};
pub use task::{Task, TaskDistribution, TaskList};
pub use transitions::Transitions;
