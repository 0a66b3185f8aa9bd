//! The policy family: sampling the tanh-squashed Gaussian and its backward pass
//! (`cpu/policy.rs`, `gpu/policy.rs`, `shaders/tanh_gaussian.wgsl`), with the reference maths
//! both follow.

use crate::rng;

/// How a Gaussian sample u becomes an action in [−1, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Squash {
    /// a = tanh u, with the Jacobian term −log(1 − a²) in log π (SAC's, and swarmrl's PPO's
    /// unless set otherwise).
    #[default]
    Tanh,
    /// a = clip(u, −1, 1), with log π the Gaussian density of u (Stable-Baselines3's PPO,
    /// which clips its Gaussian's actions to the bounds). Sampling only: no backward pass
    /// takes it.
    Clip,
}

impl Squash {
    /// `tanh` or `clip`, as in `ppo.squash` and a policy file's `squash` metadata.
    pub fn parse(what: &str, s: &str) -> crate::error::Result<Squash> {
        match s {
            "tanh" => Ok(Squash::Tanh),
            "clip" => Ok(Squash::Clip),
            _ => {
                Err(crate::error::Error::Config(format!("{what} is '{s}'; expected tanh or clip")))
            }
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Squash::Tanh => "tanh",
            Squash::Clip => "clip",
        }
    }

    /// The action of a pre-squash value.
    pub fn apply(self, u: f32) -> f32 {
        match self {
            Squash::Tanh => u.tanh(),
            Squash::Clip => u.clamp(-1.0, 1.0),
        }
    }
}

/// The squashed diagonal Gaussian of SAC (Haarnoja et al. 2018, Appendix C): tanh, or, for
/// sampling PPO's actions, a clip (see [`Squash`]).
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
    pub squash: Squash,
}

/// ξ for row r, dimension i: lanes 0 and 1 of one hash, by Box–Muller (as in the WGSL).
pub(crate) fn tanh_gaussian_noise(d: &TanhGaussian, r: usize, i: usize) -> f32 {
    let h = rng::hash(d.seed, d.stream, d.counter.wrapping_add((r * d.dim + i) as u32));
    rng::box_muller(h[0], h[1])[0]
}

/// dL/dμ and dL/d(log σ) for one coordinate, with u = μ + σξ and a = tanh u:
/// d(log π)/du = 2a (from −log(1 − a²)); da/du = 1 − a²; du/d(log σ) = σξ; ∂(log π)/∂(log σ) = −1.
pub(crate) fn tanh_gaussian_grad(
    d: &TanhGaussian,
    raw_log_std: f32,
    xi: f32,
    a: f32,
    ga: f32,
    gl: f32,
) -> (f32, f32) {
    let g_u = ga * (1.0 - a * a) + gl * 2.0 * a;
    let inside = raw_log_std >= d.log_std_min && raw_log_std <= d.log_std_max;
    let sigma = raw_log_std.clamp(d.log_std_min, d.log_std_max).exp();
    let g_ls = if inside { g_u * sigma * xi - gl } else { 0.0 };
    (g_u, g_ls)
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
