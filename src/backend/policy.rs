//! The policy family: sampling the tanh-squashed Gaussian and its backward pass
//! (`cpu/policy.rs`, `gpu/policy.rs`, `shaders/tanh_gaussian.wgsl`), with the reference maths
//! both follow.

/// The tanh-squashed diagonal Gaussian of SAC (Haarnoja et al. 2018, Appendix C).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TanhGaussian {
    pub batch: usize,
    /// Action dimension A. The actor's output row is `[mean (A), log_std (A)]`.
    pub dim: usize,
    /// log σ is clamped to this range before use (SB3 and the SAC authors' code use [-20, 2]).
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// Noise key: ξ for row r, dimension i comes from `rng::hash(seed, stream, counter + r*A + i)`.
    pub seed: u64,
    pub stream: u32,
    pub counter: u32,
}

/// The tanh-Gaussian maths shared by the CPU backend and the tests; the WGSL in
/// `shaders/tanh_gaussian.wgsl` computes the same expressions.
pub mod tanh_gaussian_math {
    /// log(1 − tanh²u) = 2(log 2 − u − softplus(−2u)), stable for large |u|.
    pub fn log1m_tanh_sq(u: f32) -> f32 {
        2.0 * (std::f32::consts::LN_2 - u - softplus(-2.0 * u))
    }
    pub fn softplus(x: f32) -> f32 {
        // max(x, 0) + log1p(exp(−|x|)) avoids overflow for large x.
        x.max(0.0) + (-x.abs()).exp().ln_1p()
    }
    pub const HALF_LOG_2PI: f32 = 0.918_938_5;
}
