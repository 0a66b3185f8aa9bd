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

use std::time::Instant;

use super::normalizer::Normalizer;
use super::offpolicy::LogLine;
use crate::backend::{join, view, Activation, Backend, TanhGaussian, View};
use crate::env::VecEnv;
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};
use crate::rng::{stream, Stream};
use crate::train::checkpoint::{Checkpointer, Snapshot};
use crate::train::Config;

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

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

/// The policy and value networks, with the normaliser they were trained with.
pub struct Ppo<B: Backend> {
    pub cfg: PpoConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub actor: Mlp<B>,
    pub critic: Mlp<B>,
    pub actor_opt: Adam<B>,
    pub critic_opt: Adam<B>,
    pub norm: Normalizer,
    actor_cache: Cache<B>,
    critic_cache: Cache<B>,
    obs_buf: B::Buffer,
    act_buf: B::Buffer,
    logp_buf: B::Buffer,
    xi_buf: B::Buffer,
    seed: u64,
    noise_counter: u32,
}

/// One rollout, host side, time-major: row t·N + e is env e at step t.
struct Rollout {
    obs: Vec<f32>,
    u: Vec<f32>,
    mu: Vec<f32>,
    log_std: Vec<f32>,
    logp: Vec<f64>,
    reward: Vec<f64>,
    done: Vec<bool>,
    value: Vec<f64>,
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
        Ok(Ppo {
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
            act_buf: be.zeros(rows * act_dim)?,
            logp_buf: be.zeros(rows)?,
            xi_buf: be.zeros(rows * act_dim)?,
            cfg,
            obs_dim,
            act_dim,
            seed,
            noise_counter: 0,
        })
    }

    /// μ and log σ for normalised observations `obs` (`rows` of them), read to the host.
    fn heads(&mut self, be: &B, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        be.write(view(&self.obs_buf, obs.len()), obs)?;
        self.actor.forward(be, view(&self.obs_buf, obs.len()), rows, &mut self.actor_cache)?;
        be.read(self.actor_cache.output())
    }

    fn values(&mut self, be: &B, obs: &[f32], rows: usize) -> Result<Vec<f64>> {
        be.write(view(&self.obs_buf, obs.len()), obs)?;
        self.critic.forward(be, view(&self.obs_buf, obs.len()), rows, &mut self.critic_cache)?;
        Ok(be.read(self.critic_cache.output())?.into_iter().map(|v| v as f64).collect())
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

    /// Samples a ~ π(·|s) on the device; returns (a, ξ, μ‖log σ) for `rows` normalised obs.
    fn sample(
        &mut self,
        be: &B,
        obs: &[f32],
        rows: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let out = self.heads(be, obs, rows)?;
        let a = self.act_dim;
        let d = TanhGaussian {
            batch: rows,
            dim: a,
            log_std_min: -20.0,
            log_std_max: 2.0,
            seed: self.seed,
            stream: stream::EXPLORE,
            counter: self.noise_counter,
        };
        self.noise_counter = self.noise_counter.wrapping_add((rows * a) as u32);
        be.tanh_gaussian_sample(
            d,
            self.actor_cache.output(),
            view(&self.act_buf, rows * a),
            view(&self.logp_buf, rows),
            view(&self.xi_buf, rows * a),
        )?;
        Ok((be.read(view(&self.act_buf, rows * a))?, be.read(view(&self.xi_buf, rows * a))?, out))
    }

    fn collect(
        &mut self,
        be: &B,
        env: &mut dyn VecEnv,
        obs: &mut Vec<f32>,
        stats: &mut Vec<(f64, u32)>,
    ) -> Result<(Rollout, Vec<f64>)> {
        let (n, a, t_max) = (env.num_envs(), self.act_dim, self.cfg.rollout);
        let space = env.action_space().clone();
        let mut r = Rollout {
            obs: vec![],
            u: vec![],
            mu: vec![],
            log_std: vec![],
            logp: vec![],
            reward: vec![],
            done: vec![],
            value: vec![],
        };
        for _ in 0..t_max {
            self.norm.observe(obs);
            let o = self.norm.normalize(obs);
            let v = self.values(be, &o, n)?;
            let (act, xi, out) = self.sample(be, &o, n)?;
            for e in 0..n {
                let mut lp = 0.0f64;
                for i in 0..a {
                    let mu = out[e * 2 * a + i];
                    let ls = out[e * 2 * a + a + i].clamp(-20.0, 2.0);
                    let x = xi[e * a + i];
                    r.mu.push(mu);
                    r.log_std.push(ls);
                    r.u.push(mu + ls.exp() * x);
                    lp += -0.5 * (x as f64).powi(2) - ls as f64 - HALF_LOG_2PI;
                }
                r.logp.push(lp);
            }
            let st = env.step(&super::scale_actions(&act, &space))?;
            let mut reward: Vec<f64> = st.reward.iter().map(|&x| x as f64).collect();
            // Truncated episodes bootstrap from V(s_final): r + γ V(s_final), then end.
            let truncated: Vec<usize> =
                (0..n).filter(|&e| st.truncated[e] && !st.terminated[e]).collect();
            if !truncated.is_empty() {
                let finals = self.norm.normalize(st.final_obs);
                let vf = self.values(be, &finals, n)?;
                for &e in &truncated {
                    reward[e] += self.cfg.gamma * vf[e];
                }
            }
            r.obs.extend_from_slice(&o);
            r.value.extend(v);
            r.reward.extend(reward);
            r.done.extend((0..n).map(|e| st.terminated[e] || st.truncated[e]));
            obs.copy_from_slice(st.obs);
            stats.extend(env.finished_episodes().iter().map(|e| (e.ret, e.len)));
        }
        let last = self.norm.normalize(obs);
        let last_v = self.values(be, &last, n)?;
        Ok((r, last_v))
    }

    /// GAE(λ) (Schulman et al. 2016, eq. 16): Â_t = Σ (γλ)^l δ_{t+l},
    /// δ_t = r_t + γ(1 − done_t)V(s_{t+1}) − V(s_t). Returns (advantages, returns).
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
        for e in 0..n {
            let mut next_adv = 0.0;
            for t in (0..t_max).rev() {
                let i = t * n + e;
                let next_v = if t + 1 == t_max { last_value[e] } else { value[i + n] };
                let live = if done[i] { 0.0 } else { 1.0 };
                let delta = reward[i] + gamma * live * next_v - value[i];
                next_adv = delta + gamma * lambda * live * next_adv;
                adv[i] = next_adv;
            }
        }
        let ret = adv.iter().zip(value).map(|(a, v)| a + v).collect();
        (adv, ret)
    }

    fn update(
        &mut self,
        be: &B,
        r: &Rollout,
        adv: &[f64],
        ret: &[f64],
        rng: &mut Stream,
    ) -> Result<Vec<(&'static str, f64)>> {
        let total = adv.len();
        let mb = total / self.cfg.minibatches;
        let (a, od) = (self.act_dim, self.obs_dim);
        let c = self.cfg.clone();
        let (mut sum_pl, mut sum_vl, mut sum_kl, mut sum_clip, mut k) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut idx: Vec<usize> = (0..total).collect();
        for _ in 0..c.epochs {
            // Fisher–Yates with the run's minibatch stream.
            for i in (1..total).rev() {
                idx.swap(i, rng.below(i as u32 + 1) as usize);
            }
            for chunk in idx.chunks(mb) {
                let obs: Vec<f32> = chunk
                    .iter()
                    .flat_map(|&i| r.obs[i * od..(i + 1) * od].iter().copied())
                    .collect();
                let mut advs: Vec<f64> = chunk.iter().map(|&i| adv[i]).collect();
                if c.normalize_advantages && mb > 1 {
                    let m = advs.iter().sum::<f64>() / mb as f64;
                    let s = (advs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / mb as f64).sqrt();
                    advs.iter_mut().for_each(|x| *x = (*x - m) / (s + 1e-8));
                }
                be.write(view(&self.obs_buf, mb * od), &obs)?;
                let obs_v = view(&self.obs_buf, mb * od);
                let (actor, actor_cache, actor_opt) =
                    (&mut self.actor, &mut self.actor_cache, &mut self.actor_opt);
                let (critic, critic_cache, critic_opt) =
                    (&mut self.critic, &mut self.critic_cache, &mut self.critic_opt);
                let advs = &advs;
                // The policy and value updates touch disjoint networks: one core each on the CPU.
                let policy = || -> Result<(f64, f64, f64)> {
                    // L = −E[min(ρÂ, clip(ρ, 1−ε, 1+ε)Â)] − c_ent·H (paper eq. 7, 9).
                    actor.forward(be, obs_v, mb, actor_cache)?;
                    let out = be.read(actor_cache.output())?;
                    let mut grad = vec![0.0f32; mb * 2 * a];
                    let (mut pl, mut kl, mut clipped) = (0.0, 0.0, 0.0);
                    for (j, &i) in chunk.iter().enumerate() {
                        let mut logp = 0.0;
                        let mut kl_j = 0.0;
                        for d in 0..a {
                            let mu = out[j * 2 * a + d] as f64;
                            let ls = (out[j * 2 * a + a + d] as f64).clamp(-20.0, 2.0);
                            let u = r.u[i * a + d] as f64;
                            let z = (u - mu) / ls.exp();
                            logp += -0.5 * z * z - ls - HALF_LOG_2PI;
                            let (mu0, ls0) = (r.mu[i * a + d] as f64, r.log_std[i * a + d] as f64);
                            // KL(π_old ‖ π_new) of the Gaussians, as RSL-RL's schedule measures it.
                            kl_j += ls - ls0
                                + ((2.0 * ls0).exp() + (mu0 - mu).powi(2))
                                    / (2.0 * (2.0 * ls).exp())
                                - 0.5;
                        }
                        let ratio = (logp - r.logp[i]).exp();
                        let adv_j = advs[j];
                        let unclipped = ratio * adv_j;
                        let clipped_v = ratio.clamp(1.0 - c.clip, 1.0 + c.clip) * adv_j;
                        pl -= unclipped.min(clipped_v);
                        // The gradient flows only where the unclipped term is the minimum.
                        let g_logp =
                            if unclipped <= clipped_v { -adv_j * ratio / mb as f64 } else { 0.0 };
                        clipped += (unclipped > clipped_v) as u32 as f64;
                        kl += kl_j;
                        for d in 0..a {
                            let mu = out[j * 2 * a + d] as f64;
                            let raw_ls = out[j * 2 * a + a + d] as f64;
                            let ls = raw_ls.clamp(-20.0, 2.0);
                            let z = (r.u[i * a + d] as f64 - mu) / ls.exp();
                            // ∂log N(u; μ, σ)/∂μ = z/σ, ∂/∂log σ = z² − 1; the entropy Σ log σ + const.
                            grad[j * 2 * a + d] = (g_logp * z / ls.exp()) as f32;
                            let g_ls = if (-20.0..=2.0).contains(&raw_ls) {
                                g_logp * (z * z - 1.0) - c.ent_coef / mb as f64
                            } else {
                                0.0
                            };
                            grad[j * 2 * a + a + d] = g_ls as f32;
                        }
                    }
                    be.write(actor_cache.output_grad(), &grad)?;
                    actor.backward(be, obs_v, actor_cache, None, false)?;
                    if !c.state_dependent_std {
                        let last = *actor.layers.last().expect("an MLP has a layer");
                        be.fill(
                            View::new(&actor.grads, last.w_off + a * last.inp, a * last.inp),
                            0.0,
                        )?;
                    }
                    actor_opt.step(be, actor.params_view(), actor.grads_view())?;
                    Ok((pl, kl, clipped))
                };
                let value = || -> Result<f64> {
                    // c_v · ½(V − R)², optionally clipped around V_old (PPO2).
                    critic.forward(be, obs_v, mb, critic_cache)?;
                    let v: Vec<f64> =
                        be.read(critic_cache.output())?.into_iter().map(|x| x as f64).collect();
                    let mut vgrad = vec![0.0f32; mb];
                    let mut vl = 0.0;
                    for (j, &i) in chunk.iter().enumerate() {
                        let target = ret[i];
                        let d = v[j] - target;
                        let mut g = d;
                        let mut loss = 0.5 * d * d;
                        if c.clip_value {
                            let v_clip = r.value[i] + (v[j] - r.value[i]).clamp(-c.clip, c.clip);
                            let dc = v_clip - target;
                            if 0.5 * dc * dc > loss {
                                loss = 0.5 * dc * dc;
                                let inside = (v[j] - r.value[i]).abs() < c.clip;
                                g = if inside { dc } else { 0.0 };
                            }
                        }
                        vl += loss;
                        vgrad[j] = (c.vf_coef * g / mb as f64) as f32;
                    }
                    be.write(critic_cache.output_grad(), &vgrad)?;
                    critic.backward(be, obs_v, critic_cache, None, false)?;
                    critic_opt.step(be, critic.params_view(), critic.grads_view())?;
                    Ok(vl)
                };
                let (p_res, v_res) = join(be, policy, value);
                let (pl, kl, clipped) = p_res?;
                let vl = v_res?;

                let kl_mean = kl / mb as f64;
                if let Some(target) = c.target_kl {
                    let lr = &mut self.actor_opt.cfg.lr;
                    if kl_mean > 2.0 * target {
                        *lr = (*lr / 1.5).max(1e-5);
                    } else if kl_mean < target / 2.0 && kl_mean > 0.0 {
                        *lr = (*lr * 1.5).min(1e-2);
                    }
                    self.critic_opt.cfg.lr = *lr;
                }
                sum_pl += pl / mb as f64;
                sum_vl += vl / mb as f64;
                sum_kl += kl_mean;
                sum_clip += clipped / mb as f64;
                k += 1.0;
            }
        }
        let mean_log_std =
            r.log_std.iter().map(|&v| v as f64).sum::<f64>() / r.log_std.len() as f64;
        Ok(vec![
            ("policy_loss", sum_pl / k),
            ("value_loss", sum_vl / k),
            ("approx_kl", sum_kl / k),
            ("clip_fraction", sum_clip / k),
            ("lr", self.actor_opt.cfg.lr as f64),
            ("action_std", mean_log_std.exp()),
        ])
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
    /// continuing from `resume` when given.
    #[allow(clippy::too_many_arguments)]
    pub fn train_with(
        &mut self,
        be: &B,
        env: &mut dyn VecEnv,
        steps: u64,
        seed: u64,
        eval: Option<&EvalSpec>,
        mut ckpt: Option<&mut Checkpointer>,
        resume: Option<&Snapshot>,
        on_log: &mut dyn FnMut(&LogLine) -> Result<()>,
    ) -> Result<()> {
        let n = env.num_envs();
        let mut obs = env.reset(seed).to_vec();
        let mut rng = Stream::new(seed, stream::MINIBATCH);
        let mut step = 0u64;
        let mut wall_before = 0.0;
        let mut stats: Vec<(f64, u32)> = Vec::new();
        if let Some(snap) = resume {
            self.load(be, snap)?;
            obs = env.load_state(snap, "env")?;
            step = snap.u64("loop.step")?;
            wall_before = snap.float("loop.wall_s")?;
            rng = snap.stream("loop.minibatch_rng")?;
        }
        let started = Instant::now();
        while step < steps {
            let t0 = Instant::now();
            let (r, last_v) = self.collect(be, env, &mut obs, &mut stats)?;
            let t_roll = t0.elapsed().as_secs_f64();
            let (adv, ret) = Self::gae(
                &r.reward,
                &r.value,
                &r.done,
                &last_v,
                n,
                self.cfg.gamma,
                self.cfg.gae_lambda,
            );
            let mut m = self.update(be, &r, &adv, &ret, &mut rng)?;
            step += (n * self.cfg.rollout) as u64;
            if let Some((name, v)) = m.iter().find(|(_, v)| !v.is_finite()) {
                let last = ckpt.as_ref().map(|c| c.last_good()).unwrap_or_default();
                return Err(Error::Other(format!(
                    "{name} became {v} at step {step}: training stopped{last}"
                )));
            }
            let dt = t0.elapsed().as_secs_f64();
            m.push(("steps_per_s", (n * self.cfg.rollout) as f64 / dt));
            m.push(("rollout_s", t_roll));
            m.push(("update_s", dt - t_roll));
            if !stats.is_empty() {
                let k = stats.len() as f64;
                m.push(("episode_return", stats.iter().map(|s| s.0).sum::<f64>() / k));
                m.push(("episode_length", stats.iter().map(|s| s.1 as f64).sum::<f64>() / k));
                stats.clear();
            }
            let due = |spec: &EvalSpec| {
                let every = spec.every.max(1);
                step >= steps || step / every > (step - (n * self.cfg.rollout) as u64) / every
            };
            if let Some(spec) = eval.filter(|s| due(s)) {
                let r = super::run::evaluate(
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
                    // Episode statistics were just logged and cleared, so only counters remain.
                    let mut snap = Snapshot::new();
                    self.save(be, &mut snap)?;
                    env.save_state(&mut snap, "env")?;
                    snap.put_u64("loop.step", step);
                    snap.put_float("loop.wall_s", wall_s);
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
        Ok(())
    }

    /// The deterministic policy for export: the μ head as an `nn.Sequential` state_dict, plus
    /// the log σ head and the normaliser.
    pub fn export(&self, be: &B) -> Result<Vec<(String, Vec<usize>, Vec<f32>)>> {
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
