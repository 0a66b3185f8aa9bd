//! Proximal Policy Optimization (Schulman et al. 2017, arXiv:1707.06347) with GAE(λ)
//! (Schulman et al. 2016, arXiv:1506.02438), in the massively parallel form of RSL-RL (Rudin et
//! al. 2022): thousands of envs in lockstep, short rollouts, an adaptive-KL learning rate.
//!
//! The policy is a tanh-squashed diagonal Gaussian (as Brax's PPO uses), the same family as
//! SAC's actor, so a PPO policy becomes SAC's starting actor without approximation. Its head
//! outputs [μ, log σ]; with `state_dependent_std = false` the log σ rows of the last layer get
//! no weight gradient and log σ is a learned per-dimension bias (SB3's and RSL-RL's default).
//! The tanh Jacobian term of log π is the same for old and new parameters at a stored u, so the
//! ratio uses the Gaussian density of u = μ_old + σ_old ξ alone.
//!
//! Time limits bootstrap: at a truncation, γ·V(s_final) is added to the reward before GAE, and
//! only a true termination cuts the return to zero (CleanRL's PPO treats both as termination).
//!
//! An iteration is recorded as backend ops end to end (`collect`, `update`): with an env
//! resident on the device (`env::DeviceEnv`), the host uploads each epoch's permutation and
//! reads one report per iteration, and nothing else crosses. The CPU backend runs the same ops,
//! so both devices train the same way.

use std::time::Instant;

use super::normalizer::Normalizer;
use super::offpolicy::LogLine;
use crate::backend::{
    join, view, Activation, Backend, Gae, PpoPolicyLoss, PpoValueLoss, TanhGaussian, View,
};
use crate::checkpoint::{Checkpointer, Snapshot};
use crate::config::Config;
use crate::env::{DeviceEnv, HostEnv, VecEnv};
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};
use crate::rng::{stream, Stream};

#[derive(Clone, Debug, PartialEq)]
pub struct PpoConfig {
    /// Steps per env per rollout: 16 for Pendulum with 1024 envs (the SB3 side-by-side), 24 in
    /// RSL-RL's legged-robot configs.
    pub rollout: usize,
    /// Passes over each rollout: 10 (SB3 and the PPO paper's MuJoCo setting).
    pub epochs: usize,
    /// Minibatches per epoch: 32 as in the SB3 side-by-side (batch = N·T/32); RSL-RL uses 4.
    pub minibatches: usize,
    /// 0.9 on Pendulum (RL Zoo); 0.99 elsewhere (paper).
    pub gamma: f64,
    /// 0.95: paper Table 3 / RL Zoo.
    pub gae_lambda: f64,
    /// ε = 0.2: paper Table 3.
    pub clip: f64,
    /// Clip the value update to ±clip around the old value (PPO2 baselines), when set.
    pub clip_value: bool,
    /// 0.5 (SB3's vf_coef; RSL-RL uses 1.0).
    pub vf_coef: f64,
    /// 0.0 (SB3); RSL-RL uses 0.01 for locomotion.
    pub ent_coef: f64,
    /// 1e-3 on Pendulum (RL Zoo); 3e-4 elsewhere (paper).
    pub lr: f32,
    /// 0.5: global gradient-norm clip (SB3, RSL-RL).
    pub max_grad_norm: f32,
    /// Adaptive lr from the KL of each minibatch, RSL-RL's rule: ÷1.5 above 2·target, ×1.5
    /// below target/2, within [1e-5, 1e-2]. `None` keeps lr fixed.
    pub target_kl: Option<f64>,
    pub hidden: Vec<usize>,
    pub state_dependent_std: bool,
    /// Initial log σ: 0 (σ = 1, SB3 and RSL-RL).
    pub init_log_std: f32,
    pub normalize_obs: bool,
    pub normalize_advantages: bool,
}

