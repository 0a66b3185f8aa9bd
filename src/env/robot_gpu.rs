//! `cheetah`, `hopper` and `ant` resident on the GPU: N worlds stepped by `shaders/robot.wgsl`
//! over the physics' WGSL twin (`sim::gpu`), one dispatch per integrator stage recorded into the
//! backend's encoder, auto-reset on the device, so a PPO rollout on them reads nothing back.
//!
//! It is [`Robot`] under [`Vectorized`](super::Vectorized), term for term (see the shader's
//! header), in f32 where the CPU env computes in f64: `tests/sim_gpu.rs` bounds the difference.
//! The first reset is drawn on the host by the CPU env's own code, so both start from the same
//! states; later resets are drawn on the device from the same streams and counters.
//!
//! Domain randomisation is drawn on the device, all of `Vectorized`'s: mass, friction, damping
//! and gain, observation noise from each world's noise stream, and action latency through a
//! per-world delay line on the device. An observation that carries the last actions sent
//! (`Randomization::obs_last_actions`) keeps them in each world's state, as
//! [`LastActions`](super::LastActions) does on the host. Checkpoints use the host env's layout
//! (`Vectorized`'s counters, delay lines and physics states, and `LastActions`' history), so a
//! run checkpointed here resumes on the CPU and back.
//! Actions are not checked for NaN, which would need a read-back.

use bytemuck::{Pod, Zeroable};

use super::device_env::DeviceEnv;
use super::last_actions::{join_rows, observation_part};
use super::locomotion::{self, Robot, Task, MAX_EPISODE_STEPS};
use super::vectorized::{add_obs_noise, Env};
use super::{BoxSpace, EpisodeEnd, Randomization};
use crate::backend::gpu::{Access, GpuBuffer, Program};
use crate::backend::{Backend, GpuBackend, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng::{stream, Stream};
use crate::sim::gpu::{check_model, pack, rk_words, source, stages, workgroup};
use crate::sim::Model;

const RNG: &str = include_str!("../../shaders/rng.wgsl");
const ROBOT: &str = include_str!("../../shaders/robot.wgsl");
const SHADER_PATH: &str = "shaders/robot.wgsl";

/// Words per world in the state buffer (`STATE_W` in the shader), with a delay line of up to
/// `lat_cap` actions and a history of `hist` sent actions.
fn state_words(m: &Model, lat_cap: usize, hist: usize) -> usize {
    m.nq + m.nv + 12 + m.nu + rk_words(m) + 5 + lat_cap * m.nu + hist * m.nu
}

/// Where the noise level, latency, delay head, noise counter and delay line begin in a world's
/// state (`S_NOISE` in the shader).
fn noise_words_at(m: &Model) -> usize {
    m.nq + m.nv + 12 + m.nu + rk_words(m)
}

/// `RobotParams` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    stream_base: u32,
    max_steps: u32,
    act_off: u32,
    phase: u32,
    stage: u32,
    mass: [f32; 2],
    friction: [f32; 2],
    damping: [f32; 2],
    gain: [f32; 2],
    noise: [f32; 2],
    noise_base: u32,
    lat_min: u32,
    lat_max: u32,
    pad: [u32; 3],
}

/// One world's state as the checkpoint and the host see it.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldState {
    pub qpos: Vec<f32>,
    pub qvel: Vec<f32>,
    /// Mass scale, friction scale, extra damping, gain scale of the current episode.
    pub params: [f32; 4],
    pub torso_x: f32,
    pub ret: f32,
    pub steps: u32,
    /// The reset stream's next counter, and the counter the current episode began at.
    pub counter: u32,
    pub episode_counter: u32,
    /// The episode's observation noise level and the noise stream's next counter.
    pub noise_std: f32,
    pub noise_counter: u32,
    /// The episode's action latency, its delay line's head, and the line (`latency × nu`
    /// actions, `DelayLine`'s layout).
    pub latency: u32,
    pub head: u32,
    pub delay: Vec<f32>,
    /// The last actions sent, newest first (`hist × nu`, `LastActions`' layout).
    pub last_actions: Vec<f32>,
}

