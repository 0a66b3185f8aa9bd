//! Time integration: MuJoCo's `mj_Euler` (semi-implicit, with implicit dof damping) and
//! `mj_RungeKutta` (classic RK4), and `mj_integratePos` (`engine_forward.c`,
//! `engine_util_misc.c`; MJX `forward.py`: `euler`, `rungekutta4`).

use glam::{DQuat, DVec3};

use super::data::Data;
use super::factor::{cholesky, solve};
use super::forward::{forward, Params};
use super::kinematics::quat_wxyz;
use super::model::{Integrator, JointType, Model};

/// Why a world could not be stepped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepFault {
    /// The state or an intermediate result is not finite, or the mass matrix lost definiteness.
    NonFinite,
}

/// One physics step of `m.opt.timestep` with the model's integrator. On a fault the state is
/// left as it was at the fault and should be reset.
pub fn step(
    m: &Model,
    d: &mut Data,
    qpos: &mut [f64],
    qvel: &mut [f64],
    ctrl: &[f64],
    p: &Params,
) -> Result<(), StepFault> {
    match m.opt.integrator {
        Integrator::Euler => euler(m, d, qpos, qvel, ctrl, p),
        Integrator::Rk4 => rk4(m, d, qpos, qvel, ctrl, p),
    }?;
    if qpos.iter().chain(qvel.iter()).all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(StepFault::NonFinite)
    }
}

fn euler(
    m: &Model,
    d: &mut Data,
    qpos: &mut [f64],
    qvel: &mut [f64],
    ctrl: &[f64],
    p: &Params,
) -> Result<(), StepFault> {
    let nv = m.nv;
    let h = m.opt.timestep;
    if !forward(m, d, qpos, qvel, ctrl, p) {
        return Err(StepFault::NonFinite);
    }
    // Implicit damping: a = (M + h B)⁻¹ (f_smooth + f_constraint), which is unconditionally
    // stable in the damping (MuJoCo's `eulerdamp`).
    if m.any_damping || p.extra_damping > 0.0 {
        d.hess.copy_from_slice(&d.qm);
        for i in 0..nv {
            d.hess[i * nv + i] += h * m.damping(i, p.extra_damping);
        }
        if !cholesky(&mut d.hess, nv) {
            return Err(StepFault::NonFinite);
        }
        for i in 0..nv {
            d.qacc[i] = d.qfrc_smooth[i] + d.qfrc_constraint[i];
        }
        solve(&d.hess, nv, &mut d.qacc);
    }
    for i in 0..nv {
        qvel[i] += h * d.qacc[i];
    }
    integrate_pos(m, qpos, qvel, h);
    Ok(())
}

