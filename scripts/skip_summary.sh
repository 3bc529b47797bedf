#!/usr/bin/env bash
# The summary at the end of scripts/test.sh, from the test output in LOG:
# every check that was skipped (`SKIP <test>: <reason>` lines, printed by
# afmfit::testing::skip) with its reason, and every ignored test.
#
#   scripts/skip_summary.sh LOG
set -uo pipefail
log="$1"
skips=$(grep -E '^SKIP ' "$log" | sort -u || true)
ignored=$(grep -E '^test .* \.\.\. ignored' "$log" | sort -u || true)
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
