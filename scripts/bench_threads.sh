#!/usr/bin/env bash
# Where the streaming fitter's time goes: afmfit serve (log on unless
# EXTRA says otherwise, e.g. EXTRA="--no-log" or EXTRA="--log-compression
# none") fed by afmfit-replay synth:200:1000 as fast as it takes them for
# 15 s on the same cores; CPU seconds (utime + stime from /proc) of each
# fitter thread, by name, and of the replay process over a 10 s window in
# the middle of the run, then the run's curves/s, shed and missing.
# Needs the release binaries (cargo build --release --workspace).
#
#   [EXTRA="..."] scripts/bench_threads.sh
cd "$(dirname "$0")/.."
set -u
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
logs=$(mktemp -d)
target/release/afmfit serve --listen "tcp/127.0.0.1:$port" --log-dir "$logs" ${EXTRA:-} >/dev/null 2>"$logs/serve.err" &
pid=$!
sleep 1
source scripts/cpu_seconds.sh  # threads_cpu, proc_cpu
snap() { threads_cpu "$pid"; }
snap > /tmp/t0
target/release/afmfit-replay --connect "tcp/127.0.0.1:$port" synth:200:1000 --duration 15 --speed max --wait -q --timeout 120 > /tmp/replay.json &
rp=$!
sleep 2; snap > /tmp/t1; r1=$(proc_cpu $rp); s1=$(date +%s.%N)
sleep 10; snap > /tmp/t2; r2=$(proc_cpu $rp); s2=$(date +%s.%N)
wait $rp
echo "window $(python3 -c "print(round($s2-$s1,2))") s; replay process CPU $(python3 -c "print(round($r2-$r1,2))") s"
join /tmp/t1 /tmp/t2 | awk '{printf "%-22s %6.2f s\n", $1, $3-$2}' | sort -k2 -nr
tail -1 /tmp/replay.json | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print('curves/s', round(d['curves_per_s']), 'shed', d.get('fitter_curves_shed'), 'missing', d['curves_missing'])"
kill -INT $pid; wait $pid; rm -rf "$logs"
