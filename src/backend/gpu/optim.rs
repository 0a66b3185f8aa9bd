//! Adam and Polyak averaging on the GPU (`shaders/optim.wgsl`).

use super::kernels::{AdamParams, Kernel, PolyakParams};
use super::{off, u32_of, GpuBackend, GpuBuffer};
use crate::backend::{check, AdamBuffers, AdamStep, View};
use crate::error::Result;

#[allow(clippy::too_many_arguments)]
pub(super) fn adam(gpu: &GpuBackend, s: AdamStep, bufs: AdamBuffers<GpuBuffer>) -> Result<()> {
    check::adam(&s, &bufs)?;
    let AdamBuffers { params, grads, m, v, grad_sumsq, lr } = bufs;
    const OP: &str = "adam";
    let n = params.len;
    let p_off = off(OP, params)?;
    let g_off = off(OP, grads)?;
    let m_off = off(OP, m)?;
    let v_off = off(OP, v)?;
    // The check has made `grad_sumsq` present wherever `max_grad_norm` is set.
    let (ss_buf, ss_off) = match (s.max_grad_norm, grad_sumsq) {
        (Some(_), Some(g)) => (g.buf, off(OP, g)?),
        _ => (grads.buf, 0),
    };
    let t = s.t.max(1) as i32;
    let p = AdamParams {
        n: u32_of(OP, n)?,
        p_off,
        g_off,
        m_off,
        v_off,
        ss_off,
        clip: s.max_grad_norm.is_some() as u32,
        _pad: 0,
        lr_bc1: s.lr * s.lr_scale / (1.0 - s.beta1.powi(t)),
        beta1: s.beta1,
        beta2: s.beta2,
        eps: s.eps,
        weight_decay: s.weight_decay,
        bc2_sqrt: (1.0 - s.beta2.powi(t)).sqrt(),
        max_norm: s.max_grad_norm.unwrap_or(0.0),
        bc1: 1.0 - s.beta1.powi(t),
        lr_dev: lr.is_some() as u32,
        lr_off: lr.map_or(Ok(0), |l| off(OP, l))?,
        lr_scale: s.lr_scale,
        _pad3: 0,
    };
    let lr_buf = lr.map_or(grads.buf, |l| l.buf);
    gpu.linear1d(Kernel::Adam, n, &p, &[params.buf, grads.buf, m.buf, v.buf, ss_buf, lr_buf])
}

pub(super) fn polyak(
    gpu: &GpuBackend,
    tau: f32,
    source: View<GpuBuffer>,
    target: View<GpuBuffer>,
) -> Result<()> {
    check::polyak(source, target)?;
    let s_off = off("polyak", source)?;
    let t_off = off("polyak", target)?;
    let p = PolyakParams { n: u32_of("polyak", source.len)?, s_off, t_off, tau };
    gpu.linear1d(Kernel::Polyak, source.len, &p, &[source.buf, target.buf])
}
