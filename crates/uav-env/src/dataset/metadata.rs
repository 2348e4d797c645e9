//! What a dataset file says about itself: task, env config, behaviour policy, seed and
//! the split sizes ([`DatasetMeta`]), stored as MCAP `Metadata` records.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::error::{DatasetError, DatasetResult};
use crate::config::EnvConfig;
use crate::error::{Error, Result};
use crate::task::Task;

/// The policy that produced a dataset, with its settings.
///
/// Text form (CLI `--behaviour`, [`std::str::FromStr`]): `random`, `det`, `eps-det:ε`
/// (ε in [0, 1]) or `dqn`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Behaviour {
    /// Uniformly random actions (the weakest tier).
    Random,
    /// The paper's deterministic shortest-path scheduler (ignores risk).
    Det,
    /// ε-mixture: each UAV, each step, acts uniformly at random with probability
    /// `epsilon` and like `det` otherwise (`eps-det:0` is `det`, `eps-det:1` is `random`).
    EpsDet {
        /// Probability of a random action, in [0, 1].
        epsilon: f64,
    },
    /// The paper's online DQN behaviour (design §3), trained by `cqr-learn`; `settings`
    /// holds the trainer's resolved config as written by its producer.
    Dqn {
        /// The DQN trainer's settings (free-form JSON; `null` until resolved).
        #[serde(default)]
        settings: serde_json::Value,
    },
}

impl Behaviour {
    /// Short name: `random`, `det`, `eps-det:0.3`, `dqn`.
    pub fn label(&self) -> String {
        match self {
            Behaviour::Random => "random".into(),
            Behaviour::Det => "det".into(),
            Behaviour::EpsDet { epsilon } => format!("eps-det:{epsilon}"),
            Behaviour::Dqn { .. } => "dqn".into(),
        }
    }

    /// Whether a dataset file's behaviour (`self`) is a collection's: equal, or for `dqn`
    /// equal settings apart from the per-task `seed` (filled in per task).
    pub fn same_settings(&self, collection: &Behaviour) -> bool {
        match (self, collection) {
            (Behaviour::Dqn { settings: a }, Behaviour::Dqn { settings: b }) => {
                let strip = |v: &serde_json::Value| {
                    let mut v = v.clone();
                    if let Some(o) = v.as_object_mut() {
                        o.remove("seed");
                    }
                    v
                };
                strip(a) == strip(b)
            }
            (a, b) => a == b,
        }
    }

    /// Checks the settings' ranges.
    pub fn validate(&self) -> Result<()> {
        if let Behaviour::EpsDet { epsilon } = self
            && !(0.0..=1.0).contains(epsilon)
        {
            return Err(Error::config(
                "behaviour",
                format!("eps-det:{epsilon}"),
                "ε must be a number in [0, 1], e.g. eps-det:0.3",
            ));
        }
        Ok(())
    }
}

impl std::fmt::Display for Behaviour {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}

impl std::str::FromStr for Behaviour {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        const ALLOWED: &str = "one of: random, det, eps-det:ε (ε in [0, 1], e.g. eps-det:0.3), dqn";
        let b = match s {
            "random" => Behaviour::Random,
            "det" => Behaviour::Det,
            "dqn" => Behaviour::Dqn {
                settings: serde_json::Value::Null,
            },
            _ => match s.strip_prefix("eps-det:") {
                Some(eps) => {
                    let epsilon: f64 = eps
                        .trim()
                        .parse()
                        .map_err(|_| Error::config("behaviour", s, ALLOWED))?;
                    Behaviour::EpsDet { epsilon }
                }
                None => return Err(Error::config("behaviour", s, ALLOWED)),
            },
        };
        b.validate()?;
        Ok(b)
    }
}

