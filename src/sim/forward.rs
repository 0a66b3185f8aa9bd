//! The forward dynamics of one world, stage by stage as MuJoCo's `mj_forward` runs them
//! (`engine_forward.c`; MJX `forward.py`): position stages (kinematics, com frame, collision,
//! mass matrix and its factor), velocity stages (com velocities, passive and bias forces),
//! actuation, the unconstrained acceleration, then the constraint rows and their solve.

use super::collision::collide;
use super::constraint::make_constraints;
use super::crb::crb;
use super::data::Data;
use super::factor::{cholesky, solve};
use super::kinematics::{com_pos, kinematics};
use super::model::Model;
use super::passive::{actuation, passive};
use super::rne::{com_vel, rne};
use super::solver::solve_constraints;
use super::spatial::Force;

/// Per-world physical parameters that domain randomisation scales; all 1 for the model as
/// compiled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Every body's mass and inertia.
    pub mass_scale: f64,
    /// Every contact's sliding friction.
    pub friction_scale: f64,
    /// Viscous damping added to every actuated dof, N·m·s/rad.
    pub extra_damping: f64,
    /// Every actuator's gain.
    pub gain_scale: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params { mass_scale: 1.0, friction_scale: 1.0, extra_damping: 0.0, gain_scale: 1.0 }
    }
}

/// Computes `d.qacc` (and every intermediate) at `(qpos, qvel, ctrl)`. Returns false when the
/// state is not finite or the mass matrix is not positive definite.
pub fn forward(
    m: &Model,
    d: &mut Data,
    qpos: &[f64],
    qvel: &[f64],
    ctrl: &[f64],
    p: &Params,
) -> bool {
    let nv = m.nv;
    kinematics(m, d, qpos);
    com_pos(m, d, p.mass_scale);
    collide(m, d);
    crb(m, d);
    d.qm_chol.copy_from_slice(&d.qm);
    if !cholesky(&mut d.qm_chol, nv) {
        return false;
    }
    com_vel(m, d, qvel);
    passive(m, d, qpos, qvel, p.extra_damping);
    rne(m, d, qvel);
    actuation(m, d, ctrl, p.gain_scale);
    for i in 0..nv {
        d.qfrc_smooth[i] = d.qfrc_passive[i] + d.qfrc_actuator[i] - d.qfrc_bias[i];
    }
    d.qacc_smooth.copy_from_slice(&d.qfrc_smooth);
    solve(&d.qm_chol, nv, &mut d.qacc_smooth);
    if !d.qacc_smooth.iter().all(|x| x.is_finite()) {
        return false;
    }
    make_constraints(m, d, qpos, qvel, p.friction_scale);
    solve_constraints(m, d)
}

/// The contact wrench on each body at the com frame's reference point, MuJoCo's `cfrc_ext`
/// after `mj_rnePostConstraint` (the world body's stays zero). Uses the contacts and forces of
/// the last [`forward`].
pub fn contact_wrenches(m: &Model, d: &mut Data) {
    d.cfrc_ext.iter_mut().for_each(|f| *f = Force::ZERO);
    for c in 0..d.ncon {
        let con = d.contacts[c];
        let pair = &m.pairs[con.pair];
        let r = con.row;
        // The force in the contact frame: a pyramid's edges sum to the normal force, and each
        // tangent's force is μ times the difference of its two edges.
        let (fnormal, ft1, ft2) = if pair.condim == 1 {
            (d.efc_force[r], 0.0, 0.0)
        } else {
            let f = &d.efc_force[r..r + 4];
            (f[0] + f[1] + f[2] + f[3], con.mu * (f[0] - f[1]), con.mu * (f[2] - f[3]))
        };
        let force = con.frame[0] * fnormal + con.frame[1] * ft1 + con.frame[2] * ft2;
        let wrench = Force { torque: (con.pos - d.com0).cross(force), force };
        let b1 = m.geoms[pair.geom1].body;
        let b2 = m.geoms[pair.geom2].body;
        if b2 != 0 {
            d.cfrc_ext[b2] = d.cfrc_ext[b2] + wrench;
        }
        if b1 != 0 {
            let neg = Force { torque: -wrench.torque, force: -wrench.force };
            d.cfrc_ext[b1] = d.cfrc_ext[b1] + neg;
        }
    }
}
