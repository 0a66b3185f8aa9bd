//! Gymnasium's Pendulum-v1, exactly: swing a pole up and hold it there.
//!
//! Source: `gymnasium/envs/classic_control/pendulum.py` (Gymnasium 1.x). With g = 10 m/s²,
//! m = 1 kg, l = 1 m, dt = 0.05 s:
//!
//! ```text
//! u      = clip(a, -2, 2)
//! reward = -(norm(θ)² + 0.1·θ̇² + 0.001·u²)        norm wraps to [-π, π); state before the step
//! θ̇'     = clip(θ̇ + (3g/(2l)·sin θ + 3/(m l²)·u)·dt, -8, 8)
//! θ'     = θ + θ̇'·dt
//! obs    = [cos θ', sin θ', θ̇']
//! ```
//!
//! Reset draws θ ~ U(-π, π), θ̇ ~ U(-1, 1). Episodes are truncated at 200 steps and never
//! terminate. [`transition`] is the formula in f64, checked row by row against Gymnasium's own
//! transitions (`tests/env_pendulum.rs`); [`PendulumVec`] is the same step on a
//! structure-of-arrays f32 state, written so the compiler vectorises it (the sine and cosine
//! are polynomials, not libm calls) and split into rayon chunks. f32 keeps it within 1e-5 of
//! the reference for |θ| ≤ 3π: the f32 spacing there is 1e-6, and one step adds a few roundings.
//!
//! Domain randomisation: mass scale divides and actuator gain multiplies the torque term;
//! observation noise and latency as in [`crate::env::randomize`]. The reward's `u` is the
//! clipped action actually applied (after the delay), and does not see the gain. Friction and
//! joint damping are ignored.

use rayon::prelude::*;

use super::randomize::{Randomization, Sample, MAX_LATENCY};
use super::vectorized::{add_obs_noise, check_actions};
use super::{BodyShape, BoxSpace, EpisodeEnd, Shape, Step, VecEnv};
use crate::checkpoint::Snapshot;
use crate::error::Result;
use crate::rng::{stream, Stream};

pub const G: f64 = 10.0;
pub const M: f64 = 1.0;
pub const L: f64 = 1.0;
pub const DT: f64 = 0.05;
pub const MAX_SPEED: f64 = 8.0;
pub const MAX_TORQUE: f64 = 2.0;
pub const MAX_EPISODE_STEPS: u32 = 200;
pub const OBS_DIM: usize = 3;
pub const ACT_DIM: usize = 1;

/// Wraps an angle to [-π, π), as Gymnasium's `angle_normalize` (Python's `%` is a floor mod).
#[inline]
pub fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// One step from `(theta, theta_dot)` with `action`, in f64:
/// `(next_theta, next_theta_dot, obs, reward)`, with `obs` rounded to f32 as Gymnasium returns
/// it. Nominal parameters (no randomisation).
pub fn transition(theta: f64, theta_dot: f64, action: f64) -> (f64, f64, [f32; 3], f64) {
    let u = action.clamp(-MAX_TORQUE, MAX_TORQUE);
    let n = angle_normalize(theta);
    let reward = -(n * n + 0.1 * theta_dot * theta_dot + 0.001 * u * u);
    let accel = 3.0 * G / (2.0 * L) * theta.sin() + 3.0 / (M * L * L) * u;
    let next_theta_dot = (theta_dot + accel * DT).clamp(-MAX_SPEED, MAX_SPEED);
    let next_theta = theta + next_theta_dot * DT;
    let obs = [next_theta.cos() as f32, next_theta.sin() as f32, next_theta_dot as f32];
    (next_theta, next_theta_dot, obs, reward)
}

/// `(sin x, cos x)` for x in [-π, π] in f32, branch-free so loops over it vectorise. Reflects
/// into [-π/2, π/2] (sin(π - x) = sin x, cos(π - x) = -cos x), then Taylor to x¹¹ / x¹²,
/// whose truncation error there is below 6e-8; the total error is a few f32 ulps (≤ 3e-7).
#[inline(always)]
pub fn sin_cos_pi(x: f32) -> (f32, f32) {
    use std::f32::consts::{FRAC_PI_2, PI};
    let reflect = x.abs() > FRAC_PI_2;
    let r = if reflect { (PI - x.abs()).copysign(x) } else { x };
    let r2 = r * r;
    let s = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0 + r2 * (-1.0 / 39_916_800.0))))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0 + r2 * (1.0 / 479_001_600.0))))));
    (s, if reflect { -c } else { c })
}

