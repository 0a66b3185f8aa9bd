// squash.wgsl: the tanh squash's Jacobian term, shared by tanh_gaussian.wgsl (SAC's sampled
// policy) and ppo.wgsl (SAC's gSDE policy), prepended to each. No bindings.
//
//   log(1 − tanh²u) = 2(log 2 − u − softplus(−2u)),  softplus(x) = max(x, 0) + log(1 + e^−|x|)
//
// the stable form of the term (Haarnoja et al. 2018, Appendix C): it neither rounds 1 − tanh²u
// to 0 for large |u| nor overflows e^x. `tanh_gaussian_math::log1m_tanh_sq` is its CPU twin.

fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}

fn log1m_tanh_sq(u: f32) -> f32 {
    return 2.0 * (0.6931471805599453 - u - softplus(-2.0 * u));
}
