#!/usr/bin/env python3
"""DMP fit quality beside a peer: movement_primitives 0.9.1 and planguard on the same curves.

Opt-in (not run by CI). Install the peer once:

    python3 -m venv /tmp/mpvenv
    /tmp/mpvenv/bin/pip install movement_primitives==0.9.1 pytransform3d numpy
    /tmp/mpvenv/bin/python scripts/peer_dmp.py [--planguard target/release/planguard]

Both fit 10 basis functions per DoF to the same 101 samples (1 s, dt 0.01) of a minimum-jerk
curve and of a 2-D wave, roll out over the same time steps, and report each DoF's RMS error as
a fraction of its range (worst DoF). crates/dmp/tests/fit_quality.rs checks planguard's figures
without Python.
"""
import argparse
import os
import subprocess
import tempfile

import numpy as np

T = np.linspace(0.0, 1.0, 101)
CURVES = {
    "min-jerk": (10 * T**3 - 15 * T**4 + 6 * T**5)[:, None],
    "2-D wave": np.column_stack((np.cos(2.5 * np.pi * T), 0.5 + np.cos(1.5 * np.pi * T))),
}


def error(rollout, demo):
    rms = np.sqrt(np.mean((rollout - demo) ** 2, axis=0))
    return float(np.max(rms / (demo.max(0) - demo.min(0))))


def peer(demo, step):
    from movement_primitives.dmp import DMP

    dmp = DMP(n_dims=demo.shape[1], execution_time=1.0, dt=0.01, n_weights_per_dim=10)
    dmp.imitate(T, demo)
    dmp.configure(start_y=demo[0], goal_y=demo[-1])
    _, rollout = dmp.open_loop(step_function=step)
    return error(rollout[: len(T)], demo)


def planguard(binary, demo, extra, folder):
    names = [f"q{d}" for d in range(demo.shape[1])]
    csv = os.path.join(folder, "demo.csv")
    np.savetxt(csv, np.column_stack((T, demo)), delimiter=",", header="t," + ",".join(names),
               comments="", fmt="%.17g")
    model = os.path.join(folder, "dmp.json")
    out = os.path.join(folder, "rollout.csv")
    subprocess.run([binary, "dmp", "fit", "--demo", csv, "--out", model, "--basis", "10", *extra],
                   check=True, capture_output=True)
    subprocess.run([binary, "dmp", "rollout", "--dmp", model, "--dt", "0.01", "--duration", "1",
                    "--out", out], check=True, capture_output=True)
    rollout = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1:].reshape(len(T), -1)
    return error(rollout, demo)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planguard", default="target/release/planguard")
    args = ap.parse_args()
    peer_like = ["--alpha-x", str(np.log(100.0)), "--overlap", str(np.exp(-0.25))]
    rows = [
        ("planguard, least squares (default)", lambda d, f: planguard(args.planguard, d, [], f)),
        ("planguard, least squares, peer's alpha_x and widths",
         lambda d, f: planguard(args.planguard, d, peer_like, f)),
        ("planguard, locally weighted",
         lambda d, f: planguard(args.planguard, d, ["--regression", "locally-weighted"], f)),
        ("movement_primitives 0.9.1, euler", lambda d, f: peer(d, "euler")),
        ("movement_primitives 0.9.1, rk4", lambda d, f: peer(d, "rk4")),
    ]
    print("| fit, 10 basis functions | " + " | ".join(CURVES) + " |")
    print("|---|" + "---|" * len(CURVES))
    with tempfile.TemporaryDirectory() as folder:
        for name, fit in rows:
            cells = [f"{100 * fit(demo, folder):.2f}%" for demo in CURVES.values()]
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
