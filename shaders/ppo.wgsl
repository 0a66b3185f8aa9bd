// ppo.wgsl: PPO's rollout bookkeeping and losses on the device (src/algo/ppo.rs), so that with an
// env resident on the GPU nothing is read back per step. The per-row maths is that of
// `backend::ppo_math` on the CPU, in the same order. Prepended with rl_common.wgsl (the
// parameter block and bindings) and squash.wgsl (log1m_tanh_sq); storage b1..b6 as each kernel's comment lists.
//
// gather_index: dst[r, :] = src[idx_r, :], idx_r the u32 bits of idx[r] (a minibatch drawn
//   without replacement). n = rows·cols, filled = source rows. b1 idx, b2 src, b3 dst.
// standardize: x ← (x − mean) / (std + 1e-8) in place, one workgroup. n = len. b1 x.
// gae: one thread per env, backward over T = filled steps (Schulman et al. 2016, eq. 16).
//   f0 γ, f1 λ. b1 r, b2 V, b3 done, b4 V_T, b5 Â, b6 R = Â + V.
// policy_loss: one thread per row: the clipped surrogate of the tanh-Gaussian policy and its
//   gradient (Schulman et al. 2017, eq. 7). cols = A, f0 ε, f1 c_ent. b1 heads, b2 old heads,
//   b3 ξ, b4 Â, b5 grad, b6 stats (loss, KL, clipped).
// value_loss: ½(V − R)², flags bit 0 the PPO2 clip of V around V_old by f0; f1 the coefficient.
//   b1 V, b2 R, b3 V_old, b4 grad, b5 loss.
// bootstrap: r + γV(s_final) where truncated and not terminated; done = terminated ∨ truncated.
//   f0 γ. b1 r, b2 terminated, b3 truncated, b4 V(s_final), b5 out r, b6 out done.
// moments_update: one workgroup per column j: the batch mean and variance of x[:, j], merged
//   into state = [count, mean (cols), var (cols)] by Chan et al.'s update; moments_count then
//   adds the rows to the count (a second dispatch, since every column reads the old count).
//   n = rows. b1 x, b2 state.
// normalize_rows: y = clamp((x − mean)/√(var + 1e-8), ±f0). b1 state, b2 x, b3 y.
// kl_adapt: on lr[0] from kl[0], f0 the target. With f3 = 0, RSL-RL's rule (Rudin et al. 2022):
//   ÷1.5 above 2·f0, ×1.5 below f0/2, within f1..f2. With f3 = 1, SB3's early stop (its
//   `target_kl`): lr ← 0 above 1.5·f0, which Adam reads as "skip". b1 kl, b2 lr.
// gSDE (Raffin et al. 2022; SB3's StateDependentNoiseDistribution): n rows, cols = A,
//   filled = latent H, f0 = SB3's ε in σ_d(s)² = Σ_i f_i² e^{2 L_id} + ε. b1 features f [n, H],
//   b2 log σ matrix L [H, A].
//   sde_log_std: one thread per (row, d): heads[r, A + d] = ½ ln σ_d(s)². b3 heads [n, 2A].
//   sde_sample: one thread per (row, d): ε = Σ_i f_i e^{L_id} Z_{r,i,d}, action = tanh(μ + ε)
//     (clamp(μ + ε, −1, 1) where f1 = 1, SB3's PPO),
//     ξ = ε / exp(clamp(log σ, −20, 2)). b3 Z [n, H, A], b4 heads, b5 action, b6 ξ.
//   sde_log_std_grad: one thread per (i, d): dL/dL_id = Σ_r g[r, A + d] f_ri² e^{2 L_id} / σ_rd².
//     b3 heads, b4 grad heads [n, 2A], b5 dL/dL [H, A]. sde_zero_log_std then zeroes
//     g[r, A + d] (the features are detached), one thread per (row, d), same bindings.
// gSDE's squashed policy (SAC with use_sde; Haarnoja et al. 2018, Appendix C, with SB3's
//   state-dependent σ): n rows, cols = A, log σ clamped to [−20, 2] as sde_sample clamps it.
//   sde_tanh_log_prob: one thread per row: log π = Σ_d (−ξ²/2 − log σ − ½ log 2π − log(1 −
//     tanh²u)), u = μ + σξ, the tanh term as 2(log 2 − u − softplus(−2u)). b1 heads [n, 2A],
//     b2 ξ [n, A], b3 log π [n].
//   sde_tanh_backward: one thread per (row, d), with a = tanh u, g_a = dL/da, g_l = dL/dlog π:
//     dL/dμ = g_a(1 − a²) + 2a g_l, ∂L/∂log σ = g_l(ξ² − 1) (0 where the clamp is active),
//     dL/dε = dL/dμ − g_l ξ/σ. b1 heads, b2 ξ, b3 dL/da [n, A], b4 dL/dlog π [n], b5 d heads
//     [n, 2A], b6 dL/dε [n, A].
//   sde_noise_grad: one thread per (i, d): dL/dL_id += e^{L_id} Σ_r dL/dε_rd f_ri Z_rid.
//     b1 f, b2 L, b3 Z [n, H, A], b4 dL/dε [n, A], b5 dL/dL [H, A].

