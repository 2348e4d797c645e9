//! How a learner is fine-tuned on a test task (the meta-test), where the paper as written
//! and the authors' code differ.
//!
//! | setting | paper (default) | the authors' code |
//! |---|---|---|
//! | [`FinetuneOptimiser`] | one Adam for the fine-tune | a new Adam every minibatch in the CTDE files (`torch.optim.Adam` inside the batch loop); one Adam in the independent files |
//! | [`FinetuneTarget`] | the target starts as a copy of the online network | plain learners: an independent random init; meta learners: the meta-training's own target |
//! | [`FinetuneRows`] | support + query rows of the task | support rows only |
//!
//! Each is a config key of the meta-test (`meta_test.finetune_optimiser`,
//! `meta_test.finetune_target`, `meta_test.finetune_rows`), recorded in the run's config and,
//! when not the default, in every evaluation's `metrics.json`.

use cqr_learn::{AdamScope, Algorithm, Mixer};
use serde::{Deserialize, Serialize};

/// The fine-tune's Adam: one for the run, or a new one every minibatch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FinetuneOptimiser {
    /// One Adam for the whole fine-tune (default).
    #[default]
    One,
    /// A new Adam before every minibatch, for every learner: each step is a first Adam
    /// step, lr·g/(|g| + ε), a sign step with no momentum.
    PerMinibatch,
    /// As the authors' files: a new Adam every minibatch for the CTDE learners, one Adam
    /// for the independent learners.
    PerMinibatchCtde,
}

impl FinetuneOptimiser {
    /// The values, in the order the error messages list them.
    pub const ALL: [FinetuneOptimiser; 3] = [
        FinetuneOptimiser::One,
        FinetuneOptimiser::PerMinibatch,
        FinetuneOptimiser::PerMinibatchCtde,
    ];

    /// The config name.
    pub fn name(self) -> &'static str {
        match self {
            FinetuneOptimiser::One => "one",
            FinetuneOptimiser::PerMinibatch => "per-minibatch",
            FinetuneOptimiser::PerMinibatchCtde => "per-minibatch-ctde",
        }
    }

    /// What it means for `algo`: [`One`](Self::One) or [`PerMinibatch`](Self::PerMinibatch)
    /// (so that an independent learner under `per-minibatch-ctde` shares the default's
    /// evaluation).
    pub fn for_algorithm(self, algo: Algorithm) -> Self {
        match self {
            FinetuneOptimiser::PerMinibatchCtde if algo.mixer() == Mixer::Independent => {
                FinetuneOptimiser::One
            }
            FinetuneOptimiser::PerMinibatchCtde => FinetuneOptimiser::PerMinibatch,
            o => o,
        }
    }

    /// The learner's Adam scope for `algo`.
    pub fn scope(self, algo: Algorithm) -> AdamScope {
        match self.for_algorithm(algo) {
            FinetuneOptimiser::PerMinibatch => AdamScope::Minibatch,
            _ => AdamScope::Run,
        }
    }

    /// Whether this is the default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The fine-tune's target network at step 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FinetuneTarget {
    /// A copy of the online network (default).
    #[default]
    Copy,
    /// The authors' code: a randomly initialised target network independent of the online
    /// one for a learner from a random init (drawn from its own named seed); for a learner
    /// initialised from a run, that run's own target network. A meta-training bootstraps
    /// from stop-gradient θ and saves no other target, so for the meta learners its target
    /// is θ itself; a checkpoint that stores target networks (a `train` run) gives those.
    Independent,
}

impl FinetuneTarget {
    /// The values.
    pub const ALL: [FinetuneTarget; 2] = [FinetuneTarget::Copy, FinetuneTarget::Independent];

    /// The config name.
    pub fn name(self) -> &'static str {
        match self {
            FinetuneTarget::Copy => "copy",
            FinetuneTarget::Independent => "independent",
        }
    }

    /// Whether this is the default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The rows of a test task the fine-tune trains on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FinetuneRows {
    /// Support then query rows (default).
    #[default]
    SupportQuery,
    /// The support rows only (the authors' code). With a row limit (the Fig. 2a sizes),
    /// the first min(limit, support) rows.
    Support,
}

