#!/usr/bin/env bash
# The replay viewer with the rerun SDK: builds and tests planguard-replay with the `rerun`
# feature, then checks the recordings the tests wrote with rerun's own `rerun rrd verify`.
# About 12 minutes on 2 cores the first time (docs/replay.md). Run from the repository root;
# uses the venv target/ci-venv (made here when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x target/ci-venv/bin/pip ] || python3 -m venv target/ci-venv
rm -rf target/pg-replay
PLANGUARD_REPLAY_KEEP="$PWD/target/pg-replay" cargo test --release -p planguard-replay --features rerun
target/ci-venv/bin/pip install --quiet --disable-pip-version-check "rerun-sdk==0.36.*"
target/ci-venv/bin/rerun analytics disable >/dev/null 2>&1 || true
target/ci-venv/bin/rerun rrd verify target/pg-replay/*.rrd

