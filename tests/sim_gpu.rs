//! The physics' WGSL twin (`shaders/sim_*.wgsl`, `sim::gpu`) and the resident robots
//! (`shaders/robot.wgsl`, `env::robot_gpu`) against the CPU step in `src/sim/`, which
//! `tests/sim_mujoco.rs` holds against MuJoCo itself.
//!
//! The GPU computes in f32 and the CPU in f64, and contact dynamics are chaotic: two runs a
//! rounding apart separate within a few hundred steps (the CPU and MuJoCo do too, see
//! `tests/sim_mujoco.rs`). So long runs are compared step by step from the GPU's own state
//! (the CPU takes each GPU state, steps it, and the two results must agree to f32's accuracy),
//! and free-running trajectories only over their first steps.

mod common;

use swarmrl::backend::{Backend, View};
use swarmrl::env::locomotion::{self, Robot, Task};
use swarmrl::env::randomize::{Range, Sample};
use swarmrl::env::robot_gpu::RobotGpu;
use swarmrl::env::{DeviceEnv, Env, Randomization};
use swarmrl::rng::{stream, Stream};
use swarmrl::sim::gpu::GpuBatch;
use swarmrl::sim::{self, Batch, Data, Model, Params, Stepper};

/// States a robot visits under random actions (many with contacts and limits active), from
/// `worlds` resets of the CPU env, each run a different number of steps.
fn visited_states(task: Task, worlds: usize, seed: u64) -> Batch {
    let m = locomotion::model(task);
    let mut batch = Batch::new(&m, worlds);
    let mut d = Data::new(&m);
    let mut rng = Stream::new(seed, stream::TEST);
    for w in 0..worlds {
        let qp = &mut batch.qpos[w * m.nq..(w + 1) * m.nq];
        let qv = &mut batch.qvel[w * m.nv..(w + 1) * m.nv];
        for (q, q0) in qp.iter_mut().zip(&m.qpos0) {
            *q = q0 + rng.uniform(-0.1, 0.1) as f64;
        }
        for v in qv.iter_mut() {
            *v = 0.5 * rng.normal() as f64;
        }
        let steps = 10 + rng.below(150) as usize;
        let mut ctrl = vec![0.0; m.nu];
        for _ in 0..steps {
            for c in ctrl.iter_mut() {
                *c = rng.uniform(-1.0, 1.0) as f64;
            }
            if sim::step(&m, &mut d, qp, qv, &ctrl, &Params::default()).is_err() {
                break;
            }
        }
        for c in batch.ctrl[w * m.nu..(w + 1) * m.nu].iter_mut() {
            *c = rng.uniform(-1.0, 1.0) as f64;
        }
        batch.params[w] = Params {
            mass_scale: rng.uniform(0.8, 1.2) as f64,
            friction_scale: rng.uniform(0.7, 1.3) as f64,
            extra_damping: rng.uniform(0.0, 0.3) as f64,
            gain_scale: rng.uniform(0.8, 1.2) as f64,
        };
    }
    // What the GPU holds: every input rounded to f32, so both sides start from the same values.
    let round = |v: &mut Vec<f64>| v.iter_mut().for_each(|x| *x = *x as f32 as f64);
    round(&mut batch.qpos);
    round(&mut batch.qvel);
    round(&mut batch.ctrl);
    for p in &mut batch.params {
        *p = Params {
            mass_scale: p.mass_scale as f32 as f64,
            friction_scale: p.friction_scale as f32 as f64,
            extra_damping: p.extra_damping as f32 as f64,
            gain_scale: p.gain_scale as f32 as f64,
        };
    }
    batch
}

/// The largest `|gpu − cpu| / (1 + |cpu|)` over `got` and `want`.
fn max_rel(got: &[f32], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).map(|(&g, &w)| (g as f64 - w).abs() / (1.0 + w.abs())).fold(0.0, f64::max)
}

