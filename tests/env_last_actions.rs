//! `LastActions`: the observation ends with the last k actions sent, newest first, clipped as
//! the env clips them, zero at every episode start. With a latency up to k, the actions still on
//! their way are then part of the observation, which is what makes it Markov again.

use swarmrl::checkpoint::Snapshot;
use swarmrl::env::randomize::Sample;
use swarmrl::env::{self, BoxSpace, Env, LastActions, Randomization, VecEnv, Vectorized};
use swarmrl::rng::{stream, Stream};

/// obs = [steps so far, last applied action]; env 1 terminates at its third step.
struct Counter {
    steps: f32,
    stop: Option<f32>,
}

impl Env for Counter {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(2, -100.0, 100.0)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::new(vec![-1.0, -0.5], vec![1.0, 2.0])
    }
    fn max_episode_steps(&self) -> u32 {
        5
    }
    fn set_params(&mut self, _: &Sample) {}
    fn reset(&mut self, _: &mut Stream, obs: &mut [f32]) {
        self.steps = 0.0;
        obs.copy_from_slice(&[0.0, 0.0]);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        self.steps += 1.0;
        obs.copy_from_slice(&[self.steps, action[0] + 10.0 * action[1]]);
        (1.0, self.stop == Some(self.steps))
    }
}

fn counters(latency: u32, k: usize) -> LastActions {
    let r = Randomization { latency_min: latency, latency_max: latency, ..Randomization::none() };
    let inner = Vectorized::new("counter", 2, 0, r, |i| Counter {
        steps: 0.0,
        stop: (i == 1).then_some(3.0),
    })
    .unwrap();
    LastActions::new(Box::new(inner), k, 0)
}

/// Every value of two envs over two episodes, written out: the history shifts, clips to the
/// action box (7 → 1, −3 → −0.5), and restarts from zeros with the episode, while `final_obs`
/// keeps the history the episode ended with.
#[test]
fn the_last_actions_follow_the_observation_newest_first() {
    let mut env = counters(0, 2);
    let space = env.observation_space().clone();
    assert_eq!(space.low, [-100.0, -100.0, -1.0, -0.5, -1.0, -0.5]);
    assert_eq!(space.high, [100.0, 100.0, 1.0, 2.0, 1.0, 2.0]);
    assert_eq!(env.reset(0), &[0.0; 12]);
    let a = |t: f32| [0.1 * t, -3.0, 7.0, 0.25 * t];
    let s = env.step(&a(1.0)).unwrap();
    assert_eq!(&s.obs[..6], &[1.0, 0.1 - 5.0, 0.1, -0.5, 0.0, 0.0]);
    assert_eq!(&s.obs[6..], &[1.0, 1.0 + 2.5, 1.0, 0.25, 0.0, 0.0]);
    let s = env.step(&a(2.0)).unwrap();
    assert_eq!(&s.obs[..6], &[2.0, 0.2 - 5.0, 0.2, -0.5, 0.1, -0.5]);
    assert_eq!(&s.obs[6..], &[2.0, 1.0 + 5.0, 1.0, 0.5, 1.0, 0.25]);
    // Env 1 terminates: its final observation keeps the history, the next episode starts empty.
    let s = env.step(&a(3.0)).unwrap();
    assert!(s.terminated[1]);
    let fin1 = [3.0, 1.0 + 7.5, 1.0, 0.75, 1.0, 0.5];
    assert_eq!(&s.final_obs[6..], &fin1);
    assert_eq!(&s.obs[6..], &[0.0; 6]);
    assert_eq!(&s.obs[..6], &s.final_obs[..6]);
    let s = env.step(&a(4.0)).unwrap();
    assert_eq!(&s.obs[6..], &[1.0, 1.0 + 10.0, 1.0, 1.0, 0.0, 0.0]);
    // Env 0 is truncated at its fifth step.
    let s = env.step(&a(5.0)).unwrap();
    assert!(s.truncated[0] && !s.terminated[0]);
    assert_eq!(&s.final_obs[..6], &[5.0, 0.5 - 5.0, 0.5, -0.5, 0.4, -0.5]);
    assert_eq!(&s.obs[..6], &[0.0; 6]);
    assert_eq!(env.finished_episodes().len(), 1);
}

