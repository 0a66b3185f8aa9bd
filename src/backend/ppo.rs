//! The PPO family: GAE, the clipped losses, minibatch gathers, normalisation and the KL
//! learning-rate rule (`cpu/ppo.rs`, `gpu/ppo.rs`, `shaders/ppo.wgsl`), with the reference
//! maths both follow.

/// PPO's clipped surrogate on one minibatch (Schulman et al. 2017, eq. 7) for the tanh-squashed
/// Gaussian policy of `algo::ppo`. The old policy's heads `[μ₀, log σ₀]` and its noise ξ give
/// the stored pre-squash action u = μ₀ + σ₀ξ and log π_old(u) = Σ −½ξ² − log σ₀ − ½log 2π (the
/// tanh Jacobian cancels in the ratio). Per row: ρ = π(u)/π_old(u), the loss
/// −min(ρÂ, clip(ρ, 1−ε, 1+ε)Â), and its gradient with respect to `[μ, log σ]`, scaled by 1/rows,
/// with the entropy bonus −c_ent·Σ log σ / rows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpoPolicyLoss {
    pub rows: usize,
    pub dim: usize,
    /// ε.
    pub clip: f32,
    pub ent_coef: f32,
}

/// PPO's value loss `½(V − R)²` per row (optionally the PPO2 clipped form around the old value),
/// with its gradient `coef · ∂/∂V / rows`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpoValueLoss {
    pub rows: usize,
    /// Clip V to ±this around the rollout's value before taking the larger loss.
    pub clip: Option<f32>,
    pub coef: f32,
}

/// GAE(λ) over a time-major rollout of `envs` envs (Schulman et al. 2016, eq. 16).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gae {
    pub envs: usize,
    pub gamma: f32,
    pub lambda: f32,
}

/// RSL-RL's adaptive learning rate (Rudin et al. 2022): ÷1.5 when the minibatch's KL exceeds
/// 2·target, ×1.5 below target/2, kept within these bounds (RSL-RL's; the ceiling can be set
/// lower per rule).
pub const KL_LR_MIN: f32 = 1e-5;
pub const KL_LR_MAX: f32 = 1e-2;

/// What [`crate::backend::Backend::kl_adapt`] does to the device learning rate from a KL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KlRule {
    /// RSL-RL's rule toward `target` (see [`KL_LR_MIN`]), the lr kept at or below `max_lr`.
    Adapt { target: f32, max_lr: f32 },
    /// Stable-Baselines3's `target_kl`: above 1.5 × this KL the lr becomes 0, which makes
    /// every later Adam step that reads it a no-op (moments included), until the host writes
    /// the lr again.
    Stop(f32),
}

/// Generalised state-dependent exploration (gSDE; Raffin et al. 2022, "Smooth Exploration for
/// Robotic Reinforcement Learning", arXiv:2005.05719) as Stable-Baselines3's
/// `StateDependentNoiseDistribution` defines it (`full_std`, no `expln`): for latent features
/// f(s) `[latent]` (the policy's last hidden layer, detached) and a learned log σ matrix L
/// `[latent, A]`, the exploration noise is ε(s) = f(s)·θ with θ = e^L ⊙ Z, Z ~ N(0, 1)
/// `[latent, A]` held fixed between resamples, so the action's Gaussian has variance
/// σ_d(s)² = Σ_i f_i² e^{2 L_id} + [`SDE_EPS`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sde {
    pub rows: usize,
    /// Width of f(s).
    pub latent: usize,
    /// Action dimensions A.
    pub dim: usize,
}

/// SB3's `epsilon` in σ(s) = √(f²·e^{2L} + ε).
pub const SDE_EPS: f32 = 1e-6;

/// PPO's per-row maths, shared by the CPU backend and the tests; `shaders/ppo.wgsl` computes the
/// same expressions in the same order.
pub mod ppo_math {
    use super::PpoPolicyLoss;
    use crate::backend::tanh_gaussian_math::{log1m_tanh_sq, HALF_LOG_2PI};

    /// One row of [`PpoPolicyLoss`]: writes `grad [2A]` and returns (loss, KL, clipped).
    pub fn policy_row(
        p: &PpoPolicyLoss,
        heads: &[f32],
        old: &[f32],
        xi: &[f32],
        adv: f32,
        grad: &mut [f32],
    ) -> (f32, f32, f32) {
        let a = p.dim;
        let (mut logp, mut logp_old, mut kl) = (0.0f32, 0.0f32, 0.0f32);
        for d in 0..a {
            let mu = heads[d];
            let ls = heads[a + d].clamp(-20.0, 2.0);
            let (mu0, ls0) = (old[d], old[a + d].clamp(-20.0, 2.0));
            let u = mu0 + ls0.exp() * xi[d];
            let z = (u - mu) / ls.exp();
            logp += -0.5 * z * z - ls - HALF_LOG_2PI;
            logp_old += -0.5 * xi[d] * xi[d] - ls0 - HALF_LOG_2PI;
            // KL(π_old ‖ π) of the Gaussians, as RSL-RL's schedule measures it.
            let dm = mu0 - mu;
            kl += ls - ls0 + ((2.0 * ls0).exp() + dm * dm) / (2.0 * (2.0 * ls).exp()) - 0.5;
        }
        let ratio = (logp - logp_old).exp();
        let unclipped = ratio * adv;
        let clipped = ratio.clamp(1.0 - p.clip, 1.0 + p.clip) * adv;
        // The gradient flows only where the unclipped term is the minimum.
        let rows = p.rows as f32;
        let g_logp = if unclipped <= clipped { -adv * ratio / rows } else { 0.0 };
        for d in 0..a {
            let mu = heads[d];
            let raw_ls = heads[a + d];
            let ls = raw_ls.clamp(-20.0, 2.0);
            let (mu0, ls0) = (old[d], old[a + d].clamp(-20.0, 2.0));
            let sigma = ls.exp();
            let z = (mu0 + ls0.exp() * xi[d] - mu) / sigma;
            // ∂log N(u; μ, σ)/∂μ = z/σ, ∂/∂log σ = z² − 1; the entropy is Σ log σ + const.
            grad[d] = g_logp * z / sigma;
            grad[a + d] = if (-20.0..=2.0).contains(&raw_ls) {
                g_logp * (z * z - 1.0) - p.ent_coef / rows
            } else {
                0.0
            };
        }
        (-unclipped.min(clipped), kl, (unclipped > clipped) as u32 as f32)
    }

