//! Checks every env must pass, shared by the env test files.
#![allow(dead_code)]

use swarmrl::env::{make, Randomization};
use swarmrl::rng::{stream, Stream};
use swarmrl::Error;

/// Uniform random actions within the action space, seeded.
pub fn random_actions(rng: &mut Stream, low: &[f32], high: &[f32], num_envs: usize) -> Vec<f32> {
    (0..num_envs)
        .flat_map(|_| low.iter().zip(high).map(|(&l, &h)| rng.uniform(l, h)).collect::<Vec<_>>())
        .collect()
}

/// Observations and rewards of a seeded random-action rollout, concatenated.
pub fn rollout(
    name: &str,
    num_envs: usize,
    seed: u64,
    steps: usize,
    r: &Randomization,
) -> Vec<f32> {
    let mut env = make(name, num_envs, seed, r).unwrap();
    let space = env.action_space().clone();
    let mut rng = Stream::new(seed, stream::TEST);
    let mut out = env.reset(seed).to_vec();
    for _ in 0..steps {
        let a = random_actions(&mut rng, &space.low, &space.high, num_envs);
        let step = env.step(&a).unwrap();
        out.extend_from_slice(step.obs);
        out.extend_from_slice(step.reward);
    }
    out
}

/// Input errors, auto-reset bookkeeping and `final_obs`, over one full time limit.
pub fn check_contract(name: &str, num_envs: usize, seed: u64) {
    let mut env = make(name, num_envs, seed, &Randomization::none()).unwrap();
    let (obs_dim, act_dim) = (env.observation_space().dim(), env.action_space().dim());
    assert_eq!(env.reset(seed).len(), num_envs * obs_dim);

    let err = env.step(&vec![0.0; num_envs * act_dim + 1]).err().expect("wrong length is an error");
    assert!(matches!(err, Error::Env(ref m) if m.contains(name)), "{err}");
    let mut nan = vec![0.0; num_envs * act_dim];
    nan[(num_envs - 1) * act_dim] = f32::NAN;
    let err = env.step(&nan).err().expect("NaN is an error");
    assert!(
        matches!(err, Error::Env(ref m) if m.contains(name) && m.contains(&format!("env {}", num_envs - 1))),
        "{err}"
    );

    let space = env.action_space().clone();
    let mut rng = Stream::new(seed, stream::TEST);
    let mut lens = vec![0u32; num_envs];
    let mut rets = vec![0.0f64; num_envs];
    let mut truncations = 0;
    for _ in 0..env.max_episode_steps() {
        // Twice the bounds, so clipping is exercised.
        let a: Vec<f32> = random_actions(&mut rng, &space.low, &space.high, num_envs)
            .iter()
            .map(|x| 2.0 * x)
            .collect();
        let step = env.step(&a).unwrap();
        let (obs, fin) = (step.obs.to_vec(), step.final_obs.to_vec());
        let (term, trunc, rew) =
            (step.terminated.to_vec(), step.truncated.to_vec(), step.reward.to_vec());
        assert!(
            obs.iter().chain(&fin).chain(&rew).all(|x| x.is_finite()),
            "{name}: non-finite output"
        );
        let mut ended = 0;
        for i in 0..num_envs {
            lens[i] += 1;
            rets[i] += rew[i] as f64;
            let (o, f) =
                (&obs[i * obs_dim..(i + 1) * obs_dim], &fin[i * obs_dim..(i + 1) * obs_dim]);
            assert!(!(term[i] && trunc[i]), "{name}: env {i} both terminated and truncated");
            if term[i] || trunc[i] {
                assert_ne!(o, f, "{name}: env {i} ended but final_obs equals the reset obs");
                let end = env
                    .finished_episodes()
                    .iter()
                    .find(|e| e.env == i)
                    .expect("ended episodes are reported");
                assert_eq!(end.len, lens[i]);
                assert!((end.ret - rets[i]).abs() <= 1e-4 * rets[i].abs().max(1.0));
                if trunc[i] {
                    assert_eq!(
                        lens[i],
                        env.max_episode_steps(),
                        "{name}: truncated before the time limit"
                    );
                    truncations += 1;
                }
                lens[i] = 0;
                rets[i] = 0.0;
                ended += 1;
            } else {
                assert_eq!(o, f, "{name}: env {i} final_obs differs from obs mid-episode");
            }
        }
        assert_eq!(env.finished_episodes().len(), ended);
    }
    let _ = truncations;
}

/// One Gymnasium Pendulum-v1 transition.
pub struct Row {
    pub theta: f64,
    pub theta_dot: f64,
    pub action: f64,
    pub next_theta: f64,
    pub next_theta_dot: f64,
    pub obs: [f64; 3],
    pub reward: f64,
}

pub fn reference_rows() -> Vec<Row> {
    // Gymnasium 1.4.0's own Pendulum-v1 transitions (a copy of shared/reference; see
    // tests/fixtures/README.md), built in so the test needs no path at run time.
    let text = include_str!("../fixtures/pendulum_v1_transitions.json");
    let json: serde_json::Value = serde_json::from_str(text).expect("the reference is valid JSON");
    let f = |v: &serde_json::Value| v.as_f64().expect("reference fields are numbers");
    json["rows"]
        .as_array()
        .expect("the reference has a `rows` array")
        .iter()
        .map(|r| Row {
            theta: f(&r["theta"]),
            theta_dot: f(&r["theta_dot"]),
            action: f(&r["action"]),
            next_theta: f(&r["next_theta"]),
            next_theta_dot: f(&r["next_theta_dot"]),
            obs: [f(&r["obs"][0]), f(&r["obs"][1]), f(&r["obs"][2])],
            reward: f(&r["reward"]),
        })
        .collect()
}
