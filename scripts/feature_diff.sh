#!/usr/bin/env bash
# Which features the test-only dependencies add to crates the binary uses
# (each one makes `cargo test --release` rebuild what `cargo run --release`
# built). Prints nothing when the two builds share every artifact's
# features. Uses cargo tree only (no build).
set -euo pipefail
cd "$(dirname "$0")/.."
normal=$(mktemp); dev=$(mktemp)
cargo tree --workspace -e normal,build -f '{p} {f}' --prefix none --no-dedupe | sort -u >"$normal"
cargo tree --workspace -e normal,build,dev -f '{p} {f}' --prefix none --no-dedupe | sort -u >"$dev"
python3 - "$normal" "$dev" <<'PY'
import sys
def load(path):
    d = {}
    for line in open(path):
        parts = line.split()
        if len(parts) < 2:
            continue
        key = parts[0] + " " + parts[1]
        feats = parts[2] if len(parts) > 2 and not parts[2].startswith("(") else ""
        d.setdefault(key, set()).update(f for f in feats.split(",") if f)
    return d
normal, dev = load(sys.argv[1]), load(sys.argv[2])
for k in sorted(normal):
    extra = dev.get(k, set()) - normal[k]
    if extra:
        print(k, "tests add", ",".join(sorted(extra)))
PY
rm -f "$normal" "$dev"
