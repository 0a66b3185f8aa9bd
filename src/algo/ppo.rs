//! Proximal Policy Optimization (Schulman et al. 2017, arXiv:1707.06347) with GAE(λ)
//! (Schulman et al. 2016, arXiv:1506.02438), in the massively parallel form of RSL-RL (Rudin et
//! al. 2022): thousands of envs in lockstep, short rollouts, an adaptive-KL learning rate.
//!
//! The policy is a tanh-squashed diagonal Gaussian (as Brax's PPO uses), the same family as
//! SAC's actor, so a PPO policy becomes SAC's starting actor without approximation. Its head
//! outputs [μ, log σ]; with `state_dependent_std = false` the log σ rows of the last layer get
//! no weight gradient and log σ is a learned per-dimension bias (SB3's and RSL-RL's default).
//! The tanh Jacobian term of log π is the same for old and new parameters at a stored u, so the
//! ratio uses the Gaussian density of u = μ_old + σ_old ξ alone. With `ppo.squash = "clip"` the
//! env gets clip(u, −1, 1) instead (Stable-Baselines3's PPO) and the loss is the same one on u.
//!
//! Time limits bootstrap: at a truncation, γ·V(s_final) is added to the reward before GAE, and
//! only a true termination cuts the return to zero (CleanRL's PPO treats both as termination).
//!
//! An iteration is recorded as backend ops end to end (`collect`, `update`): with an env
//! resident on the device (`env::DeviceEnv`), the host uploads each epoch's permutation and
//! reads one report per iteration, and nothing else crosses. The CPU backend runs the same ops,
//! so both devices train the same way.

mod rollout;
mod update;

pub use self::update::RolloutData;

use std::time::Instant;

use self::rollout::{ReportLayout, RolloutBuffers};
use super::normalizer::Normalizer;
use super::{Learner, Metrics};
use crate::backend::{view, Activation, Backend, Squash, View};
use crate::checkpoint::Snapshot;
use crate::config::{at_least, f32_in, positive_f32, Config};
use crate::env::{BoxSpace, DeviceEnv};
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};
use crate::rng::{stream, Stream};

/// PPO's settings, read from the `[ppo]` section; each default and its source are in
/// `config::Ppo`.
#[derive(Clone, Debug, PartialEq)]
pub struct PpoConfig {
    /// Steps per env per rollout.
    pub rollout: usize,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Minibatches per epoch (batch = N·T/minibatches).
    pub minibatches: usize,
    /// The discount γ.
    pub gamma: f64,
    /// GAE's λ.
    pub gae_lambda: f64,
    /// The surrogate's clip range ε.
    pub clip: f64,
    /// Clip the value update to ±clip around the old value (PPO2 baselines), when set.
    pub clip_value: bool,
    /// The value loss's weight c_v.
    pub vf_coef: f64,
    /// The entropy bonus's weight c_ent.
    pub ent_coef: f64,
    /// The starting learning rate of the actor and the critic.
    pub lr: f32,
    /// The gradient-norm clip.
    pub max_grad_norm: f32,
    /// What one `max_grad_norm` clip spans: see [`GradClip`].
    pub grad_clip: GradClip,
    /// Learn the mean in the env's action units, as SB3 does, rather than in [−1, 1]: see
    /// [`Ppo::mean_runs`]. Needs `action_box`.
    pub mean_in_env_units: bool,
    /// The env's action box, for `mean_in_env_units` (`train::run` sets it).
    pub action_box: Option<BoxSpace>,
    /// Adaptive lr toward this KL(π_old ‖ π), RSL-RL's rule: ÷1.5 above 2·target, ×1.5 below
    /// target/2, within [1e-5, 1e-2]; or, with [`KlSchedule::EarlyStop`], the KL that ends a
    /// rollout's updates. 0.01 (RSL-RL's `desired_kl`); `None` keeps lr fixed.
    pub target_kl: Option<f64>,
    /// Which KL the rule reads, and so how often the lr moves: see [`KlSchedule`].
    pub kl_schedule: KlSchedule,
    /// The adaptive lr's ceiling: [`crate::backend::KL_LR_MAX`], RSL-RL's, by default.
    pub kl_lr_max: f32,
    /// tanh(u) or clip(u, −1, 1) as the action, for exploring and acting alike.
    pub squash: Squash,
    /// gSDE exploration (see [`crate::backend::Sde`]): `Some(every)` draws new exploration
    /// matrices every `every` rollout steps (0: once per rollout); `None` explores with
    /// independent Gaussian noise.
    pub sde_sample_freq: Option<usize>,
    pub hidden: Vec<usize>,
    pub state_dependent_std: bool,
    /// The initial log σ.
    pub init_log_std: f32,
    pub normalize_obs: bool,
    pub normalize_advantages: bool,
    /// Start the envs staggered into their first episodes: see [`crate::env::staggered_steps`].
    pub stagger_episodes: bool,
}

