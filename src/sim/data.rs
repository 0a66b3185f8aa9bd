//! Everything one world computes during a step, as MuJoCo's `mjData` holds it: allocated once
//! per thread from the model's sizes and reused, so a step never allocates.

use glam::{DMat3, DQuat, DVec3};

use super::model::Model;
use super::spatial::{Force, Inertia, Motion};

/// One contact point between two geoms.
#[derive(Clone, Copy, Debug, Default)]
pub struct Contact {
    /// Midpoint between the two surfaces.
    pub pos: DVec3,
    /// Unit normal from geom1 to geom2, then the two tangents (MuJoCo's `contact.frame` rows).
    pub frame: [DVec3; 3],
    /// Signed distance between the surfaces (negative: penetration).
    pub dist: f64,
    /// The pair in `Model::pairs` this contact belongs to.
    pub pair: usize,
    /// First constraint row of this contact.
    pub row: usize,
    /// The sliding friction its cone was built with.
    pub mu: f64,
}

/// What a constraint row is, for its regulariser and cone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RowKind {
    #[default]
    Limit,
    /// A frictionless contact (condim 1).
    Frictionless,
    /// One edge of a pyramidal friction cone (condim 3: four edges a contact).
    Pyramidal,
}

/// Per-world scratch and results of one forward pass.
#[derive(Clone, Debug)]
pub struct Data {
    // Kinematics (per body, per joint, per geom).
    pub xpos: Vec<DVec3>,
    pub xquat: Vec<DQuat>,
    pub xmat: Vec<DMat3>,
    pub xipos: Vec<DVec3>,
    pub ximat: Vec<DMat3>,
    pub xanchor: Vec<DVec3>,
    pub xaxis: Vec<DVec3>,
    pub geom_xpos: Vec<DVec3>,
    pub geom_xmat: Vec<DMat3>,
    /// Centre of mass of each body's subtree.
    pub subtree_com: Vec<DVec3>,
    /// The spatial reference point: `subtree_com` of the root body.
    pub com0: DVec3,
    // Com-based quantities.
    pub cinert: Vec<Inertia>,
    pub crb: Vec<Inertia>,
    pub cdof: Vec<Motion>,
    pub cdof_dot: Vec<Motion>,
    pub cvel: Vec<Motion>,
    pub cacc: Vec<Motion>,
    pub cfrc: Vec<Force>,
    /// External (contact) wrench on each body at the reference point, MuJoCo's `cfrc_ext`
    /// once `mj_rnePostConstraint` has run.
    pub cfrc_ext: Vec<Force>,
    // Joint space (nv, or nv × nv row-major).
    pub qm: Vec<f64>,
    pub qm_chol: Vec<f64>,
    pub qfrc_bias: Vec<f64>,
    pub qfrc_passive: Vec<f64>,
    pub qfrc_actuator: Vec<f64>,
    pub qfrc_smooth: Vec<f64>,
    pub qacc_smooth: Vec<f64>,
    pub qacc: Vec<f64>,
    pub qfrc_constraint: Vec<f64>,
    // Contacts and constraint rows.
    pub contacts: Vec<Contact>,
    pub ncon: usize,
    pub nefc: usize,
    pub efc_kind: Vec<RowKind>,
    /// The contact (for contact rows) or dof (for limits) a row belongs to.
    pub efc_id: Vec<usize>,
    /// Row-major `max_rows × nv`.
    pub efc_j: Vec<f64>,
    pub efc_pos: Vec<f64>,
    pub efc_margin: Vec<f64>,
    pub efc_r: Vec<f64>,
    pub efc_d: Vec<f64>,
    pub efc_aref: Vec<f64>,
    pub efc_force: Vec<f64>,
    /// Solver scratch.
    pub efc_jar: Vec<f64>,
    pub efc_jd: Vec<f64>,
    pub hess: Vec<f64>,
    pub grad: Vec<f64>,
    pub dir: Vec<f64>,
    pub tmp: Vec<f64>,
    pub tmp2: Vec<f64>,
    /// Newton iterations the last solve took.
    pub solver_iterations: usize,
    // Integrator scratch.
    pub qpos_start: Vec<f64>,
    pub qvel_start: Vec<f64>,
    pub rk_qvel: [Vec<f64>; 4],
    pub rk_qacc: [Vec<f64>; 4],
    pub qvel_sum: Vec<f64>,
    /// Per stage, each free joint's accumulated rotation Θ (indexed by its first rotational dof).
    pub rk_theta: [Vec<DVec3>; 4],
}

impl Data {
    pub fn new(m: &Model) -> Data {
        let nb = m.bodies.len();
        let (nv, nq) = (m.nv, m.nq);
        let rows = m.max_rows;
        let vb = |x: DVec3| vec![x; nb];
        Data {
            xpos: vb(DVec3::ZERO),
            xquat: vec![DQuat::IDENTITY; nb],
            xmat: vec![DMat3::IDENTITY; nb],
            xipos: vb(DVec3::ZERO),
            ximat: vec![DMat3::IDENTITY; nb],
            xanchor: vec![DVec3::ZERO; m.joints.len()],
            xaxis: vec![DVec3::ZERO; m.joints.len()],
            geom_xpos: vec![DVec3::ZERO; m.geoms.len()],
            geom_xmat: vec![DMat3::IDENTITY; m.geoms.len()],
            subtree_com: vb(DVec3::ZERO),
            com0: DVec3::ZERO,
            cinert: vec![Inertia::ZERO; nb],
            crb: vec![Inertia::ZERO; nb],
            cdof: vec![Motion::ZERO; nv],
            cdof_dot: vec![Motion::ZERO; nv],
            cvel: vec![Motion::ZERO; nb],
            cacc: vec![Motion::ZERO; nb],
            cfrc: vec![Force::ZERO; nb],
            cfrc_ext: vec![Force::ZERO; nb],
            qm: vec![0.0; nv * nv],
            qm_chol: vec![0.0; nv * nv],
            qfrc_bias: vec![0.0; nv],
            qfrc_passive: vec![0.0; nv],
            qfrc_actuator: vec![0.0; nv],
            qfrc_smooth: vec![0.0; nv],
            qacc_smooth: vec![0.0; nv],
            qacc: vec![0.0; nv],
            qfrc_constraint: vec![0.0; nv],
            contacts: vec![Contact::default(); m.max_contacts],
            ncon: 0,
            nefc: 0,
            efc_kind: vec![RowKind::Limit; rows],
            efc_id: vec![0; rows],
            efc_j: vec![0.0; rows * nv],
            efc_pos: vec![0.0; rows],
            efc_margin: vec![0.0; rows],
            efc_r: vec![0.0; rows],
            efc_d: vec![0.0; rows],
            efc_aref: vec![0.0; rows],
            efc_force: vec![0.0; rows],
            efc_jar: vec![0.0; rows],
            efc_jd: vec![0.0; rows],
            hess: vec![0.0; nv * nv],
            grad: vec![0.0; nv],
            dir: vec![0.0; nv],
            tmp: vec![0.0; nv],
            tmp2: vec![0.0; nv],
            solver_iterations: 0,
            qpos_start: vec![0.0; nq],
            qvel_start: vec![0.0; nv],
            rk_qvel: std::array::from_fn(|_| vec![0.0; nv]),
            rk_qacc: std::array::from_fn(|_| vec![0.0; nv]),
            qvel_sum: vec![0.0; nv],
            rk_theta: std::array::from_fn(|_| vec![DVec3::ZERO; nv]),
        }
    }
}
