//! Whole PPO updates against PyTorch: the clipped surrogate, the value loss, gSDE's log σ, the
//! gradient-norm clip over one network or all of them, the mean in the env's units, and Adam,
//! over two epochs on fixed networks and a fixed rollout.
//!
//! `tests/py/gen_ppo_update_oracle.py` writes `tests/fixtures/ppo_update_oracle.json` from an
//! SB3-style policy in torch (float64, autograd, `clip_grad_norm_`, `torch.optim.Adam`); this
//! test loads the inputs into a fresh `Ppo`, runs `Ppo::update_from` and compares the change
//! of every parameter. Each epoch is one minibatch of the whole rollout, so swarmrl's own
//! minibatch order cannot matter. The generator checks that the other clip, the other units
//! and no clip at all each miss this test's tolerance by at least 100×.

mod common;
use common::{f32s, f64s};

use serde_json::Value;
use swarmrl::algo::ppo::{GradClip, KlSchedule, Ppo, PpoConfig, RolloutData};
use swarmrl::backend::{Backend, Squash};
use swarmrl::checkpoint::Snapshot;
use swarmrl::env::BoxSpace;
use swarmrl::rng::{stream, Stream};

const FIXTURE: &str = include_str!("fixtures/ppo_update_oracle.json");

/// Relative tolerance on each parameter's change (the generator's `RTOL`). Two Adam steps of
/// f32 gradients through ~20 chained ops: the change is ~lr per step and its rounding ~1e-6 of
/// it, so 2e-4 leaves two orders of magnitude, while a wrong clip or unit moves it by percents.
const RTOL: f64 = 2e-4;

fn num(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

fn size(v: &Value) -> usize {
    v.as_u64().expect("a size") as usize
}

/// |got − want| ≤ RTOL · max(|want|, 1 % of max |want|) per element, on a non-trivial reference.
fn assert_change(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    let moved = want.iter().filter(|w| w.abs() > 1e-3 * scale).count();
    assert!(scale > 0.0 && 2 * moved >= want.len(), "{what}: the reference barely moves");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let allowed = RTOL * w.abs().max(1e-2 * scale);
        assert!((g - w).abs() <= allowed, "{what}[{i}]: changed by {g:e}, torch by {w:e}");
    }
}

fn change(after: &[f32], before: &[f32]) -> Vec<f64> {
    after.iter().zip(before).map(|(&a, &b)| a as f64 - b as f64).collect()
}

