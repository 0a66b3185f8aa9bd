//! PPO: GAE against a hand computation, a deterministic learning smoke test, CPU–GPU agreement,
//! and the main job end to end on its quick budget.

mod common;

use swarmrl::algo::ppo::{EvalSpec, GradClip, KlSchedule, Ppo, PpoConfig, PpoLearner};
use swarmrl::backend::{Backend, Squash};
use swarmrl::env::{self, Randomization};
use swarmrl::env::{eval_seed, evaluate};
use swarmrl::rng::{stream, Stream};
use swarmrl::train::session::{self, Session};

fn config(hidden: Vec<usize>, minibatches: usize) -> PpoConfig {
    PpoConfig {
        rollout: 16,
        epochs: 10,
        minibatches,
        gamma: 0.9,
        gae_lambda: 0.95,
        clip: 0.2,
        clip_value: false,
        vf_coef: 0.5,
        ent_coef: 0.0,
        lr: 1e-3,
        max_grad_norm: 0.5,
        grad_clip: GradClip::Network,
        mean_in_env_units: false,
        action_box: None,
        target_kl: None,
        kl_schedule: KlSchedule::Epoch,
        kl_lr_max: swarmrl::backend::KL_LR_MAX,
        squash: Squash::Tanh,
        sde_sample_freq: None,
        hidden,
        state_dependent_std: false,
        init_log_std: 0.0,
        normalize_obs: true,
        normalize_advantages: true,
        stagger_episodes: false,
    }
}

/// Two envs, three steps: env 0 ends at step 1 (its reward already carries any γV(s_final)
/// of a truncation), env 1 runs on and bootstraps from the last value.
#[test]
fn gae_matches_hand_computation() {
    let (g, l) = (0.9f64, 0.8f64);
    let reward = [1.0, 2.0, 0.5, -1.0, 0.25, 3.0];
    let value = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    let done = [false, false, true, false, false, false];
    let last = [0.7, 0.8];
    let (adv, ret) =
        Ppo::<swarmrl::backend::CpuBackend>::gae(&reward, &value, &done, &last, 2, g, l);
    // env 0: t=2 uses V=0.7; t=1 is terminal (δ = r − V); t=0 bootstraps from V(t=1) = 0.3.
    let d02 = 0.25 + g * 0.7 - 0.5;
    let d01 = 0.5 - 0.3;
    let d00 = 1.0 + g * 0.3 - 0.1;
    let a01 = d01;
    let a00 = d00 + g * l * a01;
    // env 1 never ends.
    let d12 = 3.0 + g * 0.8 - 0.6;
    let d11 = -1.0 + g * 0.6 - 0.4;
    let d10 = 2.0 + g * 0.4 - 0.2;
    let a12 = d12;
    let a11 = d11 + g * l * a12;
    let a10 = d10 + g * l * a11;
    let want = [a00, a10, a01, a11, d02, a12];
    for i in 0..6 {
        assert!((adv[i] - want[i]).abs() < 1e-12, "adv[{i}] = {}, want {}", adv[i], want[i]);
        assert!((ret[i] - (want[i] + value[i])).abs() < 1e-12);
    }
}

fn random_return(episodes: usize, seed: u64) -> f64 {
    let mut s = Stream::new(seed, stream::TEST);
    evaluate(
        &mut |_o, n| Ok((0..n).map(|_| s.uniform(-1.0, 1.0)).collect()),
        "pendulum",
        episodes,
        eval_seed(seed),
        &Randomization::none(),
    )
    .unwrap()
    .mean
}

fn train<B: Backend>(
    be: &B,
    envs: usize,
    steps: u64,
    hidden: Vec<usize>,
    minibatches: usize,
) -> Vec<f64> {
    let mut e = env::make("pendulum", envs, 4, &Randomization::none()).unwrap();
    let mut ppo = Ppo::new(be, config(hidden, minibatches), 3, 1, envs, 10, 4).unwrap();
    let spec = EvalSpec {
        env: "pendulum".into(),
        episodes: 10,
        seed: eval_seed(4),
        randomization: Randomization::none(),
        every: 1,
    };
    let mut curve = Vec::new();
    let mut host = swarmrl::env::HostEnv::new(be, e.as_mut()).unwrap();
    let mut learner = PpoLearner::new(be, &mut ppo, &mut host, 4, Some(&spec)).unwrap();
    let on_log = &mut |line: &session::LogLine| {
        curve.push(line.metrics.iter().find(|m| m.0 == "eval_return").unwrap().1);
        Ok(())
    };
    session::train(be, &mut learner, Session::new(steps, on_log)).unwrap();
    curve
}

