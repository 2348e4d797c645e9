//! One seed of an evaluation as a job of a plan, and its rows file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use uav_env::Manifest;
use uav_env::ScoreRow;

use super::config::{EvalConfig, Init, units};
use super::init::resolve_checkpoint;
use super::output::EvalOutput;
use super::runner::{evaluate_seed, merge_seeds, open_eval_tasks};
use crate::cost::write_profile;
use crate::hooks::Progress;
use crate::io::write_atomic;
use crate::job::{
    JobCtx, MARKER, StageJob, finished, marker_identity, marker_key, marker_text, rekey_marker,
    seed_dir, sha256_of, write_marker,
};

/// One evaluation of a plan: the id prefix of its jobs (`eval/main/i-cqr`), its directory
/// and its settings. It is the one shape of an evaluation in a plan: its seed jobs
/// ([`EvalSpec::seed_job`]) are made from it, and the report reads it as it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSpec {
    /// Id prefix of its jobs (`eval/main/i-cqr`); seed K's job is `ID/seed-K`.
    pub id: String,
    /// Its directory (its seeds' directories are below it).
    pub dir: PathBuf,
    /// Its settings (its paths relative to the plan's directory).
    pub eval: EvalConfig,
}

impl EvalSpec {
    /// The job of its seed `seed`, on one thread (the plan runs jobs side by side).
    pub fn seed_job(&self, seed: usize) -> EvalSeedJob {
        EvalSeedJob {
            eval: self.eval.clone(),
            dir: self.dir.clone(),
            seed,
            threads: 1,
        }
    }

    /// The id of the job of its seed `seed`.
    pub fn seed_job_id(&self, seed: usize) -> String {
        format!("{}/seed-{seed}", self.id)
    }
}

/// One seed of an evaluation as a job of a plan ([`EvalSpec::seed_job`]): every test task
/// fine-tuned and evaluated with that seed, its rows written to `DIR/seed-K/rows.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSeedJob {
    /// The evaluation's settings (its paths relative to the plan's directory).
    pub eval: EvalConfig,
    /// The evaluation's directory (its seeds' directories are below it).
    pub dir: PathBuf,
    /// The seed it runs.
    pub seed: usize,
    /// Worker threads (does not change results).
    pub threads: usize,
}

impl EvalSeedJob {
    /// Its own directory, `DIR/seed-K`.
    pub fn seed_dir(&self) -> PathBuf {
        seed_dir(&self.dir, self.seed)
    }

    /// Its keys in the formats before input hashes: its settings, its seed, the
    /// collection's key, and the marker of the run it starts from, as text or as its key
    /// and outputs.
    pub(crate) fn earlier_keys(&self, cx: &JobCtx) -> Result<Vec<serde_json::Value>> {
        let data = marker_key(&cx.at(&self.eval.data));
        let eval = serde_json::to_value(&self.eval)?;
        let inits = match &self.eval.init {
            Init::Random => vec![serde_json::Value::Null],
            Init::Run(dir) => {
                let d = seed_dir(&cx.at(dir), self.seed);
                vec![
                    serde_json::to_value(marker_text(&d))?,
                    serde_json::to_value(marker_identity(&d))?,
                ]
            }
        };
        Ok(inits
            .into_iter()
            .map(|init| {
                serde_json::json!({"eval": eval, "seed": self.seed, "init": init, "data": data})
            })
            .collect())
    }
}

impl StageJob for EvalSeedJob {
    fn outputs(&self) -> Vec<PathBuf> {
        let d = self.seed_dir();
        vec![d.join(ROWS_JSON), d.join(MARKER)]
    }

