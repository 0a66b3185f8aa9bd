//! gSDE's ops (`Backend::sde_log_std`, `sde_sample`, `sde_log_std_backward`) on each backend:
//! against f64 reference maths and finite differences on random inputs of odd shapes, and
//! against PyTorch autograd on fixed weights (`tests/fixtures/sde_oracle.json`, written by
//! `tests/py/gen_sde_oracle.py`: SB3's StateDependentNoiseDistribution in torch, float64). The
//! ignored twin reruns the generator and checks the committed fixture is what it prints. SAC's
//! squashed gSDE policy (`sde_tanh_log_prob`, `sde_tanh_backward`, `sde_noise_backward` with the
//! ops above) is checked the same two ways, against `tests/fixtures/sac_sde_oracle.json` from
//! `tests/py/gen_sac_sde_oracle.py`.

mod common;

use common::{assert_close, cpu, f32s, f64s, rand_vec, to_f64};
use serde_json::Value;
use swarmrl::backend::{ppo_math, Backend, PpoPolicyLoss, Sde, Squash, View, SDE_EPS};
use swarmrl::rng::{stream, Stream};

const FIXTURE: &str = include_str!("fixtures/sde_oracle.json");
const SAC_FIXTURE: &str = include_str!("fixtures/sac_sde_oracle.json");

fn whole<B>(b: &B, len: usize) -> View<'_, B> {
    View::new(b, 0, len)
}

/// log σ_rd(L) in f64: ½ ln(Σ_i f_ri² e^{2L_id} + ε).
fn log_sigma64(f: &[f32], l: &[f64], rows: usize, h: usize, a: usize) -> Vec<f64> {
    let mut out = vec![0.0; rows * a];
    for r in 0..rows {
        for d in 0..a {
            let v: f64 =
                (0..h).map(|i| (f[r * h + i] as f64).powi(2) * (2.0 * l[i * a + d]).exp()).sum();
            out[r * a + d] = 0.5 * (v + SDE_EPS as f64).ln();
        }
    }
    out
}

