//! The off-policy iteration on envs resident on the device: thousands of worlds stepped where
//! the networks are, each vector step's transitions copied into the device replay ring, and
//! nothing read back between two log lines. It is [`OffPolicyLearner`]'s loop, draw for draw:
//! the same uniform warm-up, the same exploration noise, the same replay rows and batches, so
//! on the CPU backend (where a host env is resident through `HostEnv`) the two train the same
//! weights, and a GPU run is tested against either.
//!
//! FastTD3 (Seo et al. 2025, "FastTD3: Simple, Fast, and Capable Reinforcement Learning for
//! Humanoid Control", github.com/younggyoseo/FastTD3) and FastSAC (Seo et al. 2025, "Learning
//! Sim-to-Real Humanoid Locomotion in 15 Minutes", arXiv:2512.01996) train TD3 and SAC this
//! way: 1024–4096 parallel envs, a replay held on the GPU, batches of 8192–32768, and a few
//! updates per vector step (FastTD3: 2, FastSAC: 8). The settings here are theirs to choose in
//! `[sac]` and `[td3]`: `run.num_envs`, `batch_size`, and `utd` (updates per env step, so
//! FastTD3's 2 updates per vector step of 1024 envs is `utd = 2/1024`). What swarmrl does not
//! take from them: their distributional C51 critics, n-step returns, per-env noise scales,
//! AdamW with weight decay, and bf16 autocast; its critics are the scalar ones of the papers
//! the algorithms come from.
//!
//! [`OffPolicyLearner`]: super::offpolicy::OffPolicyLearner

use super::offpolicy::{log_due, CurvePoint, Evaluations, LoopConfig};
use super::replay::{Batch, DeviceTransitions, Replay};
use super::{Agent, Learner, Metrics};
use crate::backend::{view, Backend, View};
use crate::checkpoint::Snapshot;
use crate::env::DeviceEnv;
use crate::error::{Error, Result};
use crate::rng::{stream, Stream};

/// Values a vector step adds to the episode report: Σ return and Σ length of the episodes it
/// ended, and how many ended by termination and by truncation.
const REPORT: usize = 4;

/// An off-policy agent on a [`DeviceEnv`], one vector step per iteration.
pub struct ResidentLearner<'a, B: Backend> {
    agent: &'a mut dyn Agent<B>,
    env: &'a mut dyn DeviceEnv<B>,
    lc: &'a LoopConfig,
    replay: Replay<B>,
    batch: Batch<B>,
    /// s of the step being taken: the env's observations before it steps.
    obs: B::Buffer,
    /// The uniform warm-up actions, drawn on the host from the run's warm-up stream.
    warmup_actions: B::Buffer,
    /// `REPORT` values per vector step since they were last read.
    report: B::Buffer,
    slots: usize,
    used: usize,
    /// Σ return, Σ length and the episode count read back since the last log line.
    recent: [f64; 3],
    step: u64,
    next_log: u64,
    updates_due: f64,
    /// Set when a checkpoint came without its replay buffer: no updates until it refills.
    refill_to: usize,
    warmup: Stream,
    evals: Evaluations<B>,
}