/// Everything a dataset file records about where its transitions come from: enough to
/// rebuild its environment and to repeat its collection.
///
/// Its serde form (the `meta` of `dataset info --json` and of Python's `load_dataset`)
/// puts the [`Origin`]'s fields at the top level: `config`, `task`, `behaviour`,
/// `collection_penalty` for a UAV dataset; `env`, `env_version`, `task`, `behaviour`,
/// `num_actions`, `episode_len` for a generic one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// Name of the task's dataset, e.g. `train-003`.
    pub name: String,
    /// The environment, task and behaviour the transitions come from.
    #[serde(flatten)]
    pub origin: Origin,
    /// Seed of the collection (env resets, risk draws, random actions).
    pub seed: u64,
    /// Index in the behaviour's experience stream of the first support row (0 for the
    /// cheap behaviours; the DQN behaviour keeps late experience, e.g. 22 000).
    pub support_start: u64,
    /// Index in the behaviour's experience stream of the first query row.
    pub query_start: u64,
    /// Dataset format version (set by the writer: [`super::format::FORMAT_VERSION`]).
    pub format_version: u32,
    /// Version of `uav-env` that wrote the file (set by the writer).
    pub crate_version: String,
}

/// Where a dataset's transitions come from: this crate's UAV network, or any other
/// multi-agent environment with discrete actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Origin {
    /// The UAV network of this crate (what `collect` writes).
    Uav(UavOrigin),
    /// Another environment (what the Python writer and recorder write).
    Generic(GenericOrigin),
}

/// The origin of a UAV dataset: config, task and behaviour rebuild its environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavOrigin {
    /// The full environment configuration.
    pub config: EnvConfig,
    /// The task (device cells, risk region, λ).
    pub task: Task,
    /// The behaviour policy and its settings.
    pub behaviour: Behaviour,
    /// The risk penalty under which the stored rewards were computed, when it differs
    /// from `config.penalty` (design §3: the authors collected under 1100 and evaluate
    /// under 300); `None` = the env's own. Stored as key `collection_penalty` of the
    /// `mcqr.dataset` record, only when set, so files without it keep their bytes; older
    /// files, which lack it, read as `None`.
    #[serde(default)]
    pub collection_penalty: Option<f64>,
}

/// The origin of a generic dataset: the environment by name and version, the task's
/// parameters and the behaviour, as free JSON the producer chooses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenericOrigin {
    /// Name of the environment, e.g. `mpe2.simple_spread_v4` (not empty).
    pub env: String,
    /// Version of the environment (package version or the producer's own label).
    pub env_version: String,
    /// The task's parameters (any JSON value; `null` when the env has a single task).
    pub task: serde_json::Value,
    /// The behaviour policy that acted.
    pub behaviour: GenericBehaviour,
    /// Actions per agent: every action is in `0..num_actions` (≥ 1).
    pub num_actions: usize,
    /// Steps of a full episode, when the env has a fixed length (episodes still end at
    /// each `done`); `None` otherwise.
    #[serde(default)]
    pub episode_len: Option<u64>,
}

/// The behaviour policy of a generic dataset: a name and its settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenericBehaviour {
    /// Short name, e.g. `random` or `my-heuristic` (not empty).
    pub name: String,
    /// Its settings (any JSON value; `null` for none).
    #[serde(default)]
    pub settings: serde_json::Value,
}

impl DatasetMeta {
    /// Metadata for a new UAV dataset, stamped with this build's format and crate versions;
    /// support starts at experience row 0 and query right after it unless changed.
    pub fn new(
        name: impl Into<String>,
        config: EnvConfig,
        task: Task,
        behaviour: Behaviour,
        seed: u64,
    ) -> Self {
        Self::with_origin(
            name,
            Origin::Uav(UavOrigin {
                config,
                task,
                behaviour,
                collection_penalty: None,
            }),
            seed,
        )
    }

    /// Metadata for a new dataset of `origin` (UAV or generic), stamped with this build's
    /// format and crate versions.
    pub fn with_origin(name: impl Into<String>, origin: Origin, seed: u64) -> Self {
        DatasetMeta {
            name: name.into(),
            origin,
            seed,
            support_start: 0,
            query_start: 0,
            format_version: super::format::FORMAT_VERSION,
            crate_version: super::format::CRATE_VERSION.to_string(),
        }
    }

