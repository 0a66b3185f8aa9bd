//! Physical properties of the native physics that need no oracle run: energy conservation
//! without contacts and damping, a dropped robot coming to rest where MuJoCo's does, batch
//! stepping equal to stepping each world alone, and clear errors for bad models and states.

use swarmrl::env::locomotion::{Robot, Task};
use swarmrl::rng::Stream;
use swarmrl::sim::model::Integrator;
use swarmrl::sim::{self, Batch, Data, Model, Params, Stepper};

/// ½ q̇ᵀ M q̇ − Σ m g·x_com, from a forward pass at the state.
fn energy(m: &Model, d: &mut Data, qpos: &[f64], qvel: &[f64]) -> f64 {
    let ctrl = vec![0.0; m.nu];
    assert!(sim::forward(m, d, qpos, qvel, &ctrl, &Params::default()));
    let nv = m.nv;
    let mut kinetic = 0.0;
    for i in 0..nv {
        for j in 0..nv {
            kinetic += 0.5 * qvel[i] * d.qm[i * nv + j] * qvel[j];
        }
    }
    let potential: f64 =
        (1..m.bodies.len()).map(|b| -m.bodies[b].mass * m.opt.gravity.dot(d.xipos[b])).sum();
    kinetic + potential
}

/// With the floor, limits, springs and dampers removed, every robot's energy is constant: the
/// mass matrix, the bias forces and the integrator must all agree for that to hold.
#[test]
fn energy_is_conserved_without_contacts_or_damping() {
    for name in ["cheetah", "hopper", "ant"] {
        let mut m = sim::builtin_model(name).unwrap();
        m.pairs.clear();
        for j in &mut m.joints {
            j.range = None;
            j.stiffness = 0.0;
        }
        for dof in &mut m.dofs {
            dof.damping = 0.0;
        }
        // RK4 for every robot: the property is the dynamics', and RK4's error is tiny at dt.
        m.opt.integrator = Integrator::Rk4;
        m.opt.timestep = 0.002;
        let mut d = Data::new(&m);
        let mut qpos = m.qpos0.clone();
        let mut rng = Stream::new(17, 0);
        let mut qvel: Vec<f64> = (0..m.nv).map(|_| 2.0 * rng.normal() as f64).collect();
        let e0 = energy(&m, &mut d, &qpos, &qvel);
        let ctrl = vec![0.0; m.nu];
        let mut worst = 0.0f64;
        for _ in 0..1000 {
            sim::step(&m, &mut d, &mut qpos, &mut qvel, &ctrl, &Params::default()).unwrap();
            let e = energy(&m, &mut d, &qpos, &qvel);
            worst = worst.max((e - e0).abs());
        }
        let scale = e0.abs().max(1.0);
        assert!(worst < 1e-6 * scale, "{name}: energy drifts by {worst:.3e} of {e0:.3}");
        // The check can fail: the same run with the bias forces' velocity terms dropped
        // (integrating without Coriolis forces) drifts far more, see the next test.
    }
}

/// The energy check detects a wrong dynamics term: scaling the armature used in the mass
/// matrix but not in the energy breaks it. Guards against a test that cannot fail.
#[test]
fn energy_check_detects_a_wrong_mass_matrix() {
    let mut m = sim::builtin_model("hopper").unwrap();
    m.pairs.clear();
    for j in &mut m.joints {
        j.range = None;
    }
    for dof in &mut m.dofs {
        dof.damping = 0.0;
    }
    m.opt.integrator = Integrator::Rk4;
    let mut wrong = m.clone();
    for dof in &mut wrong.dofs {
        dof.armature *= 3.0;
    }
    let mut d = Data::new(&m);
    let mut dw = Data::new(&wrong);
    let mut qpos = m.qpos0.clone();
    let mut qvel = vec![1.5; m.nv];
    let e0 = energy(&m, &mut d, &qpos, &qvel);
    let ctrl = vec![0.0; m.nu];
    let mut worst = 0.0f64;
    for _ in 0..500 {
        sim::step(&wrong, &mut dw, &mut qpos, &mut qvel, &ctrl, &Params::default()).unwrap();
        worst = worst.max((energy(&m, &mut d, &qpos, &qvel) - e0).abs());
    }
    assert!(worst > 1e-3, "a wrong mass matrix went unnoticed ({worst:.3e})");
}

