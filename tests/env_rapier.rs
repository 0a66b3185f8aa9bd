//! The Rapier robots: determinism, stability, the documented observation layout, and the
//! `VecEnv` contract. About 70 s on 2 cores, most of it the 10^5 random steps on each robot.

mod env_common;

use swarmrl::env::rapier::ant::{self, Ant, Start};
use swarmrl::env::rapier::cheetah::{self, Cheetah};
use swarmrl::env::rapier::hopper::{self, Hopper};
use swarmrl::env::{make, Randomization, VecEnv, Vectorized};
use swarmrl::rng::{stream, Stream};

#[test]
fn same_seed_same_trajectory() {
    for name in ["cheetah-rapier", "ant-rapier", "hopper-rapier"] {
        let run = |seed| env_common::rollout(name, 3, seed, 60, &Randomization::default_ranges());
        assert_eq!(run(5), run(5), "{name}");
        assert_ne!(run(5), run(6), "{name}");
    }
}

/// Random actions for 10^5 env steps on each robot (100 envs × 1000 steps): nothing becomes
/// NaN or infinite, and velocities stay physical.
fn random_actions_stay_finite_and_bounded(
    name: &str,
    num_envs: usize,
    velocity_range: std::ops::Range<usize>,
) {
    let mut env = make(name, num_envs, 2, &Randomization::default_ranges()).unwrap();
    let d = env.observation_space().dim();
    let space = env.action_space().clone();
    let mut rng = Stream::new(2, stream::TEST);
    let mut fastest = 0.0f32;
    for _ in 0..1000 {
        let a = env_common::random_actions(&mut rng, &space.low, &space.high, num_envs);
        let step = env.step(&a).unwrap();
        assert!(
            step.obs.iter().chain(step.final_obs).chain(step.reward).all(|x| x.is_finite()),
            "{name}"
        );
        for o in step.final_obs.chunks(d) {
            fastest = o[velocity_range.clone()].iter().fold(fastest, |m, v| m.max(v.abs()));
        }
    }
    // Random torques spin a joint at tens of rad/s at most; hundreds would mean the solver blew up.
    assert!(fastest < 100.0, "{name}: a velocity reached {fastest}");
}

#[test]
fn cheetah_random_actions_stay_finite_and_bounded() {
    random_actions_stay_finite_and_bounded("cheetah-rapier", 100, 8..17);
}

#[test]
fn ant_random_actions_stay_finite_and_bounded() {
    random_actions_stay_finite_and_bounded("ant-rapier", 100, 13..27);
}

#[test]
fn cheetah_with_zero_action_stays_in_place() {
    let mut env =
        Vectorized::new("cheetah-rapier", 1, 3, Randomization::none(), |_| Cheetah::new()).unwrap();
    let x0 = env.env(0).torso_x();
    for _ in 0..200 {
        env.step(&[0.0; cheetah::ACT_DIM]).unwrap();
    }
    let x = env.env(0).torso_x();
    assert!((x - x0).abs() < 0.3, "drifted from {x0} to {x}");
}

/// A 3 Hz sine on every joint, the front leg half a cycle behind the back: six cheetahs with
/// different initial noise all bound forward (the gait was picked from a small grid; its
/// worst seed still makes 0.6 m in 10 s).
#[test]
fn cheetah_open_loop_gait_moves_forward() {
    let n = 6;
    // Hand-picked gait phases in radians (rounded on purpose, not π).
    #[allow(clippy::approx_constant)]
    let phase = [0.0, 1.57, 3.14, 3.14, 4.71, 0.0];
    let mut env =
        Vectorized::new("cheetah-rapier", n, 1, Randomization::none(), |_| Cheetah::new()).unwrap();
    let x0: Vec<f32> = (0..n).map(|i| env.env(i).torso_x()).collect();
    for t in 0..200 {
        let time = t as f32 * cheetah::DT;
        let a: Vec<f32> = (0..n)
            .flat_map(|_| phase.iter().map(|p| (std::f32::consts::TAU * 3.0 * time + p).sin()))
            .collect();
        env.step(&a).unwrap();
    }
    let moved: Vec<f32> = (0..n).map(|i| env.env(i).torso_x() - x0[i]).collect();
    let mean = moved.iter().sum::<f32>() / n as f32;
    assert!(mean > 0.8 && moved.iter().all(|&d| d > 0.2), "moved {moved:?}");
}

