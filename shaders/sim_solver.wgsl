// sim_solver.wgsl: the constraint solve by MuJoCo's primal Newton method (engine_solver.c:
// mj_solNewton; MJX solver.py; Todorov 2014). The twin of `src/sim/solver.rs`. No bindings
// beyond sim_model.wgsl's.
//
//   f(a) = ½ (a − a₀)ᵀ M (a − a₀) + Σ_{i: J_i a < aref_i} ½ D_i (J_i a − aref_i)²
//   g = M (a − a₀) + Σ_active D_i (J_i a − aref_i) J_iᵀ,   H = M + Σ_active D_i J_iᵀ J_i
//   a ← a + α H⁻¹(−g), α the exact minimiser along the direction (Newton on f' in a bracket)
//
// The stopping tests are the CPU's, in f32: the line search stops at 1e-6 of the first slope
// where the CPU asks for 1e-14, the improvement is summed term by term (see line_search), and
// the improvement test waits for the active set to settle. The minimiser is the same.

// jar = J a − aref and f(a); leaves a − a₀ in tmp and M (a − a₀) in tmp2.
fn evaluate() -> f32 {
    var cost = 0.0;
    for (var r = 0u; r < nefc; r++) {
        var jar = -efc_aref[r];
        for (var k = 0u; k < NV; k++) {
            jar += efc_j[r * NV + k] * qacc[k];
        }
        efc_jar[r] = jar;
        if jar < 0.0 {
            cost += 0.5 * efc_d[r] * jar * jar;
        }
    }
    for (var i = 0u; i < NV; i++) {
        tmp[i] = qacc[i] - qacc_smooth[i];
    }
    var quad = 0.0;
    for (var i = 0u; i < NV; i++) {
        var s = 0.0;
        for (var k = 0u; k < NV; k++) {
            s += qm[i * NV + k] * tmp[k];
        }
        tmp2[i] = s;
        quad += tmp[i] * s;
    }
    return cost + 0.5 * quad;
}

// The slope and curvature of f(a + α dir) at α.
fn slope(alpha: f32, quad: f32, lin: f32) -> vec2<f32> {
    var g = alpha * quad + lin;
    var h = quad;
    for (var r = 0u; r < nefc; r++) {
        let jd = efc_jd[r];
        let v = efc_jar[r] + alpha * jd;
        if v < 0.0 {
            g += efc_d[r] * v * jd;
            h += efc_d[r] * jd * jd;
        }
    }
    return vec2<f32>(g, h);
}

// The step α along dir, and the decrease f(a) − f(a + α dir) it brings, summed term by term
// (the quadratic part, then each row's change) rather than as the difference of two costs:
// in f32 that difference loses a small decrease under a large cost, and the solve would stop
// while the acceleration is still far from the minimiser.
//
// The third component counts the rows whose activity (J a < aref) the step changes.
fn line_search() -> vec3<f32> {
    for (var i = 0u; i < NV; i++) {
        tmp[i] = qacc[i] - qacc_smooth[i];
    }
    var quad = 0.0;
    var lin = 0.0;
    for (var i = 0u; i < NV; i++) {
        var s = 0.0;
        for (var k = 0u; k < NV; k++) {
            s += qm[i * NV + k] * dir[k];
        }
        tmp2[i] = s;
        quad += dir[i] * s;
        lin += tmp[i] * s;
    }
    for (var r = 0u; r < nefc; r++) {
        var s = 0.0;
        for (var k = 0u; k < NV; k++) {
            s += efc_j[r * NV + k] * dir[k];
        }
        efc_jd[r] = s;
    }
    let g0 = slope(0.0, quad, lin).x;
    if g0 >= 0.0 {
        return vec3<f32>(0.0, 0.0, 0.0);
    }
    var lo = 0.0;
    var hi = 3.0e38;
    var alpha = 1.0;
    for (var it = 0u; it < max(ITERATIONS, 50u); it++) {
        let gh = slope(alpha, quad, lin);
        let g = gh.x;
        if abs(g) <= 1e-6 * abs(g0) {
            break;
        }
        if g < 0.0 {
            lo = alpha;
        } else {
            hi = alpha;
        }
        var next = alpha - g / gh.y;
        if !(next > lo && next < hi) {
            next = select(2.0 * max(alpha, lo), 0.5 * (lo + hi), hi < 3.0e38);
        }
        if abs(next - alpha) <= 1e-7 * max(abs(alpha), 1.0) {
            alpha = next;
            break;
        }
        alpha = next;
    }
    var decrease = -(alpha * lin + 0.5 * alpha * alpha * quad);
    var changed = 0.0;
    for (var r = 0u; r < nefc; r++) {
        let jar = efc_jar[r];
        let jd = efc_jd[r];
        let v = jar + alpha * jd;
        let d = 0.5 * efc_d[r];
        if v < 0.0 && jar < 0.0 {
            decrease -= d * alpha * jd * (2.0 * jar + alpha * jd);
        } else if v < 0.0 {
            decrease -= d * v * v;
        } else if jar < 0.0 {
            decrease += d * jar * jar;
        }
        if (v < 0.0) != (jar < 0.0) {
            changed += 1.0;
        }
    }
    return vec3<f32>(alpha, decrease, changed);
}

