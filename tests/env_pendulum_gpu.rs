//! The GPU pendulum (`shaders/pendulum.wgsl`) against Gymnasium's own Pendulum-v1 transitions,
//! and step for step against the CPU env `PendulumVec`, auto-resets included.

mod common;
mod env_common;

use env_common::reference_rows;
use swarmrl::backend::{Backend, View};
use swarmrl::env::pendulum::PendulumVec;
use swarmrl::env::pendulum_gpu::PendulumGpu;
use swarmrl::env::{Randomization, VecEnv};
use swarmrl::rng::{stream, Stream};

/// All 2000 rows as one step of 2000 GPU envs, to 1e-5 (the CPU env's tolerance; see
/// `tests/env_pendulum.rs` for why 1e-5 holds in f32).
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_env_matches_gymnasium_on_every_reference_row() {
    let gpu = common::gpu();
    let rows = reference_rows();
    assert_eq!(rows.len(), 2000);
    let mut env = PendulumGpu::new(gpu, rows.len(), 0).unwrap();
    let theta: Vec<f32> = rows.iter().map(|r| r.theta as f32).collect();
    let theta_dot: Vec<f32> = rows.iter().map(|r| r.theta_dot as f32).collect();
    env.set_state(&theta, &theta_dot).unwrap();
    let actions = gpu.upload(&rows.iter().map(|r| r.action as f32).collect::<Vec<_>>()).unwrap();
    env.step(&actions).unwrap();
    let step = env.read_step().unwrap();
    let (th, thd) = env.state().unwrap();
    assert!(step.terminated.iter().chain(&step.truncated).all(|&d| !d));
    for (i, r) in rows.iter().enumerate() {
        assert!(
            (th[i] as f64 - r.next_theta).abs() <= 1e-5,
            "row {i}: theta {} vs {}",
            th[i],
            r.next_theta
        );
        assert!(
            (thd[i] as f64 - r.next_theta_dot).abs() <= 1e-5,
            "row {i}: theta_dot {} vs {}",
            thd[i],
            r.next_theta_dot
        );
        assert!(
            (step.reward[i] as f64 - r.reward).abs() <= 1e-5,
            "row {i}: reward {} vs {}",
            step.reward[i],
            r.reward
        );
        for k in 0..3 {
            let (got, want) = (step.obs[3 * i + k] as f64, r.obs[k]);
            assert!((got - want).abs() <= 1e-5, "row {i}: obs[{k}] {got} vs {want}");
            assert_eq!(
                step.final_obs[3 * i + k],
                step.obs[3 * i + k],
                "row {i}: final_obs = obs when not done"
            );
        }
    }
}

fn assert_close(what: &str, t: usize, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= tol && g.is_finite(), "step {t}: {what}[{i}] gpu {g} vs cpu {w}");
    }
}

/// 64 envs from the same seed, 300 steps of the same random actions (some beyond the ±2 clip):
/// every output agrees, the 200-step time limit truncates (never terminates) and resets on the
/// device, and the episode statistics agree. Nominal, and with each randomisation preset: the
/// auto-reset then draws each episode's mass, gain, noise level and latency on the device, and
/// the delay lines and noise streams run there.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_env_matches_cpu_env_across_the_time_limit() {
    for preset in ["none", "default", "shifted"] {
        eprintln!("preset {preset}:");
        gpu_env_matches_cpu_env_with(&Randomization::preset(preset).unwrap());
    }
}

