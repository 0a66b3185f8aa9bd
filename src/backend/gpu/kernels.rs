//! The WGSL kernels, by typed key. Each shader file is `include_str!`-ed once here; files that
//! draw random numbers get `shaders/rng.wgsl` prepended, and the RL kernels
//! `shaders/rl_common.wgsl`; the dense layer and the layer norm get `shaders/activation.wgsl`,
//! and the kernels of the tanh-squashed policies `shaders/squash.wgsl`.

/// Threads per workgroup for the one-dimensional kernels (the shaders' `override WG`).
pub const WORKGROUP: u32 = 256;
/// The gemm kernel's output tile edge (`TILE` in `shaders/linear.wgsl`).
pub const GEMM_TILE: u32 = 64;
/// Elements each `sumsq_partial` workgroup reduces (`CHUNK` in `shaders/reduce.wgsl`).
pub const SUMSQ_CHUNK: u32 = 2048;

const RNG: &str = include_str!("../../../shaders/rng.wgsl");
const ACTIVATION: &str = include_str!("../../../shaders/activation.wgsl");
const LINEAR: &str = include_str!("../../../shaders/linear.wgsl");
const REDUCE: &str = include_str!("../../../shaders/reduce.wgsl");
const OPTIM: &str = include_str!("../../../shaders/optim.wgsl");
const ELEMENTWISE: &str = include_str!("../../../shaders/elementwise.wgsl");
const TANH_GAUSSIAN: &str = include_str!("../../../shaders/tanh_gaussian.wgsl");
const SQUASH: &str = include_str!("../../../shaders/squash.wgsl");
const RL_COMMON: &str = include_str!("../../../shaders/rl_common.wgsl");
const RL: &str = include_str!("../../../shaders/rl.wgsl");
const PPO: &str = include_str!("../../../shaders/ppo.wgsl");
const LAYER_NORM: &str = include_str!("../../../shaders/layer_norm.wgsl");

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShaderFile {
    Linear,
    Reduce,
    Optim,
    Elementwise,
    TanhGaussian,
    Rl,
    Ppo,
    LayerNorm,
}

