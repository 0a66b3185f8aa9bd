//! Vectorised envs whose step results live in backend buffers, for algorithms that run on the
//! device (PPO's rollout, `algo::ppo`, and the off-policy step of `algo::resident`). Two kinds:
//!
//! - [`HostEnv`] wraps any [`VecEnv`]: each step reads the actions back, steps the host env and
//!   uploads its results. On the CPU backend that is a copy; on the GPU it is the one read-back
//!   per step that a host-side simulator needs.
//! - Resident envs keep their state on the device, so a rollout on them reads nothing back:
//!   [`PendulumGpu`](super::pendulum_gpu::PendulumGpu) and the robots of
//!   [`RobotGpu`](super::robot_gpu::RobotGpu) on the GPU. [`Resident::resident_env`] offers
//!   them where they exist; they record their steps into the backend's own encoder through
//!   [`crate::backend::gpu::Program`], so the backend needs to know nothing of envs.
//!
//! Semantics are [`VecEnv`]'s: terminated and truncated are kept apart, a finished env resets
//! itself, and `final_obs` holds the observation the step reached before that reset.

use super::locomotion::Task;
use super::pendulum_gpu::PendulumGpu;
use super::robot_gpu::RobotGpu;
use super::{BoxSpace, Randomization, VecEnv};
use crate::backend::{view, Backend, CpuBackend, GpuBackend, View};
use crate::checkpoint::Snapshot;
use crate::error::Result;

pub trait DeviceEnv<B: Backend> {
    fn num_envs(&self) -> usize;
    fn observation_space(&self) -> &BoxSpace;
    fn action_space(&self) -> &BoxSpace;
    /// The time limit after which an episode is truncated.
    fn max_episode_steps(&self) -> u32;
    /// Resets every env; the first observations are then in [`DeviceEnv::obs`].
    fn reset(&mut self, be: &B, seed: u64) -> Result<()>;
    /// [`VecEnv::set_episode_steps`]: counts env `i`'s current episode as `steps[i]` steps in.
    fn set_episode_steps(&mut self, be: &B, steps: &[u32]) -> Result<()>;
    /// Steps every env with `actions: [num_envs, act_dim]` in [−1, 1], which the env maps onto
    /// its action bounds as `algo::scale_actions` does.
    fn step(&mut self, be: &B, actions: View<B::Buffer>) -> Result<()>;
    /// The observations to act on next `[num_envs, obs_dim]`: reset ones where an episode ended.
    fn obs(&self) -> View<'_, B::Buffer>;
    /// The observations the last step reached, before any reset: bootstrap truncations from them.
    fn final_obs(&self) -> View<'_, B::Buffer>;
    fn reward(&self) -> View<'_, B::Buffer>;
    /// 1.0 where the last step ended its episode by termination, else 0.0.
    fn terminated(&self) -> View<'_, B::Buffer>;
    /// 1.0 where the last step hit the time limit, else 0.0.
    fn truncated(&self) -> View<'_, B::Buffer>;
    /// `(return, length)` per env where the last step ended an episode, else `(0, 0)`:
    /// `[num_envs, 2]`.
    fn episode_end(&self) -> View<'_, B::Buffer>;
    /// Whether the last step truncated any episode, where the host knows without a read-back
    /// (`None` for a resident env): a bootstrap value that no env needs is then not computed.
    fn any_truncated(&self) -> Option<bool> {
        None
    }
    fn save_state(&self, be: &B, snap: &mut Snapshot, prefix: &str) -> Result<()>;
    /// Restores what [`DeviceEnv::save_state`] wrote, after a [`DeviceEnv::reset`] with the
    /// run's seed.
    fn load_state(&mut self, be: &B, snap: &Snapshot, prefix: &str) -> Result<()>;
}

/// The envs a backend can hold on its own device. Chosen here, in the env layer, so that
/// the backend below knows nothing of envs.
pub trait Resident: Backend + Sized {
    /// An env of this name whose state lives on this device, where one exists and supports
    /// `randomization` (`None` otherwise: the host env serves).
    fn resident_env<'a>(
        &'a self,
        name: &str,
        num_envs: usize,
        seed: u64,
        randomization: &Randomization,
    ) -> Result<Option<Box<dyn DeviceEnv<Self> + 'a>>>;
}

impl Resident for CpuBackend {
    /// The CPU backend's buffers are host memory: a host env through [`HostEnv`] is resident.
    fn resident_env<'a>(
        &'a self,
        _: &str,
        _: usize,
        _: u64,
        _: &Randomization,
    ) -> Result<Option<Box<dyn DeviceEnv<Self> + 'a>>> {
        Ok(None)
    }
}

impl Resident for GpuBackend {
    fn resident_env<'a>(
        &'a self,
        name: &str,
        num_envs: usize,
        seed: u64,
        randomization: &Randomization,
    ) -> Result<Option<Box<dyn DeviceEnv<Self> + 'a>>> {
        if name == "pendulum" {
            let env = PendulumGpu::randomized(self, num_envs, seed, randomization)?;
            return Ok(Some(Box::new(env)));
        }
        if let Some(task) = Task::from_name(name) {
            let env = RobotGpu::new(self, task, num_envs, seed, randomization)?;
            return Ok(Some(Box::new(env)));
        }
        Ok(None)
    }
}

