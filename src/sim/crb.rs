//! The joint-space mass matrix by the composite-rigid-body algorithm: MuJoCo's `mj_crb`
//! (MJX `smooth.py`: `crb`; Featherstone 2008, §6.2).

use super::data::Data;
use super::model::Model;

/// `d.qm = M(q)`, dense row-major, with each dof's armature on the diagonal.
///
/// Each body's composite inertia is its own plus its subtree's; `M[i][j]` for dof `j` on the
/// path from dof `i` to the root is `cdof[j] · (crb[body(i)] · cdof[i])`, and zero off that
/// path.
pub fn crb(m: &Model, d: &mut Data) {
    let nb = m.bodies.len();
    let nv = m.nv;
    d.crb[..nb].copy_from_slice(&d.cinert[..nb]);
    for b in (2..nb).rev() {
        let p = m.bodies[b].parent;
        let c = d.crb[b];
        d.crb[p] = d.crb[p] + c;
    }
    d.qm.iter_mut().for_each(|x| *x = 0.0);
    for i in 0..nv {
        let f = d.crb[m.dofs[i].body].mul(d.cdof[i]);
        d.qm[i * nv + i] = d.cdof[i].dot(f) + m.dofs[i].armature;
        let mut j = m.dofs[i].parent;
        while let Some(jj) = j {
            let v = d.cdof[jj].dot(f);
            d.qm[i * nv + jj] = v;
            d.qm[jj * nv + i] = v;
            j = m.dofs[jj].parent;
        }
    }
}