impl PpoConfig {
    pub fn from_config(c: &Config) -> Result<Self> {
        let kl = c.f64("ppo.target_kl")?;
        Ok(PpoConfig {
            rollout: c.usize_at_least("ppo.rollout", 1)?,
            epochs: c.usize_at_least("ppo.epochs", 1)?,
            minibatches: c.usize_at_least("ppo.minibatches", 1)?,
            gamma: c.f32_in("ppo.gamma", 0.0, 1.0)? as f64,
            gae_lambda: c.f32_in("ppo.gae_lambda", 0.0, 1.0)? as f64,
            clip: c.f32_in("ppo.clip", 0.0, 10.0)? as f64,
            clip_value: c.bool("ppo.clip_value")?,
            vf_coef: c.f32_in("ppo.vf_coef", 0.0, 100.0)? as f64,
            ent_coef: c.f64("ppo.ent_coef")?,
            lr: c.positive_f32("ppo.lr")?,
            max_grad_norm: c.positive_f32("ppo.max_grad_norm")?,
            target_kl: (kl > 0.0).then_some(kl),
            hidden: c.usize_list("ppo.hidden")?,
            state_dependent_std: c.bool("ppo.state_dependent_std")?,
            init_log_std: c.f32("ppo.init_log_std")?,
            normalize_obs: c.bool("ppo.normalize_obs")?,
            normalize_advantages: c.bool("ppo.normalize_advantages")?,
        })
    }
}

/// What the periodic evaluation during training runs on.
pub struct EvalSpec {
    pub env: String,
    pub episodes: usize,
    pub seed: u64,
    pub randomization: crate::env::Randomization,
    /// Evaluate at the first iteration past each multiple of this many env steps, and at the
    /// end (1: every iteration). A locomotion episode is 1000 steps, which would otherwise cost
    /// more than the iteration itself.
    pub every: u64,
}

/// The policy and value networks, with the normaliser they were trained with, and the device
/// buffers of one rollout.
pub struct Ppo<B: Backend> {
    pub cfg: PpoConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub actor: Mlp<B>,
    pub critic: Mlp<B>,
    pub actor_opt: Adam<B>,
    pub critic_opt: Adam<B>,
    /// The host copy of the normaliser, refreshed from the device after every iteration: it
    /// is what evaluation, checkpoints and exports see.
    pub norm: Normalizer,
    actor_cache: Cache<B>,
    critic_cache: Cache<B>,
    /// Evaluation's observations (`act_deterministic`).
    obs_buf: B::Buffer,
    roll: RolloutBuffers<B>,
    seed: u64,
    noise_counter: u32,
}

/// One rollout on the device, time-major (row t·N + e is env e at step t), with the minibatch
/// scratch and the report read back once per iteration.
struct RolloutBuffers<B: Backend> {
    n: usize,
    /// Normalised observations `[T·N, obs]`, as the networks saw them.
    obs: B::Buffer,
    /// The old policy's `[μ, log σ]` `[T·N, 2A]` and its noise ξ `[T·N, A]`: u = μ + σξ.
    heads: B::Buffer,
    noise: B::Buffer,
    /// r (plus γV(s_final) at truncations), done, V, then Â and R from GAE: `[T·N]` each.
    reward: B::Buffer,
    done: B::Buffer,
    value: B::Buffer,
    adv: B::Buffer,
    ret: B::Buffer,
    /// An epoch's permutation, as u32 bit patterns.
    idx: B::Buffer,
    /// Per-step scratch: the normalised final observations, the actions, log π.
    final_obs: B::Buffer,
    action: B::Buffer,
    logp: B::Buffer,
    mb_obs: B::Buffer,
    mb_heads: B::Buffer,
    mb_noise: B::Buffer,
    mb_adv: B::Buffer,
    mb_ret: B::Buffer,
    mb_value: B::Buffer,
    policy_stats: B::Buffer,
    value_loss: B::Buffer,
    /// Everything the host needs after an iteration, in one buffer so that it is one read:
    /// see the `REPORT_*` offsets.
    report: B::Buffer,
}