fn sde_ops_match_reference<B: Backend>(be: &B) {
    let (rows, h, a) = (37, 5, 3);
    let p = Sde { rows, latent: h, dim: a };
    let f = rand_vec(rows * h, -1.0, 1.0, 700);
    let l = rand_vec(h * a, -1.5, 0.5, 701);
    let mut s = Stream::new(702, stream::TEST);
    let z: Vec<f32> = (0..rows * h * a).map(|_| s.normal()).collect();
    let heads = rand_vec(rows * 2 * a, -1.0, 1.0, 703);
    let (fb, lb, zb, hb) = (
        be.upload(&f).unwrap(),
        be.upload(&l).unwrap(),
        be.upload(&z).unwrap(),
        be.upload(&heads).unwrap(),
    );
    be.sde_log_std(p, whole(&fb, rows * h), whole(&lb, h * a), whole(&hb, rows * 2 * a)).unwrap();
    let got = be.read(whole(&hb, rows * 2 * a)).unwrap();
    let ls = log_sigma64(&f, &to_f64(&l), rows, h, a);
    let mut want = to_f64(&heads);
    for r in 0..rows {
        for d in 0..a {
            want[r * 2 * a + a + d] = ls[r * a + d];
        }
    }
    assert_close("sde_log_std: μ kept, log σ(s) written", &got, &want, 1e-5);

    // The exploring action and ξ = ε/σ.
    let (act, xi) = (be.zeros(rows * a).unwrap(), be.zeros(rows * a).unwrap());
    be.sde_sample(
        p,
        Squash::Tanh,
        whole(&fb, rows * h),
        whole(&lb, h * a),
        whole(&zb, rows * h * a),
        whole(&hb, rows * 2 * a),
        whole(&act, rows * a),
        whole(&xi, rows * a),
    )
    .unwrap();
    let (mut want_a, mut want_xi) = (vec![0.0; rows * a], vec![0.0; rows * a]);
    let mut want_clipped = vec![0.0; rows * a];
    for r in 0..rows {
        for d in 0..a {
            let eps: f64 = (0..h)
                .map(|i| {
                    f[r * h + i] as f64
                        * (l[i * a + d] as f64).exp()
                        * z[(r * h + i) * a + d] as f64
                })
                .sum();
            want_a[r * a + d] = (heads[r * 2 * a + d] as f64 + eps).tanh();
            want_clipped[r * a + d] = (heads[r * 2 * a + d] as f64 + eps).clamp(-1.0, 1.0);
            want_xi[r * a + d] = eps / ls[r * a + d].min(2.0).exp();
        }
    }
    assert_close("sde_sample action", &be.read(whole(&act, rows * a)).unwrap(), &want_a, 1e-5);
    assert_close("sde_sample ξ", &be.read(whole(&xi, rows * a)).unwrap(), &want_xi, 1e-4);
    // SB3's PPO clips the same u to the bounds instead, and ξ is unchanged.
    be.sde_sample(
        p,
        Squash::Clip,
        whole(&fb, rows * h),
        whole(&lb, h * a),
        whole(&zb, rows * h * a),
        whole(&hb, rows * 2 * a),
        whole(&act, rows * a),
        whole(&xi, rows * a),
    )
    .unwrap();
    let clipped = want_clipped.iter().filter(|v| v.abs() == 1.0).count();
    assert!(clipped > 0 && clipped < rows * a, "{clipped} of {} actions clipped", rows * a);
    let got = be.read(whole(&act, rows * a)).unwrap();
    assert_close("sde_sample clipped action", &got, &want_clipped, 1e-5);
    assert_close("sde_sample ξ, clipped", &be.read(whole(&xi, rows * a)).unwrap(), &want_xi, 1e-4);

    // The backward pass against finite differences of J(L) = Σ w_rd log σ_rd(L).
    let w = rand_vec(rows * a, -1.0, 1.0, 704);
    let mut g = rand_vec(rows * 2 * a, -1.0, 1.0, 705);
    for r in 0..rows {
        g[r * 2 * a + a..r * 2 * a + 2 * a].copy_from_slice(&w[r * a..(r + 1) * a]);
    }
    let gb = be.upload(&g).unwrap();
    let glb = be.upload(&vec![7.0; h * a]).unwrap(); // overwritten, not accumulated into
    be.sde_log_std_backward(
        p,
        whole(&fb, rows * h),
        whole(&lb, h * a),
        whole(&hb, rows * 2 * a),
        whole(&gb, rows * 2 * a),
        whole(&glb, h * a),
    )
    .unwrap();
    let j = |l: &[f64]| -> f64 {
        log_sigma64(&f, l, rows, h, a).iter().zip(&w).map(|(x, &w)| x * w as f64).sum()
    };
    let l64 = to_f64(&l);
    let fd: Vec<f64> = (0..h * a)
        .map(|k| {
            let (mut up, mut dn) = (l64.clone(), l64.clone());
            up[k] += 1e-6;
            dn[k] -= 1e-6;
            (j(&up) - j(&dn)) / 2e-6
        })
        .collect();
    assert_close(
        "sde_log_std_backward vs finite differences",
        &be.read(whole(&glb, h * a)).unwrap(),
        &fd,
        1e-4,
    );
    let g_after = be.read(whole(&gb, rows * 2 * a)).unwrap();
    for r in 0..rows {
        assert_eq!(
            &g_after[r * 2 * a..r * 2 * a + a],
            &g[r * 2 * a..r * 2 * a + a],
            "μ gradient kept"
        );
        assert!(
            g_after[r * 2 * a + a..r * 2 * a + 2 * a].iter().all(|&v| v == 0.0),
            "log σ gradient consumed"
        );
    }
}

