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
skips=$(grep -E '^SKIP ' "$log" | sort -u || true)
ignored=$(grep -E '^test .* \.\.\. ignored' "$log" | sort -u || true)
echo
if [ -n "$skips" ]; then
    echo "== $(wc -l <<<"$skips") check(s) skipped, each named with its reason (they pass without checking; under CI=true they fail):"
    sed 's/^SKIP /  /' <<<"$skips"
else
    echo "== no check skipped"
fi
if [ -n "$ignored" ]; then
    echo "== $(wc -l <<<"$ignored") test(s) ignored (run them with: scripts/test.sh -- --ignored):"
    sed 's/^test /  /' <<<"$ignored"
fi
if [ "$rc" -eq 0 ]; then echo "== test suite passed"; else echo "== test suite FAILED (exit $rc)"; fi
exit "$rc"
