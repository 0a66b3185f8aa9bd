// activation.wgsl: the activations by code (Activation::code in src/backend/dense.rs) and
// their derivatives written through the output y = act(z), prepended to linear.wgsl and
// layer_norm.wgsl (the backend builds each module as this file followed by the kernels).
//   0 identity (' = 1), 1 relu (' = [y > 0]), 2 tanh (' = 1 − y²),
//   3 elu with α = 1 (' = 1 if y > 0 else y + 1).

fn activate(z: f32, act: u32) -> f32 {
    switch act {
        case 1u: { return max(z, 0.0); }
        case 2u: { return tanh(z); }
        case 3u: { if z > 0.0 { return z; } return exp(z) - 1.0; }
        default: { return z; }
    }
}

fn act_grad_from_output(y: f32, act: u32) -> f32 {
    switch act {
        case 1u: { return select(0.0, 1.0, y > 0.0); }
        case 2u: { return 1.0 - y * y; }
        case 3u: { return select(y + 1.0, 1.0, y > 0.0); }
        default: { return 1.0; }
    }
}
