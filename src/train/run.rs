//! A run from its configuration to a finished run directory holding `config.toml`,
//! `metrics.jsonl`, `policy.safetensors` and `eval.json`: the settings checked before anything
//! is created, the envs' randomisation, and the training itself on an opened backend, fresh or
//! from a checkpoint. The commands that start runs are in [`super::cmd`].

use std::path::Path;

use super::logs::RunLogs;
use super::session::{self, Finish, LogLine, Session};
use super::{Config, EvalResult, RunDir};
use crate::algo::offpolicy::{LoopConfig, OffPolicyLearner};
use crate::algo::ppo::{EvalSpec, Ppo, PpoConfig, PpoLearner};
use crate::algo::resident::ResidentLearner;
use crate::algo::sac::{Sac, SacConfig};
use crate::algo::td3::{Td3, Td3Config};
use crate::algo::{Agent, Algo};
use crate::backend::{Activation, Squash, View};
use crate::checkpoint::{Checkpointer, Snapshot};
use crate::config::at_least;
use crate::env::{self, eval_seed, Randomization};
use crate::error::{Error, Result};

/// The envs' domain randomisation: `run.env_preset`, with any `[randomize]` range replacing
/// the preset's, checked (a `[min, max]` with min > max is refused by its key).
pub fn randomization(cfg: &Config) -> Result<Randomization> {
    let mut r = Randomization::preset(&cfg.run.env_preset)?;
    let ranges = &cfg.randomize;
    let pair = |name: &str, list: &[f64]| -> Result<Option<(f64, f64)>> {
        let key = format!("randomize.{name}");
        match *list {
            [] => Ok(None),
            [lo, hi] => {
                if lo > hi {
                    return Err(Error::Config(format!("{key} = [{lo}, {hi}]: min is above max")));
                }
                Ok(Some((lo, hi)))
            }
            _ => {
                let got = toml::Value::Array(list.iter().map(|&x| x.into()).collect());
                Err(Error::Config(format!("{key} must be [] or [min, max], got {got}")))
            }
        }
    };
    let fields: [(&str, &[f64], &mut env::randomize::Range); 5] = [
        ("mass_scale", &ranges.mass_scale, &mut r.mass_scale),
        ("friction", &ranges.friction, &mut r.friction),
        ("joint_damping", &ranges.joint_damping, &mut r.joint_damping),
        ("actuator_gain", &ranges.actuator_gain, &mut r.actuator_gain),
        ("obs_noise_std", &ranges.obs_noise_std, &mut r.obs_noise_std),
    ];
    for (name, list, range) in fields {
        if let Some((lo, hi)) = pair(name, list)? {
            *range = env::randomize::Range::new(lo as f32, hi as f32);
        }
    }
    if let Some((lo, hi)) = pair("latency", &ranges.latency)? {
        if lo < 0.0 || lo.fract() != 0.0 || hi.fract() != 0.0 {
            return Err(Error::Config(format!(
                "randomize.latency = [{lo}, {hi}] must be whole env steps, at least 0"
            )));
        }
        (r.latency_min, r.latency_max) = (lo as u32, hi as u32);
    }
    let k = ranges.obs_last_actions;
    if k > crate::env::randomize::MAX_LATENCY as u64 {
        return Err(Error::Config(format!(
            "randomize.obs_last_actions = {k}: at most {} actions can be observed",
            crate::env::randomize::MAX_LATENCY
        )));
    }
    r.obs_last_actions = k as u32;
    r.validate().map_err(|e| Error::Config(format!("[randomize]: {e}")))?;
    Ok(r)
}

/// Checks the algorithm's settings as training would read them, without a device or a run dir.
pub fn check_settings(cfg: &Config) -> Result<()> {
    let algo = Algo::from_config(cfg)?;
    let num_envs = at_least("run.num_envs", cfg.run.num_envs, 1)?;
    crate::env::registry::check_host_memory(&cfg.env, num_envs)?;
    at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    randomization(cfg)?;
    match algo {
        Algo::Ppo => {
            let p = PpoConfig::from_config(cfg)?;
            let batch = num_envs * p.rollout;
            if batch % p.minibatches != 0 {
                return Err(Error::Config(format!(
                    "ppo.minibatches ({}) must divide the rollout of {num_envs} envs × {} steps = {batch}",
                    p.minibatches, p.rollout
                )));
            }
        }
        Algo::Sac => {
            SacConfig::from_config(cfg)?;
        }
        Algo::Td3 | Algo::Ddpg => {
            Td3Config::from_config(cfg, algo.name())?;
        }
    }
    if algo.is_off_policy() {
        loop_config(cfg, algo)?.validate()?;
    }
    Ok(())
}

/// The off-policy loop's settings: `run`'s and those of `algo`'s section.
fn loop_config(cfg: &Config, algo: Algo) -> Result<LoopConfig> {
    let k = |name: &str| format!("{algo}.{name}");
    let (learning_starts, buffer_size, batch_size, utd, train_every) = match algo {
        Algo::Sac => {
            let s = &cfg.sac;
            (s.learning_starts, s.buffer_size, s.batch_size, s.utd, s.train_every)
        }
        Algo::Td3 | Algo::Ddpg => {
            let s = if algo == Algo::Ddpg { &cfg.ddpg } else { &cfg.td3 };
            (s.learning_starts, s.buffer_size, s.batch_size, s.utd, s.train_every)
        }
        Algo::Ppo => return Err(Error::Config("ppo trains on-policy, without a replay".into())),
    };
    Ok(LoopConfig {
        steps: cfg.run.steps,
        learning_starts,
        buffer_size: at_least(&k("buffer_size"), buffer_size, 1)?,
        batch_size: at_least(&k("batch_size"), batch_size, 1)?,
        utd,
        train_every,
        log_interval: cfg.run.log_interval.max(1),
        seed: cfg.run.seed,
        warmup_with_policy: false,
        obs_norm: None,
        prior_fraction: 0.0,
        action_noise: 0.0,
        returns_gamma: None,
        eval: None,
    })
}

