//! Velocities and bias forces by recursive Newton–Euler: MuJoCo's `mj_comVel` and `mj_rne`
//! with zero acceleration (MJX `smooth.py`: `com_vel`, `rne`; Featherstone 2008, §5.3).

use super::data::Data;
use super::model::{JointType, Model};
use super::spatial::{Force, Motion};

/// Body velocities `cvel` and the dof axes' rates `cdof_dot` from `qvel`.
///
/// A hinge or slide axis is carried by the frame its body had before the joint moved it, so
/// its rate is that frame's velocity × the axis. A free joint's translation axes are the world's
/// (rate zero) and its rotation axes turn with the whole body.
pub fn com_vel(m: &Model, d: &mut Data, qvel: &[f64]) {
    d.cvel[0] = Motion::ZERO;
    for b in 1..m.bodies.len() {
        let body = &m.bodies[b];
        let mut v = d.cvel[body.parent];
        for j in body.joints.clone() {
            let jnt = &m.joints[j];
            let a = jnt.dof_adr;
            match jnt.kind {
                JointType::Free => {
                    for k in 0..3 {
                        d.cdof_dot[a + k] = Motion::ZERO;
                        v = v + d.cdof[a + k].scale(qvel[a + k]);
                    }
                    for k in 3..6 {
                        v = v + d.cdof[a + k].scale(qvel[a + k]);
                    }
                    for k in 3..6 {
                        d.cdof_dot[a + k] = v.cross_motion(d.cdof[a + k]);
                    }
                }
                _ => {
                    d.cdof_dot[a] = v.cross_motion(d.cdof[a]);
                    v = v + d.cdof[a].scale(qvel[a]);
                }
            }
        }
        d.cvel[b] = v;
    }
}

/// `d.qfrc_bias = C(q, q̇) q̇ + g(q)`: the joint forces that hold the system at zero
/// acceleration against gravity and the velocity-product (Coriolis and centrifugal) terms.
/// Gravity enters as an upward acceleration of the world.
pub fn rne(m: &Model, d: &mut Data, qvel: &[f64]) {
    let nb = m.bodies.len();
    d.cacc[0] = Motion { ang: glam::DVec3::ZERO, lin: -m.opt.gravity };
    for b in 1..nb {
        let body = &m.bodies[b];
        let mut a = d.cacc[body.parent];
        for dof in body.dofs.clone() {
            a = a + d.cdof_dot[dof].scale(qvel[dof]);
        }
        d.cacc[b] = a;
        let inertia = &d.cinert[b];
        let momentum = inertia.mul(d.cvel[b]);
        d.cfrc[b] = inertia.mul(a) + d.cvel[b].cross_force(momentum);
    }
    d.cfrc[0] = Force::ZERO;
    for b in (2..nb).rev() {
        let p = m.bodies[b].parent;
        let f = d.cfrc[b];
        d.cfrc[p] = d.cfrc[p] + f;
    }
    for i in 0..m.nv {
        d.qfrc_bias[i] = d.cdof[i].dot(d.cfrc[m.dofs[i].body]);
    }
}