#[test]
fn ppo_learns_pendulum() {
    let curve = train(&common::cpu(), 4096, 6 * 4096 * 16, vec![64, 64], 32);
    let random = random_return(10, 4);
    let last = *curve.last().unwrap();
    eprintln!("ppo eval curve {curve:?}, random {random:.0}");
    assert!(last > random + 250.0, "PPO did not learn: {last:.0} vs random {random:.0}");
    // Deterministic: the same seed gives the same curve.
    assert_eq!(curve[..2], train(&common::cpu(), 4096, 2 * 4096 * 16, vec![64, 64], 32)[..]);
}

/// A few PPO iterations on the GPU (lavapipe in CI) and on the CPU from the same seed agree.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn ppo_gpu_and_cpu_agree() {
    let gpu = common::gpu();
    let cpu = train(&common::cpu(), 64, 2 * 64 * 16, vec![16, 16], 4);
    let gpu = train(gpu, 64, 2 * 64 * 16, vec![16, 16], 4);
    for (a, b) in cpu.iter().zip(&gpu) {
        assert!((a - b).abs() <= 1e-3 * a.abs().max(1.0), "cpu {cpu:?} gpu {gpu:?}");
    }
}

/// The learning rate each iteration logs, under `schedule` toward `target`.
fn lr_curve(schedule: KlSchedule, target: f64, max_lr: f32, envs: usize, mb: usize) -> Vec<f64> {
    let be = common::cpu();
    let mut cfg = config(vec![8], mb);
    (cfg.target_kl, cfg.kl_schedule, cfg.epochs) = (Some(target), schedule, 3);
    cfg.kl_lr_max = max_lr;
    let mut host = env::make("pendulum", envs, 4, &Randomization::none()).unwrap();
    let mut host_env = swarmrl::env::HostEnv::new(&be, host.as_mut()).unwrap();
    let (lines, _) = train_on(&be, cfg, &mut host_env, 6 * envs as u64 * 16);
    lines.iter().map(|l| l.iter().find(|m| m.0 == "lr").unwrap().1).collect()
}

/// Against a target no update can meet (every KL is above 2·target, or below target/2), the
/// rule moves the lr by exactly ×1.5 once per epoch under `Epoch`, once per rollout under
/// `Rollout`, and once per minibatch but the first under `Minibatch` (whose KL is exactly 0,
/// which leaves the lr), within its bounds: the rule reads the KL it says it reads, as often
/// as it says.
#[test]
fn kl_schedules_move_the_lr_as_often_as_they_say() {
    let lr0 = 1e-3f64;
    let (min, max) = (swarmrl::backend::KL_LR_MIN as f64, swarmrl::backend::KL_LR_MAX as f64);
    // 40 envs × 16 steps in 5 minibatches; 3 epochs.
    for (schedule, per_iter) in
        [(KlSchedule::Epoch, 3), (KlSchedule::Rollout, 1), (KlSchedule::Minibatch, 14)]
    {
        let falling = lr_curve(schedule, 1e-9, max as f32, 40, 5);
        let rising = lr_curve(schedule, 1e3, max as f32, 40, 5);
        for (i, (f, r)) in falling.iter().zip(&rising).enumerate() {
            let k = (per_iter * (i + 1)) as i32;
            let (want_f, want_r) =
                ((lr0 / 1.5f64.powi(k)).max(min), (lr0 * 1.5f64.powi(k)).min(max));
            // Below 1e-4 an update moves the policy by less than f32 resolves in the KL.
            if want_f >= 1e-4 {
                assert!(
                    (f / want_f - 1.0).abs() < 1e-4,
                    "{schedule:?} iteration {i}: lr {f}, want {want_f}"
                );
            }
            assert!(
                (r / want_r - 1.0).abs() < 1e-4,
                "{schedule:?} iteration {i}: lr {r}, want {want_r}"
            );
        }
        // A ceiling of 1.2 × lr: the first raise stops at it, and there the lr stays.
        let capped = lr_curve(schedule, 1e3, 1.2e-3, 40, 5);
        for (i, r) in capped.iter().enumerate() {
            assert!((r / 1.2e-3 - 1.0).abs() < 1e-6, "{schedule:?} iteration {i}: capped lr {r}");
        }
    }
}

