//! Vectorised environments: N copies of one task stepped together, with Gymnasium's semantics.
//!
//! `terminated` and `truncated` are kept apart: a time limit truncates, and only a true terminal
//! state terminates. When an env's episode ends it resets itself within the same `step`, and the
//! step reports the observation the episode actually ended on in `final_obs`, so that a truncated
//! episode can be bootstrapped from V(s_final) rather than from the first state of the next one.

pub mod registry;
mod vectorized;

pub mod device_env;
pub mod eval;
mod last_actions;
pub mod locomotion;
pub mod pendulum;
pub mod pendulum_gpu;
pub mod randomize;
pub mod rapier;
pub mod render;
pub mod robot_gpu;

pub use device_env::{on_device, DeviceEnv, HostEnv, Resident};
pub use eval::{eval_seed, evaluate, EvalResult};
pub use last_actions::LastActions;
pub use randomize::{Randomization, Range};
pub use registry::{make, ENV_NAMES};
pub use vectorized::{Env, Vectorized};

use crate::checkpoint::Snapshot;
use crate::error::Result;

/// A box space: per-dimension bounds, inclusive.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSpace {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl BoxSpace {
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "BoxSpace bounds must have equal length");
        BoxSpace { low, high }
    }
    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        BoxSpace { low: vec![low; dim], high: vec![high; dim] }
    }
    pub fn dim(&self) -> usize {
        self.low.len()
    }
    /// This observation space followed by `k` copies of `actions`: the space of an observation
    /// that also carries the last `k` actions sent ([`LastActions`]).
    pub fn with_last_actions(&self, actions: &BoxSpace, k: usize) -> BoxSpace {
        let (mut low, mut high) = (self.low.clone(), self.high.clone());
        for _ in 0..k {
            low.extend_from_slice(&actions.low);
            high.extend_from_slice(&actions.high);
        }
        BoxSpace { low, high }
    }
}

/// Where each of `n` envs starts into its first episode, for staggered starts: env `i` counts
/// as `kᵢ ~ U{0, …, max_steps − 1}` steps in, drawn from the stream `(seed, ENV_STAGGER)`, so
/// its first episode is truncated after `max_steps − kᵢ` steps and the envs' time limits fall
/// spread over `max_steps` steps instead of on one. Reset together, N envs with one time limit
/// all truncate on the same step, again every `max_steps` steps: a rollout shorter than that
/// then holds either every env's reset or none, and most hold none: once the policy has
/// learnt, only the states it already keeps, where the critic's error falls to about zero.
/// On Pendulum at 1024 envs × 16 steps PPO unlearns after 200k steps so, and staggered it does
/// not (docs/results.md). RSL-RL starts its envs this way (`init_at_random_ep_len` in
/// `rsl_rl/runners/on_policy_runner.py`, which legged_gym's and Isaac Lab's training scripts
/// turn on).
pub fn staggered_steps(n: usize, max_steps: u32, seed: u64) -> Vec<u32> {
    let mut rng = crate::rng::Stream::new(seed, crate::rng::stream::ENV_STAGGER);
    (0..n).map(|_| rng.below(max_steps)).collect()
}

/// Checks `steps` for [`VecEnv::set_episode_steps`]: one per env, each below the time limit.
pub(crate) fn check_episode_steps(
    name: &str,
    steps: &[u32],
    num_envs: usize,
    max_steps: u32,
) -> Result<()> {
    if steps.len() != num_envs {
        return Err(crate::Error::Env(format!(
            "{name}: expected {num_envs} episode step counts, got {}",
            steps.len()
        )));
    }
    if let Some((i, &k)) = steps.iter().enumerate().find(|(_, &k)| k >= max_steps) {
        return Err(crate::Error::Env(format!(
            "{name}: env {i} cannot start {k} steps into an episode of at most {max_steps}"
        )));
    }
    Ok(())
}

/// Maps [−1, 1] to the env's box: low + (a + 1)/2 · (high − low).
pub fn scale_actions(a: &[f32], space: &BoxSpace) -> Vec<f32> {
    let d = space.dim();
    a.iter()
        .enumerate()
        .map(|(i, &v)| {
            let (lo, hi) = (space.low[i % d], space.high[i % d]);
            lo + 0.5 * (v.clamp(-1.0, 1.0) + 1.0) * (hi - lo)
        })
        .collect()
}

