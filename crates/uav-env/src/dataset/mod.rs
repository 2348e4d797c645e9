//! Offline datasets as self-describing MCAP files (design §3): one file per task, holding
//! a support and a query split of multi-agent transitions.
//!
//! # File layout (format version 1)
//!
//! | part | content |
//! |---|---|
//! | header | profile `""`, library `mcap-rust/…` |
//! | metadata `mcqr.dataset` | `format = mcqr-dataset`, `format_version`, `crate_version`, `schema`, `topic`, `name`, `seed`, `support_size`, `query_size`, `support_start`, `query_start`, `agents`, `obs_dim`, `rows_per_message` |
//! | metadata `mcqr.task` | `json` (the [`Task`](crate::Task)), `lambda`, `risk_origin` |
//! | metadata `mcqr.env_config` | `json` (the full [`EnvConfig`](crate::EnvConfig)) |
//! | metadata `mcqr.behaviour` | `kind` (`random`, `det`, `eps-det:0.3`, `dqn`), `json` ([`Behaviour`]) |
//! | schema | `mcqr.dataset.v1.TransitionChunk`, encoding `protobuf`, a `FileDescriptorSet` ([`schema`]) |
//! | channel | topic [`TOPIC`] (`/dataset/transitions`), message encoding `protobuf` |
//! | messages | [`TransitionChunk`]s: support rows then query rows, one message per episode length of rows, columnar (packed repeated) |
//! | chunks | zstd level 1, single-threaded, 4 MiB; chunk, data and summary CRCs |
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
mod error;
mod metadata;
mod read;
pub mod schema;
mod split_stats;
mod write;

pub use collect::{EpsDetPolicy, SplitSizes, behaviour_policy, episode_seed, rollout};
pub use error::{DatasetError, DatasetResult};
pub use metadata::{Behaviour, DatasetMeta, META_BEHAVIOUR, META_CONFIG, META_DATASET, META_TASK};
pub use read::MAX_DATASET_BYTES;
pub use schema::{SCHEMA_NAME, Split, TOPIC, TransitionChunk};
pub use split_stats::SplitStats;

use serde::{Deserialize, Serialize};

use crate::transitions::Transitions;

/// Version of the file layout this build writes and reads. Bump it on any change a
/// version-1 reader would misread.
pub const FORMAT_VERSION: u32 = 1;
/// Version of `uav-env` recorded in written files.
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Nanoseconds of log time per environment step (0.1 s), for timelines in Foxglove.
pub const STEP_NS: u64 = 100_000_000;

/// One task's offline dataset: its metadata and the two splits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// Where the data comes from.
    pub meta: DatasetMeta,
    /// Support split (MAML inner loop).
    pub support: Transitions,
    /// Query split (MAML outer loop).
    pub query: Transitions,
}

impl Dataset {
    /// Statistics of the support and the query split.
    pub fn stats(&self) -> (SplitStats, SplitStats) {
        // The support split starts an episode when its first experience row does
        // (episodes are `episode_len` rows, back to back from row 0).
        let t = self.meta.config.episode_len as u64;
        let support = SplitStats::of(&self.support, self.meta.support_start.is_multiple_of(t));
        let query = SplitStats::of(&self.query, self.meta.query_start.is_multiple_of(t));
        (support, query)
    }
}
