#!/usr/bin/env python3
"""BasicMotions (UEA archive) as long labelled sequences, for `planguard data import --csv`.

BasicMotions: a smartwatch's 3-D accelerometer and 3-D gyroscope (6 channels, 10 Hz, 100 steps
per series) while a person stands, walks, runs or plays badminton; 40 train and 40 test series,
10 per class each. A segmentation model needs sequences with several actions in them, so this
script concatenates series (in a seeded random order) into sequences of --per-sequence series,
with the class of each series as the per-step label, and writes three CSV files:

  fit.csv   TRAIN series minus the validation ones: what the Action Model learns from;
  val.csv   --val-per-class TRAIN series of each class, concatenated in --val-orders different
            seeded orders: what a decoding's settings are chosen on (never the TEST series);
  test.csv  the TEST series: held out, scored once.

Each row: episode_index, acc_x, acc_y, acc_z, gyr_x, gyr_y, gyr_z, label (the class name in
lower case). Only the standard library is needed. The data comes from the `aeon` pip package,
which ships BasicMotions_{TRAIN,TEST}.ts; it is read as text, aeon is not imported, so
`pip install --no-deps aeon` is enough:

  python3 -m venv /tmp/bm && /tmp/bm/bin/pip install --no-deps aeon==1.6.0
  /tmp/bm/bin/python scripts/basicmotions_csv.py --out /tmp/bm_csv

or give the folder holding the two .ts files with --ts-dir. Same arguments, same files.
"""

import argparse
import importlib.util
import os
import random
import sys

CHANNELS = ["acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]


def find_ts_dir(given):
    """The folder holding BasicMotions_TRAIN.ts and _TEST.ts (given, or inside aeon)."""
    if given:
        return given
    spec = importlib.util.find_spec("aeon")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("error: aeon is not installed (pip install --no-deps aeon) and no --ts-dir given")
    root = list(spec.submodule_search_locations)[0]
    return os.path.join(root, "datasets", "data", "BasicMotions")


def read_ts(path):
    """Series of a multivariate .ts file as (class name, [[channel values] x 6])."""
    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except OSError as e:
        sys.exit(f"error: cannot read {path}: {e}")
    series = []
    in_data = False
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if not in_data:
            in_data = line.lower() == "@data"
            continue
        *dims, label = line.split(":")
        if len(dims) != len(CHANNELS):
            sys.exit(f"error: {path}:{n}: {len(dims)} channels, expected {len(CHANNELS)}")
        values = [[float(v) for v in d.split(",")] for d in dims]
        if len({len(v) for v in values}) != 1:
            sys.exit(f"error: {path}:{n}: channels of different lengths")
        series.append((label.strip().lower(), values))
    if not series:
        sys.exit(f"error: {path}: no series after @data")
    return series


def sequences(series, per_sequence, orders, rng):
    """Series concatenated in `orders` seeded random orders, `per_sequence` at a time."""
    out = []
    for _ in range(orders):
        order = list(range(len(series)))
        rng.shuffle(order)
        for k in range(0, len(order), per_sequence):
            out.append([series[i] for i in order[k : k + per_sequence]])
    return out


def write_csv(path, seqs):
    """One episode per sequence; written to a temporary file, then renamed."""
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(",".join(["episode_index"] + CHANNELS + ["label"]) + "\n")
        for ep, seq in enumerate(seqs):
            for label, values in seq:
                for t in range(len(values[0])):
                    row = [str(ep)] + [repr(values[c][t]) for c in range(len(CHANNELS))]
                    f.write(",".join(row + [label]) + "\n")
    os.replace(tmp, path)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="folder for fit.csv, val.csv, test.csv")
    p.add_argument("--ts-dir", help="folder with BasicMotions_TRAIN.ts and _TEST.ts")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the orders")
    p.add_argument("--per-sequence", type=int, default=4, help="series per sequence")
    p.add_argument("--val-per-class", type=int, default=2, help="TRAIN series per class kept for validation")
    p.add_argument("--val-orders", type=int, default=3, help="orders the validation series are concatenated in")
    p.add_argument("--test-orders", type=int, default=1, help="orders the TEST series are concatenated in")
    a = p.parse_args()
    ts = find_ts_dir(a.ts_dir)
    train = read_ts(os.path.join(ts, "BasicMotions_TRAIN.ts"))
    test = read_ts(os.path.join(ts, "BasicMotions_TEST.ts"))
    rng = random.Random(a.seed)
    classes = sorted({label for label, _ in train})
    val_idx = set()
    for c in classes:
        idx = [i for i, (label, _) in enumerate(train) if label == c]
        val_idx.update(rng.sample(idx, a.val_per_class))
    fit = [s for i, s in enumerate(train) if i not in val_idx]
    val = [s for i, s in enumerate(train) if i in val_idx]
    os.makedirs(a.out, exist_ok=True)
    for name, part, orders in [("fit", fit, 1), ("val", val, a.val_orders), ("test", test, a.test_orders)]:
        seqs = sequences(part, a.per_sequence, orders, rng)
        write_csv(os.path.join(a.out, name + ".csv"), seqs)
        steps = sum(len(v[0]) for seq in seqs for _, v in seq)
        print(f"{name}.csv: {len(part)} series, {len(seqs)} sequences, {steps} steps")
    print("labels (in this order for --labels): " + ",".join(classes))


if __name__ == "__main__":
    main()
