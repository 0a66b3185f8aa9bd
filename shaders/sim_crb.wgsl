// sim_crb.wgsl: the joint-space mass matrix by the composite-rigid-body algorithm, MuJoCo's
// `mj_crb` (MJX smooth.py: crb; Featherstone 2008, §6.2). The twin of `src/sim/crb.rs`.
// No bindings beyond sim_model.wgsl's.
//
//   crb_b = cinert_b + Σ_children crb_c
//   M[i][i] = cdof_i · (crb_body(i) cdof_i) + armature_i
//   M[i][j] = M[j][i] = cdof_j · (crb_body(i) cdof_i)   for dof j on the path from i to the root

fn crb() {
    for (var b = 0u; b < NB; b++) {
        crb_rot[b] = cinert_rot[b];
        crb_h[b] = cinert_h[b];
        crb_m[b] = cinert_m[b];
    }
    for (var b = NB - 1u; b >= 2u; b--) {
        let p = body_parent(b);
        crb_rot[p] += crb_rot[b];
        crb_h[p] += crb_h[b];
        crb_m[p] += crb_m[b];
    }
    for (var k = 0u; k < NVV; k++) {
        qm[k] = 0.0;
    }
    for (var i = 0u; i < NV; i++) {
        let b = dof_body(i);
        let ang = cdof_ang[i];
        let lin = cdof_lin[i];
        // f = crb_b · cdof_i
        let torque = crb_rot[b] * ang + cross(crb_h[b], lin);
        let force = lin * crb_m[b] - cross(crb_h[b], ang);
        qm[i * NV + i] = dot(ang, torque) + dot(lin, force) + dof_armature(i);
        var j = dof_parent(i);
        while j != NONE {
            let v = dot(cdof_ang[j], torque) + dot(cdof_lin[j], force);
            qm[i * NV + j] = v;
            qm[j * NV + i] = v;
            j = dof_parent(j);
        }
    }
}
