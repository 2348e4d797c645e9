//! The report as the last job of a plan ([`ReportJob`]): it merges each evaluation's
//! seeds, adds any extra rows files (Python baselines), and writes the rows, Table I,
//! the figures and `report.md` ([`super::write_all`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::ExperimentConfig;
use crate::hooks::Progress;
use crate::io::write_atomic;
use crate::job::{JobCtx, MARKER, StageJob, files_in, finished, sha256_of, write_marker};
use crate::meta_test::{EvalAlgo, EvalConfig, EvalOutput, read_seed_rows, table_row, write_output};

/// All outputs of the evaluations, by purpose.
#[derive(Debug, Clone)]
pub struct Results {
    /// The configuration.
    pub config: ExperimentConfig,
    /// Main meta-test of every algorithm and baseline, Table I order; then the CVaR
    /// rows of the CQR learners (their rows split out of the same evaluations), then any
    /// extra rows (Python baselines).
    pub main: Vec<EvalOutput>,
    /// Fig. 2a: (rows, outputs of M-CTDE-CQR and CTDE-CQR).
    pub sizes: Vec<(usize, Vec<EvalOutput>)>,
    /// Fig. 2b: (train tasks, output; 0 = random init CTDE-CQR).
    pub task_counts: Vec<(usize, EvalOutput)>,
    /// Fig. 2c: (λ, outputs of M-CTDE-CQR and CTDE-CQR), in the config's λ order.
    pub lambdas: Vec<(f64, Vec<EvalOutput>)>,
    /// Wall seconds of this invocation.
    pub wall_s: f64,
}

/// One evaluation the report reads: its seeds' rows are in `dir/seed-K/rows.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRef {
    /// Id prefix of its jobs (`eval/main/i-cqr`).
    pub id: String,
    /// Its directory.
    pub dir: PathBuf,
    /// Its settings.
    pub eval: EvalConfig,
}

/// The report job: everything it reads, resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportJob {
    /// The reproduction's config (written as `config.toml`; the report's settings).
    pub config: ExperimentConfig,
    /// Its SHA-256 (the report's key).
    pub config_sha256: String,
    /// Where the report is written.
    pub out: PathBuf,
    /// The main collection (extra rows must have been scored on it).
    pub data: PathBuf,
    /// The main evaluations, Table I order.
    pub main: Vec<EvalRef>,
    /// Fig. 2a: (rows, evaluation).
    pub sizes: Vec<(usize, EvalRef)>,
    /// Fig. 2b: (train tasks, evaluation).
    pub counts: Vec<(usize, EvalRef)>,
    /// Fig. 2c: (λ, evaluation).
    pub lambdas: Vec<(f64, EvalRef)>,
    /// Extra Table I rows files (absolute), shown after ours.
    pub extra_rows: Vec<PathBuf>,
    /// Every file it reads (the evaluations' rows files, the extra rows): its key holds
    /// their SHA-256.
    pub inputs: Vec<PathBuf>,
}

impl ReportJob {
    /// Every evaluation it reads, in report order.
    pub fn evals(&self) -> impl Iterator<Item = &EvalRef> {
        self.main
            .iter()
            .chain(self.sizes.iter().map(|(_, e)| e))
            .chain(self.counts.iter().map(|(_, e)| e))
            .chain(self.lambdas.iter().map(|(_, e)| e))
    }

