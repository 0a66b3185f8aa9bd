//! The off-policy loop on envs resident on the device (`algo::resident`): on the CPU, through
//! `HostEnv`, it trains bit for bit what the host loop trains, and each loop resumes the other's
//! checkpoint; on the GPU, with the pendulum and the cheetah resident, it reads back only at its
//! log lines and tracks the CPU run metric by metric.

mod common;

use swarmrl::algo::offpolicy::{LoopConfig, OffPolicyLearner};
use swarmrl::algo::resident::ResidentLearner;
use swarmrl::algo::sac::{Sac, SacConfig};
use swarmrl::algo::td3::{Td3, Td3Config};
use swarmrl::algo::{Agent, Learner};
use swarmrl::backend::Backend;
use swarmrl::checkpoint::Snapshot;
use swarmrl::config::Config;
use swarmrl::env::{self, HostEnv, Randomization, Resident};
use swarmrl::train::session::{self, LogLine, Session};

type Lines = Vec<Vec<(&'static str, f64)>>;

fn loop_config(steps: u64, log_interval: u64) -> LoopConfig {
    LoopConfig {
        steps,
        learning_starts: 90,
        // Small enough that the ring wraps within the run.
        buffer_size: 500,
        batch_size: 37,
        utd: 0.5,
        train_every: 2,
        log_interval,
        seed: 11,
        warmup_with_policy: false,
        obs_norm: None,
        prior_fraction: 0.0,
        action_noise: 0.0,
        returns_gamma: None,
        eval: None,
    }
}

fn agent<B: Backend + 'static>(
    be: &B,
    algo: &str,
    od: usize,
    ad: usize,
    rows: usize,
) -> Box<dyn Agent<B>> {
    let mut c = Config::default();
    c.apply_sets(&["sac.hidden=[24, 16]", "td3.hidden=[24, 16]", "sac.lr=1e-3"]).unwrap();
    if algo == "sac_sde" {
        // gSDE on a schedule of steps, which the resident loop can follow.
        c.apply_sets(&["sac.use_sde=true", "sac.sde_sample_freq=4"]).unwrap();
    }
    match algo {
        "sac" | "sac_sde" => {
            Box::new(Sac::new(be, SacConfig::from_config(&c).unwrap(), od, ad, rows, 11).unwrap())
        }
        _ => Box::new(
            Td3::new(be, Td3Config::from_config(&c, "td3").unwrap(), od, ad, rows, 11).unwrap(),
        ),
    }
}

fn train<B: Backend>(be: &B, learner: &mut dyn Learner<B>, steps: u64) -> Lines {
    let mut lines = Vec::new();
    let on_log = &mut |line: &LogLine| {
        lines.push(line.metrics.clone());
        Ok(())
    };
    session::train(be, learner, Session::new(steps, on_log)).unwrap();
    lines
}

/// The metrics a run decides, without its timings, and with the episode returns apart: the
/// resident loop sums them in f32 on the device, the host loop in f64.
fn decided(lines: &Lines) -> (Lines, Vec<f64>) {
    let keep = |m: &&(&str, f64)| !m.0.ends_with("_per_s") && m.0 != "episode_return";
    let rest = lines.iter().map(|l| l.iter().filter(keep).cloned().collect()).collect();
    let returns = lines.iter().flatten().filter(|m| m.0 == "episode_return").map(|m| m.1);
    (rest, returns.collect())
}

