//! `hopper`: a planar one-legged hopper after Gymnasium's `Hopper-v5` (`hopper.xml`), on Rapier:
//! balance with termination, where `cheetah` never falls.
//!
//! - **Body.** Four capsules stacked as in `hopper.xml`, density 1000 kg/m³ (≈ 3.5 kg in all):
//!   torso from y = 1.45 to 1.05 m (radius 0.05), thigh 1.05 → 0.6 (0.05), leg 0.6 → 0.1
//!   (0.04), and a foot along x from −0.13 to 0.26 at y = 0.1 (0.06). Friction 0.9, the foot's
//!   2.0, combined with the floor's by the larger (MuJoCo's rule; Rapier's default averages).
//! - **Planar.** The torso hangs on a fixed anchor by a 3-dof joint (slide x, slide y, hinge
//!   about z), as `cheetah`'s.
//! - **Timing.** Physics dt = 0.002 s, frame skip 4: one env step is 0.008 s (as MuJoCo's).
//! - **Joints** (rad; hinges about +z, the XML's axis −y; damping 1 N·m·s/rad and armature 1 kg·m²
//!   as the XML's default class), in action order:
//!
//!   | # | joint | range        | gear |
//!   |---|-------|--------------|------|
//!   | 0 | thigh | [−2.618, 0]  | 200  |
//!   | 1 | leg   | [−2.618, 0]  | 200  |
//!   | 2 | foot  | [−0.785, 0.785] | 200 |
//!
//! - **Observation** (11): `[rootz, rootangle, thigh, leg, foot, rootx_vel, rootz_vel,
//!   rootangle_vel, thigh_vel, leg_vel, foot_vel]`, Gymnasium's `qpos[1:]` then `qvel` clipped to
//!   ±10; rootz is the torso centre's height (1.25 m at rest, as the XML's `ref`).
//! - **Reward** = Δx/dt + 1 (while healthy) − 0.001·‖a‖².
//! - **Termination** when unhealthy: rootz ≤ 0.7, |rootangle| ≥ 0.2, or any of the angles and
//!   velocities beyond ±100 (Hopper-v5's `healthy_*` ranges). Truncated at 1000 steps.
//! - **Reset**: every coordinate and velocity + U(−0.005, 0.005).
//! - **Randomisation**: as `cheetah`'s (mass, friction, extra damping, gain; noise and latency
//!   by `Vectorized`).

use rapier3d::prelude::*;

use super::{
    capsule, free_planar_root, new_world, planar_root, planar_state, Actuator, Robot, DENSITY,
};
use crate::env::randomize::Sample;
use crate::env::vectorized::Env;
use crate::env::{BodyShape, BoxSpace};
use crate::rng::Stream;

pub const PHYSICS_DT: f32 = 0.002;
pub const FRAME_SKIP: u32 = 4;
pub const DT: f32 = PHYSICS_DT * FRAME_SKIP as f32;
pub const OBS_DIM: usize = 11;
pub const ACT_DIM: usize = 3;
pub const MAX_EPISODE_STEPS: u32 = 1000;
pub const CTRL_COST_WEIGHT: f32 = 1e-3;
pub const HEALTHY_REWARD: f32 = 1.0;
pub const FRICTION: f32 = 0.9;
/// The torso centre's height at rest, m.
pub const TORSO_HEIGHT: f32 = 1.25;
pub const HEALTHY_Z_MIN: f32 = 0.7;
pub const HEALTHY_ANGLE: f32 = 0.2;
pub const HEALTHY_STATE: f32 = 100.0;
pub const VELOCITY_CLIP: f32 = 10.0;
const GEAR: f32 = 200.0;
const DAMPING: f32 = 1.0;
const ARMATURE: f32 = 1.0;
const RESET_NOISE: f32 = 5e-3;

/// One link below the torso: hinge height, the capsule's ends relative to the hinge, radius,
/// range, friction.
struct Link {
    hinge_y: f32,
    from: [f32; 2],
    to: [f32; 2],
    radius: f32,
    range: [f32; 2],
    friction: f32,
}

#[rustfmt::skip]
const LINKS: [Link; ACT_DIM] = [
    Link { hinge_y: 1.05, from: [0.0, 0.0],   to: [0.0, -0.45], radius: 0.05, range: [-2.618, 0.0],    friction: FRICTION },
    Link { hinge_y: 0.6,  from: [0.0, 0.0],   to: [0.0, -0.5],  radius: 0.04, range: [-2.618, 0.0],    friction: FRICTION },
    Link { hinge_y: 0.1,  from: [-0.13, 0.0], to: [0.26, 0.0],  radius: 0.06, range: [-0.785, 0.785], friction: 2.0 },
];

/// A capsule whose friction with the floor is the larger of the two, as in MuJoCo.
fn link_capsule(a: Vector, b: Vector, radius: f32, density: f32, friction: f32) -> Collider {
    let mut c = capsule(a, b, radius, density, friction);
    c.set_friction_combine_rule(CoefficientCombineRule::Max);
    c
}

pub struct Hopper {
    robot: Robot,
    root: MultibodyJointHandle,
    params: Sample,
}

impl Default for Hopper {
    fn default() -> Self {
        Self::new()
    }
}

impl Hopper {
    /// A hopper at rest; `Env::reset` rebuilds it with noise.
    pub fn new() -> Self {
        let (robot, root) = build(&Sample::NOMINAL, None);
        Hopper { robot, root, params: Sample::NOMINAL }
    }

