//! One SAC update and one TD3 update against PyTorch autograd.
//!
//! `tests/py/gen_algo_oracle.py` builds the same networks and batch in torch (float64), takes
//! the gradients by autograd and the critic step by `torch.optim.Adam`, and writes inputs and
//! expected values to `tests/fixtures/algo_oracle.json`; this test loads the inputs into a fresh
//! agent, runs `update` once and compares. Regenerate with
//! `python tests/py/gen_algo_oracle.py` (see its header); CI reads only the JSON.
//!
//! What each check pins down:
//! - `y`: the Bellman target — target critics, clipped double Q, (1 − terminated), and for SAC
//!   the entropy term with the pre-update α and a' ~ π(·|s') from noise counter 0; for TD3 the
//!   smoothed target action with both clips binding somewhere.
//! - the critics' gradients and the critics after their Adam step (loss mean((Q − y)²), and in
//!   the `sac_cql` case the conservative term w·(mean Q(s, ã) − mean Q(s, a)) with ã the
//!   actor's sample that J_π uses, and in `sac_calql` that term calibrated, its first mean
//!   taken of max(Q(s, ã), G) with G the batch's returns to go).
//! - the actor gradient, which must use the critics *after* that step (the fixture is built so
//!   the stale critics give a gradient ≥ 1 % away, 100× the tolerance); for SAC it runs through
//!   the tanh correction and a log σ clamp that binds on some rows only.
//! - SAC's ∂J(α)/∂log α = −(mean log π + H̄) and log α after its step.

mod common;
use common::{f32s, f64s};

use serde_json::Value;
use swarmrl::algo::replay::Batch;
use swarmrl::algo::sac::{Sac, SacConfig};
use swarmrl::algo::td3::{Td3, Td3Config};
use swarmrl::algo::Agent;
use swarmrl::backend::{view, Backend};
use swarmrl::rng::{self, stream};

const FIXTURE: &str = include_str!("fixtures/algo_oracle.json");

/// Relative tolerance per element. The Rust side is f32 end to end (torch's is f64), and the
/// values pass through ~10 chained f32 ops each with ~6e-8 relative rounding; 1e-4 leaves
/// two orders of magnitude of headroom and is still far below the 1 % that a wrong formula or
/// a stale critic moves the actor gradient.
const RTOL: f64 = 1e-4;

fn case(name: &str) -> Value {
    let all: Value =
        serde_json::from_str(FIXTURE).expect("tests/fixtures/algo_oracle.json is valid JSON");
    all[name].clone()
}

fn usize_of(v: &Value) -> usize {
    v.as_u64().expect("fixture sizes are integers") as usize
}

/// |got − want| ≤ RTOL · max(|want|, 1e-2 · max|want|) per element: relative, with a floor at
/// 1 % of the vector's scale so entries that cancel to near zero are judged against the
/// magnitude of the terms they cancel. Also rejects a trivial (mostly zero) reference.
fn assert_rel(what: &str, got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    let nonzero = want.iter().filter(|w| w.abs() > 1e-6 * scale.max(1e-30)).count();
    assert!(scale > 0.0 && 2 * nonzero >= want.len(), "{what}: reference is trivial");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g as f64 - w).abs();
        let allowed = RTOL * w.abs().max(1e-2 * scale);
        assert!(
            g.is_finite() && err <= allowed,
            "{what}[{i}]: got {g}, want {w} (err {err:.2e} > {allowed:.2e})"
        );
    }
}

/// The reimplemented noise in the generator must be swarmrl's: ξ for counter i.
fn assert_noise(what: &str, seed: u64, noise_stream: u32, first: u32, want: &[f64]) {
    let got: Vec<f32> =
        (0..want.len() as u32).map(|i| rng::normal2(seed, noise_stream, first + i)[0]).collect();
    assert_rel(what, &got, want);
}

