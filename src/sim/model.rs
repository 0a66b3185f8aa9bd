//! The constant part of a simulation, shared by every world: bodies, joints, geoms, actuators
//! and options, as MuJoCo's `mjModel` holds them once compiled.
//!
//! Models are read from swarmrl's own JSON format (`assets/models/*.json`, written from MuJoCo's
//! compiled values by `scripts/gen_robot_models.py`). The loader accepts the subset the
//! locomotion robots use (hinge, slide and free joints; plane, sphere and capsule geoms; motor
//! actuators on joints; one kinematic tree) and names anything else with what is supported.

use glam::{DMat3, DQuat, DVec3};
use serde::Deserialize;

use crate::error::{Error, Result};

/// Joint kinds, as MuJoCo's `mjtJoint`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointType {
    /// Six dofs: world position (3) and a unit quaternion (4 qpos, 3 dofs of angular velocity in
    /// the body's own frame).
    Free,
    Slide,
    Hinge,
}

impl JointType {
    pub fn nq(self) -> usize {
        match self {
            JointType::Free => 7,
            _ => 1,
        }
    }
    pub fn nv(self) -> usize {
        match self {
            JointType::Free => 6,
            _ => 1,
        }
    }
}

/// Geom kinds, as MuJoCo's `mjtGeom`. The order is MuJoCo's, which orders collision pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum GeomType {
    Plane,
    Sphere,
    Capsule,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integrator {
    /// Semi-implicit Euler; dof damping is integrated implicitly (MuJoCo's `eulerdamp`).
    Euler,
    /// Classic fourth-order Runge–Kutta over (qpos, qvel).
    Rk4,
}

#[derive(Clone, Debug)]
pub struct Options {
    /// Seconds per physics step.
    pub timestep: f64,
    /// Physics steps per env step.
    pub frame_skip: usize,
    pub gravity: DVec3,
    pub integrator: Integrator,
    /// MuJoCo's `impratio`: the ratio of frictional to normal constraint impedance.
    pub impratio: f64,
    /// Newton iterations at most per constraint solve.
    pub iterations: usize,
    /// MuJoCo's solver tolerance; the solve stops when its relative improvement falls below it.
    pub tolerance: f64,
}

#[derive(Clone, Debug)]
pub struct Body {
    pub name: String,
    pub parent: usize,
    /// Frame offset and rotation relative to the parent's frame.
    pub pos: DVec3,
    pub quat: DQuat,
    /// Centre of mass and principal-axis rotation in the body frame.
    pub ipos: DVec3,
    pub iquat: DQuat,
    pub mass: f64,
    /// Principal moments of inertia about the centre of mass.
    pub inertia: DVec3,
    /// MuJoCo's `body_invweight0`: mean inverse translational and rotational inertia at qpos0,
    /// the scale of the constraint regulariser for contacts on this body.
    pub invweight0: [f64; 2],
    /// The joints on this body, in order.
    pub joints: std::ops::Range<usize>,
    /// The dofs of this body's joints.
    pub dofs: std::ops::Range<usize>,
}

#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub kind: JointType,
    pub body: usize,
    pub qpos_adr: usize,
    pub dof_adr: usize,
    /// Anchor and axis in the body frame.
    pub pos: DVec3,
    pub axis: DVec3,
    /// `Some([lo, hi])` for a limited joint.
    pub range: Option<[f64; 2]>,
    pub margin: f64,
    pub solref: [f64; 2],
    pub solimp: [f64; 5],
    pub stiffness: f64,
    pub springref: f64,
}

#[derive(Clone, Debug)]
pub struct Dof {
    pub body: usize,
    pub joint: usize,
    /// The dof this one moves with (the previous dof in the chain to the root), if any.
    pub parent: Option<usize>,
    pub armature: f64,
    pub damping: f64,
    /// MuJoCo's `dof_invweight0`, the regulariser scale for a limit on this dof.
    pub invweight0: f64,
    /// Whether an actuator drives this dof (randomised extra damping applies to these).
    pub actuated: bool,
}

