// reduce.wgsl: reductions.
//
// column_sums: out[c] = scale · Σ_r x[r, c] (+ out[c] when accumulating), for db = Σ_b dz[b, :]
//   and for means. A 16×16 workgroup owns 16 columns; its 16 row lanes stride over the rows and
//   meet in workgroup memory. Bindings: 0 params, 1 x, 2 out.
// sumsq_partial: partial[w] = Σ over workgroup w's 2048-element chunk of x_i² (mode 0) or
//   (x_i − y_i)² (mode 1). Bindings: 0 params, 1 x, 2 y, 3 partial.
// sum_final: out[0] = scale · Σ_w partial[w], by one workgroup. Bindings: 0 params, 1 partial, 2 out.
//   Together they give the global gradient norm ‖g‖² and the MSE loss in two dispatches.

struct ColParams {
    rows: u32, cols: u32, x_off: u32, out_off: u32,
    scale: f32, accumulate: u32,
}
@group(0) @binding(0) var<uniform> cp: ColParams;
@group(0) @binding(1) var<storage, read_write> cs_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> cs_out: array<f32>;

var<workgroup> col_part: array<f32, 256>;

@compute @workgroup_size(16, 16)
fn column_sums(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col = wg.x * 16u + lid.x;
    var s = 0.0;
    if col < cp.cols {
        for (var r = lid.y; r < cp.rows; r += 16u) {
            s += cs_x[cp.x_off + r * cp.cols + col];
        }
    }
    col_part[lid.y * 16u + lid.x] = s;
    workgroupBarrier();
    for (var stride = 8u; stride > 0u; stride >>= 1u) {
        if lid.y < stride {
            col_part[lid.y * 16u + lid.x] += col_part[(lid.y + stride) * 16u + lid.x];
        }
        workgroupBarrier();
    }
    if lid.y == 0u && col < cp.cols {
        let v = cp.scale * col_part[lid.x];
        let o = cp.out_off + col;
        cs_out[o] = select(v, cs_out[o] + v, cp.accumulate != 0u);
    }
}

struct SumSqParams {
    n: u32, x_off: u32, y_off: u32, mode: u32,
}
@group(0) @binding(0) var<uniform> sp: SumSqParams;
@group(0) @binding(1) var<storage, read_write> ss_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> ss_y: array<f32>;
@group(0) @binding(3) var<storage, read_write> ss_partial: array<f32>;

const CHUNK: u32 = 2048u;
var<workgroup> red: array<f32, 256>;

fn tree_sum(lid: u32) {
    for (var stride = 128u; stride > 0u; stride >>= 1u) {
        if lid < stride { red[lid] += red[lid + stride]; }
        workgroupBarrier();
    }
}

@compute @workgroup_size(256)
fn sumsq_partial(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let w = wg.x + wg.y * nwg.x;
    let start = w * CHUNK;
    var s = 0.0;
    for (var j = lid; j < CHUNK; j += 256u) {
        let i = start + j;
        if i < sp.n {
            var d = ss_x[sp.x_off + i];
            if sp.mode == 1u { d -= ss_y[sp.y_off + i]; }
            s += d * d;
        }
    }
    red[lid] = s;
    workgroupBarrier();
    tree_sum(lid);
    if lid == 0u { ss_partial[w] = red[0]; }
}

struct FinalParams {
    count: u32, out_off: u32, scale: f32, _pad: u32,
}
@group(0) @binding(0) var<uniform> fp: FinalParams;
@group(0) @binding(1) var<storage, read_write> fin_partial: array<f32>;
@group(0) @binding(2) var<storage, read_write> fin_out: array<f32>;

@compute @workgroup_size(256)
fn sum_final(@builtin(local_invocation_index) lid: u32) {
    var s = 0.0;
    for (var i = lid; i < fp.count; i += 256u) { s += fin_partial[i]; }
    red[lid] = s;
    workgroupBarrier();
    tree_sum(lid);
    if lid == 0u { fin_out[fp.out_off] = fp.scale * red[0]; }
}
