//! The tanh-Gaussian policy's sampling and backward pass on the GPU
//! (`shaders/tanh_gaussian.wgsl`).

use super::kernels::{Kernel, TgParams};
use super::{off, u32_of, GpuBackend, GpuBuffer};
use crate::backend::{check, Squash, TanhGaussian, View};
use crate::error::Result;

pub(super) fn tanh_gaussian_sample(
    gpu: &GpuBackend,
    d: TanhGaussian,
    mean_log_std: View<GpuBuffer>,
    action: View<GpuBuffer>,
    log_prob: View<GpuBuffer>,
    noise: View<GpuBuffer>,
) -> Result<()> {
    check::tanh_gaussian_sample(&d, mean_log_std, action, log_prob, noise)?;
    const OP: &str = "tanh_gaussian_sample";
    let in_off = off(OP, mean_log_std)?;
    let a_off = off(OP, action)?;
    let lp_off = off(OP, log_prob)?;
    let xi_off = off(OP, noise)?;
    let p = TgParams {
        batch: u32_of(OP, d.batch)?,
        dim: u32_of(OP, d.dim)?,
        in_off,
        a_off,
        lp_off,
        xi_off,
        ga_off: 0,
        gl_off: 0,
        out_off: 0,
        seed_lo: d.seed as u32,
        seed_hi: (d.seed >> 32) as u32,
        stream: d.stream,
        counter: d.counter,
        ls_min: d.log_std_min,
        ls_max: d.log_std_max,
        squash: (d.squash == Squash::Clip) as u32,
    };
    let bufs = [mean_log_std.buf, action.buf, log_prob.buf, noise.buf];
    gpu.linear1d(Kernel::TanhGaussianSample, d.batch, &p, &bufs)
}

#[allow(clippy::too_many_arguments)]
pub(super) fn tanh_gaussian_backward(
    gpu: &GpuBackend,
    d: TanhGaussian,
    mean_log_std: View<GpuBuffer>,
    noise: View<GpuBuffer>,
    action: View<GpuBuffer>,
    d_action: View<GpuBuffer>,
    d_log_prob: View<GpuBuffer>,
    d_mean_log_std: View<GpuBuffer>,
) -> Result<()> {
    check::tanh_gaussian_backward(
        &d,
        mean_log_std,
        noise,
        action,
        d_action,
        d_log_prob,
        d_mean_log_std,
    )?;
    const OP: &str = "tanh_gaussian_backward";
    let in_off = off(OP, mean_log_std)?;
    let xi_off = off(OP, noise)?;
    let a_off = off(OP, action)?;
    let ga_off = off(OP, d_action)?;
    let gl_off = off(OP, d_log_prob)?;
    let out_off = off(OP, d_mean_log_std)?;
    let p = TgParams {
        batch: u32_of(OP, d.batch)?,
        dim: u32_of(OP, d.dim)?,
        in_off,
        a_off,
        lp_off: 0,
        xi_off,
        ga_off,
        gl_off,
        out_off,
        seed_lo: 0,
        seed_hi: 0,
        stream: 0,
        counter: 0,
        ls_min: d.log_std_min,
        ls_max: d.log_std_max,
        squash: 0,
    };
    let bufs =
        [mean_log_std.buf, noise.buf, action.buf, d_action.buf, d_log_prob.buf, d_mean_log_std.buf];
    gpu.linear1d(Kernel::TanhGaussianBackward, d.batch * d.dim, &p, &bufs)
}
