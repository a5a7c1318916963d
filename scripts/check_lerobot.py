#!/usr/bin/env python3
"""Check `planguard data export DIR --lerobot OUT` exports against the LeRobot v3.0 schema with
pyarrow, pandas and numpy only (no lerobot, no torch: cheap enough for CI).

Usage:  python3 scripts/check_lerobot.py OUT [--source DIR] [OUT [--source DIR] ...]
Needs:  pip install pandas pyarrow
Example:
  target/release/planguard data export target/pg-fixture/random --lerobot target/pg-lerobot
  python3 scripts/check_lerobot.py target/pg-lerobot --source target/pg-fixture/random

The schema is LeRobot's at v0.4.4 (commit 8fff0fde7c79f23a93d845d1a50e985de01f8b8a; main at
7427f318 writes the same layout): meta/info.json keys and features, data files whose columns
are exactly the features (fixed-size float32 lists, int64 indices, float32 timestamps),
meta/episodes/ columns and frame ranges, meta/tasks.parquet as a pandas index, and
meta/stats.json recomputed from the data (min, max, mean, std, count exactly or to 1e-9; the
quantiles with an independent numpy copy of LeRobot's histogram estimate, to 1e-9). With
--source, every state, command and label equals the planguard dataset's. Exits non-zero and
lists every problem found. `scripts/check_lerobot_load.py` loads exports with lerobot itself.
"""
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

INFO_KEYS = ["codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
             "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
             "data_path", "video_path", "features"]
DEFAULT_FEATURES = ["timestamp", "frame_index", "episode_index", "index", "task_index"]
STATS = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
EPISODE_COLUMNS = ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                   "dataset_from_index", "dataset_to_index"]
ARROW = {"float32": pa.float32(), "int64": pa.int64()}


def arrow_type(f):
    t = ARROW[f["dtype"]]
    return t if f["shape"] == [1] else pa.list_(pa.field("element", t), f["shape"][0])


def check_info(info, problems):
    if list(info) != INFO_KEYS:
        problems.append(f"info.json keys {list(info)} != {INFO_KEYS}")
    if info.get("codebase_version") != "v3.0":
        problems.append(f"codebase_version {info.get('codebase_version')!r}")
    if not isinstance(info.get("fps"), int):
        problems.append(f"fps {info.get('fps')!r} is not an integer")
    if info.get("splits") != {"train": f"0:{info.get('total_episodes')}"}:
        problems.append(f"splits {info.get('splits')}")
    if info.get("data_path") != "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet":
        problems.append(f"data_path {info.get('data_path')!r}")
    if info.get("video_path") is not None:
        problems.append("video_path should be null (no videos)")
    feats = info.get("features", {})
    if list(feats)[-5:] != DEFAULT_FEATURES:
        problems.append(f"features do not end with LeRobot's defaults: {list(feats)}")
    for k, f in feats.items():
        if sorted(f) != ["dtype", "names", "shape"] or f["dtype"] not in ARROW:
            problems.append(f"feature {k}: {f}")
        elif f["names"] is not None and len(f["names"]) != f["shape"][0]:
            problems.append(f"feature {k}: {len(f['names'])} names for shape {f['shape']}")
        if "/" in k:
            problems.append(f"feature {k}: LeRobot refuses '/' in feature names")


def read_data(out, info, eps, problems):
    files = sorted((out / "data").glob("*/*.parquet"))
    want = pa.schema([pa.field(k, arrow_type(f)) for k, f in info["features"].items()])
    tables, start = [], 0
    for p in files:
        t = pq.read_table(p)
        if not t.schema.remove_metadata().equals(want):
            problems.append(f"{p}: schema\n{t.schema.remove_metadata()}\n!= LeRobot's\n{want}")
            continue
        rel = p.relative_to(out).as_posix()
        listed = eps[[info["data_path"].format(chunk_index=c, file_index=f) == rel
                      for c, f in zip(eps["data/chunk_index"], eps["data/file_index"])]]
        n_listed = int(listed["length"].sum())
        if n_listed != t.num_rows or (len(listed) and int(listed["dataset_from_index"].min()) != start):
            problems.append(f"{p}: {t.num_rows} rows from index {start}; meta/episodes lists {n_listed} there")
        start += t.num_rows
        tables.append(t)
    return pa.concat_tables(tables) if tables else None


