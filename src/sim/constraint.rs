//! Constraint rows for joint limits and contacts, as MuJoCo's soft constraints
//! (`engine_core_constraint.c`: `mj_instantiateLimit`, `mj_instantiateContact`, `mj_diagApprox`,
//! `mj_makeImpedance`, `mj_referenceConstraint`; MJX `constraint.py`; the model is Todorov,
//! "Convex and analytically-invertible dynamics with contacts and constraints", ICRA 2014).
//!
//! Each row `i` has a Jacobian `J_i`, a distance `pos_i` (negative: violated) and margin, a
//! regulariser `R_i = (1 - d)/d · Â_i` from the impedance `d(pos)` (`solimp`) and an approximate
//! inverse inertia `Â_i`, and a reference acceleration
//! `aref_i = -b (J_i q̇) - k d (pos_i - margin_i)` with `b = 2/(d_max τ)` and
//! `k = 1/(d_max² τ² ζ²)` from `solref = (τ, ζ)`.

use super::data::{Data, RowKind};
use super::model::{Model, MAX_DOFS};

/// MuJoCo's `mjMINVAL`, `mjMINIMP` and `mjMAXIMP`.
const MINVAL: f64 = 1e-15;
const MINIMP: f64 = 0.0001;
const MAXIMP: f64 = 0.9999;

/// Builds every row into `d.efc_*`: limits first, then contacts (MuJoCo's order). Needs
/// kinematics, `cdof` and contacts.
pub fn make_constraints(m: &Model, d: &mut Data, qpos: &[f64], qvel: &[f64], friction_scale: f64) {
    let nv = m.nv;
    let mut r = 0;
    for jnt in &m.joints {
        let Some([lo, hi]) = jnt.range else { continue };
        let value = qpos[jnt.qpos_adr];
        for side in [-1.0f64, 1.0] {
            let dist = if side < 0.0 { value - lo } else { hi - value };
            if dist < jnt.margin {
                let row = &mut d.efc_j[r * nv..(r + 1) * nv];
                row.fill(0.0);
                row[jnt.dof_adr] = -side;
                let imp = impedance(&jnt.solimp, dist, jnt.margin);
                let reg = regulariser(imp, m.dofs[jnt.dof_adr].invweight0);
                let spec = Row {
                    kind: RowKind::Limit,
                    id: jnt.dof_adr,
                    pos: dist,
                    margin: jnt.margin,
                    imp,
                    r: reg,
                    solref: &jnt.solref,
                    solimp: &jnt.solimp,
                };
                set_row(m, d, r, &spec, qvel);
                r += 1;
            }
        }
    }
    for c in 0..d.ncon {
        let con = d.contacts[c];
        let pair = &m.pairs[con.pair];
        d.contacts[c].row = r;
        let b1 = m.geoms[pair.geom1].body;
        let b2 = m.geoms[pair.geom2].body;
        let includemargin = pair.margin - pair.gap;
        let tran = m.bodies[b1].invweight0[0] + m.bodies[b2].invweight0[0];
        let imp = impedance(&pair.solimp, con.dist, includemargin);
        // The contact frame's rows of J(body2, pos) - J(body1, pos): normal, then tangents.
        let mut frame_j = [[0.0f64; MAX_DOFS]; 3];
        for (body, sign) in [(b2, 1.0), (b1, -1.0)] {
            let mut dof = last_dof(m, body);
            while let Some(j) = dof {
                let cd = d.cdof[j];
                let lin = cd.lin + cd.ang.cross(con.pos - d.com0);
                for k in 0..3 {
                    frame_j[k][j] += sign * con.frame[k].dot(lin);
                }
                dof = m.dofs[j].parent;
            }
        }
        let mut spec = Row {
            kind: RowKind::Frictionless,
            id: c,
            pos: con.dist,
            margin: includemargin,
            imp,
            r: regulariser(imp, tran),
            solref: &pair.solref,
            solimp: &pair.solimp,
        };
        if pair.condim == 1 {
            d.efc_j[r * nv..(r + 1) * nv].copy_from_slice(&frame_j[0][..nv]);
            set_row(m, d, r, &spec, qvel);
            r += 1;
            continue;
        }
        // Pyramid edges J_n ± μ J_t for each tangent, in rows r..r+4.
        let mu = pair.mu * friction_scale;
        d.contacts[c].mu = mu;
        for k in 0..2 {
            for (e, s) in [(2 * k, 1.0), (2 * k + 1, -1.0)] {
                let row = &mut d.efc_j[(r + e) * nv..(r + e + 1) * nv];
                for j in 0..nv {
                    row[j] = frame_j[0][j] + s * mu * frame_j[k + 1][j];
                }
            }
        }
        // MuJoCo's pyramidal regulariser: R from the normal's impedance with
        // Â = tran·(1 + μ²), then R_py = 2 μ_reg² R for all edges, μ_reg = μ/√impratio.
        let r0 = regulariser(imp, tran + mu * mu * tran);
        let mu_reg = mu * (1.0 / m.opt.impratio.max(MINVAL)).sqrt();
        spec.kind = RowKind::Pyramidal;
        spec.r = 2.0 * mu_reg * mu_reg * r0;
        for e in 0..4 {
            set_row(m, d, r + e, &spec, qvel);
        }
        r += 4;
    }
    d.nefc = r;
}