    /// The results of the finished evaluations (what the report shows); with `write`,
    /// each evaluation's merged `metrics.json`, `metrics.csv` and `summary.json` are
    /// written into its directory.
    pub fn results(&self, cx: &JobCtx, write: bool) -> Result<Results> {
        let merged = |e: &EvalRef| -> Result<EvalOutput> {
            let o = read_seed_rows(&e.eval, &cx.at(&e.dir), &e.id)?;
            if write {
                write_output(&cx.at(&e.dir), &o)?;
            }
            Ok(o)
        };
        let mut main = Vec::new();
        let mut risk_rows = Vec::new();
        for e in &self.main {
            let mut outs = split_by_label(merged(e)?).into_iter();
            main.extend(outs.next());
            risk_rows.extend(outs);
        }
        main.extend(risk_rows);
        let data = cx.at(&self.data);
        for p in &self.extra_rows {
            main.push(extra_rows(p, &data, &self.config)?);
        }
        let mut sizes: Vec<(usize, Vec<EvalOutput>)> = Vec::new();
        for (r, e) in &self.sizes {
            let o = merged(e)?;
            match sizes.iter_mut().find(|(rr, _)| rr == r) {
                Some((_, v)) => v.push(o),
                None => sizes.push((*r, vec![o])),
            }
        }
        let mut task_counts = Vec::new();
        for (n, e) in &self.counts {
            task_counts.push((*n, merged(e)?));
        }
        let mut lambdas: Vec<(f64, Vec<EvalOutput>)> = Vec::new();
        let sweep = if self.config.figures.enabled {
            self.config.figures.lambdas.clone()
        } else {
            Vec::new()
        };
        for l in sweep {
            let mut outs = Vec::new();
            for (_, e) in self.lambdas.iter().filter(|(ll, _)| *ll == l) {
                outs.push(merged(e)?);
            }
            lambdas.push((l, outs));
        }
        Ok(Results {
            config: self.config.clone(),
            main,
            sizes,
            task_counts,
            lambdas,
            wall_s: 0.0,
        })
    }
}

impl StageJob for ReportJob {
    fn outputs(&self) -> Vec<PathBuf> {
        let mut names = vec![
            "config.toml",
            "table1.csv",
            "table1.md",
            "claims.json",
            "report.md",
            super::rows::ROWS_FILE,
            super::rows::EVALS_FILE,
            "figures",
            MARKER,
        ];
        if self.config.figures.enabled {
            names.push("fig2c_lambda.csv");
        }
        let mut v: Vec<PathBuf> = names.iter().map(|n| self.out.join(n)).collect();
        v.extend(self.evals().map(|e| e.dir.join("metrics.json")));
        v
    }

    /// The config's SHA-256, the SHA-256 of every input and of the main collection's
    /// `tasks.json`.
    fn key(&self, cx: &JobCtx) -> Result<serde_json::Value> {
        let inputs: BTreeMap<String, Option<String>> = self
            .inputs
            .iter()
            .map(|p| (p.display().to_string(), sha256_of(&cx.at(p))))
            .collect();
        let data = sha256_of(&cx.at(&self.data.join("tasks.json")));
        Ok(serde_json::json!({"report": self.config_sha256, "inputs": inputs, "data": data}))
    }

    fn is_done(&self, cx: &JobCtx) -> Result<bool> {
        Ok(finished(&cx.at(&self.out), &self.key(cx)?))
    }

    fn run(&self, cx: &JobCtx, _label: &str, _progress: &dyn Progress) -> Result<()> {
        let t = Instant::now();
        let key = self.key(cx)?;
        let out = cx.at(&self.out);
        let res = self.results(cx, true)?;
        write_atomic(&out.join("config.toml"), self.config.to_toml().as_bytes())?;
        super::write_all(&out, &res)?;
        let mut outputs = files_in(&out)?;
        outputs.retain(|f| f != crate::job::PLAN_FILE);
        let figures = out.join("figures");
        if figures.is_dir() {
            outputs.extend(
                files_in(&figures)?
                    .into_iter()
                    .map(|f| format!("figures/{f}")),
            );
        }
        for e in self.evals() {
            for f in ["metrics.json", "metrics.csv", "summary.json"] {
                if let Ok(rel) = cx.at(&e.dir.join(f)).strip_prefix(&out) {
                    outputs.push(rel.display().to_string());
                }
            }
        }
        write_marker(&out, &key, t.elapsed().as_secs_f64(), &outputs)
    }
}