impl<'a, B: Backend> ResidentLearner<'a, B> {
    /// Resets `env` with `lc.seed`. Frozen observation normalisers and prior data belong to
    /// the fine-tune, which runs on host envs.
    pub fn new(
        be: &B,
        agent: &'a mut dyn Agent<B>,
        env: &'a mut dyn DeviceEnv<B>,
        lc: &'a LoopConfig,
    ) -> Result<Self> {
        lc.validate()?;
        if lc.obs_norm.is_some() {
            return Err(Error::Config(
                "an observation normaliser is not supported on envs resident on the device".into(),
            ));
        }
        if lc.action_noise > 0.0 {
            return Err(Error::Config(
                "action noise is not supported on envs resident on the device".into(),
            ));
        }
        if lc.returns_gamma.is_some() {
            return Err(Error::Config(
                "returns to go (a calibrated conservative term) are not kept on envs resident on \
                 the device"
                    .into(),
            ));
        }
        let n = env.num_envs();
        let (od, ad) = (env.observation_space().dim(), env.action_space().dim());
        env.reset(be, lc.seed)?;
        // Room for the vector steps between two log lines; more are folded in on the way.
        let slots = (lc.log_interval.div_ceil(n as u64) as usize).clamp(1, 4096);
        Ok(ResidentLearner {
            replay: Replay::new(be, lc.buffer_size, od, ad)?,
            batch: Batch::new(be, lc.batch_size, od, ad)?,
            obs: be.zeros(n * od)?,
            warmup_actions: be.zeros(n * ad)?,
            report: be.zeros(slots * REPORT)?,
            slots,
            used: 0,
            recent: [0.0; 3],
            step: 0,
            next_log: lc.log_interval,
            updates_due: 0.0,
            refill_to: 0,
            warmup: Stream::new(lc.seed, stream::EXPLORE + 1),
            evals: Evaluations::new(be, lc, od)?,
            agent,
            env,
            lc,
        })
    }

    /// The evaluations so far: (env step, mean return, std).
    pub fn curve(&self) -> &[CurvePoint] {
        &self.evals.curve
    }

    /// Σ return, Σ length and the count of the episodes ended since the last log line,
    /// with the report's unread slots added.
    fn episodes(&self, be: &B) -> Result<[f64; 3]> {
        let mut r = self.recent;
        if self.used > 0 {
            let v = be.read(View::new(&self.report, 0, self.used * REPORT))?;
            for s in v.chunks(REPORT) {
                r[0] += s[0] as f64;
                r[1] += s[1] as f64;
                r[2] += (s[2] + s[3]) as f64;
            }
        }
        Ok(r)
    }

    fn fold_report(&mut self, be: &B) -> Result<()> {
        self.recent = self.episodes(be)?;
        self.used = 0;
        Ok(())
    }
}