/// Gymnasium's Ant-v5 health rule: the torso's height must stay in [0.2, 1.0]. An ant dropped
/// from 1.5 m is unhealthy at once (it falls about 1 cm in the first env step); one dropped
/// from 0.95 m is not, and falls back into the healthy range.
#[test]
fn ant_terminates_above_the_healthy_height() {
    let mut env = Vectorized::new("ant-rapier", 2, 4, Randomization::none(), |i| {
        Ant::with_start(Start::RaisedCm(if i == 0 { 150 } else { 95 }))
    })
    .unwrap();
    let d = env.observation_space().dim();
    let step = env.step(&[0.0; 2 * ant::ACT_DIM]).unwrap();
    assert_eq!(step.terminated, [true, false]);
    assert_eq!(step.truncated, [false, false]);
    assert!(step.final_obs[0] > ant::HEALTHY_Y[1], "final height {}", step.final_obs[0]);
    assert!(step.final_obs[d] < ant::HEALTHY_Y[1], "final height {}", step.final_obs[d]);
}

#[test]
fn flipped_ant_terminates() {
    let mut env = Vectorized::new("ant-rapier", 2, 4, Randomization::none(), |i| {
        Ant::with_start(if i == 0 { Start::Flipped } else { Start::Upright })
    })
    .unwrap();
    let step = env.step(&[0.0; 2 * ant::ACT_DIM]).unwrap();
    assert_eq!(step.terminated, [true, false]);
    assert_eq!(step.truncated, [false, false]);
    // The final observation is upside down: the torso's up axis, rotated by the quaternion
    // (w, x, y, z) at obs[1..5], points down.
    let q = &step.final_obs[1..5];
    let up_y = 1.0 - 2.0 * (q[1] * q[1] + q[3] * q[3]);
    assert!(up_y < 0.0, "final quaternion {q:?}");
    assert_eq!(env.finished_episodes().len(), 1);
    assert_eq!(env.finished_episodes()[0].len, 1);
}

#[test]
fn observation_layouts_match_the_docs() {
    // Cheetah: [rooty, rootangle, 6 angles, 3 root velocities, 6 joint velocities].
    let mut env = make("cheetah-rapier", 1, 7, &Randomization::none()).unwrap();
    assert_eq!(env.observation_space().dim(), cheetah::OBS_DIM);
    assert_eq!(env.action_space().dim(), cheetah::ACT_DIM);
    let obs = env.reset(7).to_vec();
    assert!(obs[..8].iter().all(|q| q.abs() <= 0.1 + 1e-6), "reset noise is U(-0.1, 0.1): {obs:?}");
    // Driving only the front thigh (action 3) turns only its angle (obs 5) and velocity (obs 14)
    // much at first, in the positive direction.
    let mut a = [0.0; 6];
    a[3] = 1.0;
    let after = env.step(&a).unwrap().obs.to_vec();
    assert!(after[14] > 1.0, "fthigh velocity {}", after[14]);
    assert!(after[5] > obs[5], "fthigh angle {} -> {}", obs[5], after[5]);
    // The falling torso: rooty velocity (obs 9) is the height's rate of change.
    let mut env = make("cheetah-rapier", 1, 7, &Randomization::none()).unwrap();
    let y0 = env.reset(7)[0];
    let step = env.step(&[0.0; 6]).unwrap();
    let (y1, vy) = (step.obs[0], step.obs[9]);
    assert!(
        ((y1 - y0) / cheetah::DT - vy).abs() < 1.0,
        "Δy/dt {} vs vy {vy}",
        (y1 - y0) / cheetah::DT
    );

    // Ant: [torso y, quaternion (w, x, y, z), 8 angles, 3 + 3 torso velocities, 8 joint velocities].
    let mut env = make("ant-rapier", 1, 7, &Randomization::none()).unwrap();
    assert_eq!(env.observation_space().dim(), ant::OBS_DIM);
    assert_eq!(env.action_space().dim(), ant::ACT_DIM);
    let obs = env.reset(7).to_vec();
    assert!((obs[0] - ant::TORSO_HEIGHT).abs() <= 0.1 + 1e-6, "torso height {}", obs[0]);
    let q_norm: f32 = obs[1..5].iter().map(|x| x * x).sum();
    assert!((q_norm - 1.0).abs() < 1e-4 && obs[1] > 0.99, "upright quaternion {:?}", &obs[1..5]);
    let mut a = [0.0; 8];
    a[2] = 1.0; // hip of leg 1
    let after = env.step(&a).unwrap().obs.to_vec();
    assert!(after[19 + 2] > 1.0, "hip 1 velocity {}", after[19 + 2]);
    assert!(after[5 + 2] > obs[5 + 2], "hip 1 angle {} -> {}", obs[5 + 2], after[5 + 2]);
}