#[derive(Clone, Debug)]
pub struct Geom {
    pub name: String,
    pub kind: GeomType,
    pub body: usize,
    pub pos: DVec3,
    pub quat: DQuat,
    /// Sphere: [radius]; capsule: [radius, half-length of the segment along local z].
    pub size: [f64; 3],
    pub contype: u32,
    pub conaffinity: u32,
    pub condim: usize,
    /// Sliding, torsional and rolling friction.
    pub friction: [f64; 3],
    pub margin: f64,
    pub gap: f64,
    pub solref: [f64; 2],
    pub solimp: [f64; 5],
}

/// Two geoms that may touch, with their mixed contact parameters (MuJoCo 4's rules: friction
/// and condim by maximum, margin and gap by sum, solref and solimp by average).
#[derive(Clone, Debug)]
pub struct Pair {
    /// `geom1.kind <= geom2.kind`; contact normals point from geom1 to geom2.
    pub geom1: usize,
    pub geom2: usize,
    pub margin: f64,
    pub gap: f64,
    /// Sliding friction, the same in both tangent directions (MuJoCo's contact friction[0..2]).
    pub mu: f64,
    pub condim: usize,
    pub solref: [f64; 2],
    pub solimp: [f64; 5],
}

#[derive(Clone, Debug)]
pub struct Actuator {
    /// A motor on this joint's (single) dof: force = gain · ctrl, torque = gear · force.
    pub dof: usize,
    pub gear: f64,
    pub gain: f64,
    pub ctrlrange: Option<[f64; 2]>,
    pub forcerange: Option<[f64; 2]>,
}

/// A compiled model. Built once, shared read-only by every world.
#[derive(Clone, Debug)]
pub struct Model {
    pub name: String,
    pub opt: Options,
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    /// Reference joint positions: hinges and slides measure their angle from here.
    pub qpos0: Vec<f64>,
    pub bodies: Vec<Body>,
    pub joints: Vec<Joint>,
    pub dofs: Vec<Dof>,
    pub geoms: Vec<Geom>,
    pub pairs: Vec<Pair>,
    pub actuators: Vec<Actuator>,
    /// Per body, the rotation of the inertia's principal axes and geoms' frames, precomputed.
    pub body_imat: Vec<DMat3>,
    pub geom_mat: Vec<DMat3>,
    /// Contacts one world can produce at most (two per capsule–plane or capsule–capsule pair).
    pub max_contacts: usize,
    /// Constraint rows one world can produce at most.
    pub max_rows: usize,
    /// Total mass of every body but the world.
    pub total_mass: f64,
    /// Mass of each body's subtree.
    pub subtree_mass: Vec<f64>,
    /// Whether any dof has damping (then Euler integrates it implicitly).
    pub any_damping: bool,
}

/// Dofs a model may have: per-world scratch in the constraint stage is sized by it.
pub const MAX_DOFS: usize = 64;

