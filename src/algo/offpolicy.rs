//! The iteration every off-policy algorithm runs: act in N envs, store the transitions, and
//! once `learning_starts` env steps are in the buffer, take `utd` gradient updates per env step,
//! in one phase every `train_every` vector steps (SB3's `train_freq` and `gradient_steps`).
//! Before `learning_starts`, actions are uniform in the action box (SB3's warm-up).

use super::normalizer::Normalizer;
use super::replay::{Batch, Replay};
use super::{scale_actions, Agent, Learner, Metrics};
use crate::backend::{Backend, View};
use crate::checkpoint::Snapshot;
use crate::env::{BoxSpace, Step, VecEnv};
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
    /// Set when a checkpoint came without its replay buffer: no updates until it refills.
    refill_to: usize,
}

impl LoopState {
    fn save(&self, snap: &mut Snapshot) {
        snap.put_u64s("loop.counters", vec![self.step, self.next_log, self.refill_to as u64]);
        snap.put_float("loop.updates_due", self.updates_due);
        snap.put_f64("loop.recent_return", self.recent.iter().map(|e| e.0).collect());
        snap.put_u64s("loop.recent_length", self.recent.iter().map(|e| e.1 as u64).collect());
        snap.put_stream("loop.warmup", &self.warmup);
        snap.put_f32("loop.obs", self.obs.clone());
    }

    fn load(&mut self, snap: &Snapshot) -> Result<()> {
        let c = snap.u64s("loop.counters", 3)?;
        (self.step, self.next_log, self.refill_to) = (c[0], c[1], c[2] as usize);
        self.updates_due = snap.float("loop.updates_due")?;
        let rets = snap.f64_any("loop.recent_return")?;
        let lens = snap.u64s("loop.recent_length", rets.len())?;
        self.recent = rets.iter().zip(lens).map(|(&r, &l)| (r, l as u32)).collect();
        self.warmup = snap.stream("loop.warmup")?;
        let n = self.obs.len();
        self.obs.copy_from_slice(snap.f32("loop.obs", n)?);
        Ok(())
    }
}

/// An off-policy agent, its env and replay buffer, one vector step per iteration. A checkpoint
/// is taken after a step's updates and log line, so a resumed run repeats nothing and skips
/// nothing.
pub struct OffPolicyLearner<'a, B: Backend> {
    agent: &'a mut dyn Agent<B>,
    env: &'a mut dyn VecEnv,
    lc: &'a LoopConfig,
    space: BoxSpace,
    replay: Replay<B>,
    batch: Batch<B>,
    obs_buf: B::Buffer,
    st8: LoopState,
}

impl<'a, B: Backend> OffPolicyLearner<'a, B> {
    /// Resets `env` with `lc.seed`; the replay buffer and batch are sized by `lc`.
    pub fn new(
        be: &B,
        agent: &'a mut dyn Agent<B>,
        env: &'a mut dyn VecEnv,
        lc: &'a LoopConfig,
    ) -> Result<Self> {
        lc.validate()?;
        let n = env.num_envs();
        let obs_dim = env.observation_space().dim();
        let space = env.action_space().clone();
        let act_dim = space.dim();
        let obs = lc.prep(env.reset(lc.seed));
        Ok(OffPolicyLearner {
            replay: Replay::new(be, lc.buffer_size, obs_dim, act_dim)?,
            batch: Batch::new(be, lc.batch_size, obs_dim, act_dim)?,
            obs_buf: be.zeros(n * obs_dim)?,
            st8: LoopState {
                step: 0,
                next_log: lc.log_interval,
                updates_due: 0.0,
                recent: Vec::new(),
                warmup: Stream::new(lc.seed, stream::EXPLORE + 1),
                obs,
                refill_to: 0,
            },
            agent,
            env,
            lc,
            space,
        })
    }
}

impl LoopConfig {
    /// Observations as the agent sees them: through the frozen normaliser, if there is one.
    fn prep(&self, o: &[f32]) -> Vec<f32> {
        match &self.obs_norm {
            Some(n) => n.normalize(o),
            None => o.to_vec(),
        }
    }
}

