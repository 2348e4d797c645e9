//! The settings of a reproduction, as a TOML file ([`ExperimentConfig`]).
//!
//! The named presets are such files, embedded in the binary (`presets/*.toml`): `tiny` (CI
//! smoke test, seconds; cheap `eps-det` data), `quick` (the default: the paper's experiment
//! at reduced scale), `medium` (the paper's data sizes, episodes and seeds on 10 test tasks)
//! and `paper` (design §5). `reproduce --config FILE.toml` reads any of their fields; a key
//! that does not exist, a value of the wrong type or out of range is an error naming the key
//! and what is allowed. Every deviation from the paper is one of these named settings, and
//! the run directory keeps the resolved file (`config.toml`). The settings in which the
//! authors' code differs from the paper (the *factors*) also come as a whole: `profile =
//! "authors"` gives each factor key the file does not set the authors' value
//! ([`crate::profile`]).

use anyhow::{Context, Result, bail};
use cqr_learn::Risk;
use cqr_learn::loss::{LossConvention, LossSettings, TdLoss};
use cqr_learn::maml::{MetaBudget, MetaGradMode, OuterLoss};
use serde::{Deserialize, Serialize};
use uav_env::{Behaviour, Fading};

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
    ("tiny", include_str!("../presets/tiny.toml")),
    ("quick", include_str!("../presets/quick.toml")),
    ("medium", include_str!("../presets/medium.toml")),
    ("paper", include_str!("../presets/paper.toml")),
    ("paper-table1", include_str!("../presets/paper-table1.toml")),
    (
        "meta-question",
        include_str!("../presets/meta-question.toml"),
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

/// The datasets (design §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Train tasks (paper 10).
    pub train_tasks: usize,
    /// Unseen test tasks (paper 100).
    pub test_tasks: usize,
    /// Support transitions per task (paper 3,000).
    pub support: usize,
    /// Query transitions per task (paper 3,000).
    pub query: usize,
    /// Behaviour policy: `dqn` (the paper's online DQN experience), `random`, `det` or
    /// `eps-det:ε`.
    pub behaviour: String,
    /// With `dqn`: online episodes per task (paper 300).
    #[serde(default = "default_dqn_episodes")]
    pub dqn_episodes: usize,
    /// Risk penalty under which the datasets' rewards are computed, if not the env's 300
    /// (the authors collected at 1100 and evaluate at 300). Recorded in every dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collection_penalty: Option<f64>,
    /// With `dqn`: the rows of the experience kept, `authors` (their 22,000–28,000 of
    /// 30,000; default) or `final` (the last support + query rows). No effect on the other
    /// behaviours.
    #[serde(default)]
    pub window: DataWindow,
    /// Fading of the env the datasets are collected in and the policies evaluated in (the
    /// evaluation runs the datasets' env): `none` (the authors' env; default) or `rayleigh`.
    #[serde(default)]
    pub fading: Fading,
}

fn default_dqn_episodes() -> usize {
    300
}

/// The learner: networks and loss (design §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerSettings {
    /// Hidden widths of the Q-networks (paper 256, 256).
    pub hidden: Vec<usize>,
    /// Quantile-loss convention: `paper` (the paper's equations), `dabney` or `authors`.
    #[serde(default)]
    pub convention: LossConvention,
    /// Conservative weight α (paper 1); `alpha` in the file.
    #[serde(default = "one", rename = "alpha")]
    pub cql_weight: f64,
    /// TD loss of DQN and CQL: `squared` (paper, authors) or `huber` (d3rlpy, usual DQN).
    #[serde(default)]
    pub td_loss: TdLoss,
}

fn one() -> f64 {
    1.0
}

impl LearnerSettings {
    /// Its loss settings.
    pub fn loss(&self) -> LossSettings {
        LossSettings {
            convention: self.convention,
            cql_weight: self.cql_weight,
            td_loss: self.td_loss,
        }
    }
}

/// Meta-training (design §4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaSettings {
    /// Meta-epochs (paper 100).
    pub epochs: usize,
    /// Tasks sampled per meta-epoch (paper 5).
    pub tasks_per_epoch: usize,
    /// Meta-gradient: `fd-hvp` (second order) or `first-order`.
    #[serde(default)]
    pub mode: MetaGradMode,
    /// Data of one meta-epoch: `whole-set` (Algorithm 1: inner step and meta-gradient over
    /// the whole support and query sets, one outer step), `minibatch` (one 64-row minibatch
    /// per task) or `per-query-minibatch` (one outer step per query minibatch).
    #[serde(default)]
    pub budget: MetaBudget,
    /// Where the query loss is taken: `adapted` (at θ′, MAML; default) or `initial` (at θ,
    /// the authors' code: a multi-task initialisation).
    #[serde(default)]
    pub outer_loss: OuterLoss,
    /// Which train tasks a seed meta-trains on: `shared` (every seed on the same
    /// `data.train_tasks` tasks, drawn from the base seed; default, the paper's protocol) or
    /// `per-seed` (seed s on its own `data.train_tasks` tasks, drawn with the
    /// [`uav_env::protocol::salt::SEED_TRAIN_TASKS`] salt, so an interval over seeds also
    /// covers the draw of the train tasks).
    #[serde(default, skip_serializing_if = "TrainTaskDraw::is_shared")]
    pub train_tasks: TrainTaskDraw,
}

/// Which train tasks each seed meta-trains on (`meta.train_tasks`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainTaskDraw {
    /// Every seed on the same train tasks, drawn from the base seed (one collection).
    #[default]
    Shared,
    /// Seed s on its own train tasks, drawn from `splitmix64(base ^ SEED_TRAIN_TASKS ^ (s
    /// << 16))`, collected once (`data-seed-K/`) and shared by that seed's learners.
    PerSeed,
}

