#!/usr/bin/env python3
"""Loads `planguard data export DIR --lerobot OUT` exports with the real `lerobot` package and
checks what it gives back (opt-in: lerobot pulls in torch, about 3 GB with its CUDA wheels).

usage:   check_lerobot_load.py OUT [OUT ...]
install: python3 -m venv /tmp/lerobot-venv
         /tmp/lerobot-venv/bin/pip install lerobot==0.4.4
example: target/release/planguard data export data/random --lerobot /tmp/random-lerobot
         /tmp/lerobot-venv/bin/python scripts/check_lerobot_load.py /tmp/random-lerobot

For each export it opens `LeRobotDataset(repo_id, root=OUT)` offline and checks:
- the frame and episode counts, the features, every frame's `index`, `episode_index`,
  `frame_index` and task string against the Parquet files as pyarrow reads them;
- `observation.state` and `action` of every frame equal the data files' float32 values;
- `delta_timestamps` windows pad at episode boundaries exactly where the episode starts/ends;
- the per-episode stats in meta/episodes/ equal lerobot's own `compute_episode_stats` on the
  loaded frames: min, max and count exactly; mean and std equal numpy's float64 ones, and
  lerobot's (float32 sums, std from E[x^2] - E[x]^2) within the worst case of its float32
  arithmetic (n frames x float32 eps of the entry's scale; on the variance for std); quantiles
  within one histogram bin; and
  meta/stats.json equals lerobot's `aggregate_stats` of them.
Exits non-zero on the first difference. Tested with lerobot 0.4.4 (torch 2.10).
"""

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_CACHE", tempfile.mkdtemp(prefix="pg-hf-cache-"))

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

try:
    import lerobot  # noqa: E402
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats  # noqa: E402
    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
except ImportError as e:
    sys.exit(f"error: cannot import lerobot ({e}); see the install line in {__file__}'s docstring")

QUANTILES = ["q01", "q10", "q50", "q90", "q99"]


def fail(out, msg):
    sys.exit(f"error: {out}: {msg}")


def data_table(out):
    files = sorted((out / "data").glob("*/*.parquet"))
    tables = [pq.read_table(f) for f in files]
    import pyarrow as pa

    return pa.concat_tables(tables)


def check_frames(out, ds, table, info):
    if len(ds) != info["total_frames"] or ds.num_episodes != info["total_episodes"]:
        fail(out, f"lerobot sees {len(ds)} frames, {ds.num_episodes} episodes; info.json says "
                  f"{info['total_frames']}, {info['total_episodes']}")
    if list(ds.features) != list(info["features"]):
        fail(out, f"features {list(ds.features)} != info.json {list(info['features'])}")
    tasks = list(ds.meta.tasks.index)
    cols = {c: table.column(c).to_pylist() for c in ["index", "episode_index", "frame_index", "task_index"]}
    state = np.array(table.column("observation.state").to_pylist(), dtype=np.float32)
    action = (np.array(table.column("action").to_pylist(), dtype=np.float32)
              if "action" in info["features"] else None)
    for i in range(len(ds)):
        item = ds[i]
        for c, v in cols.items():
            if int(item[c]) != v[i]:
                fail(out, f"frame {i}: {c} is {int(item[c])} in lerobot, {v[i]} in the file")
        if item["task"] != tasks[cols["task_index"][i]]:
            fail(out, f"frame {i}: task {item['task']!r}")
        if not np.array_equal(item["observation.state"].numpy().reshape(-1), state[i].reshape(-1)):
            fail(out, f"frame {i}: observation.state differs")
        if action is not None and not np.array_equal(item["action"].numpy().reshape(-1), action[i].reshape(-1)):
            fail(out, f"frame {i}: action differs")
    return state