/// The early stop (SB3's `target_kl`) against a bound every update passes (1e-9): the first
/// minibatch's KL is exactly 0, since the policy is still the rollout's, so it steps; the second
/// steps and its KL ends the rollout's updates, so 2 of 3 × 5 take effect, in every iteration
/// (the lr is written back at each rollout; left at 0 the second iteration's KLs would all be
/// 0 and count 15). Against a bound none passes (1e3), all 15 do. The lr logged stays ppo.lr.
#[test]
fn early_stop_ends_each_rollouts_updates_at_the_kl_bound() {
    let be = common::cpu();
    for (target, want) in [(1e-9, 2.0), (1e3, 15.0)] {
        let mut cfg = config(vec![8], 5);
        (cfg.target_kl, cfg.kl_schedule, cfg.epochs) = (Some(target), KlSchedule::EarlyStop, 3);
        let mut host = env::make("pendulum", 40, 4, &Randomization::none()).unwrap();
        let mut dev = swarmrl::env::HostEnv::new(&be, host.as_mut()).unwrap();
        let (lines, _) = train_on(&be, cfg, &mut dev, 3 * 40 * 16);
        assert_eq!(lines.len(), 3);
        for (i, l) in lines.iter().enumerate() {
            let get = |k: &str| l.iter().find(|m| m.0 == k).unwrap().1;
            assert_eq!(get("updates"), want, "target {target}, iteration {i}");
            assert!((get("lr") - 1e-3).abs() < 1e-9, "target {target}, iteration {i}");
        }
    }
}

#[test]
fn minibatches_must_divide_the_rollout() {
    let be = common::cpu();
    let e =
        Ppo::new(&be, config(vec![8], 3), 3, 1, 64, 1, 0).err().expect("3 does not divide 1024");
    assert!(e.to_string().contains("must divide the rollout"), "{e}");
}

/// What one clip spans and the mean's units are named settings, and the lr's ceiling is above
/// its floor: a bad one is a one-line error that names the key, and the env's units need a finite action box of the policy's size.
#[test]
fn ppo_update_settings_refuse_bad_values() {
    for (set, key) in [
        ("ppo.grad_clip=global", "ppo.grad_clip"),
        ("ppo.mean_units=N*m", "ppo.mean_units"),
        ("ppo.kl_lr_max=0", "ppo.kl_lr_max"),
    ] {
        let mut cfg = swarmrl::config::Config::default();
        cfg.apply_sets(&[set]).unwrap();
        let e = PpoConfig::from_config(&cfg).expect_err(set).to_string();
        assert!(e.contains(key) && !e.contains('\n'), "{set}: {e}");
    }
    let be = common::cpu();
    let mut c = config(vec![8], 4);
    c.mean_in_env_units = true;
    for (space, what) in [
        (None, "needs the env's action box"),
        (Some(swarmrl::env::BoxSpace::uniform(2, -2.0, 2.0)), "2 dimensions, the policy 1"),
        (Some(swarmrl::env::BoxSpace::uniform(1, 1.0, 1.0)), "bounds [1, 1]"),
        (Some(swarmrl::env::BoxSpace::uniform(1, f32::NEG_INFINITY, 0.0)), "bounds [-inf, 0]"),
    ] {
        c.action_box = space;
        let e = Ppo::new(&be, c.clone(), 3, 1, 64, 1, 0).err().expect(what).to_string();
        assert!(e.contains(what), "{what}: {e}");
    }
}

#[test]
fn main_job_runs_on_a_tiny_budget() {
    main_job_on("pendulum");
}

