//! The compute backends: the few coarse operations every algorithm trains through, with a CPU
//! implementation (the oracle) and a WGSL one run through wgpu.
//!
//! Buffers are flat `f32` arrays owned by the backend; operations take [`View`]s (a buffer, an
//! element offset and a length), so one network's parameters live in one buffer and Adam and
//! Polyak cost one dispatch per network. On the GPU, operations are recorded into one command
//! encoder and run at [`Backend::flush`] or at the next read; on the CPU they run at once.

/// Every op of [`Backend`], once: its doc, its signature and the op family whose module
/// implements it in each backend (`cpu/dense.rs`, `gpu/dense.rs`, ...). `$then!` receives the
/// list: [`Backend`] declares the ops with `declare_ops!`, and each backend's impl forwards
/// them to its family functions with `forward_ops!`, so a parameter list is written here and in
/// the family functions, not again in each impl.
macro_rules! backend_ops {
    ($then:ident!($($pre:tt)*)) => {
        $then! { ($($pre)*)
            /// `y = act(x Wᵀ + b)`.
            dense fn linear_forward(
                l: Linear,
                x: View<Self::Buffer>,
                w: View<Self::Buffer>,
                b: View<Self::Buffer>,
                y: View<Self::Buffer>,
            );

            /// The backward pass of `linear_forward` (see [`LinearBackward`]): `io.dy` (dL/dy) is
            /// overwritten in place with dL/dz = dy ⊙ act'(z); dL/dW and dL/db go to `io.grads`
            /// when given (added to what is there when `io.accumulate`), and dL/dx to `io.dx` when
            /// given: the actor updates need only dL/dx through the critic, not its weight
            /// gradient.
            dense fn linear_backward(l: Linear, io: LinearBackward<'_, Self::Buffer>);

            /// Layer normalisation with a fused activation (see [`LayerNorm`]): per row r of `z:
            /// [rows, width]`, μ = mean_j z, σ² = mean_j (z − μ)² (biased, as PyTorch), rstd =
            /// 1/√(σ² + eps), x̂ = (z − μ)·rstd and `y = act(γ ⊙ x̂ + β)`, with `gamma_beta`
            /// holding γ `[width]` then β `[width]`. Writes (μ, rstd) into `stats: [rows, 2]`
            /// for the backward pass.
            dense fn layer_norm(
                ln: LayerNorm,
                z: View<Self::Buffer>,
                gamma_beta: View<Self::Buffer>,
                y: View<Self::Buffer>,
                stats: View<Self::Buffer>,
            );

            /// The backward pass of `layer_norm` (see [`LayerNormBackward`]): with g = dy ⊙
            /// act'(y) and dx̂ = g ⊙ γ, writes dL/dz = rstd·(dx̂ − mean_j dx̂ − x̂·mean_j(dx̂ ⊙
            /// x̂)) into `io.dz`, and dL/dγ = Σ_r g ⊙ x̂, dL/dβ = Σ_r g into `io.grads` when
            /// given (added to what is there when `io.accumulate`). `io.dy` is left as it is.
            dense fn layer_norm_backward(ln: LayerNorm, io: LayerNormBackward<'_, Self::Buffer>);

            /// `out[c] = scale · Σ_r x[r, c]` for `x: [rows, cols]`; `scale = 1/rows` gives means.
            dense fn column_sums(
                x: View<Self::Buffer>,
                rows: usize,
                cols: usize,
                scale: f32,
                out: View<Self::Buffer>,
            );

            /// `out[0] = Σ_i x_i²`, for the global gradient norm.
            dense fn sum_squares(x: View<Self::Buffer>, out: View<Self::Buffer>);

            /// One bias-corrected Adam step over a flat parameter view (see [`AdamBuffers`]).
            /// `bufs.grad_sumsq` is required when `step.max_grad_norm` is set. With `bufs.lr`, the
            /// learning rate is the device scalar `lr[0]` and `step.lr` is ignored; where that is 0 the
            /// step does nothing.
            optim fn adam(step: AdamStep, bufs: AdamBuffers<'_, Self::Buffer>);

            /// Polyak averaging `target ← τ·source + (1−τ)·target` (Lillicrap et al. 2015, Alg. 1).
            optim fn polyak(tau: f32, source: View<Self::Buffer>, target: View<Self::Buffer>);

            /// Mean squared error: `loss[0] = mean((pred − target)²)` and `grad = scale · 2 (pred −
            /// target) / n`.
            dense fn mse(
                pred: View<Self::Buffer>,
                target: View<Self::Buffer>,
                scale: f32,
                grad: View<Self::Buffer>,
                loss: View<Self::Buffer>,
            );

            /// In place: `x ← clamp(x, lo, hi)`.
            offpolicy fn clamp(x: View<Self::Buffer>, lo: f32, hi: f32);

            /// Samples `a = tanh(μ + σ ξ)` from the actor output `mean_log_std: [batch, 2A]`,
            /// writing the action `[batch, A]`, its log-probability `[batch]` including the tanh
            /// Jacobian correction `−Σ log(1 − a²)` (computed stably as `2(log 2 − u −
            /// softplus(−2u))`), and the noise ξ `[batch, A]` that the backward pass needs.
            policy fn tanh_gaussian_sample(
                d: TanhGaussian,
                mean_log_std: View<Self::Buffer>,
                action: View<Self::Buffer>,
                log_prob: View<Self::Buffer>,
                noise: View<Self::Buffer>,
            );

            /// Uniform replay sampling: `dst[r, :] = src[idx_r, :]` for the [`ReplayDraw`]'s rows,
            /// with `cols` values a row. Draws with the same key pick the same rows, so
            /// observations, actions and rewards stay aligned.
            offpolicy fn gather_rows(
                draw: ReplayDraw,
                cols: usize,
                src: View<Self::Buffer>,
                dst: View<Self::Buffer>,
            );

            /// `dst[r, dst_col + j] = src[r, src_col + j]` for `r < rows, j < width`, where `src`
            /// and `dst` have row lengths `src_cols` and `dst_cols`: concatenation and splitting of
            /// columns. With `accumulate`, adds into `dst` instead (summing ∇ₐQ from two critics).
            /// The ranges are a [`Columns`].
            offpolicy fn copy_cols(c: Columns, src: View<Self::Buffer>, dst: View<Self::Buffer>);

            /// The Bellman target (see [`Bellman`]). `terminated` holds 1.0 where the episode truly
            /// ended and 0.0 elsewhere (truncated transitions keep 0.0, so they bootstrap).
            /// `next.q2` is required when `twin`, `next.log_prob` and `next.log_alpha` when
            /// `entropy`.
            offpolicy fn bellman_target(
                b: Bellman,
                reward: View<Self::Buffer>,
                terminated: View<Self::Buffer>,
                next: BellmanNext<Self::Buffer>,
                target: View<Self::Buffer>,
            );

            /// The gradient of `scale · min(Q1, Q2)`: `g1 = scale·[Q1 ≤ Q2]`, `g2 = scale·[Q1 >
            /// Q2]`. With `q2 = None`, the gradient of `scale · Q1`.
            offpolicy fn min_q_grad(
                scale: f32,
                q1: View<Self::Buffer>,
                q2: Option<View<Self::Buffer>>,
                g1: View<Self::Buffer>,
                g2: Option<View<Self::Buffer>>,
            );

            /// The gradient of `scale · max(x, floor)` with respect to `x`: `g = scale·[x > floor]`
            /// (Cal-QL's calibrated push-down, whose floor is a reference value per row).
            offpolicy fn floor_grad(
                scale: f32,
                x: View<Self::Buffer>,
                floor: View<Self::Buffer>,
                g: View<Self::Buffer>,
            );

            /// `y = a·x + b`, elementwise (`x` and `y` may be the same view).
            offpolicy fn affine(a: f32, b: f32, x: View<Self::Buffer>, y: View<Self::Buffer>);

            /// In place: `x ← clamp(x + clamp(σξ, −c, c), lo, hi)` (see [`ClippedNoise`]).
            offpolicy fn add_noise(noise: ClippedNoise, x: View<Self::Buffer>);

            /// `y_i = scale · exp(x[0])`, spreading a device-side scalar such as α.
            offpolicy fn fill_exp(scale: f32, x: View<Self::Buffer>, y: View<Self::Buffer>);

            /// `acc[0..3] += (1, √x, x)` for a one-element sum of squares `x`: the count, Σ‖g‖ and
            /// Σ‖g‖² from which a log interval's gradient-norm mean and variance follow.
            offpolicy fn scalar_stats(x: View<Self::Buffer>, acc: View<Self::Buffer>);

            /// Backward of `tanh_gaussian_sample` through the reparameterisation: given dL/da and
            /// dL/d(log π), writes dL/d[μ, log σ] `[batch, 2A]`. The clamp on log σ passes no
            /// gradient where it is active.
            #[allow(clippy::too_many_arguments)]
            policy fn tanh_gaussian_backward(
                d: TanhGaussian,
                mean_log_std: View<Self::Buffer>,
                noise: View<Self::Buffer>,
                action: View<Self::Buffer>,
                d_action: View<Self::Buffer>,
                d_log_prob: View<Self::Buffer>,
                d_mean_log_std: View<Self::Buffer>,
            );

            // PPO on the device: the rollout, GAE and the update as ops, so nothing is read
            // back per step (`algo::ppo`).
            /// `dst[r, :] = src[idx_r, :]` for `r < idx.len`, where `idx` holds row numbers as
            /// `u32` bit patterns (`f32::from_bits`): a minibatch drawn without replacement by a
            /// host permutation.
            ppo fn gather_index(
                cols: usize,
                idx: View<Self::Buffer>,
                src: View<Self::Buffer>,
                dst: View<Self::Buffer>,
            );

            /// In place: `x ← (x − mean(x)) / (std(x) + 1e-8)`, the population std (advantage
            /// normalisation).
            ppo fn standardize(x: View<Self::Buffer>);

            /// GAE(λ): `δ_t = r_t + γ(1 − done_t)V_{t+1} − V_t`, `Â_t = δ_t + γλ(1 −
            /// done_t)Â_{t+1}`, over time-major `[T, envs]` views, with `last_value [envs]` for
            /// V_T; writes the advantages and the returns `Â + V`. `done` is 1.0 where the episode
            /// ended at that step (a truncated step's reward already holds γV(s_final)).
            #[allow(clippy::too_many_arguments)]
            ppo fn gae(
                g: Gae,
                reward: View<Self::Buffer>,
                value: View<Self::Buffer>,
                done: View<Self::Buffer>,
                last_value: View<Self::Buffer>,
                adv: View<Self::Buffer>,
                ret: View<Self::Buffer>,
            );

            /// See [`PpoPolicyLoss`]. `heads`, `old_heads`: `[rows, 2A]`; `noise`: `[rows, A]`;
            /// `adv`: `[rows]`; writes `grad [rows, 2A]` and `stats [rows, 3]` = (loss, KL(π_old ‖
            /// π), clipped as 0/1).
            #[allow(clippy::too_many_arguments)]
            ppo fn ppo_policy_loss(
                p: PpoPolicyLoss,
                heads: View<Self::Buffer>,
                old_heads: View<Self::Buffer>,
                noise: View<Self::Buffer>,
                adv: View<Self::Buffer>,
                grad: View<Self::Buffer>,
                stats: View<Self::Buffer>,
            );

            /// See [`PpoValueLoss`]; writes `grad [rows]` and the per-row `loss [rows]`.
            #[allow(clippy::too_many_arguments)]
            ppo fn ppo_value_loss(
                p: PpoValueLoss,
                value: View<Self::Buffer>,
                ret: View<Self::Buffer>,
                old_value: View<Self::Buffer>,
                grad: View<Self::Buffer>,
                loss: View<Self::Buffer>,
            );

            /// Bootstrapping at time limits: `out_reward = r + γ·V(s_final)` where the step
            /// truncated and did not terminate, else `r`; `out_done = terminated ∨ truncated` (1.0
            /// / 0.0).
            #[allow(clippy::too_many_arguments)]
            ppo fn bootstrap_reward(
                gamma: f32,
                reward: View<Self::Buffer>,
                terminated: View<Self::Buffer>,
                truncated: View<Self::Buffer>,
                final_value: View<Self::Buffer>,
                out_reward: View<Self::Buffer>,
                out_done: View<Self::Buffer>,
            );

            /// Merges the rows of `x: [rows, cols]` into running moments `state = [count, mean
            /// (cols), var (cols)]` by Chan et al.'s parallel update, as
            /// `algo::normalizer::Normalizer::observe`.
            ppo fn moments_update(
                rows: usize,
                cols: usize,
                x: View<Self::Buffer>,
                state: View<Self::Buffer>,
            );

            /// `y = clamp((x − mean) / √(var + 1e-8), −clip, clip)` per column, with `state` as in
            /// [`Backend::moments_update`].
            ppo fn normalize_rows(
                cols: usize,
                clip: f32,
                state: View<Self::Buffer>,
                x: View<Self::Buffer>,
                y: View<Self::Buffer>,
            );

            /// A [`KlRule`] on the device scalar `lr[0]` from the KL in `kl[0]`: RSL-RL's
            /// adaptive rule (a KL of zero leaves the lr), or SB3's early stop.
            ppo fn kl_adapt(rule: KlRule, kl: View<Self::Buffer>, lr: View<Self::Buffer>);

            /// gSDE's state-dependent log σ (see [`Sde`]): from `features [rows, latent]` and
            /// `log_std [latent, A]`, writes log σ_d(s) into the log σ half of `heads [rows, 2A]`
            /// (its μ half is left as the network wrote it).
            ppo fn sde_log_std(
                p: Sde,
                features: View<Self::Buffer>,
                log_std: View<Self::Buffer>,
                heads: View<Self::Buffer>,
            );

            /// gSDE's exploring action: ε = f(s)·(e^L ⊙ Z) with each row's `z [rows, latent, A]`,
            /// `action = tanh(μ + ε)` `[rows, A]` (`clip(μ + ε, −1, 1)` with [`Squash::Clip`]),
            /// and `noise = ε / σ(s)` `[rows, A]` with σ from
            /// `heads` (after [`Backend::sde_log_std`], its log σ clamped to [−20, 2] as PPO's
            /// loss clamps it), so that u = μ + σξ as for an independent Gaussian.
            #[allow(clippy::too_many_arguments)]
            ppo fn sde_sample(
                p: Sde,
                squash: Squash,
                features: View<Self::Buffer>,
                log_std: View<Self::Buffer>,
                z: View<Self::Buffer>,
                heads: View<Self::Buffer>,
                action: View<Self::Buffer>,
                noise: View<Self::Buffer>,
            );

            /// Backward of [`Backend::sde_log_std`]: from dL/d(log σ) in the log σ half of
            /// `grad_heads [rows, 2A]`, writes dL/dL_id = Σ_rows dL/dlog σ_d · f_i² e^{2L_id} /
            /// σ_d² into `grad_log_std [latent, A]`, then zeroes that half of `grad_heads`: the
            /// features are detached (SB3's `learn_features = False`), so nothing flows back
            /// into the network through σ.
            #[allow(clippy::too_many_arguments)]
            ppo fn sde_log_std_backward(
                p: Sde,
                features: View<Self::Buffer>,
                log_std: View<Self::Buffer>,
                heads: View<Self::Buffer>,
                grad_heads: View<Self::Buffer>,
                grad_log_std: View<Self::Buffer>,
            );

            /// The log-probability of gSDE's squashed action (SAC's policy with `use_sde`): from
            /// `heads [rows, 2A]` (μ and log σ(s), after [`Backend::sde_log_std`]) and the noise ξ
            /// `[rows, A]` that [`Backend::sde_sample`] wrote, `log_prob[r] = Σ_d (−ξ²/2 − log σ −
            /// ½ log 2π − log(1 − tanh²u))` with u = μ + σξ, log σ clamped to [−20, 2] as
            /// `sde_sample` clamps it, and the tanh term in the stable form of
            /// [`Backend::tanh_gaussian_sample`].
            ppo fn sde_tanh_log_prob(
                p: Sde,
                heads: View<Self::Buffer>,
                noise: View<Self::Buffer>,
                log_prob: View<Self::Buffer>,
            );

            /// Backward of [`Backend::sde_sample`]'s action and [`Backend::sde_tanh_log_prob`]
            /// with respect to μ, log σ(s) and the noise ε = f(s)·θ, each held apart (u = μ + ε,
            /// log π a function of u, μ and log σ): from dL/da `[rows, A]` and dL/d(log π)
            /// `[rows]`, writes dL/dμ = g_a(1 − a²) + 2a·g_l and ∂L/∂log σ = g_l(ξ² − 1) (0 where
            /// the clamp is active) into `d_heads [rows, 2A]`, and dL/dε = dL/dμ − g_l ξ/σ into
            /// `d_noise [rows, A]`. [`Backend::sde_log_std_backward`] then takes the log σ half
            /// into L, and [`Backend::sde_noise_backward`] adds the noise's part.
            #[allow(clippy::too_many_arguments)]
            ppo fn sde_tanh_backward(
                p: Sde,
                heads: View<Self::Buffer>,
                noise: View<Self::Buffer>,
                d_action: View<Self::Buffer>,
                d_log_prob: View<Self::Buffer>,
                d_heads: View<Self::Buffer>,
                d_noise: View<Self::Buffer>,
            );

            /// Backward of gSDE's noise ε_rd = Σ_i f_ri e^{L_id} Z_rid with respect to L: adds
            /// e^{L_id} Σ_rows dL/dε_rd · f_ri · Z_rid to `grad_log_std [latent, A]` (the
            /// features are detached, as in [`Backend::sde_log_std_backward`]); `z [rows, latent,
            /// A]` as for [`Backend::sde_sample`].
            #[allow(clippy::too_many_arguments)]
            ppo fn sde_noise_backward(
                p: Sde,
                features: View<Self::Buffer>,
                log_std: View<Self::Buffer>,
                z: View<Self::Buffer>,
                d_noise: View<Self::Buffer>,
                grad_log_std: View<Self::Buffer>,
            );
        }
    };
}

/// The trait's declarations of [`backend_ops!`]'s list.
macro_rules! declare_ops {
    (() $($(#[$attr:meta])* $family:ident fn $op:ident($($arg:ident: $ty:ty),* $(,)?);)*) => {
        $($(#[$attr])* fn $op(&self, $($arg: $ty),*) -> Result<()>;)*
    };
}

/// A backend's methods for [`backend_ops!`]'s list, each calling `$family::$op` with the same
/// arguments: `cpu`'s family functions take them alone, `gpu`'s after the backend itself.
macro_rules! forward_ops {
    ((cpu) $($(#[$attr:meta])* $family:ident fn $op:ident($($arg:ident: $ty:ty),* $(,)?);)*) => {
        $(fn $op(&self, $($arg: $ty),*) -> Result<()> {
            $family::$op($($arg),*)
        })*
    };
    ((gpu) $($(#[$attr:meta])* $family:ident fn $op:ident($($arg:ident: $ty:ty),* $(,)?);)*) => {
        $(fn $op(&self, $($arg: $ty),*) -> Result<()> {
            $family::$op(self, $($arg),*)
        })*
    };
}

pub mod awake;
pub(crate) mod check;
pub mod cpu;
pub mod dense;
pub mod device;
pub mod gpu;
pub mod offpolicy;
pub mod optim;
pub mod policy;
pub mod ppo;

pub use cpu::{init_thread_pool, CpuBackend};
pub use dense::{Activation, LayerNorm, LayerNormBackward, Linear, LinearBackward};
pub use device::{Device, DeviceChoice};
pub use gpu::GpuBackend;
pub use offpolicy::{Bellman, BellmanNext, ClippedNoise, Columns, ReplayDraw, RngKey};
pub use optim::{AdamBuffers, AdamStep};
pub use policy::{tanh_gaussian_math, Squash, TanhGaussian};
pub use ppo::{
    ppo_math, Gae, KlRule, PpoPolicyLoss, PpoValueLoss, Sde, KL_LR_MAX, KL_LR_MIN, SDE_EPS,
};

use crate::error::Result;

/// A window into a backend buffer, in elements.
pub struct View<'a, B> {
    pub buf: &'a B,
    pub off: usize,
    pub len: usize,
}

impl<B> Clone for View<'_, B> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<B> Copy for View<'_, B> {}

impl<'a, B> View<'a, B> {
    pub fn new(buf: &'a B, off: usize, len: usize) -> Self {
        View { buf, off, len }
    }
    /// A sub-window, relative to this one.
    pub fn sub(&self, off: usize, len: usize) -> Self {
        debug_assert!(off + len <= self.len, "sub-view out of range");
        View { buf: self.buf, off: self.off + off, len }
    }
}

/// The first `len` elements of `buf`.
pub fn view<B>(buf: &B, len: usize) -> View<'_, B> {
    View::new(buf, 0, len)
}

/// Which backend a value lives on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendKind {
    Cpu,
    Gpu,
}

/// The operations. Every method validates its views and returns `Error::Shape` rather than
/// reading out of bounds. Output views must not overlap input views of the same call, except
/// where a method says it works in place.
pub trait Backend: Send + Sync {
    type Buffer: Send + Sync;

    fn kind(&self) -> BackendKind;

    /// One line naming the device and adapter, printed at start.
    fn describe(&self) -> String;

    fn zeros(&self, len: usize) -> Result<Self::Buffer>;
    fn upload(&self, data: &[f32]) -> Result<Self::Buffer>;
    fn len(&self, buf: &Self::Buffer) -> usize;
    fn write(&self, dst: View<Self::Buffer>, data: &[f32]) -> Result<()>;
    /// Reads a view back to the host, completing any recorded work first.
    fn read(&self, src: View<Self::Buffer>) -> Result<Vec<f32>>;
    fn copy(&self, src: View<Self::Buffer>, dst: View<Self::Buffer>) -> Result<()>;
    fn fill(&self, dst: View<Self::Buffer>, value: f32) -> Result<()>;
    /// Submits recorded work without waiting for it.
    fn flush(&self) -> Result<()>;

    backend_ops!(declare_ops!());
}

/// Runs two independent pieces of work, on two cores when the backend is the CPU (the twin
/// critics, PPO's actor and critic), one after the other on the GPU, where they share one queue.
/// Each piece's result is the same either way, so runs stay reproducible.
pub fn join<B: Backend, RA: Send, RB: Send>(
    be: &B,
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    if be.kind() == BackendKind::Cpu {
        awake::join(a, b)
    } else {
        let ra = a();
        (ra, b())
    }
}
