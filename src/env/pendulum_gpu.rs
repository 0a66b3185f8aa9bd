//! Pendulum-v1 with its state resident on the GPU: N pendulums stepped by `shaders/pendulum.wgsl`,
//! one dispatch per step, nothing read back, so an on-device algorithm can consume the
//! observation, reward and done masks where they lie.
//!
//! The dynamics are those of [`PendulumVec`](super::pendulum::PendulumVec), operation for
//! operation, with every rounding pinned against FMA fusion and reassociation (see the shader's
//! header), so a GPU run is the CPU run bit for bit: `tests/env_pendulum_gpu.rs` checks them
//! against Gymnasium's transitions, and against `PendulumVec` over 300 free-running steps, auto-
//! resets included (on lavapipe every output is bit-identical; the test asks for 1e-4).
//!
//! Reset draws: [`PendulumGpu::reset`] draws the initial states on the host with the CPU env's
//! own code path (stream `(seed, ENV_RESET + i)`, counters 0 and 1), so they are bit-identical
//! to `PendulumVec::reset`. The auto-resets inside [`PendulumGpu::step`] draw on the GPU from
//! the same stream and counters (2, 3, then 4, 5, ...) through the same pcg4d hash, and map
//! them to floats with the same rounding, so they are bit-identical too.
//!
//! Domain randomisation is `PendulumVec`'s, drawn on the device at every auto-reset: mass and
//! gain (the torque coefficient), observation noise from each env's noise stream, and action
//! latency through a delay line per env. With them the torque coefficient's division and the
//! noise's Box–Muller are within the driver's ulps of the CPU's rather than bit for bit.
//! Actions are clipped to ±2 N·m on the device; unlike the CPU env, NaN actions are not
//! detected, since that would need a read-back. An observation that carries the last torques
//! sent (`Randomization::obs_last_actions`) keeps them in its observation rows, which the step
//! shifts, as [`LastActions`](super::LastActions) does on the host, and checkpoints them in its
//! layout; the per-env state stays twenty words whether or not a run observes them.

use bytemuck::{Pod, Zeroable};

use super::device_env::DeviceEnv;
use super::last_actions::{join_rows, observation_part};
use super::pendulum::{draw_episode, MAX_EPISODE_STEPS, MAX_TORQUE, OBS_DIM};
use super::randomize::MAX_LATENCY;
use super::{BoxSpace, EpisodeEnd, Randomization};
use crate::backend::gpu::kernels::WORKGROUP;
use crate::backend::gpu::{Access, GpuBuffer, Program};
use crate::backend::{Backend, GpuBackend, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng::{stream, Stream};

// rng.wgsl is prepended as the backend's kernels do (`backend::gpu::kernels::ShaderFile`).
const RNG: &str = include_str!("../../shaders/rng.wgsl");
const PENDULUM: &str = include_str!("../../shaders/pendulum.wgsl");
const SHADER_PATH: &str = "shaders/pendulum.wgsl";

/// `PendulumParams` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    stream_base: u32,
    max_steps: u32,
    /// Always 0; the shader's `rounded` XORs with it to keep products out of FMAs.
    zero: u32,
    noise_base: u32,
    lat_min: u32,
    lat_max: u32,
    /// The last torques the observation carries (`obs_last_actions`).
    hist: u32,
    mass: [f32; 2],
    friction: [f32; 2],
    damping: [f32; 2],
    gain: [f32; 2],
    noise: [f32; 2],
}

/// `PendulumState` in the shader: one env, twenty 32-bit words.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct State {
    theta: f32,
    theta_dot: f32,
    steps: u32,
    ret: f32,
    /// The next counter of the env's reset stream.
    counter: u32,
    /// 3/(m l²)·gain/mass_scale; 3 for the nominal pendulum.
    torque_coef: f32,
    noise_std: f32,
    latency: u32,
    head: u32,
    /// The next counter of the env's noise stream.
    noise_counter: u32,
    _pad: [u32; 2],
    /// The delay line, `latency` torques used of `MAX_LATENCY`.
    delay: [f32; MAX_LATENCY as usize],
}

const STATE_WORDS: usize = std::mem::size_of::<State>() / 4;

/// One step's results on the host, for tests and debugging (`PendulumGpu::read_step`).
#[derive(Clone, Debug, PartialEq)]
pub struct HostStep {
    pub obs: Vec<f32>,
    pub reward: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub final_obs: Vec<f32>,
    /// Episodes that ended on the last step; returns summed in f32 on the device.
    pub finished: Vec<EpisodeEnd>,
}

