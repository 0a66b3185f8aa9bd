//! The configuration's sections and every setting's default, with its source: the one place
//! a default is written. A `--config` file and `--set` may name only the keys these structs
//! have (see [`super::Config`] for how they are checked).
//!
//! Every float is stored as `f64`, as TOML writes it, and narrowed where the algorithm reads
//! it, so `config.toml` shows the number as it was given. Every integer is non-negative.

use serde::{Deserialize, Serialize};

/// The whole configuration: the algorithm and env, then one section per concern.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The algorithm: one of `algo::ALGO_NAMES` (`--algo` overrides it).
    pub algo: String,
    /// The env: one of `env::ENV_NAMES` (`--env` overrides it).
    pub env: String,
    pub run: Run,
    pub randomize: Randomize,
    pub sac: Sac,
    pub td3: Td3,
    pub ddpg: Td3,
    pub ppo: Ppo,
    pub finetune: Finetune,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            algo: "sac".into(),
            env: "pendulum".into(),
            run: Run::default(),
            randomize: Randomize::default(),
            sac: Sac::default(),
            td3: Td3::td3(),
            ddpg: Td3::ddpg(),
            ppo: Ppo::default(),
            finetune: Finetune::default(),
        }
    }
}

/// `[run]`: the budget, logging, evaluation and checkpoints of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Total env steps over all parallel envs: 100000.
    pub steps: u64,
    /// Seed of every random stream of the run: 1.
    pub seed: u64,
    /// Env steps between two lines of metrics.jsonl: 1000.
    pub log_interval: u64,
    /// Episodes of the final deterministic evaluation: 10 (SB3 evaluate_policy's default).
    pub eval_episodes: usize,
    /// Parallel envs stepped together: 1, which stands for one robot.
    pub num_envs: usize,
    /// Domain randomisation preset of the training and evaluation envs: `none`, `default` or
    /// `shifted`; `none` by default.
    pub env_preset: String,
    /// A full checkpoint (networks, targets, optimiser moments, α, normaliser, RNG states,
    /// counters, env states and the replay buffer) into checkpoints/ every this many env steps,
    /// and always at the end; 0 writes only the last. 10000. `swarmrl resume DIR` continues
    /// from the newest one.
    pub checkpoint_every: u64,
    /// How many checkpoints to keep (the newest ones): 2.
    pub checkpoint_keep: usize,
    /// Include the replay buffer (an exact resume); false saves its size and refills it on
    /// resume. true.
    pub checkpoint_replay: bool,
    /// Rapier's solver substeps per physics step (cheetah, ant, hopper; see docs/results.md,
    /// "Rapier's solver substeps"). 0 takes SWARMRL_RAPIER_SUBSTEPS if set, else Rapier's 4; a
    /// run writes the value it used here, and `eval` and `resume` step its worlds with that
    /// value again.
    pub rapier_substeps: usize,
}

impl Default for Run {
    fn default() -> Self {
        Run {
            steps: 100_000,
            seed: 1,
            log_interval: 1000,
            eval_episodes: 10,
            num_envs: 1,
            env_preset: "none".into(),
            checkpoint_every: 10_000,
            checkpoint_keep: 2,
            checkpoint_replay: true,
            rapier_substeps: 0,
        }
    }
}

/// `[randomize]`: domain randomisation ranges over `run.env_preset`, drawn per env at every
/// reset. A `[min, max]` pair replaces the preset's range for that parameter; `[]` (every
/// default) keeps it. Pendulum honours mass_scale, actuator_gain, obs_noise_std and latency;
/// the Rapier robots all six.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Randomize {
    /// Multiplies the nominal masses.
    pub mass_scale: Vec<f64>,
    /// Scales the nominal friction coefficient.
    pub friction: Vec<f64>,
    /// Added joint damping, N·m·s/rad.
    pub joint_damping: Vec<f64>,
    /// Multiplies the nominal actuator gains.
    pub actuator_gain: Vec<f64>,
    /// Standard deviation of the Gaussian noise added to observations.
    pub obs_noise_std: Vec<f64>,
    /// Action latency in whole env steps (at most 8).
    pub latency: Vec<f64>,
    /// The observation ends with the last this many actions sent, newest first (at most 8):
    /// with a latency of up to that many steps the observation stays Markov. 0, none. Not a
    /// range: every episode observes the same number, and a fine-tune or an evaluation of the
    /// policy observes what its training did.
    pub obs_last_actions: u64,
}