fn one_env_step_from_visited_states(task: Task, worlds: usize, tol_qpos: f64, tol_qvel: f64) {
    let gpu = common::gpu();
    let m: std::sync::Arc<Model> = locomotion::model(task);
    let batch = visited_states(task, worlds, 7 + task as u64);
    let on_gpu = GpuBatch::new(gpu, &m, &batch).unwrap();
    on_gpu.step(m.opt.frame_skip).unwrap();
    let (qpos, qvel, fault) = on_gpu.read().unwrap();
    let mut cpu = batch.clone();
    Stepper::new(&m, 1).step(&m, &mut cpu, m.opt.frame_skip);
    assert_eq!(fault, cpu.fault, "{}: faults differ", task.name());
    let (eq, ev) = (max_rel(&qpos, &cpu.qpos), max_rel(&qvel, &cpu.qvel));
    eprintln!("{}: {worlds} worlds, one env step: qpos {eq:.2e}, qvel {ev:.2e}", task.name());
    assert!(eq < tol_qpos && ev < tol_qvel, "{}: qpos {eq:.2e}, qvel {ev:.2e}", task.name());
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_physics_matches_the_cpu_step_for_the_cheetah() {
    one_env_step_from_visited_states(Task::Cheetah, 37, 1e-4, 1e-3);
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_physics_matches_the_cpu_step_for_the_hopper() {
    one_env_step_from_visited_states(Task::Hopper, 37, 1e-4, 1e-3);
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn gpu_physics_matches_the_cpu_step_for_the_ant() {
    one_env_step_from_visited_states(Task::Ant, 37, 1e-4, 1e-3);
}

/// Every parameter drawn per episode: mass, friction, damping, gain, observation noise, and a
/// latency of 0 to 2 steps (so worlds run without a delay line, with one, and with two slots).
fn randomization() -> Randomization {
    Randomization {
        mass_scale: Range { min: 0.8, max: 1.2 },
        friction: Range { min: 0.7, max: 1.3 },
        joint_damping: Range { min: 0.0, max: 0.2 },
        actuator_gain: Range { min: 0.9, max: 1.1 },
        obs_noise_std: Range { min: 0.0, max: 0.02 },
        latency_min: 0,
        latency_max: 2,
        obs_last_actions: 0,
    }
}

/// `obs` plus `std`·N(0, 1) per component from `noise`, as `Vectorized` adds it.
fn with_noise(obs: &[f32], std: f32, noise: &mut Stream) -> Vec<f32> {
    obs.iter().map(|&x| if std > 0.0 { x + std * noise.normal() } else { x }).collect()
}

/// How far the CPU env's step moves (largest relative change of observation or reward) when
/// its state moves by f32's error: three random perturbations of 2⁻²³ relative (the rounding
/// of the state) and three of 10⁻⁶ (the error f32 accumulates over the physics steps and RK
/// stages of one env step, which decides a contact or limit at its threshold in a later stage).
fn cpu_sensitivity(task: Task, state: &[f64], p: &Sample, action: &[f32], obs: &[f32]) -> f64 {
    let mut robot = Robot::new(task);
    let mut rng = Stream::new(state.len() as u64, stream::TEST);
    let mut jump = 0.0f64;
    for scale in [1.2e-7, 1.2e-7, 1.2e-7, 1e-6, 1e-6, 1e-6] {
        let moved: Vec<f64> =
            state.iter().map(|&x| x * (1.0 + rng.uniform(-1.0, 1.0) as f64 * scale)).collect();
        assert!(robot.set_physics_state(&moved));
        robot.set_params(p);
        let mut o = vec![0.0f32; obs.len()];
        robot.step(action, &mut o);
        let d = o
            .iter()
            .zip(obs)
            .map(|(&a, &b)| (a as f64 - b as f64).abs() / (1.0 + (b as f64).abs()))
            .fold(0.0, f64::max);
        jump = jump.max(d);
    }
    jump
}

/// Runs `steps` env steps of `worlds` resident worlds under random actions, a time limit of
/// `limit` steps, and every parameter randomised. Before each step the CPU env takes every
/// world's GPU state and steps it with the action its delay line applies; observation (with the
/// noise drawn from the world's noise stream), reward and termination must agree to `tol`
/// (relative to 1 + |value|), and the delay line must hold the new action. Each episode that
/// ends must report the return the test summed, and its reset must be the CPU env's reset from
/// the same streams and counters: parameters, state, first observation and an empty line.
fn resident_robot_matches_the_cpu_env(
    task: Task,
    worlds: usize,
    steps: usize,
    limit: u32,
    tol: f64,
    unexplained_allowed: usize,
) {
    let gpu = common::gpu();
    let r = randomization();
    let seed = 21 + task as u64;
    let mut env = RobotGpu::new(gpu, task, worlds, seed, &r).unwrap();
    env.set_time_limit(limit);
    let (od, nu) = (env.observation_space().dim(), env.action_space().dim());
    let mut robot = Robot::new(task);
    let mut rng = Stream::new(seed, stream::TEST);
    let mut sums = vec![0.0f64; worlds];
    let (mut worst_obs, mut worst_reward, mut ends, mut resets) = (0.0f64, 0.0f64, 0, 0);
    let (mut sensitive, mut unexplained) = (0usize, 0usize);
    let (mut delayed, mut noisy) = (0usize, 0usize);
    for t in 0..steps {
        let before = env.read_worlds().unwrap();
        let actions: Vec<f32> = (0..worlds * nu).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let abuf = gpu.upload(&actions).unwrap();
        env.step(gpu, View::new(&abuf, 0, actions.len())).unwrap();
        let read = |v: View<_>| gpu.read(v).unwrap();
        let (final_obs, reward) = (read(env.final_obs()), read(env.reward()));
        let (terminated, truncated) = (read(env.terminated()), read(env.truncated()));
        let ends_now = read(env.episode_end());
        let obs_now = read(env.obs());
        let after = env.read_worlds().unwrap();
        for w in 0..worlds {
            let b = &before[w];
            let qp: Vec<f64> = b.qpos.iter().map(|&x| x as f64).collect();
            let qv: Vec<f64> = b.qvel.iter().map(|&x| x as f64).collect();
            let mut state = qp.clone();
            state.extend(&qv);
            state.push(b.torso_x as f64);
            assert!(robot.set_physics_state(&state));
            let [mass_scale, friction, joint_damping, actuator_gain] = b.params;
            let p =
                Sample { mass_scale, friction, joint_damping, actuator_gain, ..Sample::NOMINAL };
            robot.set_params(&p);
            let sent = &actions[w * nu..(w + 1) * nu];
            let lat = b.latency as usize;
            let applied = if lat > 0 {
                delayed += 1;
                &b.delay[b.head as usize * nu..(b.head as usize + 1) * nu]
            } else {
                sent
            };
            let mut obs = vec![0.0f32; od];
            let (cpu_reward, cpu_term) = robot.step(applied, &mut obs);
            let mut noise =
                Stream { seed, stream: stream::ENV_NOISE + w as u32, counter: b.noise_counter };
            let noisy_obs = with_noise(&obs, b.noise_std, &mut noise);
            noisy += (b.noise_std > 0.0) as usize;
            let what = format!("{} step {t} world {w}", task.name());
            // Health thresholds are sharp: a state within f32's error of one may fall either
            // way, so termination is compared only away from them.
            let z = robot.qpos()[if task == Task::Hopper { 1 } else { 2 }];
            let near = |x: f64, edge: f64| (x - edge).abs() < 1e-4;
            let borderline = match task {
                Task::Cheetah => false,
                Task::Hopper => near(z, 0.7) || near(robot.qpos()[2].abs(), 0.2),
                Task::Ant => near(z, 0.2) || near(z, 1.0),
            };
            let gpu_term = terminated[w] != 0.0;
            if !borderline {
                assert_eq!(gpu_term, cpu_term, "{what}: termination");
            }
            let rel = |g: f32, c: f64| (g as f64 - c).abs() / (1.0 + c.abs());
            let err = final_obs[w * od..(w + 1) * od]
                .iter()
                .zip(&noisy_obs)
                .map(|(&g, &c)| rel(g, c as f64))
                .fold(rel(reward[w], cpu_reward as f64), f64::max);
            if err >= tol {
                // A step can sit on a discontinuity (a contact or solver constraint switching
                // within f32's error of its threshold), where the CPU itself jumps as far when
                // its state moves by f32's rounding. Such a step is counted, not failed; at any
                // other state the GPU must agree.
                let jump = cpu_sensitivity(task, &state, &p, applied, &obs);
                if jump > 0.1 * err {
                    sensitive += 1;
                } else {
                    eprintln!(
                        "{what}: GPU and CPU differ by {err:.2e} where a rounding of the state \
                         moves the CPU by {jump:.2e}"
                    );
                    unexplained += 1;
                }
            } else {
                worst_obs = worst_obs.max(err);
                worst_reward = worst_reward.max(rel(reward[w], cpu_reward as f64));
            }
            sums[w] += reward[w] as f64;
            let ended = gpu_term || truncated[w] != 0.0;
            assert_eq!(
                truncated[w] != 0.0,
                !gpu_term && b.steps + 1 >= limit,
                "{what}: truncation"
            );
            if ended {
                ends += 1;
                let (ret, len) = (ends_now[2 * w] as f64, ends_now[2 * w + 1] as u32);
                assert_eq!(len, b.steps + 1, "{what}: episode length");
                assert!(
                    (ret - sums[w]).abs() < 1e-3 * (1.0 + sums[w].abs()),
                    "{what}: return {ret} vs {}",
                    sums[w]
                );
                sums[w] = 0.0;
                // The reset: the CPU env's, from the counter the new episode began at.
                let a = &after[w];
                let mut stream = Stream {
                    seed,
                    stream: stream::ENV_RESET + w as u32,
                    counter: a.episode_counter,
                };
                assert_eq!(
                    a.episode_counter, b.counter,
                    "{what}: the new episode starts at the old counter"
                );
                let p = r.sample(&mut stream);
                robot.set_params(&p);
                let mut obs = vec![0.0f32; od];
                robot.reset(&mut stream, &mut obs);
                assert_eq!(stream.counter, a.counter, "{what}: reset draws");
                assert_eq!(a.params, [p.mass_scale, p.friction, p.joint_damping, p.actuator_gain]);
                assert_eq!((a.noise_std, a.latency, a.head), (p.obs_noise_std, p.latency, 0));
                assert!(a.delay.iter().all(|&x| x == 0.0), "{what}: a new episode's delay line");
                for (&g, &c) in
                    a.qpos.iter().zip(robot.qpos()).chain(a.qvel.iter().zip(robot.qvel()))
                {
                    assert!((g as f64 - c).abs() < 1e-6, "{what}: reset state gpu {g} cpu {c}");
                }
                let first = with_noise(&obs, p.obs_noise_std, &mut noise);
                for (&g, &c) in obs_now[w * od..(w + 1) * od].iter().zip(&first) {
                    assert!((g - c).abs() < 1e-5, "{what}: first observation gpu {g} cpu {c}");
                }
                assert_eq!(a.noise_counter, noise.counter, "{what}: noise draws");
                assert_eq!((a.steps, a.ret), (0, 0.0));
                resets += 1;
            } else {
                assert_eq!(
                    (ends_now[2 * w], ends_now[2 * w + 1]),
                    (0.0, 0.0),
                    "{what}: no episode end"
                );
                let a = &after[w];
                assert_eq!(a.noise_counter, noise.counter, "{what}: noise draws");
                assert_eq!(a.latency, b.latency, "{what}: latency within an episode");
                if lat > 0 {
                    let h = b.head as usize;
                    assert_eq!(a.head as usize, (h + 1) % lat, "{what}: delay head");
                    assert_eq!(&a.delay[h * nu..(h + 1) * nu], sent, "{what}: the line keeps a");
                }
            }
        }
    }
    eprintln!(
        "{}: {worlds} worlds × {steps} steps, {ends} episodes ended, {resets} resets; worst \
         obs {worst_obs:.2e}, reward {worst_reward:.2e}; {sensitive} steps on a discontinuity, \
         {unexplained} unexplained; {delayed} delayed and {noisy} noisy world-steps",
        task.name()
    );
    assert!(resets > 0, "the run must reach resets");
    assert!(
        delayed * 4 > worlds * steps && noisy * 2 > worlds * steps && delayed < worlds * steps,
        "the run must mix delayed, undelayed and noisy steps ({delayed}, {noisy})"
    );
    assert!(
        sensitive * 100 <= worlds * steps,
        "{sensitive} of {} steps on a discontinuity",
        worlds * steps
    );
    assert!(
        unexplained <= unexplained_allowed,
        "{unexplained} of {} steps differ from the CPU's without a discontinuity to explain it",
        worlds * steps
    );
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn resident_cheetah_matches_the_cpu_env_through_resets() {
    resident_robot_matches_the_cpu_env(Task::Cheetah, 7, 300, 120, 1e-3, 0);
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn resident_hopper_matches_the_cpu_env_through_resets() {
    resident_robot_matches_the_cpu_env(Task::Hopper, 7, 300, 120, 1e-3, 0);
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn resident_ant_matches_the_cpu_env_through_resets() {
    // The ant's RK4 step with contacts and limits active is the heaviest the GPU runs (each RK
    // stage a dispatch of its own, see `sim::gpu::stages`): every step agrees with the CPU's,
    // or sits on a discontinuity the CPU shows too.
    resident_robot_matches_the_cpu_env(Task::Ant, 7, 300, 120, 1e-3, 0);
}

/// A checkpoint of the resident hopper, its delay lines and noise streams included, loads into
/// the CPU env, which then continues the same episodes: its observations track the GPU's step
/// for step, episodes end on the same steps with the same lengths, and a checkpoint of the CPU
/// env loads back into a GPU env as the same worlds.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn a_gpu_checkpoint_resumes_on_the_cpu_and_continues_the_same_episodes() {
    use swarmrl::checkpoint::Snapshot;
    let gpu = common::gpu();
    let (task, n, seed) = (Task::Hopper, 5, 31);
    let r = randomization();
    let mut on_gpu = RobotGpu::new(gpu, task, n, seed, &r).unwrap();
    let nu = on_gpu.action_space().dim();
    let od = on_gpu.observation_space().dim();
    let mut rng = Stream::new(seed, stream::TEST);
    let act =
        |rng: &mut Stream| -> Vec<f32> { (0..n * nu).map(|_| rng.uniform(-1.0, 1.0)).collect() };
    for _ in 0..40 {
        let a = gpu.upload(&act(&mut rng)).unwrap();
        on_gpu.step(gpu, View::new(&a, 0, n * nu)).unwrap();
    }
    let mut snap = Snapshot::new();
    on_gpu.save_state(gpu, &mut snap, "env").unwrap();
    let mut on_cpu = swarmrl::env::make("hopper", n, seed, &r).unwrap();
    let obs = on_cpu.load_state(&snap, "env").unwrap();
    let gpu_obs = gpu.read(on_gpu.obs()).unwrap();
    assert_eq!(obs, gpu_obs, "the checkpoint's observations");

    let mut ended = 0;
    for t in 0..30 {
        let a = act(&mut rng);
        let buf = gpu.upload(&a).unwrap();
        on_gpu.step(gpu, View::new(&buf, 0, n * nu)).unwrap();
        let g_obs = gpu.read(on_gpu.obs()).unwrap();
        let g_term = gpu.read(on_gpu.terminated()).unwrap();
        let g_ends = on_gpu.finished().unwrap();
        let st = on_cpu.step(&a).unwrap();
        for w in 0..n {
            assert_eq!(st.terminated[w], g_term[w] != 0.0, "step {t} world {w}: termination");
            let ended_now = st.terminated[w] || st.truncated[w];
            for k in 0..od {
                let (g, c) = (g_obs[w * od + k] as f64, st.obs[w * od + k] as f64);
                // A world that just reset compares its new episode's first state, drawn on the
                // device with f32 Box–Muller; otherwise one step of physics apart.
                assert!(
                    (g - c).abs() < 1e-3 * (1.0 + c.abs()),
                    "step {t} world {w} obs[{k}]: gpu {g} cpu {c} (reset {ended_now})"
                );
            }
        }
        let c_ends: Vec<(usize, u32)> =
            on_cpu.finished_episodes().iter().map(|e| (e.env, e.len)).collect();
        let g_ends: Vec<(usize, u32)> = g_ends.iter().map(|e| (e.env, e.len)).collect();
        assert_eq!(c_ends, g_ends, "step {t}: the episodes that end and their lengths");
        ended += c_ends.len();
    }
    assert!(ended > 0, "the continuation must end an episode that began before the checkpoint");

    let mut back = Snapshot::new();
    on_cpu.save_state(&mut back, "env").unwrap();
    let mut again = RobotGpu::new(gpu, task, n, seed, &r).unwrap();
    again.load_state(gpu, &back, "env").unwrap();
    let (a, b) = (again.read_worlds().unwrap(), on_gpu.read_worlds().unwrap());
    for (w, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(
            (x.steps, x.counter, x.episode_counter, x.params, x.noise_counter, x.noise_std),
            (y.steps, y.counter, y.episode_counter, y.params, y.noise_counter, y.noise_std),
            "world {w}"
        );
        assert_eq!((x.latency, x.head, &x.delay), (y.latency, y.head, &y.delay), "world {w}");
        for (p, q) in x.qpos.iter().zip(&y.qpos).chain(x.qvel.iter().zip(&y.qvel)) {
            assert!((p - q).abs() < 1e-3 * (1.0 + q.abs()), "world {w}: {p} vs {q}");
        }
    }
}

/// One world, and more worlds than one dispatch row of 65535 workgroups holds: the grid spills
/// into y and every world still steps as the CPU steps it. Most worlds start faulted (skipped),
/// so the run stays small; the live ones sit at both ends and across the row boundary.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn one_world_and_a_grid_past_65535_workgroups_step_as_on_the_cpu() {
    let gpu = common::gpu();
    let task = Task::Hopper;
    let m = locomotion::model(task);
    let one = visited_states(task, 1, 5);
    let on_gpu = GpuBatch::new(gpu, &m, &one).unwrap();
    on_gpu.step(m.opt.frame_skip).unwrap();
    let (qpos, _, _) = on_gpu.read().unwrap();
    let mut cpu = one.clone();
    Stepper::new(&m, 1).step(&m, &mut cpu, m.opt.frame_skip);
    assert!(max_rel(&qpos, &cpu.qpos) < 1e-5, "one world");

    let wg = swarmrl::sim::gpu::workgroup(gpu) as usize;
    let n = 65535 * wg + 3 * wg + 1;
    let sample = visited_states(task, 8, 6);
    let live = [0, 1, 65535 * wg - 1, 65535 * wg, 65535 * wg + 1, n - 2, n - 1];
    let mut big = Batch::new(&m, n);
    big.fault.iter_mut().for_each(|f| *f = true);
    for (k, &w) in live.iter().enumerate() {
        big.fault[w] = false;
        big.qpos[w * m.nq..(w + 1) * m.nq].copy_from_slice(&sample.qpos[k * m.nq..(k + 1) * m.nq]);
        big.qvel[w * m.nv..(w + 1) * m.nv].copy_from_slice(&sample.qvel[k * m.nv..(k + 1) * m.nv]);
        big.ctrl[w * m.nu..(w + 1) * m.nu].copy_from_slice(&sample.ctrl[k * m.nu..(k + 1) * m.nu]);
        big.params[w] = sample.params[k];
    }
    let on_gpu = GpuBatch::new(gpu, &m, &big).unwrap();
    on_gpu.step(m.opt.frame_skip).unwrap();
    let (qpos, qvel, fault) = on_gpu.read().unwrap();
    let mut cpu = big.clone();
    Stepper::new(&m, 0).step(&m, &mut cpu, m.opt.frame_skip);
    assert_eq!(fault, cpu.fault);
    for &w in &live {
        let g = &qvel[w * m.nv..(w + 1) * m.nv];
        let e = max_rel(g, &cpu.qvel[w * m.nv..(w + 1) * m.nv]);
        assert!(e < 1e-4, "world {w} of {n}: qvel {e:.2e}");
        assert!(
            max_rel(&qpos[w * m.nq..(w + 1) * m.nq], &cpu.qpos[w * m.nq..(w + 1) * m.nq]) < 1e-5
        );
    }
    // A skipped world is left exactly as it was.
    assert_eq!(qpos[2 * m.nq], big.qpos[2 * m.nq] as f32);
}

/// A world count the device cannot hold is refused before anything is allocated, naming the
/// limit and the count.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn a_world_count_past_the_device_is_refused_with_the_limit() {
    let gpu = common::gpu();
    let e = RobotGpu::new(gpu, Task::Ant, 1 << 40, 0, &Randomization::none())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("1099511627776 worlds") && e.contains("at most"), "{e}");
    assert!(!e.contains('\n'), "one line: {e}");
}

/// PPO on the resident cheetah with the `default` randomisation (every parameter, observation
/// noise and latency included) and its last action observed: one read-back per iteration (its
/// report), and the same run as on the CPU backend with the CPU env, metric by metric over the
/// first iterations.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn ppo_on_the_resident_cheetah_reads_back_once_per_iteration_and_tracks_the_cpu() {
    use swarmrl::algo::ppo::{Ppo, PpoConfig, PpoLearner};
    use swarmrl::config::Config;
    use swarmrl::train::session::{self, Session};
    // A backend of its own, so that other tests' reads do not enter the count.
    let own = swarmrl::backend::device::open_gpu().unwrap().expect("a GPU adapter");
    let gpu = &own;
    let mut c = Config::default();
    c.apply_sets(&["ppo.rollout=8", "ppo.epochs=2", "ppo.minibatches=4", "ppo.hidden=[32, 32]"])
        .unwrap();
    let cfg = PpoConfig::from_config(&c).unwrap();
    let (n, iters, seed) = (16usize, 4u64, 3u64);
    let steps = iters * n as u64 * 8;
    type Lines = Vec<Vec<(&'static str, f64)>>;
    fn run<B: swarmrl::env::Resident>(
        be: &B,
        cfg: PpoConfig,
        env: &mut dyn DeviceEnv<B>,
        steps: u64,
        seed: u64,
    ) -> Lines {
        let (od, ad) = (env.observation_space().dim(), env.action_space().dim());
        let mut ppo = Ppo::new(be, cfg, od, ad, env.num_envs(), 1, seed).unwrap();
        let mut lines = Vec::new();
        let mut learner = PpoLearner::new(be, &mut ppo, env, seed, None).unwrap();
        let on_log = &mut |line: &session::LogLine| {
            lines.push(line.metrics.clone());
            Ok(())
        };
        session::train(be, &mut learner, Session::new(steps, on_log)).unwrap();
        lines
    }
    let dr = Randomization { obs_last_actions: 1, ..Randomization::default_ranges() };
    let mut dev = swarmrl::env::Resident::resident_env(gpu, "cheetah", n, seed, &dr)
        .unwrap()
        .expect("cheetah is resident");
    let before = gpu.read_backs();
    let g = run(gpu, cfg.clone(), dev.as_mut(), steps, seed);
    assert_eq!(gpu.read_backs() - before, iters, "one read-back per iteration");
    let cpu = common::cpu();
    let mut host = swarmrl::env::make("cheetah", n, seed, &dr).unwrap();
    let mut host_env = swarmrl::env::HostEnv::new(&cpu, host.as_mut()).unwrap();
    let c = run(&cpu, cfg, &mut host_env, steps, seed);
    assert_eq!(g.len(), c.len());
    let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1);
    // f32 physics against f64, and two backends' rounding: the first iterations agree closely.
    for (i, (gl, cl)) in g.iter().zip(&c).enumerate().take(2) {
        for k in ["policy_loss", "value_loss", "approx_kl", "action_std"] {
            let (Some(gv), Some(cv)) = (get(gl, k), get(cl, k)) else {
                panic!("iteration {i}: {k} missing")
            };
            eprintln!("iteration {i}: {k} gpu {gv} cpu {cv}");
            assert!(
                (gv - cv).abs() <= 2e-2 * cv.abs().max(1e-3),
                "iteration {i}: {k} gpu {gv} cpu {cv}"
            );
        }
    }
}

/// A resident robot that observes its last two actions (latency 0–2, episodes of 20 steps):
/// its observation's physics part is, bit for bit, that of the same worlds without the
/// history, and the rest is the clipped actions sent, newest first, emptied at each reset
/// (`env::LastActions`' rule, written out here). Its checkpoint loads into the host env with
/// the same observations, and the host's loads back into the same world states.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn resident_robots_observe_their_last_actions_as_the_host_env_does() {
    use swarmrl::checkpoint::Snapshot;
    let gpu = common::gpu();
    let (n, seed, k) = (3usize, 17u64, 2usize);
    for task in [Task::Cheetah, Task::Hopper, Task::Ant] {
        let plain = randomization();
        let seen = Randomization { obs_last_actions: k as u32, ..plain.clone() };
        let mut p = RobotGpu::new(gpu, task, n, seed, &plain).unwrap();
        let mut h = RobotGpu::new(gpu, task, n, seed, &seen).unwrap();
        p.set_time_limit(20);
        h.set_time_limit(20);
        let (od, nu) = (p.observation_space().dim(), p.action_space().dim());
        let row = od + k * nu;
        assert_eq!(h.observation_space().dim(), row);
        assert_eq!(&h.observation_space().low[od..od + nu], &p.action_space().low[..]);
        let mut rng = Stream::new(seed, stream::TEST);
        let mut history = vec![0.0f32; n * k * nu];
        let mut resets = 0;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for t in 0..50 {
            let a: Vec<f32> = (0..n * nu).map(|_| rng.uniform(-1.5, 1.5)).collect();
            let buf = gpu.upload(&a).unwrap();
            p.step(gpu, View::new(&buf, 0, n * nu)).unwrap();
            h.step(gpu, View::new(&buf, 0, n * nu)).unwrap();
            let (po, pf) = (gpu.read(p.obs()).unwrap(), gpu.read(p.final_obs()).unwrap());
            let (ho, hf) = (gpu.read(h.obs()).unwrap(), gpu.read(h.final_obs()).unwrap());
            let te = gpu.read(p.terminated()).unwrap();
            let tr = gpu.read(p.truncated()).unwrap();
            for w in 0..n {
                let hist = &mut history[w * k * nu..(w + 1) * k * nu];
                hist.rotate_right(nu);
                for j in 0..nu {
                    hist[j] = a[w * nu + j].clamp(-1.0, 1.0);
                }
                let (orow, frow) = (&ho[w * row..(w + 1) * row], &hf[w * row..(w + 1) * row]);
                let what = format!("{} step {t} world {w}", task.name());
                assert_eq!(bits(&orow[..od]), bits(&po[w * od..(w + 1) * od]), "{what}: obs");
                assert_eq!(bits(&frow[..od]), bits(&pf[w * od..(w + 1) * od]), "{what}: final");
                assert_eq!(&frow[od..], &hist[..], "{what}: final history");
                if te[w] != 0.0 || tr[w] != 0.0 {
                    resets += 1;
                    hist.fill(0.0);
                }
                assert_eq!(&orow[od..], &hist[..], "{what}: history");
            }
        }
        assert!(resets >= 2 * n, "{}: the time limit must reset every world", task.name());

        let mut snap = Snapshot::new();
        h.save_state(gpu, &mut snap, "env").unwrap();
        let mut host = swarmrl::env::make(task.name(), n, seed, &seen).unwrap();
        let obs = host.load_state(&snap, "env").unwrap();
        assert_eq!(obs, gpu.read(h.obs()).unwrap(), "{}: the host env's rows", task.name());
        let mut back = Snapshot::new();
        host.save_state(&mut back, "env").unwrap();
        let mut again = RobotGpu::new(gpu, task, n, seed, &seen).unwrap();
        again.load_state(gpu, &back, "env").unwrap();
        assert_eq!(
            gpu.read(again.obs()).unwrap(),
            obs,
            "{}: rows after the round trip",
            task.name()
        );
        for (x, y) in again.read_worlds().unwrap().iter().zip(&h.read_worlds().unwrap()) {
            assert_eq!((&x.last_actions, &x.delay, x.head), (&y.last_actions, &y.delay, y.head));
        }
    }
}