/// The robot's job, which a hardware GPU runs, on the CPU at the tiny budget; and an env it
/// does not know is a one-line error.
#[test]
fn main_job_runs_the_robot_when_asked() {
    main_job_on("cheetah");
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_swarmrl"))
        .current_dir(dir.path())
        .env("SWARMRL_QUICK", "1")
        .env("SWARMRL_MAIN_ENV", "walker")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("SWARMRL_MAIN_ENV") && stderr.lines().count() == 1, "{stderr}");
}

fn main_job_on(env: &str) {
    let dir = std::env::temp_dir().join(format!("swarmrl-mainjob-{env}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_swarmrl"))
        .current_dir(&dir)
        .env("SWARMRL_QUICK", "1")
        .env("SWARMRL_MAIN_ENV", env)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report = stdout
        .lines()
        .find_map(|l| l.strip_prefix("report: "))
        .expect("the job says where its report is");
    let report = dir.join(report);
    let root = report.parent().unwrap();
    for f in [
        "summary.md",
        "ppo_return_vs_steps.png",
        "finetune_return.png",
        "final_policy.gif",
        "ppo/policy.safetensors",
        "ppo_randomized/policy.safetensors",
        "finetune/comparison.json",
        "finetune/eval_curve.json",
        "finetune/scratch/eval_curve.json",
    ] {
        assert!(root.join(f).metadata().map(|m| m.len() > 0).unwrap_or(false), "{f} missing");
    }
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.contains("PPO zero-shot") && md.contains("SAC fine-tuned"));
    assert!(md.contains(&format!("PPO on `{env}`")), "{md}");
    assert!(md.contains("preset `none`") && md.contains("preset `default`"), "{md}");
    std::fs::remove_dir_all(&dir).ok();
}

type Metrics = Vec<(&'static str, f64)>;

/// One PPO run on any device env, returning each iteration's metrics and the final actor.
fn train_on<B: Backend>(
    be: &B,
    cfg: PpoConfig,
    env: &mut dyn swarmrl::env::DeviceEnv<B>,
    steps: u64,
) -> (Vec<Metrics>, Vec<f32>) {
    let n = env.num_envs();
    let mut ppo = Ppo::new(be, cfg, 3, 1, n, 1, 4).unwrap();
    let mut lines = Vec::new();
    let mut learner = PpoLearner::new(be, &mut ppo, env, 4, None).unwrap();
    let on_log = &mut |line: &session::LogLine| {
        lines.push(line.metrics.clone());
        Ok(())
    };
    session::train(be, &mut learner, Session::new(steps, on_log)).unwrap();
    (lines, be.read(ppo.actor.params_view()).unwrap())
}

/// With Pendulum resident on the GPU, a PPO iteration (rollout, GAE, update) reads back once,
/// its report; and it trains as PPO on the CPU with the host env does from the same seed,
/// through the time limit's truncations and the KL-adaptive learning rate. The envs run the
/// `default` randomisation (mass, gain, observation noise and latency drawn per episode), which
/// the resident env draws on the device.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn ppo_on_the_resident_pendulum_reads_back_once_per_iteration() {
    // A backend of its own: the read-back counter is per backend, and the suite's shared one
    // counts other tests' reads as they run beside this one.
    let own = swarmrl::backend::device::open_gpu()
        .expect("the adapter query runs")
        .expect("this test needs a GPU adapter and none opens");
    let gpu = &own;
    let mut cfg = config(vec![16, 16], 4);
    cfg.target_kl = Some(0.01);
    cfg.clip_value = true;
    let (envs, iters) = (64usize, 14u64);
    let steps = iters * envs as u64 * 16;
    let dr = Randomization::default_ranges();
    let mut dev = swarmrl::env::Resident::resident_env(gpu, "pendulum", envs, 4, &dr)
        .unwrap()
        .expect("pendulum is resident");
    let before = gpu.read_backs();
    let (gpu_lines, gpu_actor) = train_on(gpu, cfg.clone(), dev.as_mut(), steps);
    // The helper's final read of the actor is the one more.
    assert_eq!(gpu.read_backs() - before, iters + 1, "one read-back per iteration");

    let cpu = common::cpu();
    let mut host = env::make("pendulum", envs, 4, &dr).unwrap();
    let mut host_env = swarmrl::env::HostEnv::new(&cpu, host.as_mut()).unwrap();
    let (cpu_lines, cpu_actor) = train_on(&cpu, cfg, &mut host_env, steps);
    assert_eq!(gpu_lines.len(), cpu_lines.len());
    let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1);
    // Float rounding differs between the backends and chaos amplifies it: the first iterations
    // agree to 1e-4 or so (checked to 2e-3), later ones drift apart as any two PPO runs would.
    for (i, (g, c)) in gpu_lines.iter().zip(&cpu_lines).enumerate() {
        for k in [
            "policy_loss",
            "value_loss",
            "approx_kl",
            "approx_kl_last_epoch",
            "lr",
            "action_std",
            "episode_return",
        ] {
            let (gv, cv) = (get(g, k), get(c, k));
            assert_eq!(gv.is_some(), cv.is_some(), "iteration {i}: {k} logged on one side only");
            let tol = if k == "episode_return" {
                5e-2
            } else if i < 5 {
                2e-3
            } else {
                continue;
            };
            if let (Some(gv), Some(cv)) = (gv, cv) {
                eprintln!("iteration {i}: {k} gpu {gv} cpu {cv}");
                assert!((gv - cv).abs() <= tol * cv.abs(), "iteration {i}: {k} gpu {gv} cpu {cv}");
            }
        }
    }
    let episodes = gpu_lines.iter().filter(|l| get(l, "episode_return").is_some()).count();
    assert!(episodes > 0, "the run must reach the time limit");
    let worst = gpu_actor.iter().zip(&cpu_actor).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    eprintln!("resident GPU vs host CPU: worst actor difference {worst:.2e}");
}

