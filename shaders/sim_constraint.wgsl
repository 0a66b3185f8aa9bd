// sim_constraint.wgsl: constraint rows for joint limits and contacts as MuJoCo's soft
// constraints (engine_core_constraint.c: mj_instantiateLimit, mj_instantiateContact,
// mj_diagApprox, mj_makeImpedance, mj_referenceConstraint; MJX constraint.py; Todorov, "Convex
// and analytically-invertible dynamics with contacts and constraints", ICRA 2014). The twin of
// `src/sim/constraint.rs`. No bindings beyond sim_model.wgsl's.
//
//   R_i    = max((1 − d)/d · Â_i, mjMINVAL),  d = impedance(pos, margin) from solimp
//   aref_i = −b (J_i q̇) − k d (pos_i − margin_i),  b = 2/(d_max τ), k = 1/(d_max² τ² ζ²),
//            τ raised to 2·timestep (refsafe); negative solref gives (k, b) directly
//   limits: J = ∓e_dof, Â = dof_invweight0; contacts (condim 3): the pyramid edges
//   J_n ± μ J_t, R = 2 μ² R(Â = tran (1 + μ²)) / impratio, tran = Σ body_invweight0[0];
//   condim 1: J_n alone. Rows come limits first, then contacts, as MuJoCo orders them.

fn impedance(si: u32, pos: f32, margin: f32) -> f32 {
    let d0 = clamp(mf(si), MINIMP, MAXIMP);
    let dw = clamp(mf(si + 1u), MINIMP, MAXIMP);
    let width = max(mf(si + 2u), 0.0);
    let mid = clamp(mf(si + 3u), MINIMP, MAXIMP);
    let power = max(mf(si + 4u), 1.0);
    if d0 == dw || width <= MINVAL {
        return 0.5 * (d0 + dw);
    }
    let x = abs((pos - margin) / width);
    if x >= 1.0 {
        return dw;
    }
    if x <= 0.0 {
        return d0;
    }
    var y = x;
    if power != 1.0 {
        if x <= mid {
            y = (1.0 / ipow(mid, power - 1.0)) * ipow(x, power);
        } else {
            y = 1.0 - (1.0 / ipow(1.0 - mid, power - 1.0)) * ipow(1.0 - x, power);
        }
    }
    return d0 + y * (dw - d0);
}

// a^b with MuJoCo's exact products for the powers 1 and 2.
fn ipow(a: f32, b: f32) -> f32 {
    if b == 1.0 {
        return a;
    }
    if b == 2.0 {
        return a * a;
    }
    return pow(a, b);
}

fn regulariser(imp: f32, diag_approx: f32) -> f32 {
    return max((1.0 - imp) * diag_approx / imp, MINVAL);
}

// Writes row i's D and aref; its Jacobian is already in efc_j.
fn set_row(i: u32, pos: f32, margin: f32, imp: f32, r: f32, solref: u32, solimp: u32) {
    efc_d[i] = 1.0 / r;
    let dmax = clamp(mf(solimp + 1u), MINIMP, MAXIMP);
    let s0 = mf(solref);
    let s1 = mf(solref + 1u);
    var k: f32;
    var b: f32;
    if s0 > 0.0 {
        let tc = max(s0, 2.0 * TIMESTEP);
        k = 1.0 / max(dmax * dmax * tc * tc * s1 * s1, MINVAL);
        b = 2.0 / max(dmax * tc, MINVAL);
    } else {
        k = -s0 / max(dmax * dmax, MINVAL);
        b = -s1 / max(dmax, MINVAL);
    }
    var vel = 0.0;
    for (var j = 0u; j < NV; j++) {
        vel += efc_j[i * NV + j] * qvel[j];
    }
    efc_aref[i] = -b * vel - k * imp * (pos - margin);
}

// Scratch for one contact's frame Jacobian (normal, tangent, tangent rows). Module-scope, not
// a local inside the contact loop: a compiler that allocates a loop-local array on every
// iteration grows its stack without bound (lavapipe does, and corrupts other invocations).
var<private> fj: array<f32, CAP_NV3>;

fn make_constraints() {
    var r = 0u;
    for (var j = 0u; j < NJ; j++) {
        if !jnt_limited(j) {
            continue;
        }
        let range = jnt_range(j);
        let value = qpos[jnt_qadr(j)];
        let margin = jnt_margin(j);
        let da = jnt_dadr(j);
        for (var side = 0u; side < 2u; side++) {
            let s = select(1.0, -1.0, side == 0u);
            let dist = select(range.y - value, value - range.x, side == 0u);
            if dist < margin {
                for (var k = 0u; k < NV; k++) {
                    efc_j[r * NV + k] = 0.0;
                }
                efc_j[r * NV + da] = -s;
                let imp = impedance(jnt_solimp(j), dist, margin);
                set_row(r, dist, margin, imp, regulariser(imp, dof_invweight(da)), jnt_solref(j), jnt_solimp(j));
                r += 1u;
            }
        }
    }
    for (var c = 0u; c < ncon; c++) {
        let p = con_pair[c];
        con_row[c] = r;
        let b1 = geom_body(pair_geom1(p));
        let b2 = geom_body(pair_geom2(p));
        let includemargin = pair_margin(p) - pair_gap(p);
        let tran = body_invweight_tran(b1) + body_invweight_tran(b2);
        let imp = impedance(pair_solimp(p), con_dist[c], includemargin);
        // The contact frame's rows of J(body2, pos) − J(body1, pos).
        for (var k = 0u; k < 3u * NV; k++) {
            fj[k] = 0.0;
        }
        for (var side = 0u; side < 2u; side++) {
            let bb = select(b1, b2, side == 0u);
            let sign = select(-1.0, 1.0, side == 0u);
            var d = NONE;
            if bb != 0u {
                d = body_last_dof(bb);
            }
            while d != NONE {
                let lin = cdof_lin[d] + cross(cdof_ang[d], con_pos[c] - com0);
                fj[d] += sign * dot(con_n[c], lin);
                fj[NV + d] += sign * dot(con_t1[c], lin);
                fj[2u * NV + d] += sign * dot(con_t2[c], lin);
                d = dof_parent(d);
            }
        }
        if pair_condim(p) == 1u {
            for (var k = 0u; k < NV; k++) {
                efc_j[r * NV + k] = fj[k];
            }
            set_row(r, con_dist[c], includemargin, imp, regulariser(imp, tran), pair_solref(p), pair_solimp(p));
            r += 1u;
            continue;
        }
        let mu = pair_mu(p) * friction_scale;
        con_mu[c] = mu;
        for (var t = 0u; t < 2u; t++) {
            for (var e = 0u; e < 2u; e++) {
                let s = select(-1.0, 1.0, e == 0u);
                let row = r + 2u * t + e;
                for (var k = 0u; k < NV; k++) {
                    efc_j[row * NV + k] = fj[k] + s * mu * fj[(t + 1u) * NV + k];
                }
            }
        }
        let r0 = regulariser(imp, tran + mu * mu * tran);
        let mu_reg = mu * sqrt(1.0 / max(IMPRATIO, MINVAL));
        let rpy = 2.0 * mu_reg * mu_reg * r0;
        for (var e = 0u; e < 4u; e++) {
            set_row(r + e, con_dist[c], includemargin, imp, rpy, pair_solref(p), pair_solimp(p));
        }
        r += 4u;
    }
    nefc = r;
}
