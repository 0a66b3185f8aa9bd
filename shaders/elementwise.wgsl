// elementwise.wgsl: the small pieces between layers. Prepended with rng.wgsl.
//
// mse_grad: g_i = k (p_i − t_i) with k = 2·scale/n, the gradient of scale·mean((p − t)²); the loss
//   itself comes from reduce.wgsl's sumsq_partial in difference mode. Bindings: 0 params, 1 p, 2 t, 3 g.
// clamp: x_i ← min(max(x_i, lo), hi). Bindings: 0 params, 1 x.
// fill: x_i ← value. Bindings: 0 params, 1 x.
// copy: d_i ← s_i (also within one buffer, which copy_buffer_to_buffer forbids). Bindings: 0, 1 s, 2 d.
// normal_fill: x_i ← scale · ξ_i, ξ_i lane 0 of Box–Muller on rng_hash(seed, stream, counter + i).
// hash_fill: x_i ← bitcast<f32>(rng_hash(seed, stream, counter + i/4)[i % 4]), for bit-exact
//   parity tests of the generator. Bindings: 0 params, 1 x.

override WG: u32 = 256u;

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

struct MseParams { n: u32, p_off: u32, t_off: u32, g_off: u32, k: f32, }
@group(0) @binding(0) var<uniform> mp: MseParams;
@group(0) @binding(1) var<storage, read_write> pred: array<f32>;
@group(0) @binding(2) var<storage, read_write> targ: array<f32>;
@group(0) @binding(3) var<storage, read_write> mse_g: array<f32>;

@compute @workgroup_size(WG)
fn mse_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= mp.n { return; }
    mse_g[mp.g_off + i] = mp.k * (pred[mp.p_off + i] - targ[mp.t_off + i]);
}

struct MapParams {
    n: u32, off: u32, a: f32, b: f32,
    seed_lo: u32, seed_hi: u32, stream: u32, counter: u32,
}
@group(0) @binding(0) var<uniform> map_p: MapParams;
@group(0) @binding(1) var<storage, read_write> xs: array<f32>;
@group(0) @binding(2) var<storage, read_write> ys: array<f32>;

@compute @workgroup_size(WG)
fn clamp_values(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= map_p.n { return; }
    xs[map_p.off + i] = min(max(xs[map_p.off + i], map_p.a), map_p.b);
}

@compute @workgroup_size(WG)
fn fill(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= map_p.n { return; }
    xs[map_p.off + i] = map_p.a;
}

// copy: `a` carries the destination offset as bits.
@compute @workgroup_size(WG)
fn copy(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= map_p.n { return; }
    ys[bitcast<u32>(map_p.a) + i] = xs[map_p.off + i];
}

@compute @workgroup_size(WG)
fn normal_fill(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= map_p.n { return; }
    let h = rng_hash(map_p.seed_lo, map_p.seed_hi, map_p.stream, map_p.counter + i);
    xs[map_p.off + i] = map_p.a * rng_box_muller(h.x, h.y).x;
}

@compute @workgroup_size(WG)
fn hash_fill(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= map_p.n { return; }
    let h = rng_hash(map_p.seed_lo, map_p.seed_hi, map_p.stream, map_p.counter + i / 4u);
    xs[map_p.off + i] = bitcast<f32>(h[i % 4u]);
}