/// What one `VecEnv::step` returns. All slices are laid out env-major: env `i`'s observation is
/// `obs[i * obs_dim..(i + 1) * obs_dim]`.
pub struct Step<'a> {
    /// The observation to act on next: the reset observation for envs whose episode just ended.
    pub obs: &'a [f32],
    pub reward: &'a [f32],
    pub terminated: &'a [bool],
    pub truncated: &'a [bool],
    /// The observation the step actually reached. Equal to `obs` except where
    /// `terminated || truncated`, where it is the last observation of the finished episode.
    pub final_obs: &'a [f32],
}

/// Statistics of an episode that finished during the last `step`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    pub env: usize,
    pub ret: f64,
    pub len: u32,
}

/// N environments in one object.
pub trait VecEnv: Send {
    /// The env's registered name (`pendulum`, `cheetah`, ...), used in error messages.
    fn name(&self) -> &str;
    fn num_envs(&self) -> usize;
    fn observation_space(&self) -> &BoxSpace;
    /// Actions outside these bounds are clipped before they reach the dynamics.
    fn action_space(&self) -> &BoxSpace;
    /// Resets every env; env `i` draws its initial state from the stream `(seed, i)`.
    fn reset(&mut self, seed: u64) -> &[f32];
    /// Steps every env with `actions` (`num_envs * act_dim` values, env-major).
    /// Errors on a wrong length or a NaN action, naming the env and the index.
    fn step(&mut self, actions: &[f32]) -> Result<Step<'_>>;
    /// Episodes that finished during the last `step`.
    fn finished_episodes(&self) -> &[EpisodeEnd];
    /// The time limit after which an episode is truncated.
    fn max_episode_steps(&self) -> u32;
    /// Counts env `i`'s current episode as `steps[i]` steps in (each below
    /// [`VecEnv::max_episode_steps`]), so it is truncated after the steps it has left; its
    /// length when it ends includes them. Called after [`VecEnv::reset`] with
    /// [`staggered_steps`] for staggered starts. An env that cannot returns an error naming
    /// itself.
    fn set_episode_steps(&mut self, _steps: &[u32]) -> Result<()> {
        Err(crate::Error::Env(format!(
            "env '{}' cannot start its episodes part-way (it does not implement \
             VecEnv::set_episode_steps)",
            self.name()
        )))
    }
    /// The primitives that make up env `env` now, for rendering. Empty where an env has nothing
    /// to draw.
    fn bodies(&self, _env: usize) -> Vec<BodyShape> {
        Vec::new()
    }
    /// Writes everything the envs need to continue exactly where they are (states, episode
    /// counters, RNG streams, the current observations) into `snap` under `prefix`.
    fn save_state(&self, _snap: &mut Snapshot, _prefix: &str) -> Result<()> {
        Err(crate::Error::Config(format!(
            "env '{}' cannot be checkpointed (it does not implement VecEnv::save_state)",
            self.name()
        )))
    }
    /// Restores what [`VecEnv::save_state`] wrote; returns the current observations.
    fn load_state(&mut self, _snap: &Snapshot, _prefix: &str) -> Result<Vec<f32>> {
        Err(crate::Error::Config(format!(
            "env '{}' cannot be restored from a checkpoint (it does not implement VecEnv::load_state)",
            self.name()
        )))
    }
}

/// Draws a drawable state of one env for rendering: a list of primitives in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyShape {
    pub pos: glam::Vec3,
    pub rot: glam::Quat,
    pub shape: Shape,
}

/// The primitives `VecEnv::bodies` reports; sizes in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box with these half-extents in the body frame.
    Cuboid {
        half_extents: glam::Vec3,
    },
    /// A capsule along the body's local axis `axis` (0 = x, 1 = y, 2 = z).
    Capsule {
        half_height: f32,
        radius: f32,
        axis: u8,
    },
    Ball {
        radius: f32,
    },
}
