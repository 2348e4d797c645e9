//! The episode side of the meta-test protocol (design §5), below any learner: which seeds a
//! (test task, seed) job uses, how one evaluation becomes a [`ScoreRow`], and the rows
//! file other tools (Python baselines) hand to the report.
//!
//! `mcqr-cli eval` and [`score_policy`] derive every job's seeds with [`job_seeds`], so a
//! policy scored here — a baseline, or a Python policy through `mcqr_env.score_policy` —
//! meets exactly the episodes the learners of Table I meet, and its rows pair with theirs
//! (design §5.1: the unit of a comparison is a (task, seed) pair).
//!
//! ```
//! use uav_env::protocol::{job_seeds, score_policy};
//! use uav_env::{Baseline, EnvConfig, TaskDistribution};
//!
//! let cfg = EnvConfig::paper();
//! let tasks: Vec<_> = TaskDistribution::new(&cfg)
//!     .sample_n(2, 5)
//!     .into_iter()
//!     .enumerate()
//!     .map(|(k, t)| (format!("test-{k:03}"), t))
//!     .collect();
//! let rows = score_policy(
//!     &cfg,
//!     &tasks,
//!     |k, _seed, train_seed| Ok(Baseline::Det.build(&cfg, &tasks[k].1, train_seed)?),
//!     "det",
//!     4,    // episodes
//!     2,    // seeds
//!     0,    // base seed
//!     0.15, // CVaR level
//! )
//! .unwrap();
//! assert_eq!(rows.len(), 4); // tasks × seeds, ordered by task, then seed
//! assert_eq!((rows[1].task.as_str(), rows[1].seed), ("test-000", 1));
//! assert_ne!(job_seeds(0, 0, 0), job_seeds(0, 0, 1));
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;
use crate::error::{Error, Result};
use crate::metrics::{EvalMetrics, Metric, RETURN_SCALE, Scores, cvar, evaluate};
use crate::policy::Policy;
use crate::rng::{EnvRng, splitmix64};
use crate::task::Task;

/// The labels of the report's own evaluations, in Table I order: the two baselines, then
/// the paper's ten learners. The one list the config check, the learners' names and the
/// scoring of outside policies read.
pub const EVALUATED: [&str; 12] = [
    "rw",
    "det",
    "i-dqn",
    "ctde-dqn",
    "i-cql",
    "ctde-cql",
    "i-cqr",
    "ctde-cqr",
    "m-i-cql",
    "m-ctde-cql",
    "m-i-cqr",
    "m-ctde-cqr",
];

/// The ten learners' labels ([`EVALUATED`] without the two baselines), in the paper's order.
pub const LEARNERS: &[&str] = EVALUATED.split_at(2).1;

/// The two baselines' labels ([`EVALUATED`] without the learners).
pub const BASELINES: &[&str] = EVALUATED.split_at(2).0;

/// Salts of every seed the experiment derives from its base seed, in one place. A derived
/// seed is `splitmix64(base ^ SALT ^ …)`; a salt is ASCII of its purpose, so two purposes
/// never share a stream.
pub mod salt {
    /// `"eval"`: the (test task, seed) jobs of the meta-test, [`super::job_seeds`]:
    /// `splitmix64(base ^ EVAL_JOB ^ (seed << 32) ^ task)`.
    pub const EVAL_JOB: u64 = 0x6576_616c_0000_0000;
    /// `"train"`, 1: sampling the train tasks of a collection,
    /// `splitmix64(base ^ TRAIN_TASKS)`.
    pub const TRAIN_TASKS: u64 = 0x7472_6169_6e00_0001;
    /// `"test"`, 2: sampling the test tasks of a collection, `splitmix64(base ^ TEST_TASKS)`.
    pub const TEST_TASKS: u64 = 0x7465_7374_0000_0002;
    /// `"train"`, 3: train task k's collection seed,
    /// `EnvRng::stream(splitmix64(base ^ TRAIN_DATA), k).next_u64()`.
    pub const TRAIN_DATA: u64 = 0x7472_6169_6e00_0003;
    /// `"test"`, 4: test task k's collection seed (as [`TRAIN_DATA`]).
    pub const TEST_DATA: u64 = 0x7465_7374_0000_0004;
    /// `"meta"`: the learner seed of a meta-training run,
    /// `splitmix64(base ^ META_TRAIN ^ (seed << 16) ^ train_tasks)`.
    pub const META_TRAIN: u64 = 0x6d65_7461;
    /// `"target"`, 5: the independent random target network of a fine-tune from a random
    /// init (`meta_test.finetune_target = "independent"`), `splitmix64(train ^
    /// FINETUNE_TARGET)` with `train` the job's [`super::JobSeeds::train`].
    pub const FINETUNE_TARGET: u64 = 0x7461_7267_6574_0005;
    /// `"seedtask"`: the collection seed of seed s's own train tasks (`meta.train_tasks =
    /// "per-seed"`), `splitmix64(base ^ SEED_TRAIN_TASKS ^ (s << 16))`; its tasks and their
    /// datasets are then drawn as any collection's, with [`TRAIN_TASKS`] and [`TRAIN_DATA`].
    pub const SEED_TRAIN_TASKS: u64 = 0x7365_6564_7461_736b;
}