    /// The UAV origin, if the dataset is of the UAV network.
    pub fn uav(&self) -> Option<&UavOrigin> {
        match &self.origin {
            Origin::Uav(u) => Some(u),
            Origin::Generic(_) => None,
        }
    }

    /// [`DatasetMeta::uav`], mutable.
    pub fn uav_mut(&mut self) -> Option<&mut UavOrigin> {
        match &mut self.origin {
            Origin::Uav(u) => Some(u),
            Origin::Generic(_) => None,
        }
    }

    /// The generic origin, if the dataset is of another environment.
    pub fn generic(&self) -> Option<&GenericOrigin> {
        match &self.origin {
            Origin::Generic(g) => Some(g),
            Origin::Uav(_) => None,
        }
    }

    /// The UAV origin, or an error saying that `what` works on UAV datasets only.
    pub fn require_uav(&self, what: &str) -> Result<&UavOrigin> {
        self.uav().ok_or_else(|| {
            let g = self.generic().map_or("", |g| g.env.as_str());
            Error::config(
                "dataset",
                format!("{} (env `{g}`)", self.name),
                format!("{what} works on UAV datasets only; this one is generic"),
            )
        })
    }

    /// Actions per agent.
    pub fn num_actions(&self) -> usize {
        match &self.origin {
            Origin::Uav(u) => u.config.num_actions(),
            Origin::Generic(g) => g.num_actions,
        }
    }

    /// Steps of a full episode, when fixed (always for UAV data).
    pub fn episode_len(&self) -> Option<u64> {
        match &self.origin {
            Origin::Uav(u) => Some(u.config.episode_len as u64),
            Origin::Generic(g) => g.episode_len,
        }
    }

    /// The environment's name: `uav-network` for UAV data.
    pub fn env_name(&self) -> &str {
        match &self.origin {
            Origin::Uav(_) => UAV_ENV_NAME,
            Origin::Generic(g) => &g.env,
        }
    }
}

/// Name of this crate's environment, as [`DatasetMeta::env_name`] reports it.
pub const UAV_ENV_NAME: &str = "uav-network";

impl UavOrigin {
    /// The penalty the stored rewards were computed under: `collection_penalty`, else the
    /// config's.
    pub fn reward_penalty(&self) -> f64 {
        self.collection_penalty.unwrap_or(self.config.penalty)
    }

    /// Checks `collection_penalty` (finite, ≥ 0; naming the key).
    pub(crate) fn validate_penalty(&self) -> Result<()> {
        match self.collection_penalty {
            Some(p) if !(p.is_finite() && p >= 0.0) => Err(Error::config(
                "collection_penalty",
                p,
                "must be a finite number ≥ 0 (or absent: the env's own penalty)",
            )),
            _ => Ok(()),
        }
    }
}

impl GenericOrigin {
    /// Checks the fields' ranges, naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.env.trim().is_empty() {
            return Err(Error::config(
                "env",
                format!("{:?}", self.env),
                "the environment's name, not empty (e.g. mpe2.simple_spread_v4)",
            ));
        }
        if self.behaviour.name.trim().is_empty() {
            return Err(Error::config(
                "behaviour.name",
                format!("{:?}", self.behaviour.name),
                "the behaviour's name, not empty (e.g. random)",
            ));
        }
        if self.num_actions == 0 || self.num_actions > u32::MAX as usize {
            return Err(Error::config(
                "num_actions",
                self.num_actions,
                format!("actions per agent, in 1..={}", u32::MAX),
            ));
        }
        if self.episode_len == Some(0) {
            return Err(Error::config(
                "episode_len",
                0,
                "steps of a full episode, ≥ 1 (or absent: episodes of any length)",
            ));
        }
        Ok(())
    }
}

