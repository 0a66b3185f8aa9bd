//! Soft Actor-Critic with automatic entropy tuning.
//!
//! Haarnoja et al. 2018, "Soft Actor-Critic: Off-Policy Maximum Entropy Deep RL with a Stochastic
//! Actor" (ICML) and "Soft Actor-Critic Algorithms and Applications" (arXiv:1812.05905), which
//! drops the value network and learns α. Equation numbers refer to the second paper. Actions
//! live in [−1, 1] (the tanh range) and are scaled to the env's bounds outside the algorithm,
//! as Stable-Baselines3 does, so log π excludes the constant log-scale term.
//!
//! With more than two critics it is REDQ (Chen et al. 2021, "Randomized Ensembled Double
//! Q-Learning: Learning Fast Without a Model", Algorithm 2): an ensemble of N critics, each
//! regressed on one target, y = r + γ(1 − d)(min over a random pair of the N target critics −
//! α log π), with the pair drawn anew at every update, and the actor following the mean of all
//! N, so that many updates per env step do not overestimate Q.
//!
//! With `use_sde` the policy explores by gSDE (Raffin et al. 2022, as SB3's SAC): the noise
//! is linear in the actor's last hidden features, and log π is that of the Gaussian it makes
//! (see [`sde`]).

mod sde;

use self::sde::SacSde;
use super::nets::{ActionInput, Critic};
use super::replay::Batch;
use super::{action_rows, load_buf, save_buf, Agent, Diagnostics};
use crate::backend::{
    join, view, Activation, Backend, Bellman, BellmanNext, Columns, Squash, TanhGaussian, View,
};
use crate::checkpoint::Snapshot;
use crate::config::{at_least, f32_in, positive_f32, Config};
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};
use crate::rng::{self, stream};

/// SAC's settings. Those read from the `[sac]` section have their defaults and the defaults'
/// sources in `config::Sac`.
#[derive(Clone, Debug, PartialEq)]
pub struct SacConfig {
    /// The learning rate of the critics and α, and of the actor unless `actor_lr` is set.
    pub lr: f32,
    /// The actor's own learning rate, when it differs (a fine-tune that moves its pretrained
    /// policy slower than its critics learn).
    pub actor_lr: Option<f32>,
    /// Actor updates over which the actor's learning rate rises linearly from 0 to its own, so
    /// that a pretrained policy's first steps wait for the critics to see where they lead; 0
    /// starts at the full rate.
    pub actor_lr_warmup: u64,
    /// The Polyak rate τ̄ of an average of the actor's parameters, ψ̄ ← τ̄ψ + (1 − τ̄)ψ̄ after
    /// every actor update (iterate averaging, Polyak & Juditsky 1992), which is then the
    /// deterministic policy: the one evaluated and exported. The actor itself still explores and
    /// learns. A fine-tune's deployed policy so follows the actor's trend and not each of its
    /// excursions. 0 deploys the actor.
    pub actor_average: f32,
    /// The discount γ.
    pub gamma: f32,
    /// The Polyak rate τ of the target critics.
    pub tau: f32,
    pub batch_size: usize,
    /// The critics' hidden widths; the actor's too unless `actor_hidden` is set.
    pub hidden: Vec<usize>,
    /// The actor's widths when they differ from the critics' (a fine-tuned pretrained policy).
    pub actor_hidden: Option<Vec<usize>>,
    /// Learn α (eq. 18) toward the target entropy below; else keep `init_alpha` fixed.
    pub autotune: bool,
    /// The target entropy per action dimension: the target is this times dim(A). −1 is the
    /// paper's −dim(A) (Section 5, SB3's "auto").
    pub target_entropy_per_dim: f32,
    /// The starting α.
    pub init_alpha: f32,
    /// log σ is clamped to [−20, 2] as in the authors' code and SB3.
    pub log_std_bounds: (f32, f32),
    /// The actor's hidden activation: ReLU (paper); a fine-tune keeps its pretrained policy's.
    pub actor_activation: Activation,
    /// Critic-only updates before the actor and α start learning, so that a cold critic does not
    /// wreck a pretrained policy (0 from scratch).
    pub actor_warmup: u64,
    /// The weight β₀ of the behaviour-cloning anchor β·mean‖μ(s) − μ₀(s)‖² toward the policy
    /// given to [`Sac::set_anchor`] (TD3+BC's term, Fujimoto & Gu 2021), which falls linearly
    /// to 0 over `bc_decay` actor updates. 0 (from scratch) adds nothing.
    pub bc_weight: f32,
    pub bc_decay: u64,
    /// The weight w of a conservative term in every critic's loss once the actor learns,
    /// w·(E[Q(s, ã)] − E[Q(s, a)]) with ã ~ π(·|s) and a the batch's action: it lowers Q where
    /// the actor's actions leave the data and raises it at the data's own, so that the actor
    /// follows the critics only as far as the data reach (CQL's regulariser with the policy as
    /// its action distribution, Kumar et al. 2020, eq. 3). 0 (from scratch) adds nothing.
    pub cql_weight: f32,
    /// Actor updates over which the conservative weight falls linearly from `cql_weight` to 0;
    /// 0 holds it.
    pub cql_decay: u64,
    /// Calibrate the conservative term (Cal-QL, Nakamoto et al. 2023, eq. 5): its push-down
    /// becomes w·E[max(Q(s, ã), G(s))], with G the batch's returns to go ([`Batch::ret`]), so
    /// that Q under the policy falls no lower than the value the data's own episodes reached.
    pub cql_calibrated: bool,
    /// The weight `cql_decay` falls to (0: the term ends).
    pub cql_weight_end: f32,
    /// Actor updates before the calibration applies; the term is plain CQL's until then.
    pub cql_calibrate_after: u64,
    /// LayerNorm after every hidden layer of the critics (Linear → LayerNorm → ReLU), which
    /// RLPD (Ball et al. 2023) found keeps Q from extrapolating far beyond the data.
    pub critic_layer_norm: bool,
    /// Critics in the ensemble: 2 is SAC's clipped double Q; more is REDQ.
    pub critics: usize,
    /// gSDE exploration (see [`sde`]): `Some(every)` redraws every env's exploration matrix
    /// each `every` vector steps, or with `every = 0` one env's at each of its episode starts;
    /// `None` explores with independent Gaussian noise.
    pub sde_sample_freq: Option<usize>,
}

