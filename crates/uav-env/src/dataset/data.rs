//! The dataset value: its metadata and the two splits, and its shape.

use serde::{Deserialize, Serialize};

use super::metadata::DatasetMeta;
use super::split_stats::SplitStats;
use crate::transitions::Transitions;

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

/// The shape of a dataset's rows: what a learner's networks are built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DatasetShape {
    /// Agents per row.
    pub agents: usize,
    /// Length of one agent's observation.
    pub obs_dim: usize,
    /// Length of the global state (0: none stored; CTDE learners then use the agents'
    /// observations).
    pub state_dim: usize,
    /// Actions per agent (every action is in `0..num_actions`).
    pub num_actions: usize,
}

impl Dataset {
    /// The shape of the rows (agents, observation and state lengths, actions per agent).
    pub fn shape(&self) -> DatasetShape {
        DatasetShape {
            agents: self.support.agents,
            obs_dim: self.support.obs_dim,
            state_dim: self.support.state_dim,
            num_actions: self.meta.num_actions(),
        }
    }

    /// Whether the dataset is of the UAV network (else generic: another environment).
    pub fn is_uav(&self) -> bool {
        self.meta.uav().is_some()
    }

    /// Statistics of the support and the query split. The UAV-only ones (violations,
    /// penalties, power) are zero or `None` on generic data, which has no step info.
    pub fn stats(&self) -> (SplitStats, SplitStats) {
        // The support split starts an episode when its first experience row does
        // (episodes are `episode_len` rows, back to back from row 0; a generic dataset
        // starts each split at an episode start).
        let starts = |row: u64| {
            self.meta
                .episode_len()
                .is_none_or(|t| row.is_multiple_of(t))
        };
        let support = SplitStats::of(&self.support, starts(self.meta.support_start));
        let query = SplitStats::of(&self.query, starts(self.meta.query_start));
        (support, query)
    }
}