impl<B: Backend> Learner<B> for OffPolicyLearner<'_, B> {
    fn step(&self) -> u64 {
        self.st8.step
    }

    fn iterate(&mut self, be: &B) -> Result<()> {
        let (lc, st8) = (self.lc, &mut self.st8);
        let n = self.env.num_envs();
        let obs_dim = st8.obs.len() / n;
        let act_dim = self.space.dim();
        let actions: Vec<f32> = if st8.step < lc.learning_starts && !lc.warmup_with_policy {
            (0..n * act_dim).map(|_| st8.warmup.uniform(-1.0, 1.0)).collect()
        } else {
            be.write(View::new(&self.obs_buf, 0, n * obs_dim), &st8.obs)?;
            self.agent.act(be, View::new(&self.obs_buf, 0, n * obs_dim), n, true)?
        };
        let env_actions = scale_actions(&actions, &self.space);
        let st = self.env.step(&env_actions)?;
        if lc.obs_norm.is_some() {
            let (next, fin) = (lc.prep(st.obs), lc.prep(st.final_obs));
            let st_n = Step {
                obs: &next,
                reward: st.reward,
                terminated: st.terminated,
                truncated: st.truncated,
                final_obs: &fin,
            };
            record(be, &mut self.replay, &st8.obs, &actions, &st_n)?;
            st8.obs = next;
        } else {
            record(be, &mut self.replay, &st8.obs, &actions, &st)?;
            st8.obs.copy_from_slice(st.obs);
        }
        for e in self.env.finished_episodes() {
            st8.recent.push((e.ret, e.len));
            self.agent.episode_ended(e.env);
        }
        st8.step += n as u64;
        let step = st8.step;
        if st8.refill_to > 0 && self.replay.filled >= st8.refill_to.min(lc.buffer_size) {
            st8.refill_to = 0;
        }
        if step >= lc.learning_starts && st8.refill_to == 0 {
            st8.updates_due += lc.utd * n as f64;
        }
        if (step / n as u64).is_multiple_of(lc.train_every) {
            while st8.updates_due >= 1.0 {
                self.replay.sample(be, lc.seed, &mut self.batch)?;
                self.agent.update(be, &self.batch)?;
                st8.updates_due -= 1.0;
            }
        }
        Ok(())
    }

    fn log_due(&mut self, last: bool) -> bool {
        let st8 = &mut self.st8;
        if st8.step < st8.next_log && !last {
            return false;
        }
        // The forced last line leaves the schedule alone, so that a run extended with
        // `resume --steps` logs where an uninterrupted longer run would.
        while st8.next_log <= st8.step {
            st8.next_log += self.lc.log_interval;
        }
        true
    }

    fn diagnostics(&mut self, be: &B) -> Result<Metrics> {
        Ok(if self.agent.updates() > 0 { self.agent.diagnostics(be)?.values } else { Vec::new() })
    }

    fn updates(&self) -> Option<u64> {
        Some(self.agent.updates())
    }

    fn line_metrics(&mut self, _be: &B, _last: bool, m: &mut Metrics) -> Result<()> {
        let recent = &mut self.st8.recent;
        if !recent.is_empty() {
            let k = recent.len() as f64;
            m.push(("episode_return", recent.iter().map(|e| e.0).sum::<f64>() / k));
            m.push(("episode_length", recent.iter().map(|e| e.1 as f64).sum::<f64>() / k));
            m.push(("episodes", k));
            recent.clear();
        }
        Ok(())
    }

    fn save(&self, be: &B, snap: &mut Snapshot, replay: bool) -> Result<()> {
        self.agent.save(be, snap)?;
        self.env.save_state(snap, "env")?;
        self.st8.save(snap);
        self.replay.save(be, snap, replay)
    }

    fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        let lc = self.lc;
        self.agent.load(be, snap)?;
        self.env.load_state(snap, "env")?;
        self.st8.load(snap)?;
        if !self.replay.load(be, snap)? {
            self.st8.refill_to = lc.learning_starts.max(lc.batch_size as u64) as usize;
            eprintln!(
                "swarmrl: the checkpoint has no replay buffer; refilling {} transitions before updating again (not an exact continuation)",
                self.st8.refill_to.min(lc.buffer_size)
            );
        }
        Ok(())
    }

    fn nan_hint(&self) -> &'static str {
        " (lower the learning rate or check the rewards)"
    }
}
