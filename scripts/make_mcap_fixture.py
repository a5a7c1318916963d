#!/usr/bin/env python3
"""Writes the MCAP fixtures of planguard's ROS 2 import tests with the OFFICIAL writers.

usage:   python3 scripts/make_mcap_fixture.py [OUT_DIR]
example: python3 -m venv /tmp/mcap-venv && /tmp/mcap-venv/bin/pip install mcap mcap-ros2-support
         /tmp/mcap-venv/bin/python scripts/make_mcap_fixture.py crates/data/tests/fixtures/mcap

Writes (deterministic: fixed times, no clock, no randomness):
  robot.mcap         2 s of a small robot, written by mcap_ros2.writer.Writer with its defaults
                     (zstd chunks): /joint_states (sensor_msgs/msg/JointState, 50 Hz, the
                     gripper on its own message every 5th tick), /odom (nav_msgs/msg/Odometry,
                     30 Hz), /wrist_wrench (geometry_msgs/msg/WrenchStamped, 100 Hz), /tf
                     (tf2_msgs/msg/TFMessage, 20 Hz, two transforms per message), /action
                     (std_msgs/msg/String, on each change) and /chatter (a String no mapping uses).
  robot.toml         the mapping `planguard data import --mcap` reads it with.
  expected.json      what the import must give at 10 Hz: every state row and label, computed here
                     with the documented rule (first tick when every mapped topic has spoken, then
                     every 1/fps up to the last mapped message; each value the last one logged at
                     or before the tick).
  cdr_samples.json   single messages as the official serializer encodes them (hex) with their
                     field values, for the CDR decoder's unit tests.
  json_encoding.mcap a /joint_states channel in JSON encoding (mcap.writer.Writer): the import
                     must refuse it (only CDR is read).
  lz4.mcap           robot.mcap's first messages in lz4 chunks: the import must name the
                     compression it does not read.
"""
import json
import math
import sys
from pathlib import Path

from mcap.writer import CompressionType, Writer as McapWriter
from mcap_ros2.writer import Writer

HEADER = """builtin_interfaces/Time stamp
string frame_id"""
TIME = """int32 sec
uint32 nanosec"""
SEP = "\n" + "=" * 80 + "\n"


def msgdef(main, deps):
    return main + "".join(f"{SEP}MSG: {name}\n{text}" for name, text in deps)


JOINT_STATE = msgdef(
    """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort""",
    [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME)],
)
VEC3 = "float64 x\nfloat64 y\nfloat64 z"
QUAT = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w"
ODOMETRY = msgdef(
    """std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist""",
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance"),
        ("geometry_msgs/Pose", "Point position\nQuaternion orientation"),
        ("geometry_msgs/Point", VEC3),
        ("geometry_msgs/Quaternion", QUAT),
        ("geometry_msgs/TwistWithCovariance", "Twist twist\nfloat64[36] covariance"),
        ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular"),
        ("geometry_msgs/Vector3", VEC3),
    ],
)
WRENCH = msgdef(
    "std_msgs/Header header\ngeometry_msgs/Wrench wrench",
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Wrench", "Vector3 force\nVector3 torque"),
        ("geometry_msgs/Vector3", VEC3),
    ],
)
TF = msgdef(
    "geometry_msgs/TransformStamped[] transforms",
    [
        ("geometry_msgs/TransformStamped",
         "std_msgs/Header header\nstring child_frame_id\nTransform transform"),
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation"),
        ("geometry_msgs/Vector3", VEC3),
        ("geometry_msgs/Quaternion", QUAT),
    ],
)
STRING = "string data"

T0 = 1_700_000_000_000_000_000  # log times start here (ns), as a real recording would
DURATION = 2_000_000_000
FPS = 10.0
LABELS = [(0, "move"), (600_000_000, "pick"), (1_250_000_000, ""), (1_500_000_000, "place")]


def stamp(t):
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def header(t, frame):
    return {"stamp": stamp(t), "frame_id": frame}


def quat_yaw(yaw):
    # A rotation about z, tilted a little about x so the yaw formula is exercised fully.
    r = 0.05
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(r / 2), math.sin(r / 2)
    return {"x": sr * cy, "y": sr * sy, "z": cr * sy, "w": cr * cy}


def yaw_of(q):
    return math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))


def jitter(i, ms):
    return ((i * 7) % 5) * ms * 100_000  # 0..0.4*ms milliseconds, deterministic


