//! The iteration every off-policy algorithm runs: act in N envs, store the transitions, and
//! once `learning_starts` env steps are in the buffer, take `utd` gradient updates per env step,
//! in one phase every `train_every` vector steps (SB3's `train_freq` and `gradient_steps`).
//! Before `learning_starts`, actions are uniform in the action box (SB3's warm-up).
//!
//! A learner may also hold prior data, a second buffer that a share of every batch is drawn
//! from (RLPD's symmetric sampling, Ball et al. 2023), and evaluate its deterministic policy
//! every so many steps on an env of its own, which leaves training's random streams alone.

use super::normalizer::Normalizer;
use super::replay::{Batch, Replay};
use super::{scale_actions, Agent, Learner, Metrics};
use crate::backend::{Backend, View};
use crate::checkpoint::Snapshot;
use crate::env::{evaluate, BoxSpace, EvalResult, Randomization, Step, VecEnv};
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
    /// The share of every batch drawn from the prior data, when the learner has some.
    pub prior_fraction: f64,
    /// The std of Gaussian noise added to the agent's squashed actions before they are sent
    /// and stored (then clipped to [−1, 1]); 0 sends the policy's own samples.
    pub action_noise: f32,
    /// Deterministic evaluations during training, if any.
    pub eval: Option<EvalPlan>,
    /// Keep each replay row's return to go with this discount ([`Replay::with_returns`]).
    pub returns_gamma: Option<f32>,
}

/// Where and how often a learner evaluates its deterministic policy while it trains.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalPlan {
    /// Env steps between two evaluations; the first is at step 0 and the last at the end.
    pub every: u64,
    pub episodes: usize,
    pub env: String,
    pub randomization: Randomization,
    pub seed: u64,
}

/// One point of an evaluation curve: the env step and the evaluation's mean and std.
pub type CurvePoint = (u64, f64, f64);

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
        noise_std("the action noise", self.action_noise)?;
        if !(0.0..=1.0).contains(&self.prior_fraction) {
            return Err(Error::Config(format!(
                "the prior data's share of a batch must be in [0, 1], got {}",
                self.prior_fraction
            )));
        }
        if let Some(e) = &self.eval {
            if e.every == 0 || e.episodes == 0 {
                return Err(Error::Config(
                    "evaluations during training need a positive interval and episode count".into(),
                ));
            }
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
    replay.push(be, obs, actions, st.reward, &terminated, st.final_obs)?;
    if replay.returns.is_some() {
        let ended: Vec<bool> =
            st.terminated.iter().zip(st.truncated).map(|(&t, &u)| t || u).collect();
        replay.note_returns(be, st.reward, &ended)?;
    }
    Ok(())
}

/// `std` as an action noise's std: finite and at least 0.
fn noise_std(what: &str, std: f32) -> Result<()> {
    if std >= 0.0 && std.is_finite() {
        return Ok(());
    }
    Err(Error::Config(format!("{what} must be a finite std of at least 0, got {std}")))
}

/// Adds N(0, `std`²) noise from `stream` to every action and clips it to [−1, 1]; a `std` of 0
/// draws nothing.
pub fn add_action_noise(actions: &mut [f32], std: f32, stream: &mut Stream) {
    if std > 0.0 {
        actions.iter_mut().for_each(|a| *a = (*a + std * stream.normal()).clamp(-1.0, 1.0));
    }
}