/// `angle_normalize` in f32, branch-free: θ - 2π·floor((θ + π)/2π).
#[inline(always)]
fn angle_normalize_f32(x: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    x - TAU * ((x + PI) * (1.0 / TAU)).floor()
}

/// Per-env constants for the current episode, and the env's streams.
#[derive(Clone, Copy, Debug)]
struct Lane {
    /// 3/(m l²)·gain: the angular acceleration per N·m.
    torque_coef: f32,
    noise_std: f32,
    latency: u8,
    delay_head: u8,
    reset_rng: Stream,
    noise_rng: Stream,
}

/// Envs per rayon task: large enough that scheduling is noise next to the work (~10 µs).
const CHUNK: usize = 2048;

/// N pendulums as one structure of arrays.
pub struct PendulumVec {
    theta: Vec<f32>,
    theta_dot: Vec<f32>,
    steps: Vec<u32>,
    ret: Vec<f64>,
    lanes: Vec<Lane>,
    /// `MAX_LATENCY` delayed actions per env, a ring read at `delay_head`.
    delay: Vec<f32>,
    randomization: Randomization,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    finished: Vec<EpisodeEnd>,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl PendulumVec {
    pub fn new(num_envs: usize, seed: u64, randomization: Randomization) -> Result<Self> {
        randomization.validate()?;
        if num_envs == 0 {
            return Err(crate::Error::Config("pendulum: num_envs must be at least 1".into()));
        }
        let lane = Lane {
            torque_coef: 3.0,
            noise_std: 0.0,
            latency: 0,
            delay_head: 0,
            reset_rng: Stream::new(seed, 0),
            noise_rng: Stream::new(seed, 0),
        };
        let mut env = PendulumVec {
            theta: vec![0.0; num_envs],
            theta_dot: vec![0.0; num_envs],
            steps: vec![0; num_envs],
            ret: vec![0.0; num_envs],
            lanes: vec![lane; num_envs],
            delay: vec![0.0; num_envs * MAX_LATENCY as usize],
            randomization,
            obs: vec![0.0; num_envs * OBS_DIM],
            final_obs: vec![0.0; num_envs * OBS_DIM],
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            finished: Vec::new(),
            observation_space: BoxSpace::new(
                vec![-1.0, -1.0, -MAX_SPEED as f32],
                vec![1.0, 1.0, MAX_SPEED as f32],
            ),
            action_space: BoxSpace::uniform(ACT_DIM, -MAX_TORQUE as f32, MAX_TORQUE as f32),
        };
        env.reset(seed);
        Ok(env)
    }

    /// `(θ, θ̇)` of env `i`.
    pub fn state(&self, i: usize) -> (f32, f32) {
        (self.theta[i], self.theta_dot[i])
    }

    /// Sets env `i`'s state (the reference test replays Gymnasium's transitions this way).
    /// The observation is left as it was until the next step.
    pub fn set_state(&mut self, i: usize, theta: f32, theta_dot: f32) {
        self.theta[i] = theta;
        self.theta_dot[i] = theta_dot;
    }

    /// The steps taken so far in env `i`'s current episode.
    pub fn episode_steps(&self, i: usize) -> u32 {
        self.steps[i]
    }
}

/// One episode's start: its parameters, state and first observation.
pub(crate) struct Episode {
    pub params: Sample,
    /// 3/(m l²)·gain/mass_scale.
    pub torque_coef: f32,
    pub theta: f32,
    pub theta_dot: f32,
    pub obs: [f32; OBS_DIM],
}

/// Draws a new episode from the env's streams: parameters, then θ ~ U(-π, π), θ̇ ~ U(-1, 1),
/// then the first observation's noise.
pub(crate) fn draw_episode(
    randomization: &Randomization,
    reset_rng: &mut Stream,
    noise_rng: &mut Stream,
) -> Episode {
    let params: Sample = randomization.sample(reset_rng);
    let torque_coef = (3.0 / (M * L * L)) as f32 * params.actuator_gain / params.mass_scale;
    let theta = reset_rng.uniform(-std::f32::consts::PI, std::f32::consts::PI);
    let theta_dot = reset_rng.uniform(-1.0, 1.0);
    let (s, c) = sin_cos_pi(theta);
    let mut obs = [c, s, theta_dot];
    add_obs_noise(&mut obs, params.obs_noise_std, noise_rng);
    Episode { params, torque_coef, theta, theta_dot, obs }
}

/// Begins a new episode in one env's lane and arrays.
fn begin_episode(
    randomization: &Randomization,
    lane: &mut Lane,
    delay: &mut [f32],
    theta: &mut f32,
    theta_dot: &mut f32,
    obs: &mut [f32],
) {
    let e = draw_episode(randomization, &mut lane.reset_rng, &mut lane.noise_rng);
    lane.torque_coef = e.torque_coef;
    lane.noise_std = e.params.obs_noise_std;
    lane.latency = e.params.latency as u8;
    lane.delay_head = 0;
    delay.fill(0.0);
    (*theta, *theta_dot) = (e.theta, e.theta_dot);
    obs.copy_from_slice(&e.obs);
}

/// One chunk of envs' worth of arrays.
struct Chunk<'a> {
    first_env: usize,
    theta: &'a mut [f32],
    theta_dot: &'a mut [f32],
    steps: &'a mut [u32],
    ret: &'a mut [f64],
    lanes: &'a mut [Lane],
    delay: &'a mut [f32],
    actions: &'a [f32],
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    reward: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
}