def messages():
    """Every message of robot.mcap as (log_time, topic, kind, msg), in log-time order."""
    out = []
    for i in range(0, 101):  # 50 Hz joints
        t = T0 + i * 20_000_000 + jitter(i, 2)
        s = i / 50
        if i % 5 == 4:  # the gripper publishes alone on the same topic
            js = {"header": header(t, ""), "name": ["gripper"], "position": [0.04 - 0.01 * s],
                  "velocity": [], "effort": [2.0 * s]}
        else:
            js = {"header": header(t, ""), "name": ["shoulder", "elbow"],
                  "position": [0.5 * math.sin(s), -0.25 + 0.1 * s],
                  "velocity": [0.5 * math.cos(s), 0.1], "effort": [1.5 + s, -0.75]}
        out.append((t, "/joint_states", "js", js))
    for i in range(0, 61):  # 30 Hz odometry
        t = T0 + 5_000_000 + i * 33_333_333 + jitter(i, 3)
        s = i / 30
        yaw = -3.0 + 3.5 * s  # crosses -pi: the quaternion wraps, atan2 must too
        od = {"header": header(t, "odom"), "child_frame_id": "base_link",
              "pose": {"pose": {"position": {"x": 1.0 + 0.3 * s, "y": -0.2 * s, "z": 0.0},
                                "orientation": quat_yaw(yaw)},
                       "covariance": [0.01 * k for k in range(36)]},
              "twist": {"twist": {"linear": {"x": 0.3, "y": 0.0, "z": 0.0},
                                  "angular": {"x": 0.0, "y": 0.0, "z": 3.5 / (1 + s)}},
                        "covariance": [0.0] * 36}}
        out.append((t, "/odom", "odom", od))
    for i in range(0, 201):  # 100 Hz wrench
        t = T0 + 2_000_000 + i * 10_000_000
        s = i / 100
        w = {"header": header(t, "wrist"),
             "wrench": {"force": {"x": 1.0 + s, "y": -2.0 * s, "z": 9.81 + 0.5 * math.sin(3 * s)},
                        "torque": {"x": 0.1 * s, "y": 0.0, "z": -0.05 * s}}}
        out.append((t, "/wrist_wrench", "wrench", w))
    for i in range(0, 41):  # 20 Hz tf, two transforms
        t = T0 + 40_000_000 + i * 50_000_000
        s = i / 20
        tf = {"transforms": [
            {"header": header(t, "map"), "child_frame_id": "odom",
             "transform": {"translation": {"x": 0.1 * s, "y": 0.05, "z": 0.0},
                           "rotation": quat_yaw(0.02 * s)}},
            {"header": header(t, "odom"), "child_frame_id": "camera",
             "transform": {"translation": {"x": 9.0, "y": 9.0, "z": 9.0},
                           "rotation": quat_yaw(1.0)}},
        ]}
        out.append((t, "/tf", "tf", tf))
    for t, name in LABELS:
        out.append((T0 + t + 1_000_000, "/action", "str", {"data": name}))
    for i in range(0, 10):
        out.append((T0 + i * 200_000_000 + 3, "/chatter", "str", {"data": f"hello {i}"}))
    out.sort(key=lambda m: m[0])
    return out


def write_robot(path, msgs):
    with open(path, "wb") as f:
        w = Writer(f)  # the writer's defaults: zstd chunks of 1 MiB, CRCs
        schemas = {"js": w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE),
                   "odom": w.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY),
                   "wrench": w.register_msgdef("geometry_msgs/msg/WrenchStamped", WRENCH),
                   "tf": w.register_msgdef("tf2_msgs/msg/TFMessage", TF),
                   "str": w.register_msgdef("std_msgs/msg/String", STRING)}
        for t, topic, kind, msg in msgs:
            w.write_message(topic, schemas[kind], msg, log_time=t, publish_time=t)
        w.finish()


MAPPING = """\
# The mapping of robot.mcap (written by scripts/make_mcap_fixture.py): which topic and field
# feeds each state feature, in state order. docs/dataset.md, "ROS 2 logs (MCAP)".
state = [
  { name = "shoulder_pos", topic = "/joint_states", joint = "shoulder", field = "position" },
  { name = "shoulder_vel", topic = "/joint_states", joint = "shoulder", field = "velocity" },
  { name = "elbow_effort", topic = "/joint_states", joint = "elbow", field = "effort" },
  { name = "gripper_pos", topic = "/joint_states", joint = "gripper" },
  { name = "odom_x", topic = "/odom", field = "pose.x" },
  { name = "odom_y", topic = "/odom", field = "pose.y" },
  { name = "odom_yaw", topic = "/odom", field = "pose.yaw" },
  { name = "odom_v", topic = "/odom", field = "twist.linear.x" },
  { name = "odom_omega", topic = "/odom", field = "twist.angular.z" },
  { name = "wrist_fx", topic = "/wrist_wrench", field = "force.x" },
  { name = "wrist_fz", topic = "/wrist_wrench", field = "force.z" },
  { name = "wrist_tz", topic = "/wrist_wrench", field = "torque.z" },
  { name = "odom_in_map_x", topic = "/tf", parent = "map", child = "odom", field = "x" },
  { name = "odom_in_map_yaw", topic = "/tf", parent = "map", child = "odom", field = "yaw" },
]

[label]
topic = "/action"
"""