// ---------------------------------------------------------------------------------------------
// The file format.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileModel {
    name: String,
    #[serde(default)]
    #[allow(dead_code)]
    source: String,
    option: FileOption,
    qpos0: Vec<f64>,
    bodies: Vec<FileBody>,
    joints: Vec<FileJoint>,
    dofs: Vec<FileDof>,
    geoms: Vec<FileGeom>,
    actuators: Vec<FileActuator>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileOption {
    timestep: f64,
    frame_skip: usize,
    gravity: [f64; 3],
    integrator: String,
    cone: String,
    impratio: f64,
    iterations: usize,
    #[allow(dead_code)]
    ls_iterations: usize,
    tolerance: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileBody {
    name: String,
    parent: usize,
    pos: [f64; 3],
    quat: [f64; 4],
    ipos: [f64; 3],
    iquat: [f64; 4],
    mass: f64,
    inertia: [f64; 3],
    invweight0: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileJoint {
    name: String,
    #[serde(rename = "type")]
    kind: String,
    body: usize,
    pos: [f64; 3],
    axis: [f64; 3],
    limited: bool,
    range: [f64; 2],
    margin: f64,
    solref: [f64; 2],
    solimp: [f64; 5],
    stiffness: f64,
    springref: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileDof {
    armature: f64,
    damping: f64,
    invweight0: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileGeom {
    name: String,
    #[serde(rename = "type")]
    kind: String,
    body: usize,
    pos: [f64; 3],
    quat: [f64; 4],
    size: [f64; 3],
    contype: u32,
    conaffinity: u32,
    condim: usize,
    priority: i32,
    friction: [f64; 3],
    margin: f64,
    gap: f64,
    solref: [f64; 2],
    solimp: [f64; 5],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileActuator {
    joint: usize,
    gear: f64,
    gain: f64,
    ctrllimited: bool,
    ctrlrange: [f64; 2],
    forcelimited: bool,
    forcerange: [f64; 2],
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// MuJoCo stores quaternions as (w, x, y, z).
fn quat(q: [f64; 4]) -> DQuat {
    DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize()
}

impl Model {
    /// Reads a model file. Every error is one line naming the file and the offending element.
    pub fn from_file(path: &std::path::Path) -> Result<Model> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("model file {}: {e}", path.display())))?;
        Model::from_json(&text, &path.display().to_string())
    }

    /// Parses a model from its JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Model> {
        let bad = |what: String| Error::Config(format!("model file {origin}: {what}"));
        let f: FileModel = serde_json::from_str(text).map_err(|e| bad(format!("{e}")))?;
        let integrator = match f.option.integrator.as_str() {
            "euler" => Integrator::Euler,
            "rk4" => Integrator::Rk4,
            other => {
                return Err(bad(format!(
                    "option.integrator '{other}' is not supported (supported: euler, rk4)"
                )))
            }
        };
        if f.option.cone != "pyramidal" {
            return Err(bad(format!(
                "option.cone '{}' is not supported (supported: pyramidal)",
                f.option.cone
            )));
        }
        if !(f.option.timestep > 0.0 && f.option.timestep.is_finite()) || f.option.frame_skip == 0 {
            return Err(bad("option.timestep must be positive and frame_skip at least 1".into()));
        }
        let nbody = f.bodies.len();
        if nbody < 2 || f.bodies[0].parent != 0 {
            return Err(bad(
                "bodies: body 0 must be the world and at least one body must follow".into()
            ));
        }
        let mut bodies = Vec::with_capacity(nbody);
        for (i, b) in f.bodies.iter().enumerate() {
            if i > 0 && b.parent >= i {
                return Err(bad(format!(
                    "body '{}' has parent {} (bodies must follow their parents)",
                    b.name, b.parent
                )));
            }
            if i > 1 && b.parent == 0 {
                return Err(bad(format!(
                    "body '{}' starts a second kinematic tree (supported: one tree under the world)",
                    b.name
                )));
            }
            bodies.push(Body {
                name: b.name.clone(),
                parent: b.parent,
                pos: v3(b.pos),
                quat: quat(b.quat),
                ipos: v3(b.ipos),
                iquat: quat(b.iquat),
                mass: b.mass,
                inertia: v3(b.inertia),
                invweight0: b.invweight0,
                joints: 0..0,
                dofs: 0..0,
            });
        }

        let mut joints = Vec::with_capacity(f.joints.len());
        let mut dofs: Vec<Dof> = Vec::new();
        let (mut nq, mut nv) = (0usize, 0usize);
        for (j, fj) in f.joints.iter().enumerate() {
            let kind = match fj.kind.as_str() {
                "free" => JointType::Free,
                "slide" => JointType::Slide,
                "hinge" => JointType::Hinge,
                other => {
                    return Err(bad(format!(
                        "joint '{}' has type '{other}' (supported: free, slide, hinge)",
                        fj.name
                    )))
                }
            };
            if fj.body == 0 || fj.body >= nbody {
                return Err(bad(format!(
                    "joint '{}' is on body {} (no such body)",
                    fj.name, fj.body
                )));
            }
            if j > 0 && f.joints[j - 1].body > fj.body {
                return Err(bad(format!(
                    "joint '{}': joints must be listed in body order",
                    fj.name
                )));
            }
            if kind == JointType::Free
                && (fj.body != 1 || bodies[fj.body].joints.start != bodies[fj.body].joints.end)
            {
                return Err(bad(format!(
                    "joint '{}': a free joint must be the only joint of the root body",
                    fj.name
                )));
            }
            if kind == JointType::Free && (fj.stiffness != 0.0 || fj.limited) {
                return Err(bad(format!(
                    "joint '{}': stiffness and limits on a free joint are not supported",
                    fj.name
                )));
            }
            let body = &mut bodies[fj.body];
            if body.joints.start == body.joints.end {
                body.joints = j..j + 1;
                body.dofs = nv..nv + kind.nv();
            } else {
                body.joints.end = j + 1;
                body.dofs.end = nv + kind.nv();
            }
            let axis = v3(fj.axis);
            joints.push(Joint {
                name: fj.name.clone(),
                kind,
                body: fj.body,
                qpos_adr: nq,
                dof_adr: nv,
                pos: v3(fj.pos),
                axis: if axis.length() > 0.0 { axis.normalize() } else { axis },
                range: (fj.limited && kind != JointType::Free).then_some(fj.range),
                margin: fj.margin,
                solref: fj.solref,
                solimp: fj.solimp,
                stiffness: fj.stiffness,
                springref: fj.springref.first().copied().unwrap_or(0.0),
            });
            for _ in 0..kind.nv() {
                let d = dofs.len();
                if d >= f.dofs.len() {
                    return Err(bad(format!(
                        "dofs: {} listed, the joints need more",
                        f.dofs.len()
                    )));
                }
                dofs.push(Dof {
                    body: fj.body,
                    joint: j,
                    parent: None,
                    armature: f.dofs[d].armature,
                    damping: f.dofs[d].damping,
                    invweight0: f.dofs[d].invweight0,
                    actuated: false,
                });
            }
            nq += kind.nq();
            nv += kind.nv();
        }
        if nv > MAX_DOFS {
            return Err(bad(format!("{nv} dofs (supported: at most {MAX_DOFS})")));
        }
        if dofs.len() != f.dofs.len() {
            return Err(bad(format!(
                "dofs: {} listed, the joints have {}",
                f.dofs.len(),
                dofs.len()
            )));
        }
        if f.qpos0.len() != nq {
            return Err(bad(format!("qpos0 has {} values, the joints need {nq}", f.qpos0.len())));
        }
        // Dof parents: the previous dof of the same body, else the last dof of the nearest
        // ancestor that has one.
        for d in 0..nv {
            let b = dofs[d].body;
            dofs[d].parent = if d > bodies[b].dofs.start {
                Some(d - 1)
            } else {
                let mut a = bodies[b].parent;
                loop {
                    if a == 0 {
                        break None;
                    }
                    if bodies[a].dofs.end > bodies[a].dofs.start {
                        break Some(bodies[a].dofs.end - 1);
                    }
                    a = bodies[a].parent;
                }
            };
        }

        let mut geoms = Vec::with_capacity(f.geoms.len());
        for g in &f.geoms {
            let kind = match g.kind.as_str() {
                "plane" => GeomType::Plane,
                "sphere" => GeomType::Sphere,
                "capsule" => GeomType::Capsule,
                other => {
                    return Err(bad(format!(
                        "geom '{}' has type '{other}' (supported: plane, sphere, capsule)",
                        g.name
                    )))
                }
            };
            if g.body >= nbody {
                return Err(bad(format!("geom '{}' is on body {} (no such body)", g.name, g.body)));
            }
            if kind == GeomType::Plane && g.body != 0 {
                return Err(bad(format!(
                    "geom '{}': planes must belong to the world body",
                    g.name
                )));
            }
            if g.priority != 0 {
                return Err(bad(format!("geom '{}': contact priority is not supported", g.name)));
            }
            if g.condim != 1 && g.condim != 3 {
                return Err(bad(format!(
                    "geom '{}' has condim {} (supported: 1, 3)",
                    g.name, g.condim
                )));
            }
            geoms.push(Geom {
                name: g.name.clone(),
                kind,
                body: g.body,
                pos: v3(g.pos),
                quat: quat(g.quat),
                size: g.size,
                contype: g.contype,
                conaffinity: g.conaffinity,
                condim: g.condim,
                friction: g.friction,
                margin: g.margin,
                gap: g.gap,
                solref: g.solref,
                solimp: g.solimp,
            });
        }

        let mut actuators = Vec::with_capacity(f.actuators.len());
        for (i, a) in f.actuators.iter().enumerate() {
            let Some(j) = joints.get(a.joint) else {
                return Err(bad(format!("actuator {i} drives joint {} (no such joint)", a.joint)));
            };
            if j.kind == JointType::Free {
                return Err(bad(format!(
                    "actuator {i} drives free joint '{}' (supported: hinge and slide joints)",
                    j.name
                )));
            }
            actuators.push(Actuator {
                dof: j.dof_adr,
                gear: a.gear,
                gain: a.gain,
                ctrlrange: a.ctrllimited.then_some(a.ctrlrange),
                forcerange: a.forcelimited.then_some(a.forcerange),
            });
        }

        for a in &actuators {
            dofs[a.dof].actuated = true;
        }
        let any_damping = dofs.iter().any(|d| d.damping > 0.0);
        let pairs = contact_pairs(&bodies, &geoms);
        let max_contacts = pairs
            .iter()
            .map(|p| if geoms[p.geom2].kind == GeomType::Capsule { 2 } else { 1 })
            .sum();
        let max_rows = joints.iter().filter(|j| j.range.is_some()).count() * 2
            + pairs
                .iter()
                .map(|p| {
                    let per_contact = if p.condim == 3 { 4 } else { 1 };
                    per_contact * if geoms[p.geom2].kind == GeomType::Capsule { 2 } else { 1 }
                })
                .sum::<usize>();
        let body_imat = bodies.iter().map(|b| DMat3::from_quat(b.iquat)).collect();
        let geom_mat = geoms.iter().map(|g| DMat3::from_quat(g.quat)).collect();
        let total_mass = bodies.iter().skip(1).map(|b| b.mass).sum();
        let mut subtree_mass: Vec<f64> = bodies.iter().map(|b| b.mass).collect();
        for b in (2..nbody).rev() {
            let p = bodies[b].parent;
            subtree_mass[p] += subtree_mass[b];
        }
        Ok(Model {
            name: f.name,
            opt: Options {
                timestep: f.option.timestep,
                frame_skip: f.option.frame_skip,
                gravity: v3(f.option.gravity),
                integrator,
                impratio: f.option.impratio,
                iterations: f.option.iterations.max(1),
                tolerance: f.option.tolerance,
            },
            nq,
            nv,
            nu: actuators.len(),
            qpos0: f.qpos0,
            bodies,
            joints,
            dofs,
            geoms,
            pairs,
            actuators,
            body_imat,
            geom_mat,
            max_contacts,
            max_rows,
            total_mass,
            subtree_mass,
            any_damping,
        })
    }

    /// Dof `i`'s damping, with `extra` added where an actuator drives it.
    pub fn damping(&self, i: usize, extra: f64) -> f64 {
        let dof = &self.dofs[i];
        dof.damping + if dof.actuated { extra } else { 0.0 }
    }

    /// The env step's duration in seconds.
    pub fn dt(&self) -> f64 {
        self.opt.timestep * self.opt.frame_skip as f64
    }
}

/// The geom pairs that can collide: MuJoCo's filters (different bodies, `contype`/`conaffinity`
/// compatible, not parent and child unless the parent is the world), ordered by geom type.
fn contact_pairs(bodies: &[Body], geoms: &[Geom]) -> Vec<Pair> {
    let mut pairs = Vec::new();
    for a in 0..geoms.len() {
        for b in a + 1..geoms.len() {
            let (ga, gb) = (&geoms[a], &geoms[b]);
            if ga.body == gb.body {
                continue;
            }
            if ga.contype & gb.conaffinity == 0 && gb.contype & ga.conaffinity == 0 {
                continue;
            }
            let (pa, pb) = (bodies[ga.body].parent, bodies[gb.body].parent);
            let parent_child = (pa == gb.body && gb.body != 0) || (pb == ga.body && ga.body != 0);
            if parent_child {
                continue;
            }
            if ga.kind == GeomType::Plane && gb.kind == GeomType::Plane {
                continue;
            }
            let (g1, g2) = if ga.kind <= gb.kind { (a, b) } else { (b, a) };
            let (x, y) = (&geoms[g1], &geoms[g2]);
            let solimp: [f64; 5] = std::array::from_fn(|k| 0.5 * (x.solimp[k] + y.solimp[k]));
            pairs.push(Pair {
                geom1: g1,
                geom2: g2,
                margin: x.margin + y.margin,
                gap: x.gap + y.gap,
                mu: x.friction[0].max(y.friction[0]),
                condim: x.condim.max(y.condim),
                solref: [0.5 * (x.solref[0] + y.solref[0]), 0.5 * (x.solref[1] + y.solref[1])],
                solimp,
            });
        }
    }
    pairs
}
