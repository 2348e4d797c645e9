//! [`ExperimentConfig`]: the presets, reading and checking a config, the factors.

use anyhow::{Context, Result, bail};
use cqr_learn::Risk;
use cqr_learn::loss::{LossConvention, TdLoss};
use cqr_learn::maml::{MetaBudget, OuterLoss};
use serde::{Deserialize, Serialize};
use uav_env::{Behaviour, Fading};

use super::sections::{
    DataConfig, FigureSettings, LearnerSettings, MetaSettings, MetaTestSettings,
};
use crate::collect::DataWindow;
use crate::finetune::{FinetuneOptimiser, FinetuneRows, FinetuneTarget};
use crate::profile::{Factors, Profile};
use crate::setting::Setting;
use crate::{refusal, refuse};

/// The names `meta_test.algorithms` may list, in Table I order: the two baselines and the
/// ten learners.
pub use uav_env::EVALUATED;

/// The embedded presets: (name, TOML text).
pub const PRESETS: [(&str, &str); 6] = [
    ("tiny", include_str!("../../presets/tiny.toml")),
    ("quick", include_str!("../../presets/quick.toml")),
    ("medium", include_str!("../../presets/medium.toml")),
    ("paper", include_str!("../../presets/paper.toml")),
    (
        "paper-table1",
        include_str!("../../presets/paper-table1.toml"),
    ),
    (
        "meta-question",
        include_str!("../../presets/meta-question.toml"),
    ),
];

/// The names of the presets, for messages.
pub fn preset_names() -> String {
    PRESETS.map(|(n, _)| n).join(", ")
}

/// Largest task count, episode count, epoch count… a config may ask for (checked before
/// anything is allocated).
const MAX_TASKS: usize = 10_000;
const MAX_ROWS: usize = 10_000_000;
const MAX_EPOCHS: usize = 100_000;
const MAX_EPISODES: usize = 100_000;
const MAX_SEEDS: usize = 1_000;
const MAX_WIDTH: usize = 65_536;
/// Most entries of a sweep list (`figures.sizes`, `figures.task_counts`, `figures.lambdas`,
/// `meta_test.curve_points`): each entry adds stages to the plan.
const MAX_LIST: usize = 100;

/// Everything that sets a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the configuration (a preset's name, or the user's).
    pub name: String,
    /// Base seed of everything random.
    #[serde(default)]
    pub seed: u64,
    /// `paper` (default) or `authors`: the profile that gives every factor key this file
    /// does not set its value ([`crate::profile`]).
    #[serde(default)]
    pub profile: Profile,
    /// The offline datasets.
    pub data: DataConfig,
    /// Q-networks and the offline loss.
    pub learner: LearnerSettings,
    /// Meta-training (Algorithm 1).
    pub meta: MetaSettings,
    /// The meta-test protocol and Table I.
    pub meta_test: MetaTestSettings,
    /// The Fig. 2 sweeps.
    pub figures: FigureSettings,
}

/// Sets one factor of a config to a profile's value.
type SetFactor = fn(&mut ExperimentConfig, &Factors);

/// One single-factor change of a config: its value's name and the edit that makes it.
pub type Change = (String, Box<dyn Fn(&mut ExperimentConfig)>);

/// A factor: a setting the ablation changes alone, and which the profiles give a value
/// (all but the data behaviour). Profiles, config files and the ablation all iterate
/// [`FACTORS`].
pub struct Factor {
    /// Its name in the ablation (`finetune-target`): the prefix of its variants' ids.
    pub name: &'static str,
    /// Its config key (`section.key`), as files are written.
    pub key: &'static str,
    /// Other names of the key that a file may give instead (`learner.cql_weight`).
    pub also: &'static [&'static str],
    /// Sets it to a profile's value ([`Profile::factors`]); `None` where no profile does.
    pub profile: Option<SetFactor>,
    /// The changes the ablation makes of it in a base config (a change equal to the base
    /// is left out by the ablation).
    pub changes: fn(&ExperimentConfig) -> Vec<Change>,
}

/// One change per value of `values`, named by `name`, made by `set`.
fn changes_of<T: Copy + 'static>(
    values: impl IntoIterator<Item = T>,
    name: impl Fn(T) -> String,
    set: fn(&mut ExperimentConfig, T),
) -> Vec<Change> {
    values
        .into_iter()
        .map(|v| {
            (
                name(v),
                Box::new(move |c: &mut ExperimentConfig| set(c, v)) as _,
            )
        })
        .collect()
}

