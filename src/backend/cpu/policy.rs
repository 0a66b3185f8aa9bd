//! The tanh-Gaussian policy's sampling and backward pass on the CPU.

use super::{CpuBuffer, Raw};
use crate::backend::policy::{tanh_gaussian_grad, tanh_gaussian_noise};
use crate::backend::{check, tanh_gaussian_math as tg, Squash, TanhGaussian, View};
use crate::error::Result;

pub(super) fn tanh_gaussian_sample(
    d: TanhGaussian,
    mean_log_std: View<CpuBuffer>,
    action: View<CpuBuffer>,
    log_prob: View<CpuBuffer>,
    noise: View<CpuBuffer>,
) -> Result<()> {
    check::tanh_gaussian_sample(&d, mean_log_std, action, log_prob, noise)?;
    let a = d.dim;
    let mr = Raw::new(mean_log_std);
    let ar = Raw::new(action);
    let lr = Raw::new(log_prob);
    let nr = Raw::new(noise);
    let (ms, acts, lps, xis) =
        unsafe { (mr.slice(), ar.slice_mut(), lr.slice_mut(), nr.slice_mut()) };
    for r in 0..d.batch {
        let mut lp = 0.0f32;
        for i in 0..a {
            let mu = ms[r * 2 * a + i];
            let log_std = ms[r * 2 * a + a + i].clamp(d.log_std_min, d.log_std_max);
            let xi = tanh_gaussian_noise(&d, r, i);
            let u = mu + log_std.exp() * xi;
            acts[r * a + i] = d.squash.apply(u);
            xis[r * a + i] = xi;
            let jacobian = match d.squash {
                Squash::Tanh => tg::log1m_tanh_sq(u),
                Squash::Clip => 0.0,
            };
            lp += -0.5 * xi * xi - log_std - tg::HALF_LOG_2PI - jacobian;
        }
        lps[r] = lp;
    }
    Ok(())
}

pub(super) fn tanh_gaussian_backward(
    d: TanhGaussian,
    mean_log_std: View<CpuBuffer>,
    noise: View<CpuBuffer>,
    action: View<CpuBuffer>,
    d_action: View<CpuBuffer>,
    d_log_prob: View<CpuBuffer>,
    d_mean_log_std: View<CpuBuffer>,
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
    let a = d.dim;
    let mr = Raw::new(mean_log_std);
    let nr = Raw::new(noise);
    let ar = Raw::new(action);
    let gar = Raw::new(d_action);
    let glr = Raw::new(d_log_prob);
    let gmr = Raw::new(d_mean_log_std);
    let (ms, xis, acts, gas, gls, out) =
        unsafe { (mr.slice(), nr.slice(), ar.slice(), gar.slice(), glr.slice(), gmr.slice_mut()) };
    for r in 0..d.batch {
        for i in 0..a {
            let (mu_g, ls_g) = tanh_gaussian_grad(
                &d,
                ms[r * 2 * a + a + i],
                xis[r * a + i],
                acts[r * a + i],
                gas[r * a + i],
                gls[r],
            );
            out[r * 2 * a + i] = mu_g;
            out[r * 2 * a + a + i] = ls_g;
        }
    }
    Ok(())
}
