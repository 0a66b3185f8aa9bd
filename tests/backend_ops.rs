//! Every backend op against a plain f64 reference, on every backend (one suite, two instances).
//! Shapes include 1, odd sizes and sizes above the 64-wide GPU tile.

mod common;

use common::{assert_close, rand_vec, to_f64};
use swarmrl::backend::{
    Activation, AdamBuffers, AdamStep, Backend, Bellman, BellmanNext, ClippedNoise, Columns,
    KlRule, LayerNorm, LayerNormBackward, Linear, LinearBackward, ReplayDraw, RngKey, Squash,
    TanhGaussian, View,
};
use swarmrl::rng;

const ACTS: [Activation; 4] =
    [Activation::Identity, Activation::Relu, Activation::Tanh, Activation::Elu];
/// (batch, inputs, outputs). Inputs of 1 to 4, or one output, take the CPU's thin
/// weight-gradient path; 37 outputs (or 70 inputs) leave it a part block, and 1029 rows a long
/// batch sum.
const SHAPES: [(usize, usize, usize); 11] = [
    (1, 1, 1),
    (7, 13, 5),
    (65, 70, 130),
    (3, 1, 200),
    (130, 257, 3),
    (1029, 3, 37),
    (50, 4, 16),
    (9, 2, 65),
    (77, 70, 1),
    // A narrow input layer (dW through its transpose on the CPU), and one large enough that the
    // CPU splits its forward product by rows at a row that is not the middle.
    (33, 17, 70),
    (301, 29, 130),
];

fn act64(a: Activation, z: f64) -> f64 {
    match a {
        Activation::Identity => z,
        Activation::Relu => z.max(0.0),
        Activation::Tanh => z.tanh(),
        Activation::Elu => {
            if z > 0.0 {
                z
            } else {
                z.exp_m1()
            }
        }
    }
}

fn act_grad64(a: Activation, z: f64) -> f64 {
    match a {
        Activation::Identity => 1.0,
        Activation::Relu => (z > 0.0) as u8 as f64,
        Activation::Tanh => 1.0 - z.tanh().powi(2),
        Activation::Elu => {
            if z > 0.0 {
                1.0
            } else {
                z.exp()
            }
        }
    }
}

/// z = x Wᵀ + b in f64.
fn pre_act(x: &[f32], w: &[f32], b: &[f32], batch: usize, inp: usize, out: usize) -> Vec<f64> {
    let mut z = vec![0.0; batch * out];
    for r in 0..batch {
        for o in 0..out {
            let mut s = b[o] as f64;
            for i in 0..inp {
                s += x[r * inp + i] as f64 * w[o * inp + i] as f64;
            }
            z[r * out + o] = s;
        }
    }
    z
}

fn linear_forward_matches_reference<B: Backend>(be: &B) {
    for (si, &(batch, inp, out)) in SHAPES.iter().enumerate() {
        for (ai, &act) in ACTS.iter().enumerate() {
            let tag = (si * 10 + ai) as u32;
            let x = rand_vec(batch * inp, -1.0, 1.0, tag);
            let w = rand_vec(out * inp, -0.5, 0.5, tag + 100);
            let b = rand_vec(out, -0.5, 0.5, tag + 200);
            // Parameters in one flat buffer at an odd offset, as an MLP lays them out.
            let mut flat = vec![9.0f32; 3];
            flat.extend(&w);
            flat.extend(&b);
            let (xb, pb, yb) = (
                be.upload(&x).unwrap(),
                be.upload(&flat).unwrap(),
                be.upload(&vec![7.0; batch * out]).unwrap(),
            );
            let l = Linear { batch, inp, out, act };
            be.linear_forward(
                l,
                View::new(&xb, 0, x.len()),
                View::new(&pb, 3, w.len()),
                View::new(&pb, 3 + w.len(), out),
                View::new(&yb, 0, batch * out),
            )
            .unwrap();
            let got = be.read(View::new(&yb, 0, batch * out)).unwrap();
            let want: Vec<f64> =
                pre_act(&x, &w, &b, batch, inp, out).into_iter().map(|z| act64(act, z)).collect();
            assert_close(&format!("forward {act:?} {batch}x{inp}x{out}"), &got, &want, 1e-4);
        }
    }
}

fn linear_backward_matches_reference<B: Backend>(be: &B) {
    for (si, &(batch, inp, out)) in SHAPES.iter().enumerate() {
        for (ai, &act) in ACTS.iter().enumerate() {
            for accumulate in [false, true] {
                let tag = (si * 10 + ai) as u32 + 1000 * accumulate as u32;
                let x = rand_vec(batch * inp, -1.0, 1.0, tag);
                let w = rand_vec(out * inp, -0.5, 0.5, tag + 100);
                let b = rand_vec(out, -0.5, 0.5, tag + 200);
                let dy = rand_vec(batch * out, -1.0, 1.0, tag + 300);
                let prior = rand_vec(out * inp + out, -1.0, 1.0, tag + 400);
                let z = pre_act(&x, &w, &b, batch, inp, out);
                let y: Vec<f32> = z.iter().map(|&v| act64(act, v) as f32).collect();
                let dz: Vec<f64> =
                    z.iter().zip(&dy).map(|(&zv, &g)| g as f64 * act_grad64(act, zv)).collect();
                let mut dw = vec![0.0f64; out * inp];
                let mut db = vec![0.0f64; out];
                let mut dx = vec![0.0f64; batch * inp];
                for r in 0..batch {
                    for o in 0..out {
                        let g = dz[r * out + o];
                        db[o] += g;
                        for i in 0..inp {
                            dw[o * inp + i] += g * x[r * inp + i] as f64;
                            dx[r * inp + i] += g * w[o * inp + i] as f64;
                        }
                    }
                }
                if accumulate {
                    dw.iter_mut().zip(&prior).for_each(|(d, &p)| *d += p as f64);
                    db.iter_mut().zip(&prior[out * inp..]).for_each(|(d, &p)| *d += p as f64);
                }
                let xb = be.upload(&x).unwrap();
                let wb = be.upload(&w).unwrap();
                let yb = be.upload(&y).unwrap();
                let dyb = be.upload(&dy).unwrap();
                let gb = be.upload(&prior).unwrap();
                let dxb = be.zeros(batch * inp).unwrap();
                let l = Linear { batch, inp, out, act };
                be.linear_backward(
                    l,
                    LinearBackward {
                        x: View::new(&xb, 0, x.len()),
                        w: View::new(&wb, 0, w.len()),
                        y: View::new(&yb, 0, y.len()),
                        dy: View::new(&dyb, 0, dy.len()),
                        dx: Some(View::new(&dxb, 0, batch * inp)),
                        grads: Some((View::new(&gb, 0, out * inp), View::new(&gb, out * inp, out))),
                        accumulate,
                    },
                )
                .unwrap();
                let name = format!("{act:?} {batch}x{inp}x{out} acc={accumulate}");
                let g = be.read(View::new(&gb, 0, out * inp + out)).unwrap();
                assert_close(&format!("dW {name}"), &g[..out * inp], &dw, 1e-4);
                assert_close(&format!("db {name}"), &g[out * inp..], &db, 1e-4);
                assert_close(
                    &format!("dx {name}"),
                    &be.read(View::new(&dxb, 0, batch * inp)).unwrap(),
                    &dx,
                    1e-4,
                );
            }
        }
    }
}

fn reductions_match_reference<B: Backend>(be: &B) {
    for (i, &(rows, cols)) in [(1, 1), (33, 17), (1000, 3), (5, 300)].iter().enumerate() {
        let x = rand_vec(rows * cols, -1.0, 1.0, 50 + i as u32);
        let xb = be.upload(&x).unwrap();
        let out = be.zeros(cols).unwrap();
        be.column_sums(View::new(&xb, 0, x.len()), rows, cols, 0.5, View::new(&out, 0, cols))
            .unwrap();
        let want: Vec<f64> = (0..cols)
            .map(|c| 0.5 * (0..rows).map(|r| x[r * cols + c] as f64).sum::<f64>())
            .collect();
        assert_close(
            &format!("column_sums {rows}x{cols}"),
            &be.read(View::new(&out, 0, cols)).unwrap(),
            &want,
            1e-4,
        );
    }
    for (i, &n) in [1usize, 2047, 2049, 100_003].iter().enumerate() {
        let x = rand_vec(n, -1.0, 1.0, 60 + i as u32);
        let t = rand_vec(n, -1.0, 1.0, 70 + i as u32);
        let xb = be.upload(&x).unwrap();
        let tb = be.upload(&t).unwrap();
        let out = be.zeros(2).unwrap();
        be.sum_squares(View::new(&xb, 0, n), View::new(&out, 1, 1)).unwrap();
        let want: f64 = x.iter().map(|&v| (v as f64).powi(2)).sum();
        assert_close(
            &format!("sum_squares n={n}"),
            &be.read(View::new(&out, 1, 1)).unwrap(),
            &[want],
            1e-4,
        );

        let grad = be.zeros(n).unwrap();
        be.mse(
            View::new(&xb, 0, n),
            View::new(&tb, 0, n),
            0.5,
            View::new(&grad, 0, n),
            View::new(&out, 0, 1),
        )
        .unwrap();
        let loss: f64 =
            x.iter().zip(&t).map(|(&a, &b)| (a as f64 - b as f64).powi(2)).sum::<f64>() / n as f64;
        let g: Vec<f64> =
            x.iter().zip(&t).map(|(&a, &b)| 0.5 * 2.0 * (a as f64 - b as f64) / n as f64).collect();
        assert_close(
            &format!("mse loss n={n}"),
            &be.read(View::new(&out, 0, 1)).unwrap(),
            &[loss],
            1e-4,
        );
        let got = be.read(View::new(&grad, 0, n)).unwrap();
        // Scale-aware: gradients are O(1/n).
        let scaled: Vec<f32> = got.iter().map(|v| v * n as f32).collect();
        let want_scaled: Vec<f64> = g.iter().map(|v| v * n as f64).collect();
        assert_close(&format!("mse grad n={n}"), &scaled, &want_scaled, 1e-4);
    }
}

