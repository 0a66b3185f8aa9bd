//! Passive joint forces and actuation: MuJoCo's `mj_passive` (springs and dampers) and
//! `mj_fwdActuation` for motors on joints (MJX `passive.py`, `forward.py`: `fwd_actuation`).

use super::data::Data;
use super::model::{JointType, Model};

/// `d.qfrc_passive = -k (q - q_spring) - b q̇` per hinge and slide dof; `extra_damping` adds
/// to `b` on every actuated dof.
pub fn passive(m: &Model, d: &mut Data, qpos: &[f64], qvel: &[f64], extra_damping: f64) {
    for i in 0..m.nv {
        d.qfrc_passive[i] = -m.damping(i, extra_damping) * qvel[i];
    }
    for jnt in &m.joints {
        if jnt.kind != JointType::Free && jnt.stiffness != 0.0 {
            d.qfrc_passive[jnt.dof_adr] -= jnt.stiffness * (qpos[jnt.qpos_adr] - jnt.springref);
        }
    }
}

/// `d.qfrc_actuator`: each motor's `gear · gain · clamp(ctrl, ctrlrange)`, its force clamped to
/// `forcerange` where the model limits it.
pub fn actuation(m: &Model, d: &mut Data, ctrl: &[f64], gain_scale: f64) {
    d.qfrc_actuator.iter_mut().for_each(|x| *x = 0.0);
    for (a, act) in m.actuators.iter().enumerate() {
        let mut u = ctrl[a];
        if let Some([lo, hi]) = act.ctrlrange {
            u = u.clamp(lo, hi);
        }
        let mut force = act.gain * gain_scale * u;
        if let Some([lo, hi]) = act.forcerange {
            force = force.clamp(lo, hi);
        }
        d.qfrc_actuator[act.dof] += act.gear * force;
    }
}
