//! The loop every off-policy algorithm runs: act in N envs, store the transitions, and once
//! `learning_starts` env steps are in the buffer, take `utd` gradient updates per env step.
//! Before `learning_starts`, actions are uniform in the action box (SB3's warm-up).

use std::time::Instant;

use super::normalizer::Normalizer;
use super::replay::{Batch, Replay};
use super::{scale_actions, Agent, Diagnostics};
use crate::backend::{Backend, View};
use crate::env::{Step, VecEnv};
use crate::error::{Error, Result};
use crate::rng::{stream, Stream};

#[derive(Clone, Debug, PartialEq)]
pub struct LoopConfig {
    pub steps: u64,
    pub learning_starts: u64,
    pub buffer_size: usize,
    pub batch_size: usize,
    /// Gradient updates per env step (update-to-data ratio); with N envs, N·utd per vector step.
    pub utd: f64,
    pub log_interval: u64,
    pub seed: u64,
    /// Act with the agent's own (stochastic) policy during the first `learning_starts` steps
    /// instead of uniformly: a pretrained policy collects the critics' warm-up data.
    pub warmup_with_policy: bool,
    /// A frozen observation normaliser (from a pretrained policy) applied before acting and
    /// storing.
    pub obs_norm: Option<Normalizer>,
}

impl LoopConfig {
    pub fn validate(&self) -> Result<()> {
        if self.batch_size > self.buffer_size {
            return Err(Error::Config(format!(
                "batch_size ({}) must not exceed buffer_size ({})",
                self.batch_size, self.buffer_size
            )));
        }
        if self.learning_starts > self.steps {
            return Err(Error::Config(format!(
                "learning_starts ({}) must not exceed run.steps ({})",
                self.learning_starts, self.steps
            )));
        }
        if !(self.utd > 0.0 && self.utd.is_finite()) {
            return Err(Error::Config(format!("utd must be positive, got {}", self.utd)));
        }
        Ok(())
    }
}

/// Stores one vector step: s' is the *final* observation, and only a true termination sets
/// `terminated`, so truncated episodes bootstrap through their last state.
pub fn record<B: Backend>(
    be: &B,
    replay: &mut Replay<B>,
    obs: &[f32],
    actions: &[f32],
    st: &Step,
) -> Result<()> {
    let terminated: Vec<f32> = st.terminated.iter().map(|&t| t as u32 as f32).collect();
    replay.push(be, obs, actions, st.reward, &terminated, st.final_obs)
}

/// One log line: the step, wall time and every metric.
pub struct LogLine {
    pub step: u64,
    pub wall_s: f64,
    pub metrics: Vec<(&'static str, f64)>,
}

pub fn train<B: Backend>(
    be: &B,
    agent: &mut dyn Agent<B>,
    env: &mut dyn VecEnv,
    lc: &LoopConfig,
    on_log: &mut dyn FnMut(&LogLine) -> Result<()>,
) -> Result<()> {
    lc.validate()?;
    let n = env.num_envs();
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    let act_dim = space.dim();
    let mut replay = Replay::new(be, lc.buffer_size, obs_dim, act_dim)?;
    let mut batch = Batch::new(be, lc.batch_size, obs_dim, act_dim)?;
    let obs_buf = be.zeros(n * obs_dim)?;
    let mut warmup = Stream::new(lc.seed, stream::EXPLORE + 1);
    let prep = |o: &[f32]| -> Vec<f32> {
        match &lc.obs_norm {
            Some(n) => n.normalize(o),
            None => o.to_vec(),
        }
    };
    let mut obs = prep(env.reset(lc.seed));

    let started = Instant::now();
    let mut step = 0u64;
    let mut next_log = lc.log_interval;
    let mut updates_due = 0.0f64;
    let mut recent: Vec<(f64, u32)> = Vec::new();
    let mut last_log = (Instant::now(), 0u64, 0u64);
    while step < lc.steps {
        let actions: Vec<f32> = if step < lc.learning_starts && !lc.warmup_with_policy {
            (0..n * act_dim).map(|_| warmup.uniform(-1.0, 1.0)).collect()
        } else {
            be.write(View::new(&obs_buf, 0, n * obs_dim), &obs)?;
            agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, true)?
        };
        let env_actions = scale_actions(&actions, &space);
        let st = env.step(&env_actions)?;
        if lc.obs_norm.is_some() {
            let (next, fin) = (prep(st.obs), prep(st.final_obs));
            let st_n = Step {
                obs: &next,
                reward: st.reward,
                terminated: st.terminated,
                truncated: st.truncated,
                final_obs: &fin,
            };
            record(be, &mut replay, &obs, &actions, &st_n)?;
            obs = next;
        } else {
            record(be, &mut replay, &obs, &actions, &st)?;
            obs.copy_from_slice(st.obs);
        }
        for e in env.finished_episodes() {
            recent.push((e.ret, e.len));
            agent.episode_ended(e.env);
        }
        step += n as u64;

        if step >= lc.learning_starts {
            updates_due += lc.utd * n as f64;
            while updates_due >= 1.0 {
                replay.sample(be, lc.seed, &mut batch)?;
                agent.update(be, &batch)?;
                updates_due -= 1.0;
            }
        }

        if step >= next_log || step >= lc.steps {
            next_log += lc.log_interval;
            let mut d =
                if agent.updates() > 0 { agent.diagnostics(be)? } else { Diagnostics::new() };
            if let Some((name, v)) = d.values.iter().find(|(_, v)| !v.is_finite()) {
                return Err(Error::Other(format!(
                    "{name} became {v} at step {step}: training stopped (lower the learning rate or check the rewards)"
                )));
            }
            let dt = last_log.0.elapsed().as_secs_f64().max(1e-9);
            let updates = agent.updates();
            d.push("steps_per_s", (step - last_log.1) as f64 / dt);
            d.push("updates_per_s", (updates - last_log.2) as f64 / dt);
            last_log = (Instant::now(), step, updates);
            if !recent.is_empty() {
                let k = recent.len() as f64;
                d.push("episode_return", recent.iter().map(|e| e.0).sum::<f64>() / k);
                d.push("episode_length", recent.iter().map(|e| e.1 as f64).sum::<f64>() / k);
                d.push("episodes", k);
                recent.clear();
            }
            on_log(&LogLine { step, wall_s: started.elapsed().as_secs_f64(), metrics: d.values })?;
        }
    }
    Ok(())
}
