#!/usr/bin/env python3
"""Writes tests/fixtures/sim/{cheetah,hopper,ant}.json: MuJoCo's own values for Gymnasium's v5
HalfCheetah, Hopper and Ant, for the native physics (`src/sim/`) to be compared against.

Each file holds, for one robot (the format is described field by field in
tests/fixtures/sim/README.md):

- "states": 12 random states, each with MuJoCo's `mj_forward` results (mass matrix, bias,
  passive and actuator forces, smooth and constrained accelerations, body poses, contacts and
  the dense constraint rows) and `mj_rnePostConstraint`'s `cfrc_ext`. Half of the states are
  clear of the floor and half touch or penetrate it; four push limited joints past their
  limits; two of the hopper's have the torso touching its own leg or foot.
- "trajectories": raw `mj_step` runs of 300 env steps (frame_skip substeps each) under fixed
  action sequences, from the model's reset state (qpos0, qvel 0) and from a perturbed start,
  recorded at steps 1 to 20 and every 20th after.
- "env": Gymnasium's own transitions (`gymnasium.make("<Robot>-v5")`, `reset(seed=0)`, 200
  seeded uniform actions, 150 for the ant; episodes that terminate are followed by
  `reset(seed=1)` and so on), and for the ant a run from a fallen state.

Deterministic: every random draw comes from numpy generators with fixed seeds, and floats are
written with Python's repr (it round-trips float64 exactly), so a rerun writes the same bytes
with the same `mujoco` and `gymnasium` versions (written with mujoco 4.1.0, gymnasium 1.4.0).
Needs the `mujoco`, `gymnasium` and `imageio` pip packages (Gymnasium's MuJoCo envs import
imageio):

    python3 scripts/gen_sim_fixtures.py
"""
import json
import math
import os
import sys

import gymnasium
import mujoco
import numpy as np

ROBOTS = {
    # name: (xml file, frame skip, Gymnasium id, make kwargs)
    "cheetah": ("half_cheetah.xml", 5, "HalfCheetah-v5", {}),
    "hopper": ("hopper.xml", 4, "Hopper-v5", {}),
    "ant": ("ant.xml", 5, "Ant-v5", {"include_cfrc_ext_in_observation": False}),
}
SEED = {"cheetah": 101, "hopper": 202, "ant": 303}
N_STATES = 12
# States whose limited joints are pushed past their limits.
LIMIT_STATES = (1, 4, 7, 10)
# Hopper states whose torso touches its own foot or leg (capsule-capsule contacts): state -> the
# geom pair that must touch (1 torso, 3 leg, 4 foot).
SELF_STATES = {0: (1, 4), 2: (1, 3)}
TRAJ_STEPS = 300
# Gymnasium steps recorded per robot (the ant's are fewer to keep its file near 400 KB), and
# the steps of the ant's run from a fallen state.
ENV_STEPS = {"cheetah": 200, "hopper": 200, "ant": 150}
ANT_FALLEN_STEPS = 50


def fl(v):
    """A flat list of plain floats (repr round-trips float64 exactly)."""
    out = [float(x) for x in np.asarray(v, dtype=np.float64).ravel()]
    assert all(math.isfinite(x) for x in out), "non-finite value"
    return out


def il(v):
    return [int(x) for x in np.asarray(v).ravel()]


def load(xml):
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", xml)
    return mujoco.MjModel.from_xml_path(path)