/// `env` seen through backend buffers: the backend's resident copy of it (same name, count,
/// seed and randomisation) where it has one, otherwise `env` itself through [`HostEnv`].
pub fn on_device<'a, B: Resident>(
    be: &'a B,
    env: &'a mut dyn VecEnv,
    seed: u64,
    randomization: &Randomization,
) -> Result<Box<dyn DeviceEnv<B> + 'a>> {
    if let Some(resident) = be.resident_env(env.name(), env.num_envs(), seed, randomization)? {
        eprintln!("{}: {} envs resident on the device", env.name(), env.num_envs());
        return Ok(resident);
    }
    Ok(Box::new(HostEnv::new(be, env)?))
}

/// A host [`VecEnv`] seen through backend buffers.
pub struct HostEnv<'e, B: Backend> {
    env: &'e mut dyn VecEnv,
    obs: B::Buffer,
    final_obs: B::Buffer,
    reward: B::Buffer,
    terminated: B::Buffer,
    truncated: B::Buffer,
    episode_end: B::Buffer,
    n: usize,
    od: usize,
    any_truncated: bool,
}

impl<'e, B: Backend> HostEnv<'e, B> {
    pub fn new(be: &B, env: &'e mut dyn VecEnv) -> Result<Self> {
        let (n, od) = (env.num_envs(), env.observation_space().dim());
        Ok(HostEnv {
            obs: be.zeros(n * od)?,
            final_obs: be.zeros(n * od)?,
            reward: be.zeros(n)?,
            terminated: be.zeros(n)?,
            truncated: be.zeros(n)?,
            episode_end: be.zeros(2 * n)?,
            env,
            n,
            od,
            any_truncated: false,
        })
    }

    fn clear_step(&self, be: &B) -> Result<()> {
        for (b, len) in [
            (&self.reward, self.n),
            (&self.terminated, self.n),
            (&self.truncated, self.n),
            (&self.episode_end, 2 * self.n),
        ] {
            be.fill(view(b, len), 0.0)?;
        }
        Ok(())
    }
}

fn mask(flags: &[bool]) -> Vec<f32> {
    flags.iter().map(|&f| f as u32 as f32).collect()
}

impl<B: Backend> DeviceEnv<B> for HostEnv<'_, B> {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn observation_space(&self) -> &BoxSpace {
        self.env.observation_space()
    }
    fn action_space(&self) -> &BoxSpace {
        self.env.action_space()
    }
    fn max_episode_steps(&self) -> u32 {
        self.env.max_episode_steps()
    }
    fn set_episode_steps(&mut self, _be: &B, steps: &[u32]) -> Result<()> {
        self.env.set_episode_steps(steps)
    }

    fn reset(&mut self, be: &B, seed: u64) -> Result<()> {
        let obs = self.env.reset(seed).to_vec();
        be.write(view(&self.obs, obs.len()), &obs)?;
        be.write(view(&self.final_obs, obs.len()), &obs)?;
        self.clear_step(be)
    }

    fn step(&mut self, be: &B, actions: View<B::Buffer>) -> Result<()> {
        let a = be.read(actions)?;
        let scaled = super::scale_actions(&a, self.env.action_space());
        let st = self.env.step(&scaled)?;
        self.any_truncated = st.truncated.iter().zip(st.terminated).any(|(&tu, &te)| tu && !te);
        let (n, od) = (self.n, self.od);
        be.write(view(&self.obs, n * od), st.obs)?;
        be.write(view(&self.final_obs, n * od), st.final_obs)?;
        be.write(view(&self.reward, n), st.reward)?;
        be.write(view(&self.terminated, n), &mask(st.terminated))?;
        be.write(view(&self.truncated, n), &mask(st.truncated))?;
        let mut ends = vec![0.0f32; 2 * n];
        for e in self.env.finished_episodes() {
            ends[2 * e.env] = e.ret as f32;
            ends[2 * e.env + 1] = e.len as f32;
        }
        be.write(view(&self.episode_end, 2 * n), &ends)
    }

    fn obs(&self) -> View<'_, B::Buffer> {
        view(&self.obs, self.n * self.od)
    }
    fn final_obs(&self) -> View<'_, B::Buffer> {
        view(&self.final_obs, self.n * self.od)
    }
    fn reward(&self) -> View<'_, B::Buffer> {
        view(&self.reward, self.n)
    }
    fn terminated(&self) -> View<'_, B::Buffer> {
        view(&self.terminated, self.n)
    }
    fn truncated(&self) -> View<'_, B::Buffer> {
        view(&self.truncated, self.n)
    }
    fn episode_end(&self) -> View<'_, B::Buffer> {
        view(&self.episode_end, 2 * self.n)
    }

    fn any_truncated(&self) -> Option<bool> {
        Some(self.any_truncated)
    }

    fn save_state(&self, _be: &B, snap: &mut Snapshot, prefix: &str) -> Result<()> {
        self.env.save_state(snap, prefix)
    }

    fn load_state(&mut self, be: &B, snap: &Snapshot, prefix: &str) -> Result<()> {
        let obs = self.env.load_state(snap, prefix)?;
        be.write(view(&self.obs, obs.len()), &obs)?;
        self.clear_step(be)
    }
}