def select(kind, msg, e):
    """The value mapping entry `e` takes from `msg`, or None (as the importer does)."""
    field = e.get("field", "position")
    if kind == "js":
        if e["joint"] not in msg["name"]:
            return None
        arr = msg[field]
        return arr[msg["name"].index(e["joint"])] if arr else None
    if kind == "odom":
        p, tw = msg["pose"]["pose"], msg["twist"]["twist"]
        return {"pose.x": p["position"]["x"], "pose.y": p["position"]["y"],
                "pose.yaw": yaw_of(p["orientation"]), "twist.linear.x": tw["linear"]["x"],
                "twist.angular.z": tw["angular"]["z"]}[field]
    if kind == "wrench":
        part, axis = field.split(".")
        return msg["wrench"][part][axis]
    if kind == "tf":
        for tr in msg["transforms"]:
            if tr["header"]["frame_id"] == e["parent"] and tr["child_frame_id"] == e["child"]:
                t = tr["transform"]
                return yaw_of(t["rotation"]) if field == "yaw" else t["translation"][field]
        return None
    raise ValueError(kind)


def expected(msgs):
    import tomllib
    mapping = tomllib.loads(MAPPING)
    series = []
    for e in mapping["state"]:
        s = [(t, v) for t, topic, kind, m in msgs if topic == e["topic"]
             for v in [select(kind, m, e)] if v is not None]
        series.append(s)
    labels = [(t, m["data"]) for t, topic, _, m in msgs if topic == "/action"]
    start = max(s[0][0] for s in series)
    end = max(s[-1][0] for s in series)
    rows, names = [], []
    k = 0
    while True:
        tick = start + round(k * 1e9 / FPS)
        if tick > end:
            break
        rows.append([[v for t, v in s if t <= tick][-1] for s in series])
        names.append(([n for t, n in labels if t <= tick] or [""])[-1])
        k += 1
    return {"fps": FPS, "state_names": [e["name"] for e in mapping["state"]],
            "start_ns": start, "states": rows, "labels": names,
            "messages": len(msgs)}


def cdr_samples(msgs):
    """One message of each type as the official serializer encodes it."""
    from mcap_ros2._dynamic import serialize_dynamic
    defs = {"js": ("sensor_msgs/msg/JointState", JOINT_STATE),
            "odom": ("nav_msgs/msg/Odometry", ODOMETRY),
            "wrench": ("geometry_msgs/msg/WrenchStamped", WRENCH),
            "tf": ("tf2_msgs/msg/TFMessage", TF), "str": ("std_msgs/msg/String", STRING)}
    out, seen = [], set()
    for _, _, kind, m in msgs:
        if kind in seen:
            continue
        seen.add(kind)
        name, text = defs[kind]
        data = serialize_dynamic(name, text)[name](m)
        out.append({"type": name, "hex": bytes(data).hex(), "msg": m})
    return out


def write_json_encoding(path):
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="", library="scripts/make_mcap_fixture.py")
        sid = w.register_schema("sensor_msgs/msg/JointState", "jsonschema", b"{}")
        cid = w.register_channel("/joint_states", "json", sid)
        for i in range(5):
            w.add_message(cid, T0 + i * 1000, json.dumps({"name": ["shoulder"]}).encode(),
                          T0 + i * 1000)
        w.finish()


def write_lz4(path, msgs):
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4)
        sch = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        for t, topic, kind, msg in msgs:
            if kind == "js":
                w.write_message(topic, sch, msg, log_time=t, publish_time=t)
        w.finish()


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "crates/data/tests/fixtures/mcap")
    out.mkdir(parents=True, exist_ok=True)
    msgs = messages()
    write_robot(out / "robot.mcap", msgs)
    (out / "robot.toml").write_text(MAPPING)
    (out / "expected.json").write_text(json.dumps(expected(msgs), indent=1) + "\n")
    (out / "cdr_samples.json").write_text(json.dumps(cdr_samples(msgs), indent=1) + "\n")
    write_json_encoding(out / "json_encoding.mcap")
    write_lz4(out / "lz4.mcap", msgs[:40])
    print(f"wrote {len(msgs)} messages to {out / 'robot.mcap'} and the other fixtures to {out}")


if __name__ == "__main__":
    main()
