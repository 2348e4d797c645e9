//! The plan's values: its jobs and the job graph of a config (`plan.json`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::collect::Collection;
use crate::config::ExperimentConfig;
use crate::pipeline::Layout;
use crate::spec::{JobKind, JobSpec};

/// `format` of `plan.json`.
pub const PLAN_FORMAT: &str = "mcqr-plan";
/// Version of the `plan.json` layout (2: typed job specs).
pub const PLAN_VERSION: u32 = 2;

/// One job of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Stable, human-readable id (`collect/train-003`, `meta/m-ctde-cqr/seed-1`,
    /// `eval/main/i-cqr/seed-0`, `report`).
    pub id: String,
    /// Its name in the log.
    pub label: String,
    /// Files and directories it reads (relative to the plan's directory, or absolute).
    pub inputs: Vec<PathBuf>,
    /// Files and directories it writes (its spec's outputs).
    pub outputs: Vec<PathBuf>,
    /// Ids of the jobs that must finish first.
    pub deps: Vec<String>,
    /// Estimated seconds on one core of the reference machine ([`estimate`](super::estimate)).
    pub cost_s: f64,
    /// Its cost plus the longest chain of its dependents' costs: among ready jobs, the
    /// highest runs first.
    pub priority_s: f64,
    /// Cores it uses.
    pub num_cpus: usize,
    /// What it runs.
    pub spec: JobSpec,
}

impl Job {
    /// What it does.
    pub fn kind(&self) -> JobKind {
        self.spec.kind()
    }
}

/// The reproduction of a config as a job graph (`plan.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`PLAN_FORMAT`].
    pub format: String,
    /// [`PLAN_VERSION`].
    pub version: u32,
    /// Version of the crate that built it; a job runs only under the same version.
    pub crate_version: String,
    /// SHA-256 of the config's TOML ([`ExperimentConfig::to_toml`]).
    pub config_sha256: String,
    /// The resolved config.
    pub config: ExperimentConfig,
    /// Extra Table I rows files (absolute paths), read by the report.
    pub extra_rows: Vec<PathBuf>,
    /// Where the stages live, relative to the plan's directory unless absolute.
    pub layout: Layout,
    /// The collections its collection jobs name by index.
    pub collections: Vec<Collection>,
    /// The jobs, dependencies before dependents.
    pub jobs: Vec<Job>,
    /// SHA-256 of the JSON of `collections` and `jobs` (an edited job is refused).
    pub jobs_sha256: String,
    /// The analysis plan registered for the run: the text of its `analysis.toml`, written
    /// before any stage runs ([`register_analysis`](super::register_analysis)); the report judges under it.
    pub analysis: String,
    /// SHA-256 of `analysis` (an edited plan is refused).
    pub analysis_sha256: String,
}