impl FinetuneRows {
    /// The values.
    pub const ALL: [FinetuneRows; 2] = [FinetuneRows::SupportQuery, FinetuneRows::Support];

    /// The config name.
    pub fn name(self) -> &'static str {
        match self {
            FinetuneRows::SupportQuery => "support-query",
            FinetuneRows::Support => "support",
        }
    }

    /// The row limit of a fine-tune on a collection of `support` support rows per task,
    /// given the evaluation's own limit `max_rows`.
    pub fn max_rows(self, max_rows: Option<usize>, support: usize) -> Option<usize> {
        match self {
            FinetuneRows::SupportQuery => max_rows,
            FinetuneRows::Support => Some(max_rows.map_or(support, |r| r.min(support))),
        }
    }

    /// Whether this is the default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The comma-separated names of `all`, for messages.
pub(crate) fn names<T: Copy>(all: &[T], name: fn(T) -> &'static str) -> String {
    all.iter().map(|&v| name(v)).collect::<Vec<_>>().join(", ")
}

/// `Display` and `FromStr` of config enums that have `ALL` and `name()`: the name, read
/// back case-insensitively with `_` for `-`; an unknown one is an error that lists the
/// allowed names.
macro_rules! by_name {
    ($($t:ty: $what:literal),*) => {$(
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                let key = s.trim().to_ascii_lowercase().replace('_', "-");
                <$t>::ALL.into_iter().find(|v| v.name() == key).ok_or_else(|| {
                    format!(
                        "unknown {} {s:?}: allowed {}",
                        $what,
                        $crate::finetune::names(&<$t>::ALL, <$t>::name)
                    )
                })
            }
        }
    )*};
}
pub(crate) use by_name;
by_name!(
    FinetuneOptimiser: "fine-tune optimiser",
    FinetuneTarget: "fine-tune target init",
    FinetuneRows: "fine-tune rows"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_authors_optimiser_follows_each_file() {
        let o = FinetuneOptimiser::PerMinibatchCtde;
        for a in Algorithm::ALL {
            let want = if a.mixer() == Mixer::Vdn {
                AdamScope::Minibatch
            } else {
                AdamScope::Run
            };
            assert_eq!(o.scope(a), want, "{a}");
            assert_eq!(FinetuneOptimiser::One.scope(a), AdamScope::Run, "{a}");
            assert_eq!(
                FinetuneOptimiser::PerMinibatch.scope(a),
                AdamScope::Minibatch,
                "{a}"
            );
        }
    }

    #[test]
    fn names_parse_back_and_unknown_ones_list_the_allowed() {
        for o in FinetuneOptimiser::ALL {
            assert_eq!(o.to_string().parse::<FinetuneOptimiser>(), Ok(o));
        }
        for t in FinetuneTarget::ALL {
            assert_eq!(t.to_string().parse::<FinetuneTarget>(), Ok(t));
        }
        for r in FinetuneRows::ALL {
            assert_eq!(r.to_string().parse::<FinetuneRows>(), Ok(r));
        }
        let e = "fresh".parse::<FinetuneOptimiser>().unwrap_err();
        assert!(e.contains("one, per-minibatch, per-minibatch-ctde"), "{e}");
        let e = "query".parse::<FinetuneRows>().unwrap_err();
        assert!(e.contains("support-query, support"), "{e}");
    }

    #[test]
    fn support_rows_cap_the_row_limit() {
        assert_eq!(FinetuneRows::SupportQuery.max_rows(None, 30), None);
        assert_eq!(FinetuneRows::SupportQuery.max_rows(Some(50), 30), Some(50));
        assert_eq!(FinetuneRows::Support.max_rows(None, 30), Some(30));
        assert_eq!(FinetuneRows::Support.max_rows(Some(50), 30), Some(30));
        assert_eq!(FinetuneRows::Support.max_rows(Some(10), 30), Some(10));
    }
}