/// The last dof on the path from `body` to the root, if any.
pub(crate) fn last_dof(m: &Model, mut body: usize) -> Option<usize> {
    while body != 0 {
        let b = &m.bodies[body];
        if b.dofs.end > b.dofs.start {
            return Some(b.dofs.end - 1);
        }
        body = b.parent;
    }
    None
}

/// `R = (1 - d)/d · Â`, kept above MuJoCo's `mjMINVAL`.
fn regulariser(imp: f64, diag_approx: f64) -> f64 {
    ((1.0 - imp) * diag_approx / imp).max(MINVAL)
}

/// What one row is, beside its Jacobian.
struct Row<'a> {
    kind: RowKind,
    /// The contact or dof the row belongs to.
    id: usize,
    pos: f64,
    margin: f64,
    /// Impedance at `pos`.
    imp: f64,
    /// Regulariser.
    r: f64,
    solref: &'a [f64; 2],
    solimp: &'a [f64; 5],
}

/// Writes row `i` (its Jacobian already in `d.efc_j`): kind, distance, regulariser and the
/// reference acceleration `-b (J_i q̇) - k d (pos - margin)`.
fn set_row(m: &Model, d: &mut Data, i: usize, row: &Row, qvel: &[f64]) {
    let nv = m.nv;
    d.efc_kind[i] = row.kind;
    d.efc_id[i] = row.id;
    d.efc_pos[i] = row.pos;
    d.efc_margin[i] = row.margin;
    d.efc_r[i] = row.r;
    d.efc_d[i] = 1.0 / row.r;
    let dmax = row.solimp[1].clamp(MINIMP, MAXIMP);
    let solref = row.solref;
    let (k, b) = if solref[0] > 0.0 {
        // MuJoCo's `refsafe`: a time constant below two timesteps is raised to it.
        let tc = solref[0].max(2.0 * m.opt.timestep);
        let dr = solref[1];
        (1.0 / (dmax * dmax * tc * tc * dr * dr).max(MINVAL), 2.0 / (dmax * tc).max(MINVAL))
    } else {
        (-solref[0] / (dmax * dmax).max(MINVAL), -solref[1] / dmax.max(MINVAL))
    };
    let vel: f64 = d.efc_j[i * nv..(i + 1) * nv].iter().zip(qvel).map(|(a, b)| a * b).sum();
    d.efc_aref[i] = -b * vel - k * row.imp * (row.pos - row.margin);
}

/// MuJoCo's impedance `d(x)` for `x = |pos - margin| / width`: `d0` at zero, `dwidth` from
/// `width` on, a two-piece power curve of exponent `power` with its knee at `midpoint` between.
pub fn impedance(solimp: &[f64; 5], pos: f64, margin: f64) -> f64 {
    let d0 = solimp[0].clamp(MINIMP, MAXIMP);
    let dw = solimp[1].clamp(MINIMP, MAXIMP);
    let width = solimp[2].max(0.0);
    let mid = solimp[3].clamp(MINIMP, MAXIMP);
    let power = solimp[4].max(1.0);
    if d0 == dw || width <= MINVAL {
        return 0.5 * (d0 + dw);
    }
    let x = ((pos - margin) / width).abs();
    if x >= 1.0 {
        return dw;
    }
    if x <= 0.0 {
        return d0;
    }
    // Powers 1 and 2 (the default) exactly as products, as MuJoCo computes them.
    let pow = |a: f64, b: f64| {
        if b == 1.0 {
            a
        } else if b == 2.0 {
            a * a
        } else {
            a.powf(b)
        }
    };
    let y = if power == 1.0 {
        x
    } else if x <= mid {
        (1.0 / pow(mid, power - 1.0)) * pow(x, power)
    } else {
        1.0 - (1.0 / pow(1.0 - mid, power - 1.0)) * pow(1.0 - x, power)
    };
    d0 + y * (dw - d0)
}
