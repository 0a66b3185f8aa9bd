//! The off-policy family: replay sampling, column copies, Bellman targets, the min-Q gradient
//! and the small elementwise ops of SAC and TD3 (`cpu/offpolicy.rs`, `gpu/offpolicy.rs`,
//! `shaders/rl.wgsl`).

use crate::rng;

/// A key into the counter-based generator: element i of an op draws `rng::hash(seed, stream,
/// counter + i)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RngKey {
    pub seed: u64,
    pub stream: u32,
    pub counter: u32,
}

/// The soft / clipped double-Q Bellman target, `y = r + γ(1 − d)(min(Q1', Q2') − α log π')`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bellman {
    pub gamma: f32,
    /// Take min(Q1', Q2') (TD3, SAC) rather than Q1' alone (DDPG).
    pub twin: bool,
    /// Subtract α log π' (SAC), with α = exp(log α) read from a one-element view.
    pub entropy: bool,
}

/// The replay row for sample r: multiply-shift of lane 0, as `shaders/rl.wgsl` computes it.
pub(crate) fn replay_index(key: RngKey, r: usize, filled: usize) -> usize {
    let h = rng::hash(key.seed, key.stream, key.counter.wrapping_add(r as u32));
    ((h[0] as u64 * filled as u64) >> 32) as usize
}
