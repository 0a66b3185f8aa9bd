// tanh_gaussian.wgsl: SAC's squashed Gaussian policy (Haarnoja et al. 2018, Appendix C).
// Prepended with rng.wgsl and squash.wgsl (log1m_tanh_sq).
//
// sample (one thread per row): for each action dimension i, with [μ, log σ] the actor's output,
//   log σ clamped to [min, max], ξ = Box–Muller lane 0 of rng_hash(seed, stream, counter + r·A + i),
//   u = μ + σξ, a = tanh u, and
//   log π(a|s) = Σ_i [−ξ²/2 − log σ − log(2π)/2 − log(1 − a²)],
//   where log(1 − tanh²u) = 2(log 2 − u − softplus(−2u)) is the stable form of the Jacobian term.
//   With squash = 1 (SB3's PPO), a = clamp(u, −1, 1) and log π drops the Jacobian term.
//   Bindings: 0 params, 1 actor output [B, 2A], 2 action [B, A], 3 log π [B], 4 ξ [B, A].
// backward (one thread per element), through the reparameterisation:
//   g_u = g_a (1 − a²) + g_logπ · 2a,  dL/dμ = g_u,  dL/d log σ = g_u σ ξ − g_logπ (0 where clamped).
//   Bindings: 0 params, 1 actor output, 2 ξ, 3 a, 4 g_a, 5 g_logπ [B], 6 out [B, 2A].

override WG: u32 = 256u;

struct TgParams {
    batch: u32, dim: u32, in_off: u32, a_off: u32,
    lp_off: u32, xi_off: u32, ga_off: u32, gl_off: u32,
    out_off: u32, seed_lo: u32, seed_hi: u32, stream: u32,
    counter: u32, ls_min: f32, ls_max: f32, squash: u32,
}
@group(0) @binding(0) var<uniform> tp: TgParams;
@group(0) @binding(1) var<storage, read_write> mean_log_std: array<f32>;
@group(0) @binding(2) var<storage, read_write> act_or_xi: array<f32>;
@group(0) @binding(3) var<storage, read_write> logp_or_act: array<f32>;
@group(0) @binding(4) var<storage, read_write> xi_or_ga: array<f32>;
@group(0) @binding(5) var<storage, read_write> g_logp: array<f32>;
@group(0) @binding(6) var<storage, read_write> g_out: array<f32>;

@compute @workgroup_size(WG)
fn sample(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WG;
    if r >= tp.batch { return; }
    let a_dim = tp.dim;
    var lp = 0.0;
    for (var i = 0u; i < a_dim; i++) {
        let mu = mean_log_std[tp.in_off + r * 2u * a_dim + i];
        let log_std = clamp(mean_log_std[tp.in_off + r * 2u * a_dim + a_dim + i], tp.ls_min, tp.ls_max);
        let h = rng_hash(tp.seed_lo, tp.seed_hi, tp.stream, tp.counter + r * a_dim + i);
        let xi = rng_box_muller(h.x, h.y).x;
        let u = mu + exp(log_std) * xi;
        var a = tanh(u);
        var jacobian = 0.0;
        if tp.squash == 1u { a = clamp(u, -1.0, 1.0); } else { jacobian = log1m_tanh_sq(u); }
        act_or_xi[tp.a_off + r * a_dim + i] = a;
        xi_or_ga[tp.xi_off + r * a_dim + i] = xi;
        lp += -0.5 * xi * xi - log_std - 0.9189385332046727 - jacobian;
    }
    logp_or_act[tp.lp_off + r] = lp;
}

// In `backward` the bindings mean: 2 ξ, 3 a, 4 g_a, 5 g_logπ, 6 out.
@compute @workgroup_size(WG)
fn backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = gid.x + gid.y * nwg.x * WG;
    if e >= tp.batch * tp.dim { return; }
    let a_dim = tp.dim;
    let r = e / a_dim;
    let i = e % a_dim;
    let raw_ls = mean_log_std[tp.in_off + r * 2u * a_dim + a_dim + i];
    let xi = act_or_xi[tp.xi_off + e];
    let a = logp_or_act[tp.a_off + e];
    let gl = g_logp[tp.gl_off + r];
    let g_u = xi_or_ga[tp.ga_off + e] * (1.0 - a * a) + gl * 2.0 * a;
    let inside = raw_ls >= tp.ls_min && raw_ls <= tp.ls_max;
    let sigma = exp(clamp(raw_ls, tp.ls_min, tp.ls_max));
    g_out[tp.out_off + r * 2u * a_dim + i] = g_u;
    g_out[tp.out_off + r * 2u * a_dim + a_dim + i] = select(0.0, g_u * sigma * xi - gl, inside);
}
