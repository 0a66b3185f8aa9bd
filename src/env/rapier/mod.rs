//! Locomotion robots on Rapier (CPU): each env is one `PhysicsWorld` holding one articulated
//! robot on a flat floor, and `Vectorized` steps the worlds in parallel with rayon.
//!
//! Conventions shared by every robot here:
//! - Rapier's frame: **y is up**, x is forward. (MuJoCo's robots are z-up; a MuJoCo position
//!   `(x, y, z)` is `(x, z, -y)` here, and a MuJoCo hinge about +y is a hinge about -z.)
//! - The robot is one multibody (reduced coordinates, Featherstone), so joints cannot drift
//!   apart. Each actuated joint is a torque motor, MuJoCo's `<motor gear=…>`: torque =
//!   gear · gain · a with a ∈ [-1, 1], applied as equal and opposite torques on the two links
//!   about the joint axis, held constant over the frame-skip substeps. (Rapier's joint motors
//!   are velocity/position servos solved as constraints; a torque actuator is what the
//!   MuJoCo tasks and their reward's control cost assume.)
//! - Densities are 1000 kg/m³, MuJoCo's default, so masses match the MuJoCo models' geometry.
//! - A reset rebuilds the world from scratch, so that no solver warm-start or contact cache of
//!   the previous episode leaks into the next, and the randomised mass and friction are simply
//!   build inputs. It costs about as much as one physics step.

pub mod ant;
pub mod cheetah;
pub mod hopper;

use rapier3d::prelude::*;

use super::{BodyShape, Shape};
use crate::rng::Stream;

/// MuJoCo's default density, kg/m³.
pub const DENSITY: f32 = 1000.0;

/// The envs built on Rapier worlds, which [`solver_substeps`] applies to.
pub const ROBOTS: &[&str] = &["cheetah-rapier", "ant-rapier", "hopper-rapier"];

/// Rapier's solver substeps per physics step, its default. Each substep rebuilds and factors
/// the articulation's mass matrix, most of a step's cost.
pub const DEFAULT_SOLVER_SUBSTEPS: usize = 4;

/// The environment variable that overrides [`DEFAULT_SOLVER_SUBSTEPS`], for measuring how a
/// result depends on the solver (1 runs a cheetah about 2.7 times as fast, less accurately).
pub const SUBSTEPS_VAR: &str = "SWARMRL_RAPIER_SUBSTEPS";

/// The substeps of this process's Rapier worlds once decided (0 until then).
static SUBSTEPS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The substeps [`SUBSTEPS_VAR`] asks for: `None` when unset, an error when not an integer in
/// 1..=256.
fn substeps_from_env() -> crate::error::Result<Option<usize>> {
    match std::env::var(SUBSTEPS_VAR) {
        Err(_) => Ok(None),
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) if (1..=256).contains(&n) => Ok(Some(n)),
            _ => Err(crate::error::Error::Config(format!(
                "{SUBSTEPS_VAR}={v:?} is not an integer in 1..=256"
            ))),
        },
    }
}

/// Fixes the process's substeps at `n`, or reports the value already fixed.
fn decide(n: usize) -> usize {
    use std::sync::atomic::Ordering;
    match SUBSTEPS.compare_exchange(0, n, Ordering::AcqRel, Ordering::Acquire) {
        Ok(_) => {
            if n != DEFAULT_SOLVER_SUBSTEPS {
                eprintln!(
                    "swarmrl: Rapier solver substeps {n} (the default is \
                     {DEFAULT_SOLVER_SUBSTEPS}): results compare only at equal substeps"
                );
            }
            n
        }
        Err(current) => current,
    }
}

/// The solver substeps every Rapier world of this process uses: fixed by the first of
/// [`use_solver_substeps`] (a run's `run.rapier_substeps`) and this call, from
/// [`SUBSTEPS_VAR`] if set, else the default, so that all the worlds of a process agree.
pub fn solver_substeps() -> crate::error::Result<usize> {
    match SUBSTEPS.load(std::sync::atomic::Ordering::Acquire) {
        0 => Ok(decide(substeps_from_env()?.unwrap_or(DEFAULT_SOLVER_SUBSTEPS))),
        n => Ok(n),
    }
}

