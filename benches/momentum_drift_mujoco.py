"""MuJoCo's side of the cheetah's momentum test (`momentum_drift_shrinks_with_the_substep` in
src/env/rapier/cheetah.rs): Gymnasium's half_cheetah.xml in zero gravity, contacts, springs and
damping off, every hinge started at +30 or -20 rad/s as the Rapier test does, then 1000 env
steps of 0.05 s. Only internal forces act, so the centre of mass's velocity should not change;
prints the largest change at MuJoCo's own 0.01 s step and at 1/4, 1/16 and 1/64 of it.
Run with the peer venv: `$(bash benches/peers/setup.sh)/bin/python benches/momentum_drift_mujoco.py`.
"""
import os

import gymnasium.envs.mujoco as gym_mujoco
import mujoco
import numpy as np

XML = os.path.join(os.path.dirname(gym_mujoco.__file__), "assets", "half_cheetah.xml")

for sub in (1, 4, 16, 64):
    m = mujoco.MjModel.from_xml_path(XML)
    m.opt.gravity[:] = 0
    m.geom_contype[:] = 0
    m.geom_conaffinity[:] = 0
    m.jnt_stiffness[:] = 0
    m.dof_damping[:] = 0
    m.opt.timestep = 0.01 / sub
    d = mujoco.MjData(m)
    # dofs 0-2 are the root (rootx, rootz, rooty); the hinges follow, as in the Rapier test.
    for k in range(3, m.nv):
        d.qvel[k] = 30.0 if k % 2 == 0 else -20.0

    def com_velocity():
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        return d.subtree_linvel[1].copy()

    for _ in range(sub):
        mujoco.mj_step(m, d)
    v0 = com_velocity()
    drift = 0.0
    for _ in range(1000):
        for _ in range(5 * sub):
            mujoco.mj_step(m, d)
        drift = max(drift, float(np.linalg.norm(com_velocity() - v0)))
    print(f"MuJoCo {mujoco.__version__}, step {0.01 / sub:.6f} s: largest change {drift:.4f} m/s")