impl ShaderFile {
    pub const ALL: [ShaderFile; 8] = [
        ShaderFile::Ppo,
        ShaderFile::Rl,
        ShaderFile::Linear,
        ShaderFile::Reduce,
        ShaderFile::Optim,
        ShaderFile::Elementwise,
        ShaderFile::TanhGaussian,
        ShaderFile::LayerNorm,
    ];
    pub fn path(self) -> &'static str {
        match self {
            ShaderFile::Linear => "shaders/linear.wgsl",
            ShaderFile::Reduce => "shaders/reduce.wgsl",
            ShaderFile::Optim => "shaders/optim.wgsl",
            ShaderFile::Elementwise => "shaders/elementwise.wgsl",
            ShaderFile::TanhGaussian => "shaders/tanh_gaussian.wgsl",
            ShaderFile::Rl => "shaders/rl.wgsl",
            ShaderFile::Ppo => "shaders/ppo.wgsl",
            ShaderFile::LayerNorm => "shaders/layer_norm.wgsl",
        }
    }
    pub fn source(self) -> String {
        match self {
            ShaderFile::Linear => format!("{ACTIVATION}\n{LINEAR}"),
            ShaderFile::Reduce => REDUCE.to_string(),
            ShaderFile::Optim => OPTIM.to_string(),
            ShaderFile::Elementwise => format!("{RNG}\n{ELEMENTWISE}"),
            ShaderFile::TanhGaussian => format!("{RNG}\n{SQUASH}\n{TANH_GAUSSIAN}"),
            ShaderFile::Rl => format!("{RNG}\n{RL_COMMON}\n{RL}"),
            ShaderFile::Ppo => format!("{RL_COMMON}\n{SQUASH}\n{PPO}"),
            ShaderFile::LayerNorm => format!("{ACTIVATION}\n{LAYER_NORM}"),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Gemm,
    ActGrad,
    ColumnSums,
    SumSqPartial,
    SumFinal,
    Adam,
    Polyak,
    MseGrad,
    Clamp,
    Fill,
    Copy,
    NormalFill,
    HashFill,
    TanhGaussianSample,
    TanhGaussianBackward,
    GatherRows,
    CopyCols,
    Bellman,
    MinQGrad,
    FloorGrad,
    Affine,
    AddNoise,
    FillExp,
    ScalarStats,
    GatherIndex,
    Standardize,
    Gae,
    PolicyLoss,
    ValueLoss,
    Bootstrap,
    MomentsUpdate,
    MomentsCount,
    NormalizeRows,
    KlAdapt,
    SdeLogStd,
    SdeSample,
    SdeLogStdGrad,
    SdeZeroLogStd,
    SdeTanhLogProb,
    SdeTanhBackward,
    SdeNoiseGrad,
    LayerNorm,
    LayerNormDz,
    LayerNormParams,
}

impl Kernel {
    pub const ALL: [Kernel; 44] = [
        Kernel::SdeLogStd,
        Kernel::SdeSample,
        Kernel::SdeLogStdGrad,
        Kernel::SdeZeroLogStd,
        Kernel::SdeTanhLogProb,
        Kernel::SdeTanhBackward,
        Kernel::SdeNoiseGrad,
        Kernel::GatherIndex,
        Kernel::Standardize,
        Kernel::Gae,
        Kernel::PolicyLoss,
        Kernel::ValueLoss,
        Kernel::Bootstrap,
        Kernel::MomentsUpdate,
        Kernel::MomentsCount,
        Kernel::NormalizeRows,
        Kernel::KlAdapt,
        Kernel::GatherRows,
        Kernel::CopyCols,
        Kernel::Bellman,
        Kernel::MinQGrad,
        Kernel::FloorGrad,
        Kernel::Affine,
        Kernel::AddNoise,
        Kernel::FillExp,
        Kernel::ScalarStats,
        Kernel::Gemm,
        Kernel::ActGrad,
        Kernel::ColumnSums,
        Kernel::SumSqPartial,
        Kernel::SumFinal,
        Kernel::Adam,
        Kernel::Polyak,
        Kernel::MseGrad,
        Kernel::Clamp,
        Kernel::Fill,
        Kernel::Copy,
        Kernel::NormalFill,
        Kernel::HashFill,
        Kernel::TanhGaussianSample,
        Kernel::TanhGaussianBackward,
        Kernel::LayerNorm,
        Kernel::LayerNormDz,
        Kernel::LayerNormParams,
    ];

    /// (file, entry point, number of storage bindings after the params uniform).
    pub fn spec(self) -> (ShaderFile, &'static str, u32) {
        use ShaderFile::*;
        match self {
            Kernel::Gemm => (Linear, "gemm", 4),
            Kernel::ActGrad => (Linear, "act_grad", 2),
            Kernel::ColumnSums => (Reduce, "column_sums", 2),
            Kernel::SumSqPartial => (Reduce, "sumsq_partial", 3),
            Kernel::SumFinal => (Reduce, "sum_final", 2),
            Kernel::Adam => (Optim, "adam", 6),
            Kernel::Polyak => (Optim, "polyak", 2),
            Kernel::MseGrad => (Elementwise, "mse_grad", 3),
            Kernel::Clamp => (Elementwise, "clamp_values", 1),
            Kernel::Fill => (Elementwise, "fill", 1),
            Kernel::Copy => (Elementwise, "copy", 2),
            Kernel::NormalFill => (Elementwise, "normal_fill", 1),
            Kernel::HashFill => (Elementwise, "hash_fill", 1),
            Kernel::TanhGaussianSample => (TanhGaussian, "sample", 4),
            Kernel::TanhGaussianBackward => (TanhGaussian, "backward", 6),
            Kernel::GatherRows => (Rl, "gather_rows", 2),
            Kernel::CopyCols => (Rl, "copy_cols", 2),
            Kernel::Bellman => (Rl, "bellman", 7),
            Kernel::MinQGrad => (Rl, "min_q_grad", 4),
            Kernel::FloorGrad => (Rl, "floor_grad", 3),
            Kernel::Affine => (Rl, "affine", 2),
            Kernel::AddNoise => (Rl, "add_noise", 1),
            Kernel::FillExp => (Rl, "fill_exp", 2),
            Kernel::ScalarStats => (Rl, "scalar_stats", 2),
            Kernel::GatherIndex => (Ppo, "gather_index", 3),
            Kernel::Standardize => (Ppo, "standardize", 1),
            Kernel::Gae => (Ppo, "gae", 6),
            Kernel::PolicyLoss => (Ppo, "policy_loss", 6),
            Kernel::ValueLoss => (Ppo, "value_loss", 5),
            Kernel::Bootstrap => (Ppo, "bootstrap", 6),
            Kernel::MomentsUpdate => (Ppo, "moments_update", 2),
            Kernel::MomentsCount => (Ppo, "moments_count", 2),
            Kernel::NormalizeRows => (Ppo, "normalize_rows", 3),
            Kernel::KlAdapt => (Ppo, "kl_adapt", 2),
            Kernel::SdeLogStd => (Ppo, "sde_log_std", 3),
            Kernel::SdeSample => (Ppo, "sde_sample", 6),
            Kernel::SdeLogStdGrad => (Ppo, "sde_log_std_grad", 5),
            Kernel::SdeZeroLogStd => (Ppo, "sde_zero_log_std", 5),
            Kernel::SdeTanhLogProb => (Ppo, "sde_tanh_log_prob", 3),
            Kernel::SdeTanhBackward => (Ppo, "sde_tanh_backward", 6),
            Kernel::SdeNoiseGrad => (Ppo, "sde_noise_grad", 5),
            Kernel::LayerNorm => (LayerNorm, "ln_forward", 4),
            Kernel::LayerNormDz => (LayerNorm, "ln_backward_dz", 6),
            Kernel::LayerNormParams => (LayerNorm, "ln_backward_params", 7),
        }
    }

    /// Whether the entry point declares `override WG` (the 2-D tiled kernels fix their own size).
    pub fn uses_wg_override(self) -> bool {
        !matches!(
            self,
            Kernel::Gemm
                | Kernel::ColumnSums
                | Kernel::SumSqPartial
                | Kernel::SumFinal
                | Kernel::ScalarStats
                | Kernel::Standardize
                | Kernel::MomentsUpdate
                | Kernel::MomentsCount
                | Kernel::KlAdapt
        )
    }
}

// Uniform parameter blocks, laid out as the WGSL structs of the same names.

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GemmParams {
    pub m: u32,
    pub n: u32,
    pub k: u32,
    pub flags: u32,
    pub a_off: u32,
    pub a_rs: u32,
    pub a_cs: u32,
    pub b_off: u32,
    pub b_rs: u32,
    pub b_cs: u32,
    pub c_off: u32,
    pub bias_off: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ActGradParams {
    pub n: u32,
    pub act: u32,
    pub y_off: u32,
    pub dy_off: u32,
}

/// The parameter block of `shaders/layer_norm.wgsl`: the shape, the activation code, whether
/// dγ and dβ are added to, `eps`, and each view's offset (`g_off` is dγ's; dβ follows it).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LayerNormParams {
    pub rows: u32,
    pub width: u32,
    pub act: u32,
    pub accumulate: u32,
    pub eps: f32,
    pub z_off: u32,
    pub gb_off: u32,
    pub y_off: u32,
    pub stats_off: u32,
    pub dy_off: u32,
    pub dz_off: u32,
    pub g_off: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ColParams {
    pub rows: u32,
    pub cols: u32,
    pub x_off: u32,
    pub out_off: u32,
    pub scale: f32,
    pub accumulate: u32,
    pub _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SumSqParams {
    pub n: u32,
    pub x_off: u32,
    pub y_off: u32,
    pub mode: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FinalParams {
    pub count: u32,
    pub out_off: u32,
    pub scale: f32,
    pub _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AdamParams {
    pub n: u32,
    pub p_off: u32,
    pub g_off: u32,
    pub m_off: u32,
    pub v_off: u32,
    pub ss_off: u32,
    pub clip: u32,
    pub _pad: u32,
    pub lr_bc1: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub bc2_sqrt: f32,
    pub max_norm: f32,
    pub bc1: f32,
    pub lr_dev: u32,
    pub lr_off: u32,
    pub lr_scale: f32,
    pub _pad3: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PolyakParams {
    pub n: u32,
    pub s_off: u32,
    pub t_off: u32,
    pub tau: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MseParams {
    pub n: u32,
    pub p_off: u32,
    pub t_off: u32,
    pub g_off: u32,
    pub k: f32,
    pub _pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MapParams {
    pub n: u32,
    pub off: u32,
    pub a: f32,
    pub b: f32,
    pub seed_lo: u32,
    pub seed_hi: u32,
    pub stream: u32,
    pub counter: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TgParams {
    pub batch: u32,
    pub dim: u32,
    pub in_off: u32,
    pub a_off: u32,
    pub lp_off: u32,
    pub xi_off: u32,
    pub ga_off: u32,
    pub gl_off: u32,
    pub out_off: u32,
    pub seed_lo: u32,
    pub seed_hi: u32,
    pub stream: u32,
    pub counter: u32,
    pub ls_min: f32,
    pub ls_max: f32,
    /// 0 tanh, 1 clip (sampling only).
    pub squash: u32,
}

/// The shared parameter block of `shaders/rl.wgsl`; each kernel's header there says which
/// fields it reads.
#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RlParams {
    pub n: u32,
    pub cols: u32,
    pub filled: u32,
    pub flags: u32,
    pub o: [u32; 7],
    pub width: u32,
    pub f: [f32; 4],
    pub seed_lo: u32,
    pub seed_hi: u32,
    pub stream: u32,
    pub counter: u32,
    pub dst_cols: u32,
    pub dst_col: u32,
    pub src_col: u32,
    pub _pad: u32,
}