/// Fixes the process's substeps for a run that asks for `requested` (`None`: whatever
/// [`solver_substeps`] gives) and returns them. Asking for a count that [`SUBSTEPS_VAR`] or an
/// earlier world contradicts is an error naming both, since the run would silently get other
/// physics.
pub fn use_solver_substeps(requested: Option<usize>) -> crate::error::Result<usize> {
    let Some(n) = requested else { return solver_substeps() };
    let err = |why: String| Err(crate::error::Error::Config(why));
    if !(1..=256).contains(&n) {
        return err(format!(
            "run.rapier_substeps = {n} is not in 0..=256 (0: {SUBSTEPS_VAR} or 4)"
        ));
    }
    if let Some(m) = substeps_from_env()?.filter(|&m| m != n) {
        return err(format!(
            "run.rapier_substeps = {n}, but {SUBSTEPS_VAR}={m}; unset the variable to use the run's"
        ));
    }
    match decide(n) {
        current if current == n => Ok(n),
        current => err(format!(
            "run.rapier_substeps = {n}, but this process already steps Rapier worlds with {current}"
        )),
    }
}

/// One actuated hinge: the link it moves, the link it pushes against, its gear.
#[derive(Clone, Copy, Debug)]
pub struct Actuator {
    pub joint: MultibodyJointHandle,
    pub child: RigidBodyHandle,
    pub parent: RigidBodyHandle,
    /// N·m per unit action.
    pub gear: f32,
}

/// A robot's world and the handles its env needs.
pub struct Robot {
    pub world: PhysicsWorld,
    pub torso: RigidBodyHandle,
    pub actuators: Vec<Actuator>,
    pub gain: f32,
}

/// A world with y-up gravity of 9.81 m/s², physics step `dt`, and a flat floor (top face at
/// y = 0) with friction `friction`.
pub fn new_world(dt: f32, friction: f32) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, -9.81, 0.0);
    world.integration_parameters.dt = dt;
    world.integration_parameters.num_solver_iterations =
        solver_substeps().unwrap_or(DEFAULT_SOLVER_SUBSTEPS);
    let floor = ColliderBuilder::cuboid(1000.0, 0.5, 1000.0)
        .translation(Vector::new(0.0, -0.5, 0.0))
        .friction(friction);
    world.insert_collider(floor, None);
    world
}

/// The torso's planar root: a 3-dof joint (slide x, slide y, hinge about z) from the fixed
/// `anchor` to the torso at `pos`, so the out-of-plane dofs do not exist rather than being
/// constrained. Call [`free_planar_root`] once the robot is finished.
pub fn planar_root(
    world: &mut PhysicsWorld,
    anchor: RigidBodyHandle,
    torso: RigidBodyHandle,
    pos: Vector,
) -> MultibodyJointHandle {
    let planar = GenericJointBuilder::new(
        JointAxesMask::LIN_Z | JointAxesMask::ANG_X | JointAxesMask::ANG_Y,
    )
    .local_anchor1(pos)
    .build();
    world.insert_multibody_joint(anchor, torso, planar).expect("anchor → torso is a valid chain")
}

/// Clears the planar root's default damping: the torso moves freely in the plane.
pub fn free_planar_root(world: &mut PhysicsWorld, root: MultibodyJointHandle) {
    let (mb, link) = world.multibody_joints.get_mut(root).expect("the root joint exists");
    let dof = mb.link(link).expect("the link of a live joint exists").assembly_id();
    for k in 0..3 {
        mb.damping_mut()[dof + k] = 0.0;
    }
}

/// `(x, y, angle)` of a planar root's coordinates, relative to where it was built, and their
/// velocities.
pub fn planar_state(world: &PhysicsWorld, root: MultibodyJointHandle) -> ([f32; 3], [f32; 3]) {
    let (mb, link) =
        world.multibody_joints.get(root).expect("the root joint lives as long as the robot");
    let link = mb.link(link).expect("the link of a live joint exists");
    let q = link.joint().coords();
    let v = mb.joint_velocity(link);
    ([q[0], q[1], q[5]], [v[0], v[1], v[2]])
}

/// A capsule collider between two points of its body's frame.
pub fn capsule(a: Vector, b: Vector, radius: f32, density: f32, friction: f32) -> Collider {
    ColliderBuilder::capsule_from_endpoints(a, b, radius)
        .density(density)
        .friction(friction)
        .build()
}

