//! One evaluation as a front end asks for it (`mcqr-cli eval`): every setting is checked
//! first, then the outputs, then whether its learners fit in memory; it runs, writes its
//! outputs, and its recording appears only once the whole evaluation succeeded.

use std::path::{Path, PathBuf};

use anyhow::Result;
use uav_env::EnvConfig;

use super::config::{EvalAlgo, EvalConfig, Init, check_eval, units};
use super::init::{resolve_checkpoint, unfinished_inits};
use super::output::{EvalOutput, check_outputs, format_table, write_output};
use super::runner::{evaluate_tasks, open_eval_tasks};
use crate::hooks::Bar;
use crate::learner_checks::check_hidden;
use crate::memory::{LearnerSize, check_learner_memory};
use crate::setting::{Setting, Voice};
use crate::{refusal, refuse};

/// An evaluation whose settings, outputs and memory were checked, its tasks opened.
pub struct Ready {
    /// Its settings (`record` is where the recording goes once it succeeded).
    pub cfg: EvalConfig,
    /// The collection's env.
    pub env: EnvConfig,
    /// The test tasks, each read when its turn comes.
    pub tasks: uav_env::TestTasks,
    /// Its metrics' directory.
    out: Option<PathBuf>,
}

/// The settings [`check_eval`] leaves to a front end: how they go together.
fn check_request(cfg: &EvalConfig) -> Result<()> {
    if let (EvalAlgo::Baseline(_), Init::Run(run)) = (cfg.algo, &cfg.init) {
        refuse!(
            Setting::Init,
            format!(
                " {}: the baselines (random, det) have no networks; leave ",
                run.display()
            ),
            Setting::Init,
            " out"
        );
    }
    if cfg.allow_unfinished && cfg.init == Init::Random {
        refuse!(
            Setting::AllowUnfinished,
            ": applies to an ",
            Setting::Init,
            " run directory; ",
            Setting::Init,
            " is `random`"
        );
    }
    if cfg.record_episodes == 0 {
        refuse!(Setting::RecordEpisodes, " 0: must be ≥ 1");
    }
    check_hidden(&cfg.hidden).map_err(|e| refusal!(Setting::Hidden, format!(" {}", e.reason)))?;
    if !(cfg.loss.cql_weight.is_finite() && cfg.loss.cql_weight >= 0.0) {
        refuse!(
            Setting::CqlWeight,
            format!(
                " {}: must be a finite number ≥ 0 (paper 1)",
                cfg.loss.cql_weight
            )
        );
    }
    crate::parallel::checked_threads(cfg.threads)?;
    check_eval(cfg)
}

/// Refuses an evaluation whose fine-tune learners (one per worker thread) would not fit in
/// memory, naming the settings that size them (said by `say`).
fn check_memory(cfg: &EvalConfig, env: &EnvConfig, say: &dyn Voice) -> Result<()> {
    let EvalAlgo::Learned(algo) = cfg.algo else {
        // Baselines have no network.
        return Ok(());
    };
    let mut learner =
        cqr_learn::LearnerConfig::paper(algo, env.uavs as usize, env.obs_dim(), env.num_actions());
    learner.net.hidden = cfg.hidden.clone();
    let (net, agents, shared_copies, sizer) = match &cfg.init {
        Init::Random => (learner.net.clone(), learner.agents, 0, Setting::Hidden),
        Init::Run(run) => {
            // The networks are the checkpoint's, sized from its header alone; a checkpoint
            // that cannot be found or read is reported by the evaluation itself.
            let header = resolve_checkpoint(run, 0, true)
                .ok()
                .and_then(|p| cqr_learn::Checkpoint::read_header(p).ok());
            let Some(h) = header else {
                return Ok(());
            };
            // Every seed's checkpoint is held (online and target) beside the learners.
            (h.net, h.agents, 2 * cfg.seeds, Setting::Init)
        }
    };
    let names = format!("{}/{}", say.setting(sizer), say.setting(Setting::Jobs));
    check_learner_memory(
        "eval",
        &names,
        &LearnerSize {
            net: &net,
            agents,
            batch: learner.batch_size,
            extra_copies: 0,
            learners: cfg.threads,
            shared_copies,
        },
    )
}

/// A collection's refusal of `max_tasks` / `max_rows`, naming the setting.
fn out_of_range(e: anyhow::Error) -> anyhow::Error {
    // The collection's message carries the field's name.
    let text = format!("{e:#}");
    let setting = if text.contains("`max_tasks`") {
        Setting::MaxTasks
    } else if text.contains("`max_rows`") {
        Setting::MaxRows
    } else {
        return e;
    };
    refusal!(setting, ": out of range for this collection")
        .caused_by(e)
        .into()
}

