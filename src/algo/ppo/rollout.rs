//! One rollout: the device buffers it fills, the report the host reads once per iteration,
//! and the collection of `cfg.rollout` steps of every env followed by GAE(λ).

use super::{Ppo, PpoConfig};
use crate::backend::{view, Backend, Gae, TanhGaussian, View};
use crate::env::DeviceEnv;
use crate::error::Result;
use crate::rng::stream;

/// One rollout on the device, time-major (row t·N + e is env e at step t), with the minibatch
/// scratch and the report read back once per iteration.
pub(super) struct RolloutBuffers<B: Backend> {
    pub(super) n: usize,
    /// Normalised observations `[T·N, obs]`, as the networks saw them.
    pub(super) obs: B::Buffer,
    /// The old policy's `[μ, log σ]` `[T·N, 2A]` and its noise ξ `[T·N, A]`: u = μ + σξ.
    pub(super) heads: B::Buffer,
    pub(super) noise: B::Buffer,
    /// r (plus γV(s_final) at truncations), done, V, then Â and R from GAE: `[T·N]` each.
    pub(super) reward: B::Buffer,
    pub(super) done: B::Buffer,
    pub(super) value: B::Buffer,
    pub(super) adv: B::Buffer,
    pub(super) ret: B::Buffer,
    /// An epoch's permutation, as u32 bit patterns.
    pub(super) idx: B::Buffer,
    /// Per-step scratch: the normalised final observations, the actions, log π.
    pub(super) final_obs: B::Buffer,
    pub(super) action: B::Buffer,
    pub(super) logp: B::Buffer,
    pub(super) mb_obs: B::Buffer,
    pub(super) mb_heads: B::Buffer,
    pub(super) mb_noise: B::Buffer,
    pub(super) mb_adv: B::Buffer,
    pub(super) mb_ret: B::Buffer,
    pub(super) mb_value: B::Buffer,
    pub(super) policy_stats: B::Buffer,
    pub(super) value_loss: B::Buffer,
    /// Everything the host needs after an iteration, in one buffer so that it is one read:
    /// see the `REPORT_*` offsets.
    pub(super) report: B::Buffer,
}

/// The report's layout: per minibatch (policy loss, KL, clip fraction, value loss), the same
/// four averaged per epoch, the learning rate, per rollout step (Σ return, Σ length, episodes ended), the normaliser's
/// moments `[count, mean, var]`, and the rollout's mean `[μ, log σ]`.
pub(super) struct ReportLayout {
    pub(super) stats: usize,
    pub(super) epoch_stats: usize,
    pub(super) lr: usize,
    pub(super) episodes: usize,
    pub(super) norm: usize,
    pub(super) heads_mean: usize,
    pub(super) len: usize,
}

impl<B: Backend> RolloutBuffers<B> {
    pub(super) fn new(be: &B, cfg: &PpoConfig, od: usize, a: usize, n: usize) -> Result<Self> {
        let total = n * cfg.rollout;
        let mb = total / cfg.minibatches;
        Ok(RolloutBuffers {
            n,
            obs: be.zeros(total * od)?,
            heads: be.zeros(total * 2 * a)?,
            noise: be.zeros(total * a)?,
            reward: be.zeros(total)?,
            done: be.zeros(total)?,
            value: be.zeros(total)?,
            adv: be.zeros(total)?,
            ret: be.zeros(total)?,
            idx: be.zeros(total)?,
            final_obs: be.zeros(n * od)?,
            action: be.zeros(n * a)?,
            logp: be.zeros(n)?,
            mb_obs: be.zeros(mb * od)?,
            mb_heads: be.zeros(mb * 2 * a)?,
            mb_noise: be.zeros(mb * a)?,
            mb_adv: be.zeros(mb)?,
            mb_ret: be.zeros(mb)?,
            mb_value: be.zeros(mb)?,
            policy_stats: be.zeros(mb * 3)?,
            value_loss: be.zeros(mb)?,
            report: be.zeros(ReportLayout::new(cfg, od, a).len)?,
        })
    }
}

impl ReportLayout {
    pub(super) fn new(cfg: &PpoConfig, obs_dim: usize, act_dim: usize) -> Self {
        let stats = 0;
        let epoch_stats = stats + 4 * cfg.epochs * cfg.minibatches;
        let lr = epoch_stats + 4 * cfg.epochs;
        let episodes = lr + 1;
        let norm = episodes + 3 * cfg.rollout;
        let heads_mean = norm + 1 + 2 * obs_dim;
        ReportLayout {
            stats,
            epoch_stats,
            lr,
            episodes,
            norm,
            heads_mean,
            len: heads_mean + 2 * act_dim,
        }
    }
}

