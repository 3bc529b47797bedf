#!/usr/bin/env bash
# Where do the fitter, its page's serving and its viewers spend the CPU?
# One run as scripts/bench_view.sh does it (afmfit serve with its MCAP
# log and --http, 20 viewers under SCHED_IDLE that read and acknowledge
# every frame, afmfit-replay synth:200:1000 at a fixed rate for 40 s),
# with a system-wide `perf record` (cpu-clock, 999 Hz) over 20 s of the
# steady part, then the CPU share by thread name and the serving thread's
# (`afmfit-view`) top symbols.
#
#   scripts/profile_view.sh [RATE] [VIEWERS]   # default 500 curves/s, 20
#
# Needs `perf` (Debian: apt-get install linux-perf) and root or
# kernel.perf_event_paranoid ≤ 0. BIN=DIR uses the binaries in DIR
# instead of building the release ones. Prints where perf.data is kept.
set -euo pipefail
cd "$(dirname "$0")/.."
rate="${1:-500}"
n="${2:-20}"
if [[ -z "${BIN:-}" ]]; then
    cargo build --release --workspace --quiet
    BIN="${CARGO_TARGET_DIR:-target}/release"
fi
command -v perf >/dev/null || { echo "perf not found (apt-get install linux-perf)" >&2; exit 2; }
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
port=$(free_port); hport=$(free_port)
work=$(mktemp -d /tmp/profile_view.XXXX)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work/logs"; }
trap cleanup EXIT
"$BIN/afmfit" serve --listen "tcp/127.0.0.1:$port" --log-dir "$work/logs" --http "127.0.0.1:$hport" \
    >"$work/serve.out" 2>"$work/serve.err" &
pids+=($!)
sleep 2
chrt --idle 0 node --experimental-websocket --no-warnings tests/browser/viewers.js page \
    "http://127.0.0.1:$hport/" "$n" >"$work/viewers.json" &
vpid=$!; pids+=("$vpid")
sleep 2
"$BIN/afmfit-replay" --connect "tcp/127.0.0.1:$port" synth:200:1000 --duration 40 --wait -q \
    --timeout 120 --rate "$rate" >"$work/replay.out" &
rpid=$!; pids+=("$rpid")
sleep 8
perf record -F 999 -g -a -o "$work/perf.data" -- sleep 20 2>"$work/perf.err"
wait "$rpid" || true
echo "== replay: $(tail -1 "$work/replay.out")"
kill -INT "$vpid"; wait "$vpid" || true
echo "== CPU share by thread name (% of all cores' samples, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs))"
perf report -i "$work/perf.data" --no-children --sort comm --stdio -g none 2>/dev/null | grep -v '^#' | grep . | head -20
echo "== the serving thread (afmfit-view): top symbols"
perf report -i "$work/perf.data" --no-children --comm afmfit-view --sort dso,sym --stdio -g none 2>/dev/null \
    | grep -v '^#' | grep . | head -15
echo "perf data: $work/perf.data"
