//! Offline losses: DQN, CQL, QR-DQN and CQR, each independent or CTDE through the VDN mixer.
//!
//! The pieces compose (as d3rlpy builds CQL as DQN plus one term):
//! - a TD part on the value of the data action and its Bellman target —
//!   [`DqnLoss`] (squared error, N = 1) or [`QuantileHuberLoss`] (N quantiles);
//! - the conservative term ([`conservative`]), weighted by α;
//! - a [`Mixer`] deciding whether the TD part runs per agent or on VDN sums.
//!
//! These types hold each loss's settings and state its formula; the learner computes every
//! loss and its gradient on the host (`host.rs`), and [`crate::reference`] writes the same
//! formulas as burn expressions, the second derivation the host is tested against.

pub mod conservative;
pub mod convention;
pub mod cql;
pub mod cqr;
pub mod dqn;
pub(crate) mod host;
mod objective;
mod offline;
pub mod qr;
pub mod vdn;

pub use convention::LossConvention;
pub use cql::CqlLoss;
pub use cqr::CqrLoss;
pub use dqn::{DqnLoss, TdLoss};
pub use objective::TdObjective;
pub(crate) use offline::Objective;
pub use offline::{LossConfig, LossKind, LossSettings, LossValues, OfflineLoss};
pub use qr::{QuantileHuberLoss, QuantileReduction, TauWeighting};
pub use vdn::Mixer;