impl Chunk<'_> {
    /// Steps every env of the chunk; returns the episodes that ended.
    fn step(self, randomization: &Randomization, delayed: bool, noisy: bool) -> Vec<EpisodeEnd> {
        const DT32: f32 = DT as f32;
        const GRAVITY_COEF: f32 = (3.0 * G / (2.0 * L)) as f32;
        let n = self.theta.len();
        let lat = MAX_LATENCY as usize;
        // Gather the applied actions (clipped, then delayed) and the torque coefficients out of
        // the per-env lanes, so that the physics pass reads only flat arrays.
        let mut applied = [0.0f32; CHUNK];
        let mut coef = [0.0f32; CHUNK];
        let (applied, coef) = (&mut applied[..n], &mut coef[..n]);
        for i in 0..n {
            let lane = &mut self.lanes[i];
            let mut u = self.actions[i].clamp(-MAX_TORQUE as f32, MAX_TORQUE as f32);
            if delayed && lane.latency > 0 {
                std::mem::swap(&mut self.delay[i * lat + lane.delay_head as usize], &mut u);
                lane.delay_head = (lane.delay_head + 1) % lane.latency;
            }
            applied[i] = u;
            coef[i] = lane.torque_coef;
        }
        // The physics pass: no branches but selects and no bounds checks, so it vectorises.
        let lanes = self
            .theta
            .iter_mut()
            .zip(self.theta_dot.iter_mut())
            .zip(applied.iter().zip(coef.iter()))
            .zip(self.obs.chunks_exact_mut(OBS_DIM))
            .zip(self.reward.iter_mut())
            .zip(self.steps.iter_mut().zip(self.ret.iter_mut()))
            .zip(self.truncated.iter_mut().zip(self.terminated.iter_mut()));
        for ((((((th, thd), (&u, &c)), o), r), (steps, ret)), (trunc, term)) in lanes {
            let wrapped = angle_normalize_f32(*th);
            let reward = -(wrapped * wrapped + 0.1 * *thd * *thd + 0.001 * u * u);
            let (sin_th, _) = sin_cos_pi(wrapped);
            let accel = GRAVITY_COEF * sin_th + c * u;
            let next_thd = (*thd + accel * DT32).clamp(-MAX_SPEED as f32, MAX_SPEED as f32);
            let next_th = *th + next_thd * DT32;
            let (s, co) = sin_cos_pi(angle_normalize_f32(next_th));
            *th = next_th;
            *thd = next_thd;
            o[0] = co;
            o[1] = s;
            o[2] = next_thd;
            *r = reward;
            *ret += reward as f64;
            *steps += 1;
            *trunc = *steps >= MAX_EPISODE_STEPS;
            *term = false;
        }
        if noisy {
            for i in 0..n {
                let lane = &mut self.lanes[i];
                add_obs_noise(&mut self.obs[3 * i..3 * i + 3], lane.noise_std, &mut lane.noise_rng);
            }
        }
        self.final_obs.copy_from_slice(self.obs);
        // The rare pass: every 200th step of each env ends its episode.
        let mut ended = Vec::new();
        for i in 0..n {
            if self.truncated[i] {
                ended.push(EpisodeEnd {
                    env: self.first_env + i,
                    ret: self.ret[i],
                    len: self.steps[i],
                });
                self.ret[i] = 0.0;
                self.steps[i] = 0;
                begin_episode(
                    randomization,
                    &mut self.lanes[i],
                    &mut self.delay[i * lat..(i + 1) * lat],
                    &mut self.theta[i],
                    &mut self.theta_dot[i],
                    &mut self.obs[3 * i..3 * i + 3],
                );
            }
        }
        ended
    }
}

