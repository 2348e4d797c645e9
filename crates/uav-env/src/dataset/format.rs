//! The version and timing constants of the file layout.

/// Version of the file layout this build writes and reads. Bump it on any change a
/// version-1 reader would misread.
pub const FORMAT_VERSION: u32 = 1;
/// Version of `uav-env` recorded in written files.
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Nanoseconds of log time per environment step (0.1 s), for timelines in Foxglove.
pub const STEP_NS: u64 = 100_000_000;
