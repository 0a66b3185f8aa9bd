//! `cheetah`, `hopper` and `ant`: Gymnasium's `HalfCheetah-v5`, `Hopper-v5` and `Ant-v5`
//! (`include_cfrc_ext_in_observation=False`) on swarmrl's own MuJoCo-faithful physics
//! ([`crate::sim`]), in MuJoCo's z-up frame, with the models' own timestep and frame skip.
//!
//! Observations, rewards, termination and reset noise follow the Gymnasium v5 sources term by
//! term, so a policy trained here runs unchanged in Gymnasium:
//!
//! | env | obs | reward | terminates when | reset noise |
//! |---|---|---|---|---|
//! | cheetah | `qpos[1:]`, `qvel` (17) | `ẋ − 0.1‖a‖²` | never | qpos `U(±0.1)`, qvel `0.1·N(0,1)` |
//! | hopper | `qpos[1:]`, `clip(qvel, ±10)` (11) | `ẋ + 1·healthy − 0.001‖a‖²` | unhealthy: z ≤ 0.7, \|angle\| ≥ 0.2 or \|state\| ≥ 100 | qpos and qvel `U(±0.005)` |
//! | ant | `qpos[2:]`, `qvel` (27) | `ẋ + 1·healthy − 0.5‖a‖² − 5·10⁻⁴‖clip(cfrc_ext, ±1)‖²` | unhealthy: z ∉ [0.2, 1] or a non-finite state | qpos `U(±0.1)`, qvel `0.1·N(0,1)` |
//!
//! `ẋ` is the torso's x displacement over the env step divided by its duration. Truncation
//! (1000 steps), action clipping, observation noise and latency are [`Vectorized`]'s.
//! Randomisation: mass scale (every body), friction (a multiplier of the model's sliding
//! friction, nominal 1), extra damping on the actuated joints, and actuator gain.
//!
//! A world whose state stops being finite (an exploding policy) ends its episode as terminated
//! and starts a new one.

use std::sync::Arc;

use glam::{DQuat, Quat, Vec3};

use super::randomize::Sample;
use super::vectorized::Env;
use super::{BodyShape, BoxSpace, Shape};
use crate::rng::Stream;
use crate::sim::model::GeomType;
use crate::sim::{self, Data, Model, Params};

/// Gymnasium's `TimeLimit` for the v5 locomotion envs.
pub const MAX_EPISODE_STEPS: u32 = 1000;

/// The env names this module provides.
pub const NAMES: &[&str] = &["cheetah", "hopper", "ant"];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    Cheetah,
    Hopper,
    Ant,
}

impl Task {
    pub fn from_name(name: &str) -> Option<Task> {
        match name {
            "cheetah" => Some(Task::Cheetah),
            "hopper" => Some(Task::Hopper),
            "ant" => Some(Task::Ant),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Task::Cheetah => "cheetah",
            Task::Hopper => "hopper",
            Task::Ant => "ant",
        }
    }
    /// Leading qpos entries left out of the observation (the root's ground position).
    pub(crate) fn excluded(self) -> usize {
        match self {
            Task::Ant => 2,
            _ => 1,
        }
    }
    pub(crate) fn ctrl_cost_weight(self) -> f64 {
        match self {
            Task::Cheetah => 0.1,
            Task::Hopper => 1e-3,
            Task::Ant => 0.5,
        }
    }
    pub(crate) fn reset_noise(self) -> f64 {
        match self {
            Task::Hopper => 5e-3,
            _ => 0.1,
        }
    }
}