def check_windows(out, root, info):
    fps = info["fps"]
    ds = LeRobotDataset("local/planguard", root=root, delta_timestamps={"observation.state": [-1 / fps, 0.0, 1 / fps]})
    eps = ds.meta.episodes
    for e in range(ds.num_episodes):
        lo, hi = eps[e]["dataset_from_index"], eps[e]["dataset_to_index"]
        first, last = ds[lo]["observation.state_is_pad"].tolist(), ds[hi - 1]["observation.state_is_pad"].tolist()
        if first[0] is not True or first[1] or (hi - lo > 1 and first[2]):
            fail(out, f"episode {e}: the window at its first frame pads {first}")
        if last[2] is not True or last[1]:
            fail(out, f"episode {e}: the window at its last frame pads {last}")


def close(a, b, rtol, atol):
    return np.allclose(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64), rtol=rtol, atol=atol)


def check_stats(out, table, info):
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    features = {k: v for k, v in info["features"].items()}
    mine = []
    for e in eps:
        lo, hi = e["dataset_from_index"], e["dataset_to_index"]
        part = table.slice(lo, hi - lo)
        data = {}
        for k, f in features.items():
            col = part.column(k).to_pylist()
            data[k] = np.array(col, dtype=np.float32 if f["dtype"] == "float32" else np.int64)
        theirs = compute_episode_stats(data, features)
        ours = {k: {s: np.array(e[f"stats/{k}/{s}"]) for s in ["min", "max", "mean", "std", "count", *QUANTILES]}
                for k in features}
        for k in features:
            t, o = theirs[k], ours[k]
            for s in ["min", "max", "count"]:
                if not np.array_equal(np.asarray(t[s], dtype=np.float64), o[s].astype(np.float64)):
                    fail(out, f"episode {e['episode_index']}: {k} {s} {o[s]} vs lerobot {t[s]}")
            x = data[k].astype(np.float64).reshape(len(data[k]), -1)
            scale = np.abs(x).max(0)
            # Ours are exact (f64): equal to numpy's float64 mean and std.
            if not (close(o["mean"], x.mean(0), 1e-9, 1e-12) and close(o["std"], x.std(0), 1e-9, 1e-12)):
                fail(out, f"episode {e['episode_index']}: {k} mean/std differ from numpy's float64 ones")
            # lerobot's come from float32 sums down a column (numpy adds them one by one there)
            # and E[x^2] - E[x]^2: they agree within the worst case of that, n float32 eps.
            tol = len(x) * float(np.finfo(np.float32).eps)
            if not np.all(np.abs(o["mean"] - np.asarray(t["mean"], dtype=np.float64)) <= tol * scale + 1e-12):
                fail(out, f"episode {e['episode_index']}: {k} mean {o['mean']} vs lerobot {t['mean']}")
            var_t = np.asarray(t["std"], dtype=np.float64) ** 2
            if not np.all(np.abs(o["std"] ** 2 - var_t) <= tol * (x ** 2).mean(0) + 1e-12):
                fail(out, f"episode {e['episode_index']}: {k} std {o['std']} vs lerobot {t['std']}")
            width = (x.max(0) - x.min(0)) / 5000
            for s in QUANTILES:
                if not np.all(np.abs(o[s] - np.asarray(t[s], dtype=np.float64)) <= width + tol * scale + 1e-9):
                    fail(out, f"episode {e['episode_index']}: {k} {s} {o[s]} vs lerobot {t[s]}")
        mine.append({k: {s: np.atleast_1d(v) for s, v in d.items()} for k, d in ours.items()})
    agg = aggregate_stats(mine)
    written = json.loads((out / "meta/stats.json").read_text())
    for k in features:
        for s, v in agg[k].items():
            if not close(written[k][s], v, 1e-9, 1e-12):
                fail(out, f"stats.json {k} {s} {written[k][s]} vs lerobot's aggregate {v}")


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    for arg in argv:
        out = Path(arg)
        info = json.loads((out / "meta/info.json").read_text())
        ds = LeRobotDataset("local/planguard", root=out)
        table = data_table(out)
        check_frames(out, ds, table, info)
        check_windows(out, out, info)
        check_stats(out, table, info)
        print(f"{out}: lerobot {lerobot.__version__} loads {ds.num_episodes} episodes, {len(ds)} frames, "
              f"{len(ds.meta.tasks)} tasks; frames, windows and stats agree")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
