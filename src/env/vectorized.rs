//! A single-env trait, [`Env`], and [`Vectorized`], which turns N of them into a [`VecEnv`]:
//! action checking and clipping, domain randomisation, observation noise, action latency, the
//! time limit, auto-reset and episode statistics live here once, so an env only writes its
//! dynamics.

use rayon::prelude::*;

use super::randomize::{DelayLine, Randomization, Sample};
use super::{BodyShape, BoxSpace, EpisodeEnd, Step, VecEnv};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng::{stream, Stream};

/// One environment: its dynamics and reward, nothing else.
///
/// `Vectorized` clips actions to `action_space` before `step` sees them, truncates after
/// `max_episode_steps`, and resets on `terminated`; an `Env` only reports a true terminal state.
pub trait Env {
    fn observation_space(&self) -> BoxSpace;
    fn action_space(&self) -> BoxSpace;
    fn obs_dim(&self) -> usize {
        self.observation_space().dim()
    }
    fn act_dim(&self) -> usize {
        self.action_space().dim()
    }
    /// The time limit (Gymnasium's `TimeLimit` wrapper): the episode is truncated after this
    /// many steps.
    fn max_episode_steps(&self) -> u32;
    /// Applies one episode's randomised physical parameters; called just before `reset`. Envs
    /// that randomise nothing keep the default, which ignores them.
    fn set_params(&mut self, _params: &Sample) {}
    /// Starts a new episode drawn from `rng` and writes its first observation into `obs`.
    fn reset(&mut self, rng: &mut Stream, obs: &mut [f32]);
    /// Applies `action` (already clipped to the action space), writes the next observation into
    /// `obs` and returns `(reward, terminated)`.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool);
    /// Whether one step costs enough (a physics world, say) that stepping envs on rayon's pool
    /// pays for the scheduling. Cheap closed-form envs keep the default, `false`.
    fn heavy(&self) -> bool {
        false
    }
    /// The primitives that make up the env now, for rendering.
    fn bodies(&self) -> Vec<BodyShape> {
        Vec::new()
    }
    /// The env's whole dynamic state as numbers, where it has one (a physics world's
    /// generalised coordinates and velocities), so that a checkpoint stores it directly. Envs
    /// without one keep the default, and `Vectorized` checkpoints them by replaying the
    /// episode's actions instead.
    fn physics_state(&self) -> Option<Vec<f64>> {
        None
    }
    /// Restores what [`Env::physics_state`] returned, after the episode's parameters are set.
    /// Returns false if `state` does not fit this env.
    fn set_physics_state(&mut self, _state: &[f64]) -> bool {
        false
    }
}

/// Checks one step's actions: the count, and that none is NaN. `±inf` is allowed and clips to
/// the bounds.
pub(crate) fn check_actions(
    name: &str,
    actions: &[f32],
    num_envs: usize,
    act_dim: usize,
) -> Result<()> {
    if actions.len() != num_envs * act_dim {
        return Err(Error::Env(format!(
            "{name}: expected {} actions ({num_envs} envs × {act_dim}), got {}",
            num_envs * act_dim,
            actions.len()
        )));
    }
    if let Some(k) = actions.iter().position(|a| a.is_nan()) {
        return Err(Error::Env(format!(
            "{name}: action {} of env {} is NaN",
            k % act_dim,
            k / act_dim
        )));
    }
    Ok(())
}

/// Adds N(0, std²) to every component of `obs`, drawing from `rng`.
#[inline]
pub(crate) fn add_obs_noise(obs: &mut [f32], std: f32, rng: &mut Stream) {
    if std > 0.0 {
        for x in obs.iter_mut() {
            *x += std * rng.normal();
        }
    }
}

/// One env of a [`Vectorized`] and everything kept per env.
struct Slot<E> {
    env: E,
    /// `(seed, ENV_RESET + i)`: the initial states and randomised parameters.
    reset_rng: Stream,
    /// `(seed, ENV_NOISE + i)`: observation noise.
    noise_rng: Stream,
    params: Sample,
    delay: DelayLine,
    /// Scratch for the clipped, delayed action.
    action: Vec<f32>,
    ret: f64,
    len: u32,
    /// Set by the step that ended an episode, gathered afterwards.
    ended: Option<EpisodeEnd>,
    /// `reset_rng` as the current episode began (the episode's parameters and, with the
    /// actions applied since, the state of an env that has no `physics_state`).
    episode_rng: Stream,
    /// Whether the env is checkpointed by replaying `history` (it has no `physics_state`).
    replay: bool,
    /// The actions applied this episode; kept only where `replay` is set.
    history: Vec<f32>,
}

