//! The MLP as a whole: gradients against f64 finite differences, export layout, the generator's
//! bit-exactness across backends, determinism, and a small regression that must converge. Nets
//! with LayerNorm in their hidden layers are checked against f64 finite differences and against
//! PyTorch autograd on fixed weights (`tests/fixtures/layer_norm_oracle.json`, written by
//! `tests/py/gen_layer_norm_oracle.py`; the ignored twin reruns the generator and checks the
//! committed fixture is what it prints).

mod common;

use common::{assert_close, f64s, rand_vec, to_f64};
use serde_json::Value;
use swarmrl::backend::{Activation, Backend, CpuBackend, LayerNorm, View};
use swarmrl::nn::{Adam, AdamConfig, Init, Mlp, MlpSpec};
use swarmrl::rng;

const LN_FIXTURE: &str = include_str!("fixtures/layer_norm_oracle.json");

/// The MLP in f64 on the host, reading the same flat layout; a layer with a norm normalises
/// each row of its pre-activations (biased variance, eps as PyTorch's) before the activation.
fn forward64(spec: &MlpSpec, p: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
    let layers = Mlp::<CpuBackend>::layout(spec);
    let mut h = x.to_vec();
    for ly in &layers {
        let mut y = vec![0.0; batch * ly.out];
        for r in 0..batch {
            let mut zs: Vec<f64> = (0..ly.out)
                .map(|o| {
                    let mut z = p[ly.b_off + o];
                    for i in 0..ly.inp {
                        z += h[r * ly.inp + i] * p[ly.w_off + o * ly.inp + i];
                    }
                    z
                })
                .collect();
            if let Some(g) = ly.ln_off {
                let n = ly.out as f64;
                let mean = zs.iter().sum::<f64>() / n;
                let var = zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n;
                let rstd = 1.0 / (var + LayerNorm::DEFAULT_EPS as f64).sqrt();
                for (o, z) in zs.iter_mut().enumerate() {
                    *z = p[g + o] * (*z - mean) * rstd + p[g + ly.out + o];
                }
            }
            for (o, &z) in zs.iter().enumerate() {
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
    regression_with(be, MlpSpec::new(&[1, 32, 32, 1], Activation::Tanh, Activation::Identity))
}

/// The sin regression with the network `spec`; returns the loss every 20 steps.
fn regression_with<B: Backend>(be: &B, spec: MlpSpec) -> Vec<f32> {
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

backend_suite!(
    mlp_gradients_match_finite_differences,
    regression_converges_test,
    layer_norm_mlp_gradients_match_finite_differences,
    layer_norm_mlp_matches_torch_autograd,
    layer_norm_regression_converges,
);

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

/// The largest |got − want| / max(1, |want|), the measure `assert_close` bounds.
fn worst(got: &[f32], want: &[f64]) -> f64 {
    got.iter().zip(want).fold(0.0, |m, (&g, &w)| m.max((g as f64 - w).abs() / w.abs().max(1.0)))
}

/// One forward and backward pass of L = Σ c ⊙ net(x): (output, dL/dx, dL/dθ). With
/// `accumulate`, the parameter gradients are added to what `net.grads` holds.
fn output_and_grads<B: Backend>(
    be: &B,
    net: &Mlp<B>,
    x: &[f32],
    c: &[f32],
    batch: usize,
    accumulate: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let xb = be.upload(x).unwrap();
    let dxb = be.zeros(x.len()).unwrap();
    let xv = View::new(&xb, 0, x.len());
    let mut cache = net.cache(be, batch).unwrap();
    net.forward(be, xv, batch, &mut cache).unwrap();
    let y = be.read(cache.output()).unwrap();
    be.write(cache.output_grad(), c).unwrap();
    net.backward(be, xv, &mut cache, Some(View::new(&dxb, 0, x.len())), accumulate).unwrap();
    (y, be.read(View::new(&dxb, 0, x.len())).unwrap(), be.read(net.grads_view()).unwrap())
}

/// dL/dθ (γ and β included) and dL/dx of a LayerNorm MLP match f64 central differences, for
/// each hidden activation, on an odd batch, with γ and β moved off their initial 1 and 0.
fn layer_norm_mlp_gradients_match_finite_differences<B: Backend>(be: &B) {
    for (k, act) in [Activation::Relu, Activation::Tanh, Activation::Elu].into_iter().enumerate() {
        let spec = MlpSpec::new(&[5, 9, 7, 3], act, Activation::Identity).with_layer_norm();
        let batch = 7;
        let mut p =
            Mlp::<B>::init_params(&spec, Init::TorchDefault, 31 + k as u64, rng::stream::INIT)
                .unwrap();
        for (l, ly) in Mlp::<B>::layout(&spec).iter().enumerate() {
            let Some(g) = ly.ln_off else { continue };
            let gb = rand_vec(2 * ly.out, -0.5, 0.5, 250 + (k * 4 + l) as u32);
            p[g..g + 2 * ly.out].iter_mut().zip(gb).for_each(|(p, v)| *p += v);
        }
        let net = Mlp::from_params(be, spec.clone(), &p).unwrap();
        let x = rand_vec(batch * 5, -1.0, 1.0, 260 + k as u32);
        let c = rand_vec(batch * 3, -1.0, 1.0, 270 + k as u32);
        let (y, dx, grads) = output_and_grads(be, &net, &x, &c, batch, false);

        let p64 = to_f64(&p);
        let x64 = to_f64(&x);
        assert_close(
            &format!("LN forward ({act:?})"),
            &y,
            &forward64(&spec, &p64, &x64, batch),
            1e-5,
        );
        let loss = |p: &[f64], x: &[f64]| -> f64 {
            forward64(&spec, p, x, batch).iter().zip(&c).map(|(y, &c)| y * c as f64).sum()
        };
        let h = 1e-6;
        let fd = |v: &[f64], f: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
            (0..v.len())
                .map(|j| {
                    let (mut a, mut b) = (v.to_vec(), v.to_vec());
                    a[j] += h;
                    b[j] -= h;
                    (f(&a) - f(&b)) / (2.0 * h)
                })
                .collect()
        };
        let fd_p = fd(&p64, &|p| loss(p, &x64));
        let fd_x = fd(&x64, &|x| loss(&p64, x));
        assert_close(&format!("LN dL/dθ ({act:?})"), &grads, &fd_p, 1e-3);
        assert_close(&format!("LN dL/dx ({act:?})"), &dx, &fd_x, 1e-3);
    }
}

/// The fixture's tensors, in order: (name, shape, values).
fn tensors(v: &Value) -> Vec<(String, Vec<usize>, Vec<f64>)> {
    let shape = |s: &Value| -> Vec<usize> {
        s.as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect()
    };
    v.as_array()
        .unwrap()
        .iter()
        .map(|t| (t[0].as_str().unwrap().to_string(), shape(&t[1]), f64s(&t[2])))
        .collect()
}

/// Each fixture case (ReLU and tanh hidden layers, [5, 7, 6, 3], batch 9) through
/// `Mlp::forward` and `Mlp::backward`: the output, dL/dx and every parameter gradient agree with
/// torch's. The flat layout is torch's named_parameters() order, and `state_dict` names the
/// tensors as torch does. `backward_input` gives the same dL/dx and leaves the gradients alone;
/// `accumulate` adds a second pass's gradients to the first.
fn layer_norm_mlp_matches_torch_autograd<B: Backend>(be: &B) {
    let fixture: Value = serde_json::from_str(LN_FIXTURE).unwrap();
    for c in fixture["cases"].as_array().unwrap() {
        let hidden = Activation::parse(c["hidden"].as_str().unwrap()).unwrap();
        let output = Activation::parse(c["output"].as_str().unwrap()).unwrap();
        let sizes: Vec<usize> =
            c["sizes"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        let batch = c["batch"].as_u64().unwrap() as usize;
        assert_eq!(c["eps"].as_f64().unwrap() as f32, LayerNorm::DEFAULT_EPS);
        let spec = MlpSpec::new(&sizes, hidden, output).with_layer_norm();
        let params = tensors(&c["params"]);
        let flat: Vec<f32> = params.iter().flat_map(|t| t.2.iter().map(|&v| v as f32)).collect();
        let net = Mlp::from_params(be, spec, &flat).unwrap();
        let sd = net.state_dict(be).unwrap();
        let names = |v: &[(String, Vec<usize>, Vec<f64>)]| {
            v.iter().map(|t| (t.0.clone(), t.1.clone())).collect::<Vec<_>>()
        };
        let ours: Vec<(String, Vec<usize>)> =
            sd.iter().map(|t| (t.0.clone(), t.1.clone())).collect();
        assert_eq!(ours, names(&params), "state_dict names and shapes are torch's");
        for (t, want) in sd.iter().zip(&params) {
            assert_close(&format!("state_dict {}", t.0), &t.2, &want.2, 0.0);
        }

        let (x, dy) = (f64s(&c["x"]), f64s(&c["out_grad"]));
        let x: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let dy: Vec<f32> = dy.iter().map(|&v| v as f32).collect();
        let want_grads: Vec<f64> =
            tensors(&c["want_grads"]).into_iter().flat_map(|t| t.2).collect();
        let (want_y, want_dx) = (f64s(&c["want_output"]), f64s(&c["want_dx"]));
        let (y, dx, grads) = output_and_grads(be, &net, &x, &dy, batch, false);
        let what = format!("{hidden:?} hidden");
        eprintln!(
            "{what} on {}: worst error output {:.1e}, dL/dx {:.1e}, dL/dθ {:.1e}",
            be.describe(),
            worst(&y, &want_y),
            worst(&dx, &want_dx),
            worst(&grads, &want_grads)
        );
        assert_close(&format!("{what}: output"), &y, &want_y, TORCH_TOL);
        assert_close(&format!("{what}: dL/dx"), &dx, &want_dx, TORCH_TOL);
        assert_close(&format!("{what}: dL/dθ"), &grads, &want_grads, TORCH_TOL);

        // dL/dx alone: the same values, the parameter gradients untouched.
        let xb = be.upload(&x).unwrap();
        let dxb = be.zeros(x.len()).unwrap();
        let xv = View::new(&xb, 0, x.len());
        let mut cache = net.cache(be, batch + 4).unwrap();
        net.forward(be, xv, batch, &mut cache).unwrap();
        be.write(cache.output_grad(), &dy).unwrap();
        net.backward_input(be, xv, &mut cache, View::new(&dxb, 0, x.len())).unwrap();
        let dx_only = be.read(View::new(&dxb, 0, x.len())).unwrap();
        assert_close(&format!("{what}: backward_input dL/dx"), &dx_only, &want_dx, TORCH_TOL);
        assert_eq!(be.read(net.grads_view()).unwrap(), grads, "{what}: backward_input kept dθ");

        // A second pass with `accumulate` doubles every parameter gradient.
        let (_, _, twice) = output_and_grads(be, &net, &x, &dy, batch, true);
        let want2: Vec<f64> = want_grads.iter().map(|g| 2.0 * g).collect();
        assert_close(&format!("{what}: accumulated dL/dθ"), &twice, &want2, TORCH_TOL);
    }
}

/// The tolerance against torch's float64: |f32 − f64| ≤ 1e-5 · max(1, |f64|). Every value is
/// O(1) and computed in f32 (ε = 6e-8) through three layers of at most 7-term sums, LayerNorm's
/// mean, variance and rsqrt, and its backward's three-term cancellation
/// rstd·(dx̂ − mean dx̂ − x̂·mean(dx̂ x̂)); rounding of a few ε per operation compounds to under
/// 1e-6 (4.4e-7 at worst on the CPU and on lavapipe). The bound leaves a margin for a GPU's tanh
/// and rsqrt, which need not be correctly rounded, while a wrong term is off by far more: the
/// unbiased variance (7/6 of the biased one at width 7) moves x̂ by 8%.
const TORCH_TOL: f64 = 1e-5;

/// Nets without a norm train as before; one with norms trains too: y = sin(x) with a 1-32-32-1
/// tanh MLP with LayerNorm and Adam, the loss falling 20-fold.
fn layer_norm_regression_converges<B: Backend>(be: &B) {
    let spec =
        MlpSpec::new(&[1, 32, 32, 1], Activation::Tanh, Activation::Identity).with_layer_norm();
    regression_with(be, spec);
}

/// The committed fixture is what the generator prints (to float64's last bits, which move with
/// the machine's BLAS): the oracle is torch's, not a hand edit.
#[test]
#[ignore = "needs a Python with torch and numpy (SWARMRL_PYTHON)"]
fn layer_norm_fixture_is_what_torch_prints() {
    common::assert_generator_prints(
        "tests/py/gen_layer_norm_oracle.py",
        LN_FIXTURE,
        "tests/fixtures/layer_norm_oracle.json",
    );
}

/// A LayerNorm net's parameters: γ and β follow each hidden layer's bias, start at 1 and 0, and
/// export under `nn.Sequential(Linear, LayerNorm, act, Linear, LayerNorm, act, Linear)`'s
/// names; the output layer has none. A net without norms keeps its count and layout.
#[test]
fn layer_norm_layout_init_and_export() {
    let be = common::cpu();
    let plain = MlpSpec::new(&[3, 4, 5, 2], Activation::Relu, Activation::Identity);
    assert!(!plain.layer_norm);
    let spec = plain.clone().with_layer_norm();
    assert_eq!(plain.num_params(), 4 * 3 + 4 + 5 * 4 + 5 + 2 * 5 + 2);
    assert_eq!(spec.num_params(), plain.num_params() + 2 * 4 + 2 * 5);
    let ly = Mlp::<CpuBackend>::layout(&spec);
    assert_eq!(ly.iter().map(|l| l.ln_off).collect::<Vec<_>>(), [Some(16), Some(49), None]);
    assert_eq!((ly[1].w_off, ly[2].w_off), (24, 59));
    assert!(Mlp::<CpuBackend>::layout(&plain).iter().all(|l| l.ln_off.is_none()));
    for init in [Init::TorchDefault, Init::Orthogonal { hidden_gain: 1.4, output_gain: 0.01 }] {
        let p = Mlp::<CpuBackend>::init_params(&spec, init, 1, rng::stream::INIT).unwrap();
        assert_eq!(p.len(), spec.num_params());
        // The linear parts draw as they would without norms.
        let q = Mlp::<CpuBackend>::init_params(&plain, init, 1, rng::stream::INIT).unwrap();
        assert_eq!(&p[..16], &q[..16]);
        assert_eq!(&p[24..44], &q[16..36]);
        assert!(p[16..20].iter().all(|&g| g == 1.0) && p[20..24].iter().all(|&b| b == 0.0));
        assert!(p[49..54].iter().all(|&g| g == 1.0) && p[54..59].iter().all(|&b| b == 0.0));
    }
    let net = Mlp::new(&be, spec, Init::TorchDefault, 1, rng::stream::INIT).unwrap();
    let sd = net.state_dict(&be).unwrap();
    let names: Vec<(&str, &[usize])> =
        sd.iter().map(|(n, s, _)| (n.as_str(), s.as_slice())).collect();
    assert_eq!(
        names,
        vec![
            ("0.weight", &[4usize, 3][..]),
            ("0.bias", &[4][..]),
            ("1.weight", &[4][..]),
            ("1.bias", &[4][..]),
            ("3.weight", &[5, 4][..]),
            ("3.bias", &[5][..]),
            ("4.weight", &[5][..]),
            ("4.bias", &[5][..]),
            ("6.weight", &[2, 5][..]),
            ("6.bias", &[2][..]),
        ]
    );
    assert_eq!(sd.iter().map(|t| t.2.len()).sum::<usize>(), net.num_params());
    // A cache of the same sizes without norms is refused rather than run through.
    let plain_net = Mlp::new(&be, plain, Init::TorchDefault, 1, rng::stream::INIT).unwrap();
    let x = be.zeros(6).unwrap();
    let mut cache = plain_net.cache(&be, 2).unwrap();
    let e = net.forward(&be, View::new(&x, 0, 6), 2, &mut cache).unwrap_err();
    assert!(e.to_string().contains("the cache's layer norms are not those of network"), "{e}");
    let e = Mlp::from_params(&be, net.spec.clone(), &[0.0; 53]).err().unwrap();
    assert!(
        e.to_string().contains("53 parameters given") && e.to_string().contains("has 71"),
        "{e}"
    );
}