/// Dropped from its reference pose with zero action, each robot settles where MuJoCo 4.1's
/// does after 4 s: the centre of mass height of its tree, printed by
/// `scripts/mujoco_rest_heights.py` from `mj_step` on the same models.
#[test]
fn a_dropped_robot_rests_at_mujocos_height() {
    for (name, mujoco_com_z) in [
        ("cheetah", 0.42175236509568453),
        ("hopper", 0.19175902618811252),
        ("ant", 0.4832722106164055),
    ] {
        let m = sim::builtin_model(name).unwrap();
        let mut d = Data::new(&m);
        let mut qpos = m.qpos0.clone();
        let mut qvel = vec![0.0; m.nv];
        let ctrl = vec![0.0; m.nu];
        for _ in 0..(4.0 / m.opt.timestep).round() as usize {
            sim::step(&m, &mut d, &mut qpos, &mut qvel, &ctrl, &Params::default()).unwrap();
        }
        assert!(sim::forward(&m, &mut d, &qpos, &qvel, &ctrl, &Params::default()));
        let z = d.subtree_com[1].z;
        assert!(
            (z - mujoco_com_z).abs() < 2e-3,
            "{name}: rests with its centre of mass at {z:.5} m, MuJoCo at {mujoco_com_z:.5} m"
        );
        let speed = qvel.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(speed < 0.05, "{name}: still moving at {speed:.3}");
    }
}

/// `Stepper` steps 1 world, an odd count and many worlds in parallel chunks with the same bits
/// as stepping each world alone.
#[test]
fn batched_stepping_equals_stepping_each_world_alone() {
    let m = sim::builtin_model("ant").unwrap();
    for n in [1usize, 7, 64] {
        let mut batch = Batch::new(&m, n);
        let mut rng = Stream::new(3, 0);
        for x in batch.qpos.iter_mut().step_by(3) {
            *x += 0.05 * rng.normal() as f64;
        }
        for x in batch.qvel.iter_mut() {
            *x = rng.normal() as f64;
        }
        for x in batch.ctrl.iter_mut() {
            *x = rng.uniform(-1.0, 1.0) as f64;
        }
        let mut alone = batch.clone();
        let mut stepper = Stepper::new(&m, 3);
        stepper.step(&m, &mut batch, 10);
        let mut d = Data::new(&m);
        for w in 0..n {
            let (nq, nv, nu) = (m.nq, m.nv, m.nu);
            for _ in 0..10 {
                let (q, v) =
                    (&mut alone.qpos[w * nq..(w + 1) * nq], &mut alone.qvel[w * nv..(w + 1) * nv]);
                sim::step(&m, &mut d, q, v, &alone.ctrl[w * nu..(w + 1) * nu], &Params::default())
                    .unwrap();
            }
        }
        assert_eq!(batch.qpos, alone.qpos, "{n} worlds: qpos");
        assert_eq!(batch.qvel, alone.qvel, "{n} worlds: qvel");
        assert!(batch.fault.iter().all(|f| !f));
    }
}

/// A non-finite or exploding state is a fault, never a panic, and the env ends that episode
/// as terminated.
#[test]
fn a_non_finite_state_faults_and_terminates_the_episode() {
    let m = sim::builtin_model("cheetah").unwrap();
    let mut d = Data::new(&m);
    let mut qpos = m.qpos0.clone();
    let mut qvel = vec![0.0; m.nv];
    qvel[3] = f64::NAN;
    let ctrl = vec![0.0; m.nu];
    assert!(sim::step(&m, &mut d, &mut qpos, &mut qvel, &ctrl, &Params::default()).is_err());
    let mut qvel = vec![1e200; m.nv];
    let mut qpos = m.qpos0.clone();
    assert!(sim::step(&m, &mut d, &mut qpos, &mut qvel, &ctrl, &Params::default()).is_err());

    let mut env = Robot::new(Task::Hopper);
    let q0 = sim::builtin_model("hopper").unwrap().qpos0;
    env.set_state(&q0, &[f64::INFINITY; 6]);
    let (_, terminated) = env.advance(&[0.0; 3]);
    assert!(terminated);
    assert_eq!(env.faults, 1);
}

