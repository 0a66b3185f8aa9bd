//! The optimiser family: Adam and Polyak averaging (`cpu/optim.rs`, `gpu/optim.rs`,
//! `shaders/optim.wgsl`).

use super::View;

/// The buffers of one [`Backend::adam`](super::Backend::adam) step: the flat parameters, their
/// gradients and the two moments, all of one length; `grad_sumsq`, the one-element sum of
/// squared gradients, required when the step clips the gradient norm; and `lr`, a one-element
/// device learning rate that replaces [`AdamStep::lr`] (PPO's KL schedule moves it without a
/// read-back); a device lr of 0 skips the step, θ and both moments left as they are (PPO's
/// early stop).
pub struct AdamBuffers<'a, B> {
    pub params: View<'a, B>,
    pub grads: View<'a, B>,
    pub m: View<'a, B>,
    pub v: View<'a, B>,
    pub grad_sumsq: Option<View<'a, B>>,
    pub lr: Option<View<'a, B>>,
}

/// One Adam step's hyper-parameters (Kingma & Ba 2015, Algorithm 1, with PyTorch's placement of
/// ε outside the square root and optional L2 weight decay added to the gradient).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// The step number t ≥ 1 used for bias correction.
    pub t: u32,
    /// Clip the whole gradient to this global L2 norm first (`torch.nn.utils.clip_grad_norm_`).
    /// Needs the sum of squared gradients in a one-element view, from [`Backend::sum_squares`](super::Backend::sum_squares).
    pub max_grad_norm: Option<f32>,
    /// Multiplies the learning rate, the configured or the device one: 1 for a plain step. A
    /// block of parameters learnt in other units takes its Adam step there and is moved by
    /// `lr_scale` times it (PPO's mean in the env's action units, `ppo.mean_units = "env"`).
    pub lr_scale: f32,
}
