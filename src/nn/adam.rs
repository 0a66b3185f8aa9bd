//! Adam's state for one network: the two moment buffers, the step count, and the one-element
//! buffer that holds Σg² when global-norm clipping is on.

use crate::backend::{AdamBuffers, AdamStep, Backend, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    pub lr: f32,
    /// (β₁, β₂) = (0.9, 0.999): Kingma & Ba 2015 and PyTorch's defaults.
    pub betas: (f32, f32),
    /// 1e-8: PyTorch's default. (SB3's PPO uses 1e-5; set it per algorithm.)
    pub eps: f32,
    pub weight_decay: f32,
    pub max_grad_norm: Option<f32>,
}

impl AdamConfig {
    pub fn new(lr: f32) -> Self {
        AdamConfig { lr, betas: (0.9, 0.999), eps: 1e-8, weight_decay: 0.0, max_grad_norm: None }
    }
    pub fn validate(&self, name: &str) -> Result<()> {
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(Error::Config(format!(
                "{name}: learning rate must be positive, got {}",
                self.lr
            )));
        }
        if let Some(n) = self.max_grad_norm {
            // Written so that NaN fails too.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(n > 0.0) {
                return Err(Error::Config(format!(
                    "{name}: max_grad_norm must be positive, got {n}"
                )));
            }
        }
        Ok(())
    }
}

pub struct Adam<B: Backend> {
    pub cfg: AdamConfig,
    pub t: u32,
    pub m: B::Buffer,
    pub v: B::Buffer,
    /// Σg² of the last step, when clipping (read it for the gradient-norm diagnostic).
    pub grad_sumsq: B::Buffer,
    n: usize,
}

impl<B: Backend> Adam<B> {
    pub fn new(be: &B, cfg: AdamConfig, num_params: usize) -> Result<Self> {
        Ok(Adam {
            cfg,
            t: 0,
            m: be.zeros(num_params)?,
            v: be.zeros(num_params)?,
            grad_sumsq: be.zeros(1)?,
            n: num_params,
        })
    }

    /// One step. Always records Σg² (one extra reduction) so the gradient norm can be logged.
    pub fn step(&mut self, be: &B, params: View<B::Buffer>, grads: View<B::Buffer>) -> Result<()> {
        self.step_with(be, params, grads, None)
    }

    /// [`Adam::step`] with the learning rate read from the device scalar `lr[0]` when given
    /// (PPO's KL schedule), instead of `cfg.lr`.
    pub fn step_with(
        &mut self,
        be: &B,
        params: View<B::Buffer>,
        grads: View<B::Buffer>,
        lr: Option<View<B::Buffer>>,
    ) -> Result<()> {
        if params.len != self.n || grads.len != self.n {
            return Err(Error::shape(
                "Adam::step",
                format!("optimizer holds {} moments, got {} params", self.n, params.len),
            ));
        }
        self.t += 1;
        let ss = View::new(&self.grad_sumsq, 0, 1);
        be.sum_squares(grads, ss)?;
        let step = AdamStep {
            lr: self.cfg.lr,
            beta1: self.cfg.betas.0,
            beta2: self.cfg.betas.1,
            eps: self.cfg.eps,
            weight_decay: self.cfg.weight_decay,
            t: self.t,
            max_grad_norm: self.cfg.max_grad_norm,
        };
        be.adam(
            step,
            AdamBuffers {
                params,
                grads,
                m: View::new(&self.m, 0, self.n),
                v: View::new(&self.v, 0, self.n),
                grad_sumsq: Some(ss),
                lr,
            },
        )
    }

    /// The moments, the step count and the learning rate (which PPO's schedule moves).
    pub fn save(&self, be: &B, snap: &mut Snapshot, name: &str) -> Result<()> {
        snap.put_f32(format!("{name}.m"), be.read(View::new(&self.m, 0, self.n))?);
        snap.put_f32(format!("{name}.v"), be.read(View::new(&self.v, 0, self.n))?);
        snap.put_u64(format!("{name}.t"), self.t as u64);
        snap.put_f32(format!("{name}.lr"), vec![self.cfg.lr]);
        Ok(())
    }

    pub fn load(&mut self, be: &B, snap: &Snapshot, name: &str) -> Result<()> {
        be.write(View::new(&self.m, 0, self.n), snap.f32(&format!("{name}.m"), self.n)?)?;
        be.write(View::new(&self.v, 0, self.n), snap.f32(&format!("{name}.v"), self.n)?)?;
        self.t = snap.u64(&format!("{name}.t"))? as u32;
        self.cfg.lr = snap.f32(&format!("{name}.lr"), 1)?[0];
        Ok(())
    }
}