impl<B: Backend> Learner<B> for ResidentLearner<'_, B> {
    fn step(&self) -> u64 {
        self.step
    }

    fn iterate(&mut self, be: &B) -> Result<()> {
        if self.step == 0 {
            self.evals.due(be, &mut *self.agent, self.lc, 0, false)?;
        }
        if self.used == self.slots {
            self.fold_report(be)?;
        }
        let lc = self.lc;
        let n = self.env.num_envs();
        let (od, ad) = (self.env.observation_space().dim(), self.env.action_space().dim());
        be.copy(self.env.obs(), view(&self.obs, n * od))?;
        let actions = if self.step < lc.learning_starts && !lc.warmup_with_policy {
            let u: Vec<f32> = (0..n * ad).map(|_| self.warmup.uniform(-1.0, 1.0)).collect();
            be.write(view(&self.warmup_actions, n * ad), &u)?;
            view(&self.warmup_actions, n * ad)
        } else {
            self.agent.act_on_device(be, view(&self.obs, n * od), n)?
        };
        self.env.step(be, actions)?;
        // s′ is the final observation and only a termination stops the bootstrap, so
        // truncated episodes bootstrap through their last state.
        let env = &*self.env;
        let t = DeviceTransitions {
            obs: view(&self.obs, n * od),
            act: actions,
            reward: env.reward(),
            terminated: env.terminated(),
            next_obs: env.final_obs(),
        };
        self.replay.push_views(be, n, t)?;
        let at = self.used * REPORT;
        be.column_sums(env.episode_end(), n, 2, 1.0, View::new(&self.report, at, 2))?;
        be.column_sums(env.terminated(), n, 1, 1.0, View::new(&self.report, at + 2, 1))?;
        be.column_sums(env.truncated(), n, 1, 1.0, View::new(&self.report, at + 3, 1))?;
        self.used += 1;
        self.step += n as u64;
        if self.refill_to > 0 && self.replay.filled >= self.refill_to.min(lc.buffer_size) {
            self.refill_to = 0;
        }
        if self.step >= lc.learning_starts && self.refill_to == 0 {
            self.updates_due += lc.utd * n as f64;
        }
        if (self.step / n as u64).is_multiple_of(lc.train_every) {
            while self.updates_due >= 1.0 {
                self.replay.sample(be, lc.seed, &mut self.batch)?;
                self.agent.update(be, &self.batch)?;
                self.updates_due -= 1.0;
            }
        }
        self.evals.due(be, &mut *self.agent, lc, self.step, self.step >= lc.steps)
    }

    fn log_due(&mut self, last: bool) -> bool {
        log_due(self.step, &mut self.next_log, self.lc.log_interval, last)
    }

    fn diagnostics(&mut self, be: &B) -> Result<Metrics> {
        Ok(if self.agent.updates() > 0 { self.agent.diagnostics(be)?.values } else { Vec::new() })
    }

    fn updates(&self) -> Option<u64> {
        Some(self.agent.updates())
    }

    fn line_metrics(&mut self, be: &B, _last: bool, m: &mut Metrics) -> Result<()> {
        self.fold_report(be)?;
        let [ret, len, k] = self.recent;
        if k > 0.0 {
            m.push(("episode_return", ret / k));
            m.push(("episode_length", len / k));
            m.push(("episodes", k));
        }
        self.recent = [0.0; 3];
        if let Some(e) = self.evals.take_fresh() {
            m.push(("eval_return", e));
        }
        Ok(())
    }

    fn save(&self, be: &B, snap: &mut Snapshot, replay: bool) -> Result<()> {
        self.agent.save(be, snap)?;
        self.env.save_state(be, snap, "env")?;
        snap.put_u64s("loop.counters", vec![self.step, self.next_log, self.refill_to as u64]);
        snap.put_float("loop.updates_due", self.updates_due);
        // The host loop's keys, so that either loop resumes the other's checkpoint: the
        // episodes since the last log line as k copies of their mean, and the observations
        // to act on next.
        let [ret, len, k] = self.episodes(be)?;
        let k = k as usize;
        let mean = |x: f64| if k > 0 { x / k as f64 } else { 0.0 };
        snap.put_f64("loop.recent_return", vec![mean(ret); k]);
        snap.put_u64s("loop.recent_length", vec![mean(len).round() as u64; k]);
        snap.put_stream("loop.warmup", &self.warmup);
        snap.put_f32("loop.obs", be.read(self.env.obs())?);
        self.evals.save(snap);
        self.replay.save(be, snap, replay)
    }

    fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        self.agent.load(be, snap)?;
        self.env.load_state(be, snap, "env")?;
        let c = snap.u64s("loop.counters", 3)?;
        (self.step, self.next_log, self.refill_to) = (c[0], c[1], c[2] as usize);
        self.updates_due = snap.float("loop.updates_due")?;
        let rets = snap.f64_any("loop.recent_return")?;
        let lens = snap.u64s("loop.recent_length", rets.len())?;
        let len = lens.iter().map(|&l| l as f64).sum::<f64>();
        self.recent = [rets.iter().sum::<f64>(), len, rets.len() as f64];
        self.used = 0;
        self.warmup = snap.stream("loop.warmup")?;
        self.evals.load(snap)?;
        if !self.replay.load(be, snap)? {
            let lc = self.lc;
            self.refill_to = lc.learning_starts.max(lc.batch_size as u64) as usize;
            eprintln!(
                "swarmrl: the checkpoint has no replay buffer; refilling {} transitions before updating again (not an exact continuation)",
                self.refill_to.min(lc.buffer_size)
            );
        }
        Ok(())
    }

    fn nan_hint(&self) -> &'static str {
        " (lower the learning rate or check the rewards)"
    }
}