impl PpoConfig {
    /// The KL that ends a rollout's updates, with [`KlSchedule::EarlyStop`].
    pub fn early_stop_kl(&self) -> Option<f64> {
        self.target_kl.filter(|_| self.kl_schedule == KlSchedule::EarlyStop)
    }

    /// The `[ppo]` section, range-checked.
    pub fn from_config(c: &Config) -> Result<Self> {
        let s = &c.ppo;
        if s.use_sde && s.hidden.is_empty() {
            return Err(Error::Config("ppo.use_sde needs a hidden layer for its features".into()));
        }
        Ok(PpoConfig {
            rollout: at_least("ppo.rollout", s.rollout, 1)?,
            epochs: at_least("ppo.epochs", s.epochs, 1)?,
            minibatches: at_least("ppo.minibatches", s.minibatches, 1)?,
            gamma: f32_in("ppo.gamma", s.gamma, 0.0, 1.0)? as f64,
            gae_lambda: f32_in("ppo.gae_lambda", s.gae_lambda, 0.0, 1.0)? as f64,
            clip: f32_in("ppo.clip", s.clip, 0.0, 10.0)? as f64,
            clip_value: s.clip_value,
            vf_coef: f32_in("ppo.vf_coef", s.vf_coef, 0.0, 100.0)? as f64,
            ent_coef: s.ent_coef,
            lr: positive_f32("ppo.lr", s.lr)?,
            max_grad_norm: positive_f32("ppo.max_grad_norm", s.max_grad_norm)?,
            grad_clip: GradClip::parse(&s.grad_clip)?,
            mean_in_env_units: match s.mean_units.as_str() {
                "normalised" => false,
                "env" => true,
                other => {
                    return Err(Error::Config(format!(
                        "ppo.mean_units is '{other}'; expected normalised or env"
                    )))
                }
            },
            action_box: None,
            target_kl: (s.target_kl > 0.0).then_some(s.target_kl),
            kl_schedule: KlSchedule::parse(&s.kl_schedule)?,
            kl_lr_max: f32_in("ppo.kl_lr_max", s.kl_lr_max, crate::backend::KL_LR_MIN, 1.0)?,
            squash: Squash::parse("ppo.squash", &s.squash)?,
            sde_sample_freq: s.use_sde.then_some(s.sde_sample_freq),
            hidden: s.hidden.clone(),
            state_dependent_std: s.state_dependent_std,
            init_log_std: s.init_log_std as f32,
            normalize_obs: s.normalize_obs,
            normalize_advantages: s.normalize_advantages,
            stagger_episodes: s.stagger_episodes,
        })
    }
}

/// What `ppo.target_kl` does, and when: the adaptive-KL rule moving the learning rate, or an
/// early stop. A minibatch's KL is that of the current
/// policy from the rollout's, so it accumulates over an iteration's updates: once it passes
/// 2·target no lr brings it back, and a rule applied after every minibatch divides the lr by 1.5
/// at each one left. At SB3's 10 × 32 minibatches on Pendulum that held the lr at its floor
/// for 52% of all updates (docs/results.md, "The adaptive-KL schedule").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KlSchedule {
    /// After every minibatch, on its KL: RSL-RL's (`rsl_rl/algorithms/ppo.py`), made for its
    /// 4 × 5 minibatches.
    Minibatch,
    /// After every epoch, on the mean KL of its minibatches, the whole rollout's: at most
    /// 1.5^epochs per rollout whatever the minibatch count.
    Epoch,
    /// Once per rollout, after its last epoch, on that epoch's mean KL: the rollout's whole
    /// drift from the policy that collected it. The epoch rule reads a KL that restarts from 0
    /// at every rollout and grows through its epochs, so at 10 epochs it raises the lr in the
    /// first epochs and lowers it in the last, by up to 1.5^10 within one rollout; this rule
    /// moves it by at most 1.5 a rollout.
    Rollout,
    /// No adaptive rule: the lr stays at `ppo.lr`, and once a minibatch's KL passes 1.5 ×
    /// target, the rollout's remaining updates are skipped (Stable-Baselines3's `target_kl`,
    /// `ppo.py`). SB3 checks before the minibatch's step, here it takes effect from the next
    /// minibatch on, since the KL comes with the gradient; Adam's step count still advances
    /// over the skipped steps.
    EarlyStop,
}

