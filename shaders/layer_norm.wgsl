// layer_norm.wgsl: layer normalisation over the rows of z [rows, width] with a fused activation
// (Ba et al. 2016, "Layer Normalization", eq. 4; PyTorch's nn.LayerNorm followed by the activation).
//
// ln_forward (one thread per row r): μ = mean_j z, σ² = mean_j (z − μ)² (biased, as PyTorch),
//   rstd = 1/√(σ² + eps), x̂ = (z − μ)·rstd, y = act(γ ⊙ x̂ + β); stats[r] = (μ, rstd).
//   Bindings: 0 params, 1 z, 2 γβ (γ [width] then β [width]), 3 y, 4 stats [rows, 2].
// ln_backward_dz (one thread per row): with g = dy ⊙ act'(y) and dx̂ = g ⊙ γ,
//   dz = rstd·(dx̂ − mean_j dx̂ − x̂·mean_j(dx̂ ⊙ x̂)).
//   Bindings: 0 params, 1 z, 2 γβ, 3 y, 4 stats, 5 dy, 6 dz.
// ln_backward_params (one thread per column j, rows summed in order): dγ_j = Σ_r g ⊙ x̂,
//   dβ_j = Σ_r g, added to what is there when accumulating.
//   Bindings: 0 params, 1 z, 2 γβ (not read), 3 y, 4 stats, 5 dy, 6 dz (not read), 7 dγ dβ [2·width].
//
// The activations and their derivatives through the output come from activation.wgsl, prepended
// to this file (0 identity, 1 relu, 2 tanh, 3 elu α = 1).

override WG: u32 = 256u;

struct LayerNormParams {
    rows: u32, width: u32, act: u32, accumulate: u32,
    eps: f32, z_off: u32, gb_off: u32, y_off: u32,
    stats_off: u32, dy_off: u32, dz_off: u32, g_off: u32,
}
@group(0) @binding(0) var<uniform> lp: LayerNormParams;
@group(0) @binding(1) var<storage, read_write> ln_z: array<f32>;
@group(0) @binding(2) var<storage, read_write> ln_gb: array<f32>;
@group(0) @binding(3) var<storage, read_write> ln_y: array<f32>;
@group(0) @binding(4) var<storage, read_write> ln_stats: array<f32>;
@group(0) @binding(5) var<storage, read_write> ln_dy: array<f32>;
@group(0) @binding(6) var<storage, read_write> ln_dz: array<f32>;
@group(0) @binding(7) var<storage, read_write> ln_grads: array<f32>;

fn ln_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}


@compute @workgroup_size(WG)
fn ln_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = ln_index(gid, nwg);
    if r >= lp.rows { return; }
    let w = lp.width;
    let z0 = lp.z_off + r * w;
    var s = 0.0;
    for (var j = 0u; j < w; j++) { s += ln_z[z0 + j]; }
    let mean = s / f32(w);
    var v = 0.0;
    for (var j = 0u; j < w; j++) {
        let d = ln_z[z0 + j] - mean;
        v += d * d;
    }
    let rstd = 1.0 / sqrt(v / f32(w) + lp.eps);
    let y0 = lp.y_off + r * w;
    for (var j = 0u; j < w; j++) {
        let xhat = (ln_z[z0 + j] - mean) * rstd;
        let t = ln_gb[lp.gb_off + j] * xhat + ln_gb[lp.gb_off + w + j];
        ln_y[y0 + j] = activate(t, lp.act);
    }
    ln_stats[lp.stats_off + 2u * r] = mean;
    ln_stats[lp.stats_off + 2u * r + 1u] = rstd;
}

@compute @workgroup_size(WG)
fn ln_backward_dz(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = ln_index(gid, nwg);
    if r >= lp.rows { return; }
    let w = lp.width;
    let mean = ln_stats[lp.stats_off + 2u * r];
    let rstd = ln_stats[lp.stats_off + 2u * r + 1u];
    let z0 = lp.z_off + r * w;
    let y0 = lp.y_off + r * w;
    let dy0 = lp.dy_off + r * w;
    // First pass: the row means of dx̂ and dx̂ ⊙ x̂; the second recomputes both terms.
    var a = 0.0;
    var b = 0.0;
    for (var j = 0u; j < w; j++) {
        let d = ln_dy[dy0 + j] * act_grad_from_output(ln_y[y0 + j], lp.act) * ln_gb[lp.gb_off + j];
        a += d;
        b += d * ((ln_z[z0 + j] - mean) * rstd);
    }
    a /= f32(w);
    b /= f32(w);
    let dz0 = lp.dz_off + r * w;
    for (var j = 0u; j < w; j++) {
        let d = ln_dy[dy0 + j] * act_grad_from_output(ln_y[y0 + j], lp.act) * ln_gb[lp.gb_off + j];
        let xhat = (ln_z[z0 + j] - mean) * rstd;
        ln_dz[dz0 + j] = rstd * (d - a - xhat * b);
    }
}

@compute @workgroup_size(WG)
fn ln_backward_params(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = ln_index(gid, nwg);
    if j >= lp.width { return; }
    let w = lp.width;
    var dgamma = 0.0;
    var dbeta = 0.0;
    for (var r = 0u; r < lp.rows; r++) {
        let e = r * w + j;
        let g = ln_dy[lp.dy_off + e] * act_grad_from_output(ln_y[lp.y_off + e], lp.act);
        let xhat = (ln_z[lp.z_off + e] - ln_stats[lp.stats_off + 2u * r]) * ln_stats[lp.stats_off + 2u * r + 1u];
        dgamma += g * xhat;
        dbeta += g;
    }
    let og = lp.g_off + j;
    let ob = lp.g_off + w + j;
    if lp.accumulate != 0u {
        ln_grads[og] += dgamma;
        ln_grads[ob] += dbeta;
    } else {
        ln_grads[og] = dgamma;
        ln_grads[ob] = dbeta;
    }
}