/// Name of the metadata record that marks an M-CQR dataset and holds its versions,
/// counts and seed.
pub const META_DATASET: &str = "mcqr.dataset";
/// Metadata record holding the task (key `json`, plus readable keys).
pub const META_TASK: &str = "mcqr.task";
/// Metadata record holding the env config (key `json`).
pub const META_CONFIG: &str = "mcqr.env_config";
/// Metadata record holding the behaviour policy (keys `kind`, `json`).
pub const META_BEHAVIOUR: &str = "mcqr.behaviour";
/// Metadata record of a generic dataset naming its environment (keys `name`, `version`,
/// `num_actions`, `episode_len` when fixed); UAV datasets have [`META_CONFIG`] instead.
pub const META_ENV: &str = "mcqr.env";
/// Value of key `origin` of the [`META_DATASET`] record in a generic dataset (UAV
/// datasets have no `origin` key, so their bytes are those of earlier builds).
pub const ORIGIN_GENERIC: &str = "generic";

/// Counts written next to the metadata, checked against the loaded rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Counts {
    pub support: usize,
    pub query: usize,
    pub agents: usize,
    pub obs_dim: usize,
    pub state_dim: usize,
    pub rows_per_message: usize,
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("dataset metadata always serializes to JSON")
}

/// The metadata records of a file, in write order.
pub(crate) fn to_records(meta: &DatasetMeta, counts: Counts) -> Vec<mcap::records::Metadata> {
    let rec = |name: &str, pairs: Vec<(&str, String)>| mcap::records::Metadata {
        name: name.to_string(),
        metadata: pairs
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect::<BTreeMap<_, _>>(),
    };
    let mut dataset: Vec<(&str, String)> = vec![
        ("format", "mcqr-dataset".into()),
        ("format_version", super::format::FORMAT_VERSION.to_string()),
        ("crate", "uav-env".into()),
        ("crate_version", super::format::CRATE_VERSION.into()),
        ("schema", super::SCHEMA_NAME.into()),
        ("topic", super::TOPIC.into()),
        ("name", meta.name.clone()),
        ("seed", meta.seed.to_string()),
        ("support_size", counts.support.to_string()),
        ("query_size", counts.query.to_string()),
        ("support_start", meta.support_start.to_string()),
        ("query_start", meta.query_start.to_string()),
        ("agents", counts.agents.to_string()),
        ("obs_dim", counts.obs_dim.to_string()),
        ("rows_per_message", counts.rows_per_message.to_string()),
    ];
    match &meta.origin {
        Origin::Uav(u) => {
            dataset.extend(
                u.collection_penalty
                    .map(|p| ("collection_penalty", p.to_string())),
            );
            vec![
                rec(META_DATASET, dataset),
                rec(
                    META_TASK,
                    vec![
                        ("json", json(&u.task)),
                        ("lambda", u.task.lambda.to_string()),
                        (
                            "risk_origin",
                            format!("{},{}", u.task.risk_origin[0], u.task.risk_origin[1]),
                        ),
                    ],
                ),
                rec(META_CONFIG, vec![("json", json(&u.config))]),
                rec(
                    META_BEHAVIOUR,
                    vec![("kind", u.behaviour.label()), ("json", json(&u.behaviour))],
                ),
            ]
        }
        Origin::Generic(g) => {
            dataset.push(("origin", ORIGIN_GENERIC.into()));
            dataset.push(("state_dim", counts.state_dim.to_string()));
            let mut env = vec![
                ("name", g.env.clone()),
                ("version", g.env_version.clone()),
                ("num_actions", g.num_actions.to_string()),
            ];
            env.extend(g.episode_len.map(|t| ("episode_len", t.to_string())));
            vec![
                rec(META_DATASET, dataset),
                rec(META_TASK, vec![("json", json(&g.task))]),
                rec(META_ENV, env),
                rec(
                    META_BEHAVIOUR,
                    vec![
                        ("kind", g.behaviour.name.clone()),
                        ("json", json(&g.behaviour)),
                    ],
                ),
            ]
        }
    }
}