impl Robot {
    /// Writes the actuator torques for `action` (one entry per actuator, already in [-1, 1]).
    pub fn apply_action(&mut self, action: &[f32]) {
        let bodies = &mut self.world.bodies;
        for act in &self.actuators {
            bodies[act.child].reset_torques(false);
            bodies[act.parent].reset_torques(false);
        }
        for (act, &a) in self.actuators.iter().zip(action) {
            let (mb, link) = self
                .world
                .multibody_joints
                .get(act.joint)
                .expect("actuator joints are created with the robot and never removed");
            let link = mb.link(link).expect("the link of a live joint exists");
            let frame = link.joint().data.local_frame1;
            // The hinge axis is the x axis of the joint frame on the parent.
            let axis = *bodies[act.parent].rotation() * (frame.rotation * Vector::X);
            let torque = axis * (act.gear * self.gain * a);
            bodies[act.child].add_torque(torque, true);
            bodies[act.parent].add_torque(-torque, true);
        }
    }

    /// Advances the world `substeps` physics steps.
    pub fn simulate(&mut self, substeps: u32) {
        for _ in 0..substeps {
            self.world.step();
        }
    }

    /// Angle (rad) and angular velocity (rad/s) of hinge `i`.
    pub fn hinge(&self, i: usize) -> (f32, f32) {
        let (mb, link) = self
            .world
            .multibody_joints
            .get(self.actuators[i].joint)
            .expect("actuator joints are created with the robot and never removed");
        let link = mb.link(link).expect("the link of a live joint exists");
        (link.joint().coords()[3], mb.joint_velocity(link)[0])
    }

    /// Turns off collisions between links of the robot, sets every hinge's passive damping
    /// (N·m·s/rad), spring stiffness (N·m/rad, rest at 0) and armature (kg·m²), and perturbs
    /// the initial generalized state: each coordinate (root and hinges) by U(-pos_noise,
    /// pos_noise), each velocity by vel_noise · N(0, 1), as Gymnasium's MuJoCo resets do. A
    /// free-floating root takes its pose from its rigid body at every step, so its coordinate
    /// noise has no effect: perturb the torso's initial pose instead (as `ant` does).
    pub fn finish(
        &mut self,
        hinge_params: &[(f32, f32)],
        armature: f32,
        extra_damping: f32,
        pos_noise: f32,
        vel_noise: f32,
        rng: &mut Stream,
    ) {
        let world = &mut self.world;
        // Every actuator belongs to the one multibody; find each hinge's link and dof first.
        let hinges: Vec<(usize, usize)> = self
            .actuators
            .iter()
            .map(|act| {
                let (mb, link) = world.multibody_joints.get(act.joint).expect("just created");
                (link, mb.link(link).expect("the link of a live joint exists").assembly_id())
            })
            .collect();
        let (mb, _) =
            world.multibody_joints.get_mut(self.actuators[0].joint).expect("just created");
        mb.set_self_contacts_enabled(false);
        for (&(link, dof), &(stiffness, damping)) in hinges.iter().zip(hinge_params) {
            mb.damping_mut()[dof] = damping + extra_damping;
            mb.armature_mut()[dof] = armature;
            mb.link_mut(link)
                .expect("the link of a live joint exists")
                .joint
                .set_spring(3, stiffness, 0.0);
        }
        let ndofs = mb.ndofs();
        let disp: Vec<f32> = (0..ndofs).map(|_| rng.uniform(-pos_noise, pos_noise)).collect();
        mb.apply_displacements(&disp);
        let mut vel = mb.generalized_velocity_mut();
        for k in 0..ndofs {
            vel[k] = vel_noise * rng.normal();
        }
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, true);
    }

    /// The robot's colliders as drawable primitives (the floor left out).
    pub fn bodies(&self) -> Vec<BodyShape> {
        let mut out = Vec::new();
        for (_, collider) in self.world.colliders.iter() {
            if collider.parent().is_none() {
                continue;
            }
            let pose = collider.position();
            let shape = collider.shape();
            if let Some(c) = shape.as_capsule() {
                let (a, b) = (pose * c.segment.a, pose * c.segment.b);
                let dir = (b - a).normalize_or(Vector::Y);
                out.push(BodyShape {
                    pos: (a + b) * 0.5,
                    rot: glam::Quat::from_rotation_arc(glam::Vec3::Y, dir),
                    shape: Shape::Capsule {
                        half_height: (b - a).length() * 0.5,
                        radius: c.radius,
                        axis: 1,
                    },
                });
            } else if let Some(ball) = shape.as_ball() {
                out.push(BodyShape {
                    pos: pose.translation,
                    rot: pose.rotation,
                    shape: Shape::Ball { radius: ball.radius },
                });
            } else if let Some(cub) = shape.as_cuboid() {
                out.push(BodyShape {
                    pos: pose.translation,
                    rot: pose.rotation,
                    shape: Shape::Cuboid { half_extents: cub.half_extents },
                });
            }
        }
        out
    }
}