impl SacConfig {
    /// The `[sac]` section, range-checked.
    pub fn from_config(c: &Config) -> Result<Self> {
        let s = &c.sac;
        Ok(SacConfig {
            lr: positive_f32("sac.lr", s.lr)?,
            actor_lr: None,
            actor_lr_warmup: 0,
            actor_average: 0.0,
            gamma: f32_in("sac.gamma", s.gamma, 0.0, 1.0)?,
            tau: f32_in("sac.tau", s.tau, 0.0, 1.0)?,
            batch_size: at_least("sac.batch_size", s.batch_size, 1)?,
            hidden: s.hidden.clone(),
            actor_hidden: None,
            autotune: s.autotune,
            target_entropy_per_dim: target_entropy_per_dim(
                "sac.target_entropy_per_dim",
                s.target_entropy_per_dim,
            )?,
            init_alpha: positive_f32("sac.init_alpha", s.init_alpha)?,
            log_std_bounds: (-20.0, 2.0),
            actor_activation: Activation::Relu,
            actor_warmup: 0,
            bc_weight: 0.0,
            bc_decay: 0,
            cql_weight: 0.0,
            cql_decay: 0,
            cql_calibrated: false,
            cql_weight_end: 0.0,
            cql_calibrate_after: 0,
            critic_layer_norm: s.layer_norm,
            critics: critic_count("sac.critics", s.critics)?,
            sde_sample_freq: sde_sample_freq(s.use_sde, s.sde_sample_freq, &s.hidden)?,
        })
    }
}

/// The conservative term's weight at the actor's `k`-th update (from 0): `w`, falling linearly
/// to `end` over `decay` actor updates and held there, or held at `w` with `decay = 0`.
pub fn conservative_weight(w: f32, end: f32, decay: u64, k: u64) -> f32 {
    match decay {
        0 => w,
        d if k >= d => end,
        d => end + (w - end) * (1.0 - k as f32 / d as f32),
    }
}

/// The ensemble's size, 2 (SAC) to 64.
pub fn critic_count(key: &str, n: usize) -> Result<usize> {
    if !(2..=64).contains(&n) {
        return Err(Error::Config(format!("{key} must be from 2 to 64 critics, got {n}")));
    }
    Ok(n)
}

/// A target entropy per action dimension, finite and below ln 2, the entropy of the uniform
/// action on [−1, 1] and the most a squashed action can have: a target above it would drive α
/// up without end.
pub fn target_entropy_per_dim(key: &str, x: f64) -> Result<f32> {
    let v = x as f32;
    if v.is_finite() && v < std::f32::consts::LN_2 {
        Ok(v)
    } else {
        Err(Error::Config(format!(
            "{key} must be finite and below ln 2 = 0.693 (a uniform action's entropy), got {x}"
        )))
    }
}

/// gSDE's setting: its features are the last hidden layer's, so it needs one.
fn sde_sample_freq(use_sde: bool, every: usize, hidden: &[usize]) -> Result<Option<usize>> {
    if use_sde && hidden.is_empty() {
        return Err(Error::Config("sac.use_sde needs a hidden layer for its features".into()));
    }
    Ok(use_sde.then_some(every))
}

/// The pair of target critics whose minimum is the target at `update`, of `n`: both when
/// `n` is 2, else two distinct ones drawn from a counter-based stream, so that a resumed run
/// draws the same pairs.
pub fn target_pair(seed: u64, update: u64, n: usize) -> (usize, usize) {
    if n == 2 {
        return (0, 1);
    }
    let h = rng::hash(seed, stream::ENSEMBLE, update as u32);
    let below = |x: u32, m: usize| ((x as u64 * m as u64) >> 32) as usize;
    let i = below(h[0], n);
    let j = below(h[1], n - 1);
    (i, if j >= i { j + 1 } else { j })
}

/// Runs `f` on every critic, two at a time on the CPU's two cores.
fn each_critic<B: Backend>(
    be: &B,
    critics: &mut [Critic<B>],
    f: impl Fn(&mut Critic<B>, usize) -> Result<()> + Sync,
) -> Result<()> {
    for (p, pair) in critics.chunks_mut(2).enumerate() {
        match pair {
            [a, b] => {
                let (r1, r2) = join(be, || f(a, 2 * p), || f(b, 2 * p + 1));
                r1.and(r2)?;
            }
            [a] => f(a, 2 * p)?,
            _ => unreachable!("chunks of two"),
        }
    }
    Ok(())
}