/// One env's saved counters, action history, delay line and physics state (where it has one).
type Saved<'a> = (&'a [u64], &'a [f32], &'a [f32], Option<&'a [f64]>);

/// N copies of one [`Env`] as a [`VecEnv`].
pub struct Vectorized<E> {
    name: String,
    slots: Vec<Slot<E>>,
    randomization: Randomization,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    obs_dim: usize,
    act_dim: usize,
    max_steps: u32,
    parallel: bool,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    finished: Vec<EpisodeEnd>,
}

impl<E: Env + Send> Vectorized<E> {
    /// Vectorises `num_envs` envs made by `make_env(i)`, and resets them with `seed`.
    pub fn new(
        name: &str,
        num_envs: usize,
        seed: u64,
        randomization: Randomization,
        mut make_env: impl FnMut(usize) -> E,
    ) -> Result<Self> {
        randomization.validate()?;
        if num_envs == 0 {
            return Err(Error::Config(format!("{name}: num_envs must be at least 1")));
        }
        let slots: Vec<Slot<E>> = (0..num_envs)
            .map(|i| {
                let env = make_env(i);
                let act_dim = env.act_dim();
                let replay = env.physics_state().is_none();
                Slot {
                    env,
                    replay,
                    reset_rng: Stream::new(seed, 0),
                    noise_rng: Stream::new(seed, 0),
                    params: Sample::NOMINAL,
                    delay: DelayLine::new(act_dim),
                    action: vec![0.0; act_dim],
                    ret: 0.0,
                    len: 0,
                    ended: None,
                    episode_rng: Stream::new(seed, 0),
                    history: Vec::new(),
                }
            })
            .collect();
        let first = &slots[0].env;
        let (observation_space, action_space) = (first.observation_space(), first.action_space());
        let (obs_dim, act_dim) = (observation_space.dim(), action_space.dim());
        let max_steps = first.max_episode_steps();
        let parallel = first.heavy() && num_envs > 1;
        let mut v = Vectorized {
            name: name.to_string(),
            slots,
            randomization,
            observation_space,
            action_space,
            obs_dim,
            act_dim,
            max_steps,
            parallel,
            obs: vec![0.0; num_envs * obs_dim],
            final_obs: vec![0.0; num_envs * obs_dim],
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            finished: Vec::new(),
        };
        v.reset(seed);
        Ok(v)
    }

    /// The env `i`, for inspection (tests, rendering).
    pub fn env(&self, i: usize) -> &E {
        &self.slots[i].env
    }

    /// The parameters env `i` runs its current episode with.
    pub fn params(&self, i: usize) -> &Sample {
        &self.slots[i].params
    }
}

/// Starts a new episode in `slot`: new parameters, new state, empty delay line.
fn begin_episode<E: Env>(slot: &mut Slot<E>, randomization: &Randomization, obs: &mut [f32]) {
    slot.episode_rng = slot.reset_rng;
    slot.history.clear();
    slot.params = randomization.sample(&mut slot.reset_rng);
    slot.env.set_params(&slot.params);
    slot.env.reset(&mut slot.reset_rng, obs);
    add_obs_noise(obs, slot.params.obs_noise_std, &mut slot.noise_rng);
    slot.delay.reset(slot.params.latency);
    slot.ret = 0.0;
    slot.len = 0;
}