impl KlSchedule {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "minibatch" => Ok(KlSchedule::Minibatch),
            "epoch" => Ok(KlSchedule::Epoch),
            "rollout" => Ok(KlSchedule::Rollout),
            "early_stop" => Ok(KlSchedule::EarlyStop),
            _ => Err(Error::Config(format!(
                "ppo.kl_schedule is '{s}'; expected minibatch, epoch, rollout or early_stop"
            ))),
        }
    }
}

/// What one gradient-norm clip spans.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GradClip {
    /// Each network on its own: the actor, the critic and gSDE's log σ matrix are each clipped
    /// to `max_grad_norm`.
    Network,
    /// One norm over all of them together, as SB3's PPO (`ppo.py`) and RSL-RL's
    /// (`algorithms/ppo.py`) call `clip_grad_norm_` once on the whole policy: a large value
    /// gradient then shrinks the policy's step too.
    Joint,
}

impl GradClip {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "network" => Ok(GradClip::Network),
            "joint" => Ok(GradClip::Joint),
            _ => Err(Error::Config(format!("ppo.grad_clip is '{s}'; expected network or joint"))),
        }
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
    /// gSDE's state, with `cfg.sde_sample_freq`.
    sde: Option<SdeState<B>>,
    /// With `cfg.mean_in_env_units`, the actor's parameters that produce the mean, as runs
    /// (start, length, 1/h) for each dimension's half-range h (merged where h repeats).
    ///
    /// The env acts on c + h·a for a normalised a in [−1, 1], and SB3's network outputs the mean
    /// o in the env's units, so a = (o − c)/h. The stored parameters stay the normalised ones,
    /// θ = θₒ/h, so that acting, evaluating and exporting do not change; what changes is the
    /// optimisation, which then runs on θₒ: the gradient dL/dθₒ = (dL/dθ)/h enters the clip's
    /// norm and Adam's moments, and θ moves by 1/h of Adam's step on θₒ. The initial θₒ is the
    /// head's orthogonal init with a zero bias, θ = θₒ/h with the bias at −c/h.
    mean_runs: Vec<(usize, usize, f32)>,
    /// Σg² of the actor, the critic and gSDE's log σ, and their sum: the joint clip's norm.
    clip_sumsq: B::Buffer,
}

/// gSDE's learned log σ matrix L `[latent, A]` with its gradient and optimiser, and the
/// exploration draw Z `[envs, latent, A]` (θ = e^L ⊙ Z per env), which the host draws from its
/// own stream and uploads at each resample.
pub(super) struct SdeState<B: Backend> {
    pub(super) latent: usize,
    pub(super) log_std: B::Buffer,
    pub(super) grad: B::Buffer,
    pub(super) opt: Adam<B>,
    pub(super) z: B::Buffer,
    pub(super) rng: Stream,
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
        let mut mean_runs: Vec<(usize, usize, f32)> = Vec::new();
        if cfg.mean_in_env_units {
            let space = cfg.action_box.as_ref().ok_or_else(|| {
                Error::Config("ppo.mean_units = \"env\" needs the env's action box".into())
            })?;
            if space.dim() != act_dim {
                return Err(Error::Config(format!(
                    "ppo.mean_units = \"env\": the action box has {} dimensions, the policy {act_dim}",
                    space.dim()
                )));
            }
            let mut push = |start: usize, len: usize, f: f32| match mean_runs.last_mut() {
                Some(r) if r.0 + r.1 == start && r.2 == f => r.1 += len,
                _ => mean_runs.push((start, len, f)),
            };
            let inp = last.inp;
            let (mut rows, mut biases) = (Vec::new(), Vec::new());
            for j in 0..act_dim {
                let (lo, hi) = (space.low[j], space.high[j]);
                let h = 0.5 * (hi - lo);
                if !(h > 0.0 && h.is_finite()) {
                    return Err(Error::Config(format!(
                        "ppo.mean_units = \"env\": action dimension {j} has bounds [{lo}, {hi}]"
                    )));
                }
                let row = last.w_off + j * inp;
                for w in &mut actor_params[row..row + inp] {
                    *w /= h;
                }
                actor_params[last.b_off + j] = -0.5 * (hi + lo) / h;
                rows.push((row, inp, 1.0 / h));
                biases.push((last.b_off + j, 1, 1.0 / h));
            }
            for (start, len, f) in rows.into_iter().chain(biases) {
                push(start, len, f);
            }
        }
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
        let sde = match cfg.sde_sample_freq {
            None => None,
            Some(_) => {
                let latent = *cfg.hidden.last().ok_or_else(|| {
                    Error::Config("ppo.use_sde needs a hidden layer for its features".into())
                })?;
                let n = latent * act_dim;
                // SB3 starts L at log_std_init, as the independent Gaussian's log σ.
                let log_std = be.upload(&vec![cfg.init_log_std; n])?;
                Some(SdeState {
                    latent,
                    log_std,
                    grad: be.zeros(n)?,
                    opt: Adam::new(be, opt, n)?,
                    z: be.zeros(num_envs * n)?,
                    rng: Stream::new(seed, stream::SDE),
                })
            }
        };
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
            sde,
            mean_runs,
            clip_sumsq: be.zeros(4)?,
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

