#!/usr/bin/env bash
# Takes a headless-Chromium screenshot of a planguard report's index.html, to look at the
# layout (and, in CI, to check that the page renders at all).
#
# usage:   scripts/screenshot_report.sh REPORT_DIR [OUT.png] [WIDTHxHEIGHT]
# example: cargo run --release -p planguard-eval --example demo_report -- /tmp/demo_report
#          scripts/screenshot_report.sh /tmp/demo_report /tmp/report.png 1200x3000
#
# Needs chromium (Debian: apt-get install -y chromium). Network features are disabled; the
# report has no external assets, so none are needed.
set -euo pipefail

if [[ $# -lt 1 || "$1" == "-h" || "$1" == "--help" ]]; then
    sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
dir=$(cd "$1" && pwd)
out=${2:-$dir/screenshot.png}
size=${3:-1200x3000}
html="$dir/index.html"
[[ -f "$html" ]] || { echo "error: $html does not exist" >&2; exit 1; }

browser=""
for b in chromium chromium-browser google-chrome; do
    if command -v "$b" >/dev/null 2>&1; then browser=$b; break; fi
done
[[ -n "$browser" ]] || { echo "error: no chromium found (apt-get install -y chromium)" >&2; exit 1; }

profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
tmp_png="$out.tmp.png"
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --hide-scrollbars --user-data-dir="$profile" --screenshot="$tmp_png" \
    --window-size="${size/x/,}" "file://$html" >/dev/null 2>&1 || true
if [[ ! -s "$tmp_png" ]]; then
    rm -f "$tmp_png"
    echo "error: chromium wrote no screenshot for $html" >&2
    exit 1
fi
mv "$tmp_png" "$out"
echo "$out"