/// A PPO run with gSDE on the GPU and on the CPU from the same seed, both with the host env:
/// the first iterations agree metric by metric (the exploration matrices come from the host's
/// stream, so both sides explore alike; rounding then grows as in any two runs).
/// SB3's recipe (gSDE, the clipped Gaussian, the early stop, one gradient clip over all three
/// networks and the mean in N·m) on both backends: the stop (after each rollout's second
/// minibatch, with a bound of 1e-9), the clip and the scaled steps agree.
/// `stagger_episodes` starts the envs as `env::staggered_steps` draws from the run's seed: an
/// iteration reports episodes exactly when some env's first truncation, at step 200 − kᵢ,
/// falls inside its rollout, each counted as the full 200 steps; without it no episode ends
/// before step 200, where all end together.
fn staggered_starts_end_episodes_from_the_first_rollout<B: swarmrl::env::Resident>(be: &B) {
    let (envs, seed) = (64usize, 4u64);
    for stagger in [true, false] {
        let mut cfg = config(vec![8], 2);
        cfg.stagger_episodes = stagger;
        let mut host = env::make("pendulum", envs, seed, &Randomization::none()).unwrap();
        let mut dev =
            swarmrl::env::on_device(be, host.as_mut(), seed, &Randomization::none()).unwrap();
        let (lines, _) = train_on(be, cfg, dev.as_mut(), 13 * envs as u64 * 16);
        let start = match stagger {
            true => swarmrl::env::staggered_steps(envs, 200, seed),
            false => vec![0; envs],
        };
        for (j, line) in lines.iter().enumerate() {
            let rollout = 16 * j as u32 + 1..=16 * (j as u32 + 1);
            let ends = start.iter().any(|k| rollout.contains(&(200 - k)));
            let len = line.iter().find(|m| m.0 == "episode_length").map(|m| m.1);
            assert_eq!(len, ends.then_some(200.0), "stagger {stagger}, iteration {j}");
        }
        assert!(lines.len() == 13, "{} iterations", lines.len());
    }
}