/// The fixture's case through the ops PPO runs: the old policy's σ(s) and its exploring action,
/// then the clipped loss at the current parameters and its gradient through σ(s) into L.
fn sde_matches_torch_autograd<B: Backend>(be: &B) {
    let c: Value = serde_json::from_str(FIXTURE).unwrap();
    let u = |k: &str| c[k].as_u64().unwrap() as usize;
    let (rows, h, a) = (u("rows"), u("latent"), u("dim"));
    let p = Sde { rows, latent: h, dim: a };
    let heads_of = |mu: &[f32]| -> Vec<f32> {
        (0..rows).flat_map(|r| mu[r * a..(r + 1) * a].iter().copied().chain(vec![0.0; a])).collect()
    };
    let f = be.upload(&f32s(&c["features"])).unwrap();
    let l = be.upload(&f32s(&c["log_std"])).unwrap();
    let l_old = be.upload(&f32s(&c["log_std_old"])).unwrap();
    let z = be.upload(&f32s(&c["z"])).unwrap();
    let old = be.upload(&heads_of(&f32s(&c["mu_old"]))).unwrap();
    let new = be.upload(&heads_of(&f32s(&c["mu"]))).unwrap();
    let (fv, hv) = (whole(&f, rows * h), |b| whole(b, rows * 2 * a));
    be.sde_log_std(p, fv, whole(&l_old, h * a), hv(&old)).unwrap();
    let (act, xi) = (be.zeros(rows * a).unwrap(), be.zeros(rows * a).unwrap());
    be.sde_sample(
        p,
        Squash::Tanh,
        fv,
        whole(&l_old, h * a),
        whole(&z, rows * h * a),
        hv(&old),
        whole(&act, rows * a),
        whole(&xi, rows * a),
    )
    .unwrap();
    be.sde_log_std(p, fv, whole(&l, h * a), hv(&new)).unwrap();
    let (old_h, new_h) = (be.read(hv(&old)).unwrap(), be.read(hv(&new)).unwrap());
    let log_sigma = |hs: &[f32]| -> Vec<f32> {
        (0..rows).flat_map(|r| hs[r * 2 * a + a..(r + 1) * 2 * a].to_vec()).collect()
    };
    assert_close("old log σ(s)", &log_sigma(&old_h), &f64s(&c["want_log_sigma_old"]), 1e-5);
    assert_close("log σ(s)", &log_sigma(&new_h), &f64s(&c["want_log_sigma"]), 1e-5);
    assert_close(
        "exploring action",
        &be.read(whole(&act, rows * a)).unwrap(),
        &f64s(&c["want_action"]),
        1e-5,
    );
    let xi_v = be.read(whole(&xi, rows * a)).unwrap();
    assert_close("ξ", &xi_v, &f64s(&c["want_xi"]), 1e-4);

    // log π(u) and the entropy from the ops' σ(s), with u = μ_old + σ_old ξ as PPO stores it.
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let (mut logp, mut ent) = (vec![0.0; rows], vec![0.0; rows]);
    for r in 0..rows {
        for d in 0..a {
            let (mu0, ls0) = (old_h[r * 2 * a + d] as f64, old_h[r * 2 * a + a + d] as f64);
            let (mu, ls) = (new_h[r * 2 * a + d] as f64, new_h[r * 2 * a + a + d] as f64);
            let x = (mu0 + ls0.exp() * xi_v[r * a + d] as f64 - mu) / ls.exp();
            logp[r] += -0.5 * x * x - ls - half_log_2pi;
            ent[r] += 0.5 + half_log_2pi + ls;
        }
    }
    assert_close(
        "log π(u)",
        &logp.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        &f64s(&c["want_logp"]),
        1e-4,
    );
    assert_close(
        "entropy",
        &ent.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        &f64s(&c["want_entropy"]),
        1e-5,
    );

    let loss = PpoPolicyLoss {
        rows,
        dim: a,
        clip: c["clip"].as_f64().unwrap() as f32,
        ent_coef: c["ent_coef"].as_f64().unwrap() as f32,
    };
    let adv = be.upload(&f32s(&c["adv"])).unwrap();
    let (grad, stats, grad_l) =
        (be.zeros(rows * 2 * a).unwrap(), be.zeros(rows * 3).unwrap(), be.zeros(h * a).unwrap());
    be.ppo_policy_loss(
        loss,
        hv(&new),
        hv(&old),
        whole(&xi, rows * a),
        whole(&adv, rows),
        hv(&grad),
        whole(&stats, rows * 3),
    )
    .unwrap();
    be.sde_log_std_backward(p, fv, whole(&l, h * a), hv(&new), hv(&grad), whole(&grad_l, h * a))
        .unwrap();
    let st = be.read(whole(&stats, rows * 3)).unwrap();
    let loss_rows: Vec<f32> = st.chunks(3).map(|s| s[0]).collect();
    assert_close("per-row clipped loss", &loss_rows, &f64s(&c["want_loss_rows"]), 1e-4);
    let clipped = st.chunks(3).filter(|s| s[2] == 1.0).count();
    assert_eq!(clipped as u64, c["clipped_rows"].as_u64().unwrap(), "rows on the clipped side");
    // Gradients are O(1/rows): compare them scaled by rows.
    let scale = |v: Vec<f32>| v.into_iter().map(|g| g * rows as f32).collect::<Vec<_>>();
    let scale64 = |v: Vec<f64>| v.into_iter().map(|g| g * rows as f64).collect::<Vec<_>>();
    let g = be.read(hv(&grad)).unwrap();
    let g_mu: Vec<f32> = (0..rows).flat_map(|r| g[r * 2 * a..r * 2 * a + a].to_vec()).collect();
    assert_close("dL/dμ", &scale(g_mu), &scale64(f64s(&c["want_grad_mu"])), 1e-4);
    assert_close(
        "dL/dL",
        &scale(be.read(whole(&grad_l, h * a)).unwrap()),
        &scale64(f64s(&c["want_grad_log_std"])),
        1e-4,
    );
}