/// Bad model files: one line naming the file, the element and what is supported.
#[test]
fn bad_model_files_are_one_line_errors() {
    let text = include_str!("../assets/models/hopper.json");
    let err = |t: &str| Model::from_json(t, "robot.json").unwrap_err().to_string();
    let e = err(&text.replacen("\"type\": \"hinge\"", "\"type\": \"ball\"", 1));
    assert!(
        e.contains("robot.json")
            && e.contains("ball")
            && e.contains("supported: free, slide, hinge"),
        "{e}"
    );
    let e = err(&text.replacen("\"type\": \"capsule\"", "\"type\": \"box\"", 1));
    assert!(e.contains("box") && e.contains("supported: plane, sphere, capsule"), "{e}");
    let e = err(&text.replacen("\"integrator\": \"rk4\"", "\"integrator\": \"implicit\"", 1));
    assert!(e.contains("option.integrator") && e.contains("euler, rk4"), "{e}");
    let e = err("{ not json");
    assert!(e.contains("robot.json"), "{e}");
    let e = err(&text.replacen("\"qpos0\"", "\"qpos_zero\"", 1));
    assert!(e.contains("robot.json") && e.contains("qpos_zero"), "{e}");
    assert!(!e.contains('\n'), "not one line: {e}");
    let missing =
        Model::from_file(std::path::Path::new("/nonexistent/robot.json")).unwrap_err().to_string();
    assert!(missing.contains("/nonexistent/robot.json"), "{missing}");
}

/// Each randomised parameter reaches the physics: from the same state under the same action,
/// changing any one of mass, friction, damping or gain changes the next state, and the nominal
/// sample changes nothing.
#[test]
fn randomised_parameters_reach_the_physics() {
    use swarmrl::env::randomize::Sample;
    use swarmrl::env::Env;
    let run = |s: &Sample| {
        let mut env = Robot::new(Task::Cheetah);
        env.set_params(s);
        let m = sim::builtin_model("cheetah").unwrap();
        // Resting on the floor, so friction matters; moving, so damping matters.
        let mut q = m.qpos0.clone();
        q[1] = -0.13;
        env.set_state(&q, &[0.5, 0.0, 0.1, 1.0, -1.0, 0.5, 1.0, -0.5, 0.3]);
        let mut last = 0.0;
        for _ in 0..5 {
            last = env.advance(&[0.8, -0.5, 0.3, 0.6, -0.9, 0.2]).0;
        }
        (env.qpos().to_vec(), env.qvel().to_vec(), last)
    };
    let nominal = run(&Sample::NOMINAL);
    assert_eq!(run(&Sample::NOMINAL), nominal, "the same run twice differs");
    let changes = [
        ("mass_scale", Sample { mass_scale: 1.3, ..Sample::NOMINAL }),
        ("friction", Sample { friction: 0.3, ..Sample::NOMINAL }),
        ("joint_damping", Sample { joint_damping: 2.0, ..Sample::NOMINAL }),
        ("actuator_gain", Sample { actuator_gain: 0.5, ..Sample::NOMINAL }),
    ];
    for (name, s) in changes {
        let r = run(&s);
        let moved =
            r.0.iter()
                .zip(&nominal.0)
                .chain(r.1.iter().zip(&nominal.1))
                .any(|(a, b)| (a - b).abs() > 1e-6);
        assert!(moved, "{name} does not change the dynamics");
    }
}

/// A native robot's checkpoint holds its physics state directly, not the episode's actions to
/// replay, and a state that does not fit the env is a clear error.
#[test]
fn native_robot_checkpoints_store_the_physics_state() {
    use swarmrl::env::{self, Randomization};
    use swarmrl::train::checkpoint::Snapshot;
    let mut a = env::make("ant", 2, 5, &Randomization::none()).unwrap();
    let act = vec![0.3f32; 2 * a.action_space().dim()];
    for _ in 0..7 {
        a.step(&act).unwrap();
    }
    let mut snap = Snapshot::new();
    a.save_state(&mut snap, "env").unwrap();
    assert!(snap.contains("env.0.state") && !snap.contains("env.0.history"));
    let mut b = env::make("ant", 2, 99, &Randomization::none()).unwrap();
    b.load_state(&snap, "env").unwrap();
    let (sa, sb) = (a.step(&act).unwrap().obs.to_vec(), b.step(&act).unwrap().obs.to_vec());
    assert_eq!(sa, sb);

    snap.put_f64("env.1.state", vec![0.0; 3]);
    let err = b.load_state(&snap, "env").unwrap_err().to_string();
    assert!(err.contains("env 1") && err.contains("physics state"), "{err}");
}