/// Collects `steps` transitions (at least; whole vector steps) with the agent's stochastic
/// policy in `env` into a new buffer of that many rows: the prior data of a fine-tune, drawn in
/// simulation. The first `random_envs` envs act uniformly at random instead, so that the data
/// covers actions the policy would not take; the others' actions get `action_noise` (see
/// [`LoopConfig::action_noise`]). Observations pass through `norm` first, as the learner's do.
/// With `returns_gamma`, the buffer keeps its rows' returns to go.
#[allow(clippy::too_many_arguments)]
pub fn collect<B: Backend>(
    be: &B,
    agent: &mut dyn Agent<B>,
    env: &mut dyn VecEnv,
    steps: u64,
    seed: u64,
    norm: Option<&Normalizer>,
    random_envs: usize,
    action_noise: f32,
    returns_gamma: Option<f32>,
) -> Result<Replay<B>> {
    noise_std("the sim data's action noise", action_noise)?;
    let n = env.num_envs();
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    let rows = (steps as usize).div_ceil(n) * n;
    let mut prior = Replay::new(be, rows, obs_dim, space.dim())?;
    if let Some(gamma) = returns_gamma {
        prior = prior.with_returns(be, gamma)?;
    }
    let first = env.reset(seed).to_vec();
    let mut obs = norm.map_or(first.clone(), |m| m.normalize(&first));
    let obs_buf = be.zeros(n * obs_dim)?;
    let mut uniform = Stream::new(seed, stream::EXPLORE + 2);
    for _ in 0..rows / n {
        be.write(View::new(&obs_buf, 0, n * obs_dim), &obs)?;
        let mut actions = agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, true)?;
        let k = random_envs.min(n) * space.dim();
        actions[..k].iter_mut().for_each(|a| *a = uniform.uniform(-1.0, 1.0));
        add_action_noise(&mut actions[k..], action_noise, &mut uniform);
        let st = env.step(&scale_actions(&actions, &space))?;
        obs = store(be, &mut prior, norm, &obs, &actions, &st)?;
    }
    Ok(prior)
}

