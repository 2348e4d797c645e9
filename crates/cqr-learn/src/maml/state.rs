//! What a learner of a run records each epoch and saves to continue exactly: shared by
//! the run loop ([`super::run`]) and the learners it drives ([`super::MetaLearner`],
//! [`super::MultiTaskLearner`]), which depend on this module and not on the loop.

use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::loss::LossValues;
use crate::qnet::AgentNets;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Meta-training: the sampled task indices; multi-task training: empty.
    pub tasks: Vec<usize>,
    /// Support loss parts: mean over sampled tasks at θ (meta), or mean training loss of
    /// the epoch (train).
    pub support: LossValues,
    /// Query loss parts: mean over sampled tasks at the adapted θ′ (meta), or the loss of
    /// the pooled query splits after the epoch (train). Picks `best.ckpt`.
    pub query: LossValues,
    /// Pre-clip global gradient norm per clipping group (mean over the epoch's steps).
    pub grad_norm: Vec<f32>,
    /// Optimiser steps taken so far.
    pub steps: u64,
}

/// Everything a learner needs to continue exactly.
#[derive(Debug)]
pub(crate) struct TrainState {
    pub epoch: usize,
    pub steps: u64,
    pub rng: Pcg64,
    pub online: AgentNets,
    pub target: Option<AgentNets>,
    pub optim: Vec<u8>,
}