/// `[sac]`: Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", Table 1 (as
/// in SB3 and CleanRL sac_continuous_action.py).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sac {
    /// 3e-4 for actor, critics and α: paper Table 1 (RL Zoo uses 1e-3 on Pendulum).
    pub lr: f64,
    /// 0.99: paper Table 1.
    pub gamma: f64,
    /// 0.005: paper Table 1.
    pub tau: f64,
    /// 256: paper Table 1.
    pub batch_size: usize,
    /// 1e6: paper Table 1.
    pub buffer_size: usize,
    /// 5000: CleanRL (SB3's default is 100).
    pub learning_starts: u64,
    /// [256, 256]: paper Table 1.
    pub hidden: Vec<usize>,
    /// Gradient updates per env step (update-to-data ratio): 1. A float, so 0.25 means one
    /// update every four env steps.
    pub utd: f64,
    /// Vector steps between two update phases, each taking the updates due since the last: 1
    /// (SB3's train_freq; its gradient_steps is utd · num_envs · train_every).
    pub train_every: u64,
    /// Learn α toward the target entropy (paper eq. 18); false keeps init_alpha fixed. true.
    pub autotune: bool,
    /// The target entropy per action dimension, times dim(A): −1, the paper's −dim(A)
    /// (Section 5; SB3's "auto"). Below ln 2, the most a squashed action can have.
    pub target_entropy_per_dim: f64,
    /// Starting α: 1.0, SB3's "auto" start (CleanRL's log α = 0 is the same).
    pub init_alpha: f64,
    /// LayerNorm in every hidden layer of the critics (RLPD, Ball et al. 2023): false, as in
    /// the paper's SAC.
    pub layer_norm: bool,
    /// Critics: 2, SAC's clipped double Q. More makes it REDQ (Chen et al. 2021), whose
    /// paper uses 10 critics, a random pair of them in every target, and 20 updates per env
    /// step (`sac.utd`).
    pub critics: usize,
    /// Explore by gSDE (Raffin et al. 2022, SB3's SAC `use_sde`): noise linear in the actor's
    /// last hidden features, from a learned log σ matrix started at −3, and redrawn before each
    /// gradient step. Off (SB3's default).
    pub use_sde: bool,
    /// With gSDE, draw new exploration matrices for every env each this many vector steps; 0
    /// draws one env's at the start of each of its episodes. 0 (SB3's default −1 draws at each
    /// collection's start, which with its train_freq = 1 is every step).
    pub sde_sample_freq: usize,
}

impl Default for Sac {
    fn default() -> Self {
        Sac {
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            buffer_size: 1_000_000,
            learning_starts: 5000,
            hidden: vec![256, 256],
            utd: 1.0,
            train_every: 1,
            autotune: true,
            target_entropy_per_dim: -1.0,
            init_alpha: 1.0,
            layer_norm: false,
            critics: 2,
            use_sde: false,
            sde_sample_freq: 0,
        }
    }
}