/// After k steps, Adam equals the f64 closed form of Algorithm 1 (run step by step in f64).
fn adam_matches_closed_form<B: Backend>(be: &B) {
    // The last size is past the one from which the CPU runs Adam over both cores.
    // The middle case moves θ by 0.37 of its step (a block learnt in other units).
    let cases = [
        (0.0, None, 1.0, 1037),
        (0.01, Some(0.5f32), 0.37, 1037),
        (0.01, Some(0.5f32), 1.0, 40_009),
    ];
    for (ci, &(wd, clip, lr_scale, n)) in cases.iter().enumerate() {
        let p0 = rand_vec(n, -1.0, 1.0, 80 + ci as u32);
        let pb = be.upload(&p0).unwrap();
        let mb = be.zeros(n).unwrap();
        let vb = be.zeros(n).unwrap();
        let gb = be.zeros(n).unwrap();
        let ss = be.zeros(1).unwrap();
        let (lr, b1, b2, eps) = (1e-2f64, 0.9f64, 0.999f64, 1e-8f64);
        // Even steps take the learning rate from a device scalar (PPO's KL schedule) and give
        // `step.lr` a wrong value, so an op that ignored the scalar would fail.
        let lr_dev = be.upload(&[0.0, lr as f32]).unwrap();
        let mut p: Vec<f64> = to_f64(&p0);
        let mut m = vec![0.0f64; n];
        let mut v = vec![0.0f64; n];
        for t in 1..=5u32 {
            let g = rand_vec(n, -1.0, 1.0, 90 + t + 10 * ci as u32);
            be.write(View::new(&gb, 0, n), &g).unwrap();
            be.sum_squares(View::new(&gb, 0, n), View::new(&ss, 0, 1)).unwrap();
            let on_device = t % 2 == 0;
            let step = AdamStep {
                lr: if on_device { 123.0 } else { lr as f32 },
                beta1: b1 as f32,
                beta2: b2 as f32,
                eps: eps as f32,
                weight_decay: wd as f32,
                t,
                max_grad_norm: clip,
                lr_scale: lr_scale as f32,
            };
            be.adam(
                step,
                AdamBuffers {
                    params: View::new(&pb, 0, n),
                    grads: View::new(&gb, 0, n),
                    m: View::new(&mb, 0, n),
                    v: View::new(&vb, 0, n),
                    grad_sumsq: Some(View::new(&ss, 0, 1)),
                    lr: on_device.then(|| View::new(&lr_dev, 1, 1)),
                },
            )
            .unwrap();
            let norm = g.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
            let scale = clip.map_or(1.0, |c| (c as f64 / (norm + 1e-6)).min(1.0));
            for i in 0..n {
                let gi = g[i] as f64 * scale + wd * p[i];
                m[i] = b1 * m[i] + (1.0 - b1) * gi;
                v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
                let mh = m[i] / (1.0 - b1.powi(t as i32));
                let vh = v[i] / (1.0 - b2.powi(t as i32));
                p[i] -= lr_scale * lr * mh / (vh.sqrt() + eps);
            }
        }
        // A device lr of 0 (PPO's early stop) skips the step: θ and both moments stay.
        let zero = be.upload(&[0.0f32]).unwrap();
        let before = [&pb, &mb, &vb].map(|b| be.read(View::new(b, 0, n)).unwrap());
        let step = AdamStep {
            lr: 1.0,
            beta1: b1 as f32,
            beta2: b2 as f32,
            eps: eps as f32,
            weight_decay: wd as f32,
            t: 6,
            max_grad_norm: clip,
            lr_scale: lr_scale as f32,
        };
        let bufs = AdamBuffers {
            params: View::new(&pb, 0, n),
            grads: View::new(&gb, 0, n),
            m: View::new(&mb, 0, n),
            v: View::new(&vb, 0, n),
            grad_sumsq: Some(View::new(&ss, 0, 1)),
            lr: Some(View::new(&zero, 0, 1)),
        };
        be.adam(step, bufs).unwrap();
        for (b, want) in [&pb, &mb, &vb].iter().zip(&before) {
            assert_eq!(&be.read(View::new(b, 0, n)).unwrap(), want, "adam at a device lr of 0");
        }
        let got = be.read(View::new(&pb, 0, n)).unwrap();
        assert_close(&format!("adam wd={wd} clip={clip:?} lr_scale={lr_scale}"), &got, &p, 1e-5);
        // The parameters really moved: 5 steps of lr 1e-2 shift each by up to 5e-2.
        let moved = got.iter().zip(&p0).filter(|(a, b)| (*a - *b).abs() > 1e-3).count();
        assert!(moved > n / 2, "adam barely moved the parameters");
    }
}

/// θ⁻_k = (1−τ)^k θ⁻_0 + (1 − (1−τ)^k) θ for a fixed online θ.
fn polyak_matches_closed_form<B: Backend>(be: &B) {
    let n = 999;
    let theta = rand_vec(n, -1.0, 1.0, 110);
    let target0 = rand_vec(n, -1.0, 1.0, 111);
    let sb = be.upload(&theta).unwrap();
    let tb = be.upload(&target0).unwrap();
    let tau = 0.05f64;
    let k = 20;
    for _ in 0..k {
        be.polyak(tau as f32, View::new(&sb, 0, n), View::new(&tb, 0, n)).unwrap();
    }
    let keep = (1.0 - tau).powi(k);
    let want: Vec<f64> =
        (0..n).map(|i| keep * target0[i] as f64 + (1.0 - keep) * theta[i] as f64).collect();
    assert_close("polyak", &be.read(View::new(&tb, 0, n)).unwrap(), &want, 1e-5);
}

fn log_prob64(mu: f64, log_std: f64, xi: f64) -> (f64, f64) {
    let u = mu + log_std.exp() * xi;
    let a = u.tanh();
    // log(1 − tanh²u) in its stable form: the naive one loses all digits once |u| ≳ 10, which
    // random inputs reach.
    let softplus = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let log1m_tanh_sq = 2.0 * (std::f64::consts::LN_2 - u - softplus(-2.0 * u));
    let lp = -0.5 * xi * xi - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln() - log1m_tanh_sq;
    (a, lp)
}