/// Steps one env; the per-env body of `VecEnv::step`.
#[allow(clippy::too_many_arguments)]
fn step_one<E: Env>(
    index: usize,
    slot: &mut Slot<E>,
    space: &BoxSpace,
    randomization: &Randomization,
    max_steps: u32,
    action: &[f32],
    obs: &mut [f32],
    final_obs: &mut [f32],
    reward: &mut f32,
    terminated: &mut bool,
    truncated: &mut bool,
) {
    for (k, a) in slot.action.iter_mut().enumerate() {
        *a = action[k].clamp(space.low[k], space.high[k]);
    }
    slot.delay.push(&mut slot.action);
    if slot.replay {
        slot.history.extend_from_slice(&slot.action);
    }
    let (r, term) = slot.env.step(&slot.action, obs);
    add_obs_noise(obs, slot.params.obs_noise_std, &mut slot.noise_rng);
    slot.ret += r as f64;
    slot.len += 1;
    // A terminal state on the last allowed step is a termination, not a truncation.
    let trunc = !term && slot.len >= max_steps;
    *reward = r;
    *terminated = term;
    *truncated = trunc;
    final_obs.copy_from_slice(obs);
    if term || trunc {
        slot.ended = Some(EpisodeEnd { env: index, ret: slot.ret, len: slot.len });
        begin_episode(slot, randomization, obs);
    }
}

