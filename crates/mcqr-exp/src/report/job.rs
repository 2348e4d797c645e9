//! The report as the last job of a plan ([`ReportJob`]): it merges each evaluation's
//! seeds, adds any extra rows files (Python baselines), and writes the rows, Table I,
//! the figures and `report.md` ([`super::write_all`]).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::results::{Results, extra_rows, split_by_label};
use crate::config::ExperimentConfig;
use crate::hooks::Progress;
use crate::io::write_atomic;
use crate::job::{JobCtx, MARKER, StageJob, files_in, finished, sha256_of, write_marker};
use crate::meta_test::{EvalOutput, EvalSpec, read_seed_rows, write_output};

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
    pub main: Vec<EvalSpec>,
    /// Fig. 2a: (rows, evaluation).
    pub sizes: Vec<(usize, EvalSpec)>,
    /// Fig. 2b: (train tasks, evaluation).
    pub counts: Vec<(usize, EvalSpec)>,
    /// Fig. 2c: (λ, evaluation).
    pub lambdas: Vec<(f64, EvalSpec)>,
    /// Extra Table I rows files (absolute), shown after ours.
    pub extra_rows: Vec<PathBuf>,
    /// Every file it reads (the evaluations' rows files, the extra rows): its key holds
    /// their SHA-256.
    pub inputs: Vec<PathBuf>,
}

impl ReportJob {
    /// Every evaluation it reads, in report order.
    pub fn evals(&self) -> impl Iterator<Item = &EvalSpec> {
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
        let merged = |e: &EvalSpec| -> Result<EvalOutput> {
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