/// The collection seed of seed `seed`'s own train tasks under a base seed `base`
/// ([`salt::SEED_TRAIN_TASKS`]).
pub fn seed_train_collection_seed(base: u64, seed: usize) -> u64 {
    splitmix64(base ^ salt::SEED_TRAIN_TASKS ^ ((seed as u64) << 16))
}

/// The two seeds of one (test task, seed) job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct JobSeeds {
    /// Seeds what the job trains or builds: fine-tune shuffles and random inits of a
    /// learner, a random baseline's action stream.
    pub train: u64,
    /// Seeds the greedy episodes ([`evaluate`]'s `seed`): the same for every algorithm.
    pub episodes: u64,
}

/// The seeds of job (`task`, `seed`) under base seed `base`, from the indices only (so
/// results do not depend on the order or the thread jobs run on).
pub fn job_seeds(base: u64, task: usize, seed: usize) -> JobSeeds {
    let root = splitmix64(base ^ salt::EVAL_JOB ^ ((seed as u64) << 32) ^ task as u64);
    let mut r = EnvRng::seed_from(root);
    let train = r.next_u64();
    let episodes = r.next_u64();
    JobSeeds { train, episodes }
}

/// One evaluation of one policy: one test task, one seed, one fine-tune epoch. The rows of
/// `mcqr-cli eval` (`metrics.json`) and of a rows file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreRow {
    /// Algorithm label (`M-CTDE-CQR`, `RW`, `det`, a Python baseline's name).
    pub algo: String,
    /// Test task name (`test-003`).
    pub task: String,
    /// Index of the task in the collection's test list.
    pub task_index: usize,
    /// λ of the task.
    pub lambda: f64,
    /// Seed index 0..seeds.
    pub seed: usize,
    /// Fine-tune epochs done before this evaluation (0 = the initialisation).
    pub epoch: usize,
    /// Mean total loss of that epoch (none for epoch 0 and baselines).
    pub loss: Option<f64>,
    /// Its scores (in files, their fields at this place).
    #[serde(flatten)]
    pub scores: Scores,
}

impl ScoreRow {
    /// The row of evaluation `m` of `algo` on test task `task_index` (`task_name`, λ
    /// `lambda`), seed `seed`, after `epoch` fine-tune epochs of mean loss `loss`.
    #[allow(clippy::too_many_arguments)]
    pub fn from_metrics(
        algo: &str,
        task_name: &str,
        task_index: usize,
        lambda: f64,
        seed: usize,
        epoch: usize,
        loss: Option<f64>,
        m: &EvalMetrics,
    ) -> Self {
        ScoreRow {
            algo: algo.to_string(),
            task: task_name.to_string(),
            task_index,
            lambda,
            seed,
            epoch,
            loss,
            scores: m.scores,
        }
    }