    /// Deterministic actions tanh(μ(s)) (clip(μ(s), −1, 1) with `ppo.squash = "clip"`) for raw
    /// observations.
    pub fn act_deterministic(&mut self, be: &B, raw_obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let obs = self.norm.normalize(raw_obs);
        let out = self.heads(be, &obs, rows)?;
        let (a, squash) = (self.act_dim, self.cfg.squash);
        Ok((0..rows)
            .flat_map(|r| {
                out[r * 2 * a..r * 2 * a + a].iter().map(|&m| squash.apply(m)).collect::<Vec<_>>()
            })
            .collect())
    }

    /// The networks, both optimisers (with the adaptive lr), the normaliser, the noise counter,
    /// and with gSDE its log σ matrix, optimiser and stream.
    pub fn save(&self, be: &B, snap: &mut Snapshot) -> Result<()> {
        self.actor.save(be, snap, "actor")?;
        self.critic.save(be, snap, "critic")?;
        self.actor_opt.save(be, snap, "actor.opt")?;
        self.critic_opt.save(be, snap, "critic.opt")?;
        self.norm.save(snap, "obs_norm");
        snap.put_u64("noise_counter", self.noise_counter as u64);
        if let Some(sde) = &self.sde {
            let n = sde.latent * self.act_dim;
            snap.put_f32("sde.log_std", be.read(view(&sde.log_std, n))?);
            sde.opt.save(be, snap, "sde.opt")?;
            snap.put_stream("sde.rng", &sde.rng);
        }
        Ok(())
    }

    pub fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        self.actor.load(be, snap, "actor")?;
        self.critic.load(be, snap, "critic")?;
        self.actor_opt.load(be, snap, "actor.opt")?;
        self.critic_opt.load(be, snap, "critic.opt")?;
        self.norm.load(snap, "obs_norm")?;
        self.noise_counter = snap.u64("noise_counter")? as u32;
        if let Some(sde) = &mut self.sde {
            let n = sde.latent * self.act_dim;
            be.write(view(&sde.log_std, n), snap.f32("sde.log_std", n)?)?;
            sde.opt.load(be, snap, "sde.opt")?;
            sde.rng = snap.stream("sde.rng")?;
        }
        self.upload_state(be)
    }

    /// The deterministic policy for export: the μ head as an `nn.Sequential` state_dict, plus
    /// the log σ head and the normaliser. gSDE changes only the exploration, so its log σ
    /// matrix is not part of the deterministic policy.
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

/// PPO's iterations on any [`DeviceEnv`] (a host env through [`crate::env::HostEnv`]): with one resident on
/// the device (Pendulum on the GPU), the rollout, GAE and the update read nothing back until the
/// iteration's report. With `eval`, each log line also carries `eval_return`, the deterministic
/// policy's mean return on that spec's episodes, so that time-to-threshold can be read off
/// `metrics.jsonl`.
pub struct PpoLearner<'a, B: Backend> {
    ppo: &'a mut Ppo<B>,
    env: &'a mut dyn DeviceEnv<B>,
    eval: Option<&'a EvalSpec>,
    rng: Stream,
    step: u64,
    /// The last iteration's report metrics, episodes (Σ return, Σ length, count), and its
    /// rollout and whole wall seconds.
    report: Metrics,
    episodes: [f64; 3],
    times: (f64, f64),
}

