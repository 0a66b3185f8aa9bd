//! The off-policy family: replay sampling, column copies, Bellman targets, the min-Q gradient
//! and the small elementwise ops of SAC and TD3 (`cpu/offpolicy.rs`, `gpu/offpolicy.rs`,
//! `shaders/rl.wgsl`).

use super::View;
use crate::rng;

/// A key into the counter-based generator: element i of an op draws `rng::hash(seed, stream,
/// counter + i)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RngKey {
    pub seed: u64,
    pub stream: u32,
    pub counter: u32,
}

/// Which rows one replay sample takes: `rows` rows out of the first `filled`, row r being
/// `idx_r = (hash(key, r)[0] · filled) >> 32` ([`super::Backend::gather_rows`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplayDraw {
    pub key: RngKey,
    pub filled: usize,
    pub rows: usize,
}

/// The noise of [`super::Backend::add_noise`]: `x ← clamp(x + clamp(σξ, −clip, clip), lo, hi)`
/// with ξ_i standard normal from `key` (TD3's exploration and target smoothing, eq. 14).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClippedNoise {
    pub key: RngKey,
    pub sigma: f32,
    pub clip: f32,
    pub lo: f32,
    pub hi: f32,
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

/// The column ranges of [`super::Backend::copy_cols`]: `width` columns of `rows` rows, from
/// column `src_col` of rows `src_cols` long into column `dst_col` of rows `dst_cols` long.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Columns {
    pub rows: usize,
    pub width: usize,
    pub src_cols: usize,
    pub src_col: usize,
    pub dst_cols: usize,
    pub dst_col: usize,
    /// Add into the destination instead of overwriting it.
    pub accumulate: bool,
}

/// The next state's values a [`Bellman`] target reads, each `[batch]` but α's: Q1', and Q2'
/// when `twin`, log π' and the one-element log α when `entropy`.
pub struct BellmanNext<'a, B> {
    pub q1: View<'a, B>,
    pub q2: Option<View<'a, B>>,
    pub log_prob: Option<View<'a, B>>,
    pub log_alpha: Option<View<'a, B>>,
}

/// The replay row for sample r: multiply-shift of lane 0, as `shaders/rl.wgsl` computes it.
pub(crate) fn replay_index(key: RngKey, r: usize, filled: usize) -> usize {
    let h = rng::hash(key.seed, key.stream, key.counter.wrapping_add(r as u32));
    ((h[0] as u64 * filled as u64) >> 32) as usize
}