const HALF_LOG_2PI: f32 = 0.9189385;

@compute @workgroup_size(WG)
fn gather_index(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    if e >= q.n { return; }
    let r = e / q.cols;
    let c = e % q.cols;
    // Rows are host-made; one past the end would read another view's data, so it reads row 0.
    var row = bitcast<u32>(b1[q.o0 + r]);
    if row >= q.filled { row = 0u; }
    b3[q.o2 + e] = b2[q.o1 + row * q.cols + c];
}

const RED: u32 = 256u;
var<workgroup> partial: array<f32, RED>;

// The tree sum of `partial`, left in partial[0]; every thread must call it.
fn reduce_partial(t: u32) {
    for (var s = RED / 2u; s > 0u; s = s / 2u) {
        workgroupBarrier();
        if t < s { partial[t] += partial[t + s]; }
    }
    workgroupBarrier();
}

@compute @workgroup_size(RED)
fn standardize(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    let n = q.n;
    var s = 0.0;
    for (var i = t; i < n; i += RED) { s += b1[q.o0 + i]; }
    partial[t] = s;
    reduce_partial(t);
    let mean = partial[0] / f32(n);
    workgroupBarrier();
    var v = 0.0;
    for (var i = t; i < n; i += RED) {
        let d = b1[q.o0 + i] - mean;
        v += d * d;
    }
    partial[t] = v;
    reduce_partial(t);
    let inv = 1.0 / (sqrt(partial[0] / f32(n)) + 1e-8);
    for (var i = t; i < n; i += RED) { b1[q.o0 + i] = (b1[q.o0 + i] - mean) * inv; }
}

@compute @workgroup_size(WG)
fn gae(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let n = q.n;
    if e >= n { return; }
    var next_adv = 0.0;
    for (var k = 0u; k < q.filled; k++) {
        let t = q.filled - 1u - k;
        let i = t * n + e;
        var next_v = b4[q.o3 + e];
        if t + 1u < q.filled { next_v = b2[q.o1 + i + n]; }
        let live = 1.0 - b3[q.o2 + i];
        let delta = b1[q.o0 + i] + q.f0 * live * next_v - b2[q.o1 + i];
        next_adv = delta + q.f0 * q.f1 * live * next_adv;
        b5[q.o4 + i] = next_adv;
        b6[q.o5 + i] = next_adv + b2[q.o1 + i];
    }
}