/// SAC's policy in f64: per row, the action a = tanh(μ + ε) and log π with ε = f·(e^L ⊙ Z_r),
/// σ_d² = Σ_i f_i² e^{2L_id} + ε_SB3, and log(1 − tanh²u) in its stable form; `z [rows, H, A]`.
#[allow(clippy::too_many_arguments)]
fn sac_policy64(
    f: &[f32],
    l: &[f64],
    mu: &[f64],
    z: &[f32],
    rows: usize,
    h: usize,
    a: usize,
) -> (Vec<f64>, Vec<f64>) {
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let softplus = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let ls = log_sigma64(f, l, rows, h, a);
    let (mut act, mut logp) = (vec![0.0; rows * a], vec![0.0; rows]);
    for r in 0..rows {
        for d in 0..a {
            let eps: f64 = (0..h)
                .map(|i| f[r * h + i] as f64 * l[i * a + d].exp() * z[(r * h + i) * a + d] as f64)
                .sum();
            let u = mu[r * a + d] + eps;
            let x = eps / ls[r * a + d].exp();
            act[r * a + d] = u.tanh();
            let log1m_tanh_sq = 2.0 * (std::f64::consts::LN_2 - u - softplus(-2.0 * u));
            logp[r] += -0.5 * x * x - ls[r * a + d] - half_log_2pi - log1m_tanh_sq;
        }
    }
    (act, logp)
}

/// Buffers of one SAC gSDE case: features, L, per-row Z, heads [μ, 0] and the outputs.
struct SacCase<B: Backend> {
    p: Sde,
    f: B::Buffer,
    l: B::Buffer,
    z: B::Buffer,
    heads: B::Buffer,
    act: B::Buffer,
    xi: B::Buffer,
    logp: B::Buffer,
}

impl<B: Backend> SacCase<B> {
    fn new(be: &B, p: Sde, f: &[f32], l: &[f32], mu: &[f32], z: &[f32]) -> Self {
        let (rows, a) = (p.rows, p.dim);
        // The network's log σ outputs hold junk that sde_log_std replaces.
        let heads: Vec<f32> = (0..rows)
            .flat_map(|r| mu[r * a..(r + 1) * a].iter().copied().chain(vec![5.0; a]))
            .collect();
        SacCase {
            p,
            f: be.upload(f).unwrap(),
            l: be.upload(l).unwrap(),
            z: be.upload(z).unwrap(),
            heads: be.upload(&heads).unwrap(),
            act: be.zeros(rows * a).unwrap(),
            xi: be.zeros(rows * a).unwrap(),
            logp: be.zeros(rows).unwrap(),
        }
    }

    /// (features, L, heads).
    fn views(&self) -> [View<'_, B::Buffer>; 3] {
        let Sde { rows, latent: h, dim: a } = self.p;
        [whole(&self.f, rows * h), whole(&self.l, h * a), whole(&self.heads, rows * 2 * a)]
    }

