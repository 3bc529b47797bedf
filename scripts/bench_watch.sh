#!/usr/bin/env bash
# Benchmark of `afmfit watch` (scripts/bench_watch.py says what it
# measures): (a) latency from a JPK single-curve file complete on disk to
# its final fits received, p50/p99 over 500 files written at 20/s, with
# notifications and with --poll 500ms; (b) the watcher's CPU while idle
# over a folder of 100,000 existing files, both modes.
#
#   scripts/bench_watch.sh [bench_watch.py options]
#       e.g. --files 20 --idle-files 2000 --idle-seconds 3   (a quick try)
#
# Uses the release binary (AFMFIT_BIN overrides it; it is not built here:
# `cargo build --release` first) and the Python venv of the interop test
# (target/venv-interop, made by scripts/python_env.sh when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${AFMFIT_BIN:-target/release/afmfit}"
if [ ! -x "$bin" ]; then
    echo "bench_watch.sh: $bin not found (cargo build --release, or set AFMFIT_BIN)" >&2
    exit 1
fi
venv="${AFMFIT_VENV:-target/venv-interop}"
bash scripts/python_env.sh "$venv" >&2
echo "afmfit watch benchmark: $("$bin" --version), $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%Y-%m-%dT%H:%MZ)"
exec "$venv/bin/python" scripts/bench_watch.py --afmfit "$bin" "$@"
