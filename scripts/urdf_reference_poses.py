#!/usr/bin/env python3
"""Reference tip poses of third-party robot arms, from tools independent of planguard.

For each chain below (a URDF under assets/robots/third_party/, a base link, a tip link) it draws
a few joint configurations (all zeros clamped into the limits, then seeded uniform draws inside
the limits, rounded to 4 decimals so they can be typed on a command line), and computes the
tip's pose in the base frame with yourdfpy (which applies mimic joints itself). pybullet
computes the same poses as a cross-check (mimic joints set by hand, since pybullet ignores
them); the script stops if the two disagree by more than 1e-6 m or 1e-6 rad. The result,
with tool names, versions and the date, goes to assets/robots/third_party/reference_poses.json,
which crates/sim/tests/urdf_reference.rs and crates/cli/tests/robot_any_urdf.rs compare
planguard's forward kinematics against (those tests need no Python).

The joint values of a chain are its "inputs" in planguard's order: the chain's non-mimic
movable joints from base to tip, then the joints driving mimic joints of the chain that are not
in the chain themselves (a Panda's right finger follows panda_finger_joint1).

usage:   python3 scripts/urdf_reference_poses.py [--out FILE]
example: python3 -m venv /tmp/urdfvenv && /tmp/urdfvenv/bin/pip install yourdfpy==0.0.60 pybullet==3.2.7
         /tmp/urdfvenv/bin/python scripts/urdf_reference_poses.py
"""

import argparse
import datetime
import json
import math
import os
import platform
import re
import sys
import tempfile
from importlib.metadata import version

import numpy as np
import pybullet
import yourdfpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THIRD = "assets/robots/third_party"
SEED = 17
RANDOM_CONFIGS = 3
# (URDF under THIRD, base link or None for the root, tip link)
CHAINS = [
    ("franka_panda/panda.urdf", None, "panda_hand"),
    ("franka_panda/panda.urdf", None, "panda_grasptarget"),
    ("franka_panda/panda.urdf", None, "panda_rightfinger"),
    ("kuka_iiwa/model.urdf", None, "lbr_iiwa_link_7"),
    ("ur5/ur5.urdf", "base_link", "tool0"),
    ("xarm6/xarm6_robot.urdf", None, "link6"),
]
AGREE = 1e-6


def chain_joints(robot, base, tip):
    """The joints from base down to tip, in order."""
    parent = {j.child: j for j in robot.joints}
    out, cur = [], tip
    while cur != base:
        j = parent[cur]
        out.append(j)
        cur = j.parent
    return out[::-1]


def driver(robot, j):
    """The non-mimic joint driving j, and the folded rule value = m * driver + o."""
    by_name = {x.name: x for x in robot.joints}
    m, o = 1.0, 0.0
    while j.mimic is not None:
        a = 1.0 if j.mimic.multiplier is None else j.mimic.multiplier
        b = 0.0 if j.mimic.offset is None else j.mimic.offset
        o += m * b
        m *= a
        j = by_name[j.mimic.joint]
    return j, m, o


def inputs_of(robot, joints):
    movable = [j for j in joints if j.type != "fixed"]
    names = [j.name for j in movable if j.mimic is None]
    for j in movable:
        d, _, _ = driver(robot, j)
        if d.name not in names:
            names.append(d.name)
    return names


def limits(robot, name):
    j = next(x for x in robot.joints if x.name == name)
    if j.type == "continuous" or j.limit is None:
        return -math.pi, math.pi
    lo, hi = j.limit.lower, j.limit.upper
    # UR5's +-2 pi: draw within one turn, which covers every pose.
    return max(lo, -math.pi), min(hi, math.pi)


def configurations(robot, names, rng):
    lims = [limits(robot, n) for n in names]
    out = [[float(min(max(0.0, lo), hi)) for lo, hi in lims]]
    for _ in range(RANDOM_CONFIGS):
        out.append([round(float(rng.uniform(lo, hi)), 4) for lo, hi in lims])
    return out


def all_values(robot, names, q):
    """Every movable joint's value (mimic joints by their rule) for input values q."""
    given = dict(zip(names, q))
    vals = {}
    for j in robot.joints:
        if j.type == "fixed":
            continue
        d, m, o = driver(robot, j)
        vals[j.name] = m * given.get(d.name, 0.0) + o
    return vals