fn load_batch<B: Backend>(
    be: &B,
    inp: &Value,
    b: usize,
    obs_dim: usize,
    act_dim: usize,
) -> Batch<B> {
    let batch = Batch::new(be, b, obs_dim, act_dim).unwrap();
    be.write(view(&batch.obs, b * obs_dim), &f32s(&inp["obs"])).unwrap();
    be.write(view(&batch.act, b * act_dim), &f32s(&inp["act"])).unwrap();
    be.write(view(&batch.reward, b), &f32s(&inp["reward"])).unwrap();
    be.write(view(&batch.terminated, b), &f32s(&inp["terminated"])).unwrap();
    be.write(view(&batch.next_obs, b * obs_dim), &f32s(&inp["next_obs"])).unwrap();
    // The returns to go, in the calibrated case; the others keep Batch::new's NO_RETURN.
    if !inp["ret"].is_null() {
        be.write(view(&batch.ret, b), &f32s(&inp["ret"])).unwrap();
    }
    let terminal = f32s(&inp["terminated"]).iter().filter(|&&d| d == 1.0).count();
    assert!(
        terminal > 0 && terminal < b,
        "the fixture batch should mix terminal and non-terminal rows"
    );
    batch
}

fn sac_update_matches_torch<B: Backend>(be: &B) {
    sac_case_matches_torch(be, "sac");
}

/// The same update with the conservative critic term, w·(mean Q(s, ã) − mean Q(s, a)), at a
/// weight that flips some critic gradients' signs (the generator checks that the critics'
/// step would miss without the term, or with its sign reversed).
fn sac_conservative_update_matches_torch<B: Backend>(be: &B) {
    sac_case_matches_torch(be, "sac_cql");
}

/// The conservative term calibrated against the batch's returns to go (Cal-QL): its push-down
/// stops on the rows whose return is above both critics' Q(s, ã) (the generator checks that
/// the critics' step would miss without the calibration).
fn sac_calibrated_update_matches_torch<B: Backend>(be: &B) {
    sac_case_matches_torch(be, "sac_calql");
}

fn sac_case_matches_torch<B: Backend>(be: &B, name: &str) {
    let f = case(name);
    let (c, inp, want) = (&f["config"], &f["inputs"], &f["expected"]);
    let (obs_dim, act_dim, b) =
        (usize_of(&c["obs_dim"]), usize_of(&c["act_dim"]), usize_of(&c["batch_size"]));
    let seed = c["seed"].as_u64().unwrap();
    let bounds = f32s(&c["log_std_bounds"]);
    let log_alpha = f32s(&inp["log_alpha"])[0];
    let cfg = SacConfig {
        lr: c["lr"].as_f64().unwrap() as f32,
        actor_lr: None,
        actor_lr_warmup: 0,
        actor_average: 0.0,
        gamma: c["gamma"].as_f64().unwrap() as f32,
        tau: c["tau"].as_f64().unwrap() as f32,
        batch_size: b,
        hidden: c["hidden"].as_array().unwrap().iter().map(usize_of).collect(),
        autotune: true,
        target_entropy_per_dim: -1.0,
        init_alpha: log_alpha.exp(),
        log_std_bounds: (bounds[0], bounds[1]),
        actor_activation: swarmrl::backend::Activation::Relu,
        actor_warmup: 0,
        bc_weight: 0.0,
        bc_decay: 0,
        cql_weight: c["cql_weight"].as_f64().unwrap() as f32,
        cql_decay: 0,
        cql_calibrated: c["cql_calibrated"].as_bool().unwrap_or(false),
        cql_weight_end: 0.0,
        cql_calibrate_after: 0,
        critic_layer_norm: false,
        critics: 2,
        sde_sample_freq: None,
        actor_hidden: None,
    };
    let mut sac = Sac::new(be, cfg, obs_dim, act_dim, 1, seed).unwrap();
    // Replace the agent's own initialisation with the fixture's networks and α.
    be.write(sac.actor.params_view(), &f32s(&inp["actor"])).unwrap();
    be.write(sac.critics[0].net.params_view(), &f32s(&inp["q1"])).unwrap();
    be.write(sac.critics[0].target.params_view(), &f32s(&inp["q1_target"])).unwrap();
    be.write(sac.critics[1].net.params_view(), &f32s(&inp["q2"])).unwrap();
    be.write(sac.critics[1].target.params_view(), &f32s(&inp["q2_target"])).unwrap();
    be.write(view(&sac.log_alpha, 1), &[log_alpha]).unwrap();
    let batch = load_batch(be, inp, b, obs_dim, act_dim);

    sac.update(be, &batch).unwrap();

    // A fresh agent draws a' with counters from 0 and ã with counters from B·A.
    assert_noise("ξ for a'", seed, stream::POLICY_NOISE, 0, &f64s(&want["xi_next"]));
    assert_noise(
        "ξ for ã",
        seed,
        stream::POLICY_NOISE,
        (b * act_dim) as u32,
        &f64s(&want["xi_pi"]),
    );
    assert_rel("y", &be.read(view(&sac.y, b)).unwrap(), &f64s(&want["y"]));
    assert_rel(
        "Q1 after its step",
        &be.read(sac.critics[0].net.params_view()).unwrap(),
        &f64s(&want["q1_after_step"]),
    );
    assert_rel(
        "Q2 after its step",
        &be.read(sac.critics[1].net.params_view()).unwrap(),
        &f64s(&want["q2_after_step"]),
    );
    for (k, key) in ["q1_grad", "q2_grad"].into_iter().enumerate() {
        let got = be.read(sac.critics[k].net.grads_view()).unwrap();
        assert_rel(&format!("critic {}'s gradient", k + 1), &got, &f64s(&want[key]));
    }
    assert_rel("∇φ J_π", &be.read(sac.actor.grads_view()).unwrap(), &f64s(&want["actor_grad"]));
    assert_rel(
        "∂J(α)/∂log α",
        &be.read(view(&sac.alpha_grad, 1)).unwrap(),
        &f64s(&want["alpha_grad"]),
    );
    assert_rel(
        "log α after its step",
        &be.read(view(&sac.log_alpha, 1)).unwrap(),
        &f64s(&want["log_alpha_after_step"]),
    );
}

