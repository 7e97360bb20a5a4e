#!/usr/bin/env bash
# The legacy MuJoCo 3.x cable-plugin path of the mujoco backend, in a small side environment:
# numpy + pluggy + pytest + the newest mujoco 3.x; the project is put on the path through a shim
# folder (rodforesight/ -> core/, backends/), so nothing else of the project is installed.
# RODFORESIGHT_MJ3_VENV=DIR reuses (or creates and keeps) the side environment; otherwise it is temporary.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd)"
CREATED=""
if [ -n "${RODFORESIGHT_MJ3_VENV:-}" ]; then SIDE="$RODFORESIGHT_MJ3_VENV"; else SIDE="$(mktemp -d)"; CREATED="$SIDE"; fi
SHIM="$(mktemp -d)"
trap 'rm -rf "$SHIM" ${CREATED:+"$CREATED"}' EXIT
if [ ! -x "$SIDE/bin/python" ]; then
  python3 -m venv "$SIDE"
  "$SIDE/bin/python" -m pip install --quiet numpy pluggy pytest "mujoco>=3,<4"
fi
mkdir -p "$SHIM/rodforesight"
echo '"""Shim package for the side environment."""' > "$SHIM/rodforesight/__init__.py"
ln -s "$ROOT/core" "$SHIM/rodforesight/core"
ln -s "$ROOT/backends" "$SHIM/rodforesight/backends"
"$SIDE/bin/python" -c "import mujoco; print('side environment: mujoco', mujoco.__version__)"
PYTHONPATH="$SHIM" RODFORESIGHT_REQUIRE_LEGACY=1 "$SIDE/bin/python" -m pytest -q -p no:cacheprovider --noconftest \
  --rootdir "$ROOT" -c /dev/null --import-mode=importlib tests/backends/mujoco/test_legacy_cable.py
