//! The action encoding and what one step returns: shared by the environment
//! ([`crate::Env`]) and its per-step kernel, which depend on this module and not on each
//! other.

/// Move directions of the action encoding: `w = a mod 5`.
pub const DIRECTIONS: [&str; 5] = ["hover", "+x", "-x", "+y", "-y"];

/// Decodes an action into (scheduled device, direction). Device `D` means "schedule none".
#[inline]
pub fn decode_action(a: u32) -> (u32, u32) {
    (a / 5, a % 5)
}

/// Encodes (device, direction) into an action; `device = D` schedules none.
#[inline]
pub fn encode_action(device: u32, direction: u32) -> u32 {
    device * 5 + direction
}

/// What one step returns besides the observations (read them with [`crate::Env::observe_all`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The shared reward r = −P − Σ_d δ_d A_d.
    pub reward: f64,
    /// True after the T-th step (a time limit: PettingZoo's `truncated`).
    pub done: bool,
}
