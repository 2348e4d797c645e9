//! `mcqr-exp`: the M-CQR experiment as a library, laid out like the paper's §IV.
//!
//! | step | module |
//! |---|---|
//! | settings of a run (TOML; the presets) | [`config`] |
//! | collect the offline datasets | [`collect`] |
//! | meta-train (MAML over the offline loss) | [`meta_train`] (on [`cqr_learn::meta_train`]) |
//! | one training run as a front end asks for it | [`training`] |
//! | settings that would have no effect given the others | [`no_effect`] |
//! | meta-test: fine-tune on unseen tasks, greedy episodes | [`meta_test`], [`finetune`] |
//! | the paper as written or the authors' code as run | [`profile`] |
//! | statistics and verdicts (design §5.1) | [`stats`] |
//! | Table I, claims, figures, report | [`report`] |
//! | a config as the typed specs of its jobs | [`pipeline`], [`spec`] |
//! | what every job is: outputs, key, finished, run; the stage markers | [`job`] |
//! | the reproduction as a plan of deterministic jobs (`plan.json`), its cost model | [`plan`] |
//! | the local executor of a plan (`reproduce`, `job`) | [`executor`] |
//! | single-factor ablation of the claims (design §5.2) | [`ablation`] |
//!
//! The library never prints: progress goes through [`hooks::Progress`], which the CLI
//! implements with progress bars. Every file goes through one atomic write
//! ([`io::write_atomic`]) and every pool of threads is [`parallel::parallel_try_map`] or
//! [`parallel::parallel_dag`], whose results do not depend on the thread count.
//!
//! ```no_run
//! use mcqr_exp::{config::ExperimentConfig, executor::reproduce, hooks::Quiet};
//! let cfg = ExperimentConfig::preset("tiny")?;
//! let res = reproduce(&cfg, std::path::Path::new("out"), 2, &[], &Quiet)?;
//! println!("{} rows of Table I", res.main.len());
//! # Ok::<(), anyhow::Error>(())
//! ```

pub mod ablation;
pub mod collect;
pub mod config;
pub mod cost;
pub mod design;
pub mod executor;
pub mod finetune;
pub mod hooks;
pub mod io;
pub mod job;
pub mod learner_checks;
pub mod memory;
pub mod meta_test;
pub mod meta_train;
pub mod no_effect;
pub mod parallel;
pub mod pipeline;
pub mod plan;
pub mod profile;
pub mod report;
pub mod setting;
pub mod spec;
pub mod stats;
pub mod training;
