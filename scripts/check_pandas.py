#!/usr/bin/env python3
"""Open planguard datasets with pandas + pyarrow, as a user's own tools would, and check shapes.

Usage:  python3 scripts/check_pandas.py DATASET_DIR [DATASET_DIR ...]
Needs:  pip install pandas pyarrow
Exits non-zero (and says why) if any dataset cannot be read or disagrees with meta/info.json.
"""
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq


def check(root: Path) -> list:
    problems = []
    info = json.loads((root / "meta" / "info.json").read_text())
    dim_s, dim_a = len(info["state_names"]), len(info["command_names"])
    n_labels = len(info["action_labels"])
    eps = pd.read_parquet(root / "meta" / "episodes.parquet")
    if len(eps) != info["total_episodes"]:
        problems.append(f"episodes.parquet has {len(eps)} rows, info.json says {info['total_episodes']}")
    if int(eps["length"].sum()) != info["total_frames"]:
        problems.append("sum of episode lengths disagrees with info.json total_frames")
    for _, row in eps.iterrows():
        outcomes = json.loads(row["outcomes"])
        json.loads(row["scenario_draw"])
        json.loads(row["extra"])
        for o in outcomes:
            if o["action"] not in info["action_labels"]:
                problems.append(f"episode {row['episode_index']}: unknown outcome action {o['action']!r}")
        path = root / row["data_path"]
        df = pd.read_parquet(path)
        where = f"{path}"
        want = ["episode_index", "frame_index", "timestamp", "observation.state", "action",
                "action_label", "stage"] + (["truth.action_label"] if info["truth_labels"] else [])
        if list(df.columns) != want:
            problems.append(f"{where}: columns {list(df.columns)} != {want}")
            continue
        if len(df) != row["length"]:
            problems.append(f"{where}: {len(df)} rows, episodes.parquet says {row['length']}")
        states = np.stack(df["observation.state"].to_numpy()) if len(df) else np.zeros((0, dim_s))
        if states.shape != (len(df), dim_s) or states.dtype != np.float32:
            problems.append(f"{where}: observation.state is {states.shape} {states.dtype}, want ({len(df)}, {dim_s}) float32")
        elif not np.isfinite(states).all():
            problems.append(f"{where}: non-finite states")
        if dim_a:
            actions = np.stack(df["action"].to_numpy())
            if actions.shape != (len(df), dim_a):
                problems.append(f"{where}: action is {actions.shape}, want ({len(df)}, {dim_a})")
        if not (df["frame_index"].to_numpy() == np.arange(len(df))).all():
            problems.append(f"{where}: frame_index is not 0..{len(df)}")
        if not (df["episode_index"] == row["episode_index"]).all():
            problems.append(f"{where}: episode_index differs from {row['episode_index']}")
        for col in ["action_label"] + (["truth.action_label"] if info["truth_labels"] else []):
            v = df[col].to_numpy()
            if ((v < -1) | (v >= n_labels)).any():
                problems.append(f"{where}: {col} outside -1..{n_labels - 1}")
        if ((df["stage"] < -1) | (df["stage"] > 2)).any():
            problems.append(f"{where}: stage outside -1..2")
    # The whole data folder as one table, the way `pd.read_parquet(dir)` users load it.
    if len(eps):
        table = pq.read_table(root / "data")
        if table.num_rows != info["total_frames"]:
            problems.append(f"{root / 'data'}: {table.num_rows} rows as one table, want {info['total_frames']}")
    print(f"{root}: {len(eps)} episodes, {int(eps['length'].sum())} frames, state {dim_s}, "
          f"action {dim_a}: {'OK' if not problems else f'{len(problems)} problems'}")
    return problems


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    bad = 0
    for arg in sys.argv[1:]:
        try:
            problems = check(Path(arg))
        except Exception as e:  # report and go on with the next dataset
            problems = [f"{type(e).__name__}: {e}"]
        for p in problems:
            print(f"  problem: {p}")
        bad += bool(problems)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
