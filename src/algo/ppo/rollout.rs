//! One rollout: the device buffers it fills, the report the host reads once per iteration,
//! and the collection of `cfg.rollout` steps of every env followed by GAE(λ).

use super::{Ppo, PpoConfig};
use crate::backend::{view, Backend, Gae, Sde, TanhGaussian, View};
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
            let heads = View::new(&r.heads, t * n * 2 * a, n * 2 * a);
            let noise = View::new(&r.noise, t * n * a, n * a);
            if let (Some(sde), Some(every)) = (&mut self.sde, self.cfg.sde_sample_freq) {
                // SB3 draws new matrices at each rollout's start and every `every` steps of it.
                let (h, hl) = (sde.latent, self.cfg.hidden.len() - 1);
                if t == 0 || (every > 0 && t % every == 0) {
                    let mut z = vec![0.0; n * h * a];
                    sde.rng.fill_normal(&mut z);
                    be.write(view(&sde.z, n * h * a), &z)?;
                }
                let p = Sde { rows: n, latent: h, dim: a };
                let f = self.actor_cache.layer_output(hl, h);
                let log_std = view(&sde.log_std, h * a);
                be.sde_log_std(p, f, log_std, self.actor_cache.output())?;
                be.copy(self.actor_cache.output(), heads)?;
                be.sde_sample(
                    p,
                    self.cfg.squash,
                    f,
                    log_std,
                    view(&sde.z, n * h * a),
                    self.actor_cache.output(),
                    view(&r.action, n * a),
                    noise,
                )?;
            } else {
                be.copy(self.actor_cache.output(), heads)?;
                let d = TanhGaussian {
                    squash: self.cfg.squash,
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
                    noise,
                )?;
            }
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

#[cfg(test)]
mod tests {
    use super::super::{GradClip, KlSchedule, Ppo, PpoConfig};
    use crate::backend::{view, Backend, CpuBackend, Squash, View};
    use crate::env::{self, DeviceEnv, HostEnv, Randomization};
    use crate::rng::{stream, Stream};

    fn sde_config(every: usize) -> PpoConfig {
        PpoConfig {
            rollout: 10,
            epochs: 1,
            minibatches: 2,
            gamma: 0.9,
            gae_lambda: 0.95,
            clip: 0.2,
            clip_value: false,
            vf_coef: 0.5,
            ent_coef: 0.0,
            lr: 1e-3,
            max_grad_norm: 0.5,
            grad_clip: GradClip::Network,
            mean_in_env_units: false,
            action_box: None,
            target_kl: None,
            kl_schedule: KlSchedule::Epoch,
            kl_lr_max: crate::backend::KL_LR_MAX,
            squash: Squash::Tanh,
            sde_sample_freq: Some(every),
            hidden: vec![6, 5],
            state_dependent_std: false,
            init_log_std: 0.0,
            normalize_obs: true,
            normalize_advantages: true,
            stagger_episodes: false,
        }
    }

