//! The loop every off-policy algorithm runs: act in N envs, store the transitions, and once
//! `learning_starts` env steps are in the buffer, take `utd` gradient updates per env step, in
//! one phase every `train_every` vector steps (SB3's `train_freq` and `gradient_steps`).
//! Before `learning_starts`, actions are uniform in the action box (SB3's warm-up).

use std::time::Instant;

use super::normalizer::Normalizer;
use super::replay::{Batch, Replay};
use super::{scale_actions, Agent, Diagnostics};
use crate::backend::{Backend, View};
use crate::checkpoint::{Checkpointer, Snapshot};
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
    /// Vector steps (iterations) between two update phases; each phase takes the updates due
    /// since the last one, utd·N·train_every of them.
    pub train_every: u64,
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
        if self.train_every == 0 {
            return Err(Error::Config("train_every must be at least 1 vector step, got 0".into()));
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

/// The loop's own state between two vector steps.
struct LoopState {
    step: u64,
    next_log: u64,
    updates_due: f64,
    /// Episodes finished since the last log line.
    recent: Vec<(f64, u32)>,
    warmup: Stream,
    /// The (normalised) observations to act on next.
    obs: Vec<f32>,
    /// Wall seconds of the run before this process took it over.
    wall_before: f64,
    /// Set when a checkpoint came without its replay buffer: no updates until it refills.
    refill_to: usize,
}

impl LoopState {
    fn save(&self, snap: &mut Snapshot, wall_s: f64) {
        snap.put_u64s("loop.counters", vec![self.step, self.next_log, self.refill_to as u64]);
        snap.put_float("loop.updates_due", self.updates_due);
        snap.wall_s = wall_s;
        snap.put_f64("loop.recent_return", self.recent.iter().map(|e| e.0).collect());
        snap.put_u64s("loop.recent_length", self.recent.iter().map(|e| e.1 as u64).collect());
        snap.put_stream("loop.warmup", &self.warmup);
        snap.put_f32("loop.obs", self.obs.clone());
    }

    fn load(&mut self, snap: &Snapshot) -> Result<()> {
        let c = snap.u64s("loop.counters", 3)?;
        (self.step, self.next_log, self.refill_to) = (c[0], c[1], c[2] as usize);
        self.updates_due = snap.float("loop.updates_due")?;
        self.wall_before = snap.wall_s;
        let rets = snap.f64_any("loop.recent_return")?;
        let lens = snap.u64s("loop.recent_length", rets.len())?;
        self.recent = rets.iter().zip(lens).map(|(&r, &l)| (r, l as u32)).collect();
        self.warmup = snap.stream("loop.warmup")?;
        let n = self.obs.len();
        self.obs.copy_from_slice(snap.f32("loop.obs", n)?);
        Ok(())
    }
}

/// Runs the loop to `lc.steps`, from the start or from `resume`, writing checkpoints through
/// `ckpt` when one is given. A checkpoint is taken after a step's updates and log line, so a
/// resumed run repeats nothing and skips nothing.
pub fn train<B: Backend>(
    be: &B,
    agent: &mut dyn Agent<B>,
    env: &mut dyn VecEnv,
    lc: &LoopConfig,
    mut ckpt: Option<&mut Checkpointer>,
    resume: Option<&Snapshot>,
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
    let prep = |o: &[f32]| -> Vec<f32> {
        match &lc.obs_norm {
            Some(n) => n.normalize(o),
            None => o.to_vec(),
        }
    };
    let mut st8 = LoopState {
        step: 0,
        next_log: lc.log_interval,
        updates_due: 0.0,
        recent: Vec::new(),
        warmup: Stream::new(lc.seed, stream::EXPLORE + 1),
        obs: prep(env.reset(lc.seed)),
        wall_before: 0.0,
        refill_to: 0,
    };
    if let Some(snap) = resume {
        agent.load(be, snap)?;
        env.load_state(snap, "env")?;
        st8.load(snap)?;
        if !replay.load(be, snap)? {
            st8.refill_to = lc.learning_starts.max(lc.batch_size as u64) as usize;
            eprintln!(
                "swarmrl: the checkpoint has no replay buffer; refilling {} transitions before updating again (not an exact continuation)",
                st8.refill_to.min(lc.buffer_size)
            );
        }
    }

    let started = Instant::now();
    let mut last_log = (Instant::now(), st8.step, agent.updates());
    while st8.step < lc.steps {
        let step = st8.step;
        let actions: Vec<f32> = if step < lc.learning_starts && !lc.warmup_with_policy {
            (0..n * act_dim).map(|_| st8.warmup.uniform(-1.0, 1.0)).collect()
        } else {
            be.write(View::new(&obs_buf, 0, n * obs_dim), &st8.obs)?;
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
            record(be, &mut replay, &st8.obs, &actions, &st_n)?;
            st8.obs = next;
        } else {
            record(be, &mut replay, &st8.obs, &actions, &st)?;
            st8.obs.copy_from_slice(st.obs);
        }
        for e in env.finished_episodes() {
            st8.recent.push((e.ret, e.len));
            agent.episode_ended(e.env);
        }
        st8.step += n as u64;
        let step = st8.step;
        if st8.refill_to > 0 && replay.filled >= st8.refill_to.min(lc.buffer_size) {
            st8.refill_to = 0;
        }

        if step >= lc.learning_starts && st8.refill_to == 0 {
            st8.updates_due += lc.utd * n as f64;
        }
        if (step / n as u64).is_multiple_of(lc.train_every) {
            while st8.updates_due >= 1.0 {
                replay.sample(be, lc.seed, &mut batch)?;
                agent.update(be, &batch)?;
                st8.updates_due -= 1.0;
            }
        }

        let wall_s = st8.wall_before + started.elapsed().as_secs_f64();
        if step >= st8.next_log || step >= lc.steps {
            // The forced last line leaves the schedule alone, so that a run extended with
            // `resume --steps` logs where an uninterrupted longer run would.
            while st8.next_log <= step {
                st8.next_log += lc.log_interval;
            }
            let mut d =
                if agent.updates() > 0 { agent.diagnostics(be)? } else { Diagnostics::new() };
            if let Some((name, v)) = d.values.iter().find(|(_, v)| !v.is_finite()) {
                let last = ckpt.as_ref().map(|c| c.last_good()).unwrap_or_default();
                return Err(Error::Other(format!(
                    "{name} became {v} at step {step}: training stopped (lower the learning rate or check the rewards){last}"
                )));
            }
            let dt = last_log.0.elapsed().as_secs_f64().max(1e-9);
            let updates = agent.updates();
            d.push("steps_per_s", (step - last_log.1) as f64 / dt);
            d.push("updates_per_s", (updates - last_log.2) as f64 / dt);
            last_log = (Instant::now(), step, updates);
            if !st8.recent.is_empty() {
                let k = st8.recent.len() as f64;
                d.push("episode_return", st8.recent.iter().map(|e| e.0).sum::<f64>() / k);
                d.push("episode_length", st8.recent.iter().map(|e| e.1 as f64).sum::<f64>() / k);
                d.push("episodes", k);
                st8.recent.clear();
            }
            on_log(&LogLine { step, wall_s, metrics: d.values })?;
        }
        if let Some(c) = ckpt.as_deref_mut() {
            if c.due(step) || step >= lc.steps {
                let mut snap = Snapshot::new();
                agent.save(be, &mut snap)?;
                env.save_state(&mut snap, "env")?;
                st8.save(&mut snap, wall_s);
                replay.save(be, &mut snap, c.replay)?;
                c.save(step, snap)?;
            }
        }
    }
    Ok(())
}