def lowest_point(m, d):
    """Lowest world z over the robot's geoms (spheres and capsules), after kinematics."""
    low = math.inf
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:
            continue
        t = m.geom_type[g]
        z = d.geom_xpos[g][2]
        r = m.geom_size[g][0]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            low = min(low, z - r)
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis_z = d.geom_xmat[g].reshape(3, 3)[2, 2]
            low = min(low, z - abs(axis_z) * m.geom_size[g][1] - r)
        else:
            raise ValueError(f"geom type {t} not handled")
    return low


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def sample_joints(m, rng, qpos, push_limits):
    """Hinge/slide joints uniform within their range (limited) or qpos0 +- 0.5; the free joint
    at xy +-0.5, z in [0.3, 0.9], a random yaw tilted by up to 0.35 rad."""
    limited = []
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            qpos[a:a + 2] = m.qpos0[a:a + 2] + rng.uniform(-0.5, 0.5, 2)
            qpos[a + 2] = rng.uniform(0.3, 0.9)
            yaw = axis_angle([0, 0, 1], rng.uniform(-math.pi, math.pi))
            phi = rng.uniform(-math.pi, math.pi)
            tilt = axis_angle([math.cos(phi), math.sin(phi), 0], rng.uniform(0.0, 0.35))
            q = quat_mul(tilt, yaw)
            qpos[a + 3:a + 7] = q / np.linalg.norm(q)
        elif m.jnt_limited[j]:
            qpos[a] = rng.uniform(*m.jnt_range[j])
            limited.append(j)
        else:
            qpos[a] = m.qpos0[a] + rng.uniform(-0.5, 0.5)
    if push_limits:
        k = int(rng.integers(1, 3))
        for j in rng.choice(limited, size=k, replace=False):
            lo, hi = m.jnt_range[j]
            over = rng.uniform(0.005, 0.06)
            qpos[m.jnt_qposadr[j]] = lo - over if rng.uniform() < 0.5 else hi + over


def self_contacts(d):
    return [i for i in range(d.ncon) if d.contact[i].geom[0] != 0 and d.contact[i].geom[1] != 0]


def make_state(m, d, rng, robot, idx):
    """Rejection-samples one state of the kind that index idx asks for (deterministic: the same
    generator draws the same candidates)."""
    ground = idx % 2 == 1
    push = idx in LIMIT_STATES
    want_self = SELF_STATES.get(idx) if robot == "hopper" else None
    for _ in range(100000):
        qpos = m.qpos0.copy()
        sample_joints(m, rng, qpos, push)
        qvel = rng.normal(0.0, 1.0, m.nv)
        ctrl = rng.uniform(-1.0, 1.0, m.nu)
        zadr = 2 if robot == "ant" else 1  # world z of the root: free joint z, or the rootz slide
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        low = lowest_point(m, d)
        if ground:
            target = rng.uniform(-0.03, 0.0)
        else:
            target = rng.uniform(0.02, 0.3)
        if robot == "ant" and not ground:
            target = None  # keep the sampled z, only require clearance
        if target is not None:
            qpos[zadr] += target - low
        if robot == "ant" and not 0.3 <= qpos[zadr] <= 0.9:
            continue
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.ctrl[:] = ctrl
        mujoco.mj_forward(m, d)
        floor = [i for i in range(d.ncon) if 0 in (d.contact[i].geom[0], d.contact[i].geom[1])]
        mine = self_contacts(d)
        if ground and not floor:
            continue
        if not ground and floor:
            continue
        if bool(want_self) != bool(mine):
            continue
        if want_self and any(tuple(d.contact[i].geom) != want_self for i in mine):
            continue
        if mine and min(d.contact[i].dist for i in mine) < -0.03:
            continue  # keep self-contacts shallow
        if push and not (d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT).any():
            continue
        return qpos, qvel, ctrl
    raise RuntimeError(f"{robot}: no state of kind {idx} found")