fn case_matches_torch<B: Backend>(be: &B, name: &str) {
    let all: Value = serde_json::from_str(FIXTURE).expect("the fixture is JSON");
    let (c, inp, want) = (&all[name]["config"], &all[name]["inputs"], &all[name]["expected"]);
    let (obs_dim, act_dim) = (size(&c["obs_dim"]), size(&c["act_dim"]));
    let (envs, rollout) = (size(&c["envs"]), size(&c["rollout"]));
    let sde = c["use_sde"].as_bool().unwrap();
    let cfg = PpoConfig {
        rollout,
        epochs: size(&c["epochs"]),
        minibatches: size(&c["minibatches"]),
        gamma: 0.99,
        gae_lambda: 0.95,
        clip: num(&c["clip"]),
        clip_value: false,
        vf_coef: num(&c["vf_coef"]),
        ent_coef: num(&c["ent_coef"]),
        lr: num(&c["lr"]) as f32,
        max_grad_norm: num(&c["max_grad_norm"]) as f32,
        grad_clip: GradClip::parse(c["grad_clip"].as_str().unwrap()).unwrap(),
        mean_in_env_units: c["mean_units"] == "env",
        action_box: Some(BoxSpace::new(f32s(&c["low"]), f32s(&c["high"]))),
        target_kl: None,
        kl_schedule: KlSchedule::Epoch,
        kl_lr_max: swarmrl::backend::KL_LR_MAX,
        squash: Squash::Clip,
        sde_sample_freq: sde.then_some(4),
        hidden: c["hidden"].as_array().unwrap().iter().map(size).collect(),
        state_dependent_std: false,
        init_log_std: -0.5,
        normalize_obs: false,
        normalize_advantages: true,
        stagger_episodes: false,
    };
    let mut ppo = Ppo::new(be, cfg, obs_dim, act_dim, envs, 1, 7).unwrap();
    let (actor0, critic0) = (f32s(&inp["actor"]), f32s(&inp["critic"]));
    be.write(ppo.actor.params_view(), &actor0).unwrap();
    be.write(ppo.critic.params_view(), &critic0).unwrap();
    let l0 = sde.then(|| f32s(&inp["sde_log_std"]));
    if let Some(l0) = &l0 {
        // gSDE's log σ matrix is set through a checkpoint, as a resume would set it.
        let mut snap = Snapshot::new();
        ppo.save(be, &mut snap).unwrap();
        snap.put_f32("sde.log_std", l0.clone());
        ppo.load(be, &snap).unwrap();
        be.write(ppo.actor.params_view(), &actor0).unwrap();
        be.write(ppo.critic.params_view(), &critic0).unwrap();
    }
    let (obs, heads, noise) = (f32s(&inp["obs"]), f32s(&inp["heads"]), f32s(&inp["noise"]));
    let (adv, ret, value) = (f32s(&inp["adv"]), f32s(&inp["ret"]), f32s(&inp["value"]));
    let data = RolloutData {
        obs: &obs,
        heads: &heads,
        noise: &noise,
        adv: &adv,
        ret: &ret,
        value: &value,
    };
    let mut rng = Stream::new(3, stream::TEST);
    ppo.update_from(be, &data, &mut rng).unwrap();

    let actor = be.read(ppo.actor.params_view()).unwrap();
    let critic = be.read(ppo.critic.params_view()).unwrap();
    let delta = |w: &str, before: &[f32]| -> Vec<f64> {
        f64s(&want[w]).iter().zip(before).map(|(&a, &b)| a - b as f64).collect()
    };
    assert_change(&format!("{name}: actor"), &change(&actor, &actor0), &delta("actor", &actor0));
    assert_change(
        &format!("{name}: critic"),
        &change(&critic, &critic0),
        &delta("critic", &critic0),
    );
    if let Some(l0) = &l0 {
        let mut snap = Snapshot::new();
        ppo.save(be, &mut snap).unwrap();
        let l = snap.f32("sde.log_std", l0.len()).unwrap();
        assert_change(&format!("{name}: gSDE's log σ"), &change(l, l0), &delta("sde_log_std", l0));
    }
}

/// One clip over the actor, gSDE's log σ matrix and the critic; the mean learnt in the env's
/// units of an asymmetric box.
fn joint_clip_env_units_and_sde_match_torch<B: Backend>(be: &B) {
    case_matches_torch(be, "joint_env_sde");
}

/// The same with a state-independent σ: the joint clip over two networks.
fn joint_clip_env_units_match_torch<B: Backend>(be: &B) {
    case_matches_torch(be, "joint_env");
}

/// Each network clipped on its own, the mean in [−1, 1]: the default update.
fn network_clip_normalised_units_match_torch<B: Backend>(be: &B) {
    case_matches_torch(be, "network_normalised");
}

backend_suite!(
    joint_clip_env_units_and_sde_match_torch,
    joint_clip_env_units_match_torch,
    network_clip_normalised_units_match_torch
);

/// The committed fixture is what its generator prints (to 1e-12: torch's float64 moves in the
/// last bits with the machine's BLAS): the oracle is torch's, not a hand edit.
#[test]
#[ignore = "needs a Python with torch and numpy (SWARMRL_PYTHON)"]
fn ppo_update_fixture_is_what_torch_prints() {
    common::assert_generator_prints(
        "tests/py/gen_ppo_update_oracle.py",
        FIXTURE,
        "tests/fixtures/ppo_update_oracle.json",
    );
}