    /// `(x, height, angle)` of the torso's planar joint, height absolute, and their velocities.
    pub fn root_state(&self) -> ([f32; 3], [f32; 3]) {
        let (q, v) = planar_state(&self.robot.world, self.root);
        ([q[0], TORSO_HEIGHT + q[1], q[2]], v)
    }

    fn torso_x(&self) -> f32 {
        self.robot.world.bodies[self.robot.torso].translation().x
    }

    /// The observation before the velocity clip, which the health check reads.
    fn state(&self) -> [f32; OBS_DIM] {
        let (q, v) = self.root_state();
        let mut s = [0.0; OBS_DIM];
        s[..2].copy_from_slice(&q[1..]);
        s[5..8].copy_from_slice(&v);
        for i in 0..ACT_DIM {
            let (angle, vel) = self.robot.hinge(i);
            s[2 + i] = angle;
            s[8 + i] = vel;
        }
        s
    }

    fn is_healthy(s: &[f32; OBS_DIM]) -> bool {
        let (z, angle) = (s[0], s[1]);
        // Hopper-v5's state_vector()[2:]: the angles and every velocity.
        let state_ok = s[1..].iter().all(|x| x.abs() < HEALTHY_STATE);
        state_ok && z > HEALTHY_Z_MIN && angle.abs() < HEALTHY_ANGLE
    }

    fn observe(s: &[f32; OBS_DIM], obs: &mut [f32]) {
        obs.copy_from_slice(s);
        for v in &mut obs[5..] {
            *v = v.clamp(-VELOCITY_CLIP, VELOCITY_CLIP);
        }
    }
}

fn build(params: &Sample, rng: Option<&mut Stream>) -> (Robot, MultibodyJointHandle) {
    let friction = FRICTION * params.friction;
    let density = DENSITY * params.mass_scale;
    let mut world = new_world(PHYSICS_DT, friction);
    let v = |p: [f32; 2]| Vector::new(p[0], p[1], 0.0);
    let anchor = world.insert_body(RigidBodyBuilder::fixed());
    let torso_pos = Vector::new(0.0, TORSO_HEIGHT, 0.0);
    let torso = world.insert_body(RigidBodyBuilder::dynamic().translation(torso_pos));
    world.insert_collider(
        link_capsule(v([0.0, 0.2]), v([0.0, -0.2]), 0.05, density, friction),
        Some(torso),
    );
    let root = planar_root(&mut world, anchor, torso, torso_pos);
    let (mut parent, mut parent_y) = (torso, TORSO_HEIGHT);
    let mut actuators = Vec::with_capacity(ACT_DIM);
    for link in &LINKS {
        let origin = Vector::new(0.0, link.hinge_y, 0.0);
        let body = world.insert_body(RigidBodyBuilder::dynamic().translation(origin));
        world.insert_collider(
            link_capsule(
                v(link.from),
                v(link.to),
                link.radius,
                density,
                link.friction * params.friction,
            ),
            Some(body),
        );
        let hinge = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(Vector::new(0.0, link.hinge_y - parent_y, 0.0))
            .local_anchor2(Vector::ZERO)
            .limits(link.range);
        let joint = world.insert_multibody_joint(parent, body, hinge).expect("a chain");
        actuators.push(Actuator { joint, child: body, parent, gear: GEAR });
        (parent, parent_y) = (body, link.hinge_y);
    }
    let mut robot = Robot { world, torso, actuators, gain: params.actuator_gain };
    let mut no_noise = Stream::new(0, 0);
    let (noise, rng) = match rng {
        Some(rng) => (RESET_NOISE, rng),
        None => (0.0, &mut no_noise),
    };
    // Hopper-v5 draws velocity noise uniformly too; `finish` draws σ·N(0, 1), so σ is the
    // uniform's standard deviation, (2·0.005)/√12.
    let vel_sigma = noise / 3f32.sqrt();
    robot.finish(&[(0.0, DAMPING); ACT_DIM], ARMATURE, params.joint_damping, noise, vel_sigma, rng);
    free_planar_root(&mut robot.world, root);
    (robot, root)
}

impl Env for Hopper {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(OBS_DIM, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(ACT_DIM, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> u32 {
        MAX_EPISODE_STEPS
    }
    fn set_params(&mut self, params: &Sample) {
        self.params = *params;
    }
    fn reset(&mut self, rng: &mut Stream, obs: &mut [f32]) {
        let (robot, root) = build(&self.params, Some(rng));
        self.robot = robot;
        self.root = root;
        Self::observe(&self.state(), obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let x_before = self.torso_x();
        self.robot.apply_action(action);
        self.robot.simulate(FRAME_SKIP);
        let forward_velocity = (self.torso_x() - x_before) / DT;
        let ctrl_cost = CTRL_COST_WEIGHT * action.iter().map(|a| a * a).sum::<f32>();
        let s = self.state();
        let healthy = Self::is_healthy(&s);
        Self::observe(&s, obs);
        let reward = forward_velocity + if healthy { HEALTHY_REWARD } else { 0.0 } - ctrl_cost;
        (reward, !healthy)
    }
    fn heavy(&self) -> bool {
        true
    }
    fn bodies(&self) -> Vec<BodyShape> {
        self.robot.bodies()
    }
}
