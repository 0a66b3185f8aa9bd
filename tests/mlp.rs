//! The MLP as a whole: gradients against f64 finite differences, export layout, the generator's
//! bit-exactness across backends, determinism, and a small regression that must converge.

mod common;

use common::{assert_close, rand_vec, to_f64};
use swarmrl::backend::{Activation, Backend, CpuBackend, View};
use swarmrl::nn::{Adam, AdamConfig, Init, Mlp, MlpSpec};
use swarmrl::rng;

/// The MLP in f64 on the host, reading the same flat layout.
fn forward64(spec: &MlpSpec, p: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
    let layers = Mlp::<CpuBackend>::layout(spec);
    let mut h = x.to_vec();
    for ly in &layers {
        let mut y = vec![0.0; batch * ly.out];
        for r in 0..batch {
            for o in 0..ly.out {
                let mut z = p[ly.b_off + o];
                for i in 0..ly.inp {
                    z += h[r * ly.inp + i] * p[ly.w_off + o * ly.inp + i];
                }
                y[r * ly.out + o] = match ly.act {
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
                };
            }
        }
        h = y;
    }
    h
}

/// dL/dθ and dL/dx of L = Σ c ⊙ f(x) match f64 central differences, for every activation.
fn mlp_gradients_match_finite_differences<B: Backend>(be: &B) {
    for (k, act) in [Activation::Relu, Activation::Tanh, Activation::Elu, Activation::Identity]
        .into_iter()
        .enumerate()
    {
        let spec = MlpSpec::new(&[5, 9, 7, 3], act, Activation::Tanh);
        let batch = 6;
        let net = Mlp::new(be, spec.clone(), Init::TorchDefault, 11 + k as u64, rng::stream::INIT)
            .unwrap();
        let x = rand_vec(batch * 5, -1.0, 1.0, 200 + k as u32);
        let c = rand_vec(batch * 3, -1.0, 1.0, 210 + k as u32);
        let xb = be.upload(&x).unwrap();
        let dxb = be.zeros(x.len()).unwrap();
        let mut cache = net.cache(be, batch).unwrap();
        net.forward(be, View::new(&xb, 0, x.len()), batch, &mut cache).unwrap();
        be.write(cache.output_grad(), &c).unwrap();
        net.backward(
            be,
            View::new(&xb, 0, x.len()),
            &mut cache,
            Some(View::new(&dxb, 0, x.len())),
            false,
        )
        .unwrap();
        let grads = be.read(net.grads_view()).unwrap();
        let dx = be.read(View::new(&dxb, 0, x.len())).unwrap();

        let p = to_f64(&be.read(net.params_view()).unwrap());
        let x64 = to_f64(&x);
        let loss = |p: &[f64], x: &[f64]| -> f64 {
            forward64(&spec, p, x, batch).iter().zip(&c).map(|(y, &c)| y * c as f64).sum()
        };
        let h = 1e-6;
        let fd_p: Vec<f64> = (0..p.len())
            .map(|j| {
                let (mut a, mut b) = (p.clone(), p.clone());
                a[j] += h;
                b[j] -= h;
                (loss(&a, &x64) - loss(&b, &x64)) / (2.0 * h)
            })
            .collect();
        let fd_x: Vec<f64> = (0..x64.len())
            .map(|j| {
                let (mut a, mut b) = (x64.clone(), x64.clone());
                a[j] += h;
                b[j] -= h;
                (loss(&p, &a) - loss(&p, &b)) / (2.0 * h)
            })
            .collect();
        assert_close(&format!("dL/dθ ({act:?})"), &grads, &fd_p, 1e-3);
        assert_close(&format!("dL/dx ({act:?})"), &dx, &fd_x, 1e-3);
    }
}

/// y = sin(x) on [−π, π] with a 1-32-32-1 tanh MLP and Adam: the loss must fall 20-fold.
fn regression_converges<B: Backend>(be: &B) -> Vec<f32> {
    let spec = MlpSpec::new(&[1, 32, 32, 1], Activation::Tanh, Activation::Identity);
    let net = Mlp::new(be, spec, Init::TorchDefault, 5, rng::stream::INIT).unwrap();
    let mut opt = Adam::new(be, AdamConfig::new(1e-2), net.num_params()).unwrap();
    let batch = 64;
    let xs: Vec<f32> = (0..batch).map(|i| -3.0 + 6.0 * i as f32 / (batch - 1) as f32).collect();
    let ys: Vec<f32> = xs.iter().map(|x| x.sin()).collect();
    let xb = be.upload(&xs).unwrap();
    let yb = be.upload(&ys).unwrap();
    let loss = be.zeros(1).unwrap();
    let mut cache = net.cache(be, batch).unwrap();
    let mut curve = Vec::new();
    for step in 0..300 {
        let x = View::new(&xb, 0, batch);
        net.forward(be, x, batch, &mut cache).unwrap();
        be.mse(
            cache.output(),
            View::new(&yb, 0, batch),
            1.0,
            cache.output_grad(),
            View::new(&loss, 0, 1),
        )
        .unwrap();
        net.backward(be, x, &mut cache, None, false).unwrap();
        opt.step(be, net.params_view(), net.grads_view()).unwrap();
        if step % 20 == 0 || step == 299 {
            curve.push(be.read(View::new(&loss, 0, 1)).unwrap()[0]);
        }
    }
    let (first, last) = (curve[0], *curve.last().unwrap());
    assert!(last < first / 20.0 && last < 0.02, "regression did not converge: {curve:?}");
    curve
}