/// MuJoCo 4's RK4: classic fourth-order Runge–Kutta over (qpos, qvel), except that a free
/// joint's orientation follows Runge–Kutta–Munthe-Kaas on the rotation group. Stage `k`'s
/// orientation is `q₀ ⊗ exp(Θ_k)` with `Θ_k = h Σ_j a_kj dexp⁻¹(Θ_j, ω_j)` (ω the body-frame
/// angular velocity of stage j), and the step's is `q₀ ⊗ exp(h Σ_j b_j dexp⁻¹(Θ_j, ω_j))`, where
/// `dexp⁻¹` is [`dexp_inv`] (Munthe-Kaas, "High order Runge–Kutta methods on manifolds",
/// 1999; MuJoCo's changelog for 4.0: "The RK4 integrator is now fourth-order accurate for the
/// orientations of ball and free joints"). Hinges and slides live in a vector space, where the correction vanishes.
fn rk4(
    m: &Model,
    d: &mut Data,
    qpos: &mut [f64],
    qvel: &mut [f64],
    ctrl: &[f64],
    p: &Params,
) -> Result<(), StepFault> {
    let nv = m.nv;
    let h = m.opt.timestep;
    d.qpos_start.copy_from_slice(qpos);
    d.qvel_start.copy_from_slice(qvel);
    // Stage k evaluates (q̇, q̈) at X₀ + h·c_k·F_{k-1}, c = (0, ½, ½, 1).
    let c = [0.0, 0.5, 0.5, 1.0];
    for k in 0..4 {
        if k > 0 {
            for i in 0..nv {
                qvel[i] = d.qvel_start[i] + h * c[k] * d.rk_qacc[k - 1][i];
                d.qvel_sum[i] = d.rk_qvel[k - 1][i];
            }
            // Θ_k = h c_k dexp⁻¹(Θ_{k-1}, ω_{k-1}), written as the velocity to integrate.
            for_free_rotations(m, |a| {
                let w = dexp_inv(d.rk_theta[k - 1][a], v3(&d.rk_qvel[k - 1], a));
                d.rk_theta[k][a] = w * (h * c[k]);
                d.qvel_sum[a..a + 3].copy_from_slice(&w.to_array());
            });
            qpos.copy_from_slice(&d.qpos_start);
            integrate_pos(m, qpos, &d.qvel_sum, h * c[k]);
        } else {
            for_free_rotations(m, |a| d.rk_theta[0][a] = DVec3::ZERO);
        }
        if !forward(m, d, qpos, qvel, ctrl, p) {
            return Err(StepFault::NonFinite);
        }
        d.rk_qvel[k].copy_from_slice(qvel);
        d.rk_qacc[k].copy_from_slice(&d.qacc);
    }
    let b = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];
    for i in 0..nv {
        let (mut v, mut a) = (0.0, 0.0);
        for k in 0..4 {
            v += b[k] * d.rk_qvel[k][i];
            a += b[k] * d.rk_qacc[k][i];
        }
        d.qvel_sum[i] = v;
        qvel[i] = d.qvel_start[i] + h * a;
    }
    for_free_rotations(m, |a| {
        let mut w = DVec3::ZERO;
        for k in 0..4 {
            w += dexp_inv(d.rk_theta[k][a], v3(&d.rk_qvel[k], a)) * b[k];
        }
        d.qvel_sum[a..a + 3].copy_from_slice(&w.to_array());
    });
    qpos.copy_from_slice(&d.qpos_start);
    integrate_pos(m, qpos, &d.qvel_sum, h);
    Ok(())
}

/// Calls `f(dof)` with the first rotational dof of every free joint.
fn for_free_rotations(m: &Model, mut f: impl FnMut(usize)) {
    for jnt in &m.joints {
        if jnt.kind == JointType::Free {
            f(jnt.dof_adr + 3);
        }
    }
}

fn v3(x: &[f64], a: usize) -> DVec3 {
    DVec3::new(x[a], x[a + 1], x[a + 2])
}

/// The inverse of the exponential map's right-trivialised differential on SO(3), in closed
/// form (Bortz 1971): `ω + ½ Θ×ω + k Θ×(Θ×ω)` with `k = 1/p² − (1 + cos p)/(2 p sin p)`,
/// `p = |Θ|`, written in the order MuJoCo evaluates it. `k → 1/12` as `p → 0`, where the
/// term is below rounding.
fn dexp_inv(theta: DVec3, w: DVec3) -> DVec3 {
    let c = theta.cross(w);
    let p = theta.length();
    if p < 1e-12 {
        return w + c * 0.5;
    }
    let k = 1.0 / (p * p) - (1.0 + p.cos()) / (2.0 * p * p.sin());
    w + c * 0.5 + theta.cross(c) * k
}

/// `qpos ← qpos ⊕ h·qvel`: hinges and slides add, a free joint's position adds its world
/// velocity and its quaternion turns by its body-frame angular velocity, then is normalised.
pub fn integrate_pos(m: &Model, qpos: &mut [f64], qvel: &[f64], h: f64) {
    for jnt in &m.joints {
        let (a, v) = (jnt.qpos_adr, jnt.dof_adr);
        match jnt.kind {
            JointType::Hinge | JointType::Slide => qpos[a] += h * qvel[v],
            JointType::Free => {
                for k in 0..3 {
                    qpos[a + k] += h * qvel[v + k];
                }
                let q = quat_wxyz(&qpos[a + 3..a + 7]);
                let w = DVec3::new(qvel[v + 3], qvel[v + 4], qvel[v + 5]);
                let angle = w.length() * h;
                let turned = if w.length() > 1e-15 {
                    q * DQuat::from_axis_angle(w / w.length(), angle)
                } else {
                    q
                };
                let t = turned.normalize();
                qpos[a + 3] = t.w;
                qpos[a + 4] = t.x;
                qpos[a + 5] = t.y;
                qpos[a + 6] = t.z;
            }
        }
    }
}