    /// Checks the values against what they claim to be, naming the first field that is
    /// not: every metric finite; a return and its CVaR ≤ 0 (every reward is −P − Σ δ A ≤ 0);
    /// the CVaR (the mean of the worst episodes) ≤ the mean return; the normalised values
    /// the raw ones ÷ [`RETURN_SCALE`]; the violation share in 0..=100 %; transmissions per
    /// UAV-step in 0..=1; the mean AoI ≥ 1 (an age counts from 1). A row that fails was
    /// not written by an evaluation: it is edited or damaged.
    pub fn check_values(&self) -> std::result::Result<(), String> {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let scores = Scores::KEYS.iter().map(|k| k.key).zip(self.scores.values());
        let mut finite = [("lambda", Some(self.lambda)), ("loss", self.loss)]
            .into_iter()
            .chain(scores);
        if let Some((k, Some(v))) = finite.find(|(_, v)| v.is_some_and(|v| !v.is_finite())) {
            return Err(format!("`{k}` = {v}: not a finite number"));
        }
        let r = self.scores.mean_return;
        let checks = [
            (
                "mean_return",
                r,
                r <= 0.0,
                "a return is ≤ 0: every reward is −P − Σ δ A",
            ),
            (
                "cvar",
                self.scores.cvar,
                self.scores.cvar <= r + 1e-9 * r.abs().max(1.0),
                "the CVaR, a mean of the worst episodes, is ≤ the mean return",
            ),
            (
                "normalized_return",
                self.scores.normalized_return,
                close(self.scores.normalized_return, r / RETURN_SCALE),
                "normalized_return is mean_return / 1000",
            ),
            (
                "normalized_cvar",
                self.scores.normalized_cvar,
                close(self.scores.normalized_cvar, self.scores.cvar / RETURN_SCALE),
                "normalized_cvar is cvar / 1000",
            ),
            (
                "violation_pct",
                self.scores.violation_pct,
                (0.0..=100.0).contains(&self.scores.violation_pct),
                "a share in 0..=100 %",
            ),
            (
                "tx_per_step",
                self.scores.tx_per_step,
                (0.0..=1.0).contains(&self.scores.tx_per_step),
                "a share in 0..=1",
            ),
            (
                "aoi",
                self.scores.aoi,
                self.scores.aoi >= 1.0,
                "a mean age is ≥ 1",
            ),
        ];
        match checks.iter().find(|c| !c.2) {
            Some((k, v, _, why)) => Err(format!(
                "`{k}` = {v}: not a value an evaluation writes ({why})"
            )),
            None => Ok(()),
        }
    }

    /// `metric` of this row (`None` for a power reading without transmissions).
    pub fn metric(&self, metric: Metric) -> Option<f64> {
        metric.in_scores(&self.scores)
    }
}

/// Scores a policy that needs no fine-tuning on every (task, seed) unit: for task k and
/// seed s, `policy_for(k, s, job_seeds(base_seed, k, s).train)` builds the policy, which
/// then runs `episodes` greedy episodes seeded `job_seeds(..).episodes` ([`evaluate`]).
/// Returns one epoch-0 row per unit, ordered by task, then seed.
///
/// `tasks` are (name, task) pairs in the collection's test order (index = `task_index`).
#[allow(clippy::too_many_arguments)]
pub fn score_policy<'p>(
    cfg: &EnvConfig,
    tasks: &[(String, Task)],
    mut policy_for: impl FnMut(usize, usize, u64) -> Result<Box<dyn Policy + 'p>>,
    algo: &str,
    episodes: usize,
    seeds: usize,
    base_seed: u64,
    alpha: f64,
) -> Result<Vec<ScoreRow>> {
    if seeds == 0 {
        return Err(Error::config("seeds", 0, "must be ≥ 1"));
    }
    if episodes == 0 {
        return Err(Error::config("episodes", 0, "must be ≥ 1"));
    }
    if tasks.is_empty() {
        return Err(Error::config(
            "tasks",
            0,
            "at least one test task is needed",
        ));
    }
    cvar(&[0.0], alpha)?;
    cfg.validate()?;
    let mut rows = Vec::with_capacity(tasks.len() * seeds);
    for (k, (name, task)) in tasks.iter().enumerate() {
        task.validate(cfg)?;
        for s in 0..seeds {
            let js = job_seeds(base_seed, k, s);
            let mut policy = policy_for(k, s, js.train)?;
            let m = evaluate(cfg, task, policy.as_mut(), episodes, js.episodes, alpha)?;
            rows.push(ScoreRow::from_metrics(
                algo,
                name,
                k,
                task.lambda,
                s,
                0,
                None,
                &m,
            ));
        }
    }
    Ok(rows)
}

/// `format` of a rows file.
pub const ROWS_FORMAT: &str = "mcqr-score-rows";
/// `version` of the rows files this build writes and reads.
pub const ROWS_VERSION: u32 = 1;

