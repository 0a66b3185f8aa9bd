// optim.wgsl: parameter updates over a network's flat parameter buffer, one dispatch each.
//
// adam: Kingma & Ba 2015, Algorithm 1, in PyTorch's arrangement (ε outside the root):
//   g ← clip · g + λθ,  m ← β₁m + (1−β₁)g,  v ← β₂v + (1−β₂)g²,
//   θ ← θ − (lr / (1−β₁ᵗ)) · m / (√v / √(1−β₂ᵗ) + ε),
//   with clip = min(1, max_norm / (√Σg² + 1e-6)) as torch.nn.utils.clip_grad_norm_ when enabled.
//   With lr_dev set, lr is the device scalar lr[lr_off] (PPO's KL schedule moves it on the
//   device) and the step is lr / bc1; a device lr of 0 (PPO's early stop) skips the step,
//   θ, m and v all left as they are. lr_scale multiplies either lr (lr_bc1 holds it already): a
//   block learnt in other units is moved by lr_scale times its step (PPO's mean in env units).
//   Bindings: 0 params, 1 θ, 2 g, 3 m, 4 v, 5 Σg² (one element; read only when clipping), 6 lr.
// polyak: θ⁻ ← τθ + (1−τ)θ⁻ (Lillicrap et al. 2015, Algorithm 1). Bindings: 0 params, 1 θ, 2 θ⁻.

override WG: u32 = 256u;

struct AdamParams {
    n: u32, p_off: u32, g_off: u32, m_off: u32,
    v_off: u32, ss_off: u32, clip: u32, _pad: u32,
    lr_bc1: f32, beta1: f32, beta2: f32, eps: f32,
    weight_decay: f32, bc2_sqrt: f32, max_norm: f32, bc1: f32,
    lr_dev: u32, lr_off: u32, lr_scale: f32, _pad3: u32,
}
@group(0) @binding(0) var<uniform> ap: AdamParams;
@group(0) @binding(1) var<storage, read_write> theta: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m1: array<f32>;
@group(0) @binding(4) var<storage, read_write> m2: array<f32>;
@group(0) @binding(5) var<storage, read_write> sumsq: array<f32>;
@group(0) @binding(6) var<storage, read_write> lr_buf: array<f32>;

@compute @workgroup_size(WG)
fn adam(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= ap.n { return; }
    if ap.lr_dev != 0u && lr_buf[ap.lr_off] == 0.0 { return; }
    var scale = 1.0;
    if ap.clip != 0u { scale = min(1.0, ap.max_norm / (sqrt(sumsq[ap.ss_off]) + 1e-6)); }
    let p = theta[ap.p_off + i];
    let g = grad[ap.g_off + i] * scale + ap.weight_decay * p;
    let m = ap.beta1 * m1[ap.m_off + i] + (1.0 - ap.beta1) * g;
    let v = ap.beta2 * m2[ap.v_off + i] + (1.0 - ap.beta2) * g * g;
    m1[ap.m_off + i] = m;
    m2[ap.v_off + i] = v;
    var step = ap.lr_bc1;
    if ap.lr_dev != 0u { step = lr_buf[ap.lr_off] * ap.lr_scale / ap.bc1; }
    theta[ap.p_off + i] = p - step * m / (sqrt(v) / ap.bc2_sqrt + ap.eps);
}

struct PolyakParams {
    n: u32, s_off: u32, t_off: u32, tau: f32,
}
@group(0) @binding(0) var<uniform> pp: PolyakParams;
@group(0) @binding(1) var<storage, read_write> online: array<f32>;
@group(0) @binding(2) var<storage, read_write> target_net: array<f32>;

@compute @workgroup_size(WG)
fn polyak(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= pp.n { return; }
    let t = pp.t_off + i;
    target_net[t] = pp.tau * online[pp.s_off + i] + (1.0 - pp.tau) * target_net[t];
}
