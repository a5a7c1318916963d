#!/usr/bin/env bash
# Runs the README's tour (the sh block under "## A tour, step by step") line by line, with
# small counts, so the README's examples are tested: a renamed flag, a missing asset, a file a
# later step cannot read, or a number the README quotes that the tool no longer prints fails.
#
# usage:   scripts/tour_smoke.sh [PLANGUARD_BINARY]
# example: cargo build --release -p planguard-cli && scripts/tour_smoke.sh
#
# Each README line runs as written, in a scratch folder (with assets/ linked in), after these
# substitutions: `pg=...` points at the binary; --episodes N -> 10 (a 1-epoch Action Model on 3 random-world
# executions cuts the demos too poorly for the controllers), --count N -> 3, --runs N -> 2,
# --demos-used N -> 2; `learn` gets tiny model flags; `teleop` (interactive) runs under a
# pseudo-terminal and is quit with q (it must say it saved nothing). After each command, every
# --out/--map/--rrd/--lerobot path it names must exist, and every decimal number in the line's
# trailing comment must appear in its output. A line whose comment says `--features NAME` needs a binary
# built with that feature: with one without it, the command must fail saying it was built
# without NAME (its arguments are still parsed and checked), and counts as skipped; set
# TOUR_REQUIRE_FEATURES=1 to fail instead. About 10 s in release on 2 cores.
set -euo pipefail

if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
    awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"
    exit 0
fi
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${1:-$root/target/release/planguard}
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
[[ -x "$bin" ]] || { echo "error: $bin is not an executable (cargo build --release -p planguard-cli)" >&2; exit 1; }
readme="$root/README.md"

# The tour block: the first ```sh fence after the heading, up to its closing fence.
tour=$(awk '/^## A tour, step by step/{h=1} h&&/^```sh/{f=1;next} f&&/^```/{exit} f' "$readme")
n_cmds=$(grep -c '^\$pg ' <<<"$tour" || true)
if [[ "$n_cmds" -lt 5 ]]; then
    echo "error: found $n_cmds tour commands in $readme (heading or fence moved?)" >&2
    exit 1
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ln -s "$root/assets" "$work/assets"
cd "$work"

tiny_learn="--epochs 1 --hidden 8 --iterations 4 --d-model 8 --window 12 --fine-tune-steps 2 --crops 1"
ran=0
skipped=0
while IFS= read -r line; do
    [[ -z "${line// }" || "$line" =~ ^[[:space:]]*# ]] && continue
    cmd=${line%%#*}
    comment=""
    [[ "$line" == *"#"* ]] && comment=${line#*#}
    if [[ "$cmd" =~ ^pg= ]]; then
        cmd="pg=$bin"
    fi
    cmd=$(sed -E -e 's/--episodes [0-9]+/--episodes 10/' -e 's/--count [0-9]+/--count 3/' \
        -e 's/--runs [0-9]+/--runs 2/' -e 's/--demos-used [0-9]+/--demos-used 2/' <<<"$cmd")
    if [[ "$cmd" =~ ^\$pg\ learn ]]; then
        cmd="$cmd $tiny_learn"
    fi
    echo "+ $cmd" >&2
    log="$work/.out.txt"
    t0=$(date +%s)
    if [[ "$cmd" =~ ^\$pg\ teleop ]]; then
        # Interactive: a pseudo-terminal, q after the screen is up.
        expanded=$(eval "echo $cmd")
        (sleep 3; printf 'q') | timeout 60 script -qec "$expanded" /dev/null >"$log" 2>&1 || {
            echo "error: teleop under a pseudo-terminal failed:" >&2; tail -c 2000 "$log" >&2; exit 1; }
        grep -q "nothing saved" "$log" || {
            echo "error: teleop did not say it saved nothing after q" >&2; tail -c 2000 "$log" >&2; exit 1; }
    else
        if ! eval "$cmd" >"$log" 2>&1; then
            feature=$(grep -oE -- '--features [a-z_-]+' <<<"$comment" | awk '{print $2}' || true)
            if [[ -n "$feature" && "${TOUR_REQUIRE_FEATURES:-0}" != 1 ]] \
                && grep -q "without the \`$feature\` feature" "$log"; then
                echo "  skipped: needs a binary built with --features $feature" >&2
                skipped=$((skipped + 1))
                continue
            fi
            echo "error: tour command failed: $cmd" >&2
            tail -n 40 "$log" >&2
            exit 1
        fi
    fi
    [[ "$cmd" =~ ^\$pg ]] && ran=$((ran + 1))
    # Every file or folder the command names with --out/--map/--rrd/--lerobot must now exist
    # (not teleop's: quitting saves nothing).
    if [[ ! "$cmd" =~ ^\$pg\ teleop ]]; then
        for p in $(grep -oE -- '--(out|map|rrd|lerobot) [^ ]+' <<<"$cmd" | awk '{print $2}'); do
            [[ -e "$p" ]] || { echo "error: '$cmd' did not write $p" >&2; exit 1; }
        done
    fi
    # Numbers the README quotes in the line's comment must be in the output.
    for num in $(grep -oE '[0-9]+\.[0-9]+' <<<"$comment" || true); do
        grep -q -- "$num" "$log" || {
            echo "error: the README says '$comment' but '$cmd' printed no $num:" >&2
            cat "$log" >&2; exit 1; }
    done
    echo "  ok ($(( $(date +%s) - t0 )) s)" >&2
done <<<"$tour"

if [[ $((ran + skipped)) -ne "$n_cmds" ]]; then
    echo "error: ran $ran and skipped $skipped of the $n_cmds tour commands" >&2
    exit 1
fi
echo "tour: $ran passed, 0 failed, $skipped skipped"
