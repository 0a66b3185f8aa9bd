// sim_passive.wgsl: passive joint forces and motor actuation, MuJoCo's `mj_passive` and
// `mj_fwdActuation` (MJX passive.py; forward.py: fwd_actuation). The twin of
// `src/sim/passive.rs`. No bindings beyond sim_model.wgsl's.
//
//   qfrc_passive_i = −(b_i + extra on actuated dofs) q̇_i − k_j (q_j − q_spring)   (hinge/slide)
//   qfrc_actuator  = Σ_motors gear · clamp(gain · gain_scale · clamp(u, ctrlrange), forcerange)

fn passive() {
    for (var i = 0u; i < NV; i++) {
        qfrc_passive[i] = -dof_damping(i, extra_damping) * qvel[i];
    }
    for (var j = 0u; j < NJ; j++) {
        let k = jnt_stiffness(j);
        if jnt_kind(j) != JOINT_FREE && k != 0.0 {
            qfrc_passive[jnt_dadr(j)] -= k * (qpos[jnt_qadr(j)] - jnt_springref(j));
        }
    }
}

fn actuation() {
    for (var i = 0u; i < NV; i++) {
        qfrc_actuator[i] = 0.0;
    }
    for (var a = 0u; a < NU; a++) {
        let r = act(a);
        var u = ctrl[a];
        if mi(r + 3u) == 1u {
            u = clamp(u, mf(r + 4u), mf(r + 5u));
        }
        var force = mf(r + 2u) * gain_scale * u;
        if mi(r + 6u) == 1u {
            force = clamp(force, mf(r + 7u), mf(r + 8u));
        }
        let d = mi(r);
        qfrc_actuator[d] += mf(r + 1u) * force;
    }
}
