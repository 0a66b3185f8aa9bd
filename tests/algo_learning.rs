//! Learning smoke tests: a few thousand Pendulum steps must lift each algorithm's deterministic
//! return clearly above a random policy's, measured here on the same evaluation episodes.

mod common;

use swarmrl::env::Randomization;
use swarmrl::env::{eval_seed, evaluate};
use swarmrl::rng::{stream, Stream};
use swarmrl::train::run::train_on;
use swarmrl::train::{read_safetensors, Config, RunDir};

fn random_return(episodes: usize, seed: u64) -> f64 {
    let mut s = Stream::new(seed, stream::TEST);
    evaluate(
        &mut |_obs, n| Ok((0..n).map(|_| s.uniform(-1.0, 1.0)).collect()),
        "pendulum",
        episodes,
        eval_seed(seed),
        &Randomization::none(),
    )
    .unwrap()
    .mean
}

fn learns<B: swarmrl::env::Resident>(be: &B, algo: &str, steps: u64, sets: &[&str]) -> f64 {
    let mut cfg = Config::default();
    let mut all = vec![
        format!("algo={algo}"),
        "env=pendulum".into(),
        format!("run.steps={steps}"),
        "run.seed=3".into(),
        "run.log_interval=1000".into(),
    ];
    all.extend(sets.iter().map(|s| s.to_string()));
    cfg.apply_sets(&all).unwrap();
    let tmp = tempfile::Builder::new()
        .prefix(&format!("swarmrl-learn-{algo}-{:?}-", be.kind()))
        .tempdir()
        .unwrap();
    let run = RunDir::create(tmp.path().join("run"), true).unwrap();
    run.write_config(&cfg).unwrap();
    let eval = train_on(be, &cfg, &run).unwrap();
    let random = random_return(10, 3);
    eprintln!("{algo}: {steps} steps → {:.0} ± {:.0} (random {random:.0})", eval.mean, eval.std);
    assert!(run.file("policy.safetensors").exists() && run.file("eval.json").exists());
    let metrics = run.read_metrics().unwrap();
    assert!(metrics.len() >= (steps / 1000) as usize);
    // The run's diagnostics, each logged at the last interval.
    let mut keys = vec!["step", "wall_s", "critic_loss", "actor_loss", "mean_q"];
    keys.extend(["critic_grad_norm", "critic_grad_norm_var", "steps_per_s", "updates_per_s"]);
    keys.extend(["episode_return", "episode_length"]);
    match algo {
        "sac" => keys.extend(["twin_gap", "entropy", "alpha"]),
        "td3" => keys.extend(["twin_gap", "action_std"]),
        _ => keys.push("action_std"),
    }
    let last = metrics.last().unwrap();
    for k in keys {
        assert!(
            last.get(k).and_then(|v| v.as_f64()).is_some_and(f64::is_finite),
            "{algo}: metrics.jsonl lacks {k}"
        );
    }
    // policy.safetensors' metadata, as the README documents it.
    let (tensors, meta) = read_safetensors(run.file("policy.safetensors")).unwrap();
    assert_eq!(meta["algo"], algo);
    assert_eq!(meta["env"], "pendulum");
    assert_eq!(meta["squash"], "tanh");
    assert_eq!(meta["activation"], "relu");
    assert_eq!(meta["action_scale"], "[2.0]");
    assert_eq!(meta["action_bias"], "[0.0]");
    let has_norm = tensors.iter().any(|t| t.0 == "obs_mean");
    assert_eq!(meta["obs_mean"], if has_norm { "present" } else { "absent" });
    assert!(tensors.iter().any(|t| t.0 == "0.weight" && t.1[1] == 3), "0.weight is [out, 3]");
    assert!(
        eval.mean > random + 400.0,
        "{algo} did not learn: {:.0} vs random {random:.0}",
        eval.mean
    );
    eval.mean
}

const SMALL: [&str; 0] = [];

#[test]
fn sac_learns_pendulum() {
    let c = ["sac.lr=1e-3", "sac.hidden=[64,64]", "sac.batch_size=128", "sac.learning_starts=500"];
    learns(&common::cpu(), "sac", 4000, &[&c[..], &SMALL].concat());
}