type Metrics = Vec<(&'static str, f64)>;

/// The report's layout: per minibatch (policy loss, KL, clip fraction, value loss), the
/// learning rate, per rollout step (Σ return, Σ length, episodes ended), the normaliser's
/// moments `[count, mean, var]`, and the rollout's mean `[μ, log σ]`.
struct ReportLayout {
    stats: usize,
    lr: usize,
    episodes: usize,
    norm: usize,
    heads_mean: usize,
    len: usize,
}

impl<B: Backend> RolloutBuffers<B> {
    fn new(be: &B, cfg: &PpoConfig, od: usize, a: usize, n: usize) -> Result<Self> {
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
    fn new(cfg: &PpoConfig, obs_dim: usize, act_dim: usize) -> Self {
        let stats = 0;
        let lr = stats + 4 * cfg.epochs * cfg.minibatches;
        let episodes = lr + 1;
        let norm = episodes + 3 * cfg.rollout;
        let heads_mean = norm + 1 + 2 * obs_dim;
        ReportLayout { stats, lr, episodes, norm, heads_mean, len: heads_mean + 2 * act_dim }
    }
}

impl<B: Backend> Ppo<B> {
    /// `act_rows` is the most observations one `act_deterministic` call may carry (evaluation).
    pub fn new(
        be: &B,
        cfg: PpoConfig,
        obs_dim: usize,
        act_dim: usize,
        num_envs: usize,
        act_rows: usize,
        seed: u64,
    ) -> Result<Self> {
        let batch = num_envs * cfg.rollout;
        if !batch.is_multiple_of(cfg.minibatches) {
            return Err(Error::Config(format!(
                "ppo.minibatches ({}) must divide the rollout of {num_envs} envs × {} steps = {batch}",
                cfg.minibatches, cfg.rollout
            )));
        }
        let mb = batch / cfg.minibatches;
        let rows = mb.max(num_envs).max(act_rows);
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(&cfg.hidden);
        // Orthogonal init, gain √2 hidden and 0.01 on the policy head, 1 on the value head
        // (Andrychowicz et al. 2021, "What Matters in On-Policy RL", and SB3/CleanRL).
        let actor_spec = MlpSpec::new(
            &[&sizes[..], &[2 * act_dim]].concat(),
            Activation::Tanh,
            Activation::Identity,
        );
        let mut actor_params = Mlp::<B>::init_params(
            &actor_spec,
            Init::Orthogonal { hidden_gain: 2f32.sqrt(), output_gain: 0.01 },
            seed,
            stream::INIT,
        )?;
        let last = *Mlp::<B>::layout(&actor_spec).last().expect("an MLP has a layer");
        // The log σ head starts state-independent at init_log_std.
        actor_params[last.w_off + act_dim * last.inp..last.b_off].fill(0.0);
        actor_params[last.b_off + act_dim..last.b_off + 2 * act_dim].fill(cfg.init_log_std);
        let actor = Mlp::from_params(be, actor_spec, &actor_params)?;
        let critic_spec =
            MlpSpec::new(&[&sizes[..], &[1]].concat(), Activation::Tanh, Activation::Identity);
        let critic = Mlp::new(
            be,
            critic_spec,
            Init::Orthogonal { hidden_gain: 2f32.sqrt(), output_gain: 1.0 },
            seed,
            stream::INIT + 0x100,
        )?;
        let mut opt = AdamConfig::new(cfg.lr);
        opt.eps = 1e-5; // SB3's PPO and RSL-RL.
        opt.max_grad_norm = Some(cfg.max_grad_norm);
        let ppo = Ppo {
            actor_opt: Adam::new(be, opt, actor.num_params())?,
            critic_opt: Adam::new(be, opt, critic.num_params())?,
            actor_cache: actor.cache(be, rows)?,
            critic_cache: critic.cache(be, rows)?,
            actor,
            critic,
            norm: if cfg.normalize_obs {
                Normalizer::new(obs_dim)
            } else {
                Normalizer::identity(obs_dim)
            },
            obs_buf: be.zeros(rows * obs_dim)?,
            roll: RolloutBuffers::new(be, &cfg, obs_dim, act_dim, num_envs)?,
            cfg,
            obs_dim,
            act_dim,
            seed,
            noise_counter: 0,
        };
        // The device's learning rate and normaliser start from the host's.
        ppo.upload_state(be)?;
        Ok(ppo)
    }

    fn layout(&self) -> ReportLayout {
        ReportLayout::new(&self.cfg, self.obs_dim, self.act_dim)
    }

    fn report(&self, off: usize, len: usize) -> View<'_, B::Buffer> {
        View::new(&self.roll.report, off, len)
    }

    fn norm_state(&self) -> View<'_, B::Buffer> {
        self.report(self.layout().norm, 1 + 2 * self.obs_dim)
    }

    /// Writes the host normaliser and the learning rate into the device report.
    fn upload_state(&self, be: &B) -> Result<()> {
        let l = self.layout();
        be.write(self.report(l.lr, 1), &[self.actor_opt.cfg.lr])?;
        let n = &self.norm;
        let state: Vec<f32> = std::iter::once(n.count)
            .chain(n.mean.iter().copied())
            .chain(n.var.iter().copied())
            .map(|v| v as f32)
            .collect();
        be.write(self.norm_state(), &state)
    }

    /// μ and log σ for normalised observations `obs` (`rows` of them), read to the host.
    fn heads(&mut self, be: &B, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        be.write(view(&self.obs_buf, obs.len()), obs)?;
        self.actor.forward(be, view(&self.obs_buf, obs.len()), rows, &mut self.actor_cache)?;
        be.read(self.actor_cache.output())
    }

    /// Deterministic actions tanh(μ(s)) for raw observations.
    pub fn act_deterministic(&mut self, be: &B, raw_obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let obs = self.norm.normalize(raw_obs);
        let out = self.heads(be, &obs, rows)?;
        let a = self.act_dim;
        Ok((0..rows)
            .flat_map(|r| {
                out[r * 2 * a..r * 2 * a + a].iter().map(|m| m.tanh()).collect::<Vec<_>>()
            })
            .collect())
    }

    /// One rollout of `cfg.rollout` steps of every env, recorded on the device, then GAE(λ).
    fn collect(&mut self, be: &B, env: &mut dyn DeviceEnv<B>) -> Result<()> {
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

    /// Epochs × minibatches of the clipped surrogate and the value loss, on the device: the
    /// host draws each epoch's permutation and uploads it, and nothing is read back.
    fn update(&mut self, be: &B, rng: &mut Stream) -> Result<()> {
        let total = self.roll.n * self.cfg.rollout;
        let mb = total / self.cfg.minibatches;
        let (a, od) = (self.act_dim, self.obs_dim);
        let c = self.cfg.clone();
        let l = self.layout();
        let r = &self.roll;
        let lr = View::new(&r.report, l.lr, 1);
        let mut idx: Vec<u32> = (0..total as u32).collect();
        let mut k = 0;
        for _ in 0..c.epochs {
            // Fisher–Yates with the run's minibatch stream.
            for i in (1..total).rev() {
                idx.swap(i, rng.below(i as u32 + 1) as usize);
            }
            be.write(view(&r.idx, total), bytemuck::cast_slice(&idx))?;
            for m in 0..c.minibatches {
                let iv = View::new(&r.idx, m * mb, mb);
                be.gather_index(od, iv, view(&r.obs, total * od), view(&r.mb_obs, mb * od))?;
                let obs_v = view(&r.mb_obs, mb * od);
                let (actor, actor_cache, actor_opt) =
                    (&mut self.actor, &mut self.actor_cache, &mut self.actor_opt);
                let (critic, critic_cache, critic_opt) =
                    (&mut self.critic, &mut self.critic_cache, &mut self.critic_opt);
                // The policy and value updates touch disjoint networks: one core each on the CPU.
                // Each side gathers and sums its own minibatch columns, so that little runs on
                // one core between the joins.
                let slot = l.stats + 4 * k;
                let inv = 1.0 / mb as f32;
                let policy = || -> Result<()> {
                    be.gather_index(
                        2 * a,
                        iv,
                        view(&r.heads, total * 2 * a),
                        view(&r.mb_heads, mb * 2 * a),
                    )?;
                    be.gather_index(a, iv, view(&r.noise, total * a), view(&r.mb_noise, mb * a))?;
                    be.gather_index(1, iv, view(&r.adv, total), view(&r.mb_adv, mb))?;
                    if c.normalize_advantages && mb > 1 {
                        be.standardize(view(&r.mb_adv, mb))?;
                    }
                    // L = −E[min(ρÂ, clip(ρ, 1−ε, 1+ε)Â)] − c_ent·H (paper eq. 7, 9).
                    actor.forward(be, obs_v, mb, actor_cache)?;
                    be.ppo_policy_loss(
                        PpoPolicyLoss {
                            rows: mb,
                            dim: a,
                            clip: c.clip as f32,
                            ent_coef: c.ent_coef as f32,
                        },
                        actor_cache.output(),
                        view(&r.mb_heads, mb * 2 * a),
                        view(&r.mb_noise, mb * a),
                        view(&r.mb_adv, mb),
                        actor_cache.output_grad(),
                        view(&r.policy_stats, mb * 3),
                    )?;
                    actor.backward(be, obs_v, actor_cache, None, false)?;
                    if !c.state_dependent_std {
                        let last = *actor.layers.last().expect("an MLP has a layer");
                        be.fill(
                            View::new(&actor.grads, last.w_off + a * last.inp, a * last.inp),
                            0.0,
                        )?;
                    }
                    actor_opt.step_with(be, actor.params_view(), actor.grads_view(), Some(lr))?;
                    be.column_sums(
                        view(&r.policy_stats, mb * 3),
                        mb,
                        3,
                        inv,
                        View::new(&r.report, slot, 3),
                    )
                };
                let value = || -> Result<()> {
                    be.gather_index(1, iv, view(&r.ret, total), view(&r.mb_ret, mb))?;
                    be.gather_index(1, iv, view(&r.value, total), view(&r.mb_value, mb))?;
                    // c_v · ½(V − R)², optionally clipped around V_old (PPO2).
                    critic.forward(be, obs_v, mb, critic_cache)?;
                    be.ppo_value_loss(
                        PpoValueLoss {
                            rows: mb,
                            clip: c.clip_value.then_some(c.clip as f32),
                            coef: c.vf_coef as f32,
                        },
                        critic_cache.output(),
                        view(&r.mb_ret, mb),
                        view(&r.mb_value, mb),
                        critic_cache.output_grad(),
                        view(&r.value_loss, mb),
                    )?;
                    critic.backward(be, obs_v, critic_cache, None, false)?;
                    critic_opt.step_with(
                        be,
                        critic.params_view(),
                        critic.grads_view(),
                        Some(lr),
                    )?;
                    be.column_sums(
                        view(&r.value_loss, mb),
                        mb,
                        1,
                        inv,
                        View::new(&r.report, slot + 3, 1),
                    )
                };
                let (p_res, v_res) = join(be, policy, value);
                p_res?;
                v_res?;
                // After both: it sets the lr that both optimisers read at the next minibatch.
                if let Some(target) = c.target_kl {
                    be.kl_adapt(target as f32, View::new(&r.report, slot + 1, 1), lr)?;
                }
                k += 1;
            }
        }
        Ok(())
    }

    /// Reads the iteration's report (one read-back), refreshes the host normaliser and the
    /// optimisers' learning rate from it, and returns the log metrics and the episodes'
    /// (Σ return, Σ length, count).
    fn read_report(&mut self, be: &B) -> Result<(Metrics, [f64; 3])> {
        let l = self.layout();
        let rep = be.read(self.report(0, l.len))?;
        let k = (self.cfg.epochs * self.cfg.minibatches) as f64;
        let mean = |c: usize| {
            rep[l.stats..l.lr].iter().skip(c).step_by(4).map(|&v| v as f64).sum::<f64>() / k
        };
        let lr = rep[l.lr];
        self.actor_opt.cfg.lr = lr;
        self.critic_opt.cfg.lr = lr;
        let od = self.obs_dim;
        let ns = &rep[l.norm..l.norm + 1 + 2 * od];
        self.norm.count = ns[0] as f64;
        for j in 0..od {
            self.norm.mean[j] = ns[1 + j] as f64;
            self.norm.var[j] = ns[1 + od + j] as f64;
        }
        let mut ep = [0.0f64; 3];
        for t in rep[l.episodes..l.norm].chunks_exact(3) {
            for (e, &v) in ep.iter_mut().zip(t) {
                *e += v as f64;
            }
        }
        let a = self.act_dim;
        let mean_log_std =
            rep[l.heads_mean + a..l.len].iter().map(|&v| v as f64).sum::<f64>() / a as f64;
        Ok((
            vec![
                ("policy_loss", mean(0)),
                ("value_loss", mean(3)),
                ("approx_kl", mean(1)),
                ("clip_fraction", mean(2)),
                ("lr", lr as f64),
                ("action_std", mean_log_std.exp()),
            ],
            ep,
        ))
    }

    /// Trains for `steps` env steps (all envs together). With `eval`, each log line also carries
    /// `eval_return`, the deterministic policy's mean return on that spec's episodes, so that
    /// time-to-threshold can be read off `metrics.jsonl`.
    pub fn train(
        &mut self,
        be: &B,
        env: &mut dyn VecEnv,
        steps: u64,
        seed: u64,
        eval: Option<&EvalSpec>,
        on_log: &mut dyn FnMut(&LogLine) -> Result<()>,
    ) -> Result<()> {
        self.train_with(be, env, steps, seed, eval, None, None, on_log)
    }

    /// [`Ppo::train`], writing checkpoints through `ckpt` after the iterations it asks for, and
    /// continuing from `resume` when given. The env is a host one, seen through [`HostEnv`].
    #[allow(clippy::too_many_arguments)]
    pub fn train_with(
        &mut self,
        be: &B,
        env: &mut dyn VecEnv,
        steps: u64,
        seed: u64,
        eval: Option<&EvalSpec>,
        ckpt: Option<&mut Checkpointer>,
        resume: Option<&Snapshot>,
        on_log: &mut dyn FnMut(&LogLine) -> Result<()>,
    ) -> Result<()> {
        let mut env = HostEnv::new(be, env)?;
        self.train_on(be, &mut env, steps, seed, eval, ckpt, resume, on_log)
    }

    /// [`Ppo::train_with`] on any [`DeviceEnv`]: with one resident on the device (Pendulum on
    /// the GPU), the rollout, GAE and the update read nothing back until the iteration's report.
    #[allow(clippy::too_many_arguments)]
    pub fn train_on(
        &mut self,
        be: &B,
        env: &mut dyn DeviceEnv<B>,
        steps: u64,
        seed: u64,
        eval: Option<&EvalSpec>,
        mut ckpt: Option<&mut Checkpointer>,
        resume: Option<&Snapshot>,
        on_log: &mut dyn FnMut(&LogLine) -> Result<()>,
    ) -> Result<()> {
        let n = env.num_envs();
        if n != self.roll.n || env.observation_space().dim() != self.obs_dim {
            return Err(Error::Config(format!(
                "PPO was built for {} envs of {} observations, the env has {n} of {}",
                self.roll.n,
                self.obs_dim,
                env.observation_space().dim()
            )));
        }
        env.reset(be, seed)?;
        let mut rng = Stream::new(seed, stream::MINIBATCH);
        let mut step = 0u64;
        let mut wall_before = 0.0;
        if let Some(snap) = resume {
            self.load(be, snap)?;
            env.load_state(be, snap, "env")?;
            step = snap.u64("loop.step")?;
            wall_before = snap.wall_s;
            rng = snap.stream("loop.minibatch_rng")?;
        }
        let per_iter = (n * self.cfg.rollout) as u64;
        let started = Instant::now();
        while step < steps {
            let t0 = Instant::now();
            self.collect(be, env)?;
            // On the GPU the rollout is only recorded by now; rollout_s then measures recording
            // and the rest lands in update_s.
            let t_roll = t0.elapsed().as_secs_f64();
            self.update(be, &mut rng)?;
            let (mut m, ep) = self.read_report(be)?;
            step += per_iter;
            if let Some((name, v)) = m.iter().find(|(_, v)| !v.is_finite()) {
                let last = ckpt.as_ref().map(|c| c.last_good()).unwrap_or_default();
                return Err(Error::Other(format!(
                    "{name} became {v} at step {step}: training stopped{last}"
                )));
            }
            let dt = t0.elapsed().as_secs_f64();
            m.push(("steps_per_s", per_iter as f64 / dt));
            m.push(("rollout_s", t_roll));
            m.push(("update_s", dt - t_roll));
            if ep[2] > 0.0 {
                m.push(("episode_return", ep[0] / ep[2]));
                m.push(("episode_length", ep[1] / ep[2]));
            }
            let due = |spec: &EvalSpec| {
                let every = spec.every.max(1);
                step >= steps || step / every > (step - per_iter) / every
            };
            if let Some(spec) = eval.filter(|s| due(s)) {
                let r = crate::env::evaluate(
                    &mut |obs: &[f32], rows: usize| self.act_deterministic(be, obs, rows),
                    &spec.env,
                    spec.episodes,
                    spec.seed,
                    &spec.randomization,
                )?;
                m.push(("eval_return", r.mean));
            }
            let wall_s = wall_before + started.elapsed().as_secs_f64();
            on_log(&LogLine { step, wall_s, metrics: m })?;
            if let Some(c) = ckpt.as_deref_mut() {
                if c.due(step) || step >= steps {
                    // Episode statistics were just logged, so only counters remain.
                    let mut snap = Snapshot::new();
                    self.save(be, &mut snap)?;
                    env.save_state(be, &mut snap, "env")?;
                    snap.put_u64("loop.step", step);
                    snap.wall_s = wall_s;
                    snap.put_stream("loop.minibatch_rng", &rng);
                    c.save(step, snap)?;
                }
            }
        }
        Ok(())
    }

    /// The networks, both optimisers (with the adaptive lr), the normaliser and the noise
    /// counter.
    pub fn save(&self, be: &B, snap: &mut Snapshot) -> Result<()> {
        self.actor.save(be, snap, "actor")?;
        self.critic.save(be, snap, "critic")?;
        self.actor_opt.save(be, snap, "actor.opt")?;
        self.critic_opt.save(be, snap, "critic.opt")?;
        self.norm.save(snap, "obs_norm");
        snap.put_u64("noise_counter", self.noise_counter as u64);
        Ok(())
    }

    pub fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        self.actor.load(be, snap, "actor")?;
        self.critic.load(be, snap, "critic")?;
        self.actor_opt.load(be, snap, "actor.opt")?;
        self.critic_opt.load(be, snap, "critic.opt")?;
        self.norm.load(snap, "obs_norm")?;
        self.noise_counter = snap.u64("noise_counter")? as u32;
        self.upload_state(be)
    }

    /// The deterministic policy for export: the μ head as an `nn.Sequential` state_dict, plus
    /// the log σ head and the normaliser.
    pub fn export(&self, be: &B) -> Result<crate::nn::StateDict> {
        let mut sd = self.actor.state_dict(be)?;
        let a = self.act_dim;
        let n = sd.len();
        let (wname, wshape, w) = sd[n - 2].clone();
        let (bname, _, b) = sd[n - 1].clone();
        let inp = wshape[1];
        sd[n - 2] = (wname, vec![a, inp], w[..a * inp].to_vec());
        sd[n - 1] = (bname, vec![a], b[..a].to_vec());
        sd.push(("log_std_head.weight".into(), vec![a, inp], w[a * inp..].to_vec()));
        sd.push(("log_std_head.bias".into(), vec![a], b[a..].to_vec()));
        sd.push((
            "obs_mean".into(),
            vec![self.obs_dim],
            self.norm.mean.iter().map(|&v| v as f32).collect(),
        ));
        sd.push((
            "obs_var".into(),
            vec![self.obs_dim],
            self.norm.var.iter().map(|&v| v as f32).collect(),
        ));
        Ok(sd)
    }
}
