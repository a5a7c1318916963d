#!/usr/bin/env python3
"""Choose the Action Model's decoding on validation data, then score it once on held-out data.

For each training seed, trains an Action Model on FIT (`planguard train action-model`, skipped
if the model folder already holds one), segments VAL with every decoding of a small grid
(`planguard segment --json`), and chooses, per family (the vote; Viterbi alone; minimum segment
alone; both), the setting with the best mean over seeds of (frame accuracy + edit + F1@50) / 3
on VAL (ties: the first in grid order, i.e. the smallest). Only then is TEST segmented, with the
vote and with each chosen setting, and a Markdown table of the TEST scores (mean over seeds,
with the worst and best seed) is printed; everything is also written to OUT/results.json.

  python3 scripts/decode_sweep.py --planguard target/release/planguard \\
      --fit /tmp/bm_ds/fit --val /tmp/bm_ds/val --test /tmp/bm_ds/test --out /tmp/bm_sweep

Only the standard library is needed. Same inputs and seeds, same table.
"""

import argparse
import json
import os
import subprocess
import sys

PENALTIES = "1,2,4,8,16,32,64,128,256"
MIN_SEGMENTS = "5,10,20,30,40,50"


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"error: {' '.join(cmd)} failed:\n{r.stderr}")
    return r.stdout


def decode_flags(setting):
    penalty, min_segment = setting
    flags = []
    if penalty is not None:
        flags += ["--decode", "viterbi", "--switch-penalty", str(penalty)]
    if min_segment:
        flags += ["--min-segment", str(min_segment)]
    return flags


def name(setting):
    penalty, min_segment = setting
    parts = []
    if penalty is not None:
        parts.append(f"`--decode viterbi --switch-penalty {penalty}`")
    if min_segment:
        parts.append(f"`--min-segment {min_segment}`")
    return " ".join(parts) or "vote (default)"


def scores(a, model, data, setting):
    out = run([a.planguard, "segment", "--model", model, "--data", data, "--json"] + decode_flags(setting))
    s = json.loads(out)["scores"]
    if s is None:
        sys.exit(f"error: {data} has no truth.action_label to score against")
    return {k: s[k] for k in ("frame_accuracy", "edit", "f1_50")}


def combined(s):
    return (s["frame_accuracy"] + s["edit"] + s["f1_50"]) / 3


def train(a, seed):
    model = os.path.join(a.out, f"model_seed{seed}")
    if not os.path.exists(os.path.join(model, "config.json")):
        run([a.planguard, "train", "action-model", "--data", a.fit, "--out", model, "--seed", str(seed),
             "--epochs", str(a.epochs), "--hidden", str(a.hidden)])
    return model


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--planguard", default="target/release/planguard")
    p.add_argument("--fit", required=True, help="dataset the Action Model trains on (labels visible)")
    p.add_argument("--val", required=True, help="dataset the decoding is chosen on (truth labels)")
    p.add_argument("--test", required=True, help="held-out dataset, scored once (truth labels)")
    p.add_argument("--out", required=True, help="folder for the models and results.json")
    p.add_argument("--seeds", default="0,1,2,3,4", help="training seeds (comma-separated)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--penalties", default=PENALTIES, help="--switch-penalty grid (comma-separated)")
    p.add_argument("--min-segments", default=MIN_SEGMENTS, help="--min-segment grid (comma-separated)")
    a = p.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    penalties = [float(x) if "." in x else int(x) for x in a.penalties.split(",")]
    min_segments = [int(x) for x in a.min_segments.split(",")]
    os.makedirs(a.out, exist_ok=True)
    models = [train(a, s) for s in seeds]
    families = {
        "vote": [(None, 0)],
        "viterbi": [(pen, 0) for pen in penalties],
        "min_segment": [(None, m) for m in min_segments],
        "both": [(pen, m) for pen in penalties for m in min_segments],
    }
    val = {}
    for setting in sorted({s for f in families.values() for s in f}, key=lambda s: (s[0] or 0, s[1])):
        val[setting] = [scores(a, m, a.val, setting) for m in models]
    chosen = {}
    for fam, settings in families.items():
        mean = lambda s: sum(combined(x) for x in val[s]) / len(seeds)
        best = settings[0]
        for s in settings[1:]:
            if mean(s) > mean(best):
                best = s
        chosen[fam] = (best, mean(best))
    rows = []
    print("| decoding (chosen on validation) | val score | test frame accuracy | test edit | test F1@50 |")
    print("| --- | --- | --- | --- | --- |")
    for fam, (setting, vscore) in chosen.items():
        test = [scores(a, m, a.test, setting) for m in models]
        cells = []
        for k in ("frame_accuracy", "edit", "f1_50"):
            v = [t[k] for t in test]
            cells.append(f"{sum(v) / len(v):.3f} ({min(v):.3f}-{max(v):.3f})")
        print(f"| {name(setting)} | {vscore:.3f} | " + " | ".join(cells) + " |")
        rows.append({"family": fam, "switch_penalty": setting[0], "min_segment": setting[1],
                     "val_score": vscore, "test_per_seed": dict(zip(map(str, seeds), test))})
    doc = {"seeds": seeds, "epochs": a.epochs, "hidden": a.hidden, "penalties": penalties,
           "min_segments": min_segments,
           "validation": [{"switch_penalty": s[0], "min_segment": s[1], "per_seed": v} for s, v in val.items()],
           "chosen": rows}
    tmp = os.path.join(a.out, "results.json.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1, sort_keys=True)
    os.replace(tmp, os.path.join(a.out, "results.json"))


if __name__ == "__main__":
    main()
