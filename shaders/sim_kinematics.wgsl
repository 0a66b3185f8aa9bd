// sim_kinematics.wgsl: forward kinematics and the com-based frame, MuJoCo's `mj_kinematics` and
// `mj_comPos` (engine_core_smooth.c; MJX smooth.py: kinematics, com_pos). The twin of
// `src/sim/kinematics.rs`. No bindings beyond sim_model.wgsl's.
//
//   body b:  x_b = x_parent ∘ (pos_b, quat_b), then each joint in order: a slide moves along
//            its world axis by q − q0; a hinge turns about its anchor by q − q0; a free joint
//            sets (position, quaternion) from qpos.
//   com:     subtree_com_b = Σ_subtree m x_i / Σ m;  com0 = subtree_com of body 1.
//   cinert:  (R I Rᵀ + m(|c|² 1 − c cᵀ), m c, m) at c = xipos − com0, scaled by mass_scale.
//   cdof:    hinge (a, a × (com0 − anchor)); slide (0, a); free: (0, e_k) then the body's
//            axes (r_k, r_k × (com0 − anchor)).

fn kinematics() {
    xpos[0] = vec3<f32>(0.0);
    xquat[0] = vec4<f32>(0.0, 0.0, 0.0, 1.0);
    xmat[0] = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    for (var b = 1u; b < NB; b++) {
        let p = body_parent(b);
        var pos: vec3<f32>;
        var rot: vec4<f32>;
        let j0 = body_jnt0(b);
        if body_free(b) {
            let a = jnt_qadr(j0);
            pos = vec3<f32>(qpos[a], qpos[a + 1u], qpos[a + 2u]);
            rot = quat_wxyz(a + 3u);
            xanchor[j0] = pos;
            xaxis[j0] = vec3<f32>(0.0, 0.0, 1.0);
        } else {
            pos = xpos[p] + xmat[p] * body_pos(b);
            rot = qmul(xquat[p], body_quat(b));
            for (var j = j0; j < body_jnt1(b); j++) {
                let jpos = jnt_pos(j);
                let at_origin = jnt_at_origin(j);
                var anchor = pos;
                if !at_origin {
                    anchor = pos + qrot(rot, jpos);
                }
                let axis = qrot(rot, jnt_axis(j));
                xanchor[j] = anchor;
                xaxis[j] = axis;
                let qa = jnt_qadr(j);
                let q = qpos[qa] - qpos0(qa);
                if jnt_kind(j) == JOINT_SLIDE {
                    pos += axis * q;
                } else {
                    rot = qmul(rot, axis_angle(jnt_axis(j), q));
                    if !at_origin {
                        pos = anchor - qrot(rot, jpos);
                    }
                }
            }
        }
        rot = normalize(rot);
        let mat = qmat(rot);
        xpos[b] = pos;
        xquat[b] = rot;
        xmat[b] = mat;
        xipos[b] = pos + mat * body_ipos(b);
        ximat[b] = mat * body_imat(b);
    }
    for (var g = 0u; g < NG; g++) {
        let b = geom_body(g);
        geom_xpos[g] = xpos[b] + xmat[b] * geom_pos(g);
        geom_xmat[g] = xmat[b] * geom_mat(g);
    }
}

fn com_pos() {
    for (var b = 0u; b < NB; b++) {
        subtree_com[b] = xipos[b] * body_mass(b);
    }
    for (var b = NB - 1u; b >= 2u; b--) {
        let p = body_parent(b);
        subtree_com[p] += subtree_com[b];
    }
    for (var b = 1u; b < NB; b++) {
        let m = body_subtree_mass(b);
        if m > 1e-15 {
            subtree_com[b] /= m;
        } else {
            subtree_com[b] = xipos[b];
        }
    }
    com0 = subtree_com[1];
    subtree_com[0] = com0;

    cinert_rot[0] = mat3x3<f32>();
    cinert_h[0] = vec3<f32>(0.0);
    cinert_m[0] = 0.0;
    for (var b = 1u; b < NB; b++) {
        let r = ximat[b];
        let inertia = body_inertia(b);
        let diag = mat3x3<f32>(vec3<f32>(inertia.x, 0.0, 0.0), vec3<f32>(0.0, inertia.y, 0.0), vec3<f32>(0.0, 0.0, inertia.z));
        let i_com = (r * diag * transpose(r)) * mass_scale;
        let m = body_mass(b) * mass_scale;
        let c = xipos[b] - com0;
        let eye = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
        cinert_rot[b] = i_com + (eye * dot(c, c) - outer(c)) * m;
        cinert_h[b] = c * m;
        cinert_m[b] = m;
    }

    for (var j = 0u; j < NJ; j++) {
        let a = jnt_dadr(j);
        let kind = jnt_kind(j);
        if kind == JOINT_HINGE {
            let axis = xaxis[j];
            cdof_ang[a] = axis;
            cdof_lin[a] = cross(axis, com0 - xanchor[j]);
        } else if kind == JOINT_SLIDE {
            cdof_ang[a] = vec3<f32>(0.0);
            cdof_lin[a] = xaxis[j];
        } else {
            let rot = xmat[jnt_body(j)];
            let off = com0 - xanchor[j];
            for (var k = 0u; k < 3u; k++) {
                // The unit vector e_k and the body's axis k (column k of its rotation),
                // without indexing a vector or matrix by a variable (see sim_constraint.wgsl).
                let e = vec3<f32>(f32(k == 0u), f32(k == 1u), f32(k == 2u));
                cdof_ang[a + k] = vec3<f32>(0.0);
                cdof_lin[a + k] = e;
                let axis = rot * e;
                cdof_ang[a + 3u + k] = axis;
                cdof_lin[a + 3u + k] = cross(axis, off);
            }
        }
    }
}