pub struct Sac<B: Backend> {
    pub cfg: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    /// π(a|s): outputs [μ, log σ] per action dimension.
    pub actor: Mlp<B>,
    pub actor_opt: Adam<B>,
    actor_cache: Cache<B>,
    /// The actor's pass over s′ for the target, kept apart so that it runs beside the pass
    /// over s on the other core.
    actor_next_cache: Cache<B>,
    /// Q_1 … Q_N, each with its target network.
    pub critics: Vec<Critic<B>>,
    pub log_alpha: B::Buffer,
    pub alpha_grad: B::Buffer,
    alpha_opt: Adam<B>,
    target_entropy: f32,
    // Per-batch scratch.
    a_next: B::Buffer,
    logp_next: B::Buffer,
    xi_next: B::Buffer,
    /// Q⁻(s′, a′) of the target pair.
    q_next: [B::Buffer; 2],
    pub y: B::Buffer,
    a_pi: B::Buffer,
    logp_pi: B::Buffer,
    xi_pi: B::Buffer,
    d_a: B::Buffer,
    d_logp: B::Buffer,
    losses: B::Buffer,
    q_pi: B::Buffer,
    grad_stats: B::Buffer,
    noise_counter: u32,
    updates: u64,
    /// The frozen policy the behaviour-cloning term pulls toward.
    anchor: Option<Anchor<B>>,
    /// gSDE's log σ matrix and draws, with `cfg.sde_sample_freq`.
    sde: Option<SacSde<B>>,
    /// The averaged actor ψ̄ that is deployed, with `cfg.actor_average`.
    average: Option<Mlp<B>>,
}

/// A frozen copy of the starting actor and the scratch of the behaviour-cloning term.
struct Anchor<B: Backend> {
    net: Mlp<B>,
    cache: Cache<B>,
    /// μ(s) and μ₀(s), `[batch, A]`, and the term's gradient with respect to μ.
    mu: B::Buffer,
    mu0: B::Buffer,
    grad: B::Buffer,
    loss: B::Buffer,
}

