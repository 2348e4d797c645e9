//! Umbrella crate of the M-CQR workspace: re-exports the libraries so the workspace-level
//! integration tests (`tests/`) and criterion benches (`benches/`) can use them.

pub use cqr_learn;
pub use uav_env;
