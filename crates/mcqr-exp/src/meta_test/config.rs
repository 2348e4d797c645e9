//! What an evaluation is asked for: the algorithm or baseline, the initialisation, the
//! fine-tune and the episodes.

use std::path::PathBuf;

use anyhow::Result;
use cqr_learn::loss::LossSettings;
use cqr_learn::{Algorithm, Risk};
use serde::{Deserialize, Serialize};

use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use crate::parallel::default_jobs;
use crate::setting::Setting;
use crate::{refusal, refuse};

/// What is evaluated: a learner or a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalAlgo {
    /// One of the ten algorithms.
    Learned(Algorithm),
    /// RW or det.
    Baseline(BaselineName),
    /// Rows scored elsewhere on the same episodes (a Python baseline's rows file); their
    /// rows carry their own label.
    External,
}

/// The baselines by name (serializable mirror of [`Baseline`](uav_env::Baseline)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BaselineName {
    /// Random walk.
    Rw,
    /// Deterministic shortest path.
    Det,
}

impl EvalAlgo {
    /// Parses `random`/`rw`/`det` or an algorithm name.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "random" | "rw" => Ok(EvalAlgo::Baseline(BaselineName::Rw)),
            "det" => Ok(EvalAlgo::Baseline(BaselineName::Det)),
            other => Ok(EvalAlgo::Learned(other.parse::<Algorithm>().map_err(
                |e| {
                    refusal!(
                        Setting::Algo,
                        format!(" {s}: {e}; or a baseline: random (RW), det")
                    )
                },
            )?)),
        }
    }

    /// Display name as in the paper: `M-CTDE-CQR`, `RW`, `det`.
    pub fn label(self) -> String {
        match self {
            EvalAlgo::Learned(a) => a.label().into(),
            EvalAlgo::Baseline(BaselineName::Rw) => "RW".into(),
            EvalAlgo::Baseline(BaselineName::Det) => "det".into(),
            EvalAlgo::External => "external".into(),
        }
    }

    /// File-system name: `m-ctde-cqr`, `rw`, `det`.
    pub fn slug(self) -> String {
        match self {
            EvalAlgo::Learned(a) => a.name().into(),
            EvalAlgo::Baseline(BaselineName::Rw) => "rw".into(),
            EvalAlgo::Baseline(BaselineName::Det) => "det".into(),
            EvalAlgo::External => "external".into(),
        }
    }
}

/// Where the networks start.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Fresh random weights (seeded per task and seed).
    Random,
    /// A meta-train run directory or a checkpoint file.
    Run(PathBuf),
}

impl std::str::FromStr for Init {
    type Err = std::convert::Infallible;

    /// `random` (in any case) is [`Init::Random`]; anything else is a run's path.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(if s.eq_ignore_ascii_case("random") {
            Init::Random
        } else {
            Init::Run(PathBuf::from(s))
        })
    }
}

/// The resolved settings of an evaluation (written to `metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Collection directory.
    pub data: PathBuf,
    /// Initialisation.
    pub init: Init,
    /// Algorithm or baseline.
    pub algo: EvalAlgo,
    /// Fine-tune epochs (0 for the baselines).
    pub finetune_epochs: usize,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Acting rule.
    pub risk: Risk,
    /// Seeds 0..seeds.
    pub seeds: usize,
    /// Base seed.
    pub seed: u64,
    /// First N test tasks only.
    pub max_tasks: Option<usize>,
    /// First N rows of each fine-tune dataset only.
    pub max_rows: Option<usize>,
    /// CVaR level of returns; `alpha` in files (read as `cvar_level` too).
    #[serde(rename = "alpha", alias = "cvar_level")]
    pub cvar_level: f64,
    /// Hidden widths for random init.
    pub hidden: Vec<usize>,
    /// The fine-tune's loss settings (design §4); in files `convention`, `cql_alpha` (the
    /// conservative weight) and `td_loss`, at this place.
    #[serde(flatten, with = "file_keys")]
    pub loss: LossSettings,
    /// The fine-tune's Adam: one for the fine-tune, or a new one every minibatch.
    #[serde(default, skip_serializing_if = "FinetuneOptimiser::is_default")]
    pub finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: a copy of the online network, or
    /// independent of it.
    #[serde(default, skip_serializing_if = "FinetuneTarget::is_default")]
    pub finetune_target: FinetuneTarget,
    /// The rows of each test task the fine-tune trains on: support + query, or support.
    #[serde(default, skip_serializing_if = "FinetuneRows::is_default")]
    pub finetune_rows: FinetuneRows,
    /// Further acting rules evaluated on the same fine-tuned networks at
    /// `extra_risks_epoch` (e.g. the CVaR rows of Table I); their rows carry the label
    /// [`risk_label`] of the algorithm and the rule.
    #[serde(default)]
    pub extra_risks: Vec<Risk>,
    /// The epoch at which `extra_risks` are evaluated.
    #[serde(default)]
    pub extra_risks_epoch: usize,
    /// Evaluate only after these fine-tune epochs (always also 0 and the last); `None`:
    /// after every epoch.
    #[serde(default)]
    pub eval_epochs: Option<Vec<usize>>,
    /// Use an `--init` run's checkpoint even when its `status.json` says it is running,
    /// killed mid-way or diverged (`eval --allow-unfinished`; recorded in metrics.json
    /// when set).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_unfinished: bool,
    /// Worker threads (does not change results; not recorded: 1 when read back).
    #[serde(skip, default = "one_thread")]
    pub threads: usize,
    /// Rollout recording.
    pub record: Option<PathBuf>,
    /// Episodes to record.
    pub record_episodes: usize,
}