/// The resident pendulum with its last three torques observed (latency 0–2, episodes of 200
/// steps): the observation's physics part is, bit for bit, that of the same pendulums without
/// the history, the rest is the clipped torques sent, newest first, emptied at each reset, and
/// a checkpoint goes through the host env and back unchanged.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn the_resident_pendulum_observes_its_last_torques_as_the_host_env_does() {
    use swarmrl::checkpoint::Snapshot;
    use swarmrl::env::pendulum_gpu::PendulumGpu;
    let gpu = common::gpu();
    let (n, seed, k) = (6usize, 23u64, 3usize);
    let plain = randomization();
    let seen = Randomization { obs_last_actions: k as u32, ..plain.clone() };
    let mut p = PendulumGpu::randomized(gpu, n, seed, &plain).unwrap();
    let mut h = PendulumGpu::randomized(gpu, n, seed, &seen).unwrap();
    let row = 3 + k;
    assert_eq!(DeviceEnv::observation_space(&h).dim(), row);
    let mut rng = Stream::new(seed, stream::TEST);
    let mut history = vec![0.0f32; n * k];
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut resets = 0;
    for t in 0..230 {
        let a: Vec<f32> = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
        let buf = gpu.upload(&a).unwrap();
        p.step(&buf).unwrap();
        h.step(&buf).unwrap();
        let (ps, hs) = (p.read_step().unwrap(), h.read_step().unwrap());
        for w in 0..n {
            let hist = &mut history[w * k..(w + 1) * k];
            hist.rotate_right(1);
            hist[0] = a[w].clamp(-2.0, 2.0);
            let (orow, frow) =
                (&hs.obs[w * row..(w + 1) * row], &hs.final_obs[w * row..(w + 1) * row]);
            assert_eq!(bits(&orow[..3]), bits(&ps.obs[3 * w..3 * w + 3]), "step {t} env {w}: obs");
            assert_eq!(bits(&frow[..3]), bits(&ps.final_obs[3 * w..3 * w + 3]), "step {t} env {w}");
            assert_eq!(&frow[3..], &hist[..], "step {t} env {w}: final history");
            if ps.truncated[w] {
                resets += 1;
                hist.fill(0.0);
            }
            assert_eq!(&orow[3..], &hist[..], "step {t} env {w}: history");
        }
    }
    assert_eq!(resets, n, "every pendulum truncates once");
    let mut snap = Snapshot::new();
    h.save_state(gpu, &mut snap, "env").unwrap();
    let mut host = swarmrl::env::make("pendulum", n, seed, &seen).unwrap();
    let obs = host.load_state(&snap, "env").unwrap();
    assert_eq!(obs, gpu.read(DeviceEnv::obs(&h)).unwrap(), "the host env's rows");
    let mut back = Snapshot::new();
    host.save_state(&mut back, "env").unwrap();
    let mut again = PendulumGpu::randomized(gpu, n, seed, &seen).unwrap();
    again.load_state(gpu, &back, "env").unwrap();
    assert_eq!(gpu.read(DeviceEnv::obs(&again)).unwrap(), obs, "rows after the round trip");
    let a: Vec<f32> = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
    let buf = gpu.upload(&a).unwrap();
    again.step(&buf).unwrap();
    h.step(&buf).unwrap();
    assert_eq!(again.read_step().unwrap(), h.read_step().unwrap(), "the step after the round trip");
}