impl TrainTaskDraw {
    /// `shared` or `per-seed`.
    pub fn name(self) -> &'static str {
        match self {
            TrainTaskDraw::Shared => "shared",
            TrainTaskDraw::PerSeed => "per-seed",
        }
    }

    /// Whether it is the default, `shared`.
    pub fn is_shared(&self) -> bool {
        *self == TrainTaskDraw::Shared
    }
}

/// The meta-test protocol (design §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaTestSettings {
    /// Fine-tune epochs of the curves (Fig. 1; paper 50).
    pub curve_epochs: usize,
    /// The epoch Table I reports (paper 20).
    pub table_epoch: usize,
    /// Greedy episodes per evaluation (paper 100).
    pub episodes: usize,
    /// Seeds (independent meta-trainings, inits, fine-tunes and episode draws).
    pub seeds: usize,
    /// Acting rule of the main rows: `mean` (the paper's) or `cvar:β`.
    #[serde(default = "default_acting")]
    pub acting: String,
    /// The algorithms evaluated, by file-system name (`rw`, `det`, `i-dqn`, …,
    /// `m-ctde-cqr`; [`EVALUATED`]); absent: all of Table I. A meta algorithm is
    /// meta-trained only when it is listed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub algorithms: Option<Vec<String>>,
    /// β of the extra risk-averse rows of the CQR learners (design §5.1); absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cvar_rows_beta: Option<f64>,
    /// Evaluate the curves only at these fine-tune epochs (besides 0 and the table epoch);
    /// absent: every epoch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve_points: Option<Vec<usize>>,
    /// The fine-tune's Adam: `one` for the fine-tune (default), `per-minibatch` (a new Adam
    /// every minibatch, every learner) or `per-minibatch-ctde` (the authors' files: a new
    /// Adam every minibatch for the CTDE learners, one for the independent ones).
    #[serde(default)]
    pub finetune_optimiser: FinetuneOptimiser,
    /// The fine-tune's target network at step 0: `copy` of the online network (default) or
    /// `independent` (the authors': a random init of its own for plain learners; the
    /// meta-training's own target, θ, for meta learners).
    #[serde(default)]
    pub finetune_target: FinetuneTarget,
    /// Rows of each test task the fine-tune trains on: `support-query` (default) or
    /// `support` (the authors').
    #[serde(default)]
    pub finetune_rows: FinetuneRows,
}

fn default_acting() -> String {
    "mean".into()
}

/// The Fig. 2 sweeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureSettings {
    /// Run the Fig. 2 sweeps at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Fig. 2a: fine-tune dataset sizes (support + query rows of each test task).
    pub sizes: Vec<usize>,
    /// Fig. 2b: numbers of train tasks for meta-training (0 = random init).
    pub task_counts: Vec<usize>,
    /// Fine-tune epochs of the Fig. 2 points (paper 50).
    pub fig2_epochs: usize,
    /// Fig. 2c: the λ values of the sweep, applied to the same test layouts.
    pub lambdas: Vec<f64>,
    /// Fig. 2c: test layouts per λ (the first `lambda_tasks` test tasks).
    pub lambda_tasks: usize,
}

fn yes() -> bool {
    true
}

/// Sets one factor of a config to a profile's value.
type SetFactor = fn(&mut ExperimentConfig, &Factors);

/// Every factor a profile sets: its config key (`section.key`) and its setter.
const FACTORS: [(&str, SetFactor); 12] = [
    ("data.collection_penalty", |c, f| {
        c.data.collection_penalty = f.collection_penalty
    }),
    ("data.window", |c, f| c.data.window = f.window),
    ("data.fading", |c, f| c.data.fading = f.fading),
    ("learner.convention", |c, f| {
        c.learner.convention = f.loss.convention
    }),
    ("learner.alpha", |c, f| {
        c.learner.cql_weight = f.loss.cql_weight
    }),
    ("learner.td_loss", |c, f| c.learner.td_loss = f.loss.td_loss),
    ("meta.budget", |c, f| c.meta.budget = f.budget),
    ("meta.outer_loss", |c, f| c.meta.outer_loss = f.outer_loss),
    ("meta_test.acting", |c, f| {
        c.meta_test.acting = f.acting.into()
    }),
    ("meta_test.finetune_optimiser", |c, f| {
        c.meta_test.finetune_optimiser = f.finetune_optimiser
    }),
    ("meta_test.finetune_target", |c, f| {
        c.meta_test.finetune_target = f.finetune_target
    }),
    ("meta_test.finetune_rows", |c, f| {
        c.meta_test.finetune_rows = f.finetune_rows
    }),
];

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
        for (key, set) in FACTORS {
            if !has_key(&table, key) {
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
        for (_, set) in FACTORS {
            set(self, &f);
        }
    }

    /// The config keys of the factors a profile sets.
    pub fn factor_keys() -> Vec<&'static str> {
        FACTORS.iter().map(|(k, _)| *k).collect()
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
        if !(l.cql_weight.is_finite() && l.cql_weight >= 0.0) {
            return Err(range_err(
                "learner.alpha",
                l.cql_weight,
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
    fn quick_is_the_papers_experiment() {
        let c = ExperimentConfig::preset("quick").unwrap();
        assert_eq!(c.data.behaviour, "dqn");
        assert_eq!(c.learner.convention, LossConvention::Paper);
        assert_eq!(c.learner.cql_weight, 1.0);
        assert_eq!(c.learner.td_loss, TdLoss::Squared);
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
            assert_eq!(c.learner.convention, LossConvention::Authors);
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
        assert_eq!(c.learner.convention, LossConvention::Authors);
        // `--profile` is stronger than the keys of the preset or file.
        let mut c = tiny.clone();
        c.learner.convention = LossConvention::Dabney;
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