fn one_thread() -> usize {
    1
}

impl EvalConfig {
    /// Defaults for `algo` on `data`: random init, 20 epochs, 100 episodes, mean policy.
    pub fn new(data: PathBuf, algo: EvalAlgo) -> Self {
        Self {
            data,
            init: Init::Random,
            algo,
            finetune_epochs: 20,
            episodes: 100,
            risk: Risk::Mean,
            seeds: 1,
            seed: 0,
            max_tasks: None,
            max_rows: None,
            cvar_level: 0.15,
            hidden: vec![256, 256],
            loss: LossSettings::default(),
            finetune_optimiser: FinetuneOptimiser::default(),
            finetune_target: FinetuneTarget::default(),
            finetune_rows: FinetuneRows::default(),
            eval_epochs: None,
            allow_unfinished: false,
            extra_risks: Vec::new(),
            extra_risks_epoch: 20,
            threads: default_jobs(),
            record: None,
            record_episodes: 3,
        }
    }
}

/// The keys of an evaluation's loss settings in its files, where an older file may lack
/// any of them (the paper's value then); the conservative weight is read as `cql_alpha` or
/// `cql_weight`.
mod file_keys {
    use cqr_learn::loss::{LossConvention, LossSettings, TdLoss};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Keys {
        #[serde(default)]
        convention: LossConvention,
        #[serde(default = "one", alias = "cql_weight")]
        cql_alpha: f64,
        #[serde(default)]
        td_loss: TdLoss,
    }

    fn one() -> f64 {
        1.0
    }

    pub(super) fn serialize<S: Serializer>(l: &LossSettings, s: S) -> Result<S::Ok, S::Error> {
        let (convention, cql_alpha, td_loss) = (l.convention, l.cql_weight, l.td_loss);
        Keys {
            convention,
            cql_alpha,
            td_loss,
        }
        .serialize(s)
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<LossSettings, D::Error> {
        let k = Keys::deserialize(d)?;
        Ok(LossSettings {
            convention: k.convention,
            cql_weight: k.cql_alpha,
            td_loss: k.td_loss,
        })
    }
}

/// The row label of `algo` acting by `risk`: `M-CTDE-CQR` for the mean, `M-CTDE-CQR
/// (CVaR 0.15)` for CVaR_β.
pub fn risk_label(algo: &str, risk: Risk) -> String {
    match risk {
        Risk::Mean => algo.to_string(),
        Risk::Cvar { beta } => format!("{algo} (CVaR {beta})"),
    }
}

impl EvalConfig {
    /// Whether the policy is evaluated after `epoch` fine-tune epochs.
    pub fn evaluates_at(&self, epoch: usize) -> bool {
        epoch == 0
            || epoch == self.finetune_epochs
            || self.eval_epochs.as_ref().is_none_or(|v| v.contains(&epoch))
    }

    /// The evaluated epochs, in order.
    pub fn evaluated_epochs(&self) -> Vec<usize> {
        (0..=self.finetune_epochs)
            .filter(|&e| self.evaluates_at(e))
            .collect()
    }
}

/// Progress units of an evaluation (one per evaluated epoch).
pub fn units(cfg: &EvalConfig, tasks: usize) -> u64 {
    let per = match cfg.algo {
        EvalAlgo::Baseline(_) | EvalAlgo::External => 1,
        EvalAlgo::Learned(_) => cfg.evaluated_epochs().len(),
    };
    (tasks * cfg.seeds * per) as u64
}

/// Checks the settings [`evaluate_tasks`](super::evaluate_tasks) checks, so a front can check them first.
pub fn check_eval(cfg: &EvalConfig) -> Result<()> {
    if cfg.seeds == 0 {
        refuse!(Setting::Seeds, " 0: must be ≥ 1");
    }
    if !(cfg.cvar_level > 0.0 && cfg.cvar_level <= 1.0) {
        refuse!(
            Setting::CvarLevel,
            format!(" {}: must be in (0, 1]", cfg.cvar_level)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{EvalAlgo, EvalConfig};
    use cqr_learn::Algorithm;
    use cqr_learn::loss::{LossConvention, TdLoss};

    #[test]
    fn the_loss_settings_keep_their_file_keys_and_place() {
        let mut c = EvalConfig::new("d".into(), EvalAlgo::Learned(Algorithm::CtdeCqr));
        c.loss.cql_weight = 2.5;
        c.loss.convention = LossConvention::Dabney;
        let j = serde_json::to_string(&c).unwrap();
        assert!(
            j.contains(
                r#""hidden":[256,256],"convention":"dabney","cql_alpha":2.5,"td_loss":"squared","#
            ),
            "{j}"
        );
        let back: EvalConfig = serde_json::from_str(&j).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), j);
        // Their names in flags and Python read too; a file without them has the paper's.
        let renamed = j
            .replace(r#""cql_alpha":2.5"#, r#""cql_weight":0.5"#)
            .replace(r#""alpha":0.15"#, r#""cvar_level":0.25"#);
        let r: EvalConfig = serde_json::from_str(&renamed).unwrap();
        assert_eq!((r.loss.cql_weight, r.cvar_level), (0.5, 0.25));
        let old = j.replace(
            r#""convention":"dabney","cql_alpha":2.5,"td_loss":"squared","#,
            "",
        );
        let o: EvalConfig = serde_json::from_str(&old).unwrap();
        assert_eq!(o.loss, cqr_learn::loss::LossSettings::default());
        assert_eq!(o.loss.td_loss, TdLoss::Squared);
    }
}