fn tanh_gaussian_matches_reference<B: Backend>(be: &B) {
    let (batch, dim) = (37, 3);
    let d = TanhGaussian {
        batch,
        dim,
        log_std_min: -5.0,
        log_std_max: 2.0,
        seed: 42,
        stream: rng::stream::POLICY_NOISE,
        counter: 1000,
        squash: Squash::Tanh,
    };
    let mut inp = rand_vec(batch * 2 * dim, -1.5, 1.5, 120);
    // One log σ below the clamp, to check that no gradient passes there.
    inp[dim] = -7.0;
    let ib = be.upload(&inp).unwrap();
    let ab = be.zeros(batch * dim).unwrap();
    let lb = be.zeros(batch).unwrap();
    let nb = be.zeros(batch * dim).unwrap();
    be.tanh_gaussian_sample(
        d,
        View::new(&ib, 0, inp.len()),
        View::new(&ab, 0, batch * dim),
        View::new(&lb, 0, batch),
        View::new(&nb, 0, batch * dim),
    )
    .unwrap();
    let xi = be.read(View::new(&nb, 0, batch * dim)).unwrap();
    let mut want_a = vec![0.0; batch * dim];
    let mut want_lp = vec![0.0; batch];
    let mut want_xi = vec![0.0; batch * dim];
    for r in 0..batch {
        for i in 0..dim {
            let h = rng::hash(d.seed, d.stream, d.counter + (r * dim + i) as u32);
            let x = rng::box_muller(h[0], h[1])[0] as f64;
            want_xi[r * dim + i] = x;
            let ls = (inp[r * 2 * dim + dim + i] as f64).clamp(-5.0, 2.0);
            let (a, lp) = log_prob64(inp[r * 2 * dim + i] as f64, ls, x);
            want_a[r * dim + i] = a;
            want_lp[r] += lp;
        }
    }
    assert_close("tanh-gaussian noise", &xi, &want_xi, 1e-4);
    assert_close(
        "tanh-gaussian action",
        &be.read(View::new(&ab, 0, batch * dim)).unwrap(),
        &want_a,
        1e-4,
    );
    assert_close(
        "tanh-gaussian log_prob",
        &be.read(View::new(&lb, 0, batch)).unwrap(),
        &want_lp,
        1e-3,
    );

    // The clipped Gaussian (SB3's PPO) on the same noise: a = clip(u, −1, 1), log π the density
    // of u. About a third of these u fall outside [−1, 1], so the clip is exercised.
    let clipped = TanhGaussian { squash: Squash::Clip, ..d };
    let (cab, clb) = (be.zeros(batch * dim).unwrap(), be.zeros(batch).unwrap());
    be.tanh_gaussian_sample(
        clipped,
        View::new(&ib, 0, inp.len()),
        View::new(&cab, 0, batch * dim),
        View::new(&clb, 0, batch),
        View::new(&nb, 0, batch * dim),
    )
    .unwrap();
    let mut want_ca = vec![0.0; batch * dim];
    let mut want_clp = vec![0.0; batch];
    for r in 0..batch {
        for i in 0..dim {
            let x = want_xi[r * dim + i];
            let ls = (inp[r * 2 * dim + dim + i] as f64).clamp(-5.0, 2.0);
            want_ca[r * dim + i] = (inp[r * 2 * dim + i] as f64 + ls.exp() * x).clamp(-1.0, 1.0);
            want_clp[r] += -0.5 * x * x - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
        }
    }
    let outside = want_ca.iter().filter(|a| a.abs() == 1.0).count();
    assert!(outside > batch * dim / 10, "only {outside} clipped actions");
    let got_ca = be.read(View::new(&cab, 0, batch * dim)).unwrap();
    assert_close("clipped-gaussian action", &got_ca, &want_ca, 1e-4);
    let got_clp = be.read(View::new(&clb, 0, batch)).unwrap();
    assert_close("clipped-gaussian log_prob", &got_clp, &want_clp, 1e-3);
    // The backward pass takes the tanh squash only.
    let refused = be.tanh_gaussian_backward(
        clipped,
        View::new(&ib, 0, inp.len()),
        View::new(&nb, 0, batch * dim),
        View::new(&cab, 0, batch * dim),
        View::new(&cab, 0, batch * dim),
        View::new(&clb, 0, batch),
        View::new(&ib, 0, inp.len()),
    );
    assert!(refused.unwrap_err().to_string().contains("tanh squash only"));

    // Backward against f64 central differences of L = Σ c_a·a + Σ c_l·log π, with ξ held fixed
    // (the reparameterisation).
    let ga = rand_vec(batch * dim, -1.0, 1.0, 121);
    let gl = rand_vec(batch, -1.0, 1.0, 122);
    let gab = be.upload(&ga).unwrap();
    let glb = be.upload(&gl).unwrap();
    let out = be.zeros(batch * 2 * dim).unwrap();
    be.tanh_gaussian_backward(
        d,
        View::new(&ib, 0, inp.len()),
        View::new(&nb, 0, batch * dim),
        View::new(&ab, 0, batch * dim),
        View::new(&gab, 0, batch * dim),
        View::new(&glb, 0, batch),
        View::new(&out, 0, batch * 2 * dim),
    )
    .unwrap();
    let got = be.read(View::new(&out, 0, batch * 2 * dim)).unwrap();
    let loss = |v: &[f64]| -> f64 {
        let mut l = 0.0;
        for r in 0..batch {
            for i in 0..dim {
                let ls = v[r * 2 * dim + dim + i].clamp(-5.0, 2.0);
                let (a, lp) = log_prob64(v[r * 2 * dim + i], ls, want_xi[r * dim + i]);
                l += ga[r * dim + i] as f64 * a + gl[r] as f64 * lp;
            }
        }
        l
    };
    let base = to_f64(&inp);
    let h = 1e-6;
    let fd: Vec<f64> = (0..base.len())
        .map(|j| {
            let (mut p, mut m) = (base.clone(), base.clone());
            p[j] += h;
            m[j] -= h;
            (loss(&p) - loss(&m)) / (2.0 * h)
        })
        .collect();
    assert_close("tanh-gaussian backward vs finite differences", &got, &fd, 1e-3);
    assert_eq!(got[dim], 0.0, "clamped log σ must pass no gradient");
}

fn small_ops_work<B: Backend>(be: &B) {
    let x = rand_vec(300, -3.0, 3.0, 130);
    let xb = be.upload(&x).unwrap();
    be.clamp(View::new(&xb, 10, 200), -1.0, 0.5).unwrap();
    let got = be.read(View::new(&xb, 0, 300)).unwrap();
    let want: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, &v)| if (10..210).contains(&i) { v.clamp(-1.0, 0.5) as f64 } else { v as f64 })
        .collect();
    assert_close("clamp", &got, &want, 0.0);
    let yb = be.zeros(300).unwrap();
    be.copy(View::new(&xb, 5, 100), View::new(&yb, 150, 100)).unwrap();
    be.fill(View::new(&yb, 0, 3), 2.5).unwrap();
    let y = be.read(View::new(&yb, 0, 300)).unwrap();
    assert_eq!(&y[150..250], &got[5..105]);
    assert_eq!(&y[..3], &[2.5, 2.5, 2.5]);
    assert!(y[3..150].iter().all(|&v| v == 0.0));
}

/// More than 65535 workgroups of 256 threads: the linear index must cover every element.
fn large_dispatch_covers_every_element<B: Backend>(be: &B) {
    let n = 65535 * 256 + 4099;
    let src = be.zeros(n).unwrap();
    be.fill(View::new(&src, 0, n), 1.0).unwrap();
    let dst = be.zeros(n).unwrap();
    be.polyak(0.25, View::new(&src, 0, n), View::new(&dst, 0, n)).unwrap();
    let got = be.read(View::new(&dst, 0, n)).unwrap();
    assert!(got.iter().all(|&v| v == 0.25), "an element was missed");
}

fn shape_mismatches_are_errors<B: Backend>(be: &B) {
    let a = be.zeros(10).unwrap();
    let b = be.zeros(10).unwrap();
    let l = Linear { batch: 2, inp: 3, out: 4, act: Activation::Relu };
    let e = be
        .linear_forward(
            l,
            View::new(&a, 0, 6),
            View::new(&b, 0, 10),
            View::new(&b, 0, 4),
            View::new(&a, 0, 8),
        )
        .unwrap_err();
    assert!(e.to_string().contains("weight W has 10 elements, expected 12"), "{e}");
    let e = be.polyak(0.1, View::new(&a, 5, 10), View::new(&b, 0, 10)).unwrap_err();
    assert!(e.to_string().contains("exceeds its buffer"), "{e}");
}

/// (rows, width) of the layer-norm tests: 1 row, width 1 and 2, odd sizes, and one large enough
/// (143 000 elements) that the CPU splits it into blocks of rows.
const LN_SHAPES: [(usize, usize); 6] = [(13, 37), (1, 5), (9, 2), (4, 1), (64, 256), (130, 1100)];

/// Layer norm with a fused activation in f64, from its definition: (y, stats, dz, [dγ, dβ]) for
/// `z: [rows, width]`, `gb` = [γ, β] and the output gradient `dy`. The backward pass goes
/// through the chain rule term by term, dz_k = Σ_j dx̂_j ∂x̂_j/∂z_k with ∂x̂_j/∂z_k = rstd·(δ_jk −
/// 1/n − x̂_j x̂_k / n), rather than the closed form the backends use.
fn layer_norm64(
    act: Activation,
    rows: usize,
    width: usize,
    z: &[f32],
    gb: &[f32],
    dy: &[f32],
) -> [Vec<f64>; 4] {
    let n = width as f64;
    let (mut y, mut stats, mut dz) = (vec![], vec![], vec![]);
    let mut dgb = vec![0.0; 2 * width];
    for r in 0..rows {
        let zr = to_f64(&z[r * width..(r + 1) * width]);
        let mean = zr.iter().sum::<f64>() / n;
        let var = zr.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let rstd = 1.0 / (var + LayerNorm::DEFAULT_EPS as f64).sqrt();
        stats.extend([mean, rstd]);
        let xhat: Vec<f64> = zr.iter().map(|v| (v - mean) * rstd).collect();
        let t: Vec<f64> =
            (0..width).map(|j| gb[j] as f64 * xhat[j] + gb[width + j] as f64).collect();
        y.extend(t.iter().map(|&t| act64(act, t)));
        let g: Vec<f64> =
            (0..width).map(|j| dy[r * width + j] as f64 * act_grad64(act, t[j])).collect();
        for j in 0..width {
            dgb[j] += g[j] * xhat[j];
            dgb[width + j] += g[j];
        }
        for k in 0..width {
            let s: f64 = (0..width)
                .map(|j| {
                    let delta = if j == k { 1.0 } else { 0.0 };
                    g[j] * gb[j] as f64 * rstd * (delta - 1.0 / n - xhat[j] * xhat[k] / n)
                })
                .sum();
            dz.push(s);
        }
    }
    [y, stats, dz, dgb]
}

