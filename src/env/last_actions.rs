//! [`LastActions`]: any [`VecEnv`] whose observation also carries the last k actions sent to it.
//!
//! With a latency of k steps the action applied now was sent k steps ago, so the physical state
//! alone no longer says what happens next: the actions still on their way do too. Appending the
//! last k sent actions makes the observation Markov again for latencies up to k. The actions are
//! those the agent sent, clipped to the action box as the env clips them: what a deployed
//! policy knows without measuring anything. They carry no observation noise.
//!
//! Env `i`'s observation is `[inner observation, a_{t−1}, a_{t−2}, …, a_{t−k}]`, newest first;
//! the first observation of an episode carries zeros, as the env's delay line applies zero
//! actions before the first one arrives.

use super::{BodyShape, BoxSpace, EpisodeEnd, Step, VecEnv};
use crate::checkpoint::Snapshot;
use crate::error::Result;

/// Rows `[observation | history]`, env by env, from `obs` (`dim` per env) and `history` (`h`
/// per env): the layout of [`LastActions`]' observations and of the resident envs' rows.
pub(crate) fn join_rows(obs: &[f32], dim: usize, history: &[f32], h: usize) -> Vec<f32> {
    let n = obs.len() / dim.max(1);
    let mut rows = Vec::with_capacity(n * (dim + h));
    for i in 0..n {
        rows.extend_from_slice(&obs[i * dim..(i + 1) * dim]);
        rows.extend_from_slice(&history[i * h..(i + 1) * h]);
    }
    rows
}

/// The observation part (`dim` per env) of rows `[observation | history]` of `dim + h`: what
/// the host env checkpoints as its observations.
pub(crate) fn observation_part(rows: &[f32], dim: usize, h: usize) -> Vec<f32> {
    rows.chunks_exact(dim + h).flat_map(|r| r[..dim].iter().copied()).collect()
}

pub struct LastActions {
    inner: Box<dyn VecEnv>,
    k: usize,
    act_dim: usize,
    inner_dim: usize,
    observation_space: BoxSpace,
    /// The inner env's action box, which the history clips to as the env does.
    action_space: BoxSpace,
    /// `[num_envs, k, act_dim]`: each env's last k clipped actions, newest first.
    sent: Vec<f32>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

impl LastActions {
    /// `inner` observing its last `k` actions, reset with `seed` (`k` = 0 observes none).
    pub fn new(inner: Box<dyn VecEnv>, k: usize, seed: u64) -> Self {
        let (n, inner_dim) = (inner.num_envs(), inner.observation_space().dim());
        let act_dim = inner.action_space().dim();
        let observation_space =
            inner.observation_space().with_last_actions(inner.action_space(), k);
        let dim = inner_dim + k * act_dim;
        let mut env = LastActions {
            action_space: inner.action_space().clone(),
            inner,
            k,
            act_dim,
            inner_dim,
            observation_space,
            sent: vec![0.0; n * k * act_dim],
            obs: vec![0.0; n * dim],
            final_obs: vec![0.0; n * dim],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
        };
        env.reset(seed);
        env
    }

    /// Rebuilds `obs` from the inner env's observations and `sent`.
    fn compose_obs(&mut self, inner: &[f32]) {
        self.obs = join_rows(inner, self.inner_dim, &self.sent, self.k * self.act_dim);
    }
}

impl VecEnv for LastActions {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn max_episode_steps(&self) -> u32 {
        self.inner.max_episode_steps()
    }
    fn set_episode_steps(&mut self, steps: &[u32]) -> Result<()> {
        self.inner.set_episode_steps(steps)
    }

    fn reset(&mut self, seed: u64) -> &[f32] {
        let inner = self.inner.reset(seed).to_vec();
        self.sent.fill(0.0);
        self.compose_obs(&inner);
        self.final_obs.copy_from_slice(&self.obs);
        self.reward.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        &self.obs
    }

    fn step(&mut self, actions: &[f32]) -> Result<Step<'_>> {
        let (d, a, h) = (self.inner_dim, self.act_dim, self.k * self.act_dim);
        let space = &self.action_space;
        let step = self.inner.step(actions)?;
        self.reward.copy_from_slice(step.reward);
        self.terminated.copy_from_slice(step.terminated);
        self.truncated.copy_from_slice(step.truncated);
        for i in 0..self.terminated.len() {
            let (w, te, tr) = (d + h, self.terminated[i], self.truncated[i]);
            let row = &mut self.obs[i * w..(i + 1) * w];
            let fin = &mut self.final_obs[i * w..(i + 1) * w];
            let sent = &mut self.sent[i * h..(i + 1) * h];
            let act = &actions[i * a..(i + 1) * a];
            let (o, f) = (&step.obs[i * d..(i + 1) * d], &step.final_obs[i * d..(i + 1) * d]);
            // The history shifts by one action and the newest, clipped as the env clips it,
            // goes in front.
            if h > 0 {
                sent.copy_within(0..h - a, a);
                for (j, s) in sent[..a].iter_mut().enumerate() {
                    *s = act[j].clamp(space.low[j], space.high[j]);
                }
            }
            fin[..d].copy_from_slice(f);
            fin[d..].copy_from_slice(sent);
            if te || tr {
                sent.fill(0.0);
            }
            row[..d].copy_from_slice(o);
            row[d..].copy_from_slice(sent);
        }
        Ok(Step {
            obs: &self.obs,
            reward: &self.reward,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_obs: &self.final_obs,
        })
    }

    fn finished_episodes(&self) -> &[EpisodeEnd] {
        self.inner.finished_episodes()
    }

    fn bodies(&self, env: usize) -> Vec<BodyShape> {
        self.inner.bodies(env)
    }

    fn save_state(&self, snap: &mut Snapshot, prefix: &str) -> Result<()> {
        self.inner.save_state(snap, prefix)?;
        snap.put_f32(format!("{prefix}.last_actions"), self.sent.clone());
        Ok(())
    }

    fn load_state(&mut self, snap: &Snapshot, prefix: &str) -> Result<Vec<f32>> {
        let key = format!("{prefix}.last_actions");
        let sent = snap.f32(&key, self.sent.len())?.to_vec();
        let inner = self.inner.load_state(snap, prefix)?;
        self.sent = sent;
        self.compose_obs(&inner);
        self.final_obs.copy_from_slice(&self.obs);
        Ok(self.obs.clone())
    }
}
