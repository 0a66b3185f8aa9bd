// rng.wgsl: the project's counter-based generator, prepended to every shader that draws numbers.
// No bindings. `hash(seed_lo, seed_hi, stream, counter)` is pcg4d from Jarzynski & Olano,
// "Hash Functions for GPU Rendering", JCGT 9(3), 2020, and must stay bit-identical to
// `src/rng.rs` (tests/gpu_parity.rs checks every bit of a batch of keys).

fn pcg4d_mix(v: vec4<u32>) -> vec4<u32> {
    var w = v;
    w.x = w.x + w.y * w.w;
    w.y = w.y + w.z * w.x;
    w.z = w.z + w.x * w.y;
    w.w = w.w + w.y * w.z;
    return w;
}

fn rng_hash(seed_lo: u32, seed_hi: u32, stream: u32, counter: u32) -> vec4<u32> {
    var v = vec4<u32>(seed_lo, seed_hi, stream, counter) * 1664525u + 1013904223u;
    v = pcg4d_mix(v);
    v = v ^ (v >> vec4<u32>(16u));
    return pcg4d_mix(v);
}

// [0, 1) with 24 bits, exactly representable in f32.
fn rng_unit(x: u32) -> f32 {
    return f32(x >> 8u) * (1.0 / 16777216.0);
}

// (0, 1], safe for log.
fn rng_unit_open(x: u32) -> f32 {
    return f32((x >> 8u) + 1u) * (1.0 / 16777216.0);
}

// Box–Muller on two lanes: two independent standard normals.
fn rng_box_muller(a: u32, b: u32) -> vec2<f32> {
    let r = sqrt(-2.0 * log(rng_unit_open(a)));
    let t = 6.283185307179586 * rng_unit(b);
    return vec2<f32>(r * cos(t), r * sin(t));
}
