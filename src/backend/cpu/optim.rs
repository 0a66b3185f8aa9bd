//! Adam and Polyak averaging on the CPU.

use rayon::prelude::*;

use super::{CpuBuffer, Raw, PAR_MIN};
use crate::backend::{awake, check, AdamBuffers, AdamStep, View};
use crate::error::Result;

/// From this many parameters Adam runs over both cores.
const ADAM_SPLIT: usize = 1 << 15;

pub(super) fn adam(s: AdamStep, bufs: AdamBuffers<CpuBuffer>) -> Result<()> {
    check::adam(&s, &bufs)?;
    let AdamBuffers { params, grads, m, v, grad_sumsq, lr } = bufs;
    let n = params.len;
    let mut s = s;
    if let Some(lr) = lr {
        let r = Raw::new(lr);
        s.lr = unsafe { r.slice() }[0];
        // A device lr of 0 is PPO's early stop: the step is skipped, moments included.
        if s.lr == 0.0 {
            return Ok(());
        }
    }
    s.lr *= s.lr_scale;
    let pr = Raw::new(params);
    let gr = Raw::new(grads);
    let mr = Raw::new(m);
    let vr = Raw::new(v);
    let clip = adam_clip_scale(s, grad_sumsq.map(Raw::new));
    let c = AdamConsts::new(s, clip);
    let (p, g, m, v) = unsafe { (pr.slice_mut(), gr.slice(), mr.slice_mut(), vr.slice_mut()) };
    // Elementwise, so any split gives the same bits. A 256-wide critic's 67k parameters
    // already take longer than a join costs.
    let chunk = if n >= 2 * PAR_MIN { PAR_MIN } else { n.div_ceil(32) * 16 };
    if n >= ADAM_SPLIT {
        awake::keep_awake();
        p.par_chunks_mut(chunk)
            .zip(g.par_chunks(chunk))
            .zip(m.par_chunks_mut(chunk))
            .zip(v.par_chunks_mut(chunk))
            .for_each(|(((p, g), m), v)| c.apply(p, g, m, v));
    } else {
        c.apply(p, g, m, v);
    }
    Ok(())
}

pub(super) fn polyak(tau: f32, source: View<CpuBuffer>, target: View<CpuBuffer>) -> Result<()> {
    check::polyak(source, target)?;
    let sr = Raw::new(source);
    let tr = Raw::new(target);
    let (s, t) = unsafe { (sr.slice(), tr.slice_mut()) };
    for (t, &s) in t.iter_mut().zip(s) {
        *t = tau * s + (1.0 - tau) * *t;
    }
    Ok(())
}

/// The global-norm clip factor `min(1, max_norm / (‖g‖ + 1e-6))`, as in PyTorch.
/// The check has made `sumsq` present wherever `max_grad_norm` is set.
fn adam_clip_scale(s: AdamStep, sumsq: Option<Raw>) -> f32 {
    match (s.max_grad_norm, sumsq) {
        (Some(max), Some(r)) => {
            let ss = unsafe { r.slice() }[0];
            clip_scale(max, ss)
        }
        _ => 1.0,
    }
}

pub(crate) fn clip_scale(max_norm: f32, sumsq: f32) -> f32 {
    (max_norm / (sumsq.sqrt() + 1e-6)).min(1.0)
}

struct AdamConsts {
    s: AdamStep,
    clip: f32,
    bc1: f32,
    bc2_sqrt: f32,
}

impl AdamConsts {
    fn new(s: AdamStep, clip: f32) -> Self {
        let t = s.t.max(1) as i32;
        AdamConsts { s, clip, bc1: 1.0 - s.beta1.powi(t), bc2_sqrt: (1.0 - s.beta2.powi(t)).sqrt() }
    }
    /// θ ← θ − lr · m̂ / (√v̂ + ε), written as PyTorch does:
    /// θ ← θ − (lr / bc1) · m / (√v / √bc2 + ε).
    fn apply(&self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        // Constants hoisted and slices zipped, so the loop has no bounds checks and vectorises.
        let (b1, b2, wd, eps) = (self.s.beta1, self.s.beta2, self.s.weight_decay, self.s.eps);
        let (step, clip, inv_bc2) = (self.s.lr / self.bc1, self.clip, 1.0 / self.bc2_sqrt);
        adam_loop([b1, b2, wd, eps, step, clip, inv_bc2], p, g, m, v);
    }
}

/// Adam's elementwise loop, for [`AdamConsts::apply`], multiversioned like [`activate_bias`].
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn adam_loop(c: [f32; 7], p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let [b1, b2, wd, eps, step, clip, inv_bc2] = c;
    {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            let gi = g * clip + wd * *p;
            // Moments of parameters whose gradient has gone to zero (dead ReLUs) decay into
            // subnormal floats within a few hundred steps, and x86 takes a microcode assist on
            // every subnormal operation: flush them to zero, as GPUs do for f32.
            let mf = b1 * *m + (1.0 - b1) * gi;
            let vf = b2 * *v + (1.0 - b2) * gi * gi;
            *m = if mf.abs() < f32::MIN_POSITIVE { 0.0 } else { mf };
            *v = if vf < f32::MIN_POSITIVE { 0.0 } else { vf };
            *p -= step * *m / (v.sqrt() * inv_bc2 + eps);
        }
    }
}
