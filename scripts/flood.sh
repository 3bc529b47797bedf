#!/usr/bin/env bash
# Overload benchmark (issue 5 item 3): measure the fitter's fitting
# capacity, then flood it at FACTOR times that for SECONDS and check that
# every raw segment is in the MCAP log, once and in order, while fits are
# shed.
#
#   scripts/flood.sh [SECONDS] [FACTOR] [-- serve options...]
#   scripts/flood.sh 60 5 -- -m kvm -m hertz_para --solver nelder-mead --workers 1
#
# (1) `afmfit-replay --speed max --wait` for 15 s (256 curves in flight, the
# fitter saturated, nothing shed) gives the capacity C in curves per second;
# (2) a fresh fitter gets `--rate FACTOR*C` for SECONDS, and the replay waits
# for a final message per curve and model (fitted, or status `shed`);
# (3) checks: segments received = sent, none dropped at the intake or by the
# log writer, and the log (read with the Python `mcap` package, not ours)
# holds every segment sent exactly once, in sequence order. Prints the
# fitter's peak RSS (VmHWM). Exit status 1 if a segment is lost.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
factor="${2:-5}"
shift $(( $# >= 2 ? 2 : $# ))
if [ "${1:-}" = "--" ]; then shift; fi
serve_opts=("$@")
curves="synth:200:1000"
cargo build --release --workspace --quiet
bash scripts/python_env.sh target/venv-interop >/dev/null
py=target/venv-interop/bin/python
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
work=$(mktemp -d)
pid=
cleanup() { if [ -n "$pid" ]; then kill "$pid" 2>/dev/null || true; fi; rm -rf "$work"; }
trap cleanup EXIT

start_fitter() { # $1 = log dir
    port=$(free_port)
    target/release/afmfit serve --listen "tcp/127.0.0.1:$port" --id flood --log-dir "$1" \
        ${serve_opts[@]+"${serve_opts[@]}"} >"$1.out" 2>"$1.err" &
    pid=$!
    sleep 1
}
stop_fitter() {
    kill -INT "$pid"
    wait "$pid" || true
    pid=
}

echo "serve options: ${serve_opts[*]:-(defaults)}"
start_fitter "$work/capacity"
target/release/afmfit-replay --connect "tcp/127.0.0.1:$port" "$curves" --speed max --duration 15 \
    --wait -q --timeout 300 | tail -1 >"$work/capacity.json"
stop_fitter
capacity=$(python3 -c '
import json, sys
r = json.load(open(sys.argv[1]))
print(round((r["finals_received"] - r["fits_not_ok"]) / r["models"] / r["total_s"], 1))' "$work/capacity.json")
rate=$(python3 -c "print(round($capacity * $factor, 1))")
echo "fitting capacity: $capacity curves/s; flooding at $rate curves/s (${factor}x) for $secs s"

start_fitter "$work/flood"
target/release/afmfit-replay --connect "tcp/127.0.0.1:$port" "$curves" --rate "$rate" \
    --duration "$secs" --wait -q --timeout 600 | tail -1 >"$work/flood.json" || true
rss=$(awk '/VmHWM/ {print $2, $3}' /proc/$pid/status)
stop_fitter
echo "fitter peak RSS $rss"
cat "$work/flood.json"
"$py" - "$work/flood.json" "$work/flood" <<'PY'
import glob, json, sys
import cbor2
from mcap.reader import make_reader
rep = json.load(open(sys.argv[1]))
seqs = []
for path in sorted(glob.glob(sys.argv[2] + "/*.mcap")):
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic.endswith("/segments"):
                seqs.append(cbor2.loads(message.data)["seq"])
sent = rep["segments_sent"]
in_order = seqs == list(range(len(seqs)))
print(f"log: {len(seqs)} segments of {sent} sent; once each and in sequence order: {in_order}")
print(f"fitter: received {rep.get('fitter_segments_received')}, dropped at intake {rep.get('fitter_segments_dropped')}, "
      f"log messages dropped {rep.get('fitter_log_messages_dropped')}, log errors {rep.get('fitter_log_errors')}, "
      f"curves shed {rep.get('fitter_curves_shed')} of {rep['curves_sent']}, fits fitted "
      f"{rep['finals_received'] - rep['fits_not_ok']} of {rep['finals_expected']}, curves without a final {rep['curves_missing']}")
lost = sent - len(seqs)
print("RESULT: " + ("zero raw segments lost" if lost == 0 and in_order else f"{lost} raw segments lost"))
sys.exit(0 if lost == 0 and in_order else 1)
PY
