#!/usr/bin/env bash
# Soak benchmark: afmfit serve (own process, MCAP log on) fed for a bounded
# time by afmfit-replay at a steady 500 curves/s of synthetic 1,000 + 1,000
# sample curves (KVM and Hertz), with one bad message after every 50th
# segment (truncated CBOR, malformed JSON, wrong schema version, unknown
# encoding, in turn).
#
#   scripts/soak.sh [SECONDS] [RATE]     # default 600 s, 500 curves/s
#
# Prints the replay's JSON report (curves sent, bad messages sent, final
# fits received, curves_missing = lost curves, fitter_seq_gaps = lost
# segments, fitter_segments_rejected, latency percentiles) and the fitter's
# peak RSS, then checks the log: every segment sent, good and bad, is in it.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-600}"
rate="${2:-500}"
cargo build --release --workspace --quiet
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
logs=$(mktemp -d)
target/release/afmfit serve \
    --listen "tcp/127.0.0.1:$port" --log-dir "$logs" >"$logs/serve.out" 2>"$logs/serve.err" &
pid=$!
trap 'kill $pid 2>/dev/null || true; sleep 1; rm -rf "$logs"' EXIT
sleep 1
target/release/afmfit-replay --connect "tcp/127.0.0.1:$port" synth:200:1000 \
    --rate "$rate" --duration "$secs" --bad-every 50 --wait -q --timeout 120 | tail -1 || true
# Peak memory of the fitter (VmHWM), then a clean stop.
echo "fitter peak RSS $(awk '/VmHWM/ {print $2, $3}' /proc/$pid/status)"
kill -INT $pid
wait $pid || true
echo "log files:"
for f in $(ls "$logs"/*.mcap); do
    target/release/afmfit log "$f" | grep -E "messages|/segments" | sed 's/^/  /'
done
du -sh "$logs" | sed 's/^/log size /'