/// N Pendulum-v1 envs on the GPU. Built once; each [`step`](Self::step) is one dispatch,
/// recorded into the backend's encoder after the ops that wrote its actions.
pub struct PendulumGpu<'g> {
    gpu: &'g GpuBackend,
    n: usize,
    /// The observed last torques, and the observation row they widen (3 + hist).
    hist: usize,
    row: usize,
    program: Program,
    params: Params,
    state: GpuBuffer,
    obs: GpuBuffer,
    final_obs: GpuBuffer,
    reward: GpuBuffer,
    terminated: GpuBuffer,
    truncated: GpuBuffer,
    /// (return, length) per env where the last step truncated, else (0, 0).
    episode_end: GpuBuffer,
    /// Torques scaled from [−1, 1] actions, for [`DeviceEnv::step`].
    torques: GpuBuffer,
    seed: u64,
    randomization: Randomization,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl<'g> PendulumGpu<'g> {
    /// Builds the program and buffers for `num_envs` nominal pendulums and resets them with
    /// `seed`. A shader that fails to validate is `Error::Shader`; zero envs is `Error::Config`.
    pub fn new(gpu: &'g GpuBackend, num_envs: usize, seed: u64) -> Result<Self> {
        Self::randomized(gpu, num_envs, seed, &Randomization::none())
    }

    /// [`PendulumGpu::new`] with every episode's parameters drawn from `randomization`.
    pub fn randomized(
        gpu: &'g GpuBackend,
        num_envs: usize,
        seed: u64,
        randomization: &Randomization,
    ) -> Result<Self> {
        randomization.validate()?;
        if num_envs == 0 {
            return Err(Error::Config("pendulum_gpu: num_envs must be at least 1".into()));
        }
        u32::try_from(num_envs).map_err(|_| {
            Error::Config(format!("pendulum_gpu: {num_envs} envs exceed 32-bit indexing"))
        })?;
        // Bindings as in the shader's header: the state, the actions (read-only) and the six
        // outputs.
        let mut access = vec![Access::ReadWrite, Access::Read];
        access.extend([Access::ReadWrite; 6]);
        let program = gpu.build_program(
            SHADER_PATH,
            &format!("{RNG}\n{PENDULUM}"),
            "pendulum_step",
            &access,
            WORKGROUP,
        )?;
        let hist = randomization.obs_last_actions as usize;
        let row = OBS_DIM + hist;
        let action_space = BoxSpace::uniform(1, -MAX_TORQUE as f32, MAX_TORQUE as f32);
        let physics = BoxSpace::new(vec![-1.0, -1.0, -8.0], vec![1.0, 1.0, 8.0]);
        let mut env = PendulumGpu {
            gpu,
            n: num_envs,
            hist,
            row,
            program,
            params: Params::zeroed(),
            state: gpu.zeros(num_envs * STATE_WORDS)?,
            obs: gpu.zeros(num_envs * row)?,
            final_obs: gpu.zeros(num_envs * row)?,
            reward: gpu.zeros(num_envs)?,
            terminated: gpu.zeros(num_envs)?,
            truncated: gpu.zeros(num_envs)?,
            episode_end: gpu.zeros(num_envs * 2)?,
            torques: gpu.zeros(num_envs)?,
            seed,
            randomization: randomization.clone(),
            observation_space: physics.with_last_actions(&action_space, hist),
            action_space,
        };
        env.reset(seed)?;
        Ok(env)
    }

    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Resets every env from the streams `(seed, ENV_RESET + i)` and `(seed, ENV_NOISE + i)`,
    /// drawn on the host by `PendulumVec`'s own code, and zeroes the reward and done masks.
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        let n = self.n;
        self.seed = seed;
        let mut state = vec![State::zeroed(); n];
        // Each row: the first observation, then an empty history.
        let mut obs = vec![0.0f32; n * self.row];
        for (i, (s, o)) in state.iter_mut().zip(obs.chunks_exact_mut(self.row)).enumerate() {
            let mut rng = Stream::new(seed, stream::ENV_RESET + i as u32);
            let mut noise = Stream::new(seed, stream::ENV_NOISE + i as u32);
            let e = draw_episode(&self.randomization, &mut rng, &mut noise);
            s.theta = e.theta;
            s.theta_dot = e.theta_dot;
            s.counter = rng.counter;
            s.torque_coef = e.torque_coef;
            s.noise_std = e.params.obs_noise_std;
            s.latency = e.params.latency;
            s.noise_counter = noise.counter;
            o[..OBS_DIM].copy_from_slice(&e.obs);
        }
        let r = &self.randomization;
        self.params = Params {
            n: n as u32, // new() checked that n fits in u32.
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream_base: stream::ENV_RESET,
            max_steps: MAX_EPISODE_STEPS,
            zero: 0,
            noise_base: stream::ENV_NOISE,
            lat_min: r.latency_min,
            lat_max: r.latency_max,
            hist: self.hist as u32,
            mass: [r.mass_scale.min, r.mass_scale.max],
            friction: [r.friction.min, r.friction.max],
            damping: [r.joint_damping.min, r.joint_damping.max],
            gain: [r.actuator_gain.min, r.actuator_gain.max],
            noise: [r.obs_noise_std.min, r.obs_noise_std.max],
        };
        let g = self.gpu;
        g.write(View::new(&self.state, 0, n * STATE_WORDS), bytemuck::cast_slice(&state))?;
        g.write(View::new(&self.obs, 0, obs.len()), &obs)?;
        g.write(View::new(&self.final_obs, 0, obs.len()), &obs)?;
        for buf in [&self.reward, &self.terminated, &self.truncated, &self.episode_end] {
            g.fill(View::new(buf, 0, g.len(buf)), 0.0)?;
        }
        g.flush()
    }

    /// Steps every env with `actions` (`num_envs` torques, env-major, from offset 0): one
    /// dispatch, recorded into the backend's encoder after whatever wrote the actions. Nothing
    /// is submitted or read back.
    pub fn step(&mut self, actions: &GpuBuffer) -> Result<()> {
        let g = self.gpu;
        if g.len(actions) < self.n {
            return Err(Error::Env(format!(
                "pendulum_gpu: expected {} actions ({} envs × 1), got a buffer of {}",
                self.n,
                self.n,
                g.len(actions)
            )));
        }
        let buffers = [
            &self.state,
            actions,
            &self.obs,
            &self.final_obs,
            &self.reward,
            &self.terminated,
            &self.truncated,
            &self.episode_end,
        ];
        g.dispatch(&self.program, &self.params, &buffers, self.n)
    }

    /// The observation to act on next, `[cos θ, sin θ, θ̇]` and the observed last torques per
    /// env ((3 + hist)·n floats); the reset observation where the last step truncated.
    pub fn obs(&self) -> &GpuBuffer {
        &self.obs
    }
    /// The observation the last step reached ((3 + hist)·n floats): bootstrap truncated
    /// episodes from it.
    pub fn final_obs(&self) -> &GpuBuffer {
        &self.final_obs
    }
    /// The last step's reward per env (n floats).
    pub fn reward(&self) -> &GpuBuffer {
        &self.reward
    }
    /// 1.0 where the last step terminated, else 0.0 (n floats). Pendulum-v1 never terminates,
    /// so this stays zero; it is here so that on-device algorithms treat every env alike.
    pub fn terminated(&self) -> &GpuBuffer {
        &self.terminated
    }
    /// 1.0 where the last step hit the 200-step time limit, else 0.0 (n floats).
    pub fn truncated(&self) -> &GpuBuffer {
        &self.truncated
    }
    /// `(return, length)` per env where the last step truncated, else `(0, 0)` (2n floats).
    pub fn episode_end(&self) -> &GpuBuffer {
        &self.episode_end
    }

    /// Reads the last step's results back (five read-backs: for tests, not for the hot loop).
    pub fn read_step(&self) -> Result<HostStep> {
        let g = self.gpu;
        let read = |b: &GpuBuffer, len: usize| g.read(View::new(b, 0, len));
        let flag = |v: Vec<f32>| v.into_iter().map(|x| x != 0.0).collect::<Vec<bool>>();
        let ends = read(&self.episode_end, 2 * self.n)?;
        let truncated = flag(read(&self.truncated, self.n)?);
        let finished = truncated
            .iter()
            .enumerate()
            .filter(|&(_, &t)| t)
            .map(|(env, _)| EpisodeEnd {
                env,
                ret: ends[2 * env] as f64,
                len: ends[2 * env + 1] as u32,
            })
            .collect();
        Ok(HostStep {
            obs: read(&self.obs, self.row * self.n)?,
            reward: read(&self.reward, self.n)?,
            terminated: flag(read(&self.terminated, self.n)?),
            truncated,
            final_obs: read(&self.final_obs, self.row * self.n)?,
            finished,
        })
    }

    /// `(θ, θ̇)` of every env, read back.
    pub fn state(&self) -> Result<(Vec<f32>, Vec<f32>)> {
        let state = self.read_state()?;
        Ok(state.iter().map(|s| (s.theta, s.theta_dot)).unzip())
    }

    /// Sets every env's `(θ, θ̇)` (the reference test replays Gymnasium's transitions this way).
    /// Step counts, returns and reset counters are kept; the observation is left as it was
    /// until the next step, as `PendulumVec::set_state` leaves it.
    pub fn set_state(&mut self, theta: &[f32], theta_dot: &[f32]) -> Result<()> {
        if theta.len() != self.n || theta_dot.len() != self.n {
            return Err(Error::Env(format!(
                "pendulum_gpu: set_state needs {} angles and velocities, got {} and {}",
                self.n,
                theta.len(),
                theta_dot.len()
            )));
        }
        let mut state = self.read_state()?;
        for ((s, &th), &thd) in state.iter_mut().zip(theta).zip(theta_dot) {
            s.theta = th;
            s.theta_dot = thd;
        }
        self.gpu
            .write(View::new(&self.state, 0, self.n * STATE_WORDS), bytemuck::cast_slice(&state))
    }

    fn read_state(&self) -> Result<Vec<State>> {
        let words = self.gpu.read(View::new(&self.state, 0, self.n * STATE_WORDS))?;
        Ok(bytemuck::cast_slice::<f32, State>(&words).to_vec())
    }
}