/// `layer_norm` and `layer_norm_backward` against [`layer_norm64`], for every activation, with
/// dγ and dβ written, added to what is there, and not asked for. The views sit at odd offsets
/// inside larger buffers; `dy` is left as it was, and with no `grads` nothing else is written.
fn layer_norm_matches_reference<B: Backend>(be: &B) {
    // The largest |got − want| / max(1, |want|) of y and stats, of dz, and of dγ and dβ.
    let mut worst = [0.0f64; 3];
    let mut track = |k: usize, got: &[f32], want: &[f64]| {
        for (&g, &w) in got.iter().zip(want) {
            worst[k] = worst[k].max((g as f64 - w).abs() / w.abs().max(1.0));
        }
    };
    for (si, &(rows, width)) in LN_SHAPES.iter().enumerate() {
        for (ai, &act) in ACTS.iter().enumerate() {
            let tag = 3000 + (si * 10 + ai) as u32 * 8;
            let name = format!("{act:?} {rows}x{width}");
            let z = rand_vec(rows * width, -2.0, 2.0, tag);
            let mut gb = rand_vec(2 * width, -1.0, 1.5, tag + 1);
            if width == 1 {
                // y = act(β) at width 1: a positive β, so that ReLU passes it.
                gb[1] = 0.7;
            }
            let dy = rand_vec(rows * width, -1.0, 1.0, tag + 2);
            let old = rand_vec(2 * width, -1.0, 1.0, tag + 3);
            let [want_y, want_stats, want_dz, want_g] =
                layer_norm64(act, rows, width, &z, &gb, &dy);
            let ln = LayerNorm::new(rows, width, act);
            // z and dy after 3 leading values; γβ at offset 5 of a parameter buffer.
            let pad = |v: &[f32], k: usize| [vec![9.0; k], v.to_vec()].concat();
            let (zb, pb, dyb) = (
                be.upload(&pad(&z, 3)).unwrap(),
                be.upload(&pad(&gb, 5)).unwrap(),
                be.upload(&pad(&dy, 3)).unwrap(),
            );
            let (yb, sb, dzb) = (
                be.upload(&vec![7.0; rows * width + 2]).unwrap(),
                be.upload(&vec![7.0; 2 * rows + 1]).unwrap(),
                be.upload(&vec![7.0; rows * width + 4]).unwrap(),
            );
            let (zv, gbv, yv, sv, dyv, dzv) = (
                View::new(&zb, 3, rows * width),
                View::new(&pb, 5, 2 * width),
                View::new(&yb, 2, rows * width),
                View::new(&sb, 1, 2 * rows),
                View::new(&dyb, 3, rows * width),
                View::new(&dzb, 4, rows * width),
            );
            be.layer_norm(ln, zv, gbv, yv, sv).unwrap();
            let (y, stats) = (be.read(yv).unwrap(), be.read(sv).unwrap());
            track(0, &y, &want_y);
            track(0, &stats, &want_stats);
            assert_close(&format!("layer_norm y {name}"), &y, &want_y, 1e-5);
            assert_close(&format!("layer_norm stats {name}"), &stats, &want_stats, 1e-5);
            for mode in ["write", "accumulate", "none"] {
                let gbuf = be.upload(&pad(&old, 6)).unwrap();
                let gv = View::new(&gbuf, 6, 2 * width);
                be.fill(dzv, 7.0).unwrap();
                let io = LayerNormBackward {
                    z: zv,
                    gamma_beta: gbv,
                    y: yv,
                    stats: sv,
                    dy: dyv,
                    dz: dzv,
                    grads: (mode != "none").then_some(gv),
                    accumulate: mode == "accumulate",
                };
                be.layer_norm_backward(ln, io).unwrap();
                let what = format!("layer_norm_backward ({mode}) {name}");
                // dz cancels three O(1) terms per element, and dγ, dβ sum up to 130 rows: 2e-5
                // and 5e-5 against worst errors of 2.3e-6 and 6e-6 on the CPU and lavapipe (y and
                // the stats: 2.2e-6 against 1e-5). At width 1, x̂ = 0 and dz = 0 exactly.
                let dz = be.read(dzv).unwrap();
                if width == 1 {
                    assert!(dz.iter().all(|&d| d == 0.0), "{what}: dz {dz:?} at width 1");
                } else {
                    track(1, &dz, &want_dz);
                    assert_close(&format!("{what}: dz"), &dz, &want_dz, 2e-5);
                }
                let want_gv: Vec<f64> = match mode {
                    "write" => want_g.clone(),
                    "accumulate" => want_g.iter().zip(&old).map(|(w, &o)| w + o as f64).collect(),
                    _ => to_f64(&old),
                };
                let g = be.read(gv).unwrap();
                track(2, &g, &want_gv);
                assert_close(&format!("{what}: dγ, dβ"), &g, &want_gv, 5e-5);
                assert_eq!(be.read(dyv).unwrap(), dy, "{what}: dy is left as it was");
                let whole = be.read(View::new(&gbuf, 0, 6)).unwrap();
                assert_eq!(whole, vec![9.0; 6], "{what}: nothing before the grads view");
            }
        }
    }
    let [fwd, dz, dgb] = worst;
    eprintln!(
        "layer norm on {}: worst error y/stats {fwd:.1e}, dz {dz:.1e}, dγ dβ {dgb:.1e}",
        be.describe()
    );
}

/// Wrong lengths, overlapping outputs, width 0 and a bad eps: one-line errors naming the op and
/// the view's shape, before anything runs.
fn layer_norm_shape_mismatches_are_errors<B: Backend>(be: &B) {
    let (rows, width) = (3, 4);
    let ln = LayerNorm::new(rows, width, Activation::Relu);
    let bufs: Vec<B::Buffer> = (0..8).map(|_| be.zeros(64).unwrap()).collect();
    let v = |i: usize, len: usize| View::new(&bufs[i], 0, len);
    let n = rows * width;
    let fwd = |z, gb, y, st| be.layer_norm(ln, z, gb, y, st).unwrap_err().to_string();
    let expect = |e: String, want: &str| {
        assert!(e.contains(want) && !e.contains('\n'), "{e}");
    };
    expect(
        fwd(v(0, n - 1), v(1, 8), v(2, n), v(3, 6)),
        "layer_norm: input z [3, 4] has 11 elements, expected 12",
    );
    expect(fwd(v(0, n), v(1, 4), v(2, n), v(3, 6)), "gamma_beta [2·4] has 4 elements, expected 8");
    expect(fwd(v(0, n), v(1, 8), v(2, n + 1), v(3, 6)), "output y [3, 4] has 13 elements");
    expect(fwd(v(0, n), v(1, 8), v(2, n), v(3, 3)), "stats [3, 2] has 3 elements, expected 6");
    expect(fwd(v(0, n), v(1, 8), View::new(&bufs[2], 60, n), v(3, 6)), "exceeds its buffer of 64");
    expect(fwd(v(0, n), v(1, 8), v(0, n), v(3, 6)), "overlaps");
    let zero = LayerNorm::new(rows, 0, Activation::Relu);
    expect(
        be.layer_norm(zero, v(0, 0), v(1, 0), v(2, 0), v(3, 6)).unwrap_err().to_string(),
        "layer_norm: 3 rows of width 0",
    );
    let bad_eps = LayerNorm { eps: 0.0, ..ln };
    expect(
        be.layer_norm(bad_eps, v(0, n), v(1, 8), v(2, n), v(3, 6)).unwrap_err().to_string(),
        "eps 0 is not positive",
    );

    // (dy, dz, grads) as (buffer, length) pairs.
    type At = (usize, usize);
    let bwd = |dy: At, dz: At, grads: Option<At>, stats_len: usize| {
        let io = LayerNormBackward {
            z: v(0, n),
            gamma_beta: v(1, 8),
            y: v(2, n),
            stats: v(3, stats_len),
            dy: v(dy.0, dy.1),
            dz: v(dz.0, dz.1),
            grads: grads.map(|g| v(g.0, g.1)),
            accumulate: false,
        };
        be.layer_norm_backward(ln, io).unwrap_err().to_string()
    };
    expect(
        bwd((4, n - 2), (5, n), None, 6),
        "layer_norm_backward: gradient dy [3, 4] has 10 elements, expected 12",
    );
    expect(bwd((4, n), (5, 2 * n), None, 6), "gradient dz [3, 4] has 24 elements, expected 12");
    expect(
        bwd((4, n), (5, n), Some((6, 7)), 6),
        "gradients dγ, dβ [2·4] has 7 elements, expected 8",
    );
    expect(bwd((4, n), (4, n), None, 6), "overlaps");
    expect(bwd((4, n), (5, n), Some((1, 8)), 6), "overlaps");
    expect(bwd((4, n), (5, n), None, 5), "stats [3, 2] has 5 elements, expected 6");
}