#[test]
fn td3_learns_pendulum() {
    let c = [
        "td3.lr=1e-3",
        "td3.hidden=[64,64]",
        "td3.batch_size=128",
        "td3.learning_starts=500",
        "td3.gamma=0.98",
    ];
    learns(&common::cpu(), "td3", 6000, &c);
}

#[test]
fn ddpg_with_ou_noise_and_input_critic_learns_pendulum() {
    let c = [
        "ddpg.lr=1e-3",
        "ddpg.hidden=[64,64]",
        "ddpg.batch_size=128",
        "ddpg.learning_starts=500",
        "ddpg.gamma=0.98",
        "ddpg.noise=ou",
        "ddpg.exploration_noise=0.3",
        "ddpg.critic_action=input",
    ];
    learns(&common::cpu(), "ddpg", 4000, &c);
}

#[test]
fn ddpg_learns_pendulum() {
    let c = [
        "ddpg.lr=1e-3",
        "ddpg.hidden=[64,64]",
        "ddpg.batch_size=128",
        "ddpg.learning_starts=500",
        "ddpg.gamma=0.98",
    ];
    learns(&common::cpu(), "ddpg", 4000, &c);
}

/// `--device gpu` trains each off-policy algorithm end to end through the WGSL kernels (on the
/// software adapter here), beside the same run on the CPU: the same logs and a policy file, and
/// the two runs' losses and final evaluations agree, since both draw the same random numbers.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn every_off_policy_algo_trains_end_to_end_on_the_gpu() {
    let gpu = common::gpu();
    for algo in ["sac", "td3", "ddpg"] {
        let sets: Vec<String> = ["hidden=[16,16]", "batch_size=32", "learning_starts=100"]
            .iter()
            .map(|s| format!("{algo}.{s}"))
            .chain(["run.eval_episodes=2".to_string(), "run.log_interval=100".to_string()])
            .collect();
        let run = |be: &dyn Fn(&Config, &RunDir) -> swarmrl::train::EvalResult, tag: &str| {
            let mut cfg = Config::default();
            let mut all =
                vec![format!("algo={algo}"), "env=pendulum".into(), "run.steps=400".into()];
            all.extend(sets.iter().cloned());
            cfg.apply_sets(&all).unwrap();
            let tmp = tempfile::Builder::new()
                .prefix(&format!("swarmrl-e2e-{algo}-{tag}-"))
                .tempdir()
                .unwrap();
            let run = RunDir::create(tmp.path().join("run"), true).unwrap();
            run.write_config(&cfg).unwrap();
            let eval = be(&cfg, &run);
            assert!(
                run.file("policy.safetensors").exists() && eval.mean.is_finite(),
                "{algo} {tag}"
            );
            let metrics = run.read_metrics().unwrap();
            (eval.mean, metrics)
        };
        let (eg, mg) = run(&|cfg, r| train_on(gpu, cfg, r).unwrap(), "gpu");
        let (ec, mc) = run(&|cfg, r| train_on(&common::cpu(), cfg, r).unwrap(), "cpu");
        assert_eq!(mg.len(), mc.len(), "{algo}: log lines");
        let loss =
            |m: &serde_json::Map<String, serde_json::Value>| m["critic_loss"].as_f64().unwrap();
        let (lg, lc) = (loss(mg.last().unwrap()), loss(mc.last().unwrap()));
        eprintln!(
            "{algo}: gpu eval {eg:.2} critic loss {lg:.5}; cpu eval {ec:.2} critic loss {lc:.5}"
        );
        // Measured: the evaluations equal to two decimals, the losses within 3e-6 relative.
        assert!(
            (lg - lc).abs() <= 1e-3 * lc.abs().max(1e-3),
            "{algo}: critic loss gpu {lg} cpu {lc}"
        );
        assert!((eg - ec).abs() <= 1e-3 * ec.abs().max(1.0), "{algo}: eval gpu {eg} cpu {ec}");
    }
}
