"""The Python package against the `planguard` command: the same plan, the same rows, the same
verdicts. Needs the wheel installed and a built binary (PLANGUARD_BIN, default
target/release/planguard); the fixtures learn a tiny plan with it (about 10 s)."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import planguard

ROOT = Path(__file__).resolve().parents[3]
BIN = os.environ.get("PLANGUARD_BIN", str(ROOT / "target" / "release" / "planguard"))
TASK = "assets/tasks/pick_place.toml"


def pg(*args, cwd, stdin=None):
    r = subprocess.run([BIN, *args], cwd=cwd, input=stdin, capture_output=True, text=True)
    assert r.returncode == 0, f"planguard {' '.join(args)}: {r.stderr}"
    return r.stdout


@pytest.fixture(scope="session")
def work(tmp_path_factory):
    """A tiny learned plan: 10 random executions, 3 demos, tiny models (the README's tour's
    folders, so the README's Python example runs in it; PLANGUARD_KEEP_PY_FIXTURE=DIR keeps
    it there, for CI's fresh-venv check)."""
    keep = os.environ.get("PLANGUARD_KEEP_PY_FIXTURE")
    if keep:
        d = Path(keep).resolve()
        d.mkdir(parents=True, exist_ok=False)
    else:
        d = tmp_path_factory.mktemp("pg")
    (d / "assets").symlink_to(ROOT / "assets")
    pg("collect", "--scenario", "assets/scenarios/random.toml", "--task", TASK,
       "--episodes", "10", "--seed", "0", "--out", "data/random", cwd=d)
    pg("demo", "--scenario", "assets/scenarios/ser.toml", "--task", TASK, "--count", "3",
       "--seed", "1", "--out", "data/demos", cwd=d)
    pg("learn", "--random", "data/random", "--demos", "data/demos", "--task", TASK,
       "--demos-used", "2", "--out", "plans/ours-5", "--epochs", "1", "--hidden", "8",
       "--iterations", "4", "--d-model", "8", "--window", "12", "--fine-tune-steps", "2",
       "--crops", "1", cwd=d)
    pg("data", "export", "data/random", "--episode", "0", "--out", "ep0.csv", cwd=d)
    return d


def actions_of(dataset, index):
    """(name, rows) of each labelled action of an episode, in order."""
    ep = dataset.episode(index)
    names = dataset.action_labels
    out = []
    for k, l in enumerate(ep["labels"]):
        if l < 0:
            continue
        if not out or out[-1][0] != names[l] or out[-1][2] != k:
            out.append([names[l], k, k])
        out[-1][2] = k + 1
    return [(n, ep["states"][a:b]) for n, a, b in out]


def test_the_readme_script_loads_a_plan_and_checks_a_window(work):
    plan = planguard.FailureAwarePlan.load(work / "plans" / "ours-5")
    assert plan.actions == ["move", "pick", "transport", "place"]
    states = planguard.Dataset.open(work / "data" / "random").episode(0)["states"]
    assert states.shape[1] == len(plan.features)
    success, p = plan.detector("pick").check(states[:200])
    assert isinstance(success, bool) and 0.0 <= p <= 1.0
    assert success == (p >= plan.detector("pick").threshold)


def test_detector_and_monitor_verdicts_equal_the_commands(work):
    plan = planguard.FailureAwarePlan.load(work / "plans" / "ours-5")
    ds = planguard.Dataset.open(work / "data" / "random")
    out = pg("monitor", "--plan", "plans/ours-5", "--input", "ep0.csv", "--action-column",
             "action_label", "--monitor", "online", "--confirm", "2", cwd=work)
    cli = [json.loads(l) for l in out.splitlines()]
    m = plan.monitor(online=True, confirm=2)
    py = []
    for name, rows in actions_of(ds, 0):
        m.start(name)
        for r in rows:
            a = m.push(r)
            if a is not None:
                py.append({"event": "alarm", **a})
        v = m.end()
        py.append({"event": "verdict", **v})
        # The end check alone is the Detector's check of the action's rows.
        assert plan.detector(name).check(rows) == (v["success"], v["probability"])
    assert py == cli


def test_action_model_segments_into_runs_of_its_step_labels(work):
    am = planguard.ActionModel.load(work / "plans" / "ours-5.cache" / "action_model")
    ds = planguard.Dataset.open(work / "data" / "demos")
    ep = ds.episode(ds.indices()[0])
    x = ep["states"][:, : am.input_dim]
    labels = am.label_steps(x)
    assert labels.shape == (len(x),) and labels.dtype == np.int64
    segs = am.segment(x)
    assert segs[0][1] == 0 and segs[-1][2] == len(x)
    for (l, a, b), nxt in zip(segs, segs[1:] + [None]):
        assert (labels[a:b] == l).all()
        if nxt is not None:
            assert nxt[1] == b and nxt[0] != l
    # Viterbi with a penalty of 0 is the vote; a large penalty leaves no more segments, and a
    # minimum as long as the sequence leaves one.
    assert (am.label_steps(x, decode="viterbi", switch_penalty=0.0) == labels).all()
    smooth = am.segment(x, decode="viterbi", switch_penalty=1e6)
    assert len(smooth) <= len(segs)
    assert len(am.segment(x, min_segment=len(x))) == 1
    with pytest.raises(planguard.PlanguardError, match="expected `vote` or `viterbi`"):
        am.segment(x, decode="hmm")


def test_dmp_fit_reproduces_the_demo_and_moves_to_a_new_goal():
    t = np.linspace(0.0, 2.0, 201)
    s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5  # minimum jerk, 0 -> 1
    y = np.stack([s, 0.5 - 0.3 * s], axis=1)
    d = planguard.Dmp.fit(t, y, names=["x", "y"], n_basis=20)
    assert d.names == ["x", "y"] and d.duration == pytest.approx(2.0)
    tt, yy = d.rollout()
    assert yy.shape == (len(tt), 2)
    assert np.abs(yy[-1] - y[-1]).max() < 0.01
    assert np.interp(1.0, tt, yy[:, 0]) == pytest.approx(np.interp(1.0, t, s), abs=0.02)
    tt, yy = d.rollout(start=[1.0, 1.0], goal=[2.0, 0.0], duration=3.0, dt=0.05)
    assert yy[0].tolist() == [1.0, 1.0]
    assert np.abs(yy[-1] - [2.0, 0.0]).max() < 0.02 and tt[-1] == pytest.approx(3.0)


def test_dataset_arrays_are_the_exported_values(work):
    ds = planguard.Dataset.open(work / "data" / "random")
    assert len(ds) == 10
    ep = ds.episode(0)
    header = (work / "ep0.csv").read_text().splitlines()[0].split(",")
    csv = np.genfromtxt(work / "ep0.csv", delimiter=",", skip_header=1, usecols=range(3, 3 + len(ds.state_names)))
    assert header[3 : 3 + len(ds.state_names)] == ds.state_names
    assert ep["states"].dtype == np.float32 and ep["states"].shape == csv.shape
    np.testing.assert_allclose(ep["states"], csv, rtol=1e-6, atol=1e-6)
    assert ep["meta"]["kind"] == "random" and ep["meta"]["outcomes"]


def test_episodes_frame_has_one_row_per_step(work):
    pytest.importorskip("pandas")
    ds = planguard.Dataset.open(work / "data" / "random")
    df = planguard.episodes_frame(ds)
    assert len(df) == ds.info["total_frames"]
    assert set(ds.state_names) <= set(df.columns)
    assert set(df["label"].dropna()) <= set(ds.action_labels)


def test_errors_are_planguard_errors_with_the_rust_message(work, tmp_path):
    with pytest.raises(planguard.PlanguardError, match="plan.json"):
        planguard.FailureAwarePlan.load(tmp_path / "nothing")
    plan = planguard.FailureAwarePlan.load(work / "plans" / "ours-5")
    with pytest.raises(planguard.PlanguardError, match="neither an action"):
        plan.detector("fly")
    with pytest.raises(planguard.PlanguardError, match="columns, but the plan reads"):
        plan.detector("pick").check(np.zeros((10, 3)))
    with pytest.raises(planguard.PlanguardError, match="row 1, column 0 is NaN"):
        plan.detector("pick").check(np.array([[0.0] * len(plan.features), [np.nan] * len(plan.features)]))
    m = plan.monitor()
    with pytest.raises(planguard.PlanguardError, match="no action is running"):
        m.push(np.zeros(len(plan.features)))
    with pytest.raises(planguard.PlanguardError, match="not a positive finite"):
        plan.monitor(online=True, rate_hz=0.0)


def write_official_mcap(path, dataset, ep):
    """One episode as an MCAP file written by the official ROS 2 writer (mcap_ros2), in the
    topics of assets/mcap/planguard.toml: the episode's metadata, the state and the command as
    JointState by name, the action label as a String."""
    import importlib.util

    from mcap_ros2.writer import Writer

    spec = importlib.util.spec_from_file_location("fixture", ROOT / "scripts" / "make_mcap_fixture.py")
    fixture = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fixture)
    info = dataset.info
    with open(path, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", fixture.JOINT_STATE)
        st = w.register_msgdef("std_msgs/msg/String", fixture.STRING)
        # The episode's metadata (outcomes, seed, ...), as `data export --mcap` writes it.
        w.write_message("/planguard/episode", st, {"data": json.dumps(ep["meta"])}, log_time=0, publish_time=0)
        for k in range(len(ep["timestamps"])):
            t = round(k * 1e9 / info["fps"])
            for topic, names, values in [
                ("/planguard/state", info["state_names"], ep["states"][k]),
                ("/planguard/command", info["command_names"], ep["commands"][k]),
            ]:
                msg = {"header": fixture.header(t, ""), "name": names,
                       "position": [float(v) for v in values], "velocity": [], "effort": []}
                w.write_message(topic, js, msg, log_time=t, publish_time=t)
            l = int(ep["labels"][k])
            label = dataset.action_labels[l] if l >= 0 else ""
            w.write_message("/planguard/action_label", st, {"data": label}, log_time=t, publish_time=t)
        w.finish()


def test_mcap_logs_from_the_official_writer_import_and_learn_a_plan(work, tmp_path):
    """Issue 17's "an MCAP file written by the official writer imports, and the result learns a
    plan": the fixture's random executions and demos, written by mcap_ros2's writer, imported
    with the shipped mapping, give back the same states and learn a plan."""
    pytest.importorskip("mcap_ros2.writer")
    out = {}
    for name in ["random", "demos"]:
        ds = planguard.Dataset.open(work / "data" / name)
        files = []
        for ep in ds.episodes():
            p = tmp_path / f"{name}-{ep['index']}.mcap"
            write_official_mcap(p, ds, ep)
            files += ["--mcap", str(p)]
        kind = ["--kind", "random"] if name == "random" else ["--kind", "demo", "--verdict", "success"]
        out[name] = tmp_path / f"{name}-from-mcap"
        pg("data", "import", *files, "--mapping", "assets/mcap/planguard.toml", "--fps", "50",
           *kind, "--robot", "fetch", "--out", str(out[name]), cwd=work)
        back = planguard.Dataset.open(out[name])
        assert len(back) == len(ds)
        for i, j in zip(ds.indices(), back.indices()):
            a, b = ds.episode(i), back.episode(j)
            np.testing.assert_array_equal(a["states"], b["states"])
            np.testing.assert_array_equal(a["commands"], b["commands"])
        if name == "random":
            np.testing.assert_array_equal(ds.episode(0)["labels"], back.episode(0)["labels"])
    plan_dir = tmp_path / "plan-from-mcap"
    pg("learn", "--random", str(out["random"]), "--demos", str(out["demos"]), "--task", TASK,
       "--demos-used", "2", "--out", str(plan_dir), "--epochs", "1", "--hidden", "8",
       "--iterations", "4", "--d-model", "8", "--window", "12", "--fine-tune-steps", "2",
       "--crops", "1", cwd=work)
    plan = planguard.FailureAwarePlan.load(plan_dir)
    assert plan.actions == ["move", "pick", "transport", "place"]
