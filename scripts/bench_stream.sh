#!/usr/bin/env bash
# End-to-end streaming benchmark: afmfit serve (own process, MCAP log on)
# fed by afmfit-replay over zenoh on loopback with synthetic curves of a
# ~1,000-sample approach and a ~1,000-sample retract, KVM and Hertz on each.
#
#   scripts/bench_stream.sh [SECONDS]     # default 60 per run
#
# Runs: (1) as fast as the fitter takes them (at most 256 curves in
# flight), (2) a fixed 2,000 curves/s, (3) a fixed 500 curves/s for the
# latency. Each prints the replay's JSON report (loss by sequence number:
# curves_missing, fitter_seq_gaps; latency from publishing a curve's last
# segment to receiving its final fit). The fitter's peak RSS is printed last.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
cargo build --release --workspace --quiet
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
logs=$(mktemp -d)
target/release/afmfit serve \
    --listen "tcp/127.0.0.1:$port" --log-dir "$logs" >/dev/null 2>"$logs/serve.err" &
pid=$!
trap 'kill $pid 2>/dev/null || true; sleep 1; rm -rf "$logs"' EXIT
sleep 1
run() {
    echo "== $1"
    shift
    target/release/afmfit-replay --connect "tcp/127.0.0.1:$port" synth:200:1000 \
        --duration "$secs" --wait -q --timeout 120 "$@" | tail -1 || true
}
run "500 curves/s" --rate 500
run "max (window 256)" --speed max
run "2000 curves/s" --rate 2000
# Peak memory of the fitter (VmHWM), then a clean stop.
echo "fitter peak RSS $(awk '/VmHWM/ {print $2, $3}' /proc/$pid/status)"
kill -INT $pid
wait $pid || true
du -sh "$logs" | sed 's/^/log size /'