    /// The ops SAC's update runs forward: log σ(s), the action and ξ, then log π.
    fn forward(&self, be: &B) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let Sde { rows, latent: h, dim: a } = self.p;
        let [f, l, heads] = self.views();
        be.sde_log_std(self.p, f, l, heads).unwrap();
        let (act, xi) = (whole(&self.act, rows * a), whole(&self.xi, rows * a));
        be.sde_sample(self.p, Squash::Tanh, f, l, whole(&self.z, rows * h * a), heads, act, xi)
            .unwrap();
        be.sde_tanh_log_prob(self.p, heads, xi, whole(&self.logp, rows)).unwrap();
        (be.read(heads).unwrap(), be.read(act).unwrap(), be.read(whole(&self.logp, rows)).unwrap())
    }

    /// The ops SAC's update runs backward from dL/da and dL/d(log π): (dL/dμ, dL/dL), and the
    /// log σ half of the heads' gradient, which must come back zero.
    fn backward(&self, be: &B, d_a: &[f32], d_logp: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let Sde { rows, latent: h, dim: a } = self.p;
        let [f, l, heads] = self.views();
        let (ga, gl) = (be.upload(d_a).unwrap(), be.upload(d_logp).unwrap());
        let d_heads = be.upload(&vec![3.0; rows * 2 * a]).unwrap(); // overwritten
        let d_noise = be.zeros(rows * a).unwrap();
        let grad_l = be.upload(&vec![7.0; h * a]).unwrap(); // overwritten, then added to
        let (dh, dn, gv) =
            (whole(&d_heads, rows * 2 * a), whole(&d_noise, rows * a), whole(&grad_l, h * a));
        let xi = whole(&self.xi, rows * a);
        be.sde_tanh_backward(self.p, heads, xi, whole(&ga, rows * a), whole(&gl, rows), dh, dn)
            .unwrap();
        be.sde_log_std_backward(self.p, f, l, heads, dh, gv).unwrap();
        be.sde_noise_backward(self.p, f, l, whole(&self.z, rows * h * a), dn, gv).unwrap();
        let g = be.read(dh).unwrap();
        let pick = |half: usize| -> Vec<f32> {
            (0..rows)
                .flat_map(|r| g[r * 2 * a + half * a..r * 2 * a + (half + 1) * a].to_vec())
                .collect()
        };
        (pick(0), be.read(gv).unwrap(), pick(1))
    }
}

/// SAC's gSDE forward and backward through the ops on random inputs of odd shapes, each row
/// with its own Z (collection's case), against f64 maths and central finite differences of
/// J(μ, L) = Σ_r (α log π_r − Σ_d c_rd a_rd) with respect to every element of L and of μ.
fn sac_sde_matches_finite_differences<B: Backend>(be: &B) {
    let (rows, h, a) = (29, 6, 3);
    let p = Sde { rows, latent: h, dim: a };
    // ReLU features, some exactly zero.
    let f: Vec<f32> = rand_vec(rows * h, -0.6, 1.4, 710).into_iter().map(|v| v.max(0.0)).collect();
    let l = rand_vec(h * a, -1.8, 0.3, 711);
    let mu = rand_vec(rows * a, -1.5, 1.5, 712);
    let mut s = Stream::new(713, stream::TEST);
    let z: Vec<f32> = (0..rows * h * a).map(|_| s.normal()).collect();
    let c = rand_vec(rows * a, -2.0, 2.0, 714);
    let alpha = 0.61f64;
    let case = SacCase::new(be, p, &f, &l, &mu, &z);
    let (heads, act, logp) = case.forward(be);
    let (want_act, want_logp) = sac_policy64(&f, &to_f64(&l), &to_f64(&mu), &z, rows, h, a);
    assert_close("action", &act, &want_act, 1e-5);
    assert_close("log π", &logp, &want_logp, 1e-4);
    let mu_kept: Vec<f32> =
        (0..rows).flat_map(|r| heads[r * 2 * a..r * 2 * a + a].to_vec()).collect();
    assert_eq!(mu_kept, mu, "μ kept");

    let d_a: Vec<f32> = c.iter().map(|&v| -v).collect();
    let (g_mu, g_l, g_ls) = case.backward(be, &d_a, &vec![alpha as f32; rows]);
    assert!(g_ls.iter().all(|&v| v == 0.0), "nothing flows into the network's log σ outputs");
    let j = |l: &[f64], mu: &[f64]| -> f64 {
        let (act, logp) = sac_policy64(&f, l, mu, &z, rows, h, a);
        let q: f64 = act.iter().zip(&c).map(|(x, &c)| x * c as f64).sum();
        alpha * logp.iter().sum::<f64>() - q
    };
    let fd = |x: &[f32], j: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
        (0..x.len())
            .map(|k| {
                let (mut up, mut dn) = (to_f64(x), to_f64(x));
                up[k] += 1e-6;
                dn[k] -= 1e-6;
                (j(&up) - j(&dn)) / 2e-6
            })
            .collect()
    };
    let (l64, mu64) = (to_f64(&l), to_f64(&mu));
    let fd_l = fd(&l, &|v| j(v, &mu64));
    let fd_mu = fd(&mu, &|v| j(&l64, v));
    assert_close("dJ/dL vs finite differences", &g_l, &fd_l, 1e-3);
    assert_close("dJ/dμ vs finite differences", &g_mu, &fd_mu, 1e-4);
}