/// `[td3]` and `[ddpg]`: TD3 (Fujimoto et al. 2018), with each of its three fixes a switch;
/// DDPG is TD3 with the three off. See [`Td3::td3`] and [`Td3::ddpg`] for each one's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td3 {
    /// 3e-4: CleanRL (the TD3 paper used 1e-3; RL Zoo Pendulum 1e-3).
    pub lr: f64,
    /// 0.99: TD3 paper Table 3.
    pub gamma: f64,
    /// 0.005: TD3 paper Table 3.
    pub tau: f64,
    /// 256: CleanRL (the TD3 paper used 100).
    pub batch_size: usize,
    /// 1e6: CleanRL.
    pub buffer_size: usize,
    /// 25000: CleanRL.
    pub learning_starts: u64,
    /// [256, 256]: CleanRL (the TD3 paper used [400, 300]).
    pub hidden: Vec<usize>,
    /// Gradient updates per env step: 1.
    pub utd: f64,
    /// Vector steps between two update phases, each taking the updates due since the last: 1
    /// (SB3's train_freq; its gradient_steps is utd · num_envs · train_every).
    pub train_every: u64,
    /// Fix 1, clipped double Q (TD3 paper Section 4): on for TD3, off for DDPG.
    pub twin: bool,
    /// Fix 2, delayed policy updates every d critic steps: 2 for TD3 (paper Section 5), 1 for
    /// DDPG.
    pub policy_delay: usize,
    /// Fix 3, target policy smoothing (paper Section 5): on for TD3, off for DDPG.
    pub target_noise: bool,
    /// σ̃ = 0.2 (TD3 paper Section 5.3), in units of the [−1, 1] action range.
    pub target_noise_std: f64,
    /// c = 0.5 (TD3 paper Section 5.3), in units of the [−1, 1] action range.
    pub target_noise_clip: f64,
    /// Gaussian exploration noise σ = 0.1 (TD3 paper Section 6.1).
    pub exploration_noise: f64,
    /// Where the critics take the action: "input" (TD3) or "first_hidden" (the DDPG paper's
    /// critic takes it after its first hidden layer, Section 7).
    pub critic_action: String,
    /// Exploration noise: "gaussian" (N(0, σ²) per step; the TD3 paper found it as good as OU,
    /// and simpler) or "ou" (Ornstein–Uhlenbeck, θ 0.15: the DDPG paper's choice).
    pub noise: String,
}

impl Td3 {
    /// TD3 with CleanRL td3_continuous_action.py's network and batch sizes (the paper used
    /// 400-300 and batch 100).
    pub fn td3() -> Self {
        Td3 {
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            buffer_size: 1_000_000,
            learning_starts: 25_000,
            hidden: vec![256, 256],
            utd: 1.0,
            train_every: 1,
            twin: true,
            policy_delay: 2,
            target_noise: true,
            target_noise_std: 0.2,
            target_noise_clip: 0.5,
            exploration_noise: 0.1,
            critic_action: "input".into(),
            noise: "gaussian".into(),
        }
    }

    /// DDPG as in CleanRL ddpg_continuous_action.py (the TD3 paper's "our DDPG" baseline): TD3
    /// with its three fixes off and the DDPG paper's critic.
    pub fn ddpg() -> Self {
        Td3 {
            twin: false,
            policy_delay: 1,
            target_noise: false,
            critic_action: "first_hidden".into(),
            ..Td3::td3()
        }
    }
}