    /// Its settings, its seed, and the SHA-256 of each input it reads: the checkpoint it
    /// starts from and its collection's manifest (which holds the SHA-256 of every task
    /// file). Only bytes that are the same on every machine enter it, not the timing
    /// records of the jobs before it, so a recomputed meta-training or collection of the
    /// same bits keeps the evaluation, other bits invalidate it, and a finished seed's
    /// rows can be carried to another machine and reused there ([`crate::executor`]).
    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value> {
        let init = match &self.eval.init {
            Init::Random => serde_json::Value::Null,
            Init::Run(dir) => match resolve_checkpoint(&cx.at(dir), self.seed, true) {
                Ok(p) => serde_json::json!({
                    "file": p.file_name().map(|n| n.to_string_lossy().into_owned()),
                    "sha256": sha256_of(&p),
                }),
                Err(_) => serde_json::Value::Null,
            },
        };
        let data = Manifest::read_with_sha256(&cx.at(&self.eval.data))
            .ok()
            .map(|(_, sha)| sha);
        Ok(
            serde_json::json!({"eval": serde_json::to_value(&self.eval)?, "seed": self.seed,
            "init": init, "data": data}),
        )
    }

    /// A marker of the key format before input hashes (which held the text of the
    /// meta-training's marker and the collection's key) is rewritten in the current
    /// format when what it recorded is still what is on disk.
    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        let dir = cx.at(&self.seed_dir());
        let key = self.key(cx)?;
        if finished(&dir, &key) {
            return Ok(true);
        }
        for earlier in self.earlier_keys(cx)? {
            if rekey_marker(&dir, &earlier, &key)? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    fn run(&self, cx: &JobCtx, label: &str, progress: &dyn Progress) -> Result<()> {
        let t = std::time::Instant::now();
        let key = self.key(cx)?;
        let mut cfg = self.eval.clone();
        cfg.data = cx.at(&cfg.data);
        if let Init::Run(d) = &cfg.init {
            cfg.init = Init::Run(cx.at(d));
        }
        cfg.threads = self.threads.max(1);
        let (env, tasks) = open_eval_tasks(&cfg)?;
        let bar = progress.bar(units(&cfg, tasks.len()) / cfg.seeds as u64, label);
        let (rows, cost) = evaluate_seed(&cfg, &env, &tasks, self.seed, bar.as_ref())?;
        bar.finish();
        let dir = cx.at(&self.seed_dir());
        write_profile(
            &dir,
            "profile",
            &serde_json::json!({"stage": "eval", "algo": cfg.algo.label(), "cost": cost}),
        )?;
        write_atomic(
            &dir.join(ROWS_JSON),
            serde_json::to_string(&rows)?.as_bytes(),
        )?;
        write_marker(&dir, &key, t.elapsed().as_secs_f64(), &[ROWS_JSON.into()])
    }
}

/// One seed's rows file of an evaluation (`DIR/seed-K/rows.json`).
pub const ROWS_JSON: &str = "rows.json";

/// The rows of evaluation `cfg` in `dir` from its seeds' rows files, merged
/// ([`merge_seeds`]); `id` names the evaluation's jobs in the error of a missing one.
pub fn read_seed_rows(cfg: &EvalConfig, dir: &Path, id: &str) -> Result<EvalOutput> {
    let per_seed = (0..cfg.seeds)
        .map(|s| {
            let p = seed_dir(dir, s).join(ROWS_JSON);
            let text = crate::io::read_text(&p, ROWS_JSON, crate::io::MAX_ROWS_BYTES)
                .with_context(|| {
                    format!("reading {} (run the job {id}/seed-{s} first)", p.display())
                })?;
            let rows = serde_json::from_str::<Vec<ScoreRow>>(&text)
                .with_context(|| format!("{}: bad rows", p.display()))?;
            if let Some((i, e)) = rows
                .iter()
                .enumerate()
                .find_map(|(i, r)| r.check_values().err().map(|e| (i, e)))
            {
                bail!(
                    "{}: row {i}: {e}; an edited or damaged record is not judged",
                    p.display()
                );
            }
            Ok(rows)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(merge_seeds(cfg, per_seed))
}