    /// One row of [`super::PpoValueLoss`]: (loss, ∂loss/∂V before scaling).
    pub fn value_row(clip: Option<f32>, v: f32, ret: f32, v_old: f32) -> (f32, f32) {
        let d = v - ret;
        let (mut loss, mut g) = (0.5 * d * d, d);
        if let Some(c) = clip {
            let dv = v - v_old;
            let dc = v_old + dv.clamp(-c, c) - ret;
            if 0.5 * dc * dc > loss {
                loss = 0.5 * dc * dc;
                g = if dv.abs() < c { dc } else { 0.0 };
            }
        }
        (loss, g)
    }

    /// gSDE's log σ_d(s) = ½ ln(Σ_i f_i² e^{2 L_id} + ε) for one row's features `f [latent]`,
    /// from `var_scale [latent, A]` = e^{2L} of `log_std` (see [`super::Sde`]; [`sde_exp`]
    /// computes it once for all rows).
    pub fn sde_log_std(f: &[f32], var_scale: &[f32], a: usize, d: usize) -> f32 {
        let mut var = 0.0f32;
        for (i, &fi) in f.iter().enumerate() {
            var += fi * fi * var_scale[i * a + d];
        }
        sde_log_sigma(var)
    }

    /// log σ = ½ ln(σ² + ε) from the summed variance σ² of [`sde_log_std`].
    pub fn sde_log_sigma(var: f32) -> f32 {
        0.5 * (var + super::SDE_EPS).ln()
    }

    /// gSDE's noise ε_d = Σ_i f_i e^{L_id} Z_id for one row's features and its `z [latent, A]`,
    /// from `scale [latent, A]` = e^L.
    pub fn sde_noise(f: &[f32], scale: &[f32], z: &[f32], a: usize, d: usize) -> f32 {
        let mut eps = 0.0f32;
        for (i, &fi) in f.iter().enumerate() {
            eps += fi * scale[i * a + d] * z[i * a + d];
        }
        eps
    }

    /// e^{k·L} elementwise: the scales gSDE's rows share (k = 1 for the noise, 2 for σ²).
    pub fn sde_exp(log_std: &[f32], k: f32) -> Vec<f32> {
        log_std.iter().map(|&l| (k * l).exp()).collect()
    }

    /// One row of [`crate::backend::Backend::sde_tanh_log_prob`]: log π of the squashed
    /// action u = μ + σξ, from the row's `heads [2A]` and `xi [A]`.
    pub fn sde_tanh_log_prob(heads: &[f32], xi: &[f32]) -> f32 {
        let a = xi.len();
        let mut logp = 0.0f32;
        for d in 0..a {
            let ls = heads[a + d].clamp(-20.0, 2.0);
            let u = heads[d] + ls.exp() * xi[d];
            logp += -0.5 * xi[d] * xi[d] - ls - HALF_LOG_2PI - log1m_tanh_sq(u);
        }
        logp
    }

    /// One coordinate of [`crate::backend::Backend::sde_tanh_backward`], from μ, the raw log σ,
    /// ξ, dL/da and dL/d(log π): (dL/dμ, ∂L/∂log σ, dL/dε). With u = μ + ε and z = ε/σ,
    /// ∂log π/∂u = −z/σ + 2 tanh u, ∂log π/∂μ = z/σ and ∂log π/∂log σ = z² − 1.
    pub fn sde_tanh_grad(mu: f32, raw_ls: f32, xi: f32, ga: f32, gl: f32) -> (f32, f32, f32) {
        let ls = raw_ls.clamp(-20.0, 2.0);
        let sigma = ls.exp();
        let act = (mu + sigma * xi).tanh();
        let g_mu = ga * (1.0 - act * act) + 2.0 * act * gl;
        let g_ls = if (-20.0..=2.0).contains(&raw_ls) { gl * (xi * xi - 1.0) } else { 0.0 };
        (g_mu, g_ls, g_mu - gl * xi / sigma)
    }

    /// The learning rate after [`super::KlRule`] reads `kl`.
    pub fn kl_lr(rule: super::KlRule, kl: f32, lr: f32) -> f32 {
        let (target, max_lr) = match rule {
            super::KlRule::Stop(target) => return if kl > 1.5 * target { 0.0 } else { lr },
            super::KlRule::Adapt { target, max_lr } => (target, max_lr),
        };
        if kl > 2.0 * target {
            (lr / 1.5).max(super::KL_LR_MIN)
        } else if kl < target / 2.0 && kl > 0.0 {
            (lr * 1.5).min(max_lr)
        } else {
            lr
        }
    }
}