/// `[ppo]`: Schulman et al. 2017 with RSL-RL's massively parallel settings. `run.num_envs` sets
/// the number of envs in lockstep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ppo {
    /// Steps per env per rollout: 16, as in the SB3 side-by-side on Pendulum with 1024 envs
    /// (RSL-RL's legged-robot configs use 24).
    pub rollout: usize,
    /// Passes over each rollout: 10 (SB3 and the PPO paper's MuJoCo setting).
    pub epochs: usize,
    /// Minibatches per epoch: 32 as in the SB3 side-by-side (batch = N·T/32); RSL-RL uses 4.
    pub minibatches: usize,
    /// 0.99: paper (RL Zoo uses 0.9 on Pendulum).
    pub gamma: f64,
    /// 0.95: paper Table 3 / RL Zoo.
    pub gae_lambda: f64,
    /// ε = 0.2: paper Table 3.
    pub clip: f64,
    /// Clip the value update to ±clip around the old value (PPO2 baselines): off.
    pub clip_value: bool,
    /// 0.5: SB3's vf_coef (RSL-RL uses 1.0).
    pub vf_coef: f64,
    /// 0.0: SB3 (RSL-RL uses 0.01 for locomotion).
    pub ent_coef: f64,
    /// 3e-4: paper (RL Zoo uses 1e-3 on Pendulum).
    pub lr: f64,
    /// 0.5: the gradient-norm clip (SB3, RSL-RL).
    pub max_grad_norm: f64,
    /// What that clip spans: `network`, each of the actor, the critic and gSDE's log σ on its
    /// own; or `joint`, one norm over all of them, as SB3's and RSL-RL's single
    /// `clip_grad_norm_` over the whole policy. `network`.
    pub grad_clip: String,
    /// The units the policy's mean is learnt in: `normalised`, the actions in [−1, 1]; or
    /// `env`, the env's own (SB3's, whose network outputs N·m on Pendulum): the same policy,
    /// but the gradient clip and Adam see the mean's parameters h times larger, for each
    /// dimension's half-range h, and move them by 1/h of a normalised step. `normalised`.
    pub mean_units: String,
    /// RSL-RL's adaptive learning rate toward this KL: 0.01, its default; 0 keeps lr fixed.
    /// With `kl_schedule = "early_stop"`, the KL whose 1.5-fold ends a rollout's updates.
    pub target_kl: f64,
    /// When that rule moves lr: `epoch` (on each epoch's mean KL), `rollout` (once per rollout,
    /// on its last epoch's mean KL), or `minibatch` (RSL-RL's, after each one, which pins lr at
    /// its floor with many minibatches); or `early_stop`,
    /// SB3's `target_kl`: the lr stays fixed and a rollout's updates stop once a minibatch's KL
    /// passes 1.5 × target_kl (see `algo::ppo::KlSchedule`). `epoch`.
    pub kl_schedule: String,
    /// The adaptive lr's ceiling: 0.01, RSL-RL's. At `lr` the rule only lowers the lr from its
    /// start, never raising the step above the configured one.
    pub kl_lr_max: f64,
    /// Explore by gSDE (Raffin et al. 2022, SB3's `use_sde`): noise linear in the policy's last
    /// hidden features, from a learned log σ matrix. Off (SB3's default; RL Zoo turns it on for
    /// Pendulum).
    pub use_sde: bool,
    /// With gSDE, draw new exploration matrices every this many rollout steps; 0 only at the
    /// start of each rollout (SB3's −1, its default). RL Zoo uses 4 on Pendulum.
    pub sde_sample_freq: usize,
    /// [64, 64]: SB3's default MLP policy.
    pub hidden: Vec<usize>,
    /// log σ as an output of the network rather than a per-dimension bias: off (SB3, RSL-RL).
    pub state_dependent_std: bool,
    /// Initial log σ: 0 (σ = 1, SB3 and RSL-RL).
    pub init_log_std: f64,
    /// Normalise observations by running moments: on (RSL-RL; RL Zoo's VecNormalize).
    pub normalize_obs: bool,
    /// Standardise each minibatch's advantages: on (SB3, CleanRL).
    pub normalize_advantages: bool,
    /// Start each env a random number of steps into its first episode (`env::staggered_steps`),
    /// so that the envs' time limits do not all fall on one step: RSL-RL's
    /// `init_at_random_ep_len`. Off (SB3, which resets its envs together).
    pub stagger_episodes: bool,
    /// How the Gaussian's sample becomes an action: `tanh` (Brax's, and the family of SAC's
    /// actor, so that a fine-tune starts from the policy exactly), or `clip`, as SB3's PPO
    /// sends `clip(u, low, high)` and acts with `clip(μ)`; the loss is the same, on u. `tanh`.
    /// A fine-tune takes only a `tanh` policy.
    pub squash: String,
}

impl Default for Ppo {
    fn default() -> Self {
        Ppo {
            rollout: 16,
            epochs: 10,
            minibatches: 32,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            clip_value: false,
            vf_coef: 0.5,
            ent_coef: 0.0,
            lr: 3e-4,
            max_grad_norm: 0.5,
            grad_clip: "network".into(),
            mean_units: "normalised".into(),
            target_kl: 0.01,
            kl_schedule: "epoch".into(),
            kl_lr_max: 0.01,
            use_sde: false,
            sde_sample_freq: 0,
            hidden: vec![64, 64],
            state_dependent_std: false,
            squash: "tanh".into(),
            init_log_std: 0.0,
            normalize_obs: true,
            normalize_advantages: true,
            stagger_episodes: false,
        }
    }
}

