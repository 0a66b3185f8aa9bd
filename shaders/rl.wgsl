// rl.wgsl: the small fused pieces of the off-policy updates. Prepended with rng.wgsl and
// rl_common.wgsl (the parameter block and bindings b1..b7). All kernels are one thread per
// element (or per row), bindings 0 params, then storage.
//
// gather_rows: dst[r, :] = src[idx_r, :], idx_r = (hash(seed, stream, counter + r).x · filled) >> 32,
//   i.e. uniform replay sampling with replacement (multiply-shift, as `rng::Stream::below`);
//   the 64-bit product is formed from 16-bit halves since WGSL has no u64. Bindings: 1 src, 2 dst.
// copy_cols: dst[r, dc + j] = src[r, sc + j] for j < width: concatenating [s, a] and splitting
//   ∇[s,a]Q; flags bit 0 adds into dst instead. Bindings: 1 src, 2 dst.
// bellman: y = r + γ (1 − d) (min(Q1', Q2') − α log π'), α = exp(log α) (Haarnoja et al. 2018,
//   eq. 3 with the clipped double-Q of Fujimoto et al. 2018, eq. 10); the min, the entropy term and
//   α each switch off through flags. d is `terminated` only: truncation still bootstraps.
//   Bindings: 1 r, 2 d, 3 Q1', 4 Q2', 5 log π', 6 log α, 7 y.
// min_q_grad: g1 = s·[Q1 ≤ Q2], g2 = s·[Q1 > Q2], the gradient of s·min(Q1, Q2).
//   Bindings: 1 Q1, 2 Q2, 3 g1, 4 g2.
// floor_grad: g = s·[x > floor], the gradient of s·max(x, floor): Cal-QL's push-down of Q(s, ã),
//   which stops at a reference value (Nakamoto et al. 2023, eq. 5). Bindings: 1 x, 2 floor, 3 g.
// affine: y = a·x + b. Bindings: 1 x, 2 y.
// add_noise: x = clamp(x + clamp(σξ, −c, c), lo, hi), ξ from rng_hash(seed, stream, counter + i):
//   exploration noise, and TD3's target smoothing (Fujimoto et al. 2018, eq. 14). Bindings: 1 x.
// fill_exp: y_i = s · exp(x[0]) (α/B for the SAC actor's ∂L/∂log π). Bindings: 1 x, 2 y.
// scalar_stats: acc += (1, √x, x) for the sum of squares x = src[0]: count, Σ‖g‖ and Σ‖g‖², the
//   gradient-norm mean and variance over a log interval without a read-back per step.
//   Bindings: 1 src, 2 acc.


// (x · n) >> 32 without 64-bit integers.
fn mul_hi(x: u32, n: u32) -> u32 {
    let xl = x & 0xFFFFu; let xh = x >> 16u;
    let nl = n & 0xFFFFu; let nh = n >> 16u;
    let ll = xl * nl;
    let lh = xl * nh;
    let hl = xh * nl;
    let hh = xh * nh;
    let mid = (ll >> 16u) + (lh & 0xFFFFu) + (hl & 0xFFFFu);
    return hh + (lh >> 16u) + (hl >> 16u) + (mid >> 16u);
}

// n = rows·cols; o0 src offset, o1 dst offset.
@compute @workgroup_size(WG)
fn gather_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    if e >= q.n { return; }
    let r = e / q.cols;
    let c = e % q.cols;
    let h = rng_hash(q.seed_lo, q.seed_hi, q.stream, q.counter + r);
    let row = mul_hi(h.x, q.filled);
    b2[q.o1 + e] = b1[q.o0 + row * q.cols + c];
}

// n = rows·width; o0 src offset (row stride cols), o1 dst offset (row stride dst_cols).
@compute @workgroup_size(WG)
fn copy_cols(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = idx(gid, nwg);
    if e >= q.n { return; }
    let r = e / q.width;
    let j = e % q.width;
    let d = q.o1 + r * q.dst_cols + q.dst_col + j;
    let v = b1[q.o0 + r * q.cols + q.src_col + j];
    b2[d] = select(v, b2[d] + v, (q.flags & 1u) != 0u);
}

// flags: bit 0 twin (use Q2'), bit 1 entropy term (use log π' and log α). f0 = γ.
@compute @workgroup_size(WG)
fn bellman(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    var next = b3[q.o2 + i];
    if (q.flags & 1u) != 0u { next = min(next, b4[q.o3 + i]); }
    if (q.flags & 2u) != 0u { next -= exp(b6[q.o5]) * b5[q.o4 + i]; }
    b7[q.o6 + i] = b1[q.o0 + i] + q.f0 * (1.0 - b2[q.o1 + i]) * next;
}

// f0 = s; flags bit 0: twin (else g1 = s everywhere).
@compute @workgroup_size(WG)
fn min_q_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    if (q.flags & 1u) == 0u {
        b3[q.o2 + i] = q.f0;
        return;
    }
    let first = b1[q.o0 + i] <= b2[q.o1 + i];
    b3[q.o2 + i] = select(0.0, q.f0, first);
    b4[q.o3 + i] = select(q.f0, 0.0, first);
}

// f0 = s.
@compute @workgroup_size(WG)
fn floor_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    b3[q.o2 + i] = select(0.0, q.f0, b1[q.o0 + i] > b2[q.o1 + i]);
}

// f0 = a, f1 = b.
@compute @workgroup_size(WG)
fn affine(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    b2[q.o1 + i] = q.f0 * b1[q.o0 + i] + q.f1;
}

// f0 = σ, f1 = c (noise clip), f2 = lo, f3 = hi.
@compute @workgroup_size(WG)
fn add_noise(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    let h = rng_hash(q.seed_lo, q.seed_hi, q.stream, q.counter + i);
    let eps = clamp(q.f0 * rng_box_muller(h.x, h.y).x, -q.f1, q.f1);
    b1[q.o0 + i] = clamp(b1[q.o0 + i] + eps, q.f2, q.f3);
}

// f0 = s.
@compute @workgroup_size(WG)
fn fill_exp(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = idx(gid, nwg);
    if i >= q.n { return; }
    b2[q.o1 + i] = q.f0 * exp(b1[q.o0]);
}

@compute @workgroup_size(1)
fn scalar_stats() {
    let x = b1[q.o0];
    b2[q.o1] += 1.0;
    b2[q.o1 + 1u] += sqrt(x);
    b2[q.o1 + 2u] += x;
}