@compute @workgroup_size(WG)
fn policy_loss(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = idx(gid, nwg);
    if j >= q.n { return; }
    let a = q.cols;
    let h = q.o0 + j * 2u * a;
    let o = q.o1 + j * 2u * a;
    let x = q.o2 + j * a;
    var logp = 0.0;
    var logp_old = 0.0;
    var kl = 0.0;
    for (var d = 0u; d < a; d++) {
        let mu = b1[h + d];
        let ls = clamp(b1[h + a + d], -20.0, 2.0);
        let mu0 = b2[o + d];
        let ls0 = clamp(b2[o + a + d], -20.0, 2.0);
        let xi = b3[x + d];
        let z = (mu0 + exp(ls0) * xi - mu) / exp(ls);
        logp += -0.5 * z * z - ls - HALF_LOG_2PI;
        logp_old += -0.5 * xi * xi - ls0 - HALF_LOG_2PI;
        let dm = mu0 - mu;
        kl += ls - ls0 + (exp(2.0 * ls0) + dm * dm) / (2.0 * exp(2.0 * ls)) - 0.5;
    }
    let adv = b4[q.o3 + j];
    let ratio = exp(logp - logp_old);
    let unclipped = ratio * adv;
    let clipped = clamp(ratio, 1.0 - q.f0, 1.0 + q.f0) * adv;
    let rows = f32(q.n);
    let g_logp = select(0.0, -adv * ratio / rows, unclipped <= clipped);
    let g = q.o4 + j * 2u * a;
    for (var d = 0u; d < a; d++) {
        let mu = b1[h + d];
        let raw_ls = b1[h + a + d];
        let ls = clamp(raw_ls, -20.0, 2.0);
        let mu0 = b2[o + d];
        let ls0 = clamp(b2[o + a + d], -20.0, 2.0);
        let sigma = exp(ls);
        let z = (mu0 + exp(ls0) * b3[x + d] - mu) / sigma;
        b5[g + d] = g_logp * z / sigma;
        let inside = raw_ls >= -20.0 && raw_ls <= 2.0;
        b5[g + a + d] = select(0.0, g_logp * (z * z - 1.0) - q.f1 / rows, inside);
    }
    let s = q.o5 + 3u * j;
    b6[s] = -min(unclipped, clipped);
    b6[s + 1u] = kl;
    b6[s + 2u] = select(0.0, 1.0, unclipped > clipped);
}

@compute @workgroup_size(WG)
fn value_loss(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    let v = b1[q.o0 + i];
    let ret = b2[q.o1 + i];
    let d = v - ret;
    var loss = 0.5 * d * d;
    var g = d;
    if (q.flags & 1u) != 0u {
        let v_old = b3[q.o2 + i];
        let dv = v - v_old;
        let dc = v_old + clamp(dv, -q.f0, q.f0) - ret;
        if 0.5 * dc * dc > loss {
            loss = 0.5 * dc * dc;
            g = select(0.0, dc, abs(dv) < q.f0);
        }
    }
    b4[q.o3 + i] = q.f1 * g / f32(q.n);
    b5[q.o4 + i] = loss;
}

@compute @workgroup_size(WG)
fn bootstrap(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    let te = b2[q.o1 + i] != 0.0;
    let tu = b3[q.o2 + i] != 0.0;
    let r = b1[q.o0 + i];
    b5[q.o4 + i] = select(r, r + q.f0 * b4[q.o3 + i], tu && !te);
    b6[q.o5 + i] = select(0.0, 1.0, te || tu);
}

@compute @workgroup_size(RED)
fn moments_update(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let t = lid.x;
    let j = wid.x;
    let rows = q.n;
    let cols = q.cols;
    let nb = f32(rows);
    var s = 0.0;
    for (var r = t; r < rows; r += RED) { s += b1[q.o0 + r * cols + j]; }
    partial[t] = s;
    reduce_partial(t);
    let bmean = partial[0] / nb;
    workgroupBarrier();
    var v = 0.0;
    for (var r = t; r < rows; r += RED) {
        let d = b1[q.o0 + r * cols + j] - bmean;
        v += d * d;
    }
    partial[t] = v;
    reduce_partial(t);
    if t == 0u {
        let bvar = partial[0] / nb;
        let count = b2[q.o1];
        let total = count + nb;
        let mean = b2[q.o1 + 1u + j];
        let delta = bmean - mean;
        let m2 = b2[q.o1 + 1u + cols + j] * count + bvar * nb + delta * delta * count * nb / total;
        b2[q.o1 + 1u + j] = mean + delta * nb / total;
        b2[q.o1 + 1u + cols + j] = m2 / total;
    }
}

@compute @workgroup_size(1)
fn moments_count() {
    b2[q.o1] += f32(q.n);
}

@compute @workgroup_size(WG)
fn normalize_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    let j = i % q.cols;
    let mean = b1[q.o0 + 1u + j];
    let var_ = b1[q.o0 + 1u + q.cols + j];
    b3[q.o2 + i] = clamp((b2[q.o1 + i] - mean) / sqrt(var_ + 1e-8), -q.f0, q.f0);
}

@compute @workgroup_size(1)
fn kl_adapt() {
    let kl = b1[q.o0];
    let lr = b2[q.o1];
    if q.f3 != 0.0 {
        if kl > 1.5 * q.f0 { b2[q.o1] = 0.0; }
        return;
    }
    if kl > 2.0 * q.f0 {
        b2[q.o1] = max(lr / 1.5, q.f1);
    } else if kl < q.f0 / 2.0 && kl > 0.0 {
        b2[q.o1] = min(lr * 1.5, q.f2);
    }
}