impl VecEnv for PendulumVec {
    fn name(&self) -> &str {
        "pendulum"
    }
    fn num_envs(&self) -> usize {
        self.theta.len()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn max_episode_steps(&self) -> u32 {
        MAX_EPISODE_STEPS
    }
    fn set_episode_steps(&mut self, steps: &[u32]) -> Result<()> {
        super::check_episode_steps("pendulum", steps, self.steps.len(), MAX_EPISODE_STEPS)?;
        self.steps.copy_from_slice(steps);
        Ok(())
    }

    fn reset(&mut self, seed: u64) -> &[f32] {
        let lat = MAX_LATENCY as usize;
        for i in 0..self.theta.len() {
            let lane = &mut self.lanes[i];
            lane.reset_rng = Stream::new(seed, stream::ENV_RESET + i as u32);
            lane.noise_rng = Stream::new(seed, stream::ENV_NOISE + i as u32);
            begin_episode(
                &self.randomization,
                lane,
                &mut self.delay[i * lat..(i + 1) * lat],
                &mut self.theta[i],
                &mut self.theta_dot[i],
                &mut self.obs[3 * i..3 * i + 3],
            );
        }
        self.steps.fill(0);
        self.ret.fill(0.0);
        self.final_obs.copy_from_slice(&self.obs);
        self.reward.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.finished.clear();
        &self.obs
    }

    fn step(&mut self, actions: &[f32]) -> Result<Step<'_>> {
        check_actions("pendulum", actions, self.theta.len(), ACT_DIM)?;
        let randomization = &self.randomization;
        let delayed = randomization.latency_max > 0;
        let noisy = randomization.obs_noise_std.max > 0.0;
        let lat = MAX_LATENCY as usize;
        if self.theta.len() > CHUNK {
            crate::backend::awake::keep_awake();
        }
        let chunks = (
            self.theta.par_chunks_mut(CHUNK),
            self.theta_dot.par_chunks_mut(CHUNK),
            self.steps.par_chunks_mut(CHUNK),
            self.ret.par_chunks_mut(CHUNK),
            self.lanes.par_chunks_mut(CHUNK),
            self.delay.par_chunks_mut(CHUNK * lat),
            actions.par_chunks(CHUNK),
            self.obs.par_chunks_mut(CHUNK * OBS_DIM),
            self.final_obs.par_chunks_mut(CHUNK * OBS_DIM),
            self.reward.par_chunks_mut(CHUNK),
            self.terminated.par_chunks_mut(CHUNK),
            self.truncated.par_chunks_mut(CHUNK),
        );
        let ended: Vec<Vec<EpisodeEnd>> = chunks
            .into_par_iter()
            .enumerate()
            .map(
                |(
                    c,
                    (
                        theta,
                        theta_dot,
                        steps,
                        ret,
                        lanes,
                        delay,
                        actions,
                        obs,
                        final_obs,
                        reward,
                        terminated,
                        truncated,
                    ),
                )| {
                    Chunk {
                        first_env: c * CHUNK,
                        theta,
                        theta_dot,
                        steps,
                        ret,
                        lanes,
                        delay,
                        actions,
                        obs,
                        final_obs,
                        reward,
                        terminated,
                        truncated,
                    }
                    .step(randomization, delayed, noisy)
                },
            )
            .collect();
        self.finished.clear();
        self.finished.extend(ended.into_iter().flatten());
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

    /// The pole as a capsule from the pivot at the origin, in the x-y plane (θ = 0 points up).
    fn save_state(&self, snap: &mut Snapshot, p: &str) -> Result<()> {
        snap.put_f32(format!("{p}.theta"), self.theta.clone());
        snap.put_f32(format!("{p}.theta_dot"), self.theta_dot.clone());
        snap.put_u64s(format!("{p}.steps"), self.steps.iter().map(|&x| x as u64).collect());
        snap.put_f64(format!("{p}.ret"), self.ret.clone());
        let l = &self.lanes;
        snap.put_f32(format!("{p}.torque_coef"), l.iter().map(|l| l.torque_coef).collect());
        snap.put_f32(format!("{p}.noise_std"), l.iter().map(|l| l.noise_std).collect());
        snap.put_u64s(
            format!("{p}.lane"),
            l.iter()
                .flat_map(|l| {
                    let ([r0, r1], [n0, n1]) = (l.reset_rng.to_words(), l.noise_rng.to_words());
                    [((l.latency as u64) << 8) | l.delay_head as u64, r0, r1, n0, n1]
                })
                .collect(),
        );
        snap.put_f32(format!("{p}.delay"), self.delay.clone());
        snap.put_f32(format!("{p}.obs"), self.obs.clone());
        Ok(())
    }

    fn load_state(&mut self, snap: &Snapshot, p: &str) -> Result<Vec<f32>> {
        let n = self.theta.len();
        self.theta.copy_from_slice(snap.f32(&format!("{p}.theta"), n)?);
        self.theta_dot.copy_from_slice(snap.f32(&format!("{p}.theta_dot"), n)?);
        for (s, &v) in self.steps.iter_mut().zip(snap.u64s(&format!("{p}.steps"), n)?) {
            *s = v as u32;
        }
        self.ret.copy_from_slice(snap.f64(&format!("{p}.ret"), n)?);
        let coef = snap.f32(&format!("{p}.torque_coef"), n)?;
        let noise = snap.f32(&format!("{p}.noise_std"), n)?;
        let lane = snap.u64s(&format!("{p}.lane"), 5 * n)?;
        for (i, l) in self.lanes.iter_mut().enumerate() {
            let v = &lane[5 * i..5 * i + 5];
            l.torque_coef = coef[i];
            l.noise_std = noise[i];
            l.latency = (v[0] >> 8) as u8;
            l.delay_head = v[0] as u8;
            if l.latency as u32 > MAX_LATENCY || (l.latency > 0 && l.delay_head >= l.latency) {
                return Err(snap.error(format!("env {i}'s action delay line is out of range")));
            }
            l.reset_rng = Stream::from_words([v[1], v[2]]);
            l.noise_rng = Stream::from_words([v[3], v[4]]);
        }
        let d = self.delay.len();
        self.delay.copy_from_slice(snap.f32(&format!("{p}.delay"), d)?);
        self.obs.copy_from_slice(snap.f32(&format!("{p}.obs"), n * OBS_DIM)?);
        self.final_obs.copy_from_slice(&self.obs);
        self.finished.clear();
        Ok(self.obs.clone())
    }

    fn bodies(&self, env: usize) -> Vec<BodyShape> {
        let Some(&theta) = self.theta.get(env) else { return Vec::new() };
        let rot = glam::Quat::from_rotation_z(theta);
        let half = (L / 2.0) as f32;
        vec![BodyShape {
            pos: rot * glam::Vec3::new(0.0, half, 0.0),
            rot,
            shape: Shape::Capsule { half_height: half, radius: 0.05, axis: 1 },
        }]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_sin_cos_is_accurate() {
        let mut worst: f64 = 0.0;
        for k in -100_000..=100_000 {
            let x = k as f64 * std::f64::consts::PI / 100_000.0;
            let (s, c) = sin_cos_pi(x as f32);
            worst = worst.max((s as f64 - x.sin()).abs()).max((c as f64 - x.cos()).abs());
        }
        assert!(worst < 5e-7, "worst error {worst}");
    }

    #[test]
    fn angle_normalize_matches_floor_mod() {
        for &(x, want) in &[
            (0.0, 0.0),
            (std::f64::consts::PI, -std::f64::consts::PI),
            (-4.0, -4.0 + std::f64::consts::TAU),
        ] {
            assert!((angle_normalize(x) - want).abs() < 1e-12, "{x}");
            assert!((angle_normalize_f32(x as f32) as f64 - want).abs() < 1e-6, "{x}");
        }
    }
}