#[test]
fn staggered_starts_end_episodes_from_the_first_rollout_on_the_cpu() {
    staggered_starts_end_episodes_from_the_first_rollout(&common::cpu());
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn staggered_starts_end_episodes_from_the_first_rollout_on_the_gpu() {
    staggered_starts_end_episodes_from_the_first_rollout(common::gpu());
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn ppo_with_sde_clip_and_early_stop_agrees_on_gpu_and_cpu() {
    let mut cfg = config(vec![16, 16], 4);
    (cfg.sde_sample_freq, cfg.squash, cfg.init_log_std) = (Some(4), Squash::Clip, 1.0);
    (cfg.target_kl, cfg.kl_schedule) = (Some(1e-9), KlSchedule::EarlyStop);
    (cfg.grad_clip, cfg.mean_in_env_units) = (GradClip::Joint, true);
    cfg.action_box = Some(swarmrl::env::BoxSpace::uniform(1, -2.0, 2.0));
    let (envs, iters) = (64usize, 3u64);
    let mut runs = Vec::new();
    for gpu in [false, true] {
        let mut host = env::make("pendulum", envs, 4, &Randomization::none()).unwrap();
        let steps = iters * envs as u64 * 16;
        runs.push(if gpu {
            let be = common::gpu();
            let mut dev = swarmrl::env::HostEnv::new(be, host.as_mut()).unwrap();
            train_on(be, cfg.clone(), &mut dev, steps)
        } else {
            let be = common::cpu();
            let mut dev = swarmrl::env::HostEnv::new(&be, host.as_mut()).unwrap();
            train_on(&be, cfg.clone(), &mut dev, steps)
        });
    }
    let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1).unwrap();
    for (i, (c, g)) in runs[0].0.iter().zip(&runs[1].0).enumerate() {
        assert_eq!((get(c, "updates"), get(g, "updates")), (2.0, 2.0), "iteration {i}");
        for k in ["policy_loss", "value_loss", "approx_kl", "action_std"] {
            let (cv, gv) = (get(c, k), get(g, k));
            assert!(
                (gv - cv).abs() <= 2e-3 * cv.abs().max(1e-3),
                "iteration {i}: {k} cpu {cv} gpu {gv}"
            );
        }
    }
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn ppo_with_sde_agrees_on_gpu_and_cpu() {
    let mut cfg = config(vec![16, 16], 4);
    (cfg.sde_sample_freq, cfg.target_kl) = (Some(4), Some(0.01));
    let (envs, iters) = (64usize, 4u64);
    let mut lines = Vec::new();
    for gpu in [false, true] {
        let mut host = env::make("pendulum", envs, 4, &Randomization::none()).unwrap();
        let steps = iters * envs as u64 * 16;
        let l = if gpu {
            let be = common::gpu();
            let mut dev = swarmrl::env::HostEnv::new(be, host.as_mut()).unwrap();
            train_on(be, cfg.clone(), &mut dev, steps).0
        } else {
            let be = common::cpu();
            let mut dev = swarmrl::env::HostEnv::new(&be, host.as_mut()).unwrap();
            train_on(&be, cfg.clone(), &mut dev, steps).0
        };
        lines.push(l);
    }
    let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1).unwrap();
    for (i, (c, g)) in lines[0].iter().zip(&lines[1]).enumerate() {
        for k in ["policy_loss", "value_loss", "approx_kl", "lr", "action_std"] {
            let (cv, gv) = (get(c, k), get(g, k));
            eprintln!("iteration {i}: {k} cpu {cv} gpu {gv}");
            assert!(
                (gv - cv).abs() <= 2e-3 * cv.abs().max(1e-3),
                "iteration {i}: {k} cpu {cv} gpu {gv}"
            );
        }
    }
    // gSDE's σ(s) starts from f(s)·e^0: far from the independent Gaussian's σ = 1.
    assert!((get(&lines[0][0], "action_std") - 1.0).abs() > 0.05, "gSDE's σ(s) is in the log");
}

/// Every recipe in configs/ parses (an unknown key or a wrong kind is an error), and each PPO
/// recipe makes a valid PPO configuration, so a recipe cannot ship with a setting PPO refuses.
#[test]
fn every_shipped_config_loads() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut ppo = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let mut cfg = swarmrl::config::Config::default();
        cfg.merge_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if path.file_name().unwrap().to_string_lossy().contains("_ppo") {
            PpoConfig::from_config(&cfg).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            ppo += 1;
        }
    }
    assert!(ppo >= 4, "{ppo} PPO recipes in {}", dir.display());
}