/// The compiled model of `task`, loaded once per process and shared by every world.
pub fn model(task: Task) -> Arc<Model> {
    use std::sync::OnceLock;
    static MODELS: [OnceLock<Arc<Model>>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    MODELS[task as usize]
        .get_or_init(|| {
            // The built-in files are checked by the test suite; a failure here is a build defect.
            Arc::new(sim::builtin_model(task.name()).expect("built-in model parses"))
        })
        .clone()
}

/// One world of a locomotion task.
pub struct Robot {
    task: Task,
    model: Arc<Model>,
    data: Data,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    ctrl: Vec<f64>,
    params: Params,
    /// Where the ant's forward reward measures from: Gymnasium reads the torso's `xpos`, which
    /// after an RK4 `mj_step` is the last stage's (state `q₀ ⊕ h·v₃`), not the new `qpos`.
    torso_x: f64,
    /// Worlds that faulted (non-finite state) since this env was made.
    pub faults: u64,
}

impl Robot {
    pub fn new(task: Task) -> Robot {
        let model = model(task);
        Robot {
            task,
            data: Data::new(&model),
            qpos: model.qpos0.clone(),
            qvel: vec![0.0; model.nv],
            ctrl: vec![0.0; model.nu],
            params: Params::default(),
            torso_x: 0.0,
            model,
            faults: 0,
        }
    }

    pub fn qpos(&self) -> &[f64] {
        &self.qpos
    }
    pub fn qvel(&self) -> &[f64] {
        &self.qvel
    }
    /// Sets the physical state directly (tests, comparisons with MuJoCo).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.qpos.copy_from_slice(qpos);
        self.qvel.copy_from_slice(qvel);
        self.torso_x = qpos[0];
    }

    /// The observation of the current state.
    pub fn observe_into(&self, obs: &mut [f32]) {
        let skip = self.task.excluded();
        let np = self.qpos.len() - skip;
        for (o, q) in obs[..np].iter_mut().zip(&self.qpos[skip..]) {
            *o = *q as f32;
        }
        for (o, v) in obs[np..].iter_mut().zip(&self.qvel) {
            *o = match self.task {
                Task::Hopper => v.clamp(-10.0, 10.0),
                _ => *v,
            } as f32;
        }
    }

    fn healthy(&self) -> bool {
        let q = &self.qpos;
        match self.task {
            Task::Cheetah => true,
            Task::Hopper => {
                let state_ok = q[2..].iter().chain(&self.qvel).all(|x| *x > -100.0 && *x < 100.0);
                state_ok && q[1] > 0.7 && q[2] > -0.2 && q[2] < 0.2
            }
            Task::Ant => {
                let finite = q.iter().chain(&self.qvel).all(|x| x.is_finite());
                finite && (0.2..=1.0).contains(&q[2])
            }
        }
    }

    /// Advances one env step under `action` (already clipped); returns the reward and whether
    /// the episode terminated, with every reward term as Gymnasium computes it.
    pub fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        for (c, a) in self.ctrl.iter_mut().zip(action) {
            *c = *a as f64;
        }
        let m = &*self.model;
        let x_before = match self.task {
            Task::Ant => self.torso_x,
            _ => self.qpos[0],
        };
        for _ in 0..m.opt.frame_skip {
            let r = sim::step(
                m,
                &mut self.data,
                &mut self.qpos,
                &mut self.qvel,
                &self.ctrl,
                &self.params,
            );
            if r.is_err() {
                self.faults += 1;
                return (0.0, true);
            }
        }
        let x_after = match self.task {
            Task::Ant => self.data.xpos[1].x,
            _ => self.qpos[0],
        };
        self.torso_x = x_after;
        let forward = (x_after - x_before) / m.dt();
        let ctrl_cost = self.task.ctrl_cost_weight() * self.ctrl.iter().map(|a| a * a).sum::<f64>();
        let healthy = self.healthy();
        let reward = match self.task {
            Task::Cheetah => forward - ctrl_cost,
            Task::Hopper => forward + if healthy { 1.0 } else { 0.0 } - ctrl_cost,
            Task::Ant => {
                sim::contact_wrenches(m, &mut self.data);
                let contact: f64 = self
                    .data
                    .cfrc_ext
                    .iter()
                    .flat_map(|f| f.torque.to_array().into_iter().chain(f.force.to_array()))
                    .map(|x| x.clamp(-1.0, 1.0).powi(2))
                    .sum();
                forward + if healthy { 1.0 } else { 0.0 } - ctrl_cost - 5e-4 * contact
            }
        };
        (reward, !healthy)
    }
}

