//! Offline datasets as self-describing MCAP files (design §3): one file per task, holding
//! a support and a query split of multi-agent transitions.
//!
//! # File layout (format version 1)
//!
//! | part | UAV dataset | generic dataset (another env) |
//! |---|---|---|
//! | header | profile `""`, library `mcap-rust/…` | same |
//! | metadata `mcqr.dataset` | `format = mcqr-dataset`, `format_version`, `crate_version`, `schema`, `topic`, `name`, `seed`, `support_size`, `query_size`, `support_start`, `query_start`, `agents`, `obs_dim`, `rows_per_message` (+ `collection_penalty` when set) | the same keys + `origin = generic`, `state_dim` (0 = no global state) |
//! | metadata `mcqr.task` | `json` (the [`Task`](crate::Task)), `lambda`, `risk_origin` | `json` (the task's parameters, any JSON) |
//! | metadata `mcqr.env_config` / `mcqr.env` | `mcqr.env_config`: `json` (the full [`EnvConfig`](crate::EnvConfig)) | `mcqr.env`: `name`, `version`, `num_actions`, `episode_len` (when fixed) |
//! | metadata `mcqr.behaviour` | `kind` (`random`, `det`, `eps-det:0.3`, `dqn`), `json` ([`Behaviour`]) | `kind` (the behaviour's name), `json` ([`GenericBehaviour`]: name and settings) |
//! | schema | `mcqr.dataset.v1.TransitionChunk`, encoding `protobuf`, a `FileDescriptorSet` of fields 1–14 ([`schema`]) | the same message with fields 15–17 (`state_dim`, `state`, `next_state`) |
//! | channel | topic [`TOPIC`] (`/dataset/transitions`), message encoding `protobuf` | same |
//! | messages | [`TransitionChunk`]s: support rows then query rows, one message per episode length of rows, columnar (packed repeated), with the step info (fields 11–14) | the same without the step info, with the global state when stored; `episode_len` rows per message (1 000 without one) |
//! | chunks | zstd level 1, single-threaded, 4 MiB; chunk, data and summary CRCs | same |
//!
//! A file is generic exactly when `mcqr.dataset` has `origin = generic`: UAV files carry no
//! new key, field or descriptor, so their bytes are those of earlier builds, and readers of
//! earlier builds refuse a generic file (it lacks `mcqr.env_config`) rather than misread it.
//! [`Dataset::shape`] gives either kind's shape.
//!
//! Message `k` covering global row g (support rows first) has `log_time = g · 0.1 s`
//! ([`STEP_NS`]): timestamps come from step indices, never the clock, so a fixed seed gives
//! identical bytes.
//!
//! # Example
//!
//! ```
//! use uav_env::{Behaviour, Dataset, EnvConfig, SplitSizes, TaskDistribution};
//!
//! let cfg = EnvConfig::paper();
//! let task = TaskDistribution::new(&cfg).sample(1);
//! let sizes = SplitSizes { support: 200, query: 100 };
//! let ds = Dataset::collect("train-000", &cfg, &task, &Behaviour::Det, 7, sizes).unwrap();
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("train-000.mcap");
//! ds.write(&path).unwrap();
//! let back = Dataset::read(&path).unwrap();
//! assert_eq!(back, ds);
//! assert_eq!(back.support.len(), 200);
//! ```
//!
//! From Python (`pip install mcap mcap-protobuf-support`):
//!
//! ```python
//! from mcap.reader import make_reader
//! from mcap_protobuf.decoder import DecoderFactory
//! with open("train-000.mcap", "rb") as f:
//!     reader = make_reader(f, decoder_factories=[DecoderFactory()])
//!     meta = {m.name: m.metadata for m in reader.iter_metadata()}
//!     for schema, channel, message, chunk in reader.iter_decoded_messages(topics=["/dataset/transitions"]):
//!         print(chunk.split, chunk.rows, list(chunk.reward)[:3])
//! ```

mod collect;
mod data;
pub mod describe;
mod error;
mod format;
mod metadata;
mod read;
pub mod schema;
mod split_stats;
mod write;

pub use collect::{EpsDetPolicy, SplitSizes, behaviour_policy, episode_seed, rollout};
pub use data::{Dataset, DatasetShape};
pub use error::{DatasetError, DatasetResult};
pub use format::{CRATE_VERSION, FORMAT_VERSION, STEP_NS};
pub use metadata::{
    Behaviour, DatasetMeta, GenericBehaviour, GenericOrigin, META_BEHAVIOUR, META_CONFIG,
    META_DATASET, META_ENV, META_TASK, ORIGIN_GENERIC, Origin, UAV_ENV_NAME, UavOrigin,
};
pub use read::MAX_DATASET_BYTES;
pub use schema::{SCHEMA_NAME, Split, TOPIC, TransitionChunk};
pub use split_stats::SplitStats;