fn rl_ops_match_reference<B: Backend>(be: &B) {
    // gather_rows: same key → same rows for two tensors; rows cover the filled range uniformly.
    let (filled, cols, rows) = (1000usize, 3usize, 4000usize);
    let src: Vec<f32> = (0..filled * cols).map(|i| i as f32).collect();
    let sb = be.upload(&src).unwrap();
    let db = be.zeros(rows * cols).unwrap();
    let key = RngKey { seed: 9, stream: rng::stream::REPLAY, counter: 123 };
    let draw = ReplayDraw { key, filled, rows };
    be.gather_rows(draw, cols, View::new(&sb, 0, src.len()), View::new(&db, 0, rows * cols))
        .unwrap();
    let got = be.read(View::new(&db, 0, rows * cols)).unwrap();
    let mut seen = vec![0u32; filled];
    for r in 0..rows {
        let h = rng::hash(9, rng::stream::REPLAY, 123 + r as u32);
        let idx = ((h[0] as u64 * filled as u64) >> 32) as usize;
        assert_eq!(&got[r * cols..(r + 1) * cols], &src[idx * cols..(idx + 1) * cols], "row {r}");
        seen[idx] += 1;
    }
    assert!(
        seen.iter().filter(|&&c| c > 0).count() > 950,
        "sampling is not spread over the buffer"
    );

    // copy_cols: concatenate [s (3), a (2)] into a [rows, 5] block and split it back.
    let r = 7;
    let s = rand_vec(r * 3, -1.0, 1.0, 140);
    let a = rand_vec(r * 2, -1.0, 1.0, 141);
    let (s_b, a_b, cat) =
        (be.upload(&s).unwrap(), be.upload(&a).unwrap(), be.zeros(r * 5).unwrap());
    be.copy_cols(
        Columns {
            rows: r,
            width: 3,
            src_cols: 3,
            src_col: 0,
            dst_cols: 5,
            dst_col: 0,
            accumulate: false,
        },
        View::new(&s_b, 0, r * 3),
        View::new(&cat, 0, r * 5),
    )
    .unwrap();
    be.copy_cols(
        Columns {
            rows: r,
            width: 2,
            src_cols: 2,
            src_col: 0,
            dst_cols: 5,
            dst_col: 3,
            accumulate: false,
        },
        View::new(&a_b, 0, r * 2),
        View::new(&cat, 0, r * 5),
    )
    .unwrap();
    let c = be.read(View::new(&cat, 0, r * 5)).unwrap();
    for i in 0..r {
        assert_eq!(&c[i * 5..i * 5 + 3], &s[i * 3..i * 3 + 3]);
        assert_eq!(&c[i * 5 + 3..i * 5 + 5], &a[i * 2..i * 2 + 2]);
    }
    be.copy_cols(
        Columns {
            rows: r,
            width: 2,
            src_cols: 2,
            src_col: 0,
            dst_cols: 5,
            dst_col: 3,
            accumulate: true,
        },
        View::new(&a_b, 0, r * 2),
        View::new(&cat, 0, r * 5),
    )
    .unwrap();
    let c = be.read(View::new(&cat, 0, r * 5)).unwrap();
    for i in 0..r {
        assert_eq!(&c[i * 5 + 3..i * 5 + 5], &[2.0 * a[i * 2], 2.0 * a[i * 2 + 1]]);
    }

    // bellman_target in its three forms; truncated rows carry terminated = 0 and bootstrap.
    let n = 301;
    let rew = rand_vec(n, -1.0, 1.0, 150);
    let term: Vec<f32> = (0..n).map(|i| (i % 3 == 0) as u32 as f32).collect();
    let q1 = rand_vec(n, -5.0, 5.0, 151);
    let q2 = rand_vec(n, -5.0, 5.0, 152);
    let lp = rand_vec(n, -3.0, 1.0, 153);
    let log_alpha = [-1.3f32];
    let bufs: Vec<_> = [&rew, &term, &q1, &q2, &lp].iter().map(|v| be.upload(v).unwrap()).collect();
    let la = be.upload(&log_alpha).unwrap();
    let y = be.zeros(n).unwrap();
    let v = |i: usize| View::new(&bufs[i], 0, n);
    for (twin, entropy) in [(false, false), (true, false), (true, true)] {
        let b = Bellman { gamma: 0.97, twin, entropy };
        be.bellman_target(
            b,
            v(0),
            v(1),
            BellmanNext {
                q1: v(2),
                q2: twin.then(|| v(3)),
                log_prob: entropy.then(|| v(4)),
                log_alpha: entropy.then(|| View::new(&la, 0, 1)),
            },
            View::new(&y, 0, n),
        )
        .unwrap();
        let want: Vec<f64> = (0..n)
            .map(|i| {
                let mut next = q1[i] as f64;
                if twin {
                    next = next.min(q2[i] as f64);
                }
                if entropy {
                    next -= (log_alpha[0] as f64).exp() * lp[i] as f64;
                }
                rew[i] as f64 + 0.97 * (1.0 - term[i] as f64) * next
            })
            .collect();
        assert_close(
            &format!("bellman twin={twin} entropy={entropy}"),
            &be.read(View::new(&y, 0, n)).unwrap(),
            &want,
            1e-5,
        );
    }

    // min_q_grad, affine, fill_exp, scalar_stats.
    let (g1, g2) = (be.zeros(n).unwrap(), be.zeros(n).unwrap());
    be.min_q_grad(-0.5, v(2), Some(v(3)), View::new(&g1, 0, n), Some(View::new(&g2, 0, n)))
        .unwrap();
    let (a1, a2) = (be.read(View::new(&g1, 0, n)).unwrap(), be.read(View::new(&g2, 0, n)).unwrap());
    for i in 0..n {
        let first = q1[i] <= q2[i];
        assert_eq!((a1[i], a2[i]), if first { (-0.5, 0.0) } else { (0.0, -0.5) }, "min_q_grad {i}");
    }
    // floor_grad against Q2 as the floor, with an unknown floor (−f32::MAX) on every fifth row,
    // where the gradient must pass.
    let mut floor = q2.clone();
    (0..n).step_by(5).for_each(|i| floor[i] = -f32::MAX);
    let fb = be.upload(&floor).unwrap();
    be.floor_grad(0.7, v(2), View::new(&fb, 0, n), View::new(&g1, 0, n)).unwrap();
    let got = be.read(View::new(&g1, 0, n)).unwrap();
    let passed = (0..n).filter(|&i| got[i] != 0.0).count();
    assert!(passed > n / 5 && passed < n, "floor_grad passes {passed} of {n}: a trivial case");
    for i in 0..n {
        assert_eq!(got[i], if q1[i] > floor[i] { 0.7 } else { 0.0 }, "floor_grad {i}");
    }
    be.affine(2.0, -1.0, v(0), View::new(&y, 0, n)).unwrap();
    let want: Vec<f64> = rew.iter().map(|&x| 2.0 * x as f64 - 1.0).collect();
    assert_close("affine", &be.read(View::new(&y, 0, n)).unwrap(), &want, 1e-6);
    be.fill_exp(0.25, View::new(&la, 0, 1), View::new(&y, 0, 5)).unwrap();
    assert_close(
        "fill_exp",
        &be.read(View::new(&y, 0, 5)).unwrap(),
        &[0.25 * (-1.3f64).exp(); 5],
        1e-6,
    );
    let acc = be.zeros(3).unwrap();
    for k in 0..3 {
        be.fill(View::new(&y, 0, 1), [1.0, 4.0, 9.0][k]).unwrap();
        be.scalar_stats(View::new(&y, 0, 1), View::new(&acc, 0, 3)).unwrap();
    }
    assert_eq!(be.read(View::new(&acc, 0, 3)).unwrap(), vec![3.0, 6.0, 14.0]);

    // add_noise: TD3 target smoothing, clipped noise then clipped action.
    let x = rand_vec(n, -1.0, 1.0, 160);
    let xb = be.upload(&x).unwrap();
    let key = RngKey { seed: 4, stream: rng::stream::TARGET_NOISE, counter: 10 };
    let noise = ClippedNoise { key, sigma: 0.2, clip: 0.5, lo: -1.0, hi: 1.0 };
    be.add_noise(noise, View::new(&xb, 0, n)).unwrap();
    let want: Vec<f64> = (0..n)
        .map(|i| {
            let xi = rng::normal2(4, rng::stream::TARGET_NOISE, 10 + i as u32)[0] as f64;
            (x[i] as f64 + (0.2 * xi).clamp(-0.5, 0.5)).clamp(-1.0, 1.0)
        })
        .collect();
    assert_close("add_noise", &be.read(View::new(&xb, 0, n)).unwrap(), &want, 1e-5);
}

backend_suite!(
    ppo_ops_match_reference,
    rl_ops_match_reference,
    linear_forward_matches_reference,
    linear_backward_matches_reference,
    reductions_match_reference,
    adam_matches_closed_form,
    polyak_matches_closed_form,
    tanh_gaussian_matches_reference,
    small_ops_work,
    large_dispatch_covers_every_element,
    shape_mismatches_are_errors,
    layer_norm_matches_reference,
    layer_norm_shape_mismatches_are_errors,
);

/// GPU timestamps (lavapipe has them): a timed region of real work takes positive time, and
/// more work takes more.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_timestamps_measure_passes() {
    let gpu = common::gpu();
    assert!(gpu.has_timestamps(), "the adapter has no TIMESTAMP_QUERY, which this test needs");
    let n = 1 << 20;
    let a = gpu.zeros(n).unwrap();
    let b = gpu.zeros(n).unwrap();
    let run = |k: usize| {
        gpu.time_gpu(&mut || {
            for _ in 0..k {
                gpu.polyak(0.5, View::new(&a, 0, n), View::new(&b, 0, n))?;
            }
            Ok(())
        })
        .unwrap()
        .unwrap()
    };
    let one = run(2);
    let many = run(40);
    assert!(one > 0.0 && many > one, "timestamps: 2 passes {one} s, 40 passes {many} s");
}

/// PPO's loss in f64, written from the paper independently of `ppo_math`: per row the clipped
/// surrogate of the Gaussian log-ratio at u = μ₀ + σ₀ξ, and the entropy bonus, over `rows`.
fn ppo_objective64(
    heads: &[f64],
    old: &[f32],
    xi: &[f32],
    adv: &[f32],
    a: usize,
    clip: f64,
    ent: f64,
) -> (f64, Vec<(f64, f64, f64)>) {
    let rows = adv.len();
    let mut total = 0.0;
    let mut per_row = vec![];
    for j in 0..rows {
        let (mut lr, mut kl) = (0.0, 0.0);
        for d in 0..a {
            let (mu, ls) = (heads[j * 2 * a + d], heads[j * 2 * a + a + d].clamp(-20.0, 2.0));
            let (mu0, ls0) =
                (old[j * 2 * a + d] as f64, (old[j * 2 * a + a + d] as f64).clamp(-20.0, 2.0));
            let u = mu0 + ls0.exp() * xi[j * a + d] as f64;
            // log N(u; μ, σ) − log N(u; μ₀, σ₀)
            lr += -0.5 * ((u - mu) / ls.exp()).powi(2) - ls
                + 0.5 * (xi[j * a + d] as f64).powi(2)
                + ls0;
            kl += ls - ls0 + ((2.0 * ls0).exp() + (mu0 - mu).powi(2)) / (2.0 * (2.0 * ls).exp())
                - 0.5;
            total -= ent * ls / rows as f64;
        }
        let ratio = lr.exp();
        let adv = adv[j] as f64;
        let (un, cl) = (ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv);
        total += -un.min(cl) / rows as f64;
        per_row.push((-un.min(cl), kl, (un > cl) as u8 as f64));
    }
    (total, per_row)
}