/// SAC, SAC with gSDE and TD3 on 3 pendulums (an odd count), with the ring wrapping: the
/// resident loop over `HostEnv` logs the same lines and ends with the same weights as the host
/// loop.
#[test]
fn the_resident_loop_trains_what_the_host_loop_trains() {
    let cpu = common::cpu();
    let none = Randomization::none();
    let (n, steps) = (3usize, 900u64);
    for algo in ["sac", "sac_sde", "td3"] {
        let lc = loop_config(steps, 150);
        let mut a = agent(&cpu, algo, 3, 1, n);
        let mut host = env::make("pendulum", n, 11, &none).unwrap();
        let mut learner = OffPolicyLearner::new(&cpu, a.as_mut(), host.as_mut(), &lc).unwrap();
        let host_lines = train(&cpu, &mut learner, steps);
        drop(learner);
        let host_params = a.export(&cpu).unwrap();

        let mut b = agent(&cpu, algo, 3, 1, n);
        let mut inner = env::make("pendulum", n, 11, &none).unwrap();
        let mut dev = HostEnv::new(&cpu, inner.as_mut()).unwrap();
        let mut learner = ResidentLearner::new(&cpu, b.as_mut(), &mut dev, &lc).unwrap();
        let resident_lines = train(&cpu, &mut learner, steps);
        drop(learner);
        let ((host_rest, host_returns), (rest, returns)) =
            (decided(&host_lines), decided(&resident_lines));
        assert_eq!(host_rest, rest, "{algo}: the log lines");
        assert_eq!(host_returns.len(), returns.len(), "{algo}: episode lines");
        assert!(!returns.is_empty(), "{algo}: no episode ended");
        for (h, r) in host_returns.iter().zip(&returns) {
            assert!((h - r).abs() <= 1e-6 * h.abs(), "{algo}: episode return {h} against {r}");
        }
        assert_eq!(host_params, b.export(&cpu).unwrap(), "{algo}: the trained actor");
    }
}

/// A checkpoint the resident loop writes half-way resumes in the host loop, and one the host
/// loop writes resumes in the resident loop: both finish as the uninterrupted run does.
#[test]
fn each_loop_resumes_the_others_checkpoint() {
    let cpu = common::cpu();
    let none = Randomization::none();
    let (n, steps, half) = (3usize, 600u64, 300u64);
    let lc = loop_config(steps, 150);
    // Uninterrupted, on the host loop.
    let mut a = agent(&cpu, "sac", 3, 1, n);
    let mut host = env::make("pendulum", n, 11, &none).unwrap();
    let mut learner = OffPolicyLearner::new(&cpu, a.as_mut(), host.as_mut(), &lc).unwrap();
    train(&cpu, &mut learner, steps);
    drop(learner);
    let want = a.export(&cpu).unwrap();

    for resident_first in [true, false] {
        let mut snap = Snapshot::new();
        let mut first = agent(&cpu, "sac", 3, 1, n);
        let mut second = agent(&cpu, "sac", 3, 1, n);
        let mut e1 = env::make("pendulum", n, 11, &none).unwrap();
        let mut e2 = env::make("pendulum", n, 11, &none).unwrap();
        if resident_first {
            let mut dev = HostEnv::new(&cpu, e1.as_mut()).unwrap();
            let mut l = ResidentLearner::new(&cpu, first.as_mut(), &mut dev, &lc).unwrap();
            train(&cpu, &mut l, half);
            l.save(&cpu, &mut snap, true).unwrap();
            let mut l = OffPolicyLearner::new(&cpu, second.as_mut(), e2.as_mut(), &lc).unwrap();
            l.load(&cpu, &snap).unwrap();
            train(&cpu, &mut l, steps);
        } else {
            let mut l = OffPolicyLearner::new(&cpu, first.as_mut(), e1.as_mut(), &lc).unwrap();
            train(&cpu, &mut l, half);
            l.save(&cpu, &mut snap, true).unwrap();
            let mut dev = HostEnv::new(&cpu, e2.as_mut()).unwrap();
            let mut l = ResidentLearner::new(&cpu, second.as_mut(), &mut dev, &lc).unwrap();
            l.load(&cpu, &snap).unwrap();
            train(&cpu, &mut l, steps);
        }
        let which = if resident_first { "resident, then host" } else { "host, then resident" };
        assert_eq!(second.export(&cpu).unwrap(), want, "{which}");
    }
}