impl<B: Backend> Ppo<B> {
    /// One rollout of `cfg.rollout` steps of every env, recorded on the device, then GAE(λ).
    pub(super) fn collect(&mut self, be: &B, env: &mut dyn DeviceEnv<B>) -> Result<()> {
        let (n, od, a) = (self.roll.n, self.obs_dim, self.act_dim);
        let l = self.layout();
        let ns = View::new(&self.roll.report, l.norm, 1 + 2 * od);
        let clip = self.norm.clip;
        let r = &self.roll;
        for t in 0..self.cfg.rollout {
            if self.norm.update {
                be.moments_update(n, od, env.obs(), ns)?;
            }
            let obs = View::new(&r.obs, t * n * od, n * od);
            be.normalize_rows(od, clip, ns, env.obs(), obs)?;
            self.critic.forward(be, obs, n, &mut self.critic_cache)?;
            be.copy(self.critic_cache.output(), View::new(&r.value, t * n, n))?;
            self.actor.forward(be, obs, n, &mut self.actor_cache)?;
            be.copy(self.actor_cache.output(), View::new(&r.heads, t * n * 2 * a, n * 2 * a))?;
            let d = TanhGaussian {
                batch: n,
                dim: a,
                log_std_min: -20.0,
                log_std_max: 2.0,
                seed: self.seed,
                stream: stream::EXPLORE,
                counter: self.noise_counter,
            };
            self.noise_counter = self.noise_counter.wrapping_add((n * a) as u32);
            be.tanh_gaussian_sample(
                d,
                self.actor_cache.output(),
                view(&r.action, n * a),
                view(&r.logp, n),
                View::new(&r.noise, t * n * a, n * a),
            )?;
            env.step(be, view(&r.action, n * a))?;
            // Truncated episodes bootstrap from V(s_final): r + γ V(s_final), then end. Where
            // the host knows no episode was truncated, V(s_final) is not needed.
            let step = |buf| View::new(buf, t * n, n);
            let final_value = if env.any_truncated().unwrap_or(true) {
                be.normalize_rows(od, clip, ns, env.final_obs(), view(&r.final_obs, n * od))?;
                self.critic.forward(be, view(&r.final_obs, n * od), n, &mut self.critic_cache)?;
                self.critic_cache.output()
            } else {
                step(&r.value) // Read by no env: none truncated.
            };
            be.bootstrap_reward(
                self.cfg.gamma as f32,
                env.reward(),
                env.terminated(),
                env.truncated(),
                final_value,
                step(&r.reward),
                step(&r.done),
            )?;
            let ep = l.episodes + 3 * t;
            be.column_sums(env.episode_end(), n, 2, 1.0, View::new(&r.report, ep, 2))?;
            be.column_sums(step(&r.done), n, 1, 1.0, View::new(&r.report, ep + 2, 1))?;
        }
        be.normalize_rows(od, clip, ns, env.obs(), view(&r.final_obs, n * od))?;
        self.critic.forward(be, view(&r.final_obs, n * od), n, &mut self.critic_cache)?;
        let total = n * self.cfg.rollout;
        be.gae(
            Gae { envs: n, gamma: self.cfg.gamma as f32, lambda: self.cfg.gae_lambda as f32 },
            view(&r.reward, total),
            view(&r.value, total),
            view(&r.done, total),
            self.critic_cache.output(),
            view(&r.adv, total),
            view(&r.ret, total),
        )?;
        be.column_sums(
            view(&r.heads, total * 2 * a),
            total,
            2 * a,
            1.0 / total as f32,
            View::new(&r.report, l.heads_mean, 2 * a),
        )
    }

    /// GAE(λ) on the host in f64, the oracle `Backend::gae` is tested against (Schulman et al.
    /// 2016, eq. 16): Â_t = Σ (γλ)^l δ_{t+l}, δ_t = r_t + γ(1 − done_t)V(s_{t+1}) − V(s_t).
    /// Returns (advantages, returns).
    pub fn gae(
        reward: &[f64],
        value: &[f64],
        done: &[bool],
        last_value: &[f64],
        n: usize,
        gamma: f64,
        lambda: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let t_max = reward.len() / n;
        let mut adv = vec![0.0; reward.len()];
        for (e, &last) in last_value.iter().enumerate().take(n) {
            let mut next_adv = 0.0;
            for t in (0..t_max).rev() {
                let i = t * n + e;
                let next_v = if t + 1 == t_max { last } else { value[i + n] };
                let live = if done[i] { 0.0 } else { 1.0 };
                let delta = reward[i] + gamma * live * next_v - value[i];
                next_adv = delta + gamma * lambda * live * next_adv;
                adv[i] = next_adv;
            }
        }
        let ret = adv.iter().zip(value).map(|(a, v)| a + v).collect();
        (adv, ret)
    }
}
