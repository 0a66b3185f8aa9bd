//! Articulated-body physics in generalised coordinates, made for batches of small worlds and
//! faithful to MuJoCo: the same model (`Model`, read from MuJoCo's compiled values), the same
//! stages (kinematics, composite-rigid-body mass matrix, recursive Newton–Euler, passive forces,
//! collision, soft constraints with MuJoCo's impedance and pyramidal cones, the primal Newton
//! solve) and the same integrators.
//!
//! One world's state is `(qpos, qvel)` plus its `ctrl`; everything else is recomputed each step
//! in a [`Data`] that is allocated once per thread and reused, so stepping never allocates.
//! [`Batch`] holds N worlds as flat arrays (world-major) and steps them in parallel chunks with
//! one `Data` per chunk; one world and 65536 take the same code path.
//!
//! The stages, one file each, in the order [`forward::forward`] runs them: [`kinematics`],
//! [`crb`], [`factor`], [`rne`], [`passive`], [`collision`], [`constraint`], [`solver`], then
//! [`integrator`].

// The stages index several per-dof arrays with one index, as MuJoCo's C code and the formulas it
// implements do (`qvel[i] += h * qacc[i]`); zipping three or four iterators would hide them.
#![allow(clippy::needless_range_loop)]

pub mod collision;
pub mod constraint;
pub mod crb;
pub mod data;
pub mod factor;
pub mod forward;
pub mod gpu;
pub mod integrator;
pub mod kinematics;
pub mod model;
pub mod passive;
pub mod rne;
pub mod solver;
pub mod spatial;

pub use data::Data;
pub use forward::{contact_wrenches, forward, Params};
pub use integrator::{step, StepFault};
pub use model::Model;

use rayon::prelude::*;

/// The robot models swarmrl ships, compiled into the binary.
pub fn builtin_model(name: &str) -> crate::error::Result<Model> {
    let (text, file) = match name {
        "cheetah" => {
            (include_str!("../../assets/models/cheetah.json"), "assets/models/cheetah.json")
        }
        "hopper" => (include_str!("../../assets/models/hopper.json"), "assets/models/hopper.json"),
        "ant" => (include_str!("../../assets/models/ant.json"), "assets/models/ant.json"),
        other => {
            return Err(crate::error::Error::Config(format!(
                "no built-in model '{other}' (built in: cheetah, hopper, ant)"
            )))
        }
    };
    Model::from_json(text, file)
}

/// N worlds of one model: states as flat world-major arrays.
#[derive(Clone, Debug)]
pub struct Batch {
    pub n: usize,
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub ctrl: Vec<f64>,
    pub params: Vec<Params>,
    /// Set for a world whose last step faulted; its state is unusable until reset.
    pub fault: Vec<bool>,
}

impl Batch {
    /// `n` worlds at the model's reference pose, at rest.
    pub fn new(m: &Model, n: usize) -> Batch {
        let mut qpos = Vec::with_capacity(n * m.nq);
        for _ in 0..n {
            qpos.extend_from_slice(&m.qpos0);
        }
        Batch {
            n,
            nq: m.nq,
            nv: m.nv,
            nu: m.nu,
            qpos,
            qvel: vec![0.0; n * m.nv],
            ctrl: vec![0.0; n * m.nu],
            params: vec![Params::default(); n],
            fault: vec![false; n],
        }
    }
}

/// Steps many worlds in parallel: one [`Data`] per chunk of worlds, made once.
pub struct Stepper {
    chunks: Vec<Data>,
}

impl Stepper {
    /// Scratch for `threads` parallel chunks (rayon's thread count when 0).
    pub fn new(m: &Model, threads: usize) -> Stepper {
        let t = if threads == 0 { rayon::current_num_threads() } else { threads };
        Stepper { chunks: (0..t.max(1)).map(|_| Data::new(m)).collect() }
    }

    /// The chunk size that spreads `n` worlds over the scratch blocks.
    pub fn chunk(&self, n: usize) -> usize {
        n.div_ceil(self.chunks.len()).max(1)
    }

    /// Advances every world of `batch` by `substeps` physics steps under its `ctrl`. A world
    /// that faults stops there with `fault` set.
    pub fn step(&mut self, m: &Model, batch: &mut Batch, substeps: usize) {
        let (nq, nv, nu) = (m.nq, m.nv, m.nu);
        let chunk = self.chunk(batch.n);
        let qpos = batch.qpos.par_chunks_mut(chunk * nq);
        let qvel = batch.qvel.par_chunks_mut(chunk * nv);
        let ctrl = batch.ctrl.par_chunks(chunk * nu.max(1));
        let params = batch.params.par_chunks(chunk);
        let fault = batch.fault.par_chunks_mut(chunk);
        self.chunks.par_iter_mut().zip(qpos).zip(qvel).zip(ctrl).zip(params).zip(fault).for_each(
            |(((((d, qpos), qvel), ctrl), params), fault)| {
                for w in 0..fault.len() {
                    if fault[w] {
                        continue;
                    }
                    let qp = &mut qpos[w * nq..(w + 1) * nq];
                    let qv = &mut qvel[w * nv..(w + 1) * nv];
                    let u = &ctrl[w * nu..(w + 1) * nu];
                    for _ in 0..substeps {
                        if step(m, d, qp, qv, u, &params[w]).is_err() {
                            fault[w] = true;
                            break;
                        }
                    }
                }
            },
        );
    }
}