/// Every factor, in the ablation's order: cheapest first (by what its configurations share
/// with the base), so that an interrupted ablation has the most configurations.
pub const FACTORS: [Factor; 13] = [
    Factor {
        name: "acting",
        key: "meta_test.acting",
        also: &[],
        profile: Some(|c, f| c.meta_test.acting = f.acting.into()),
        changes: |base| {
            let other = if base.meta_test.acting == "mean" {
                "cvar:0.15"
            } else {
                "mean"
            };
            changes_of([other], str::to_string, |c, a| {
                c.meta_test.acting = a.into()
            })
        },
    },
    Factor {
        name: "finetune-optimiser",
        key: "meta_test.finetune_optimiser",
        also: &[],
        profile: Some(|c, f| c.meta_test.finetune_optimiser = f.finetune_optimiser),
        changes: |_| {
            let values = [FinetuneOptimiser::One, FinetuneOptimiser::PerMinibatch];
            changes_of(
                values,
                |o| o.name().into(),
                |c, o| c.meta_test.finetune_optimiser = o,
            )
        },
    },
    Factor {
        name: "finetune-target",
        key: "meta_test.finetune_target",
        also: &[],
        profile: Some(|c, f| c.meta_test.finetune_target = f.finetune_target),
        changes: |_| {
            changes_of(
                FinetuneTarget::ALL,
                |t| t.name().into(),
                |c, t| c.meta_test.finetune_target = t,
            )
        },
    },
    Factor {
        name: "finetune-rows",
        key: "meta_test.finetune_rows",
        also: &[],
        profile: Some(|c, f| c.meta_test.finetune_rows = f.finetune_rows),
        changes: |_| {
            changes_of(
                FinetuneRows::ALL,
                |r| r.name().into(),
                |c, r| c.meta_test.finetune_rows = r,
            )
        },
    },
    Factor {
        name: "meta-budget",
        key: "meta.budget",
        also: &[],
        profile: Some(|c, f| c.meta.budget = f.budget),
        changes: |_| {
            let values = [
                MetaBudget::WholeSet,
                MetaBudget::Minibatch,
                MetaBudget::PerQueryMinibatch,
            ];
            changes_of(values, |b| b.to_string(), |c, b| c.meta.budget = b)
        },
    },
    Factor {
        name: "outer-loss",
        key: "meta.outer_loss",
        also: &[],
        profile: Some(|c, f| c.meta.outer_loss = f.outer_loss),
        changes: |_| {
            let values = [OuterLoss::Adapted, OuterLoss::Initial];
            changes_of(values, |o| o.name().into(), |c, o| c.meta.outer_loss = o)
        },
    },
    Factor {
        name: "td-loss",
        key: "learner.td_loss",
        also: &[],
        profile: Some(|c, f| c.learner.loss.td_loss = f.loss.td_loss),
        changes: |_| {
            let values = [TdLoss::Squared, TdLoss::Huber];
            changes_of(values, |t| t.to_string(), |c, t| c.learner.loss.td_loss = t)
        },
    },
    Factor {
        name: "convention",
        key: "learner.convention",
        also: &[],
        profile: Some(|c, f| c.learner.loss.convention = f.loss.convention),
        changes: |_| {
            let values = [
                LossConvention::Paper,
                LossConvention::Dabney,
                LossConvention::Authors,
            ];
            changes_of(
                values,
                |v| v.to_string(),
                |c, v| c.learner.loss.convention = v,
            )
        },
    },
    Factor {
        name: "behaviour",
        key: "data.behaviour",
        also: &[],
        profile: None,
        changes: |base| {
            let other = if base.data.behaviour == "dqn" {
                "eps-det:0.3"
            } else {
                "dqn"
            };
            changes_of([other], str::to_string, |c, b| c.data.behaviour = b.into())
        },
    },
    Factor {
        name: "alpha",
        key: "learner.alpha",
        also: &["learner.cql_weight"],
        profile: Some(|c, f| c.learner.loss.cql_weight = f.loss.cql_weight),
        changes: |_| {
            changes_of(
                [0.25, 4.0],
                |a| format!("{a}"),
                |c, a| c.learner.loss.cql_weight = a,
            )
        },
    },
    Factor {
        name: "collection-penalty",
        key: "data.collection_penalty",
        also: &[],
        profile: Some(|c, f| c.data.collection_penalty = f.collection_penalty),
        changes: |base| {
            let authors = base.data.collection_penalty == Some(1100.0);
            let other = if authors { None } else { Some(1100.0) };
            let name = |p: Option<f64>| p.map_or("300".to_string(), |p| format!("{p}"));
            changes_of([other], name, |c, p| c.data.collection_penalty = p)
        },
    },
    Factor {
        name: "data-window",
        key: "data.window",
        also: &[],
        profile: Some(|c, f| c.data.window = f.window),
        // The window picks rows of the online DQN's experience: a factor only of `dqn` data.
        changes: |base| {
            let dqn = base.data.behaviour == "dqn";
            let values = DataWindow::ALL.into_iter().filter(move |_| dqn);
            changes_of(values, |w| w.name().into(), |c, w| c.data.window = w)
        },
    },
    Factor {
        name: "fading",
        key: "data.fading",
        also: &[],
        profile: Some(|c, f| c.data.fading = f.fading),
        changes: |_| {
            let values = [Fading::None, Fading::Rayleigh];
            changes_of(values, |v| v.to_string(), |c, v| c.data.fading = v)
        },
    },
];

