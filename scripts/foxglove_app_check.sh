#!/usr/bin/env bash
# Opens examples/foxglove/afmfit.json in the Foxglove Studio web app
# (open-source 1.48, prebuilt in @foxglove/studio-base on npm), headless,
# with a live `afmfit serve --foxglove` and then with the MCAP log that run
# wrote. Not part of `cargo test` (npm install of ~36 MB, about a minute).
#
#   scripts/foxglove_app_check.sh [OUT_DIR]     (default: a temporary folder)
#   AFMFIT=target/release/afmfit scripts/foxglove_app_check.sh
#
# Leaves OUT_DIR/live.png and OUT_DIR/log.png; exits non-zero when a panel
# of the layout shows no data or the app refuses one of its topics.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
app="$here/examples/foxglove/app"
afmfit=${AFMFIT:-$here/target/debug/afmfit}
out=${1:-$(mktemp -d)}
mkdir -p "$out"
work=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; rm -rf "$work" 2>/dev/null || true; }
trap cleanup EXIT

[ -x "$afmfit" ] || { echo "no afmfit at $afmfit (cargo build, or set AFMFIT)" >&2; exit 1; }
[ -d "$app/node_modules/@foxglove/studio-base" ] || (cd "$app" && npm ci --no-audit --no-fund)

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
zport=$(free_port); fport=$(free_port)
"$afmfit" synth --dir "$work/curves" -n 30 >/dev/null
mkdir -p "$work/instrument" "$work/log"
"$afmfit" serve --listen "tcp/127.0.0.1:$zport" --foxglove "127.0.0.1:$fport" \
  --log-dir "$work/log" >"$work/serve.out" 2>&1 &
serve=$!; pids+=("$serve")
for _ in $(seq 100); do grep -q "foxglove" "$work/serve.out" 2>/dev/null && break; sleep 0.1; done
# The layout's default ids: instrument `replay`, fitter `afmfit`.
"$afmfit" watch "$work/instrument" --connect "tcp/127.0.0.1:$zport" --instrument replay \
  --state "$work/watch-state.json" >"$work/watch.out" 2>&1 &
pids+=("$!")

echo "live: ws://127.0.0.1:$fport" >&2
(cd "$app" && node check_in_app.js --ws "ws://127.0.0.1:$fport" --shot "$out/live.png" \
  --ready-file "$work/ready" --wait-ms 12000 >"$work/live.json") &
live=$!
for _ in $(seq 600); do [ -e "$work/ready" ] && break; sleep 0.1; done
# The instrument saves a curve every 150 ms while the app watches.
for f in "$work"/curves/*.csv; do cp "$f" "$work/instrument/"; sleep 0.15; done
live_rc=0; wait "$live" || live_rc=$?
cat "$work/live.json"

kill -INT "$serve"; wait "$serve" || true
log=$(ls "$work"/log/*.mcap | head -1)
echo "log: $log" >&2
log_rc=0
(cd "$app" && node check_in_app.js --log "$log" --shot "$out/log.png" --wait-ms 4000) || log_rc=$?
echo "screenshots: $out/live.png $out/log.png" >&2
[ "$live_rc" = 0 ] && [ "$log_rc" = 0 ]