def strip_geometry(path):
    """A copy of the URDF without visual and collision elements (their meshes are not
    committed; they do not move any frame), for pybullet, which loads meshes."""
    text = open(path).read()
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)
    fd, tmp = tempfile.mkstemp(suffix=".urdf")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return tmp


def pybullet_pose(client, body, link_index, base_index, values):
    for i in range(pybullet.getNumJoints(body, physicsClientId=client)):
        name = pybullet.getJointInfo(body, i, physicsClientId=client)[1].decode()
        if name in values:
            pybullet.resetJointState(body, i, values[name], physicsClientId=client)

    def frame(index):
        if index < 0:
            # The root link's URDF frame is where the body was loaded (the origin).
            return np.eye(4)
        s = pybullet.getLinkState(body, index, computeForwardKinematics=True, physicsClientId=client)
        t = np.eye(4)
        t[:3, :3] = np.array(pybullet.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        t[:3, 3] = s[4]
        return t

    return np.linalg.inv(frame(base_index)) @ frame(link_index)


def rotation_angle(a, b):
    r = a.T @ b
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(np.linalg.norm(v) / 2.0, (np.trace(r) - 1.0) / 2.0)


def quaternion_xyzw(r):
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(r).as_quat()
    return (q if q[3] >= 0 else -q).tolist()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, THIRD, "reference_poses.json"))
    args = ap.parse_args()
    rng = np.random.default_rng(SEED)
    client = pybullet.connect(pybullet.DIRECT)
    chains = []
    worst = [0.0, 0.0]
    for rel, base, tip in CHAINS:
        path = os.path.join(ROOT, THIRD, rel)
        urdf = yourdfpy.URDF.load(
            path, build_collision_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
        robot = urdf.robot
        base = base or urdf.base_link
        joints = chain_joints(robot, base, tip)
        names = inputs_of(robot, joints)
        stripped = strip_geometry(path)
        body = pybullet.loadURDF(stripped, useFixedBase=True, physicsClientId=client)
        os.unlink(stripped)
        index = {urdf.base_link: -1}
        for i in range(pybullet.getNumJoints(body, physicsClientId=client)):
            index[pybullet.getJointInfo(body, i, physicsClientId=client)[12].decode()] = i
        configs = []
        for q in configurations(robot, names, rng):
            values = all_values(robot, names, q)
            urdf.update_cfg({n: values[n] for n in urdf.actuated_joint_names})
            t = urdf.get_transform(frame_to=tip, frame_from=base)
            tb = pybullet_pose(client, body, index[tip], index[base], values)
            dp = float(np.linalg.norm(t[:3, 3] - tb[:3, 3]))
            dr = rotation_angle(t[:3, :3], tb[:3, :3])
            worst = [max(worst[0], dp), max(worst[1], dr)]
            if dp > AGREE or dr > AGREE:
                sys.exit(f"error: {rel} {tip} at {q}: yourdfpy and pybullet differ by {dp} m, {dr} rad")
            configs.append(
                {
                    "joints": q,
                    "xyz": t[:3, 3].tolist(),
                    "rotation": t[:3, :3].tolist(),
                    "quaternion_xyzw": quaternion_xyzw(t[:3, :3]),
                }
            )
        pybullet.removeBody(body, physicsClientId=client)
        chains.append(
            {
                "urdf": f"{THIRD}/{rel}",
                "robot": robot.name,
                "base": base,
                "tip": tip,
                "inputs": names,
                "mimic": [j.name for j in joints if j.type != "fixed" and j.mimic is not None],
                "configurations": configs,
            }
        )
        print(f"{rel} {base} -> {tip}: {len(configs)} configurations, inputs {', '.join(names)}")
    out = {
        "about": "Tip poses (m, rotation matrix row-major, quaternion x y z w) in the base frame; "
        "made by scripts/urdf_reference_poses.py, checked by crates/sim/tests/urdf_reference.rs",
        "tool": {"name": "yourdfpy", "version": version("yourdfpy")},
        "cross_check": {
            "name": "pybullet",
            "version": version("pybullet"),
            "max_position_difference_m": worst[0],
            "max_rotation_difference_rad": worst[1],
        },
        "python": platform.python_version(),
        "numpy": version("numpy"),
        "date": datetime.date.today().isoformat(),
        "seed": SEED,
        "chains": chains,
    }
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    os.replace(tmp, args.out)
    print(f"wrote {args.out}; yourdfpy vs pybullet: at most {worst[0]:.2e} m, {worst[1]:.2e} rad")


if __name__ == "__main__":
    main()