fn regression_converges_test<B: Backend>(be: &B) {
    regression_converges(be);
}

backend_suite!(mlp_gradients_match_finite_differences, regression_converges_test);

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_and_cpu_loss_curves_agree() {
    let gpu = common::gpu();
    let a = regression_converges(&common::cpu());
    let b = regression_converges(gpu);
    // f32 sums in different orders drift apart once Adam jitters around the minimum (loss below
    // ~1e-3), so the curves are compared point by point until then; both must converge anyway.
    let mut compared = 0;
    for (i, (x, y)) in a.iter().zip(&b).enumerate().take_while(|(_, (x, _))| **x > 1e-3) {
        assert!(
            (x - y).abs() <= 1e-3 * x.abs(),
            "curves diverge at point {i}: cpu {a:?} gpu {b:?}"
        );
        compared += 1;
    }
    assert!(compared >= 4, "too few points compared: {a:?}");
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn generator_is_bit_identical_on_gpu() {
    let gpu = common::gpu();
    let n = 4 * 5000 + 3;
    let buf = gpu.zeros(n).unwrap();
    let seed = 0xDEAD_BEEF_1234_5678u64;
    gpu.hash_fill(View::new(&buf, 0, n), seed, rng::stream::REPLAY, 77).unwrap();
    let bits = gpu.read_bits(View::new(&buf, 0, n)).unwrap();
    for (i, &b) in bits.iter().enumerate() {
        let want = rng::hash(seed, rng::stream::REPLAY, 77 + (i / 4) as u32)[i % 4];
        assert_eq!(b, want, "hash lane {i} differs");
    }
    let normals = gpu.zeros(1000).unwrap();
    gpu.normal_fill(View::new(&normals, 0, 1000), 0.5, seed, rng::stream::EXPLORE, 3).unwrap();
    let got = gpu.read(View::new(&normals, 0, 1000)).unwrap();
    let want: Vec<f64> = (0..1000)
        .map(|i| 0.5 * rng::normal2(seed, rng::stream::EXPLORE, 3 + i)[0] as f64)
        .collect();
    assert_close("normal_fill", &got, &want, 1e-5);
}

#[test]
fn cpu_reruns_are_bitwise_identical() {
    let a = regression_converges(&common::cpu());
    let b = regression_converges(&common::cpu());
    assert_eq!(
        a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
}

#[test]
fn export_layout_is_torch_sequential() {
    let be = common::cpu();
    let spec = MlpSpec::new(&[3, 4, 2], Activation::Relu, Activation::Identity);
    let net = Mlp::new(&be, spec, Init::TorchDefault, 1, rng::stream::INIT).unwrap();
    let sd = net.state_dict(&be).unwrap();
    let names: Vec<(&str, &[usize])> =
        sd.iter().map(|(n, s, _)| (n.as_str(), s.as_slice())).collect();
    assert_eq!(
        names,
        vec![
            ("0.weight", &[4usize, 3][..]),
            ("0.bias", &[4][..]),
            ("2.weight", &[2, 4][..]),
            ("2.bias", &[2][..])
        ]
    );
    // Torch-default bounds: |w| ≤ 1/√fan_in.
    assert!(sd[0].2.iter().all(|w| w.abs() <= 1.0 / 3f32.sqrt()));
    assert!(sd[2].2.iter().all(|w| w.abs() <= 0.5) && sd[2].2.iter().any(|w| w.abs() > 0.05));
}

#[test]
fn orthogonal_init_is_orthogonal() {
    let spec = MlpSpec::new(&[8, 16, 3], Activation::Tanh, Activation::Identity);
    let p = Mlp::<CpuBackend>::init_params(
        &spec,
        Init::Orthogonal { hidden_gain: 2f32.sqrt(), output_gain: 0.01 },
        3,
        rng::stream::INIT,
    )
    .unwrap();
    let ly = Mlp::<CpuBackend>::layout(&spec);
    // W0 is 16×8: its 8 columns are orthonormal × √2.
    let w = &p[ly[0].w_off..ly[0].b_off];
    for a in 0..8 {
        for b in 0..8 {
            let dot: f32 = (0..16).map(|r| w[r * 8 + a] * w[r * 8 + b]).sum();
            let want = if a == b { 2.0 } else { 0.0 };
            assert!((dot - want).abs() < 1e-4, "columns {a},{b}: {dot}");
        }
    }
    assert!(p[ly[0].b_off..ly[0].b_off + 16].iter().all(|&b| b == 0.0));
}

#[test]
fn input_shape_mismatch_is_an_error() {
    let be = common::cpu();
    let net = Mlp::new(
        &be,
        MlpSpec::new(&[3, 4, 1], Activation::Relu, Activation::Identity),
        Init::TorchDefault,
        1,
        0,
    )
    .unwrap();
    let x = be.zeros(10).unwrap();
    let mut cache = net.cache(&be, 5).unwrap();
    let e = net.forward(&be, View::new(&x, 0, 10), 5, &mut cache).unwrap_err();
    assert!(e.to_string().contains("expected batch 5 × 3 inputs"), "{e}");
    let e = net.forward(&be, View::new(&x, 0, 9), 3, &mut net.cache(&be, 2).unwrap()).unwrap_err();
    assert!(e.to_string().contains("exceeds the cache's capacity"), "{e}");
}