/// The dataset record's format version, if the records mark an M-CQR dataset.
pub(crate) fn format_version(records: &BTreeMap<String, BTreeMap<String, String>>) -> Option<&str> {
    records
        .get(META_DATASET)
        .filter(|r| r.get("format").map(String::as_str) == Some("mcqr-dataset"))
        .and_then(|r| r.get("format_version"))
        .map(String::as_str)
}

/// The metadata records of the dataset at `path`, read key by key; every error names the
/// record and the key.
struct Records<'a> {
    path: &'a str,
    records: &'a BTreeMap<String, BTreeMap<String, String>>,
}

impl<'a> Records<'a> {
    fn opt(&self, rec: &str, key: &str) -> Option<&'a str> {
        self.records
            .get(rec)
            .and_then(|r| r.get(key))
            .map(String::as_str)
    }

    fn get(&self, rec: &str, key: &str) -> DatasetResult<&'a str> {
        self.opt(rec, key).ok_or_else(|| {
            DatasetError::invalid(
                self.path,
                format!("metadata record `{rec}` lacks key `{key}`"),
            )
        })
    }

    fn num(&self, rec: &str, key: &str) -> DatasetResult<u64> {
        let v = self.get(rec, key)?;
        v.parse().map_err(|_| {
            DatasetError::invalid(
                self.path,
                format!("metadata `{rec}` key `{key}` = {v:?} is not a non-negative integer"),
            )
        })
    }

    /// The record's `json` key, parsed.
    fn json<T: for<'de> Deserialize<'de>>(&self, rec: &str) -> DatasetResult<T> {
        serde_json::from_str(self.get(rec, "json")?).map_err(|e| {
            DatasetError::invalid(
                self.path,
                format!("metadata record `{rec}` key `json`: {e}"),
            )
        })
    }

    /// A UAV dataset's origin (no `origin` key).
    fn uav_origin(&self) -> DatasetResult<Origin> {
        let collection_penalty = match self.opt(META_DATASET, "collection_penalty") {
            None => None,
            Some(v) => Some(v.parse::<f64>().map_err(|_| {
                DatasetError::invalid(
                    self.path,
                    format!(
                        "metadata `{META_DATASET}` key `collection_penalty` = {v:?} is not a number"
                    ),
                )
            })?),
        };
        Ok(Origin::Uav(UavOrigin {
            config: self.json(META_CONFIG)?,
            task: self.json(META_TASK)?,
            behaviour: self.json(META_BEHAVIOUR)?,
            collection_penalty,
        }))
    }

    /// A generic environment's dataset origin.
    fn generic_origin(&self) -> DatasetResult<Origin> {
        let episode_len = match self.opt(META_ENV, "episode_len") {
            None => None,
            Some(_) => Some(self.num(META_ENV, "episode_len")?),
        };
        Ok(Origin::Generic(GenericOrigin {
            env: self.get(META_ENV, "name")?.to_string(),
            env_version: self.get(META_ENV, "version")?.to_string(),
            task: self.json(META_TASK)?,
            behaviour: self.json(META_BEHAVIOUR)?,
            num_actions: self.num(META_ENV, "num_actions")? as usize,
            episode_len,
        }))
    }
}