/// The fixture's case through the ops SAC's update runs, with the batch's one Z spread over
/// its rows: σ(s), the action, ξ and log π, then the actor loss's gradients into μ and L.
fn sac_sde_matches_torch_autograd<B: Backend>(be: &B) {
    let c: Value = serde_json::from_str(SAC_FIXTURE).unwrap();
    let u = |k: &str| c[k].as_u64().unwrap() as usize;
    let (rows, h, a) = (u("rows"), u("latent"), u("dim"));
    let p = Sde { rows, latent: h, dim: a };
    let z1 = f32s(&c["z"]);
    let z: Vec<f32> = (0..rows).flat_map(|_| z1.iter().copied()).collect();
    let mu = f32s(&c["mu"]);
    let case = SacCase::new(be, p, &f32s(&c["features"]), &f32s(&c["log_std"]), &mu, &z);
    let (heads, act, logp) = case.forward(be);
    let log_sigma: Vec<f32> =
        (0..rows).flat_map(|r| heads[r * 2 * a + a..(r + 1) * 2 * a].to_vec()).collect();
    assert_close("log σ(s)", &log_sigma, &f64s(&c["want_log_sigma"]), 1e-5);
    assert_close("exploring action", &act, &f64s(&c["want_action"]), 1e-5);
    let xi = be.read(whole(&case.xi, rows * a)).unwrap();
    assert_close("ξ", &xi, &f64s(&c["want_xi"]), 1e-4);
    assert_close("log π", &logp, &f64s(&c["want_logp"]), 1e-4);

    // J = mean(α log π − Σ c a): dJ/da = −c/B, dJ/dlog π = α/B.
    let alpha = c["alpha"].as_f64().unwrap() as f32;
    let d_a: Vec<f32> = f32s(&c["q_weights"]).iter().map(|&w| -w / rows as f32).collect();
    let (g_mu, g_l, g_ls) = case.backward(be, &d_a, &vec![alpha / rows as f32; rows]);
    assert!(g_ls.iter().all(|&v| v == 0.0), "the features and the log σ outputs get nothing");
    let scale = |v: Vec<f32>| v.into_iter().map(|g| g * rows as f32).collect::<Vec<_>>();
    let scale64 = |v: Vec<f64>| v.into_iter().map(|g| g * rows as f64).collect::<Vec<_>>();
    assert_close("dJ/dμ", &scale(g_mu), &scale64(f64s(&c["want_grad_mu"])), 1e-4);
    assert_close("dJ/dL", &scale(g_l), &scale64(f64s(&c["want_grad_log_std"])), 1e-4);
}

backend_suite!(
    sde_ops_match_reference,
    sde_matches_torch_autograd,
    sac_sde_matches_finite_differences,
    sac_sde_matches_torch_autograd
);