fn gpu_env_matches_cpu_env_with(randomization: &Randomization) {
    let gpu = common::gpu();
    let (n, seed) = (64, 7);
    let mut cpu = PendulumVec::new(n, seed, randomization.clone()).unwrap();
    let mut env = PendulumGpu::randomized(gpu, n, seed, randomization).unwrap();
    let first = gpu.read(View::new(env.obs(), 0, 3 * n)).unwrap();
    assert_eq!(first, cpu.reset(seed), "reset states are drawn by the CPU env's own code");

    let actions = gpu.zeros(n).unwrap();
    let mut rng = Stream::new(1, stream::TEST);
    let mut returns = vec![0.0f64; n];
    let mut worst = 0.0f32;
    for t in 1..=300 {
        let a: Vec<f32> = (0..n).map(|_| rng.uniform(-2.5, 2.5)).collect();
        gpu.write(View::new(&actions, 0, n), &a).unwrap();
        env.step(&actions).unwrap();
        let want = cpu.step(&a).unwrap();
        let got = env.read_step().unwrap();
        assert_close("obs", t, &got.obs, want.obs, 1e-4);
        assert_close("final_obs", t, &got.final_obs, want.final_obs, 1e-4);
        assert_close("reward", t, &got.reward, want.reward, 1e-4);
        assert_eq!(got.terminated, want.terminated, "step {t}: terminated");
        assert_eq!(got.truncated, want.truncated, "step {t}: truncated");
        assert!(got.terminated.iter().all(|&d| !d), "step {t}: Pendulum-v1 never terminates");
        assert_eq!(got.truncated.iter().all(|&d| d), t == 200, "step {t}: truncation only at 200");
        for (i, (g, w)) in got.obs.iter().zip(want.obs).enumerate() {
            worst = worst.max((g - w).abs());
            if t == 200 {
                // The auto-reset: obs is the new episode's, final_obs the old one's last.
                assert_ne!(got.obs[i], got.final_obs[i], "step 200: env {} did not reset", i / 3);
            }
        }
        for (r, &x) in returns.iter_mut().zip(&got.reward) {
            *r += x as f64;
        }
        if t == 200 {
            let mut ends = got.finished.clone();
            ends.sort_by_key(|e| e.env);
            assert_eq!(ends.len(), n);
            for (e, cpu_end) in ends.iter().zip(cpu.finished_episodes()) {
                assert_eq!((e.env, e.len), (cpu_end.env, 200));
                // Summed in f32 on the device, in f64 on the host.
                assert!(
                    (e.ret - cpu_end.ret).abs() <= 1e-3 * cpu_end.ret.abs().max(1.0),
                    "{e:?} vs {cpu_end:?}"
                );
                assert!((e.ret - returns[e.env]).abs() <= 1e-3 * returns[e.env].abs().max(1.0));
            }
            let (th, thd) = env.state().unwrap();
            let identical = (0..n).filter(|&i| (th[i], thd[i]) == cpu.state(i)).count();
            eprintln!("auto-reset states bit-identical to PendulumVec in {identical}/{n} envs");
            for i in 0..n {
                let (cth, cthd) = cpu.state(i);
                assert!(
                    (th[i] - cth).abs() <= 1e-6 && (thd[i] - cthd).abs() <= 1e-6,
                    "env {i}: reset state"
                );
            }
        } else {
            assert!(got.finished.is_empty(), "step {t}: no episode ends");
        }
    }
    eprintln!("largest |obs_gpu − obs_cpu| over 300 steps: {worst:.2e}");
}

/// Actions written by a backend op (recorded, not yet submitted) are what the step sees: the
/// env flushes the backend's encoder before its own submission.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn step_sees_actions_recorded_by_backend_ops() {
    let gpu = common::gpu();
    let n = 300; // more than one workgroup
    let mut cpu = PendulumVec::new(n, 3, Randomization::none()).unwrap();
    let mut env = PendulumGpu::new(gpu, n, 3).unwrap();
    let actions = gpu.zeros(n).unwrap();
    for (t, a) in [1.5f32, -0.75, 2.0].into_iter().enumerate() {
        gpu.fill(View::new(&actions, 0, n), a).unwrap();
        env.step(&actions).unwrap();
        let want = cpu.step(&vec![a; n]).unwrap();
        let got = env.read_step().unwrap();
        assert_close("obs", t, &got.obs, want.obs, 1e-5);
        assert_close("reward", t, &got.reward, want.reward, 1e-5);
    }
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn reset_restarts_every_episode_and_bad_inputs_are_errors() {
    let gpu = common::gpu();
    let n = 5;
    let mut env = PendulumGpu::new(gpu, n, 11).unwrap();
    let start = env.read_step().unwrap();
    let actions = gpu.upload(&[0.5; 5]).unwrap();
    for _ in 0..3 {
        env.step(&actions).unwrap();
    }
    assert_ne!(env.read_step().unwrap().obs, start.obs);
    env.reset(11).unwrap();
    let again = env.read_step().unwrap();
    assert_eq!(again.obs, start.obs);
    assert!(again.reward.iter().all(|&r| r == 0.0) && again.truncated.iter().all(|&d| !d));
    // The episode counters restarted too: the time limit comes 200 steps after the reset.
    for t in 1..=200 {
        env.step(&actions).unwrap();
        if t >= 199 {
            assert_eq!(env.read_step().unwrap().truncated.iter().all(|&d| d), t == 200, "step {t}");
        }
    }

    let short = gpu.zeros(n - 1).unwrap();
    assert!(matches!(env.step(&short), Err(swarmrl::Error::Env(_))));
    assert!(matches!(env.set_state(&[0.0; 4], &[0.0; 5]), Err(swarmrl::Error::Env(_))));
    assert!(matches!(PendulumGpu::new(gpu, 0, 0), Err(swarmrl::Error::Config(_))));
}