#[test]
fn hopper_random_actions_stay_finite_and_bounded() {
    // Hopper-v5 clips the observed velocities to ±10; the health check sees them unclipped.
    random_actions_stay_finite_and_bounded("hopper-rapier", 100, 5..11);
}

#[test]
fn hopper_contract() {
    env_common::check_contract("hopper-rapier", 3, 8);
}

/// The documented layout: rootz starts at 1.25 ± the reset noise and rootangle near 0; with
/// zero torque the hopper falls over and the episode terminates by the health check (never by
/// truncation), well before the time limit; a torque on the thigh turns it into its range
/// [−2.618, 0] (it starts at the upper limit, so a positive torque would meet the stop).
#[test]
fn hopper_layout_and_termination() {
    let mut env = make("hopper-rapier", 1, 7, &Randomization::none()).unwrap();
    assert_eq!(env.observation_space().dim(), hopper::OBS_DIM);
    assert_eq!(env.action_space().dim(), hopper::ACT_DIM);
    let obs = env.reset(7).to_vec();
    assert!((obs[0] - hopper::TORSO_HEIGHT).abs() <= 0.006, "rootz {}", obs[0]);
    assert!(obs[1].abs() <= 0.006 && obs[2..5].iter().all(|a| a.abs() <= 0.006), "{obs:?}");
    let mut a = [0.0; 3];
    a[0] = -1.0;
    let after = env.step(&a).unwrap().obs.to_vec();
    assert!(after[8] < -0.5, "thigh velocity {} under −1 thigh torque", after[8]);
    assert!(after[2] < obs[2], "thigh angle {} -> {}", obs[2], after[2]);
    // Standing on its flat foot with straight joints at their stops, the passive hopper stays up
    // and earns the healthy bonus; folding the hip with full torque tips the torso past 0.2 rad.
    let mut env = make("hopper-rapier", 1, 3, &Randomization::none()).unwrap();
    for t in 1..=100 {
        let st = env.step(&[0.0; 3]).unwrap();
        assert!(!st.terminated[0] && !st.truncated[0], "step {t}: a standing hopper ended");
        assert!((st.reward[0] - 1.0).abs() < 0.5, "step {t}: reward {}", st.reward[0]);
    }
    let mut ended = None;
    for t in 1..=900 {
        let st = env.step(&[-1.0, 0.0, 0.0]).unwrap();
        assert!(!st.truncated[0], "step {t}: truncated before the time limit");
        if st.terminated[0] {
            let f = st.final_obs;
            assert!(
                f[0] <= hopper::HEALTHY_Z_MIN || f[1].abs() >= hopper::HEALTHY_ANGLE,
                "terminated while healthy: {f:?}"
            );
            ended = Some(t);
            break;
        }
    }
    let t = ended.expect("a hopper folding its hip falls over");
    assert!(t < 300, "fell only after {t} steps");
    let _ = Hopper::new();
}

#[test]
fn cheetah_contract() {
    env_common::check_contract("cheetah-rapier", 3, 8);
}

#[test]
fn ant_contract() {
    env_common::check_contract("ant-rapier", 3, 8);
}

/// The shifted robot is heavier and weaker: the same torque on the front thigh spins it up
/// more slowly in the first step (its latency left out, so both apply the torque at once).
#[test]
fn shifted_cheetah_responds_more_weakly() {
    let response = |r: &Randomization| {
        let mut env = make("cheetah-rapier", 1, 1, r).unwrap();
        let mut a = [0.0; 6];
        a[3] = 1.0;
        env.step(&a).unwrap().obs[14]
    };
    let shifted = Randomization { latency_min: 0, latency_max: 0, ..Randomization::shifted() };
    let (nominal, shifted) = (response(&Randomization::none()), response(&shifted));
    assert!(shifted < 0.9 * nominal, "fthigh velocity: nominal {nominal}, shifted {shifted}");
}
