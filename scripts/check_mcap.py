#!/usr/bin/env python3
"""Checks that the OFFICIAL ROS 2 MCAP reader decodes `planguard data export --mcap` files, and
that what it decodes is the dataset: every message of every topic through
mcap_ros2.reader.read_ros2_messages, one /planguard/episode marker per episode holding its
metadata, one message per frame on every per-frame topic, /planguard/state equal to the
dataset's observation.state (bit for bit, read with pyarrow), and the typed topics (odometry,
tf, joint states, wrench) equal to the state entries they come from.

usage:   python3 scripts/check_mcap.py FILE.mcap --source DATASET_DIR [FILE.mcap --source DIR ...]
example: pip install mcap mcap-ros2-support pyarrow
         planguard data export data/random --mcap random.mcap
         python3 scripts/check_mcap.py random.mcap --source data/random
"""
import json
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from mcap_ros2.reader import read_ros2_messages


def fail(msg):
    print(f"check_mcap: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def source_states(src):
    info = json.loads((src / "meta/info.json").read_text())
    eps = pq.read_table(src / "meta/episodes.parquet").to_pylist()
    states = []
    for e in sorted(eps, key=lambda e: e["episode_index"]):
        t = pq.read_table(src / e["data_path"])
        states.append(np.array(t.column("observation.state").to_pylist(), dtype=np.float32))
    return info, eps, states


def yaw(q):
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def check(path, src):
    info, eps, want = source_states(src)
    names = info["state_names"]
    at = {n: i for i, n in enumerate(names)}
    # The prefixes the exporter picked the typed topics from (the first that has all parts).
    odom = next((n[:-2] for n in names if n.endswith("_x") and {n[:-2] + "_y", n[:-2] + "_yaw"} <= at.keys()), None)
    wrench = next((n[:-3] for n in names if n.endswith("_fx")), None)
    counts = Counter()
    markers, rows = [], defaultdict(list)
    for m in read_ros2_messages(str(path)):
        topic, msg = m.channel.topic, m.ros_msg
        counts[topic] += 1
        if m.schema.encoding != "ros2msg" or m.channel.message_encoding != "cdr":
            fail(f"{path}: {topic} is {m.schema.encoding}/{m.channel.message_encoding}")
        if topic == "/planguard/episode":
            markers.append(json.loads(msg.data))
            continue
        ep = len(markers) - 1
        if topic == "/planguard/state":
            if list(msg.name) != names:
                fail(f"{path}: /planguard/state names differ from state_names")
            rows[ep].append(np.array(msg.position, dtype=np.float64))
        elif topic == "/planguard/odom":
            s = rows[ep][-1]
            p = msg.pose.pose
            got = [p.position.x, p.position.y, yaw(p.orientation)]
            exp = [s[at[f"{odom}_x"]], s[at[f"{odom}_y"]], s[at[f"{odom}_yaw"]]]
            d = [abs(math.remainder(g - e, 2 * math.pi)) if k == 2 else abs(g - e)
                 for k, (g, e) in enumerate(zip(got, exp))]
            if max(d) > 1e-9:
                fail(f"{path}: episode {ep}: odometry {got} but the state says {exp}")
        elif topic == "/planguard/joint_states":
            s = rows[ep][-1]
            for j, name in enumerate(msg.name):
                for arr, suffix in ((msg.position, "pos"), (msg.velocity, "vel"), (msg.effort, "effort")):
                    if arr[j] != s[at[f"{name}_{suffix}"]]:
                        fail(f"{path}: episode {ep}: joint {name} {suffix} differs from the state")
        elif topic == "/planguard/wrench":
            s = rows[ep][-1]
            w = msg.wrench
            got = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
            if got != [s[at[f"{wrench}_{k}"]] for k in ("fx", "fy", "fz", "tx", "ty", "tz")]:
                fail(f"{path}: episode {ep}: wrench differs from the state")
    frames = sum(len(w) for w in want)
    if len(markers) != len(eps):
        fail(f"{path}: {len(markers)} episode markers for {len(eps)} episodes")
    for topic, n in counts.items():
        if topic != "/planguard/episode" and n != frames:
            fail(f"{path}: {topic} has {n} messages for {frames} frames")
    for e, (mk, w) in enumerate(zip(markers, want)):
        got = np.array(rows[e], dtype=np.float64).astype(np.float32)
        if mk["length"] != len(w) or got.shape != w.shape or not np.array_equal(
                got.view(np.uint32), w.view(np.uint32)):
            fail(f"{path}: episode {e}: /planguard/state is not the dataset's observation.state")
    print(f"check_mcap: {path}: {sum(counts.values())} messages on {len(counts)} topics decoded by "
          f"mcap_ros2; {len(markers)} episodes, {frames} frames equal to {src}")


def main(argv):
    if len(argv) < 3 or argv[0] in ("-h", "--help") or len(argv) % 3:
        print(__doc__)
        sys.exit(0 if argv[:1] in (["-h"], ["--help"]) else 2)
    for i in range(0, len(argv), 3):
        if argv[i + 1] != "--source":
            fail(f"expected --source after {argv[i]}")
        check(Path(argv[i]), Path(argv[i + 2]))


if __name__ == "__main__":
    main(sys.argv[1:])