/// `[finetune]`: the SAC fine-tune stage (`swarmrl finetune`): a PPO policy meets "the real
/// robot" (the `shifted` preset), and SAC continues from it on a small budget of real steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Finetune {
    /// Real env steps for each of SAC from scratch and SAC fine-tuned: 6000.
    pub steps: u64,
    /// Envs in parallel: 1, which stands for one physical robot.
    pub num_envs: usize,
    /// The target preset: `shifted`.
    pub preset: String,
    /// Steps collected by the loaded policy before any update: 200.
    pub learning_starts: u64,
    /// Critic-only updates on real data (after those on the sim data) before the actor and α
    /// move, so that the actor's first steps follow a critic that has seen the real robot:
    /// 800, which at the default `utd` of 4 are the first 200 real steps after
    /// `learning_starts`. With 200 at one update per real step, the actor's first steps halved
    /// the zero-shot return before it recovered (seed 1 of benches/finetune_pendulum.sh: −444
    /// to −828 at 500 real steps).
    pub critic_warmup: u64,
    /// The starting α: 0.05, small, since the pretrained policy's entropy is already about
    /// right.
    pub init_alpha: f64,
    /// The fine-tuned agent's target entropy per action dimension (see
    /// `sac.target_entropy_per_dim`): −1, SAC's. A pretrained policy whose means sit near the
    /// squash's bounds starts far below it, and a higher target keeps it exploring.
    pub target_entropy_per_dim: f64,
    /// The fine-tuned agent's learning rate (the critics and α; the actor's is `actor_lr`); SAC
    /// from scratch keeps its recipe's. 1e-3, RL Zoo's for pendulum, with the short warm-up
    /// above, so that the fine-tuned agent learns as fast as SAC from scratch does (commit
    /// 2c9c370, seeds 1–3 from the main job's PPO run: −255, −328, −358 against −778, −476,
    /// −643 with 3e-4 and 1000 + 1000 warm-up steps; 1e-3 with 1000 + 500 gave −436, −416,
    /// −551).
    pub lr: f64,
    /// The actor's own learning rate: 1e-4, a tenth of the critics' `lr`, so that the
    /// pretrained policy moves slower than the critics that judge it learn (the two time scales
    /// of actor-critic methods, Konda & Tsitsiklis 2000). At the critics' rate, the actor's first
    /// steps pulled the shifted pendulum's evaluation 12% below the zero-shot return on one of
    /// five seeds, 31% without the last torque observed; at 1e-4, with the `utd` below, no
    /// seed's curve fell more than 1% below it (benches/finetune_pendulum.sh, docs/results.md).
    /// 0 keeps `lr`.
    pub actor_lr: f64,
    /// Simulated transitions collected by the pretrained policy, in the PPO run's own
    /// simulation (its preset and ranges), before any real step: the replay's prior data
    /// (RLPD, Ball et al. 2023, "Efficient Online Reinforcement Learning with Offline Data").
    /// 0 turns the prior data off.
    pub sim_steps: u64,
    /// Envs stepping in parallel while the sim data is collected.
    pub sim_envs: usize,
    /// How many of those act uniformly at random instead of with the pretrained policy, so
    /// that the critics also see the actions the policy does not take: 8 of the 16. With the
    /// policy's actions alone, the critics' action gradient led the actor away from the
    /// pretrained policy (docs/results.md has the ablation).
    pub sim_random_envs: usize,
    /// The std of Gaussian noise added to the fine-tuned agent's squashed actions, in [−1, 1]
    /// units, on every real step it takes (then clipped): 0, none. A pretrained policy whose
    /// means sit past tanh's knee varies its actions very little, so the critics see almost
    /// one action per state and their action gradient is a guess.
    pub action_noise: f64,
    /// The same on the sim envs that act with the pretrained policy while the sim data are
    /// collected: 0, none.
    pub sim_action_noise: f64,
    /// The share of every batch drawn from the sim data while there is some; the rest comes
    /// from the real steps. 0.5 is RLPD's symmetric sampling.
    pub sim_fraction: f64,
    /// Critic-only updates on the sim data before the first real step, so that the first actor
    /// updates follow a critic that already knows the pretrained policy's values. 0 skips it.
    pub critic_pretrain: u64,
    /// The weight β₀ of a behaviour-cloning term β·mean‖μ(s) − μ₀(s)‖² in the actor's loss,
    /// toward the pretrained policy's mean μ₀ (TD3+BC's term, Fujimoto & Gu 2021, as an anchor
    /// that decays). 0, off: with the warm critic above it only slowed the fine-tune down
    /// (docs/results.md has the ablation).
    pub bc_weight: f64,
    /// Actor updates over which β falls linearly from β₀ to 0.
    pub bc_decay: u64,
    /// The weight of the conservative term in the fine-tuned critics' loss (see
    /// `SacConfig::cql_weight`): 0, off.
    pub cql_weight: f64,
    /// Actor updates over which that weight falls linearly to 0; 0 holds it.
    pub cql_decay: u64,
    /// The weight `cql_decay` brings the conservative term to, and holds: 0 ends it.
    pub cql_weight_end: f64,
    /// Actor updates before `cql_calibrate` applies; the term is CQL's own until then.
    pub cql_calibrate_after: u64,
    /// Actor updates over which the fine-tuned actor's lr rises linearly from 0 to `actor_lr`
    /// (see `SacConfig::actor_lr_warmup`): 0 starts at the full rate.
    pub actor_lr_warmup: u64,
    /// The Polyak rate τ̄ of the deployed policy (see `SacConfig::actor_average`): the policy
    /// that is evaluated and exported is the average ψ̄ ← τ̄ψ + (1 − τ̄)ψ̄ of the actor's
    /// parameters after every actor update, starting from the pretrained policy. 0 deploys the
    /// actor itself.
    pub actor_average: f64,
    /// Calibrate the conservative term against each row's return to go (see
    /// `SacConfig::cql_calibrated`): its push-down stops at the return the data's own episode
    /// reached. Needs `cql_weight` above 0.
    pub cql_calibrate: bool,
    /// Gradient updates per real step of the fine-tuned agent (its update-to-data ratio): 4,
    /// so that the critics keep ahead of the slower actor above and it still outpaces SAC from
    /// scratch. With 1, the slow actor fell behind scratch at 4000 real steps on one seed of
    /// five; with 2, one curve without the last torque observed dipped 9.8% below zero-shot.
    pub utd: f64,
    /// The fine-tuned agent's critics: 2, SAC's twins; more is REDQ's ensemble (see
    /// `sac.critics`), which its paper pairs with a UTD of 20.
    pub critics: usize,
    /// Real steps between two deterministic evaluations of the learning agents on the target
    /// preset (the curves in `eval_curve.json`); 0 evaluates only at the end.
    pub eval_every: u64,
    /// Episodes in each of those evaluations.
    pub eval_episodes: usize,
    /// Also train SAC from scratch on the same budget, for the comparison.
    pub scratch: bool,
    /// The PPO run a fine-tune started from; `swarmrl finetune` sets it, and `swarmrl resume`
    /// of a fine-tune run reads it. Empty for any other run.
    pub from: String,
}

impl Default for Finetune {
    fn default() -> Self {
        Finetune {
            steps: 6000,
            num_envs: 1,
            preset: "shifted".into(),
            learning_starts: 200,
            critic_warmup: 800,
            init_alpha: 0.05,
            target_entropy_per_dim: -1.0,
            lr: 1e-3,
            actor_lr: 1e-4,
            sim_steps: 20_000,
            sim_envs: 16,
            sim_random_envs: 8,
            action_noise: 0.0,
            sim_action_noise: 0.0,
            sim_fraction: 0.5,
            critic_pretrain: 2000,
            bc_weight: 0.0,
            bc_decay: 6000,
            cql_weight: 0.0,
            cql_decay: 0,
            cql_calibrate: false,
            actor_lr_warmup: 0,
            actor_average: 0.0,
            cql_weight_end: 0.0,
            cql_calibrate_after: 0,
            utd: 4.0,
            critics: 2,
            eval_every: 500,
            eval_episodes: 20,
            scratch: true,
            from: String::new(),
        }
    }
}