impl<E: Env + Send> VecEnv for Vectorized<E> {
    fn name(&self) -> &str {
        &self.name
    }
    fn num_envs(&self) -> usize {
        self.slots.len()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn max_episode_steps(&self) -> u32 {
        self.max_steps
    }

    fn set_episode_steps(&mut self, steps: &[u32]) -> Result<()> {
        super::check_episode_steps(&self.name, steps, self.slots.len(), self.max_steps)?;
        // A replayed checkpoint holds one action per step of the episode.
        if self.slots.iter().any(|s| s.replay) {
            return Err(Error::Env(format!(
                "{}: an env without a physics state cannot start part-way into an episode",
                self.name
            )));
        }
        for (slot, &k) in self.slots.iter_mut().zip(steps) {
            slot.len = k;
        }
        Ok(())
    }

    fn reset(&mut self, seed: u64) -> &[f32] {
        let (d, randomization) = (self.obs_dim, &self.randomization);
        for (i, (slot, obs)) in self.slots.iter_mut().zip(self.obs.chunks_mut(d)).enumerate() {
            slot.reset_rng = Stream::new(seed, stream::ENV_RESET + i as u32);
            slot.noise_rng = Stream::new(seed, stream::ENV_NOISE + i as u32);
            begin_episode(slot, randomization, obs);
        }
        self.final_obs.copy_from_slice(&self.obs);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.reward.fill(0.0);
        self.finished.clear();
        &self.obs
    }

    fn step(&mut self, actions: &[f32]) -> Result<Step<'_>> {
        check_actions(&self.name, actions, self.slots.len(), self.act_dim)?;
        let (d, a) = (self.obs_dim, self.act_dim);
        let (space, randomization, max_steps) =
            (&self.action_space, &self.randomization, self.max_steps);
        let body = |(i, (slot, act, obs, fin, r, te, tr))| {
            step_one(i, slot, space, randomization, max_steps, act, obs, fin, r, te, tr)
        };
        if self.parallel {
            crate::backend::awake::keep_awake();
            (
                self.slots.par_iter_mut(),
                actions.par_chunks(a),
                self.obs.par_chunks_mut(d),
                self.final_obs.par_chunks_mut(d),
                self.reward.par_iter_mut(),
                self.terminated.par_iter_mut(),
                self.truncated.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_max_len(1)
                .for_each(body);
        } else {
            // The same walk on this thread: cheap envs lose more to scheduling than they gain.
            let zipped = self
                .slots
                .iter_mut()
                .zip(actions.chunks(a))
                .zip(self.obs.chunks_mut(d))
                .zip(self.final_obs.chunks_mut(d))
                .zip(self.reward.iter_mut())
                .zip(self.terminated.iter_mut())
                .zip(self.truncated.iter_mut());
            for (i, ((((((slot, act), o), f), r), te), tr)) in zipped.enumerate() {
                body((i, (slot, act, o, f, r, te, tr)));
            }
        }
        self.finished.clear();
        self.finished.extend(self.slots.iter_mut().filter_map(|s| s.ended.take()));
        Ok(Step {
            obs: &self.obs,
            reward: &self.reward,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_obs: &self.final_obs,
        })
    }

    fn finished_episodes(&self) -> &[EpisodeEnd] {
        &self.finished
    }

    fn save_state(&self, snap: &mut Snapshot, p: &str) -> Result<()> {
        let mut counters = Vec::with_capacity(self.slots.len() * 9);
        for s in &self.slots {
            counters.extend(s.episode_rng.to_words());
            counters.extend(s.reset_rng.to_words());
            counters.extend(s.noise_rng.to_words());
            counters.extend([s.len as u64, s.delay.latency as u64, s.delay.head as u64]);
        }
        snap.put_u64s(format!("{p}.counters"), counters);
        snap.put_f64(format!("{p}.ret"), self.slots.iter().map(|s| s.ret).collect());
        for (i, s) in self.slots.iter().enumerate() {
            match s.env.physics_state() {
                Some(state) => snap.put_f64(format!("{p}.{i}.state"), state),
                None => snap.put_f32(format!("{p}.{i}.history"), s.history.clone()),
            }
            snap.put_f32(format!("{p}.{i}.delay"), s.delay.buffer.clone());
        }
        snap.put_f32(format!("{p}.obs"), self.obs.clone());
        Ok(())
    }

    fn load_state(&mut self, snap: &Snapshot, p: &str) -> Result<Vec<f32>> {
        let n = self.slots.len();
        let (d, a) = (self.obs_dim, self.act_dim);
        let counters = snap.u64s(&format!("{p}.counters"), 9 * n)?;
        let ret = snap.f64(&format!("{p}.ret"), n)?;
        let unpack = |v: &[u64]| Stream::from_words([v[0], v[1]]);
        let mut saved = Vec::with_capacity(n);
        for i in 0..n {
            let c = &counters[9 * i..9 * i + 9];
            let state_key = format!("{p}.{i}.state");
            let state =
                if snap.contains(&state_key) { Some(snap.f64_any(&state_key)?) } else { None };
            let history: &[f32] = match state {
                Some(_) => &[],
                None => snap.f32_any(&format!("{p}.{i}.history"))?,
            };
            if state.is_none() && history.len() != c[6] as usize * a {
                return Err(snap.error(format!(
                    "env {i} has {} history values for an episode of {} steps",
                    history.len(),
                    c[6]
                )));
            }
            if c[7] > crate::env::randomize::MAX_LATENCY as u64 || (c[7] > 0 && c[8] >= c[7]) {
                return Err(snap.error(format!("env {i}'s action delay line is out of range")));
            }
            let delay = snap.f32(&format!("{p}.{i}.delay"), c[7] as usize * a)?;
            saved.push((c, history, delay, state));
        }
        let randomization = &self.randomization;
        // Rebuild each env from the stream its episode began with (its parameters), then
        // restore its physics state directly or replay its episode's actions.
        let rebuild = |(slot, (c, history, delay, state)): (&mut Slot<E>, &Saved)| -> bool {
            let mut scratch = vec![0.0; d];
            slot.reset_rng = unpack(&c[0..2]);
            begin_episode(slot, randomization, &mut scratch);
            match state {
                Some(state) => {
                    if !slot.env.set_physics_state(state) {
                        return false;
                    }
                }
                None => {
                    for action in history.chunks(a) {
                        slot.env.step(action, &mut scratch);
                    }
                }
            }
            slot.history = history.to_vec();
            slot.reset_rng = unpack(&c[2..4]);
            slot.noise_rng = unpack(&c[4..6]);
            slot.len = c[6] as u32;
            slot.delay.latency = c[7] as usize;
            slot.delay.head = c[8] as usize;
            slot.delay.buffer = delay.to_vec();
            slot.ended = None;
            true
        };
        let restored: Vec<bool> = if self.parallel {
            self.slots.par_iter_mut().zip(saved.par_iter()).map(rebuild).collect()
        } else {
            self.slots.iter_mut().zip(saved.iter()).map(rebuild).collect()
        };
        if let Some(i) = restored.iter().position(|ok| !ok) {
            return Err(
                snap.error(format!("env {i}'s physics state does not fit env '{}'", self.name))
            );
        }
        for (slot, &r) in self.slots.iter_mut().zip(ret) {
            slot.ret = r;
        }
        self.obs.copy_from_slice(snap.f32(&format!("{p}.obs"), n * d)?);
        self.final_obs.copy_from_slice(&self.obs);
        self.finished.clear();
        Ok(self.obs.clone())
    }

    fn bodies(&self, env: usize) -> Vec<BodyShape> {
        self.slots.get(env).map(|s| s.env.bodies()).unwrap_or_default()
    }
}
