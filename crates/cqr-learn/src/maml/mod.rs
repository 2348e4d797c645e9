//! MAML over the offline losses (design §4.1, the paper's Algorithm 1) and the plain
//! multi-task trainer of the non-meta algorithms, with the run plumbing both share.
//!
//! One meta-epoch (Algorithm 1, paper `Meta_off_Alg`; the default `whole-set`
//! [`MetaBudget`], one outer step):
//!
//! ```text
//! T ← stop-gradient(θ)                                  Bellman targets of this epoch
//! sample U of the train tasks (seeded, without replacement)
//! for each sampled task u:
//!     θ′_u ← θ − η₁∇L_support(θ)       k inner SGD steps, each on the whole support set
//!     g_u  ← ∇_θ L_query(θ′_u)          on the whole query set; first-order, or
//!                                       second-order via FD Hessian-vector products
//! g ← mean_u g_u
//! θ ← Adam(θ, clip_global(g), η₂)
//! ```
//!
//! The other budgets change only which data each L is on and how many outer steps an epoch
//! takes; see [`MetaBudget`].
//!
//! The pieces: [`param_vec`] (vectors in parameter space and fast weights that keep the
//! parameter ids), [`meta_grad`] (one task's meta-gradient), [`MetaLearner`] (the epoch
//! above), [`MultiTaskLearner`] (the non-meta algorithms over all train tasks) and
//! [`run`] (config, checkpoints, `metrics.jsonl`, resume): [`meta_train`] and [`train`] are
//! the library entry points of `mcqr-cli meta-train` and `mcqr-cli train`.
//!
//! ```no_run
//! use cqr_learn::maml::{MetaConfig, RunOptions, TaskData, meta_train};
//! use cqr_learn::Algorithm;
//! # fn tasks() -> Vec<TaskData> { unimplemented!() }
//! let tasks: Vec<TaskData> = tasks(); // support + query split of every train task
//! let cfg = MetaConfig::paper(Algorithm::MCtdeCqr, 2, 12, 55);
//! let summary = meta_train(&cfg, &tasks, &RunOptions::new("runs/m-ctde-cqr"), &mut ())?;
//! println!("best query loss {} at epoch {}", summary.best_query_loss, summary.best_epoch);
//! # Ok::<(), cqr_learn::Error>(())
//! ```

mod config;
pub mod meta_grad;
mod meta_learner;
mod multitask;
mod options;
pub mod param_vec;
pub mod run;
mod run_dir;
mod state;

pub use config::{MAX_INNER_STEPS, MAX_TASKS_PER_EPOCH, MetaConfig, TaskData};
pub(crate) use config::{add_values, check_tasks};
pub use meta_grad::{
    MetaGradSpec, TaskGradient, adapt, grad_vec, hessian_vector_product, maml_objective,
    set_grad_vec, task_meta_gradient, task_meta_gradient_on_sets,
};
pub use meta_learner::{
    DIVERGED_ADAPTED, DIVERGED_META_GRADIENT, DIVERGED_THETA_LOSS, MetaEpochStats, MetaLearner,
    TaskDraw,
};
pub use multitask::{MultiTaskLearner, TrainConfig};
pub use options::{MetaBudget, MetaGradMode, OuterLoss};
pub use param_vec::{ParamVec, shifted};
pub use run::{
    EpochMetrics, RunHooks, RunOptions, RunState, RunStatus, RunSummary, meta_train, train,
};
