#!/usr/bin/env python3
"""Writes assets/models/{cheetah,hopper,ant}.json: Gymnasium's v5 robot models as MuJoCo compiles
them, in swarmrl's own model format (read by `swarmrl::sim::Model::from_json`).

The values are MuJoCo's compiled ones (body frames, inertias computed from the geoms, the
constraint weights `body_invweight0`/`dof_invweight0` that MuJoCo derives at qpos0), so the native
physics starts from exactly the numbers MuJoCo simulates. Needs the `mujoco` and `gymnasium` pip
packages (benches/peers/setup.sh builds a venv with both):

    python3 scripts/gen_robot_models.py
"""
import json
import os
import sys

import mujoco
import gymnasium

ROBOTS = {
    # name: (xml file, frame skip, Gymnasium id)
    "cheetah": ("half_cheetah.xml", 5, "HalfCheetah-v5"),
    "hopper": ("hopper.xml", 4, "Hopper-v5"),
    "ant": ("ant.xml", 5, "Ant-v5"),
}
JOINT = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
GEOM = {0: "plane", 1: "hfield", 2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box"}
INTEGRATOR = {0: "euler", 1: "rk4", 2: "implicit", 3: "implicitfast"}
CONE = {0: "pyramidal", 1: "elliptic"}


def r(v):
    """Plain floats (repr round-trips f64 exactly)."""
    return [float(x) for x in v]


def dump(name, xml, frame_skip):
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", xml)
    m = mujoco.MjModel.from_xml_path(path)
    assert m.opt.disableflags == 0, "disable flags are not supported"
    assert (m.dof_frictionloss == 0).all(), "dof friction loss is not supported"
    assert m.neq == 0 and m.ntendon == 0
    assert m.opt.fricmix == 0 and m.opt.solmix == 0, "friction mixes by max, solver parameters by average"
    # eulerdamp is on unless disabled (mjDSBL_EULERDAMP is a disable flag, checked above).
    out = {
        "name": name,
        "source": f"gymnasium {gymnasium.__version__} envs/mujoco/assets/{xml}, compiled by mujoco {mujoco.__version__}",
        "option": {
            "timestep": float(m.opt.timestep),
            "frame_skip": frame_skip,
            "gravity": r(m.opt.gravity),
            "integrator": INTEGRATOR[int(m.opt.integrator)],
            "cone": CONE[int(m.opt.cone)],
            "impratio": float(m.opt.impratio),
            "iterations": int(m.opt.iterations),
            "ls_iterations": int(m.opt.ls_iterations),
            "tolerance": float(m.opt.tolerance),
        },
        "qpos0": r(m.qpos0),
        "bodies": [],
        "joints": [],
        "dofs": [],
        "geoms": [],
        "actuators": [],
    }
    for b in range(m.nbody):
        out["bodies"].append({
            "name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}",
            "parent": int(m.body_parentid[b]),
            "pos": r(m.body_pos[b]), "quat": r(m.body_quat[b]),
            "ipos": r(m.body_ipos[b]), "iquat": r(m.body_iquat[b]),
            "mass": float(m.body_mass[b]), "inertia": r(m.body_inertia[b]),
            "invweight0": r(m.body_invweight0[b]),
        })
    for j in range(m.njnt):
        out["joints"].append({
            "name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}",
            "type": JOINT[int(m.jnt_type[j])],
            "body": int(m.jnt_bodyid[j]),
            "pos": r(m.jnt_pos[j]), "axis": r(m.jnt_axis[j]),
            "limited": bool(m.jnt_limited[j]), "range": r(m.jnt_range[j]),
            "margin": float(m.jnt_margin[j]),
            "solref": r(m.jnt_solref[j]), "solimp": r(m.jnt_solimp[j]),
            "stiffness": float(m.jnt_stiffness[j]),
            "springref": r(m.qpos_spring[m.jnt_qposadr[j]:m.jnt_qposadr[j] + (7 if m.jnt_type[j] == 0 else 1)]),
        })
    for d in range(m.nv):
        out["dofs"].append({
            "armature": float(m.dof_armature[d]), "damping": float(m.dof_damping[d]),
            "invweight0": float(m.dof_invweight0[d]),
        })
    for g in range(m.ngeom):
        out["geoms"].append({
            "name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}",
            "type": GEOM[int(m.geom_type[g])], "body": int(m.geom_bodyid[g]),
            "pos": r(m.geom_pos[g]), "quat": r(m.geom_quat[g]), "size": r(m.geom_size[g]),
            "contype": int(m.geom_contype[g]), "conaffinity": int(m.geom_conaffinity[g]),
            "condim": int(m.geom_condim[g]), "priority": int(m.geom_priority[g]),
            "friction": r(m.geom_friction[g]), "margin": float(m.geom_margin[g]),
            "gap": float(m.geom_gap[g]),
            "solref": r(m.geom_solref[g]), "solimp": r(m.geom_solimp[g]),
        })
    for a in range(m.nu):
        assert m.actuator_trntype[a] == 0 and m.actuator_dyntype[a] == 0
        assert m.actuator_gaintype[a] == 0 and m.actuator_biastype[a] == 0
        out["actuators"].append({
            "joint": int(m.actuator_trnid[a][0]),
            "gear": float(m.actuator_gear[a][0]),
            "gain": float(m.actuator_gainprm[a][0]),
            "ctrllimited": bool(m.actuator_ctrllimited[a]), "ctrlrange": r(m.actuator_ctrlrange[a]),
            "forcelimited": bool(m.actuator_forcelimited[a]), "forcerange": r(m.actuator_forcerange[a]),
        })
    return out


def main():
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "assets", "models")
    os.makedirs(root, exist_ok=True)
    for name, (xml, skip, _) in ROBOTS.items():
        with open(os.path.join(root, f"{name}.json"), "w") as f:
            json.dump(dump(name, xml, skip), f, indent=1)
            f.write("\n")
        print("wrote", name)


if __name__ == "__main__":
    sys.exit(main())