/// The PPO ops against f64: the policy and value losses and their gradients by central
/// differences, GAE against `Ppo::gae`, the normaliser against `Normalizer`, and the small ones.
fn ppo_ops_match_reference<B: Backend>(be: &B) {
    use swarmrl::algo::normalizer::Normalizer;
    use swarmrl::algo::ppo::Ppo;
    use swarmrl::backend::{Gae, PpoPolicyLoss, PpoValueLoss};

    // gather_index: a permutation's rows, odd width.
    let (rows_src, cols) = (37, 5);
    let src = rand_vec(rows_src * cols, -1.0, 1.0, 300);
    let idx: Vec<u32> = (0..23).map(|i| (i * 7 + 3) % rows_src as u32).collect();
    let sb = be.upload(&src).unwrap();
    let ib = be.upload(bytemuck::cast_slice(&idx)).unwrap();
    let db = be.zeros(23 * cols).unwrap();
    be.gather_index(
        cols,
        View::new(&ib, 0, 23),
        View::new(&sb, 0, src.len()),
        View::new(&db, 0, 23 * cols),
    )
    .unwrap();
    let want: Vec<f64> = idx
        .iter()
        .flat_map(|&r| src[r as usize * cols..(r as usize + 1) * cols].iter().map(|&v| v as f64))
        .collect();
    assert_close("gather_index", &be.read(View::new(&db, 0, 23 * cols)).unwrap(), &want, 0.0);

    // standardize, longer than one workgroup's stride.
    for n in [3usize, 700] {
        let x = rand_vec(n, -3.0, 5.0, 301 + n as u32);
        let xb = be.upload(&x).unwrap();
        be.standardize(View::new(&xb, 0, n)).unwrap();
        let m = x.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let s = (x.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n as f64).sqrt();
        let want: Vec<f64> = x.iter().map(|&v| (v as f64 - m) / (s + 1e-8)).collect();
        assert_close(
            &format!("standardize n={n}"),
            &be.read(View::new(&xb, 0, n)).unwrap(),
            &want,
            1e-5,
        );
    }

    // GAE over 3 envs × 5 steps with dones, against the f64 host version.
    let (n, t_max) = (3, 5);
    let reward = rand_vec(n * t_max, -2.0, 1.0, 310);
    let value = rand_vec(n * t_max, -1.0, 1.0, 311);
    let last = rand_vec(n, -1.0, 1.0, 312);
    let done: Vec<f32> = (0..n * t_max).map(|i| (i % 4 == 1) as u8 as f32).collect();
    let bufs: Vec<_> =
        [&reward, &value, &done, &last].iter().map(|v| be.upload(v).unwrap()).collect();
    let (ab, rb) = (be.zeros(n * t_max).unwrap(), be.zeros(n * t_max).unwrap());
    let whole = |b| View::new(b, 0, n * t_max);
    be.gae(
        Gae { envs: n, gamma: 0.97, lambda: 0.9 },
        whole(&bufs[0]),
        whole(&bufs[1]),
        whole(&bufs[2]),
        View::new(&bufs[3], 0, n),
        whole(&ab),
        whole(&rb),
    )
    .unwrap();
    let (adv, ret) = Ppo::<B>::gae(
        &to_f64(&reward),
        &to_f64(&value),
        &done.iter().map(|&d| d != 0.0).collect::<Vec<_>>(),
        &to_f64(&last),
        n,
        0.97,
        0.9,
    );
    assert_close("gae advantages", &be.read(whole(&ab)).unwrap(), &adv, 1e-5);
    assert_close("gae returns", &be.read(whole(&rb)).unwrap(), &ret, 1e-5);

    // The clipped surrogate: rows where the ratio is clipped and rows where it is not, log σ
    // inside and outside its clamp.
    let (rows, a) = (41, 3);
    let old = rand_vec(rows * 2 * a, -0.6, 0.6, 320);
    let mut heads: Vec<f32> =
        old.iter().zip(rand_vec(rows * 2 * a, -0.25, 0.25, 321)).map(|(o, d)| o + d).collect();
    heads[a] = 2.5; // log σ above the clamp: no gradient there.
    let xi = rand_vec(rows * a, -2.0, 2.0, 322);
    let adv = rand_vec(rows, -2.0, 2.0, 323);
    let p = PpoPolicyLoss { rows, dim: a, clip: 0.2, ent_coef: 0.05 };
    let hb = be.upload(&heads).unwrap();
    let ob = be.upload(&old).unwrap();
    let xb = be.upload(&xi).unwrap();
    let advb = be.upload(&adv).unwrap();
    let gb = be.zeros(rows * 2 * a).unwrap();
    let stb = be.zeros(rows * 3).unwrap();
    be.ppo_policy_loss(
        p,
        View::new(&hb, 0, rows * 2 * a),
        View::new(&ob, 0, rows * 2 * a),
        View::new(&xb, 0, rows * a),
        View::new(&advb, 0, rows),
        View::new(&gb, 0, rows * 2 * a),
        View::new(&stb, 0, rows * 3),
    )
    .unwrap();
    let h64 = to_f64(&heads);
    let (_, per_row) = ppo_objective64(&h64, &old, &xi, &adv, a, 0.2, 0.05);
    let stats = be.read(View::new(&stb, 0, rows * 3)).unwrap();
    let want: Vec<f64> = per_row.iter().flat_map(|&(l, k, c)| [l, k, c]).collect();
    assert_close("ppo policy loss, KL, clipped", &stats, &want, 2e-5);
    let clipped = per_row.iter().filter(|r| r.2 == 1.0).count();
    assert!(
        clipped > 0 && clipped < rows,
        "{clipped} of {rows} rows clipped: both cases must occur"
    );
    let grad = be.read(View::new(&gb, 0, rows * 2 * a)).unwrap();
    let h = 1e-6;
    let fd: Vec<f64> = (0..rows * 2 * a)
        .map(|i| {
            let (mut up, mut dn) = (h64.clone(), h64.clone());
            up[i] += h;
            dn[i] -= h;
            let f = |x: &[f64]| ppo_objective64(x, &old, &xi, &adv, a, 0.2, 0.05).0;
            (f(&up) - f(&dn)) / (2.0 * h)
        })
        .collect();
    // Gradients are O(1/rows): compare them scaled by rows.
    let scaled: Vec<f32> = grad.iter().map(|g| g * rows as f32).collect();
    let fd_scaled: Vec<f64> = fd.iter().map(|g| g * rows as f64).collect();
    assert_close("ppo policy gradient vs finite differences", &scaled, &fd_scaled, 1e-4);
    assert_eq!(grad[a], 0.0, "clamped log σ passes no gradient");

    // The value loss, plain and clipped, by finite differences.
    let m = 29;
    let v = rand_vec(m, -1.0, 1.0, 330);
    let ret = rand_vec(m, -1.0, 1.0, 331);
    let v_old: Vec<f32> = v.iter().zip(rand_vec(m, -0.5, 0.5, 332)).map(|(a, b)| a + b).collect();
    for clip in [None, Some(0.2f32)] {
        let loss64 = |vv: &[f64]| -> Vec<f64> {
            (0..m)
                .map(|i| {
                    let plain = 0.5 * (vv[i] - ret[i] as f64).powi(2);
                    match clip {
                        None => plain,
                        Some(c) => {
                            let vc = v_old[i] as f64
                                + (vv[i] - v_old[i] as f64).clamp(-c as f64, c as f64);
                            plain.max(0.5 * (vc - ret[i] as f64).powi(2))
                        }
                    }
                })
                .collect()
        };
        let [vb, rb, ob] = [&v, &ret, &v_old].map(|x| be.upload(x).unwrap());
        let (gb, lb) = (be.zeros(m).unwrap(), be.zeros(m).unwrap());
        be.ppo_value_loss(
            PpoValueLoss { rows: m, clip, coef: 0.5 },
            View::new(&vb, 0, m),
            View::new(&rb, 0, m),
            View::new(&ob, 0, m),
            View::new(&gb, 0, m),
            View::new(&lb, 0, m),
        )
        .unwrap();
        let v64 = to_f64(&v);
        assert_close(
            &format!("value loss clip={clip:?}"),
            &be.read(View::new(&lb, 0, m)).unwrap(),
            &loss64(&v64),
            1e-5,
        );
        let fd: Vec<f64> = (0..m)
            .map(|i| {
                let (mut up, mut dn) = (v64.clone(), v64.clone());
                up[i] += 1e-6;
                dn[i] -= 1e-6;
                0.5 * (loss64(&up)[i] - loss64(&dn)[i]) / 2e-6 // coef / rows · ∂, × rows below
            })
            .collect();
        let got: Vec<f32> =
            be.read(View::new(&gb, 0, m)).unwrap().iter().map(|g| g * m as f32).collect();
        assert_close(&format!("value gradient clip={clip:?}"), &got, &fd, 1e-4);
    }

    // Bootstrapping: truncated-only rows add γV(s_final); terminated ones never do.
    let k = 8;
    let r = rand_vec(k, -1.0, 1.0, 340);
    let vf = rand_vec(k, 1.0, 2.0, 341);
    let term: Vec<f32> = (0..k).map(|i| (i % 4 == 3) as u8 as f32).collect();
    let trunc: Vec<f32> = (0..k).map(|i| (i % 2 == 1) as u8 as f32).collect();
    let [rb, mb, tb, vb] = [&r, &term, &trunc, &vf].map(|x| be.upload(x).unwrap());
    let (orb, odb) = (be.zeros(k).unwrap(), be.zeros(k).unwrap());
    let w = |b| View::new(b, 0, k);
    be.bootstrap_reward(0.9, w(&rb), w(&mb), w(&tb), w(&vb), w(&orb), w(&odb)).unwrap();
    let want_r: Vec<f64> = (0..k)
        .map(|i| r[i] as f64 + if i % 2 == 1 && i % 4 != 3 { 0.9 * vf[i] as f64 } else { 0.0 })
        .collect();
    assert_close("bootstrap reward", &be.read(w(&orb)).unwrap(), &want_r, 1e-6);
    let want_d: Vec<f64> = (0..k).map(|i| (i % 2 == 1) as u8 as f64).collect();
    assert_close("bootstrap done", &be.read(w(&odb)).unwrap(), &want_d, 0.0);

    // The running normaliser over three batches (one taller than a workgroup), then normalize.
    let d = 4;
    let mut host = Normalizer::new(d);
    let st: Vec<f32> = std::iter::once(host.count as f32).chain([0.0; 4]).chain([1.0; 4]).collect();
    let sb = be.upload(&st).unwrap();
    for (i, rows) in [5usize, 300, 1].into_iter().enumerate() {
        let x = rand_vec(rows * d, -2.0 + i as f32, 3.0, 350 + i as u32);
        let xb = be.upload(&x).unwrap();
        be.moments_update(rows, d, View::new(&xb, 0, rows * d), View::new(&sb, 0, 1 + 2 * d))
            .unwrap();
        host.observe(&x);
    }
    let want: Vec<f64> = std::iter::once(host.count)
        .chain(host.mean.iter().copied())
        .chain(host.var.iter().copied())
        .collect();
    assert_close("moments_update", &be.read(View::new(&sb, 0, 1 + 2 * d)).unwrap(), &want, 1e-5);
    let x = rand_vec(6 * d, -30.0, 30.0, 360);
    let (xb, yb) = (be.upload(&x).unwrap(), be.zeros(6 * d).unwrap());
    be.normalize_rows(
        d,
        10.0,
        View::new(&sb, 0, 1 + 2 * d),
        View::new(&xb, 0, 6 * d),
        View::new(&yb, 0, 6 * d),
    )
    .unwrap();
    let want = to_f64(&host.normalize(&x));
    assert_close("normalize_rows", &be.read(View::new(&yb, 0, 6 * d)).unwrap(), &want, 1e-5);
    assert!(want.iter().any(|v| v.abs() == 10.0), "the clip must be exercised");

    // The KL rules. Adapt: above 2·target lowers lr, below target/2 raises it, zero leaves it.
    // Stop: above 1.5·target sets lr to 0, and at or below it leaves lr.
    // A ceiling below 1.5 × lr holds the raise at it.
    let adapt = KlRule::Adapt { target: 0.01, max_lr: swarmrl::backend::KL_LR_MAX };
    let capped = KlRule::Adapt { target: 0.01, max_lr: 1.2e-3 };
    let stop = KlRule::Stop(0.01);
    for (rule, kl, lr, want) in [
        (adapt, 0.05f32, 1e-3f32, 1e-3 / 1.5),
        (adapt, 0.001, 1e-3, 1.5e-3),
        (capped, 0.001, 1e-3, 1.2e-3),
        (capped, 0.05, 1e-3, 1e-3 / 1.5),
        (adapt, 0.001, 9e-3, 1e-2),
        (adapt, 0.0, 1e-3, 1e-3),
        (adapt, 0.05, 1e-5, 1e-5),
        (stop, 0.0151, 1e-3, 0.0),
        (stop, 0.0149, 1e-3, 1e-3),
        (stop, 0.001, 1e-3, 1e-3),
    ] {
        let (kb, lb) = (be.upload(&[kl]).unwrap(), be.upload(&[lr]).unwrap());
        be.kl_adapt(rule, View::new(&kb, 0, 1), View::new(&lb, 0, 1)).unwrap();
        let got = be.read(View::new(&lb, 0, 1)).unwrap();
        let what = format!("kl_adapt {rule:?} kl={kl}");
        if want == 0.0 {
            // The stop writes 0 itself, which Adam reads as "skip".
            assert_eq!(got, [0.0], "{what}");
        } else {
            assert_close(&what, &got, &[want], 1e-6);
        }
    }
}

