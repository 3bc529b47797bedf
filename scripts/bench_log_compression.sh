#!/usr/bin/env bash
# What each log compression costs (issue 14): `afmfit serve` with its log
# on, fed by `afmfit-replay synth:200:1000` on loopback at a fixed rate, once
# per `--log-compression`; prints the log's size and the CPU time of the
# log writer thread (afmfit-mcap-log, utime + stime from /proc) and of the
# whole fitter.
#
#   scripts/bench_log_compression.sh [SECONDS] [CURVES_PER_S]   # default 20 s at 1000/s
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-20}"
rate="${2:-1000}"
target="${CARGO_TARGET_DIR:-target}"
cargo build --release --workspace --quiet
tick=$(getconf CLK_TCK)
work=$(mktemp -d)
pid=
cleanup() { if [ -n "$pid" ]; then kill "$pid" 2>/dev/null || true; fi; rm -rf "$work"; }
trap cleanup EXIT
cpu_s() { # $1 = /proc/PID or /proc/PID/task/TID: utime + stime, seconds
    awk -v t="$tick" '{ sub(/^.*\) /, ""); printf "%.2f", ($12 + $13) / t }' "$1/stat"
}
echo "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores; $secs s at $rate curves/s (synth:200:1000, KVM + Hertz)"
printf '%-6s %12s %14s %14s %10s\n' compression "log MB" "writer CPU s" "fitter CPU s" "shed"
for c in none lz4 zstd; do
    port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
    "$target/release/afmfit" serve --listen "tcp/127.0.0.1:$port" --log-dir "$work/$c" \
        --log-compression "$c" >/dev/null 2>"$work/$c.err" &
    pid=$!
    sleep 1
    report=$("$target/release/afmfit-replay" --connect "tcp/127.0.0.1:$port" synth:200:1000 \
        --rate "$rate" --duration "$secs" --wait -q --timeout 120 | tail -1 || true)
    writer=""
    for t in /proc/$pid/task/*; do
        if [ "$(cat "$t/comm")" = "afmfit-mcap-log" ]; then writer=$(cpu_s "$t"); fi
    done
    total=$(cpu_s /proc/$pid)
    kill -INT "$pid"
    wait "$pid" || true
    pid=
    mb=$(du -sm "$work/$c" | cut -f1)
    shed=$(python3 -c 'import json,sys; print(json.loads(sys.argv[1]).get("fitter_curves_shed"))' "$report" 2>/dev/null || echo "?")
    printf '%-6s %12s %14s %14s %10s\n' "$c" "$mb" "$writer" "$total" "$shed"
done