/// Splits an evaluation with extra acting rules into one output per label (the main one
/// first), each with its own table at its own last epoch.
pub(crate) fn split_by_label(o: EvalOutput) -> Vec<EvalOutput> {
    let mut labels: Vec<String> = Vec::new();
    for r in &o.rows {
        if !labels.contains(&r.algo) {
            labels.push(r.algo.clone());
        }
    }
    if labels.len() <= 1 {
        return vec![o];
    }
    labels
        .iter()
        .map(|l| {
            let rows: Vec<_> = o.rows.iter().filter(|r| &r.algo == l).cloned().collect();
            let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
            EvalOutput {
                config: o.config.clone(),
                table: table_row(l, &rows, last),
                rows,
                cost: Default::default(),
            }
        })
        .collect()
}

/// Whether `name` is (case-insensitively) the label of a built-in Table I row: one of the
/// ten algorithms, a baseline (`RW`, `random`, `det`), either acting by CVaR
/// (`M-CTDE-CQR (CVaR 0.15)`).
pub fn is_builtin_row(name: &str) -> bool {
    let base = name.trim();
    let base = base
        .split_once(" (")
        .map_or(base, |(b, _)| b)
        .trim()
        .to_ascii_lowercase();
    ["rw", "random", "det", "external"].contains(&base.as_str())
        || cqr_learn::Algorithm::ALL.iter().any(|a| a.name() == base)
}

/// A rows file given with `--extra-rows`, read and checked: it exists, is one, and its
/// algorithm's name is not a built-in row's (the table would hold two rows of one name).
pub fn read_extra_rows(path: &Path) -> Result<uav_env::RowsFile> {
    let f = uav_env::RowsFile::read(path)
        .map_err(|e| anyhow::anyhow!("--extra-rows {}: {e}", path.display()))?;
    if is_builtin_row(&f.algo) {
        bail!(
            "--extra-rows {}: its rows are named {:?}, the name of a built-in row; score them under another name (mcqr_env.score_policy(…, algo=\"py-…\"))",
            path.display(),
            uav_env::textfile::short(f.algo.clone())
        );
    }
    Ok(f)
}

/// Checks every `--extra-rows` file before anything is planned or run
/// ([`read_extra_rows`]); two files of one row name are refused too.
pub fn check_extra_rows(paths: &[PathBuf]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for p in paths {
        let f = read_extra_rows(p)?;
        let name = f.algo.to_ascii_lowercase();
        if names.contains(&name) {
            bail!(
                "--extra-rows {}: a second rows file named {:?}",
                p.display(),
                f.algo
            );
        }
        names.push(name);
    }
    Ok(())
}

/// Table I rows from a rows file (`mcqr-score-rows`, e.g. a Python baseline scored with
/// `mcqr_env.score_policy`): refused unless it was scored on the collection in `data`
/// (the SHA-256 of its `tasks.json`), so its rows pair with ours unit by unit.
pub fn extra_rows(path: &Path, data: &Path, c: &ExperimentConfig) -> Result<EvalOutput> {
    let f = read_extra_rows(path)?;
    let (_, sha) = uav_env::Manifest::read_with_sha256(data).map_err(|e| anyhow::anyhow!("{e}"))?;
    if f.data_manifest_sha256 != sha {
        bail!(
            "--extra-rows {}: scored on the collection whose tasks.json has SHA-256 {}, but this run's {} has {sha}; score it on this run's data (mcqr_env.score_policy(…, \"{}\"))",
            path.display(),
            f.data_manifest_sha256,
            data.join("tasks.json").display(),
            data.display()
        );
    }
    if let Some(r) = f.rows.iter().find(|r| r.epoch != 0) {
        bail!(
            "--extra-rows {}: row of task {} seed {} has epoch {}; extra rows are scored without fine-tuning (epoch 0)",
            path.display(),
            r.task,
            r.seed,
            r.epoch
        );
    }
    let mut cfg = EvalConfig::new(data.to_path_buf(), EvalAlgo::External);
    cfg.finetune_epochs = 0;
    cfg.seeds = c.meta_test.seeds;
    cfg.episodes = c.meta_test.episodes;
    Ok(EvalOutput {
        config: cfg,
        table: table_row(&f.algo, &f.rows, 0),
        rows: f.rows,
        cost: Default::default(),
    })
}