/// N worlds of one locomotion task on the GPU.
pub struct RobotGpu<'g> {
    gpu: &'g GpuBackend,
    task: Task,
    model: std::sync::Arc<Model>,
    n: usize,
    /// The physics' observation, and the row that adds the last `hist` actions to it.
    obs_dim: usize,
    row: usize,
    hist: usize,
    /// The longest delay line a world may need: the randomisation's `latency_max`.
    lat_cap: usize,
    program: Program,
    params: Params,
    model_buf: GpuBuffer,
    state: GpuBuffer,
    /// `[obs n × row | final_obs n × row]`.
    obs: GpuBuffer,
    /// `[reward n | terminated n | truncated n | episode_end 2n]`.
    out: GpuBuffer,
    seed: u64,
    randomization: Randomization,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl<'g> RobotGpu<'g> {
    /// Builds the program and buffers for `num_envs` worlds of `task` and resets them with
    /// `seed`. Zero worlds, or more than the device can hold, is refused before anything is
    /// allocated, with an error naming the limit and the count.
    pub fn new(
        gpu: &'g GpuBackend,
        task: Task,
        num_envs: usize,
        seed: u64,
        randomization: &Randomization,
    ) -> Result<Self> {
        let name = task.name();
        if num_envs == 0 {
            return Err(Error::Config(format!("{name}: num_envs must be at least 1")));
        }
        randomization.validate()?;
        let lat_cap = randomization.latency_max as usize;
        let hist = randomization.obs_last_actions as usize;
        let model = locomotion::model(task);
        check_model(&model)?;
        let probe = Robot::new(task);
        let (physics, action_space) = (probe.observation_space(), probe.action_space());
        let obs_dim = physics.dim();
        let observation_space = physics.with_last_actions(&action_space, hist);
        let row = observation_space.dim();
        // The largest buffer holds every world's state; each must fit one binding and 32-bit
        // indexing.
        let words = state_words(&model, lat_cap, hist).max(2 * row).max(5);
        let limit = (gpu.max_binding_bytes() / 4).min(u32::MAX as u64) as usize;
        if num_envs.checked_mul(words).is_none_or(|w| w > limit) {
            return Err(Error::Config(format!(
                "{name}: {num_envs} worlds need {} floats in one buffer; this GPU holds at most \
                 {limit} ({} worlds)",
                num_envs.saturating_mul(words),
                limit / words
            )));
        }
        let prelude = task_prelude(task, &model, obs_dim, lat_cap, hist);
        let source = format!("{RNG}\n{prelude}\n{}", source(&model, ROBOT));
        let program = gpu.build_program(
            SHADER_PATH,
            &source,
            "robot_step",
            &[Access::Read, Access::ReadWrite, Access::Read, Access::ReadWrite, Access::ReadWrite],
            workgroup(gpu),
        )?;
        let r = randomization;
        let params = Params {
            n: num_envs as u32,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream_base: stream::ENV_RESET,
            max_steps: MAX_EPISODE_STEPS,
            act_off: 0,
            phase: 0,
            stage: 0,
            mass: [r.mass_scale.min, r.mass_scale.max],
            friction: [r.friction.min, r.friction.max],
            damping: [r.joint_damping.min, r.joint_damping.max],
            gain: [r.actuator_gain.min, r.actuator_gain.max],
            noise: [r.obs_noise_std.min, r.obs_noise_std.max],
            noise_base: stream::ENV_NOISE,
            lat_min: r.latency_min,
            lat_max: r.latency_max,
            pad: [0; 3],
        };
        let mut env = RobotGpu {
            gpu,
            task,
            n: num_envs,
            obs_dim,
            row,
            hist,
            lat_cap,
            program,
            params,
            model_buf: gpu.upload(&pack(&model))?,
            state: gpu.zeros(num_envs * state_words(&model, lat_cap, hist))?,
            obs: gpu.zeros(2 * num_envs * row)?,
            out: gpu.zeros(5 * num_envs)?,
            model,
            seed,
            randomization: randomization.clone(),
            observation_space,
            action_space,
        };
        env.reset(seed)?;
        Ok(env)
    }

    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Truncates episodes after `steps` env steps instead of Gymnasium's 1000 (tests reach the
    /// time limit's resets this way).
    pub fn set_time_limit(&mut self, steps: u32) {
        self.params.max_steps = steps.max(1);
    }

    /// The physics model the worlds run.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The randomisation each episode's parameters are drawn from.
    pub fn randomization(&self) -> &Randomization {
        &self.randomization
    }

    /// Resets every world from its streams `(seed, ENV_RESET + i)` and `(seed, ENV_NOISE + i)`,
    /// drawn on the host exactly as `Vectorized::reset` draws them for the CPU env.
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        self.seed = seed;
        self.params.seed_lo = seed as u32;
        self.params.seed_hi = (seed >> 32) as u32;
        let mut robot = Robot::new(self.task);
        let mut worlds = Vec::with_capacity(self.n);
        // Each row: the first observation, then an empty history.
        let mut obs = vec![0.0f32; self.n * self.row];
        for (i, o) in obs.chunks_exact_mut(self.row).enumerate() {
            let mut rng = Stream::new(seed, stream::ENV_RESET + i as u32);
            let mut noise = Stream::new(seed, stream::ENV_NOISE + i as u32);
            worlds.push(self.begin_episode(
                &mut robot,
                &mut rng,
                &mut noise,
                &mut o[..self.obs_dim],
            ));
        }
        self.write_worlds(&worlds)?;
        let g = self.gpu;
        g.write(View::new(&self.obs, 0, obs.len()), &obs)?;
        g.write(View::new(&self.obs, obs.len(), obs.len()), &obs)?;
        g.fill(View::new(&self.out, 0, 5 * self.n), 0.0)
    }

    /// A new episode of `robot` from `rng` as `Vectorized` begins one: its parameters, then
    /// its state; the first observation, with its noise from `noise`, goes to `obs`.
    fn begin_episode(
        &self,
        robot: &mut Robot,
        rng: &mut Stream,
        noise: &mut Stream,
        obs: &mut [f32],
    ) -> WorldState {
        let episode_counter = rng.counter;
        let p = self.randomization.sample(rng);
        robot.set_params(&p);
        robot.reset(rng, obs);
        add_obs_noise(obs, p.obs_noise_std, noise);
        WorldState {
            qpos: robot.qpos().iter().map(|&x| x as f32).collect(),
            qvel: robot.qvel().iter().map(|&x| x as f32).collect(),
            params: [p.mass_scale, p.friction, p.joint_damping, p.actuator_gain],
            torso_x: robot.qpos()[0] as f32,
            ret: 0.0,
            steps: 0,
            counter: rng.counter,
            episode_counter,
            noise_std: p.obs_noise_std,
            noise_counter: noise.counter,
            latency: p.latency,
            head: 0,
            delay: vec![0.0; p.latency as usize * robot.act_dim()],
            last_actions: vec![0.0; self.hist * robot.act_dim()],
        }
    }

    fn write_worlds(&self, worlds: &[WorldState]) -> Result<()> {
        let sw = state_words(&self.model, self.lat_cap, self.hist);
        let hist_at = noise_words_at(&self.model) + 5 + self.lat_cap * self.model.nu;
        let at = noise_words_at(&self.model);
        let mut words = vec![0.0f32; self.n * sw];
        for (w, s) in words.chunks_exact_mut(sw).zip(worlds) {
            let (nq, nv) = (s.qpos.len(), s.qvel.len());
            w[..nq].copy_from_slice(&s.qpos);
            w[nq..nq + nv].copy_from_slice(&s.qvel);
            let t = &mut w[nq + nv..];
            t[..4].copy_from_slice(&s.params);
            t[4] = s.torso_x;
            t[5] = s.ret;
            t[6] = s.steps as f32;
            for (k, v) in [(7, s.counter), (9, s.episode_counter)] {
                t[k] = (v & 0xffff) as f32;
                t[k + 1] = (v >> 16) as f32;
            }
            let d = &mut w[at..];
            d[0] = s.noise_std;
            d[1] = s.latency as f32;
            d[2] = s.head as f32;
            d[3] = (s.noise_counter & 0xffff) as f32;
            d[4] = (s.noise_counter >> 16) as f32;
            d[5..5 + s.delay.len()].copy_from_slice(&s.delay);
            w[hist_at..hist_at + s.last_actions.len()].copy_from_slice(&s.last_actions);
        }
        self.gpu.write(View::new(&self.state, 0, words.len()), &words)
    }

    /// Every world's state, read back (tests and checkpoints, not the hot loop).
    pub fn read_worlds(&self) -> Result<Vec<WorldState>> {
        let (nq, nv) = (self.model.nq, self.model.nv);
        let sw = state_words(&self.model, self.lat_cap, self.hist);
        let (at, nu) = (noise_words_at(&self.model), self.model.nu);
        let hist_at = at + 5 + self.lat_cap * nu;
        let words = self.gpu.read(View::new(&self.state, 0, self.n * sw))?;
        Ok(words
            .chunks_exact(sw)
            .map(|w| {
                let t = &w[nq + nv..];
                let u = |k: usize| t[k] as u32 | (t[k + 1] as u32) << 16;
                let d = &w[at..];
                let latency = d[1] as u32;
                WorldState {
                    qpos: w[..nq].to_vec(),
                    qvel: w[nq..nq + nv].to_vec(),
                    params: [t[0], t[1], t[2], t[3]],
                    torso_x: t[4],
                    ret: t[5],
                    steps: t[6] as u32,
                    counter: u(7),
                    episode_counter: u(9),
                    noise_std: d[0],
                    noise_counter: d[3] as u32 | (d[4] as u32) << 16,
                    latency,
                    head: d[2] as u32,
                    delay: d[5..5 + latency as usize * nu].to_vec(),
                    last_actions: w[hist_at..hist_at + self.hist * nu].to_vec(),
                }
            })
            .collect())
    }

    /// Sets every world's physical state (tests compare with the CPU step from it).
    pub fn set_physics(&mut self, qpos: &[f32], qvel: &[f32]) -> Result<()> {
        let (nq, nv) = (self.model.nq, self.model.nv);
        if qpos.len() != self.n * nq || qvel.len() != self.n * nv {
            return Err(Error::Env(format!(
                "{}: set_physics needs {} qpos and {} qvel values",
                self.task.name(),
                self.n * nq,
                self.n * nv
            )));
        }
        let mut worlds = self.read_worlds()?;
        for (i, w) in worlds.iter_mut().enumerate() {
            w.qpos.copy_from_slice(&qpos[i * nq..(i + 1) * nq]);
            w.qvel.copy_from_slice(&qvel[i * nv..(i + 1) * nv]);
            w.torso_x = w.qpos[0];
        }
        self.write_worlds(&worlds)
    }

    /// Records one env step of every world under `actions` (`[n, act_dim]` in [−1, 1]): one
    /// dispatch per integrator stage of each physics step (see the shader's header).
    pub fn step_view(&mut self, actions: View<GpuBuffer>) -> Result<()> {
        let nu = self.action_space.dim();
        if actions.len != self.n * nu {
            return Err(Error::Env(format!(
                "{}: expected {} actions ({} worlds × {nu}), got {}",
                self.task.name(),
                self.n * nu,
                self.n,
                actions.len
            )));
        }
        self.params.act_off = u32::try_from(actions.off)
            .map_err(|_| Error::Env("action offset exceeds 32-bit indexing".into()))?;
        let bufs = [&self.model_buf, &self.state, actions.buf, &self.obs, &self.out];
        for phase in 0..self.model.opt.frame_skip as u32 {
            for stage in 0..stages(&self.model) as u32 {
                self.params.phase = phase;
                self.params.stage = stage;
                self.gpu.dispatch(&self.program, &self.params, &bufs, self.n)?;
            }
        }
        Ok(())
    }

    /// The episodes the last step ended, read back (tests).
    pub fn finished(&self) -> Result<Vec<EpisodeEnd>> {
        let n = self.n;
        let out = self.gpu.read(View::new(&self.out, 0, 5 * n))?;
        Ok((0..n)
            .filter(|&i| out[n + i] != 0.0 || out[2 * n + i] != 0.0)
            .map(|i| EpisodeEnd {
                env: i,
                ret: out[3 * n + 2 * i] as f64,
                len: out[3 * n + 2 * i + 1] as u32,
            })
            .collect())
    }
}