/// A rows file: the scores of one policy on a collection's test tasks, for the report
/// (`mcqr-cli … --extra-rows FILE`). JSON:
/// `{"format": "mcqr-score-rows", "version": 1, "algo": …, "data_manifest_sha256": …,
/// "rows": [ScoreRow, …]}`; `data_manifest_sha256` is the SHA-256 of the collection's
/// `tasks.json`, so rows are never paired with another collection's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowsFile {
    /// Always [`ROWS_FORMAT`].
    pub format: String,
    /// Always [`ROWS_VERSION`].
    pub version: u32,
    /// The policy's label; every row carries it too.
    pub algo: String,
    /// SHA-256 (lower-case hex) of the scored collection's manifest file.
    pub data_manifest_sha256: String,
    /// The rows, ordered by task, seed, epoch.
    pub rows: Vec<ScoreRow>,
}

fn rows_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse {
        what: "score rows file",
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
}

impl RowsFile {
    /// A rows file of `algo`'s `rows` on the collection whose manifest hashes to
    /// `data_manifest_sha256`.
    pub fn new(algo: &str, data_manifest_sha256: &str, rows: Vec<ScoreRow>) -> Self {
        RowsFile {
            format: ROWS_FORMAT.into(),
            version: ROWS_VERSION,
            algo: algo.into(),
            data_manifest_sha256: data_manifest_sha256.into(),
            rows,
        }
    }

    /// Checks format, version, hash shape and that every row carries the file's algo;
    /// errors name the field (`path` names the file).
    fn validate(&self, path: &Path) -> Result<()> {
        if self.format != ROWS_FORMAT {
            return Err(rows_err(
                path,
                format!("`format` = {:?}, expected {ROWS_FORMAT:?}", self.format),
            ));
        }
        if self.version != ROWS_VERSION {
            return Err(rows_err(
                path,
                format!(
                    "`version` = {}, this build reads version {ROWS_VERSION}",
                    self.version
                ),
            ));
        }
        if !is_sha256_hex(&self.data_manifest_sha256) {
            return Err(rows_err(
                path,
                format!(
                    "`data_manifest_sha256` = {:?} is not 64 lower-case hex digits",
                    self.data_manifest_sha256
                ),
            ));
        }
        if let Some((k, r)) = self
            .rows
            .iter()
            .enumerate()
            .find(|(_, r)| r.algo != self.algo)
        {
            return Err(rows_err(
                path,
                format!(
                    "`rows[{k}].algo` = {:?}, but the file's `algo` is {:?}",
                    r.algo, self.algo
                ),
            ));
        }
        Ok(())
    }

