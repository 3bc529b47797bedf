#!/usr/bin/env bash
# Create (or refresh) the Python venv for tests/python/interop.py.
#
#   scripts/python_env.sh [DIR]     # DIR defaults to .venv-interop in the repo root
#
# Idempotent: an existing venv is reused and pip only installs what is missing.
# Exits non-zero on any failure.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${1:-$root/.venv-interop}"
req="$root/tests/python/requirements.txt"
python="${PYTHON:-python3}"

if ! command -v "$python" >/dev/null 2>&1; then
    echo "python_env.sh: $python not found" >&2
    exit 1
fi

if [ ! -x "$venv/bin/python" ]; then
    echo "python_env.sh: creating venv $venv" >&2
    "$python" -m venv "$venv"
fi

# Already satisfied? (pip check of the pinned set, without touching the network)
if "$venv/bin/python" - "$req" >/dev/null 2>&1 <<'PY'
import sys
from importlib.metadata import version, PackageNotFoundError
ok = True
for line in open(sys.argv[1]):
    line = line.split("#", 1)[0].strip()
    if not line:
        continue
    name, want = line.split("==")
    try:
        ok &= version(name) == want
    except PackageNotFoundError:
        ok = False
sys.exit(0 if ok else 1)
PY
then
    echo "python_env.sh: $venv up to date" >&2
    exit 0
fi

echo "python_env.sh: installing $(grep -cv '^\s*\(#\|$\)' "$req") pinned packages into $venv" >&2
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
echo "python_env.sh: done" >&2