def check_frames(data, info, eps, tasks, problems):
    n = info["total_frames"]
    if data.num_rows != n:
        problems.append(f"{data.num_rows} frames in data/, info.json says {n}")
        return
    idx = data.column("index").to_numpy()
    if not np.array_equal(idx, np.arange(n)):
        problems.append("index is not 0..total_frames in file order")
    ep = data.column("episode_index").to_numpy()
    fr = data.column("frame_index").to_numpy()
    ti = data.column("task_index").to_numpy()
    ts = data.column("timestamp").to_numpy()
    for _, e in eps.iterrows():
        lo, hi = int(e["dataset_from_index"]), int(e["dataset_to_index"])
        k = int(e["episode_index"])
        if hi - lo != int(e["length"]):
            problems.append(f"episode {k}: length {e['length']} != {hi} - {lo}")
        if not (ep[lo:hi] == k).all() or not np.array_equal(fr[lo:hi], np.arange(hi - lo)):
            problems.append(f"episode {k}: episode_index/frame_index wrong in rows {lo}..{hi}")
        if not (np.diff(ts[lo:hi]) > 0).all():
            problems.append(f"episode {k}: timestamps not increasing")
        ep_tasks = {tasks[i] for i in set(ti[lo:hi].tolist())}
        if ep_tasks != set(e["tasks"]):
            problems.append(f"episode {k}: tasks {list(e['tasks'])} but frames have {ep_tasks}")
    if not np.array_equal(eps["episode_index"].to_numpy(), np.arange(len(eps))):
        problems.append("meta/episodes episode_index is not 0..N")
    if not (eps["dataset_from_index"].to_numpy()[1:] == eps["dataset_to_index"].to_numpy()[:-1]).all():
        problems.append("episode frame ranges are not contiguous")


def quantiles(x):
    """LeRobot's RunningQuantileStats estimate for one update, rewritten with numpy."""
    lo, hi = float(x.min()), float(x.max())
    edges = np.linspace(lo - 1e-10, hi + 1e-10, 5001)
    hist, _ = np.histogram(x, bins=edges)
    cum = np.cumsum(hist.astype(np.float64))
    res = {}
    for key, q in QUANTILES.items():
        target = q * len(x)
        i = int(np.searchsorted(cum, target))
        if i == 0:
            res[key] = edges[0]
        elif i >= len(cum):
            res[key] = edges[-1]
        else:
            before, inbin = cum[i - 1], cum[i] - cum[i - 1]
            res[key] = edges[i] if inbin == 0 else edges[i] + (target - before) / inbin * (edges[i + 1] - edges[i])
    return res


def episode_stats(v):
    """Per-entry statistics of one episode's values (frames x entries), in float64."""
    s = {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": v.std(0), "count": np.array([len(v)])}
    for key in QUANTILES:
        s[key] = s["mean"].copy() if len(v) < 2 else np.array([quantiles(v[:, d])[key] for d in range(v.shape[1])])
    return s


def close(a, b):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=1e-12)


