//! The PPO ops on the GPU (`shaders/ppo.wgsl`).

use super::kernels::{Kernel, RlParams};
use super::{off, u32_of, GpuBackend, GpuBuffer, MAX_GROUPS};
use crate::backend::{
    check, Gae, KlRule, PpoPolicyLoss, PpoValueLoss, Sde, Squash, View, KL_LR_MAX, KL_LR_MIN,
    SDE_EPS,
};
use crate::error::{Error, Result};

pub(super) fn gather_index(
    gpu: &GpuBackend,
    cols: usize,
    idx: View<GpuBuffer>,
    src: View<GpuBuffer>,
    dst: View<GpuBuffer>,
) -> Result<()> {
    check::gather_index(cols, idx, src, dst)?;
    const OP: &str = "gather_index";
    let rows = idx.len;
    // The kernel counts the source's rows (it reads row 0 for a row number past them), so the
    // source must be whole rows.
    if cols == 0 || !src.len.is_multiple_of(cols) {
        return Err(Error::shape(OP, format!("a source of {} is not rows of {cols}", src.len)));
    }
    let p = RlParams {
        n: u32_of(OP, rows * cols)?,
        cols: u32_of(OP, cols)?,
        filled: u32_of(OP, src.len / cols)?,
        o: [off(OP, idx)?, off(OP, src)?, off(OP, dst)?, 0, 0, 0, 0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::GatherIndex, rows * cols, &p, &[idx.buf, src.buf, dst.buf])
}

pub(super) fn standardize(gpu: &GpuBackend, x: View<GpuBuffer>) -> Result<()> {
    check::standardize(x)?;
    const OP: &str = "standardize";
    if x.len == 0 {
        return Ok(());
    }
    let p = RlParams {
        n: u32_of(OP, x.len)?,
        o: [off(OP, x)?, 0, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    gpu.record(Kernel::Standardize, &p, &[x.buf], (1, 1))
}

#[allow(clippy::too_many_arguments)]
pub(super) fn gae(
    gpu: &GpuBackend,
    g: Gae,
    reward: View<GpuBuffer>,
    value: View<GpuBuffer>,
    done: View<GpuBuffer>,
    last_value: View<GpuBuffer>,
    adv: View<GpuBuffer>,
    ret: View<GpuBuffer>,
) -> Result<()> {
    check::gae(&g, reward, value, done, last_value, adv, ret)?;
    const OP: &str = "gae";
    let (n, total) = (g.envs, reward.len);
    let p = RlParams {
        n: u32_of(OP, n)?,
        filled: u32_of(OP, total / n)?,
        o: [
            off(OP, reward)?,
            off(OP, value)?,
            off(OP, done)?,
            off(OP, last_value)?,
            off(OP, adv)?,
            off(OP, ret)?,
            0,
        ],
        f: [g.gamma, g.lambda, 0.0, 0.0],
        ..Default::default()
    };
    let bufs = [reward.buf, value.buf, done.buf, last_value.buf, adv.buf, ret.buf];
    gpu.linear1d(Kernel::Gae, n, &p, &bufs)
}

#[allow(clippy::too_many_arguments)]
pub(super) fn ppo_policy_loss(
    gpu: &GpuBackend,
    p: PpoPolicyLoss,
    heads: View<GpuBuffer>,
    old_heads: View<GpuBuffer>,
    noise: View<GpuBuffer>,
    adv: View<GpuBuffer>,
    grad: View<GpuBuffer>,
    stats: View<GpuBuffer>,
) -> Result<()> {
    check::ppo_policy_loss(&p, heads, old_heads, noise, adv, grad, stats)?;
    const OP: &str = "ppo_policy_loss";
    let (rows, a) = (p.rows, p.dim);
    let q = RlParams {
        n: u32_of(OP, rows)?,
        cols: u32_of(OP, a)?,
        o: [
            off(OP, heads)?,
            off(OP, old_heads)?,
            off(OP, noise)?,
            off(OP, adv)?,
            off(OP, grad)?,
            off(OP, stats)?,
            0,
        ],
        f: [p.clip, p.ent_coef, 0.0, 0.0],
        ..Default::default()
    };
    let bufs = [heads.buf, old_heads.buf, noise.buf, adv.buf, grad.buf, stats.buf];
    gpu.linear1d(Kernel::PolicyLoss, rows, &q, &bufs)
}

pub(super) fn ppo_value_loss(
    gpu: &GpuBackend,
    p: PpoValueLoss,
    value: View<GpuBuffer>,
    ret: View<GpuBuffer>,
    old_value: View<GpuBuffer>,
    grad: View<GpuBuffer>,
    loss: View<GpuBuffer>,
) -> Result<()> {
    check::ppo_value_loss(&p, value, ret, old_value, grad, loss)?;
    const OP: &str = "ppo_value_loss";
    let n = p.rows;
    let q = RlParams {
        n: u32_of(OP, n)?,
        flags: p.clip.is_some() as u32,
        o: [
            off(OP, value)?,
            off(OP, ret)?,
            off(OP, old_value)?,
            off(OP, grad)?,
            off(OP, loss)?,
            0,
            0,
        ],
        f: [p.clip.unwrap_or(0.0), p.coef, 0.0, 0.0],
        ..Default::default()
    };
    let bufs = [value.buf, ret.buf, old_value.buf, grad.buf, loss.buf];
    gpu.linear1d(Kernel::ValueLoss, n, &q, &bufs)
}

#[allow(clippy::too_many_arguments)]
pub(super) fn bootstrap_reward(
    gpu: &GpuBackend,
    gamma: f32,
    reward: View<GpuBuffer>,
    terminated: View<GpuBuffer>,
    truncated: View<GpuBuffer>,
    final_value: View<GpuBuffer>,
    out_reward: View<GpuBuffer>,
    out_done: View<GpuBuffer>,
) -> Result<()> {
    check::bootstrap_reward(reward, terminated, truncated, final_value, out_reward, out_done)?;
    const OP: &str = "bootstrap_reward";
    let n = reward.len;
    let q = RlParams {
        n: u32_of(OP, n)?,
        o: [
            off(OP, reward)?,
            off(OP, terminated)?,
            off(OP, truncated)?,
            off(OP, final_value)?,
            off(OP, out_reward)?,
            off(OP, out_done)?,
            0,
        ],
        f: [gamma, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    let bufs =
        [reward.buf, terminated.buf, truncated.buf, final_value.buf, out_reward.buf, out_done.buf];
    gpu.linear1d(Kernel::Bootstrap, n, &q, &bufs)
}

pub(super) fn moments_update(
    gpu: &GpuBackend,
    rows: usize,
    cols: usize,
    x: View<GpuBuffer>,
    state: View<GpuBuffer>,
) -> Result<()> {
    check::moments_update(rows, cols, x, state)?;
    const OP: &str = "moments_update";
    let q = RlParams {
        n: u32_of(OP, rows)?,
        cols: u32_of(OP, cols)?,
        o: [off(OP, x)?, off(OP, state)?, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    if rows == 0 || cols == 0 {
        return Ok(());
    }
    let groups = u32_of(OP, cols)?;
    if groups > MAX_GROUPS {
        return Err(Error::shape(OP, format!("{cols} columns exceed the dispatch grid")));
    }
    gpu.record(Kernel::MomentsUpdate, &q, &[x.buf, state.buf], (groups, 1))?;
    gpu.record(Kernel::MomentsCount, &q, &[x.buf, state.buf], (1, 1))
}

pub(super) fn normalize_rows(
    gpu: &GpuBackend,
    cols: usize,
    clip: f32,
    state: View<GpuBuffer>,
    x: View<GpuBuffer>,
    y: View<GpuBuffer>,
) -> Result<()> {
    check::normalize_rows(cols, state, x, y)?;
    const OP: &str = "normalize_rows";
    let q = RlParams {
        n: u32_of(OP, x.len)?,
        cols: u32_of(OP, cols)?,
        o: [off(OP, state)?, off(OP, x)?, off(OP, y)?, 0, 0, 0, 0],
        f: [clip, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::NormalizeRows, x.len, &q, &[state.buf, x.buf, y.buf])
}

pub(super) fn kl_adapt(
    gpu: &GpuBackend,
    rule: KlRule,
    kl: View<GpuBuffer>,
    lr: View<GpuBuffer>,
) -> Result<()> {
    check::kl_adapt(kl, lr)?;
    const OP: &str = "kl_adapt";
    // f3 selects the rule: 0 adapts, 1 stops.
    let (target, max_lr, stop) = match rule {
        KlRule::Adapt { target, max_lr } => (target, max_lr, 0.0),
        KlRule::Stop(t) => (t, KL_LR_MAX, 1.0),
    };
    let q = RlParams {
        o: [off(OP, kl)?, off(OP, lr)?, 0, 0, 0, 0, 0],
        f: [target, KL_LR_MIN, max_lr, stop],
        ..Default::default()
    };
    gpu.record(Kernel::KlAdapt, &q, &[kl.buf, lr.buf], (1, 1))
}

/// gSDE's shapes as the kernels read them: n rows, cols = A, filled = latent.
fn sde_params(op: &'static str, p: &Sde, o: [u32; 7]) -> Result<RlParams> {
    Ok(RlParams {
        n: u32_of(op, p.rows)?,
        cols: u32_of(op, p.dim)?,
        filled: u32_of(op, p.latent)?,
        o,
        f: [SDE_EPS, 0.0, 0.0, 0.0],
        ..Default::default()
    })
}

pub(super) fn sde_log_std(
    gpu: &GpuBackend,
    p: Sde,
    features: View<GpuBuffer>,
    log_std: View<GpuBuffer>,
    heads: View<GpuBuffer>,
) -> Result<()> {
    check::sde_log_std(&p, features, log_std, heads)?;
    const OP: &str = "sde_log_std";
    let o = [off(OP, features)?, off(OP, log_std)?, off(OP, heads)?, 0, 0, 0, 0];
    let q = sde_params(OP, &p, o)?;
    gpu.linear1d(Kernel::SdeLogStd, p.rows * p.dim, &q, &[features.buf, log_std.buf, heads.buf])
}

#[allow(clippy::too_many_arguments)]
pub(super) fn sde_sample(
    gpu: &GpuBackend,
    p: Sde,
    squash: Squash,
    features: View<GpuBuffer>,
    log_std: View<GpuBuffer>,
    z: View<GpuBuffer>,
    heads: View<GpuBuffer>,
    action: View<GpuBuffer>,
    noise: View<GpuBuffer>,
) -> Result<()> {
    check::sde_sample(&p, features, log_std, z, heads, action, noise)?;
    const OP: &str = "sde_sample";
    let o = [
        off(OP, features)?,
        off(OP, log_std)?,
        off(OP, z)?,
        off(OP, heads)?,
        off(OP, action)?,
        off(OP, noise)?,
        0,
    ];
    let mut q = sde_params(OP, &p, o)?;
    // f1 selects the squash: 0 tanh, 1 clip.
    q.f[1] = (squash == Squash::Clip) as u32 as f32;
    let bufs = [features.buf, log_std.buf, z.buf, heads.buf, action.buf, noise.buf];
    gpu.linear1d(Kernel::SdeSample, p.rows * p.dim, &q, &bufs)
}

pub(super) fn sde_log_std_backward(
    gpu: &GpuBackend,
    p: Sde,
    features: View<GpuBuffer>,
    log_std: View<GpuBuffer>,
    heads: View<GpuBuffer>,
    grad_heads: View<GpuBuffer>,
    grad_log_std: View<GpuBuffer>,
) -> Result<()> {
    check::sde_log_std_backward(&p, features, log_std, heads, grad_heads, grad_log_std)?;
    const OP: &str = "sde_log_std_backward";
    let o = [
        off(OP, features)?,
        off(OP, log_std)?,
        off(OP, heads)?,
        off(OP, grad_heads)?,
        off(OP, grad_log_std)?,
        0,
        0,
    ];
    let q = sde_params(OP, &p, o)?;
    let bufs = [features.buf, log_std.buf, heads.buf, grad_heads.buf, grad_log_std.buf];
    // One thread per element of L sums over the rows; only then may the rows' log σ gradients
    // be zeroed, in a second dispatch.
    gpu.linear1d(Kernel::SdeLogStdGrad, p.latent * p.dim, &q, &bufs)?;
    gpu.linear1d(Kernel::SdeZeroLogStd, p.rows * p.dim, &q, &bufs)
}

pub(super) fn sde_tanh_log_prob(
    gpu: &GpuBackend,
    p: Sde,
    heads: View<GpuBuffer>,
    noise: View<GpuBuffer>,
    log_prob: View<GpuBuffer>,
) -> Result<()> {
    check::sde_tanh_log_prob(&p, heads, noise, log_prob)?;
    const OP: &str = "sde_tanh_log_prob";
    let o = [off(OP, heads)?, off(OP, noise)?, off(OP, log_prob)?, 0, 0, 0, 0];
    let q = sde_params(OP, &p, o)?;
    gpu.linear1d(Kernel::SdeTanhLogProb, p.rows, &q, &[heads.buf, noise.buf, log_prob.buf])
}

#[allow(clippy::too_many_arguments)]
pub(super) fn sde_tanh_backward(
    gpu: &GpuBackend,
    p: Sde,
    heads: View<GpuBuffer>,
    noise: View<GpuBuffer>,
    d_action: View<GpuBuffer>,
    d_log_prob: View<GpuBuffer>,
    d_heads: View<GpuBuffer>,
    d_noise: View<GpuBuffer>,
) -> Result<()> {
    check::sde_tanh_backward(&p, heads, noise, d_action, d_log_prob, d_heads, d_noise)?;
    const OP: &str = "sde_tanh_backward";
    let o = [
        off(OP, heads)?,
        off(OP, noise)?,
        off(OP, d_action)?,
        off(OP, d_log_prob)?,
        off(OP, d_heads)?,
        off(OP, d_noise)?,
        0,
    ];
    let q = sde_params(OP, &p, o)?;
    let bufs = [heads.buf, noise.buf, d_action.buf, d_log_prob.buf, d_heads.buf, d_noise.buf];
    gpu.linear1d(Kernel::SdeTanhBackward, p.rows * p.dim, &q, &bufs)
}

pub(super) fn sde_noise_backward(
    gpu: &GpuBackend,
    p: Sde,
    features: View<GpuBuffer>,
    log_std: View<GpuBuffer>,
    z: View<GpuBuffer>,
    d_noise: View<GpuBuffer>,
    grad_log_std: View<GpuBuffer>,
) -> Result<()> {
    check::sde_noise_backward(&p, features, log_std, z, d_noise, grad_log_std)?;
    const OP: &str = "sde_noise_backward";
    let o = [
        off(OP, features)?,
        off(OP, log_std)?,
        off(OP, z)?,
        off(OP, d_noise)?,
        off(OP, grad_log_std)?,
        0,
        0,
    ];
    let q = sde_params(OP, &p, o)?;
    let bufs = [features.buf, log_std.buf, z.buf, d_noise.buf, grad_log_std.buf];
    // One thread per element of L sums over the rows.
    gpu.linear1d(Kernel::SdeNoiseGrad, p.latent * p.dim, &q, &bufs)
}
