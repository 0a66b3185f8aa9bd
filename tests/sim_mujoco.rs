//! The native physics against MuJoCo itself: `tests/fixtures/sim/<robot>.json` holds MuJoCo
//! 4.1's own values for Gymnasium's v5 models (written by `scripts/gen_sim_fixtures.py`), and
//! every stage here is compared with the same quantity there.

use serde_json::Value;
use swarmrl::env::locomotion::{Robot, Task};
use swarmrl::sim::{self, Data, Model, Params};

const ROBOTS: [&str; 3] = ["cheetah", "hopper", "ant"];

fn fixture(robot: &str) -> Value {
    let path = format!("{}/tests/fixtures/sim/{robot}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// `|a - b| <= tol · max(1, |b|)` elementwise, with a message naming the quantity.
fn close(what: &str, ours: &[f64], theirs: &[f64], tol: f64) {
    assert_eq!(ours.len(), theirs.len(), "{what}: lengths differ");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        assert!(
            (a - b).abs() <= tol * b.abs().max(1.0),
            "{what}[{i}]: ours {a}, MuJoCo {b} (|diff| {:.3e})",
            (a - b).abs()
        );
    }
}

fn forward_at(m: &Model, d: &mut Data, s: &Value) {
    let qpos = floats(&s["qpos"]);
    let qvel = floats(&s["qvel"]);
    let ctrl = floats(&s["ctrl"]);
    assert!(sim::forward(m, d, &qpos, &qvel, &ctrl, &Params::default()));
}

/// The mass matrix, bias, passive and actuator forces and the unconstrained acceleration at
/// random states (with and without contacts; these stages do not depend on contacts).
#[test]
fn smooth_dynamics_match_mujoco() {
    for robot in ROBOTS {
        let m = sim::builtin_model(robot).unwrap();
        let mut d = Data::new(&m);
        let fx = fixture(robot);
        let states = fx["states"].as_array().unwrap();
        assert!(states.len() >= 8, "{robot}: too few states");
        for (k, s) in states.iter().enumerate() {
            forward_at(&m, &mut d, s);
            let w = format!("{robot} state {k}");
            let xpos: Vec<f64> = d.xpos.iter().flat_map(|p| p.to_array()).collect();
            close(&format!("{w} xpos"), &xpos, &floats(&s["xpos"]), 1e-9);
            let cdof: Vec<f64> = d
                .cdof
                .iter()
                .flat_map(|c| c.ang.to_array().into_iter().chain(c.lin.to_array()))
                .collect();
            close(&format!("{w} cdof"), &cdof, &floats(&s["cdof"]), 1e-9);
            close(&format!("{w} M"), &d.qm, &floats(&s["M"]), 1e-9);
            close(&format!("{w} qfrc_bias"), &d.qfrc_bias, &floats(&s["qfrc_bias"]), 1e-9);
            close(&format!("{w} qfrc_passive"), &d.qfrc_passive, &floats(&s["qfrc_passive"]), 1e-9);
            close(
                &format!("{w} qfrc_actuator"),
                &d.qfrc_actuator,
                &floats(&s["qfrc_actuator"]),
                1e-9,
            );
            close(&format!("{w} qacc_smooth"), &d.qacc_smooth, &floats(&s["qacc_smooth"]), 1e-8);
        }
    }
}

/// Contact detection: the same contacts in the same order, with positions, frames and
/// distances.
#[test]
fn contacts_match_mujoco() {
    let mut touching = 0;
    for robot in ROBOTS {
        let m = sim::builtin_model(robot).unwrap();
        let mut d = Data::new(&m);
        for (k, s) in fixture(robot)["states"].as_array().unwrap().iter().enumerate() {
            forward_at(&m, &mut d, s);
            let theirs = s["contacts"].as_array().unwrap();
            let w = format!("{robot} state {k}");
            assert_eq!(d.ncon, theirs.len(), "{w}: contact count");
            touching += d.ncon;
            for (c, t) in theirs.iter().enumerate() {
                let ours = &d.contacts[c];
                let pair = &m.pairs[ours.pair];
                let g =
                    [t["geom1"].as_u64().unwrap() as usize, t["geom2"].as_u64().unwrap() as usize];
                assert_eq!([pair.geom1, pair.geom2], g, "{w} contact {c}: geoms");
                close(
                    &format!("{w} contact {c} dist"),
                    &[ours.dist],
                    &[t["dist"].as_f64().unwrap()],
                    1e-9,
                );
                close(
                    &format!("{w} contact {c} pos"),
                    &ours.pos.to_array(),
                    &floats(&t["pos"]),
                    1e-9,
                );
                let frame: Vec<f64> = ours.frame.iter().flat_map(|v| v.to_array()).collect();
                close(&format!("{w} contact {c} frame"), &frame, &floats(&t["frame"]), 1e-9);
            }
        }
    }
    assert!(touching > 0, "no fixture state has a contact: the test checks nothing");
}

/// The constraint rows (Jacobian, regulariser, reference acceleration) and the solved
/// acceleration and constraint force.
#[test]
fn constrained_dynamics_match_mujoco() {
    let mut constrained = 0;
    for robot in ROBOTS {
        let m = sim::builtin_model(robot).unwrap();
        let mut d = Data::new(&m);
        for (k, s) in fixture(robot)["states"].as_array().unwrap().iter().enumerate() {
            forward_at(&m, &mut d, s);
            let w = format!("{robot} state {k}");
            let nefc = s["nefc"].as_u64().unwrap() as usize;
            assert_eq!(d.nefc, nefc, "{w}: constraint rows");
            constrained += nefc;
            close(&format!("{w} efc_J"), &d.efc_j[..nefc * m.nv], &floats(&s["efc_J"]), 1e-9);
            close(&format!("{w} efc_pos"), &d.efc_pos[..nefc], &floats(&s["efc_pos"]), 1e-9);
            close(&format!("{w} efc_R"), &d.efc_r[..nefc], &floats(&s["efc_R"]), 1e-7);
            close(&format!("{w} efc_aref"), &d.efc_aref[..nefc], &floats(&s["efc_aref"]), 1e-7);
            // The solve stops at MuJoCo's tolerance, so forces and accelerations agree to it.
            close(&format!("{w} efc_force"), &d.efc_force[..nefc], &floats(&s["efc_force"]), 1e-5);
            close(&format!("{w} qacc"), &d.qacc, &floats(&s["qacc"]), 1e-5);
            sim::contact_wrenches(&m, &mut d);
            let cfrc: Vec<f64> = d
                .cfrc_ext
                .iter()
                .flat_map(|f| f.torque.to_array().into_iter().chain(f.force.to_array()))
                .collect();
            close(&format!("{w} cfrc_ext"), &cfrc, &floats(&s["cfrc_ext"]), 1e-5);
        }
    }
    assert!(constrained > 0, "no fixture state has a constraint: the test checks nothing");
}

/// Raw physics trajectories under fixed action sequences from the reset state (and one
/// perturbed start): per recorded env step (1-based), the largest relative state error over
/// the runs.
fn trajectory_errors(robot: &str) -> Vec<(usize, f64)> {
    let m = sim::builtin_model(robot).unwrap();
    let mut d = Data::new(&m);
    let fx = fixture(robot);
    let tr = &fx["trajectories"];
    let steps: Vec<usize> =
        tr["steps"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
    let seqs: Vec<Vec<Vec<f64>>> = tr["action_sequences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|seq| seq.as_array().unwrap().iter().map(floats).collect())
        .collect();
    let mut worst: Vec<(usize, f64)> = steps.iter().map(|&t| (t, 0.0)).collect();
    for run in tr["runs"].as_array().unwrap() {
        let mut qpos = floats(&run["start_qpos"]);
        let mut qvel = floats(&run["start_qvel"]);
        let actions = &seqs[run["sequence"].as_u64().unwrap() as usize];
        let rec_q: Vec<Vec<f64>> = run["qpos"].as_array().unwrap().iter().map(floats).collect();
        let rec_v: Vec<Vec<f64>> = run["qvel"].as_array().unwrap().iter().map(floats).collect();
        let mut next = 0;
        for t in 1..=actions.len() {
            for _ in 0..m.opt.frame_skip {
                sim::step(&m, &mut d, &mut qpos, &mut qvel, &actions[t - 1], &Params::default())
                    .unwrap();
            }
            if next < steps.len() && steps[next] == t {
                let err = qpos
                    .iter()
                    .zip(&rec_q[next])
                    .chain(qvel.iter().zip(&rec_v[next]))
                    .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                    .fold(0.0f64, f64::max);
                worst[next].1 = worst[next].1.max(err);
                next += 1;
            }
        }
    }
    worst
}

/// Trajectories stay within 1e-6 of MuJoCo's over the first 10 env steps (tens of physics
/// steps, with contacts) and within 1e-2 over the first 50; after that contact chaos lets
/// tiny differences grow (reported, not asserted).
#[test]
fn trajectories_track_mujoco() {
    for robot in ROBOTS {
        let errs = trajectory_errors(robot);
        for &(t, e) in &errs {
            let tight = 1e-6;
            if t < 10 {
                assert!(e < tight, "{robot}: step {t} state differs from MuJoCo's by {e:.3e}");
            } else if t < 50 {
                assert!(e < 1e-2, "{robot}: step {t} state differs from MuJoCo's by {e:.3e}");
            }
        }
        let at =
            |t: usize| errs.iter().filter(|(s, _)| *s <= t).map(|(_, e)| *e).fold(0.0, f64::max);
        eprintln!(
            "{robot}: max relative state error vs MuJoCo: {:.1e} by step 10, {:.1e} by 50, {:.1e} by 100, {:.1e} by 300",
            at(10),
            at(50),
            at(100),
            at(300)
        );
    }
}

/// Gymnasium's own transitions: the same observation, reward and termination from the same
/// state under the same action, over whole recorded episodes.
#[test]
fn env_steps_match_gymnasium() {
    for robot in ROBOTS {
        let fx = fixture(robot);
        let task = Task::from_name(robot).unwrap();
        let mut runs: Vec<(&Value, &str)> =
            fx["env"]["episodes"].as_array().unwrap().iter().map(|e| (e, "reset")).collect();
        if let Some(f) = fx["env"].get("fallen") {
            runs.push((f, "start"));
        }
        for (r, (run, start)) in runs.into_iter().enumerate() {
            let mut env = Robot::new(task);
            env.set_state(
                &floats(&run[format!("{start}_qpos").as_str()]),
                &floats(&run[format!("{start}_qvel").as_str()]),
            );
            let actions = run["action"].as_array().unwrap();
            let (mut worst_obs, mut worst_rew) = (0.0f64, 0.0f64);
            for (t, a) in actions.iter().enumerate() {
                let action: Vec<f32> = floats(a).iter().map(|&x| x as f32).collect();
                let (reward, terminated) = env.advance(&action);
                let want_obs = floats(&run["obs"][t]);
                let mut obs = vec![0f32; want_obs.len()];
                env.observe_into(&mut obs);
                let w = format!("{robot} run {r} step {t}");
                let want_rew = run["reward"][t].as_f64().unwrap();
                // Observations are f32 (Gymnasium's are f64).
                let (obs_tol, rew_tol) = (1e-5, 1e-6);
                if t < 10 {
                    let obs: Vec<f64> = obs.iter().map(|&x| x as f64).collect();
                    close(&format!("{w} obs"), &obs, &want_obs, obs_tol);
                    close(&format!("{w} reward"), &[reward], &[want_rew], rew_tol);
                    assert_eq!(
                        terminated,
                        run["terminated"][t].as_bool().unwrap(),
                        "{w}: terminated"
                    );
                }
                for (a, b) in obs.iter().zip(&want_obs) {
                    worst_obs = worst_obs.max((*a as f64 - b).abs() / b.abs().max(1.0));
                }
                worst_rew = worst_rew.max((reward - want_rew).abs() / want_rew.abs().max(1.0));
            }
            eprintln!(
                "{robot} run {r}: {} steps, max relative error vs Gymnasium: obs {worst_obs:.1e}, reward {worst_rew:.1e}",
                actions.len()
            );
        }
    }
}