/// The factors a profile sets: each one's config key and setter.
fn profile_factors() -> impl Iterator<Item = (&'static str, SetFactor)> {
    FACTORS.iter().filter_map(|f| Some((f.key, f.profile?)))
}

/// Whether the TOML table sets the factor `f`, under its key or another name of it.
fn sets_factor(t: &toml::Table, f: &Factor) -> bool {
    std::iter::once(&f.key).chain(f.also).any(|k| has_key(t, k))
}

/// Whether the TOML table sets `section.key`.
fn has_key(t: &toml::Table, dotted: &str) -> bool {
    let (section, key) = dotted.split_once('.').expect("section.key");
    t.get(section)
        .and_then(|s| s.as_table())
        .is_some_and(|s| s.contains_key(key))
}

fn range_err<T: std::fmt::Display>(key: &str, got: T, allowed: &str) -> anyhow::Error {
    anyhow::anyhow!("config key `{key}` = {got}: must be {allowed}")
}

/// A sweep list: at most [`MAX_LIST`] entries, none twice (two equal entries would give
/// two jobs of one id).
fn check_list<T: PartialEq + std::fmt::Display>(key: &str, values: &[T]) -> Result<()> {
    if values.len() > MAX_LIST {
        return Err(range_err(
            key,
            format!("a list of {} entries", values.len()),
            &format!("a list of at most {MAX_LIST} entries"),
        ));
    }
    for (k, v) in values.iter().enumerate() {
        if values[..k].contains(v) {
            return Err(range_err(key, format!("{v} twice"), "distinct values"));
        }
    }
    Ok(())
}

fn check_count(key: &str, v: usize, lo: usize, hi: usize) -> Result<()> {
    if v < lo || v > hi {
        return Err(range_err(key, v, &format!("an integer in {lo}..={hi}")));
    }
    Ok(())
}

