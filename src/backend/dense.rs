//! The dense family: linear layers forward and backward, layer normalisation, column sums and
//! sums of squares. The CPU implementation is `cpu/dense.rs`, the WGSL one `gpu/dense.rs`
//! running `shaders/linear.wgsl`, `shaders/layer_norm.wgsl` and `shaders/reduce.wgsl`.

use super::View;
use crate::error::{Error, Result};

/// The tensors of [`Backend::linear_backward`](super::Backend::linear_backward): the forward
/// pass's input `x`, weights `w` and output `y`; `dy`, dL/dy, which the op overwrites with
/// dL/dz = dy ⊙ act'(z); and where to write dL/dx and (dL/dW, dL/db), each when wanted.
pub struct LinearBackward<'a, B> {
    pub x: View<'a, B>,
    pub w: View<'a, B>,
    pub y: View<'a, B>,
    pub dy: View<'a, B>,
    pub dx: Option<View<'a, B>>,
    pub grads: Option<(View<'a, B>, View<'a, B>)>,
    /// Add dL/dW and dL/db to what `grads` holds instead of writing them.
    pub accumulate: bool,
}

/// The activation that follows a linear layer. Each derivative is written in terms of the
/// layer's *output*, so the backward pass needs only the cached outputs, not the pre-activations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    Identity,
    Relu,
    Tanh,
    /// ELU with α = 1 (PyTorch's default).
    Elu,
}

impl Activation {
    /// The code the shaders use for this activation (`shaders/activation.wgsl`).
    pub fn code(self) -> u32 {
        match self {
            Activation::Identity => 0,
            Activation::Relu => 1,
            Activation::Tanh => 2,
            Activation::Elu => 3,
        }
    }
    pub fn apply(self, z: f32) -> f32 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Tanh => z.tanh(),
            Activation::Elu => {
                if z > 0.0 {
                    z
                } else {
                    z.exp_m1()
                }
            }
        }
    }
    /// dy/dz expressed through y = act(z).
    pub fn grad_from_output(self, y: f32) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => (y > 0.0) as u32 as f32,
            Activation::Tanh => 1.0 - y * y,
            Activation::Elu => {
                if y > 0.0 {
                    1.0
                } else {
                    y + 1.0
                }
            }
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Activation::Identity => "identity",
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Elu => "elu",
        }
    }
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "identity" | "linear" => Activation::Identity,
            "relu" => Activation::Relu,
            "tanh" => Activation::Tanh,
            "elu" => Activation::Elu,
            _ => {
                return Err(Error::Config(format!(
                    "unknown activation '{s}' (known: identity, relu, tanh, elu)"
                )))
            }
        })
    }
}

/// The shape of one linear layer applied to a batch: `y = act(x Wᵀ + b)` with `x: [batch, inp]`,
/// `W: [out, inp]` (PyTorch's layout), `b: [out]`, `y: [batch, out]`, all row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Linear {
    pub batch: usize,
    pub inp: usize,
    pub out: usize,
    pub act: Activation,
}

impl Linear {
    /// Multiply-adds of the forward pass, times two: the FLOP count benchmarks report.
    pub fn forward_flops(&self) -> f64 {
        2.0 * self.batch as f64 * self.inp as f64 * self.out as f64
    }
}

/// The shape of one layer normalisation (Ba et al. 2016) over the rows of `z: [rows, width]`,
/// followed by an activation, as PyTorch's `nn.LayerNorm(width)` then `act`:
/// `y = act(γ ⊙ (z − μ) / √(σ² + eps) + β)` with each row's mean μ and biased variance σ².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerNorm {
    pub rows: usize,
    pub width: usize,
    pub act: Activation,
    /// Added to the variance under the square root.
    pub eps: f32,
}

impl LayerNorm {
    /// PyTorch's default `eps`.
    pub const DEFAULT_EPS: f32 = 1e-5;

    /// A layer norm of `rows × width` with PyTorch's default `eps`.
    pub fn new(rows: usize, width: usize, act: Activation) -> Self {
        LayerNorm { rows, width, act, eps: Self::DEFAULT_EPS }
    }
}

/// The tensors of [`Backend::layer_norm_backward`](super::Backend::layer_norm_backward): the
/// forward pass's input `z`, its `gamma_beta` (γ then β, `[2·width]`), its activated output `y`
/// and its `stats` (`[rows, 2]`: each row's μ and 1/√(σ² + eps)); `dy`, dL/dy, which the op
/// reads only; `dz`, where dL/dz is written; and where to write (dL/dγ, dL/dβ), when wanted.
pub struct LayerNormBackward<'a, B> {
    pub z: View<'a, B>,
    pub gamma_beta: View<'a, B>,
    pub y: View<'a, B>,
    pub stats: View<'a, B>,
    pub dy: View<'a, B>,
    pub dz: View<'a, B>,
    /// dL/dγ then dL/dβ, `[2·width]`.
    pub grads: Option<View<'a, B>>,
    /// Add dL/dγ and dL/dβ to what `grads` holds instead of writing them.
    pub accumulate: bool,
}
