#!/usr/bin/env python3
"""Times planguard's net shapes in PyTorch and puts them beside `planguard bench` (issue 15).

The same three operations `planguard bench --only bilstm,transformer,check` measures, with the
same shapes, in PyTorch on the CPU:

* a BiLSTM training step (forward, backward, Adam): batch 32 x 40 steps x 24 features, one
  bidirectional layer of hidden 64, the time-mean of both directions, a linear head to 5 classes;
* a transformer training step: the same batch, a linear embedding to d_model 64 plus a learned
  positional encoding, 2 pre-norm layers (4 heads, ff 128, GELU), a final layer norm, the
  time-mean and a linear head to 2 classes;
* one check of one window by that transformer (no gradient), and of 32 windows.

Each is the median wall time over repeats after warm-ups, on 1 thread and on 2
(`torch.set_num_threads`), like planguard's. With `--planguard BIN` it also runs
`BIN bench --json --only bilstm,transformer,check` in the same sitting and prints the ratio
(PyTorch time / planguard time: above 1, planguard is faster).

Opt-in, not part of CI. Install (a CPU build of PyTorch; about 200 MB from the PyTorch index,
or the larger PyPI wheel with `--no-deps`):

    python3 -m venv /tmp/torch-venv
    /tmp/torch-venv/bin/pip install numpy torch --index-url https://download.pytorch.org/whl/cpu
    # or: /tmp/torch-venv/bin/pip install --no-deps torch && \\
    #     /tmp/torch-venv/bin/pip install numpy filelock typing_extensions sympy networkx jinja2 fsspec
    cargo build --release -p planguard-cli
    /tmp/torch-venv/bin/python scripts/peer_torch.py --planguard target/release/planguard [--json]
"""

import argparse
import json
import statistics
import subprocess
import sys
import time

try:
    import torch
    from torch import nn
except ImportError:  # pragma: no cover - the docstring says how to install it
    sys.exit("peer_torch.py needs PyTorch: see the install lines at the top of this script")

B, S, F = 32, 40, 24


class BiLstm(nn.Module):
    def __init__(self):
        super().__init__()
        self.lstm = nn.LSTM(F, 64, batch_first=True, bidirectional=True)
        self.head = nn.Linear(128, 5)

    def forward(self, x):
        out, _ = self.lstm(x)
        return self.head(out.mean(dim=1))


class Layer(nn.Module):
    def __init__(self, d=64, heads=4, ff=128):
        super().__init__()
        self.n1 = nn.LayerNorm(d)
        self.att = nn.MultiheadAttention(d, heads, batch_first=True)
        self.n2 = nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Linear(ff, d))

    def forward(self, h):
        a = self.n1(h)
        h = h + self.att(a, a, a, need_weights=False)[0]
        return h + self.ff(self.n2(h))


class Transformer(nn.Module):
    def __init__(self, d=64):
        super().__init__()
        self.embed = nn.Linear(F, d)
        self.pos = nn.Parameter(torch.zeros(S, d))
        self.layers = nn.ModuleList([Layer(d) for _ in range(2)])
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, 2)

    def forward(self, x):
        h = self.embed(x) + self.pos
        for layer in self.layers:
            h = layer(h)
        return self.head(self.norm(h).mean(dim=1))


def median_ms(f, reps, warmup=3):
    for _ in range(warmup):
        f()
    walls = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        walls.append((time.perf_counter() - t) * 1e3)
    return statistics.median(walls)


def train_step(model, classes):
    torch.manual_seed(0)
    x = torch.randn(B, S, F)
    y = torch.arange(B) % classes
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss = nn.CrossEntropyLoss()

    def step():
        opt.zero_grad(set_to_none=True)
        loss(model(x), y).backward()
        opt.step()

    return step


def torch_items(reps):
    out = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        out.append(("bilstm-train-step", threads,
                    median_ms(train_step(BiLstm(), 5), reps)))
        out.append(("transformer-train-step", threads,
                    median_ms(train_step(Transformer(), 2), reps)))
    torch.set_num_threads(1)
    model = Transformer().eval()
    one, many = torch.randn(1, S, F), torch.randn(B, S, F)

    def check(x):
        with torch.inference_mode():
            torch.softmax(model(x), dim=-1)

    out.append(("detector-check", 1, median_ms(lambda: check(one), reps * 20, 20)))
    out.append(("detector-check-32", 1, median_ms(lambda: check(many), reps)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--planguard", help="a planguard binary to time in the same sitting")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    peer = torch_items(a.reps)
    ours = {}
    if a.planguard:
        r = subprocess.run(
            [a.planguard, "bench", "--json", "--only", "bilstm,transformer,check",
             "--threads", "2", "--reps", str(a.reps)],
            check=True, capture_output=True, text=True)
        for i in json.loads(r.stdout)["items"]:
            ours[(i["name"], i["threads"])] = i["wall_median_ms"]
    rows = []
    for name, threads, ms in peer:
        p = ours.get((name, threads))
        rows.append({"name": name, "threads": threads, "pytorch_ms": ms,
                     "planguard_ms": p, "pytorch_over_planguard": ms / p if p else None})
    if a.json:
        print(json.dumps({"torch_version": torch.__version__, "items": rows}, indent=2))
        return
    print(f"PyTorch {torch.__version__}; medians of {a.reps} repeats (checks: {a.reps * 20})")
    print(f"{'item':<24} {'threads':>7} {'PyTorch ms':>11} {'planguard ms':>13} {'ratio':>6}")
    for r in rows:
        p = f"{r['planguard_ms']:.3f}" if r["planguard_ms"] else "-"
        q = f"{r['pytorch_over_planguard']:.2f}" if r["pytorch_over_planguard"] else "-"
        print(f"{r['name']:<24} {r['threads']:>7} {r['pytorch_ms']:>11.3f} {p:>13} {q:>6}")


if __name__ == "__main__":
    main()