impl ExperimentConfig {
    /// The named preset.
    pub fn preset(name: &str) -> Result<Self> {
        let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name) else {
            refuse!(
                Setting::Preset,
                format!(" {name}: one of {}", preset_names())
            );
        };
        Self::from_toml(text).with_context(|| format!("embedded preset `{name}`"))
    }

    /// Parses and validates a TOML config. The factor keys it does not set take the value
    /// of its `profile` ([`crate::profile`]).
    pub fn from_toml(text: &str) -> Result<Self> {
        let mut c: ExperimentConfig = toml::from_str(text).map_err(|e| {
            // Rust type names mean nothing to a user: say what a value must be.
            let msg = e
                .to_string()
                .replace("expected usize", "expected a non-negative integer")
                .replace("expected u64", "expected a non-negative integer")
                .replace("expected f64", "expected a number")
                .replace("expected a boolean", "expected true or false");
            anyhow::anyhow!("{msg}")
        })?;
        let table: toml::Table = toml::from_str(text).context("the config as a TOML table")?;
        let f = c.profile.factors();
        for factor in &FACTORS {
            if let Some(set) = factor.profile
                && !sets_factor(&table, factor)
            {
                set(&mut c, &f);
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Sets `profile` and every factor to its value (`--profile`: stronger than the keys of
    /// a file, see [`crate::profile`]).
    pub fn apply_profile(&mut self, p: Profile) {
        self.profile = p;
        let f = p.factors();
        for (_, set) in profile_factors() {
            set(self, &f);
        }
    }

    /// The config keys of the factors a profile sets.
    pub fn factor_keys() -> Vec<&'static str> {
        profile_factors().map(|(k, _)| k).collect()
    }

    /// The config a front end selects: the file `file`, else the preset `preset` (`quick`
    /// when neither), with `profile` applied over it and `seeds` over its
    /// `meta_test.seeds`, each checked.
    pub fn select(
        preset: Option<&str>,
        file: Option<&std::path::Path>,
        profile: Option<Profile>,
        seeds: Option<usize>,
    ) -> Result<Self> {
        let mut c = match file {
            Some(p) => Self::from_file(p)?,
            None => Self::preset(preset.unwrap_or("quick"))?,
        };
        if let Some(p) = profile {
            c.apply_profile(p);
            c.validate()
                .map_err(|e| refusal!(Setting::Profile, "").caused_by(e))?;
        }
        if let Some(s) = seeds {
            c.meta_test.seeds = s;
            c.validate()
                .map_err(|e| refusal!(Setting::Seeds, "").caused_by(e))?;
        }
        Ok(c)
    }

    /// Reads and validates a TOML config file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text =
            uav_env::textfile::read_bounded(path, "config", uav_env::textfile::MAX_TEXT_BYTES)
                .map_err(|e| {
                    refusal!(Setting::Config, format!(" {}: cannot read", path.display()))
                        .caused_by(e)
                })?;
        Self::from_toml(&text).map_err(|e| {
            refusal!(Setting::Config, format!(" {}", path.display()))
                .caused_by(anyhow::anyhow!(uav_env::textfile::short(format!("{e:#}"))))
                .into()
        })
    }

    /// The resolved TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config serializes")
    }

    /// The behaviour policy.
    pub fn behaviour(&self) -> Result<Behaviour> {
        let b: Behaviour = self.data.behaviour.parse().map_err(|e| {
            anyhow::anyhow!(
                "config key `data.behaviour` = {:?}: {e} (allowed: dqn, random, det, eps-det:ε with ε in [0, 1])",
                self.data.behaviour
            )
        })?;
        b.validate()
            .map_err(|e| anyhow::anyhow!("config key `data.behaviour`: {e}"))?;
        Ok(b)
    }

    /// The acting rule of the main rows.
    pub fn acting(&self) -> Result<Risk> {
        self.meta_test.acting.parse().map_err(|e| {
            anyhow::anyhow!(
                "config key `meta_test.acting` = {:?}: {e}",
                self.meta_test.acting
            )
        })
    }

    /// Rows of each test task's fine-tune data (support + query).
    pub fn full_rows(&self) -> usize {
        self.data.support + self.data.query
    }

    /// Checks every field, naming the first bad key and its allowed values.
    pub fn validate(&self) -> Result<()> {
        let d = &self.data;
        if self.name.trim().is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(range_err(
                "name",
                format!("{:?}", self.name),
                "a non-empty name of letters, digits, '-', '_' or '.'",
            ));
        }
        self.validate_data()?;
        let l = &self.learner;
        if l.hidden.is_empty() || l.hidden.len() > 16 {
            return Err(range_err(
                "learner.hidden",
                format!("{:?}", l.hidden),
                "1 to 16 widths",
            ));
        }
        for &w in &l.hidden {
            check_count("learner.hidden", w, 1, MAX_WIDTH)?;
        }
        if !(l.loss.cql_weight.is_finite() && l.loss.cql_weight >= 0.0) {
            return Err(range_err(
                "learner.alpha",
                l.loss.cql_weight,
                "a finite number ≥ 0",
            ));
        }
        let m = &self.meta;
        check_count("meta.epochs", m.epochs, 1, MAX_EPOCHS)?;
        check_count("meta.tasks_per_epoch", m.tasks_per_epoch, 1, d.train_tasks)?;
        self.validate_meta_test()?;
        self.validate_figures()
    }

    /// Checks `data.*`.
    fn validate_data(&self) -> Result<()> {
        let d = &self.data;
        check_count("data.train_tasks", d.train_tasks, 1, MAX_TASKS)?;
        check_count("data.test_tasks", d.test_tasks, 1, MAX_TASKS)?;
        check_count("data.support", d.support, 1, MAX_ROWS)?;
        check_count("data.query", d.query, 1, MAX_ROWS)?;
        check_count("data.dqn_episodes", d.dqn_episodes, 1, 1_000_000)?;
        let behaviour = self.behaviour()?;
        if d.window != DataWindow::default() && !matches!(behaviour, Behaviour::Dqn { .. }) {
            bail!(
                "data.window = {:?} has no effect with data.behaviour = {:?}: the window picks rows of the online DQN's experience, which only `dqn` data has; remove the key or use behaviour `dqn`",
                d.window.name(),
                d.behaviour
            );
        }
        if let Some(p) = d.collection_penalty
            && !(p.is_finite() && p >= 0.0)
        {
            return Err(range_err(
                "data.collection_penalty",
                p,
                "a finite number ≥ 0 (the env's penalty is 300; the authors collected at 1100)",
            ));
        }
        if let Some(p) = d.collection_penalty {
            let mut c = uav_env::EnvConfig::paper();
            c.penalty = p;
            c.validate().map_err(|e| {
                range_err(
                    "data.collection_penalty",
                    p,
                    &format!("a penalty whose rewards are computable ({e})"),
                )
            })?;
        }
        Ok(())
    }

    /// Checks `meta_test.*`.
    fn validate_meta_test(&self) -> Result<()> {
        let t = &self.meta_test;
        check_count("meta_test.curve_epochs", t.curve_epochs, 1, MAX_EPOCHS)?;
        check_count("meta_test.table_epoch", t.table_epoch, 0, t.curve_epochs)?;
        check_count("meta_test.episodes", t.episodes, 1, MAX_EPISODES)?;
        check_count("meta_test.seeds", t.seeds, 1, MAX_SEEDS)?;
        self.acting()?;
        if let Some(list) = &t.algorithms {
            if list.is_empty() {
                bail!(
                    "meta_test.algorithms = []: list at least one of {} (or leave the key out for all)",
                    EVALUATED.join(", ")
                );
            }
            for (k, name) in list.iter().enumerate() {
                if !EVALUATED.contains(&name.as_str()) {
                    bail!(
                        "meta_test.algorithms[{k}] = {name:?}: allowed {}",
                        EVALUATED.join(", ")
                    );
                }
                if list[..k].contains(name) {
                    bail!("meta_test.algorithms[{k}] = {name:?}: listed twice");
                }
            }
            if self.figures.enabled {
                for needed in ["m-ctde-cqr", "ctde-cqr"] {
                    if !list.iter().any(|n| n == needed) {
                        bail!(
                            "meta_test.algorithms lacks {needed:?}, which the Fig. 2 sweeps evaluate: add it, or set figures.enabled = false"
                        );
                    }
                }
            }
        }
        if let Some(b) = t.cvar_rows_beta
            && !(b > 0.0 && b <= 1.0)
        {
            return Err(range_err(
                "meta_test.cvar_rows_beta",
                b,
                "a number in (0, 1]",
            ));
        }
        if let Some(pts) = &t.curve_points {
            check_list("meta_test.curve_points", pts)?;
        }
        if let Some(pts) = &t.curve_points
            && let Some(&e) = pts.iter().find(|&&e| e > t.curve_epochs)
        {
            return Err(range_err(
                "meta_test.curve_points",
                e,
                &format!("epochs in 0..={} (meta_test.curve_epochs)", t.curve_epochs),
            ));
        }
        Ok(())
    }

    /// Checks `figures.*` (only where the Fig. 2 sweeps run).
    fn validate_figures(&self) -> Result<()> {
        let (d, t) = (&self.data, &self.meta_test);
        let f = &self.figures;
        if f.enabled {
            check_count("figures.fig2_epochs", f.fig2_epochs, 1, t.curve_epochs)?;
            check_list("figures.sizes", &f.sizes)?;
            for (k, &r) in f.sizes.iter().enumerate() {
                if r >= self.full_rows() {
                    bail!(
                        "figures.sizes[{k}] = {r}: must be below the dataset's {} rows (data.support + data.query; the full dataset is the main evaluation's)",
                        self.full_rows()
                    );
                }
            }
            check_list("figures.task_counts", &f.task_counts)?;
            check_list("figures.lambdas", &f.lambdas)?;
            for &r in &f.sizes {
                check_count("figures.sizes", r, 1, MAX_ROWS)?;
            }
            for &n in &f.task_counts {
                check_count("figures.task_counts", n, 0, d.train_tasks)?;
            }
            self.validate_lambda_sweep()?;
        }
        Ok(())
    }

    /// Checks the Fig. 2c sweep: at least one λ, each finite and ≥ 0 (what a task accepts;
    /// the paper's tasks draw λ from {100, 200, …, 1000}), no value twice, and
    /// 1 ≤ `lambda_tasks` ≤ `test_tasks` (the sweep reuses test layouts).
    fn validate_lambda_sweep(&self) -> Result<()> {
        let f = &self.figures;
        if f.lambdas.is_empty() {
            return Err(range_err(
                "figures.lambdas",
                "[]",
                "at least one λ (finite, ≥ 0; the paper's tasks use 100, 200, …, 1000)",
            ));
        }
        if let Some(l) = f.lambdas.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
            return Err(range_err(
                "figures.lambdas",
                l,
                "finite numbers ≥ 0 (the paper's tasks use 100, 200, …, 1000)",
            ));
        }
        for (k, l) in f.lambdas.iter().enumerate() {
            if f.lambdas[..k].contains(l) {
                return Err(range_err(
                    "figures.lambdas",
                    format!("{l} twice"),
                    "distinct values",
                ));
            }
        }
        check_count(
            "figures.lambda_tasks",
            f.lambda_tasks,
            1,
            self.data.test_tasks,
        )
    }

    /// Whether `meta_test.algorithms` lets the algorithm of file-system name `slug` be
    /// evaluated (every one when the key is absent).
    pub fn evaluates(&self, slug: &str) -> bool {
        self.meta_test
            .algorithms
            .as_ref()
            .is_none_or(|l| l.iter().any(|n| n == slug))
    }

    /// The fine-tune epochs at which the curves are evaluated: every epoch, or 0, the
    /// configured points, the table epoch, the Fig. 2 epoch and the last.
    pub fn eval_epochs(&self) -> Vec<usize> {
        let t = &self.meta_test;
        match &t.curve_points {
            None => (0..=t.curve_epochs).collect(),
            Some(pts) => {
                let mut v = pts.clone();
                v.extend([0, t.table_epoch, t.curve_epochs]);
                if self.figures.enabled {
                    v.push(self.figures.fig2_epochs);
                }
                v.sort_unstable();
                v.dedup();
                v
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_factor_has_a_name_and_a_config_key_of_its_own() {
        let mut c = ExperimentConfig::preset("quick").unwrap();
        c.apply_profile(Profile::Authors);
        let t: toml::Table = toml::from_str(&c.to_toml()).unwrap();
        let (mut names, mut keys) = (
            std::collections::HashSet::new(),
            std::collections::HashSet::new(),
        );
        for f in &FACTORS {
            assert!(has_key(&t, f.key), "{}: no such config key", f.key);
            assert!(names.insert(f.name), "factor name {} twice", f.name);
            assert!(keys.insert(f.key), "config key {} of two factors", f.key);
            // Each change of the base changes the key it names, and only that key.
            let base: toml::Table = toml::from_str(&c.to_toml()).unwrap();
            for (value, edit) in (f.changes)(&c) {
                let mut changed = c.clone();
                edit(&mut changed);
                let after: toml::Table = toml::from_str(&changed.to_toml()).unwrap();
                for (section, keys) in &base {
                    for (k, v) in keys.as_table().into_iter().flatten() {
                        let now = after.get(section).and_then(|s| s.get(k));
                        if format!("{section}.{k}") != f.key {
                            assert_eq!(now, Some(v), "{} = {value} changed {section}.{k}", f.name);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn presets_validate_and_round_trip() {
        for (name, _) in PRESETS {
            let c = ExperimentConfig::preset(name).unwrap();
            assert_eq!(c.name, name);
            let back = ExperimentConfig::from_toml(&c.to_toml()).unwrap();
            assert_eq!(back, c, "{name}");
        }
        let e = ExperimentConfig::preset("huge").unwrap_err().to_string();
        assert!(e.contains("tiny, quick, medium, paper"), "{e}");
    }

    #[test]
    fn the_conservative_weight_is_read_by_either_name_and_written_as_before() {
        let base = ExperimentConfig::preset("tiny").unwrap().to_toml();
        assert!(base.contains("\nalpha = 1.0\n"), "{base}");
        let renamed = base.replace("\nalpha = 1.0\n", "\ncql_weight = 2.5\n");
        let c = ExperimentConfig::from_toml(&renamed).unwrap();
        assert_eq!(c.learner.loss.cql_weight, 2.5);
        assert!(c.to_toml().contains("\nalpha = 2.5\n"));
        let both = base.replace("\nalpha = 1.0\n", "\nalpha = 1.0\ncql_weight = 2.5\n");
        let e = ExperimentConfig::from_toml(&both).unwrap_err().to_string();
        assert!(e.contains("duplicate") && e.contains("alpha"), "{e}");
    }

    #[test]
    fn quick_is_the_papers_experiment() {
        let c = ExperimentConfig::preset("quick").unwrap();
        assert_eq!(c.data.behaviour, "dqn");
        assert_eq!(c.learner.loss.convention, LossConvention::Paper);
        assert_eq!(c.learner.loss.cql_weight, 1.0);
        assert_eq!(c.learner.loss.td_loss, TdLoss::Squared);
        assert_eq!(c.meta.budget, MetaBudget::WholeSet);
        assert_eq!(c.meta_test.acting, "mean");
        assert_eq!(c.meta_test.cvar_rows_beta, Some(0.15));
    }

    fn err(edit: impl Fn(&mut toml::Table)) -> String {
        let c = ExperimentConfig::preset("tiny").unwrap();
        let mut t: toml::Table = toml::from_str(&c.to_toml()).unwrap();
        edit(&mut t);
        format!(
            "{:#}",
            ExperimentConfig::from_toml(&toml::to_string(&t).unwrap()).unwrap_err()
        )
    }

    fn section<'a>(t: &'a mut toml::Table, s: &str) -> &'a mut toml::Table {
        t.get_mut(s).unwrap().as_table_mut().unwrap()
    }

    #[test]
    fn bad_configs_name_the_key() {
        let e = err(|t| {
            section(t, "meta").insert("epoch".into(), 3.into());
        });
        assert!(
            e.contains("unknown field `epoch`") && e.contains("epochs"),
            "{e}"
        );
        let e = err(|t| {
            section(t, "learner").insert("convention".into(), "mine".into());
        });
        assert!(e.contains("mine") && e.contains("paper"), "{e}");
        let e = err(|t| {
            section(t, "data").insert("behaviour".into(), "greedy".into());
        });
        assert!(e.contains("data.behaviour") && e.contains("dqn"), "{e}");
        let e = err(|t| {
            section(t, "data").insert("train_tasks".into(), 0.into());
        });
        assert!(
            e.contains("data.train_tasks") && e.contains("1..=10000"),
            "{e}"
        );
        let e = err(|t| {
            section(t, "learner").insert("alpha".into(), (-1.0).into());
        });
        assert!(e.contains("learner.alpha"), "{e}");
        let e = err(|t| {
            section(t, "meta_test").insert("episodes".into(), "many".into());
        });
        assert!(e.contains("episodes") && e.contains("integer"), "{e}");
        let e = err(|t| {
            section(t, "learner")
                .insert("hidden".into(), toml::Value::Array(vec![1_000_000.into()]));
        });
        assert!(e.contains("learner.hidden") && e.contains("65536"), "{e}");
        let e = err(|t| {
            section(t, "meta_test").insert("acting".into(), "cvar:2".into());
        });
        assert!(e.contains("meta_test.acting"), "{e}");
        let e = err(|t| {
            section(t, "figures").insert(
                "lambdas".into(),
                toml::Value::Array(vec![100.0.into(), 100.0.into()]),
            );
        });
        assert!(e.contains("figures.lambdas") && e.contains("twice"), "{e}");
        let e = ExperimentConfig::from_toml("name = [")
            .unwrap_err()
            .to_string();
        assert!(!e.is_empty());
    }

    /// A config without the factor keys: the file as it was before they existed.
    fn without_factors(name: &str) -> toml::Table {
        let c = ExperimentConfig::preset(name).unwrap();
        let mut t: toml::Table = toml::from_str(&c.to_toml()).unwrap();
        t.remove("profile");
        for key in ExperimentConfig::factor_keys() {
            let (s, k) = key.split_once('.').unwrap();
            section(&mut t, s).remove(k);
        }
        t
    }

    #[test]
    fn old_configs_read_as_the_paper_profile() {
        for (name, _) in PRESETS {
            let t = without_factors(name);
            let c = ExperimentConfig::from_toml(&toml::to_string(&t).unwrap()).unwrap();
            assert_eq!(c, ExperimentConfig::preset(name).unwrap(), "{name}");
            assert_eq!(c.profile, Profile::Paper);
            assert_eq!(c.meta.outer_loss, OuterLoss::Adapted);
            assert_eq!(c.meta_test.finetune_optimiser, FinetuneOptimiser::One);
            assert_eq!(c.meta_test.finetune_target, FinetuneTarget::Copy);
            assert_eq!(c.meta_test.finetune_rows, FinetuneRows::SupportQuery);
            assert_eq!(c.data.window, DataWindow::Authors);
            assert_eq!(c.data.fading, Fading::None);
        }
        // The paper profile is the serde defaults, key by key.
        let mut c = ExperimentConfig::preset("quick").unwrap();
        let before = c.clone();
        c.apply_profile(Profile::Paper);
        assert_eq!(c, before);
        // Every factor is written out.
        let text = before.to_toml();
        for key in ExperimentConfig::factor_keys() {
            let k = key.split_once('.').unwrap().1;
            if k != "collection_penalty" {
                assert!(text.contains(&format!("\n{k} = ")), "{k} missing:\n{text}");
            }
        }
        assert!(text.contains("profile = \"paper\""), "{text}");
    }

    #[test]
    fn the_authors_profile_sets_every_factor_and_explicit_keys_win() {
        let f = Profile::Authors.factors();
        let check = |c: &ExperimentConfig| {
            assert_eq!(c.profile, Profile::Authors);
            assert_eq!(c.data.collection_penalty, Some(1100.0));
            assert_eq!(c.learner.loss.convention, LossConvention::Authors);
            assert_eq!(c.meta.outer_loss, OuterLoss::Initial);
            assert_eq!(
                c.meta_test.finetune_optimiser,
                FinetuneOptimiser::PerMinibatchCtde
            );
            assert_eq!(c.meta_test.finetune_target, FinetuneTarget::Independent);
            assert_eq!(c.meta_test.finetune_rows, FinetuneRows::Support);
            assert_eq!(c.data.window, f.window);
            assert_eq!(c.meta_test.acting, "mean");
        };
        // In a file: `profile` fills the keys the file does not set.
        let mut t = without_factors("tiny");
        t.insert("profile".into(), "authors".into());
        let c = ExperimentConfig::from_toml(&toml::to_string(&t).unwrap()).unwrap();
        check(&c);
        // The scale is the preset's.
        let tiny = ExperimentConfig::preset("tiny").unwrap();
        assert_eq!(
            (
                &c.data.behaviour,
                c.data.support,
                c.meta.epochs,
                c.meta_test.episodes
            ),
            (
                &tiny.data.behaviour,
                tiny.data.support,
                tiny.meta.epochs,
                tiny.meta_test.episodes
            )
        );
        // Its resolved file reads back as itself.
        assert_eq!(ExperimentConfig::from_toml(&c.to_toml()).unwrap(), c);
        // A key the file sets wins over the profile.
        section(&mut t, "meta_test").insert("finetune_rows".into(), "support-query".into());
        section(&mut t, "meta").insert("outer_loss".into(), "adapted".into());
        let c = ExperimentConfig::from_toml(&toml::to_string(&t).unwrap()).unwrap();
        assert_eq!(c.meta_test.finetune_rows, FinetuneRows::SupportQuery);
        assert_eq!(c.meta.outer_loss, OuterLoss::Adapted);
        assert_eq!(c.learner.loss.convention, LossConvention::Authors);
        // `--profile` is stronger than the keys of the preset or file.
        let mut c = tiny.clone();
        c.learner.loss.convention = LossConvention::Dabney;
        c.apply_profile(Profile::Authors);
        check(&c);
        assert_eq!(c.meta.epochs, tiny.meta.epochs);
    }

    #[test]
    fn unknown_factor_values_name_the_key_and_the_allowed_values() {
        let cases: [(&str, &str, &[&str]); 7] = [
            ("meta", "outer_loss", &["adapted", "initial"]),
            (
                "meta_test",
                "finetune_optimiser",
                &["one", "per-minibatch", "per-minibatch-ctde"],
            ),
            ("meta_test", "finetune_target", &["copy", "independent"]),
            ("meta_test", "finetune_rows", &["support-query", "support"]),
            ("data", "window", &["authors", "final"]),
            ("data", "fading", &["none", "rayleigh"]),
            ("", "profile", &["paper", "authors"]),
        ];
        for (sec, key, allowed) in cases {
            let e = err(|t| {
                let t = if sec.is_empty() { t } else { section(t, sec) };
                t.insert(key.into(), "bogus".into());
            });
            assert!(e.contains(key) && e.contains("bogus"), "{key}: {e}");
            for a in allowed {
                assert!(e.contains(&format!("`{a}`")), "{key}: {a} not in {e}");
            }
        }
    }

    #[test]
    fn curve_points_keep_the_epochs_the_outputs_need() {
        let mut c = ExperimentConfig::preset("quick").unwrap();
        assert_eq!(c.eval_epochs().len(), c.meta_test.curve_epochs + 1);
        c.meta_test.curve_points = Some(vec![5, 10]);
        assert_eq!(c.eval_epochs(), vec![0, 5, 10, 20, 30]);
    }
}
