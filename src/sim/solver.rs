//! The constraint solve: MuJoCo's primal Newton method (`engine_solver.c`: `mj_solNewton`;
//! MJX `solver.py`; Todorov 2014). It minimises the convex
//!
//! `f(a) = ½ (a - a₀)ᵀ M (a - a₀) + Σ_{i: J_i a < aref_i} ½ D_i (J_i a - aref_i)²`
//!
//! over joint accelerations `a`, with `a₀` the unconstrained acceleration. The minimiser is
//! unique (M is positive definite), so any converged method reaches MuJoCo's answer; Newton
//! steps with an exact line search converge in a few iterations because `f` is piecewise
//! quadratic.

use super::data::Data;
use super::factor::{cholesky, mul_mat_vec, solve};
use super::model::Model;

/// Solves for `d.qacc`, `d.efc_force` and `d.qfrc_constraint`. Returns false when the
/// Hessian cannot be factored (a non-finite state).
pub fn solve_constraints(m: &Model, d: &mut Data) -> bool {
    let nv = m.nv;
    let nefc = d.nefc;
    d.qacc.copy_from_slice(&d.qacc_smooth);
    d.solver_iterations = 0;
    if nefc == 0 {
        d.qfrc_constraint.iter_mut().for_each(|x| *x = 0.0);
        return true;
    }
    // MuJoCo's stopping scale: 1 / (mean inertia · nv).
    let mean_inertia = (0..nv).map(|i| d.qm[i * nv + i]).sum::<f64>() / nv as f64;
    let scale = 1.0 / (mean_inertia * nv.max(1) as f64);
    let mut cost = evaluate(m, d);
    for it in 0..m.opt.iterations {
        d.solver_iterations = it + 1;
        // Gradient g = M (a - a₀) - Jᵀ f and Hessian H = M + Σ_active D_i J_iᵀ J_i;
        // `evaluate` at the current `a` left M (a - a₀) in `d.tmp2`.
        d.grad.copy_from_slice(&d.tmp2);
        d.hess.copy_from_slice(&d.qm);
        for r in 0..nefc {
            if d.efc_jar[r] < 0.0 {
                let row = &d.efc_j[r * nv..(r + 1) * nv];
                let dr = d.efc_d[r];
                let g = dr * d.efc_jar[r];
                for (gi, ji) in d.grad.iter_mut().zip(row) {
                    *gi += g * ji;
                }
                // The lower triangle only (the factorisation reads nothing else), over the
                // row's non-zeros: a contact's row is zero off its body's chain to the root.
                let mut nz = [0usize; super::model::MAX_DOFS];
                let mut n = 0;
                for (i, &ji) in row.iter().enumerate() {
                    if ji != 0.0 {
                        nz[n] = i;
                        n += 1;
                    }
                }
                for (a, &i) in nz[..n].iter().enumerate() {
                    let s = dr * row[i];
                    let hrow = &mut d.hess[i * nv..(i + 1) * nv];
                    for &j in &nz[..=a] {
                        hrow[j] += s * row[j];
                    }
                }
            }
        }
        let gnorm = d.grad.iter().map(|g| g * g).sum::<f64>().sqrt();
        if scale * gnorm < m.opt.tolerance {
            break;
        }
        if !cholesky(&mut d.hess, nv) {
            return false;
        }
        for i in 0..nv {
            d.dir[i] = -d.grad[i];
        }
        solve(&d.hess, nv, &mut d.dir);
        let alpha = line_search(m, d);
        for i in 0..nv {
            d.qacc[i] += alpha * d.dir[i];
        }
        let new_cost = evaluate(m, d);
        let improvement = scale * (cost - new_cost);
        cost = new_cost;
        if !cost.is_finite() {
            return false;
        }
        if improvement < m.opt.tolerance {
            break;
        }
    }
    // Forces of the final acceleration.
    d.qfrc_constraint.iter_mut().for_each(|x| *x = 0.0);
    for r in 0..nefc {
        let f = if d.efc_jar[r] < 0.0 { -d.efc_d[r] * d.efc_jar[r] } else { 0.0 };
        d.efc_force[r] = f;
        if f != 0.0 {
            for i in 0..nv {
                d.qfrc_constraint[i] += d.efc_j[r * nv + i] * f;
            }
        }
    }
    true
}

/// `jar = J a - aref` for the current `d.qacc`, and the cost `f(a)`; leaves `a - a₀` in
/// `d.tmp` and `M (a - a₀)` in `d.tmp2`.
fn evaluate(m: &Model, d: &mut Data) -> f64 {
    let nv = m.nv;
    let mut cost = 0.0;
    for r in 0..d.nefc {
        let row = &d.efc_j[r * nv..(r + 1) * nv];
        let jar = row.iter().zip(&d.qacc).map(|(a, b)| a * b).sum::<f64>() - d.efc_aref[r];
        d.efc_jar[r] = jar;
        if jar < 0.0 {
            cost += 0.5 * d.efc_d[r] * jar * jar;
        }
    }
    for i in 0..nv {
        d.tmp[i] = d.qacc[i] - d.qacc_smooth[i];
    }
    mul_mat_vec(&d.qm, nv, &d.tmp, &mut d.tmp2);
    cost + 0.5 * d.tmp.iter().zip(&d.tmp2).map(|(a, b)| a * b).sum::<f64>()
}

/// The exact minimiser along `d.dir` of the piecewise-quadratic `f(a + α dir)`: Newton's
/// method on its derivative, safeguarded by bisection of the bracket `[lo, hi]`.
fn line_search(m: &Model, d: &mut Data) -> f64 {
    let nv = m.nv;
    // Quadratic part: ½ α² dᵀMd + α (a - a₀)ᵀ M d.
    for i in 0..nv {
        d.tmp[i] = d.qacc[i] - d.qacc_smooth[i];
    }
    mul_mat_vec(&d.qm, nv, &d.dir, &mut d.tmp2);
    let quad: f64 = d.dir.iter().zip(&d.tmp2).map(|(a, b)| a * b).sum();
    let lin: f64 = d.tmp.iter().zip(&d.tmp2).map(|(a, b)| a * b).sum();
    for r in 0..d.nefc {
        let row = &d.efc_j[r * nv..(r + 1) * nv];
        d.efc_jd[r] = row.iter().zip(&d.dir).map(|(a, b)| a * b).sum();
    }
    let slope = |alpha: f64, d: &Data| -> (f64, f64) {
        let (mut g, mut h) = (alpha * quad + lin, quad);
        for r in 0..d.nefc {
            let jd = d.efc_jd[r];
            let v = d.efc_jar[r] + alpha * jd;
            if v < 0.0 {
                g += d.efc_d[r] * v * jd;
                h += d.efc_d[r] * jd * jd;
            }
        }
        (g, h)
    };
    let (g0, _) = slope(0.0, d);
    if g0 >= 0.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
    let mut alpha = 1.0;
    for _ in 0..m.opt.iterations.max(50) {
        let (g, h) = slope(alpha, d);
        if g.abs() <= 1e-14 * g0.abs() {
            break;
        }
        if g < 0.0 {
            lo = alpha;
        } else {
            hi = alpha;
        }
        let mut next = alpha - g / h;
        if !(next > lo && next < hi) {
            next = if hi.is_finite() { 0.5 * (lo + hi) } else { 2.0 * alpha.max(lo) };
        }
        if (next - alpha).abs() <= 1e-15 * alpha.abs().max(1.0) {
            alpha = next;
            break;
        }
        alpha = next;
    }
    alpha
}