fn td3_update_matches_torch<B: Backend>(be: &B) {
    let f = case("td3");
    let (c, inp, want) = (&f["config"], &f["inputs"], &f["expected"]);
    let (obs_dim, act_dim, b) =
        (usize_of(&c["obs_dim"]), usize_of(&c["act_dim"]), usize_of(&c["batch_size"]));
    let seed = c["seed"].as_u64().unwrap();
    let num = |k: &str| c[k].as_f64().unwrap() as f32;
    let cfg = Td3Config {
        lr: num("lr"),
        gamma: num("gamma"),
        tau: num("tau"),
        batch_size: b,
        hidden: c["hidden"].as_array().unwrap().iter().map(usize_of).collect(),
        twin: true,
        // 1 so this single update also takes the actor step whose gradient is checked.
        policy_delay: 1,
        target_noise: true,
        target_noise_std: num("target_noise_std"),
        target_noise_clip: num("target_noise_clip"),
        exploration_noise: 0.1,
        critic_action: swarmrl::algo::nets::ActionInput::Input,
        ou_noise: false,
    };
    let mut td3 = Td3::new(be, cfg, obs_dim, act_dim, 1, seed).unwrap();
    be.write(td3.actor.params_view(), &f32s(&inp["actor"])).unwrap();
    be.write(td3.actor_target.params_view(), &f32s(&inp["actor_target"])).unwrap();
    be.write(td3.q1.net.params_view(), &f32s(&inp["q1"])).unwrap();
    be.write(td3.q1.target.params_view(), &f32s(&inp["q1_target"])).unwrap();
    be.write(td3.q2.net.params_view(), &f32s(&inp["q2"])).unwrap();
    be.write(td3.q2.target.params_view(), &f32s(&inp["q2_target"])).unwrap();
    let batch = load_batch(be, inp, b, obs_dim, act_dim);

    td3.update(be, &batch).unwrap();

    // No action was taken, so the target-noise key starts at counter 0.
    assert_noise("ξ for ã'", seed, stream::TARGET_NOISE, 0, &f64s(&want["xi"]));
    assert_rel("y", &be.read(view(&td3.y, b)).unwrap(), &f64s(&want["y"]));
    assert_rel(
        "Q1 after its step",
        &be.read(td3.q1.net.params_view()).unwrap(),
        &f64s(&want["q1_after_step"]),
    );
    assert_rel(
        "Q2 after its step",
        &be.read(td3.q2.net.params_view()).unwrap(),
        &f64s(&want["q2_after_step"]),
    );
    assert_rel("∇φ J", &be.read(td3.actor.grads_view()).unwrap(), &f64s(&want["actor_grad"]));
}

backend_suite!(
    sac_update_matches_torch,
    sac_conservative_update_matches_torch,
    sac_calibrated_update_matches_torch,
    td3_update_matches_torch
);