impl<'a, B: Backend> PpoLearner<'a, B> {
    /// Resets `env` with `seed`, which also seeds the minibatch permutations.
    pub fn new(
        be: &B,
        ppo: &'a mut Ppo<B>,
        env: &'a mut dyn DeviceEnv<B>,
        seed: u64,
        eval: Option<&'a EvalSpec>,
    ) -> Result<Self> {
        let n = env.num_envs();
        if n != ppo.roll.n || env.observation_space().dim() != ppo.obs_dim {
            return Err(Error::Config(format!(
                "PPO was built for {} envs of {} observations, the env has {n} of {}",
                ppo.roll.n,
                ppo.obs_dim,
                env.observation_space().dim()
            )));
        }
        env.reset(be, seed)?;
        if ppo.cfg.stagger_episodes {
            let steps = crate::env::staggered_steps(n, env.max_episode_steps(), seed);
            env.set_episode_steps(be, &steps)?;
        }
        Ok(PpoLearner {
            ppo,
            env,
            eval,
            rng: Stream::new(seed, stream::MINIBATCH),
            step: 0,
            report: Vec::new(),
            episodes: [0.0; 3],
            times: (0.0, 0.0),
        })
    }

    fn per_iter(&self) -> u64 {
        (self.ppo.roll.n * self.ppo.cfg.rollout) as u64
    }
}

impl<B: Backend> Learner<B> for PpoLearner<'_, B> {
    fn step(&self) -> u64 {
        self.step
    }

    fn iterate(&mut self, be: &B) -> Result<()> {
        let t0 = Instant::now();
        self.ppo.collect(be, self.env)?;
        // On the GPU the rollout is only recorded by now; rollout_s then measures recording
        // and the rest lands in update_s.
        let t_roll = t0.elapsed().as_secs_f64();
        self.ppo.update(be, &mut self.rng)?;
        (self.report, self.episodes) = self.ppo.read_report(be)?;
        self.times = (t_roll, t0.elapsed().as_secs_f64());
        self.step += self.per_iter();
        Ok(())
    }

    fn log_due(&mut self, _last: bool) -> bool {
        true
    }

    fn diagnostics(&mut self, _be: &B) -> Result<Metrics> {
        Ok(std::mem::take(&mut self.report))
    }

    fn updates(&self) -> Option<u64> {
        None
    }

    fn line_metrics(&mut self, be: &B, last: bool, m: &mut Metrics) -> Result<()> {
        let (t_roll, dt) = self.times;
        m.push(("rollout_s", t_roll));
        m.push(("update_s", dt - t_roll));
        let ep = self.episodes;
        if ep[2] > 0.0 {
            m.push(("episode_return", ep[0] / ep[2]));
            m.push(("episode_length", ep[1] / ep[2]));
        }
        let (step, per_iter) = (self.step, self.per_iter());
        let due = |spec: &EvalSpec| {
            let every = spec.every.max(1);
            last || step / every > (step - per_iter) / every
        };
        if let Some(spec) = self.eval.filter(|s| due(s)) {
            let ppo = &mut *self.ppo;
            let r = crate::env::evaluate(
                &mut |obs: &[f32], rows: usize| ppo.act_deterministic(be, obs, rows),
                &spec.env,
                spec.episodes,
                spec.seed,
                &spec.randomization,
            )?;
            m.push(("eval_return", r.mean));
        }
        Ok(())
    }

    /// Episode statistics were just logged, so only counters remain.
    fn save(&self, be: &B, snap: &mut Snapshot, _replay: bool) -> Result<()> {
        self.ppo.save(be, snap)?;
        self.env.save_state(be, snap, "env")?;
        snap.put_u64("loop.step", self.step);
        snap.put_stream("loop.minibatch_rng", &self.rng);
        Ok(())
    }

    fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        self.ppo.load(be, snap)?;
        self.env.load_state(be, snap, "env")?;
        self.step = snap.u64("loop.step")?;
        self.rng = snap.stream("loop.minibatch_rng")?;
        Ok(())
    }
}