impl Env for Robot {
    fn observation_space(&self) -> BoxSpace {
        let dim = self.model.nq - self.task.excluded() + self.model.nv;
        BoxSpace::uniform(dim, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> BoxSpace {
        let (low, high) = self
            .model
            .actuators
            .iter()
            .map(|a| {
                let [lo, hi] = a.ctrlrange.unwrap_or([-1.0, 1.0]);
                (lo as f32, hi as f32)
            })
            .unzip();
        BoxSpace::new(low, high)
    }
    fn max_episode_steps(&self) -> u32 {
        MAX_EPISODE_STEPS
    }
    fn set_params(&mut self, p: &Sample) {
        self.params = Params {
            mass_scale: p.mass_scale as f64,
            friction_scale: p.friction as f64,
            extra_damping: p.joint_damping as f64,
            gain_scale: p.actuator_gain as f64,
        };
    }
    fn reset(&mut self, rng: &mut Stream, obs: &mut [f32]) {
        let noise = self.task.reset_noise();
        let m = &*self.model;
        for (q, q0) in self.qpos.iter_mut().zip(&m.qpos0) {
            *q = q0 + rng.uniform(-noise as f32, noise as f32) as f64;
        }
        for v in self.qvel.iter_mut() {
            *v = match self.task {
                Task::Hopper => rng.uniform(-noise as f32, noise as f32) as f64,
                _ => noise * rng.normal() as f64,
            };
        }
        self.torso_x = self.qpos[0];
        self.observe_into(obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let (reward, terminated) = self.advance(action);
        if self.qpos.iter().chain(&self.qvel).all(|x| x.is_finite()) {
            self.observe_into(obs);
        }
        (reward as f32, terminated)
    }
    fn heavy(&self) -> bool {
        true
    }
    /// `qpos`, `qvel` and the torso x the next forward reward measures from: everything a
    /// step depends on besides the episode's parameters.
    fn physics_state(&self) -> Option<Vec<f64>> {
        let mut s = Vec::with_capacity(self.qpos.len() + self.qvel.len() + 1);
        s.extend_from_slice(&self.qpos);
        s.extend_from_slice(&self.qvel);
        s.push(self.torso_x);
        Some(s)
    }
    fn set_physics_state(&mut self, state: &[f64]) -> bool {
        let (nq, nv) = (self.qpos.len(), self.qvel.len());
        if state.len() != nq + nv + 1 {
            return false;
        }
        self.qpos.copy_from_slice(&state[..nq]);
        self.qvel.copy_from_slice(&state[nq..nq + nv]);
        self.torso_x = state[nq + nv];
        true
    }
    /// Capsules and spheres at their geom frames, in the renderer's y-up frame (MuJoCo's
    /// `(x, y, z)` is `(x, z, -y)` there).
    fn bodies(&self) -> Vec<BodyShape> {
        let m = &*self.model;
        let mut d = Data::new(m);
        sim::kinematics::kinematics(m, &mut d, &self.qpos);
        let to_y_up = DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2);
        m.geoms
            .iter()
            .enumerate()
            .filter(|(_, g)| g.kind != GeomType::Plane)
            .map(|(i, g)| {
                let p = d.geom_xpos[i];
                let rot = to_y_up * DQuat::from_mat3(&d.geom_xmat[i]);
                let shape = match g.kind {
                    GeomType::Capsule => Shape::Capsule {
                        half_height: g.size[1] as f32,
                        radius: g.size[0] as f32,
                        axis: 2,
                    },
                    _ => Shape::Ball { radius: g.size[0] as f32 },
                };
                BodyShape {
                    pos: Vec3::new(p.x as f32, p.z as f32, -p.y as f32),
                    rot: Quat::from_xyzw(rot.x as f32, rot.y as f32, rot.z as f32, rot.w as f32),
                    shape,
                }
            })
            .collect()
    }
}
