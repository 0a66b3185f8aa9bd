//! Adam's state for one network: the two moment buffers, the step count, and the one-element
//! buffer that holds Σg² when global-norm clipping is on.

use crate::backend::{AdamBuffers, AdamStep, Backend, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};

/// `[0, n)` as consecutive runs (start, length, factor): the `scaled` runs with their factors,
/// and the gaps between them at 1.
fn cover(n: usize, scaled: &[(usize, usize, f32)]) -> Result<Vec<(usize, usize, f32)>> {
    let mut runs = Vec::with_capacity(2 * scaled.len() + 1);
    let mut at = 0;
    for &(start, len, f) in scaled {
        if start < at || len == 0 || start + len > n {
            return Err(Error::shape(
                "Adam::step_parts",
                format!("run ({start}, {len}) is empty, out of order or past {n} parameters"),
            ));
        }
        if start > at {
            runs.push((at, start - at, 1.0));
        }
        runs.push((start, len, f));
        at = start + len;
    }
    if at < n {
        runs.push((at, n - at, 1.0));
    }
    Ok(runs)
}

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
        self.step_parts(be, params, grads, lr, None, &[])
    }

    /// [`Adam::step_with`], with two options:
    /// - `sumsq`: the Σg² that `cfg.max_grad_norm` clips against, given rather than this
    ///   network's own, so that one clip spans several networks (`torch.nn.utils.clip_grad_norm_`
    ///   over all of them); this network's Σg² is then not recorded.
    /// - `scaled`: ascending, disjoint runs of parameters (start, length, factor) that move by
    ///   factor × their Adam step; every other parameter moves by its step.
    pub fn step_parts(
        &mut self,
        be: &B,
        params: View<B::Buffer>,
        grads: View<B::Buffer>,
        lr: Option<View<B::Buffer>>,
        sumsq: Option<View<B::Buffer>>,
        scaled: &[(usize, usize, f32)],
    ) -> Result<()> {
        if params.len != self.n || grads.len != self.n {
            return Err(Error::shape(
                "Adam::step",
                format!("optimizer holds {} moments, got {} params", self.n, params.len),
            ));
        }
        // The common case, one run at factor 1, without building a list.
        let (whole, listed);
        let runs: &[(usize, usize, f32)] = if scaled.is_empty() && self.n > 0 {
            whole = [(0, self.n, 1.0)];
            &whole
        } else {
            listed = cover(self.n, scaled)?;
            &listed
        };
        self.t += 1;
        let ss = match sumsq {
            Some(ss) => ss,
            None => {
                let ss = View::new(&self.grad_sumsq, 0, 1);
                be.sum_squares(grads, ss)?;
                ss
            }
        };
        for &(start, len, lr_scale) in runs {
            let step = AdamStep {
                lr: self.cfg.lr,
                beta1: self.cfg.betas.0,
                beta2: self.cfg.betas.1,
                eps: self.cfg.eps,
                weight_decay: self.cfg.weight_decay,
                t: self.t,
                max_grad_norm: self.cfg.max_grad_norm,
                lr_scale,
            };
            be.adam(
                step,
                AdamBuffers {
                    params: params.sub(start, len),
                    grads: grads.sub(start, len),
                    m: View::new(&self.m, start, len),
                    v: View::new(&self.v, start, len),
                    grad_sumsq: Some(ss),
                    lr,
                },
            )?;
        }
        Ok(())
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

#[cfg(test)]
mod tests {
    use super::cover;

    /// The scaled runs keep their factors, every gap between them steps at 1, and the runs
    /// tile `[0, n)` exactly.
    #[test]
    fn cover_tiles_the_parameters() {
        let runs = cover(10, &[(2, 3, 0.5), (5, 1, 0.25), (8, 1, 2.0)]).unwrap();
        assert_eq!(
            runs,
            vec![(0, 2, 1.0), (2, 3, 0.5), (5, 1, 0.25), (6, 2, 1.0), (8, 1, 2.0), (9, 1, 1.0)]
        );
        assert_eq!(cover(4, &[]).unwrap(), vec![(0, 4, 1.0)]);
        assert_eq!(cover(4, &[(0, 4, 3.0)]).unwrap(), vec![(0, 4, 3.0)]);
    }

    #[test]
    fn cover_refuses_bad_runs() {
        for bad in [
            &[(3, 2, 0.5), (1, 1, 0.5)][..],
            &[(0, 0, 0.5)],
            &[(2, 9, 0.5)],
            &[(1, 3, 1.0), (2, 1, 1.0)],
        ] {
            let e = cover(10, bad).unwrap_err().to_string();
            assert!(e.contains("Adam::step_parts"), "{bad:?}: {e}");
        }
    }
}