def check_stats(out, data, info, eps, problems):
    written = json.loads((out / "meta" / "stats.json").read_text())
    if sorted(written) != sorted(info["features"]):
        problems.append(f"stats.json features {sorted(written)}")
        return
    for k, f in info["features"].items():
        col = data.column(k).to_pylist()
        v = np.array(col, dtype=np.float64).reshape(len(col), -1)
        per = []
        for _, e in eps.iterrows():
            lo, hi = int(e["dataset_from_index"]), int(e["dataset_to_index"])
            s = episode_stats(v[lo:hi])
            per.append(s)
            for name in STATS:
                if not close(e[f"stats/{k}/{name}"], s[name]):
                    problems.append(f"episode {e['episode_index']}: stats/{k}/{name} {list(e[f'stats/{k}/{name}'])} "
                                    f"!= recomputed {s[name].tolist()}")
        c = np.array([p["count"][0] for p in per], dtype=np.float64)[:, None]
        mean = (np.stack([p["mean"] for p in per]) * c).sum(0) / c.sum()
        var = ((np.stack([p["std"] for p in per]) ** 2 + (np.stack([p["mean"] for p in per]) - mean) ** 2) * c).sum(0) / c.sum()
        agg = {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": np.sqrt(var), "count": [len(v)]}
        for key in QUANTILES:
            agg[key] = (np.stack([p[key] for p in per]) * c).sum(0) / c.sum()
        if list(written[k]) != STATS:
            problems.append(f"stats.json {k}: keys {list(written[k])}")
        for name in STATS:
            if not close(written[k][name], agg[name]):
                problems.append(f"stats.json {k} {name} {written[k][name]} != recomputed {np.asarray(agg[name]).tolist()}")
        if f["dtype"] == "int64" and not all(isinstance(x, int) for x in written[k]["min"] + written[k]["max"]):
            problems.append(f"stats.json {k}: integer feature with non-integer min/max")


def check_source(src, data, info, eps, problems):
    src_info = json.loads((src / "meta" / "info.json").read_text())
    src_eps = pd.read_parquet(src / "meta" / "episodes.parquet").set_index("episode_index")
    for _, e in eps.iterrows():
        row = src_eps.loc[int(e["planguard.episode_index"])]
        df = pd.read_parquet(src / row["data_path"])
        lo, hi = int(e["dataset_from_index"]), int(e["dataset_to_index"])
        pairs = [("observation.state", "observation.state", np.float32),
                 ("planguard.action_label", "action_label", np.int64),
                 ("planguard.stage", "stage", np.int64), ("timestamp", "timestamp", np.float32)]
        if src_info["command_names"]:
            pairs.append(("action", "action", np.float32))
        if src_info["truth_labels"]:
            pairs.append(("planguard.truth.action_label", "truth.action_label", np.int64))
        for mine, theirs, t in pairs:
            a = np.array(data.column(mine).slice(lo, hi - lo).to_pylist(), dtype=t)
            b = np.stack(df[theirs].to_numpy()).astype(t) if df[theirs].dtype == object else df[theirs].to_numpy().astype(t)
            if a.shape != b.shape or not np.array_equal(a.view(np.uint8) if t == np.float32 else a,
                                                        b.view(np.uint8) if t == np.float32 else b):
                problems.append(f"episode {e['episode_index']} (source {e['planguard.episode_index']}): {mine} differs from the source's {theirs}")
        if e["tasks"][0] != row["task"] or e["planguard.kind"] != row["kind"]:
            problems.append(f"episode {e['episode_index']}: task/kind differ from the source")
        if json.loads(e["planguard.outcomes"]) != json.loads(row["outcomes"]):
            problems.append(f"episode {e['episode_index']}: outcomes differ from the source")


def check(out, src):
    problems = []
    info = json.loads((out / "meta" / "info.json").read_text())
    check_info(info, problems)
    eps = pd.read_parquet(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    if list(eps.columns[:7]) != EPISODE_COLUMNS:
        problems.append(f"meta/episodes columns start {list(eps.columns[:7])}")
    if len(eps) != info["total_episodes"]:
        problems.append(f"meta/episodes has {len(eps)} rows, info.json says {info['total_episodes']}")
    tasks_df = pd.read_parquet(out / "meta" / "tasks.parquet")
    tasks = list(tasks_df.index)
    if list(tasks_df.columns) != ["task_index"] or list(tasks_df["task_index"]) != list(range(len(tasks))):
        problems.append(f"tasks.parquet: columns {list(tasks_df.columns)}, index {tasks}")
    if len(tasks) != info["total_tasks"] or not all(isinstance(t, str) for t in tasks):
        problems.append(f"tasks.parquet holds {tasks}, info.json says {info['total_tasks']} tasks")
    data = read_data(out, info, eps, problems)
    if data is None or problems:
        return problems
    check_frames(data, info, eps, tasks, problems)
    check_stats(out, data, info, eps, problems)
    if src is not None:
        check_source(src, data, info, eps, problems)
    return problems


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    jobs, i = [], 0
    while i < len(argv):
        src = None
        if i + 2 < len(argv) + 1 and i + 1 < len(argv) and argv[i + 1] == "--source":
            src = Path(argv[i + 2])
            jobs.append((Path(argv[i]), src))
            i += 3
        else:
            jobs.append((Path(argv[i]), None))
            i += 1
    bad = 0
    for out, src in jobs:
        problems = check(out, src)
        for p in problems:
            print(f"problem: {out}: {p}")
        if problems:
            bad += 1
        else:
            info = json.loads((out / "meta" / "info.json").read_text())
            print(f"{out}: LeRobot v3.0 schema ok ({info['total_episodes']} episodes, {info['total_frames']} frames, "
                  f"{len(info['features'])} features){', values equal ' + str(src) + chr(39) + 's' if src else ''}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