/// SAC with `n` worlds of `name` resident on a GPU of its own: the reads between two log
/// lines are the line's own (diagnostics and the episode report), however many vector steps
/// it spans; and the run tracks SAC on the CPU with the host env, metric by metric. Every line
/// must come after the warm-up's 90 steps, so that each reads the diagnostics.
fn resident_sac_tracks_the_cpu(name: &str, n: usize, steps: u64, log: u64, tol: [f64; 2]) {
    common::gpu();
    let own = swarmrl::backend::device::open_gpu().unwrap().expect("a GPU adapter");
    let gpu = &own;
    let none = Randomization::none();
    let mut lc = loop_config(steps, log);
    lc.buffer_size = 4096;
    let probe = env::make(name, 1, 11, &none).unwrap();
    let (od, ad) = (probe.observation_space().dim(), probe.action_space().dim());
    let run = |steps: u64, log: u64| -> (Lines, u64) {
        let lc = LoopConfig { steps, log_interval: log, ..lc.clone() };
        let mut a = agent(gpu, "sac", od, ad, n);
        let mut dev = gpu.resident_env(name, n, 11, &none).unwrap().expect("resident");
        let mut learner = ResidentLearner::new(gpu, a.as_mut(), dev.as_mut(), &lc).unwrap();
        let before = gpu.read_backs();
        let lines = train(gpu, &mut learner, steps);
        (lines, gpu.read_backs() - before)
    };
    let (gpu_lines, reads) = run(steps, log);
    // Twice the vector steps per line, the same number of lines: the same reads.
    let (_, reads_longer) = run(2 * steps, 2 * log);
    assert_eq!(reads, reads_longer, "reads grow with the vector steps between log lines");
    assert!(reads <= 8 * gpu_lines.len() as u64, "{reads} reads for {} lines", gpu_lines.len());

    let cpu = common::cpu();
    let mut a = agent(&cpu, "sac", od, ad, n);
    let mut host = env::make(name, n, 11, &none).unwrap();
    let mut learner = OffPolicyLearner::new(&cpu, a.as_mut(), host.as_mut(), &lc).unwrap();
    let cpu_lines = train(&cpu, &mut learner, steps);
    assert_eq!(gpu_lines.len(), cpu_lines.len());
    let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1);
    let mut compared = 0;
    for (i, (g, c)) in gpu_lines.iter().zip(&cpu_lines).enumerate() {
        for k in ["critic_loss", "actor_loss", "mean_q", "alpha", "episode_return"] {
            let (gv, cv) = (get(g, k), get(c, k));
            assert_eq!(gv.is_some(), cv.is_some(), "line {i}: {k} on one side only");
            if let (Some(gv), Some(cv)) = (gv, cv) {
                eprintln!("line {i}: {k} gpu {gv} cpu {cv}");
                let tol = tol[(i > 0) as usize];
                assert!(
                    (gv - cv).abs() <= tol * cv.abs().max(1e-2),
                    "line {i}: {k} gpu {gv} cpu {cv}"
                );
                compared += 1;
            }
        }
    }
    assert!(compared >= 4, "only {compared} metrics compared");
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn sac_on_the_resident_pendulum_reads_back_only_at_log_lines_and_tracks_the_cpu() {
    // 16 worlds, 5 lines; float rounding differs between the backends, and the pendulum is
    // smooth enough for the first thousand steps to agree to 1e-3.
    resident_sac_tracks_the_cpu("pendulum", 16, 640, 128, [1e-3, 1e-3]);
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn sac_on_the_resident_cheetah_reads_back_only_at_log_lines_and_tracks_the_cpu() {
    // 5 worlds (an odd count), 2 lines, both after the warm-up. The GPU physics matches the
    // CPU step to 1e-3 (tests/sim_gpu.rs), so the first line agrees to 1e-5 or so (checked to
    // 1e-3); once the policy acts, the robot's contacts amplify that into batches that differ,
    // and the second line's critic loss is 3% apart (checked to 10%).
    resident_sac_tracks_the_cpu("cheetah", 5, 200, 100, [1e-3, 1e-1]);
}
