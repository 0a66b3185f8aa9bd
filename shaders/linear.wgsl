// linear.wgsl: the dense layer, forward and backward.
//
// gemm: C[m, n] = act(Σ_k A[m, k] B[k, n] + bias[n]) (+ C[m, n] when accumulating).
//   Operands are addressed by element offsets and row/column strides, so one kernel computes the
//   forward pass y = act(x Wᵀ + b), dx = dz W and dW = dzᵀ x without transposing anything.
//   Tiled: a 16×16 workgroup computes a 64×64 tile of C, 4×4 outputs per thread, staging
//   16-deep slices of A and B in workgroup memory. Edges are guarded, so any shape works.
//   Bindings: 0 params (uniform, dynamic offset), 1 A, 2 B, 3 C, 4 bias.
//
// act_grad: dz[i] = dy[i] · act'(z[i]), with act' written through the output y = act(z):
//   relu' = [y > 0], tanh' = 1 − y², elu' = 1 if y > 0 else y + 1 (α = 1), identity' = 1.
//   Bindings: 0 params, 1 y, 2 dy (overwritten with dz).
//
// activate and act_grad_from_output come from activation.wgsl, prepended to this file.

struct GemmParams {
    m: u32, n: u32, k: u32,
    // bit 0: add bias; bit 1: accumulate into C; bits 8..15: activation code.
    flags: u32,
    a_off: u32, a_rs: u32, a_cs: u32,
    b_off: u32, b_rs: u32, b_cs: u32,
    c_off: u32, bias_off: u32,
}

@group(0) @binding(0) var<uniform> gp: GemmParams;
@group(0) @binding(1) var<storage, read_write> ga: array<f32>;
@group(0) @binding(2) var<storage, read_write> gb: array<f32>;
@group(0) @binding(3) var<storage, read_write> gc: array<f32>;
@group(0) @binding(4) var<storage, read_write> gbias: array<f32>;

const TILE: u32 = 64u;
const DEPTH: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [DEPTH][TILE]
var<workgroup> tile_b: array<f32, 1024>; // [DEPTH][TILE]


@compute @workgroup_size(16, 16)
fn gemm(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row0 = wg.y * TILE;
    let col0 = wg.x * TILE;
    let tid = lid.y * 16u + lid.x;
    var acc: array<f32, 16>;
    for (var i = 0u; i < 16u; i++) { acc[i] = 0.0; }

    for (var k0 = 0u; k0 < gp.k; k0 += DEPTH) {
        for (var i = 0u; i < 4u; i++) {
            let e = tid + i * 256u;
            // A tile: consecutive threads walk k, which is contiguous for x and dz.
            let am = e / DEPTH;
            let ak = e % DEPTH;
            var av = 0.0;
            if row0 + am < gp.m && k0 + ak < gp.k {
                av = ga[gp.a_off + (row0 + am) * gp.a_rs + (k0 + ak) * gp.a_cs];
            }
            tile_a[ak * TILE + am] = av;
            let bk = e / TILE;
            let bn = e % TILE;
            var bv = 0.0;
            if k0 + bk < gp.k && col0 + bn < gp.n {
                bv = gb[gp.b_off + (k0 + bk) * gp.b_rs + (col0 + bn) * gp.b_cs];
            }
            tile_b[bk * TILE + bn] = bv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < DEPTH; kk++) {
            var a: array<f32, 4>;
            var b: array<f32, 4>;
            for (var r = 0u; r < 4u; r++) { a[r] = tile_a[kk * TILE + lid.y + 16u * r]; }
            for (var c = 0u; c < 4u; c++) { b[c] = tile_b[kk * TILE + lid.x + 16u * c]; }
            for (var r = 0u; r < 4u; r++) {
                for (var c = 0u; c < 4u; c++) {
                    acc[r * 4u + c] = fma(a[r], b[c], acc[r * 4u + c]);
                }
            }
        }
        workgroupBarrier();
    }

    let act = (gp.flags >> 8u) & 255u;
    for (var r = 0u; r < 4u; r++) {
        let row = row0 + lid.y + 16u * r;
        if row >= gp.m { continue; }
        for (var c = 0u; c < 4u; c++) {
            let col = col0 + lid.x + 16u * c;
            if col >= gp.n { continue; }
            let ci = gp.c_off + row * gp.n + col;
            var z = acc[r * 4u + c];
            if (gp.flags & 1u) != 0u { z += gbias[gp.bias_off + col]; }
            z = activate(z, act);
            if (gp.flags & 2u) != 0u { z += gc[ci]; }
            gc[ci] = z;
        }
    }
}

struct ActGradParams {
    n: u32, act: u32, y_off: u32, dy_off: u32,
}

@group(0) @binding(0) var<uniform> agp: ActGradParams;
@group(0) @binding(1) var<storage, read_write> ag_y: array<f32>;
@group(0) @binding(2) var<storage, read_write> ag_dy: array<f32>;

override WG: u32 = 256u;

@compute @workgroup_size(WG)
fn act_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= agp.n { return; }
    ag_dy[agp.dy_off + i] *= act_grad_from_output(ag_y[agp.y_off + i], agp.act);
}