    /// Reads and checks a rows file. Errors name the file and the bad field: `format`,
    /// `version`, `algo`, `data_manifest_sha256`, `rows[k]` (with serde's reason).
    pub fn read(path: impl AsRef<Path>) -> Result<RowsFile> {
        let path = path.as_ref();
        let text =
            crate::textfile::read_bounded(path, "rows file", crate::textfile::MAX_TEXT_BYTES)?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| rows_err(path, format!("not JSON: {e}")))?;
        let obj = v
            .as_object()
            .ok_or_else(|| rows_err(path, "not a JSON object"))?;
        // Format and version first: a file of another kind or version gets that message,
        // not a complaint about its rows.
        match obj.get("format").and_then(|f| f.as_str()) {
            Some(ROWS_FORMAT) => {}
            Some(f) => {
                return Err(rows_err(
                    path,
                    format!("`format` = {f:?}, expected {ROWS_FORMAT:?}"),
                ));
            }
            None => {
                return Err(rows_err(
                    path,
                    format!("missing string field `format` (expected {ROWS_FORMAT:?})"),
                ));
            }
        }
        match obj.get("version").and_then(|f| f.as_u64()) {
            Some(v) if v == ROWS_VERSION as u64 => {}
            Some(v) => {
                return Err(rows_err(
                    path,
                    format!("`version` = {v}, this build reads version {ROWS_VERSION}"),
                ));
            }
            None => {
                return Err(rows_err(
                    path,
                    format!("missing integer field `version` (expected {ROWS_VERSION})"),
                ));
            }
        }
        for key in ["algo", "data_manifest_sha256"] {
            if !obj.get(key).is_some_and(|x| x.is_string()) {
                return Err(rows_err(path, format!("missing string field `{key}`")));
            }
        }
        let rows = obj
            .get("rows")
            .and_then(|r| r.as_array())
            .ok_or_else(|| rows_err(path, "missing array field `rows`"))?;
        let rows = rows
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let row = ScoreRow::deserialize(r)
                    .map_err(|e| rows_err(path, format!("`rows[{k}]`: {e}")))?;
                row.check_values()
                    .map_err(|e| rows_err(path, format!("`rows[{k}]`: {e}")))?;
                Ok(row)
            })
            .collect::<Result<Vec<_>>>()?;
        let file = RowsFile {
            format: ROWS_FORMAT.into(),
            version: ROWS_VERSION,
            algo: obj["algo"].as_str().unwrap_or_default().into(),
            data_manifest_sha256: obj["data_manifest_sha256"]
                .as_str()
                .unwrap_or_default()
                .into(),
            rows,
        };
        file.validate(path)?;
        Ok(file)
    }

    /// Writes the file atomically ([`crate::write_atomic`]), after the checks of
    /// [`RowsFile::read`], so a written file always reads back.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        self.validate(path)?;
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| rows_err(path, format!("cannot serialize: {e}")))?;
        crate::atomic::write_atomic(path, (text + "\n").as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Baseline, TaskDistribution};

    #[test]
    fn job_seeds_are_pinned() {
        // The values `mcqr-cli eval` derived before the move (its `job_seeds`): any
        // change here re-deals every episode of every published table.
        let old = |base: u64, task: usize, seed: usize| {
            let root =
                splitmix64(base ^ 0x6576_616c_0000_0000 ^ ((seed as u64) << 32) ^ task as u64);
            let mut r = EnvRng::seed_from(root);
            (r.next_u64(), r.next_u64())
        };
        for (b, k, s) in [(0, 0, 0), (0, 1, 0), (0, 0, 1), (7, 99, 2)] {
            let js = job_seeds(b, k, s);
            assert_eq!((js.train, js.episodes), old(b, k, s));
        }
        let js = job_seeds(0, 0, 0);
        assert_eq!(
            (js.train, js.episodes),
            (PINNED_TRAIN, PINNED_EPISODES),
            "job_seeds(0, 0, 0) = {:#x}, {:#x}",
            js.train,
            js.episodes
        );
    }

    const PINNED_TRAIN: u64 = 0x1612_ca0b_487e_ff26;
    const PINNED_EPISODES: u64 = 0x7614_e33f_8e07_5c48;

    fn tasks(n: usize) -> (EnvConfig, Vec<(String, Task)>) {
        let cfg = EnvConfig::paper();
        let tasks = TaskDistribution::new(&cfg)
            .sample_n(n, 11)
            .into_iter()
            .enumerate()
            .map(|(k, t)| (format!("test-{k:03}"), t))
            .collect();
        (cfg, tasks)
    }

    #[test]
    fn score_policy_matches_evaluate_on_the_job_seeds() {
        let (cfg, tasks) = tasks(2);
        let rows = score_policy(
            &cfg,
            &tasks,
            |k, _, ts| {
                Baseline::Random
                    .build(&cfg, &tasks[k].1, ts)
                    .map(|p| p as _)
            },
            "RW",
            3,
            2,
            5,
            0.15,
        )
        .unwrap();
        let order: Vec<(usize, usize)> = rows.iter().map(|r| (r.task_index, r.seed)).collect();
        assert_eq!(order, vec![(0, 0), (0, 1), (1, 0), (1, 1)]);
        for r in &rows {
            let js = job_seeds(5, r.task_index, r.seed);
            let task = &tasks[r.task_index].1;
            let mut p = Baseline::Random.build(&cfg, task, js.train).unwrap();
            let m = evaluate(&cfg, task, p.as_mut(), 3, js.episodes, 0.15).unwrap();
            let want = ScoreRow::from_metrics(
                "RW",
                &tasks[r.task_index].0,
                r.task_index,
                task.lambda,
                r.seed,
                0,
                None,
                &m,
            );
            assert_eq!(r, &want);
            for metric in Metric::ALL {
                assert_eq!(r.metric(metric), metric.of(&m), "{metric}");
            }
        }
        for (bad, field) in [
            ((0, 3, 0.15), "seeds"),
            ((1, 0, 0.15), "episodes"),
            ((1, 3, 0.0), "cvar_level"),
        ] {
            let e = score_policy(
                &cfg,
                &tasks,
                |k, _, ts| Baseline::Det.build(&cfg, &tasks[k].1, ts).map(|p| p as _),
                "det",
                bad.1,
                bad.0,
                0,
                bad.2,
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains(field), "{e}");
        }
    }

    fn sample_file() -> RowsFile {
        let (cfg, tasks) = tasks(1);
        let rows = score_policy(
            &cfg,
            &tasks,
            |k, _, ts| Baseline::Det.build(&cfg, &tasks[k].1, ts).map(|p| p as _),
            "det",
            2,
            1,
            0,
            0.15,
        )
        .unwrap();
        RowsFile::new("det", &"ab".repeat(32), rows)
    }

    #[test]
    fn rows_file_round_trip_and_errors_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rows.json");
        let f = sample_file();
        f.write(&path).unwrap();
        assert_eq!(RowsFile::read(&path).unwrap(), f);

        let good: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        type Tamper = Box<dyn Fn(&mut serde_json::Value)>;
        let cases: Vec<(&str, Tamper)> = vec![
            ("`format`", Box::new(|v| v["format"] = "mcqr-tasks".into())),
            (
                "`format`",
                Box::new(|v| {
                    v.as_object_mut().unwrap().remove("format");
                }),
            ),
            ("`version` = 2", Box::new(|v| v["version"] = 2.into())),
            (
                "`data_manifest_sha256`",
                Box::new(|v| v["data_manifest_sha256"] = "xyz".into()),
            ),
            (
                "`algo`",
                Box::new(|v| {
                    v.as_object_mut().unwrap().remove("algo");
                }),
            ),
            (
                "`rows[0]`: missing field `aoi`",
                Box::new(|v| {
                    v["rows"][0].as_object_mut().unwrap().remove("aoi");
                }),
            ),
            (
                "`rows[0].algo`",
                Box::new(|v| v["rows"][0]["algo"] = "RW".into()),
            ),
            ("`rows`", Box::new(|v| v["rows"] = 3.into())),
            // Values that no evaluation writes: edited, not measured.
            (
                "`rows[0]`: `mean_return` = 1000000",
                Box::new(|v| v["rows"][0]["mean_return"] = 1e6.into()),
            ),
            (
                "`rows[0]`: `normalized_return`",
                Box::new(|v| {
                    let r = v["rows"][0]["mean_return"].as_f64().unwrap();
                    v["rows"][0]["normalized_return"] = (r / 500.0).into();
                }),
            ),
            (
                "`rows[0]`: `cvar`",
                Box::new(|v| {
                    let r = v["rows"][0]["mean_return"].as_f64().unwrap();
                    v["rows"][0]["cvar"] = (r / 2.0).into();
                    v["rows"][0]["normalized_cvar"] = (r / 2000.0).into();
                }),
            ),
            (
                "`rows[0]`: `violation_pct` = 101",
                Box::new(|v| v["rows"][0]["violation_pct"] = 101.0.into()),
            ),
            (
                "`rows[0]`: `tx_per_step` = 2",
                Box::new(|v| v["rows"][0]["tx_per_step"] = 2.0.into()),
            ),
            (
                "`rows[0]`: `aoi` = 0",
                Box::new(|v| v["rows"][0]["aoi"] = 0.0.into()),
            ),
        ];
        for (want, tamper) in cases {
            let mut v = good.clone();
            tamper(&mut v);
            std::fs::write(&path, v.to_string()).unwrap();
            let e = RowsFile::read(&path).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("rows.json"), "{want}: {e}");
        }
        // Files from before the three new power fields still read.
        let mut v = good.clone();
        for key in ["power_dbm_mean_of_tx", "power_dbm_all_steps", "tx_per_step"] {
            v["rows"][0].as_object_mut().unwrap().remove(key);
        }
        std::fs::write(&path, v.to_string()).unwrap();
        let old = RowsFile::read(&path).unwrap();
        assert_eq!(old.rows[0].scores.tx_per_step, 0.0);
        assert_eq!(old.rows[0].scores.power_dbm_all_steps, None);
    }
}
