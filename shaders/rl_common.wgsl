// rl_common.wgsl: the parameter block, bindings and indexing shared by rl.wgsl and ppo.wgsl,
// prepended to each (the backend builds each module as this file followed by the kernels).
// One parameter layout (`RlParams` in src/backend/gpu/kernels.rs) serves every kernel; each
// kernel's comment in its file says which fields and bindings it reads.

override WG: u32 = 256u;

struct RlParams {
    n: u32, cols: u32, filled: u32, flags: u32,
    o0: u32, o1: u32, o2: u32, o3: u32,
    o4: u32, o5: u32, o6: u32, width: u32,
    f0: f32, f1: f32, f2: f32, f3: f32,
    seed_lo: u32, seed_hi: u32, stream: u32, counter: u32,
    dst_cols: u32, dst_col: u32, src_col: u32, _pad: u32,
}
@group(0) @binding(0) var<uniform> q: RlParams;
@group(0) @binding(1) var<storage, read_write> b1: array<f32>;
@group(0) @binding(2) var<storage, read_write> b2: array<f32>;
@group(0) @binding(3) var<storage, read_write> b3: array<f32>;
@group(0) @binding(4) var<storage, read_write> b4: array<f32>;
@group(0) @binding(5) var<storage, read_write> b5: array<f32>;
@group(0) @binding(6) var<storage, read_write> b6: array<f32>;
@group(0) @binding(7) var<storage, read_write> b7: array<f32>;

// The element of a one-dimensional dispatch that spilled from x into y past 65535 groups.
fn idx(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}