/// The CPU's gSDE log σ(s) runs eight rows at once and its backward one action dimension's
/// column at once, each sum in the order of the row-by-row loop, so that a run's files do not
/// depend on the blocking: its results are the scalar maths' bit for bit, on rows that fill
/// two blocks and leave three over, and an odd latent width. CPU only: the GPU's sums are its
/// own, and `sde_ops_match_reference` holds it to the f64 maths.
#[test]
fn cpu_sde_log_std_is_the_row_loop_bit_for_bit() {
    let be = cpu();
    let (rows, h, a) = (19, 13, 3);
    let p = Sde { rows, latent: h, dim: a };
    let f = rand_vec(rows * h, -1.0, 1.0, 710);
    let l = rand_vec(h * a, -1.5, 0.5, 711);
    let heads = rand_vec(rows * 2 * a, -1.0, 1.0, 712);
    let (fb, lb, hb) = (be.upload(&f).unwrap(), be.upload(&l).unwrap(), be.upload(&heads).unwrap());
    be.sde_log_std(p, whole(&fb, rows * h), whole(&lb, h * a), whole(&hb, rows * 2 * a)).unwrap();
    let got = be.read(whole(&hb, rows * 2 * a)).unwrap();
    let e2l = ppo_math::sde_exp(&l, 2.0);
    for r in 0..rows {
        for d in 0..a {
            let want = ppo_math::sde_log_std(&f[r * h..(r + 1) * h], &e2l, a, d);
            assert_eq!(got[r * 2 * a + a + d].to_bits(), want.to_bits(), "log σ row {r} dim {d}");
            assert_eq!(got[r * 2 * a + d], heads[r * 2 * a + d], "μ row {r} dim {d} moved");
        }
    }
    // The backward, against the row loop: ∂/∂L_id = Σ_r g_rd f_ri² e^{2L_id} / σ_rd², the rows
    // added in order; the log σ gradients it consumes are zeroed.
    let g = rand_vec(rows * 2 * a, -1.0, 1.0, 713);
    let (gb, glb) = (be.upload(&g).unwrap(), be.zeros(h * a).unwrap());
    be.sde_log_std_backward(
        p,
        whole(&fb, rows * h),
        whole(&lb, h * a),
        whole(&hb, rows * 2 * a),
        whole(&gb, rows * 2 * a),
        whole(&glb, h * a),
    )
    .unwrap();
    let (got_gl, got_g) =
        (be.read(whole(&glb, h * a)).unwrap(), be.read(whole(&gb, rows * 2 * a)).unwrap());
    for i in 0..h {
        for d in 0..a {
            let mut want = 0.0f32;
            for r in 0..rows {
                let g_ls = g[r * 2 * a + a + d] / (2.0 * got[r * 2 * a + a + d]).exp();
                want += g_ls * f[r * h + i] * f[r * h + i] * e2l[i * a + d];
            }
            assert_eq!(got_gl[i * a + d].to_bits(), want.to_bits(), "dJ/dL_{i}{d}");
        }
    }
    for r in 0..rows {
        for d in 0..a {
            assert_eq!(got_g[r * 2 * a + a + d], 0.0, "log σ gradient row {r} dim {d} kept");
            assert_eq!(got_g[r * 2 * a + d], g[r * 2 * a + d], "μ gradient row {r} dim {d} moved");
        }
    }
    // No features: refused in one line, not a panic.
    let none = Sde { rows: 8, latent: 0, dim: a };
    let (f0, l0, h0) = (be.zeros(1).unwrap(), be.zeros(1).unwrap(), be.zeros(8 * 2 * a).unwrap());
    let err =
        be.sde_log_std(none, View::new(&f0, 0, 0), View::new(&l0, 0, 0), whole(&h0, 8 * 2 * a));
    assert!(err.unwrap_err().to_string().contains("latent"), "latent 0 accepted");
}

/// The committed fixture is what the generator prints (to float64's last bits, which move with
/// the machine's BLAS): the oracle is torch's, not a hand edit.
#[test]
#[ignore = "needs a Python with torch and numpy (SWARMRL_PYTHON)"]
fn sde_fixture_is_what_torch_prints() {
    common::assert_generator_prints(
        "tests/py/gen_sde_oracle.py",
        FIXTURE,
        "tests/fixtures/sde_oracle.json",
    );
}

/// The committed SAC fixture is what its generator prints.
#[test]
#[ignore = "needs a Python with torch and numpy (SWARMRL_PYTHON)"]
fn sac_sde_fixture_is_what_torch_prints() {
    common::assert_generator_prints(
        "tests/py/gen_sac_sde_oracle.py",
        SAC_FIXTURE,
        "tests/fixtures/sac_sde_oracle.json",
    );
}