/// The point of the history: with a latency of k, the action the env applies next was sent k
/// steps ago, and it is in the observation, at position k − 1 of the history.
#[test]
fn with_latency_k_the_next_applied_action_is_in_the_observation() {
    for k in 1..=3u32 {
        let mut env = counters(k, k as usize);
        let mut rng = Stream::new(k as u64, stream::TEST);
        let mut obs = env.reset(0).to_vec();
        for t in 0..12 {
            let act: Vec<f32> = (0..4).map(|_| rng.uniform(-1.0, 1.0)).collect();
            let expect: Vec<f32> = (0..2)
                .map(|i| {
                    let h = &obs[i * (2 + 2 * k as usize) + 2..][(k as usize - 1) * 2..][..2];
                    h[0] + 10.0 * h[1]
                })
                .collect();
            let s = env.step(&act).unwrap();
            let applied: Vec<f32> =
                (0..2).map(|i| s.final_obs[i * (2 + 2 * k as usize) + 1]).collect();
            assert_eq!(applied, expect, "latency {k}, step {t}");
            obs = s.obs.to_vec();
        }
    }
}

/// On real envs the wrapped observation's first part is the unwrapped env's, bit for bit, over
/// episode ends (the pendulum truncates at 200 steps), and the rest is the clipped history.
#[test]
fn real_envs_observe_their_own_state_then_the_history() {
    for (name, k, preset) in [("pendulum", 1u32, "shifted"), ("cheetah", 2, "default")] {
        let plain = Randomization::preset(preset).unwrap();
        let seen = Randomization { obs_last_actions: k, ..plain.clone() };
        let mut a = env::make(name, 3, 11, &plain).unwrap();
        let mut b = env::make(name, 3, 11, &seen).unwrap();
        let (d, ad) = (a.observation_space().dim(), a.action_space().dim());
        let high = a.action_space().high.clone();
        assert_eq!(b.observation_space().dim(), d + k as usize * ad);
        let mut rng = Stream::new(3, stream::TEST);
        let mut history = vec![vec![0.0f32; k as usize * ad]; 3];
        let mut ends = 0;
        for t in 0..230 {
            // Some actions outside the box, to see them clipped.
            let act: Vec<f32> =
                (0..3 * ad).map(|j| 1.5 * high[j % ad] * rng.uniform(-1.0, 1.0)).collect();
            let sa = a.step(&act).unwrap();
            let (oa, fa, done): (Vec<f32>, Vec<f32>, Vec<bool>) = (
                sa.obs.to_vec(),
                sa.final_obs.to_vec(),
                sa.terminated.iter().zip(sa.truncated).map(|(x, y)| *x || *y).collect(),
            );
            let sb = b.step(&act).unwrap();
            let w = d + k as usize * ad;
            for i in 0..3 {
                let h = &mut history[i];
                h.rotate_right(ad);
                for j in 0..ad {
                    let (lo, hi) = (-high[j], high[j]);
                    h[j] = act[i * ad + j].clamp(lo, hi);
                }
                let (rb, fb) = (&sb.obs[i * w..][..w], &sb.final_obs[i * w..][..w]);
                assert_eq!(
                    rb[..d].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    oa[i * d..][..d].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    "{name} env {i} step {t}"
                );
                assert_eq!(&fb[..d], &fa[i * d..][..d], "{name} env {i} step {t}: final");
                assert_eq!(&fb[d..], &h[..], "{name} env {i} step {t}: final history");
                if done[i] {
                    ends += 1;
                    h.fill(0.0);
                }
                assert_eq!(&rb[d..], &h[..], "{name} env {i} step {t}: history");
            }
        }
        assert!(ends > 0 || name == "cheetah", "{name}: no episode ended");
    }
}

