#!/usr/bin/env bash
# The whole test suite, as the README gives it: `cargo test --release --no-fail-fast
# --workspace` (arguments are passed on), then a summary naming every
# check that was skipped and why, and every ignored test. A test that lacks
# its data prints `SKIP <test>: <reason>` (afmfit::testing::skip); with
# CI=true such a test fails instead, so under CI the summary says "none".
# The exit code is cargo's.
set -uo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
cargo test --release --workspace --no-fail-fast "$@" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
echo
bash scripts/skip_summary.sh "$log"
if [ "$rc" -eq 0 ]; then echo "== test suite passed"; else echo "== test suite FAILED (exit $rc)"; fi
exit "$rc"
