#!/usr/bin/env python3
"""Prints where each robot comes to rest in MuJoCo: dropped from its reference pose (qpos0, at
rest) with zero control for 4 s, the centre of mass height of its tree (`subtree_com[1]`).
tests/sim_physics.rs compares the native physics with these numbers. Needs `mujoco` and
`gymnasium` (benches/peers/setup.sh).
"""
import mujoco, gymnasium, os, numpy as np
for x,name in [('half_cheetah.xml','cheetah'),('hopper.xml','hopper'),('ant.xml','ant')]:
    m=mujoco.MjModel.from_xml_path(os.path.join(os.path.dirname(gymnasium.__file__),'envs/mujoco/assets',x)); d=mujoco.MjData(m)
    d.qpos[:]=m.qpos0

    for _ in range(int(4.0/m.opt.timestep)): mujoco.mj_step(m,d)
    mujoco.mj_forward(m,d)
    print(name, 'qpos', repr(list(np.round(d.qpos,6))), 'maxvel', np.abs(d.qvel).max(), 'subtree_com z', d.subtree_com[1][2])