/// A checkpoint of the GPU pendulum is `PendulumVec`'s: saved mid-episode, it restores into a
/// fresh GPU env and into the CPU env, and all three then step alike, through the time limit's
/// auto-reset (which draws from the restored reset streams). Nominal and randomised (the
/// delay lines, noise levels and noise streams travel in the checkpoint); a checkpoint of
/// another seed's run is refused.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn checkpoints_restore_on_either_backend() {
    for preset in ["none", "default"] {
        checkpoints_restore_with(&Randomization::preset(preset).unwrap());
    }
}

fn checkpoints_restore_with(randomization: &Randomization) {
    use swarmrl::env::DeviceEnv;
    use swarmrl::train::checkpoint::Snapshot;
    let gpu = common::gpu();
    let (n, seed) = (33, 5);
    let mut env = PendulumGpu::randomized(gpu, n, seed, randomization).unwrap();
    let actions = gpu.zeros(n).unwrap();
    let mut rng = Stream::new(2, stream::TEST);
    let act = |rng: &mut Stream| -> Vec<f32> { (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect() };
    for _ in 0..150 {
        gpu.write(View::new(&actions, 0, n), &act(&mut rng)).unwrap();
        DeviceEnv::step(&mut env, gpu, View::new(&actions, 0, n)).unwrap();
    }
    let mut snap = Snapshot::new();
    env.save_state(gpu, &mut snap, "env").unwrap();

    let mut restored = PendulumGpu::randomized(gpu, n, seed, randomization).unwrap();
    restored.load_state(gpu, &snap, "env").unwrap();
    let mut cpu = PendulumVec::new(n, seed, randomization.clone()).unwrap();
    cpu.reset(seed);
    let cpu_obs = cpu.load_state(&snap, "env").unwrap();
    let obs = gpu.read(View::new(env.obs(), 0, 3 * n)).unwrap();
    assert_eq!(gpu.read(View::new(restored.obs(), 0, 3 * n)).unwrap(), obs);
    assert_eq!(cpu_obs, obs);
    let mut ends = 0;
    for t in 0..100 {
        let a = act(&mut rng);
        gpu.write(View::new(&actions, 0, n), &a).unwrap();
        DeviceEnv::step(&mut env, gpu, View::new(&actions, 0, n)).unwrap();
        DeviceEnv::step(&mut restored, gpu, View::new(&actions, 0, n)).unwrap();
        let torques: Vec<f32> = a.iter().map(|x| 2.0 * x).collect();
        let want = cpu.step(&torques).unwrap();
        let (g, r) = (env.read_step().unwrap(), restored.read_step().unwrap());
        assert_eq!(g, r, "step {t}: the restored GPU env diverged");
        assert_close("obs after restore", t, &g.obs, want.obs, 1e-4);
        ends += g.finished.len();
        for (e, c) in g.finished.iter().zip(cpu.finished_episodes()) {
            assert_eq!((e.env, e.len), (c.env, c.len));
            assert!((e.ret - c.ret).abs() <= 1e-3 * c.ret.abs(), "step {t}: {e:?} vs {c:?}");
        }
    }
    assert_eq!(ends, n, "every env crosses its time limit after the restore");

    // Another seed's checkpoint is refused, naming the env.
    let other = PendulumVec::new(n, seed + 1, randomization.clone()).unwrap();
    let mut snap = Snapshot::new();
    other.save_state(&mut snap, "env").unwrap();
    let e = restored.load_state(gpu, &snap, "env").unwrap_err().to_string();
    assert!(e.contains("env 0's random streams are not this run's"), "{e}");
}
