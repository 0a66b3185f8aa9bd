//! The vectorised elementwise loops of the activations, and the polynomial `exp` and `tanh`
//! they use.

use crate::backend::Activation;

/// `dz ← dz ⊙ act'(z)`, with act' written through the output y (see `Activation`).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn act_grad(act: Activation, dz: &mut [f32], y: &[f32]) {
    use Activation::*;
    let it = dz.iter_mut().zip(y);
    match act {
        Identity => {}
        Relu => it.for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 }),
        Tanh => it.for_each(|(g, &y)| *g *= 1.0 - y * y),
        Elu => it.for_each(|(g, &y)| *g *= if y > 0.0 { 1.0 } else { y + 1.0 }),
    }
}

/// `row ← act(row + bias)` for every row of `rows`. The match sits outside the loop and the
/// transcendental functions are the polynomial ones below, so each arm vectorises: libm's
/// `tanhf` took over 60% of a PPO update's time.
///
/// The elementwise loops (this one, [`act_grad`], [`adam_loop`]) are compiled three times, for
/// baseline x86-64, AVX2 + FMA and AVX-512, and the widest the CPU has is chosen at run time
/// (`multiversion`): built for baseline x86-64 alone they ran 4 floats wide, and the tanh layers
/// took 38% of a PPO run. Rust never fuses a multiply and an add by itself, and each IEEE
/// operation (the explicit `mul_add` included) rounds the same at every width, so every version
/// computes the same bits.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn activate_bias(act: Activation, rows: &mut [f32], bias: &[f32]) {
    use Activation::*;
    for row in rows.chunks_exact_mut(bias.len()) {
        let it = row.iter_mut().zip(bias);
        match act {
            Identity => it.for_each(|(v, b)| *v += b),
            Relu => it.for_each(|(v, b)| *v = (*v + b).max(0.0)),
            Tanh => it.for_each(|(v, b)| *v = fast_tanh(*v + b)),
            Elu => it.for_each(|(v, b)| {
                let z = *v + b;
                *v = if z > 0.0 { z } else { fast_exp(z) - 1.0 }
            }),
        }
    }
}

/// e^y for f32 by range reduction y = k·ln 2 + r, |r| ≤ ln 2 / 2, and a degree-7 Taylor
/// polynomial for e^r (truncation error below 1e-8 relative), so the result is within a few
/// ulps of `f32::exp`. Written without calls so that it vectorises.
#[inline(always)]
pub(crate) fn fast_exp(y: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in two so that k·LN2_HI is exact for the k that occur.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding and subtracting 1.5·2²³ rounds to the nearest integer without a libm call.
    const ROUND: f32 = 12_582_912.0;
    let y = y.clamp(-87.0, 88.0);
    let k = (y * LOG2E + ROUND) - ROUND;
    let r = (y - k * LN2_HI) - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // SAFETY: the clamp bounds k to [−126, 127], so the unsaturated conversion is exact; the
    // saturating `as` cast would keep this loop from vectorising.
    let k = unsafe { k.to_int_unchecked::<i32>() };
    f32::from_bits(((k + 127) << 23) as u32) * p
}

/// tanh x as x·P(x²)/Q(x²), P of degree 6 and Q of degree 3 in x², for |x| < 9 (beyond, tanh
/// rounds to ±1 in f32). `scripts/fit_tanh.py` fitted the coefficients by iteratively
/// reweighted least squares on the relative error: 1.5e-7 in f64, 3.8e-7 (6 ulps) evaluated in
/// f32, tested below. It replaced sign(x)·(1 − e^(−2|x|))/(1 + e^(−2|x|)): one division and
/// about 25 operations instead of one division, an exponential and 45, which took PPO's tanh
/// layers from 22% to 12% of a run. The result is clamped to [−1, 1], so 1 − y² (the backward
/// pass) is never negative.
#[inline(always)]
pub(crate) fn fast_tanh(x: f32) -> f32 {
    const P: [f32; 7] = [
        1.0,
        0.131_090_46,
        0.003_131_984_7,
        1.144_985_3e-5,
        -2.144_314e-8,
        5.877_768_4e-11,
        -1.007_279_7e-13,
    ];
    const Q: [f32; 4] = [1.0, 0.464_423_78, 0.024_606_612, 2.587_089e-4];
    // Horner's rule in fused multiply-adds: half the operations of separate ones, and a third
    // less time for a tanh layer (measured over 4096 × 64). Outside the multiversioned loops
    // (the unit test) `mul_add` is libm's `fmaf`, slow but the same bits.
    let t = x * x;
    let p = P[6].mul_add(t, P[5]).mul_add(t, P[4]).mul_add(t, P[3]);
    let p = p.mul_add(t, P[2]).mul_add(t, P[1]).mul_add(t, P[0]);
    let q = Q[3].mul_add(t, Q[2]).mul_add(t, Q[1]).mul_add(t, Q[0]);
    // Past 9 the polynomials would overflow to inf/inf; the select keeps ±1 exact there.
    if x.abs() >= 9.0 {
        1.0f32.copysign(x)
    } else {
        (x * p / q).clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::{fast_exp, fast_tanh};

    #[test]
    fn fast_transcendentals_match_f64() {
        let mut worst = (0.0f64, 0.0f64);
        for i in -200_000..=200_000 {
            let x = i as f32 * 1e-4;
            let t = (x as f64).tanh();
            let e = ((x * 4.0) as f64).exp();
            worst.0 = worst.0.max((fast_tanh(x) as f64 - t).abs() / t.abs().max(1e-30));
            worst.1 = worst.1.max((fast_exp(x * 4.0) as f64 - e).abs() / e);
        }
        // Tiny arguments, where tanh x ≈ x must keep its relative accuracy.
        for i in 0..2000 {
            let x = 10f32.powf(-30.0 + i as f32 * 0.0145);
            let t = (x as f64).tanh();
            worst.0 = worst.0.max((fast_tanh(-x) as f64 + t).abs() / t);
        }
        assert!(worst.0 < 5e-7, "tanh relative error {}", worst.0);
        for x in [8.99f32, 9.0, 9.5, 1e3, 1e30, f32::INFINITY] {
            assert!(fast_tanh(x) <= 1.0 && fast_tanh(-x) >= -1.0, "|tanh {x}| > 1");
        }
        assert!(fast_tanh(f32::NAN).is_nan());
        assert!(worst.1 < 5e-7, "exp relative error {}", worst.1);
        assert_eq!(fast_tanh(0.0), 0.0);
        assert_eq!(fast_tanh(100.0), 1.0);
        assert_eq!(fast_tanh(-100.0), -1.0);
    }
}