/// Parses the metadata records back (the version has been checked already).
pub(crate) fn from_records(
    path: &str,
    records: &BTreeMap<String, BTreeMap<String, String>>,
) -> DatasetResult<(DatasetMeta, Counts)> {
    let r = Records { path, records };
    let num = |key: &str| r.num(META_DATASET, key);
    let format_version = num("format_version")? as u32;
    let (origin, state_dim) = match r.opt(META_DATASET, "origin") {
        None => (r.uav_origin()?, 0),
        Some(ORIGIN_GENERIC) => (r.generic_origin()?, num("state_dim")? as usize),
        Some(other) => {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "metadata `{META_DATASET}` key `origin` = {other:?}; allowed: {ORIGIN_GENERIC:?} (or absent: a UAV dataset)"
                ),
            ));
        }
    };
    let meta = DatasetMeta {
        name: r.get(META_DATASET, "name")?.to_string(),
        origin,
        seed: num("seed")?,
        support_start: num("support_start")?,
        query_start: num("query_start")?,
        format_version,
        crate_version: r.get(META_DATASET, "crate_version")?.to_string(),
    };
    let counts = Counts {
        support: num("support_size")? as usize,
        query: num("query_size")? as usize,
        agents: num("agents")? as usize,
        obs_dim: num("obs_dim")? as usize,
        state_dim,
        rows_per_message: num("rows_per_message")? as usize,
    };
    Ok((meta, counts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn behaviour_parses_and_names_the_flag_on_error() {
        assert_eq!("random".parse::<Behaviour>().unwrap(), Behaviour::Random);
        assert_eq!("det".parse::<Behaviour>().unwrap(), Behaviour::Det);
        assert_eq!(
            "eps-det:0.3".parse::<Behaviour>().unwrap(),
            Behaviour::EpsDet { epsilon: 0.3 }
        );
        assert!(matches!(
            "dqn".parse::<Behaviour>().unwrap(),
            Behaviour::Dqn { .. }
        ));
        for bad in ["eps-det:1.5", "eps-det:x", "eps-det:-0.1", "greedy", ""] {
            let e = bad.parse::<Behaviour>().unwrap_err().to_string();
            assert!(e.contains("behaviour") && e.contains("eps-det"), "{e}");
        }
        let b = Behaviour::EpsDet { epsilon: 0.25 };
        assert_eq!(b.label().parse::<Behaviour>().unwrap(), b);
    }

    #[test]
    fn collection_penalty_round_trips_and_old_files_read_as_none() {
        use crate::{Dataset, SplitSizes, TaskDistribution};
        let cfg = EnvConfig::paper();
        let task = TaskDistribution::new(&cfg).sample(2);
        let sizes = SplitSizes {
            support: 20,
            query: 10,
        };
        let plain = Dataset::collect("t", &cfg, &task, &Behaviour::Det, 3, sizes).unwrap();
        assert_eq!(plain.meta.uav().unwrap().collection_penalty, None);
        assert_eq!(plain.meta.uav().unwrap().reward_penalty(), 300.0);
        let bytes = plain.to_bytes().unwrap();
        // Old files (no key) read as None; files without the penalty keep their layout.
        assert_eq!(
            Dataset::from_bytes(&bytes)
                .unwrap()
                .meta
                .uav()
                .unwrap()
                .collection_penalty,
            None
        );
        let text = String::from_utf8_lossy(&bytes);
        assert!(!text.contains("collection_penalty"));

        let mut ds = plain.clone();
        ds.meta.uav_mut().unwrap().collection_penalty = Some(1100.0);
        assert_eq!(ds.meta.uav().unwrap().reward_penalty(), 1100.0);
        let back = Dataset::from_bytes(&ds.to_bytes().unwrap()).unwrap();
        assert_eq!(back.meta.uav().unwrap().collection_penalty, Some(1100.0));
        assert_eq!(back, ds);
        // Through the serde form too (Python's `meta` dict), with old JSON lacking the key.
        let mut v = serde_json::to_value(&ds.meta).unwrap();
        assert_eq!(v["collection_penalty"], 1100.0);
        v.as_object_mut().unwrap().remove("collection_penalty");
        let old: DatasetMeta = serde_json::from_value(v).unwrap();
        assert_eq!(old.uav().unwrap().collection_penalty, None);

        ds.meta.uav_mut().unwrap().collection_penalty = Some(-1.0);
        let e = ds.to_bytes().unwrap_err().to_string();
        assert!(e.contains("collection_penalty"), "{e}");
    }
}