/// The checkpoint layout is `PendulumVec`'s, so a run checkpointed on the GPU resumes on the
/// CPU and back.
impl DeviceEnv<GpuBackend> for PendulumGpu<'_> {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn max_episode_steps(&self) -> u32 {
        self.params.max_steps
    }
    fn reset(&mut self, _be: &GpuBackend, seed: u64) -> Result<()> {
        PendulumGpu::reset(self, seed)
    }
    fn set_episode_steps(&mut self, _be: &GpuBackend, steps: &[u32]) -> Result<()> {
        super::check_episode_steps("pendulum", steps, self.n, self.params.max_steps)?;
        let mut state = self.read_state()?;
        for (s, &k) in state.iter_mut().zip(steps) {
            s.steps = k;
        }
        let words = View::new(&self.state, 0, self.n * STATE_WORDS);
        self.gpu.write(words, bytemuck::cast_slice(&state))
    }
    fn step(&mut self, be: &GpuBackend, actions: View<GpuBuffer>) -> Result<()> {
        // lo + ½(a + 1)(hi − lo) with symmetric bounds is max_torque·a; the shader clips.
        be.affine(MAX_TORQUE as f32, 0.0, actions, View::new(&self.torques, 0, self.n))?;
        let torques = GpuBuffer::clone_handle(&self.torques);
        PendulumGpu::step(self, &torques)
    }
    fn obs(&self) -> View<'_, GpuBuffer> {
        View::new(&self.obs, 0, self.n * self.row)
    }
    fn final_obs(&self) -> View<'_, GpuBuffer> {
        View::new(&self.final_obs, 0, self.n * self.row)
    }
    fn reward(&self) -> View<'_, GpuBuffer> {
        View::new(&self.reward, 0, self.n)
    }
    fn terminated(&self) -> View<'_, GpuBuffer> {
        View::new(&self.terminated, 0, self.n)
    }
    fn truncated(&self) -> View<'_, GpuBuffer> {
        View::new(&self.truncated, 0, self.n)
    }
    fn episode_end(&self) -> View<'_, GpuBuffer> {
        View::new(&self.episode_end, 0, 2 * self.n)
    }

    fn save_state(&self, _be: &GpuBackend, snap: &mut Snapshot, p: &str) -> Result<()> {
        let state = self.read_state()?;
        let n = self.n;
        snap.put_f32(format!("{p}.theta"), state.iter().map(|s| s.theta).collect());
        snap.put_f32(format!("{p}.theta_dot"), state.iter().map(|s| s.theta_dot).collect());
        snap.put_u64s(format!("{p}.steps"), state.iter().map(|s| s.steps as u64).collect());
        snap.put_f64(format!("{p}.ret"), state.iter().map(|s| s.ret as f64).collect());
        snap.put_f32(format!("{p}.torque_coef"), state.iter().map(|s| s.torque_coef).collect());
        snap.put_f32(format!("{p}.noise_std"), state.iter().map(|s| s.noise_std).collect());
        let lanes = state
            .iter()
            .enumerate()
            .flat_map(|(i, s)| {
                let at = |stream, counter| Stream { seed: self.seed, stream, counter }.to_words();
                let [r0, r1] = at(stream::ENV_RESET + i as u32, s.counter);
                let [n0, n1] = at(stream::ENV_NOISE + i as u32, s.noise_counter);
                [((s.latency as u64) << 8) | s.head as u64, r0, r1, n0, n1]
            })
            .collect();
        snap.put_u64s(format!("{p}.lane"), lanes);
        snap.put_f32(format!("{p}.delay"), state.iter().flat_map(|s| s.delay).collect());
        // The host env keeps the physics' observations and the history apart.
        let rows = self.gpu.read(View::new(&self.obs, 0, n * self.row))?;
        snap.put_f32(format!("{p}.obs"), observation_part(&rows, OBS_DIM, self.hist));
        if self.hist > 0 {
            let last = rows.chunks_exact(self.row).flat_map(|r| r[OBS_DIM..].iter().copied());
            snap.put_f32(format!("{p}.last_actions"), last.collect());
        }
        Ok(())
    }

    fn load_state(&mut self, _be: &GpuBackend, snap: &Snapshot, p: &str) -> Result<()> {
        let n = self.n;
        let theta = snap.f32(&format!("{p}.theta"), n)?;
        let theta_dot = snap.f32(&format!("{p}.theta_dot"), n)?;
        let steps = snap.u64s(&format!("{p}.steps"), n)?;
        let ret = snap.f64(&format!("{p}.ret"), n)?;
        let coef = snap.f32(&format!("{p}.torque_coef"), n)?;
        let noise = snap.f32(&format!("{p}.noise_std"), n)?;
        let lane = snap.u64s(&format!("{p}.lane"), 5 * n)?;
        let delay = snap.f32(&format!("{p}.delay"), n * MAX_LATENCY as usize)?;
        let h = self.hist;
        let last = match h {
            0 => &[][..],
            _ => snap.f32(&format!("{p}.last_actions"), n * h)?,
        };
        let mut state = vec![State::zeroed(); n];
        for (i, s) in state.iter_mut().enumerate() {
            let v = &lane[5 * i..5 * i + 5];
            let reset = Stream::from_words([v[1], v[2]]);
            let noise_rng = Stream::from_words([v[3], v[4]]);
            let own = |s: &Stream, base: u32| s.seed == self.seed && s.stream == base + i as u32;
            if !own(&reset, stream::ENV_RESET) || !own(&noise_rng, stream::ENV_NOISE) {
                return Err(snap.error(format!(
                    "env {i}'s random streams are not this run's (seed {})",
                    self.seed
                )));
            }
            let (latency, head) = ((v[0] >> 8) as u32, (v[0] & 0xff) as u32);
            if latency > MAX_LATENCY || (latency > 0 && head >= latency) {
                return Err(snap.error(format!("env {i}'s action delay line is out of range")));
            }
            let k = MAX_LATENCY as usize;
            *s = State {
                theta: theta[i],
                theta_dot: theta_dot[i],
                steps: steps[i] as u32,
                ret: ret[i] as f32,
                counter: reset.counter,
                torque_coef: coef[i],
                noise_std: noise[i],
                latency,
                head,
                noise_counter: noise_rng.counter,
                _pad: [0; 2],
                delay: delay[i * k..(i + 1) * k].try_into().expect("MAX_LATENCY torques"),
            };
        }
        let obs = join_rows(snap.f32(&format!("{p}.obs"), n * OBS_DIM)?, OBS_DIM, last, h);
        let g = self.gpu;
        g.write(View::new(&self.state, 0, n * STATE_WORDS), bytemuck::cast_slice(&state))?;
        g.write(View::new(&self.obs, 0, obs.len()), &obs)?;
        for buf in [&self.reward, &self.terminated, &self.truncated, &self.episode_end] {
            g.fill(View::new(buf, 0, g.len(buf)), 0.0)?;
        }
        Ok(())
    }
}
