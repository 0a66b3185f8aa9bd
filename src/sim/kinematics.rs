//! Forward kinematics and the com-based frame: MuJoCo's `mj_kinematics` and `mj_comPos`
//! (`engine_core_smooth.c`; MJX `smooth.py`: `kinematics`, `com_pos`).

use glam::{DMat3, DQuat, DVec3};

use super::data::Data;
use super::model::{JointType, Model};
use super::spatial::{Inertia, Motion};

/// Body, joint and geom frames in world coordinates from `qpos`.
///
/// Each body starts at its parent's frame composed with its fixed offset; then its joints act in
/// order: a slide translates along its axis by `q - qpos0`, a hinge rotates about its anchor by
/// `q - qpos0`, and a free joint sets the frame from (position, quaternion) directly.
pub fn kinematics(m: &Model, d: &mut Data, qpos: &[f64]) {
    for b in 1..m.bodies.len() {
        let body = &m.bodies[b];
        let p = body.parent;
        let (mut pos, mut rot);
        let free = body.joints.clone().next().filter(|&j| m.joints[j].kind == JointType::Free);
        if let Some(j) = free {
            let a = m.joints[j].qpos_adr;
            pos = DVec3::new(qpos[a], qpos[a + 1], qpos[a + 2]);
            rot = quat_wxyz(&qpos[a + 3..a + 7]);
            d.xanchor[body.joints.start] = pos;
            d.xaxis[body.joints.start] = DVec3::Z;
        } else {
            let pmat = d.xmat[p];
            pos = d.xpos[p] + pmat * body.pos;
            rot = d.xquat[p] * body.quat;
            for j in body.joints.clone() {
                let jnt = &m.joints[j];
                // Most anchors sit at the body's origin, where a hinge leaves it in place.
                let at_origin = jnt.pos == DVec3::ZERO;
                let anchor = if at_origin { pos } else { pos + rot * jnt.pos };
                let axis = rot * jnt.axis;
                d.xanchor[j] = anchor;
                d.xaxis[j] = axis;
                let q = qpos[jnt.qpos_adr] - m.qpos0[jnt.qpos_adr];
                match jnt.kind {
                    JointType::Slide => pos += axis * q,
                    JointType::Hinge => {
                        rot *= DQuat::from_axis_angle(jnt.axis, q);
                        if !at_origin {
                            pos = anchor - rot * jnt.pos;
                        }
                    }
                    JointType::Free => {
                        unreachable!("the model loader allows a free joint only alone on the root")
                    }
                }
            }
        }
        rot = rot.normalize();
        let mat = DMat3::from_quat(rot);
        d.xpos[b] = pos;
        d.xquat[b] = rot;
        d.xmat[b] = mat;
        d.xipos[b] = pos + mat * body.ipos;
        d.ximat[b] = mat * m.body_imat[b];
    }
    for (g, geom) in m.geoms.iter().enumerate() {
        let b = geom.body;
        d.geom_xpos[g] = d.xpos[b] + d.xmat[b] * geom.pos;
        d.geom_xmat[g] = d.xmat[b] * m.geom_mat[g];
    }
}

/// A normalised quaternion from MuJoCo's (w, x, y, z) layout; the zero quaternion reads as the
/// identity, as MuJoCo's `mju_normalize4` does.
pub fn quat_wxyz(q: &[f64]) -> DQuat {
    let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    let n = quat.length();
    if n < 1e-15 || !n.is_finite() {
        DQuat::IDENTITY
    } else {
        quat / n
    }
}

/// Subtree centres of mass, body inertias and dof motion axes in the com-based frame.
///
/// `mass_scale` multiplies every body's mass and inertia (domain randomisation); a uniform scale
/// leaves every centre of mass where it is.
pub fn com_pos(m: &Model, d: &mut Data, mass_scale: f64) {
    let nb = m.bodies.len();
    // Subtree centres of mass, leaves to root (bodies follow their parents).
    for b in 0..nb {
        d.subtree_com[b] = d.xipos[b] * m.bodies[b].mass;
    }
    for b in (2..nb).rev() {
        let p = m.bodies[b].parent;
        let s = d.subtree_com[b];
        d.subtree_com[p] += s;
    }
    for b in 1..nb {
        if m.subtree_mass[b] > 1e-15 {
            d.subtree_com[b] /= m.subtree_mass[b];
        } else {
            d.subtree_com[b] = d.xipos[b];
        }
    }
    let com0 = d.subtree_com[1];
    d.com0 = com0;
    d.subtree_com[0] = com0;

    d.cinert[0] = Inertia::ZERO;
    for b in 1..nb {
        let body = &m.bodies[b];
        let r = d.ximat[b];
        let i_com = r * DMat3::from_diagonal(body.inertia) * r.transpose();
        d.cinert[b] =
            Inertia::from_com(body.mass * mass_scale, d.xipos[b] - com0, i_com * mass_scale);
    }

    for (j, jnt) in m.joints.iter().enumerate() {
        let a = jnt.dof_adr;
        match jnt.kind {
            JointType::Hinge => {
                let axis = d.xaxis[j];
                d.cdof[a] = Motion { ang: axis, lin: axis.cross(com0 - d.xanchor[j]) };
            }
            JointType::Slide => d.cdof[a] = Motion { ang: DVec3::ZERO, lin: d.xaxis[j] },
            JointType::Free => {
                let rot = d.xmat[jnt.body];
                let off = com0 - d.xanchor[j];
                for k in 0..3 {
                    let mut e = DVec3::ZERO;
                    e[k] = 1.0;
                    d.cdof[a + k] = Motion { ang: DVec3::ZERO, lin: e };
                    let axis = rot.col(k);
                    d.cdof[a + 3 + k] = Motion { ang: axis, lin: axis.cross(off) };
                }
            }
        }
    }
}