/// A checkpoint carries the history: stepping on after a restore matches stepping on without.
#[test]
fn the_history_survives_a_checkpoint() {
    let r = Randomization { obs_last_actions: 2, ..Randomization::preset("default").unwrap() };
    for name in ["pendulum", "hopper"] {
        let mut a = env::make(name, 3, 21, &r).unwrap();
        let ad = a.action_space().dim();
        let mut rng = Stream::new(5, stream::TEST);
        let mut actions =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect() };
        let mut last = Vec::new();
        for _ in 0..37 {
            last = a.step(&actions(3 * ad)).unwrap().obs.to_vec();
        }
        let mut snap = Snapshot::new();
        a.save_state(&mut snap, "env").unwrap();
        let mut b = env::make(name, 3, 999, &r).unwrap();
        assert_eq!(b.load_state(&snap, "env").unwrap(), last, "{name}: restored observations");
        for t in 0..40 {
            let act = actions(3 * ad);
            let oa = a.step(&act).unwrap().obs.to_vec();
            let ob = b.step(&act).unwrap().obs.to_vec();
            assert_eq!(
                oa.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                ob.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{name}: step {t} after restore"
            );
        }
        // A checkpoint without the history is refused, by its key.
        let mut plain = Snapshot::new();
        env::make(name, 3, 21, &Randomization::preset("default").unwrap())
            .unwrap()
            .save_state(&mut plain, "env")
            .unwrap();
        let err = b.load_state(&plain, "env").unwrap_err().to_string();
        assert!(err.contains("last_actions"), "{err}");
    }
}

/// Observing no actions leaves the env as it is.
#[test]
fn zero_last_actions_pass_the_env_through() {
    let mut env = counters(1, 0);
    assert_eq!(env.observation_space().dim(), 2);
    for t in 1..=6 {
        let s = env.step(&[0.5, 0.25, 0.1, 0.2]).unwrap();
        assert_eq!(s.obs.len(), 4);
        assert_eq!(s.final_obs[0], ((t - 1) % 5 + 1) as f32);
    }
}

#[test]
fn more_than_eight_last_actions_are_refused() {
    let r = Randomization { obs_last_actions: 9, ..Randomization::none() };
    let err = env::make("pendulum", 1, 0, &r).err().unwrap().to_string();
    assert!(err.contains("observed last actions") && err.contains('8'), "{err}");
}

mod common;

/// The policy's `policy.safetensors` metadata, from its JSON header.
fn metadata(path: &std::path::Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    header["__metadata__"].clone()
}

/// A policy that observes its last actions keeps observing them wherever it goes: its file says
/// how many, and evaluation on another preset, rendering, ONNX export and a fine-tune on the
/// shifted robot all build the env with them (each would refuse a policy whose input width
/// does not match the env's).
#[test]
fn a_policy_that_observes_its_last_actions_keeps_them_downstream() {
    let tmp = common::Scratch::new("lastactions");
    let bin = env!("CARGO_BIN_EXE_swarmrl");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin)
            .args(args)
            .current_dir(tmp.dir())
            .output()
            .expect("the swarmrl binary runs");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        out
    };
    #[rustfmt::skip]
    run(&["ppo", "--env", "pendulum", "--envs", "16", "--steps", "1024", "--device", "cpu",
        "--out", "ppo", "--set", "ppo.minibatches=2", "--set", "ppo.hidden=[16,16]",
        "--set", "run.eval_episodes=2", "--set", "run.env_preset=default",
        "--set", "randomize.obs_last_actions=2"]);
    let meta = metadata(&tmp.path("ppo/policy.safetensors"));
    assert_eq!(meta["obs_last_actions"], "2", "{meta}");
    let eval = run(&["eval", "--run", "ppo", "--preset", "shifted", "--episodes", "2"]);
    let json: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert!(json["mean"].as_f64().unwrap() < 0.0, "{json}");
    #[rustfmt::skip]
    run(&["render", "--env", "pendulum", "--policy", "ppo/policy.safetensors", "--steps", "5",
        "--out", "p.gif"]);
    run(&["export", "ppo", "--format", "onnx", "--out", "p.onnx"]);
    let onnx = std::fs::read(tmp.path("p.onnx")).unwrap();
    assert!(onnx.windows(16).any(|w| w == b"obs_last_actions"), "the ONNX metadata says it");
    #[rustfmt::skip]
    run(&["finetune", "--from", "ppo", "--steps", "400", "--device", "cpu", "--out", "ft",
        "--set", "sac.hidden=[16,16]", "--set", "finetune.learning_starts=100",
        "--set", "finetune.critic_warmup=50", "--set", "finetune.sim_steps=200",
        "--set", "finetune.critic_pretrain=20", "--set", "finetune.eval_episodes=2",
        "--set", "run.eval_episodes=2", "--set", "finetune.scratch=false"]);
    let meta = metadata(&tmp.path("ft/policy.safetensors"));
    assert_eq!(meta["obs_last_actions"], "2", "{meta}");
}