def record_state(m, d, qpos, qvel, ctrl):
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    d.ctrl[:] = ctrl
    d.qacc_warmstart[:] = 0
    mujoco.mj_forward(m, d)
    assert not mujoco.mj_isSparse(m), "expected a dense constraint Jacobian"
    assert d.efc_J.size == d.nefc * m.nv
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    s = {
        "qpos": fl(qpos), "qvel": fl(qvel), "ctrl": fl(ctrl),
        "M": fl(M),
        "qfrc_bias": fl(d.qfrc_bias),
        "qfrc_passive": fl(d.qfrc_passive),
        "qfrc_actuator": fl(d.qfrc_actuator),
        "qacc_smooth": fl(d.qacc_smooth),
        "qacc": fl(d.qacc),
        "qfrc_constraint": fl(d.qfrc_constraint),
        "xpos": fl(d.xpos),
        "xquat": fl(d.xquat),
        "subtree_com": fl(d.subtree_com),
        "cdof": fl(d.cdof),
        "ncon": int(d.ncon),
        "contacts": [],
        "nefc": int(d.nefc),
        "solver_niter": int(d.solver_niter[0]),
        "efc_type": il(d.efc_type),
        "efc_id": il(d.efc_id),
        "efc_J": fl(d.efc_J),
        "efc_pos": fl(d.efc_pos),
        "efc_margin": fl(d.efc_margin),
        "efc_vel": fl(d.efc_vel),
        "efc_diagA": fl(d.efc_diagA),
        "efc_R": fl(d.efc_R),
        "efc_D": fl(d.efc_D),
        "efc_aref": fl(d.efc_aref),
        "efc_force": fl(d.efc_force),
    }
    for i in range(d.ncon):
        c = d.contact[i]
        s["contacts"].append({
            "geom1": int(c.geom[0]), "geom2": int(c.geom[1]),
            "pos": fl(c.pos), "frame": fl(c.frame), "dist": float(c.dist),
            "friction": fl(c.friction), "dim": int(c.dim),
            "includemargin": float(c.includemargin),
            "solref": fl(c.solref), "solimp": fl(c.solimp),
            "efc_address": int(c.efc_address),
        })
    mujoco.mj_rnePostConstraint(m, d)
    s["cfrc_ext"] = fl(d.cfrc_ext)
    return s


def gen_states(m, robot):
    rng = np.random.default_rng(SEED[robot])
    d = mujoco.MjData(m)
    states = []
    for idx in range(N_STATES):
        qpos, qvel, ctrl = make_state(m, d, rng, robot, idx)
        states.append(record_state(m, d, qpos, qvel, ctrl))
    return states


def trajectory_steps():
    """Env steps recorded (1-based counts of env steps taken): every step to 20, then every 20th."""
    return list(range(1, 21)) + list(range(40, TRAJ_STEPS + 1, 20))


def gen_trajectories(m, robot, frame_skip):
    rng = np.random.default_rng(SEED[robot] + 1)
    seqs = [np.zeros((TRAJ_STEPS, m.nu)), actions(rng, (TRAJ_STEPS, m.nu)),
            actions(rng, (TRAJ_STEPS, m.nu))]
    # The perturbed start: qpos0 shifted by up to 0.05 (the free joint's quaternion by a small
    # fixed rotation instead), qvel drawn with scale 0.1.
    pq = m.qpos0.copy()
    pv = rng.normal(0.0, 0.1, m.nv)
    shift = rng.uniform(-0.05, 0.05, m.nq)
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            pq[a:a + 3] += shift[a:a + 3]
            q = quat_mul(axis_angle([0.3, -0.5, 0.8], 0.1), pq[a + 3:a + 7])
            pq[a + 3:a + 7] = q / np.linalg.norm(q)
        else:
            pq[a] += shift[a]
    runs = [(0, m.qpos0.copy(), np.zeros(m.nv)), (1, m.qpos0.copy(), np.zeros(m.nv)),
            (2, m.qpos0.copy(), np.zeros(m.nv)), (1, pq, pv)]
    steps = trajectory_steps()
    keep = set(steps)
    d = mujoco.MjData(m)
    out = []
    for seq, q0, v0 in runs:
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q0
        d.qvel[:] = v0
        rec = {"sequence": seq, "start_qpos": fl(q0), "start_qvel": fl(v0),
               "qpos": [], "qvel": [], "ncon": []}
        for t in range(1, TRAJ_STEPS + 1):
            d.ctrl[:] = seqs[seq][t - 1]
            for _ in range(frame_skip):
                mujoco.mj_step(m, d)
            if t in keep:
                rec["qpos"].append(fl(d.qpos))
                rec["qvel"].append(fl(d.qvel))
                rec["ncon"].append(int(d.ncon))
        out.append(rec)
    return {"steps": steps, "frame_skip": frame_skip,
            "action_sequences": [[fl(a) for a in seq] for seq in seqs], "runs": out}


# The info terms recorded (each where the env reports it).
INFO_KEYS = ("reward_forward", "reward_ctrl", "reward_contact", "reward_survive",
             "x_position", "y_position")


def actions(rng, shape):
    """Uniform in [-1, 1], rounded to 3 decimals: exact float64 values that print short."""
    return np.round(rng.uniform(-1.0, 1.0, shape), 3)