/// `SWARMRL_TEST_SEED` when set, so a failure seen on another seed can be rerun, else `default`.
fn test_seed(default: u64) -> u64 {
    std::env::var("SWARMRL_TEST_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// The GPU against the CPU backend directly, op by op, on shapes drawn at random (seed
/// `SWARMRL_TEST_SEED`, else fixed, printed on failure): 1, odd sizes and sizes above the
/// 64-wide tile come up among them. Both must agree to 1e-4 of the result's largest magnitude
/// (elementwise relative error is not defined where a sum cancels to near zero).
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_matches_cpu_on_random_shapes() {
    let gpu = common::gpu();
    let cpu = common::cpu();
    let seed = test_seed(2026);
    let mut s = rng::Stream::new(seed, rng::stream::TEST);
    let mut dim = |hi: u32| 1 + s.below(hi) as usize;
    let mut shapes: Vec<(usize, usize, usize)> = vec![(1, 1, 1)];
    shapes.extend((0..15).map(|_| (dim(300), dim(200), dim(200))));
    let agree = |what: &str, c: &[f32], g: &[f32]| {
        let scale = c.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = c.iter().zip(g).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(scale > 0.0 || c.is_empty(), "{what}: the CPU result is all zero (seed {seed})");
        assert!(err <= 1e-4 * scale, "{what}: |gpu − cpu| {err:.2e} of {scale:.2e} (seed {seed})");
    };
    for (k, &(batch, inp, out)) in shapes.iter().enumerate() {
        for (ai, &act) in ACTS.iter().enumerate() {
            let tag = 5000 + (k * 4 + ai) as u32 * 8;
            let x = rand_vec(batch * inp, -1.0, 1.0, tag);
            let w = rand_vec(out * inp, -0.5, 0.5, tag + 1);
            let b = rand_vec(out, -0.5, 0.5, tag + 2);
            let dy = rand_vec(batch * out, -1.0, 1.0, tag + 3);
            let l = Linear { batch, inp, out, act };
            let name = format!("{act:?} {batch}x{inp}x{out}");
            fn both<B: Backend>(
                be: &B,
                l: Linear,
                x: &[f32],
                w: &[f32],
                b: &[f32],
                dy: &[f32],
            ) -> [Vec<f32>; 4] {
                let (xb, wb, bb, dyb) = (
                    be.upload(x).unwrap(),
                    be.upload(w).unwrap(),
                    be.upload(b).unwrap(),
                    be.upload(dy).unwrap(),
                );
                let yb = be.zeros(dy.len()).unwrap();
                let (dxb, gb) = (be.zeros(x.len()).unwrap(), be.zeros(w.len() + b.len()).unwrap());
                let v = |buf, n| View::new(buf, 0, n);
                be.linear_forward(
                    l,
                    v(&xb, x.len()),
                    v(&wb, w.len()),
                    v(&bb, b.len()),
                    v(&yb, dy.len()),
                )
                .unwrap();
                be.linear_backward(
                    l,
                    LinearBackward {
                        x: v(&xb, x.len()),
                        w: v(&wb, w.len()),
                        y: v(&yb, dy.len()),
                        dy: v(&dyb, dy.len()),
                        dx: Some(v(&dxb, x.len())),
                        grads: Some((View::new(&gb, 0, w.len()), View::new(&gb, w.len(), b.len()))),
                        accumulate: false,
                    },
                )
                .unwrap();
                let g = be.read(v(&gb, w.len() + b.len())).unwrap();
                [
                    be.read(v(&yb, dy.len())).unwrap(),
                    g[..w.len()].to_vec(),
                    g[w.len()..].to_vec(),
                    be.read(v(&dxb, x.len())).unwrap(),
                ]
            }
            let c = both(&cpu, l, &x, &w, &b, &dy);
            let g = both(gpu, l, &x, &w, &b, &dy);
            for (i, part) in ["y", "dW", "db", "dx"].iter().enumerate() {
                agree(&format!("{part} {name}"), &c[i], &g[i]);
            }
        }
    }
}

/// The GPU against the CPU backend directly for the update's other ops, on sizes drawn at
/// random (seed `SWARMRL_TEST_SEED`): column sums, the sum of squares, three clipped Adam steps
/// with weight decay, Polyak, MSE and its gradient, and the tanh-Gaussian sample, log-prob and
/// backward. Each result agrees with the CPU's to 1e-4 of its largest magnitude, but for Adam's
/// rare ill-conditioned elements: where the clipped gradient and the decay term cancel to about
/// eps = 1e-8, the update g/(|g| + eps) turns a one-ulp difference in g (the two backends may
/// round a multiply-add differently) into a percent of a step. Seed 2027 has one such element in
/// 69768, 1.4e-4 of 1 apart, where the others agree to 1e-7; Adam may have one in 10⁴ beyond
/// 1e-4, and none beyond 1e-3.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_matches_cpu_on_the_update_ops() {
    let gpu = common::gpu();
    let cpu = common::cpu();
    let seed = test_seed(2027);
    let mut s = rng::Stream::new(seed, rng::stream::TEST + 1);
    fn run<B: Backend>(
        be: &B,
        rows: usize,
        cols: usize,
        n: usize,
        dim: usize,
        tag: u32,
    ) -> Vec<Vec<f32>> {
        let v = |buf, len| View::new(buf, 0, len);
        let mut out = Vec::new();
        // Column sums and the sum of squares of a [rows, cols] matrix.
        let x = be.upload(&rand_vec(rows * cols, -1.0, 1.0, tag)).unwrap();
        let sums = be.zeros(cols).unwrap();
        be.column_sums(v(&x, rows * cols), rows, cols, 0.5, v(&sums, cols)).unwrap();
        let ss = be.zeros(1).unwrap();
        be.sum_squares(v(&x, rows * cols), v(&ss, 1)).unwrap();
        out.push(be.read(v(&sums, cols)).unwrap());
        out.push(be.read(v(&ss, 1)).unwrap());
        // Adam, clipped to norm 1 with weight decay, three steps on n parameters; then Polyak.
        let p = be.upload(&rand_vec(n, -1.0, 1.0, tag + 1)).unwrap();
        let (m, vv, g) = (be.zeros(n).unwrap(), be.zeros(n).unwrap(), be.zeros(n).unwrap());
        for t in 1..=3u32 {
            be.write(v(&g, n), &rand_vec(n, -2.0, 2.0, tag + 10 + t)).unwrap();
            be.sum_squares(v(&g, n), v(&ss, 1)).unwrap();
            let step = AdamStep {
                lr: 1e-2,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: 0.01,
                t,
                max_grad_norm: Some(1.0),
                lr_scale: 0.5,
            };
            be.adam(
                step,
                AdamBuffers {
                    params: v(&p, n),
                    grads: v(&g, n),
                    m: v(&m, n),
                    v: v(&vv, n),
                    grad_sumsq: Some(v(&ss, 1)),
                    lr: None,
                },
            )
            .unwrap();
        }
        out.push(be.read(v(&p, n)).unwrap());
        let target = be.upload(&rand_vec(n, -1.0, 1.0, tag + 2)).unwrap();
        be.polyak(0.05, v(&p, n), v(&target, n)).unwrap();
        out.push(be.read(v(&target, n)).unwrap());
        // MSE of rows predictions and its gradient.
        let pred = be.upload(&rand_vec(rows, -3.0, 3.0, tag + 3)).unwrap();
        let want = be.upload(&rand_vec(rows, -3.0, 3.0, tag + 4)).unwrap();
        let (grad, loss) = (be.zeros(rows).unwrap(), be.zeros(1).unwrap());
        be.mse(v(&pred, rows), v(&want, rows), 1.0, v(&grad, rows), v(&loss, 1)).unwrap();
        out.push(be.read(v(&grad, rows)).unwrap());
        out.push(be.read(v(&loss, 1)).unwrap());
        // The tanh-Gaussian policy head on [rows, 2·dim]: sample, log-prob, and backward.
        let d = TanhGaussian {
            batch: rows,
            dim,
            log_std_min: -5.0,
            log_std_max: 2.0,
            seed: tag as u64,
            stream: 3,
            counter: 17,
            squash: Squash::Tanh,
        };
        let head = be.upload(&rand_vec(rows * 2 * dim, -2.0, 1.5, tag + 5)).unwrap();
        let (a, lp, xi) =
            (be.zeros(rows * dim).unwrap(), be.zeros(rows).unwrap(), be.zeros(rows * dim).unwrap());
        be.tanh_gaussian_sample(
            d,
            v(&head, rows * 2 * dim),
            v(&a, rows * dim),
            v(&lp, rows),
            v(&xi, rows * dim),
        )
        .unwrap();
        let da = be.upload(&rand_vec(rows * dim, -1.0, 1.0, tag + 6)).unwrap();
        let dlp = be.upload(&rand_vec(rows, -1.0, 1.0, tag + 7)).unwrap();
        let dhead = be.zeros(rows * 2 * dim).unwrap();
        be.tanh_gaussian_backward(
            d,
            v(&head, rows * 2 * dim),
            v(&xi, rows * dim),
            v(&a, rows * dim),
            v(&da, rows * dim),
            v(&dlp, rows),
            v(&dhead, rows * 2 * dim),
        )
        .unwrap();
        out.push(be.read(v(&a, rows * dim)).unwrap());
        out.push(be.read(v(&lp, rows)).unwrap());
        out.push(be.read(v(&dhead, rows * 2 * dim)).unwrap());
        // The clipped Gaussian's sample on the same head.
        let clipped = TanhGaussian { squash: Squash::Clip, ..d };
        be.tanh_gaussian_sample(
            clipped,
            v(&head, rows * 2 * dim),
            v(&a, rows * dim),
            v(&lp, rows),
            v(&xi, rows * dim),
        )
        .unwrap();
        out.push(be.read(v(&a, rows * dim)).unwrap());
        out.push(be.read(v(&lp, rows)).unwrap());
        out
    }
    let names = [
        "column sums",
        "sum of squares",
        "adam",
        "polyak",
        "mse grad",
        "mse loss",
        "tanh-gaussian action",
        "log-prob",
        "head gradient",
        "clipped-gaussian action",
        "clipped log-prob",
    ];
    for k in 0..8 {
        let (rows, cols) = (1 + s.below(700) as usize, 1 + s.below(300) as usize);
        let (n, dim) = (1 + s.below(70_000) as usize, 1 + s.below(8) as usize);
        let tag = 7000 + 20 * k;
        let (c, g) = (run(&cpu, rows, cols, n, dim, tag), run(gpu, rows, cols, n, dim, tag));
        for (i, name) in names.iter().enumerate() {
            let scale = c[i].iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let diffs: Vec<f32> = c[i].iter().zip(&g[i]).map(|(a, b)| (a - b).abs()).collect();
            let err = diffs.iter().fold(0.0f32, |m, &d| m.max(d));
            let what = format!("{name}, rows {rows} cols {cols} n {n} dim {dim} (seed {seed})");
            assert!(scale > 0.0, "{what}: the CPU result is all zero");
            if *name == "adam" {
                let beyond = diffs.iter().filter(|&&d| d > 1e-4 * scale).count();
                assert!(beyond <= c[i].len() / 10_000, "{what}: {beyond} elements beyond 1e-4");
                assert!(err <= 1e-3 * scale, "{what}: |gpu − cpu| {err:.2e} of {scale:.2e}");
            } else {
                assert!(err <= 1e-4 * scale, "{what}: |gpu − cpu| {err:.2e} of {scale:.2e}");
            }
        }
    }
}

/// The GPU's layer norm against the CPU's, op by op, on random inputs of odd shapes (13 × 37
/// first): y, the stats, dz and dγ, dβ written, accumulated and not asked for (the grads view
/// then keeps its values). Each result agrees with the CPU's to 1e-5 of its largest magnitude
/// (at least 1): both compute the same f32 formulas in the same order, but for the GPU's tanh and
/// square root, which may round differently.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_layer_norm_matches_cpu() {
    let gpu = common::gpu();
    let cpu = common::cpu();
    let seed = test_seed(2028);
    let mut s = rng::Stream::new(seed, rng::stream::TEST);
    let mut shapes = vec![(13usize, 37usize), (1, 1), (256, 256)];
    shapes.extend((0..4).map(|_| (1 + s.below(300) as usize, 1 + s.below(200) as usize)));
    let mut worst = 0.0f32;
    let mut agree = |what: &str, c: &[f32], g: &[f32]| {
        assert_eq!(c.len(), g.len(), "{what}: length");
        let scale = c.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let err = c.iter().zip(g).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        worst = worst.max(err / scale);
        assert!(err <= 1e-5 * scale, "{what}: |gpu − cpu| {err:.2e} of {scale:.2e} (seed {seed})");
    };
    fn run<B: Backend>(
        be: &B,
        ln: LayerNorm,
        z: &[f32],
        gb: &[f32],
        dy: &[f32],
        old: &[f32],
        mode: &str,
    ) -> [Vec<f32>; 4] {
        let n = z.len();
        let (zb, gbb, dyb, gr) = (
            be.upload(z).unwrap(),
            be.upload(gb).unwrap(),
            be.upload(dy).unwrap(),
            be.upload(old).unwrap(),
        );
        let (yb, sb, dzb) =
            (be.zeros(n).unwrap(), be.zeros(2 * ln.rows).unwrap(), be.zeros(n).unwrap());
        let v = |b, len| View::new(b, 0, len);
        be.layer_norm(ln, v(&zb, n), v(&gbb, gb.len()), v(&yb, n), v(&sb, 2 * ln.rows)).unwrap();
        let io = LayerNormBackward {
            z: v(&zb, n),
            gamma_beta: v(&gbb, gb.len()),
            y: v(&yb, n),
            stats: v(&sb, 2 * ln.rows),
            dy: v(&dyb, n),
            dz: v(&dzb, n),
            grads: (mode != "none").then(|| v(&gr, old.len())),
            accumulate: mode == "accumulate",
        };
        be.layer_norm_backward(ln, io).unwrap();
        [
            be.read(v(&yb, n)).unwrap(),
            be.read(v(&sb, 2 * ln.rows)).unwrap(),
            be.read(v(&dzb, n)).unwrap(),
            be.read(v(&gr, old.len())).unwrap(),
        ]
    }
    for (k, &(rows, width)) in shapes.iter().enumerate() {
        for (ai, &act) in ACTS.iter().enumerate() {
            let tag = 7000 + (k * 4 + ai) as u32 * 8;
            let z = rand_vec(rows * width, -2.0, 2.0, tag);
            let gb = rand_vec(2 * width, -1.0, 1.5, tag + 1);
            let dy = rand_vec(rows * width, -1.0, 1.0, tag + 2);
            let old = rand_vec(2 * width, -1.0, 1.0, tag + 3);
            let ln = LayerNorm::new(rows, width, act);
            for mode in ["write", "accumulate", "none"] {
                let c = run(&cpu, ln, &z, &gb, &dy, &old, mode);
                let g = run(gpu, ln, &z, &gb, &dy, &old, mode);
                for (i, part) in ["y", "stats", "dz", "dγ, dβ"].iter().enumerate() {
                    agree(&format!("{part} ({mode}) {act:?} {rows}x{width}"), &c[i], &g[i]);
                }
                if mode == "none" {
                    assert_eq!(g[3], old, "no grads asked for: the view keeps its values");
                }
            }
        }
    }
    eprintln!("layer norm, gpu against cpu: worst |gpu − cpu| / max(1, |cpu|) {worst:.1e}");
}