impl<B: Backend> Sac<B> {
    pub fn new(
        be: &B,
        cfg: SacConfig,
        obs_dim: usize,
        act_dim: usize,
        act_rows: usize,
        seed: u64,
    ) -> Result<Self> {
        let b = cfg.batch_size;
        let opt = AdamConfig::new(cfg.lr);
        let actor_opt = AdamConfig::new(cfg.actor_lr.unwrap_or(cfg.lr));
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(cfg.actor_hidden.as_ref().unwrap_or(&cfg.hidden));
        sizes.push(2 * act_dim);
        let actor = Mlp::new(
            be,
            MlpSpec::new(&sizes, cfg.actor_activation, Activation::Identity),
            Init::TorchDefault,
            seed,
            stream::INIT,
        )?;
        let n = critic_count("sac.critics", cfg.critics)?;
        let sde = match cfg.sde_sample_freq {
            None => None,
            Some(every) => {
                let hidden = cfg.actor_hidden.as_ref().unwrap_or(&cfg.hidden);
                let rows = b.max(act_rows);
                Some(SacSde::new(be, hidden, act_dim, every, actor_opt, rows, b, seed)?)
            }
        };
        let critics = (0..n)
            .map(|k| {
                Critic::new(
                    be,
                    obs_dim,
                    act_dim,
                    &cfg.hidden,
                    ActionInput::Input,
                    cfg.critic_layer_norm,
                    opt,
                    b,
                    seed,
                    stream::INIT + 0x100 * (k as u32 + 1),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let average = match cfg.actor_average {
            t if t > 0.0 && t <= 1.0 => {
                Some(Mlp::from_params(be, actor.spec.clone(), &be.read(actor.params_view())?)?)
            }
            0.0 => None,
            t => {
                return Err(Error::Config(format!("sac.actor_average must be in [0, 1], got {t}")))
            }
        };
        Ok(Sac {
            average,
            actor_opt: Adam::new(be, actor_opt, actor.num_params())?,
            actor_cache: actor.cache(be, b.max(act_rows))?,
            actor_next_cache: actor.cache(be, b)?,
            actor,
            critics,
            log_alpha: be.upload(&[cfg.init_alpha.ln()])?,
            alpha_grad: be.zeros(1)?,
            alpha_opt: Adam::new(be, opt, 1)?,
            target_entropy: cfg.target_entropy_per_dim * act_dim as f32,
            a_next: be.zeros(b * act_dim)?,
            logp_next: be.zeros(b)?,
            xi_next: be.zeros(b * act_dim)?,
            q_next: [be.zeros(b)?, be.zeros(b)?],
            y: be.zeros(b)?,
            a_pi: be.zeros(b.max(act_rows) * act_dim)?,
            logp_pi: be.zeros(b.max(act_rows))?,
            xi_pi: be.zeros(b.max(act_rows) * act_dim)?,
            d_a: be.zeros(b * act_dim)?,
            d_logp: be.zeros(b)?,
            losses: be.zeros(n)?,
            q_pi: be.zeros(n * b)?,
            grad_stats: be.zeros(3)?,
            noise_counter: 0,
            updates: 0,
            anchor: None,
            sde,
            cfg,
            obs_dim,
            act_dim,
            seed,
        })
    }

    /// Freezes the actor's current parameters as the behaviour-cloning anchor μ₀.
    pub fn set_anchor(&mut self, be: &B) -> Result<()> {
        let (b, a) = (self.cfg.batch_size, self.act_dim);
        let params = be.read(self.actor.params_view())?;
        let net = Mlp::from_params(be, self.actor.spec.clone(), &params)?;
        self.anchor = Some(Anchor {
            cache: net.cache(be, b)?,
            net,
            mu: be.zeros(b * a)?,
            mu0: be.zeros(b * a)?,
            grad: be.zeros(b * a)?,
            loss: be.zeros(1)?,
        });
        Ok(())
    }

    /// Sets the actor's parameters (a pretrained policy's), and the average's with them, so
    /// that the deployed policy starts where the actor does.
    pub fn set_actor_params(&mut self, be: &B, params: &[f32]) -> Result<()> {
        be.write(self.actor.params_view(), params)?;
        if let Some(avg) = &self.average {
            be.write(avg.params_view(), params)?;
        }
        Ok(())
    }

    /// The deployed policy's network: the average where there is one, else the actor.
    pub fn deployed(&self) -> &Mlp<B> {
        self.average.as_ref().unwrap_or(&self.actor)
    }

    /// β of the behaviour-cloning term at the actor's `k`-th update (from 0).
    /// The actor's learning rate at its update `k` (from 0): [`SacConfig::actor_lr_warmup`].
    pub fn actor_rate(&self, k: u64) -> f32 {
        let lr = self.cfg.actor_lr.unwrap_or(self.cfg.lr);
        match self.cfg.actor_lr_warmup {
            0 => lr,
            n => lr * ((k + 1) as f32 / n as f32).min(1.0),
        }
    }

    fn bc_weight(&self, k: u64) -> f32 {
        let (w, decay) = (self.cfg.bc_weight, self.cfg.bc_decay);
        if self.anchor.is_none() || w <= 0.0 || k >= decay {
            return 0.0;
        }
        w * (1.0 - k as f32 / decay as f32)
    }

    /// Adds ∂/∂μ of β·mean‖μ(s) − μ₀(s)‖² to the actor's output gradient.
    fn anchor_grad(&mut self, be: &B, obs: View<B::Buffer>, b: usize, beta: f32) -> Result<()> {
        let a = self.act_dim;
        let Some(an) = self.anchor.as_mut() else { return Ok(()) };
        an.net.forward(be, obs, b, &mut an.cache)?;
        let mean_cols = |accumulate: bool, to_output: bool| Columns {
            rows: b,
            width: a,
            src_cols: if to_output { a } else { 2 * a },
            src_col: 0,
            dst_cols: if to_output { 2 * a } else { a },
            dst_col: 0,
            accumulate,
        };
        be.copy_cols(mean_cols(false, false), self.actor_cache.output(), view(&an.mu, b * a))?;
        be.copy_cols(mean_cols(false, false), an.cache.output(), view(&an.mu0, b * a))?;
        be.mse(
            view(&an.mu, b * a),
            view(&an.mu0, b * a),
            beta,
            view(&an.grad, b * a),
            view(&an.loss, 1),
        )?;
        be.copy_cols(mean_cols(true, true), view(&an.grad, b * a), self.actor_cache.output_grad())
    }

    /// Targets: θ⁻ ← τθ + (1 − τ)θ⁻, for every critic.
    fn soft_update_critics(&self, be: &B) -> Result<()> {
        self.critics.iter().try_for_each(|q| q.soft_update(be, self.cfg.tau))
    }

    fn gaussian(&mut self, rows: usize, noise_stream: u32) -> TanhGaussian {
        let counter = self.noise_counter;
        self.noise_counter = self.noise_counter.wrapping_add((rows * self.act_dim) as u32);
        TanhGaussian {
            squash: Squash::Tanh,
            batch: rows,
            dim: self.act_dim,
            log_std_min: self.cfg.log_std_bounds.0,
            log_std_max: self.cfg.log_std_bounds.1,
            seed: self.seed,
            stream: noise_stream,
            counter,
        }
    }
}

impl<B: Backend> Agent<B> for Sac<B> {
    fn act(
        &mut self,
        be: &B,
        obs: View<B::Buffer>,
        rows: usize,
        explore: bool,
    ) -> Result<Vec<f32>> {
        if explore {
            let a = self.act_on_device(be, obs, rows)?;
            return be.read(a);
        }
        // The deterministic policy is the squashed mean, tanh(μ(s)), of the deployed network.
        let net = self.average.as_ref().unwrap_or(&self.actor);
        net.forward(be, obs, rows, &mut self.actor_cache)?;
        let out = be.read(self.actor_cache.output())?;
        Ok(action_rows(&out, rows, 2 * self.act_dim, self.act_dim).map(f32::tanh).collect())
    }

    fn act_on_device(
        &mut self,
        be: &B,
        obs: View<B::Buffer>,
        rows: usize,
    ) -> Result<View<'_, B::Buffer>> {
        self.actor.forward(be, obs, rows, &mut self.actor_cache)?;
        let a = self.act_dim;
        if let Some(sde) = &mut self.sde {
            let (act, xi) =
                (View::new(&self.a_pi, 0, rows * a), View::new(&self.xi_pi, 0, rows * a));
            sde.explore(be, &self.actor_cache, rows, act, xi)?;
            return Ok(View::new(&self.a_pi, 0, rows * a));
        }
        let d = self.gaussian(rows, stream::EXPLORE);
        be.tanh_gaussian_sample(
            d,
            self.actor_cache.output(),
            View::new(&self.a_pi, 0, rows * a),
            View::new(&self.logp_pi, 0, rows),
            View::new(&self.xi_pi, 0, rows * a),
        )?;
        Ok(View::new(&self.a_pi, 0, rows * a))
    }

    fn update(&mut self, be: &B, batch: &Batch<B>) -> Result<()> {
        let (b, a) = (batch.size, self.act_dim);
        let obs = view(&batch.obs, b * self.obs_dim);
        let next_obs = view(&batch.next_obs, b * self.obs_dim);

        // The actor's two passes read the same parameters, which only its own step below
        // changes, so they run at once: over s′ for the target, and over s for the policy loss
        // (skipped while the critics warm up). The noise counters are drawn in the order the
        // passes had when they ran one after the other.
        let d_next = self.gaussian(b, stream::POLICY_NOISE);
        // The actor and α wait until this update's count passes the critics' warm-up.
        let actor_steps = self.updates + 1 > self.cfg.actor_warmup;
        let d_pi = actor_steps.then(|| self.gaussian(b, stream::POLICY_NOISE));
        // gSDE draws one exploration matrix per gradient step, for both passes.
        if let Some(sde) = &mut self.sde {
            sde.resample(be, b)?;
        }
        let (actor, next_cache, cache) =
            (&self.actor, &mut self.actor_next_cache, &mut self.actor_cache);
        let sde = self.sde.as_ref();
        let (a_next, logp_next, xi_next) = (&self.a_next, &self.logp_next, &self.xi_next);
        let (a_pi, logp_pi, xi_pi) = (&self.a_pi, &self.logp_pi, &self.xi_pi);
        let (r1, r2) = join(
            be,
            || -> Result<()> {
                // Soft Bellman target (eq. 3 with clipped double Q):
                // y = r + γ(1 − d)(min_i Q⁻_i(s', a') − α log π(a'|s')), a' ~ π(·|s').
                actor.forward(be, next_obs, b, next_cache)?;
                let (act, logp, xi) =
                    (view(a_next, b * a), view(logp_next, b), view(xi_next, b * a));
                match sde {
                    Some(sde) => sde.sample(be, next_cache, b, act, logp, xi),
                    None => be.tanh_gaussian_sample(d_next, next_cache.output(), act, logp, xi),
                }
            },
            || -> Result<()> {
                let Some(d) = d_pi else { return Ok(()) };
                actor.forward(be, obs, b, cache)?;
                let (act, logp, xi) = (view(a_pi, b * a), view(logp_pi, b), view(xi_pi, b * a));
                match sde {
                    Some(sde) => sde.sample(be, cache, b, act, logp, xi),
                    None => be.tanh_gaussian_sample(d, cache.output(), act, logp, xi),
                }
            },
        );
        r1.and(r2)?;
        let a_next = view(&self.a_next, b * a);
        let target_q = |q: &mut Critic<B>, out: &B::Buffer| -> Result<()> {
            q.set_input(be, next_obs, a_next, b)?;
            q.forward_target(be, b, view(out, b))
        };
        let (i, j) = target_pair(self.seed, self.updates, self.critics.len());
        let (qi, qj) = pair_mut(&mut self.critics, i, j);
        let [next_i, next_j] = &self.q_next;
        let (r1, r2) = join(be, || target_q(qi, next_i), || target_q(qj, next_j));
        r1.and(r2)?;
        let bellman = Bellman { gamma: self.cfg.gamma, twin: true, entropy: true };
        be.bellman_target(
            bellman,
            view(&batch.reward, b),
            view(&batch.terminated, b),
            BellmanNext {
                q1: view(&self.q_next[0], b),
                q2: Some(view(&self.q_next[1], b)),
                log_prob: Some(view(&self.logp_next, b)),
                log_alpha: Some(view(&self.log_alpha, 1)),
            },
            view(&self.y, b),
        )?;

        // Critic regression J_Q(θ_i) = E[½(Q_i(s, a) − y)²] (eq. 5); MSE's factor 2 matches
        // CleanRL and SB3, which sum the two critics' mean squared errors.
        let (y, losses, act) = (view(&self.y, b), &self.losses, view(&batch.act, b * a));
        // The conservative term w·(mean Q(s, ã) − mean Q(s, a)), once ã is drawn: its gradient
        // is w/B on each row of the pass over ã, and −w/B added to the regression's. Calibrated,
        // the first mean is of max(Q(s, ã), G), whose gradient is w/B only where Q(s, ã) > G.
        let k = self.updates.saturating_sub(self.cfg.actor_warmup);
        let w = conservative_weight(
            self.cfg.cql_weight,
            self.cfg.cql_weight_end,
            self.cfg.cql_decay,
            k,
        );
        let cql = (w > 0.0 && actor_steps).then(|| w / b as f32);
        let a_pi = view(&self.a_pi, b * a);
        let calibrated = self.cfg.cql_calibrated && k >= self.cfg.cql_calibrate_after;
        let regress = |q: &mut Critic<B>, i: usize| -> Result<()> {
            if let Some(w) = cql {
                q.set_input(be, obs, a_pi, b)?;
                q.forward(be, b)?;
                if calibrated {
                    be.floor_grad(w, q.cache.output(), view(&batch.ret, b), q.cache.output_grad())?;
                } else {
                    be.fill(q.cache.output_grad(), w)?;
                }
                q.backward(be, b, false)?;
            }
            q.set_input(be, obs, act, b)?;
            q.forward(be, b)?;
            be.mse(q.cache.output(), y, 1.0, q.cache.output_grad(), View::new(losses, i, 1))?;
            if let Some(w) = cql {
                be.affine(1.0, -w, q.cache.output_grad(), q.cache.output_grad())?;
            }
            q.backward_adding(be, b, false, cql.is_some())?;
            q.step(be)
        };
        each_critic(be, &mut self.critics, regress)?;
        be.scalar_stats(
            View::new(&self.critics[0].opt.grad_sumsq, 0, 1),
            view(&self.grad_stats, 3),
        )?;
        self.updates += 1;
        if !actor_steps {
            return self.soft_update_critics(be);
        }

        // Policy: J_π(φ) = E[α log π(ã|s) − Q̂(s, ã)], ã = tanh(μ + σξ) (eq. 7, 11), with ã
        // drawn beside the target's a′ above, and Q̂ the smaller of the twin critics (SAC) or
        // the mean of the ensemble (REDQ).
        let d = d_pi.expect("drawn when the actor steps");
        let n = self.critics.len();
        let (a_pi, q_pi) = (view(&self.a_pi, b * a), &self.q_pi);
        let evaluate = |q: &mut Critic<B>, k: usize| -> Result<()> {
            q.set_input(be, obs, a_pi, b)?;
            q.forward(be, b)?;
            be.copy(q.cache.output(), View::new(q_pi, k * b, b))
        };
        each_critic(be, &mut self.critics, evaluate)?;
        if n == 2 {
            // ∂J/∂Q_i = −1/B where Q_i is the smaller one.
            let (q1, q2) = (&self.critics[0], &self.critics[1]);
            be.min_q_grad(
                -1.0 / b as f32,
                q1.cache.output(),
                Some(q2.cache.output()),
                q1.cache.output_grad(),
                Some(q2.cache.output_grad()),
            )?;
        } else {
            // ∂J/∂Q_i = −1/(NB) for every critic.
            for q in &self.critics {
                be.min_q_grad(
                    -1.0 / (n * b) as f32,
                    q.cache.output(),
                    None,
                    q.cache.output_grad(),
                    None,
                )?;
            }
        }
        each_critic(be, &mut self.critics, |q, _| q.backward_input(be, b))?;
        for (k, q) in self.critics.iter().enumerate() {
            q.action_grad(be, b, view(&self.d_a, b * a), k > 0)?;
        }
        // ∂J/∂log π = α/B.
        be.fill_exp(1.0 / b as f32, view(&self.log_alpha, 1), view(&self.d_logp, b))?;
        let (xi, d_a, d_logp) =
            (view(&self.xi_pi, b * a), view(&self.d_a, b * a), view(&self.d_logp, b));
        match &mut self.sde {
            // dJ/dμ, and L's step through θ and σ(s).
            Some(sde) => sde.backward(be, &self.actor_cache, b, xi, d_a, d_logp)?,
            None => be.tanh_gaussian_backward(
                d,
                self.actor_cache.output(),
                xi,
                view(&self.a_pi, b * a),
                d_a,
                d_logp,
                self.actor_cache.output_grad(),
            )?,
        }
        let beta = self.bc_weight(self.updates - 1 - self.cfg.actor_warmup);
        if beta > 0.0 {
            self.anchor_grad(be, obs, b, beta)?;
        }
        self.actor.backward(be, obs, &mut self.actor_cache, None, false)?;
        let k = self.updates - 1 - self.cfg.actor_warmup;
        self.actor_opt.cfg.lr = self.actor_rate(k);
        self.actor_opt.step(be, self.actor.params_view(), self.actor.grads_view())?;
        if let Some(avg) = &self.average {
            be.polyak(self.cfg.actor_average, self.actor.params_view(), avg.params_view())?;
        }

        // Temperature (eq. 18), on log α as SB3 does: J(α) = −log α · E[log π + H̄],
        // so ∂J/∂log α = −(mean log π + H̄).
        if self.cfg.autotune {
            be.column_sums(
                view(&self.logp_pi, b),
                b,
                1,
                1.0 / b as f32,
                view(&self.alpha_grad, 1),
            )?;
            be.affine(
                -1.0,
                -self.target_entropy,
                view(&self.alpha_grad, 1),
                view(&self.alpha_grad, 1),
            )?;
            self.alpha_opt.step(be, view(&self.log_alpha, 1), view(&self.alpha_grad, 1))?;
        }

        self.soft_update_critics(be)
    }

    fn diagnostics(&mut self, be: &B) -> Result<Diagnostics> {
        let (b, n) = (self.cfg.batch_size, self.critics.len());
        let losses = be.read(View::new(&self.losses, 0, n))?;
        let q = be.read(View::new(&self.q_pi, 0, n * b))?;
        let logp = be.read(View::new(&self.logp_pi, 0, b))?;
        let alpha = be.read(View::new(&self.log_alpha, 0, 1))?[0].exp() as f64;
        let stats = be.read(View::new(&self.grad_stats, 0, 3))?;
        be.fill(View::new(&self.grad_stats, 0, 3), 0.0)?;
        let (q1, q2) = (&q[..b], &q[b..2 * b]);
        let rows = b as f64;
        let mean_logp = logp.iter().map(|&v| v as f64).sum::<f64>() / rows;
        let mean_q = q.iter().map(|&v| v as f64).sum::<f64>() / (n * b) as f64;
        // The Q̂ the actor follows: the twin minimum, or the ensemble's mean.
        let q_hat = if n == 2 {
            q1.iter().zip(q2).map(|(x, y)| x.min(*y) as f64).sum::<f64>() / rows
        } else {
            mean_q
        };
        let mut d = Diagnostics::new();
        d.push("critic_loss", losses.iter().map(|&l| l as f64).sum::<f64>() / n as f64);
        d.push("actor_loss", alpha * mean_logp - q_hat);
        d.push("mean_q", mean_q);
        d.push(
            "twin_gap",
            q1.iter().zip(q2).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / rows,
        );
        d.push("entropy", -mean_logp);
        d.push("alpha", alpha);
        d.grad_norm(&stats);
        if let Some(an) = &self.anchor {
            let k = self.updates.saturating_sub(self.cfg.actor_warmup + 1);
            if self.bc_weight(k) > 0.0 {
                d.push("bc_mse", be.read(View::new(&an.loss, 0, 1))?[0] as f64);
            }
        }
        Ok(d)
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn export(&self, be: &B) -> Result<crate::nn::StateDict> {
        // The whole actor: its last layer gives [μ, log σ] per action dimension, and the
        // deterministic action is scale·tanh(μ) + bias (the file's metadata says so). gSDE
        // changes only the exploration, so its L is not part of the deterministic policy. With
        // an average, the average is the policy deployed.
        self.deployed().state_dict(be)
    }

    fn hidden_activation(&self) -> Activation {
        self.cfg.actor_activation
    }

    fn explores_on_device(&self) -> bool {
        // gSDE that redraws at episode starts learns of them from the host loop alone.
        !self.sde.as_ref().is_some_and(|s| s.needs_episode_ends())
    }

    fn episode_ended(&mut self, env: usize) {
        if let Some(sde) = &mut self.sde {
            sde.episode_ended(env);
        }
    }

    fn save(&self, be: &B, snap: &mut Snapshot) -> Result<()> {
        let b = self.cfg.batch_size;
        self.actor.save(be, snap, "actor")?;
        self.actor_opt.save(be, snap, "actor.opt")?;
        let n = self.critics.len();
        for (k, q) in self.critics.iter().enumerate() {
            q.save(be, snap, &format!("q{}", k + 1))?;
        }
        save_buf(be, snap, "log_alpha", &self.log_alpha, 1)?;
        self.alpha_opt.save(be, snap, "log_alpha.opt")?;
        save_buf(be, snap, "diag.losses", &self.losses, n)?;
        save_buf(be, snap, "diag.q_pi", &self.q_pi, n * b)?;
        save_buf(be, snap, "diag.logp_pi", &self.logp_pi, b)?;
        save_buf(be, snap, "diag.grad_stats", &self.grad_stats, 3)?;
        snap.put_u64("noise_counter", self.noise_counter as u64);
        snap.put_u64("updates", self.updates);
        if let Some(sde) = &self.sde {
            sde.save(be, snap)?;
        }
        if let Some(avg) = &self.average {
            avg.save(be, snap, "actor.average")?;
        }
        Ok(())
    }

    fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        let b = self.cfg.batch_size;
        self.actor.load(be, snap, "actor")?;
        self.actor_opt.load(be, snap, "actor.opt")?;
        let n = self.critics.len();
        for (k, q) in self.critics.iter_mut().enumerate() {
            q.load(be, snap, &format!("q{}", k + 1))?;
        }
        load_buf(be, snap, "log_alpha", &self.log_alpha, 1)?;
        self.alpha_opt.load(be, snap, "log_alpha.opt")?;
        load_buf(be, snap, "diag.losses", &self.losses, n)?;
        load_buf(be, snap, "diag.q_pi", &self.q_pi, n * b)?;
        load_buf(be, snap, "diag.logp_pi", &self.logp_pi, b)?;
        load_buf(be, snap, "diag.grad_stats", &self.grad_stats, 3)?;
        self.noise_counter = snap.u64("noise_counter")? as u32;
        self.updates = snap.u64("updates")?;
        if let Some(sde) = &mut self.sde {
            sde.load(be, snap)?;
        }
        if let Some(avg) = &mut self.average {
            avg.load(be, snap, "actor.average")?;
        }
        Ok(())
    }
}

/// Two distinct elements of `v`, mutably.
fn pair_mut<T>(v: &mut [T], i: usize, j: usize) -> (&mut T, &mut T) {
    assert_ne!(i, j, "a target pair is two distinct critics");
    if i < j {
        let (lo, hi) = v.split_at_mut(j);
        (&mut lo[i], &mut hi[0])
    } else {
        let (lo, hi) = v.split_at_mut(i);
        (&mut hi[0], &mut lo[j])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_pairs_are_distinct_and_cover_the_ensemble() {
        assert_eq!(target_pair(7, 0, 2), (0, 1));
        let n = 5;
        let mut seen = vec![0u32; n * n];
        for u in 0..5000 {
            let (i, j) = target_pair(7, u, n);
            assert!(i < n && j < n && i != j, "update {u}: ({i}, {j})");
            seen[i * n + j] += 1;
        }
        // 20 ordered pairs, 250 draws each on average: every one turns up, none dominates.
        for i in 0..n {
            for j in 0..n {
                let c = seen[i * n + j];
                if i == j {
                    assert_eq!(c, 0);
                } else {
                    assert!((180..320).contains(&c), "pair ({i}, {j}) drawn {c} times");
                }
            }
        }
        // Another seed draws another sequence of pairs.
        let pairs = |seed| (0..64).map(|u| target_pair(seed, u, n)).collect::<Vec<_>>();
        assert_ne!(pairs(7), pairs(8));
    }

    fn sde_config(every: usize) -> SacConfig {
        SacConfig {
            lr: 1e-3,
            actor_lr: None,
            actor_lr_warmup: 0,
            actor_average: 0.0,
            gamma: 0.99,
            tau: 0.05,
            batch_size: 9,
            hidden: vec![7, 5],
            actor_hidden: None,
            autotune: true,
            target_entropy_per_dim: -1.0,
            init_alpha: 0.5,
            log_std_bounds: (-20.0, 2.0),
            actor_activation: Activation::Relu,
            actor_warmup: 0,
            bc_weight: 0.0,
            bc_decay: 0,
            cql_weight: 0.0,
            cql_decay: 0,
            cql_calibrated: false,
            cql_weight_end: 0.0,
            cql_calibrate_after: 0,
            critic_layer_norm: false,
            critics: 2,
            sde_sample_freq: Some(every),
        }
    }

    /// gSDE's exploring noise is ε_t = f(s_t)·(e^L ⊙ Z) with each env's Z from its last draw,
    /// and the draws follow `sde_sample_freq`: every env at steps 0, every, 2·every, … when it
    /// is positive, else one env at the start of each of its episodes. Each step's σξ is
    /// checked against the features of its own observations and the draws the host stream
    /// replays, so noise redrawn a step early or late, for the wrong env, or not held between
    /// draws, fails. The deterministic action does not depend on L.
    #[test]
    fn sde_noise_is_held_between_resamples_and_redrawn_on_schedule() {
        use crate::backend::CpuBackend;
        use crate::rng::Stream;
        let be = CpuBackend::new();
        let (n, od, a, h, seed) = (4usize, 3usize, 2usize, 5usize, 13u64);
        // Envs whose episodes end after each step.
        let ends: [&[usize]; 9] = [&[], &[2], &[], &[0, 3], &[], &[], &[2], &[1], &[]];
        for every in [0usize, 1, 3] {
            let mut sac = Sac::new(&be, sde_config(every), od, a, n, seed).unwrap();
            assert_eq!(sac.explores_on_device(), every > 0, "every {every}");
            let l: Vec<f32> = (0..h * a).map(|k| -1.1 + 0.2 * k as f32).collect();
            be.write(view(&sac.sde.as_ref().unwrap().log_std, h * a), &l).unwrap();
            let probe = be.upload(&[0.3f32, -0.8, 1.5, -0.2, 0.9, 0.1]).unwrap();
            let before = sac.act(&be, view(&probe, 6), 2, false).unwrap();
            let mut replay = Stream::new(seed, stream::SDE);
            let mut z = vec![0.0f32; n * h * a];
            let mut fresh = vec![true; n];
            for (t, ended) in ends.iter().enumerate() {
                for e in 0..n {
                    if (every > 0 && t % every == 0) || (every == 0 && fresh[e]) {
                        z[e * h * a..(e + 1) * h * a].iter_mut().for_each(|v| *v = replay.normal());
                        fresh[e] = false;
                    }
                }
                let mut os = Stream::new(t as u64, stream::TEST);
                let obs: Vec<f32> = (0..n * od).map(|_| os.uniform(-1.0, 1.0)).collect();
                let ob = be.upload(&obs).unwrap();
                sac.act_on_device(&be, view(&ob, n * od), n).unwrap();
                let heads = be.read(sac.actor_cache.output()).unwrap();
                let f = be.read(sac.actor_cache.layer_output(1, h)).unwrap();
                let xi = be.read(view(&sac.xi_pi, n * a)).unwrap();
                for e in 0..n {
                    for d in 0..a {
                        let want: f32 = (0..h)
                            .map(|i| f[e * h + i] * l[i * a + d].exp() * z[(e * h + i) * a + d])
                            .sum();
                        let got = heads[e * 2 * a + a + d].clamp(-20.0, 2.0).exp() * xi[e * a + d];
                        assert!(
                            (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                            "every {every}, step {t}, env {e}: ε {got}, want {want}"
                        );
                    }
                }
                for &e in ended.iter() {
                    sac.episode_ended(e);
                    fresh[e] = true;
                }
            }
            assert_eq!(
                sac.sde.as_ref().unwrap().explore_rng,
                replay,
                "every {every}: as many draws as the schedule"
            );
            be.write(view(&sac.sde.as_ref().unwrap().log_std, h * a), &vec![1.0; h * a]).unwrap();
            let after = sac.act(&be, view(&probe, 6), 2, false).unwrap();
            assert_eq!(before, after, "every {every}: tanh(μ(s)) whatever L is");
        }
    }

    /// Each gradient step draws one Z from its own stream and spreads it over the batch: the
    /// batch's rows all hold the replayed draw, and the next step holds the next one.
    #[test]
    fn sde_noise_is_redrawn_before_every_gradient_step() {
        use super::super::replay::{Batch, Replay};
        use crate::backend::CpuBackend;
        use crate::rng::Stream;
        let be = CpuBackend::new();
        let (od, a, h, b, seed) = (3usize, 2usize, 5usize, 9usize, 17u64);
        let mut sac = Sac::new(&be, sde_config(4), od, a, 4, seed).unwrap();
        let mut replay = Replay::new(&be, 64, od, a).unwrap();
        let rows = 40;
        let mut s = Stream::new(5, stream::TEST);
        let mut r = |k: usize| (0..k).map(|_| s.uniform(-1.0, 1.0)).collect::<Vec<f32>>();
        let (o, act, rew, o2) = (r(rows * od), r(rows * a), r(rows), r(rows * od));
        replay.push(&be, &o, &act, &rew, &vec![0.0; rows], &o2).unwrap();
        let mut batch = Batch::new(&be, b, od, a).unwrap();
        let mut want = Stream::new(seed, stream::SDE_UPDATE);
        let l0 = be.read(view(&sac.sde.as_ref().unwrap().log_std, h * a)).unwrap();
        let mut last = Vec::new();
        for k in 0..3 {
            replay.sample(&be, seed + k, &mut batch).unwrap();
            sac.update(&be, &batch).unwrap();
            let z1: Vec<f32> = (0..h * a).map(|_| want.normal()).collect();
            let zb = be.read(view(&sac.sde.as_ref().unwrap().z_batch, b * h * a)).unwrap();
            for row in zb.chunks(h * a) {
                assert_eq!(row, &z1[..], "update {k}: every row holds the step's draw");
            }
            assert_ne!(z1, last, "update {k}: a new draw");
            last = z1;
        }
        assert_eq!(sac.sde.as_ref().unwrap().update_rng, want, "one draw per update");
        let l1 = be.read(view(&sac.sde.as_ref().unwrap().log_std, h * a)).unwrap();
        assert_ne!(l0, l1, "L learns");
    }

    #[test]
    fn sde_without_a_hidden_layer_is_a_config_error() {
        let e = sde_sample_freq(true, 4, &[]).unwrap_err().to_string();
        assert!(e.contains("sac.use_sde") && !e.contains('\n'), "{e}");
        assert_eq!(sde_sample_freq(false, 4, &[]).unwrap(), None);
        assert_eq!(sde_sample_freq(true, 0, &[8]).unwrap(), Some(0));
    }

    #[test]
    fn ensemble_size_is_checked() {
        assert!(critic_count("sac.critics", 1).unwrap_err().to_string().contains("sac.critics"));
        assert!(critic_count("sac.critics", 65).is_err());
        assert_eq!(critic_count("sac.critics", 10).unwrap(), 10);
    }
}
