//! The reproduction as a plan of deterministic jobs (`plan.json`): the job graph, its
//! cost model ([`estimate`]) and its checks. The executor is [`crate::executor`].
//!
//! A [`Plan`] is the whole reproduction of a config as a job graph. Each job covers one
//! unit of work whose outputs depend on its inputs only:
//!
//! | kind | id | does | writes |
//! |---|---|---|---|
//! | [`JobKind::CollectTask`] | `collect/train-003`, `collect/lambda-100/test-000` | one task's dataset | `data/train/train-003.mcap` |
//! | [`JobKind::CollectManifest`] | `collect/manifest`, `collect/lambda-100/manifest` | checks every task file, records its SHA-256, writes the manifest last | `data/tasks.json`, `data/stage.json` |
//! | [`JobKind::MetaTrain`] | `meta/m-ctde-cqr/seed-1`, `meta/tasks-2/m-ctde-cqr/seed-0` | one MAML meta-training seed | `runs/m-ctde-cqr/seed-1/` |
//! | [`JobKind::Eval`] | `eval/main/i-cqr/seed-0`, `eval/lambda-100/ctde-cqr/seed-1` | fine-tune + episodes of one (algorithm, task set, seed) on every test task | `eval/main/i-cqr/seed-0/rows.json` |
//! | [`JobKind::Report`] | `report` | merges each evaluation's seeds, Table I, figures, report | `table1.csv`, `report.md`, … |
//!
//! For each job the plan gives its typed spec ([`JobSpec`]: everything the job needs,
//! resolved, so a job runs without rebuilding the plan), its inputs, outputs, dependencies
//! (ids), an estimated cost in seconds ([`estimate`]), its priority (the longest chain of
//! estimated costs from it to the end: ready jobs run highest first, whichever executor
//! runs them) and the cores it uses (`num_cpus`, 1: every job is single-threaded). Paths
//! are relative to the plan's directory (the reproduction's output), so a plan runs
//! anywhere that directory is mounted.
//!
//! A job is idempotent: it is skipped when its outputs are finished and verified (a
//! dataset reads back with the plan's settings; otherwise its `stage.json` marker holds
//! its settings and the SHA-256 of every output, and both must match), and every file is
//! written atomically, so a job killed at any point and run again gives the same bytes.
//! Every seed of a job derives from the plan's config and the job's own indices, never
//! from which process or machine runs it or in which order: the same plan run by
//! [`crate::executor::Executor::run_all`] (`mcqr-cli reproduce`), job by job (`mcqr-cli job`) in any order
//! the dependencies allow, or on a Ray cluster gives byte-identical datasets, metrics and
//! tables.
//!
//! `plan.json` records the crate version, the config with its SHA-256 and the SHA-256 of
//! its collections and jobs; a plan of another version, an edited config or edited jobs
//! is refused, and so is one whose jobs would read or write outside its directory
//! ([`Plan::load`]).

mod build;
pub mod estimate;
mod graph;

pub use crate::job::PLAN_FILE;
pub use crate::spec::{JobKind, JobSpec};
pub use build::register_analysis;
pub use graph::{Job, PLAN_FORMAT, PLAN_VERSION, Plan};