// 0 when solved; FAULT_HESSIAN or FAULT_COST when the state is broken.
fn solve_constraints() -> u32 {
    for (var i = 0u; i < NV; i++) {
        qacc[i] = qacc_smooth[i];
        qfrc_constraint[i] = 0.0;
    }
    if nefc == 0u {
        return 0u;
    }
    var mean_inertia = 0.0;
    for (var i = 0u; i < NV; i++) {
        mean_inertia += qm[i * NV + i];
    }
    mean_inertia /= f32(NV);
    let scale = 1.0 / (mean_inertia * f32(NV));
    evaluate();
    for (var it = 0u; it < ITERATIONS; it++) {
        for (var i = 0u; i < NV; i++) {
            grad[i] = tmp2[i];
        }
        for (var k = 0u; k < NVV; k++) {
            hess[k] = qm[k];
        }
        for (var r = 0u; r < nefc; r++) {
            if efc_jar[r] < 0.0 {
                let dr = efc_d[r];
                let g = dr * efc_jar[r];
                for (var i = 0u; i < NV; i++) {
                    let ji = efc_j[r * NV + i];
                    if ji == 0.0 {
                        continue;
                    }
                    grad[i] += g * ji;
                    let s = dr * ji;
                    // The lower triangle only: the factorisation reads nothing else.
                    for (var j = 0u; j <= i; j++) {
                        hess[i * NV + j] += s * efc_j[r * NV + j];
                    }
                }
            }
        }
        var gnorm = 0.0;
        for (var i = 0u; i < NV; i++) {
            gnorm += grad[i] * grad[i];
        }
        if scale * sqrt(gnorm) < TOLERANCE {
            break;
        }
        if !cholesky(&hess) {
            return FAULT_HESSIAN;
        }
        for (var i = 0u; i < NV; i++) {
            dir[i] = -grad[i];
        }
        chol_solve(&hess, &dir);
        let step = line_search();
        for (var i = 0u; i < NV; i++) {
            qacc[i] += step.x * dir[i];
        }
        let cost = evaluate();
        if !finite(cost) {
            return FAULT_COST;
        }
        // MuJoCo's test on the improvement, but only once the step leaves every row's activity
        // as it was: while the active set moves, a small f32 decrease does not mean that the
        // minimiser is near (a step that stalls on a poorly resolved direction is followed by
        // another from the new point).
        if step.z == 0.0 && scale * step.y < TOLERANCE {
            break;
        }
    }
    for (var r = 0u; r < nefc; r++) {
        var f = 0.0;
        if efc_jar[r] < 0.0 {
            f = -efc_d[r] * efc_jar[r];
        }
        efc_force[r] = f;
        if f != 0.0 {
            for (var i = 0u; i < NV; i++) {
                qfrc_constraint[i] += efc_j[r * NV + i] * f;
            }
        }
    }
    return 0u;
}