/// [`record`]s one vector step with its observations through `norm`, and returns the next
/// observations as the agent sees them.
fn store<B: Backend>(
    be: &B,
    replay: &mut Replay<B>,
    norm: Option<&Normalizer>,
    obs: &[f32],
    actions: &[f32],
    st: &Step,
) -> Result<Vec<f32>> {
    let Some(m) = norm else {
        record(be, replay, obs, actions, st)?;
        return Ok(st.obs.to_vec());
    };
    let (next, fin) = (m.normalize(st.obs), m.normalize(st.final_obs));
    let st_n = Step {
        obs: &next,
        reward: st.reward,
        terminated: st.terminated,
        truncated: st.truncated,
        final_obs: &fin,
    };
    record(be, replay, obs, actions, &st_n)?;
    Ok(next)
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
    /// Prior data a share of each batch is drawn from (`lc.prior_fraction`).
    prior: Option<Replay<B>>,
    evals: Evaluations<B>,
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
        let mut replay = Replay::new(be, lc.buffer_size, obs_dim, act_dim)?;
        if let Some(gamma) = lc.returns_gamma {
            replay = replay.with_returns(be, gamma)?;
        }
        Ok(OffPolicyLearner {
            replay,
            batch: Batch::new(be, lc.batch_size, obs_dim, act_dim)?,
            obs_buf: be.zeros(n * obs_dim)?,
            prior: None,
            evals: Evaluations::new(be, lc, obs_dim)?,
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

impl<B: Backend> OffPolicyLearner<'_, B> {
    /// Gives the learner prior data (transitions in the agent's own observation space) that
    /// `lc.prior_fraction` of every batch is drawn from.
    pub fn set_prior(&mut self, prior: Replay<B>) -> Result<()> {
        if prior.obs_dim != self.replay.obs_dim || prior.act_dim != self.replay.act_dim {
            return Err(Error::Config(format!(
                "the prior data has {} observations and {} actions a row; the env has {} and {}",
                prior.obs_dim, prior.act_dim, self.replay.obs_dim, self.replay.act_dim
            )));
        }
        if prior.returns.is_some() != self.replay.returns.is_some() {
            return Err(Error::Config(
                "the prior data and the replay must both keep returns to go, or neither".into(),
            ));
        }
        self.prior = Some(prior);
        Ok(())
    }

    /// `updates` gradient updates on the prior data alone, before any env step: the agent's
    /// own warm-up decides which networks move (a critic-only warm-up pretrains the critics).
    pub fn pretrain(&mut self, be: &B, updates: u64) -> Result<()> {
        let Some(prior) = self.prior.as_mut() else {
            return Err(Error::Config("pretraining on prior data needs prior data".into()));
        };
        let rows = self.batch.size;
        for _ in 0..updates {
            prior.sample_rows(be, self.lc.seed, stream::PRIOR, &mut self.batch, 0..rows)?;
            self.agent.update(be, &self.batch)?;
        }
        Ok(())
    }

    /// The evaluations so far: (env step, mean return, std).
    pub fn curve(&self) -> &[CurvePoint] {
        &self.evals.curve
    }

    /// One batch: from the replay alone, or split with the prior data.
    fn draw(&mut self, be: &B) -> Result<()> {
        let (lc, rows) = (self.lc, self.batch.size);
        match self.prior.as_mut() {
            Some(prior) if lc.prior_fraction > 0.0 && prior.filled > 0 => {
                let k = ((rows as f64 * lc.prior_fraction).round() as usize).min(rows);
                let batch = &mut self.batch;
                self.replay.sample_rows(be, lc.seed, stream::REPLAY, batch, 0..rows - k)?;
                prior.sample_rows(be, lc.seed, stream::PRIOR, batch, rows - k..rows)
            }
            _ => self.replay.sample(be, lc.seed, &mut self.batch),
        }
    }
}

/// A learner's deterministic evaluations while it trains: the curve so far, the step of the
/// next one, and the latest for the next log line's `eval_return`.
pub(crate) struct Evaluations<B: Backend> {
    pub(crate) curve: Vec<CurvePoint>,
    next: u64,
    fresh: Option<f64>,
    /// The observations of an evaluation batch.
    buf: Option<B::Buffer>,
}

impl<B: Backend> Evaluations<B> {
    pub(crate) fn new(be: &B, lc: &LoopConfig, obs_dim: usize) -> Result<Self> {
        let buf = match &lc.eval {
            Some(e) => Some(be.zeros(e.episodes * obs_dim)?),
            None => None,
        };
        Ok(Evaluations { curve: Vec::new(), next: 0, fresh: None, buf })
    }

    /// Evaluates the deterministic policy at `step` when one is due (always at the last step).
    pub(crate) fn due(
        &mut self,
        be: &B,
        agent: &mut dyn Agent<B>,
        lc: &LoopConfig,
        step: u64,
        last: bool,
    ) -> Result<()> {
        let (Some(plan), Some(buf)) = (&lc.eval, &self.buf) else { return Ok(()) };
        if step < self.next && !(last && self.curve.last().map(|c| c.0) != Some(step)) {
            return Ok(());
        }
        while self.next <= step {
            self.next += plan.every;
        }
        let r = evaluate_into(be, agent, lc, plan, buf)?;
        self.curve.push((step, r.mean, r.std));
        self.fresh = Some(r.mean);
        Ok(())
    }

    /// The evaluation since the last log line, once.
    pub(crate) fn take_fresh(&mut self) -> Option<f64> {
        self.fresh.take()
    }

    pub(crate) fn save(&self, snap: &mut Snapshot) {
        snap.put_u64s("loop.curve_step", self.curve.iter().map(|c| c.0).collect());
        snap.put_f64("loop.curve_mean", self.curve.iter().map(|c| c.1).collect());
        snap.put_f64("loop.curve_std", self.curve.iter().map(|c| c.2).collect());
        snap.put_u64s("loop.next_eval", vec![self.next]);
    }

    pub(crate) fn load(&mut self, snap: &Snapshot) -> Result<()> {
        if !snap.contains("loop.curve_step") {
            return Ok(());
        }
        let steps = snap.u64s_any("loop.curve_step")?.to_vec();
        let means = snap.f64_any("loop.curve_mean")?;
        let stds = snap.f64_any("loop.curve_std")?;
        if means.len() != steps.len() || stds.len() != steps.len() {
            return Err(snap.error("its evaluation curve has fields of different lengths"));
        }
        self.curve = (0..steps.len()).map(|i| (steps[i], means[i], stds[i])).collect();
        self.next = snap.u64s("loop.next_eval", 1)?[0];
        Ok(())
    }
}

/// Whether a log line is due at `step`, moving `next` past it; the run's `last` step always
/// has one, and leaves the schedule alone, so that a run extended with `resume --steps` logs
/// where an uninterrupted longer run would.
pub(crate) fn log_due(step: u64, next: &mut u64, interval: u64, last: bool) -> bool {
    if step < *next && !last {
        return false;
    }
    while *next <= step {
        *next += interval;
    }
    true
}

/// Scores the agent's deterministic policy on `plan`'s own envs, with the observations through
/// `lc`'s normaliser as in training, staging them in `buf`.
pub(crate) fn evaluate_into<B: Backend>(
    be: &B,
    agent: &mut dyn Agent<B>,
    lc: &LoopConfig,
    plan: &EvalPlan,
    buf: &B::Buffer,
) -> Result<EvalResult> {
    evaluate(
        &mut |obs: &[f32], n: usize| {
            let o = lc.prep(obs);
            be.write(View::new(buf, 0, o.len()), &o)?;
            agent.act(be, View::new(buf, 0, o.len()), n, false)
        },
        &plan.env,
        plan.episodes,
        plan.seed,
        &plan.randomization,
    )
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
        if self.st8.step == 0 {
            self.evals.due(be, &mut *self.agent, self.lc, 0, false)?;
        }
        let (lc, st8) = (self.lc, &mut self.st8);
        let n = self.env.num_envs();
        let obs_dim = st8.obs.len() / n;
        let act_dim = self.space.dim();
        let actions: Vec<f32> = if st8.step < lc.learning_starts && !lc.warmup_with_policy {
            (0..n * act_dim).map(|_| st8.warmup.uniform(-1.0, 1.0)).collect()
        } else {
            be.write(View::new(&self.obs_buf, 0, n * obs_dim), &st8.obs)?;
            let mut a = self.agent.act(be, View::new(&self.obs_buf, 0, n * obs_dim), n, true)?;
            // The warm-up stream is idle once the agent acts, and a checkpoint holds it.
            add_action_noise(&mut a, lc.action_noise, &mut st8.warmup);
            a
        };
        let env_actions = scale_actions(&actions, &self.space);
        let st = self.env.step(&env_actions)?;
        st8.obs = store(be, &mut self.replay, lc.obs_norm.as_ref(), &st8.obs, &actions, &st)?;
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
            while self.st8.updates_due >= 1.0 {
                self.draw(be)?;
                self.agent.update(be, &self.batch)?;
                self.st8.updates_due -= 1.0;
            }
        }
        self.evals.due(be, &mut *self.agent, lc, step, step >= lc.steps)
    }

    fn log_due(&mut self, last: bool) -> bool {
        log_due(self.st8.step, &mut self.st8.next_log, self.lc.log_interval, last)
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
        if let Some(e) = self.evals.take_fresh() {
            m.push(("eval_return", e));
        }
        Ok(())
    }

    fn save(&self, be: &B, snap: &mut Snapshot, replay: bool) -> Result<()> {
        self.agent.save(be, snap)?;
        self.env.save_state(snap, "env")?;
        self.st8.save(snap);
        self.evals.save(snap);
        if let Some(p) = &self.prior {
            // The prior data is small beside the replay and costly to collect again.
            p.save_as(be, snap, "prior", true)?;
        }
        self.replay.save(be, snap, replay)
    }

    fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        let lc = self.lc;
        self.agent.load(be, snap)?;
        self.env.load_state(snap, "env")?;
        self.st8.load(snap)?;
        self.evals.load(snap)?;
        if let Some(p) = self.prior.as_mut() {
            p.load_as(be, snap, "prior")?;
        }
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