/// The training part of `swarmrl train`, on an opened backend.
pub fn train_on<B: crate::env::Resident>(be: &B, cfg: &Config, run: &RunDir) -> Result<EvalResult> {
    train_or_resume(be, cfg, run, None)
}

/// Trains from the start, or from a checkpoint `(snapshot, its path)`.
pub fn train_or_resume<B: crate::env::Resident>(
    be: &B,
    cfg: &Config,
    run: &RunDir,
    resume: Option<(&Snapshot, &Path)>,
) -> Result<EvalResult> {
    let algo = Algo::from_config(cfg)?;
    let env_name = cfg.env.clone();
    let seed = cfg.run.seed;
    let steps = cfg.run.steps;
    let num_envs = at_least("run.num_envs", cfg.run.num_envs, 1)?;
    let eval_episodes = at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    let randomization = randomization(cfg)?;
    let mut env = env::make(&env_name, num_envs, seed, &randomization)?;
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    crate::algo::check_action_space(algo, &env_name, &space)?;
    let act_dim = space.dim();
    let from = match resume {
        Some((snap, _)) => Some(snap.step()?),
        None => None,
    };
    let mut ckpt = Checkpointer::new(
        run.path(),
        cfg,
        from.unwrap_or(0),
        resume.map(|(_, p)| p.to_path_buf()),
    )?;
    let snap = resume.map(|(s, _)| s);
    let rows = num_envs.max(eval_episodes);
    let finish = Finish {
        algo,
        env: &env_name,
        activation: Activation::Relu,
        squash: Squash::Tanh,
        space: &space,
        episodes: eval_episodes,
        seed: eval_seed(seed),
        randomization: &randomization,
        curves: Some("episode_return"),
    };
    let mut agent: Box<dyn Agent<B>> = match algo {
        Algo::Sac => {
            Box::new(Sac::new(be, SacConfig::from_config(cfg)?, obs_dim, act_dim, rows, seed)?)
        }
        Algo::Td3 | Algo::Ddpg => Box::new(Td3::new(
            be,
            Td3Config::from_config(cfg, algo.name())?,
            obs_dim,
            act_dim,
            rows,
            seed,
        )?),
        Algo::Ppo => {
            let mut ppo_cfg = PpoConfig::from_config(cfg)?;
            ppo_cfg.action_box = Some(space.clone());
            let squash = ppo_cfg.squash;
            let mut ppo =
                Ppo::new(be, ppo_cfg, obs_dim, act_dim, env.num_envs(), eval_episodes, seed)?;
            let label = format!("ppo {env_name} ×{}", env.num_envs());
            let mut logs = RunLogs::start(run, steps, &label, "eval_return", from, cfg)?;
            let spec = EvalSpec {
                env: env_name.clone(),
                episodes: eval_episodes,
                seed: eval_seed(seed),
                randomization: randomization.clone(),
                every: cfg.run.log_interval,
            };
            // Where the device has the env itself (Pendulum on the GPU), the whole iteration stays
            // there.
            let mut dev_env = crate::env::on_device(be, env.as_mut(), seed, &randomization)?;
            let mut learner = PpoLearner::new(be, &mut ppo, dev_env.as_mut(), seed, Some(&spec))?;
            let on_log = &mut |line: &LogLine| logs.write(line);
            session::train(
                be,
                &mut learner,
                Session { steps, ckpt: Some(&mut ckpt), resume: snap, on_log },
            )?;
            logs.finish();
            let finish = Finish {
                activation: Activation::Tanh,
                squash,
                curves: Some("eval_return"),
                ..finish
            };
            let sd = ppo.export(be)?;
            return session::finish(run, &finish, &sd, &mut |obs, n| {
                ppo.act_deterministic(be, obs, n)
            });
        }
    };
    let lc = loop_config(cfg, algo)?;
    lc.validate()?;

    let mut logs =
        RunLogs::start(run, steps, &format!("{algo} {env_name}"), "episode_return", from, cfg)?;
    let on_log = &mut |line: &LogLine| logs.write(line);
    let session = Session { steps, ckpt: Some(&mut ckpt), resume: snap, on_log };
    // Where the device holds the env itself, the vector steps, the replay writes and the updates
    // all stay there.
    // An agent whose exploration is drawn on the host (OU noise) steps the host env.
    let resident = if agent.explores_on_device() {
        be.resident_env(&env_name, num_envs, seed, &randomization)?
    } else {
        None
    };
    match resident {
        Some(mut dev) => {
            eprintln!("{env_name}: {num_envs} envs resident on the device");
            let mut learner = ResidentLearner::new(be, agent.as_mut(), dev.as_mut(), &lc)?;
            session::train(be, &mut learner, session)?;
        }
        None => {
            let mut learner = OffPolicyLearner::new(be, agent.as_mut(), env.as_mut(), &lc)?;
            session::train(be, &mut learner, session)?;
        }
    }
    logs.finish();

    let finish = Finish { activation: agent.hidden_activation(), ..finish };
    let sd = agent.export(be)?;
    let obs_buf = be.zeros(rows * obs_dim)?;
    session::finish(run, &finish, &sd, &mut |obs, n| {
        be.write(View::new(&obs_buf, 0, obs.len()), obs)?;
        agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, false)
    })
}