@compute @workgroup_size(WG)
fn sde_log_std(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    if e >= q.n * a { return; }
    let r = e / a;
    let d = e % a;
    let h = q.filled;
    var v = 0.0;
    for (var i = 0u; i < h; i++) {
        let f = b1[q.o0 + r * h + i];
        v += f * f * exp(2.0 * b2[q.o1 + i * a + d]);
    }
    b3[q.o2 + r * 2u * a + a + d] = 0.5 * log(v + q.f0);
}

@compute @workgroup_size(WG)
fn sde_sample(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    if e >= q.n * a { return; }
    let r = e / a;
    let d = e % a;
    let h = q.filled;
    var eps = 0.0;
    for (var i = 0u; i < h; i++) {
        eps += b1[q.o0 + r * h + i] * exp(b2[q.o1 + i * a + d]) * b3[q.o2 + (r * h + i) * a + d];
    }
    let mu = b4[q.o3 + r * 2u * a + d];
    let sigma = exp(clamp(b4[q.o3 + r * 2u * a + a + d], -20.0, 2.0));
    if q.f1 != 0.0 {
        b5[q.o4 + r * a + d] = clamp(mu + eps, -1.0, 1.0);
    } else {
        b5[q.o4 + r * a + d] = tanh(mu + eps);
    }
    b6[q.o5 + r * a + d] = eps / sigma;
}

@compute @workgroup_size(WG)
fn sde_log_std_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    let h = q.filled;
    if e >= h * a { return; }
    let i = e / a;
    let d = e % a;
    let w = exp(2.0 * b2[q.o1 + e]);
    var g = 0.0;
    for (var r = 0u; r < q.n; r++) {
        let f = b1[q.o0 + r * h + i];
        let k = r * 2u * a + a + d;
        g += b4[q.o3 + k] / exp(2.0 * b3[q.o2 + k]) * f * f * w;
    }
    b5[q.o4 + e] = g;
}

@compute @workgroup_size(WG)
fn sde_zero_log_std(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    if e >= q.n * a { return; }
    b4[q.o3 + (e / a) * 2u * a + a + e % a] = 0.0;
}

@compute @workgroup_size(WG)
fn sde_tanh_log_prob(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = idx(gid, nwg);
    if r >= q.n { return; }
    let a = q.cols;
    var logp = 0.0;
    for (var d = 0u; d < a; d++) {
        let ls = clamp(b1[q.o0 + r * 2u * a + a + d], -20.0, 2.0);
        let xi = b2[q.o1 + r * a + d];
        let u = b1[q.o0 + r * 2u * a + d] + exp(ls) * xi;
        logp += -0.5 * xi * xi - ls - HALF_LOG_2PI - log1m_tanh_sq(u);
    }
    b3[q.o2 + r] = logp;
}

@compute @workgroup_size(WG)
fn sde_tanh_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    if e >= q.n * a { return; }
    let r = e / a;
    let d = e % a;
    let mu = b1[q.o0 + r * 2u * a + d];
    let raw_ls = b1[q.o0 + r * 2u * a + a + d];
    let sigma = exp(clamp(raw_ls, -20.0, 2.0));
    let xi = b2[q.o1 + e];
    let act = tanh(mu + sigma * xi);
    let gl = b4[q.o3 + r];
    let g_mu = b3[q.o2 + e] * (1.0 - act * act) + 2.0 * act * gl;
    var g_ls = 0.0;
    if raw_ls >= -20.0 && raw_ls <= 2.0 { g_ls = gl * (xi * xi - 1.0); }
    b5[q.o4 + r * 2u * a + d] = g_mu;
    b5[q.o4 + r * 2u * a + a + d] = g_ls;
    b6[q.o5 + e] = g_mu - gl * xi / sigma;
}

@compute @workgroup_size(WG)
fn sde_noise_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    let a = q.cols;
    let h = q.filled;
    if e >= h * a { return; }
    let i = e / a;
    let d = e % a;
    var g = 0.0;
    for (var r = 0u; r < q.n; r++) {
        g += b4[q.o3 + r * a + d] * b1[q.o0 + r * h + i] * b3[q.o2 + (r * h + i) * a + d];
    }
    b5[q.o4 + e] += exp(b2[q.o1 + e]) * g;
}
