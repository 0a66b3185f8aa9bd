// sim_rne.wgsl: body velocities and bias forces by recursive Newton–Euler, MuJoCo's
// `mj_comVel` and `mj_rne` at zero acceleration (MJX smooth.py: com_vel, rne; Featherstone
// 2008, §5.3). The twin of `src/sim/rne.rs`. No bindings beyond sim_model.wgsl's.
//
//   cvel_b    = cvel_parent + Σ_dofs cdof q̇;   cdof_dot = v ×ₘ cdof (v before the dof moves,
//               except a free joint's rotations, which turn with the whole body)
//   cacc_b    = cacc_parent + Σ_dofs cdof_dot q̇,   cacc_world = (0, −g)
//   cfrc_b    = I_b cacc_b + cvel_b ×* (I_b cvel_b), summed leaves to root
//   qfrc_bias = cdof · cfrc_body

fn cross_motion_ang(va: vec3<f32>, vl: vec3<f32>, ma: vec3<f32>, ml: vec3<f32>) -> vec3<f32> {
    return cross(va, ma);
}
fn cross_motion_lin(va: vec3<f32>, vl: vec3<f32>, ma: vec3<f32>, ml: vec3<f32>) -> vec3<f32> {
    return cross(va, ml) + cross(vl, ma);
}

fn com_vel() {
    cvel_ang[0] = vec3<f32>(0.0);
    cvel_lin[0] = vec3<f32>(0.0);
    for (var b = 1u; b < NB; b++) {
        let p = body_parent(b);
        var va = cvel_ang[p];
        var vl = cvel_lin[p];
        for (var j = body_jnt0(b); j < body_jnt1(b); j++) {
            let a = jnt_dadr(j);
            if jnt_kind(j) == JOINT_FREE {
                for (var k = 0u; k < 3u; k++) {
                    cdof_dot_ang[a + k] = vec3<f32>(0.0);
                    cdof_dot_lin[a + k] = vec3<f32>(0.0);
                    va += cdof_ang[a + k] * qvel[a + k];
                    vl += cdof_lin[a + k] * qvel[a + k];
                }
                for (var k = 3u; k < 6u; k++) {
                    va += cdof_ang[a + k] * qvel[a + k];
                    vl += cdof_lin[a + k] * qvel[a + k];
                }
                for (var k = 3u; k < 6u; k++) {
                    cdof_dot_ang[a + k] = cross_motion_ang(va, vl, cdof_ang[a + k], cdof_lin[a + k]);
                    cdof_dot_lin[a + k] = cross_motion_lin(va, vl, cdof_ang[a + k], cdof_lin[a + k]);
                }
            } else {
                cdof_dot_ang[a] = cross_motion_ang(va, vl, cdof_ang[a], cdof_lin[a]);
                cdof_dot_lin[a] = cross_motion_lin(va, vl, cdof_ang[a], cdof_lin[a]);
                va += cdof_ang[a] * qvel[a];
                vl += cdof_lin[a] * qvel[a];
            }
        }
        cvel_ang[b] = va;
        cvel_lin[b] = vl;
    }
}

fn rne() {
    cacc_ang[0] = vec3<f32>(0.0);
    cacc_lin[0] = -GRAVITY;
    for (var b = 1u; b < NB; b++) {
        let p = body_parent(b);
        var aa = cacc_ang[p];
        var al = cacc_lin[p];
        for (var i = body_dof0(b); i < body_dof1(b); i++) {
            aa += cdof_dot_ang[i] * qvel[i];
            al += cdof_dot_lin[i] * qvel[i];
        }
        cacc_ang[b] = aa;
        cacc_lin[b] = al;
        let rot = cinert_rot[b];
        let h = cinert_h[b];
        let m = cinert_m[b];
        let va = cvel_ang[b];
        let vl = cvel_lin[b];
        // I a, the momentum I v, then v ×* (I v).
        let ia_t = rot * aa + cross(h, al);
        let ia_f = al * m - cross(h, aa);
        let mom_t = rot * va + cross(h, vl);
        let mom_f = vl * m - cross(h, va);
        cfrc_torque[b] = ia_t + cross(va, mom_t) + cross(vl, mom_f);
        cfrc_force[b] = ia_f + cross(va, mom_f);
    }
    cfrc_torque[0] = vec3<f32>(0.0);
    cfrc_force[0] = vec3<f32>(0.0);
    for (var b = NB - 1u; b >= 2u; b--) {
        let p = body_parent(b);
        cfrc_torque[p] += cfrc_torque[b];
        cfrc_force[p] += cfrc_force[b];
    }
    for (var i = 0u; i < NV; i++) {
        let b = dof_body(i);
        qfrc_bias[i] = dot(cdof_ang[i], cfrc_torque[b]) + dot(cdof_lin[i], cfrc_force[b]);
    }
}