/// A fine-tune divergence in words that name what an evaluation lets one change (its
/// fine-tune learning rate is the paper's, not a setting).
fn diverged(e: anyhow::Error) -> anyhow::Error {
    match e.downcast_ref::<cqr_learn::Error>() {
        Some(cqr_learn::Error::Diverged { epoch, what }) => refusal!(
            format!(
                "fine-tuning diverged in epoch {epoch}: {what} is not finite (the fine-tune uses the paper's Adam, learning rate 1e-4); check the "
            ),
            Setting::Init,
            " checkpoint, ",
            Setting::CqlWeight,
            " and ",
            Setting::Convention,
            ", or the collection's rewards"
        )
        .into(),
        _ => e,
    }
}

impl Ready {
    /// Checks `cfg` (every setting first, then the outputs `out` and `cfg.record`, which an
    /// earlier evaluation there lets it overwrite only with `force`), says each unfinished
    /// `init` run it will use anyway through `warn`, opens the tasks and checks the memory.
    pub fn prepare(
        cfg: EvalConfig,
        out: Option<&Path>,
        force: bool,
        say: &dyn Voice,
        warn: &mut dyn FnMut(String),
    ) -> Result<Ready> {
        let outputs = check_outputs(out, cfg.record.as_deref(), force);
        check_request(&cfg)?;
        if cfg.allow_unfinished {
            for found in unfinished_inits(&cfg)? {
                warn(format!(
                    "{} {found}; used anyway ({})",
                    say.setting(Setting::Init),
                    say.setting(Setting::AllowUnfinished)
                ));
            }
        }
        let (env, tasks) = open_eval_tasks(&cfg).map_err(out_of_range)?;
        check_memory(&cfg, &env, say)?;
        outputs?;
        // Where the recording cannot be written, say so before the evaluation runs.
        if let Some(r) = &cfg.record {
            let tmp = uav_env::temp_path(r);
            if let Err(e) = std::fs::File::create(&tmp) {
                refuse!(
                    Setting::Record,
                    format!(
                        " {}: cannot be written there ({e}); give a .mcap path in a writable directory",
                        r.display()
                    )
                );
            }
            let _ = std::fs::remove_file(&tmp);
        }
        Ok(Ready {
            cfg,
            env,
            tasks,
            out: out.map(Path::to_path_buf),
        })
    }

    /// What a front end prints once `o`, its output, is written: what was evaluated, the
    /// table, and where the metrics and the recording went.
    pub fn summary(&self, o: &EvalOutput) -> String {
        let cfg = &self.cfg;
        let mut t = format!(
            "{} on {} test task(s) × {} seed(s), {} episodes each, after {} fine-tune epoch(s) (mean ± 95% CI over tasks × seeds):\n",
            cfg.algo.label(),
            self.tasks.len(),
            cfg.seeds,
            cfg.episodes,
            o.table.epoch
        );
        t.push_str(&format_table(std::slice::from_ref(&o.table)));
        if let Some(out) = &self.out {
            t.push_str(&format!(
                "wrote {}/metrics.csv, metrics.json, summary.json\n",
                out.display()
            ));
        }
        if let Some(r) = &cfg.record {
            t.push_str(&format!(
                "recorded {} episode(s) of {} into {}\n",
                cfg.record_episodes,
                self.tasks.name(0),
                r.display()
            ));
        }
        t
    }

    /// Progress units of the evaluation (one per task, seed and evaluated epoch).
    pub fn units(&self) -> u64 {
        units(&self.cfg, self.tasks.len())
    }

    /// Runs it (`bar` advances once per unit) and writes its outputs. The recording goes to
    /// a temporary file, renamed over `cfg.record` only once the whole evaluation and its
    /// metrics succeeded: a failed evaluation leaves no recording.
    pub fn run(&self, bar: &dyn Bar) -> Result<EvalOutput> {
        let mut cfg = self.cfg.clone();
        cfg.record = self.cfg.record.as_deref().map(uav_env::temp_path);
        let result = (|| -> Result<EvalOutput> {
            let o = evaluate_tasks(&cfg, &self.env, &self.tasks, bar).map_err(diverged)?;
            if let Some(out) = &self.out {
                write_output(out, &o)?;
            }
            if let (Some(tmp), Some(r)) = (&cfg.record, &self.cfg.record) {
                std::fs::rename(tmp, r).map_err(|e| {
                    refusal!(
                        Setting::Record,
                        format!(" {}: renaming {}", r.display(), tmp.display())
                    )
                    .caused_by(e)
                })?;
            }
            Ok(o)
        })();
        if let Some(tmp) = &cfg.record
            && result.is_err()
        {
            let _ = std::fs::remove_file(tmp);
        }
        result
    }
}