    /// gSDE's exploration noise is ε_t = f(s_t)·(e^L ⊙ Z_k) with the Z drawn at the last
    /// resample k ≤ t, and the draws happen at t = 0, every, 2·every, … of each rollout (SB3's
    /// schedule): each stored step's σξ is checked against the features of its own observation
    /// and the draw the host stream replays, so noise redrawn a step early or late, or not held
    /// between draws, fails. The deterministic action does not depend on L.
    #[test]
    fn sde_noise_is_held_between_resamples_and_redrawn_on_schedule() {
        let be = CpuBackend::new();
        for every in [0usize, 1, 3, 4] {
            let (n, h, a, seed) = (7usize, 5usize, 1usize, 11u64);
            let mut host = env::make("pendulum", n, seed, &Randomization::none()).unwrap();
            let mut dev = HostEnv::new(&be, host.as_mut()).unwrap();
            dev.reset(&be, seed).unwrap();
            let mut ppo = Ppo::new(&be, sde_config(every), 3, a, n, n, seed).unwrap();
            let l: Vec<f32> = (0..h * a).map(|k| -0.9 + 0.3 * k as f32).collect();
            be.write(view(&ppo.sde.as_ref().unwrap().log_std, h * a), &l).unwrap();
            let probe = [0.3f32, -0.8, 1.5, -0.2, 0.9, 0.1];
            let before = ppo.act_deterministic(&be, &probe, 2).unwrap();
            ppo.collect(&be, &mut dev).unwrap();

            let mut replay = Stream::new(seed, stream::SDE);
            let mut z = vec![0.0f32; n * h * a];
            let (heads, noise) = (
                be.read(view(&ppo.roll.heads, 10 * n * 2 * a)).unwrap(),
                be.read(view(&ppo.roll.noise, 10 * n * a)).unwrap(),
            );
            for t in 0..10 {
                if t == 0 || (every > 0 && t % every == 0) {
                    z.iter_mut().for_each(|v| *v = replay.normal());
                }
                let obs = View::new(&ppo.roll.obs, t * n * 3, n * 3);
                ppo.actor.forward(&be, obs, n, &mut ppo.actor_cache).unwrap();
                let f = be.read(ppo.actor_cache.layer_output(1, h)).unwrap();
                for e in 0..n {
                    let want: f32 = (0..h).map(|i| f[e * h + i] * l[i].exp() * z[e * h + i]).sum();
                    let row = t * n + e;
                    let sigma = heads[row * 2 * a + a].clamp(-20.0, 2.0).exp();
                    let got = sigma * noise[row * a];
                    assert!(
                        (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                        "every {every}, step {t}, env {e}: ε {got}, want {want}"
                    );
                }
            }
            assert_eq!(
                ppo.sde.as_ref().unwrap().rng,
                replay,
                "every {every}: as many draws as the schedule"
            );
            // The deterministic action is tanh(μ(s)) whatever L is.
            be.write(view(&ppo.sde.as_ref().unwrap().log_std, h * a), &vec![1.0; h * a]).unwrap();
            assert_eq!(before, ppo.act_deterministic(&be, &probe, 2).unwrap(), "every {every}");
        }
    }

    /// With `squash = Clip` the rollout sends clip(μ + σξ, −1, 1) (SB3's PPO), and the stored
    /// ξ and heads give back that u; with a wide σ most actions sit on the bounds, which tanh
    /// never reaches. The deterministic action is clip(μ): 1 exactly for a μ of 3, where tanh
    /// gives 0.995. Both with and without gSDE.
    #[test]
    fn a_clipped_policy_explores_and_acts_within_the_bounds() {
        let be = CpuBackend::new();
        for sde in [None, Some(4)] {
            let (n, a, seed) = (9usize, 1usize, 5u64);
            let mut cfg = sde_config(0);
            (cfg.squash, cfg.sde_sample_freq, cfg.init_log_std) = (Squash::Clip, sde, 1.0);
            let mut host = env::make("pendulum", n, seed, &Randomization::none()).unwrap();
            let mut dev = HostEnv::new(&be, host.as_mut()).unwrap();
            dev.reset(&be, seed).unwrap();
            let mut ppo = Ppo::new(&be, cfg, 3, a, n, n, seed).unwrap();
            ppo.collect(&be, &mut dev).unwrap();
            let rows = 10 * n;
            let heads = be.read(view(&ppo.roll.heads, rows * 2 * a)).unwrap();
            let noise = be.read(view(&ppo.roll.noise, rows * a)).unwrap();
            let action = be.read(view(&ppo.roll.action, n * a)).unwrap();
            // The action buffer holds the last step's actions.
            let last = (rows - n) * a;
            for e in 0..n {
                let (mu, ls) = (heads[(last + e) * 2], heads[(last + e) * 2 + 1]);
                let u = mu + ls.clamp(-20.0, 2.0).exp() * noise[last + e];
                assert!(
                    (action[e] - u.clamp(-1.0, 1.0)).abs() <= 1e-5,
                    "{sde:?}, env {e}: action {} for u {u}",
                    action[e]
                );
            }
            let mut bounded = 0;
            for r in 0..rows {
                let u = heads[r * 2] + heads[r * 2 + 1].clamp(-20.0, 2.0).exp() * noise[r];
                bounded += (u.abs() >= 1.0) as usize;
            }
            assert!(bounded > rows / 3, "{sde:?}: only {bounded} of {rows} u outside the bounds");
            // μ's bias at 3 and at −3: the deterministic actions are the bounds themselves.
            let probe = [0.3f32, -0.8, 1.5];
            let last_layer = *ppo.actor.layers.last().unwrap();
            for (bias, want) in [(3.0f32, 1.0f32), (-3.0, -1.0)] {
                be.write(View::new(&ppo.actor.params, last_layer.b_off, 1), &[bias]).unwrap();
                // The μ rows' weights are tiny (gain 0.01), so μ ≈ the bias.
                assert_eq!(ppo.act_deterministic(&be, &probe, 1).unwrap(), [want], "{sde:?}");
            }
        }
    }
}