def run_env(env, rng, n):
    """Up to n steps of env with seeded actions, stopping after a terminal step."""
    nu = env.unwrapped.model.nu
    seq = {"action": [], "obs": [], "reward": [], "terminated": []}
    for key in INFO_KEYS:
        seq[key] = []
    seq["terminated_at"] = None
    for t in range(n):
        a = actions(rng, nu)
        obs, rew, term, trunc, info = env.step(a)
        assert not trunc
        seq["action"].append(fl(a))
        seq["obs"].append(fl(obs))
        seq["reward"].append(float(rew))
        seq["terminated"].append(bool(term))
        for key in INFO_KEYS:
            if key in info:
                seq[key].append(float(info[key]))
        if term:
            seq["terminated_at"] = t
            break
    for key in INFO_KEYS:
        if not seq[key]:
            del seq[key]
    return seq


def ant_fallen_state(m):
    """The ant fallen over: rolled 90 degrees about its x axis, hips and ankles at the low ends
    of their ranges, dropped from 1 cm above the floor with zero control; after 2 s it lies upside
    down on its third leg (a side pose is no rest state for it: it rolls over)."""
    d = mujoco.MjData(m)
    q = m.qpos0.copy()
    q[3:7] = axis_angle([1, 0, 0], math.pi / 2)
    for j in range(1, m.njnt):
        q[m.jnt_qposadr[j]] = m.jnt_range[j][0]
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    q[2] += 0.01 - lowest_point(m, d)
    d.qpos[:] = q
    for _ in range(200):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert d.ncon > 0
    return d.qpos.copy(), d.qvel.copy()


def gen_env(robot, gym_id, kwargs, m):
    """Episodes from reset(seed=0), reset(seed=1), ... until ENV_STEPS steps are recorded (one
    episode unless the env terminates), and for the ant a run from a fallen state."""
    env = gymnasium.make(gym_id, **kwargs)
    u = env.unwrapped
    rng = np.random.default_rng(SEED[robot] + 2)
    out = {"id": gym_id, "kwargs": kwargs, "episodes": []}
    left = ENV_STEPS[robot]
    seed = 0
    while left > 0:
        obs0, _ = env.reset(seed=seed)
        ep = {"reset_seed": seed, "reset_qpos": fl(u.data.qpos), "reset_qvel": fl(u.data.qvel),
              "reset_obs": fl(obs0)}
        ep.update(run_env(env, rng, left))
        left -= len(ep["action"])
        out["episodes"].append(ep)
        seed += 1
    if robot == "ant":
        qpos, qvel = ant_fallen_state(m)
        env.reset(seed=seed)
        u.set_state(qpos, qvel)
        fallen = {"start_qpos": fl(u.data.qpos), "start_qvel": fl(u.data.qvel),
                  "start_obs": fl(u._get_obs())}
        fallen.update(run_env(env, np.random.default_rng(SEED[robot] + 3), ANT_FALLEN_STEPS))
        out["fallen"] = fallen
    env.close()
    return out


def dump(robot):
    xml, frame_skip, gym_id, kwargs = ROBOTS[robot]
    m = load(xml)
    out = {
        "mujoco_version": mujoco.__version__,
        "gymnasium_version": gymnasium.__version__,
        "robot": robot,
        "nq": int(m.nq), "nv": int(m.nv), "nu": int(m.nu), "nbody": int(m.nbody),
        "ngeom": int(m.ngeom), "timestep": float(m.opt.timestep), "frame_skip": frame_skip,
        "states": gen_states(m, robot),
        "trajectories": gen_trajectories(m, robot, frame_skip),
        "env": gen_env(robot, gym_id, kwargs, m),
    }
    return out


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.normpath(os.path.join(here, "..", "tests", "fixtures", "sim"))
    os.makedirs(root, exist_ok=True)
    for robot in ROBOTS:
        out = dump(robot)
        path = os.path.join(root, f"{robot}.json")
        with open(path, "w") as f:
            json.dump(out, f, separators=(",", ":"))
            f.write("\n")
        print(f"wrote {path} ({os.path.getsize(path)} bytes)")


if __name__ == "__main__":
    sys.exit(main())
