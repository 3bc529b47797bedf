#!/usr/bin/env bash
# Create a Python virtual environment with the incumbent AFM tool nanite and
# the packages the reference results were produced with, for the side-by-side
# benchmark (scripts/nanite/bench_nanite.py).
#
# Usage:  scripts/nanite/setup.sh            # venv at $REPO/.venv-nanite
#         NANITE_VENV=/some/dir scripts/nanite/setup.sh
#         PYTHON=python3.11 scripts/nanite/setup.sh
#
# Idempotent: if the venv exists and already holds the pinned versions, it
# only prints them. All pins exist on PyPI (checked with `pip index versions`):
#   nanite 4.2.3, nanite-community 0.1.2 (import name nanite_community),
#   lmfit 1.3.4, afmformats 0.18.7.
# Their other dependencies (numpy, scipy, h5py, ...) are left to pip's
# resolver; the versions it chose are printed at the end.
set -euo pipefail

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$SCRIPT_DIR/../.." && pwd)"
VENV="${NANITE_VENV:-$REPO/.venv-nanite}"
PYTHON="${PYTHON:-python3}"

PINS=(
    "nanite==4.2.3"
    "nanite-community==0.1.2"
    "lmfit==1.3.4"
    "afmformats==0.18.7"
)

# Print the installed version of each pinned package (and main deps);
# exit status 0 only if every pin is installed at exactly its version.
check_pins() {
    "$VENV/bin/python" - "${PINS[@]}" <<'EOF'
import sys
from importlib.metadata import version, PackageNotFoundError
ok = True
for pin in sys.argv[1:]:
    name, want = pin.split("==")
    try:
        have = version(name)
    except PackageNotFoundError:
        have = None
    if have != want:
        ok = False
    print(f"  {name:18s} {have or 'missing':10s} (pinned {want})")
for name in ("numpy", "scipy", "h5py"):
    try:
        print(f"  {name:18s} {version(name)}")
    except PackageNotFoundError:
        pass
print(f"  {'python':18s} {sys.version.split()[0]}")
sys.exit(0 if ok else 1)
EOF
}

if [ -x "$VENV/bin/python" ] && check_pins >/dev/null 2>&1; then
    echo "nanite venv already set up at $VENV:"
    check_pins
    exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "creating venv at $VENV (with $("$PYTHON" --version 2>&1))"
    "$PYTHON" -m venv "$VENV"
fi

"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "${PINS[@]}"

# Smoke test: the packages import and the KVM model of nanite-community
# registers with nanite (it is not registered on import; bench_nanite.py
# registers it the same way).
"$VENV/bin/python" - <<'EOF'
import warnings
warnings.simplefilter("ignore")  # KVM module: "parameter_units ... spaces"
import afmformats, lmfit, nanite, nanite.model  # noqa: F401
from nanite_community.models import \
    model_hertz_corrected_viscoelasticity_KVM as kvm
nanite.model.register_model(kvm)
assert "hertz_corr_visco_KVM" in nanite.model.models_available
EOF

echo "nanite venv ready at $VENV:"
check_pins