/// The task's constants for `shaders/robot.wgsl`.
fn task_prelude(task: Task, m: &Model, obs_dim: usize, lat_cap: usize, hist: usize) -> String {
    // The task's terms are `Task`'s own, as the CPU env uses them.
    let (id, excl, ctrl_cost, noise) =
        (task as u32, task.excluded(), task.ctrl_cost_weight() as f32, task.reset_noise() as f32);
    format!(
        "// The task '{}' (src/env/robot_gpu.rs).\nconst TASK: u32 = {id}u;\nconst OD: u32 = \
         {obs_dim}u;\nconst EXCL: u32 = {excl}u;\nconst CTRL_COST: f32 = {ctrl_cost:?};\nconst \
         RESET_NOISE: f32 = {noise:?};\nconst DT: f32 = {:?};\nconst FRAME_SKIP: u32 = {}u;\nconst \
         LAT_CAP: u32 = {lat_cap}u;\nconst HIST: u32 = {hist}u;\nconst OW: u32 = {}u;\n",
        task.name(),
        m.dt() as f32,
        m.opt.frame_skip,
        obs_dim + hist * m.nu
    )
}

/// The checkpoint layout is `Vectorized`'s for the CPU env, so a run checkpointed on the GPU
/// resumes on the CPU and back.
impl DeviceEnv<GpuBackend> for RobotGpu<'_> {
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
        RobotGpu::reset(self, seed)
    }
    fn set_episode_steps(&mut self, _be: &GpuBackend, steps: &[u32]) -> Result<()> {
        super::check_episode_steps(self.task.name(), steps, self.n, self.params.max_steps)?;
        let mut worlds = self.read_worlds()?;
        for (w, &k) in worlds.iter_mut().zip(steps) {
            w.steps = k;
        }
        self.write_worlds(&worlds)
    }
    fn step(&mut self, _be: &GpuBackend, actions: View<GpuBuffer>) -> Result<()> {
        self.step_view(actions)
    }
    fn obs(&self) -> View<'_, GpuBuffer> {
        View::new(&self.obs, 0, self.n * self.row)
    }
    fn final_obs(&self) -> View<'_, GpuBuffer> {
        View::new(&self.obs, self.n * self.row, self.n * self.row)
    }
    fn reward(&self) -> View<'_, GpuBuffer> {
        View::new(&self.out, 0, self.n)
    }
    fn terminated(&self) -> View<'_, GpuBuffer> {
        View::new(&self.out, self.n, self.n)
    }
    fn truncated(&self) -> View<'_, GpuBuffer> {
        View::new(&self.out, 2 * self.n, self.n)
    }
    fn episode_end(&self) -> View<'_, GpuBuffer> {
        View::new(&self.out, 3 * self.n, 2 * self.n)
    }

    fn save_state(&self, _be: &GpuBackend, snap: &mut Snapshot, p: &str) -> Result<()> {
        let worlds = self.read_worlds()?;
        let mut counters = Vec::with_capacity(9 * self.n);
        for (i, w) in worlds.iter().enumerate() {
            let s = stream::ENV_RESET + i as u32;
            let at = |counter| Stream { seed: self.seed, stream: s, counter }.to_words();
            counters.extend(at(w.episode_counter));
            counters.extend(at(w.counter));
            let noise =
                Stream { seed: self.seed, stream: stream::ENV_NOISE + i as u32, counter: 0 };
            counters.extend(Stream { counter: w.noise_counter, ..noise }.to_words());
            counters.extend([w.steps as u64, w.latency as u64, w.head as u64]);
        }
        snap.put_u64s(format!("{p}.counters"), counters);
        snap.put_f64(format!("{p}.ret"), worlds.iter().map(|w| w.ret as f64).collect());
        for (i, w) in worlds.iter().enumerate() {
            let state = w.qpos.iter().chain(&w.qvel).chain([&w.torso_x]).map(|&x| x as f64);
            snap.put_f64(format!("{p}.{i}.state"), state.collect());
            snap.put_f32(format!("{p}.{i}.delay"), w.delay.clone());
        }
        // The host env keeps the physics' observations and the history apart.
        let rows = self.gpu.read(View::new(&self.obs, 0, self.n * self.row))?;
        let h = self.hist * self.model.nu;
        snap.put_f32(format!("{p}.obs"), observation_part(&rows, self.obs_dim, h));
        if self.hist > 0 {
            let hist = worlds.iter().flat_map(|w| w.last_actions.iter().copied());
            snap.put_f32(format!("{p}.last_actions"), hist.collect());
        }
        Ok(())
    }

    fn load_state(&mut self, _be: &GpuBackend, snap: &Snapshot, p: &str) -> Result<()> {
        let n = self.n;
        let (nq, nv) = (self.model.nq, self.model.nv);
        let counters = snap.u64s(&format!("{p}.counters"), 9 * n)?;
        let ret = snap.f64(&format!("{p}.ret"), n)?;
        let mut worlds = Vec::with_capacity(n);
        let mut robot = Robot::new(self.task);
        let nu = self.model.nu;
        let hist = match self.hist {
            0 => &[][..],
            k => snap.f32(&format!("{p}.last_actions"), n * k * nu)?,
        };
        for i in 0..n {
            let c = &counters[9 * i..9 * i + 9];
            let episode = Stream::from_words([c[0], c[1]]);
            let reset = Stream::from_words([c[2], c[3]]);
            let noise = Stream::from_words([c[4], c[5]]);
            let own = |s: &Stream, base: u32| s.seed == self.seed && s.stream == base + i as u32;
            if !own(&episode, stream::ENV_RESET)
                || !own(&reset, stream::ENV_RESET)
                || !own(&noise, stream::ENV_NOISE)
            {
                return Err(snap.error(format!(
                    "env {i}'s random streams are not this run's (seed {})",
                    self.seed
                )));
            }
            if c[7] > self.lat_cap as u64 || (c[7] > 0 && c[8] >= c[7]) {
                return Err(snap.error(format!(
                    "env {i}'s action delay line (latency {}, head {}) is outside this run's \
                     randomisation (latency at most {})",
                    c[7], c[8], self.lat_cap
                )));
            }
            let delay = snap.f32(&format!("{p}.{i}.delay"), c[7] as usize * nu)?;
            let state = snap.f64(&format!("{p}.{i}.state"), nq + nv + 1).map_err(|_| {
                snap.error(format!(
                    "env {i}'s physics state does not fit env '{}'",
                    self.task.name()
                ))
            })?;
            // The episode's parameters, redrawn from the stream it began with.
            let (mut rng, mut scratch_noise) = (episode, noise);
            let mut scratch = vec![0.0; self.obs_dim];
            let mut w = self.begin_episode(&mut robot, &mut rng, &mut scratch_noise, &mut scratch);
            if w.latency as u64 != c[7] {
                return Err(snap.error(format!(
                    "env {i}'s latency {} is not the one its episode drew ({})",
                    c[7], w.latency
                )));
            }
            w.qpos = state[..nq].iter().map(|&x| x as f32).collect();
            w.qvel = state[nq..nq + nv].iter().map(|&x| x as f32).collect();
            w.torso_x = state[nq + nv] as f32;
            w.ret = ret[i] as f32;
            w.steps = c[6] as u32;
            w.counter = reset.counter;
            w.episode_counter = episode.counter;
            w.noise_counter = noise.counter;
            w.head = c[8] as u32;
            w.delay = delay.to_vec();
            w.last_actions = hist[i * self.hist * nu..(i + 1) * self.hist * nu].to_vec();
            worlds.push(w);
        }
        self.write_worlds(&worlds)?;
        let physics = snap.f32(&format!("{p}.obs"), n * self.obs_dim)?;
        let obs = &join_rows(physics, self.obs_dim, hist, self.hist * nu)[..];
        let g = self.gpu;
        g.write(View::new(&self.obs, 0, obs.len()), obs)?;
        g.write(View::new(&self.obs, obs.len(), obs.len()), obs)?;
        g.fill(View::new(&self.out, 0, 5 * n), 0.0)
    }
}
